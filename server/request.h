/* request.h - the render request of PROTOCOL §5 (one schema for the HTTP
 * API and `cvrd render`), parsed from JSON with jansson into plain structs,
 * and resolved against a grid into renderer options.
 *
 * Parsing checks everything that can be checked without the grid: types,
 * unknown keys (400), ranges (width/height 1..8192, product <= 16M), finite
 * numbers, sorted TF points, camera degeneracy where it is explicit.
 * Resolving checks what needs the grid (field name, vertex count, default
 * camera from the bounds) and compiles the transfer function.
 */
#ifndef CVR_REQUEST_H
#define CVR_REQUEST_H

#include <stddef.h>
#include <stdint.h>

#include "camera.h"
#include "gen.h"
#include "grid.h"
#include "plot3d.h"
#include "render.h"
#include "tf.h"

#define CVR_ID_MAX 64   /* grid ids: 1..64 chars of [A-Za-z0-9_.-] (PROTOCOL §6) */

struct json_t;          /* jansson */

typedef enum {
    CVR_GRIDSRC_NONE = 0,   /* absent */
    CVR_GRIDSRC_ID,         /* "grid": "bluntfin" */
    CVR_GRIDSRC_PLOT3D,     /* {"plot3d": {"xyz", "q", "block", "iblank"}} */
    CVR_GRIDSRC_GENERATOR,  /* {"generator": {"name", "dims", ...}} */
    CVR_GRIDSRC_EMPTY,      /* POST /v1/grids {"dims": [...], "fields": [...]} */
} cvr_gridsrc_kind_t;

typedef struct cvr_grid_source {
    cvr_gridsrc_kind_t kind;
    char           id[65];                  /* ID kind; also POST /v1/grids "id" */
    char           xyz[1024], q[1024];      /* PLOT3D paths as given ("" = no q) */
    cvr_plot3d_opts_t p3d;                  /* block, iblank */
    char           gen_name[32];
    cvr_gen_opts_t gen;
    int32_t        dims[3];                 /* EMPTY kind */
    int            nfields;
    char           fields[CVR_MAX_FIELDS][CVR_FIELD_NAME_MAX];
} cvr_grid_source_t;

typedef struct cvr_camera_req {
    int    given;                          /* a "camera" object was present */
    int    has_position, has_focal_point, has_view_up, has_view_angle;
    int    has_parallel, has_parallel_scale, has_azimuth, has_elevation, has_zoom;
    double position[3], focal_point[3], view_up[3];
    double view_angle, parallel_scale, azimuth, elevation, zoom;
    int    parallel;
} cvr_camera_req_t;

typedef struct cvr_render_request {
    cvr_grid_source_t grid;
    char             field[CVR_FIELD_NAME_MAX];   /* "" -> the grid's first field */
    int              width, height;               /* default 512 x 512 */
    cvr_camera_req_t camera;
    cvr_tf_t        *tf;                          /* owned; spec parsed, compiled by resolve */
    float            background[4];               /* default 0 0 0 0 */
    double           early_termination;           /* default 0.99 */
    double           sample_distance;             /* 0 = whole segments (null/absent) */
    float           *vertices;                    /* owned, NULL if absent */
    int64_t          n_vertex_floats;             /* 3 * vertex count */
    int              png_compression;             /* 0..9, default 1 */
    int              tile_size;                   /* default 32 */
    int              tf_compiled;                 /* resolve compiled r->tf for tf_range */
    float            tf_range[2];                 /* (a second resolve on the same range skips it) */
} cvr_render_request_t;

/* Where the "grid" member may appear and what it must be. */
typedef enum {
    CVR_REQ_INLINE = 0,   /* cvrd render: grid must be an inline source object */
    CVR_REQ_BY_ID,        /* POST /v1/render: grid must be an id string */
    CVR_REQ_NO_GRID,      /* POST /v1/grids/{id}/render: grid must be absent */
} cvr_req_mode_t;

/* Parse a render request.  Returns 0 and fills *out (free with
 * cvr_request_free), or a negative code with err->field naming the member
 * ("camera.position", "transfer_function.opacity_points[3]") and *out
 * freed/empty. */
int  cvr_request_parse(const char *json, size_t len, cvr_req_mode_t mode,
                       cvr_render_request_t *out, cvr_err_t *err);
void cvr_request_free(cvr_render_request_t *r);   /* NULL-safe, idempotent */

/* Same, from an already parsed jansson object (the GET render form builds
 * one from its query parameters). */
int  cvr_request_parse_value(const struct json_t *root, cvr_req_mode_t mode,
                             cvr_render_request_t *out, cvr_err_t *err);

/* Parse an array upload body {"KEY": [numbers...]} (PUT vertices: KEY =
 * "vertices", PUT fields: "values") into float32.  Returns 0 and *out
 * (malloc'ed, caller frees) with *count numbers, or a negative code:
 * CVR_EJSON / CVR_ETYPE / CVR_EUNKNOWN / CVR_EMISSING / CVR_ENONFINITE. */
int  cvr_parse_array_body(const char *json, size_t len, const char *key, float **out,
                          int64_t *count, cvr_err_t *err);

/* Fill *r with the defaults of PROTOCOL §5 (no allocation, no TF). */
void cvr_request_init(cvr_render_request_t *r);

/* 0 if `id` is a valid grid id (1..64 of [A-Za-z0-9_.-]), else CVR_EINVAL
 * naming `field`.  Field names use the same characters, 1..31 long. */
int  cvr_request_check_id(const char *id, const char *field, cvr_err_t *err);
int  cvr_request_check_field_name(const char *name, const char *field, cvr_err_t *err);

/* Parse the body of POST /v1/grids ({"id", plus one of plot3d / generator /
 * dims+fields}) into *src.  Returns 0 or a negative code. */
int  cvr_grid_source_parse(const char *json, size_t len, cvr_grid_source_t *src, cvr_err_t *err);

/* Load an inline source (PLOT3D or generator) into an owning grid.  PLOT3D
 * paths are relative to base_dir (NULL: the current directory); when
 * `confine` is set, a path whose resolved form (symlinks included) leaves
 * base_dir is CVR_EFORBIDDEN.  max_vertices bounds the grid. */
int  cvr_grid_source_load(const cvr_grid_source_t *src, const char *base_dir, int confine,
                          int64_t max_vertices, cvr_grid_t **out, cvr_err_t *err);

/* Resolve against grid g: field index, camera (explicit, or ResetCamera on
 * g's bounds then azimuth/elevation/zoom), compile r->tf on the field's
 * range, and fill *opts (opts->tf points into r->tf).  Checks the vertex
 * count of r->vertices against g.  Returns 0 or a negative code (field
 * unknown -> CVR_ENOTFOUND "field", degenerate camera -> CVR_ECAMERA). */
int  cvr_request_resolve(cvr_render_request_t *r, const cvr_grid_t *g, cvr_render_opts_t *opts,
                         cvr_err_t *err);

#endif
