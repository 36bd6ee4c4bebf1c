/* http.h - the HTTP transport: libmicrohttpd with one thread per
 * connection (a render blocks its connection's thread while the shared
 * worker pool does the work), keep-alive, a connection limit and an idle
 * timeout.  This layer collects request bodies (bounded), times requests,
 * watches for hang-ups, and turns cvr_http_resp_t into MHD responses; what
 * a request means is the API's business (api.c), reached through three
 * callbacks: early (headers only), handle (body complete), done (logged).
 * serve.c starts and stops it; api.c and form.c read requests through it.
 */
#ifndef CVR_HTTP_H
#define CVR_HTTP_H

#include <stddef.h>
#include <stdint.h>

#include <stdatomic.h>

#include "conns.h"
#include "cvr_error.h"

struct MHD_Connection;
typedef struct cvr_http cvr_http_t;

typedef struct cvr_http_req {
    struct MHD_Connection *conn;
    const char  *method;          /* "GET", "POST", ... */
    const char  *path;            /* decoded path, no query */
    int64_t      content_length;  /* -1 if absent */
    char        *body;            /* NUL-terminated; body_len bytes */
    size_t       body_len, body_cap;
    int          body_overflow;   /* more than max_body arrived (chunked) */
    atomic_int   cancel;          /* 1 once the client hung up (set by the hang-up watcher) */
    cvr_conn_limit_t conn_limit;  /* the connection opened over a limit: answer 503 */
    int          connections;     /* connections open when the head arrived */
    int          nul_in_url;      /* the URL or query held %00: answer 400 */
    const char  *endpoint;        /* route name for metrics, set by the API */
    int          status;          /* set when a response is queued; 499 = client gone */
    uint64_t     bytes;           /* response body bytes */
    double       t0_ms;
    int          hangup_handle;
    void        *api_data;        /* free for the API */
    char         method_buf[16];  /* (storage behind method / path) */
    char        *path_copy;
} cvr_http_req_t;

#define CVR_HTTP_MAX_HEADERS 12

typedef struct cvr_http_resp {
    int         status;
    const char *content_type;
    char       *body;             /* malloc'ed; ownership passes to the transport */
    size_t      len;
    int         fd;               /* >= 0: send this file (fd_size bytes) instead; closed by us */
    uint64_t    fd_size;
    int         close;            /* add Connection: close */
    int         abort;            /* drop the connection, send nothing (client is gone) */
    int         nheaders;
    struct { char name[40]; char value[200]; } headers[CVR_HTTP_MAX_HEADERS];
} cvr_http_resp_t;

typedef struct cvr_http_config {
    const char *listen;           /* "127.0.0.1:8080", "[::1]:0", ":8080" */
    unsigned    max_connections;
    unsigned    max_per_ip;       /* connections from one address; 0: no limit */
    unsigned    timeout_s;        /* idle timeout per connection (libmicrohttpd's) */
    unsigned    header_timeout_s; /* a whole request head, from the connection's opening or previous response */
    unsigned    body_timeout_s;   /* a whole request body, from its head */
    size_t      max_body;
    /* After the headers: fill resp and return 1 to answer without reading
     * the body (auth, limits), else 0. */
    int  (*early)(void *ctx, cvr_http_req_t *req, cvr_http_resp_t *resp);
    /* The whole request is here: fill resp. */
    void (*handle)(void *ctx, cvr_http_req_t *req, cvr_http_resp_t *resp);
    /* The request is over (response sent or connection lost). */
    void (*done)(void *ctx, cvr_http_req_t *req);
    void *ctx;
} cvr_http_config_t;

/* Parse "host:port" into a printable address and loopback flag (used for
 * the --insecure rule before anything is bound).  0 or CVR_EINVAL. */
int cvr_http_parse_listen(const char *listen, int *is_loopback, cvr_err_t *err);

/* Bind and start serving.  0 and *out, or CVR_EIO/CVR_EINVAL with a message. */
int  cvr_http_start(const cvr_http_config_t *cfg, cvr_http_t **out, cvr_err_t *err);
const char *cvr_http_address(const cvr_http_t *h);   /* "127.0.0.1:8080" as bound */
void cvr_http_quiesce(cvr_http_t *h);                 /* stop accepting connections */
int  cvr_http_inflight(cvr_http_t *h);                /* requests begun, not completed */
void cvr_http_stop(cvr_http_t *h);                    /* close all, join threads; NULL no-op */

/* Request accessors (valid during the callbacks). */
const char *cvr_http_header(const cvr_http_req_t *req, const char *name);
/* Call cb(key, value) for every query parameter in order; stops when cb
 * returns non-zero and returns that value. */
int cvr_http_query_each(const cvr_http_req_t *req,
                        int (*cb)(void *arg, const char *key, const char *value), void *arg);

/* Add a response header (silently ignores more than CVR_HTTP_MAX_HEADERS). */
void cvr_http_resp_header(cvr_http_resp_t *resp, const char *name, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));

#endif
