/* pool.c - fixed worker pool; short batches first, the others in turn.
 *
 * Layout: the active batches form a circular doubly linked list guarded by
 * one mutex; `rr` is where a pick starts looking.  A free worker takes one
 * job of the batch that has had the least worker time so far (finished
 * jobs plus running ones up to now), counting at most SHORT_MS: batches
 * still short go first, batches past it take turns job by job.  Why: one
 * tile of a costly render can take a second, all three stages of a small
 * render a few milliseconds; in plain turns a small render behind two
 * costly ones waited about two costly tiles for each job of its own.  And a
 * worker that ends a short batch waits LINGER_MS for its caller's next
 * stage before it starts a long job elsewhere.  The price: a stream of
 * small renders that keeps every worker busy holds the costly ones back.
 * A job claim is a scan of the active batches (as many as renders in
 * flight) under the mutex.  Invariants: for every batch, next <= njobs,
 * done <= next, and the waiter returns only when done == njobs.
 */
#include "pool.h"

#include <pthread.h>
#include <stdlib.h>
#include <unistd.h>

#include "cvr_clock.h"

#define SHORT_MS  50.0   /* worker time up to which a batch counts as short */
#define LINGER_MS 3      /* a short batch's last worker waits this long for the caller's next one */

typedef struct batch {
    cvr_job_fn          fn;
    void               *ctx;
    int                 njobs, next, done, running, max_workers, canceled;
    const atomic_int   *cancel;
    double              worked;     /* worker time of its finished jobs (ms) */
    double              run_since;  /* sum of the start times of its running jobs (ms) */
    pthread_cond_t      cv;
    struct batch       *prev, *nextb;
} batch_t;

typedef struct worker {
    cvr_pool_t     *pool;
    int             id;
    pthread_t       thread;
    cvr_pool_slot_t slots[CVR_POOL_NSLOTS];
} worker_t;

struct cvr_pool {
    pthread_mutex_t mu;
    pthread_cond_t  work_cv;
    int             nthreads, started, stop;
    batch_t        *rr;         /* NULL when no batch is active */
    worker_t       *workers;
    void           *spare;      /* cvr_pool_buf_take/give, guarded by mu */
    size_t          spare_cap;
};

static void unlink_batch(cvr_pool_t *p, batch_t *b)
{
    if (b->nextb == b) {
        p->rr = NULL;
    } else {
        b->prev->nextb = b->nextb;
        b->nextb->prev = b->prev;
        if (p->rr == b) p->rr = b->nextb;
    }
}

/* A batch's worker time at `now` (ms), running jobs included, at most SHORT_MS. */
static double batch_time(const batch_t *b, double now)
{
    const double t = b->worked + b->running * now - b->run_since;
    return t < SHORT_MS ? t : SHORT_MS;
}

/* Under p->mu: the batch with a job this worker may take that has had the
 * least worker time (the first such from rr on a tie), or NULL. */
static batch_t *pick(cvr_pool_t *p, double now)
{
    batch_t *b = p->rr, *best = NULL;
    if (!b) return NULL;
    double best_t = 0;
    do {
        if (b->next < b->njobs && b->running < b->max_workers) {
            const double t = batch_time(b, now);
            if (!best || t < best_t) best = b, best_t = t;
        }
        b = b->nextb;
    } while (b != p->rr);
    if (best) p->rr = best->nextb;   /* a tie goes to the following batch next time */
    return best;
}

/* Under p->mu: does a batch other than b have a job to hand out? */
static int others_pending(const cvr_pool_t *p, const batch_t *b)
{
    const batch_t *o = p->rr;
    if (o) do {
            if (o != b && o->next < o->njobs) return 1;
            o = o->nextb;
        } while (o != p->rr);
    return 0;
}

/* Wait on cv (monotonic clock) for at most ms milliseconds. */
static void timed_wait(pthread_cond_t *cv, pthread_mutex_t *mu, long ms)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    ts.tv_nsec += ms * 1000000L;
    if (ts.tv_nsec >= 1000000000L) ts.tv_sec++, ts.tv_nsec -= 1000000000L;
    pthread_cond_timedwait(cv, mu, &ts);
}

/* A condition variable on the monotonic clock (for timed_wait). */
static void cond_init(pthread_cond_t *cv)
{
    pthread_condattr_t ca;
    pthread_condattr_init(&ca);
    pthread_condattr_setclock(&ca, CLOCK_MONOTONIC);
    pthread_cond_init(cv, &ca);
    pthread_condattr_destroy(&ca);
}

/* Under p->mu: skip b's jobs not yet started (running ones see the flag
 * themselves: rctx.h). */
static void cancel_rest(batch_t *b)
{
    b->canceled = 1;
    b->done += b->njobs - b->next;
    b->next = b->njobs;
    if (b->done == b->njobs) pthread_cond_signal(&b->cv);
}

static void *worker_main(void *arg)
{
    worker_t *w = arg;
    cvr_pool_t *p = w->pool;
    pthread_mutex_lock(&p->mu);
    for (;;) {
        const double t0 = cvr_now_ms();
        batch_t *b = pick(p, t0);
        if (!b) {
            if (p->stop) break;
            pthread_cond_wait(&p->work_cv, &p->mu);
            continue;
        }
        if (b->cancel && atomic_load_explicit(b->cancel, memory_order_relaxed)) {
            /* Skip what is not started; running jobs see the flag too. */
            cancel_rest(b);
            continue;
        }
        int job = b->next++;
        b->running++;
        b->run_since += t0;
        pthread_mutex_unlock(&p->mu);
        b->fn(b->ctx, job, w->id);
        const double t1 = cvr_now_ms();
        pthread_mutex_lock(&p->mu);
        b->running--;
        b->run_since -= t0;
        b->worked += t1 - t0;
        if (++b->done == b->njobs) {
            /* A short batch just ended: its caller is likely to submit its
             * next stage within microseconds.  Wait for it a moment rather
             * than take a costly render's next tile and make it wait that
             * long (b may be gone once the lock is let go). */
            const int linger = b->worked < SHORT_MS && others_pending(p, b);
            pthread_cond_signal(&b->cv);
            if (linger) timed_wait(&p->work_cv, &p->mu, LINGER_MS);
        } else if (b->running < b->max_workers && b->next < b->njobs) {
            pthread_cond_signal(&p->work_cv);
        }
    }
    pthread_mutex_unlock(&p->mu);
    return NULL;
}

int cvr_pool_create(int nthreads, cvr_pool_t **out, cvr_err_t *err)
{
    if (nthreads <= 0) {
        long n = sysconf(_SC_NPROCESSORS_ONLN);
        nthreads = n > 0 ? (int)n : 1;
    }
    if (nthreads > 256) nthreads = 256;
    cvr_pool_t *p = calloc(1, sizeof *p);
    if (!p) goto fail_mem;
    p->workers = calloc((size_t)nthreads, sizeof *p->workers);
    if (!p->workers) goto fail_mem;
    pthread_mutex_init(&p->mu, NULL);
    cond_init(&p->work_cv);
    p->nthreads = nthreads;
    for (int i = 0; i < nthreads; i++) {
        p->workers[i].pool = p;
        p->workers[i].id = i;
        if (pthread_create(&p->workers[i].thread, NULL, worker_main, &p->workers[i]) != 0) {
            cvr_pool_destroy(p);
            return cvr_err_set(err, CVR_EINTERNAL, "", "cannot start worker thread %d", i);
        }
        p->started++;
    }
    *out = p;
    return 0;
fail_mem:
    if (p) free(p->workers);
    free(p);
    return cvr_err_set(err, CVR_ENOMEM, "", "cannot allocate the worker pool");
}

void cvr_pool_destroy(cvr_pool_t *p)
{
    if (!p) return;
    pthread_mutex_lock(&p->mu);
    p->stop = 1;
    pthread_cond_broadcast(&p->work_cv);
    pthread_mutex_unlock(&p->mu);
    for (int i = 0; i < p->started; i++) pthread_join(p->workers[i].thread, NULL);
    for (int i = 0; i < p->nthreads; i++)
        for (int s = 0; s < CVR_POOL_NSLOTS; s++) {
            cvr_pool_slot_t *sl = &p->workers[i].slots[s];
            if (sl->ptr && sl->free_fn) sl->free_fn(sl->ptr);
        }
    pthread_cond_destroy(&p->work_cv);
    pthread_mutex_destroy(&p->mu);
    free(p->spare);
    free(p->workers);
    free(p);
}

void *cvr_pool_buf_take(cvr_pool_t *p, size_t bytes, size_t *cap)
{
    void *buf = NULL, *drop = NULL;
    pthread_mutex_lock(&p->mu);
    if (p->spare && p->spare_cap >= bytes && p->spare_cap / 4 <= bytes) {
        buf = p->spare, *cap = p->spare_cap;
        p->spare = NULL;
    } else if (p->spare && p->spare_cap < bytes) {   /* too small for this grid: make room for a bigger one */
        drop = p->spare;
        p->spare = NULL;
    }
    pthread_mutex_unlock(&p->mu);
    free(drop);
    if (buf) return buf;
    const size_t n = (bytes + 63) / 64 * 64;
    buf = aligned_alloc(64, n ? n : 64);
    *cap = n;
    return buf;
}

void cvr_pool_buf_give(cvr_pool_t *p, void *buf, size_t cap)
{
    if (!buf) return;
    pthread_mutex_lock(&p->mu);
    if (!p->spare || p->spare_cap < cap) {
        void *t = p->spare;
        p->spare = buf, p->spare_cap = cap;
        buf = t;
    }
    pthread_mutex_unlock(&p->mu);
    free(buf);
}

int cvr_pool_size(const cvr_pool_t *p) { return p->nthreads; }

int cvr_pool_run(cvr_pool_t *p, cvr_job_fn fn, void *ctx, int njobs, int max_workers,
                 const atomic_int *cancel)
{
    if (njobs <= 0) return 0;
    batch_t b = { .fn = fn, .ctx = ctx, .njobs = njobs, .cancel = cancel,
                  .max_workers = (max_workers <= 0 || max_workers > p->nthreads) ? p->nthreads
                                                                                 : max_workers };
    cond_init(&b.cv);
    pthread_mutex_lock(&p->mu);
    if (!p->rr) {
        b.prev = b.nextb = &b;
        p->rr = &b;
    } else { /* insert just before rr: served after the batches already waiting */
        b.nextb = p->rr;
        b.prev = p->rr->prev;
        b.prev->nextb = &b;
        p->rr->prev = &b;
    }
    pthread_cond_broadcast(&p->work_cv);
    /* With a cancel flag, look at it every 10 ms as well: when every worker
     * is busy elsewhere, no worker would notice it for this batch. */
    while (b.done < b.njobs) {
        if (cancel && atomic_load_explicit(cancel, memory_order_relaxed) && b.next < b.njobs) cancel_rest(&b);
        if (b.done == b.njobs) break;
        if (!cancel) pthread_cond_wait(&b.cv, &p->mu);
        else timed_wait(&b.cv, &p->mu, 10);
    }
    unlink_batch(p, &b);
    pthread_mutex_unlock(&p->mu);
    pthread_cond_destroy(&b.cv);
    return b.canceled ? CVR_ECANCELED : 0;
}

cvr_pool_slot_t *cvr_pool_worker_slot(cvr_pool_t *p, int worker, int slot)
{
    return &p->workers[worker].slots[slot];
}

