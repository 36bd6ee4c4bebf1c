/* clip.h - the near-plane slow path (clip.c; bucket.c and traverse.c call
 * it only where a vertex is behind the near plane, rc->need_clip).
 *
 * Triangles crossing the near plane are clipped to convex polygons whose
 * new corners are computed from each edge in canonical order, so every
 * triangle sharing an edge agrees; caps are the faces the near plane cuts
 * out of cells, and rays whose near-plane point lies in a cap start there.
 * Tests are exact like the projected ones (int64 edge functions, one tie
 * rule).  vid: the triangle's three vertex indices (CVR_TRI order).
 */
#ifndef CVR_CLIP_H
#define CVR_CLIP_H

#include <stdint.h>

#include "rctx.h"

/* A worker's cache of clip points: the screen point where an edge with one
 * end behind the near plane meets it is a function of the edge (its ends'
 * positions and the view), so a cached point is the one computed - the
 * walk's steps in cells the near plane cuts and the tiles' cap tests clip
 * the same few edges again and again.  Direct-mapped on the edge; an entry
 * counts while its gen is the cache's, which tile_block advances once per
 * tile and block (vertex indices are a block's).  Where a function takes cc,
 * NULL means no cache. */
#define CVR_CLIPCACHE_N 1024
typedef struct cvr_clipcache {
    uint32_t gen;
    struct {
        uint64_t lo, hi;   /* the edge's vertex indices, lo < hi */
        uint32_t gen;
        int32_t  X, Y;
    } e[CVR_CLIPCACHE_N];
} cvr_clipcache_t;

/* Does pixel (x, y) hit the clipped triangle?  1: *z (depth, >= z_near),
 * *s (scalar) and *o2d (orientation, +-1) are set; 0: outside, outputs
 * untouched. */
int cvr_clip_tri_test(const cvr_rctx_t *rc, cvr_clipcache_t *cc, const int64_t vid[3], int x, int y,
                      double *z, double *s, int *o2d);

/* Fixed-point screen bounding box bb = {xmin, xmax, ymin, ymax} and
 * orientation *o2d of the clipped triangle; 0 when nothing of it is in
 * front or its projection has no area (*o2d untouched). */
int cvr_clip_tri_bbox(const cvr_rctx_t *rc, cvr_clipcache_t *cc, const int64_t vid[3], int32_t bb[4], int *o2d);

/* Fixed-point bounding box of cell base's cap; 0 when the cell has none. */
int cvr_cap_bbox(const cvr_rctx_t *rc, cvr_clipcache_t *cc, int64_t base, int32_t bb[4]);

/* Does pixel (x, y) start in cell base's cap?  1: *s is the scalar at the
 * ray's near-plane point; 0: outside, *s untouched. */
int cvr_cap_test(const cvr_rctx_t *rc, cvr_clipcache_t *cc, int64_t base, int x, int y, float *s);

#endif
