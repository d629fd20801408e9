/* Hybrid grids (paper §3.3) on the CUDA backend: the k-d tree of p (halt,
 * mls, bins: kd-shallow by default), built by the cell builders
 * (kd_binned.cu or kd_parallel.cu), plus the global grid of p->cell macro
 * cells, both from one classification, as src/backend_omp/hybrid.c does.
 *
 * A cell is visible iff at least one voxel region inside it (clipped at the
 * volume's far faces) is occupied, the definition of hybrid.c, so the flags
 * equal the OpenMP ones bit for bit: the occupancy already carries the
 * 3x3x3 halo, so the flags need none of their own. They are read off the
 * per-voxel bit mask the tree's cells pass left on the device (a thread per
 * cell, its rows word by word, stopping at the first occupied voxel). The
 * grid carries flags only: range stays NULL (a TF change means a rebuild).
 * Phases: those of the tree, grid (the flags kernel), download. */
#include <stdlib.h>
#include <string.h>

#include "kd.cuh"

#define HY_THREADS 256

struct hy_grid {
    int32_t dims[3];
    uint32_t C;
    uint32_t cells[3];
    uint64_t count;
    uint32_t wpr;              /* mask words per row */
};

/* 1 iff grid cell i holds an occupied voxel: its rows word by word, the
 * first and last word masked to the cell, stopping at the first hit. */
KD_HD int hy_cell_visible(const uint32_t *bits, const hy_grid &g, uint64_t i)
{
    const uint64_t c[3] = {i % g.cells[0], (i / g.cells[0]) % g.cells[1], i / ((uint64_t)g.cells[0] * g.cells[1])};
    int64_t lo[3], hi[3];
    for (int a = 0; a < 3; a++) {
        lo[a] = (int64_t)c[a] * g.C;
        hi[a] = lo[a] + g.C < g.dims[a] ? lo[a] + g.C : g.dims[a];
    }
    const uint32_t w0 = (uint32_t)(lo[0] >> 5), w1 = (uint32_t)((hi[0] - 1) >> 5);
    const uint32_t m0 = 0xffffffffu << (lo[0] & 31), m1 = 0xffffffffu >> (31 - ((hi[0] - 1) & 31));
    for (int64_t z = lo[2]; z < hi[2]; z++)
        for (int64_t y = lo[1]; y < hi[1]; y++) {
            const uint32_t *row = bits + ((size_t)z * (size_t)g.dims[1] + (size_t)y) * g.wpr;
            for (uint32_t w = w0; w <= w1; w++) {
                const uint32_t m = (w == w0 ? m0 : 0xffffffffu) & (w == w1 ? m1 : 0xffffffffu);
                if (KD_LDG(row + w) & m) return 1;
            }
        }
    return 0;
}

__global__ void __launch_bounds__(HY_THREADS)
    hy_flags_kernel(const uint32_t *bits, hy_grid g, uint8_t *flags, unsigned long long *visible)
{
    const uint64_t i = (uint64_t)blockIdx.x * blockDim.x + threadIdx.x;
    int vis = 0;
    if (i < g.count) {
        vis = hy_cell_visible(bits, g, i);
        flags[i] = (uint8_t)vis;
    }
    const unsigned bal = __ballot_sync(KD_FULL, vis);
    if ((threadIdx.x & 31) == 0 && bal) atomicAdd(visible, (unsigned long long)__popc(bal));
}

ess_status ess_cuda_hybrid_build(ess_cuda_ctx *c, const ess_build_params *p, int builder, ess_accel *out,
                                 ess_phases *ph, ess_error *err)
{
    ess_grid *g = &out->grid;
    memset(g, 0, sizeof *g);
    if (p->cell < 1) return ess_fail(err, ESS_E_USAGE, "cuda hybrid: --cell must be >= 1");
    hy_grid hg;
    hg.C = p->cell;
    for (int a = 0; a < 3; a++) {
        hg.dims[a] = c->dims[a];
        hg.cells[a] = (uint32_t)(((uint64_t)c->dims[a] + p->cell - 1) / p->cell);
    }
    hg.count = (uint64_t)hg.cells[0] * hg.cells[1] * hg.cells[2];
    hg.wpr = (uint32_t)(((int64_t)c->dims[0] + 31) / 32);
    const unsigned blocks = kd_blocks(hg.count, HY_THREADS);
    if (!blocks)
        return ess_fail(err, ESS_E_USAGE, "cuda hybrid: %llu cells are too many for one launch; use a larger --cell",
                        (unsigned long long)hg.count);

    ess_status st = ess_cuda_kd_build(c, p, builder, &out->tree, ph, err);
    if (st) return st;

    ess_cuda_kd *K = &c->kd;
    char what[96];
    snprintf(what, sizeof what, "the hybrid grid's flags (%llu cells)", (unsigned long long)hg.count);
    st = kd_reserve(c, (void **)&K->d_flags, &K->flags_cap, (size_t)hg.count, what, err);
    kd_small *ds = (kd_small *)K->d_small, *hs = (kd_small *)K->h_small;
    cudaError_t e = cudaSuccess;
    if (!st) e = cudaMemsetAsync(&ds->count, 0, sizeof ds->count, c->stream);
    if (!st && e == cudaSuccess) e = cudaEventRecord(K->ev[2], c->stream);
    if (!st && e == cudaSuccess) {
        hy_flags_kernel<<<blocks, HY_THREADS, 0, c->stream>>>(c->d_maskbits, hg, K->d_flags, &ds->count);
        e = cudaGetLastError();
        if (e != cudaSuccess) st = ess_cuda_fail(err, e, "launch of cuda hybrid flags kernel");
    } else if (!st) {
        st = ess_cuda_fail(err, e, "cuda hybrid: before the flags kernel");
    }
    if (!st) {
        e = cudaEventRecord(K->ev[3], c->stream);
        if (e == cudaSuccess) e = ess_cuda_copy(c, &hs->count, &ds->count, sizeof hs->count, cudaMemcpyDeviceToHost);
        if (e != cudaSuccess) st = ess_cuda_fail(err, e, "cuda hybrid flags kernel");
    }
    if (!st) {
        float f = 0.0f;
        e = cudaEventElapsedTime(&f, K->ev[2], K->ev[3]);
        if (e != cudaSuccess) st = ess_cuda_fail(err, e, "cudaEventElapsedTime(cuda hybrid grid)");
        ess_phases_add(ph, "grid", (double)f);
    }
    if (!st) {
        double t0 = ess_cuda_now_ms();
        g->visible = (uint8_t *)malloc(hg.count ? (size_t)hg.count : 1);
        if (!g->visible) {
            st = ess_fail(err, ESS_E_NOMEM, "cuda hybrid: out of host memory for the flags of %llu cells",
                          (unsigned long long)hg.count);
        } else {
            e = ess_cuda_copy(c, g->visible, K->d_flags, (size_t)hg.count, cudaMemcpyDeviceToHost);
            if (e != cudaSuccess)
                st = ess_cuda_fail(err, e, "cudaMemcpyAsync(hybrid flags of %llu cells)", (unsigned long long)hg.count);
        }
        ess_phases_add(ph, "download", ess_cuda_now_ms() - t0);
    }
    if (st) {
        ess_accel_free(out);
        memset(g, 0, sizeof *g);
        return st;
    }
    g->cell = p->cell;
    memcpy(g->cells, hg.cells, sizeof g->cells);
    g->count = hg.count;
    g->visible_count = hs->count;
    g->range = NULL;
    return ESS_OK;
}
