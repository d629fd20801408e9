/* One line per structure. */
#include <string.h>

#include "essbench/structures.h"

const ess_structure_info ess_structures[] = {
    {"naive", ESS_STRUCT_NAIVE, "march the whole volume box, skip nothing"},
    {"grid", ESS_STRUCT_GRID, "uniform macro-cell grid with halo ranges, 3-D DDA (--cell)"},
};
const int ess_structure_count = (int)(sizeof ess_structures / sizeof ess_structures[0]);

const ess_structure_info *ess_structure_find(const char *name)
{
    for (int i = 0; i < ess_structure_count; i++)
        if (strcmp(ess_structures[i].name, name) == 0) return &ess_structures[i];
    return NULL;
}
