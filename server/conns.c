/* conns.c - the connection table of conns.h.
 *
 * A doubly linked list under one mutex (at most max_connections + a few
 * entries, tens).  The watcher wakes every TICK_MS, shuts down the sockets
 * of connections whose phase is late and of connections over the limit
 * that have not sent a head within grace_ms.  Shutting a socket down is
 * safe against fd reuse because libmicrohttpd reports a connection closed
 * (cvr_conns_close, which takes the same mutex) before it closes the fd.
 */
#include "conns.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <pthread.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "cvr_clock.h"
#include "log.h"

#define TICK_MS 100

struct cvr_conn {
    int              fd;
    unsigned char    addr[16];      /* IPv4 (4 bytes, also from v4-mapped IPv6) or IPv6 */
    int              addr_len;
    char             addr_text[INET6_ADDRSTRLEN];
    cvr_conn_phase_t phase;
    double           since_ms;      /* phase start */
    cvr_conn_limit_t limit;
    int              closing;       /* shut down by us, or reported closed */
    cvr_conn_t      *prev, *next;
};

struct cvr_conns {
    cvr_conns_config_t cfg;
    pthread_mutex_t    mu;
    pthread_cond_t     cv;
    pthread_t          thread;
    int                stop;
    cvr_conn_t        *head;
    int                live;        /* entries not closing */
    cvr_conns_stats_t  stats;
};

static void set_addr(cvr_conn_t *c, const struct sockaddr *sa)
{
    if (sa && sa->sa_family == AF_INET) {
        memcpy(c->addr, &((const struct sockaddr_in *)sa)->sin_addr, 4);
        c->addr_len = 4;
    } else if (sa && sa->sa_family == AF_INET6) {
        const struct in6_addr *a = &((const struct sockaddr_in6 *)sa)->sin6_addr;
        if (IN6_IS_ADDR_V4MAPPED(a)) {
            memcpy(c->addr, a->s6_addr + 12, 4);
            c->addr_len = 4;
        } else {
            memcpy(c->addr, a->s6_addr, 16);
            c->addr_len = 16;
        }
    }
    if (c->addr_len) inet_ntop(c->addr_len == 4 ? AF_INET : AF_INET6, c->addr, c->addr_text, sizeof c->addr_text);
    else strcpy(c->addr_text, "?");
}

static int same_addr(const cvr_conn_t *a, const cvr_conn_t *b)
{
    return a->addr_len == b->addr_len && !memcmp(a->addr, b->addr, (size_t)a->addr_len);
}

/* Under mu: stop the connection's traffic; libmicrohttpd closes it. */
static void shut(cvr_conns_t *t, cvr_conn_t *c, const char *why)
{
    shutdown(c->fd, SHUT_RDWR);
    c->closing = 1;
    t->live--;
    cvr_log(CVR_LOG_INFO, "closed a connection from %s: %s", c->addr_text, why);
}

/* Under mu: the waiting connection (from c's address if same_only) that
 * has waited longest, at least grace_ms; NULL if none. */
static cvr_conn_t *oldest_waiting(cvr_conns_t *t, const cvr_conn_t *c, int same_only, double now)
{
    cvr_conn_t *best = NULL;
    for (cvr_conn_t *o = t->head; o; o = o->next) {
        if (o == c || o->closing || o->phase != CVR_CONN_WAITING) continue;
        if (same_only && !same_addr(o, c)) continue;
        if (now - o->since_ms < t->cfg.grace_ms) continue;
        if (!best || o->since_ms < best->since_ms) best = o;
    }
    return best;
}

/* Under mu: close the connection that waited longest (from c's address if
 * same_only) to make room for newcomer c.  1 if one was closed. */
static int make_room(cvr_conns_t *t, const cvr_conn_t *c, int same_only, double now)
{
    cvr_conn_t *v = oldest_waiting(t, c, same_only, now);
    if (!v) return 0;
    t->stats.displaced++;
    shut(t, v, same_only ? "it waited longest for a request head while a new connection from its address "
                           "was over the limit max_connections_per_ip"
                         : "it waited longest for a request head while a new connection was over the limit "
                           "max_connections");
    return 1;
}

cvr_conn_t *cvr_conns_open(cvr_conns_t *t, int fd, const struct sockaddr *addr)
{
    cvr_conn_t *c = calloc(1, sizeof *c);
    if (!c) return NULL;
    c->fd = fd;
    set_addr(c, addr);
    double now = cvr_now_ms();
    c->since_ms = now;
    pthread_mutex_lock(&t->mu);
    c->next = t->head;
    if (t->head) t->head->prev = c;
    t->head = c;
    t->live++;
    if (t->cfg.max_per_ip) {
        unsigned same = 0;
        for (cvr_conn_t *o = t->head; o; o = o->next) same += !o->closing && same_addr(o, c);
        if (same > t->cfg.max_per_ip && !make_room(t, c, 1, now))
            c->limit = CVR_CONN_OVER_ADDRESS;
    }
    if (!c->limit && (unsigned)t->live > t->cfg.max_connections && !make_room(t, c, 0, now))
        c->limit = CVR_CONN_OVER_TOTAL;
    if (c->limit) t->stats.over_limit++;
    pthread_mutex_unlock(&t->mu);
    return c;
}

void cvr_conns_close(cvr_conns_t *t, cvr_conn_t *c)
{
    if (!c) return;
    pthread_mutex_lock(&t->mu);
    if (!c->closing) t->live--;
    if (c->prev) c->prev->next = c->next;
    else t->head = c->next;
    if (c->next) c->next->prev = c->prev;
    pthread_mutex_unlock(&t->mu);
    free(c);
}

void cvr_conns_phase(cvr_conns_t *t, cvr_conn_t *c, cvr_conn_phase_t phase)
{
    if (!c) return;
    pthread_mutex_lock(&t->mu);
    c->phase = phase;
    c->since_ms = cvr_now_ms();
    pthread_mutex_unlock(&t->mu);
}

cvr_conn_limit_t cvr_conns_limit(const cvr_conn_t *c) { return c ? c->limit : CVR_CONN_WITHIN; }

int cvr_conns_count(cvr_conns_t *t)
{
    pthread_mutex_lock(&t->mu);
    int n = t->live;
    pthread_mutex_unlock(&t->mu);
    return n;
}

void cvr_conns_stats(cvr_conns_t *t, cvr_conns_stats_t *out)
{
    pthread_mutex_lock(&t->mu);
    *out = t->stats;
    pthread_mutex_unlock(&t->mu);
}

/* ---- the watcher --------------------------------------------------------- */

static void sweep(cvr_conns_t *t, double now)
{
    for (cvr_conn_t *c = t->head; c; c = c->next) {
        if (c->closing) continue;
        double age = now - c->since_ms;
        if (c->phase == CVR_CONN_WAITING && age > t->cfg.header_timeout_ms) {
            t->stats.header_timeouts++;
            shut(t, c, "no whole request head within the limit header_timeout");
        } else if (c->phase == CVR_CONN_BODY && age > t->cfg.body_timeout_ms) {
            t->stats.body_timeouts++;
            shut(t, c, "no whole request body within the limit body_timeout");
        } else if (c->phase == CVR_CONN_WAITING && c->limit && age > t->cfg.grace_ms) {
            /* Over the limit and slow to say what it wants: its place in
             * the reserve is worth more to the next newcomer. */
            shut(t, c, "over the connection limit and no request head within the grace period");
        }
    }
}

static void *watcher(void *arg)
{
    cvr_conns_t *t = arg;
    pthread_mutex_lock(&t->mu);
    while (!t->stop) {
        struct timespec ts;
        clock_gettime(CLOCK_REALTIME, &ts);
        ts.tv_nsec += TICK_MS * 1000000L;
        if (ts.tv_nsec >= 1000000000L) ts.tv_sec++, ts.tv_nsec -= 1000000000L;
        pthread_cond_timedwait(&t->cv, &t->mu, &ts);
        if (!t->stop) sweep(t, cvr_now_ms());
    }
    pthread_mutex_unlock(&t->mu);
    return NULL;
}

int cvr_conns_create(const cvr_conns_config_t *cfg, cvr_conns_t **out)
{
    cvr_conns_t *t = calloc(1, sizeof *t);
    if (!t) return -1;
    t->cfg = *cfg;
    if (t->cfg.max_connections < 1) t->cfg.max_connections = 1;
    pthread_mutex_init(&t->mu, NULL);
    pthread_cond_init(&t->cv, NULL);
    if (pthread_create(&t->thread, NULL, watcher, t) != 0) {
        pthread_cond_destroy(&t->cv);
        pthread_mutex_destroy(&t->mu);
        free(t);
        return -1;
    }
    *out = t;
    return 0;
}

void cvr_conns_destroy(cvr_conns_t *t)
{
    if (!t) return;
    pthread_mutex_lock(&t->mu);
    t->stop = 1;
    pthread_cond_signal(&t->cv);
    pthread_mutex_unlock(&t->mu);
    pthread_join(t->thread, NULL);
    /* Entries left belong to connections libmicrohttpd already dropped. */
    for (cvr_conn_t *c = t->head, *n; c; c = n) {
        n = c->next;
        free(c);
    }
    pthread_cond_destroy(&t->cv);
    pthread_mutex_destroy(&t->mu);
    free(t);
}
