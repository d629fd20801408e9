/* The parallel k-d builder's work per node and per cell (kd_parallel.cu
 * has the algorithm): host-and-device functions with no CUDA runtime, so
 * that tests/test_kd_level.cc runs a level loop made of them on the host
 * and compares its trees with a recursive reference. The kernels of
 * kd_parallel.cu are loops over these. */
#ifndef ESSBENCH_CUDA_KD_LEVEL_CUH
#define ESSBENCH_CUDA_KD_LEVEL_CUH

#include <stdint.h>

#include "essbench/hierarchy.h"
#include "essbench/kd_rule.h"
#include "kd_cell.cuh"

/* cells: by default a node of at most this many is reduced in choose;
 * 256 took 3-8 % off the split of 64 (bench/RESULTS.md, ninth session) */
#define KP_SMALL 256
/* cells: by default the tasks build below the first level whose splitting
 * nodes hold at most this many (kp_wide) */
#define KP_TASKS 4096
#define KP_SMALL_SLOTS 5             /* slots an axis the small path keeps in registers (bins <= 4) */

/* A level's sizes, in device memory: written by the level before (the
 * root's by the host); fail is set by a level that found its arrays too
 * small (which the bounds below rule out; checked, not assumed). */
struct kp_head {
    uint32_t count, cells, base, fail;   /* nodes, cells, output index of the first node */
    uint32_t big;                        /* nodes the reduce folds (kp_big); 0: it has nothing to do */
    uint32_t wide;                       /* 0: the level goes to the tasks (kp_wide) */
    uint32_t ticket;                     /* the scan's blocks taken (kp_scan_kernel) */
};

/* A node of the level being built. */
struct kp_node {
    int32_t lo[3], hi[3];      /* tight box */
    ess_kd_plan plan;          /* rasters, bins, middle cut */
    uint32_t seg_begin, seg_count;
    uint32_t parent;           /* output index; UINT32_MAX for the root */
    int32_t depth;             /* root: 1 */
    int32_t halts;             /* a leaf before any reduction (ess_kd_halts) */
    int32_t pad;
};

/* Node j's slot block (see the header comment). */
KD_HD ess_kd_box *kp_slots_of(ess_kd_box *slots, uint32_t j, int N)
{
    const uint32_t G = ESS_KD_MAX_SLOTS / (uint32_t)(N + 1);
    return slots + (size_t)(j / G) * (3 * ESS_KD_MAX_SLOTS) + (size_t)(j % G) * (size_t)(N + 1);
}

/* A node of at most small cells (the build's threshold: KP_SMALL unless
 * ESSBENCH_CUDA_KD_SMALL says otherwise), whose choose warp fills its
 * slots itself, in registers, from its cells: no atomics, no slot memory
 * to read and clear. The reduce leaves its cells alone. */
KD_HD int kp_small(const kp_node &n, int N, uint32_t small) { return N < KP_SMALL_SLOTS && n.seg_count <= small; }

/* A node whose cells the reduce folds into its slots. */
KD_HD int kp_big(const kp_node &n, int N, uint32_t small) { return !n.halts && !kp_small(n, N, small); }

/* A node that keeps the level kernels going: one that may split and has
 * more than `tasks` cells, or any node while the tasks are off (tasks 0,
 * or more than 4 bins: the tasks decide as the warp does, kp_warp_choose).
 * A level without any goes to the tasks (kd_parallel.cu). */
KD_HD int kp_wide(const kp_node &n, int N, uint32_t tasks)
{
    return tasks == 0 || N >= KP_SMALL_SLOTS || (!n.halts && n.seg_count > tasks);
}

/* A small node's slots (kp_small), s[a * KP_SMALL_SLOTS + t]: the unions
 * by slot of the boxes of its cells first, first + step, ... (all of them
 * for 0, 1; a warp's lane takes lane, 32 and the warp unites the lanes'),
 * accumulated with every index fixed at compile time, so in registers.
 * cell(i, key, box) loads cell i (kp_cells: plain loads; the tasks read
 * through L2, kd_parallel.cu). */
struct kp_cells {
    const uint64_t *keys;
    const uint32_t *boxes;
    KD_HD void operator()(uint32_t i, uint64_t &key, uint32_t &box) const
    {
        key = keys[i];
        box = boxes[i];
    }
};

/* A small node's slot boundaries (bins <= 4): ess_kd_slot(plan, a, c) is
 * the number of t[a][k] <= c. A slot is a bin (nondecreasing in c: bin b
 * starts at candidate plane b's cell, ess_kd_candidate) plus one past the
 * middle cut, so at most bins - 1 + 1 boundaries an axis; the others are
 * INT32_MAX. The fold compares a cell with them instead of dividing by the
 * raster for each of its axes (ess_kd_bin), which was most of a fold's
 * integer work; test_kd_level checks them against ess_kd_slot. */
typedef struct kp_bounds {
    int32_t t[3][KP_SMALL_SLOTS - 1];
} kp_bounds;

KD_HD kp_bounds kp_bounds_of(const ess_kd_plan *p)
{
    kp_bounds bd;
ESS_UNROLL
    for (int a = 0; a < 3; a++) {
        const ess_kd_raster r = p->r[a];
        /* boundary k: bin k + 1's first cell for k < bins - 1, where bin(c)
         * >= b iff the raster column c - k0 + 1 (clamped to 0..n) is at
         * least floor(b (n + 1) / bins); then the cut's. Every index fixed
         * at compile time, so in registers. */
ESS_UNROLL
        for (int k = 0; k < KP_SMALL_SLOTS - 1; k++) {
            /* (n < 2^22: no overflow at 4 bins) */
            const int32_t m = (int32_t)((uint32_t)(k + 1) * (uint32_t)(r.n + 1) / (uint32_t)p->bins);
            bd.t[a][k] = k < p->bins - 1 ? (m <= 0 ? INT32_MIN : r.k0 - 1 + m)
                         : k == p->bins - 1 && a == p->cut_axis ? p->cut_cell
                                                                 : INT32_MAX;
        }
    }
    return bd;
}

KD_HD int kp_slot(const kp_bounds &bd, int a, int32_t c)
{
    int s = 0;
ESS_UNROLL
    for (int k = 0; k < KP_SMALL_SLOTS - 1; k++) s += c >= bd.t[a][k];
    return s;
}

/* One cell into a small node's slot boxes acc[a][t] (bd: kp_bounds_of its plan). */
KD_HD void kp_fold_cell(const kp_bounds &bd, uint64_t key, uint32_t packed, ess_kd_box (&acc)[3][KP_SMALL_SLOTS])
{
    int32_t c[3];
    kd_cell_of(key, c);
    ess_kd_box b;
    kd_cell_box(c, packed, &b);
ESS_UNROLL
    for (int a = 0; a < 3; a++) {
        const int sl = kp_slot(bd, a, c[a]);
ESS_UNROLL
        for (int t = 0; t < KP_SMALL_SLOTS; t++)
            if (t == sl) ess_kd_box_union(&acc[a][t], &b);
    }
}

/* The tasks and choose's small nodes load KP_AHEAD cells before they fold
 * any, so that a lane has that many loads in flight: one at a time, a
 * task's warp waited a memory latency per cell (bench/RESULTS.md, eleventh
 * session). In choose that costs a few spilled registers (ptxas: 40 bytes)
 * since the fold divides no more (kp_bounds); before, its budget had no
 * room for more than one. */
#define KP_AHEAD 4

template <int AHEAD, class CELL>
KD_HD void kp_small_slots_of(const kp_node *n, const CELL &cell, uint32_t first, uint32_t step, ess_kd_box *s)
{
    ess_kd_box acc[3][KP_SMALL_SLOTS];
ESS_UNROLL
    for (int a = 0; a < 3; a++)
ESS_UNROLL
        for (int t = 0; t < KP_SMALL_SLOTS; t++) ess_kd_box_clear(&acc[a][t]);
    const kp_bounds bd = kp_bounds_of(&n->plan);
    const uint32_t e = n->seg_begin + n->seg_count;
    uint32_t i = n->seg_begin + first;
    for (; AHEAD > 1 && i + (AHEAD - 1) * step < e; i += AHEAD * step) {
        uint64_t key[AHEAD];
        uint32_t packed[AHEAD];
ESS_UNROLL
        for (int u = 0; u < AHEAD; u++) cell(i + (uint32_t)u * step, key[u], packed[u]);
ESS_UNROLL
        for (int u = 0; u < AHEAD; u++) kp_fold_cell(bd, key[u], packed[u], acc);
    }
    for (; i < e; i += step) {
        uint64_t key;
        uint32_t packed;
        cell(i, key, packed);
        kp_fold_cell(bd, key, packed, acc);
    }
ESS_UNROLL
    for (int a = 0; a < 3; a++)
ESS_UNROLL
        for (int t = 0; t < KP_SMALL_SLOTS; t++) s[a * KP_SMALL_SLOTS + t] = acc[a][t];
}

KD_HD void kp_small_slots(const kp_node *n, const uint64_t *keys, const uint32_t *boxes, uint32_t first,
                          uint32_t step, ess_kd_box *s)
{
    kp_small_slots_of<1>(n, kp_cells{keys, boxes}, first, step, s);
}

/* A decision with no split (a leaf). */
KD_HD ess_kd_choice kp_no_split(void)
{
    ess_kd_choice ch;
    ch.split = 0;
    ch.axis = -1;
    ch.plane = 0;
    ess_kd_box_clear(&ch.child[0]);
    ess_kd_box_clear(&ch.child[1]);
    return ch;
}

/* The decision of node j, not small: a leaf if it halts, else from its
 * slots, which are left empty for the next level. */
KD_HD ess_kd_choice kp_choose_slots(const kp_node *nodes, uint32_t j, ess_kd_box *slots, int N)
{
    const kp_node *n = &nodes[j];
    if (n->halts) return kp_no_split();
    ess_kd_box *s = kp_slots_of(slots, j, N);
    const ess_kd_choice ch = ess_kd_choose(&n->plan, n->lo, n->hi, s);
    for (int a = 0; a < 3; a++)
        for (int t = 0; t <= N; t++) ess_kd_box_clear(&s[a * ESS_KD_MAX_SLOTS + t]);
    return ch;
}

/* Node j's decision (returned: whether it splits); its slots are left
 * empty for the next level. */
KD_HD int kp_choose_node(const kp_node *nodes, uint32_t j, const uint64_t *keys, const uint32_t *boxes,
                         ess_kd_box *slots, int N, uint32_t small, ess_kd_choice *dec)
{
    const kp_node *n = &nodes[j];
    ess_kd_choice ch;
    if (!n->halts && kp_small(*n, N, small)) {
        ess_kd_box s[3 * KP_SMALL_SLOTS];
        kp_small_slots(n, keys, boxes, 0, 1, s);
        ch = ess_kd_choose_upto(&n->plan, n->lo, n->hi, s, KP_SMALL_SLOTS, KP_SMALL_SLOTS - 1);
    } else {
        ch = kp_choose_slots(nodes, j, slots, N);
    }
    dec[j] = ch;
    return ch.split;
}

/* The side of cell i: 0 dropped (its node is a leaf), 1 left, 2^32 right. */
KD_HD uint64_t kp_side(const uint64_t *keys, const uint32_t *node_of, const ess_kd_choice *dec, uint64_t i)
{
    const ess_kd_choice *d = &dec[node_of[i]];
    if (!d->split) return 0u;
    return kd_cell_axis(keys[i], d->axis) < (d->plane >> ESS_KD_CELL_LOG) ? 1ull : 1ull << 32;
}

/* The chunked kernels' share of a level: block b of parts owns items [lo, hi). */
KD_HD void kp_chunk(uint32_t items, uint32_t b, uint32_t parts, uint32_t *lo, uint32_t *hi)
{
    const uint64_t per = ((uint64_t)items + parts - 1) / parts, l = per * b, e = l + per;
    *lo = (uint32_t)(l < items ? l : items);
    *hi = (uint32_t)(e < items ? e : items);
}

struct kp_level {
    uint32_t count, cells, base;   /* this level's header */
    uint32_t out_cap, next_cap;    /* nodes the output and the next level's records hold */
    int N, deep;
    uint32_t small;                /* kp_small's threshold */
    uint32_t tasks;                /* kp_wide's threshold (0: no tasks) */
    uint64_t mls3, root_vol;
};

/* The next level's header from this level's scans. */
KD_HD kp_head kp_next_head(const kp_level &L, const uint32_t *child, const uint64_t *S)
{
    const uint64_t t = S[L.cells];
    kp_head n;
    n.count = child[L.count];
    n.cells = (uint32_t)t + (uint32_t)(t >> 32);
    n.base = L.base + L.count;
    n.fail = 0;
    n.big = 0;   /* counted by emit (kp_emit_node's big and wide) */
    n.wide = 0;
    n.ticket = 0;
    return n;
}

/* Node j's output node and its children's records; 0, or 1 where the
 * arrays are too small for them (nothing written then). *big: how many of
 * the children the next level's reduce folds (kp_big); *wide: how many are
 * kp_wide. */
KD_HD int kp_emit_node(const kp_level &L, const kp_node *nodes, const ess_kd_choice *dec, const uint32_t *child,
                       const uint64_t *S, ess_node *out, kp_node *next, uint32_t j, uint32_t *big, uint32_t *wide)
{
    *big = 0;
    *wide = 0;
    const kp_node &n = nodes[j];
    const ess_kd_choice &d = dec[j];
    ess_node o;
    for (int a = 0; a < 3; a++) {
        o.lo[a] = n.lo[a];
        o.hi[a] = n.hi[a];
    }
    o.first_child = d.split ? L.base + L.count + child[j] : 0u;
    o.parent = n.parent;
    if ((uint64_t)L.base + j >= L.out_cap || (d.split && (uint64_t)child[j] + 2u > L.next_cap)) return 1;
    out[L.base + j] = o;
    if (!d.split) return 0;
    const uint64_t Sb = S[n.seg_begin], Se = S[n.seg_begin + n.seg_count];
    const uint32_t lb = (uint32_t)Sb, rb = (uint32_t)(Sb >> 32), le = (uint32_t)Se, re = (uint32_t)(Se >> 32);
    for (int s = 0; s < 2; s++) {
        kp_node m;
        for (int a = 0; a < 3; a++) {
            m.lo[a] = d.child[s].lo[a];
            m.hi[a] = d.child[s].hi[a];
        }
        m.depth = n.depth + 1;
        m.parent = L.base + j;
        m.halts = ess_kd_halts(ess_kd_volume(m.lo, m.hi), m.depth, L.deep, L.root_vol);
        m.plan = ess_kd_plan_of(m.lo, m.hi, L.N, L.mls3);
        m.seg_begin = s ? le + rb : lb + rb;
        m.seg_count = s ? re - rb : le - lb;
        m.pad = 0;
        *big += (uint32_t)kp_big(m, L.N, L.small);
        *wide += (uint32_t)kp_wide(m, L.N, L.tasks);
        next[child[j] + (uint32_t)s] = m;
    }
    return 0;
}

/* Cell i into its child's segment (stable), unless its node is a leaf. */
KD_HD void kp_scatter_cell(uint32_t i, const uint64_t *keys, const uint32_t *boxes, const uint32_t *node_of,
                           const kp_node *nodes, const ess_kd_choice *dec, const uint32_t *child, const uint64_t *S,
                           uint64_t *nkeys, uint32_t *nboxes, uint32_t *nnode_of)
{
    const uint64_t side = kp_side(keys, node_of, dec, i);
    if (!side) return;
    const uint32_t j = node_of[i];
    const uint64_t Si = S[i];
    uint32_t dst;
    if (side == 1u) dst = (uint32_t)(S[nodes[j].seg_begin] >> 32) + (uint32_t)Si;
    else dst = (uint32_t)S[nodes[j].seg_begin + nodes[j].seg_count] + (uint32_t)(Si >> 32);
    nkeys[dst] = keys[i];
    nboxes[dst] = boxes[i];
    nnode_of[dst] = child[j] + (side == 1u ? 0u : 1u);
}

/* ---- the tasks: the levels below the first level of narrow nodes ------------------
 * (kd_parallel.cu has the kernel.) A task is one node: its warp reduces its
 * cells itself, decides, moves its cells into its children's halves of its
 * segment in the other cell buffer, and writes its children as two new
 * tasks. The tasks' nodes live in a pool: the level's nodes first, in level
 * order (the forest's roots), each split node's two children at the next
 * free pair of ids. */
struct kp_task {
    int32_t lo[3], hi[3];
    uint32_t seg_begin, seg_count;
    int32_t depth;
    uint32_t pad;
    uint64_t path;             /* kp_task_key's path */
};

/* A task's place in the tree's numbering, as a sort key. Below the roots,
 * a level of the forest holds the children of the level above in order,
 * so the breadth-first order of one level is the order of its nodes'
 * paths, read as numbers: root r's path is r, child s of a node with path
 * q has 2q + s (the same number of bits on one level, r's first). The key
 * puts the level (depth below the roots, dr) above the path: sorted keys
 * are the breadth-first order of the whole forest. The path fits while
 * dr plus the roots' bits (kp_root_bits) is at most KP_PATH_BITS; deeper
 * forests are numbered on the host (kp_tail_layout). */
#define KP_PATH_BITS 56
KD_HD uint64_t kp_task_key(int32_t dr, uint64_t path) { return (uint64_t)dr << KP_PATH_BITS | path; }

/* The bits of root indices 0..roots-1. */
KD_HD int kp_root_bits(uint32_t roots)
{
    int b = 0;
    while (b < 32 && (roots - 1u) >> b) b++;
    return b;
}

/* Where the tasks put a split node's children (kd_tasks.cuh's kp_split_of
 * and kp_split_publish). A child goes to the queue of its size, 0 for a
 * block's task (more than KP_BLOCK_TASK cells), 1 for a warp's; one that
 * halts (-1) is recorded at once, never queued. Of the children in its
 * own queue (`mine`) the splitting worker goes on with the one with more
 * cells (the left on a tie), -1 where there is none; the others are
 * queued. Its node's count in `pending` passes to the child it goes on
 * with and each queued child adds one, so pending changes by the queued
 * children plus the one gone on with, less the node itself. */
#define KP_BLOCK_TASK 256        /* cells: above it, a block's task (256 and 512 beat 2048; eleventh session) */
KD_HD int kp_child_queue(const kp_node &child) { return child.halts ? -1 : (child.seg_count > KP_BLOCK_TASK ? 0 : 1); }

KD_HD int kp_go_on(int q0, int q1, uint32_t count0, uint32_t count1, int mine)
{
    const bool m0 = q0 == mine, m1 = q1 == mine;
    return m0 && m1 ? (count0 >= count1 ? 0 : 1) : (m0 ? 0 : (m1 ? 1 : -1));
}

/* Whether child `side` (its queue q) is queued when the worker goes on with `next`. */
KD_HD bool kp_queued(int q, int next, int side) { return q >= 0 && next != side; }

KD_HD int kp_pending_change(int q0, int q1, int next)
{
    return (int)kp_queued(q0, next, 0) + (int)kp_queued(q1, next, 1) + (next >= 0) - 1;
}

/* A task's node as the level functions take it (its plan and halting are
 * emit's, kp_emit_node). */
KD_HD kp_node kp_task_node(const kp_task &t, const kp_level &L)
{
    kp_node n;
    for (int a = 0; a < 3; a++) {
        n.lo[a] = t.lo[a];
        n.hi[a] = t.hi[a];
    }
    n.plan = ess_kd_plan_of(n.lo, n.hi, L.N, L.mls3);
    n.seg_begin = t.seg_begin;
    n.seg_count = t.seg_count;
    n.parent = UINT32_MAX;
    n.depth = t.depth;
    n.halts = ess_kd_halts(ess_kd_volume(n.lo, n.hi), n.depth, L.deep, L.root_vol);
    n.pad = 0;
    return n;
}

/* The children of node n (path: its task's) split by d, whose left holds
 * nl of its cells: the left child's segment first, the right one's after
 * it. */
KD_HD void kp_task_children(const kp_node &n, uint64_t path, const ess_kd_choice &d, uint32_t nl, kp_task c[2])
{
    for (int s = 0; s < 2; s++) {
        for (int a = 0; a < 3; a++) {
            c[s].lo[a] = d.child[s].lo[a];
            c[s].hi[a] = d.child[s].hi[a];
        }
        c[s].seg_begin = s ? n.seg_begin + nl : n.seg_begin;
        c[s].seg_count = s ? n.seg_count - nl : nl;
        c[s].depth = n.depth + 1;
        c[s].pad = 0;
        c[s].path = path << 1 | (uint64_t)s;
    }
}

/* The tasks' pool as ess_forest_layout reads it. */
static inline const ess_build_node *kp_pool_at(const void *pool, uint32_t id)
{
    return (const ess_build_node *)pool + id;
}

/* The whole tree (host): top[0, base) from the level kernels, numbered
 * already, then the tasks' forest breadth first from its roots (pool ids
 * 0..roots-1, the level's nodes base.. in order; pool[k].child the pool id
 * of k's first child, 0 for a leaf) by ess_forest_layout, the loop of
 * ess_hierarchy_layout: a level below the roots holds exactly the
 * children of the level above, in order. tree has room for base + count
 * nodes, order for count ids. Returns 0, or 1 where the pool is not a
 * forest of count nodes reachable from the roots. */
static inline int kp_tail_layout(ess_node *tree, uint32_t base, const ess_build_node *pool, uint32_t roots,
                                 uint32_t count, uint32_t *order)
{
    int bad = 0;
    if (ess_forest_layout(pool, kp_pool_at, roots, count, count, base, tree + base, order, &bad) != count || bad) return 1;
    /* the roots' parents: the top's nodes that point at them */
    for (uint32_t i = 0; i < base; i++)
        if (tree[i].first_child >= base)
            for (uint32_t s = 0; s < 2; s++) tree[tree[i].first_child + s].parent = i;
    if (base == 0) tree[0].parent = UINT32_MAX;
    return 0;
}

#endif
