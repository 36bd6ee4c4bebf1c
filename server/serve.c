/* serve.c - placeholder while the subcommand is being built. */
#include <stdio.h>
#include "commands.h"
int cvrd_cmd_serve(int argc, char **argv) { (void)argc; (void)argv; fputs("cvrd serve: not built yet\n", stderr); return 2; }
