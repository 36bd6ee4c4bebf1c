/* gridsrc.h - where a grid comes from (PROTOCOL §5, §6): a PLOT3D file
 * pair (every block, or one), a built-in generator (optionally split into
 * blocks), empty dims + field names, or a list of these whose blocks make
 * one grid; parsed from the body of POST /v1/grids or the inline "grid" of
 * a `cvrd render` request, then loaded into an owning set of blocks.
 * Callers: api.c (POST /v1/grids), request.c (inline grids), cmd_render.c.
 * File paths go through confine.h; the size of any grid (all its blocks)
 * is bounded by max_vertices before it is allocated.
 */
#ifndef CVR_GRIDSRC_H
#define CVR_GRIDSRC_H

#include <jansson.h>
#include <limits.h>
#include <stddef.h>
#include <stdint.h>

#include "blocks.h"
#include "cvr_limits.h"
#include "gen.h"
#include "grid.h"
#include "plot3d.h"

typedef enum {
    CVR_GRIDSRC_NONE = 0,   /* absent */
    CVR_GRIDSRC_ID,         /* "grid": "bluntfin" */
    CVR_GRIDSRC_PLOT3D,     /* {"plot3d": {"xyz", "q", "block", "iblank"}} */
    CVR_GRIDSRC_GENERATOR,  /* {"generator": {"name", "dims", ..., "blocks"}} */
    CVR_GRIDSRC_EMPTY,      /* {"dims": [...], "fields": [...]} */
    CVR_GRIDSRC_BLOCKS,     /* {"blocks": [SOURCE, ...]}: their blocks, in order */
} cvr_gridsrc_kind_t;

typedef struct cvr_grid_source {
    cvr_gridsrc_kind_t kind;
    char           id[CVR_ID_MAX + 1];                          /* ID kind; also POST /v1/grids "id" */
    char           at[24];                                      /* member path prefix: "" or "blocks[3]." */
    char           xyz[CVR_PATH_LEN_MAX + 1], q[CVR_PATH_LEN_MAX + 1];  /* PLOT3D paths ("" = no q) */
    cvr_plot3d_opts_t p3d;                                      /* block (CVR_PLOT3D_ALL_BLOCKS), iblank */
    char           gen_name[32];
    cvr_gen_opts_t gen;                                         /* with blocks[3]: the split */
    int32_t        dims[3];                                     /* EMPTY kind */
    int            nfields;
    char           fields[CVR_MAX_FIELDS][CVR_FIELD_NAME_MAX];
    int            nparts;                                      /* BLOCKS kind: */
    struct cvr_grid_source *parts;                              /*   owned, cvr_grid_source_free */
} cvr_grid_source_t;

/* Parse the body of POST /v1/grids ({"id", plus one of plot3d / generator /
 * dims+fields / blocks}) into *src.  Returns 0 (free with
 * cvr_grid_source_free), or a negative code with *src empty. */
int cvr_grid_source_parse(const char *json, size_t len, cvr_grid_source_t *src, cvr_err_t *err);

/* Parse an inline source object {"plot3d": {...}}, {"generator": {...}} or
 * {"blocks": [...]} found at member path `prefix` ("grid").  Returns 0 or
 * a negative code; *src must be freed with cvr_grid_source_free either way. */
int cvr_grid_source_parse_inline(const json_t *o, const char *prefix, cvr_grid_source_t *src,
                                 cvr_err_t *err);

/* Frees the parts of a BLOCKS source and empties it.  NULL-safe. */
void cvr_grid_source_free(cvr_grid_source_t *src);

/* 1 if loading src reads files (a PLOT3D source, itself or among its parts). */
int cvr_grid_source_reads_files(const cvr_grid_source_t *src);

/* Load an inline source (PLOT3D, generator, empty or a list) into an owning
 * set of blocks (*out, caller frees with cvr_blocks_free).  PLOT3D paths
 * are relative to base_dir (NULL: the current directory) and confined to
 * it when `confine` is set (cvr_confine_path).  max_vertices (<= 0:
 * CVR_DEFAULT_MAX_VERTICES) bounds all blocks together.  The blocks of a
 * list must have the same fields (CVR_EINVAL, field "blocks[k]").  Returns
 * 0 or a negative code with *out empty. */
int cvr_grid_source_load(const cvr_grid_source_t *src, const char *base_dir, int confine,
                         int64_t max_vertices, cvr_blocks_t *out, cvr_err_t *err);

/* The PLOT3D files the blocks of a loaded source were read from, for a
 * process that reads its own blocks again (cvrd serve --mpi, MPI.md):
 * block b of the set is block block_in_file[b] of file[file_of[b]] (real
 * paths), or file_of[b] = -1 (a generator or an empty grid). */
typedef struct cvr_grid_file {
    char xyz[PATH_MAX], q[PATH_MAX];   /* q "": none */
    int  iblank;                       /* cvr_plot3d_opts_t.iblank */
} cvr_grid_file_t;
typedef struct cvr_grid_files {
    int              nblocks, nfiles;
    int              file_of[CVR_MAX_BLOCKS], block_in_file[CVR_MAX_BLOCKS];
    cvr_grid_file_t *file;             /* nfiles, owned: cvr_grid_files_free */
} cvr_grid_files_t;

/* cvr_grid_source_load, and where each block was read from into *files
 * (freed with cvr_grid_files_free, on failure too). */
int cvr_grid_source_load_files(const cvr_grid_source_t *src, const char *base_dir, int confine,
                               int64_t max_vertices, cvr_blocks_t *out, cvr_grid_files_t *files, cvr_err_t *err);
void cvr_grid_files_free(cvr_grid_files_t *files);   /* NULL-safe */

#endif
