/* The binned k-d builder (--builder binned): the paper's GPU algorithm
 * (§3.2.2) on the macro cells of kd_cells.cu, with the rule of kd_rule.h.
 *
 * Top-down on the host, depth first. Per node, one reduction kernel over the
 * node's Morton range of the sorted cells: the region (a box of cells) lies
 * between the codes of its lowest and highest corner cell, so its first and
 * last cell are found by binary search in a host copy of the codes. The
 * range also holds cells outside the region; each thread tests membership.
 * A block folds its cells into 3 (N + 1) slot boxes in shared memory
 * (shared atomics), then unites the non-empty ones into the node's slots in
 * global memory (global atomics). The slots come back, ess_kd_choose
 * decides on the host, the recursion goes on with the two child regions.
 *
 * So every node costs a launch pair and a round trip: slow by design (it is
 * the baseline the parallel builder is measured against), and its
 * reduction is written independently of the parallel builder's, so that
 * the tests' "binned == parallel" compares two implementations of the rule.
 * The nodes are numbered breadth first at the end (ess_hierarchy_layout).
 * Phases: split (host time of the recursion), download (the codes' copy). */
#include <stdlib.h>
#include <string.h>

#include "kd.cuh"

#define KB_THREADS 256
#define KB_MAX_BLOCKS 1024
#define KB_SLOT_BOXES (3 * ESS_KD_MAX_SLOTS)

struct kb_region {
    int32_t lo[3], hi[3];      /* cells [lo, hi) */
};

__global__ void __launch_bounds__(KB_THREADS)
    kb_reduce_kernel(const uint64_t *keys, const uint32_t *boxes, uint64_t first, uint64_t last, kb_region r,
                     ess_kd_plan plan, ess_kd_box *slots)
{
    __shared__ ess_kd_box sh[KB_SLOT_BOXES];
    const int S = plan.bins + 1;
    for (int t = threadIdx.x; t < 3 * S; t += blockDim.x) ess_kd_box_clear(&sh[t]);
    __syncthreads();
    for (uint64_t i = first + (uint64_t)blockIdx.x * blockDim.x + threadIdx.x; i < last;
         i += (uint64_t)gridDim.x * blockDim.x) {
        int32_t c[3];
        kd_cell_of(keys[i], c);
        if (c[0] < r.lo[0] || c[0] >= r.hi[0] || c[1] < r.lo[1] || c[1] >= r.hi[1] || c[2] < r.lo[2] ||
            c[2] >= r.hi[2])
            continue;
        ess_kd_box b;
        kd_cell_box(c, boxes[i], &b);
        for (int a = 0; a < 3; a++) kd_atomic_union(&sh[a * S + ess_kd_slot(&plan, a, c[a])], b);
    }
    __syncthreads();
    for (int t = threadIdx.x; t < 3 * S; t += blockDim.x)
        if (!ess_kd_box_empty(&sh[t])) kd_atomic_union(&slots[(t / S) * ESS_KD_MAX_SLOTS + t % S], sh[t]);
}

/* ---- the recursion ------------------------------------------------------------- */

/* child: the first of two adjacent children, 0: leaf */
typedef ess_build_node kb_tnode;

typedef struct kb_job {
    ess_cuda_ctx *c;
    const uint64_t *hkeys;     /* host copy of the sorted codes */
    uint64_t n;
    int N, deep;
    uint64_t mls3, root_vol;
    kb_tnode *nodes;
    uint32_t count, cap;
    ess_kd_box *d_slots;
    ess_kd_box h_slots[KB_SLOT_BOXES];
} kb_job;

/* The first index whose code is >= k (lower) or > k (upper). */
static uint64_t kb_search(const uint64_t *a, uint64_t n, uint64_t k, int upper)
{
    uint64_t lo = 0, hi = n;
    while (lo < hi) {
        const uint64_t m = lo + (hi - lo) / 2;
        if (a[m] < k || (upper && a[m] == k)) lo = m + 1;
        else hi = m;
    }
    return lo;
}

static ess_status kb_node(kb_job *J, uint32_t id, kb_region r, int depth, ess_error *err)
{
    ess_cuda_ctx *c = J->c;
    int32_t lo[3], hi[3];
    memcpy(lo, J->nodes[id].lo, sizeof lo);
    memcpy(hi, J->nodes[id].hi, sizeof hi);
    if (ess_kd_halts(ess_kd_volume(lo, hi), depth, J->deep, J->root_vol)) return ESS_OK;
    const ess_kd_plan plan = ess_kd_plan_of(lo, hi, J->N, J->mls3);
    const uint64_t first = kb_search(J->hkeys, J->n, kd_morton(r.lo[0], r.lo[1], r.lo[2]), 0);
    const uint64_t last = kb_search(J->hkeys, J->n, kd_morton(r.hi[0] - 1, r.hi[1] - 1, r.hi[2] - 1), 1);
    if (first >= last) return ess_fail(err, ESS_E_INTERNAL, "cuda kd binned: node %u has no cells", id);

    kd_clear_kernel<<<kd_blocks(KB_SLOT_BOXES, KB_THREADS), KB_THREADS, 0, c->stream>>>(J->d_slots, KB_SLOT_BOXES);
    ESS_CU_LAUNCH(err, "cuda kd binned clear kernel");
    unsigned blocks = kd_blocks(last - first, KB_THREADS * 4);
    if (blocks > KB_MAX_BLOCKS) blocks = KB_MAX_BLOCKS;
    const ess_cuda_kd *K = &c->kd;
    kb_reduce_kernel<<<blocks, KB_THREADS, 0, c->stream>>>(K->keys[K->cur], K->boxes[K->cur], first, last, r, plan,
                                                           J->d_slots);
    ESS_CU_LAUNCH(err, "cuda kd binned reduce kernel");
    /* axis 2's row ends at its slot N */
    ESS_CU(err, ess_cuda_copy(c, J->h_slots, J->d_slots, sizeof(ess_kd_box) * (2 * ESS_KD_MAX_SLOTS + J->N + 1),
                              cudaMemcpyDeviceToHost),
           "cuda kd binned: the reduction of node %u (depth %d, %llu cells in its range)", id, depth,
           (unsigned long long)(last - first));
    const ess_kd_choice ch = ess_kd_choose(&plan, lo, hi, J->h_slots);
    if (!ch.split) return ESS_OK;

    if (J->count + 2 > J->cap) {
        const uint32_t cap = J->cap * 2;
        kb_tnode *q = (kb_tnode *)realloc(J->nodes, sizeof(kb_tnode) * (size_t)cap);
        if (!q) return ess_fail(err, ESS_E_NOMEM, "cuda kd binned: out of host memory for %u nodes", cap);
        J->nodes = q;
        J->cap = cap;
    }
    const uint32_t pair = J->count;
    J->count += 2;
    J->nodes[id].child = pair;
    kb_region cr[2] = {r, r};
    const int32_t k = ch.plane >> ESS_KD_CELL_LOG;
    cr[0].hi[ch.axis] = k;
    cr[1].lo[ch.axis] = k;
    for (int s = 0; s < 2; s++) {
        kb_tnode *t = &J->nodes[pair + (uint32_t)s];
        memcpy(t->lo, ch.child[s].lo, sizeof t->lo);
        memcpy(t->hi, ch.child[s].hi, sizeof t->hi);
        t->child = 0;
    }
    for (int s = 0; s < 2; s++) {
        ess_status st = kb_node(J, pair + (uint32_t)s, cr[s], depth + 1, err);
        if (st) return st;
    }
    return ESS_OK;
}

/* The job's nodes as ess_hierarchy_layout reads them. */
static const ess_build_node *kb_node_at(const void *job, uint32_t id) { return &((const kb_job *)job)->nodes[id]; }

ess_status ess_cuda_kd_binned(ess_cuda_ctx *c, const ess_build_params *p, ess_hierarchy *tree, ess_phases *ph,
                              ess_error *err)
{
    ess_cuda_kd *K = &c->kd;
    double t0 = ess_cuda_now_ms();
    kb_job *J = (kb_job *)calloc(1, sizeof *J);
    uint64_t *hkeys = (uint64_t *)malloc(sizeof(uint64_t) * (size_t)K->n);
    if (!J || !hkeys) {
        free(J);
        free(hkeys);
        return ess_fail(err, ESS_E_NOMEM, "cuda kd binned: out of host memory for %llu cell codes",
                        (unsigned long long)K->n);
    }
    ess_status st = ESS_OK;
    cudaError_t e = ess_cuda_copy(c, hkeys, K->keys[K->cur], sizeof(uint64_t) * (size_t)K->n, cudaMemcpyDeviceToHost);
    if (e != cudaSuccess)
        st = ess_cuda_fail(err, e, "cudaMemcpyAsync(%llu cell codes to the host)", (unsigned long long)K->n);
    double t1 = ess_cuda_now_ms();
    ess_phases_add(ph, "download", t1 - t0);
    size_t slots_cap = K->d_node_slots ? sizeof(ess_kd_box) * KB_SLOT_BOXES : 0;
    if (!st)
        st = kd_reserve(c, &K->d_node_slots, &slots_cap, sizeof(ess_kd_box) * KB_SLOT_BOXES,
                        "the binned builder's slots", err);
    J->c = c;
    J->hkeys = hkeys;
    J->n = K->n;
    J->N = (int)p->bins;
    J->deep = p->halt == ESS_HALT_DEEP;
    J->mls3 = (uint64_t)p->mls * p->mls * p->mls;
    J->d_slots = (ess_kd_box *)K->d_node_slots;
    J->cap = 1024;
    J->nodes = (kb_tnode *)malloc(sizeof(kb_tnode) * J->cap);
    if (!st && !J->nodes) st = ess_fail(err, ESS_E_NOMEM, "cuda kd binned: out of host memory for the nodes");
    kb_region root;
    if (!st) {
        J->count = 1;
        J->nodes[0].child = 0;
        st = ess_cuda_kd_root(c, J->nodes[0].lo, J->nodes[0].hi, err);
    }
    if (!st) {
        J->root_vol = ess_kd_volume(J->nodes[0].lo, J->nodes[0].hi);
        for (int a = 0; a < 3; a++) {
            root.lo[a] = 0;
            root.hi[a] = K->ncell[a];
        }
        st = kb_node(J, 0, root, 1, err);
    }
    if (!st) st = ess_hierarchy_layout(J, kb_node_at, J->count, "cuda kd binned", tree, err);
    ess_phases_add(ph, "split", ess_cuda_now_ms() - t1);
    free(J->nodes);
    free(J);
    free(hkeys);
    return st;
}
