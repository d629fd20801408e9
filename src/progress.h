/* A progress line on stderr, only on a terminal and only for work that has
 * already taken a second: batch logs stay clean. */
#ifndef ESSBENCH_PROGRESS_H
#define ESSBENCH_PROGRESS_H

#include <stdint.h>

/* Starts a phase; a background thread shows "label  N.Ns" after 1 s. */
void ess_progress_begin(const char *label);
/* Reports i of n done (e.g. frames); shown with the elapsed time. */
void ess_progress_step(uint64_t i, uint64_t n);
/* Ends the phase and clears the line if one was drawn. */
void ess_progress_end(void);

#endif
