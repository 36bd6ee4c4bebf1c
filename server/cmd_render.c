/* cmd_render.c - placeholder while the subcommand is being built. */
#include <stdio.h>
#include "commands.h"
int cvrd_cmd_render(int argc, char **argv) { (void)argc; (void)argv; fputs("cvrd render: not built yet\n", stderr); return 2; }
