/* The rule of classify.h for float voxels (float32, and float64 narrowed to
 * float), in table-entry space: one lookup and one comparison per region,
 * and for most rows one comparison per voxel in a vectorizable loop, the
 * float counterpart of the integer tables minhi and flat (occupancy_box.h).
 *
 * Why it is ess_tf_range_visible bit for bit. Write E for the entries and
 * pos for ess_tf_pos, which clamps to [0, E-1] and is monotone
 * non-decreasing (float rounding is monotone, inv_step >= 0, and the NaN it
 * can produce from infinities lands on 0 only where every smaller value
 * lands too). For a region with min a <= max b, neither NaN, the rule takes
 * i0 = floor(pos(a)) and i1 = ceil(pos(b)) (exact: positions are below 2^24,
 * so its truncation and its float compare for the ceil are exact), i0 <= i1
 * by monotony, and answers whether an entry j in [i0, i1] has alpha > 0.
 * With fv[i] the first such entry j >= i (E when none), that is
 * fv[i0] <= i1 (fv[i0] = E never is: i1 <= E-1), and since for an integer n
 * and a real p, ceil(p) >= n <=> p > n - 1:
 *
 *     visible(a, b)  <=>  pos(b) > thr[floor(pos(a))],   thr[i] = fv[i] - 1.
 *
 * thr is an integer in [-1, E-1], exact in float, and comparing floats is
 * exact, so the only rounding is in pos, computed by the same function as
 * the rule's. The ends of the table are the clamping of pos on both sides:
 * values below the TF's range (-inf too) sit at entry 0, above it (+inf too)
 * at entry E-1, exactly as for ess_tf_range_visible; thr = -1 (entry 0
 * visible and a at it) makes every b visible, as pos >= 0, and thr = E-1
 * (nothing visible from i0 on) none, as pos <= E-1.
 *
 * Flat rows. A voxel of a row has its min in [rowmin, rowmax], so its entry
 * i = floor(pos(min)) lies in [i0, floor(pos(rowmax))], now with
 * i0 = floor(pos(rowmin)). Where fv[i] <= max(i, fv[i0]), the voxel is
 * visible iff i1 >= fv[i0] (only if: fv never decreases, fv[i] >= fv[i0];
 * if: i1 >= i as pos(max) >= pos(min), so i1 >= max(i, fv[i0]) >= fv[i]),
 * the argument of the integer flat table. That holds for every i in
 * [i0, u], u the last entry of the run of visible entries that starts at
 * fv[i0] (u = E-1 when fv[i0] = E): up to fv[i0], fv[i] = fv[i0]; beyond,
 * fv[i] = i. As floor(p) <= u <=> p < u + 1, a row with
 * pos(rowmax) < end[i0], end[i] = u + 1 (exact in float), is such a row
 * ("flat"), and then each voxel is pos(max) > thr[i0].
 *
 * NaN. Where the volume may hold NaN, the box maps it to +inf for minima and
 * -inf for maxima, so min and max are never NaN and a neighbourhood of only
 * NaN ends as min = +inf > max = -inf: the guard min <= max makes it
 * unoccupied, NaN being ignored by the rule. In a flat row the guard is
 * what decides it (such a min need not lie in the row's run, and with
 * thr[i0] = -1, pos(-inf) = 0 would pass); for a single region the table
 * alone would too (pos(-inf) = 0 is never above thr[E-1] >= E-2), but the
 * guard says so where it is read. */
#ifndef ESS_OMP_OCCUPANCY_FLOAT_H
#define ESS_OMP_OCCUPANCY_FLOAT_H

#include <stdint.h>
#include <stdlib.h>

#include "essbench/classify.h"

/* One table entry i: thr[i] and end[i] above, side by side, for a row reads
 * both at i0. */
typedef struct omp_occ_fentry {
    float thr;   /* a region whose min is at entry i is visible iff pos(max) > thr */
    float end;   /* a row whose min is at entry i is flat iff pos(rowmax) < end */
} omp_occ_fentry;

/* The table over lut's entries, from the same alpha > 0 as the rule's
 * (alpha_prefix when given, else the table), in one backward pass; NULL
 * when out of memory. */
static inline omp_occ_fentry *occ_ftable_new(const ess_tf_lut *lut, const uint32_t *prefix)
{
    const uint32_t E = lut->entries;
    omp_occ_fentry *t = malloc(sizeof *t * (size_t)E);
    if (!t) return NULL;
    uint32_t next = E, run = E - 1; /* fv[i], and the last entry of the visible run starting there */
    for (uint32_t i = E; i-- > 0;) {
        const int vis = prefix ? prefix[i + 1] > prefix[i] : lut->rgba[4u * i + 3u] > 0.0f;
        if (vis) {
            if (!(i + 1 < E && next == i + 1)) run = i; /* a run that ends at i */
            next = i;
        }
        t[i].thr = (float)next - 1.0f;
        t[i].end = (float)run + 1.0f;
    }
    return t;
}

/* The rule on one region [lo, hi], NaN-free (lo <= hi). */
static inline int occ_fvisible(const ess_tf_lut *lut, const omp_occ_fentry *t, float lo, float hi)
{
    return ess_tf_pos(lut, hi) > t[(uint32_t)ess_tf_pos(lut, lo)].thr;
}

/* A flat row's voxels: f[x] = pos(hi[x]) > m, with the TF's numbers in
 * locals so that the stores to f (bytes, which may alias anything) do not
 * force them to be reloaded, and the loop vectorizes. The _nan form adds the
 * guard lo <= hi (an all-NaN neighbourhood). */
static inline void occ_fabove(const ess_tf_lut *lut, const float *restrict hi, float m, uint8_t *restrict f,
                              int32_t n)
{
    const ess_tf_lut l = *lut;
    for (int32_t x = 0; x < n; x++) f[x] = ess_tf_pos(&l, hi[x]) > m;
}
static inline void occ_fabove_nan(const ess_tf_lut *lut, const float *restrict lo, const float *restrict hi,
                                  float m, uint8_t *restrict f, int32_t n)
{
    const ess_tf_lut l = *lut;
    for (int32_t x = 0; x < n; x++) f[x] = (lo[x] <= hi[x]) & (ess_tf_pos(&l, hi[x]) > m);
}

/* acc = OP(acc, v[0], ..., v[n-1]) for OP a float MIN or MAX, in 8
 * independent chains. Written as one loop, the compiler keeps a single chain
 * in order (float min and max are not associative where NaN can come), 4
 * cycles a value: a fifth of occ_box_f32n's samples (perf, N-body 512^3
 * float32, one thread). No NaN reaches these (see above), and without NaN
 * min and max are associative: the same value in any order. */
#define OCC_FRED(acc, OP, v, n)                                                                         \
    do {                                                                                                \
        float a_[8];                                                                                    \
        for (int i_ = 0; i_ < 8; i_++) a_[i_] = (acc);                                                  \
        int32_t x_ = 0;                                                                                 \
        for (; x_ + 8 <= (n); x_ += 8)                                                                  \
            for (int i_ = 0; i_ < 8; i_++) a_[i_] = OP(a_[i_], (v)[x_ + i_]);                           \
        for (; x_ < (n); x_++) a_[0] = OP(a_[0], (v)[x_]);                                              \
        for (int i_ = 1; i_ < 8; i_++) a_[0] = OP(a_[0], a_[i_]);                                       \
        (acc) = a_[0];                                                                                  \
    } while (0)

/* The box's rule macros for floats (see OCC_DEFINE_BOX), r an omp_occ_rule;
 * _N: the volume has no NaN. */
#define OCC_F_ENTRY(r, lo) ((r)->ftab[(uint32_t)ess_tf_pos((r)->lut, (lo))])
#define OCC_FOCC_N(r, lo, hi) occ_fvisible((r)->lut, (r)->ftab, (lo), (hi))
#define OCC_FOCC(r, lo, hi) ((lo) <= (hi) && occ_fvisible((r)->lut, (r)->ftab, (lo), (hi)))
#define OCC_FFLAT(r, lo, hi) (ess_tf_pos((r)->lut, (hi)) < OCC_F_ENTRY(r, lo).end)
#define OCC_FTHRESH(r, lo) (OCC_F_ENTRY(r, lo).thr)
#define OCC_FABOVE_N(r, lo, hi, m, f, n) occ_fabove((r)->lut, (hi), (m), (f), (n))
#define OCC_FABOVE(r, lo, hi, m, f, n) occ_fabove_nan((r)->lut, (lo), (hi), (m), (f), (n))

#endif
