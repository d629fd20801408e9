/* cuda_d2h: a device-to-host copy into freshly malloc'ed memory three ways,
 * twice over (not part of essbench; bench/RESULTS.md, tenth session, call
 * 8): the pageable copy, the buffer registered with cudaHostRegister for
 * the copy, and the copy staged through two 4 MB pinned buffers, each
 * chunk's memcpy overlapping the next chunk's copy. The figure printed as
 * "memset of fresh memory" means nothing: the compiler removes that memset
 * of a buffer freed right after.
 * Build and run: nvcc -O2 -o /tmp/d2h bench/cuda_d2h.cu && /tmp/d2h */
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <cuda_runtime.h>
static double now() { return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now().time_since_epoch()).count(); }
int main() {
    cudaStream_t s; cudaStreamCreateWithFlags(&s, cudaStreamNonBlocking);
    size_t sizes[] = {1u << 20, 14u << 20, 27u << 20};
    void *d; cudaMalloc(&d, 27u << 20); cudaMemset(d, 1, 27u << 20);
    const size_t chunk = 4u << 20;
    void *stage[2]; cudaMallocHost(&stage[0], chunk); cudaMallocHost(&stage[1], chunk);
    cudaEvent_t ev[2]; cudaEventCreate(&ev[0]); cudaEventCreate(&ev[1]);
    for (int rep = 0; rep < 2; rep++)
    for (size_t n : sizes) {
        double t[4];
        char *h = (char *)malloc(n); double a = now();
        cudaMemcpyAsync(h, d, n, cudaMemcpyDeviceToHost, s); cudaStreamSynchronize(s); t[0] = now() - a; free(h);
        h = (char *)malloc(n); a = now();
        cudaHostRegister(h, n, cudaHostRegisterDefault); cudaMemcpyAsync(h, d, n, cudaMemcpyDeviceToHost, s);
        cudaStreamSynchronize(s); cudaHostUnregister(h); t[1] = now() - a; free(h);
        h = (char *)malloc(n); a = now();
        size_t nc = (n + chunk - 1) / chunk;
        for (size_t k = 0; k < nc; k++) {
            size_t off = k * chunk, len = n - off < chunk ? n - off : chunk;
            cudaMemcpyAsync(stage[k & 1], (char *)d + off, len, cudaMemcpyDeviceToHost, s); cudaEventRecord(ev[k & 1], s);
            if (k) { size_t po = (k - 1) * chunk; cudaEventSynchronize(ev[(k - 1) & 1]); memcpy(h + po, stage[(k - 1) & 1], chunk); }
        }
        { size_t po = (nc - 1) * chunk, len = n - po; cudaEventSynchronize(ev[(nc - 1) & 1]); memcpy(h + po, stage[(nc - 1) & 1], len); }
        t[2] = now() - a;
        int bad = 0; for (size_t i = 0; i < n; i += 4096) bad |= h[i] != 1; free(h);
        h = (char *)malloc(n); a = now(); memset(h, 0, n); t[3] = now() - a; free(h);
        printf("D2H %zu MB: pageable %.2f ms, registered %.2f ms, staged %.2f ms%s, (memset of fresh memory %.2f ms)\n",
               n >> 20, t[0], t[1], t[2], bad ? " WRONG" : "", t[3]);
    }
    return 0;
}
