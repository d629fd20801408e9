/* Trees on the CUDA backend: the LBVH builder against the OpenMP one and
 * against brute force, and the hierarchy traversals (k-d trees and hybrids
 * built on OpenMP, LBVH built on either) against the naive marcher on the
 * GPU and against the OpenMP renderer.
 *
 * What must agree bit for bit: the LBVH node array of both builders (same
 * leaves, Morton order, splits, layout), its leaves and the non-empty bricks
 * of a triple-loop classification, and the per-frame sample counts of a tree
 * traversal on both backends (the CUDA traversal mirrors the OpenMP one:
 * same slab tests, child order, eps and cursor). Images: tree against naive
 * on the GPU as the CPU tests demand; GPU against CPU with --filter sw to
 * the ulps of the opacity correction's pow (bit for bit at step 1).
 *
 * Every GPU test calls skip() where the cuda plugin is missing or reports no
 * device. */
#include "cuda_support.h"

#include "essbench/camera.h"

/* ---- brute force: the non-empty bricks ------------------------------------ */

/* Brick flags of edge B from the brute-force voxel occupancy (ref_occupancy
 * and ref_brick_flags of support.h); returns the count of set flags. */
static uint64_t ref_bricks(const ess_volume *vol, const ess_tf *tf, int64_t B, uint8_t **flags, int64_t nb[3])
{
    uint8_t *occ = ref_occupancy(vol, tf, NULL);
    uint64_t count;
    *flags = ref_brick_flags(vol, occ, B, nb, &count);
    free(occ);
    return count;
}

/* ---- building ----------------------------------------------------------- */

static ess_build_params lbvh_params(uint32_t brick)
{
    ess_build_params p = {.kind = ESS_STRUCT_LBVH, .cell = 16, .halt = ESS_HALT_DEEP, .plane_step = 1, .brick = brick,
                          .bins = 4};
    return p;
}

/* ---- the LBVH: CUDA == OpenMP, leaves == non-empty bricks ----------------- */

typedef struct lbvh_case {
    uint64_t dims[3];
    ess_voxel_type type;
    test_pattern pat;
    uint32_t brick;
    int nans;
} lbvh_case;

static void check_lbvh_case(const lbvh_case *lc, uint64_t seed, int path)
{
    const ess_backend_v1 *gpu = cuda_or_skip(), *cpu = omp();
    void *buf = make_voxels(lc->dims, lc->type, lc->pat, seed);
    if (lc->nans) add_nans(buf, lc->dims, lc->type, seed + 1);
    ess_volume vol;
    wrap_volume(buf, lc->dims, lc->type, &vol);
    ess_tf tf;
    make_tf(vol.value_min, vol.value_max > vol.value_min ? vol.value_max : vol.value_min + 1, seed * 5 + 1, 1, &tf);
    if (path == 1) setenv("ESSBENCH_CUDA_PACKED", "0", 1);
    if (path == 2) setenv("ESSBENCH_CUDA_LINEAR", "0", 1);
    void *cg = open_ctx(gpu, &vol, &tf, ESS_FILTER_SW), *cc = open_ctx(cpu, &vol, &tf, ESS_FILTER_SW);
    unsetenv("ESSBENCH_CUDA_LINEAR");
    unsetenv("ESSBENCH_CUDA_PACKED");
    ess_build_params bp = lbvh_params(lc->brick);
    ess_accel ag, ac;
    ess_phases ph = {0};
    build_ok(gpu, cg, &bp, &ag, &ph);
    build_ok(cpu, cc, &bp, &ac, NULL);
    if (ag.tree.count != ac.tree.count)
        print_message("lbvh %llux%llux%llu type %d brick %u path %d: cuda %u nodes, omp %u\n",
                      (unsigned long long)lc->dims[0], (unsigned long long)lc->dims[1], (unsigned long long)lc->dims[2],
                      (int)lc->type, lc->brick, path, ag.tree.count, ac.tree.count);
    assert_int_equal(ag.tree.count, ac.tree.count);
    if (ac.tree.count) assert_memory_equal(ag.tree.nodes, ac.tree.nodes, ac.tree.count * sizeof(ess_node));
    assert_true(has_phase(&ph, "classify"));
    assert_true(has_phase(&ph, "compact"));
    if (ag.tree.count) {
        static const char *names[] = {"morton", "sort", "hierarchy", "boxes", "layout", "download"};
        for (size_t k = 0; k < sizeof names / sizeof names[0]; k++) assert_true(has_phase(&ph, names[k]));
    }

    /* the leaves are exactly the non-empty bricks, each once, clipped */
    uint8_t *flags;
    int64_t nb[3];
    const int64_t B = lc->brick;
    uint64_t want = ref_bricks(&vol, &tf, B, &flags, nb);
    assert_int_equal(ag.tree.count, want ? 2 * want - 1 : 0);
    uint64_t leaves = 0;
    for (uint32_t i = 0; i < ag.tree.count; i++) {
        const ess_node *n = &ag.tree.nodes[i];
        if (n->first_child) continue;
        int64_t bi[3];
        for (int a = 0; a < 3; a++) {
            assert_int_equal(n->lo[a] % B, 0);
            bi[a] = n->lo[a] / B;
            int64_t hi = (bi[a] + 1) * B < (int64_t)lc->dims[a] ? (bi[a] + 1) * B : (int64_t)lc->dims[a];
            assert_int_equal(n->hi[a], hi);
        }
        uint8_t *q = &flags[bi[0] + nb[0] * (bi[1] + nb[1] * bi[2])];
        assert_int_equal(*q, 1);
        *q = 2; /* seen */
        leaves++;
    }
    assert_int_equal(leaves, want);
    free(flags);
    const int32_t dims[3] = {(int32_t)lc->dims[0], (int32_t)lc->dims[1], (int32_t)lc->dims[2]};
    ess_error err;
    assert_int_equal(ess_hierarchy_check(&ag.tree, dims, &err), ESS_OK);

    ess_accel_free(&ag);
    ess_accel_free(&ac);
    gpu->destroy(cg);
    cpu->destroy(cc);
    ess_tf_free(&tf);
    ess_volume_close(&vol);
    free(buf);
}

static void test_lbvh_matches_omp(void **state)
{
    (void)state;
    cuda_or_skip();
    static const lbvh_case cases[] = {
        {{67, 45, 80}, ESS_VOXEL_U8, PATTERN_BLOBS, 8, 0},   /* several z-runs, packed kernel */
        {{33, 70, 41}, ESS_VOXEL_U8, PATTERN_NOISE, 3, 0},   /* bricks across a thread's 4 voxels */
        {{130, 9, 20}, ESS_VOXEL_U8, PATTERN_SHELL, 5, 0},
        {{40, 37, 19}, ESS_VOXEL_U16, PATTERN_SHELL, 8, 0},
        {{31, 9, 50}, ESS_VOXEL_I16, PATTERN_NOISE, 2, 0},
        {{45, 33, 20}, ESS_VOXEL_F32, PATTERN_BLOBS, 4, 1},
        {{20, 17, 9}, ESS_VOXEL_F64, PATTERN_SHELL, 1, 1},
        {{54, 27, 40}, ESS_VOXEL_U8, PATTERN_SPONGE, 6, 0},
        {{2100, 3, 2}, ESS_VOXEL_U8, PATTERN_NOISE, 2, 0},   /* > 1024 bricks along x: 63-bit codes */
        {{50, 40, 70}, ESS_VOXEL_U8, PATTERN_BLOBS, 40, 0},  /* a brick deeper than a z-run */
        {{64, 64, 64}, ESS_VOXEL_U8, PATTERN_NOISE, 64, 0},  /* one brick: one leaf */
        {{90, 80, 70}, ESS_VOXEL_U8, PATTERN_BLOBS, 16, 0},
        {{64, 60, 56}, ESS_VOXEL_U8, PATTERN_NOISE, 1, 0},   /* ~100k leaves: every kernel many blocks wide */
    };
    for (size_t c = 0; c < sizeof cases / sizeof cases[0]; c++) {
        const int paths = cases[c].type == ESS_VOXEL_U8 ? 3 : 2;
        for (int p = 0; p < paths; p++) check_lbvh_case(&cases[c], 1000 + 7 * c, p == 1 && paths == 2 ? 2 : p);
    }
}

/* The empty tree, one brick, the eight bricks around a corner; and a
 * build-only context builds the same tree. */
static void test_lbvh_small(void **state)
{
    (void)state;
    const ess_backend_v1 *gpu = cuda_or_skip(), *cpu = omp();
    ess_tf_point pts[4] = {{0, {0, 0, 0, 0}}, {100, {1, 1, 1, 0}}, {150, {1, 0.5f, 0.2f, 0.5f}}, {255, {1, 1, 1, 0.5f}}};
    ess_tf tf;
    ess_error err;
    assert_int_equal(ess_tf_bake(pts, 4, &tf, &err), ESS_OK);
    const uint64_t d[3] = {32, 32, 32};
    uint8_t *buf = calloc(32 * 32 * 32, 1);
    ess_volume vol;
    wrap_volume(buf, d, ESS_VOXEL_U8, &vol);
    ess_build_params bp = lbvh_params(8);
    ess_accel acc;

    /* nothing visible */
    void *ctx = open_ctx(gpu, &vol, &tf, ESS_FILTER_SW);
    build_ok(gpu, ctx, &bp, &acc, NULL);
    assert_int_equal(acc.tree.count, 0);
    assert_int_equal(gpu->use_accel(ctx, &acc, NULL, &err), ESS_OK);
    uint64_t samples;
    float *img = render_view(gpu, ctx, &vol, 24, 16, 1, 4, 10.0, 0.5f, &samples);
    for (size_t i = 0; i < 24 * 16 * 4; i++) assert_true(img[i] == 0.0f);
    assert_int_equal(samples, 0);
    free(img);
    assert_int_equal(gpu->use_accel(ctx, NULL, NULL, &err), ESS_OK);
    ess_accel_free(&acc);
    gpu->destroy(ctx);

    /* one bright voxel inside brick (1,1,1): one leaf */
    buf[12 + 32 * (12 + 32 * 12)] = 200;
    ctx = open_ctx(gpu, &vol, &tf, ESS_FILTER_SW);
    build_ok(gpu, ctx, &bp, &acc, NULL);
    assert_int_equal(acc.tree.count, 1);
    for (int a = 0; a < 3; a++) {
        assert_int_equal(acc.tree.nodes[0].lo[a], 8);
        assert_int_equal(acc.tree.nodes[0].hi[a], 16);
    }
    assert_int_equal(acc.tree.nodes[0].first_child, 0);
    assert_int_equal(acc.tree.nodes[0].parent, UINT32_MAX);
    /* the one-leaf tree renders like naive */
    uint64_t sn, st;
    assert_int_equal(gpu->use_accel(ctx, NULL, NULL, &err), ESS_OK);
    float *a = render_view(gpu, ctx, &vol, 32, 32, 1, 5, 15.0, 0.5f, &sn);
    assert_int_equal(gpu->use_accel(ctx, &acc, NULL, &err), ESS_OK);
    float *b = render_view(gpu, ctx, &vol, 32, 32, 1, 5, 15.0, 0.5f, &st);
    img_diff dd = diff_images(a, b, 32 * 32);
    assert_true(dd.identical >= 0.9999);
    assert_true(st * 4 < sn);
    free(a);
    free(b);
    ess_accel_free(&acc);
    gpu->destroy(ctx);

    /* at a brick corner the halo reaches 8 bricks: 15 nodes, as on OpenMP */
    buf[12 + 32 * (12 + 32 * 12)] = 0;
    buf[16 + 32 * (16 + 32 * 16)] = 200;
    ctx = open_ctx(gpu, &vol, &tf, ESS_FILTER_SW);
    ess_backend_config cfg = {0, 0, ESS_FILTER_SW, 0};
    void *bo = NULL;
    assert_int_equal(gpu->create(&cfg, &bo, NULL, &err), ESS_OK);
    assert_int_equal(gpu->load_volume(bo, &vol, NULL, &err), ESS_OK);
    assert_int_equal(gpu->set_tf(bo, &tf, &err), ESS_OK);
    void *cc = open_ctx(cpu, &vol, &tf, ESS_FILTER_SW);
    ess_accel ab, ac;
    build_ok(gpu, ctx, &bp, &acc, NULL);
    build_ok(gpu, bo, &bp, &ab, NULL);
    build_ok(cpu, cc, &bp, &ac, NULL);
    assert_int_equal(acc.tree.count, 15);
    assert_int_equal(ab.tree.count, 15);
    assert_int_equal(ac.tree.count, 15);
    assert_memory_equal(acc.tree.nodes, ac.tree.nodes, 15 * sizeof(ess_node));
    assert_memory_equal(ab.tree.nodes, ac.tree.nodes, 15 * sizeof(ess_node));
    ess_accel_free(&acc);
    ess_accel_free(&ab);
    ess_accel_free(&ac);
    gpu->destroy(ctx);
    gpu->destroy(bo);
    cpu->destroy(cc);
    ess_tf_free(&tf);
    ess_volume_close(&vol);
    free(buf);
}

/* use_accel of the LBVH just built uploads nothing; the same tree from the
 * OpenMP builder is uploaded and renders the same image; a rebuild while
 * a tree is in use makes render refuse until use_accel is called again. */
static void test_lbvh_own_tree(void **state)
{
    (void)state;
    const ess_backend_v1 *gpu = cuda_or_skip(), *cpu = omp();
    const uint64_t d[3] = {60, 50, 40};
    void *buf = make_voxels(d, ESS_VOXEL_U8, PATTERN_BLOBS, 61);
    ess_volume vol;
    wrap_volume(buf, d, ESS_VOXEL_U8, &vol);
    ess_tf tf;
    make_tf(vol.value_min, vol.value_max, 62, 1, &tf);
    void *cg = open_ctx(gpu, &vol, &tf, ESS_FILTER_SW), *cc = open_ctx(cpu, &vol, &tf, ESS_FILTER_SW);
    ess_build_params bp = lbvh_params(4);
    ess_accel ag, ac;
    build_ok(gpu, cg, &bp, &ag, NULL);
    build_ok(cpu, cc, &bp, &ac, NULL);
    assert_true(ag.tree.count > 100);
    ess_phases ph = {0};
    ess_error err;
    assert_int_equal(gpu->use_accel(cg, &ag, &ph, &err), ESS_OK);
    assert_false(has_phase(&ph, "upload"));
    uint64_t s_own, s_foreign;
    float *i_own = render_view(gpu, cg, &vol, 48, 40, 2, 7, 25.0, 0.5f, &s_own);
    ph.count = 0;
    assert_int_equal(gpu->use_accel(cg, &ac, &ph, &err), ESS_OK);
    assert_true(has_phase(&ph, "upload"));
    float *i_foreign = render_view(gpu, cg, &vol, 48, 40, 2, 7, 25.0, 0.5f, &s_foreign);
    assert_int_equal(s_own, s_foreign);
    assert_memory_equal(i_own, i_foreign, 48 * 40 * 4 * sizeof(float));
    free(i_foreign);

    /* rebuild with another brick while our tree is in use */
    assert_int_equal(gpu->use_accel(cg, &ag, NULL, &err), ESS_OK);
    ess_build_params bp2 = lbvh_params(8);
    ess_accel ag2;
    build_ok(gpu, cg, &bp2, &ag2, NULL);
    ess_camera cam;
    ess_camera_orbit(&cam, vol.dims, vol.spacing, 16, 16, 0, 1, 0.0);
    ess_render_params rp = {0.5f, 2.0f};
    ess_frame_result fr;
    assert_int_not_equal(gpu->render(cg, &cam, &rp, NULL, &fr, &err), ESS_OK);
    assert_non_null(strstr(err.msg, "use_accel"));
    /* the old tree is foreign now (uploaded), the new one is ours */
    ph.count = 0;
    assert_int_equal(gpu->use_accel(cg, &ag, &ph, &err), ESS_OK);
    assert_true(has_phase(&ph, "upload"));
    uint64_t s_again;
    float *i_again = render_view(gpu, cg, &vol, 48, 40, 2, 7, 25.0, 0.5f, &s_again);
    assert_int_equal(s_again, s_own);
    assert_memory_equal(i_own, i_again, 48 * 40 * 4 * sizeof(float));
    free(i_again);
    ph.count = 0;
    assert_int_equal(gpu->use_accel(cg, &ag2, &ph, &err), ESS_OK);
    assert_false(has_phase(&ph, "upload"));
    free(i_own);

    ess_accel_free(&ag);
    ess_accel_free(&ag2);
    ess_accel_free(&ac);
    gpu->destroy(cg);
    cpu->destroy(cc);
    ess_tf_free(&tf);
    ess_volume_close(&vol);
    free(buf);
}

/* ---- images: tree vs naive on the GPU, GPU vs CPU --------------------------- */

typedef struct structure {
    const char *name;
    ess_build_params bp;
    int on_gpu;   /* built by the CUDA backend (else OpenMP) */
} structure;

static const structure structures[] = {
    {"kd-shallow", {.kind = ESS_STRUCT_KD, .cell = 16, .halt = ESS_HALT_SHALLOW, .plane_step = 1, .brick = 8, .bins = 4}, 0},
    {"kd-mls32", {.kind = ESS_STRUCT_KD, .cell = 16, .halt = ESS_HALT_DEEP, .mls = 32, .plane_step = 1, .brick = 8, .bins = 4}, 0},
    {"kd deep", {.kind = ESS_STRUCT_KD, .cell = 16, .halt = ESS_HALT_DEEP, .plane_step = 1, .brick = 8, .bins = 4}, 0},
    {"lbvh cuda", {.kind = ESS_STRUCT_LBVH, .cell = 16, .halt = ESS_HALT_DEEP, .plane_step = 1, .brick = 4, .bins = 4}, 1},
    {"lbvh omp", {.kind = ESS_STRUCT_LBVH, .cell = 16, .halt = ESS_HALT_DEEP, .plane_step = 1, .brick = 8, .bins = 4}, 0},
    {"hybrid c4", {.kind = ESS_STRUCT_HYBRID, .cell = 4, .halt = ESS_HALT_SHALLOW, .plane_step = 1, .brick = 8, .bins = 4}, 0},
    {"hybrid c8", {.kind = ESS_STRUCT_HYBRID, .cell = 8, .halt = ESS_HALT_SHALLOW, .plane_step = 1, .brick = 8, .bins = 4}, 0},
    /* more leaves than the span walk takes: the lane walk instead */
    {"hybrid deep", {.kind = ESS_STRUCT_HYBRID, .cell = 8, .halt = ESS_HALT_DEEP, .plane_step = 1, .brick = 8, .bins = 4}, 0},
};
#define NSTRUCTS (sizeof structures / sizeof structures[0])

static const struct { uint32_t frame, frames, w, h; double elev; } views[] = {
    {0, 4, 64, 48, 0.0}, {1, 4, 64, 48, 0.0}, {1, 8, 64, 48, 0.0}, {5, 17, 64, 48, 20.0},
    {0, 1, 64, 48, 89.0}, {3, 7, 64, 48, -89.0}, {0, 4, 16, 16, 0.0}, {2, 4, 16, 16, 0.0},
};
#define NVIEWS (sizeof views / sizeof views[0])

static const struct {
    uint64_t dims[3];
    test_pattern pat;
    ess_voxel_type type;
    float step;
} image_cases[] = {
    {{48, 40, 56}, PATTERN_BLOBS, ESS_VOXEL_U8, 0.5f},
    {{32, 32, 32}, PATTERN_BLOBS, ESS_VOXEL_U8, 1.0f}, /* 16x16 views put rays on integer planes */
    {{50, 50, 50}, PATTERN_SHELL, ESS_VOXEL_F32, 0.5f},
    {{54, 27, 40}, PATTERN_SPONGE, ESS_VOXEL_U8, 0.7f},
    {{33, 20, 41}, PATTERN_NOISE, ESS_VOXEL_U16, 1.0f},
};
#define NIMAGES (sizeof image_cases / sizeof image_cases[0])

static void test_tree_images(void **state)
{
    (void)state;
    const ess_backend_v1 *gpu = cuda_or_skip(), *cpu = omp();
    for (size_t c = 0; c < NIMAGES; c++) {
        void *buf = make_voxels(image_cases[c].dims, image_cases[c].type, image_cases[c].pat, 1700 + c);
        ess_volume vol;
        wrap_volume(buf, image_cases[c].dims, image_cases[c].type, &vol);
        ess_tf tf;
        make_tf(vol.value_min, vol.value_max, 1710 + c, 1, &tf);
        void *cc = open_ctx(cpu, &vol, &tf, ESS_FILTER_SW);
        void *gs = open_ctx(gpu, &vol, &tf, ESS_FILTER_SW), *gh = open_ctx(gpu, &vol, &tf, ESS_FILTER_HW);
        const float step = image_cases[c].step;
        for (size_t s = 0; s < NSTRUCTS; s++) {
            ess_accel acc;
            build_ok(structures[s].on_gpu ? gpu : cpu, structures[s].on_gpu ? gs : cc, &structures[s].bp, &acc, NULL);
            uint64_t skipped = 0, total = 0;
            for (size_t v = 0; v < NVIEWS; v++) {
                const uint32_t W = views[v].w, H = views[v].h, fr = views[v].frame, frs = views[v].frames;
                const double el = views[v].elev;
                ess_error err;
                /* the GPU, both filters: the tree against naive */
                for (int f = 0; f < 2; f++) {
                    void *g = f ? gh : gs;
                    uint64_t sn, sk;
                    assert_int_equal(gpu->use_accel(g, NULL, NULL, &err), ESS_OK);
                    float *naive = render_view(gpu, g, &vol, W, H, fr, frs, el, step, &sn);
                    ess_status st = gpu->use_accel(g, &acc, NULL, &err);
                    if (st) fprintf(stderr, "use_accel %s: %s\n", structures[s].name, err.msg);
                    assert_int_equal(st, ESS_OK);
                    float *kimg = render_view(gpu, g, &vol, W, H, fr, frs, el, step, &sk);
                    img_diff d = diff_images(naive, kimg, (size_t)W * H);
                    if (d.identical < 0.9999 || d.max_abs > 1.0 / 255.0 || sk > sn)
                        print_message("case %zu %s view %zu %s: identical %.6f max %.3g samples %llu naive %llu\n", c,
                                      structures[s].name, v, f ? "hw" : "sw", d.identical, d.max_abs,
                                      (unsigned long long)sk, (unsigned long long)sn);
                    assert_true(d.identical >= 0.9999);
                    assert_true(d.max_abs <= 1.0 / 255.0);
                    assert_true(sk <= sn);
                    if (!f) {
                        skipped += sn - sk;
                        total += sn;
                    }
                    free(naive);
                    free(kimg);
                }
                /* --filter sw against the CPU rendering the same accel */
                uint64_t sc, sg;
                assert_int_equal(cpu->use_accel(cc, &acc, NULL, &err), ESS_OK);
                assert_int_equal(gpu->use_accel(gs, &acc, NULL, &err), ESS_OK);
                float *ic = render_view(cpu, cc, &vol, W, H, fr, frs, el, step, &sc);
                float *ig = render_view(gpu, gs, &vol, W, H, fr, frs, el, step, &sg);
                img_diff d = diff_images(ic, ig, (size_t)W * H);
                if (sc != sg || d.max_abs > 2.0 / 255.0 || d.rmse > 1e-3 || (step == 1.0f && d.max_abs != 0.0))
                    print_message("case %zu %s view %zu: samples cpu %llu gpu %llu, max %g rmse %g identical %g\n", c,
                                  structures[s].name, v, (unsigned long long)sc, (unsigned long long)sg, d.max_abs,
                                  d.rmse, d.identical);
                assert_int_equal(sg, sc);
                assert_true(d.max_abs <= 2.0 / 255.0);
                assert_true(d.rmse <= 1e-3);
                if (step == 1.0f) assert_true(d.max_abs == 0.0);
                free(ic);
                free(ig);
            }
            /* the sparse volumes (blobs, shell: 25-60% of the samples are in
             * empty space on the CPU): deep trees and hybrids must skip */
            if ((image_cases[c].pat == PATTERN_BLOBS || image_cases[c].pat == PATTERN_SHELL) &&
                (structures[s].bp.halt == ESS_HALT_DEEP || structures[s].bp.kind != ESS_STRUCT_KD)) {
                if (!(skipped > total / 20))
                    print_message("case %zu %s: skipped %llu of %llu samples\n", c, structures[s].name,
                                  (unsigned long long)skipped, (unsigned long long)total);
                assert_true(skipped > total / 20);
            }
            ess_error err;
            assert_int_equal(cpu->use_accel(cc, NULL, NULL, &err), ESS_OK);
            assert_int_equal(gpu->use_accel(gs, NULL, NULL, &err), ESS_OK);
            assert_int_equal(gpu->use_accel(gh, NULL, NULL, &err), ESS_OK);
            ess_accel_free(&acc);
        }
        cpu->destroy(cc);
        gpu->destroy(gs);
        gpu->destroy(gh);
        ess_tf_free(&tf);
        ess_volume_close(&vol);
        free(buf);
    }
}

/* ---- every way of walking a tree takes the same samples --------------------- */

/* ESSBENCH_CUDA_TREE only changes how the lanes of a warp walk the tree
 * (each on its own, the warp's rays together, or for hybrids the leaves
 * first and then their cells in one loop), never which samples a ray
 * takes or in which order: the image
 * and the sample count of every mode equal the lane mode's bit for bit,
 * for trees, LBVHs and hybrids, both filters. Case 1's 16x16 views put
 * rays on integer planes, where the warp walk must hand over to the lanes
 * (no plane orders two children for a ray lying in their shared face). */
static void test_tree_modes(void **state)
{
    (void)state;
    const ess_backend_v1 *gpu = cuda_or_skip(), *cpu = omp();
    static const char *const modes[] = {"lane", "warp", "spans", NULL}; /* NULL: unset, the default */
    const size_t nb = sizeof modes / sizeof modes[0];
    const size_t cases[] = {0, 1, 3};
    int hybrid_sizes[3] = {0, 0, 0};
    for (size_t ci = 0; ci < sizeof cases / sizeof cases[0]; ci++) {
        const size_t c = cases[ci];
        void *buf = make_voxels(image_cases[c].dims, image_cases[c].type, image_cases[c].pat, 1800 + c);
        ess_volume vol;
        wrap_volume(buf, image_cases[c].dims, image_cases[c].type, &vol);
        ess_tf tf;
        make_tf(vol.value_min, vol.value_max, 1810 + c, 1, &tf);
        void *cc = open_ctx(cpu, &vol, &tf, ESS_FILTER_SW), *gb = open_ctx(gpu, &vol, &tf, ESS_FILTER_SW);
        for (size_t s = 0; s < NSTRUCTS; s++) {
            ess_accel acc;
            build_ok(structures[s].on_gpu ? gpu : cpu, structures[s].on_gpu ? gb : cc, &structures[s].bp, &acc, NULL);
            /* the default walk of a hybrid: one leaf's alone (TREE_ONE),
             * the span walk for trees of 2 to 63 nodes (ESS_CUDA_SPANS in
             * src/backend_cuda/render.cuh), the lane walk beyond; all
             * three are covered */
            if (acc.kind == ESS_STRUCT_HYBRID && acc.tree.count > 0)
                hybrid_sizes[acc.tree.count == 1 ? 0 : acc.tree.count <= 63 ? 1 : 2] = 1;
            for (int f = 0; f < 2; f++) {
                float *ref[NVIEWS] = {0};
                uint64_t ref_samples[NVIEWS] = {0};
                for (size_t b = 0; b < nb; b++) {
                    if (modes[b]) setenv("ESSBENCH_CUDA_TREE", modes[b], 1);
                    else unsetenv("ESSBENCH_CUDA_TREE");
                    void *g = open_ctx(gpu, &vol, &tf, f ? ESS_FILTER_HW : ESS_FILTER_SW);
                    ess_error err;
                    assert_int_equal(gpu->use_accel(g, &acc, NULL, &err), ESS_OK);
                    for (size_t v = 0; v < NVIEWS; v++) {
                        uint64_t sg;
                        float *img = render_view(gpu, g, &vol, views[v].w, views[v].h, views[v].frame,
                                                 views[v].frames, views[v].elev, image_cases[c].step, &sg);
                        if (b == 0) {
                            ref[v] = img;
                            ref_samples[v] = sg;
                            continue;
                        }
                        const size_t bytes = (size_t)views[v].w * views[v].h * 4 * sizeof(float);
                        if (sg != ref_samples[v] || memcmp(img, ref[v], bytes) != 0)
                            print_message("case %zu %s filter %d mode %s view %zu: samples %llu, lane %llu\n", c,
                                          structures[s].name, f, modes[b] ? modes[b] : "default", v,
                                          (unsigned long long)sg, (unsigned long long)ref_samples[v]);
                        assert_int_equal(sg, ref_samples[v]);
                        assert_memory_equal(img, ref[v], bytes);
                        free(img);
                    }
                    gpu->destroy(g);
                }
                for (size_t v = 0; v < NVIEWS; v++) free(ref[v]);
            }
            ess_accel_free(&acc);
        }
        unsetenv("ESSBENCH_CUDA_TREE");
        cpu->destroy(cc);
        gpu->destroy(gb);
        ess_tf_free(&tf);
        ess_volume_close(&vol);
        free(buf);
    }
    assert_true(hybrid_sizes[0] && hybrid_sizes[1] && hybrid_sizes[2]);
}

/* ---- a tree deeper than the small stack ----------------------------------- */

/* A comb along x: inner node k covers [k, X) and splits off the slab
 * [k, k+1) (on the left for even k, on the right for odd k); height X. */
static ess_hierarchy comb_tree(const uint64_t dims[3])
{
    const int32_t X = (int32_t)dims[0];
    ess_hierarchy h;
    h.count = (uint32_t)(2 * X - 1);
    h.nodes = calloc(h.count, sizeof(ess_node));
    assert_non_null(h.nodes);
    uint32_t pos = 0, next = 1, parent = UINT32_MAX;
    for (int32_t k = 0;; k++) {
        ess_node *n = &h.nodes[pos];
        n->lo[0] = k;
        n->hi[0] = X;
        for (int a = 1; a < 3; a++) {
            n->lo[a] = 0;
            n->hi[a] = (int32_t)dims[a];
        }
        n->parent = parent;
        if (k == X - 1) break; /* the last slab is a leaf */
        n->first_child = next;
        const uint32_t slab = next + (uint32_t)(k & 1), rest = next + 1u - (uint32_t)(k & 1);
        ess_node *l = &h.nodes[slab];
        l->lo[0] = k;
        l->hi[0] = k + 1;
        for (int a = 1; a < 3; a++) {
            l->lo[a] = 0;
            l->hi[a] = (int32_t)dims[a];
        }
        l->first_child = 0;
        l->parent = pos;
        parent = pos;
        pos = rest;
        next += 2;
    }
    return h;
}

static void test_deep_tree(void **state)
{
    (void)state;
    const ess_backend_v1 *gpu = cuda_or_skip(), *cpu = omp();
    const uint64_t d[3] = {150, 24, 20};
    void *buf = make_voxels(d, ESS_VOXEL_U8, PATTERN_BLOBS, 91);
    ess_volume vol;
    wrap_volume(buf, d, ESS_VOXEL_U8, &vol);
    ess_tf tf;
    make_tf(vol.value_min, vol.value_max, 92, 1, &tf);
    void *cc = open_ctx(cpu, &vol, &tf, ESS_FILTER_SW);
    ess_accel acc;
    memset(&acc, 0, sizeof acc);
    acc.kind = ESS_STRUCT_KD;
    acc.tree = comb_tree(d);
    const int32_t dims[3] = {150, 24, 20};
    ess_error err;
    assert_int_equal(ess_hierarchy_check(&acc.tree, dims, &err), ESS_OK);
    /* every way of walking the tree (the 256-entry stack) */
    static const char *const modes[] = {"lane", "warp"};
    for (int m = 0; m < 2; m++) {
        setenv("ESSBENCH_CUDA_TREE", modes[m], 1);
        void *cg = open_ctx(gpu, &vol, &tf, ESS_FILTER_SW);
        for (size_t v = 0; v < NVIEWS; v++) {
            const uint32_t W = views[v].w, H = views[v].h;
            uint64_t sn, sk, sc;
            assert_int_equal(gpu->use_accel(cg, NULL, NULL, &err), ESS_OK);
            float *naive = render_view(gpu, cg, &vol, W, H, views[v].frame, views[v].frames, views[v].elev, 0.5f, &sn);
            assert_int_equal(gpu->use_accel(cg, &acc, NULL, &err), ESS_OK);
            float *kimg = render_view(gpu, cg, &vol, W, H, views[v].frame, views[v].frames, views[v].elev, 0.5f, &sk);
            assert_int_equal(cpu->use_accel(cc, &acc, NULL, &err), ESS_OK);
            float *cimg = render_view(cpu, cc, &vol, W, H, views[v].frame, views[v].frames, views[v].elev, 0.5f, &sc);
            img_diff dn = diff_images(naive, kimg, (size_t)W * H), dc = diff_images(cimg, kimg, (size_t)W * H);
            if (dn.identical < 0.9999 || sk != sc)
                print_message("comb %s view %zu: identical %.6f, samples gpu %llu cpu %llu naive %llu\n", modes[m],
                              v, dn.identical, (unsigned long long)sk, (unsigned long long)sc,
                              (unsigned long long)sn);
            assert_true(dn.identical >= 0.9999);
            assert_true(dn.max_abs <= 1.0 / 255.0);
            assert_int_equal(sk, sc);
            assert_true(dc.max_abs <= 2.0 / 255.0);
            assert_true(dc.rmse <= 1e-3);
            free(naive);
            free(kimg);
            free(cimg);
        }
        assert_int_equal(gpu->use_accel(cg, NULL, NULL, &err), ESS_OK);
        gpu->destroy(cg);
    }
    unsetenv("ESSBENCH_CUDA_TREE");
    assert_int_equal(cpu->use_accel(cc, NULL, NULL, &err), ESS_OK);
    ess_accel_free(&acc);
    cpu->destroy(cc);
    ess_tf_free(&tf);
    ess_volume_close(&vol);
    free(buf);
}

/* ---- what use_accel and build refuse ---------------------------------------- */

static void test_refusals(void **state)
{
    (void)state;
    const ess_backend_v1 *gpu = cuda_or_skip();
    const uint64_t d[3] = {260, 8, 8};
    void *buf = make_voxels(d, ESS_VOXEL_U8, PATTERN_BLOBS, 95);
    ess_volume vol;
    wrap_volume(buf, d, ESS_VOXEL_U8, &vol);
    ess_tf tf;
    make_tf(vol.value_min, vol.value_max, 96, 1, &tf);
    void *cg = open_ctx(gpu, &vol, &tf, ESS_FILTER_SW);
    ess_error err;

    /* the sweep builder of k-d trees and hybrids runs on the CPU only */
    ess_build_params kd = structures[0].bp, hy = structures[5].bp;
    kd.builder = hy.builder = ESS_KD_BUILDER_SWEEP;
    ess_accel a;
    err.msg[0] = '\0';
    assert_int_equal(gpu->build(cg, &kd, &a, NULL, &err), ESS_E_USAGE);
    assert_non_null(strstr(err.msg, "--build-backend omp"));
    err.msg[0] = '\0';
    assert_int_equal(gpu->build(cg, &hy, &a, NULL, &err), ESS_E_USAGE);
    assert_non_null(strstr(err.msg, "--build-backend omp"));

    /* a comb of height 260: deeper than any renderer takes */
    ess_accel deep;
    memset(&deep, 0, sizeof deep);
    deep.kind = ESS_STRUCT_KD;
    deep.tree = comb_tree(d);
    assert_int_equal(gpu->use_accel(cg, &deep, NULL, &err), ESS_E_INTERNAL);
    /* a child index past the end */
    ess_accel bad;
    memset(&bad, 0, sizeof bad);
    bad.kind = ESS_STRUCT_LBVH;
    bad.tree.count = 3;
    bad.tree.nodes = calloc(3, sizeof(ess_node));
    for (int i = 0; i < 3; i++) {
        for (int k = 0; k < 3; k++) {
            bad.tree.nodes[i].lo[k] = 0;
            bad.tree.nodes[i].hi[k] = (int32_t)d[k];
        }
    }
    bad.tree.nodes[0].first_child = 2;
    assert_int_equal(gpu->use_accel(cg, &bad, NULL, &err), ESS_E_INTERNAL);
    /* a hybrid whose grid does not fit the volume */
    ess_accel hyb;
    memset(&hyb, 0, sizeof hyb);
    hyb.kind = ESS_STRUCT_HYBRID;
    hyb.tree.count = 1;
    hyb.tree.nodes = calloc(1, sizeof(ess_node));
    for (int k = 0; k < 3; k++) hyb.tree.nodes[0].hi[k] = (int32_t)d[k];
    hyb.tree.nodes[0].parent = UINT32_MAX;
    hyb.grid.cell = 4;
    hyb.grid.cells[0] = 64; /* needs 65 */
    hyb.grid.cells[1] = hyb.grid.cells[2] = 2;
    hyb.grid.count = 64 * 2 * 2;
    hyb.grid.visible = calloc(hyb.grid.count, 1);
    assert_int_equal(gpu->use_accel(cg, &hyb, NULL, &err), ESS_E_INTERNAL);
    /* after a refusal nothing is in use: render is naive, the same samples
     * as after use_accel(NULL). 17x17: a pixel row through the middle (the
     * volume is 8 voxels high in a view fitted to its 260; at 16x16 no
     * pixel centre meets it, on either backend, and there are no samples) */
    ess_camera cam;
    ess_camera_orbit(&cam, vol.dims, vol.spacing, 17, 17, 0, 1, 0.0);
    ess_render_params rp = {0.5f, 2.0f};
    ess_frame_result fr, naive;
    assert_int_equal(gpu->render(cg, &cam, &rp, NULL, &fr, &err), ESS_OK);
    assert_int_equal(gpu->use_accel(cg, NULL, NULL, &err), ESS_OK);
    assert_int_equal(gpu->render(cg, &cam, &rp, NULL, &naive, &err), ESS_OK);
    assert_true(naive.samples > 0);
    assert_int_equal(fr.samples, naive.samples);

    ess_accel_free(&deep);
    ess_accel_free(&bad);
    ess_accel_free(&hyb);
    gpu->destroy(cg);
    ess_tf_free(&tf);
    ess_volume_close(&vol);
    free(buf);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_lbvh_matches_omp),
        cmocka_unit_test(test_lbvh_small),
        cmocka_unit_test(test_lbvh_own_tree),
        cmocka_unit_test(test_tree_images),
        cmocka_unit_test(test_tree_modes),
        cmocka_unit_test(test_deep_tree),
        cmocka_unit_test(test_refusals),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
