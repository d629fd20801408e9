/* The LBVH builder of the CUDA backend (paper §3.1, after Karras 2012), step
 * for step src/backend_omp/lbvh.c, and with the same node array as its
 * result: the same leaves (the non-empty bricks of B^3 voxels, each box the
 * brick's clipped to the volume), the same Morton order, the same splits and
 * the same layout, so the two builds can be compared bit for bit.
 *
 *   classify   the classification kernel of classify.cu with a vote per
 *              brick (one pass over the volume, no voxel mask);
 *   compact    count the flags, then the brick indices of the set ones in
 *              index order (CUB reduce and select-flagged);
 *   morton     brick index -> Morton code of its brick coordinates (x in bit
 *              0, y in bit 1, z in bit 2 of each triple);
 *   sort       CUB radix sort of the 64-bit codes on their low 30 bits while
 *              every axis has <= 1024 bricks, else 63;
 *   hierarchy  Karras: one thread per inner node finds its leaf range and
 *              split from the longest common prefixes of neighbouring codes;
 *   boxes      one thread per leaf walks up; an atomic counter per inner node
 *              lets only the second child to arrive form the union and go on;
 *   layout     one thread per inner node writes its two children into the
 *              common format (root 0, siblings adjacent, parents first) at
 *              the places of the OpenMP build's depth-first order of sibling
 *              pairs, computed in closed form instead of level by level
 *              (see layout_kernel);
 *   download   the node array to the host (ess_accel.tree); the device copy
 *              stays for the renderer, so use_accel of this very tree
 *              uploads nothing.
 * Device phases are timed with events around their kernels only (host
 * allocations between them are not part of a phase); "download" is host
 * time. Everything after classify is O(bricks) or O(non-empty bricks). */
#include <stdlib.h>
#include <string.h>

#include <cub/device/device_radix_sort.cuh>
#include <cub/device/device_reduce.cuh>
#include <cub/device/device_select.cuh>
#include <thrust/iterator/counting_iterator.h>
#include <thrust/iterator/transform_iterator.h>

#include "backend.cuh"
#include "essbench/morton.h"

#define LEAF_BIT 0x80000000u
#define LB_THREADS 256

/* The per-item steps are host-and-device functions (one call per node or
 * leaf, as the OpenMP builder's loop bodies), the kernels thin loops over
 * them: the same code can be run item by item on the host to check it. */
#define LB_HD __host__ __device__ __forceinline__
#ifdef __CUDA_ARCH__
#define LB_LDG(p) __ldg(p)
#define LB_LDCG(p) __ldcg(p)
#else
#define LB_LDG(p) (*(p))
#define LB_LDCG(p) (*(p))
#endif

LB_HD int clz64(uint64_t v)
{
#ifdef __CUDA_ARCH__
    return __clzll((long long)v);
#else
    return v ? __builtin_clzll(v) : 64;
#endif
}

/* ---- the build's device state ------------------------------------------------- */

struct lbvh_inner {
    uint32_t first, last;   /* leaf range (sorted order), inclusive */
    uint32_t split;         /* left child covers [first, split], right [split+1, last] */
    uint32_t left, right;   /* child ids: inner index, or leaf index | LEAF_BIT */
    int32_t lo[3], hi[3];   /* written by the boxes kernel */
};

struct lbvh_geom {
    int B;
    int dims[3];
};

LB_HD void leaf_box(const lbvh_geom &g, uint64_t code, int32_t lo[3], int32_t hi[3])
{
    const uint32_t b[3] = {ess_morton_compact(code), ess_morton_compact(code >> 1), ess_morton_compact(code >> 2)};
    for (int a = 0; a < 3; a++) {
        lo[a] = (int32_t)b[a] * g.B;
        long long h = (long long)lo[a] + g.B;
        hi[a] = h < g.dims[a] ? (int32_t)h : g.dims[a];
    }
}

/* 1 for a set flag: the count of non-empty bricks as a sum. */
struct flag_to_count {
    __host__ __device__ unsigned long long operator()(uint8_t f) const { return f ? 1ull : 0ull; }
};

LB_HD uint64_t brick_morton(uint64_t b, uint64_t nbx, uint64_t nby)
{
    const uint64_t x = b % nbx, y = (b / nbx) % nby, z = b / (nbx * nby);
    return ess_morton3((uint32_t)x, (uint32_t)y, (uint32_t)z);
}

__global__ void morton_kernel(uint64_t *keys, long long n, uint64_t nbx, uint64_t nby)
{
    const long long i = (long long)blockIdx.x * blockDim.x + threadIdx.x;
    if (i < n) keys[i] = brick_morton(keys[i], nbx, nby);
}

/* Length of the common prefix of codes i and j; -1 outside the array. */
LB_HD int delta(const uint64_t *k, long long n, uint64_t ki, long long j)
{
    if (j < 0 || j >= n) return -1;
    return clz64(ki ^ LB_LDG(k + j));
}

/* Karras 2012, the OpenMP builder's karras_node: inner node i, its range,
 * split and children, the parents of its children, and next_last[split] =
 * last (the layout's chains). */
LB_HD void karras_node(const uint64_t *k, long long n, long long i, lbvh_inner *inner, uint32_t *inner_parent,
                       uint32_t *leaf_parent, uint32_t *next_last)
{
    const uint64_t ki = LB_LDG(k + i);
    const long long d = delta(k, n, ki, i + 1) > delta(k, n, ki, i - 1) ? 1 : -1;
    const int dmin = delta(k, n, ki, i - d);
    long long lmax = 2;
    while (delta(k, n, ki, i + lmax * d) > dmin) lmax *= 2;
    long long l = 0;
    for (long long t = lmax / 2; t >= 1; t /= 2)
        if (delta(k, n, ki, i + (l + t) * d) > dmin) l += t;
    const long long j = i + l * d;
    const int dnode = delta(k, n, ki, j);
    long long s = 0, t = l;
    do {
        t = (t + 1) / 2;
        if (delta(k, n, ki, i + (s + t) * d) > dnode) s += t;
    } while (t > 1);
    const long long gamma = i + s * d + (d < 0 ? -1 : 0);
    const long long first = d > 0 ? i : j, last = d > 0 ? j : i;
    lbvh_inner in;
    in.first = (uint32_t)first;
    in.last = (uint32_t)last;
    in.split = (uint32_t)gamma;
    in.left = gamma == first ? (uint32_t)gamma | LEAF_BIT : (uint32_t)gamma;
    in.right = gamma + 1 == last ? (uint32_t)(gamma + 1) | LEAF_BIT : (uint32_t)(gamma + 1);
    for (int a = 0; a < 3; a++) in.lo[a] = in.hi[a] = 0;
    inner[i] = in;
    /* each node is the child of exactly one node: these writes never collide */
    if (in.left & LEAF_BIT) leaf_parent[in.left & ~LEAF_BIT] = (uint32_t)i;
    else inner_parent[in.left] = (uint32_t)i;
    if (in.right & LEAF_BIT) leaf_parent[in.right & ~LEAF_BIT] = (uint32_t)i;
    else inner_parent[in.right] = (uint32_t)i;
    next_last[gamma] = (uint32_t)last;
    if (i == 0) inner_parent[0] = UINT32_MAX;
}

__global__ void karras_kernel(const uint64_t *k, long long n, lbvh_inner *inner, uint32_t *inner_parent,
                              uint32_t *leaf_parent, uint32_t *next_last)
{
    const long long i = (long long)blockIdx.x * blockDim.x + threadIdx.x;
    if (i < n - 1) karras_node(k, n, i, inner, inner_parent, leaf_parent, next_last);
}

/* Bottom-up boxes from leaf i: the first child to reach a node stops, the
 * second (which then sees both boxes) forms the union and goes on. The
 * fences order this thread's box before its arrival and the other child's
 * box after it; that box is read through L2 (__ldcg), since another SM
 * wrote it. */
LB_HD void boxes_from_leaf(const uint64_t *codes, long long i, lbvh_geom g, lbvh_inner *inner,
                           const uint32_t *inner_parent, const uint32_t *leaf_parent, unsigned *arrived)
{
    int32_t lo[3], hi[3];
    leaf_box(g, LB_LDG(codes + i), lo, hi);
    uint32_t child = (uint32_t)i | LEAF_BIT;
    uint32_t p = leaf_parent[i];
    while (p != UINT32_MAX) {
#ifdef __CUDA_ARCH__
        __threadfence();
        if (atomicAdd(&arrived[p], 1u) == 0u) return;
        __threadfence();
#else
        if (arrived[p]++ == 0u) return;
#endif
        lbvh_inner *in = &inner[p];
        const uint32_t left = in->left, right = in->right;
        const uint32_t other = left == child ? right : left;
        int32_t olo[3], ohi[3];
        if (other & LEAF_BIT) {
            leaf_box(g, LB_LDG(codes + (other & ~LEAF_BIT)), olo, ohi);
        } else {
            const lbvh_inner *o = &inner[other];
            for (int a = 0; a < 3; a++) {
                olo[a] = LB_LDCG(&o->lo[a]);
                ohi[a] = LB_LDCG(&o->hi[a]);
            }
        }
        for (int a = 0; a < 3; a++) {
            lo[a] = olo[a] < lo[a] ? olo[a] : lo[a];
            hi[a] = ohi[a] > hi[a] ? ohi[a] : hi[a];
            in->lo[a] = lo[a];
            in->hi[a] = hi[a];
        }
        child = p;
        p = inner_parent[p];
    }
}

__global__ void boxes_kernel(const uint64_t *codes, long long n, lbvh_geom g, lbvh_inner *inner,
                             const uint32_t *inner_parent, const uint32_t *leaf_parent, unsigned *arrived)
{
    const long long i = (long long)blockIdx.x * blockDim.x + threadIdx.x;
    if (i < n) boxes_from_leaf(codes, i, g, inner, inner_parent, leaf_parent, arrived);
}

LB_HD void put_node(ess_node *o, const int32_t lo[3], const int32_t hi[3], uint32_t first_child,
                                         uint32_t parent)
{
#ifdef __CUDA_ARCH__
    int4 *q = (int4 *)o; /* two 16-byte stores */
    q[0] = make_int4(lo[0], lo[1], lo[2], hi[0]);
    q[1] = make_int4(hi[1], hi[2], (int)first_child, (int)parent);
#else
    for (int a = 0; a < 3; a++) {
        o->lo[a] = lo[a];
        o->hi[a] = hi[a];
    }
    o->first_child = first_child;
    o->parent = parent;
#endif
}

/* The OpenMP build places the two children of a node at F, F+1 and hands its
 * left child's children F+2 and its right child's F + 2*leaves(left): a
 * depth-first order of sibling pairs. In closed form F(P) = 1 + 2*rank(P),
 * rank(P) the preorder rank of inner node P, and rank(P) = first(P) +
 * left(P): the inner nodes before P are its ancestors and the inner nodes of
 * the subtrees left of it, first(P) - right(P) of them, where left(P) and
 * right(P) count the ancestors at which the path to P turns left or right.
 * Going up from P the last leaf stays the same through right turns and
 * grows at a left turn, whose node is the one split at that last leaf; so
 * left(P) is the length of the chain j = last(P), j = next_last[j], ...
 * until j = n-1 (next_last[j]: the last leaf of the node split at j). Each
 * thread walks its chain (at most the tree's height), then writes its two
 * children; every slot has exactly one writer. The recurrence follows:
 * left(L) = 1 + left(P) gives F(L) = F(P) + 2, and first(R) = split + 1
 * gives F(R) = F(P) + 2*leaves(L). */
LB_HD void layout_node(const uint64_t *codes, long long n, long long i, lbvh_geom g, const lbvh_inner *inner,
                       const uint32_t *inner_parent, const uint32_t *next_last, ess_node *out)
{
    if (n == 1) {
        if (i == 0) {
            int32_t lo[3], hi[3];
            leaf_box(g, codes[0], lo, hi);
            put_node(out, lo, hi, 0u, UINT32_MAX);
        }
        return;
    }
    if (i >= n - 1) return;
    const lbvh_inner in = inner[i];
    uint32_t turns = 0;
    for (uint32_t j = in.last; j != (uint32_t)(n - 1); j = LB_LDG(next_last + j)) turns++;
    const uint32_t F = 1u + 2u * (in.first + turns);
    uint32_t pos;
    if (i == 0) {
        pos = 0;
        put_node(out, in.lo, in.hi, F, UINT32_MAX);
    } else {
        const uint32_t q = inner_parent[i];
        const lbvh_inner &qn = inner[q];
        pos = qn.left == (uint32_t)i ? F - 2u : 2u + 2u * (qn.first + turns);
    }
    const uint32_t ch[2] = {in.left, in.right};
    const uint32_t fc[2] = {F + 2u, F + 2u * (in.split - in.first + 1u)};
    for (int c = 0; c < 2; c++) {
        int32_t lo[3], hi[3];
        uint32_t first_child = 0;
        if (ch[c] & LEAF_BIT) {
            leaf_box(g, LB_LDG(codes + (ch[c] & ~LEAF_BIT)), lo, hi);
        } else {
            const lbvh_inner &cn = inner[ch[c]];
            for (int a = 0; a < 3; a++) {
                lo[a] = cn.lo[a];
                hi[a] = cn.hi[a];
            }
            first_child = fc[c];
        }
        put_node(out + F + c, lo, hi, first_child, pos);
    }
}

__global__ void layout_kernel(const uint64_t *codes, long long n, lbvh_geom g, const lbvh_inner *inner,
                              const uint32_t *inner_parent, const uint32_t *next_last, ess_node *out)
{
    const long long i = (long long)blockIdx.x * blockDim.x + threadIdx.x;
    if (i < (n > 1 ? n - 1 : 1)) layout_node(codes, n, i, g, inner, inner_parent, next_last, out);
}

/* ---- the builder ---------------------------------------------------------------- */

void ess_cuda_free_lbvh(ess_cuda_ctx *c)
{
    ess_cuda_lbvh *l = &c->lbvh;
    if (l->d_flags) cudaFree(l->d_flags);
    if (l->d_scratch) cudaFree(l->d_scratch);
    if (l->d_nodes) cudaFree(l->d_nodes);
    for (int e = 0; e < ESS_CUDA_LBVH_EVENTS; e++)
        if (l->ev[e]) cudaEventDestroy(l->ev[e]);
    memset(l, 0, sizeof *l);
}

static size_t align256(size_t b) { return (b + 255u) & ~(size_t)255u; }

/* The n-dependent arrays, carved out of one scratch allocation. */
struct lbvh_arrays {
    uint64_t *keys, *keys_alt;
    lbvh_inner *inner;
    uint32_t *inner_parent, *leaf_parent, *next_last;
    unsigned *arrived;
    void *temp;
    size_t temp_bytes;
};

static size_t carve(void *base, size_t n, size_t temp_bytes, lbvh_arrays *a)
{
    const size_t m = n > 1 ? n - 1 : 1;
    size_t off = 0;
    char *b = (char *)base;
#define LB_TAKE(field, type, count)                                 \
    do {                                                            \
        if (a) a->field = (type *)(b + off);                        \
        off += align256(sizeof(type) * (size_t)(count));            \
    } while (0)
    LB_TAKE(keys, uint64_t, n);
    LB_TAKE(keys_alt, uint64_t, n);
    LB_TAKE(inner, lbvh_inner, m);
    LB_TAKE(inner_parent, uint32_t, m);
    LB_TAKE(leaf_parent, uint32_t, n);
    LB_TAKE(next_last, uint32_t, m);
    LB_TAKE(arrived, unsigned, m);
#undef LB_TAKE
    if (a) {
        a->temp = b + off;
        a->temp_bytes = temp_bytes;
    }
    return off + align256(temp_bytes);
}

static unsigned blocks_for(long long items)
{
    return (unsigned)((items + LB_THREADS - 1) / LB_THREADS);
}

ess_status ess_cuda_lbvh_build(ess_cuda_ctx *c, const ess_build_params *p, ess_hierarchy *tree, ess_phases *ph,
                               ess_error *err)
{
    memset(tree, 0, sizeof *tree);
    ess_cuda_lbvh *L = &c->lbvh;
    const uint32_t B = p->brick;
    if (B < 1) return ess_fail(err, ESS_E_USAGE, "cuda lbvh: brick size 0");
    if (B > (1u << 30)) return ess_fail(err, ESS_E_USAGE, "cuda lbvh: brick size %u is too large", B);
    int64_t nb[3];
    for (int a = 0; a < 3; a++) {
        nb[a] = ((int64_t)c->dims[a] + B - 1) / B;
        if (nb[a] > (1 << ESS_MORTON_AXIS_BITS))
            return ess_fail(err, ESS_E_USAGE,
                            "cuda lbvh: %lld bricks along axis %d, more than the %d a Morton code holds; use a larger --brick",
                            (long long)nb[a], a, 1 << ESS_MORTON_AXIS_BITS);
    }
    const uint64_t bricks = (uint64_t)nb[0] * (uint64_t)nb[1] * (uint64_t)nb[2];
    const int key_bits = nb[0] <= 1024 && nb[1] <= 1024 && nb[2] <= 1024 ? 30 : 3 * ESS_MORTON_AXIS_BITS;
    const lbvh_geom geom = {(int)B, {c->dims[0], c->dims[1], c->dims[2]}};

    /* The tree in use is about to be replaced: render refuses until the
     * caller hands it (or another) over again. */
    if (c->d_use_nodes && c->d_use_nodes == L->d_nodes) {
        c->d_use_nodes = NULL;
        c->use_stale = 1;
    }
    L->valid = 0;
    L->host_nodes = NULL;
    L->count = 0;
    for (int e = 0; e < ESS_CUDA_LBVH_EVENTS; e++)
        if (!L->ev[e]) ESS_CU(err, cudaEventCreate(&L->ev[e]), "cudaEventCreate(lbvh phase)");

    /* CUB's scratch for the count and the compaction (sized by bricks). */
    unsigned long long *d_n = c->d_counters + 2;
    thrust::counting_iterator<uint64_t> idx(0);
    thrust::transform_iterator<flag_to_count, const uint8_t *> counts(L->d_flags, flag_to_count());
    size_t reduce_bytes = 0, select_bytes = 0;
    ESS_CU(err, cub::DeviceReduce::Sum(NULL, reduce_bytes, counts, d_n, (int64_t)bricks, c->stream),
           "cub::DeviceReduce::Sum(size query)");
    ESS_CU(err, cub::DeviceSelect::Flagged(NULL, select_bytes, idx, (const uint8_t *)NULL, (uint64_t *)NULL,
                                           (long long *)NULL, (int64_t)bricks, c->stream),
           "cub::DeviceSelect::Flagged(size query)");

    ess_status st = ess_cuda_reserve((void **)&L->d_flags, &L->flags_cap, (size_t)bricks, "lbvh brick flags", err);
    if (st) return st;
    counts = thrust::transform_iterator<flag_to_count, const uint8_t *>(L->d_flags, flag_to_count());

    /* classify */
    ESS_CU(err, cudaEventRecord(L->ev[0], c->stream), "cudaEventRecord(lbvh classify)");
    ESS_CU(err, cudaMemsetAsync(L->d_flags, 0, (size_t)bricks, c->stream), "cudaMemsetAsync(lbvh brick flags)");
    st = ess_cuda_classify_bricks(c, B, L->d_flags, err);
    if (st) return st;
    ESS_CU(err, cudaEventRecord(L->ev[1], c->stream), "cudaEventRecord(lbvh classify)");

    /* compact, first the count (it sizes everything after) */
    size_t pre_bytes = reduce_bytes > select_bytes ? reduce_bytes : select_bytes;
    st = ess_cuda_reserve(&L->d_scratch, &L->scratch_cap, pre_bytes, "lbvh scratch", err);
    if (st) return st;
    ESS_CU(err, cudaEventRecord(L->ev[2], c->stream), "cudaEventRecord(lbvh compact)");
    size_t tb = L->scratch_cap;
    ESS_CU(err, cub::DeviceReduce::Sum(L->d_scratch, tb, counts, d_n, (int64_t)bricks, c->stream),
           "cub::DeviceReduce::Sum(non-empty bricks)");
    ESS_CU(err, cudaEventRecord(L->ev[3], c->stream), "cudaEventRecord(lbvh count)");
    unsigned long long n = 0;
    ESS_CU(err, ess_cuda_copy(c, &n, d_n, sizeof n, cudaMemcpyDeviceToHost), "lbvh classify and count");
    if (n == 0) {
        double ms = 0.0;
        float f = 0.0f;
        ESS_CU(err, cudaEventElapsedTime(&f, L->ev[0], L->ev[1]), "cudaEventElapsedTime(lbvh classify)");
        ess_phases_add(ph, "classify", (double)f);
        ESS_CU(err, cudaEventElapsedTime(&f, L->ev[2], L->ev[3]), "cudaEventElapsedTime(lbvh compact)");
        ms = (double)f;
        ess_phases_add(ph, "compact", ms);
        L->valid = 1; /* the empty tree */
        return ESS_OK;
    }
    if (n > (1ull << 31))
        return ess_fail(err, ESS_E_USAGE,
                        "cuda lbvh: %llu non-empty bricks need more than 2^32 nodes; use a larger --brick", n);

    /* everything that depends on n, in one allocation */
    size_t sort_bytes = 0;
    {
        cub::DoubleBuffer<uint64_t> db(NULL, NULL);
        ESS_CU(err, cub::DeviceRadixSort::SortKeys(NULL, sort_bytes, db, (int64_t)n, 0, key_bits, c->stream),
               "cub::DeviceRadixSort::SortKeys(size query)");
    }
    size_t temp_bytes = pre_bytes > sort_bytes ? pre_bytes : sort_bytes;
    size_t need = carve(NULL, (size_t)n, temp_bytes, NULL);
    if (need > L->scratch_cap) {
        /* the count is read: nothing is in flight on the old scratch */
        st = ess_cuda_reserve(&L->d_scratch, &L->scratch_cap, need, "lbvh scratch", err);
        if (st) return st;
    }
    lbvh_arrays A;
    carve(L->d_scratch, (size_t)n, temp_bytes, &A);
    const uint32_t count = (uint32_t)(2 * n - 1);
    st = ess_cuda_reserve((void **)&L->d_nodes, &L->nodes_cap, (size_t)count * sizeof(ess_node), "lbvh nodes", err);
    if (st) return st;

    ESS_CU(err, cudaEventRecord(L->ev[4], c->stream), "cudaEventRecord(lbvh select)");
    tb = A.temp_bytes;
    ESS_CU(err, cub::DeviceSelect::Flagged(A.temp, tb, idx, (const uint8_t *)L->d_flags, A.keys, (long long *)d_n,
                                           (int64_t)bricks, c->stream),
           "cub::DeviceSelect::Flagged(non-empty bricks)");
    ESS_CU(err, cudaEventRecord(L->ev[5], c->stream), "cudaEventRecord(lbvh select)");

    /* morton */
    morton_kernel<<<blocks_for((long long)n), LB_THREADS, 0, c->stream>>>(A.keys, (long long)n, (uint64_t)nb[0],
                                                                             (uint64_t)nb[1]);
    ESS_CU_LAUNCH(err, "lbvh morton kernel");
    ESS_CU(err, cudaEventRecord(L->ev[6], c->stream), "cudaEventRecord(lbvh morton)");

    /* sort */
    cub::DoubleBuffer<uint64_t> db(A.keys, A.keys_alt);
    tb = A.temp_bytes;
    ESS_CU(err, cub::DeviceRadixSort::SortKeys(A.temp, tb, db, (int64_t)n, 0, key_bits, c->stream),
           "cub::DeviceRadixSort::SortKeys(%llu Morton codes)", n);
    const uint64_t *codes = db.Current();
    ESS_CU(err, cudaEventRecord(L->ev[7], c->stream), "cudaEventRecord(lbvh sort)");

    /* hierarchy, boxes */
    if (n > 1) {
        karras_kernel<<<blocks_for((long long)n - 1), LB_THREADS, 0, c->stream>>>(
            codes, (long long)n, A.inner, A.inner_parent, A.leaf_parent, A.next_last);
        ESS_CU_LAUNCH(err, "lbvh hierarchy kernel");
    }
    ESS_CU(err, cudaEventRecord(L->ev[8], c->stream), "cudaEventRecord(lbvh hierarchy)");
    if (n > 1) {
        ESS_CU(err, cudaMemsetAsync(A.arrived, 0, sizeof(unsigned) * (size_t)(n - 1), c->stream),
               "cudaMemsetAsync(lbvh arrival counters)");
        boxes_kernel<<<blocks_for((long long)n), LB_THREADS, 0, c->stream>>>(codes, (long long)n, geom, A.inner,
                                                                             A.inner_parent, A.leaf_parent, A.arrived);
        ESS_CU_LAUNCH(err, "lbvh boxes kernel");
    }
    ESS_CU(err, cudaEventRecord(L->ev[9], c->stream), "cudaEventRecord(lbvh boxes)");

    /* layout */
    layout_kernel<<<blocks_for(n > 1 ? (long long)n - 1 : 1), LB_THREADS, 0, c->stream>>>(
        codes, (long long)n, geom, A.inner, A.inner_parent, A.next_last, L->d_nodes);
    ESS_CU_LAUNCH(err, "lbvh layout kernel");
    ESS_CU(err, cudaEventRecord(L->ev[10], c->stream), "cudaEventRecord(lbvh layout)");
    ESS_CU(err, cudaEventSynchronize(L->ev[10]), "lbvh build kernels");

    static const struct { const char *name; int a, b; } phases[] = {
        {"classify", 0, 1}, {"compact", 2, 3}, {"compact", 4, 5}, {"morton", 5, 6},
        {"sort", 6, 7}, {"hierarchy", 7, 8}, {"boxes", 8, 9}, {"layout", 9, 10},
    };
    for (size_t k = 0; k < sizeof phases / sizeof phases[0]; k++) {
        float f = 0.0f;
        ESS_CU(err, cudaEventElapsedTime(&f, L->ev[phases[k].a], L->ev[phases[k].b]), "cudaEventElapsedTime(lbvh %s)",
               phases[k].name);
        ess_phases_add(ph, phases[k].name, (double)f);
    }

    /* download */
    double t0 = ess_cuda_now_ms();
    ess_node *host = (ess_node *)malloc(sizeof(ess_node) * (size_t)count);
    if (!host) return ess_fail(err, ESS_E_NOMEM, "cuda lbvh: out of host memory for %u nodes", count);
    cudaError_t e = ess_cuda_copy(c, host, L->d_nodes, sizeof(ess_node) * (size_t)count, cudaMemcpyDeviceToHost);
    if (e != cudaSuccess) {
        free(host);
        return ess_cuda_fail(err, e, "cudaMemcpyAsync(%u lbvh nodes to the host)", count);
    }
    ess_phases_add(ph, "download", ess_cuda_now_ms() - t0);

    tree->nodes = host;
    tree->count = count;
    L->count = count;
    L->host_nodes = host;
    L->first = host[0];
    L->last = host[count - 1];
    /* Every level of a Karras tree fixes at least one more bit of the codes. */
    L->height_bound = key_bits + 1;
    L->valid = 1;
    return ESS_OK;
}
