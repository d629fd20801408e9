/* Private helpers shared by the transfer-function parsers (tf_native.c,
 * tf_1dt.c, tf_paraview.c) and tf.c. */
#ifndef ESSBENCH_TF_INTERNAL_H
#define ESSBENCH_TF_INTERNAL_H

#include <stddef.h>
#include "essbench/tf.h"

/* Reads a whole text file, NUL-terminated; a NUL byte inside is an error
 * (it would silently truncate the parse). */
ess_status ess_tf_read_text(const char *path, char **text, size_t *len, ess_error *err);

/* Splits text at '\n' in place: returns the next line (without '\r\n') and
 * advances *cursor, or NULL at the end. */
char *ess_tf_next_line(char **cursor);

/* Parses whitespace-separated numbers of line into out[0..max-1]; returns
 * how many, or -1 when a token is not a number or there are more than max. */
int ess_tf_parse_row(const char *line, double *out, int max);

/* A channel (colour or alpha) value is valid in [0,1]; NaN fails. */
static inline int ess_tf_channel_ok(double c)
{
    return c >= 0.0 && c <= 1.0;
}

/* A growable array of control points. */
typedef struct ess_tf_points_buf {
    ess_tf_point *p;
    uint32_t n, cap;
} ess_tf_points_buf;

/* Appends one point; ESS_E_NOMEM (naming path) when it cannot grow. */
ess_status ess_tf_points_push(ess_tf_points_buf *b, double value, const double rgba[4],
                              const char *path, ess_error *err);

#endif
