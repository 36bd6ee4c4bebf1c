/* client.c - libcvrclient over HTTP: one libcurl easy handle per client.
 *
 * Every call goes through http_do(): reset the handle's options (curl keeps
 * its live connections, so keep-alive survives the reset), set method, URL,
 * body and headers, perform, then collect the body into c->body (a buffer
 * whose capacity is kept between calls: a 500x500 PNG stream does not
 * re-grow it every frame) and the X-Cvr-* headers into c->hdr.  A non-2xx
 * status becomes a negative code via the server's JSON error body (jansson).
 * Typical sizes: request bodies up to 3N*4 bytes (Blunt Fin: 491 kB),
 * responses up to a few hundred kB of PNG.
 */
#include "cvr_client.h"
#include "client_err.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include <curl/curl.h>
#include <jansson.h>

#include "cvr_clock.h"

typedef struct buf {
    unsigned char *data;
    size_t len, cap;
} buf_t;

typedef struct resp_headers {
    int      has_generation;
    uint64_t generation;
    double   t_entry, t_traversal, t_composite, t_render, t_encode;
    char     content_type[128];
    int      retry_after;           /* seconds, 0 if absent */
} resp_headers_t;

struct cvr_client {
    CURL          *curl;
    char          *base;          /* without trailing '/' */
    char          *auth;          /* "Authorization: Bearer ..." or NULL */
    long           timeout_ms;
    buf_t          body;          /* last response body */
    resp_headers_t hdr;           /* last response's X-Cvr-* headers */
    long           status;        /* last HTTP status */
    long           n_connects;    /* TCP connections opened so far */
    int            retries;       /* 503 retries per request */
    char           curl_err[CURL_ERROR_SIZE];
};

/* ---- errors ----------------------------------------------------------- */

int cvrc_set_err(cvr_client_error_t *e, int code, int status, const char *fmt, ...)
{
    if (e) {
        memset(e, 0, sizeof *e);
        e->code = code;
        e->http_status = status;
        snprintf(e->name, sizeof e->name, "%s", cvr_errname(code));
        va_list ap;
        va_start(ap, fmt);
        vsnprintf(e->message, sizeof e->message, fmt, ap);
        va_end(ap);
    }
    return code;
}

/* Turn the last non-2xx response into an error. */
static int server_err(cvr_client_t *c, cvr_client_error_t *e)
{
    json_error_t jerr;
    json_t *root = json_loadb((const char *)c->body.data, c->body.len, 0, &jerr);
    json_t *obj = root ? json_object_get(root, "error") : NULL;
    const char *name = obj ? json_string_value(json_object_get(obj, "code")) : NULL;
    const char *msg = obj ? json_string_value(json_object_get(obj, "message")) : NULL;
    const char *field = obj ? json_string_value(json_object_get(obj, "field")) : NULL;
    int code = cvr_error_from_status(name, (int)c->status);
    if (msg)
        cvrc_set_err(e, code, (int)c->status, "%s", msg);
    else   /* not our JSON: quote the start of the body so the user sees something */
        cvrc_set_err(e, code, (int)c->status, "HTTP %ld without a JSON error body%s%.*s", c->status,
                c->body.len ? ": " : "", (int)(c->body.len > 120 ? 120 : c->body.len),
                c->body.len ? (const char *)c->body.data : "");
    if (e && name) snprintf(e->name, sizeof e->name, "%s", name);
    if (e && field) snprintf(e->field, sizeof e->field, "%s", field);
    json_decref(root);
    return code;
}

/* ---- curl plumbing ---------------------------------------------------- */

static size_t on_body(char *p, size_t size, size_t n, void *ud)
{
    buf_t *b = ud;
    size_t add = size * n;
    if (b->len + add + 1 > b->cap) {
        size_t cap = b->cap ? b->cap : 16384;
        while (cap < b->len + add + 1) cap *= 2;
        unsigned char *d = realloc(b->data, cap);
        if (!d) return 0;   /* curl reports CURLE_WRITE_ERROR */
        b->data = d, b->cap = cap;
    }
    memcpy(b->data + b->len, p, add);
    b->len += add;
    b->data[b->len] = 0;    /* JSON bodies can be parsed as strings */
    return add;
}

static int header_is(const char *line, size_t len, const char *name, const char **val)
{
    size_t n = strlen(name);
    if (len <= n || strncasecmp(line, name, n) || line[n] != ':') return 0;
    *val = line + n + 1;
    return 1;
}

static size_t on_header(char *p, size_t size, size_t n, void *ud)
{
    resp_headers_t *h = ud;
    size_t len = size * n;
    char line[256];
    size_t l = len < sizeof line - 1 ? len : sizeof line - 1;
    memcpy(line, p, l);
    line[l] = 0;
    const char *v;
    if (header_is(line, l, "X-Cvr-Generation", &v)) {
        h->generation = strtoull(v, NULL, 10);
        h->has_generation = 1;
    } else if (header_is(line, l, "X-Cvr-Time-Entry", &v)) h->t_entry = strtod(v, NULL);
    else if (header_is(line, l, "X-Cvr-Time-Traversal", &v)) h->t_traversal = strtod(v, NULL);
    else if (header_is(line, l, "X-Cvr-Time-Composite", &v)) h->t_composite = strtod(v, NULL);
    else if (header_is(line, l, "X-Cvr-Time-Render", &v)) h->t_render = strtod(v, NULL);
    else if (header_is(line, l, "X-Cvr-Time-Encode", &v)) h->t_encode = strtod(v, NULL);
    else if (header_is(line, l, "Retry-After", &v)) h->retry_after = atoi(v);
    else if (header_is(line, l, "Content-Type", &v)) {
        while (*v == ' ') v++;
        snprintf(h->content_type, sizeof h->content_type, "%.127s", v);
        h->content_type[strcspn(h->content_type, "\r\n")] = 0;
    }
    return len;
}

/* Perform one request.  method "GET"/"POST"/"PUT"/"DELETE"; path starts with
 * '/'; body may be NULL.  Returns 0 for a 2xx response (body in c->body),
 * the server's error for any other status, CVR_EIO when no response came. */
static int http_once(cvr_client_t *c, const char *method, const char *path, const char *ctype,
                     const void *body, size_t body_len, curl_mime *mime, cvr_client_error_t *err)
{
    CURL *h = c->curl;
    char url[2048];
    if ((size_t)snprintf(url, sizeof url, "%s%s", c->base, path) >= sizeof url)
        return cvrc_set_err(err, CVR_EINVAL, 0, "URL too long");
    curl_easy_reset(h);   /* keeps live connections */
    c->body.len = 0;
    if (c->body.data) c->body.data[0] = 0;
    memset(&c->hdr, 0, sizeof c->hdr);
    c->hdr.t_entry = c->hdr.t_traversal = c->hdr.t_composite = c->hdr.t_render = c->hdr.t_encode = -1;
    c->status = 0;
    c->curl_err[0] = 0;

    struct curl_slist *hl = NULL;
    char ct[160];
    /* No "Expect: 100-continue": it costs a round trip (or a 1 s stall) per upload. */
    hl = curl_slist_append(hl, "Expect:");
    if (c->auth) hl = curl_slist_append(hl, c->auth);
    if (ctype) {
        snprintf(ct, sizeof ct, "Content-Type: %s", ctype);
        hl = curl_slist_append(hl, ct);
    }
    curl_easy_setopt(h, CURLOPT_URL, url);
    curl_easy_setopt(h, CURLOPT_HTTPHEADER, hl);
    curl_easy_setopt(h, CURLOPT_WRITEFUNCTION, on_body);
    curl_easy_setopt(h, CURLOPT_WRITEDATA, &c->body);
    curl_easy_setopt(h, CURLOPT_HEADERFUNCTION, on_header);
    curl_easy_setopt(h, CURLOPT_HEADERDATA, &c->hdr);
    curl_easy_setopt(h, CURLOPT_ERRORBUFFER, c->curl_err);
    curl_easy_setopt(h, CURLOPT_NOSIGNAL, 1L);
    curl_easy_setopt(h, CURLOPT_TCP_NODELAY, 1L);
    curl_easy_setopt(h, CURLOPT_CONNECTTIMEOUT_MS, 5000L);
    curl_easy_setopt(h, CURLOPT_TIMEOUT_MS, c->timeout_ms);
    curl_easy_setopt(h, CURLOPT_USERAGENT, "libcvrclient/1");
    if (mime) {   /* multipart/form-data: curl sets the Content-Type with its boundary */
        curl_easy_setopt(h, CURLOPT_MIMEPOST, mime);
    } else if (!strcmp(method, "POST") || !strcmp(method, "PUT")) {
        curl_easy_setopt(h, CURLOPT_POST, 1L);
        curl_easy_setopt(h, CURLOPT_POSTFIELDS, body ? body : "");
        curl_easy_setopt(h, CURLOPT_POSTFIELDSIZE_LARGE, (curl_off_t)(body ? body_len : 0));
        if (!strcmp(method, "PUT")) curl_easy_setopt(h, CURLOPT_CUSTOMREQUEST, "PUT");
    } else if (!strcmp(method, "DELETE")) {
        curl_easy_setopt(h, CURLOPT_CUSTOMREQUEST, "DELETE");
    } else {
        curl_easy_setopt(h, CURLOPT_HTTPGET, 1L);
    }
    CURLcode rc = curl_easy_perform(h);
    curl_slist_free_all(hl);
    if (rc != CURLE_OK)
        return cvrc_set_err(err, CVR_EIO, 0, "cannot %s %s: %s", method, url,
                       c->curl_err[0] ? c->curl_err : curl_easy_strerror(rc));
    long nc = 0;
    curl_easy_getinfo(h, CURLINFO_NUM_CONNECTS, &nc);
    c->n_connects += nc;
    curl_easy_getinfo(h, CURLINFO_RESPONSE_CODE, &c->status);
    if (c->status < 200 || c->status > 299) return server_err(c, err);
    return 0;
}

/* http_once, retried after Retry-After while the daemon answers 503
 * (overloaded: the request was not executed, so any method may be resent). */
static int http_do_mime(cvr_client_t *c, const char *method, const char *path, const char *ctype,
                        const void *body, size_t body_len, curl_mime *mime, cvr_client_error_t *err)
{
    for (int attempt = 0;; attempt++) {
        int rc = http_once(c, method, path, ctype, body, body_len, mime, err);
        if (c->status != 503 || attempt >= c->retries) return rc;
        int secs = c->hdr.retry_after < 1 ? 1 : c->hdr.retry_after > 5 ? 5 : c->hdr.retry_after;
        struct timespec ts = { secs, 0 };
        nanosleep(&ts, NULL);
    }
}

static int http_do(cvr_client_t *c, const char *method, const char *path, const char *ctype,
                   const void *body, size_t body_len, cvr_client_error_t *err)
{
    return http_do_mime(c, method, path, ctype, body, body_len, NULL, err);
}

/* Percent-encode one path segment into out. */
static int seg(cvr_client_t *c, const char *s, char *out, size_t cap, const char *what,
               cvr_client_error_t *err)
{
    if (!s || !*s) return cvrc_set_err(err, CVR_EINVAL, 0, "%s is empty", what);
    char *e = curl_easy_escape(c->curl, s, 0);
    if (!e) return cvrc_set_err(err, CVR_ENOMEM, 0, "out of memory");
    int ok = (size_t)snprintf(out, cap, "%s", e) < cap;
    curl_free(e);
    return ok ? 0 : cvrc_set_err(err, CVR_EINVAL, 0, "%s too long", what);
}

/* Parse c->body as JSON (after a 2xx). */
static json_t *body_json(cvr_client_t *c, cvr_client_error_t *err)
{
    json_error_t jerr;
    json_t *root = json_loadb((const char *)c->body.data, c->body.len, 0, &jerr);
    if (!root)
        cvrc_set_err(err, CVR_EJSON, (int)c->status, "server sent malformed JSON: %s", jerr.text);
    return root;
}

/* ---- connection ------------------------------------------------------- */

int cvr_client_create(const char *base_url, const char *token, cvr_client_t **out,
                      cvr_client_error_t *err)
{
    static int global_done;
    if (!global_done) {   /* not thread-safe, as curl_global_init itself */
        curl_global_init(CURL_GLOBAL_DEFAULT);
        global_done = 1;
    }
    if (!base_url || !*base_url) base_url = getenv("CVR_SERVER");
    if (!base_url || !*base_url) base_url = CVR_CLIENT_DEFAULT_URL;
    if (strncmp(base_url, "http://", 7) && strncmp(base_url, "https://", 8))
        return cvrc_set_err(err, CVR_EINVAL, 0, "server URL '%s' must start with http:// or https://",
                       base_url);
    cvr_client_t *c = calloc(1, sizeof *c);
    if (!c) goto nomem;
    c->timeout_ms = 120000;
    c->base = strdup(base_url);
    if (!c->base) goto nomem;
    size_t n = strlen(c->base);
    while (n > 0 && c->base[n - 1] == '/') c->base[--n] = 0;
    if (token && *token) {
        size_t tl = strlen(token);
        while (tl > 0 && (token[tl - 1] == '\n' || token[tl - 1] == '\r' || token[tl - 1] == ' ')) tl--;
        if (memchr(token, '\n', tl) || memchr(token, '\r', tl)) {
            cvr_client_destroy(c);
            return cvrc_set_err(err, CVR_EINVAL, 0, "token must be one line");
        }
        c->auth = malloc(tl + 32);
        if (!c->auth) goto nomem;
        snprintf(c->auth, tl + 32, "Authorization: Bearer %.*s", (int)tl, token);
    }
    c->curl = curl_easy_init();
    if (!c->curl) goto nomem;
    *out = c;
    return 0;
nomem:
    cvr_client_destroy(c);
    return cvrc_set_err(err, CVR_ENOMEM, 0, "out of memory creating the client");
}

void cvr_client_destroy(cvr_client_t *c)
{
    if (!c) return;
    if (c->curl) curl_easy_cleanup(c->curl);
    free(c->body.data);
    free(c->auth);
    free(c->base);
    free(c);
}

const char *cvr_client_base_url(const cvr_client_t *c) { return c->base; }
void cvr_client_set_timeout(cvr_client_t *c, long ms) { c->timeout_ms = ms; }
void cvr_client_set_retries(cvr_client_t *c, int n) { c->retries = n < 0 ? 0 : n; }

long cvr_client_connections(const cvr_client_t *c) { return c->n_connects; }

int cvr_client_health(cvr_client_t *c, cvr_client_error_t *err)
{
    int rc = http_do(c, "GET", "/healthz", NULL, NULL, 0, err);
    if (rc) return rc;
    json_t *root = body_json(c, err);
    if (!root) return CVR_EJSON;
    const char *st = json_string_value(json_object_get(root, "status"));
    rc = st && !strcmp(st, "ok") ? 0 : cvrc_set_err(err, CVR_EINTERNAL, (int)c->status,
                                               "health check: status is not \"ok\"");
    json_decref(root);
    return rc;
}

/* ---- grids ------------------------------------------------------------ */

/* A block's [ni, nj, nk] into dims; 0 or -1. */
static int parse_dims(json_t *dims, int32_t out[3])
{
    if (!json_is_array(dims) || json_array_size(dims) != 3) return -1;
    for (int a = 0; a < 3; a++) out[a] = (int32_t)json_integer_value(json_array_get(dims, a));
    return 0;
}

static int parse_grid(json_t *g, cvr_grid_info_t *o, cvr_client_error_t *err)
{
    memset(o, 0, sizeof *o);
    const char *id = json_string_value(json_object_get(g, "id"));
    json_t *blocks = json_object_get(g, "blocks");
    o->nblocks = json_is_array(blocks) ? (int)json_array_size(blocks) : 1;
    /* dims: the grid's when it is one block, else block 0's */
    json_t *dims = o->nblocks == 1 && json_object_get(g, "dims") ? json_object_get(g, "dims")
                   : o->nblocks >= 1 && json_is_array(blocks) ? json_object_get(json_array_get(blocks, 0), "dims")
                                                              : NULL;
    if (!id || o->nblocks < 1 || parse_dims(dims, o->dims))
        return cvrc_set_err(err, CVR_EJSON, 0, "server sent a grid without id/dims");
    snprintf(o->id, sizeof o->id, "%s", id);
    json_t *nv = json_object_get(g, "vertices");
    o->n_vertices = json_is_integer(nv) ? (int64_t)json_integer_value(nv)
                                        : (int64_t)o->dims[0] * o->dims[1] * o->dims[2];
    json_t *fields = json_object_get(g, "fields"), *ranges = json_object_get(g, "field_ranges");
    size_t i;
    json_t *f;
    json_array_foreach(fields, i, f) {
        if (o->nfields >= CVR_CLIENT_MAX_FIELDS || !json_is_string(f)) break;
        snprintf(o->fields[o->nfields], CVR_CLIENT_NAME_MAX, "%s", json_string_value(f));
        json_t *r = json_object_get(ranges, json_string_value(f));
        if (json_is_array(r) && json_array_size(r) == 2) {
            o->field_ranges[o->nfields][0] = json_number_value(json_array_get(r, 0));
            o->field_ranges[o->nfields][1] = json_number_value(json_array_get(r, 1));
        }
        o->nfields++;
    }
    json_t *b = json_object_get(g, "bounds");
    for (int a = 0; a < 6 && json_is_array(b); a++) o->bounds[a] = json_number_value(json_array_get(b, a));
    o->generation = (uint64_t)json_integer_value(json_object_get(g, "generation"));
    o->bytes = (int64_t)json_integer_value(json_object_get(g, "bytes"));
    const char *shm = json_string_value(json_object_get(g, "shm"));
    if (shm) snprintf(o->shm, sizeof o->shm, "%s", shm);
    return 0;
}

int cvr_client_list_grids(cvr_client_t *c, cvr_grid_info_t **out, int *n, cvr_client_error_t *err)
{
    int rc = http_do(c, "GET", "/v1/grids", NULL, NULL, 0, err);
    if (rc) return rc;
    json_t *root = body_json(c, err);
    if (!root) return CVR_EJSON;
    json_t *arr = json_object_get(root, "grids");
    if (!json_is_array(arr)) {
        json_decref(root);
        return cvrc_set_err(err, CVR_EJSON, (int)c->status, "server reply has no \"grids\" array");
    }
    size_t cnt = json_array_size(arr);
    cvr_grid_info_t *v = calloc(cnt ? cnt : 1, sizeof *v);
    if (!v) {
        json_decref(root);
        return cvrc_set_err(err, CVR_ENOMEM, 0, "out of memory");
    }
    for (size_t i = 0; i < cnt; i++) {
        rc = parse_grid(json_array_get(arr, i), &v[i], err);
        if (rc) {
            free(v);
            json_decref(root);
            return rc;
        }
    }
    json_decref(root);
    *out = v;
    *n = (int)cnt;
    return 0;
}

static int grid_reply(cvr_client_t *c, cvr_grid_info_t *info, cvr_client_error_t *err)
{
    if (!info) return 0;
    json_t *root = body_json(c, err);
    if (!root) return CVR_EJSON;
    cvr_grid_info_t tmp;
    int rc = parse_grid(root, &tmp, err);
    json_decref(root);
    if (!rc) *info = tmp;
    return rc;
}

int cvr_client_get_blocks(cvr_client_t *c, const char *id, cvr_block_info_t **out, int *n,
                          cvr_client_error_t *err)
{
    char sid[256], path[320];
    int rc = seg(c, id, sid, sizeof sid, "grid id", err);
    if (rc) return rc;
    snprintf(path, sizeof path, "/v1/grids/%s", sid);
    if ((rc = http_do(c, "GET", path, NULL, NULL, 0, err))) return rc;
    json_t *root = body_json(c, err);
    if (!root) return CVR_EJSON;
    json_t *arr = json_object_get(root, "blocks");
    size_t cnt = json_array_size(arr);
    cvr_block_info_t *v = cnt ? calloc(cnt, sizeof *v) : NULL;
    if (!json_is_array(arr) || !cnt || !v) {
        free(v);
        json_decref(root);
        return !cnt ? cvrc_set_err(err, CVR_EJSON, (int)c->status, "server reply has no \"blocks\" array")
                    : cvrc_set_err(err, CVR_ENOMEM, 0, "out of memory");
    }
    for (size_t i = 0; i < cnt; i++) {
        json_t *b = json_array_get(arr, i), *bd = json_object_get(b, "bounds");
        const char *shm = json_string_value(json_object_get(b, "shm"));
        if (parse_dims(json_object_get(b, "dims"), v[i].dims)) {
            free(v);
            json_decref(root);
            return cvrc_set_err(err, CVR_EJSON, (int)c->status, "server sent a block without dims");
        }
        v[i].n_vertices = (int64_t)json_integer_value(json_object_get(b, "vertices"));
        for (int a = 0; a < 6 && json_is_array(bd); a++) v[i].bounds[a] = json_number_value(json_array_get(bd, a));
        v[i].generation = (uint64_t)json_integer_value(json_object_get(b, "generation"));
        if (shm) snprintf(v[i].shm, sizeof v[i].shm, "%s", shm);
    }
    json_decref(root);
    *out = v;
    *n = (int)cnt;
    return 0;
}

int cvr_client_get_grid(cvr_client_t *c, const char *id, cvr_grid_info_t *out, cvr_client_error_t *err)
{
    char sid[256], path[320];
    int rc = seg(c, id, sid, sizeof sid, "grid id", err);
    if (rc) return rc;
    snprintf(path, sizeof path, "/v1/grids/%s", sid);
    rc = http_do(c, "GET", path, NULL, NULL, 0, err);
    return rc ? rc : grid_reply(c, out, err);
}

int cvr_client_create_grid_json(cvr_client_t *c, const char *json, cvr_grid_info_t *info,
                                cvr_client_error_t *err)
{
    int rc = http_do(c, "POST", "/v1/grids", "application/json", json, strlen(json), err);
    return rc ? rc : grid_reply(c, info, err);
}

static int post_grid(cvr_client_t *c, json_t *body, cvr_grid_info_t *info, cvr_client_error_t *err)
{
    char *s = body ? json_dumps(body, JSON_COMPACT) : NULL;
    json_decref(body);
    if (!s) return cvrc_set_err(err, CVR_ENOMEM, 0, "out of memory");
    int rc = cvr_client_create_grid_json(c, s, info, err);
    free(s);
    return rc;
}

int cvr_client_load_plot3d_block(cvr_client_t *c, const char *id, const char *xyz, const char *q, int block,
                                 cvr_grid_info_t *info, cvr_client_error_t *err)
{
    if (!id || !xyz) return cvrc_set_err(err, CVR_EINVAL, 0, "grid id and xyz path are required");
    json_t *p = json_pack("{s:s}", "xyz", xyz);
    if (p && q) json_object_set_new(p, "q", json_string(q));
    if (p && block >= 0) json_object_set_new(p, "block", json_integer(block));
    json_t *body = p ? json_pack("{s:s, s:o}", "id", id, "plot3d", p) : NULL;
    return post_grid(c, body, info, err);
}

int cvr_client_load_plot3d(cvr_client_t *c, const char *id, const char *xyz, const char *q,
                           cvr_grid_info_t *info, cvr_client_error_t *err)
{
    return cvr_client_load_plot3d_block(c, id, xyz, q, -1, info, err);
}

int cvr_client_create_empty(cvr_client_t *c, const char *id, const int32_t dims[3], int nfields,
                            const char *const *names, cvr_grid_info_t *info, cvr_client_error_t *err)
{
    json_t *f = json_array();
    for (int i = 0; f && i < nfields; i++) json_array_append_new(f, json_string(names[i]));
    json_t *body = f ? json_pack("{s:s, s:[i,i,i], s:o}", "id", id ? id : "", "dims", dims[0],
                                 dims[1], dims[2], "fields", f)
                     : NULL;
    return post_grid(c, body, info, err);
}

int cvr_client_delete_grid(cvr_client_t *c, const char *id, cvr_client_error_t *err)
{
    char sid[256], path[320];
    int rc = seg(c, id, sid, sizeof sid, "grid id", err);
    if (rc) return rc;
    snprintf(path, sizeof path, "/v1/grids/%s", sid);
    return http_do(c, "DELETE", path, NULL, NULL, 0, err);
}

/* Little-endian float32 body: the host's own floats on LE machines, a
 * byte-swapped copy elsewhere.  *tmp is what the caller frees. */
static const void *le_floats(const float *v, size_t n, void **tmp)
{
    *tmp = NULL;
#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_BIG_ENDIAN__
    uint32_t *o = malloc(n * 4);
    if (!o) return NULL;
    for (size_t i = 0; i < n; i++) {
        uint32_t u;
        memcpy(&u, &v[i], 4);
        o[i] = __builtin_bswap32(u);
    }
    *tmp = o;
    return o;
#else
    return v;
#endif
}

/* RFC 4648 base64 with '=' padding; malloc'd, NUL-terminated, or NULL. */
static char *base64(const void *data, size_t len)
{
    static const char A[] = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    const unsigned char *p = data;
    char *out = malloc((len + 2) / 3 * 4 + 1), *o = out;
    if (!out) return NULL;
    size_t i = 0;
    for (; i + 3 <= len; i += 3) {
        uint32_t v = (uint32_t)p[i] << 16 | (uint32_t)p[i + 1] << 8 | p[i + 2];
        *o++ = A[v >> 18], *o++ = A[v >> 12 & 63], *o++ = A[v >> 6 & 63], *o++ = A[v & 63];
    }
    if (len - i == 1) {
        uint32_t v = (uint32_t)p[i] << 16;
        *o++ = A[v >> 18], *o++ = A[v >> 12 & 63], *o++ = '=', *o++ = '=';
    } else if (len - i == 2) {
        uint32_t v = (uint32_t)p[i] << 16 | (uint32_t)p[i + 1] << 8;
        *o++ = A[v >> 18], *o++ = A[v >> 12 & 63], *o++ = A[v >> 6 & 63], *o++ = '=';
    }
    *o = 0;
    return out;
}

static int generation_reply(cvr_client_t *c, uint64_t *generation, cvr_client_error_t *err)
{
    json_t *root = body_json(c, err);
    if (!root) return CVR_EJSON;
    json_t *g = json_object_get(root, "generation");
    int rc = json_is_integer(g) ? 0 : cvrc_set_err(err, CVR_EJSON, (int)c->status,
                                              "server reply has no \"generation\"");
    if (!rc && generation) *generation = (uint64_t)json_integer_value(g);
    json_decref(root);
    return rc;
}

static int put_floats(cvr_client_t *c, const char *path, const float *v, size_t n,
                      uint64_t *generation, cvr_client_error_t *err)
{
    if (!v && n) return cvrc_set_err(err, CVR_EINVAL, 0, "no data to upload");
    void *tmp;
    const void *body = n ? le_floats(v, n, &tmp) : (tmp = NULL, "");
    if (!body) return cvrc_set_err(err, CVR_ENOMEM, 0, "out of memory");
    int rc = http_do(c, "PUT", path, "application/octet-stream", body, n * 4, err);
    free(tmp);
    return rc ? rc : generation_reply(c, generation, err);
}

/* "/v1/grids/{id}" + ("/blocks/{b}" when block >= 0) + tail into path. */
static int grid_path(cvr_client_t *c, const char *id, int block, const char *tail, char *path, size_t n,
                     cvr_client_error_t *err)
{
    char sid[256];
    int rc = seg(c, id, sid, sizeof sid, "grid id", err);
    if (rc) return rc;
    if (block >= 0) snprintf(path, n, "/v1/grids/%s/blocks/%d%s", sid, block, tail);
    else snprintf(path, n, "/v1/grids/%s%s", sid, tail);
    return 0;
}

static int put_vertices(cvr_client_t *c, const char *id, int block, const float *xyz, int64_t n_vertices,
                        uint64_t *generation, cvr_client_error_t *err)
{
    char path[400];
    int rc = grid_path(c, id, block, "/vertices", path, sizeof path, err);
    if (rc) return rc;
    if (n_vertices < 0) return cvrc_set_err(err, CVR_EINVAL, 0, "negative vertex count");
    return put_floats(c, path, xyz, (size_t)n_vertices * 3, generation, err);
}

int cvr_client_put_vertices(cvr_client_t *c, const char *id, const float *xyz, int64_t n_vertices,
                            uint64_t *generation, cvr_client_error_t *err)
{
    return put_vertices(c, id, -1, xyz, n_vertices, generation, err);
}

int cvr_client_put_block_vertices(cvr_client_t *c, const char *id, int block, const float *xyz, int64_t n_vertices,
                                  uint64_t *generation, cvr_client_error_t *err)
{
    if (block < 0) return cvrc_set_err(err, CVR_EINVAL, 0, "negative block index %d", block);
    return put_vertices(c, id, block, xyz, n_vertices, generation, err);
}

static int put_field(cvr_client_t *c, const char *id, int block, const char *name, const float *values,
                     int64_t n_vertices, uint64_t *generation, cvr_client_error_t *err)
{
    char sname[256], tail[300], path[700];
    int rc = seg(c, name, sname, sizeof sname, "field name", err);
    if (rc) return rc;
    snprintf(tail, sizeof tail, "/fields/%s", sname);
    if ((rc = grid_path(c, id, block, tail, path, sizeof path, err))) return rc;
    if (n_vertices < 0) return cvrc_set_err(err, CVR_EINVAL, 0, "negative vertex count");
    return put_floats(c, path, values, (size_t)n_vertices, generation, err);
}

int cvr_client_put_field(cvr_client_t *c, const char *id, const char *name, const float *values,
                         int64_t n_vertices, uint64_t *generation, cvr_client_error_t *err)
{
    return put_field(c, id, -1, name, values, n_vertices, generation, err);
}

int cvr_client_put_block_field(cvr_client_t *c, const char *id, int block, const char *name, const float *values,
                               int64_t n_vertices, uint64_t *generation, cvr_client_error_t *err)
{
    if (block < 0) return cvrc_set_err(err, CVR_EINVAL, 0, "negative block index %d", block);
    return put_field(c, id, block, name, values, n_vertices, generation, err);
}

static int get_vertices(cvr_client_t *c, const char *id, int block, float *xyz, int64_t n_vertices,
                        uint64_t *generation, cvr_client_error_t *err)
{
    char path[400];
    int rc = grid_path(c, id, block, "/vertices", path, sizeof path, err);
    if (rc) return rc;
    rc = http_do(c, "GET", path, NULL, NULL, 0, err);
    if (rc) return rc;
    size_t want = (size_t)n_vertices * 12;
    if (c->body.len != want)
        return cvrc_set_err(err, CVR_ESIZE, (int)c->status,
                       "server sent %zu bytes of vertices, expected %zu (%lld vertices)",
                       c->body.len, want, (long long)n_vertices);
    memcpy(xyz, c->body.data, want);
#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_BIG_ENDIAN__
    uint32_t *u = (uint32_t *)xyz;
    for (size_t i = 0; i < want / 4; i++) u[i] = __builtin_bswap32(u[i]);
#endif
    if (generation) *generation = c->hdr.has_generation ? c->hdr.generation : 0;
    return 0;
}

int cvr_client_get_vertices(cvr_client_t *c, const char *id, float *xyz, int64_t n_vertices,
                            uint64_t *generation, cvr_client_error_t *err)
{
    return get_vertices(c, id, -1, xyz, n_vertices, generation, err);
}

int cvr_client_get_block_vertices(cvr_client_t *c, const char *id, int block, float *xyz, int64_t n_vertices,
                                  uint64_t *generation, cvr_client_error_t *err)
{
    if (block < 0) return cvrc_set_err(err, CVR_EINVAL, 0, "negative block index %d", block);
    return get_vertices(c, id, block, xyz, n_vertices, generation, err);
}

/* ---- render ----------------------------------------------------------- */

void cvr_render_params_init(cvr_render_params_t *p)
{
    memset(p, 0, sizeof *p);
    p->png_compression = -1;
}

void cvr_render_result_free(cvr_render_result_t *r)
{
    if (!r) return;
    free(r->png);
    r->png = NULL;
    r->png_size = 0;
}

static char *params_json(const cvr_render_params_t *p, int with_vertices, cvr_client_error_t *err);

static json_t *vec3(const double v[3]) { return json_pack("[f,f,f]", v[0], v[1], v[2]); }

char *cvr_render_params_to_json(const cvr_render_params_t *p, cvr_client_error_t *err)
{
    return params_json(p, p->vertices_encoding != CVR_VERTICES_MULTIPART, err);
}

static char *params_json(const cvr_render_params_t *p, int with_vertices, cvr_client_error_t *err)
{
    json_t *o = json_object(), *cam = NULL, *tf = NULL;
    if (!o) goto nomem;
    if (p->field) json_object_set_new(o, "field", json_string(p->field));
    if (p->width > 0) json_object_set_new(o, "width", json_integer(p->width));
    if (p->height > 0) json_object_set_new(o, "height", json_integer(p->height));
    if (p->camera == CVR_CAMERA_ORBIT) {
        cam = json_object();
        json_object_set_new(cam, "azimuth", json_real(p->azimuth));
        json_object_set_new(cam, "elevation", json_real(p->elevation));
        if (p->zoom != 0) json_object_set_new(cam, "zoom", json_real(p->zoom));
    } else if (p->camera == CVR_CAMERA_EXPLICIT) {
        cam = json_object();
        json_object_set_new(cam, "position", vec3(p->position));
        json_object_set_new(cam, "focal_point", vec3(p->focal_point));
        json_object_set_new(cam, "view_up", vec3(p->view_up));
        if (p->view_angle != 0) json_object_set_new(cam, "view_angle", json_real(p->view_angle));
        if (p->parallel) json_object_set_new(cam, "parallel_projection", json_true());
        if (p->parallel_scale != 0) json_object_set_new(cam, "parallel_scale", json_real(p->parallel_scale));
    }
    if (cam) json_object_set_new(o, "camera", cam);
    if (p->tf_json) {
        json_error_t jerr;
        tf = json_loads(p->tf_json, 0, &jerr);
        if (!json_is_object(tf)) {
            json_decref(tf);
            json_decref(o);
            cvrc_set_err(err, CVR_EJSON, 0, "transfer function JSON: %s",
                    tf ? "not an object" : jerr.text);
            return NULL;
        }
    } else if (p->preset || p->has_range || p->unit_distance != 0) {
        tf = json_object();
    }
    if (tf && p->preset && !json_object_get(tf, "preset") && !json_object_get(tf, "rgb_points"))
        json_object_set_new(tf, "preset", json_string(p->preset));
    if (tf && p->has_range)
        json_object_set_new(tf, "range", json_pack("[f,f]", p->range[0], p->range[1]));
    if (tf && p->unit_distance != 0)
        json_object_set_new(tf, "unit_distance", json_real(p->unit_distance));
    if (tf) json_object_set_new(o, "transfer_function", tf);
    if (p->has_background)
        json_object_set_new(o, "background", json_pack("[f,f,f,f]", p->background[0],
                                                       p->background[1], p->background[2],
                                                       p->background[3]));
    if (p->early_termination != 0)
        json_object_set_new(o, "early_termination", json_real(p->early_termination));
    if (p->sample_distance != 0)
        json_object_set_new(o, "sample_distance", json_real(p->sample_distance));
    if (p->png_compression >= 0)
        json_object_set_new(o, "png_compression", json_integer(p->png_compression));
    if (!with_vertices) {
        /* multipart: the vertices travel in their own part */
    } else if (p->vertices && p->vertices_encoding == CVR_VERTICES_JSON) {
        json_t *v = json_array();
        if (!v) goto nomem;
        for (int64_t i = 0; i < 3 * p->n_vertices; i++)
            json_array_append_new(v, json_real(p->vertices[i]));
        json_object_set_new(o, "vertices", v);
    } else if (p->vertices) {
        /* base64 of little-endian float32 (proto/API.md): 655 kB for Blunt Fin
         * instead of 1.2 MB of decimals, and ~1 ms to decode instead of ~30. */
        size_t n = (size_t)p->n_vertices * 3;
        void *tmp;
        const void *le = le_floats(p->vertices, n, &tmp);
        char *b64 = le ? base64(le, n * 4) : NULL;
        free(tmp);
        if (!b64) goto nomem;
        json_object_set_new(o, "vertices", json_stringn_nocheck(b64, strlen(b64)));
        free(b64);
    }
    /* 9 significant digits round-trip a float32 exactly. */
    char *s = json_dumps(o, JSON_COMPACT | JSON_REAL_PRECISION(9));
    json_decref(o);
    if (!s) cvrc_set_err(err, CVR_ENOMEM, 0, "out of memory");
    return s;
nomem:
    json_decref(o);
    cvrc_set_err(err, CVR_ENOMEM, 0, "out of memory");
    return NULL;
}

static int render_body(cvr_client_t *c, const char *id, const char *json, size_t len,
                       const float *vertices, int64_t n_vertices, cvr_render_result_t *out,
                       cvr_client_error_t *err);

int cvr_client_render_json(cvr_client_t *c, const char *id, const char *json, size_t len,
                           cvr_render_result_t *out, cvr_client_error_t *err)
{
    return render_body(c, id, json, len, NULL, 0, out, err);
}

/* POST a render; with vertices, as multipart/form-data (parts "request" and
 * "vertices", proto/API.md §3.5): the floats go up raw, no encoding at all. */
static int render_body(cvr_client_t *c, const char *id, const char *json, size_t len,
                       const float *vertices, int64_t n_vertices, cvr_render_result_t *out,
                       cvr_client_error_t *err)
{
    char sid[256], path[320];
    if (id) {
        int rc = seg(c, id, sid, sizeof sid, "grid id", err);
        if (rc) return rc;
        snprintf(path, sizeof path, "/v1/grids/%s/render", sid);
    } else {
        snprintf(path, sizeof path, "/v1/render");
    }
    curl_mime *mime = NULL;
    void *tmp = NULL;
    if (vertices) {
        size_t n = (size_t)n_vertices * 3;
        const void *le = le_floats(vertices, n, &tmp);
        curl_mimepart *part;
        mime = le ? curl_mime_init(c->curl) : NULL;
        if (!mime) {
            free(tmp);
            return cvrc_set_err(err, CVR_ENOMEM, 0, "out of memory");
        }
        part = curl_mime_addpart(mime);
        curl_mime_name(part, "request");
        curl_mime_data(part, json, len);
        curl_mime_type(part, "application/json");
        part = curl_mime_addpart(mime);
        curl_mime_name(part, "vertices");
        curl_mime_data(part, le, n * 4);   /* copied by curl */
        curl_mime_type(part, "application/octet-stream");
    }
    double t0 = cvr_now_ms();
    int rc = http_do_mime(c, "POST", path, mime ? NULL : "application/json", json, len, mime, err);
    curl_mime_free(mime);
    free(tmp);
    if (rc) return rc;
    double t1 = cvr_now_ms();
    static const unsigned char sig[8] = { 0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n' };
    if (c->body.len < 8 || memcmp(c->body.data, sig, 8))
        return cvrc_set_err(err, CVR_EFORMAT, (int)c->status, "server reply is not a PNG (%zu bytes, %s)",
                       c->body.len, c->hdr.content_type[0] ? c->hdr.content_type : "no type");
    unsigned char *png = malloc(c->body.len);
    if (!png) return cvrc_set_err(err, CVR_ENOMEM, 0, "out of memory");
    memcpy(png, c->body.data, c->body.len);
    out->png = png;
    out->png_size = c->body.len;
    out->generation = c->hdr.generation;
    out->entry_ms = c->hdr.t_entry;
    out->traversal_ms = c->hdr.t_traversal;
    out->composite_ms = c->hdr.t_composite;
    out->render_ms = c->hdr.t_render;
    out->encode_ms = c->hdr.t_encode;
    out->round_trip_ms = t1 - t0;
    return 0;
}

int cvr_client_render(cvr_client_t *c, const char *id, const cvr_render_params_t *p,
                      cvr_render_result_t *out, cvr_client_error_t *err)
{
    if (!id) return cvrc_set_err(err, CVR_EINVAL, 0, "grid id is required");
    cvr_render_params_t def;
    if (!p) {
        cvr_render_params_init(&def);
        p = &def;
    }
    int mp = p->vertices && p->vertices_encoding == CVR_VERTICES_MULTIPART;
    char *json = params_json(p, !mp, err);
    if (!json) return err ? err->code : CVR_ENOMEM;
    int rc = render_body(c, id, json, strlen(json), mp ? p->vertices : NULL, p->n_vertices, out, err);
    free(json);
    return rc;
}
