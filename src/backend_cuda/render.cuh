/* Device traversal helpers shared by the naive and grid kernels (render.cu)
 * and by the dense-march microbenchmark (bench/dense_march.cu): rays, the
 * global sample lattice, the sample loop with compositing, the grid DDA.
 *
 * The formulas are those of include/essbench/camera.h (ess_camera_ray,
 * ess_lattice_t) and doc/HELPERS.md; ess_ray_box and ess_lattice_first are
 * used as they are. The two that contain a multiply followed by an add are
 * respelled with _rn intrinsics (see sample.cuh): with nvcc's default FMA
 * contraction they would place samples an ulp away from the CPU's. */
#ifndef ESSBENCH_CUDA_RENDER_CUH
#define ESSBENCH_CUDA_RENDER_CUH

#include "essbench/camera.h"
#include "sample.cuh"

/* ess_camera_ray without contraction. */
__device__ __forceinline__ ess_ray ess_cuda_ray(const ess_camera &c, uint32_t px, uint32_t py)
{
    float u = __fsub_rn(__fdiv_rn(__fadd_rn((float)px, 0.5f), (float)c.width), 0.5f);
    float v = __fsub_rn(0.5f, __fdiv_rn(__fadd_rn((float)py, 0.5f), (float)c.height));
    ess_ray r;
#pragma unroll
    for (int a = 0; a < 3; a++) {
        float w = __fadd_rn(__fadd_rn(c.eye[a], __fmul_rn(u, c.right[a])), __fmul_rn(v, c.up[a]));
        r.o[a] = __fmul_rn(w, c.inv_scale[a]);
        r.d[a] = __fmul_rn(c.dir[a], c.inv_scale[a]);
    }
    return r;
}

/* ess_lattice_t without contraction: t_enter + (k + 1/2) dt. */
__device__ __forceinline__ float ess_cuda_lattice_t(int32_t k, float t_enter, float dt)
{
    return __fadd_rn(t_enter, __fmul_rn(__fadd_rn((float)k, 0.5f), dt));
}

/* Accumulated colour of one ray, premultiplied (A is the opacity). */
struct ess_cuda_acc {
    float r, g, b, a;
};

/* Front-to-back over, with opacity correction against the one-voxel
 * reference step: a' = 1 - (1 - a)^dt. Returns 1 when the ray terminates
 * (A >= ert; ert > 1 never terminates). */
__device__ __forceinline__ int ess_cuda_composite(ess_cuda_acc &acc, float4 s, float dt, float ert)
{
    if (!(s.w > 0.0f)) return 0;
    float ac = dt == 1.0f ? s.w : __fsub_rn(1.0f, powf(__fsub_rn(1.0f, s.w), dt));
    float w = __fmul_rn(__fsub_rn(1.0f, acc.a), ac);
    acc.r = __fadd_rn(acc.r, __fmul_rn(w, s.x));
    acc.g = __fadd_rn(acc.g, __fmul_rn(w, s.y));
    acc.b = __fadd_rn(acc.b, __fmul_rn(w, s.z));
    acc.a = __fadd_rn(acc.a, w);
    return acc.a >= ert;
}

/* What the sample loop needs besides the sampler. */
struct ess_cuda_march {
    ess_tf_lut lut;
    const float4 *tf;
    float dt, ert;
};

/* Samples k in [k0, k1) of the ray's lattice; positions from k (never
 * incremented), so every traversal takes bitwise the same samples. Counts
 * each evaluated sample into n; returns 1 when the ray terminated. */
template <class S>
__device__ __forceinline__ int ess_cuda_march_range(const S &sample, const ess_cuda_march &m,
                                                    const ess_ray &r, float t_enter, int32_t k0,
                                                    int32_t k1, ess_cuda_acc &acc, uint32_t &n)
{
    for (int32_t k = k0; k < k1; k++) {
        float t = ess_cuda_lattice_t(k, t_enter, m.dt);
        float px = __fadd_rn(r.o[0], __fmul_rn(r.d[0], t));
        float py = __fadd_rn(r.o[1], __fmul_rn(r.d[1], t));
        float pz = __fadd_rn(r.o[2], __fmul_rn(r.d[2], t));
        float v = sample(px, py, pz);
        n++;
        if (v != v) continue;   /* NaN: contributes nothing */
        if (ess_cuda_composite(acc, ess_tf_lookup(m.lut, m.tf, v), m.dt, m.ert)) return 1;
    }
    return 0;
}

/* The macro-cell grid as the DDA sees it. */
struct ess_cuda_grid_view {
    const uint8_t *visible;
    int cells[3];
    float cell;          /* edge in voxels */
};

/* Grid traversal (doc/HELPERS.md): the ray is cut at the cell planes into
 * segments [ta, tb) whose boundaries neighbours share; only segments of
 * visible cells take their samples [first(ta), first(tb)). The first
 * segment starts at t_enter (first = 0), the last ends at t1, and tb never
 * falls below ta, so the segments tile the naive ray's samples exactly and
 * skipping only drops samples of cells whose whole halo range has alpha 0.
 * Plane crossings are computed from the cell index (not accumulated), and
 * a cell found an ulp off at a plane is harmless: each cell's range covers
 * its one-voxel halo. */
/* One axis of the DDA: cell index, direction, next plane crossing. */
struct ess_cuda_dda_axis {
    int cell, step, cells;
    float tnext, inv, o;
};

__device__ __forceinline__ ess_cuda_dda_axis ess_cuda_dda_init(float o, float d, float p, float cell,
                                                              int cells)
{
    ess_cuda_dda_axis x;
    int c = (int)floorf(p / cell);
    x.cell = c < 0 ? 0 : (c >= cells ? cells - 1 : c);
    x.cells = cells;
    x.o = o;
    if (d > 0.0f) {
        x.step = 1;
        x.inv = 1.0f / d;
        x.tnext = ((float)(x.cell + 1) * cell - o) * x.inv;
    } else if (d < 0.0f) {
        x.step = -1;
        x.inv = 1.0f / d;
        x.tnext = ((float)x.cell * cell - o) * x.inv;
    } else {
        x.step = 0;
        x.inv = 0.0f;
        x.tnext = 3.0e38f;
    }
    return x;
}

/* Moves axis x to its next cell (the caller checked it exists). */
__device__ __forceinline__ void ess_cuda_dda_advance(ess_cuda_dda_axis &x, float cell)
{
    x.cell += x.step;
    float plane = (float)(x.step > 0 ? x.cell + 1 : x.cell) * cell;
    x.tnext = (plane - x.o) * x.inv;
}

/* Grid traversal (doc/HELPERS.md): the ray is cut at the cell planes into
 * segments [ta, tb) whose boundaries neighbours share; only segments of
 * visible cells take their samples [first(ta), first(tb)). The first
 * segment starts at t_enter (first = 0), the last ends at t1, and tb never
 * falls below ta, so the segments tile the naive ray's samples exactly and
 * skipping only drops samples of cells whose whole halo range has alpha 0.
 * Plane crossings are computed from the cell index (not accumulated), and
 * a cell found an ulp off at a plane is harmless: each cell's range covers
 * its one-voxel halo. The three axes are separate variables (no array
 * indexed by the chosen axis, which would live in local memory). */
template <class S>
__device__ __forceinline__ void ess_cuda_march_grid(const S &sample, const ess_cuda_march &m,
                                                    const ess_cuda_grid_view &g, const ess_ray &r,
                                                    float t_enter, float t1, ess_cuda_acc &acc,
                                                    uint32_t &n)
{
    ess_cuda_dda_axis X = ess_cuda_dda_init(r.o[0], r.d[0], __fadd_rn(r.o[0], __fmul_rn(r.d[0], t_enter)),
                                            g.cell, g.cells[0]);
    ess_cuda_dda_axis Y = ess_cuda_dda_init(r.o[1], r.d[1], __fadd_rn(r.o[1], __fmul_rn(r.d[1], t_enter)),
                                            g.cell, g.cells[1]);
    ess_cuda_dda_axis Z = ess_cuda_dda_init(r.o[2], r.d[2], __fadd_rn(r.o[2], __fmul_rn(r.d[2], t_enter)),
                                            g.cell, g.cells[2]);
    const int32_t kend = ess_lattice_first(t1, t_enter, m.dt);
    const size_t sx = (size_t)g.cells[0], sxy = sx * (size_t)g.cells[1];
    float ta = t_enter;
    int32_t ka = 0;
    for (;;) {
        /* The nearest plane; ties go to the lowest axis. */
        int ax;
        float tb;
        if (X.tnext <= Y.tnext && X.tnext <= Z.tnext) { ax = 0; tb = X.tnext; }
        else if (Y.tnext <= Z.tnext) { ax = 1; tb = Y.tnext; }
        else { ax = 2; tb = Z.tnext; }
        int nc = ax == 0 ? X.cell + X.step : (ax == 1 ? Y.cell + Y.step : Z.cell + Z.step);
        int ncells = ax == 0 ? X.cells : (ax == 1 ? Y.cells : Z.cells);
        int last = tb >= t1 || nc < 0 || nc >= ncells;
        int32_t kb;
        if (last) {
            kb = kend;
        } else {
            tb = fmaxf(tb, ta);
            kb = ess_lattice_first(tb, t_enter, m.dt);
        }
        if (kb > ka) {
            size_t ci = (size_t)Z.cell * sxy + (size_t)Y.cell * sx + (size_t)X.cell;
            if (__ldg(g.visible + ci) &&
                ess_cuda_march_range(sample, m, r, t_enter, ka, kb, acc, n))
                return;
        }
        if (last) return;
        ka = kb;
        ta = tb;
        if (ax == 0) ess_cuda_dda_advance(X, g.cell);
        else if (ax == 1) ess_cuda_dda_advance(Y, g.cell);
        else ess_cuda_dda_advance(Z, g.cell);
    }
}

#endif
