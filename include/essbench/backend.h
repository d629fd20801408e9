/* The plugin ABI. Each backend shared object exports one symbol,
 * essbench_backend_v1, a table of function pointers. The core treats the
 * context as opaque; a backend never parses a file, prints or exits.
 *
 * Call order: describe (any time) -> create -> load_volume -> set_tf ->
 * classify/build (any number) -> use_accel -> render (any number) -> destroy. */
#ifndef ESSBENCH_BACKEND_H
#define ESSBENCH_BACKEND_H

#include <stdint.h>
#include <string.h>
#include "camera.h"
#include "grid.h"
#include "hierarchy.h"
#include "status.h"
#include "tf.h"
#include "volume.h"

#define ESS_BACKEND_ABI_VERSION 1u
#define ESS_BACKEND_SYMBOL "essbench_backend_v1"

/* Named phase timings of one build or load, in milliseconds. */
#define ESS_MAX_PHASES 16
typedef struct ess_phases {
    int count;
    struct { char name[24]; double ms; } p[ESS_MAX_PHASES];
} ess_phases;

static inline void ess_phases_add(ess_phases *ph, const char *name, double ms)
{
    if (!ph) return;
    for (int i = 0; i < ph->count; i++)
        if (strcmp(ph->p[i].name, name) == 0) { ph->p[i].ms += ms; return; }
    if (ph->count >= ESS_MAX_PHASES) return;
    strncpy(ph->p[ph->count].name, name, sizeof ph->p[0].name - 1);
    ph->p[ph->count].name[sizeof ph->p[0].name - 1] = '\0';
    ph->p[ph->count].ms = ms;
    ph->count++;
}

typedef enum ess_structure_kind {
    ESS_STRUCT_NAIVE,
    ESS_STRUCT_GRID,
    ESS_STRUCT_KD,
    ESS_STRUCT_LBVH,
    ESS_STRUCT_HYBRID
} ess_structure_kind;

typedef enum ess_filter { ESS_FILTER_SW = 0, ESS_FILTER_HW = 1 } ess_filter;

typedef struct ess_device_info {
    int available;
    char name[256];       /* e.g. "CPU: 2 threads" or "NVIDIA H100 (cc 9.0, 80 GiB)" */
    char reason[512];     /* why not, when unavailable */
} ess_device_info;

typedef struct ess_backend_config {
    int threads;          /* 0: backend default (all cores) */
    int device;           /* GPU index */
    ess_filter filter;    /* GPU sampling; the CPU always samples in software */
    int will_render;      /* 0: this context only builds (skip render-only copies) */
} ess_backend_config;

/* k-d tree halting (paper §4.3): shallow = split while the node's volume is
 * above 10 % of the root's; deep = split while it is above 8^3. */
typedef enum ess_kd_halt { ESS_HALT_SHALLOW, ESS_HALT_DEEP } ess_kd_halt;

/* Who builds a k-d tree (and the tree of a hybrid). sweep: every plane on
 * the --plane-step lattice, from SVTs (paper §3.2.1; OpenMP only). binned:
 * the paper's GPU algorithm (§3.2.2), planes on the 8^3 macro-cell raster,
 * --bins per axis, recursion on the host. parallel: the same trees as
 * binned, built breadth first, a level at a time. DEFAULT is resolved by
 * the core before build(): parallel on cuda, sweep elsewhere. */
typedef enum ess_kd_builder {
    ESS_KD_BUILDER_DEFAULT = 0,
    ESS_KD_BUILDER_SWEEP,
    ESS_KD_BUILDER_BINNED,
    ESS_KD_BUILDER_PARALLEL
} ess_kd_builder;

static inline const char *ess_kd_builder_name(int b)
{
    return b == ESS_KD_BUILDER_SWEEP ? "sweep" : b == ESS_KD_BUILDER_BINNED ? "binned"
         : b == ESS_KD_BUILDER_PARALLEL ? "parallel" : "default";
}

typedef struct ess_build_params {
    ess_structure_kind kind;
    uint32_t cell;        /* macro-cell edge of grid and hybrid */
    ess_kd_halt halt;     /* kd, hybrid */
    uint32_t mls;         /* kd: max leaf size m (a leaf above m^3 is split in the middle); 0 = none */
    uint32_t plane_step;  /* kd: candidate plane spacing in voxels (sweep builder) */
    uint32_t brick;       /* lbvh: leaf brick edge */
    uint32_t bins;        /* kd, binned and parallel builders: bins per axis, 2..255 */
    int builder;          /* ess_kd_builder; DEFAULT never reaches a backend */
} ess_build_params;

/* A built structure in host memory, backend-neutral: any backend can render
 * what any backend built. */
typedef struct ess_accel {
    ess_structure_kind kind;
    ess_grid grid;          /* GRID, HYBRID */
    ess_hierarchy tree;     /* KD, LBVH, HYBRID */
} ess_accel;

static inline void ess_accel_free(ess_accel *a)
{
    ess_grid_free(&a->grid);
    ess_hierarchy_free(&a->tree);
}

typedef struct ess_classify_result {
    uint64_t occupied_voxels;
    uint64_t nonempty_bricks;   /* 8^3 bricks holding an occupied region */
    uint64_t bricks;
} ess_classify_result;

typedef struct ess_render_params {
    float step;           /* sample spacing in world units (voxels of the finest axis) */
    float ert;            /* stop at accumulated alpha >= ert; > 1 means off */
} ess_render_params;

typedef struct ess_frame_result {
    double ms;            /* the render itself, timed by the backend (CUDA events on GPU) */
    uint64_t samples;     /* samples evaluated (trilinear fetch + TF lookup) */
} ess_frame_result;

typedef struct ess_backend_v1 {
    uint32_t abi_version;     /* ESS_BACKEND_ABI_VERSION */
    uint32_t struct_size;     /* sizeof(ess_backend_v1) */
    const char *name;         /* "omp", "cuda" */

    /* Fills info; never fails. info->available == 0 comes with a reason. */
    void (*describe)(int device, ess_device_info *info);

    ess_status (*create)(const ess_backend_config *cfg, void **ctx, ess_device_info *info,
                         ess_error *err);
    void (*destroy)(void *ctx);

    /* Takes the volume into the backend's memory ("upload" phase). The
     * ess_volume must outlive the context. */
    ess_status (*load_volume)(void *ctx, const ess_volume *vol, ess_phases *ph, ess_error *err);
    ess_status (*set_tf)(void *ctx, const ess_tf *tf, ess_error *err);

    /* The 27-neighbourhood occupancy; mask (optional, voxels bytes of 0/1,
     * x fastest) receives it in host memory. */
    ess_status (*classify)(void *ctx, uint8_t *mask, ess_classify_result *res, ess_phases *ph,
                           ess_error *err);

    ess_status (*build)(void *ctx, const ess_build_params *params, ess_accel *out,
                        ess_phases *ph, ess_error *err);

    /* Makes accel (built by any backend, or NULL/naive) the structure render
     * traverses; it must stay alive while rendering. */
    ess_status (*use_accel)(void *ctx, const ess_accel *accel, ess_phases *ph, ess_error *err);

    /* One frame; rgba (optional, width*height*4 floats, premultiplied)
     * receives the image. */
    ess_status (*render)(void *ctx, const ess_camera *cam, const ess_render_params *rp,
                         float *rgba, ess_frame_result *res, ess_error *err);
} ess_backend_v1;

#endif
