/* mpi_int.h - what the files of server/mpi share: the job handle and the
 * waits with a deadline.  Not installed, not included outside server/mpi. */
#ifndef CVR_MPI_INT_H
#define CVR_MPI_INT_H

#include <mpi.h>

#include "cvr_mpi.h"

struct cvr_mpi {
    MPI_Comm comm;          /* a duplicate of MPI_COMM_WORLD, errors returned */
    int      rank, size;
    int      timeout_ms;
    int      down;          /* a wait timed out or MPI failed: no more collectives */
    char     why[192];
    /* The frame's run buffers, kept from frame to frame (freed at stop).
     * Why: tens of MB each, and fresh pages every frame cost more than
     * the exchange itself. */
    uint8_t *sbuf, *rbuf;
    size_t   scap, rcap;
    /* The local runs of every tile, copied as the workers hand them over:
     * chunks of at least CVR_MPI_CHUNK bytes, kept from frame to frame. */
    uint8_t **chunk;
    size_t   *chunk_cap;
    int       nchunks, cur;
    size_t    used;          /* in chunk[cur] */
};

#define CVR_MPI_CHUNK ((size_t)8 << 20)

/* *buf with room for `need` bytes (grown by half again; contents not kept);
 * NULL when out of memory (the old buffer is then freed). */
uint8_t *cvr_mpi_buf(uint8_t **buf, size_t *cap, size_t need);

/* Wait for rq until deadline_ms (cvr_now_ms clock): MPI_Test with short
 * sleeps.  0, or CVR_EIO with the job marked down ("what" names the step). */
int cvr_mpi_wait(cvr_mpi_t *m, MPI_Request *rq, double deadline_ms, const char *what, cvr_err_t *err);
/* CVR_EIO for an MPI call that returned rc != MPI_SUCCESS (job marked down). */
int cvr_mpi_fail(cvr_mpi_t *m, int rc, const char *what, cvr_err_t *err);

#endif
