/* essbench run: inputs -> classify -> build (backend B) -> render orbit
 * (backend B') -> stats, fps log, images. Outputs appear only complete. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>

#include "cli.h"
#include "commands.h"
#include "essbench/image.h"
#include "essbench/outfile.h"
#include "essbench/treedump.h"
#include "progress.h"
#include "run_options.h"
#include "run_report.h"
#include "session.h"

/* Frame i's image name: the pattern with %d replaced, or the name itself. */
static void frame_name(const ess_run_options *o, uint32_t frame, char *out, size_t len)
{
    if (o->image_every_frame) {
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wformat-nonliteral"
        snprintf(out, len, o->image_path, (int)frame);
#pragma GCC diagnostic pop
    } else {
        snprintf(out, len, "%s", o->image_path);
    }
}

/* keep0 (optional, unallocated) receives frame 0's image: what a PNG tree
 * dump draws on. */
static ess_status render_orbit(const ess_run_options *o, const ess_volume *vol, ess_session *rs,
                               ess_run_report *rep, ess_image *keep0, ess_error *err)
{
    ess_render_params rp = {(float)o->step, (float)o->ert};
    ess_image img = {0, 0, NULL};
    ess_status st = ess_image_alloc(&img, o->width, o->height, err);
    if (st) return st;
    ess_camera cam;
    ess_frame_result fr;
    /* Warm-up: caches, lazy device setup, page faults; not timed. */
    ess_camera_orbit(&cam, vol->dims, vol->spacing, o->width, o->height, 0, o->frames, o->elevation);
    st = rs->be->render(rs->ctx, &cam, &rp, NULL, &fr, err);
    ess_progress_begin("render");
    for (uint32_t f = 0; !st && f < o->frames; f++) {
        int want_image = o->image_path && (o->image_every_frame || f == 0);
        int keep = keep0 && f == 0;
        ess_camera_orbit(&cam, vol->dims, vol->spacing, o->width, o->height, f, o->frames, o->elevation);
        st = rs->be->render(rs->ctx, &cam, &rp, want_image || keep ? img.rgba : NULL, &fr, err);
        if (st) break;
        if (keep) {
            /* copied outside the timed render */
            st = ess_image_alloc(keep0, img.width, img.height, err);
            if (st) break;
            memcpy(keep0->rgba, img.rgba, (size_t)img.width * img.height * 4 * sizeof(float));
        }
        rep->frame_ms[f] = fr.ms;
        rep->frame_samples[f] = fr.samples;
        if (want_image) {
            char name[4200];
            frame_name(o, f, name, sizeof name);
            st = ess_image_write(name, &img, err);
        }
        ess_progress_step(f + 1, o->frames);
    }
    ess_progress_end();
    ess_image_free(&img);
    return st;
}

static ess_status run(const ess_run_options *o, ess_volume *vol, ess_tf *tf, ess_run_report *rep,
                      ess_error *err)
{
    /* Ray lengths in samples must fit the 32-bit lattice index. */
    double diag = 0.0, smin = fmin(vol->spacing[0], fmin(vol->spacing[1], vol->spacing[2]));
    for (int a = 0; a < 3; a++) {
        double e = (double)vol->dims[a] * vol->spacing[a] / smin;
        diag += e * e;
    }
    if (sqrt(diag) / o->step > 1e9)
        return ess_fail(err, ESS_E_USAGE, "--step %g: more than 1e9 samples per ray through this volume", o->step);

    ess_session bs = {0}, rs = {0};
    ess_backend_config bcfg = o->cfg, rcfg = o->cfg;
    const char *build_name = o->build_backend ? o->build_backend : o->backend;
    int same = !o->build_backend || !strcmp(o->build_backend, o->backend);
    bcfg.will_render = same;
    rcfg.will_render = 1;
    ess_accel accel;
    memset(&accel, 0, sizeof accel);
    ess_status st = ess_session_open(&bs, build_name, &bcfg, vol, tf, &rep->load, err);
    if (st) return st;
    rep->build_backend = bs.be->name;
    snprintf(rep->build_device, sizeof rep->build_device, "%s", bs.info.name);
    if (same) {
        rs = bs;
    } else {
        st = ess_session_open(&rs, o->backend, &rcfg, vol, tf, &rep->load, err);
        if (st) goto done;
    }
    rep->render_backend = rs.be->name;
    snprintf(rep->render_device, sizeof rep->render_device, "%s", rs.info.name);

    /* Occupancy for the report; a structure's own classification (trees)
     * is part of its build and timed there. */
    ess_phases cph = {0};
    double tc = ess_now_ms();
    st = bs.be->classify(bs.ctx, NULL, &rep->occupancy, &cph, err);
    rep->classify_ms = cph.count ? cph.p[0].ms : ess_now_ms() - tc;
    if (st) goto done;
    ess_build_params bp = o->params;
    if ((bp.kind == ESS_STRUCT_KD || bp.kind == ESS_STRUCT_HYBRID) && bp.builder == ESS_KD_BUILDER_DEFAULT)
        bp.builder = !strcmp(bs.be->name, "cuda") ? ESS_KD_BUILDER_PARALLEL : ESS_KD_BUILDER_SWEEP;
    rep->builder = bp.builder;
    rep->bins = bp.bins;
    ess_progress_begin("build");
    double tb = ess_now_ms();
    st = bs.be->build(bs.ctx, &bp, &accel, &rep->build, err);
    rep->build_total_ms = ess_now_ms() - tb;
    ess_progress_end();
    if (st) goto done;
    if (accel.kind == ESS_STRUCT_GRID || accel.kind == ESS_STRUCT_HYBRID) rep->grid = accel.grid;
    if (accel.kind == ESS_STRUCT_KD || accel.kind == ESS_STRUCT_LBVH || accel.kind == ESS_STRUCT_HYBRID) {
        rep->has_tree = 1;
        rep->tree = accel.tree;
    }
    /* Handing the structure to a different renderer is part of its build. */
    double tu = ess_now_ms();
    st = rs.be->use_accel(rs.ctx, &accel, same ? &rep->load : &rep->build, err);
    if (!same) rep->build_total_ms += ess_now_ms() - tu;
    if (st) goto done;
    {
        const char *dump = o->dump_tree_path;
        size_t dl = dump ? strlen(dump) : 0;
        int png = dl > 4 && strcasecmp(dump + dl - 4, ".png") == 0;
        ess_image frame0 = {0, 0, NULL};
        st = render_orbit(o, vol, &rs, rep, png ? &frame0 : NULL, err);
        if (!st && dump) {
            ess_camera cam0;
            ess_camera_orbit(&cam0, vol->dims, vol->spacing, o->width, o->height, 0, o->frames, o->elevation);
            st = ess_tree_dump(dump, &accel.tree, vol->spacing, &frame0, &cam0, err);
        }
        ess_image_free(&frame0);
    }
done:
    if (!st) {
        rep->ok = 1;
        st = ess_run_report_write(o, vol, tf, rep, err);
    }
    rep->grid.range = NULL; /* owned by accel */
    rep->grid.visible = NULL;
    rep->tree.nodes = NULL;
    rep->tree.count = 0;
    if (!same) ess_session_close(&rs);
    ess_session_close(&bs);
    ess_accel_free(&accel);
    return st;
}

int ess_cmd_run(int argc, char **argv)
{
    ess_run_options o;
    int r = ess_run_options_parse(argc, argv, &o);
    if (r < 0) return 0; /* --help */
    if (r) return r;
    ess_error err;
    ess_volume vol;
    ess_tf tf;
    memset(&tf, 0, sizeof tf);
    ess_status st = ess_inputs_open(&o.in, &vol, &tf, &err);
    if (st) return ess_report("run", st, &err);
    ess_run_report rep;
    st = ess_run_report_init(&rep, o.frames, &err);
    if (!st) st = run(&o, &vol, &tf, &rep, &err);
    ess_run_report_free(&rep);
    ess_tf_free(&tf);
    ess_volume_close(&vol);
    return ess_report("run", st, &err);
}
