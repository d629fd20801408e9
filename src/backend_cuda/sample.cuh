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

/* Voxel (x, y, z) with in-range integer coordinates. Kernels that read the
 * same (x, y) in many planes use plane()/in_plane()/get(): the 64-bit
 * address arithmetic is then done once per plane, not once per load. */
/* The pitched linear copy (backend.cuh: rows of `pitch` elements, voxel x
 * at element 4 + x). */
template <typename T> struct ess_linear_reader {
    const T *p;
    int pitch, dy;
    typedef const T *plane_t;
    __device__ __forceinline__ T at(int x, int y, int z) const
    {
        return __ldg(p + ((size_t)z * (size_t)dy + (size_t)y) * (size_t)pitch + 4u + (size_t)x);
    }
    __device__ __forceinline__ plane_t plane(int z) const { return p + (size_t)z * (size_t)dy * (size_t)pitch; }
    __device__ __forceinline__ size_t in_plane(int x, int y) const
    {
        return (size_t)y * (size_t)pitch + 4u + (size_t)x;
    }
    __device__ __forceinline__ T get(plane_t pl, size_t off, int, int) const { return __ldg(pl + off); }
};

template <typename T> struct ess_texture_reader {
    cudaTextureObject_t t;
    typedef float plane_t;
    __device__ __forceinline__ T at(int x, int y, int z) const
    {
        return tex3D<T>(t, (float)x + 0.5f, (float)y + 0.5f, (float)z + 0.5f);
    }
    __device__ __forceinline__ plane_t plane(int z) const { return (float)z + 0.5f; }
    __device__ __forceinline__ size_t in_plane(int, int) const { return 0; }
    __device__ __forceinline__ T get(plane_t z, size_t, int x, int y) const
    {
        return tex3D<T>(t, (float)x + 0.5f, (float)y + 0.5f, z);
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

/* --filter sw: eight point fetches and float weights, exactly the OpenMP
 * backend's trilinear (src/backend_omp/render.c): x = p - 1/2, floor as
 * (int)(x + 1) - 1 (x > -1 inside the box), clamp-to-edge corners, lerp x,
 * then y, then z; a NaN result (any NaN corner) is returned as NaN and shows
 * nothing, as the hardware filter's does; otherwise the value is clamped
 * into the corners' [min, max] (rounding can step outside it, and the
 * classification's proof holds per sample only inside it). */
__device__ __forceinline__ float ess_min2(float a, float b) { return a < b ? a : b; }
__device__ __forceinline__ float ess_max2(float a, float b) { return a > b ? a : b; }

template <typename T> struct ess_sampler_sw {
    cudaTextureObject_t t;
    int dim[3];

    __device__ __forceinline__ float fetch(int x, int y, int z) const
    {
        return (float)tex3D<T>(t, (float)x + 0.5f, (float)y + 0.5f, (float)z + 0.5f);
    }

    __device__ __forceinline__ float operator()(float px, float py, float pz) const
    {
        const float p[3] = {__fsub_rn(px, 0.5f), __fsub_rn(py, 0.5f), __fsub_rn(pz, 0.5f)};
        float f[3];
        int i0[3], i1[3];
#pragma unroll
        for (int a = 0; a < 3; a++) {
            int i = (int)__fadd_rn(p[a], 1.0f) - 1;
            f[a] = __fsub_rn(p[a], (float)i);
            int top = dim[a] - 1;
            i0[a] = i < 0 ? 0 : (i > top ? top : i);
            i1[a] = i + 1 < 0 ? 0 : (i + 1 > top ? top : i + 1);
        }
        float v000 = fetch(i0[0], i0[1], i0[2]), v100 = fetch(i1[0], i0[1], i0[2]);
        float v010 = fetch(i0[0], i1[1], i0[2]), v110 = fetch(i1[0], i1[1], i0[2]);
        float v001 = fetch(i0[0], i0[1], i1[2]), v101 = fetch(i1[0], i0[1], i1[2]);
        float v011 = fetch(i0[0], i1[1], i1[2]), v111 = fetch(i1[0], i1[1], i1[2]);
        float a00 = ess_lerp_rn(v000, v100, f[0]), a10 = ess_lerp_rn(v010, v110, f[0]);
        float a01 = ess_lerp_rn(v001, v101, f[0]), a11 = ess_lerp_rn(v011, v111, f[0]);
        float b0 = ess_lerp_rn(a00, a10, f[1]), b1 = ess_lerp_rn(a01, a11, f[1]);
        float s = ess_lerp_rn(b0, b1, f[2]);
        if (s != s) return s;
        float mn = ess_min2(ess_min2(ess_min2(v000, v100), ess_min2(v010, v110)),
                            ess_min2(ess_min2(v001, v101), ess_min2(v011, v111)));
        float mx = ess_max2(ess_max2(ess_max2(v000, v100), ess_max2(v010, v110)),
                            ess_max2(ess_max2(v001, v101), ess_max2(v011, v111)));
        return s < mn ? mn : (s > mx ? mx : s);
    }
};

/* TF lookup (doc/PARALLEL-WORK.md): entry i = floor(pos) capped at entries-2,
 * each channel lerped with f = pos - i; alpha first, since most samples of
 * a sparse volume stop there (their colour is never needed). Straight
 * colour, alpha per one-voxel step. Two sources of the same numbers:
 *   ess_tf_global  both entries as float4 from global memory (any size);
 *   ess_tf_shared  alpha pairs (a[i], a[i+1]) from shared memory, colour
 *                  from global only where alpha > 0: in empty space the
 *                  lookup then stays off the L1/texture path that the
 *                  volume fetches need. */
struct ess_tf_sample {
    float4 e0, e1;   /* ess_tf_global: the two entries */
    uint32_t i;
    float f, alpha;
};

__device__ __forceinline__ void ess_tf_locate(const ess_tf_lut &l, float v, uint32_t &i, float &f)
{
    float pos = ess_tf_pos(&l, v);
    i = (uint32_t)pos;
    if (i > l.entries - 2u) i = l.entries - 2u;
    f = __fsub_rn(pos, (float)i);
}

struct ess_tf_global {
    ess_tf_lut lut;
    const float4 *tab;
    __device__ __forceinline__ ess_tf_sample alpha(float v) const
    {
        ess_tf_sample s;
        ess_tf_locate(lut, v, s.i, s.f);
        s.e0 = __ldg(tab + s.i);
        s.e1 = __ldg(tab + s.i + 1);
        s.alpha = ess_lerp_rn(s.e0.w, s.e1.w, s.f);
        return s;
    }
    __device__ __forceinline__ float3 rgb(const ess_tf_sample &s) const
    {
        return make_float3(ess_lerp_rn(s.e0.x, s.e1.x, s.f), ess_lerp_rn(s.e0.y, s.e1.y, s.f),
                           ess_lerp_rn(s.e0.z, s.e1.z, s.f));
    }
};

struct ess_tf_shared {
    ess_tf_lut lut;
    const float4 *tab;
    const float2 *pairs;   /* shared: pairs[i] = (alpha[i], alpha[i+1]) */
    __device__ __forceinline__ ess_tf_sample alpha(float v) const
    {
        ess_tf_sample s;
        ess_tf_locate(lut, v, s.i, s.f);
        float2 a = pairs[s.i];
        s.alpha = ess_lerp_rn(a.x, a.y, s.f);
        return s;
    }
    __device__ __forceinline__ float3 rgb(const ess_tf_sample &s) const
    {
        float4 e0 = __ldg(tab + s.i), e1 = __ldg(tab + s.i + 1);
        return make_float3(ess_lerp_rn(e0.x, e1.x, s.f), ess_lerp_rn(e0.y, e1.y, s.f),
                           ess_lerp_rn(e0.z, e1.z, s.f));
    }
};

/* The largest table ess_tf_shared takes: (entries-1) pairs of 8 bytes. */
#define ESS_TF_SHARED_MAX_ENTRIES 4097u

/* Fills the block's shared alpha pairs (all threads; then a barrier). */
__device__ __forceinline__ void ess_tf_shared_fill(float2 *pairs, const ess_tf_lut &l, const float4 *tab,
                                                   int tid, int nthreads)
{
    for (uint32_t i = (uint32_t)tid; i + 1u < l.entries; i += (uint32_t)nthreads)
        pairs[i] = make_float2(__ldg(&tab[i].w), __ldg(&tab[i + 1].w));
    __syncthreads();
}

#endif
