/* The occupancy rule of classify.h over a whole volume: the one
 * implementation behind every classification of the OpenMP backend (the
 * voxel mask and brick flags of classify.c, the SVT bricks of svt.c).
 *
 * The volume is walked in boxes of at most 32^3 voxels (a row of a box is
 * one 32-bit word of occupancy bits), each evaluated on its halo by
 * occupancy_box.h. A box's halo is read with those of its neighbours along
 * x, a row of boxes at a time: long sequential runs, where a box alone would
 * read 34 short pieces 34 times over, and the column ranges that decide
 * most empty boxes at once come out of the same pass. Scratch is per thread
 * (about 5 MiB for float voxels, 2 MiB for uint8), never per volume.
 *
 * A thread owns whole "units" (cubes of a given edge from the origin), so a
 * consumer that keeps one record per unit-aligned brick has one writer per
 * record; boxes never straddle a unit. With early exits (brick flags only)
 * the rows of a brick stop being evaluated at its first occupied voxel, and
 * a consumer may turn down boxes it no longer needs before they are read.
 *
 * Everything here is static: svt.c, which white-box tests compile in on
 * their own, carries its own copy, so they test the code the plugin runs. */
#ifndef ESS_OMP_OCCUPANCY_H
#define ESS_OMP_OCCUPANCY_H

#include "occupancy_box.h"

#define OCC_SPAN 1024 /* most voxels along x of one halo read */

/* ---- the walk ---------------------------------------------------------------- */

/* What a consumer gets of one box [o, o+n). */
typedef struct omp_occ_box {
    int32_t o[3], n[3];
    const uint32_t *words;   /* row (k, j) at k*32 + j, bit x; NULL: the box is empty */
    uint64_t count;          /* occupied voxels (with early exits, of the rows evaluated) */
} omp_occ_box;

typedef struct omp_occ_walk {
    const ess_volume *vol;
    const omp_occ_rule *rule;
    int64_t unit;    /* a thread's share: whole cubes of this edge from the origin, cut into boxes */
    int64_t brick;   /* > 0: early exits, a brick of this edge is done at its first occupied voxel */
    /* optional: 1 iff nothing more is wanted of the box (asked before it is read) */
    int (*unwanted)(void *arg, const int32_t o[3], const int32_t n[3]);
    /* the box's result, in order within a unit; nonzero: out of memory */
    int (*done)(void *arg, const omp_occ_box *b);
    void *arg;
} omp_occ_walk;

/* The end of the box that starts at x: at most 32 voxels, inside its unit. */
static inline int32_t occ_box_end(int32_t x, int64_t U, int32_t x1)
{
    const int64_t ue = ((int64_t)x / U + 1) * U;
    const int64_t e = (int64_t)x + OCC_BOX < ue ? (int64_t)x + OCC_BOX : ue;
    return e < x1 ? (int32_t)e : x1;
}

/* rows: the halo rows from the fill; cols: their column ranges, minima then
 * maxima, stride values each; off: where the box's halo starts in a row. */
#define OCC_BOX_CALL(SUF, W)                                                                            \
    occ_box_##SUF(r, (const W *)rows + off, stride, (const W *)cols + off, (const W *)cols + stride + off, n, g, \
                  sc, words)
static inline int64_t occ_box_any(const omp_occ_rule *r, int nan_free, const void *rows, const void *cols,
                                  size_t off, size_t stride, const int32_t n[3], const omp_occ_groups *g, void *sc,
                                  uint32_t *words)
{
    switch (r->type) {
    case ESS_VOXEL_U8: return OCC_BOX_CALL(u8, uint8_t);
    case ESS_VOXEL_U16: return OCC_BOX_CALL(u16, uint16_t);
    case ESS_VOXEL_I16: return OCC_BOX_CALL(i16, int16_t);
    default: return nan_free ? OCC_BOX_CALL(f32n, float) : OCC_BOX_CALL(f32, float);
    }
}

#define OCC_FILL_CALL(SUF, W)                                                                           \
    occ_fill_##SUF(vol->data, dims, o[1], n[1], o[2], n[2], xa, xb, rows, stride, cols, (W *)cols + stride)
static inline void occ_fill_any(const ess_volume *vol, int nan_free, const int32_t dims[3], const int32_t o[3],
                                const int32_t n[3], int32_t xa, int32_t xb, void *rows, void *cols,
                                size_t stride)
{
    switch (vol->type) {
    case ESS_VOXEL_U8: OCC_FILL_CALL(u8, uint8_t); break;
    case ESS_VOXEL_U16: OCC_FILL_CALL(u16, uint16_t); break;
    case ESS_VOXEL_I16: OCC_FILL_CALL(i16, int16_t); break;
    case ESS_VOXEL_F32:
        if (nan_free) OCC_FILL_CALL(f32n, float);
        else OCC_FILL_CALL(f32, float);
        break;
    default:
        if (nan_free) OCC_FILL_CALL(f64n, float);
        else OCC_FILL_CALL(f64, float);
        break;
    }
}

/* Walks the volume in parallel: a work item is a row of units along x (about
 * OCC_SPAN voxels), taken box row by box row, each box row's halo read in
 * pieces of at most OCC_SPAN voxels (only from the first to the last box
 * still wanted). *occupied (optional) gets the sum of the boxes' counts.
 * Results do not depend on the thread count: each box is evaluated the same
 * way wherever it runs, and a unit's boxes in the same order. */
static inline ess_status omp_occ_walk_run(const omp_occ_walk *w, uint64_t *occupied, ess_error *err)
{
    const ess_volume *vol = w->vol;
    const int32_t dims[3] = {(int32_t)vol->dims[0], (int32_t)vol->dims[1], (int32_t)vol->dims[2]};
    const int64_t U = w->unit;
    int64_t nu[3];
    for (int a = 0; a < 3; a++) nu[a] = ((int64_t)dims[a] + U - 1) / U;
    const int64_t K = U < OCC_SPAN ? OCC_SPAN / U : 1; /* units per item */
    const int64_t ix = (nu[0] + K - 1) / K, items = ix * nu[1] * nu[2];
    const size_t wsize = occ_wsize(vol->type);
    /* The backend trusts vol->nonfinite, the count of NaN and +-Inf that
     * ess_volume_open and ess_volume_wrap make (src/volume.c): at 0 the float
     * passes skip the NaN mapping (occupancy_box.h). A NaN there all the same
     * would pass through the plain min/max and give wrong regions (never an
     * index out of the tables: ess_tf_pos maps NaN to 0). A NaN-free float64
     * stays NaN-free narrowed to float; the infinities that narrowing can
     * make are ordered by plain min and max. */
    const int nan_free = vol->nonfinite == 0;
    const size_t stride = (size_t)(dims[0] < OCC_SPAN ? dims[0] : OCC_SPAN) + 2;
    uint64_t total = 0;
    int failed = 0;
#pragma omp parallel reduction(+ : total) reduction(| : failed)
    {
        uint32_t words[OCC_WORDS];
        void *sc = malloc(OCC_SCRATCH_BYTES);
        void *rows = malloc(wsize * stride * OCC_HALO * OCC_HALO), *cols = malloc(wsize * stride * 2);
        if (!sc || !rows || !cols) failed = 1;
#pragma omp for schedule(dynamic, 1)
        for (int64_t it = 0; it < items; it++) {
            if (failed) continue;
            const int64_t ux = (it % ix) * K, uy = (it / ix) % nu[1], uz = it / (ix * nu[1]);
            const int64_t xe = (ux + K) * U, ye = (uy + 1) * U, ze = (uz + 1) * U;
            const int32_t x0 = (int32_t)(ux * U), x1 = xe < dims[0] ? (int32_t)xe : dims[0];
            const int32_t y0 = (int32_t)(uy * U), y1 = ye < dims[1] ? (int32_t)ye : dims[1];
            const int32_t z0 = (int32_t)(uz * U), z1 = ze < dims[2] ? (int32_t)ze : dims[2];
            int32_t o[3], n[3];
            for (o[2] = z0; o[2] < z1; o[2] = occ_box_end(o[2], U, z1)) {
                n[2] = occ_box_end(o[2], U, z1) - o[2];
                for (o[1] = y0; o[1] < y1; o[1] = occ_box_end(o[1], U, y1)) {
                    n[1] = occ_box_end(o[1], U, y1) - o[1];
                    for (int32_t cx = x0; cx < x1;) {
                        /* a piece: whole boxes from cx, read from the first to
                         * the last box still wanted */
                        int32_t ce = cx, fa = -1, fb = -1;
                        while (ce < x1) {
                            const int32_t e = occ_box_end(ce, U, x1);
                            if (e - cx > OCC_SPAN) break;
                            o[0] = ce;
                            n[0] = e - ce;
                            if (!w->unwanted || !w->unwanted(w->arg, o, n)) {
                                if (fa < 0) fa = ce;
                                fb = e;
                            }
                            ce = e;
                        }
                        if (fa >= 0) occ_fill_any(vol, nan_free, dims, o, n, fa, fb, rows, cols, stride);
                        for (o[0] = fa; fa >= 0 && o[0] < fb; o[0] += n[0]) {
                            n[0] = occ_box_end(o[0], U, fb) - o[0];
                            if (w->unwanted && w->unwanted(w->arg, o, n)) continue;
                            omp_occ_groups g;
                            omp_occ_groups_of(&g, w->brick, o, n);
                            /* the box's halo rows start at its voxel o - 1, index o - fa */
                            const int64_t c =
                                occ_box_any(w->rule, nan_free, rows, cols, (size_t)(o[0] - fa), stride, n, &g, sc,
                                            words);
                            omp_occ_box b = {{o[0], o[1], o[2]}, {n[0], n[1], n[2]}, c < 0 ? NULL : words,
                                             c < 0 ? 0 : (uint64_t)c};
                            total += b.count;
                            if (w->done(w->arg, &b)) failed = 1;
                        }
                        cx = ce;
                    }
                }
            }
        }
        free(cols);
        free(rows);
        free(sc);
    }
    if (failed) return ess_fail(err, ESS_E_NOMEM, "omp: out of memory classifying the volume");
    if (occupied) *occupied = total;
    return ESS_OK;
}

#endif
