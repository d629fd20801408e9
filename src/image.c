/* Image memory, format dispatch by file extension, and image comparison.
 * The format codecs live in image_png.c and image_exr.c; each compiles to a
 * stub that reports "built without ..." when its library is absent. */
#include "essbench/image.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>

/* Codec entry points (image_png.c, image_exr.c). Declared here rather than
 * in a public header because only this dispatcher may call them. */
ess_status ess_image_png_write(const char *path, const ess_image *img, ess_error *err);
ess_status ess_image_png_read(const char *path, ess_image *img, ess_error *err);
ess_status ess_image_exr_write(const char *path, const ess_image *img, ess_error *err);
ess_status ess_image_exr_read(const char *path, ess_image *img, ess_error *err);

ess_status ess_image_alloc(ess_image *img, uint32_t width, uint32_t height, ess_error *err)
{
    img->width = img->height = 0;
    img->rgba = NULL;
    if (width == 0 || height == 0)
        return ess_fail(err, ESS_E_INTERNAL, "image size %ux%u has no pixels", width, height);
    /* 64-bit arithmetic: 16384x16384x4 floats already exceeds 2^32 bytes. */
    uint64_t n = (uint64_t)width * height * 4u;
    if (n > SIZE_MAX / sizeof(float))
        return ess_fail(err, ESS_E_NOMEM, "image %ux%u is too large for this machine", width, height);
    float *p = calloc((size_t)n, sizeof(float));
    if (!p)
        return ess_fail(err, ESS_E_NOMEM, "out of memory allocating a %ux%u image (%llu MiB)", width,
                        height, (unsigned long long)(n * sizeof(float) >> 20));
    img->width = width;
    img->height = height;
    img->rgba = p;
    return ESS_OK;
}

void ess_image_free(ess_image *img)
{
    if (!img) return;
    free(img->rgba);
    img->rgba = NULL;
    img->width = img->height = 0;
}

typedef enum { FMT_UNKNOWN, FMT_PNG, FMT_EXR } image_format;

/* The extension is looked for in the last path component only, so a dot in
 * a directory name ("run.1/out") is not mistaken for one. */
static image_format format_of(const char *path, const char **ext)
{
    const char *slash = strrchr(path, '/');
    const char *name = slash ? slash + 1 : path;
    const char *dot = strrchr(name, '.');
    *ext = dot ? dot : "";
    if (!dot) return FMT_UNKNOWN;
    if (strcasecmp(dot, ".png") == 0) return FMT_PNG;
    if (strcasecmp(dot, ".exr") == 0) return FMT_EXR;
    return FMT_UNKNOWN;
}

static ess_status unknown_format(const char *path, const char *ext, ess_error *err)
{
    if (!*ext)
        return ess_fail(err, ESS_E_USAGE, "image '%s' has no extension (use .png or .exr)", path);
    return ess_fail(err, ESS_E_USAGE, "image '%s': unknown extension '%s' (use .png or .exr)", path, ext);
}

ess_status ess_image_write(const char *path, const ess_image *img, ess_error *err)
{
    const char *ext;
    if (!img || !img->rgba || img->width == 0 || img->height == 0)
        return ess_fail(err, ESS_E_INTERNAL, "writing '%s': empty image", path);
    switch (format_of(path, &ext)) {
    case FMT_PNG: return ess_image_png_write(path, img, err);
    case FMT_EXR: return ess_image_exr_write(path, img, err);
    default: return unknown_format(path, ext, err);
    }
}

ess_status ess_image_read(const char *path, ess_image *img, ess_error *err)
{
    const char *ext;
    img->width = img->height = 0;
    img->rgba = NULL;
    switch (format_of(path, &ext)) {
    case FMT_PNG: return ess_image_png_read(path, img, err);
    case FMT_EXR: return ess_image_exr_read(path, img, err);
    default: return unknown_format(path, ext, err);
    }
}

/* NaN becomes 0 (fmaxf returns the non-NaN operand), so a NaN pixel compares
 * like black rather than poisoning every statistic. */
static inline float clamp01(float v) { return fminf(fmaxf(v, 0.0f), 1.0f); }

ess_status ess_image_compare(const ess_image *a, const ess_image *b, ess_image_diff *d, ess_error *err)
{
    if (a->width != b->width || a->height != b->height)
        return ess_fail(err, ESS_E_INPUT, "image sizes differ: %ux%u vs %ux%u", a->width, a->height,
                        b->width, b->height);
    uint64_t pixels = (uint64_t)a->width * a->height;
    double sum_sq = 0.0, max_abs = 0.0;
    uint64_t same = 0;
    for (uint64_t i = 0; i < pixels; i++) {
        const float *pa = a->rgba + 4 * i, *pb = b->rgba + 4 * i;
        int equal = 1;
        for (int c = 0; c < 4; c++) {
            float va = clamp01(pa[c]), vb = clamp01(pb[c]);
            if (va != vb) equal = 0;
            double diff = fabs((double)va - (double)vb);
            sum_sq += diff * diff;
            if (diff > max_abs) max_abs = diff;
        }
        same += (uint64_t)equal;
    }
    double n = (double)pixels * 4.0;
    d->rmse = pixels ? sqrt(sum_sq / n) : 0.0;
    d->psnr = d->rmse == 0.0 ? INFINITY : 20.0 * log10(1.0 / d->rmse);
    d->max_abs = max_abs;
    d->identical_fraction = pixels ? (double)same / (double)pixels : 1.0;
    return ESS_OK;
}
