/* cmd_info.c - `cvrd info FILE...`: what each PLOT3D file holds.
 *
 * Each file is probed on its own (XYZ or Q is detected, as are byte order,
 * record markers, blocks, precision and IBLANK) and described on stdout, a
 * blank line between files.  A file that cannot be read gives one line
 * `cvrd info: <message>` on stderr and the others are still described; the
 * exit status is 0 only if every file was read, 1 otherwise, 2 for usage.
 */
#include <stdio.h>
#include <string.h>

#include "commands.h"
#include "plot3d.h"

static void usage(FILE *f)
{
    fputs("usage: cvrd info FILE...\n"
          "\n"
          "Describe PLOT3D whole-grid binary files (XYZ or Q, detected): dims of every\n"
          "block, byte order, record markers, precision, IBLANK counts, the Q header\n"
          "(mach, alpha, re, time), value ranges, file size and trailing bytes.  Each\n"
          "file is probed on its own; one that cannot be read gives one line on stderr\n"
          "and the others are still described.  No options but -h, --help.\n"
          "\n"
          "Exit status:\n"
          "  0  every file was read\n"
          "  1  a file could not be read or is not PLOT3D\n"
          "  2  bad command line (no FILE)\n"
          "\n"
          "Example:\n"
          "  cvrd info bluntfin/bluntfinxyz.bin bluntfin/bluntfinq.bin\n", f);
}

/* argv[i] is a file operand (not an option) given that options end at "--". */
static int is_file(char **argv, int i, int *opts_done)
{
    if (*opts_done) return 1;
    if (!strcmp(argv[i], "--")) {
        *opts_done = 1;
        return 0;
    }
    return argv[i][0] != '-' || argv[i][1] == '\0';
}

int cvrd_cmd_info(int argc, char **argv)
{
    int nfiles = 0, opts_done = 0;
    for (int i = 1; i < argc; i++) {
        if (is_file(argv, i, &opts_done)) {
            nfiles++;
        } else if (!strcmp(argv[i], "--help") || !strcmp(argv[i], "-h")) {
            usage(stdout);
            return 0;
        } else if (strcmp(argv[i], "--")) {
            fprintf(stderr, "cvrd info: unknown option '%s' (try 'cvrd info --help')\n", argv[i]);
            return 2;
        }
    }
    if (nfiles == 0) {
        fputs("cvrd info: no file given (usage: cvrd info FILE...)\n", stderr);
        return 2;
    }
    /* 50 KB of block dims: keep it off the stack. */
    static cvr_plot3d_info_t info;
    int status = 0, printed = 0;
    opts_done = 0;
    for (int i = 1; i < argc; i++) {
        if (!is_file(argv, i, &opts_done)) continue;
        cvr_err_t err;
        cvr_err_clear(&err);
        if (cvr_plot3d_probe(argv[i], &info, &err)) {
            fflush(stdout);
            fprintf(stderr, "cvrd info: %s\n", err.msg);
            status = 1;
            continue;
        }
        if (printed++) fputc('\n', stdout);
        cvr_plot3d_print_info(stdout, argv[i], &info);
    }
    if (fflush(stdout) != 0) {
        fputs("cvrd info: cannot write to stdout\n", stderr);
        return 1;
    }
    return status;
}
