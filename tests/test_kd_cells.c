/* The k-d builders on the 8^3 macro-cell raster (binned and parallel) of
 * the OpenMP backend:
 *   - the shared split rule (essbench/kd_rule.h) against its definitions:
 *     bins, candidates, the middle cut;
 *   - the macro cells (kd_cells.c, compiled in: private to the plugin)
 *     against a triple loop over the plugin's classification mask;
 *   - every tree variant of both builders node by node against the
 *     brute-force reference of kd_check.h;
 *   - binned and parallel build the same array, parallel with bins finer
 *     than the raster the sweep's array at plane step 8, for 1 and 2
 *     threads;
 *   - their images equal the naive ones; edge cases; the hybrid from them. */
#include "kd_check.h"

#include "essbench/kd_rule.h"

#include "../src/backend_omp/svt.c"
#include "../src/backend_omp/radix_sort.c"
#include "../src/backend_omp/kd_cells.c"

/* ---- volumes ------------------------------------------------------------------ */

typedef struct vol_case {
    uint64_t dims[3];
    test_pattern pat;
    ess_voxel_type type;
    int tf_kind; /* 0 random with spikes, 1 visible everywhere, 2 invisible everywhere */
} vol_case;

typedef struct scene {
    void *buf;
    ess_volume vol;
    ess_tf tf;
} scene;

static void open_scene(const vol_case *c, uint64_t seed, scene *s)
{
    s->buf = make_voxels(c->dims, c->type, c->pat, seed);
    wrap_volume(s->buf, c->dims, c->type, &s->vol);
    ess_error err;
    if (c->tf_kind == 0) {
        make_tf(s->vol.value_min, s->vol.value_max + 1.0, seed + 3, 1, &s->tf);
    } else {
        const float a = c->tf_kind == 1 ? 0.2f : 0.0f;
        ess_tf_point pts[2] = {{s->vol.value_min - 1.0, {1, 1, 1, a}}, {s->vol.value_max + 1.0, {1, 1, 1, a}}};
        assert_int_equal(ess_tf_bake(pts, 2, &s->tf, &err), ESS_OK);
    }
}

static void close_scene(scene *s)
{
    ess_tf_free(&s->tf);
    ess_volume_close(&s->vol);
    free(s->buf);
}

static void *ctx_threads(const ess_backend_v1 *be, const scene *s, int threads)
{
    ess_backend_config cfg = {threads, 0, ESS_FILTER_SW, 1};
    void *ctx = NULL;
    ess_error err;
    assert_int_equal(be->create(&cfg, &ctx, NULL, &err), ESS_OK);
    assert_int_equal(be->load_volume(ctx, &s->vol, NULL, &err), ESS_OK);
    assert_int_equal(be->set_tf(ctx, &s->tf, &err), ESS_OK);
    return ctx;
}

/* ---- building ------------------------------------------------------------------- */

typedef struct variant {
    const char *name;
    ess_kd_halt halt;
    uint32_t mls;
} variant;

static const variant variants[] = {
    {"kd-shallow", ESS_HALT_SHALLOW, 0}, {"kd deep", ESS_HALT_DEEP, 0}, {"kd-mls32", ESS_HALT_DEEP, 32},
    {"kd-mls128", ESS_HALT_DEEP, 128},  {"kd shallow mls16", ESS_HALT_SHALLOW, 16},
};
#define NVARIANTS (sizeof variants / sizeof variants[0])

static const uint32_t bin_counts[] = {2, 3, 4, 7, 255};
#define NBINS (sizeof bin_counts / sizeof bin_counts[0])

static ess_build_params params(const variant *v, int builder, uint32_t bins, uint32_t step)
{
    ess_build_params bp = {.kind = ESS_STRUCT_KD, .cell = 16, .halt = v->halt, .mls = v->mls, .plane_step = step,
                           .brick = 8, .bins = bins, .builder = builder};
    return bp;
}

static void build_kd(const ess_backend_v1 *be, void *ctx, const ess_build_params *bp, ess_accel *acc)
{
    ess_phases ph = {0};
    ess_error err;
    const ess_status st = be->build(ctx, bp, acc, &ph, &err);
    if (st) fprintf(stderr, "build %s: %s\n", ess_kd_builder_name(bp->builder), err.msg);
    assert_int_equal(st, ESS_OK);
    assert_int_equal(acc->kind, ESS_STRUCT_KD);
    assert_int_equal(ph.count, 3);
    assert_string_equal(ph.p[0].name, "classify");
    const int raster = bp->builder == ESS_KD_BUILDER_BINNED || bp->builder == ESS_KD_BUILDER_PARALLEL;
    assert_string_equal(ph.p[1].name, raster ? "cells" : "svt");
    assert_string_equal(ph.p[2].name, "split");
}

static void expect_same_tree(const ess_hierarchy *a, const ess_hierarchy *b, const char *what)
{
    if (a->count != b->count) fprintf(stderr, "%s: %u nodes vs %u\n", what, a->count, b->count);
    assert_int_equal(a->count, b->count);
    if (a->count && memcmp(a->nodes, b->nodes, a->count * sizeof(ess_node))) {
        for (uint32_t i = 0; i < a->count; i++)
            if (memcmp(&a->nodes[i], &b->nodes[i], sizeof(ess_node))) {
                fprintf(stderr, "%s: first difference at node %u\n", what, i);
                break;
            }
        fail();
    }
}

/* ---- (a) the rule ---------------------------------------------------------------- */

static void test_rule_raster_and_bins(void **state)
{
    (void)state;
    /* the raster of a box against a count of the multiples of 8 inside */
    for (int32_t lo = 0; lo < 40; lo++)
        for (int32_t hi = lo + 1; hi < 90; hi++) {
            int32_t first = -1, n = 0;
            for (int32_t p = lo + 1; p < hi; p++)
                if (p % 8 == 0) {
                    if (first < 0) first = p / 8;
                    n++;
                }
            const ess_kd_raster r = ess_kd_raster_of(lo, hi);
            assert_int_equal(r.n, n);
            if (n) assert_int_equal(r.k0, first);
            assert_int_equal(r.k0 - 1, lo / 8); /* the first cell column */
        }
    for (int32_t n = 0; n <= 40; n++)
        for (int k0i = 0; k0i < 2; k0i++) {
            const ess_kd_raster r = {k0i ? 7 : 1, n};
            const int32_t c0 = r.k0 - 1, c1 = r.k0 + n - 1; /* the cells of the box */
            for (int N = 2; N <= ESS_KD_MAX_BINS; N++) {
                /* bins: the definition, monotone, in range, the last column in the last bin */
                int prev = -1;
                for (int32_t c = c0 - 3; c <= c1 + 3; c++) {
                    const int b = ess_kd_bin(r, c, N);
                    assert_true(b >= 0 && b < N);
                    assert_true(b >= prev);
                    prev = b;
                    if (c < c0 || c > c1) continue;
                    const int64_t col = c - c0;
                    assert_true((int64_t)b * (n + 1) / N <= col);
                    assert_true(col < (int64_t)(b + 1) * (n + 1) / N);
                }
                assert_int_equal(ess_kd_bin(r, c1, N), N - 1);
                /* candidates: ascending, on interior planes, consistent with the bins */
                int32_t last = -1;
                uint8_t seen[64] = {0};
                for (int i = 1; i < N; i++) {
                    const int32_t k = ess_kd_candidate(r, i, N);
                    if (k < 0) {
                        assert_true((int64_t)i * (n + 1) / N < 1); /* only the boundaries at the box's face */
                        continue;
                    }
                    assert_true(k >= r.k0 && k <= r.k0 + n - 1);
                    assert_true(k >= last);
                    last = k;
                    seen[k - r.k0] = 1;
                    for (int32_t c = c0; c <= c1; c++) assert_int_equal(ess_kd_bin(r, c, N) < i, c < k);
                }
                if (N > n)
                    for (int32_t j = 0; j < n; j++) assert_int_equal(seen[j], 1); /* every interior plane */
            }
        }
}

static void test_rule_middle_cut(void **state)
{
    (void)state;
    int axis;
    int32_t plane;
    /* g = 8: the nearest multiple strictly inside, the lower on ties */
    {
        const int32_t lo[3] = {3, 0, 0}, hi[3] = {30, 4, 4}; /* middle 16 */
        assert_true(ess_kd_middle_cut(lo, hi, 8, &axis, &plane));
        assert_int_equal(axis, 0);
        assert_int_equal(plane, 16);
    }
    {
        const int32_t lo[3] = {0, 0, 0}, hi[3] = {2, 24, 3}; /* middle 12: 8 and 16 tie */
        assert_true(ess_kd_middle_cut(lo, hi, 8, &axis, &plane));
        assert_int_equal(axis, 1);
        assert_int_equal(plane, 8);
    }
    {
        const int32_t lo[3] = {0, 0, 0}, hi[3] = {2, 3, 26}; /* middle 13: 16 is nearer */
        assert_true(ess_kd_middle_cut(lo, hi, 8, &axis, &plane));
        assert_int_equal(axis, 2);
        assert_int_equal(plane, 16);
    }
    {
        const int32_t lo[3] = {5, 0, 0}, hi[3] = {13, 1, 1}; /* middle 9: 16 is outside */
        assert_true(ess_kd_middle_cut(lo, hi, 8, &axis, &plane));
        assert_int_equal(plane, 8);
    }
    {
        /* the longest axis has no raster plane inside, nor the next: the third */
        const int32_t lo[3] = {1, 0, 6}, hi[3] = {7, 5, 10};
        assert_true(ess_kd_middle_cut(lo, hi, 8, &axis, &plane));
        assert_int_equal(axis, 2);
        assert_int_equal(plane, 8);
    }
    {
        const int32_t lo[3] = {1, 9, 17}, hi[3] = {7, 16, 24}; /* none at all */
        assert_int_equal(ess_kd_middle_cut(lo, hi, 8, &axis, &plane), 0);
    }
    {
        const int32_t lo[3] = {4, 4, 4}, hi[3] = {24, 24, 24}; /* equal extents: the lowest axis */
        assert_true(ess_kd_middle_cut(lo, hi, 8, &axis, &plane));
        assert_int_equal(axis, 0);
        assert_int_equal(plane, 16);
    }
    /* random boxes: g = 1 is lo + extent/2 of the longest axis; any g the
     * brute force of kd_check.h */
    uint64_t seed = 99;
    for (int t = 0; t < 20000; t++) {
        int32_t lo[3], hi[3];
        for (int a = 0; a < 3; a++) {
            lo[a] = (int32_t)(rng_next(&seed) % 100);
            hi[a] = lo[a] + 1 + (int32_t)(rng_next(&seed) % 60);
        }
        int la = 0;
        for (int a = 1; a < 3; a++)
            if (hi[a] - lo[a] > hi[la] - lo[la]) la = a;
        const int ok1 = ess_kd_middle_cut(lo, hi, 1, &axis, &plane);
        assert_int_equal(ok1, hi[la] - lo[la] >= 2);
        if (ok1) {
            assert_int_equal(axis, la);
            assert_int_equal(plane, lo[la] + (hi[la] - lo[la]) / 2);
        }
        const int32_t gs[4] = {1, 3, 5, 8};
        for (int k = 0; k < 4; k++) {
            int ra = -1, a2 = -1;
            int32_t rp = 0, p2 = 0;
            const int want = ref_middle(lo, hi, gs[k], &ra, &rp);
            assert_int_equal(ess_kd_middle_cut(lo, hi, gs[k], &a2, &p2), want);
            if (want) {
                assert_int_equal(a2, ra);
                assert_int_equal(p2, rp);
            }
        }
    }
}

/* The choice from hand-made slots: the cost, the axis and plane ties, the
 * 1/1000 rule, the middle cut. */
static void test_rule_choose(void **state)
{
    (void)state;
    ess_kd_box slots[3 * ESS_KD_MAX_SLOTS];
    /* two cells [0,8)^3 and [16,24)x[0,8)^2 in the box [0,24)x[0,8)^2: x has
     * planes 8 and 16 (cells 1, 2) and the same cost; y and z none */
    const int32_t lo[3] = {0, 0, 0}, hi[3] = {24, 8, 8};
    const ess_kd_box cells[2] = {{{0, 0, 0}, {8, 8, 8}}, {{16, 0, 0}, {24, 8, 8}}};
    const int32_t cc[2][3] = {{0, 0, 0}, {2, 0, 0}};
    for (int N = 2; N <= 8; N++) {
        const ess_kd_plan plan = ess_kd_plan_of(lo, hi, N, 0);
        for (int a = 0; a < 3; a++)
            for (int t = 0; t <= N; t++) ess_kd_box_clear(&slots[a * ESS_KD_MAX_SLOTS + t]);
        for (int c = 0; c < 2; c++)
            for (int a = 0; a < 3; a++)
                ess_kd_box_union(&slots[a * ESS_KD_MAX_SLOTS + ess_kd_slot(&plan, a, cc[c][a])], &cells[c]);
        const ess_kd_choice ch = ess_kd_choose(&plan, lo, hi, slots);
        assert_true(ch.split);
        assert_int_equal(ch.axis, 0);
        /* bins 2: the one candidate is column floor(3/2) = 1 (plane 8); else the lowest, 8 */
        assert_int_equal(ch.plane, 8);
        assert_true(same_box(ch.child[0].lo, ch.child[0].hi, cells[0].lo, cells[0].hi));
        assert_true(same_box(ch.child[1].lo, ch.child[1].hi, cells[1].lo, cells[1].hi));
    }
    /* a full box: no plane is worth it; with a max leaf size the middle cut */
    const int32_t flo[3] = {0, 0, 0}, fhi[3] = {40, 16, 8};
    ess_kd_box full[5][2];
    for (int mls = 0; mls <= 1; mls++) {
        const ess_kd_plan plan = ess_kd_plan_of(flo, fhi, 4, mls ? 8 * 8 * 8 : 0);
        assert_int_equal(plan.cut_axis, mls ? 0 : -1);
        if (mls) assert_int_equal(plan.cut_cell, 2); /* middle 20: 16 and 24 tie, the lower */
        for (int a = 0; a < 3; a++)
            for (int t = 0; t <= 4; t++) ess_kd_box_clear(&slots[a * ESS_KD_MAX_SLOTS + t]);
        for (int x = 0; x < 5; x++)
            for (int y = 0; y < 2; y++) {
                full[x][y] = (ess_kd_box){{8 * x, 8 * y, 0}, {8 * x + 8, 8 * y + 8, 8}};
                const int32_t c[3] = {x, y, 0};
                for (int a = 0; a < 3; a++)
                    ess_kd_box_union(&slots[a * ESS_KD_MAX_SLOTS + ess_kd_slot(&plan, a, c[a])], &full[x][y]);
            }
        const ess_kd_choice ch = ess_kd_choose(&plan, flo, fhi, slots);
        assert_int_equal(ch.split, mls);
        if (mls) {
            assert_int_equal(ch.axis, 0);
            assert_int_equal(ch.plane, 16);
            const int32_t l[3] = {0, 0, 0}, h[3] = {16, 16, 8};
            assert_true(same_box(ch.child[0].lo, ch.child[0].hi, l, h));
        }
    }
    /* the 1/1000 rule at its edge: one empty voxel (496) in a row of 1000
     * is exactly 1/1000 and kept; in a row of 1001 it is not enough */
    for (int32_t len = 1000; len <= 1001; len++) {
        const int32_t blo[3] = {0, 0, 0}, bhi[3] = {len, 1, 1};
        const ess_kd_plan plan = ess_kd_plan_of(blo, bhi, 255, 0);
        for (int a = 0; a < 3; a++)
            for (int t = 0; t <= 255; t++) ess_kd_box_clear(&slots[a * ESS_KD_MAX_SLOTS + t]);
        for (int32_t c = 0; 8 * c < len; c++) {
            ess_kd_box b = {{8 * c, 0, 0}, {8 * c + 8 < len ? 8 * c + 8 : len, 1, 1}};
            if (c == 62) b.lo[0] = 497; /* cell 62 is [496, 504) */
            const int32_t cc3[3] = {c, 0, 0};
            for (int a = 0; a < 3; a++)
                ess_kd_box_union(&slots[a * ESS_KD_MAX_SLOTS + ess_kd_slot(&plan, a, cc3[a])], &b);
        }
        const ess_kd_choice ch = ess_kd_choose(&plan, blo, bhi, slots);
        assert_int_equal(ch.split, len == 1000);
        if (ch.split) {
            assert_int_equal(ch.axis, 0);
            assert_int_equal(ch.plane, 496);
        }
    }
}

/* ---- (b) the cells ------------------------------------------------------------------ */

static void alpha_prefix_of(const ess_tf *tf, uint32_t *prefix)
{
    prefix[0] = 0;
    for (uint32_t i = 0; i < tf->entries; i++) prefix[i + 1] = prefix[i] + (tf->rgba[4 * i + 3] > 0.0f);
}

static uint64_t ref_morton(uint64_t x, uint64_t y, uint64_t z)
{
    uint64_t m = 0;
    for (int i = 0; i < 21; i++)
        m |= ((x >> i) & 1) << (3 * i) | ((y >> i) & 1) << (3 * i + 1) | ((z >> i) & 1) << (3 * i + 2);
    return m;
}

static const vol_case cell_cases[] = {
    {{37, 45, 33}, PATTERN_BLOBS, ESS_VOXEL_U8, 0},  {{70, 9, 35}, PATTERN_NOISE, ESS_VOXEL_U16, 0},
    {{65, 33, 17}, PATTERN_SHELL, ESS_VOXEL_F32, 0}, {{1, 1, 1}, PATTERN_NOISE, ESS_VOXEL_U8, 1},
    {{40, 41, 39}, PATTERN_BLOBS, ESS_VOXEL_U8, 1},  {{64, 64, 64}, PATTERN_SPONGE, ESS_VOXEL_U8, 0},
    {{20, 30, 10}, PATTERN_SHELL, ESS_VOXEL_U8, 2},  {{97, 66, 71}, PATTERN_BLOBS, ESS_VOXEL_I16, 0},
    {{3, 130, 7}, PATTERN_NOISE, ESS_VOXEL_U8, 0},
};

static void test_cells_against_mask(void **state)
{
    (void)state;
    const ess_backend_v1 *be = load_backend("omp");
    assert_non_null(be);
    for (size_t ci = 0; ci < sizeof cell_cases / sizeof cell_cases[0]; ci++) {
        scene sc;
        open_scene(&cell_cases[ci], 40 + ci, &sc);
        void *ctx = open_ctx(be, &sc.vol, &sc.tf, ESS_FILTER_SW);
        occ o;
        get_occ(be, ctx, &sc.vol, &o);
        be->destroy(ctx);
        /* the reference: a triple loop per 8^3 cell, in Morton order */
        const int64_t nc[3] = {(o.d[0] + 7) / 8, (o.d[1] + 7) / 8, (o.d[2] + 7) / 8};
        const uint64_t ncells = (uint64_t)(nc[0] * nc[1] * nc[2]);
        typedef struct { uint64_t code; int32_t lo[3], hi[3]; } ref_cell;
        ref_cell *ref = malloc(sizeof *ref * ncells);
        assert_non_null(ref);
        uint64_t nref = 0;
        for (int64_t z = 0; z < nc[2]; z++)
            for (int64_t y = 0; y < nc[1]; y++)
                for (int64_t x = 0; x < nc[0]; x++) {
                    const int32_t lo[3] = {(int32_t)x * 8, (int32_t)y * 8, (int32_t)z * 8};
                    int32_t hi[3];
                    for (int a = 0; a < 3; a++) hi[a] = lo[a] + 8 < o.d[a] ? lo[a] + 8 : (int32_t)o.d[a];
                    ref_cell rc;
                    if (!ref_tight(&o, lo, hi, rc.lo, rc.hi)) continue;
                    rc.code = ref_morton((uint64_t)x, (uint64_t)y, (uint64_t)z);
                    /* insertion into code order (small counts) */
                    uint64_t j = nref++;
                    while (j > 0 && ref[j - 1].code > rc.code) {
                        ref[j] = ref[j - 1];
                        j--;
                    }
                    ref[j] = rc;
                }
        ess_tf_lut lut = ess_tf_lut_of(&sc.tf);
        uint32_t *prefix = malloc(sizeof(uint32_t) * (sc.tf.entries + 1));
        assert_non_null(prefix);
        alpha_prefix_of(&sc.tf, prefix);
        for (int threads = 1; threads <= 2; threads++) {
            omp_svt s;
            ess_error err;
            assert_int_equal(omp_svt_classify(&sc.vol, &lut, prefix, &s, &err), ESS_OK);
            omp_kd_cells k;
            assert_int_equal(omp_kd_cells_build(&s, threads, &k, &err), ESS_OK);
            omp_svt_free(&s);
            if (k.n != nref) fprintf(stderr, "case %zu: %llu cells, reference %llu\n", ci, (unsigned long long)k.n,
                                     (unsigned long long)nref);
            assert_int_equal(k.n, nref);
            for (int a = 0; a < 3; a++) assert_int_equal(k.nc[a], nc[a]);
            for (uint64_t i = 0; i < k.n; i++) {
                const omp_kd_cell *c = &k.cell[i];
                assert_int_equal(k.code[i], ref[i].code);
                assert_int_equal(k.code[i], ref_morton(c->c[0], c->c[1], c->c[2]));
                if (i) assert_true(k.code[i - 1] < k.code[i]);
                ess_kd_box b;
                omp_kd_cell_box(c, &b);
                if (!same_box(b.lo, b.hi, ref[i].lo, ref[i].hi))
                    fprintf(stderr, "case %zu cell (%u,%u,%u): [%d,%d,%d)-[%d,%d,%d) vs [%d,%d,%d)-[%d,%d,%d)\n", ci,
                            c->c[0], c->c[1], c->c[2], b.lo[0], b.lo[1], b.lo[2], b.hi[0], b.hi[1], b.hi[2],
                            ref[i].lo[0], ref[i].lo[1], ref[i].lo[2], ref[i].hi[0], ref[i].hi[1], ref[i].hi[2]);
                assert_true(same_box(b.lo, b.hi, ref[i].lo, ref[i].hi));
            }
            omp_kd_cells_free(&k);
        }
        free(prefix);
        free(ref);
        free(o.m);
        close_scene(&sc);
    }
}

/* The Morton code of the cells at the largest coordinates a volume can have. */
static void test_morton_codes(void **state)
{
    (void)state;
    uint64_t seed = 5;
    for (int t = 0; t < 10000; t++) {
        const uint32_t x = (uint32_t)(rng_next(&seed) % 8192), y = (uint32_t)(rng_next(&seed) % 8192),
                       z = (uint32_t)(rng_next(&seed) % 8192);
        assert_int_equal(omp_kd_morton(x, y, z), ref_morton(x, y, z));
    }
    assert_int_equal(omp_kd_morton(0x1fffff, 0x1fffff, 0x1fffff), 0x7fffffffffffffffull);
}

/* ---- (c) every variant against the reference --------------------------------------- */

static const vol_case tree_cases[] = {
    {{48, 40, 56}, PATTERN_BLOBS, ESS_VOXEL_U8, 0},  {{37, 45, 33}, PATTERN_BLOBS, ESS_VOXEL_I16, 0},
    {{50, 50, 50}, PATTERN_SHELL, ESS_VOXEL_F32, 0}, {{54, 27, 40}, PATTERN_SPONGE, ESS_VOXEL_U8, 0},
    {{33, 20, 41}, PATTERN_NOISE, ESS_VOXEL_U16, 0}, {{70, 9, 35}, PATTERN_BLOBS, ESS_VOXEL_U8, 1},
    {{81, 81, 81}, PATTERN_SPONGE, ESS_VOXEL_U8, 0}, {{1, 1, 1}, PATTERN_NOISE, ESS_VOXEL_U8, 1},
    {{20, 30, 10}, PATTERN_SHELL, ESS_VOXEL_U8, 2},
};

static void test_trees_against_reference(void **state)
{
    (void)state;
    const ess_backend_v1 *be = load_backend("omp");
    for (size_t c = 0; c < sizeof tree_cases / sizeof tree_cases[0]; c++) {
        scene sc;
        open_scene(&tree_cases[c], 300 + 7 * c, &sc);
        void *ctx = open_ctx(be, &sc.vol, &sc.tf, ESS_FILTER_SW);
        occ o;
        get_occ(be, ctx, &sc.vol, &o);
        for (size_t v = 0; v < NVARIANTS; v++)
            for (size_t b = 0; b < NBINS; b++)
                for (int builder = ESS_KD_BUILDER_BINNED; builder <= ESS_KD_BUILDER_PARALLEL; builder++) {
                    const ess_build_params bp = params(&variants[v], builder, bin_counts[b], 1);
                    ess_accel acc;
                    build_kd(be, ctx, &bp, &acc);
                    const kd_rules r = {variants[v].halt, variants[v].mls, 1, bin_counts[b]};
                    kd_check_tree(&acc.tree, &o, &r);
                    ess_accel_free(&acc);
                }
        free(o.m);
        be->destroy(ctx);
        close_scene(&sc);
    }
}

/* Empty, one voxel, a lone occupied block: the trivial trees. */
static void test_edge_cases(void **state)
{
    (void)state;
    const ess_backend_v1 *be = load_backend("omp");
    const vol_case empty = {{33, 17, 9}, PATTERN_BLOBS, ESS_VOXEL_U8, 2}, one = {{1, 1, 1}, PATTERN_NOISE, ESS_VOXEL_F32, 1};
    for (int builder = ESS_KD_BUILDER_BINNED; builder <= ESS_KD_BUILDER_PARALLEL; builder++)
        for (size_t v = 0; v < NVARIANTS; v++) {
            scene sc;
            open_scene(&empty, 1, &sc);
            void *ctx = open_ctx(be, &sc.vol, &sc.tf, ESS_FILTER_SW);
            ess_build_params bp = params(&variants[v], builder, 4, 1);
            ess_accel acc;
            build_kd(be, ctx, &bp, &acc);
            assert_int_equal(acc.tree.count, 0);
            ess_accel_free(&acc);
            be->destroy(ctx);
            close_scene(&sc);
            open_scene(&one, 2, &sc);
            ctx = open_ctx(be, &sc.vol, &sc.tf, ESS_FILTER_SW);
            build_kd(be, ctx, &bp, &acc);
            assert_int_equal(acc.tree.count, 1);
            const int32_t lo[3] = {0, 0, 0}, hi[3] = {1, 1, 1};
            assert_true(same_box(acc.tree.nodes[0].lo, acc.tree.nodes[0].hi, lo, hi));
            assert_int_equal(acc.tree.nodes[0].parent, UINT32_MAX);
            assert_int_equal(acc.tree.nodes[0].first_child, 0);
            ess_accel_free(&acc);
            be->destroy(ctx);
            close_scene(&sc);
        }
    /* one bright voxel on a cell corner: its occupied halo of 3^3 straddles
     * 8 cells, and no plane is worth a cut */
    const uint64_t dims[3] = {40, 40, 40};
    uint8_t *buf = calloc(40 * 40 * 40, 1);
    assert_non_null(buf);
    buf[16 + 40 * (16 + 40 * 16)] = 200;
    ess_volume vol;
    wrap_volume(buf, dims, ESS_VOXEL_U8, &vol);
    ess_tf_point pts[3] = {{0, {0, 0, 0, 0}}, {100, {1, 1, 1, 0}}, {255, {1, 1, 1, 0.5f}}};
    ess_tf tf;
    ess_error err;
    assert_int_equal(ess_tf_bake(pts, 3, &tf, &err), ESS_OK);
    void *ctx = open_ctx(be, &vol, &tf, ESS_FILTER_SW);
    for (int builder = ESS_KD_BUILDER_BINNED; builder <= ESS_KD_BUILDER_PARALLEL; builder++)
        for (size_t v = 0; v < NVARIANTS; v++) {
            ess_build_params bp = params(&variants[v], builder, 255, 1);
            ess_accel acc;
            build_kd(be, ctx, &bp, &acc);
            assert_int_equal(acc.tree.count, 1);
            const int32_t lo[3] = {15, 15, 15}, hi[3] = {18, 18, 18};
            assert_true(same_box(acc.tree.nodes[0].lo, acc.tree.nodes[0].hi, lo, hi));
            ess_accel_free(&acc);
        }
    /* bins outside 2..255 are refused, not clamped */
    const uint32_t bad[2] = {1, 256};
    for (int i = 0; i < 2; i++) {
        ess_build_params bp = params(&variants[0], ESS_KD_BUILDER_PARALLEL, bad[i], 1);
        ess_accel acc;
        assert_int_equal(be->build(ctx, &bp, &acc, NULL, &err), ESS_E_USAGE);
        bp.builder = ESS_KD_BUILDER_BINNED;
        assert_int_equal(be->build(ctx, &bp, &acc, NULL, &err), ESS_E_USAGE);
    }
    be->destroy(ctx);
    ess_tf_free(&tf);
    ess_volume_close(&vol);
    free(buf);
}

/* ---- (d) the same trees --------------------------------------------------------------- */

/* binned == parallel, array for array, on many seeded volumes. */
static void test_binned_equals_parallel(void **state)
{
    (void)state;
    const ess_backend_v1 *be = load_backend("omp");
    const test_pattern pats[4] = {PATTERN_BLOBS, PATTERN_NOISE, PATTERN_SHELL, PATTERN_SPONGE};
    uint32_t compared = 0, nontrivial = 0;
    for (int seed = 0; seed < 16; seed++) {
        uint64_t r = 1000 + (uint64_t)seed;
        const vol_case c = {{24 + rng_next(&r) % 90, 24 + rng_next(&r) % 90, 24 + rng_next(&r) % 90}, pats[seed % 4],
                            seed % 3 == 2 ? ESS_VOXEL_F32 : ESS_VOXEL_U8, 0};
        scene sc;
        open_scene(&c, 500 + (uint64_t)seed, &sc);
        void *ctx = open_ctx(be, &sc.vol, &sc.tf, ESS_FILTER_SW);
        for (size_t v = 0; v < NVARIANTS; v++)
            for (size_t b = 0; b < NBINS; b++) {
                ess_build_params bp = params(&variants[v], ESS_KD_BUILDER_BINNED, bin_counts[b], 1);
                ess_accel a, p;
                build_kd(be, ctx, &bp, &a);
                bp.builder = ESS_KD_BUILDER_PARALLEL;
                build_kd(be, ctx, &bp, &p);
                char what[96];
                snprintf(what, sizeof what, "seed %d %s bins %u", seed, variants[v].name, bin_counts[b]);
                expect_same_tree(&a.tree, &p.tree, what);
                compared++;
                nontrivial += a.tree.count > 8;
                ess_accel_free(&a);
                ess_accel_free(&p);
            }
        be->destroy(ctx);
        close_scene(&sc);
    }
    assert_true(nontrivial * 2 > compared); /* the comparisons were about real trees */
}

/* With more bins than raster planes the raster builders try every raster
 * plane: the sweep's tree at plane step 8. */
static void test_parallel_equals_sweep(void **state)
{
    (void)state;
    const ess_backend_v1 *be = load_backend("omp");
    const vol_case cases[] = {
        {{200, 180, 190}, PATTERN_BLOBS, ESS_VOXEL_U8, 0}, {{129, 77, 150}, PATTERN_SHELL, ESS_VOXEL_F32, 0},
        {{81, 81, 81}, PATTERN_SPONGE, ESS_VOXEL_U8, 0},   {{100, 60, 45}, PATTERN_NOISE, ESS_VOXEL_U16, 0},
        {{160, 64, 100}, PATTERN_BLOBS, ESS_VOXEL_I16, 0},
    };
    const variant *vs[3] = {&variants[0], &variants[1], &variants[2]};
    for (size_t c = 0; c < sizeof cases / sizeof cases[0]; c++) {
        scene sc;
        open_scene(&cases[c], 900 + c, &sc);
        void *ctx = open_ctx(be, &sc.vol, &sc.tf, ESS_FILTER_SW);
        for (int v = 0; v < 3; v++) {
            ess_build_params bp = params(vs[v], ESS_KD_BUILDER_SWEEP, 4, 8);
            ess_accel s, p, b;
            build_kd(be, ctx, &bp, &s);
            bp = params(vs[v], ESS_KD_BUILDER_PARALLEL, 255, 1);
            build_kd(be, ctx, &bp, &p);
            bp.builder = ESS_KD_BUILDER_BINNED;
            build_kd(be, ctx, &bp, &b);
            char what[96];
            snprintf(what, sizeof what, "case %zu %s: parallel vs sweep", c, vs[v]->name);
            expect_same_tree(&p.tree, &s.tree, what);
            expect_same_tree(&b.tree, &s.tree, what);
            if (c == 0) assert_true(s.tree.count > 20);
            ess_accel_free(&s);
            ess_accel_free(&p);
            ess_accel_free(&b);
        }
        be->destroy(ctx);
        close_scene(&sc);
    }
}

/* 1 and 2 threads, on a volume with enough cells for the parallel paths
 * (segments and Morton ranges above OMP_KD_PAR_CELLS). */
static void test_thread_counts(void **state)
{
    (void)state;
    const ess_backend_v1 *be = load_backend("omp");
    const vol_case c = {{288, 288, 288}, PATTERN_NOISE, ESS_VOXEL_U8, 1};
    scene sc;
    open_scene(&c, 77, &sc);
    /* empty slabs and corners for the cost function to find: about a third
     * of the volume */
    uint8_t *v8 = sc.buf;
    for (uint64_t z = 0; z < c.dims[2]; z++)
        for (uint64_t y = 0; y < c.dims[1]; y++)
            for (uint64_t x = 0; x < c.dims[0]; x++)
                if ((x < 100 && z < 120) || (y >= 180 && x >= 150) || (z >= 200 && y < 60) || (x >= 130 && x < 150))
                    v8[x + c.dims[0] * (y + c.dims[1] * z)] = 0;
    /* the TF sees only values of 250 and more: scattered 3^3 blobs (their
     * halos) in some 3 of every 8^3 voxels, so nearly every cell elsewhere
     * is non-empty but none is full */
    ess_tf_free(&sc.tf);
    ess_tf_point pts[4] = {{0, {0, 0, 0, 0}}, {249.5, {1, 1, 1, 0}}, {249.6, {1, 1, 1, 0.5f}}, {255, {1, 1, 1, 0.5f}}};
    ess_error err;
    assert_int_equal(ess_tf_bake(pts, 4, &sc.tf, &err), ESS_OK);
    {
        ess_tf_lut lut = ess_tf_lut_of(&sc.tf);
        uint32_t *prefix = malloc(sizeof(uint32_t) * (sc.tf.entries + 1));
        assert_non_null(prefix);
        alpha_prefix_of(&sc.tf, prefix);
        omp_svt s;
        assert_int_equal(omp_svt_classify(&sc.vol, &lut, prefix, &s, &err), ESS_OK);
        omp_kd_cells k;
        assert_int_equal(omp_kd_cells_build(&s, 2, &k, &err), ESS_OK);
        assert_true(k.n >= 3 * OMP_KD_PAR_CELLS / 2);
        omp_kd_cells_free(&k);
        omp_svt_free(&s);
        free(prefix);
    }
    const variant *vs[3] = {&variants[2], &variants[0], &variants[3]};
    for (int v = 0; v < 3; v++)
        for (int builder = ESS_KD_BUILDER_BINNED; builder <= ESS_KD_BUILDER_PARALLEL; builder++) {
            ess_hierarchy ref = {NULL, 0};
            for (int run = 0; run < 3; run++) {
                void *ctx = ctx_threads(be, &sc, run == 0 ? 1 : 2);
                ess_build_params bp = params(vs[v], builder, v == 2 ? 7 : 4, 1);
                ess_accel acc;
                build_kd(be, ctx, &bp, &acc);
                be->destroy(ctx);
                if (run == 0) {
                    ref = acc.tree;
                    assert_true(ref.count > (v == 1 ? 2u : 100u));
                    continue;
                }
                expect_same_tree(&acc.tree, &ref, "2 threads vs 1");
                ess_accel_free(&acc);
            }
            ess_hierarchy_free(&ref);
        }
    close_scene(&sc);
}

/* ---- (e) images ---------------------------------------------------------------------- */

static void test_images(void **state)
{
    (void)state;
    const ess_backend_v1 *be = load_backend("omp");
    const vol_case cases[] = {
        {{48, 40, 56}, PATTERN_BLOBS, ESS_VOXEL_U8, 0},
        {{32, 32, 32}, PATTERN_BLOBS, ESS_VOXEL_U8, 0}, /* 16x16 views put rays on integer planes */
        {{50, 50, 50}, PATTERN_SHELL, ESS_VOXEL_F32, 0},
        {{54, 27, 40}, PATTERN_SPONGE, ESS_VOXEL_U8, 0},
        {{33, 20, 41}, PATTERN_NOISE, ESS_VOXEL_U16, 0},
    };
    const struct { uint32_t frame, frames, w, h; double elev; } views[] = {
        {0, 4, 64, 48, 0.0}, {1, 8, 64, 48, 0.0}, {5, 17, 64, 48, 20.0}, {0, 1, 64, 48, 89.0},
        {3, 7, 64, 48, -89.0}, {2, 4, 16, 16, 0.0},
    };
    for (size_t c = 0; c < sizeof cases / sizeof cases[0]; c++) {
        scene sc;
        open_scene(&cases[c], 700 + c, &sc);
        void *ctx = open_ctx(be, &sc.vol, &sc.tf, ESS_FILTER_SW);
        for (int builder = ESS_KD_BUILDER_BINNED; builder <= ESS_KD_BUILDER_PARALLEL; builder++)
            for (size_t v = 0; v < 3; v++) {
                const uint32_t bins = v == 0 ? 4 : v == 1 ? 2 : 255;
                const ess_build_params bp = params(&variants[v], builder, bins, 1);
                ess_accel acc;
                build_kd(be, ctx, &bp, &acc);
                for (size_t w = 0; w < sizeof views / sizeof views[0]; w++) {
                    char what[96];
                    snprintf(what, sizeof what, "case %zu %s %s bins %u view %zu", c, ess_kd_builder_name(builder),
                             variants[v].name, bins, w);
                    expect_matches_naive(be, ctx, &sc.vol, &acc, views[w].w, views[w].h, views[w].frame,
                                         views[w].frames, views[w].elev, what);
                }
                assert_int_equal(be->use_accel(ctx, NULL, NULL, &(ess_error){0}), ESS_OK);
                ess_accel_free(&acc);
            }
        be->destroy(ctx);
        close_scene(&sc);
    }
}

/* ---- the hybrid from the raster builders ------------------------------------------------ */

/* Its tree is the raster builder's k-d tree, its grid (no SVT tables behind
 * it now) the same as with the sweep, and it renders like naive. */
static void test_hybrid(void **state)
{
    (void)state;
    const ess_backend_v1 *be = load_backend("omp");
    const vol_case cases[] = {
        {{70, 50, 90}, PATTERN_BLOBS, ESS_VOXEL_U8, 0},
        {{81, 81, 81}, PATTERN_SPONGE, ESS_VOXEL_U8, 0},
        {{45, 66, 37}, PATTERN_SHELL, ESS_VOXEL_F32, 0},
    };
    const uint32_t cell_sizes[3] = {16, 8, 37};
    for (size_t c = 0; c < sizeof cases / sizeof cases[0]; c++) {
        scene sc;
        open_scene(&cases[c], 60 + c, &sc);
        void *ctx = open_ctx(be, &sc.vol, &sc.tf, ESS_FILTER_SW);
        ess_build_params hp = {.kind = ESS_STRUCT_HYBRID, .cell = cell_sizes[c], .halt = ESS_HALT_SHALLOW,
                               .plane_step = 1, .brick = 8, .bins = 4, .builder = ESS_KD_BUILDER_SWEEP};
        ess_accel sweep;
        ess_error err;
        assert_int_equal(be->build(ctx, &hp, &sweep, NULL, &err), ESS_OK);
        for (int builder = ESS_KD_BUILDER_BINNED; builder <= ESS_KD_BUILDER_PARALLEL; builder++) {
            hp.builder = builder;
            ess_phases ph = {0};
            ess_accel h;
            assert_int_equal(be->build(ctx, &hp, &h, &ph, &err), ESS_OK);
            assert_int_equal(h.kind, ESS_STRUCT_HYBRID);
            assert_int_equal(ph.count, 4);
            assert_string_equal(ph.p[0].name, "classify");
            assert_string_equal(ph.p[1].name, "cells");
            assert_string_equal(ph.p[2].name, "split");
            assert_string_equal(ph.p[3].name, "grid");
            /* the grid as the sweep's hybrid has it */
            assert_int_equal(h.grid.count, sweep.grid.count);
            assert_int_equal(h.grid.visible_count, sweep.grid.visible_count);
            assert_memory_equal(h.grid.visible, sweep.grid.visible, sweep.grid.count);
            /* the tree as the k-d build has it */
            const variant shallow = {"kd-shallow", ESS_HALT_SHALLOW, 0};
            const ess_build_params kp = params(&shallow, builder, 4, 1);
            ess_accel kd;
            build_kd(be, ctx, &kp, &kd);
            expect_same_tree(&h.tree, &kd.tree, "hybrid tree vs kd tree");
            ess_accel_free(&kd);
            expect_matches_naive(be, ctx, &sc.vol, &h, 64, 48, 1, 8, 15.0, "hybrid from a raster builder");
            assert_int_equal(be->use_accel(ctx, NULL, NULL, &err), ESS_OK);
            ess_accel_free(&h);
        }
        ess_accel_free(&sweep);
        be->destroy(ctx);
        close_scene(&sc);
    }
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_rule_raster_and_bins),
        cmocka_unit_test(test_rule_middle_cut),
        cmocka_unit_test(test_rule_choose),
        cmocka_unit_test(test_morton_codes),
        cmocka_unit_test(test_cells_against_mask),
        cmocka_unit_test(test_trees_against_reference),
        cmocka_unit_test(test_edge_cases),
        cmocka_unit_test(test_binned_equals_parallel),
        cmocka_unit_test(test_parallel_equals_sweep),
        cmocka_unit_test(test_thread_counts),
        cmocka_unit_test(test_images),
        cmocka_unit_test(test_hybrid),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
