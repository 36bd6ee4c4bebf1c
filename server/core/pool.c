/* pool.c - fixed worker pool; batches are served round-robin, one job at a
 * time, so concurrent renders interleave fairly.
 *
 * Layout: the active batches form a circular doubly linked list guarded by
 * one mutex; `rr` is the batch the next free worker looks at first.  A job
 * claim is a few instructions under the mutex; jobs are tiles (hundreds per
 * image), so the lock is not contended in practice.  Invariants: for every
 * batch, next <= njobs, done <= next, and the waiter returns only when
 * done == njobs.
 */
#include "pool.h"

#include <pthread.h>
#include <stdlib.h>
#include <unistd.h>

typedef struct batch {
    cvr_job_fn          fn;
    void               *ctx;
    int                 njobs, next, done, running, max_workers, canceled;
    const atomic_int   *cancel;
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

/* Under p->mu: a batch with a job this worker may take, or NULL. */
static batch_t *pick(cvr_pool_t *p)
{
    batch_t *b = p->rr;
    if (!b) return NULL;
    do {
        if (b->next < b->njobs && b->running < b->max_workers) {
            p->rr = b->nextb;   /* the next pick starts at the following batch */
            return b;
        }
        b = b->nextb;
    } while (b != p->rr);
    return NULL;
}

static void *worker_main(void *arg)
{
    worker_t *w = arg;
    cvr_pool_t *p = w->pool;
    pthread_mutex_lock(&p->mu);
    for (;;) {
        batch_t *b = pick(p);
        if (!b) {
            if (p->stop) break;
            pthread_cond_wait(&p->work_cv, &p->mu);
            continue;
        }
        if (b->cancel && atomic_load_explicit(b->cancel, memory_order_relaxed)) {
            /* Skip what is not started; running jobs finish on their own. */
            b->canceled = 1;
            b->done += b->njobs - b->next;
            b->next = b->njobs;
            if (b->done == b->njobs) pthread_cond_signal(&b->cv);
            continue;
        }
        int job = b->next++;
        b->running++;
        pthread_mutex_unlock(&p->mu);
        b->fn(b->ctx, job, w->id);
        pthread_mutex_lock(&p->mu);
        b->running--;
        if (++b->done == b->njobs) pthread_cond_signal(&b->cv);
        else if (b->running < b->max_workers && b->next < b->njobs)
            pthread_cond_signal(&p->work_cv);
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
    pthread_cond_init(&p->work_cv, NULL);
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
    pthread_cond_init(&b.cv, NULL);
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
    while (b.done < b.njobs) pthread_cond_wait(&b.cv, &p->mu);
    unlink_batch(p, &b);
    pthread_mutex_unlock(&p->mu);
    pthread_cond_destroy(&b.cv);
    return b.canceled ? CVR_ECANCELED : 0;
}

cvr_pool_slot_t *cvr_pool_worker_slot(cvr_pool_t *p, int worker, int slot)
{
    return &p->workers[worker].slots[slot];
}

