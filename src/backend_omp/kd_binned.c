/* The binned k-d builder (paper §3.2.2, `--builder binned`) on the OpenMP
 * backend: the paper's GPU algorithm with its host-side recursion.
 *
 * Depth first from the root (the union of all cell boxes). A node's
 * occupied voxels are those of the non-empty cells in the cell range of its
 * tight box (the region its ancestors' raster planes leave it holds no
 * other non-empty cell), and those lie in one Morton range: the first cell
 * at or after the code of the range's low corner, the last at or before its
 * high corner's (codes grow along every axis). The reduction walks that
 * range, skips cells outside the box, and unions each cell's box into its
 * slot on every axis (kd_rule.h); long ranges are split over threads. The
 * rule then picks the plane, or the leaf.
 *
 * The pool is numbered in visiting order; the output is renumbered breadth
 * first by ess_hierarchy_layout, so equal trees are equal arrays. */
#include <stdlib.h>
#include <string.h>

#include "kd_cells.h"

/* child: the first of two adjacent children in the pool, 0 = leaf */
typedef ess_build_node bn_node;

typedef struct bn_pool {
    bn_node *n;
    uint32_t count, cap;
} bn_pool;

/* Room for two more nodes; 0 when out of memory or past 2^32 nodes. */
static int pool_grow(bn_pool *p)
{
    if (p->count + 2u <= p->cap) return 1;
    if (p->cap > UINT32_MAX / 2 - 2) return 0;
    const uint32_t cap = p->cap ? 2 * p->cap : 1024;
    bn_node *n = realloc(p->n, sizeof *n * (size_t)cap);
    if (!n) return 0;
    p->n = n;
    p->cap = cap;
    return 1;
}

/* First index in codes[0..n) whose code is >= key (or > key when after). */
static uint64_t search(const uint64_t *codes, uint64_t n, uint64_t key, int after)
{
    uint64_t l = 0, h = n;
    while (l < h) {
        const uint64_t m = l + (h - l) / 2;
        if (after ? codes[m] <= key : codes[m] < key) l = m + 1;
        else h = m;
    }
    return l;
}

/* The pool as ess_hierarchy_layout reads it. */
static const ess_build_node *pool_node(const void *pool, uint32_t id) { return &((const bn_pool *)pool)->n[id]; }

typedef struct bn_item {
    uint32_t id;
    int depth;
} bn_item;

ess_status omp_kd_binned_build(const omp_kd_cells *k, const ess_build_params *p, int threads, ess_hierarchy *tree,
                               ess_error *err)
{
    tree->nodes = NULL;
    tree->count = 0;
    if (k->n == 0) return ESS_OK; /* nothing visible: the empty tree */
    const int bins = (int)p->bins;
    const int deep = p->halt == ESS_HALT_DEEP;
    const uint64_t mls3 = (uint64_t)p->mls * p->mls * p->mls;
    bn_pool pool = {NULL, 0, 0};
    /* two per level below the root, plus the root */
    bn_item *stack = malloc(sizeof *stack * (2 * ESS_HIERARCHY_MAX_HEIGHT + 2));
    ess_kd_box *slots = malloc(sizeof *slots * 3 * ESS_KD_MAX_SLOTS);
    if (!stack || !slots || !pool_grow(&pool)) {
        free(stack);
        free(slots);
        free(pool.n);
        return ess_fail(err, ESS_E_NOMEM, "omp kd binned: out of memory");
    }
    ess_kd_box rb;
    if (!omp_kd_root_box(k, threads, &rb)) {
        free(stack);
        free(slots);
        free(pool.n);
        return ess_fail(err, ESS_E_NOMEM, "omp kd binned: out of memory for per-thread slots");
    }
    bn_node *root = &pool.n[0];
    memcpy(root->lo, rb.lo, sizeof root->lo);
    memcpy(root->hi, rb.hi, sizeof root->hi);
    root->child = 0;
    pool.count = 1;
    const uint64_t root_vol = ess_kd_volume(root->lo, root->hi);
    ess_status st = ESS_OK;
    int sp = 0;
    stack[sp++] = (bn_item){0, 1};
    while (sp > 0 && !st) {
        const bn_item it = stack[--sp];
        int32_t lo[3], hi[3];
        memcpy(lo, pool.n[it.id].lo, sizeof lo);
        memcpy(hi, pool.n[it.id].hi, sizeof hi);
        if (ess_kd_halts(ess_kd_volume(lo, hi), it.depth, deep, root_vol)) continue;
        const ess_kd_plan plan = ess_kd_plan_of(lo, hi, bins, mls3);
        int32_t clo[3], chi[3];
        for (int a = 0; a < 3; a++) {
            clo[a] = lo[a] >> ESS_KD_CELL_LOG;
            chi[a] = (hi[a] - 1) >> ESS_KD_CELL_LOG;
        }
        const uint64_t first = search(k->code, k->n, omp_kd_morton((uint32_t)clo[0], (uint32_t)clo[1], (uint32_t)clo[2]), 0);
        const uint64_t end = search(k->code, k->n, omp_kd_morton((uint32_t)chi[0], (uint32_t)chi[1], (uint32_t)chi[2]), 1);
        if (end - first >= OMP_KD_PAR_CELLS && threads > 1) {
            if (!omp_kd_reduce_par(k->cell, first, end, clo, chi, &plan, threads, slots)) {
                st = ess_fail(err, ESS_E_NOMEM, "omp kd binned: out of memory for per-thread slots");
                break;
            }
        } else {
            omp_kd_reduce(k->cell, first, end, clo, chi, &plan, slots);
        }
        const ess_kd_choice ch = ess_kd_choose(&plan, lo, hi, slots);
        if (!ch.split) continue;
        if (!pool_grow(&pool)) {
            st = ess_fail(err, ESS_E_NOMEM, "omp kd binned: out of memory for %u nodes", pool.count + 2u);
            break;
        }
        const uint32_t pair = pool.count;
        pool.count += 2;
        pool.n[it.id].child = pair;
        for (int c = 0; c < 2; c++) {
            bn_node *n = &pool.n[pair + (uint32_t)c];
            memcpy(n->lo, ch.child[c].lo, sizeof n->lo);
            memcpy(n->hi, ch.child[c].hi, sizeof n->hi);
            n->child = 0;
        }
        /* the left child first: the right one waits below it */
        stack[sp++] = (bn_item){pair + 1u, it.depth + 1};
        stack[sp++] = (bn_item){pair, it.depth + 1};
    }
    free(stack);
    free(slots);
    if (!st) st = ess_hierarchy_layout(&pool, pool_node, pool.count, "omp kd binned", tree, err);
    free(pool.n);
    return st;
}
