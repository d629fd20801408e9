/* Taking a volume and a TF into the OpenMP backend. The renderer samples a
 * float copy: one code path in the hot loop for every voxel type, at the
 * price of 4 bytes per voxel of host memory. */
#include <stdlib.h>
#include <string.h>

#include "omp_backend.h"

void omp_row_to_float(const ess_volume *vol, uint64_t i, uint64_t n, float *out)
{
    switch (vol->type) {
    case ESS_VOXEL_U8: { const uint8_t *s = (const uint8_t *)vol->data + i; for (uint64_t k = 0; k < n; k++) out[k] = (float)s[k]; break; }
    case ESS_VOXEL_U16: { const uint16_t *s = (const uint16_t *)vol->data + i; for (uint64_t k = 0; k < n; k++) out[k] = (float)s[k]; break; }
    case ESS_VOXEL_I16: { const int16_t *s = (const int16_t *)vol->data + i; for (uint64_t k = 0; k < n; k++) out[k] = (float)s[k]; break; }
    case ESS_VOXEL_F32: memcpy(out, (const float *)vol->data + i, n * sizeof(float)); break;
    case ESS_VOXEL_F64: { const double *s = (const double *)vol->data + i; for (uint64_t k = 0; k < n; k++) out[k] = (float)s[k]; break; }
    default: memset(out, 0, n * sizeof(float)); break;
    }
}

/* The renderer samples the stored voxels directly (uint8, uint16, int16,
 * float32); only float64, which it would have to narrow per sample, gets a
 * float32 copy, made here on first use ("upload"). */
ess_status omp_ensure_voxels(omp_ctx *c, ess_phases *ph, ess_error *err)
{
    if (c->sample_data) return ESS_OK;
    if (!c->vol) return ess_fail(err, ESS_E_INTERNAL, "omp: no volume loaded");
    const ess_volume *vol = c->vol;
    if (vol->type != ESS_VOXEL_F64) {
        c->sample_data = vol->data;
        c->sample_type = vol->type;
        return ESS_OK;
    }
    double t0 = omp_now_ms();
    c->voxels = malloc(vol->voxels * sizeof(float));
    if (!c->voxels)
        return ess_fail(err, ESS_E_NOMEM, "omp: cannot allocate %.2f GiB for a float32 copy of the volume",
                        (double)vol->voxels * 4.0 / (1u << 30));
    int64_t rows = (int64_t)(vol->dims[1] * vol->dims[2]);
#pragma omp parallel for schedule(static)
    for (int64_t r = 0; r < rows; r++)
        omp_row_to_float(vol, (uint64_t)r * vol->dims[0], vol->dims[0], c->voxels + (uint64_t)r * vol->dims[0]);
    c->sample_data = c->voxels;
    c->sample_type = ESS_VOXEL_F32;
    ess_phases_add(ph, "upload", omp_now_ms() - t0);
    return ESS_OK;
}

ess_status omp_load_volume(void *ctx, const ess_volume *vol, ess_phases *ph, ess_error *err)
{
    omp_ctx *c = ctx;
    for (int a = 0; a < 3; a++) {
        if (vol->dims[a] == 0 || vol->dims[a] > ESS_MAX_AXIS)
            return ess_fail(err, ESS_E_INPUT, "omp: volume axis %d has %llu voxels", a,
                            (unsigned long long)vol->dims[a]);
        c->dims[a] = (int32_t)vol->dims[a];
    }
    c->stride_y = vol->dims[0];
    c->stride_z = vol->dims[0] * vol->dims[1];
    free(c->voxels);
    c->voxels = NULL;
    c->sample_data = NULL;
    c->vol = vol;
    return c->will_render ? omp_ensure_voxels(c, ph, err) : ESS_OK;
}

ess_status omp_set_tf(void *ctx, const ess_tf *tf, ess_error *err)
{
    omp_ctx *c = ctx;
    if (tf->entries < 2) return ess_fail(err, ESS_E_INTERNAL, "omp: TF table with %u entries", tf->entries);
    float *table = malloc((size_t)tf->entries * 4 * sizeof(float));
    uint32_t *prefix = malloc(((size_t)tf->entries + 1) * sizeof(uint32_t));
    if (!table || !prefix) {
        free(table);
        free(prefix);
        return ess_fail(err, ESS_E_NOMEM, "omp: out of memory for the TF table");
    }
    memcpy(table, tf->rgba, (size_t)tf->entries * 4 * sizeof(float));
    prefix[0] = 0;
    for (uint32_t i = 0; i < tf->entries; i++) prefix[i + 1] = prefix[i] + (table[4 * i + 3] > 0.0f);
    free(c->table);
    free(c->alpha_prefix);
    c->table = table;
    c->alpha_prefix = prefix;
    c->lut = ess_tf_lut_of(tf);
    c->lut.rgba = table;
    return ESS_OK;
}
