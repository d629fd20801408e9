/* ess_outfile: a committed output is the only file left, an aborted or
 * failed one leaves nothing (and never damages an existing target). */
#include <stdarg.h>
#include <stddef.h>
#include <setjmp.h>
#include <stdint.h>
#include <cmocka.h>

#include <dirent.h>
#include <errno.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <unistd.h>

#include "essbench/outfile.h"

static char g_dir[1024];

/* Names in g_dir (sorted, '.'/'..' excluded) joined by '|', and their count. */
static int list_dir(const char *dir, char *out, size_t outsz)
{
    DIR *d = opendir(dir);
    assert_non_null(d);
    char names[64][256];
    int n = 0;
    struct dirent *e;
    while ((e = readdir(d)) != NULL) {
        if (!strcmp(e->d_name, ".") || !strcmp(e->d_name, "..")) continue;
        assert_true(n < 64);
        snprintf(names[n++], sizeof names[0], "%s", e->d_name);
    }
    closedir(d);
    for (int i = 1; i < n; i++)
        for (int j = i; j > 0 && strcmp(names[j - 1], names[j]) > 0; j--) {
            char t[256];
            memcpy(t, names[j], sizeof t);
            memcpy(names[j], names[j - 1], sizeof t);
            memcpy(names[j - 1], t, sizeof t);
        }
    out[0] = '\0';
    size_t len = 0;
    for (int i = 0; i < n && len < outsz; i++) {
        int k = snprintf(out + len, outsz - len, "%s%s", i ? "|" : "", names[i]);
        assert_true(k >= 0);
        len += (size_t)k;
    }
    return n;
}

static void remove_tree(const char *dir)
{
    DIR *d = opendir(dir);
    if (!d) return;
    struct dirent *e;
    char p[8192];
    while ((e = readdir(d)) != NULL) {
        if (!strcmp(e->d_name, ".") || !strcmp(e->d_name, "..")) continue;
        snprintf(p, sizeof p, "%s/%s", dir, e->d_name);
        struct stat st;
        if (lstat(p, &st) == 0 && S_ISDIR(st.st_mode))
            remove_tree(p);
        else
            unlink(p);
    }
    closedir(d);
    rmdir(dir);
}

static int setup(void **state)
{
    (void)state;
    const char *tmp = getenv("TMPDIR");
    snprintf(g_dir, sizeof g_dir, "%s/ess_outfile_XXXXXX", tmp && *tmp ? tmp : "/tmp");
    return mkdtemp(g_dir) ? 0 : -1;
}

static int teardown(void **state)
{
    (void)state;
    remove_tree(g_dir);
    return 0;
}

static void read_file(const char *path, char *buf, size_t sz)
{
    FILE *f = fopen(path, "rb");
    assert_non_null(f);
    size_t n = fread(buf, 1, sz - 1, f);
    buf[n] = '\0';
    fclose(f);
}

static void test_commit_leaves_only_target(void **state)
{
    (void)state;
    char path[4200], names[2048];
    snprintf(path, sizeof path, "%s/out.txt", g_dir);
    ess_outfile o;
    ess_error err = {{0}};
    assert_int_equal(ess_outfile_begin(&o, path, 1, &err), ESS_OK);
    assert_non_null(o.fp);
    assert_string_equal(o.path, path);
    /* Before commit: only the temporary, beside the target, and no target. */
    assert_int_equal(list_dir(g_dir, names, sizeof names), 1);
    assert_true(strncmp(names, ".out.txt.tmp.", 13) == 0);
    assert_int_equal(access(path, F_OK), -1);
    fputs("hello\n", o.fp);
    assert_int_equal(ess_outfile_commit(&o, &err), ESS_OK);
    assert_int_equal(list_dir(g_dir, names, sizeof names), 1);
    assert_string_equal(names, "out.txt");
    char buf[64];
    read_file(path, buf, sizeof buf);
    assert_string_equal(buf, "hello\n");
    unlink(path);
}

static void test_reserve_only_then_commit(void **state)
{
    (void)state;
    char path[4200], names[2048];
    snprintf(path, sizeof path, "%s/byname.bin", g_dir);
    ess_outfile o;
    ess_error err = {{0}};
    assert_int_equal(ess_outfile_begin(&o, path, 0, &err), ESS_OK);
    assert_null(o.fp);
    assert_int_equal(access(o.tmp, F_OK), 0);   /* the name is held by an empty file */
    FILE *f = fopen(o.tmp, "wb");
    assert_non_null(f);
    fputs("by name", f);
    fclose(f);
    assert_int_equal(ess_outfile_commit(&o, &err), ESS_OK);
    assert_int_equal(list_dir(g_dir, names, sizeof names), 1);
    assert_string_equal(names, "byname.bin");
    char buf[64];
    read_file(path, buf, sizeof buf);
    assert_string_equal(buf, "by name");
    unlink(path);
}

static void test_abort_leaves_nothing(void **state)
{
    (void)state;
    char path[4200], names[2048];
    snprintf(path, sizeof path, "%s/aborted.txt", g_dir);
    for (int stream = 0; stream <= 1; stream++) {
        ess_outfile o;
        ess_error err = {{0}};
        assert_int_equal(ess_outfile_begin(&o, path, stream, &err), ESS_OK);
        if (o.fp) fputs("partial", o.fp);
        assert_int_equal(list_dir(g_dir, names, sizeof names), 1);
        ess_outfile_abort(&o);
        assert_int_equal(list_dir(g_dir, names, sizeof names), 0);
        ess_outfile_abort(&o);   /* a second abort is harmless */
        assert_int_equal(list_dir(g_dir, names, sizeof names), 0);
    }
}

static void test_replace_and_abort_keep_existing(void **state)
{
    (void)state;
    char path[4200], names[2048], buf[64];
    snprintf(path, sizeof path, "%s/keep.txt", g_dir);
    FILE *f = fopen(path, "wb");
    assert_non_null(f);
    fputs("old", f);
    fclose(f);

    ess_outfile o;
    ess_error err = {{0}};
    assert_int_equal(ess_outfile_begin(&o, path, 1, &err), ESS_OK);
    fputs("never", o.fp);
    ess_outfile_abort(&o);
    read_file(path, buf, sizeof buf);
    assert_string_equal(buf, "old");

    assert_int_equal(ess_outfile_begin(&o, path, 1, &err), ESS_OK);
    fputs("new", o.fp);
    assert_int_equal(ess_outfile_commit(&o, &err), ESS_OK);
    read_file(path, buf, sizeof buf);
    assert_string_equal(buf, "new");
    assert_int_equal(list_dir(g_dir, names, sizeof names), 1);
    unlink(path);
}

static void test_missing_directory(void **state)
{
    (void)state;
    char path[4200], missing[2048], names[2048];
    snprintf(missing, sizeof missing, "%s/no_such_dir", g_dir);
    snprintf(path, sizeof path, "%s/out.png", missing);
    ess_outfile o;
    ess_error err = {{0}};
    assert_int_equal(ess_outfile_begin(&o, path, 1, &err), ESS_E_INPUT);
    assert_null(o.fp);
    assert_non_null(strstr(err.msg, missing));
    assert_non_null(strstr(err.msg, "does not exist"));
    assert_int_equal(list_dir(g_dir, names, sizeof names), 0);
    ess_outfile_abort(&o);   /* safe after a failed begin */
    assert_int_equal(list_dir(g_dir, names, sizeof names), 0);
}

static void test_parent_is_a_file(void **state)
{
    (void)state;
    char file[2048], path[4096], names[2048];
    snprintf(file, sizeof file, "%s/plain", g_dir);
    FILE *f = fopen(file, "wb");
    assert_non_null(f);
    fclose(f);
    snprintf(path, sizeof path, "%s/out.csv", file);
    ess_outfile o;
    ess_error err = {{0}};
    assert_int_equal(ess_outfile_begin(&o, path, 0, &err), ESS_E_INPUT);
    assert_non_null(strstr(err.msg, "not a directory"));
    assert_int_equal(list_dir(g_dir, names, sizeof names), 1);
    unlink(file);
}

/* rename(2) of a file onto a non-empty directory fails: commit must report
 * it, remove its temporary and leave the directory as it was. */
static void test_commit_rename_failure(void **state)
{
    (void)state;
    char target[2048], inner[4096], names[2048];
    snprintf(target, sizeof target, "%s/target_dir", g_dir);
    assert_int_equal(mkdir(target, 0777), 0);
    snprintf(inner, sizeof inner, "%s/x", target);
    FILE *f = fopen(inner, "wb");
    assert_non_null(f);
    fclose(f);

    ess_outfile o;
    ess_error err = {{0}};
    assert_int_equal(ess_outfile_begin(&o, target, 1, &err), ESS_OK);
    fputs("data", o.fp);
    assert_int_equal(ess_outfile_commit(&o, &err), ESS_E_INPUT);
    assert_non_null(strstr(err.msg, target));
    assert_int_equal(list_dir(g_dir, names, sizeof names), 1);
    assert_string_equal(names, "target_dir");
    assert_int_equal(list_dir(target, names, sizeof names), 1);
    unlink(inner);
    rmdir(target);
}

/* A write that fails late (here: the file size limit, standing in for a
 * full disk) surfaces at commit; nothing is left behind. */
static void test_commit_write_failure(void **state)
{
    (void)state;
    char path[4200], names[2048];
    snprintf(path, sizeof path, "%s/big.bin", g_dir);
    struct rlimit old, small;
    assert_int_equal(getrlimit(RLIMIT_FSIZE, &old), 0);
    void (*prev)(int) = signal(SIGXFSZ, SIG_IGN);
    ess_outfile o;
    ess_error err = {{0}};
    assert_int_equal(ess_outfile_begin(&o, path, 1, &err), ESS_OK);
    small = old;
    small.rlim_cur = 4096;
    assert_int_equal(setrlimit(RLIMIT_FSIZE, &small), 0);
    static char block[1 << 16];
    memset(block, 'x', sizeof block);
    fwrite(block, 1, sizeof block, o.fp);   /* may fail now or at flush */
    ess_status st = ess_outfile_commit(&o, &err);
    assert_int_equal(setrlimit(RLIMIT_FSIZE, &old), 0);
    signal(SIGXFSZ, prev);
    assert_int_equal(st, ESS_E_INPUT);
    assert_non_null(strstr(err.msg, path));
    assert_int_equal(list_dir(g_dir, names, sizeof names), 0);
}

static void test_distinct_temporaries(void **state)
{
    (void)state;
    char path[4200], names[2048];
    snprintf(path, sizeof path, "%s/same.txt", g_dir);
    ess_outfile a, b;
    ess_error err = {{0}};
    assert_int_equal(ess_outfile_begin(&a, path, 1, &err), ESS_OK);
    assert_int_equal(ess_outfile_begin(&b, path, 1, &err), ESS_OK);
    assert_string_not_equal(a.tmp, b.tmp);
    assert_int_equal(list_dir(g_dir, names, sizeof names), 2);
    fputs("a", a.fp);
    fputs("b", b.fp);
    assert_int_equal(ess_outfile_commit(&a, &err), ESS_OK);
    assert_int_equal(ess_outfile_commit(&b, &err), ESS_OK);
    char buf[8];
    read_file(path, buf, sizeof buf);
    assert_string_equal(buf, "b");   /* the last commit wins, whole */
    assert_int_equal(list_dir(g_dir, names, sizeof names), 1);
    unlink(path);
}

static void test_bad_paths(void **state)
{
    (void)state;
    ess_outfile o;
    ess_error err = {{0}};
    assert_int_equal(ess_outfile_begin(&o, "", 1, &err), ESS_E_USAGE);
    char dirpath[4200];
    snprintf(dirpath, sizeof dirpath, "%s/", g_dir);
    assert_int_equal(ess_outfile_begin(&o, dirpath, 1, &err), ESS_E_USAGE);
    static char longp[5000];
    memset(longp, 'a', sizeof longp - 1);
    longp[sizeof longp - 1] = '\0';
    assert_int_equal(ess_outfile_begin(&o, longp, 1, &err), ESS_E_USAGE);
    assert_non_null(strstr(err.msg, "too long"));
    char names[2048];
    assert_int_equal(list_dir(g_dir, names, sizeof names), 0);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_commit_leaves_only_target),
        cmocka_unit_test(test_reserve_only_then_commit),
        cmocka_unit_test(test_abort_leaves_nothing),
        cmocka_unit_test(test_replace_and_abort_keep_existing),
        cmocka_unit_test(test_missing_directory),
        cmocka_unit_test(test_parent_is_a_file),
        cmocka_unit_test(test_commit_rename_failure),
        cmocka_unit_test(test_commit_write_failure),
        cmocka_unit_test(test_distinct_temporaries),
        cmocka_unit_test(test_bad_paths),
    };
    return cmocka_run_group_tests(tests, setup, teardown);
}
