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
};

/* Wait for rq until deadline_ms (cvr_now_ms clock): MPI_Test with short
 * sleeps.  0, or CVR_EIO with the job marked down ("what" names the step). */
int cvr_mpi_wait(cvr_mpi_t *m, MPI_Request *rq, double deadline_ms, const char *what, cvr_err_t *err);
/* CVR_EIO for an MPI call that returned rc != MPI_SUCCESS (job marked down). */
int cvr_mpi_fail(cvr_mpi_t *m, int rc, const char *what, cvr_err_t *err);

#endif
