/* Occupancy bricks and their summed volume tables (see svt.h).
 *
 * Classification works brick by brick on each brick's 34^3 halo (read a row
 * of bricks at a time), so no voxel-sized mask is ever allocated: a
 * 2048x2048x1920 volume needs only the storage of its mixed bricks (1/8 byte
 * per voxel of bits plus 2 bytes per voxel of table), and empty bricks, the
 * bulk of a sparse volume, cost one min/max pass over their halo. The rule is
 * the one of classify.h, computed separably (a 3-wide min/max along x, then
 * y, then z) as the backend's omp_classify does; both give the same
 * occupancy bit for bit (tests/test_svt.c compares them). */
#include <limits.h>
#include <math.h>
#include <omp.h>
#include <stdlib.h>
#include <string.h>

#include "svt.h"

/* ---- the visibility rule ------------------------------------------------ */

/* For integer voxels the rule needs only one table: minhi[v - offset] is the
 * least integer maximum that makes [v, max] visible (one past the largest
 * value when none does). Visibility of [lo, hi] only grows with hi, so a
 * voxel is occupied iff max >= minhi[min]; and it only grows as lo falls, so
 * minhi never decreases and a two-pointer walk builds it with about two tests
 * per value. The tests are ess_tf_range_visible on the float values, what
 * omp_classify computes. */
typedef struct svt_rule {
    const ess_tf_lut *lut;
    const uint32_t *prefix;
    int32_t *minhi;
    int32_t offset, values;
} svt_rule;

static ess_status rule_init(svt_rule *r, const ess_volume *vol, const ess_tf_lut *lut, const uint32_t *prefix,
                            ess_error *err)
{
    memset(r, 0, sizeof *r);
    r->lut = lut;
    r->prefix = prefix;
    switch (vol->type) {
    case ESS_VOXEL_U8: r->values = 256; break;
    case ESS_VOXEL_U16: r->values = 65536; break;
    case ESS_VOXEL_I16: r->values = 65536; r->offset = -32768; break;
    default: return ESS_OK; /* floats: no table */
    }
    r->minhi = malloc(sizeof(int32_t) * (size_t)r->values);
    if (!r->minhi) return ess_fail(err, ESS_E_NOMEM, "omp kd: out of memory for the visibility table");
    int32_t hi = 0;
    for (int32_t lo = 0; lo < r->values; lo++) {
        if (hi < lo) hi = lo;
        while (hi < r->values &&
               !ess_tf_range_visible(lut, prefix, (float)(lo + r->offset), (float)(hi + r->offset)))
            hi++;
        r->minhi[lo] = hi + r->offset; /* a value: compared with maxima as read */
    }
    return ESS_OK;
}

/* ---- one brick ---------------------------------------------------------- */

/* Scratch of one thread: the two intermediate passes, as raw bytes sized
 * for the widest working type (float). */
#define HALO (SVT_BRICK + 2)
#define SCRATCH_BYTES (sizeof(float) * (2 * (size_t)SVT_BRICK * HALO * HALO + 2 * (size_t)SVT_BRICK * SVT_BRICK * HALO))

static inline int32_t clampi(int32_t v, int32_t lo, int32_t hi) { return v < lo ? lo : (v > hi ? hi : v); }

/* A brick's geometry: voxels [o, o+n) per axis, and the strides. */
typedef struct brick_geom {
    int32_t o[3], n[3], dims[3];
    uint64_t sy, sz;
} brick_geom;

/* The 3-wide min and max of rows, one function each so that restrict
 * parameters let the compiler vectorize them (16 lanes for uint8). */
#define DEFINE_ROWS(SUF, W, MIN, MAX)                                                                   \
    static void shift3_##SUF(const W *restrict in, W *restrict omn, W *restrict omx, int32_t n)          \
    {                                                                                                   \
        for (int32_t x = 0; x < n; x++) {                                                               \
            omn[x] = MIN(MIN(in[x], in[x + 1]), in[x + 2]);                                             \
            omx[x] = MAX(MAX(in[x], in[x + 1]), in[x + 2]);                                             \
        }                                                                                               \
    }                                                                                                   \
    static void min3_##SUF(const W *restrict a, const W *restrict b, const W *restrict c, W *restrict o, \
                           int32_t n)                                                                   \
    {                                                                                                   \
        for (int32_t x = 0; x < n; x++) o[x] = MIN(MIN(a[x], b[x]), c[x]);                              \
    }                                                                                                   \
    static void max3_##SUF(const W *restrict a, const W *restrict b, const W *restrict c, W *restrict o, \
                           int32_t n)                                                                   \
    {                                                                                                   \
        for (int32_t x = 0; x < n; x++) o[x] = MAX(MAX(a[x], b[x]), c[x]);                              \
    }                                                                                                   \
    static void range_##SUF(const W *restrict v, int32_t n, W *mn, W *mx)                               \
    {                                                                                                   \
        W a = *mn, b = *mx;                                                                             \
        for (int32_t x = 0; x < n; x++) {                                                               \
            a = MIN(a, v[x]);                                                                           \
            b = MAX(b, v[x]);                                                                           \
        }                                                                                               \
        *mn = a;                                                                                        \
        *mx = b;                                                                                        \
    }

/* One brick, in the working type W (the stored integer type itself, so that
 * the min/max passes run on 8- and 16-bit lanes; float for floats). Its halo
 * of (n+2)^3 values comes as rows of n+2 (row (k, j) at base + (k*(ny+2) +
 * j)*stride) in which the volume's edge voxels are repeated where the brick
 * touches an edge, so every output of the three separable passes is a plain
 * 3-wide min/max. When the TF is invisible on the halo's whole range (most
 * bricks of a sparse volume) the brick is empty without further work.
 * SKIP(r, gmn, rowmax) says that no voxel of a row whose maxima stay below
 * rowmax can be occupied (for integers: every minimum is >= gmn, and minhi
 * only grows). Returns the occupied count; bits gets the voxels. */
#define DEFINE_BRICK(SUF, W, MIN, MAX, OCC, LOWEST, HIGHEST, VALID, SKIP)                              \
    static int64_t brick_##SUF(const svt_rule *r, const W *base, size_t stride, const brick_geom *g,     \
                               void *scratch, uint32_t *bits)                                           \
    {                                                                                                   \
        const int32_t nx = g->n[0], ny = g->n[1], nz = g->n[2];                                         \
        const int32_t hx = nx + 2, hy = ny + 2, hz = nz + 2;                                            \
        W *xmn = scratch, *xmx = xmn + (size_t)SVT_BRICK * HALO * HALO;                                 \
        W *ymn = xmx + (size_t)SVT_BRICK * HALO * HALO, *ymx = ymn + (size_t)SVT_BRICK * SVT_BRICK * HALO; \
        W gmn = HIGHEST, gmx = LOWEST;                                                                  \
        for (int32_t rr = 0; rr < hz * hy; rr++) range_##SUF(base + (size_t)rr * stride, hx, &gmn, &gmx); \
        if (!(VALID(gmn)) || !(OCC(r, gmn, gmx))) return 0;                                             \
        /* x pass: (hz*hy rows) x nx */                                                                 \
        for (int32_t rr = 0; rr < hz * hy; rr++)                                                        \
            shift3_##SUF(base + (size_t)rr * stride, xmn + (size_t)rr * nx, xmx + (size_t)rr * nx, nx); \
        /* y pass: hz slices of ny x nx */                                                              \
        for (int32_t k = 0; k < hz; k++)                                                                \
            for (int32_t j = 0; j < ny; j++) {                                                          \
                const size_t a = ((size_t)k * hy + j) * nx, o = ((size_t)k * ny + j) * nx;              \
                min3_##SUF(xmn + a, xmn + a + nx, xmn + a + 2 * nx, ymn + o, nx);                       \
                max3_##SUF(xmx + a, xmx + a + nx, xmx + a + 2 * nx, ymx + o, nx);                       \
            }                                                                                           \
        /* z pass and the rule */                                                                       \
        int64_t count = 0;                                                                              \
        memset(bits, 0, sizeof(uint32_t) * SVT_WORDS);                                                  \
        const size_t slice = (size_t)ny * nx;                                                           \
        W lo[SVT_BRICK], hi[SVT_BRICK];                                                                 \
        for (int32_t k = 0; k < nz; k++)                                                                \
            for (int32_t j = 0; j < ny; j++) {                                                          \
                const size_t a = (size_t)k * slice + (size_t)j * nx;                                    \
                max3_##SUF(ymx + a, ymx + a + slice, ymx + a + 2 * slice, hi, nx);                      \
                W rowmax = LOWEST;                                                                      \
                for (int32_t x = 0; x < nx; x++) rowmax = MAX(rowmax, hi[x]);                           \
                if (SKIP(r, gmn, rowmax)) continue;                                                     \
                min3_##SUF(ymn + a, ymn + a + slice, ymn + a + 2 * slice, lo, nx);                      \
                uint32_t w = 0;                                                                         \
                for (int32_t x = 0; x < nx; x++) w |= (uint32_t)((VALID(lo[x])) && (OCC(r, lo[x], hi[x]))) << x; \
                bits[k * SVT_BRICK + j] = w;                                                            \
                count += popcount32(w);                                                                 \
            }                                                                                           \
        return count;                                                                                   \
    }

/* Without -mpopcnt __builtin_popcount is a library call. */
static inline int popcount32(uint32_t v)
{
    v = v - ((v >> 1) & 0x55555555u);
    v = (v & 0x33333333u) + ((v >> 2) & 0x33333333u);
    return (int)((((v + (v >> 4)) & 0x0f0f0f0fu) * 0x01010101u) >> 24);
}

#define IMIN(a, b) ((a) < (b) ? (a) : (b))
#define IMAX(a, b) ((a) > (b) ? (a) : (b))
#define IOCC(r, lo, hi) ((int32_t)(hi) >= (r)->minhi[(int32_t)(lo) - (r)->offset])
#define IVALID(v) 1
/* fminf/fmaxf ignore NaN, as omp_classify's do; an all-NaN neighbourhood
 * stays NaN and is unoccupied. */
#define FOCC(r, lo, hi) ess_tf_range_visible((r)->lut, (r)->prefix, (lo), (hi))
#define FVALID(v) ((v) == (v))
#define ISKIP(r, gmn, rowmax) ((int32_t)(rowmax) < (r)->minhi[(int32_t)(gmn) - (r)->offset])
#define FSKIP(r, gmn, rowmax) 0

DEFINE_ROWS(u8, uint8_t, IMIN, IMAX)
DEFINE_ROWS(u16, uint16_t, IMIN, IMAX)
DEFINE_ROWS(i16, int16_t, IMIN, IMAX)
DEFINE_ROWS(f32, float, fminf, fmaxf)
DEFINE_BRICK(u8, uint8_t, IMIN, IMAX, IOCC, 0, UINT8_MAX, IVALID, ISKIP)
DEFINE_BRICK(u16, uint16_t, IMIN, IMAX, IOCC, 0, UINT16_MAX, IVALID, ISKIP)
DEFINE_BRICK(i16, int16_t, IMIN, IMAX, IOCC, INT16_MIN, INT16_MAX, IVALID, ISKIP)
DEFINE_BRICK(f32, float, fminf, fmaxf, FOCC, NAN, NAN, FVALID, FSKIP)

/* A row of bricks (up to UNIT_BRICKS along x) reads its halo rows whole,
 * front to back: long sequential runs the hardware prefetcher can follow,
 * where a brick alone would read 34 short pieces 34 times over. Each row is
 * padded with the edge voxels repeated and converted to the working type
 * (float64 to float, as omp_row_to_float does). */
#define UNIT_BRICKS 64
#define DEFINE_FILL(SUF, T, W)                                                                          \
    static void fill_##SUF(const T *data, const brick_geom *g, int32_t xa, int32_t xb, W *buf, size_t stride) \
    {                                                                                                   \
        const int32_t hy = g->n[1] + 2, hz = g->n[2] + 2;                                               \
        for (int32_t k = 0; k < hz; k++) {                                                              \
            const int32_t z = clampi(g->o[2] - 1 + k, 0, g->dims[2] - 1);                               \
            for (int32_t j = 0; j < hy; j++) {                                                          \
                const int32_t y = clampi(g->o[1] - 1 + j, 0, g->dims[1] - 1);                           \
                const T *restrict src = data + (uint64_t)z * g->sz + (uint64_t)y * g->sy;               \
                W *restrict dst = buf + ((size_t)k * hy + j) * stride;                                  \
                dst[0] = (W)src[xa > 0 ? xa - 1 : 0];                                                   \
                for (int32_t x = xa; x < xb; x++) dst[1 + x - xa] = (W)src[x];                          \
                dst[1 + xb - xa] = (W)src[xb < g->dims[0] ? xb : g->dims[0] - 1];                       \
            }                                                                                           \
        }                                                                                               \
    }
DEFINE_FILL(u8, uint8_t, uint8_t)
DEFINE_FILL(u16, uint16_t, uint16_t)
DEFINE_FILL(i16, int16_t, int16_t)
DEFINE_FILL(f32, float, float)
DEFINE_FILL(f64, double, float)

/* ---- the classification pass ------------------------------------------- */

void omp_svt_free(omp_svt *s)
{
    free(s->slot);
    free(s->count);
    free(s->bits);
    free(s->table);
    free(s->summary);
    free(s->prefix);
    memset(s, 0, sizeof *s);
}

ess_status omp_svt_classify(const ess_volume *vol, const ess_tf_lut *lut, const uint32_t *alpha_prefix,
                            omp_svt *s, ess_error *err)
{
    memset(s, 0, sizeof *s);
    for (int a = 0; a < 3; a++) {
        if (vol->dims[a] == 0 || vol->dims[a] > ESS_MAX_AXIS)
            return ess_fail(err, ESS_E_INPUT, "omp kd: volume axis %d has %llu voxels", a,
                            (unsigned long long)vol->dims[a]);
        s->dims[a] = (int32_t)vol->dims[a];
        s->nb[a] = (s->dims[a] + SVT_BRICK - 1) / SVT_BRICK;
    }
    s->bricks = (uint64_t)s->nb[0] * s->nb[1] * s->nb[2];
    svt_rule rule;
    ess_status st = rule_init(&rule, vol, lut, alpha_prefix, err);
    if (st) return st;
    s->slot = malloc(s->bricks * sizeof *s->slot);
    s->count = malloc(s->bricks * sizeof *s->count);
    uint32_t **tmp = calloc(s->bricks, sizeof *tmp);
    if (!s->slot || !s->count || !tmp) {
        free(tmp);
        free(rule.minhi);
        omp_svt_free(s);
        return ess_fail(err, ESS_E_NOMEM, "omp kd: out of memory for %llu brick records",
                        (unsigned long long)s->bricks);
    }
    const int64_t bricks = (int64_t)s->bricks;
    int failed = 0;
    const int64_t ux = (s->nb[0] + UNIT_BRICKS - 1) / UNIT_BRICKS;
    const int64_t units = ux * s->nb[1] * s->nb[2];
    const size_t wsize = vol->type == ESS_VOXEL_U8 ? 1 : vol->type == ESS_VOXEL_U16 || vol->type == ESS_VOXEL_I16 ? 2 : 4;
    const int32_t unit_x = s->dims[0] < UNIT_BRICKS * SVT_BRICK ? s->dims[0] : UNIT_BRICKS * SVT_BRICK;
    const size_t stride = (size_t)unit_x + 2;
    for (int64_t b = 0; b < bricks; b++) {
        s->count[b] = 0;
        s->slot[b] = SVT_EMPTY;
    }
#pragma omp parallel reduction(| : failed)
    {
        uint32_t bits[SVT_WORDS];
        void *sc = malloc(SCRATCH_BYTES);
        void *rows = malloc(wsize * stride * HALO * HALO);
        int ok = sc && rows;
        if (!ok) failed = 1;
#pragma omp for schedule(dynamic, 1)
        for (int64_t u = 0; u < units; u++) {
            if (!ok) continue;
            const int32_t bx0 = (int32_t)(u % ux) * UNIT_BRICKS;
            const int32_t bx1 = bx0 + UNIT_BRICKS < s->nb[0] ? bx0 + UNIT_BRICKS : s->nb[0];
            const int64_t by = (u / ux) % s->nb[1], bz = u / (ux * s->nb[1]);
            brick_geom g;
            g.o[1] = (int32_t)by * SVT_BRICK;
            g.o[2] = (int32_t)bz * SVT_BRICK;
            for (int a = 0; a < 3; a++) g.dims[a] = s->dims[a];
            for (int a = 1; a < 3; a++) g.n[a] = s->dims[a] - g.o[a] < SVT_BRICK ? s->dims[a] - g.o[a] : SVT_BRICK;
            g.sy = vol->dims[0];
            g.sz = vol->dims[0] * vol->dims[1];
            const int32_t xa = bx0 * SVT_BRICK, xb = bx1 * SVT_BRICK < s->dims[0] ? bx1 * SVT_BRICK : s->dims[0];
            switch (vol->type) {
            case ESS_VOXEL_U8: fill_u8((const uint8_t *)vol->data, &g, xa, xb, rows, stride); break;
            case ESS_VOXEL_U16: fill_u16((const uint16_t *)vol->data, &g, xa, xb, rows, stride); break;
            case ESS_VOXEL_I16: fill_i16((const int16_t *)vol->data, &g, xa, xb, rows, stride); break;
            case ESS_VOXEL_F32: fill_f32((const float *)vol->data, &g, xa, xb, rows, stride); break;
            case ESS_VOXEL_F64: fill_f64((const double *)vol->data, &g, xa, xb, rows, stride); break;
            default: break;
            }
            for (int32_t bx = bx0; bx < bx1; bx++) {
                g.o[0] = bx * SVT_BRICK;
                g.n[0] = s->dims[0] - g.o[0] < SVT_BRICK ? s->dims[0] - g.o[0] : SVT_BRICK;
                const uint64_t cells = (uint64_t)g.n[0] * (uint64_t)g.n[1] * (uint64_t)g.n[2];
                /* the brick's halo rows start at its voxel o - 1, padded index o - xa */
                const size_t off = (size_t)(g.o[0] - xa);
                int64_t n = 0;
                switch (vol->type) {
                case ESS_VOXEL_U8: n = brick_u8(&rule, (const uint8_t *)rows + off, stride, &g, sc, bits); break;
                case ESS_VOXEL_U16: n = brick_u16(&rule, (const uint16_t *)rows + off, stride, &g, sc, bits); break;
                case ESS_VOXEL_I16: n = brick_i16(&rule, (const int16_t *)rows + off, stride, &g, sc, bits); break;
                case ESS_VOXEL_F32:
                case ESS_VOXEL_F64: n = brick_f32(&rule, (const float *)rows + off, stride, &g, sc, bits); break;
                default: break;
                }
                const uint64_t b = ((uint64_t)bz * s->nb[1] + (uint64_t)by) * s->nb[0] + (uint64_t)bx;
                s->count[b] = (uint32_t)n;
                if (n == 0) continue;
                if ((uint64_t)n == cells) {
                    s->slot[b] = SVT_FULL;
                    continue;
                }
                tmp[b] = malloc(sizeof bits);
                if (!tmp[b]) {
                    failed = 1;
                    continue;
                }
                memcpy(tmp[b], bits, sizeof bits);
            }
        }
        free(rows);
        free(sc);
    }
    free(rule.minhi);
    /* Mixed bricks get their slots in brick order: the layout depends on the
     * data only, not on which thread finished first. */
    uint64_t mixed = 0, total = 0;
    for (int64_t b = 0; b < bricks; b++) {
        total += s->count[b];
        if (tmp[b]) mixed++;
    }
    s->bits = failed ? NULL : malloc((mixed ? mixed : 1) * sizeof(uint32_t) * SVT_WORDS);
    if (!s->bits) failed = 1;
    uint64_t k = 0;
    for (int64_t b = 0; b < bricks; b++) {
        if (!tmp[b]) continue;
        if (!failed) {
            memcpy(s->bits + k * SVT_WORDS, tmp[b], sizeof(uint32_t) * SVT_WORDS);
            s->slot[b] = (int32_t)k;
        }
        k++;
        free(tmp[b]);
    }
    free(tmp);
    if (failed) {
        omp_svt_free(s);
        return ess_fail(err, ESS_E_NOMEM, "omp kd: out of memory for the occupancy bits of %llu bricks",
                        (unsigned long long)mixed);
    }
    s->mixed = mixed;
    s->total = total;
    return ESS_OK;
}

/* ---- the tables ---------------------------------------------------------- */

#define PIDX(s, i, j, k) (((uint64_t)(k) * ((uint64_t)(s)->nb[1] + 1) + (uint64_t)(j)) * ((uint64_t)(s)->nb[0] + 1) + (uint64_t)(i))

ess_status omp_svt_tables(omp_svt *s, ess_error *err)
{
    const uint64_t np = ((uint64_t)s->nb[0] + 1) * ((uint64_t)s->nb[1] + 1) * ((uint64_t)s->nb[2] + 1);
    s->prefix = calloc(np, sizeof *s->prefix);
    s->table = malloc((s->mixed ? s->mixed : 1) * sizeof(uint16_t) * SVT_CELLS);
    s->summary = malloc((s->mixed ? s->mixed : 1) * sizeof *s->summary);
    if (!s->prefix || !s->table || !s->summary)
        return ess_fail(err, ESS_E_NOMEM, "omp kd: out of memory for the SVTs of %llu mixed bricks (%.2f GiB)",
                        (unsigned long long)s->mixed, (double)s->mixed * SVT_CELLS * 2.0 / (1u << 30));
    /* In-byte prefix counts: a row's 32 prefixes are four table rows plus
     * the counts of the bytes before, 8 lanes at a time. */
    uint16_t byte_prefix[256][8];
    for (int v = 0; v < 256; v++) {
        int run = 0;
        for (int i = 0; i < 8; i++) {
            run += (v >> i) & 1;
            byte_prefix[v][i] = (uint16_t)run;
        }
    }
    const int64_t mixed = (int64_t)s->mixed;
#pragma omp parallel for schedule(dynamic, 4)
    for (int64_t m = 0; m < mixed; m++) {
        const uint32_t *bits = s->bits + (uint64_t)m * SVT_WORDS;
        uint16_t *t = s->table + (uint64_t)m * SVT_CELLS;
        svt_summary *sm = &s->summary[m];
        memset(sm->pxy, 0, sizeof sm->pxy);
        for (int i = 0; i < SVT_BRICK; i++) {
            sm->y_zmin[i] = sm->z_ymin[i] = INT8_MAX;
            sm->y_zmax[i] = sm->z_ymax[i] = -1;
        }
        for (int z = 0; z < SVT_BRICK; z++) {
            uint16_t *sl = t + (size_t)z * SVT_BRICK * SVT_BRICK;
            uint32_t acc = 0;
            /* the slice's 2-D prefix ... */
            for (int y = 0; y < SVT_BRICK; y++) {
                const uint32_t w = bits[z * SVT_BRICK + y];
                uint16_t *row = sl + y * SVT_BRICK;
                if (w) {
                    acc |= w;
                    sm->pxy[y] |= w;
                    if (sm->y_zmin[y] == INT8_MAX) sm->y_zmin[y] = (int8_t)z;
                    sm->y_zmax[y] = (int8_t)z;
                    if (sm->z_ymin[z] == INT8_MAX) sm->z_ymin[z] = (int8_t)y;
                    sm->z_ymax[z] = (int8_t)y;
                }
                uint16_t base = 0;
                for (int k = 0; k < 4; k++) {
                    const uint8_t byte = (uint8_t)(w >> (8 * k));
                    const uint16_t *bp = byte_prefix[byte];
                    uint16_t *o = row + 8 * k;
                    if (y) {
                        const uint16_t *up = o - SVT_BRICK;
                        for (int i = 0; i < 8; i++) o[i] = (uint16_t)(bp[i] + base + up[i]);
                    } else {
                        for (int i = 0; i < 8; i++) o[i] = (uint16_t)(bp[i] + base);
                    }
                    base = (uint16_t)(base + bp[7]);
                }
            }
            sm->pxz[z] = acc;
            /* ... plus everything below it */
            if (z) {
                const uint16_t *below = sl - SVT_BRICK * SVT_BRICK;
                for (int i = 0; i < SVT_BRICK * SVT_BRICK; i++) sl[i] = (uint16_t)(sl[i] + below[i]);
            }
        }
    }
    for (int32_t k = 1; k <= s->nb[2]; k++)
        for (int32_t j = 1; j <= s->nb[1]; j++)
            for (int32_t i = 1; i <= s->nb[0]; i++) {
                uint64_t b = ((uint64_t)(k - 1) * s->nb[1] + (uint64_t)(j - 1)) * s->nb[0] + (uint64_t)(i - 1);
                s->prefix[PIDX(s, i, j, k)] = s->count[b] + s->prefix[PIDX(s, i - 1, j, k)] +
                                              s->prefix[PIDX(s, i, j - 1, k)] + s->prefix[PIDX(s, i, j, k - 1)] -
                                              s->prefix[PIDX(s, i - 1, j - 1, k)] -
                                              s->prefix[PIDX(s, i - 1, j, k - 1)] -
                                              s->prefix[PIDX(s, i, j - 1, k - 1)] +
                                              s->prefix[PIDX(s, i - 1, j - 1, k - 1)];
            }
    return ESS_OK;
}

/* ---- queries ------------------------------------------------------------- */

static inline int32_t sat(const uint16_t *t, int32_t x, int32_t y, int32_t z)
{
    return (x < 0 || y < 0 || z < 0) ? 0 : t[((size_t)z * SVT_BRICK + (size_t)y) * SVT_BRICK + (size_t)x];
}

/* Occupied voxels of a mixed brick's table in the local box [l, h). */
static inline int32_t table_count(const uint16_t *t, const int32_t l[3], const int32_t h[3])
{
    const int32_t x0 = l[0] - 1, y0 = l[1] - 1, z0 = l[2] - 1, x1 = h[0] - 1, y1 = h[1] - 1, z1 = h[2] - 1;
    return sat(t, x1, y1, z1) - sat(t, x0, y1, z1) - sat(t, x1, y0, z1) - sat(t, x1, y1, z0) +
           sat(t, x0, y0, z1) + sat(t, x0, y1, z0) + sat(t, x1, y0, z0) - sat(t, x0, y0, z0);
}

/* Occupied voxels of brick b in the local box [l, h) (inside the volume). */
static inline uint64_t brick_count(const omp_svt *s, uint64_t b, const int32_t l[3], const int32_t h[3])
{
    int32_t slot = s->slot[b];
    if (slot == SVT_EMPTY) return 0;
    if (slot == SVT_FULL) return (uint64_t)(h[0] - l[0]) * (uint64_t)(h[1] - l[1]) * (uint64_t)(h[2] - l[2]);
    return (uint64_t)table_count(s->table + (uint64_t)slot * SVT_CELLS, l, h);
}

/* Clips [lo, hi) to the volume; 0 if nothing is left. */
static int clip_box(const omp_svt *s, const int32_t lo[3], const int32_t hi[3], int32_t l[3], int32_t h[3])
{
    for (int a = 0; a < 3; a++) {
        l[a] = lo[a] < 0 ? 0 : lo[a];
        h[a] = hi[a] > s->dims[a] ? s->dims[a] : hi[a];
        if (l[a] >= h[a]) return 0;
    }
    return 1;
}

/* Brick b's part of the box [l, h) in local coordinates. */
static inline void local_box(const int32_t bi[3], const int32_t l[3], const int32_t h[3], int32_t ll[3], int32_t lh[3])
{
    for (int a = 0; a < 3; a++) {
        const int32_t o = bi[a] * SVT_BRICK;
        ll[a] = l[a] > o ? l[a] - o : 0;
        lh[a] = h[a] < o + SVT_BRICK ? h[a] - o : SVT_BRICK;
    }
}

uint64_t omp_svt_count(const omp_svt *s, const int32_t lo[3], const int32_t hi[3])
{
    int32_t l[3], h[3];
    if (!clip_box(s, lo, hi, l, h)) return 0;
    int32_t b0[3], b1[3], f0[3], f1[3];
    int inner = 1;
    for (int a = 0; a < 3; a++) {
        b0[a] = l[a] / SVT_BRICK;
        b1[a] = (h[a] - 1) / SVT_BRICK + 1;
        /* bricks the box covers whole (the last one may be clipped by the volume) */
        f0[a] = (l[a] + SVT_BRICK - 1) / SVT_BRICK;
        f1[a] = h[a] == s->dims[a] ? s->nb[a] : h[a] / SVT_BRICK;
        if (f1[a] <= f0[a]) inner = 0;
    }
    uint64_t total = 0;
    if (inner)
        total = s->prefix[PIDX(s, f1[0], f1[1], f1[2])] - s->prefix[PIDX(s, f0[0], f1[1], f1[2])] -
                s->prefix[PIDX(s, f1[0], f0[1], f1[2])] - s->prefix[PIDX(s, f1[0], f1[1], f0[2])] +
                s->prefix[PIDX(s, f0[0], f0[1], f1[2])] + s->prefix[PIDX(s, f0[0], f1[1], f0[2])] +
                s->prefix[PIDX(s, f1[0], f0[1], f0[2])] - s->prefix[PIDX(s, f0[0], f0[1], f0[2])];
    int32_t bi[3], ll[3], lh[3];
    for (bi[2] = b0[2]; bi[2] < b1[2]; bi[2]++)
        for (bi[1] = b0[1]; bi[1] < b1[1]; bi[1]++) {
            const int in_zy = inner && bi[2] >= f0[2] && bi[2] < f1[2] && bi[1] >= f0[1] && bi[1] < f1[1];
            for (bi[0] = b0[0]; bi[0] < b1[0]; bi[0]++) {
                /* a row inside the whole-brick block: only its two ends remain */
                if (in_zy && bi[0] == f0[0]) bi[0] = f1[0];
                if (bi[0] >= b1[0]) break;
                local_box(bi, l, h, ll, lh);
                uint64_t b = ((uint64_t)bi[2] * s->nb[1] + (uint64_t)bi[1]) * s->nb[0] + (uint64_t)bi[0];
                total += brick_count(s, b, ll, lh);
            }
        }
    return total;
}

/* The tight box of a mixed brick's table inside the local box [l, h) that
 * holds at least one occupied voxel: each face moves inward by a binary
 * search on the occupancy of the slab it leaves behind. */
static void table_tight(const uint16_t *t, const int32_t l[3], const int32_t h[3], int32_t tl[3], int32_t th[3])
{
    int32_t bl[3] = {l[0], l[1], l[2]}, bh[3] = {h[0], h[1], h[2]};
    for (int a = 0; a < 3; a++) {
        /* least c with voxels in [bl_a, c] */
        int32_t lo = bl[a], hi = bh[a] - 1;
        while (lo < hi) {
            int32_t mid = lo + (hi - lo) / 2, sh[3] = {bh[0], bh[1], bh[2]};
            sh[a] = mid + 1;
            if (table_count(t, bl, sh) > 0) hi = mid;
            else lo = mid + 1;
        }
        const int32_t first = lo;
        /* greatest c with voxels in [c, bh_a) */
        lo = first;
        hi = bh[a] - 1;
        while (lo < hi) {
            int32_t mid = lo + (hi - lo + 1) / 2, sl[3] = {bl[0], bl[1], bl[2]};
            sl[a] = mid;
            if (table_count(t, sl, bh) > 0) lo = mid;
            else hi = mid - 1;
        }
        bl[a] = first;
        bh[a] = lo + 1;
    }
    for (int a = 0; a < 3; a++) {
        tl[a] = bl[a];
        th[a] = bh[a];
    }
}

int omp_svt_tight(const omp_svt *s, const int32_t lo[3], const int32_t hi[3], int32_t tlo[3], int32_t thi[3])
{
    int32_t l[3], h[3];
    if (!clip_box(s, lo, hi, l, h)) return 0;
    int32_t b0[3], b1[3];
    for (int a = 0; a < 3; a++) {
        b0[a] = l[a] / SVT_BRICK;
        b1[a] = (h[a] - 1) / SVT_BRICK + 1;
    }
    const int64_t nx = b1[0] - b0[0], ny = b1[1] - b0[1], n = nx * ny * (b1[2] - b0[2]);
    int32_t mn0 = INT32_MAX, mn1 = INT32_MAX, mn2 = INT32_MAX, mx0 = INT32_MIN, mx1 = INT32_MIN, mx2 = INT32_MIN;
    /* Each brick's local tight box, merged by min/max: the same result in any
     * order, so the parallel reduction is deterministic. */
#pragma omp parallel for schedule(dynamic, 16) if (n >= 64 && !omp_in_parallel()) \
    reduction(min : mn0, mn1, mn2) reduction(max : mx0, mx1, mx2)
    for (int64_t i = 0; i < n; i++) {
        const int32_t bi[3] = {b0[0] + (int32_t)(i % nx), b0[1] + (int32_t)((i / nx) % ny), b0[2] + (int32_t)(i / (nx * ny))};
        const uint64_t b = ((uint64_t)bi[2] * s->nb[1] + (uint64_t)bi[1]) * s->nb[0] + (uint64_t)bi[0];
        const int32_t slot = s->slot[b];
        if (slot == SVT_EMPTY) continue;
        int32_t ll[3], lh[3], tl[3], th[3];
        local_box(bi, l, h, ll, lh);
        if (slot == SVT_FULL) {
            for (int a = 0; a < 3; a++) {
                tl[a] = ll[a];
                th[a] = lh[a];
            }
        } else {
            const uint16_t *t = s->table + (uint64_t)slot * SVT_CELLS;
            if (table_count(t, ll, lh) == 0) continue;
            table_tight(t, ll, lh, tl, th);
        }
        mn0 = IMIN(mn0, bi[0] * SVT_BRICK + tl[0]);
        mn1 = IMIN(mn1, bi[1] * SVT_BRICK + tl[1]);
        mn2 = IMIN(mn2, bi[2] * SVT_BRICK + tl[2]);
        mx0 = IMAX(mx0, bi[0] * SVT_BRICK + th[0]);
        mx1 = IMAX(mx1, bi[1] * SVT_BRICK + th[1]);
        mx2 = IMAX(mx2, bi[2] * SVT_BRICK + th[2]);
    }
    if (mn0 == INT32_MAX) return 0;
    tlo[0] = mn0;
    tlo[1] = mn1;
    tlo[2] = mn2;
    thi[0] = mx0;
    thi[1] = mx1;
    thi[2] = mx2;
    return 1;
}
