/* The generator front end: parameters, dispatch to the three generators, and
 * writing a volume to disk as .raw plus a detached .nhdr, slab by slab so
 * that memory stays at one slab whatever the size. */
#include "essbench/gen.h"
#include "essbench/outfile.h"

#include <errno.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/types.h>

static const char *const kind_names[ESS_GEN_KIND_COUNT] = {"menger", "nbody", "shells"};

/* Only the two types the generators produce; the names are the file-name
 * spelling (volume.h) and the NRRD spelling. */
static const char *type_file_name(ess_voxel_type t) { return t == ESS_VOXEL_F32 ? "float32" : "uint8"; }
static const char *type_nrrd_name(ess_voxel_type t) { return t == ESS_VOXEL_F32 ? "float" : "uint8"; }
static size_t type_size(ess_voxel_type t) { return t == ESS_VOXEL_F32 ? 4 : 1; }

const char *ess_gen_kind_name(ess_gen_kind kind)
{
    return (unsigned)kind < ESS_GEN_KIND_COUNT ? kind_names[kind] : "?";
}

int ess_gen_kind_parse(const char *name, ess_gen_kind *kind)
{
    for (int k = 0; name && k < ESS_GEN_KIND_COUNT; k++)
        if (strcmp(name, kind_names[k]) == 0) {
            *kind = (ess_gen_kind)k;
            return 0;
        }
    return -1;
}

void ess_gen_params_default(ess_gen_kind kind, ess_gen_params *p)
{
    memset(p, 0, sizeof *p);
    p->kind = kind;
    p->size = kind == ESS_GEN_MENGER ? 243 : 256;
    p->level = ess_gen_menger_default_level(p->size);
    p->particles = ess_gen_nbody_default_particles(p->size);
    p->seed = 1;
    p->type = ESS_VOXEL_U8;
}

ess_status ess_gen_params_check(const ess_gen_params *p, ess_error *err)
{
    if ((unsigned)p->kind >= ESS_GEN_KIND_COUNT)
        return ess_fail(err, ESS_E_USAGE, "unknown generator kind %d", (int)p->kind);
    if (p->size < 1 || p->size > ESS_MAX_AXIS)
        return ess_fail(err, ESS_E_USAGE, "--size %u outside 1..%u", p->size, ESS_MAX_AXIS);
    if (p->type != ESS_VOXEL_U8 && p->type != ESS_VOXEL_F32)
        return ess_fail(err, ESS_E_USAGE, "--type must be uint8 or float32");
    if (p->kind == ESS_GEN_MENGER && p->level > ESS_GEN_MENGER_MAX_LEVEL)
        return ess_fail(err, ESS_E_USAGE, "--level %u outside 0..%u", p->level,
                        ESS_GEN_MENGER_MAX_LEVEL);
    if (p->kind == ESS_GEN_NBODY && (p->particles < 1 || p->particles > ESS_GEN_MAX_PARTICLES))
        return ess_fail(err, ESS_E_USAGE, "--particles %llu outside 1..%llu",
                        (unsigned long long)p->particles,
                        (unsigned long long)ESS_GEN_MAX_PARTICLES);
    return ESS_OK;
}

int ess_gen_stem(const ess_gen_params *p, char *buf, size_t cap)
{
    int len = snprintf(buf, cap, "%s_%ux%ux%u_%s", ess_gen_kind_name(p->kind), p->size, p->size,
                       p->size, type_file_name(p->type));
    return (len < 0 || (size_t)len >= cap) ? -1 : 0;
}

struct ess_gen {
    ess_gen_params p;
    ess_gen_nbody *nbody;
};

ess_status ess_gen_open(const ess_gen_params *p, ess_gen **out, ess_error *err)
{
    *out = NULL;
    ess_status st = ess_gen_params_check(p, err);
    if (st != ESS_OK) return st;
    ess_gen *g = calloc(1, sizeof *g);
    if (!g) return ess_fail(err, ESS_E_NOMEM, "gen: out of memory");
    g->p = *p;
    if (p->kind == ESS_GEN_NBODY) {
        st = ess_gen_nbody_create(p->size, p->particles, p->seed, &g->nbody, err);
        if (st != ESS_OK) {
            free(g);
            return st;
        }
    }
    *out = g;
    return ESS_OK;
}

ess_status ess_gen_slab(ess_gen *g, uint32_t z0, uint32_t nz, void *out, ess_error *err)
{
    const uint32_t n = g->p.size;
    if ((uint64_t)z0 + nz > n)
        return ess_fail(err, ESS_E_USAGE, "gen: planes %u..%llu outside the volume (0..%u)", z0,
                        (unsigned long long)z0 + nz - 1, n - 1);
    if (nz == 0) return ESS_OK;
    switch (g->p.kind) {
    case ESS_GEN_MENGER: return ess_gen_menger_slab(n, g->p.level, g->p.type, z0, nz, out, err);
    case ESS_GEN_SHELLS: return ess_gen_shells_slab(n, g->p.type, z0, nz, out, err);
    case ESS_GEN_NBODY: return ess_gen_nbody_slab(g->nbody, g->p.type, z0, nz, out, err);
    default: return ess_fail(err, ESS_E_INTERNAL, "gen: bad kind");
    }
}

void ess_gen_close(ess_gen *g)
{
    if (!g) return;
    ess_gen_nbody_destroy(g->nbody);
    free(g);
}

ess_status ess_gen_fill(const ess_gen_params *p, void *out, ess_error *err)
{
    ess_gen *g;
    ess_status st = ess_gen_open(p, &g, err);
    if (st != ESS_OK) return st;
    st = ess_gen_slab(g, 0, p->size, out, err);
    ess_gen_close(g);
    return st;
}

int ess_gen_nhdr_text(const ess_gen_params *p, const char *raw_name, char *buf, size_t cap)
{
    char what[160];
    switch (p->kind) {
    case ESS_GEN_MENGER: snprintf(what, sizeof what, "menger level %u", p->level); break;
    case ESS_GEN_NBODY:
        snprintf(what, sizeof what, "nbody particles %llu seed %llu",
                 (unsigned long long)p->particles, (unsigned long long)p->seed);
        break;
    default: snprintf(what, sizeof what, "%s", ess_gen_kind_name(p->kind)); break;
    }
    int len = snprintf(buf, cap,
                       "NRRD0004\n"
                       "content: essbench gen %s\n"
                       "type: %s\n"
                       "dimension: 3\n"
                       "sizes: %u %u %u\n"
                       "spacings: 1 1 1\n"
                       "endian: little\n"
                       "encoding: raw\n"
                       "data file: %s\n",
                       what, type_nrrd_name(p->type), p->size, p->size, p->size, raw_name);
    return (len < 0 || (size_t)len >= cap) ? -1 : 0;
}

/* mkdir -p: every missing component, tolerating ones that already exist. */
static ess_status make_dirs(const char *dir, ess_error *err)
{
    char path[4096];
    size_t len = strlen(dir);
    if (len == 0) return ESS_OK;
    if (len >= sizeof path) return ess_fail(err, ESS_E_INPUT, "output directory name too long");
    memcpy(path, dir, len + 1);
    for (size_t i = 1; i <= len; i++) {
        if (path[i] != '/' && path[i] != '\0') continue;
        char saved = path[i];
        path[i] = '\0';
        if (mkdir(path, 0777) != 0 && errno != EEXIST)
            return ess_fail(err, ESS_E_INPUT, "cannot create directory %s: %s", path,
                            strerror(errno));
        path[i] = saved;
    }
    struct stat sb;
    if (stat(dir, &sb) != 0 || !S_ISDIR(sb.st_mode))
        return ess_fail(err, ESS_E_INPUT, "%s is not a directory", dir);
    return ESS_OK;
}

/* One slab being written by a helper thread while the next is generated:
 * on a 2-core machine the page-cache copy of write(2) costs as much as the
 * generation, so overlapping them nearly halves the wall time. */
typedef struct slab_write {
    FILE *fp;
    const void *buf;
    size_t bytes;
    int error;   /* errno of a failed write, 0 if fine */
} slab_write;

static void *slab_write_run(void *arg)
{
    slab_write *w = arg;
    w->error = 0;
    if (fwrite(w->buf, 1, w->bytes, w->fp) != w->bytes) w->error = errno ? errno : EIO;
    return NULL;
}

/* About 64 MiB per slab: large writes, small memory, and enough planes per
 * slab to keep every thread busy. */
#define SLAB_BYTES (64u << 20)

ess_status ess_gen_write(const ess_gen_params *p, const char *dir, char *raw_path,
                         size_t raw_path_cap, ess_error *err)
{
    ess_status st = ess_gen_params_check(p, err);
    if (st != ESS_OK) return st;
    if (!dir || !*dir) dir = ".";
    st = make_dirs(dir, err);
    if (st != ESS_OK) return st;

    char stem[256], raw_name[300], path_raw[4096], path_nhdr[4096], header[1024];
    if (ess_gen_stem(p, stem, sizeof stem)) return ess_fail(err, ESS_E_INTERNAL, "gen: stem");
    snprintf(raw_name, sizeof raw_name, "%s.raw", stem);
    const char *sep = dir[strlen(dir) - 1] == '/' ? "" : "/";
    int l1 = snprintf(path_raw, sizeof path_raw, "%s%s%s.raw", dir, sep, stem);
    int l2 = snprintf(path_nhdr, sizeof path_nhdr, "%s%s%s.nhdr", dir, sep, stem);
    if (l1 < 0 || l2 < 0 || (size_t)l1 >= sizeof path_raw || (size_t)l2 >= sizeof path_nhdr)
        return ess_fail(err, ESS_E_INPUT, "output path in %s too long", dir);
    if (raw_path && (size_t)l1 >= raw_path_cap)
        return ess_fail(err, ESS_E_INTERNAL, "gen: raw_path buffer too small");
    if (ess_gen_nhdr_text(p, raw_name, header, sizeof header))
        return ess_fail(err, ESS_E_INTERNAL, "gen: header too long");

    const uint32_t n = p->size;
    const size_t plane_bytes = (size_t)n * n * type_size(p->type);
    uint32_t slab = (uint32_t)(SLAB_BYTES / plane_bytes);
    if (slab < 1) slab = 1;
    if (slab > n) slab = n;
    void *buf[2] = {malloc((size_t)slab * plane_bytes), malloc((size_t)slab * plane_bytes)};
    if (!buf[0] || !buf[1]) {
        free(buf[0]);
        free(buf[1]);
        return ess_fail(err, ESS_E_NOMEM, "gen: out of memory for two %u-plane slabs of %ux%u",
                        slab, n, n);
    }

    ess_gen *g = NULL;
    ess_outfile raw, nhdr;
    int raw_open = 0, nhdr_open = 0, writing = 0;
    pthread_t writer;
    slab_write job = {0};
    st = ess_gen_open(p, &g, err);
    if (st != ESS_OK) goto done;
    st = ess_outfile_begin(&raw, path_raw, 1, err);
    if (st != ESS_OK) goto done;
    raw_open = 1;
    for (uint32_t z0 = 0, k = 0; z0 < n; z0 += slab, k ^= 1) {
        uint32_t nz = n - z0 < slab ? n - z0 : slab;
        st = ess_gen_slab(g, z0, nz, buf[k], err);   /* while buf[k^1] is written */
        if (writing) {
            pthread_join(writer, NULL);
            writing = 0;
            if (job.error && st == ESS_OK)
                st = ess_fail(err, ESS_E_INPUT, "cannot write %s: %s", path_raw,
                              strerror(job.error));
        }
        if (st != ESS_OK) goto done;
        job = (slab_write){raw.fp, buf[k], (size_t)nz * plane_bytes, 0};
        if (pthread_create(&writer, NULL, slab_write_run, &job) == 0) {
            writing = 1;
        } else {
            slab_write_run(&job);   /* no thread: write inline */
            if (job.error) {
                st = ess_fail(err, ESS_E_INPUT, "cannot write %s: %s", path_raw,
                              strerror(job.error));
                goto done;
            }
        }
    }
    if (writing) {
        pthread_join(writer, NULL);
        writing = 0;
        if (job.error) {
            st = ess_fail(err, ESS_E_INPUT, "cannot write %s: %s", path_raw, strerror(job.error));
            goto done;
        }
    }
    st = ess_outfile_begin(&nhdr, path_nhdr, 1, err);
    if (st != ESS_OK) goto done;
    nhdr_open = 1;
    if (fputs(header, nhdr.fp) == EOF) {
        st = ess_fail(err, ESS_E_INPUT, "cannot write %s: %s", path_nhdr, strerror(errno));
        goto done;
    }
    /* The data first, then its header: a header never points at a missing
     * or partial data file. */
    raw_open = 0;
    st = ess_outfile_commit(&raw, err);
    if (st != ESS_OK) goto done;
    nhdr_open = 0;
    st = ess_outfile_commit(&nhdr, err);
    if (st != ESS_OK) goto done;
    if (raw_path) memcpy(raw_path, path_raw, (size_t)l1 + 1);

done:
    if (writing) pthread_join(writer, NULL);
    if (raw_open) ess_outfile_abort(&raw);
    if (nhdr_open) ess_outfile_abort(&nhdr);
    ess_gen_close(g);
    free(buf[0]);
    free(buf[1]);
    return st;
}
