/* http.c - libmicrohttpd glue: listening socket, per-request context, body
 * collection, response building, request accounting.
 *
 * Threading: MHD_USE_THREAD_PER_CONNECTION, so the access handler may block
 * (a render waits for its tiles) without stalling other clients.  Idle
 * connections time out (--timeout, libmicrohttpd's own); the connection
 * table (conns.c) bounds the connections in total and per address and the
 * time a request head and body may take.  A request's life: first handler
 * call (headers) -> early callback -> body chunks appended up to max_body
 * -> last call -> handle callback -> response queued -> request-completed
 * notification -> done callback (log line, metrics) -> context freed.
 */
#include "http.h"

#include <arpa/inet.h>
#include <errno.h>
#include <microhttpd.h>
#include <netdb.h>
#include <netinet/in.h>
#include <stdarg.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <unistd.h>

#include "conns.h"
#include "cvr_clock.h"
#include "hangup.h"
#include "log.h"

/* Connections over the limit that libmicrohttpd still accepts, so that a
 * newcomer can take the place of a slow connection or be told 503 with the
 * limit named, instead of a silent reset. */
#define CONNECTION_RESERVE 8
/* A connection that waited less than this for its request head is never
 * displaced by a newcomer: a client that just connected is sending it. */
#define DISPLACE_GRACE_MS 1000

struct cvr_http {
    cvr_http_config_t  cfg;
    struct MHD_Daemon *mhd;
    cvr_hangup_t      *hangup;
    cvr_conns_t       *conns;
    int                listen_fd;
    char               address[80];
    atomic_int         inflight;
};

/* Per connection (libmicrohttpd's socket context). */
typedef struct http_conn {
    cvr_conn_t *entry;        /* in h->conns */
    int         nul_in_url;   /* the current request's URL decoded a NUL (%00) */
} http_conn_t;

static http_conn_t *conn_of(struct MHD_Connection *conn)
{
    const union MHD_ConnectionInfo *ci = MHD_get_connection_info(conn, MHD_CONNECTION_INFO_SOCKET_CONTEXT);
    return ci ? ci->socket_context : NULL;
}

void cvr_http_resp_header(cvr_http_resp_t *resp, const char *name, const char *fmt, ...)
{
    if (resp->nheaders >= CVR_HTTP_MAX_HEADERS) return;
    int i = resp->nheaders++;
    snprintf(resp->headers[i].name, sizeof resp->headers[i].name, "%s", name);
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(resp->headers[i].value, sizeof resp->headers[i].value, fmt, ap);
    va_end(ap);
}

const char *cvr_http_header(const cvr_http_req_t *req, const char *name)
{
    return MHD_lookup_connection_value(req->conn, MHD_HEADER_KIND, name);
}

typedef struct query_iter {
    int (*cb)(void *, const char *, const char *);
    void *arg;
    int   rc;
} query_iter_t;

static enum MHD_Result query_cb(void *cls, enum MHD_ValueKind kind, const char *key, const char *value)
{
    (void)kind;
    query_iter_t *it = cls;
    it->rc = it->cb(it->arg, key, value ? value : "");
    return it->rc ? MHD_NO : MHD_YES;
}

int cvr_http_query_each(const cvr_http_req_t *req,
                        int (*cb)(void *arg, const char *key, const char *value), void *arg)
{
    query_iter_t it = { cb, arg, 0 };
    MHD_get_connection_values(req->conn, MHD_GET_ARGUMENT_KIND, query_cb, &it);
    return it.rc;
}

/* ---- responses --------------------------------------------------------- */

static enum MHD_Result send_resp(cvr_http_req_t *req, cvr_http_resp_t *resp)
{
    if (resp->abort) {
        free(resp->body);
        if (resp->fd >= 0) close(resp->fd);
        if (!req->status) req->status = 499;
        return MHD_NO;
    }
    struct MHD_Response *r;
    if (resp->fd >= 0) {
        r = MHD_create_response_from_fd64(resp->fd_size, resp->fd);
        req->bytes = resp->fd_size;
        if (!r) close(resp->fd);
        free(resp->body);
    } else {
        /* MHD frees the body with free() once sent. */
        r = MHD_create_response_from_buffer(resp->len, resp->body ? resp->body : (void *)"",
                                            resp->body ? MHD_RESPMEM_MUST_FREE : MHD_RESPMEM_PERSISTENT);
        if (!r) free(resp->body);
        req->bytes = resp->len;
    }
    if (!r) {
        req->status = 500;
        return MHD_NO;
    }
    if (resp->content_type) MHD_add_response_header(r, MHD_HTTP_HEADER_CONTENT_TYPE, resp->content_type);
    for (int i = 0; i < resp->nheaders; i++)
        MHD_add_response_header(r, resp->headers[i].name, resp->headers[i].value);
    if (resp->close) MHD_add_response_header(r, MHD_HTTP_HEADER_CONNECTION, "close");
    req->status = resp->status;
    enum MHD_Result ok = MHD_queue_response(req->conn, (unsigned)resp->status, r);
    MHD_destroy_response(r);
    return ok;
}

static void resp_init(cvr_http_resp_t *resp)
{
    memset(resp, 0, sizeof *resp);
    resp->fd = -1;
}

/* ---- the access handler ------------------------------------------------ */

static int append_body(cvr_http_t *h, cvr_http_req_t *req, const char *data, size_t n)
{
    if (req->body_overflow) return 0;
    if (req->body_len + n > h->cfg.max_body) {
        /* Chunked upload past the limit: discard the rest, answer 413 at
         * the end (MHD cannot answer in the middle of a body). */
        req->body_overflow = 1;
        free(req->body);
        req->body = NULL;
        req->body_len = req->body_cap = 0;
        return 0;
    }
    if (req->body_len + n + 1 > req->body_cap) {
        size_t cap = req->body_cap ? req->body_cap : 16384;
        while (cap < req->body_len + n + 1) cap *= 2;
        if (cap > h->cfg.max_body + 1) cap = h->cfg.max_body + 1;
        char *nb = realloc(req->body, cap);
        if (!nb) return -1;
        req->body = nb;
        req->body_cap = cap;
    }
    memcpy(req->body + req->body_len, data, n);
    req->body_len += n;
    req->body[req->body_len] = '\0';
    return 0;
}

static enum MHD_Result access_cb(void *cls, struct MHD_Connection *conn, const char *url,
                                 const char *method, const char *version, const char *upload_data,
                                 size_t *upload_data_size, void **con_cls)
{
    (void)version;
    cvr_http_t *h = cls;
    cvr_http_req_t *req = *con_cls;
    if (!req) {
        req = calloc(1, sizeof *req);
        if (!req) return MHD_NO;
        req->conn = conn;
        /* Own copies: the done callback logs them after MHD moved on. */
        snprintf(req->method_buf, sizeof req->method_buf, "%s", method);
        req->path_copy = strdup(url);
        if (!req->path_copy) {
            free(req);
            return MHD_NO;
        }
        req->method = req->method_buf;
        req->path = req->path_copy;
        req->t0_ms = cvr_now_ms();
        http_conn_t *hc = conn_of(conn);
        if (hc) {
            req->conn_limit = cvr_conns_limit(hc->entry);
            req->nul_in_url = hc->nul_in_url;
        }
        req->connections = cvr_conns_count(h->conns);
        req->hangup_handle = -1;
        req->content_length = -1;
        const char *cl = MHD_lookup_connection_value(conn, MHD_HEADER_KIND, MHD_HTTP_HEADER_CONTENT_LENGTH);
        if (cl) {
            char *end;
            errno = 0;
            long long v = strtoll(cl, &end, 10);
            if (!errno && end != cl && *end == '\0' && v >= 0) req->content_length = v;
        }
        *con_cls = req;
        atomic_fetch_add(&h->inflight, 1);
        cvr_http_resp_t resp;
        resp_init(&resp);
        if (h->cfg.early && h->cfg.early(h->cfg.ctx, req, &resp)) {
            /* Answered from the headers; MHD closes the connection if a
             * body was announced and not read. */
            if (hc) cvr_conns_phase(h->conns, hc->entry, CVR_CONN_BUSY);
            return send_resp(req, &resp);
        }
        /* The head is in; a body (announced, or chunked) now has its own
         * deadline. */
        int body = req->content_length > 0 ||
                   MHD_lookup_connection_value(conn, MHD_HEADER_KIND, MHD_HTTP_HEADER_TRANSFER_ENCODING);
        if (hc) cvr_conns_phase(h->conns, hc->entry, body ? CVR_CONN_BODY : CVR_CONN_BUSY);
        /* Pre-size from Content-Length, but only up to 4 MiB: a client that
         * announces a big body and sends nothing should not pin memory. */
        if (req->content_length > 0 && (size_t)req->content_length <= h->cfg.max_body) {
            size_t want = (size_t)req->content_length + 1;
            if (want > (4u << 20)) want = 4u << 20;
            req->body = malloc(want);
            if (req->body) req->body_cap = want;
        }
        return MHD_YES;
    }
    if (*upload_data_size) {
        int rc = append_body(h, req, upload_data, *upload_data_size);
        *upload_data_size = 0;
        return rc ? MHD_NO : MHD_YES;
    }
    if (!req->body) {
        req->body = malloc(1);
        if (!req->body) return MHD_NO;
        req->body[0] = '\0';
        req->body_cap = 1;
    }
    http_conn_t *hc = conn_of(conn);
    if (hc) cvr_conns_phase(h->conns, hc->entry, CVR_CONN_BUSY);
    /* Watch the socket while the request is processed: a render cancels
     * its tiles when the client goes away. */
    const union MHD_ConnectionInfo *ci = MHD_get_connection_info(conn, MHD_CONNECTION_INFO_CONNECTION_FD);
    if (ci) req->hangup_handle = cvr_hangup_watch(h->hangup, ci->connect_fd, &req->cancel);
    cvr_http_resp_t resp;
    resp_init(&resp);
    h->cfg.handle(h->cfg.ctx, req, &resp);
    cvr_hangup_unwatch(h->hangup, req->hangup_handle);
    req->hangup_handle = -1;
    return send_resp(req, &resp);
}

static void completed_cb(void *cls, struct MHD_Connection *conn, void **con_cls,
                         enum MHD_RequestTerminationCode toe)
{
    cvr_http_t *h = cls;
    http_conn_t *hc = conn_of(conn);
    if (hc) {
        /* The connection waits for its next request from now on. */
        cvr_conns_phase(h->conns, hc->entry, CVR_CONN_WAITING);
        hc->nul_in_url = 0;
    }
    cvr_http_req_t *req = *con_cls;
    if (!req) return;
    if (toe != MHD_REQUEST_TERMINATED_COMPLETED_OK && req->status == 0) req->status = 499;
    if (h->cfg.done) h->cfg.done(h->cfg.ctx, req);
    free(req->body);
    free(req->path_copy);
    free(req);
    *con_cls = NULL;
    atomic_fetch_sub(&h->inflight, 1);
}

static void connection_cb(void *cls, struct MHD_Connection *conn, void **socket_context,
                          enum MHD_ConnectionNotificationCode toe)
{
    cvr_http_t *h = cls;
    if (toe == MHD_CONNECTION_NOTIFY_STARTED) {
        http_conn_t *hc = calloc(1, sizeof *hc);
        const union MHD_ConnectionInfo *fd = MHD_get_connection_info(conn, MHD_CONNECTION_INFO_CONNECTION_FD);
        const union MHD_ConnectionInfo *ad = MHD_get_connection_info(conn, MHD_CONNECTION_INFO_CLIENT_ADDRESS);
        if (hc && fd) hc->entry = cvr_conns_open(h->conns, fd->connect_fd, ad ? ad->client_addr : NULL);
        if (hc && !hc->entry) {
            free(hc);
            hc = NULL;   /* out of memory: the connection goes unaccounted */
        }
        *socket_context = hc;
    } else {
        http_conn_t *hc = *socket_context;
        if (hc) cvr_conns_close(h->conns, hc->entry);
        free(hc);
        *socket_context = NULL;
    }
}

/* libmicrohttpd's unescaping of the URL and the query, with one change: a
 * decoded NUL would silently cut the string short ("/v1/grids/a%00b" would
 * name grid "a"), so the string is left undecoded and the request is marked
 * for a 400. */
static size_t unescape_cb(void *cls, struct MHD_Connection *conn, char *s)
{
    (void)cls;
    size_t len = strlen(s);
    for (const char *p = s; (p = strchr(p, '%')); p++)
        if (p[1] == '0' && p[2] == '0') {
            http_conn_t *hc = conn_of(conn);
            if (hc) hc->nul_in_url = 1;
            return len;
        }
    return MHD_http_unescape(s);
}

static void mhd_logger(void *cls, const char *fmt, va_list ap)
{
    (void)cls;
    char buf[512];
    vsnprintf(buf, sizeof buf, fmt, ap);
    size_t n = strlen(buf);
    while (n && (buf[n - 1] == '\n' || buf[n - 1] == '\r')) buf[--n] = '\0';
    cvr_log(CVR_LOG_DEBUG, "libmicrohttpd: %s", buf);
}

/* ---- listening --------------------------------------------------------- */

/* Split "host:port" / "[v6]:port" / ":port". */
static int split_listen(const char *listen, char *host, size_t hostsz, char *port, size_t portsz,
                        cvr_err_t *err)
{
    const char *colon;
    if (listen[0] == '[') {
        const char *close = strchr(listen, ']');
        if (!close || close[1] != ':')
            return cvr_err_set(err, CVR_EINVAL, "listen", "--listen '%s': expected [ADDRESS]:PORT", listen);
        snprintf(host, hostsz, "%.*s", (int)(close - listen - 1), listen + 1);
        colon = close + 1;
    } else {
        colon = strrchr(listen, ':');
        if (!colon) return cvr_err_set(err, CVR_EINVAL, "listen", "--listen '%s': expected HOST:PORT", listen);
        snprintf(host, hostsz, "%.*s", (int)(colon - listen), listen);
    }
    snprintf(port, portsz, "%s", colon + 1);
    char *end;
    long p = strtol(port, &end, 10);
    if (!port[0] || *end || p < 0 || p > 65535)
        return cvr_err_set(err, CVR_EINVAL, "listen", "--listen '%s': bad port '%s'", listen, port);
    if (!host[0]) snprintf(host, hostsz, "127.0.0.1");
    return 0;
}

static int resolve(const char *listen, struct addrinfo **res, cvr_err_t *err)
{
    char host[256], port[16];
    int rc = split_listen(listen, host, sizeof host, port, sizeof port, err);
    if (rc) return rc;
    struct addrinfo hints = { .ai_family = AF_UNSPEC, .ai_socktype = SOCK_STREAM, .ai_flags = AI_PASSIVE };
    int e = getaddrinfo(host, port, &hints, res);
    if (e) return cvr_err_set(err, CVR_EINVAL, "listen", "--listen '%s': %s", listen, gai_strerror(e));
    return 0;
}

static int addr_loopback(const struct sockaddr *sa)
{
    if (sa->sa_family == AF_INET)
        return (ntohl(((const struct sockaddr_in *)sa)->sin_addr.s_addr) >> 24) == 127;
    if (sa->sa_family == AF_INET6) {
        const struct in6_addr *a = &((const struct sockaddr_in6 *)sa)->sin6_addr;
        if (IN6_IS_ADDR_LOOPBACK(a)) return 1;
        if (IN6_IS_ADDR_V4MAPPED(a)) return a->s6_addr[12] == 127;
    }
    return 0;
}

int cvr_http_parse_listen(const char *listen, int *is_loopback, cvr_err_t *err)
{
    struct addrinfo *res;
    int rc = resolve(listen, &res, err);
    if (rc) return rc;
    int lo = 1;
    for (struct addrinfo *a = res; a; a = a->ai_next) lo &= addr_loopback(a->ai_addr);
    freeaddrinfo(res);
    *is_loopback = lo;
    return 0;
}

static int bind_listen(const char *spec, int *fd_out, char *addr, size_t addrsz,
                       int *v6, cvr_err_t *err)
{
    struct addrinfo *res;
    int rc = resolve(spec, &res, err);
    if (rc) return rc;
    int fd = -1, e = 0;
    for (struct addrinfo *a = res; a; a = a->ai_next) {
        fd = socket(a->ai_family, a->ai_socktype | SOCK_CLOEXEC, a->ai_protocol);
        if (fd < 0) {
            e = errno;
            continue;
        }
        int one = 1;
        setsockopt(fd, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
        if (bind(fd, a->ai_addr, a->ai_addrlen) == 0 && listen(fd, 128) == 0) {
            *v6 = a->ai_family == AF_INET6;
            break;
        }
        e = errno;
        close(fd);
        fd = -1;
    }
    freeaddrinfo(res);
    if (fd < 0) return cvr_err_set(err, CVR_EIO, "listen", "cannot listen on %s: %s", spec, strerror(e));
    struct sockaddr_storage ss;
    socklen_t sl = sizeof ss;
    getsockname(fd, (struct sockaddr *)&ss, &sl);
    char host[INET6_ADDRSTRLEN] = "?";
    int port = 0;
    if (ss.ss_family == AF_INET) {
        struct sockaddr_in *s4 = (struct sockaddr_in *)&ss;
        inet_ntop(AF_INET, &s4->sin_addr, host, sizeof host);
        port = ntohs(s4->sin_port);
        snprintf(addr, addrsz, "%s:%d", host, port);
    } else {
        struct sockaddr_in6 *s6 = (struct sockaddr_in6 *)&ss;
        inet_ntop(AF_INET6, &s6->sin6_addr, host, sizeof host);
        port = ntohs(s6->sin6_port);
        snprintf(addr, addrsz, "[%s]:%d", host, port);
    }
    *fd_out = fd;
    return 0;
}

int cvr_http_start(const cvr_http_config_t *cfg, cvr_http_t **out, cvr_err_t *err)
{
    cvr_http_t *h = calloc(1, sizeof *h);
    if (!h) return cvr_err_set(err, CVR_ENOMEM, "", "out of memory");
    h->cfg = *cfg;
    h->listen_fd = -1;
    int v6 = 0;
    int rc = bind_listen(cfg->listen, &h->listen_fd, h->address, sizeof h->address, &v6, err);
    if (rc) goto fail;
    if (cvr_hangup_create(&h->hangup) != 0) {
        rc = cvr_err_set(err, CVR_EINTERNAL, "", "cannot start the hang-up watcher");
        goto fail;
    }
    cvr_conns_config_t cc = { .max_connections = cfg->max_connections, .max_per_ip = cfg->max_per_ip,
                              .header_timeout_ms = cfg->header_timeout_s * 1000u,
                              .body_timeout_ms = cfg->body_timeout_s * 1000u,
                              .grace_ms = DISPLACE_GRACE_MS };
    if (cvr_conns_create(&cc, &h->conns) != 0) {
        rc = cvr_err_set(err, CVR_EINTERNAL, "", "cannot start the connection watcher");
        goto fail;
    }
    unsigned flags = MHD_USE_THREAD_PER_CONNECTION | MHD_USE_INTERNAL_POLLING_THREAD | MHD_USE_POLL |
                     MHD_USE_ERROR_LOG | MHD_USE_ITC | (v6 ? MHD_USE_IPv6 : 0);
    h->mhd = MHD_start_daemon(flags, 0, NULL, NULL, access_cb, h,
                              MHD_OPTION_LISTEN_SOCKET, h->listen_fd,
                              MHD_OPTION_CONNECTION_LIMIT, cfg->max_connections + CONNECTION_RESERVE,
                              MHD_OPTION_UNESCAPE_CALLBACK, unescape_cb, h,
                              MHD_OPTION_CONNECTION_TIMEOUT, cfg->timeout_s,
                              MHD_OPTION_NOTIFY_COMPLETED, completed_cb, h,
                              MHD_OPTION_NOTIFY_CONNECTION, connection_cb, h,
                              MHD_OPTION_EXTERNAL_LOGGER, mhd_logger, h,
                              MHD_OPTION_LISTEN_BACKLOG_SIZE, 128u,
                              MHD_OPTION_END);
    if (!h->mhd) {
        rc = cvr_err_set(err, CVR_EIO, "listen", "libmicrohttpd failed to start on %s", h->address);
        goto fail;
    }
    *out = h;
    return 0;
fail:
    cvr_conns_destroy(h->conns);
    cvr_hangup_destroy(h->hangup);
    if (h->listen_fd >= 0) close(h->listen_fd);
    free(h);
    return rc;
}

const char *cvr_http_address(const cvr_http_t *h) { return h->address; }
int cvr_http_inflight(cvr_http_t *h) { return atomic_load(&h->inflight); }

void cvr_http_quiesce(cvr_http_t *h)
{
    if (!h || h->listen_fd < 0) return;
    MHD_socket fd = MHD_quiesce_daemon(h->mhd);
    if (fd != MHD_INVALID_SOCKET) close(fd);
    h->listen_fd = -1;
}

void cvr_http_stop(cvr_http_t *h)
{
    if (!h) return;
    cvr_http_quiesce(h);
    MHD_stop_daemon(h->mhd);   /* every connection reported closed */
    cvr_conns_destroy(h->conns);
    cvr_hangup_destroy(h->hangup);
    free(h);
}
