/* mpi.c - the MPI job: start and stop, waits with a deadline, the
 * assignment of blocks to ranks.
 *
 * Why nonblocking calls and MPI_Test loops: a blocking collective waits
 * for ever on a rank that hangs, and an HTTP render must fail within a
 * bound instead.  A collective that timed out cannot be cancelled, so the
 * job is then "down": the communicator may hold a half-done operation and
 * every later frame fails at once with the first reason.
 */
#include "mpi_int.h"

#include <math.h>
#include <sched.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "cvr_clock.h"

static void mark_down(cvr_mpi_t *m, const char *why)
{
    if (!m->down) snprintf(m->why, sizeof m->why, "%s", why);
    m->down = 1;
}

int cvr_mpi_fail(cvr_mpi_t *m, int rc, const char *what, cvr_err_t *err)
{
    char s[MPI_MAX_ERROR_STRING];
    int len = 0;
    if (MPI_Error_string(rc, s, &len) != MPI_SUCCESS) snprintf(s, sizeof s, "MPI error %d", rc);
    char why[192];
    snprintf(why, sizeof why, "rank %d: %s failed: %.96s", m->rank, what, s);
    mark_down(m, why);
    return cvr_err_set(err, CVR_EIO, "", "distributed render failed: %s", why);
}

int cvr_mpi_wait(cvr_mpi_t *m, MPI_Request *rq, double deadline_ms, const char *what, cvr_err_t *err)
{
    /* Why no sleep inside a frame: a nonblocking collective moves on only
     * inside MPI calls (a large one fragment by fragment), so a rank that
     * sleeps between tests slows the whole exchange; sched_yield leaves the
     * core to the ranks still rendering.  The idle wait for the next
     * command (no deadline) sleeps, 5 us doubling to 1 ms. */
    const int idle = isinf(deadline_ms);
    long ns = 5000;
    for (;;) {
        int done = 0;
        int rc = MPI_Test(rq, &done, MPI_STATUS_IGNORE);
        if (rc != MPI_SUCCESS) return cvr_mpi_fail(m, rc, what, err);
        if (done) return 0;
        if (cvr_now_ms() > deadline_ms) {
            char why[192];
            snprintf(why, sizeof why, "%s: some rank did not answer within %d ms (rank %d of %d waited)", what,
                     m->timeout_ms, m->rank, m->size);
            mark_down(m, why);
            return cvr_err_set(err, CVR_EIO, "", "distributed render failed: %s", why);
        }
        if (!idle) {
            sched_yield();
            continue;
        }
        struct timespec t = { 0, ns };
        nanosleep(&t, NULL);
        if (ns < 1000000) ns *= 2;
    }
}

int cvr_mpi_start(int *argc, char ***argv, int timeout_ms, cvr_mpi_t **out, cvr_err_t *err)
{
    *out = NULL;
    int provided = 0, inited = 0;
    MPI_Initialized(&inited);
    if (!inited && MPI_Init_thread(argc, argv, MPI_THREAD_SERIALIZED, &provided) != MPI_SUCCESS)
        return cvr_err_set(err, CVR_EIO, "", "MPI_Init_thread failed");
    if (inited) MPI_Query_thread(&provided);
    if (provided < MPI_THREAD_SERIALIZED)
        return cvr_err_set(err, CVR_EIO, "", "this MPI offers no MPI_THREAD_SERIALIZED (got level %d)", provided);
    cvr_mpi_t *m = calloc(1, sizeof *m);
    if (!m) return cvr_err_set(err, CVR_ENOMEM, "", "out of memory");
    MPI_Comm_set_errhandler(MPI_COMM_WORLD, MPI_ERRORS_RETURN);
    if (MPI_Comm_dup(MPI_COMM_WORLD, &m->comm) != MPI_SUCCESS) {
        free(m);
        return cvr_err_set(err, CVR_EIO, "", "MPI_Comm_dup failed");
    }
    MPI_Comm_set_errhandler(m->comm, MPI_ERRORS_RETURN);
    MPI_Comm_rank(m->comm, &m->rank);
    MPI_Comm_size(m->comm, &m->size);
    m->timeout_ms = timeout_ms > 0 ? timeout_ms : 1;
    *out = m;
    return 0;
}

void cvr_mpi_stop(cvr_mpi_t *m)
{
    if (!m) return;
    if (m->down) {
        /* A finalize would wait for the rank that stopped answering. */
        fprintf(stderr, "cvrd: rank %d: the MPI job is down (%s): aborting it\n", m->rank, m->why);
        MPI_Abort(MPI_COMM_WORLD, 1);
    }
    MPI_Comm_free(&m->comm);
    free(m->sbuf), free(m->rbuf);
    for (int i = 0; i < m->nchunks; i++) free(m->chunk[i]);
    free(m->chunk), free(m->chunk_cap);
    free(m);
    MPI_Finalize();
}

uint8_t *cvr_mpi_buf(uint8_t **buf, size_t *cap, size_t need)
{
    if (need <= *cap && *buf) return *buf;
    free(*buf);
    size_t c = need + need / 2 + 4096;
    *buf = malloc(c);
    *cap = *buf ? c : 0;
    return *buf;
}

int cvr_mpi_rank(const cvr_mpi_t *m) { return m->rank; }
int cvr_mpi_size(const cvr_mpi_t *m) { return m->size; }
int cvr_mpi_timeout_ms(const cvr_mpi_t *m) { return m->timeout_ms; }

int cvr_mpi_down(const cvr_mpi_t *m, char *msg, size_t msgsz)
{
    if (m->down && msg && msgsz) snprintf(msg, msgsz, "%s", m->why);
    return m->down;
}

/* ---- blocks to ranks ----------------------------------------------------- */
void cvr_mpi_assign(int nblocks, const int64_t *cells, int nranks, int *owner)
{
    /* Longest processing time first: at most 4/3 of the best balance. */
    int *order = malloc((size_t)(nblocks > 0 ? nblocks : 1) * sizeof *order);
    int64_t *load = calloc((size_t)(nranks > 0 ? nranks : 1), sizeof *load);
    if (!order || !load) {   /* no memory: round-robin, still the same on every rank */
        for (int b = 0; b < nblocks; b++) owner[b] = b % nranks;
        free(order), free(load);
        return;
    }
    for (int b = 0; b < nblocks; b++) order[b] = b;
    for (int i = 1; i < nblocks; i++) {   /* insertion sort: at most 256 blocks */
        int v = order[i], j = i - 1;
        while (j >= 0 && cells[order[j]] < cells[v]) order[j + 1] = order[j], j--;
        order[j + 1] = v;
    }
    for (int i = 0; i < nblocks; i++) {
        int best = 0;
        for (int r = 1; r < nranks; r++)
            if (load[r] < load[best]) best = r;
        owner[order[i]] = best;
        load[best] += cells[order[i]];
    }
    free(order);
    free(load);
}
