/* One line per structure. */
#include <string.h>

#include "essbench/structures.h"

/* Fields of ess_build_params: kind, cell, halt, mls, plane_step, brick, bins, builder. */
const ess_structure_info ess_structures[] = {
    {"naive", "march the whole volume box, skip nothing", {ESS_STRUCT_NAIVE, 16, ESS_HALT_DEEP, 0, 1, 8, 4, 0}},
    {"grid", "uniform macro-cell grid with halo ranges, 3-D DDA (--cell)", {ESS_STRUCT_GRID, 16, ESS_HALT_DEEP, 0, 1, 8, 4, 0}},
    {"kd-shallow", "k-d tree, SVT plane sweep, leaf below 10% of the root's volume", {ESS_STRUCT_KD, 16, ESS_HALT_SHALLOW, 0, 1, 8, 4, 0}},
    {"kd-mls32", "k-d tree, deep (leaf <= 8^3), max leaf size 32^3", {ESS_STRUCT_KD, 16, ESS_HALT_DEEP, 32, 1, 8, 4, 0}},
    {"kd-mls128", "k-d tree, deep (leaf <= 8^3), max leaf size 128^3", {ESS_STRUCT_KD, 16, ESS_HALT_DEEP, 128, 1, 8, 4, 0}},
    {"kd", "k-d tree for experiments: --halt shallow|deep, --mls M, --plane-step G", {ESS_STRUCT_KD, 16, ESS_HALT_DEEP, 0, 1, 8, 4, 0}},
    {"lbvh", "linear BVH (Karras) over the non-empty B^3 bricks (--brick, default 8)", {ESS_STRUCT_LBVH, 16, ESS_HALT_DEEP, 0, 1, 8, 4, 0}},
    {"hybrid", "shallow k-d tree + global grid of occupied macro cells inside its leaves (--cell)", {ESS_STRUCT_HYBRID, 16, ESS_HALT_SHALLOW, 0, 1, 8, 4, 0}},
};
const int ess_structure_count = (int)(sizeof ess_structures / sizeof ess_structures[0]);

const ess_structure_info *ess_structure_find(const char *name)
{
    for (int i = 0; i < ess_structure_count; i++)
        if (strcmp(ess_structures[i].name, name) == 0) return &ess_structures[i];
    return NULL;
}
