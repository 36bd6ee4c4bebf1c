/* rctx.h - the render context: state shared by the phases of one render
 * (internal to the core: render.c builds it; bucket, clip, traverse and
 * compose read it; nothing outside server/core/ includes it).
 *
 * Jobs write only what is theirs: the projected vertices of their range,
 * their bin job, their tile's pixels, their worker's counters (cvr_wstats_t,
 * padded so workers never share a cache line) and the fail flag.  Worker
 * scratch (cvr_wscratch_t) lives in the pool's worker slot and is reused
 * across tiles and renders: the current tile's buckets, segment buffers and
 * pixel accumulators; the stage headers own their element types.  Cells are
 * named by the vertex index of their corner 0 ("base").
 */
#ifndef CVR_RCTX_H
#define CVR_RCTX_H

#include <stdint.h>
#include <stdio.h>

#include "cell.h"
#include "cvr_clock.h"
#include "project.h"
#include "render.h"

/* Owned by the stage rooms: bucket.h (entries, bin jobs and items) and
 * compose.h (segments). */
struct cvr_bentry;
struct cvr_binitem;
struct cvr_binjob;
struct cvr_seg;
struct cvr_run;   /* runs.h */
struct cvr_clipcache;   /* clip.h */

typedef struct cvr_wstats {
    double   t_entry, t_trav, t_comp;   /* ms (cvr_clock.h) */
    uint64_t rays_hit, cells, tests, lost, reentries, entries, segs;
    int      lost_x, lost_y;   /* the last lost pixel of this worker, -1 if none */
    size_t   scratch;          /* the worker's scratch bytes after its last tile of this render */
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
    struct cvr_binitem      *items;        /* bucket.h */
    int                      nitems;
    struct cvr_binjob       *bj;           /* bucket.h */
    int                      nbj;
    const cvr_tf_t          *tf;
    float                    tau_max;      /* optical depth of early termination */
    float                    sdist;        /* sample distance, 0 = whole segment */
    float                    et;
    float                    bg[4];        /* premultiplied background */
    int                      shade;        /* gradient shading on */
    float                    ka, kd, ks, kp;   /* ambient, diffuse, specular, specular power */
    float                    light[3];     /* unit vector towards the headlight (-view direction) */
    float                   *grad;         /* shading: per-vertex gradient, 3 floats (gradient.h) */
    int                      nsurf;        /* opaque boundary surfaces (render.h) */
    const cvr_surface_t     *surf;
    cvr_shared_t             shared;       /* surfaces: where this block's boundary is shared (blocks.h) */
    int                      max_steps;
    cvr_image_t             *img;
    cvr_wstats_t            *wst;          /* per worker */
    cvr_pool_t              *pool;
    int                      trace_x, trace_y;
    FILE                    *trace;
    int                      fail;         /* a job ran out of memory */
    /* Multi-block grids (RENDERING.md): the traversal closes a run where
     * the ray leaves this block, and before a segment that would raise the
     * run's optical depth above run_split; each run becomes a cvr_run_t
     * (the compositor's, or the 16-lane walk's: cvr_run_close_acc).  runs == 0: the single-block path, pixels directly. */
    int                      runs;
    uint32_t                 block;        /* this block's index in its grid */
    float                    run_split;    /* optical depth per run (INFINITY: no split) */
} cvr_rctx_t;

typedef struct cvr_wscratch {
    int                pix_cap;            /* tile pixels */
    struct cvr_bentry *ent, *sorted;       /* bucket.h */
    size_t             ent_cap, nent;
    uint32_t          *pix_start;          /* pix_cap + 2 (cvr_tile_buckets) */
    struct cvr_seg    *seg;                /* compose.h: CVR_LANES buffers of seg_cap segments */
    size_t             seg_cap;
    float             *acc;                /* pix_cap * 4: premultiplied rgb, transmittance */
    struct cvr_run    *runs, *runs_sorted; /* the tile's runs (multi-block), runs_cap each */
    size_t             nruns, runs_cap;
    int                runs_fail;          /* a run was dropped: out of memory */
    struct cvr_clipcache *clip;            /* clip.h; NULL until a render clips (or out of memory) */
    size_t             bytes;
} cvr_wscratch_t;

/* Whether the render is cancelled: one load, cheap enough for the tile
 * loops to ask every few hundred ray steps or sub-stepped segments, so a
 * cancelled render frees its workers in about a millisecond rather than
 * at the end of its running tiles. */
static inline int cvr_rctx_canceled(const cvr_rctx_t *rc)
{
    return rc->o->cancel && atomic_load_explicit(rc->o->cancel, memory_order_relaxed);
}

/* Cell liveness: inside the grid and no blanked corner. */
static inline int cvr_cell_live(const cvr_rctx_t *rc, int64_t base)
{
    if (!rc->blank) return 1;
    const uint8_t *b = rc->blank + base;
    return b[0] & b[1] & b[rc->sj] & b[rc->sj + 1] & b[rc->sk] & b[rc->sk + 1] &
           b[rc->sk + rc->sj] & b[rc->sk + rc->sj + 1];
}

#endif
