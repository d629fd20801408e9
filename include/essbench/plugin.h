/* Finding and opening backend plugins (core only). */
#ifndef ESSBENCH_PLUGIN_H
#define ESSBENCH_PLUGIN_H

#include "backend.h"

/* The plugins essbench knows, in the order --backend auto tries them. */
#define ESS_PLUGIN_COUNT 2
extern const char *const ess_plugin_names[ESS_PLUGIN_COUNT];  /* "cuda", "omp" */

/* Loads libessbench-<name>.so from ESSBENCH_PLUGIN_PATH (colon-separated)
 * or the executable's directory. Never dlclose'd. ESS_E_BACKEND if absent or
 * of another ABI version. where receives the file path (may be NULL). */
ess_status ess_plugin_load(const char *name, const ess_backend_v1 **be, char *where,
                           size_t where_len, ess_error *err);

/* Resolves "omp", "cuda" or "auto" to an available backend; an explicit
 * backend that cannot run is ESS_E_BACKEND with the reason. */
ess_status ess_plugin_select(const char *name, int device, const ess_backend_v1 **be,
                             ess_device_info *info, ess_error *err);

#endif
