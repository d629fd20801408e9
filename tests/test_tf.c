/* Transfer functions: the three parsers on good and malformed input, the
 * ParaView opacity curve, and the baked table against a brute-force
 * piecewise-linear reference. */
#include <errno.h>
#include <ftw.h>
#include <math.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <setjmp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>
#include <cmocka.h>

#include "scratch_dir.h"

#include "essbench/classify.h"
#include "essbench/tf.h"

static int setup(void **state) { return scratch_setup(state, "tf"); }

static const char *write_text(fixture *f, const char *name, const char *text)
{
    snprintf(f->path, sizeof f->path, "%s/%s", f->dir, name);
    FILE *fp = fopen(f->path, "wb");
    assert_non_null(fp);
    assert_int_equal(fwrite(text, 1, strlen(text), fp), strlen(text));
    assert_int_equal(fclose(fp), 0);
    return f->path;
}

static void assert_msg_has(const ess_error *err, const char *needle)
{
    if (!strstr(err->msg, needle)) print_error("message '%s' lacks '%s'\n", err->msg, needle);
    assert_non_null(strstr(err->msg, needle));
}

/* Independent reference: the piecewise-linear TF by linear scan, ends hold. */
static double pl_eval(const ess_tf_point *p, uint32_t n, double x, int c)
{
    if (x <= p[0].value) return p[0].rgba[c];
    for (uint32_t k = 0; k + 1 < n; k++) {
        if (x <= p[k + 1].value) {
            double t = (x - p[k].value) / (p[k + 1].value - p[k].value);
            return p[k].rgba[c] * (1.0 - t) + p[k + 1].rgba[c] * t;
        }
    }
    return p[n - 1].rgba[c];
}

/* The renderer's lookup rule (DESIGN/HELPERS): pos, i capped at entries-2, lerp. */
static float lookup(const ess_tf_lut *l, float v, int c)
{
    float pos = ess_tf_pos(l, v);
    uint32_t i = (uint32_t)pos;
    if (i > l->entries - 2u) i = l->entries - 2u;
    float fr = pos - (float)i;
    float a = l->rgba[4u * i + c], b = l->rgba[4u * (i + 1u) + c];
    return a + fr * (b - a);
}

typedef ess_status (*parse_fn)(const char *, ess_tf_point **, uint32_t *, ess_error *);

static void expect_fail(parse_fn fn, const char *path, const char *needle)
{
    ess_tf_point *p = (ess_tf_point *)0x1;
    uint32_t n = 99;
    ess_error err = { { 0 } };
    ess_status st = fn(path, &p, &n, &err);
    if (st == ESS_OK) print_error("accepted %s (expected '%s')\n", path, needle);
    assert_int_equal(st, ESS_E_INPUT);
    assert_null(p);
    assert_int_equal(n, 0);
    assert_msg_has(&err, needle);
}

/* ---- native ---- */

static void test_native_good(void **state)
{
    fixture *f = *state;
    const char *p = write_text(f, "a.tf",
                               "essbench-tf 1  \t\r\n"
                               "# value r g b a\n"
                               "\n"
                               "   \n"
                               "-10   0 0 0 0   # comment after a row\n"
                               "0.5 1 0.5 0.25 0.125\r\n"
                               "#0.7 1 1 1 1\n"
                               "\t1e3 1 1 1 1\n");
    ess_tf_point *pts;
    uint32_t n;
    ess_error err;
    assert_int_equal(ess_tf_parse_native(p, &pts, &n, &err), ESS_OK);
    assert_int_equal(n, 3);
    assert_true(pts[0].value == -10.0 && pts[1].value == 0.5 && pts[2].value == 1000.0);
    assert_true(pts[1].rgba[0] == 1.0f && pts[1].rgba[1] == 0.5f && pts[1].rgba[2] == 0.25f &&
                pts[1].rgba[3] == 0.125f);
    assert_true(pts[2].rgba[3] == 1.0f);
    free(pts);
}

static void test_native_bad(void **state)
{
    fixture *f = *state;
    static const struct { const char *text; const char *needle; } bad[] = {
        { "0 0 0 0 0\n1 1 1 1 1\n", ":1:" },                       /* no header */
        { "essbench-tf 2\n0 0 0 0 0\n1 1 1 1 1\n", ":1:" },
        { " essbench-tf 1\n0 0 0 0 0\n1 1 1 1 1\n", ":1:" },
        { "essbench-tf 10\n0 0 0 0 0\n1 1 1 1 1\n", ":1:" },
        { "# essbench-tf 1\nessbench-tf 1\n0 0 0 0 0\n1 1 1 1 1\n", ":1:" },
        { "", ":1:" },
        { "essbench-tf 1\n0 0 0 0 0\n0 1 1 1 1\n", ":3:" },         /* equal values */
        { "essbench-tf 1\n5 0 0 0 0\n\n4 1 1 1 1\n", ":4:" },      /* decreasing */
        { "essbench-tf 1\n0 1.5 0 0 0\n1 1 1 1 1\n", ":2:" },      /* out of range */
        { "essbench-tf 1\n0 0 0 0 -0.01\n1 1 1 1 1\n", "alpha" },
        { "essbench-tf 1\n0 0 0 0 0\n1 1 nan 1 1\n", ":3:" },      /* NaN channel */
        { "essbench-tf 1\nnan 0 0 0 0\n1 1 1 1 1\n", ":2:" },      /* NaN value */
        { "essbench-tf 1\n0 0 0 0 0\ninf 1 1 1 1\n", ":3:" },
        { "essbench-tf 1\n0 0 0 0 0\n", "need at least 2" },        /* one point */
        { "essbench-tf 1\n# nothing\n", "need at least 2" },
        { "essbench-tf 1\n0 0 0 0 0 x\n1 1 1 1 1\n", ":2:" },      /* junk */
        { "essbench-tf 1\n0 0 0 0\n1 1 1 1 1\n", ":2:" },          /* 4 columns */
        { "essbench-tf 1\n0 0 0 0 0 0\n1 1 1 1 1\n", ":2:" },      /* 6 columns */
        { "essbench-tf 1\n0 0 0 0 0x\n1 1 1 1 1\n", ":2:" },
        { "essbench-tf 1\n0 0 0 0 0\nhello\n", ":3:" },
        { "essbench-tf 1\n0,0,0,0,0\n1 1 1 1 1\n", ":2:" },
    };
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        const char *p = write_text(f, "bad.tf", bad[i].text);
        expect_fail(ess_tf_parse_native, p, bad[i].needle);
    }
    char missing[4096];
    snprintf(missing, sizeof missing, "%s/none.tf", f->dir);
    expect_fail(ess_tf_parse_native, missing, strerror(ENOENT));
}

/* ---- 1dt ---- */

static ess_status parse_1dt_0_1(const char *path, ess_tf_point **p, uint32_t *n, ess_error *e)
{
    return ess_tf_parse_1dt(path, 0.0, 1.0, p, n, e);
}

static void test_1dt(void **state)
{
    fixture *f = *state;
    const char *p = write_text(f, "a.1dt", "3\n0 0 0 0\n0.5 0.25 1 0.5\n\n1 1 1 1\n");
    ess_tf_point *pts;
    uint32_t n;
    ess_error err;
    assert_int_equal(ess_tf_parse_1dt(p, 10.0, 20.0, &pts, &n, &err), ESS_OK);
    assert_int_equal(n, 3);
    assert_true(pts[0].value == 10.0 && pts[1].value == 15.0 && pts[2].value == 20.0);
    assert_true(pts[1].rgba[1] == 0.25f && pts[1].rgba[3] == 0.5f);
    free(pts);
    /* A constant volume: the domain widens to [lo, lo+1]. */
    assert_int_equal(ess_tf_parse_1dt(p, 5.0, 5.0, &pts, &n, &err), ESS_OK);
    assert_true(pts[0].value == 5.0 && pts[1].value == 5.5 && pts[2].value == 6.0);
    free(pts);
    assert_int_equal(ess_tf_parse_1dt(p, 7.0, 3.0, &pts, &n, &err), ESS_OK);
    assert_true(pts[0].value == 7.0 && pts[2].value == 8.0);
    free(pts);

    /* Through ess_tf_load: the volume range, then --tf-range over it. */
    ess_tf tf;
    assert_int_equal(ess_tf_load(p, -4.0, 4.0, NULL, &tf, &err), ESS_OK);
    assert_true(tf.lo == -4.0 && tf.hi == 4.0);
    assert_int_equal(tf.points, 3);
    ess_tf_lut l = ess_tf_lut_of(&tf);
    assert_true(fabsf(lookup(&l, 0.0f, 3) - 0.5f) < 1e-3f);   /* + max filter */
    ess_tf_free(&tf);
    double range[2] = { 100.0, 300.0 };
    assert_int_equal(ess_tf_load(p, -4.0, 4.0, range, &tf, &err), ESS_OK);
    assert_true(tf.lo == 100.0 && tf.hi == 300.0);
    l = ess_tf_lut_of(&tf);
    assert_true(fabsf(lookup(&l, 200.0f, 3) - 0.5f) < 1e-3f);
    assert_true(fabsf(lookup(&l, 150.0f, 1) - 0.125f) < 1e-4f);
    ess_tf_free(&tf);
    assert_null(tf.rgba);

    static const struct { const char *text; const char *needle; } bad[] = {
        { "3\n0 0 0 0\n1 1 1 1\n", "2 rows" },                    /* too few rows */
        { "2\n0 0 0 0\n1 1 1 1\n0 0 0 0\n", ":4:" },             /* too many */
        { "1\n0 0 0 0\n", ":1:" },                                 /* one entry */
        { "0\n", ":1:" },
        { "two\n0 0 0 0\n1 1 1 1\n", ":1:" },
        { "-2\n0 0 0 0\n1 1 1 1\n", ":1:" },
        { "2.5\n0 0 0 0\n1 1 1 1\n", ":1:" },
        { "2\n0 0 0\n1 1 1 1\n", ":2:" },
        { "2\n0 0 0 0 0\n1 1 1 1\n", ":2:" },
        { "2\n0 0 0 0\n1 2 1 1\n", ":3:" },
        { "2\n0 0 0 0\n1 1 1 nan\n", ":3:" },
        { "2\n0 0 0 0\n1 1 1 1 junk\n", ":3:" },
        { "", "count" },
        { "99999999999\n", ":1:" },
    };
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        const char *q = write_text(f, "bad.1dt", bad[i].text);
        expect_fail(parse_1dt_0_1, q, bad[i].needle);
    }
    p = write_text(f, "ok.1dt", "2\n0 0 0 0\n1 1 1 1\n");
    assert_int_equal(ess_tf_parse_1dt(p, NAN, 1.0, &pts, &n, &err), ESS_E_INPUT);
}

/* ---- ParaView ---- */

static void parse_pv(fixture *f, const char *json, ess_tf_point **pts, uint32_t *n)
{
    ess_error err;
    const char *p = write_text(f, "p.json", json);
    ess_status st = ess_tf_parse_paraview(p, pts, n, &err);
    if (st != ESS_OK) print_error("%s\n", err.msg);
    assert_int_equal(st, ESS_OK);
    for (uint32_t i = 1; i < *n; i++) assert_true((*pts)[i].value > (*pts)[i - 1].value);
}

static void test_paraview_linear(void **state)
{
    fixture *f = *state;
    ess_tf_point *pts;
    uint32_t n;
    /* Midpoint 0.5, sharpness 0: exactly linear. */
    parse_pv(f, "[ { \"Name\": \"lin\", \"ColorSpace\": \"RGB\",\n"
                "    \"RGBPoints\": [0, 0, 0, 0,  10, 1, 0.5, 0.25],\n"
                "    \"Points\": [0, 0, 0.5, 0,  10, 1, 0.5, 0] } ]\n", &pts, &n);
    assert_true(pts[0].value == 0.0 && pts[n - 1].value == 10.0);
    for (double x = 0.0; x <= 10.0; x += 0.37) {
        assert_true(fabs(pl_eval(pts, n, x, 3) - x / 10.0) < 1e-6);
        assert_true(fabs(pl_eval(pts, n, x, 1) - 0.05 * x) < 1e-6);
    }
    free(pts);

    /* Midpoint 0.25, sharpness 0: halfway at 2.5, and linear on each side. */
    parse_pv(f, "{\"RGBPoints\":[0,1,1,1,10,1,1,1],\"Points\":[0,0,0.25,0,10,1,0.5,0]}", &pts, &n);
    assert_true(fabs(pl_eval(pts, n, 2.5, 3) - 0.5) < 1e-6);
    assert_true(fabs(pl_eval(pts, n, 1.25, 3) - 0.25) < 1e-6);
    assert_true(fabs(pl_eval(pts, n, 6.25, 3) - 0.75) < 1e-6);
    assert_true(fabs(pl_eval(pts, n, 10.0, 3) - 1.0) < 1e-6);
    free(pts);
}

static void test_paraview_sharpness(void **state)
{
    fixture *f = *state;
    ess_tf_point *pts;
    uint32_t n;
    /* Sharpness 1: a step at the midpoint. */
    parse_pv(f, "{\"RGBPoints\":[0,1,1,1,10,1,1,1],\"Points\":[0,0,0.5,1,10,1,0.5,0]}", &pts, &n);
    assert_true(pl_eval(pts, n, 1.0, 3) == 0.0);
    assert_true(pl_eval(pts, n, 4.0, 3) == 0.0);
    assert_true(pl_eval(pts, n, 5.0, 3) == 1.0);
    assert_true(pl_eval(pts, n, 6.0, 3) == 1.0);
    assert_true(pl_eval(pts, n, 4.9, 3) > 0.5);   /* the ramp is narrower than 0.3 */
    free(pts);

    /* Sharpness 0.5, midpoint 0.5, 0 -> 1 over [0,10]: ParaView's curve at
     * s = 0.25 is 0.0039973259 (hand-evaluated), and symmetric at 0.75. */
    parse_pv(f, "{\"RGBPoints\":[0,1,1,1,10,1,1,1],\"Points\":[0,0,0.5,0.5,10,1,0.5,0]}", &pts, &n);
    assert_true(fabs(pl_eval(pts, n, 2.5, 3) - 0.0039973259) < 1e-6);
    assert_true(fabs(pl_eval(pts, n, 7.5, 3) - (1.0 - 0.0039973259)) < 1e-6);
    assert_true(fabs(pl_eval(pts, n, 5.0, 3) - 0.5) < 1e-6);
    assert_true(n >= 30);   /* the curve was sampled */
    /* Monotone between monotone ends. */
    for (uint32_t i = 1; i < n; i++) assert_true(pts[i].rgba[3] >= pts[i - 1].rgba[3]);
    free(pts);

    /* Decreasing, sharpness 0.3 over [0,8] then a second interval: 0.8083756931
     * at s = 0.375 (hand-evaluated). */
    parse_pv(f, "{\"RGBPoints\":[0,1,1,1,8,1,1,1],"
                "\"Points\":[0,0.9,0.5,0.3, 8,0.2,0.5,0, 16,0.4,0.5,0]}", &pts, &n);
    assert_true(fabs(pl_eval(pts, n, 3.0, 3) - 0.8083756931) < 1e-6);
    assert_true(fabs(pl_eval(pts, n, 12.0, 3) - 0.3) < 1e-6);
    assert_true(pts[n - 1].value == 16.0);
    free(pts);
}

static void test_paraview_union_and_select(void **state)
{
    fixture *f = *state;
    ess_tf_point *pts;
    uint32_t n;
    /* The first entry lacks RGBPoints and is skipped; colours come at the
     * opacity x too, and opacity at the colour x too. */
    parse_pv(f, "[{\"Name\":\"no colours\",\"Points\":[0,1,0.5,0,1,1,0.5,0]},\n"
                " {\"Name\":\"x\",\"Creator\":null,\"Flag\":true,\"Other\":false,"
                "  \"Esc\":\"a\\\"b\\\\\\u00e9\\ud83d\\ude00\",\n"
                "  \"RGBPoints\":[0,1,0,0, 1,0,0,1],\n"
                "  \"Points\":[-1,0,0.5,0, 0.5,1,0.5,0, 2,0,0.5,0]}]", &pts, &n);
    assert_int_equal(n, 5);   /* -1, 0, 0.5, 1, 2 */
    assert_true(pts[0].value == -1.0 && pts[2].value == 0.5 && pts[4].value == 2.0);
    assert_true(pts[2].rgba[0] == 0.5f && pts[2].rgba[1] == 0.0f && pts[2].rgba[2] == 0.5f);
    assert_true(pts[2].rgba[3] == 1.0f);
    assert_true(pts[0].rgba[0] == 1.0f && pts[4].rgba[2] == 1.0f);   /* colour ends hold */
    assert_true(fabs(pts[1].rgba[3] - 2.0 / 3.0) < 1e-6);             /* opacity at x = 0 */
    assert_true(fabs(pts[3].rgba[3] - 2.0 / 3.0) < 1e-6);             /* opacity at x = 1 */
    free(pts);
}

static void test_paraview_errors(void **state)
{
    fixture *f = *state;
    static const struct { const char *text; const char *needle; } bad[] = {
        { "[{\"RGBPoints\":[0,0,0,0,1,1,1,1]}]", "Points" },
        { "[{\"Points\":[0,0,0.5,0,1,1,0.5,0]}]", "RGBPoints" },
        { "[]", "RGBPoints" },
        { "[{\"RGBPoints\":[0,0,0,0,1,1,1,1],\"Points\":[0,0,0.5,0,1,1,0.5,0],}]",
          "trailing comma" },
        { "[{\"RGBPoints\":[0,0,0,0,1,1,1,1,],\"Points\":[0,0,0.5,0,1,1,0.5,0]}]",
          "trailing comma" },
        { "[\n{\n\"RGBPoints\" [0,0,0,0,1,1,1,1]}]", ":3:" },            /* missing colon */
        { "[{\"RGBPoints:[0,0,0,0,1,1,1,1]}]", "unterminated" },
        { "[{\"RGBPoints\":[0,0,0,0,1,1,1,NaN],\"Points\":[0,0,0.5,0,1,1,0.5,0]}]", "byte" },
        { "[{\"RGBPoints\":[0,0,0,0,1,1,1,1],\"Points\":[0,0,0.5,0,1,1,0.5,0]}] x", "trailing" },
        { "", "end of input" },
        { "[{\"RGBPoints\":[0,0,0,0,1,1,1,01],\"Points\":[0,0,0.5,0,1,1,0.5,0]}]", "malformed" },
        { "[{\"RGBPoints\":[0,0,0,0,1,1,1,.5],\"Points\":[0,0,0.5,0,1,1,0.5,0]}]", "malformed" },
        { "[{\"RGBPoints\":[0,0,0,0,1,1,1,1.],\"Points\":[0,0,0.5,0,1,1,0.5,0]}]", "malformed" },
        { "[{\"RGBPoints\":[0,0,0,0,1,1,1,+1],\"Points\":[0,0,0.5,0,1,1,0.5,0]}]", "malformed" },
        { "[{\"a\":\"\\x\"}]", "escape" },
        { "[{\"a\":\"\\ud800\"}]", "surrogate" },
        { "[{'a':1}]", "malformed" },
        { "[{\"RGBPoints\":[0,0,0,0,1,1,1,1],\"Points\":[0,0,0.5,0,1,1,0.5]}]", "multiple of 4" },
        { "[{\"RGBPoints\":[0,0,0],\"Points\":[0,0,0.5,0,1,1,0.5,0]}]", "multiple of 4" },
        { "[{\"RGBPoints\":[0,0,0,0,1,1,1,1],\"Points\":[]}]", "multiple of 4" },
        { "[{\"RGBPoints\":[0,0,0,0,1,1,1,1],\n\"Points\":[0,0,0.5,0,1,1.5,0.5,0]}]", ":2:" },
        { "[{\"RGBPoints\":[0,0,0,0,1,1,1,1],\"Points\":[0,0,1.5,0,1,1,0.5,0]}]", "outside" },
        { "[{\"RGBPoints\":[0,0,0,0,1,1,1,1],\"Points\":[0,0,0.5,-1,1,1,0.5,0]}]", "outside" },
        { "[{\"RGBPoints\":[0,0,0,0,0,1,1,1],\"Points\":[0,0,0.5,0,1,1,0.5,0]}]", "increase" },
        { "[{\"RGBPoints\":[0,0,0,0,1,1,1,1],\"Points\":[1,0,0.5,0,0,1,0.5,0]}]", "increase" },
        { "[{\"RGBPoints\":[0,0,0,0,1,1,2,1],\"Points\":[0,0,0.5,0,1,1,0.5,0]}]", "outside" },
        { "[{\"RGBPoints\":[0,0,0,0,1,1,\"1\",1],\"Points\":[0,0,0.5,0,1,1,0.5,0]}]",
          "not a number" },
        { "[{\"RGBPoints\":{},\"Points\":[0,0,0.5,0,1,1,0.5,0]}]", "not an array" },
        { "[{\"RGBPoints\":[5,0,0,0],\"Points\":[5,0,0.5,0]}]", "need at least 2" },
        { "[{\"RGBPoints\":[0,0,0,0,1,1,1,1],\"Points\":[0,0,0.5,0,1,1,0.5,0]}", "expected" },
        { "[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[",
          "nesting" },
        { "[tru]", "malformed" },
        { "[1e999]", "out of range" },
    };
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        const char *p = write_text(f, "bad.json", bad[i].text);
        expect_fail(ess_tf_parse_paraview, p, bad[i].needle);
    }
}

/* ---- baking ---- */

static void set_pt(ess_tf_point *p, double v, float r, float g, float b, float a)
{
    p->value = v;
    p->rgba[0] = r;
    p->rgba[1] = g;
    p->rgba[2] = b;
    p->rgba[3] = a;
}

/* Exact max of the piecewise-linear alpha on [a, b], by a linear scan. */
/* The baking rule for alpha: the TF at x raised to any knot in [a, b]. */
static double pl_knot_alpha(const ess_tf_point *p, uint32_t n, double x, double a, double b)
{
    double m = pl_eval(p, n, x, 3);
    for (uint32_t k = 0; k < n; k++)
        if (p[k].value >= a && p[k].value <= b) m = fmax(m, p[k].rgba[3]);
    return m;
}

static void test_bake_entry_count(void **state)
{
    (void)state;
    ess_tf_point p[4];
    ess_tf tf;
    ess_error err;
    /* Wide gaps: the minimum. */
    set_pt(&p[0], 0, 0, 0, 0, 0);
    set_pt(&p[1], 40, 1, 0, 0, 1);
    set_pt(&p[2], 100, 0, 1, 0, 0);
    assert_int_equal(ess_tf_bake(p, 3, &tf, &err), ESS_OK);
    assert_int_equal(tf.entries, ESS_TF_MIN_ENTRIES);
    assert_int_equal(tf.points, 3);
    assert_true(tf.lo == 0.0 && tf.hi == 100.0);
    assert_string_equal(tf.path, "");
    ess_tf_free(&tf);
    /* A gap of 1/64 over 128: 2*128*64 steps, so 16385 entries. */
    set_pt(&p[0], 0, 0, 0, 0, 0);
    set_pt(&p[1], 64, 0, 0, 0, 1);
    set_pt(&p[2], 64 + 1.0 / 64, 0, 0, 0, 0);
    set_pt(&p[3], 128, 0, 0, 0, 0);
    assert_int_equal(ess_tf_bake(p, 4, &tf, &err), ESS_OK);
    assert_int_equal(tf.entries, 16385);
    double h = (tf.hi - tf.lo) / (tf.entries - 1);
    assert_true(1.0 / 64 >= 2.0 * h);
    ess_tf_free(&tf);
    /* Capped. */
    set_pt(&p[2], 64 + 1e-9, 0, 0, 0, 0);
    assert_int_equal(ess_tf_bake(p, 4, &tf, &err), ESS_OK);
    assert_int_equal(tf.entries, ESS_TF_MAX_ENTRIES);
    ess_tf_free(&tf);

    /* The rule on random point sets: >= 2 steps per gap, and minimal. */
    uint64_t seed = 99;
    for (int rep = 0; rep < 50; rep++) {
        ess_tf_point q[12];
        uint32_t n = 2 + (uint32_t)(rep % 11);
        double v = -50.0;
        double gmin = INFINITY;
        for (uint32_t i = 0; i < n; i++) {
            seed = seed * 6364136223846793005ull + 1442695040888963407ull;
            double g = 1e-3 + (double)(seed >> 40) / (double)(1u << 24) * (rep % 3 ? 30.0 : 0.05);
            if (i) { v += g; gmin = fmin(gmin, g); }
            set_pt(&q[i], v, 0.5f, 0.5f, 0.5f, (float)((seed >> 20) & 1));
        }
        assert_int_equal(ess_tf_bake(q, n, &tf, &err), ESS_OK);
        double span = q[n - 1].value - q[0].value;
        h = span / (tf.entries - 1);
        assert_true(tf.entries >= ESS_TF_MIN_ENTRIES && tf.entries <= ESS_TF_MAX_ENTRIES);
        if (tf.entries < ESS_TF_MAX_ENTRIES) assert_true(gmin >= 2.0 * h * (1 - 1e-12));
        if (tf.entries > ESS_TF_MIN_ENTRIES)
            assert_true(gmin < 2.0 * span / (tf.entries - 2));   /* one fewer would not do */
        ess_tf_free(&tf);
    }
}

static void test_bake_narrow_peak(void **state)
{
    (void)state;
    ess_tf_point p[5];
    ess_tf tf;
    ess_error err;
    /* A peak strictly between the integer values 100 and 101. */
    set_pt(&p[0], 0, 0, 0, 0, 0);
    set_pt(&p[1], 100.45, 0, 0, 0, 0);
    set_pt(&p[2], 100.5, 1, 1, 1, 0.8f);
    set_pt(&p[3], 100.55, 0, 0, 0, 0);
    set_pt(&p[4], 255, 0, 0, 0, 0);
    assert_int_equal(ess_tf_bake(p, 5, &tf, &err), ESS_OK);
    ess_tf_lut l = ess_tf_lut_of(&tf);
    assert_true(lookup(&l, 100.5f, 3) > 0.0f);
    assert_true(ess_tf_range_visible(&l, NULL, 100.0f, 101.0f));
    assert_false(ess_tf_range_visible(&l, NULL, 0.0f, 100.0f));
    assert_false(ess_tf_range_visible(&l, NULL, 101.0f, 255.0f));
    assert_true(lookup(&l, 100.0f, 3) == 0.0f && lookup(&l, 101.0f, 3) == 0.0f);
    ess_tf_free(&tf);

    /* Narrower than a table step even at the cap: the max filter keeps it. */
    set_pt(&p[0], 0, 0, 0, 0, 0);
    set_pt(&p[1], 500, 0, 0, 0, 0);
    set_pt(&p[2], 500 + 1e-7, 0, 0, 0, 1);
    set_pt(&p[3], 500 + 2e-7, 0, 0, 0, 0);
    set_pt(&p[4], 1000, 0, 0, 0, 0);
    assert_int_equal(ess_tf_bake(p, 5, &tf, &err), ESS_OK);
    assert_int_equal(tf.entries, ESS_TF_MAX_ENTRIES);
    double h = (tf.hi - tf.lo) / (tf.entries - 1);
    uint32_t near = (uint32_t)floor((500 + 1e-7 - tf.lo) / h + 0.5);
    assert_true(tf.rgba[4u * near + 3] == 1.0f);
    uint32_t visible = 0;
    for (uint32_t i = 0; i < tf.entries; i++) visible += tf.rgba[4u * i + 3] > 0.0f;
    assert_true(visible >= 1 && visible <= 2);
    l = ess_tf_lut_of(&tf);
    assert_true(ess_tf_range_visible(&l, NULL, 499.0f, 501.0f));
    assert_false(ess_tf_range_visible(&l, NULL, 0.0f, 499.0f));
    ess_tf_free(&tf);
}

static void test_bake_end_values_hold(void **state)
{
    (void)state;
    ess_tf_point p[3];
    ess_tf tf;
    ess_error err;
    set_pt(&p[0], 10, 0.1f, 0.2f, 0.3f, 0.4f);
    set_pt(&p[1], 20, 0.5f, 0.5f, 0.5f, 0.4f);
    set_pt(&p[2], 30, 0.9f, 0.8f, 0.7f, 0.6f);
    assert_int_equal(ess_tf_bake(p, 3, &tf, &err), ESS_OK);
    ess_tf_lut l = ess_tf_lut_of(&tf);
    float below[] = { -1e6f, 0.0f, 9.99f, 10.0f }, above[] = { 30.0f, 30.01f, 1e9f };
    for (int c = 0; c < 4; c++) {
        for (size_t k = 0; k < 4; k++)
            assert_true(fabsf(lookup(&l, below[k], c) - p[0].rgba[c]) < 1e-6f);
        for (size_t k = 0; k < 3; k++)
            assert_true(fabsf(lookup(&l, above[k], c) - p[2].rgba[c]) < 1e-6f);
    }
    assert_true(lookup(&l, NAN, 0) == tf.rgba[0]);
    ess_tf_free(&tf);
}

static void test_bake_brute_force(void **state)
{
    (void)state;
    uint64_t seed = 7;
    for (int rep = 0; rep < 20; rep++) {
        ess_tf_point p[24];
        uint32_t n = 2 + (uint32_t)(rep % 23);
        double v = (double)rep * 13.0 - 100.0;
        for (uint32_t i = 0; i < n; i++) {
            float ch[4];
            for (int c = 0; c < 4; c++) {
                seed = seed * 6364136223846793005ull + 1442695040888963407ull;
                ch[c] = (float)(seed >> 40) / (float)(1u << 24);
                if (c == 3 && (seed >> 12) % 3 == 0) ch[c] = 0.0f;   /* zero runs */
            }
            seed = seed * 6364136223846793005ull + 1442695040888963407ull;
            v += 0.01 + (double)(seed >> 40) / (double)(1u << 24) * (rep % 2 ? 50.0 : 0.5);
            set_pt(&p[i], v, ch[0], ch[1], ch[2], ch[3]);
        }
        ess_tf tf;
        ess_error err;
        assert_int_equal(ess_tf_bake(p, n, &tf, &err), ESS_OK);
        assert_true(tf.lo == p[0].value && tf.hi == p[n - 1].value);
        double h = (tf.hi - tf.lo) / (tf.entries - 1);
        for (uint32_t i = 0; i < tf.entries; i += 1 + (rep % 7)) {
            double x = tf.lo + i * h;
            for (int c = 0; c < 3; c++)
                assert_true(fabs(tf.rgba[4u * i + c] - pl_eval(p, n, x, c)) < 1e-5);
            double want = pl_knot_alpha(p, n, x, x - 0.5 * h, x + 0.5 * h);
            assert_true(fabs(tf.rgba[4u * i + 3] - want) < 1e-5);
            /* Never below the TF itself, and exactly zero where the TF and
             * every knot within half a step are zero. */
            assert_true(tf.rgba[4u * i + 3] + 1e-6 >= pl_eval(p, n, x, 3));
            if (want == 0.0) assert_true(tf.rgba[4u * i + 3] == 0.0f);
        }
        ess_tf_free(&tf);
    }
}

static void test_bake_errors(void **state)
{
    (void)state;
    ess_tf_point p[3];
    ess_tf tf;
    ess_error err;
    set_pt(&p[0], 0, 0, 0, 0, 0);
    set_pt(&p[1], 1, 1, 1, 1, 1);
    set_pt(&p[2], 1, 1, 1, 1, 1);
    assert_int_equal(ess_tf_bake(p, 1, &tf, &err), ESS_E_INPUT);
    assert_msg_has(&err, "need at least 2");
    assert_int_equal(ess_tf_bake(p, 0, &tf, &err), ESS_E_INPUT);
    assert_int_equal(ess_tf_bake(p, 3, &tf, &err), ESS_E_INPUT);   /* non-increasing */
    assert_null(tf.rgba);
    p[2].value = 2;
    p[2].rgba[1] = NAN;
    assert_int_equal(ess_tf_bake(p, 3, &tf, &err), ESS_E_INPUT);
    p[2].rgba[1] = 1.0f;
    p[2].value = INFINITY;
    assert_int_equal(ess_tf_bake(p, 3, &tf, &err), ESS_E_INPUT);
    p[2].value = 2;
    assert_int_equal(ess_tf_bake(p, 3, &tf, &err), ESS_OK);
    ess_tf_free(&tf);
}

static void test_lut_of(void **state)
{
    (void)state;
    ess_tf_point p[3];
    ess_tf tf;
    ess_error err;
    set_pt(&p[0], -3.25, 0, 0, 0, 0);
    set_pt(&p[1], 17, 1, 0, 0, 1);
    set_pt(&p[2], 1000.5, 0, 1, 0, 0);
    assert_int_equal(ess_tf_bake(p, 3, &tf, &err), ESS_OK);
    ess_tf_lut l = ess_tf_lut_of(&tf);
    assert_ptr_equal(l.rgba, tf.rgba);
    assert_int_equal(l.entries, tf.entries);
    assert_true(l.lo == (float)tf.lo);
    assert_true(l.inv_step == (float)((tf.entries - 1) / (tf.hi - tf.lo)));
    assert_true(ess_tf_pos(&l, (float)tf.lo) == 0.0f);
    assert_true(fabsf(ess_tf_pos(&l, (float)tf.hi) - (float)(tf.entries - 1)) < 1e-2f);
    assert_true(ess_tf_pos(&l, -1e9f) == 0.0f);
    assert_true(ess_tf_pos(&l, 1e9f) == (float)(tf.entries - 1));
    double h = (tf.hi - tf.lo) / (tf.entries - 1);
    for (uint32_t i = 0; i < tf.entries; i += 97) {
        float pos = ess_tf_pos(&l, (float)(tf.lo + i * h));
        assert_true(fabsf(pos - (float)i) < 1e-2f);
        /* A lookup at an entry's value reproduces that entry. */
        for (int c = 0; c < 4; c++) {
            float e = tf.rgba[4u * i + c];
            assert_true(fabsf(lookup(&l, (float)(tf.lo + i * h), c) - e) < 1e-3f);
        }
    }
    ess_tf_free(&tf);
}

static void test_load_dispatch(void **state)
{
    fixture *f = *state;
    ess_tf tf;
    ess_error err;
    const char *p = write_text(f, "a.tf", "essbench-tf 1\n0 0 0 0 0\n10 1 1 1 1\n20 0 0 0 0\n");
    assert_int_equal(ess_tf_load(p, 0, 0, NULL, &tf, &err), ESS_OK);
    assert_string_equal(tf.path, p);
    assert_int_equal(tf.points, 3);
    assert_true(tf.lo == 0.0 && tf.hi == 20.0);
    assert_int_equal(tf.entries, ESS_TF_MIN_ENTRIES);
    ess_tf_free(&tf);
    p = write_text(f, "b.JSON", "{\"RGBPoints\":[0,0,0,0,1,1,1,1],\"Points\":[0,0,0.5,0,1,1,0.5,0]}");
    assert_int_equal(ess_tf_load(p, 0, 0, NULL, &tf, &err), ESS_OK);
    assert_true(tf.hi == 1.0);
    ess_tf_free(&tf);
    p = write_text(f, "c.txt", "essbench-tf 1\n0 0 0 0 0\n10 1 1 1 1\n");
    assert_int_equal(ess_tf_load(p, 0, 1, NULL, &tf, &err), ESS_E_INPUT);
    assert_msg_has(&err, "'.txt'");
    assert_msg_has(&err, "c.txt");
    p = write_text(f, "noext", "essbench-tf 1\n0 0 0 0 0\n10 1 1 1 1\n");
    assert_int_equal(ess_tf_load(p, 0, 1, NULL, &tf, &err), ESS_E_INPUT);
    assert_msg_has(&err, "extension");
    p = write_text(f, "d.tf", "essbench-tf 1\n0 0 0 0 0\n10 1 1 7 1\n");
    assert_int_equal(ess_tf_load(p, 0, 1, NULL, &tf, &err), ESS_E_INPUT);
    assert_msg_has(&err, "d.tf:3:");
    assert_null(tf.rgba);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test_setup_teardown(test_native_good, setup, teardown),
        cmocka_unit_test_setup_teardown(test_native_bad, setup, teardown),
        cmocka_unit_test_setup_teardown(test_1dt, setup, teardown),
        cmocka_unit_test_setup_teardown(test_paraview_linear, setup, teardown),
        cmocka_unit_test_setup_teardown(test_paraview_sharpness, setup, teardown),
        cmocka_unit_test_setup_teardown(test_paraview_union_and_select, setup, teardown),
        cmocka_unit_test_setup_teardown(test_paraview_errors, setup, teardown),
        cmocka_unit_test(test_bake_entry_count),
        cmocka_unit_test(test_bake_narrow_peak),
        cmocka_unit_test(test_bake_end_values_hold),
        cmocka_unit_test(test_bake_brute_force),
        cmocka_unit_test(test_bake_errors),
        cmocka_unit_test(test_lut_of),
        cmocka_unit_test_setup_teardown(test_load_dispatch, setup, teardown),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
