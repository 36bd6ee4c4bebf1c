/* plot3d.h - PLOT3D whole-grid binary reader (XYZ + optional Q) and probe.
 *
 * Accepts big- or little-endian (auto-detected from the leading ints), with
 * or without Fortran record markers (4- or 8-byte), single or multi-block
 * (every block, or one chosen), float32 or float64, with or without IBLANK, and
 * trailing bytes after the last complete block.  Every size is checked
 * against the file length before anything large is allocated: a header can
 * not make the reader allocate more than the file could hold.
 *
 * Q files give the fields of PROTOCOL §5, derived with gamma = 1.4:
 *   density, momentum_x, momentum_y, momentum_z, energy (rho*e0),
 *   pressure = (gamma-1) * (energy - |m|^2 / (2 density)),
 *   velocity_magnitude = |m| / density.
 * Without a Q file the grid has no fields.
 * Callers: gridsrc.c (POST /v1/grids, inline grids), `cvrd info` and
 * `cvrd bench`, the tests and the test tool cvrt.
 */
#ifndef CVR_PLOT3D_H
#define CVR_PLOT3D_H

#include <stdint.h>
#include <stdio.h>

#include "blocks.h"
#include "grid.h"

enum { CVR_IBLANK_HONOR = 0, CVR_IBLANK_IGNORE = 1 };
#define CVR_PLOT3D_ALL_BLOCKS (-1)   /* opts.block of cvr_plot3d_load_blocks: every block */

typedef struct cvr_plot3d_opts {
    int     block;          /* block to read, default 0; CVR_PLOT3D_ALL_BLOCKS (load_blocks only) */
    int     iblank;         /* CVR_IBLANK_HONOR (default) or CVR_IBLANK_IGNORE */
    int64_t max_vertices;   /* 0 -> CVR_DEFAULT_MAX_VERTICES */
} cvr_plot3d_opts_t;

/* What a file holds, as `cvrd info` prints it. */
typedef struct cvr_plot3d_info {
    int      kind;            /* 'X' for an XYZ file, 'Q' for a Q file */
    int      big_endian;      /* 1 big, 0 little */
    int      record_markers;  /* 0 none, else marker width in bytes (4 or 8) */
    int      multiblock;      /* 1 if the file starts with a block count */
    int      nblocks;
    int32_t  dims[CVR_PLOT3D_MAX_BLOCKS][3]; /* first min(nblocks, MAX) blocks */
    int      precision;       /* 4 (float32) or 8 (float64) */
    int      has_iblank;      /* XYZ only */
    int64_t  iblank_pos, iblank_zero, iblank_neg;   /* counts over all blocks */
    double   q_header[4];     /* Q only: mach, alpha, re, time of block 0 */
    double   ranges[8][2];    /* XYZ: x,y,z;  Q: 5 arrays (rho, rhou, rhov, rhow, e) */
    int      nranges;
    int64_t  file_bytes;
    int64_t  trailing_bytes;  /* after the last complete block */
} cvr_plot3d_info_t;

/* Load block opts->block of xyz_path (and q_path when non-NULL) into an
 * owning grid.  Returns 0 and *out (caller frees with cvr_grid_destroy), or
 * a negative code (CVR_EIO, CVR_EFORMAT, CVR_ELIMIT, CVR_EINVAL) with a
 * one-line message naming the file, and *out untouched. */
int cvr_plot3d_load(const char *xyz_path, const char *q_path, const cvr_plot3d_opts_t *opts,
                    cvr_grid_t **out, cvr_err_t *err);

/* Same, from memory buffers (used by the fuzz test; names are for messages). */
int cvr_plot3d_load_mem(const void *xyz, size_t xyz_len, const char *xyz_name,
                        const void *q, size_t q_len, const char *q_name,
                        const cvr_plot3d_opts_t *opts, cvr_grid_t **out, cvr_err_t *err);

/* Load every block of the file pair (opts->block CVR_PLOT3D_ALL_BLOCKS) or
 * block opts->block alone, as a set of blocks with the same fields (a Q
 * file gives all blocks the fields above).  max_vertices bounds the blocks
 * loaded together; more than CVR_MAX_BLOCKS of them is CVR_ELIMIT.  The Q
 * file must have the XYZ file's block count and each block's dims.  Every
 * block's IBLANK is its own.  Returns 0 and *out (an owning set, caller
 * frees with cvr_blocks_free), or a code with *out untouched. */
int cvr_plot3d_load_blocks(const char *xyz_path, const char *q_path, const cvr_plot3d_opts_t *opts,
                           cvr_blocks_t *out, cvr_err_t *err);
/* Blocks want[0..nwant) of the file pair, in that order (opts->block is
 * not used; max_vertices bounds them together).  The files are mapped,
 * not read whole: only the chosen blocks' bytes (and the headers) are
 * read - a process loading its share of a large file (cvrd serve --mpi).
 * Returns as cvr_plot3d_load_blocks. */
int cvr_plot3d_load_chosen(const char *xyz_path, const char *q_path, const cvr_plot3d_opts_t *opts,
                           const int *want, int nwant, cvr_blocks_t *out, cvr_err_t *err);
int cvr_plot3d_load_blocks_mem(const void *xyz, size_t xyz_len, const char *xyz_name,
                               const void *q, size_t q_len, const char *q_name,
                               const cvr_plot3d_opts_t *opts, cvr_blocks_t *out, cvr_err_t *err);

/* Describe a file (XYZ or Q, detected).  Returns 0 or a negative code. */
int cvr_plot3d_probe(const char *path, cvr_plot3d_info_t *info, cvr_err_t *err);

/* Print `info` as `cvrd info` does (human-readable, several lines). */
void cvr_plot3d_print_info(FILE *f, const char *path, const cvr_plot3d_info_t *info);

#endif
