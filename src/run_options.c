/* Parsing `essbench run`: every malformed or out-of-range value is exit 1
 * with the option named, before any input is opened. */
#include "run_options.h"

#include <getopt.h>
#include <stdio.h>
#include <string.h>
#include <strings.h>

#include "cli.h"
#include "essbench/image.h"

static const char *const help =
    "usage: essbench run --volume FILE --tf FILE [options]\n"
    "\n"
    "Builds an empty-space-skipping structure, renders a rotating orthographic orbit\n"
    "(frame i of F at azimuth 360*i/F around y; one untimed warm-up frame first) and\n"
    "reports build time, frame times and samples. Without --stats a one-line summary\n"
    "goes to stdout.\n"
    "\n" ESS_INPUT_HELP
    "structure and backend:\n"
    "  --structure S      naive | grid | kd-shallow | kd-mls32 | kd-mls128 | kd | lbvh\n"
    "                     | hybrid (default grid); --list-structures lists them\n"
    "  --cell C           macro-cell edge in voxels of grid and hybrid (default 16)\n"
    "  --halt H           k-d trees: shallow (leaf below 10% of the root's volume)\n"
    "                     or deep (leaf at <= 8^3 voxels); default: the structure's\n"
    "  --mls M            k-d trees: max leaf size, a leaf the cost function makes\n"
    "                     above M^3 voxels is split in the middle; 0..2048, 0 = none\n"
    "  --plane-step G     k-d trees, sweep builder: candidate planes (and the max-\n"
    "                     leaf-size cuts) on multiples of G voxels (1..4096, default 1)\n"
    "  --builder B        k-d trees and hybrid: sweep (every plane, SVTs; omp only),\n"
    "                     binned (the paper's GPU builder: planes on the 8^3 macro-\n"
    "                     cell raster, host recursion) or parallel (the same trees\n"
    "                     as binned, a level at a time); default: parallel when\n"
    "                     building on cuda, else sweep\n"
    "  --bins N           binned and parallel builders: N bins per axis, candidate\n"
    "                     planes at their boundaries (2..255, default 4); N above a\n"
    "                     node's raster planes tries every one\n"
    "  --brick B          lbvh: leaf brick edge in voxels (1..256, default 8)\n"
    "  --backend B        render backend: omp | cuda | auto (default auto: cuda if\n"
    "                     available, else omp); an explicit backend that cannot run\n"
    "                     is an error (exit 3)\n"
    "  --build-backend B  build on another backend than the one that renders\n"
    "  --threads N        CPU threads (default: all cores)\n"
    "  --device N         GPU index (default 0)\n"
    "  --filter hw|sw     GPU sampling: hardware trilinear (9-bit weights, default)\n"
    "                     or software trilinear with the CPU's arithmetic\n"
    "rendering:\n"
    "  --size WxH         image size, 1..16384 each (default 1024x1024)\n"
    "  --frames F         frames of the orbit (default 36)\n"
    "  --elevation DEG    camera elevation in degrees, -90..90 (default 0)\n"
    "  --step DT          sample spacing in voxels (default 0.5); opacity is corrected\n"
    "                     against a 1-voxel reference step\n"
    "  --ert A            early ray termination once opacity >= A, 0 < A <= 1\n"
    "                     (default off)\n"
    "outputs (each written to a temporary file and renamed into place):\n"
    "  --stats FILE.json  build, tree and render statistics\n"
    "  --fps-log FILE.csv per-frame log: frame,azimuth_deg,ms,fps,samples\n"
    "  --image FILE       frame 0 as .png (8-bit RGBA: RGB over black, A = opacity)\n"
    "                     or .exr (float RGBA); a %d in the name writes every frame\n"
    "  --dump-tree FILE   tree structures: .csv (one row per node: id,parent,depth,\n"
    "                     leaf,x0,y0,z0,x1,y1,z1, half-open voxel boxes), .obj (the\n"
    "                     leaf boxes' edges in world coordinates) or .png (frame 0\n"
    "                     with the leaf boxes' edges drawn over it)\n";

static int has_ext(const char *path, const char *ext)
{
    size_t n = strlen(path), e = strlen(ext);
    return n > e && strcasecmp(path + n - e, ext) == 0;
}

/* At most one %d and no other conversion: the name is used as a format. */
static int image_pattern(const char *path, int *every)
{
    int count = 0;
    for (const char *p = strchr(path, '%'); p; p = strchr(p + 2, '%')) {
        if (p[1] != 'd') return -1;
        count++;
    }
    if (count > 1) return -1;
    *every = count;
    return 0;
}

static int valid_backend(const char *b)
{
    return !strcmp(b, "omp") || !strcmp(b, "cuda") || !strcmp(b, "auto");
}

int ess_run_options_parse(int argc, char **argv, ess_run_options *o)
{
    enum { O_STRUCTURE = ESS_OPT_INPUTS_END, O_BACKEND, O_BUILD_BACKEND, O_THREADS, O_DEVICE, O_FILTER,
           O_CELL, O_SIZE, O_FRAMES, O_ELEVATION, O_STEP, O_ERT, O_STATS, O_FPS, O_IMAGE,
           O_HALT, O_MLS, O_PLANE_STEP, O_DUMP_TREE, O_BRICK, O_BUILDER, O_BINS };
    static const struct option opts[] = {
        ESS_INPUT_LONG_OPTIONS,
        {"structure", required_argument, 0, O_STRUCTURE},
        {"backend", required_argument, 0, O_BACKEND},
        {"build-backend", required_argument, 0, O_BUILD_BACKEND},
        {"threads", required_argument, 0, O_THREADS},
        {"device", required_argument, 0, O_DEVICE},
        {"filter", required_argument, 0, O_FILTER},
        {"cell", required_argument, 0, O_CELL},
        {"size", required_argument, 0, O_SIZE},
        {"frames", required_argument, 0, O_FRAMES},
        {"elevation", required_argument, 0, O_ELEVATION},
        {"step", required_argument, 0, O_STEP},
        {"ert", required_argument, 0, O_ERT},
        {"stats", required_argument, 0, O_STATS},
        {"fps-log", required_argument, 0, O_FPS},
        {"image", required_argument, 0, O_IMAGE},
        {"halt", required_argument, 0, O_HALT},
        {"mls", required_argument, 0, O_MLS},
        {"plane-step", required_argument, 0, O_PLANE_STEP},
        {"dump-tree", required_argument, 0, O_DUMP_TREE},
        {"brick", required_argument, 0, O_BRICK},
        {"builder", required_argument, 0, O_BUILDER},
        {"bins", required_argument, 0, O_BINS},
        {"list-structures", no_argument, 0, 'L'},
        {"help", no_argument, 0, 'h'},
        {0, 0, 0, 0},
    };
    memset(o, 0, sizeof *o);
    o->structure = ess_structure_find("grid");
    o->backend = "auto";
    o->cfg.filter = ESS_FILTER_HW;
    o->cell = 16;
    o->width = o->height = 1024;
    o->frames = 36;
    o->step = 0.5;
    o->ert = 2.0;
    const char *cmd = "run";
    uint32_t u;
    int c;
    opterr = 0;
    optind = 1;
    while ((c = getopt_long(argc, argv, ":h", opts, NULL)) != -1) {
        int r = ess_inputs_option(&o->in, c, optarg, cmd);
        if (r >= 0) {
            if (r) return r;
            continue;
        }
        switch (c) {
        case 'h': fputs(help, stdout); return -1;
        case 'L':
            for (int i = 0; i < ess_structure_count; i++)
                printf("%-12s %s\n", ess_structures[i].name, ess_structures[i].summary);
            return -1;
        case O_STRUCTURE:
            o->structure = ess_structure_find(optarg);
            if (!o->structure) {
                char names[512] = "";
                for (int i = 0; i < ess_structure_count; i++)
                    snprintf(names + strlen(names), sizeof names - strlen(names), "%s%s", i ? ", " : "",
                             ess_structures[i].name);
                return ess_usage_error(cmd, "--structure '%s': unknown structure (%s)", optarg, names);
            }
            break;
        case O_BACKEND:
        case O_BUILD_BACKEND:
            if (!valid_backend(optarg))
                return ess_usage_error(cmd, "--%s '%s': unknown backend (omp, cuda, auto)",
                                       c == O_BACKEND ? "backend" : "build-backend", optarg);
            if (c == O_BACKEND) o->backend = optarg;
            else o->build_backend = optarg;
            break;
        case O_THREADS:
            if (ess_parse_u32_range(optarg, 1, 4096, &u)) return ess_usage_error(cmd, "--threads '%s': expected 1..4096", optarg);
            o->cfg.threads = (int)u;
            break;
        case O_DEVICE:
            if (ess_parse_u32_range(optarg, 0, 1024, &u)) return ess_usage_error(cmd, "--device '%s': expected a GPU index", optarg);
            o->cfg.device = (int)u;
            break;
        case O_FILTER:
            if (!strcmp(optarg, "hw")) o->cfg.filter = ESS_FILTER_HW;
            else if (!strcmp(optarg, "sw")) o->cfg.filter = ESS_FILTER_SW;
            else return ess_usage_error(cmd, "--filter '%s': expected hw or sw", optarg);
            break;
        case O_CELL:
            if (ess_parse_u32_range(optarg, 1, 1024, &o->cell)) return ess_usage_error(cmd, "--cell '%s': expected 1..1024", optarg);
            o->have_cell = 1;
            break;
        case O_SIZE:
            if (ess_parse_size(optarg, &o->width, &o->height))
                return ess_usage_error(cmd, "--size '%s': expected WxH with each in 1..16384", optarg);
            break;
        case O_FRAMES:
            if (ess_parse_u32_range(optarg, 1, 1000000, &o->frames)) return ess_usage_error(cmd, "--frames '%s': expected 1..1000000", optarg);
            break;
        case O_ELEVATION:
            if (ess_parse_double(optarg, &o->elevation) || o->elevation < -90 || o->elevation > 90)
                return ess_usage_error(cmd, "--elevation '%s': expected degrees in -90..90", optarg);
            break;
        case O_STEP:
            if (ess_parse_double(optarg, &o->step) || !(o->step > 0) || o->step > 1e4)
                return ess_usage_error(cmd, "--step '%s': expected a number > 0 (voxels)", optarg);
            break;
        case O_ERT:
            if (ess_parse_double(optarg, &o->ert) || !(o->ert > 0) || o->ert > 1)
                return ess_usage_error(cmd, "--ert '%s': expected an opacity in (0, 1]", optarg);
            break;
        case O_STATS:
            if (!has_ext(optarg, ".json")) return ess_usage_error(cmd, "--stats '%s': expected a .json file name", optarg);
            o->stats_path = optarg;
            break;
        case O_FPS:
            if (!has_ext(optarg, ".csv")) return ess_usage_error(cmd, "--fps-log '%s': expected a .csv file name", optarg);
            o->fps_path = optarg;
            break;
        case O_IMAGE:
            if (image_pattern(optarg, &o->image_every_frame))
                return ess_usage_error(cmd, "--image '%s': at most one %%d and no other %% in the name", optarg);
            if (has_ext(optarg, ".png")) {
                if (!ess_image_have_png()) return ess_usage_error(cmd, "--image '%s': built without PNG support", optarg);
            } else if (has_ext(optarg, ".exr")) {
                if (!ess_image_have_exr()) return ess_usage_error(cmd, "--image '%s': built without EXR support", optarg);
            } else {
                return ess_usage_error(cmd, "--image '%s': expected a .png or .exr file name", optarg);
            }
            o->image_path = optarg;
            break;
        case O_HALT:
            if (!strcmp(optarg, "shallow")) o->halt = ESS_HALT_SHALLOW;
            else if (!strcmp(optarg, "deep")) o->halt = ESS_HALT_DEEP;
            else return ess_usage_error(cmd, "--halt '%s': expected shallow or deep", optarg);
            o->have_halt = 1;
            break;
        case O_MLS:
            if (ess_parse_u32_range(optarg, 0, 2048, &o->mls)) return ess_usage_error(cmd, "--mls '%s': expected 0..2048 (0: none)", optarg);
            o->have_mls = 1;
            break;
        case O_PLANE_STEP:
            if (ess_parse_u32_range(optarg, 1, 4096, &o->plane_step)) return ess_usage_error(cmd, "--plane-step '%s': expected 1..4096 voxels", optarg);
            o->have_plane_step = 1;
            break;
        case O_DUMP_TREE:
            if (has_ext(optarg, ".png")) {
                if (!ess_image_have_png()) return ess_usage_error(cmd, "--dump-tree '%s': built without PNG support", optarg);
            } else if (!has_ext(optarg, ".csv") && !has_ext(optarg, ".obj")) {
                return ess_usage_error(cmd, "--dump-tree '%s': expected a .csv, .obj or .png file name", optarg);
            }
            o->dump_tree_path = optarg;
            break;
        case O_BRICK:
            if (ess_parse_u32_range(optarg, 1, 256, &o->brick)) return ess_usage_error(cmd, "--brick '%s': expected 1..256 voxels", optarg);
            o->have_brick = 1;
            break;
        case O_BUILDER:
            if (!strcmp(optarg, "sweep")) o->builder = ESS_KD_BUILDER_SWEEP;
            else if (!strcmp(optarg, "binned")) o->builder = ESS_KD_BUILDER_BINNED;
            else if (!strcmp(optarg, "parallel")) o->builder = ESS_KD_BUILDER_PARALLEL;
            else return ess_usage_error(cmd, "--builder '%s': expected sweep, binned or parallel", optarg);
            break;
        case O_BINS:
            if (ess_parse_u32_range(optarg, 2, 255, &o->bins)) return ess_usage_error(cmd, "--bins '%s': expected 2..255", optarg);
            o->have_bins = 1;
            break;
        case ':': return ess_usage_error(cmd, "option '%s' needs a value", argv[optind - 1]);
        default: return ess_usage_error(cmd, "unknown option '%s'", argv[optind - 1]);
        }
    }
    if (optind < argc) return ess_usage_error(cmd, "unexpected argument '%s'", argv[optind]);
    if (!o->in.req.path) return ess_usage_error(cmd, "--volume is required");
    if (!o->in.tf_path) return ess_usage_error(cmd, "--tf is required");
    o->params = o->structure->defaults;
    if (o->have_cell) o->params.cell = o->cell;
    /* The k-d options shape the tree part of a structure; elsewhere they
     * would be silently ignored, so they are refused. */
    const ess_structure_kind kind = o->params.kind;
    const int kd = kind == ESS_STRUCT_KD || kind == ESS_STRUCT_HYBRID;
    const char *kd_opt = o->have_halt ? "--halt" : o->have_mls ? "--mls" : o->have_plane_step ? "--plane-step"
                       : o->builder ? "--builder" : o->have_bins ? "--bins" : NULL;
    if (kd_opt && !kd)
        return ess_usage_error(cmd, "%s applies to k-d tree structures only, not to '%s'", kd_opt, o->structure->name);
    if (o->have_halt) o->params.halt = o->halt;
    if (o->have_mls) o->params.mls = o->mls;
    if (o->have_plane_step) o->params.plane_step = o->plane_step;
    if (o->have_bins) o->params.bins = o->bins;
    o->params.builder = o->builder;
    /* Options of one builder given to another would be silently ignored. */
    if (o->have_plane_step && (o->builder == ESS_KD_BUILDER_BINNED || o->builder == ESS_KD_BUILDER_PARALLEL))
        return ess_usage_error(cmd, "--plane-step applies to the sweep builder, not to --builder %s (its planes lie on the 8^3 raster; see --bins)",
                               ess_kd_builder_name(o->builder));
    if (o->have_bins && o->builder == ESS_KD_BUILDER_SWEEP)
        return ess_usage_error(cmd, "--bins applies to the binned and parallel builders, not to --builder sweep");
    if (o->have_brick && kind != ESS_STRUCT_LBVH)
        return ess_usage_error(cmd, "--brick applies to lbvh only, not to '%s'", o->structure->name);
    if (o->have_brick) o->params.brick = o->brick;
    if (o->dump_tree_path && kind != ESS_STRUCT_KD && kind != ESS_STRUCT_LBVH && kind != ESS_STRUCT_HYBRID)
        return ess_usage_error(cmd, "--dump-tree: '%s' is not a tree structure", o->structure->name);
    return ESS_OK;
}
