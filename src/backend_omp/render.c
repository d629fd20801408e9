/* The OpenMP renderer: emission-absorption ray marching, front to back,
 * post-classification, over 16x16 pixel tiles with dynamic scheduling.
 *
 * Every traversal takes its samples from the ray's global lattice
 * (camera.h), so a skipping traversal evaluates a subset of the naive
 * marcher's samples at bitwise the same positions; the samples it leaves out
 * lie in regions the classification proved transparent. */
#include <math.h>
#include <string.h>

#include "omp_backend.h"

#define TILE 16

typedef struct accum {
    float rgba[4];
    uint64_t samples;
} accum;

/* Plain comparisons (one instruction each); NaN never reaches them. */
static inline float min2(float a, float b) { return a < b ? a : b; }
static inline float max2(float a, float b) { return a > b ? a : b; }
static inline float min8(float a, float b, float c, float d, float e, float f, float g, float h)
{
    return min2(min2(min2(a, b), min2(c, d)), min2(min2(e, f), min2(g, h)));
}
static inline float max8(float a, float b, float c, float d, float e, float f, float g, float h)
{
    return max2(max2(max2(a, b), max2(c, d)), max2(max2(e, f), max2(g, h)));
}

/* Software trilinear with clamp-to-edge at voxel centres (index + 0.5),
 * reading the voxels in their stored type (a uint8 volume keeps a quarter
 * of the cache footprint of a float copy), then the TF and compositing.
 * Instantiated once per voxel type; returns 1 once early ray termination
 * fires. */
#define DEFINE_MARCH(SUFFIX, T)                                                                         \
    static inline float sample_##SUFFIX(const omp_ctx *c, const T *v, float px, float py, float pz)    \
    {                                                                                                   \
        const float p[3] = {px - 0.5f, py - 0.5f, pz - 0.5f};                                           \
        int32_t i0[3], i1[3];                                                                           \
        float f[3];                                                                                     \
        for (int a = 0; a < 3; a++) {                                                                   \
            /* p > -1 inside the box, so truncation after +1 is floor. */                               \
            int32_t i = (int32_t)(p[a] + 1.0f) - 1;                                                     \
            f[a] = p[a] - (float)i;                                                                     \
            int32_t top = c->dims[a] - 1;                                                               \
            /* samples lie in the box, so i >= -1 and i <= top */                                       \
            i0[a] = i < 0 ? 0 : (i > top ? top : i);                                                    \
            i1[a] = i + 1 > top ? top : i + 1;                                                          \
        }                                                                                               \
        const uint64_t y0 = (uint64_t)i0[1] * c->stride_y, y1 = (uint64_t)i1[1] * c->stride_y;          \
        const uint64_t z0 = (uint64_t)i0[2] * c->stride_z, z1 = (uint64_t)i1[2] * c->stride_z;          \
        float v000 = (float)v[z0 + y0 + i0[0]], v100 = (float)v[z0 + y0 + i1[0]];                       \
        float v010 = (float)v[z0 + y1 + i0[0]], v110 = (float)v[z0 + y1 + i1[0]];                       \
        float v001 = (float)v[z1 + y0 + i0[0]], v101 = (float)v[z1 + y0 + i1[0]];                       \
        float v011 = (float)v[z1 + y1 + i0[0]], v111 = (float)v[z1 + y1 + i1[0]];                       \
        float a00 = v000 + f[0] * (v100 - v000), a10 = v010 + f[0] * (v110 - v010);                    \
        float a01 = v001 + f[0] * (v101 - v001), a11 = v011 + f[0] * (v111 - v011);                    \
        float b0 = a00 + f[1] * (a10 - a00), b1 = a01 + f[1] * (a11 - a01);                            \
        float s = b0 + f[2] * (b1 - b0);                                                                \
        /* A NaN corner makes s NaN (even at weight 0): such samples show                               \
         * nothing, so the clamp below only sees non-NaN corners. */                                    \
        if (s != s) return s;                                                                           \
        /* Keep s inside the corners' range (rounding can step out of it):                              \
         * this is what makes the classification's proof hold per sample. */                            \
        float mn = min8(v000, v100, v010, v110, v001, v101, v011, v111);                               \
        float mx = max8(v000, v100, v010, v110, v001, v101, v011, v111);                               \
        return s < mn ? mn : (s > mx ? mx : s);                                                         \
    }                                                                                                   \
    static int march_##SUFFIX(const omp_ctx *c, const ess_ray *r, float t_enter, float dt, float ert,  \
                              int32_t k0, int32_t k1, accum *acc)                                       \
    {                                                                                                   \
        const T *vox = (const T *)c->sample_data;                                                       \
        const ess_tf_lut *lut = &c->lut;                                                                \
        const uint32_t top = lut->entries - 2u;                                                         \
        float rgba[4] = {acc->rgba[0], acc->rgba[1], acc->rgba[2], acc->rgba[3]};                       \
        int done = 0;                                                                                   \
        if (k1 > k0) acc->samples += (uint64_t)(k1 - k0);                                               \
        for (int32_t k = k0; k < k1; k++) {                                                             \
            float t = ess_lattice_t(k, t_enter, dt);                                                    \
            float s = sample_##SUFFIX(c, vox, r->o[0] + r->d[0] * t, r->o[1] + r->d[1] * t,             \
                                      r->o[2] + r->d[2] * t);                                           \
            if (s != s) continue;                                                                       \
            float pos = ess_tf_pos(lut, s);                                                             \
            uint32_t i = (uint32_t)pos;                                                                 \
            if (i > top) i = top;                                                                       \
            float fr = pos - (float)i;                                                                  \
            const float *e = lut->rgba + 4u * i;                                                        \
            float alpha = e[3] + fr * (e[7] - e[3]);                                                    \
            if (!(alpha > 0.0f)) continue;                                                              \
            float a = dt == 1.0f ? alpha : 1.0f - powf(1.0f - alpha, dt);                               \
            float w = (1.0f - rgba[3]) * a;                                                             \
            rgba[0] += w * (e[0] + fr * (e[4] - e[0]));                                                 \
            rgba[1] += w * (e[1] + fr * (e[5] - e[1]));                                                 \
            rgba[2] += w * (e[2] + fr * (e[6] - e[2]));                                                 \
            rgba[3] += w;                                                                               \
            if (rgba[3] >= ert) {                                                                       \
                /* the samples after this one were never taken */                                       \
                acc->samples -= (uint64_t)(k1 - k - 1);                                                 \
                done = 1;                                                                               \
                break;                                                                                  \
            }                                                                                           \
        }                                                                                               \
        for (int ch = 0; ch < 4; ch++) acc->rgba[ch] = rgba[ch];                                        \
        return done;                                                                                    \
    }

DEFINE_MARCH(u8, uint8_t)
DEFINE_MARCH(u16, uint16_t)
DEFINE_MARCH(i16, int16_t)
DEFINE_MARCH(f32, float)

typedef int (*march_fn)(const omp_ctx *c, const ess_ray *r, float t_enter, float dt, float ert, int32_t k0,
                        int32_t k1, accum *acc);

static void trace_naive(const omp_ctx *c, march_fn march, const ess_ray *r, float t0, float t1, float dt,
                        float ert, accum *acc)
{
    march(c, r, t0, dt, ert, 0, ess_lattice_first(t1, t0, dt), acc);
}

/* 3-D DDA over the macro cells between t_from and t_to; segment ends are
 * shared between neighbours so the visible segments' samples are exactly the
 * lattice's. Samples are further limited to [k_lo, k_hi) (the hybrid walks
 * the cells inside one tree leaf at a time). Returns 1 once ERT fires. */
static int walk_cells(const omp_ctx *c, march_fn march, const ess_grid *g, const ess_ray *r, float t_enter,
                      float t_from, float t_to, int32_t k_lo, int32_t k_hi, float dt, float ert, accum *acc)
{
    const float C = (float)g->cell;
    int32_t cell[3], step[3];
    float tnext[3];
    for (int a = 0; a < 3; a++) {
        float p = r->o[a] + r->d[a] * t_from;
        int32_t ci = (int32_t)floorf(p / C);
        int32_t top = (int32_t)g->cells[a] - 1;
        cell[a] = ci < 0 ? 0 : (ci > top ? top : ci);
        if (r->d[a] > 0.0f) {
            step[a] = 1;
            tnext[a] = ((float)(cell[a] + 1) * C - r->o[a]) / r->d[a];
        } else if (r->d[a] < 0.0f) {
            step[a] = -1;
            tnext[a] = ((float)cell[a] * C - r->o[a]) / r->d[a];
        } else {
            step[a] = 0;
            tnext[a] = INFINITY;
        }
    }
    const uint64_t sy = g->cells[0], sz = (uint64_t)g->cells[0] * g->cells[1];
    float ta = t_from;
    for (;;) {
        int ax = tnext[0] < tnext[1] ? (tnext[0] < tnext[2] ? 0 : 2) : (tnext[1] < tnext[2] ? 1 : 2);
        float tb = tnext[ax] < t_to ? tnext[ax] : t_to;
        if (tb < ta) tb = ta;
        if (g->visible[(uint64_t)cell[2] * sz + (uint64_t)cell[1] * sy + (uint64_t)cell[0]]) {
            int32_t k0 = ess_lattice_first(ta, t_enter, dt), k1 = ess_lattice_first(tb, t_enter, dt);
            if (k0 < k_lo) k0 = k_lo;
            if (k1 > k_hi) k1 = k_hi;
            if (k1 > k0 && march(c, r, t_enter, dt, ert, k0, k1, acc)) return 1;
        }
        if (tb >= t_to) return 0;
        ta = tb;
        cell[ax] += step[ax];
        if (cell[ax] < 0 || cell[ax] >= (int32_t)g->cells[ax]) {
            /* Rounding put the exit plane before t_to: the rest of the ray
             * still belongs to the last cell, so stay in it. */
            cell[ax] -= step[ax];
            tnext[ax] = INFINITY;
            continue;
        }
        float plane = (float)(step[ax] > 0 ? cell[ax] + 1 : cell[ax]) * C;
        tnext[ax] = (plane - r->o[ax]) / r->d[ax];
    }
}

static void trace_grid(const omp_ctx *c, march_fn march, const ess_grid *g, const ess_ray *r, float t0,
                       float t1, float dt, float ert, accum *acc)
{
    walk_cells(c, march, g, r, t0, t0, t1, 0, INT32_MAX, dt, ert, acc);
}

/* Hierarchy traversal: children front to back by entry distance, a short
 * stack, leaves marched on the global lattice. Each leaf's interval is
 * widened by a hair and a cursor never lets k go backwards, so a sample on
 * the face shared by two leaves is taken exactly once even when the two
 * ray/box tests round differently; a sample taken just outside a leaf lies
 * in a transparent region and adds nothing. */
#define TREE_STACK 256

/* A hybrid leaf's part of a ray, walked through the grid cells: from `from`
 * to `to`, samples [k_lo, k_hi); k_lo < 0: none yet. */
typedef struct leaf_walk {
    float from, to;
    int32_t k_lo, k_hi;
} leaf_walk;

/* With a grid (hybrid), a leaf is not marched whole: the cells inside it
 * are walked and only the visible ones marched. Consecutive leaves whose
 * samples lie at most ess_hybrid_join_gap apart are walked as one (the
 * pending walk grows until a leaf comes too far after it), as the CUDA
 * backend's walks do. */
static void trace_tree(const omp_ctx *c, march_fn march, const ess_hierarchy *h, const ess_grid *g,
                       const ess_ray *r, float t0, float t1, float dt, float ert, accum *acc)
{
    if (h->count == 0) return;
    leaf_walk pend = {0.0f, 0.0f, -1, 0};
    const int32_t gap = g ? ess_hybrid_join_gap(g->cell, dt) : 0;
    struct { uint32_t node; float ta; } stack[TREE_STACK];
    const float eps = 1e-4f * dt;
    int32_t cursor = 0;
    const int32_t k_end = ess_lattice_first(t1, t0, dt);
    int sp = 0;
    float ta, tb;
    const ess_node *n = &h->nodes[0];
    float lo[3] = {(float)n->lo[0], (float)n->lo[1], (float)n->lo[2]};
    float hi[3] = {(float)n->hi[0], (float)n->hi[1], (float)n->hi[2]};
    if (!ess_ray_box(r, lo, hi, &ta, &tb)) return;
    stack[sp].node = 0;
    stack[sp].ta = ta;
    sp++;
    while (sp > 0) {
        uint32_t id = stack[--sp].node;
        n = &h->nodes[id];
        if (n->first_child == 0) {
            for (int a = 0; a < 3; a++) {
                lo[a] = (float)n->lo[a];
                hi[a] = (float)n->hi[a];
            }
            if (!ess_ray_box(r, lo, hi, &ta, &tb)) continue;
            int32_t k0 = ess_lattice_first(ta - eps, t0, dt), k1 = ess_lattice_first(tb + eps, t0, dt);
            if (k0 < cursor) k0 = cursor;
            if (k1 > k_end) k1 = k_end;
            if (k1 <= k0) continue;
            cursor = k1;
            if (g) {
                float from = ta - eps > t0 ? ta - eps : t0, to = tb + eps < t1 ? tb + eps : t1;
                if (pend.k_lo >= 0 && k0 - pend.k_hi <= gap) {
                    if (to > pend.to) pend.to = to;
                    pend.k_hi = k1;
                    continue;
                }
                if (pend.k_lo >= 0 &&
                    walk_cells(c, march, g, r, t0, pend.from, pend.to, pend.k_lo, pend.k_hi, dt, ert, acc))
                    return;
                pend = (leaf_walk){from, to, k0, k1};
            } else if (march(c, r, t0, dt, ert, k0, k1, acc)) {
                return;
            }
            continue;
        }
        float tc[2];
        int hit[2];
        for (int k = 0; k < 2; k++) {
            const ess_node *ch = &h->nodes[n->first_child + (uint32_t)k];
            for (int a = 0; a < 3; a++) {
                lo[a] = (float)ch->lo[a];
                hi[a] = (float)ch->hi[a];
            }
            float e, x;
            hit[k] = ess_ray_box(r, lo, hi, &e, &x) && x >= t0;
            tc[k] = e;
        }
        /* push the far child first so the near one is visited next */
        int near = (hit[0] && hit[1]) ? (tc[1] < tc[0]) : (hit[1] ? 1 : 0);
        for (int k = 1; k >= 0; k--) {
            int which = k == 0 ? near : 1 - near;
            if (!hit[which] || sp >= TREE_STACK) continue;
            stack[sp].node = n->first_child + (uint32_t)which;
            stack[sp].ta = tc[which];
            sp++;
        }
    }
    if (pend.k_lo >= 0) walk_cells(c, march, g, r, t0, pend.from, pend.to, pend.k_lo, pend.k_hi, dt, ert, acc);
}

ess_status omp_render(void *ctx, const ess_camera *cam, const ess_render_params *rp, float *rgba,
                      ess_frame_result *res, ess_error *err)
{
    omp_ctx *c = ctx;
    if (!c->sample_data) return ess_fail(err, ESS_E_INTERNAL, "omp: render before use_accel");
    march_fn march = c->sample_type == ESS_VOXEL_U8    ? march_u8
                     : c->sample_type == ESS_VOXEL_U16 ? march_u16
                     : c->sample_type == ESS_VOXEL_I16 ? march_i16
                                                       : march_f32;
    const ess_accel *accel = c->accel;
    const int kind = accel ? (int)accel->kind : ESS_STRUCT_NAIVE;
    const float dt = rp->step, ert = rp->ert;
    const float lo[3] = {0.0f, 0.0f, 0.0f};
    const uint32_t W = cam->width, H = cam->height;
    const uint32_t tiles_x = (W + TILE - 1) / TILE, tiles_y = (H + TILE - 1) / TILE;
    const int64_t tiles = (int64_t)tiles_x * tiles_y;
    uint64_t samples = 0;
    double t_start = omp_now_ms();
#pragma omp parallel for schedule(dynamic, 1) reduction(+ : samples)
    for (int64_t tile = 0; tile < tiles; tile++) {
        const uint32_t x0 = (uint32_t)(tile % tiles_x) * TILE, y0 = (uint32_t)(tile / tiles_x) * TILE;
        for (uint32_t py = y0; py < y0 + TILE && py < H; py++)
            for (uint32_t px = x0; px < x0 + TILE && px < W; px++) {
                ess_ray r = ess_camera_ray(cam, px, py);
                accum acc = {{0.0f, 0.0f, 0.0f, 0.0f}, 0};
                float t0, t1;
                if (ess_ray_box(&r, lo, cam->dims, &t0, &t1)) {
                    if (kind == ESS_STRUCT_GRID)
                        trace_grid(c, march, &accel->grid, &r, t0, t1, dt, ert, &acc);
                    else if (kind == ESS_STRUCT_KD || kind == ESS_STRUCT_LBVH)
                        trace_tree(c, march, &accel->tree, NULL, &r, t0, t1, dt, ert, &acc);
                    else if (kind == ESS_STRUCT_HYBRID)
                        trace_tree(c, march, &accel->tree, &accel->grid, &r, t0, t1, dt, ert, &acc);
                    else
                        trace_naive(c, march, &r, t0, t1, dt, ert, &acc);
                }
                samples += acc.samples;
                if (rgba) memcpy(rgba + 4 * ((size_t)py * W + px), acc.rgba, sizeof acc.rgba);
            }
    }
    res->ms = omp_now_ms() - t_start;
    res->samples = samples;
    return ESS_OK;
}
