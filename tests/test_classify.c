/* Classification on the OpenMP backend against a brute-force reference: a
 * triple loop over each voxel's clamped 3x3x3 neighbourhood, and an
 * independent test of "alpha > 0 somewhere on [min, max]" (interpolated
 * alpha at both ends, or any table entry strictly inside).
 *
 * omp_classify_bricks (the plugin's brick flags at any edge B, which the
 * LBVH uses without a mask) is private to the plugin, so its file is
 * compiled in here with volume.c, which sets up its context. */
#include "support.h"

#include <omp.h>

#include "essbench/classify.h"

#include "../src/backend_omp/classify.c"
#include "../src/backend_omp/volume.c"

/* The one function of backend.c that the two files call. */
double omp_now_ms(void) { return 0.0; }

static void check_case(const uint64_t dims[3], ess_voxel_type type, test_pattern pat, uint64_t seed, int nan_holes)
{
    const ess_backend_v1 *be = load_backend("omp");
    assert_non_null(be);
    void *buf = make_voxels(dims, type, pat, seed);
    uint64_t n = dims[0] * dims[1] * dims[2];
    if (nan_holes && type == ESS_VOXEL_F32)
        for (uint64_t i = 0; i < n; i += 7) ((float *)buf)[i] = (i % 21 == 0) ? INFINITY : NAN;
    ess_volume vol;
    wrap_volume(buf, dims, type, &vol);
    for (int t = 0; t < 3; t++) {
        ess_tf tf;
        double lo = vol.value_min, hi = vol.value_max > vol.value_min ? vol.value_max : vol.value_min + 1;
        make_tf(lo, hi, seed * 31 + t, t != 0, &tf);
        void *ctx = open_ctx(be, &vol, &tf, ESS_FILTER_SW);
        uint8_t *mask = malloc(n);
        ess_classify_result res;
        ess_error err;
        assert_int_equal(be->classify(ctx, mask, &res, NULL, &err), ESS_OK);
        uint64_t ref_count;
        uint8_t *ref = ref_occupancy(&vol, &tf, &ref_count);
        assert_int_equal(res.occupied_voxels, ref_count);
        assert_memory_equal(mask, ref, n);
        /* bricks: brute force over 8^3 blocks of the reference mask */
        uint64_t bricks = 0, nb = 0;
        for (uint64_t bz = 0; bz < dims[2]; bz += 8)
            for (uint64_t by = 0; by < dims[1]; by += 8)
                for (uint64_t bx = 0; bx < dims[0]; bx += 8) {
                    int any = 0;
                    nb++;
                    for (uint64_t z = bz; z < bz + 8 && z < dims[2]; z++)
                        for (uint64_t y = by; y < by + 8 && y < dims[1]; y++)
                            for (uint64_t x = bx; x < bx + 8 && x < dims[0]; x++)
                                any |= ref[x + dims[0] * (y + dims[1] * z)];
                    bricks += (uint64_t)any;
                }
        assert_int_equal(res.nonempty_bricks, bricks);
        assert_int_equal(res.bricks, nb);
        free(ref);
        free(mask);
        be->destroy(ctx);
        ess_tf_free(&tf);
    }
    ess_volume_close(&vol);
    free(buf);
}

static void test_odd_sizes(void **state)
{
    (void)state;
    const uint64_t sizes[][3] = {{1, 1, 1}, {7, 13, 5}, {33, 17, 65}, {2, 1, 9}, {16, 16, 17}};
    for (size_t i = 0; i < sizeof sizes / sizeof sizes[0]; i++) {
        check_case(sizes[i], ESS_VOXEL_U8, PATTERN_NOISE, 100 + i, 0);
        check_case(sizes[i], ESS_VOXEL_F32, PATTERN_BLOBS, 200 + i, 0);
    }
}

static void test_types(void **state)
{
    (void)state;
    const uint64_t d[3] = {19, 11, 23};
    check_case(d, ESS_VOXEL_U16, PATTERN_BLOBS, 7, 0);
    check_case(d, ESS_VOXEL_I16, PATTERN_NOISE, 8, 0);
    check_case(d, ESS_VOXEL_F64, PATTERN_SHELL, 9, 0);
}

static void test_nonfinite(void **state)
{
    (void)state;
    const uint64_t d[3] = {21, 9, 14};
    check_case(d, ESS_VOXEL_F32, PATTERN_NOISE, 11, 1);
}

/* A TF whose only visible part is a spike strictly between two integer
 * voxel values: no voxel hits it, but neighbours on both sides of it make
 * their regions occupied (interpolation passes through the spike). */
static void test_spike_between_values(void **state)
{
    (void)state;
    const ess_backend_v1 *be = load_backend("omp");
    const uint64_t d[3] = {8, 1, 1};
    uint8_t v[8] = {10, 10, 10, 10, 11, 11, 11, 11};
    ess_volume vol;
    wrap_volume(v, d, ESS_VOXEL_U8, &vol);
    ess_tf_point pts[5] = {{0, {0, 0, 0, 0}}, {10.4, {1, 1, 1, 0}}, {10.5, {1, 1, 1, 0.8f}},
                           {10.6, {1, 1, 1, 0}}, {255, {0, 0, 0, 0}}};
    ess_tf tf;
    ess_error err;
    assert_int_equal(ess_tf_bake(pts, 5, &tf, &err), ESS_OK);
    void *ctx = open_ctx(be, &vol, &tf, ESS_FILTER_SW);
    uint8_t mask[8];
    ess_classify_result res;
    assert_int_equal(be->classify(ctx, mask, &res, NULL, &err), ESS_OK);
    const uint8_t want[8] = {0, 0, 0, 1, 1, 0, 0, 0};
    assert_memory_equal(mask, want, 8);
    be->destroy(ctx);
    ess_tf_free(&tf);
    ess_volume_close(&vol);
}

/* omp_classify_bricks at brick edge B, in each of its modes (mask and
 * count, count only, mask only, flags only: the early exits) and at three
 * thread counts, against the reference mask ref (ref_occupancy, ref_count
 * occupied): the flags are the OR of each brick's voxels (clipped at the
 * volume), the mask and count those of the reference. */
static void check_bricks_of(const ess_volume *vol, const ess_tf *tf, const uint8_t *ref, uint64_t ref_count,
                            const uint32_t *Bs, int nB)
{
    const uint64_t *dims = vol->dims, n = dims[0] * dims[1] * dims[2];
    const ess_voxel_type type = vol->type;
    omp_ctx c;
    memset(&c, 0, sizeof c);
    ess_error err;
    assert_int_equal(omp_load_volume(&c, vol, NULL, &err), ESS_OK);
    assert_int_equal(omp_set_tf(&c, tf, &err), ESS_OK);
    uint8_t *mask = malloc(n);
    assert_non_null(mask);
    const int threads[3] = {1, 2, 3};
    for (int b = 0; b < nB; b++) {
        const uint64_t B = Bs[b];
        int64_t nb[3];
        uint8_t *want = ref_brick_flags(vol, ref, (int64_t)B, nb, NULL), *flags = malloc(nb[0] * nb[1] * nb[2]);
        assert_non_null(flags);
        for (int mode = 0; mode < 4; mode++) {
            omp_set_num_threads(threads[(b + mode) % 3]);
            uint64_t count = ~0ull;
            memset(mask, 0xEE, n);
            memset(flags, 0xEE, nb[0] * nb[1] * nb[2]);
            assert_int_equal(omp_classify_bricks(&c, (uint32_t)B, mode & 1 ? mask : NULL, flags,
                                                 mode & 2 ? &count : NULL, &err),
                             ESS_OK);
            if (memcmp(flags, want, nb[0] * nb[1] * nb[2]) != 0) {
                fprintf(stderr, "dims %llux%llux%llu type %d B %llu mode %d: brick flags differ\n",
                        (unsigned long long)dims[0], (unsigned long long)dims[1], (unsigned long long)dims[2],
                        (int)type, (unsigned long long)B, mode);
                fail();
            }
            if (mode & 1) assert_memory_equal(mask, ref, n);
            if (mode & 2) assert_int_equal(count, ref_count);
        }
        free(want);
        free(flags);
    }
    omp_set_num_threads(omp_get_num_procs());
    free(mask);
    free(c.table);
    free(c.alpha_prefix);
    free(c.voxels);
}

/* check_bricks_of on a random volume of the given type and a random TF. */
static void check_bricks(const uint64_t dims[3], ess_voxel_type type, uint64_t seed, const uint32_t *Bs, int nB)
{
    uint64_t s = seed;
    const uint64_t n = dims[0] * dims[1] * dims[2];
    void *buf = make_voxels(dims, type, (test_pattern)(rng_next(&s) % 4), rng_next(&s));
    /* NaN holes (some regions of only NaN) and infinities; int16 below zero */
    for (uint64_t i = 0; i < n; i++) {
        const uint64_t r = rng_next(&s) % 16;
        if (type == ESS_VOXEL_F32 && r < 3) ((float *)buf)[i] = r == 0 ? INFINITY : NAN;
        if (type == ESS_VOXEL_F64 && r < 2) ((double *)buf)[i] = r == 0 ? -INFINITY : NAN;
        if (type == ESS_VOXEL_I16 && r < 4) ((int16_t *)buf)[i] = (int16_t)(-32768 + (int)(rng_next(&s) % 65536));
    }
    ess_volume vol;
    wrap_volume(buf, dims, type, &vol);
    ess_tf tf;
    double lo = vol.value_min, hi = vol.value_max > vol.value_min ? vol.value_max : vol.value_min + 1;
    make_tf(lo, hi, rng_next(&s), 1, &tf);
    uint64_t ref_count;
    uint8_t *ref = ref_occupancy(&vol, &tf, &ref_count);
    check_bricks_of(&vol, &tf, ref, ref_count, Bs, nB);
    free(ref);
    ess_tf_free(&tf);
    ess_volume_close(&vol);
    free(buf);
}

/* Brick edges that divide 32, that do not, above 32 (one brick cut into
 * boxes), above a whole halo read (1024 voxels along x), above the volume;
 * odd sizes, 1-voxel axes, volumes wider than one halo read. */
static void test_bricks_any_edge(void **state)
{
    (void)state;
    const uint32_t Bs[] = {1, 3, 8, 12, 31, 32, 33, 50, 1 << 30};
    const struct { uint64_t dims[3]; ess_voxel_type type; } cases[] = {
        {{37, 29, 41}, ESS_VOXEL_U8},  {{1, 40, 33}, ESS_VOXEL_U8},   {{35, 1, 1}, ESS_VOXEL_U16},
        {{33, 34, 2}, ESS_VOXEL_I16},  {{29, 37, 30}, ESS_VOXEL_F32}, {{17, 1, 45}, ESS_VOXEL_F32},
        {{30, 33, 19}, ESS_VOXEL_F64}, {{65, 3, 64}, ESS_VOXEL_U8},
    };
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++)
        check_bricks(cases[i].dims, cases[i].type, 500 + i, Bs, (int)(sizeof Bs / sizeof Bs[0]));
    const uint32_t wide[] = {2, 8, 40, 1000, 1025, 1500, 2100};
    const uint64_t d1[3] = {2100, 3, 34}, d2[3] = {1030, 2, 2};
    check_bricks(d1, ESS_VOXEL_U8, 600, wide, (int)(sizeof wide / sizeof wide[0]));
    check_bricks(d2, ESS_VOXEL_F32, 601, wide, (int)(sizeof wide / sizeof wide[0]));
}

/* ---- the float rule at the edges of visible bands ----------------------- */

typedef struct band_tf {
    double lo, hi;
    uint32_t entries;
    uint32_t runs[6][2]; /* visible entries [a, b]; a run with b < a ends the list */
} band_tf;

/* A TF given entry by entry: alpha > 0 exactly on the runs. Not baked, so
 * that a run can be a single entry or touch either end of the table. */
static void tf_of_bands(const band_tf *b, ess_tf *tf)
{
    memset(tf, 0, sizeof *tf);
    tf->lo = b->lo;
    tf->hi = b->hi;
    tf->entries = b->entries;
    tf->points = 2;
    tf->rgba = calloc((size_t)b->entries * 4, sizeof(float));
    assert_non_null(tf->rgba);
    for (int r = 0; r < 6 && b->runs[r][1] >= b->runs[r][0]; r++)
        for (uint32_t i = b->runs[r][0]; i <= b->runs[r][1]; i++) {
            for (int c = 0; c < 3; c++) tf->rgba[4 * i + c] = 1.0f;
            tf->rgba[4 * i + 3] = 0.05f + 0.1f * (float)(i % 5);
        }
}

/* Voxels whose table positions sit on and around the bands' edges (and
 * the table's ends): the value of position p is lo + p*(hi-lo)/(E-1), so
 * with lo = 0 and hi = E-1 the positions are exact. Each 6x6 column of rows
 * (y, z) takes one edge e, and along x each block of 6 voxels one offset c
 * (whole, half and quarter entries) and a spread: its voxels sit at e + c,
 * or a quarter or half entry either side. So neighbourhood ranges are
 * narrow and right at the floor and ceil boundaries of the rule, and a row
 * holds several of them about one edge: flat rows, rows that are not, and
 * regions of one exact value beside regions across the edge. Every fifth
 * column is wide (+-2 entries about e). A few voxels are anywhere in the
 * table or far outside it (for float64, past float's range: +-inf once
 * narrowed, in a volume without NaN); x >= 40 is one value below the table
 * (entry 0; empty boxes where it is transparent). With nan: NaN, a few
 * +-inf, and three 5^3 blocks of NaN (regions of only NaN), one beside the
 * entry-0 part so that flat rows whose minimum is at entry 0 hold some. */
static void *edge_voxels(const uint64_t dims[3], ess_voxel_type type, const band_tf *b, int nan, uint64_t seed)
{
    double edges[32];
    int ne = 0;
    edges[ne++] = 0.0;
    edges[ne++] = (double)(b->entries - 1);
    for (int r = 0; r < 6 && b->runs[r][1] >= b->runs[r][0]; r++) {
        edges[ne++] = b->runs[r][0];
        edges[ne++] = b->runs[r][1];
        edges[ne++] = b->runs[r][1] + 1.0;
    }
    const double offs[] = {-2, -1.5, -1.25, -1, -0.75, -0.5, -0.25, 0, 0.25, 0.5, 0.75, 1, 1.25, 1.5, 2};
    const double spread[] = {0, 0, 0.25, 0.5};
    const double far = type == ESS_VOXEL_F64 ? 1e300 : 1e30, step = (b->hi - b->lo) / (double)(b->entries - 1);
    const uint64_t n = dims[0] * dims[1] * dims[2], blocks = seed; /* seed moves on with every voxel */
    void *buf = malloc(n * ess_voxel_size(type));
    assert_non_null(buf);
    for (uint64_t z = 0; z < dims[2]; z++)
        for (uint64_t y = 0; y < dims[1]; y++) {
            uint64_t t = (z / 6) * 7919 + (y / 6) * 104729 + blocks;
            const double e = edges[rng_next(&t) % (uint64_t)ne];
            const int wide = rng_next(&t) % 5 == 0;
            for (uint64_t x = 0; x < dims[0]; x++) {
                uint64_t tx = t + (x / 6) * 65537;
                const double c = offs[rng_next(&tx) % (sizeof offs / sizeof offs[0])];
                const double sp = spread[rng_next(&tx) % (sizeof spread / sizeof spread[0])];
                const uint64_t r = rng_next(&seed) % 1000;
                const double side = (double)((int)(rng_next(&seed) % 3) - 1);
                double p = wide ? e - 2.0 + 4.0 * rng_uniform(&seed) : e + c + sp * side;
                if (r < 1) p = -200.0 + (b->entries + 400.0) * rng_uniform(&seed);
                double v = b->lo + p * step;
                if (r >= 1 && r < 3) v = (r & 1 ? far : -far) * (0.5 + rng_uniform(&seed));
                if (x >= 40) v = b->lo - 7.0 * step;
                if (nan && r >= 500) v = r == 500 ? INFINITY : r == 501 ? -INFINITY : r < 540 ? NAN : v;
                const uint64_t i = x + dims[0] * (y + dims[1] * z);
                if (type == ESS_VOXEL_F32) ((float *)buf)[i] = (float)v;
                else ((double *)buf)[i] = v;
            }
        }
    const uint64_t bx[3] = {0, dims[0] / 3, dims[0] - 9}, byz[3] = {0, 1, 1};
    for (int k = 0; nan && k < 3; k++)
        for (uint64_t z = byz[k] * dims[2] / 2; z < byz[k] * dims[2] / 2 + 5 && z < dims[2]; z++)
            for (uint64_t y = byz[k] * dims[1] / 2; y < byz[k] * dims[1] / 2 + 5 && y < dims[1]; y++)
                for (uint64_t x = bx[k]; x < bx[k] + 5 && x < dims[0]; x++) {
                    const uint64_t i = x + dims[0] * (y + dims[1] * z);
                    if (type == ESS_VOXEL_F32) ((float *)buf)[i] = NAN;
                    else ((double *)buf)[i] = NAN;
                }
    return buf;
}

/* Float volumes with and without NaN (the two box paths) under TFs of
 * separate bands, single-entry bands, bands at either end of the table (a
 * region below or above the TF's range is visible there), and a table
 * visible everywhere; exact and inexact table positions. Mask, count and
 * brick flags at several edges against the reference. */
static void test_float_bands(void **state)
{
    (void)state;
    const band_tf tfs[] = {
        {0, 4095, 4096, {{100, 140}, {300, 300}, {302, 305}, {1000, 1200}, {2000, 2001}, {1, 0}}},
        {0, 4095, 4096, {{0, 50}, {3000, 3010}, {1, 0}}},
        {0, 4095, 4096, {{500, 520}, {4000, 4095}, {1, 0}}},
        {0, 4095, 4096, {{0, 10}, {4090, 4095}, {1, 0}}},
        {0, 4095, 4096, {{0, 0}, {4095, 4095}, {1, 0}}},
        {0, 4095, 4096, {{0, 4095}, {1, 0}}},
        {-3.7, 1234.5, 5000, {{0, 0}, {17, 17}, {19, 40}, {2500, 2600}, {4999, 4999}, {1, 0}}},
    };
    const uint64_t dims[][3] = {{45, 24, 37}, {33, 7, 13}};
    const uint32_t Bs[] = {1, 3, 8, 32, 33, 1 << 30};
    const ess_voxel_type types[] = {ESS_VOXEL_F32, ESS_VOXEL_F64};
    for (size_t t = 0; t < sizeof tfs / sizeof tfs[0]; t++)
        for (int ty = 0; ty < 2; ty++)
            for (int nan = 0; nan < 2; nan++)
                for (int d = 0; d < 2; d++) {
                    const uint64_t seed = 1000 + 97 * t + 13 * (uint64_t)ty + 5 * (uint64_t)nan + (uint64_t)d;
                    void *buf = edge_voxels(dims[d], types[ty], &tfs[t], nan, seed);
                    ess_volume vol;
                    wrap_volume(buf, dims[d], types[ty], &vol);
                    assert_true(nan ? vol.nonfinite > 0 : vol.nonfinite == 0); /* the path meant */
                    ess_tf tf;
                    tf_of_bands(&tfs[t], &tf);
                    uint64_t ref_count;
                    uint8_t *ref = ref_occupancy(&vol, &tf, &ref_count);
                    check_bricks_of(&vol, &tf, ref, ref_count, Bs, (int)(sizeof Bs / sizeof Bs[0]));
                    free(ref);
                    ess_tf_free(&tf);
                    ess_volume_close(&vol);
                    free(buf);
                }
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_odd_sizes),
        cmocka_unit_test(test_types),
        cmocka_unit_test(test_nonfinite),
        cmocka_unit_test(test_spike_between_values),
        cmocka_unit_test(test_bricks_any_edge),
        cmocka_unit_test(test_float_bands),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
