/* api.c - routes, errors and handlers of the HTTP API (PROTOCOL §6).
 *
 * One request: cvr_api_early (headers only: route, connection limit, auth,
 * method, Content-Length) -> cvr_api_handle (dispatch on the route) ->
 * cvr_api_done (log line + metrics).  Every error leaves through
 * error_resp(), which is the only place a CVR_E* code becomes an HTTP
 * status (the table's column, proto/cvr_error.h) and a JSON body
 * {"error": {"code", "message", "field"?, "limit"?}}.
 * Renders are admitted against a counter (in flight + waiting for the pool)
 * and refused with 503 + Retry-After beyond --max-queue.
 */
#include "api.h"

#include <ctype.h>
#include <errno.h>
#include <jansson.h>
#include <math.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>

#include "cvr_clock.h"
#include "form.h"
#include "ident.h"
#include "log.h"
#include "png.h"
#include "presets.h"
#include "render.h"
#include "request.h"
#include "static.h"

#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__
#error "binary uploads are little-endian float32; a big-endian host needs byte swapping here"
#endif

struct cvr_api {
    cvr_api_config_t cfg;
    atomic_int       queue;     /* renders admitted */
    atomic_int       stopping;  /* shutdown: refuse new requests on open connections */
};

/* ===================================================================== */
/* Errors: every code leaves through error_resp()                        */
/* ===================================================================== */

/* Messages about limits say "limit NAME=VALUE"; the NAME also goes into
 * the error object's "limit" member so clients need not parse prose. */
static int limit_name(const char *msg, char *out, size_t outsz)
{
    const char *p = strstr(msg, "limit ");
    while (p) {
        const char *q = p + 6;
        size_t n = 0;
        while (q[n] && (islower((unsigned char)q[n]) || q[n] == '_')) n++;
        if (n > 0 && q[n] == '=' && n < outsz) {
            memcpy(out, q, n);
            out[n] = '\0';
            return 1;
        }
        p = strstr(q, "limit ");
    }
    return 0;
}

static char *dump(json_t *o, size_t *len)
{
    char *s = json_dumps(o, JSON_COMPACT | JSON_REAL_PRECISION(15));
    json_decref(o);
    if (s && len) *len = strlen(s);
    return s;
}

static void json_resp(cvr_http_resp_t *resp, int status, json_t *o)
{
    resp->status = status;
    resp->content_type = "application/json";
    resp->body = dump(o, &resp->len);
    if (!resp->body) {
        resp->status = 500;
        resp->len = 0;
    }
    cvr_http_resp_header(resp, "Cache-Control", "no-store");
}

static void error_resp(cvr_http_resp_t *resp, const cvr_err_t *e)
{
    int code = e->code ? e->code : CVR_EINTERNAL;
    int status = cvr_error_status(code);
    json_t *err = json_object();
    json_object_set_new(err, "code", json_string(cvr_errname(code)));
    json_object_set_new(err, "message", json_string(e->msg[0] ? e->msg : cvr_strerror(code)));
    if (e->field[0]) json_object_set_new(err, "field", json_string(e->field));
    char lim[48];
    if (limit_name(e->msg, lim, sizeof lim)) json_object_set_new(err, "limit", json_string(lim));
    json_t *o = json_object();
    json_object_set_new(o, "error", err);
    /* A message may carry bytes from the request that are not UTF-8:
     * jansson refuses those strings, so fall back to the default text. */
    if (!json_object_get(err, "message")) json_object_set_new(err, "message", json_string(cvr_strerror(code)));
    if (e->field[0] && !json_object_get(err, "field")) json_object_set_new(err, "field", json_string("?"));
    resp->nheaders = 0;
    json_resp(resp, status, o);
    if (status == 503) cvr_http_resp_header(resp, "Retry-After", "1");
    if (status == 401) cvr_http_resp_header(resp, "WWW-Authenticate", "Bearer realm=\"cvrd\"");
}

static void fail(cvr_http_resp_t *resp, int code, const char *field, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));
static void fail(cvr_http_resp_t *resp, int code, const char *field, const char *fmt, ...)
{
    cvr_err_t e;
    cvr_err_clear(&e);
    e.code = code;
    snprintf(e.field, sizeof e.field, "%s", field ? field : "");
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(e.msg, sizeof e.msg, fmt, ap);
    va_end(ap);
    error_resp(resp, &e);
}

/* ===================================================================== */
/* Routing                                                               */
/* ===================================================================== */

typedef enum {
    R_STATIC = 0, R_HEALTHZ, R_METRICS, R_GRIDS, R_GRID, R_VERTICES, R_FIELD, R_HISTOGRAM,
    R_GRID_RENDER, R_RENDER, R_PRESETS, R_BLOCK_VERTICES, R_BLOCK_FIELD, R_UNKNOWN,
} route_t;

typedef struct route_info {
    route_t route;
    char    id[CVR_ID_MAX + 2];          /* one more than allowed: over-long ids are caught */
    char    name[CVR_FIELD_NAME_MAX + 1];
    int     id_too_long, name_too_long;
    int     block;                       /* /blocks/{b}/...: b, -2 if not a block number; else -1 */
} route_info_t;

static const char *const ALLOWED[] = {
    [R_STATIC] = "GET, HEAD",       [R_HEALTHZ] = "GET, HEAD",   [R_METRICS] = "GET, HEAD",
    [R_GRIDS] = "GET, HEAD, POST",  [R_GRID] = "GET, HEAD, DELETE",
    [R_VERTICES] = "GET, HEAD, PUT", [R_FIELD] = "GET, HEAD, PUT", [R_HISTOGRAM] = "GET, HEAD",
    [R_GRID_RENDER] = "POST",       [R_RENDER] = "GET, HEAD, POST", [R_PRESETS] = "GET, HEAD",
    [R_BLOCK_VERTICES] = "GET, HEAD, PUT", [R_BLOCK_FIELD] = "GET, HEAD, PUT", [R_UNKNOWN] = "",
};

/* Copy segment [s, s+n) into out (size outsz), flagging truncation. */
static void seg_copy(const char *s, size_t n, char *out, size_t outsz, int *too_long)
{
    if (n >= outsz) {
        *too_long = 1;
        n = outsz - 1;
    }
    memcpy(out, s, n);
    out[n] = '\0';
}

/* A block number: decimal digits only, below CVR_MAX_BLOCKS; else -2. */
static int block_number(const char *s, size_t n)
{
    long v = 0;
    if (n == 0 || n > 4) return -2;
    for (size_t i = 0; i < n; i++) {
        if (s[i] < '0' || s[i] > '9') return -2;
        v = 10 * v + (s[i] - '0');
    }
    return v < CVR_MAX_BLOCKS ? (int)v : -2;
}

static void parse_route(const char *path, route_info_t *ri)
{
    memset(ri, 0, sizeof *ri);
    ri->block = -1;
    if (!strcmp(path, "/healthz")) {
        ri->route = R_HEALTHZ;
        return;
    }
    if (!strcmp(path, "/metrics")) {
        ri->route = R_METRICS;
        return;
    }
    if (strcmp(path, "/v1") != 0 && strncmp(path, "/v1/", 4) != 0) {
        ri->route = R_STATIC;
        return;
    }
    ri->route = R_UNKNOWN;
    const char *segs[8];
    size_t lens[8];
    int n = 0;
    for (const char *s = path + 1; *s && n < 8;) {
        const char *e = strchr(s, '/');
        size_t l = e ? (size_t)(e - s) : strlen(s);
        segs[n] = s;
        lens[n++] = l;
        if (!e) break;
        s = e + 1;
        if (!*s) { /* trailing slash: an empty segment */
            segs[n] = s;
            lens[n++] = 0;
            break;
        }
    }
#define SEG_IS(i, str) (lens[i] == strlen(str) && !strncmp(segs[i], str, lens[i]))
    if (n == 2 && SEG_IS(1, "render")) {
        ri->route = R_RENDER;
        return;
    }
    if (n == 2 && SEG_IS(1, "presets")) {
        ri->route = R_PRESETS;
        return;
    }
    if (n < 2 || !SEG_IS(1, "grids")) return;
    if (n == 2) {
        ri->route = R_GRIDS;
        return;
    }
    if (lens[2] == 0) return;
    seg_copy(segs[2], lens[2], ri->id, sizeof ri->id, &ri->id_too_long);
    if (n == 3) ri->route = R_GRID;
    else if (n == 4 && SEG_IS(3, "vertices")) ri->route = R_VERTICES;
    else if (n == 4 && SEG_IS(3, "render")) ri->route = R_GRID_RENDER;
    else if ((n == 5 || n == 6) && SEG_IS(3, "fields") && lens[4] > 0) {
        seg_copy(segs[4], lens[4], ri->name, sizeof ri->name, &ri->name_too_long);
        if (n == 5) ri->route = R_FIELD;
        else if (SEG_IS(5, "histogram")) ri->route = R_HISTOGRAM;
    } else if (n >= 6 && SEG_IS(3, "blocks") && lens[4] > 0) {
        ri->block = block_number(segs[4], lens[4]);
        if (n == 6 && SEG_IS(5, "vertices")) ri->route = R_BLOCK_VERTICES;
        else if (n == 7 && SEG_IS(5, "fields") && lens[6] > 0) {
            seg_copy(segs[6], lens[6], ri->name, sizeof ri->name, &ri->name_too_long);
            ri->route = R_BLOCK_FIELD;
        }
    }
#undef SEG_IS
}

static int method_is(const cvr_http_req_t *req, const char *m) { return !strcmp(req->method, m); }

static int method_allowed(route_t r, const char *method)
{
    if (r == R_UNKNOWN) return 1;   /* 404 first */
    const char *list = ALLOWED[r];
    size_t n = strlen(method);
    for (const char *p = list; (p = strstr(p, method)); p += n)
        if ((p == list || p[-1] == ' ') && (p[n] == ',' || p[n] == '\0')) return 1;
    return 0;
}

static const char *endpoint_name(route_t r, const char *method)
{
    int get = !strcmp(method, "GET") || !strcmp(method, "HEAD");
    switch (r) {
    case R_STATIC: return "static";
    case R_HEALTHZ: return "healthz";
    case R_METRICS: return "metrics";
    case R_GRIDS: return get ? "grids_list" : !strcmp(method, "POST") ? "grids_create" : "grids";
    case R_GRID: return get ? "grid_get" : !strcmp(method, "DELETE") ? "grid_delete" : "grid";
    case R_VERTICES: return get ? "vertices_get" : !strcmp(method, "PUT") ? "vertices_put" : "vertices";
    case R_FIELD: return get ? "field_get" : !strcmp(method, "PUT") ? "field_put" : "field";
    case R_HISTOGRAM: return "histogram";
    case R_GRID_RENDER: return "grid_render";
    case R_BLOCK_VERTICES: return get ? "block_vertices_get" : !strcmp(method, "PUT") ? "block_vertices_put" : "block_vertices";
    case R_BLOCK_FIELD: return get ? "block_field_get" : !strcmp(method, "PUT") ? "block_field_put" : "block_field";
    case R_RENDER: return get ? "render_get" : "render";
    case R_PRESETS: return "presets";
    default: return "unknown";
    }
}

/* ===================================================================== */
/* Early checks (headers only)                                           */
/* ===================================================================== */

/* Constant-time comparison: the token never leaks through timing. */
static int token_equal(const char *a, size_t alen, const char *b)
{
    size_t blen = strlen(b);
    unsigned char d = (unsigned char)(alen != blen);
    for (size_t i = 0; i < alen; i++) d |= (unsigned char)(a[i] ^ b[i % (blen ? blen : 1)]);
    return d == 0;
}

static int auth_ok(const cvr_api_t *a, const cvr_http_req_t *req, cvr_http_resp_t *resp)
{
    const char *h = cvr_http_header(req, "Authorization");
    if (!h) {
        fail(resp, CVR_EAUTH, "", "authorization required: send 'Authorization: Bearer TOKEN'");
        return 0;
    }
    while (*h == ' ') h++;
    if (strncasecmp(h, "Bearer ", 7) != 0) {
        fail(resp, CVR_EAUTH, "", "authorization must use the Bearer scheme");
        return 0;
    }
    h += 7;
    while (*h == ' ') h++;
    size_t n = strlen(h);
    while (n && h[n - 1] == ' ') n--;
    if (!token_equal(h, n, a->cfg.token)) {
        fail(resp, CVR_EAUTH, "", "invalid bearer token");
        return 0;
    }
    return 1;
}

int cvr_api_early(void *ctx, cvr_http_req_t *req, cvr_http_resp_t *resp)
{
    cvr_api_t *a = ctx;
    route_info_t ri;
    parse_route(req->path, &ri);
    req->endpoint = endpoint_name(ri.route, req->method);
    /* Only a connection that opened over a limit is refused: requests on
     * connections already open are served whatever opened since. */
    if (req->conn_limit == CVR_CONN_OVER_TOTAL) {
        fail(resp, CVR_EBUSY, "", "too many connections: the limit max_connections=%d is reached",
             a->cfg.max_connections);
        resp->close = 1;
        return 1;
    }
    if (req->conn_limit == CVR_CONN_OVER_ADDRESS) {
        fail(resp, CVR_EBUSY, "", "too many connections from your address: the limit max_connections_per_ip=%d is reached",
             a->cfg.max_connections_per_ip);
        resp->close = 1;
        return 1;
    }
    if (atomic_load(&a->stopping)) {
        fail(resp, CVR_EBUSY, "", "the daemon is shutting down");
        resp->close = 1;
        return 1;
    }
    if (req->nul_in_url) {
        fail(resp, CVR_EINVAL, "", "the URL holds a percent-encoded NUL (%%00), which no path or parameter may contain");
        return 1;
    }
    int exempt = ri.route == R_HEALTHZ || ri.route == R_STATIC;
    if (a->cfg.token && !exempt && !auth_ok(a, req, resp)) return 1;
    if (!method_allowed(ri.route, req->method)) {
        fail(resp, CVR_EMETHOD, "", "%s is not allowed on %.200s (allowed: %s)", req->method,
             req->path, ALLOWED[ri.route]);
        cvr_http_resp_header(resp, "Allow", "%s", ALLOWED[ri.route]);
        return 1;
    }
    if (req->content_length > 0 && (uint64_t)req->content_length > a->cfg.max_body) {
        fail(resp, CVR_ETOOLARGE, "", "request body of %lld bytes exceeds the limit max_body=%zu",
             (long long)req->content_length, a->cfg.max_body);
        resp->close = 1;
        return 1;
    }
    return 0;
}

/* ===================================================================== */
/* JSON output                                                           */
/* ===================================================================== */

/* float32 as the shortest decimal that reads back to the same float, so
 * 0.1926f is 0.1926 in JSON, not 0.19259999692440033. */
static json_t *jfloat(float v)
{
    if (!isfinite(v)) return json_null();
    char buf[32];
    for (int p = 6; p <= 9; p++) {
        snprintf(buf, sizeof buf, "%.*g", p, (double)v);
        if (strtof(buf, NULL) == v) break;
    }
    return json_real(strtod(buf, NULL));
}

static json_t *jbounds(const float b[6])
{
    json_t *a = json_array();
    for (int i = 0; i < 6; i++) json_array_append_new(a, jfloat(b[i]));
    return a;
}

static json_t *grid_json(const cvr_store_info_t *g)
{
    json_t *o = json_object();
    json_object_set_new(o, "id", json_string(g->id));
    /* dims: the grid's, when it is one block; a grid of blocks has them per block */
    if (g->nblocks == 1) json_object_set_new(o, "dims", json_pack("[iii]", g->dims[0], g->dims[1], g->dims[2]));
    json_t *names = json_array(), *ranges = json_object();
    for (int f = 0; f < g->nfields; f++) {
        json_array_append_new(names, json_string(g->names[f]));
        json_t *r = json_array();
        json_array_append_new(r, jfloat(g->ranges[f][0]));
        json_array_append_new(r, jfloat(g->ranges[f][1]));
        json_object_set_new(ranges, g->names[f], r);
    }
    json_object_set_new(o, "fields", names);
    json_object_set_new(o, "field_ranges", ranges);
    json_object_set_new(o, "bounds", jbounds(g->bounds));
    json_object_set_new(o, "generation", json_integer((json_int_t)g->generation));
    json_object_set_new(o, "bytes", json_integer((json_int_t)g->bytes));
    json_object_set_new(o, "vertices", json_integer((json_int_t)g->n_vertices));
    json_object_set_new(o, "blanked", json_boolean(g->has_blank));
    json_object_set_new(o, "shm", json_string(g->shm));
    json_t *bl = json_array();
    for (int b = 0; b < g->nblocks; b++) {
        const cvr_store_block_info_t *k = &g->blocks[b];
        json_array_append_new(bl, json_pack("{s:[iii], s:I, s:o, s:I, s:b, s:s}", "dims", k->dims[0], k->dims[1],
                                            k->dims[2], "vertices", (json_int_t)k->n_vertices, "bounds",
                                            jbounds(k->bounds), "generation", (json_int_t)k->generation, "blanked",
                                            k->has_blank, "shm", k->shm));
    }
    json_object_set_new(o, "blocks", bl);
    return o;
}

/* ===================================================================== */
/* Handlers                                                              */
/* ===================================================================== */

static int check_id(const route_info_t *ri, cvr_http_resp_t *resp)
{
    cvr_err_t e;
    if (ri->id_too_long || cvr_check_id(ri->id, "id", &e)) {
        fail(resp, CVR_EINVAL, "id", "grid id must be 1..%d characters of [A-Za-z0-9_.-]", CVR_ID_MAX);
        return 0;
    }
    return 1;
}

/* The media type without parameters, lower-case, or "" if absent. */
static void media_type(const cvr_http_req_t *req, char *out, size_t outsz)
{
    const char *ct = cvr_http_header(req, "Content-Type");
    size_t n = 0;
    if (ct) {
        while (*ct == ' ') ct++;
        while (ct[n] && ct[n] != ';' && ct[n] != ' ' && n + 1 < outsz) {
            out[n] = (char)tolower((unsigned char)ct[n]);
            n++;
        }
    }
    out[n] = '\0';
}

/* JSON bodies: application/json, or what curl -d and browsers' simple
 * requests send (form-urlencoded, text/plain), or nothing. */
static int json_body_ok(const cvr_http_req_t *req, cvr_http_resp_t *resp)
{
    char mt[80];
    media_type(req, mt, sizeof mt);
    if (!mt[0] || !strcmp(mt, "application/json") || !strcmp(mt, "text/plain") ||
        !strcmp(mt, "application/x-www-form-urlencoded"))
        return 1;
    fail(resp, CVR_EMEDIA, "", "Content-Type %s is not accepted here: send application/json", mt);
    return 0;
}

static void h_healthz(cvr_api_t *a, cvr_http_resp_t *resp)
{
    (void)a;
    json_resp(resp, 200, json_pack("{ss}", "status", "ok"));
}

/* The built-in colour presets (server/core/presets.c), for clients that
 * draw a colour bar: the page's only source of them.  "colors" are the
 * compiled pieces' colours (tf.h, cvr_tf_colors), which a bar interpolated
 * in RGB shows as the renderer does. */
static void h_presets(cvr_http_resp_t *resp)
{
    static const char *const SPACE[] = { [CVR_CS_RGB] = "RGB", [CVR_CS_DIVERGING] = "Diverging",
                                         [CVR_CS_LAB] = "Lab" };
    json_t *arr = json_array();
    for (int i = 0; i < cvr_npresets; i++) {
        const cvr_preset_t *p = &cvr_presets[i];
        json_t *pts = json_array();
        for (int k = 0; k < 4 * p->npoints; k++) json_array_append_new(pts, json_real(p->rgb[k]));
        /* the colours the renderer integrates, linear in RGB between points */
        double *col = malloc(4 * CVR_PI_MAX_PIECES * sizeof *col);
        const int nc = col ? cvr_tf_preset_colors(p->name, col, CVR_PI_MAX_PIECES) : -1;
        json_t *cols = json_array();
        for (int k = 0; k < 4 * nc; k++) json_array_append_new(cols, json_real(col[k]));
        free(col);
        json_array_append_new(arr, json_pack("{s:s, s:s, s:o, s:o}", "name", p->name, "color_space",
                                             SPACE[p->space], "rgb_points", pts, "colors", cols));
    }
    json_resp(resp, 200, json_pack("{s:o}", "presets", arr));
}

static void h_metrics(cvr_api_t *a, const cvr_http_req_t *req, cvr_http_resp_t *resp)
{
    cvr_metrics_gauges_t g = { .queue_depth = atomic_load(&a->queue),
                               .queue_capacity = a->cfg.max_queue,
                               .connections = req->connections,
                               .pool_threads = cvr_pool_size(a->cfg.pool) };
    cvr_store_totals(a->cfg.store, &g.grids, &g.shm_bytes);
    size_t len = 0;
    char *text = cvr_metrics_text(a->cfg.metrics, &g, &len), *more = a->cfg.metrics_fn ? a->cfg.metrics_fn(a->cfg.render_arg) : NULL;
    if (text && more) {
        const size_t ml = strlen(more);
        char *t = realloc(text, len + ml + 1);
        if (t) memcpy(t + len, more, ml + 1), text = t, len += ml;
    }
    free(more);
    if (!text) {
        fail(resp, CVR_ENOMEM, "", "out of memory building the metrics page");
        return;
    }
    resp->status = 200;
    resp->content_type = "text/plain; version=0.0.4; charset=utf-8";
    resp->body = text;
    resp->len = len;
    cvr_http_resp_header(resp, "Cache-Control", "no-store");
}

static void h_grids_list(cvr_api_t *a, cvr_http_resp_t *resp)
{
    cvr_store_info_t *infos;
    int n;
    cvr_err_t e;
    if (cvr_store_list(a->cfg.store, &infos, &n, &e)) {
        error_resp(resp, &e);
        return;
    }
    json_t *arr = json_array();
    for (int i = 0; i < n; i++) json_array_append_new(arr, grid_json(&infos[i]));
    cvr_store_list_free(infos, n);
    json_t *o = json_object();
    json_object_set_new(o, "grids", arr);
    json_resp(resp, 200, o);
}

static void h_grid_get(cvr_api_t *a, const route_info_t *ri, cvr_http_resp_t *resp)
{
    cvr_store_info_t info;
    cvr_err_t e;
    if (cvr_store_info(a->cfg.store, ri->id, &info, &e)) {
        error_resp(resp, &e);
        return;
    }
    json_resp(resp, 200, grid_json(&info));
    cvr_store_info_free(&info);
}

static void h_grids_create(cvr_api_t *a, cvr_http_req_t *req, cvr_http_resp_t *resp)
{
    cvr_err_t e;
    cvr_err_clear(&e);
    cvr_grid_source_t src;
    if (!json_body_ok(req, resp)) return;
    if (cvr_grid_source_parse(req->body, req->body_len, &src, &e)) {
        error_resp(resp, &e);
        return;
    }
    int rc;
    if (cvr_store_exists(a->cfg.store, src.id)) {
        rc = cvr_err_set(&e, CVR_EEXIST, "id", "grid '%s' already exists", src.id);
    } else if (src.kind == CVR_GRIDSRC_EMPTY) {
        int64_t d[3] = { src.dims[0], src.dims[1], src.dims[2] };
        rc = cvr_grid_check_dims(d, a->cfg.max_vertices, "dims", &e);
        if (!rc) rc = cvr_store_create_empty(a->cfg.store, src.id, 1, (const int32_t (*)[3])src.dims, src.nfields,
                                             (const char (*)[CVR_FIELD_NAME_MAX])src.fields, &e);
    } else if (cvr_grid_source_reads_files(&src) && !a->cfg.data_dir) {
        rc = cvr_err_set(&e, CVR_EFORBIDDEN, src.kind == CVR_GRIDSRC_PLOT3D ? "plot3d" : "blocks",
                         "this cvrd has no --data-dir: PLOT3D files cannot be loaded");
    } else {
        cvr_blocks_t g;
        cvr_grid_files_t files;
        rc = cvr_grid_source_load_files(&src, a->cfg.data_dir, 1, a->cfg.max_vertices, &g, &files, &e);
        if (!rc) rc = cvr_store_create(a->cfg.store, src.id, &g, &e);
        if (!rc && files.nfiles && a->cfg.grid_created_fn) a->cfg.grid_created_fn(a->cfg.render_arg, src.id, &g, &files);
        cvr_grid_files_free(&files);
        cvr_blocks_free(&g);
    }
    cvr_grid_source_free(&src);
    cvr_store_info_t info;
    if (rc || (rc = cvr_store_info(a->cfg.store, src.id, &info, &e))) {
        error_resp(resp, &e);
        return;
    }
    if (info.nblocks == 1)
        cvr_log(CVR_LOG_INFO, "created grid '%s' (%dx%dx%d, %d fields)", src.id, info.dims[0], info.dims[1],
                info.dims[2], info.nfields);
    else
        cvr_log(CVR_LOG_INFO, "created grid '%s' (%d blocks, %lld vertices, %d fields)", src.id, info.nblocks,
                (long long)info.n_vertices, info.nfields);
    json_resp(resp, 201, grid_json(&info));
    cvr_store_info_free(&info);
    cvr_http_resp_header(resp, "Location", "/v1/grids/%s", src.id);
}

static void h_grid_delete(cvr_api_t *a, const route_info_t *ri, cvr_http_resp_t *resp)
{
    cvr_err_t e;
    /* Before the delete: a grid created under this id afterwards is new to the other ranks. */
    if (a->cfg.grid_gone_fn) a->cfg.grid_gone_fn(a->cfg.render_arg, ri->id);
    if (cvr_store_delete(a->cfg.store, ri->id, &e)) {
        error_resp(resp, &e);
        return;
    }
    cvr_log(CVR_LOG_INFO, "deleted grid '%s'", ri->id);
    resp->status = 204;
}

/* The body of an array upload as float32: binary little-endian, or JSON
 * {"KEY": [...]}.  *owned is set when the floats were allocated. */
static int upload_floats(cvr_http_req_t *req, const char *key, float **out, int64_t *n, int *owned,
                         cvr_http_resp_t *resp)
{
    char mt[80];
    cvr_err_t e;
    media_type(req, mt, sizeof mt);
    *owned = 0;
    if (!strcmp(mt, "application/octet-stream")) {
        if (req->body_len % 4) {
            fail(resp, CVR_ESIZE, key, "binary body of %zu bytes is not a whole number of float32",
                 req->body_len);
            return -1;
        }
        *out = (float *)(void *)req->body;   /* malloc'ed: aligned for float */
        *n = (int64_t)(req->body_len / 4);
        return 0;
    }
    if (!strcmp(mt, "application/json")) {
        if (cvr_parse_array_body(req->body, req->body_len, key, out, n, &e)) {
            error_resp(resp, &e);
            return -1;
        }
        *owned = 1;
        return 0;
    }
    fail(resp, CVR_EMEDIA, "", "Content-Type '%s': send application/octet-stream (little-endian float32) or application/json {\"%s\": [...]}",
         mt[0] ? mt : "(none)", key);
    return -1;
}

/* A /blocks/{b}/ path names a block the grid has: 1, else the 4xx (the
 * block number in the path is the input at fault). */
static int block_ok(cvr_api_t *a, const route_info_t *ri, cvr_http_resp_t *resp)
{
    if (ri->block == -1) return 1;
    if (ri->block < 0) {
        fail(resp, CVR_EINVAL, "block", "block must be a block number 0..%d", CVR_MAX_BLOCKS - 1);
        return 0;
    }
    cvr_store_info_t info;
    cvr_err_t e;
    if (cvr_store_info(a->cfg.store, ri->id, &info, &e)) {
        error_resp(resp, &e);
        return 0;
    }
    int n = info.nblocks;
    cvr_store_info_free(&info);
    if (ri->block >= n) {
        fail(resp, CVR_ENOTFOUND, "block", "grid '%s' has no block %d (%d block%s: 0..%d)", ri->id, ri->block, n,
             n == 1 ? "" : "s", n - 1);
        return 0;
    }
    return 1;
}

/* PUT vertices / a field (field != 0), of every block or of ri->block:
 * one new generation. */
static void h_array_put(cvr_api_t *a, cvr_http_req_t *req, const route_info_t *ri, int field,
                        cvr_http_resp_t *resp)
{
    float *v;
    int64_t n;
    int owned;
    cvr_err_t e;
    if (field && (ri->name_too_long || cvr_check_field_name(ri->name, "name", &e))) {
        fail(resp, CVR_EINVAL, "name", "field name must be 1..%d characters of [A-Za-z0-9_.-]",
             CVR_FIELD_NAME_MAX - 1);
        return;
    }
    if (!cvr_store_exists(a->cfg.store, ri->id)) {
        fail(resp, CVR_ENOTFOUND, "id", "no grid '%s'", ri->id);
        return;
    }
    if (!block_ok(a, ri, resp)) return;
    if (upload_floats(req, field ? "values" : "vertices", &v, &n, &owned, resp)) return;
    uint64_t gen;
    int rc = field ? cvr_store_put_field(a->cfg.store, ri->id, ri->block, ri->name, v, n, &gen, &e)
                   : cvr_store_put_vertices(a->cfg.store, ri->id, ri->block, v, n, NULL, &gen, &e);
    if (owned) free(v);
    if (rc) {
        error_resp(resp, &e);
        return;
    }
    cvr_metrics_update(a->cfg.metrics);
    json_resp(resp, 200, json_pack("{sI}", "generation", (json_int_t)gen));
}

/* GET vertices / a field: the current generation's array, binary: of
 * ri->block, or of every block, concatenated in block order. */
static void h_array_get(cvr_api_t *a, const route_info_t *ri, int field, cvr_http_resp_t *resp)
{
    cvr_store_ref_t ref;
    cvr_err_t e;
    if (!block_ok(a, ri, resp)) return;
    if (cvr_store_acquire(a->cfg.store, ri->id, &ref, &e)) {
        error_resp(resp, &e);
        return;
    }
    const cvr_blocks_t *g = &ref.grid;
    int f = -1;
    if (field && (f = cvr_blocks_find_field(g, ri->name)) < 0) {
        cvr_store_release(&ref);
        fail(resp, CVR_ENOTFOUND, "name", "grid '%s' has no field '%s'", ri->id, ri->name);
        return;
    }
    const int b0 = ri->block >= 0 ? ri->block : 0, b1 = ri->block >= 0 ? ri->block + 1 : g->n;
    size_t n = 0;
    for (int b = b0; b < b1; b++) n += (size_t)g->b[b]->n_vertices * (field ? 1 : 3);
    char *buf = malloc(n ? n * sizeof(float) : 1);
    if (!buf) {
        cvr_store_release(&ref);
        fail(resp, CVR_ENOMEM, "", "out of memory");
        return;
    }
    size_t at = 0;
    for (int b = b0; b < b1; b++) {
        const size_t k = (size_t)g->b[b]->n_vertices * (field ? 1 : 3);
        memcpy(buf + at, field ? g->b[b]->fields[f].values : g->b[b]->xyz, k * sizeof(float));
        at += k * sizeof(float);
    }
    uint64_t gen = g->generation;
    cvr_store_release(&ref);
    resp->status = 200;
    resp->content_type = "application/octet-stream";
    resp->body = buf;
    resp->len = n * sizeof(float);
    cvr_http_resp_header(resp, "X-Cvr-Generation", "%llu", (unsigned long long)gen);
    cvr_http_resp_header(resp, "Cache-Control", "no-store");
}

typedef struct hist_args {
    int  bins;
    char bad[64];
} hist_args_t;

static int hist_param(void *arg, const char *k, const char *v)
{
    hist_args_t *h = arg;
    if (strcmp(k, "bins") != 0) {
        snprintf(h->bad, sizeof h->bad, "%.60s", k);
        return 1;
    }
    char *end;
    errno = 0;
    long b = strtol(v, &end, 10);
    if (errno || !*v || *end || b < 1 || b > CVR_HIST_BINS_MAX) {
        snprintf(h->bad, sizeof h->bad, "bins");
        return 2;
    }
    h->bins = (int)b;
    return 0;
}

static void h_histogram(cvr_api_t *a, cvr_http_req_t *req, const route_info_t *ri,
                        cvr_http_resp_t *resp)
{
    hist_args_t ha = { .bins = CVR_HIST_BINS_DEFAULT };
    int q = cvr_http_query_each(req, hist_param, &ha);
    if (q == 1) {
        fail(resp, CVR_EUNKNOWN, ha.bad, "unknown query parameter '%s' (allowed: bins)", ha.bad);
        return;
    }
    if (q == 2) {
        fail(resp, CVR_EINVAL, "bins", "bins must be an integer in [1, %d]", CVR_HIST_BINS_MAX);
        return;
    }
    cvr_store_ref_t ref;
    cvr_err_t e;
    if (cvr_store_acquire(a->cfg.store, ri->id, &ref, &e)) {
        error_resp(resp, &e);
        return;
    }
    int f = cvr_blocks_find_field(&ref.grid, ri->name);
    if (f < 0) {
        cvr_store_release(&ref);
        fail(resp, CVR_ENOTFOUND, "name", "grid '%s' has no field '%s'", ri->id, ri->name);
        return;
    }
    uint64_t *counts = calloc((size_t)ha.bins, sizeof *counts);
    if (!counts) {
        cvr_store_release(&ref);
        fail(resp, CVR_ENOMEM, "", "out of memory");
        return;
    }
    float lo = ref.grid.ranges[f][0], hi = ref.grid.ranges[f][1];   /* over all blocks */
    double scale = hi > lo ? ha.bins / ((double)hi - lo) : 0;
    for (int k = 0; k < ref.grid.n; k++) {
        const float *v = ref.grid.b[k]->fields[f].values;
        for (int64_t i = 0; i < ref.grid.b[k]->n_vertices; i++) {
            if (!isfinite(v[i])) continue;
            long b = (long)(((double)v[i] - lo) * scale);
            if (b < 0) b = 0;
            if (b >= ha.bins) b = ha.bins - 1;
            counts[b]++;
        }
    }
    uint64_t gen = ref.grid.generation;
    cvr_store_release(&ref);
    json_t *arr = json_array();
    for (int b = 0; b < ha.bins; b++) json_array_append_new(arr, json_integer((json_int_t)counts[b]));
    free(counts);
    json_t *o = json_object();
    json_object_set_new(o, "field", json_string(ri->name));
    json_object_set_new(o, "range", json_pack("[oo]", jfloat(lo), jfloat(hi)));
    json_object_set_new(o, "bins", json_integer(ha.bins));
    json_object_set_new(o, "counts", arr);
    json_object_set_new(o, "generation", json_integer((json_int_t)gen));
    json_resp(resp, 200, o);
}

/* ---- the render path --------------------------------------------------- */

/* opts.on_rows: the rows of finished tiles go into the PNG while the
 * workers render the rest (a failed stream reports at its end). */
static int encode_rows(void *arg, const cvr_image_t *im, int y0, int y1)
{
    return cvr_png_stream_rows(arg, im->rgba8, y0, y1);
}

static void do_render(cvr_api_t *a, cvr_http_req_t *req, const char *id, cvr_render_request_t *r,
                      cvr_http_resp_t *resp)
{
    cvr_err_t e;
    cvr_err_clear(&e);
    if (atomic_fetch_add(&a->queue, 1) >= a->cfg.max_queue) {
        atomic_fetch_sub(&a->queue, 1);
        cvr_metrics_rejected(a->cfg.metrics);
        fail(resp, CVR_EBUSY, "", "render queue full: the limit max_queue=%d renders is reached; retry shortly",
             a->cfg.max_queue);
        return;
    }
    double t0 = cvr_now_ms();
    cvr_store_ref_t ref;
    cvr_render_opts_t opts;
    int rc;
    memset(&ref, 0, sizeof ref);
    memset(&opts, 0, sizeof opts);
    /* One resolve, on the current generation - with inline vertices, as it
     * will be once they are applied - so a request that would fail is
     * refused before its vertices are published. */
    rc = cvr_store_acquire(a->cfg.store, id, &ref, &e);
    if (!rc) rc = cvr_request_resolve(r, &ref.grid, &opts, &e);
    if (!rc && r->vertices) {
        uint64_t checked = ref.grid.generation, gen;
        cvr_store_release(&ref);
        rc = cvr_store_put_vertices(a->cfg.store, id, -1, r->vertices, r->n_vertex_floats, &ref, &gen, &e);
        if (!rc) cvr_metrics_update(a->cfg.metrics);
        /* Another update (a field) landed between the check and ours: the
         * options must describe the generation that is rendered. */
        if (!rc && gen != checked + (uint64_t)ref.grid.n) rc = cvr_request_resolve(r, &ref.grid, &opts, &e);
    }
    cvr_image_t img;
    cvr_render_stats_t st;
    cvr_png_stream_t *enc = NULL;
    memset(&img, 0, sizeof img);
    memset(&st, 0, sizeof st);
    if (!rc && opts.nsurfaces > 0) {
        /* walls: where the blocks' faces are shared, found once for these
         * vertices and walls and kept with the grid (store.h) */
        uint8_t want[CVR_MAX_BLOCKS];
        int found = 0;
        cvr_surfaces_want(&ref.grid, &opts, want);
        rc = cvr_store_shared(&ref, want, &opts.shared_faces, &found);
        if (rc) cvr_err_set(&e, rc, "", "out of memory (shared faces)");
        if (found) cvr_metrics_shared_found(a->cfg.metrics);
    }
    /* Encoding overlaps the render: the worker that finishes a row of
     * tiles hands its rows to the stream (RENDERING.md, "PNG encoding"). */
    if (!rc) rc = cvr_png_stream_begin(opts.width, opts.height, r->png_compression, &enc, &e);
    if (!rc) {
        opts.cancel = &req->cancel;
        /* (a render hook - another process's renderer - may not hand rows
         * on: the stream's end takes the rest from the image) */
        opts.on_rows = encode_rows, opts.on_rows_arg = enc;
        rc = a->cfg.render_fn ? a->cfg.render_fn(a->cfg.render_arg, id, &ref.grid, &opts, &img, &st, &e)
                              : cvr_render_blocks(a->cfg.pool, &ref.grid, &opts, &img, &st, &e);
        if (!rc && atomic_load(&req->cancel)) rc = CVR_ECANCELED;
    }
    uint64_t gen = ref.grid.generation;
    int tile = opts.tile_size > 0 ? opts.tile_size : 32;
    cvr_store_release(&ref);
    if (rc) {
        atomic_fetch_sub(&a->queue, 1);
        cvr_image_free(&img);
        cvr_png_stream_abort(enc);
        if (rc == CVR_ECANCELED) {
            cvr_metrics_render_failed(a->cfg.metrics, 1);
            resp->abort = 1;
            req->status = 499;
            return;
        }
        if (cvr_error_status(rc) >= 500) cvr_metrics_render_failed(a->cfg.metrics, 0);
        if (!e.code) e.code = rc;
        error_resp(resp, &e);
        return;
    }
    cvr_png_t png;
    rc = cvr_png_stream_end(enc, &img, &png, &e);
    cvr_image_free(&img);
    atomic_fetch_sub(&a->queue, 1);
    if (rc) {
        cvr_metrics_render_failed(a->cfg.metrics, 0);
        error_resp(resp, &e);
        return;
    }
    uint64_t tiles = (uint64_t)((r->width + tile - 1) / tile) * (uint64_t)((r->height + tile - 1) / tile);
    cvr_metrics_render(a->cfg.metrics, cvr_now_ms() - t0, st.entry_ms, st.traversal_ms, st.composite_ms,
                       st.total_ms, png.encode_ms, tiles);
    resp->status = 200;
    resp->content_type = "image/png";
    resp->body = (char *)png.data;
    resp->len = png.len;
    cvr_http_resp_header(resp, "X-Cvr-Generation", "%llu", (unsigned long long)gen);
    cvr_http_resp_header(resp, "X-Cvr-Time-Entry", "%.3f", st.entry_ms);
    cvr_http_resp_header(resp, "X-Cvr-Time-Traversal", "%.3f", st.traversal_ms);
    cvr_http_resp_header(resp, "X-Cvr-Time-Composite", "%.3f", st.composite_ms);
    cvr_http_resp_header(resp, "X-Cvr-Time-Render", "%.3f", st.total_ms);
    cvr_http_resp_header(resp, "X-Cvr-Time-Encode", "%.3f", png.encode_ms);
    cvr_http_resp_header(resp, "Cache-Control", "no-store");
    cvr_http_resp_header(resp, "Access-Control-Expose-Headers",
                         "X-Cvr-Generation, X-Cvr-Time-Entry, X-Cvr-Time-Traversal, X-Cvr-Time-Composite, X-Cvr-Time-Render, X-Cvr-Time-Encode");
}

static void h_render_post(cvr_api_t *a, cvr_http_req_t *req, const route_info_t *ri,
                          cvr_http_resp_t *resp)
{
    cvr_render_request_t r;
    cvr_err_t e;
    cvr_err_clear(&e);
    cvr_req_mode_t mode = ri->route == R_GRID_RENDER ? CVR_REQ_NO_GRID : CVR_REQ_BY_ID;
    char mt[80];
    media_type(req, mt, sizeof mt);
    if (!strcmp(mt, "multipart/form-data")) {
        if (cvr_form_parse_multipart(req, mode, &r, &e)) {
            error_resp(resp, &e);
            return;
        }
    } else {
        if (!json_body_ok(req, resp)) return;
        if (cvr_request_parse(req->body, req->body_len, mode, &r, &e)) {
            error_resp(resp, &e);
            return;
        }
    }
    do_render(a, req, mode == CVR_REQ_NO_GRID ? ri->id : r.grid.id, &r, resp);
    cvr_request_free(&r);
}

static void h_render_get(cvr_api_t *a, cvr_http_req_t *req, cvr_http_resp_t *resp)
{
    cvr_render_request_t r;
    cvr_err_t e;
    cvr_err_clear(&e);
    if (cvr_form_parse_query(req, &r, &e)) {
        error_resp(resp, &e);
        return;
    }
    do_render(a, req, r.grid.id, &r, resp);
    cvr_request_free(&r);
}

static void h_static(cvr_api_t *a, cvr_http_req_t *req, cvr_http_resp_t *resp)
{
    cvr_err_t e;
    if (!a->cfg.web_dir) {
        fail(resp, CVR_ENOTFOUND, "", "no web page: this cvrd runs without --web-dir");
        return;
    }
    if (cvr_static_serve(a->cfg.web_dir, req->path, resp, &e)) error_resp(resp, &e);
}

void cvr_api_handle(void *ctx, cvr_http_req_t *req, cvr_http_resp_t *resp)
{
    cvr_api_t *a = ctx;
    route_info_t ri;
    parse_route(req->path, &ri);
    if (req->body_overflow) {
        fail(resp, CVR_ETOOLARGE, "", "request body exceeds the limit max_body=%zu", a->cfg.max_body);
        resp->close = 1;
        return;
    }
    int get = method_is(req, "GET") || method_is(req, "HEAD");
    switch (ri.route) {
    case R_HEALTHZ: h_healthz(a, resp); return;
    case R_PRESETS: h_presets(resp); return;
    case R_METRICS: h_metrics(a, req, resp); return;
    case R_STATIC: h_static(a, req, resp); return;
    case R_RENDER:
        if (get) h_render_get(a, req, resp);
        else h_render_post(a, req, &ri, resp);
        return;
    case R_GRIDS:
        if (get) h_grids_list(a, resp);
        else h_grids_create(a, req, resp);
        return;
    case R_UNKNOWN:
        fail(resp, CVR_ENOTFOUND, "", "no such endpoint: %s %.200s", req->method, req->path);
        return;
    default: break;
    }
    if (!check_id(&ri, resp)) return;
    switch (ri.route) {
    case R_GRID:
        if (get) h_grid_get(a, &ri, resp);
        else h_grid_delete(a, &ri, resp);
        return;
    case R_VERTICES:
    case R_BLOCK_VERTICES:   /* ri.block says which (-1: every block) */
        if (get) h_array_get(a, &ri, 0, resp);
        else h_array_put(a, req, &ri, 0, resp);
        return;
    case R_FIELD:
    case R_BLOCK_FIELD:
        if (get) h_array_get(a, &ri, 1, resp);
        else h_array_put(a, req, &ri, 1, resp);
        return;
    case R_HISTOGRAM: h_histogram(a, req, &ri, resp); return;
    case R_GRID_RENDER: h_render_post(a, req, &ri, resp); return;
    default: fail(resp, CVR_EINTERNAL, "", "unrouted request"); return;
    }
}

void cvr_api_done(void *ctx, cvr_http_req_t *req)
{
    cvr_api_t *a = ctx;
    double ms = cvr_now_ms() - req->t0_ms;
    int status = req->status ? req->status : 499;
    cvr_log_request(req->method, req->path, status, (unsigned long long)req->bytes, ms);
    cvr_metrics_request(a->cfg.metrics, req->endpoint ? req->endpoint : "unknown", status);
}

/* ===================================================================== */

int cvr_api_create(const cvr_api_config_t *cfg, cvr_api_t **out, cvr_err_t *err)
{
    cvr_api_t *a = calloc(1, sizeof *a);
    if (!a) return cvr_err_set(err, CVR_ENOMEM, "", "out of memory");
    a->cfg = *cfg;
    atomic_init(&a->queue, 0);
    *out = a;
    return 0;
}

void cvr_api_destroy(cvr_api_t *a) { free(a); }
void cvr_api_stop(cvr_api_t *a) { atomic_store(&a->stopping, 1); }
