/* The naive OpenMP renderer against an independent double-precision marcher
 * (same camera, lattice and baked table, everything else recomputed in
 * double), plus rays that are axis-parallel, graze faces or miss. */
#include "render_check.h"

#include "essbench/camera.h"

static double ref_voxel(const ess_volume *v, int64_t x, int64_t y, int64_t z)
{
    const int64_t X = (int64_t)v->dims[0], Y = (int64_t)v->dims[1], Z = (int64_t)v->dims[2];
    x = x < 0 ? 0 : (x >= X ? X - 1 : x);
    y = y < 0 ? 0 : (y >= Y ? Y - 1 : y);
    z = z < 0 ? 0 : (z >= Z ? Z - 1 : z);
    return ess_volume_voxel_f(v, (uint64_t)(x + X * (y + Y * z)));
}

static double ref_sample(const ess_volume *v, const double p[3])
{
    double f[3];
    int64_t i[3];
    for (int a = 0; a < 3; a++) {
        double x = p[a] - 0.5, fl = floor(x);
        i[a] = (int64_t)fl;
        f[a] = x - fl;
    }
    double s = 0.0;
    for (int c = 0; c < 8; c++) {
        double w = 1.0;
        for (int a = 0; a < 3; a++) w *= (c >> a) & 1 ? f[a] : 1.0 - f[a];
        s += w * ref_voxel(v, i[0] + (c & 1), i[1] + ((c >> 1) & 1), i[2] + ((c >> 2) & 1));
    }
    return s;
}

/* One pixel in double: the camera of camera.h recomputed from its fields. */
static void ref_pixel(const ess_volume *v, const ess_tf *tf, const ess_camera *cam, uint32_t px, uint32_t py,
                      double dt, double out[4])
{
    double u = (px + 0.5) / cam->width - 0.5, w = 0.5 - (py + 0.5) / cam->height;
    double o[3], d[3], t0 = -1e300, t1 = 1e300;
    for (int a = 0; a < 3; a++) {
        o[a] = ((double)cam->eye[a] + u * cam->right[a] + w * cam->up[a]) * cam->inv_scale[a];
        d[a] = (double)cam->dir[a] * cam->inv_scale[a];
    }
    memset(out, 0, 4 * sizeof(double));
    for (int a = 0; a < 3; a++) {
        if (d[a] == 0.0) {
            if (o[a] < 0.0 || o[a] > cam->dims[a]) return;
            continue;
        }
        double ta = (0.0 - o[a]) / d[a], tb = (cam->dims[a] - o[a]) / d[a];
        if (ta > tb) { double s = ta; ta = tb; tb = s; }
        t0 = fmax(t0, ta);
        t1 = fmin(t1, tb);
    }
    if (!(t1 > t0)) return;
    const double scale = (tf->entries - 1) / (tf->hi - tf->lo);
    for (int64_t k = 0;; k++) {
        double t = t0 + (k + 0.5) * dt;
        if (t >= t1) break;
        double p[3] = {o[0] + d[0] * t, o[1] + d[1] * t, o[2] + d[2] * t};
        double pos = (ref_sample(v, p) - tf->lo) * scale;
        pos = fmin(fmax(pos, 0.0), tf->entries - 1.0);
        uint32_t i = (uint32_t)pos;
        if (i > tf->entries - 2) i = tf->entries - 2;
        double f = pos - i, c[4];
        for (int ch = 0; ch < 4; ch++) c[ch] = (1 - f) * tf->rgba[4 * i + ch] + f * tf->rgba[4 * i + 4 + ch];
        if (c[3] <= 0.0) continue;
        double a = 1.0 - pow(1.0 - c[3], dt), wgt = (1.0 - out[3]) * a;
        for (int ch = 0; ch < 3; ch++) out[ch] += wgt * c[ch];
        out[3] += wgt;
    }
}

static void compare_to_reference(test_pattern pat, const uint64_t dims[3], uint32_t frame, uint32_t frames,
                                 double elev, float step, uint64_t seed)
{
    /* A smooth TF: the float and double marchers may differ by rounding in
     * the sample position, which a smooth TF keeps far below 1e-4. */
    const ess_tf_point pts[4] = {{0, {0, 0, 0, 0}}, {40, {0.2f, 0.4f, 1, 0}}, {160, {1, 0.6f, 0.2f, 0.08f}},
                                 {255, {1, 1, 1, 0.15f}}};
    scene s;
    scene_points(&s, load_backend("omp"), make_voxels(dims, ESS_VOXEL_F32, pat, seed), dims, ESS_VOXEL_F32, pts, 4);
    const uint32_t W = 48, H = 40;
    const check_view v = {frame, frames, W, H, elev};
    float *img = render_with(&s, NULL, &v, step).img;
    ess_camera cam;
    ess_camera_orbit(&cam, s.vol.dims, s.vol.spacing, W, H, frame, frames, elev);
    double worst = 0.0, lit = 0.0;
    for (uint32_t y = 0; y < H; y++)
        for (uint32_t x = 0; x < W; x++) {
            double ref[4];
            ref_pixel(&s.vol, &s.tf, &cam, x, y, step, ref);
            lit += ref[3];
            for (int c = 0; c < 4; c++) worst = fmax(worst, fabs(ref[c] - img[4 * ((size_t)y * W + x) + c]));
        }
    assert_true(lit > 1.0); /* the view shows something */
    assert_true(worst <= 1e-4);
    free(img);
    scene_close(&s);
}

static void test_naive_vs_double(void **state)
{
    (void)state;
    const uint64_t d1[3] = {32, 24, 40}, d2[3] = {27, 27, 27};
    compare_to_reference(PATTERN_BLOBS, d1, 0, 4, 0.0, 0.5f, 1);
    compare_to_reference(PATTERN_BLOBS, d1, 1, 8, 30.0, 0.5f, 2);
    compare_to_reference(PATTERN_SHELL, d2, 1, 4, 0.0, 1.0f, 3);
    compare_to_reference(PATTERN_SHELL, d2, 3, 7, -89.0, 0.25f, 4);
    compare_to_reference(PATTERN_BLOBS, d2, 0, 1, 89.0, 0.7f, 5);
}

/* Rays exactly on the box faces (dims 16x8x16, a 2x2 image: pixel centres at
 * y = 0 and y = 8) and on voxel boundaries must be hit, sampled and finite. */
static void test_grazing_rays(void **state)
{
    (void)state;
    const uint64_t dims[3] = {16, 8, 16};
    float *buf = malloc(16 * 8 * 16 * sizeof(float));
    for (int i = 0; i < 16 * 8 * 16; i++) buf[i] = 100.0f;
    const ess_tf_point pts[2] = {{0, {1, 1, 1, 0.1f}}, {255, {1, 1, 1, 0.1f}}};
    scene s;
    scene_points(&s, load_backend("omp"), buf, dims, ESS_VOXEL_F32, pts, 2);
    ess_camera cam;
    ess_camera_orbit(&cam, dims, s.vol.spacing, 2, 2, 0, 4, 0.0);
    ess_ray r = ess_camera_ray(&cam, 0, 0);
    assert_true(r.d[0] == 0.0f && r.d[1] == 0.0f); /* axis-parallel */
    assert_true(r.o[1] == 8.0f);                   /* on the top face */
    const shot sh = render_with(&s, NULL, &(check_view){0, 4, 2, 2, 0.0}, 0.5f);
    /* four rays, each through 16 voxels at step 0.5: 32 samples each */
    assert_int_equal(sh.samples, 4 * 32);
    double expect = 1.0 - pow(1.0 - 0.1, 16.0); /* 32 half steps of alpha 0.1 per voxel */
    for (int p = 0; p < 4; p++) assert_float_equal(sh.img[4 * p + 3], expect, 1e-5);
    free(sh.img);
    /* A ray grazing a corner edge at 45 degrees, and views that miss. */
    float *img = render_view(s.be, s.ctx, &s.vol, 3, 5, 1, 8, 0.0, 0.5f, NULL);
    for (int p = 0; p < 15 * 4; p++) assert_false(isnan(img[p]));
    free(img);
    scene_close(&s);
}

/* Early ray termination stops at the threshold and takes fewer samples. */
static void test_ert(void **state)
{
    (void)state;
    const uint64_t dims[3] = {20, 20, 20};
    const ess_tf_point pts[2] = {{0, {1, 1, 1, 0.5f}}, {255, {1, 1, 1, 0.9f}}};
    scene s;
    scene_points(&s, load_backend("omp"), make_voxels(dims, ESS_VOXEL_U8, PATTERN_BLOBS, 9), dims, ESS_VOXEL_U8, pts, 2);
    ess_error err;
    assert_int_equal(s.be->use_accel(s.ctx, NULL, NULL, &err), ESS_OK);
    ess_camera cam;
    ess_camera_orbit(&cam, dims, s.vol.spacing, 16, 16, 0, 1, 0.0);
    float img[16 * 16 * 4];
    ess_render_params off = {0.5f, 2.0f}, on = {0.5f, 0.9f};
    ess_frame_result a, b;
    assert_int_equal(s.be->render(s.ctx, &cam, &off, img, &a, &err), ESS_OK);
    assert_int_equal(s.be->render(s.ctx, &cam, &on, img, &b, &err), ESS_OK);
    assert_true(b.samples < a.samples);
    for (int p = 0; p < 256; p++) {
        assert_true(img[4 * p + 3] >= 0.9f);
        assert_true(img[4 * p + 3] < 0.9f + 0.5f); /* one sample past the threshold at most */
    }
    scene_close(&s);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_naive_vs_double),
        cmocka_unit_test(test_grazing_rays),
        cmocka_unit_test(test_ert),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
