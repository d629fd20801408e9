/* Detached NRRD headers (.nhdr): only what a raw little-endian 3D scalar
 * volume needs. Anything we cannot honour (compression, big endian, file
 * lists) is an error rather than a silently wrong volume. */
#include <ctype.h>
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>

#include "essbench/volume.h"
#include "volume_internal.h"

static char *trim(char *s)
{
    while (*s == ' ' || *s == '\t') s++;
    size_t n = strlen(s);
    while (n > 0 && (s[n - 1] == ' ' || s[n - 1] == '\t' || s[n - 1] == '\r' || s[n - 1] == '\n'))
        s[--n] = '\0';
    return s;
}

/* Next whitespace-separated token of *p, NUL-terminated in place; NULL at end. */
static char *next_token(char **p)
{
    char *s = *p;
    while (*s == ' ' || *s == '\t') s++;
    if (!*s) return NULL;
    char *t = s;
    while (*s && *s != ' ' && *s != '\t') s++;
    if (*s) *s++ = '\0';
    *p = s;
    return t;
}

/* One axis length: digits only, in [1, ESS_MAX_AXIS]. */
static int parse_axis(const char *s, uint64_t *out)
{
    uint64_t v = 0;
    if (!*s) return -1;
    for (; *s; s++) {
        if (*s < '0' || *s > '9') return -1;
        v = v * 10u + (uint64_t)(*s - '0');
        if (v > ESS_MAX_AXIS) return -1;
    }
    if (v < 1) return -1;
    *out = v;
    return 0;
}

static int parse_double(const char *s, double *out)
{
    char *end;
    errno = 0;
    double v = strtod(s, &end);
    if (end == s || *end != '\0' || errno == ERANGE) return -1;
    *out = v;
    return 0;
}

/* "(a,b,c)" with optional spaces, or "none"; returns the vector length
 * (1 for "none"), or a negative value when malformed. Advances *p. */
static double parse_direction(char **p)
{
    char *s = *p;
    while (*s == ' ' || *s == '\t') s++;
    if (strncasecmp(s, "none", 4) == 0) {
        *p = s + 4;
        return 1.0;
    }
    if (*s != '(') return -1.0;
    s++;
    double sum = 0.0;
    int comps = 0;
    for (;;) {
        char *end;
        errno = 0;
        double v = strtod(s, &end);
        if (end == s || errno == ERANGE || !isfinite(v)) return -1.0;
        sum += v * v;
        comps++;
        s = end;
        while (*s == ' ' || *s == '\t') s++;
        if (*s == ',') { s++; continue; }
        if (*s == ')') { s++; break; }
        return -1.0;
    }
    if (comps < 1 || comps > 3) return -1.0;
    *p = s;
    return sqrt(sum);
}

static ess_status set_data_file(const char *hpath, unsigned line, const char *value,
                                ess_nrrd_header *hdr, ess_error *err)
{
    if (strcmp(value, "LIST") == 0 || strncmp(value, "LIST ", 5) == 0 || strchr(value, '%'))
        return ess_fail(err, ESS_E_INPUT,
                        "%s:%u: multi-file 'data file' forms are not supported", hpath, line);
    if (!*value) return ess_fail(err, ESS_E_INPUT, "%s:%u: empty 'data file'", hpath, line);
    int n;
    const char *slash = strrchr(hpath, '/');
    if (value[0] == '/' || !slash)
        n = snprintf(hdr->data_file, sizeof hdr->data_file, "%s", value);
    else
        n = snprintf(hdr->data_file, sizeof hdr->data_file, "%.*s/%s", (int)(slash - hpath),
                     hpath, value);
    if (n < 0 || (size_t)n >= sizeof hdr->data_file)
        return ess_fail(err, ESS_E_INPUT, "%s:%u: data file path too long", hpath, line);
    hdr->have_data_file = 1;
    return ESS_OK;
}

static ess_status parse_field(const char *hpath, unsigned line, const char *field, char *value,
                              ess_nrrd_header *hdr, unsigned *big_line,
                              ess_error *err)
{
    if (strcasecmp(field, "dimension") == 0) {
        double d;
        if (parse_double(value, &d) != 0 || d != 3.0)
            return ess_fail(err, ESS_E_INPUT, "%s:%u: dimension '%s' unsupported (want 3)",
                            hpath, line, value);
    } else if (strcasecmp(field, "type") == 0) {
        if (ess_voxel_type_parse(value, &hdr->type) != 0)
            return ess_fail(err, ESS_E_INPUT, "%s:%u: unknown NRRD type '%s' (want uchar, "
                            "ushort, short, float or double)", hpath, line, value);
        hdr->have_type = 1;
    } else if (strcasecmp(field, "sizes") == 0) {
        char *p = value, *t;
        int n = 0;
        while ((t = next_token(&p)) != NULL) {
            uint64_t d;
            if (n >= 3 || parse_axis(t, &d) != 0)
                return ess_fail(err, ESS_E_INPUT, "%s:%u: bad sizes '%s' (want 3 axes in [1, %u])",
                                hpath, line, value, ESS_MAX_AXIS);
            hdr->dims[n++] = d;
        }
        if (n != 3)
            return ess_fail(err, ESS_E_INPUT, "%s:%u: sizes has %d axes, want 3", hpath, line, n);
        hdr->have_dims = 1;
    } else if (strcasecmp(field, "endian") == 0) {
        if (strcasecmp(value, "big") == 0) *big_line = line;
        else if (strcasecmp(value, "little") != 0)
            return ess_fail(err, ESS_E_INPUT, "%s:%u: bad endian '%s'", hpath, line, value);
    } else if (strcasecmp(field, "encoding") == 0) {
        if (strcasecmp(value, "raw") != 0)
            return ess_fail(err, ESS_E_INPUT,
                            "%s:%u: encoding '%s' is not supported (only raw)", hpath, line, value);
    } else if (strcasecmp(field, "spacings") == 0) {
        char *p = value, *t;
        int n = 0;
        while ((t = next_token(&p)) != NULL) {
            double v;
            if (n >= 3 || parse_double(t, &v) != 0 || !(v > 0.0) || !isfinite(v))
                return ess_fail(err, ESS_E_INPUT,
                                "%s:%u: bad spacings '%s' (want 3 positive numbers)", hpath, line,
                                value);
            hdr->spacing[n++] = v;
        }
        if (n != 3)
            return ess_fail(err, ESS_E_INPUT, "%s:%u: spacings has %d values, want 3", hpath,
                            line, n);
        hdr->have_spacing = 1;
    } else if (strcasecmp(field, "space directions") == 0) {
        char *p = value;
        int n = 0;
        for (;;) {
            while (*p == ' ' || *p == '\t') p++;
            if (!*p) break;
            double len = parse_direction(&p);
            if (n >= 3 || !(len > 0.0) || !isfinite(len))
                return ess_fail(err, ESS_E_INPUT,
                                "%s:%u: bad space directions '%s' (want 3 non-zero vectors)",
                                hpath, line, value);
            hdr->spacing[n++] = len;
        }
        if (n != 3)
            return ess_fail(err, ESS_E_INPUT, "%s:%u: space directions has %d vectors, want 3",
                            hpath, line, n);
        hdr->have_spacing = 1;
    } else if (strcasecmp(field, "data file") == 0 || strcasecmp(field, "datafile") == 0) {
        return set_data_file(hpath, line, value, hdr, err);
    } else if (strcasecmp(field, "byte skip") == 0 || strcasecmp(field, "byteskip") == 0) {
        double v;
        if (parse_double(value, &v) != 0 || v != floor(v) || v < -1.0 || v > 1e15)
            return ess_fail(err, ESS_E_INPUT, "%s:%u: bad byte skip '%s'", hpath, line, value);
        hdr->byte_skip = (int64_t)v;
    } else if (strcasecmp(field, "line skip") == 0 || strcasecmp(field, "lineskip") == 0) {
        double v;
        if (parse_double(value, &v) != 0 || v != 0.0)
            return ess_fail(err, ESS_E_INPUT, "%s:%u: line skip '%s' is not supported", hpath,
                            line, value);
    }
    /* Other fields (content, space, kinds, centers, space origin, ...) do
     * not change how the samples are read. */
    return ESS_OK;
}

ess_status ess_nrrd_read(const char *path, ess_nrrd_header *hdr, ess_error *err)
{
    memset(hdr, 0, sizeof *hdr);
    FILE *f = fopen(path, "rb");
    if (!f) return ess_fail(err, ESS_E_INPUT, "cannot open '%s': %s", path, strerror(errno));

    char *buf = NULL;
    size_t cap = 0;
    ssize_t got;
    unsigned line = 0, big_line = 0;
    ess_status st = ESS_OK;
    while ((got = getline(&buf, &cap, f)) >= 0) {
        line++;
        if (memchr(buf, '\0', (size_t)got)) {
            st = ess_fail(err, ESS_E_INPUT, "%s:%u: NUL byte in header", path, line);
            break;
        }
        char *s = trim(buf);
        if (line == 1) {
            /* The magic is NRRD000<version>. */
            if (strncmp(s, "NRRD000", 7) != 0 || !isdigit((unsigned char)s[7]) || s[8] != '\0') {
                st = ess_fail(err, ESS_E_INPUT, "%s:1: not a NRRD header (want 'NRRD000N', "
                              "found '%.40s')", path, s);
                break;
            }
            continue;
        }
        if (*s == '\0') break;   /* a blank line ends the header */
        if (*s == '#') continue;
        char *colon = strchr(s, ':');
        if (!colon || colon == s) {
            st = ess_fail(err, ESS_E_INPUT, "%s:%u: malformed line '%.60s' (want 'field: value')",
                          path, line, s);
            break;
        }
        if (colon[1] == '=') continue;   /* key:=value pairs carry no layout */
        *colon = '\0';
        char *field = trim(s);
        char *value = trim(colon + 1);
        if ((st = parse_field(path, line, field, value, hdr, &big_line, err)) != ESS_OK)
            break;
    }
    if (st == ESS_OK && ferror(f))
        st = ess_fail(err, ESS_E_INPUT, "cannot read '%s': %s", path, strerror(errno));
    if (st == ESS_OK && line == 0)
        st = ess_fail(err, ESS_E_INPUT, "%s:1: empty file, not a NRRD header", path);
    /* Endianness does not matter for one-byte samples, so only reject big
     * endian where it would change the values. */
    if (st == ESS_OK && big_line && !(hdr->have_type && ess_voxel_size(hdr->type) == 1))
        st = ess_fail(err, ESS_E_INPUT, "%s:%u: big-endian data are not supported", path,
                      big_line);
    free(buf);
    fclose(f);
    return st;
}
