/* store.h - the daemon's grids in POSIX shared memory, one segment per
 * block (layout and protocol: proto/cvr_shm.h; block b of grid id is
 * {prefix}{id} for b = 0, {prefix}{id}@{b} after).
 *
 * Renders take a reference (cvr_store_ref_t) that pins one complete
 * generation of every block and gives a cvr_blocks_t of views into shared
 * memory (storage == NULL).  Updates are validated first, then written
 * into the back slots and published; an update of several blocks (all
 * vertices, a field of every block) publishes them together, so no render
 * sees some blocks of it and not others.  A failed update changes nothing.
 * A grid's generation is 1 + the sum over its blocks of (generation - 1):
 * it grows by one per block publish.  Open re-attaches the valid grids
 * under the prefix and refuses the others (one log line each); DELETE
 * unlinks, mappings live until their last ref.
 */
#ifndef CVR_STORE_H
#define CVR_STORE_H

#include <stdint.h>

#include "blocks.h"
#include "grid.h"

typedef struct cvr_store cvr_store_t;

typedef struct cvr_store_ref {
    cvr_blocks_t grid;        /* the pinned generation of every block; read-only */
    void        *entry_;      /* private */
    cvr_grid_t  *views_;
    cvr_grid_t **ptrs_;
    int         *slots_;
    void        *memo_;       /* cvr_store_shared's */
} cvr_store_ref_t;

typedef struct cvr_store_block_info {
    char     shm[160];                       /* shm object name, "/cvrd-wing@2" */
    int32_t  dims[3];
    int64_t  n_vertices;
    float    bounds[6];
    uint64_t generation;                     /* the block's own */
    uint64_t bytes;                          /* shared memory in use (allocated pages) */
    int      has_blank;
} cvr_store_block_info_t;

typedef struct cvr_store_info {
    char     id[72];
    char     shm[160];                       /* block 0's shm object name, "/cvrd-bluntfin" */
    int32_t  dims[3];                        /* block 0's */
    int64_t  n_vertices;                     /* all blocks */
    int      nfields;
    char     names[CVR_MAX_FIELDS][CVR_FIELD_NAME_MAX];
    float    ranges[CVR_MAX_FIELDS][2];      /* over all blocks */
    float    bounds[6];                      /* over all blocks */
    uint64_t generation;                     /* the grid's: 1 + sum of (block generation - 1) */
    uint64_t bytes;                          /* all blocks */
    int      has_blank;                      /* some block has a mask */
    int      nblocks;
    cvr_store_block_info_t *blocks;          /* nblocks, malloc'ed: cvr_store_info_free */
} cvr_store_info_t;

/* Open the store for `prefix` ("/cvrd-"): take the prefix lock (a second
 * daemon on the same prefix is refused), re-attach segments.  write_timeout_ms
 * bounds how long an update waits for the writer lock and the back buffer.
 * Returns 0 and *out, or CVR_EINVAL (bad prefix) / CVR_EBUSY / CVR_EIO. */
int  cvr_store_open(const char *prefix, int write_timeout_ms, cvr_store_t **out, cvr_err_t *err);
/* Unmap everything; the segments stay for the next daemon.  NULL no-op. */
void cvr_store_close(cvr_store_t *st);

int  cvr_store_exists(cvr_store_t *st, const char *id);

/* Create grid `id` from the blocks of g (copied) as generation 1 of every
 * block.  CVR_EEXIST if the id (or a refused segment of that name) exists,
 * CVR_ENOMEM if /dev/shm is full.  On failure no segment is left. */
int  cvr_store_create(cvr_store_t *st, const char *id, const cvr_blocks_t *g, cvr_err_t *err);
/* Create an empty grid of nblocks blocks (zero positions and fields) to be
 * filled by PUT. */
int  cvr_store_create_empty(cvr_store_t *st, const char *id, int nblocks, const int32_t (*dims)[3], int nfields,
                            const char (*names)[CVR_FIELD_NAME_MAX], cvr_err_t *err);

/* Unlink the segments (renders in flight keep their mapping).  Also removes
 * a grid that was refused at start.  CVR_ENOTFOUND if unknown. */
int  cvr_store_delete(cvr_store_t *st, const char *id, cvr_err_t *err);

/* Fill *out (free with cvr_store_info_free).  CVR_ENOTFOUND if unknown. */
int  cvr_store_info(cvr_store_t *st, const char *id, cvr_store_info_t *out, cvr_err_t *err);
void cvr_store_info_free(cvr_store_info_t *info);   /* frees info->blocks; NULL no-op */
/* All grids, sorted by id; *out malloc'ed (free with cvr_store_list_free). */
int  cvr_store_list(cvr_store_t *st, cvr_store_info_t **out, int *count, cvr_err_t *err);
void cvr_store_list_free(cvr_store_info_t *infos, int count);
void cvr_store_totals(cvr_store_t *st, int *grids, uint64_t *bytes);

/* Pin the current generation of every block of `id`.  CVR_ENOTFOUND if
 * unknown; CVR_ENOMEM. */
int  cvr_store_acquire(cvr_store_t *st, const char *id, cvr_store_ref_t *ref, cvr_err_t *err);
void cvr_store_release(cvr_store_ref_t *ref);   /* NULL / empty ref: no-op */

/* Where the pinned blocks' boundaries are shared (cvr_blocks_shared) for
 * the faces in want[b] (the render's walls: cvr_surfaces_want), found once
 * per version of every block's vertices and want set, then kept with the
 * grid (a few sets, the least recently used dropped; a deleted grid's go
 * with it).  Keyed by each pinned slot's xyz_version (proto/cvr_shm.h), so
 * vertices changed by PUT or by a simulator, or a grid made anew under the
 * same id, never see another version's; a field update keeps them.
 * Returns 0 and *out (ref->grid.n entries, valid until cvr_store_release
 * or the next call on ref), *found 1 when they were found now, not kept
 * from before; or CVR_ENOMEM. */
int  cvr_store_shared(cvr_store_ref_t *ref, const uint8_t *want, const cvr_shared_t **out, int *found);

/* Replace positions: of block `block` (3 n_b floats), or with block < 0 of
 * every block (all blocks' vertices concatenated in block order), as one
 * new generation of each block written.  Validation (block index:
 * CVR_ENOTFOUND, field "block"; length: CVR_ESIZE; finiteness:
 * CVR_ENONFINITE) happens before anything is touched.  With ref non-NULL
 * the new generation is pinned into *ref (all blocks) before any other
 * writer can publish.  *generation receives the grid's new generation. */
int  cvr_store_put_vertices(cvr_store_t *st, const char *id, int block, const float *xyz, int64_t n_floats,
                            cvr_store_ref_t *ref, uint64_t *generation, cvr_err_t *err);
/* Replace (or add) field `name`: of one block (an existing field only: a
 * new field is added to every block at once, else the blocks' fields would
 * differ, CVR_ENOTFOUND), or with block < 0 of every block (values
 * concatenated in block order).  Same rules; adding beyond CVR_MAX_FIELDS
 * is CVR_ELIMIT. */
int  cvr_store_put_field(cvr_store_t *st, const char *id, int block, const char *name, const float *v,
                         int64_t n, uint64_t *generation, cvr_err_t *err);

#endif
