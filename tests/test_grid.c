/* The macro-cell grid: ranges and flags against brute force, and grid
 * images against naive images (the skipped samples were transparent). */
#include "support.h"

#include "essbench/classify.h"

static void check_flags(const ess_volume *vol, const ess_tf *tf, const ess_grid *g)
{
    const int64_t X = (int64_t)vol->dims[0], Y = (int64_t)vol->dims[1], Z = (int64_t)vol->dims[2];
    const int64_t C = g->cell;
    uint64_t visible = 0;
    ess_tf_lut lut = ess_tf_lut_of(tf);
    for (int64_t cz = 0; cz < g->cells[2]; cz++)
        for (int64_t cy = 0; cy < g->cells[1]; cy++)
            for (int64_t cx = 0; cx < g->cells[0]; cx++) {
                float mn = NAN, mx = NAN;
                for (int64_t z = cz * C - 1; z <= (cz + 1) * C; z++)
                    for (int64_t y = cy * C - 1; y <= (cy + 1) * C; y++)
                        for (int64_t x = cx * C - 1; x <= (cx + 1) * C; x++) {
                            if (x < 0 || y < 0 || z < 0 || x >= X || y >= Y || z >= Z) continue;
                            float v = ess_volume_voxel_f(vol, (uint64_t)(x + X * (y + Y * z)));
                            if (v != v) continue;
                            mn = mn != mn || v < mn ? v : mn;
                            mx = mx != mx || v > mx ? v : mx;
                        }
                uint64_t i = (uint64_t)(cx + g->cells[0] * (cy + g->cells[1] * cz));
                if (mn == mn) {
                    assert_true(g->range[2 * i] == mn);
                    assert_true(g->range[2 * i + 1] == mx);
                } else {
                    assert_true(isnan(g->range[2 * i]));
                }
                /* flag: alpha > 0 at any table entry the range's positions span */
                int want = 0;
                if (mn == mn) {
                    float pa = ess_tf_pos(&lut, mn), pb = ess_tf_pos(&lut, mx);
                    for (uint32_t e = 0; e < tf->entries; e++)
                        if ((float)e + 1.0f > pa && (float)e - 1.0f < pb && tf->rgba[4 * e + 3] > 0.0f &&
                            ((float)e >= pa || (float)e + 1.0f > pa) && ((float)e <= pb || (float)e - 1.0f < pb)) {
                            /* entry e influences [e-1, e+1]; it is visible on [pa,pb] iff the
                             * interval meets (e-1, e+1) */
                            want = 1;
                            break;
                        }
                }
                assert_int_equal(g->visible[i], want);
                visible += (uint64_t)want;
            }
    assert_int_equal(g->visible_count, visible);
}

static void test_flags_brute_force(void **state)
{
    (void)state;
    const ess_backend_v1 *be = load_backend("omp");
    assert_non_null(be);
    const uint64_t sizes[][3] = {{1, 1, 1}, {17, 9, 33}, {40, 40, 8}};
    const uint32_t cells[] = {1, 4, 16, 5};
    for (size_t s = 0; s < 3; s++)
        for (size_t c = 0; c < 4; c++) {
            void *buf = make_voxels(sizes[s], ESS_VOXEL_F32, (test_pattern)((s + c) % 4), 40 + s * 7 + c);
            ess_volume vol;
            wrap_volume(buf, sizes[s], ESS_VOXEL_F32, &vol);
            ess_tf tf;
            make_tf(0, 255, 77 + c, 1, &tf);
            void *ctx = open_ctx(be, &vol, &tf, ESS_FILTER_SW);
            ess_build_params bp = {.kind = ESS_STRUCT_GRID, .cell = cells[c]};
            ess_accel acc;
            ess_phases ph = {0};
            ess_error err;
            assert_int_equal(be->build(ctx, &bp, &acc, &ph, &err), ESS_OK);
            assert_int_equal(acc.grid.cells[0], (sizes[s][0] + cells[c] - 1) / cells[c]);
            check_flags(&vol, &tf, &acc.grid);
            ess_accel_free(&acc);
            be->destroy(ctx);
            ess_tf_free(&tf);
            ess_volume_close(&vol);
            free(buf);
        }
}

/* Grid against naive on three volumes and six views each. */
static void test_grid_equals_naive(void **state)
{
    (void)state;
    const ess_backend_v1 *be = load_backend("omp");
    const struct { uint64_t dims[3]; test_pattern pat; ess_voxel_type type; uint32_t cell; } cases[] = {
        {{48, 40, 56}, PATTERN_BLOBS, ESS_VOXEL_U8, 16},
        {{27, 27, 27}, PATTERN_SPONGE, ESS_VOXEL_U8, 4},
        {{50, 50, 50}, PATTERN_SHELL, ESS_VOXEL_F32, 8},
        {{33, 20, 41}, PATTERN_NOISE, ESS_VOXEL_U16, 3},
    };
    /* axis-parallel, 90 degrees, 45 degrees, an odd angle, elevations +-89 */
    const struct { uint32_t frame, frames; double elev; } views[] = {
        {0, 4, 0.0}, {1, 4, 0.0}, {1, 8, 0.0}, {5, 17, 20.0}, {0, 1, 89.0}, {3, 7, -89.0},
    };
    for (size_t c = 0; c < sizeof cases / sizeof cases[0]; c++) {
        void *buf = make_voxels(cases[c].dims, cases[c].type, cases[c].pat, 500 + c);
        ess_volume vol;
        wrap_volume(buf, cases[c].dims, cases[c].type, &vol);
        ess_tf tf;
        make_tf(vol.value_min, vol.value_max, 600 + c, 1, &tf);
        void *ctx = open_ctx(be, &vol, &tf, ESS_FILTER_SW);
        ess_build_params bp = {.kind = ESS_STRUCT_GRID, .cell = cases[c].cell};
        ess_accel grid;
        ess_error err;
        assert_int_equal(be->build(ctx, &bp, &grid, NULL, &err), ESS_OK);
        for (size_t v = 0; v < sizeof views / sizeof views[0]; v++) {
            char what[64];
            snprintf(what, sizeof what, "grid case %zu view %zu", c, v);
            expect_matches_naive(be, ctx, &vol, &grid, 64, 48, views[v].frame, views[v].frames, views[v].elev, what);
        }
        ess_accel_free(&grid);
        be->destroy(ctx);
        ess_tf_free(&tf);
        ess_volume_close(&vol);
        free(buf);
    }
}

/* On a sparse volume the grid must actually skip: far fewer samples. */
static void test_grid_skips(void **state)
{
    (void)state;
    const ess_backend_v1 *be = load_backend("omp");
    const uint64_t dims[3] = {64, 64, 64};
    uint8_t *buf = calloc(64 * 64 * 64, 1);
    for (int z = 28; z < 36; z++)
        for (int y = 28; y < 36; y++)
            for (int x = 28; x < 36; x++) buf[x + 64 * (y + 64 * z)] = 200;
    ess_volume vol;
    wrap_volume(buf, dims, ESS_VOXEL_U8, &vol);
    ess_tf_point pts[3] = {{0, {0, 0, 0, 0}}, {100, {1, 1, 1, 0}}, {255, {1, 1, 1, 0.5f}}};
    ess_tf tf;
    ess_error err;
    assert_int_equal(ess_tf_bake(pts, 3, &tf, &err), ESS_OK);
    void *ctx = open_ctx(be, &vol, &tf, ESS_FILTER_SW);
    ess_build_params bp = {.kind = ESS_STRUCT_GRID, .cell = 8};
    ess_accel grid;
    assert_int_equal(be->build(ctx, &bp, &grid, NULL, &err), ESS_OK);
    /* voxels 28..35 plus halo 27..36 touch cells 3 and 4 of 8 on each axis */
    assert_int_equal(grid.grid.visible_count, 8);
    uint64_t sn, sg;
    assert_int_equal(be->use_accel(ctx, NULL, NULL, &err), ESS_OK);
    float *a = render_view(be, ctx, &vol, 32, 32, 1, 8, 10.0, 0.5f, &sn);
    assert_int_equal(be->use_accel(ctx, &grid, NULL, &err), ESS_OK);
    float *b = render_view(be, ctx, &vol, 32, 32, 1, 8, 10.0, 0.5f, &sg);
    assert_true(sg * 5 < sn);
    img_diff d = diff_images(a, b, 32 * 32);
    assert_true(d.identical == 1.0);
    free(a);
    free(b);
    ess_accel_free(&grid);
    be->destroy(ctx);
    ess_tf_free(&tf);
    ess_volume_close(&vol);
    free(buf);
}

/* One visible voxel at the last index of a cell: samples in the next cell
 * interpolate it, so that cell must be kept (the halo rule). */
static void test_halo_matters(void **state)
{
    (void)state;
    const ess_backend_v1 *be = load_backend("omp");
    const uint64_t dims[3] = {16, 16, 16};
    uint8_t *buf = calloc(16 * 16 * 16, 1);
    buf[7 + 16 * (7 + 16 * 7)] = 255;
    ess_volume vol;
    wrap_volume(buf, dims, ESS_VOXEL_U8, &vol);
    ess_tf_point pts[3] = {{0, {1, 1, 1, 0}}, {50, {1, 1, 1, 0}}, {255, {1, 1, 1, 1}}};
    ess_tf tf;
    ess_error err;
    assert_int_equal(ess_tf_bake(pts, 3, &tf, &err), ESS_OK);
    void *ctx = open_ctx(be, &vol, &tf, ESS_FILTER_SW);
    ess_build_params bp = {.kind = ESS_STRUCT_GRID, .cell = 4};
    ess_accel grid;
    assert_int_equal(be->build(ctx, &bp, &grid, NULL, &err), ESS_OK);
    assert_int_equal(grid.grid.visible_count, 8); /* cell 1 and its neighbour 2 on each axis */
    const uint32_t views[][2] = {{0, 4}, {1, 4}, {1, 8}, {3, 11}};
    for (int v = 0; v < 4; v++) {
        assert_int_equal(be->use_accel(ctx, NULL, NULL, &err), ESS_OK);
        float *a = render_view(be, ctx, &vol, 32, 32, views[v][0], views[v][1], 0.0, 0.25f, NULL);
        assert_int_equal(be->use_accel(ctx, &grid, NULL, &err), ESS_OK);
        float *b = render_view(be, ctx, &vol, 32, 32, views[v][0], views[v][1], 0.0, 0.25f, NULL);
        img_diff d = diff_images(a, b, 32 * 32);
        assert_true(d.identical == 1.0);
        free(a);
        free(b);
    }
    ess_accel_free(&grid);
    be->destroy(ctx);
    ess_tf_free(&tf);
    ess_volume_close(&vol);
    free(buf);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_flags_brute_force),
        cmocka_unit_test(test_grid_equals_naive),
        cmocka_unit_test(test_grid_skips),
        cmocka_unit_test(test_halo_matters),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
