/* cmd_info.c - placeholder while the subcommand is being built. */
#include <stdio.h>
#include "commands.h"
int cvrd_cmd_info(int argc, char **argv) { (void)argc; (void)argv; fputs("cvrd info: not built yet\n", stderr); return 2; }
