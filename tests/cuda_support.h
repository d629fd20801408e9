/* Helpers of the CUDA tests (test_cuda_tree.c, test_cuda_kd.c): the two
 * plugins, building, phases and NaNs (the brute-force occupancy is
 * support.h's). Header-only and static inline, like support.h. */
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


#endif
