/* What the structure tests (grid, kd, lbvh, hybrid) and the renderer test
 * share: a scene (voxels, volume, TF and a context, set up and torn down in
 * one call each), the orbit views every structure is compared to naive on,
 * and one view rendered naive and with a structure. The helpers return what
 * they measure; each test asserts its own tolerances on it, because how much
 * a structure must skip, and how exactly it must match, is the test's claim. */
#ifndef ESS_TEST_RENDER_CHECK_H
#define ESS_TEST_RENDER_CHECK_H

#include "support.h"

/* ---- scenes ------------------------------------------------------------------ */

typedef struct scene {
    const ess_backend_v1 *be; /* NULL until scene_start */
    void *buf;                /* the voxels; the scene frees them */
    ess_volume vol;
    ess_tf tf;
    void *ctx; /* on be, software filtering; NULL until scene_start */
    const ess_backend_v1 *rbe; /* scene_renderer's backend and context, */
    void *rctx;                /* when it is not be */
} scene;

/* buf (malloc'd) as a volume; the TF and the context come next, because a
 * random TF is fitted to the volume's value range. */
static inline void scene_wrap(scene *s, void *buf, const uint64_t dims[3], ess_voxel_type type)
{
    memset(s, 0, sizeof *s);
    s->buf = buf;
    wrap_volume(buf, dims, type, &s->vol);
}

/* A context on be with the volume and s->tf loaded. A plugin that did not
 * load fails the test here instead of crashing it. */
static inline void scene_start(scene *s, const ess_backend_v1 *be)
{
    assert_non_null(be);
    s->be = be;
    s->ctx = open_ctx(be, &s->vol, &s->tf, ESS_FILTER_SW);
}

/* buf (malloc'd) with the TF baked from pts, on be. */
static inline void scene_points(scene *s, const ess_backend_v1 *be, void *buf, const uint64_t dims[3],
                                ess_voxel_type type, const ess_tf_point *pts, uint32_t npts)
{
    scene_wrap(s, buf, dims, type);
    ess_error err;
    assert_int_equal(ess_tf_bake(pts, npts, &s->tf, &err), ESS_OK);
    scene_start(s, be);
}

/* A seeded pattern and a random TF with spikes over its value range, on be. */
static inline void scene_random(scene *s, const ess_backend_v1 *be, const uint64_t dims[3], ess_voxel_type type,
                                test_pattern pat, uint64_t seed, uint64_t tf_seed)
{
    scene_wrap(s, make_voxels(dims, type, pat, seed), dims, type);
    make_tf(s->vol.value_min, s->vol.value_max, tf_seed, 1, &s->tf);
    scene_start(s, be);
}

/* A context on rbe to render what the scene's context builds (a tree built
 * on OpenMP, rendered by CUDA): the scene's own where rbe is its backend, else
 * a second one, which scene_close destroys. */
static inline void *scene_renderer(scene *s, const ess_backend_v1 *rbe)
{
    if (rbe == s->be) return s->ctx;
    assert_null(s->rctx);
    s->rbe = rbe;
    s->rctx = open_ctx(rbe, &s->vol, &s->tf, ESS_FILTER_SW);
    return s->rctx;
}

static inline void scene_close(scene *s)
{
    if (s->rctx) s->rbe->destroy(s->rctx);
    if (s->ctx) s->be->destroy(s->ctx);
    ess_tf_free(&s->tf);
    ess_volume_close(&s->vol);
    free(s->buf);
}

/* ---- views ------------------------------------------------------------------- */

/* Frame `frame` of an orbit of `frames`, at elevation `elev` degrees, w x h. */
typedef struct check_view {
    uint32_t frame, frames, w, h;
    double elev;
} check_view;

/* Axis-parallel, 90 and 45 degrees, an odd angle, elevations +-89 (64x48),
 * then two 16x16 views that put rays on the integer planes of a 32^3 volume. */
static const check_view check_views[] = {
    {0, 4, 64, 48, 0.0},  {1, 4, 64, 48, 0.0},  {1, 8, 64, 48, 0.0}, {5, 17, 64, 48, 20.0},
    {0, 1, 64, 48, 89.0}, {3, 7, 64, 48, -89.0}, {0, 4, 16, 16, 0.0}, {2, 4, 16, 16, 0.0},
};
#define CHECK_VIEWS (sizeof check_views / sizeof check_views[0])

/* ---- rendering against naive ------------------------------------------------------ */

/* One view: the image (malloc'd, every pixel written) and its sample count. */
typedef struct shot {
    float *img;
    uint64_t samples;
} shot;

/* v rendered by the scene's context with acc (NULL: naive), left in use. */
static inline shot render_with(const scene *s, const ess_accel *acc, const check_view *v, float step)
{
    ess_error err;
    assert_int_equal(s->be->use_accel(s->ctx, acc, NULL, &err), ESS_OK);
    shot r;
    r.img = render_view(s->be, s->ctx, &s->vol, v->w, v->h, v->frame, v->frames, v->elev, step, &r.samples);
    return r;
}

/* A structure's image against the naive one of the same view and step. */
typedef struct naive_cmp {
    img_diff d;
    uint64_t naive, samples;
} naive_cmp;

/* v rendered naive, then with acc (left in use): the difference, both counts. */
static inline naive_cmp against_naive(const scene *s, const ess_accel *acc, const check_view *v, float step)
{
    const shot a = render_with(s, NULL, v, step);
    const shot b = render_with(s, acc, v, step);
    naive_cmp r = {diff_images(a.img, b.img, (size_t)v->w * v->h), a.samples, b.samples};
    free(a.img);
    free(b.img);
    return r;
}

/* expect_matches_naive (support.h: the project's rule) on the first n of
 * check_views, rendered by ctx on be, which may not be the scene's (a tree
 * built on OpenMP, rendered by CUDA); then back to naive, so that acc can be
 * freed. label names a failure, with " view <i>" after it. */
static inline void expect_views_match_naive(const ess_backend_v1 *be, void *ctx, const ess_volume *vol,
                                            const ess_accel *acc, size_t n, const char *label)
{
    for (size_t i = 0; i < n; i++) {
        const check_view *v = &check_views[i];
        char what[128];
        snprintf(what, sizeof what, "%s view %zu", label, i);
        expect_matches_naive(be, ctx, vol, acc, v->w, v->h, v->frame, v->frames, v->elev, what);
    }
    ess_error err;
    assert_int_equal(be->use_accel(ctx, NULL, NULL, &err), ESS_OK);
}

/* compare(be, name) on the backend `name`: OpenMP must load; CUDA skips the
 * test where it is unavailable (no device, or not built). */
static inline void on_backend(const char *name, void (*compare)(const ess_backend_v1 *be, const char *label))
{
    const ess_backend_v1 *be = load_backend(name);
    if (!be && strcmp(name, "omp") != 0) skip();
    assert_non_null(be);
    compare(be, name);
}

/* The two image tests of a structure, test_images_omp and test_images_cuda:
 * compare(rbe, label) of its test file, rendered by OpenMP and by CUDA. One
 * definition, so that every structure is rendered by both the same way. */
#define IMAGE_TESTS(compare)                   \
    static void test_images_omp(void **state)  \
    {                                          \
        (void)state;                           \
        on_backend("omp", compare);            \
    }                                          \
    static void test_images_cuda(void **state) \
    {                                          \
        (void)state;                           \
        on_backend("cuda", compare);           \
    }

#endif
