/* The macro-cell grid: per cell the value range over its (C+2)^3 halo (the
 * voxels any sample inside the cell can read), then flags from the TF. A TF
 * change needs only omp_grid_remap, which is why the two are timed apart.
 *
 * The ranges are taken a row of cells at a time: the voxel rows of the
 * row's halo are folded column by column into per-column minima and maxima
 * (whole rows, so the loop vectorizes), in the stored type (integers
 * convert to float exactly at the end), NaN ignored as fminf/fmaxf do; then
 * each cell reduces the columns it reads. */
#include <math.h>
#include <stdlib.h>

#include "omp_backend.h"

/* NaN-ignoring min/max (fminf/fmaxf semantics), inline. */
static inline float nmin(float a, float b) { return b < a || a != a ? b : a; }
static inline float nmax(float a, float b) { return b > a || a != a ? b : a; }

/* Per type T (working type W: T itself for integers, float for floats),
 * functions named after SUF:
 *   cols_SUF: folds a voxel row into per-column minima and maxima, element
 *           by element (whole rows: the loop vectorizes);
 *   cells_SUF: per cell k of the row, the range of the columns it reads,
 *           x from kC-1 to (k+1)C clamped, into out as floats. */
#define DEFINE_GRID_ROWS(SUF, T, W, INIT_MN, INIT_MX, MIN, MAX, CONV)                                     \
    static void cols_##SUF(const T *restrict s, int64_t X, W *restrict mn, W *restrict mx)               \
    {                                                                                                   \
        for (int64_t x = 0; x < X; x++) {                                                               \
            const W v = CONV(s[x]);                                                                     \
            mn[x] = MIN(mn[x], v);                                                                      \
            mx[x] = MAX(mx[x], v);                                                                      \
        }                                                                                               \
    }                                                                                                   \
    static void cells_##SUF(const W *restrict mn, const W *restrict mx, int64_t X, int64_t C, int32_t ncx, \
                            float *restrict out)                                                          \
    {                                                                                                   \
        for (int64_t k = 0; k < ncx; k++) {                                                             \
            const int64_t a = k * C > 0 ? k * C - 1 : 0;                                                \
            const int64_t b = (k + 1) * C < X ? (k + 1) * C : X - 1;                                    \
            W lo = INIT_MN, hi = INIT_MX;                                                               \
            for (int64_t x = a; x <= b; x++) {                                                          \
                lo = MIN(lo, mn[x]);                                                                    \
                hi = MAX(hi, mx[x]);                                                                    \
            }                                                                                           \
            out[2 * k] = (float)lo;                                                                     \
            out[2 * k + 1] = (float)hi;                                                                 \
        }                                                                                               \
    }
#define IMIN(a, b) ((b) < (a) ? (b) : (a))
#define IMAX(a, b) ((b) > (a) ? (b) : (a))
#define AS_IS(v) (v)
#define AS_FLOAT(v) ((float)(v))
DEFINE_GRID_ROWS(u8, uint8_t, uint8_t, UINT8_MAX, 0, IMIN, IMAX, AS_IS)
DEFINE_GRID_ROWS(u16, uint16_t, uint16_t, UINT16_MAX, 0, IMIN, IMAX, AS_IS)
DEFINE_GRID_ROWS(i16, int16_t, int16_t, INT16_MAX, INT16_MIN, IMIN, IMAX, AS_IS)
DEFINE_GRID_ROWS(f32, float, float, NAN, NAN, nmin, nmax, AS_IS)
DEFINE_GRID_ROWS(f64, double, float, NAN, NAN, nmin, nmax, AS_FLOAT) /* narrowed as omp_row_to_float does */
/* Float volumes without NaN or +-Inf (vol->nonfinite == 0, counted at load;
 * the n suffix as in occupancy_box.h):
 * plain compares from +-Inf give the same minima and maxima bit for bit as
 * nmin/nmax from NaN (those differ only where an operand is NaN), and the
 * loops vectorise to single min/max instructions; a double beyond FLT_MAX
 * narrows to +-Inf, which both orders alike. */
DEFINE_GRID_ROWS(f32n, float, float, INFINITY, -INFINITY, IMIN, IMAX, AS_IS)
DEFINE_GRID_ROWS(f64n, double, float, INFINITY, -INFINITY, IMIN, IMAX, AS_FLOAT)

/* The ranges of the cells of row (cy, cz) into out (2 floats per cell);
 * cols is scratch of 2 X floats (enough for any working type). */
static void row_of_cells(const omp_ctx *c, int64_t C, int32_t ncx, int64_t cy, int64_t cz, float *cols,
                         float *out)
{
    /* 64-bit: C may be any --cell up to 2^32 - 1 */
    const int64_t X = c->dims[0], Y = c->dims[1], Z = c->dims[2];
    const int64_t y0 = cy * C > 0 ? cy * C - 1 : 0, y1 = (cy + 1) * C < Y ? (cy + 1) * C : Y - 1;
    const int64_t z0 = cz * C > 0 ? cz * C - 1 : 0, z1 = (cz + 1) * C < Z ? (cz + 1) * C : Z - 1;
    const void *data = c->vol->data;
#define ROWS(SUF, T, W, INIT_MN, INIT_MX)                                                                  \
    {                                                                                                   \
        W *mn = (W *)cols, *mx = mn + X;                                                                \
        for (int64_t x = 0; x < X; x++) mn[x] = INIT_MN, mx[x] = INIT_MX;                               \
        for (int64_t z = z0; z <= z1; z++)                                                              \
            for (int64_t y = y0; y <= y1; y++)                                                          \
                cols_##SUF((const T *)data + (uint64_t)z * c->stride_z + (uint64_t)y * c->stride_y, X, mn, mx); \
        cells_##SUF(mn, mx, X, C, ncx, out);                                                             \
        break;                                                                                          \
    }
    const int finite = c->vol->nonfinite == 0;
    switch (c->vol->type) {
    case ESS_VOXEL_U8: ROWS(u8, uint8_t, uint8_t, UINT8_MAX, 0)
    case ESS_VOXEL_U16: ROWS(u16, uint16_t, uint16_t, UINT16_MAX, 0)
    case ESS_VOXEL_I16: ROWS(i16, int16_t, int16_t, INT16_MAX, INT16_MIN)
    case ESS_VOXEL_F32:
        if (finite) ROWS(f32n, float, float, INFINITY, -INFINITY)
        ROWS(f32, float, float, NAN, NAN)
    case ESS_VOXEL_F64:
        if (finite) ROWS(f64n, double, float, INFINITY, -INFINITY)
        ROWS(f64, double, float, NAN, NAN)
    default: /* unknown types read as 0, as omp_row_to_float reads them */
        for (int32_t k = 0; k < ncx; k++) out[2 * k] = out[2 * k + 1] = 0.0f;
        break;
    }
#undef ROWS
}

ess_status omp_grid_build(omp_ctx *c, uint32_t cell, ess_grid *g, ess_phases *ph, ess_error *err)
{
    if (cell < 1) return ess_fail(err, ESS_E_USAGE, "omp: grid cell size must be >= 1");
    double t0 = omp_now_ms();
    g->cell = cell;
    for (int a = 0; a < 3; a++) g->cells[a] = (uint32_t)(((uint64_t)c->dims[a] + cell - 1) / cell);
    g->count = (uint64_t)g->cells[0] * g->cells[1] * g->cells[2];
    g->range = malloc(g->count * 2 * sizeof(float));
    g->visible = malloc(g->count);
    if (!g->range || !g->visible) {
        ess_grid_free(g);
        return ess_fail(err, ESS_E_NOMEM, "omp: out of memory for %llu grid cells",
                        (unsigned long long)g->count);
    }
    const int64_t C = cell;
    const int32_t ncx = (int32_t)g->cells[0];
    const int64_t rows = (int64_t)g->cells[1] * g->cells[2];
    int failed = 0;
#pragma omp parallel reduction(| : failed)
    {
        float *cols = malloc(sizeof(float) * 2 * (size_t)c->dims[0]);
        if (!cols) failed = 1;
#pragma omp for schedule(dynamic, 1)
        for (int64_t r = 0; r < rows; r++) {
            if (!cols) continue;
            const int64_t cy = r % g->cells[1], cz = r / g->cells[1];
            row_of_cells(c, C, ncx, cy, cz, cols, g->range + 2 * (uint64_t)r * (uint64_t)ncx);
        }
        free(cols);
    }
    if (failed) {
        ess_grid_free(g);
        return ess_fail(err, ESS_E_NOMEM, "omp: out of memory for grid rows");
    }
    ess_phases_add(ph, "ranges", omp_now_ms() - t0);
    return ESS_OK;
}

void omp_grid_remap(const omp_ctx *c, ess_grid *g)
{
    const int64_t count = (int64_t)g->count;
    uint64_t visible = 0;
#pragma omp parallel for reduction(+ : visible) schedule(static)
    for (int64_t i = 0; i < count; i++) {
        float mn = g->range[2 * i], mx = g->range[2 * i + 1];
        uint8_t v = (uint8_t)(mn == mn && ess_tf_range_visible(&c->lut, c->alpha_prefix, mn, mx));
        g->visible[i] = v;
        visible += v;
    }
    g->visible_count = visible;
}
