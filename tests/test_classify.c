/* Classification on the OpenMP backend against a brute-force reference: a
 * triple loop over each voxel's clamped 3x3x3 neighbourhood, and an
 * independent test of "alpha > 0 somewhere on [min, max]" (interpolated
 * alpha at both ends, or any table entry strictly inside). */
#include "support.h"

#include "essbench/classify.h"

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

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_odd_sizes),
        cmocka_unit_test(test_types),
        cmocka_unit_test(test_nonfinite),
        cmocka_unit_test(test_spike_between_values),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
