/* essbench info: facts about a volume and, with a TF, its occupancy. */
#include <getopt.h>
#include <stdio.h>
#include <string.h>

#include "cli.h"
#include "commands.h"
#include "essbench/stats.h"
#include "inputs.h"
#include "session.h"

static const char *const help =
    "usage: essbench info --volume FILE [--tf FILE] [options]\n"
    "\n"
    "Prints JSON: path, dims, type, spacing, value_range (finite min/max), nonfinite\n"
    "(NaN/Inf count), and with --tf: occupied_fraction (voxel regions whose 3x3x3\n"
    "neighbourhood range has TF alpha > 0), occupied_voxels, nonempty_bricks (8^3\n"
    "bricks holding an occupied region) and bricks.\n"
    "\n" ESS_INPUT_HELP
    "backend:\n"
    "  --backend B        omp | cuda | auto (default auto)\n"
    "  --threads N        CPU threads (default: all cores)\n"
    "  --device N         GPU index (default 0)\n";

int ess_cmd_info(int argc, char **argv)
{
    static const struct option opts[] = {
        ESS_INPUT_LONG_OPTIONS,
        {"backend", required_argument, 0, 'b'},
        {"threads", required_argument, 0, 't'},
        {"device", required_argument, 0, 'd'},
        {"help", no_argument, 0, 'h'},
        {0, 0, 0, 0},
    };
    ess_inputs in;
    memset(&in, 0, sizeof in);
    const char *backend = "auto";
    ess_backend_config cfg = {0, 0, ESS_FILTER_HW, 0};
    uint32_t u;
    int o;
    opterr = 0;
    optind = 1;
    while ((o = getopt_long(argc, argv, ":h", opts, NULL)) != -1) {
        int r = ess_inputs_option(&in, o, optarg, "info");
        if (r >= 0) {
            if (r) return r;
            continue;
        }
        switch (o) {
        case 'h': fputs(help, stdout); return 0;
        case 'b':
            if (strcmp(optarg, "omp") && strcmp(optarg, "cuda") && strcmp(optarg, "auto"))
                return ess_usage_error("info", "--backend '%s': expected omp, cuda or auto", optarg);
            backend = optarg;
            break;
        case 't':
            if (ess_parse_u32_range(optarg, 1, 4096, &u)) return ess_usage_error("info", "--threads '%s': expected 1..4096", optarg);
            cfg.threads = (int)u;
            break;
        case 'd':
            if (ess_parse_u32_range(optarg, 0, 1024, &u)) return ess_usage_error("info", "--device '%s': expected a GPU index", optarg);
            cfg.device = (int)u;
            break;
        case ':': return ess_usage_error("info", "option '%s' needs a value", argv[optind - 1]);
        default: return ess_usage_error("info", "unknown option '%s'", argv[optind - 1]);
        }
    }
    if (optind < argc) return ess_usage_error("info", "unexpected argument '%s'", argv[optind]);
    if (!in.req.path) return ess_usage_error("info", "--volume is required");

    ess_error err;
    ess_volume vol;
    ess_tf tf;
    memset(&tf, 0, sizeof tf);
    ess_status st = ess_inputs_open(&in, &vol, &tf, &err);
    if (st) return ess_report("info", st, &err);

    ess_classify_result cr = {0, 0, 0};
    ess_session s = {0};
    if (in.tf_path) {
        st = ess_session_open(&s, backend, &cfg, &vol, &tf, NULL, &err);
        if (!st) st = s.be->classify(s.ctx, NULL, &cr, NULL, &err);
        ess_session_close(&s);
        if (st) {
            ess_tf_free(&tf);
            ess_volume_close(&vol);
            return ess_report("info", st, &err);
        }
    }
    ess_json j;
    ess_json_init(&j, stdout);
    ess_json_object_begin(&j, NULL);
    ess_json_string(&j, "path", vol.path);
    ess_json_array_begin(&j, "dims");
    for (int a = 0; a < 3; a++) ess_json_uint(&j, NULL, vol.dims[a]);
    ess_json_array_end(&j);
    ess_json_string(&j, "type", ess_voxel_type_name(vol.type));
    ess_json_array_begin(&j, "spacing");
    for (int a = 0; a < 3; a++) ess_json_number(&j, NULL, vol.spacing[a]);
    ess_json_array_end(&j);
    ess_json_uint(&j, "voxels", vol.voxels);
    ess_json_array_begin(&j, "value_range");
    ess_json_number(&j, NULL, vol.value_min);
    ess_json_number(&j, NULL, vol.value_max);
    ess_json_array_end(&j);
    ess_json_uint(&j, "nonfinite", vol.nonfinite);
    if (in.tf_path) {
        ess_json_string(&j, "tf", tf.path);
        ess_json_string(&j, "backend", s.be->name);
        ess_json_number(&j, "occupied_fraction", (double)cr.occupied_voxels / (double)vol.voxels);
        ess_json_uint(&j, "occupied_voxels", cr.occupied_voxels);
        ess_json_uint(&j, "nonempty_bricks", cr.nonempty_bricks);
        ess_json_uint(&j, "bricks", cr.bricks);
    } else {
        ess_json_null(&j, "occupied_fraction");
        ess_json_null(&j, "nonempty_bricks");
    }
    ess_json_object_end(&j);
    ess_tf_free(&tf);
    ess_volume_close(&vol);
    return 0;
}
