/* The classification rule, one definition for every backend.
 *
 * The region of voxel v is occupied iff the baked TF's alpha is > 0 somewhere
 * on [min, max] of the values in v's 3x3x3 neighbourhood (clamped at the
 * border). Trilinear sampling anywhere in v's cell reads only voxels of that
 * neighbourhood and yields a value inside their range, so a sample in an
 * unoccupied region has alpha exactly 0: skipping it cannot change the image.
 *
 * Table positions are computed in float exactly as the renderer does
 * (ess_tf_pos), so the renderer's lookup for any value in [min, max] only
 * touches entries floor(pos(min)) .. ceil(pos(max)). */
#ifndef ESSBENCH_CLASSIFY_H
#define ESSBENCH_CLASSIFY_H

#include <stdint.h>
#include "hd.h"

/* What the renderer and classifier need of a baked TF (device-copyable). */
typedef struct ess_tf_lut {
    const float *rgba;   /* entries*4 */
    uint32_t entries;
    float lo;            /* value of entry 0 */
    float inv_step;      /* (entries-1)/(hi-lo) */
} ess_tf_lut;

/* Continuous table position of value v, clamped to [0, entries-1]. */
ESS_HD float ess_tf_pos(const ess_tf_lut *t, float v)
{
    float p = (v - t->lo) * t->inv_step;
    float top = (float)(t->entries - 1u);
    p = p > 0.0f ? p : 0.0f;   /* also maps NaN to 0 */
    return p < top ? p : top;
}

/* 1 iff alpha > 0 somewhere on the value interval [vmin, vmax]. alpha_prefix
 * (optional, may be NULL) holds entries+1 running counts of entries with
 * alpha > 0, which makes the test O(1). */
ESS_HD int ess_tf_range_visible(const ess_tf_lut *t, const uint32_t *alpha_prefix,
                                float vmin, float vmax)
{
    float pa = ess_tf_pos(t, vmin);
    float pb = ess_tf_pos(t, vmax);
    uint32_t i0 = (uint32_t)pa;            /* floor: pa >= 0 */
    uint32_t i1 = (uint32_t)pb;
    if ((float)i1 < pb) i1++;              /* ceil */
    if (alpha_prefix) return alpha_prefix[i1 + 1] - alpha_prefix[i0] > 0;
    for (uint32_t i = i0; i <= i1; i++)
        if (t->rgba[4u * i + 3u] > 0.0f) return 1;
    return 0;
}

#endif
