/* The parallel k-d builder's tasks (kd_parallel.cu has the levels above
 * them, and includes this): the persistent task kernel, the breadth-first
 * numbering of its nodes by a sort on the GPU, and the host side that
 * enqueues them. The functions per node are kd_level.cuh's, which
 * tests/test_kd_level.cc runs on the host; the warp's slot union and
 * decision are kd_warp.cuh's, shared with choose. Expects KP_THREADS. */
#ifndef ESSBENCH_CUDA_KD_TASKS_CUH
#define ESSBENCH_CUDA_KD_TASKS_CUH

#include <cub/device/device_radix_sort.cuh>

#include "kd_warp.cuh"

/* ---- the tasks ------------------------------------------------------------------
 * Below the first level whose nodes are all narrow (kp_wide: at most
 * ESSBENCH_CUDA_KD_TASKS cells, KP_TASKS by default, or halting), the
 * level kernels stop and one persistent kernel builds the rest as tasks
 * (kd_level.cuh), each node as soon as its parent has made it: no level
 * waits for its widest node, and no node for a launch. A task reduces its
 * node's cells by slot (kp_small_slots_of, as choose's small path), decides
 * as choose's warp does (kp_warp_choose), and if the node splits moves its
 * cells into the other cell buffer, the left side forwards from the
 * segment's start and the right one backwards from its end (the order
 * within a segment changes no decision: slots are unions), then hands on
 * its children (kp_split_publish). A block task keeps the cells it folds
 * in shared memory (kp_cached_cells, up to KP_BLOCK_CACHE of them) and
 * moves them from there: read again through L2, each round of 256 cells
 * of the move waited a memory latency.
 *
 * Two queues: a node of more than KP_BLOCK_TASK cells is a block's task
 * (the block's warps share its cells, then unite their slots in shared
 * memory), a smaller one a warp's. A warp task keeps its node's cells in
 * registers and goes on down one side itself: of the two children, one
 * that halts is recorded at once, and of two that may split the one with
 * more cells stays in the warp (its cells never written), while only the
 * other is moved to the other buffer and queued. A chain of nodes then
 * costs no queue round trip, record or cell reload a level (twelfth
 * session: N-body 256^3's tasks 0.42 -> 0.34 ms). A block task goes on
 * the same way with a child that is a block's task (kp_split_of). The
 * kernel's first blocks take block tasks, the others' warps warp tasks. A queue is an array of slots,
 * filled in order: a task's slot names its pool id and is marked ready
 * (with the build's epoch, so nothing needs clearing between builds) once
 * the record is written. A worker takes the next ticket and waits for that
 * slot, or for the end (`pending`, the tasks made and not done, reaching
 * 0). A slot is only ever waited on by the worker that holds its ticket,
 * and filled by its parent's worker once that parent is taken. Every
 * worker that has taken a ticket is running, and the block tasks' workers
 * are the grid's first blocks (dispatched first, and the grid is what the
 * device holds at once): a parent waiting in either queue is taken, and
 * no worker waits on one that has not started.
 *
 * The records and cells a task reads were written by other SMs in this
 * kernel, possibly over lines this SM cached two depths before (the two
 * cell buffers alternate): every such load goes through L2 (__ldcg), every
 * such store too (__stcg), and a slot is marked ready after a fence
 * behind its writes, and read before a fence ahead of the reads. N-body
 * 256^3's level kernels took about 27 us a level, five dependent launches
 * of a few thousand cells (bench/RESULTS.md, tenth session); a warp task
 * takes about 7 (eleventh session), and a node of a warp's chain less. */

#define KP_TASK_CELLS 65536      /* cells: the most of a build that uses tasks */
#define KP_BLOCK_ROLE_DIV 4      /* a quarter of the kernel's blocks take block tasks */
/* cells: the most a block task keeps in shared memory between its fold and
 * its move (192 KB; the default KP_TASKS takes 48), where the device lets a
 * block have that much; a bigger node's others are read again */
#define KP_BLOCK_CACHE 16384
#define KP_WARP_CELLS (KP_BLOCK_TASK / 32)   /* a warp task's cells a lane, in registers */

/* The tasks' counters, each on a line of its own (every waiting worker
 * reads `finished`, which must not slow the atomics on the others). */
struct kp_queue {
    uint32_t head[2];          /* the next ticket: block tasks, warp tasks */
    uint32_t pad0[30];
    uint32_t tail[2];          /* the next free slot of each queue */
    uint32_t pad1[30];
    uint32_t given;            /* pool ids given out */
    uint32_t pad2[31];
    uint32_t pending;          /* tasks made and not yet done */
    uint32_t pad3[31];
    uint32_t finished;         /* the epoch, once every task is done */
    uint32_t fail;             /* a split found the pool full (ruled out by its size; checked) */
    uint32_t overflow;         /* a path outgrew its key (kp_task_key): number on the host */
    uint32_t pad4[29];
};

/* The queues' slots: ids[q * cap + k], ready[q * cap + k]. */
struct kp_slots_view {
    uint32_t *ids;
    uint32_t *ready;
};

/* A task's cells, read through L2. */
struct kp_l2_cells {
    const uint64_t *keys;
    const uint32_t *boxes;
    __device__ __forceinline__ void operator()(uint32_t i, uint64_t &key, uint32_t &box) const
    {
        key = __ldcg(keys + i);
        box = __ldcg(boxes + i);
    }
};

/* A block task's cells, read through L2 as kp_l2_cells and kept in the
 * block's shared memory, local index i - begin below cache, for the move
 * that follows. Thread t folds cells t, t + KP_THREADS, ... and moves the
 * same ones, so each thread reads back only what it wrote. */
struct kp_cached_cells {
    const uint64_t *keys;
    const uint32_t *boxes;
    uint64_t *ckeys;
    uint32_t *cboxes;
    uint32_t begin, cache;
    __device__ __forceinline__ void operator()(uint32_t i, uint64_t &key, uint32_t &box) const
    {
        key = __ldcg(keys + i);
        box = __ldcg(boxes + i);
        if (i - begin < cache) {
            ckeys[i - begin] = key;
            cboxes[i - begin] = box;
        }
    }
};

__device__ __forceinline__ kp_task kp_task_load(const kp_task *p)
{
    kp_task t;
    for (int a = 0; a < 3; a++) {
        t.lo[a] = __ldcg(&p->lo[a]);
        t.hi[a] = __ldcg(&p->hi[a]);
    }
    t.seg_begin = __ldcg(&p->seg_begin);
    t.seg_count = __ldcg(&p->seg_count);
    t.depth = __ldcg(&p->depth);
    t.path = __ldcg((const unsigned long long *)&p->path);
    t.pad = 0;
    return t;
}

__device__ __forceinline__ void kp_task_store(kp_task *p, const kp_task &t)
{
    for (int a = 0; a < 3; a++) {
        __stcg(&p->lo[a], t.lo[a]);
        __stcg(&p->hi[a], t.hi[a]);
    }
    __stcg(&p->seg_begin, t.seg_begin);
    __stcg(&p->seg_count, t.seg_count);
    __stcg(&p->depth, t.depth);
    __stcg((unsigned long long *)&p->path, (unsigned long long)t.path);
}

/* Task record t as pool id `id` into the next slot of queue qi (0 a
 * block's, 1 a warp's: kd_level.cuh's kp_child_queue, whose callers have
 * the child's node already); the caller fences and then marks the slot
 * ready (v.ready[k] = epoch). Returns the slot's index k. */
__device__ __forceinline__ uint32_t kp_enqueue(kp_queue *q, kp_slots_view v, uint32_t cap, kp_task *pool,
                                               uint32_t id, const kp_task &t, int qi)
{
    const uint32_t k = (uint32_t)qi * cap + atomicAdd(&q->tail[qi], 1u);
    kp_task_store(&pool[id], t);
    __stcg(&v.ids[k], id);
    return k;
}

/* The counters before the roots are queued. */
__global__ void kp_queue_reset_kernel(kp_queue *q, uint32_t count)
{
    if (threadIdx.x) return;
    q->head[0] = q->head[1] = 0;
    q->tail[0] = q->tail[1] = 0;
    q->given = count;
    q->pending = count;
    q->finished = 0;
    q->fail = 0;
    q->overflow = 0;
}

/* The forest's roots: the level's nodes as pool records 0..count-1 in
 * their queues (after kp_queue_reset_kernel); every sort key of the pool
 * the largest until its task is done, so that unused ids sort last. */
__global__ void __launch_bounds__(KP_THREADS)
    kp_task_init_kernel(kp_level L, const kp_node *nodes, uint32_t count, uint32_t cap, kp_task *pool, kp_queue *q,
                        kp_slots_view v, uint64_t *skeys, uint32_t *svals, uint32_t epoch)
{
    const uint32_t j = blockIdx.x * blockDim.x + threadIdx.x;
    if (j < cap) {
        skeys[j] = ~0ull;
        svals[j] = j;
    }
    if (j >= count) return;
    kp_task t;
    for (int a = 0; a < 3; a++) {
        t.lo[a] = nodes[j].lo[a];
        t.hi[a] = nodes[j].hi[a];
    }
    t.seg_begin = nodes[j].seg_begin;
    t.seg_count = nodes[j].seg_count;
    t.depth = nodes[j].depth;
    t.path = j;
    t.pad = 0;
    /* (a root that halts goes to the warps, which record it) */
    const uint32_t k = kp_enqueue(q, v, cap, pool, j, t, kp_child_queue(nodes[j]) == 0 ? 0 : 1);
    __threadfence();
    atomicExch(&v.ready[k], epoch);
}

/* Waits (one thread of a worker) for ticket t's slot of queue qi, or the
 * end: the slot's pool id, or UINT32_MAX once every task is done. */
__device__ __forceinline__ uint32_t kp_wait(const kp_queue *q, kp_slots_view v, uint32_t cap, int qi, uint32_t t,
                                            uint32_t epoch)
{
    const uint32_t k = (uint32_t)qi * cap + t;
    for (uint32_t polls = 0;; polls++) {
        if (*(volatile const uint32_t *)&v.ready[k] == epoch) break;
        if ((polls & 3u) == 3u && *(volatile const uint32_t *)&q->finished == epoch) return UINT32_MAX;
        __nanosleep(32);
    }
    __threadfence();
    return __ldcg(&v.ids[k]);
}

/* A task done: the last one marks the end. */
__device__ __forceinline__ void kp_done(kp_queue *q, uint32_t epoch)
{
    if (atomicSub(&q->pending, 1u) == 1u) atomicExch(&q->finished, epoch);
}

/* A task's outcome: its node (box, first child's pool id) and sort key. */
__device__ __forceinline__ void kp_record(ess_build_node *built, uint64_t *skeys, uint32_t id, const kp_node &n,
                                          uint32_t child, int32_t dr, uint64_t path)
{
    ess_build_node o;
    for (int a = 0; a < 3; a++) {
        o.lo[a] = n.lo[a];
        o.hi[a] = n.hi[a];
    }
    o.child = child;
    built[id] = o;
    skeys[id] = kp_task_key(dr, path);
}

/* A split node's children and where each goes (kd_level.cuh's rule,
 * which tests/test_kd_level.cc runs on the host): q0, q1 from
 * kp_child_queue, next from kp_go_on for a worker of queue `mine`, so
 * that a chain of nodes down one side costs no queue round trip and no
 * record or cell reload. Each child is picked by a select, never by a
 * run-time index (which would put both in local memory). */
struct kp_split {
    kp_task kid0, kid1;
    kp_node kn0, kn1;
    int q0, q1, next;
};

__device__ __forceinline__ kp_split kp_split_of(const kp_node &n, const kp_task &task, const ess_kd_choice &d,
                                                uint32_t nl, const kp_level &L, int mine)
{
    kp_split sp;
    kp_task kids[2];
    kp_task_children(n, task.path, d, nl, kids);
    sp.kid0 = kids[0];
    sp.kid1 = kids[1];
    sp.kn0 = kp_task_node(kids[0], L);
    sp.kn1 = kp_task_node(kids[1], L);
    sp.q0 = kp_child_queue(sp.kn0);
    sp.q1 = kp_child_queue(sp.kn1);
    sp.next = kp_go_on(sp.q0, sp.q1, kids[0].seg_count, kids[1].seg_count, mine);
    return sp;
}

/* One thread's share of a split, once the queued children's cells are
 * written and fenced: their pool ids (*first, first + 1), the records of
 * the node and of its children that halt, the others queued but `next`,
 * and `pending` kept: the node's own count passes to the child that goes
 * on, the queued ones add theirs first, and a node with neither is done.
 * Returns 0 where the pool is full (fail noted, the node then a leaf and
 * done). */
__device__ __forceinline__ int kp_split_publish(kp_queue *q, kp_slots_view v, uint32_t cap, kp_task *pool,
                                                ess_build_node *built, uint64_t *skeys, const kp_level &L,
                                                uint32_t id, const kp_node &n, uint64_t path, int32_t dr,
                                                int32_t path_room, uint32_t epoch, const kp_split &sp,
                                                uint32_t *first)
{
    const uint32_t c = atomicAdd(&q->given, 2u);
    if (c + 2u > cap) {
        atomicOr(&q->fail, 1u);
        kp_record(built, skeys, id, n, 0, dr, path);
        kp_done(q, epoch);
        return 0;
    }
    if (dr + 1 > path_room) atomicOr(&q->overflow, 1u);
    const bool queue0 = kp_queued(sp.q0, sp.next, 0), queue1 = kp_queued(sp.q1, sp.next, 1);
    const int delta = kp_pending_change(sp.q0, sp.q1, sp.next);
    if (delta > 0) atomicAdd(&q->pending, (uint32_t)delta);   /* before a queued child can be done */
    if (sp.q0 < 0) kp_record(built, skeys, c, sp.kn0, 0, dr + 1, sp.kid0.path);
    if (sp.q1 < 0) kp_record(built, skeys, c + 1u, sp.kn1, 0, dr + 1, sp.kid1.path);
    kp_record(built, skeys, id, n, c, dr, path);
    const uint32_t k0 = queue0 ? kp_enqueue(q, v, cap, pool, c, sp.kid0, sp.q0) : 0;
    const uint32_t k1 = queue1 ? kp_enqueue(q, v, cap, pool, c + 1u, sp.kid1, sp.q1) : 0;
    if (queue0 || queue1) {
        __threadfence();
        if (queue0) atomicExch(&v.ready[k0], epoch);
        if (queue1) atomicExch(&v.ready[k1], epoch);
    }
    if (delta < 0) kp_done(q, epoch);
    *first = c;
    return 1;
}

/* Where a cell goes in its split node's segment [b, b + cnt): left ones
 * forwards from b (nl before it), right ones backwards from the end (nr
 * before it). */
__device__ __forceinline__ uint32_t kp_dest(bool left, uint32_t b, uint32_t cnt, uint32_t nl, uint32_t nr)
{
    return left ? b + nl : b + cnt - 1u - nr;
}

/* A warp task's slots: the cells lane + 32 u that `mine` marks, ck[u] /
 * cb[u], folded as kp_small_slots_of folds (no warp union yet). One fold
 * in the code, the cells turned through ck[0]: a run-time index would put
 * the arrays in local memory, and a fold per u eight times the code; U
 * turns bring them back. */
template <int U>
__device__ __forceinline__ void kp_warp_fold(const kp_node &n, uint64_t (&ck)[U], uint32_t (&cb)[U], uint32_t mine,
                                             ess_kd_box *s)
{
    ess_kd_box acc[3][KP_SMALL_SLOTS];
#pragma unroll
    for (int a = 0; a < 3; a++)
#pragma unroll
        for (int t = 0; t < KP_SMALL_SLOTS; t++) ess_kd_box_clear(&acc[a][t]);
    const kp_bounds bd = kp_bounds_of(&n.plan);
    const uint32_t any = kp_warp_or(mine);
    if (any <= 1u) {
        /* at most a cell a lane (most nodes of a chain): no turns */
        if (mine & 1u) kp_fold_cell(bd, ck[0], cb[0], acc);
    } else {
#pragma unroll 1
        for (int r = 0; r < U; r++) {
            if ((any >> r) != 0u && (mine & 1u)) kp_fold_cell(bd, ck[0], cb[0], acc);
            const uint64_t k0 = ck[0];
            const uint32_t b0 = cb[0];
#pragma unroll
            for (int u = 0; u + 1 < U; u++) {
                ck[u] = ck[u + 1];
                cb[u] = cb[u + 1];
            }
            ck[U - 1] = k0;
            cb[U - 1] = b0;
            mine = mine >> 1 | (mine & 1u) << (U - 1);
        }
    }
#pragma unroll
    for (int a = 0; a < 3; a++)
#pragma unroll
        for (int t = 0; t < KP_SMALL_SLOTS; t++) s[a * KP_SMALL_SLOTS + t] = acc[a][t];
}

/* A warp's slot coordinates in shared memory (kp_warp_unite). */
struct kp_warp_slot_smem {
    int32_t v[3 * KP_SMALL_SLOTS][6];   /* lo[3], hi[3] */
};

/* The union over the warp of a warp task's slots (every lane calls it).
 * A node of at most 32 cells has one a lane at most, so only a few lanes
 * hold any slot: their atomics on shared memory took less time than the
 * warp's 90 reductions (kp_warp_slots; bench/RESULTS.md, twelfth session). */
__device__ __forceinline__ void kp_warp_unite(ess_kd_box *s, uint32_t count, kp_warp_slot_smem &m, uint32_t lane)
{
    if (count > 32u) {
        kp_warp_slots(s);
        return;
    }
    for (uint32_t k = lane; k < 6 * 3 * KP_SMALL_SLOTS; k += 32) (&m.v[0][0])[k] = k % 6 < 3 ? INT32_MAX : INT32_MIN;
    __syncwarp();
#pragma unroll
    for (int t = 0; t < 3 * KP_SMALL_SLOTS; t++)
        if (!ess_kd_box_empty(&s[t]))
#pragma unroll
            for (int a = 0; a < 3; a++) {
                atomicMin(&m.v[t][a], s[t].lo[a]);
                atomicMax(&m.v[t][3 + a], s[t].hi[a]);
            }
    __syncwarp();
#pragma unroll
    for (int t = 0; t < 3 * KP_SMALL_SLOTS; t++)
#pragma unroll
        for (int a = 0; a < 3; a++) {
            s[t].lo[a] = m.v[t][a];
            s[t].hi[a] = m.v[t][3 + a];
        }
    __syncwarp();
}

/* Shared memory of a block task. */
struct kp_block_smem {
    kp_task task;
    uint32_t id;
    int split;
    int go_on;                 /* the next task is the last one's child (sm.id, sm.task) */
    ess_kd_choice dec;
    ess_kd_box slots[KP_THREADS / 32][3 * KP_SMALL_SLOTS];
    uint32_t count[2][KP_THREADS / 32];   /* a round's left and right cells per warp */
};

/* The tasks, until every one is done. Cells of a node at depth depth0 + k
 * are in buffer k & 1 (buffer 0: the level's). Task id leaves built[id]
 * and its sort key skeys[id] (kp_task_key); path_room: the levels below
 * the roots whose paths fit their key. */
__global__ void __launch_bounds__(KP_THREADS, 1)
    kp_task_kernel(kp_level L, kp_task *pool, kp_slots_view v, ess_build_node *built, uint64_t *skeys, kp_queue *q,
                   uint32_t cap, uint32_t epoch, int32_t depth0, int32_t path_room, unsigned block_role,
                   uint64_t *keys0, uint32_t *boxes0, uint64_t *keys1, uint32_t *boxes1, uint32_t cache)
{
    __shared__ kp_block_smem sm;
    /* the block tasks' cell cache: cache keys, then cache boxes */
    extern __shared__ uint64_t kp_cache[];
    __shared__ ess_kd_choice wdec[KP_THREADS / 32];
    __shared__ kp_warp_slot_smem wslots[KP_THREADS / 32];
    const uint32_t lane = threadIdx.x & 31, w = threadIdx.x >> 5, below = (1u << lane) - 1u;
    if (blockIdx.x < block_role) {
        /* ---- block tasks ---- */
        if (threadIdx.x == 0) sm.go_on = 0;
        for (;;) {
            /* the next task: the child the last one went on with
             * (sm.go_on, sm.id, sm.task), else the next ticket's */
            if (threadIdx.x == 0 && !sm.go_on) {
                const uint32_t t = atomicAdd(&q->head[0], 1u);
                sm.id = t < cap ? kp_wait(q, v, cap, 0, t, epoch) : UINT32_MAX;
                if (sm.id != UINT32_MAX) sm.task = kp_task_load(&pool[sm.id]);
            }
            __syncthreads();
            const uint32_t id = sm.id;
            if (id == UINT32_MAX) return;
            const kp_task task = sm.task;
            const kp_node n = kp_task_node(task, L);
            const int32_t dr = n.depth - depth0;
            const bool odd = (dr & 1) != 0;
            const uint64_t *keys = odd ? keys1 : keys0;
            const uint32_t *boxes = odd ? boxes1 : boxes0;
            /* (a block task never halts: kp_child_queue) */
            {
                ess_kd_box s[3 * KP_SMALL_SLOTS];
                kp_small_slots_of<KP_AHEAD>(
                    &n, kp_cached_cells{keys, boxes, kp_cache, (uint32_t *)(kp_cache + cache), n.seg_begin, cache},
                    threadIdx.x, KP_THREADS, s);
                kp_warp_slots(s);
                if (lane == 0)
#pragma unroll
                    for (int b = 0; b < 3 * KP_SMALL_SLOTS; b++) sm.slots[w][b] = s[b];
            }
            __syncthreads();
            if (w == 0) {
                if (lane < 3 * KP_SMALL_SLOTS)
                    for (uint32_t o = 1; o < KP_THREADS / 32; o++) ess_kd_box_union(&sm.slots[0][lane], &sm.slots[o][lane]);
                __syncwarp();
                ess_kd_box s[3 * KP_SMALL_SLOTS];
#pragma unroll
                for (int b = 0; b < 3 * KP_SMALL_SLOTS; b++) s[b] = sm.slots[0][b];
                const int split = kp_warp_choose(n.plan, n.lo, n.hi, s, lane, &sm.dec);
                if (lane == 0) sm.split = split;
            }
            __syncthreads();
            if (sm.split) {
                uint64_t *nkeys = odd ? keys0 : keys1;
                uint32_t *nboxes = odd ? boxes0 : boxes1;
                const int axis = sm.dec.axis;
                const int32_t plane = sm.dec.plane >> ESS_KD_CELL_LOG;
                const uint32_t b = n.seg_begin, cnt = n.seg_count;
                uint32_t nl = 0, nr = 0;
                for (uint32_t i0 = 0; i0 < cnt; i0 += KP_THREADS) {
                    const uint32_t i = i0 + threadIdx.x;
                    const bool in = i < cnt;
                    /* (the fold cached cells below `cache`: this thread's own) */
                    const bool cached = i < cache;
                    uint64_t key = !in ? 0 : cached ? kp_cache[i] : __ldcg(keys + b + i);
                    uint32_t box = !in ? 0 : cached ? ((const uint32_t *)(kp_cache + cache))[i] : __ldcg(boxes + b + i);
                    const bool left = in && kd_cell_axis(key, axis) < plane;
                    const uint32_t lm = __ballot_sync(KD_FULL, left), rm = __ballot_sync(KD_FULL, in && !left);
                    if (lane == 0) {
                        sm.count[0][w] = __popc(lm);
                        sm.count[1][w] = __popc(rm);
                    }
                    __syncthreads();
                    uint32_t bl = 0, br = 0, tl = 0, tr = 0;
                    for (uint32_t o = 0; o < KP_THREADS / 32; o++) {
                        if (o < w) {
                            bl += sm.count[0][o];
                            br += sm.count[1][o];
                        }
                        tl += sm.count[0][o];
                        tr += sm.count[1][o];
                    }
                    if (in) {
                        const uint32_t at =
                            left ? kp_dest(true, b, cnt, nl + bl + __popc(lm & below), 0)
                                 : kp_dest(false, b, cnt, 0, nr + br + __popc(rm & below));
                        __stcg(nkeys + at, key);
                        __stcg(nboxes + at, box);
                    }
                    nl += tl;
                    nr += tr;
                    __syncthreads();
                }
                /* every thread's moved cells before the children are marked */
                __threadfence();
                __syncthreads();
                if (threadIdx.x == 0) {
                    /* (every thread has read sm.id, sm.task and sm.dec by now) */
                    const kp_split sp = kp_split_of(n, task, sm.dec, nl, L, 0);
                    uint32_t first = 0;
                    sm.go_on = kp_split_publish(q, v, cap, pool, built, skeys, L, id, n, task.path, dr, path_room,
                                                epoch, sp, &first) &&
                               sp.next >= 0;
                    sm.id = first + (uint32_t)sp.next;
                    sm.task = sp.next ? sp.kid1 : sp.kid0;
                }
            } else if (threadIdx.x == 0) {
                kp_record(built, skeys, id, n, 0, dr, task.path);
                kp_done(q, epoch);
                sm.go_on = 0;
            }
            __syncthreads();
        }
    }
    /* ---- warp tasks ---- */
    for (;;) {
        uint32_t id = 0;
        if (lane == 0) {
            const uint32_t t = atomicAdd(&q->head[1], 1u);
            id = t < cap ? kp_wait(q, v, cap, 1, t, epoch) : UINT32_MAX;
        }
        id = __shfl_sync(KD_FULL, id, 0);
        if (id == UINT32_MAX) return;
        /* lane 0's wait ordered before every lane's reads of the record
         * and cells (a shuffle orders no memory; __syncwarp does) */
        __syncwarp();
        kp_task task = kp_task_load(&pool[id]);
        kp_node n = kp_task_node(task, L);
        int32_t dr = n.depth - depth0;
        if (n.halts) {
            if (lane == 0) {
                kp_record(built, skeys, id, n, 0, dr, task.path);
                kp_done(q, epoch);
            }
            continue;
        }
        if (n.seg_count > 32u * KP_WARP_CELLS) {
            /* a block's task (kp_child_queue): never queued here; checked */
            if (lane == 0) {
                atomicOr(&q->fail, 2u);
                kp_record(built, skeys, id, n, 0, dr, task.path);
                kp_done(q, epoch);
            }
            continue;
        }
        /* the node's cells into registers, lane + 32 u as the u-th; mine:
         * which u hold one */
        uint64_t ck[KP_WARP_CELLS];
        uint32_t cb[KP_WARP_CELLS], mine = 0;
        {
            const bool odd = (dr & 1) != 0;
            const uint64_t *keys = odd ? keys1 : keys0;
            const uint32_t *boxes = odd ? boxes1 : boxes0;
#pragma unroll
            for (int u = 0; u < KP_WARP_CELLS; u++) {
                const uint32_t i = lane + 32u * u;
                const bool in = i < n.seg_count;
                ck[u] = in ? __ldcg(keys + n.seg_begin + i) : 0;
                cb[u] = in ? __ldcg(boxes + n.seg_begin + i) : 0;
                mine |= (in ? 1u : 0u) << u;
            }
        }
        /* the chain: node n (pool id `id`, may split), its cells the
         * registers' `mine`, until a node ends it */
        for (;;) {
            __syncwarp();   /* the last node's decision read before this one's is written */
            ess_kd_box s[3 * KP_SMALL_SLOTS];
            kp_warp_fold(n, ck, cb, mine, s);
            kp_warp_unite(s, n.seg_count, wslots[w], lane);
            if (!kp_warp_choose(n.plan, n.lo, n.hi, s, lane, &wdec[w])) {
                if (lane == 0) {
                    kp_record(built, skeys, id, n, 0, dr, task.path);
                    kp_done(q, epoch);
                }
                break;
            }
            __syncwarp();
            const ess_kd_choice d = wdec[w];
            const int32_t plane = d.plane >> ESS_KD_CELL_LOG;
            uint32_t left = 0;
#pragma unroll
            for (int u = 0; u < KP_WARP_CELLS; u++)
                if ((mine >> u & 1u) && kd_cell_axis(ck[u], d.axis) < plane) left |= 1u << u;
            const uint32_t nl = kp_warp_sum((uint32_t)__popc(left));
            /* the queued child's cells to the other buffer, then the split
             * published; the child that goes on keeps its cells here */
            const kp_split sp = kp_split_of(n, task, d, nl, L, 1);
            const bool queue0 = kp_queued(sp.q0, sp.next, 0), queue1 = kp_queued(sp.q1, sp.next, 1);
            if (queue0 || queue1) {
                /* (both children of a warp's node are warp tasks: one that
                 * may split is queued only beside the one that goes on) */
                const uint32_t out_mask = queue1 ? mine & ~left : left;
                const bool odd = ((dr + 1) & 1) != 0;
                uint64_t *nkeys = odd ? keys1 : keys0;
                uint32_t *nboxes = odd ? boxes1 : boxes0;
                uint32_t at = queue1 ? sp.kid1.seg_begin : sp.kid0.seg_begin;
#pragma unroll
                for (int u = 0; u < KP_WARP_CELLS; u++) {
                    const bool go = (out_mask >> u & 1u) != 0;
                    const uint32_t m = __ballot_sync(KD_FULL, go);
                    if (go) {
                        __stcg(nkeys + at + __popc(m & below), ck[u]);
                        __stcg(nboxes + at + __popc(m & below), cb[u]);
                    }
                    at += __popc(m);
                }
                /* every lane's cells before the child is marked */
                __threadfence();
                __syncwarp();
            }
            int ok = 0;
            uint32_t first = 0;
            if (lane == 0)
                ok = kp_split_publish(q, v, cap, pool, built, skeys, L, id, n, task.path, dr, path_room, epoch, sp,
                                      &first);
            ok = __shfl_sync(KD_FULL, ok, 0);
            first = __shfl_sync(KD_FULL, first, 0);
            if (!ok || sp.next < 0) break;
            /* this node's place in `pending` passed to the child that goes on */
            mine = sp.next ? mine & ~left : left;
            id = first + (uint32_t)sp.next;
            task = sp.next ? sp.kid1 : sp.kid0;
            n = sp.next ? sp.kn1 : sp.kn0;
            dr++;
        }
    }
}

/* The tasks' nodes into the tree at base + their place in the sorted keys
 * (order: the pool ids by key, the unused ones last): their rank first,
 * then each node with its children's indices, and as their parent each
 * child's. A root's parent is its level record's. */
__global__ void __launch_bounds__(KP_THREADS)
    kp_rank_kernel(const kp_queue *q, const uint32_t *order, uint32_t *rank, uint32_t cap)
{
    const uint32_t k = blockIdx.x * blockDim.x + threadIdx.x;
    if (k < min(q->given, cap)) rank[order[k]] = k;
}

__global__ void __launch_bounds__(KP_THREADS)
    kp_place_kernel(const kp_queue *q, const uint32_t *order, const uint32_t *rank, const ess_build_node *built,
                    const kp_node *roots_of, uint32_t roots, uint32_t base, ess_node *out, uint32_t cap)
{
    const uint32_t k = blockIdx.x * blockDim.x + threadIdx.x;
    if (k >= min(q->given, cap)) return;
    const uint32_t id = order[k];
    const ess_build_node b = built[id];
    ess_node *o = &out[base + k];
    for (int a = 0; a < 3; a++) {
        o->lo[a] = b.lo[a];
        o->hi[a] = b.hi[a];
    }
    o->first_child = b.child ? base + rank[b.child] : 0u;
    if (id < roots) o->parent = roots_of[id].parent;
    if (b.child) {
        out[base + rank[b.child]].parent = base + k;
        out[base + rank[b.child] + 1].parent = base + k;
    }
}

/* The block tasks' cell cache: a cell's key and box. */
static size_t kp_cache_bytes(uint32_t cells) { return (size_t)cells * (sizeof(uint64_t) + sizeof(uint32_t)); }

/* The task kernel's shape, once a context: its cache (as many cells as a
 * block task holds, at most KP_BLOCK_CACHE, and within what a block may
 * opt into beside the kernel's own shared memory) and its grid, every
 * block resident at once with that cache (the queues rely on it). */
static ess_status kp_task_shape(ess_cuda_ctx *c, ess_error *err)
{
    ess_cuda_kd *K = &c->kd;
    cudaFuncAttributes fa;
    ESS_CU(err, cudaFuncGetAttributes(&fa, kp_task_kernel), "cudaFuncGetAttributes(cuda kd tasks)");
    int optin = 0, per_sm = 0, sms = 0;
    ESS_CU(err, cudaDeviceGetAttribute(&optin, cudaDevAttrMaxSharedMemoryPerBlockOptin, c->device),
           "cudaDeviceGetAttribute(shared memory of device %d)", c->device);
    uint32_t cache = c->kd_tasks < KP_BLOCK_CACHE ? c->kd_tasks : KP_BLOCK_CACHE;
    while (cache && fa.sharedSizeBytes + kp_cache_bytes(cache) > (size_t)optin) cache /= 2;
    ESS_CU(err, cudaFuncSetAttribute(kp_task_kernel, cudaFuncAttributeMaxDynamicSharedMemorySize,
                                     (int)kp_cache_bytes(cache)),
           "cudaFuncSetAttribute(cuda kd tasks, %zu bytes of cell cache)", kp_cache_bytes(cache));
    ESS_CU(err, cudaOccupancyMaxActiveBlocksPerMultiprocessor(&per_sm, kp_task_kernel, KP_THREADS, kp_cache_bytes(cache)),
           "cudaOccupancyMaxActiveBlocksPerMultiprocessor(cuda kd tasks)");
    ESS_CU(err, cudaDeviceGetAttribute(&sms, cudaDevAttrMultiProcessorCount, c->device),
           "cudaDeviceGetAttribute(multiprocessors of device %d)", c->device);
    K->task_cache = cache;
    K->task_blocks = (unsigned)((per_sm > 0 ? per_sm : 1) * (sms > 0 ? sms : 1));
    return ESS_OK;
}

/* The tasks below level `level` (count nodes, d_lvl's records, their
 * cells in keys[cc] / boxes[cc]), and their numbering into K->d_out from
 * base, enqueued; *cap: the pool's size. A forest over `cells` cells whose
 * every leaf owns one has at most 2 cells - 1 nodes. */
static ess_status kp_run_tasks(ess_cuda_ctx *c, const kp_level &L, const kp_node *nodes, uint32_t count,
                               uint32_t cells, int level, int cc, uint32_t base, kp_queue *q, uint32_t *cap_out,
                               ess_error *err)
{
    ess_cuda_kd *K = &c->kd;
    const uint32_t cap = 2 * cells;
    *cap_out = cap;
    char what[160];
    snprintf(what, sizeof what, "the k-d builder's tasks (at most %u)", cap);
    /* the records, then the two queues' slots: ids, ready marks */
    ESS_CU(err, cudaEventRecord(K->ev[2], c->stream), "cudaEventRecord(cuda kd tasks)");
    const size_t had = K->tasks_cap, rb = kd_align(sizeof(kp_task) * (size_t)cap),
                 qb = kd_align(sizeof(uint32_t) * 2 * (size_t)cap);
    ess_status st = kd_reserve(c, &K->d_tasks, &K->tasks_cap, rb + 2 * qb, what, err);
    if (st) return st;
    if (K->tasks_cap != had) {
        /* fresh slots: none carries an epoch yet (they start at 1) */
        ESS_CU(err, cudaMemsetAsync(K->d_tasks, 0, K->tasks_cap, c->stream), "cudaMemsetAsync(cuda kd tasks)");
    }
    if (++K->task_epoch == 0) {
        /* wrapped: a slot marked 2^32 builds ago could look ready */
        ESS_CU(err, cudaMemsetAsync(K->d_tasks, 0, K->tasks_cap, c->stream), "cudaMemsetAsync(cuda kd tasks)");
        K->task_epoch = 1;
    }
    /* the nodes, the sort's keys and ids (in and out), the ranks, CUB's scratch */
    size_t scratch = 0;
    ESS_CU(err,
           cub::DeviceRadixSort::SortPairs(NULL, scratch, (const uint64_t *)NULL, (uint64_t *)NULL,
                                           (const uint32_t *)NULL, (uint32_t *)NULL, (int)cap, 0, 64, c->stream),
           "cub::DeviceRadixSort::SortPairs(cuda kd tasks, size query)");
    const size_t nb = kd_align(sizeof(ess_build_node) * (size_t)cap), kb = kd_align(sizeof(uint64_t) * (size_t)cap),
                 vb = kd_align(sizeof(uint32_t) * (size_t)cap);
    st = kd_reserve(c, &K->d_built, &K->built_cap, nb + 2 * kb + 3 * vb + scratch, what, err);
    if (st) return st;
    char *m = (char *)K->d_built;
    ess_build_node *built = (ess_build_node *)m;
    uint64_t *skeys = (uint64_t *)(m + nb), *skeys2 = (uint64_t *)(m + nb + kb);
    uint32_t *svals = (uint32_t *)(m + nb + 2 * kb), *order = (uint32_t *)(m + nb + 2 * kb + vb),
             *rank = (uint32_t *)(m + nb + 2 * kb + 2 * vb);
    void *tmp = m + nb + 2 * kb + 3 * vb;
    if (!K->task_blocks) {
        st = kp_task_shape(c, err);
        if (st) return st;
    }
    kp_task *pool = (kp_task *)K->d_tasks;
    kp_slots_view v;
    v.ids = (uint32_t *)((char *)K->d_tasks + rb);
    v.ready = (uint32_t *)((char *)K->d_tasks + rb + qb);
    const unsigned blocks = kd_blocks(cap, KP_THREADS);
    kp_queue_reset_kernel<<<1, 32, 0, c->stream>>>(q, count);
    ESS_CU_LAUNCH(err, "cuda kd task counters kernel");
    kp_task_init_kernel<<<blocks, KP_THREADS, 0, c->stream>>>(L, nodes, count, cap, pool, q, v, skeys, svals,
                                                             K->task_epoch);
    ESS_CU_LAUNCH(err, "cuda kd task init kernel");
    const unsigned role = K->task_blocks / KP_BLOCK_ROLE_DIV > 0 ? K->task_blocks / KP_BLOCK_ROLE_DIV : 1;
    kp_task_kernel<<<K->task_blocks > role ? K->task_blocks : role + 1, KP_THREADS, kp_cache_bytes(K->task_cache),
                     c->stream>>>(L, pool, v, built, skeys, q, cap, K->task_epoch, level,
                                  c->kd_host_numbering ? -1 : KP_PATH_BITS - kp_root_bits(count), role, K->keys[cc],
                                  K->boxes[cc], K->keys[cc ^ 1], K->boxes[cc ^ 1], K->task_cache);
    ESS_CU_LAUNCH(err, "cuda kd task kernel");
    ESS_CU(err, cudaEventRecord(K->ev[3], c->stream), "cudaEventRecord(cuda kd tasks)");
    size_t sb = scratch;
    ESS_CU(err, cub::DeviceRadixSort::SortPairs(tmp, sb, skeys, skeys2, svals, order, (int)cap, 0, 64, c->stream),
           "cub::DeviceRadixSort::SortPairs(cuda kd tasks, %u)", cap);
    kp_rank_kernel<<<blocks, KP_THREADS, 0, c->stream>>>(q, order, rank, cap);
    ESS_CU_LAUNCH(err, "cuda kd task rank kernel");
    kp_place_kernel<<<blocks, KP_THREADS, 0, c->stream>>>(q, order, rank, built, nodes, count, base,
                                                         (ess_node *)K->d_out, cap);
    ESS_CU_LAUNCH(err, "cuda kd task place kernel");
    return ESS_OK;
}

/* The tasks' outcome once the stream is past them: *made, the pool's
 * nodes; *keyed, whether kp_place_kernel numbered them (else the host
 * must, from K->d_built). */
static ess_status kp_tasks_made(ess_cuda_ctx *c, kp_queue *q, uint32_t count, uint32_t cap, int level,
                                uint32_t *made, int *keyed, ess_error *err)
{
    kp_queue hq;
    ESS_CU(err, ess_cuda_copy(c, &hq, q, sizeof hq, cudaMemcpyDeviceToHost), "cuda kd tasks below level %d", level);
    /* (a warp task queues only one child of two, or none: the rest it
     * builds itself, so fewer are queued than made) */
    if (hq.fail || hq.pending || hq.given > cap || hq.given < count || (hq.given - count) % 2 ||
        hq.tail[0] + hq.tail[1] > hq.given || hq.tail[0] + hq.tail[1] < count)
        return ess_fail(err, ESS_E_INTERNAL,
                        "cuda kd parallel: the tasks below level %d ended with %u nodes (%u + %u queued), %u pending, "
                        "%u at most%s",
                        level, hq.given, hq.tail[0], hq.tail[1], hq.pending, cap,
                        hq.fail & 1u ? " (pool full)" : hq.fail ? " (a block's node in a warp's queue)" : "");
    *made = hq.given;
    *keyed = !hq.overflow;
    return ESS_OK;
}

#endif
