/* cvr_mpi.h - the distributed renderer: the blocks of a grid spread over
 * the ranks of an MPI job, one image rendered by all of them (proto/MPI.md).
 *
 * A frame: every rank renders its own blocks' runs (render.h, run_sink)
 * tile by tile; tile t is composited by rank t mod N, so each rank sends
 * the runs of tile t there (one MPI_Ialltoallv of 32-byte run records);
 * that rank sorts and merges the runs of all ranks exactly as one process
 * merges the runs of all blocks (runs.h), which gives the same pixels bit
 * for bit; the finished tiles go to rank 0 (MPI_Igatherv).  Every wait has
 * a deadline: a rank that does not answer makes the frame fail (CVR_EIO)
 * within the timeout, and every later frame fail at once ("down").
 * No MPI types in this header: the daemon includes it without mpi.h.
 */
#ifndef CVR_MPI_H
#define CVR_MPI_H

#include <stdint.h>

#include "blocks.h"
#include "pool.h"
#include "render.h"

typedef struct cvr_mpi cvr_mpi_t;

/* MPI_Init_thread (MPI_THREAD_SERIALIZED: the daemon's threads take turns,
 * under cvr_mpi_lock), MPI_ERRORS_RETURN on a duplicate of MPI_COMM_WORLD.
 * timeout_ms bounds every wait of a frame.  Returns 0 and *out, or CVR_EIO. */
int  cvr_mpi_start(int *argc, char ***argv, int timeout_ms, cvr_mpi_t **out, cvr_err_t *err);
/* MPI_Finalize; when the job is down (a rank stopped answering) MPI_Abort
 * instead, since a finalize would wait for that rank.  NULL: no-op. */
void cvr_mpi_stop(cvr_mpi_t *m);
int  cvr_mpi_rank(const cvr_mpi_t *m);
int  cvr_mpi_size(const cvr_mpi_t *m);
int  cvr_mpi_timeout_ms(const cvr_mpi_t *m);
/* Non-zero once a wait timed out or MPI failed; msg (if not NULL) receives why. */
int  cvr_mpi_down(const cvr_mpi_t *m, char *msg, size_t msgsz);

/* Which rank holds each block: cells[b] the block's cell count; blocks in
 * decreasing cell count (ties: lower index first) each go to the rank with
 * the fewest cells so far (ties: lower rank).  The same answer on every
 * rank for the same input.  owner[b] in 0..nranks-1. */
void cvr_mpi_assign(int nblocks, const int64_t *cells, int nranks, int *owner);

typedef struct cvr_mpi_frame_stats {
    double   render_ms;      /* this rank's blocks: runs of every tile */
    double   exchange_ms;    /* run counts and runs to the compositing ranks */
    double   composite_ms;   /* sort + merge of this rank's tiles */
    double   gather_ms;      /* finished tiles to rank 0 */
    double   total_ms;
    uint64_t runs;           /* runs this rank produced */
    uint64_t bytes_sent;     /* to other ranks: runs + tiles */
    uint64_t bytes_peak;     /* the frame's own buffers at their largest (runs, packed, received, tiles) */
} cvr_mpi_frame_stats_t;

/* One frame, collective: every rank of m calls it with the same opts
 * (camera, sizes, transfer function, field, tile size, early termination)
 * and `bounds`, the whole grid's bounds; `mine` holds this rank's blocks
 * (mine->index: their indices in the grid; n may be 0; NULL: this rank
 * lacks them, it takes part and the frame fails with CVR_EINTERNAL).  On rank 0 *image
 * receives the frame (caller frees); elsewhere it is left empty.  Returns
 * 0 on every rank, or the first failure of any rank (rank 0 names the
 * rank: "rank 2: out of memory"); CVR_EIO when a rank did not answer
 * within the timeout or MPI failed (the job is then down).  opts->cancel
 * is honoured on the rank that passes it (the frame still completes its
 * exchanges, then fails with CVR_ECANCELED). */
int  cvr_mpi_frame(cvr_mpi_t *m, cvr_pool_t *pool, const cvr_blocks_t *mine, const float bounds[6],
                   const cvr_render_opts_t *opts, cvr_image_t *image, cvr_mpi_frame_stats_t *st, cvr_err_t *err);

#endif
