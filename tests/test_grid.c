/* The macro-cell grid: ranges and flags against brute force, and grid
 * images against naive images (the skipped samples were transparent). */
#include "render_check.h"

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
    /* float32 and float64; nonfinite 0: the NaN-free path; 1: NaN and +-Inf
     * sprinkled in (every voxel of the 1^3 volume NaN), the NaN-ignoring one */
    for (int f64 = 0; f64 < 2; f64++)
    for (int nonfinite = 0; nonfinite < 2; nonfinite++)
    for (size_t s = 0; s < 3; s++)
        for (size_t c = 0; c < 4; c++) {
            scene sc;
            const ess_voxel_type type = f64 ? ESS_VOXEL_F64 : ESS_VOXEL_F32;
            void *v = make_voxels(sizes[s], type, (test_pattern)((s + c) % 4), 40 + s * 7 + c);
            const uint64_t n = sizes[s][0] * sizes[s][1] * sizes[s][2];
            uint64_t seed = 90 + s * 4 + c;
            for (uint64_t i = 0; nonfinite && i < n; i++) {
                double u = n == 1 ? 0.0 : rng_uniform(&seed);
                double x = u < 0.15 ? NAN : u < 0.17 ? INFINITY : u < 0.19 ? -INFINITY : 0.0;
                if (x == 0.0) continue;
                if (f64) ((double *)v)[i] = x;
                else ((float *)v)[i] = (float)x;
            }
            scene_wrap(&sc, v, sizes[s], type);
            assert_int_equal(sc.vol.nonfinite > 0, nonfinite);
            make_tf(0, 255, 77 + c, 1, &sc.tf);
            scene_start(&sc, be);
            ess_build_params bp = {.kind = ESS_STRUCT_GRID, .cell = cells[c]};
            ess_accel acc;
            ess_phases ph = {0};
            ess_error err;
            assert_int_equal(be->build(sc.ctx, &bp, &acc, &ph, &err), ESS_OK);
            assert_int_equal(acc.grid.cells[0], (sizes[s][0] + cells[c] - 1) / cells[c]);
            check_flags(&sc.vol, &sc.tf, &acc.grid);
            ess_accel_free(&acc);
            scene_close(&sc);
        }
}

static void build_grid(const scene *s, uint32_t cell, ess_accel *grid)
{
    ess_build_params bp = {.kind = ESS_STRUCT_GRID, .cell = cell};
    ess_error err;
    assert_int_equal(s->be->build(s->ctx, &bp, grid, NULL, &err), ESS_OK);
}

/* Grid against naive on four volumes and the six 64x48 views of
 * check_views each (axis-parallel, 90 and 45 degrees, an odd angle,
 * elevations +-89). */
static void test_grid_equals_naive(void **state)
{
    (void)state;
    const struct { uint64_t dims[3]; test_pattern pat; ess_voxel_type type; uint32_t cell; } cases[] = {
        {{48, 40, 56}, PATTERN_BLOBS, ESS_VOXEL_U8, 16},
        {{27, 27, 27}, PATTERN_SPONGE, ESS_VOXEL_U8, 4},
        {{50, 50, 50}, PATTERN_SHELL, ESS_VOXEL_F32, 8},
        {{33, 20, 41}, PATTERN_NOISE, ESS_VOXEL_U16, 3},
    };
    for (size_t c = 0; c < sizeof cases / sizeof cases[0]; c++) {
        scene s;
        scene_random(&s, load_backend("omp"), cases[c].dims, cases[c].type, cases[c].pat, 500 + c, 600 + c);
        ess_accel grid;
        build_grid(&s, cases[c].cell, &grid);
        char label[64];
        snprintf(label, sizeof label, "grid case %zu", c);
        expect_views_match_naive(s.be, s.ctx, &s.vol, &grid, 6, label);
        ess_accel_free(&grid);
        scene_close(&s);
    }
}

/* On a sparse volume the grid must actually skip: far fewer samples. */
static void test_grid_skips(void **state)
{
    (void)state;
    const uint64_t dims[3] = {64, 64, 64};
    uint8_t *buf = calloc(64 * 64 * 64, 1);
    fill_box(buf, dims, (const int[3]){28, 28, 28}, (const int[3]){36, 36, 36}, 200);
    const ess_tf_point pts[3] = {{0, {0, 0, 0, 0}}, {100, {1, 1, 1, 0}}, {255, {1, 1, 1, 0.5f}}};
    scene s;
    scene_points(&s, load_backend("omp"), buf, dims, ESS_VOXEL_U8, pts, 3);
    ess_accel grid;
    build_grid(&s, 8, &grid);
    /* voxels 28..35 plus halo 27..36 touch cells 3 and 4 of 8 on each axis */
    assert_int_equal(grid.grid.visible_count, 8);
    const check_view v = {1, 8, 32, 32, 10.0};
    const naive_cmp r = against_naive(&s, &grid, &v, 0.5f);
    assert_true(r.samples * 5 < r.naive);
    assert_true(r.d.identical == 1.0);
    ess_accel_free(&grid);
    scene_close(&s);
}

/* One visible voxel at the last index of a cell: samples in the next cell
 * interpolate it, so that cell must be kept (the halo rule). */
static void test_halo_matters(void **state)
{
    (void)state;
    const uint64_t dims[3] = {16, 16, 16};
    uint8_t *buf = calloc(16 * 16 * 16, 1);
    buf[7 + 16 * (7 + 16 * 7)] = 255;
    const ess_tf_point pts[3] = {{0, {1, 1, 1, 0}}, {50, {1, 1, 1, 0}}, {255, {1, 1, 1, 1}}};
    scene s;
    scene_points(&s, load_backend("omp"), buf, dims, ESS_VOXEL_U8, pts, 3);
    ess_accel grid;
    build_grid(&s, 4, &grid);
    assert_int_equal(grid.grid.visible_count, 8); /* cell 1 and its neighbour 2 on each axis */
    const check_view views[] = {{0, 4, 32, 32, 0.0}, {1, 4, 32, 32, 0.0}, {1, 8, 32, 32, 0.0}, {3, 11, 32, 32, 0.0}};
    for (int v = 0; v < 4; v++) assert_true(against_naive(&s, &grid, &views[v], 0.25f).d.identical == 1.0);
    ess_accel_free(&grid);
    scene_close(&s);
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
