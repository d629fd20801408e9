/* Hybrid grids (a shallow k-d tree plus a global grid of occupied macro
 * cells) on the OpenMP backend: the cell flags against a brute-force
 * occupancy (a triple loop over every voxel's clamped 3x3x3 neighbourhood
 * and an independent "alpha > 0 somewhere on [min, max]" test), the tree
 * against the kd-shallow tree of the same input, hybrid images against naive
 * images on OpenMP and CUDA, the grid skipping holes inside a shallow leaf,
 * validation in use_accel, the options and the stats of `run`. */
#include "render_check.h"

#include <sys/stat.h>
#include <unistd.h>

#include "../src/commands.h"
#include "../src/run_options.h"
#include "essbench/classify.h"

/* ---- building -------------------------------------------------------------- */

static ess_build_params hybrid_params(uint32_t cell)
{
    ess_build_params bp = {.kind = ESS_STRUCT_HYBRID, .cell = cell, .halt = ESS_HALT_SHALLOW, .mls = 0,
                           .plane_step = 1, .brick = 8, .bins = 4};
    return bp;
}

static ess_build_params kd_shallow_params(void)
{
    ess_build_params bp = {.kind = ESS_STRUCT_KD, .cell = 16, .halt = ESS_HALT_SHALLOW, .mls = 0, .plane_step = 1,
                           .brick = 8, .bins = 4};
    return bp;
}

static void build(const ess_backend_v1 *be, void *ctx, const ess_build_params *bp, ess_accel *acc)
{
    ess_phases ph = {0};
    ess_error err;
    const ess_status st = be->build(ctx, bp, acc, &ph, &err);
    if (st) fprintf(stderr, "build: %s\n", err.msg);
    assert_int_equal(st, ESS_OK);
    assert_int_equal(acc->kind, bp->kind);
    if (bp->kind == ESS_STRUCT_HYBRID) {
        /* the k-d phases, then the grid */
        assert_int_equal(ph.count, 4);
        assert_string_equal(ph.p[0].name, "classify");
        assert_string_equal(ph.p[1].name, "svt");
        assert_string_equal(ph.p[2].name, "split");
        assert_string_equal(ph.p[3].name, "grid");
    }
}

static void build_hybrid(const scene *s, uint32_t cell, ess_accel *acc)
{
    const ess_build_params bp = hybrid_params(cell);
    build(s->be, s->ctx, &bp, acc);
}

/* The grid part: shape, no ranges, and every flag from the occupancy of the
 * voxels inside its cell (no halo of its own: the occupancy carries it). */
static void check_cells(const ess_volume *vol, const uint8_t *occ, const ess_grid *g, uint32_t cell)
{
    const int64_t X = (int64_t)vol->dims[0], Y = (int64_t)vol->dims[1], Z = (int64_t)vol->dims[2];
    assert_int_equal(g->cell, cell);
    for (int a = 0; a < 3; a++) assert_int_equal(g->cells[a], (vol->dims[a] + cell - 1) / cell);
    assert_int_equal(g->count, (uint64_t)g->cells[0] * g->cells[1] * g->cells[2]);
    assert_null(g->range);
    assert_non_null(g->visible);
    const int64_t C = cell;
    uint64_t visible = 0;
    for (int64_t cz = 0; cz < g->cells[2]; cz++)
        for (int64_t cy = 0; cy < g->cells[1]; cy++)
            for (int64_t cx = 0; cx < g->cells[0]; cx++) {
                int want = 0;
                for (int64_t z = cz * C; z < (cz + 1) * C && z < Z && !want; z++)
                    for (int64_t y = cy * C; y < (cy + 1) * C && y < Y && !want; y++)
                        for (int64_t x = cx * C; x < (cx + 1) * C && x < X; x++)
                            if (occ[x + X * (y + Y * z)]) {
                                want = 1;
                                break;
                            }
                const uint64_t i = (uint64_t)(cx + g->cells[0] * (cy + g->cells[1] * cz));
                if (g->visible[i] != want)
                    fprintf(stderr, "cell %lld,%lld,%lld of edge %u: flag %u, brute force %d\n", (long long)cx,
                            (long long)cy, (long long)cz, cell, g->visible[i], want);
                assert_int_equal(g->visible[i], want);
                visible += (uint64_t)want;
            }
    assert_int_equal(g->visible_count, visible);
}

typedef struct vol_case {
    uint64_t dims[3];
    test_pattern pat;
    ess_voxel_type type;
    int tf_kind; /* 0 random with spikes, 1 visible everywhere, 2 invisible everywhere, 3 random + NaN holes */
} vol_case;

/* The volume and TF of case c, on the OpenMP backend. */
static void open_case(const vol_case *c, uint64_t seed, scene *s)
{
    void *buf = make_voxels(c->dims, c->type, c->pat, seed);
    if (c->tf_kind == 3) {
        assert_int_equal(c->type, ESS_VOXEL_F32);
        const uint64_t n = c->dims[0] * c->dims[1] * c->dims[2];
        for (uint64_t i = 0; i < n; i += 11) ((float *)buf)[i] = NAN;
    }
    scene_wrap(s, buf, c->dims, c->type);
    const ess_volume *vol = &s->vol;
    if (c->tf_kind == 0 || c->tf_kind == 3) {
        make_tf(vol->value_min, vol->value_max + 1.0, seed + 3, 1, &s->tf);
    } else {
        const float a = c->tf_kind == 1 ? 0.2f : 0.0f;
        ess_tf_point pts[2] = {{vol->value_min - 1.0, {1, 1, 1, a}}, {vol->value_max + 1.0, {1, 1, 1, a}}};
        ess_error err;
        assert_int_equal(ess_tf_bake(pts, 2, &s->tf, &err), ESS_OK);
    }
    scene_start(s, load_backend("omp"));
}

/* Sizes around the 32^3 SVT bricks (partial bricks at the far faces, cells
 * straddling bricks, cells larger than bricks), full bricks (all visible),
 * nothing visible (the empty tree), NaN voxels. */
static const vol_case cell_cases[] = {
    {{1, 1, 1}, PATTERN_NOISE, ESS_VOXEL_U8, 1},     {{17, 9, 33}, PATTERN_BLOBS, ESS_VOXEL_F32, 0},
    {{70, 35, 45}, PATTERN_BLOBS, ESS_VOXEL_U8, 0},  {{54, 27, 40}, PATTERN_SPONGE, ESS_VOXEL_U8, 0},
    {{50, 50, 50}, PATTERN_SHELL, ESS_VOXEL_F32, 0}, {{40, 20, 33}, PATTERN_NOISE, ESS_VOXEL_I16, 0},
    {{70, 9, 35}, PATTERN_BLOBS, ESS_VOXEL_U8, 1},   {{40, 40, 8}, PATTERN_SHELL, ESS_VOXEL_U8, 2},
    {{45, 38, 36}, PATTERN_BLOBS, ESS_VOXEL_F32, 3},
};

static void test_cells_brute_force(void **state)
{
    (void)state;
    const uint32_t cells[] = {16, 1, 5, 13, 32, 48};
    for (size_t c = 0; c < sizeof cell_cases / sizeof cell_cases[0]; c++) {
        scene s;
        open_case(&cell_cases[c], 900 + 13 * c, &s);
        uint8_t *occ = ref_occupancy(&s.vol, &s.tf, NULL);
        uint64_t occupied = 0;
        for (uint64_t i = 0; i < s.vol.voxels; i++) occupied += occ[i];
        /* the edge cases are what they claim to be */
        if (cell_cases[c].tf_kind == 1) assert_int_equal(occupied, s.vol.voxels);
        if (cell_cases[c].tf_kind == 2) assert_int_equal(occupied, 0);
        if (cell_cases[c].tf_kind == 0) assert_true(occupied > 0 && occupied < s.vol.voxels);
        for (size_t k = 0; k < sizeof cells / sizeof cells[0]; k++) {
            /* the expensive small cells once per few cases */
            if (cells[k] == 1 && c % 3) continue;
            ess_accel acc;
            build_hybrid(&s, cells[k], &acc);
            check_cells(&s.vol, occ, &acc.grid, cells[k]);
            if (!occupied) assert_int_equal(acc.tree.count, 0);
            ess_accel_free(&acc);
        }
        free(occ);
        scene_close(&s);
    }
}

/* ---- the tree part --------------------------------------------------------- */

static void assert_same_tree(const ess_hierarchy *a, const ess_hierarchy *b)
{
    assert_int_equal(a->count, b->count);
    for (uint32_t i = 0; i < a->count; i++) {
        const ess_node *x = &a->nodes[i], *y = &b->nodes[i];
        for (int k = 0; k < 3; k++) {
            assert_int_equal(x->lo[k], y->lo[k]);
            assert_int_equal(x->hi[k], y->hi[k]);
        }
        assert_int_equal(x->first_child, y->first_child);
        assert_int_equal(x->parent, y->parent);
    }
}

/* The same k-d tree as kd-shallow (whatever the cell size), and the k-d
 * options shape it the same way as they shape a kd build. */
static void test_tree_is_kd_shallow(void **state)
{
    (void)state;
    const vol_case cases[] = {
        {{96, 80, 72}, PATTERN_BLOBS, ESS_VOXEL_U8, 0},  {{81, 81, 81}, PATTERN_SPONGE, ESS_VOXEL_U8, 0},
        {{64, 70, 60}, PATTERN_SHELL, ESS_VOXEL_F32, 0}, {{33, 20, 41}, PATTERN_NOISE, ESS_VOXEL_U16, 0},
        {{70, 60, 50}, PATTERN_BLOBS, ESS_VOXEL_I16, 0}, {{90, 40, 64}, PATTERN_BLOBS, ESS_VOXEL_F32, 0},
        {{20, 30, 10}, PATTERN_SHELL, ESS_VOXEL_U8, 2},
    };
    int split = 0;
    for (size_t c = 0; c < sizeof cases / sizeof cases[0]; c++) {
        scene s;
        open_case(&cases[c], 40 + c, &s);
        ess_build_params kp = kd_shallow_params();
        ess_accel kd;
        build(s.be, s.ctx, &kp, &kd);
        split += kd.tree.count > 1;
        const uint32_t cells[] = {16, 7};
        for (int k = 0; k < 2; k++) {
            ess_accel hy;
            build_hybrid(&s, cells[k], &hy);
            assert_same_tree(&hy.tree, &kd.tree);
            ess_accel_free(&hy);
        }
        /* deep with MLS: the hybrid's tree follows the k-d options */
        ess_build_params kd32 = kp, hy32 = hybrid_params(16);
        kd32.halt = hy32.halt = ESS_HALT_DEEP;
        kd32.mls = hy32.mls = 32;
        ess_accel a, b;
        build(s.be, s.ctx, &kd32, &a);
        build(s.be, s.ctx, &hy32, &b);
        assert_same_tree(&b.tree, &a.tree);
        ess_accel_free(&a);
        ess_accel_free(&b);
        ess_accel_free(&kd);
        scene_close(&s);
    }
    /* trees worth comparing (the sponge's tunnels run through: one leaf) */
    assert_true(split >= 3);
}

/* ---- images ---------------------------------------------------------------- */

/* Built on OpenMP, rendered by rbe: hybrid against naive of the same
 * renderer on the views of check_views; on OpenMP also against its own grid
 * walked alone over the whole ray, whose samples are a superset: the hybrid
 * walks the same cells over the parts of a ray that its leaves cover
 * (leaves close together as one walk, ess_hybrid_join_gap), and marches
 * only the visible ones. */
static void compare_images(const ess_backend_v1 *rbe, const char *label)
{
    const struct { uint64_t dims[3]; test_pattern pat; ess_voxel_type type; uint32_t cell; } cases[] = {
        {{48, 40, 56}, PATTERN_BLOBS, ESS_VOXEL_U8, 16},
        {{32, 32, 32}, PATTERN_BLOBS, ESS_VOXEL_U8, 8}, /* 16x16 views put rays on integer planes */
        {{60, 60, 60}, PATTERN_SHELL, ESS_VOXEL_F32, 8},
        {{54, 27, 40}, PATTERN_SPONGE, ESS_VOXEL_U8, 3},
        {{81, 81, 81}, PATTERN_SPONGE, ESS_VOXEL_U16, 16},
        {{33, 20, 41}, PATTERN_NOISE, ESS_VOXEL_U16, 5},
    };
    for (size_t c = 0; c < sizeof cases / sizeof cases[0]; c++) {
        scene s;
        scene_random(&s, load_backend("omp"), cases[c].dims, cases[c].type, cases[c].pat, 1700 + c, 1710 + c);
        void *rctx = scene_renderer(&s, rbe);
        ess_accel hy;
        build_hybrid(&s, cases[c].cell, &hy);
        assert_true(hy.grid.visible_count > 0);
        for (size_t w = 0; w < CHECK_VIEWS; w++) {
            const check_view *v = &check_views[w];
            char what[96];
            snprintf(what, sizeof what, "%s: case %zu view %zu", label, c, w);
            uint64_t sh = expect_matches_naive(rbe, rctx, &s.vol, &hy, v->w, v->h, v->frame, v->frames, v->elev, what);
            if (rbe == s.be) {
                ess_accel grid_alone = hy;
                grid_alone.kind = ESS_STRUCT_GRID;
                const shot k = render_with(&s, &grid_alone, v, 0.5f);
                assert_true(sh <= k.samples);
                free(k.img);
            }
        }
        assert_int_equal(rbe->use_accel(rctx, NULL, NULL, &(ess_error){0}), ESS_OK);
        ess_accel_free(&hy);
        scene_close(&s);
    }
}

/* test_images_cuda: built on the CPU, rendered by CUDA. */
IMAGE_TESTS(compare_images)

/* A closed hollow box, walls 3 voxels thick: every plane cuts it into two
 * halves whose tight boxes fill the node, so kd-shallow keeps the whole box
 * as one leaf and marches its empty inside; the grid skips it. */
static void test_skips_holes_in_leaves(void **state)
{
    (void)state;
    const uint64_t dims[3] = {96, 80, 72};
    uint8_t *buf = calloc(96 * 80 * 72, 1);
    assert_non_null(buf);
    fill_box(buf, dims, (const int[3]){10, 8, 6}, (const int[3]){86, 72, 66}, 200);
    fill_box(buf, dims, (const int[3]){13, 11, 9}, (const int[3]){83, 69, 63}, 0);
    const ess_tf_point pts[3] = {{0, {0, 0, 0, 0}}, {100, {1, 1, 1, 0}}, {255, {1, 0.5f, 0.2f, 0.05f}}};
    scene s;
    scene_points(&s, load_backend("omp"), buf, dims, ESS_VOXEL_U8, pts, 3);
    ess_build_params kp = kd_shallow_params();
    ess_accel hy, kd;
    build_hybrid(&s, 8, &hy);
    build(s.be, s.ctx, &kp, &kd);
    /* one leaf: the walls plus their halo */
    assert_int_equal(kd.tree.count, 1);
    assert_same_tree(&hy.tree, &kd.tree);
    /* the cells wholly inside the hollow (voxels 14..81, 12..67, 10..61 are
     * unoccupied) are off: x cells 2..9, y 2..7, z 2..6 */
    assert_true(hy.grid.visible_count + 8 * 6 * 5 <= hy.grid.count);
    for (int z = 2; z <= 6; z++)
        for (int y = 2; y <= 7; y++)
            for (int x = 2; x <= 9; x++) assert_int_equal(hy.grid.visible[x + 12 * (y + 10 * z)], 0);
    const check_view views[] = {{0, 4, 48, 40, 0.0}, {1, 8, 48, 40, 0.0}, {3, 11, 48, 40, 30.0}};
    for (int v = 0; v < 3; v++) {
        const shot a = render_with(&s, NULL, &views[v], 0.5f);
        const shot b = render_with(&s, &kd, &views[v], 0.5f);
        const shot c = render_with(&s, &hy, &views[v], 0.5f);
        /* strictly fewer, and by a margin (about 37 % here: rays through the
         * walls only gain nothing, the others skip most of the hollow) */
        assert_true(c.samples < b.samples);
        assert_true(c.samples * 4 < b.samples * 3);
        assert_true(b.samples < a.samples);
        const img_diff dk = diff_images(a.img, b.img, 48 * 40), dh = diff_images(a.img, c.img, 48 * 40);
        assert_true(dk.identical >= 0.9999 && dk.max_abs <= 1.0 / 255.0);
        assert_true(dh.identical >= 0.9999 && dh.max_abs <= 1.0 / 255.0);
        free(a.img);
        free(b.img);
        free(c.img);
    }
    ess_accel_free(&hy);
    ess_accel_free(&kd);
    scene_close(&s);
}

/* Nothing visible: an empty tree and no cell on; rendering takes no sample. */
static void test_nothing_visible(void **state)
{
    (void)state;
    const vol_case c = {{40, 33, 35}, PATTERN_BLOBS, ESS_VOXEL_U8, 2};
    scene s;
    open_case(&c, 5, &s);
    ess_accel hy;
    build_hybrid(&s, 16, &hy);
    assert_int_equal(hy.tree.count, 0);
    assert_int_equal(hy.grid.visible_count, 0);
    assert_int_equal(hy.grid.count, 3 * 3 * 3);
    const shot sh = render_with(&s, &hy, &(check_view){1, 8, 32, 24, 10.0}, 0.5f);
    assert_int_equal(sh.samples, 0);
    for (size_t i = 0; i < 32 * 24 * 4; i++) assert_true(sh.img[i] == 0.0f);
    free(sh.img);
    ess_accel_free(&hy);
    scene_close(&s);
}

/* use_accel refuses a hybrid whose tree or grid does not fit the volume,
 * and build refuses a cell edge of 0. */
static void test_validation(void **state)
{
    (void)state;
    const vol_case c = {{40, 33, 35}, PATTERN_BLOBS, ESS_VOXEL_U8, 0};
    scene s;
    open_case(&c, 6, &s);
    const ess_backend_v1 *be = s.be;
    void *ctx = s.ctx;
    ess_accel hy;
    build_hybrid(&s, 8, &hy);
    assert_true(hy.tree.count >= 1);
    ess_error err;
    assert_int_equal(be->use_accel(ctx, &hy, NULL, &err), ESS_OK);
    ess_accel bad = hy;
    bad.grid.cells[0]--;
    bad.grid.count = (uint64_t)bad.grid.cells[0] * bad.grid.cells[1] * bad.grid.cells[2];
    assert_int_equal(be->use_accel(ctx, &bad, NULL, &err), ESS_E_INTERNAL);
    bad = hy;
    bad.grid.count++;
    assert_int_equal(be->use_accel(ctx, &bad, NULL, &err), ESS_E_INTERNAL);
    bad = hy;
    bad.grid.visible = NULL;
    assert_int_equal(be->use_accel(ctx, &bad, NULL, &err), ESS_E_INTERNAL);
    bad = hy;
    bad.grid.cell = 0;
    assert_int_equal(be->use_accel(ctx, &bad, NULL, &err), ESS_E_INTERNAL);
    /* a tree node outside the volume */
    ess_node *nodes = malloc(hy.tree.count * sizeof *nodes);
    assert_non_null(nodes);
    memcpy(nodes, hy.tree.nodes, hy.tree.count * sizeof *nodes);
    nodes[0].hi[2] = 36;
    bad = hy;
    bad.tree.nodes = nodes;
    assert_int_equal(be->use_accel(ctx, &bad, NULL, &err), ESS_E_INTERNAL);
    free(nodes);
    ess_build_params zero = hybrid_params(0);
    ess_accel none;
    assert_int_equal(be->build(ctx, &zero, &none, NULL, &err), ESS_E_USAGE);
    assert_null(none.grid.visible);
    assert_null(none.tree.nodes);
    assert_int_equal(be->use_accel(ctx, NULL, NULL, &err), ESS_OK);
    ess_accel_free(&hy);
    scene_close(&s);
}

/* ---- options and the run command --------------------------------------------- */

static int parse(ess_run_options *o, int argc, const char **argv)
{
    return ess_run_options_parse(argc, (char **)argv, o);
}

static void test_options(void **state)
{
    (void)state;
    ess_run_options o;
    const char *a1[] = {"run", "--volume", "v.raw", "--tf", "t.tf", "--structure", "hybrid", NULL};
    assert_int_equal(parse(&o, 7, a1), ESS_OK);
    assert_int_equal(o.params.kind, ESS_STRUCT_HYBRID);
    assert_int_equal(o.params.cell, 16);
    assert_int_equal(o.params.halt, ESS_HALT_SHALLOW);
    assert_int_equal(o.params.mls, 0);
    assert_int_equal(o.params.plane_step, 1);
    const char *a2[] = {"run", "--volume", "v.raw", "--tf", "t.tf", "--structure", "hybrid",
                        "--cell", "8", "--dump-tree", "x.csv", NULL};
    assert_int_equal(parse(&o, 11, a2), ESS_OK);
    assert_int_equal(o.params.cell, 8);
    assert_string_equal(o.dump_tree_path, "x.csv");
}

static char *slurp(const char *path)
{
    FILE *f = fopen(path, "rb");
    assert_non_null(f);
    fseek(f, 0, SEEK_END);
    const long n = ftell(f);
    fseek(f, 0, SEEK_SET);
    char *s = malloc((size_t)n + 1);
    assert_non_null(s);
    assert_int_equal(fread(s, 1, (size_t)n, f), (size_t)n);
    s[n] = '\0';
    fclose(f);
    return s;
}

/* The number after "key": inside the object that starts at "obj": (-1 if none). */
static double json_in(const char *json, const char *obj, const char *key)
{
    char pat[64];
    snprintf(pat, sizeof pat, "\"%s\": {", obj);
    const char *o = strstr(json, pat);
    if (!o) return -1.0;
    const char *end = strchr(o, '}');
    snprintf(pat, sizeof pat, "\"%s\":", key);
    const char *k = strstr(o, pat);
    if (!k || (end && k > end)) return -1.0;
    return strtod(k + strlen(pat), NULL);
}

/* `run --structure hybrid` end to end: the stats carry both parts and the
 * grid phase, and --dump-tree writes the tree. */
static void test_run_stats(void **state)
{
    (void)state;
    char dir[128], vol_path[192], tf_path[192], stats[192], dump[192];
    snprintf(dir, sizeof dir, "/tmp/essbench-test-hybrid-%ld", (long)getpid());
    assert_int_equal(mkdir(dir, 0700), 0);
    snprintf(vol_path, sizeof vol_path, "%s/v_40x36x44_uint8.raw", dir);
    snprintf(tf_path, sizeof tf_path, "%s/t.tf", dir);
    snprintf(stats, sizeof stats, "%s/s.json", dir);
    snprintf(dump, sizeof dump, "%s/tree.csv", dir);
    const uint64_t dims[3] = {40, 36, 44};
    uint8_t *buf = make_voxels(dims, ESS_VOXEL_U8, PATTERN_SHELL, 3);
    FILE *f = fopen(vol_path, "wb");
    assert_non_null(f);
    assert_int_equal(fwrite(buf, 1, 40 * 36 * 44, f), 40 * 36 * 44);
    fclose(f);
    f = fopen(tf_path, "w");
    assert_non_null(f);
    fputs("essbench-tf 1\n0 0 0 0 0\n100 0 0 0 0\n180 1 0.5 0.2 0.2\n255 1 1 1 0.4\n", f);
    fclose(f);
    const char *argv[] = {"run",     "--volume", vol_path, "--tf",    tf_path, "--structure", "hybrid", "--cell",
                          "8",       "--backend", "omp",    "--size",  "32x24", "--frames",    "2",      "--stats",
                          stats,     "--dump-tree", dump,   NULL};
    assert_int_equal(ess_cmd_run(19, (char **)argv), 0);
    char *js = slurp(stats);
    assert_non_null(strstr(js, "\"structure\": \"hybrid\""));
    assert_true(json_in(js, "tree", "nodes") >= 1.0);
    assert_true(json_in(js, "tree", "leaves") >= 1.0);
    assert_true(json_in(js, "grid", "cell_size") == 8.0);
    assert_true(json_in(js, "grid", "cells") == 5.0 * 5.0 * 6.0);
    const double on = json_in(js, "grid", "occupied_cells");
    assert_true(on > 0.0 && on < 150.0);
    assert_true(json_in(js, "phases_ms", "grid") >= 0.0);
    assert_true(json_in(js, "phases_ms", "split") >= 0.0);
    free(js);
    char *csv = slurp(dump);
    assert_non_null(strstr(csv, "id,parent,depth,leaf,x0,y0,z0,x1,y1,z1\n0,-1,0,"));
    free(csv);
    unlink(vol_path);
    unlink(tf_path);
    unlink(stats);
    unlink(dump);
    assert_int_equal(rmdir(dir), 0);
    free(buf);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_cells_brute_force),
        cmocka_unit_test(test_tree_is_kd_shallow),
        cmocka_unit_test(test_images_omp),
        cmocka_unit_test(test_images_cuda),
        cmocka_unit_test(test_skips_holes_in_leaves),
        cmocka_unit_test(test_nothing_visible),
        cmocka_unit_test(test_validation),
        cmocka_unit_test(test_options),
        cmocka_unit_test(test_run_stats),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
