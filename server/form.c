/* form.c - multipart/form-data and GET query forms of a render request
 * (form.h).
 *
 * Multipart exists for speed: deformation and render in one round trip
 * without decimal numbers, which jansson needs about 25 ms to parse for
 * Blunt Fin's 122,880 coordinates; the binary part is checked (whole xyz
 * triples, every value finite) and moved into the request without a copy.
 */
#include "form.h"

#include <errno.h>
#include <jansson.h>
#include <math.h>
#include <microhttpd.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__
#error "the vertices part is little-endian float32; a big-endian host needs byte swapping here"
#endif

/* ===================================================================== */
/* multipart/form-data                                                   */
/* ===================================================================== */

/* Parts are collected whole (the post processor hands them over in pieces
 * of at most its buffer size), each in one growing buffer. */
typedef struct mp_part {
    char  *p;
    size_t n, cap;
} mp_part_t;

typedef struct mp_ctx {
    mp_part_t request, vertices;
    char      unknown[64];
    int       oom, unnamed;
} mp_ctx_t;

static enum MHD_Result mp_iter(void *cls, enum MHD_ValueKind kind, const char *key, const char *filename,
                               const char *content_type, const char *transfer_encoding, const char *data,
                               uint64_t off, size_t size)
{
    (void)kind, (void)filename, (void)content_type, (void)transfer_encoding, (void)off;
    mp_ctx_t *c = cls;
    if (!key) {   /* a part whose Content-Disposition gives no name */
        c->unnamed = 1;
        return MHD_NO;
    }
    mp_part_t *part = !strcmp(key, "request") ? &c->request : !strcmp(key, "vertices") ? &c->vertices : NULL;
    if (!part) {
        snprintf(c->unknown, sizeof c->unknown, "%.60s", key);
        return MHD_NO;
    }
    if (part->n + size + 1 > part->cap) {
        size_t cap = part->cap ? part->cap * 2 : 65536;
        while (cap < part->n + size + 1) cap *= 2;
        char *np = realloc(part->p, cap);
        if (!np) {
            c->oom = 1;
            return MHD_NO;
        }
        part->p = np;
        part->cap = cap;
    }
    memcpy(part->p + part->n, data, size);
    part->n += size;
    part->p[part->n] = '\0';
    return MHD_YES;
}

int cvr_form_parse_multipart(cvr_http_req_t *req, cvr_req_mode_t mode, cvr_render_request_t *r,
                             cvr_err_t *e)
{
    mp_ctx_t c;
    memset(&c, 0, sizeof c);
    cvr_request_init(r);
    struct MHD_PostProcessor *pp = MHD_create_post_processor(req->conn, 65536, mp_iter, &c);
    int rc = 0;
    if (!pp) {
        rc = cvr_err_set(e, CVR_EINVAL, "", "multipart/form-data body without a usable boundary");
        goto out;
    }
    int ok = MHD_post_process(pp, req->body, req->body_len) == MHD_YES;
    ok &= MHD_destroy_post_processor(pp) == MHD_YES;
    if (c.unknown[0]) {
        rc = cvr_err_set(e, CVR_EUNKNOWN, c.unknown, "unknown part '%s' (allowed: request, vertices)", c.unknown);
        goto out;
    }
    if (c.unnamed) {
        rc = cvr_err_set(e, CVR_EINVAL, "", "a multipart part without a name (Content-Disposition: form-data; name=...)");
        goto out;
    }
    if (c.oom) {
        rc = cvr_err_set(e, CVR_ENOMEM, "", "out of memory reading the multipart body");
        goto out;
    }
    if (!ok) {
        rc = cvr_err_set(e, CVR_EINVAL, "", "malformed multipart/form-data body");
        goto out;
    }
    if (!c.request.p) {
        rc = cvr_err_set(e, CVR_EMISSING, "request", "a multipart render needs a part named 'request' (the JSON)");
        goto out;
    }
    if ((rc = cvr_request_parse(c.request.p, c.request.n, mode, r, e))) goto out;
    if (c.vertices.p) {
        if (r->vertices) {
            rc = cvr_err_set(e, CVR_EINVAL, "vertices", "vertices given both in the JSON and as a part");
        } else if (c.vertices.n == 0 || c.vertices.n % 12) {
            rc = cvr_err_set(e, CVR_ESIZE, "vertices",
                             "vertices part of %zu bytes is not a whole number of float32 xyz triples", c.vertices.n);
        } else {
            int64_t bad;
            const float *v = (const float *)(void *)c.vertices.p;   /* malloc'ed: aligned */
            if (!cvr_all_finite(v, (int64_t)(c.vertices.n / 4), &bad)) {
                char f[48];
                snprintf(f, sizeof f, "vertices[%lld]", (long long)bad);
                rc = cvr_err_set(e, CVR_ENONFINITE, f, "%s is not finite (NaN or Inf)", f);
            } else {
                r->vertices = (float *)(void *)c.vertices.p;
                r->n_vertex_floats = (int64_t)(c.vertices.n / 4);
                c.vertices.p = NULL;   /* moved into the request */
            }
        }
        if (rc) cvr_request_free(r);
    }
out:
    free(c.request.p);
    free(c.vertices.p);
    return rc;
}

/* ===================================================================== */
/* GET /v1/render?grid=...&width=...                                     */
/* ===================================================================== */

/* Query parameters -> the JSON request object: camera ones go into a
 * "camera" object, "preset" into "transfer_function". */
typedef struct get_args {
    json_t *root, *camera, *tf;
    char    bad[64];
    int     code;
    char    msg[200];
} get_args_t;

static int get_param(void *arg, const char *k, const char *v)
{
    get_args_t *g = arg;
    static const char *const ints[] = { "width", "height", "png_compression", NULL };
    static const char *const cams[] = { "azimuth", "elevation", "zoom", NULL };
    snprintf(g->bad, sizeof g->bad, "%.60s", k);
    json_t *target = g->root;
    const char *key = k;
    for (const char *const *c = cams; *c; c++)
        if (!strcmp(k, *c)) target = g->camera;
    if (!strcmp(k, "preset")) target = g->tf, key = "preset";
    if (json_object_get(target, key)) {
        g->code = CVR_EINVAL;
        snprintf(g->msg, sizeof g->msg, "query parameter '%.60s' is given twice", k);
        return 1;
    }
    int is_int = 0, is_num = target == g->camera;
    for (const char *const *c = ints; *c; c++)
        if (!strcmp(k, *c)) is_int = 1;
    if (is_int) {
        char *end;
        errno = 0;
        long long x = strtoll(v, &end, 10);
        if (errno || !*v || *end) {
            g->code = CVR_ETYPE;
            snprintf(g->msg, sizeof g->msg, "%.60s must be an integer, not '%.60s'", k, v);
            return 1;
        }
        json_object_set_new(target, key, json_integer(x));
    } else if (is_num) {
        char *end;
        double d = strtod(v, &end);
        if (!*v || *end || !isfinite(d)) {
            g->code = CVR_ETYPE;
            snprintf(g->msg, sizeof g->msg, "%.60s must be a finite number, not '%.60s'", k, v);
            return 1;
        }
        json_object_set_new(target, key, json_real(d));
    } else if (!strcmp(k, "grid") || !strcmp(k, "field") || !strcmp(k, "preset")) {
        json_t *s = json_string(v);
        if (!s) {
            g->code = CVR_EINVAL;
            snprintf(g->msg, sizeof g->msg, "%.60s is not valid UTF-8", k);
            return 1;
        }
        json_object_set_new(target, key, s);
    } else if (!strcmp(k, "shading")) {   /* 1/true or 0/false: the defaults of the "shading" member */
        const int on = !strcmp(v, "1") || !strcmp(v, "true");
        if (!on && strcmp(v, "0") && strcmp(v, "false")) {
            g->code = CVR_ETYPE;
            snprintf(g->msg, sizeof g->msg, "shading must be 1, 0, true or false, not '%.60s'", v);
            return 1;
        }
        json_object_set_new(target, key, json_boolean(on));
    } else {
        g->code = CVR_EUNKNOWN;
        snprintf(g->msg, sizeof g->msg,
                 "unknown query parameter '%.60s' (allowed: grid, width, height, field, azimuth, "
                 "elevation, zoom, preset, shading, png_compression)", k);
        return 1;
    }
    return 0;
}

int cvr_form_parse_query(cvr_http_req_t *req, cvr_render_request_t *r, cvr_err_t *err)
{
    cvr_request_init(r);
    get_args_t g = { json_object(), json_object(), json_object(), "", 0, "" };
    int rc = 0;
    if (!g.root || !g.camera || !g.tf) {
        rc = cvr_err_set(err, CVR_ENOMEM, "", "out of memory");
    } else if (cvr_http_query_each(req, get_param, &g)) {
        rc = cvr_err_set(err, g.code, g.bad, "%s", g.msg);
    } else {
        if (json_object_size(g.camera)) json_object_set(g.root, "camera", g.camera);
        if (json_object_size(g.tf)) json_object_set(g.root, "transfer_function", g.tf);
        rc = cvr_request_parse_value(g.root, CVR_REQ_BY_ID, r, err);
        /* Name the query parameter, not the JSON path it became. */
        const char *dot = rc && err ? strchr(err->field, '.') : NULL;
        if (dot && (!strncmp(err->field, "camera.", 7) || !strncmp(err->field, "transfer_function.", 18)))
            memmove(err->field, dot + 1, strlen(dot + 1) + 1);
    }
    json_decref(g.root);
    json_decref(g.camera);
    json_decref(g.tf);
    return rc;
}
