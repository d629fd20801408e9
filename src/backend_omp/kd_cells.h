/* The 8^3 macro cells of the k-d builders on the cell raster (`--builder
 * binned` and `--builder parallel`, paper §3.2.2), private to the OpenMP
 * backend.
 *
 * Computed once per TF from the SVT classification (svt.h): every 32^3
 * brick holds 4x4x4 cells, so a brick's cells follow from its bit rows
 * alone (empty and full bricks in closed form). Only the non-empty cells are
 * kept, in ascending 63-bit Morton order of their cell coordinates (bit 3i:
 * x bit i, 3i+1: y bit i, 3i+2: z bit i), each with the tight box of its
 * occupied voxels. A 4x4x4 block of cells is a Morton-aligned run of 64
 * codes, so sorting the non-empty bricks by their own codes and emitting
 * each brick's cells in local Morton order gives the sorted list without
 * sorting the cells themselves (64 times fewer keys).
 *
 * The split rule the builders share with the CUDA backend is
 * essbench/kd_rule.h; both builders emit the same breadth-first array as
 * kd.c's sweep builder, so trees of all builders compare with memcmp. */
#ifndef ESS_OMP_KD_CELLS_H
#define ESS_OMP_KD_CELLS_H

#include <stdint.h>

#include "essbench/kd_rule.h"
#include "svt.h"

/* One non-empty cell: its cell coordinates (ESS_MAX_AXIS / 8 = 8192 cells
 * per axis at most: 16 bits) and the tight box of its occupied voxels local
 * to the cell, half-open, in 0..8. 12 bytes, so that 2048x2048x1920 (15.7 M
 * cells) stays near 300 MB with its codes. */
typedef struct omp_kd_cell {
    uint16_t c[3];
    uint8_t lo[3], hi[3];
} omp_kd_cell;

typedef struct omp_kd_cells {
    uint64_t n;           /* non-empty cells */
    uint64_t *code;       /* n Morton codes, strictly ascending */
    omp_kd_cell *cell;    /* n, in the same order */
    int32_t dims[3];      /* the volume's */
    int32_t nc[3];        /* cells per axis (the last ones clipped by the volume) */
} omp_kd_cells;

/* The global voxel box of a cell. */
static inline void omp_kd_cell_box(const omp_kd_cell *c, ess_kd_box *b)
{
    for (int a = 0; a < 3; a++) {
        const int32_t o = (int32_t)c->c[a] << ESS_KD_CELL_LOG;
        b->lo[a] = o + c->lo[a];
        b->hi[a] = o + c->hi[a];
    }
}

/* The Morton code of cell coordinates (21 bits per axis). */
uint64_t omp_kd_morton(uint32_t x, uint32_t y, uint32_t z);

/* The non-empty cells of the classification s ("cells" phase): parallel
 * over bricks with at most `threads` threads. ESS_E_NOMEM naming the count. */
ess_status omp_kd_cells_build(const omp_svt *s, int threads, omp_kd_cells *out, ess_error *err);

void omp_kd_cells_free(omp_kd_cells *k);

/* The binned builder (kd_binned.c): the paper's depth-first recursion, each
 * node reduced over its Morton range. p: halt, mls, bins. */
ess_status omp_kd_binned_build(const omp_kd_cells *k, const ess_build_params *p, int threads, ess_hierarchy *tree,
                               ess_error *err);

/* The level-at-a-time builder (kd_parallel.c): the same tree as binned. */
ess_status omp_kd_parallel_build(const omp_kd_cells *k, const ess_build_params *p, int threads,
                                 ess_hierarchy *tree, ess_error *err);

/* A node's slot boxes (kd_rule.h) from cells [b, e) of an array, only those
 * inside the cell box [clo, chi] (inclusive; pass the whole raster to take
 * every cell): slots of axis a at a * ESS_KD_MAX_SLOTS, 0..bins cleared
 * first. Runs on the calling thread. */
void omp_kd_reduce(const omp_kd_cell *cells, uint64_t b, uint64_t e, const int32_t clo[3], const int32_t chi[3],
                   const ess_kd_plan *plan, ess_kd_box *slots);

/* The same, split over up to `threads` threads (per-thread slots merged:
 * union is order-free, so the result is that of omp_kd_reduce); 0 when the
 * per-thread slots cannot be allocated. */
int omp_kd_reduce_par(const omp_kd_cell *cells, uint64_t b, uint64_t e, const int32_t clo[3], const int32_t chi[3],
                      const ess_kd_plan *plan, int threads, ess_kd_box *slots);

/* The union of all cell boxes (k->n > 0): the root of every raster tree.
 * 0 when out of memory. */
int omp_kd_root_box(const omp_kd_cells *k, int threads, ess_kd_box *box);

/* Cell ranges at least this long are reduced over several threads. */
#define OMP_KD_PAR_CELLS ((uint64_t)1 << 14)

#endif
