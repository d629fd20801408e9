/* Hierarchy traversal on the GPU (k-d trees, LBVH, the tree of hybrid
 * grids): src/backend_omp/render.c's trace_tree, step for step, so that both
 * backends take the same samples from the same tree.
 *
 * The same visiting order: children tested by the slab test (a hit needs
 * exit >= t_enter), the nearer by entry distance first (ties to child 0),
 * leaves' intervals widened by eps = 1e-4 * dt, and a cursor that never lets
 * the lattice index go backwards, so a sample on a face shared by two leaves
 * is taken once even where the two slab tests round differently. The
 * OpenMP loop pushes the far child, then the near one, and pops the near
 * one at once; here the near child is simply the next node and only the far
 * one is pushed, which visits the same nodes in the same order. The stack
 * then holds at most one far sibling per level above the current node, so
 * STACK >= height - 1 never overflows (use_accel picks 64 or 256 from the
 * tree's height; ess_hierarchy_check caps it at 250).
 *
 * A leaf reached as the near child reuses the interval of its slab test: the
 * OpenMP backend recomputes it from the same box and ray, which gives the
 * same floats. The reciprocal direction is computed once per ray with the
 * correctly rounded division that ess_ray_box performs per test.
 *
 * Two walks of that one traversal: each lane on its own
 * (ess_cuda_trace_tree, ess_cuda_tree_lane) or the 32 rays of a warp
 * together (ess_cuda_trace_tree_warp), which gives every ray the same
 * leaves in the same order; render.cu picks one per structure. */
#ifndef ESSBENCH_CUDA_TREE_CUH
#define ESSBENCH_CUDA_TREE_CUH

#include "essbench/hierarchy.h"
#include "essbench/camera.h"

/* ess_ray_box with the reciprocals inv[a] = 1/d[a] precomputed (used only
 * where d[a] != 0); the same operations in the same order. */
__device__ __forceinline__ bool ess_cuda_ray_box(const ess_ray &r, const float inv[3], const float lo[3],
                                                 const float hi[3], float &t0, float &t1)
{
    float tn = -3.0e38f, tf = 3.0e38f;
#pragma unroll
    for (int a = 0; a < 3; a++) {
        if (r.d[a] == 0.0f) {
            if (r.o[a] < lo[a] || r.o[a] > hi[a]) return false;
            continue;
        }
        float ta = __fmul_rn(__fsub_rn(lo[a], r.o[a]), inv[a]);
        float tb = __fmul_rn(__fsub_rn(hi[a], r.o[a]), inv[a]);
        if (ta > tb) {
            float s = ta;
            ta = tb;
            tb = s;
        }
        tn = ta > tn ? ta : tn;
        tf = tb < tf ? tb : tf;
    }
    t0 = tn;
    t1 = tf;
    return tf > tn;
}

/* A node as the traversal needs it: two 16-byte loads of the 32-byte
 * ess_node (lo[3], hi[3], first_child, parent). */
struct ess_cuda_node {
    float lo[3], hi[3];
    uint32_t first_child;
};

__device__ __forceinline__ ess_cuda_node ess_cuda_node_load(const ess_node *nodes, uint32_t i)
{
    const int4 *p = reinterpret_cast<const int4 *>(nodes + i);
    const int4 a = __ldg(p), b = __ldg(p + 1);
    ess_cuda_node n;
    n.lo[0] = (float)a.x;
    n.lo[1] = (float)a.y;
    n.lo[2] = (float)a.z;
    n.hi[0] = (float)a.w;
    n.hi[1] = (float)b.x;
    n.hi[2] = (float)b.y;
    n.first_child = (uint32_t)b.z;
    return n;
}

/* What a ray's traversal carries: the reciprocal direction, the leaf
 * widening, the lattice (origin t0, step dt, end k_end) and the cursor. */
struct ess_cuda_tree_ray {
    float inv[3];
    float t0, dt, eps;
    int32_t k_end, cursor;
};

__device__ __forceinline__ ess_cuda_tree_ray ess_cuda_tree_ray_make(const ess_ray &r, bool live, float t0, float t1,
                                                                    float dt)
{
    ess_cuda_tree_ray w;
#pragma unroll
    for (int a = 0; a < 3; a++) w.inv[a] = r.d[a] != 0.0f ? __fdiv_rn(1.0f, r.d[a]) : 0.0f;
    w.t0 = t0;
    w.dt = dt;
    w.eps = __fmul_rn(1e-4f, dt);
    w.k_end = live ? ess_lattice_first(t1, t0, dt) : 0;
    w.cursor = 0;
    return w;
}

/* A leaf with slab interval [ta, tb]: its new samples [k0, k1) (k1 <= k0:
 * none), the cursor moved past them. */
__device__ __forceinline__ void ess_cuda_leaf_samples(ess_cuda_tree_ray &w, float ta, float tb, int32_t &k0,
                                                      int32_t &k1)
{
    k0 = ess_lattice_first(__fsub_rn(ta, w.eps), w.t0, w.dt);
    k1 = ess_lattice_first(__fadd_rn(tb, w.eps), w.t0, w.dt);
    k0 = k0 < w.cursor ? w.cursor : k0;
    k1 = k1 > w.k_end ? w.k_end : k1;
    if (k1 > k0) w.cursor = k1;
}

/* Stack entries: a node id (the count is checked below 2^31 by use_accel)
 * and, in the top bit, whether this lane's ray hits the node. */
#define ESS_CUDA_HIT 0x80000000u

/* The per-lane loop from a given state: the current node (its first child
 * fc, 0 for a leaf; `hit`: this ray hits it, and for a leaf [ta, tb] is its
 * slab interval) and the stack below it. Calls leaf(ta, tb, eps, k0, k1)
 * for every leaf with new samples; leaf returns 1 when the ray terminated,
 * which ends the traversal. */
template <class LEAF>
__device__ __forceinline__ void ess_cuda_tree_lane(const ess_node *nodes, const ess_ray &r, ess_cuda_tree_ray &w,
                                                   uint32_t *stack, int sp, int cap, uint32_t fc, bool hit, float ta,
                                                   float tb, LEAF &leaf)
{
    for (;;) {
        if (hit && fc == 0) {
            int32_t k0, k1;
            ess_cuda_leaf_samples(w, ta, tb, k0, k1);
            if (k1 > k0 && leaf(ta, tb, w.eps, k0, k1)) return;
        } else if (hit) {
            const ess_cuda_node c0 = ess_cuda_node_load(nodes, fc), c1 = ess_cuda_node_load(nodes, fc + 1u);
            float e0, x0, e1, x1;
            const bool h0 = ess_cuda_ray_box(r, w.inv, c0.lo, c0.hi, e0, x0) && x0 >= w.t0;
            const bool h1 = ess_cuda_ray_box(r, w.inv, c1.lo, c1.hi, e1, x1) && x1 >= w.t0;
            if (h0 || h1) {
                /* near: the only one hit, or the one entered first (child 0
                 * on a tie); the far one waits on the stack */
                const bool one = h0 && h1 ? e1 < e0 : h1;
                if (h0 && h1 && sp < cap) stack[sp++] = (fc + (one ? 0u : 1u)) | ESS_CUDA_HIT;
                ta = one ? e1 : e0;
                tb = one ? x1 : x0;
                fc = one ? c1.first_child : c0.first_child;
                continue;
            }
        }
        /* next: the most recent far child this ray hits; a leaf gets its
         * interval */
        for (;;) {
            if (sp == 0) return;
            const uint32_t e = stack[--sp];
            if (!(e & ESS_CUDA_HIT)) continue;
            const ess_cuda_node n = ess_cuda_node_load(nodes, e & ~ESS_CUDA_HIT);
            fc = n.first_child;
            hit = true;
            if (fc != 0 || ess_cuda_ray_box(r, w.inv, n.lo, n.hi, ta, tb)) break;
        }
    }
}

/* Traverses the tree (NULL: empty, nothing visible) along the ray inside
 * [t0, t1] (the volume box; t0 is the lattice origin), one lane on its
 * own, and calls leaf(ta, tb, eps, k0, k1) for every leaf with new samples
 * k in [k0, k1) (ta, tb: the leaf's slab interval). */
template <int STACK, class LEAF>
__device__ __forceinline__ void ess_cuda_trace_tree(const ess_node *nodes, const ess_ray &r, float t0, float t1,
                                                    float dt, LEAF &leaf)
{
    if (!nodes) return;
    ess_cuda_tree_ray w = ess_cuda_tree_ray_make(r, true, t0, t1, dt);
    uint32_t stack[STACK];
    const ess_cuda_node root = ess_cuda_node_load(nodes, 0);
    float ta, tb;
    if (!ess_cuda_ray_box(r, w.inv, root.lo, root.hi, ta, tb)) return;
    ess_cuda_tree_lane(nodes, r, w, stack, 0, STACK, root.first_child, true, ta, tb, leaf);
}

/* The order in which every ray of direction d that meets both boxes enters
 * them: 0 when c0 first, 1 when c1, -1 when no axis along which d moves
 * separates them. Why it is every ray's: if c0.hi[a] <= c1.lo[a] and
 * d[a] > 0, a ray hitting c0 leaves it (x0) no later than the plane
 * c0.hi[a], which it crosses no later than it can enter c1 (e1), and it
 * entered c0 before leaving it: e0 < x0 <= e1 in the slab test's rounded
 * arithmetic too (subtraction and the multiplication by 1/d[a] are
 * monotone), so the per-lane rule "c1 first only if e1 < e0" picks c0. */
__device__ __forceinline__ int ess_cuda_plane_order(const ess_cuda_node &c0, const ess_cuda_node &c1, const float d[3])
{
#pragma unroll
    for (int a = 0; a < 3; a++) {
        if (d[a] == 0.0f) continue;
        if (c0.hi[a] <= c1.lo[a]) return d[a] > 0.0f ? 0 : 1;
        if (c1.hi[a] <= c0.lo[a]) return d[a] > 0.0f ? 1 : 0;
    }
    return -1;
}

/* The same traversal for the 32 rays of a warp together (every lane of the
 * warp calls it; live: this lane has a ray that meets the volume). The
 * warp walks the union of its rays' traversals in lockstep: a node's two
 * children are loaded once for all lanes, each lane tests them against its
 * own ray (masked by whether it hits the node), and the warp descends into
 * a child if any lane hits it; at a leaf, the lanes that hit it take their
 * samples side by side. Each lane sees its own traversal's nodes, in its
 * own order, with the same intervals and cursor, so it takes the same
 * samples as ess_cuda_trace_tree: where some lane hits both children, the
 * warp enters them in the order every ray of the (shared, orthographic)
 * direction does (ess_cuda_plane_order), and where no plane decides that
 * order, the lanes go on one by one (ess_cuda_tree_lane) from there.
 *
 * Why: rays of a warp are neighbours, so their traversals mostly coincide;
 * lane by lane, they drift apart by a few nodes and then spend their time
 * waiting for each other, and every lane fetches the nodes itself. */
template <int STACK, class LEAF>
__device__ __forceinline__ void ess_cuda_trace_tree_warp(const ess_node *nodes, const ess_ray &r, bool live,
                                                         float t0, float t1, float dt, LEAF &leaf)
{
    const unsigned all = 0xffffffffu;
    if (!nodes) return;
    ess_cuda_tree_ray w = ess_cuda_tree_ray_make(r, live, t0, t1, dt);
    uint32_t stack[STACK];
    int sp = 0;
    bool alive = live;
    const ess_cuda_node root = ess_cuda_node_load(nodes, 0);
    float ta = 0.0f, tb = 0.0f;
    bool hit = alive && ess_cuda_ray_box(r, w.inv, root.lo, root.hi, ta, tb);
    if (!__any_sync(all, hit)) return;
    uint32_t fc = root.first_child;   /* the same in every lane */
    for (;;) {
        if (fc == 0) {
            if (hit) {
                int32_t k0, k1;
                ess_cuda_leaf_samples(w, ta, tb, k0, k1);
                if (k1 > k0 && leaf(ta, tb, w.eps, k0, k1)) alive = false;
            }
        } else {
            const ess_cuda_node c0 = ess_cuda_node_load(nodes, fc), c1 = ess_cuda_node_load(nodes, fc + 1u);
            float e0 = 0.0f, x0 = 0.0f, e1 = 0.0f, x1 = 0.0f;
            const bool h0 = hit && alive && ess_cuda_ray_box(r, w.inv, c0.lo, c0.hi, e0, x0) && x0 >= t0;
            const bool h1 = hit && alive && ess_cuda_ray_box(r, w.inv, c1.lo, c1.hi, e1, x1) && x1 >= t0;
            const unsigned b0 = __ballot_sync(all, h0), b1 = __ballot_sync(all, h1);
            if (b0 | b1) {
                /* where no lane hits both, any order is each lane's */
                int first = b0 ? 0 : 1;
                if (b0 & b1) {
                    first = ess_cuda_plane_order(c0, c1, r.d);
                    if (first < 0) {
                        /* (a lane whose ray ended or never began takes nothing) */
                        ess_cuda_tree_lane(nodes, r, w, stack, alive ? sp : 0, STACK, fc, hit && alive, ta, tb, leaf);
                        return;
                    }
                }
                if (b0 && b1 && sp < STACK) {
                    const bool far_hit = first ? h0 : h1;
                    stack[sp++] = (fc + (first ? 0u : 1u)) | (far_hit ? ESS_CUDA_HIT : 0u);
                }
                hit = first ? h1 : h0;
                ta = first ? e1 : e0;
                tb = first ? x1 : x0;
                fc = first ? c1.first_child : c0.first_child;
                continue;
            }
        }
        /* next: the most recent far child that some lane hits (none once
         * every lane's ray has terminated: the rest of the stack is only
         * entries that nobody takes) */
        bool found = false;
        if (!__any_sync(all, alive)) return;
        while (sp > 0) {
            const uint32_t e = stack[--sp];
            const ess_cuda_node n = ess_cuda_node_load(nodes, e & ~ESS_CUDA_HIT);
            fc = n.first_child;
            hit = alive && (e & ESS_CUDA_HIT) != 0;
            if (fc == 0) hit = hit && ess_cuda_ray_box(r, w.inv, n.lo, n.hi, ta, tb);
            if (__any_sync(all, hit)) {
                found = true;
                break;
            }
        }
        if (!found) return;
    }
}

#endif
