/* The macro cells of the k-d builders on the raster (kd_rule.h), per TF:
 *
 *   classify  classify.cu's pass with its per-voxel bit mask (the same
 *             kernels as every other structure's occupancy);
 *   cells     the tight box of every 8^3 cell from its 8x8x8 bits, the
 *             non-empty ones appended as (Morton code, packed box) pairs,
 *             then a CUB radix sort of the pairs by code.
 *
 * One thread owns one mask word and one cell row and layer: the four cells
 * 4w..4w+3 along x. ORing its 64 words gives the four cells' x extents at
 * once (one byte each); a per-byte "row is non-empty" test (__vcmpne4) per
 * row and per layer gives their y and z extents. The mask's bits past the
 * volume's far faces are zero and the loops stop at the last row and layer,
 * so the boxes are clipped at the border for free.
 *
 * The append order depends on the scheduling; the sort makes it a function
 * of the cells alone (the codes are unique). The arrays are sized for every
 * cell being non-empty (24 bytes a cell, with the sort's second buffers), so
 * the count is read back only once, to size the sort.
 *
 * Also here: the root's box (a union over all cells) and the memory of all
 * k-d builders. Their entry is kd.cu. */
#include <stdlib.h>
#include <string.h>

#include <cub/device/device_radix_sort.cuh>

#include "kd.cuh"

#define KC_THREADS 256

/* Per byte: 0xff where the byte of v is non-zero (the host has no SIMD
 * intrinsic; the same answer byte by byte). */
KD_HD uint32_t kc_nonzero_bytes(uint32_t v)
{
#ifdef __CUDA_ARCH__
    return __vcmpne4(v, 0u);
#else
    uint32_t r = 0u;
    for (int k = 0; k < 4; k++)
        if ((v >> (8 * k)) & 0xffu) r |= 0xffu << (8 * k);
    return r;
#endif
}

/* The lowest and highest set bit of m != 0. */
KD_HD int32_t kc_first(uint32_t m)
{
#ifdef __CUDA_ARCH__
    return __ffs((int)m) - 1;
#else
    return __builtin_ctz(m);
#endif
}
KD_HD int32_t kc_last(uint32_t m)
{
#ifdef __CUDA_ARCH__
    return 31 - __clz((int)m);
#else
    return 31 - __builtin_clz(m);
#endif
}

/* The four cells 4w..4w+3 of cell row cy, layer cz: bit k of the result is
 * set where cell 4w+k is non-empty, box[k] its packed tight box. */
KD_HD unsigned kc_cells_of_word(const uint32_t *bits, uint32_t wpr, int32_t dy, int32_t dz, int32_t ncx, uint32_t w,
                                int32_t cy, int32_t cz, uint32_t box[4])
{
    const int32_t y0 = cy << ESS_KD_CELL_LOG, y1 = y0 + ESS_KD_CELL < dy ? y0 + ESS_KD_CELL : dy;
    const int32_t z0 = cz << ESS_KD_CELL_LOG, z1 = z0 + ESS_KD_CELL < dz ? z0 + ESS_KD_CELL : dz;
    /* per byte (cell): the OR of its rows; bit k of byte i of ybits (zbits)
     * is set where row (layer) k of cell i holds a voxel */
    uint32_t orx = 0u, ybits = 0u, zbits = 0u;
    for (int32_t z = z0; z < z1; z++) {
        const uint32_t *row = bits + ((size_t)z * (size_t)dy + (size_t)y0) * wpr + w;
        uint32_t layer = 0u;
        for (int32_t y = y0; y < y1; y++, row += wpr) {
            const uint32_t v = KD_LDG(row);
            layer |= v;
            ybits |= kc_nonzero_bytes(v) & (0x01010101u << (y - y0));
        }
        orx |= layer;
        zbits |= kc_nonzero_bytes(layer) & (0x01010101u << (z - z0));
    }
    unsigned found = 0u;
#ifdef __CUDA_ARCH__
#pragma unroll
#endif
    for (int k = 0; k < 4; k++) {
        const uint32_t m[3] = {(orx >> (8 * k)) & 0xffu, (ybits >> (8 * k)) & 0xffu, (zbits >> (8 * k)) & 0xffu};
        box[k] = 0u;
        if ((int32_t)(4u * w) + k >= ncx || !m[0]) continue;
        int32_t l[3], h[3];
        for (int a = 0; a < 3; a++) {
            l[a] = kc_first(m[a]);
            h[a] = kc_last(m[a]);
        }
        box[k] = kd_pack_box(l, h);
        found |= 1u << k;
    }
    return found;
}

__global__ void __launch_bounds__(KC_THREADS)
    kd_cells_kernel(const uint32_t *bits, uint32_t wpr, int32_t dy, int32_t dz, int32_t ncx, int32_t ncy,
                    uint64_t items, uint64_t *keys, uint32_t *boxes, kd_small *out)
{
    const uint64_t t = (uint64_t)blockIdx.x * blockDim.x + threadIdx.x;
    const int lane = threadIdx.x & 31;
    const uint32_t w = (uint32_t)(t % wpr);
    const uint64_t r = t / wpr;
    const int32_t cy = (int32_t)(r % (uint64_t)ncy), cz = (int32_t)(r / (uint64_t)ncy);
    uint32_t box[4] = {0u, 0u, 0u, 0u};
    const unsigned found = t < items ? kc_cells_of_word(bits, wpr, dy, dz, ncx, w, cy, cz, box) : 0u;
    /* One atomic per warp reserves the warp's places. */
    const int mine = __popc(found);
    int incl = mine;
#pragma unroll
    for (int o = 1; o < 32; o <<= 1) {
        const int v = __shfl_up_sync(KD_FULL, incl, o);
        if (lane >= o) incl += v;
    }
    const int total = __shfl_sync(KD_FULL, incl, 31);
    unsigned long long base = 0;
    if (lane == 31 && total) base = atomicAdd(&out->count, (unsigned long long)total);
    base = __shfl_sync(KD_FULL, base, 31) + (unsigned long long)(incl - mine);
    ess_kd_box u;
    ess_kd_box_clear(&u);
#pragma unroll
    for (int k = 0; k < 4; k++)
        if ((found >> k) & 1u) {
            keys[base] = kd_morton((int32_t)(4u * w) + k, cy, cz);
            boxes[base] = box[k];
            base++;
            const int32_t c[3] = {(int32_t)(4u * w) + k, cy, cz};
            ess_kd_box b;
            kd_cell_box(c, box[k], &b);
            ess_kd_box_union(&u, &b);
        }
    /* the root's box, the union of every cell's: one atomic union per
     * warp that found any */
    if (total) {
        kd_warp_union(u);
        if (lane == 0) kd_atomic_union(&out->box, u);
    }
}

/* The cells pass's count and union box, before its kernel. */
__global__ void kd_cells_reset_kernel(kd_small *s)
{
    if (threadIdx.x) return;
    s->count = 0;
    ess_kd_box_clear(&s->box);
}

/* ---- memory ------------------------------------------------------------------ */

void ess_cuda_free_kd(ess_cuda_ctx *c)
{
    ess_cuda_kd *K = &c->kd;
    void *dev[] = {K->d_cells, K->d_small, K->d_work, K->d_lvl[0], K->d_lvl[1], K->d_dec,
                   K->d_child, K->d_slots, K->d_out, K->d_tasks, K->d_built, K->d_node_slots, K->d_flags};
    for (size_t i = 0; i < sizeof dev / sizeof dev[0]; i++)
        if (dev[i]) cudaFree(dev[i]);
    if (K->h_small) cudaFreeHost(K->h_small);
    for (int e = 0; e < ESS_CUDA_KD_EVENTS; e++)
        if (K->ev[e]) cudaEventDestroy(K->ev[e]);
    memset(K, 0, sizeof *K);
}

/* The events and the small readback blocks, made once per context. */
static ess_status kd_prepare(ess_cuda_ctx *c, ess_error *err)
{
    ess_cuda_kd *K = &c->kd;
    for (int e = 0; e < ESS_CUDA_KD_EVENTS; e++)
        if (!K->ev[e]) ESS_CU(err, cudaEventCreate(&K->ev[e]), "cudaEventCreate(cuda kd phase)");
    if (!K->d_small) ESS_CU(err, cudaMalloc(&K->d_small, sizeof(kd_small)), "cudaMalloc(cuda kd counters)");
    if (!K->h_small) ESS_CU(err, cudaMallocHost(&K->h_small, sizeof(kd_small)), "cudaMallocHost(cuda kd readback)");
    return ESS_OK;
}

/* The cells arrays for up to m cells, carved out of one allocation. */
static size_t kd_carve_cells(void *base, uint64_t m, size_t temp_bytes, ess_cuda_kd *K, void **temp)
{
    char *b = (char *)base;
    size_t off = 0;
    for (int k = 0; k < 2; k++) {
        if (K) K->keys[k] = (uint64_t *)(b + off);
        off += kd_align(sizeof(uint64_t) * (size_t)m);
    }
    for (int k = 0; k < 2; k++) {
        if (K) K->boxes[k] = (uint32_t *)(b + off);
        off += kd_align(sizeof(uint32_t) * (size_t)m);
    }
    if (temp) *temp = b + off;
    return off + kd_align(temp_bytes);
}

static ess_status kd_elapsed(ess_cuda_ctx *c, int e0, int e1, const char *name, ess_phases *ph, ess_error *err)
{
    float f = 0.0f;
    ESS_CU(err, cudaEventElapsedTime(&f, c->kd.ev[e0], c->kd.ev[e1]), "cudaEventElapsedTime(cuda kd %s)", name);
    ess_phases_add(ph, name, (double)f);
    return ESS_OK;
}

ess_status ess_cuda_kd_cells(ess_cuda_ctx *c, ess_phases *ph, ess_error *err)
{
    ess_cuda_kd *K = &c->kd;
    K->n = 0;
    ess_status st = kd_prepare(c, err);
    if (st) return st;
    int32_t maxn = 1;
    for (int a = 0; a < 3; a++) {
        K->ncell[a] = (int32_t)(((int64_t)c->dims[a] + ESS_KD_CELL - 1) >> ESS_KD_CELL_LOG);
        if (K->ncell[a] > (1 << ESS_MORTON_AXIS_BITS))
            return ess_fail(err, ESS_E_USAGE, "cuda kd: %d macro cells along axis %d, more than the %d a Morton code holds",
                            K->ncell[a], a, 1 << ESS_MORTON_AXIS_BITS);
        maxn = K->ncell[a] > maxn ? K->ncell[a] : maxn;
    }
    const uint64_t ncells = (uint64_t)K->ncell[0] * (uint64_t)K->ncell[1] * (uint64_t)K->ncell[2];
    int bits = 0;
    while ((1 << bits) < maxn) bits++;
    const int end_bit = 3 * bits;

    const uint32_t wpr = (uint32_t)(((int64_t)c->dims[0] + 31) / 32);
    const uint64_t words = (uint64_t)wpr * (uint64_t)c->dims[1] * (uint64_t)c->dims[2];
    const uint64_t items = (uint64_t)wpr * (uint64_t)K->ncell[1] * (uint64_t)K->ncell[2];
    const unsigned blocks = kd_blocks(items, KC_THREADS);
    if (!blocks) return ess_fail(err, ESS_E_USAGE, "cuda kd: %llu mask words per cell row are too many for one launch",
                                 (unsigned long long)items);
    char what[160];
    snprintf(what, sizeof what, "the occupancy bits of %dx%dx%d voxels", c->dims[0], c->dims[1], c->dims[2]);
    st = kd_reserve(c, (void **)&c->d_maskbits, &c->maskbits_cap, (size_t)words * sizeof(uint32_t), what, err);
    if (st) return st;

    size_t temp_bytes = 0;
    {
        cub::DoubleBuffer<uint64_t> dk(NULL, NULL);
        cub::DoubleBuffer<uint32_t> dv(NULL, NULL);
        ESS_CU(err, cub::DeviceRadixSort::SortPairs(NULL, temp_bytes, dk, dv, (int64_t)ncells, 0, end_bit > 0 ? end_bit : 1,
                                                    c->stream),
               "cub::DeviceRadixSort::SortPairs(size query, %llu cells)", (unsigned long long)ncells);
    }
    snprintf(what, sizeof what, "the %llu macro cells (%dx%dx%d, 24 bytes each, and the sort's scratch)",
             (unsigned long long)ncells, K->ncell[0], K->ncell[1], K->ncell[2]);
    st = kd_reserve(c, &K->d_cells, &K->cells_cap, kd_carve_cells(NULL, ncells, temp_bytes, NULL, NULL), what, err);
    if (st) return st;
    void *temp = NULL;
    kd_carve_cells(K->d_cells, ncells, temp_bytes, K, &temp);
    kd_small *ds = (kd_small *)K->d_small, *hs = (kd_small *)K->h_small;

    /* classify */
    ESS_CU(err, cudaEventRecord(K->ev[0], c->stream), "cudaEventRecord(cuda kd classify)");
    st = ess_cuda_classify_maskbits(c, c->d_maskbits, err);
    if (st) return st;
    ESS_CU(err, cudaEventRecord(K->ev[1], c->stream), "cudaEventRecord(cuda kd classify)");

    /* cells: boxes and append, the count, the sort */
    kd_cells_reset_kernel<<<1, 32, 0, c->stream>>>(ds);
    ESS_CU_LAUNCH(err, "cuda kd cells reset kernel");
    kd_cells_kernel<<<blocks, KC_THREADS, 0, c->stream>>>(c->d_maskbits, wpr, c->dims[1], c->dims[2], K->ncell[0],
                                                          K->ncell[1], items, K->keys[0], K->boxes[0], ds);
    ESS_CU_LAUNCH(err, "cuda kd cells kernel");
    /* the count and the root's box in one readback (ess_cuda_kd_root) */
    ESS_CU(err, ess_cuda_copy(c, hs, ds, sizeof *hs, cudaMemcpyDeviceToHost), "cuda kd classify and cells kernels");
    const uint64_t n = hs->count;
    K->root = hs->box;
    if (n > ncells) return ess_fail(err, ESS_E_INTERNAL, "cuda kd: %llu non-empty cells of %llu", (unsigned long long)n,
                                    (unsigned long long)ncells);
    /* (below 2^31: the parallel builder's scan keeps bit 63 of its sums,
     * left + 2^32 right, for a flag; kd_parallel.cu's KP_READY) */
    if (n >= (1ull << 31))
        return ess_fail(err, ESS_E_USAGE, "cuda kd: %llu non-empty macro cells; the builders index at most 2^31 - 1",
                        (unsigned long long)n);
    K->cur = 0;
    if (n > 1) {
        cub::DoubleBuffer<uint64_t> dk(K->keys[0], K->keys[1]);
        cub::DoubleBuffer<uint32_t> dv(K->boxes[0], K->boxes[1]);
        size_t tb = temp_bytes;
        ESS_CU(err, cub::DeviceRadixSort::SortPairs(temp, tb, dk, dv, (int64_t)n, 0, end_bit, c->stream),
               "cub::DeviceRadixSort::SortPairs(%llu macro cells)", (unsigned long long)n);
        K->cur = dk.selector;
        if (dv.selector != dk.selector)
            return ess_fail(err, ESS_E_INTERNAL, "cuda kd: the sort's key and box buffers disagree");
    }
    ESS_CU(err, cudaEventRecord(K->ev[2], c->stream), "cudaEventRecord(cuda kd cells)");
    ESS_CU(err, cudaEventSynchronize(K->ev[2]), "cuda kd cells sort");
    st = kd_elapsed(c, 0, 1, "classify", ph, err);
    if (!st) st = kd_elapsed(c, 1, 2, "cells", ph, err);
    if (st) return st;
    K->n = n;
    return ESS_OK;
}

ess_status ess_cuda_kd_root(ess_cuda_ctx *c, int32_t lo[3], int32_t hi[3], ess_error *err)
{
    ess_cuda_kd *K = &c->kd;
    if (!K->n) return ess_fail(err, ESS_E_INTERNAL, "cuda kd: the root of no cells");
    for (int a = 0; a < 3; a++) {
        lo[a] = K->root.lo[a];
        hi[a] = K->root.hi[a];
        if (lo[a] < 0 || hi[a] > c->dims[a] || lo[a] >= hi[a])
            return ess_fail(err, ESS_E_INTERNAL, "cuda kd: root box [%d,%d) on axis %d of %d", lo[a], hi[a], a, c->dims[a]);
    }
    return ESS_OK;
}
