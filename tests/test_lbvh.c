/* The LBVH of the OpenMP builder against brute-force references: the leaves
 * are exactly the non-empty bricks of a triple-loop classification (each
 * voxel's clamped 3x3x3 neighbourhood, an independent visibility test), the
 * leaf order is the Morton order of bits interleaved one by one, and every
 * split is the one of a recursive reference build that cuts a sorted run of
 * codes at their highest differing bit. Also: inner boxes are the unions of
 * their children, 2L-1 nodes, the empty and one-brick trees, the same tree
 * for any thread count, the radix sort against qsort, and lbvh images
 * against naive images on OpenMP and (when present) CUDA. */
#include "render_check.h"

#include "essbench/classify.h"

/* The sort is private to the plugin; its source is compiled in here. */
#include "../src/backend_omp/radix_sort.c"

/* The non-empty bricks of edge B, from a voxel mask (ref_brick_flags). */
typedef struct ref_bricks {
    int64_t nb[3];
    uint8_t *flag;
    uint64_t count;
} ref_bricks;

static ref_bricks ref_bricks_of(const ess_volume *vol, const uint8_t *m, int64_t B)
{
    ref_bricks r;
    r.flag = ref_brick_flags(vol, m, B, r.nb, &r.count);
    return r;
}

/* ---- Morton codes and the reference hierarchy ---------------------------- */

/* x in bit 0, y in bit 1, z in bit 2 of each triple, bit by bit. */
static uint64_t ref_morton(uint64_t x, uint64_t y, uint64_t z)
{
    uint64_t c = 0;
    for (int b = 0; b < 21; b++) {
        c |= ((x >> b) & 1u) << (3 * b);
        c |= ((y >> b) & 1u) << (3 * b + 1);
        c |= ((z >> b) & 1u) << (3 * b + 2);
    }
    return c;
}

static int cmp_u64(const void *a, const void *b)
{
    uint64_t x = *(const uint64_t *)a, y = *(const uint64_t *)b;
    return x < y ? -1 : x > y;
}

/* The sorted Morton codes of the reference's non-empty bricks. */
static uint64_t *ref_codes(const ref_bricks *r)
{
    uint64_t *k = malloc(sizeof(uint64_t) * (r->count + 1));
    assert_non_null(k);
    uint64_t n = 0;
    for (int64_t bz = 0; bz < r->nb[2]; bz++)
        for (int64_t by = 0; by < r->nb[1]; by++)
            for (int64_t bx = 0; bx < r->nb[0]; bx++)
                if (r->flag[bx + r->nb[0] * (by + r->nb[1] * bz)]) k[n++] = ref_morton((uint64_t)bx, (uint64_t)by, (uint64_t)bz);
    assert_int_equal(n, r->count);
    qsort(k, n, sizeof *k, cmp_u64);
    return k;
}

static uint64_t leaf_code(const ess_node *n, int32_t B)
{
    return ref_morton((uint64_t)(n->lo[0] / B), (uint64_t)(n->lo[1] / B), (uint64_t)(n->lo[2] / B));
}

/* The reference build, compared node by node: codes[lo..hi] is one node; a
 * single code is a leaf; otherwise the left child takes the codes with a 0
 * at the highest bit where codes[lo] and codes[hi] differ. Returns the
 * height below node. */
static int check_split(const ess_hierarchy *h, uint32_t node, const uint64_t *codes, uint64_t lo, uint64_t hi, int32_t B)
{
    const ess_node *n = &h->nodes[node];
    if (lo == hi) {
        assert_int_equal(n->first_child, 0);
        assert_int_equal(leaf_code(n, B), codes[lo]);
        return 1;
    }
    assert_int_not_equal(n->first_child, 0);
    int bit = 63;
    while (!(((codes[lo] ^ codes[hi]) >> bit) & 1u)) bit--;
    uint64_t m = lo + 1;
    while (!((codes[m] >> bit) & 1u)) m++;
    int a = check_split(h, n->first_child, codes, lo, m - 1, B);
    int b = check_split(h, n->first_child + 1, codes, m, hi, B);
    return 1 + (a > b ? a : b);
}

/* ---- building ----------------------------------------------------------- */

static void build_lbvh(const ess_backend_v1 *be, void *ctx, uint32_t brick, const ess_volume *vol, ess_accel *acc)
{
    ess_build_params p = {.kind = ESS_STRUCT_LBVH, .cell = 16, .halt = ESS_HALT_DEEP, .plane_step = 1, .brick = brick, .bins = 4};
    ess_phases ph;
    memset(&ph, 0, sizeof ph);
    ess_error err;
    ess_status st = be->build(ctx, &p, acc, &ph, &err);
    if (st) fprintf(stderr, "%s build: %s\n", be->name, err.msg);
    assert_int_equal(st, ESS_OK);
    assert_int_equal(acc->kind, ESS_STRUCT_LBVH);
    const int32_t dims[3] = {(int32_t)vol->dims[0], (int32_t)vol->dims[1], (int32_t)vol->dims[2]};
    st = ess_hierarchy_check(&acc->tree, dims, &err);
    if (st) fprintf(stderr, "%s\n", err.msg);
    assert_int_equal(st, ESS_OK);
}

/* Every property of the tree against the reference bricks. */
static void check_tree(const ess_hierarchy *h, const ess_volume *vol, int32_t B, const ref_bricks *r)
{
    const int64_t d[3] = {(int64_t)vol->dims[0], (int64_t)vol->dims[1], (int64_t)vol->dims[2]};
    if (r->count == 0) {
        assert_int_equal(h->count, 0);
        return;
    }
    assert_int_equal(h->count, 2 * r->count - 1);
    assert_int_equal(h->nodes[0].parent, UINT32_MAX);
    uint8_t *seen = calloc((size_t)(r->nb[0] * r->nb[1] * r->nb[2]), 1);
    uint64_t leaves = 0;
    for (uint32_t i = 0; i < h->count; i++) {
        const ess_node *n = &h->nodes[i];
        if (n->first_child) {
            const ess_node *a = &h->nodes[n->first_child], *b = &h->nodes[n->first_child + 1];
            assert_int_equal(a->parent, i);
            assert_int_equal(b->parent, i);
            for (int k = 0; k < 3; k++) {
                assert_int_equal(n->lo[k], a->lo[k] < b->lo[k] ? a->lo[k] : b->lo[k]);
                assert_int_equal(n->hi[k], a->hi[k] > b->hi[k] ? a->hi[k] : b->hi[k]);
            }
            continue;
        }
        /* a leaf: one whole non-empty brick, clipped to the volume, once */
        leaves++;
        int64_t bi[3];
        for (int k = 0; k < 3; k++) {
            assert_int_equal(n->lo[k] % B, 0);
            bi[k] = n->lo[k] / B;
            int64_t want = (bi[k] + 1) * B < d[k] ? (bi[k] + 1) * B : d[k];
            assert_int_equal(n->hi[k], want);
        }
        const int64_t idx = bi[0] + r->nb[0] * (bi[1] + r->nb[1] * bi[2]);
        assert_true(r->flag[idx]);
        assert_false(seen[idx]);
        seen[idx] = 1;
    }
    assert_int_equal(leaves, r->count);
    free(seen);
    /* Morton order and the Karras splits */
    uint64_t *codes = ref_codes(r);
    int height = check_split(h, 0, codes, 0, r->count - 1, B);
    assert_true(height <= 65);
    free(codes);
}

static void check_case(const uint64_t dims[3], ess_voxel_type type, test_pattern pat, uint64_t seed, int nan_holes,
                       const uint32_t *bricks, int nbricks)
{
    void *buf = make_voxels(dims, type, pat, seed);
    const uint64_t n = dims[0] * dims[1] * dims[2];
    if (nan_holes && type == ESS_VOXEL_F32)
        for (uint64_t i = 0; i < n; i += 7) ((float *)buf)[i] = (i % 21 == 0) ? INFINITY : NAN;
    scene s;
    scene_wrap(&s, buf, dims, type);
    double lo = s.vol.value_min, hi = s.vol.value_max > s.vol.value_min ? s.vol.value_max : s.vol.value_min + 1;
    make_tf(lo, hi, seed * 17 + 3, 1, &s.tf);
    scene_start(&s, load_backend("omp"));
    uint8_t *mask = ref_occupancy(&s.vol, &s.tf, NULL);
    for (int b = 0; b < nbricks; b++) {
        ref_bricks r = ref_bricks_of(&s.vol, mask, bricks[b]);
        ess_accel acc;
        build_lbvh(s.be, s.ctx, bricks[b], &s.vol, &acc);
        check_tree(&acc.tree, &s.vol, (int32_t)bricks[b], &r);
        ess_accel_free(&acc);
        free(r.flag);
    }
    free(mask);
    scene_close(&s);
}

/* ---- tests --------------------------------------------------------------- */

static void test_radix_sort(void **state)
{
    (void)state;
    const size_t sizes[] = {0, 1, 2, 3, 1000, 16385, 70001};
    const unsigned bits[] = {1, 8, 9, 30, 63, 64};
    const int threads[] = {1, 2, 3, 5};
    uint64_t seed = 42;
    for (size_t s = 0; s < sizeof sizes / sizeof sizes[0]; s++)
        for (size_t b = 0; b < sizeof bits / sizeof bits[0]; b++)
            for (int shape = 0; shape < 3; shape++) {
                const size_t n = sizes[s];
                uint64_t *k = malloc(sizeof(uint64_t) * (n + 1)), *ref = malloc(sizeof(uint64_t) * (n + 1)),
                         *tmp = malloc(sizeof(uint64_t) * (n + 1)), *in = malloc(sizeof(uint64_t) * (n + 1));
                const uint64_t mask = bits[b] == 64 ? ~0ull : (1ull << bits[b]) - 1;
                for (size_t i = 0; i < n; i++) {
                    uint64_t v = rng_next(&seed);
                    if (shape == 1) v = (v & 0xffu) | (mask & ~0xffffull); /* a constant middle digit */
                    if (shape == 2) v = 0x5a5a5a5a5a5a5a5aull;              /* all equal */
                    in[i] = v & mask;
                }
                memcpy(ref, in, sizeof(uint64_t) * n);
                qsort(ref, n, sizeof *ref, cmp_u64);
                for (size_t t = 0; t < sizeof threads / sizeof threads[0]; t++) {
                    memcpy(k, in, sizeof(uint64_t) * n);
                    assert_int_equal(omp_radix_sort_u64(k, tmp, n, bits[b], threads[t]), 0);
                    if (n) assert_memory_equal(k, ref, sizeof(uint64_t) * n);
                }
                free(k);
                free(ref);
                free(tmp);
                free(in);
            }
}

static void test_leaves_and_splits(void **state)
{
    (void)state;
    const uint32_t b1[] = {8, 4, 5, 16, 1};
    const uint64_t d1[3] = {40, 33, 27};
    check_case(d1, ESS_VOXEL_U8, PATTERN_BLOBS, 11, 0, b1, 5);
    const uint32_t b2[] = {8, 3, 2};
    const uint64_t d2[3] = {7, 13, 5};
    check_case(d2, ESS_VOXEL_U8, PATTERN_NOISE, 12, 0, b2, 3);
    const uint64_t d3[3] = {21, 19, 30};
    check_case(d3, ESS_VOXEL_F32, PATTERN_NOISE, 13, 1, b2, 3);
    const uint32_t b4[] = {8, 33, 40, 256};
    const uint64_t d4[3] = {70, 41, 50};
    check_case(d4, ESS_VOXEL_U16, PATTERN_SHELL, 14, 0, b4, 4);
    const uint32_t b5[] = {6, 2};
    const uint64_t d5[3] = {54, 27, 40};
    check_case(d5, ESS_VOXEL_I16, PATTERN_SPONGE, 15, 0, b5, 2);
    const uint64_t d6[3] = {20, 30, 16};
    check_case(d6, ESS_VOXEL_F64, PATTERN_BLOBS, 16, 0, b2, 2);
}

/* More than 1024 bricks along x: the 63-bit codes. */
static void test_wide_codes(void **state)
{
    (void)state;
    const uint32_t b[] = {2, 1};
    const uint64_t d[3] = {2100, 3, 2};
    check_case(d, ESS_VOXEL_U8, PATTERN_NOISE, 21, 0, b, 2);
    const uint64_t d2[3] = {3, 2050, 2};
    check_case(d2, ESS_VOXEL_U8, PATTERN_NOISE, 22, 0, b + 1, 1);
}

static void test_empty_volume(void **state)
{
    (void)state;
    const uint64_t d[3] = {30, 20, 25};
    const ess_tf_point pts[2] = {{0, {1, 1, 1, 0}}, {255, {1, 1, 1, 0}}};
    scene s;
    scene_points(&s, load_backend("omp"), make_voxels(d, ESS_VOXEL_U8, PATTERN_BLOBS, 31), d, ESS_VOXEL_U8, pts, 2);
    ess_accel acc;
    build_lbvh(s.be, s.ctx, 8, &s.vol, &acc);
    assert_int_equal(acc.tree.count, 0);
    const shot sh = render_with(&s, &acc, &(check_view){1, 4, 24, 16, 10.0}, 0.5f);
    for (size_t i = 0; i < 24 * 16 * 4; i++) assert_true(sh.img[i] == 0.0f);
    assert_int_equal(sh.samples, 0);
    free(sh.img);
    ess_error err;
    assert_int_equal(s.be->use_accel(s.ctx, NULL, NULL, &err), ESS_OK);
    ess_accel_free(&acc);
    scene_close(&s);
}

static void test_single_brick(void **state)
{
    (void)state;
    const ess_tf_point pts[4] = {{0, {0, 0, 0, 0}}, {100, {1, 1, 1, 0}}, {150, {1, 0.5f, 0.2f, 0.5f}},
                                 {255, {1, 1, 1, 0.5f}}};
    /* one bright voxel in the middle of brick (1,1,1): its neighbours' regions
     * are occupied too, all inside that brick */
    const uint64_t d[3] = {32, 32, 32};
    uint8_t *buf = calloc(32 * 32 * 32, 1);
    buf[12 + 32 * (12 + 32 * 12)] = 200;
    scene s; /* buf stays the volume's voxels: the rebuilds below see its edits */
    scene_points(&s, load_backend("omp"), buf, d, ESS_VOXEL_U8, pts, 4);
    ess_accel acc;
    build_lbvh(s.be, s.ctx, 8, &s.vol, &acc);
    assert_int_equal(acc.tree.count, 1);
    const ess_node *n = &acc.tree.nodes[0];
    for (int a = 0; a < 3; a++) {
        assert_int_equal(n->lo[a], 8);
        assert_int_equal(n->hi[a], 16);
    }
    assert_int_equal(n->first_child, 0);
    assert_int_equal(n->parent, UINT32_MAX);
    ess_accel_free(&acc);
    /* a brick larger than the volume: one leaf, the volume box */
    build_lbvh(s.be, s.ctx, 64, &s.vol, &acc);
    assert_int_equal(acc.tree.count, 1);
    for (int a = 0; a < 3; a++) {
        assert_int_equal(acc.tree.nodes[0].lo[a], 0);
        assert_int_equal(acc.tree.nodes[0].hi[a], 32);
    }
    ess_accel_free(&acc);
    /* at a brick corner the halo reaches 8 bricks: 15 nodes */
    buf[12 + 32 * (12 + 32 * 12)] = 0;
    buf[16 + 32 * (16 + 32 * 16)] = 200;
    build_lbvh(s.be, s.ctx, 8, &s.vol, &acc);
    assert_int_equal(acc.tree.count, 15);
    ess_accel_free(&acc);
    scene_close(&s);
}

/* Thousands of leaves (every parallel step runs on several threads): the
 * same node array for 1, 2 and 3 threads. */
static void test_threads_same_tree(void **state)
{
    (void)state;
    const ess_backend_v1 *be = load_backend("omp");
    const uint64_t d[3] = {64, 60, 56};
    scene s; /* no context of its own: one per thread count */
    scene_wrap(&s, make_voxels(d, ESS_VOXEL_U8, PATTERN_NOISE, 41), d, ESS_VOXEL_U8);
    make_tf(s.vol.value_min, s.vol.value_max, 42, 1, &s.tf);
    const uint32_t bricks[] = {2, 1, 8};
    for (size_t b = 0; b < sizeof bricks / sizeof bricks[0]; b++) {
        ess_hierarchy ref = {NULL, 0};
        for (int threads = 1; threads <= 3; threads++) {
            void *ctx = open_ctx_threads(be, &s.vol, &s.tf, ESS_FILTER_SW, threads);
            ess_accel acc;
            build_lbvh(be, ctx, bricks[b], &s.vol, &acc);
            be->destroy(ctx);
            if (threads == 1) {
                ref = acc.tree;
                assert_true(ref.count > (bricks[b] == 8 ? 100u : 8192u));
                continue;
            }
            assert_int_equal(acc.tree.count, ref.count);
            assert_memory_equal(acc.tree.nodes, ref.nodes, ref.count * sizeof(ess_node));
            ess_accel_free(&acc);
        }
        ess_hierarchy_free(&ref);
    }
    scene_close(&s);
}

/* ---- images ---------------------------------------------------------------- */

/* Leaves as sorted boxes, to compare trees laid out differently. */
static int cmp_box(const void *a, const void *b)
{
    return memcmp(a, b, 6 * sizeof(int32_t));
}
static int32_t *leaf_boxes(const ess_hierarchy *h, uint32_t *count)
{
    int32_t *boxes = malloc(sizeof(int32_t) * 6 * (h->count + 1));
    uint32_t n = 0;
    for (uint32_t i = 0; i < h->count; i++) {
        if (h->nodes[i].first_child) continue;
        memcpy(boxes + 6 * n, h->nodes[i].lo, 3 * sizeof(int32_t));
        memcpy(boxes + 6 * n + 3, h->nodes[i].hi, 3 * sizeof(int32_t));
        n++;
    }
    qsort(boxes, n, 6 * sizeof(int32_t), cmp_box);
    *count = n;
    return boxes;
}

/* be builds and renders; on a backend other than omp the leaves must be
 * those of the omp build. */
static void compare_images(const ess_backend_v1 *be, const char *label)
{
    const ess_backend_v1 *omp = load_backend("omp");
    const struct { uint64_t dims[3]; test_pattern pat; ess_voxel_type type; uint32_t brick; } cases[] = {
        {{48, 40, 56}, PATTERN_BLOBS, ESS_VOXEL_U8, 8},
        {{32, 32, 32}, PATTERN_BLOBS, ESS_VOXEL_U8, 8}, /* 16x16 views put rays on integer planes */
        {{50, 50, 50}, PATTERN_SHELL, ESS_VOXEL_F32, 5},
        {{54, 27, 40}, PATTERN_SPONGE, ESS_VOXEL_U8, 3},
        {{33, 20, 41}, PATTERN_NOISE, ESS_VOXEL_U16, 8},
        {{45, 38, 29}, PATTERN_BLOBS, ESS_VOXEL_I16, 16},
    };
    for (size_t c = 0; c < sizeof cases / sizeof cases[0]; c++) {
        scene s;
        scene_random(&s, be, cases[c].dims, cases[c].type, cases[c].pat, 800 + c, 810 + c);
        ess_accel acc;
        build_lbvh(be, s.ctx, cases[c].brick, &s.vol, &acc);
        assert_true(acc.tree.count > 1);
        if (be != omp) {
            void *octx = open_ctx(omp, &s.vol, &s.tf, ESS_FILTER_SW);
            ess_accel oacc;
            build_lbvh(omp, octx, cases[c].brick, &s.vol, &oacc);
            uint32_t na, nb;
            int32_t *a = leaf_boxes(&acc.tree, &na), *b = leaf_boxes(&oacc.tree, &nb);
            assert_int_equal(acc.tree.count, oacc.tree.count);
            assert_int_equal(na, nb);
            assert_memory_equal(a, b, sizeof(int32_t) * 6 * na);
            free(a);
            free(b);
            ess_accel_free(&oacc);
            omp->destroy(octx);
        }
        char what[96];
        snprintf(what, sizeof what, "%s: case %zu", label, c);
        expect_views_match_naive(be, s.ctx, &s.vol, &acc, CHECK_VIEWS, what);
        ess_accel_free(&acc);
        scene_close(&s);
    }
}

IMAGE_TESTS(compare_images)

/* A GPU tree of over a million nodes (32 MB, bricks of 2^3 on noise): every
 * node checked against the reference bricks as in check_case, so that the
 * CUDA build is held to the reference at a size the other cases do not
 * reach (its sort, its Karras splits and its download of many pages). */
static void test_cuda_large_tree(void **state)
{
    (void)state;
    const ess_backend_v1 *be = load_backend("cuda");
    if (!be) skip();   /* no plugin or no device */
    const uint64_t d[3] = {161, 160, 159};
    void *buf = make_voxels(d, ESS_VOXEL_U8, PATTERN_NOISE, 31);
    scene s;
    scene_wrap(&s, buf, d, ESS_VOXEL_U8);
    make_tf(s.vol.value_min, s.vol.value_max > s.vol.value_min ? s.vol.value_max : s.vol.value_min + 1, 32, 1, &s.tf);
    scene_start(&s, be);
    uint8_t *mask = ref_occupancy(&s.vol, &s.tf, NULL);
    ref_bricks r = ref_bricks_of(&s.vol, mask, 2);
    ess_accel acc;
    build_lbvh(s.be, s.ctx, 2, &s.vol, &acc);
    if (!(acc.tree.count > 1000000u)) fprintf(stderr, "large tree: %u nodes\n", acc.tree.count);
    assert_true(acc.tree.count > 1000000u);
    check_tree(&acc.tree, &s.vol, 2, &r);
    ess_accel_free(&acc);
    free(r.flag);
    free(mask);
    scene_close(&s);
}

/* A sparse volume (two small cubes): the tree must actually skip samples. */
static void test_tree_skips(void **state)
{
    (void)state;
    const uint64_t d[3] = {64, 64, 64};
    uint8_t *buf = calloc(64 * 64 * 64, 1);
    fill_box(buf, d, (const int[3]){10, 20, 30}, (const int[3]){15, 25, 35}, 220);
    fill_box(buf, d, (const int[3]){45, 40, 12}, (const int[3]){50, 45, 17}, 180);
    const ess_tf_point pts[3] = {{0, {0, 0, 0, 0}}, {100, {0, 0, 0, 0}}, {255, {1, 1, 1, 0.5f}}};
    scene s;
    scene_points(&s, load_backend("omp"), buf, d, ESS_VOXEL_U8, pts, 3);
    ess_accel acc;
    build_lbvh(s.be, s.ctx, 8, &s.vol, &acc);
    const check_view v = {1, 5, 48, 48, 15.0};
    const naive_cmp r = against_naive(&s, &acc, &v, 0.5f);
    if (!(r.samples * 4 < r.naive))
        fprintf(stderr, "lbvh samples %llu, naive %llu\n", (unsigned long long)r.samples, (unsigned long long)r.naive);
    assert_true(r.samples * 4 < r.naive);
    assert_true(r.d.identical >= 0.9999);
    ess_error err;
    assert_int_equal(s.be->use_accel(s.ctx, NULL, NULL, &err), ESS_OK);
    ess_accel_free(&acc);
    scene_close(&s);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_radix_sort),
        cmocka_unit_test(test_leaves_and_splits),
        cmocka_unit_test(test_wide_codes),
        cmocka_unit_test(test_empty_volume),
        cmocka_unit_test(test_single_brick),
        cmocka_unit_test(test_threads_same_tree),
        cmocka_unit_test(test_tree_skips),
        cmocka_unit_test(test_images_omp),
        cmocka_unit_test(test_images_cuda),
        cmocka_unit_test(test_cuda_large_tree),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
