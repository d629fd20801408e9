/* Transfer functions: format dispatch, baking control points into the shared
 * RGBA table, and the small text helpers the parsers share. */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>

#include "essbench/tf.h"
#include "tf_internal.h"

/* Transfer functions are a few KB; anything this large is not one. */
#define TF_MAX_FILE_BYTES (64u << 20)

ess_status ess_tf_read_text(const char *path, char **text, size_t *len, ess_error *err)
{
    *text = NULL;
    if (len) *len = 0;
    FILE *f = fopen(path, "rb");
    if (!f) return ess_fail(err, ESS_E_INPUT, "cannot open '%s': %s", path, strerror(errno));
    size_t cap = 4096, n = 0;
    char *buf = malloc(cap);
    if (!buf) {
        fclose(f);
        return ess_fail(err, ESS_E_NOMEM, "out of memory reading '%s'", path);
    }
    for (;;) {
        if (cap - n < 2) {
            if (cap >= TF_MAX_FILE_BYTES) {
                free(buf);
                fclose(f);
                return ess_fail(err, ESS_E_INPUT, "%s: larger than %u bytes, not a transfer "
                                "function", path, TF_MAX_FILE_BYTES);
            }
            char *nb = realloc(buf, cap * 2);
            if (!nb) {
                free(buf);
                fclose(f);
                return ess_fail(err, ESS_E_NOMEM, "out of memory reading '%s'", path);
            }
            buf = nb;
            cap *= 2;
        }
        size_t got = fread(buf + n, 1, cap - n - 1, f);
        n += got;
        if (got == 0) break;
    }
    int bad = ferror(f);
    int e = errno;
    fclose(f);
    if (bad) {
        free(buf);
        return ess_fail(err, ESS_E_INPUT, "cannot read '%s': %s", path, strerror(e));
    }
    buf[n] = '\0';
    const char *nul = memchr(buf, '\0', n);
    if (nul) {
        size_t off = (size_t)(nul - buf);
        unsigned line = 1;
        for (size_t i = 0; i < off; i++) line += buf[i] == '\n';
        free(buf);
        return ess_fail(err, ESS_E_INPUT, "%s:%u: NUL byte at offset %zu, not a text file", path,
                        line, off);
    }
    *text = buf;
    if (len) *len = n;
    return ESS_OK;
}

char *ess_tf_next_line(char **cursor)
{
    char *s = *cursor;
    if (!s) return NULL;
    char *nl = strchr(s, '\n');
    if (nl) {
        *nl = '\0';
        *cursor = nl + 1;
    } else {
        if (!*s) { *cursor = NULL; return NULL; }
        *cursor = NULL;
    }
    size_t n = strlen(s);
    if (n > 0 && s[n - 1] == '\r') s[n - 1] = '\0';
    return s;
}

static int is_space(char c)
{
    return c == ' ' || c == '\t' || c == '\r' || c == '\v' || c == '\f';
}

int ess_tf_parse_row(const char *line, double *out, int max)
{
    const char *s = line;
    int n = 0;
    for (;;) {
        while (is_space(*s)) s++;
        if (!*s) return n;
        if (n >= max) return -1;
        char *end;
        errno = 0;
        double v = strtod(s, &end);
        /* The token must end at whitespace: "1.5x" is junk, not 1.5. */
        if (end == s || (*end && !is_space(*end))) return -1;
        if (errno == ERANGE && fabs(v) > 1.0) return -1;   /* overflow; underflow to 0 is fine */
        out[n++] = v;
        s = end;
    }
}

ess_status ess_tf_points_push(ess_tf_points_buf *b, double value, const double rgba[4],
                              const char *path, ess_error *err)
{
    if (b->n == b->cap) {
        uint32_t cap = b->cap ? b->cap * 2 : 64;
        if (cap > (1u << 28)) return ess_fail(err, ESS_E_INPUT, "%s: too many control points", path);
        ess_tf_point *np = realloc(b->p, (size_t)cap * sizeof *np);
        if (!np) return ess_fail(err, ESS_E_NOMEM, "%s: out of memory for control points", path);
        b->p = np;
        b->cap = cap;
    }
    ess_tf_point *q = &b->p[b->n++];
    q->value = value;
    for (int c = 0; c < 4; c++) q->rgba[c] = (float)rgba[c];
    return ESS_OK;
}

/* ---- baking ---- */

/* Index k of the segment [p[k], p[k+1]] holding x, for x inside the domain. */
static uint32_t segment_of(const ess_tf_point *p, uint32_t n, double x)
{
    uint32_t a = 0, b = n - 1;   /* invariant: p[a].value <= x < p[b].value */
    while (b - a > 1) {
        uint32_t m = a + (b - a) / 2;
        if (p[m].value <= x) a = m;
        else b = m;
    }
    return a;
}

/* The piecewise-linear TF channel c at x; the end values hold outside. */
static double eval_channel(const ess_tf_point *p, uint32_t n, double x, int c)
{
    if (!(x > p[0].value)) return p[0].rgba[c];
    if (x >= p[n - 1].value) return p[n - 1].rgba[c];
    uint32_t k = segment_of(p, n, x);
    double x0 = p[k].value, x1 = p[k + 1].value;
    double t = (x - x0) / (x1 - x0);
    double a = p[k].rgba[c], b = p[k + 1].rgba[c];
    return a + t * (b - a);
}

ess_status ess_tf_bake(const ess_tf_point *points, uint32_t n, ess_tf *tf, ess_error *err)
{
    memset(tf, 0, sizeof *tf);
    if (!points || n < 2)
        return ess_fail(err, ESS_E_INPUT, "transfer function has %u control point(s); need at "
                        "least 2", n);
    for (uint32_t i = 0; i < n; i++) {
        if (!isfinite(points[i].value))
            return ess_fail(err, ESS_E_INPUT, "control point %u: value is not finite", i);
        if (i > 0 && !(points[i].value > points[i - 1].value))
            return ess_fail(err, ESS_E_INPUT, "control point %u: value %.17g not greater than %.17g",
                            i, points[i].value, points[i - 1].value);
        for (int c = 0; c < 4; c++)
            if (!ess_tf_channel_ok(points[i].rgba[c]))
                return ess_fail(err, ESS_E_INPUT, "control point %u: channel %d = %g outside [0,1]",
                                i, c, (double)points[i].rgba[c]);
    }
    double lo = points[0].value, hi = points[n - 1].value;
    double span = hi - lo;
    if (!isfinite(span))
        return ess_fail(err, ESS_E_INPUT, "transfer function domain [%g, %g] too wide", lo, hi);

    /* Enough entries that the closest two control points are >= 2 steps apart. */
    double gap = INFINITY;
    for (uint32_t i = 0; i + 1 < n; i++) {
        double g = points[i + 1].value - points[i].value;
        if (g < gap) gap = g;
    }
    double need = ceil(2.0 * span / gap) + 1.0;
    uint32_t entries = ESS_TF_MIN_ENTRIES;
    if (!(need <= (double)ESS_TF_MAX_ENTRIES)) entries = ESS_TF_MAX_ENTRIES;   /* also NaN/Inf */
    else if (need > (double)entries) entries = (uint32_t)need;

    float *rgba = malloc((size_t)entries * 4u * sizeof *rgba);
    if (!rgba)
        return ess_fail(err, ESS_E_NOMEM, "out of memory for a %u-entry transfer function table",
                        entries);

    double h = span / (double)(entries - 1u);
    uint32_t j = 0;   /* first control point not left of the current window */
    for (uint32_t i = 0; i < entries; i++) {
        double x = i == entries - 1u ? hi : lo + (double)i * h;
        for (int c = 0; c < 3; c++) rgba[4u * i + c] = (float)eval_channel(points, n, x, c);

        /* Alpha: the TF at x, raised to any control point's alpha within
         * [x - h/2, x + h/2]. A narrow peak between two table positions
         * lands in some entry's window and survives; a zero stretch next
         * to a ramp stays exactly zero (taking the window's maximum instead
         * would make the last entry of every transparent stretch visible,
         * and the renderer could skip nothing there). */
        double wa = x - 0.5 * h, wb = x + 0.5 * h;
        double a = eval_channel(points, n, x, 3);
        while (j < n && points[j].value < wa) j++;
        for (uint32_t k = j; k < n && points[k].value <= wb; k++)
            if (points[k].rgba[3] > a) a = points[k].rgba[3];
        rgba[4u * i + 3] = (float)a;
    }

    tf->lo = lo;
    tf->hi = hi;
    tf->entries = entries;
    tf->rgba = rgba;
    tf->points = n;
    return ESS_OK;
}

void ess_tf_free(ess_tf *tf)
{
    if (!tf) return;
    free(tf->rgba);
    memset(tf, 0, sizeof *tf);
}

ess_status ess_tf_load(const char *path, double value_lo, double value_hi,
                       const double *range_override, ess_tf *tf, ess_error *err)
{
    memset(tf, 0, sizeof *tf);
    if (!path || !*path) return ess_fail(err, ESS_E_INPUT, "no transfer function file given");
    if (strlen(path) >= sizeof tf->path)
        return ess_fail(err, ESS_E_INPUT, "transfer function path too long: '%.64s...'", path);

    const char *base = strrchr(path, '/');
    base = base ? base + 1 : path;
    const char *ext = strrchr(base, '.');
    ess_tf_point *pts = NULL;
    uint32_t n = 0;
    ess_status st;
    if (ext && strcasecmp(ext, ".tf") == 0) {
        st = ess_tf_parse_native(path, &pts, &n, err);
    } else if (ext && strcasecmp(ext, ".1dt") == 0) {
        double lo = range_override ? range_override[0] : value_lo;
        double hi = range_override ? range_override[1] : value_hi;
        st = ess_tf_parse_1dt(path, lo, hi, &pts, &n, err);
    } else if (ext && strcasecmp(ext, ".json") == 0) {
        st = ess_tf_parse_paraview(path, &pts, &n, err);
    } else {
        return ess_fail(err, ESS_E_INPUT, "%s: unknown transfer function extension '%s' (want "
                        ".tf, .1dt or .json)", path, ext ? ext : "");
    }
    if (st != ESS_OK) return st;

    ess_error inner;
    st = ess_tf_bake(pts, n, tf, &inner);
    free(pts);
    if (st != ESS_OK) return ess_fail(err, st, "%s: %s", path, inner.msg);
    snprintf(tf->path, sizeof tf->path, "%s", path);
    return ESS_OK;
}
