/* The macro cells of the raster k-d builders (see kd_cells.h). */
#include "kd_cells.h"

#include <omp.h>
#include <stdlib.h>
#include <string.h>

#include "essbench/morton.h"
#include "radix_sort.h"

#define BRICK_CELLS (SVT_BRICK / ESS_KD_CELL) /* 4 cells per brick and axis */
#define PAR_BRICKS 64                         /* below this many bricks one thread does a step */

uint64_t omp_kd_morton(uint32_t x, uint32_t y, uint32_t z) { return ess_morton3(x, y, z); }

/* ---- one brick ----------------------------------------------------------------- */

/* Per local cell (local Morton index 0..63) the OR of its x bytes and the
 * ranges of its non-empty rows: a running min/max over the brick's rows. */
typedef struct brick_acc {
    uint8_t xbits[64];
    int8_t ymn[64], ymx[64], zmn[64], zmx[64];
} brick_acc;

static inline int local_morton(int i, int j, int k)
{
    return (i & 1) | (j & 1) << 1 | (k & 1) << 2 | (i & 2) << 2 | (j & 2) << 3 | (k & 2) << 4;
}

/* The non-empty cells of the brick with Morton code code, in local Morton
 * order, into out (64 at most) when it is not NULL; returns their number. */
static int brick_cells(const omp_svt *s, uint64_t code, omp_kd_cell *out)
{
    const int32_t bx = (int32_t)ess_morton_compact(code), by = (int32_t)ess_morton_compact(code >> 1),
                  bz = (int32_t)ess_morton_compact(code >> 2);
    const uint64_t b = ((uint64_t)bz * s->nb[1] + (uint64_t)by) * s->nb[0] + (uint64_t)bx;
    const int32_t slot = s->slot[b];
    if (slot == SVT_EMPTY) return 0;
    const int32_t o[3] = {bx * SVT_BRICK, by * SVT_BRICK, bz * SVT_BRICK};
    int n = 0;
    if (slot == SVT_FULL) {
        /* every voxel of the brick inside the volume is occupied: each cell
         * that starts inside the volume is its own box, clipped */
        for (int m = 0; m < 64; m++) {
            const int l[3] = {(m & 1) | (m >> 2 & 2), (m >> 1 & 1) | (m >> 3 & 2), (m >> 2 & 1) | (m >> 4 & 2)};
            int inside = 1;
            for (int a = 0; a < 3; a++) inside &= o[a] + l[a] * ESS_KD_CELL < s->dims[a];
            if (!inside) continue;
            if (out) {
                omp_kd_cell *c = &out[n];
                for (int a = 0; a < 3; a++) {
                    const int32_t c0 = o[a] + l[a] * ESS_KD_CELL, left = s->dims[a] - c0;
                    c->c[a] = (uint16_t)(c0 >> ESS_KD_CELL_LOG);
                    c->lo[a] = 0;
                    c->hi[a] = (uint8_t)(left < ESS_KD_CELL ? left : ESS_KD_CELL);
                }
            }
            n++;
        }
        return n;
    }
    /* mixed: one pass over the 32x32 rows (bits outside the volume are 0) */
    brick_acc acc;
    memset(acc.xbits, 0, sizeof acc.xbits);
    memset(acc.ymn, 127, sizeof acc.ymn);
    memset(acc.zmn, 127, sizeof acc.zmn);
    memset(acc.ymx, -1, sizeof acc.ymx);
    memset(acc.zmx, -1, sizeof acc.zmx);
    const uint32_t *bits = s->bits + (uint64_t)slot * SVT_WORDS;
    for (int z = 0; z < SVT_BRICK; z++)
        for (int y = 0; y < SVT_BRICK; y++) {
            const uint32_t w = bits[z * SVT_BRICK + y];
            if (!w) continue;
            for (int i = 0; i < BRICK_CELLS; i++) {
                const uint8_t byte = (uint8_t)(w >> (ESS_KD_CELL * i));
                if (!byte) continue;
                const int m = local_morton(i, y >> ESS_KD_CELL_LOG, z >> ESS_KD_CELL_LOG);
                const int8_t ly = (int8_t)(y & (ESS_KD_CELL - 1)), lz = (int8_t)(z & (ESS_KD_CELL - 1));
                acc.xbits[m] |= byte;
                if (ly < acc.ymn[m]) acc.ymn[m] = ly;
                if (ly > acc.ymx[m]) acc.ymx[m] = ly;
                if (lz < acc.zmn[m]) acc.zmn[m] = lz;
                if (lz > acc.zmx[m]) acc.zmx[m] = lz;
            }
        }
    for (int m = 0; m < 64; m++) {
        if (!acc.xbits[m]) continue;
        if (out) {
            const int l[3] = {(m & 1) | (m >> 2 & 2), (m >> 1 & 1) | (m >> 3 & 2), (m >> 2 & 1) | (m >> 4 & 2)};
            omp_kd_cell *c = &out[n];
            for (int a = 0; a < 3; a++) c->c[a] = (uint16_t)((o[a] >> ESS_KD_CELL_LOG) + l[a]);
            c->lo[0] = (uint8_t)__builtin_ctz(acc.xbits[m]);
            c->hi[0] = (uint8_t)(32 - __builtin_clz(acc.xbits[m]));
            c->lo[1] = (uint8_t)acc.ymn[m];
            c->hi[1] = (uint8_t)(acc.ymx[m] + 1);
            c->lo[2] = (uint8_t)acc.zmn[m];
            c->hi[2] = (uint8_t)(acc.zmx[m] + 1);
        }
        n++;
    }
    return n;
}

/* ---- the list -------------------------------------------------------------------- */

void omp_kd_cells_free(omp_kd_cells *k)
{
    free(k->code);
    free(k->cell);
    k->code = NULL;
    k->cell = NULL;
    k->n = 0;
}

ess_status omp_kd_cells_build(const omp_svt *s, int threads, omp_kd_cells *out, ess_error *err)
{
    memset(out, 0, sizeof *out);
    for (int a = 0; a < 3; a++) {
        out->dims[a] = s->dims[a];
        out->nc[a] = (s->dims[a] + ESS_KD_CELL - 1) / ESS_KD_CELL;
    }
    const int T = threads > 0 ? threads : 1;
    /* the non-empty bricks' Morton codes, sorted */
    uint64_t nb = 0;
    for (uint64_t b = 0; b < s->bricks; b++) nb += s->slot[b] != SVT_EMPTY;
    if (nb == 0) return ESS_OK;
    uint64_t *keys = malloc(sizeof(uint64_t) * 2 * nb);
    uint64_t *start = malloc(sizeof(uint64_t) * (nb + 1));
    if (!keys || !start) {
        free(keys);
        free(start);
        return ess_fail(err, ESS_E_NOMEM, "omp kd cells: out of memory for %llu bricks", (unsigned long long)nb);
    }
    uint64_t w = 0;
    for (int32_t bz = 0; bz < s->nb[2]; bz++)
        for (int32_t by = 0; by < s->nb[1]; by++)
            for (int32_t bx = 0; bx < s->nb[0]; bx++)
                if (s->slot[((uint64_t)bz * s->nb[1] + (uint64_t)by) * s->nb[0] + (uint64_t)bx] != SVT_EMPTY)
                    keys[w++] = omp_kd_morton((uint32_t)bx, (uint32_t)by, (uint32_t)bz);
    unsigned bits = 0;
    while (bits < 63 && (((uint64_t)1 << bits) < (uint64_t)s->nb[0] || ((uint64_t)1 << bits) < (uint64_t)s->nb[1] ||
                         ((uint64_t)1 << bits) < (uint64_t)s->nb[2]))
        bits++;
    if (omp_radix_sort_u64(keys, keys + nb, (size_t)nb, bits ? 3 * bits : 1, T)) {
        free(keys);
        free(start);
        return ess_fail(err, ESS_E_NOMEM, "omp kd cells: out of memory for sorting %llu bricks", (unsigned long long)nb);
    }
    /* per brick its cell count, then their places by a prefix sum */
    const int64_t NB = (int64_t)nb;
#pragma omp parallel for schedule(dynamic, 16) num_threads(NB < PAR_BRICKS ? 1 : T)
    for (int64_t i = 0; i < NB; i++) {
        const uint64_t k = keys[i];
        start[i] = (uint64_t)brick_cells(s, k, NULL);
    }
    uint64_t n = 0;
    for (uint64_t i = 0; i < nb; i++) {
        const uint64_t c = start[i];
        start[i] = n;
        n += c;
    }
    start[nb] = n;
    out->code = malloc(sizeof(uint64_t) * (n ? n : 1));
    out->cell = malloc(sizeof(omp_kd_cell) * (n ? n : 1));
    if (!out->code || !out->cell) {
        free(keys);
        free(start);
        omp_kd_cells_free(out);
        return ess_fail(err, ESS_E_NOMEM, "omp kd cells: out of memory for %llu macro cells", (unsigned long long)n);
    }
#pragma omp parallel for schedule(dynamic, 16) num_threads(NB < PAR_BRICKS ? 1 : T)
    for (int64_t i = 0; i < NB; i++) {
        const uint64_t k = keys[i];
        omp_kd_cell *c = out->cell + start[i];
        const int m = brick_cells(s, k, c);
        for (int j = 0; j < m; j++) out->code[start[i] + (uint64_t)j] = omp_kd_morton(c[j].c[0], c[j].c[1], c[j].c[2]);
    }
    free(keys);
    free(start);
    out->n = n;
    return ESS_OK;
}

/* ---- the slot reduction ----------------------------------------------------------- */

static inline void clear_slots(const ess_kd_plan *plan, ess_kd_box *slots)
{
    for (int a = 0; a < 3; a++)
        for (int t = 0; t <= plan->bins; t++) ess_kd_box_clear(&slots[a * ESS_KD_MAX_SLOTS + t]);
}

void omp_kd_reduce(const omp_kd_cell *cells, uint64_t b, uint64_t e, const int32_t clo[3], const int32_t chi[3],
                   const ess_kd_plan *plan, ess_kd_box *slots)
{
    clear_slots(plan, slots);
    for (uint64_t i = b; i < e; i++) {
        const omp_kd_cell *c = &cells[i];
        if (clo && (c->c[0] < clo[0] || c->c[0] > chi[0] || c->c[1] < clo[1] || c->c[1] > chi[1] ||
                    c->c[2] < clo[2] || c->c[2] > chi[2]))
            continue;
        ess_kd_box box;
        omp_kd_cell_box(c, &box);
        for (int a = 0; a < 3; a++)
            ess_kd_box_union(&slots[a * ESS_KD_MAX_SLOTS + ess_kd_slot(plan, a, c->c[a])], &box);
    }
}

int omp_kd_reduce_par(const omp_kd_cell *cells, uint64_t b, uint64_t e, const int32_t clo[3], const int32_t chi[3],
                      const ess_kd_plan *plan, int threads, ess_kd_box *slots)
{
    const int T = threads > 0 ? threads : 1;
    ess_kd_box *priv = malloc(sizeof(ess_kd_box) * 3 * ESS_KD_MAX_SLOTS * (size_t)T);
    if (!priv) return 0;
    int used = 1;
#pragma omp parallel num_threads(T)
    {
        const int nt = omp_get_num_threads(), t = omp_get_thread_num();
        const uint64_t n = e - b, c0 = b + n * (uint64_t)t / (uint64_t)nt, c1 = b + n * (uint64_t)(t + 1) / (uint64_t)nt;
        omp_kd_reduce(cells, c0, c1, clo, chi, plan, priv + (size_t)t * 3 * ESS_KD_MAX_SLOTS);
#pragma omp single
        used = nt;
    }
    clear_slots(plan, slots);
    for (int t = 0; t < used; t++)
        for (int a = 0; a < 3; a++)
            for (int s = 0; s <= plan->bins; s++)
                ess_kd_box_union(&slots[a * ESS_KD_MAX_SLOTS + s], &priv[((size_t)t * 3 + (size_t)a) * ESS_KD_MAX_SLOTS + s]);
    free(priv);
    return 1;
}

int omp_kd_root_box(const omp_kd_cells *k, int threads, ess_kd_box *box)
{
    /* a plan of one bin and no cut puts every cell into slot 0 of every axis */
    ess_kd_plan all;
    memset(&all, 0, sizeof all);
    all.bins = 1;
    all.cut_axis = -1;
    ess_kd_box slots[3 * ESS_KD_MAX_SLOTS];
    if (k->n >= OMP_KD_PAR_CELLS && threads > 1) {
        if (!omp_kd_reduce_par(k->cell, 0, k->n, NULL, NULL, &all, threads, slots)) return 0;
    } else {
        omp_kd_reduce(k->cell, 0, k->n, NULL, NULL, &all, slots);
    }
    *box = slots[0];
    return 1;
}
