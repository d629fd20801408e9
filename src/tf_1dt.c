/* ImageVis3D .1dt: a count N, then N rows "r g b a" spread evenly over the
 * value range [lo, hi] (the volume's range, or --tf-range). */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "essbench/tf.h"
#include "tf_internal.h"

/* More rows than any real 1D TF has; it bounds the allocation a corrupt
 * count could ask for. */
#define TF_1DT_MAX_ROWS (1u << 24)

static int is_blank(const char *s)
{
    for (; *s; s++)
        if (*s != ' ' && *s != '\t' && *s != '\r') return 0;
    return 1;
}

ess_status ess_tf_parse_1dt(const char *path, double lo, double hi, ess_tf_point **points,
                            uint32_t *n, ess_error *err)
{
    static const char *const channel[4] = { "red", "green", "blue", "alpha" };
    *points = NULL;
    *n = 0;
    if (!isfinite(lo) || !isfinite(hi))
        return ess_fail(err, ESS_E_INPUT, "%s: value range [%g, %g] is not finite", path, lo, hi);
    /* A constant volume still needs a domain of positive width. */
    if (!(hi > lo)) {
        hi = lo + 1.0;
        if (!(hi > lo)) hi = lo + fabs(lo) * 1e-6;
    }

    char *text;
    ess_status st = ess_tf_read_text(path, &text, NULL, err);
    if (st != ESS_OK) return st;

    ess_tf_point *pts = NULL;
    char *cur = text, *line;
    unsigned lineno = 0;
    uint32_t count = 0, rows = 0;
    while ((line = ess_tf_next_line(&cur)) != NULL) {
        lineno++;
        if (is_blank(line)) continue;
        if (!pts) {
            /* The count: digits only. */
            const char *s = line;
            while (*s == ' ' || *s == '\t') s++;
            uint64_t v = 0;
            int digits = 0;
            for (; *s >= '0' && *s <= '9'; s++, digits++) {
                v = v * 10u + (uint64_t)(*s - '0');
                if (v > TF_1DT_MAX_ROWS) break;
            }
            if (!digits || !is_blank(s) || v > TF_1DT_MAX_ROWS) {
                st = ess_fail(err, ESS_E_INPUT, "%s:%u: expected the entry count (1..%u), found "
                              "'%.40s'", path, lineno, TF_1DT_MAX_ROWS, line);
                goto out;
            }
            if (v < 2) {
                st = ess_fail(err, ESS_E_INPUT, "%s:%u: %u entr%s; need at least 2", path, lineno,
                              (unsigned)v, v == 1 ? "y" : "ies");
                goto out;
            }
            count = (uint32_t)v;
            pts = malloc((size_t)count * sizeof *pts);
            if (!pts) {
                st = ess_fail(err, ESS_E_NOMEM, "%s: out of memory for %u entries", path, count);
                goto out;
            }
            continue;
        }
        if (rows == count) {
            st = ess_fail(err, ESS_E_INPUT, "%s:%u: more rows than the count %u", path, lineno,
                          count);
            goto out;
        }
        double v[4];
        if (ess_tf_parse_row(line, v, 4) != 4) {
            st = ess_fail(err, ESS_E_INPUT, "%s:%u: expected 'r g b a', found '%.60s'", path,
                          lineno, line);
            goto out;
        }
        for (int c = 0; c < 4; c++) {
            if (!ess_tf_channel_ok(v[c])) {
                st = ess_fail(err, ESS_E_INPUT, "%s:%u: %s %g outside [0,1]", path, lineno,
                              channel[c], v[c]);
                goto out;
            }
            pts[rows].rgba[c] = (float)v[c];
        }
        rows++;
    }
    if (!pts) {
        st = ess_fail(err, ESS_E_INPUT, "%s:%u: empty file, expected the entry count", path,
                      lineno ? lineno : 1);
        goto out;
    }
    if (rows < count) {
        st = ess_fail(err, ESS_E_INPUT, "%s:%u: %u rows, but the count says %u", path, lineno,
                      rows, count);
        goto out;
    }
    for (uint32_t i = 0; i < count; i++) {
        pts[i].value = i == count - 1 ? hi : lo + (hi - lo) * ((double)i / (double)(count - 1));
        if (i > 0 && !(pts[i].value > pts[i - 1].value)) {
            st = ess_fail(err, ESS_E_INPUT, "%s: value range [%.17g, %.17g] too narrow for %u "
                          "distinct entries", path, lo, hi, count);
            goto out;
        }
    }
    *points = pts;
    *n = count;
    pts = NULL;
out:
    free(pts);
    free(text);
    return st;
}
