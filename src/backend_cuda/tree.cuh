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
 * correctly rounded division that ess_ray_box performs per test. */
#ifndef ESSBENCH_CUDA_TREE_CUH
#define ESSBENCH_CUDA_TREE_CUH

#include "essbench/hierarchy.h"
#include "render.cuh"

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

/* Traverses the tree (NULL: empty, nothing visible) along the ray inside
 * [t0, t1] (the volume box; t0 is the lattice origin) and calls
 * leaf(ta, tb, eps, k0, k1) for every leaf with new samples k in [k0, k1)
 * (ta, tb: the leaf's slab interval); leaf returns 1 when the ray
 * terminated, which ends the traversal. */
template <int STACK, class LEAF>
__device__ __forceinline__ void ess_cuda_trace_tree(const ess_node *nodes, const ess_ray &r, float t0, float t1,
                                                    float dt, LEAF &leaf)
{
    if (!nodes) return;
    float inv[3];
#pragma unroll
    for (int a = 0; a < 3; a++) inv[a] = r.d[a] != 0.0f ? __fdiv_rn(1.0f, r.d[a]) : 0.0f;
    const float eps = __fmul_rn(1e-4f, dt);
    const int32_t k_end = ess_lattice_first(t1, t0, dt);
    int32_t cursor = 0;
    uint32_t stack[STACK];
    int sp = 0;

    /* The current node: its first child (0: a leaf) and, for a leaf, its
     * slab interval. */
    ess_cuda_node root = ess_cuda_node_load(nodes, 0);
    float ta, tb;
    if (!ess_cuda_ray_box(r, inv, root.lo, root.hi, ta, tb)) return;
    uint32_t fc = root.first_child;
    for (;;) {
        if (fc == 0) {
            int32_t k0 = ess_lattice_first(__fsub_rn(ta, eps), t0, dt);
            int32_t k1 = ess_lattice_first(__fadd_rn(tb, eps), t0, dt);
            k0 = k0 < cursor ? cursor : k0;
            k1 = k1 > k_end ? k_end : k1;
            if (k1 > k0) {
                cursor = k1;
                if (leaf(ta, tb, eps, k0, k1)) return;
            }
        } else {
            const ess_cuda_node c0 = ess_cuda_node_load(nodes, fc), c1 = ess_cuda_node_load(nodes, fc + 1u);
            float e0, x0, e1, x1;
            const bool h0 = ess_cuda_ray_box(r, inv, c0.lo, c0.hi, e0, x0) && x0 >= t0;
            const bool h1 = ess_cuda_ray_box(r, inv, c1.lo, c1.hi, e1, x1) && x1 >= t0;
            if (h0 || h1) {
                /* near: the only one hit, or the one entered first (child 0
                 * on a tie); the far one waits on the stack */
                const bool one = h0 && h1 ? e1 < e0 : h1;
                if (h0 && h1 && sp < STACK) stack[sp++] = fc + (one ? 0u : 1u);
                ta = one ? e1 : e0;
                tb = one ? x1 : x0;
                fc = one ? c1.first_child : c0.first_child;
                continue;
            }
        }
        /* next: the most recent far child; a leaf gets its interval */
        for (;;) {
            if (sp == 0) return;
            const ess_cuda_node n = ess_cuda_node_load(nodes, stack[--sp]);
            fc = n.first_child;
            if (fc != 0 || ess_cuda_ray_box(r, inv, n.lo, n.hi, ta, tb)) break;
        }
    }
}

/* The same traversal in two phases that alternate: collect the spans of up
 * to `batch` leaves (<= MAXB) with new samples, one node per iteration,
 * then hand them to march(spans, count), which returns 1 when the ray
 * terminated. Each span is a leaf's widened slab interval clipped to the
 * volume's [t0, t1] and its new samples [k_lo, k_hi) (non-empty).
 *
 * Why: in the one-phase loop above, the lanes of a warp reach their leaves
 * at different iterations (neighbouring rays pass different numbers of
 * inner nodes of a deep tree), and every lane's leaf is marched while the
 * others wait, so a warp pays for the sum of its lanes' leaves rather than
 * the largest. Collected first, the spans of all lanes are marched side by
 * side. Same nodes, same order, same cursor: the same samples. */
template <int STACK, int MAXB, class MARCH>
__device__ __forceinline__ void ess_cuda_trace_tree_batched(const ess_node *nodes, const ess_ray &r, float t0,
                                                            float t1, float dt, int batch, MARCH &march)
{
    if (!nodes) return;
    float inv[3];
#pragma unroll
    for (int a = 0; a < 3; a++) inv[a] = r.d[a] != 0.0f ? __fdiv_rn(1.0f, r.d[a]) : 0.0f;
    const float eps = __fmul_rn(1e-4f, dt);
    const int32_t k_end = ess_lattice_first(t1, t0, dt);
    int32_t cursor = 0;
    uint32_t stack[STACK];
    int sp = 0;
    ess_cuda_span spans[MAXB];

    ess_cuda_node root = ess_cuda_node_load(nodes, 0);
    float ta, tb;
    if (!ess_cuda_ray_box(r, inv, root.lo, root.hi, ta, tb)) return;
    uint32_t fc = root.first_child;
    bool more = true;
    while (more) {
        int count = 0;
        /* MAXB 1: one span, in registers (the index is then always 0) */
        while (count < (MAXB == 1 ? 1 : batch)) {
            bool pop = true;
            if (fc == 0) {
                const float ea = __fsub_rn(ta, eps), eb = __fadd_rn(tb, eps);
                int32_t k0 = ess_lattice_first(ea, t0, dt);
                int32_t k1 = ess_lattice_first(eb, t0, dt);
                k0 = k0 < cursor ? cursor : k0;
                k1 = k1 > k_end ? k_end : k1;
                if (k1 > k0) {
                    cursor = k1;
                    ess_cuda_span &out = spans[MAXB == 1 ? 0 : count];
                    out.from = ea > t0 ? ea : t0;
                    out.to = eb < t1 ? eb : t1;
                    out.k_lo = k0;
                    out.k_hi = k1;
                    count++;
                }
            } else {
                const ess_cuda_node c0 = ess_cuda_node_load(nodes, fc), c1 = ess_cuda_node_load(nodes, fc + 1u);
                float e0, x0, e1, x1;
                const bool h0 = ess_cuda_ray_box(r, inv, c0.lo, c0.hi, e0, x0) && x0 >= t0;
                const bool h1 = ess_cuda_ray_box(r, inv, c1.lo, c1.hi, e1, x1) && x1 >= t0;
                if (h0 || h1) {
                    const bool one = h0 && h1 ? e1 < e0 : h1;
                    if (h0 && h1 && sp < STACK) stack[sp++] = fc + (one ? 0u : 1u);
                    ta = one ? e1 : e0;
                    tb = one ? x1 : x0;
                    fc = one ? c1.first_child : c0.first_child;
                    pop = false;
                }
            }
            if (pop) {
                /* the most recent far child; a leaf gets its interval */
                bool found = false;
                while (sp > 0) {
                    const ess_cuda_node n = ess_cuda_node_load(nodes, stack[--sp]);
                    fc = n.first_child;
                    if (fc != 0 || ess_cuda_ray_box(r, inv, n.lo, n.hi, ta, tb)) {
                        found = true;
                        break;
                    }
                }
                if (!found) {
                    more = false;
                    break;
                }
            }
        }
        if (count && march(spans, count)) return;
    }
}

#endif
