/* api.h - the HTTP API of PROTOCOL §6: routing, auth, limits, JSON <->
 * structs, the render path (queue admission -> grid reference -> resolve ->
 * cvr_render on the shared pool -> PNG), and the JSON error bodies (a
 * code's HTTP status is the protocol's table, proto/cvr_error.h).
 *
 * serve.c creates and stops it; the transport (http.h) calls it through
 * cvr_api_early / cvr_api_handle / cvr_api_done, with the cvr_api_t as
 * context.  Request parsing lives in request.c, form.c and gridsrc.c.
 */
#ifndef CVR_API_H
#define CVR_API_H

#include <stddef.h>
#include <stdint.h>

#include "http.h"
#include "metrics.h"
#include "pool.h"
#include "render.h"
#include "gridsrc.h"
#include "store.h"

typedef struct cvr_api cvr_api_t;

typedef struct cvr_api_config {
    cvr_store_t   *store;
    cvr_pool_t    *pool;
    cvr_metrics_t *metrics;
    const char    *data_dir;        /* real path, or NULL: plot3d loading refused (403) */
    const char    *web_dir;         /* real path, or NULL: no static files (404) */
    const char    *token;           /* NULL: no auth */
    int            max_queue;       /* renders admitted before 503 */
    size_t         max_body;        /* bytes */
    int64_t        max_vertices;    /* per grid */
    int            max_connections; /* the transport's limits, named in its 503s */
    int            max_connections_per_ip;
    /* Optional (cvrd serve --mpi, proto/MPI.md): renders go to render_fn
     * instead of cvr_render_blocks, same contract; grid_gone_fn hears of
     * every deleted grid.  Both get render_arg. */
    int          (*render_fn)(void *arg, const char *id, const cvr_blocks_t *grid, const cvr_render_opts_t *opts,
                              cvr_image_t *image, cvr_render_stats_t *st, cvr_err_t *err);
    void         (*grid_gone_fn)(void *arg, const char *id);
    /* grid_created_fn hears of every grid POST /v1/grids made from PLOT3D
     * files (where each block was read); metrics_fn's text (malloc'ed)
     * ends GET /metrics. */
    void         (*grid_created_fn)(void *arg, const char *id, const cvr_blocks_t *grid, const cvr_grid_files_t *files);
    char        *(*metrics_fn)(void *arg);
    void          *render_arg;
} cvr_api_config_t;

int  cvr_api_create(const cvr_api_config_t *cfg, cvr_api_t **out, cvr_err_t *err);
void cvr_api_destroy(cvr_api_t *a);            /* NULL no-op */
/* Shutdown: from now on new requests (on connections still open) get 503
 * and Connection: close; requests in progress finish. */
void cvr_api_stop(cvr_api_t *a);

/* The transport callbacks (ctx = the cvr_api_t). */
int  cvr_api_early(void *ctx, cvr_http_req_t *req, cvr_http_resp_t *resp);
void cvr_api_handle(void *ctx, cvr_http_req_t *req, cvr_http_resp_t *resp);
void cvr_api_done(void *ctx, cvr_http_req_t *req);

#endif
