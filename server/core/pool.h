/* pool.h - one fixed pool of worker threads running batches of jobs.
 *
 * A batch is (function, context, n jobs).  cvr_pool_run submits a batch and
 * blocks the caller until every job of it has run (or was skipped because
 * the batch was cancelled).  Several callers may run batches at once (the
 * daemon's HTTP threads); a free worker takes one job of the active batch
 * that has had the least worker time (pool.c), so a costly render cannot
 * starve a small one.  Each worker owns `slots` of per-thread scratch that job code
 * may keep across jobs and renders (the renderer keeps its tile scratch
 * there); they are freed with the pool.
 */
#ifndef CVR_POOL_H
#define CVR_POOL_H

#include <stdatomic.h>
#include <stddef.h>

#include "cvr_error.h"

typedef struct cvr_pool cvr_pool_t;

/* job(ctx, job_index, worker_id): worker_id in [0, cvr_pool_size). */
typedef void (*cvr_job_fn)(void *ctx, int job, int worker);

/* Create `nthreads` workers (<= 0: one per online CPU).  Returns 0 and *out,
 * or CVR_ENOMEM / CVR_EINTERNAL. Caller frees with cvr_pool_destroy. */
int  cvr_pool_create(int nthreads, cvr_pool_t **out, cvr_err_t *err);
/* Waits for running batches to finish, joins the workers. NULL is a no-op. */
void cvr_pool_destroy(cvr_pool_t *p);
int  cvr_pool_size(const cvr_pool_t *p);

/* Run njobs jobs of fn on at most max_workers workers at a time (<= 0: all)
 * and wait.  When *cancel becomes non-zero, jobs not yet started are skipped
 * (within about 10 ms) and CVR_ECANCELED is returned; otherwise 0. */
int  cvr_pool_run(cvr_pool_t *p, cvr_job_fn fn, void *ctx, int njobs, int max_workers,
                  const atomic_int *cancel);

/* The pool's spare buffer, for a render's big per-frame array (the
 * projected vertices: 16 bytes a vertex, 268 MB for 16.7M vertices).  Why:
 * a fresh allocation that size is fresh pages every frame, and their faults
 * and zeroing cost a large part of a big grid's entry phase.
 * cvr_pool_buf_take returns a 64-byte aligned buffer of at least `bytes`
 * (the spare when it fits and is not more than 4 times too big, else a new
 * one; NULL when out of memory) and its capacity in *cap;
 * cvr_pool_buf_give takes it back (kept as the spare if larger than the one
 * kept, else freed; NULL is a no-op).  Renders running at once each get
 * their own buffer; at most one spare is kept, and freed with the pool. */
void *cvr_pool_buf_take(cvr_pool_t *p, size_t bytes, size_t *cap);
void  cvr_pool_buf_give(cvr_pool_t *p, void *buf, size_t cap);

/* Per-worker scratch slots for job code.  A slot holds a pointer and the
 * function that frees it when the pool is destroyed. */
enum { CVR_POOL_SLOT_RENDER = 0, CVR_POOL_SLOT_MPI = 1, CVR_POOL_NSLOTS = 4 };
typedef struct cvr_pool_slot {
    void *ptr;
    void (*free_fn)(void *);
} cvr_pool_slot_t;
cvr_pool_slot_t *cvr_pool_worker_slot(cvr_pool_t *p, int worker, int slot);

#endif
