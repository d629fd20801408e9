/* The subcommands; each returns the process exit code (an ess_status). */
#ifndef ESSBENCH_COMMANDS_H
#define ESSBENCH_COMMANDS_H

int ess_cmd_run(int argc, char **argv);
int ess_cmd_info(int argc, char **argv);
int ess_cmd_gen(int argc, char **argv);
int ess_cmd_compare(int argc, char **argv);
int ess_cmd_backends(int argc, char **argv);

#endif
