/* The split rule of the k-d trees built on the macro-cell raster (paper
 * §3.2.2, `--builder binned` and `--builder parallel`, on both backends),
 * written once for the C and the CUDA compilers so that every builder that
 * uses it makes the same tree from the same occupancy.
 *
 * Macro cells are the 8^3 blocks of the volume (ESS_KD_CELL). A node has a
 * tight voxel box [lo, hi) and a region: the cells it owns (a box of cells,
 * cut by the planes of its ancestors). All occupied voxels of its box lie in
 * its region's cells and vice versa, so the tight box of any raster-aligned
 * part of the node is the union of the tight boxes of its cells there.
 *
 * Candidate planes lie on the raster, strictly inside the node's box. Along
 * an axis the box touches n + 1 cell columns (n interior raster planes);
 * with N bins, bin i holds columns [floor(i (n+1) / N), floor((i+1) (n+1) / N)),
 * and the candidates are the N - 1 bin boundaries that fall strictly inside
 * (N > n: every raster plane). Equal boundaries are the same plane twice.
 *
 * A node's reduction yields, per axis, the union of its cells' boxes per
 * slot: the bins, with the bin holding the max-leaf-size cut (if the node
 * has one, on its axis) split in two at that cut, so N + 1 slots at most. The
 * choice from the slots: lowest cost (volume of the left tight box plus the
 * right one), then lowest axis, then lowest plane; kept only if it removes at
 * least 1/1000 of the node's volume; otherwise a node above the max leaf
 * size is cut at the raster plane nearest its longest axis' middle. The
 * CPU sweep builder (kd.c) uses the same halting and middle-cut rules with
 * its own plane step. */
#ifndef ESSBENCH_KD_RULE_H
#define ESSBENCH_KD_RULE_H

#include <stdint.h>

#include "hd.h"
#include "hierarchy.h"

#define ESS_KD_CELL 8
#define ESS_KD_CELL_LOG 3
#define ESS_KD_MAX_BINS 255                    /* --bins N: 2..255 */
#define ESS_KD_MAX_SLOTS (ESS_KD_MAX_BINS + 1) /* per axis, with the middle cut */

/* A box under construction: empty while lo > hi (the identity of union). */
typedef struct ess_kd_box {
    int32_t lo[3], hi[3];
} ess_kd_box;

ESS_HD void ess_kd_box_clear(ess_kd_box *b)
{
    for (int a = 0; a < 3; a++) {
        b->lo[a] = INT32_MAX;
        b->hi[a] = INT32_MIN;
    }
}

ESS_HD int ess_kd_box_empty(const ess_kd_box *b) { return b->lo[0] > b->hi[0]; }

ESS_HD void ess_kd_box_union(ess_kd_box *b, const ess_kd_box *o)
{
    for (int a = 0; a < 3; a++) {
        b->lo[a] = o->lo[a] < b->lo[a] ? o->lo[a] : b->lo[a];
        b->hi[a] = o->hi[a] > b->hi[a] ? o->hi[a] : b->hi[a];
    }
}

ESS_HD uint64_t ess_kd_volume(const int32_t lo[3], const int32_t hi[3])
{
    return (uint64_t)(hi[0] - lo[0]) * (uint64_t)(hi[1] - lo[1]) * (uint64_t)(hi[2] - lo[2]);
}

/* Halting (paper §4.3), before any split is tried: 1 if the node at this
 * depth (root: 1) is a leaf. deep: volume <= 8^3; shallow: volume below 10 %
 * of the root's. The renderers' stack bounds the height. */
ESS_HD int ess_kd_halts(uint64_t vol, int depth, int deep, uint64_t root_vol)
{
    if (depth >= ESS_HIERARCHY_MAX_HEIGHT) return 1;
    return deep ? vol <= 512u : vol * 10u < root_vol;
}

/* The split is worth keeping: it removes at least 1/1000 of the volume. */
ESS_HD int ess_kd_worth(uint64_t vol, uint64_t cost) { return (vol - cost) * 1000u >= vol; }

/* The max-leaf-size cut of a node above m^3 that the cost function left
 * whole: along the longest axis (lowest on ties), the multiple of g nearest
 * the middle lo + extent/2 (the lower on ties), strictly inside the box; an
 * axis without such a plane passes to the next longest. Returns 0 if no
 * axis has one (then the node stays a leaf). */
ESS_HD int ess_kd_middle_cut(const int32_t lo[3], const int32_t hi[3], int32_t g, int *axis, int32_t *plane)
{
    int order[3] = {0, 1, 2};
    for (int i = 0; i < 3; i++)
        for (int j = i + 1; j < 3; j++)
            if (hi[order[j]] - lo[order[j]] > hi[order[i]] - lo[order[i]] ||
                (hi[order[j]] - lo[order[j]] == hi[order[i]] - lo[order[i]] && order[j] < order[i])) {
                int t = order[i];
                order[i] = order[j];
                order[j] = t;
            }
    for (int i = 0; i < 3; i++) {
        const int a = order[i];
        const int32_t m = lo[a] + (hi[a] - lo[a]) / 2;
        const int32_t p0 = m - m % g, p1 = p0 + g;
        const int ok0 = p0 > lo[a], ok1 = p1 < hi[a];
        if (ok0 && (!ok1 || m - p0 <= p1 - m)) {
            *axis = a;
            *plane = p0;
            return 1;
        }
        if (ok1) {
            *axis = a;
            *plane = p1;
            return 1;
        }
    }
    return 0;
}

/* The raster along one axis of a node's box [lo, hi): the first interior
 * raster plane, as a cell index k0 (plane at 8 k0), and their number n. */
typedef struct ess_kd_raster {
    int32_t k0, n;
} ess_kd_raster;

ESS_HD ess_kd_raster ess_kd_raster_of(int32_t lo, int32_t hi)
{
    ess_kd_raster r;
    r.k0 = (lo >> ESS_KD_CELL_LOG) + 1;
    r.n = ((hi - 1) >> ESS_KD_CELL_LOG) - r.k0 + 1;
    if (r.n < 0) r.n = 0;
    return r;
}

/* The bin (0..N-1) of the cell with index c along the axis. 32-bit
 * arithmetic suffices (n <= ESS_MAX_AXIS / 8 cells, N <= 255: products below 2^22) and
 * is what the GPU divides fast; it runs per cell, axis and level. */
ESS_HD int ess_kd_bin(ess_kd_raster r, int32_t c, int bins)
{
    int32_t col = c - r.k0 + 1;
    if (col < 0) col = 0;
    if (col > r.n) col = r.n;
    const int32_t b = ((col + 1) * bins + r.n) / (r.n + 1) - 1; /* ceil((col+1) N / (n+1)) - 1 */
    return b < bins - 1 ? (int)b : bins - 1;
}

/* Candidate i (1..N-1): the cell index of its plane, or -1 if that bin
 * boundary is not strictly inside the box. */
ESS_HD int32_t ess_kd_candidate(ess_kd_raster r, int i, int bins)
{
    const int32_t col = (int32_t)i * (r.n + 1) / bins;
    return col >= 1 && col <= r.n ? r.k0 - 1 + col : -1;
}

/* What a node needs before its reduction: its rasters, and the middle cut
 * (cut_axis -1: none) when it is above the max leaf size. */
typedef struct ess_kd_plan {
    ess_kd_raster r[3];
    int bins;
    int cut_axis;
    int32_t cut_cell;   /* the middle cut's plane as a cell index */
} ess_kd_plan;

/* mls3: m^3, 0 for no max leaf size. */
ESS_HD ess_kd_plan ess_kd_plan_of(const int32_t lo[3], const int32_t hi[3], int bins, uint64_t mls3)
{
    ess_kd_plan p;
    for (int a = 0; a < 3; a++) p.r[a] = ess_kd_raster_of(lo[a], hi[a]);
    p.bins = bins;
    p.cut_axis = -1;
    p.cut_cell = 0;
    int axis;
    int32_t plane;
    if (mls3 && ess_kd_volume(lo, hi) > mls3 && ess_kd_middle_cut(lo, hi, ESS_KD_CELL, &axis, &plane)) {
        p.cut_axis = axis;
        p.cut_cell = plane >> ESS_KD_CELL_LOG;
    }
    return p;
}

/* The slot (0..N) along axis a of the cell with index c. */
ESS_HD int ess_kd_slot(const ess_kd_plan *p, int a, int32_t c)
{
    const int b = ess_kd_bin(p->r[a], c, p->bins);
    return b + (a == p->cut_axis && c >= p->cut_cell);
}

/* A node's decision. */
typedef struct ess_kd_choice {
    int split;              /* 0: leaf */
    int axis;
    int32_t plane;          /* voxels */
    ess_kd_box child[2];    /* tight boxes of the two sides */
} ess_kd_choice;

/* The decision from a node's slot boxes slots[a * stride + s] (s = 0..N on
 * every axis, stride > N; a slot holding no cell is empty). Halting is the
 * caller's (ess_kd_halts), before the reduction. nmax >= N bounds the loops:
 * a CUDA caller whose slots are a register array passes a constant, so that
 * the loops unroll and every index is known at compile time (a slot array
 * indexed at run time, or a pointer that picks the left or the right box,
 * puts them in local memory: most of the choose kernel's time on the GPU).
 * The unions go into L or R by a branch on the slot, for the same reason. */
ESS_HD ess_kd_choice ess_kd_choose_upto(const ess_kd_plan *p, const int32_t lo[3], const int32_t hi[3],
                                        const ess_kd_box *slots, int stride, int nmax)
{
    ess_kd_choice ch;
    ch.split = 0;
    ch.axis = -1;
    ch.plane = 0;
    const uint64_t vol = ess_kd_volume(lo, hi);
    uint64_t best = 0;
    int found = 0;
    const int N = p->bins;
    /* the middle cut's sides, gathered on the way: slots up to the split
     * bin's lower half are left (taken in the loop over the axes, where the
     * axis is known at compile time once it unrolls) */
    ess_kd_box ML, MR;
    ess_kd_box_clear(&ML);
    ess_kd_box_clear(&MR);
ESS_UNROLL
    for (int a = 0; a < 3; a++) {
        const ess_kd_box *s = slots + a * stride;
        const int nslots = N + (a == p->cut_axis);
        /* the bin holding the middle cut (its cell's bin) splits in two */
        const int q = a == p->cut_axis ? ess_kd_bin(p->r[a], p->cut_cell, N) : N;
        if (a == p->cut_axis) {
ESS_UNROLL
            for (int t = 0; t <= nmax; t++) {
                if (t > N) break;
                if (ess_kd_box_empty(&s[t])) continue;
                if (t <= q) ess_kd_box_union(&ML, &s[t]);
                else ess_kd_box_union(&MR, &s[t]);
            }
        }
        int32_t prev = -1;
ESS_UNROLL
        for (int i = 1; i < nmax; i++) {
            if (i >= N) break;
            const int32_t k = ess_kd_candidate(p->r[a], i, N);
            /* a plane met again (the bins between hold no column, so no
             * cell) has the same sides and cannot win under the strict <:
             * skipping it keeps N > n at O(n N) work, not O(N^2) */
            if (k < 0 || k == prev) continue;
            prev = k;
            const int first_right = i <= q ? i : i + 1; /* slots >= this are right of the plane */
            ess_kd_box L, R;
            ess_kd_box_clear(&L);
            ess_kd_box_clear(&R);
ESS_UNROLL
            for (int t = 0; t <= nmax; t++) {
                if (t >= nslots) break;
                if (ess_kd_box_empty(&s[t])) continue;
                if (t < first_right) ess_kd_box_union(&L, &s[t]);
                else ess_kd_box_union(&R, &s[t]);
            }
            if (ess_kd_box_empty(&L) || ess_kd_box_empty(&R)) continue;
            const uint64_t cost = ess_kd_volume(L.lo, L.hi) + ess_kd_volume(R.lo, R.hi);
            if (!found || cost < best) {
                found = 1;
                best = cost;
                ch.axis = a;
                ch.plane = k << ESS_KD_CELL_LOG;
                ch.child[0] = L;
                ch.child[1] = R;
            }
        }
    }
    if (found && ess_kd_worth(vol, best)) {
        ch.split = 1;
        return ch;
    }
    ch.axis = -1;
    if (p->cut_axis < 0) return ch;
    if (ess_kd_box_empty(&ML) || ess_kd_box_empty(&MR)) return ch; /* cannot happen for a tight box */
    ch.split = 1;
    ch.axis = p->cut_axis;
    ch.plane = p->cut_cell << ESS_KD_CELL_LOG;
    ch.child[0] = ML;
    ch.child[1] = MR;
    return ch;
}

/* The same with its loops bounded by the node's own bins. */
ESS_HD ess_kd_choice ess_kd_choose_in(const ess_kd_plan *p, const int32_t lo[3], const int32_t hi[3],
                                      const ess_kd_box *slots, int stride)
{
    return ess_kd_choose_upto(p, lo, hi, slots, stride, p->bins);
}

/* The same with the builders' layout, ESS_KD_MAX_SLOTS slots an axis. */
ESS_HD ess_kd_choice ess_kd_choose(const ess_kd_plan *p, const int32_t lo[3], const int32_t hi[3],
                                   const ess_kd_box *slots)
{
    return ess_kd_choose_in(p, lo, hi, slots, ESS_KD_MAX_SLOTS);
}

#endif
