/* essbench: subcommand dispatch. The only place a status becomes an exit code. */
#include <stdio.h>
#include <string.h>

#include "commands.h"

static const char *const usage =
    "usage: essbench <command> [options]\n"
    "\n"
    "Builds empty-space-skipping structures for a volume and a transfer function,\n"
    "renders a rotating orthographic orbit and reports build time, tree statistics,\n"
    "frame rate and images.\n"
    "\n"
    "commands:\n"
    "  run       build a structure and render an orbit (essbench run --help)\n"
    "  info      volume facts and occupancy under a transfer function, as JSON\n"
    "  gen       generate a synthetic volume (menger, nbody, shells)\n"
    "  compare   difference of two images (PNG or EXR), as JSON\n"
    "  backends  list the backend plugins found and whether they can run\n"
    "\n"
    "  --help, --version\n"
    "\n"
    "exit codes: 0 ok, 1 usage, 2 bad input, 3 backend unavailable, 4 out of memory,\n"
    "5 internal error\n";

int main(int argc, char **argv)
{
    if (argc < 2) {
        fputs(usage, stderr);
        return 1;
    }
    const char *cmd = argv[1];
    if (!strcmp(cmd, "--help") || !strcmp(cmd, "-h") || !strcmp(cmd, "help")) {
        fputs(usage, stdout);
        return 0;
    }
    if (!strcmp(cmd, "--version")) {
        printf("essbench %s\n", ESS_VERSION);
        return 0;
    }
    /* Each subcommand sees argv from its own name on, as getopt expects. */
    if (!strcmp(cmd, "run")) return ess_cmd_run(argc - 1, argv + 1);
    if (!strcmp(cmd, "info")) return ess_cmd_info(argc - 1, argv + 1);
    if (!strcmp(cmd, "gen")) return ess_cmd_gen(argc - 1, argv + 1);
    if (!strcmp(cmd, "compare")) return ess_cmd_compare(argc - 1, argv + 1);
    if (!strcmp(cmd, "backends")) return ess_cmd_backends(argc - 1, argv + 1);
    fprintf(stderr, "essbench: unknown command '%s' (see 'essbench --help')\n", cmd);
    return 1;
}
