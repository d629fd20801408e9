/* A uniform macro-cell grid: per cell the value range over its (C+2)^3 halo
 * (the trilinear footprint of the cell's samples) and a visibility flag
 * derived from the TF. A TF change only re-derives the flags ("remap"). */
#ifndef ESSBENCH_GRID_H
#define ESSBENCH_GRID_H

#include <stdint.h>
#include <stdlib.h>

typedef struct ess_grid {
    uint32_t cell;          /* cell edge in voxels */
    uint32_t cells[3];      /* ceil(dims / cell) per axis */
    uint64_t count;         /* cells[0]*cells[1]*cells[2] */
    float *range;           /* 2*count: min, max over the halo, NaN ignored
                               (both NaN when the halo holds only NaN) */
    uint8_t *visible;       /* count flags: TF alpha > 0 somewhere on range */
    uint64_t visible_count;
} ess_grid;

static inline void ess_grid_free(ess_grid *g)
{
    free(g->range);
    free(g->visible);
    g->range = NULL;
    g->visible = NULL;
}

#endif
