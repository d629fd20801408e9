/* The brute-force reference of every k-d builder, shared by test_kd.c (the
 * sweep builder) and test_kd_cells.c (the raster builders): from the
 * plugin's classification mask, tight boxes by triple loops, the cost of
 * every candidate plane from per-slab ranges gathered voxel by voxel, and a
 * node-by-node check of a whole tree against them. It does not use
 * essbench/kd_rule.h: the candidate planes, the middle cut and the halting
 * rules are written out again from their definitions. */
#ifndef ESS_TEST_KD_CHECK_H
#define ESS_TEST_KD_CHECK_H

#include "support.h"

#include "essbench/tree_stats.h"

/* ---- the occupancy and brute-force box queries --------------------------- */

typedef struct occ {
    uint8_t *m;
    int64_t d[3];
    uint64_t count;
} occ;

static inline int occ_at(const occ *o, int64_t x, int64_t y, int64_t z) { return o->m[x + o->d[0] * (y + o->d[1] * z)]; }

static inline uint64_t vol3(const int32_t lo[3], const int32_t hi[3])
{
    return (uint64_t)(hi[0] - lo[0]) * (uint64_t)(hi[1] - lo[1]) * (uint64_t)(hi[2] - lo[2]);
}

static inline int ref_tight(const occ *o, const int32_t lo[3], const int32_t hi[3], int32_t tl[3], int32_t th[3])
{
    int any = 0;
    for (int a = 0; a < 3; a++) {
        tl[a] = INT32_MAX;
        th[a] = INT32_MIN;
    }
    for (int64_t z = lo[2]; z < hi[2]; z++)
        for (int64_t y = lo[1]; y < hi[1]; y++)
            for (int64_t x = lo[0]; x < hi[0]; x++) {
                if (!occ_at(o, x, y, z)) continue;
                any = 1;
                const int64_t p[3] = {x, y, z};
                for (int a = 0; a < 3; a++) {
                    if (p[a] < tl[a]) tl[a] = (int32_t)p[a];
                    if (p[a] + 1 > th[a]) th[a] = (int32_t)p[a] + 1;
                }
            }
    return any;
}

/* Per slab of each axis, the range of the occupied voxels along the two
 * other axes (in increasing axis order), gathered voxel by voxel. */
typedef struct ref_slab {
    int any;
    int32_t mn[2], mx[2];
} ref_slab;

static inline void ref_slabs(const occ *o, const int32_t lo[3], const int32_t hi[3], ref_slab *sl[3])
{
    for (int a = 0; a < 3; a++)
        for (int32_t k = 0; k < hi[a] - lo[a]; k++) {
            sl[a][k].any = 0;
            sl[a][k].mn[0] = sl[a][k].mn[1] = INT32_MAX;
            sl[a][k].mx[0] = sl[a][k].mx[1] = INT32_MIN;
        }
    for (int64_t z = lo[2]; z < hi[2]; z++)
        for (int64_t y = lo[1]; y < hi[1]; y++)
            for (int64_t x = lo[0]; x < hi[0]; x++) {
                if (!occ_at(o, x, y, z)) continue;
                const int32_t p[3] = {(int32_t)x, (int32_t)y, (int32_t)z};
                for (int a = 0; a < 3; a++) {
                    ref_slab *s = &sl[a][p[a] - lo[a]];
                    s->any = 1;
                    int k = 0;
                    for (int b = 0; b < 3; b++) {
                        if (b == a) continue;
                        if (p[b] < s->mn[k]) s->mn[k] = p[b];
                        if (p[b] > s->mx[k]) s->mx[k] = p[b];
                        k++;
                    }
                }
            }
}

/* The tight box of slabs [k0, k1) of axis a: a plain loop. */
static inline int ref_side(ref_slab *const sl[3], int a, const int32_t lo[3], int32_t k0, int32_t k1, int32_t bl[3],
                           int32_t bh[3])
{
    int any = 0;
    for (int32_t k = k0; k < k1; k++) {
        const ref_slab *s = &sl[a][k];
        if (!s->any) continue;
        if (!any) {
            bl[a] = lo[a] + k;
            int j = 0;
            for (int b = 0; b < 3; b++)
                if (b != a) {
                    bl[b] = s->mn[j];
                    bh[b] = s->mx[j] + 1;
                    j++;
                }
        }
        any = 1;
        bh[a] = lo[a] + k + 1;
        int j = 0;
        for (int b = 0; b < 3; b++)
            if (b != a) {
                if (s->mn[j] < bl[b]) bl[b] = s->mn[j];
                if (s->mx[j] + 1 > bh[b]) bh[b] = s->mx[j] + 1;
                j++;
            }
    }
    return any;
}

/* ---- the rules, written out again ------------------------------------------ */

/* What a builder is asked for: bins 0 is the sweep (candidates and middle
 * cuts on multiples of step), else the raster builders (candidates the bin
 * boundaries of the 8^3 raster, middle cuts on multiples of 8). */
typedef struct kd_rules {
    ess_kd_halt halt;
    uint32_t mls;
    uint32_t step;
    uint32_t bins;
} kd_rules;

/* The candidate planes of axis a of the box [lo, hi), ascending (repeats
 * allowed); returns their number. */
static inline int ref_candidates(const kd_rules *r, const int32_t lo[3], const int32_t hi[3], int a, int32_t *planes)
{
    int n = 0;
    if (!r->bins) {
        for (int32_t p = lo[a] + 1; p < hi[a]; p++)
            if (p % (int32_t)r->step == 0) planes[n++] = p;
        return n;
    }
    /* the interior raster planes; the box meets one cell column more */
    int32_t raster[8192];
    int nr = 0;
    for (int32_t p = lo[a] + 1; p < hi[a]; p++)
        if (p % 8 == 0) raster[nr++] = p;
    for (uint32_t i = 1; i < r->bins; i++) {
        const int64_t col = (int64_t)i * (nr + 1) / r->bins; /* the first column of bin i */
        if (col >= 1 && col <= nr) planes[n++] = raster[col - 1];
    }
    return n;
}

/* The cheapest candidate: lowest cost, then lowest axis, then lowest plane. */
static inline int ref_best(const kd_rules *r, ref_slab *const sl[3], const int32_t lo[3], const int32_t hi[3],
                           uint64_t *cost, int *axis, int32_t *plane)
{
    int found = 0;
    int32_t *planes = malloc(sizeof(int32_t) * 70000);
    assert_non_null(planes);
    for (int a = 0; a < 3; a++) {
        const int n = ref_candidates(r, lo, hi, a, planes);
        for (int i = 0; i < n; i++) {
            const int32_t p = planes[i];
            int32_t l0[3], l1[3], r0[3], r1[3];
            if (!ref_side(sl, a, lo, 0, p - lo[a], l0, l1) || !ref_side(sl, a, lo, p - lo[a], hi[a] - lo[a], r0, r1))
                continue;
            uint64_t c = vol3(l0, l1) + vol3(r0, r1);
            if (!found || c < *cost) {
                found = 1;
                *cost = c;
                *axis = a;
                *plane = p;
            }
        }
    }
    free(planes);
    return found;
}

/* The max-leaf-size cut: the longest axis first (lowest on ties), on it the
 * lattice plane (multiple of g) strictly inside nearest lo + extent/2, the
 * lower one on ties; an axis without a lattice plane passes to the next. */
static inline int ref_middle(const int32_t lo[3], const int32_t hi[3], int32_t g, int *axis, int32_t *plane)
{
    int used[3] = {0, 0, 0};
    for (int round = 0; round < 3; round++) {
        int a = -1;
        for (int b = 0; b < 3; b++)
            if (!used[b] && (a < 0 || hi[b] - lo[b] > hi[a] - lo[a])) a = b;
        used[a] = 1;
        const int32_t m = lo[a] + (hi[a] - lo[a]) / 2;
        int32_t best = -1;
        for (int32_t p = lo[a] + 1; p < hi[a]; p++) {
            if (p % g) continue;
            const int32_t d = p > m ? p - m : m - p, db = best > m ? best - m : m - best;
            if (best < 0 || d < db) best = p; /* ascending p: ties keep the lower */
        }
        if (best >= 0) {
            *axis = a;
            *plane = best;
            return 1;
        }
    }
    return 0;
}

/* ---- the properties of one tree --------------------------------------------- */

static inline int same_box(const int32_t al[3], const int32_t ah[3], const int32_t bl[3], const int32_t bh[3])
{
    for (int a = 0; a < 3; a++)
        if (al[a] != bl[a] || ah[a] != bh[a]) return 0;
    return 1;
}

/* The plugin's classification mask. */
static inline void get_occ(const ess_backend_v1 *be, void *ctx, const ess_volume *vol, occ *o)
{
    o->m = malloc(vol->voxels);
    assert_non_null(o->m);
    ess_classify_result res;
    ess_error err;
    assert_int_equal(be->classify(ctx, o->m, &res, NULL, &err), ESS_OK);
    for (int a = 0; a < 3; a++) o->d[a] = (int64_t)vol->dims[a];
    o->count = res.occupied_voxels;
}

/* Node by node: the layout, tight boxes, the halting rules, each split the
 * reference's choice (or its middle cut) with children the tight boxes of
 * both sides, leaves disjoint and covering every occupied region, and the
 * tree statistics. */
static inline void kd_check_tree(const ess_hierarchy *h, const occ *o, const kd_rules *r)
{
    const int32_t vlo[3] = {0, 0, 0}, vhi[3] = {(int32_t)o->d[0], (int32_t)o->d[1], (int32_t)o->d[2]};
    int32_t rl[3], rh[3];
    if (!ref_tight(o, vlo, vhi, rl, rh)) {
        assert_int_equal(h->count, 0);
        return;
    }
    ess_error err;
    assert_int_equal(ess_hierarchy_check(h, vhi, &err), ESS_OK);
    assert_true(h->count >= 1);
    assert_true(same_box(h->nodes[0].lo, h->nodes[0].hi, rl, rh)); /* root: the tight box of everything */
    assert_int_equal(h->nodes[0].parent, UINT32_MAX);
    const uint64_t root_vol = vol3(rl, rh), m3 = (uint64_t)r->mls * r->mls * r->mls;
    const int deep = r->halt == ESS_HALT_DEEP;
    const int32_t g = r->bins ? 8 : (int32_t)r->step;
    uint32_t *depth = malloc(h->count * sizeof *depth);
    uint8_t *cover = calloc((size_t)o->d[0] * o->d[1] * o->d[2], 1);
    assert_non_null(depth);
    assert_non_null(cover);
    ref_slab *sl[3];
    for (int a = 0; a < 3; a++) sl[a] = malloc(sizeof(ref_slab) * (size_t)o->d[a]);
    depth[0] = 1;
    uint32_t leaves = 0;
    for (uint32_t i = 0; i < h->count; i++) {
        const ess_node *n = &h->nodes[i];
        if (i) {
            assert_true(n->parent < i);
            depth[i] = depth[n->parent] + 1;
        }
        /* every box is tight: moving any face inward loses an occupied voxel */
        int32_t tl[3], th[3];
        assert_true(ref_tight(o, n->lo, n->hi, tl, th));
        assert_true(same_box(n->lo, n->hi, tl, th));
        const uint64_t vol = vol3(n->lo, n->hi);
        /* what the cost function says about this node */
        ref_slabs(o, n->lo, n->hi, sl);
        uint64_t cost = 0;
        int axis = -1;
        int32_t plane = 0;
        const int kept = ref_best(r, sl, n->lo, n->hi, &cost, &axis, &plane) && (vol - cost) * 1000u >= vol;
        const int halted = depth[i] >= ESS_HIERARCHY_MAX_HEIGHT || (deep ? vol <= 512u : vol * 10u < root_vol);
        int maxis = -1;
        int32_t mplane = 0;
        const int has_middle = ref_middle(n->lo, n->hi, g, &maxis, &mplane);
        if (n->first_child == 0) {
            /* a leaf: by a halting rule, or by the cost function and either
             * small enough for MLS or without a lattice plane to cut at */
            leaves++;
            assert_true(halted || (!kept && !(m3 && vol > m3 && has_middle)));
            if (deep && !halted) assert_true(!kept);
            if (m3 && deep && has_middle) assert_true(vol <= m3); /* no MLS leaf above m^3 */
            for (int64_t z = n->lo[2]; z < n->hi[2]; z++)
                for (int64_t y = n->lo[1]; y < n->hi[1]; y++)
                    for (int64_t x = n->lo[0]; x < n->hi[0]; x++) {
                        uint8_t *c = &cover[x + o->d[0] * (y + o->d[1] * z)];
                        assert_int_equal(*c, 0); /* leaves are disjoint */
                        *c = 1;
                    }
            continue;
        }
        assert_false(halted);
        const ess_node *c0 = &h->nodes[n->first_child], *c1 = c0 + 1;
        assert_int_equal(c0->parent, i);
        assert_int_equal(c1->parent, i);
        for (int a = 0; a < 3; a++) {
            /* children inside their parent */
            assert_true(c0->lo[a] >= n->lo[a] && c0->hi[a] <= n->hi[a]);
            assert_true(c1->lo[a] >= n->lo[a] && c1->hi[a] <= n->hi[a]);
        }
        int32_t want_l[2][3], want_h[2][3];
        if (!kept) {
            /* MLS: too large a leaf, cut near the middle of the longest axis */
            assert_true(m3 && vol > m3);
            assert_true(has_middle);
            axis = maxis;
            plane = mplane;
        }
        const int32_t k = plane - n->lo[axis];
        assert_true(ref_side(sl, axis, n->lo, 0, k, want_l[0], want_h[0]));
        assert_true(ref_side(sl, axis, n->lo, k, n->hi[axis] - n->lo[axis], want_l[1], want_h[1]));
        if (!same_box(c0->lo, c0->hi, want_l[0], want_h[0]) || !same_box(c1->lo, c1->hi, want_l[1], want_h[1]))
            fprintf(stderr, "node %u [%d,%d,%d)-[%d,%d,%d): expected the plane %d on axis %d (%s)\n", i, n->lo[0],
                    n->lo[1], n->lo[2], n->hi[0], n->hi[1], n->hi[2], plane, axis, kept ? "cost" : "middle");
        assert_true(same_box(c0->lo, c0->hi, want_l[0], want_h[0]));
        assert_true(same_box(c1->lo, c1->hi, want_l[1], want_h[1]));
        assert_true(c0->hi[axis] <= plane && c1->lo[axis] >= plane);
        if (r->bins) {
            /* the raster builders cut only on the 8^3 raster: a multiple of 8
             * lies between the two sides */
            const int32_t p8 = (c0->hi[axis] + 7) / 8 * 8;
            assert_true(p8 <= c1->lo[axis]);
        } else {
            assert_int_equal(plane % (int32_t)r->step, 0);
        }
    }
    /* every occupied region is inside a leaf */
    for (int64_t i = 0; i < o->d[0] * o->d[1] * o->d[2]; i++)
        if (o->m[i]) assert_int_equal(cover[i], 1);
    /* the statistics */
    ess_tree_stats ts;
    assert_int_equal(ess_tree_stats_compute(h, o->count, &ts, &err), ESS_OK);
    uint32_t height = 0;
    uint64_t leaf_voxels = 0;
    for (uint32_t i = 0; i < h->count; i++) {
        if (depth[i] > height) height = depth[i];
        if (!h->nodes[i].first_child) leaf_voxels += vol3(h->nodes[i].lo, h->nodes[i].hi);
    }
    assert_int_equal(ts.nodes, h->count);
    assert_int_equal(ts.leaves, leaves);
    assert_int_equal(ts.height, height);
    assert_int_equal(ts.leaf_voxels, leaf_voxels);
    assert_int_equal(ts.occupied_voxels, o->count);
    assert_int_equal(ts.bytes, (uint64_t)h->count * sizeof(ess_node));
    assert_true(leaf_voxels >= o->count);
    for (int a = 0; a < 3; a++) free(sl[a]);
    free(cover);
    free(depth);
}

#endif
