/* Shared helpers of the unit tests: seeded random volumes and TFs, the
 * OpenMP plugin, one-call rendering, and image comparison. Header-only so
 * each test binary stays self-contained. */
#ifndef ESS_TEST_SUPPORT_H
#define ESS_TEST_SUPPORT_H

#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <cmocka.h>

#include "essbench/backend.h"
#include "essbench/classify.h"
#include "essbench/plugin.h"
#include "essbench/tf.h"
#include "essbench/volume.h"

/* ---- the brute-force occupancy -------------------------------------------- */

/* alpha > 0 somewhere on [mn, mx] (alpha is piecewise linear: the ends and
 * the entries strictly between them), in double. */
static inline int ref_visible(const ess_tf *tf, float mn, float mx)
{
    ess_tf_lut lut = ess_tf_lut_of(tf);
    double pa = ess_tf_pos(&lut, mn), pb = ess_tf_pos(&lut, mx);
    const float *e = tf->rgba;
    const double ends[2] = {pa, pb};
    for (int k = 0; k < 2; k++) {
        uint32_t i = (uint32_t)ends[k];
        if (i > tf->entries - 2) i = tf->entries - 2;
        double f = ends[k] - i;
        if ((1.0 - f) * e[4 * i + 3] + f * e[4 * i + 7] > 0.0) return 1;
    }
    for (uint32_t i = (uint32_t)pa + 1; (double)i < pb; i++)
        if (e[4 * i + 3] > 0.0f) return 1;
    return 0;
}

/* One byte per voxel (x fastest): its region is occupied (NaN ignored, a
 * neighbourhood of only NaN empty), by a triple loop over each voxel's
 * clamped 3x3x3 neighbourhood and ref_visible: independent of the
 * production rule (classify.h). count (may be NULL): the occupied voxels. */
static inline uint8_t *ref_occupancy(const ess_volume *vol, const ess_tf *tf, uint64_t *count)
{
    const int64_t X = (int64_t)vol->dims[0], Y = (int64_t)vol->dims[1], Z = (int64_t)vol->dims[2];
    uint8_t *occ = calloc((size_t)(X * Y * Z), 1);
    assert_non_null(occ);
    uint64_t n = 0;
    for (int64_t z = 0; z < Z; z++)
        for (int64_t y = 0; y < Y; y++)
            for (int64_t x = 0; x < X; x++) {
                float mn = NAN, mx = NAN;
                for (int dz = -1; dz <= 1; dz++)
                    for (int dy = -1; dy <= 1; dy++)
                        for (int dx = -1; dx <= 1; dx++) {
                            int64_t a = x + dx, b = y + dy, c = z + dz;
                            a = a < 0 ? 0 : (a >= X ? X - 1 : a);
                            b = b < 0 ? 0 : (b >= Y ? Y - 1 : b);
                            c = c < 0 ? 0 : (c >= Z ? Z - 1 : c);
                            float v = ess_volume_voxel_f(vol, (uint64_t)(a + X * (b + Y * c)));
                            if (v != v) continue;
                            mn = mn != mn || v < mn ? v : mn;
                            mx = mx != mx || v > mx ? v : mx;
                        }
                occ[x + X * (y + Y * z)] = (uint8_t)(mn == mn && ref_visible(tf, mn, mx));
                n += occ[x + X * (y + Y * z)];
            }
    if (count) *count = n;
    return occ;
}

/* Brick flags of edge B from a voxel mask occ (one byte per voxel, x
 * fastest): one byte per brick, x fastest, bricks clipped at the volume's
 * far faces, set iff the brick holds a set voxel. nb gets the brick counts;
 * count (may be NULL) the set flags. */
static inline uint8_t *ref_brick_flags(const ess_volume *vol, const uint8_t *occ, int64_t B, int64_t nb[3],
                                       uint64_t *count)
{
    const int64_t X = (int64_t)vol->dims[0], Y = (int64_t)vol->dims[1], Z = (int64_t)vol->dims[2];
    nb[0] = (X + B - 1) / B;
    nb[1] = (Y + B - 1) / B;
    nb[2] = (Z + B - 1) / B;
    uint8_t *f = calloc((size_t)(nb[0] * nb[1] * nb[2]), 1);
    assert_non_null(f);
    uint64_t n = 0;
    for (int64_t z = 0; z < Z; z++)
        for (int64_t y = 0; y < Y; y++)
            for (int64_t x = 0; x < X; x++) {
                if (!occ[x + X * (y + Y * z)]) continue;
                uint8_t *q = &f[x / B + nb[0] * (y / B + nb[1] * (z / B))];
                n += *q == 0;
                *q = 1;
            }
    if (count) *count = n;
    return f;
}

/* splitmix64: small, seedable, the same everywhere. */
static inline uint64_t rng_next(uint64_t *s)
{
    uint64_t z = (*s += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
}
static inline double rng_uniform(uint64_t *s) { return (double)(rng_next(s) >> 11) * (1.0 / 9007199254740992.0); }

typedef enum { PATTERN_NOISE, PATTERN_BLOBS, PATTERN_SHELL, PATTERN_SPONGE } test_pattern;

/* A buffer of dims voxels of the given type holding a pattern in [0, 255]
 * (integers for integer types). Blobs and shells are zero near the border. */
static inline void *make_voxels(const uint64_t dims[3], ess_voxel_type type, test_pattern pat, uint64_t seed)
{
    uint64_t n = dims[0] * dims[1] * dims[2];
    void *buf = malloc(n * ess_voxel_size(type) + 1);
    assert_non_null(buf);
    double cx[6], cy[6], cz[6], r[6];
    for (int b = 0; b < 6; b++) {
        cx[b] = (0.2 + 0.6 * rng_uniform(&seed)) * dims[0];
        cy[b] = (0.2 + 0.6 * rng_uniform(&seed)) * dims[1];
        cz[b] = (0.2 + 0.6 * rng_uniform(&seed)) * dims[2];
        r[b] = (0.05 + 0.12 * rng_uniform(&seed)) * (double)(dims[0] + dims[1] + dims[2]) / 3.0 + 0.5;
    }
    for (uint64_t z = 0; z < dims[2]; z++)
        for (uint64_t y = 0; y < dims[1]; y++)
            for (uint64_t x = 0; x < dims[0]; x++) {
                uint64_t i = x + dims[0] * (y + dims[1] * z);
                double v = 0.0, px = x + 0.5, py = y + 0.5, pz = z + 0.5;
                switch (pat) {
                case PATTERN_NOISE: v = rng_uniform(&seed) < 0.3 ? 255.0 * rng_uniform(&seed) : 0.0; break;
                case PATTERN_BLOBS:
                    for (int b = 0; b < 6; b++) {
                        double d2 = (px - cx[b]) * (px - cx[b]) + (py - cy[b]) * (py - cy[b]) + (pz - cz[b]) * (pz - cz[b]);
                        v += 255.0 * exp(-d2 / (r[b] * r[b]));
                    }
                    break;
                case PATTERN_SHELL: {
                    double dx = px / dims[0] - 0.5, dy = py / dims[1] - 0.5, dz = pz / dims[2] - 0.5;
                    double d = sqrt(dx * dx + dy * dy + dz * dz);
                    v = 255.0 * exp(-pow((d - 0.35) / 0.04, 2.0));
                    break;
                }
                case PATTERN_SPONGE: {
                    uint64_t a = x, b = y, c = z;
                    v = 200.0;
                    for (int l = 0; l < 3; l++) {
                        if ((a % 3 == 1) + (b % 3 == 1) + (c % 3 == 1) >= 2) { v = 0.0; break; }
                        a /= 3; b /= 3; c /= 3;
                    }
                    break;
                }
                }
                if (v > 255.0) v = 255.0;
                switch (type) {
                case ESS_VOXEL_U8: ((uint8_t *)buf)[i] = (uint8_t)lround(v); break;
                case ESS_VOXEL_U16: ((uint16_t *)buf)[i] = (uint16_t)lround(v * 200.0); break;
                case ESS_VOXEL_I16: ((int16_t *)buf)[i] = (int16_t)(lround(v * 100.0) - 12000); break;
                case ESS_VOXEL_F32: ((float *)buf)[i] = (float)v; break;
                case ESS_VOXEL_F64: ((double *)buf)[i] = v; break;
                default: break;
                }
            }
    return buf;
}

/* Sets the box [lo, hi) of a uint8 volume of dims voxels (x fastest) to v. */
static inline void fill_box(uint8_t *buf, const uint64_t dims[3], const int lo[3], const int hi[3], uint8_t v)
{
    for (int z = lo[2]; z < hi[2]; z++)
        for (int y = lo[1]; y < hi[1]; y++)
            for (int x = lo[0]; x < hi[0]; x++) buf[x + dims[0] * (y + dims[1] * (uint64_t)z)] = v;
}

static inline void wrap_volume(void *buf, const uint64_t dims[3], ess_voxel_type type, ess_volume *vol)
{
    const double sp[3] = {1.0, 1.0, 1.0};
    ess_error err;
    assert_int_equal(ess_volume_wrap(buf, dims, type, sp, vol, &err), ESS_OK);
}

/* A random TF over [lo, hi]: alpha zero on large stretches, some ramps and,
 * when peaks is set, narrow spikes placed strictly between integer values. */
static inline void make_tf(double lo, double hi, uint64_t seed, int peaks, ess_tf *tf)
{
    ess_tf_point pts[64];
    uint32_t n = 0;
    double span = hi - lo;
    pts[n].value = lo;
    for (int c = 0; c < 4; c++) pts[n].rgba[c] = 0.0f;
    n++;
    double v = lo;
    while (n < 40) {
        v += span * (0.02 + 0.1 * rng_uniform(&seed));
        if (v >= hi) break;
        if (peaks && rng_uniform(&seed) < 0.3) {
            /* a spike of width 0.2 centred between two integers */
            double c0 = floor(v) + 0.5;
            if (c0 - 0.1 <= pts[n - 1].value || c0 + 0.1 >= hi) continue;
            double xs[3] = {c0 - 0.1, c0, c0 + 0.1};
            for (int k = 0; k < 3; k++) {
                pts[n].value = xs[k];
                for (int c = 0; c < 3; c++) pts[n].rgba[c] = (float)rng_uniform(&seed);
                pts[n].rgba[3] = k == 1 ? (float)(0.2 + 0.6 * rng_uniform(&seed)) : 0.0f;
                n++;
            }
            v = c0 + 0.1;
            continue;
        }
        pts[n].value = v;
        for (int c = 0; c < 3; c++) pts[n].rgba[c] = (float)rng_uniform(&seed);
        pts[n].rgba[3] = rng_uniform(&seed) < 0.5 ? 0.0f : (float)(0.3 * rng_uniform(&seed));
        n++;
    }
    pts[n].value = hi;
    for (int c = 0; c < 4; c++) pts[n].rgba[c] = 0.0f;
    n++;
    ess_error err;
    memset(tf, 0, sizeof *tf);
    assert_int_equal(ess_tf_bake(pts, n, tf, &err), ESS_OK);
}

static inline const ess_backend_v1 *load_backend(const char *name)
{
    const ess_backend_v1 *be = NULL;
    ess_error err;
    if (!getenv("ESSBENCH_PLUGIN_PATH")) setenv("ESSBENCH_PLUGIN_PATH", "build", 0);
    if (ess_plugin_load(name, &be, NULL, 0, &err) != ESS_OK) return NULL;
    ess_device_info info;
    memset(&info, 0, sizeof info);
    be->describe(0, &info);
    return info.available ? be : NULL;
}

/* A backend context with the volume and TF loaded, on threads threads (0:
 * the backend's default). */
static inline void *open_ctx_threads(const ess_backend_v1 *be, const ess_volume *vol, const ess_tf *tf,
                                     ess_filter filter, int threads)
{
    ess_backend_config cfg = {threads, 0, filter, 1};
    void *ctx = NULL;
    ess_error err;
    assert_int_equal(be->create(&cfg, &ctx, NULL, &err), ESS_OK);
    assert_int_equal(be->load_volume(ctx, vol, NULL, &err), ESS_OK);
    assert_int_equal(be->set_tf(ctx, tf, &err), ESS_OK);
    return ctx;
}

static inline void *open_ctx(const ess_backend_v1 *be, const ess_volume *vol, const ess_tf *tf, ess_filter filter)
{
    return open_ctx_threads(be, vol, tf, filter, 0);
}

/* Renders one view of what ctx's accel is; returns a malloc'd RGBA image. */
static inline float *render_view(const ess_backend_v1 *be, void *ctx, const ess_volume *vol, uint32_t w, uint32_t h,
                                 uint32_t frame, uint32_t frames, double elevation, float step, uint64_t *samples)
{
    ess_camera cam;
    ess_camera_orbit(&cam, vol->dims, vol->spacing, w, h, frame, frames, elevation);
    float *img = malloc((size_t)w * h * 4 * sizeof(float));
    assert_non_null(img);
    for (size_t i = 0; i < (size_t)w * h * 4; i++) img[i] = NAN; /* every pixel must be written */
    ess_render_params rp = {step, 2.0f};
    ess_frame_result fr;
    ess_error err;
    assert_int_equal(be->render(ctx, &cam, &rp, img, &fr, &err), ESS_OK);
    if (samples) *samples = fr.samples;
    return img;
}

typedef struct img_diff { double max_abs, identical, rmse; } img_diff;

static inline img_diff diff_images(const float *a, const float *b, size_t pixels)
{
    img_diff d = {0.0, 0.0, 0.0};
    size_t same = 0;
    double sq = 0.0;
    for (size_t p = 0; p < pixels; p++) {
        int eq = 1;
        for (int c = 0; c < 4; c++) {
            double x = a[4 * p + c], y = b[4 * p + c];
            assert_false(isnan(x));
            assert_false(isnan(y));
            double e = fabs(x - y);
            if (e > d.max_abs) d.max_abs = e;
            sq += e * e;
            if (x != y) eq = 0;
        }
        same += (size_t)eq;
    }
    d.identical = (double)same / (double)pixels;
    d.rmse = sqrt(sq / (4.0 * (double)pixels));
    return d;
}

/* The project's rule for a skipping renderer, on one view: render naive and
 * with accel on the same context; >= 99.99 % of pixels identical, max
 * difference <= 1/255, and no more samples than naive. what labels a failure
 * on stderr. Returns the structure's samples; leaves ctx rendering accel. */
static inline uint64_t expect_matches_naive(const ess_backend_v1 *be, void *ctx, const ess_volume *vol,
                                            const ess_accel *accel, uint32_t w, uint32_t h, uint32_t frame,
                                            uint32_t frames, double elev, const char *what)
{
    uint64_t sn, ss;
    ess_error err;
    assert_int_equal(be->use_accel(ctx, NULL, NULL, &err), ESS_OK);
    float *naive = render_view(be, ctx, vol, w, h, frame, frames, elev, 0.5f, &sn);
    ess_status st = be->use_accel(ctx, accel, NULL, &err);
    if (st) fprintf(stderr, "%s: use_accel: %s\n", what, err.msg);
    assert_int_equal(st, ESS_OK);
    float *img = render_view(be, ctx, vol, w, h, frame, frames, elev, 0.5f, &ss);
    img_diff d = diff_images(naive, img, (size_t)w * h);
    if (d.identical < 0.9999 || d.max_abs > 1.0 / 255.0 || ss > sn)
        fprintf(stderr, "%s: identical %.6f max %.3g samples %llu vs naive %llu\n", what, d.identical, d.max_abs,
                (unsigned long long)ss, (unsigned long long)sn);
    assert_true(d.identical >= 0.9999);
    assert_true(d.max_abs <= 1.0 / 255.0);
    assert_true(ss <= sn);
    free(naive);
    free(img);
    return ss;
}

#endif
