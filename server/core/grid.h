/* grid.h - the structured curvilinear grid the renderer reads (PROTOCOL §1).
 *
 * ni x nj x nk vertices (each >= 2), vertex (i,j,k) at linear index
 * i + ni*(j + nj*k).  Positions are float32, xyz interleaved (12 bytes per
 * vertex).  Up to CVR_MAX_FIELDS named float32 point fields.  Optional blank
 * mask: one byte per vertex, 0 where the PLOT3D IBLANK is 0 (every other
 * IBLANK value is live); a cell with any blanked corner is a hole.
 * Connectivity is implicit: nothing else is stored, nothing is precomputed
 * for rendering.
 *
 * A cvr_grid_t is either an owning grid (made by cvr_grid_create, the PLOT3D
 * reader or a generator; `storage` non-NULL, freed by cvr_grid_destroy) or a
 * view whose pointers refer to memory someone else owns (the daemon's shared
 * memory); views are built by filling the struct and have storage == NULL.
 * Typical sizes: 40k..400k vertices (Blunt Fin 40x32x32 = 41k, 0.5 MB xyz).
 * Any part of the daemon may use it: the core reads it, the loaders
 * (plot3d.h, gen.h, gridsrc.h) make it, the store (store.h) views it.
 */
#ifndef CVR_GRID_H
#define CVR_GRID_H

#include <stdint.h>

#include "cvr_error.h"
#include "cvr_limits.h"   /* CVR_MAX_FIELDS, CVR_FIELD_NAME_MAX, CVR_MAX_DIM, vertex limits */

typedef struct cvr_field {
    char   name[CVR_FIELD_NAME_MAX];
    float *values;                  /* n_vertices floats */
    float  range[2];                /* min, max over finite values */
} cvr_field_t;

typedef struct cvr_grid {
    int32_t     dims[3];            /* ni, nj, nk */
    int64_t     n_vertices;         /* ni*nj*nk */
    float      *xyz;                /* 3*n_vertices, x y z interleaved */
    uint8_t    *blank;              /* NULL, or n_vertices bytes: 1 live, 0 blanked */
    int         nfields;
    cvr_field_t fields[CVR_MAX_FIELDS];
    float       bounds[6];          /* xmin xmax ymin ymax zmin zmax */
    uint64_t    generation;         /* set by the owner (daemon); 0 for files */
    void       *storage;            /* owned block, NULL for a view */
} cvr_grid_t;

/* Check dims (each in [2, CVR_MAX_DIM]) and ni*nj*nk <= max_vertices without
 * overflow.  Returns 0 or CVR_EINVAL / CVR_ELIMIT with a message naming
 * `what` (for example "dims" or a file name). */
int cvr_grid_check_dims(const int64_t dims[3], int64_t max_vertices,
                        const char *what, cvr_err_t *err);

/* Allocate an owning grid with zeroed positions and fields.  names[0..nfields)
 * name the fields (1..31 chars).  with_blank allocates a blank mask set to 1.
 * Returns 0 and *out, or a negative code with *out untouched. Caller frees
 * with cvr_grid_destroy. */
int cvr_grid_create(const int32_t dims[3], int nfields, const char *const *names,
                    int with_blank, cvr_grid_t **out, cvr_err_t *err);
void cvr_grid_destroy(cvr_grid_t *g);   /* NULL is a no-op */

/* Recompute bounds from xyz, and every field's range. */
void cvr_grid_update_bounds(cvr_grid_t *g);
void cvr_grid_update_range(cvr_grid_t *g, int field);
void cvr_grid_update_ranges(cvr_grid_t *g);

/* Index of the field called `name`, or -1. */
int cvr_grid_find_field(const cvr_grid_t *g, const char *name);

/* 1 if every value in v[0..n) is finite, else 0 and *bad = first bad index. */
int cvr_all_finite(const float *v, int64_t n, int64_t *bad);

static inline int64_t cvr_grid_index(const cvr_grid_t *g, int64_t i, int64_t j, int64_t k)
{
    return i + (int64_t)g->dims[0] * (j + (int64_t)g->dims[1] * k);
}

#endif
