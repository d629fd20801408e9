/* Shape statistics of a hierarchy, for the stats JSON and the summary. */
#ifndef ESSBENCH_TREE_STATS_H
#define ESSBENCH_TREE_STATS_H

#include <stdint.h>

#include "hierarchy.h"
#include "status.h"

typedef struct ess_tree_stats {
    uint64_t nodes;
    uint64_t leaves;
    uint64_t height;           /* levels: a root-only tree has 1, the empty tree 0 */
    uint64_t leaf_voxels;      /* sum of the leaf boxes' volumes (64-bit) */
    uint64_t occupied_voxels;  /* what the classification found (given by the caller) */
    uint64_t bytes;            /* nodes * sizeof(ess_node) */
} ess_tree_stats;

/* Needs parents before children (what ess_hierarchy_check guarantees);
 * ESS_E_INTERNAL for a node whose parent comes later, ESS_E_NOMEM. */
ess_status ess_tree_stats_compute(const ess_hierarchy *h, uint64_t occupied_voxels, ess_tree_stats *st,
                                  ess_error *err);

#endif
