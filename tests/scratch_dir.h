/* A fresh scratch directory per test (cmocka setup/teardown state), removed
 * with everything in it afterwards. Shared by the file-parsing tests. */
#ifndef ESS_TEST_SCRATCH_DIR_H
#define ESS_TEST_SCRATCH_DIR_H

#include <ftw.h>
#include <stdio.h>
#include <stdlib.h>

typedef struct fixture {
    char dir[256];
    char path[4096];   /* scratch for the last path built */
} fixture;

/* unit names the directory: /tmp/essbench-test-<unit>-XXXXXX */
static inline int scratch_setup(void **state, const char *unit)
{
    fixture *f = calloc(1, sizeof *f);
    if (!f) return -1;
    snprintf(f->dir, sizeof f->dir, "/tmp/essbench-test-%s-XXXXXX", unit);
    if (!mkdtemp(f->dir)) { free(f); return -1; }
    *state = f;
    return 0;
}

static inline int scratch_rm_entry(const char *p, const struct stat *sb, int flag, struct FTW *ftw)
{
    (void)sb; (void)flag; (void)ftw;
    return remove(p);
}

static inline int teardown(void **state)
{
    fixture *f = *state;
    nftw(f->dir, scratch_rm_entry, 16, FTW_DEPTH | FTW_PHYS);
    free(f);
    return 0;
}

#endif
