/* The OpenMP backend's ops table: context life cycle and build dispatch.
 * The three hot operations live in classify.c, grid.c and render.c. */
#include <omp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "hybrid.h"
#include "omp_backend.h"
#include "svt.h"

double omp_now_ms(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec * 1e3 + (double)ts.tv_nsec * 1e-6;
}

static void cpu_model(char *out, size_t len)
{
    snprintf(out, len, "CPU");
    FILE *f = fopen("/proc/cpuinfo", "r");
    if (!f) return;
    char line[512];
    while (fgets(line, sizeof line, f)) {
        if (strncmp(line, "model name", 10) == 0) {
            char *colon = strchr(line, ':');
            if (colon) {
                colon++;
                while (*colon == ' ') colon++;
                colon[strcspn(colon, "\n")] = '\0';
                snprintf(out, len, "%s", colon);
            }
            break;
        }
    }
    fclose(f);
}

static void describe_threads(int threads, ess_device_info *info)
{
    char model[200];
    cpu_model(model, sizeof model);
    info->available = 1;
    snprintf(info->name, sizeof info->name, "%s, %d threads", model, threads);
    info->reason[0] = '\0';
}

static void omp_describe(int device, ess_device_info *info)
{
    (void)device;
    describe_threads(omp_get_max_threads(), info);
}

static ess_status omp_create(const ess_backend_config *cfg, void **out, ess_device_info *info,
                             ess_error *err)
{
    omp_ctx *c = calloc(1, sizeof *c);
    if (!c) return ess_fail(err, ESS_E_NOMEM, "omp: out of memory");
    c->threads = cfg && cfg->threads > 0 ? cfg->threads : omp_get_max_threads();
    c->will_render = cfg ? cfg->will_render : 1;
    /* The backend owns its thread count; later parallel regions inherit it. */
    omp_set_num_threads(c->threads);
    if (info) describe_threads(c->threads, info);
    *out = c;
    return ESS_OK;
}

static void omp_destroy(void *ctx)
{
    omp_ctx *c = ctx;
    if (!c) return;
    free(c->voxels);
    free(c->table);
    free(c->alpha_prefix);
    free(c);
}

static ess_status omp_build(void *ctx, const ess_build_params *p, ess_accel *out, ess_phases *ph,
                            ess_error *err)
{
    omp_ctx *c = ctx;
    memset(out, 0, sizeof *out);
    out->kind = p->kind;
    if (!c->vol || !c->table) return ess_fail(err, ESS_E_INTERNAL, "omp: build before load_volume/set_tf");
    switch (p->kind) {
    case ESS_STRUCT_NAIVE:
        return ESS_OK;
    case ESS_STRUCT_GRID: {
        ess_status st = omp_grid_build(c, p->cell, &out->grid, ph, err);
        if (st) return st;
        double t0 = omp_now_ms();
        omp_grid_remap(c, &out->grid);
        ess_phases_add(ph, "remap", omp_now_ms() - t0);
        return ESS_OK;
    }
    case ESS_STRUCT_KD:
        return omp_kd_build(c, p, &out->tree, ph, err);
    case ESS_STRUCT_LBVH:
        return omp_lbvh_build(c, p, &out->tree, ph, err);
    case ESS_STRUCT_HYBRID:
        return omp_hybrid_build(c, p, out, ph, err);
    default:
        return ess_fail(err, ESS_E_USAGE, "omp: this structure is not implemented yet");
    }
}

static ess_status omp_use_accel(void *ctx, const ess_accel *accel, ess_phases *ph, ess_error *err)
{
    omp_ctx *c = ctx;
    ess_status st = omp_ensure_voxels(c, ph, err);
    if (st) return st;
    if (accel && (accel->kind == ESS_STRUCT_KD || accel->kind == ESS_STRUCT_LBVH || accel->kind == ESS_STRUCT_HYBRID)) {
        ess_status vs = ess_hierarchy_check(&accel->tree, c->dims, err);
        if (vs) return vs;
    }
    if (accel && (accel->kind == ESS_STRUCT_GRID || accel->kind == ESS_STRUCT_HYBRID) && c->vol) {
        /* the DDA indexes flags by cell: a grid of another volume or cell
         * size would read past them */
        const ess_grid *g = &accel->grid;
        if (g->cell < 1 || !g->visible ||
            g->count != (uint64_t)g->cells[0] * g->cells[1] * g->cells[2])
            return ess_fail(err, ESS_E_INTERNAL, "omp: malformed grid (cell %u, %llu cells, flags %s)", g->cell,
                            (unsigned long long)g->count, g->visible ? "present" : "missing");
        for (int a = 0; a < 3; a++) {
            uint64_t want = ((uint64_t)c->dims[a] + accel->grid.cell - 1) / accel->grid.cell;
            if (accel->grid.cells[a] != want)
                return ess_fail(err, ESS_E_INTERNAL, "omp: grid does not match the volume");
        }
    }
    c->accel = accel;
    return ESS_OK;
}

__attribute__((visibility("default"))) const ess_backend_v1 essbench_backend_v1 = {
    .abi_version = ESS_BACKEND_ABI_VERSION,
    .struct_size = sizeof(ess_backend_v1),
    .name = "omp",
    .describe = omp_describe,
    .create = omp_create,
    .destroy = omp_destroy,
    .load_volume = omp_load_volume,
    .set_tf = omp_set_tf,
    .classify = omp_classify,
    .build = omp_build,
    .use_accel = omp_use_accel,
    .render = omp_render,
};
