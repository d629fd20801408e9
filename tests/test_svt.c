/* Occupancy bricks and summed volume tables of the OpenMP backend: the
 * brick classification against the backend's own omp_classify mask, and
 * SVT counts and tight boxes against a triple loop over that mask, on random
 * boxes of random volumes (odd sizes, boxes straddling bricks and sticking
 * out of the volume).
 *
 * The SVT code is private to the plugin, so it is compiled in here. */
#include "support.h"

#include "../src/backend_omp/svt.c"

/* The plugin's classification mask (1 byte per voxel). */
static uint8_t *plugin_mask(const ess_backend_v1 *be, const ess_volume *vol, const ess_tf *tf, uint64_t *occupied)
{
    void *ctx = open_ctx(be, vol, tf, ESS_FILTER_SW);
    uint8_t *mask = malloc(vol->voxels);
    assert_non_null(mask);
    ess_classify_result res;
    ess_error err;
    assert_int_equal(be->classify(ctx, mask, &res, NULL, &err), ESS_OK);
    be->destroy(ctx);
    *occupied = res.occupied_voxels;
    return mask;
}

static void alpha_prefix_of(const ess_tf *tf, uint32_t *prefix)
{
    prefix[0] = 0;
    for (uint32_t i = 0; i < tf->entries; i++) prefix[i + 1] = prefix[i] + (tf->rgba[4 * i + 3] > 0.0f);
}

static void build_svt(const ess_volume *vol, const ess_tf *tf, omp_svt *s)
{
    ess_tf_lut lut = ess_tf_lut_of(tf);
    uint32_t *prefix = malloc(sizeof(uint32_t) * (tf->entries + 1));
    assert_non_null(prefix);
    alpha_prefix_of(tf, prefix);
    ess_error err;
    assert_int_equal(omp_svt_classify(vol, &lut, prefix, s, &err), ESS_OK);
    assert_int_equal(omp_svt_tables(s, &err), ESS_OK);
    free(prefix);
}

static int bit_at(const omp_svt *s, int64_t x, int64_t y, int64_t z)
{
    const uint64_t b = ((uint64_t)(z / 32) * s->nb[1] + (uint64_t)(y / 32)) * s->nb[0] + (uint64_t)(x / 32);
    if (s->slot[b] == SVT_EMPTY) return 0;
    if (s->slot[b] == SVT_FULL) return 1;
    return (s->bits[(uint64_t)s->slot[b] * SVT_WORDS + (uint64_t)(z % 32) * 32 + (uint64_t)(y % 32)] >> (x % 32)) & 1u;
}

/* The bricks hold exactly the plugin's mask; per-brick counts and kinds agree. */
static void check_classification(const omp_svt *s, const ess_volume *vol, const uint8_t *mask, uint64_t occupied)
{
    const int64_t X = (int64_t)vol->dims[0], Y = (int64_t)vol->dims[1], Z = (int64_t)vol->dims[2];
    for (int64_t z = 0; z < Z; z++)
        for (int64_t y = 0; y < Y; y++)
            for (int64_t x = 0; x < X; x++) {
                if (bit_at(s, x, y, z) != mask[x + X * (y + Y * z)]) {
                    fprintf(stderr, "voxel (%lld,%lld,%lld): bricks %d, omp_classify %d\n", (long long)x, (long long)y,
                            (long long)z, bit_at(s, x, y, z), mask[x + X * (y + Y * z)]);
                    fail();
                }
            }
    assert_int_equal(s->total, occupied);
    uint64_t mixed = 0;
    for (uint64_t b = 0; b < s->bricks; b++) {
        const int64_t bx = (int64_t)(b % s->nb[0]), by = (int64_t)((b / s->nb[0]) % s->nb[1]),
                      bz = (int64_t)(b / ((uint64_t)s->nb[0] * s->nb[1]));
        uint64_t n = 0, cells = 0;
        for (int64_t z = bz * 32; z < bz * 32 + 32 && z < Z; z++)
            for (int64_t y = by * 32; y < by * 32 + 32 && y < Y; y++)
                for (int64_t x = bx * 32; x < bx * 32 + 32 && x < X; x++) {
                    n += mask[x + X * (y + Y * z)];
                    cells++;
                }
        assert_int_equal(s->count[b], n);
        if (n == 0) assert_int_equal(s->slot[b], SVT_EMPTY);
        else if (n == cells) assert_int_equal(s->slot[b], SVT_FULL);
        else assert_int_equal(s->slot[b], (int32_t)mixed++);
    }
    assert_int_equal(s->mixed, mixed);
}

/* Random boxes: counts and tight boxes against the triple loop. */
static void check_queries(const omp_svt *s, const ess_volume *vol, const uint8_t *mask, uint64_t seed, int boxes)
{
    const int64_t X = (int64_t)vol->dims[0], Y = (int64_t)vol->dims[1], Z = (int64_t)vol->dims[2];
    const int64_t D[3] = {X, Y, Z};
    for (int q = 0; q < boxes; q++) {
        int32_t lo[3], hi[3];
        for (int a = 0; a < 3; a++) {
            /* from a voxel up to the whole axis, sometimes past either end */
            int64_t p = (int64_t)(rng_uniform(&seed) * (double)(D[a] + 4)) - 2;
            int64_t w = 1 + (int64_t)(rng_uniform(&seed) * rng_uniform(&seed) * (double)(D[a] + 2));
            if (q == 0) {
                p = 0;
                w = D[a];
            }
            lo[a] = (int32_t)p;
            hi[a] = (int32_t)(p + w);
        }
        uint64_t n = 0;
        int32_t tl[3] = {INT32_MAX, INT32_MAX, INT32_MAX}, th[3] = {INT32_MIN, INT32_MIN, INT32_MIN};
        for (int64_t z = lo[2] < 0 ? 0 : lo[2]; z < hi[2] && z < Z; z++)
            for (int64_t y = lo[1] < 0 ? 0 : lo[1]; y < hi[1] && y < Y; y++)
                for (int64_t x = lo[0] < 0 ? 0 : lo[0]; x < hi[0] && x < X; x++) {
                    if (!mask[x + X * (y + Y * z)]) continue;
                    n++;
                    const int64_t p[3] = {x, y, z};
                    for (int a = 0; a < 3; a++) {
                        if (p[a] < tl[a]) tl[a] = (int32_t)p[a];
                        if (p[a] + 1 > th[a]) th[a] = (int32_t)p[a] + 1;
                    }
                }
        assert_int_equal(omp_svt_count(s, lo, hi), n);
        int32_t gl[3] = {-7, -7, -7}, gh[3] = {-7, -7, -7};
        int found = omp_svt_tight(s, lo, hi, gl, gh);
        assert_int_equal(found, n > 0);
        if (n > 0) {
            for (int a = 0; a < 3; a++) {
                assert_int_equal(gl[a], tl[a]);
                assert_int_equal(gh[a], th[a]);
            }
        } else {
            assert_int_equal(gl[0], -7); /* untouched */
        }
    }
}

typedef struct svt_case {
    uint64_t dims[3];
    test_pattern pat;
    ess_voxel_type type;
    int tf_kind; /* 0 random with spikes, 1 visible everywhere, 2 invisible everywhere */
} svt_case;

static void run_case(const svt_case *c, uint64_t seed, int boxes)
{
    const ess_backend_v1 *be = load_backend("omp");
    assert_non_null(be);
    void *buf = make_voxels(c->dims, c->type, c->pat, seed);
    if (c->type == ESS_VOXEL_F32) {
        /* NaNs: ignored by the rule, an all-NaN neighbourhood is unoccupied */
        float *f = buf;
        uint64_t n = c->dims[0] * c->dims[1] * c->dims[2], s2 = seed * 3 + 1;
        for (uint64_t i = 0; i < n; i++)
            if (rng_uniform(&s2) < 0.05) f[i] = NAN;
    }
    ess_volume vol;
    wrap_volume(buf, c->dims, c->type, &vol);
    ess_tf tf;
    ess_error err;
    if (c->tf_kind == 0) {
        make_tf(vol.value_min, vol.value_max + 1.0, seed + 11, 1, &tf);
    } else {
        float a = c->tf_kind == 1 ? 0.25f : 0.0f;
        ess_tf_point pts[2] = {{vol.value_min - 1.0, {1, 1, 1, a}}, {vol.value_max + 1.0, {1, 1, 1, a}}};
        assert_int_equal(ess_tf_bake(pts, 2, &tf, &err), ESS_OK);
    }
    uint64_t occupied;
    uint8_t *mask = plugin_mask(be, &vol, &tf, &occupied);
    omp_svt s;
    build_svt(&vol, &tf, &s);
    check_classification(&s, &vol, mask, occupied);
    check_queries(&s, &vol, mask, seed + 5, boxes);
    omp_svt_free(&s);
    free(mask);
    ess_tf_free(&tf);
    ess_volume_close(&vol);
    free(buf);
}

static void test_bricks_and_queries(void **state)
{
    (void)state;
    const svt_case cases[] = {
        {{1, 1, 1}, PATTERN_NOISE, ESS_VOXEL_U8, 1},
        {{37, 45, 33}, PATTERN_BLOBS, ESS_VOXEL_U8, 0},
        {{70, 20, 41}, PATTERN_NOISE, ESS_VOXEL_U16, 0},
        {{33, 65, 3}, PATTERN_SHELL, ESS_VOXEL_I16, 0},
        {{64, 64, 35}, PATTERN_SPONGE, ESS_VOXEL_U8, 0},
        {{40, 31, 47}, PATTERN_BLOBS, ESS_VOXEL_F32, 0},
        {{29, 66, 17}, PATTERN_NOISE, ESS_VOXEL_F64, 0},
        {{65, 33, 40}, PATTERN_BLOBS, ESS_VOXEL_U8, 1},
        {{50, 9, 70}, PATTERN_SHELL, ESS_VOXEL_F32, 2},
        {{2100, 5, 3}, PATTERN_NOISE, ESS_VOXEL_U8, 0}, /* more than one row unit along x */
        {{2049, 3, 4}, PATTERN_BLOBS, ESS_VOXEL_F64, 1},
    };
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) run_case(&cases[i], 900 + 17 * i, 120);
}

/* 64-bit totals: a 2048x2048x1920 occupancy (more than 2^32 voxels) made of
 * full bricks and a few mixed ones, without a volume behind it. */
static void test_huge_counts(void **state)
{
    (void)state;
    omp_svt s;
    memset(&s, 0, sizeof s);
    const int32_t dims[3] = {2048, 2048, 1920};
    for (int a = 0; a < 3; a++) {
        s.dims[a] = dims[a];
        s.nb[a] = dims[a] / 32;
    }
    s.bricks = (uint64_t)s.nb[0] * s.nb[1] * s.nb[2];
    s.slot = malloc(s.bricks * sizeof *s.slot);
    s.count = malloc(s.bricks * sizeof *s.count);
    assert_non_null(s.slot);
    assert_non_null(s.count);
    /* every brick full but the first one of every 1000: mixed, one voxel at (1,2,3) */
    s.mixed = (s.bricks + 999) / 1000;
    s.bits = calloc(s.mixed * SVT_WORDS, sizeof(uint32_t));
    assert_non_null(s.bits);
    uint64_t m = 0;
    for (uint64_t b = 0; b < s.bricks; b++) {
        if (b % 1000 == 0) {
            s.slot[b] = (int32_t)m;
            s.count[b] = 1;
            s.bits[m * SVT_WORDS + 3 * 32 + 2] = 1u << 1;
            m++;
        } else {
            s.slot[b] = SVT_FULL;
            s.count[b] = 32768;
        }
        s.total += s.count[b];
    }
    ess_error err;
    assert_int_equal(omp_svt_tables(&s, &err), ESS_OK);
    const int32_t lo[3] = {0, 0, 0};
    const uint64_t expect = (uint64_t)2048 * 2048 * 1920 - s.mixed * 32767u;
    assert_true(expect > UINT32_MAX);
    assert_int_equal(omp_svt_count(&s, lo, dims), expect);
    /* a box off the brick raster: [5, 2047) x [7, 2040) x [1, 1919) */
    const int32_t l2[3] = {5, 7, 1}, h2[3] = {2047, 2040, 1919};
    uint64_t want = (uint64_t)(2047 - 5) * (2040 - 7) * (1919 - 1);
    for (uint64_t b = 0; b < s.bricks; b += 1000) {
        const int64_t bx = (int64_t)(b % s.nb[0]), by = (int64_t)((b / s.nb[0]) % s.nb[1]),
                      bz = (int64_t)(b / ((uint64_t)s.nb[0] * s.nb[1]));
        /* the brick's part of the box, minus the one voxel if it is inside */
        int64_t part = 1, in = 1;
        const int64_t o[3] = {bx * 32, by * 32, bz * 32}, v[3] = {1, 2, 3};
        for (int a = 0; a < 3; a++) {
            int64_t a0 = o[a] > l2[a] ? o[a] : l2[a], a1 = o[a] + 32 < h2[a] ? o[a] + 32 : h2[a];
            part *= a1 > a0 ? a1 - a0 : 0;
            if (o[a] + v[a] < l2[a] || o[a] + v[a] >= h2[a]) in = 0;
        }
        want -= (uint64_t)(part - in);
    }
    assert_int_equal(omp_svt_count(&s, l2, h2), want);
    int32_t tl[3], th[3];
    assert_true(omp_svt_tight(&s, l2, h2, tl, th));
    for (int a = 0; a < 3; a++) {
        assert_int_equal(tl[a], l2[a]);
        assert_int_equal(th[a], h2[a]);
    }
    omp_svt_free(&s);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_bricks_and_queries),
        cmocka_unit_test(test_huge_counts),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
