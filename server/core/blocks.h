/* blocks.h - a grid of several structured blocks, rendered as one volume
 * (RENDERING.md, "Multi-block grids").
 *
 * 1..CVR_MAX_BLOCKS blocks, each a cvr_grid_t of its own (dims, positions,
 * IBLANK mask), all with the same fields in the same order: field f is one
 * quantity over the whole volume.  Blocks do not overlap; a face two blocks
 * share (a split face, a block interface) is held by both, vertex for
 * vertex, as PLOT3D multi-block files hold it.  bounds and the field
 * ranges are the unions over the blocks.  A set owns its blocks (the PLOT3D
 * reader, the generators, cvr_blocks_split) or views blocks someone else
 * owns (the daemon's shared memory: owned == 0).  Typical: 1 block (every
 * single-block grid is a set of one), 2..64 for CFD multi-block grids.
 */
#ifndef CVR_BLOCKS_H
#define CVR_BLOCKS_H

#include <stdint.h>

#include "grid.h"

typedef struct cvr_blocks {
    int          n;                          /* blocks, 1..CVR_MAX_BLOCKS (0 while empty) */
    cvr_grid_t **b;                          /* n blocks, in block order */
    int          owned;                      /* cvr_blocks_free destroys the blocks */
    int          nfields;                    /* every block's field count */
    float        bounds[6];                  /* union: xmin xmax ymin ymax zmin zmax */
    float        ranges[CVR_MAX_FIELDS][2];  /* union of the blocks' ranges, per field */
    uint64_t     generation;                 /* set by the owner (daemon); 0 for files */
    const uint32_t *index;                   /* NULL: block b is block b of its grid; else its index
                                                there (a process rendering some blocks of a grid) */
    cvr_grid_t  *one_;                       /* storage of b for cvr_blocks_wrap */
} cvr_blocks_t;

/* An empty owning set.  No allocation. */
void cvr_blocks_init(cvr_blocks_t *s);

/* A set of one block viewing g (not owned; s->b points into s, so the set
 * must not be copied).  Bounds and ranges are g's. */
void cvr_blocks_wrap(cvr_blocks_t *s, cvr_grid_t *g);

/* Append g, which the set takes over in every case (destroyed here on
 * failure when the set owns its blocks).  g's fields must be the set's by
 * name (any order: g's are put in the set's order); else CVR_EINVAL with
 * err->field `what` ("blocks[2]"), naming both field lists.  More than
 * CVR_MAX_BLOCKS blocks is CVR_ELIMIT (limit max_blocks).  Bounds and
 * ranges are updated.  Returns 0 or the code; the set is unchanged on
 * failure. */
int cvr_blocks_add(cvr_blocks_t *s, cvr_grid_t *g, const char *what, cvr_err_t *err);

/* Destroy the owned blocks and the block array; s becomes empty.  NULL and
 * an empty set are no-ops. */
void cvr_blocks_free(cvr_blocks_t *s);

/* Recompute the union bounds and ranges from the blocks' own. */
void cvr_blocks_update(cvr_blocks_t *s);

/* Vertices of all blocks. */
int64_t cvr_blocks_vertices(const cvr_blocks_t *s);

/* Index of the field called `name` (the same in every block), or -1. */
int cvr_blocks_find_field(const cvr_blocks_t *s, const char *name);

/* Split g into parts[0] x parts[1] x parts[2] blocks along its index axes
 * (block (bi, bj, bk) is block bi + parts[0] (bj + parts[1] bk)), each part
 * as near as possible the same number of cells, the faces between them
 * duplicated: block bi along i holds vertex layers lo..hi with hi the next
 * block's lo.  Positions, fields and IBLANK are copied exactly, so the set
 * describes g's volume vertex for vertex.  parts[a] in 1..ni-1 (each block
 * keeps a cell), the product at most CVR_MAX_BLOCKS; else CVR_EINVAL /
 * CVR_ELIMIT naming `what`.  Returns 0 and *out (an owning set, caller
 * frees), or a code with *out empty. */
int cvr_blocks_split(const cvr_grid_t *g, const int32_t parts[3], const char *what, cvr_blocks_t *out,
                     cvr_err_t *err);

/* The block faces another block face (or another face of the same block:
 * an O-grid seam) holds whole, vertex for vertex in some orientation
 * (positions compared exactly): split faces and block interfaces, which
 * are inside the volume.  mask[b] bit f (0..5 = imin, imax, jmin, jmax,
 * kmin, kmax) is set for such a face of block b.  Cost: the corner tests
 * of every pair of faces, then one pass over the vertices of each
 * candidate pair.  cvr_blocks_shared also finds faces shared in part. */
void cvr_blocks_shared_faces(const cvr_blocks_t *s, uint8_t *mask);

/* Where a block's boundary is inside the volume: its faces held whole
 * (as cvr_blocks_shared_faces) and, on the other faces, the face cells
 * another boundary face cell holds, its four corners vertex for vertex (a
 * patched interface where a face meets several blocks, an L- or T-shaped
 * set of blocks, a C-grid's wake cut along one face of its own block).
 * Exact, any number of cells: up to CVR_FACE_PARTS rectangles per face
 * (lo..hi, inclusive cell indices along the face's two axes in i, j, k
 * order, as cvr_surface_t's ranges) and, only when those do not cover
 * them all, rest[f]: one bit per face cell of the cells the rectangles
 * leave (cell (u, v) is bit i & 7 of byte i >> 3, i = u + rest_nu[f] v,
 * rest_nu[f] the face's cells along its first axis).  Why both: a split
 * face or an L needs one or two rectangles and no memory; a face meeting
 * 5 or more blocks needs the bits.  Memory: at most one bit per cell of
 * the faces looked at.  rest points to storage someone owns: the caller
 * of cvr_blocks_shared (cvr_shared_free), or a buffer cvr_shared_unpack
 * read.  A struct copy is a view of the same bits. */
#define CVR_FACE_PARTS 4
typedef struct cvr_face_part {
    int32_t lo[2], hi[2];
} cvr_face_part_t;
typedef struct cvr_shared {
    uint8_t         whole;      /* bit f: face f held whole */
    uint8_t         nparts[6];  /* parts of face f (0 when whole) */
    cvr_face_part_t part[6][CVR_FACE_PARTS];
    const uint8_t  *rest[6];    /* NULL, or the cells of face f the parts leave (bits, above) */
    int32_t         rest_nu[6];
} cvr_shared_t;

/* out[b] for each block b of s; parts are looked for on the faces in
 * want[b] (bit f; NULL: every face), e.g. those a surface names.  Cost:
 * cvr_blocks_shared_faces, then for each wanted face and each face whose
 * bounding box touches it (itself included), a hash of that face's vertices
 * inside the wanted one's box and a lookup per cell of the wanted face
 * inside the other's box.  out's rest bits are malloc'ed (caller frees:
 * cvr_shared_free).  Returns 0, or CVR_ENOMEM (out then holds the whole
 * faces and the parts found so far, and must still be freed). */
int cvr_blocks_shared(const cvr_blocks_t *s, const uint8_t *want, cvr_shared_t *out);

/* Free the rest bits cvr_blocks_shared allocated in out[0..n-1] and clear
 * them (the parts stay).  Only for sets cvr_blocks_shared filled; NULL is
 * a no-op. */
void cvr_shared_free(cvr_shared_t *out, int n);

/* ---- the shared cells as bytes (a process sends them to others) ----
 * Per block: whole, a byte of the faces with rest bits, nparts[6], the
 * parts (4 int32 each, this build's byte order: sender and receivers are
 * one build), then each rest's bytes in face order; their sizes follow
 * from the block's dims. */

/* Bytes cvr_shared_pack writes for sh[0..n-1] of blocks of these dims
 * (dims[b] the vertex counts of block b). */
size_t cvr_shared_packed_size(const cvr_shared_t *sh, int n, const int32_t (*dims)[3]);

/* The most bytes n blocks of these dims can pack to: a receiver refuses
 * a longer message before allocating it. */
size_t cvr_shared_packed_max(int n, const int32_t (*dims)[3]);

/* Write sh[0..n-1] to buf (cvr_shared_packed_size bytes). */
void cvr_shared_pack(const cvr_shared_t *sh, int n, const int32_t (*dims)[3], uint8_t *buf);

/* Read n blocks of these dims from buf[0..len), checked: every count,
 * range and size must be one cvr_shared_pack writes for such blocks, and
 * len exactly theirs.  Returns 0 and out[0..n-1], whose rest bits point
 * into buf (valid while buf is), or CVR_EINVAL (out untouched). */
int cvr_shared_unpack(const uint8_t *buf, size_t len, int n, const int32_t (*dims)[3], cvr_shared_t *out);

/* Face cell (u, v) of face f is inside the volume. */
static inline int cvr_shared_at(const cvr_shared_t *sh, int f, int u, int v)
{
    if (sh->whole >> f & 1) return 1;
    for (int p = 0; p < sh->nparts[f]; p++) {
        const cvr_face_part_t *q = &sh->part[f][p];
        if (u >= q->lo[0] && u <= q->hi[0] && v >= q->lo[1] && v <= q->hi[1]) return 1;
    }
    const uint8_t *r = sh->rest[f];
    if (!r) return 0;
    const size_t i = (size_t)u + (size_t)sh->rest_nu[f] * (size_t)v;
    return r[i >> 3] >> (i & 7) & 1;
}

#endif
