/* ParaView colour-map presets (JSON). The first preset with "RGBPoints" is
 * used: "RGBPoints" = x,r,g,b,... interpolated linearly in RGB, "Points" =
 * x,opacity,midpoint,sharpness,... evaluated with ParaView's piecewise
 * curve and sampled densely, so that the result stays piecewise-linear
 * control points like every other format.
 *
 * The JSON reader is deliberately small and strict: RFC 8259 values only
 * (no comments, no trailing commas, no NaN literals). */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "essbench/tf.h"
#include "tf_internal.h"

/* ---------------- JSON ---------------- */

typedef enum jtype { J_NULL, J_BOOL, J_NUM, J_STR, J_ARR, J_OBJ } jtype;

typedef struct jval {
    jtype type;
    unsigned line;        /* where the value starts, for error messages */
    double num;           /* J_NUM, J_BOOL */
    char *str;            /* J_STR (decoded, NUL-terminated) */
    struct jval *items;   /* J_ARR elements, J_OBJ values */
    char **keys;          /* J_OBJ keys */
    size_t n;
} jval;

typedef struct jparser {
    const char *s;
    size_t len, pos;
    unsigned line;
    int depth;
    const char *path;
    ess_error *err;
    ess_status st;
} jparser;

#define JSON_MAX_DEPTH 64

static void jfree(jval *v)
{
    if (v->type == J_STR) free(v->str);
    if (v->type == J_ARR || v->type == J_OBJ) {
        for (size_t i = 0; i < v->n; i++) {
            jfree(&v->items[i]);
            if (v->keys) free(v->keys[i]);
        }
        free(v->items);
        free(v->keys);
    }
    memset(v, 0, sizeof *v);
}

#if defined(__GNUC__)
__attribute__((format(printf, 2, 3)))
#endif
static int jerror(jparser *p, const char *fmt, ...)
{
    if (p->st != ESS_OK) return -1;   /* keep the first message */
    char what[512];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(what, sizeof what, fmt, ap);
    va_end(ap);
    p->st = ess_fail(p->err, ESS_E_INPUT, "%s:%u: malformed JSON: %s (byte offset %zu)", p->path,
                     p->line, what, p->pos);
    return -1;
}

static int jnomem(jparser *p)
{
    if (p->st == ESS_OK) p->st = ess_fail(p->err, ESS_E_NOMEM, "%s: out of memory", p->path);
    return -1;
}

static void jskip_ws(jparser *p)
{
    while (p->pos < p->len) {
        char c = p->s[p->pos];
        if (c == '\n') p->line++;
        else if (c != ' ' && c != '\t' && c != '\r') break;
        p->pos++;
    }
}

static int jpeek(jparser *p)
{
    return p->pos < p->len ? (unsigned char)p->s[p->pos] : -1;
}

static int hex4(jparser *p, unsigned *out)
{
    unsigned v = 0;
    for (int i = 0; i < 4; i++) {
        int c = jpeek(p);
        unsigned d;
        if (c >= '0' && c <= '9') d = (unsigned)(c - '0');
        else if (c >= 'a' && c <= 'f') d = (unsigned)(c - 'a' + 10);
        else if (c >= 'A' && c <= 'F') d = (unsigned)(c - 'A' + 10);
        else return jerror(p, "bad \\u escape");
        v = v * 16u + d;
        p->pos++;
    }
    *out = v;
    return 0;
}

/* Parses a string at '"' into a malloc'd UTF-8 buffer. */
static int jstring(jparser *p, char **out)
{
    p->pos++;   /* opening quote */
    size_t cap = 32, n = 0;
    char *b = malloc(cap);
    if (!b) return jnomem(p);
    for (;;) {
        if (cap - n < 5) {
            char *nb = realloc(b, cap * 2);
            if (!nb) { free(b); return jnomem(p); }
            b = nb;
            cap *= 2;
        }
        int c = jpeek(p);
        if (c < 0) { free(b); return jerror(p, "unterminated string"); }
        if (c == '"') { p->pos++; break; }
        if (c < 0x20) { free(b); return jerror(p, "control character in string"); }
        if (c != '\\') { b[n++] = (char)c; p->pos++; continue; }
        p->pos++;
        int e = jpeek(p);
        p->pos++;
        switch (e) {
        case '"': b[n++] = '"'; break;
        case '\\': b[n++] = '\\'; break;
        case '/': b[n++] = '/'; break;
        case 'b': b[n++] = '\b'; break;
        case 'f': b[n++] = '\f'; break;
        case 'n': b[n++] = '\n'; break;
        case 'r': b[n++] = '\r'; break;
        case 't': b[n++] = '\t'; break;
        case 'u': {
            unsigned u = 0;
            if (hex4(p, &u) != 0) { free(b); return -1; }
            if (u >= 0xD800 && u <= 0xDBFF) {
                unsigned lo = 0;
                if (jpeek(p) != '\\' || p->pos + 1 >= p->len || p->s[p->pos + 1] != 'u') {
                    free(b);
                    return jerror(p, "unpaired surrogate in \\u escape");
                }
                p->pos += 2;
                if (hex4(p, &lo) != 0) { free(b); return -1; }
                if (lo < 0xDC00 || lo > 0xDFFF) {
                    free(b);
                    return jerror(p, "unpaired surrogate in \\u escape");
                }
                u = 0x10000u + ((u - 0xD800u) << 10) + (lo - 0xDC00u);
            } else if (u >= 0xDC00 && u <= 0xDFFF) {
                free(b);
                return jerror(p, "unpaired surrogate in \\u escape");
            }
            if (u == 0) { free(b); return jerror(p, "\\u0000 in string"); }
            if (u < 0x80) {
                b[n++] = (char)u;
            } else if (u < 0x800) {
                b[n++] = (char)(0xC0 | (u >> 6));
                b[n++] = (char)(0x80 | (u & 0x3F));
            } else if (u < 0x10000) {
                b[n++] = (char)(0xE0 | (u >> 12));
                b[n++] = (char)(0x80 | ((u >> 6) & 0x3F));
                b[n++] = (char)(0x80 | (u & 0x3F));
            } else {
                b[n++] = (char)(0xF0 | (u >> 18));
                b[n++] = (char)(0x80 | ((u >> 12) & 0x3F));
                b[n++] = (char)(0x80 | ((u >> 6) & 0x3F));
                b[n++] = (char)(0x80 | (u & 0x3F));
            }
            break;
        }
        default:
            p->pos--;
            free(b);
            return jerror(p, "bad escape in string");
        }
    }
    b[n] = '\0';
    *out = b;
    return 0;
}

static int is_digit(int c)
{
    return c >= '0' && c <= '9';
}

/* -?(0|[1-9][0-9]*)(.[0-9]+)?([eE][+-]?[0-9]+)? */
static int jnumber(jparser *p, double *out)
{
    size_t start = p->pos;
    if (jpeek(p) == '-') p->pos++;
    if (jpeek(p) == '0') {
        p->pos++;
    } else if (is_digit(jpeek(p))) {
        while (is_digit(jpeek(p))) p->pos++;
    } else {
        return jerror(p, "bad number");
    }
    if (jpeek(p) == '.') {
        p->pos++;
        if (!is_digit(jpeek(p))) return jerror(p, "bad number: digits must follow '.'");
        while (is_digit(jpeek(p))) p->pos++;
    }
    if (jpeek(p) == 'e' || jpeek(p) == 'E') {
        p->pos++;
        if (jpeek(p) == '+' || jpeek(p) == '-') p->pos++;
        if (!is_digit(jpeek(p))) return jerror(p, "bad number: digits must follow the exponent");
        while (is_digit(jpeek(p))) p->pos++;
    }
    size_t n = p->pos - start;
    char small[64];
    char *tmp = n < sizeof small ? small : malloc(n + 1);
    if (!tmp) return jnomem(p);
    memcpy(tmp, p->s + start, n);
    tmp[n] = '\0';
    errno = 0;
    double v = strtod(tmp, NULL);
    int overflow = errno == ERANGE && fabs(v) > 1.0;
    if (tmp != small) free(tmp);
    if (overflow) {
        p->pos = start;
        return jerror(p, "number out of range");
    }
    *out = v;
    return 0;
}

static int jvalue(jparser *p, jval *v);

static int jpush(jparser *p, jval *v, size_t *cap, char *key)
{
    if (v->n == *cap) {
        size_t nc = *cap ? *cap * 2 : 8;
        jval *ni = realloc(v->items, nc * sizeof *ni);
        if (!ni) return jnomem(p);
        v->items = ni;
        if (v->type == J_OBJ) {
            char **nk = realloc(v->keys, nc * sizeof *nk);
            if (!nk) return jnomem(p);
            v->keys = nk;
        }
        *cap = nc;
    }
    memset(&v->items[v->n], 0, sizeof v->items[v->n]);
    if (v->type == J_OBJ) v->keys[v->n] = key;
    v->n++;
    return 0;
}

static int jcontainer(jparser *p, jval *v, int is_obj)
{
    char close = is_obj ? '}' : ']';
    size_t cap = 0;
    v->type = is_obj ? J_OBJ : J_ARR;
    if (++p->depth > JSON_MAX_DEPTH) return jerror(p, "nesting deeper than %d", JSON_MAX_DEPTH);
    p->pos++;
    jskip_ws(p);
    if (jpeek(p) == close) {
        p->pos++;
        p->depth--;
        return 0;
    }
    for (;;) {
        char *key = NULL;
        if (is_obj) {
            jskip_ws(p);
            if (jpeek(p) != '"') return jerror(p, "expected a string key");
            if (jstring(p, &key) != 0) return -1;
            jskip_ws(p);
            if (jpeek(p) != ':') { free(key); return jerror(p, "expected ':' after key"); }
            p->pos++;
        }
        if (jpush(p, v, &cap, key) != 0) { free(key); return -1; }
        if (jvalue(p, &v->items[v->n - 1]) != 0) return -1;
        jskip_ws(p);
        int c = jpeek(p);
        if (c == ',') {
            p->pos++;
            jskip_ws(p);
            if (jpeek(p) == close) return jerror(p, "trailing comma");
            continue;
        }
        if (c == close) { p->pos++; break; }
        return jerror(p, is_obj ? "expected ',' or '}'" : "expected ',' or ']'");
    }
    p->depth--;
    return 0;
}

static int jliteral(jparser *p, const char *word)
{
    size_t n = strlen(word);
    if (p->len - p->pos < n || memcmp(p->s + p->pos, word, n) != 0)
        return jerror(p, "unexpected character '%c'", p->s[p->pos]);
    p->pos += n;
    return 0;
}

static int jvalue(jparser *p, jval *v)
{
    jskip_ws(p);
    v->line = p->line;
    int c = jpeek(p);
    switch (c) {
    case -1: return jerror(p, "unexpected end of input");
    case '{': return jcontainer(p, v, 1);
    case '[': return jcontainer(p, v, 0);
    case '"': v->type = J_STR; return jstring(p, &v->str);
    case 't': v->type = J_BOOL; v->num = 1; return jliteral(p, "true");
    case 'f': v->type = J_BOOL; v->num = 0; return jliteral(p, "false");
    case 'n': v->type = J_NULL; return jliteral(p, "null");
    default:
        if (c == '-' || is_digit(c)) { v->type = J_NUM; return jnumber(p, &v->num); }
        if (c >= 0x20 && c < 0x7F) return jerror(p, "unexpected character '%c'", c);
        return jerror(p, "unexpected byte 0x%02x", (unsigned)c);
    }
}

static ess_status json_parse(const char *path, const char *text, size_t len, jval *root,
                             ess_error *err)
{
    jparser p = { text, len, 0, 1, 0, path, err, ESS_OK };
    memset(root, 0, sizeof *root);
    /* A UTF-8 byte-order mark is not JSON, but editors write it. */
    if (len >= 3 && memcmp(text, "\xEF\xBB\xBF", 3) == 0) p.pos = 3;
    if (jvalue(&p, root) == 0) {
        jskip_ws(&p);
        if (p.pos != p.len) jerror(&p, "trailing content after the top-level value");
    }
    if (p.st != ESS_OK) jfree(root);
    return p.st;
}

static const jval *jget(const jval *obj, const char *key)
{
    if (obj->type != J_OBJ) return NULL;
    for (size_t i = 0; i < obj->n; i++)
        if (strcmp(obj->keys[i], key) == 0) return &obj->items[i];
    return NULL;
}

/* ---------------- ParaView's piecewise curve ---------------- */

/* Value at normalised position s in [0,1] between (.., y1) and (.., y2),
 * with the left node's midpoint m and sharpness k (vtkPiecewiseFunction's
 * documented behaviour: m is where the curve is halfway, k = 0 linear,
 * k = 1 a step at the midpoint). */
static double pv_curve(double s, double y1, double y2, double m, double k)
{
    /* Keep m off the ends, where the remapping divides by zero. */
    if (m < 1e-5) m = 1e-5;
    if (m > 1.0 - 1e-5) m = 1.0 - 1e-5;
    s = s < m ? 0.5 * s / m : 0.5 + 0.5 * (s - m) / (1.0 - m);
    if (k > 0.99) return s < 0.5 ? y1 : y2;
    if (k < 0.01) return y1 + s * (y2 - y1);
    /* Squeeze s toward 0.5 (sharper), then a Hermite segment whose end
     * tangents shrink from the secant (k = 0) to flat (k = 1). */
    double e = 1.0 + 10.0 * k;
    if (s < 0.5) s = 0.5 * pow(2.0 * s, e);
    else if (s > 0.5) s = 1.0 - 0.5 * pow(2.0 * (1.0 - s), e);
    double s2 = s * s, s3 = s2 * s;
    double h00 = 2.0 * s3 - 3.0 * s2 + 1.0, h01 = -2.0 * s3 + 3.0 * s2;
    double h10 = s3 - 2.0 * s2 + s, h11 = s3 - s2;
    double tangent = (1.0 - k) * (y2 - y1);
    double v = h00 * y1 + h01 * y2 + (h10 + h11) * tangent;
    double lo = y1 < y2 ? y1 : y2, hi = y1 < y2 ? y2 : y1;
    return v < lo ? lo : v > hi ? hi : v;
}

/* Samples per half interval (left of and right of the midpoint). */
#define PV_HALF_SAMPLES 16

typedef struct xy {
    double x, y[3];
} xy;

typedef struct xy_buf {
    xy *p;
    size_t n, cap;
} xy_buf;

static int xy_push(xy_buf *b, double x, double y0, double y1, double y2)
{
    if (b->n && !(x > b->p[b->n - 1].x)) return 0;   /* rounding collapsed a sample: skip */
    if (b->n == b->cap) {
        size_t nc = b->cap ? b->cap * 2 : 64;
        xy *np = realloc(b->p, nc * sizeof *np);
        if (!np) return -1;
        b->p = np;
        b->cap = nc;
    }
    b->p[b->n].x = x;
    b->p[b->n].y[0] = y0;
    b->p[b->n].y[1] = y1;
    b->p[b->n].y[2] = y2;
    b->n++;
    return 0;
}

/* Linear interpolation of channel c of a sorted xy list; ends hold. */
static double xy_eval(const xy_buf *b, double x, int c)
{
    if (!(x > b->p[0].x)) return b->p[0].y[c];
    if (x >= b->p[b->n - 1].x) return b->p[b->n - 1].y[c];
    size_t a = 0, z = b->n - 1;
    while (z - a > 1) {
        size_t m = a + (z - a) / 2;
        if (b->p[m].x <= x) a = m;
        else z = m;
    }
    double t = (x - b->p[a].x) / (b->p[a + 1].x - b->p[a].x);
    return b->p[a].y[c] + t * (b->p[a + 1].y[c] - b->p[a].y[c]);
}

/* Checks that v is a flat number array of whole groups of `group`. */
static ess_status check_flat(const char *path, const char *name, const jval *v, size_t group,
                             ess_error *err)
{
    if (v->type != J_ARR)
        return ess_fail(err, ESS_E_INPUT, "%s:%u: \"%s\" is not an array", path, v->line, name);
    for (size_t i = 0; i < v->n; i++)
        if (v->items[i].type != J_NUM)
            return ess_fail(err, ESS_E_INPUT, "%s:%u: \"%s\" element %zu is not a number", path,
                            v->items[i].line, name, i);
    if (v->n == 0 || v->n % group != 0)
        return ess_fail(err, ESS_E_INPUT, "%s:%u: \"%s\" has %zu numbers, want a non-zero "
                        "multiple of %zu", path, v->line, name, v->n, group);
    for (size_t i = 0; i < v->n; i += group) {
        const jval *x = &v->items[i];
        if (i > 0 && !(x->num > v->items[i - group].num))
            return ess_fail(err, ESS_E_INPUT, "%s:%u: \"%s\" x = %.17g is not greater than the "
                            "previous x = %.17g (values must strictly increase)", path, x->line,
                            name, x->num, v->items[i - group].num);
        for (size_t c = 1; c < group; c++)
            if (!ess_tf_channel_ok(v->items[i + c].num))
                return ess_fail(err, ESS_E_INPUT, "%s:%u: \"%s\" value %g (point %zu, entry %zu) "
                                "outside [0,1]", path, v->items[i + c].line, name,
                                v->items[i + c].num, i / group, c);
    }
    return ESS_OK;
}

static ess_status build_points(const char *path, const jval *rgbp, const jval *opp,
                               ess_tf_point **points, uint32_t *n, ess_error *err)
{
    xy_buf col = { 0 }, op = { 0 };
    ess_tf_points_buf out = { 0 };
    ess_status st = ESS_OK;
    const jval *r = rgbp->items, *o = opp->items;
    size_t nr = rgbp->n / 4, no = opp->n / 4;

    for (size_t i = 0; i < nr; i++)
        if (xy_push(&col, r[4 * i].num, r[4 * i + 1].num, r[4 * i + 2].num, r[4 * i + 3].num))
            goto nomem;

    /* Opacity: each interval sampled densely on both sides of its midpoint,
     * so that the midpoint itself is a knot and a step stays narrow. */
    for (size_t i = 0; i < no; i++) {
        double x1 = o[4 * i].num, y1 = o[4 * i + 1].num;
        if (xy_push(&op, x1, y1, 0, 0)) goto nomem;
        if (i + 1 == no) break;
        double x2 = o[4 * i + 4].num, y2 = o[4 * i + 5].num;
        double m = o[4 * i + 2].num, k = o[4 * i + 3].num;
        if (y1 == y2) continue;   /* the curve is constant */
        double mc = m < 1e-5 ? 1e-5 : m > 1.0 - 1e-5 ? 1.0 - 1e-5 : m;
        double xm = x1 + mc * (x2 - x1);
        /* A linear curve (sharpness < 0.01) bends only at its midpoint,
         * and not at all when that is 0.5. */
        int linear = k < 0.01;
        if (linear && mc == 0.5) continue;
        for (int j = 1; j < 2 * PV_HALF_SAMPLES; j++) {
            if (linear && j != PV_HALF_SAMPLES) continue;
            double x = j < PV_HALF_SAMPLES
                           ? x1 + (xm - x1) * ((double)j / PV_HALF_SAMPLES)
                           : xm + (x2 - xm) * ((double)(j - PV_HALF_SAMPLES) / PV_HALF_SAMPLES);
            if (!(x < x2)) continue;
            double s = (x - x1) / (x2 - x1);
            if (xy_push(&op, x, pv_curve(s, y1, y2, m, k), 0, 0)) goto nomem;
        }
    }

    /* The union of both x sets, merged in order. */
    size_t a = 0, b = 0;
    while (a < col.n || b < op.n) {
        double x;
        if (b >= op.n || (a < col.n && col.p[a].x < op.p[b].x)) x = col.p[a++].x;
        else if (a >= col.n || op.p[b].x < col.p[a].x) x = op.p[b++].x;
        else { x = col.p[a].x; a++; b++; }
        double rgba[4] = { xy_eval(&col, x, 0), xy_eval(&col, x, 1), xy_eval(&col, x, 2),
                           xy_eval(&op, x, 0) };
        if (out.n && !(x > out.p[out.n - 1].value)) continue;
        if ((st = ess_tf_points_push(&out, x, rgba, path, err)) != ESS_OK) goto done;
    }
    if (out.n < 2) {
        st = ess_fail(err, ESS_E_INPUT, "%s:%u: %u distinct control point(s) in \"RGBPoints\" and "
                      "\"Points\"; need at least 2", path, rgbp->line, out.n);
        goto done;
    }
    *points = out.p;
    *n = out.n;
    out.p = NULL;
    goto done;
nomem:
    st = ess_fail(err, ESS_E_NOMEM, "%s: out of memory for control points", path);
done:
    free(col.p);
    free(op.p);
    free(out.p);
    return st;
}

ess_status ess_tf_parse_paraview(const char *path, ess_tf_point **points, uint32_t *n,
                                 ess_error *err)
{
    *points = NULL;
    *n = 0;
    char *text;
    size_t len;
    ess_status st = ess_tf_read_text(path, &text, &len, err);
    if (st != ESS_OK) return st;
    jval root;
    st = json_parse(path, text, len, &root, err);
    free(text);
    if (st != ESS_OK) return st;

    const jval *preset = NULL;
    if (root.type == J_OBJ && jget(&root, "RGBPoints")) {
        preset = &root;
    } else if (root.type == J_ARR) {
        for (size_t i = 0; i < root.n && !preset; i++)
            if (jget(&root.items[i], "RGBPoints")) preset = &root.items[i];
    }
    if (!preset) {
        st = ess_fail(err, ESS_E_INPUT, "%s:%u: no preset with \"RGBPoints\" found", path,
                      root.line);
        goto out;
    }
    const jval *rgbp = jget(preset, "RGBPoints");
    const jval *opp = jget(preset, "Points");
    if (!opp) {
        st = ess_fail(err, ESS_E_INPUT, "%s:%u: preset has no \"Points\" (opacity); a colour map "
                      "alone gives no opacity", path, preset->line);
        goto out;
    }
    if ((st = check_flat(path, "RGBPoints", rgbp, 4, err)) != ESS_OK) goto out;
    if ((st = check_flat(path, "Points", opp, 4, err)) != ESS_OK) goto out;
    st = build_points(path, rgbp, opp, points, n, err);
out:
    jfree(&root);
    return st;
}
