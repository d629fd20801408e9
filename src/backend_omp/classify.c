/* Occupancy of every voxel region under the TF (the rule of classify.h).
 *
 * One pass serves both the voxel mask of omp_classify and the per-brick
 * flags the LBVH needs at any brick edge B. The volume is walked in boxes
 * of at most 32^3 voxels, each on its own halo (one voxel more on every
 * side, clamped at the volume's faces) read from the stored voxels, so no
 * voxel-sized buffer is needed beyond the optional mask itself (a
 * 2048x2048x1920 volume gets its brick flags in under 1 MiB of scratch per
 * thread). Per box:
 *   - the range of the whole halo, in the stored type, NaN ignored: when the
 *     TF is invisible on it (or it is all NaN), it is invisible on every
 *     voxel's neighbourhood range, a sub-range, and the box is empty without
 *     further work (most boxes of a sparse volume);
 *   - otherwise the halo in float and the 27-neighbourhood min/max,
 *     separably (a 3-wide min/max along x, then y, then z), and the rule
 *     per voxel, a row's run inside one brick first tested on the union of
 *     its ranges. With flags only (no mask, no count) a brick is done at its
 *     first occupied voxel.
 * The boxes tile units of whole bricks about 32 voxels wide (one brick when
 * B >= 17, cut into boxes when B > 32), one thread per unit, so each
 * brick's flag has one writer. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "omp_backend.h"

#define BRICK 8  /* the bricks omp_classify counts (ess_classify_result) */
#define SUB 32   /* largest box edge */
#define SUB_H (SUB + 2)
#define SCRATCH_FLOATS (2 * (size_t)SUB_H * SUB_H * SUB_H + 2 * (size_t)SUB * SUB_H * SUB_H + \
                        2 * (size_t)SUB * SUB * SUB_H)

/* fminf/fmaxf semantics (a NaN operand is ignored), inline. */
static inline float nmin(float a, float b) { return b < a || a != a ? b : a; }
static inline float nmax(float a, float b) { return b > a || a != a ? b : a; }

/* Element-wise 3-way min/max of rows without NaN (see classify_box). */
static void min3(const float *restrict a, const float *restrict b, const float *restrict c, float *restrict o,
                 int32_t n)
{
    for (int32_t x = 0; x < n; x++) {
        float m = a[x] < b[x] ? a[x] : b[x];
        o[x] = c[x] < m ? c[x] : m;
    }
}
static void max3(const float *restrict a, const float *restrict b, const float *restrict c, float *restrict o,
                 int32_t n)
{
    for (int32_t x = 0; x < n; x++) {
        float m = a[x] > b[x] ? a[x] : b[x];
        o[x] = c[x] > m ? c[x] : m;
    }
}

static inline int32_t clampi(int32_t v, int32_t lo, int32_t hi) { return v < lo ? lo : (v > hi ? hi : v); }

/* Min and max of n stored voxels from linear index i, NaN ignored, folded
 * into mn and mx (NaN: nothing yet). In the stored type, so that the common
 * integer case vectorizes; integer values convert to float exactly. */
#define RANGE_INT(T)                                                                                    \
    {                                                                                                   \
        const T *s = (const T *)vol->data + i;                                                          \
        T a = s[0], b = s[0];                                                                           \
        for (uint64_t k = 1; k < n; k++) {                                                              \
            a = s[k] < a ? s[k] : a;                                                                    \
            b = s[k] > b ? s[k] : b;                                                                    \
        }                                                                                               \
        lo = (float)a;                                                                                  \
        hi = (float)b;                                                                                  \
        break;                                                                                          \
    }
#define RANGE_FLOAT(T)                                                                                  \
    {                                                                                                   \
        const T *s = (const T *)vol->data + i;                                                          \
        for (uint64_t k = 0; k < n; k++) {                                                              \
            const float v = (float)s[k];                                                                \
            lo = nmin(lo, v);                                                                           \
            hi = nmax(hi, v);                                                                           \
        }                                                                                               \
        break;                                                                                          \
    }
static void row_range(const ess_volume *vol, uint64_t i, uint64_t n, float *mn, float *mx)
{
    float lo = NAN, hi = NAN;
    switch (vol->type) {
    case ESS_VOXEL_U8: RANGE_INT(uint8_t)
    case ESS_VOXEL_U16: RANGE_INT(uint16_t)
    case ESS_VOXEL_I16: RANGE_INT(int16_t)
    case ESS_VOXEL_F32: RANGE_FLOAT(float)
    case ESS_VOXEL_F64: RANGE_FLOAT(double)
    default: lo = hi = 0.0f; break; /* as omp_row_to_float reads it */
    }
    *mn = nmin(*mn, lo);
    *mx = nmax(*mx, hi);
}

/* How the boxes map onto bricks. */
typedef struct brick_map {
    int32_t B, nb[3];
    uint8_t *flags;
    uint8_t *mask;
    int flags_only;   /* no mask, no count: a brick is done at its first occupied voxel */
} brick_map;

/* Classifies the voxels [o, o+n) (n <= SUB per axis): writes their mask
 * bytes, sets the flags of the bricks holding occupied ones, and returns
 * the occupied count (with flags_only, a count of at least the bricks it
 * flagged). */
static uint64_t classify_box(const omp_ctx *c, const brick_map *m, const int32_t o[3], const int32_t n[3],
                             float *scratch)
{
    const int32_t X = c->dims[0], Y = c->dims[1], Z = c->dims[2];
    const int32_t nx = n[0], ny = n[1], nz = n[2], hx = nx + 2, hy = ny + 2, hz = nz + 2;
    float *h = scratch;
    float *xmn = h + (size_t)SUB_H * SUB_H * SUB_H, *xmx = xmn + (size_t)SUB * SUB_H * SUB_H;
    float *ymn = xmx + (size_t)SUB * SUB_H * SUB_H, *ymx = ymn + (size_t)SUB * SUB * SUB_H;
    float *h2 = ymx + (size_t)SUB * SUB * SUB_H;
    float lo[SUB], hi[SUB];
    /* the halo rows: x from o0-1 to o0+nx, clamped */
    const int32_t xs = o[0] > 0 ? o[0] - 1 : 0, xe = o[0] + nx < X ? o[0] + nx + 1 : X;
    /* The halo's range first, in the stored type; the clamped halo repeats
     * voxels of the rows read, so the rows [xs, xe) cover its values. */
    float gmn = NAN, gmx = NAN;
    for (int32_t k = 0; k < hz; k++) {
        const int32_t z = clampi(o[2] - 1 + k, 0, Z - 1);
        for (int32_t j = 0; j < hy; j++) {
            const int32_t y = clampi(o[1] - 1 + j, 0, Y - 1);
            row_range(c->vol, (uint64_t)z * c->stride_z + (uint64_t)y * c->stride_y + (uint64_t)xs,
                      (uint64_t)(xe - xs), &gmn, &gmx);
        }
    }
    const int empty = !(gmn == gmn) || !ess_tf_range_visible(&c->lut, c->alpha_prefix, gmn, gmx);
    if (empty) {
        if (m->mask)
            for (int32_t k = 0; k < nz; k++)
                for (int32_t j = 0; j < ny; j++)
                    memset(m->mask + (uint64_t)(o[2] + k) * c->stride_z + (uint64_t)(o[1] + j) * c->stride_y +
                               (uint64_t)o[0],
                           0, (size_t)nx);
        return 0;
    }
    /* The halo in float. NaN is ignored by the rule: it becomes +inf for
     * the minima and -inf for the maxima, so the passes below are plain
     * comparisons (which vectorize) and an all-NaN neighbourhood ends as
     * min > max. Integer volumes have no NaN and share one array. */
    const int has_nan = c->vol->type == ESS_VOXEL_F32 || c->vol->type == ESS_VOXEL_F64;
    float *hmn = h, *hmx = has_nan ? h2 : h;
    for (int32_t k = 0; k < hz; k++) {
        const int32_t z = clampi(o[2] - 1 + k, 0, Z - 1);
        for (int32_t j = 0; j < hy; j++) {
            const int32_t y = clampi(o[1] - 1 + j, 0, Y - 1);
            const size_t r = ((size_t)k * hy + j) * hx;
            float *out = hmn + r;
            omp_row_to_float(c->vol, (uint64_t)z * c->stride_z + (uint64_t)y * c->stride_y + (uint64_t)xs,
                             (uint64_t)(xe - xs), out + (xs - (o[0] - 1)));
            if (xs == o[0]) out[0] = out[1];
            if (xe == o[0] + nx) out[nx + 1] = out[nx];
            if (has_nan)
                for (int32_t x = 0; x < hx; x++) {
                    const float v = out[x];
                    out[x] = v == v ? v : INFINITY;
                    hmx[r + x] = v == v ? v : -INFINITY;
                }
        }
    }
    /* x pass: hz*hy rows of nx */
    for (int32_t r = 0; r < hz * hy; r++) {
        min3(hmn + (size_t)r * hx, hmn + (size_t)r * hx + 1, hmn + (size_t)r * hx + 2, xmn + (size_t)r * nx, nx);
        max3(hmx + (size_t)r * hx, hmx + (size_t)r * hx + 1, hmx + (size_t)r * hx + 2, xmx + (size_t)r * nx, nx);
    }
    /* y pass: hz slices of ny x nx */
    for (int32_t k = 0; k < hz; k++)
        for (int32_t j = 0; j < ny; j++) {
            const size_t a = ((size_t)k * hy + j) * nx, b = ((size_t)k * ny + j) * nx;
            min3(xmn + a, xmn + a + nx, xmn + a + 2 * nx, ymn + b, nx);
            max3(xmx + a, xmx + a + nx, xmx + a + 2 * nx, ymx + b, nx);
        }
    /* z pass and the rule, row by row in runs of one brick each */
    const int32_t B = m->B;
    const size_t slice = (size_t)ny * nx;
    /* flags only and the box inside one brick: done at its first occupied voxel */
    int single = m->flags_only;
    for (int a = 0; a < 3; a++) single &= o[a] / B == (o[a] + n[a] - 1) / B;
    uint64_t count = 0;
    for (int32_t k = 0; k < nz; k++)
        for (int32_t j = 0; j < ny; j++) {
            const size_t a = (size_t)k * slice + (size_t)j * nx;
            uint8_t *mrow = m->mask ? m->mask + (uint64_t)(o[2] + k) * c->stride_z +
                                          (uint64_t)(o[1] + j) * c->stride_y + (uint64_t)o[0]
                                    : NULL;
            uint8_t *frow = m->flags + ((size_t)((o[2] + k) / B) * m->nb[1] + (size_t)((o[1] + j) / B)) * m->nb[0];
            min3(ymn + a, ymn + a + slice, ymn + a + 2 * slice, lo, nx);
            max3(ymx + a, ymx + a + slice, ymx + a + 2 * slice, hi, nx);
            for (int32_t x0 = 0; x0 < nx;) {
                const int32_t bx = (o[0] + x0) / B;
                const int32_t x1 = (bx + 1) * B - o[0] < nx ? (bx + 1) * B - o[0] : nx;
                if (m->flags_only && frow[bx]) {
                    x0 = x1;
                    continue;
                }
                /* The union of the run's neighbourhood ranges: when the TF is
                 * invisible on it, on every one of them too. */
                float rmn = INFINITY, rmx = -INFINITY;
                for (int32_t x = x0; x < x1; x++) {
                    rmn = lo[x] < rmn ? lo[x] : rmn;
                    rmx = hi[x] > rmx ? hi[x] : rmx;
                }
                if (!(rmn <= rmx) || !ess_tf_range_visible(&c->lut, c->alpha_prefix, rmn, rmx)) {
                    if (mrow) memset(mrow + x0, 0, (size_t)(x1 - x0));
                    x0 = x1;
                    continue;
                }
                int any = 0;
                for (int32_t x = x0; x < x1; x++) {
                    /* min > max: an all-NaN neighbourhood, nothing there can be seen */
                    const int occ = lo[x] <= hi[x] && ess_tf_range_visible(&c->lut, c->alpha_prefix, lo[x], hi[x]);
                    if (mrow) mrow[x] = (uint8_t)occ;
                    count += (uint64_t)occ;
                    any |= occ;
                    if (occ && m->flags_only) break;
                }
                if (any) {
                    frow[bx] = 1;
                    if (single) return count;
                }
                x0 = x1;
            }
        }
    return count;
}

ess_status omp_classify_bricks(omp_ctx *c, uint32_t brick, uint8_t *mask, uint8_t *flags, uint64_t *occupied_out,
                               ess_error *err)
{
    if (!c->vol || !c->table) return ess_fail(err, ESS_E_INTERNAL, "omp: classify before load_volume/set_tf");
    if (brick < 1 || brick > (1u << 30)) return ess_fail(err, ESS_E_INTERNAL, "omp: classify with brick size %u", brick);
    brick_map m;
    m.B = (int32_t)brick;
    for (int a = 0; a < 3; a++) m.nb[a] = (int32_t)(((int64_t)c->dims[a] + m.B - 1) / m.B);
    m.flags = flags;
    m.mask = mask;
    m.flags_only = !mask && !occupied_out;
    /* A unit: g^3 whole bricks, about SUB voxels wide, or for bricks above
     * SUB one brick, cut into boxes of at most SUB. One thread owns a unit
     * and so the flags of its bricks. */
    const int32_t g = m.B < SUB ? SUB / m.B : 1;
    const int32_t U = g * m.B;
    memset(flags, 0, (size_t)m.nb[0] * m.nb[1] * m.nb[2]);
    int32_t nu[3];
    for (int a = 0; a < 3; a++) nu[a] = (m.nb[a] + g - 1) / g;
    const int64_t units = (int64_t)nu[0] * nu[1] * nu[2];
    uint64_t occupied = 0;
    int failed = 0;

#pragma omp parallel reduction(+ : occupied) reduction(| : failed)
    {
        float *scratch = malloc(sizeof(float) * SCRATCH_FLOATS);
        if (!scratch) failed = 1;
#pragma omp for schedule(dynamic, 4)
        for (int64_t u = 0; u < units; u++) {
            if (!scratch) continue;
            const int64_t ui[3] = {u % nu[0], (u / nu[0]) % nu[1], u / ((int64_t)nu[0] * nu[1])};
            int32_t ulo[3], uhi[3];
            for (int a = 0; a < 3; a++) {
                int64_t l = ui[a] * U, e = l + U;
                ulo[a] = (int32_t)l;
                uhi[a] = e < c->dims[a] ? (int32_t)e : c->dims[a];
            }
            /* a brick above SUB is done once one of its boxes is occupied */
            const uint8_t *one = g == 1 ? flags + ((size_t)ui[2] * m.nb[1] + (size_t)ui[1]) * m.nb[0] + (size_t)ui[0]
                                        : NULL;
            int32_t o[3], n[3];
            for (o[2] = ulo[2]; o[2] < uhi[2]; o[2] += SUB) {
                n[2] = uhi[2] - o[2] < SUB ? uhi[2] - o[2] : SUB;
                for (o[1] = ulo[1]; o[1] < uhi[1]; o[1] += SUB) {
                    n[1] = uhi[1] - o[1] < SUB ? uhi[1] - o[1] : SUB;
                    for (o[0] = ulo[0]; o[0] < uhi[0]; o[0] += SUB) {
                        n[0] = uhi[0] - o[0] < SUB ? uhi[0] - o[0] : SUB;
                        if (m.flags_only && one && *one) continue;
                        occupied += classify_box(c, &m, o, n, scratch);
                    }
                }
            }
        }
        free(scratch);
    }
    if (failed) return ess_fail(err, ESS_E_NOMEM, "omp: out of memory for classification scratch");
    if (occupied_out) *occupied_out = occupied;
    return ESS_OK;
}

ess_status omp_classify(void *ctx, uint8_t *mask, ess_classify_result *res, ess_phases *ph,
                        ess_error *err)
{
    omp_ctx *c = ctx;
    if (!c->vol || !c->table) return ess_fail(err, ESS_E_INTERNAL, "omp: classify before load_volume/set_tf");
    double t0 = omp_now_ms();
    const size_t nb = (size_t)((c->dims[0] + BRICK - 1) / BRICK) * (size_t)((c->dims[1] + BRICK - 1) / BRICK) *
                      (size_t)((c->dims[2] + BRICK - 1) / BRICK);
    uint8_t *bricks = malloc(nb);
    if (!bricks) return ess_fail(err, ESS_E_NOMEM, "omp: out of memory for brick flags");
    uint64_t occupied = 0;
    ess_status st = omp_classify_bricks(c, BRICK, mask, bricks, &occupied, err);
    if (st) {
        free(bricks);
        return st;
    }
    uint64_t nonempty = 0;
    for (size_t i = 0; i < nb; i++) nonempty += bricks[i];
    free(bricks);
    res->occupied_voxels = occupied;
    res->nonempty_bricks = nonempty;
    res->bricks = nb;
    ess_phases_add(ph, "classify", omp_now_ms() - t0);
    return ESS_OK;
}
