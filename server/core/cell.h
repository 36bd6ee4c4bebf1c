/* cell.h - a hexahedral cell's 8 corners, 6 faces and 12 triangles, and the
 * exact 2D point-in-triangle test every phase shares (internal header).
 *
 * Corner c = di + 2 dj + 4 dk sits at vertex base + di + ni dj + ni nj dk, so
 * corner numbers order like global vertex indices.  Faces: 0 i-min, 1 i-max,
 * 2 j-min, 3 j-max, 4 k-min, 5 k-max; triangle t = 2 face + half, corners in
 * the order of PROTOCOL §1: (p00,p10,p11) and (p00,p11,p01).
 *
 * Watertightness: projected vertices are fixed point (1/256 pixel or finer), edge
 * functions are exact int64, every edge is evaluated in one canonical
 * direction (lower vertex first), and ties are broken by symbolically moving
 * the pixel centre by (eps, eps^2).  So every decision is exact for one
 * consistent picture: a ray through a shared edge or vertex is claimed by
 * exactly one side, and a closed cell is always left through some face.
 */
#ifndef CVR_CELL_H
#define CVR_CELL_H

#include <stdint.h>

#include "likely.h"

/* Fixed-point sub-pixel resolution of projected vertices: chosen per frame
 * (cvr_view_t.sub_bits) between these, as fine as the coordinate range allows. */
#define CVR_SUBPIXEL_MIN_BITS 8
#define CVR_SUBPIXEL_MAX_BITS 14
/* Projected coordinates stay within +-CVR_FIX_LIMIT so that differences fit
 * in int32 and edge functions in int64 without overflow. */
#define CVR_FIX_LIMIT     (1 << 30)
#define CVR_PV_INVALID    INT32_MIN   /* X of a vertex behind the near plane */

/* A projected vertex: 16 bytes, four to a cache line.  The scalar of the
 * field being rendered is copied in, so a ray step touches nothing else. */
typedef struct cvr_pvert {
    int32_t X, Y;   /* pixel coordinates << sub_bits (pixel centres are multiples),
                       X == CVR_PV_INVALID behind the near plane */
    float   q;      /* perspective: 1/depth; parallel: depth */
    float   s;      /* scalar */
} cvr_pvert_t;

/* Triangle t -> its three corners, spec order. */
static const uint8_t CVR_TRI[12][3] = {
    { 0, 2, 6 }, { 0, 6, 4 },   /* i-min: p00=0 p10=2 p11=6 p01=4 */
    { 1, 3, 7 }, { 1, 7, 5 },   /* i-max */
    { 0, 1, 5 }, { 0, 5, 4 },   /* j-min: p00=0 p10=1 p11=5 p01=4 */
    { 2, 3, 7 }, { 2, 7, 6 },   /* j-max */
    { 0, 1, 3 }, { 0, 3, 2 },   /* k-min: p00=0 p10=1 p11=3 p01=2 */
    { 4, 5, 7 }, { 4, 7, 6 },   /* k-max */
};
/* +1 if the spec order of the face's triangles winds outward in index space
 * (right-handed identity map), -1 if inward. */
static const int8_t CVR_FACE_OUT[6] = { -1, +1, +1, -1, -1, +1 };
/* 3-bit-per-triangle corner masks for the bounding-box reject. */
static const uint8_t CVR_TRI_MASK[12] = {
    (1 << 0) | (1 << 2) | (1 << 6), (1 << 0) | (1 << 6) | (1 << 4),
    (1 << 1) | (1 << 3) | (1 << 7), (1 << 1) | (1 << 7) | (1 << 5),
    (1 << 0) | (1 << 1) | (1 << 5), (1 << 0) | (1 << 5) | (1 << 4),
    (1 << 2) | (1 << 3) | (1 << 7), (1 << 2) | (1 << 7) | (1 << 6),
    (1 << 0) | (1 << 1) | (1 << 3), (1 << 0) | (1 << 3) | (1 << 2),
    (1 << 4) | (1 << 5) | (1 << 7), (1 << 4) | (1 << 7) | (1 << 6),
};

/* CVR_TRI_MIXED[m]: bit t set when triangle t's three corners are not all
 * on one side in the 8-bit corner mask m (bit c: corner c right of / below
 * the pixel centre).  A triangle can contain the centre only if it is
 * mixed in both x and y: the bounding-box reject for all 12 at once. */
static const uint16_t CVR_TRI_MIXED[256] = {
    0x000, 0x333, 0x11c, 0x33f, 0x2c1, 0x3f3, 0x3dd, 0x3ff, 0x344, 0x377, 0x35c, 0x27f,
    0x3c5, 0x1f7, 0x3dd, 0x0ff, 0xc22, 0xf33, 0xd3e, 0xf3f, 0xee3, 0xff3, 0xfff, 0xfff,
    0xf66, 0xf77, 0xf7e, 0xe7f, 0xfe7, 0xdf7, 0xfff, 0xcff, 0x438, 0x73b, 0x53c, 0x72f,
    0x6f9, 0x7fb, 0x7fd, 0x7ef, 0x77c, 0x77f, 0x77c, 0x66f, 0x7fd, 0x5ff, 0x7fd, 0x4ef,
    0xc3a, 0xf1b, 0xd3e, 0xf0f, 0xefb, 0xfdb, 0xfff, 0xfcf, 0xf7e, 0xf5f, 0xf7e, 0xe4f,
    0xfff, 0xddf, 0xfff, 0xccf, 0x883, 0xbb3, 0x99f, 0xbbf, 0xac3, 0xbf2, 0xbdf, 0xbfe,
    0xbc7, 0xbf7, 0xbdf, 0xaff, 0xbc7, 0x9f6, 0xbdf, 0x8fe, 0xca3, 0xfb1, 0xdbf, 0xfbd,
    0xee3, 0xff0, 0xfff, 0xffc, 0xfe7, 0xff5, 0xfff, 0xefd, 0xfe7, 0xdf4, 0xfff, 0xcfc,
    0xcbb, 0xfbb, 0xdbf, 0xfaf, 0xefb, 0xffa, 0xfff, 0xfee, 0xfff, 0xfff, 0xfff, 0xeef,
    0xfff, 0xdfe, 0xfff, 0xcee, 0xcbb, 0xf99, 0xdbf, 0xf8d, 0xefb, 0xfd8, 0xfff, 0xfcc,
    0xfff, 0xfdd, 0xfff, 0xecd, 0xfff, 0xddc, 0xfff, 0xccc, 0xccc, 0xfff, 0xddc, 0xfff,
    0xecd, 0xfff, 0xfdd, 0xfff, 0xfcc, 0xfff, 0xfd8, 0xefb, 0xf8d, 0xdbf, 0xf99, 0xcbb,
    0xcee, 0xfff, 0xdfe, 0xfff, 0xeef, 0xfff, 0xfff, 0xfff, 0xfee, 0xfff, 0xffa, 0xefb,
    0xfaf, 0xdbf, 0xfbb, 0xcbb, 0xcfc, 0xfff, 0xdf4, 0xfe7, 0xefd, 0xfff, 0xff5, 0xfe7,
    0xffc, 0xfff, 0xff0, 0xee3, 0xfbd, 0xdbf, 0xfb1, 0xca3, 0x8fe, 0xbdf, 0x9f6, 0xbc7,
    0xaff, 0xbdf, 0xbf7, 0xbc7, 0xbfe, 0xbdf, 0xbf2, 0xac3, 0xbbf, 0x99f, 0xbb3, 0x883,
    0xccf, 0xfff, 0xddf, 0xfff, 0xe4f, 0xf7e, 0xf5f, 0xf7e, 0xfcf, 0xfff, 0xfdb, 0xefb,
    0xf0f, 0xd3e, 0xf1b, 0xc3a, 0x4ef, 0x7fd, 0x5ff, 0x7fd, 0x66f, 0x77c, 0x77f, 0x77c,
    0x7ef, 0x7fd, 0x7fb, 0x6f9, 0x72f, 0x53c, 0x73b, 0x438, 0xcff, 0xfff, 0xdf7, 0xfe7,
    0xe7f, 0xf7e, 0xf77, 0xf66, 0xfff, 0xfff, 0xff3, 0xee3, 0xf3f, 0xd3e, 0xf33, 0xc22,
    0x0ff, 0x3dd, 0x1f7, 0x3c5, 0x27f, 0x35c, 0x377, 0x344, 0x3ff, 0x3dd, 0x3f3, 0x2c1,
    0x33f, 0x11c, 0x333, 0x000,
};

/* The cell's 18 edges (12 along the axes, 6 face diagonals), lower corner
 * first, and for each triangle its three cyclic edges a->b, b->c, c->a as
 * (edge, +1 if the cyclic direction is the edge's, -1 if reversed).
 * test_render checks these tables against CVR_TRI. */
static const uint8_t CVR_EDGE[18][2] = {
    { 0, 1 }, { 2, 3 }, { 4, 5 }, { 6, 7 },     /* along i */
    { 0, 2 }, { 1, 3 }, { 4, 6 }, { 5, 7 },     /* along j */
    { 0, 4 }, { 1, 5 }, { 2, 6 }, { 3, 7 },     /* along k */
    { 0, 6 }, { 1, 7 }, { 0, 5 }, { 2, 7 }, { 0, 3 }, { 4, 7 }, /* face diagonals */
};
static const uint8_t CVR_TRI_EDGE[12][3] = {
    { 4, 10, 12 }, { 12, 6, 8 }, { 5, 11, 13 }, { 13, 7, 9 }, { 0, 9, 14 }, { 14, 2, 8 },
    { 1, 11, 15 }, { 15, 3, 10 }, { 0, 5, 16 }, { 16, 1, 4 }, { 2, 7, 17 }, { 17, 3, 6 },
};
/* Half 0 (p00 p10 p11) runs its edges +,+,-; half 1 (p00 p11 p01) +,-,-. */
static const int8_t CVR_TRI_ESIGN[2][3] = { { 1, 1, -1 }, { 1, -1, -1 } };

/* Per triangle, as 18-bit edge sets: the three edges it uses, and those
 * whose edge function must be positive for an inside point when o2d = +1
 * (for o2d = -1 the other two or one must be).  Derived from CVR_TRI_EDGE
 * and CVR_TRI_ESIGN; test_render checks them. */
static const uint32_t CVR_TRI_EMASK[12] = { 0x01410, 0x01140, 0x02820, 0x02280, 0x04201, 0x04104, 0x08802, 0x08408, 0x10021, 0x10012, 0x20084, 0x20048 };
static const uint32_t CVR_TRI_EPOS[12] = { 0x00410, 0x01000, 0x00820, 0x02000, 0x00201, 0x04000, 0x00802, 0x08000, 0x00021, 0x10000, 0x00084, 0x20000 };

/* SIMD lane order of the corners: lane k holds corner 0 2 4 6 1 3 5 7.
 * CVR_LANE2CORNER maps a lane-order bit mask to corner order; the edge
 * tables give, per batch of 8 edges, the lanes of each edge's two ends. */
static const uint8_t CVR_LANE2CORNER[256] = {
    0x00, 0x01, 0x04, 0x05, 0x10, 0x11, 0x14, 0x15, 0x40, 0x41, 0x44, 0x45, 0x50, 0x51, 0x54, 0x55,
    0x02, 0x03, 0x06, 0x07, 0x12, 0x13, 0x16, 0x17, 0x42, 0x43, 0x46, 0x47, 0x52, 0x53, 0x56, 0x57,
    0x08, 0x09, 0x0c, 0x0d, 0x18, 0x19, 0x1c, 0x1d, 0x48, 0x49, 0x4c, 0x4d, 0x58, 0x59, 0x5c, 0x5d,
    0x0a, 0x0b, 0x0e, 0x0f, 0x1a, 0x1b, 0x1e, 0x1f, 0x4a, 0x4b, 0x4e, 0x4f, 0x5a, 0x5b, 0x5e, 0x5f,
    0x20, 0x21, 0x24, 0x25, 0x30, 0x31, 0x34, 0x35, 0x60, 0x61, 0x64, 0x65, 0x70, 0x71, 0x74, 0x75,
    0x22, 0x23, 0x26, 0x27, 0x32, 0x33, 0x36, 0x37, 0x62, 0x63, 0x66, 0x67, 0x72, 0x73, 0x76, 0x77,
    0x28, 0x29, 0x2c, 0x2d, 0x38, 0x39, 0x3c, 0x3d, 0x68, 0x69, 0x6c, 0x6d, 0x78, 0x79, 0x7c, 0x7d,
    0x2a, 0x2b, 0x2e, 0x2f, 0x3a, 0x3b, 0x3e, 0x3f, 0x6a, 0x6b, 0x6e, 0x6f, 0x7a, 0x7b, 0x7e, 0x7f,
    0x80, 0x81, 0x84, 0x85, 0x90, 0x91, 0x94, 0x95, 0xc0, 0xc1, 0xc4, 0xc5, 0xd0, 0xd1, 0xd4, 0xd5,
    0x82, 0x83, 0x86, 0x87, 0x92, 0x93, 0x96, 0x97, 0xc2, 0xc3, 0xc6, 0xc7, 0xd2, 0xd3, 0xd6, 0xd7,
    0x88, 0x89, 0x8c, 0x8d, 0x98, 0x99, 0x9c, 0x9d, 0xc8, 0xc9, 0xcc, 0xcd, 0xd8, 0xd9, 0xdc, 0xdd,
    0x8a, 0x8b, 0x8e, 0x8f, 0x9a, 0x9b, 0x9e, 0x9f, 0xca, 0xcb, 0xce, 0xcf, 0xda, 0xdb, 0xde, 0xdf,
    0xa0, 0xa1, 0xa4, 0xa5, 0xb0, 0xb1, 0xb4, 0xb5, 0xe0, 0xe1, 0xe4, 0xe5, 0xf0, 0xf1, 0xf4, 0xf5,
    0xa2, 0xa3, 0xa6, 0xa7, 0xb2, 0xb3, 0xb6, 0xb7, 0xe2, 0xe3, 0xe6, 0xe7, 0xf2, 0xf3, 0xf6, 0xf7,
    0xa8, 0xa9, 0xac, 0xad, 0xb8, 0xb9, 0xbc, 0xbd, 0xe8, 0xe9, 0xec, 0xed, 0xf8, 0xf9, 0xfc, 0xfd,
    0xaa, 0xab, 0xae, 0xaf, 0xba, 0xbb, 0xbe, 0xbf, 0xea, 0xeb, 0xee, 0xef, 0xfa, 0xfb, 0xfe, 0xff,
};
static const int32_t CVR_CORNER2LANE_V[8] __attribute__((aligned(32))) = { 0, 4, 1, 5, 2, 6, 3, 7 };
static const int32_t CVR_EDGE_LANE_A[3][8] __attribute__((aligned(32))) = { { 0, 1, 2, 3, 0, 4, 2, 6 }, { 0, 4, 1, 5, 0, 4, 0, 1 }, { 0, 2, 0, 0, 0, 0, 0, 0 } };
static const int32_t CVR_EDGE_LANE_B[3][8] __attribute__((aligned(32))) = { { 4, 5, 6, 7, 1, 5, 3, 7 }, { 2, 6, 3, 7, 3, 7, 6, 7 }, { 5, 7, 0, 0, 0, 0, 0, 0 } };

/* The same per-triangle edge patterns as 16-lane vectors (lanes 12..15
 * never match), for testing all 12 triangles at once; and the triangles
 * whose face winds outward in spec order (CVR_FACE_OUT = +1). */
static const uint32_t CVR_TRI_EMASK_V[16] __attribute__((aligned(32))) = { 0x1410, 0x1140, 0x2820, 0x2280, 0x4201, 0x4104, 0x8802, 0x8408, 0x10021, 0x10012, 0x20084, 0x20048, 0x7fffffff, 0x7fffffff, 0x7fffffff, 0x7fffffff };
static const uint32_t CVR_TRI_EPOS_V[16] __attribute__((aligned(32))) = { 0x410, 0x1000, 0x820, 0x2000, 0x201, 0x4000, 0x802, 0x8000, 0x21, 0x10000, 0x84, 0x20000, 0x7fffffff, 0x7fffffff, 0x7fffffff, 0x7fffffff };
static const uint32_t CVR_TRI_ENEG_V[16] __attribute__((aligned(32))) = { 0x1000, 0x140, 0x2000, 0x280, 0x4000, 0x104, 0x8000, 0x408, 0x10000, 0x12, 0x20000, 0x48, 0x7fffffff, 0x7fffffff, 0x7fffffff, 0x7fffffff };
#define CVR_TRI_OUTWARD 0xc3cu

/* Picks by blends (the 16-lane step): a lane's exit triangle t is known
 * as one bit of a 12-bit set, so whether t is in CVR_PICK_SET[j] is one
 * test a set, and a value of t - a corner of t, an edge of t - is a tree
 * of blends on those four masks.  A node blends its operands a (t not in
 * its set) and b (t in it); an operand below CVR_PICK_NODE is a leaf (a
 * corner 0..7 or an edge 0..17), else the result of node (operand -
 * CVR_PICK_NODE) before it; a tree's value is its last node's.  The four
 * sets serve all six trees: corner k of t (CVR_TRI[t][k]) in 3, 5, 5
 * blends and the edge opposite corner k (CVR_TRI_EDGE[t][(k + 1) % 3],
 * whose |E| is corner k's weight, cvr_tri_test3) in 9, 10, 10, where
 * picking one of n values takes at least n - 1 (4, 6, 5; 9, 11, 11).
 * test_render checks every tree against those tables for every t. */
#define CVR_PICK_NSETS 4
#define CVR_PICK_NODE  32
#define CVR_PICK_MAXN  10
typedef struct cvr_pick_node {
    uint8_t set, a, b;
} cvr_pick_node_t;
static const uint16_t CVR_PICK_SET[CVR_PICK_NSETS] = { 0x666, 0xd23, 0x31e, 0xccc };
#define N_ CVR_PICK_NODE +
static const uint8_t CVR_PICK_CORNER_N[3] = { 3, 5, 5 };
static const cvr_pick_node_t CVR_PICK_CORNER[3][CVR_PICK_MAXN] = {
    { { 2, 2, 1 }, { 1, N_ 0, 4 }, { 3, 0, N_ 1 } },
    { { 2, 2, 1 }, { 3, N_ 0, 7 }, { 2, 5, 6 }, { 1, 3, N_ 2 }, { 0, N_ 1, N_ 3 } },
    { { 1, 5, 3 }, { 2, 6, N_ 0 }, { 1, 2, 4 }, { 3, N_ 2, 7 }, { 0, N_ 1, N_ 3 } },
};
static const uint8_t CVR_PICK_WEIGHT_N[3] = { 9, 10, 10 };
static const cvr_pick_node_t CVR_PICK_WEIGHT[3][CVR_PICK_MAXN] = {
    { { 3, 10, 3 }, { 3, 9, 7 }, { 1, N_ 1, 5 }, { 2, N_ 0, N_ 2 }, { 3, 1, 11 }, { 3, 2, 7 }, { 2, N_ 5, 6 },
      { 1, N_ 4, N_ 6 }, { 0, N_ 3, N_ 7 } },
    { { 3, 14, 9 }, { 2, 10, N_ 0 }, { 3, 12, 6 }, { 2, N_ 2, 16 }, { 1, N_ 1, N_ 3 }, { 3, 4, 13 }, { 2, 15, N_ 5 },
      { 3, 8, 17 }, { 1, N_ 6, N_ 7 }, { 0, N_ 4, N_ 8 } },
    { { 3, 4, 17 }, { 1, 15, N_ 0 }, { 3, 0, 13 }, { 2, N_ 1, N_ 2 }, { 3, 16, 5 }, { 2, 1, N_ 4 }, { 3, 14, 2 },
      { 2, N_ 6, 12 }, { 1, N_ 5, N_ 7 }, { 0, N_ 3, N_ 8 } },
};
#undef N_

/* The value tree P of n nodes gives for triangle t (what the 16-lane
 * step's blends compute per lane; test_render checks the tables by it). */
static inline int cvr_pick_eval(const cvr_pick_node_t *P, int n, int t)
{
    int x[CVR_PICK_MAXN] = { 0 };
    for (int i = 0; i < n; i++) {
        const int o = (CVR_PICK_SET[P[i].set] >> t) & 1 ? P[i].b : P[i].a;
        x[i] = o < CVR_PICK_NODE ? o : x[o - CVR_PICK_NODE];
    }
    return x[n - 1];
}

/* Sign of the edge function of the canonical edge a->b at the perturbed
 * pixel centre, from pixel-relative coordinates (dx = X - px, ...).
 * (a-p) x (b-p), ties broken by p + (eps, eps^2): first (ay - by), then
 * (bx - ax).  Returns -1, +1, or 0 only for a degenerate edge (a == b). */
static inline int cvr_edge_sign(int64_t dxa, int64_t dya, int64_t dxb, int64_t dyb, int64_t *val)
{
    int64_t e = dxa * dyb - dya * dxb;
    *val = e;
    if (CVR_LIKELY(e != 0)) return e > 0 ? 1 : -1;
    int64_t t = dya - dyb;
    if (t != 0) return t > 0 ? 1 : -1;
    t = dxb - dxa;
    return (t > 0) - (t < 0);
}

/* Evaluate the canonical edge a->b at the pixel centre: the exact sign
 * (as cvr_edge_sign) and the edge function in float, fl(dxa*dyb - fl(dya*dxb))
 * with one fused rounding, which is what interpolation uses.  The float
 * value decides the sign when it is safely away from zero (the error of
 * the float evaluation is below 2^-21 (|dxa|+|dya|)(|dxb|+|dyb|)); only
 * near-ties go to the exact int64 path.  The SIMD traversal computes the
 * same float, bit for bit, so every phase agrees on every edge. */
static inline int cvr_edge_eval(int32_t dxa, int32_t dya, int32_t dxb, int32_t dyb, float *ef)
{
    const float fxa = (float)dxa, fya = (float)dya, fxb = (float)dxb, fyb = (float)dyb;
    const float p = fya * fxb;
    const float e = __builtin_fmaf(fxa, fyb, -p);
    *ef = e;
    const float bound = ((__builtin_fabsf(fxa) + __builtin_fabsf(fya)) *
                         (__builtin_fabsf(fxb) + __builtin_fabsf(fyb))) * 0x1p-20f;
    if (CVR_LIKELY(__builtin_fabsf(e) > bound)) return e > 0 ? 1 : -1;
    int64_t v;
    return cvr_edge_sign(dxa, dya, dxb, dyb, &v);
}

/* The result of testing one triangle (a, b, c) at a pixel: hit = 1 when the
 * perturbed pixel centre is inside; then o2d is the orientation (+1 / -1)
 * and l[] the unnormalised screen barycentric weights of a, b, c (>= 0). */
typedef struct cvr_tri_hit {
    int   hit, o2d;
    float l[3];
} cvr_tri_hit_t;

/* Test triangle (a, b, c) from its pixel-relative corner coordinates and
 * the corners' global vertex ids (only their order matters: each edge is
 * evaluated from its lower-id end, so both triangles sharing it, in this
 * cell or the neighbour, compute bitwise the same value). */
static inline int cvr_tri_test3(const int32_t dx[3], const int32_t dy[3], const int64_t id[3],
                                cvr_tri_hit_t *h)
{
    int s[3];
    float v[3];
    for (int e = 0; e < 3; e++) {
        int a = e, b = (e + 1) % 3;   /* edge a->b of the cycle, opposite corner (e+2)%3 */
        int flip = id[a] > id[b];
        if (flip) { int t = a; a = b; b = t; }
        s[e] = cvr_edge_eval(dx[a], dy[a], dx[b], dy[b], &v[e]);
        if (flip) s[e] = -s[e], v[e] = -v[e];
    }
    h->hit = (s[0] == s[1]) & (s[1] == s[2]) & (s[0] != 0);
    h->o2d = s[0];
    /* weight of a corner: |edge function of the opposite edge| (its sign
     * is o2d, unless the float is a hair off zero, where it hardly counts) */
    h->l[2] = __builtin_fabsf(v[0]);
    h->l[0] = __builtin_fabsf(v[1]);
    h->l[1] = __builtin_fabsf(v[2]);
    return h->hit;
}

/* Perspective-correct interpolation of depth and scalar from the screen
 * weights l[]: with w = 1/depth linear on screen, depth = sum l / sum l w
 * and s = sum l w s / sum l w; parallel projection is plain linear.  Every
 * phase calls this one function, so coincident triangles (grid seams) get
 * bitwise equal depths in the buckets and in the traversal. */
static inline float cvr_interp(int parallel, const float l[3], const cvr_pvert_t *a,
                               const cvr_pvert_t *b, const cvr_pvert_t *c, float *s_out)
{
    if (parallel) {
        const float inv = 1.0f / (l[0] + l[1] + l[2]);
        *s_out = (l[0] * a->s + l[1] * b->s + l[2] * c->s) * inv;
        return (l[0] * a->q + l[1] * b->q + l[2] * c->q) * inv;
    }
    const float w0 = l[0] * a->q, w1 = l[1] * b->q, w2 = l[2] * c->q;
    const float inv = 1.0f / (w0 + w1 + w2);
    *s_out = (w0 * a->s + w1 * b->s + w2 * c->s) * inv;
    return (l[0] + l[1] + l[2]) * inv;
}

#endif
