/* Temporary-file-then-rename output. The temporary lives in the target's own
 * directory because rename(2) is atomic only within one file system: readers
 * see either the old file or the complete new one, never a half-written one. */
#include "essbench/outfile.h"

#include <errno.h>
#include <fcntl.h>
#include <stdatomic.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/types.h>
#include <unistd.h>

/* Distinguishes several outputs begun by one process (threads included). */
static atomic_uint outfile_counter;

/* Splits path into the directory part (for messages and the temporary) and
 * the base name. dir gets "." for a bare file name. */
static void split_path(const char *path, char *dir, size_t dirsz, const char **base)
{
    const char *slash = strrchr(path, '/');
    if (!slash) {
        snprintf(dir, dirsz, ".");
        *base = path;
    } else if (slash == path) {
        snprintf(dir, dirsz, "/");
        *base = slash + 1;
    } else {
        snprintf(dir, dirsz, "%.*s", (int)(slash - path), path);
        *base = slash + 1;
    }
}

/* Turns a failed create into a message that says what is actually wrong:
 * a missing or non-directory parent is the common mistake. */
static ess_status create_failure(const ess_outfile *o, int e, ess_error *err)
{
    char dir[4096];
    const char *base;
    split_path(o->path, dir, sizeof dir, &base);
    struct stat st;
    if (stat(dir, &st) != 0)
        return ess_fail(err, ESS_E_INPUT, "cannot write '%s': directory '%s' does not exist (%s)",
                        o->path, dir, strerror(errno));
    if (!S_ISDIR(st.st_mode))
        return ess_fail(err, ESS_E_INPUT, "cannot write '%s': '%s' is not a directory", o->path, dir);
    return ess_fail(err, ESS_E_INPUT, "cannot write '%s': cannot create a temporary file in '%s': %s",
                    o->path, dir, strerror(e));
}

ess_status ess_outfile_begin(ess_outfile *o, const char *path, int open_stream, ess_error *err)
{
    o->path[0] = '\0';
    o->tmp[0] = '\0';
    o->fp = NULL;
    if (!path || !*path)
        return ess_fail(err, ESS_E_USAGE, "empty output path");
    size_t len = strlen(path);
    if (len >= sizeof o->path)
        return ess_fail(err, ESS_E_USAGE, "output path too long (%zu characters): '%.64s...'", len, path);
    if (path[len - 1] == '/')
        return ess_fail(err, ESS_E_USAGE, "output path '%s' names a directory, not a file", path);
    memcpy(o->path, path, len + 1);

    const char *slash = strrchr(o->path, '/');
    size_t dirlen = slash ? (size_t)(slash - o->path) + 1 : 0;   /* keeps the '/' */
    const char *base = o->path + dirlen;

    /* O_EXCL makes the name ours even if a stale temporary or another
     * process picked the same one; retry a few counters before giving up. */
    for (int attempt = 0; attempt < 100; attempt++) {
        unsigned n = atomic_fetch_add(&outfile_counter, 1u);
        int w = snprintf(o->tmp, sizeof o->tmp, "%.*s.%s.tmp.%ld.%u", (int)dirlen, o->path, base,
                         (long)getpid(), n);
        if (w < 0 || (size_t)w >= sizeof o->tmp) {
            o->tmp[0] = '\0';
            return ess_fail(err, ESS_E_USAGE, "output path too long: '%.64s...'", path);
        }
        /* 0666 and the umask, like fopen: the result must not be more
         * private than a file the user wrote directly. */
        int fd = open(o->tmp, O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
        if (fd < 0) {
            if (errno == EEXIST) continue;
            int e = errno;
            o->tmp[0] = '\0';
            return create_failure(o, e, err);
        }
        if (!open_stream) {
            /* The name stays reserved by the empty file; the writer
             * reopens it by name (and truncates it). */
            close(fd);
            return ESS_OK;
        }
        o->fp = fdopen(fd, "wb");
        if (!o->fp) {
            int e = errno;
            close(fd);
            unlink(o->tmp);
            o->tmp[0] = '\0';
            return ess_fail(err, ESS_E_INPUT, "cannot write '%s': %s", o->path, strerror(e));
        }
        return ESS_OK;
    }
    o->tmp[0] = '\0';
    return ess_fail(err, ESS_E_INPUT, "cannot write '%s': no free temporary name beside it", path);
}

ess_status ess_outfile_commit(ess_outfile *o, ess_error *err)
{
    if (!o->tmp[0])
        return ess_fail(err, ESS_E_INTERNAL, "output '%s' committed without a temporary file", o->path);
    if (o->fp) {
        /* A full disk shows up at fflush or fclose, not at fwrite: both
         * results decide whether the file is complete. */
        int bad = fflush(o->fp) != 0 || ferror(o->fp);
        int e = errno;
        if (fclose(o->fp) != 0 && !bad) {
            bad = 1;
            e = errno;
        }
        o->fp = NULL;
        if (bad) {
            unlink(o->tmp);
            o->tmp[0] = '\0';
            return ess_fail(err, ESS_E_INPUT, "cannot write '%s': %s", o->path, strerror(e ? e : EIO));
        }
    }
    if (rename(o->tmp, o->path) != 0) {
        int e = errno;
        unlink(o->tmp);
        o->tmp[0] = '\0';
        return ess_fail(err, ESS_E_INPUT, "cannot write '%s': rename from temporary failed: %s",
                        o->path, strerror(e));
    }
    o->tmp[0] = '\0';
    return ESS_OK;
}

void ess_outfile_abort(ess_outfile *o)
{
    if (o->fp) {
        fclose(o->fp);
        o->fp = NULL;
    }
    if (o->tmp[0]) {
        unlink(o->tmp);
        o->tmp[0] = '\0';
    }
}
