/* render.h - one render: grid + camera + transfer function -> image.
 *
 * The data path, each stage a batch of jobs on the pool:
 *   1. project   every vertex once (screen x, y fixed point; depth)
 *   2. bin       the exterior triangles (and near-plane caps) to tiles
 *   3. tiles     per tile: build the per-pixel entry buckets (entry phase),
 *                cast each pixel's ray cell to cell (traversal), composite
 *                its segments (compositing)
 * Output is bitwise identical for any thread count and tile size.
 * A grid of several blocks (blocks.h) renders as one volume: per tile,
 * every block's rays give runs (runs.h), merged per pixel by depth.
 * Memory per render: the projected vertices (16 bytes per vertex), the tile
 * bins, and per-worker tile scratch (buckets and segments) kept in the pool.
 * The core's one entry point: api.c (HTTP renders), `cvrd render` and
 * `cvrd bench`, the distributed frame (server/mpi/) and the tests call it.
 */
#ifndef CVR_RENDER_H
#define CVR_RENDER_H

#include <stdatomic.h>
#include <stdint.h>
#include <stdio.h>

#include "blocks.h"
#include "camera.h"
#include "grid.h"
#include "image.h"
#include "pool.h"
#include "runs.h"
#include "tf.h"

/* Gradient shading (ParaView's Shade, vtkVolumeProperty's meanings and
 * defaults): colour c becomes c (ambient + diffuse |n.l|) + specular
 * |n.l|^specular_power (white), n the field's normalised gradient, l the
 * headlight (from the camera along its view direction). */
typedef struct cvr_shading {
    int    on;                /* off by default */
    double ambient;           /* 0.1 */
    double diffuse;           /* 0.7 */
    double specular;          /* 0.2 */
    double specular_power;    /* 10 */
} cvr_shading_t;

/* An opaque wall on a grid boundary face: face 0..5 = imin, imax, jmin,
 * jmax, kmin, kmax; lo/hi: inclusive cell-index ranges along the face's two
 * axes in i, j, k order (default: the whole face); block: that block's
 * face only, -1 (default) that face of every block.  Where another block
 * face holds the face, whole or cell by cell (a split face, a block
 * interface, an O-grid seam, a C-grid's wake cut: cvr_blocks_shared), it is
 * inside the volume and never a wall.  Lit
 * like shading (with its coefficients, or the defaults when shading is
 * off). */
#define CVR_MAX_SURFACES 16
typedef struct cvr_surface {
    int   face;
    float color[3];
    int   lo[2], hi[2];
    int   block;
} cvr_surface_t;

typedef struct cvr_render_opts {
    int          width, height;       /* 1..CVR_MAX_IMAGE_SIDE, product <= CVR_MAX_IMAGE_PIXELS */
    cvr_camera_t camera;
    const cvr_tf_t *tf;               /* compiled */
    int          field;               /* index into grid->fields */
    float        background[4];       /* straight RGBA in [0,1] */
    double       early_termination;   /* (0,1]; 1 disables */
    double       sample_distance;     /* 0: the exact segment integral */
    cvr_shading_t shading;
    int          nsurfaces;
    cvr_surface_t surfaces[CVR_MAX_SURFACES];
    int          tile_size;           /* CVR_TILE_SIZE_MIN..MAX (4..256), default 32 */
    int          max_workers;         /* 0: the whole pool */
    int          keep_float;          /* also fill image->rgbaf */
    int          scalar;              /* force the scalar cell test (tests compare it to SIMD) */
    const atomic_int *cancel;         /* optional: non-zero cancels (set by another thread), running tiles too */
    int          trace_x, trace_y;    /* pixel to trace, or -1 */
    FILE        *trace;               /* trace output (stderr if NULL) */
    /* Tests: called for every segment of the traced pixel's ray (depths
     * z0, z1 along the view direction, scalars at both ends). */
    void       (*on_segment)(void *arg, double z0, double z1, double s0, double s1);
    void        *on_segment_arg;
    /* Multi-block, for a process that renders some blocks of a grid whose
     * runs are composited elsewhere: view_bounds (NULL: the blocks' own)
     * are the whole grid's bounds, which the view's fixed point and near
     * plane depend on; run_sink (NULL: composite here) receives each
     * tile's runs sorted by pixel and depth, from a worker thread, and the
     * image is then left transparent. */
    const float *view_bounds;
    void       (*run_sink)(void *arg, int tile, const cvr_run_t *runs, size_t n);
    void        *run_sink_arg;
    /* With surfaces: per block of the set, where its boundary is shared, as
     * cvr_blocks_shared gives it over the whole grid for the faces the
     * surfaces name (a process holding some blocks must pass them: a face
     * shared with a block held elsewhere is not found here; a daemon
     * keeps them per grid generation), their rest bits alive until the
     * render returns; NULL: found among the blocks given, per render. */
    const cvr_shared_t *shared_faces;
    /* Optional (not with run_sink): rows [y0, y1) of the image are final -
     * called on the render's worker that finished their last tile (or on
     * the thread that called the render), one call at a time, while other
     * workers are still on later tiles, in order, each row once, every row
     * of the image before a render returns 0 (none after a failure).  For
     * encoding the image while it is being rendered.  A non-zero return:
     * no more calls (the render goes on). */
    int        (*on_rows)(void *arg, const cvr_image_t *image, int y0, int y1);
    void        *on_rows_arg;
} cvr_render_opts_t;

/* want[b] for each block b of s: bit f set when a surface of o names face f
 * of that block (the faces whose shared parts cvr_blocks_shared must find). */
void cvr_surfaces_want(const cvr_blocks_t *s, const cvr_render_opts_t *o, uint8_t *want);

typedef struct cvr_render_stats {
    double   entry_ms;        /* projection + binning + bucket building */
    double   traversal_ms;    /* cell stepping + interpolation */
    double   composite_ms;    /* colour/opacity accumulation */
    double   total_ms;        /* wall clock, whole render */
    uint64_t rays, rays_hit, cells_visited, triangle_tests, lost_rays, reentries;
    uint64_t exterior_triangles;  /* front-facing exterior triangles binned */
    int      lost_x, lost_y;      /* a pixel whose ray was lost (re-render it with a trace), or -1 */
    uint64_t bucket_entries;
    uint64_t bytes;           /* memory used by this render (see above) */
    int      workers;         /* workers the render ran on */
} cvr_render_stats_t;

/* The smallest sample_distance a render of a grid with these bounds takes:
 * its bounding-box diagonal / CVR_MAX_SAMPLES_PER_RAY (0 for a grid of no
 * extent).  Why: the diagonal bounds every ray's path through the grid, so
 * a ray takes at most that many sub-steps beyond one per segment; the
 * request resolver refuses smaller values before anything is applied, the
 * renderer again for its other callers. */
double cvr_render_min_sample_distance(const float bounds[6]);

/* Defaults: 512x512, default camera unset (caller resets it), field 0,
 * background 0, early termination 0.99, exact segment integrals, no
 * shading (coefficients at their defaults), no surfaces, tile 32, no trace. */
void cvr_render_opts_init(cvr_render_opts_t *o);

/* Render.  `image` is allocated here (caller frees with cvr_image_free).
 * Returns 0, or CVR_EINVAL / CVR_ECAMERA (bad options, err->field set),
 * CVR_ENOMEM, CVR_ECANCELED; on failure *image is left empty.  Phase times
 * in *stats are the summed worker time of each phase divided by the number
 * of workers (so they add up to about the wall clock). */
int cvr_render(cvr_pool_t *pool, const cvr_grid_t *grid, const cvr_render_opts_t *opts,
               cvr_image_t *image, cvr_render_stats_t *stats, cvr_err_t *err);

/* Render a grid of one or more blocks: opts->field indexes every block's
 * fields.  One block renders exactly as cvr_render; several give per-pixel
 * runs merged by depth (RENDERING.md, "Multi-block grids").  Same returns
 * as cvr_render. */
int cvr_render_blocks(cvr_pool_t *pool, const cvr_blocks_t *grid, const cvr_render_opts_t *opts,
                      cvr_image_t *image, cvr_render_stats_t *stats, cvr_err_t *err);

#endif
