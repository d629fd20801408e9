/* Device-side access to the volume: the readers that classification and the
 * range build use, and the two samplers of the renderer (also used by
 * bench/dense_march.cu, so the microbenchmark measures the production code).
 *
 * Exact arithmetic: nvcc contracts a*b+c into one FMA by default, which the
 * CPU build (x86-64 baseline, no FMA) never does. Where the CPU's float
 * arithmetic is specified (software trilinear, TF lerp, compositing, sample
 * positions) these helpers spell each operation with the _rn intrinsics,
 * which are never contracted, so the GPU computes bit for bit what the CPU
 * computes. */
#ifndef ESSBENCH_CUDA_SAMPLE_CUH
#define ESSBENCH_CUDA_SAMPLE_CUH

#include <cuda_runtime.h>
#include <stdint.h>

#include "essbench/classify.h"

__device__ __forceinline__ float ess_lerp_rn(float a, float b, float t)
{
    return __fadd_rn(a, __fmul_rn(t, __fsub_rn(b, a)));
}

/* min/max that ignore NaN (fminf/fmaxf semantics) for floats, plain for the
 * integer element types. */
template <typename T> __device__ __forceinline__ T ess_vmin(T a, T b) { return b < a ? b : a; }
template <typename T> __device__ __forceinline__ T ess_vmax(T a, T b) { return b > a ? b : a; }
template <> __device__ __forceinline__ float ess_vmin<float>(float a, float b) { return fminf(a, b); }
template <> __device__ __forceinline__ float ess_vmax<float>(float a, float b) { return fmaxf(a, b); }

/* Voxel (x, y, z) with in-range integer coordinates. */
template <typename T> struct ess_linear_reader {
    const T *p;
    int dx, dy;
    __device__ __forceinline__ T at(int x, int y, int z) const
    {
        return __ldg(p + ((size_t)z * (size_t)dy + (size_t)y) * (size_t)dx + (size_t)x);
    }
};

template <typename T> struct ess_texture_reader {
    cudaTextureObject_t t;
    __device__ __forceinline__ T at(int x, int y, int z) const
    {
        return tex3D<T>(t, (float)x + 0.5f, (float)y + 0.5f, (float)z + 0.5f);
    }
};

/* --filter hw: one fetch, hardware trilinear with 9-bit weights on the
 * normalised texture, scaled back to data units. */
struct ess_sampler_hw {
    cudaTextureObject_t t;
    float scale;
    __device__ __forceinline__ float operator()(float px, float py, float pz) const
    {
        return tex3D<float>(t, px, py, pz) * scale;
    }
};

/* --filter sw: eight point fetches and float weights, exactly the CPU's
 * trilinear (doc/HELPERS.md): x = p - 1/2, clamp-to-edge corners, lerp x,
 * then y, then z, then clamp into the corners' [min, max]. */
template <typename T> struct ess_sampler_sw {
    cudaTextureObject_t t;
    int dim[3];

    __device__ __forceinline__ float fetch(int x, int y, int z) const
    {
        return (float)tex3D<T>(t, (float)x + 0.5f, (float)y + 0.5f, (float)z + 0.5f);
    }

    __device__ __forceinline__ float operator()(float px, float py, float pz) const
    {
        float p[3] = {px, py, pz}, f[3];
        int i0[3], i1[3];
#pragma unroll
        for (int a = 0; a < 3; a++) {
            float x = __fsub_rn(p[a], 0.5f);
            float fx = floorf(x);
            f[a] = __fsub_rn(x, fx);
            int lo = (int)fx, hi = lo + 1, top = dim[a] - 1;
            i0[a] = lo < 0 ? 0 : (lo > top ? top : lo);
            i1[a] = hi < 0 ? 0 : (hi > top ? top : hi);
        }
        float c000 = fetch(i0[0], i0[1], i0[2]), c100 = fetch(i1[0], i0[1], i0[2]);
        float c010 = fetch(i0[0], i1[1], i0[2]), c110 = fetch(i1[0], i1[1], i0[2]);
        float c001 = fetch(i0[0], i0[1], i1[2]), c101 = fetch(i1[0], i0[1], i1[2]);
        float c011 = fetch(i0[0], i1[1], i1[2]), c111 = fetch(i1[0], i1[1], i1[2]);
        float c00 = ess_lerp_rn(c000, c100, f[0]), c10 = ess_lerp_rn(c010, c110, f[0]);
        float c01 = ess_lerp_rn(c001, c101, f[0]), c11 = ess_lerp_rn(c011, c111, f[0]);
        float c0 = ess_lerp_rn(c00, c10, f[1]), c1 = ess_lerp_rn(c01, c11, f[1]);
        float v = ess_lerp_rn(c0, c1, f[2]);
        float mn = fminf(fminf(fminf(c000, c100), fminf(c010, c110)),
                         fminf(fminf(c001, c101), fminf(c011, c111)));
        float mx = fmaxf(fmaxf(fmaxf(c000, c100), fmaxf(c010, c110)),
                         fmaxf(fmaxf(c001, c101), fmaxf(c011, c111)));
        return fminf(fmaxf(v, mn), mx);
    }
};

/* TF lookup (doc/HELPERS.md): entry i = floor(pos) capped at entries-2, each
 * channel lerped with f = pos - i. Straight colour, alpha per voxel step. */
__device__ __forceinline__ float4 ess_tf_lookup(const ess_tf_lut &l, const float4 *tab, float v)
{
    float pos = ess_tf_pos(&l, v);
    uint32_t i = (uint32_t)pos;
    if (i > l.entries - 2u) i = l.entries - 2u;
    float f = __fsub_rn(pos, (float)i);
    float4 e0 = __ldg(tab + i), e1 = __ldg(tab + i + 1);
    return make_float4(ess_lerp_rn(e0.x, e1.x, f), ess_lerp_rn(e0.y, e1.y, f),
                       ess_lerp_rn(e0.z, e1.z, f), ess_lerp_rn(e0.w, e1.w, f));
}

#endif
