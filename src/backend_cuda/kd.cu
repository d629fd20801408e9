/* The k-d trees of the CUDA backend (src/backend_omp/kd.c's counterpart):
 * the entry of both raster builders (kd_rule.h): validation, the macro
 * cells (kd_cells.cu), then binned (kd_binned.cu) or parallel
 * (kd_parallel.cu). The OpenMP backend's third builder, the SVT plane sweep,
 * has no GPU version: backend.cu refuses `--builder sweep` here. */
#include <string.h>

#include "kd.cuh"

ess_status ess_cuda_kd_build(ess_cuda_ctx *c, const ess_build_params *p, int builder, ess_hierarchy *tree,
                             ess_phases *ph, ess_error *err)
{
    memset(tree, 0, sizeof *tree);
    if (p->bins < 2 || p->bins > ESS_KD_MAX_BINS)
        return ess_fail(err, ESS_E_USAGE, "cuda kd: --bins %u: expected 2..%d", p->bins, ESS_KD_MAX_BINS);
    if (p->mls > 2048) return ess_fail(err, ESS_E_USAGE, "cuda kd: --mls %u is larger than 2048", p->mls);
    if (builder != ESS_KD_BUILDER_BINNED && builder != ESS_KD_BUILDER_PARALLEL)
        return ess_fail(err, ESS_E_INTERNAL, "cuda kd: builder %s is not a cell builder", ess_kd_builder_name(builder));
    ess_status st = ess_cuda_kd_cells(c, ph, err);
    if (st) return st;
    if (c->kd.n == 0) {
        /* nothing visible: the empty tree */
        ess_phases_add(ph, "split", 0.0);
        return ESS_OK;
    }
    st = builder == ESS_KD_BUILDER_BINNED ? ess_cuda_kd_binned(c, p, tree, ph, err)
                                          : ess_cuda_kd_parallel(c, p, tree, ph, err);
    if (!st) st = ess_hierarchy_check(tree, c->dims, err);
    if (st) ess_hierarchy_free(tree);
    return st;
}
