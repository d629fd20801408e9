/* Occupancy bricks and their summed volume tables (see svt.h).
 *
 * Classification is the walk of occupancy.h with one 32^3 box per brick, so
 * no voxel-sized mask is ever allocated: a 2048x2048x1920 volume needs only
 * the storage of its mixed bricks (1/8 byte per voxel of bits plus 2 bytes
 * per voxel of table), and empty bricks, the bulk of a sparse volume, cost
 * one min/max pass over their halo. It is the code behind omp_classify too,
 * so both give the same occupancy bit for bit (tests/test_svt.c compares
 * them). */
#include <limits.h>
#include <omp.h>
#include <stdlib.h>
#include <string.h>

#include "occupancy.h"
#include "svt.h"

_Static_assert(SVT_BRICK == OCC_BOX && SVT_WORDS == OCC_WORDS, "an SVT brick is one box of the occupancy walk");

#define IMIN(a, b) ((a) < (b) ? (a) : (b))
#define IMAX(a, b) ((a) > (b) ? (a) : (b))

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

/* A brick's result: its count and kind, and for a mixed brick a copy of its
 * bits until the slots are known (the walk finishes bricks in any order). */
typedef struct svt_sink {
    omp_svt *s;
    uint32_t **tmp;
} svt_sink;

static int svt_brick_done(void *arg, const omp_occ_box *b)
{
    const svt_sink *k = arg;
    omp_svt *s = k->s;
    const uint64_t i = ((uint64_t)(b->o[2] / SVT_BRICK) * s->nb[1] + (uint64_t)(b->o[1] / SVT_BRICK)) * s->nb[0] +
                       (uint64_t)(b->o[0] / SVT_BRICK);
    s->count[i] = (uint32_t)b->count;
    if (b->count == 0) return 0;
    if (b->count == (uint64_t)b->n[0] * (uint64_t)b->n[1] * (uint64_t)b->n[2]) {
        s->slot[i] = SVT_FULL;
        return 0;
    }
    k->tmp[i] = malloc(sizeof(uint32_t) * SVT_WORDS);
    if (!k->tmp[i]) return 1;
    memcpy(k->tmp[i], b->words, sizeof(uint32_t) * SVT_WORDS);
    return 0;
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
    omp_occ_rule rule;
    ess_status st = omp_occ_rule_init(&rule, vol->type, lut, alpha_prefix, err);
    if (st) return st;
    s->slot = malloc(s->bricks * sizeof *s->slot);
    s->count = malloc(s->bricks * sizeof *s->count);
    uint32_t **tmp = calloc(s->bricks, sizeof *tmp);
    if (!s->slot || !s->count || !tmp) {
        free(tmp);
        omp_occ_rule_free(&rule);
        omp_svt_free(s);
        return ess_fail(err, ESS_E_NOMEM, "omp kd: out of memory for %llu brick records",
                        (unsigned long long)s->bricks);
    }
    const int64_t bricks = (int64_t)s->bricks;
    for (int64_t b = 0; b < bricks; b++) {
        s->count[b] = 0;
        s->slot[b] = SVT_EMPTY;
    }
    svt_sink sink = {s, tmp};
    const omp_occ_walk walk = {.vol = vol, .rule = &rule, .unit = SVT_BRICK, .brick = 0,
                               .unwanted = NULL, .done = svt_brick_done, .arg = &sink};
    st = omp_occ_walk_run(&walk, NULL, err);
    omp_occ_rule_free(&rule);
    int failed = st != ESS_OK;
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
