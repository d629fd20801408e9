/* One box of the occupancy walk (occupancy.h): the rule of classify.h on
 * every voxel region of a box of at most 32^3 voxels, from the box's halo,
 * in the stored voxel type, and the reading of halos from the volume.
 *
 * The 27-neighbourhood min and max are computed separably (a 3-wide min/max
 * along x, then y, then z) in the stored integer type (16 lanes for uint8);
 * floats work in float (float64 narrowed as omp_row_to_float does). In a
 * volume that may hold NaN (functions f32), a NaN, ignored by the rule,
 * becomes +inf for the minima and -inf for the maxima as it is read: the
 * passes are plain comparisons, and an all-NaN neighbourhood ends as
 * min > max, unoccupied. A volume without NaN (f32n) skips that mapping,
 * which is then the identity (infinities need none: min and max order them).
 *
 * Everything here is static (see occupancy.h). */
#ifndef ESS_OMP_OCCUPANCY_BOX_H
#define ESS_OMP_OCCUPANCY_BOX_H

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "occupancy_float.h"
#include "omp_backend.h"

#define OCC_BOX 32                       /* largest box edge: a row is one word */
#define OCC_HALO (OCC_BOX + 2)
#define OCC_WORDS (OCC_BOX * OCC_BOX)    /* row (k, j) of a box is word k*32 + j */

/* Bytes of the working type of a voxel type (float64 works in float). */
static inline size_t occ_wsize(ess_voxel_type t)
{
    return t == ESS_VOXEL_U8 ? 1 : t == ESS_VOXEL_U16 || t == ESS_VOXEL_I16 ? 2 : 4;
}

/* ---- the rule ----------------------------------------------------------- */

/* For integer voxels the rule needs only one table: minhi[v - offset] is the
 * least integer maximum that makes [v, max] visible (one past the largest
 * value when none does). Visibility of [lo, hi] only grows with hi, so a
 * region is occupied iff max >= minhi[min]; and it only grows as lo falls, so
 * minhi never decreases and a two-pointer walk builds it with about two tests
 * per value. The tests are ess_tf_range_visible on the float values (integers
 * convert to float exactly): the rule of classify.h, bit for bit. Floats get
 * the same two tables over TF entries instead of values (occupancy_float.h). */
typedef struct omp_occ_rule {
    ess_voxel_type type;
    const ess_tf_lut *lut;
    const uint32_t *prefix;   /* entries+1 running counts of alpha > 0 */
    int32_t *minhi;           /* integer types only */
    int32_t *flat;            /* integer types only, see omp_occ_rule_init */
    int32_t offset, values;
    omp_occ_fentry *ftab;     /* float types only: lut->entries entries */
} omp_occ_rule;

static inline void omp_occ_rule_free(omp_occ_rule *r)
{
    free(r->minhi);
    free(r->flat);
    free(r->ftab);
    r->minhi = r->flat = NULL;
    r->ftab = NULL;
}

static inline ess_status omp_occ_rule_init(omp_occ_rule *r, ess_voxel_type type, const ess_tf_lut *lut,
                                           const uint32_t *prefix, ess_error *err)
{
    memset(r, 0, sizeof *r);
    r->type = type;
    r->lut = lut;
    r->prefix = prefix;
    switch (type) {
    case ESS_VOXEL_U8: r->values = 256; break;
    case ESS_VOXEL_U16: r->values = 65536; break;
    case ESS_VOXEL_I16: r->values = 65536; r->offset = -32768; break;
    case ESS_VOXEL_F32:
    case ESS_VOXEL_F64:
        r->ftab = occ_ftable_new(lut, prefix);
        return r->ftab ? ESS_OK : ess_fail(err, ESS_E_NOMEM, "omp: out of memory for the visibility table");
    default: return ess_fail(err, ESS_E_INTERNAL, "omp: classify of unknown voxel type %d", (int)type);
    }
    r->minhi = malloc(sizeof(int32_t) * (size_t)r->values);
    r->flat = malloc(sizeof(int32_t) * (size_t)r->values);
    if (!r->minhi || !r->flat) {
        omp_occ_rule_free(r);
        return ess_fail(err, ESS_E_NOMEM, "omp: out of memory for the visibility tables");
    }
    int32_t hi = 0;
    for (int32_t lo = 0; lo < r->values; lo++) {
        if (hi < lo) hi = lo;
        while (hi < r->values &&
               !ess_tf_range_visible(lut, prefix, (float)(lo + r->offset), (float)(hi + r->offset)))
            hi++;
        r->minhi[lo] = hi + r->offset; /* a value: compared with maxima as read */
    }
    /* flat[v - offset]: the largest value u such that every minimum lo in
     * [v, u] has minhi[lo] <= max(lo, minhi[v]). For regions with min and
     * max in [v, u] the rule is then max >= minhi[v] (only if: minhi[min] >=
     * minhi[v]; if: max >= max(min, minhi[v]) >= minhi[min]), so a row whose
     * range lies in such a run (most rows, for a TF with one visible band)
     * costs one comparison per voxel instead of a table lookup. A larger v
     * only relaxes the condition, so u never decreases: again a two-pointer
     * walk. */
    int32_t u = 0;
    for (int32_t v = 0; v < r->values; v++) {
        if (u < v) u = v;
        const int32_t m = r->minhi[v];
        while (u < r->values && r->minhi[u] <= (u + r->offset > m ? u + r->offset : m)) u++;
        r->flat[v] = u - 1 + r->offset;
    }
    return ESS_OK;
}

/* ---- early exits ---------------------------------------------------------- */

/* A box cut by a brick grid: the rows of z group gz and y group gy are
 * [z[gz], z[gz+1]) x [y[gy], y[gy+1]), and x[i] holds the bits of brick i
 * along x. Without bricks: one group, no x masks. */
typedef struct omp_occ_groups {
    int32_t nz, ny, nx;
    int32_t z[OCC_BOX + 1], y[OCC_BOX + 1];
    uint32_t x[OCC_BOX];
} omp_occ_groups;

static inline uint32_t occ_bits(int32_t lo, int32_t hi)
{
    return (hi - lo >= 32 ? ~0u : (1u << (hi - lo)) - 1u) << lo;
}

/* Cuts [0, n) where the bricks of edge B (from the volume's origin) end. */
static inline int32_t occ_cuts(int64_t B, int32_t o, int32_t n, int32_t *cut)
{
    int32_t m = 0;
    for (int32_t c = 0; c < n; m++) {
        cut[m] = c;
        const int64_t e = ((int64_t)(o + c) / B + 1) * B - o;
        c = e < n ? (int32_t)e : n;
    }
    cut[m] = n;
    return m;
}

/* The box [o, o+n) in bricks of edge B; B = 0: one group, no early exits. */
static inline void omp_occ_groups_of(omp_occ_groups *g, int64_t B, const int32_t o[3], const int32_t n[3])
{
    if (B <= 0) {
        g->nz = g->ny = 1;
        g->nx = 0;
        g->z[0] = g->y[0] = 0;
        g->z[1] = n[2];
        g->y[1] = n[1];
        return;
    }
    int32_t xc[OCC_BOX + 1];
    g->nx = occ_cuts(B, o[0], n[0], xc);
    for (int32_t i = 0; i < g->nx; i++) g->x[i] = occ_bits(xc[i], xc[i + 1]);
    g->ny = occ_cuts(B, o[1], n[1], g->y);
    g->nz = occ_cuts(B, o[2], n[2], g->z);
}

/* ---- one box -------------------------------------------------------------- */

/* Scratch of one thread: the x and y passes, min and max, sized for the
 * widest working type (float). */
#define OCC_SCRATCH_BYTES                                                                               \
    (sizeof(float) * (2 * (size_t)OCC_BOX * OCC_HALO * OCC_HALO + 2 * (size_t)OCC_BOX * OCC_BOX * OCC_HALO))

/* Without -mpopcnt __builtin_popcount is a library call. */
static inline int occ_popcount(uint32_t v)
{
    v = v - ((v >> 1) & 0x55555555u);
    v = (v & 0x33333333u) + ((v >> 2) & 0x33333333u);
    return (int)((((v + (v >> 4)) & 0x0f0f0f0fu) * 0x01010101u) >> 24);
}

/* Eight bytes as one word, byte i at bits 8i .. 8i+7, and back. */
static inline uint64_t occ_load8(const uint8_t *p)
{
    uint64_t c;
    memcpy(&c, p, 8);
#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_BIG_ENDIAN__
    c = __builtin_bswap64(c);
#endif
    return c;
}
static inline void occ_store8(uint8_t *p, uint64_t c)
{
#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_BIG_ENDIAN__
    c = __builtin_bswap64(c);
#endif
    memcpy(p, &c, 8);
}

/* 32 flags of 0/1 to the bits of a word: 8 at a time, each byte's bit moved
 * to its place by one multiplication. */
static inline uint32_t occ_pack(const uint8_t f[OCC_BOX])
{
    uint32_t w = 0;
    for (int i = 0; i < OCC_BOX / 8; i++)
        w |= (uint32_t)((occ_load8(f + 8 * i) * 0x0102040810204080ull) >> 56) << (8 * i);
    return w;
}

/* One box in the working type W. IN_MN / IN_MX map a value as read to what
 * the minima / maxima see (NaN to +inf / -inf for floats); MIN and MAX are
 * plain comparisons, one function per pass so that restrict parameters let
 * the compiler vectorize. OCC(r, lo, hi) is the rule on a range; it only
 * grows with the range, so a range that holds the neighbourhood ranges of a
 * set of voxels (the box's, a slice's, a row's) rules them all out at once
 * when it is invisible, and most of a sparse volume goes that way. FLAT,
 * THRESH and ABOVE: the one-comparison form of the rule (omp_occ_rule,
 * occupancy_float.h): when FLAT(r, rowmin, rowmax), ABOVE(r, lo, hi, m, f, n)
 * sets f[x] to voxel x's bit from the row's m = THRESH(r, rowmin). RED(acc,
 * OP, v, n) folds v[0..n) into acc with OP (MIN or MAX).
 *
 * The halo of (n+2)^3 values comes as rows of n+2 (row (k, j) at base +
 * (k*(ny+2) + j)*stride), with the range of each of its columns over all its
 * rows in cmn/cmx (made by the fill, over whole rows of boxes). Writes every
 * row's bits to words (rows left out by early exits and rows outside the box
 * are 0) and returns the occupied count, or -1 without touching words when
 * the halo's whole range is invisible. The z pass goes group by group
 * (omp_occ_groups): with early exits a group stops once each of its bricks
 * has an occupied voxel.
 *
 * occ_box_* are kept out of line and specialized for full-width boxes (loops
 * of a known trip count): inlined into the walk's loop nest, with a run-time
 * width, the same code took 25% longer (N-body 1024^3, uint8, one thread). */
#define OCC_DEFINE_BOX(SUF, W, IN_MN, IN_MX, MIN, MAX, OCC, FLAT, THRESH, ABOVE, RED, LOWEST, HIGHEST)  \
    static inline void occ_cols_init_##SUF(W *restrict amn, W *restrict amx, int32_t n)                 \
    {                                                                                                   \
        for (int32_t x = 0; x < n; x++) {                                                               \
            amn[x] = HIGHEST;                                                                           \
            amx[x] = LOWEST;                                                                            \
        }                                                                                               \
    }                                                                                                   \
    /* per lane: amn/amx[x] take in the value v[x] as read */                                           \
    static inline void occ_cols_##SUF(const W *restrict v, W *restrict amn, W *restrict amx, int32_t n) \
    {                                                                                                   \
        for (int32_t x = 0; x < n; x++) {                                                               \
            amn[x] = MIN(amn[x], IN_MN(v[x]));                                                          \
            amx[x] = MAX(amx[x], IN_MX(v[x]));                                                          \
        }                                                                                               \
    }                                                                                                   \
    /* per lane, of minima and maxima already mapped */                                                 \
    static inline void occ_acc_##SUF(const W *restrict mn, const W *restrict mx, W *restrict amn,       \
                                     W *restrict amx, int32_t n)                                        \
    {                                                                                                   \
        for (int32_t x = 0; x < n; x++) {                                                               \
            amn[x] = MIN(amn[x], mn[x]);                                                                \
            amx[x] = MAX(amx[x], mx[x]);                                                                \
        }                                                                                               \
    }                                                                                                   \
    static inline void occ_shift3_##SUF(const W *restrict in, W *restrict omn, W *restrict omx, int32_t n) \
    {                                                                                                   \
        for (int32_t x = 0; x < n; x++) {                                                               \
            omn[x] = MIN(MIN(IN_MN(in[x]), IN_MN(in[x + 1])), IN_MN(in[x + 2]));                        \
            omx[x] = MAX(MAX(IN_MX(in[x]), IN_MX(in[x + 1])), IN_MX(in[x + 2]));                        \
        }                                                                                               \
    }                                                                                                   \
    static inline void occ_min3_##SUF(const W *restrict a, const W *restrict b, const W *restrict c,    \
                                      W *restrict o, int32_t n)                                         \
    {                                                                                                   \
        for (int32_t x = 0; x < n; x++) o[x] = MIN(MIN(a[x], b[x]), c[x]);                              \
    }                                                                                                   \
    static inline void occ_max3_##SUF(const W *restrict a, const W *restrict b, const W *restrict c,    \
                                      W *restrict o, int32_t n)                                         \
    {                                                                                                   \
        for (int32_t x = 0; x < n; x++) o[x] = MAX(MAX(a[x], b[x]), c[x]);                              \
    }                                                                                                   \
    __attribute__((always_inline)) static inline int64_t occ_body_##SUF(                                \
        const omp_occ_rule *r, const W *base, size_t stride, const W *cmn, const W *cmx, const int32_t nx, \
        const int32_t n[3], const omp_occ_groups *gr, void *scratch, uint32_t *words)                   \
    {                                                                                                   \
        const int32_t ny = n[1], nz = n[2], hx = nx + 2, hy = ny + 2, hz = nz + 2;                      \
        W *xmn = scratch, *xmx = xmn + (size_t)OCC_BOX * OCC_HALO * OCC_HALO;                           \
        W *ymn = xmx + (size_t)OCC_BOX * OCC_HALO * OCC_HALO, *ymx = ymn + (size_t)OCC_BOX * OCC_BOX * OCC_HALO; \
        W gmn = HIGHEST, gmx = LOWEST;                                                                  \
        for (int32_t x = 0; x < hx; x++) {                                                              \
            gmn = MIN(gmn, cmn[x]);                                                                     \
            gmx = MAX(gmx, cmx[x]);                                                                     \
        }                                                                                               \
        if (!(OCC(r, gmn, gmx))) return -1;                                                             \
        /* x pass: (hz*hy rows) x nx, and each halo slice's range (the x                                \
         * windows of a row cover all its columns) */                                                   \
        W smn[OCC_HALO], smx[OCC_HALO], amn[OCC_BOX], amx[OCC_BOX];                                     \
        for (int32_t k = 0; k < hz; k++) {                                                              \
            occ_cols_init_##SUF(amn, amx, nx);                                                          \
            for (int32_t rr = k * hy; rr < (k + 1) * hy; rr++) {                                        \
                W *omn = xmn + (size_t)rr * nx, *omx = xmx + (size_t)rr * nx;                           \
                occ_shift3_##SUF(base + (size_t)rr * stride, omn, omx, nx);                             \
                occ_acc_##SUF(omn, omx, amn, amx, nx);                                                  \
            }                                                                                           \
            smn[k] = HIGHEST;                                                                           \
            smx[k] = LOWEST;                                                                            \
            for (int32_t x = 0; x < nx; x++) {                                                          \
                smn[k] = MIN(smn[k], amn[x]);                                                           \
                smx[k] = MAX(smx[k], amx[x]);                                                           \
            }                                                                                           \
        }                                                                                               \
        /* slice k of the box reads halo slices k .. k+2: when the TF is                                \
         * invisible on their range, every voxel of it is unoccupied */                                 \
        uint8_t live[OCC_BOX];                                                                          \
        W kmn[OCC_BOX];                                                                                 \
        for (int32_t k = 0; k < nz; k++) {                                                              \
            kmn[k] = MIN(MIN(smn[k], smn[k + 1]), smn[k + 2]);                                          \
            live[k] = (uint8_t)(OCC(r, kmn[k], MAX(MAX(smx[k], smx[k + 1]), smx[k + 2])));              \
        }                                                                                               \
        /* y pass: the halo slices a live slice reads, ny x nx each */                                  \
        for (int32_t k = 0; k < hz; k++) {                                                              \
            if (!((k < nz && live[k]) || (k >= 1 && k - 1 < nz && live[k - 1]) ||                       \
                  (k >= 2 && k - 2 < nz && live[k - 2])))                                               \
                continue;                                                                               \
            for (int32_t j = 0; j < ny; j++) {                                                          \
                const size_t a = ((size_t)k * hy + j) * nx, o = ((size_t)k * ny + j) * nx;              \
                occ_min3_##SUF(xmn + a, xmn + a + nx, xmn + a + 2 * nx, ymn + o, nx);                   \
                occ_max3_##SUF(xmx + a, xmx + a + nx, xmx + a + 2 * nx, ymx + o, nx);                   \
            }                                                                                           \
        }                                                                                               \
        /* z pass and the rule, group by group */                                                       \
        memset(words, 0, sizeof(uint32_t) * OCC_WORDS);                                                 \
        int64_t count = 0;                                                                              \
        const size_t slice = (size_t)ny * nx;                                                           \
        W lo[OCC_BOX], hi[OCC_BOX];                                                                     \
        for (int32_t gz = 0; gz < gr->nz; gz++)                                                         \
            for (int32_t gy = 0; gy < gr->ny; gy++) {                                                   \
                uint32_t open = ~0u; /* bits of the bricks still without an occupied voxel */           \
                for (int32_t k = gr->z[gz]; k < gr->z[gz + 1] && open; k++) {                           \
                    if (!live[k]) continue;                                                             \
                    for (int32_t j = gr->y[gy]; j < gr->y[gy + 1] && open; j++) {                       \
                        const size_t a = (size_t)k * slice + (size_t)j * nx;                            \
                        occ_max3_##SUF(ymx + a, ymx + a + slice, ymx + a + 2 * slice, hi, nx);          \
                        W rowmax = LOWEST;                                                              \
                        RED(rowmax, MAX, hi, nx);                                                       \
                        /* every minimum of the slice is >= kmn[k] */                                   \
                        if (!(OCC(r, kmn[k], rowmax))) continue;                                        \
                        occ_min3_##SUF(ymn + a, ymn + a + slice, ymn + a + 2 * slice, lo, nx);          \
                        W rowmin = HIGHEST;                                                             \
                        RED(rowmin, MIN, lo, nx);                                                       \
                        if (!(OCC(r, rowmin, rowmax))) continue;                                        \
                        uint8_t f[OCC_BOX];                                                             \
                        if (FLAT(r, rowmin, rowmax)) {                                                  \
                            const W m = (W)(THRESH(r, rowmin));                                         \
                            ABOVE(r, lo, hi, m, f, nx);                                                 \
                        } else                                                                          \
                            for (int32_t x = 0; x < nx; x++) f[x] = (uint8_t)(OCC(r, lo[x], hi[x]));    \
                        for (int32_t x = nx; x < OCC_BOX; x++) f[x] = 0;                                \
                        const uint32_t w = occ_pack(f);                                                 \
                        words[k * OCC_BOX + j] = w;                                                     \
                        count += occ_popcount(w);                                                       \
                        if (w)                                                                          \
                            for (int32_t i = 0; i < gr->nx; i++)                                        \
                                if (w & gr->x[i]) open &= ~gr->x[i];                                    \
                    }                                                                                   \
                }                                                                                       \
            }                                                                                           \
        return count;                                                                                   \
    }                                                                                                   \
    __attribute__((noinline, unused)) static int64_t occ_box_##SUF(const omp_occ_rule *r, const W *base, size_t stride, \
                                                           const W *cmn, const W *cmx, const int32_t n[3], \
                                                           const omp_occ_groups *gr, void *scratch,     \
                                                           uint32_t *words)                             \
    {                                                                                                   \
        if (n[0] == OCC_BOX) return occ_body_##SUF(r, base, stride, cmn, cmx, OCC_BOX, n, gr, scratch, words); \
        return occ_body_##SUF(r, base, stride, cmn, cmx, n[0], n, gr, scratch, words);                  \
    }

#define OCC_IMIN(a, b) ((a) < (b) ? (a) : (b))
#define OCC_IMAX(a, b) ((a) > (b) ? (a) : (b))
#define OCC_ID(v) (v)
#define OCC_IOCC(r, lo, hi) ((int32_t)(hi) >= (r)->minhi[(int32_t)(lo) - (r)->offset])
#define OCC_IFLAT(r, lo, hi) ((int32_t)(hi) <= (r)->flat[(int32_t)(lo) - (r)->offset])
#define OCC_ITHRESH(r, lo) ((r)->minhi[(int32_t)(lo) - (r)->offset])
#define OCC_IABOVE(r, lo, hi, m, f, n) for (int32_t x_ = 0; x_ < (n); x_++) (f)[x_] = (hi)[x_] >= (m)
#define OCC_IRED(acc, OP, v, n) for (int32_t x_ = 0; x_ < (n); x_++) (acc) = OP((acc), (v)[x_])
/* NaN never reaches MIN/MAX (IN_MN/IN_MX replace it, or the volume has
 * none), so plain comparisons give fminf/fmaxf's result. */
#define OCC_FMIN(a, b) ((a) < (b) ? (a) : (b))
#define OCC_FMAX(a, b) ((a) > (b) ? (a) : (b))
#define OCC_NAN_HI(v) ((v) == (v) ? (v) : INFINITY)
#define OCC_NAN_LO(v) ((v) == (v) ? (v) : -INFINITY)

OCC_DEFINE_BOX(u8, uint8_t, OCC_ID, OCC_ID, OCC_IMIN, OCC_IMAX, OCC_IOCC, OCC_IFLAT, OCC_ITHRESH, OCC_IABOVE,
               OCC_IRED, 0, UINT8_MAX)
OCC_DEFINE_BOX(u16, uint16_t, OCC_ID, OCC_ID, OCC_IMIN, OCC_IMAX, OCC_IOCC, OCC_IFLAT, OCC_ITHRESH, OCC_IABOVE,
               OCC_IRED, 0, UINT16_MAX)
OCC_DEFINE_BOX(i16, int16_t, OCC_ID, OCC_ID, OCC_IMIN, OCC_IMAX, OCC_IOCC, OCC_IFLAT, OCC_ITHRESH, OCC_IABOVE,
               OCC_IRED, INT16_MIN, INT16_MAX)
OCC_DEFINE_BOX(f32, float, OCC_NAN_HI, OCC_NAN_LO, OCC_FMIN, OCC_FMAX, OCC_FOCC, OCC_FFLAT, OCC_FTHRESH, OCC_FABOVE,
               OCC_FRED, -INFINITY, INFINITY)
OCC_DEFINE_BOX(f32n, float, OCC_ID, OCC_ID, OCC_FMIN, OCC_FMAX, OCC_FOCC_N, OCC_FFLAT, OCC_FTHRESH, OCC_FABOVE_N,
               OCC_FRED, -INFINITY, INFINITY)

/* ---- halo rows -------------------------------------------------------------- */

static inline int32_t occ_clampi(int32_t v, int32_t lo, int32_t hi) { return v < lo ? lo : (v > hi ? hi : v); }

/* The halo rows of the boxes [xa, xb) x [o1, o1+n1) x [o2, o2+n2): row (k, j)
 * at buf + (k*(n1+2) + j)*stride holds voxels xa-1 .. xb of row (o1-1+j,
 * o2-1+k), every coordinate clamped into the volume, in the working type;
 * cmn/cmx get each column's range over the rows (WSUF: the working type's
 * box functions). The rows a little ahead are prefetched: a row is only a
 * few pages of a stream that jumps at every slice, too short for the
 * hardware prefetcher to get going (10-15% faster on N-body 1024^3). */
#define OCC_AHEAD 2 /* rows */
static inline uint64_t occ_row_at(const int32_t dims[3], int32_t o1, int32_t o2, int32_t hy, int32_t r)
{
    const int32_t y = occ_clampi(o1 - 1 + r % hy, 0, dims[1] - 1), z = occ_clampi(o2 - 1 + r / hy, 0, dims[2] - 1);
    return ((uint64_t)z * (uint64_t)dims[1] + (uint64_t)y) * (uint64_t)dims[0];
}
#define OCC_DEFINE_FILL(SUF, T, W, WSUF)                                                                \
    __attribute__((noinline, unused)) static void occ_fill_##SUF(const T *data, const int32_t dims[3], int32_t o1, \
                                                         int32_t n1, int32_t o2, int32_t n2, int32_t xa, \
                                                         int32_t xb, W *buf, size_t stride, W *cmn, W *cmx) \
    {                                                                                                   \
        const int32_t hy = n1 + 2, hz = n2 + 2;                                                         \
        const int32_t x0 = xa > 0 ? xa - 1 : 0, x1 = xb < dims[0] ? xb : dims[0] - 1;                   \
        occ_cols_init_##WSUF(cmn, cmx, xb - xa + 2);                                                    \
        for (int32_t r = 0; r < hz * hy; r++) {                                                         \
            const char *ahead = (const char *)(data + occ_row_at(dims, o1, o2, hy, r + OCC_AHEAD));     \
            for (const char *p = ahead + sizeof(T) * x0; p <= ahead + sizeof(T) * x1; p += 64)          \
                __builtin_prefetch(p);                                                                  \
            const T *restrict src = data + occ_row_at(dims, o1, o2, hy, r);                             \
            W *restrict dst = buf + (size_t)r * stride;                                                 \
            dst[0] = (W)src[x0];                                                                        \
            for (int32_t x = xa; x < xb; x++) dst[1 + x - xa] = (W)src[x];                              \
            dst[1 + xb - xa] = (W)src[x1];                                                              \
            occ_cols_##WSUF(dst, cmn, cmx, xb - xa + 2);                                                \
        }                                                                                               \
    }
OCC_DEFINE_FILL(u8, uint8_t, uint8_t, u8)
OCC_DEFINE_FILL(u16, uint16_t, uint16_t, u16)
OCC_DEFINE_FILL(i16, int16_t, int16_t, i16)
OCC_DEFINE_FILL(f32, float, float, f32)
OCC_DEFINE_FILL(f64, double, float, f32)
OCC_DEFINE_FILL(f32n, float, float, f32n) /* no NaN in the volume (occupancy.h) */
OCC_DEFINE_FILL(f64n, double, float, f32n)

#endif
