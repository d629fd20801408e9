/* A structured scalar volume, memory-mapped from a raw file. */
#ifndef ESSBENCH_VOLUME_H
#define ESSBENCH_VOLUME_H

#include <stddef.h>
#include <stdint.h>
#include "status.h"

typedef enum ess_voxel_type {
    ESS_VOXEL_U8,
    ESS_VOXEL_U16,
    ESS_VOXEL_I16,
    ESS_VOXEL_F32,
    ESS_VOXEL_F64,
    ESS_VOXEL_TYPE_COUNT
} ess_voxel_type;

/* The largest axis length accepted anywhere (also the limit of --dims). */
#define ESS_MAX_AXIS 65536u

typedef struct ess_volume {
    char path[4096];
    uint64_t dims[3];      /* x, y, z; x fastest in memory */
    uint64_t voxels;       /* dims[0]*dims[1]*dims[2], 64-bit on purpose */
    ess_voxel_type type;
    double spacing[3];     /* world size of one voxel along each axis */
    const void *data;      /* little-endian samples, x fastest */
    double value_min;      /* finite min/max of the data (NaN/Inf excluded) */
    double value_max;
    uint64_t nonfinite;    /* count of NaN and +-Inf samples (floats only) */
    /* private: mapping or owned buffer, released by ess_volume_close */
    void *map_base;
    size_t map_len;
    void *owned;
} ess_volume;

/* What the user told us; anything not given is taken from the file name
 * pattern <name>_<X>x<Y>x<Z>_<type>.raw, else from a detached .nhdr header. */
typedef struct ess_volume_request {
    const char *path;       /* .raw or .nhdr */
    int have_dims;
    uint64_t dims[3];
    int have_type;
    ess_voxel_type type;
    int have_spacing;
    double spacing[3];
} ess_volume_request;

/* Opens and memory-maps the volume, checks file size == dims*type size and
 * computes the value range. Errors: ESS_E_INPUT (file), ESS_E_NOMEM. */
ess_status ess_volume_open(const ess_volume_request *req, ess_volume *vol, ess_error *err);

/* Wraps a caller-owned buffer (tests, generators); computes the value range. */
ess_status ess_volume_wrap(const void *data, const uint64_t dims[3], ess_voxel_type type,
                           const double spacing[3], ess_volume *vol, ess_error *err);

void ess_volume_close(ess_volume *vol);

size_t ess_voxel_size(ess_voxel_type type);
const char *ess_voxel_type_name(ess_voxel_type type);  /* "uint8", "uint16", ... */
/* Accepts uint8 uint16 int16 float32 float64 (and NRRD spellings such as
 * "uchar", "unsigned short", "short", "float", "double"); 0 on success. */
int ess_voxel_type_parse(const char *name, ess_voxel_type *type);

/* Parses "XxYxZ" with each axis in [1, ESS_MAX_AXIS] and a product that fits
 * in 64 bits; 0 on success. */
int ess_dims_parse(const char *text, uint64_t dims[3]);

/* Voxel i (linear index) as float, the precision every renderer samples in. */
static inline float ess_volume_voxel_f(const ess_volume *v, uint64_t i)
{
    switch (v->type) {
    case ESS_VOXEL_U8: return (float)((const uint8_t *)v->data)[i];
    case ESS_VOXEL_U16: return (float)((const uint16_t *)v->data)[i];
    case ESS_VOXEL_I16: return (float)((const int16_t *)v->data)[i];
    case ESS_VOXEL_F32: return ((const float *)v->data)[i];
    case ESS_VOXEL_F64: return (float)((const double *)v->data)[i];
    default: return 0.0f;
    }
}

#endif
