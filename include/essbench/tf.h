/* Transfer functions, baked into one RGBA table that the renderer and the
 * classifier of every backend share. */
#ifndef ESSBENCH_TF_H
#define ESSBENCH_TF_H

#include <stdint.h>
#include "status.h"
#include "classify.h"

#define ESS_TF_MIN_ENTRIES 4096u
#define ESS_TF_MAX_ENTRIES (1u << 20)

/* One control point: a value in data units and straight (not premultiplied)
 * RGBA in [0,1]; alpha is opacity per one-voxel step. */
typedef struct ess_tf_point {
    double value;
    float rgba[4];
} ess_tf_point;

/* The baked table: entry i sits at value lo + i*(hi-lo)/(entries-1); lookups
 * are linear between entries and clamp outside [lo, hi]. */
typedef struct ess_tf {
    char path[4096];
    double lo, hi;        /* hi > lo always (a degenerate domain is widened) */
    uint32_t entries;     /* >= ESS_TF_MIN_ENTRIES */
    float *rgba;          /* entries*4 floats, straight colour */
    uint32_t points;      /* control points in the source file */
} ess_tf;

/* Loads .tf (native), .1dt (ImageVis3D) or .json (ParaView preset), chosen by
 * extension. value_lo/value_hi: the volume's value range, used by .1dt (and
 * replaced by *range_override when that is non-NULL, i.e. --tf-range).
 * Errors: ESS_E_INPUT naming the file and line. */
ess_status ess_tf_load(const char *path, double value_lo, double value_hi,
                       const double *range_override, ess_tf *tf, ess_error *err);

/* Bakes n >= 2 control points with strictly increasing values into a table
 * over [points[0].value, points[n-1].value]. The entry count is at least
 * ESS_TF_MIN_ENTRIES, more (up to ESS_TF_MAX_ENTRIES) when control points are
 * closer than two entries; each entry's alpha is the TF's alpha there,
 * raised to the alpha of any control point within half a table step, so
 * that a narrow peak between two table positions is never lost while a
 * transparent stretch stays exactly transparent up to its last entry. */
ess_status ess_tf_bake(const ess_tf_point *points, uint32_t n, ess_tf *tf, ess_error *err);

void ess_tf_free(ess_tf *tf);

/* The view of a baked table that the classifier and renderers use. lo and
 * inv_step are rounded to float once, here, so every backend computes the
 * same table positions (ess_tf_pos). */
static inline ess_tf_lut ess_tf_lut_of(const ess_tf *tf)
{
    ess_tf_lut l;
    l.rgba = tf->rgba;
    l.entries = tf->entries;
    l.lo = (float)tf->lo;
    l.inv_step = (float)((double)(tf->entries - 1u) / (tf->hi - tf->lo));
    return l;
}

/* Individual parsers (exposed for tests): each fills points/n (malloc'd). */
ess_status ess_tf_parse_native(const char *path, ess_tf_point **points, uint32_t *n, ess_error *err);
ess_status ess_tf_parse_1dt(const char *path, double lo, double hi, ess_tf_point **points,
                            uint32_t *n, ess_error *err);
ess_status ess_tf_parse_paraview(const char *path, ess_tf_point **points, uint32_t *n,
                                 ess_error *err);

#endif
