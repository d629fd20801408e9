/* k-d trees built on the GPU (issue 6): the CUDA backend's binned and
 * parallel builders (and its hybrid) against
 *   - each other and a host reference of the rule of kd_rule.h, run on the
 *     8^3 cells of a brute-force occupancy (a triple loop over each voxel's
 *     clamped 3x3x3 neighbourhood): the node arrays compare with memcmp;
 *   - the OpenMP builders of the same name (load_backend("omp"));
 *   - the tree's invariants, checked voxel by voxel: the breadth-first
 *     layout, children inside parents and split on the raster, every box
 *     tight, every occupied voxel in exactly one leaf, no inner node that
 *     should have halted, no leaf above the max leaf size that could be cut;
 *   - the hybrid grid's flags from the same brute-force occupancy and the
 *     OpenMP hybrid's;
 *   - the images of the trees against naive on the GPU.
 * Seeded random volumes of odd sizes (and 1^3, an empty one, one wider than
 * 1024 cells), bins 2 3 4 7 255, halting shallow, deep, mls32, mls128.
 *
 * Every test calls skip() where the cuda plugin is missing or reports no
 * device. */
#include "cuda_support.h"

#include "essbench/gen.h"
#include "essbench/kd_rule.h"

/* ---- the reference: the rule on brute-force cells ------------------------ */

typedef struct ref_cell {
    int32_t c[3];
    ess_kd_box b;
} ref_cell;

typedef struct ref_node {
    int32_t lo[3], hi[3];
    uint32_t child;
} ref_node;

typedef struct ref_job {
    const ref_cell *cells;
    size_t ncells;
    int bins, deep;
    uint64_t mls3, root_vol;
    ref_node *nodes;
    uint32_t count, cap;
    ess_kd_box slots[3 * ESS_KD_MAX_SLOTS];
} ref_job;

/* The non-empty 8^3 cells and their tight boxes, from the voxels. */
static ref_cell *ref_cells_of(const uint8_t *occ, const int64_t d[3], size_t *count)
{
    const int64_t nc[3] = {(d[0] + 7) / 8, (d[1] + 7) / 8, (d[2] + 7) / 8};
    ref_cell *cells = malloc(sizeof *cells * (size_t)(nc[0] * nc[1] * nc[2]));
    assert_non_null(cells);
    size_t n = 0;
    for (int64_t cz = 0; cz < nc[2]; cz++)
        for (int64_t cy = 0; cy < nc[1]; cy++)
            for (int64_t cx = 0; cx < nc[0]; cx++) {
                ess_kd_box b;
                ess_kd_box_clear(&b);
                for (int64_t z = 8 * cz; z < 8 * cz + 8 && z < d[2]; z++)
                    for (int64_t y = 8 * cy; y < 8 * cy + 8 && y < d[1]; y++)
                        for (int64_t x = 8 * cx; x < 8 * cx + 8 && x < d[0]; x++) {
                            if (!occ[x + d[0] * (y + d[1] * z)]) continue;
                            const int64_t v[3] = {x, y, z};
                            for (int a = 0; a < 3; a++) {
                                if (v[a] < b.lo[a]) b.lo[a] = (int32_t)v[a];
                                if (v[a] + 1 > b.hi[a]) b.hi[a] = (int32_t)v[a] + 1;
                            }
                        }
                if (ess_kd_box_empty(&b)) continue;
                cells[n].c[0] = (int32_t)cx;
                cells[n].c[1] = (int32_t)cy;
                cells[n].c[2] = (int32_t)cz;
                cells[n].b = b;
                n++;
            }
    *count = n;
    return cells;
}

static void ref_split(ref_job *J, uint32_t id, const int32_t rlo[3], const int32_t rhi[3], int depth)
{
    int32_t lo[3], hi[3];
    memcpy(lo, J->nodes[id].lo, sizeof lo);
    memcpy(hi, J->nodes[id].hi, sizeof hi);
    if (ess_kd_halts(ess_kd_volume(lo, hi), depth, J->deep, J->root_vol)) return;
    const ess_kd_plan plan = ess_kd_plan_of(lo, hi, J->bins, J->mls3);
    for (int t = 0; t < 3 * ESS_KD_MAX_SLOTS; t++) ess_kd_box_clear(&J->slots[t]);
    for (size_t i = 0; i < J->ncells; i++) {
        const ref_cell *q = &J->cells[i];
        int in = 1;
        for (int a = 0; a < 3; a++) in &= q->c[a] >= rlo[a] && q->c[a] < rhi[a];
        if (!in) continue;
        for (int a = 0; a < 3; a++)
            ess_kd_box_union(&J->slots[a * ESS_KD_MAX_SLOTS + ess_kd_slot(&plan, a, q->c[a])], &q->b);
    }
    const ess_kd_choice ch = ess_kd_choose(&plan, lo, hi, J->slots);
    if (!ch.split) return;
    if (J->count + 2 > J->cap) {
        J->cap *= 2;
        J->nodes = realloc(J->nodes, sizeof *J->nodes * J->cap);
        assert_non_null(J->nodes);
    }
    const uint32_t pair = J->count;
    J->count += 2;
    J->nodes[id].child = pair;
    int32_t r[2][2][3];
    for (int s = 0; s < 2; s++) {
        memcpy(J->nodes[pair + s].lo, ch.child[s].lo, sizeof lo);
        memcpy(J->nodes[pair + s].hi, ch.child[s].hi, sizeof hi);
        J->nodes[pair + s].child = 0;
        memcpy(r[s][0], rlo, sizeof lo);
        memcpy(r[s][1], rhi, sizeof hi);
    }
    r[0][1][ch.axis] = ch.plane / 8;
    r[1][0][ch.axis] = ch.plane / 8;
    for (int s = 0; s < 2; s++) ref_split(J, pair + s, r[s][0], r[s][1], depth + 1);
}

/* The tree of p from the occupancy, numbered breadth first. */
static ess_hierarchy ref_tree(const uint8_t *occ, const int64_t d[3], const ess_build_params *p)
{
    ess_hierarchy h = {NULL, 0};
    ref_job *J = calloc(1, sizeof *J);
    assert_non_null(J);
    J->cells = ref_cells_of(occ, d, &J->ncells);
    if (J->ncells) {
        J->bins = (int)p->bins;
        J->deep = p->halt == ESS_HALT_DEEP;
        J->mls3 = (uint64_t)p->mls * p->mls * p->mls;
        J->cap = 64;
        J->nodes = malloc(sizeof *J->nodes * J->cap);
        assert_non_null(J->nodes);
        J->count = 1;
        ess_kd_box root;
        ess_kd_box_clear(&root);
        for (size_t i = 0; i < J->ncells; i++) ess_kd_box_union(&root, &J->cells[i].b);
        memcpy(J->nodes[0].lo, root.lo, sizeof root.lo);
        memcpy(J->nodes[0].hi, root.hi, sizeof root.hi);
        J->nodes[0].child = 0;
        J->root_vol = ess_kd_volume(root.lo, root.hi);
        const int32_t rlo[3] = {0, 0, 0};
        const int32_t rhi[3] = {(int32_t)((d[0] + 7) / 8), (int32_t)((d[1] + 7) / 8), (int32_t)((d[2] + 7) / 8)};
        ref_split(J, 0, rlo, rhi, 1);
        h.nodes = malloc(sizeof *h.nodes * J->count);
        uint32_t *tid = malloc(sizeof *tid * J->count);
        assert_non_null(h.nodes);
        assert_non_null(tid);
        tid[0] = 0;
        h.nodes[0].parent = UINT32_MAX;
        uint32_t next = 1;
        for (uint32_t i = 0; i < next; i++) {
            const ref_node *t = &J->nodes[tid[i]];
            memcpy(h.nodes[i].lo, t->lo, sizeof t->lo);
            memcpy(h.nodes[i].hi, t->hi, sizeof t->hi);
            h.nodes[i].first_child = t->child ? next : 0;
            if (!t->child) continue;
            for (uint32_t k = 0; k < 2; k++) {
                tid[next + k] = t->child + k;
                h.nodes[next + k].parent = i;
            }
            next += 2;
        }
        assert_int_equal(next, J->count);
        h.count = next;
        free(tid);
        free(J->nodes);
    }
    free((void *)J->cells);
    free(J);
    return h;
}

/* ---- comparing and checking trees ------------------------------------------ */

static void print_node(const char *who, uint32_t i, const ess_node *n)
{
    print_message("  %s node %u: [%d %d %d .. %d %d %d) first_child %u parent %u\n", who, i, n->lo[0], n->lo[1], n->lo[2],
                  n->hi[0], n->hi[1], n->hi[2], n->first_child, n->parent);
}

static void expect_same_tree(const ess_hierarchy *a, const ess_hierarchy *b, const char *an, const char *bn,
                             const char *what)
{
    if (a->count == b->count && (a->count == 0 || memcmp(a->nodes, b->nodes, a->count * sizeof(ess_node)) == 0)) return;
    uint32_t m = a->count < b->count ? a->count : b->count, i = 0;
    while (i < m && memcmp(&a->nodes[i], &b->nodes[i], sizeof(ess_node)) == 0) i++;
    print_message("%s: %s has %u nodes, %s %u; first difference at node %u\n", what, an, a->count, bn, b->count, i);
    if (i < a->count) print_node(an, i, &a->nodes[i]);
    if (i < b->count) print_node(bn, i, &b->nodes[i]);
    fail();
}

/* The tight box of the occupied voxels inside [lo, hi); 0 if none. */
static int tight_in(const uint8_t *occ, const int64_t d[3], const int32_t lo[3], const int32_t hi[3], int32_t tl[3],
                    int32_t th[3])
{
    int found = 0;
    for (int a = 0; a < 3; a++) {
        tl[a] = INT32_MAX;
        th[a] = INT32_MIN;
    }
    for (int64_t z = lo[2]; z < hi[2]; z++)
        for (int64_t y = lo[1]; y < hi[1]; y++)
            for (int64_t x = lo[0]; x < hi[0]; x++) {
                if (!occ[x + d[0] * (y + d[1] * z)]) continue;
                found = 1;
                const int32_t v[3] = {(int32_t)x, (int32_t)y, (int32_t)z};
                for (int a = 0; a < 3; a++) {
                    if (v[a] < tl[a]) tl[a] = v[a];
                    if (v[a] + 1 > th[a]) th[a] = v[a] + 1;
                }
            }
    return found;
}

static int inside(const int32_t lo[3], const int32_t hi[3], const ess_node *n)
{
    for (int a = 0; a < 3; a++)
        if (n->lo[a] < lo[a] || n->hi[a] > hi[a]) return 0;
    return 1;
}

static void check_invariants(const ess_hierarchy *t, const uint8_t *occ, const int64_t d[3], const ess_build_params *p,
                             const char *what)
{
    const int32_t dims[3] = {(int32_t)d[0], (int32_t)d[1], (int32_t)d[2]};
    const int32_t zero[3] = {0, 0, 0};
    ess_error err;
    if (ess_hierarchy_check(t, dims, &err)) {
        print_message("%s: %s\n", what, err.msg);
        fail();
    }
    int32_t tl[3], th[3];
    const int any = tight_in(occ, d, zero, dims, tl, th);
    if (!t->count) {
        assert_false(any);
        return;
    }
    assert_true(any);
    const ess_node *nd = t->nodes;
    assert_int_equal(nd[0].parent, UINT32_MAX);
    assert_memory_equal(nd[0].lo, tl, sizeof tl);
    assert_memory_equal(nd[0].hi, th, sizeof th);
    const uint64_t root_vol = ess_kd_volume(nd[0].lo, nd[0].hi), mls3 = (uint64_t)p->mls * p->mls * p->mls;
    const int deep = p->halt == ESS_HALT_DEEP;
    int *depth = calloc(t->count, sizeof *depth);
    assert_non_null(depth);
    depth[0] = 1;
    uint32_t inner = 0;
    for (uint32_t i = 0; i < t->count; i++) {
        const ess_node *n = &nd[i];
        const uint64_t vol = ess_kd_volume(n->lo, n->hi);
        /* tight: the occupied voxels inside the box span it */
        int ok = tight_in(occ, d, n->lo, n->hi, tl, th) && !memcmp(tl, n->lo, sizeof tl) && !memcmp(th, n->hi, sizeof th);
        if (!ok) {
            print_message("%s: node %u is not tight\n", what, i);
            print_node("tree", i, n);
            fail();
        }
        if (!n->first_child) {
            /* a leaf above the max leaf size has no raster plane inside */
            int axis;
            int32_t plane;
            if (mls3 && vol > mls3 && depth[i] < ESS_HIERARCHY_MAX_HEIGHT && ess_kd_middle_cut(n->lo, n->hi, 8, &axis, &plane)) {
                print_message("%s: leaf %u of volume %llu is above the max leaf size\n", what, i, (unsigned long long)vol);
                fail();
            }
            continue;
        }
        /* breadth first: the k-th inner node's children at 1 + 2k */
        assert_int_equal(n->first_child, 1 + 2 * inner);
        inner++;
        assert_false(ess_kd_halts(vol, depth[i], deep, root_vol));
        const ess_node *l = &nd[n->first_child], *r = l + 1;
        assert_int_equal(l->parent, i);
        assert_int_equal(r->parent, i);
        assert_true(inside(n->lo, n->hi, l));
        assert_true(inside(n->lo, n->hi, r));
        depth[n->first_child] = depth[n->first_child + 1] = depth[i] + 1;
        int separated = 0;
        for (int a = 0; a < 3 && !separated; a++)
            for (int32_t P = (n->lo[a] / 8 + 1) * 8; P < n->hi[a] && !separated; P += 8)
                separated = l->hi[a] <= P && r->lo[a] >= P;
        if (!separated) {
            print_message("%s: the children of node %u are not split by a raster plane\n", what, i);
            print_node("tree", i, n);
            print_node("tree", n->first_child, l);
            print_node("tree", n->first_child + 1, r);
            fail();
        }
    }
    /* every occupied voxel lies in exactly one leaf */
    for (int64_t z = 0; z < d[2]; z++)
        for (int64_t y = 0; y < d[1]; y++)
            for (int64_t x = 0; x < d[0]; x++) {
                if (!occ[x + d[0] * (y + d[1] * z)]) continue;
                const int32_t v[3] = {(int32_t)x, (int32_t)y, (int32_t)z};
                uint32_t i = 0;
                for (;;) {
                    const ess_node *n = &nd[i];
                    for (int a = 0; a < 3; a++) assert_true(v[a] >= n->lo[a] && v[a] < n->hi[a]);
                    if (!n->first_child) break;
                    int hits = 0;
                    uint32_t next = 0;
                    for (uint32_t k = 0; k < 2; k++) {
                        const ess_node *c = &nd[n->first_child + k];
                        int in = 1;
                        for (int a = 0; a < 3; a++) in &= v[a] >= c->lo[a] && v[a] < c->hi[a];
                        if (in) {
                            hits++;
                            next = n->first_child + k;
                        }
                    }
                    if (hits != 1) {
                        print_message("%s: voxel (%d %d %d) is in %d children of node %u\n", what, v[0], v[1], v[2], hits, i);
                        fail();
                    }
                    i = next;
                }
            }
    free(depth);
}

/* ---- inputs ------------------------------------------------------------------ */

typedef struct vol_case {
    uint64_t dims[3];
    ess_voxel_type type;
    test_pattern pat;
    int nans;
    int gen;          /* 1 + ess_gen_kind: a generated N^3 volume (dims[0] = N) */
    double thresh;    /* the TF is zero below this fraction of the value range */
} vol_case;

#define GEN(k) (1 + (k))
static const vol_case cases[] = {
    {{37, 29, 23}, ESS_VOXEL_U8, PATTERN_BLOBS, 0, 0, 0.5},
    {{64, 64, 64}, ESS_VOXEL_U8, PATTERN_NOISE, 0, 0, 0.996},   /* specks */
    {{50, 41, 70}, ESS_VOXEL_U16, PATTERN_SHELL, 0, 0, 0.3},
    {{45, 33, 20}, ESS_VOXEL_F32, PATTERN_BLOBS, 1, 0, 0.6},
    {{54, 27, 40}, ESS_VOXEL_U8, PATTERN_SPONGE, 0, 0, 0.5},
    {{130, 9, 17}, ESS_VOXEL_I16, PATTERN_NOISE, 0, 0, 0.99},
    {{8203, 3, 2}, ESS_VOXEL_U8, PATTERN_NOISE, 0, 0, 0.99},   /* 1026 cells along x: codes past 30 bits */
    {{17, 1, 90}, ESS_VOXEL_F64, PATTERN_SHELL, 1, 0, 0.2},
    {{75, 75, 75}, ESS_VOXEL_U8, PATTERN_NOISE, 0, GEN(ESS_GEN_NBODY), 0.25},
    {{81, 81, 81}, ESS_VOXEL_U8, PATTERN_NOISE, 0, GEN(ESS_GEN_MENGER), 0.5},
    {{70, 70, 70}, ESS_VOXEL_F32, PATTERN_NOISE, 0, GEN(ESS_GEN_SHELLS), 0.3},
};
#define NCASES (sizeof cases / sizeof cases[0])

typedef struct fixture {
    void *buf;
    ess_volume vol;
    ess_tf tf;
    uint8_t *occ;
    int64_t d[3];
} fixture;

/* A TF of zero alpha below lo + thresh (hi - lo), then ramps with a zero
 * stretch in between: the occupancy is the data above the threshold and its
 * halo, sparse enough for trees of many nodes. */
static void make_sparse_tf(double lo, double hi, double thresh, uint64_t seed, ess_tf *tf)
{
    if (!(hi > lo)) hi = lo + 1.0;
    ess_tf_point pts[12];
    uint32_t n = 0;
    memset(pts, 0, sizeof pts);
    pts[n++].value = lo;
    const double t = lo + thresh * (hi - lo);
    pts[n++].value = t;
    for (int k = 1; k <= 6; k++) {
        pts[n].value = t + (hi - t) * k / 7.0;
        for (int c = 0; c < 3; c++) pts[n].rgba[c] = (float)rng_uniform(&seed);
        pts[n].rgba[3] = k == 4 ? 0.0f : (float)(0.1 + 0.5 * rng_uniform(&seed));
        n++;
    }
    pts[n].value = hi;
    for (int c = 0; c < 4; c++) pts[n].rgba[c] = 0.7f;
    n++;
    ess_error err;
    memset(tf, 0, sizeof *tf);
    assert_int_equal(ess_tf_bake(pts, n, tf, &err), ESS_OK);
}

static void fixture_open(fixture *f, const vol_case *vc, uint64_t seed)
{
    uint64_t dims[3] = {vc->dims[0], vc->dims[1], vc->dims[2]};
    if (vc->gen) {
        ess_gen_params gp;
        ess_gen_params_default((ess_gen_kind)(vc->gen - 1), &gp);
        gp.size = (uint32_t)vc->dims[0];
        gp.type = vc->type;
        gp.level = ess_gen_menger_default_level(gp.size);
        gp.particles = ess_gen_nbody_default_particles(gp.size) * 4;
        gp.seed = seed;
        dims[1] = dims[2] = dims[0];
        f->buf = malloc((size_t)(dims[0] * dims[1] * dims[2]) * ess_voxel_size(vc->type));
        assert_non_null(f->buf);
        ess_error err;
        assert_int_equal(ess_gen_fill(&gp, f->buf, &err), ESS_OK);
    } else {
        f->buf = make_voxels(dims, vc->type, vc->pat, seed);
        if (vc->nans) add_nans(f->buf, dims, vc->type, seed + 1);
    }
    wrap_volume(f->buf, dims, vc->type, &f->vol);
    make_sparse_tf(f->vol.value_min, f->vol.value_max, vc->thresh, seed * 3 + 7, &f->tf);
    f->occ = ref_occupancy(&f->vol, &f->tf, NULL);
    for (int a = 0; a < 3; a++) f->d[a] = (int64_t)dims[a];
}

static void fixture_close(fixture *f)
{
    free(f->occ);
    ess_tf_free(&f->tf);
    ess_volume_close(&f->vol);
    free(f->buf);
}

static const struct {
    const char *name;
    ess_kd_halt halt;
    uint32_t mls;
} variants[] = {{"shallow", ESS_HALT_SHALLOW, 0}, {"deep", ESS_HALT_DEEP, 0}, {"mls32", ESS_HALT_DEEP, 32},
                {"mls128", ESS_HALT_DEEP, 128}};
#define NVARIANTS (sizeof variants / sizeof variants[0])

static const uint32_t bins_list[] = {2, 3, 4, 7, 255};
#define NBINS (sizeof bins_list / sizeof bins_list[0])

static ess_build_params kd_params(size_t variant, uint32_t bins, int builder)
{
    ess_build_params p = {.kind = ESS_STRUCT_KD, .cell = 16, .halt = variants[variant].halt, .mls = variants[variant].mls,
                          .plane_step = 1, .brick = 8, .bins = bins, .builder = builder};
    return p;
}

static void build_tree(const ess_backend_v1 *be, void *ctx, const ess_build_params *p, ess_accel *acc, ess_phases *ph)
{
    build_ok(be, ctx, p, acc, ph);
}

/* ---- binned == parallel == the reference, invariants ------------------------------ */

static void test_builders_agree(void **state)
{
    (void)state;
    const ess_backend_v1 *gpu = cuda_or_skip();
    for (size_t c = 0; c < NCASES; c++) {
        fixture f;
        fixture_open(&f, &cases[c], 500 + 11 * c);
        void *ctx = open_ctx(gpu, &f.vol, &f.tf, ESS_FILTER_SW);
        for (size_t v = 0; v < NVARIANTS; v++)
            for (size_t b = 0; b < NBINS; b++) {
                char what[160];
                snprintf(what, sizeof what, "case %zu (%llux%llux%llu) %s bins %u", c, (unsigned long long)cases[c].dims[0],
                         (unsigned long long)cases[c].dims[1], (unsigned long long)cases[c].dims[2], variants[v].name,
                         bins_list[b]);
                ess_build_params pp = kd_params(v, bins_list[b], ESS_KD_BUILDER_PARALLEL);
                ess_build_params pb = kd_params(v, bins_list[b], ESS_KD_BUILDER_BINNED);
                ess_accel ap, ab;
                ess_phases php = {0}, phb = {0};
                build_tree(gpu, ctx, &pp, &ap, &php);
                build_tree(gpu, ctx, &pb, &ab, &phb);
                ess_hierarchy ref = ref_tree(f.occ, f.d, &pp);
                expect_same_tree(&ap.tree, &ref, "cuda parallel", "reference", what);
                expect_same_tree(&ab.tree, &ref, "cuda binned", "reference", what);
                static const char *phases[] = {"classify", "cells", "split"};
                for (size_t k = 0; k < 3; k++) {
                    assert_true(has_phase(&php, phases[k]));
                    assert_true(has_phase(&phb, phases[k]));
                }
                if (ap.tree.count) assert_true(has_phase(&php, "download"));
                if (bins_list[b] == 4 || bins_list[b] == 7) check_invariants(&ap.tree, f.occ, f.d, &pp, what);
                ess_hierarchy_free(&ref);
                ess_accel_free(&ap);
                ess_accel_free(&ab);
            }
        gpu->destroy(ctx);
        fixture_close(&f);
    }
}

/* A volume of many cells: every kernel is many blocks wide, the levels are
 * wide, and the output and level arrays grow during the build. The
 * parallel builder also with other small-node thresholds
 * (ESSBENCH_CUDA_KD_SMALL: 0, every node's slots by the reduce; 64, the
 * old default; 1024, more nodes chosen from their cells by a warp) and
 * other task thresholds (ESSBENCH_CUDA_KD_TASKS: 0, no tasks; 64, the
 * levels down to nodes of 64 cells; 2^20, all of it as tasks) and the
 * tasks numbered on the host (ESSBENCH_CUDA_KD_HOST_NUMBERING=1). */
static void test_large(void **state)
{
    (void)state;
    const ess_backend_v1 *gpu = cuda_or_skip();
    static const char *knobs[][2] = {{"ESSBENCH_CUDA_KD_SMALL", "0"},    {"ESSBENCH_CUDA_KD_SMALL", "64"},
                                     {"ESSBENCH_CUDA_KD_SMALL", "1024"}, {"ESSBENCH_CUDA_KD_TASKS", "0"},
                                     {"ESSBENCH_CUDA_KD_TASKS", "64"},   {"ESSBENCH_CUDA_KD_TASKS", "1048576"},
                                     {"ESSBENCH_CUDA_KD_HOST_NUMBERING", "1"}};
    static const vol_case big[] = {
        {{203, 150, 121}, ESS_VOXEL_U8, PATTERN_BLOBS, 0, 0, 0.6},
        {{160, 130, 97}, ESS_VOXEL_U8, PATTERN_NOISE, 0, 0, 0.995},
        {{200, 200, 200}, ESS_VOXEL_U8, PATTERN_NOISE, 0, GEN(ESS_GEN_NBODY), 0.2},
    };
    for (size_t c = 0; c < sizeof big / sizeof big[0]; c++) {
        fixture f;
        fixture_open(&f, &big[c], 900 + c);
        void *ctx = open_ctx(gpu, &f.vol, &f.tf, ESS_FILTER_SW);
        for (size_t v = 0; v < NVARIANTS; v++) {
            char what[96];
            snprintf(what, sizeof what, "large case %zu %s", c, variants[v].name);
            ess_build_params pp = kd_params(v, 4, ESS_KD_BUILDER_PARALLEL), pb = kd_params(v, 4, ESS_KD_BUILDER_BINNED);
            ess_accel ap, ab;
            build_tree(gpu, ctx, &pp, &ap, NULL);
            ess_hierarchy ref = ref_tree(f.occ, f.d, &pp);
            expect_same_tree(&ap.tree, &ref, "cuda parallel", "reference", what);
            if (v != 1) { /* the deep tree's binned build is thousands of round trips */
                build_tree(gpu, ctx, &pb, &ab, NULL);
                expect_same_tree(&ab.tree, &ref, "cuda binned", "reference", what);
                ess_accel_free(&ab);
            }
            check_invariants(&ap.tree, f.occ, f.d, &pp, what);
            ess_hierarchy_free(&ref);
            ess_accel_free(&ap);
        }
        gpu->destroy(ctx);
        for (size_t t = 0; t < sizeof knobs / sizeof knobs[0]; t++) {
            setenv(knobs[t][0], knobs[t][1], 1);
            ctx = open_ctx(gpu, &f.vol, &f.tf, ESS_FILTER_SW);
            unsetenv(knobs[t][0]);
            for (size_t v = 0; v < NVARIANTS; v++) {
                char what[96];
                snprintf(what, sizeof what, "large case %zu %s, %s=%s", c, variants[v].name, knobs[t][0],
                         knobs[t][1]);
                ess_build_params pp = kd_params(v, 4, ESS_KD_BUILDER_PARALLEL);
                ess_accel ap;
                build_tree(gpu, ctx, &pp, &ap, NULL);
                ess_hierarchy ref = ref_tree(f.occ, f.d, &pp);
                expect_same_tree(&ap.tree, &ref, "cuda parallel", "reference", what);
                ess_hierarchy_free(&ref);
                ess_accel_free(&ap);
            }
            gpu->destroy(ctx);
        }
        fixture_close(&f);
    }
}

/* ---- CUDA == OpenMP for the same builder --------------------------------------------- */

static void test_matches_omp(void **state)
{
    (void)state;
    const ess_backend_v1 *gpu = cuda_or_skip(), *cpu = omp();
    static const uint32_t bins[] = {2, 4, 7};
    static const int builders[] = {ESS_KD_BUILDER_BINNED, ESS_KD_BUILDER_PARALLEL};
    for (size_t c = 0; c < NCASES; c++) {
        fixture f;
        fixture_open(&f, &cases[c], 700 + 13 * c);
        void *cg = open_ctx(gpu, &f.vol, &f.tf, ESS_FILTER_SW), *cc = open_ctx(cpu, &f.vol, &f.tf, ESS_FILTER_SW);
        for (size_t v = 0; v < NVARIANTS; v++)
            for (size_t b = 0; b < sizeof bins / sizeof bins[0]; b++)
                for (size_t k = 0; k < 2; k++) {
                    char what[128];
                    snprintf(what, sizeof what, "case %zu %s bins %u builder %s", c, variants[v].name, bins[b],
                             ess_kd_builder_name(builders[k]));
                    ess_build_params p = kd_params(v, bins[b], builders[k]);
                    ess_accel ag, ac;
                    build_tree(gpu, cg, &p, &ag, NULL);
                    build_tree(cpu, cc, &p, &ac, NULL);
                    expect_same_tree(&ag.tree, &ac.tree, "cuda", "omp", what);
                    ess_accel_free(&ag);
                    ess_accel_free(&ac);
                }
        gpu->destroy(cg);
        cpu->destroy(cc);
        fixture_close(&f);
    }
}

/* ---- the classification's paths, build-only contexts, rebuilds ------------------------ */

static void test_paths_and_rebuilds(void **state)
{
    (void)state;
    const ess_backend_v1 *gpu = cuda_or_skip();
    const vol_case vc = {{77, 52, 43}, ESS_VOXEL_U8, PATTERN_BLOBS, 0, 0, 0.55};
    fixture f;
    fixture_open(&f, &vc, 1234);
    const ess_build_params p = kd_params(2, 4, ESS_KD_BUILDER_PARALLEL), q = kd_params(0, 7, ESS_KD_BUILDER_BINNED);
    ess_hierarchy want = ref_tree(f.occ, f.d, &p), want_q = ref_tree(f.occ, f.d, &q);
    /* the packed uint8 kernel, the generic kernel on the linear copy, the
     * generic kernel on the texture: the same mask, the same tree; and the
     * builder's level kernels launched plainly instead of by PDL, and
     * without small nodes or with every node of up to 4096 cells small,
     * and without tasks or with tasks only below single cells */
    static const char *envs[][2] = {{NULL, NULL},
                                    {"ESSBENCH_CUDA_PACKED", "0"},
                                    {"ESSBENCH_CUDA_LINEAR", "0"},
                                    {"ESSBENCH_CUDA_KD_NO_PDL", "1"},
                                    {"ESSBENCH_CUDA_KD_SMALL", "0"},
                                    {"ESSBENCH_CUDA_KD_SMALL", "4096"},
                                    {"ESSBENCH_CUDA_KD_TASKS", "0"},
                                    {"ESSBENCH_CUDA_KD_TASKS", "1"},
                                    {"ESSBENCH_CUDA_KD_HOST_NUMBERING", "1"}};
    for (size_t e = 0; e < sizeof envs / sizeof envs[0]; e++) {
        if (envs[e][0]) setenv(envs[e][0], envs[e][1], 1);
        void *ctx = open_ctx(gpu, &f.vol, &f.tf, ESS_FILTER_SW);
        if (envs[e][0]) unsetenv(envs[e][0]);
        ess_accel a;
        build_tree(gpu, ctx, &p, &a, NULL);
        expect_same_tree(&a.tree, &want, "cuda", "reference", envs[e][0] ? envs[e][0] : "default path");
        ess_accel_free(&a);
        gpu->destroy(ctx);
    }
    /* build-only context */
    ess_backend_config cfg = {0, 0, ESS_FILTER_SW, 0};
    void *bo = NULL;
    ess_error err;
    assert_int_equal(gpu->create(&cfg, &bo, NULL, &err), ESS_OK);
    assert_int_equal(gpu->load_volume(bo, &f.vol, NULL, &err), ESS_OK);
    assert_int_equal(gpu->set_tf(bo, &f.tf, &err), ESS_OK);
    ess_accel a, b, a2, lb, a3;
    build_tree(gpu, bo, &p, &a, NULL);
    expect_same_tree(&a.tree, &want, "cuda build-only", "reference", "build-only context");
    /* rebuilds in one context: another tree, an LBVH, the first again */
    build_tree(gpu, bo, &q, &b, NULL);
    expect_same_tree(&b.tree, &want_q, "cuda", "reference", "second build");
    ess_build_params lp = {.kind = ESS_STRUCT_LBVH, .cell = 16, .halt = ESS_HALT_DEEP, .plane_step = 1, .brick = 8, .bins = 4};
    build_tree(gpu, bo, &lp, &lb, NULL);
    build_tree(gpu, bo, &p, &a2, NULL);
    expect_same_tree(&a2.tree, &want, "cuda", "reference", "third build");
    /* a new TF: new cells */
    ess_tf tf2;
    make_sparse_tf(f.vol.value_min, f.vol.value_max, 0.7, 4321, &tf2);
    assert_int_equal(gpu->set_tf(bo, &tf2, &err), ESS_OK);
    uint8_t *occ2 = ref_occupancy(&f.vol, &tf2, NULL);
    ess_hierarchy want2 = ref_tree(occ2, f.d, &p);
    build_tree(gpu, bo, &p, &a3, NULL);
    expect_same_tree(&a3.tree, &want2, "cuda", "reference", "after set_tf");
    free(occ2);
    ess_hierarchy_free(&want2);
    ess_tf_free(&tf2);
    ess_accel_free(&a);
    ess_accel_free(&b);
    ess_accel_free(&a2);
    ess_accel_free(&lb);
    ess_accel_free(&a3);
    gpu->destroy(bo);
    ess_hierarchy_free(&want);
    ess_hierarchy_free(&want_q);
    fixture_close(&f);
}

/* ---- hybrid: flags from brute force and from OpenMP, the tree ------------------------- */

static void test_hybrid(void **state)
{
    (void)state;
    const ess_backend_v1 *gpu = cuda_or_skip(), *cpu = omp();
    static const size_t which[] = {0, 2, 3, 4, 6};
    static const uint32_t cellsz[] = {4, 8, 13, 16, 40};
    static const int builders[] = {ESS_KD_BUILDER_PARALLEL, ESS_KD_BUILDER_BINNED};
    for (size_t w = 0; w < sizeof which / sizeof which[0]; w++) {
        const size_t c = which[w];
        fixture f;
        fixture_open(&f, &cases[c], 300 + 17 * c);
        void *cg = open_ctx(gpu, &f.vol, &f.tf, ESS_FILTER_SW), *cc = open_ctx(cpu, &f.vol, &f.tf, ESS_FILTER_SW);
        for (size_t s = 0; s < sizeof cellsz / sizeof cellsz[0]; s++)
            for (size_t k = 0; k < 2; k++) {
                char what[128];
                snprintf(what, sizeof what, "hybrid case %zu cell %u builder %s", c, cellsz[s],
                         ess_kd_builder_name(builders[k]));
                ess_build_params p = {.kind = ESS_STRUCT_HYBRID, .cell = cellsz[s], .halt = ESS_HALT_SHALLOW, .mls = 0,
                                      .plane_step = 1, .brick = 8, .bins = 4, .builder = builders[k]};
                ess_accel ag, ac;
                ess_phases ph = {0};
                build_tree(gpu, cg, &p, &ag, &ph);
                assert_true(has_phase(&ph, "grid"));
                const ess_grid *g = &ag.grid;
                assert_int_equal(g->cell, cellsz[s]);
                assert_null(g->range);
                uint64_t count = 1, visible = 0;
                for (int a = 0; a < 3; a++) {
                    assert_int_equal(g->cells[a], (f.d[a] + cellsz[s] - 1) / cellsz[s]);
                    count *= g->cells[a];
                }
                assert_int_equal(g->count, count);
                for (uint64_t i = 0; i < count; i++) {
                    const int64_t ci[3] = {(int64_t)(i % g->cells[0]), (int64_t)((i / g->cells[0]) % g->cells[1]),
                                           (int64_t)(i / ((uint64_t)g->cells[0] * g->cells[1]))};
                    int32_t lo[3], hi[3], tl[3], th[3];
                    for (int a = 0; a < 3; a++) {
                        lo[a] = (int32_t)(ci[a] * cellsz[s]);
                        hi[a] = (int32_t)(lo[a] + cellsz[s] < f.d[a] ? lo[a] + cellsz[s] : f.d[a]);
                    }
                    const int want = tight_in(f.occ, f.d, lo, hi, tl, th);
                    if (g->visible[i] != want) {
                        print_message("%s: cell %llu flag %d, brute force %d\n", what, (unsigned long long)i, g->visible[i],
                                      want);
                        fail();
                    }
                    visible += (uint64_t)want;
                }
                assert_int_equal(g->visible_count, visible);
                /* the tree is the k-d tree of the same parameters */
                ess_build_params pk = p;
                pk.kind = ESS_STRUCT_KD;
                ess_hierarchy ref = ref_tree(f.occ, f.d, &pk);
                expect_same_tree(&ag.tree, &ref, "cuda hybrid", "reference", what);
                /* and OpenMP's hybrid of the same builder */
                build_tree(cpu, cc, &p, &ac, NULL);
                expect_same_tree(&ag.tree, &ac.tree, "cuda hybrid", "omp hybrid", what);
                assert_int_equal(ac.grid.count, g->count);
                assert_memory_equal(ac.grid.visible, g->visible, g->count);
                assert_int_equal(ac.grid.visible_count, g->visible_count);
                ess_hierarchy_free(&ref);
                ess_accel_free(&ag);
                ess_accel_free(&ac);
            }
        gpu->destroy(cg);
        cpu->destroy(cc);
        fixture_close(&f);
    }
}

/* ---- images: trees built on the GPU against naive on the GPU ------------------------- */

static void test_images(void **state)
{
    (void)state;
    const ess_backend_v1 *gpu = cuda_or_skip();
    static const vol_case img[] = {
        {{48, 40, 56}, ESS_VOXEL_U8, PATTERN_BLOBS, 0, 0, 0.5},
        {{50, 50, 50}, ESS_VOXEL_F32, PATTERN_SHELL, 0, 0, 0.3},
        {{54, 27, 40}, ESS_VOXEL_U8, PATTERN_SPONGE, 0, 0, 0.5},
        {{64, 64, 64}, ESS_VOXEL_U8, PATTERN_NOISE, 0, GEN(ESS_GEN_NBODY), 0.25},
    };
    static const struct { uint32_t frame, frames; double elev; } views[] = {{0, 4, 0.0}, {1, 8, 20.0}, {3, 7, -89.0}, {5, 17, 45.0}};
    for (size_t c = 0; c < sizeof img / sizeof img[0]; c++) {
        fixture f;
        fixture_open(&f, &img[c], 1700 + c);
        for (int filt = 0; filt < 2; filt++) {
            void *ctx = open_ctx(gpu, &f.vol, &f.tf, filt ? ESS_FILTER_HW : ESS_FILTER_SW);
            for (int k = 0; k < 2; k++)
                for (size_t v = 0; v < NVARIANTS + 2; v++) {
                    ess_build_params p;
                    if (v < NVARIANTS) {
                        p = kd_params(v, 4, k ? ESS_KD_BUILDER_BINNED : ESS_KD_BUILDER_PARALLEL);
                    } else {
                        p = (ess_build_params){.kind = ESS_STRUCT_HYBRID, .cell = v == NVARIANTS ? 4 : 8,
                                               .halt = ESS_HALT_SHALLOW, .plane_step = 1, .brick = 8, .bins = 4,
                                               .builder = k ? ESS_KD_BUILDER_BINNED : ESS_KD_BUILDER_PARALLEL};
                    }
                    ess_accel acc;
                    build_tree(gpu, ctx, &p, &acc, NULL);
                    for (size_t w = 0; w < sizeof views / sizeof views[0]; w++) {
                        char what[128];
                        snprintf(what, sizeof what, "image case %zu %s %s %s view %zu", c,
                                 v < NVARIANTS ? variants[v].name : v == NVARIANTS ? "hybrid c4" : "hybrid c8",
                                 ess_kd_builder_name(p.builder), filt ? "hw" : "sw", w);
                        expect_matches_naive(gpu, ctx, &f.vol, &acc, 64, 48, views[w].frame, views[w].frames,
                                             views[w].elev, what);
                    }
                    ess_error err;
                    assert_int_equal(gpu->use_accel(ctx, NULL, NULL, &err), ESS_OK);
                    ess_accel_free(&acc);
                }
            gpu->destroy(ctx);
        }
        fixture_close(&f);
    }
}

/* ---- small and empty volumes ----------------------------------------------------------- */

static void test_empty_and_tiny(void **state)
{
    (void)state;
    const ess_backend_v1 *gpu = cuda_or_skip();
    ess_tf_point pts[4] = {{0, {0, 0, 0, 0}}, {100, {1, 1, 1, 0}}, {150, {1, 0.5f, 0.2f, 0.5f}}, {255, {1, 1, 1, 0.5f}}};
    ess_tf tf;
    ess_error err;
    assert_int_equal(ess_tf_bake(pts, 4, &tf, &err), ESS_OK);
    static const uint64_t sizes[][3] = {{1, 1, 1}, {40, 33, 19}, {8, 8, 8}};
    for (size_t z = 0; z < sizeof sizes / sizeof sizes[0]; z++) {
        const uint64_t *d = sizes[z];
        const size_t nv = (size_t)(d[0] * d[1] * d[2]);
        uint8_t *buf = calloc(nv, 1);
        assert_non_null(buf);
        ess_volume vol;
        wrap_volume(buf, d, ESS_VOXEL_U8, &vol);
        for (int k = 0; k < 2; k++) {
            const int builder = k ? ESS_KD_BUILDER_BINNED : ESS_KD_BUILDER_PARALLEL;
            /* nothing visible: the empty tree, a hybrid of no visible cell */
            void *ctx = open_ctx(gpu, &vol, &tf, ESS_FILTER_SW);
            ess_build_params p = kd_params(1, 4, builder);
            ess_accel acc;
            ess_phases ph = {0};
            build_tree(gpu, ctx, &p, &acc, &ph);
            assert_int_equal(acc.tree.count, 0);
            assert_true(has_phase(&ph, "classify"));
            assert_int_equal(gpu->use_accel(ctx, &acc, NULL, &err), ESS_OK);
            uint64_t samples;
            float *img = render_view(gpu, ctx, &vol, 24, 16, 1, 4, 10.0, 0.5f, &samples);
            for (size_t i = 0; i < 24 * 16 * 4; i++) assert_true(img[i] == 0.0f);
            assert_int_equal(samples, 0);
            free(img);
            assert_int_equal(gpu->use_accel(ctx, NULL, NULL, &err), ESS_OK);
            ess_accel_free(&acc);
            ess_build_params h = {.kind = ESS_STRUCT_HYBRID, .cell = 3, .halt = ESS_HALT_SHALLOW, .plane_step = 1,
                                  .brick = 8, .bins = 4, .builder = builder};
            build_tree(gpu, ctx, &h, &acc, NULL);
            assert_int_equal(acc.tree.count, 0);
            assert_int_equal(acc.grid.visible_count, 0);
            for (uint64_t i = 0; i < acc.grid.count; i++) assert_int_equal(acc.grid.visible[i], 0);
            ess_accel_free(&acc);
            gpu->destroy(ctx);

            /* one visible voxel in the middle: one leaf, its 3^3 halo clipped */
            const uint64_t m[3] = {d[0] / 2, d[1] / 2, d[2] / 2};
            buf[m[0] + d[0] * (m[1] + d[1] * m[2])] = 200;
            ess_volume_close(&vol);
            wrap_volume(buf, d, ESS_VOXEL_U8, &vol);
            ctx = open_ctx(gpu, &vol, &tf, ESS_FILTER_SW);
            for (size_t v = 0; v < NVARIANTS; v++) {
                p = kd_params(v, 4, builder);
                build_tree(gpu, ctx, &p, &acc, NULL);
                assert_int_equal(acc.tree.count, 1);
                for (int a = 0; a < 3; a++) {
                    assert_int_equal(acc.tree.nodes[0].lo[a], m[a] > 0 ? (int32_t)m[a] - 1 : 0);
                    assert_int_equal(acc.tree.nodes[0].hi[a], m[a] + 2 < d[a] ? (int32_t)m[a] + 2 : (int32_t)d[a]);
                }
                assert_int_equal(acc.tree.nodes[0].first_child, 0);
                assert_int_equal(acc.tree.nodes[0].parent, UINT32_MAX);
                expect_matches_naive(gpu, ctx, &vol, &acc, 32, 32, 1, 5, 15.0, "one voxel");
                ess_accel_free(&acc);
            }
            gpu->destroy(ctx);
            buf[m[0] + d[0] * (m[1] + d[1] * m[2])] = 0;
            ess_volume_close(&vol);
            wrap_volume(buf, d, ESS_VOXEL_U8, &vol);
        }
        ess_volume_close(&vol);
        free(buf);
    }
    ess_tf_free(&tf);
}

/* ---- what build refuses ---------------------------------------------------------------- */

static void test_refusals(void **state)
{
    (void)state;
    const ess_backend_v1 *gpu = cuda_or_skip();
    const uint64_t d[3] = {40, 30, 20};
    void *buf = make_voxels(d, ESS_VOXEL_U8, PATTERN_BLOBS, 77);
    ess_volume vol;
    wrap_volume(buf, d, ESS_VOXEL_U8, &vol);
    ess_tf tf;
    make_tf(vol.value_min, vol.value_max, 78, 1, &tf);
    void *ctx = open_ctx(gpu, &vol, &tf, ESS_FILTER_SW);
    ess_error err;
    ess_accel a;
    /* the sweep builder is the OpenMP backend's */
    ess_build_params p = kd_params(0, 4, ESS_KD_BUILDER_SWEEP);
    err.msg[0] = '\0';
    assert_int_equal(gpu->build(ctx, &p, &a, NULL, &err), ESS_E_USAGE);
    assert_non_null(strstr(err.msg, "--build-backend omp"));
    assert_non_null(strstr(err.msg, "--builder parallel|binned"));
    p.kind = ESS_STRUCT_HYBRID;
    err.msg[0] = '\0';
    assert_int_equal(gpu->build(ctx, &p, &a, NULL, &err), ESS_E_USAGE);
    assert_non_null(strstr(err.msg, "--build-backend omp"));
    /* bins, max leaf size, cell size */
    static const uint32_t bad_bins[] = {0, 1, 256};
    for (size_t k = 0; k < 3; k++) {
        p = kd_params(1, bad_bins[k], ESS_KD_BUILDER_PARALLEL);
        assert_int_equal(gpu->build(ctx, &p, &a, NULL, &err), ESS_E_USAGE);
        assert_non_null(strstr(err.msg, "--bins"));
    }
    p = kd_params(2, 4, ESS_KD_BUILDER_BINNED);
    p.mls = 4096;
    assert_int_equal(gpu->build(ctx, &p, &a, NULL, &err), ESS_E_USAGE);
    p = kd_params(0, 4, ESS_KD_BUILDER_PARALLEL);
    p.kind = ESS_STRUCT_HYBRID;
    p.cell = 0;
    assert_int_equal(gpu->build(ctx, &p, &a, NULL, &err), ESS_E_USAGE);
    /* the default builder is the parallel one */
    ess_accel ad, ap;
    p = kd_params(2, 4, ESS_KD_BUILDER_DEFAULT);
    build_tree(gpu, ctx, &p, &ad, NULL);
    p.builder = ESS_KD_BUILDER_PARALLEL;
    build_tree(gpu, ctx, &p, &ap, NULL);
    expect_same_tree(&ad.tree, &ap.tree, "default", "parallel", "the default builder");
    ess_accel_free(&ad);
    ess_accel_free(&ap);
    /* the context still works after the refusals */
    p = kd_params(1, 4, ESS_KD_BUILDER_PARALLEL);
    build_tree(gpu, ctx, &p, &ad, NULL);
    assert_true(ad.tree.count > 0);
    ess_accel_free(&ad);
    gpu->destroy(ctx);
    ess_tf_free(&tf);
    ess_volume_close(&vol);
    free(buf);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_builders_agree),
        cmocka_unit_test(test_large),
        cmocka_unit_test(test_paths_and_rebuilds),
        cmocka_unit_test(test_empty_and_tiny),
        cmocka_unit_test(test_refusals),
        cmocka_unit_test(test_images),
        cmocka_unit_test(test_hybrid),
        cmocka_unit_test(test_matches_omp),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
