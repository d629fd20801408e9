/* essbench backends: every known plugin, where it was found, and whether it
 * can run here (and why not). */
#include <stdio.h>
#include <string.h>

#include "cli.h"
#include "commands.h"
#include "essbench/plugin.h"

int ess_cmd_backends(int argc, char **argv)
{
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--help") || !strcmp(argv[i], "-h")) {
            puts("usage: essbench backends\n\n"
                 "Lists each backend plugin (cuda, omp) as\n"
                 "  NAME: available: DEVICE (PATH)   or   NAME: unavailable: REASON\n"
                 "Plugins are searched on ESSBENCH_PLUGIN_PATH (colon-separated), then next to\n"
                 "the executable. Exit 0 when at least one backend is available, else 3.");
            return 0;
        }
        return ess_usage_error("backends", "unexpected argument '%s'", argv[i]);
    }
    int any = 0;
    for (int i = 0; i < ESS_PLUGIN_COUNT; i++) {
        const ess_backend_v1 *be;
        ess_error err;
        char where[4200];
        if (ess_plugin_load(ess_plugin_names[i], &be, where, sizeof where, &err) != ESS_OK) {
            printf("%s: unavailable: %s\n", ess_plugin_names[i], err.msg);
            continue;
        }
        ess_device_info info;
        memset(&info, 0, sizeof info);
        be->describe(0, &info);
        if (info.available) {
            printf("%s: available: %s (%s)\n", ess_plugin_names[i], info.name, where);
            any = 1;
        } else {
            printf("%s: unavailable: %s (%s)\n", ess_plugin_names[i], info.reason, where);
        }
    }
    return any ? 0 : 3;
}
