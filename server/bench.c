/* bench.c - placeholder while the subcommand is being built. */
#include <stdio.h>
#include "commands.h"
int cvrd_cmd_bench(int argc, char **argv) { (void)argc; (void)argv; fputs("cvrd bench: not built yet\n", stderr); return 2; }
