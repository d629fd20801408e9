/* Private seams between volume.c (request resolution, range scan),
 * volume_raw.c (file-name pattern, mapping) and volume_nrrd.c (headers). */
#ifndef ESSBENCH_VOLUME_INTERNAL_H
#define ESSBENCH_VOLUME_INTERNAL_H

#include <stdint.h>
#include "essbench/volume.h"

/* What a detached NRRD header told us. */
typedef struct ess_nrrd_header {
    int have_dims;
    uint64_t dims[3];
    int have_type;
    ess_voxel_type type;
    int have_spacing;
    double spacing[3];
    int have_data_file;
    char data_file[4096];   /* resolved against the header's directory */
    int64_t byte_skip;      /* -1: the data sit at the end of the file */
} ess_nrrd_header;

/* Parses a detached header; errors are ESS_E_INPUT naming path and line. */
ess_status ess_nrrd_read(const char *path, ess_nrrd_header *hdr, ess_error *err);

/* 0 if the base name of path is <name>_<X>x<Y>x<Z>_<type>.raw. */
int ess_volume_name_pattern(const char *path, uint64_t dims[3], ess_voxel_type *type);

/* Maps path read-only and checks that it holds exactly dims x type size bytes
 * after byte_skip (-1: at the end). Fills data/map_base/map_len. */
ess_status ess_volume_map(const char *path, int64_t byte_skip, ess_volume *vol, ess_error *err);

/* Fills value_min/value_max/nonfinite from vol->data. */
void ess_volume_scan_range(ess_volume *vol);

#endif
