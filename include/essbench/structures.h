/* The structure registry: the names users type and what each builds. */
#ifndef ESSBENCH_STRUCTURES_H
#define ESSBENCH_STRUCTURES_H

#include "backend.h"

typedef struct ess_structure_info {
    const char *name;
    const char *summary;
    ess_build_params defaults;   /* what --structure NAME builds unless options override */
} ess_structure_info;

extern const ess_structure_info ess_structures[];
extern const int ess_structure_count;

const ess_structure_info *ess_structure_find(const char *name);

#endif
