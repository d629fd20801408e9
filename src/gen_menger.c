/* Menger sponge at any size and level.
 *
 * Level l removes the points whose l-th base-3 digit is 1 on two or more axes
 * (the middle cross of every remaining cube). A voxel is sampled at its centre,
 * so one bit mask per axis coordinate ("digit l is 1") decides every voxel:
 * solid iff no two of the three masks share a bit. Integer arithmetic keeps
 * the digits exact for every size, power of 3 or not. */
#include "essbench/gen.h"

#include <stdlib.h>
#include <string.h>

uint32_t ess_gen_menger_default_level(uint32_t n)
{
    uint32_t level = 0;
    uint64_t p = 3;
    while (p <= n && level < ESS_GEN_MENGER_MAX_LEVEL) {
        level++;
        p *= 3;
    }
    return level;
}

/* Bit l-1 set iff base-3 digit l of the centre (2i+1)/(2n) is 1.
 * (2i+1)*3^20 < 2^17 * 3.5e9 < 2^64, so the product is exact. */
static uint32_t digit_mask(uint64_t i, uint32_t n, uint32_t level)
{
    uint32_t m = 0;
    uint64_t p = 1;
    for (uint32_t l = 1; l <= level; l++) {
        p *= 3;
        uint64_t d = ((2 * i + 1) * p / (2 * (uint64_t)n)) % 3;
        if (d == 1) m |= 1u << (l - 1);
    }
    return m;
}

ess_status ess_gen_menger_slab(uint32_t n, uint32_t level, ess_voxel_type type, uint32_t z0,
                               uint32_t nz, void *out, ess_error *err)
{
    if (level > ESS_GEN_MENGER_MAX_LEVEL)
        return ess_fail(err, ESS_E_USAGE, "menger level %u is above the maximum %u", level,
                        ESS_GEN_MENGER_MAX_LEVEL);
    if (type != ESS_VOXEL_U8 && type != ESS_VOXEL_F32)
        return ess_fail(err, ESS_E_USAGE, "menger: only uint8 and float32 are generated");
    uint32_t *mask = malloc((size_t)n * sizeof *mask);
    if (!mask) return ess_fail(err, ESS_E_NOMEM, "menger: out of memory for %u masks", n);
    for (uint32_t i = 0; i < n; i++) mask[i] = digit_mask(i, n, level);

    const size_t plane = (size_t)n * n;
    #pragma omp parallel for schedule(dynamic, 1)
    for (int64_t zz = 0; zz < (int64_t)nz; zz++) {
        const uint32_t mz = mask[z0 + (uint32_t)zz];
        for (uint32_t y = 0; y < n; y++) {
            const uint32_t my = mask[y];
            const uint32_t both = my & mz, any = my | mz;
            const size_t row = (size_t)zz * plane + (size_t)y * n;
            if (type == ESS_VOXEL_F32) {
                float *o = (float *)out + row;
                if (both) {   /* removed on the y and z axes: the whole row */
                    memset(o, 0, (size_t)n * sizeof *o);
                    continue;
                }
                for (uint32_t x = 0; x < n; x++) o[x] = (mask[x] & any) ? 0.0f : 1.0f;
            } else {
                uint8_t *o = (uint8_t *)out + row;
                if (both) {
                    memset(o, 0, n);
                    continue;
                }
                for (uint32_t x = 0; x < n; x++) o[x] = (mask[x] & any) ? 0 : 255;
            }
        }
    }
    free(mask);
    return ESS_OK;
}
