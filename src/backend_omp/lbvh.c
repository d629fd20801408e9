/* The LBVH builder of the OpenMP backend (paper §3.1, after Karras 2012).
 *
 * The leaves are exactly the non-empty bricks of B^3 voxels (the classify.h
 * rule, evaluated per brick by omp_classify_bricks without a voxel mask), each
 * leaf box the brick's box clipped to the volume. Every further step is O(n)
 * work in the n non-empty bricks and runs in parallel:
 *   compact    the flags into a list of brick indices (block counts, prefix);
 *   morton     brick index -> Morton code of its brick coordinates (x in bit
 *              0, y in bit 1, z in bit 2 of each triple; 21 bits per axis,
 *              so the code is a bijection and the brick is decoded from it);
 *   sort       a stable parallel LSD radix sort on 30 bits while every axis
 *              has <= 1024 bricks, else 63;
 *   hierarchy  Karras: inner node i finds its leaf range and split from the
 *              longest common prefixes of neighbouring codes (no duplicate
 *              codes: bricks are distinct);
 *   boxes      bottom-up from every leaf; an atomic counter per inner node
 *              lets only the second child to arrive go on, so each inner
 *              node's box is the union of its children's, computed once;
 *   layout     Karras numbers inner nodes and leaves separately; the common
 *              format wants the root at 0, siblings adjacent and parents
 *              first. Nodes are placed in depth-first order of sibling
 *              pairs: a node whose children sit at F, F+1 gives its left
 *              child's children F+2 and its right child's F + 2*leaves(left).
 *              That is a top-down recurrence, run one tree level at a time in
 *              parallel (the height is at most 64: each level fixes a bit).
 * Every position follows from the codes alone, so the tree is the same for
 * any thread count. */
#include <omp.h>
#include <stdatomic.h>
#include <stdlib.h>
#include <string.h>

#include "essbench/morton.h"
#include "omp_backend.h"
#include "radix_sort.h"

#define LEAF_BIT 0x80000000u
#define PAR_MIN 16384 /* below this many items one thread does the step */

static inline int clz64(uint64_t v)
{
#if defined(__GNUC__)
    return v ? __builtin_clzll(v) : 64;
#else
    int n = 0;
    for (uint64_t m = 1ull << 63; m && !(v & m); m >>= 1) n++;
    return n;
#endif
}

/* ---- the build's state --------------------------------------------------------- */

typedef struct lbvh_inner {
    uint32_t first, last;   /* leaf range (sorted order), inclusive */
    uint32_t split;         /* left child covers [first, split], right [split+1, last] */
    uint32_t left, right;   /* child ids: inner index, or leaf index | LEAF_BIT */
    uint32_t parent;        /* UINT32_MAX for the root */
    int32_t lo[3], hi[3];
} lbvh_inner;

typedef struct lbvh_job {
    const uint64_t *codes;  /* sorted */
    int64_t n;              /* leaves */
    int32_t brick, dims[3];
    lbvh_inner *inner;      /* n-1 */
    uint32_t *leaf_parent;  /* n */
    atomic_uint *arrived;   /* n-1 */
    int threads;
} lbvh_job;

static inline int threads_for(const lbvh_job *j, int64_t items)
{
    return items < PAR_MIN ? 1 : j->threads;
}

static inline void leaf_box(const lbvh_job *j, int64_t i, int32_t lo[3], int32_t hi[3])
{
    const uint64_t c = j->codes[i];
    const uint32_t b[3] = {ess_morton_compact(c), ess_morton_compact(c >> 1), ess_morton_compact(c >> 2)};
    for (int a = 0; a < 3; a++) {
        lo[a] = (int32_t)b[a] * j->brick;
        int64_t h = (int64_t)lo[a] + j->brick;
        hi[a] = h < j->dims[a] ? (int32_t)h : j->dims[a];
    }
}

static inline void child_box(const lbvh_job *j, uint32_t id, int32_t lo[3], int32_t hi[3])
{
    if (id & LEAF_BIT) {
        leaf_box(j, id & ~LEAF_BIT, lo, hi);
    } else {
        memcpy(lo, j->inner[id].lo, sizeof j->inner[id].lo);
        memcpy(hi, j->inner[id].hi, sizeof j->inner[id].hi);
    }
}

static inline uint32_t child_leaves(const lbvh_job *j, uint32_t id)
{
    return (id & LEAF_BIT) ? 1u : j->inner[id].last - j->inner[id].first + 1u;
}

/* ---- Karras 2012 --------------------------------------------------------------- */

/* Length of the common prefix of codes i and j; -1 outside the array. */
static inline int delta(const uint64_t *k, int64_t n, int64_t i, int64_t j)
{
    if (j < 0 || j >= n) return -1;
    return clz64(k[i] ^ k[j]);
}

static void karras_node(const lbvh_job *jb, int64_t i)
{
    const uint64_t *k = jb->codes;
    const int64_t n = jb->n;
    /* The direction of the range: towards the neighbour sharing more bits. */
    const int64_t d = delta(k, n, i, i + 1) > delta(k, n, i, i - 1) ? 1 : -1;
    const int dmin = delta(k, n, i, i - d);
    int64_t lmax = 2;
    while (delta(k, n, i, i + lmax * d) > dmin) lmax *= 2;
    int64_t l = 0;
    for (int64_t t = lmax / 2; t >= 1; t /= 2)
        if (delta(k, n, i, i + (l + t) * d) > dmin) l += t;
    const int64_t j = i + l * d;
    /* The split: the last leaf sharing more than the whole range's prefix. */
    const int dnode = delta(k, n, i, j);
    int64_t s = 0, t = l;
    do {
        t = (t + 1) / 2;
        if (delta(k, n, i, i + (s + t) * d) > dnode) s += t;
    } while (t > 1);
    const int64_t gamma = i + s * d + (d < 0 ? -1 : 0);
    const int64_t first = d > 0 ? i : j, last = d > 0 ? j : i;
    lbvh_inner *in = &jb->inner[i];
    in->first = (uint32_t)first;
    in->last = (uint32_t)last;
    in->split = (uint32_t)gamma;
    in->left = gamma == first ? (uint32_t)gamma | LEAF_BIT : (uint32_t)gamma;
    in->right = gamma + 1 == last ? (uint32_t)(gamma + 1) | LEAF_BIT : (uint32_t)(gamma + 1);
    /* each node is the child of exactly one node: these writes never collide */
    const uint32_t ch[2] = {in->left, in->right};
    for (int c = 0; c < 2; c++) {
        if (ch[c] & LEAF_BIT) jb->leaf_parent[ch[c] & ~LEAF_BIT] = (uint32_t)i;
        else jb->inner[ch[c]].parent = (uint32_t)i;
    }
}

/* From leaf i up: the first child to reach a node stops there, the second
 * (which then sees both boxes, by the acquire-release on the counter)
 * forms the union and goes on. */
static void boxes_from_leaf(const lbvh_job *jb, int64_t i)
{
    uint32_t p = jb->leaf_parent[i];
    while (p != UINT32_MAX) {
        if (atomic_fetch_add_explicit(&jb->arrived[p], 1u, memory_order_acq_rel) == 0) return;
        lbvh_inner *in = &jb->inner[p];
        int32_t alo[3], ahi[3], blo[3], bhi[3];
        child_box(jb, in->left, alo, ahi);
        child_box(jb, in->right, blo, bhi);
        for (int a = 0; a < 3; a++) {
            in->lo[a] = alo[a] < blo[a] ? alo[a] : blo[a];
            in->hi[a] = ahi[a] > bhi[a] ? ahi[a] : bhi[a];
        }
        p = in->parent;
    }
}

/* ---- layout ---------------------------------------------------------------------- */

typedef struct lbvh_front {
    uint32_t id;    /* inner node */
    uint32_t pos;   /* its place in the output */
    uint32_t first; /* where its two children go */
} lbvh_front;

static void emit(const lbvh_job *jb, uint32_t id, uint32_t pos, uint32_t parent, ess_node *out)
{
    ess_node *o = &out[pos];
    child_box(jb, id, o->lo, o->hi);
    o->first_child = 0; /* set when the node itself is laid out, if inner */
    o->parent = parent;
}

/* One level: every node of `cur` places its two children and hands the
 * inner ones to `next` in order (per-thread block counts, prefix). Returns
 * the size of `next`. */
static size_t layout_level(const lbvh_job *jb, const lbvh_front *cur, size_t m, lbvh_front *next, ess_node *out,
                           size_t *counts)
{
    size_t total = 0;
#pragma omp parallel num_threads(threads_for(jb, (int64_t)m))
    {
        const int nt = omp_get_num_threads(), t = omp_get_thread_num();
        const size_t b0 = m * (size_t)t / (size_t)nt, b1 = m * (size_t)(t + 1) / (size_t)nt;
        size_t cnt = 0;
        for (size_t f = b0; f < b1; f++) {
            const lbvh_inner *in = &jb->inner[cur[f].id];
            cnt += !(in->left & LEAF_BIT);
            cnt += !(in->right & LEAF_BIT);
        }
        counts[t] = cnt;
#pragma omp barrier
#pragma omp single
        {
            size_t sum = 0;
            for (int k = 0; k < nt; k++) {
                size_t c = counts[k];
                counts[k] = sum;
                sum += c;
            }
            total = sum;
        }
        size_t w = counts[t];
        for (size_t f = b0; f < b1; f++) {
            const lbvh_front fr = cur[f];
            const lbvh_inner *in = &jb->inner[fr.id];
            out[fr.pos].first_child = fr.first;
            emit(jb, in->left, fr.first, fr.pos, out);
            emit(jb, in->right, fr.first + 1, fr.pos, out);
            if (!(in->left & LEAF_BIT)) next[w++] = (lbvh_front){in->left, fr.first, fr.first + 2};
            if (!(in->right & LEAF_BIT))
                next[w++] = (lbvh_front){in->right, fr.first + 1, fr.first + 2 * child_leaves(jb, in->left)};
        }
    }
    return total;
}

/* ---- the builder ------------------------------------------------------------------ */

ess_status omp_lbvh_build(omp_ctx *c, const ess_build_params *p, ess_hierarchy *tree, ess_phases *ph,
                          ess_error *err)
{
    memset(tree, 0, sizeof *tree);
    const uint32_t B = p->brick;
    if (B < 1) return ess_fail(err, ESS_E_USAGE, "omp lbvh: brick size 0");
    const int T = c->threads > 0 ? c->threads : 1;
    int64_t nb[3];
    for (int a = 0; a < 3; a++) {
        nb[a] = ((int64_t)c->dims[a] + B - 1) / B;
        if (nb[a] > (1 << ESS_MORTON_AXIS_BITS))
            return ess_fail(err, ESS_E_USAGE, "omp lbvh: %lld bricks along axis %d, more than the %d a Morton code holds; use a larger --brick",
                            (long long)nb[a], a, 1 << ESS_MORTON_AXIS_BITS);
    }
    const uint64_t bricks = (uint64_t)nb[0] * (uint64_t)nb[1] * (uint64_t)nb[2];
    const unsigned key_bits = nb[0] <= 1024 && nb[1] <= 1024 && nb[2] <= 1024 ? 30u : 3u * ESS_MORTON_AXIS_BITS;

    /* classify */
    double t0 = omp_now_ms();
    uint8_t *flags = malloc(bricks ? bricks : 1);
    if (!flags) return ess_fail(err, ESS_E_NOMEM, "omp lbvh: out of memory for %llu brick flags", (unsigned long long)bricks);
    ess_status st = omp_classify_bricks(c, B, NULL, flags, NULL, err);
    if (st) {
        free(flags);
        return st;
    }
    ess_phases_add(ph, "classify", omp_now_ms() - t0);

    /* compact: brick indices of the non-empty bricks, in index order */
    t0 = omp_now_ms();
    const int Tc = bricks < PAR_MIN ? 1 : T;
    size_t *counts = calloc((size_t)T + 1, sizeof *counts);
    if (!counts) {
        free(flags);
        return ess_fail(err, ESS_E_NOMEM, "omp lbvh: out of memory");
    }
    uint64_t n = 0;
    uint64_t *keys = NULL;
    int nomem = 0;
#pragma omp parallel num_threads(Tc)
    {
        const int nt = omp_get_num_threads(), t = omp_get_thread_num();
        const uint64_t b0 = bricks * (uint64_t)t / (uint64_t)nt, b1 = bricks * (uint64_t)(t + 1) / (uint64_t)nt;
        size_t cnt = 0;
        for (uint64_t i = b0; i < b1; i++) cnt += flags[i];
        counts[t] = cnt;
#pragma omp barrier
#pragma omp single
        {
            size_t sum = 0;
            for (int k = 0; k < nt; k++) {
                size_t v = counts[k];
                counts[k] = sum;
                sum += v;
            }
            n = sum;
            /* room for the radix sort's scratch too */
            keys = sum ? malloc(sizeof(uint64_t) * 2 * sum) : NULL;
            nomem = sum && !keys;
        }
        if (!nomem) {
            size_t w = counts[t];
            for (uint64_t i = b0; i < b1; i++)
                if (flags[i]) keys[w++] = i;
        }
    }
    free(flags);
    ess_phases_add(ph, "compact", omp_now_ms() - t0);
    if (nomem) {
        free(counts);
        return ess_fail(err, ESS_E_NOMEM, "omp lbvh: out of memory for %llu brick codes", (unsigned long long)n);
    }
    if (n == 0) {
        free(counts);
        return ESS_OK; /* nothing visible: the empty tree */
    }
    if (n > (1ull << 31)) {
        free(keys);
        free(counts);
        return ess_fail(err, ESS_E_USAGE, "omp lbvh: %llu non-empty bricks need more than 2^32 nodes; use a larger --brick",
                        (unsigned long long)n);
    }

    /* morton */
    t0 = omp_now_ms();
    const int64_t N = (int64_t)n;
    const int Tn = N < PAR_MIN ? 1 : T;
#pragma omp parallel for num_threads(Tn) schedule(static)
    for (int64_t i = 0; i < N; i++) {
        uint64_t b = keys[i];
        uint64_t x = b % (uint64_t)nb[0], y = (b / (uint64_t)nb[0]) % (uint64_t)nb[1],
                 z = b / ((uint64_t)nb[0] * (uint64_t)nb[1]);
        keys[i] = ess_morton3((uint32_t)x, (uint32_t)y, (uint32_t)z);
    }
    ess_phases_add(ph, "morton", omp_now_ms() - t0);

    /* sort */
    t0 = omp_now_ms();
    if (omp_radix_sort_u64(keys, keys + n, (size_t)n, key_bits, T)) {
        free(keys);
        free(counts);
        return ess_fail(err, ESS_E_NOMEM, "omp lbvh: out of memory for the radix sort");
    }
    ess_phases_add(ph, "sort", omp_now_ms() - t0);

    const uint32_t count = (uint32_t)(2 * n - 1);
    ess_node *out = malloc(sizeof(ess_node) * count);
    if (!out) {
        free(keys);
        free(counts);
        return ess_fail(err, ESS_E_NOMEM, "omp lbvh: out of memory for %u nodes", count);
    }
    lbvh_job jb = {keys, N, (int32_t)B, {c->dims[0], c->dims[1], c->dims[2]}, NULL, NULL, NULL, T};
    if (n == 1) {
        leaf_box(&jb, 0, out[0].lo, out[0].hi);
        out[0].first_child = 0;
        out[0].parent = UINT32_MAX;
        free(keys);
        free(counts);
        tree->nodes = out;
        tree->count = 1;
        return ESS_OK;
    }

    /* hierarchy */
    t0 = omp_now_ms();
    jb.inner = malloc(sizeof(lbvh_inner) * (size_t)(N - 1));
    jb.leaf_parent = malloc(sizeof(uint32_t) * (size_t)N);
    jb.arrived = malloc(sizeof(atomic_uint) * (size_t)(N - 1));
    lbvh_front *front[2] = {malloc(sizeof(lbvh_front) * (size_t)(N / 2 + 1)),
                            malloc(sizeof(lbvh_front) * (size_t)(N / 2 + 1))};
    if (!jb.inner || !jb.leaf_parent || !jb.arrived || !front[0] || !front[1]) {
        free(jb.inner);
        free(jb.leaf_parent);
        free(jb.arrived);
        free(front[0]);
        free(front[1]);
        free(out);
        free(keys);
        free(counts);
        return ess_fail(err, ESS_E_NOMEM, "omp lbvh: out of memory for %lld inner nodes", (long long)(N - 1));
    }
    jb.inner[0].parent = UINT32_MAX; /* the root is nobody's child */
#pragma omp parallel for num_threads(Tn) schedule(static)
    for (int64_t i = 0; i < N - 1; i++) {
        atomic_init(&jb.arrived[i], 0u);
        karras_node(&jb, i);
    }
    ess_phases_add(ph, "hierarchy", omp_now_ms() - t0);

    /* boxes */
    t0 = omp_now_ms();
#pragma omp parallel for num_threads(Tn) schedule(static)
    for (int64_t i = 0; i < N; i++) boxes_from_leaf(&jb, i);
    ess_phases_add(ph, "boxes", omp_now_ms() - t0);

    /* layout */
    t0 = omp_now_ms();
    memcpy(out[0].lo, jb.inner[0].lo, sizeof out[0].lo);
    memcpy(out[0].hi, jb.inner[0].hi, sizeof out[0].hi);
    out[0].first_child = 0;
    out[0].parent = UINT32_MAX;
    front[0][0] = (lbvh_front){0, 0, 1};
    size_t m = 1;
    int cur = 0;
    while (m) {
        m = layout_level(&jb, front[cur], m, front[1 - cur], out, counts);
        cur = 1 - cur;
    }
    ess_phases_add(ph, "layout", omp_now_ms() - t0);

    free(jb.inner);
    free(jb.leaf_parent);
    free(jb.arrived);
    free(front[0]);
    free(front[1]);
    free(keys);
    free(counts);
    tree->nodes = out;
    tree->count = count;
    return ESS_OK;
}
