/* bucket.h - the entry phase: exterior triangles -> tiles -> per-pixel
 * entry buckets (bucket.c; render.c runs its jobs, traverse.c reads the
 * entries).
 *
 * A bin job owns one range of work items and builds its own per-tile CSR
 * lists (tri_start/tri, cap_start/cap: ntiles + 1 offsets), so bin jobs
 * never share memory.  A tile's buckets live in the worker's scratch for
 * that tile only: entries sorted by pixel (pix_start) and, per pixel, by
 * (depth, cell, triangle), an order that never depends on the tiling.
 */
#ifndef CVR_BUCKET_H
#define CVR_BUCKET_H

#include <stdint.h>

#include "rctx.h"

/* An entry into the grid along one pixel's ray (a bucket tuple), 16 bytes. */
typedef struct cvr_bentry {
    float    z;       /* depth of the entry point */
    float    s;       /* scalar there */
    uint32_t base;    /* cell */
    uint8_t  local;   /* entry triangle 0..11, or CVR_ENTRY_CAP */
    int8_t   o_in;    /* orientation o2d * CVR_FACE_OUT of the entry triangle */
    uint16_t pix;     /* pixel within the tile */
} cvr_bentry_t;
#define CVR_ENTRY_CAP 12   /* entry through a near-plane cap, not a triangle */
/* The entry's types bound two limits of cvr_limits.h. */
_Static_assert((uint64_t)CVR_TILE_SIZE_MAX * CVR_TILE_SIZE_MAX - 1 <= UINT16_MAX,
               "pix (uint16_t) indexes every pixel of the largest tile");
_Static_assert(CVR_RENDER_MAX_VERTICES <= UINT32_MAX, "base (uint32_t) names every cell");

/* Bin refs: exterior triangle (base << 4 | local), or cap cell base. */
typedef struct cvr_binjob {
    int       item0, item1;     /* work items [item0, item1) */
    uint32_t *tri_start;        /* ntiles + 1 */
    uint64_t *tri;
    uint32_t *cap_start;        /* ntiles + 1, NULL when no caps */
    uint32_t *cap;
    uint64_t  n_front;          /* front-facing exterior triangles binned */
    int       rc;
} cvr_binjob_t;

/* A bin work item: faces of one grid plane (axis 0..2, vertex index
 * `plane`, cell rows [row0,row1) of the slower in-plane axis), or, with
 * axis 3, the cells of k-slabs [row0,row1) for near-plane caps. */
typedef struct cvr_binitem {
    int axis, plane, row0, row1;
} cvr_binitem_t;

/* Pool job `job` of the bin batch (ctx: the cvr_rctx_t): bins the work
 * items of rc->bj[job] and sets its rc to 0 or CVR_ENOMEM. */
void cvr_bin_job(void *ctx, int job, int worker);

/* Scan-converts the binned triangles and caps of tile `tile` (pixels
 * [x0, x0+w) x [y0, y0+h)) into ws->sorted / ws->pix_start.  Returns 0, or
 * CVR_ENOMEM (the buckets are then incomplete).  Without entries
 * (ws->nent == 0) pix_start is left as it was: there is no ray to cast. */
int cvr_tile_buckets(const cvr_rctx_t *rc, cvr_wscratch_t *ws, int tile, int x0, int y0, int w, int h);

#endif
