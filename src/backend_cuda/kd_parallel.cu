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
 *   reduce   a warp per 256 consecutive cells, a lane per 8 of them: each
 *            lane folds its cells into one running box per axis while
 *            (node, slot) stays the same (consecutive cells of a segment
 *            are Morton neighbours, so it mostly does), and flushes it with
 *            atomic min/max into the node's slots; the lanes' last boxes
 *            are first united per (node, slot) across the warp (match and
 *            reduce) and flushed once each. At up to 4 bins the flushes
 *            into the nodes of a warp's first and last cell are staged in
 *            shared memory and reach global memory once per block
 *            (kp_stage); the others, and every flush at more bins, go to
 *            global memory. Cells of small nodes (kp_small: at most
 *            KP_SMALL cells by default, ESSBENCH_CUDA_KD_SMALL otherwise;
 *            bins <= 4) are left to choose; a level without other nodes
 *            to split (the header's big count, from emit) returns at once.
 *   choose   a warp per node: a small node's lanes unite its cells'
 *            boxes by slot themselves, in registers, then across the warp;
 *            the others' slots are read and cleared for the next level
 *            (all slots are empty at the start of every level: a fresh
 *            allocation is filled once). At up to 4 bins the warp decides,
 *            a lane a candidate plane (kp_warp_choose), else lane 0 with
 *            ess_kd_choose; each block sums its chunk's child counts (0
 *            or 2).
 *   scan     the children's indices in the next level (a scan of those
 *            counts), and the scan of the cells' sides, 1 (goes left) or
 *            2^32 (goes right), -> S: left and right ranks in one 64-bit
 *            sum, in one pass (each block publishes its chunk's sum and
 *            adds up those of the chunks before it).
 *   emit + scatter, one launch: a thread per node emits its output node
 *            (first_child known now) and its children's records (boxes,
 *            plans, halting, segments from S at its segment's ends); a
 *            thread per cell moves it, stable, into its child's segment;
 *            cells of leaves are dropped.
 * choose and scan run on the same number of blocks a level (sized by the
 * host from the level's bounds, kp_parts), each owning one contiguous
 * chunk of the nodes and one of the cells (kp_chunk): the nodes' scan is
 * choose's sum per chunk, then scan's rescan of each chunk from the sums
 * before it; the cells' is one pass (a look-back), so a level costs four
 * plain launches (CUB's device scans cost two launches each and a dispatch
 * on the host).
 * Where the kernels run as sm_90+ code, the four go by programmatic
 * dependent launch (kp_launch, kp_after_previous): each may be scheduled
 * while the one before it still runs and waits on the GPU, not behind a
 * launch gap, for that one's writes; on small volumes the gaps were most of
 * a level's ~45 us. ESSBENCH_CUDA_KD_NO_PDL=1 launches them plainly (A/B).
 * The kernels read a level's sizes (nodes, cells, output index) from a
 * header in device memory that the level before wrote (kp_head), so the
 * host enqueues KP_BATCH levels at a time (half as many once the levels
 * shrink), every launch sized for the most the level can hold (cells never
 * grow; nodes at most double and never exceed the cells), and reads the
 * headers back once a batch. A host round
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
 * the level loop item by item on the host against a recursion. The warp's
 * decision (kp_warp_choose) is choose's device-only counterpart of
 * kp_choose_node at up to 4 bins; test_cuda_kd checks the GPU's trees,
 * built with it, against the same recursion at 2 to 4 bins and with
 * ess_kd_choose at 7 and 255.
 *
 * Memory: per cell 8 (node ids, two buffers) + 8 (S) bytes besides the
 * cells' own 24; per node a level may hold (at most one per cell) 2 x 84
 * (records) + 60 (decision) + 4 (child index) + slots; the output, 32 bytes
 * a node, for the most nodes a tree of n cells can have (2n - 1: every leaf
 * owns a cell). The level arrays are reserved for n nodes before the split
 * starts where that takes at most a quarter of the free memory, else grown
 * per batch.
 *
 * Deep trees of few cells (at most KP_TASK_CELLS) leave the levels once a
 * level holds no node of more than ESSBENCH_CUDA_KD_TASKS cells (KP_TASKS
 * by default) that may split: the level kernels return at once from then
 * on, and one persistent kernel builds the rest node by node as tasks
 * (kd_tasks.cuh), then numbers them breadth first by a sort
 * (kd_level.cuh's kp_task_key). On N-body 256^3 and 512^3 the levels were
 * tens of microseconds each of dependent launches on a few thousand cells;
 * as tasks a node waits for its parent only (bench/RESULTS.md, eleventh
 * session). The trees are the same either way (test_cuda_kd).
 *
 * Phases: split (events around the levels), tasks and order (the task
 * kernel, its numbering; only where tasks ran), download, and numbering
 * (host, only where the tasks' sort keys overflowed). */
#include <stdlib.h>
#include <string.h>

#include <cub/block/block_reduce.cuh>
#include <cub/block/block_scan.cuh>

#include "kd.cuh"
#include "kd_level.cuh"

#define KP_THREADS 256
#define KP_K 8                       /* cells per lane of the reduce */
#define KP_CH (32 * KP_K)            /* cells per warp of the reduce */
#define KP_NONE 0xffffffffu
#define KP_BATCH 8                   /* levels enqueued per host round trip */
#define KP_ITEMS 4                   /* items per thread of a scan tile */
#define KP_TILE (KP_THREADS * KP_ITEMS)
#define KP_PARTS_PER_SM 8            /* blocks of the chunked kernels, per SM */

/* the warp's union of slots and its decision (choose and the tasks), then
 * the tasks: their kernels and host side */
#include "kd_warp.cuh"
#include "kd_tasks.cuh"

/* ---- programmatic dependent launch -------------------------------------------------
 * Every level kernel calls this first, before it touches memory. On sm_90+
 * it lets the next kernel of the stream be scheduled now, then waits until
 * the kernel before it has completed and its writes are visible.
 *
 * Triggering at the very start is safe: the trigger only lets the next
 * grid be scheduled (and it fires once every block of this grid has
 * started, so the next grid's blocks never take an SM this one still needs
 * for blocks that have not started). What makes reads safe is the wait:
 * cudaGridDependencySynchronize returns only once the grid before has
 * completely finished and flushed its memory, however early it triggered.
 * Since every level kernel waits before its first access, a kernel past
 * its wait knows the one before it finished, which itself got past its own
 * wait only after the one before that had finished, and so on: the chain
 * is as ordered as plain launches for reads and writes alike (no kernel
 * overwrites what an earlier one may still read), only the gaps overlap.
 * A level kernel that waited later, or not at all, would break that.
 * Compiled for an older architecture (the compute_75 PTX) it is empty,
 * and kp_pdl then keeps the launches plain. */
__device__ __forceinline__ void kp_after_previous()
{
#if defined(__CUDA_ARCH__) && __CUDA_ARCH__ >= 900
    cudaTriggerProgrammaticLaunchCompletion();
    cudaGridDependencySynchronize();
#endif
}

/* A level that the tasks build (kp_wide): its level kernels return at
 * once, and so do those of the levels after it in the batch (no nodes). */
__device__ __forceinline__ bool kp_to_tasks(const kp_head *h) { return h->count && !h->wide; }

static size_t kp_slot_boxes(uint32_t count, int N)
{
    const uint32_t G = ESS_KD_MAX_SLOTS / (uint32_t)(N + 1);
    return (size_t)((count + G - 1) / G) * (3 * ESS_KD_MAX_SLOTS);
}

/* ---- reduce ------------------------------------------------------------------- */

/* The reduce's staging of slot boxes in shared memory (bins <= 4): each warp
 * keeps the slots of the nodes of its first and its last cell, the only two
 * of its 256 cells' nodes that may go on into another warp's cells (a node
 * between them lies wholly inside this warp's cells). Flushes into those go
 * to shared memory; at the end the block unites the entries of equal nodes
 * (node ids never decrease along the cells, so equal entries are
 * neighbours) and flushes each non-empty box once into global memory. At
 * the top levels every warp's cells belong to one or two nodes, whose few
 * slots, a handful of cache lines, took hundreds of thousands of global
 * atomics a level (Menger 729^3: 126 us for the root; bench/RESULTS.md, tenth
 * session); other nodes keep the global atomics, which few lanes share. */
#define KP_STAGE_ENTRIES (2 * KP_THREADS / 32)
#define KP_STAGE_BOXES (3 * KP_SMALL_SLOTS)

struct kp_stage {
    uint32_t node[KP_STAGE_ENTRIES];
    ess_kd_box box[KP_STAGE_ENTRIES][KP_STAGE_BOXES];
};

/* Union of b into node j's slot s of axis a: staged when j is one of the
 * warp's two entries (e0, e0 + 1 of st), else straight into the slots. */
__device__ __forceinline__ void kp_fold(kp_stage *st, int e0, bool staged, ess_kd_box *slots, int N, uint32_t j,
                                        int a, int32_t s, const ess_kd_box &b)
{
    if (staged) {
        const int e = j == st->node[e0] ? e0 : (j == st->node[e0 + 1] ? e0 + 1 : -1);
        if (e >= 0) {
            kd_atomic_union(&st->box[e][a * KP_SMALL_SLOTS + s], b);
            return;
        }
    }
    kd_atomic_union(kp_slots_of(slots, j, N) + a * ESS_KD_MAX_SLOTS + s, b);
}

__global__ void __launch_bounds__(KP_THREADS, 2)
    kp_reduce_kernel(const uint64_t *keys, const uint32_t *boxes, const uint32_t *node_of, const kp_head *h,
                     const kp_node *nodes, ess_kd_box *slots, int N, uint32_t small)
{
    __shared__ kp_stage st;
    kp_after_previous();   /* before reading the header */
    /* a level of small nodes and leaves only: choose does it all; a level
     * for the tasks: they do */
    if (h->big == 0 || kp_to_tasks(h)) return;
    const uint32_t cells = h->cells;
    const int lane = threadIdx.x & 31, warp = threadIdx.x >> 5, e0 = 2 * warp;
    const uint64_t wbase = ((uint64_t)blockIdx.x * blockDim.x + threadIdx.x - lane) * KP_K;
    const uint64_t base = wbase + (uint64_t)lane * KP_K;
    const bool staged = N < KP_SMALL_SLOTS;
    if (staged) {
        for (int t = threadIdx.x; t < KP_STAGE_ENTRIES * KP_STAGE_BOXES; t += KP_THREADS)
            ess_kd_box_clear(&st.box[t / KP_STAGE_BOXES][t % KP_STAGE_BOXES]);
        if (lane < 2) {
            const uint64_t i = lane ? wbase + KP_CH - 1 : wbase;
            st.node[e0 + lane] = wbase < cells ? node_of[i < cells ? i : cells - 1] : KP_NONE;
        }
        __syncthreads();
    }
    uint32_t run = KP_NONE;            /* the node of the running boxes */
    int32_t rs[3] = {0, 0, 0};         /* their slots */
    ess_kd_box acc[3];
    uint32_t cj = KP_NONE;             /* the node whose plan is loaded */
    ess_kd_plan plan;
    kp_bounds bd;                      /* its slot boundaries, at up to 4 bins */
    int halts = 1;
    /* the lane's cells, all loads in flight at once (one cell after the
     * other, a lane waited a memory latency a cell) */
    uint32_t nj[KP_K], bx[KP_K];
    uint64_t ky[KP_K];
#pragma unroll
    for (int k = 0; k < KP_K; k++) {
        const uint64_t i = base + (uint64_t)k;
        const bool in = i < cells;
        nj[k] = in ? node_of[i] : KP_NONE;
        ky[k] = in ? keys[i] : 0;
        bx[k] = in ? boxes[i] : 0;
    }
#pragma unroll
    for (int k = 0; k < KP_K; k++) {
        /* a lane's cells are consecutive: Morton neighbours, mostly of one
         * node and slot, so that a lane mostly ends with one run */
        const uint32_t j = nj[k];
        if (j == KP_NONE) break;
        if (j != cj) {
            cj = j;
            halts = nodes[j].halts || kp_small(nodes[j], N, small);
            plan = nodes[j].plan;
            if (staged) bd = kp_bounds_of(&plan);
        }
        if (halts) continue;
        int32_t c[3];
        kd_cell_of(ky[k], c);
        ess_kd_box b;
        kd_cell_box(c, bx[k], &b);
#pragma unroll
        for (int a = 0; a < 3; a++) {
            const int32_t s = staged ? kp_slot(bd, a, c[a]) : ess_kd_slot(&plan, a, c[a]);
            if (j == run && s == rs[a]) {
                ess_kd_box_union(&acc[a], &b);
            } else {
                if (run != KP_NONE) kp_fold(&st, e0, staged, slots, N, run, a, rs[a], acc[a]);
                rs[a] = s;
                acc[a] = b;
            }
        }
        run = j;
    }
    /* The lanes' last runs: one flush per (node, slot) of the warp. */
    const int valid = run != KP_NONE;
#if __CUDA_ARCH__ >= 800
#pragma unroll
    for (int a = 0; a < 3; a++) {
        const unsigned long long key = valid ? ((unsigned long long)run << 32) | (uint32_t)rs[a] : ~0ull;
        const unsigned group = __match_any_sync(KD_FULL, key);
        if (!valid) continue;
        ess_kd_box b;
#pragma unroll
        for (int c = 0; c < 3; c++) {
            b.lo[c] = __reduce_min_sync(group, acc[a].lo[c]);
            b.hi[c] = __reduce_max_sync(group, acc[a].hi[c]);
        }
        if (lane == __ffs((int)group) - 1) kp_fold(&st, e0, staged, slots, N, run, a, rs[a], b);
    }
#else
    /* (no warp reductions before sm_80: each lane flushes its own) */
    if (valid)
        for (int a = 0; a < 3; a++) kp_fold(&st, e0, staged, slots, N, run, a, rs[a], acc[a]);
#endif
    if (!staged) return;
    /* The block's entries: thread (e, b) unites box b of entry e and of the
     * entries after it with the same node, if e is the first of them. */
    __syncthreads();
    for (int t = threadIdx.x; t < KP_STAGE_ENTRIES * KP_STAGE_BOXES; t += KP_THREADS) {
        const int e = t / KP_STAGE_BOXES, bx = t % KP_STAGE_BOXES;
        const uint32_t j = st.node[e];
        if (j == KP_NONE || (e > 0 && st.node[e - 1] == j)) continue;
        ess_kd_box u = st.box[e][bx];
        for (int f = e + 1; f < KP_STAGE_ENTRIES && st.node[f] == j; f++) ess_kd_box_union(&u, &st.box[f][bx]);
        if (!ess_kd_box_empty(&u))
            kd_atomic_union(kp_slots_of(slots, j, N) + (bx / KP_SMALL_SLOTS) * ESS_KD_MAX_SLOTS + bx % KP_SMALL_SLOTS, u);
    }
}

/* ---- the chunked kernels: choose, the two scans ---------------------------------------
 * They run on the level's number of blocks, parts: block b owns the b-th
 * contiguous chunk of a level's nodes and the b-th of its cells (sizes from
 * the header; the scan's chunk of cells is the block's ticket's). The
 * nodes' scan is a sum per chunk (choose's, in node_part[b]) followed by a
 * rescan of each chunk from the sum of the parts before it; the cells' is
 * one pass (kp_scan_kernel). A level is four launches whose host cost is a
 * <<<>>> each (CUB's device scans were two launches each, with their
 * dispatch). The last block writes the total after the last item. */

/* The sum over the block of each thread's v (every thread gets it). */
template <typename V> __device__ __forceinline__ V kp_block_sum(V v)
{
    typedef cub::BlockReduce<V, KP_THREADS> R;
    __shared__ typename R::TempStorage tmp;
    __shared__ V total;
    v = R(tmp).Sum(v);
    if (threadIdx.x == 0) total = v;
    __syncthreads();
    v = total;
    __syncthreads();
    return v;
}

/* The sum of part[0..b). */
template <typename V> __device__ __forceinline__ V kp_parts_before(const V *part, uint32_t b)
{
    V v = 0;
    for (uint32_t t = threadIdx.x; t < b; t += KP_THREADS) v += part[t];
    return kp_block_sum<V>(v);
}

/* out[i] = carry + the sum of value(lo..i) exclusive, for i in [lo, hi);
 * returns carry plus the chunk's sum. */
template <typename V, class F>
__device__ __forceinline__ V kp_scan_chunk(uint32_t lo, uint32_t hi, V carry, const F &value, V *out)
{
    typedef cub::BlockScan<V, KP_THREADS> Scan;
    __shared__ typename Scan::TempStorage tmp;
    for (uint32_t t0 = lo; t0 < hi; t0 += KP_TILE) {
        V v[KP_ITEMS];
#pragma unroll
        for (int k = 0; k < KP_ITEMS; k++) {
            const uint32_t i = t0 + threadIdx.x * KP_ITEMS + k;
            v[k] = i < hi ? value(i) : V(0);
        }
        V sum;
        Scan(tmp).ExclusiveSum(v, v, sum);
#pragma unroll
        for (int k = 0; k < KP_ITEMS; k++) {
            const uint32_t i = t0 + threadIdx.x * KP_ITEMS + k;
            if (i < hi) out[i] = carry + v[k];
        }
        carry += sum;
        __syncthreads();
    }
    return carry;
}

/* choose, a warp per node, and the chunk's child count (0 or 2 a node)
 * into node_part. At up to 4 bins every lane gets the node's slots: a small
 * node's cells are shared by the warp's lanes (lane l takes l, l + 32)
 * and their slot boxes united across the warp (one thread walking up to 64
 * cells in turn was most of a level's time on small volumes,
 * bench/RESULTS.md, fifth session); a larger one's are read from the
 * reduce's slots, which the lanes then clear for the next level. The warp
 * decides (kp_warp_choose). At more bins lane 0 decides from the slots in
 * place (kp_choose_slots), as does it for a node that halts. */
__global__ void __launch_bounds__(KP_THREADS, 2)
    kp_choose_kernel(const kp_node *nodes, const kp_head *h, const uint64_t *keys, const uint32_t *boxes,
                     ess_kd_box *slots, int N, uint32_t small, ess_kd_choice *dec, uint32_t *node_part,
                     uint32_t parts)
{
    kp_after_previous();
    if (kp_to_tasks(h)) return;
    uint32_t lo, hi, sum = 0;
    kp_chunk(h->count, blockIdx.x, parts, &lo, &hi);
    const uint32_t lane = threadIdx.x & 31;
    for (uint32_t j = lo + (threadIdx.x >> 5); j < hi; j += KP_THREADS / 32) {
        const kp_node *n = &nodes[j];
        int split = 0;
        if (n->halts || N >= KP_SMALL_SLOTS) {
            if (lane == 0) {
                dec[j] = kp_choose_slots(nodes, j, slots, N);
                split = dec[j].split;
            }
        } else {
            ess_kd_box s[KP_STAGE_BOXES];
            if (kp_small(*n, N, small)) {
                kp_small_slots_of<KP_AHEAD>(n, kp_cells{keys, boxes}, lane, 32, s);
                kp_warp_slots(s);
            } else {
                ess_kd_box *g = kp_slots_of(slots, j, N);
#pragma unroll
                for (int a = 0; a < 3; a++)
#pragma unroll
                    for (int t = 0; t < KP_SMALL_SLOTS; t++) {
                        /* the node's N + 1 slots an axis (the next node's follow) */
                        if (t <= N) s[a * KP_SMALL_SLOTS + t] = g[a * ESS_KD_MAX_SLOTS + t];
                        else ess_kd_box_clear(&s[a * KP_SMALL_SLOTS + t]);
                    }
                /* every lane has read them: empty for the next level */
                __syncwarp();
                if (lane < KP_STAGE_BOXES && (int)(lane % KP_SMALL_SLOTS) <= N)
                    ess_kd_box_clear(&g[(lane / KP_SMALL_SLOTS) * ESS_KD_MAX_SLOTS + lane % KP_SMALL_SLOTS]);
            }
            const ess_kd_plan plan = n->plan;
            int32_t nlo[3], nhi[3];
            for (int a = 0; a < 3; a++) {
                nlo[a] = n->lo[a];
                nhi[a] = n->hi[a];
            }
            split = kp_warp_choose(plan, nlo, nhi, s, lane, &dec[j]) && lane == 0;
        }
        sum += split ? 2u : 0u;
    }
    sum = kp_block_sum<uint32_t>(sum);
    if (threadIdx.x == 0) node_part[blockIdx.x] = sum;
}

/* The level's two scans in one launch.
 * The children's indices (child[count] their number): block b rescans its
 * chunk of the nodes from choose's node_part.
 * The cells' sides -> S (S[cells] the totals) in one pass: a block takes
 * its chunk of the cells by ticket (the header's, in the order blocks get
 * here, so that every chunk before a block's is held by a block that is
 * already running), publishes the chunk's sum in cell_part with KP_READY
 * set (one 64-bit store: the flag travels with the value), adds up the
 * sums of the chunks before it as they appear, and writes its chunk from
 * there. No block waits on more than the others' sums, which none of them
 * waits for: there is no chain of blocks. As two launches (the sums, then
 * the rescan) the second cost about 4 us a level under ncu, most of its
 * time (bench/RESULTS.md, ninth session). cell_part is all clear when this
 * starts: kp_root_kernel clears it, emit after every scan. */
#define KP_READY (1ull << 63)   /* a cell_part entry that is published; sums stay below 2^63 (the cells pass
                                   refuses 2^31 cells or more) */

/* part[b], once published (spins until then). */
__device__ __forceinline__ uint64_t kp_published(const uint64_t *p)
{
    const volatile unsigned long long *v = (const volatile unsigned long long *)p;
    uint64_t x;
    while (!((x = *v) & KP_READY)) {
    }
    return x & ~KP_READY;
}

/* Publishes chunk t's sum (the block's) and returns the sum of the chunks
 * before it (every thread). */
__device__ __forceinline__ uint64_t kp_publish_look_back(uint64_t *part, uint32_t t, uint64_t sum)
{
    if (threadIdx.x == 0) *(volatile unsigned long long *)&part[t] = sum | KP_READY;
    uint64_t before = 0;
    for (uint32_t b = threadIdx.x; b < t; b += KP_THREADS) before += kp_published(&part[b]);
    return kp_block_sum<uint64_t>(before);
}

__global__ void __launch_bounds__(KP_THREADS)
    kp_scan_kernel(kp_head *h, const ess_kd_choice *dec, const uint32_t *node_part, uint32_t *child,
                   const uint64_t *keys, const uint32_t *node_of, uint64_t *cell_part, uint64_t *S, uint32_t parts)
{
    kp_after_previous();
    if (kp_to_tasks(h)) return;
    const uint32_t count = h->count, cells = h->cells;
    uint32_t lo, hi;
    kp_chunk(count, blockIdx.x, parts, &lo, &hi);
    const uint32_t end = kp_scan_chunk<uint32_t>(
        lo, hi, kp_parts_before(node_part, blockIdx.x), [&](uint32_t j) { return dec[j].split ? 2u : 0u; }, child);
    if (blockIdx.x == parts - 1 && threadIdx.x == 0) child[count] = end;

    __shared__ uint32_t ticket;
    if (threadIdx.x == 0) ticket = atomicAdd(&h->ticket, 1u);
    __syncthreads();
    const uint32_t t = ticket;
    kp_chunk(cells, t, parts, &lo, &hi);
    const auto side = [&](uint32_t i) { return kp_side(keys, node_of, dec, i); };
    if (hi - lo <= KP_TILE) {
        /* one tile (the usual chunk, kp_parts): its sides read once */
        typedef cub::BlockScan<uint64_t, KP_THREADS> Scan;
        __shared__ typename Scan::TempStorage tmp;
        uint64_t v[KP_ITEMS], sum;
#pragma unroll
        for (int k = 0; k < KP_ITEMS; k++) {
            const uint32_t i = lo + threadIdx.x * KP_ITEMS + k;
            v[k] = i < hi ? side(i) : 0u;
        }
        Scan(tmp).ExclusiveSum(v, v, sum);
        const uint64_t before = kp_publish_look_back(cell_part, t, sum);
#pragma unroll
        for (int k = 0; k < KP_ITEMS; k++) {
            const uint32_t i = lo + threadIdx.x * KP_ITEMS + k;
            if (i < hi) S[i] = before + v[k];
        }
        if (t == parts - 1 && threadIdx.x == 0) S[cells] = before + sum;
        return;
    }
    /* more: the sum, then the rescan (read twice) */
    uint64_t sum = 0;
    for (uint32_t i = lo + threadIdx.x; i < hi; i += KP_THREADS) sum += side(i);
    const uint64_t total = kp_scan_chunk<uint64_t>(lo, hi, kp_publish_look_back(cell_part, t, kp_block_sum<uint64_t>(sum)), side, S);
    if (t == parts - 1 && threadIdx.x == 0) S[cells] = total;
}

/* ---- emit, scatter ---------------------------------------------------------------- */

/* emit and scatter in one launch: thread i emits node i (i < count: a
 * level never has more nodes than cells) and moves cell i. L's sizes come
 * from the header h; the first thread writes h[1]. */
__global__ void __launch_bounds__(KP_THREADS)
    kp_emit_scatter_kernel(kp_level L, kp_head *h, const kp_node *nodes, const ess_kd_choice *dec,
                           const uint32_t *child, const uint64_t *S, ess_node *out, kp_node *next,
                           const uint64_t *keys, const uint32_t *boxes, const uint32_t *node_of, uint64_t *nkeys,
                           uint32_t *nboxes, uint32_t *nnode_of, uint64_t *cell_part, uint32_t parts)
{
    kp_after_previous();
    if (kp_to_tasks(h)) return;
    const uint32_t i = blockIdx.x * blockDim.x + threadIdx.x;
    /* the scan's published sums, clear for the next level's (parts is
     * at most the cells: kp_parts) */
    if (i < parts) cell_part[i] = 0;
    L.count = h->count;
    L.cells = h->cells;
    L.base = h->base;
    if (i == 0) {
        /* fail stays as the build's memset left it or a node set it */
        const kp_head nh = kp_next_head(L, child, S);
        h[1].count = nh.count;
        h[1].cells = nh.cells;
        h[1].base = nh.base;
        /* without tasks every node is wide (kp_wide): the level kernels go on */
        if (!L.tasks) h[1].wide = 1;
    }
    uint32_t big = 0, wide = 0;
    if (i < L.count && kp_emit_node(L, nodes, dec, child, S, out, next, i, &big, &wide)) atomicOr(&h[1].fail, 1u);
    /* one atomic a block: a thread's each met the others' on one address */
    big = kp_block_sum<uint32_t>(big);
    if (threadIdx.x == 0 && big) atomicAdd(&h[1].big, big);
    if (L.tasks) {
        wide = kp_block_sum<uint32_t>(wide);
        if (threadIdx.x == 0 && wide) atomicAdd(&h[1].wide, wide);
    }
    if (i < L.cells) kp_scatter_cell(i, keys, boxes, node_of, nodes, dec, child, S, nkeys, nboxes, nnode_of);
}

/* ---- the builder -------------------------------------------------------------------- */

/* The chunked kernels' blocks for a level of at most `nodes` nodes and
 * `cells` cells: a part per tile of cells, or per 32 nodes if that is more
 * (choose takes a node a warp), at least 1 and at most `most`. Sized per
 * level from the batch's bounds: the top levels hold a few nodes, and
 * parts sized for a node a cell (860 blocks on N-body 512^3) mostly found
 * no node to choose and a few cells to scan, yet each ran its block sums
 * and summed the parts before it. */
static uint32_t kp_parts(uint64_t nodes, uint64_t cells, uint32_t most)
{
    const uint64_t tiles = (cells + KP_TILE - 1) / KP_TILE, warps = (nodes + 31) / 32;
    const uint64_t want = tiles > warps ? tiles : warps;
    return (uint32_t)(want < 1 ? 1 : want < most ? want : most);
}

/* Whether the level kernels go by programmatic dependent launch, decided at
 * the context's first build (c->kd_pdl -1: not yet; ESSBENCH_CUDA_KD_NO_PDL=1
 * made it 0 at create). Only where the loaded code was compiled for sm_90+
 * (kp_after_previous waits there): ptxVersion is the virtual architecture
 * the code was compiled from (90 for the sm_90 machine code), so the
 * compute_75 PTX JIT-compiled on a newer card (binaryVersion >= 90, but no
 * wait in it) is launched plainly. The level kernels are one module, so one
 * of them tells. */
static ess_status kp_pdl(ess_cuda_ctx *c, ess_error *err)
{
    if (c->kd_pdl >= 0) return ESS_OK;
    cudaFuncAttributes fa;
    ESS_CU(err, cudaFuncGetAttributes(&fa, kp_choose_kernel), "cudaFuncGetAttributes(cuda kd choose kernel)");
    c->kd_pdl = fa.binaryVersion >= 90 && fa.ptxVersion >= 90;
    return ESS_OK;
}

/* A level kernel of blocks x KP_THREADS on the stream; with pdl, allowed
 * to start before the kernel ahead of it in the stream ends
 * (kp_after_previous). The first level's first kernel follows the plain
 * work of the build's start (copies, memsets, maybe the slots' clear
 * kernel) and is still correct: only a kernel ahead of it can overlap, a
 * plain one triggers implicitly as its blocks end, and the wait covers its
 * writes all the same; copies and memsets are waited for as usual. Errors
 * are left for the caller's ESS_CU_LAUNCH, as with <<<>>>: cudaGetLastError
 * also returns a failed cudaLaunchKernelEx's. */
template <typename... P, typename... A>
static void kp_launch(bool pdl, unsigned blocks, cudaStream_t s, void (*kernel)(P...), A... args)
{
    if (!pdl) {
        kernel<<<blocks, KP_THREADS, 0, s>>>(args...);
        return;
    }
    cudaLaunchAttribute attr = {};
    attr.id = cudaLaunchAttributeProgrammaticStreamSerialization;
    attr.val.programmaticStreamSerializationAllowed = 1;
    cudaLaunchConfig_t cfg = {};
    cfg.gridDim = dim3(blocks);
    cfg.blockDim = dim3(KP_THREADS);
    cfg.dynamicSmemBytes = 0;
    cfg.stream = s;
    cfg.attrs = &attr;
    cfg.numAttrs = 1;
    (void)cudaLaunchKernelEx(&cfg, kernel, args...);
}

/* The per-build arrays, sized by the n cells: node ids (two buffers), S;
 * the headers; the chunked kernels' per-block sums. */
struct kp_work {
    uint32_t *node_of[2];
    uint64_t *S;
    kp_head *heads;            /* level l (1-based) at heads[l] */
    uint32_t *node_part;       /* [parts] */
    uint64_t *cell_part;       /* [parts] */
    kp_queue *queue;           /* the tasks' counters */
};

#define KP_HEADS (ESS_HIERARCHY_MAX_HEIGHT + KP_BATCH + 2)

static size_t kp_carve_work(void *base, uint64_t n, uint32_t parts, kp_work *w)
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
    if (w) w->node_part = (uint32_t *)(b + off);
    off += kd_align(sizeof(uint32_t) * parts);
    if (w) w->cell_part = (uint64_t *)(b + off);
    off += kd_align(sizeof(uint64_t) * parts);
    if (w) w->queue = (kp_queue *)(b + off);
    return off + kd_align(sizeof(kp_queue));
}

/* A per-level array of at least need elements of size bytes, doubling. */
static ess_status kp_level_array(ess_cuda_ctx *c, void **p, size_t *cap, size_t need, size_t size, const char *what,
                                 ess_error *err)
{
    if (*p && *cap >= need * size) return ESS_OK;
    size_t want = need * size, dbl = 2 * *cap;
    return kd_reserve(c, p, cap, want > dbl ? want : dbl, what, err);
}

/* The bytes of the level arrays for levels of at most cap nodes
 * (kp_level_arrays allocates them). */
static size_t kp_level_bytes(uint32_t cap, int N)
{
    return (size_t)cap * (sizeof(ess_kd_choice) + 2 * sizeof(kp_node)) + ((size_t)cap + 1) * sizeof(uint32_t) +
           kp_slot_boxes(cap, N) * sizeof(ess_kd_box);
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

/* The root's record, and where the level kernels run (heads non-null)
 * their headers, all zero but the root level's (heads[1]), and the scans'
 * published sums, none. */
__global__ void kp_root_kernel(kp_node root, kp_node *rec, kp_head root_head, kp_head *heads, uint64_t *cell_part,
                               uint32_t parts)
{
    if (threadIdx.x == 0) *rec = root;
    if (!heads) return;
    for (uint32_t b = threadIdx.x; b < parts; b += blockDim.x) cell_part[b] = 0;
    for (uint32_t k = threadIdx.x; k < KP_HEADS; k += blockDim.x) {
        kp_head h;
        memset(&h, 0, sizeof h);
        heads[k] = k == 1 ? root_head : h;
    }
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
    L.small = c->kd_small;
    /* Tasks where the levels are many and narrow: deep trees of few
     * cells (bench/RESULTS.md, eleventh session: shallow trees and wide
     * volumes built slower with them) */
    L.tasks = p->halt == ESS_HALT_DEEP && n <= KP_TASK_CELLS ? c->kd_tasks : 0u;
    L.deep = p->halt == ESS_HALT_DEEP;
    L.mls3 = (uint64_t)p->mls * p->mls * p->mls;

    /* the chunked kernels' blocks: room for the most a level can need (a
     * deep level holds up to a node a cell); each level takes what its
     * bounds call for (kp_parts) */
    int sms = 0;
    ESS_CU(err, cudaDeviceGetAttribute(&sms, cudaDevAttrMultiProcessorCount, c->device),
           "cudaDeviceGetAttribute(multiprocessors of device %d)", c->device);
    const uint32_t parts = kp_parts(n, n, (uint32_t)(sms > 0 ? sms : 1) * KP_PARTS_PER_SM);
    char what[160];
    snprintf(what, sizeof what, "the parallel builder's per-cell arrays (%llu cells)", (unsigned long long)n);
    ess_status st = kd_reserve(c, &K->d_work, &K->work_cap, kp_carve_work(NULL, n, parts, NULL), what, err);
    if (st) return st;
    kp_work W;
    kp_carve_work(K->d_work, n, parts, &W);
    /* the output: a tree whose every leaf owns a cell has at most 2n - 1 nodes */
    const uint64_t out_nodes = 2 * n > 1 ? 2 * n - 1 : 1;
    snprintf(what, sizeof what, "the k-d tree's nodes (at most %llu)", (unsigned long long)out_nodes);
    st = kd_reserve(c, &K->d_out, &K->out_cap, sizeof(ess_node) * (size_t)out_nodes, what, err);
    if (st) return st;
    L.out_cap = (uint32_t)out_nodes;

    /* The level arrays at the most a level can hold (one node per cell),
     * before the split is timed: grown during the build, each regrowth was
     * a stream sync, cudaFree and cudaMalloc between two levels (on an
     * H100, N-body 1024^3's split went from 5.8 to 3.3 ms without them;
     * bench/RESULTS.md). Where that would take more than a quarter of the
     * free memory they grow level by level as before. */
    {
        size_t free_b = 0, total_b = 0;
        ESS_CU(err, cudaMemGetInfo(&free_b, &total_b), "cudaMemGetInfo(device %d)", c->device);
        st = kp_level_arrays(c, kp_level_bytes((uint32_t)n, N) <= free_b / 4 ? (uint32_t)n : 1u, N, 0, 0, err);
        if (st) return st;
    }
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
    const kp_head root_head = {1u, (uint32_t)n, 0u, 0u, (uint32_t)kp_big(root, N, L.small),
                               (uint32_t)kp_wide(root, N, L.tasks), 0u};
    /* the root's record and the headers by a launch, not by copies (each
     * a host round trip, ess_cuda_copy); the level kernels' state only
     * where they run */
    bool wide = root_head.wide != 0;
    const bool levels = wide;
    kp_root_kernel<<<1, 32, 0, c->stream>>>(root, (kp_node *)K->d_lvl[0], root_head, wide ? W.heads : NULL,
                                         W.cell_part, parts);
    ESS_CU_LAUNCH(err, "cuda kd root record kernel");
    if (wide) {
        ESS_CU(err, cudaMemsetAsync(W.node_of[0], 0, sizeof(uint32_t) * (size_t)n, c->stream),
               "cudaMemsetAsync(cuda kd root's cells)");
        if (K->d_slots && K->slots_dirty) {
            const uint64_t all = K->slots_cap / sizeof(ess_kd_box);
            kd_clear_kernel<<<kd_blocks(all, KP_THREADS), KP_THREADS, 0, c->stream>>>((ess_kd_box *)K->d_slots, all);
            ESS_CU_LAUNCH(err, "cuda kd clear kernel (slots)");
        }
        /* from here until the last level's choose, slots may hold boxes */
        K->slots_dirty = 1;
    }
    st = kp_pdl(c, err);
    if (st) return st;
    const bool pdl = c->kd_pdl == 1;
    cudaStream_t s = c->stream;

    /* Batches of KP_BATCH levels: the first level's nodes (count) and cells
     * are known on the host, the later ones only bounded. */
    uint32_t count = 1, cells = (uint32_t)n, base = 0;
    int nb = 0, cc = K->cur, cn = 0;   /* node records d_lvl[nb]; cells keys[cc]/boxes[cc], node_of[cn] */
    int level = 1, nlev = KP_BATCH;   /* levels in the next batch */
    /* once a level has no big node, no later one has (a small node's
     * children are small), and their reduces would return at once: the
     * batches after that launch none */
    bool big = true;
    /* until a level goes to the tasks (kp_wide) */
    while (count && wide) {
        if (level > ESS_HIERARCHY_MAX_HEIGHT)
            return ess_fail(err, ESS_E_INTERNAL, "cuda kd parallel: still %u nodes at level %d", count, level);
        /* with tasks, no more levels than it takes to halve `cells` down
         * to narrow nodes: a batch's levels past the switch to the tasks
         * would still cost their launches */
        if (L.tasks && N < KP_SMALL_SLOTS) {
            int lv = 1;
            while (lv < nlev && ((uint64_t)L.tasks << (lv - 1)) < cells) lv++;
            nlev = lv;
        }
        /* level level + k holds at most min(cells, count 2^k) nodes: every
         * node owns a cell, and cells only leave */
        uint32_t bound[KP_BATCH + 1];
        for (int k = 0; k <= nlev; k++) {
            uint64_t b = (uint64_t)count << k;
            bound[k] = (uint32_t)(b < cells ? b : cells);
        }
        st = kp_level_arrays(c, bound[nlev], N, nb, count, err);
        if (st) return st;
        const unsigned rblocks = kd_blocks(((uint64_t)cells + KP_CH - 1) / KP_CH * 32, KP_THREADS);
        const unsigned cblocks = kd_blocks(cells, KP_THREADS);
        ess_kd_choice *dec = (ess_kd_choice *)K->d_dec;
        uint32_t *child = (uint32_t *)K->d_child;
        ess_kd_box *slots = (ess_kd_box *)K->d_slots;
        const int nb0 = nb, cc0 = cc, cn0 = cn;
        for (int k = 0; k < nlev; k++) {
            kp_head *h = &W.heads[level + k];
            const kp_node *nodes = (const kp_node *)K->d_lvl[nb];
            kp_node *next = (kp_node *)K->d_lvl[nb ^ 1];
            const uint64_t *keys = K->keys[cc];
            const uint32_t *boxes = K->boxes[cc];
            const uint32_t *node_of = W.node_of[cn];
            L.next_cap = bound[k + 1];
            if (big) {
                kp_launch(pdl, rblocks, s, kp_reduce_kernel, keys, boxes, node_of, h, nodes, slots, N, L.small);
                ESS_CU_LAUNCH(err, "cuda kd parallel reduce kernel");
            }
            /* choose and the scans on the same parts: the sums in
             * node_part and cell_part are per chunk */
            const uint32_t pk = kp_parts(bound[k], cells, parts);
            kp_launch(pdl, pk, s, kp_choose_kernel, nodes, h, keys, boxes, slots, N, L.small, dec,
                      W.node_part, pk);
            ESS_CU_LAUNCH(err, "cuda kd parallel choose kernel");
            kp_launch(pdl, pk, s, kp_scan_kernel, h, dec, W.node_part, child, keys, node_of, W.cell_part, W.S, pk);
            ESS_CU_LAUNCH(err, "cuda kd parallel scan kernel");
            kp_launch(pdl, cblocks, s, kp_emit_scatter_kernel, L, h, nodes, dec, child, W.S, (ess_node *)K->d_out, next,
                      keys, boxes, node_of, K->keys[cc ^ 1], K->boxes[cc ^ 1], W.node_of[cn ^ 1], W.cell_part, pk);
            ESS_CU_LAUNCH(err, "cuda kd parallel emit/scatter kernel");
            nb ^= 1;
            cc ^= 1;
            cn ^= 1;
        }
        /* the batch's headers: every level checked as the per-level loop did */
        kp_head hh[KP_BATCH + 1];
        ESS_CU(err, ess_cuda_copy(c, hh, &W.heads[level], sizeof hh, cudaMemcpyDeviceToHost),
               "cuda kd parallel levels %d..%d (%u nodes, %u cells at the first)", level, level + nlev - 1, count,
               cells);
        /* a level inside the batch that went to the tasks: the batch ended
         * there (its kernels and the later ones returned at once) */
        int stop = nlev;
        for (int k = 1; k < nlev && stop == nlev; k++)
            if (hh[k].count && !hh[k].wide) stop = k;
        if (stop < nlev) {
            nlev = stop;
            nb = nb0 ^ (stop & 1);
            cc = cc0 ^ (stop & 1);
            cn = cn0 ^ (stop & 1);
        }
        for (int k = 0; k < nlev; k++) {
            const kp_head &a = hh[k], &b = hh[k + 1];
            if (b.fail || b.count > 2 * a.count || b.count > bound[k + 1] || b.cells > a.cells ||
                (b.count == 0) != (b.cells == 0) || b.base != a.base + a.count || (uint64_t)b.base + b.count > out_nodes ||
                b.big > b.count)
                return ess_fail(err, ESS_E_INTERNAL,
                                "cuda kd parallel: level %d of %u nodes and %u cells gave %u and %u%s", level + k,
                                a.count, a.cells, b.count, b.cells, b.fail ? " (arrays too small)" : "");
        }
        count = hh[nlev].count;
        cells = hh[nlev].cells;
        big = hh[nlev].big != 0;
        wide = hh[nlev].wide != 0;
        base = hh[nlev].base;
        level += nlev;
        /* a tree whose levels have begun to shrink ends soon: half a batch
         * then, since levels past its end still cost their launches (N-body
         * 256^3 ran 32 levels of kernels for its 26) */
        nlev = count < hh[0].count ? KP_BATCH / 2 : KP_BATCH;
    }
    /* the rest as tasks: count nodes of level `level`, their cells in
     * keys[cc] / boxes[cc] */
    uint32_t tasks = 0, pool_cap = 0;
    int keyed = 1;
    if (count) {
        st = kp_run_tasks(c, L, (const kp_node *)K->d_lvl[nb], count, cells, level, cc, base, W.queue, &pool_cap, err);
        if (st) return st;
    }
    ESS_CU(err, cudaEventRecord(K->ev[1], c->stream), "cudaEventRecord(cuda kd split)");
    ESS_CU(err, cudaEventSynchronize(K->ev[1]), "cuda kd parallel split");
    if (count) {
        st = kp_tasks_made(c, W.queue, count, pool_cap, level, &tasks, &keyed, err);
        if (st) return st;
        if ((uint64_t)base + tasks > out_nodes)
            return ess_fail(err, ESS_E_INTERNAL, "cuda kd parallel: %u + %u nodes, room for %llu", base, tasks,
                            (unsigned long long)out_nodes);
    }
    if (levels) K->slots_dirty = 0;   /* (where no level ran, as clean or dirty as before) */
    /* the partition overwrote the sorted cells */
    K->n = 0;
    float f = 0.0f;
    if (count) {
        /* the levels, the tasks, their numbering (kp_run_tasks' events) */
        const char *names[3] = {"split", "tasks", "order"};
        const int ev[4] = {0, 2, 3, 1};
        for (int k = 0; k < 3; k++) {
            ESS_CU(err, cudaEventElapsedTime(&f, K->ev[ev[k]], K->ev[ev[k + 1]]), "cudaEventElapsedTime(cuda kd %s)",
                   names[k]);
            ess_phases_add(ph, names[k], (double)f);
        }
    } else {
        ESS_CU(err, cudaEventElapsedTime(&f, K->ev[0], K->ev[1]), "cudaEventElapsedTime(cuda kd split)");
        ess_phases_add(ph, "split", (double)f);
    }

    double t0 = ess_cuda_now_ms();
    const uint32_t total = base + tasks;
    ess_node *host = (ess_node *)malloc(sizeof(ess_node) * (size_t)(total ? total : 1));
    if (!host) return ess_fail(err, ESS_E_NOMEM, "cuda kd: out of host memory for %u nodes", total);
    /* the tasks' nodes came numbered unless a path outgrew its key */
    cudaError_t e = ess_cuda_copy(c, host, K->d_out, sizeof(ess_node) * (size_t)(keyed ? total : base),
                                  cudaMemcpyDeviceToHost);
    if (e != cudaSuccess) {
        free(host);
        return ess_cuda_fail(err, e, "cudaMemcpyAsync(%u k-d nodes to the host)", total);
    }
    ess_phases_add(ph, "download", ess_cuda_now_ms() - t0);
    if (!keyed) {
        /* numbered here (kd_level.cuh) */
        t0 = ess_cuda_now_ms();
        ess_build_node *built = (ess_build_node *)malloc(sizeof(ess_build_node) * (size_t)tasks);
        uint32_t *order = (uint32_t *)malloc(sizeof(uint32_t) * (size_t)tasks);
        e = built && order ? ess_cuda_copy(c, built, K->d_built, sizeof(ess_build_node) * (size_t)tasks,
                                           cudaMemcpyDeviceToHost)
                           : cudaSuccess;
        const int bad = !built || !order ? -1 : e != cudaSuccess ? -2 : kp_tail_layout(host, base, built, count, tasks, order);
        free(built);
        free(order);
        if (bad) {
            free(host);
            if (bad == -1) return ess_fail(err, ESS_E_NOMEM, "cuda kd: out of host memory for %u nodes", tasks);
            if (bad == -2) return ess_cuda_fail(err, e, "cudaMemcpyAsync(%u k-d task nodes to the host)", tasks);
            return ess_fail(err, ESS_E_INTERNAL, "cuda kd parallel: the tasks' %u nodes below level %d are no forest",
                            tasks, level);
        }
        ess_phases_add(ph, "numbering", ess_cuda_now_ms() - t0);
    }
    tree->nodes = host;
    tree->count = total;
    return ESS_OK;
}
