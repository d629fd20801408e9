/* Volumes: --dims parsing, voxel types, the file-name pattern, detached NRRD
 * headers, size checks, and the value-range scan against a brute-force
 * reference on seeded random data. */
#include <errno.h>
#include <ftw.h>
#include <math.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>
#include <cmocka.h>

#include "scratch_dir.h"

#include "essbench/volume.h"

/* ---- temp directory per test ---- */

static int setup(void **state) { return scratch_setup(state, "volume"); }

static const char *path_in(fixture *f, const char *name)
{
    snprintf(f->path, sizeof f->path, "%s/%s", f->dir, name);
    return f->path;
}

static const char *write_file(fixture *f, const char *name, const void *data, size_t len)
{
    const char *p = path_in(f, name);
    FILE *fp = fopen(p, "wb");
    assert_non_null(fp);
    if (len) assert_int_equal(fwrite(data, 1, len, fp), len);
    assert_int_equal(fclose(fp), 0);
    return p;
}

static const char *write_text(fixture *f, const char *name, const char *text)
{
    return write_file(f, name, text, strlen(text));
}

static void open_ok(const char *path, ess_volume *v)
{
    ess_volume_request req = { .path = path };
    ess_error err = { { 0 } };
    ess_status st = ess_volume_open(&req, v, &err);
    if (st != ESS_OK) print_error("unexpected failure: %s\n", err.msg);
    assert_int_equal(st, ESS_OK);
}

static ess_status open_fail(const char *path, ess_error *err)
{
    ess_volume_request req = { .path = path };
    ess_volume v;
    memset(err, 0, sizeof *err);
    ess_status st = ess_volume_open(&req, &v, err);
    assert_int_not_equal(st, ESS_OK);
    assert_null(v.data);   /* a failed open leaves a zeroed volume */
    return st;
}

static void assert_msg_has(const ess_error *err, const char *needle)
{
    if (!strstr(err->msg, needle))
        print_error("message '%s' lacks '%s'\n", err->msg, needle);
    assert_non_null(strstr(err->msg, needle));
}

/* ---- dims and types ---- */

static void test_dims_parse_good(void **state)
{
    (void)state;
    uint64_t d[3] = { 0, 0, 0 };
    assert_int_equal(ess_dims_parse("1x1x1", d), 0);
    assert_true(d[0] == 1 && d[1] == 1 && d[2] == 1);
    assert_int_equal(ess_dims_parse("256x128x7", d), 0);
    assert_true(d[0] == 256 && d[1] == 128 && d[2] == 7);
    assert_int_equal(ess_dims_parse("2048x2048x1920", d), 0);
    assert_true(d[0] * d[1] * d[2] == 8053063680ull);   /* > 2^32 */
    assert_int_equal(ess_dims_parse("65536x65536x65536", d), 0);
    assert_true(d[0] * d[1] * d[2] == (1ull << 48));
}

static void test_dims_parse_bad(void **state)
{
    (void)state;
    static const char *const bad[] = {
        "0x1x1", "1x0x1", "1x1x0", "65537x1x1", "1x65537x1", "1x1x65537", "1x2", "1x2x3x4",
        "-1x2x3", "+1x2x3", "1x-2x3", "axbxc", "", "x", "xx", "1xx3", "1x2x", "x1x2", " 1x2x3",
        "1x2x3 ", "1 x2x3", "1X2X3", "1.5x2x3", "99999999999999999999999x1x1", "1x2x3\n",
        "0x10x10",
    };
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        uint64_t d[3] = { 7, 7, 7 };
        if (ess_dims_parse(bad[i], d) == 0) print_error("accepted '%s'\n", bad[i]);
        assert_int_equal(ess_dims_parse(bad[i], d), -1);
        assert_true(d[0] == 7 && d[1] == 7 && d[2] == 7);   /* untouched on failure */
    }
    assert_int_equal(ess_dims_parse(NULL, NULL), -1);
}

static void test_voxel_types(void **state)
{
    (void)state;
    static const struct { const char *name; ess_voxel_type t; size_t size; } good[] = {
        { "uint8", ESS_VOXEL_U8, 1 },     { "uint16", ESS_VOXEL_U16, 2 },
        { "int16", ESS_VOXEL_I16, 2 },    { "float32", ESS_VOXEL_F32, 4 },
        { "float64", ESS_VOXEL_F64, 8 },  { "uchar", ESS_VOXEL_U8, 1 },
        { "unsigned char", ESS_VOXEL_U8, 1 }, { "unsigned short", ESS_VOXEL_U16, 2 },
        { "ushort", ESS_VOXEL_U16, 2 },   { "short", ESS_VOXEL_I16, 2 },
        { "float", ESS_VOXEL_F32, 4 },    { "double", ESS_VOXEL_F64, 8 },
    };
    for (size_t i = 0; i < sizeof good / sizeof good[0]; i++) {
        ess_voxel_type t = ESS_VOXEL_TYPE_COUNT;
        assert_int_equal(ess_voxel_type_parse(good[i].name, &t), 0);
        assert_int_equal(t, good[i].t);
        assert_int_equal(ess_voxel_size(t), good[i].size);
    }
    for (int t = 0; t < ESS_VOXEL_TYPE_COUNT; t++) {
        ess_voxel_type back;
        assert_int_equal(ess_voxel_type_parse(ess_voxel_type_name((ess_voxel_type)t), &back), 0);
        assert_int_equal(back, t);
    }
    assert_string_equal(ess_voxel_type_name(ESS_VOXEL_F32), "float32");
    static const char *const bad[] = { "int32", "uint32", "int8", "", "float16", "uint8 ", "block" };
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        ess_voxel_type t = ESS_VOXEL_F64;
        assert_int_equal(ess_voxel_type_parse(bad[i], &t), -1);
    }
    assert_int_equal(ess_voxel_type_parse(NULL, NULL), -1);
}

/* ---- file-name pattern ---- */

static void test_name_pattern(void **state)
{
    fixture *f = *state;
    uint8_t u8[4 * 3 * 2];
    for (size_t i = 0; i < sizeof u8; i++) u8[i] = (uint8_t)(10 + i);
    ess_volume v;
    open_ok(write_file(f, "aneurism_4x3x2_uint8.raw", u8, sizeof u8), &v);
    assert_true(v.dims[0] == 4 && v.dims[1] == 3 && v.dims[2] == 2);
    assert_int_equal(v.voxels, 24);
    assert_int_equal(v.type, ESS_VOXEL_U8);
    assert_true(v.value_min == 10.0 && v.value_max == 33.0);
    assert_true(v.spacing[0] == 1.0 && v.spacing[1] == 1.0 && v.spacing[2] == 1.0);
    assert_int_equal(((const uint8_t *)v.data)[5], 15);
    assert_non_null(strstr(v.path, "aneurism_4x3x2_uint8.raw"));
    ess_volume_close(&v);

    /* A name with underscores, float32. */
    float f32[3 * 2 * 2];
    for (size_t i = 0; i < 12; i++) f32[i] = (float)i - 5.5f;
    open_ok(write_file(f, "magnetic_reconnection_3x2x2_float32.raw", f32, sizeof f32), &v);
    assert_true(v.dims[0] == 3 && v.dims[1] == 2 && v.dims[2] == 2);
    assert_int_equal(v.type, ESS_VOXEL_F32);
    assert_true(v.value_min == -5.5 && v.value_max == 5.5);
    ess_volume_close(&v);

    /* The request wins over the name: the same 24 bytes as 2x3x2 uint16. */
    ess_volume_request req = { .path = path_in(f, "aneurism_4x3x2_uint8.raw"), .have_dims = 1,
                               .dims = { 2, 3, 2 }, .have_type = 1, .type = ESS_VOXEL_U16,
                               .have_spacing = 1, .spacing = { 0.5, 2, 3 } };
    ess_error err;
    assert_int_equal(ess_volume_open(&req, &v, &err), ESS_OK);
    assert_true(v.dims[0] == 2 && v.dims[1] == 3 && v.dims[2] == 2);
    assert_int_equal(v.type, ESS_VOXEL_U16);
    assert_true(v.spacing[0] == 0.5 && v.spacing[1] == 2.0 && v.spacing[2] == 3.0);
    assert_true(v.value_min == (double)(10 | 11 << 8));
    ess_volume_close(&v);

    /* Only the type given: dims still from the name (which says uint8:
     * 4x3x2 x 2 bytes does not match 24 bytes). */
    ess_volume_request req2 = { .path = path_in(f, "aneurism_4x3x2_uint8.raw"), .have_type = 1,
                                .type = ESS_VOXEL_U16 };
    assert_int_equal(ess_volume_open(&req2, &v, &err), ESS_E_INPUT);
    assert_msg_has(&err, "48");

    /* Names that do not match the pattern leave no dims. */
    static const char *const nomatch[] = { "foo_4x3_uint8.raw", "foo_4x3x2_int32.raw",
                                           "_4x3x2_uint8.raw", "foo_4x3x2_uint8.dat",
                                           "foo4x3x2uint8.raw", "foo_0x3x2_uint8.raw" };
    for (size_t i = 0; i < sizeof nomatch / sizeof nomatch[0]; i++) {
        write_file(f, nomatch[i], u8, sizeof u8);
        assert_int_equal(open_fail(path_in(f, nomatch[i]), &err), ESS_E_INPUT);
        assert_msg_has(&err, "no dimensions");
    }
}

/* ---- NRRD ---- */

static void test_nrrd_spacings_data_file(void **state)
{
    fixture *f = *state;
    char sub[4096];
    snprintf(sub, sizeof sub, "%s/sub", f->dir);
    assert_int_equal(mkdir(sub, 0700), 0);
    uint16_t d[5 * 4 * 3];
    for (size_t i = 0; i < 60; i++) d[i] = (uint16_t)(1000 + 37 * i);
    write_file(f, "sub/vol.raw", d, sizeof d);
    const char *h = write_text(f, "vol.nhdr",
                               "NRRD0004\n"
                               "# a comment\n"
                               "type: unsigned short\n"
                               "dimension: 3\n"
                               "sizes: 5 4 3\n"
                               "spacings: 0.5 1.25 2\n"
                               "endian: little\n"
                               "encoding: raw\n"
                               "content: test:=not a key\n"
                               "my key:=my value\n"
                               "data file: sub/vol.raw\n");
    ess_volume v;
    open_ok(h, &v);
    assert_true(v.dims[0] == 5 && v.dims[1] == 4 && v.dims[2] == 3);
    assert_int_equal(v.type, ESS_VOXEL_U16);
    assert_true(v.spacing[0] == 0.5 && v.spacing[1] == 1.25 && v.spacing[2] == 2.0);
    assert_true(v.value_min == 1000.0 && v.value_max == 1000.0 + 37.0 * 59);
    assert_int_equal(((const uint16_t *)v.data)[59], d[59]);
    ess_volume_close(&v);
    assert_null(v.data);
    assert_int_equal(v.voxels, 0);

    /* Absolute data file, CRLF line ends, byte skip. */
    uint8_t skip_data[8 + 8];
    memset(skip_data, 0xEE, 8);
    for (int i = 0; i < 8; i++) skip_data[8 + i] = (uint8_t)(i + 1);
    const char *raw = write_file(f, "skip.bin", skip_data, sizeof skip_data);
    char hdr[8192];
    snprintf(hdr, sizeof hdr, "NRRD0005\r\ntype: uchar\r\nsizes: 2 2 2\r\nbyte skip: 8\r\n"
             "endian: big\r\nencoding: raw\r\ndata file: %s\r\n", raw);
    open_ok(write_text(f, "skip.nhdr", hdr), &v);   /* big endian is moot for bytes */
    assert_true(v.value_min == 1.0 && v.value_max == 8.0);
    ess_volume_close(&v);
}

static void test_nrrd_space_directions(void **state)
{
    fixture *f = *state;
    float d[2 * 2 * 2] = { 1, 2, 3, 4, 5, 6, 7, 8 };
    write_file(f, "v.raw", d, sizeof d);
    ess_volume v;
    open_ok(write_text(f, "a.nhdr", "NRRD0004\ntype: float\nsizes: 2 2 2\n"
                                    "space: right-anterior-superior\n"
                                    "space directions: (2,0,0) (0,3,0) (0,0,4)\n"
                                    "encoding: raw\nendian: little\ndata file: v.raw\n"), &v);
    assert_true(v.spacing[0] == 2.0 && v.spacing[1] == 3.0 && v.spacing[2] == 4.0);
    ess_volume_close(&v);
    /* Rotated axes and spaces inside the vectors: take the lengths. */
    open_ok(write_text(f, "b.nhdr", "NRRD0004\ntype: float\nsizes: 2 2 2\n"
                                    "space directions: (3,4,0) (0, 0, 1) ( 0 , 1.5 , 0 )\n"
                                    "encoding: raw\ndata file: v.raw\n"), &v);
    assert_true(fabs(v.spacing[0] - 5.0) < 1e-12);
    assert_true(v.spacing[1] == 1.0 && v.spacing[2] == 1.5);
    assert_true(v.value_min == 1.0 && v.value_max == 8.0);
    ess_volume_close(&v);
    /* A zero vector is no spacing. */
    ess_error err;
    write_text(f, "c.nhdr", "NRRD0004\ntype: float\nsizes: 2 2 2\n"
                            "space directions: (0,0,0) (0,1,0) (0,0,1)\ndata file: v.raw\n");
    assert_int_equal(open_fail(path_in(f, "c.nhdr"), &err), ESS_E_INPUT);
    assert_msg_has(&err, "c.nhdr:4:");
    write_text(f, "d.nhdr", "NRRD0004\ntype: float\nsizes: 2 2 2\n"
                            "space directions: (1,0,0) (0,1,0 (0,0,1)\ndata file: v.raw\n");
    assert_int_equal(open_fail(path_in(f, "d.nhdr"), &err), ESS_E_INPUT);
    assert_msg_has(&err, "d.nhdr:4:");
}

static void test_nrrd_sibling(void **state)
{
    fixture *f = *state;
    int16_t d[3 * 1 * 2] = { -7, 3, 300, -32768, 32767, 0 };
    write_file(f, "plain.raw", d, sizeof d);
    write_text(f, "plain.nhdr", "NRRD0004\ntype: short\nsizes: 3 1 2\nspacings: 1 2 3\n"
                                "encoding: raw\nendian: little\n");
    ess_volume v;
    open_ok(path_in(f, "plain.raw"), &v);
    assert_true(v.dims[0] == 3 && v.dims[1] == 1 && v.dims[2] == 2);
    assert_int_equal(v.type, ESS_VOXEL_I16);
    assert_true(v.value_min == -32768.0 && v.value_max == 32767.0);
    assert_true(v.spacing[2] == 3.0);
    ess_volume_close(&v);

    /* Name pattern for dims and type, sibling header for the spacing, and
     * the request's spacing above both. */
    uint8_t b[8] = { 0 };
    write_file(f, "cube_2x2x2_uint8.raw", b, sizeof b);
    write_text(f, "cube_2x2x2_uint8.nhdr", "NRRD0004\ntype: uchar\nsizes: 9 9 9\n"
                                           "spacings: 0.25 0.5 0.75\n");
    open_ok(path_in(f, "cube_2x2x2_uint8.raw"), &v);
    assert_true(v.dims[0] == 2 && v.dims[1] == 2 && v.dims[2] == 2);   /* name wins */
    assert_true(v.spacing[0] == 0.25 && v.spacing[2] == 0.75);
    assert_true(v.value_min == 0.0 && v.value_max == 0.0);
    ess_volume_close(&v);
    ess_volume_request req = { .path = path_in(f, "cube_2x2x2_uint8.raw"), .have_spacing = 1,
                               .spacing = { 4, 5, 6 } };
    ess_error err;
    assert_int_equal(ess_volume_open(&req, &v, &err), ESS_OK);
    assert_true(v.spacing[0] == 4.0 && v.spacing[1] == 5.0 && v.spacing[2] == 6.0);
    ess_volume_close(&v);
}

static void test_nrrd_rejects(void **state)
{
    fixture *f = *state;
    uint16_t d[8] = { 0 };
    write_file(f, "d.raw", d, sizeof d);
    static const struct { const char *text; const char *needle; } bad[] = {
        { "NRRD0004\ntype: ushort\nsizes: 2 2 2\nencoding: gzip\ndata file: d.raw\n", ":4:" },
        { "NRRD0004\ntype: ushort\nsizes: 2 2 2\nencoding: gzip\ndata file: d.raw\n", "gzip" },
        { "NRRD0004\ntype: ushort\nsizes: 2 2 2\nencoding: ascii\ndata file: d.raw\n", "ascii" },
        { "NRRD0004\nendian: big\ntype: ushort\nsizes: 2 2 2\ndata file: d.raw\n", ":2:" },
        { "NRRD0004\ntype: ushort\nendian: big\nsizes: 2 2 2\ndata file: d.raw\n", "big" },
        { "NRRD0004\ntype: ushort\nsizes 2 2 2\ndata file: d.raw\n", ":3:" },
        { "NRRD0004\ntype: int\nsizes: 2 2 2\ndata file: d.raw\n", "unknown NRRD type 'int'" },
        { "NRRD0004\ntype: block\nsizes: 2 2 2\ndata file: d.raw\n", ":2:" },
        { "NRRX0004\ntype: ushort\nsizes: 2 2 2\ndata file: d.raw\n", ":1:" },
        { "", ":1:" },
        { "NRRD0004\ntype: ushort\nsizes: 2 2\ndata file: d.raw\n", ":3:" },
        { "NRRD0004\ntype: ushort\nsizes: 2 2 0\ndata file: d.raw\n", ":3:" },
        { "NRRD0004\ntype: ushort\nsizes: 2 2 x\ndata file: d.raw\n", ":3:" },
        { "NRRD0004\ndimension: 4\ntype: ushort\nsizes: 2 2 2\ndata file: d.raw\n", ":2:" },
        { "NRRD0004\ntype: ushort\nsizes: 2 2 2\nspacings: 1 -1 1\ndata file: d.raw\n", ":4:" },
        { "NRRD0004\ntype: ushort\nsizes: 2 2 2\nspacings: 1 1\ndata file: d.raw\n", ":4:" },
        { "NRRD0004\ntype: ushort\nsizes: 2 2 2\ndata file: LIST\n", ":4:" },
        { "NRRD0004\ntype: ushort\nsizes: 2 2 2\ndata file: d%03d.raw 1 9 1\n", ":4:" },
        { "NRRD0004\ntype: ushort\nsizes: 2 2 2\n", "data file" },
        { "NRRD0004\ntype: ushort\nsizes: 2 2 2\ndata file: missing.raw\n", "cannot open" },
        { "NRRD0004\ntype: ushort\nsizes: 2 2 1\ndata file: d.raw\n", "16 bytes" },
    };
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        ess_error err;
        const char *h = write_text(f, "bad.nhdr", bad[i].text);
        assert_int_equal(open_fail(h, &err), ESS_E_INPUT);
        if (!strstr(err.msg, bad[i].needle)) print_error("case %zu\n", i);
        assert_msg_has(&err, bad[i].needle);
    }
    /* A broken sibling header is reported, not silently ignored. */
    write_text(f, "d.nhdr", "NRRD0004\ntype: ushort\nsizes: 2 2 2\nencoding: bzip2\n");
    ess_error err;
    assert_int_equal(open_fail(path_in(f, "d.raw"), &err), ESS_E_INPUT);
    assert_msg_has(&err, "d.nhdr:4:");
}

/* ---- size and open errors ---- */

static void test_size_mismatch(void **state)
{
    fixture *f = *state;
    uint8_t b[10] = { 0 };
    ess_error err;
    write_file(f, "s_2x2x2_uint16.raw", b, sizeof b);
    assert_int_equal(open_fail(path_in(f, "s_2x2x2_uint16.raw"), &err), ESS_E_INPUT);
    assert_msg_has(&err, "10 bytes");
    assert_msg_has(&err, "16 bytes");
    /* 64-bit arithmetic: 2048x2048x1920 uint8 is 8053063680 bytes. */
    write_file(f, "big_2048x2048x1920_uint8.raw", b, sizeof b);
    assert_int_equal(open_fail(path_in(f, "big_2048x2048x1920_uint8.raw"), &err), ESS_E_INPUT);
    assert_msg_has(&err, "8053063680");
    /* Empty file. */
    write_file(f, "e_1x1x1_uint8.raw", b, 0);
    assert_int_equal(open_fail(path_in(f, "e_1x1x1_uint8.raw"), &err), ESS_E_INPUT);
    assert_msg_has(&err, "0 bytes");
}

static void test_open_errors(void **state)
{
    fixture *f = *state;
    ess_error err;
    const char *p = path_in(f, "absent_2x2x2_uint8.raw");
    assert_int_equal(open_fail(p, &err), ESS_E_INPUT);
    assert_msg_has(&err, "cannot open '");
    assert_msg_has(&err, "absent_2x2x2_uint8.raw");
    assert_msg_has(&err, strerror(ENOENT));

    uint8_t b[8] = { 0 };
    write_file(f, "nodims.raw", b, sizeof b);
    assert_int_equal(open_fail(path_in(f, "nodims.raw"), &err), ESS_E_INPUT);
    assert_msg_has(&err, "no dimensions");
    /* Dims but no type. */
    ess_volume_request req = { .path = path_in(f, "nodims.raw"), .have_dims = 1,
                               .dims = { 2, 2, 2 } };
    ess_volume v;
    assert_int_equal(ess_volume_open(&req, &v, &err), ESS_E_INPUT);
    assert_msg_has(&err, "no voxel type");
    req.have_type = 1;
    req.type = ESS_VOXEL_U8;
    assert_int_equal(ess_volume_open(&req, &v, &err), ESS_OK);
    ess_volume_close(&v);
    /* A directory is not a volume. */
    char sub[4096];
    snprintf(sub, sizeof sub, "%s/dir_2x2x2_uint8.raw", f->dir);
    assert_int_equal(mkdir(sub, 0700), 0);
    assert_int_equal(open_fail(sub, &err), ESS_E_INPUT);
    assert_msg_has(&err, "not a regular file");
    ess_volume_close(NULL);   /* harmless */
}

/* ---- value range ---- */

static uint64_t rng_state;
static uint64_t rng(void)
{
    /* splitmix64: fixed seeds, same data on every run */
    uint64_t z = (rng_state += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
}

static void test_range_nonfinite(void **state)
{
    fixture *f = *state;
    float d[2 * 3 * 2] = { 3.0f, NAN, -2.5f, INFINITY, 7.25f, -INFINITY,
                           0.0f, -NAN, 1e30f, -1e30f, 4.0f, 5.0f };
    ess_volume v;
    open_ok(write_file(f, "nf_2x3x2_float32.raw", d, sizeof d), &v);
    assert_true(v.value_min == (double)-1e30f && v.value_max == (double)1e30f);
    assert_int_equal(v.nonfinite, 4);
    ess_volume_close(&v);

    double g[5] = { NAN, INFINITY, -INFINITY, NAN, NAN };
    uint64_t dims[3] = { 5, 1, 1 };
    ess_error err;
    assert_int_equal(ess_volume_wrap(g, dims, ESS_VOXEL_F64, NULL, &v, &err), ESS_OK);
    assert_true(v.value_min == 0.0 && v.value_max == 0.0);
    assert_int_equal(v.nonfinite, 5);
    assert_true(v.data == g);   /* no copy */
    assert_true(v.spacing[0] == 1.0);
    ess_volume_close(&v);

    g[3] = -3.5;
    assert_int_equal(ess_volume_wrap(g, dims, ESS_VOXEL_F64, NULL, &v, &err), ESS_OK);
    assert_true(v.value_min == -3.5 && v.value_max == -3.5);
    assert_int_equal(v.nonfinite, 4);
    ess_volume_close(&v);

    float h[5] = { NAN, -INFINITY, NAN, INFINITY, NAN };
    assert_int_equal(ess_volume_wrap(h, dims, ESS_VOXEL_F32, NULL, &v, &err), ESS_OK);
    assert_true(v.value_min == 0.0 && v.value_max == 0.0);
    assert_int_equal(v.nonfinite, 5);
    ess_volume_close(&v);

    /* Integers have no non-finite values. */
    uint8_t b[5] = { 9, 200, 3, 3, 255 };
    assert_int_equal(ess_volume_wrap(b, dims, ESS_VOXEL_U8, NULL, &v, &err), ESS_OK);
    assert_true(v.value_min == 3.0 && v.value_max == 255.0 && v.nonfinite == 0);
    ess_volume_close(&v);
}

/* Brute-force reference through the public per-voxel accessor. */
static void reference_range(const ess_volume *v, double *lo, double *hi, uint64_t *bad)
{
    double mn = INFINITY, mx = -INFINITY;
    uint64_t nb = 0;
    for (uint64_t i = 0; i < v->voxels; i++) {
        double x;
        switch (v->type) {
        case ESS_VOXEL_U8: x = ((const uint8_t *)v->data)[i]; break;
        case ESS_VOXEL_U16: x = ((const uint16_t *)v->data)[i]; break;
        case ESS_VOXEL_I16: x = ((const int16_t *)v->data)[i]; break;
        case ESS_VOXEL_F32: x = ((const float *)v->data)[i]; break;
        default: x = ((const double *)v->data)[i]; break;
        }
        if (!isfinite(x)) { nb++; continue; }
        if (x < mn) mn = x;
        if (x > mx) mx = x;
    }
    if (nb == v->voxels) mn = mx = 0.0;
    *lo = mn;
    *hi = mx;
    *bad = nb;
}

static void fill_random(void *buf, ess_voxel_type t, uint64_t n, int with_nonfinite)
{
    for (uint64_t i = 0; i < n; i++) {
        uint64_t r = rng();
        switch (t) {
        case ESS_VOXEL_U8: ((uint8_t *)buf)[i] = (uint8_t)(40 + r % 150); break;
        case ESS_VOXEL_U16: ((uint16_t *)buf)[i] = (uint16_t)(300 + r % 60000); break;
        case ESS_VOXEL_I16: ((int16_t *)buf)[i] = (int16_t)((int)(r % 60001) - 30000); break;
        case ESS_VOXEL_F32: {
            float x = (float)((double)(r >> 11) / 9007199254740992.0 * 2e6 - 1e6);
            if (with_nonfinite && r % 97 == 0) x = (r & 1) ? NAN : -INFINITY;
            ((float *)buf)[i] = x;
            break;
        }
        default: {
            double x = ((double)(r >> 11) / 9007199254740992.0 - 0.5) * 1e-3;
            if (with_nonfinite && r % 89 == 0) x = (r & 1) ? INFINITY : NAN;
            ((double *)buf)[i] = x;
            break;
        }
        }
    }
}

static void test_range_random(void **state)
{
    fixture *f = *state;
    const uint64_t dims[3] = { 67, 45, 33 };   /* ~100k voxels: several threads' chunks */
    const uint64_t n = dims[0] * dims[1] * dims[2];
    void *buf = malloc(n * 8);
    assert_non_null(buf);
    for (int t = 0; t < ESS_VOXEL_TYPE_COUNT; t++) {
        for (int nf = 0; nf < 2; nf++) {
            rng_state = 1234u + 17u * (unsigned)t + (unsigned)nf;
            fill_random(buf, (ess_voxel_type)t, n, nf);
            ess_volume v;
            ess_error err;
            double sp[3] = { 1, 1, 1 };
            assert_int_equal(ess_volume_wrap(buf, dims, (ess_voxel_type)t, sp, &v, &err), ESS_OK);
            double lo, hi;
            uint64_t bad;
            reference_range(&v, &lo, &hi, &bad);
            assert_true(v.value_min == lo);
            assert_true(v.value_max == hi);
            assert_int_equal(v.nonfinite, bad);
            if (nf && t >= ESS_VOXEL_F32) assert_true(bad > 0);
            ess_volume_close(&v);

            /* The same bytes through a mapped file. */
            char name[64];
            snprintf(name, sizeof name, "r%d_67x45x33_%s.raw", nf,
                     ess_voxel_type_name((ess_voxel_type)t));
            open_ok(write_file(f, name, buf, n * ess_voxel_size((ess_voxel_type)t)), &v);
            assert_int_equal(v.type, t);
            assert_true(v.value_min == lo && v.value_max == hi && v.nonfinite == bad);
            assert_int_equal(memcmp(v.data, buf, n * ess_voxel_size((ess_voxel_type)t)), 0);
            ess_volume_close(&v);
        }
    }
    free(buf);
}

static void test_wrap_rejects(void **state)
{
    (void)state;
    ess_volume v;
    ess_error err;
    uint8_t b[4] = { 0 };
    uint64_t good[3] = { 2, 2, 1 }, zero[3] = { 2, 0, 1 };
    double badsp[3] = { 1, 0, 1 };
    assert_int_not_equal(ess_volume_wrap(NULL, good, ESS_VOXEL_U8, NULL, &v, &err), ESS_OK);
    assert_int_not_equal(ess_volume_wrap(b, zero, ESS_VOXEL_U8, NULL, &v, &err), ESS_OK);
    assert_int_not_equal(ess_volume_wrap(b, good, ESS_VOXEL_TYPE_COUNT, NULL, &v, &err), ESS_OK);
    assert_int_not_equal(ess_volume_wrap(b, good, ESS_VOXEL_U8, badsp, &v, &err), ESS_OK);
    assert_int_equal(ess_volume_wrap(b, good, ESS_VOXEL_U8, NULL, &v, &err), ESS_OK);
    assert_int_equal(v.voxels, 4);
    ess_volume_close(&v);
    assert_null(v.data);
    assert_int_equal(v.dims[0], 0);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_dims_parse_good),
        cmocka_unit_test(test_dims_parse_bad),
        cmocka_unit_test(test_voxel_types),
        cmocka_unit_test_setup_teardown(test_name_pattern, setup, teardown),
        cmocka_unit_test_setup_teardown(test_nrrd_spacings_data_file, setup, teardown),
        cmocka_unit_test_setup_teardown(test_nrrd_space_directions, setup, teardown),
        cmocka_unit_test_setup_teardown(test_nrrd_sibling, setup, teardown),
        cmocka_unit_test_setup_teardown(test_nrrd_rejects, setup, teardown),
        cmocka_unit_test_setup_teardown(test_size_mismatch, setup, teardown),
        cmocka_unit_test_setup_teardown(test_open_errors, setup, teardown),
        cmocka_unit_test_setup_teardown(test_range_nonfinite, setup, teardown),
        cmocka_unit_test_setup_teardown(test_range_random, setup, teardown),
        cmocka_unit_test(test_wrap_rejects),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
