/* cuda_warp_union: what a warp's union of 15 slot boxes (90 ints) costs,
 * four ways (not part of essbench; bench/RESULTS.md, twelfth session,
 * call L): kd_warp.cuh's kp_warp_slots (90 __reduce_*_sync), a transposing
 * shuffle butterfly with its gather, and shared-memory atomics from 32 or
 * from 2 lanes of one cell each; then the latencies of a dependent __ldcg,
 * an atomicAdd and a store with __threadfence. Cycles per repetition
 * (clock64) over one block of 8 warps an SM (and one warp an SM for the
 * reductions), median, min and max over the warps.
 * Build and run: nvcc -O3 -std=c++17 -Iinclude -Isrc/backend_cuda -arch=sm_90
 *   -o /tmp/wu bench/cuda_warp_union.cu && /tmp/wu */
#include "kd_warp.cuh"
#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <vector>
#define REPS 64
__device__ int sink; /* keeps the results live */
/* A warp's result: acc kept live, the warp's cycles into out (lane 0). */
__device__ __forceinline__ void report(int acc, long long cycles, long long *out) {
    if (acc == 0x12345)
        sink = acc;
    if ((threadIdx.x & 31) == 0)
        out[blockIdx.x * 8 + (threadIdx.x >> 5)] = cycles;
}
__device__ __forceinline__ int sum96(const int *v) {
    int acc = 0;
    for (int k = 0; k < 96; k++)
        acc += v[k];
    return acc;
}
// A: kd_warp.cuh's kp_warp_slots, 90 warp reductions, REPS times
__global__ void __launch_bounds__(256, 1) kA(long long *out, int seed) {
    ess_kd_box s[15];
    unsigned lane = threadIdx.x & 31;
    for (int t = 0; t < 15; t++)
        for (int a = 0; a < 3; a++) {
            s[t].lo[a] = (lane * 7 + t * 3 + a + seed) & 1023;
            s[t].hi[a] = s[t].lo[a] + lane;
        }
    long long t0 = clock64();
    for (int r = 0; r < REPS; r++) {
        kp_warp_slots(s);
#pragma unroll
        for (int t = 0; t < 15; t++)
            s[t].lo[t % 3] += (int)(lane & r);
    }
    long long t1 = clock64();
    int acc = 0;
    for (int t = 0; t < 15; t++)
        for (int a = 0; a < 3; a++)
            acc += s[t].lo[a] ^ s[t].hi[a];
    report(acc, t1 - t0, out);
}
// transposed butterfly on 96 mins (hi stored negated), then all-gather
template <int N, int O> __device__ __forceinline__ void tstep(int *v, unsigned lane) {
    const bool b = lane & O;
#pragma unroll
    for (int j = 0; j < N / 2; j++) {
        int send = b ? v[j] : v[N / 2 + j];
        int keep = b ? v[N / 2 + j] : v[j];
        int recv = __shfl_xor_sync(KD_FULL, send, O);
        v[j] = min(keep, recv);
    }
}
template <int N, int O> __device__ __forceinline__ void gstep(int *v, unsigned lane) { // v[0..N/2) -> v[0..N)
    const bool b = lane & O;
#pragma unroll
    for (int j = N / 2 - 1; j >= 0; j--) {
        int other = __shfl_xor_sync(KD_FULL, v[j], O);
        int mine = v[j];
        v[j] = b ? other : mine;
        v[N / 2 + j] = b ? mine : other;
    }
}
__global__ void __launch_bounds__(256, 1) kB(long long *out, int seed) {
    int v[96];
    unsigned lane = threadIdx.x & 31;
    for (int k = 0; k < 96; k++)
        v[k] = (lane * 7 + k * 3 + seed) & 1023;
    long long t0 = clock64();
    for (int r = 0; r < REPS; r++) {
        tstep<96, 16>(v, lane);
        tstep<48, 8>(v, lane);
        tstep<24, 4>(v, lane);
        tstep<12, 2>(v, lane);
        tstep<6, 1>(v, lane);
        gstep<6, 1>(v, lane);
        gstep<12, 2>(v, lane);
        gstep<24, 4>(v, lane);
        gstep<48, 8>(v, lane);
        gstep<96, 16>(v, lane);
#pragma unroll
        for (int k = 0; k < 96; k++)
            v[k] += (int)(lane & r & k);
    }
    long long t1 = clock64();
    report(sum96(v), t1 - t0, out);
}
// shared-memory atomics: ACT active lanes each with one cell folding into 3 axes x 6 coords
template <int ACT> __global__ void __launch_bounds__(256, 1) kC(long long *out, int seed) {
    __shared__ int sm[8][96];
    unsigned lane = threadIdx.x & 31, w = threadIdx.x >> 5;
    int box[6];
    for (int a = 0; a < 6; a++)
        box[a] = (lane * 5 + a + seed) & 1023;
    int v[96];
    for (int k = 0; k < 96; k++)
        v[k] = 0;
    long long t0 = clock64();
    for (int r = 0; r < REPS; r++) {
        for (int k = lane; k < 96; k += 32)
            sm[w][k] = INT32_MAX;
        __syncwarp();
        if ((int)lane < ACT) {
#pragma unroll
            for (int a = 0; a < 3; a++) {
                int sl = (box[a] + r) % 5;
                int *p = &sm[w][(a * 5 + sl) * 6];
#pragma unroll
                for (int c = 0; c < 6; c++)
                    atomicMin(p + c, box[c] ^ r);
            }
        }
        __syncwarp();
        const int4 *q = (const int4 *)sm[w];
#pragma unroll
        for (int k = 0; k < 24; k++) {
            int4 x = q[k];
            v[4 * k] += x.x;
            v[4 * k + 1] += x.y;
            v[4 * k + 2] += x.z;
            v[4 * k + 3] += x.w;
        }
        __syncwarp();
    }
    long long t1 = clock64();
    report(sum96(v), t1 - t0, out);
}
// latencies: dependent __ldcg chain, atomicAdd round trips, __threadfence
__global__ void kL(unsigned *buf, long long *out) {
    if (threadIdx.x)
        return;
    unsigned i = 0;
    long long t0 = clock64();
    for (int r = 0; r < 256; r++)
        i = __ldcg(buf + ((i + r * 4099) & 0xffff));
    long long t1 = clock64();
    unsigned s = 0;
    for (int r = 0; r < 256; r++)
        s += atomicAdd(buf + 0x20000 + (s & 1), 1u);
    long long t2 = clock64();
    for (int r = 0; r < 256; r++) {
        buf[0x30000 + r] = r;
        __threadfence();
    }
    long long t3 = clock64();
    out[0] = (t1 - t0) / 256;
    out[1] = (t2 - t1) / 256;
    out[2] = (t3 - t2) / 256;
    out[3] = i + s;
}
static void report(const char *name, std::vector<long long> &h, int warps) {
    std::vector<long long> v(h.begin(), h.begin() + warps);
    std::sort(v.begin(), v.end());
    printf("%-28s cycles/rep median %.0f min %.0f max %.0f\n", name, v[v.size() / 2] / (double)REPS,
           v[0] / (double)REPS, v.back() / (double)REPS);
}
int main() {
    int sms;
    cudaDeviceGetAttribute(&sms, cudaDevAttrMultiProcessorCount, 0);
    int clk;
    cudaDeviceGetAttribute(&clk, cudaDevAttrClockRate, 0);
    printf("SMs %d clock %d kHz\n", sms, clk);
    long long *d;
    cudaMalloc(&d, sms * 8 * sizeof(long long));
    std::vector<long long> h(sms * 8);
    for (int pass = 0; pass < 2; pass++) {
        kA<<<sms, 256>>>(d, pass);
        cudaMemcpy(h.data(), d, h.size() * 8, cudaMemcpyDeviceToHost);
        report("A redux x90 (8 warps/SM)", h, sms * 8);
        kA<<<sms, 32>>>(d, pass);
        cudaMemcpy(h.data(), d, h.size() * 8, cudaMemcpyDeviceToHost);
        {
            std::vector<long long> v;
            for (int b = 0; b < sms; b++)
                v.push_back(h[b * 8]);
            report("A redux x90 (1 warp/SM)", v, sms);
        }
        kB<<<sms, 256>>>(d, pass);
        cudaMemcpy(h.data(), d, h.size() * 8, cudaMemcpyDeviceToHost);
        report("B butterfly+gather 96", h, sms * 8);
        kC<32><<<sms, 256>>>(d, pass);
        cudaMemcpy(h.data(), d, h.size() * 8, cudaMemcpyDeviceToHost);
        report("C smem atomics 32 cells", h, sms * 8);
        kC<2><<<sms, 256>>>(d, pass);
        cudaMemcpy(h.data(), d, h.size() * 8, cudaMemcpyDeviceToHost);
        report("C smem atomics 2 cells", h, sms * 8);
    }
    unsigned *buf;
    cudaMalloc(&buf, 1 << 20);
    cudaMemset(buf, 0, 1 << 20);
    long long *o;
    cudaMalloc(&o, 64);
    kL<<<1, 32>>>(buf, o);
    long long ho[4];
    cudaMemcpy(ho, o, 32, cudaMemcpyDeviceToHost);
    printf("latency cycles: ldcg chain %lld, atomicAdd %lld, store+threadfence %lld\n", ho[0], ho[1], ho[2]);
    cudaError_t e = cudaDeviceSynchronize();
    printf("status %s\n", cudaGetErrorString(e));
    return 0;
}
