/* Device traversal helpers shared by the render kernels (render.cu), the
 * hierarchy traversal (tree.cuh) and the dense-march microbenchmark
 * (bench/dense_march.cu): rays, the global sample lattice, the sample loop
 * with compositing, the grid DDA.
 *
 * The formulas are those of include/essbench/camera.h (ess_camera_ray,
 * ess_lattice_t) and doc/PARALLEL-WORK.md; ess_ray_box and ess_lattice_first are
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

/* (1 - a)^dt for the opacity correction. CUDA's powf keeps a slow path for
 * huge/tiny results as a real call, which makes the grid kernels spill
 * registers around it; exp2(dt*log2(x)) with the full-precision exp2f/log2f
 * is inline and, for x in [0, 1] and moderate dt, within a few ulps of powf
 * (x = 0 gives exp2f(-inf) = 0, as powf(0, dt) does). */
__device__ __forceinline__ float ess_cuda_pow01(float x, float dt)
{
    return exp2f(__fmul_rn(dt, log2f(x)));
}

/* Front-to-back over (as src/backend_omp/render.c), with opacity
 * correction against the one-voxel reference step: a' = 1 - (1 - a)^dt.
 * Call only for alpha > 0. Returns 1 when the ray terminates (A >= ert;
 * ert > 1 never terminates). */
__device__ __forceinline__ int ess_cuda_composite(ess_cuda_acc &acc, float alpha, float3 rgb, float dt,
                                                  float ert)
{
    float ac = dt == 1.0f ? alpha : __fsub_rn(1.0f, ess_cuda_pow01(__fsub_rn(1.0f, alpha), dt));
    float w = __fmul_rn(__fsub_rn(1.0f, acc.a), ac);
    acc.r = __fadd_rn(acc.r, __fmul_rn(w, rgb.x));
    acc.g = __fadd_rn(acc.g, __fmul_rn(w, rgb.y));
    acc.b = __fadd_rn(acc.b, __fmul_rn(w, rgb.z));
    acc.a = __fadd_rn(acc.a, w);
    return acc.a >= ert;
}

/* What the sample loop needs besides the sampler and the TF source. */
struct ess_cuda_march {
    ess_tf_lut lut;
    const float4 *tf;
    float dt, ert;
};

/* Samples k in [k0, k1) of the ray's lattice; positions from k (never
 * incremented), so every traversal takes bitwise the same samples. Counts
 * each evaluated sample into n; returns 1 when the ray terminated. */
template <class S, class TF>
__device__ __forceinline__ int ess_cuda_march_range(const S &sample, const TF &tf, const ess_cuda_march &m,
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
        ess_tf_sample ts = tf.alpha(v);
        if (!(ts.alpha > 0.0f)) continue;
        if (ess_cuda_composite(acc, ts.alpha, tf.rgb(ts), m.dt, m.ert)) return 1;
    }
    return 0;
}

/* The macro-cell grid as the DDA sees it. */
struct ess_cuda_grid_view {
    const uint8_t *visible;
    int cells[3];
    float cell;          /* edge in voxels */
    int32_t join_gap;    /* ess_hybrid_join_gap (the hybrid's walks) */
};

/* Grid traversal (doc/PARALLEL-WORK.md): the ray is cut at the cell planes into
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
    int cell, step, top;
    float tnext, o, d;
};

/* The plane crossing of axis x's current cell (toward its step), computed
 * from the index as (plane - o) / d, the OpenMP backend's arithmetic. */
__device__ __forceinline__ float ess_cuda_dda_plane(const ess_cuda_dda_axis &x, float C)
{
    float plane = __fmul_rn((float)(x.step > 0 ? x.cell + 1 : x.cell), C);
    return __fdiv_rn(__fsub_rn(plane, x.o), x.d);
}

__device__ __forceinline__ ess_cuda_dda_axis ess_cuda_dda_init(float o, float d, float t0, float C,
                                                              int cells)
{
    ess_cuda_dda_axis x;
    float p = __fadd_rn(o, __fmul_rn(d, t0));
    int c = (int)floorf(__fdiv_rn(p, C));
    x.top = cells - 1;
    x.cell = c < 0 ? 0 : (c > x.top ? x.top : c);
    x.o = o;
    x.d = d;
    x.step = d > 0.0f ? 1 : (d < 0.0f ? -1 : 0);
    x.tnext = x.step ? ess_cuda_dda_plane(x, C) : __int_as_float(0x7f800000);
    return x;
}

/* Moves axis x to its next cell; when rounding put the exit plane before
 * t1 and there is no next cell, the rest of the ray stays in this one. */
__device__ __forceinline__ void ess_cuda_dda_advance(ess_cuda_dda_axis &x, float C)
{
    int nc = x.cell + x.step;
    if (nc < 0 || nc > x.top) {
        x.tnext = __int_as_float(0x7f800000);
        return;
    }
    x.cell = nc;
    x.tnext = ess_cuda_dda_plane(x, C);
}

/* One step of a walk through the cells (the OpenMP backend's walk_cells,
 * step for step): the current cell's segment [ta, tb), tb = min(next
 * plane, t_to) and never below ta, so that neighbours share their
 * boundaries; a visible cell takes the samples [first(ta), first(tb)) of
 * the lattice from t_enter, further limited to [k_lo, k_hi). Then on to
 * the next cell, unless the walk reached t_to (*done). The segments tile
 * the samples of the walk, so skipping only drops samples of cells whose
 * whole halo range has alpha 0, and CPU and GPU take the same samples. The
 * three axes are separate variables: an array indexed by the chosen axis
 * would live in local memory. Returns 1 when the ray terminated. */
template <class S, class TF>
__device__ __forceinline__ int ess_cuda_cell_step(const S &sample, const TF &tf, const ess_cuda_march &m,
                                                  const ess_cuda_grid_view &g, const ess_ray &r, float t_enter,
                                                  ess_cuda_dda_axis &X, ess_cuda_dda_axis &Y, ess_cuda_dda_axis &Z,
                                                  float &ta, float t_to, int32_t k_lo, int32_t k_hi,
                                                  ess_cuda_acc &acc, uint32_t &n, bool &done)
{
    const float C = g.cell;
    /* The OpenMP backend's choice, ties included. */
    int ax = X.tnext < Y.tnext ? (X.tnext < Z.tnext ? 0 : 2) : (Y.tnext < Z.tnext ? 1 : 2);
    float tn = ax == 0 ? X.tnext : (ax == 1 ? Y.tnext : Z.tnext);
    float tb = tn < t_to ? tn : t_to;
    if (tb < ta) tb = ta;
    /* Lattice indices only where samples are taken: first() is a pure
     * function of the boundary, so skipped cells need no division. */
    if (__ldg(g.visible + ((size_t)Z.cell * (size_t)g.cells[1] + (size_t)Y.cell) * (size_t)g.cells[0] +
              (size_t)X.cell)) {
        int32_t k0 = ess_lattice_first(ta, t_enter, m.dt), k1 = ess_lattice_first(tb, t_enter, m.dt);
        k0 = k0 < k_lo ? k_lo : k0;
        k1 = k1 > k_hi ? k_hi : k1;
        if (k1 > k0 && ess_cuda_march_range(sample, tf, m, r, t_enter, k0, k1, acc, n)) return 1;
    }
    done = tb >= t_to;
    if (done) return 0;
    ta = tb;
    if (ax == 0) ess_cuda_dda_advance(X, C);
    else if (ax == 1) ess_cuda_dda_advance(Y, C);
    else ess_cuda_dda_advance(Z, C);
    return 0;
}

/* The OpenMP backend's walk_cells, step for step: the ray from t_from to
 * t_to is cut at the cell planes into segments [ta, tb) whose boundaries
 * neighbours share (tb = min(plane, t_to), never below ta); visible cells
 * take the samples [first(ta), first(tb)) of the lattice from t_enter,
 * further limited to [k_lo, k_hi) (the hybrid walks the cells inside one
 * tree leaf at a time). The segments tile the samples of [t_from, t_to), so
 * skipping only drops samples of cells whose whole halo range has alpha 0,
 * and CPU and GPU take the same samples. The three axes are separate
 * variables: an array indexed by the chosen axis would live in local
 * memory. Returns 1 when the ray terminated. Its loop body is
 * ess_cuda_cell_step's, written out: through that function nvcc gives the
 * grid kernel other code and the lane walk's hybrid 57 registers instead of
 * 55 (one occupancy step down), and neither was measured that way. */
template <class S, class TF>
__device__ __forceinline__ int ess_cuda_walk_cells(const S &sample, const TF &tf, const ess_cuda_march &m,
                                                   const ess_cuda_grid_view &g, const ess_ray &r, float t_enter,
                                                   float t_from, float t_to, int32_t k_lo, int32_t k_hi,
                                                   ess_cuda_acc &acc, uint32_t &n)
{
    const float C = g.cell;
    ess_cuda_dda_axis X = ess_cuda_dda_init(r.o[0], r.d[0], t_from, C, g.cells[0]);
    ess_cuda_dda_axis Y = ess_cuda_dda_init(r.o[1], r.d[1], t_from, C, g.cells[1]);
    ess_cuda_dda_axis Z = ess_cuda_dda_init(r.o[2], r.d[2], t_from, C, g.cells[2]);
    const size_t sy = (size_t)g.cells[0], sz = sy * (size_t)g.cells[1];
    float ta = t_from;
    for (;;) {
        /* The OpenMP backend's choice, ties included. */
        int ax = X.tnext < Y.tnext ? (X.tnext < Z.tnext ? 0 : 2) : (Y.tnext < Z.tnext ? 1 : 2);
        float tn = ax == 0 ? X.tnext : (ax == 1 ? Y.tnext : Z.tnext);
        float tb = tn < t_to ? tn : t_to;
        if (tb < ta) tb = ta;
        /* Lattice indices only where samples are taken: first() is a pure
         * function of the boundary, so skipped cells need no division. */
        if (__ldg(g.visible + (size_t)Z.cell * sz + (size_t)Y.cell * sy + (size_t)X.cell)) {
            int32_t k0 = ess_lattice_first(ta, t_enter, m.dt), k1 = ess_lattice_first(tb, t_enter, m.dt);
            k0 = k0 < k_lo ? k_lo : k0;
            k1 = k1 > k_hi ? k_hi : k1;
            if (k1 > k0 && ess_cuda_march_range(sample, tf, m, r, t_enter, k0, k1, acc, n)) return 1;
        }
        if (tb >= t_to) return 0;
        ta = tb;
        if (ax == 0) ess_cuda_dda_advance(X, C);
        else if (ax == 1) ess_cuda_dda_advance(Y, C);
        else ess_cuda_dda_advance(Z, C);
    }
}

/* A hybrid leaf's part of a ray: the walk from `from` to `to`, samples
 * [k_lo, k_hi); k_lo < 0 marks none (the end of a ray's spans). */
struct ess_cuda_span {
    float from, to;
    int32_t k_lo, k_hi;
};

/* The span of a leaf the traversal gave (slab interval [ta, tb], new
 * samples [k0, k1)): the interval widened by eps and clipped to the
 * volume's [t0, t1] (src/backend_omp/render.c's trace_tree with a grid). */
__device__ __forceinline__ ess_cuda_span ess_cuda_leaf_span(float ta, float tb, float eps, float t0, float t1,
                                                          int32_t k0, int32_t k1)
{
    const float ea = __fsub_rn(ta, eps), eb = __fadd_rn(tb, eps);
    return ess_cuda_span{ea > t0 ? ea : t0, eb < t1 ? eb : t1, k0, k1};
}

/* Extends span s (k_lo < 0: none) by the ray's next leaf when that leaf's
 * samples begin at most `gap` lattice steps after s's end
 * (ess_hybrid_join_gap): the two are then walked as one, as the OpenMP
 * backend does. Returns whether it did. */
__device__ __forceinline__ bool ess_cuda_span_join(ess_cuda_span &s, const ess_cuda_span &next, int32_t gap)
{
    if (s.k_lo < 0 || next.k_lo - s.k_hi > gap) return false;
    if (next.to > s.to) s.to = next.to;
    s.k_hi = next.k_hi;
    return true;
}

/* The hybrid's lane and warp walks (tree.cuh) hand it a ray's leaves one
 * by one: the walk of a leaf waits in `pend` (k_lo < 0: none) for the next
 * leaf, which may join it; a leaf that does not starts the next walk once
 * the pending one is walked. Returns 1 when the ray terminated (nothing is
 * pending then). ess_cuda_leaf_flush walks the last one. */
template <class S, class TF>
__device__ __forceinline__ int ess_cuda_leaf_walk(const S &sample, const TF &tf, const ess_cuda_march &m,
                                                  const ess_cuda_grid_view &g, const ess_ray &r, float t_enter,
                                                  ess_cuda_span &pend, const ess_cuda_span &leaf, ess_cuda_acc &acc,
                                                  uint32_t &n)
{
    if (ess_cuda_span_join(pend, leaf, g.join_gap)) return 0;
    const int ended = pend.k_lo >= 0 && ess_cuda_walk_cells(sample, tf, m, g, r, t_enter, pend.from, pend.to,
                                                           pend.k_lo, pend.k_hi, acc, n);
    pend = leaf;
    if (ended) pend.k_lo = -1;
    return ended;
}

template <class S, class TF>
__device__ __forceinline__ void ess_cuda_leaf_flush(const S &sample, const TF &tf, const ess_cuda_march &m,
                                                    const ess_cuda_grid_view &g, const ess_ray &r, float t_enter,
                                                    const ess_cuda_span &pend, ess_cuda_acc &acc, uint32_t &n)
{
    if (pend.k_lo >= 0) ess_cuda_walk_cells(sample, tf, m, g, r, t_enter, pend.from, pend.to, pend.k_lo, pend.k_hi, acc, n);
}

/* The span walk's collection of a ray's leaves: leaf joins the last span
 * or becomes the next one (spans has room: see ESS_CUDA_SPANS). */
__device__ __forceinline__ void ess_cuda_span_add(ess_cuda_span *spans, int &count, const ess_cuda_span &leaf,
                                                  int32_t gap)
{
    if (!(count && ess_cuda_span_join(spans[count - 1], leaf, gap))) spans[count++] = leaf;
}

/* The most leaves the span walk takes (render.cu uses it for trees of at
 * most 2 * ESS_CUDA_SPANS - 1 nodes: a traversal reaches each leaf once). */
#define ESS_CUDA_SPANS 32

/* The walks of the spans before the end mark (at least one) one after
 * another, as one loop through the cells that starts afresh at each span:
 * the samples of a walk_cells per span, but a lane that finishes its span
 * goes on to the next one in the same iteration, rather than waiting at
 * the end of a nested loop for the warp's other lanes to finish theirs.
 * Returns 1 when the ray terminated. */
template <class S, class TF>
__device__ __forceinline__ int ess_cuda_walk_spans(const S &sample, const TF &tf, const ess_cuda_march &m,
                                                   const ess_cuda_grid_view &g, const ess_ray &r, float t_enter,
                                                   const ess_cuda_span *spans, ess_cuda_acc &acc, uint32_t &n)
{
    const float C = g.cell;
    ess_cuda_span s = *spans;
    ess_cuda_dda_axis X = ess_cuda_dda_init(r.o[0], r.d[0], s.from, C, g.cells[0]);
    ess_cuda_dda_axis Y = ess_cuda_dda_init(r.o[1], r.d[1], s.from, C, g.cells[1]);
    ess_cuda_dda_axis Z = ess_cuda_dda_init(r.o[2], r.d[2], s.from, C, g.cells[2]);
    float ta = s.from;
    for (;;) {
        bool done = false;
        if (ess_cuda_cell_step(sample, tf, m, g, r, t_enter, X, Y, Z, ta, s.to, s.k_lo, s.k_hi, acc, n, done))
            return 1;
        if (!done) continue;
        s = *++spans;
        if (s.k_lo < 0) return 0;
        X = ess_cuda_dda_init(r.o[0], r.d[0], s.from, C, g.cells[0]);
        Y = ess_cuda_dda_init(r.o[1], r.d[1], s.from, C, g.cells[1]);
        Z = ess_cuda_dda_init(r.o[2], r.d[2], s.from, C, g.cells[2]);
        ta = s.from;
    }
}

/* Grid traversal: the OpenMP backend's trace_grid, the whole ray through
 * the cells. */
template <class S, class TF>
__device__ __forceinline__ void ess_cuda_march_grid(const S &sample, const TF &tf, const ess_cuda_march &m,
                                                    const ess_cuda_grid_view &g, const ess_ray &r,
                                                    float t0, float t1, ess_cuda_acc &acc, uint32_t &n)
{
    ess_cuda_walk_cells(sample, tf, m, g, r, t0, t0, t1, 0, INT32_MAX, acc, n);
}

#endif
