/* The k-d tree builder of the OpenMP backend (paper §3.2.1 and §4.3).
 *
 * Top-down from the tight box of all occupied voxels (an SVT query). A node
 * is split by the cheapest plane of a full sweep, cost = volume of the tight
 * box of the occupied voxels left of the plane + the same right of it, kept
 * only if it removes at least 1/1000 of the node's volume as empty space.
 *
 * The sweep needs, for every candidate plane, two tight boxes. Asking the
 * SVTs for each would cost a brick walk per plane; instead one pass over the
 * node's occupancy bits yields, for every slab (one voxel layer along an
 * axis), the range of the occupied voxels in the two other axes. The tight
 * box left of plane p is then a running min/max over the slabs before p, so
 * a whole axis is swept in O(extent) after a pass of one 32-bit load per 32
 * voxels (empty bricks skipped, full bricks in closed form). Children get
 * their tight boxes from the same running min/max: exactly the tight box of
 * the occupied voxels on each side.
 *
 * Subtrees are built as OpenMP tasks and a large node's pass is split over
 * tasks by brick slices; nodes are numbered only at the end, breadth first,
 * so the array is the same for any thread count.
 *
 * Halting, the 1/1000 rule and the max-leaf-size cut (on the plane lattice)
 * are those of essbench/kd_rule.h, which the raster builders (binned,
 * parallel: kd_cells.h) use too; omp_kd_build_visit dispatches on the
 * builder, so with --plane-step 8 the sweep makes the raster builders' tree
 * when their bins reach every raster plane. */
#include <limits.h>
#include <omp.h>
#include <stdatomic.h>
#include <stdlib.h>
#include <string.h>

#include "essbench/kd_rule.h"
#include "kd_cells.h"
#include "svt.h"

/* ---- the node pool: stable addresses while tasks allocate ---------------- */

/* child: the first of two adjacent children in the pool, 0 = leaf */
typedef ess_build_node kd_tnode;

#define POOL_SHIFT 15
#define POOL_CHUNK (1u << POOL_SHIFT)
#define POOL_CHUNKS (1u << 16) /* 2^31 nodes at most */

typedef struct kd_pool {
    _Atomic(kd_tnode *) chunk[POOL_CHUNKS];
    atomic_uint next;
} kd_pool;

static kd_tnode *pool_at(kd_pool *p, uint32_t id)
{
    kd_tnode *c = atomic_load_explicit(&p->chunk[id >> POOL_SHIFT], memory_order_acquire);
    return c + (id & (POOL_CHUNK - 1));
}

/* Two adjacent nodes; 0 when out of memory. Pairs start at even ids (the
 * root is 0, id 1 is unused) so a pair never straddles two chunks. */
static uint32_t pool_pair(kd_pool *p)
{
    uint32_t id = atomic_fetch_add(&p->next, 2u);
    uint32_t ci = id >> POOL_SHIFT;
    if (ci >= POOL_CHUNKS) return 0;
    if (!atomic_load_explicit(&p->chunk[ci], memory_order_acquire)) {
#pragma omp critical(kd_pool_grow)
        {
            if (!atomic_load_explicit(&p->chunk[ci], memory_order_relaxed))
                atomic_store_explicit(&p->chunk[ci], calloc(POOL_CHUNK, sizeof(kd_tnode)), memory_order_release);
        }
        if (!atomic_load_explicit(&p->chunk[ci], memory_order_acquire)) return 0;
    }
    return id;
}

static void pool_free(kd_pool *p)
{
    for (uint32_t i = 0; i < POOL_CHUNKS; i++) free(atomic_load(&p->chunk[i]));
}

/* ---- the build's shared state -------------------------------------------- */

typedef struct kd_job {
    const omp_svt *s;
    kd_pool *pool;
    int deep;             /* halting: deep (vol <= 8^3) or shallow (vol < root/10) */
    uint64_t mls3;        /* max leaf size m^3; 0 = none */
    uint64_t root_vol;
    int32_t step;         /* candidate planes on multiples of this */
    int threads;
    atomic_int failed;
} kd_job;

static inline uint64_t box_vol(const int32_t lo[3], const int32_t hi[3])
{
    return (uint64_t)(hi[0] - lo[0]) * (uint64_t)(hi[1] - lo[1]) * (uint64_t)(hi[2] - lo[2]);
}

/* Nodes at least this large are handed to another task... */
#define TASK_MIN_VOL ((uint64_t)1 << 15)
/* ... and nodes at least this large split their pass over tasks. */
#define PAR_SCAN_VOL ((uint64_t)1 << 20)

/* ---- per-slab ranges of a node -------------------------------------------- */

/* For axis a and slab s (voxel layer lo[a] + s), the range [mn, mx] of the
 * occupied voxels' coordinates along the other two axes (k = 0: the lower
 * of them, k = 1: the higher); mn > mx for an empty slab. */
typedef struct kd_slabs {
    int32_t *mn[3][2], *mx[3][2];
    void *mem;
} kd_slabs;

/* The pass's raw output: per y (PXY) and per z (PXZ) the OR of the x bits
 * over the other axis, in words aligned to the bricks; per y the z range
 * and per z the y range of the occupied voxels. */
typedef struct kd_scan {
    uint32_t *pxy, *pxz;
    int32_t *ys_mn, *ys_mx, *zs_mn, *zs_mx;
} kd_scan;

static inline uint32_t xmask(int32_t bx, const int32_t lo[3], const int32_t hi[3])
{
    const int32_t o = bx * SVT_BRICK;
    const int32_t a = lo[0] > o ? lo[0] - o : 0, b = hi[0] < o + SVT_BRICK ? hi[0] - o : SVT_BRICK;
    const uint32_t upper = b == 32 ? 0xffffffffu : ((1u << b) - 1u);
    return upper & ~((1u << a) - 1u);
}

#define MINI(a, b) ((a) < (b) ? (a) : (b))
#define MAXI(a, b) ((a) > (b) ? (a) : (b))

/* The pass over brick slices [bz0, bz1) of the node [lo, hi). pxy/ys_* are
 * indexed by y - lo[1], pxz/zs_* by z - lo[2]; ORs and min/max only, so
 * partial passes merge in any order. */
static void scan_slices(const omp_svt *s, const int32_t lo[3], const int32_t hi[3], int32_t bz0, int32_t bz1,
                        const kd_scan *o)
{
    const int32_t bx0 = lo[0] / SVT_BRICK, bx1 = (hi[0] - 1) / SVT_BRICK + 1;
    const int32_t by0 = lo[1] / SVT_BRICK, by1 = (hi[1] - 1) / SVT_BRICK + 1;
    const int32_t wx = bx1 - bx0;
    for (int32_t bz = bz0; bz < bz1; bz++) {
        const int32_t z0 = MAXI(lo[2], bz * SVT_BRICK), z1 = MINI(hi[2], bz * SVT_BRICK + SVT_BRICK);
        const int in_z = z0 == bz * SVT_BRICK && z1 == MINI(bz * SVT_BRICK + SVT_BRICK, s->dims[2]);
        for (int32_t by = by0; by < by1; by++) {
            const int32_t y0 = MAXI(lo[1], by * SVT_BRICK), y1 = MINI(hi[1], by * SVT_BRICK + SVT_BRICK);
            /* the brick row lies wholly inside the node in y and z */
            const int inside_yz = in_z && y0 == by * SVT_BRICK && y1 == MINI(by * SVT_BRICK + SVT_BRICK, s->dims[1]);
            const int32_t *slots = s->slot + ((uint64_t)bz * s->nb[1] + (uint64_t)by) * s->nb[0];
            for (int32_t bx = bx0; bx < bx1; bx++) {
                const int32_t slot = slots[bx];
                if (slot == SVT_EMPTY) continue;
                const int32_t j = bx - bx0;
                const uint32_t m = xmask(bx, lo, hi);
                if (slot == SVT_FULL) {
                    for (int32_t y = y0; y < y1; y++) {
                        const int32_t r = y - lo[1];
                        o->pxy[(size_t)r * wx + j] |= m;
                        o->ys_mn[r] = MINI(o->ys_mn[r], z0);
                        o->ys_mx[r] = MAXI(o->ys_mx[r], z1 - 1);
                    }
                    for (int32_t z = z0; z < z1; z++) {
                        const int32_t r = z - lo[2];
                        o->pxz[(size_t)r * wx + j] |= m;
                        o->zs_mn[r] = MINI(o->zs_mn[r], y0);
                        o->zs_mx[r] = MAXI(o->zs_mx[r], y1 - 1);
                    }
                    continue;
                }
                if (inside_yz && lo[0] <= bx * SVT_BRICK && hi[0] >= MINI(bx * SVT_BRICK + SVT_BRICK, s->dims[0])) {
                    /* the whole brick is inside the node: its summary says it all */
                    const svt_summary *sm = &s->summary[slot];
                    for (int32_t y = y0; y < y1; y++) {
                        const int32_t ly = y - by * SVT_BRICK;
                        if (!sm->pxy[ly]) continue;
                        const int32_t r = y - lo[1];
                        o->pxy[(size_t)r * wx + j] |= sm->pxy[ly];
                        o->ys_mn[r] = MINI(o->ys_mn[r], z0 + sm->y_zmin[ly]);
                        o->ys_mx[r] = MAXI(o->ys_mx[r], z0 + sm->y_zmax[ly]);
                    }
                    for (int32_t z = z0; z < z1; z++) {
                        const int32_t lz = z - z0;
                        if (!sm->pxz[lz]) continue;
                        const int32_t r = z - lo[2];
                        o->pxz[(size_t)r * wx + j] |= sm->pxz[lz];
                        o->zs_mn[r] = MINI(o->zs_mn[r], y0 + sm->z_ymin[lz]);
                        o->zs_mx[r] = MAXI(o->zs_mx[r], y0 + sm->z_ymax[lz]);
                    }
                    continue;
                }
                /* Row by row, branch-free over the brick's y rows (the
                 * compiler vectorizes it): per y the OR of its rows and the
                 * set of z holding any, written out once per brick. */
                const uint32_t *restrict rows =
                    s->bits + (uint64_t)slot * SVT_WORDS + (z0 - bz * SVT_BRICK) * SVT_BRICK + (y0 - by * SVT_BRICK);
                const int32_t ny = y1 - y0;
                uint32_t colxy[SVT_BRICK], yz[SVT_BRICK];
                memset(colxy, 0, sizeof colxy);
                memset(yz, 0, sizeof yz);
                for (int32_t z = z0; z < z1; z++) {
                    const uint32_t *restrict row = rows + (size_t)(z - z0) * SVT_BRICK;
                    const uint32_t zb = 1u << (z - bz * SVT_BRICK);
                    uint32_t acc = 0;
                    for (int32_t i = 0; i < ny; i++) {
                        const uint32_t w = row[i] & m;
                        colxy[i] |= w;
                        yz[i] |= w ? zb : 0u;
                        acc |= w;
                    }
                    if (!acc) continue;
                    int32_t f = 0, l = ny - 1;
                    while (!(row[f] & m)) f++;
                    while (!(row[l] & m)) l--;
                    const int32_t r = z - lo[2];
                    o->pxz[(size_t)r * wx + j] |= acc;
                    o->zs_mn[r] = MINI(o->zs_mn[r], y0 + f);
                    o->zs_mx[r] = MAXI(o->zs_mx[r], y0 + l);
                }
                for (int32_t i = 0; i < ny; i++) {
                    if (!yz[i]) continue;
                    const int32_t r = y0 - lo[1] + i;
                    o->pxy[(size_t)r * wx + j] |= colxy[i];
                    o->ys_mn[r] = MINI(o->ys_mn[r], bz * SVT_BRICK + __builtin_ctz(yz[i]));
                    o->ys_mx[r] = MAXI(o->ys_mx[r], bz * SVT_BRICK + 31 - __builtin_clz(yz[i]));
                }
            }
        }
    }
}

static void fill_i32(int32_t *p, size_t n, int32_t v)
{
    for (size_t i = 0; i < n; i++) p[i] = v;
}

/* One chunk of a large node's pass, with private y arrays. */
static void scan_chunk(const omp_svt *s, const int32_t *lo, const int32_t *hi, int32_t bz0, int32_t bz1,
                       kd_scan *shared, kd_scan *priv, atomic_int *failed)
{
    const int32_t wx = (hi[0] - 1) / SVT_BRICK + 1 - lo[0] / SVT_BRICK, ey = hi[1] - lo[1];
    priv->pxy = calloc((size_t)ey * wx, sizeof(uint32_t));
    priv->ys_mn = malloc(sizeof(int32_t) * 2 * (size_t)ey);
    if (!priv->pxy || !priv->ys_mn) {
        atomic_store(failed, 1);
        return;
    }
    priv->ys_mx = priv->ys_mn + ey;
    fill_i32(priv->ys_mn, (size_t)ey, INT32_MAX);
    fill_i32(priv->ys_mx, (size_t)ey, INT32_MIN);
    kd_scan o = *shared;
    o.pxy = priv->pxy;
    o.ys_mn = priv->ys_mn;
    o.ys_mx = priv->ys_mx;
    scan_slices(s, lo, hi, bz0, bz1, &o);
}

/* Fills sl for the node [lo, hi); 0 when out of memory. */
static int node_slabs(kd_job *J, const int32_t lo[3], const int32_t hi[3], kd_slabs *sl)
{
    const omp_svt *s = J->s;
    const int32_t ex = hi[0] - lo[0], ey = hi[1] - lo[1], ez = hi[2] - lo[2];
    const int32_t bx0 = lo[0] / SVT_BRICK, wx = (hi[0] - 1) / SVT_BRICK + 1 - bx0;
    const size_t ext[3] = {(size_t)ex, (size_t)ey, (size_t)ez};
    const size_t nslab = 4 * (ext[0] + ext[1] + ext[2]);
    const size_t nwords = ((size_t)ey + (size_t)ez) * (size_t)wx;
    sl->mem = malloc(nslab * sizeof(int32_t) + nwords * sizeof(uint32_t));
    if (!sl->mem) return 0;
    int32_t *p = sl->mem;
    for (int a = 0; a < 3; a++)
        for (int k = 0; k < 2; k++) {
            sl->mn[a][k] = p;
            p += ext[a];
            sl->mx[a][k] = p;
            p += ext[a];
        }
    for (int a = 0; a < 3; a++)
        for (int k = 0; k < 2; k++) {
            fill_i32(sl->mn[a][k], ext[a], INT32_MAX);
            fill_i32(sl->mx[a][k], ext[a], INT32_MIN);
        }
    uint32_t *words = (uint32_t *)p;
    memset(words, 0, nwords * sizeof(uint32_t));
    /* The pass writes the y and z slabs' ranges straight into place. */
    kd_scan sc = {words, words + (size_t)ey * wx, sl->mn[1][1], sl->mx[1][1], sl->mn[2][1], sl->mx[2][1]};
    const int32_t bz0 = lo[2] / SVT_BRICK, bz1 = (hi[2] - 1) / SVT_BRICK + 1;
    const int32_t nbz = bz1 - bz0;
    if (box_vol(lo, hi) >= PAR_SCAN_VOL && nbz >= 2 && J->threads > 1) {
        int chunks = nbz < 4 * J->threads ? nbz : 4 * J->threads;
        kd_scan *priv = calloc((size_t)chunks, sizeof *priv);
        if (!priv) {
            free(sl->mem);
            return 0;
        }
        atomic_int failed = 0;
        for (int c = 0; c < chunks; c++) {
            const int32_t c0 = bz0 + (int32_t)((int64_t)nbz * c / chunks), c1 = bz0 + (int32_t)((int64_t)nbz * (c + 1) / chunks);
            kd_scan *pc = &priv[c];
            kd_scan *shared = &sc;
#pragma omp task firstprivate(c0, c1, pc, shared) shared(failed)
            scan_chunk(s, lo, hi, c0, c1, shared, pc, &failed);
        }
#pragma omp taskwait
        for (int c = 0; c < chunks; c++) {
            if (!failed) {
                for (size_t i = 0; i < (size_t)ey * wx; i++) sc.pxy[i] |= priv[c].pxy[i];
                for (int32_t r = 0; r < ey; r++) {
                    sc.ys_mn[r] = MINI(sc.ys_mn[r], priv[c].ys_mn[r]);
                    sc.ys_mx[r] = MAXI(sc.ys_mx[r], priv[c].ys_mx[r]);
                }
            }
            free(priv[c].pxy);
            free(priv[c].ys_mn);
        }
        free(priv);
        if (failed) {
            free(sl->mem);
            return 0;
        }
    } else {
        scan_slices(s, lo, hi, bz0, bz1, &sc);
    }
    /* y and z slabs: their x range from the first and last bit of their row */
    for (int t = 0; t < 2; t++) {
        const int a = 1 + t;
        const uint32_t *rows = t == 0 ? sc.pxy : sc.pxz;
        for (size_t r = 0; r < ext[a]; r++) {
            const uint32_t *w = rows + r * (size_t)wx;
            int32_t j0 = 0, j1 = wx - 1;
            while (j0 < wx && !w[j0]) j0++;
            if (j0 == wx) continue;
            while (!w[j1]) j1--;
            sl->mn[a][0][r] = (bx0 + j0) * SVT_BRICK + __builtin_ctz(w[j0]);
            sl->mx[a][0][r] = (bx0 + j1) * SVT_BRICK + 31 - __builtin_clz(w[j1]);
        }
    }
    /* x slabs: the first and last row (y for PXY, z for PXZ) holding their bit */
    for (int t = 0; t < 2; t++) {
        const uint32_t *rows = t == 0 ? sc.pxy : sc.pxz;
        const int32_t n = t == 0 ? ey : ez, base = t == 0 ? lo[1] : lo[2];
        int32_t *mn = sl->mn[0][t], *mx = sl->mx[0][t];
        for (int32_t j = 0; j < wx; j++) {
            const uint32_t full = xmask(bx0 + j, lo, hi);
            const int32_t xo = (bx0 + j) * SVT_BRICK - lo[0];
            uint32_t seen = 0;
            for (int32_t r = 0; r < n && seen != full; r++) {
                uint32_t w = rows[(size_t)r * wx + j] & ~seen;
                seen |= w;
                for (; w; w &= w - 1) mn[xo + __builtin_ctz(w)] = base + r;
            }
            seen = 0;
            for (int32_t r = n - 1; r >= 0 && seen != full; r--) {
                uint32_t w = rows[(size_t)r * wx + j] & ~seen;
                seen |= w;
                for (; w; w &= w - 1) mx[xo + __builtin_ctz(w)] = base + r;
            }
        }
    }
    return 1;
}

/* The tight box of the occupied voxels in slabs [k0, k1) along axis a of
 * the node [lo, hi); 0 if those slabs are empty. */
static int side_box(const kd_slabs *sl, int a, const int32_t lo[3], int32_t k0, int32_t k1, int32_t bl[3], int32_t bh[3])
{
    const int b = a == 0 ? 1 : 0, c = a == 2 ? 1 : 2;
    int32_t first = -1, last = -1, bmn = INT32_MAX, bmx = INT32_MIN, cmn = INT32_MAX, cmx = INT32_MIN;
    for (int32_t k = k0; k < k1; k++) {
        if (sl->mn[a][0][k] > sl->mx[a][0][k]) continue;
        if (first < 0) first = k;
        last = k;
        bmn = MINI(bmn, sl->mn[a][0][k]);
        bmx = MAXI(bmx, sl->mx[a][0][k]);
        cmn = MINI(cmn, sl->mn[a][1][k]);
        cmx = MAXI(cmx, sl->mx[a][1][k]);
    }
    if (first < 0) return 0;
    bl[a] = lo[a] + first;
    bh[a] = lo[a] + last + 1;
    bl[b] = bmn;
    bh[b] = bmx + 1;
    bl[c] = cmn;
    bh[c] = cmx + 1;
    return 1;
}

/* The cheapest candidate plane: lowest cost, then lowest axis, then lowest
 * plane. Returns 0 if no plane has occupied voxels on both sides. */
static int best_plane(const kd_job *J, const kd_slabs *sl, const int32_t lo[3], const int32_t hi[3], uint64_t *vl,
                      uint64_t *cost, int *axis, int32_t *plane)
{
    int found = 0;
    for (int a = 0; a < 3; a++) {
        const int32_t E = hi[a] - lo[a];
        const int32_t *bmn = sl->mn[a][0], *bmx = sl->mx[a][0], *cmn = sl->mn[a][1], *cmx = sl->mx[a][1];
        /* left of plane lo + k: slabs [0, k) */
        int32_t first = -1, last = -1, b0 = INT32_MAX, b1 = INT32_MIN, c0 = INT32_MAX, c1 = INT32_MIN;
        for (int32_t k = 1; k < E; k++) {
            const int32_t q = k - 1;
            if (bmn[q] <= bmx[q]) {
                if (first < 0) first = q;
                last = q;
                b0 = MINI(b0, bmn[q]);
                b1 = MAXI(b1, bmx[q]);
                c0 = MINI(c0, cmn[q]);
                c1 = MAXI(c1, cmx[q]);
            }
            vl[k] = first < 0 ? UINT64_MAX
                              : (uint64_t)(last - first + 1) * (uint64_t)(b1 - b0 + 1) * (uint64_t)(c1 - c0 + 1);
        }
        /* right of plane lo + k: slabs [k, E) */
        first = -1;
        last = -1;
        b0 = c0 = INT32_MAX;
        b1 = c1 = INT32_MIN;
        int32_t best_k = -1;
        uint64_t best = 0;
        for (int32_t k = E - 1; k >= 1; k--) {
            if (bmn[k] <= bmx[k]) {
                if (last < 0) last = k;
                first = k;
                b0 = MINI(b0, bmn[k]);
                b1 = MAXI(b1, bmx[k]);
                c0 = MINI(c0, cmn[k]);
                c1 = MAXI(c1, cmx[k]);
            }
            if (first < 0 || vl[k] == UINT64_MAX) continue;
            if ((lo[a] + k) % J->step) continue;
            const uint64_t v = vl[k] + (uint64_t)(last - first + 1) * (uint64_t)(b1 - b0 + 1) * (uint64_t)(c1 - c0 + 1);
            /* descending k: <= keeps the lowest plane among equal costs */
            if (best_k < 0 || v <= best) {
                best = v;
                best_k = k;
            }
        }
        if (best_k >= 0 && (!found || best < *cost)) {
            found = 1;
            *cost = best;
            *axis = a;
            *plane = lo[a] + best_k;
        }
    }
    return found;
}

/* ---- the recursion --------------------------------------------------------- */

static void build_node(kd_job *J, uint32_t id, int depth)
{
    if (atomic_load_explicit(&J->failed, memory_order_relaxed)) return;
    kd_tnode *n = pool_at(J->pool, id);
    int32_t lo[3], hi[3];
    memcpy(lo, n->lo, sizeof lo);
    memcpy(hi, n->hi, sizeof hi);
    const uint64_t vol = box_vol(lo, hi);
    /* Halting rules first (shared with the raster builders). */
    if (ess_kd_halts(vol, depth, J->deep, J->root_vol)) return;
    kd_slabs sl;
    if (!node_slabs(J, lo, hi, &sl)) {
        atomic_store(&J->failed, 1);
        return;
    }
    int32_t emax = MAXI(hi[0] - lo[0], MAXI(hi[1] - lo[1], hi[2] - lo[2]));
    uint64_t *vl = malloc(sizeof(uint64_t) * (size_t)emax);
    if (!vl) {
        free(sl.mem);
        atomic_store(&J->failed, 1);
        return;
    }
    uint64_t cost = 0;
    int axis = -1;
    int32_t plane = 0;
    int split = best_plane(J, &sl, lo, hi, vl, &cost, &axis, &plane) && ess_kd_worth(vol, cost);
    free(vl);
    /* Max leaf size: a leaf by the cost function that is too large is cut
     * near the middle of its longest axis, on the plane lattice (with step 1
     * exactly lo + extent/2); a node without a lattice plane stays a leaf. */
    if (!split && J->mls3 && vol > J->mls3) split = ess_kd_middle_cut(lo, hi, J->step, &axis, &plane);
    int32_t cl[2][3], ch[2][3];
    if (split) {
        const int32_t k = plane - lo[axis], E = hi[axis] - lo[axis];
        /* Both sides hold occupied voxels: the node's box is tight, so its
         * first and last slab along every axis do. */
        split = side_box(&sl, axis, lo, 0, k, cl[0], ch[0]) && side_box(&sl, axis, lo, k, E, cl[1], ch[1]);
    }
    free(sl.mem);
    if (!split) return;
    uint32_t pair = pool_pair(J->pool);
    if (!pair) {
        atomic_store(&J->failed, 1);
        return;
    }
    for (int k = 0; k < 2; k++) {
        kd_tnode *c = pool_at(J->pool, pair + (uint32_t)k);
        memcpy(c->lo, cl[k], sizeof c->lo);
        memcpy(c->hi, ch[k], sizeof c->hi);
        c->child = 0;
    }
    n->child = pair;
    for (int k = 0; k < 2; k++) {
        const uint32_t cid = pair + (uint32_t)k;
        if (k == 0 && box_vol(cl[0], ch[0]) >= TASK_MIN_VOL) {
#pragma omp task firstprivate(cid, depth)
            build_node(J, cid, depth + 1);
        } else {
            build_node(J, cid, depth + 1);
        }
    }
}

/* The pool as ess_hierarchy_layout reads it. */
static const ess_build_node *pool_node(const void *pool, uint32_t id) { return pool_at((kd_pool *)pool, id); }

ess_status omp_kd_build(omp_ctx *c, const ess_build_params *p, ess_hierarchy *tree, ess_phases *ph,
                        ess_error *err)
{
    return omp_kd_build_visit(c, p, tree, ph, NULL, NULL, err);
}

/* The raster builders (binned, parallel): classify, cells, split; the SVT
 * tables are not needed (the visitor reads the bricks' bits). */
static ess_status raster_build(omp_ctx *c, const ess_build_params *p, int builder, ess_hierarchy *tree,
                               ess_phases *ph, omp_svt_visitor visit, void *arg, ess_error *err)
{
    if (p->bins < 2 || p->bins > ESS_KD_MAX_BINS)
        return ess_fail(err, ESS_E_USAGE, "omp kd: --bins %u is outside 2..%d", p->bins, ESS_KD_MAX_BINS);
    omp_svt s;
    double t0 = omp_now_ms();
    ess_status st = omp_svt_classify(c->vol, &c->lut, c->alpha_prefix, &s, err);
    if (st) return st;
    double t1 = omp_now_ms();
    ess_phases_add(ph, "classify", t1 - t0);
    omp_kd_cells cells;
    st = omp_kd_cells_build(&s, c->threads, &cells, err);
    double t2 = omp_now_ms();
    ess_phases_add(ph, "cells", t2 - t1);
    if (st) {
        omp_svt_free(&s);
        return st;
    }
    if (!visit) omp_svt_free(&s); /* the bricks' bits are no longer needed */
    st = builder == ESS_KD_BUILDER_BINNED ? omp_kd_binned_build(&cells, p, c->threads, tree, err)
                                          : omp_kd_parallel_build(&cells, p, c->threads, tree, err);
    omp_kd_cells_free(&cells);
    ess_phases_add(ph, "split", omp_now_ms() - t2);
    if (visit) {
        if (!st) st = visit(&s, arg, err);
        omp_svt_free(&s);
    }
    if (st) ess_hierarchy_free(tree);
    return st;
}

ess_status omp_kd_build_visit(omp_ctx *c, const ess_build_params *p, ess_hierarchy *tree, ess_phases *ph,
                              omp_svt_visitor visit, void *arg, ess_error *err)
{
    tree->nodes = NULL;
    tree->count = 0;
    if (p->mls > 2048) return ess_fail(err, ESS_E_USAGE, "omp kd: --mls %u is larger than 2048", p->mls);
    const int builder = p->builder == ESS_KD_BUILDER_DEFAULT ? ESS_KD_BUILDER_SWEEP : p->builder;
    if (builder == ESS_KD_BUILDER_BINNED || builder == ESS_KD_BUILDER_PARALLEL)
        return raster_build(c, p, builder, tree, ph, visit, arg, err);
    if (builder != ESS_KD_BUILDER_SWEEP) return ess_fail(err, ESS_E_USAGE, "omp kd: unknown builder %d", builder);
    if (p->plane_step < 1 || p->plane_step > ESS_MAX_AXIS)
        return ess_fail(err, ESS_E_USAGE, "omp kd: --plane-step %u is outside 1..%u", p->plane_step, ESS_MAX_AXIS);
    omp_svt s;
    double t0 = omp_now_ms();
    ess_status st = omp_svt_classify(c->vol, &c->lut, c->alpha_prefix, &s, err);
    if (st) return st;
    double t1 = omp_now_ms();
    ess_phases_add(ph, "classify", t1 - t0);
    st = omp_svt_tables(&s, err);
    double t2 = omp_now_ms();
    ess_phases_add(ph, "svt", t2 - t1);
    if (st) {
        omp_svt_free(&s);
        return st;
    }
    const int32_t vlo[3] = {0, 0, 0};
    int32_t rlo[3], rhi[3];
    if (!omp_svt_tight(&s, vlo, s.dims, rlo, rhi)) {
        /* nothing visible: the empty tree */
        ess_phases_add(ph, "split", omp_now_ms() - t2);
        if (visit) st = visit(&s, arg, err);
        omp_svt_free(&s);
        return st;
    }
    kd_pool *pool = calloc(1, sizeof *pool);
    kd_tnode *first = calloc(POOL_CHUNK, sizeof *first);
    if (!pool || !first) {
        free(pool);
        free(first);
        omp_svt_free(&s);
        return ess_fail(err, ESS_E_NOMEM, "omp kd: out of memory for the node pool");
    }
    atomic_store(&pool->chunk[0], first);
    atomic_store(&pool->next, 2u);
    memcpy(first[0].lo, rlo, sizeof rlo);
    memcpy(first[0].hi, rhi, sizeof rhi);
    kd_job J;
    J.s = &s;
    J.pool = pool;
    J.deep = p->halt == ESS_HALT_DEEP;
    J.mls3 = (uint64_t)p->mls * p->mls * p->mls;
    J.root_vol = box_vol(rlo, rhi);
    J.step = (int32_t)p->plane_step;
    J.threads = c->threads;
    atomic_init(&J.failed, 0);
#pragma omp parallel
#pragma omp single
    build_node(&J, 0, 1);
    if (atomic_load(&J.failed)) {
        st = ess_fail(err, ESS_E_NOMEM, "omp kd: out of memory while splitting");
    } else {
        /* ids 0 and 2.. are nodes, id 1 is the unused pad */
        uint32_t used = atomic_load(&pool->next) - 1u;
        st = ess_hierarchy_layout(pool, pool_node, used, "omp kd", tree, err);
    }
    pool_free(pool);
    free(pool);
    if (!visit) omp_svt_free(&s);
    ess_phases_add(ph, "split", omp_now_ms() - t2);
    if (visit) {
        /* the SVTs outlive the split only for the visitor (its own phases) */
        if (!st) st = visit(&s, arg, err);
        omp_svt_free(&s);
    }
    if (st) ess_hierarchy_free(tree);
    return st;
}
