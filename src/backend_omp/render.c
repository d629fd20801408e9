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

/* Software trilinear with clamp-to-edge at voxel centres (index + 0.5). */
static inline float sample_volume(const omp_ctx *c, float px, float py, float pz)
{
    const float p[3] = {px - 0.5f, py - 0.5f, pz - 0.5f};
    int32_t i0[3], i1[3];
    float f[3];
    for (int a = 0; a < 3; a++) {
        /* p > -1 inside the box, so truncation after +1 is floor. */
        int32_t i = (int32_t)(p[a] + 1.0f) - 1;
        f[a] = p[a] - (float)i;
        int32_t top = c->dims[a] - 1;
        i0[a] = i < 0 ? 0 : (i > top ? top : i);
        i1[a] = i + 1 < 0 ? 0 : (i + 1 > top ? top : i + 1);
    }
    const float *v = c->voxels;
    const uint64_t y0 = (uint64_t)i0[1] * c->stride_y, y1 = (uint64_t)i1[1] * c->stride_y;
    const uint64_t z0 = (uint64_t)i0[2] * c->stride_z, z1 = (uint64_t)i1[2] * c->stride_z;
    float v000 = v[z0 + y0 + i0[0]], v100 = v[z0 + y0 + i1[0]];
    float v010 = v[z0 + y1 + i0[0]], v110 = v[z0 + y1 + i1[0]];
    float v001 = v[z1 + y0 + i0[0]], v101 = v[z1 + y0 + i1[0]];
    float v011 = v[z1 + y1 + i0[0]], v111 = v[z1 + y1 + i1[0]];
    float a00 = v000 + f[0] * (v100 - v000), a10 = v010 + f[0] * (v110 - v010);
    float a01 = v001 + f[0] * (v101 - v001), a11 = v011 + f[0] * (v111 - v011);
    float b0 = a00 + f[1] * (a10 - a00), b1 = a01 + f[1] * (a11 - a01);
    float s = b0 + f[2] * (b1 - b0);
    /* Keep s inside the corners' range (rounding can step out of it), which
     * is what makes the classification's proof hold sample by sample. */
    float mn = fminf(fminf(fminf(v000, v100), fminf(v010, v110)), fminf(fminf(v001, v101), fminf(v011, v111)));
    float mx = fmaxf(fmaxf(fmaxf(v000, v100), fmaxf(v010, v110)), fmaxf(fmaxf(v001, v101), fmaxf(v011, v111)));
    return fminf(fmaxf(s, mn), mx);
}

/* Samples k0..k1-1 of the ray; returns 1 once early ray termination fires. */
static inline int march(const omp_ctx *c, const ess_ray *r, float t_enter, float dt, float ert,
                        int32_t k0, int32_t k1, accum *acc)
{
    const ess_tf_lut *lut = &c->lut;
    const uint32_t top = lut->entries - 2u;
    for (int32_t k = k0; k < k1; k++) {
        float t = ess_lattice_t(k, t_enter, dt);
        float s = sample_volume(c, r->o[0] + r->d[0] * t, r->o[1] + r->d[1] * t, r->o[2] + r->d[2] * t);
        acc->samples++;
        if (s != s) continue; /* an all-NaN footprint shows nothing */
        float pos = ess_tf_pos(lut, s);
        uint32_t i = (uint32_t)pos;
        if (i > top) i = top;
        float f = pos - (float)i;
        const float *e = lut->rgba + 4u * i;
        float alpha = e[3] + f * (e[7] - e[3]);
        if (!(alpha > 0.0f)) continue;
        float a = dt == 1.0f ? alpha : 1.0f - powf(1.0f - alpha, dt);
        float w = (1.0f - acc->rgba[3]) * a;
        acc->rgba[0] += w * (e[0] + f * (e[4] - e[0]));
        acc->rgba[1] += w * (e[1] + f * (e[5] - e[1]));
        acc->rgba[2] += w * (e[2] + f * (e[6] - e[2]));
        acc->rgba[3] += w;
        if (acc->rgba[3] >= ert) return 1;
    }
    return 0;
}

static void trace_naive(const omp_ctx *c, const ess_ray *r, float t0, float t1, float dt, float ert,
                        accum *acc)
{
    march(c, r, t0, dt, ert, 0, ess_lattice_first(t1, t0, dt), acc);
}

/* 3-D DDA over the macro cells; segment ends are shared between neighbours
 * so the visible segments' samples are exactly the lattice's. */
static void trace_grid(const omp_ctx *c, const ess_grid *g, const ess_ray *r, float t0, float t1,
                       float dt, float ert, accum *acc)
{
    const float C = (float)g->cell;
    int32_t cell[3], step[3];
    float tnext[3];
    for (int a = 0; a < 3; a++) {
        float p = r->o[a] + r->d[a] * t0;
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
    float ta = t0;
    for (;;) {
        int ax = tnext[0] < tnext[1] ? (tnext[0] < tnext[2] ? 0 : 2) : (tnext[1] < tnext[2] ? 1 : 2);
        float tb = tnext[ax] < t1 ? tnext[ax] : t1;
        if (tb < ta) tb = ta;
        if (g->visible[(uint64_t)cell[2] * sz + (uint64_t)cell[1] * sy + (uint64_t)cell[0]]) {
            if (march(c, r, t0, dt, ert, ess_lattice_first(ta, t0, dt), ess_lattice_first(tb, t0, dt), acc))
                return;
        }
        if (tb >= t1) return;
        ta = tb;
        cell[ax] += step[ax];
        if (cell[ax] < 0 || cell[ax] >= (int32_t)g->cells[ax]) {
            /* Rounding put the exit plane before t1: the rest of the ray
             * still belongs to the last cell, so stay in it. */
            cell[ax] -= step[ax];
            tnext[ax] = INFINITY;
            continue;
        }
        float plane = (float)(step[ax] > 0 ? cell[ax] + 1 : cell[ax]) * C;
        tnext[ax] = (plane - r->o[ax]) / r->d[ax];
    }
}

ess_status omp_render(void *ctx, const ess_camera *cam, const ess_render_params *rp, float *rgba,
                      ess_frame_result *res, ess_error *err)
{
    omp_ctx *c = ctx;
    if (!c->voxels) return ess_fail(err, ESS_E_INTERNAL, "omp: render before use_accel");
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
                        trace_grid(c, &accel->grid, &r, t0, t1, dt, ert, &acc);
                    else
                        trace_naive(c, &r, t0, t1, dt, ert, &acc);
                }
                samples += acc.samples;
                if (rgba) memcpy(rgba + 4 * ((size_t)py * W + px), acc.rgba, sizeof acc.rgba);
            }
    }
    res->ms = omp_now_ms() - t_start;
    res->samples = samples;
    return ESS_OK;
}
