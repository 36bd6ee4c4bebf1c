/* conns.h - the open connections of the HTTP transport: how many, from
 * where, and in which phase, so that no client can hold the daemon by
 * being slow.
 *
 * libmicrohttpd's own timeout is an idle timeout (it restarts on every
 * byte), so a client trickling one header line every few seconds would
 * keep its connection - and its thread - forever.  This table bounds the
 * whole phase instead: a request head must be complete within
 * header_timeout of the connection opening or of its previous response,
 * a body within body_timeout of its head.  A watcher thread shuts down the
 * socket of a connection whose phase is late (libmicrohttpd then sees the
 * end of the stream and closes the connection itself).
 *
 * Limits are per connection, decided when it opens: over max_connections
 * (or max_per_ip from its address) a newcomer first takes the place of the
 * connection that has waited longest for a request head (at least grace_ms;
 * an idle keep-alive or a slow client), else it is marked over the limit
 * and its requests are answered 503.  Connections already open never
 * become over the limit.
 */
#ifndef CVR_CONNS_H
#define CVR_CONNS_H

#include <sys/socket.h>

typedef struct cvr_conns cvr_conns_t;
typedef struct cvr_conn cvr_conn_t;

typedef enum {
    CVR_CONN_WAITING = 0,   /* no request, or its head still arriving */
    CVR_CONN_BODY,          /* head in, body arriving */
    CVR_CONN_BUSY,          /* request complete: handled, response being sent */
} cvr_conn_phase_t;

typedef enum {
    CVR_CONN_WITHIN = 0,
    CVR_CONN_OVER_TOTAL,    /* opened while max_connections were open */
    CVR_CONN_OVER_ADDRESS,  /* opened while max_per_ip were open from its address */
} cvr_conn_limit_t;

typedef struct cvr_conns_config {
    unsigned max_connections;   /* >= 1 */
    unsigned max_per_ip;        /* 0: no limit per address */
    unsigned header_timeout_ms;
    unsigned body_timeout_ms;
    unsigned grace_ms;          /* a waiting connection younger than this is never displaced */
} cvr_conns_config_t;

typedef struct cvr_conns_stats {
    unsigned long long header_timeouts, body_timeouts, displaced, over_limit;
} cvr_conns_stats_t;

/* 0 and *out (the watcher thread runs), or -1. */
int  cvr_conns_create(const cvr_conns_config_t *cfg, cvr_conns_t **out);
void cvr_conns_destroy(cvr_conns_t *t);   /* NULL no-op; joins the watcher */

/* A connection opened on socket fd from addr: a new entry (phase WAITING),
 * or NULL when out of memory.  May shut down another connection's socket
 * to make room (see above). */
cvr_conn_t *cvr_conns_open(cvr_conns_t *t, int fd, const struct sockaddr *addr);
/* The connection is closing (before its socket is closed: from then on
 * the watcher never touches the fd).  NULL no-op. */
void cvr_conns_close(cvr_conns_t *t, cvr_conn_t *c);
/* A phase begins now.  NULL no-op. */
void cvr_conns_phase(cvr_conns_t *t, cvr_conn_t *c, cvr_conn_phase_t phase);
cvr_conn_limit_t cvr_conns_limit(const cvr_conn_t *c);

/* Open connections (not yet closing), and the counters of closed ones. */
int  cvr_conns_count(cvr_conns_t *t);
void cvr_conns_stats(cvr_conns_t *t, cvr_conns_stats_t *out);

#endif
