/* runs.h - what one block contributes to one pixel's ray (a run), and the
 * merge of the runs of all blocks into the pixel (multi-block grids;
 * RENDERING.md, "Multi-block grids").
 *
 * A run is a stretch of a ray inside one block: entered at depth z0 (a
 * front-facing exterior face of the block, or the eye), left at z1 (the
 * block's boundary, a hole, early termination), with the premultiplied
 * colour and the opacity of its segments composited front to back.  Runs
 * of one block follow the ray; blocks do not overlap, so the runs of all
 * blocks sorted by depth are the ray's segments in order, and compositing
 * them front to back gives the pixel one block would.  A ray that goes
 * A -> B -> A -> C gives A two runs.
 *
 * Records are fixed size and flat (32 bytes, no pointers): a tile's runs
 * are one array that can be sent between processes as bytes.  Sorted, a
 * tile's array is ordered by pixel, then depth, then block; a pixel's runs
 * are a contiguous range.  Typical: 1..5 runs per pixel and block.
 */
#ifndef CVR_RUNS_H
#define CVR_RUNS_H

#include <stddef.h>
#include <stdint.h>

#include "image.h"

/* The most a multi-block pixel may differ from the single-block pixel
 * through early termination (premultiplied, per channel): the merge can
 * stop a ray only at the end of a run, so runs are closed before they grow
 * an optical depth of more than -ln(1 - CVR_RUN_MERGE_ERROR / (1 - et))
 * (RENDERING.md).  Why 1/512: half of the 1/255 the images are compared
 * at, leaving the other half to rounding. */
#define CVR_RUN_MERGE_ERROR (1.0 / 512)

typedef struct cvr_run {
    float    z0, z1;   /* depth along the view direction where the run starts and ends (z0 <= z1) */
    float    c[4];     /* premultiplied r, g, b, and opacity a = 1 - transmittance of the run */
    uint32_t block;    /* the block's index in its grid */
    uint32_t pix;      /* pixel within its tile: (y - y0) * tile width + (x - x0) */
} cvr_run_t;

_Static_assert(sizeof(cvr_run_t) == 32, "a run is 32 bytes on every platform (it travels as bytes)");

/* Sort runs[0..n) of a tile of npix pixels by (pix, z0, block), keeping the
 * input order of runs equal in all three (runs of one block arrive in ray
 * order), into out[0..n); pix_start[0..npix] receives where each pixel's
 * runs begin (pix_start[npix] = n).  Every pix must be < npix. */
void cvr_runs_sort(const cvr_run_t *runs, size_t n, int npix, cvr_run_t *out, uint32_t *pix_start);

/* Composite a tile's sorted runs front to back into acc (4 floats per
 * pixel: premultiplied r, g, b and transmittance T, which the caller
 * initialises, normally to 0, 0, 0, 1): C += T c, T *= 1 - a, a pixel's
 * later runs skipped once T <= tmin (1 - early_termination). */
void cvr_runs_merge(const cvr_run_t *runs, const uint32_t *pix_start, int npix, float tmin, float *acc);

/* Put the background (straight RGBA in [0,1], the request's) under a
 * tile's merged accumulators and write pixels [x0, x0+w) x [y0, y0+h) into
 * im, exactly as a render writes its tiles (compose.c). */
void cvr_runs_write_tile(cvr_image_t *im, const float background[4], const float *acc, int x0, int y0, int w,
                         int h);

#endif
