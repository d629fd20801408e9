/* The parallel k-d builder (--builder parallel, the default on CUDA): the
 * trees of the binned builder (kd_binned.cu, the same rule of kd_rule.h on
 * the same cells), built breadth first, a whole level at a time, with no
 * host round trip per node.
 *
 * The cells of a level's nodes are kept partitioned in contiguous
 * segments, in node order (the sorted cells are the root's segment); a
 * node_of array names each cell's node. Per level, with count nodes and
 * cells cells (nothing on the host depends on a node):
 *
 *   reduce   a warp per 256 consecutive cells: each lane folds its cells
 *            into one running box per axis while (node, slot) stays the
 *            same (consecutive cells of a segment are Morton neighbours, so
 *            it mostly does), and flushes it with atomic min/max into the
 *            node's slots in global memory; a warp whose lanes all end on
 *            the same (node, slot) first unites their boxes with shuffles
 *            and flushes once. No shared memory: the cost does not grow
 *            with --bins, and a level of a million two-cell nodes costs
 *            what a level of one big node costs.
 *   choose   a thread per node: ess_kd_choose on its slots (read in place),
 *            then the slots are cleared for the next level (all slots are
 *            empty at the start of every level: a fresh allocation is
 *            filled once).
 *   scan     CUB exclusive sum of the child counts (0 or 2) -> the
 *            children's indices in the next level.
 *   scan     CUB exclusive sum over the cells of 1 (goes left) or 2^32
 *            (goes right) -> S; left and right ranks in one 64-bit sum.
 *   emit     a thread per node: its output node (first_child known now),
 *            its children's records (boxes, plans, halting, segments from
 *            S at its segment's ends).
 *   scatter  a thread per cell: stable into its child's segment; cells of
 *            leaves are dropped.
 * The kernels read a level's sizes (nodes, cells, output index) from a
 * header in device memory that the level before wrote (kp_head), so the
 * host enqueues KP_BATCH levels at a time, every launch sized for the most
 * the level can hold (cells never grow; nodes at most double and never
 * exceed the cells), and reads the headers back once a batch. A host round
 * trip per level cost more than the level's kernels (bench/RESULTS.md:
 * about 190 us a level, most of the split phase). Levels past the tree's
 * last find zero nodes and do nothing. Levels are appended in order and a
 * level's children in parent order, which is exactly the breadth-first
 * numbering of ess_hierarchy_layout (hierarchy.h): the output array needs
 * no reordering.
 *
 * A node with segment [b, e): its kept cells before b are lo(S[b]) +
 * hi(S[b]) (every earlier kept cell belongs to an earlier node), so its
 * left child's segment starts there with lo(S[e]) - lo(S[b]) cells and its
 * right child's follows with hi(S[e]) - hi(S[b]); a left cell i goes to
 * hi(S[b]) + lo(S[i]), a right one to lo(S[e]) + hi(S[i]).
 *
 * The slots: ess_kd_choose reads slot s of axis a at a * ESS_KD_MAX_SLOTS +
 * s, s <= N. Nodes are laid out in groups of G = 256 / (N + 1) that share
 * one 3 x 256 block, node r of a group at offset r (N + 1) in each axis'
 * row: 3 (N + 1) boxes a node for N + 1 dividing 256, 360 bytes at 4 bins.
 *
 * The kernels other than the reduce are thin loops over host-and-device
 * item functions (kd_level.cuh: kp_choose_node, kp_emit_node,
 * kp_scatter_cell, kp_side), as in lbvh.cu; tests/test_kd_level.cc runs
 * the level loop item by item on the host against a recursion.
 *
 * Memory: per cell 8 (node ids, two buffers) + 8 (S) bytes besides the
 * cells' own 24; per node a level may hold (at most one per cell) 2 x 84
 * (records) + 60 (decision) + 4 (child index) + slots; the output, 32 bytes
 * a node, for the most nodes a tree of n cells can have (2n - 1: every leaf
 * owns a cell). Phases: split (events around the levels), download. */
#include <stdlib.h>
#include <string.h>

#include <cub/device/device_scan.cuh>
#include <thrust/iterator/counting_iterator.h>
#include <thrust/iterator/transform_iterator.h>

#include "kd.cuh"
#include "kd_level.cuh"

#define KP_THREADS 256
#define KP_K 8                       /* cells per lane of the reduce */
#define KP_CH (32 * KP_K)            /* cells per warp of the reduce */
#define KP_NONE 0xffffffffu
#define KP_BATCH 8                   /* levels enqueued per host round trip */

static size_t kp_slot_boxes(uint32_t count, int N)
{
    const uint32_t G = ESS_KD_MAX_SLOTS / (uint32_t)(N + 1);
    return (size_t)((count + G - 1) / G) * (3 * ESS_KD_MAX_SLOTS);
}

/* ---- reduce ------------------------------------------------------------------- */

__global__ void __launch_bounds__(KP_THREADS, 3)
    kp_reduce_kernel(const uint64_t *keys, const uint32_t *boxes, const uint32_t *node_of, const kp_head *h,
                     const kp_node *nodes, ess_kd_box *slots, int N)
{
    const uint32_t cells = h->cells;
    const int lane = threadIdx.x & 31;
    const uint64_t base = ((uint64_t)blockIdx.x * blockDim.x + threadIdx.x - lane) * KP_K;
    uint32_t run = KP_NONE;            /* the node of the running boxes */
    int32_t rs[3] = {0, 0, 0};         /* their slots */
    ess_kd_box acc[3];
    uint32_t cj = KP_NONE;             /* the node whose plan is loaded */
    ess_kd_plan plan;
    int halts = 1;
    for (int k = 0; k < KP_K; k++) {
        const uint64_t i = base + (uint64_t)k * 32 + (uint64_t)lane;
        if (i >= cells) break;
        const uint32_t j = node_of[i];
        if (j != cj) {
            cj = j;
            halts = nodes[j].halts;
            plan = nodes[j].plan;
        }
        if (halts) continue;
        int32_t c[3];
        kd_cell_of(keys[i], c);
        ess_kd_box b;
        kd_cell_box(c, boxes[i], &b);
#pragma unroll
        for (int a = 0; a < 3; a++) {
            const int32_t s = ess_kd_slot(&plan, a, c[a]);
            if (j == run && s == rs[a]) {
                ess_kd_box_union(&acc[a], &b);
            } else {
                if (run != KP_NONE) kd_atomic_union(kp_slots_of(slots, run, N) + a * ESS_KD_MAX_SLOTS + rs[a], acc[a]);
                rs[a] = s;
                acc[a] = b;
            }
        }
        run = j;
    }
    /* The lanes' last runs: one flush for the warp where they all agree. */
    const int valid = run != KP_NONE;
    const unsigned vm = __ballot_sync(KD_FULL, valid);
    if (!vm) return;
    const int leader = __ffs((int)vm) - 1;
    const uint32_t lj = __shfl_sync(KD_FULL, run, leader);
#pragma unroll
    for (int a = 0; a < 3; a++) {
        const int32_t ls = __shfl_sync(KD_FULL, rs[a], leader);
        if (__all_sync(KD_FULL, !valid || (run == lj && rs[a] == ls))) {
            ess_kd_box b = acc[a];
            if (!valid) ess_kd_box_clear(&b);
            kd_warp_union(b);
            if (lane == leader) kd_atomic_union(kp_slots_of(slots, lj, N) + a * ESS_KD_MAX_SLOTS + ls, b);
        } else if (valid) {
            kd_atomic_union(kp_slots_of(slots, run, N) + a * ESS_KD_MAX_SLOTS + rs[a], acc[a]);
        }
    }
}

/* ---- choose ------------------------------------------------------------------- */

__global__ void __launch_bounds__(KP_THREADS)
    kp_choose_kernel(const kp_node *nodes, const kp_head *h, ess_kd_box *slots, int N, ess_kd_choice *dec)
{
    const uint32_t j = blockIdx.x * blockDim.x + threadIdx.x;
    if (j < h->count) kp_choose_node(nodes, j, slots, N, dec);
}

/* ---- the scans' inputs (counting iterators through these) -------------------------- */

struct kp_child_count {
    const ess_kd_choice *dec;
    const kp_head *h;
    __host__ __device__ uint32_t operator()(uint32_t j) const { return j < h->count && dec[j].split ? 2u : 0u; }
};

struct kp_cell_side {
    const uint64_t *keys;
    const uint32_t *node_of;
    const ess_kd_choice *dec;
    const kp_head *h;
    __host__ __device__ uint64_t operator()(uint32_t i) const
    {
        return i < h->cells ? kp_side(keys, node_of, dec, i) : 0ull;
    }
};

typedef thrust::transform_iterator<kp_child_count, thrust::counting_iterator<uint32_t>> kp_child_it;
typedef thrust::transform_iterator<kp_cell_side, thrust::counting_iterator<uint32_t>> kp_side_it;

/* ---- emit, scatter ---------------------------------------------------------------- */

/* L's sizes come from the header h; the first thread writes h[1]. */
__global__ void __launch_bounds__(KP_THREADS)
    kp_emit_kernel(kp_level L, kp_head *h, const kp_node *nodes, const ess_kd_choice *dec, const uint32_t *child,
                   const uint64_t *S, ess_node *out, kp_node *next)
{
    const uint32_t j = blockIdx.x * blockDim.x + threadIdx.x;
    L.count = h->count;
    L.cells = h->cells;
    L.base = h->base;
    if (j == 0) {
        /* fail stays as the build's memset left it or a node set it */
        const kp_head nh = kp_next_head(L, child, S);
        h[1].count = nh.count;
        h[1].cells = nh.cells;
        h[1].base = nh.base;
    }
    if (j < L.count && kp_emit_node(L, nodes, dec, child, S, out, next, j)) atomicOr(&h[1].fail, 1u);
}

__global__ void __launch_bounds__(KP_THREADS)
    kp_scatter_kernel(const kp_head *h, const uint64_t *keys, const uint32_t *boxes, const uint32_t *node_of,
                      const kp_node *nodes, const ess_kd_choice *dec, const uint32_t *child, const uint64_t *S,
                      uint64_t *nkeys, uint32_t *nboxes, uint32_t *nnode_of)
{
    const uint32_t i = blockIdx.x * blockDim.x + threadIdx.x;
    if (i < h->cells) kp_scatter_cell(i, keys, boxes, node_of, nodes, dec, child, S, nkeys, nboxes, nnode_of);
}

/* ---- the builder -------------------------------------------------------------------- */

/* The per-build arrays, sized by the n cells: node ids (two buffers), S, CUB's scratch. */
struct kp_work {
    uint32_t *node_of[2];
    uint64_t *S;
    kp_head *heads;            /* level l (1-based) at heads[l] */
    void *temp;
    size_t temp_bytes;
};

#define KP_HEADS (ESS_HIERARCHY_MAX_HEIGHT + KP_BATCH + 2)

static size_t kp_carve_work(void *base, uint64_t n, size_t temp_bytes, kp_work *w)
{
    char *b = (char *)base;
    size_t off = 0;
    for (int k = 0; k < 2; k++) {
        if (w) w->node_of[k] = (uint32_t *)(b + off);
        off += kd_align(sizeof(uint32_t) * (size_t)n);
    }
    if (w) w->S = (uint64_t *)(b + off);
    off += kd_align(sizeof(uint64_t) * (size_t)(n + 1));
    if (w) w->heads = (kp_head *)(b + off);
    off += kd_align(sizeof(kp_head) * KP_HEADS);
    if (w) {
        w->temp = b + off;
        w->temp_bytes = temp_bytes;
    }
    return off + kd_align(temp_bytes);
}

/* A per-level array of at least need elements of size bytes, doubling. */
static ess_status kp_level_array(ess_cuda_ctx *c, void **p, size_t *cap, size_t need, size_t size, const char *what,
                                 ess_error *err)
{
    if (*p && *cap >= need * size) return ESS_OK;
    size_t want = need * size, dbl = 2 * *cap;
    return kd_reserve(c, p, cap, want > dbl ? want : dbl, what, err);
}

/* The arrays of levels that hold at most cap nodes (cap <= n); the node
 * records of the current level, d_lvl[cur] (keep of them), are kept. */
static ess_status kp_level_arrays(ess_cuda_ctx *c, uint32_t cap, int N, int cur, uint32_t keep, ess_error *err)
{
    ess_cuda_kd *K = &c->kd;
    ess_status st = kp_level_array(c, &K->d_dec, &K->dec_cap, cap, sizeof(ess_kd_choice), "the k-d builder's decisions", err);
    if (!st) st = kp_level_array(c, &K->d_child, &K->child_cap, (size_t)cap + 1, sizeof(uint32_t),
                                 "the k-d builder's child indices", err);
    if (!st) st = kp_level_array(c, &K->d_lvl[cur ^ 1], &K->lvl_cap[cur ^ 1], cap, sizeof(kp_node),
                                 "the k-d builder's level nodes", err);
    if (!st && keep && K->lvl_cap[cur] < (size_t)cap * sizeof(kp_node)) {
        /* the current level's records move to a grown array (the stream is
         * idle here: the batch before ended with a readback) */
        void *old = K->d_lvl[cur];
        K->d_lvl[cur] = NULL;
        K->lvl_cap[cur] = 0;
        st = kp_level_array(c, &K->d_lvl[cur], &K->lvl_cap[cur], cap, sizeof(kp_node), "the k-d builder's level nodes",
                            err);
        if (!st) {
            cudaError_t e = ess_cuda_copy(c, K->d_lvl[cur], old, sizeof(kp_node) * (size_t)keep, cudaMemcpyDeviceToDevice);
            if (e != cudaSuccess) st = ess_cuda_fail(err, e, "cudaMemcpyAsync(cuda kd: moving %u level nodes)", keep);
        }
        cudaFree(old);
    } else if (!st && !keep) {
        st = kp_level_array(c, &K->d_lvl[cur], &K->lvl_cap[cur], cap, sizeof(kp_node), "the k-d builder's level nodes", err);
    }
    if (st) return st;
    const size_t nslots = kp_slot_boxes(cap, N);
    if (!K->d_slots || K->slots_cap < nslots * sizeof(ess_kd_box)) {
        char what[160];
        size_t dbl = K->slots_cap / sizeof(ess_kd_box) * 2, want = nslots > dbl ? nslots : dbl;
        snprintf(what, sizeof what, "the k-d builder's slots (%u nodes at %d bins)", cap, N);
        st = kd_reserve(c, &K->d_slots, &K->slots_cap, want * sizeof(ess_kd_box), what, err);
        if (st) return st;
        const uint64_t all = K->slots_cap / sizeof(ess_kd_box);
        kd_clear_kernel<<<kd_blocks(all, KP_THREADS), KP_THREADS, 0, c->stream>>>((ess_kd_box *)K->d_slots, all);
        ESS_CU_LAUNCH(err, "cuda kd clear kernel (slots)");
    }
    return ESS_OK;
}

ess_status ess_cuda_kd_parallel(ess_cuda_ctx *c, const ess_build_params *p, ess_hierarchy *tree, ess_phases *ph,
                                ess_error *err)
{
    ess_cuda_kd *K = &c->kd;
    const uint64_t n = K->n;
    const int N = (int)p->bins;
    kp_level L;
    memset(&L, 0, sizeof L);
    L.N = N;
    L.deep = p->halt == ESS_HALT_DEEP;
    L.mls3 = (uint64_t)p->mls * p->mls * p->mls;

    /* CUB's scratch for the larger of the two scans (the node scan has at
     * most n + 1 items too: every node of a level owns a cell) */
    size_t tb_cells = 0, tb_nodes = 0;
    {
        kp_side_it si(thrust::counting_iterator<uint32_t>(0), kp_cell_side{NULL, NULL, NULL, NULL});
        kp_child_it ci(thrust::counting_iterator<uint32_t>(0), kp_child_count{NULL, NULL});
        ESS_CU(err, cub::DeviceScan::ExclusiveSum(NULL, tb_cells, si, (uint64_t *)NULL, (uint32_t)(n + 1), c->stream),
               "cub::DeviceScan::ExclusiveSum(size query, cells)");
        ESS_CU(err, cub::DeviceScan::ExclusiveSum(NULL, tb_nodes, ci, (uint32_t *)NULL, (uint32_t)(n + 1), c->stream),
               "cub::DeviceScan::ExclusiveSum(size query, nodes)");
    }
    const size_t temp_bytes = tb_cells > tb_nodes ? tb_cells : tb_nodes;
    char what[160];
    snprintf(what, sizeof what, "the parallel builder's per-cell arrays (%llu cells)", (unsigned long long)n);
    ess_status st = kd_reserve(c, &K->d_work, &K->work_cap, kp_carve_work(NULL, n, temp_bytes, NULL), what, err);
    if (st) return st;
    kp_work W;
    kp_carve_work(K->d_work, n, temp_bytes, &W);
    /* the output: a tree whose every leaf owns a cell has at most 2n - 1 nodes */
    const uint64_t out_nodes = 2 * n > 1 ? 2 * n - 1 : 1;
    snprintf(what, sizeof what, "the k-d tree's nodes (at most %llu)", (unsigned long long)out_nodes);
    st = kd_reserve(c, &K->d_out, &K->out_cap, sizeof(ess_node) * (size_t)out_nodes, what, err);
    if (st) return st;
    L.out_cap = (uint32_t)out_nodes;

    ESS_CU(err, cudaEventRecord(K->ev[0], c->stream), "cudaEventRecord(cuda kd split)");
    /* the root */
    kp_node root;
    memset(&root, 0, sizeof root);
    st = ess_cuda_kd_root(c, root.lo, root.hi, err);
    if (st) return st;
    L.root_vol = ess_kd_volume(root.lo, root.hi);
    root.plan = ess_kd_plan_of(root.lo, root.hi, N, L.mls3);
    root.seg_begin = 0;
    root.seg_count = (uint32_t)n;
    root.parent = UINT32_MAX;
    root.depth = 1;
    root.halts = ess_kd_halts(L.root_vol, 1, L.deep, L.root_vol);
    st = kp_level_arrays(c, 1, N, 0, 0, err);
    if (st) return st;
    const kp_head root_head = {1u, (uint32_t)n, 0u, 0u};
    ESS_CU(err, ess_cuda_copy(c, K->d_lvl[0], &root, sizeof root, cudaMemcpyHostToDevice), "cudaMemcpyAsync(cuda kd root)");
    ESS_CU(err, cudaMemsetAsync(W.heads, 0, sizeof(kp_head) * KP_HEADS, c->stream), "cudaMemsetAsync(cuda kd headers)");
    ESS_CU(err, ess_cuda_copy(c, &W.heads[1], &root_head, sizeof root_head, cudaMemcpyHostToDevice),
           "cudaMemcpyAsync(cuda kd root's header)");
    ESS_CU(err, cudaMemsetAsync(W.node_of[0], 0, sizeof(uint32_t) * (size_t)n, c->stream),
           "cudaMemsetAsync(cuda kd root's cells)");

    if (K->d_slots && K->slots_dirty) {
        const uint64_t all = K->slots_cap / sizeof(ess_kd_box);
        kd_clear_kernel<<<kd_blocks(all, KP_THREADS), KP_THREADS, 0, c->stream>>>((ess_kd_box *)K->d_slots, all);
        ESS_CU_LAUNCH(err, "cuda kd clear kernel (slots)");
    }
    /* from here until the last level's choose, slots may hold boxes */
    K->slots_dirty = 1;

    /* Batches of KP_BATCH levels: the first level's nodes (count) and cells
     * are known on the host, the later ones only bounded. */
    uint32_t count = 1, cells = (uint32_t)n, base = 0;
    int nb = 0, cc = K->cur, cn = 0;   /* node records d_lvl[nb]; cells keys[cc]/boxes[cc], node_of[cn] */
    int level = 1;
    while (count) {
        if (level > ESS_HIERARCHY_MAX_HEIGHT)
            return ess_fail(err, ESS_E_INTERNAL, "cuda kd parallel: still %u nodes at level %d", count, level);
        /* level level + k holds at most min(cells, count 2^k) nodes: every
         * node owns a cell, and cells only leave */
        uint32_t bound[KP_BATCH + 1];
        for (int k = 0; k <= KP_BATCH; k++) {
            uint64_t b = (uint64_t)count << k;
            bound[k] = (uint32_t)(b < cells ? b : cells);
        }
        st = kp_level_arrays(c, bound[KP_BATCH], N, nb, count, err);
        if (st) return st;
        const unsigned rblocks = kd_blocks(((uint64_t)cells + KP_CH - 1) / KP_CH * 32, KP_THREADS);
        const unsigned cblocks = kd_blocks(cells, KP_THREADS);
        ess_kd_choice *dec = (ess_kd_choice *)K->d_dec;
        uint32_t *child = (uint32_t *)K->d_child;
        ess_kd_box *slots = (ess_kd_box *)K->d_slots;
        for (int k = 0; k < KP_BATCH; k++) {
            kp_head *h = &W.heads[level + k];
            const kp_node *nodes = (const kp_node *)K->d_lvl[nb];
            kp_node *next = (kp_node *)K->d_lvl[nb ^ 1];
            const uint64_t *keys = K->keys[cc];
            const uint32_t *boxes = K->boxes[cc];
            const uint32_t *node_of = W.node_of[cn];
            const unsigned nblocks = kd_blocks(bound[k], KP_THREADS);
            L.next_cap = bound[k + 1];
            kp_reduce_kernel<<<rblocks, KP_THREADS, 0, c->stream>>>(keys, boxes, node_of, h, nodes, slots, N);
            ESS_CU_LAUNCH(err, "cuda kd parallel reduce kernel");
            kp_choose_kernel<<<nblocks, KP_THREADS, 0, c->stream>>>(nodes, h, slots, N, dec);
            ESS_CU_LAUNCH(err, "cuda kd parallel choose kernel");
            size_t tb = W.temp_bytes;
            kp_child_it ci(thrust::counting_iterator<uint32_t>(0), kp_child_count{dec, h});
            ESS_CU(err, cub::DeviceScan::ExclusiveSum(W.temp, tb, ci, child, bound[k] + 1, c->stream),
                   "cub::DeviceScan::ExclusiveSum(child counts of up to %u nodes)", bound[k]);
            tb = W.temp_bytes;
            kp_side_it si(thrust::counting_iterator<uint32_t>(0), kp_cell_side{keys, node_of, dec, h});
            ESS_CU(err, cub::DeviceScan::ExclusiveSum(W.temp, tb, si, W.S, cells + 1, c->stream),
                   "cub::DeviceScan::ExclusiveSum(sides of up to %u cells)", cells);
            kp_emit_kernel<<<nblocks, KP_THREADS, 0, c->stream>>>(L, h, nodes, dec, child, W.S, (ess_node *)K->d_out,
                                                                  next);
            ESS_CU_LAUNCH(err, "cuda kd parallel emit kernel");
            kp_scatter_kernel<<<cblocks, KP_THREADS, 0, c->stream>>>(
                h, keys, boxes, node_of, nodes, dec, child, W.S, K->keys[cc ^ 1], K->boxes[cc ^ 1], W.node_of[cn ^ 1]);
            ESS_CU_LAUNCH(err, "cuda kd parallel scatter kernel");
            nb ^= 1;
            cc ^= 1;
            cn ^= 1;
        }
        /* the batch's headers: every level checked as the per-level loop did */
        kp_head hh[KP_BATCH + 1];
        ESS_CU(err, ess_cuda_copy(c, hh, &W.heads[level], sizeof hh, cudaMemcpyDeviceToHost),
               "cuda kd parallel levels %d..%d (%u nodes, %u cells at the first)", level, level + KP_BATCH - 1, count,
               cells);
        for (int k = 0; k < KP_BATCH; k++) {
            const kp_head &a = hh[k], &b = hh[k + 1];
            if (b.fail || b.count > 2 * a.count || b.count > bound[k + 1] || b.cells > a.cells ||
                (b.count == 0) != (b.cells == 0) || b.base != a.base + a.count || (uint64_t)b.base + b.count > out_nodes)
                return ess_fail(err, ESS_E_INTERNAL,
                                "cuda kd parallel: level %d of %u nodes and %u cells gave %u and %u%s", level + k,
                                a.count, a.cells, b.count, b.cells, b.fail ? " (arrays too small)" : "");
        }
        count = hh[KP_BATCH].count;
        cells = hh[KP_BATCH].cells;
        base = hh[KP_BATCH].base;
        level += KP_BATCH;
    }
    ESS_CU(err, cudaEventRecord(K->ev[1], c->stream), "cudaEventRecord(cuda kd split)");
    ESS_CU(err, cudaEventSynchronize(K->ev[1]), "cuda kd parallel split");
    K->slots_dirty = 0;
    /* the partition overwrote the sorted cells */
    K->n = 0;
    float f = 0.0f;
    ESS_CU(err, cudaEventElapsedTime(&f, K->ev[0], K->ev[1]), "cudaEventElapsedTime(cuda kd split)");
    ess_phases_add(ph, "split", (double)f);

    double t0 = ess_cuda_now_ms();
    ess_node *host = (ess_node *)malloc(sizeof(ess_node) * (size_t)base);
    if (!host) return ess_fail(err, ESS_E_NOMEM, "cuda kd: out of host memory for %u nodes", base);
    cudaError_t e = ess_cuda_copy(c, host, K->d_out, sizeof(ess_node) * (size_t)base, cudaMemcpyDeviceToHost);
    if (e != cudaSuccess) {
        free(host);
        return ess_cuda_fail(err, e, "cudaMemcpyAsync(%u k-d nodes to the host)", base);
    }
    ess_phases_add(ph, "download", ess_cuda_now_ms() - t0);
    tree->nodes = host;
    tree->count = base;
    return ESS_OK;
}
