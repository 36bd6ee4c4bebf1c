/* frame.c - one distributed frame (cvr_mpi.h): local runs -> run exchange
 * -> compositing of this rank's tiles -> tiles to rank 0.
 *
 * Messages, all of MPI_BYTE (every rank runs the same build):
 *   runs to rank r:   int32 status, uint32 ntiles_r, uint32 count[ntiles_r]
 *                     (runs per tile of r, in tile order), then the runs
 *                     (cvr_run_t, 32 bytes), tile after tile;
 *   tiles to rank 0:  int32 status, then per tile of the sender, in tile
 *                     order, its rows of 8-bit RGBA (+ float RGBA when the
 *                     request keeps floats).
 * Rank r composites tiles r, r + N, r + 2N, ...  A tile's runs from rank 0,
 * 1, ... are concatenated in rank order and sorted with cvr_runs_sort
 * (stable, by pixel, depth, block): the order one process gives, since the
 * runs of one block come from one rank in ray order.
 * Failures on one rank (no memory, a bad block) travel as a status in the
 * messages, so every rank still takes part in every exchange; only a
 * timeout, an MPI error or no memory for the message buffers themselves
 * stops a frame midway (the others then time out: the job is down).
 */
#include "mpi_int.h"

#include <limits.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cvr_clock.h"

/* ---- the local runs, per tile ------------------------------------------- */
typedef struct sink {
    cvr_mpi_t       *m;
    pthread_mutex_t  lock;   /* the chunk cursor */
    cvr_run_t      **runs;   /* per tile, in a chunk (NULL: none) */
    size_t          *n;
    atomic_int       fail;
} sink_t;

/* Room for `bytes` in the frame's chunks (under sk->lock), or NULL. */
static void *chunk_take(cvr_mpi_t *m, size_t bytes)
{
    while (m->cur < m->nchunks && m->used + bytes > m->chunk_cap[m->cur]) m->cur++, m->used = 0;
    if (m->cur == m->nchunks) {
        uint8_t **c = realloc(m->chunk, ((size_t)m->nchunks + 1) * sizeof *c);
        if (c) m->chunk = c;
        size_t *cc = realloc(m->chunk_cap, ((size_t)m->nchunks + 1) * sizeof *cc);
        if (cc) m->chunk_cap = cc;
        if (!c || !cc) return NULL;
        size_t cap = bytes > CVR_MPI_CHUNK ? bytes : CVR_MPI_CHUNK;
        if (!(m->chunk[m->nchunks] = malloc(cap))) return NULL;
        m->chunk_cap[m->nchunks++] = cap;
        m->used = 0;
    }
    void *p = m->chunk[m->cur] + m->used;
    m->used += (bytes + 63) / 64 * 64;
    return p;
}

static void sink_tile(void *arg, int tile, const cvr_run_t *runs, size_t n)
{
    sink_t *sk = arg;   /* each tile is one call, from one worker */
    if (!n) return;
    /* Why a copy: the runs live in the worker's scratch only until its next
     * tile.  Into chunks kept across frames: fresh pages every frame cost
     * more than the copy. */
    pthread_mutex_lock(&sk->lock);
    cvr_run_t *c = chunk_take(sk->m, n * sizeof *c);
    pthread_mutex_unlock(&sk->lock);
    if (!c) {
        atomic_store(&sk->fail, 1);
        return;
    }
    memcpy(c, runs, n * sizeof *c);
    sk->runs[tile] = c;
    sk->n[tile] = n;
}

/* ---- geometry of tiles ----------------------------------------------------- */
typedef struct tiles {
    int W, H, ts, tx, ntiles, N;
} tiles_t;

static int tiles_of(const tiles_t *T, int r) { return T->ntiles > r ? (T->ntiles - 1 - r) / T->N + 1 : 0; }

static void tile_rect(const tiles_t *T, int tile, int *x0, int *y0, int *w, int *h)
{
    *x0 = (tile % T->tx) * T->ts, *y0 = (tile / T->tx) * T->ts;
    *w = T->W - *x0 < T->ts ? T->W - *x0 : T->ts;
    *h = T->H - *y0 < T->ts ? T->H - *y0 : T->ts;
}

/* Bytes of rank r's finished tiles (after the status). */
static int64_t tile_bytes(const tiles_t *T, int r, int keep_float)
{
    int64_t px = 0;
    for (int t = r; t < T->ntiles; t += T->N) {
        int x0, y0, w, h;
        tile_rect(T, t, &x0, &y0, &w, &h);
        px += (int64_t)w * h;
    }
    return px * (keep_float ? 20 : 4);
}

/* ---- compositing of this rank's tiles (pool jobs) ------------------------ */
typedef struct comp {
    cvr_pool_t    *pool;
    const tiles_t *T;
    int            me;
    const uint8_t *recv;        /* the received messages */
    const int     *rdispl;      /* per sender: where its message starts */
    int64_t       *off;         /* [k * N + s]: byte offset of my k-th tile's runs from sender s, in recv */
    uint32_t      *cnt;         /* [k * N + s]: their count */
    float          tmin;
    const float   *background;
    cvr_image_t   *im;
    atomic_int     fail;
} comp_t;

/* A worker's compositing scratch (pool slot CVR_POOL_SLOT_MPI), grown as
 * needed and kept with the pool. */
typedef struct cscratch {
    cvr_run_t *runs, *sorted;
    size_t     cap;
    uint32_t  *ps;
    float     *acc;
    int        pix_cap;
} cscratch_t;

static void cscratch_free(void *p)
{
    cscratch_t *cs = p;
    if (!cs) return;
    free(cs->runs), free(cs->sorted), free(cs->ps), free(cs->acc);
    free(cs);
}

static cscratch_t *cscratch_get(cvr_pool_t *pool, int worker, size_t n, int npix)
{
    cvr_pool_slot_t *sl = cvr_pool_worker_slot(pool, worker, CVR_POOL_SLOT_MPI);
    cscratch_t *cs = sl->ptr;
    if (!cs) {
        if (!(cs = calloc(1, sizeof *cs))) return NULL;
        sl->ptr = cs, sl->free_fn = cscratch_free;
    }
    if (cs->cap < n || !cs->runs) {
        size_t c = n + n / 2 + 64;
        free(cs->runs), free(cs->sorted);
        cs->runs = malloc(c * sizeof *cs->runs), cs->sorted = malloc(c * sizeof *cs->sorted);
        cs->cap = cs->runs && cs->sorted ? c : 0;
        if (!cs->cap) return NULL;
    }
    if (cs->pix_cap < npix || !cs->ps) {
        free(cs->ps), free(cs->acc);
        cs->ps = malloc(((size_t)npix + 1) * sizeof *cs->ps), cs->acc = malloc((size_t)npix * 4 * sizeof *cs->acc);
        cs->pix_cap = cs->ps && cs->acc ? npix : 0;
        if (!cs->pix_cap) return NULL;
    }
    return cs;
}

static void comp_job(void *ctx, int k, int worker)
{
    comp_t *C = ctx;
    const tiles_t *T = C->T;
    const int N = T->N, tile = C->me + k * N;
    int x0, y0, w, h;
    tile_rect(T, tile, &x0, &y0, &w, &h);
    const int npix = w * h;
    size_t n = 0;
    for (int s = 0; s < N; s++) n += C->cnt[(size_t)k * N + s];
    cscratch_t *cs = cscratch_get(C->pool, worker, n, npix);
    if (!cs) {
        atomic_store(&C->fail, 1);
        return;
    }
    cvr_run_t *runs = cs->runs, *sorted = cs->sorted;
    uint32_t *ps = cs->ps;
    float *acc = cs->acc;
    size_t at = 0;
    for (int s = 0; s < N; s++) {   /* rank order: the merge order of one process */
        const uint32_t c = C->cnt[(size_t)k * N + s];
        memcpy(runs + at, C->recv + C->off[(size_t)k * N + s], (size_t)c * sizeof *runs);
        at += c;
    }
    for (int p = 0; p < npix; p++) acc[4 * p] = acc[4 * p + 1] = acc[4 * p + 2] = 0.0f, acc[4 * p + 3] = 1.0f;
    cvr_runs_sort(runs, n, npix, sorted, ps);
    cvr_runs_merge(sorted, ps, npix, C->tmin, acc);
    cvr_runs_write_tile(C->im, C->background, acc, x0, y0, w, h);
}

/* ---- the frame -------------------------------------------------------------- */
typedef struct status_msg {
    int32_t status;
    uint32_t ntiles;
} status_msg_t;

int cvr_mpi_frame(cvr_mpi_t *m, cvr_pool_t *pool, const cvr_blocks_t *mine, const float bounds[6],
                  const cvr_render_opts_t *o, cvr_image_t *image, cvr_mpi_frame_stats_t *st, cvr_err_t *err)
{
    cvr_mpi_frame_stats_t S = { 0 };
    const double t0 = cvr_now_ms();
    memset(image, 0, sizeof *image);
    if (m->down) return cvr_err_set(err, CVR_EIO, "", "the distributed renderer is down: %s", m->why);
    const double deadline = t0 + m->timeout_ms;
    const int N = m->size, me = m->rank;
    if (o->tile_size < CVR_TILE_SIZE_MIN || o->tile_size > CVR_TILE_SIZE_MAX || o->width < 1 || o->height < 1 ||
        o->width > CVR_MAX_IMAGE_SIDE || o->height > CVR_MAX_IMAGE_SIDE)
        return cvr_err_set(err, CVR_EINVAL, "width", "frame of %dx%d, tile %d: out of range", o->width, o->height,
                           o->tile_size);
    tiles_t T = { o->width, o->height, o->tile_size, 0, 0, N };
    T.tx = (T.W + T.ts - 1) / T.ts;
    T.ntiles = T.tx * ((T.H + T.ts - 1) / T.ts);
    const int mytiles = tiles_of(&T, me);

    int status = 0;        /* this rank's first failure, or 0 */
    cvr_err_t lerr = { 0 };
    sink_t sk = { m, PTHREAD_MUTEX_INITIALIZER, calloc((size_t)T.ntiles, sizeof *sk.runs),
                  calloc((size_t)T.ntiles, sizeof *sk.n) };
    m->cur = 0, m->used = 0;   /* the chunks are empty again */
    int *scount = calloc((size_t)N, sizeof *scount), *rcount = calloc((size_t)N, sizeof *rcount);
    int *sdispl = calloc((size_t)N, sizeof *sdispl), *rdispl = calloc((size_t)N, sizeof *rdispl);
    int *gcount = calloc((size_t)N, sizeof *gcount), *gdispl = calloc((size_t)N, sizeof *gdispl);
    uint8_t *sbuf = NULL, *rbuf = NULL, *gsend = NULL, *grecv = NULL;
    int64_t *off = NULL;
    uint32_t *cnt = NULL;
    cvr_image_t local = { 0 };
    int rc = 0;
    if (!sk.runs || !sk.n || !scount || !rcount || !sdispl || !rdispl || !gcount || !gdispl) {
        rc = cvr_err_set(err, CVR_ENOMEM, "", "out of memory for a frame");
        /* Without the count arrays this rank cannot take part: the others time out. */
        goto done;
    }

    /* 1. this rank's blocks: the runs of every tile */
    double t = cvr_now_ms();
    if (!mine) {
        status = cvr_err_set(&lerr, CVR_EINTERNAL, "", "rank %d does not hold the blocks of this frame", me);
    } else if (mine->n > 0) {
        cvr_render_opts_t lo = *o;
        lo.view_bounds = bounds, lo.run_sink = sink_tile, lo.run_sink_arg = &sk, lo.keep_float = 0;
        cvr_image_t none;
        status = cvr_render_blocks(pool, mine, &lo, &none, NULL, &lerr);
        cvr_image_free(&none);
        if (!status && atomic_load(&sk.fail))
            status = cvr_err_set(&lerr, CVR_ENOMEM, "", "out of memory for the runs of a tile");
    } else if (o->cancel && atomic_load(o->cancel)) {
        status = cvr_err_set(&lerr, CVR_ECANCELED, "", "render canceled");
    }
    for (int i = 0; i < T.ntiles; i++) S.runs += sk.n[i];
    S.render_ms = cvr_now_ms() - t;

    /* 2. pack the runs per compositing rank; exchange counts, then runs */
    t = cvr_now_ms();
    int64_t total = 0;
    for (int r = 0; r < N; r++) {
        int64_t b = (int64_t)sizeof(status_msg_t) + 4 * (int64_t)tiles_of(&T, r);
        if (!status)
            for (int tl = r; tl < T.ntiles; tl += N) b += (int64_t)sk.n[tl] * (int64_t)sizeof(cvr_run_t);
        if (b > INT_MAX / 2 && !status)
            status = cvr_err_set(&lerr, CVR_ELIMIT, "", "the runs for rank %d exceed 1 GB; use a smaller image", r);
        if (status) b = (int64_t)sizeof(status_msg_t) + 4 * (int64_t)tiles_of(&T, r);
        sdispl[r] = (int)total, scount[r] = (int)b, total += b;
    }
    if (status) {   /* sizes were counted with runs: recount without */
        total = 0;
        for (int r = 0; r < N; r++) {
            scount[r] = (int)(sizeof(status_msg_t) + 4 * (size_t)tiles_of(&T, r));
            sdispl[r] = (int)total, total += scount[r];
        }
    }
    sbuf = cvr_mpi_buf(&m->sbuf, &m->scap, (size_t)total);
    if (!sbuf) {
        rc = cvr_err_set(err, CVR_ENOMEM, "", "out of memory for %lld bytes of runs", (long long)total);
        goto done;
    }
    for (int r = 0; r < N; r++) {
        uint8_t *p = sbuf + sdispl[r];
        status_msg_t h = { status, (uint32_t)tiles_of(&T, r) };
        memcpy(p, &h, sizeof h);
        p += sizeof h;
        uint8_t *runs = p + 4 * (size_t)h.ntiles;
        for (int tl = r, k = 0; tl < T.ntiles; tl += N, k++) {
            uint32_t c = status ? 0 : (uint32_t)sk.n[tl];
            memcpy(p + 4 * (size_t)k, &c, 4);
            if (c) memcpy(runs, sk.runs[tl], (size_t)c * sizeof(cvr_run_t)), runs += (size_t)c * sizeof(cvr_run_t);
        }
    }
    MPI_Request rq;
    int e = MPI_Ialltoall(scount, 1, MPI_INT, rcount, 1, MPI_INT, m->comm, &rq);
    if (e != MPI_SUCCESS) {
        rc = cvr_mpi_fail(m, e, "MPI_Ialltoall of run counts", err);
        goto done;
    }
    if ((rc = cvr_mpi_wait(m, &rq, deadline, "the exchange of run counts", err))) goto done;
    int64_t rtotal = 0;
    for (int s = 0; s < N; s++) rdispl[s] = (int)rtotal, rtotal += rcount[s];
    if (rtotal > INT_MAX) {
        /* Every rank sent below 1 GB to each, so this needs 3+ ranks; the
         * buffer is still received (counts are ints per sender). */
        status = status ? status : cvr_err_set(&lerr, CVR_ELIMIT, "", "more than 2 GB of runs for one rank");
    }
    rbuf = cvr_mpi_buf(&m->rbuf, &m->rcap, (size_t)(rtotal ? rtotal : 1));
    if (!rbuf) {
        rc = cvr_err_set(err, CVR_ENOMEM, "", "out of memory for %lld bytes of runs", (long long)rtotal);
        goto done;
    }
    e = MPI_Ialltoallv(sbuf, scount, sdispl, MPI_BYTE, rbuf, rcount, rdispl, MPI_BYTE, m->comm, &rq);
    if (e != MPI_SUCCESS) {
        rc = cvr_mpi_fail(m, e, "MPI_Ialltoallv of runs", err);
        goto done;
    }
    if ((rc = cvr_mpi_wait(m, &rq, deadline, "the exchange of runs", err))) goto done;
    for (int r = 0; r < N; r++)
        if (r != me) S.bytes_sent += (uint64_t)scount[r];
    S.bytes_peak = (uint64_t)m->scap + (uint64_t)m->rcap;
    S.exchange_ms = cvr_now_ms() - t;

    /* 3. composite this rank's tiles */
    t = cvr_now_ms();
    int first_bad = -1;   /* the first sender that failed */
    int32_t bad_status = 0;
    off = calloc((size_t)(mytiles ? mytiles : 1) * N, sizeof *off);
    cnt = calloc((size_t)(mytiles ? mytiles : 1) * N, sizeof *cnt);
    if (!off || !cnt) status = status ? status : cvr_err_set(&lerr, CVR_ENOMEM, "", "out of memory");
    for (int s = 0; s < N && off && cnt; s++) {
        status_msg_t h;
        if (rcount[s] < (int)sizeof h) {
            status = status ? status : cvr_err_set(&lerr, CVR_EINTERNAL, "", "short run message from rank %d", s);
            continue;
        }
        memcpy(&h, rbuf + rdispl[s], sizeof h);
        if (h.status && first_bad < 0) first_bad = s, bad_status = h.status;
        if ((int)h.ntiles != mytiles || (int64_t)rcount[s] < (int64_t)sizeof h + 4 * (int64_t)mytiles) {
            status = status ? status : cvr_err_set(&lerr, CVR_EINTERNAL, "", "run message of rank %d: %u tiles, not %d", s,
                                                    h.ntiles, mytiles);
            continue;
        }
        int64_t at = rdispl[s] + (int64_t)sizeof h + 4 * (int64_t)mytiles;
        for (int k = 0; k < mytiles; k++) {
            uint32_t c;
            memcpy(&c, rbuf + rdispl[s] + sizeof h + 4 * (size_t)k, 4);
            off[(size_t)k * N + s] = at, cnt[(size_t)k * N + s] = c;
            at += (int64_t)c * (int64_t)sizeof(cvr_run_t);
        }
        if (at > (int64_t)rdispl[s] + rcount[s])
            status = status ? status : cvr_err_set(&lerr, CVR_EINTERNAL, "", "run message of rank %d is short", s);
    }
    if (!status && first_bad >= 0) {
        /* A sender failed: its status (and which rank) goes to rank 0. */
        status = bad_status;
        snprintf(lerr.msg, sizeof lerr.msg, "rank %d: %s", first_bad, cvr_strerror(bad_status));
    }
    /* rank 0 composites into the frame itself; the others into a scratch image */
    cvr_image_t *im = me == 0 ? image : &local;
    if (cvr_image_init(im, T.W, T.H, o->keep_float, NULL))
        status = status ? status : cvr_err_set(&lerr, CVR_ENOMEM, "", "out of memory for the image");
    if (!status && mytiles) {
        comp_t C = { pool, &T, me, rbuf, rdispl, off, cnt, 1.0f - (float)o->early_termination, o->background, im };
        atomic_init(&C.fail, 0);
        int prc = cvr_pool_run(pool, comp_job, &C, mytiles, o->max_workers, NULL);
        if (prc || atomic_load(&C.fail)) status = cvr_err_set(&lerr, CVR_ENOMEM, "", "out of memory compositing tiles");
    }
    S.composite_ms = cvr_now_ms() - t;

    /* 4. the finished tiles to rank 0 */
    t = cvr_now_ms();
    const int kf = o->keep_float ? 1 : 0;
    int64_t gbytes = (int64_t)sizeof(int32_t) + (me == 0 || status ? 0 : tile_bytes(&T, me, kf));
    gsend = malloc((size_t)gbytes);
    if (!gsend) {
        rc = cvr_err_set(err, CVR_ENOMEM, "", "out of memory for the finished tiles");
        goto done;
    }
    int32_t s32 = status;
    memcpy(gsend, &s32, 4);
    if (gbytes > 4) {
        uint8_t *p = gsend + 4;
        for (int tl = me; tl < T.ntiles; tl += N) {
            int x0, y0, w, h;
            tile_rect(&T, tl, &x0, &y0, &w, &h);
            for (int y = 0; y < h; y++) {
                memcpy(p, im->rgba8 + 4 * ((size_t)(y0 + y) * T.W + x0), 4 * (size_t)w), p += 4 * (size_t)w;
                if (kf) memcpy(p, im->rgbaf + 4 * ((size_t)(y0 + y) * T.W + x0), 16 * (size_t)w), p += 16 * (size_t)w;
            }
        }
    }
    /* A failed rank sends only its status: rank 0 gathers the sizes first. */
    int gmine = (int)gbytes;
    e = MPI_Igather(&gmine, 1, MPI_INT, gcount, 1, MPI_INT, 0, m->comm, &rq);
    if (e != MPI_SUCCESS) {
        rc = cvr_mpi_fail(m, e, "MPI_Igather of tile sizes", err);
        goto done;
    }
    if ((rc = cvr_mpi_wait(m, &rq, deadline, "the gather of tile sizes", err))) goto done;
    int64_t gtotal = 0;
    if (me == 0)
        for (int s = 0; s < N; s++) gdispl[s] = (int)gtotal, gtotal += gcount[s];
    if (me == 0 && gtotal > INT_MAX) {
        rc = cvr_err_set(err, CVR_ELIMIT, "", "finished tiles of more than 2 GB");
        goto done_abandon;
    }
    grecv = me == 0 ? malloc((size_t)(gtotal ? gtotal : 1)) : NULL;
    if (me == 0 && !grecv) {
        rc = cvr_err_set(err, CVR_ENOMEM, "", "out of memory for the finished tiles");
        goto done_abandon;
    }
    e = MPI_Igatherv(gsend, gmine, MPI_BYTE, grecv, gcount, gdispl, MPI_BYTE, 0, m->comm, &rq);
    if (e != MPI_SUCCESS) {
        rc = cvr_mpi_fail(m, e, "MPI_Igatherv of tiles", err);
        goto done;
    }
    if ((rc = cvr_mpi_wait(m, &rq, deadline, "the gather of finished tiles", err))) goto done;
    if (me != 0) S.bytes_sent += (uint64_t)gmine;
    S.gather_ms = cvr_now_ms() - t;

    if (me == 0) {
        if (status) {
            rc = cvr_err_set(err, status, lerr.field, "%s", lerr.msg);
            goto done;
        }
        for (int s = 1; s < N; s++) {
            int32_t ss;
            memcpy(&ss, grecv + gdispl[s], 4);
            if (ss) {
                rc = cvr_err_set(err, ss, "", "rank %d: %s", s, cvr_strerror(ss));
                goto done;
            }
            if ((int64_t)gcount[s] != 4 + tile_bytes(&T, s, kf)) {
                rc = cvr_err_set(err, CVR_EINTERNAL, "", "rank %d sent %d bytes of tiles", s, gcount[s]);
                goto done;
            }
            const uint8_t *p = grecv + gdispl[s] + 4;
            for (int tl = s; tl < T.ntiles; tl += N) {
                int x0, y0, w, h;
                tile_rect(&T, tl, &x0, &y0, &w, &h);
                for (int y = 0; y < h; y++) {
                    memcpy(image->rgba8 + 4 * ((size_t)(y0 + y) * T.W + x0), p, 4 * (size_t)w), p += 4 * (size_t)w;
                    if (kf)
                        memcpy(image->rgbaf + 4 * ((size_t)(y0 + y) * T.W + x0), p, 16 * (size_t)w), p += 16 * (size_t)w;
                }
            }
        }
        if (o->cancel && atomic_load(o->cancel)) rc = cvr_err_set(err, CVR_ECANCELED, "", "render canceled");
    } else if (status) {
        rc = cvr_err_set(err, status, lerr.field, "%s", lerr.msg);
    }
    goto done;
done_abandon:
    /* Rank 0 cannot receive: the others' gather would wait for ever, so the job is down. */
    m->down = 1;
    snprintf(m->why, sizeof m->why, "rank 0 could not receive the finished tiles");
done:
    free(sk.runs), free(sk.n);
    pthread_mutex_destroy(&sk.lock);
    free(scount), free(rcount), free(sdispl), free(rdispl), free(gcount), free(gdispl);
    free(gsend), free(grecv), free(off), free(cnt);
    cvr_image_free(&local);
    if (rc) cvr_image_free(image);
    S.total_ms = cvr_now_ms() - t0;
    if (st) *st = S;
    return rc;
}
