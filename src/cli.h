/* Small helpers shared by the subcommands: strict number parsing and the
 * one-line error report. Parsers return 0 on success, -1 on malformed or
 * out-of-range text (the whole string must be consumed). */
#ifndef ESSBENCH_CLI_H
#define ESSBENCH_CLI_H

#include <stdint.h>
#include "essbench/status.h"

int ess_parse_double(const char *s, double *out);          /* finite only */
int ess_parse_u64(const char *s, uint64_t *out);           /* decimal */
int ess_parse_u32_range(const char *s, uint32_t lo, uint32_t hi, uint32_t *out);
int ess_parse_size(const char *s, uint32_t *w, uint32_t *h);  /* "WxH", each 1..16384 */
int ess_parse_triple(const char *s, char sep, double out[3]); /* "a<sep>b<sep>c" */
int ess_parse_pair(const char *s, char sep, double out[2]);   /* "lo<sep>hi" */

/* Prints "essbench <cmd>: <message>" on stderr and returns st (the exit code). */
int ess_report(const char *cmd, ess_status st, const ess_error *err);
int ess_usage_error(const char *cmd, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 2, 3)))
#endif
    ;   /* prints the message plus a --help hint; returns ESS_E_USAGE */

/* Monotonic wall clock in milliseconds. */
double ess_now_ms(void);

#endif
