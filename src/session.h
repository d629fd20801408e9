/* A backend context with the volume and TF loaded: what `run` and `info`
 * share once the inputs are open. */
#ifndef ESSBENCH_SESSION_H
#define ESSBENCH_SESSION_H

#include "essbench/backend.h"

typedef struct ess_session {
    const ess_backend_v1 *be;
    void *ctx;
    ess_device_info info;
} ess_session;

/* Selects the backend by name ("auto", "omp", "cuda"), creates a context and
 * loads vol and tf (tf may be NULL); load phases go to ph. */
ess_status ess_session_open(ess_session *s, const char *backend, const ess_backend_config *cfg,
                            const ess_volume *vol, const ess_tf *tf, ess_phases *ph, ess_error *err);
void ess_session_close(ess_session *s);

#endif
