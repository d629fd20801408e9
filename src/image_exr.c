/* OpenEXR files through the OpenEXR C API (OpenEXRCore), so the core stays
 * C11 with no C++ runtime. Written as 32-bit float R, G, B, A scanlines with
 * lossless ZIP compression, values kept exactly as rendered (unclamped).
 * Read from scanline or tiled files (level 0), half or float channels, with a
 * missing A meaning opaque. */
#include "essbench/image.h"
#include "essbench/outfile.h"

#include <errno.h>
#include <stdlib.h>
#include <string.h>

ess_status ess_image_exr_write(const char *path, const ess_image *img, ess_error *err);
ess_status ess_image_exr_read(const char *path, ess_image *img, ess_error *err);

#ifdef ESS_HAVE_EXR

#include <OpenEXR/openexr.h>

int ess_image_have_exr(void) { return 1; }

/* Pixel dimensions accepted on read, as in image_png.c. */
#define EXR_MAX_SIDE 65536

/* The library's detailed message for the last failure on this thread. Its
 * default handler prints to stderr; ours keeps the text for ess_error. */
static _Thread_local char exr_last_msg[512];

static void exr_keep_message(exr_const_context_t ctxt, exr_result_t code, const char *msg)
{
    (void)ctxt;
    snprintf(exr_last_msg, sizeof exr_last_msg, "%s",
             msg && *msg ? msg : exr_get_default_error_message(code));
}

static const char *exr_why(exr_result_t rv)
{
    return exr_last_msg[0] ? exr_last_msg : exr_get_default_error_message(rv);
}

static exr_context_initializer_t exr_init(void)
{
    exr_context_initializer_t init = EXR_DEFAULT_CONTEXT_INITIALIZER;
    init.error_handler_fn = exr_keep_message;
    init.max_image_width = EXR_MAX_SIDE;
    init.max_image_height = EXR_MAX_SIDE;
    return init;
}

/* Channel name -> offset inside an RGBA pixel; -1 for any other channel. */
static int rgba_offset(const char *name)
{
    if (!name || !name[0] || name[1]) return -1;
    switch (name[0]) {
    case 'R': return 0;
    case 'G': return 1;
    case 'B': return 2;
    case 'A': return 3;
    default: return -1;
    }
}

static const char *const RGBA_NAMES[4] = {"R", "G", "B", "A"};

/* Writes every chunk of an already started file; returns the first failure. */
static exr_result_t exr_write_pixels(exr_context_t ctxt, int part, const ess_image *img)
{
    exr_result_t rv = EXR_ERR_SUCCESS;
    int32_t lines = 0;
    rv = exr_get_scanlines_per_chunk(ctxt, part, &lines);
    if (rv != EXR_ERR_SUCCESS) return rv;
    if (lines < 1) return EXR_ERR_INVALID_ATTR;

    exr_encode_pipeline_t enc = EXR_ENCODE_PIPELINE_INITIALIZER;
    int started = 0;
    const size_t row_floats = (size_t)img->width * 4u;
    for (uint32_t y = 0; y < img->height && rv == EXR_ERR_SUCCESS; y += (uint32_t)lines) {
        exr_chunk_info_t cinfo;
        rv = exr_write_scanline_chunk_info(ctxt, part, (int)y, &cinfo);
        if (rv != EXR_ERR_SUCCESS) break;
        rv = started ? exr_encoding_update(ctxt, part, &cinfo, &enc)
                     : exr_encoding_initialize(ctxt, part, &cinfo, &enc);
        if (rv != EXR_ERR_SUCCESS) break;
        started = 1;
        for (int16_t c = 0; c < enc.channel_count; c++) {
            exr_coding_channel_info_t *ch = &enc.channels[c];
            int off = rgba_offset(ch->channel_name);
            if (off < 0) {   /* we only declared R, G, B, A */
                rv = EXR_ERR_INVALID_ARGUMENT;
                break;
            }
            ch->encode_from_ptr = (const uint8_t *)(img->rgba + (size_t)y * row_floats + (size_t)off);
            ch->user_pixel_stride = 4 * (int32_t)sizeof(float);
            ch->user_line_stride = (int32_t)(row_floats * sizeof(float));
            ch->user_data_type = EXR_PIXEL_FLOAT;
            ch->user_bytes_per_element = (int16_t)sizeof(float);
        }
        if (rv == EXR_ERR_SUCCESS) rv = exr_encoding_choose_default_routines(ctxt, part, &enc);
        if (rv == EXR_ERR_SUCCESS) rv = exr_encoding_run(ctxt, part, &enc);
    }
    if (started) {
        exr_result_t drv = exr_encoding_destroy(ctxt, &enc);
        if (rv == EXR_ERR_SUCCESS) rv = drv;
    }
    return rv;
}

ess_status ess_image_exr_write(const char *path, const ess_image *img, ess_error *err)
{
    if (img->width > (uint32_t)EXR_MAX_SIDE || img->height > (uint32_t)EXR_MAX_SIDE ||
        (uint64_t)img->width * 4u * sizeof(float) > INT32_MAX)
        return ess_fail(err, ESS_E_USAGE, "cannot write '%s': %ux%u is too large for EXR output", path,
                        img->width, img->height);
    ess_outfile out;
    /* The library opens the temporary by name itself (it seeks back to
     * write the chunk offset table), so only the name is reserved here. */
    ess_status st = ess_outfile_begin(&out, path, 0, err);
    if (st != ESS_OK) return st;

    exr_last_msg[0] = '\0';
    exr_context_initializer_t init = exr_init();
    exr_context_t ctxt = NULL;
    exr_result_t rv = exr_start_write(&ctxt, out.tmp, EXR_WRITE_FILE_DIRECTLY, &init);
    int part = 0;
    if (rv == EXR_ERR_SUCCESS) rv = exr_add_part(ctxt, NULL, EXR_STORAGE_SCANLINE, &part);
    if (rv == EXR_ERR_SUCCESS)
        rv = exr_initialize_required_attr_simple(ctxt, part, (int32_t)img->width, (int32_t)img->height,
                                                 EXR_COMPRESSION_ZIP);
    for (int c = 0; c < 4 && rv == EXR_ERR_SUCCESS; c++)
        rv = exr_add_channel(ctxt, part, RGBA_NAMES[c], EXR_PIXEL_FLOAT, EXR_PERCEPTUALLY_LINEAR, 1, 1);
    if (rv == EXR_ERR_SUCCESS) rv = exr_write_header(ctxt);
    if (rv == EXR_ERR_SUCCESS) rv = exr_write_pixels(ctxt, part, img);
    if (ctxt) {
        /* exr_finish writes the chunk offset table: its failure means an
         * incomplete file just as much as a failed chunk does. */
        exr_result_t frv = exr_finish(&ctxt);
        if (rv == EXR_ERR_SUCCESS) rv = frv;
    }
    if (rv != EXR_ERR_SUCCESS) {
        ess_outfile_abort(&out);
        return ess_fail(err, ESS_E_INPUT, "cannot write EXR '%s': %s", path, exr_why(rv));
    }
    return ess_outfile_commit(&out, err);
}

/* Decodes one chunk (scanline block or tile) whose top-left pixel sits at
 * (x0, y0) of the image. The chunk's own size comes from cinfo and is checked
 * against the image, because a corrupt file must not steer the writes. */
typedef struct exr_scratch {
    float *p;
    size_t floats;
} exr_scratch;

static exr_result_t exr_decode_chunk(exr_const_context_t ctxt, exr_decode_pipeline_t *dec, int *started,
                                     const exr_chunk_info_t *cinfo, int64_t x0, int64_t y0, ess_image *img,
                                     exr_scratch *scratch)
{
    if (x0 < 0 || y0 < 0 || cinfo->width < 1 || cinfo->height < 1 ||
        x0 + cinfo->width > (int64_t)img->width || y0 + cinfo->height > (int64_t)img->height)
        return EXR_ERR_CORRUPT_CHUNK;
    size_t chunk_floats = (size_t)cinfo->width * (size_t)cinfo->height;
    if (chunk_floats > scratch->floats) {
        float *p = realloc(scratch->p, chunk_floats * sizeof(float));
        if (!p) return EXR_ERR_OUT_OF_MEMORY;
        scratch->p = p;
        scratch->floats = chunk_floats;
    }
    exr_result_t rv = *started ? exr_decoding_update(ctxt, 0, cinfo, dec)
                               : exr_decoding_initialize(ctxt, 0, cinfo, dec);
    if (rv != EXR_ERR_SUCCESS) return rv;
    *started = 1;
    const size_t row_floats = (size_t)img->width * 4u;
    for (int16_t c = 0; c < dec->channel_count; c++) {
        exr_coding_channel_info_t *ch = &dec->channels[c];
        int off = rgba_offset(ch->channel_name);
        if (off < 0) {
            /* Other channels (Z, AOVs) are decoded into scratch and dropped.
             * A NULL pointer would be the documented way to skip them, but
             * the 3.1 library's fast 4-channel unpackers write through it. */
            ch->decode_to_ptr = (uint8_t *)scratch->p;
            ch->user_pixel_stride = (int32_t)sizeof(float);
            ch->user_line_stride = (int32_t)((size_t)cinfo->width * sizeof(float));
        } else {
            ch->decode_to_ptr =
                (uint8_t *)(img->rgba + (size_t)y0 * row_floats + (size_t)x0 * 4u + (size_t)off);
            ch->user_pixel_stride = 4 * (int32_t)sizeof(float);
            ch->user_line_stride = (int32_t)(row_floats * sizeof(float));
        }
        ch->user_data_type = EXR_PIXEL_FLOAT;
        ch->user_bytes_per_element = (int16_t)sizeof(float);
    }
    rv = exr_decoding_choose_default_routines(ctxt, 0, dec);
    if (rv == EXR_ERR_SUCCESS) rv = exr_decoding_run(ctxt, 0, dec);
    return rv;
}

static exr_result_t exr_read_scanlines(exr_const_context_t ctxt, const exr_attr_box2i_t *dw, ess_image *img)
{
    int32_t lines = 0;
    exr_result_t rv = exr_get_scanlines_per_chunk(ctxt, 0, &lines);
    if (rv != EXR_ERR_SUCCESS) return rv;
    if (lines < 1) return EXR_ERR_INVALID_ATTR;
    exr_decode_pipeline_t dec = EXR_DECODE_PIPELINE_INITIALIZER;
    exr_scratch scratch = {NULL, 0};
    int started = 0;
    for (int64_t y = dw->min.y; y <= dw->max.y && rv == EXR_ERR_SUCCESS; y += lines) {
        exr_chunk_info_t cinfo;
        rv = exr_read_scanline_chunk_info(ctxt, 0, (int)y, &cinfo);
        if (rv != EXR_ERR_SUCCESS) break;
        rv = exr_decode_chunk(ctxt, &dec, &started, &cinfo, (int64_t)cinfo.start_x - dw->min.x,
                              (int64_t)cinfo.start_y - dw->min.y, img, &scratch);
    }
    if (started) {
        exr_result_t drv = exr_decoding_destroy(ctxt, &dec);
        if (rv == EXR_ERR_SUCCESS) rv = drv;
    }
    free(scratch.p);
    return rv;
}

static exr_result_t exr_read_tiles(exr_const_context_t ctxt, ess_image *img)
{
    uint32_t tw = 0, th = 0;
    exr_tile_level_mode_t level;
    exr_tile_round_mode_t round;
    exr_result_t rv = exr_get_tile_descriptor(ctxt, 0, &tw, &th, &level, &round);
    if (rv != EXR_ERR_SUCCESS) return rv;
    if (tw < 1 || th < 1) return EXR_ERR_INVALID_ATTR;
    /* Level (0, 0) is the full-resolution image for every level mode. */
    uint32_t nx = (img->width + tw - 1) / tw, ny = (img->height + th - 1) / th;
    exr_decode_pipeline_t dec = EXR_DECODE_PIPELINE_INITIALIZER;
    exr_scratch scratch = {NULL, 0};
    int started = 0;
    for (uint32_t ty = 0; ty < ny && rv == EXR_ERR_SUCCESS; ty++) {
        for (uint32_t tx = 0; tx < nx && rv == EXR_ERR_SUCCESS; tx++) {
            exr_chunk_info_t cinfo;
            rv = exr_read_tile_chunk_info(ctxt, 0, (int)tx, (int)ty, 0, 0, &cinfo);
            if (rv != EXR_ERR_SUCCESS) break;
            rv = exr_decode_chunk(ctxt, &dec, &started, &cinfo, (int64_t)tx * tw, (int64_t)ty * th, img,
                                  &scratch);
        }
    }
    if (started) {
        exr_result_t drv = exr_decoding_destroy(ctxt, &dec);
        if (rv == EXR_ERR_SUCCESS) rv = drv;
    }
    free(scratch.p);
    return rv;
}

/* Checks the header of part 0 and fills *img: size from the data window,
 * alpha preset to 1 when the file has no A channel. */
static ess_status exr_prepare(exr_const_context_t ctxt, const char *path, exr_attr_box2i_t *dw,
                              exr_storage_t *storage, ess_image *img, ess_error *err)
{
    exr_result_t rv = exr_get_storage(ctxt, 0, storage);
    if (rv != EXR_ERR_SUCCESS)
        return ess_fail(err, ESS_E_INPUT, "cannot read EXR '%s': %s", path, exr_why(rv));
    if (*storage != EXR_STORAGE_SCANLINE && *storage != EXR_STORAGE_TILED)
        return ess_fail(err, ESS_E_INPUT, "cannot read EXR '%s': deep images are not supported", path);
    rv = exr_get_data_window(ctxt, 0, dw);
    if (rv != EXR_ERR_SUCCESS)
        return ess_fail(err, ESS_E_INPUT, "cannot read EXR '%s': %s", path, exr_why(rv));
    int64_t w = (int64_t)dw->max.x - dw->min.x + 1, h = (int64_t)dw->max.y - dw->min.y + 1;
    if (w < 1 || h < 1 || w > EXR_MAX_SIDE || h > EXR_MAX_SIDE)
        return ess_fail(err, ESS_E_INPUT, "cannot read EXR '%s': data window %lldx%lld out of range", path,
                        (long long)w, (long long)h);

    const exr_attr_chlist_t *chl = NULL;
    rv = exr_get_channels(ctxt, 0, &chl);
    if (rv != EXR_ERR_SUCCESS || !chl)
        return ess_fail(err, ESS_E_INPUT, "cannot read EXR '%s': %s", path, exr_why(rv));
    int found[4] = {0, 0, 0, 0};
    for (int i = 0; i < chl->num_channels; i++) {
        const exr_attr_chlist_entry_t *e = &chl->entries[i];
        int off = rgba_offset(e->name.str);
        if (off < 0) continue;
        if (e->pixel_type != EXR_PIXEL_HALF && e->pixel_type != EXR_PIXEL_FLOAT)
            return ess_fail(err, ESS_E_INPUT, "cannot read EXR '%s': channel %s is not half or float", path,
                            RGBA_NAMES[off]);
        if (e->x_sampling != 1 || e->y_sampling != 1)
            return ess_fail(err, ESS_E_INPUT, "cannot read EXR '%s': channel %s is subsampled", path,
                            RGBA_NAMES[off]);
        found[off] = 1;
    }
    for (int c = 0; c < 3; c++)
        if (!found[c])
            return ess_fail(err, ESS_E_INPUT, "cannot read EXR '%s': no %s channel", path, RGBA_NAMES[c]);

    ess_status st = ess_image_alloc(img, (uint32_t)w, (uint32_t)h, err);
    if (st != ESS_OK) return st;
    if (!found[3]) {
        size_t n = (size_t)img->width * img->height;
        for (size_t i = 0; i < n; i++) img->rgba[4 * i + 3] = 1.0f;
    }
    return ESS_OK;
}

ess_status ess_image_exr_read(const char *path, ess_image *img, ess_error *err)
{
    img->width = img->height = 0;
    img->rgba = NULL;
    /* Opened here first for a plain "No such file" instead of the
     * library's generic access error. */
    FILE *probe = fopen(path, "rb");
    if (!probe) return ess_fail(err, ESS_E_INPUT, "cannot open '%s': %s", path, strerror(errno));
    fclose(probe);

    exr_last_msg[0] = '\0';
    exr_context_initializer_t init = exr_init();
    exr_context_t ctxt = NULL;
    exr_result_t rv = exr_start_read(&ctxt, path, &init);
    if (rv != EXR_ERR_SUCCESS) {
        if (ctxt) exr_finish(&ctxt);
        return ess_fail(err, ESS_E_INPUT, "'%s' is not a readable EXR file: %s", path, exr_why(rv));
    }
    exr_attr_box2i_t dw;
    exr_storage_t storage;
    ess_status st = exr_prepare(ctxt, path, &dw, &storage, img, err);
    if (st == ESS_OK) {
        rv = storage == EXR_STORAGE_TILED ? exr_read_tiles(ctxt, img) : exr_read_scanlines(ctxt, &dw, img);
        if (rv != EXR_ERR_SUCCESS) {
            st = ess_fail(err, rv == EXR_ERR_OUT_OF_MEMORY ? ESS_E_NOMEM : ESS_E_INPUT,
                          "cannot read EXR '%s': %s", path, exr_why(rv));
            ess_image_free(img);
        }
    }
    exr_finish(&ctxt);
    return st;
}

#else /* !ESS_HAVE_EXR */

int ess_image_have_exr(void) { return 0; }

ess_status ess_image_exr_write(const char *path, const ess_image *img, ess_error *err)
{
    (void)img;
    return ess_fail(err, ESS_E_USAGE, "cannot write '%s': built without EXR support", path);
}

ess_status ess_image_exr_read(const char *path, ess_image *img, ess_error *err)
{
    img->width = img->height = 0;
    img->rgba = NULL;
    return ess_fail(err, ESS_E_USAGE, "cannot read '%s': built without EXR support", path);
}

#endif
