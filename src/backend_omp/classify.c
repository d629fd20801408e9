/* Occupancy of every voxel region under the TF (the rule of classify.h).
 *
 * The 27-neighbourhood min/max is separable: a 3-wide min/max along x, then y
 * (per slice), then z (across a ring of three slices). Each thread works on
 * its own run of z slices, reading the native voxel type row by row, so the
 * pass streams the volume once and needs no float copy of it. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "omp_backend.h"

#define BRICK 8
#define Z_CHUNK 16 /* slices per task; a multiple of BRICK so bricks never straddle tasks */

/* 3x3 min/max of slice z (clamped at the border) into mn/mx (X*Y each). */
static void slice_minmax(const omp_ctx *c, int32_t z, float *row, float *xmn, float *xmx, float *mn,
                         float *mx)
{
    const int32_t X = c->dims[0], Y = c->dims[1];
    for (int32_t y = 0; y < Y; y++) {
        omp_row_to_float(c->vol, (uint64_t)z * c->stride_z + (uint64_t)y * c->stride_y, (uint64_t)X, row);
        float *omn = xmn + (size_t)y * X, *omx = xmx + (size_t)y * X;
        for (int32_t x = 0; x < X; x++) {
            float a = row[x > 0 ? x - 1 : 0], b = row[x], d = row[x + 1 < X ? x + 1 : X - 1];
            omn[x] = fminf(fminf(a, b), d);
            omx[x] = fmaxf(fmaxf(a, b), d);
        }
    }
    for (int32_t y = 0; y < Y; y++) {
        const size_t r0 = (size_t)(y > 0 ? y - 1 : 0) * X, r1 = (size_t)y * X,
                     r2 = (size_t)(y + 1 < Y ? y + 1 : Y - 1) * X;
        for (int32_t x = 0; x < X; x++) {
            mn[r1 + x] = fminf(fminf(xmn[r0 + x], xmn[r1 + x]), xmn[r2 + x]);
            mx[r1 + x] = fmaxf(fmaxf(xmx[r0 + x], xmx[r1 + x]), xmx[r2 + x]);
        }
    }
}

ess_status omp_classify(void *ctx, uint8_t *mask, ess_classify_result *res, ess_phases *ph,
                        ess_error *err)
{
    omp_ctx *c = ctx;
    if (!c->vol || !c->table) return ess_fail(err, ESS_E_INTERNAL, "omp: classify before load_volume/set_tf");
    double t0 = omp_now_ms();
    const int32_t X = c->dims[0], Y = c->dims[1], Z = c->dims[2];
    const size_t slice = (size_t)X * Y;
    const int32_t bx = (X + BRICK - 1) / BRICK, by = (Y + BRICK - 1) / BRICK, bz = (Z + BRICK - 1) / BRICK;
    uint8_t *bricks = calloc((size_t)bx * by * bz, 1);
    if (!bricks) return ess_fail(err, ESS_E_NOMEM, "omp: out of memory for brick flags");
    uint64_t occupied = 0;
    int failed = 0;
    const int32_t chunks = (Z + Z_CHUNK - 1) / Z_CHUNK;

#pragma omp parallel reduction(+ : occupied) reduction(| : failed)
    {
        /* ring[k] holds the 3x3 min/max of slice (ring_z[k]). */
        float *buf = malloc(sizeof(float) * ((size_t)X + 2 * slice + 6 * slice));
        if (!buf) failed = 1;
#pragma omp for schedule(dynamic, 1)
        for (int32_t ch = 0; ch < chunks; ch++) {
            if (!buf) continue;
            float *row = buf, *xmn = row + X, *xmx = xmn + slice;
            float *rmn[3], *rmx[3];
            int32_t ring_z[3] = {-1, -1, -1};
            for (int k = 0; k < 3; k++) {
                rmn[k] = xmx + slice + (size_t)(2 * k) * slice;
                rmx[k] = rmn[k] + slice;
            }
            const int32_t z0 = ch * Z_CHUNK, z1 = z0 + Z_CHUNK < Z ? z0 + Z_CHUNK : Z;
            for (int32_t z = z0; z < z1; z++) {
                int32_t need[3] = {z > 0 ? z - 1 : 0, z, z + 1 < Z ? z + 1 : Z - 1};
                const float *mn3[3], *mx3[3];
                for (int j = 0; j < 3; j++) {
                    int slot = need[j] % 3;
                    if (ring_z[slot] != need[j]) {
                        slice_minmax(c, need[j], row, xmn, xmx, rmn[slot], rmx[slot]);
                        ring_z[slot] = need[j];
                    }
                    mn3[j] = rmn[slot];
                    mx3[j] = rmx[slot];
                }
                uint8_t *mrow = mask ? mask + (size_t)z * slice : NULL;
                uint8_t *brow = bricks + (size_t)(z / BRICK) * bx * by;
                for (size_t i = 0; i < slice; i++) {
                    float lo = fminf(fminf(mn3[0][i], mn3[1][i]), mn3[2][i]);
                    float hi = fmaxf(fmaxf(mx3[0][i], mx3[1][i]), mx3[2][i]);
                    /* An all-NaN neighbourhood: nothing there can be seen. */
                    int occ = lo == lo && ess_tf_range_visible(&c->lut, c->alpha_prefix, lo, hi);
                    if (mrow) mrow[i] = (uint8_t)occ;
                    if (occ) {
                        occupied++;
                        int32_t x = (int32_t)(i % (size_t)X), y = (int32_t)(i / (size_t)X);
                        brow[(y / BRICK) * bx + x / BRICK] = 1;
                    }
                }
            }
        }
        free(buf);
    }
    if (failed) {
        free(bricks);
        return ess_fail(err, ESS_E_NOMEM, "omp: out of memory for classification slices");
    }
    uint64_t nonempty = 0;
    const size_t nb = (size_t)bx * by * bz;
    for (size_t i = 0; i < nb; i++) nonempty += bricks[i];
    free(bricks);
    res->occupied_voxels = occupied;
    res->nonempty_bricks = nonempty;
    res->bricks = nb;
    ess_phases_add(ph, "classify", omp_now_ms() - t0);
    return ESS_OK;
}
