/* rctx.h - state shared by the phases of one render (internal header).
 *
 * cvr_rctx_t is built by render.c and read by every job: the view, the
 * projected vertices, the tile bins, the compiled transfer function and the
 * per-worker counters.  Per-worker scratch (cvr_wscratch_t) lives in the
 * pool's worker slot and is reused across tiles and renders: the buckets
 * of the current tile, its segment buffer and its pixel accumulators.
 * Cells are named by the vertex index of their corner 0 ("base").
 */
#ifndef CVR_RCTX_H
#define CVR_RCTX_H

#include <stdint.h>
#include <stdio.h>
#include <time.h>

#include "cell.h"
#include "project.h"
#include "render.h"

/* An entry into the grid along one pixel's ray (a bucket tuple). */
typedef struct cvr_bentry {
    float    z;       /* depth of the entry point */
    float    s;       /* scalar there */
    uint32_t base;    /* cell */
    uint8_t  local;   /* entry triangle 0..11, or CVR_ENTRY_CAP */
    int8_t   o_in;    /* orientation o2d * CVR_FACE_OUT of the entry triangle */
    uint16_t pix;     /* pixel within the tile */
} cvr_bentry_t;
#define CVR_ENTRY_CAP 12

/* Rays a tile job walks side by side: independent dependency chains the
 * CPU can overlap. */
#ifndef CVR_LANES
#define CVR_LANES 2
#endif

/* A segment of a ray inside one cell.  Without sample_distance the
 * traversal has already sampled the transfer function at the midpoint (it
 * needs the opacity for early termination), so the segment carries the
 * table position and the optical depth; with sample_distance it carries
 * the scalar at both ends and the world length, for the sub-steps. */
typedef struct cvr_seg {
    union {
        struct { float x, frac; int32_t idx; };   /* optical depth, table position */
        struct { float s0, s1, len; };            /* sub-stepped form */
    };
    uint32_t pix;
} cvr_seg_t;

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

typedef struct cvr_wstats {
    double   t_entry, t_trav, t_comp;   /* seconds */
    uint64_t rays_hit, cells, tests, lost, reentries, entries, segs;
    int      lost_x, lost_y;   /* the last lost pixel of this worker, -1 if none */
    char     pad[64];
} cvr_wstats_t;

typedef struct cvr_rctx {
    const cvr_grid_t        *g;
    const cvr_render_opts_t *o;
    cvr_view_t               view;
    cvr_pvert_t             *pv;
    int64_t                  n;
    int                      ni, nj, nk;
    int64_t                  sj, sk;       /* vertex strides of j and k */
    int64_t                  off[8];       /* corner offsets */
    int64_t                  toff[12][3];  /* triangle corner offsets (CVR_TRI order) */
    const uint8_t           *blank;        /* NULL: every cell is live */
    int                      need_clip;    /* some vertex is behind the near plane */
    int                      scalar;       /* use the scalar cell test, not SIMD (tests) */
    int                      ts, tx, ty, ntiles;
    cvr_binitem_t           *items;
    int                      nitems;
    cvr_binjob_t            *bj;
    int                      nbj;
    const cvr_tf_t          *tf;
    float                    tau_max;      /* optical depth of early termination */
    float                    sdist;        /* sample distance, 0 = whole segment */
    float                    et;
    float                    bg[4];        /* premultiplied background */
    int                      max_steps;
    cvr_image_t             *img;
    cvr_wstats_t            *wst;          /* per worker */
    cvr_pool_t              *pool;
    int                      trace_x, trace_y;
    FILE                    *trace;
    int                      fail;         /* a job ran out of memory */
} cvr_rctx_t;

typedef struct cvr_wscratch {
    int           pix_cap;                 /* tile pixels */
    cvr_bentry_t *ent, *sorted;
    size_t        ent_cap, nent;
    uint32_t     *pix_start;               /* pix_cap + 1 */
    cvr_seg_t    *seg;                     /* CVR_LANES buffers of seg_cap segments */
    size_t        seg_cap;
    float        *acc;                     /* pix_cap * 4: premultiplied rgb, transmittance */
    size_t        bytes;
} cvr_wscratch_t;

/* Cell liveness: inside the grid and no blanked corner. */
static inline int cvr_cell_live(const cvr_rctx_t *rc, int64_t base)
{
    if (!rc->blank) return 1;
    const uint8_t *b = rc->blank + base;
    return b[0] & b[1] & b[rc->sj] & b[rc->sj + 1] & b[rc->sk] & b[rc->sk + 1] &
           b[rc->sk + rc->sj] & b[rc->sk + rc->sj + 1];
}

static inline double cvr_now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

/* bucket.c */
void cvr_bin_job(void *ctx, int job, int worker);
int  cvr_tile_buckets(const cvr_rctx_t *rc, cvr_wscratch_t *ws, int tile, int x0, int y0, int w, int h);
/* traverse.c: cast the rays of the tile's pixels from their sorted bucket
 * entries (ws->sorted, ws->pix_start), CVR_LANES at a time, compositing
 * their segments through cvr_compose_segs as buffers fill and at the end. */
void cvr_trace_tile(const cvr_rctx_t *rc, cvr_wscratch_t *ws, cvr_wstats_t *st, int x0, int y0, int w, int h);
/* compose.c: composite segments into ws->acc; write the tile's pixels. */
void cvr_compose_segs(const cvr_rctx_t *rc, cvr_wscratch_t *ws, const cvr_seg_t *segs, size_t nseg);
void cvr_compose_tile(const cvr_rctx_t *rc, cvr_wscratch_t *ws, int x0, int y0, int w, int h);
/* clip.c: the near-plane slow path */
int  cvr_clip_tri_test(const cvr_rctx_t *rc, const int64_t vid[3], int x, int y, double *z,
                       double *s, int *o2d);
int  cvr_clip_tri_bbox(const cvr_rctx_t *rc, const int64_t vid[3], int32_t bb[4], int *o2d);
int  cvr_cap_bbox(const cvr_rctx_t *rc, int64_t base, int32_t bb[4]);
int  cvr_cap_test(const cvr_rctx_t *rc, int64_t base, int x, int y, float *s);

#endif
