/* commands.h - the cvrd subcommands, called by main.c only; each takes argv
 * starting at its own name and returns the process exit status (0 ok,
 * 1 failure, 2 usage).  Their option values go through opt.h. */
#ifndef CVRD_COMMANDS_H
#define CVRD_COMMANDS_H

int cvrd_cmd_serve(int argc, char **argv);   /* serve.c */
int cvrd_cmd_render(int argc, char **argv);  /* cmd_render.c */
int cvrd_cmd_info(int argc, char **argv);    /* cmd_info.c */
int cvrd_cmd_bench(int argc, char **argv);   /* bench.c */


#endif
