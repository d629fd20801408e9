/* k-d trees of the OpenMP sweep builder: every variant on several volumes
 * against the brute-force reference of kd_check.h working from the plugin's
 * classification mask (tight boxes by triple loops, the cost of every
 * candidate plane from per-slab ranges gathered voxel by voxel, the middle
 * cut on the plane lattice), the layout rules, the same tree
 * for any thread count, kd images against naive images, and the tree
 * statistics and dumps. */
#include "kd_check.h"
#include "render_check.h"

#include <unistd.h>

#include "../src/run_options.h"
#include "essbench/image.h"
#include "essbench/treedump.h"

/* ---- building through the plugin ------------------------------------------ */

typedef struct variant {
    const char *name;
    ess_kd_halt halt;
    uint32_t mls, step;
} variant;

static const variant variants[] = {
    {"kd-shallow", ESS_HALT_SHALLOW, 0, 1}, {"kd-mls32", ESS_HALT_DEEP, 32, 1}, {"kd-mls128", ESS_HALT_DEEP, 128, 1},
    {"kd deep", ESS_HALT_DEEP, 0, 1},       {"kd mls12 step3", ESS_HALT_DEEP, 12, 3},
    {"kd shallow mls16 step5", ESS_HALT_SHALLOW, 16, 5},
};

static ess_build_params kd_params(const variant *v)
{
    ess_build_params bp = {.kind = ESS_STRUCT_KD, .cell = 16, .halt = v->halt, .mls = v->mls, .plane_step = v->step,
                           .brick = 8, .bins = 4};
    return bp;
}

static void build_tree(const ess_backend_v1 *be, void *ctx, const variant *v, ess_accel *acc)
{
    ess_build_params bp = kd_params(v);
    ess_phases ph = {0};
    ess_error err;
    ess_status st = be->build(ctx, &bp, acc, &ph, &err);
    if (st) fprintf(stderr, "build %s: %s\n", v->name, err.msg);
    assert_int_equal(st, ESS_OK);
    assert_int_equal(acc->kind, ESS_STRUCT_KD);
    /* the three phases of the issue, in order */
    assert_int_equal(ph.count, 3);
    assert_string_equal(ph.p[0].name, "classify");
    assert_string_equal(ph.p[1].name, "svt");
    assert_string_equal(ph.p[2].name, "split");
}

/* ---- the properties of one tree (kd_check.h) --------------------------------- */

static void check_tree(const ess_hierarchy *h, const occ *o, const variant *v)
{
    const kd_rules r = {v->halt, v->mls, v->step, 0};
    kd_check_tree(h, o, &r);
}

typedef struct vol_case {
    uint64_t dims[3];
    test_pattern pat;
    ess_voxel_type type;
    int tf_kind; /* 0 random with spikes, 1 visible everywhere, 2 invisible everywhere */
} vol_case;

/* The volume and TF of case c; a context on be unless be is NULL. */
static void open_case(const vol_case *c, uint64_t seed, const ess_backend_v1 *be, scene *s)
{
    scene_wrap(s, make_voxels(c->dims, c->type, c->pat, seed), c->dims, c->type);
    const ess_volume *vol = &s->vol;
    ess_error err;
    if (c->tf_kind == 0) {
        make_tf(vol->value_min, vol->value_max + 1.0, seed + 3, 1, &s->tf);
    } else {
        float a = c->tf_kind == 1 ? 0.2f : 0.0f;
        ess_tf_point pts[2] = {{vol->value_min - 1.0, {1, 1, 1, a}}, {vol->value_max + 1.0, {1, 1, 1, a}}};
        assert_int_equal(ess_tf_bake(pts, 2, &s->tf, &err), ESS_OK);
    }
    if (be) scene_start(s, be);
}

static const vol_case tree_cases[] = {
    {{48, 40, 56}, PATTERN_BLOBS, ESS_VOXEL_U8, 0},  {{37, 45, 33}, PATTERN_BLOBS, ESS_VOXEL_I16, 0},
    {{50, 50, 50}, PATTERN_SHELL, ESS_VOXEL_F32, 0}, {{54, 27, 40}, PATTERN_SPONGE, ESS_VOXEL_U8, 0},
    {{33, 20, 41}, PATTERN_NOISE, ESS_VOXEL_U16, 0}, {{70, 9, 35}, PATTERN_BLOBS, ESS_VOXEL_U8, 1},
    {{20, 30, 10}, PATTERN_SHELL, ESS_VOXEL_U8, 2},   {{1, 1, 1}, PATTERN_NOISE, ESS_VOXEL_U8, 1},
};

static void test_trees_against_reference(void **state)
{
    (void)state;
    const ess_backend_v1 *be = load_backend("omp");
    assert_non_null(be);
    for (size_t c = 0; c < sizeof tree_cases / sizeof tree_cases[0]; c++) {
        scene s;
        open_case(&tree_cases[c], 300 + 7 * c, be, &s);
        occ o;
        get_occ(be, s.ctx, &s.vol, &o);
        for (size_t v = 0; v < sizeof variants / sizeof variants[0]; v++) {
            ess_accel acc;
            build_tree(be, s.ctx, &variants[v], &acc);
            check_tree(&acc.tree, &o, &variants[v]);
            ess_accel_free(&acc);
        }
        free(o.m);
        scene_close(&s);
    }
}

/* Boxes with empty space between them are found by every variant; a closed
 * hollow box is the paper's local optimum (every plane cuts it into two
 * halves whose tight boxes fill the node), which only MLS breaks up. */
static void test_variants_differ(void **state)
{
    (void)state;
    const ess_backend_v1 *be = load_backend("omp");
    ess_error err;
    ess_tf_point pts[3] = {{0, {0, 0, 0, 0}}, {100, {1, 1, 1, 0}}, {255, {1, 1, 1, 0.5f}}};
    ess_tf tf;
    assert_int_equal(ess_tf_bake(pts, 3, &tf, &err), ESS_OK);
    for (int hollow = 0; hollow < 2; hollow++) {
        const uint64_t dims[3] = {96, 80, 72};
        uint8_t *buf = calloc(96 * 80 * 72, 1);
        if (!hollow) {
            /* boxes as x0, y0, z0, x1, y1, z1 */
            const int boxes[][6] = {{5, 5, 5, 20, 18, 15}, {60, 50, 40, 90, 75, 70}, {10, 60, 50, 30, 70, 60},
                                    {2, 40, 30, 94, 44, 34}};
            for (int b = 0; b < 4; b++) fill_box(buf, dims, &boxes[b][0], &boxes[b][3], 200);
        } else {
            /* a closed hollow box, walls 3 voxels thick */
            fill_box(buf, dims, (const int[3]){10, 8, 6}, (const int[3]){86, 72, 66}, 200);
            fill_box(buf, dims, (const int[3]){13, 11, 9}, (const int[3]){83, 69, 63}, 0);
        }
        ess_volume vol;
        wrap_volume(buf, dims, ESS_VOXEL_U8, &vol);
        void *ctx = open_ctx(be, &vol, &tf, ESS_FILTER_SW);
        occ o;
        get_occ(be, ctx, &vol, &o);
        for (int v = 0; v < 4; v++) {
            ess_accel acc;
            build_tree(be, ctx, &variants[v], &acc);
            check_tree(&acc.tree, &o, &variants[v]);
            ess_tree_stats ts;
            assert_int_equal(ess_tree_stats_compute(&acc.tree, o.count, &ts, &err), ESS_OK);
            const uint64_t root = vol3(acc.tree.nodes[0].lo, acc.tree.nodes[0].hi);
            if (!hollow) {
                /* the boxes are found: far less leaf volume than the root's */
                assert_true(ts.leaf_voxels * 2 < root);
                assert_true(ts.leaves >= 4);
            } else if (v == 1) {
                /* mls32 carves the hollow box */
                assert_true(root > 32 * 32 * 32);
                assert_true(ts.nodes > 8);
                assert_true(ts.leaf_voxels * 10 < root * 9);
            } else {
                /* shallow, mls128 (the box is below 128^3) and deep stop at the root */
                assert_true(root < 128 * 128 * 128);
                assert_int_equal(ts.nodes, 1);
            }
            ess_accel_free(&acc);
        }
        free(o.m);
        be->destroy(ctx);
        ess_volume_close(&vol);
        free(buf);
    }
    ess_tf_free(&tf);
}

/* The same tree with 1 and 2 threads and across runs, on a volume large
 * enough for the parallel paths (subtree tasks, a root pass split over
 * tasks). */
static void test_deterministic(void **state)
{
    (void)state;
    const ess_backend_v1 *be = load_backend("omp");
    const vol_case c = {{170, 150, 176}, PATTERN_BLOBS, ESS_VOXEL_U8, 0};
    scene s; /* no context of its own: one per run, of 1 or 2 threads */
    open_case(&c, 77, NULL, &s);
    const variant *vs[2] = {&variants[1], &variants[0]};
    for (int v = 0; v < 2; v++) {
        ess_hierarchy ref = {NULL, 0};
        for (int run = 0; run < 3; run++) {
            ess_backend_config cfg = {run == 0 ? 1 : 2, 0, ESS_FILTER_SW, 0};
            void *ctx = NULL;
            ess_error err;
            assert_int_equal(be->create(&cfg, &ctx, NULL, &err), ESS_OK);
            assert_int_equal(be->load_volume(ctx, &s.vol, NULL, &err), ESS_OK);
            assert_int_equal(be->set_tf(ctx, &s.tf, &err), ESS_OK);
            ess_accel acc;
            build_tree(be, ctx, vs[v], &acc);
            be->destroy(ctx);
            if (run == 0) {
                ref = acc.tree;
                assert_true(ref.count > (v == 0 ? 100u : 2u));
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

/* Built on OpenMP, rendered by rbe: three variants against naive on the
 * views of check_views. */
static void compare_images(const ess_backend_v1 *rbe, const char *label)
{
    const struct { uint64_t dims[3]; test_pattern pat; ess_voxel_type type; } cases[] = {
        {{48, 40, 56}, PATTERN_BLOBS, ESS_VOXEL_U8},
        {{32, 32, 32}, PATTERN_BLOBS, ESS_VOXEL_U8}, /* 16x16 views put rays on integer planes */
        {{50, 50, 50}, PATTERN_SHELL, ESS_VOXEL_F32},
        {{54, 27, 40}, PATTERN_SPONGE, ESS_VOXEL_U8},
        {{33, 20, 41}, PATTERN_NOISE, ESS_VOXEL_U16},
    };
    for (size_t c = 0; c < sizeof cases / sizeof cases[0]; c++) {
        scene s;
        scene_random(&s, load_backend("omp"), cases[c].dims, cases[c].type, cases[c].pat, 700 + c, 710 + c);
        void *rctx = scene_renderer(&s, rbe);
        for (size_t v = 0; v < 3; v++) {
            ess_accel acc;
            build_tree(s.be, s.ctx, &variants[v], &acc);
            char what[96];
            snprintf(what, sizeof what, "%s: case %zu %s", label, c, variants[v].name);
            expect_views_match_naive(rbe, rctx, &s.vol, &acc, CHECK_VIEWS, what);
            ess_accel_free(&acc);
        }
        scene_close(&s);
    }
}

/* test_images_cuda: built on the CPU, rendered by CUDA (the paper's "CPU"
 * columns). */
IMAGE_TESTS(compare_images)

/* A sparse volume: the tree must actually skip. */
static void test_tree_skips(void **state)
{
    (void)state;
    const uint64_t dims[3] = {64, 64, 64};
    uint8_t *buf = calloc(64 * 64 * 64, 1);
    fill_box(buf, dims, (const int[3]){28, 40, 10}, (const int[3]){36, 50, 20}, 200);
    const ess_tf_point pts[3] = {{0, {0, 0, 0, 0}}, {100, {1, 1, 1, 0}}, {255, {1, 1, 1, 0.5f}}};
    scene s;
    scene_points(&s, load_backend("omp"), buf, dims, ESS_VOXEL_U8, pts, 3);
    ess_accel acc;
    build_tree(s.be, s.ctx, &variants[1], &acc);
    /* one cube plus its one-voxel halo: a root leaf of exactly that box */
    assert_int_equal(acc.tree.count, 1);
    const int32_t lo[3] = {27, 39, 9}, hi[3] = {37, 51, 21};
    assert_true(same_box(acc.tree.nodes[0].lo, acc.tree.nodes[0].hi, lo, hi));
    const check_view v = {1, 8, 32, 32, 10.0};
    const naive_cmp r = against_naive(&s, &acc, &v, 0.5f);
    assert_true(r.samples * 10 < r.naive);
    assert_true(r.d.identical == 1.0);
    ess_accel_free(&acc);
    scene_close(&s);
}

/* ---- dumps and options -------------------------------------------------------- */

static char *tmp_path(const char *ext)
{
    static char path[256];
    snprintf(path, sizeof path, "/tmp/essbench-test-kd-%ld%s", (long)getpid(), ext);
    return path;
}

static void test_dumps(void **state)
{
    (void)state;
    scene s;
    open_case(&tree_cases[0], 300, load_backend("omp"), &s);
    ess_accel acc;
    build_tree(s.be, s.ctx, &variants[1], &acc);
    const ess_hierarchy *h = &acc.tree;
    assert_true(h->count > 3);
    ess_error err;
    /* CSV: the header, one row per node, parents first, the root's parent -1 */
    const char *csv = tmp_path(".csv");
    assert_int_equal(ess_tree_dump(csv, h, s.vol.spacing, NULL, NULL, &err), ESS_OK);
    FILE *f = fopen(csv, "r");
    assert_non_null(f);
    char line[512];
    assert_non_null(fgets(line, sizeof line, f));
    assert_string_equal(line, "id,parent,depth,leaf,x0,y0,z0,x1,y1,z1\n");
    uint32_t rows = 0, *depth = malloc(h->count * sizeof *depth);
    while (fgets(line, sizeof line, f)) {
        long long id, parent;
        unsigned d;
        int leaf, b[6];
        assert_int_equal(sscanf(line, "%lld,%lld,%u,%d,%d,%d,%d,%d,%d,%d", &id, &parent, &d, &leaf, &b[0], &b[1], &b[2],
                                &b[3], &b[4], &b[5]),
                         10);
        assert_int_equal(id, rows);
        const ess_node *n = &h->nodes[rows];
        assert_int_equal(parent, rows == 0 ? -1 : (long long)n->parent);
        assert_true(parent < id);
        depth[rows] = rows == 0 ? 0 : depth[parent] + 1;
        assert_int_equal(d, depth[rows]);
        assert_int_equal(leaf, n->first_child == 0);
        for (int a = 0; a < 3; a++) {
            assert_int_equal(b[a], n->lo[a]);
            assert_int_equal(b[3 + a], n->hi[a]);
        }
        rows++;
    }
    fclose(f);
    free(depth);
    assert_int_equal(rows, h->count);
    unlink(csv);
    /* OBJ: 8 vertices and 12 segments per leaf, world = voxel * spacing/min */
    const double spacing[3] = {0.5, 1.0, 0.25};
    const char *obj = tmp_path(".obj");
    assert_int_equal(ess_tree_dump(obj, h, spacing, NULL, NULL, &err), ESS_OK);
    f = fopen(obj, "r");
    assert_non_null(f);
    uint32_t nv = 0, nl = 0, leaves = 0, first_leaf = UINT32_MAX;
    for (uint32_t i = 0; i < h->count; i++)
        if (!h->nodes[i].first_child) {
            leaves++;
            if (first_leaf == UINT32_MAX) first_leaf = i;
        }
    double vmin[3] = {1e30, 1e30, 1e30}, vmax[3] = {-1e30, -1e30, -1e30};
    while (fgets(line, sizeof line, f)) {
        if (line[0] == 'v') {
            double p[3];
            assert_int_equal(sscanf(line, "v %lf %lf %lf", &p[0], &p[1], &p[2]), 3);
            if (nv < 8)
                for (int a = 0; a < 3; a++) {
                    vmin[a] = fmin(vmin[a], p[a]);
                    vmax[a] = fmax(vmax[a], p[a]);
                }
            nv++;
        } else if (line[0] == 'l') {
            unsigned long long a, b;
            assert_int_equal(sscanf(line, "l %llu %llu", &a, &b), 2);
            assert_true(a >= 1 && a <= nv && b >= 1 && b <= nv && a != b);
            nl++;
        }
    }
    fclose(f);
    assert_int_equal(nv, 8 * leaves);
    assert_int_equal(nl, 12 * leaves);
    const double scale[3] = {2.0, 4.0, 1.0}; /* spacing / 0.25 */
    for (int a = 0; a < 3; a++) {
        assert_float_equal(vmin[a], h->nodes[first_leaf].lo[a] * scale[a], 1e-9);
        assert_float_equal(vmax[a], h->nodes[first_leaf].hi[a] * scale[a], 1e-9);
    }
    unlink(obj);
    ess_accel_free(&acc);
    scene_close(&s);
}

/* The leaf edges land where the camera sees the box's corners. */
static void test_draw_leaves(void **state)
{
    (void)state;
    const uint64_t dims[3] = {32, 32, 32};
    const double sp[3] = {1, 1, 1};
    ess_camera cam;
    ess_camera_orbit(&cam, dims, sp, 64, 64, 0, 4, 0.0); /* looking down -z, 2 pixels per voxel */
    ess_node leaf = {{8, 8, 8}, {24, 24, 24}, 0, UINT32_MAX};
    ess_hierarchy h = {&leaf, 1};
    ess_image img;
    ess_error err;
    assert_int_equal(ess_image_alloc(&img, 64, 64, &err), ESS_OK);
    ess_tree_draw_leaves(&img, &cam, &h);
    /* x = 8 is pixel column 15.5 -> 16, y = 8 is row 47.5 -> 48, y = 24 row 16 */
    uint32_t lit = 0;
    for (uint32_t p = 0; p < 64 * 64; p++) lit += img.rgba[4 * p + 3] > 0.0f;
    for (uint32_t y = 16; y <= 48; y++) {
        assert_true(img.rgba[4 * (y * 64 + 16) + 3] == 1.0f);
        assert_true(img.rgba[4 * (y * 64 + 48) + 3] == 1.0f);
    }
    assert_true(img.rgba[4 * (32 * 64 + 32) + 3] == 0.0f); /* the inside stays clear */
    assert_true(lit >= 4 * 32 && lit <= 4 * 34);
    if (ess_image_have_png()) {
        const char *png = tmp_path(".png");
        assert_int_equal(ess_tree_dump(png, &h, sp, &img, &cam, &err), ESS_OK);
        ess_image back;
        assert_int_equal(ess_image_read(png, &back, &err), ESS_OK);
        assert_int_equal(back.width, 64);
        assert_true(back.rgba[4 * (30 * 64 + 16) + 1] == 1.0f);
        ess_image_free(&back);
        unlink(png);
    }
    ess_image_free(&img);
}

static int parse(ess_run_options *o, int argc, const char **argv)
{
    return ess_run_options_parse(argc, (char **)argv, o);
}

static void test_options(void **state)
{
    (void)state;
    ess_run_options o;
    const char *a1[] = {"run", "--volume", "v.raw", "--tf", "t.tf", "--structure", "kd-mls32", NULL};
    assert_int_equal(parse(&o, 7, a1), ESS_OK);
    assert_int_equal(o.params.kind, ESS_STRUCT_KD);
    assert_int_equal(o.params.halt, ESS_HALT_DEEP);
    assert_int_equal(o.params.mls, 32);
    assert_int_equal(o.params.plane_step, 1);
    const char *a2[] = {"run", "--volume", "v.raw", "--tf", "t.tf", "--mls", "7", "--structure", "kd",
                        "--halt", "shallow", "--plane-step", "4", "--dump-tree", "x.obj", NULL};
    assert_int_equal(parse(&o, 15, a2), ESS_OK);
    assert_int_equal(o.params.halt, ESS_HALT_SHALLOW);
    assert_int_equal(o.params.mls, 7);
    assert_int_equal(o.params.plane_step, 4);
    assert_string_equal(o.dump_tree_path, "x.obj");
    const char *a3[] = {"run", "--volume", "v.raw", "--tf", "t.tf", "--structure", "kd-shallow", NULL};
    assert_int_equal(parse(&o, 7, a3), ESS_OK);
    assert_int_equal(o.params.halt, ESS_HALT_SHALLOW);
    assert_int_equal(o.params.mls, 0);
    const char *a4[] = {"run", "--volume", "v.raw", "--tf", "t.tf", "--structure", "kd-mls128", NULL};
    assert_int_equal(parse(&o, 7, a4), ESS_OK);
    assert_int_equal(o.params.mls, 128);
    /* refused: k-d options on a grid, bad values, a dump of no tree, a bad extension */
    const char *bad[][9] = {
        {"run", "--volume", "v.raw", "--tf", "t.tf", "--structure", "grid", "--mls", "4"},
        {"run", "--volume", "v.raw", "--tf", "t.tf", "--structure", "kd", "--halt", "medium"},
        {"run", "--volume", "v.raw", "--tf", "t.tf", "--structure", "kd", "--plane-step", "0"},
        {"run", "--volume", "v.raw", "--tf", "t.tf", "--structure", "kd", "--mls", "4096"},
        {"run", "--volume", "v.raw", "--tf", "t.tf", "--structure", "naive", "--dump-tree", "t.csv"},
        {"run", "--volume", "v.raw", "--tf", "t.tf", "--structure", "kd", "--dump-tree", "t.txt"},
    };
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        const char *argv[10];
        memcpy(argv, bad[i], sizeof bad[i]);
        argv[9] = NULL;
        assert_int_equal(parse(&o, 9, argv), ESS_E_USAGE);
    }
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_trees_against_reference),
        cmocka_unit_test(test_variants_differ),
        cmocka_unit_test(test_deterministic),
        cmocka_unit_test(test_tree_skips),
        cmocka_unit_test(test_images_omp),
        cmocka_unit_test(test_images_cuda),
        cmocka_unit_test(test_dumps),
        cmocka_unit_test(test_draw_leaves),
        cmocka_unit_test(test_options),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
