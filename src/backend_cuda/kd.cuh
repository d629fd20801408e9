/* What the CUDA k-d builders share (kd_cells.cu, kd_binned.cu,
 * kd_parallel.cu, hybrid.cu): the macro cells' encoding, box atomics and
 * the memory helpers. The split rule itself is include/essbench/kd_rule.h,
 * the same code the OpenMP builders and the tests run; the cells' encoding
 * is kd_cell.cuh. */
#ifndef ESSBENCH_CUDA_KD_CUH
#define ESSBENCH_CUDA_KD_CUH

#include "backend.cuh"
#include "kd_cell.cuh"

#define KD_FULL 0xffffffffu

#ifdef __CUDACC__
/* Union into a box that other threads update too (global or shared). */
__device__ __forceinline__ void kd_atomic_union(ess_kd_box *d, const ess_kd_box &b)
{
    for (int a = 0; a < 3; a++) {
        atomicMin(&d->lo[a], b.lo[a]);
        atomicMax(&d->hi[a], b.hi[a]);
    }
}

/* The union over the whole warp (every lane calls it; an empty box is the
 * identity). */
__device__ __forceinline__ void kd_warp_union(ess_kd_box &b)
{
#pragma unroll
    for (int o = 16; o > 0; o >>= 1)
#pragma unroll
        for (int a = 0; a < 3; a++) {
            b.lo[a] = min(b.lo[a], __shfl_xor_sync(KD_FULL, b.lo[a], o));
            b.hi[a] = max(b.hi[a], __shfl_xor_sync(KD_FULL, b.hi[a], o));
        }
}

/* Fills count boxes with the empty box (slot arrays start empty). A
 * template, so that each file that launches it has its own copy. */
template <int = 0> __global__ void kd_clear_kernel(ess_kd_box *b, uint64_t count)
{
    const uint64_t i = (uint64_t)blockIdx.x * blockDim.x + threadIdx.x;
    if (i < count) ess_kd_box_clear(&b[i]);
}
#endif

/* The thread blocks covering items threads of a 1-D launch, or 0 if that
 * exceeds the launch grid. */
static inline unsigned kd_blocks(uint64_t items, unsigned threads)
{
    const uint64_t b = (items + threads - 1) / threads;
    return b > 0x7fffffffull ? 0u : (unsigned)(b ? b : 1);
}

/* Grows a device buffer to at least bytes; the contents are not kept. The
 * free memory is checked first, so that a build that cannot fit fails with
 * the sizes (ESS_E_NOMEM), and a cudaMalloc failure says the same. */
static inline ess_status kd_reserve(ess_cuda_ctx *c, void **p, size_t *cap, size_t bytes, const char *what,
                                    ess_error *err)
{
    if (*p && *cap >= bytes) return ESS_OK;
    if (*p) {
        /* the stream may still read the old buffer */
        ESS_CU(err, cudaStreamSynchronize(c->stream), "cuda kd: before regrowing %s", what);
        cudaFree(*p);
    }
    *p = NULL;
    *cap = 0;
    size_t free_b = 0, total_b = 0;
    char need[32], fr[32], tot[32];
    ESS_CU(err, cudaMemGetInfo(&free_b, &total_b), "cudaMemGetInfo(device %d)", c->device);
    if (bytes > free_b)
        return ess_fail(err, ESS_E_NOMEM, "cuda kd: %s needs %s; %s has %s free of %s", what,
                        ess_cuda_size_str(need, sizeof need, (double)bytes), c->device_name,
                        ess_cuda_size_str(fr, sizeof fr, (double)free_b),
                        ess_cuda_size_str(tot, sizeof tot, (double)total_b));
    ESS_CU(err, cudaMalloc(p, bytes ? bytes : 1), "cudaMalloc(cuda kd: %s, %s)", what,
           ess_cuda_size_str(need, sizeof need, (double)bytes));
    *cap = bytes;
    return ESS_OK;
}

static inline size_t kd_align(size_t b) { return (b + 255u) & ~(size_t)255u; }

/* The small blocks in kd.d_small / kd.h_small. */
typedef struct kd_small {
    unsigned long long count;  /* cells pass: non-empty cells; hybrid: visible cells */
    ess_kd_box box;            /* the root's union */
} kd_small;

#endif
