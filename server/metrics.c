/* metrics.c - counters behind GET /metrics.
 *
 * Request counters live in a small open table keyed by (endpoint, status):
 * about 15 endpoints x a few statuses; a full table stops adding keys
 * (counted in cvrd_metrics_dropped_total) rather than allocating.  The
 * render latency histogram has fixed buckets in seconds, chosen around the
 * 30 ms render target.  Text is built into a growable buffer.
 */
#include "metrics.h"

#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define MAX_KEYS 128

static const double BUCKETS[] = { 0.005, 0.01, 0.02, 0.03, 0.05, 0.075, 0.1, 0.25, 0.5, 1, 2.5, 5, 10 };
#define NBUCKETS (sizeof BUCKETS / sizeof BUCKETS[0])

typedef struct key {
    char     endpoint[32];
    int      status;
    uint64_t count;
} key_t_;

struct cvr_metrics {
    pthread_mutex_t mu;
    key_t_   keys[MAX_KEYS];
    int      nkeys;
    uint64_t dropped;
    uint64_t hist[NBUCKETS + 1];   /* non-cumulative; last = +Inf */
    double   hist_sum;
    uint64_t renders, renders_failed, renders_canceled, rejected, tiles, updates, shared_found;
    double   phase_ms[5];          /* entry traversal composite render encode */
};

int cvr_metrics_create(cvr_metrics_t **out)
{
    cvr_metrics_t *m = calloc(1, sizeof *m);
    if (!m) return -1;
    pthread_mutex_init(&m->mu, NULL);
    *out = m;
    return 0;
}

void cvr_metrics_destroy(cvr_metrics_t *m)
{
    if (!m) return;
    pthread_mutex_destroy(&m->mu);
    free(m);
}

void cvr_metrics_request(cvr_metrics_t *m, const char *endpoint, int status)
{
    pthread_mutex_lock(&m->mu);
    int i;
    for (i = 0; i < m->nkeys; i++)
        if (m->keys[i].status == status && !strcmp(m->keys[i].endpoint, endpoint)) break;
    if (i == m->nkeys) {
        if (m->nkeys == MAX_KEYS) {
            m->dropped++;
            pthread_mutex_unlock(&m->mu);
            return;
        }
        snprintf(m->keys[i].endpoint, sizeof m->keys[i].endpoint, "%s", endpoint);
        m->keys[i].status = status;
        m->nkeys++;
    }
    m->keys[i].count++;
    pthread_mutex_unlock(&m->mu);
}

void cvr_metrics_render(cvr_metrics_t *m, double total_ms, double entry_ms, double traversal_ms,
                        double composite_ms, double render_ms, double encode_ms, uint64_t tiles)
{
    double s = total_ms / 1000.0;
    size_t b = 0;
    while (b < NBUCKETS && s > BUCKETS[b]) b++;
    pthread_mutex_lock(&m->mu);
    m->hist[b]++;
    m->hist_sum += s;
    m->renders++;
    m->tiles += tiles;
    m->phase_ms[0] += entry_ms;
    m->phase_ms[1] += traversal_ms;
    m->phase_ms[2] += composite_ms;
    m->phase_ms[3] += render_ms;
    m->phase_ms[4] += encode_ms;
    pthread_mutex_unlock(&m->mu);
}

void cvr_metrics_render_failed(cvr_metrics_t *m, int canceled)
{
    pthread_mutex_lock(&m->mu);
    if (canceled) m->renders_canceled++;
    else m->renders_failed++;
    pthread_mutex_unlock(&m->mu);
}

void cvr_metrics_rejected(cvr_metrics_t *m)
{
    pthread_mutex_lock(&m->mu);
    m->rejected++;
    pthread_mutex_unlock(&m->mu);
}

void cvr_metrics_update(cvr_metrics_t *m)
{
    pthread_mutex_lock(&m->mu);
    m->updates++;
    pthread_mutex_unlock(&m->mu);
}

void cvr_metrics_shared_found(cvr_metrics_t *m)
{
    pthread_mutex_lock(&m->mu);
    m->shared_found++;
    pthread_mutex_unlock(&m->mu);
}

typedef struct sbuf {
    char  *p;
    size_t len, cap;
    int    oom;
} sbuf_t;

static void put(sbuf_t *b, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static void put(sbuf_t *b, const char *fmt, ...)
{
    if (b->oom) return;
    for (;;) {
        va_list ap;
        va_start(ap, fmt);
        int n = vsnprintf(b->p + b->len, b->cap - b->len, fmt, ap);
        va_end(ap);
        if (n < 0) {
            b->oom = 1;
            return;
        }
        if ((size_t)n < b->cap - b->len) {
            b->len += (size_t)n;
            return;
        }
        size_t cap = b->cap * 2 + (size_t)n;
        char *np = realloc(b->p, cap);
        if (!np) {
            b->oom = 1;
            return;
        }
        b->p = np;
        b->cap = cap;
    }
}

/* One unlabelled metric: its HELP and TYPE lines and its value. */
static void put_one(sbuf_t *b, const char *name, const char *type, const char *help, unsigned long long v)
{
    put(b, "# HELP %s %s\n# TYPE %s %s\n%s %llu\n", name, help, name, type, name, v);
}

char *cvr_metrics_text(cvr_metrics_t *m, const cvr_metrics_gauges_t *g, size_t *len)
{
    sbuf_t b = { malloc(8192), 0, 8192, 0 };
    if (!b.p) return NULL;
    pthread_mutex_lock(&m->mu);
    put(&b, "# HELP cvrd_requests_total HTTP requests by endpoint and status.\n"
            "# TYPE cvrd_requests_total counter\n");
    for (int i = 0; i < m->nkeys; i++)
        put(&b, "cvrd_requests_total{endpoint=\"%s\",status=\"%d\"} %llu\n", m->keys[i].endpoint,
            m->keys[i].status, (unsigned long long)m->keys[i].count);
    put(&b, "# HELP cvrd_render_duration_seconds Render request latency (queue + render + encode).\n"
            "# TYPE cvrd_render_duration_seconds histogram\n");
    uint64_t cum = 0;
    for (size_t i = 0; i < NBUCKETS; i++) {
        cum += m->hist[i];
        put(&b, "cvrd_render_duration_seconds_bucket{le=\"%g\"} %llu\n", BUCKETS[i], (unsigned long long)cum);
    }
    cum += m->hist[NBUCKETS];
    put(&b, "cvrd_render_duration_seconds_bucket{le=\"+Inf\"} %llu\n", (unsigned long long)cum);
    put(&b, "cvrd_render_duration_seconds_sum %.6f\n", m->hist_sum);
    put(&b, "cvrd_render_duration_seconds_count %llu\n", (unsigned long long)cum);
    static const char *const phases[5] = { "entry", "traversal", "composite", "render", "encode" };
    put(&b, "# HELP cvrd_render_phase_seconds_total Time spent per render phase (render = whole core render).\n"
            "# TYPE cvrd_render_phase_seconds_total counter\n");
    for (int i = 0; i < 5; i++)
        put(&b, "cvrd_render_phase_seconds_total{phase=\"%s\"} %.6f\n", phases[i], m->phase_ms[i] / 1000.0);
    put(&b, "# HELP cvrd_renders_total Renders by result.\n# TYPE cvrd_renders_total counter\n"
            "cvrd_renders_total{result=\"ok\"} %llu\ncvrd_renders_total{result=\"error\"} %llu\n"
            "cvrd_renders_total{result=\"canceled\"} %llu\n",
        (unsigned long long)m->renders, (unsigned long long)m->renders_failed,
        (unsigned long long)m->renders_canceled);
    put_one(&b, "cvrd_renders_rejected_total", "counter", "Renders refused with 503 because the queue was full.", m->rejected);
    put_one(&b, "cvrd_tiles_rendered_total", "counter", "Tile jobs of completed renders.", m->tiles);
    put_one(&b, "cvrd_grid_updates_total", "counter", "New generations published through the API.", m->updates);
    put_one(&b, "cvrd_shared_faces_found_total", "counter",
            "Renders with walls that found the shared face cells (new vertices or walls; others reuse them).",
            m->shared_found);
    put_one(&b, "cvrd_metrics_dropped_total", "counter", "Request counter keys dropped (table full).", m->dropped);
    pthread_mutex_unlock(&m->mu);
    put_one(&b, "cvrd_render_queue_depth", "gauge", "Renders admitted (running or waiting for workers).", g->queue_depth);
    put_one(&b, "cvrd_render_queue_capacity", "gauge", "Renders admitted before 503 (--max-queue).", g->queue_capacity);
    put_one(&b, "cvrd_connections", "gauge", "Open HTTP connections.", g->connections);
    put_one(&b, "cvrd_pool_threads", "gauge", "Worker threads of the render pool.", g->pool_threads);
    put_one(&b, "cvrd_grids", "gauge", "Grids in shared memory.", g->grids);
    put_one(&b, "cvrd_shm_bytes", "gauge", "Shared memory in use by grids (allocated pages).", g->shm_bytes);
    if (b.oom) {
        free(b.p);
        return NULL;
    }
    *len = b.len;
    return b.p;
}
