/* The outputs of `run`. Frame statistics are over the timed frames only
 * (the warm-up frame is excluded). */
#include "run_report.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "essbench/outfile.h"
#include "essbench/stats.h"
#include "essbench/tree_stats.h"

ess_status ess_run_report_init(ess_run_report *r, uint32_t frames, ess_error *err)
{
    memset(r, 0, sizeof *r);
    r->frames = frames;
    r->frame_ms = calloc(frames, sizeof *r->frame_ms);
    r->frame_samples = calloc(frames, sizeof *r->frame_samples);
    if (!r->frame_ms || !r->frame_samples) {
        ess_run_report_free(r);
        return ess_fail(err, ESS_E_NOMEM, "out of memory for %u frame records", frames);
    }
    return ESS_OK;
}

void ess_run_report_free(ess_run_report *r)
{
    free(r->frame_ms);
    free(r->frame_samples);
    r->frame_ms = NULL;
    r->frame_samples = NULL;
}

static int cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

typedef struct frame_summary {
    double mean, median, min, max, fps_mean, samples_mean;
} frame_summary;

static frame_summary summarize(const ess_run_report *r)
{
    frame_summary s = {0, 0, INFINITY, 0, 0, 0};
    double *sorted = malloc(r->frames * sizeof *sorted);
    double samples = 0.0;
    for (uint32_t i = 0; i < r->frames; i++) {
        s.mean += r->frame_ms[i];
        s.min = fmin(s.min, r->frame_ms[i]);
        s.max = fmax(s.max, r->frame_ms[i]);
        samples += (double)r->frame_samples[i];
        if (sorted) sorted[i] = r->frame_ms[i];
    }
    s.mean /= r->frames;
    s.samples_mean = samples / r->frames;
    if (sorted) {
        qsort(sorted, r->frames, sizeof *sorted, cmp_double);
        s.median = r->frames % 2 ? sorted[r->frames / 2]
                                 : 0.5 * (sorted[r->frames / 2 - 1] + sorted[r->frames / 2]);
        free(sorted);
    }
    s.fps_mean = s.mean > 0 ? 1000.0 / s.mean : 0.0;
    return s;
}

static void phases_json(ess_json *j, const char *key, const ess_phases *ph)
{
    ess_json_object_begin(j, key);
    for (int i = 0; i < ph->count; i++) ess_json_number(j, ph->p[i].name, ph->p[i].ms);
    ess_json_object_end(j);
}

static void write_stats(FILE *fp, const ess_run_options *o, const ess_volume *vol, const ess_tf *tf,
                        const ess_run_report *r, const ess_tree_stats *ts)
{
    frame_summary s = summarize(r);
    ess_json j;
    ess_json_init(&j, fp);
    ess_json_object_begin(&j, NULL);
    ess_json_uint(&j, "version", 1);
    ess_json_string(&j, "essbench", ESS_VERSION);
    ess_json_object_begin(&j, "volume");
    ess_json_string(&j, "path", vol->path);
    ess_json_array_begin(&j, "dims");
    for (int a = 0; a < 3; a++) ess_json_uint(&j, NULL, vol->dims[a]);
    ess_json_array_end(&j);
    ess_json_string(&j, "type", ess_voxel_type_name(vol->type));
    ess_json_array_begin(&j, "spacing");
    for (int a = 0; a < 3; a++) ess_json_number(&j, NULL, vol->spacing[a]);
    ess_json_array_end(&j);
    ess_json_array_begin(&j, "value_range");
    ess_json_number(&j, NULL, vol->value_min);
    ess_json_number(&j, NULL, vol->value_max);
    ess_json_array_end(&j);
    ess_json_uint(&j, "nonfinite", vol->nonfinite);
    ess_json_object_end(&j);
    ess_json_object_begin(&j, "tf");
    ess_json_string(&j, "path", tf->path);
    ess_json_uint(&j, "entries", tf->entries);
    ess_json_array_begin(&j, "domain");
    ess_json_number(&j, NULL, tf->lo);
    ess_json_number(&j, NULL, tf->hi);
    ess_json_array_end(&j);
    ess_json_object_end(&j);
    ess_json_string(&j, "structure", o->structure->name);
    ess_json_string(&j, "build_backend", r->build_backend);
    ess_json_string(&j, "render_backend", r->render_backend);
    ess_json_string(&j, "device", r->render_device);
    ess_json_string(&j, "build_device", r->build_device);
    ess_json_number(&j, "occupied_fraction", (double)r->occupancy.occupied_voxels / (double)vol->voxels);
    ess_json_uint(&j, "occupied_voxels", r->occupancy.occupied_voxels);
    ess_json_uint(&j, "nonempty_bricks", r->occupancy.nonempty_bricks);
    ess_json_number(&j, "classify_ms", r->classify_ms);
    phases_json(&j, "load_ms", &r->load);
    ess_json_object_begin(&j, "build");
    ess_json_number(&j, "total_ms", r->build_total_ms);
    phases_json(&j, "phases_ms", &r->build);
    ess_json_object_end(&j);
    if (r->grid.count) {
        ess_json_object_begin(&j, "grid");
        ess_json_uint(&j, "cells", r->grid.count);
        ess_json_array_begin(&j, "cells_xyz");
        for (int a = 0; a < 3; a++) ess_json_uint(&j, NULL, r->grid.cells[a]);
        ess_json_array_end(&j);
        ess_json_uint(&j, "cell_size", r->grid.cell);
        ess_json_uint(&j, "occupied_cells", r->grid.visible_count);
        ess_json_object_end(&j);
    }
    if (r->has_tree) {
        ess_json_object_begin(&j, "tree");
        if (r->builder) {
            ess_json_string(&j, "builder", ess_kd_builder_name(r->builder));
            if (r->builder != ESS_KD_BUILDER_SWEEP) ess_json_uint(&j, "bins", r->bins);
        }
        ess_json_uint(&j, "nodes", ts->nodes);
        ess_json_uint(&j, "leaves", ts->leaves);
        ess_json_uint(&j, "height", ts->height);
        ess_json_uint(&j, "leaf_voxels", ts->leaf_voxels);
        ess_json_uint(&j, "occupied_voxels", ts->occupied_voxels);
        ess_json_uint(&j, "bytes", ts->bytes);
        ess_json_object_end(&j);
    }
    ess_json_object_begin(&j, "render");
    ess_json_uint(&j, "width", o->width);
    ess_json_uint(&j, "height", o->height);
    ess_json_uint(&j, "frames", r->frames);
    ess_json_number(&j, "step", o->step);
    if (o->ert <= 1.0) ess_json_number(&j, "ert", o->ert);
    else ess_json_null(&j, "ert");
    ess_json_number(&j, "elevation", o->elevation);
    ess_json_string(&j, "filter", strcmp(r->render_backend, "omp") == 0 ? "sw"
                                  : o->cfg.filter == ESS_FILTER_SW ? "sw" : "hw");
    ess_json_number(&j, "ms_mean", s.mean);
    ess_json_number(&j, "ms_median", s.median);
    ess_json_number(&j, "ms_min", s.min);
    ess_json_number(&j, "ms_max", s.max);
    ess_json_number(&j, "fps_mean", s.fps_mean);
    ess_json_number(&j, "samples_per_frame", s.samples_mean);
    ess_json_object_end(&j);
    ess_json_object_end(&j);
}

static void write_fps(FILE *fp, const ess_run_report *r)
{
    fputs("frame,azimuth_deg,ms,fps,samples\n", fp);
    for (uint32_t i = 0; i < r->frames; i++)
        fprintf(fp, "%u,%.6g,%.6f,%.4f,%llu\n", i, 360.0 * i / r->frames, r->frame_ms[i],
                r->frame_ms[i] > 0 ? 1000.0 / r->frame_ms[i] : 0.0, (unsigned long long)r->frame_samples[i]);
}

ess_status ess_run_report_write(const ess_run_options *o, const ess_volume *vol, const ess_tf *tf,
                                const ess_run_report *r, ess_error *err)
{
    ess_outfile out;
    ess_status st;
    ess_tree_stats ts;
    memset(&ts, 0, sizeof ts);
    if (r->has_tree && (st = ess_tree_stats_compute(&r->tree, r->occupancy.occupied_voxels, &ts, err))) return st;
    if (o->fps_path) {
        if ((st = ess_outfile_begin(&out, o->fps_path, 1, err))) return st;
        write_fps(out.fp, r);
        if ((st = ess_outfile_commit(&out, err))) return st;
    }
    if (o->stats_path) {
        if ((st = ess_outfile_begin(&out, o->stats_path, 1, err))) return st;
        write_stats(out.fp, o, vol, tf, r, &ts);
        if ((st = ess_outfile_commit(&out, err))) return st;
    } else {
        frame_summary s = summarize(r);
        char tree[96] = "";
        if (r->has_tree)
            snprintf(tree, sizeof tree, " nodes=%llu height=%llu", (unsigned long long)ts.nodes,
                     (unsigned long long)ts.height);
        printf("structure=%s build_backend=%s render_backend=%s build_ms=%.3f%s fps=%.2f ms_mean=%.3f "
               "samples_per_frame=%.0f occupied_fraction=%.6f\n",
               o->structure->name, r->build_backend, r->render_backend, r->build_total_ms, tree, s.fps_mean, s.mean,
               s.samples_mean, (double)r->occupancy.occupied_voxels / (double)vol->voxels);
    }
    return ESS_OK;
}
