/* The native format: a header line "essbench-tf 1", then rows
 * "value r g b a" with strictly increasing values in data units. '#' starts
 * a comment anywhere; blank lines are ignored. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "essbench/tf.h"
#include "tf_internal.h"

static void strip_comment_and_trailing_space(char *s)
{
    char *hash = strchr(s, '#');
    if (hash) *hash = '\0';
    size_t n = strlen(s);
    while (n > 0 && (s[n - 1] == ' ' || s[n - 1] == '\t' || s[n - 1] == '\r')) s[--n] = '\0';
}

static int is_blank(const char *s)
{
    for (; *s; s++)
        if (*s != ' ' && *s != '\t') return 0;
    return 1;
}

ess_status ess_tf_parse_native(const char *path, ess_tf_point **points, uint32_t *n,
                               ess_error *err)
{
    static const char *const channel[4] = { "red", "green", "blue", "alpha" };
    *points = NULL;
    *n = 0;
    char *text;
    ess_status st = ess_tf_read_text(path, &text, NULL, err);
    if (st != ESS_OK) return st;

    ess_tf_points_buf buf = { 0 };
    char *cur = text, *line;
    unsigned lineno = 0;

    line = ess_tf_next_line(&cur);
    lineno = 1;
    if (line) strip_comment_and_trailing_space(line);
    if (!line || strcmp(line, "essbench-tf 1") != 0) {
        st = ess_fail(err, ESS_E_INPUT, "%s:1: missing header line 'essbench-tf 1' (found '%.40s')",
                      path, line ? line : "");
        goto out;
    }
    while ((line = ess_tf_next_line(&cur)) != NULL) {
        lineno++;
        strip_comment_and_trailing_space(line);
        if (is_blank(line)) continue;
        double v[5];
        if (ess_tf_parse_row(line, v, 5) != 5) {
            st = ess_fail(err, ESS_E_INPUT, "%s:%u: expected 'value r g b a', found '%.60s'", path,
                          lineno, line);
            goto out;
        }
        if (!isfinite(v[0])) {
            st = ess_fail(err, ESS_E_INPUT, "%s:%u: value %g is not finite", path, lineno, v[0]);
            goto out;
        }
        if (buf.n > 0 && !(v[0] > buf.p[buf.n - 1].value)) {
            st = ess_fail(err, ESS_E_INPUT, "%s:%u: value %.17g is not greater than the previous "
                          "value %.17g (values must strictly increase)", path, lineno, v[0],
                          buf.p[buf.n - 1].value);
            goto out;
        }
        for (int c = 0; c < 4; c++) {
            if (!ess_tf_channel_ok(v[1 + c])) {
                st = ess_fail(err, ESS_E_INPUT, "%s:%u: %s %g outside [0,1]", path, lineno,
                              channel[c], v[1 + c]);
                goto out;
            }
        }
        if ((st = ess_tf_points_push(&buf, v[0], v + 1, path, err)) != ESS_OK) goto out;
    }
    if (buf.n < 2) {
        st = ess_fail(err, ESS_E_INPUT, "%s:%u: %u control point(s); need at least 2", path,
                      lineno, buf.n);
        goto out;
    }
    *points = buf.p;
    *n = buf.n;
    buf.p = NULL;
out:
    free(buf.p);
    free(text);
    return st;
}
