/* cluster.h - cvrd serve --mpi: the daemon spread over the ranks of an MPI
 * job (proto/MPI.md).  Rank 0 serves HTTP with its store as ever and sends
 * each render of a multi-block grid to every rank (cvr_cluster_render, the
 * API's render hook); ranks 1.. run cvr_cluster_serve: they keep the
 * blocks they own (by cell count, cvr_mpi_assign), receive a block from
 * rank 0 when its generation there is newer than theirs, and take part in
 * every frame.  A grid of one block renders on rank 0 alone, exactly as
 * without MPI.  No MPI types here: serve.c and api.c include it freely.
 */
#ifndef CVR_CLUSTER_H
#define CVR_CLUSTER_H

#include "blocks.h"
#include "cvr_mpi.h"
#include "gridsrc.h"
#include "pool.h"
#include "render.h"

typedef struct cvr_cluster cvr_cluster_t;

/* The cluster of job m on this rank's pool (both stay the caller's).
 * Returns 0 and *out, or CVR_ENOMEM. */
int  cvr_cluster_create(cvr_mpi_t *m, cvr_pool_t *pool, cvr_cluster_t **out, cvr_err_t *err);
/* Frees the cached blocks.  NULL: no-op. */
void cvr_cluster_destroy(cvr_cluster_t *c);

/* Rank 0: render grid `id` (every block, pinned by the caller) with opts,
 * as cvr_render_blocks does; ctx is the cvr_cluster_t.  Renders are taken
 * one at a time (the job runs one frame at a time).  Blocks newer than an
 * owner's copy are sent to it first.  Returns what cvr_render_blocks
 * returns, or CVR_EIO when a rank did not answer within the timeout or the
 * job is down (the message says which and why).  *st: total_ms the whole
 * frame, traversal_ms rank 0's own runs, composite_ms exchange + merge +
 * gather, entry_ms the block transfers. */
int  cvr_cluster_render(void *ctx, const char *id, const cvr_blocks_t *grid, const cvr_render_opts_t *opts,
                        cvr_image_t *image, cvr_render_stats_t *st, cvr_err_t *err);
/* Rank 0: grid `id` was just created (generation 1 of every block) from
 * the PLOT3D files `files`: the owners of its blocks read their blocks
 * from the same files (a shared file system) instead of getting them
 * from rank 0.  Bounded by the timeout; a block an owner could not read
 * is sent by the first frame that needs it.  ctx is the cvr_cluster_t. */
void cvr_cluster_created(void *ctx, const char *id, const cvr_blocks_t *grid, const cvr_grid_files_t *files);
/* Rank 0: the job's counters in the Prometheus text format (malloc'ed,
 * caller frees; NULL when out of memory): ranks, down, blocks and bytes
 * sent to owners, blocks each rank read from files.  ctx: the cluster. */
char *cvr_cluster_metrics(void *ctx);
/* Rank 0: grid `id` was deleted: the owners drop their copies.  ctx is the
 * cvr_cluster_t. */
void cvr_cluster_forget(void *ctx, const char *id);
/* Rank 0, at shutdown: the other ranks leave cvr_cluster_serve. */
void cvr_cluster_quit(cvr_cluster_t *c);
/* Ranks 1..: name the shared-memory segments of the blocks this rank
 * holds {prefix}{id}@{b} (proto/SHM.md), made when it gets a block; a
 * simulator on this machine publishes new vertices there, and the next
 * frame renders them (proto/MPI.md, "In situ").  Without it this rank
 * makes no segments.  0, or CVR_EINVAL for a malformed prefix. */
int  cvr_cluster_set_shm_prefix(cvr_cluster_t *c, const char *prefix, cvr_err_t *err);
/* Ranks 1..: take part in frames until rank 0 quits (returns 0).  SIGINT
 * and SIGTERM are ignored here (mpirun forwards them to every rank; rank 0
 * decides).  Once the job is down on this rank it never returns: it waits
 * for rank 0 to end the job (MPI_Abort), since a rank that exits makes
 * mpirun end rank 0 too. */
int  cvr_cluster_serve(cvr_cluster_t *c);

#endif
