/* Node count, leaves, height and leaf volume of a hierarchy in one pass:
 * parents come before children, so a node's depth is known when it is met. */
#include "essbench/tree_stats.h"

#include <stdlib.h>
#include <string.h>

ess_status ess_tree_stats_compute(const ess_hierarchy *h, uint64_t occupied_voxels, ess_tree_stats *st,
                                  ess_error *err)
{
    memset(st, 0, sizeof *st);
    st->occupied_voxels = occupied_voxels;
    if (h->count == 0) return ESS_OK;
    uint32_t *depth = malloc((size_t)h->count * sizeof *depth);
    if (!depth) return ess_fail(err, ESS_E_NOMEM, "tree statistics: out of memory for %u nodes", h->count);
    for (uint32_t i = 0; i < h->count; i++) {
        const ess_node *n = &h->nodes[i];
        if (i == 0) {
            depth[i] = 1;
        } else if (n->parent >= i) {
            free(depth);
            return ess_fail(err, ESS_E_INTERNAL, "tree statistics: node %u has parent %u", i, n->parent);
        } else {
            depth[i] = depth[n->parent] + 1u;
        }
        if (depth[i] > st->height) st->height = depth[i];
        if (n->first_child == 0) {
            st->leaves++;
            st->leaf_voxels += (uint64_t)(n->hi[0] - n->lo[0]) * (uint64_t)(n->hi[1] - n->lo[1]) *
                               (uint64_t)(n->hi[2] - n->lo[2]);
        }
    }
    free(depth);
    st->nodes = h->count;
    st->bytes = (uint64_t)h->count * sizeof(ess_node);
    return ESS_OK;
}
