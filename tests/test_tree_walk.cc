/* The CUDA renderer's tree walks (src/backend_cuda/tree.cuh) run on the
 * host, where CI has no GPU: the warp walk, in which the 32 rays of a warp
 * walk the union of their traversals together, must give every ray exactly
 * the leaf intervals [k0, k1), in the same order, that the lane walk (one
 * ray alone) gives it. The GPU tests check the same on a device
 * (tests/test_cuda_tree.c); this one checks the code itself on many more
 * trees and rays, including the hand-over to the lanes where no plane
 * orders two children (rays lying in their shared face).
 *
 * tree.cuh is compiled as C++ with stand-ins for the device intrinsics it
 * uses: the _rn float operations as plain IEEE operations (x86-64 SSE, no
 * contraction: -ffp-contract=off), __ldg as a load, and the warp votes
 * __ballot_sync/__any_sync over 32 threads that meet at a barrier. The
 * trees are random k-d trees (children in the two halves of a split plane,
 * boxes shrunk at random, now and then a parent smaller than its children)
 * over random volumes; the rays are orthographic
 * bundles of 8x4 neighbours, oblique and axis-parallel, some on integer
 * planes, some terminating early (a leaf's march reports the end of the
 * ray, as at early ray termination).
 *
 * The hybrid's span walk (src/backend_cuda/render.cuh, compiled the same
 * way with a sampler that logs its positions) must sample exactly the
 * positions, in the same order, and composite the same colour as the lane
 * walk that runs walk_cells in each leaf, over random grids of visible
 * cells, as render.cu's two hybrid paths do. */
#include <algorithm>
#include <barrier>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <random>
#include <thread>
#include <vector>

extern "C" {
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>

#include <cmocka.h>
}

#include "essbench/camera.h"
#include "essbench/hierarchy.h"

/* ---- stand-ins for what tree.cuh takes from CUDA ------------------------- */

#define __device__
#define __forceinline__ inline
struct int4 {
    int x, y, z, w;
};
static inline int4 __ldg(const int4 *p) { return *p; }
static inline float __fadd_rn(float a, float b) { return a + b; }
static inline float __fsub_rn(float a, float b) { return a - b; }
static inline float __fmul_rn(float a, float b) { return a * b; }
static inline float __fdiv_rn(float a, float b) { return a / b; }

/* One emulated warp: 32 threads, a barrier for the votes. */
struct warp_votes {
    std::barrier<> meet{32};
    unsigned bit[32];
};
static thread_local warp_votes *this_warp;
static thread_local int this_lane;

static unsigned __ballot_sync(unsigned, bool v)
{
    this_warp->bit[this_lane] = v ? 1u : 0u;
    this_warp->meet.arrive_and_wait();
    unsigned b = 0;
    for (int l = 0; l < 32; l++) b |= this_warp->bit[l] << l;
    this_warp->meet.arrive_and_wait();
    return b;
}
static bool __any_sync(unsigned mask, bool v) { return __ballot_sync(mask, v) != 0; }

#include "../src/backend_cuda/tree.cuh"

/* ---- stand-ins for what render.cuh's walks take from CUDA and sample.cuh --- */

#include <climits>
#include "essbench/classify.h"
#define ESSBENCH_CUDA_SAMPLE_CUH   /* not the samplers: the test brings its own */
struct float3 {
    float x, y, z;
};
struct float4 {
    float x, y, z, w;
};
static inline unsigned char __ldg(const unsigned char *p) { return *p; }
static inline float __int_as_float(int i)
{
    float f;
    std::memcpy(&f, &i, sizeof f);
    return f;
}
struct ess_tf_sample {
    float alpha;
};
#include "../src/backend_cuda/render.cuh"

/* ---- random trees and rays -------------------------------------------------- */

/* A random k-d tree over [0, dims): each node's children lie in the two
 * halves of a random plane, their boxes shrunk at random (so they may
 * touch the plane or not); leaves below `leaf` voxels or at depth 14.
 * Built top-down into a pool, numbered by ess_hierarchy_layout. */
struct pool {
    std::vector<ess_build_node> n;
};
static const ess_build_node *pool_at(const void *p, uint32_t id) { return &((const pool *)p)->n[id]; }

static void split(pool &p, uint32_t id, int depth, std::mt19937 &rng, int64_t leaf)
{
    ess_build_node b = p.n[id];
    int64_t vol = 1;
    int axis = 0;
    for (int a = 0; a < 3; a++) {
        vol *= b.hi[a] - b.lo[a];
        if (b.hi[a] - b.lo[a] > b.hi[axis] - b.lo[axis]) axis = a;
    }
    if (depth >= 14 || vol <= leaf || b.hi[axis] - b.lo[axis] < 2) return;
    if (rng() % 3 == 0) axis = (int)(rng() % 3); /* not always the longest */
    if (b.hi[axis] - b.lo[axis] < 2) return;
    const int32_t plane = b.lo[axis] + 1 + (int32_t)(rng() % (uint32_t)(b.hi[axis] - b.lo[axis] - 1));
    ess_build_node c[2] = {b, b};
    c[0].hi[axis] = plane;
    c[1].lo[axis] = plane;
    for (int k = 0; k < 2; k++) {
        c[k].child = 0;
        for (int a = 0; a < 3; a++) {
            /* shrink each face by 0..2 voxels half of the time, keeping the box non-empty */
            if (rng() % 2 && c[k].hi[a] - c[k].lo[a] > 2) c[k].lo[a] += (int32_t)(rng() % 2);
            if (rng() % 2 && c[k].hi[a] - c[k].lo[a] > 2) c[k].hi[a] -= (int32_t)(rng() % 2);
        }
    }
    const uint32_t first = (uint32_t)p.n.size();
    p.n.push_back(c[0]);
    p.n.push_back(c[1]);
    p.n[id].child = first;
    /* The format does not ask children to lie inside their parent: now and
     * then shrink the parent, so that a ray may miss a node and hit its
     * child (the lane walk never looks at that child; the warp walk must
     * not give it to that ray either). */
    if (rng() % 4 == 0) {
        const int a = (int)(rng() % 3);
        if (p.n[id].hi[a] - p.n[id].lo[a] > 2) {
            if (rng() % 2) p.n[id].lo[a]++;
            else p.n[id].hi[a]--;
        }
    }
    split(p, first, depth + 1, rng, leaf);
    split(p, first + 1, depth + 1, rng, leaf);
}

static ess_hierarchy random_tree(const int32_t dims[3], std::mt19937 &rng, int64_t leaf)
{
    pool p;
    ess_build_node root;
    for (int a = 0; a < 3; a++) {
        root.lo[a] = (int32_t)(rng() % 3);
        root.hi[a] = dims[a] - (int32_t)(rng() % 3);
    }
    root.child = 0;
    p.n.push_back(root);
    split(p, 0, 1, rng, leaf);
    ess_hierarchy h = {NULL, 0};
    ess_error err;
    assert_int_equal(ess_hierarchy_layout(&p, pool_at, (uint32_t)p.n.size(), "test", &h, &err), ESS_OK);
    assert_int_equal(ess_hierarchy_check(&h, dims, &err), ESS_OK);
    return h;
}

/* What a walk gave a ray: its leaves' intervals, in order. */
struct intervals {
    std::vector<int32_t> k;
    bool operator==(const intervals &o) const { return k == o.k; }
};

/* stop: the leaf after which the ray terminates (its leaf callback
 * returns 1, as at early ray termination); 0: never. */
template <int STACK>
static intervals lane_walk(const ess_hierarchy &h, const ess_ray &r, float dims_f[3], float dt, size_t stop)
{
    intervals out;
    const float lo[3] = {0.0f, 0.0f, 0.0f};
    float t0, t1;
    if (!ess_ray_box(&r, lo, dims_f, &t0, &t1)) return out;
    auto leaf = [&](float, float, float, int32_t k0, int32_t k1) -> int {
        out.k.push_back(k0);
        out.k.push_back(k1);
        return out.k.size() / 2 == stop;
    };
    ess_cuda_trace_tree<STACK>(h.count ? h.nodes : NULL, r, t0, t1, dt, leaf);
    return out;
}

/* The warp walk of 32 rays on 32 threads. */
template <int STACK>
static void warp_walk(const ess_hierarchy &h, const ess_ray *rays, const bool *in_image, float dims_f[3], float dt,
                      const size_t *stop, intervals *out)
{
    warp_votes w;
    std::vector<std::thread> lanes;
    for (int l = 0; l < 32; l++)
        lanes.emplace_back([&, l] {
            this_warp = &w;
            this_lane = l;
            const float lo[3] = {0.0f, 0.0f, 0.0f};
            float t0 = 0.0f, t1 = 0.0f;
            const bool live = in_image[l] && ess_ray_box(&rays[l], lo, dims_f, &t0, &t1);
            auto leaf = [&](float, float, float, int32_t k0, int32_t k1) -> int {
                out[l].k.push_back(k0);
                out[l].k.push_back(k1);
                return out[l].k.size() / 2 == stop[l];
            };
            ess_cuda_trace_tree_warp<STACK>(h.count ? h.nodes : NULL, rays[l], live, t0, t1, dt, leaf);
        });
    for (auto &t : lanes) t.join();
}

/* A bundle of 8x4 parallel rays: origins on a grid of spacing s from o
 * along u and v, direction d. */
static void bundle(const float o[3], const float u[3], const float v[3], const float d[3], float s, ess_ray *r)
{
    for (int l = 0; l < 32; l++)
        for (int a = 0; a < 3; a++) {
            r[l].o[a] = o[a] + s * (float)(l & 7) * u[a] + s * (float)(l >> 3) * v[a];
            r[l].d[a] = d[a];
        }
}

/* ---- the test ------------------------------------------------------------- */

static void test_warp_walk_takes_the_lane_walks_samples(void **state)
{
    (void)state;
    std::mt19937 rng(4242);
    long rays = 0, with_samples = 0;
    for (int t = 0; t < 24; t++) {
        const int32_t dims[3] = {8 + (int32_t)(rng() % 40), 8 + (int32_t)(rng() % 40), 8 + (int32_t)(rng() % 40)};
        float dims_f[3] = {(float)dims[0], (float)dims[1], (float)dims[2]};
        ess_hierarchy h = random_tree(dims, rng, 8 + (int64_t)(rng() % 200));
        for (int b = 0; b < 40; b++) {
            ess_ray r[32];
            float o[3], u[3], v[3], d[3];
            float s = 0.25f + 0.75f * (float)(rng() % 4);
            std::uniform_real_distribution<float> unit(-1.0f, 1.0f);
            if (b % 4 == 0) {
                /* along an axis, origins on integer planes: rays lie in
                 * children's shared faces, where the lanes must take over */
                const int a = (int)(rng() % 3), a1 = (a + 1) % 3, a2 = (a + 2) % 3;
                for (int k = 0; k < 3; k++) o[k] = u[k] = v[k] = d[k] = 0.0f;
                d[a] = rng() % 2 ? 1.0f : -1.0f;
                o[a] = d[a] > 0 ? -1.0f : dims_f[a] + 1.0f;
                o[a1] = (float)(rng() % (uint32_t)dims[a1]);
                o[a2] = (float)(rng() % (uint32_t)dims[a2]);
                u[a1] = 1.0f;
                v[a2] = 1.0f;
                s = 1.0f;
            } else {
                for (int k = 0; k < 3; k++) d[k] = unit(rng);
                if (b % 4 == 1) d[rng() % 3] = 0.0f; /* parallel to one axis' planes */
                const float len = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
                if (len < 1e-3f) d[0] = 1.0f;
                /* u, v: any two directions across d; the origin well outside */
                u[0] = -d[1], u[1] = d[0], u[2] = 0.0f;
                if (std::fabs(u[0]) + std::fabs(u[1]) < 1e-3f) u[0] = 1.0f, u[1] = 0.0f;
                v[0] = d[1] * u[2] - d[2] * u[1], v[1] = d[2] * u[0] - d[0] * u[2], v[2] = d[0] * u[1] - d[1] * u[0];
                for (int k = 0; k < 3; k++) o[k] = dims_f[k] * (0.5f + 0.4f * unit(rng)) - 100.0f * d[k];
            }
            bundle(o, u, v, d, s, r);
            bool in_image[32];
            for (int l = 0; l < 32; l++) in_image[l] = (rng() % 16) != 0; /* a few lanes outside the image */
            const float dt = (rng() % 2) ? 0.5f : 0.7f;
            /* in every other bundle, rays terminate after 1..4 leaves */
            size_t stop[32];
            for (int l = 0; l < 32; l++) stop[l] = b % 2 ? 0 : 1 + rng() % 4;
            intervals warp[32];
            warp_walk<64>(h, r, in_image, dims_f, dt, stop, warp);
            for (int l = 0; l < 32; l++) {
                intervals lane = in_image[l] ? lane_walk<64>(h, r[l], dims_f, dt, stop[l]) : intervals{};
                if (!(lane == warp[l])) {
                    print_message("tree %d bundle %d lane %d: lane walk %zu intervals, warp walk %zu\n", t, b, l,
                                  lane.k.size() / 2, warp[l].k.size() / 2);
                    fail();
                }
                rays++;
                with_samples += !lane.k.empty();
            }
        }
        ess_hierarchy_free(&h);
    }
    /* the rays must have met the trees often enough to mean something */
    assert_true(with_samples > rays / 4);
}

/* ---- the hybrid's span walk (render.cuh) ------------------------------------ */

/* A sampler that logs the lattice positions it is asked for (all of them,
 * or with `only_opaque` those whose value the TF makes opaque), and a TF
 * whose opacity makes some rays terminate inside their leaves. With
 * `respect` set it returns 0 (transparent) wherever a real volume must be
 * empty for the tree and the grid to be right: outside every leaf box, and
 * within a voxel of a cell that is not visible (a cell's flag covers its
 * one-voxel halo). */
struct respect_view {
    const std::vector<ess_node> *leaves;
    const ess_cuda_grid_view *g;
};
struct logging_sampler {
    std::vector<float> *log;
    const respect_view *respect;
    float only_opaque;   /* log values above it; -inf: every position */
    bool empty_at(float x, float y, float z) const
    {
        const float p[3] = {x, y, z};
        bool in_leaf = false;
        for (const ess_node &n : *respect->leaves) {
            bool in = true;
            for (int a = 0; a < 3; a++) in = in && p[a] >= (float)n.lo[a] && p[a] <= (float)n.hi[a];
            if (in) {
                in_leaf = true;
                break;
            }
        }
        if (!in_leaf) return true;
        const ess_cuda_grid_view &g = *respect->g;
        int lo[3], hi[3];
        for (int a = 0; a < 3; a++) {
            lo[a] = std::max(0, (int)std::floor((p[a] - 1.0f) / g.cell));
            hi[a] = std::min(g.cells[a] - 1, (int)std::floor((p[a] + 1.0f) / g.cell));
        }
        for (int z2 = lo[2]; z2 <= hi[2]; z2++)
            for (int y2 = lo[1]; y2 <= hi[1]; y2++)
                for (int x2 = lo[0]; x2 <= hi[0]; x2++)
                    if (!g.visible[((size_t)z2 * g.cells[1] + y2) * g.cells[0] + x2]) return true;
        return false;
    }
    float operator()(float x, float y, float z) const
    {
        const float v = respect && empty_at(x, y, z) ? 0.0f : x + y + z;
        if (v > only_opaque) {
            log->push_back(x);
            log->push_back(y);
            log->push_back(z);
        }
        return v;
    }
};
struct opacity_tf {
    float alpha_of;
    ess_tf_sample alpha(float v) const { return ess_tf_sample{v > alpha_of ? 0.2f : 0.0f}; }
    float3 rgb(const ess_tf_sample &) const { return float3{1.0f, 0.5f, 0.25f}; }
};

/* What one walk of a ray gave. */
struct walk_result {
    std::vector<float> log;
    ess_cuda_acc acc = {0, 0, 0, 0};
    uint32_t n = 0;
    int spans = 0;
    bool same(const walk_result &o, bool counts) const
    {
        return log == o.log && std::memcmp(&acc, &o.acc, sizeof acc) == 0 && (!counts || n == o.n);
    }
};

/* render.cu's hybrid, lane walk: a leaf's walk waiting for the next leaf,
 * which may join it (ess_cuda_leaf_walk and _flush, as render.cu's leaf and
 * flush lambdas call them). */
static walk_result lane_walk(const ess_hierarchy &h, const ess_ray &r, float t0, float t1, const ess_cuda_march &m,
                             const ess_cuda_grid_view &g, const opacity_tf &tf, const respect_view *respect,
                             float only_opaque)
{
    walk_result w;
    const logging_sampler smp{&w.log, respect, only_opaque};
    ess_cuda_span pend = {0.0f, 0.0f, -1, 0};
    auto leaf = [&](float ta, float tb, float eps, int32_t k0, int32_t k1) -> int {
        const int32_t before = pend.k_lo;
        const int ended =
            ess_cuda_leaf_walk(smp, tf, m, g, r, t0, pend, ess_cuda_leaf_span(ta, tb, eps, t0, t1, k0, k1), w.acc, w.n);
        w.spans += pend.k_lo != before;   /* not joined: a walk of its own */
        return ended;
    };
    ess_cuda_trace_tree<64>(h.nodes, r, t0, t1, m.dt, leaf);
    ess_cuda_leaf_flush(smp, tf, m, g, r, t0, pend, w.acc, w.n);
    return w;
}

/* render.cu's hybrid, span walk: the leaves collected (ess_cuda_span_add,
 * joined as above), then walk_spans. */
static walk_result span_walk(const ess_hierarchy &h, const ess_ray &r, float t0, float t1, const ess_cuda_march &m,
                             const ess_cuda_grid_view &g, const opacity_tf &tf)
{
    walk_result w;
    const logging_sampler smp{&w.log, nullptr, -INFINITY};
    ess_cuda_span spans[ESS_CUDA_SPANS + 1];
    int count = 0;
    auto collect = [&](float ta, float tb, float eps, int32_t k0, int32_t k1) -> int {
        ess_cuda_span_add(spans, count, ess_cuda_leaf_span(ta, tb, eps, t0, t1, k0, k1), g.join_gap);
        return 0;
    };
    ess_cuda_trace_tree<64>(h.nodes, r, t0, t1, m.dt, collect);
    spans[count].k_lo = -1;
    if (count) ess_cuda_walk_spans(smp, tf, m, g, r, t0, spans, w.acc, w.n);
    w.spans = count;
    return w;
}

/* render.cu's hybrid, both ways (the lane walk with walk_cells per leaf,
 * and the span walk), with consecutive leaves joined as in production
 * (ess_hybrid_join_gap): the same positions sampled, in the same order, and
 * the same colour. And joining changes no image: on a volume that is empty
 * wherever the tree and grid say (respect_view), the joined walk composites
 * exactly the samples, in the same order, of the walk that never joins. */
static void test_span_walk_takes_the_lane_walks_samples(void **state)
{
    (void)state;
    std::mt19937 rng(5151);
    long rays = 0, multi = 0, sampled = 0, joined = 0, joined_over_gap = 0, opaque = 0;
    for (int t = 0; t < 24; t++) {
        const int32_t dims[3] = {8 + (int32_t)(rng() % 40), 8 + (int32_t)(rng() % 40), 8 + (int32_t)(rng() % 40)};
        float dims_f[3] = {(float)dims[0], (float)dims[1], (float)dims[2]};
        /* small trees: the span walk takes at most ESS_CUDA_SPANS leaves */
        ess_hierarchy h = random_tree(dims, rng, 2000 + (int64_t)(rng() % 6000));
        if (h.count > 2 * ESS_CUDA_SPANS - 1) {
            ess_hierarchy_free(&h);
            continue;
        }
        /* the part of each leaf that a traversal reaches: inside all of
         * its ancestors too (random_tree's parents are now and then
         * smaller than their children) */
        std::vector<ess_node> leaves;
        for (uint32_t i = 0; i < h.count; i++) {
            if (h.nodes[i].first_child) continue;
            ess_node b = h.nodes[i];
            for (uint32_t p = b.parent; p != UINT32_MAX; p = h.nodes[p].parent)
                for (int a = 0; a < 3; a++) {
                    b.lo[a] = std::max(b.lo[a], h.nodes[p].lo[a]);
                    b.hi[a] = std::min(b.hi[a], h.nodes[p].hi[a]);
                }
            leaves.push_back(b);
        }
        const int cell = 2 + (int)(rng() % 7);
        ess_cuda_grid_view g;
        g.cell = (float)cell;
        std::vector<unsigned char> vis;
        size_t all = 1;
        for (int a = 0; a < 3; a++) {
            g.cells[a] = (dims[a] + cell - 1) / cell;
            all *= (size_t)g.cells[a];
        }
        for (size_t i = 0; i < all; i++) vis.push_back(rng() % 5 != 0);
        g.visible = vis.data();
        const respect_view respect{&leaves, &g};
        for (int b = 0; b < 400; b++) {
            std::uniform_real_distribution<float> unit(-1.0f, 1.0f);
            ess_ray r;
            for (int k = 0; k < 3; k++) r.d[k] = unit(rng);
            if (b % 4 == 1) r.d[rng() % 3] = 0.0f;
            if (std::fabs(r.d[0]) + std::fabs(r.d[1]) + std::fabs(r.d[2]) < 1e-3f) r.d[0] = 1.0f;
            for (int k = 0; k < 3; k++) r.o[k] = dims_f[k] * (0.5f + 0.4f * unit(rng)) - 100.0f * r.d[k];
            const float lo[3] = {0.0f, 0.0f, 0.0f};
            float t0, t1;
            if (!ess_ray_box(&r, lo, dims_f, &t0, &t1)) continue;
            ess_cuda_march m;
            std::memset(&m, 0, sizeof m);
            m.dt = (rng() % 2) ? 0.5f : 0.7f;
            m.ert = b % 2 ? 2.0f : 0.9f;   /* every other ray may terminate early */
            const opacity_tf tf{b % 3 == 0 ? 1e30f : 0.5f * (dims_f[0] + dims_f[1] + dims_f[2])};
            g.join_gap = ess_hybrid_join_gap((uint32_t)cell, m.dt);
            const walk_result lw = lane_walk(h, r, t0, t1, m, g, tf, nullptr, -INFINITY);
            const walk_result sw = span_walk(h, r, t0, t1, m, g, tf);
            rays++;
            multi += sw.spans > 1;
            sampled += !lw.log.empty();
            if (!lw.same(sw, true)) {
                print_message("tree %d ray %d: %u samples by the lane walk, %u by the span walk (%d spans)\n", t, b,
                              lw.n, sw.n, sw.spans);
                fail();
            }
            /* joining against never joining (gap -1), on a volume the tree
             * and grid are right about: the same opaque samples */
            const float thr = tf.alpha_of;
            const walk_result j = lane_walk(h, r, t0, t1, m, g, tf, &respect, thr);
            ess_cuda_grid_view never = g;
            never.join_gap = -1;
            const walk_result s = lane_walk(h, r, t0, t1, m, never, tf, &respect, thr);
            if (!j.same(s, false)) {
                print_message("tree %d ray %d: joined %zu opaque samples in %d walks, unjoined %zu in %d\n", t, b,
                              j.log.size() / 3, j.spans, s.log.size() / 3, s.spans);
                fail();
            }
            joined += j.spans < s.spans;
            joined_over_gap += j.spans < s.spans && j.n > s.n;
            opaque += !j.log.empty();
        }
        ess_hierarchy_free(&h);
    }
    /* rays that met several leaves, rays that took samples, joins that
     * walked through a gap between leaves, and opaque samples to compare */
    assert_true(multi > rays / 10);
    assert_true(sampled > rays / 4);
    assert_true(joined_over_gap > rays / 50);
    assert_true(opaque > rays / 10);
    printf("# %ld rays, %ld through more than one walk, %ld with samples; %ld joined leaves (%ld over a gap), %ld "
           "with opaque samples\n",
           rays, multi, sampled, joined, joined_over_gap, opaque);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_warp_walk_takes_the_lane_walks_samples),
        cmocka_unit_test(test_span_walk_takes_the_lane_walks_samples),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
