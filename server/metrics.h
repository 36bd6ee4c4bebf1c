/* metrics.h - the daemon's counters and their Prometheus text exposition
 * (GET /metrics, text format 0.0.4).
 *
 * Requests are counted by (endpoint, status); renders feed a latency
 * histogram, per-phase time totals and a tile counter; gauges (queue depth,
 * connections, grids, shared-memory bytes) are sampled by the caller when
 * the page is built.  All updates are thread-safe (one mutex; a handful of
 * additions per request).
 */
#ifndef CVR_METRICS_H
#define CVR_METRICS_H

#include <stddef.h>
#include <stdint.h>

typedef struct cvr_metrics cvr_metrics_t;

typedef struct cvr_metrics_gauges {
    int      queue_depth;      /* renders admitted (running + waiting) */
    int      queue_capacity;   /* --max-queue */
    int      connections;      /* open HTTP connections */
    int      pool_threads;
    int      grids;
    uint64_t shm_bytes;
} cvr_metrics_gauges_t;

int  cvr_metrics_create(cvr_metrics_t **out);
void cvr_metrics_destroy(cvr_metrics_t *m);   /* NULL no-op */

/* One finished request.  endpoint is a fixed route name ("render", ...). */
void cvr_metrics_request(cvr_metrics_t *m, const char *endpoint, int status);

/* One finished render: phase times (ms) and tiles. */
void cvr_metrics_render(cvr_metrics_t *m, double total_ms, double entry_ms, double traversal_ms,
                        double composite_ms, double render_ms, double encode_ms, uint64_t tiles);
void cvr_metrics_render_failed(cvr_metrics_t *m, int canceled);
void cvr_metrics_rejected(cvr_metrics_t *m);     /* 503: queue full */
void cvr_metrics_update(cvr_metrics_t *m);       /* one new generation via the API */
void cvr_metrics_shared_found(cvr_metrics_t *m); /* a render with walls found the shared face cells */

/* The exposition text (malloc'ed, caller frees), or NULL. */
char *cvr_metrics_text(cvr_metrics_t *m, const cvr_metrics_gauges_t *g, size_t *len);

#endif
