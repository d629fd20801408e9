/* Shared handling of the input options of `run` and `info`. */
#include "inputs.h"

#include <string.h>

#include "cli.h"

int ess_inputs_option(ess_inputs *in, int opt, const char *arg, const char *cmd)
{
    switch (opt) {
    case ESS_OPT_VOLUME:
        in->req.path = arg;
        return ESS_OK;
    case ESS_OPT_TF:
        in->tf_path = arg;
        return ESS_OK;
    case ESS_OPT_DIMS:
        if (ess_dims_parse(arg, in->req.dims))
            return ess_usage_error(cmd, "--dims '%s': expected XxYxZ with each axis in 1..%u", arg, ESS_MAX_AXIS);
        in->req.have_dims = 1;
        return ESS_OK;
    case ESS_OPT_TYPE:
        if (ess_voxel_type_parse(arg, &in->req.type))
            return ess_usage_error(cmd, "--type '%s': unknown voxel type (uint8, uint16, int16, float32, float64)", arg);
        in->req.have_type = 1;
        return ESS_OK;
    case ESS_OPT_SPACING:
        if (ess_parse_triple(arg, ':', in->req.spacing) || !(in->req.spacing[0] > 0) ||
            !(in->req.spacing[1] > 0) || !(in->req.spacing[2] > 0))
            return ess_usage_error(cmd, "--spacing '%s': expected sx:sy:sz, each > 0", arg);
        in->req.have_spacing = 1;
        return ESS_OK;
    case ESS_OPT_TF_RANGE:
        if (ess_parse_pair(arg, ':', in->tf_range) || !(in->tf_range[1] > in->tf_range[0]))
            return ess_usage_error(cmd, "--tf-range '%s': expected LO:HI with HI > LO", arg);
        in->have_tf_range = 1;
        return ESS_OK;
    default:
        return -1;
    }
}

ess_status ess_inputs_open(const ess_inputs *in, ess_volume *vol, ess_tf *tf, ess_error *err)
{
    ess_status st = ess_volume_open(&in->req, vol, err);
    if (st) return st;
    if (in->tf_path) {
        st = ess_tf_load(in->tf_path, vol->value_min, vol->value_max,
                         in->have_tf_range ? in->tf_range : NULL, tf, err);
        if (st) {
            ess_volume_close(vol);
            return st;
        }
    }
    return ESS_OK;
}
