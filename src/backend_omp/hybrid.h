/* Hybrid grids on the OpenMP backend (hybrid.c). */
#ifndef ESS_OMP_HYBRID_H
#define ESS_OMP_HYBRID_H

#include "omp_backend.h"

/* The k-d tree of p (halt, mls, plane_step or bins, builder: kd-shallow by
 * default) into out->tree and the global grid of p->cell macro cells into
 * out->grid, both from one classification. Phases: classify, svt, split,
 * grid (sweep); classify, cells, split, grid (binned, parallel). The grid
 * carries flags only (range stays NULL: the flags come from the occupancy,
 * not from value ranges, so a TF change means a rebuild). */
ess_status omp_hybrid_build(omp_ctx *c, const ess_build_params *p, ess_accel *out, ess_phases *ph,
                            ess_error *err);

#endif
