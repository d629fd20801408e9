#include "session.h"

#include <string.h>

#include "essbench/plugin.h"

ess_status ess_session_open(ess_session *s, const char *backend, const ess_backend_config *cfg,
                            const ess_volume *vol, const ess_tf *tf, ess_phases *ph, ess_error *err)
{
    memset(s, 0, sizeof *s);
    ess_status st = ess_plugin_select(backend, cfg->device, &s->be, &s->info, err);
    if (st) return st;
    st = s->be->create(cfg, &s->ctx, &s->info, err);
    if (st) return st;
    st = s->be->load_volume(s->ctx, vol, ph, err);
    if (!st && tf) st = s->be->set_tf(s->ctx, tf, err);
    if (st) ess_session_close(s);
    return st;
}

void ess_session_close(ess_session *s)
{
    if (s->be && s->ctx) s->be->destroy(s->ctx);
    s->ctx = NULL;
}
