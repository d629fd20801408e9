/* cuda_memcalls: what the CUDA runtime's memory calls cost on a machine
 * (not part of essbench; bench/RESULTS.md, tenth session, call 6): the
 * mean of 20 cudaMemGetInfo calls, three times, and of 10 cudaMalloc and
 * cudaFree calls of 1 KB to 128 MB each.
 * Build and run: nvcc -O2 -o /tmp/memcalls bench/cuda_memcalls.cu && /tmp/memcalls */
#include <chrono>
#include <cstdio>
#include <cuda_runtime.h>
static double now() { return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now().time_since_epoch()).count(); }
int main() {
    cudaFree(0);
    size_t f, t;
    for (int r = 0; r < 3; r++) {
        double a = now(); for (int i = 0; i < 20; i++) cudaMemGetInfo(&f, &t); double b = now();
        printf("MEMT cudaMemGetInfo %.1f us\n", (b - a) * 1000 / 20);
    }
    size_t sizes[] = {1 << 10, 1 << 16, 1 << 20, 1 << 24, 1 << 27};
    for (size_t s : sizes) {
        void *p[10];
        double a = now(); for (int i = 0; i < 10; i++) cudaMalloc(&p[i], s); double b = now();
        for (int i = 0; i < 10; i++) cudaFree(p[i]); double c = now();
        printf("MEMT cudaMalloc %zu bytes %.1f us, cudaFree %.1f us\n", s, (b - a) * 100, (c - b) * 100);
    }
    return 0;
}
