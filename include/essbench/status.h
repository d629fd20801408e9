/* Error reporting shared by the core and the backends.
 * Every fallible function returns an ess_status and fills an ess_error whose
 * message names the file, line, option or value at fault. Only main.c turns a
 * status into an exit code, so the numeric values ARE the exit codes. */
#ifndef ESSBENCH_STATUS_H
#define ESSBENCH_STATUS_H

#include <stdarg.h>
#include <stdio.h>

typedef enum ess_status {
    ESS_OK = 0,
    ESS_E_USAGE = 1,    /* a command-line option malformed or out of range */
    ESS_E_INPUT = 2,    /* an input file missing, unreadable or malformed */
    ESS_E_BACKEND = 3,  /* the requested backend cannot run here */
    ESS_E_NOMEM = 4,    /* out of host or device memory */
    ESS_E_INTERNAL = 5  /* a bug or an unexpected system failure */
} ess_status;

typedef struct ess_error {
    char msg[1024];
} ess_error;

/* Inline so that plugins, which link nothing from the core, can use it too. */
#if defined(__GNUC__)
__attribute__((format(printf, 3, 4)))
#endif
static inline ess_status ess_fail(ess_error *err, ess_status code, const char *fmt, ...)
{
    if (err) {
        va_list ap;
        va_start(ap, fmt);
        vsnprintf(err->msg, sizeof err->msg, fmt, ap);
        va_end(ap);
    }
    return code;
}

#endif
