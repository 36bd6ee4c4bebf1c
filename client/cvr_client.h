/* cvr_client.h - libcvrclient, the public API a simulator or tool links to
 * drive a cvrd daemon from C (PROTOCOL-v1 §5-7): grids, uploads and renders
 * over HTTP, and (bottom) the shared-memory writer of a co-located
 * simulator.  One cvr_client_t owns one libcurl handle (keep-alive across
 * calls) and is not thread-safe: one per thread.  Every call returns 0 or a
 * negative CVR_E* code (proto/cvr_error.h) and fills the caller's
 * cvr_client_error_t: HTTP status and the daemon's code, message and field,
 * or a local message (CVR_EIO, status 0, when the daemon cannot be reached).
 * Outputs are untouched on failure unless stated.  Arrays travel as
 * little-endian float32, vertex order i fastest, positions xyz interleaved.
 */
#ifndef CVR_CLIENT_H
#define CVR_CLIENT_H

#include <stddef.h>
#include <stdint.h>

#include "cvr_error.h"    /* CVR_E* codes, cvr_strerror(), cvr_errname() */
#include "cvr_limits.h"   /* CVR_MAX_FIELDS, CVR_FIELD_NAME_MAX, CVR_ID_MAX */

#ifdef __cplusplus
extern "C" {
#endif

#define CVR_CLIENT_MAX_FIELDS   CVR_MAX_FIELDS
#define CVR_CLIENT_NAME_MAX     CVR_FIELD_NAME_MAX   /* field names, including the NUL */
#define CVR_CLIENT_ID_MAX       (CVR_ID_MAX + 1)     /* grid ids, including the NUL */
#define CVR_CLIENT_DEFAULT_URL  "http://127.0.0.1:8080"
#define CVR_CLIENT_DEFAULT_SHM_PREFIX "/cvrd-"

typedef struct cvr_client_error {
    int  code;          /* CVR_E*; 0 when no error */
    int  http_status;   /* 0 when no HTTP response was received */
    char name[48];      /* the server's JSON "code" ("size_mismatch"), else cvr_errname(code) */
    char field[128];    /* the server's "field" (input at fault), or "" */
    char message[512];  /* the server's "message", or a local one */
} cvr_client_error_t;

typedef struct cvr_client cvr_client_t;

/* ---- connection ------------------------------------------------------- */

/* base_url: "http://127.0.0.1:8080" (NULL: $CVR_SERVER, else the default;
 * a trailing '/' is ignored).  token: Bearer token or NULL.  Nothing is
 * sent yet.  Returns 0 and *out (free with cvr_client_destroy). */
int  cvr_client_create(const char *base_url, const char *token, cvr_client_t **out,
                       cvr_client_error_t *err);
void cvr_client_destroy(cvr_client_t *c);            /* NULL is a no-op */
const char *cvr_client_base_url(const cvr_client_t *c);
/* Whole-request timeout in ms (default 120000; 0 = none). */
void cvr_client_set_timeout(cvr_client_t *c, long ms);
/* Resend a request the daemon refused with 503 (overloaded) up to n times,
 * each after its Retry-After (1..5 s).  Default 0: the 503 is returned. */
void cvr_client_set_retries(cvr_client_t *c, int n);
/* Number of TCP connections curl opened so far (1 when keep-alive works). */
long cvr_client_connections(const cvr_client_t *c);

/* GET /healthz: 0 when the daemon answers {"status":"ok"}. */
int  cvr_client_health(cvr_client_t *c, cvr_client_error_t *err);

/* ---- grids ------------------------------------------------------------ */

typedef struct cvr_grid_info {
    char     id[CVR_CLIENT_ID_MAX];
    int32_t  dims[3];                              /* the grid's; block 0's when it has several */
    int64_t  n_vertices;                           /* ni*nj*nk; all blocks' together */
    int      nfields;
    char     fields[CVR_CLIENT_MAX_FIELDS][CVR_CLIENT_NAME_MAX];
    double   field_ranges[CVR_CLIENT_MAX_FIELDS][2];  /* [lo, hi]; 0,0 if not sent */
    double   bounds[6];                            /* xmin xmax ymin ymax zmin zmax */
    uint64_t generation;
    int64_t  bytes;
    char     shm[128];                             /* shared-memory object name, or "" if not sent */
    int      nblocks;                              /* 1, or the blocks of a multi-block grid */
} cvr_grid_info_t;

/* One block of a grid (GRID "blocks", proto/API.md). */
typedef struct cvr_block_info {
    int32_t  dims[3];
    int64_t  n_vertices;
    double   bounds[6];
    uint64_t generation;                           /* the block's own (its segment's) */
    char     shm[160];                             /* its shared-memory object, "/cvrd-wing@2" */
} cvr_block_info_t;

/* GET /v1/grids.  *out is a malloc'd array of *n (caller frees with free()). */
int cvr_client_list_grids(cvr_client_t *c, cvr_grid_info_t **out, int *n, cvr_client_error_t *err);
/* GET /v1/grids/{id}. */
int cvr_client_get_grid(cvr_client_t *c, const char *id, cvr_grid_info_t *out,
                        cvr_client_error_t *err);
/* POST /v1/grids with a raw JSON body ({"id":..., "plot3d"|"generator"|"dims"...}).
 * info may be NULL. */
int cvr_client_create_grid_json(cvr_client_t *c, const char *json, cvr_grid_info_t *info,
                                cvr_client_error_t *err);
/* POST /v1/grids {"id", "plot3d": {"xyz", "q"}}: paths relative to the
 * daemon's --data-dir.  q may be NULL.  A multi-block file gives a grid of
 * all its blocks; _block loads block `block` alone (< 0: all). */
int cvr_client_load_plot3d(cvr_client_t *c, const char *id, const char *xyz, const char *q,
                           cvr_grid_info_t *info, cvr_client_error_t *err);
int cvr_client_load_plot3d_block(cvr_client_t *c, const char *id, const char *xyz, const char *q, int block,
                                 cvr_grid_info_t *info, cvr_client_error_t *err);
/* POST /v1/grids {"id", "dims", "fields"}: an empty grid to fill by PUT. */
int cvr_client_create_empty(cvr_client_t *c, const char *id, const int32_t dims[3], int nfields,
                            const char *const *field_names, cvr_grid_info_t *info,
                            cvr_client_error_t *err);
/* GET /v1/grids/{id}: the grid's blocks, in block order.  *out is a
 * malloc'd array of *n (caller frees with free()). */
int cvr_client_get_blocks(cvr_client_t *c, const char *id, cvr_block_info_t **out, int *n,
                          cvr_client_error_t *err);
/* DELETE /v1/grids/{id} (also removes its shared memory). */
int cvr_client_delete_grid(cvr_client_t *c, const char *id, cvr_client_error_t *err);

/* PUT /v1/grids/{id}/vertices: xyz holds 3*n_vertices floats (a grid of
 * several blocks: every block's, in block order).  *generation (may be
 * NULL) gets the grid's new generation. */
int cvr_client_put_vertices(cvr_client_t *c, const char *id, const float *xyz, int64_t n_vertices,
                            uint64_t *generation, cvr_client_error_t *err);
/* PUT /v1/grids/{id}/fields/{name}: values holds n_vertices floats. */
int cvr_client_put_field(cvr_client_t *c, const char *id, const char *name, const float *values,
                         int64_t n_vertices, uint64_t *generation, cvr_client_error_t *err);
/* GET /v1/grids/{id}/vertices (octet-stream): the current positions into
 * xyz[3*n_vertices] (every block's, in block order).  CVR_ESIZE if the
 * server sends another length. */
int cvr_client_get_vertices(cvr_client_t *c, const char *id, float *xyz, int64_t n_vertices,
                            uint64_t *generation, cvr_client_error_t *err);
/* The same for one block of a grid (/v1/grids/{id}/blocks/{block}/...):
 * n_vertices is the block's.  A new field name cannot be given for one
 * block alone (the blocks keep the same fields): put it for all. */
int cvr_client_put_block_vertices(cvr_client_t *c, const char *id, int block, const float *xyz,
                                  int64_t n_vertices, uint64_t *generation, cvr_client_error_t *err);
int cvr_client_put_block_field(cvr_client_t *c, const char *id, int block, const char *name,
                               const float *values, int64_t n_vertices, uint64_t *generation,
                               cvr_client_error_t *err);
int cvr_client_get_block_vertices(cvr_client_t *c, const char *id, int block, float *xyz,
                                  int64_t n_vertices, uint64_t *generation, cvr_client_error_t *err);

/* ---- render ----------------------------------------------------------- */

typedef enum {
    CVR_CAMERA_DEFAULT = 0,  /* ResetCamera on the bounds (server side) */
    CVR_CAMERA_ORBIT,        /* azimuth / elevation / zoom applied to the default */
    CVR_CAMERA_EXPLICIT,     /* position / focal_point / view_up / view_angle */
} cvr_camera_mode_t;

/* How inline vertices travel with a render request (all cvrd forms, proto/API.md §3.5). */
typedef enum {
    CVR_VERTICES_MULTIPART = 0,  /* multipart/form-data: JSON part + raw float32 part (fastest) */
    CVR_VERTICES_BASE64,         /* "vertices": "<base64 of LE float32>" inside the JSON */
    CVR_VERTICES_JSON,           /* "vertices": [x0, y0, ...] (PROTOCOL §5 as written) */
} cvr_vertices_encoding_t;

/* Zero-initialise, or call cvr_render_params_init; unset members are not sent. */
typedef struct cvr_render_params {
    const char *field;             /* NULL: the grid's first field */
    int         width, height;     /* 0: server default (512) */
    cvr_camera_mode_t camera;
    double      azimuth, elevation, zoom;        /* ORBIT; zoom 0 = not sent */
    double      position[3], focal_point[3], view_up[3];  /* EXPLICIT */
    double      view_angle;        /* EXPLICIT; 0 = not sent (30) */
    int         parallel;          /* EXPLICIT: parallel projection */
    double      parallel_scale;    /* EXPLICIT; 0 = not sent */
    const char *preset;            /* colour preset name, or NULL */
    const char *tf_json;           /* a whole "transfer_function" JSON object; overrides preset/range */
    int         has_range;
    double      range[2];
    double      unit_distance;     /* 0 = not sent */
    int         has_background;
    double      background[4];
    double      early_termination; /* 0 = not sent */
    double      sample_distance;   /* 0 = not sent */
    int         png_compression;   /* -1 = not sent */
    const float *vertices;         /* inline deformation (3*n_vertices floats) or NULL */
    int64_t     n_vertices;
    cvr_vertices_encoding_t vertices_encoding;
} cvr_render_params_t;

void cvr_render_params_init(cvr_render_params_t *p);

typedef struct cvr_render_result {
    unsigned char *png;            /* malloc'd PNG bytes, caller frees with cvr_render_result_free */
    size_t   png_size;
    uint64_t generation;           /* X-Cvr-Generation */
    double   entry_ms, traversal_ms, composite_ms, render_ms, encode_ms;  /* X-Cvr-Time-*; -1 if absent */
    double   round_trip_ms;        /* measured by the client */
} cvr_render_result_t;

void cvr_render_result_free(cvr_render_result_t *r);   /* frees r->png; NULL-safe */

/* POST /v1/grids/{id}/render with a body built from *p.  On success *out
 * holds the PNG (any previous out->png is NOT freed: pass a zeroed struct). */
int cvr_client_render(cvr_client_t *c, const char *id, const cvr_render_params_t *p,
                      cvr_render_result_t *out, cvr_client_error_t *err);
/* Raw form: id != NULL posts json to /v1/grids/{id}/render (no "grid" key),
 * id == NULL posts it to /v1/render (with "grid"). */
int cvr_client_render_json(cvr_client_t *c, const char *id, const char *json, size_t len,
                           cvr_render_result_t *out, cvr_client_error_t *err);
/* The JSON body cvr_client_render would send (malloc'd, caller frees); with
 * multipart vertices, the "request" part (vertices go in their own part). */
char *cvr_render_params_to_json(const cvr_render_params_t *p, cvr_client_error_t *err);

/* ---- shared memory (co-located writer) -------------------------------- */

typedef struct cvr_shm_writer cvr_shm_writer_t;

/* Map the segment "{shm_prefix}{id}" (prefix NULL: $CVR_SHM_PREFIX, else
 * "/cvrd-") read-write and check its magic and version.  CVR_ENOTFOUND if
 * there is no such segment, CVR_EVERSION for another layout version,
 * CVR_EFORBIDDEN for a segment of another user or writable by others (the
 * simulator must run as the daemon's user).  For a grid of several blocks
 * that is block 0. */
int  cvr_shm_writer_attach(const char *shm_prefix, const char *id, cvr_shm_writer_t **out,
                           cvr_client_error_t *err);
/* Block `block` of grid id: its own segment ({prefix}{id}@{block} after
 * block 0), with its own lock and generation, so a simulator process that
 * holds one block publishes it alone (cvr_shm_writer_commit / _publish);
 * blocks that must be seen together go through _commit_blocks.
 * CVR_ENOTFOUND if the grid has no such block. */
int  cvr_shm_writer_attach_block(const char *shm_prefix, const char *id, int block, cvr_shm_writer_t **out,
                                 cvr_client_error_t *err);
/* Same, by the object's full name (GRID "shm", e.g. "/cvrd-bluntfin"). */
int  cvr_shm_writer_attach_name(const char *name, cvr_shm_writer_t **out, cvr_client_error_t *err);
void cvr_shm_writer_detach(cvr_shm_writer_t *w);       /* NULL is a no-op */
void cvr_shm_writer_dims(const cvr_shm_writer_t *w, int32_t dims[3]);   /* of its block */
/* Which block of how many the segment is (0 of 1 for a single-block grid). */
int  cvr_shm_writer_block(const cvr_shm_writer_t *w, int *nblocks);
int64_t  cvr_shm_writer_n_vertices(const cvr_shm_writer_t *w);
uint64_t cvr_shm_writer_generation(const cvr_shm_writer_t *w);   /* last published */
/* Copy the currently published positions into xyz[3*n]. */
int  cvr_shm_writer_read_vertices(cvr_shm_writer_t *w, float *xyz, cvr_client_error_t *err);
/* In place: begin takes the writer lock, waits until no render reads the
 * back buffer and returns it in *xyz (3*n floats, holding nothing useful);
 * commit publishes it as a new generation (*generation may be NULL), abort
 * releases the lock and changes nothing. */
int  cvr_shm_writer_begin(cvr_shm_writer_t *w, float **xyz, cvr_client_error_t *err);
int  cvr_shm_writer_commit(cvr_shm_writer_t *w, uint64_t *generation, cvr_client_error_t *err);
void cvr_shm_writer_abort(cvr_shm_writer_t *w);
/* begin + copy xyz + commit. */
int  cvr_shm_writer_publish(cvr_shm_writer_t *w, const float *xyz, uint64_t *generation,
                            cvr_client_error_t *err);
/* Several blocks of one grid published together: a render sees all of the
 * new positions or none of them (proto/SHM.md, "Blocks published
 * together"; block 0's segment is mapped for it if ws holds no block 0).
 * commit_blocks publishes the writes begun on ws[0..n) (cvr_shm_writer_begin
 * on each, in block order when other writers may take the same blocks);
 * publish_blocks is begin + copy xyz[i] (3 n_i floats) + commit_blocks.
 * generations[i] (may be NULL) gets each block's new generation.  On
 * failure nothing is published and every write is given up. */
int  cvr_shm_writer_commit_blocks(cvr_shm_writer_t *const *ws, int n, uint64_t *generations,
                                  cvr_client_error_t *err);
int  cvr_shm_writer_publish_blocks(cvr_shm_writer_t *const *ws, int n, const float *const *xyz,
                                   uint64_t *generations, cvr_client_error_t *err);

#ifdef __cplusplus
}
#endif

#endif
