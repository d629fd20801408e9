/* PNG files through libpng: written as 8-bit RGBA (premultiplied colour, the
 * image over black, with the accumulated opacity as alpha); read from any bit
 * depth and colour type as RGBA floats.
 *
 * libpng reports errors by longjmp. All state that changes after setjmp lives
 * in a job struct owned by the calling function, never in locals of the
 * function that calls setjmp, so nothing is indeterminate after the jump and
 * every allocation can be released on the error path. */
#include "essbench/image.h"
#include "essbench/outfile.h"

#include <errno.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

ess_status ess_image_png_write(const char *path, const ess_image *img, ess_error *err);
ess_status ess_image_png_read(const char *path, ess_image *img, ess_error *err);

#ifdef ESS_HAVE_PNG

#include <png.h>
#include <setjmp.h>

int ess_image_have_png(void) { return 1; }

/* Pixel dimensions accepted on read: far beyond any render, small enough
 * that a forged header cannot ask for an absurd allocation. */
#define PNG_MAX_SIDE 65536u

typedef struct png_job {
    const char *path;
    FILE *fp;
    png_structp png;
    png_infop info;
    unsigned char *pixels;   /* decoded or encoded rows, contiguous */
    png_bytep *rows;
    char msg[512];           /* libpng's own message, kept for ours */
} png_job;

static void job_error(png_structp png, png_const_charp msg)
{
    png_job *j = png_get_error_ptr(png);
    snprintf(j->msg, sizeof j->msg, "%s", msg ? msg : "libpng error");
    png_longjmp(png, 1);
}

/* Warnings (bad gamma chunk, unknown chunks...) do not make a file unusable
 * and must not leak onto stderr in the middle of a run's output. */
static void job_warning(png_structp png, png_const_charp msg)
{
    (void)png;
    (void)msg;
}

static void job_release_rows(png_job *j)
{
    free(j->rows);
    free(j->pixels);
    j->rows = NULL;
    j->pixels = NULL;
}

/* Rounds to nearest after clamping; NaN becomes 0 (fmaxf drops it). */
static inline png_byte to_byte(float v)
{
    float c = fminf(fmaxf(v, 0.0f), 1.0f);
    return (png_byte)floorf(c * 255.0f + 0.5f);
}

/* Runs under setjmp: only *j is modified. */
static int png_encode(png_job *j, const ess_image *img)
{
    if (setjmp(png_jmpbuf(j->png))) return -1;
    png_init_io(j->png, j->fp);
    png_set_IHDR(j->png, j->info, img->width, img->height, 8, PNG_COLOR_TYPE_RGB_ALPHA,
                 PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
    png_write_info(j->png, j->info);
    png_write_image(j->png, j->rows);
    png_write_end(j->png, NULL);
    return 0;
}

ess_status ess_image_png_write(const char *path, const ess_image *img, ess_error *err)
{
    png_job job;
    memset(&job, 0, sizeof job);
    job.path = path;

    size_t stride = (size_t)img->width * 4u;
    size_t total = stride * img->height;
    job.pixels = malloc(total);
    job.rows = malloc(sizeof(png_bytep) * img->height);
    if (!job.pixels || !job.rows) {
        job_release_rows(&job);
        return ess_fail(err, ESS_E_NOMEM, "out of memory encoding '%s'", path);
    }
    for (size_t i = 0; i < total; i++) job.pixels[i] = to_byte(img->rgba[i]);
    for (uint32_t y = 0; y < img->height; y++) job.rows[y] = job.pixels + (size_t)y * stride;

    ess_outfile out;
    ess_status st = ess_outfile_begin(&out, path, 1, err);
    if (st != ESS_OK) {
        job_release_rows(&job);
        return st;
    }
    job.fp = out.fp;
    job.png = png_create_write_struct(PNG_LIBPNG_VER_STRING, &job, job_error, job_warning);
    if (job.png) job.info = png_create_info_struct(job.png);
    if (!job.png || !job.info) {
        png_destroy_write_struct(&job.png, &job.info);
        ess_outfile_abort(&out);
        job_release_rows(&job);
        return ess_fail(err, ESS_E_NOMEM, "out of memory encoding '%s'", path);
    }
    int rc = png_encode(&job, img);
    png_destroy_write_struct(&job.png, &job.info);
    job_release_rows(&job);
    if (rc != 0) {
        ess_outfile_abort(&out);
        return ess_fail(err, ESS_E_INPUT, "cannot write '%s': %s", path, job.msg);
    }
    return ess_outfile_commit(&out, err);
}

/* Runs under setjmp: only *j is modified. Leaves 8- or 16-bit RGBA rows in
 * j->pixels; *w, *h, *bits point into the caller's frame. */
static int png_decode(png_job *j, uint32_t *w, uint32_t *h, int *bits)
{
    if (setjmp(png_jmpbuf(j->png))) return -1;
    png_init_io(j->png, j->fp);
    png_set_sig_bytes(j->png, 8);
    png_set_user_limits(j->png, PNG_MAX_SIDE, PNG_MAX_SIDE);
    png_read_info(j->png, j->info);

    png_uint_32 width, height;
    int depth, color, interlace;
    png_get_IHDR(j->png, j->info, &width, &height, &depth, &color, &interlace, NULL, NULL);

    /* Normalise every colour type and depth to RGBA of 8 or 16 bits. */
    if (color == PNG_COLOR_TYPE_PALETTE) png_set_palette_to_rgb(j->png);
    if (color == PNG_COLOR_TYPE_GRAY && depth < 8) png_set_expand_gray_1_2_4_to_8(j->png);
    if (png_get_valid(j->png, j->info, PNG_INFO_tRNS)) png_set_tRNS_to_alpha(j->png);
    if (color == PNG_COLOR_TYPE_GRAY || color == PNG_COLOR_TYPE_GRAY_ALPHA) png_set_gray_to_rgb(j->png);
    if (!(color & PNG_COLOR_MASK_ALPHA) && !png_get_valid(j->png, j->info, PNG_INFO_tRNS))
        png_set_add_alpha(j->png, depth == 16 ? 0xFFFF : 0xFF, PNG_FILLER_AFTER);
    png_set_interlace_handling(j->png);
    png_read_update_info(j->png, j->info);

    int out_depth = png_get_bit_depth(j->png, j->info);
    size_t rowbytes = png_get_rowbytes(j->png, j->info);
    if (png_get_channels(j->png, j->info) != 4 || (out_depth != 8 && out_depth != 16) ||
        rowbytes != (size_t)width * 4u * (size_t)(out_depth / 8)) {
        snprintf(j->msg, sizeof j->msg, "unsupported PNG layout (depth %d, colour type %d)", depth, color);
        return -1;
    }
    j->pixels = malloc(rowbytes * height);
    j->rows = malloc(sizeof(png_bytep) * height);
    if (!j->pixels || !j->rows) {
        snprintf(j->msg, sizeof j->msg, "out of memory for %ux%u pixels", (unsigned)width, (unsigned)height);
        return -2;
    }
    for (png_uint_32 y = 0; y < height; y++) j->rows[y] = j->pixels + (size_t)y * rowbytes;
    png_read_image(j->png, j->rows);
    /* Reading to the end catches files cut off after the pixel data. */
    png_read_end(j->png, NULL);
    *w = width;
    *h = height;
    *bits = out_depth;
    return 0;
}

ess_status ess_image_png_read(const char *path, ess_image *img, ess_error *err)
{
    png_job job;
    memset(&job, 0, sizeof job);
    job.path = path;
    img->width = img->height = 0;
    img->rgba = NULL;

    job.fp = fopen(path, "rb");
    if (!job.fp) return ess_fail(err, ESS_E_INPUT, "cannot open '%s': %s", path, strerror(errno));
    unsigned char sig[8];
    size_t got = fread(sig, 1, sizeof sig, job.fp);
    if (got != sizeof sig || png_sig_cmp(sig, 0, sizeof sig) != 0) {
        fclose(job.fp);
        return ess_fail(err, ESS_E_INPUT, "'%s' is not a PNG file (bad signature)", path);
    }
    job.png = png_create_read_struct(PNG_LIBPNG_VER_STRING, &job, job_error, job_warning);
    if (job.png) job.info = png_create_info_struct(job.png);
    if (!job.png || !job.info) {
        png_destroy_read_struct(&job.png, &job.info, NULL);
        fclose(job.fp);
        return ess_fail(err, ESS_E_NOMEM, "out of memory reading '%s'", path);
    }
    uint32_t w = 0, h = 0;
    int bits = 0;
    int rc = png_decode(&job, &w, &h, &bits);
    png_destroy_read_struct(&job.png, &job.info, NULL);
    fclose(job.fp);
    if (rc != 0) {
        job_release_rows(&job);
        return ess_fail(err, rc == -2 ? ESS_E_NOMEM : ESS_E_INPUT, "cannot read PNG '%s': %s", path, job.msg);
    }
    ess_status st = ess_image_alloc(img, w, h, err);
    if (st != ESS_OK) {
        job_release_rows(&job);
        return st;
    }
    size_t n = (size_t)w * h * 4u;
    if (bits == 8) {
        for (size_t i = 0; i < n; i++) img->rgba[i] = (float)job.pixels[i] / 255.0f;
    } else {
        /* PNG stores 16-bit samples big-endian. */
        for (size_t i = 0; i < n; i++) {
            unsigned v = ((unsigned)job.pixels[2 * i] << 8) | job.pixels[2 * i + 1];
            img->rgba[i] = (float)v / 65535.0f;
        }
    }
    job_release_rows(&job);
    return ESS_OK;
}

#else /* !ESS_HAVE_PNG */

int ess_image_have_png(void) { return 0; }

ess_status ess_image_png_write(const char *path, const ess_image *img, ess_error *err)
{
    (void)img;
    return ess_fail(err, ESS_E_USAGE, "cannot write '%s': built without PNG support", path);
}

ess_status ess_image_png_read(const char *path, ess_image *img, ess_error *err)
{
    img->width = img->height = 0;
    img->rgba = NULL;
    return ess_fail(err, ESS_E_USAGE, "cannot read '%s': built without PNG support", path);
}

#endif
