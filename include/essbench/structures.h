/* The structure registry: the names users type and what each builds. */
#ifndef ESSBENCH_STRUCTURES_H
#define ESSBENCH_STRUCTURES_H

#include "backend.h"

typedef struct ess_structure_info {
    const char *name;
    ess_structure_kind kind;
    const char *summary;
} ess_structure_info;

extern const ess_structure_info ess_structures[];
extern const int ess_structure_count;

const ess_structure_info *ess_structure_find(const char *name);

#endif
