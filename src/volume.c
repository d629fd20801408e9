/* Volumes: voxel types, --dims parsing, resolving where dims/type/spacing
 * come from (request, file-name pattern, detached NRRD header), wrapping a
 * caller buffer, and the finite value-range scan. */
#include <float.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/mman.h>
#include <unistd.h>

#include "essbench/volume.h"
#include "volume_internal.h"

static const char *const type_names[ESS_VOXEL_TYPE_COUNT] = {
    "uint8", "uint16", "int16", "float32", "float64"
};
static const size_t type_sizes[ESS_VOXEL_TYPE_COUNT] = { 1, 2, 2, 4, 8 };

size_t ess_voxel_size(ess_voxel_type type)
{
    return (unsigned)type < ESS_VOXEL_TYPE_COUNT ? type_sizes[type] : 0;
}

const char *ess_voxel_type_name(ess_voxel_type type)
{
    return (unsigned)type < ESS_VOXEL_TYPE_COUNT ? type_names[type] : "unknown";
}

int ess_voxel_type_parse(const char *name, ess_voxel_type *type)
{
    /* Our own names first, then the NRRD spellings a header may use. */
    static const struct { const char *name; ess_voxel_type type; } alias[] = {
        { "uint8", ESS_VOXEL_U8 },   { "uchar", ESS_VOXEL_U8 },
        { "unsigned char", ESS_VOXEL_U8 }, { "uint8_t", ESS_VOXEL_U8 },
        { "uint16", ESS_VOXEL_U16 }, { "ushort", ESS_VOXEL_U16 },
        { "unsigned short", ESS_VOXEL_U16 }, { "unsigned short int", ESS_VOXEL_U16 },
        { "uint16_t", ESS_VOXEL_U16 },
        { "int16", ESS_VOXEL_I16 },  { "short", ESS_VOXEL_I16 },
        { "short int", ESS_VOXEL_I16 }, { "signed short", ESS_VOXEL_I16 },
        { "signed short int", ESS_VOXEL_I16 }, { "int16_t", ESS_VOXEL_I16 },
        { "float32", ESS_VOXEL_F32 }, { "float", ESS_VOXEL_F32 },
        { "float64", ESS_VOXEL_F64 }, { "double", ESS_VOXEL_F64 },
    };
    if (!name) return -1;
    for (size_t i = 0; i < sizeof alias / sizeof alias[0]; i++) {
        if (strcasecmp(name, alias[i].name) == 0) {
            if (type) *type = alias[i].type;
            return 0;
        }
    }
    return -1;
}

int ess_dims_parse(const char *text, uint64_t dims[3])
{
    uint64_t d[3];
    const char *p = text;
    if (!p) return -1;
    for (int a = 0; a < 3; a++) {
        /* Digits only: no sign, no space, no empty part. */
        if (*p < '0' || *p > '9') return -1;
        uint64_t v = 0;
        while (*p >= '0' && *p <= '9') {
            v = v * 10u + (uint64_t)(*p - '0');
            if (v > ESS_MAX_AXIS) return -1;   /* also stops overflow of v */
            p++;
        }
        if (v < 1) return -1;
        d[a] = v;
        if (a < 2) {
            if (*p != 'x') return -1;
            p++;
        }
    }
    if (*p != '\0') return -1;
    /* 65536^3 = 2^48, so the product always fits in 64 bits. */
    if (dims) memcpy(dims, d, sizeof d);
    return 0;
}

/* ---- range scan: one loop per type (no per-voxel switch), each vectorised ---- */

static void scan_u8(const uint8_t *d, uint64_t n, double *lo, double *hi)
{
    uint8_t mn = UINT8_MAX, mx = 0;
#pragma omp parallel for reduction(min : mn) reduction(max : mx) schedule(static)
    for (uint64_t i = 0; i < n; i++) {
        uint8_t v = d[i];
        mn = v < mn ? v : mn;
        mx = v > mx ? v : mx;
    }
    *lo = mn;
    *hi = mx;
}

static void scan_u16(const uint16_t *d, uint64_t n, double *lo, double *hi)
{
    uint16_t mn = UINT16_MAX, mx = 0;
#pragma omp parallel for reduction(min : mn) reduction(max : mx) schedule(static)
    for (uint64_t i = 0; i < n; i++) {
        uint16_t v = d[i];
        mn = v < mn ? v : mn;
        mx = v > mx ? v : mx;
    }
    *lo = mn;
    *hi = mx;
}

static void scan_i16(const int16_t *d, uint64_t n, double *lo, double *hi)
{
    int16_t mn = INT16_MAX, mx = INT16_MIN;
#pragma omp parallel for reduction(min : mn) reduction(max : mx) schedule(static)
    for (uint64_t i = 0; i < n; i++) {
        int16_t v = d[i];
        mn = v < mn ? v : mn;
        mx = v > mx ? v : mx;
    }
    *lo = mn;
    *hi = mx;
}

/* Floats: parallel over blocks, vectorised inside one. The selects map NaN
 * and +-Inf to the neutral element (fabs(NaN) <= MAX is false, so one
 * compare catches both) and keep the loop branch-free; the per-block count
 * stays 32-bit so it shares vector lanes with the floats. */
#define SCAN_BLOCK 65536u

static void scan_f32(const float *d, uint64_t n, double *lo, double *hi, uint64_t *bad)
{
    float mn = INFINITY, mx = -INFINITY;
    uint64_t nb = 0;
    uint64_t blocks = (n + SCAN_BLOCK - 1) / SCAN_BLOCK;
#pragma omp parallel for reduction(min : mn) reduction(max : mx) reduction(+ : nb) schedule(static)
    for (uint64_t k = 0; k < blocks; k++) {
        uint64_t s = k * SCAN_BLOCK, e = n - s < SCAN_BLOCK ? n : s + SCAN_BLOCK;
        float bmn = INFINITY, bmx = -INFINITY;
        uint32_t c = 0;
#pragma omp simd reduction(min : bmn) reduction(max : bmx) reduction(+ : c)
        for (uint64_t i = s; i < e; i++) {
            float v = d[i];
            int ok = fabsf(v) <= FLT_MAX;
            float a = ok ? v : INFINITY, b = ok ? v : -INFINITY;
            bmn = a < bmn ? a : bmn;
            bmx = b > bmx ? b : bmx;
            c += (uint32_t)!ok;
        }
        mn = bmn < mn ? bmn : mn;
        mx = bmx > mx ? bmx : mx;
        nb += c;
    }
    *bad = nb;
    if (nb == n) { *lo = 0.0; *hi = 0.0; return; }
    *lo = mn;
    *hi = mx;
}

static void scan_f64(const double *d, uint64_t n, double *lo, double *hi, uint64_t *bad)
{
    double mn = INFINITY, mx = -INFINITY;
    uint64_t nb = 0;
    uint64_t blocks = (n + SCAN_BLOCK - 1) / SCAN_BLOCK;
#pragma omp parallel for reduction(min : mn) reduction(max : mx) reduction(+ : nb) schedule(static)
    for (uint64_t k = 0; k < blocks; k++) {
        uint64_t s = k * SCAN_BLOCK, e = n - s < SCAN_BLOCK ? n : s + SCAN_BLOCK;
        double bmn = INFINITY, bmx = -INFINITY;
        uint64_t c = 0;
#pragma omp simd reduction(min : bmn) reduction(max : bmx) reduction(+ : c)
        for (uint64_t i = s; i < e; i++) {
            double v = d[i];
            int ok = fabs(v) <= DBL_MAX;
            double a = ok ? v : INFINITY, b = ok ? v : -INFINITY;
            bmn = a < bmn ? a : bmn;
            bmx = b > bmx ? b : bmx;
            c += (uint64_t)!ok;
        }
        mn = bmn < mn ? bmn : mn;
        mx = bmx > mx ? bmx : mx;
        nb += c;
    }
    *bad = nb;
    if (nb == n) { *lo = 0.0; *hi = 0.0; return; }
    *lo = mn;
    *hi = mx;
}

void ess_volume_scan_range(ess_volume *vol)
{
    uint64_t n = vol->voxels;
    vol->nonfinite = 0;
    switch (vol->type) {
    case ESS_VOXEL_U8: scan_u8(vol->data, n, &vol->value_min, &vol->value_max); break;
    case ESS_VOXEL_U16: scan_u16(vol->data, n, &vol->value_min, &vol->value_max); break;
    case ESS_VOXEL_I16: scan_i16(vol->data, n, &vol->value_min, &vol->value_max); break;
    case ESS_VOXEL_F32:
        scan_f32(vol->data, n, &vol->value_min, &vol->value_max, &vol->nonfinite);
        break;
    case ESS_VOXEL_F64:
        scan_f64(vol->data, n, &vol->value_min, &vol->value_max, &vol->nonfinite);
        break;
    default: vol->value_min = vol->value_max = 0.0; break;
    }
}

/* ---- opening ---- */

static int has_suffix(const char *s, const char *suffix)
{
    size_t n = strlen(s), m = strlen(suffix);
    return n >= m && strcmp(s + n - m, suffix) == 0;
}

/* dir/foo.raw -> dir/foo.nhdr (the extension of the base name is replaced). */
static int sibling_header(const char *path, char *out, size_t cap)
{
    const char *base = strrchr(path, '/');
    base = base ? base + 1 : path;
    const char *dot = strrchr(base, '.');
    size_t stem = dot && dot != base ? (size_t)(dot - path) : strlen(path);
    int n = snprintf(out, cap, "%.*s.nhdr", (int)stem, path);
    return n > 0 && (size_t)n < cap ? 0 : -1;
}

static int dims_valid(const uint64_t d[3])
{
    for (int a = 0; a < 3; a++)
        if (d[a] < 1 || d[a] > ESS_MAX_AXIS) return 0;
    return 1;
}

static int spacing_valid(const double s[3])
{
    for (int a = 0; a < 3; a++)
        if (!(s[a] > 0.0) || !isfinite(s[a])) return 0;
    return 1;
}

ess_status ess_volume_open(const ess_volume_request *req, ess_volume *vol, ess_error *err)
{
    memset(vol, 0, sizeof *vol);
    if (!req || !req->path || !req->path[0])
        return ess_fail(err, ESS_E_INPUT, "no volume file given");
    const char *path = req->path;
    if (strlen(path) >= sizeof vol->path)
        return ess_fail(err, ESS_E_INPUT, "volume path too long (%zu bytes): '%.64s...'",
                        strlen(path), path);

    int have_dims = req->have_dims, have_type = req->have_type, have_spacing = req->have_spacing;
    uint64_t dims[3] = { 0, 0, 0 };
    ess_voxel_type type = ESS_VOXEL_U8;
    double spacing[3] = { 1.0, 1.0, 1.0 };
    if (have_dims) memcpy(dims, req->dims, sizeof dims);
    if (have_type) type = req->type;
    if (have_spacing) memcpy(spacing, req->spacing, sizeof spacing);

    const char *data_path = path;
    int64_t skip = 0;
    ess_nrrd_header *hdr = NULL;   /* large (paths): keep it off the stack */
    char *sib = NULL;
    ess_status st = ESS_OK;

    if (has_suffix(path, ".nhdr")) {
        hdr = malloc(sizeof *hdr);
        if (!hdr) return ess_fail(err, ESS_E_NOMEM, "out of memory reading '%s'", path);
        if ((st = ess_nrrd_read(path, hdr, err)) != ESS_OK) goto out;
        if (!hdr->have_data_file) {
            st = ess_fail(err, ESS_E_INPUT, "%s: header has no 'data file' field", path);
            goto out;
        }
        data_path = hdr->data_file;
        skip = hdr->byte_skip;
    } else {
        /* Priority per field: request, then name pattern, then sibling header. */
        uint64_t pd[3];
        ess_voxel_type pt;
        if ((!have_dims || !have_type) && ess_volume_name_pattern(path, pd, &pt) == 0) {
            if (!have_dims) { memcpy(dims, pd, sizeof dims); have_dims = 1; }
            if (!have_type) { type = pt; have_type = 1; }
        }
        if (!have_dims || !have_type || !have_spacing) {
            sib = malloc(4096);
            if (!sib) return ess_fail(err, ESS_E_NOMEM, "out of memory reading '%s'", path);
            if (sibling_header(path, sib, 4096) == 0 && access(sib, F_OK) == 0) {
                hdr = malloc(sizeof *hdr);
                if (!hdr) { st = ess_fail(err, ESS_E_NOMEM, "out of memory"); goto out; }
                if ((st = ess_nrrd_read(sib, hdr, err)) != ESS_OK) goto out;
                /* The header describes this very file, so its byte skip applies. */
                skip = hdr->byte_skip;
            }
        }
    }
    if (hdr) {
        if (!have_dims && hdr->have_dims) { memcpy(dims, hdr->dims, sizeof dims); have_dims = 1; }
        if (!have_type && hdr->have_type) { type = hdr->type; have_type = 1; }
        if (!have_spacing && hdr->have_spacing) {
            memcpy(spacing, hdr->spacing, sizeof spacing);
            have_spacing = 1;
        }
    }
    if (!have_dims) {
        st = ess_fail(err, ESS_E_INPUT,
                      "%s: no dimensions: give --dims XxYxZ, name the file "
                      "<name>_<X>x<Y>x<Z>_<type>.raw, or add a .nhdr header", path);
        goto out;
    }
    if (!have_type) {
        st = ess_fail(err, ESS_E_INPUT,
                      "%s: no voxel type: give --type, name the file "
                      "<name>_<X>x<Y>x<Z>_<type>.raw, or add a .nhdr header", path);
        goto out;
    }
    if (!dims_valid(dims)) {
        st = ess_fail(err, ESS_E_INPUT, "%s: dimensions %llux%llux%llu outside [1, %u] per axis",
                      path, (unsigned long long)dims[0], (unsigned long long)dims[1],
                      (unsigned long long)dims[2], ESS_MAX_AXIS);
        goto out;
    }
    if ((unsigned)type >= ESS_VOXEL_TYPE_COUNT) {
        st = ess_fail(err, ESS_E_INPUT, "%s: invalid voxel type %d", path, (int)type);
        goto out;
    }
    if (!spacing_valid(spacing)) {
        st = ess_fail(err, ESS_E_INPUT, "%s: spacing %g:%g:%g must be positive and finite", path,
                      spacing[0], spacing[1], spacing[2]);
        goto out;
    }

    snprintf(vol->path, sizeof vol->path, "%s", path);
    memcpy(vol->dims, dims, sizeof dims);
    vol->voxels = dims[0] * dims[1] * dims[2];
    vol->type = type;
    memcpy(vol->spacing, spacing, sizeof spacing);
    st = ess_volume_map(data_path, skip, vol, err);

out:
    free(hdr);
    free(sib);
    if (st != ESS_OK) memset(vol, 0, sizeof *vol);
    return st;
}

ess_status ess_volume_wrap(const void *data, const uint64_t dims[3], ess_voxel_type type,
                           const double spacing[3], ess_volume *vol, ess_error *err)
{
    memset(vol, 0, sizeof *vol);
    if (!data || !dims)
        return ess_fail(err, ESS_E_INTERNAL, "ess_volume_wrap: no data or dims");
    if (!dims_valid(dims))
        return ess_fail(err, ESS_E_INTERNAL, "ess_volume_wrap: dimensions %llux%llux%llu invalid",
                        (unsigned long long)dims[0], (unsigned long long)dims[1],
                        (unsigned long long)dims[2]);
    if ((unsigned)type >= ESS_VOXEL_TYPE_COUNT)
        return ess_fail(err, ESS_E_INTERNAL, "ess_volume_wrap: invalid voxel type %d", (int)type);
    double sp[3] = { 1.0, 1.0, 1.0 };
    if (spacing) memcpy(sp, spacing, sizeof sp);
    if (!spacing_valid(sp))
        return ess_fail(err, ESS_E_INTERNAL, "ess_volume_wrap: spacing %g:%g:%g invalid",
                        sp[0], sp[1], sp[2]);
    memcpy(vol->dims, dims, sizeof vol->dims);
    vol->voxels = dims[0] * dims[1] * dims[2];
    vol->type = type;
    memcpy(vol->spacing, sp, sizeof sp);
    vol->data = data;
    ess_volume_scan_range(vol);
    return ESS_OK;
}

void ess_volume_close(ess_volume *vol)
{
    if (!vol) return;
    if (vol->map_base) munmap(vol->map_base, vol->map_len);
    free(vol->owned);
    memset(vol, 0, sizeof *vol);
}
