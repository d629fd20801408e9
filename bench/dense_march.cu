/* dense_march: the hardware limit of the CUDA renderer's sample loop.
 *
 * Marches every ray of the orbit through the whole volume box, taking every
 * lattice sample with the production sampler (src/backend_cuda/sample.cuh:
 * the same ess_sampler_hw / ess_sampler_sw structs, rays and lattice as the
 * plugin's render kernel), and reports samples per second. Two modes:
 *   sample  sampler only; the values are summed so nothing is optimised away
 *   tf0     sampler plus the plugin's TF lookup from global memory, on a TF
 *           whose alpha is zero everywhere (the per-sample cost of empty
 *           space in the naive renderer, without compositing)
 *   tf0s    the same with the alpha pairs in shared memory (ess_tf_shared)
 * The volume is N^3 uint8 filled on the device with a hash (not zeros: a
 * constant volume would flatter the texture cache no more than real data,
 * but zeros hide indexing mistakes).
 *
 * Build (bench/gpu.sh does this):
 *   nvcc -O3 -std=c++17 -Iinclude -arch=sm_90 bench/dense_march.cu \
 *        build/obj/core/orbit.o -o build/dense_march
 * Run: build/dense_march N [WxH] [frames] [hw|sw] [step] [sample|tf0|tf0s] */
#include <type_traits>
#include <cuda_runtime.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

extern "C" {
#include "essbench/camera.h"
}
#include "../src/backend_cuda/render.cuh"

#define CHECK(call)                                                                          \
    do {                                                                                     \
        cudaError_t e_ = (call);                                                             \
        if (e_ != cudaSuccess) {                                                             \
            fprintf(stderr, "dense_march: %s: %s\n", #call, cudaGetErrorString(e_));         \
            exit(5);                                                                         \
        }                                                                                    \
    } while (0)

__global__ void fill_kernel(uint8_t *v, uint64_t n)
{
    for (uint64_t i = (uint64_t)blockIdx.x * blockDim.x + threadIdx.x; i < n;
         i += (uint64_t)gridDim.x * blockDim.x) {
        uint64_t z = i * 0x9E3779B97F4A7C15ull;
        z ^= z >> 29;
        v[i] = (uint8_t)(z >> 17);
    }
}

/* The same block shape and pixel mapping as the plugin's render kernel. */
#define BX 16
#define BY 8

template <class S, int TF>
__global__ void __launch_bounds__(BX * BY) march_kernel(S sample, ess_camera cam, ess_cuda_march m,
                                                        float *out, unsigned long long *samples)
{
    extern __shared__ float2 pairs[];
    const int lane = threadIdx.x & 31, warp = threadIdx.x >> 5;
    typename std::conditional<TF == 2, ess_tf_shared, ess_tf_global>::type tf;
    tf.lut = m.lut;
    tf.tab = m.tf;
    if constexpr (TF == 2) {
        ess_tf_shared_fill(pairs, m.lut, m.tf, threadIdx.x, blockDim.x);
        tf.pairs = pairs;
    }
    const uint32_t px = blockIdx.x * BX + (warp & 1) * 8 + (lane & 7);
    const uint32_t py = blockIdx.y * BY + (warp >> 1) * 4 + (lane >> 3);
    uint32_t n = 0;
    if (px < cam.width && py < cam.height) {
        ess_ray r = ess_cuda_ray(cam, px, py);
        const float lo[3] = {0.0f, 0.0f, 0.0f};
        float t0, t1, acc = 0.0f;
        if (ess_ray_box(&r, lo, cam.dims, &t0, &t1)) {
            int32_t k1 = ess_lattice_first(t1, t0, m.dt);
            for (int32_t k = 0; k < k1; k++) {
                float t = ess_cuda_lattice_t(k, t0, m.dt);
                float v = sample(__fadd_rn(r.o[0], __fmul_rn(r.d[0], t)), __fadd_rn(r.o[1], __fmul_rn(r.d[1], t)),
                                 __fadd_rn(r.o[2], __fmul_rn(r.d[2], t)));
                n++;
                if (TF) {
                    if (v != v) continue;
                    ess_tf_sample ts = tf.alpha(v);
                    if (ts.alpha > 0.0f) acc += ts.alpha;   /* never: alpha is 0 */
                } else {
                    acc += v;
                }
            }
        }
        out[(size_t)py * cam.width + px] = acc;
    }
    unsigned long long s = n;
#pragma unroll
    for (int off = 16; off > 0; off >>= 1) s += __shfl_xor_sync(0xffffffffu, s, off);
    if (lane == 0 && s) atomicAdd(samples, s);
}

template <class S>
static void run(const S &s, int tf, const char *label, uint32_t N, uint32_t W, uint32_t H, uint32_t frames,
                float step, const ess_cuda_march &m)
{
    float *d_out;
    unsigned long long *d_n;
    CHECK(cudaMalloc(&d_out, (size_t)W * H * sizeof(float)));
    CHECK(cudaMalloc(&d_n, sizeof *d_n));
    uint64_t dims[3] = {N, N, N};
    double sp[3] = {1.0, 1.0, 1.0};
    cudaEvent_t e0, e1;
    CHECK(cudaEventCreate(&e0));
    CHECK(cudaEventCreate(&e1));
    dim3 blocks((W + BX - 1) / BX, (H + BY - 1) / BY);
    double total_ms = 0.0, best_ms = 1e30;
    unsigned long long total = 0;
    for (int f = -1; f < (int)frames; f++) {   /* frame -1: untimed warm-up */
        ess_camera cam;
        ess_camera_orbit(&cam, dims, sp, W, H, f < 0 ? 0 : (uint32_t)f, frames, 0.0);
        CHECK(cudaMemset(d_n, 0, sizeof *d_n));
        CHECK(cudaEventRecord(e0));
        size_t shm = (m.lut.entries - 1) * sizeof(float2);
        if (tf == 2) march_kernel<S, 2><<<blocks, BX * BY, shm>>>(s, cam, m, d_out, d_n);
        else if (tf == 1) march_kernel<S, 1><<<blocks, BX * BY>>>(s, cam, m, d_out, d_n);
        else march_kernel<S, 0><<<blocks, BX * BY>>>(s, cam, m, d_out, d_n);
        CHECK(cudaGetLastError());
        CHECK(cudaEventRecord(e1));
        CHECK(cudaEventSynchronize(e1));
        float ms;
        CHECK(cudaEventElapsedTime(&ms, e0, e1));
        unsigned long long n;
        CHECK(cudaMemcpy(&n, d_n, sizeof n, cudaMemcpyDeviceToHost));
        if (f >= 0) {
            total_ms += ms;
            total += n;
            if (ms < best_ms) best_ms = ms;
        }
    }
    printf("dense_march N=%u %ux%u frames=%u step=%g %s: %.1f Gsamples/s, %.3f ms/frame (best %.3f), "
           "%.0f samples/frame\n",
           N, W, H, frames, (double)step, label, (double)total / (total_ms * 1e-3) / 1e9, total_ms / frames,
           best_ms, (double)total / frames);
    CHECK(cudaFree(d_out));
    CHECK(cudaFree(d_n));
    CHECK(cudaEventDestroy(e0));
    CHECK(cudaEventDestroy(e1));
}

int main(int argc, char **argv)
{
    uint32_t N = argc > 1 ? (uint32_t)atoi(argv[1]) : 512, W = 1024, H = 1024, frames = 36;
    if (argc > 2 && sscanf(argv[2], "%ux%u", &W, &H) != 2) return 1;
    if (argc > 3) frames = (uint32_t)atoi(argv[3]);
    const char *filter = argc > 4 ? argv[4] : "hw";
    float step = argc > 5 ? (float)atof(argv[5]) : 0.5f;
    const char *mode = argc > 6 ? argv[6] : "sample";
    int tf = strcmp(mode, "tf0") == 0 ? 1 : (strcmp(mode, "tf0s") == 0 ? 2 : 0);

    uint64_t n = (uint64_t)N * N * N;
    uint8_t *lin;
    CHECK(cudaMalloc(&lin, n));
    fill_kernel<<<4096, 256>>>(lin, n);
    CHECK(cudaGetLastError());
    cudaArray_t arr;
    cudaChannelFormatDesc fd = cudaCreateChannelDesc<unsigned char>();
    CHECK(cudaMalloc3DArray(&arr, &fd, make_cudaExtent(N, N, N), 0));
    cudaMemcpy3DParms p;
    memset(&p, 0, sizeof p);
    p.srcPtr = make_cudaPitchedPtr(lin, N, N, N);
    p.dstArray = arr;
    p.extent = make_cudaExtent(N, N, N);
    p.kind = cudaMemcpyDeviceToDevice;
    CHECK(cudaMemcpy3D(&p));
    CHECK(cudaFree(lin));

    /* The plugin's two textures (src/backend_cuda/volume.cu). */
    cudaResourceDesc rd;
    memset(&rd, 0, sizeof rd);
    rd.resType = cudaResourceTypeArray;
    rd.res.array.array = arr;
    cudaTextureDesc td;
    memset(&td, 0, sizeof td);
    for (int a = 0; a < 3; a++) td.addressMode[a] = cudaAddressModeClamp;
    td.filterMode = cudaFilterModeLinear;
    td.readMode = cudaReadModeNormalizedFloat;
    cudaTextureObject_t tex_filter, tex_point;
    CHECK(cudaCreateTextureObject(&tex_filter, &rd, &td, NULL));
    td.filterMode = cudaFilterModePoint;
    td.readMode = cudaReadModeElementType;
    CHECK(cudaCreateTextureObject(&tex_point, &rd, &td, NULL));

    /* A 4096-entry TF over [0, 255] with alpha 0 everywhere. */
    const uint32_t entries = 4096;
    float4 *h_tf = (float4 *)calloc(entries, sizeof(float4)), *d_tf;
    for (uint32_t i = 0; i < entries; i++) h_tf[i] = make_float4(i / 4096.0f, 0.5f, 0.25f, 0.0f);
    CHECK(cudaMalloc(&d_tf, entries * sizeof(float4)));
    CHECK(cudaMemcpy(d_tf, h_tf, entries * sizeof(float4), cudaMemcpyHostToDevice));
    free(h_tf);
    ess_cuda_march m;
    m.lut.rgba = (const float *)d_tf;
    m.lut.entries = entries;
    m.lut.lo = 0.0f;
    m.lut.inv_step = (float)((entries - 1) / 255.0);
    m.tf = d_tf;
    m.dt = step;
    m.ert = 2.0f;

    char label[64];
    snprintf(label, sizeof label, "filter=%s mode=%s", filter, mode);
    if (strcmp(filter, "sw") == 0) {
        ess_sampler_sw<unsigned char> s = {tex_point, {(int)N, (int)N, (int)N}};
        run(s, tf, label, N, W, H, frames, step, m);
    } else {
        ess_sampler_hw s = {tex_filter, 255.0f};
        run(s, tf, label, N, W, H, frames, step, m);
    }
    CHECK(cudaDestroyTextureObject(tex_filter));
    CHECK(cudaDestroyTextureObject(tex_point));
    CHECK(cudaFreeArray(arr));
    CHECK(cudaFree(d_tf));
    return 0;
}
