/* The macro-cell grid: per cell the value range over its (C+2)^3 halo (the
 * voxels any sample inside the cell can read), then flags from the TF. A TF
 * change needs only omp_grid_remap, which is why the two are timed apart. */
#include <math.h>
#include <stdlib.h>

#include "omp_backend.h"

ess_status omp_grid_build(omp_ctx *c, uint32_t cell, ess_grid *g, ess_phases *ph, ess_error *err)
{
    if (cell < 1) return ess_fail(err, ESS_E_USAGE, "omp: grid cell size must be >= 1");
    double t0 = omp_now_ms();
    g->cell = cell;
    for (int a = 0; a < 3; a++) g->cells[a] = (uint32_t)(((uint64_t)c->dims[a] + cell - 1) / cell);
    g->count = (uint64_t)g->cells[0] * g->cells[1] * g->cells[2];
    g->range = malloc(g->count * 2 * sizeof(float));
    g->visible = malloc(g->count);
    if (!g->range || !g->visible) {
        ess_grid_free(g);
        return ess_fail(err, ESS_E_NOMEM, "omp: out of memory for %llu grid cells",
                        (unsigned long long)g->count);
    }
    const int32_t X = c->dims[0], Y = c->dims[1], Z = c->dims[2];
    const int64_t count = (int64_t)g->count;
    int failed = 0;
#pragma omp parallel reduction(| : failed)
    {
        float *row = malloc(sizeof(float) * ((size_t)cell + 2));
        if (!row) failed = 1;
#pragma omp for schedule(dynamic, 16)
        for (int64_t i = 0; i < count; i++) {
            if (!row) continue;
            int32_t cx = (int32_t)(i % g->cells[0]);
            int32_t cy = (int32_t)((i / g->cells[0]) % g->cells[1]);
            int32_t cz = (int32_t)(i / ((int64_t)g->cells[0] * g->cells[1]));
            int32_t lo[3] = {cx * (int32_t)cell - 1, cy * (int32_t)cell - 1, cz * (int32_t)cell - 1};
            int32_t hi[3] = {(cx + 1) * (int32_t)cell, (cy + 1) * (int32_t)cell, (cz + 1) * (int32_t)cell};
            const int32_t dim[3] = {X, Y, Z};
            for (int a = 0; a < 3; a++) {
                if (lo[a] < 0) lo[a] = 0;
                if (hi[a] > dim[a] - 1) hi[a] = dim[a] - 1;
            }
            float mn = NAN, mx = NAN;
            const uint64_t n = (uint64_t)(hi[0] - lo[0] + 1);
            for (int32_t z = lo[2]; z <= hi[2]; z++)
                for (int32_t y = lo[1]; y <= hi[1]; y++) {
                    omp_row_to_float(c->vol, (uint64_t)z * c->stride_z + (uint64_t)y * c->stride_y + (uint64_t)lo[0], n, row);
                    for (uint64_t k = 0; k < n; k++) {
                        mn = fminf(mn, row[k]);
                        mx = fmaxf(mx, row[k]);
                    }
                }
            g->range[2 * i] = mn;
            g->range[2 * i + 1] = mx;
        }
        free(row);
    }
    if (failed) {
        ess_grid_free(g);
        return ess_fail(err, ESS_E_NOMEM, "omp: out of memory for grid rows");
    }
    ess_phases_add(ph, "ranges", omp_now_ms() - t0);
    return ESS_OK;
}

void omp_grid_remap(const omp_ctx *c, ess_grid *g)
{
    const int64_t count = (int64_t)g->count;
    uint64_t visible = 0;
#pragma omp parallel for reduction(+ : visible) schedule(static)
    for (int64_t i = 0; i < count; i++) {
        float mn = g->range[2 * i], mx = g->range[2 * i + 1];
        uint8_t v = (uint8_t)(mn == mn && ess_tf_range_visible(&c->lut, c->alpha_prefix, mn, mx));
        g->visible[i] = v;
        visible += v;
    }
    g->visible_count = visible;
}
