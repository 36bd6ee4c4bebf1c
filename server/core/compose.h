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

/* A segment of a ray inside one cell: the scalar at its front and back
 * ends, its world length, and its lighting (shading: colour factor `lit`
 * and white specular `spec`; 1 and 0 unshaded).  The compositor turns it
 * into colour and opacity: by default the exact integral (preint.h), with
 * sample_distance by sub-steps.  len < 0 marks an opaque surface where the
 * ray ends: its lit colour in s0, s1, lit (r, g, b). */
typedef struct cvr_seg {
    float    s0, s1, len;
    uint32_t pix;
    float    lit, spec;
} cvr_seg_t;

/* The end of a run, in a segment buffer (multi-block grids, runs.h): pix
 * has CVR_SEG_RUN_END set, s0 and s1 hold the run's depths z0, z1, len is
 * 0 (lit 1, spec 0).  The compositor turns the pixel's accumulator into a
 * cvr_run_t in ws->runs and resets it to (0, 0, 0, 1). */
#define CVR_SEG_RUN_END 0x80000000u
static inline void cvr_seg_run_end(cvr_seg_t *sg, uint32_t pix, float z0, float z1)
{
    *sg = (cvr_seg_t){ z0, z1, 0.0f, pix | CVR_SEG_RUN_END, 1.0f, 0.0f };
}

/* A run ends (multi-block): the accumulator acc (premultiplied r, g, b,
 * transmittance) becomes a run record [z0, z1] of pixel pix in ws->runs
 * unless nothing was composited into it (0, 0, 0, 1), and is reset to
 * (0, 0, 0, 1).  Out of memory: the record is dropped and ws->runs_fail
 * set (the render fails).  The segment buffers' run ends come here, and
 * the 16-lane walk's runs, whose accumulators are the lanes' own. */
void cvr_run_close_acc(const cvr_rctx_t *rc, cvr_wscratch_t *ws, uint32_t pix, float z0, float z1, float acc[4]);

/* Composites nseg segments (and run ends) into ws->acc. */
void cvr_compose_segs(const cvr_rctx_t *rc, cvr_wscratch_t *ws, const cvr_seg_t *segs, size_t nseg);

/* Puts the background under the tile's accumulators and writes its pixels
 * [x0, x0+w) x [y0, y0+h) into rc->img (straight 8-bit RGBA, and the
 * premultiplied float copy when the image has one). */
void cvr_compose_tile(const cvr_rctx_t *rc, cvr_wscratch_t *ws, int x0, int y0, int w, int h);

/* The same for a tile no ray entered (every accumulator (0, 0, 0, 1), not
 * read): the background's pixel, once, in every pixel of the tile. */
void cvr_compose_tile_empty(const cvr_rctx_t *rc, int x0, int y0, int w, int h);

#endif
