/* The orbit camera, the ray/box test and the global sample lattice, shared by
 * every renderer (C and CUDA) so that all of them take the same samples.
 *
 * World space: voxel i covers [i, i+1) * scale, scale = spacing / min(spacing),
 * so isotropic volumes have world == voxel units and the step (--step, in
 * voxels) is measured along the finest axis. Rays are traced in voxel space
 * (origin and direction divided by scale) with t in world units. */
#ifndef ESSBENCH_CAMERA_H
#define ESSBENCH_CAMERA_H

#include <stdint.h>
#include "hd.h"

typedef struct ess_camera {
    uint32_t width, height;
    float eye[3];      /* world position of the image centre, outside the box */
    float dir[3];      /* unit view direction */
    float right[3];    /* world vector spanning the image width */
    float up[3];       /* world vector spanning the image height */
    float inv_scale[3];/* 1/scale: world -> voxel */
    float dims[3];     /* volume box in voxel space: [0, dims) */
} ess_camera;

/* Frame i of n around the y axis at elevation_deg; the shorter image side
 * spans the longest side of the volume box. Defined in src/orbit.c. */
void ess_camera_orbit(ess_camera *cam, const uint64_t dims[3], const double spacing[3],
                      uint32_t width, uint32_t height, uint32_t frame, uint32_t frames,
                      double elevation_deg);

/* A ray in voxel space; t is in world units (|dir_world| = 1). */
typedef struct ess_ray {
    float o[3];
    float d[3];
} ess_ray;

ESS_HD ess_ray ess_camera_ray(const ess_camera *c, uint32_t px, uint32_t py)
{
    float u = ((float)px + 0.5f) / (float)c->width - 0.5f;
    float v = 0.5f - ((float)py + 0.5f) / (float)c->height;
    ess_ray r;
    for (int a = 0; a < 3; a++) {
        float w = c->eye[a] + u * c->right[a] + v * c->up[a];
        r.o[a] = w * c->inv_scale[a];
        r.d[a] = c->dir[a] * c->inv_scale[a];
    }
    return r;
}

/* Slab test against [lo, hi]. Axis-parallel rays (d == 0) are handled
 * explicitly: no 0*inf NaNs. Returns 1 and the interval if the ray's line
 * meets the closed box with t1 > t0. */
ESS_HD int ess_ray_box(const ess_ray *r, const float lo[3], const float hi[3], float *t0, float *t1)
{
    float tn = -3.0e38f, tf = 3.0e38f;
    for (int a = 0; a < 3; a++) {
        if (r->d[a] == 0.0f) {
            if (r->o[a] < lo[a] || r->o[a] > hi[a]) return 0;
            continue;
        }
        float inv = 1.0f / r->d[a];
        float ta = (lo[a] - r->o[a]) * inv;
        float tb = (hi[a] - r->o[a]) * inv;
        if (ta > tb) { float s = ta; ta = tb; tb = s; }
        tn = ta > tn ? ta : tn;
        tf = tb < tf ? tb : tf;
    }
    *t0 = tn;
    *t1 = tf;
    return tf > tn;
}

/* The global lattice: sample k sits at t_enter + (k + 1/2) dt. The first
 * sample at or after t is k = ceil((t - t_enter)/dt - 1/2), never negative.
 * A segment [ta, tb) owns samples [first(ta), first(tb)); adjacent segments
 * that share a boundary value therefore tile the lattice exactly. */
ESS_HD int32_t ess_lattice_first(float t, float t_enter, float dt)
{
    float k = (t - t_enter) / dt - 0.5f;
    if (!(k > 0.0f)) return 0;
    int32_t ki = (int32_t)k;
    return (float)ki < k ? ki + 1 : ki;
}

ESS_HD float ess_lattice_t(int32_t k, float t_enter, float dt)
{
    return t_enter + ((float)k + 0.5f) * dt;
}

/* The hybrid (both backends) walks two consecutive leaves of a ray as one
 * walk through the grid cells when the second's first sample comes at most
 * this many lattice steps after the first's last: one cell's worth. The
 * samples in between lie outside every leaf, so their alpha is 0 and
 * taking them changes nothing, and walking through less than a cell costs
 * less than starting the DDA afresh (kd-shallow's leaves touch or nearly
 * touch along most rays: bench/RESULTS.md, seventh session). */
ESS_HD int32_t ess_hybrid_join_gap(uint32_t cell, float dt)
{
    float steps = (float)cell / dt;
    return steps < 1.0f ? 0 : (steps < 1.0e6f ? (int32_t)steps : 1000000);
}

#endif
