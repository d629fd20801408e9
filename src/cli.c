/* Strict parsing of command-line values: a malformed number is a usage
 * error, never silently zero. */
#include "cli.h"

#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

int ess_parse_double(const char *s, double *out)
{
    if (!s || !*s) return -1;
    char *end = NULL;
    errno = 0;
    double v = strtod(s, &end);
    if (errno || end == s || *end != '\0' || !isfinite(v)) return -1;
    *out = v;
    return 0;
}

int ess_parse_u64(const char *s, uint64_t *out)
{
    if (!s || *s < '0' || *s > '9') return -1;
    char *end = NULL;
    errno = 0;
    unsigned long long v = strtoull(s, &end, 10);
    if (errno || *end != '\0') return -1;
    *out = (uint64_t)v;
    return 0;
}

int ess_parse_u32_range(const char *s, uint32_t lo, uint32_t hi, uint32_t *out)
{
    uint64_t v;
    if (ess_parse_u64(s, &v) || v < lo || v > hi) return -1;
    *out = (uint32_t)v;
    return 0;
}

int ess_parse_size(const char *s, uint32_t *w, uint32_t *h)
{
    if (!s) return -1;
    const char *x = strchr(s, 'x');
    if (!x || x == s) return -1;
    char buf[32];
    size_t n = (size_t)(x - s);
    if (n >= sizeof buf) return -1;
    memcpy(buf, s, n);
    buf[n] = '\0';
    if (ess_parse_u32_range(buf, 1, 16384, w)) return -1;
    return ess_parse_u32_range(x + 1, 1, 16384, h);
}

static int parse_list(const char *s, char sep, double *out, int count)
{
    if (!s) return -1;
    char buf[256];
    if (strlen(s) >= sizeof buf) return -1;
    strcpy(buf, s);
    char *p = buf;
    for (int i = 0; i < count; i++) {
        char *q = (i < count - 1) ? strchr(p, sep) : NULL;
        if (i < count - 1 && !q) return -1;
        if (q) *q = '\0';
        if (ess_parse_double(p, &out[i])) return -1;
        if (q) p = q + 1;
    }
    return 0;
}

int ess_parse_triple(const char *s, char sep, double out[3]) { return parse_list(s, sep, out, 3); }
int ess_parse_pair(const char *s, char sep, double out[2]) { return parse_list(s, sep, out, 2); }

int ess_report(const char *cmd, ess_status st, const ess_error *err)
{
    if (st != ESS_OK)
        fprintf(stderr, "essbench %s: %s\n", cmd, err && err->msg[0] ? err->msg : "failed");
    return (int)st;
}

int ess_usage_error(const char *cmd, const char *fmt, ...)
{
    char msg[1024];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    fprintf(stderr, "essbench %s: %s (see 'essbench %s --help')\n", cmd, msg, cmd);
    return ESS_E_USAGE;
}

double ess_now_ms(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec * 1e3 + (double)ts.tv_nsec * 1e-6;
}
