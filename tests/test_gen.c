/* Generators: each one against an independent brute-force statement of its
 * definition, determinism (repeat, thread count, slab size), and the written
 * .raw/.nhdr pair read back through ess_volume_open. */
#include <stdarg.h>
#include <stddef.h>
#include <setjmp.h>
#include <stdint.h>
#include <cmocka.h>

#include <dirent.h>
#include <math.h>
#include <omp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "essbench/gen.h"
#include "essbench/volume.h"
#include "../src/commands.h"

static size_t vsize(ess_voxel_type t) { return t == ESS_VOXEL_F32 ? 4 : 1; }

static void *gen_alloc(const ess_gen_params *p)
{
    size_t bytes = (size_t)p->size * p->size * p->size * vsize(p->type);
    void *buf = malloc(bytes ? bytes : 1);
    assert_non_null(buf);
    return buf;
}

static void *gen_whole(const ess_gen_params *p)
{
    void *buf = gen_alloc(p);
    ess_error err = {{0}};
    ess_status st = ess_gen_fill(p, buf, &err);
    if (st != ESS_OK) fail_msg("ess_gen_fill: %s", err.msg);
    return buf;
}

static size_t gen_bytes(const ess_gen_params *p)
{
    return (size_t)p->size * p->size * p->size * vsize(p->type);
}

/* ---- Menger: brute force from the definition */

/* Integer form for sizes that 3^level divides: the cell of voxel i at level
 * l has width n/3^l, its digit is (i / width) % 3. */
static int menger_solid_int(uint32_t n, uint32_t level, uint32_t x, uint32_t y, uint32_t z)
{
    uint32_t w = n;
    for (uint32_t l = 1; l <= level; l++) {
        w /= 3;
        int ones = ((x / w) % 3 == 1) + ((y / w) % 3 == 1) + ((z / w) % 3 == 1);
        if (ones >= 2) return 0;
    }
    return 1;
}

/* Floating-point form for any size: centre (i+0.5)/n, digit floor(c*3^l)%3.
 * c*3^l is never an integer (odd over even), so floor is safe here. */
static int menger_solid_fp(uint32_t n, uint32_t level, uint32_t x, uint32_t y, uint32_t z)
{
    double c[3] = {(x + 0.5) / n, (y + 0.5) / n, (z + 0.5) / n};
    double p = 1.0;
    for (uint32_t l = 1; l <= level; l++) {
        p *= 3.0;
        int ones = 0;
        for (int a = 0; a < 3; a++) ones += ((long)floor(c[a] * p)) % 3 == 1;
        if (ones >= 2) return 0;
    }
    return 1;
}

static void check_menger(uint32_t n, uint32_t level, ess_voxel_type type)
{
    ess_gen_params p;
    ess_gen_params_default(ESS_GEN_MENGER, &p);
    p.size = n;
    p.level = level;
    p.type = type;
    void *v = gen_whole(&p);
    int aligned = 1;
    uint64_t pw = 1;
    for (uint32_t l = 0; l < level; l++) pw *= 3;
    if (n % pw) aligned = 0;
    uint64_t solid = 0;
    for (uint32_t z = 0; z < n; z++)
        for (uint32_t y = 0; y < n; y++)
            for (uint32_t x = 0; x < n; x++) {
                size_t i = ((size_t)z * n + y) * n + x;
                int want = aligned ? menger_solid_int(n, level, x, y, z)
                                   : menger_solid_fp(n, level, x, y, z);
                if (aligned) assert_int_equal(want, menger_solid_fp(n, level, x, y, z));
                if (type == ESS_VOXEL_U8) {
                    uint8_t got = ((uint8_t *)v)[i];
                    assert_int_equal(got, want ? 255 : 0);
                } else {
                    float got = ((float *)v)[i];
                    assert_true(got == (want ? 1.0f : 0.0f));
                }
                solid += (uint64_t)want;
            }
    if (aligned) {
        uint64_t expect = 1, m = n / pw;
        for (uint32_t l = 0; l < level; l++) expect *= 20;
        expect *= m * m * m;
        assert_int_equal(solid, expect);
    }
    free(v);
}

static void test_menger_brute_force(void **state)
{
    (void)state;
    check_menger(27, 3, ESS_VOXEL_U8);
    check_menger(9, 1, ESS_VOXEL_U8);
    check_menger(9, 2, ESS_VOXEL_F32);
    check_menger(18, 2, ESS_VOXEL_U8);   /* two voxels per level-2 cell */
    check_menger(28, 2, ESS_VOXEL_U8);   /* not a multiple of 9 */
    check_menger(10, 3, ESS_VOXEL_F32);  /* level finer than the voxels */
    check_menger(5, 0, ESS_VOXEL_U8);    /* level 0: a solid cube */
    check_menger(1, 1, ESS_VOXEL_U8);
}

static void test_menger_default_level(void **state)
{
    (void)state;
    assert_int_equal(ess_gen_menger_default_level(1), 0);
    assert_int_equal(ess_gen_menger_default_level(2), 0);
    assert_int_equal(ess_gen_menger_default_level(3), 1);
    assert_int_equal(ess_gen_menger_default_level(26), 2);
    assert_int_equal(ess_gen_menger_default_level(27), 3);
    assert_int_equal(ess_gen_menger_default_level(729), 6);
    assert_int_equal(ess_gen_menger_default_level(2048), 6);
    assert_int_equal(ess_gen_menger_default_level(65536), 10);
    ess_gen_params p;
    ess_gen_params_default(ESS_GEN_MENGER, &p);
    assert_int_equal(p.size, 243);
    assert_int_equal(p.level, 5);
}

/* ---- Shells: brute force of the documented profile at every voxel */

static double shells_ref(uint32_t n, uint32_t x, uint32_t y, uint32_t z)
{
    double c = n / 2.0, dx = x + 0.5 - c, dy = y + 0.5 - c, dz = z + 0.5 - c;
    double r = sqrt(dx * dx + dy * dy + dz * dz), best = 0.0;
    double h = ess_gen_shells_half_thickness(n);
    for (uint32_t k = 0; k < ESS_GEN_SHELLS_COUNT; k++) {
        double s = fabs(r - ess_gen_shells_radius(n, k)) - h, v;
        if (s <= 0) v = 1.0;
        else if (s >= ESS_GEN_SHELLS_RAMP) v = 0.0;
        else {
            double t = s / ESS_GEN_SHELLS_RAMP;
            v = 1.0 - t * t * (3.0 - 2.0 * t);
        }
        v *= ess_gen_shells_peak(k);
        if (v > best) best = v;
    }
    return best;
}

static void check_shells(uint32_t n, ess_voxel_type type)
{
    ess_gen_params p;
    ess_gen_params_default(ESS_GEN_SHELLS, &p);
    p.size = n;
    p.type = type;
    void *v = gen_whole(&p);
    uint64_t nonzero = 0;
    for (uint32_t z = 0; z < n; z++)
        for (uint32_t y = 0; y < n; y++)
            for (uint32_t x = 0; x < n; x++) {
                size_t i = ((size_t)z * n + y) * n + x;
                double want = shells_ref(n, x, y, z);
                if (type == ESS_VOXEL_U8) {
                    int got = ((uint8_t *)v)[i];
                    int w = (int)floor(want * 255.0 + 0.5);
                    if (got != w) fail_msg("shells %u at %u,%u,%u: %d, want %d", n, x, y, z, got, w);
                    nonzero += got != 0;
                } else {
                    float got = ((float *)v)[i];
                    if (fabs(got - want) > 1e-6)
                        fail_msg("shells %u at %u,%u,%u: %g, want %g", n, x, y, z, got, want);
                    nonzero += got != 0.0f;
                }
            }
    /* empty centre, a solid shell on each radius, empty between shells */
    uint32_t m = n / 2;
    size_t centre = ((size_t)m * n + m) * n + m;
    if (type == ESS_VOXEL_U8) assert_int_equal(((uint8_t *)v)[centre], 0);
    else assert_true(((float *)v)[centre] == 0.0f);
    for (uint32_t k = 0; k < ESS_GEN_SHELLS_COUNT; k++) {
        uint32_t x = (uint32_t)floor(n / 2.0 + ess_gen_shells_radius(n, k));
        size_t i = ((size_t)m * n + m) * n + x;
        double got = type == ESS_VOXEL_U8 ? ((uint8_t *)v)[i] / 255.0 : ((float *)v)[i];
        assert_true(got > 0.9 * ess_gen_shells_peak(k));
    }
    for (uint32_t k = 0; k + 1 < ESS_GEN_SHELLS_COUNT; k++) {
        double mid = 0.5 * (ess_gen_shells_radius(n, k) + ess_gen_shells_radius(n, k + 1));
        uint32_t x = (uint32_t)floor(n / 2.0 + mid);
        size_t i = ((size_t)m * n + m) * n + x;
        double got = type == ESS_VOXEL_U8 ? ((uint8_t *)v)[i] : ((float *)v)[i];
        assert_true(got == 0.0);
    }
    /* thin: a small fraction of the volume */
    assert_true(nonzero > 0);
    assert_true(nonzero < (uint64_t)n * n * n / 4);
    free(v);
}

static void test_shells_brute_force(void **state)
{
    (void)state;
    check_shells(64, ESS_VOXEL_U8);
    check_shells(65, ESS_VOXEL_F32);   /* odd size: centre inside a voxel */
    check_shells(100, ESS_VOXEL_U8);
}

/* ---- N-body: a dense double-precision CIC of the same particles */

static void test_nbody_against_dense_cic(void **state)
{
    (void)state;
    const uint32_t n = 40;
    const uint64_t particles = 30000;
    ess_error err = {{0}};
    ess_gen_nbody *nb;
    assert_int_equal(ess_gen_nbody_create(n, particles, 7, &nb, &err), ESS_OK);
    uint64_t inside = ess_gen_nbody_inside(nb);
    assert_true(inside <= particles);
    assert_true(inside > particles * 8 / 10);
    const float *pos = ess_gen_nbody_positions(nb);

    size_t cells = (size_t)n * n * n;
    double *ref = calloc(cells, sizeof *ref);
    assert_non_null(ref);
    for (uint64_t i = 0; i < inside; i++) {
        const float *q = pos + 3 * i;
        long i0[3];
        double f[3];
        for (int a = 0; a < 3; a++) {
            assert_true(q[a] >= 0.0f && q[a] < (float)n);
            double t = (double)(q[a] - 0.5f);
            i0[a] = (long)floor(t);
            f[a] = t - floor(t);
        }
        for (int c = 0; c < 8; c++) {
            long ix = i0[0] + (c & 1), iy = i0[1] + ((c >> 1) & 1), iz = i0[2] + (c >> 2);
            if (ix < 0 || iy < 0 || iz < 0 || ix >= (long)n || iy >= (long)n || iz >= (long)n)
                continue;
            double w = ((c & 1) ? f[0] : 1 - f[0]) * (((c >> 1) & 1) ? f[1] : 1 - f[1]) *
                       ((c >> 2) ? f[2] : 1 - f[2]);
            ref[((size_t)iz * n + (size_t)iy) * n + (size_t)ix] += w;
        }
    }
    double dmax = 0, mass = 0;
    for (size_t i = 0; i < cells; i++) {
        if (ref[i] > dmax) dmax = ref[i];
        mass += ref[i];
    }
    /* CIC keeps the mass of every particle but the few whose cloud pokes
     * out of the box */
    assert_true(mass <= (double)inside + 1e-6 * inside);
    assert_true(mass > 0.97 * (double)inside);
    assert_true(fabs(ess_gen_nbody_max_density(nb) - dmax) <= 1e-4 * dmax);

    float *f32 = malloc(cells * sizeof *f32);
    uint8_t *u8 = malloc(cells);
    assert_non_null(f32);
    assert_non_null(u8);
    assert_int_equal(ess_gen_nbody_slab(nb, ESS_VOXEL_F32, 0, n, f32, &err), ESS_OK);
    assert_int_equal(ess_gen_nbody_slab(nb, ESS_VOXEL_U8, 0, n, u8, &err), ESS_OK);
    uint64_t nonzero = 0;
    int saw255 = 0;
    for (size_t i = 0; i < cells; i++) {
        double want = ref[i] > 0 ? log1p(ref[i]) / log1p(dmax) : 0.0;
        if (fabs(f32[i] - want) > 1e-4) fail_msg("nbody cell %zu: %g, want %g", i, f32[i], want);
        assert_true(f32[i] >= 0.0f && f32[i] <= 1.0f);
        assert_int_equal(ref[i] > 0, f32[i] > 0.0f);
        assert_int_equal(u8[i] == 0, f32[i] == 0.0f);
        if (u8[i]) {
            double uw = 1.0 + 254.0 * f32[i];
            assert_true(fabs(u8[i] - uw) <= 0.5 + 1e-3);
            nonzero++;
        }
        saw255 |= u8[i] == 255;
    }
    assert_true(saw255);
    assert_true(nonzero > 0);
    assert_true(nonzero < cells);
    free(ref);
    free(f32);
    free(u8);
    ess_gen_nbody_destroy(nb);
}

static void test_nbody_seeds_and_defaults(void **state)
{
    (void)state;
    ess_gen_params p;
    ess_gen_params_default(ESS_GEN_NBODY, &p);
    assert_int_equal(p.size, 256);
    assert_int_equal(p.seed, 1);
    assert_int_equal(p.particles, 200000);
    assert_int_equal(ess_gen_nbody_default_particles(512), 1600000);
    assert_int_equal(ess_gen_nbody_default_particles(1), 1);
    p.size = 32;
    p.particles = 5000;
    uint8_t *a = gen_whole(&p);
    p.seed = 2;
    uint8_t *b = gen_whole(&p);
    assert_true(memcmp(a, b, gen_bytes(&p)) != 0);
    uint64_t mass = 0;
    for (size_t i = 0; i < gen_bytes(&p); i++) mass += a[i];
    assert_true(mass > 0);
    free(a);
    free(b);
    /* one particle: some mass, and the densest cell is 255 */
    p.particles = 1;
    uint8_t *c = gen_whole(&p);
    int mx = 0;
    for (size_t i = 0; i < gen_bytes(&p); i++) mx = c[i] > mx ? c[i] : mx;
    assert_true(mx == 255 || mx == 0);   /* 0 only if it fell outside the box */
    free(c);
}

/* ---- determinism: repeat, thread count, slab size */

static void check_deterministic(const ess_gen_params *p)
{
    size_t bytes = gen_bytes(p);
    omp_set_num_threads(1);
    void *one = gen_whole(p);
    omp_set_num_threads(2);
    void *two = gen_whole(p);
    void *again = gen_whole(p);
    omp_set_num_threads(3);
    void *three = gen_whole(p);
    assert_memory_equal(one, two, bytes);
    assert_memory_equal(one, again, bytes);
    assert_memory_equal(one, three, bytes);

    /* slab by slab, uneven slabs */
    ess_gen *g;
    ess_error err = {{0}};
    assert_int_equal(ess_gen_open(p, &g, &err), ESS_OK);
    char *slabs = gen_alloc(p);
    size_t plane = (size_t)p->size * p->size * vsize(p->type);
    uint32_t z = 0, step = 1;
    while (z < p->size) {
        uint32_t nz = p->size - z < step ? p->size - z : step;
        assert_int_equal(ess_gen_slab(g, z, nz, slabs + (size_t)z * plane, &err), ESS_OK);
        z += nz;
        step = step % 4 + 1;
    }
    assert_int_equal(ess_gen_slab(g, p->size - 1, 2, slabs, &err), ESS_E_USAGE);
    ess_gen_close(g);
    assert_memory_equal(one, slabs, bytes);
    free(one);
    free(two);
    free(again);
    free(three);
    free(slabs);
}

static void test_deterministic(void **state)
{
    (void)state;
    int saved = omp_get_max_threads();
    ess_gen_params p;
    ess_gen_params_default(ESS_GEN_NBODY, &p);
    p.size = 48;
    p.particles = 40000;
    p.seed = 12345;
    check_deterministic(&p);
    p.type = ESS_VOXEL_F32;
    check_deterministic(&p);
    ess_gen_params_default(ESS_GEN_MENGER, &p);
    p.size = 30;
    check_deterministic(&p);
    ess_gen_params_default(ESS_GEN_SHELLS, &p);
    p.size = 41;
    p.type = ESS_VOXEL_F32;
    check_deterministic(&p);
    omp_set_num_threads(saved);
}

/* ---- writing */

static char g_tmp[256];

static int setup_tmp(void **state)
{
    (void)state;
    snprintf(g_tmp, sizeof g_tmp, "/tmp/test_gen.XXXXXX");
    return mkdtemp(g_tmp) ? 0 : -1;
}

static void rm_rf(const char *path)
{
    struct stat sb;
    if (lstat(path, &sb) != 0) return;
    if (S_ISDIR(sb.st_mode)) {
        DIR *d = opendir(path);
        struct dirent *e;
        while (d && (e = readdir(d)) != NULL) {
            if (!strcmp(e->d_name, ".") || !strcmp(e->d_name, "..")) continue;
            char sub[1024];
            snprintf(sub, sizeof sub, "%s/%s", path, e->d_name);
            rm_rf(sub);
        }
        if (d) closedir(d);
        rmdir(path);
    } else {
        unlink(path);
    }
}

static int teardown_tmp(void **state)
{
    (void)state;
    rm_rf(g_tmp);
    return 0;
}

static int count_entries(const char *dir)
{
    DIR *d = opendir(dir);
    assert_non_null(d);
    int n = 0;
    struct dirent *e;
    while ((e = readdir(d)) != NULL)
        if (strcmp(e->d_name, ".") && strcmp(e->d_name, "..")) n++;
    closedir(d);
    return n;
}

static void test_write_and_read_back(void **state)
{
    (void)state;
    char dir[512], raw[4096], nhdr[600];
    snprintf(dir, sizeof dir, "%s/a/b", g_tmp);   /* missing parents too */
    ess_gen_params p;
    ess_gen_params_default(ESS_GEN_NBODY, &p);
    p.size = 24;
    p.particles = 3000;
    p.type = ESS_VOXEL_F32;
    ess_error err = {{0}};
    ess_status st = ess_gen_write(&p, dir, raw, sizeof raw, &err);
    if (st != ESS_OK) fail_msg("ess_gen_write: %s", err.msg);
    char want[600];
    snprintf(want, sizeof want, "%s/nbody_24x24x24_float32.raw", dir);
    assert_string_equal(raw, want);
    assert_int_equal(count_entries(dir), 2);   /* no temporaries left */

    snprintf(nhdr, sizeof nhdr, "%s/nbody_24x24x24_float32.nhdr", dir);
    FILE *f = fopen(nhdr, "r");
    assert_non_null(f);
    char text[2048];
    size_t len = fread(text, 1, sizeof text - 1, f);
    fclose(f);
    text[len] = '\0';
    assert_non_null(strstr(text, "NRRD0004\n"));
    assert_non_null(strstr(text, "\ntype: float\n"));
    assert_non_null(strstr(text, "\ndimension: 3\n"));
    assert_non_null(strstr(text, "\nsizes: 24 24 24\n"));
    assert_non_null(strstr(text, "\nendian: little\n"));
    assert_non_null(strstr(text, "\nencoding: raw\n"));
    assert_non_null(strstr(text, "\nspacings: 1 1 1\n"));
    assert_non_null(strstr(text, "\ndata file: nbody_24x24x24_float32.raw\n"));

    void *mem = gen_whole(&p);
    const char *paths[2] = {nhdr, raw};
    for (int k = 0; k < 2; k++) {
        ess_volume_request req = {0};
        req.path = paths[k];
        ess_volume vol;
        st = ess_volume_open(&req, &vol, &err);
        if (st != ESS_OK) fail_msg("ess_volume_open %s: %s", paths[k], err.msg);
        assert_int_equal(vol.dims[0], 24);
        assert_int_equal(vol.dims[1], 24);
        assert_int_equal(vol.dims[2], 24);
        assert_int_equal(vol.type, ESS_VOXEL_F32);
        assert_true(vol.spacing[0] == 1.0 && vol.spacing[1] == 1.0 && vol.spacing[2] == 1.0);
        assert_memory_equal(vol.data, mem, gen_bytes(&p));
        assert_true(vol.value_min == 0.0);
        assert_true(vol.value_max == 1.0);
        ess_volume_close(&vol);
    }
    free(mem);

    /* rewriting replaces both files in place */
    st = ess_gen_write(&p, dir, NULL, 0, &err);
    assert_int_equal(st, ESS_OK);
    assert_int_equal(count_entries(dir), 2);
}

static void test_write_failures(void **state)
{
    (void)state;
    char file[512], dir[600];
    snprintf(file, sizeof file, "%s/plainfile", g_tmp);
    FILE *f = fopen(file, "w");
    assert_non_null(f);
    fclose(f);
    ess_gen_params p;
    ess_gen_params_default(ESS_GEN_SHELLS, &p);
    p.size = 8;
    ess_error err = {{0}};
    assert_int_equal(ess_gen_write(&p, file, NULL, 0, &err), ESS_E_INPUT);
    assert_non_null(strstr(err.msg, "plainfile"));
    snprintf(dir, sizeof dir, "%s/sub", file);
    assert_int_equal(ess_gen_write(&p, dir, NULL, 0, &err), ESS_E_INPUT);

    p.size = 0;
    assert_int_equal(ess_gen_write(&p, g_tmp, NULL, 0, &err), ESS_E_USAGE);
    ess_gen_params_default(ESS_GEN_MENGER, &p);
    p.level = ESS_GEN_MENGER_MAX_LEVEL + 1;
    assert_int_equal(ess_gen_params_check(&p, &err), ESS_E_USAGE);
    ess_gen_params_default(ESS_GEN_NBODY, &p);
    p.particles = 0;
    assert_int_equal(ess_gen_params_check(&p, &err), ESS_E_USAGE);
    p.particles = 10;
    p.type = ESS_VOXEL_U16;
    assert_int_equal(ess_gen_params_check(&p, &err), ESS_E_USAGE);
}

static int run_cli(int argc, const char **argv)
{
    return ess_cmd_gen(argc, (char **)argv);
}

static void test_cli(void **state)
{
    (void)state;
    char dir[512], path[700];
    snprintf(dir, sizeof dir, "%s/cli", g_tmp);
    const char *ok[] = {"gen", "menger", "-o", dir, "--size", "9", "--level=1", "--type", "float32"};
    assert_int_equal(run_cli(9, ok), 0);
    snprintf(path, sizeof path, "%s/menger_9x9x9_float32.raw", dir);
    struct stat sb;
    assert_int_equal(stat(path, &sb), 0);
    assert_int_equal(sb.st_size, 9 * 9 * 9 * 4);
    const char *nb[] = {"gen", "nbody", "-o", dir, "--size", "8", "--particles", "50", "--seed", "3"};
    assert_int_equal(run_cli(10, nb), 0);
    snprintf(path, sizeof path, "%s/nbody_8x8x8_uint8.nhdr", dir);
    assert_int_equal(stat(path, &sb), 0);

    const char *help[] = {"gen", "--help"};
    assert_int_equal(run_cli(2, help), 0);
    const char *none[] = {"gen"};
    assert_int_equal(run_cli(1, none), 1);
    const char *kind[] = {"gen", "sponge"};
    assert_int_equal(run_cli(2, kind), 1);
    const char *opt[] = {"gen", "shells", "--bogus"};
    assert_int_equal(run_cli(3, opt), 1);
    const char *size0[] = {"gen", "shells", "--size", "0"};
    assert_int_equal(run_cli(4, size0), 1);
    const char *sizebig[] = {"gen", "shells", "--size", "65537"};
    assert_int_equal(run_cli(4, sizebig), 1);
    const char *sizebad[] = {"gen", "shells", "--size", "12x"};
    assert_int_equal(run_cli(4, sizebad), 1);
    const char *nosize[] = {"gen", "shells", "--size"};
    assert_int_equal(run_cli(3, nosize), 1);
    const char *level[] = {"gen", "nbody", "--level", "2"};
    assert_int_equal(run_cli(4, level), 1);
    const char *seed[] = {"gen", "menger", "--seed", "2"};
    assert_int_equal(run_cli(4, seed), 1);
    const char *type[] = {"gen", "menger", "--type", "uint16"};
    assert_int_equal(run_cli(4, type), 1);
    const char *two[] = {"gen", "menger", "shells"};
    assert_int_equal(run_cli(3, two), 1);
    const char *parts[] = {"gen", "nbody", "--particles", "0"};
    assert_int_equal(run_cli(4, parts), 1);

    char file[600];
    snprintf(file, sizeof file, "%s/menger_9x9x9_float32.raw", dir);
    const char *bad_dir[] = {"gen", "shells", "--size", "4", "-o", file};
    assert_int_equal(run_cli(6, bad_dir), 2);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_menger_brute_force),
        cmocka_unit_test(test_menger_default_level),
        cmocka_unit_test(test_shells_brute_force),
        cmocka_unit_test(test_nbody_against_dense_cic),
        cmocka_unit_test(test_nbody_seeds_and_defaults),
        cmocka_unit_test(test_deterministic),
        cmocka_unit_test(test_write_and_read_back),
        cmocka_unit_test(test_write_failures),
        cmocka_unit_test(test_cli),
    };
    return cmocka_run_group_tests(tests, setup_tmp, teardown_tmp);
}
