/* main.c - cvrd: the curvilinear volume rendering daemon and its tools.
 *
 *   cvrd serve   ...   the HTTP daemon (serve.c)
 *   cvrd render  ...   one image from a render request file (cmd_render.c)
 *   cvrd info    ...   what a PLOT3D file holds (cmd_info.c)
 *   cvrd bench   ...   the paper's benchmark tables (bench.c)
 */
#include <stdio.h>
#include <string.h>

#include "commands.h"

static void usage(FILE *f)
{
    fputs("usage: cvrd COMMAND [OPTIONS]\n"
          "\n"
          "Direct volume rendering of structured curvilinear grids by Hong & Kaufman ray\n"
          "casting.  As a daemon, cvrd keeps grids in POSIX shared memory and answers JSON\n"
          "render requests over HTTP with PNG images; offline it renders one request file,\n"
          "describes PLOT3D files and runs the paper's benchmark.\n"
          "\n"
          "Commands:\n"
          "  serve    run the HTTP daemon (default 127.0.0.1:8080, demo grids loaded)\n"
          "  render   render one request file: cvrd render REQUEST.json -o OUT.png\n"
          "  info     describe PLOT3D files: cvrd info FILE...\n"
          "  bench    the paper's benchmark tables on the NASA data sets\n"
          "  help     this text (also -h, --help)\n"
          "Run 'cvrd COMMAND --help' for the options of a command.\n"
          "\n"
          "Exit status:\n"
          "  0  success\n"
          "  1  failure (one line on stderr says why)\n"
          "  2  bad command line\n"
          "\n"
          "Example:\n"
          "  cvrd serve &\n"
          "  curl -o demo.png 'http://127.0.0.1:8080/v1/render?grid=demo'\n", f);
}

int main(int argc, char **argv)
{
    if (argc < 2) {
        usage(stderr);
        return 2;
    }
    const char *cmd = argv[1];
    if (!strcmp(cmd, "serve")) return cvrd_cmd_serve(argc - 1, argv + 1);
    if (!strcmp(cmd, "render")) return cvrd_cmd_render(argc - 1, argv + 1);
    if (!strcmp(cmd, "info")) return cvrd_cmd_info(argc - 1, argv + 1);
    if (!strcmp(cmd, "bench")) return cvrd_cmd_bench(argc - 1, argv + 1);
    if (!strcmp(cmd, "--help") || !strcmp(cmd, "-h") || !strcmp(cmd, "help")) {
        usage(stdout);
        return 0;
    }
    fprintf(stderr, "cvrd: unknown command '%s' (try 'cvrd --help')\n", cmd);
    return 2;
}
