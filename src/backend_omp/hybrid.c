/* Hybrid grids (paper §3.3): a shallow k-d tree with few leaves plus a
 * global grid of macro cells that the renderer walks inside each leaf
 * (leaves that follow one another along a ray within a cell's worth of
 * samples in one walk: ess_hybrid_join_gap, render.c).
 *
 * Both parts come from one occupancy, the SVT bricks of the k-d builder: a
 * cell is visible iff at least one voxel region inside it is occupied. The
 * occupancy already carries the 3x3x3 halo (classify.h), so a sample in a
 * cell without occupied regions has alpha 0 and the flags need no halo of
 * their own; they are at least as tight as the range grid's, whose halo
 * range can be visible when no single neighbourhood is.
 *
 * The tree may come from any k-d builder (p->builder): the cells need only
 * the classified bricks, which every builder keeps alive for them.
 *
 * The cells are derived while the SVTs still exist, each in O(1) for cells
 * inside one brick: the brick's kind decides empty and full bricks outright,
 * a mixed brick answers from a few bit rows or with 8 table lookups. So
 * construction costs what the shallow k-d tree costs, plus a pass over the
 * cells (not the voxels). */
#include "hybrid.h"

#include <stdlib.h>
#include <string.h>

#include "svt.h"

#define CELLS_PAR_MIN ((int64_t)1 << 18)

typedef struct cells_job {
    ess_grid *g;
    ess_phases *ph;
} cells_job;

/* Small local boxes read the bit rows (one word per row, stop at the first
 * hit); larger ones ask the brick's table (8 lookups) when the builder made
 * the tables (the sweep; the raster builders need none). */
#define ROWS_MAX 64

/* 1 iff the box [lo, hi) (inside the volume, non-empty) holds an occupied
 * voxel, brick by brick: an empty brick holds none, a full one is occupied
 * wherever it meets the box (every voxel of it inside the volume is). */
static int box_occupied(const omp_svt *s, const int32_t lo[3], const int32_t hi[3])
{
    int32_t b0[3], b1[3];
    for (int a = 0; a < 3; a++) {
        b0[a] = lo[a] / SVT_BRICK;
        b1[a] = (hi[a] - 1) / SVT_BRICK + 1;
    }
    for (int32_t bz = b0[2]; bz < b1[2]; bz++)
        for (int32_t by = b0[1]; by < b1[1]; by++) {
            const int32_t *slots = s->slot + ((uint64_t)bz * s->nb[1] + (uint64_t)by) * s->nb[0];
            for (int32_t bx = b0[0]; bx < b1[0]; bx++) {
                const int32_t slot = slots[bx];
                if (slot == SVT_EMPTY) continue;
                if (slot == SVT_FULL) return 1;
                /* the box's part of this brick, global and brick-local */
                const int32_t o[3] = {bx * SVT_BRICK, by * SVT_BRICK, bz * SVT_BRICK};
                int32_t gl[3], gh[3], l[3], h[3];
                for (int a = 0; a < 3; a++) {
                    gl[a] = lo[a] > o[a] ? lo[a] : o[a];
                    gh[a] = hi[a] < o[a] + SVT_BRICK ? hi[a] : o[a] + SVT_BRICK;
                    l[a] = gl[a] - o[a];
                    h[a] = gh[a] - o[a];
                }
                /* the raster builders skip the tables: rows only, at most
                 * one pass over the brick's bits per cell */
                if (!s->table || (h[1] - l[1]) * (h[2] - l[2]) <= ROWS_MAX) {
                    const uint32_t m = (h[0] == SVT_BRICK ? 0xffffffffu : (1u << h[0]) - 1u) & ~((1u << l[0]) - 1u);
                    const uint32_t *bits = s->bits + (uint64_t)slot * SVT_WORDS;
                    for (int32_t z = l[2]; z < h[2]; z++)
                        for (int32_t y = l[1]; y < h[1]; y++)
                            if (bits[z * SVT_BRICK + y] & m) return 1;
                } else if (omp_svt_count(s, gl, gh) > 0) {
                    return 1;
                }
            }
        }
    return 0;
}

static ess_status derive_cells(const omp_svt *s, void *arg, ess_error *err)
{
    cells_job *j = arg;
    ess_grid *g = j->g;
    const double t0 = omp_now_ms();
    g->visible = malloc(g->count ? g->count : 1);
    if (!g->visible)
        return ess_fail(err, ESS_E_NOMEM, "omp hybrid: out of memory for the flags of %llu cells",
                        (unsigned long long)g->count);
    const int32_t C = (int32_t)g->cell;
    const int64_t count = (int64_t)g->count, nx = g->cells[0], nxy = (int64_t)g->cells[0] * g->cells[1];
    uint64_t visible = 0;
    if (s->total == 0) {
        memset(g->visible, 0, (size_t)count);
    } else {
        /* ~0.1 us a cell: below some 10^5 cells waking the team costs more
         * than the pass (on a loaded machine, milliseconds) */
#pragma omp parallel for schedule(static) reduction(+ : visible) if (count >= CELLS_PAR_MIN)
        for (int64_t i = 0; i < count; i++) {
            const int32_t ci[3] = {(int32_t)(i % nx), (int32_t)((i / nx) % g->cells[1]), (int32_t)(i / nxy)};
            int32_t lo[3], hi[3];
            for (int a = 0; a < 3; a++) {
                lo[a] = ci[a] * C;
                /* 64-bit: the last cell's nominal end may pass INT32_MAX */
                const int64_t e = (int64_t)lo[a] + C;
                hi[a] = e < s->dims[a] ? (int32_t)e : s->dims[a];
            }
            const uint8_t v = (uint8_t)box_occupied(s, lo, hi);
            g->visible[i] = v;
            visible += v;
        }
    }
    g->visible_count = visible;
    ess_phases_add(j->ph, "grid", omp_now_ms() - t0);
    return ESS_OK;
}

ess_status omp_hybrid_build(omp_ctx *c, const ess_build_params *p, ess_accel *out, ess_phases *ph,
                            ess_error *err)
{
    ess_grid *g = &out->grid;
    memset(g, 0, sizeof *g);
    if (p->cell < 1) return ess_fail(err, ESS_E_USAGE, "omp hybrid: --cell must be >= 1");
    g->cell = p->cell;
    for (int a = 0; a < 3; a++) g->cells[a] = (uint32_t)(((uint64_t)c->dims[a] + p->cell - 1) / p->cell);
    g->count = (uint64_t)g->cells[0] * g->cells[1] * g->cells[2];
    cells_job j = {g, ph};
    ess_status st = omp_kd_build_visit(c, p, &out->tree, ph, derive_cells, &j, err);
    if (st) {
        ess_grid_free(g);
        memset(g, 0, sizeof *g);
    }
    return st;
}
