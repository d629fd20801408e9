/* Images: PNG/EXR round trips on seeded random images, files written by
 * other means (other PNG colour types, half/tiled/windowed EXR), corrupt and
 * truncated files, ess_image_compare against a brute-force reference, and
 * the `compare` subcommand's output and exit codes. */
#include <stdarg.h>
#include <stddef.h>
#include <setjmp.h>
#include <stdint.h>
#include <cmocka.h>

#include <dirent.h>
#include <fcntl.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "essbench/image.h"
#include "../src/commands.h"

#ifdef ESS_HAVE_PNG
#include <png.h>
#endif
#ifdef ESS_HAVE_EXR
#include <OpenEXR/openexr.h>
#endif

/* ---- helpers ------------------------------------------------------------ */

static char g_dir[1024];

static uint64_t rng_next(uint64_t *s)   /* splitmix64 */
{
    uint64_t z = (*s += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
}

static float rng_unit(uint64_t *s) { return (float)(rng_next(s) >> 40) / (float)(1u << 24); }

static void make_path(char *out, size_t sz, const char *name) { snprintf(out, sz, "%s/%s", g_dir, name); }

static int count_entries(const char *dir)
{
    DIR *d = opendir(dir);
    assert_non_null(d);
    int n = 0;
    struct dirent *e;
    while ((e = readdir(d)) != NULL)
        if (strcmp(e->d_name, ".") && strcmp(e->d_name, "..")) n++;
    closedir(d);
    return n;
}

static int setup(void **state)
{
    (void)state;
    const char *tmp = getenv("TMPDIR");
    snprintf(g_dir, sizeof g_dir, "%s/ess_image_XXXXXX", tmp && *tmp ? tmp : "/tmp");
    return mkdtemp(g_dir) ? 0 : -1;
}

static int teardown(void **state)
{
    (void)state;
    DIR *d = opendir(g_dir);
    if (d) {
        struct dirent *e;
        char p[2048];
        while ((e = readdir(d)) != NULL) {
            if (!strcmp(e->d_name, ".") || !strcmp(e->d_name, "..")) continue;
            snprintf(p, sizeof p, "%s/%s", g_dir, e->d_name);
            unlink(p);
        }
        closedir(d);
    }
    rmdir(g_dir);
    return 0;
}

static void random_image(ess_image *img, uint32_t w, uint32_t h, uint64_t seed, float lo, float hi)
{
    assert_int_equal(ess_image_alloc(img, w, h, NULL), ESS_OK);
    uint64_t s = seed;
    for (size_t i = 0; i < (size_t)w * h * 4; i++) img->rgba[i] = lo + (hi - lo) * rng_unit(&s);
}

static unsigned char *slurp(const char *path, size_t *n)
{
    FILE *f = fopen(path, "rb");
    assert_non_null(f);
    fseek(f, 0, SEEK_END);
    long sz = ftell(f);
    fseek(f, 0, SEEK_SET);
    unsigned char *buf = malloc((size_t)sz + 1);
    assert_non_null(buf);
    assert_int_equal(fread(buf, 1, (size_t)sz, f), (size_t)sz);
    fclose(f);
    *n = (size_t)sz;
    return buf;
}

static void spit(const char *path, const unsigned char *buf, size_t n)
{
    FILE *f = fopen(path, "wb");
    assert_non_null(f);
    if (n) assert_int_equal(fwrite(buf, 1, n, f), n);
    assert_int_equal(fclose(f), 0);
}

static double clamp01_ref(double v)
{
    if (isnan(v)) return 0.0;
    return v < 0.0 ? 0.0 : (v > 1.0 ? 1.0 : v);
}

static const uint32_t SIZES[][2] = {{1, 1}, {7, 3}, {3, 7}, {64, 33}, {17, 1}};
#define NSIZES (sizeof SIZES / sizeof SIZES[0])

/* ---- memory, dispatch, errors ------------------------------------------ */

static void test_alloc(void **state)
{
    (void)state;
    ess_image img;
    ess_error err = {{0}};
    assert_int_equal(ess_image_alloc(&img, 5, 4, &err), ESS_OK);
    assert_int_equal(img.width, 5);
    assert_int_equal(img.height, 4);
    for (int i = 0; i < 5 * 4 * 4; i++) assert_true(img.rgba[i] == 0.0f);
    ess_image_free(&img);
    assert_null(img.rgba);
    ess_image_free(&img);   /* twice is harmless */
    assert_int_not_equal(ess_image_alloc(&img, 0, 4, &err), ESS_OK);
    assert_null(img.rgba);
}

static void test_extensions(void **state)
{
    (void)state;
    ess_image img;
    ess_error err = {{0}};
    random_image(&img, 2, 2, 1, 0, 1);
    char path[2048];
    make_path(path, sizeof path, "x.tiff");
    assert_int_equal(ess_image_write(path, &img, &err), ESS_E_USAGE);
    assert_non_null(strstr(err.msg, ".tiff"));
    make_path(path, sizeof path, "noext");
    assert_int_equal(ess_image_write(path, &img, &err), ESS_E_USAGE);
    assert_non_null(strstr(err.msg, path));
    /* A dot in a directory name is not an extension. */
    assert_int_equal(ess_image_write("/tmp/a.png/b", &img, &err), ESS_E_USAGE);
    ess_image back;
    assert_int_equal(ess_image_read("/tmp/whatever.jpg", &back, &err), ESS_E_USAGE);
    assert_null(back.rgba);
    assert_int_equal(count_entries(g_dir), 0);

    /* Case-insensitive, and the build's library support is reported. */
    const char *names[] = {"up.PNG", "up.Exr"};
    int have[] = {ess_image_have_png(), ess_image_have_exr()};
    const char *without[] = {"built without PNG support", "built without EXR support"};
    for (int k = 0; k < 2; k++) {
        make_path(path, sizeof path, names[k]);
        ess_status st = ess_image_write(path, &img, &err);
        if (have[k]) {
            assert_int_equal(st, ESS_OK);
            assert_int_equal(ess_image_read(path, &back, &err), ESS_OK);
            assert_int_equal(back.width, 2);
            ess_image_free(&back);
            unlink(path);
        } else {
            assert_int_equal(st, ESS_E_USAGE);
            assert_non_null(strstr(err.msg, without[k]));
            assert_int_equal(ess_image_read(path, &back, &err), ESS_E_USAGE);
            assert_non_null(strstr(err.msg, without[k]));
        }
    }
#ifdef ESS_HAVE_PNG
    assert_true(ess_image_have_png());
#else
    assert_false(ess_image_have_png());
#endif
#ifdef ESS_HAVE_EXR
    assert_true(ess_image_have_exr());
#else
    assert_false(ess_image_have_exr());
#endif
    ess_image_free(&img);
}

/* Writes into a missing directory fail, name it, and create nothing. */
static void test_write_missing_dir(void **state)
{
    (void)state;
    ess_image img;
    ess_error err = {{0}};
    random_image(&img, 3, 3, 2, 0, 1);
    const char *names[] = {"nodir/a.png", "nodir/a.exr"};
    int have[] = {ess_image_have_png(), ess_image_have_exr()};
    for (int k = 0; k < 2; k++) {
        if (!have[k]) continue;
        char path[2048];
        make_path(path, sizeof path, names[k]);
        assert_int_equal(ess_image_write(path, &img, &err), ESS_E_INPUT);
        assert_non_null(strstr(err.msg, "nodir"));
        assert_int_equal(count_entries(g_dir), 0);
    }
    ess_image_free(&img);
}

static void test_read_missing_and_garbage(void **state)
{
    (void)state;
    const char *names[] = {"missing.png", "missing.exr"};
    const char *garbage[] = {"garbage.png", "garbage.exr"};
    int have[] = {ess_image_have_png(), ess_image_have_exr()};
    for (int k = 0; k < 2; k++) {
        if (!have[k]) continue;
        char path[2048];
        ess_image img;
        ess_error err = {{0}};
        make_path(path, sizeof path, names[k]);
        assert_int_equal(ess_image_read(path, &img, &err), ESS_E_INPUT);
        assert_non_null(strstr(err.msg, path));
        assert_null(img.rgba);
        make_path(path, sizeof path, garbage[k]);
        const unsigned char text[] = "this is not an image at all, just some text\n";
        spit(path, text, sizeof text - 1);
        memset(&err, 0, sizeof err);
        assert_int_equal(ess_image_read(path, &img, &err), ESS_E_INPUT);
        assert_non_null(strstr(err.msg, path));
        assert_null(img.rgba);
        spit(path, text, 0);   /* empty file */
        assert_int_equal(ess_image_read(path, &img, &err), ESS_E_INPUT);
        assert_null(img.rgba);
        unlink(path);
    }
}

/* ---- PNG ---------------------------------------------------------------- */

static void test_png_roundtrip(void **state)
{
    (void)state;
    if (!ess_image_have_png()) skip();
    for (size_t k = 0; k < NSIZES; k++) {
        ess_image img, back;
        ess_error err = {{0}};
        /* Beyond [0,1] on both sides to exercise the clamp. */
        random_image(&img, SIZES[k][0], SIZES[k][1], 100 + k, -0.25f, 1.25f);
        if (img.width * img.height >= 4) {
            img.rgba[0] = NAN;
            img.rgba[1] = INFINITY;
            img.rgba[2] = -INFINITY;
            img.rgba[3] = 0.5f / 255.0f;
        }
        char path[2048];
        make_path(path, sizeof path, "rt.png");
        assert_int_equal(ess_image_write(path, &img, &err), ESS_OK);
        assert_int_equal(count_entries(g_dir), 1);   /* no temporary left */
        assert_int_equal(ess_image_read(path, &back, &err), ESS_OK);
        assert_int_equal(back.width, img.width);
        assert_int_equal(back.height, img.height);
        for (size_t i = 0; i < (size_t)img.width * img.height * 4; i++) {
            double want = clamp01_ref(img.rgba[i]);
            double got = back.rgba[i];
            double q = got * 255.0;
            assert_true(fabs(q - floor(q + 0.5)) < 1e-3);   /* an 8-bit level */
            if (!(fabs(got - want) <= 0.5 / 255.0 + 1e-6))
                fail_msg("PNG %ux%u value %zu: wrote %g, read %g", img.width, img.height, i, (double)img.rgba[i],
                         got);
        }
        ess_image_free(&img);
        ess_image_free(&back);
        unlink(path);
    }
}

#ifdef ESS_HAVE_PNG
typedef struct {
    jmp_buf jb;
} png_test_jmp;

static void png_test_error(png_structp p, png_const_charp m)
{
    (void)m;
    png_test_jmp *j = png_get_error_ptr(p);
    longjmp(j->jb, 1);
}

/* Writes rows of the given colour type and depth straight with libpng. */
static void write_png_raw(const char *path, uint32_t w, uint32_t h, int color, int depth,
                          unsigned char *const *rows, const png_color *palette, int npal,
                          const png_byte *trns, int ntrns)
{
    FILE *f = fopen(path, "wb");
    assert_non_null(f);
    static png_test_jmp j;
    png_structp p = png_create_write_struct(PNG_LIBPNG_VER_STRING, &j, png_test_error, NULL);
    png_infop info = png_create_info_struct(p);
    if (setjmp(j.jb)) fail_msg("libpng failed writing the fixture");
    png_init_io(p, f);
    png_set_IHDR(p, info, w, h, depth, color, PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT,
                 PNG_FILTER_TYPE_DEFAULT);
    if (palette) png_set_PLTE(p, info, palette, npal);
    if (trns) png_set_tRNS(p, info, trns, ntrns, NULL);
    png_write_info(p, info);
    png_write_image(p, (png_bytepp)rows);
    png_write_end(p, NULL);
    png_destroy_write_struct(&p, &info);
    fclose(f);
}
#endif

/* Colour types and depths that essbench never writes must still read as
 * RGBA with the documented scaling. */
static void test_png_other_types(void **state)
{
    (void)state;
#ifndef ESS_HAVE_PNG
    skip();
#else
    char path[2048];
    make_path(path, sizeof path, "types.png");
    const uint32_t w = 5, h = 3;
    uint64_t s = 77;
    unsigned char buf[3][5 * 8];
    unsigned char *rows[3] = {buf[0], buf[1], buf[2]};
    ess_image img;
    ess_error err = {{0}};

    /* 8-bit grey: R = G = B = v/255, A = 1. */
    for (uint32_t y = 0; y < h; y++)
        for (uint32_t x = 0; x < w; x++) buf[y][x] = (unsigned char)(rng_next(&s) & 0xFF);
    write_png_raw(path, w, h, PNG_COLOR_TYPE_GRAY, 8, rows, NULL, 0, NULL, 0);
    assert_int_equal(ess_image_read(path, &img, &err), ESS_OK);
    for (uint32_t y = 0; y < h; y++)
        for (uint32_t x = 0; x < w; x++) {
            const float *px = img.rgba + 4 * (y * w + x);
            for (int c = 0; c < 3; c++) assert_float_equal(px[c], buf[y][x] / 255.0, 1e-7);
            assert_float_equal(px[3], 1.0, 0.0);
        }
    ess_image_free(&img);

    /* 16-bit RGB: values /65535, A = 1. */
    for (uint32_t y = 0; y < h; y++)
        for (uint32_t i = 0; i < w * 6; i++) buf[y][i] = (unsigned char)(rng_next(&s) & 0xFF);
    write_png_raw(path, w, h, PNG_COLOR_TYPE_RGB, 16, rows, NULL, 0, NULL, 0);
    assert_int_equal(ess_image_read(path, &img, &err), ESS_OK);
    for (uint32_t y = 0; y < h; y++)
        for (uint32_t x = 0; x < w; x++)
            for (int c = 0; c < 3; c++) {
                unsigned v = ((unsigned)buf[y][6 * x + 2 * c] << 8) | buf[y][6 * x + 2 * c + 1];
                assert_float_equal(img.rgba[4 * (y * w + x) + c], v / 65535.0, 1e-7);
                assert_float_equal(img.rgba[4 * (y * w + x) + 3], 1.0, 0.0);
            }
    ess_image_free(&img);

    /* 16-bit grey + alpha. */
    for (uint32_t y = 0; y < h; y++)
        for (uint32_t i = 0; i < w * 4; i++) buf[y][i] = (unsigned char)(rng_next(&s) & 0xFF);
    write_png_raw(path, w, h, PNG_COLOR_TYPE_GRAY_ALPHA, 16, rows, NULL, 0, NULL, 0);
    assert_int_equal(ess_image_read(path, &img, &err), ESS_OK);
    for (uint32_t y = 0; y < h; y++)
        for (uint32_t x = 0; x < w; x++) {
            unsigned g = ((unsigned)buf[y][4 * x] << 8) | buf[y][4 * x + 1];
            unsigned a = ((unsigned)buf[y][4 * x + 2] << 8) | buf[y][4 * x + 3];
            const float *px = img.rgba + 4 * (y * w + x);
            for (int c = 0; c < 3; c++) assert_float_equal(px[c], g / 65535.0, 1e-7);
            assert_float_equal(px[3], a / 65535.0, 1e-7);
        }
    ess_image_free(&img);

    /* 4-bit palette with transparency for some entries. */
    png_color pal[16];
    png_byte trns[16];
    for (int i = 0; i < 16; i++) {
        pal[i].red = (png_byte)(i * 16);
        pal[i].green = (png_byte)(255 - i * 7);
        pal[i].blue = (png_byte)(i * 3);
        trns[i] = (png_byte)(i * 17);
    }
    unsigned char idx[3][5];
    for (uint32_t y = 0; y < h; y++) {
        memset(buf[y], 0, sizeof buf[y]);
        for (uint32_t x = 0; x < w; x++) {
            idx[y][x] = (unsigned char)(rng_next(&s) & 15);
            buf[y][x / 2] |= (unsigned char)(idx[y][x] << (x % 2 ? 0 : 4));
        }
    }
    write_png_raw(path, w, h, PNG_COLOR_TYPE_PALETTE, 4, rows, pal, 16, trns, 10);
    assert_int_equal(ess_image_read(path, &img, &err), ESS_OK);
    for (uint32_t y = 0; y < h; y++)
        for (uint32_t x = 0; x < w; x++) {
            const float *px = img.rgba + 4 * (y * w + x);
            int i = idx[y][x];
            assert_float_equal(px[0], pal[i].red / 255.0, 1e-7);
            assert_float_equal(px[1], pal[i].green / 255.0, 1e-7);
            assert_float_equal(px[2], pal[i].blue / 255.0, 1e-7);
            assert_float_equal(px[3], (i < 10 ? trns[i] : 255) / 255.0, 1e-7);
        }
    ess_image_free(&img);
    unlink(path);
#endif
}

/* Every truncation of a valid file is an error, never a crash; random byte
 * corruption gives either an error or an image, never a crash. */
static void check_corruption(const char *name, uint64_t seed)
{
    ess_image img;
    ess_error err = {{0}};
    char path[2048], bad[2048];
    make_path(path, sizeof path, name);
    snprintf(bad, sizeof bad, "%s/bad_%s", g_dir, name);
    random_image(&img, 7, 3, seed, -0.5f, 2.0f);
    assert_int_equal(ess_image_write(path, &img, &err), ESS_OK);
    ess_image_free(&img);
    size_t n;
    unsigned char *good = slurp(path, &n);
    for (size_t len = 0; len < n; len++) {
        spit(bad, good, len);
        memset(&err, 0, sizeof err);
        ess_status st = ess_image_read(bad, &img, &err);
        if (st != ESS_E_INPUT) fail_msg("%s cut to %zu of %zu bytes: status %d", name, len, n, (int)st);
        assert_null(img.rgba);
        assert_non_null(strstr(err.msg, bad));
    }
    unsigned char *copy = malloc(n);
    assert_non_null(copy);
    uint64_t s = seed;
    int errors = 0;
    for (int trial = 0; trial < 300; trial++) {
        memcpy(copy, good, n);
        int flips = 1 + (int)(rng_next(&s) % 3);
        for (int f = 0; f < flips; f++) copy[rng_next(&s) % n] ^= (unsigned char)(1 + rng_next(&s) % 255);
        spit(bad, copy, n);
        ess_status st = ess_image_read(bad, &img, &err);
        assert_true(st == ESS_OK || st == ESS_E_INPUT);
        if (st == ESS_OK) {
            assert_non_null(img.rgba);
            ess_image_free(&img);
        } else {
            errors++;
            assert_null(img.rgba);
        }
    }
    assert_true(errors > 0);   /* the corruption was noticed at least sometimes */
    free(copy);
    free(good);
    unlink(bad);
    unlink(path);
}

static void test_png_corrupt(void **state)
{
    (void)state;
    if (!ess_image_have_png()) skip();
    check_corruption("c.png", 9);
}

/* ---- EXR ---------------------------------------------------------------- */

static void test_exr_roundtrip(void **state)
{
    (void)state;
    if (!ess_image_have_exr()) skip();
    for (size_t k = 0; k < NSIZES; k++) {
        ess_image img, back;
        ess_error err = {{0}};
        random_image(&img, SIZES[k][0], SIZES[k][1], 200 + k, -3.0f, 5.0f);
        /* Values no clamping or conversion may touch. */
        const float special[] = {-0.0f, 1e-40f, 65504.0f * 4, -1e30f, INFINITY, -INFINITY, 1.0f / 3.0f};
        size_t ns = sizeof special / sizeof special[0];
        for (size_t i = 0; i < ns && i < (size_t)img.width * img.height * 4; i++) img.rgba[i] = special[i];
        char path[2048];
        make_path(path, sizeof path, "rt.exr");
        assert_int_equal(ess_image_write(path, &img, &err), ESS_OK);
        assert_int_equal(count_entries(g_dir), 1);
        assert_int_equal(ess_image_read(path, &back, &err), ESS_OK);
        assert_int_equal(back.width, img.width);
        assert_int_equal(back.height, img.height);
        size_t bytes = (size_t)img.width * img.height * 4 * sizeof(float);
        if (memcmp(img.rgba, back.rgba, bytes) != 0) {
            for (size_t i = 0; i < bytes / 4; i++)
                if (memcmp(&img.rgba[i], &back.rgba[i], 4))
                    fail_msg("EXR %ux%u value %zu: wrote %g read %g", img.width, img.height, i,
                             (double)img.rgba[i], (double)back.rgba[i]);
        }
        ess_image_free(&img);
        ess_image_free(&back);
        unlink(path);
    }
}

#ifdef ESS_HAVE_EXR
/* Writes an EXR with the named channels (of the given pixel types), taking
 * values interleaved nch per pixel from data; optionally tiled, with the data
 * window shifted to (ox, oy). Done with the C API directly so the reader is
 * tested on files ess_image_write never makes. */
static void write_exr_raw(const char *path, int w, int h, int ox, int oy, int nch, const char *const *names,
                          const exr_pixel_type_t *types, const float *data, int tile)
{
    exr_context_t ctxt;
    exr_context_initializer_t init = EXR_DEFAULT_CONTEXT_INITIALIZER;
    assert_int_equal(exr_start_write(&ctxt, path, EXR_WRITE_FILE_DIRECTLY, &init), EXR_ERR_SUCCESS);
    int part;
    assert_int_equal(exr_add_part(ctxt, NULL, tile ? EXR_STORAGE_TILED : EXR_STORAGE_SCANLINE, &part),
                     EXR_ERR_SUCCESS);
    exr_attr_box2i_t dw = {{.x = ox, .y = oy}, {.x = ox + w - 1, .y = oy + h - 1}};
    exr_attr_v2f_t swc = {.x = 0.f, .y = 0.f};
    assert_int_equal(exr_initialize_required_attr(ctxt, part, &dw, &dw, 1.f, &swc, 1.f,
                                                  EXR_LINEORDER_INCREASING_Y, EXR_COMPRESSION_ZIPS),
                     EXR_ERR_SUCCESS);
    if (tile)
        assert_int_equal(exr_set_tile_descriptor(ctxt, part, (uint32_t)tile, (uint32_t)tile, EXR_TILE_ONE_LEVEL,
                                                 EXR_TILE_ROUND_DOWN),
                         EXR_ERR_SUCCESS);
    for (int c = 0; c < nch; c++)
        assert_int_equal(exr_add_channel(ctxt, part, names[c], types[c], EXR_PERCEPTUALLY_LINEAR, 1, 1),
                         EXR_ERR_SUCCESS);
    assert_int_equal(exr_write_header(ctxt), EXR_ERR_SUCCESS);
    exr_encode_pipeline_t enc = EXR_ENCODE_PIPELINE_INITIALIZER;
    int started = 0;
    int32_t lines = 1;
    if (!tile) assert_int_equal(exr_get_scanlines_per_chunk(ctxt, part, &lines), EXR_ERR_SUCCESS);
    int step_y = tile ? tile : lines, step_x = tile ? tile : w;
    for (int y = 0; y < h; y += step_y)
        for (int x = 0; x < w; x += step_x) {
            exr_chunk_info_t ci;
            if (tile)
                assert_int_equal(exr_write_tile_chunk_info(ctxt, part, x / tile, y / tile, 0, 0, &ci),
                                 EXR_ERR_SUCCESS);
            else
                assert_int_equal(exr_write_scanline_chunk_info(ctxt, part, oy + y, &ci), EXR_ERR_SUCCESS);
            if (started)
                assert_int_equal(exr_encoding_update(ctxt, part, &ci, &enc), EXR_ERR_SUCCESS);
            else
                assert_int_equal(exr_encoding_initialize(ctxt, part, &ci, &enc), EXR_ERR_SUCCESS);
            started = 1;
            for (int c = 0; c < enc.channel_count; c++) {
                int idx = -1;
                for (int k = 0; k < nch; k++)
                    if (!strcmp(enc.channels[c].channel_name, names[k])) idx = k;
                assert_true(idx >= 0);
                enc.channels[c].encode_from_ptr = (const uint8_t *)(data + ((size_t)y * w + x) * nch + idx);
                enc.channels[c].user_pixel_stride = nch * 4;
                enc.channels[c].user_line_stride = w * nch * 4;
                enc.channels[c].user_data_type = EXR_PIXEL_FLOAT;
                enc.channels[c].user_bytes_per_element = 4;
            }
            assert_int_equal(exr_encoding_choose_default_routines(ctxt, part, &enc), EXR_ERR_SUCCESS);
            assert_int_equal(exr_encoding_run(ctxt, part, &enc), EXR_ERR_SUCCESS);
        }
    exr_encoding_destroy(ctxt, &enc);
    assert_int_equal(exr_finish(&ctxt), EXR_ERR_SUCCESS);
}
#endif

/* Half channels, no alpha (reads as 1), an extra channel to ignore, a data
 * window away from the origin; then the same as float RGBA tiles. */
static void test_exr_foreign_files(void **state)
{
    (void)state;
#ifndef ESS_HAVE_EXR
    skip();
#else
    char path[2048];
    make_path(path, sizeof path, "foreign.exr");
    const int w = 11, h = 21;   /* 21 rows: two ZIPS... chunks and a partial tile row */
    uint64_t s = 5;
    float *data = malloc(sizeof(float) * (size_t)w * h * 4);
    assert_non_null(data);
    /* Multiples of 1/1024 in [-2, 2): exact in half precision (11 bits). */
    for (int i = 0; i < w * h * 4; i++) data[i] = (float)((int)(rng_next(&s) % 4096) - 2048) / 1024.0f;

    const char *names4[] = {"B", "Z", "R", "G"};
    const exr_pixel_type_t half4[] = {EXR_PIXEL_HALF, EXR_PIXEL_FLOAT, EXR_PIXEL_HALF, EXR_PIXEL_HALF};
    write_exr_raw(path, w, h, 5, -3, 4, names4, half4, data, 0);
    ess_image img;
    ess_error err = {{0}};
    assert_int_equal(ess_image_read(path, &img, &err), ESS_OK);
    assert_int_equal(img.width, (uint32_t)w);
    assert_int_equal(img.height, (uint32_t)h);
    for (int p = 0; p < w * h; p++) {
        if (img.rgba[4 * p + 0] != data[4 * p + 2]) fail_msg("p %d: R %g want %g; G %g want %g; B %g want %g", p, (double)img.rgba[4*p], (double)data[4*p+2], (double)img.rgba[4*p+1], (double)data[4*p+3], (double)img.rgba[4*p+2], (double)data[4*p]);
        assert_true(img.rgba[4 * p + 1] == data[4 * p + 3]);
        assert_true(img.rgba[4 * p + 2] == data[4 * p + 0]);
        assert_true(img.rgba[4 * p + 3] == 1.0f);
    }
    ess_image_free(&img);

    /* Only R, G, B in half: the commonest file from other tools. */
    const char *names3[] = {"R", "G", "B"};
    write_exr_raw(path, w, h, 0, 0, 3, names3, half4, data, 0);
    assert_int_equal(ess_image_read(path, &img, &err), ESS_OK);
    for (int p = 0; p < w * h; p++) {
        for (int c = 0; c < 3; c++) assert_true(img.rgba[4 * p + c] == data[3 * p + c]);
        assert_true(img.rgba[4 * p + 3] == 1.0f);
    }
    ess_image_free(&img);

    const char *rgba[] = {"R", "G", "B", "A"};
    const exr_pixel_type_t f4[] = {EXR_PIXEL_FLOAT, EXR_PIXEL_FLOAT, EXR_PIXEL_FLOAT, EXR_PIXEL_FLOAT};
    write_exr_raw(path, w, h, -2, 7, 4, rgba, f4, data, 4);
    assert_int_equal(ess_image_read(path, &img, &err), ESS_OK);
    assert_int_equal(img.width, (uint32_t)w);
    assert_int_equal(img.height, (uint32_t)h);
    assert_memory_equal(img.rgba, data, sizeof(float) * (size_t)w * h * 4);
    ess_image_free(&img);

    /* No G channel: an error naming it. */
    const char *names2[] = {"R", "B"};
    write_exr_raw(path, w, h, 0, 0, 2, names2, f4, data, 0);
    assert_int_equal(ess_image_read(path, &img, &err), ESS_E_INPUT);
    assert_non_null(strstr(err.msg, "no G channel"));
    assert_null(img.rgba);
    free(data);
    unlink(path);
#endif
}

static void test_exr_corrupt(void **state)
{
    (void)state;
    if (!ess_image_have_exr()) skip();
    check_corruption("c.exr", 11);
    /* A PNG under an .exr name is not an EXR. */
    if (ess_image_have_png()) {
        ess_image img;
        ess_error err = {{0}};
        char png[2048], exr[2048];
        make_path(png, sizeof png, "real.png");
        make_path(exr, sizeof exr, "real.exr");
        random_image(&img, 4, 4, 3, 0, 1);
        assert_int_equal(ess_image_write(png, &img, &err), ESS_OK);
        ess_image_free(&img);
        assert_int_equal(rename(png, exr), 0);
        assert_int_equal(ess_image_read(exr, &img, &err), ESS_E_INPUT);
        assert_non_null(strstr(err.msg, exr));
        unlink(exr);
    }
}

/* ---- compare ------------------------------------------------------------ */

typedef struct {
    double rmse, max_abs, identical;
} ref_diff;

/* Channel-major brute force, independent of the library's pixel loop. */
static ref_diff compare_ref(const ess_image *a, const ess_image *b)
{
    size_t np = (size_t)a->width * a->height;
    double sum = 0, mx = 0;
    for (int c = 0; c < 4; c++)
        for (size_t p = 0; p < np; p++) {
            double d = fabs(clamp01_ref(a->rgba[4 * p + c]) - clamp01_ref(b->rgba[4 * p + c]));
            sum += d * d;
            if (d > mx) mx = d;
        }
    size_t same = 0;
    for (size_t p = 0; p < np; p++) {
        int eq = 1;
        for (int c = 0; c < 4; c++)
            if (clamp01_ref(a->rgba[4 * p + c]) != clamp01_ref(b->rgba[4 * p + c])) eq = 0;
        same += (size_t)eq;
    }
    ref_diff r = {sqrt(sum / (4.0 * (double)np)), mx, (double)same / (double)np};
    return r;
}

static void test_compare_bruteforce(void **state)
{
    (void)state;
    uint64_t s = 31337;
    for (int trial = 0; trial < 40; trial++) {
        uint32_t w = 1 + (uint32_t)(rng_next(&s) % 40), h = 1 + (uint32_t)(rng_next(&s) % 40);
        ess_image a, b;
        random_image(&a, w, h, rng_next(&s), -0.5f, 1.5f);
        assert_int_equal(ess_image_alloc(&b, w, h, NULL), ESS_OK);
        for (size_t i = 0; i < (size_t)w * h * 4; i++) {
            uint64_t r = rng_next(&s) % 8;
            float v = a.rgba[i];
            if (r == 0) v = rng_unit(&s) * 2.0f - 0.5f;          /* unrelated */
            else if (r == 1) v += (rng_unit(&s) - 0.5f) * 0.01f; /* close */
            else if (r == 2 && v > 1.0f) v = 1.0f + rng_unit(&s); /* equal after clamping */
            else if (r == 3) v = NAN;
            b.rgba[i] = v;
        }
        if (trial % 5 == 0) memcpy(b.rgba, a.rgba, sizeof(float) * w * 4);   /* an identical row */
        ess_image_diff d;
        ess_error err = {{0}};
        assert_int_equal(ess_image_compare(&a, &b, &d, &err), ESS_OK);
        ref_diff r = compare_ref(&a, &b);
        assert_true(fabs(d.rmse - r.rmse) <= 1e-12 * (1.0 + r.rmse));
        assert_true(d.max_abs == r.max_abs);
        assert_true(d.identical_fraction == r.identical);
        if (r.rmse > 0) assert_true(fabs(d.psnr - 20.0 * log10(1.0 / r.rmse)) < 1e-9);
        else assert_true(isinf(d.psnr));
        /* Symmetric. */
        ess_image_diff e;
        assert_int_equal(ess_image_compare(&b, &a, &e, &err), ESS_OK);
        assert_true(e.max_abs == d.max_abs && e.identical_fraction == d.identical_fraction);
        ess_image_free(&a);
        ess_image_free(&b);
    }
}

static void test_compare_identical_and_mismatch(void **state)
{
    (void)state;
    ess_image a, b;
    ess_error err = {{0}};
    random_image(&a, 9, 4, 8, -1.0f, 2.0f);
    random_image(&b, 9, 4, 8, -1.0f, 2.0f);
    ess_image_diff d;
    assert_int_equal(ess_image_compare(&a, &b, &d, &err), ESS_OK);
    assert_true(d.rmse == 0.0);
    assert_true(d.max_abs == 0.0);
    assert_true(d.identical_fraction == 1.0);
    assert_true(isinf(d.psnr) && d.psnr > 0);

    /* One channel of one pixel differs by exactly 0.5. */
    a.rgba[4 * 5 + 2] = 0.25f;
    b.rgba[4 * 5 + 2] = 0.75f;
    assert_int_equal(ess_image_compare(&a, &b, &d, &err), ESS_OK);
    assert_true(d.max_abs == 0.5);
    assert_true(fabs(d.identical_fraction - 35.0 / 36.0) < 1e-15);
    assert_true(fabs(d.rmse - sqrt(0.25 / (36.0 * 4))) < 1e-15);

    ess_image c;
    random_image(&c, 4, 9, 8, 0, 1);
    assert_int_equal(ess_image_compare(&a, &c, &d, &err), ESS_E_INPUT);
    assert_non_null(strstr(err.msg, "9x4"));
    assert_non_null(strstr(err.msg, "4x9"));
    ess_image_free(&a);
    ess_image_free(&b);
    ess_image_free(&c);
}

/* Runs `essbench compare` in-process with stdout and stderr captured. */
static int run_compare(int argc, const char **argv, char *out, size_t outsz, char *errout, size_t errsz)
{
    char opath[2048], epath[2048];
    make_path(opath, sizeof opath, "stdout.txt");
    make_path(epath, sizeof epath, "stderr.txt");
    fflush(stdout);
    fflush(stderr);
    int so = dup(1), se = dup(2);
    int fo = open(opath, O_WRONLY | O_CREAT | O_TRUNC, 0644), fe = open(epath, O_WRONLY | O_CREAT | O_TRUNC, 0644);
    assert_true(so >= 0 && se >= 0 && fo >= 0 && fe >= 0);
    dup2(fo, 1);
    dup2(fe, 2);
    int rc = ess_cmd_compare(argc, (char **)argv);
    fflush(stdout);
    fflush(stderr);
    dup2(so, 1);
    dup2(se, 2);
    close(so);
    close(se);
    close(fo);
    close(fe);
    size_t n;
    unsigned char *b = slurp(opath, &n);
    snprintf(out, outsz, "%.*s", (int)n, (const char *)b);
    free(b);
    b = slurp(epath, &n);
    snprintf(errout, errsz, "%.*s", (int)n, (const char *)b);
    free(b);
    unlink(opath);
    unlink(epath);
    return rc;
}

static void test_compare_command(void **state)
{
    (void)state;
    char out[4096], errs[4096];
    const char *help[] = {"compare", "--help"};
    assert_int_equal(run_compare(2, help, out, sizeof out, errs, sizeof errs), 0);
    assert_non_null(strstr(out, "null"));
    const char *none[] = {"compare"};
    assert_int_equal(run_compare(1, none, out, sizeof out, errs, sizeof errs), 1);
    assert_string_equal(out, "");
    const char *one[] = {"compare", "a.png"};
    assert_int_equal(run_compare(2, one, out, sizeof out, errs, sizeof errs), 1);
    const char *three[] = {"compare", "a.png", "b.png", "c.png"};
    assert_int_equal(run_compare(4, three, out, sizeof out, errs, sizeof errs), 1);
    const char *opt[] = {"compare", "--bogus", "a.png", "b.png"};
    assert_int_equal(run_compare(4, opt, out, sizeof out, errs, sizeof errs), 1);
    assert_non_null(strstr(errs, "--bogus"));

    if (!ess_image_have_png()) {
        const char *nopng[] = {"compare", "a.png", "b.png"};
        assert_int_equal(run_compare(3, nopng, out, sizeof out, errs, sizeof errs), 1);
        assert_non_null(strstr(errs, "built without PNG support"));
    }
    if (!ess_image_have_png() || !ess_image_have_exr()) skip();
    char pa[2048], pb[2048], pc[2048];
    make_path(pa, sizeof pa, "a.png");
    make_path(pb, sizeof pb, "b.exr");
    make_path(pc, sizeof pc, "c.exr");
    ess_image a, c;
    ess_error err = {{0}};
    random_image(&a, 6, 5, 4, 0, 1);
    assert_int_equal(ess_image_write(pa, &a, &err), ESS_OK);
    /* The EXR holds exactly what the PNG reads back: identical. */
    ess_image back;
    assert_int_equal(ess_image_read(pa, &back, &err), ESS_OK);
    assert_int_equal(ess_image_write(pb, &back, &err), ESS_OK);
    const char *same[] = {"compare", pa, pb};
    assert_int_equal(run_compare(3, same, out, sizeof out, errs, sizeof errs), 0);
    assert_non_null(strstr(out, "\"rmse\": 0,"));
    assert_non_null(strstr(out, "\"psnr\": null,"));
    assert_non_null(strstr(out, "\"identical_fraction\": 1,"));
    assert_non_null(strstr(out, "\"width\": 6, \"height\": 5}"));

    /* A different image: the printed numbers are the library's. */
    back.rgba[7] = 0.0f;
    back.rgba[8] = 1.0f;
    assert_int_equal(ess_image_write(pb, &back, &err), ESS_OK);
    ess_image_diff d;
    ess_image ra;
    assert_int_equal(ess_image_read(pa, &ra, &err), ESS_OK);
    assert_int_equal(ess_image_compare(&ra, &back, &d, &err), ESS_OK);
    assert_int_equal(run_compare(3, same, out, sizeof out, errs, sizeof errs), 0);
    double rmse, psnr, mx, idf;
    unsigned w, h;
    assert_int_equal(sscanf(out, "{\"rmse\": %lf, \"psnr\": %lf, \"max_abs\": %lf, \"identical_fraction\": %lf, "
                                 "\"width\": %u, \"height\": %u}",
                            &rmse, &psnr, &mx, &idf, &w, &h),
                     6);
    assert_true(fabs(rmse - d.rmse) <= 1e-9 * d.rmse);
    assert_true(fabs(psnr - d.psnr) <= 1e-9 * fabs(d.psnr));
    assert_true(fabs(mx - d.max_abs) <= 1e-9);
    assert_true(fabs(idf - d.identical_fraction) <= 1e-9);
    assert_true(d.rmse > 0 && idf < 1.0);
    ess_image_free(&ra);

    /* Size mismatch and a missing file: exit 2, naming the files. */
    random_image(&c, 5, 6, 4, 0, 1);
    assert_int_equal(ess_image_write(pc, &c, &err), ESS_OK);
    const char *mism[] = {"compare", pa, pc};
    assert_int_equal(run_compare(3, mism, out, sizeof out, errs, sizeof errs), 2);
    assert_non_null(strstr(errs, "6x5"));
    assert_non_null(strstr(errs, "5x6"));
    assert_string_equal(out, "");
    unlink(pc);
    const char *gone[] = {"compare", pa, pc};
    assert_int_equal(run_compare(3, gone, out, sizeof out, errs, sizeof errs), 2);
    assert_non_null(strstr(errs, pc));
    ess_image_free(&a);
    ess_image_free(&c);
    ess_image_free(&back);
    unlink(pa);
    unlink(pb);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_alloc),
        cmocka_unit_test(test_extensions),
        cmocka_unit_test(test_write_missing_dir),
        cmocka_unit_test(test_read_missing_and_garbage),
        cmocka_unit_test(test_png_roundtrip),
        cmocka_unit_test(test_png_other_types),
        cmocka_unit_test(test_png_corrupt),
        cmocka_unit_test(test_exr_roundtrip),
        cmocka_unit_test(test_exr_foreign_files),
        cmocka_unit_test(test_exr_corrupt),
        cmocka_unit_test(test_compare_bruteforce),
        cmocka_unit_test(test_compare_identical_and_mismatch),
        cmocka_unit_test(test_compare_command),
    };
    return cmocka_run_group_tests(tests, setup, teardown);
}
