/* store.h - the daemon's grids, one POSIX shared-memory segment each
 * (layout and protocol: proto/cvr_shm.h).
 *
 * Renders take a reference (cvr_store_ref_t) that pins one complete
 * generation and gives a cvr_grid_t view into shared memory (storage ==
 * NULL).  Updates are validated first, then written into the back slot and
 * published as one new generation; a failed update changes nothing.  Open
 * re-attaches the valid segments under the prefix and refuses the others
 * (one log line each); DELETE unlinks, mappings live until their last ref.
 */
#ifndef CVR_STORE_H
#define CVR_STORE_H

#include <stdint.h>

#include "grid.h"

typedef struct cvr_store cvr_store_t;

typedef struct cvr_store_ref {
    cvr_grid_t grid;          /* the pinned generation; read-only */
    void      *entry_;        /* private */
    int        slot_;
} cvr_store_ref_t;

typedef struct cvr_store_info {
    char     id[72];
    char     shm[160];                       /* shm object name, "/cvrd-bluntfin" */
    int32_t  dims[3];
    int64_t  n_vertices;
    int      nfields;
    char     names[CVR_MAX_FIELDS][CVR_FIELD_NAME_MAX];
    float    ranges[CVR_MAX_FIELDS][2];
    float    bounds[6];
    uint64_t generation;
    uint64_t bytes;                          /* shared memory in use (allocated pages) */
    int      has_blank;
} cvr_store_info_t;

/* Open the store for `prefix` ("/cvrd-"): take the prefix lock (a second
 * daemon on the same prefix is refused), re-attach segments.  write_timeout_ms
 * bounds how long an update waits for the writer lock and the back buffer.
 * Returns 0 and *out, or CVR_EINVAL (bad prefix) / CVR_EBUSY / CVR_EIO. */
int  cvr_store_open(const char *prefix, int write_timeout_ms, cvr_store_t **out, cvr_err_t *err);
/* Unmap everything; the segments stay for the next daemon.  NULL no-op. */
void cvr_store_close(cvr_store_t *st);

int  cvr_store_exists(cvr_store_t *st, const char *id);

/* Create grid `id` from g (copied) as generation 1.  CVR_EEXIST if the id
 * (or a refused segment of that name) exists, CVR_ENOMEM if /dev/shm is full. */
int  cvr_store_create(cvr_store_t *st, const char *id, const cvr_grid_t *g, cvr_err_t *err);
/* Create an empty grid (zero positions and fields) to be filled by PUT. */
int  cvr_store_create_empty(cvr_store_t *st, const char *id, const int32_t dims[3], int nfields,
                            const char (*names)[CVR_FIELD_NAME_MAX], cvr_err_t *err);

/* Unlink the segment (renders in flight keep their mapping).  Also removes
 * a segment that was refused at start.  CVR_ENOTFOUND if unknown. */
int  cvr_store_delete(cvr_store_t *st, const char *id, cvr_err_t *err);

int  cvr_store_info(cvr_store_t *st, const char *id, cvr_store_info_t *out, cvr_err_t *err);
/* All grids, sorted by id; *out malloc'ed (caller frees). */
int  cvr_store_list(cvr_store_t *st, cvr_store_info_t **out, int *count, cvr_err_t *err);
void cvr_store_totals(cvr_store_t *st, int *grids, uint64_t *bytes);

/* Pin the current generation of `id`.  CVR_ENOTFOUND if unknown. */
int  cvr_store_acquire(cvr_store_t *st, const char *id, cvr_store_ref_t *ref, cvr_err_t *err);
void cvr_store_release(cvr_store_ref_t *ref);   /* NULL / empty ref: no-op */

/* Replace all positions (3n floats) as one new generation.  Validation
 * (length: CVR_ESIZE, finiteness: CVR_ENONFINITE) happens before anything
 * is touched.  With ref non-NULL the new generation is pinned into *ref
 * before any other writer can publish.  *generation receives the new one. */
int  cvr_store_put_vertices(cvr_store_t *st, const char *id, const float *xyz, int64_t n_floats,
                            cvr_store_ref_t *ref, uint64_t *generation, cvr_err_t *err);
/* Replace (or add) field `name` (n floats).  Same rules; adding beyond
 * CVR_MAX_FIELDS is CVR_ELIMIT. */
int  cvr_store_put_field(cvr_store_t *st, const char *id, const char *name, const float *v,
                         int64_t n, uint64_t *generation, cvr_err_t *err);

#endif
