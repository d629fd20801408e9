/* The CUDA backend against the OpenMP backend and against brute force.
 *
 * Every GPU test calls skip() where the cuda plugin is missing or reports no
 * device, so CI without a GPU passes; test_no_device is the one that runs
 * only there (it checks that create() refuses with the driver's reason).
 *
 * What must agree bit for bit: occupancy (counts and masks), grid ranges and
 * flags, and per-frame sample counts (both backends take the same lattice
 * and the same DDA). Images: grid against naive on the GPU as the CPU test
 * demands; GPU against CPU within the tolerances of the software filter
 * (the arithmetic is the same, only the opacity-correction pow differs by
 * ulps) and, looser, of the 9-bit hardware filter. */
#include "support.h"

#include "essbench/camera.h"
#include "essbench/classify.h"

static const ess_backend_v1 *cuda_or_skip(void)
{
    const ess_backend_v1 *be = load_backend("cuda");
    if (!be) skip();
    return be;
}

static const ess_backend_v1 *omp(void)
{
    const ess_backend_v1 *be = load_backend("omp");
    assert_non_null(be);
    return be;
}

static double phase_ms(const ess_phases *ph, const char *name, int *found)
{
    for (int i = 0; i < ph->count; i++)
        if (strcmp(ph->p[i].name, name) == 0) {
            if (found) *found = 1;
            return ph->p[i].ms;
        }
    if (found) *found = 0;
    return 0.0;
}

static int has_phase(const ess_phases *ph, const char *name)
{
    int f = 0;
    phase_ms(ph, name, &f);
    return f;
}

/* Sprinkles NaN into a float volume: single voxels and one whole 3x3x3
 * block (a neighbourhood of only NaN, which must classify as empty). */
static void add_nans(void *buf, const uint64_t dims[3], ess_voxel_type type, uint64_t seed)
{
    uint64_t n = dims[0] * dims[1] * dims[2];
    for (uint64_t k = 0; k < n / 50 + 1; k++) {
        uint64_t i = rng_next(&seed) % n;
        if (type == ESS_VOXEL_F32) ((float *)buf)[i] = NAN;
        else ((double *)buf)[i] = NAN;
    }
    for (uint64_t z = 0; z < 5 && z < dims[2]; z++)
        for (uint64_t y = 0; y < 5 && y < dims[1]; y++)
            for (uint64_t x = 0; x < 5 && x < dims[0]; x++) {
                uint64_t i = x + dims[0] * (y + dims[1] * z);
                if (type == ESS_VOXEL_F32) ((float *)buf)[i] = NAN;
                else ((double *)buf)[i] = NAN;
            }
}

/* ------------------------------------------------------------------------ */
/* Runs everywhere: without a device, create() refuses with the reason. */
static void test_no_device(void **state)
{
    (void)state;
    const ess_backend_v1 *be = NULL;
    ess_error err;
    if (!getenv("ESSBENCH_PLUGIN_PATH")) setenv("ESSBENCH_PLUGIN_PATH", "build", 0);
    if (ess_plugin_load("cuda", &be, NULL, 0, &err) != ESS_OK) skip();  /* built with CUDA=0 */
    assert_string_equal(be->name, "cuda");
    assert_int_equal(be->abi_version, ESS_BACKEND_ABI_VERSION);
    ess_device_info info;
    memset(&info, 0x55, sizeof info);
    be->describe(0, &info);
    if (info.available) skip();
    assert_true(info.reason[0] != '\0');
    assert_non_null(strchr(info.reason, ':'));
    ess_backend_config cfg = {0, 0, ESS_FILTER_HW, 1};
    void *ctx = (void *)&cfg;
    err.msg[0] = '\0';
    ess_device_info ci;
    assert_int_equal(be->create(&cfg, &ctx, &ci, &err), ESS_E_BACKEND);
    assert_null(ctx);
    assert_true(err.msg[0] != '\0');
    assert_non_null(strstr(err.msg, info.reason));
}

/* --device out of range is ESS_E_BACKEND naming the index. */
static void test_device_out_of_range(void **state)
{
    (void)state;
    const ess_backend_v1 *be = cuda_or_skip();
    ess_device_info info;
    be->describe(0, &info);
    assert_true(info.available);
    assert_non_null(strstr(info.name, "(cc "));
    assert_non_null(strstr(info.name, "GiB)"));
    ess_backend_config cfg = {0, 9999, ESS_FILTER_HW, 1};
    void *ctx = NULL;
    ess_error err;
    assert_int_equal(be->create(&cfg, &ctx, NULL, &err), ESS_E_BACKEND);
    assert_null(ctx);
    assert_non_null(strstr(err.msg, "9999"));
    be->describe(-1, &info);
    assert_false(info.available);
}

/* A tuning knob set to a value it does not know fails create() with
 * ESS_E_USAGE naming the knob and the value; valid and empty values
 * create a context. */
static void test_bad_knob(void **state)
{
    (void)state;
    const ess_backend_v1 *be = cuda_or_skip();
    static const char *const bad[][2] = {{"ESSBENCH_CUDA_TREE", "lanes"},      {"ESSBENCH_CUDA_BLOCK", "512"},
                                         {"ESSBENCH_CUDA_SMEM_TF", "yes"},     {"ESSBENCH_CUDA_PACKED", "00"},
                                         {"ESSBENCH_CUDA_KD_NO_PDL", "true"}, {"ESSBENCH_CUDA_LINEAR", "off"},
                                         {"ESSBENCH_CUDA_KD_SMALL", "12x"},   {"ESSBENCH_CUDA_KD_SMALL", "-1"},
                                         {"ESSBENCH_CUDA_KD_SMALL", "1048577"}, {"ESSBENCH_CUDA_KD_TASKS", "all"},
                                         {"ESSBENCH_CUDA_KD_HOST_NUMBERING", "yes"}};
    ess_backend_config cfg = {0, 0, ESS_FILTER_HW, 1};
    for (size_t k = 0; k < sizeof bad / sizeof bad[0]; k++) {
        setenv(bad[k][0], bad[k][1], 1);
        void *ctx = NULL;
        ess_error err;
        err.msg[0] = '\0';
        const ess_status st = be->create(&cfg, &ctx, NULL, &err);
        unsetenv(bad[k][0]);
        if (st != ESS_E_USAGE || ctx || !strstr(err.msg, bad[k][0]) || !strstr(err.msg, bad[k][1]))
            fail_msg("%s=%s: status %d, message '%s'", bad[k][0], bad[k][1], (int)st, err.msg);
    }
    static const char *const good[][2] = {{"ESSBENCH_CUDA_TREE", "spans"}, {"ESSBENCH_CUDA_TREE", ""},
                                          {"ESSBENCH_CUDA_BLOCK", "256"},  {"ESSBENCH_CUDA_KD_SMALL", "1048576"},
                                          {"ESSBENCH_CUDA_KD_SMALL", "0"},   {"ESSBENCH_CUDA_KD_TASKS", "0"}};
    for (size_t k = 0; k < sizeof good / sizeof good[0]; k++) {
        setenv(good[k][0], good[k][1], 1);
        void *ctx = NULL;
        ess_error err;
        const ess_status st = be->create(&cfg, &ctx, NULL, &err);
        unsetenv(good[k][0]);
        if (st != ESS_OK) fail_msg("%s=%s: status %d, message '%s'", good[k][0], good[k][1], (int)st, err.msg);
        be->destroy(ctx);
    }
}

/* ------------------------------------------------------------------------ */
/* Occupancy: brute force (ref_occupancy of support.h, independent of the
 * production rule) and the OpenMP backend, every voxel type, linear and
 * texture read paths.
 * path 0: the default (linear copy; packed kernel for uint8), 1: the
 * generic kernel on the linear copy, 2: the generic kernel on the texture. */
static void check_classify_case(const uint64_t dims[3], ess_voxel_type type, test_pattern pat, uint64_t seed,
                                int nans, int path)
{
    const ess_backend_v1 *gpu = cuda_or_skip(), *cpu = omp();
    void *buf = make_voxels(dims, type, pat, seed);
    if (nans) add_nans(buf, dims, type, seed + 1);
    ess_volume vol;
    wrap_volume(buf, dims, type, &vol);
    uint64_t n = vol.voxels;
    uint8_t *mg = malloc(n), *mc = malloc(n);
    assert_non_null(mg);
    assert_non_null(mc);
    if (path == 1) setenv("ESSBENCH_CUDA_PACKED", "0", 1);
    if (path == 2) setenv("ESSBENCH_CUDA_LINEAR", "0", 1);
    for (int t = 0; t < 3; t++) {
        ess_tf tf;
        /* A constant volume (the 1x1x1 cases) has min == max, and
         * ess_tf_bake refuses a TF whose ends coincide: widen it, as
         * test_classify.c does. */
        double lo = vol.value_min, hi = vol.value_max > vol.value_min ? vol.value_max : vol.value_min + 1.0;
        if (t == 2) { lo += 0.3 * (hi - lo); hi -= 0.2 * (hi - lo); }  /* values outside the domain */
        make_tf(lo, hi, seed * 7 + (uint64_t)t, t != 1, &tf);
        void *cg = open_ctx(gpu, &vol, &tf, ESS_FILTER_SW), *cc = open_ctx(cpu, &vol, &tf, ESS_FILTER_SW);
        ess_classify_result rg, rc;
        ess_phases ph = {0};
        ess_error err;
        memset(mg, 0x77, n);
        assert_int_equal(gpu->classify(cg, mg, &rg, &ph, &err), ESS_OK);
        assert_true(has_phase(&ph, "classify"));
        assert_int_equal(cpu->classify(cc, mc, &rc, NULL, &err), ESS_OK);
        uint64_t ob;
        uint8_t *mb = ref_occupancy(&vol, &tf, &ob);
        assert_int_equal(rg.occupied_voxels, ob);
        assert_int_equal(rg.occupied_voxels, rc.occupied_voxels);
        assert_int_equal(rg.nonempty_bricks, rc.nonempty_bricks);
        assert_int_equal(rg.bricks, rc.bricks);
        assert_memory_equal(mg, mb, n);
        assert_memory_equal(mg, mc, n);
        free(mb);
        /* Without a mask the counts are the same. */
        ess_classify_result r2;
        assert_int_equal(gpu->classify(cg, NULL, &r2, NULL, &err), ESS_OK);
        assert_int_equal(r2.occupied_voxels, rg.occupied_voxels);
        assert_int_equal(r2.nonempty_bricks, rg.nonempty_bricks);
        gpu->destroy(cg);
        cpu->destroy(cc);
        ess_tf_free(&tf);
    }
    unsetenv("ESSBENCH_CUDA_LINEAR");
    unsetenv("ESSBENCH_CUDA_PACKED");
    free(mg);
    free(mc);
    ess_volume_close(&vol);
    free(buf);
}

static void test_classify_matches(void **state)
{
    (void)state;
    const struct { uint64_t dims[3]; ess_voxel_type type; test_pattern pat; int nans; } cases[] = {
        {{67, 45, 80}, ESS_VOXEL_U8, PATTERN_BLOBS, 0},
        {{33, 70, 41}, ESS_VOXEL_U8, PATTERN_NOISE, 0},
        {{27, 27, 27}, ESS_VOXEL_U8, PATTERN_SPONGE, 0},
        {{40, 37, 19}, ESS_VOXEL_U16, PATTERN_SHELL, 0},
        {{31, 9, 50}, ESS_VOXEL_I16, PATTERN_NOISE, 0},
        {{45, 33, 20}, ESS_VOXEL_F32, PATTERN_BLOBS, 1},
        {{1, 1, 1}, ESS_VOXEL_F32, PATTERN_NOISE, 0},
        {{20, 17, 9}, ESS_VOXEL_F64, PATTERN_SHELL, 1},
        {{129, 3, 2}, ESS_VOXEL_U8, PATTERN_NOISE, 0},
        {{256, 17, 12}, ESS_VOXEL_U8, PATTERN_BLOBS, 0},
        {{130, 9, 20}, ESS_VOXEL_U8, PATTERN_SHELL, 0},
        {{1, 1, 1}, ESS_VOXEL_U8, PATTERN_NOISE, 0},
        {{5, 70, 3}, ESS_VOXEL_U8, PATTERN_NOISE, 0},
    };
    for (size_t c = 0; c < sizeof cases / sizeof cases[0]; c++)
        for (int path = 0; path < 3; path++)
            check_classify_case(cases[c].dims, cases[c].type, cases[c].pat, 100 + c, cases[c].nans, path);
}

/* ------------------------------------------------------------------------ */
/* Grid ranges and flags identical to the OpenMP backend's; a TF change
 * only remaps; use_accel of our own grid uploads nothing, a foreign one is
 * uploaded. */
static int same_float(float a, float b) { return (a != a && b != b) || a == b; }

static void test_grid_matches(void **state)
{
    (void)state;
    const ess_backend_v1 *gpu = cuda_or_skip(), *cpu = omp();
    const struct { uint64_t dims[3]; ess_voxel_type type; test_pattern pat; uint32_t cell; int nans; } cases[] = {
        {{67, 45, 80}, ESS_VOXEL_U8, PATTERN_BLOBS, 8, 0},
        {{40, 40, 8}, ESS_VOXEL_U16, PATTERN_SHELL, 5, 0},
        {{33, 20, 41}, ESS_VOXEL_I16, PATTERN_NOISE, 3, 0},
        {{50, 31, 22}, ESS_VOXEL_F32, PATTERN_BLOBS, 16, 1},
        {{17, 9, 33}, ESS_VOXEL_F64, PATTERN_SPONGE, 4, 1},
        {{1, 1, 1}, ESS_VOXEL_U8, PATTERN_NOISE, 1, 0},
        {{70, 20, 20}, ESS_VOXEL_U8, PATTERN_NOISE, 40, 0},
    };
    for (size_t c = 0; c < sizeof cases / sizeof cases[0]; c++) {
        void *buf = make_voxels(cases[c].dims, cases[c].type, cases[c].pat, 300 + c);
        if (cases[c].nans) add_nans(buf, cases[c].dims, cases[c].type, 301 + c);
        ess_volume vol;
        wrap_volume(buf, cases[c].dims, cases[c].type, &vol);
        ess_tf tf1, tf2;
        /* min == max for the 1x1x1 case: ess_tf_bake needs hi > lo */
        double hi = vol.value_max > vol.value_min ? vol.value_max : vol.value_min + 1.0;
        make_tf(vol.value_min, hi, 310 + c, 1, &tf1);
        make_tf(vol.value_min, hi, 320 + c, 0, &tf2);
        void *cg = open_ctx(gpu, &vol, &tf1, ESS_FILTER_SW), *cc = open_ctx(cpu, &vol, &tf1, ESS_FILTER_SW);
        ess_build_params bp = {.kind = ESS_STRUCT_GRID, .cell = cases[c].cell};
        ess_error err;
        for (int round = 0; round < 2; round++) {
            if (round == 1) {
                assert_int_equal(gpu->set_tf(cg, &tf2, &err), ESS_OK);
                assert_int_equal(cpu->set_tf(cc, &tf2, &err), ESS_OK);
            }
            ess_accel ag, ac;
            ess_phases ph = {0};
            assert_int_equal(gpu->build(cg, &bp, &ag, &ph, &err), ESS_OK);
            assert_int_equal(cpu->build(cc, &bp, &ac, NULL, &err), ESS_OK);
            /* The ranges are built once per volume and cell size. */
            assert_int_equal(has_phase(&ph, "ranges"), round == 0);
            assert_true(has_phase(&ph, "remap"));
            assert_int_equal(ag.kind, ESS_STRUCT_GRID);
            assert_int_equal(ag.grid.cell, ac.grid.cell);
            for (int a = 0; a < 3; a++) assert_int_equal(ag.grid.cells[a], ac.grid.cells[a]);
            assert_int_equal(ag.grid.count, ac.grid.count);
            assert_int_equal(ag.grid.visible_count, ac.grid.visible_count);
            assert_memory_equal(ag.grid.visible, ac.grid.visible, ac.grid.count);
            for (uint64_t i = 0; i < 2 * ac.grid.count; i++)
                assert_true(same_float(ag.grid.range[i], ac.grid.range[i]));

            /* Own accel: no upload; foreign (the CPU's): uploaded. */
            ph.count = 0;
            assert_int_equal(gpu->use_accel(cg, &ag, &ph, &err), ESS_OK);
            assert_false(has_phase(&ph, "upload"));
            uint64_t s_own, s_foreign;
            float *i_own = render_view(gpu, cg, &vol, 40, 30, 1, 8, 10.0, 0.7f, &s_own);
            ph.count = 0;
            assert_int_equal(gpu->use_accel(cg, &ac, &ph, &err), ESS_OK);
            assert_true(has_phase(&ph, "upload"));
            float *i_foreign = render_view(gpu, cg, &vol, 40, 30, 1, 8, 10.0, 0.7f, &s_foreign);
            assert_int_equal(s_own, s_foreign);
            assert_memory_equal(i_own, i_foreign, 40 * 30 * 4 * sizeof(float));
            free(i_own);
            free(i_foreign);
            assert_int_equal(gpu->use_accel(cg, NULL, NULL, &err), ESS_OK);
            ess_accel_free(&ag);
            ess_accel_free(&ac);
        }
        gpu->destroy(cg);
        cpu->destroy(cc);
        ess_tf_free(&tf1);
        ess_tf_free(&tf2);
        ess_volume_close(&vol);
        free(buf);
    }
}

/* ------------------------------------------------------------------------ */
/* Images: grid vs naive on the GPU, and GPU vs CPU, on generated volumes
 * and several views. */
static const struct { uint32_t frame, frames; double elev; } views[] = {
    {0, 4, 0.0}, {1, 4, 0.0}, {1, 8, 0.0}, {5, 17, 20.0}, {0, 1, 89.0}, {3, 7, -89.0},
};
#define NVIEWS (sizeof views / sizeof views[0])

typedef struct image_case {
    uint64_t dims[3];
    ess_voxel_type type;
    test_pattern pat;
    uint32_t cell;
    float step;
    double spacing[3];
} image_case;

static const image_case image_cases[] = {
    {{67, 45, 80}, ESS_VOXEL_U8, PATTERN_BLOBS, 8, 1.0f, {1, 1, 1}},
    {{54, 54, 54}, ESS_VOXEL_U8, PATTERN_SHELL, 4, 0.5f, {1, 1, 1}},
    {{27, 27, 27}, ESS_VOXEL_U8, PATTERN_SPONGE, 3, 0.7f, {1, 1, 1}},
    {{40, 30, 50}, ESS_VOXEL_U16, PATTERN_BLOBS, 8, 1.0f, {1.0, 1.5, 0.8}},
    {{33, 41, 20}, ESS_VOXEL_F32, PATTERN_SHELL, 5, 0.5f, {1, 1, 1}},
    {{30, 30, 30}, ESS_VOXEL_I16, PATTERN_NOISE, 6, 1.0f, {1, 1, 1}},
};
#define NCASES (sizeof image_cases / sizeof image_cases[0])

/* tf gets narrow spikes between integer values (the post-classification
 * case); smooth (optional) a TF of ramps only. */
static void open_case(const image_case *ic, size_t c, void **buf, ess_volume *vol, ess_tf *tf, ess_tf *smooth)
{
    *buf = make_voxels(ic->dims, ic->type, ic->pat, 700 + c);
    ess_error err;
    assert_int_equal(ess_volume_wrap(*buf, ic->dims, ic->type, ic->spacing, vol, &err), ESS_OK);
    make_tf(vol->value_min, vol->value_max, 800 + c, 1, tf);
    if (smooth) make_tf(vol->value_min, vol->value_max, 850 + c, 0, smooth);
}

static void test_grid_equals_naive_gpu(void **state)
{
    (void)state;
    const ess_backend_v1 *gpu = cuda_or_skip();
    const uint32_t W = 128, H = 96;
    for (int filter = 0; filter < 2; filter++) {
        /* Summed over the cases: on some (the int16 noise, the float shell
         * with its TF) every cell is visible and the grid skips nothing,
         * on the CPU too (the sample counts equal the OpenMP backend's). */
        uint64_t skipped = 0, total = 0;
        for (size_t c = 0; c < NCASES; c++) {
            void *buf;
            ess_volume vol;
            ess_tf tf;
            open_case(&image_cases[c], c, &buf, &vol, &tf, NULL);
            void *ctx = open_ctx(gpu, &vol, &tf, (ess_filter)filter);
            ess_build_params bp = {.kind = ESS_STRUCT_GRID, .cell = image_cases[c].cell};
            ess_accel grid;
            ess_error err;
            assert_int_equal(gpu->build(ctx, &bp, &grid, NULL, &err), ESS_OK);
            for (size_t v = 0; v < NVIEWS; v++) {
                uint64_t sn, sg, s_null;
                float step = image_cases[c].step;
                assert_int_equal(gpu->use_accel(ctx, NULL, NULL, &err), ESS_OK);
                float *naive = render_view(gpu, ctx, &vol, W, H, views[v].frame, views[v].frames, views[v].elev, step, &sn);
                assert_int_equal(gpu->use_accel(ctx, &grid, NULL, &err), ESS_OK);
                float *gimg = render_view(gpu, ctx, &vol, W, H, views[v].frame, views[v].frames, views[v].elev, step, &sg);
                img_diff d = diff_images(naive, gimg, (size_t)W * H);
                assert_true(d.identical >= 0.9999);
                assert_true(d.max_abs <= 1.0 / 255.0);
                assert_true(sg <= sn);
                skipped += sn - sg;
                total += sn;
                /* rgba == NULL: nothing copied, the same work done. */
                ess_camera cam;
                ess_camera_orbit(&cam, vol.dims, vol.spacing, W, H, views[v].frame, views[v].frames, views[v].elev);
                ess_render_params rp = {step, 2.0f};
                ess_frame_result fr;
                assert_int_equal(gpu->render(ctx, &cam, &rp, NULL, &fr, &err), ESS_OK);
                s_null = fr.samples;
                assert_int_equal(s_null, sg);
                assert_true(fr.ms >= 0.0);
                free(naive);
                free(gimg);
            }
            ess_accel_free(&grid);
            gpu->destroy(ctx);
            ess_tf_free(&tf);
            ess_volume_close(&vol);
            free(buf);
        }
        /* These volumes are mostly sparse: the grid must actually skip. */
        assert_true(skipped > total / 10);
    }
}

/* The software filter against the CPU on the spiky TF: the same
 * arithmetic (to the ulps of the opacity correction's pow, and bit for bit
 * at step 1, where no pow is taken). The hardware filter on a smooth TF:
 * 9-bit weights move a sample by up to 1/512 of a corner difference, which
 * decides hit or miss of a spike 0.2 wide, so spikes would measure the
 * filter's coarseness, not the backend. Samples: the same lattice and the
 * same DDA, so the same counts as the CPU for both filters. */
static void test_gpu_matches_cpu(void **state)
{
    (void)state;
    const ess_backend_v1 *gpu = cuda_or_skip(), *cpu = omp();
    const uint32_t W = 96, H = 80;
    for (size_t c = 0; c < NCASES; c++) {
        void *buf;
        ess_volume vol;
        ess_tf tf, smooth;
        open_case(&image_cases[c], c, &buf, &vol, &tf, &smooth);
        void *cs = open_ctx(cpu, &vol, &tf, ESS_FILTER_SW), *ch = open_ctx(cpu, &vol, &smooth, ESS_FILTER_SW);
        void *gs = open_ctx(gpu, &vol, &tf, ESS_FILTER_SW), *gh = open_ctx(gpu, &vol, &smooth, ESS_FILTER_HW);
        ess_build_params bp = {.kind = ESS_STRUCT_GRID, .cell = image_cases[c].cell};
        ess_accel grid_s, grid_h;
        ess_error err;
        assert_int_equal(cpu->build(cs, &bp, &grid_s, NULL, &err), ESS_OK);
        assert_int_equal(cpu->build(ch, &bp, &grid_h, NULL, &err), ESS_OK);
        for (int traversal = 0; traversal < 2; traversal++) {
            assert_int_equal(cpu->use_accel(cs, traversal ? &grid_s : NULL, NULL, &err), ESS_OK);
            assert_int_equal(gpu->use_accel(gs, traversal ? &grid_s : NULL, NULL, &err), ESS_OK);
            assert_int_equal(cpu->use_accel(ch, traversal ? &grid_h : NULL, NULL, &err), ESS_OK);
            assert_int_equal(gpu->use_accel(gh, traversal ? &grid_h : NULL, NULL, &err), ESS_OK);
            for (size_t v = 0; v < NVIEWS; v++) {
                uint64_t scs, sch, sgs, sgh;
                float step = image_cases[c].step;
                uint32_t fr = views[v].frame, frs = views[v].frames;
                double el = views[v].elev;
                float *ics = render_view(cpu, cs, &vol, W, H, fr, frs, el, step, &scs);
                float *igs = render_view(gpu, gs, &vol, W, H, fr, frs, el, step, &sgs);
                float *ich = render_view(cpu, ch, &vol, W, H, fr, frs, el, step, &sch);
                float *igh = render_view(gpu, gh, &vol, W, H, fr, frs, el, step, &sgh);
                img_diff ds = diff_images(ics, igs, (size_t)W * H), dh = diff_images(ich, igh, (size_t)W * H);
                if (sgs != scs || sgh != sch || ds.max_abs > 2.0 / 255.0 || ds.rmse > 1e-3 || dh.rmse > 5e-3 ||
                    (step == 1.0f && ds.max_abs != 0.0))
                    print_message("case %zu view %zu traversal %d: samples cpu %llu gpu %llu (hw: %llu %llu); "
                                  "sw max %g rmse %g identical %g; hw max %g rmse %g\n",
                                  c, v, traversal, (unsigned long long)scs, (unsigned long long)sgs,
                                  (unsigned long long)sch, (unsigned long long)sgh, ds.max_abs, ds.rmse,
                                  ds.identical, dh.max_abs, dh.rmse);
                assert_int_equal(sgs, scs);
                assert_int_equal(sgh, sch);
                assert_true(ds.max_abs <= 2.0 / 255.0);
                assert_true(ds.rmse <= 1e-3);
                if (step == 1.0f) assert_true(ds.max_abs == 0.0);
                assert_true(dh.rmse <= 5e-3);
                free(ics);
                free(igs);
                free(ich);
                free(igh);
            }
        }
        ess_accel_free(&grid_s);
        ess_accel_free(&grid_h);
        cpu->destroy(cs);
        cpu->destroy(ch);
        gpu->destroy(gs);
        gpu->destroy(gh);
        ess_tf_free(&tf);
        ess_tf_free(&smooth);
        ess_volume_close(&vol);
        free(buf);
    }
}

/* Early ray termination: the GPU stops where the CPU does (to the ulps of
 * pow) and takes fewer samples than without it. */
static void test_ert(void **state)
{
    (void)state;
    const ess_backend_v1 *gpu = cuda_or_skip(), *cpu = omp();
    const uint64_t dims[3] = {48, 40, 56};
    void *buf = make_voxels(dims, ESS_VOXEL_U8, PATTERN_BLOBS, 901);
    ess_volume vol;
    wrap_volume(buf, dims, ESS_VOXEL_U8, &vol);
    ess_tf tf;
    make_tf(0, 255, 902, 0, &tf);
    void *cg = open_ctx(gpu, &vol, &tf, ESS_FILTER_SW), *cc = open_ctx(cpu, &vol, &tf, ESS_FILTER_SW);
    ess_error err;
    assert_int_equal(gpu->use_accel(cg, NULL, NULL, &err), ESS_OK);
    assert_int_equal(cpu->use_accel(cc, NULL, NULL, &err), ESS_OK);
    const uint32_t W = 64, H = 64;
    ess_camera cam;
    ess_camera_orbit(&cam, vol.dims, vol.spacing, W, H, 2, 9, 15.0);
    float *a = malloc(W * H * 16), *b = malloc(W * H * 16);
    assert_non_null(a);
    assert_non_null(b);
    ess_render_params off = {0.5f, 2.0f}, on = {0.5f, 0.2f};
    ess_frame_result f_off, f_on, f_cpu;
    assert_int_equal(gpu->render(cg, &cam, &off, NULL, &f_off, &err), ESS_OK);
    assert_int_equal(gpu->render(cg, &cam, &on, a, &f_on, &err), ESS_OK);
    assert_int_equal(cpu->render(cc, &cam, &on, b, &f_cpu, &err), ESS_OK);
    assert_true(f_on.samples < f_off.samples);
    /* pow's ulps may move a termination by a sample on a few rays */
    double rel = fabs((double)f_on.samples - (double)f_cpu.samples) / (double)f_cpu.samples;
    assert_true(rel < 1e-3);
    img_diff d = diff_images(a, b, (size_t)W * H);
    assert_true(d.rmse <= 1e-3);
    free(a);
    free(b);
    gpu->destroy(cg);
    cpu->destroy(cc);
    ess_tf_free(&tf);
    ess_volume_close(&vol);
    free(buf);
}

/* ------------------------------------------------------------------------ */
/* A volume that cannot fit: ESS_E_NOMEM with the sizes, decided before the
 * data is read (the fake volume's data is 64 bytes), and the context stays
 * usable afterwards. */
static void test_too_large(void **state)
{
    (void)state;
    const ess_backend_v1 *gpu = cuda_or_skip();
    ess_backend_config cfg = {0, 0, ESS_FILTER_HW, 1};
    void *ctx = NULL;
    ess_error err;
    assert_int_equal(gpu->create(&cfg, &ctx, NULL, &err), ESS_OK);
    static uint8_t tiny[64];
    ess_volume fake;
    memset(&fake, 0, sizeof fake);
    snprintf(fake.path, sizeof fake.path, "fake_16000x16000x16000_uint8.raw");
    for (int a = 0; a < 3; a++) {
        fake.dims[a] = 16000;
        fake.spacing[a] = 1.0;
    }
    fake.voxels = fake.dims[0] * fake.dims[1] * fake.dims[2];
    fake.type = ESS_VOXEL_U8;
    fake.data = tiny;
    fake.value_max = 255.0;
    err.msg[0] = '\0';
    assert_int_equal(gpu->load_volume(ctx, &fake, NULL, &err), ESS_E_NOMEM);
    assert_non_null(strstr(err.msg, "GiB"));
    assert_non_null(strstr(err.msg, "16000x16000x16000"));
    /* also as float64 (converted: the check is on float32 bytes) */
    fake.type = ESS_VOXEL_F64;
    assert_int_equal(gpu->load_volume(ctx, &fake, NULL, &err), ESS_E_NOMEM);

    /* still usable */
    const uint64_t dims[3] = {20, 20, 20};
    void *buf = make_voxels(dims, ESS_VOXEL_U8, PATTERN_BLOBS, 5);
    ess_volume vol;
    wrap_volume(buf, dims, ESS_VOXEL_U8, &vol);
    ess_tf tf;
    make_tf(0, 255, 6, 0, &tf);
    ess_phases ph = {0};
    assert_int_equal(gpu->load_volume(ctx, &vol, &ph, &err), ESS_OK);
    assert_true(has_phase(&ph, "upload"));
    assert_int_equal(gpu->set_tf(ctx, &tf, &err), ESS_OK);
    assert_int_equal(gpu->use_accel(ctx, NULL, NULL, &err), ESS_OK);
    uint64_t s;
    float *img = render_view(gpu, ctx, &vol, 16, 16, 0, 1, 0.0, 1.0f, &s);
    assert_true(s > 0);
    free(img);
    gpu->destroy(ctx);
    ess_tf_free(&tf);
    ess_volume_close(&vol);
    free(buf);
}

/* A build-only context (will_render = 0) classifies and builds like a full
 * one, and refuses to render. */
static void test_build_only(void **state)
{
    (void)state;
    const ess_backend_v1 *gpu = cuda_or_skip();
    const uint64_t dims[3] = {37, 29, 41};
    void *buf = make_voxels(dims, ESS_VOXEL_U16, PATTERN_BLOBS, 51);
    ess_volume vol;
    wrap_volume(buf, dims, ESS_VOXEL_U16, &vol);
    ess_tf tf;
    make_tf(vol.value_min, vol.value_max, 52, 1, &tf);
    void *full = open_ctx(gpu, &vol, &tf, ESS_FILTER_SW);
    ess_backend_config cfg = {0, 0, ESS_FILTER_SW, 0};
    void *bo = NULL;
    ess_error err;
    assert_int_equal(gpu->create(&cfg, &bo, NULL, &err), ESS_OK);
    assert_int_equal(gpu->load_volume(bo, &vol, NULL, &err), ESS_OK);
    assert_int_equal(gpu->set_tf(bo, &tf, &err), ESS_OK);
    ess_classify_result a, b;
    assert_int_equal(gpu->classify(full, NULL, &a, NULL, &err), ESS_OK);
    assert_int_equal(gpu->classify(bo, NULL, &b, NULL, &err), ESS_OK);
    assert_int_equal(a.occupied_voxels, b.occupied_voxels);
    ess_build_params bp = {.kind = ESS_STRUCT_GRID, .cell = 8};
    ess_accel ga, gb;
    assert_int_equal(gpu->build(full, &bp, &ga, NULL, &err), ESS_OK);
    assert_int_equal(gpu->build(bo, &bp, &gb, NULL, &err), ESS_OK);
    assert_memory_equal(ga.grid.visible, gb.grid.visible, ga.grid.count);
    ess_camera cam;
    ess_camera_orbit(&cam, vol.dims, vol.spacing, 8, 8, 0, 1, 0.0);
    ess_render_params rp = {1.0f, 2.0f};
    ess_frame_result fr;
    assert_int_equal(gpu->use_accel(bo, NULL, NULL, &err), ESS_OK);
    assert_int_not_equal(gpu->render(bo, &cam, &rp, NULL, &fr, &err), ESS_OK);
    /* a k-d tree with parameters the CUDA builders refuse (bins 0) is an
     * error, not a crash */
    ess_build_params kd = {.kind = ESS_STRUCT_KD, .cell = 8};
    ess_accel gk;
    assert_int_not_equal(gpu->build(full, &kd, &gk, NULL, &err), ESS_OK);
    ess_accel_free(&ga);
    ess_accel_free(&gb);
    gpu->destroy(full);
    gpu->destroy(bo);
    ess_tf_free(&tf);
    ess_volume_close(&vol);
    free(buf);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_no_device),
        cmocka_unit_test(test_device_out_of_range),
        cmocka_unit_test(test_bad_knob),
        cmocka_unit_test(test_classify_matches),
        cmocka_unit_test(test_grid_matches),
        cmocka_unit_test(test_grid_equals_naive_gpu),
        cmocka_unit_test(test_gpu_matches_cpu),
        cmocka_unit_test(test_ert),
        cmocka_unit_test(test_too_large),
        cmocka_unit_test(test_build_only),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
