/* What one `run` measured, and writing it: stats JSON, fps CSV, summary. */
#ifndef ESSBENCH_RUN_REPORT_H
#define ESSBENCH_RUN_REPORT_H

#include "run_options.h"

typedef struct ess_run_report {
    int ok;
    const char *build_backend, *render_backend;
    int builder;                 /* k-d trees and hybrid: ess_kd_builder used, else 0 */
    uint32_t bins;
    char build_device[256], render_device[256];
    ess_classify_result occupancy;
    double classify_ms;
    ess_phases load;           /* volume into the backends */
    ess_phases build;          /* the structure's build phases */
    double build_total_ms;
    ess_grid grid;             /* borrowed view, count == 0 if none */
    int has_tree;              /* the structure is a hierarchy (even an empty one) */
    ess_hierarchy tree;        /* borrowed view of it */
    uint32_t frames;
    double *frame_ms;
    uint64_t *frame_samples;
} ess_run_report;

ess_status ess_run_report_init(ess_run_report *r, uint32_t frames, ess_error *err);
void ess_run_report_free(ess_run_report *r);

/* Writes --stats, --fps-log (atomically) or the one-line summary. */
ess_status ess_run_report_write(const ess_run_options *o, const ess_volume *vol, const ess_tf *tf,
                                const ess_run_report *r, ess_error *err);

#endif
