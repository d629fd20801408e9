/* A minimal streaming JSON writer for the stats file and the info/compare
 * outputs: keys in the order written, numbers that are not finite as null. */
#ifndef ESSBENCH_STATS_H
#define ESSBENCH_STATS_H

#include <stdint.h>
#include <stdio.h>

#define ESS_JSON_MAX_DEPTH 32

typedef struct ess_json {
    FILE *fp;
    int depth;
    int count[ESS_JSON_MAX_DEPTH];   /* members written at each level */
} ess_json;

void ess_json_init(ess_json *j, FILE *fp);
void ess_json_object_begin(ess_json *j, const char *key);  /* key NULL: top level or in an array */
void ess_json_object_end(ess_json *j);
void ess_json_array_begin(ess_json *j, const char *key);
void ess_json_array_end(ess_json *j);
void ess_json_string(ess_json *j, const char *key, const char *value);
void ess_json_number(ess_json *j, const char *key, double value);
void ess_json_uint(ess_json *j, const char *key, uint64_t value);
void ess_json_bool(ess_json *j, const char *key, int value);
void ess_json_null(ess_json *j, const char *key);

#endif
