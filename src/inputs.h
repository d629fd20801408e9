/* The input options shared by `run` and `info`: volume, its layout, the TF. */
#ifndef ESSBENCH_INPUTS_H
#define ESSBENCH_INPUTS_H

#include "essbench/tf.h"
#include "essbench/volume.h"

typedef struct ess_inputs {
    ess_volume_request req;
    const char *tf_path;
    int have_tf_range;
    double tf_range[2];
} ess_inputs;

/* Option ids for getopt_long, above any short option character. */
enum {
    ESS_OPT_VOLUME = 1000,
    ESS_OPT_TF,
    ESS_OPT_DIMS,
    ESS_OPT_TYPE,
    ESS_OPT_SPACING,
    ESS_OPT_TF_RANGE,
    ESS_OPT_INPUTS_END
};

#define ESS_INPUT_LONG_OPTIONS                                      \
    {"volume", required_argument, 0, ESS_OPT_VOLUME},               \
    {"tf", required_argument, 0, ESS_OPT_TF},                       \
    {"dims", required_argument, 0, ESS_OPT_DIMS},                   \
    {"type", required_argument, 0, ESS_OPT_TYPE},                   \
    {"spacing", required_argument, 0, ESS_OPT_SPACING},             \
    {"tf-range", required_argument, 0, ESS_OPT_TF_RANGE}

#define ESS_INPUT_HELP                                                                    \
    "inputs:\n"                                                                           \
    "  --volume FILE      raw volume (.raw) or detached NRRD header (.nhdr)\n"            \
    "  --dims XxYxZ       voxel counts (else from the name <n>_<X>x<Y>x<Z>_<type>.raw,\n" \
    "                     else from FILE's .nhdr)\n"                                      \
    "  --type T           uint8 | uint16 | int16 | float32 | float64\n"                   \
    "  --spacing sx:sy:sz voxel spacing (default: header, else 1:1:1)\n"                  \
    "  --tf FILE          transfer function: .tf (essbench), .1dt (ImageVis3D),\n"        \
    "                     .json (ParaView preset)\n"                                      \
    "  --tf-range LO:HI   value range a .1dt spreads over (default: the data's range)\n"

/* Handles one of the options above; returns ESS_OK, or ESS_E_USAGE after
 * printing the error, or -1 when opt is not an input option. */
int ess_inputs_option(ess_inputs *in, int opt, const char *arg, const char *cmd);

/* Opens the volume and (when tf_path is set) loads the TF against its range. */
ess_status ess_inputs_open(const ess_inputs *in, ess_volume *vol, ess_tf *tf, ess_error *err);

#endif
