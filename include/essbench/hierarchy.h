/* One hierarchy format for every tree (k-d trees, LBVH, the tree of hybrid
 * grids): a flat node array, root at 0, the two children of an inner node
 * stored adjacently, leaves disjoint, integer half-open voxel boxes. */
#ifndef ESSBENCH_HIERARCHY_H
#define ESSBENCH_HIERARCHY_H

#include <stdint.h>
#include <stdlib.h>

typedef struct ess_node {
    int32_t lo[3], hi[3];   /* half-open voxel box [lo, hi) */
    uint32_t first_child;   /* 0 for a leaf (0 is the root, never a child) */
    uint32_t parent;        /* UINT32_MAX for the root */
} ess_node;

typedef struct ess_hierarchy {
    ess_node *nodes;
    uint32_t count;         /* 0: empty tree (nothing visible) */
} ess_hierarchy;

static inline void ess_hierarchy_free(ess_hierarchy *h)
{
    free(h->nodes);
    h->nodes = NULL;
    h->count = 0;
}

#endif
