/* Helpers of the CUDA tests (test_cuda_tree.c, test_cuda_kd.c): the two
 * plugins, building, phases, NaNs, and the brute-force occupancy (a triple
 * loop over each voxel's clamped 3x3x3 neighbourhood with an independent
 * "alpha > 0 somewhere on [min, max]" test in double). Header-only and
 * static inline, like support.h. */
#ifndef ESS_TEST_CUDA_SUPPORT_H
#define ESS_TEST_CUDA_SUPPORT_H

#include "support.h"

#include "essbench/classify.h"

/* The cuda plugin, or cmocka's skip() where it is missing or has no device. */
static inline const ess_backend_v1 *cuda_or_skip(void)
{
    const ess_backend_v1 *be = load_backend("cuda");
    if (!be) skip();
    return be;
}

static inline const ess_backend_v1 *omp(void)
{
    const ess_backend_v1 *be = load_backend("omp");
    assert_non_null(be);
    return be;
}

static inline int has_phase(const ess_phases *ph, const char *name)
{
    for (int i = 0; i < ph->count; i++)
        if (strcmp(ph->p[i].name, name) == 0) return 1;
    return 0;
}

static inline void add_nans(void *buf, const uint64_t dims[3], ess_voxel_type type, uint64_t seed)
{
    uint64_t n = dims[0] * dims[1] * dims[2];
    for (uint64_t k = 0; k < n / 40 + 1; k++) {
        uint64_t i = rng_next(&seed) % n;
        if (type == ESS_VOXEL_F32) ((float *)buf)[i] = NAN;
        else ((double *)buf)[i] = NAN;
    }
}

static inline void build_ok(const ess_backend_v1 *be, void *ctx, const ess_build_params *bp, ess_accel *acc,
                            ess_phases *ph)
{
    ess_error err;
    ess_status st = be->build(ctx, bp, acc, ph, &err);
    if (st) fprintf(stderr, "%s build: %s\n", be->name, err.msg);
    assert_int_equal(st, ESS_OK);
    assert_int_equal(acc->kind, bp->kind);
}

/* alpha > 0 somewhere on [mn, mx] (alpha is piecewise linear: the ends and
 * the entries strictly between them), in double. */
static inline int ref_visible(const ess_tf *tf, float mn, float mx)
{
    ess_tf_lut lut = ess_tf_lut_of(tf);
    double pa = ess_tf_pos(&lut, mn), pb = ess_tf_pos(&lut, mx);
    const float *e = tf->rgba;
    const double ends[2] = {pa, pb};
    for (int k = 0; k < 2; k++) {
        uint32_t i = (uint32_t)ends[k];
        if (i > tf->entries - 2) i = tf->entries - 2;
        double f = ends[k] - i;
        if ((1.0 - f) * e[4 * i + 3] + f * e[4 * i + 7] > 0.0) return 1;
    }
    for (uint32_t i = (uint32_t)pa + 1; (double)i < pb; i++)
        if (e[4 * i + 3] > 0.0f) return 1;
    return 0;
}

/* One byte per voxel (x fastest): its region is occupied (NaN ignored, a
 * neighbourhood of only NaN empty). */
static inline uint8_t *ref_occupancy(const ess_volume *vol, const ess_tf *tf)
{
    const int64_t X = (int64_t)vol->dims[0], Y = (int64_t)vol->dims[1], Z = (int64_t)vol->dims[2];
    uint8_t *occ = calloc((size_t)(X * Y * Z), 1);
    assert_non_null(occ);
    for (int64_t z = 0; z < Z; z++)
        for (int64_t y = 0; y < Y; y++)
            for (int64_t x = 0; x < X; x++) {
                float mn = NAN, mx = NAN;
                for (int dz = -1; dz <= 1; dz++)
                    for (int dy = -1; dy <= 1; dy++)
                        for (int dx = -1; dx <= 1; dx++) {
                            int64_t a = x + dx, b = y + dy, c = z + dz;
                            a = a < 0 ? 0 : (a >= X ? X - 1 : a);
                            b = b < 0 ? 0 : (b >= Y ? Y - 1 : b);
                            c = c < 0 ? 0 : (c >= Z ? Z - 1 : c);
                            float v = ess_volume_voxel_f(vol, (uint64_t)(a + X * (b + Y * c)));
                            if (v != v) continue;
                            mn = mn != mn || v < mn ? v : mn;
                            mx = mx != mx || v > mx ? v : mx;
                        }
                occ[x + X * (y + Y * z)] = (uint8_t)(mn == mn && ref_visible(tf, mn, mx));
            }
    return occ;
}

#endif
