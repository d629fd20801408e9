/* build: the macro-cell grid. Two kernels, timed as two phases, because a
 * TF change only needs the second:
 *   ranges: per cell the min/max over its (C+2)^3 halo (clamped at the
 *           border), NaN ignored, both NaN when the halo holds only NaN;
 *   remap:  per cell the flag "TF alpha > 0 somewhere on the range", by the
 *           rule of include/essbench/classify.h on the alpha prefix.
 * The ranges stay on the device for the next remap and the flags for the
 * renderer; build() also hands host copies to the caller (ess_accel is the
 * backend-neutral host format). */
#include <stdlib.h>
#include <string.h>

#include "backend.cuh"
#include "sample.cuh"

#define RG_TX 32   /* cells along x per block, one per lane */

/* blockDim = (32, P): lane = cell along x, threadIdx.y = every P-th plane of
 * the cell's halo; the P partial ranges are folded in shared memory. */
template <typename T, class R>
__global__ void ranges_kernel(R rd, int dx, int dy, int dz, int C, int cx_n, int cy_n, float2 *range)
{
    extern __shared__ float2 part[];
    const int tx = threadIdx.x, ty = threadIdx.y, P = blockDim.y;
    const int cx = blockIdx.x * RG_TX + tx, cy = blockIdx.y, cz = blockIdx.z;
    float mn = __int_as_float(0x7fc00000), mx = mn;   /* NaN: fminf/fmaxf take the other */
    if (cx < cx_n) {
        const int xa = max(cx * C - 1, 0), xb = min(cx * C + C, dx - 1);
        const int ya = max(cy * C - 1, 0), yb = min(cy * C + C, dy - 1);
        const int za = max(cz * C - 1, 0), zb = min(cz * C + C, dz - 1);
        for (int z = za + ty; z <= zb; z += P)
            for (int y = ya; y <= yb; y++)
                for (int x = xa; x <= xb; x++) {
                    float v = (float)rd.at(x, y, z);
                    mn = fminf(mn, v);
                    mx = fmaxf(mx, v);
                }
    }
    part[ty * RG_TX + tx] = make_float2(mn, mx);
    __syncthreads();
    if (ty == 0 && cx < cx_n) {
        for (int j = 1; j < P; j++) {
            float2 q = part[j * RG_TX + tx];
            mn = fminf(mn, q.x);
            mx = fmaxf(mx, q.y);
        }
        range[((size_t)cz * (size_t)cy_n + (size_t)cy) * (size_t)cx_n + (size_t)cx] = make_float2(mn, mx);
    }
}

__global__ void remap_kernel(const float2 *range, uint64_t count, ess_tf_lut lut, const uint32_t *prefix,
                             uint8_t *visible, unsigned long long *visible_count)
{
    uint64_t i = (uint64_t)blockIdx.x * blockDim.x + threadIdx.x;
    int vis = 0;
    if (i < count) {
        float2 r = range[i];
        vis = r.x == r.x && ess_tf_range_visible(&lut, prefix, r.x, r.y);
        visible[i] = (uint8_t)vis;
    }
    unsigned bal = __ballot_sync(0xffffffffu, vis);
    if ((threadIdx.x & 31) == 0 && bal) atomicAdd(visible_count, (unsigned long long)__popc(bal));
}

void ess_cuda_free_grid(ess_cuda_ctx *c)
{
    if (c->grid.d_range) cudaFree(c->grid.d_range);
    if (c->grid.d_visible) cudaFree(c->grid.d_visible);
    if (c->d_foreign) cudaFree(c->d_foreign);
    memset(&c->grid, 0, sizeof c->grid);
    c->d_foreign = NULL;
    c->foreign_cap = 0;
    c->d_use_visible = NULL;
    c->use_kind = ESS_STRUCT_NAIVE;
}

template <typename T>
static void launch_ranges(ess_cuda_ctx *c, dim3 grid, dim3 block, size_t shmem, int C)
{
    const ess_cuda_grid &g = c->grid;
    if (c->d_linear) {
        ess_linear_reader<T> rd = {(const T *)c->d_linear, (int)c->lin_pitch, c->dims[1]};
        ranges_kernel<T><<<grid, block, shmem, c->stream>>>(rd, c->dims[0], c->dims[1], c->dims[2], C,
                                                           (int)g.cells[0], (int)g.cells[1],
                                                           (float2 *)g.d_range);
    } else {
        ess_texture_reader<T> rd = {c->tex_point};
        ranges_kernel<T><<<grid, block, shmem, c->stream>>>(rd, c->dims[0], c->dims[1], c->dims[2], C,
                                                           (int)g.cells[0], (int)g.cells[1],
                                                           (float2 *)g.d_range);
    }
}

/* The TF-independent half: (re)computes the device ranges for cell size C
 * unless they are already there for this volume. */
static ess_status build_ranges(ess_cuda_ctx *c, uint32_t C, ess_phases *ph, ess_error *err)
{
    ess_cuda_grid *g = &c->grid;
    if (g->ranges_valid && g->cell == C) return ESS_OK;
    uint32_t cells[3];
    for (int a = 0; a < 3; a++) cells[a] = (uint32_t)(((uint64_t)c->dims[a] + C - 1) / C);
    uint64_t count = (uint64_t)cells[0] * cells[1] * cells[2];
    if (cells[1] > 65535 || cells[2] > 65535)
        return ess_fail(err, ESS_E_BACKEND,
                        "cuda grid: %ux%ux%u cells exceed the launch grid (use a larger --cell)",
                        cells[0], cells[1], cells[2]);
    /* Our grid in use is about to be rewritten (in place, or freed below):
     * a render would read freed memory, or, where the cell count is the
     * same for a different cell size (e.g. 10 voxels: C = 6 and C = 9 both
     * give 2 cells), flags of the new cell size under the old one's DDA,
     * skipping visible samples. It refuses until use_accel is called again
     * (as after an LBVH rebuild). */
    if (c->d_use_visible && c->d_use_visible == g->d_visible) {
        c->d_use_visible = NULL;
        c->use_stale = 1;
    }
    if (!g->d_range || g->count != count) {
        /* The arrays are about to go: nothing may claim they still hold
         * ranges or flags (a failed cudaMalloc below would otherwise leave
         * ranges_valid set with d_visible NULL and count 0). */
        g->ranges_valid = 0;
        g->flags_valid = 0;
        if (g->d_range) cudaFree(g->d_range);
        if (g->d_visible) cudaFree(g->d_visible);
        g->d_range = NULL;
        g->d_visible = NULL;
        g->count = 0;
        char sz[32];
        ESS_CU(err, cudaMalloc((void **)&g->d_range, (size_t)count * 2 * sizeof(float)),
               "cudaMalloc(grid ranges %s)", ess_cuda_size_str(sz, sizeof sz, (double)count * 8.0));
        ESS_CU(err, cudaMalloc((void **)&g->d_visible, (size_t)count),
               "cudaMalloc(grid flags %s)", ess_cuda_size_str(sz, sizeof sz, (double)count));
    }
    g->cell = C;
    memcpy(g->cells, cells, sizeof cells);
    g->count = count;
    g->ranges_valid = 0;
    g->flags_valid = 0;
    g->host_visible = NULL;
    g->host_range = NULL;

    int P = (int)C + 2 < 16 ? (int)C + 2 : 16;
    dim3 block(RG_TX, (unsigned)P, 1);
    dim3 grid((cells[0] + RG_TX - 1) / RG_TX, cells[1], cells[2]);
    size_t shmem = (size_t)P * RG_TX * sizeof(float2);
    ESS_CU(err, cudaEventRecord(c->ev0, c->stream), "cudaEventRecord(ranges start)");
    switch (c->dtype) {
    case ESS_VOXEL_U8: launch_ranges<unsigned char>(c, grid, block, shmem, (int)C); break;
    case ESS_VOXEL_U16: launch_ranges<unsigned short>(c, grid, block, shmem, (int)C); break;
    case ESS_VOXEL_I16: launch_ranges<short>(c, grid, block, shmem, (int)C); break;
    default: launch_ranges<float>(c, grid, block, shmem, (int)C); break;
    }
    ESS_CU_LAUNCH(err, "grid ranges kernel");
    ESS_CU(err, cudaEventRecord(c->ev1, c->stream), "cudaEventRecord(ranges end)");
    double ms = 0.0;
    ess_status st = ess_cuda_elapsed(c, "grid ranges kernel", &ms, err);
    if (st) return st;
    ess_phases_add(ph, "ranges", ms);
    g->ranges_valid = 1;
    return ESS_OK;
}

static ess_status remap(ess_cuda_ctx *c, ess_phases *ph, ess_error *err)
{
    ess_cuda_grid *g = &c->grid;
    ESS_CU(err, cudaMemsetAsync(c->d_counters + 2, 0, sizeof(unsigned long long), c->stream),
           "cudaMemsetAsync(remap counter)");
    ESS_CU(err, cudaEventRecord(c->ev0, c->stream), "cudaEventRecord(remap start)");
    unsigned blocks = (unsigned)((g->count + 255) / 256);
    remap_kernel<<<blocks, 256, 0, c->stream>>>((const float2 *)g->d_range, g->count, c->lut, c->d_prefix,
                                                g->d_visible, c->d_counters + 2);
    ESS_CU_LAUNCH(err, "grid remap kernel");
    ESS_CU(err, cudaEventRecord(c->ev1, c->stream), "cudaEventRecord(remap end)");
    double ms = 0.0;
    ess_status st = ess_cuda_elapsed(c, "grid remap kernel", &ms, err);
    if (st) return st;
    ess_phases_add(ph, "remap", ms);
    unsigned long long n = 0;
    ESS_CU(err, ess_cuda_copy(c, &n, c->d_counters + 2, sizeof n, cudaMemcpyDeviceToHost),
           "cudaMemcpyAsync(remap counter)");
    g->visible_count = n;
    g->flags_valid = 1;
    return ESS_OK;
}

/* build() of a grid (the dispatch is in backend.cu). */
ess_status ess_cuda_grid_build(ess_cuda_ctx *c, const ess_build_params *params, ess_accel *out, ess_phases *ph,
                               ess_error *err)
{
    ess_status st;
    uint32_t C = params->cell;
    if (C == 0) return ess_fail(err, ESS_E_USAGE, "cuda build: grid cell size 0");

    st = build_ranges(c, C, ph, err);
    if (st) return st;
    st = remap(c, ph, err);
    if (st) return st;

    ess_cuda_grid *g = &c->grid;
    double t0 = ess_cuda_now_ms();
    ess_grid *h = &out->grid;
    h->cell = C;
    memcpy(h->cells, g->cells, sizeof h->cells);
    h->count = g->count;
    h->visible_count = g->visible_count;
    h->range = (float *)malloc((size_t)g->count * 2 * sizeof(float));
    h->visible = (uint8_t *)malloc((size_t)g->count ? (size_t)g->count : 1);
    if (!h->range || !h->visible) {
        ess_grid_free(h);
        return ess_fail(err, ESS_E_NOMEM, "cuda build: out of host memory for %llu grid cells",
                        (unsigned long long)g->count);
    }
    cudaError_t e = ess_cuda_copy(c, h->range, g->d_range, (size_t)g->count * 2 * sizeof(float),
                               cudaMemcpyDeviceToHost);
    if (e == cudaSuccess) e = ess_cuda_copy(c, h->visible, g->d_visible, (size_t)g->count, cudaMemcpyDeviceToHost);
    if (e != cudaSuccess) {
        ess_grid_free(h);
        return ess_cuda_fail(err, e, "cudaMemcpyAsync(grid of %llu cells to the host)",
                             (unsigned long long)g->count);
    }
    ess_phases_add(ph, "download", ess_cuda_now_ms() - t0);
    g->host_visible = h->visible;
    g->host_range = h->range;
    return ESS_OK;
}
