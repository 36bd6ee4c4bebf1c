/* request.h - the render request of PROTOCOL §5 (one schema for the HTTP
 * API and `cvrd render`), parsed from JSON with jansson into plain structs,
 * and resolved against a grid into renderer options.  Callers: api.c and
 * form.c (the HTTP forms), cmd_render.c; the array upload bodies of PUT
 * vertices / fields are parsed here too.
 *
 * Parsing checks everything that can be checked without the grid: types,
 * unknown keys (400), ranges and limits (cvr_limits.h), finite numbers,
 * sorted TF points, camera degeneracy where it is explicit.  Resolving
 * checks what needs the grid (field name, vertex count, default camera
 * from the bounds) and compiles the transfer function.
 */
#ifndef CVR_REQUEST_H
#define CVR_REQUEST_H

#include <jansson.h>
#include <stddef.h>
#include <stdint.h>

#include "camera.h"
#include "gridsrc.h"
#include "render.h"
#include "tf.h"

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
    double           sample_distance;             /* 0 = exact segment integrals (null/absent) */
    cvr_shading_t    shading;                     /* off; vtkVolumeProperty's coefficients */
    int              nsurfaces;
    cvr_surface_t    surfaces[CVR_MAX_SURFACES];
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

/* Fill *r with the defaults of PROTOCOL §5 (no allocation, no TF). */
void cvr_request_init(cvr_render_request_t *r);

/* Parse a render request.  Returns 0 and fills *out (free with
 * cvr_request_free), or a negative code with err->field naming the member
 * ("camera.position", "transfer_function.opacity_points[3]") and *out
 * freed/empty. */
int  cvr_request_parse(const char *json, size_t len, cvr_req_mode_t mode,
                       cvr_render_request_t *out, cvr_err_t *err);
/* Same, from an already parsed jansson object (the GET form builds one
 * from its query parameters, form.c). */
int  cvr_request_parse_value(const json_t *root, cvr_req_mode_t mode, cvr_render_request_t *out,
                             cvr_err_t *err);
void cvr_request_free(cvr_render_request_t *r);   /* NULL-safe, idempotent */

/* Resolve against grid g (its blocks): field index, camera (explicit, or
 * ResetCamera on g's bounds then azimuth/elevation/zoom), compile r->tf on
 * the field's range over all blocks, and fill *opts (opts->tf points into
 * r->tf).  With r->vertices (every block's, in block order), their count
 * must fit g (CVR_ESIZE) and g is taken with them applied:
 * the default camera frames their bounds, so resolving before the
 * vertices are published or copied gives the options of the result.
 * Returns 0 or a negative code (field unknown -> CVR_ENOTFOUND "field",
 * degenerate camera -> CVR_ECAMERA). */
int  cvr_request_resolve(cvr_render_request_t *r, const cvr_blocks_t *g, cvr_render_opts_t *opts,
                         cvr_err_t *err);

/* Parse an array upload body {"KEY": [numbers...]} (PUT vertices: KEY =
 * "vertices", PUT fields: "values") into float32.  Returns 0 and *out
 * (malloc'ed, caller frees) with *count numbers, or a negative code:
 * CVR_EJSON / CVR_ETYPE / CVR_EUNKNOWN / CVR_EMISSING / CVR_ENONFINITE. */
int  cvr_parse_array_body(const char *json, size_t len, const char *key, float **out,
                          int64_t *count, cvr_err_t *err);

#endif
