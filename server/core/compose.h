/* compose.h - front-to-back compositing of ray segments (compose.c; the
 * traversal hands it segment buffers, render.c writes a tile's pixels).
 *
 * A segment is one ray's stretch through one cell, 16 bytes, buffered in
 * ray order per lane.  Pixel accumulators (ws->acc, 4 floats per tile
 * pixel: premultiplied r, g, b and transmittance T) start at (0, 0, 0, 1)
 * (render.c sets them per tile); flushing a buffer early changes no bit of
 * the result.
 */
#ifndef CVR_COMPOSE_H
#define CVR_COMPOSE_H

#include <stddef.h>
#include <stdint.h>

#include "rctx.h"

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

/* The end of a run, in a segment buffer (multi-block grids, runs.h): pix
 * has CVR_SEG_RUN_END set, the first two words are the run's depths z0, z1
 * and the third is 0, so the per-segment colour and opacity code (which
 * runs over every buffered entry) reads a harmless zero-length segment.
 * The compositor turns the pixel's accumulator into a cvr_run_t in
 * ws->runs and resets it to (0, 0, 0, 1). */
#define CVR_SEG_RUN_END 0x80000000u
static inline void cvr_seg_run_end(cvr_seg_t *sg, uint32_t pix, float z0, float z1)
{
    const float w[3] = { z0, z1, 0.0f };
    __builtin_memcpy(sg, w, sizeof w);
    sg->pix = pix | CVR_SEG_RUN_END;
}

/* Composites nseg segments (and run ends) into ws->acc. */
void cvr_compose_segs(const cvr_rctx_t *rc, cvr_wscratch_t *ws, const cvr_seg_t *segs, size_t nseg);

/* Puts the background under the tile's accumulators and writes its pixels
 * [x0, x0+w) x [y0, y0+h) into rc->img (straight 8-bit RGBA, and the
 * premultiplied float copy when the image has one). */
void cvr_compose_tile(const cvr_rctx_t *rc, cvr_wscratch_t *ws, int x0, int y0, int w, int h);

#endif
