/* Options of `essbench run`, parsed and validated before any file is read. */
#ifndef ESSBENCH_RUN_OPTIONS_H
#define ESSBENCH_RUN_OPTIONS_H

#include "essbench/backend.h"
#include "essbench/structures.h"
#include "inputs.h"

typedef struct ess_run_options {
    ess_inputs in;
    const ess_structure_info *structure;
    const char *backend;        /* render backend: omp | cuda | auto */
    const char *build_backend;  /* NULL: the render backend */
    ess_backend_config cfg;
    ess_build_params params;    /* the structure's defaults with options applied */
    int have_cell;
    uint32_t cell;
    int have_halt, have_mls, have_plane_step;   /* k-d tree options given */
    ess_kd_halt halt;
    uint32_t mls, plane_step;
    int have_brick;                /* --brick given (lbvh) */
    int builder;                   /* --builder (ess_kd_builder), 0 if not given */
    int have_bins;
    uint32_t bins;
    uint32_t brick;
    const char *dump_tree_path;    /* --dump-tree: .csv, .obj or .png */
    uint32_t width, height, frames;
    double elevation, step, ert;   /* ert > 1: off */
    const char *stats_path, *fps_path, *image_path;
    int image_every_frame;         /* image_path holds a %d */
} ess_run_options;

/* Returns ESS_OK, ESS_E_USAGE (message printed), or -1 after --help. */
int ess_run_options_parse(int argc, char **argv, ess_run_options *o);

#endif
