/* gridsrc.h - where a grid comes from (PROTOCOL §5, §6): a PLOT3D file
 * pair, a built-in generator, or empty dims + field names; parsed from the
 * body of POST /v1/grids or the inline "grid" of a `cvrd render` request,
 * then loaded into an owning cvr_grid_t.  Callers: api.c (POST /v1/grids),
 * request.c (inline grids), cmd_render.c.  File paths go through
 * confine.h; the size of any grid is bounded by max_vertices before it is
 * allocated.
 */
#ifndef CVR_GRIDSRC_H
#define CVR_GRIDSRC_H

#include <jansson.h>
#include <stddef.h>
#include <stdint.h>

#include "cvr_limits.h"
#include "gen.h"
#include "grid.h"
#include "plot3d.h"

typedef enum {
    CVR_GRIDSRC_NONE = 0,   /* absent */
    CVR_GRIDSRC_ID,         /* "grid": "bluntfin" */
    CVR_GRIDSRC_PLOT3D,     /* {"plot3d": {"xyz", "q", "block", "iblank"}} */
    CVR_GRIDSRC_GENERATOR,  /* {"generator": {"name", "dims", ...}} */
    CVR_GRIDSRC_EMPTY,      /* POST /v1/grids {"dims": [...], "fields": [...]} */
} cvr_gridsrc_kind_t;

typedef struct cvr_grid_source {
    cvr_gridsrc_kind_t kind;
    char           id[CVR_ID_MAX + 1];                          /* ID kind; also POST /v1/grids "id" */
    char           xyz[CVR_PATH_LEN_MAX + 1], q[CVR_PATH_LEN_MAX + 1];  /* PLOT3D paths ("" = no q) */
    cvr_plot3d_opts_t p3d;                                      /* block, iblank */
    char           gen_name[32];
    cvr_gen_opts_t gen;
    int32_t        dims[3];                                     /* EMPTY kind */
    int            nfields;
    char           fields[CVR_MAX_FIELDS][CVR_FIELD_NAME_MAX];
} cvr_grid_source_t;

/* Parse the body of POST /v1/grids ({"id", plus one of plot3d / generator /
 * dims+fields}) into *src.  Returns 0, or a negative code with *src zeroed. */
int cvr_grid_source_parse(const char *json, size_t len, cvr_grid_source_t *src, cvr_err_t *err);

/* Parse an inline source object {"plot3d": {...}} or {"generator": {...}}
 * found at member path `prefix` ("grid").  Returns 0 or a negative code. */
int cvr_grid_source_parse_inline(const json_t *o, const char *prefix, cvr_grid_source_t *src,
                                 cvr_err_t *err);

/* Load an inline source (PLOT3D, generator or empty) into an owning grid
 * (*out, caller destroys).  PLOT3D paths are relative to base_dir (NULL:
 * the current directory) and confined to it when `confine` is set
 * (cvr_confine_path).  max_vertices (<= 0: CVR_DEFAULT_MAX_VERTICES) bounds
 * the grid.  Returns 0 or a negative code with *out untouched. */
int cvr_grid_source_load(const cvr_grid_source_t *src, const char *base_dir, int confine,
                         int64_t max_vertices, cvr_grid_t **out, cvr_err_t *err);

#endif
