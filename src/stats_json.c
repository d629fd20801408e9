/* Streaming JSON: two-space indentation, strings escaped, non-finite
 * numbers written as null so the output always parses. */
#include <math.h>

#include "essbench/stats.h"

void ess_json_init(ess_json *j, FILE *fp)
{
    j->fp = fp;
    j->depth = 0;
    j->count[0] = 0;
}

static void put_string(FILE *fp, const char *s)
{
    fputc('"', fp);
    for (const unsigned char *p = (const unsigned char *)s; *p; p++) {
        switch (*p) {
        case '"': fputs("\\\"", fp); break;
        case '\\': fputs("\\\\", fp); break;
        case '\n': fputs("\\n", fp); break;
        case '\t': fputs("\\t", fp); break;
        case '\r': fputs("\\r", fp); break;
        default:
            if (*p < 0x20) fprintf(fp, "\\u%04x", *p);
            else fputc(*p, fp);
        }
    }
    fputc('"', fp);
}

/* Comma, newline and indentation before a member, then its key. */
static void member(ess_json *j, const char *key)
{
    if (j->depth > 0) {
        fputs(j->count[j->depth] ? ",\n" : "\n", j->fp);
        for (int i = 0; i < j->depth; i++) fputs("  ", j->fp);
    }
    j->count[j->depth]++;
    if (key) {
        put_string(j->fp, key);
        fputs(": ", j->fp);
    }
}

static void open_scope(ess_json *j, const char *key, char ch)
{
    member(j, key);
    fputc(ch, j->fp);
    if (j->depth + 1 < ESS_JSON_MAX_DEPTH) j->depth++;
    j->count[j->depth] = 0;
}

static void close_scope(ess_json *j, char ch)
{
    int had = j->count[j->depth];
    if (j->depth > 0) j->depth--;
    if (had) {
        fputc('\n', j->fp);
        for (int i = 0; i < j->depth; i++) fputs("  ", j->fp);
    }
    fputc(ch, j->fp);
    if (j->depth == 0) fputc('\n', j->fp);
}

void ess_json_object_begin(ess_json *j, const char *key) { open_scope(j, key, '{'); }
void ess_json_object_end(ess_json *j) { close_scope(j, '}'); }
void ess_json_array_begin(ess_json *j, const char *key) { open_scope(j, key, '['); }
void ess_json_array_end(ess_json *j) { close_scope(j, ']'); }

void ess_json_string(ess_json *j, const char *key, const char *value)
{
    member(j, key);
    put_string(j->fp, value ? value : "");
}

void ess_json_number(ess_json *j, const char *key, double value)
{
    member(j, key);
    if (isfinite(value)) fprintf(j->fp, "%.9g", value);
    else fputs("null", j->fp);
}

void ess_json_uint(ess_json *j, const char *key, uint64_t value)
{
    member(j, key);
    fprintf(j->fp, "%llu", (unsigned long long)value);
}

void ess_json_bool(ess_json *j, const char *key, int value)
{
    member(j, key);
    fputs(value ? "true" : "false", j->fp);
}

void ess_json_null(ess_json *j, const char *key)
{
    member(j, key);
    fputs("null", j->fp);
}
