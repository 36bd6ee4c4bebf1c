/* httpc.h - the C test clients' side of cvrd (concurrency, bench_http): a
 * libcurl easy handle bound to a base URL, requests whose reply (status,
 * body, X-Cvr-Generation, X-Cvr-Time-*) lands in a
 * caller-owned httpc_reply_t, multipart render bodies, a monotonic clock,
 * and a cvrd started on a free 127.0.0.1 port with a private shm prefix.
 * One httpc_t per thread (libcurl handles are not shared); it keeps its
 * connection alive between requests.  Loopback only, by construction.
 */
#ifndef CVR_TESTS_HTTPC_H
#define CVR_TESTS_HTTPC_H

#include <curl/curl.h>
#include <stddef.h>
#include <stdint.h>
#include <sys/types.h>

#include "cvr_clock.h"   /* cvr_now_ms(), for the callers' timings */

typedef struct httpc httpc_t;

typedef struct httpc_buf {
    char  *p;        /* NUL-terminated after n bytes once anything arrived */
    size_t n, cap;
} httpc_buf_t;

/* Reset by every request; reuse one across requests, then httpc_reply_free. */
typedef struct httpc_reply {
    long        status;       /* HTTP status, 0 when no response arrived */
    httpc_buf_t body;
    uint64_t    generation;   /* X-Cvr-Generation, 0 when absent */
    double      render_ms;    /* X-Cvr-Time-Render (the core render), 0 when absent */
    double      encode_ms;    /* X-Cvr-Time-Encode (PNG), 0 when absent */
    double      entry_ms, traversal_ms, composite_ms;   /* X-Cvr-Time-Entry/-Traversal/-Composite */
} httpc_reply_t;

/* A client of base ("http://127.0.0.1:PORT", copied) whose every request
 * gives up after timeout_s.  NULL when out of memory. */
httpc_t *httpc_create(const char *base, long timeout_s);
void     httpc_destroy(httpc_t *h);          /* NULL: no-op */
void     httpc_reply_free(httpc_reply_t *r); /* frees the body; r reusable */

/* METHOD base+path with body[0..len) (NULL: none, sent as GET unless method
 * says otherwise) and a Content-Type header when ctype is set.  0 when a
 * response arrived, whatever its status (see r->status); -1 and a line on
 * stderr when the transfer failed. */
int httpc_request(httpc_t *h, const char *method, const char *path, const char *ctype, const void *body,
                  size_t len, httpc_reply_t *r);

/* A multipart/form-data render body: part "request" (application/json,
 * json[0..json_len)) and part "vertices" (application/octet-stream,
 * nbytes of float32).  Both are copied.  Caller frees (curl_mime_free). */
curl_mime *httpc_mime_render(httpc_t *h, const char *json, size_t json_len, const void *vertices, size_t nbytes);

/* POST base+path with a multipart body (not freed).  Returns as httpc_request. */
int httpc_request_mime(httpc_t *h, const char *path, curl_mime *mime, httpc_reply_t *r);

/* ---- a cvrd of the test's own ------------------------------------------ */

typedef struct httpc_daemon {
    pid_t pid;          /* > 0 while running */
    char  url[64];      /* "http://127.0.0.1:PORT" once it listens */
    char  prefix[64];   /* its --shm-prefix, "/..." */
} httpc_daemon_t;

/* Spawn `cvrd serve --listen 127.0.0.1:0 --shm-prefix PREFIX --no-demo
 * ARGS...` (args NULL-terminated, may be NULL) with stderr to log (created
 * or truncated; it stays for a look afterwards) and stdout to /dev/null,
 * and wait up to wait_s for its "listening on" line, which names the port.
 * 0 with d filled; -1 when it did not start (no process left, d->pid 0). */
int httpc_daemon_start(httpc_daemon_t *d, const char *cvrd, const char *prefix, const char *const *args,
                       const char *log, double wait_s);

/* SIGTERM, wait, remove /dev/shm/PREFIX*.  Returns the wait status, or -1
 * when there was no daemon (d->pid <= 0: no-op). */
int httpc_daemon_stop(httpc_daemon_t *d);

#endif
