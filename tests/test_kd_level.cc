/* The parallel k-d builder's per-node and per-cell work
 * (src/backend_cuda/kd_level.cuh) run on the host, where CI has no GPU: a
 * level loop made of those functions, in the order kd_parallel.cu's kernels
 * run them (reduce, choose, the two scans, emit, scatter), must give the
 * tree that a plain recursion gives, node for node in breadth-first order.
 * The recursion shares only the split rule (include/essbench/kd_rule.h,
 * which test_kd checks on its own); what is under test is the level
 * machinery: segments of cells kept in node order, the child and side
 * scans, emit's segment arithmetic, the stable scatter, and the small
 * nodes whose slots their choose thread fills from registers instead of
 * the reduce's atomics (bins <= 4, at most KP_SMALL cells), against the
 * slot path (bins 8, and every node above KP_SMALL cells). Cells are
 * random, scattered or in clusters, with random tight boxes; the halting
 * modes are the benchmark's (shallow, deep, max leaf size 32^3). The
 * chunks of the chunked kernels must tile every level in order. Below
 * the levels the tasks run as the task kernel schedules them (blocks' and
 * warps' chains in a random interleaving, with its rule for where each
 * child goes and its count of pending tasks). The GPU tests
 * (test_cuda_kd) build the same trees on a device. */
#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <random>
#include <vector>

extern "C" {
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>

#include <cmocka.h>
}

/* ---- stand-ins for what kd_level.cuh takes from CUDA ---------------------- */
#define __host__
#define __device__
#define __forceinline__ inline

#include "../src/backend_cuda/kd_level.cuh"

struct cells {
    std::vector<uint64_t> keys;
    std::vector<uint32_t> boxes;
};

struct params {
    int N, deep;
    uint64_t mls3;
    uint32_t small = KP_SMALL;   /* kp_small's threshold */
    uint32_t tasks = 0;          /* kp_wide's threshold (0: no tasks) */
};

static void cell_box(const cells &C, size_t i, ess_kd_box *b)
{
    int32_t c[3];
    kd_cell_of(C.keys[i], c);
    kd_cell_box(c, C.boxes[i], b);
}

/* ---- the reference: one node at a time, depth first ----------------------- */

struct ref_node {
    int32_t lo[3], hi[3];
    int kid[2] = {-1, -1};   /* indices in the vector; -1: a leaf */
};

static int ref_build(std::vector<ref_node> &out, const cells &C, const std::vector<size_t> &mine, const int32_t lo[3],
                     const int32_t hi[3], int depth, const params &P, uint64_t root_vol)
{
    const int id = (int)out.size();
    out.push_back(ref_node());
    for (int a = 0; a < 3; a++) {
        out[id].lo[a] = lo[a];
        out[id].hi[a] = hi[a];
    }
    if (ess_kd_halts(ess_kd_volume(lo, hi), depth, P.deep, root_vol)) return id;
    const ess_kd_plan plan = ess_kd_plan_of(lo, hi, P.N, P.mls3);
    std::vector<ess_kd_box> slots(3 * ESS_KD_MAX_SLOTS);
    for (auto &s : slots) ess_kd_box_clear(&s);
    for (size_t i : mine) {
        int32_t c[3];
        kd_cell_of(C.keys[i], c);
        ess_kd_box b;
        kd_cell_box(c, C.boxes[i], &b);
        for (int a = 0; a < 3; a++) ess_kd_box_union(&slots[a * ESS_KD_MAX_SLOTS + ess_kd_slot(&plan, a, c[a])], &b);
    }
    const ess_kd_choice ch = ess_kd_choose(&plan, lo, hi, slots.data());
    if (!ch.split) return id;
    std::vector<size_t> side[2];
    for (size_t i : mine) side[kd_cell_axis(C.keys[i], ch.axis) < (ch.plane >> ESS_KD_CELL_LOG) ? 0 : 1].push_back(i);
    for (int s = 0; s < 2; s++) {
        const int k = ref_build(out, C, side[s], ch.child[s].lo, ch.child[s].hi, depth + 1, P, root_vol);
        out[id].kid[s] = k;
    }
    return id;
}

/* ---- the level loop, as kd_parallel.cu runs it ------------------------------ */

struct level_stats {
    uint64_t small_nodes = 0, slot_nodes = 0;   /* nodes chosen by each path */
    uint64_t task_nodes = 0;                    /* nodes the tasks made */
    uint64_t keyed_forests = 0;                 /* forests numbered by sorted keys */
    uint64_t halted_in_place = 0;               /* children recorded by their parent's worker */
    uint64_t gone_on[2] = {0, 0};               /* children a block's / a warp's worker went on with */
};

/* A small node's slots from 32 lanes' shares of its cells (lane l: cells
 * l, l + 32, ..., KP_AHEAD at a time), united as the warp unites them,
 * equal those of one thread walking them all, one at a time. */
static void check_lane_shares(const kp_node &m, const cells &C)
{
    ess_kd_box whole[3 * KP_SMALL_SLOTS], united[3 * KP_SMALL_SLOTS];
    kp_small_slots(&m, C.keys.data(), C.boxes.data(), 0, 1, whole);
    for (auto &b : united) ess_kd_box_clear(&b);
    for (uint32_t lane = 0; lane < 32; lane++) {
        ess_kd_box share[3 * KP_SMALL_SLOTS];
        /* as choose loads them: KP_AHEAD at a time */
        kp_small_slots_of<KP_AHEAD>(&m, kp_cells{C.keys.data(), C.boxes.data()}, lane, 32, share);
        for (int t = 0; t < 3 * KP_SMALL_SLOTS; t++) ess_kd_box_union(&united[t], &share[t]);
    }
    for (int t = 0; t < 3 * KP_SMALL_SLOTS; t++)
        for (int a = 0; a < 3; a++) {
            assert_int_equal(united[t].lo[a], whole[t].lo[a]);
            assert_int_equal(united[t].hi[a], whole[t].hi[a]);
        }
}


/* The tasks below level L's nodes as kd_tasks.cuh's kernel schedules
 * them, one step at a time: pool ids 0.. are the level's nodes, a split
 * task's children take the next pair. Workers of both kinds run chains
 * in a random interleaving, as the GPU's blocks and warps do: a worker
 * takes a queued task, and on a split records the children that halt,
 * queues the others but the one it goes on with (kd_level.cuh's
 * kp_child_queue, kp_go_on, kp_queued), and keeps `pending` by
 * kp_pending_change, which must reach 0 exactly when the last node is
 * done. A block's worker moves all its node's cells into the other
 * buffer (the left side in order from the segment's start, the right side
 * backwards from its end); a warp's keeps them in its registers and writes
 * only a queued child's, so the segment of the child it goes on with is
 * poisoned in the buffer: no task may read it. Then kp_tail_layout numbers
 * the nodes after out[0, L.base). */
struct task_chain {
    uint32_t id;
    int mine;                                          /* 0: a block's worker, 1: a warp's */
    std::vector<std::pair<uint64_t, uint32_t>> regs;   /* a warp's cells (from the buffer at its first task) */
    bool loaded;
};

static const uint64_t poison_key = ~0ull;

static void tasks_build(const kp_level &L, const std::vector<kp_node> &nodes, const cells &C,
                        std::vector<ess_node> &out, std::mt19937_64 &rng, level_stats *st)
{
    const uint32_t roots = (uint32_t)nodes.size(), n = (uint32_t)C.keys.size();
    std::vector<kp_task> pool(2 * (size_t)n + roots);
    std::vector<ess_build_node> built(pool.size());
    std::vector<int> recorded(pool.size(), 0);
    for (uint32_t j = 0; j < roots; j++) {
        for (int a = 0; a < 3; a++) {
            pool[j].lo[a] = nodes[j].lo[a];
            pool[j].hi[a] = nodes[j].hi[a];
        }
        pool[j].seg_begin = nodes[j].seg_begin;
        pool[j].seg_count = nodes[j].seg_count;
        pool[j].depth = nodes[j].depth;
        pool[j].path = j;
    }
    cells buf[2] = {C, C};
    /* queued tasks with their queue (the roots as kd_tasks.cuh's
     * kp_task_init_kernel queues them: one that halts to the warps) */
    std::vector<std::pair<uint32_t, int>> ready;
    for (uint32_t j = 0; j < roots; j++) ready.push_back({j, kp_child_queue(nodes[j]) == 0 ? 0 : 1});
    std::vector<task_chain> chains;
    uint32_t used = roots;
    int64_t pending = roots;
    const int32_t depth0 = nodes[0].depth;
    auto record = [&](uint32_t id, const kp_node &m, uint32_t child) {
        assert_int_equal(recorded[id], 0);
        recorded[id] = 1;
        ess_build_node &o = built[id];
        for (int a = 0; a < 3; a++) {
            o.lo[a] = m.lo[a];
            o.hi[a] = m.hi[a];
        }
        o.child = child;
        st->task_nodes++;
    };
    auto done = [&](size_t k) {
        pending--;
        assert_true(pending >= 0);
        chains.erase(chains.begin() + (long)k);
        /* the end is marked when pending reaches 0: nothing may be left */
        if (pending == 0) assert_true(chains.empty() && ready.empty());
    };
    while (!ready.empty() || !chains.empty()) {
        /* a worker takes a queued task, or a running chain takes a step */
        if (!ready.empty() && (chains.empty() || rng() % 3 == 0)) {
            const size_t pick = rng() % ready.size();
            chains.push_back({ready[pick].first, ready[pick].second, {}, false});
            ready[pick] = ready.back();
            ready.pop_back();
            continue;
        }
        const size_t k = rng() % chains.size();
        task_chain &ch = chains[k];
        const uint32_t t = ch.id;
        const kp_node m = kp_task_node(pool[t], L);
        /* the level's own records agree with what a task recomputes */
        if (t < roots) {
            assert_int_equal(m.halts, nodes[t].halts);
            assert_memory_equal(&m.plan, &nodes[t].plan, sizeof m.plan);
        }
        if (m.halts) {
            record(t, m, 0);
            done(k);
            continue;
        }
        /* a queued task's cells from its buffer; a warp's chain then keeps them */
        const cells &src = buf[(m.depth - depth0) & 1];
        cells &dst = buf[(m.depth - depth0 + 1) & 1];
        cells own;
        if (ch.mine == 1 && ch.loaded) {
            assert_int_equal(ch.regs.size(), m.seg_count);
            for (const auto &c : ch.regs) {
                own.keys.push_back(c.first);
                own.boxes.push_back(c.second);
            }
        } else {
            own.keys.assign(src.keys.begin() + m.seg_begin, src.keys.begin() + m.seg_begin + m.seg_count);
            own.boxes.assign(src.boxes.begin() + m.seg_begin, src.boxes.begin() + m.seg_begin + m.seg_count);
        }
        for (uint64_t key : own.keys) assert_true(key != poison_key);
        kp_node mm = m;
        mm.seg_begin = 0;
        ess_kd_box s[3 * KP_SMALL_SLOTS];
        kp_small_slots_of<KP_AHEAD>(&mm, kp_cells{own.keys.data(), own.boxes.data()}, 0, 1, s);
        const ess_kd_choice d = ess_kd_choose_upto(&m.plan, m.lo, m.hi, s, KP_SMALL_SLOTS, KP_SMALL_SLOTS - 1);
        if (!d.split) {
            record(t, m, 0);
            done(k);
            continue;
        }
        std::vector<std::pair<uint64_t, uint32_t>> side[2];
        for (uint32_t i = 0; i < m.seg_count; i++) {
            const bool left = kd_cell_axis(own.keys[i], d.axis) < (d.plane >> ESS_KD_CELL_LOG);
            side[left ? 0 : 1].push_back({own.keys[i], own.boxes[i]});
        }
        const uint32_t nl = (uint32_t)side[0].size();
        assert_true(nl > 0 && nl < m.seg_count);
        kp_task kids[2];
        kp_task_children(m, pool[t].path, d, nl, kids);
        const kp_node kn[2] = {kp_task_node(kids[0], L), kp_task_node(kids[1], L)};
        const int q[2] = {kp_child_queue(kn[0]), kp_child_queue(kn[1])};
        const int next = kp_go_on(q[0], q[1], kids[0].seg_count, kids[1].seg_count, ch.mine);
        /* a warp's node has warp tasks for children: one of them goes on
         * wherever one may split */
        if (ch.mine == 1) assert_true(q[0] != 0 && q[1] != 0 && (next >= 0 || (q[0] < 0 && q[1] < 0)));
        assert_true(used + 2 <= pool.size());
        const uint32_t c = used;
        used += 2;
        pending += kp_pending_change(q[0], q[1], next);
        for (int sd = 0; sd < 2; sd++) {
            pool[c + sd] = kids[sd];
            /* the child's cells in the other buffer: all of them from a
             * block, a queued child's only from a warp */
            const bool write = ch.mine == 0 || kp_queued(q[sd], next, sd);
            for (size_t i = 0; i < side[sd].size(); i++) {
                const uint32_t at = sd == 0 ? kids[0].seg_begin + (uint32_t)i
                                            : kids[1].seg_begin + kids[1].seg_count - 1 - (uint32_t)i;
                dst.keys[at] = write ? side[sd][i].first : poison_key;
                dst.boxes[at] = write ? side[sd][i].second : 0u;
            }
            if (q[sd] < 0) {
                record(c + sd, kn[sd], 0);
                st->halted_in_place++;
            } else if (kp_queued(q[sd], next, sd)) {
                ready.push_back({c + (uint32_t)sd, q[sd]});
            }
        }
        record(t, m, c);
        if (next < 0) {
            /* none of the children is this worker's: the chain ends (the
             * node's own count left pending with the change above) */
            chains.erase(chains.begin() + (long)k);
            if (pending == 0) assert_true(chains.empty() && ready.empty());
            continue;
        }
        st->gone_on[ch.mine]++;
        ch.id = c + (uint32_t)next;
        ch.regs = side[next];
        ch.loaded = true;
    }
    assert_int_equal(pending, 0);
    for (uint32_t id = 0; id < used; id++) assert_int_equal(recorded[id], 1);
    out.resize((size_t)L.base + used);
    std::vector<uint32_t> order(used);
    assert_int_equal(kp_tail_layout(out.data(), L.base, built.data(), roots, used, order.data()), 0);
    /* the GPU's numbering: the pool sorted by kp_task_key, where the paths
     * fit, is the same breadth-first order */
    int32_t deepest = 0;
    for (uint32_t t = 0; t < used; t++) deepest = std::max(deepest, pool[t].depth - depth0);
    if (deepest + kp_root_bits(roots) > KP_PATH_BITS) return;
    std::vector<std::pair<uint64_t, uint32_t>> keyed(used);
    for (uint32_t t = 0; t < used; t++) keyed[t] = {kp_task_key(pool[t].depth - depth0, pool[t].path), t};
    std::sort(keyed.begin(), keyed.end());
    for (uint32_t k = 0; k < used; k++) {
        assert_int_equal(keyed[k].second, order[k]);
        if (k) assert_true(keyed[k - 1].first < keyed[k].first);
    }
    st->keyed_forests++;
}

static std::vector<ess_node> level_build(cells C, const params &P, level_stats *st)
{
    const uint32_t n = (uint32_t)C.keys.size();
    std::vector<ess_node> out(2 * (size_t)n > 1 ? 2 * (size_t)n - 1 : 1);
    kp_level L;
    memset(&L, 0, sizeof L);
    L.N = P.N;
    L.small = P.small;
    L.tasks = P.tasks;
    L.deep = P.deep;
    L.mls3 = P.mls3;
    L.out_cap = (uint32_t)out.size();
    kp_node root;
    memset(&root, 0, sizeof root);
    ess_kd_box u;
    ess_kd_box_clear(&u);
    for (uint32_t i = 0; i < n; i++) {
        ess_kd_box b;
        cell_box(C, i, &b);
        ess_kd_box_union(&u, &b);
    }
    for (int a = 0; a < 3; a++) {
        root.lo[a] = u.lo[a];
        root.hi[a] = u.hi[a];
    }
    L.root_vol = ess_kd_volume(root.lo, root.hi);
    root.plan = ess_kd_plan_of(root.lo, root.hi, P.N, P.mls3);
    root.seg_count = n;
    root.parent = UINT32_MAX;
    root.depth = 1;
    root.halts = ess_kd_halts(L.root_vol, 1, P.deep, L.root_vol);
    std::vector<kp_node> nodes(1, root);
    std::vector<uint32_t> node_of(n, 0u);
    kp_head h = {1u, n, 0u, 0u, (uint32_t)kp_big(root, P.N, P.small), (uint32_t)kp_wide(root, P.N, P.tasks), 0u};
    std::mt19937_64 rng(n);
    while (h.count) {
        if (!h.wide) {
            /* a level of narrow nodes only: the tasks build the rest */
            L.base = h.base;
            tasks_build(L, nodes, C, out, rng, st);
            return out;
        }
        L.count = h.count;
        L.cells = h.cells;
        L.base = h.base;
        /* every node owns a cell; at most twice the nodes next */
        L.next_cap = std::min(2 * h.count, h.cells);
        /* reduce: the slot nodes' cells, by atomic union on the GPU */
        const uint32_t G = ESS_KD_MAX_SLOTS / (uint32_t)(P.N + 1);
        std::vector<ess_kd_box> slots((size_t)((h.count + G - 1) / G) * 3 * ESS_KD_MAX_SLOTS);
        for (auto &s : slots) ess_kd_box_clear(&s);
        for (uint32_t i = 0; i < h.cells; i++) {
            const kp_node &m = nodes[node_of[i]];
            if (m.halts || kp_small(m, P.N, P.small)) continue;
            int32_t c[3];
            kd_cell_of(C.keys[i], c);
            ess_kd_box b;
            kd_cell_box(c, C.boxes[i], &b);
            for (int a = 0; a < 3; a++)
                ess_kd_box_union(kp_slots_of(slots.data(), node_of[i], P.N) + a * ESS_KD_MAX_SLOTS +
                                     ess_kd_slot(&m.plan, a, c[a]),
                                 &b);
        }
        /* the header's count of nodes the reduce folds (emit's) */
        uint32_t big = 0;
        for (uint32_t j = 0; j < h.count; j++) big += (uint32_t)kp_big(nodes[j], P.N, P.small);
        assert_int_equal(h.big, big);
        std::vector<ess_kd_choice> dec(h.count);
        for (uint32_t j = 0; j < h.count; j++) {
            if (!nodes[j].halts) (kp_small(nodes[j], P.N, P.small) ? st->small_nodes : st->slot_nodes)++;
            if (!nodes[j].halts && kp_small(nodes[j], P.N, P.small)) check_lane_shares(nodes[j], C);
            kp_choose_node(nodes.data(), j, C.keys.data(), C.boxes.data(), slots.data(), P.N, P.small, dec.data());
        }
        /* choose leaves the slots empty for the next level */
        for (const auto &s : slots) assert_true(ess_kd_box_empty(&s));
        std::vector<uint32_t> child(h.count + 1, 0u);
        for (uint32_t j = 0; j < h.count; j++) child[j + 1] = child[j] + (dec[j].split ? 2u : 0u);
        std::vector<uint64_t> S(h.cells + 1, 0u);
        for (uint32_t i = 0; i < h.cells; i++)
            S[i + 1] = S[i] + kp_side(C.keys.data(), node_of.data(), dec.data(), i);
        std::vector<kp_node> next(L.next_cap);
        uint32_t next_big = 0, next_wide = 0;
        for (uint32_t j = 0; j < h.count; j++) {
            uint32_t b = 0, w = 0;
            assert_int_equal(
                kp_emit_node(L, nodes.data(), dec.data(), child.data(), S.data(), out.data(), next.data(), j, &b, &w),
                0);
            next_big += b;
            next_wide += w;
        }
        kp_head nh = kp_next_head(L, child.data(), S.data());
        nh.big = next_big;   /* the emit kernel's atomic sums */
        nh.wide = next_wide;
        cells D;
        D.keys.assign(nh.cells, 0u);
        D.boxes.assign(nh.cells, 0u);
        std::vector<uint32_t> nnode_of(nh.cells, UINT32_MAX);
        for (uint32_t i = 0; i < h.cells; i++)
            kp_scatter_cell(i, C.keys.data(), C.boxes.data(), node_of.data(), nodes.data(), dec.data(), child.data(),
                            S.data(), D.keys.data(), D.boxes.data(), nnode_of.data());
        /* every kept cell landed once, inside its node's segment */
        for (uint32_t i = 0; i < nh.cells; i++) {
            assert_true(nnode_of[i] < nh.count);
            const kp_node &m = next[nnode_of[i]];
            assert_true(i >= m.seg_begin && i < m.seg_begin + m.seg_count);
        }
        next.resize(nh.count);
        nodes.swap(next);
        node_of.swap(nnode_of);
        C = D;
        h = nh;
    }
    out.resize(h.base);
    return out;
}

/* ---- comparison -------------------------------------------------------------------- */

static void same_tree(const std::vector<ess_node> &got, const std::vector<ref_node> &want, uint32_t g, int w,
                      uint32_t parent, uint32_t *visited)
{
    assert_true(g < got.size());
    const ess_node &a = got[g];
    const ref_node &b = want[(size_t)w];
    (*visited)++;
    for (int k = 0; k < 3; k++) {
        assert_int_equal(a.lo[k], b.lo[k]);
        assert_int_equal(a.hi[k], b.hi[k]);
    }
    assert_int_equal(a.parent, parent);
    if (b.kid[0] < 0) {
        assert_int_equal(a.first_child, 0u);
        return;
    }
    assert_true(a.first_child > g);
    for (int s = 0; s < 2; s++) same_tree(got, want, a.first_child + (uint32_t)s, b.kid[s], g, visited);
}

/* Random non-empty cells in a grid of nc^3: scattered (probability p) or
 * in a few balls, each with a random tight box; sorted by key. */
static cells random_cells(std::mt19937_64 &rng, int nc, bool clustered)
{
    std::uniform_real_distribution<double> U(0.0, 1.0);
    std::uniform_int_distribution<int> V(0, 7);
    const double p = 0.02 + 0.3 * U(rng);
    double ball[4][4];
    for (auto &b : ball) {
        for (int a = 0; a < 3; a++) b[a] = U(rng) * nc;
        b[3] = (0.05 + 0.25 * U(rng)) * nc;
    }
    std::vector<std::pair<uint64_t, uint32_t>> v;
    for (int z = 0; z < nc; z++)
        for (int y = 0; y < nc; y++)
            for (int x = 0; x < nc; x++) {
                bool on = false;
                if (clustered) {
                    for (auto &b : ball) {
                        const double dx = x - b[0], dy = y - b[1], dz = z - b[2];
                        on = on || dx * dx + dy * dy + dz * dz <= b[3] * b[3];
                    }
                    on = on && U(rng) < 0.9;
                } else {
                    on = U(rng) < p;
                }
                if (!on) continue;
                int32_t l[3], h[3];
                for (int a = 0; a < 3; a++) {
                    int q = V(rng), r = V(rng);
                    l[a] = std::min(q, r);
                    h[a] = std::max(q, r);
                }
                v.push_back({kd_morton(x, y, z), kd_pack_box(l, h)});
            }
    std::sort(v.begin(), v.end());
    cells C;
    for (auto &e : v) {
        C.keys.push_back(e.first);
        C.boxes.push_back(e.second);
    }
    return C;
}

static void check_case(const cells &C, const params &P, level_stats *st)
{
    if (C.keys.empty()) return;
    std::vector<size_t> all(C.keys.size());
    for (size_t i = 0; i < all.size(); i++) all[i] = i;
    ess_kd_box u;
    ess_kd_box_clear(&u);
    for (size_t i = 0; i < all.size(); i++) {
        ess_kd_box b;
        cell_box(C, i, &b);
        ess_kd_box_union(&u, &b);
    }
    std::vector<ref_node> want;
    ref_build(want, C, all, u.lo, u.hi, 1, P, ess_kd_volume(u.lo, u.hi));
    const std::vector<ess_node> got = level_build(C, P, st);
    assert_int_equal(got.size(), want.size());
    uint32_t visited = 0;
    same_tree(got, want, 0, 0, UINT32_MAX, &visited);
    assert_int_equal(visited, got.size());
}

static void test_level_loop_matches_recursion(void **state)
{
    (void)state;
    std::mt19937_64 rng(20261215);
    const params modes[] = {
        {4, 0, 0},                    /* kd-shallow */
        {4, 1, 0},                    /* deep */
        {4, 1, 32ull * 32 * 32},      /* kd-mls32 */
        {2, 1, 32ull * 32 * 32},      /* small path, fewest bins */
        {8, 1, 32ull * 32 * 32},      /* slot path only (bins > 4) */
        {4, 1, 32ull * 32 * 32, 0},   /* slot path only (no small nodes: ESSBENCH_CUDA_KD_SMALL=0) */
        {4, 1, 32ull * 32 * 32, 1024},/* small nodes of up to 1024 cells */
        {3, 0, 0, 64},                /* kd-shallow, odd bins, up to 64 */
        {4, 1, 32ull * 32 * 32, KP_SMALL, 64},      /* kd-mls32, the tasks below 64 cells */
        {4, 0, 0, KP_SMALL, 1},                     /* kd-shallow, tasks only for single cells */
        {2, 1, 0, KP_SMALL, 1u << 20},              /* deep, all of it as tasks */
        {4, 1, 32ull * 32 * 32, 0, 300},            /* tasks beside the slot path only */
        {8, 1, 32ull * 32 * 32, KP_SMALL, 4096},    /* bins > 4: no tasks */
    };
    level_stats st;
    int cases = 0;
    for (int rep = 0; rep < 12; rep++)
        for (const params &P : modes) {
            std::uniform_int_distribution<int> NC(1, 28);
            const cells C = random_cells(rng, NC(rng), rep % 2 == 1);
            check_case(C, P, &st);
            cases++;
        }
    /* volumes whose tasks start above KP_BLOCK_TASK cells, so that blocks'
     * chains go on too: deep and kd-mls32, all of it as tasks */
    for (int rep = 0; rep < 6; rep++) {
        const params P = {rep < 3 ? 2 : 4, 1, rep < 3 ? 0 : 32ull * 32 * 32, KP_SMALL, 1u << 20};
        const cells C = random_cells(rng, 40, rep % 2 == 1);
        check_case(C, P, &st);
        cases++;
    }
    /* both ways of filling slots were exercised, and every way a task's
     * child goes */
    assert_true(st.halted_in_place > 1000);
    assert_true(st.gone_on[0] > 20);
    assert_true(st.gone_on[1] > 1000);
    assert_true(st.small_nodes > 100);
    assert_true(st.slot_nodes > 100);
    assert_true(st.task_nodes > 1000);
    assert_true(st.keyed_forests > 20);
    for (uint32_t r = 1; r < 5000; r++) {
        const int b = kp_root_bits(r);
        assert_true((uint64_t)(r - 1) < (1ull << b) && (b == 0 || (uint64_t)(r - 1) >= (1ull << (b - 1))));
    }
    printf("# %d cases, %llu nodes chosen from registers, %llu from slots, %llu by tasks (%llu halting children "
           "recorded by their parent's worker; chains went on %llu times in blocks, %llu in warps)\n",
           cases, (unsigned long long)st.small_nodes, (unsigned long long)st.slot_nodes,
           (unsigned long long)st.task_nodes, (unsigned long long)st.halted_in_place,
           (unsigned long long)st.gone_on[0], (unsigned long long)st.gone_on[1]);
}

static void test_chunks_tile_the_items(void **state)
{
    (void)state;
    std::mt19937_64 rng(7);
    for (int rep = 0; rep < 2000; rep++) {
        const uint32_t items = rep < 20 ? (uint32_t)rep : (uint32_t)(rng() % 100000u);
        const uint32_t parts = 1u + (uint32_t)(rng() % 1100u);
        uint32_t next = 0;
        for (uint32_t b = 0; b < parts; b++) {
            uint32_t lo, hi;
            kp_chunk(items, b, parts, &lo, &hi);
            assert_true(lo <= hi);
            if (lo < hi) assert_int_equal(lo, next);
            if (lo < hi) next = hi;
        }
        assert_int_equal(next, items);
    }
}

/* kp_bounds_of's boundaries give ess_kd_slot's slot for every cell of a
 * node's rasters and past them, at every bin count the small path takes,
 * with and without a middle cut, on small and huge boxes. */
static void test_slot_bounds_match_the_rule(void **state)
{
    (void)state;
    std::mt19937_64 rng(11);
    uint64_t checked = 0, cut = 0;
    for (int rep = 0; rep < 20000; rep++) {
        const int32_t span = rep % 4 == 0 ? (1 << 21) : rep % 4 == 1 ? 4096 : 80;
        int32_t lo[3], hi[3];
        for (int a = 0; a < 3; a++) {
            lo[a] = (int32_t)(rng() % (uint64_t)span);
            hi[a] = lo[a] + 1 + (int32_t)(rng() % (uint64_t)span);
        }
        const int bins = 1 + (int)(rng() % (KP_SMALL_SLOTS - 1));
        const uint64_t m = rng() % 3 == 0 ? 0 : 1 + rng() % 64;
        const ess_kd_plan plan = ess_kd_plan_of(lo, hi, bins, m * m * m);
        cut += plan.cut_axis >= 0;
        const kp_bounds bd = kp_bounds_of(&plan);
        for (int a = 0; a < 3; a++) {
            const ess_kd_raster r = plan.r[a];
            /* every cell of a small raster, else its ends and random ones */
            const int32_t first = r.k0 - 3, last = r.k0 + r.n + 3;
            for (int32_t k = 0; k < 64 || (last - first < 4096 && first + k <= last); k++) {
                const int32_t c = last - first < 4096 ? first + k
                                  : k < 8             ? first + k
                                  : k < 16            ? last - (k - 8)
                                                      : first + (int32_t)(rng() % (uint64_t)(last - first + 1));
                if (c > last) break;
                assert_int_equal(kp_slot(bd, a, c), ess_kd_slot(&plan, a, c));
                checked++;
            }
        }
    }
    assert_true(cut > 1000);
    printf("slot bounds: %llu cells checked, %llu plans with a cut\n", (unsigned long long)checked,
           (unsigned long long)cut);
}

/* kd_cell_of and kd_cell_axis give back the cell of its Morton code on both
 * sides of the 32-bit path's limit (codes below 2^30). */
static void test_cell_decode_both_widths(void **state)
{
    (void)state;
    std::mt19937_64 rng(13);
    uint64_t narrow = 0;
    for (int rep = 0; rep < 200000; rep++) {
        int32_t want[3];
        const uint32_t most = rep % 2 ? (1u << 10) : (1u << 21);
        for (int a = 0; a < 3; a++) want[a] = (int32_t)(rng() % most);
        if (rep < 8)
            for (int a = 0; a < 3; a++) want[a] = (rep >> a & 1) ? 1023 + (rep >> 2) : 0;   /* around 2^30 */
        const uint64_t key = kd_morton(want[0], want[1], want[2]);
        narrow += (key >> 30) == 0;
        int32_t got[3];
        kd_cell_of(key, got);
        for (int a = 0; a < 3; a++) {
            assert_int_equal(got[a], want[a]);
            assert_int_equal(kd_cell_axis(key, a), want[a]);
        }
    }
    assert_true(narrow > 90000 && narrow < 110000);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_level_loop_matches_recursion),
        cmocka_unit_test(test_chunks_tile_the_items),
        cmocka_unit_test(test_slot_bounds_match_the_rule),
        cmocka_unit_test(test_cell_decode_both_widths),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
