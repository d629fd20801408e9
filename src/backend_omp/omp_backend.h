/* Private state of the OpenMP backend, shared by its files. */
#ifndef ESS_OMP_BACKEND_H
#define ESS_OMP_BACKEND_H

#include <stdint.h>

#include "essbench/backend.h"
#include "essbench/classify.h"

typedef struct omp_ctx {
    int threads;
    int will_render;               /* keep a float copy of the volume for sampling */
    const ess_volume *vol;
    int32_t dims[3];
    uint64_t stride_y, stride_z;   /* voxels per row, per slice */
    const void *sample_data;       /* what the renderer samples: the volume itself, or */
    ess_voxel_type sample_type;    /* ... for float64 a float32 copy (voxels) */
    float *voxels;
    float *table;                  /* baked TF, entries*4 */
    uint32_t *alpha_prefix;        /* entries+1 running counts of alpha > 0 */
    ess_tf_lut lut;
    const ess_accel *accel;        /* what render traverses; NULL = naive */
} omp_ctx;

/* Converts one row of n voxels starting at linear index i to float. */
void omp_row_to_float(const ess_volume *vol, uint64_t i, uint64_t n, float *out);

ess_status omp_ensure_voxels(omp_ctx *c, ess_phases *ph, ess_error *err);
ess_status omp_load_volume(void *ctx, const ess_volume *vol, ess_phases *ph, ess_error *err);
ess_status omp_set_tf(void *ctx, const ess_tf *tf, ess_error *err);
ess_status omp_classify(void *ctx, uint8_t *mask, ess_classify_result *res, ess_phases *ph,
                        ess_error *err);
/* The classification of omp_classify at any brick edge: flags (one byte per
 * brick of edge `brick`, x fastest, clipped at the volume's far faces) is set
 * iff the brick holds an occupied voxel region. mask and occupied optional;
 * with neither, a brick is done at its first occupied voxel (the fastest
 * form, the LBVH's). */
ess_status omp_classify_bricks(omp_ctx *c, uint32_t brick, uint8_t *mask, uint8_t *flags, uint64_t *occupied,
                               ess_error *err);
/* The LBVH over the non-empty bricks (lbvh.c). */
ess_status omp_lbvh_build(omp_ctx *c, const ess_build_params *p, ess_hierarchy *tree, ess_phases *ph,
                          ess_error *err);
ess_status omp_grid_build(omp_ctx *c, uint32_t cell, ess_grid *grid, ess_phases *ph, ess_error *err);
void omp_grid_remap(const omp_ctx *c, ess_grid *grid);
ess_status omp_render(void *ctx, const ess_camera *cam, const ess_render_params *rp, float *rgba,
                      ess_frame_result *res, ess_error *err);

double omp_now_ms(void);

#endif
