/* Float RGBA images (premultiplied: RGB is the image over black, A the
 * accumulated opacity) and their PNG/EXR files. */
#ifndef ESSBENCH_IMAGE_H
#define ESSBENCH_IMAGE_H

#include <stdint.h>
#include "status.h"

typedef struct ess_image {
    uint32_t width, height;
    float *rgba;            /* width*height*4, row 0 at the top */
} ess_image;

ess_status ess_image_alloc(ess_image *img, uint32_t width, uint32_t height, ess_error *err);
void ess_image_free(ess_image *img);

/* By extension: .png (8-bit RGBA, values clamped to [0,1] and rounded) or
 * .exr (32-bit float RGBA). Written to a temporary file, renamed into place.
 * ESS_E_USAGE when the extension is unknown or the build lacks the library
 * ("built without PNG support" / "built without EXR support"). */
ess_status ess_image_write(const char *path, const ess_image *img, ess_error *err);
ess_status ess_image_read(const char *path, ess_image *img, ess_error *err);

int ess_image_have_png(void);
int ess_image_have_exr(void);

typedef struct ess_image_diff {
    double rmse;               /* over all channels, values clamped to [0,1] */
    double psnr;               /* dB; INFINITY when identical */
    double max_abs;
    double identical_fraction; /* pixels whose four channels are all equal */
} ess_image_diff;

/* ESS_E_INPUT when the sizes differ. */
ess_status ess_image_compare(const ess_image *a, const ess_image *b, ess_image_diff *d, ess_error *err);

#endif
