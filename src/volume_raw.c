/* Raw volume files: the Open SciVis file-name pattern and the read-only
 * memory mapping (no copy: multi-GiB volumes are paged in on demand). */
#include <errno.h>
#include <fcntl.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include "essbench/volume.h"
#include "volume_internal.h"

int ess_volume_name_pattern(const char *path, uint64_t dims[3], ess_voxel_type *type)
{
    const char *base = strrchr(path, '/');
    base = base ? base + 1 : path;
    size_t n = strlen(base);
    if (n < 4 || strcmp(base + n - 4, ".raw") != 0) return -1;
    n -= 4;

    /* <name>_<dims>_<type>: the type is after the last '_', the dims after
     * the one before it; the name itself may contain '_'. */
    char buf[256];
    if (n >= sizeof buf) return -1;
    memcpy(buf, base, n);
    buf[n] = '\0';
    char *us_type = strrchr(buf, '_');
    if (!us_type) return -1;
    *us_type = '\0';
    char *us_dims = strrchr(buf, '_');
    if (!us_dims || us_dims == buf) return -1;   /* empty <name> */
    *us_dims = '\0';

    uint64_t d[3];
    ess_voxel_type t;
    if (ess_dims_parse(us_dims + 1, d) != 0) return -1;
    if (ess_voxel_type_parse(us_type + 1, &t) != 0) return -1;
    memcpy(dims, d, sizeof d);
    *type = t;
    return 0;
}

ess_status ess_volume_map(const char *path, int64_t byte_skip, ess_volume *vol, ess_error *err)
{
    int fd = open(path, O_RDONLY | O_CLOEXEC);
    if (fd < 0) return ess_fail(err, ESS_E_INPUT, "cannot open '%s': %s", path, strerror(errno));
    struct stat st;
    if (fstat(fd, &st) != 0) {
        int e = errno;
        close(fd);
        return ess_fail(err, ESS_E_INPUT, "cannot open '%s': %s", path, strerror(e));
    }
    if (!S_ISREG(st.st_mode)) {
        close(fd);
        return ess_fail(err, ESS_E_INPUT, "cannot open '%s': not a regular file", path);
    }

    size_t vs = ess_voxel_size(vol->type);
    uint64_t want = vol->voxels * vs;   /* <= 2^48 * 8: no overflow */
    uint64_t have = (uint64_t)st.st_size;
    uint64_t offset;
    if (byte_skip >= 0) {
        offset = (uint64_t)byte_skip;
        if (have != want + offset) {
            close(fd);
            return ess_fail(err, ESS_E_INPUT,
                            "'%s': file size %llu bytes != %llux%llux%llu x %zu bytes (%s)%s = "
                            "%llu bytes", path, (unsigned long long)have,
                            (unsigned long long)vol->dims[0], (unsigned long long)vol->dims[1],
                            (unsigned long long)vol->dims[2], vs, ess_voxel_type_name(vol->type),
                            offset ? " + byte skip" : "", (unsigned long long)(want + offset));
        }
    } else {
        /* NRRD "byte skip: -1": the data are the last bytes of the file. */
        if (have < want) {
            close(fd);
            return ess_fail(err, ESS_E_INPUT,
                            "'%s': file size %llu bytes < %llux%llux%llu x %zu bytes (%s) = "
                            "%llu bytes", path, (unsigned long long)have,
                            (unsigned long long)vol->dims[0], (unsigned long long)vol->dims[1],
                            (unsigned long long)vol->dims[2], vs, ess_voxel_type_name(vol->type),
                            (unsigned long long)want);
        }
        offset = have - want;
    }
    /* The mapping starts page-aligned; samples must stay aligned to their size. */
    if (offset % vs != 0) {
        close(fd);
        return ess_fail(err, ESS_E_INPUT,
                        "'%s': data start at byte %llu, not a multiple of the %zu-byte voxel size "
                        "(unsupported)", path, (unsigned long long)offset, vs);
    }
    uint64_t len = want + offset;
    if (len > SIZE_MAX) {
        close(fd);
        return ess_fail(err, ESS_E_NOMEM, "'%s': %llu bytes do not fit the address space", path,
                        (unsigned long long)len);
    }

    void *m = mmap(NULL, (size_t)len, PROT_READ, MAP_PRIVATE, fd, 0);
    int e = errno;
    close(fd);   /* the mapping keeps the file referenced */
    if (m == MAP_FAILED) {
        return ess_fail(err, e == ENOMEM ? ESS_E_NOMEM : ESS_E_INPUT,
                        "cannot map '%s' (%llu bytes): %s", path, (unsigned long long)len,
                        strerror(e));
    }
    vol->map_base = m;
    vol->map_len = (size_t)len;
    vol->data = (const char *)m + offset;

    /* Read-ahead for the one linear scan, then back to normal so that the
     * pages stay cached for the random access of classify and render. */
    (void)madvise(m, (size_t)len, MADV_SEQUENTIAL);
    ess_volume_scan_range(vol);
    (void)madvise(m, (size_t)len, MADV_NORMAL);
    return ESS_OK;
}
