/* Occupancy bricks and their summed volume tables (SVTs), private to the
 * OpenMP backend, and the k-d tree builder that uses them.
 *
 * The volume is cut into 32^3 bricks (the last ones along an axis clipped to
 * the volume). A brick's occupancy is that of classify.h (the region of a
 * voxel is occupied iff the TF is visible on the range of its 3x3x3
 * neighbourhood). A brick is empty, full (every voxel of it inside the
 * volume occupied) or mixed; only mixed bricks store anything:
 *  - bits: 32x32 words, word (z*32 + y) has bit x set iff voxel (x,y,z) of
 *    the brick is occupied (what the k-d sweep scans, 32 voxels per load);
 *  - table: the brick's SVT, 32^3 uint16 inclusive prefix counts (at most
 *    32768, so 16 bits suffice inside a brick).
 * Counts across bricks are 64-bit: a 64-bit exclusive prefix over the
 * bricks' totals answers whole-brick blocks in 8 lookups, so the occupancy
 * of any box costs only the bricks on its surface. */
#ifndef ESS_OMP_SVT_H
#define ESS_OMP_SVT_H

#include <stdint.h>

#include "omp_backend.h"

#define SVT_BRICK 32
#define SVT_LOG 5
#define SVT_WORDS (SVT_BRICK * SVT_BRICK)                /* bit rows per brick */
#define SVT_CELLS (SVT_BRICK * SVT_BRICK * SVT_BRICK)    /* table entries per brick */
#define SVT_EMPTY (-1)
#define SVT_FULL (-2)

/* What a mixed brick's rows project to, for passes over bricks that lie
 * wholly inside a box: per y the OR of its rows over z and the z range of
 * its non-empty rows, per z the OR over y and the y range (min > max: none). */
typedef struct svt_summary {
    uint32_t pxy[SVT_BRICK], pxz[SVT_BRICK];
    int8_t y_zmin[SVT_BRICK], y_zmax[SVT_BRICK], z_ymin[SVT_BRICK], z_ymax[SVT_BRICK];
} svt_summary;

typedef struct omp_svt {
    int32_t dims[3];
    int32_t nb[3];            /* bricks per axis */
    uint64_t bricks;
    int32_t *slot;            /* per brick: SVT_EMPTY, SVT_FULL or its mixed index */
    uint32_t *count;          /* per brick: occupied voxels */
    uint64_t mixed;           /* bricks with storage */
    uint32_t *bits;           /* mixed * SVT_WORDS */
    uint16_t *table;          /* mixed * SVT_CELLS, NULL until omp_svt_tables */
    svt_summary *summary;     /* mixed, NULL until omp_svt_tables */
    uint64_t *prefix;         /* (nb0+1)(nb1+1)(nb2+1): sum of count over bricks < (i,j,k) */
    uint64_t total;           /* occupied voxels of the volume */
} omp_svt;

/* The classification pass ("classify" phase): each brick's occupancy from
 * its 34^3 halo by the walk of occupancy.h (the code of omp_classify too),
 * integer types through a table of the least visible maximum per minimum,
 * floats through its counterpart over TF entries (occupancy_float.h). Fills
 * slot, count, bits, total.
 * alpha_prefix: entries+1 running counts as in omp_ctx. */
ess_status omp_svt_classify(const ess_volume *vol, const ess_tf_lut *lut, const uint32_t *alpha_prefix,
                            omp_svt *s, ess_error *err);

/* The tables ("svt" phase): every mixed brick's SVT and summary, and the
 * 64-bit brick prefix. Needs omp_svt_classify first. */
ess_status omp_svt_tables(omp_svt *s, ess_error *err);

void omp_svt_free(omp_svt *s);

/* Occupied voxels in the half-open box [lo, hi) (clipped to the volume). */
uint64_t omp_svt_count(const omp_svt *s, const int32_t lo[3], const int32_t hi[3]);

/* The tight box of the occupied voxels in [lo, hi): returns 0 (and leaves
 * tlo/thi alone) if there are none. Bricks are queried in parallel when the
 * box covers many of them and the caller is not in a parallel region. */
int omp_svt_tight(const omp_svt *s, const int32_t lo[3], const int32_t hi[3], int32_t tlo[3], int32_t thi[3]);

/* The k-d tree builder (kd.c), dispatching on p->builder: sweep (or
 * DEFAULT) with phases classify, svt, split; binned and parallel
 * (kd_cells.h) with classify, cells, split. */
ess_status omp_kd_build(omp_ctx *c, const ess_build_params *p, ess_hierarchy *tree, ess_phases *ph,
                        ess_error *err);

/* What else a structure derives from the same occupancy (the hybrid's
 * grid): called once the tree is built (also when it is empty), with the
 * bricks and their tables still alive; its failure fails the build. */
typedef ess_status (*omp_svt_visitor)(const omp_svt *s, void *arg, ess_error *err);

/* omp_kd_build, then visit(s, arg) before the SVTs are freed. The sweep
 * builder leaves the tables (omp_svt_tables) built, the raster builders
 * (binned, parallel) only the classification: a visitor must cope with
 * s->table == NULL. The raster builders' macro-cell phase is "cells" (the
 * hybrid's grid phase is "grid"). */
ess_status omp_kd_build_visit(omp_ctx *c, const ess_build_params *p, ess_hierarchy *tree, ess_phases *ph,
                              omp_svt_visitor visit, void *arg, ess_error *err);

#endif
