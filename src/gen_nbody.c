/* A synthetic N-body density field: seeded Plummer-sphere clumps deposited
 * with cloud-in-cell, stored as normalised log-density.
 *
 * Memory stays small at 2048^3: the particles are kept sorted by their lower
 * CIC plane, and each output plane z is splatted on its own from the two
 * particle bins that reach it (lower plane z-1 and z), into one float plane
 * per thread. No float grid of the volume ever exists.
 *
 * Determinism for any thread count: particle i is a pure function of (seed, i)
 * (its own PRNG stream); stable counting sorts fix the particle order within
 * a bin; a plane's cells are summed by one thread in that fixed order; the
 * global maximum is an exact max-reduction. Slab size does not matter either,
 * since a plane never depends on its neighbours' sums. The maximum needs a
 * first pass over all planes (in create), because the mapping normalises by it.
 *
 * Clumps (documented in the --help text too): 8..15 of them, the count drawn
 * from the seed; centres uniform in [0.2, 0.8]^3 of the box; Plummer scale
 * radius log-uniform in [0.012, 0.05] * N; mass (share of the particles)
 * log-uniform over a factor of 10. Radii are cut at 10 scale radii (98.5% of
 * a Plummer sphere's mass) so no particle is thrown to infinity; particles
 * that still land outside the box are dropped. */
#include "essbench/gen.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>
#ifdef _OPENMP
#include <omp.h>
#endif

#define NB_MAX_CLUMPS 15
#define NB_SORT_CHUNKS 64   /* fixed, so the sort does not depend on threads */
#define NB_CUT 10.0          /* Plummer radius cut in scale radii */

typedef struct nb_clump {
    double centre[3];
    double scale;
    uint64_t first, count;   /* particle index range */
} nb_clump;

/* A thread's work plane: n*n densities and a flag per row that some particle
 * reached, both all zero between uses (rows never reached are written as
 * zeros without being read, which is most of them in a sparse plane). */
typedef struct nb_plane {
    float *cell;
    uint8_t *row;
} nb_plane;

struct ess_gen_nbody {
    uint32_t n;
    uint64_t inside;      /* particles kept (inside the box) */
    float *pos;           /* 3*inside, by bin, then CIC row, then particle index */
    uint64_t *bin_start;  /* n+2: bin b holds lower CIC plane b-1, b in [0, n] */
    float dmax;
    nb_plane *plane;      /* one per thread */
    int planes;
};

/* ---- PRNG: splitmix64 (Steele, Lea, Flood 2014), one stream per particle */

static uint64_t mix64(uint64_t z)
{
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
}

static uint64_t next64(uint64_t *s)
{
    *s += 0x9E3779B97F4A7C15ull;
    return mix64(*s);
}

/* Uniform in (0,1): never 0 or 1, so logs and powers stay finite. */
static double uniform(uint64_t *s)
{
    return ((double)(next64(s) >> 11) + 0.5) * (1.0 / 9007199254740992.0);
}

static int thread_count(void)
{
#ifdef _OPENMP
    return omp_get_max_threads();
#else
    return 1;
#endif
}

static int thread_id(void)
{
#ifdef _OPENMP
    return omp_get_thread_num();
#else
    return 0;
#endif
}

/* ---- clumps and particles */

static int make_clumps(uint32_t n, uint64_t particles, uint64_t seed, nb_clump *c)
{
    uint64_t s = mix64(seed ^ 0x6E626F6479636C75ull);  /* "nbodyclu" */
    int k = 8 + (int)(next64(&s) % 8);
    double w[NB_MAX_CLUMPS], wsum = 0.0;
    for (int i = 0; i < k; i++) {
        for (int a = 0; a < 3; a++) c[i].centre[a] = (0.2 + 0.6 * uniform(&s)) * (double)n;
        c[i].scale = exp(log(0.012) + (log(0.05) - log(0.012)) * uniform(&s)) * (double)n;
        w[i] = exp(log(10.0) * uniform(&s));
        wsum += w[i];
    }
    uint64_t given = 0;
    for (int i = 0; i < k; i++) {
        c[i].count = (uint64_t)floor((double)particles * w[i] / wsum);
        given += c[i].count;
    }
    for (int i = 0; given < particles; i = (i + 1) % k, given++) c[i].count++;
    uint64_t first = 0;
    for (int i = 0; i < k; i++) {
        c[i].first = first;
        first += c[i].count;
    }
    return k;
}

/* Particle i of clump c, in voxel space (voxel v spans [v, v+1)). */
static void make_particle(const nb_clump *c, uint64_t seed, uint64_t i, float out[3])
{
    uint64_t s = mix64(mix64(seed) ^ mix64(i + 0x1234567ull));
    /* Plummer enclosed mass M(r)/M = r^3/(r^2+a^2)^(3/2); invert for a uniform
     * mass fraction u, drawn below the cut's fraction. */
    const double mcut = pow(NB_CUT * NB_CUT / (NB_CUT * NB_CUT + 1.0), 1.5);
    double u = uniform(&s) * mcut;
    double q = cbrt(u);
    double r = c->scale / sqrt(1.0 / (q * q) - 1.0);
    /* isotropic direction: rejection from the cube, no trigonometry */
    double d[3], len2;
    do {
        for (int a = 0; a < 3; a++) d[a] = 2.0 * uniform(&s) - 1.0;
        len2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
    } while (len2 > 1.0 || len2 < 1e-12);
    double f = r / sqrt(len2);
    for (int a = 0; a < 3; a++) out[a] = (float)(c->centre[a] + f * d[a]);
}

/* ---- the splat */

/* floorf without the libm call (no SSE4.1 rounding instruction in a generic
 * x86-64 build): exact for every float of magnitude below 2^62. */
static inline int64_t floor_i(float t)
{
    int64_t i = (int64_t)t;
    return i - (t < (float)i);
}

/* Adds the particles of bins z and z+1 (lower planes z-1 and z) to plane z,
 * in stored order. */
static void splat_plane(const ess_gen_nbody *nb, uint32_t z, nb_plane *pl)
{
    const int64_t n = nb->n;
    float *buf = pl->cell;
    for (uint32_t b = z; b <= z + 1; b++) {
        const uint64_t e = nb->bin_start[b + 1];
        for (uint64_t i = nb->bin_start[b]; i < e; i++) {
            const float *p = nb->pos + 3 * i;
            float tz = p[2] - 0.5f;
            float fz = tz - (float)floor_i(tz);
            float wz = (b == z) ? fz : 1.0f - fz;   /* upper or lower plane */
            float tx = p[0] - 0.5f, ty = p[1] - 0.5f;
            int64_t x0 = floor_i(tx), y0 = floor_i(ty);
            float fx = tx - (float)x0, fy = ty - (float)y0;
            float wx[2] = {1.0f - fx, fx}, wy[2] = {1.0f - fy, fy};
            for (int dy = 0; dy < 2; dy++) {
                int64_t y = y0 + dy;
                if (y < 0 || y >= n) continue;
                pl->row[y] = 1;
                for (int dx = 0; dx < 2; dx++) {
                    int64_t x = x0 + dx;
                    if (x < 0 || x >= n) continue;
                    buf[y * n + x] += wz * wy[dy] * wx[dx];
                }
            }
        }
    }
}

/* The largest cell of plane z touched by its particles; zeroes those cells
 * and row flags, restoring the all-zero plane. */
static float touched_max_clear(const ess_gen_nbody *nb, uint32_t z, nb_plane *pl)
{
    const int64_t n = nb->n;
    float m = 0.0f;
    for (uint64_t i = nb->bin_start[z]; i < nb->bin_start[z + 2]; i++) {
        const float *p = nb->pos + 3 * i;
        int64_t x0 = floor_i(p[0] - 0.5f), y0 = floor_i(p[1] - 0.5f);
        for (int64_t y = y0; y <= y0 + 1; y++) {
            if (y < 0 || y >= n) continue;
            pl->row[y] = 0;
            for (int64_t x = x0; x <= x0 + 1; x++) {
                if (x < 0 || x >= n) continue;
                float *c = &pl->cell[y * n + x];
                if (*c > m) m = *c;
                *c = 0.0f;
            }
        }
    }
    return m;
}

static ess_status ensure_planes(ess_gen_nbody *nb, ess_error *err)
{
    int want = thread_count();
    if (want <= nb->planes) return ESS_OK;
    nb_plane *p = realloc(nb->plane, (size_t)want * sizeof *p);
    if (!p) return ess_fail(err, ESS_E_NOMEM, "nbody: out of memory for plane buffers");
    nb->plane = p;
    const size_t cells = (size_t)nb->n * nb->n;
    for (int t = nb->planes; t < want; t++) {
        p[t].cell = calloc(cells, sizeof(float));
        p[t].row = calloc(nb->n, 1);
        if (!p[t].cell || !p[t].row) {
            free(p[t].cell);
            free(p[t].row);
            return ess_fail(err, ESS_E_NOMEM, "nbody: out of memory for a %ux%u float plane",
                            nb->n, nb->n);
        }
        nb->planes = t + 1;
    }
    return ESS_OK;
}

/* CIC key of a particle along one axis (its lower cell + 1, in [0, n]),
 * or -1 when the particle is outside the box. */
static int64_t particle_key(const float *p, uint32_t n, int axis)
{
    const float fn = (float)n;
    for (int a = 0; a < 3; a++)
        if (!(p[a] >= 0.0f && p[a] < fn)) return -1;
    return floor_i(p[axis] - 0.5f) + 1;
}

/* Stable counting sort of count particles from src into dst by key `axis`,
 * dropping keys of -1; *kept gets the number written and start (n+2 entries,
 * may be NULL) the first index of every key. The particle range is cut into
 * NB_SORT_CHUNKS fixed chunks, each counted and scattered by one thread, so
 * the result is that of a serial stable sort whatever the thread count.
 * counts holds NB_SORT_CHUNKS * (n+1) words. */
static void sort_pass(const float *src, uint64_t count, int axis, uint32_t n, uint64_t *counts,
                      uint64_t *start, float *dst, uint64_t *kept)
{
    const size_t keys = (size_t)n + 1;
    memset(counts, 0, (size_t)NB_SORT_CHUNKS * keys * sizeof *counts);
    #pragma omp parallel for schedule(dynamic, 1)
    for (int ch = 0; ch < NB_SORT_CHUNKS; ch++) {
        uint64_t lo = count * (uint64_t)ch / NB_SORT_CHUNKS;
        uint64_t hi = count * (uint64_t)(ch + 1) / NB_SORT_CHUNKS;
        uint64_t *cnt = counts + (size_t)ch * keys;
        for (uint64_t i = lo; i < hi; i++) {
            int64_t k = particle_key(src + 3 * i, n, axis);
            if (k >= 0) cnt[k]++;
        }
    }
    uint64_t total = 0;
    for (size_t k = 0; k < keys; k++) {
        if (start) start[k] = total;
        for (int ch = 0; ch < NB_SORT_CHUNKS; ch++) {
            uint64_t c = counts[(size_t)ch * keys + k];
            counts[(size_t)ch * keys + k] = total;   /* now: where this chunk writes */
            total += c;
        }
    }
    if (start) start[keys] = total;
    *kept = total;
    #pragma omp parallel for schedule(dynamic, 1)
    for (int ch = 0; ch < NB_SORT_CHUNKS; ch++) {
        uint64_t lo = count * (uint64_t)ch / NB_SORT_CHUNKS;
        uint64_t hi = count * (uint64_t)(ch + 1) / NB_SORT_CHUNKS;
        uint64_t *at = counts + (size_t)ch * keys;
        for (uint64_t i = lo; i < hi; i++) {
            int64_t k = particle_key(src + 3 * i, n, axis);
            if (k < 0) continue;
            memcpy(dst + 3 * at[k]++, src + 3 * i, 3 * sizeof(float));
        }
    }
}

/* ---- public */

ess_status ess_gen_nbody_create(uint32_t n, uint64_t particles, uint64_t seed,
                                ess_gen_nbody **out, ess_error *err)
{
    *out = NULL;
    if (n < 1 || n > ESS_MAX_AXIS)
        return ess_fail(err, ESS_E_USAGE, "nbody: size %u outside 1..%u", n, ESS_MAX_AXIS);
    if (particles < 1 || particles > ESS_GEN_MAX_PARTICLES)
        return ess_fail(err, ESS_E_USAGE, "nbody: particle count %llu outside 1..%llu",
                        (unsigned long long)particles,
                        (unsigned long long)ESS_GEN_MAX_PARTICLES);
    ess_gen_nbody *nb = calloc(1, sizeof *nb);
    if (!nb) return ess_fail(err, ESS_E_NOMEM, "nbody: out of memory");
    nb->n = n;
    ess_status st = ESS_OK;
    float *raw = NULL;
    uint64_t *counts = NULL;

    nb_clump clumps[NB_MAX_CLUMPS];
    int k = make_clumps(n, particles, seed, clumps);

    raw = malloc((size_t)particles * 3 * sizeof *raw);
    nb->bin_start = calloc((size_t)n + 2, sizeof *nb->bin_start);
    counts = calloc((size_t)NB_SORT_CHUNKS * ((size_t)n + 1), sizeof *counts);
    if (!raw || !nb->bin_start || !counts) {
        st = ess_fail(err, ESS_E_NOMEM, "nbody: out of memory for %llu particles",
                      (unsigned long long)particles);
        goto fail;
    }

    #pragma omp parallel for schedule(static)
    for (int64_t ii = 0; ii < (int64_t)particles; ii++) {
        uint64_t i = (uint64_t)ii;
        int c = 0;
        while (c + 1 < k && i >= clumps[c + 1].first) c++;
        make_particle(&clumps[c], seed, i, raw + 3 * i);
    }

    /* Two stable counting sorts (least significant key first): by CIC row,
     * then by CIC plane. The plane order is what the per-plane splat needs;
     * the row order within a plane makes its scattered adds walk the plane
     * forwards instead of at random (much fewer cache misses at 2048^3).
     * The first pass also drops the particles outside the box. */
    uint64_t total = 0;
    float *by_row = malloc((size_t)particles * 3 * sizeof *by_row);
    if (!by_row) {
        st = ess_fail(err, ESS_E_NOMEM, "nbody: out of memory for %llu particles",
                      (unsigned long long)particles);
        goto fail;
    }
    sort_pass(raw, particles, 1, n, counts, NULL, by_row, &total);
    free(raw);
    raw = NULL;
    nb->inside = total;
    nb->pos = malloc((size_t)(total ? total : 1) * 3 * sizeof *nb->pos);
    if (!nb->pos) {
        free(by_row);
        st = ess_fail(err, ESS_E_NOMEM, "nbody: out of memory for %llu particles",
                      (unsigned long long)total);
        goto fail;
    }
    sort_pass(by_row, total, 2, n, counts, nb->bin_start, nb->pos, &total);
    free(by_row);
    free(counts);
    counts = NULL;

    /* First pass: the maximum density, for the normalisation. */
    st = ensure_planes(nb, err);
    if (st != ESS_OK) goto fail;
    float dmax = 0.0f;
    #pragma omp parallel for schedule(dynamic, 1) reduction(max : dmax)
    for (int64_t z = 0; z < (int64_t)n; z++) {
        nb_plane *pl = &nb->plane[thread_id()];
        splat_plane(nb, (uint32_t)z, pl);
        float m = touched_max_clear(nb, (uint32_t)z, pl);
        if (m > dmax) dmax = m;
    }
    nb->dmax = dmax;
    *out = nb;
    return ESS_OK;

fail:
    free(raw);
    free(counts);
    ess_gen_nbody_destroy(nb);
    return st;
}

/* Most cells are empty: a block whose bits are all zero (a vectorisable OR)
 * is written as zeros without a per-cell branch. Each non-zero cell is mapped
 * and reset to 0, restoring the all-zero plane. */
#define MAP_BLOCK 64

static int block_empty(const float *buf)
{
    uint32_t bits[MAP_BLOCK], any = 0;
    memcpy(bits, buf, sizeof bits);
    for (int i = 0; i < MAP_BLOCK; i++) any |= bits[i];
    return any == 0;
}

static float map_value(float d, float inv)
{
    float v = log1pf(d) * inv;
    return v > 1.0f ? 1.0f : v;
}

static void map_row_f32(float *buf, size_t cells, float inv, float *o)
{
    size_t i = 0;
    for (; i + MAP_BLOCK <= cells; i += MAP_BLOCK) {
        if (block_empty(buf + i)) {
            memset(o + i, 0, MAP_BLOCK * sizeof *o);
            continue;
        }
        for (size_t j = i; j < i + MAP_BLOCK; j++) {
            float d = buf[j];
            o[j] = d > 0.0f ? map_value(d, inv) : 0.0f;
            buf[j] = 0.0f;
        }
    }
    for (; i < cells; i++) {
        float d = buf[i];
        o[i] = d > 0.0f ? map_value(d, inv) : 0.0f;
        buf[i] = 0.0f;
    }
}

static uint8_t map_u8(float d, float inv)
{
    return d > 0.0f ? (uint8_t)(1.0f + floorf(254.0f * map_value(d, inv) + 0.5f)) : 0;
}

static void map_row_u8(float *buf, size_t cells, float inv, uint8_t *o)
{
    size_t i = 0;
    for (; i + MAP_BLOCK <= cells; i += MAP_BLOCK) {
        if (block_empty(buf + i)) {
            memset(o + i, 0, MAP_BLOCK);
            continue;
        }
        for (size_t j = i; j < i + MAP_BLOCK; j++) {
            o[j] = map_u8(buf[j], inv);
            buf[j] = 0.0f;
        }
    }
    for (; i < cells; i++) {
        o[i] = map_u8(buf[i], inv);
        buf[i] = 0.0f;
    }
}

/* Maps plane pl into o (n*n voxels of type) and leaves pl all zero. */
static void map_plane(nb_plane *pl, uint32_t n, ess_voxel_type type, float inv, void *o)
{
    const size_t vs = type == ESS_VOXEL_F32 ? 4 : 1;
    for (uint32_t y = 0; y < n; y++) {
        char *orow = (char *)o + (size_t)y * n * vs;
        if (!pl->row[y]) {
            memset(orow, 0, (size_t)n * vs);
            continue;
        }
        pl->row[y] = 0;
        float *row = pl->cell + (size_t)y * n;
        if (type == ESS_VOXEL_F32) map_row_f32(row, n, inv, (float *)orow);
        else map_row_u8(row, n, inv, (uint8_t *)orow);
    }
}

ess_status ess_gen_nbody_slab(ess_gen_nbody *nb, ess_voxel_type type, uint32_t z0, uint32_t nz,
                              void *out, ess_error *err)
{
    if (type != ESS_VOXEL_U8 && type != ESS_VOXEL_F32)
        return ess_fail(err, ESS_E_USAGE, "nbody: only uint8 and float32 are generated");
    if ((uint64_t)z0 + nz > nb->n)
        return ess_fail(err, ESS_E_USAGE, "nbody: planes %u..%llu outside 0..%u", z0,
                        (unsigned long long)z0 + nz - 1, nb->n - 1);
    ess_status st = ensure_planes(nb, err);
    if (st != ESS_OK) return st;
    const size_t cells = (size_t)nb->n * nb->n;
    const float inv = nb->dmax > 0.0f ? 1.0f / log1pf(nb->dmax) : 0.0f;

    #pragma omp parallel for schedule(dynamic, 1)
    for (int64_t zz = 0; zz < (int64_t)nz; zz++) {
        nb_plane *pl = &nb->plane[thread_id()];
        splat_plane(nb, z0 + (uint32_t)zz, pl);
        map_plane(pl, nb->n, type, inv, (char *)out + (size_t)zz * cells * (type == ESS_VOXEL_F32 ? 4 : 1));
    }
    return ESS_OK;
}

double ess_gen_nbody_max_density(const ess_gen_nbody *nb) { return nb->dmax; }
uint64_t ess_gen_nbody_inside(const ess_gen_nbody *nb) { return nb->inside; }
const float *ess_gen_nbody_positions(const ess_gen_nbody *nb) { return nb->pos; }

void ess_gen_nbody_destroy(ess_gen_nbody *nb)
{
    if (!nb) return;
    for (int t = 0; t < nb->planes; t++) {
        free(nb->plane[t].cell);
        free(nb->plane[t].row);
    }
    free(nb->plane);
    free(nb->pos);
    free(nb->bin_start);
    free(nb);
}

uint64_t ess_gen_nbody_default_particles(uint32_t n)
{
    double s = (double)n / 256.0;
    double p = floor(200000.0 * s * s * s + 0.5);
    if (p < 1.0) p = 1.0;
    if (p > (double)ESS_GEN_MAX_PARTICLES) p = (double)ESS_GEN_MAX_PARTICLES;
    return (uint64_t)p;
}
