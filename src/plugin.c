/* Backend plugins: libessbench-<name>.so found on ESSBENCH_PLUGIN_PATH or
 * next to the executable, opened RTLD_NOW|RTLD_LOCAL (so two plugins can't
 * clash on symbol names) and never closed (a CUDA runtime does not like being
 * unloaded, and the process is short-lived anyway). */
#include "essbench/plugin.h"

#include <dlfcn.h>
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

const char *const ess_plugin_names[ESS_PLUGIN_COUNT] = {"cuda", "omp"};

static int exe_dir(char *out, size_t len)
{
    char buf[PATH_MAX];
    ssize_t n = readlink("/proc/self/exe", buf, sizeof buf - 1);
    if (n <= 0) return -1;
    buf[n] = '\0';
    char *slash = strrchr(buf, '/');
    if (!slash) return -1;
    *slash = '\0';
    snprintf(out, len, "%s", buf);
    return 0;
}

/* Tries dir/libessbench-name.so; 0 with *handle set, or -1 with why. */
static int try_dir(const char *dir, const char *name, void **handle, char *path, size_t plen,
                   char *why, size_t wlen)
{
    snprintf(path, plen, "%s/libessbench-%s.so", dir, name);
    if (access(path, F_OK) != 0) return -1;
    *handle = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!*handle) {
        snprintf(why, wlen, "%s", dlerror());
        return -2;
    }
    return 0;
}

ess_status ess_plugin_load(const char *name, const ess_backend_v1 **be, char *where,
                           size_t where_len, ess_error *err)
{
    char path[PATH_MAX + 64], why[1024] = "";
    void *handle = NULL;
    int found = 0;
    const char *env = getenv("ESSBENCH_PLUGIN_PATH");
    if (env && *env) {
        char *dirs = strdup(env);
        if (!dirs) return ess_fail(err, ESS_E_NOMEM, "out of memory");
        for (char *save = NULL, *d = strtok_r(dirs, ":", &save); d && !found;
             d = strtok_r(NULL, ":", &save)) {
            int r = try_dir(d, name, &handle, path, sizeof path, why, sizeof why);
            if (r == 0) found = 1;
            else if (r == -2) { free(dirs); return ess_fail(err, ESS_E_BACKEND, "%s: cannot load %s: %s", name, path, why); }
        }
        free(dirs);
    }
    if (!found) {
        char dir[PATH_MAX];
        if (exe_dir(dir, sizeof dir) == 0) {
            int r = try_dir(dir, name, &handle, path, sizeof path, why, sizeof why);
            if (r == 0) found = 1;
            else if (r == -2) return ess_fail(err, ESS_E_BACKEND, "%s: cannot load %s: %s", name, path, why);
        }
    }
    if (!found)
        return ess_fail(err, ESS_E_BACKEND,
                        "%s: plugin libessbench-%s.so not found (next to the executable or on ESSBENCH_PLUGIN_PATH)",
                        name, name);
    const ess_backend_v1 *table = (const ess_backend_v1 *)dlsym(handle, ESS_BACKEND_SYMBOL);
    if (!table)
        return ess_fail(err, ESS_E_BACKEND, "%s: %s has no symbol %s", name, path, ESS_BACKEND_SYMBOL);
    if (table->abi_version != ESS_BACKEND_ABI_VERSION || table->struct_size < sizeof *table)
        return ess_fail(err, ESS_E_BACKEND, "%s: %s speaks ABI %u (size %u), essbench needs %u (size %zu)",
                        name, path, table->abi_version, table->struct_size, ESS_BACKEND_ABI_VERSION,
                        sizeof *table);
    if (where) snprintf(where, where_len, "%s", path);
    *be = table;
    return ESS_OK;
}

ess_status ess_plugin_select(const char *name, int device, const ess_backend_v1 **be,
                             ess_device_info *info, ess_error *err)
{
    if (strcmp(name, "auto") != 0) {
        ess_status st = ess_plugin_load(name, be, NULL, 0, err);
        if (st) return st;
        memset(info, 0, sizeof *info);
        (*be)->describe(device, info);
        if (!info->available)
            return ess_fail(err, ESS_E_BACKEND, "backend %s unavailable: %s", name, info->reason);
        return ESS_OK;
    }
    /* auto: the first plugin that is present and has a device. */
    char reasons[2048] = "";
    for (int i = 0; i < ESS_PLUGIN_COUNT; i++) {
        ess_error e;
        const ess_backend_v1 *cand;
        if (ess_plugin_load(ess_plugin_names[i], &cand, NULL, 0, &e) == ESS_OK) {
            memset(info, 0, sizeof *info);
            cand->describe(device, info);
            if (info->available) {
                *be = cand;
                return ESS_OK;
            }
            snprintf(e.msg, sizeof e.msg, "%s: %s", ess_plugin_names[i], info->reason);
        }
        size_t used = strlen(reasons);
        snprintf(reasons + used, sizeof reasons - used, "%s%s", used ? "; " : "", e.msg);
    }
    return ess_fail(err, ESS_E_BACKEND, "no backend available: %s", reasons);
}
