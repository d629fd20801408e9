/* Every output goes to a temporary file beside its target and is renamed
 * into place on success, so an interrupted run leaves nothing half-written. */
#ifndef ESSBENCH_OUTFILE_H
#define ESSBENCH_OUTFILE_H

#include <stdio.h>
#include "status.h"

typedef struct ess_outfile {
    char path[4096];
    char tmp[4200];
    FILE *fp;   /* NULL for writers that open tmp by name themselves */
} ess_outfile;

/* open_stream: 1 to get fp opened on tmp ("wb"), 0 to only reserve tmp. */
ess_status ess_outfile_begin(ess_outfile *o, const char *path, int open_stream, ess_error *err);
ess_status ess_outfile_commit(ess_outfile *o, ess_error *err);  /* close + rename */
void ess_outfile_abort(ess_outfile *o);                          /* close + unlink */

#endif
