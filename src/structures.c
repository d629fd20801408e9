/* One line per structure. */
#include <string.h>

#include "essbench/structures.h"

/* Fields of ess_build_params: kind, cell, halt, mls, plane_step, brick, bins, builder. */
const ess_structure_info ess_structures[] = {
    {"naive", "march the whole volume box, skip nothing", {ESS_STRUCT_NAIVE, 16, ESS_HALT_DEEP, 0, 1, 8, 4, 0}},
    {"grid", "uniform macro-cell grid with halo ranges, 3-D DDA (--cell)", {ESS_STRUCT_GRID, 16, ESS_HALT_DEEP, 0, 1, 8, 4, 0}},
};
const int ess_structure_count = (int)(sizeof ess_structures / sizeof ess_structures[0]);

const ess_structure_info *ess_structure_find(const char *name)
{
    for (int i = 0; i < ess_structure_count; i++)
        if (strcmp(ess_structures[i].name, name) == 0) return &ess_structures[i];
    return NULL;
}
