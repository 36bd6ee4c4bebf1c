/* traverse.h - casting a tile's rays cell to cell (traverse.c; render.c
 * calls it once per tile, after cvr_tile_buckets).
 *
 * Input: the tile's sorted bucket entries (ws->sorted, ws->pix_start);
 * output: segments composited through cvr_compose_segs into ws->acc, and
 * the worker's counters.  CVR_LANES rays advance side by side, each with
 * its own segment buffer of ws->seg_cap segments in ws->seg.
 */
#ifndef CVR_TRAVERSE_H
#define CVR_TRAVERSE_H

#include "rctx.h"

/* Rays a tile job walks side by side: independent dependency chains the
 * CPU can overlap. */
#ifndef CVR_LANES
#define CVR_LANES 2
#endif

/* Casts the rays of pixels [x0, x0+w) x [y0, y0+h), CVR_LANES at a time,
 * compositing their segments as buffers fill and at the end; adds to *st. */
void cvr_trace_tile(const cvr_rctx_t *rc, cvr_wscratch_t *ws, cvr_wstats_t *st, int x0, int y0, int w, int h);

#endif
