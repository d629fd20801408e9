/* One hierarchy format for every tree (k-d trees, LBVH, the tree of hybrid
 * grids): a flat node array, root at 0, the two children of an inner node
 * stored adjacently, leaves disjoint, integer half-open voxel boxes. */
#ifndef ESSBENCH_HIERARCHY_H
#define ESSBENCH_HIERARCHY_H

#include <stdint.h>
#include <stdlib.h>

#include "status.h"

typedef struct ess_node {
    int32_t lo[3], hi[3];   /* half-open voxel box [lo, hi) */
    uint32_t first_child;   /* 0 for a leaf (0 is the root, never a child) */
    uint32_t parent;        /* UINT32_MAX for the root */
} ess_node;

typedef struct ess_hierarchy {
    ess_node *nodes;
    uint32_t count;         /* 0: empty tree (nothing visible) */
} ess_hierarchy;

/* The deepest tree any renderer accepts (its traversal stack). */
#define ESS_HIERARCHY_MAX_HEIGHT 250

/* Checks what a renderer relies on before traversing a tree from anywhere:
 * child indices in range and after their parent, boxes inside the volume and
 * non-empty, height within ESS_HIERARCHY_MAX_HEIGHT. Inline so plugins can
 * call it. ESS_E_INTERNAL naming the first bad node. */
static inline ess_status ess_hierarchy_check(const ess_hierarchy *h, const int32_t dims[3], ess_error *err)
{
    if (h->count == 0) return ESS_OK;
    if (!h->nodes) return ess_fail(err, ESS_E_INTERNAL, "hierarchy: %u nodes but no array", h->count);
    uint8_t *depth = (uint8_t *)calloc(h->count, 1);
    if (!depth) return ess_fail(err, ESS_E_NOMEM, "hierarchy check: out of memory");
    depth[0] = 1;
    ess_status st = ESS_OK;
    for (uint32_t i = 0; i < h->count && !st; i++) {
        const ess_node *n = &h->nodes[i];
        for (int a = 0; a < 3; a++)
            if (n->lo[a] < 0 || n->hi[a] > dims[a] || n->lo[a] >= n->hi[a])
                st = ess_fail(err, ESS_E_INTERNAL, "hierarchy: node %u has box [%d,%d) on axis %d (volume %d)", i,
                              n->lo[a], n->hi[a], a, dims[a]);
        if (!st && n->first_child) {
            if (n->first_child <= i || n->first_child >= h->count - 1)
                st = ess_fail(err, ESS_E_INTERNAL, "hierarchy: node %u has children at %u of %u", i,
                              n->first_child, h->count);
            else if (depth[i] >= ESS_HIERARCHY_MAX_HEIGHT)
                st = ess_fail(err, ESS_E_INTERNAL, "hierarchy: deeper than %d levels", ESS_HIERARCHY_MAX_HEIGHT);
            else
                depth[n->first_child] = depth[n->first_child + 1] = (uint8_t)(depth[i] + 1);
        }
    }
    free(depth);
    return st;
}

/* A node as a top-down builder makes it, before numbering: its box and the
 * pool id of the first of its two adjacent children (0: a leaf; the root
 * is id 0). */
typedef struct ess_build_node {
    int32_t lo[3], hi[3];
    uint32_t child;
} ess_build_node;

/* Node id of a builder's pool. */
typedef const ess_build_node *(*ess_build_node_at)(const void *pool, uint32_t id);

/* The breadth-first numbering of a forest of count nodes in a builder's
 * pool, its roots pool ids 0..roots-1 in order: out[i] for i < count, as
 * nodes base + i of a bigger tree (first_child and parent offset by base;
 * a root's parent is left to the caller). order, count ids of scratch,
 * ends as the pool id of each numbered node. Returns the nodes reached;
 * *bad is set where a node's children would be numbered past count (the
 * pool holds more than it said), or are not pool ids below ids past the
 * roots (ids: UINT32_MAX where the accessor takes any). */
static inline uint32_t ess_forest_layout(const void *pool, ess_build_node_at at, uint32_t roots, uint32_t count,
                                         uint32_t ids, uint32_t base, ess_node *out, uint32_t *order, int *bad)
{
    *bad = roots > count;
    if (*bad) return 0;
    for (uint32_t k = 0; k < roots; k++) order[k] = k;
    uint32_t next = roots;
    for (uint32_t i = 0; i < next; i++) {
        const ess_build_node *t = at(pool, order[i]);
        for (int a = 0; a < 3; a++) {
            out[i].lo[a] = t->lo[a];
            out[i].hi[a] = t->hi[a];
        }
        out[i].first_child = 0;
        if (!t->child) continue;
        if (t->child < roots || t->child >= ids - 1 || next + 2 > count) {
            *bad = 1;
            return next;
        }
        out[i].first_child = base + next;
        for (uint32_t k = 0; k < 2; k++) {
            order[next + k] = t->child + k;
            out[next + k].parent = base + i;
        }
        next += 2;
    }
    return next;
}

/* The numbering every builder outputs: breadth first, root 0, nodes in
 * index order, each split node's two children appended adjacently, so that
 * the same tree is the same array whichever builder or backend made it.
 * count: the nodes of the pool, all of them reachable from the root
 * (ESS_E_INTERNAL otherwise, `who` naming the builder). */
static inline ess_status ess_hierarchy_layout(const void *pool, ess_build_node_at at, uint32_t count, const char *who,
                                              ess_hierarchy *tree, ess_error *err)
{
    ess_node *out = (ess_node *)malloc(sizeof(ess_node) * (size_t)(count ? count : 1));
    uint32_t *id = (uint32_t *)malloc(sizeof(uint32_t) * (size_t)(count ? count : 1));
    if (!out || !id) {
        free(out);
        free(id);
        return ess_fail(err, ESS_E_NOMEM, "%s: out of memory for %u nodes", who, count);
    }
    out[0].parent = UINT32_MAX;
    int bad = 0;
    const uint32_t reached = count ? ess_forest_layout(pool, at, 1, count, UINT32_MAX, 0, out, id, &bad) : 0;
    free(id);
    if (bad || reached != count) {
        free(out);
        return ess_fail(err, ESS_E_INTERNAL, "%s: %u nodes built, %s%u reachable", who, count, bad ? "more than " : "",
                        reached);
    }
    tree->nodes = out;
    tree->count = count;
    return ESS_OK;
}

static inline void ess_hierarchy_free(ess_hierarchy *h)
{
    free(h->nodes);
    h->nodes = NULL;
    h->count = 0;
}

#endif
