/* commands.h - the cvrd subcommands; each takes argv starting at its own
 * name and returns the process exit status (0 ok, 1 failure, 2 usage). */
#ifndef CVRD_COMMANDS_H
#define CVRD_COMMANDS_H

int cvrd_cmd_serve(int argc, char **argv);   /* serve.c */
int cvrd_cmd_render(int argc, char **argv);  /* cmd_render.c */
int cvrd_cmd_info(int argc, char **argv);    /* cmd_info.c */
int cvrd_cmd_bench(int argc, char **argv);   /* bench.c */


/* Option values (main.c).  cvrd_parse_ll: a whole decimal number in lo..hi,
 * 0 and *out, or -1.  cvrd_opt_int: the same for option opt of command cmd,
 * printing "cvrd CMD: OPT needs a number in LO..HI, got 'S'" on error. */
int cvrd_parse_ll(const char *s, long long lo, long long hi, long long *out);
int cvrd_opt_int(const char *cmd, const char *opt, const char *s, int lo, int hi, int *out);

#endif
