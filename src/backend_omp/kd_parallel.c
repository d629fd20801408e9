/* The level-at-a-time k-d builder (`--builder parallel`) on the OpenMP
 * backend: the tree of the binned builder, built breadth first.
 *
 * The non-empty cells are kept partitioned into one contiguous segment per
 * node of the current level (the root's: all of them, in Morton order).
 * Per level:
 *   decide     every node: the halting rules, else its slot reduction over
 *              its segment (exactly its cells: no membership test) and the
 *              rule's choice (kd_rule.h). Nodes in parallel; a segment long
 *              enough is itself reduced over all threads;
 *   place      a prefix sum over the split nodes gives their children's
 *              places (two each, adjacent, in the order of their parents:
 *              breadth-first order, as ess_hierarchy_layout numbers a tree) and
 *              their children's segments in the next cell buffer;
 *   partition  each split node's cells, stably, into the left child's
 *              segment (cells below the plane) and the right one's; cells
 *              of leaves drop out.
 * The rule sees the same cells and slots as in the binned builder, so the
 * tree is the same; unions and prefix sums are order-free or fixed, so it
 * is the same for any thread count. */
#include <omp.h>
#include <stdlib.h>
#include <string.h>

#include "kd_cells.h"

typedef struct lv_node {
    int32_t lo[3], hi[3];
    uint64_t b, e; /* its cells in the current buffer */
} lv_node;

typedef struct lv_place {
    uint32_t child;  /* its first child's index in the output, 0 = leaf */
    uint64_t start;  /* its children's cells in the next buffer */
    uint64_t left;   /* of which the left child's */
} lv_place;

typedef struct lv_job {
    int bins, deep, threads;
    uint64_t mls3, root_vol;
    int depth;
    ess_kd_box *slots;   /* threads * 3 * ESS_KD_MAX_SLOTS */
} lv_job;

/* The choice of one node, with its slots reduced by the calling thread
 * (par: over all threads); 0 when the per-thread slots of par cannot be had. */
static int decide(const lv_job *J, const omp_kd_cell *cells, const lv_node *n, int par, ess_kd_box *slots,
                  ess_kd_choice *ch)
{
    ch->split = 0;
    if (ess_kd_halts(ess_kd_volume(n->lo, n->hi), J->depth, J->deep, J->root_vol)) return 1;
    const ess_kd_plan plan = ess_kd_plan_of(n->lo, n->hi, J->bins, J->mls3);
    if (par) {
        if (!omp_kd_reduce_par(cells, n->b, n->e, NULL, NULL, &plan, J->threads, slots)) return 0;
    } else {
        omp_kd_reduce(cells, n->b, n->e, NULL, NULL, &plan, slots);
    }
    *ch = ess_kd_choose(&plan, n->lo, n->hi, slots);
    return 1;
}

static inline int goes_left(const omp_kd_cell *c, const ess_kd_choice *ch)
{
    return c->c[ch->axis] < (ch->plane >> ESS_KD_CELL_LOG);
}

/* Cells [b, e) of src to dst (stable): left ones from dst[0], right ones
 * from dst[left]. */
static void partition_serial(const omp_kd_cell *src, uint64_t b, uint64_t e, const ess_kd_choice *ch,
                             omp_kd_cell *dst, uint64_t left)
{
    uint64_t l = 0, r = left;
    for (uint64_t i = b; i < e; i++) {
        if (goes_left(&src[i], ch)) dst[l++] = src[i];
        else dst[r++] = src[i];
    }
}

static uint64_t count_left(const omp_kd_cell *src, uint64_t b, uint64_t e, const ess_kd_choice *ch)
{
    uint64_t l = 0;
    for (uint64_t i = b; i < e; i++) l += (uint64_t)goes_left(&src[i], ch);
    return l;
}

/* The same over all threads: per block the left count, a prefix, then each
 * block writes its cells after those of the blocks before it. Returns the
 * left count. */
static uint64_t partition_par(const omp_kd_cell *src, uint64_t b, uint64_t e, const ess_kd_choice *ch,
                              omp_kd_cell *dst, int threads)
{
    enum { MAXT = 256 };
    uint64_t lefts[MAXT + 1];
    const int T = threads < MAXT ? threads : MAXT;
    uint64_t total_left = 0;
#pragma omp parallel num_threads(T)
    {
        const int nt = omp_get_num_threads(), t = omp_get_thread_num();
        const uint64_t n = e - b, c0 = b + n * (uint64_t)t / (uint64_t)nt, c1 = b + n * (uint64_t)(t + 1) / (uint64_t)nt;
        lefts[t] = count_left(src, c0, c1, ch);
#pragma omp barrier
#pragma omp single
        {
            uint64_t s = 0;
            for (int k = 0; k < nt; k++) {
                const uint64_t v = lefts[k];
                lefts[k] = s;
                s += v;
            }
            total_left = s;
        }
        /* block t: its left cells after the earlier blocks' left ones, its
         * right cells after all left cells and the earlier blocks' right ones */
        uint64_t l = lefts[t], r = total_left + (c0 - b) - lefts[t];
        for (uint64_t i = c0; i < c1; i++) {
            if (goes_left(&src[i], ch)) dst[l++] = src[i];
            else dst[r++] = src[i];
        }
    }
    return total_left;
}

ess_status omp_kd_parallel_build(const omp_kd_cells *k, const ess_build_params *p, int threads,
                                 ess_hierarchy *tree, ess_error *err)
{
    tree->nodes = NULL;
    tree->count = 0;
    if (k->n == 0) return ESS_OK; /* nothing visible: the empty tree */
    const int T = threads > 0 ? threads : 1;
    lv_job J;
    J.bins = (int)p->bins;
    J.deep = p->halt == ESS_HALT_DEEP;
    J.threads = T;
    J.mls3 = (uint64_t)p->mls * p->mls * p->mls;
    J.depth = 1;
    ess_kd_box root;
    omp_kd_cell *buf[2] = {malloc(sizeof(omp_kd_cell) * k->n), malloc(sizeof(omp_kd_cell) * k->n)};
    J.slots = malloc(sizeof(ess_kd_box) * 3 * ESS_KD_MAX_SLOTS * (size_t)T);
    lv_node *cur = malloc(sizeof *cur);
    ess_node *out = malloc(sizeof *out);
    if (!buf[0] || !buf[1] || !J.slots || !cur || !out || !omp_kd_root_box(k, T, &root)) {
        free(buf[0]);
        free(buf[1]);
        free(J.slots);
        free(cur);
        free(out);
        return ess_fail(err, ESS_E_NOMEM, "omp kd parallel: out of memory for %llu cells", (unsigned long long)k->n);
    }
    memcpy(buf[0], k->cell, sizeof(omp_kd_cell) * k->n);
    J.root_vol = ess_kd_volume(root.lo, root.hi);
    memcpy(cur[0].lo, root.lo, sizeof root.lo);
    memcpy(cur[0].hi, root.hi, sizeof root.hi);
    cur[0].b = 0;
    cur[0].e = k->n;
    memcpy(out[0].lo, root.lo, sizeof root.lo);
    memcpy(out[0].hi, root.hi, sizeof root.hi);
    out[0].first_child = 0;
    out[0].parent = UINT32_MAX;
    uint64_t count = 1, base = 0, m = 1; /* output nodes; the level's first node and size */
    ess_kd_choice *choice = NULL;
    lv_place *place = NULL;
    ess_status st = ESS_OK;
    int src = 0;
    while (m > 0 && !st) {
        ess_kd_choice *c2 = realloc(choice, sizeof *choice * m);
        if (c2) choice = c2;
        lv_place *p2 = c2 ? realloc(place, sizeof *place * m) : NULL;
        if (p2) place = p2;
        if (!c2 || !p2) {
            st = ess_fail(err, ESS_E_NOMEM, "omp kd parallel: out of memory for a level of %llu nodes",
                          (unsigned long long)m);
            break;
        }
        const omp_kd_cell *cells = buf[src];
        /* decide: long segments one at a time over all threads, the rest a
         * node per thread; a level of few cells on one thread (waking the
         * team would cost more than its work, the more so on a loaded
         * machine) */
        int nomem = 0;
        const int64_t M = (int64_t)m;
        const int team = M > 1 && cur[m - 1].e - cur[0].b >= OMP_KD_PAR_CELLS;
        for (int64_t i = 0; i < M && !nomem; i++)
            if (T > 1 && cur[i].e - cur[i].b >= OMP_KD_PAR_CELLS)
                nomem = !decide(&J, cells, &cur[i], 1, J.slots, &choice[i]);
#pragma omp parallel for schedule(dynamic, 4) num_threads(T) if (team)
        for (int64_t i = 0; i < M; i++) {
            if (T > 1 && cur[i].e - cur[i].b >= OMP_KD_PAR_CELLS) continue;
            decide(&J, cells, &cur[i], 0, J.slots + (size_t)omp_get_thread_num() * 3 * ESS_KD_MAX_SLOTS, &choice[i]);
        }
        if (nomem) {
            st = ess_fail(err, ESS_E_NOMEM, "omp kd parallel: out of memory for per-thread slots");
            break;
        }
        /* place: children after this level, two per split node, in order */
        uint64_t splits = 0, cells_next = 0;
        for (uint64_t i = 0; i < m; i++) {
            place[i].child = 0;
            if (!choice[i].split) continue;
            place[i].child = (uint32_t)(base + m + 2 * splits); /* < count: checked below */
            place[i].start = cells_next;
            cells_next += cur[i].e - cur[i].b;
            splits++;
        }
        if (count + 2 * splits > UINT32_MAX) {
            st = ess_fail(err, ESS_E_INTERNAL, "omp kd parallel: more than 2^32 nodes");
            break;
        }
        ess_node *o2 = splits ? realloc(out, sizeof *out * (size_t)(count + 2 * splits)) : out;
        lv_node *next = splits ? malloc(sizeof *next * (size_t)(2 * splits)) : NULL;
        if (!o2 || (splits && !next)) {
            if (o2) out = o2;
            free(next);
            st = ess_fail(err, ESS_E_NOMEM, "omp kd parallel: out of memory for %llu nodes",
                          (unsigned long long)(count + 2 * splits));
            break;
        }
        out = o2;
        /* partition: long segments over all threads, the rest a node per thread */
        omp_kd_cell *dst = buf[src ^ 1];
        for (uint64_t i = 0; i < m; i++)
            if (choice[i].split && T > 1 && cur[i].e - cur[i].b >= OMP_KD_PAR_CELLS)
                place[i].left = partition_par(cells, cur[i].b, cur[i].e, &choice[i], dst + place[i].start, T);
#pragma omp parallel for schedule(dynamic, 4) num_threads(T) if (team)
        for (int64_t i = 0; i < M; i++) {
            if (!choice[i].split || (T > 1 && cur[i].e - cur[i].b >= OMP_KD_PAR_CELLS)) continue;
            const uint64_t l = count_left(cells, cur[i].b, cur[i].e, &choice[i]);
            partition_serial(cells, cur[i].b, cur[i].e, &choice[i], dst + place[i].start, l);
            place[i].left = l;
        }
        /* the next level, in the output and as segments */
        for (uint64_t i = 0; i < m; i++) {
            out[base + i].first_child = place[i].child;
            if (!place[i].child) continue;
            const uint64_t j = place[i].child - (base + m);
            const uint64_t len = cur[i].e - cur[i].b;
            const uint64_t bounds[3] = {place[i].start, place[i].start + place[i].left, place[i].start + len};
            for (int c = 0; c < 2; c++) {
                lv_node *nn = &next[j + (uint64_t)c];
                ess_node *on = &out[place[i].child + (uint32_t)c];
                memcpy(nn->lo, choice[i].child[c].lo, sizeof nn->lo);
                memcpy(nn->hi, choice[i].child[c].hi, sizeof nn->hi);
                nn->b = bounds[c];
                nn->e = bounds[c + 1];
                memcpy(on->lo, nn->lo, sizeof on->lo);
                memcpy(on->hi, nn->hi, sizeof on->hi);
                on->first_child = 0;
                on->parent = (uint32_t)(base + i);
            }
        }
        free(cur);
        cur = next;
        base += m;
        count += 2 * splits;
        m = 2 * splits;
        src ^= 1;
        J.depth++;
    }
    free(cur);
    free(choice);
    free(place);
    free(buf[0]);
    free(buf[1]);
    free(J.slots);
    if (st) {
        free(out);
        return st;
    }
    tree->nodes = out;
    tree->count = (uint32_t)count;
    return ESS_OK;
}
