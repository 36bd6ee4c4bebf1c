/* traverse.c - casting one pixel's ray cell to cell (Hong & Kaufman §2.2).
 *
 * A ray enters the grid at the nearest unused bucket entry, then steps: in
 * the current cell it tests the pixel against the cell's other 11
 * triangles in 2D (exact edge functions, then perspective-correct
 * interpolation).  The exit is the nearest hit beyond the entry depth whose
 * orientation is opposite to the entry's (o2d * face winding): exact for
 * convex cells, and right for concave ones (a ray may re-enter the same
 * cell later).  Crossing the exit face gives the neighbour and its entry
 * triangle; a face with no live neighbour leaves the grid, and the ray goes
 * on at the next bucket entry at or beyond that depth (re-entry).  Steps
 * per entry are bounded; a ray that finds no exit is "lost" and resumes at
 * the next bucket entry.  Depths are float: differences of neighbouring
 * depths are exact (Sterbenz), so segment lengths telescope.  In a block of
 * a multi-block grid the walk also marks where each run ends (below).
 */
#include "traverse.h"

#include <math.h>
#include <stddef.h>
#include <string.h>

#include "bucket.h"
#include "clip.h"
#include "compose.h"
#include "powf16.h"
#include "preint.h"

#if defined(__AVX2__) && defined(__FMA__)
#include <immintrin.h>
#define CVR_SIMD 1
#else
#define CVR_SIMD 0
#endif
/* x86-64-v4 builds: the fast step does 16 edges and all 12 triangles per
 * instruction. */
#if CVR_SIMD && defined(__AVX512F__) && defined(__AVX512DQ__) && defined(__AVX512VL__) && defined(__BMI2__)
#define CVR_SIMD512 1
#else
#define CVR_SIMD512 0
#endif

typedef struct cell_exit {
    int   local;   /* exit triangle */
    int   o;       /* its orientation o2d * face winding */
    float z, s;
} cell_exit_t;

static inline float depth_tol(float z) { return 1e-6f * __builtin_fabsf(z); }

/* What one ray's steps read, hoisted out of rc (stores to the segment
 * buffer would otherwise force the compiler to reload them every step). */
typedef struct ray {
    const cvr_rctx_t  *rc;
    const cvr_pvert_t *pv;
    int64_t            sj, sk;
    int32_t            px, py;     /* pixel centre, fixed point */
    int                x, y;
    int                need_clip, scalar, parallel;
} ray_t;

/* The ray of pixel (x, y), its centre (px, py) in fixed point. */
static inline ray_t ray_at(const cvr_rctx_t *rc, int32_t px, int32_t py, int x, int y)
{
    return (ray_t){ rc, rc->pv, rc->sj, rc->sk, px, py, x, y, rc->need_clip, rc->scalar, rc->view.parallel };
}

/* Keep the best exit among several hits: the nearest at or beyond zlo (the
 * entry depth less a tolerance), else the latest before it. */
static inline void take_hit(int t, int o, float z, float s, float zlo, cell_exit_t *best, cell_exit_t *back)
{
    if (z >= zlo) {
        if (z < best->z) best->local = t, best->o = o, best->z = z, best->s = s;
    } else if (z > back->z) {
        back->local = t, back->o = o, back->z = z, back->s = s;
    }
}

/* Depth and scalar where the ray crosses triangle t of the cell at p0:
 * screen weights are the |edge functions| of the opposite edges. */
static inline float hit_interp(const ray_t *ry, const cvr_pvert_t *p0, int t, const float *ef, float *s)
{
    const uint8_t *te = CVR_TRI_EDGE[t];
    const int64_t *to = ry->rc->toff[t];
    const float l[3] = { __builtin_fabsf(ef[te[1]]), __builtin_fabsf(ef[te[2]]), __builtin_fabsf(ef[te[0]]) };
    return cvr_interp(ry->parallel, l, p0 + to[0], p0 + to[1], p0 + to[2], s);
}

/* The slow cases of one cell: triangles touching the near plane (clipped
 * test); they are removed from the fast test through *excl. */
static void clipped_hits(const ray_t *ry, cvr_clipcache_t *cc, int64_t base, int entry, int o_in, float zlo,
                         unsigned invalid, unsigned *excl, cell_exit_t *best, cell_exit_t *back, int trace)
{
    const cvr_rctx_t *rc = ry->rc;
    for (int t = 0; t < 12; t++) {
        const unsigned m = CVR_TRI_MASK[t];
        if (!(invalid & m)) continue;
        *excl |= 1u << t;
        if (t == entry || (invalid & m) == m) continue;   /* wholly behind */
        const uint8_t *tc = CVR_TRI[t];
        int64_t vid[3] = { base + rc->off[tc[0]], base + rc->off[tc[1]], base + rc->off[tc[2]] };
        double z, s;
        int o2d;
        if (!cvr_clip_tri_test(rc, cc, vid, ry->x, ry->y, &z, &s, &o2d)) continue;
        int o = o2d * CVR_FACE_OUT[t >> 1];
        if (trace) fprintf(rc->trace, "    tri %2d (clipped) hit z=%.9g s=%.7g o=%+d\n", t, z, s, o);
        if (o_in != 0 && o != -o_in) continue;
        take_hit(t, o, (float)z, (float)s, zlo, best, back);
    }
}

#if CVR_SIMD
/* The cell's corners relative to the pixel centre, lane order 0 2 4 6 1 3 5
 * 7 (two corners per load), and one float error bound for all its edge
 * functions: 2^-20 max(|dx|+|dy|)^2 bounds every edge's
 * 2^-21 (|dxa|+|dya|)(|dxb|+|dyb|). */
static inline __attribute__((always_inline)) void cell_corners(const cvr_pvert_t *p0, int64_t sj, int64_t sk,
                                                              __m256i pxv, __m256i pyv, __m256i *Xi, __m256i *Yi,
                                                              __m256 *S)
{
    const cvr_pvert_t *p2 = p0 + sj, *p4 = p0 + sk, *p6 = p4 + sj;
    const __m256i A = _mm256_loadu_si256((const __m256i *)p0), B = _mm256_loadu_si256((const __m256i *)p2);
    const __m256i C = _mm256_loadu_si256((const __m256i *)p4), D = _mm256_loadu_si256((const __m256i *)p6);
    const __m256i AB = _mm256_unpacklo_epi32(A, B), CD = _mm256_unpacklo_epi32(C, D);
    *Xi = _mm256_sub_epi32(_mm256_unpacklo_epi64(AB, CD), pxv);
    *Yi = _mm256_sub_epi32(_mm256_unpackhi_epi64(AB, CD), pyv);
    const __m256 absmask = _mm256_castsi256_ps(_mm256_set1_epi32(0x7fffffff));
    __m256 N = _mm256_add_ps(_mm256_and_ps(_mm256_cvtepi32_ps(*Xi), absmask),
                             _mm256_and_ps(_mm256_cvtepi32_ps(*Yi), absmask));
    N = _mm256_max_ps(N, _mm256_permute2f128_ps(N, N, 1));
    N = _mm256_max_ps(N, _mm256_permute_ps(N, 0x4e));
    N = _mm256_max_ps(N, _mm256_permute_ps(N, 0xb1));
    *S = _mm256_mul_ps(_mm256_mul_ps(N, N), _mm256_set1_ps(0x1p-20f));
}

/* All 18 float edge functions into ef; bit e of *epos: edge e positive; bit
 * e of the result: too close to zero for the float to be trusted. */
static inline __attribute__((always_inline)) uint32_t cell_edges(__m256 X, __m256 Y, __m256 S, float ef[24],
                                                                uint32_t *epos)
{
    const __m256 absmask = _mm256_castsi256_ps(_mm256_set1_epi32(0x7fffffff)), fz = _mm256_setzero_ps();
    uint32_t pos = 0, unc = 0;
#if CVR_SIMD512
    {   /* edges 0..15 in one batch, 16 and 17 in the 8-lane batch below */
        const __m512 X5 = _mm512_castps256_ps512(X), Y5 = _mm512_castps256_ps512(Y);
        const __m512i ia = _mm512_loadu_si512(CVR_EDGE_LANE_A[0]), ib = _mm512_loadu_si512(CVR_EDGE_LANE_B[0]);
        const __m512 E = _mm512_fmsub_ps(_mm512_permutexvar_ps(ia, X5), _mm512_permutexvar_ps(ib, Y5),
                                         _mm512_mul_ps(_mm512_permutexvar_ps(ia, Y5), _mm512_permutexvar_ps(ib, X5)));
        _mm512_storeu_ps(ef, E);
        pos = _mm512_cmp_ps_mask(E, _mm512_setzero_ps(), _CMP_GT_OQ);
        unc = _mm512_cmp_ps_mask(_mm512_abs_ps(E), _mm512_castps256_ps512(S), _CMP_LE_OQ);
    }
    for (int q = 2; q < 3; q++) {
#else
    for (int q = 0; q < 3; q++) {
#endif
        const __m256i ia = _mm256_load_si256((const __m256i *)CVR_EDGE_LANE_A[q]);
        const __m256i ib = _mm256_load_si256((const __m256i *)CVR_EDGE_LANE_B[q]);
        const __m256 E = _mm256_fmsub_ps(_mm256_permutevar8x32_ps(X, ia), _mm256_permutevar8x32_ps(Y, ib),
                                         _mm256_mul_ps(_mm256_permutevar8x32_ps(Y, ia), _mm256_permutevar8x32_ps(X, ib)));
        _mm256_storeu_ps(ef + 8 * q, E);
        pos |= (uint32_t)_mm256_movemask_ps(_mm256_cmp_ps(E, fz, _CMP_GT_OQ)) << (8 * q);
        unc |= (uint32_t)_mm256_movemask_ps(_mm256_cmp_ps(_mm256_and_ps(E, absmask), S, _CMP_LE_OQ)) << (8 * q);
    }
    *epos = pos;
    return unc & ((1u << 18) - 1);
}

/* All 12 triangles' sign patterns at once: bit t of *hpos (*hneg), the
 * pixel centre is inside triangle t, on its positive (negative) side. */
static inline __attribute__((always_inline)) void cell_tri_signs(uint32_t epos, unsigned *hpos, unsigned *hneg)
{
#if CVR_SIMD512
    const __m512i pat = _mm512_and_si512(_mm512_set1_epi32((int)epos), _mm512_loadu_si512(CVR_TRI_EMASK_V));
    *hpos = _mm512_cmpeq_epi32_mask(pat, _mm512_loadu_si512(CVR_TRI_EPOS_V));
    *hneg = _mm512_cmpeq_epi32_mask(pat, _mm512_loadu_si512(CVR_TRI_ENEG_V));
#else
    const __m256i bc = _mm256_set1_epi32((int)epos);
    unsigned p = 0, n = 0;
    for (int q = 0; q < 2; q++) {
        const __m256i pat = _mm256_and_si256(bc, _mm256_load_si256((const __m256i *)(CVR_TRI_EMASK_V + 8 * q)));
        p |= (unsigned)_mm256_movemask_ps(_mm256_castsi256_ps(_mm256_cmpeq_epi32(
                 pat, _mm256_load_si256((const __m256i *)(CVR_TRI_EPOS_V + 8 * q))))) << (8 * q);
        n |= (unsigned)_mm256_movemask_ps(_mm256_castsi256_ps(_mm256_cmpeq_epi32(
                 pat, _mm256_load_si256((const __m256i *)(CVR_TRI_ENEG_V + 8 * q))))) << (8 * q);
    }
    *hpos = p, *hneg = n;
#endif
}
#endif

/* Find the exit of cell `base` entered through triangle `entry` (-1: the ray
 * starts inside, at a near-plane cap) with orientation o_in (0: any) at
 * depth z_in.  Returns 1 and *ex, or 0 if the ray finds no way out.
 *
 * SIMD path: all 18 edge functions of the cell in 8- or 16-lane float
 * batches (exact int64 only where the float is within its error bound of
 * zero), then all 12 triangles' sign patterns at once; only the hits of
 * exit orientation (usually one) are interpolated.  The scalar path gets
 * the same hits from a bounding-box prefilter and per-edge evaluation. */
static __attribute__((noinline)) int cell_exit(const ray_t *ry, cvr_clipcache_t *cc, int64_t base, int entry,
                                              unsigned back_tri, int o_in, float z_in, cell_exit_t *ex, int trace)
{
    const cvr_rctx_t *rc = ry->rc;
    const int32_t px = ry->px, py = ry->py;
    const cvr_pvert_t *p0 = ry->pv + base;
    const float zlo = z_in - depth_tol(z_in);
    float ef[24];          /* float edge functions (see cvr_edge_eval) */
    uint32_t epos = 0;     /* bit e: edge e positive at the perturbed centre */
    uint32_t edeg = 0;     /* bit e: edge e has zero length on screen */
    unsigned excl = (entry >= 0 ? 1u << entry : 0u) | back_tri, hpos = 0, hneg = 0;
    cell_exit_t best = { -1, 0, INFINITY, 0 }, back = { -1, 0, -INFINITY, 0 };
    int slow = 0;   /* clipped hits were found: take the general selection */
    if (CVR_UNLIKELY(ry->need_clip)) {
        unsigned invalid = 0;
        for (int c = 0; c < 8; c++) invalid |= (unsigned)(p0[rc->off[c]].X == CVR_PV_INVALID) << c;
        if (invalid) {
            clipped_hits(ry, cc, base, entry, o_in, zlo, invalid, &excl, &best, &back, trace);
            slow = 1;
        }
    }
#if CVR_SIMD
    if (CVR_LIKELY(!ry->scalar)) {
        __m256i Xi, Yi;
        __m256 S;
        cell_corners(p0, ry->sj, ry->sk, _mm256_set1_epi32(px), _mm256_set1_epi32(py), &Xi, &Yi, &S);
        const uint32_t eunc = cell_edges(_mm256_cvtepi32_ps(Xi), _mm256_cvtepi32_ps(Yi), S, ef, &epos);
        if (CVR_UNLIKELY(eunc)) {
            int32_t dx[8], dy[8];
            const __m256i c2l = _mm256_load_si256((const __m256i *)CVR_CORNER2LANE_V);
            _mm256_storeu_si256((__m256i *)dx, _mm256_permutevar8x32_epi32(Xi, c2l));
            _mm256_storeu_si256((__m256i *)dy, _mm256_permutevar8x32_epi32(Yi, c2l));
            for (uint32_t n = eunc; n; n &= n - 1) {
                const int e = __builtin_ctz(n), a = CVR_EDGE[e][0], b = CVR_EDGE[e][1];
                int64_t val;
                const int sgn = cvr_edge_sign(dx[a], dy[a], dx[b], dy[b], &val);
                epos = (epos & ~(1u << e)) | (uint32_t)(sgn > 0) << e;
                edeg |= (uint32_t)(sgn == 0) << e;
            }
        }
        cell_tri_signs(epos, &hpos, &hneg);
    } else
#endif
    {
        int32_t dx[8], dy[8];
        unsigned mx = 0, my = 0;
        for (int c = 0; c < 8; c++) {
            /* |X| < 2^30 and |px| < 2^27: exact; corners behind the near plane
             * (X = CVR_PV_INVALID) wrap harmlessly, their triangles are excluded */
            dx[c] = (int32_t)((uint32_t)p0[rc->off[c]].X - (uint32_t)px);
            dy[c] = (int32_t)((uint32_t)p0[rc->off[c]].Y - (uint32_t)py);
            mx |= (unsigned)(dx[c] > 0) << c;
            my |= (unsigned)(dy[c] > 0) << c;
        }
        /* Bounding-box prefilter: only triangles mixed in x and y can hold it. */
        unsigned cand = CVR_TRI_MIXED[mx] & CVR_TRI_MIXED[my] & ~excl;
        uint32_t need = 0;
        for (unsigned c = cand; c; c &= c - 1) need |= CVR_TRI_EMASK[__builtin_ctz(c)];
        for (uint32_t n = need; n; n &= n - 1) {
            const int e = __builtin_ctz(n), a = CVR_EDGE[e][0], b = CVR_EDGE[e][1];
            const int sgn = cvr_edge_eval(dx[a], dy[a], dx[b], dy[b], &ef[e]);
            epos |= (uint32_t)(sgn > 0) << e;
            edeg |= (uint32_t)(sgn == 0) << e;
        }
        for (; cand; cand &= cand - 1) {
            const int t = __builtin_ctz(cand);
            const uint32_t pat = epos & CVR_TRI_EMASK[t];
            hpos |= (unsigned)(pat == CVR_TRI_EPOS[t]) << t;
            hneg |= (unsigned)(pat == (CVR_TRI_EMASK[t] ^ CVR_TRI_EPOS[t])) << t;
        }
    }
    hpos &= ~excl, hneg &= ~excl;
    if (CVR_UNLIKELY(edeg))   /* a zero-length edge: its triangles have zero area */
        for (int t = 0; t < 12; t++)
            if (edeg & CVR_TRI_EMASK[t]) hpos &= ~(1u << t), hneg &= ~(1u << t);
    /* Exit orientation: o2d * winding == -o_in. */
    unsigned hits = o_in > 0 ? (hneg & CVR_TRI_OUTWARD) | (hpos & ~CVR_TRI_OUTWARD)
                  : o_in < 0 ? (hpos & CVR_TRI_OUTWARD) | (hneg & ~CVR_TRI_OUTWARD)
                             : hpos | hneg;
    if (CVR_UNLIKELY(trace))
        for (unsigned h = (hpos | hneg) & ~hits; h; h &= h - 1)
            fprintf(rc->trace, "    tri %2d hit on the entry side\n", __builtin_ctz(h));
    if (CVR_LIKELY(!slow && hits && !(hits & (hits - 1)))) {
        /* the common case: one way out */
        const int t = __builtin_ctz(hits);
        float s, z = hit_interp(ry, p0, t, ef, &s);
        if (CVR_UNLIKELY(trace)) fprintf(rc->trace, "    tri %2d hit z=%.9g s=%.7g\n", t, z, s);
        ex->local = t;
        ex->o = ((hpos >> t) & 1 ? 1 : -1) * CVR_FACE_OUT[t >> 1];
        ex->z = z >= zlo ? z : z_in;   /* a hair behind: a zero-length segment */
        ex->s = s;
        return 1;
    }
    for (; hits; hits &= hits - 1) {
        const int t = __builtin_ctz(hits);
        const int o = ((hpos >> t) & 1 ? 1 : -1) * CVR_FACE_OUT[t >> 1];
        float s, z = hit_interp(ry, p0, t, ef, &s);
        if (CVR_UNLIKELY(trace)) fprintf(rc->trace, "    tri %2d hit z=%.9g s=%.7g o=%+d\n", t, z, s, o);
        take_hit(t, o, z, s, zlo, &best, &back);
    }
    if (best.local < 0) {
        if (back.local < 0) return 0;
        /* Only exits a hair behind the entry (a ray grazing the cell's
         * silhouette): take the latest, as a zero-length segment. */
        best = back;
        best.z = z_in;
    }
    *ex = best;
    return 1;
}

#if CVR_SIMD
/* The common cell step, kept small enough to stay in registers: the SIMD
 * test with no near-plane clipping, no uncertain edge and exactly one hit
 * of exit orientation.  Returns the exit triangle (and its depth and
 * scalar), or -1 to let cell_exit decide the cell in full. */
static inline __attribute__((always_inline)) int fast_exit(const cvr_pvert_t *p0, int64_t sj, int64_t sk,
                                                          const __m256i pxy_x, const __m256i pxy_y,
                                                          int entry, unsigned back_tri, int o_in, float z_in,
                                                          const int64_t (*toff)[3], int parallel,
                                                          float *z_out, float *s_out)
{
    __m256i Xi, Yi;
    __m256 S;
    cell_corners(p0, sj, sk, pxy_x, pxy_y, &Xi, &Yi, &S);
    float ef[24];
    uint32_t epos;
    if (CVR_UNLIKELY(cell_edges(_mm256_cvtepi32_ps(Xi), _mm256_cvtepi32_ps(Yi), S, ef, &epos))) return -1;
    unsigned hpos, hneg;
    cell_tri_signs(epos, &hpos, &hneg);
    /* exit orientation o2d * winding == -o_in (o_in is +1 or -1 here) */
    unsigned hits = o_in > 0 ? (hneg & CVR_TRI_OUTWARD) | (hpos & ~CVR_TRI_OUTWARD)
                             : (hpos & CVR_TRI_OUTWARD) | (hneg & ~CVR_TRI_OUTWARD);
    hits &= ~((1u << entry) | back_tri);
    if (CVR_UNLIKELY(hits == 0 || (hits & (hits - 1)))) return -1;
    const int t = __builtin_ctz(hits);
    const uint8_t *te = CVR_TRI_EDGE[t];
    const int64_t *to = toff[t];
    const float l[3] = { __builtin_fabsf(ef[te[1]]), __builtin_fabsf(ef[te[2]]), __builtin_fabsf(ef[te[0]]) };
    const float z = cvr_interp(parallel, l, p0 + to[0], p0 + to[1], p0 + to[2], s_out);
    const float zlo = z_in - depth_tol(z_in);
    *z_out = z >= zlo ? z : z_in;   /* a hair behind: a zero-length segment */
    return t;
}
#endif

/* Packed cell positions (CVR_MAX_DIM = 2^20 fits 21 bits). */
#define POS_MASK 0x1fffffull
#define POS_I(p) ((int)((p) & POS_MASK))
#define POS_J(p) ((int)(((p) >> 21) & POS_MASK))
#define POS_K(p) ((int)(((p) >> 42) & POS_MASK))

/* Optical depth of a segment summed over its sub-steps, as the compositor
 * samples it with sample_distance. */
static float substep_tau(const cvr_preint_t *pi, float sdist, float s0, float s1, float len)
{
    int n = (int)ceilf(len / sdist);
    if (n < 1) n = 1;
    float dl = len / n, tau = 0;
    for (int m = 0; m < n; m++) {
        const float s = s0 + (s1 - s0) * ((m + 0.5f) / n);
        float v[4];
        _mm_storeu_ps(v, cvr_pi_at(&pi->piece[cvr_pi_find(pi, s)], s));
        tau += v[3] * dl;
    }
    return tau;
}

/* A segment buffer: segments in ray order per pixel, composited when full
 * and at the end of the tile. */
typedef struct segbuf {
    cvr_seg_t *seg, *seg0, *end;
} segbuf_t;

/* One ray's walk: its pixel, its bucket entries, where it is. */
typedef struct walk {
    ray_t               ry;
    float               kray;
    int                 pix, traced, trace, fast, used, cur, ne, steps, entry, o_in;
    float               g_in[3];    /* shading: the field's gradient where s_in is */
    const cvr_bentry_t *e;
    int64_t             base, prev_base, prev2_base;
    uint64_t            pos;
    int                 prev_exit, prev2_exit;
    float               z_in, z0, s_in, tau, zcur;
    int                 runs, run_segs;           /* multi-block: runs on; segments of the open run */
    float               run_z0, run_tau;          /* the open run's start depth and optical depth */
    struct segbuf      *sb;   /* where its segments go; NULL: composited here, into acc (16-lane walk) */
    float               acc[4];   /* premultiplied r, g, b and transmittance, when sb is NULL */
#if CVR_SIMD
    __m256i             pxv, pyv;
#endif
} walk_t;

typedef struct tile_ctx {
    const cvr_rctx_t *rc;
    cvr_wscratch_t   *ws;
    cvr_wstats_t     *st;
    int64_t           fstride[6];
    uint64_t          fdelta[6], flim[6];
    uint64_t          cells, lost, reentries;
    const float      *qt;   /* cvr_preint_qtable() */
} tile_ctx_t;

static const uint8_t FSHIFT[6] = { 0, 0, 21, 21, 42, 42 };

static void tile_ctx_init(tile_ctx_t *tc, const cvr_rctx_t *rc, cvr_wscratch_t *ws, cvr_wstats_t *st)
{
    *tc = (tile_ctx_t){ rc, ws, st, { -1, 1, -rc->sj, rc->sj, -rc->sk, rc->sk },
                        { (uint64_t)-1, 1, (uint64_t)-1 << 21, 1ull << 21, (uint64_t)-1 << 42, 1ull << 42 },
                        { (uint64_t)rc->ni - 2, (uint64_t)rc->ni - 2, (uint64_t)rc->nj - 2, (uint64_t)rc->nj - 2,
                          (uint64_t)rc->nk - 2, (uint64_t)rc->nk - 2 }, 0, 0, 0, cvr_preint_qtable() };
}

/* Composite buffered segments; their time counts as compositing. */
static void compose_timed(tile_ctx_t *tc, const cvr_seg_t *segs, size_t n)
{
    double t = cvr_now_ms();
    cvr_compose_segs(tc->rc, tc->ws, segs, n);
    tc->st->t_comp += cvr_now_ms() - t;
}

/* Composite a segment buffer and empty it. */
static void sb_flush(tile_ctx_t *tc, segbuf_t *sb)
{
    if (sb->seg > sb->seg0) compose_timed(tc, sb->seg0, (size_t)(sb->seg - sb->seg0));
    sb->seg = sb->seg0;
}

/* ---- the segment hook -------------------------------------------------------
 * Where a ray's segment - front scalar s0, back scalar s1, world length len,
 * tile pixel pix, lighting lit, spec (compose.h) - goes into the segment
 * buffer, and its optical depth into the ray's tau (for early termination).  seg_record is its one scalar form,
 * used by every walk; lanes_segments (AVX-512, below) does the same
 * arithmetic for 16 lanes at once.  Returns the segment's optical depth. */
static inline __attribute__((always_inline)) float seg_record(tile_ctx_t *tc, segbuf_t *sb, float *acc, float *tau,
                                                              uint32_t pix, float s0, float s1, float len, float lit,
                                                              float spec)
{
    const cvr_rctx_t *rc = tc->rc;
    const cvr_preint_t *pi = &rc->tf->pi;
    if (!sb) {
        /* a ray of the 16-lane walk: its segments are composited here, as
         * cvr_compose_segs would (no sub-steps on that walk) */
        __m128 C;
        const float T = cvr_pi_segment(pi, tc->qt, s0, s1, len, &C);
        if (rc->shade) C = _mm_add_ps(_mm_mul_ps(C, _mm_set1_ps(lit)), _mm_set1_ps(spec * (1.0f - T)));
        if (acc[3] > 1.0f - rc->et) {
            float c[4];
            _mm_storeu_ps(c, C);
            acc[0] = acc[0] + acc[3] * c[0], acc[1] = acc[1] + acc[3] * c[1], acc[2] = acc[2] + acc[3] * c[2];
            acc[3] = acc[3] * T;
        }
        const float x = cvr_pi_tau(pi, s0, s1, len);
        *tau += x;
        return x;
    }
    if (CVR_UNLIKELY(sb->seg == sb->end)) sb_flush(tc, sb);   /* buffer full */
    cvr_seg_t *sg = sb->seg++;
    *sg = (cvr_seg_t){ s0, s1, len, pix, lit, spec };
    /* the exact integral's optical depth, or the sub-steps' */
    const float x = CVR_LIKELY(rc->sdist <= 0) ? cvr_pi_tau(pi, s0, s1, len) : substep_tau(pi, rc->sdist, s0, s1, len);
    *tau += x;
    return x;
}

/* ---- runs (multi-block grids) ------------------------------------------
 * A run ends where the ray leaves the block (boundary face, hole, lost) or
 * stops (early termination on the block's own optical depth: what the
 * merged pixel has in front can only be more), and before a segment that
 * would raise the run's optical depth above rc->run_split (the merge can
 * stop a pixel between runs only, so runs are kept thin enough that
 * stopping at a run's end rather than inside it changes the pixel by less
 * than RENDERING.md's bound).  In the scalar walk the end travels in the
 * segment buffer (cvr_seg_run_end) and the compositor makes the record; in
 * the 16-lane walk the lane's accumulator is the open run's and becomes
 * the record at once (cvr_run_close_acc; lanes_split) - the same records,
 * which the tile's sort puts in the same order. */
static void run_close(tile_ctx_t *tc, walk_t *w, float z1)
{
    if (!w->run_segs) return;   /* nothing composited: no run */
    if (!w->sb) {   /* a ray of the 16-lane walk: its accumulator is the run's */
        cvr_run_close_acc(tc->rc, tc->ws, (uint32_t)w->pix, w->run_z0, z1, w->acc);
    } else {
        if (CVR_UNLIKELY(w->sb->seg == w->sb->end)) sb_flush(tc, w->sb);
        cvr_seg_run_end(w->sb->seg++, (uint32_t)w->pix, w->run_z0, z1);
    }
    w->run_segs = 0;
}

/* The segment just recorded (optical depth dt, starting at depth z)
 * joins the open run, or ends it and opens the next one.  An opaque
 * surface is a segment of infinite optical depth: a run of its own, so the
 * merge stops in front of it exactly where a single block's ray would.
 * A ray of the 16-lane walk (no segment buffer) comes here before the
 * segment is composited into its accumulator, which then is the open
 * run's. */
static __attribute__((noinline)) void run_segment(tile_ctx_t *tc, walk_t *w, float dt, float z)
{
    if (w->run_segs && w->run_tau + dt > tc->rc->run_split) {
        if (!w->sb) {
            cvr_run_close_acc(tc->rc, tc->ws, (uint32_t)w->pix, w->run_z0, z, w->acc);
            w->run_z0 = z, w->run_tau = 0;
            goto join;
        }
        cvr_seg_t *sg = w->sb->seg - 1;
        const cvr_seg_t keep = *sg;   /* the run end takes its slot; it moves one on */
        cvr_seg_run_end(sg, (uint32_t)w->pix, w->run_z0, z);
        if (CVR_UNLIKELY(w->sb->seg == w->sb->end)) sb_flush(tc, w->sb);
        *w->sb->seg++ = keep;
        w->run_z0 = z, w->run_tau = 0;
    }
join:
    w->run_tau += dt;
    w->run_segs++;
}

/* ---- shading and surfaces ------------------------------------------------------ */

/* The field's gradient where the ray crosses triangle t of cell base: the
 * vertex gradients with the crossing's perspective-correct barycentric
 * weights (as the scalar); the triangle's mean if it touches the near plane. */
static void crossing_grad(const cvr_rctx_t *rc, const ray_t *ry, int64_t base, int t, float g[3])
{
    const int64_t v[3] = { base + rc->toff[t][0], base + rc->toff[t][1], base + rc->toff[t][2] };
    const cvr_pvert_t *p[3] = { ry->pv + v[0], ry->pv + v[1], ry->pv + v[2] };
    double w[3] = { 1, 1, 1 };
    if (p[0]->X != CVR_PV_INVALID && p[1]->X != CVR_PV_INVALID && p[2]->X != CVR_PV_INVALID) {
        for (int k = 0; k < 3; k++) {   /* weight of corner k: the edge function of the opposite edge */
            const cvr_pvert_t *a = p[(k + 1) % 3], *b = p[(k + 2) % 3];
            const double ax = (double)a->X - ry->px, ay = (double)a->Y - ry->py;
            const double bx = (double)b->X - ry->px, by = (double)b->Y - ry->py;
            w[k] = fabs(ax * by - ay * bx) * (ry->parallel ? 1.0 : (double)p[k]->q);
        }
    }
    double sw = w[0] + w[1] + w[2];
    if (!(sw > 0)) w[0] = w[1] = w[2] = 1, sw = 3;
    for (int c = 0; c < 3; c++)
        g[c] = (float)((w[0] * rc->grad[3 * v[0] + c] + w[1] * rc->grad[3 * v[1] + c] + w[2] * rc->grad[3 * v[2] + c]) / sw);
}

/* The cell's mean gradient (a ray starting inside it, at a cap). */
static void cell_grad(const cvr_rctx_t *rc, int64_t base, float g[3])
{
    for (int c = 0; c < 3; c++) {
        float sum = 0;
        for (int k = 0; k < 8; k++) sum += rc->grad[3 * (base + rc->off[k]) + c];
        g[c] = sum * 0.125f;
    }
}

/* Headlight factors for normal n (any length; zero: facing the light). */
static void light_factors(const cvr_rctx_t *rc, const float n[3], float *lit, float *spec)
{
    const float n2 = n[0] * n[0] + n[1] * n[1] + n[2] * n[2];
    float nl = 1.0f;
    if (n2 > 1e-30f) nl = fabsf(n[0] * rc->light[0] + n[1] * rc->light[1] + n[2] * rc->light[2]) / sqrtf(n2);
    if (nl > 1.0f) nl = 1.0f;
    *lit = rc->ka + rc->kd * nl;
    *spec = rc->ks * powf(nl, rc->kp);
}

/* The surface on face f of cell pos (i, j, k packed), or NULL: f must be a
 * block boundary face there whose cell no other block face holds, the
 * surface this block's, and the cell inside the surface's ranges. */
static const cvr_surface_t *surface_at(const cvr_rctx_t *rc, uint64_t pos, int f)
{
    const int ijk[3] = { POS_I(pos), POS_J(pos), POS_K(pos) }, n[3] = { rc->ni - 1, rc->nj - 1, rc->nk - 1 };
    const int a = f >> 1;
    if (ijk[a] != ((f & 1) ? n[a] - 1 : 0)) return NULL;   /* not on the boundary */
    const int b = a == 0 ? 1 : 0, c = a == 2 ? 1 : 2;
    if (cvr_shared_at(&rc->shared, f, ijk[b], ijk[c])) return NULL;   /* inside the volume */
    for (int q = 0; q < rc->nsurf; q++) {
        const cvr_surface_t *sf = &rc->surf[q];
        if (sf->face == f && (sf->block < 0 || (uint32_t)sf->block == rc->block) && ijk[b] >= sf->lo[0] && ijk[b] <= sf->hi[0] && ijk[c] >= sf->lo[1] && ijk[c] <= sf->hi[1])
            return sf;
    }
    return NULL;
}

/* End the ray at a surface crossed through triangle t of cell base at
 * depth z: its colour lit by the triangle's normal (in a block of several,
 * a run of its own). */
static void emit_surface(tile_ctx_t *tc, walk_t *w, const cvr_surface_t *sf, int64_t base, int t, float z)
{
    const cvr_rctx_t *rc = tc->rc;
    const float *P[3];
    for (int k = 0; k < 3; k++) P[k] = rc->g->xyz + 3 * (base + rc->toff[t][k]);
    const float e1[3] = { P[1][0] - P[0][0], P[1][1] - P[0][1], P[1][2] - P[0][2] };
    const float e2[3] = { P[2][0] - P[0][0], P[2][1] - P[0][1], P[2][2] - P[0][2] };
    const float n[3] = { e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2], e1[0] * e2[1] - e1[1] * e2[0] };
    float lit, spec;
    light_factors(rc, n, &lit, &spec);
    float c[3];
    for (int k = 0; k < 3; k++) c[k] = fminf(1.0f, sf->color[k] * lit + spec);
    if (w->trace) fprintf(rc->trace, "  surface (face %d): rgb %.4f %.4f %.4f\n", sf->face, c[0], c[1], c[2]);
    if (!w->sb) {
        /* a ray of the 16-lane walk: composited here as cvr_compose_segs
         * would (C += T c, T = 0, unless terminated), and the pixel written
         * at once (the ray ends; it may end inside walk_begin, whose caller
         * then moves on to the next pixel) */
        float *acc = w->acc;
        /* in a block of several: the surface joins the run as the
         * segment buffer's path has it (run_segment, then the run ends) */
        if (CVR_UNLIKELY(w->runs)) run_segment(tc, w, INFINITY, z);
        if (acc[3] > 1.0f - rc->et) {
            acc[0] = acc[0] + acc[3] * c[0], acc[1] = acc[1] + acc[3] * c[1], acc[2] = acc[2] + acc[3] * c[2];
            acc[3] = acc[3] * 0.0f;
        }
        if (CVR_UNLIKELY(w->runs)) run_close(tc, w, z);
        memcpy(&tc->ws->acc[4 * w->pix], acc, sizeof w->acc);
        return;
    }
    if (CVR_UNLIKELY(w->sb->seg == w->sb->end)) sb_flush(tc, w->sb);
    *w->sb->seg++ = (cvr_seg_t){ c[0], c[1], -1.0f, (uint32_t)w->pix, c[2], 0.0f };
    if (CVR_UNLIKELY(w->runs)) {
        run_segment(tc, w, INFINITY, z);
        run_close(tc, w, z);
    }
}

/* Start at the next bucket entry at or beyond where the ray left the grid.
 * Returns 0 when the ray has no entry left. */
static int walk_enter(tile_ctx_t *tc, walk_t *w)
{
    const cvr_rctx_t *rc = tc->rc;
    for (; w->cur < w->ne; w->cur++) {
        const cvr_bentry_t *en = &w->e[w->cur];
        if (en->z < w->zcur - depth_tol(w->zcur)) {
            if (w->trace) fprintf(rc->trace, "  skip entry z=%.9g (behind %.9g)\n", en->z, w->zcur);
            continue;
        }
        w->cur++;
        tc->reentries += w->used++ > 0;
        w->base = en->base;
        /* the cell's (i, j, k), packed 21 bits each: a face crossing is one add */
        w->pos = (uint64_t)(w->base % rc->ni) | (uint64_t)((w->base / rc->ni) % rc->nj) << 21 |
                 (uint64_t)(w->base / rc->sk) << 42;
        w->entry = en->local == CVR_ENTRY_CAP ? -1 : en->local;
        w->o_in = en->o_in;
        w->z_in = en->z;
        w->z0 = w->entry < 0 ? 0.0f : w->z_in;   /* a cap start integrates from the eye */
        w->run_z0 = w->z0, w->run_tau = 0, w->run_segs = 0;
        w->s_in = en->s;
        w->steps = 0;
        if (CVR_UNLIKELY(rc->nsurf) && w->entry >= 0) {   /* entering through an opaque surface */
            const cvr_surface_t *sf = surface_at(rc, w->pos, w->entry >> 1);
            if (sf) {
                emit_surface(tc, w, sf, w->base, w->entry, w->z_in);
                w->cur = w->ne;
                return 0;
            }
        }
        if (CVR_UNLIKELY(rc->shade)) {
            if (w->entry >= 0) crossing_grad(rc, &w->ry, w->base, w->entry, w->g_in);
            else cell_grad(rc, w->base, w->g_in);
        }
        w->prev_base = w->prev2_base = -1;
        if (w->trace)
            fprintf(rc->trace, "  enter cell (%d,%d,%d) via %s%d z=%.9g s=%.7g o_in=%+d\n", POS_I(w->pos),
                    POS_J(w->pos), POS_K(w->pos), w->entry < 0 ? "cap" : "tri ", w->entry < 0 ? 0 : w->entry,
                    w->z_in, w->s_in, w->o_in);
        return 1;
    }
    return 0;
}

/* Set up the ray of pixel (x, y), tile index pix.  Returns 0 if it misses. */
static int walk_begin(tile_ctx_t *tc, walk_t *w, int x, int y, int pix, segbuf_t *sb)
{
    const cvr_rctx_t *rc = tc->rc;
    const uint32_t a = tc->ws->pix_start[pix], b = tc->ws->pix_start[pix + 1];
    if (a == b) return 0;
    w->ry = ray_at(rc, x << rc->view.sub_bits, y << rc->view.sub_bits, x, y);
    w->kray = (float)cvr_view_ray_scale(&rc->view, x, y);
    w->pix = pix;
    w->traced = CVR_UNLIKELY(x == rc->trace_x && y == rc->trace_y);
    w->trace = w->traced && rc->trace != NULL;
    w->fast = CVR_SIMD && !rc->scalar && !rc->need_clip && !w->traced;
    w->e = tc->ws->sorted + a, w->ne = (int)(b - a), w->cur = 0, w->used = 0;
    w->tau = 0, w->zcur = -INFINITY;
    w->runs = rc->runs;
    w->sb = sb;
    w->acc[0] = w->acc[1] = w->acc[2] = 0.0f, w->acc[3] = 1.0f;
#if CVR_SIMD
    w->pxv = _mm256_set1_epi32(w->ry.px), w->pyv = _mm256_set1_epi32(w->ry.py);
#endif
    tc->st->rays_hit++;
    if (w->trace)
        fprintf(rc->trace, "pixel %d,%d: %d bucket entries, length per depth %.9g\n", x, y, w->ne, w->kray);
    return walk_enter(tc, w);
}

/* After the exit ex of the current cell: the segment, the optical depth,
 * the crossing.  Returns 1 while the ray goes on, 0 when it is finished.
 * runs is a constant at every call (the walk is compiled twice, so the
 * single-block walk carries no trace of runs). */
static inline __attribute__((always_inline)) int walk_advance(tile_ctx_t *tc, walk_t *w, const cell_exit_t *ex,
                                                             const int runs)
{
    const cvr_rctx_t *rc = tc->rc;
    tc->cells++;
    const float len = (ex->z - w->z0) * w->kray;
    if (CVR_UNLIKELY(w->traced)) {
        if (w->trace)
            fprintf(rc->trace, "  cell (%d,%d,%d) exit tri %d z=%.9g s=%.7g len=%.7g\n", POS_I(w->pos), POS_J(w->pos),
                    POS_K(w->pos), ex->local, ex->z, ex->s, len);
        if (rc->o->on_segment) rc->o->on_segment(rc->o->on_segment_arg, w->z0, ex->z, w->s_in, ex->s);
    }
    float g_out[3], lit = 1.0f, spec = 0.0f;
    if (CVR_UNLIKELY(rc->shade)) {   /* the segment's normal: the mean of its ends' gradients */
        crossing_grad(rc, &w->ry, w->base, ex->local, g_out);
        const float n[3] = { w->g_in[0] + g_out[0], w->g_in[1] + g_out[1], w->g_in[2] + g_out[2] };
        light_factors(rc, n, &lit, &spec);
        w->g_in[0] = g_out[0], w->g_in[1] = g_out[1], w->g_in[2] = g_out[2];
    }
    if (len > 0) {
        /* a ray of the 16-lane walk: the run splits before the segment is composited into it */
        if (runs && !w->sb) run_segment(tc, w, cvr_pi_tau(&rc->tf->pi, w->s_in, ex->s, len), w->z0);
        const float dt = seg_record(tc, w->sb, w->acc, &w->tau, (uint32_t)w->pix, w->s_in, ex->s, len, lit, spec);
        if (runs && w->sb) run_segment(tc, w, dt, w->z0);
        if (w->tau >= rc->tau_max) {
            if (w->trace) fprintf(rc->trace, "  early termination (optical depth %.6g)\n", w->tau);
            if (runs) run_close(tc, w, ex->z);
            return 0;
        }
    }
    /* Cross the exit face to the neighbour, unless that leaves the grid or
     * enters a hole. */
    const int f = ex->local >> 1;
    const int64_t nb = w->base + tc->fstride[f];
    const uint64_t npos = w->pos + tc->fdelta[f];   /* below 0 borrows: the field reads as 2^21-1 */
    const int boundary = ((npos >> FSHIFT[f]) & POS_MASK) > tc->flim[f];
    if (boundary || (CVR_UNLIKELY(rc->blank != NULL) && !cvr_cell_live(rc, nb))) {
        if (CVR_UNLIKELY(rc->nsurf) && boundary) {   /* an opaque surface ends the ray */
            const cvr_surface_t *sf = surface_at(rc, w->pos, f);
            if (sf) {
                emit_surface(tc, w, sf, w->base, ex->local, ex->z);
                return 0;
            }
        }
        w->zcur = ex->z;
        if (w->trace) fprintf(rc->trace, "  leave the grid at z=%.9g\n", w->zcur);
        if (runs) run_close(tc, w, ex->z);
        return walk_enter(tc, w);
    }
    w->pos = npos;
    /* The last two cells and the triangles the ray left them by: a line
     * crosses a triangle once, so back in the cell of two steps ago its old
     * exit is no way out.  Why: where a non-planar face folds, the float
     * depths of the ray's two crossings of it can come out in the wrong
     * order, and the ray would otherwise bounce between the two cells. */
    w->prev2_base = w->prev_base, w->prev2_exit = w->prev_exit;
    w->prev_base = w->base, w->prev_exit = ex->local;
    w->base = nb;
    w->entry = ((f ^ 1) << 1) | (ex->local & 1);
    w->z_in = ex->z, w->z0 = ex->z, w->s_in = ex->s;
    return 1;
}

/* The exit of the walk's current cell by the general test; 0 and the ray is
 * finished or moved to its next entry when it is lost. */
static int walk_slow_exit(tile_ctx_t *tc, walk_t *w, cell_exit_t *ex)
{
    const unsigned back_tri = w->base == w->prev2_base ? 1u << w->prev2_exit : 0u;
    if (CVR_UNLIKELY(w->steps > tc->rc->max_steps) ||
        CVR_UNLIKELY(!cell_exit(&w->ry, tc->ws->clip, w->base, w->entry, back_tri, w->o_in, w->z_in, ex, w->trace))) {
        tc->lost++;
        tc->st->lost_x = w->ry.x, tc->st->lost_y = w->ry.y;
        if (w->trace)
            fprintf(tc->rc->trace, "  LOST in cell (%d,%d,%d) after %d steps\n", POS_I(w->pos), POS_J(w->pos),
                    POS_K(w->pos), w->steps);
        w->zcur = w->z_in;
        if (CVR_UNLIKELY(w->runs)) run_close(tc, w, w->z_in);
        return 0;
    }
    if (CVR_UNLIKELY(w->o_in == 0)) w->o_in = -ex->o;
    return 1;
}

/* One step of the walk.  Returns 1 while the ray goes on. */
static inline __attribute__((always_inline)) int walk_step(tile_ctx_t *tc, walk_t *w, const int runs)
{
    cell_exit_t ex;
    w->steps++;
#if CVR_SIMD
    if (CVR_LIKELY(w->fast) && CVR_LIKELY(w->o_in != 0) && CVR_LIKELY(w->steps <= tc->rc->max_steps)) {
        const unsigned back_tri = w->base == w->prev2_base ? 1u << w->prev2_exit : 0u;
        ex.local = fast_exit(w->ry.pv + w->base, w->ry.sj, w->ry.sk, w->pxv, w->pyv, w->entry, back_tri, w->o_in,
                             w->z_in, tc->rc->toff, w->ry.parallel, &ex.z, &ex.s);
        if (CVR_LIKELY(ex.local >= 0)) return walk_advance(tc, w, &ex, runs);
    }
#endif
    if (!walk_slow_exit(tc, w, &ex)) return walk_enter(tc, w);
    return walk_advance(tc, w, &ex, runs);
}

/* Give a lane the tile's next pixel whose ray hits the grid: 1, or 0 when
 * the tile has none left. */
static int lane_take(tile_ctx_t *tc, walk_t *w, segbuf_t *sb, int *next, int x0, int y0, int tw, int npix)
{
    while (*next < npix) {
        const int p = (*next)++;
        if (walk_begin(tc, w, x0 + p % tw, y0 + p / tw, p, sb)) return 1;
    }
    return 0;
}

/* The rays of a tile, CVR_LANES walks side by side (independent dependency
 * chains the CPU overlaps), each with its own segment buffer; a finished
 * walk takes the tile's next pixel. */
static inline __attribute__((always_inline)) void trace_tile_walks(tile_ctx_t *tc, int x0, int y0, int w, int h,
                                                                   const int runs)
{
    cvr_wscratch_t *ws = tc->ws;
    walk_t walks[CVR_LANES];
    segbuf_t sb[CVR_LANES];
    int active[CVR_LANES], next = 0, npix = w * h;
    for (int k = 0; k < CVR_LANES; k++) {
        sb[k].seg = sb[k].seg0 = ws->seg + (size_t)k * ws->seg_cap;
        sb[k].end = sb[k].seg0 + ws->seg_cap;
        active[k] = lane_take(tc, &walks[k], &sb[k], &next, x0, y0, w, npix);
    }
    /* Every 256 rounds: has the render been cancelled?  (It then drops the tile.) */
    for (unsigned busy = 1, round = 1; busy; round++) {
        if (CVR_UNLIKELY(!(round & 255)) && cvr_rctx_canceled(tc->rc)) return;
        busy = 0;
        for (int k = 0; k < CVR_LANES; k++) {
            if (!active[k]) continue;
            busy = 1;
            if (CVR_LIKELY(walk_step(tc, &walks[k], runs))) continue;
            active[k] = lane_take(tc, &walks[k], &sb[k], &next, x0, y0, w, npix);
        }
    }
    for (int k = 0; k < CVR_LANES; k++) sb_flush(tc, &sb[k]);
}

#if CVR_SIMD512
/* ==== sixteen rays a vector ==============================================
 *
 * The AVX-512 walk: 16 rays of the tile, each in a cell of its own, step
 * together, one lane each, in two groups of 16.  A step loads the 8
 * corners of every lane's cell (X, Y, q, s; loads and a transpose),
 * evaluates the 18 edge functions of all 16 lanes at once (the same float
 * formula as cvr_edge_eval, the same error bound), finds each lane's
 * triangle of exit orientation from the edge signs, picks that triangle's
 * corners' depth terms and scalars and interpolates exactly as cvr_interp,
 * with shading also the gradient there and the segment's headlight
 * factors (lanes_shade), integrates the segment's first
 * transfer-function piece; then the
 * segments of both groups that cross pieces are finished together in one
 * vector, and each group composites and crosses the face - all in vector
 * form.  A lane the fast test cannot
 * decide alone (an edge within its float error bound of zero, none or
 * several exits, a ray back in the cell of two steps ago, the step bound,
 * a cell touching the near plane or a ray starting at a cap there) takes
 * one step of the scalar walk above (walk_step) and rejoins; so do
 * re-entries (walk_enter) and rays leaving the grid through an opaque
 * surface (emit_surface, which composites it into the lane's pixel).  New
 * rays start 16 at a time in vector form (lanes_start, below), or, with
 * opaque surfaces or near-plane clipping, through walk_begin.  Every
 * decision is the exact one and every float is computed by the same
 * operations in the same order, so the images are bit for bit
 * those of the scalar walk; only the order in which pixels' segments
 * interleave in the (shared) segment buffer differs, which compositing,
 * per pixel, does not see. */

#define NL 16

typedef union { __m512i v; int32_t i[NL]; } v16i_t;
typedef union { __m512 v; float f[NL]; } v16f_t;

/* A cell's (i, j, k) in one 32-bit lane (lanes_t.cpos): i in the low bits,
 * then j, then k, each field as wide as its axis's last cell index needs.
 * Why one lane, not three: a face crossing is then one add, and whether it
 * leaves the grid one test of the exit face's field (is it 0, or the last
 * cell, on that face's side) - a third of the operations and fields of
 * three coordinates.  It fits: an axis of n points needs floor(log2(n -
 * 2)) + 1 < log2(n) + 1 bits, so the three fewer than log2(ni nj nk) + 3
 * < 33 where the 16-lane walk runs (rctx.n < 2^30). */
typedef struct cpos_layout {
    int      sh[3];     /* each field's shift */
    uint32_t mask[3];   /* each field's mask, unshifted */
} cpos_layout_t;

static void cpos_layout(const cvr_rctx_t *rc, cpos_layout_t *c)
{
    const int32_t lim[3] = { rc->ni - 2, rc->nj - 2, rc->nk - 2 };
    int sh = 0;
    for (int a = 0; a < 3; a++) {
        const int bits = lim[a] > 0 ? 32 - __builtin_clz((uint32_t)lim[a]) : 0;
        c->sh[a] = sh, c->mask[a] = (uint32_t)(((uint64_t)1 << bits) - 1);
        sh += bits;
    }
}

/* The lanes' hot state, one vector per field; walks[l] holds the rest of
 * lane l's ray (its bucket entries) and is brought up to date (spill)
 * before any scalar step of that lane, and read back (fill) after. */
typedef struct lanes {
    v16i_t base, cpos, entry, oneg, px, py, pix, steps, prev_base, prev2_base, prev2_exit;
    /* (walk_t.prev_exit is no field: wherever prev_base is a cell, the ray
     * left it through the face it entered this one by, the same triangle
     * seen from the other side, entry ^ 2; a start's is never read) */
    v16i_t pin;                   /* transfer-function piece of sin (preint.h) */
    v16f_t zin, sin, tau, kray;
    v16f_t ar, ag, ab, aT;        /* the pixel's accumulator: premultiplied colour, transmittance */
    v16f_t gx, gy, gz;            /* shading: the gradient where sin is (walk_t.g_in) */
    v16f_t rtau;                  /* runs: the open run's optical depth (walk_t.run_tau) */
    __mmask16 ropen;              /* runs: lanes whose open run has segments (walk_t.run_segs > 0) */
    /* rays started by lanes_start: walks[l] not yet set up (lane_walk
     * does it before the lane's first scalar work); rays with bucket
     * entries left after the current one (walk_t.cur < walk_t.ne) */
    __mmask16 lazy, more;
    int       x0, y0, tw;   /* the tile's origin and width (lane_walk) */
    cpos_layout_t cl;       /* cpos's fields (lane_fill, lane_spill) */
    walk_t walks[NL];
} lanes_t;

static const int32_t EVEN32[NL] __attribute__((aligned(64))) = { 0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30 };
static const int32_t ODD32[NL] __attribute__((aligned(64))) = { 1, 3, 5, 7, 9, 11, 13, 15, 17, 19, 21, 23, 25, 27, 29, 31 };
static const int32_t IOTA32[NL] __attribute__((aligned(64))) = { 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15 };

/* The two floats of every lane's qword at float index idx (lanes in m). */
static inline __attribute__((always_inline)) void lane_pair(const void *base, __m512i idx, int scale, __mmask16 m,
                                                            __m512 *a, __m512 *b)
{
    __m512i lo, hi;
    if (scale == 8) {
        lo = _mm512_mask_i32gather_epi64(_mm512_setzero_si512(), (__mmask8)m, _mm512_castsi512_si256(idx), base, 8);
        hi = _mm512_mask_i32gather_epi64(_mm512_setzero_si512(), (__mmask8)(m >> 8),
                                         _mm512_extracti64x4_epi64(idx, 1), base, 8);
    } else {
        lo = _mm512_mask_i32gather_epi64(_mm512_setzero_si512(), (__mmask8)m, _mm512_castsi512_si256(idx), base, 4);
        hi = _mm512_mask_i32gather_epi64(_mm512_setzero_si512(), (__mmask8)(m >> 8),
                                         _mm512_extracti64x4_epi64(idx, 1), base, 4);
    }
    *a = _mm512_castsi512_ps(_mm512_permutex2var_epi32(lo, _mm512_load_si512(EVEN32), hi));
    *b = _mm512_castsi512_ps(_mm512_permutex2var_epi32(lo, _mm512_load_si512(ODD32), hi));
}

static void lane_fill(const cvr_rctx_t *rc, lanes_t *L, int l)
{
    const walk_t *w = &L->walks[l];
    L->pin.i[l] = cvr_pi_find(&rc->tf->pi, w->s_in);
    L->ar.f[l] = w->acc[0], L->ag.f[l] = w->acc[1], L->ab.f[l] = w->acc[2], L->aT.f[l] = w->acc[3];
    L->base.i[l] = (int32_t)w->base;
    L->cpos.i[l] = (int32_t)(uint32_t)((uint64_t)POS_I(w->pos) | (uint64_t)POS_J(w->pos) << L->cl.sh[1] |
                                       (uint64_t)POS_K(w->pos) << L->cl.sh[2]);
    L->entry.i[l] = w->entry, L->oneg.i[l] = w->o_in < 0 ? 0x3ffff : 0;
    L->px.i[l] = w->ry.px, L->py.i[l] = w->ry.py, L->pix.i[l] = w->pix, L->steps.i[l] = w->steps;
    L->prev_base.i[l] = (int32_t)w->prev_base, L->prev2_base.i[l] = (int32_t)w->prev2_base;
    L->prev2_exit.i[l] = w->prev2_exit;
    L->zin.f[l] = w->z_in, L->sin.f[l] = w->s_in, L->tau.f[l] = w->tau, L->kray.f[l] = w->kray;
    if (rc->shade) L->gx.f[l] = w->g_in[0], L->gy.f[l] = w->g_in[1], L->gz.f[l] = w->g_in[2];
    if (rc->runs) {
        L->rtau.f[l] = w->run_tau;
        L->ropen = (__mmask16)((L->ropen & ~(1u << l)) | (w->run_segs ? 1u << l : 0u));
    }
}

static void lane_spill(const cvr_rctx_t *rc, lanes_t *L, int l)
{
    walk_t *w = &L->walks[l];
    w->base = L->base.i[l];
    const uint64_t cp = (uint32_t)L->cpos.i[l];
    w->pos = (cp & L->cl.mask[0]) | ((cp >> L->cl.sh[1]) & L->cl.mask[1]) << 21 | ((cp >> L->cl.sh[2]) & L->cl.mask[2]) << 42;
    w->entry = L->entry.i[l];
    w->steps = L->steps.i[l];
    w->prev_base = L->prev_base.i[l], w->prev2_base = L->prev2_base.i[l];
    w->prev_exit = L->entry.i[l] ^ 2, w->prev2_exit = L->prev2_exit.i[l];   /* (lanes_t.entry) */
    w->z_in = L->zin.f[l], w->s_in = L->sin.f[l], w->tau = L->tau.f[l];
    w->z0 = w->entry < 0 ? 0.0f : w->z_in;   /* a cap start integrates from the eye (walk_enter) */
    w->acc[0] = L->ar.f[l], w->acc[1] = L->ag.f[l], w->acc[2] = L->ab.f[l], w->acc[3] = L->aT.f[l];
    if (rc->shade) w->g_in[0] = L->gx.f[l], w->g_in[1] = L->gy.f[l], w->g_in[2] = L->gz.f[l];
    if (rc->runs) w->run_tau = L->rtau.f[l], w->run_segs = (L->ropen >> l) & 1;
}

/* Set up walks[l] for the ray lanes_start gave lane l, as walk_begin and
 * walk_enter would have (what lane_spill brings from the lanes aside),
 * before its first scalar step, re-entry or run end. */
static void lane_walk(tile_ctx_t *tc, lanes_t *L, int l)
{
    if (!((L->lazy >> l) & 1)) return;
    L->lazy &= (__mmask16)~(1u << l);
    const cvr_rctx_t *rc = tc->rc;
    walk_t *w = &L->walks[l];
    const int pix = L->pix.i[l];
    const uint32_t a = tc->ws->pix_start[pix], b = tc->ws->pix_start[pix + 1];
    w->ry = ray_at(rc, L->px.i[l], L->py.i[l], L->x0 + pix % L->tw, L->y0 + pix / L->tw);
    w->kray = L->kray.f[l];
    w->pix = pix;
    w->traced = w->trace = 0;   /* (the 16-lane walk takes no tile with the traced pixel) */
    w->fast = CVR_SIMD && !rc->scalar && !rc->need_clip;
    w->e = tc->ws->sorted + a, w->ne = (int)(b - a), w->cur = 1, w->used = 1;
    w->o_in = w->e[0].o_in;
    w->zcur = -INFINITY;
    w->runs = rc->runs;
    w->run_z0 = w->e[0].z, w->run_tau = 0, w->run_segs = 0;   /* (lanes_split calls it first) */
    w->sb = NULL;
    w->pxv = _mm256_set1_epi32(w->ry.px), w->pyv = _mm256_set1_epi32(w->ry.py);
}

/* Lane l's ray goes on (fill), or it is finished (its pixel gets the
 * accumulator of walks[l], up to date) and the lane takes the tile's next
 * ray; the lane's bit in *act is cleared when the tile has none left. */
static void lane_next(tile_ctx_t *tc, lanes_t *L, int l, int alive, __mmask16 *act, int *next, int x0, int y0,
                      int tw, int npix)
{
    walk_t *w = &L->walks[l];
    if (!alive && w->pix >= 0) memcpy(&tc->ws->acc[4 * w->pix], w->acc, sizeof w->acc);
    if (alive || lane_take(tc, w, NULL, next, x0, y0, tw, npix)) {
        lane_fill(tc->rc, L, l);
    } else {
        w->pix = -1;
        *act &= (__mmask16) ~(1u << l);
    }
}

/* Fields of a transfer-function piece: s0, v0 (r g b sigma), dv (r g b
 * sigma), its first scalar and the next piece's. */
enum { PF_S0, PF_V0, PF_DV = PF_V0 + 4, PF_ST = PF_DV + 4, PF_ST1, PF_N };

/* Per-tile constants of the vector step. */
typedef struct lane_consts {
    __m512i fstride, cdelta;         /* by face: the step in base and in cpos */
    __m512i cmask, cbound;           /* by face: its axis's cpos field, and its value on the boundary */
    /* by triangle t, 1 << t; the sets of the pick trees (cell.h): memory
     * operands (as compile-time constants GCC would build each one in a
     * register from an immediate, two instructions a use) */
    __m512i tbit[12], pickset[CVR_PICK_NSETS];
    __m512  one_m6, tau_max;
    /* shading: by triangle, its corners' vertex offsets (rctx.toff); the
     * headlight; whether cvr_powf16 is libm's powf here (else the lanes
     * call powf) */
    __m512i tvoff[3];
    float   light[3], ka, kd, ks, kp;
    int     powf16;
    /* The transfer function's pieces (preint.h) by field, for 16 lookups
     * at once: with at most 64 pieces from these tables by permutes, else
     * by gathers from the pieces themselves. */
    int     npieces, small;   /* small: 1 up to 32 pieces, 2 up to 64, else 0 */
    float   pt[PF_N][64] __attribute__((aligned(64)));
} lane_consts_t;

/* Whether cvr_powf16 gives this libm's powf bits (it is glibc's algorithm;
 * another libm's powf would differ somewhere): checked once per process,
 * 6 exponents (shading's default among them) x 8192 x over (0, 1]. */
static int powf16_agrees(void)
{
    static _Atomic int state;   /* 0: not yet; 1: agrees; -1: does not */
    const int st = atomic_load_explicit(&state, memory_order_relaxed);
    if (CVR_LIKELY(st)) return st > 0;
    static const float ys[] = { 10.0f, 1.0f, 0.5f, 2.5f, 37.3f, 128.0f };
    int ok = 1;
    for (size_t q = 0; q < sizeof ys / sizeof ys[0]; q++)
        for (uint32_t b = 1; b <= 0x3f800000u - 16 * 0x1fc00u; b += 16 * 0x1fc00u) {
            float x[NL], v[NL];
            for (int l = 0; l < NL; l++) {
                const uint32_t u = b + (uint32_t)l * 0x1fc00u;
                memcpy(&x[l], &u, sizeof u);
            }
            __mmask16 rest;
            _mm512_storeu_ps(v, cvr_powf16(_mm512_loadu_ps(x), ys[q], 0xffff, &rest));
            for (int l = 0; l < NL; l++) {
                const float p = powf(x[l], ys[q]);
                ok &= (rest >> l & 1) || !memcmp(&p, &v[l], sizeof p);
            }
        }
    atomic_store_explicit(&state, ok ? 1 : -1, memory_order_relaxed);
    return ok;
}

static void lane_consts_init(lane_consts_t *K, const cvr_rctx_t *rc)
{
    const int32_t fs[NL] = { -1, 1, (int32_t)-rc->sj, (int32_t)rc->sj, (int32_t)-rc->sk, (int32_t)rc->sk };
    K->fstride = _mm512_loadu_si512(fs);
    cpos_layout_t cl;
    cpos_layout(rc, &cl);
    const uint32_t lim[3] = { (uint32_t)rc->ni - 2, (uint32_t)rc->nj - 2, (uint32_t)rc->nk - 2 };
    uint32_t cd[NL] = { 0 }, cm[NL] = { 0 }, cb[NL] = { 0 };
    for (int f = 0; f < 6; f++) {   /* faces 2a, 2a + 1: axis a's first and last cell */
        const int a = f >> 1;
        const uint32_t one = (uint32_t)((uint64_t)1 << cl.sh[a]);
        cd[f] = f & 1 ? one : 0u - one;
        cm[f] = (uint32_t)((uint64_t)cl.mask[a] << cl.sh[a]);
        cb[f] = f & 1 ? (uint32_t)((uint64_t)lim[a] << cl.sh[a]) : 0u;
    }
    K->cdelta = _mm512_loadu_si512(cd), K->cmask = _mm512_loadu_si512(cm), K->cbound = _mm512_loadu_si512(cb);
    for (int t = 0; t < 12; t++) K->tbit[t] = _mm512_set1_epi32(1 << t);
    for (int j = 0; j < CVR_PICK_NSETS; j++) K->pickset[j] = _mm512_set1_epi32(CVR_PICK_SET[j]);
    K->one_m6 = _mm512_set1_ps(1e-6f);
    K->tau_max = _mm512_set1_ps(rc->tau_max);
    if (rc->shade) {
        int32_t to[3][NL] = { { 0 } };
        for (int t = 0; t < 12; t++)
            for (int k = 0; k < 3; k++) to[k][t] = (int32_t)rc->toff[t][k];
        for (int k = 0; k < 3; k++) K->tvoff[k] = _mm512_loadu_si512(to[k]);
        for (int c = 0; c < 3; c++) K->light[c] = rc->light[c];
        K->ka = rc->ka, K->kd = rc->kd, K->ks = rc->ks, K->kp = rc->kp;
        K->powf16 = powf16_agrees();
    }
    const cvr_preint_t *pi = &rc->tf->pi;
    K->npieces = pi->n, K->small = pi->n <= 32 ? 1 : pi->n <= 64 ? 2 : 0;
    if (K->small)
        for (int i = 0; i < 64; i++) {
            const cvr_pi_piece_t *pc = &pi->piece[i < pi->n ? i : pi->n - 1];
            K->pt[PF_S0][i] = pc->s0;
            for (int c = 0; c < 4; c++) K->pt[PF_V0 + c][i] = pc->v0[c], K->pt[PF_DV + c][i] = pc->dv[c];
            K->pt[PF_ST][i] = i < pi->n ? pi->start[i] : INFINITY;
            K->pt[PF_ST1][i] = i < pi->n ? pi->start[i + 1] : INFINITY;
        }
}

/* ==== the exact segment integral, 16 lanes ===================================
 * The arithmetic of preint.h's cvr_pi_find, cvr_pi_segment and cvr_pi_tau
 * and of cvr_compose_segs's accumulation, operation for operation (no
 * contraction here or in compose.c), so a pixel gets the same bits whether
 * its segments were integrated here or by the compositor. */

/* Field f of pieces idx (lanes in m). */
static inline __attribute__((always_inline)) __m512 pf_get(const lane_consts_t *K, const cvr_preint_t *pi, int f,
                                                           __m512i idx, __mmask16 m)
{
    if (CVR_LIKELY(K->small)) {
        const float *t = K->pt[f];
        /* one permute for up to 32 pieces (most transfer functions; one
         * case for up to 16 too: fewer branches in the step, the same
         * element) */
        if (CVR_LIKELY(K->small == 1)) return _mm512_permutex2var_ps(_mm512_load_ps(t), idx, _mm512_load_ps(t + 16));
        const __m512 lo = _mm512_permutex2var_ps(_mm512_load_ps(t), idx, _mm512_load_ps(t + 16));
        const __m512 hi = _mm512_permutex2var_ps(_mm512_load_ps(t + 32), idx, _mm512_load_ps(t + 48));
        return _mm512_mask_blend_ps(_mm512_test_epi32_mask(idx, _mm512_set1_epi32(32)), lo, hi);
    }
    if (f == PF_ST || f == PF_ST1)
        return _mm512_mask_i32gather_ps(_mm512_setzero_ps(), m, f == PF_ST1 ? _mm512_add_epi32(idx, _mm512_set1_epi32(1)) : idx,
                                        pi->start, 4);
    /* a piece is 12 dwords: v0 0..3, dv 4..7, s0 8 */
    _Static_assert(sizeof(cvr_pi_piece_t) == 48, "pf_get's piece stride");
    static const int off[PF_N] = { 8, 0, 1, 2, 3, 4, 5, 6, 7, 0, 0 };
    const __m512i di = _mm512_add_epi32(_mm512_mullo_epi32(idx, _mm512_set1_epi32(12)), _mm512_set1_epi32(off[f]));
    return _mm512_mask_i32gather_ps(_mm512_setzero_ps(), m, di, (const float *)pi->piece, 4);
}

/* cvr_pi_find for the lanes in m (the others 0). */
static inline __attribute__((always_inline)) __m512i pi_find16(const lane_consts_t *K, const cvr_preint_t *pi,
                                                               __m512 s, __mmask16 m)
{
    __m512i i = _mm512_setzero_si512();
    if (CVR_LIKELY(K->small)) {
        /* the last piece whose first scalar is <= s (NaN: none, piece 0) */
        const __m512i last = _mm512_set1_epi32(K->npieces - 1);
        for (int b = K->npieces > 32 ? 32 : K->npieces > 16 ? 16 : 8; b; b >>= 1) {
            const __m512i c = _mm512_add_epi32(i, _mm512_set1_epi32(b));
            const __mmask16 ok = m & _mm512_cmple_epi32_mask(c, last) &
                                 _mm512_cmp_ps_mask(pf_get(K, pi, PF_ST, _mm512_min_epi32(c, last), m), s, _CMP_LE_OQ);
            i = _mm512_mask_mov_epi32(i, ok, c);
        }
        return i;
    }
    __m512 u = _mm512_mul_ps(_mm512_sub_ps(s, _mm512_set1_ps(pi->lo)), _mm512_set1_ps(pi->minv));
    u = _mm512_min_ps(_mm512_max_ps(u, _mm512_setzero_ps()), _mm512_set1_ps((float)(CVR_PI_INDEX - 1)));
    const __mmask16 in = m & _mm512_cmp_ps_mask(s, _mm512_set1_ps(pi->lo), _CMP_GE_OQ);
    /* index[] is uint16: dword gathers at 2-byte steps, the low half (the
     * last one reads into start[], which follows) */
    i = _mm512_and_si512(_mm512_mask_i32gather_epi32(i, in, _mm512_cvttps_epi32(u), pi->index, 2),
                         _mm512_set1_epi32(0xffff));
    for (__mmask16 go = in; go;) {
        go &= _mm512_cmp_ps_mask(pf_get(K, pi, PF_ST1, i, go), s, _CMP_LE_OQ);
        i = _mm512_mask_add_epi32(i, go, i, _mm512_set1_epi32(1));
    }
    return i;
}

/* cvr_pi_find of s for the lanes in m whose scalar was in piece p: the
 * piece itself or a neighbour (the last piece whose first scalar is <= s,
 * checked directly), else a walk from p one piece a lookup (permuted
 * tables) or the full search (gathered ones).  *bound: piece p's boundary
 * towards s (start[p + 1] where the piece found is above p, else start[p]),
 * a segment's first boundary when it crosses pieces (segment16). */
static inline __attribute__((always_inline)) __m512i pi_next16(const lane_consts_t *K, const cvr_preint_t *pi,
                                                               __m512i p, __m512 s, __mmask16 m, __m512 *bound)
{
    const __m512i one = _mm512_set1_epi32(1), pm = _mm512_max_epi32(_mm512_sub_epi32(p, one), _mm512_setzero_si512());
    const __m512i pp = _mm512_min_epi32(_mm512_add_epi32(p, one), _mm512_set1_epi32(K->npieces - 1));
    const __m512 lo = pf_get(K, pi, PF_ST, p, m), hi = pf_get(K, pi, PF_ST1, p, m);
    const __mmask16 ge_lo = _mm512_cmp_ps_mask(lo, s, _CMP_LE_OQ), lt_hi = _mm512_cmp_ps_mask(s, hi, _CMP_LT_OQ);
    const __mmask16 here = m & ge_lo & lt_hi;
    /* the next piece: start[p+1] <= s < start[p+2] (p+1 a piece) */
    const __mmask16 up = m & ~lt_hi & _mm512_cmplt_epi32_mask(p, pp) &
                         _mm512_cmp_ps_mask(s, pf_get(K, pi, PF_ST1, pp, m & ~lt_hi), _CMP_LT_OQ);
    /* the previous one: start[p-1] <= s < start[p] (p-1 a piece) */
    const __mmask16 down = m & ~ge_lo & _mm512_cmpgt_epi32_mask(p, pm) &
                           _mm512_cmp_ps_mask(pf_get(K, pi, PF_ST, pm, m & ~ge_lo), s, _CMP_LE_OQ);
    __m512i i = _mm512_mask_mov_epi32(_mm512_mask_mov_epi32(p, up, pp), down, pm);
    const __mmask16 rest = m & ~(here | up | down);
    if (CVR_UNLIKELY(rest)) {
        if (CVR_LIKELY(K->small)) {
            /* from the neighbour on, one piece a lookup (most such lanes are
             * two pieces away): above, while start[i + 1] <= s; below (or
             * NaN), while start[i] > s - the last piece whose first scalar
             * is <= s, as pi_find16 (piece 0 for none and for NaN) */
            const __mmask16 ru = rest & ge_lo;
            const __m512i top = _mm512_set1_epi32(K->npieces - 1);
            for (__mmask16 go = rest; go;) {
                const __mmask16 le = _mm512_cmp_ps_mask(pf_get(K, pi, PF_ST, _mm512_mask_add_epi32(i, ru, i, one), go), s, _CMP_LE_OQ);
                const __mmask16 au = go & ru & le & _mm512_cmplt_epi32_mask(i, top);
                const __mmask16 ad = go & ~ru & ~le & _mm512_cmpgt_epi32_mask(i, _mm512_setzero_si512());
                i = _mm512_mask_sub_epi32(_mm512_mask_add_epi32(i, au, i, one), ad, i, one);
                go = au | ad;
            }
        } else {
            i = _mm512_mask_mov_epi32(i, rest, pi_find16(K, pi, s, rest));
        }
    }
    *bound = _mm512_mask_blend_ps(_mm512_cmpgt_epi32_mask(i, p), lo, hi);
    return i;
}

/* cvr_pi_exp_neg (2^n by vscalefps: the exponent add's bits wherever the
 * result is normal, which t > -126 makes sure of) */
static inline __attribute__((always_inline)) __m512 exp_neg16(__m512 x)
{
    const __m512 t = _mm512_mul_ps(x, _mm512_set1_ps(-1.44269504088896341f));
    const __mmask16 ok = _mm512_cmp_ps_mask(t, _mm512_set1_ps(-126.0f), _CMP_GT_OQ);
    const __m512 n = _mm512_roundscale_ps(t, _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC), f = _mm512_sub_ps(t, n);
    const __m512 f2 = _mm512_mul_ps(f, f);
    const __m512 p01 = _mm512_fmadd_ps(_mm512_set1_ps(0.693146914f), f, _mm512_set1_ps(1.0f));
    const __m512 p23 = _mm512_fmadd_ps(_mm512_set1_ps(0.0554821503f), f, _mm512_set1_ps(0.240230308f));
    const __m512 p45 = _mm512_fmadd_ps(_mm512_set1_ps(0.00124379463f), f, _mm512_set1_ps(0.00967998526f));
    __m512 p = _mm512_fmadd_ps(f2, _mm512_set1_ps(0.000216834314f), p45);
    p = _mm512_fmadd_ps(f2, p, p23);
    p = _mm512_fmadd_ps(f2, p, p01);
    return _mm512_maskz_scalef_ps(ok, p, n);
}

/* cvr_pi_q for the lanes in m */
static inline __attribute__((always_inline)) __m512 q16(const float *qt, __m512 a, __m512 b, __mmask16 m)
{
    const __m512 h = _mm512_set1_ps(0.5f);
    const __m512 tau = _mm512_mul_ps(h, _mm512_add_ps(a, b));
    const __mmask16 tab = m & _mm512_cmp_ps_mask(tau, _mm512_set1_ps(CVR_PI_SERIES_TAU), _CMP_NLT_UQ);
    /* the series as cvr_pi_q: Horner's rule in a over polynomials in c */
#define FM(x, y, z) _mm512_fmadd_ps(x, y, z)
#define K1(v) _mm512_set1_ps(v)
    const __m512 c = _mm512_mul_ps(h, _mm512_sub_ps(b, a));
    const __m512 p0 = _mm512_mul_ps(c, FM(c, FM(c, FM(c, K1(CVR_PI_Q04), K1(CVR_PI_Q03)), K1(CVR_PI_Q02)), K1(CVR_PI_Q01)));
    const __m512 p1 = FM(c, FM(c, FM(c, K1(CVR_PI_Q13), K1(CVR_PI_Q12)), K1(CVR_PI_Q11)), K1(CVR_PI_Q10));
    const __m512 p2 = FM(c, FM(c, K1(CVR_PI_Q22), K1(CVR_PI_Q21)), K1(CVR_PI_Q20));
    const __m512 p3 = FM(c, K1(CVR_PI_Q31), K1(CVR_PI_Q30));
    __m512 q = FM(a, FM(a, FM(a, FM(a, K1(CVR_PI_Q40), p3), p2), p1), p0);
#undef FM
#undef K1
    if (CVR_UNLIKELY(tab)) {   /* the table, bilinear */
        const __m512 one = _mm512_set1_ps(1.0f), sc = _mm512_set1_ps((float)(CVR_PI_QN - 1));
        const __m512 ik = _mm512_set1_ps(1.0f / CVR_PI_QK);
        __m512 x = _mm512_mul_ps(_mm512_sub_ps(one, _mm512_div_ps(one, _mm512_sqrt_ps(_mm512_add_ps(one, _mm512_mul_ps(a, ik))))), sc);
        __m512 y = _mm512_mul_ps(_mm512_sub_ps(one, _mm512_div_ps(one, _mm512_sqrt_ps(_mm512_add_ps(one, _mm512_mul_ps(b, ik))))), sc);
        x = _mm512_min_ps(x, sc), y = _mm512_min_ps(y, sc);   /* (x < sc ? x : sc) */
        const __m512i lim = _mm512_set1_epi32(CVR_PI_QN - 2);
        const __m512i i = _mm512_min_epi32(_mm512_cvttps_epi32(x), lim), j = _mm512_min_epi32(_mm512_cvttps_epi32(y), lim);
        const __m512 fx = _mm512_sub_ps(x, _mm512_cvtepi32_ps(i)), fy = _mm512_sub_ps(y, _mm512_cvtepi32_ps(j));
        const __m512i r0 = _mm512_add_epi32(_mm512_mullo_epi32(i, _mm512_set1_epi32(CVR_PI_QN)), j);
        __m512 a0, a1, b0, b1;
        lane_pair(qt, r0, 4, tab, &a0, &a1);
        lane_pair(qt, _mm512_add_epi32(r0, _mm512_set1_epi32(CVR_PI_QN)), 4, tab, &b0, &b1);
        const __m512 q0 = _mm512_add_ps(a0, _mm512_mul_ps(fy, _mm512_sub_ps(a1, a0)));
        const __m512 q1 = _mm512_add_ps(b0, _mm512_mul_ps(fy, _mm512_sub_ps(b1, b0)));
        q = _mm512_mask_blend_ps(tab, q, _mm512_add_ps(q0, _mm512_mul_ps(fx, _mm512_sub_ps(q1, q0))));
    }
    return q;
}

/* cvr_pi_piece_eval of pieces idx between scalars uf and ub, length len
 * (lanes in m): colour c[3], transmittance (returned), the sigmas at both
 * ends, and the optical depth 0.5 (a + b) (+inf if opaque) as cvr_pi_tau
 * sums it across pieces. */
static inline __attribute__((always_inline)) __m512 piece16(const lane_consts_t *K, const cvr_preint_t *pi,
                                                            const float *qt, __m512i idx, __m512 uf, __m512 ub,
                                                            __m512 len, __mmask16 m, __m512 c[3], __m512 *sf,
                                                            __m512 *sb, __m512 *h)
{
    const __m512 s0 = pf_get(K, pi, PF_S0, idx, m), df = _mm512_sub_ps(uf, s0), db = _mm512_sub_ps(ub, s0);
    __m512 vf[4], vb[4];
    for (int k = 0; k < 4; k++) {
        const __m512 v0 = pf_get(K, pi, PF_V0 + k, idx, m), dv = pf_get(K, pi, PF_DV + k, idx, m);
        vf[k] = _mm512_fmadd_ps(df, dv, v0), vb[k] = _mm512_fmadd_ps(db, dv, v0);   /* cvr_pi_at */
    }
    *sf = vf[3], *sb = vb[3];
    const __mmask16 opq = m & ~_mm512_cmp_ps_mask(vf[3], _mm512_set1_ps(INFINITY), _CMP_LT_OQ);
    const __m512 a = _mm512_mul_ps(vf[3], len), b = _mm512_mul_ps(vb[3], len);
    /* (T is 0 where opaque: exp_neg16 of +inf, or of NaN where len is 0) */
    const __m512 ht = _mm512_mul_ps(_mm512_set1_ps(0.5f), _mm512_add_ps(a, b)), T = exp_neg16(ht);
    const __m512 q = q16(qt, a, b, m & ~opq), omt = _mm512_sub_ps(_mm512_set1_ps(1.0f), T);
    for (int k = 0; k < 3; k++) c[k] = _mm512_fmadd_ps(_mm512_sub_ps(vf[k], vb[k]), q, _mm512_mul_ps(vb[k], omt));
    *h = ht;
    if (CVR_UNLIKELY(opq)) {   /* opaque: the colour where the ray meets it, infinitely thick */
        for (int k = 0; k < 3; k++) c[k] = _mm512_mask_blend_ps(opq, c[k], vf[k]);
        *h = _mm512_mask_blend_ps(opq, ht, _mm512_set1_ps(INFINITY));
    }
    return T;
}

/* A segment's integral in the making: its transmittance, colour and
 * optical depth after the first piece, and for the lanes crossing pieces
 * (multi) what the rest of cvr_pi_segment's loop needs. */
typedef struct seg16 {
    __m512    T, C[3], tau;
    __m512i   i_f, i_b;     /* pieces of the front and back scalars */
    __m512    s_b, k, v;    /* back scalar, length per scalar, first boundary */
    __mmask16 multi, up;    /* up: the scalar rises */
} seg16_t;

/* cvr_pi_segment and cvr_pi_tau of the lanes in m, the first piece: front
 * scalars s_f in pieces i_f, back scalars s_b in pieces i_b, lengths d, b1
 * piece i_f's boundary towards s_b (pi_next16).  Lanes whose segment
 * crosses pieces (Q->multi) are finished by segment16_restn. */
static inline __attribute__((always_inline)) void segment16(const lane_consts_t *K, const cvr_preint_t *pi,
                                                            const float *qt, __m512i i_f, __m512i i_b, __m512 s_f,
                                                            __m512 s_b, __m512 d, __m512 b1, __mmask16 m, seg16_t *Q)
{
    const __mmask16 one = m & _mm512_cmpeq_epi32_mask(i_f, i_b), multi = m & ~one;
    __m512 sf, sb, h;
    /* one piece (the common case); for the others this is their first piece */
    /* (without a branch: whether a group has such lanes is hard to predict) */
    const __mmask16 up = _mm512_cmpgt_epi32_mask(i_b, i_f);
    const __m512 k = _mm512_div_ps(d, _mm512_abs_ps(_mm512_sub_ps(s_b, s_f)));
    /* the first boundary: start[i_f + 1] rising, start[i_f] falling (from
     * pi_next16's lookups) */
    const __m512 v = _mm512_mask_blend_ps(multi, s_b, b1);
    const __m512 L0 = _mm512_mask_blend_ps(multi, d, _mm512_mul_ps(k, _mm512_abs_ps(_mm512_sub_ps(v, s_f))));
    Q->T = piece16(K, pi, qt, i_f, s_f, v, L0, m, Q->C, &sf, &sb, &h);
    /* optical depth (cvr_pi_tau): one piece, 0.5 (sigma_f + sigma_b) d;
     * across pieces, the first part's, the others' added by segment16_restn */
    Q->tau = _mm512_mask_blend_ps(multi, _mm512_mul_ps(_mm512_mul_ps(_mm512_set1_ps(0.5f), _mm512_add_ps(sf, sb)), d), h);
    Q->multi = multi;
    if (CVR_LIKELY(!multi)) return;
    Q->i_f = i_f, Q->i_b = i_b, Q->s_b = s_b, Q->k = k, Q->v = v, Q->up = up;
}

/* The lanes of Q[0..nq)->multi (nq 1 or 2, a constant: both groups' lanes
 * in one loop, each group in its own vector, their iterations side by
 * side): the pieces after the first, front to back (cvr_pi_segment's
 * loop), their optical depths added to Q->tau as cvr_pi_tau adds them. */
static inline __attribute__((always_inline)) void segment16_restn(const lane_consts_t *K, const cvr_preint_t *pi,
                                                                  const float *qt, seg16_t *const *Q, const int nq)
{
    __m512i step[2], cnt[2], i[2];
    __m512 u[2];
    for (int j = 0; j < nq; j++) {
        step[j] = _mm512_mask_blend_epi32(Q[j]->up, _mm512_set1_epi32(-1), _mm512_set1_epi32(1));
        cnt[j] = _mm512_abs_epi32(_mm512_sub_epi32(Q[j]->i_b, Q[j]->i_f));
        i[j] = Q[j]->i_f, u[j] = Q[j]->v;
    }
    /* pieces after the first, per lane; the loop runs for the most.  Where
     * cvr_pi_segment stops at T = 0 (an opaque piece) the lane goes on
     * adding 0 * (finite colour) and multiplying 0 by finite transmittances,
     * which changes no bit, and the loop's branch does not wait for T.
     * (The branch on a mask of the counts, not on their maximum: no
     * reduction in its way.) */
    for (__m512i it = _mm512_set1_epi32(1);; it = _mm512_add_epi32(it, _mm512_set1_epi32(1))) {
        __mmask16 go[2] = { 0, 0 };
        for (int j = 0; j < nq; j++) go[j] = Q[j]->multi & _mm512_cmpge_epi32_mask(cnt[j], it);
        if (!(go[0] | go[1])) break;
        for (int j = 0; j < nq; j++) {
            if (nq > 1 && !go[j]) continue;
            seg16_t *q = Q[j];
            const __mmask16 g = go[j], up = q->up;
            i[j] = _mm512_mask_add_epi32(i[j], g, i[j], step[j]);
            const __mmask16 last = g & _mm512_cmpeq_epi32_mask(i[j], q->i_b);
            __m512 vv = q->s_b;
            /* the piece's far boundary: start[i + 1] rising, start[i] falling
             * (one lookup), behind a branch: in 92% of LOX Post's calls every
             * lane's first piece after the first is its last, and the back
             * scalar is there before the permute could be */
            if (g & ~last)
                vv = _mm512_mask_blend_ps(last, pf_get(K, pi, PF_ST, _mm512_mask_add_epi32(i[j], up, i[j], _mm512_set1_epi32(1)), g & ~last), q->s_b);
            const __m512 Lp = _mm512_mul_ps(q->k, _mm512_abs_ps(_mm512_sub_ps(vv, u[j])));
            __m512 c[3], a0, a1, h;
            const __m512 t = piece16(K, pi, qt, i[j], u[j], vv, Lp, g, c, &a0, &a1, &h);
            for (int r = 0; r < 3; r++) q->C[r] = _mm512_mask_add_ps(q->C[r], g, q->C[r], _mm512_mul_ps(q->T, c[r]));
            q->T = _mm512_mask_mul_ps(q->T, g, q->T, t);
            q->tau = _mm512_mask_add_ps(q->tau, g, q->tau, h);
            u[j] = _mm512_mask_mov_ps(u[j], g & ~last, vv);
        }
    }
}

/* Both groups' lanes that cross pieces: the rest of the integral is the
 * costly part, and one lane in six of a group needs it (Blunt Fin; two in
 * five on LOX Post).  Why each group's in its own vector, both in one loop,
 * and not joined in one vector when they fit (two-source permutes a field
 * and back, one piece evaluation where side by side there are two): the
 * join's permutes stand between the first pieces and the rest, and the two
 * groups' independent chains side by side finish sooner (one-thread CPU
 * 0.975 LOX Post, 0.969 Blunt Fin against the join). */
static inline __attribute__((always_inline)) void segment16_rest2(const lane_consts_t *K, const cvr_preint_t *pi,
                                                                  const float *qt, seg16_t *A, seg16_t *B)
{
    if (A->multi && B->multi) {
        seg16_t *const AB[2] = { A, B };
        segment16_restn(K, pi, qt, AB, 2);
    } else {
        seg16_t *const one[1] = { A->multi ? A : B };
        segment16_restn(K, pi, qt, one, 1);
    }
}

/* The corners' (X, Y) of every active lane's cell, gathered one group
 * ahead of their use (the gathers' latency overlaps the other group's
 * step); F: the lanes the vector step may take. */
typedef struct lane_corners {
    __m512i   X[8], Y[8];
    __m512    Q[8], S[8];   /* the corners' depth terms (cvr_pvert_t.q) and scalars */
    __mmask16 F;
} lane_corners_t;

/* Why loads and a transpose, not gathers: a gather costs about a cycle per
 * element; the 32 bytes of a corner pair (i, i+1) are one load per lane,
 * and a pair's 16 loads become its 8 vectors (X, Y, q, s of both corners)
 * by 8 inserts, 8 128-bit shuffles and 16 in-lane unpacks (a 4x4 transpose
 * of dwords in each 128-bit chunk: no index vectors, no register copies
 * for destructive two-source permutes); the step picks the exit triangle's
 * q and s from them without gathering them again.  clip (rc->need_clip, a
 * constant at every call) also sends to the scalar step the lanes whose
 * cell has a corner behind the near plane (X == CVR_PV_INVALID): its clipped
 * triangles are cell_exit's, and so are rays starting at a cap (entry -1,
 * o_in 0, z0 0), which lie only in such cells (the near plane cuts them).
 * Why the test even where the float error bound, grown by that corner's
 * X, usually sends the lane there: next to the eye it does not. */
static inline __attribute__((always_inline)) void lanes_gather(const cvr_rctx_t *rc, const lanes_t *L,
                                                               __mmask16 act, lane_corners_t *C, const int clip)
{
    /* scalar steps: back in the cell of two steps ago, or the step bound */
    const __mmask16 s0 = _mm512_cmpeq_epi32_mask(L->base.v, L->prev2_base.v) |
                         _mm512_cmpge_epi32_mask(L->steps.v, _mm512_set1_epi32(rc->max_steps));
    C->F = act & (__mmask16)~s0;
    const cvr_pvert_t *pv = rc->pv;
    const int64_t poff[4] = { 0, rc->sj, rc->sk, rc->sk + rc->sj };   /* corners 0, 2, 4, 6 */
    /* the lanes' cells as byte offsets, once: a load is then one base +
     * index address (the compiler takes them from the vector into
     * registers; forced to be read back from memory they cost 2%) */
    int64_t off[NL] __attribute__((aligned(64)));
    _mm512_store_si512(off, _mm512_slli_epi64(_mm512_cvtepi32_epi64(_mm512_castsi512_si256(L->base.v)), 4));
    _mm512_store_si512(off + 8, _mm512_slli_epi64(_mm512_cvtepi32_epi64(_mm512_extracti64x4_epi64(L->base.v, 1)), 4));
    /* (GCC leaves this loop rolled, the four pairs' offsets read from
     * memory; unrolled, 0.98-0.99 of a render's CPU time) */
#pragma GCC unroll 4
    for (int j = 0; j < 4; j++) {
        const char *pj = (const char *)(pv + poff[j]);
        /* A[r] (B[r]), 128-bit chunk k: (X, Y, q, s) of the pair's corner
         * a (b) in lane 4k + r; from lanes r, r + 4 (E) and r + 8, r + 12 (G) */
        __m512i A[4], B[4];
        for (int r = 0; r < 4; r++) {
#define PAIR(l) _mm256_loadu_si256((const __m256i *)(pj + off[l]))
            const __m512i E = _mm512_inserti64x4(_mm512_castsi256_si512(PAIR(r)), PAIR(r + 4), 1);
            const __m512i G = _mm512_inserti64x4(_mm512_castsi256_si512(PAIR(r + 8)), PAIR(r + 12), 1);
#undef PAIR
            A[r] = _mm512_shuffle_i64x2(E, G, _MM_SHUFFLE(2, 0, 2, 0));
            B[r] = _mm512_shuffle_i64x2(E, G, _MM_SHUFFLE(3, 1, 3, 1));
        }
        for (int c = 0; c < 2; c++) {   /* per chunk: 4 lanes x (X, Y, q, s) -> (X, Y, q, s) x 4 lanes */
            const __m512i *W = c ? B : A;
            const __m512i t0 = _mm512_unpacklo_epi32(W[0], W[1]), t1 = _mm512_unpackhi_epi32(W[0], W[1]);
            const __m512i t2 = _mm512_unpacklo_epi32(W[2], W[3]), t3 = _mm512_unpackhi_epi32(W[2], W[3]);
            C->X[2 * j + c] = _mm512_unpacklo_epi64(t0, t2), C->Y[2 * j + c] = _mm512_unpackhi_epi64(t0, t2);
            C->Q[2 * j + c] = _mm512_castsi512_ps(_mm512_unpacklo_epi64(t1, t3));
            C->S[2 * j + c] = _mm512_castsi512_ps(_mm512_unpackhi_epi64(t1, t3));
        }
    }
    if (clip) {
        const __m512i inv = _mm512_set1_epi32(CVR_PV_INVALID);
        __mmask16 behind = 0;
        for (int c = 0; c < 8; c++) behind |= _mm512_cmpeq_epi32_mask(C->X[c], inv);
        C->F &= (__mmask16)~behind;
    }
}

/* A group's step between its two halves: the exit found, the segment's
 * integral begun. */
typedef struct lane_pend {
    seg16_t   Q;
    __m512    z, s;       /* exit depth and scalar */
    __m512i   t, ib;      /* exit triangle, piece of s */
    __m512    lit, spec;  /* shading: the segment's lighting (cvr_seg_t) */
    __mmask16 G, seg, slow;
} lane_pend_t;

/* ---- shading, 16 lanes ---------------------------------------------------
 * crossing_grad and light_factors for the lanes in G, operation for
 * operation: the exit crossing's gradient (the exit triangle's corners'
 * gradients, weighted in double by the crossing's perspective-correct
 * barycentric weights), the segment's normal as the mean of its ends'
 * (the sum: only its direction counts), the headlight factors.  The
 * corners' gradients are gathered: 9 per lane, one crossing a step. */
static inline __attribute__((always_inline)) void lanes_shade(const cvr_rctx_t *rc, lanes_t *L,
                                                              const lane_consts_t *K, __mmask16 G, __m512i t,
                                                              const __m512i X[3], const __m512i Y[3],
                                                              const __m512 q[3], int parallel, lane_pend_t *P)
{
    __m512 g[3];   /* the gradient at the exit, x y z */
    {
        __m512 gc[3][3];   /* corner k, component c */
        for (int k = 0; k < 3; k++) {
            const __m512i v = _mm512_add_epi32(L->base.v, _mm512_permutexvar_epi32(t, K->tvoff[k]));
            const __m512i i3 = _mm512_add_epi32(v, _mm512_add_epi32(v, v));
            for (int c = 0; c < 3; c++)
                gc[k][c] = _mm512_mask_i32gather_ps(_mm512_setzero_ps(), G,
                                                    _mm512_add_epi32(i3, _mm512_set1_epi32(c)), rc->grad, 4);
        }
        __m256 gh[2][3];
        for (int h = 0; h < 2; h++) {
#define HALF_PS(x) _mm512_cvtps_pd(h ? _mm512_extractf32x8_ps(x, 1) : _mm512_castps512_ps256(x))
#define HALF_EPI(x) _mm512_cvtepi32_pd(h ? _mm512_extracti64x4_epi64(x, 1) : _mm512_castsi512_si256(x))
            __m512d dx[3], dy[3], w[3];
            for (int k = 0; k < 3; k++) {
                dx[k] = HALF_EPI(_mm512_sub_epi32(X[k], L->px.v));
                dy[k] = HALF_EPI(_mm512_sub_epi32(Y[k], L->py.v));
            }
            /* weight of corner k: |edge function of the opposite edge| (times its 1/depth) */
            for (int k = 0; k < 3; k++) {
                const int a = (k + 1) % 3, b = (k + 2) % 3;
                w[k] = _mm512_abs_pd(_mm512_sub_pd(_mm512_mul_pd(dx[a], dy[b]), _mm512_mul_pd(dy[a], dx[b])));
                if (!parallel) w[k] = _mm512_mul_pd(w[k], HALF_PS(q[k]));
            }
            __m512d sw = _mm512_add_pd(_mm512_add_pd(w[0], w[1]), w[2]);
            const __mmask8 deg = (__mmask8)~_mm512_cmp_pd_mask(sw, _mm512_setzero_pd(), _CMP_GT_OQ);
            for (int k = 0; k < 3; k++) w[k] = _mm512_mask_mov_pd(w[k], deg, _mm512_set1_pd(1.0));
            sw = _mm512_mask_mov_pd(sw, deg, _mm512_set1_pd(3.0));
            for (int c = 0; c < 3; c++) {
                const __m512d num = _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(w[0], HALF_PS(gc[0][c])),
                                                                _mm512_mul_pd(w[1], HALF_PS(gc[1][c]))),
                                                  _mm512_mul_pd(w[2], HALF_PS(gc[2][c])));
                gh[h][c] = _mm512_cvtpd_ps(_mm512_div_pd(num, sw));
            }
#undef HALF_PS
#undef HALF_EPI
        }
        for (int c = 0; c < 3; c++) g[c] = _mm512_insertf32x8(_mm512_castps256_ps512(gh[0][c]), gh[1][c], 1);
    }
    const __m512 nx = _mm512_add_ps(L->gx.v, g[0]), ny = _mm512_add_ps(L->gy.v, g[1]), nz = _mm512_add_ps(L->gz.v, g[2]);
    L->gx.v = _mm512_mask_mov_ps(L->gx.v, G, g[0]);
    L->gy.v = _mm512_mask_mov_ps(L->gy.v, G, g[1]);
    L->gz.v = _mm512_mask_mov_ps(L->gz.v, G, g[2]);
    /* light_factors */
    const __m512 n2 = _mm512_add_ps(_mm512_add_ps(_mm512_mul_ps(nx, nx), _mm512_mul_ps(ny, ny)), _mm512_mul_ps(nz, nz));
    const __m512 dot = _mm512_add_ps(_mm512_add_ps(_mm512_mul_ps(nx, _mm512_set1_ps(K->light[0])),
                                                   _mm512_mul_ps(ny, _mm512_set1_ps(K->light[1]))),
                                     _mm512_mul_ps(nz, _mm512_set1_ps(K->light[2])));
    const __m512 one = _mm512_set1_ps(1.0f);
    __m512 nl = _mm512_mask_div_ps(one, _mm512_cmp_ps_mask(n2, _mm512_set1_ps(1e-30f), _CMP_GT_OQ),
                                   _mm512_abs_ps(dot), _mm512_sqrt_ps(n2));
    nl = _mm512_mask_mov_ps(nl, _mm512_cmp_ps_mask(nl, one, _CMP_GT_OQ), one);
    P->lit = _mm512_add_ps(_mm512_set1_ps(K->ka), _mm512_mul_ps(_mm512_set1_ps(K->kd), nl));
    __mmask16 rest = G;
    __m512 pw = _mm512_setzero_ps();
    if (CVR_LIKELY(K->powf16)) pw = cvr_powf16(nl, K->kp, G, &rest);
    if (CVR_UNLIKELY(rest)) {   /* nl NaN, a zero power; or another libm */
        v16f_t x, r;
        x.v = nl, r.v = pw;
        for (unsigned m = rest; m; m &= m - 1) r.f[__builtin_ctz(m)] = powf(x.f[__builtin_ctz(m)], K->kp);
        pw = r.v;
    }
    P->spec = _mm512_mul_ps(_mm512_set1_ps(K->ks), pw);
}

/* Per lane, the value of pick tree P (n nodes, cell.h) for the lane's exit
 * triangle, from the masks m[j] of the lanes whose exit is in
 * CVR_PICK_SET[j] and the leaves v (corners or edge functions). */
static inline __attribute__((always_inline)) __m512 tree_pick(const cvr_pick_node_t *P, int n,
                                                              const __mmask16 m[CVR_PICK_NSETS], const __m512 *v)
{
    __m512 x[CVR_PICK_MAXN];
#pragma GCC unroll 10
    for (int i = 0; i < n; i++) {
        const __m512 a = P[i].a < CVR_PICK_NODE ? v[P[i].a] : x[P[i].a - CVR_PICK_NODE];
        const __m512 b = P[i].b < CVR_PICK_NODE ? v[P[i].b] : x[P[i].b - CVR_PICK_NODE];
        x[i] = _mm512_mask_blend_ps(m[P[i].set], a, b);
    }
    return x[n - 1];
}

/* The first half of a step of every active lane (act), from its gathered
 * corners C: the exit (the lanes the vector test decides, P->G; the others
 * need a scalar step, P->slow), and for the lanes with a segment (P->seg,
 * length > 0, from L->sin to the exit scalar) its integral's first piece. */
static inline __attribute__((always_inline)) void lanes_step(tile_ctx_t *tc, lanes_t *L, const lane_consts_t *K,
                                                             const lane_corners_t *C, __mmask16 act,
                                                             int parallel, int shade, lane_pend_t *P)
{
    const __mmask16 F = C->F, s0 = act & (__mmask16)~F;
    /* corners relative to the pixel centres, and the per-lane float bound
     * 2^-20 max_c(|dx|+|dy|)^2 of cell_corners */
    __m512 fx[8], fy[8], n1[8];
    for (int c = 0; c < 8; c++) {
        fx[c] = _mm512_cvtepi32_ps(_mm512_sub_epi32(C->X[c], L->px.v));
        fy[c] = _mm512_cvtepi32_ps(_mm512_sub_epi32(C->Y[c], L->py.v));
        n1[c] = _mm512_add_ps(_mm512_abs_ps(fx[c]), _mm512_abs_ps(fy[c]));
    }
    /* (reductions as trees: short dependency chains) */
    for (int w = 4; w > 0; w >>= 1)
        for (int c = 0; c < w; c++) n1[c] = _mm512_max_ps(n1[c], n1[c + w]);
    const __m512 S = _mm512_mul_ps(_mm512_mul_ps(n1[0], n1[0]), _mm512_set1_ps(0x1p-20f));
    /* the 18 edge functions and the smallest |E|; lanes entered with o_in
     * = -1 negate their x first, which negates every E exactly (rounding
     * is symmetric) and so flips o2d: their exits then have the signs of
     * the others' */
    const __mmask16 oneg = _mm512_test_epi32_mask(L->oneg.v, L->oneg.v);
    for (int c = 0; c < 8; c++) fx[c] = _mm512_mask_xor_ps(fx[c], oneg, fx[c], _mm512_set1_ps(-0.0f));
    __m512 Ev[18];
    __m512 em3[3] = { _mm512_set1_ps(INFINITY), _mm512_set1_ps(INFINITY), _mm512_set1_ps(INFINITY) };
    for (int e = 0; e < 18; e++) {
        const int a = CVR_EDGE[e][0], b = CVR_EDGE[e][1];
        Ev[e] = _mm512_fmsub_ps(fx[a], fy[b], _mm512_mul_ps(fy[a], fx[b]));
        em3[e % 3] = _mm512_range_ps(em3[e % 3], Ev[e], 0x0a);   /* min(|.|, |.|) */
    }
    const __m512 emin = _mm512_range_ps(_mm512_range_ps(em3[0], em3[1], 0x0a), em3[2], 0x0a);
    /* the lanes of F whose every E is safely away from zero (not emin <= S) */
    const __mmask16 sure = _mm512_mask_cmp_ps_mask(F, emin, S, _CMP_NLE_UQ);
    /* triangles of exit orientation, less the entry: exactly one is the
     * common case.  A triangle is hit when its three edges have the signs
     * of its exit pattern (CVR_TRI_EPOS, CVR_TRI_OUTWARD): one ternary
     * logic of the three E on their sign bits, whose truth table is 0 only
     * at the wanted signs (a lane whose E may be 0 is unsure, so the sign
     * bit is the sign); the tables' derivation is checked by the images
     * matching the scalar walk's (test_render).  Its sign spread over the
     * lane (shift) selects bit t into the lane's hit set by one more
     * ternary logic (no mask register and no masked or, whose merge GCC
     * does with register copies). */
    __m512i hw2[2] = { _mm512_setzero_si512(), _mm512_setzero_si512() };
#define TRI_HIT(t, imm)                                                                                          \
    do {                                                                                                         \
        const __m512i d = _mm512_ternarylogic_epi32(_mm512_castps_si512(Ev[CVR_TRI_EDGE[t][0]]),                 \
                                                    _mm512_castps_si512(Ev[CVR_TRI_EDGE[t][1]]),                 \
                                                    _mm512_castps_si512(Ev[CVR_TRI_EDGE[t][2]]), imm);           \
        hw2[t & 1] = _mm512_ternarylogic_epi32(hw2[t & 1], _mm512_srai_epi32(d, 31), K->tbit[t], 0xf2);          \
    } while (0)
    TRI_HIT(0, 0xfd); TRI_HIT(1, 0xf7); TRI_HIT(2, 0xbf); TRI_HIT(3, 0xef); TRI_HIT(4, 0xbf); TRI_HIT(5, 0xef);
    TRI_HIT(6, 0xfd); TRI_HIT(7, 0xf7); TRI_HIT(8, 0xfd); TRI_HIT(9, 0xf7); TRI_HIT(10, 0xbf); TRI_HIT(11, 0xef);
#undef TRI_HIT
    __m512i hw = _mm512_or_si512(hw2[0], hw2[1]);
    hw = _mm512_andnot_si512(_mm512_sllv_epi32(_mm512_set1_epi32(1), L->entry.v), hw);
    /* exactly one hit: hw != 0 and hw & (hw - 1) == 0 (masked tests: G
     * stays in mask registers) */
    const __mmask16 G = _mm512_mask_testn_epi32_mask(_mm512_mask_test_epi32_mask(sure, hw, hw), hw,
                                                     _mm512_sub_epi32(hw, _mm512_set1_epi32(1)));
    P->slow = s0 | (F & (__mmask16)~G);
    const __m512i t = _mm512_sub_epi32(_mm512_set1_epi32(31), _mm512_lzcnt_epi32(hw));
    /* depth and scalar at the exit, as cvr_interp: the exit triangle's
     * corners and weights picked per lane by blend trees (cell.h) whose
     * masks test hw itself (one bit, t's, in every lane of G), so the picks
     * need not wait for t (and E never goes to memory) */
    __mmask16 pm[CVR_PICK_NSETS];
    for (int j = 0; j < CVR_PICK_NSETS; j++) pm[j] = _mm512_test_epi32_mask(hw, K->pickset[j]);
    __m512 q[3], sc[3], l[3];
    __m512i cx[3], cy[3];   /* shading: the corners' X, Y */
#pragma GCC unroll 3
    for (int k = 0; k < 3; k++) {
        q[k] = tree_pick(CVR_PICK_CORNER[k], CVR_PICK_CORNER_N[k], pm, C->Q);
        sc[k] = tree_pick(CVR_PICK_CORNER[k], CVR_PICK_CORNER_N[k], pm, C->S);
        if (shade) {   /* (blends select bits: the same for integers) */
            cx[k] = _mm512_castps_si512(tree_pick(CVR_PICK_CORNER[k], CVR_PICK_CORNER_N[k], pm, (const __m512 *)C->X));
            cy[k] = _mm512_castps_si512(tree_pick(CVR_PICK_CORNER[k], CVR_PICK_CORNER_N[k], pm, (const __m512 *)C->Y));
        }
        l[k] = tree_pick(CVR_PICK_WEIGHT[k], CVR_PICK_WEIGHT_N[k], pm, Ev);
    }
    for (int k = 0; k < 3; k++) l[k] = _mm512_abs_ps(l[k]);
    __m512 z, s;
    if (parallel) {
        const __m512 inv = _mm512_div_ps(_mm512_set1_ps(1.0f), _mm512_add_ps(_mm512_add_ps(l[0], l[1]), l[2]));
        s = _mm512_mul_ps(_mm512_add_ps(_mm512_add_ps(_mm512_mul_ps(l[0], sc[0]), _mm512_mul_ps(l[1], sc[1])),
                                        _mm512_mul_ps(l[2], sc[2])), inv);
        z = _mm512_mul_ps(_mm512_add_ps(_mm512_add_ps(_mm512_mul_ps(l[0], q[0]), _mm512_mul_ps(l[1], q[1])),
                                        _mm512_mul_ps(l[2], q[2])), inv);
    } else {
        const __m512 w0 = _mm512_mul_ps(l[0], q[0]), w1 = _mm512_mul_ps(l[1], q[1]), w2 = _mm512_mul_ps(l[2], q[2]);
        const __m512 inv = _mm512_div_ps(_mm512_set1_ps(1.0f), _mm512_add_ps(_mm512_add_ps(w0, w1), w2));
        s = _mm512_mul_ps(_mm512_add_ps(_mm512_add_ps(_mm512_mul_ps(w0, sc[0]), _mm512_mul_ps(w1, sc[1])),
                                        _mm512_mul_ps(w2, sc[2])), inv);
        z = _mm512_mul_ps(_mm512_add_ps(_mm512_add_ps(l[0], l[1]), l[2]), inv);
    }
    const __m512 zin = L->zin.v;
    const __m512 zlo = _mm512_sub_ps(zin, _mm512_mul_ps(K->one_m6, _mm512_abs_ps(zin)));
    z = _mm512_mask_blend_ps(_mm512_cmp_ps_mask(z, zlo, _CMP_GE_OQ), zin, z);   /* a hair behind: zero length */
    const __m512 len = _mm512_mul_ps(_mm512_sub_ps(z, zin), L->kray.v);
    const __mmask16 seg = G & _mm512_cmp_ps_mask(len, _mm512_setzero_ps(), _CMP_GT_OQ);
    const cvr_preint_t *pi = &tc->rc->tf->pi;
    __m512 b1;
    P->ib = pi_next16(K, pi, L->pin.v, s, G, &b1);
    P->Q.multi = 0;
    if (shade && G) lanes_shade(tc->rc, L, K, G, t, cx, cy, q, parallel, P);
    if (seg) segment16(K, pi, tc->qt, L->pin.v, P->ib, L->sin.v, s, len, b1, seg, &P->Q);
    P->z = z, P->s = s, P->t = t, P->G = G, P->seg = seg;
}

/* Runs (multi-block): the lanes in m close their open run before this
 * step's segment (it would raise the run's optical depth above
 * run_split), as run_segment does for one ray: the accumulator becomes a
 * run [run_z0, zin], and the next run opens at zin (the segment's start). */
static __attribute__((noinline)) void lanes_split(tile_ctx_t *tc, lanes_t *L, __mmask16 m)
{
    for (; m; m &= m - 1) {
        const int l = __builtin_ctz(m);
        walk_t *w = &L->walks[l];
        lane_walk(tc, L, l);
        float a[4] = { L->ar.f[l], L->ag.f[l], L->ab.f[l], L->aT.f[l] };
        cvr_run_close_acc(tc->rc, tc->ws, (uint32_t)w->pix, w->run_z0, L->zin.f[l], a);
        L->ar.f[l] = a[0], L->ag.f[l] = a[1], L->ab.f[l] = a[2], L->aT.f[l] = a[3];
        w->run_z0 = L->zin.f[l], L->rtau.f[l] = 0.0f;
    }
}

/* The second half: the segments composited into the lanes' accumulators
 * (as cvr_compose_segs, after segment16_rest2) and their optical depth
 * added to L->tau, as seg_record does for one ray; the exit face crossed.
 * Returns the masks of lanes that leave the grid (*leave, with their exit
 * depth in P->z) or are finished (*done). */
static inline __attribute__((always_inline)) void lanes_finish(tile_ctx_t *tc, lanes_t *L, const lane_consts_t *K,
                                                               const lane_pend_t *P, int shade, const int runs,
                                                               __mmask16 *leave, __mmask16 *done)
{
    const cvr_rctx_t *rc = tc->rc;
    const __mmask16 G = P->G, seg = P->seg;
    const __m512 z = P->z, s = P->s;
    const __m512i t = P->t, base = L->base.v, steps = L->steps.v;
    if (runs && seg) {   /* run_segment, before the segment joins the run */
        const __m512 rt = _mm512_add_ps(L->rtau.v, P->Q.tau);
        const __mmask16 split = seg & L->ropen & _mm512_cmp_ps_mask(rt, _mm512_set1_ps(rc->run_split), _CMP_GT_OQ);
        if (CVR_UNLIKELY(split)) lanes_split(tc, L, split);
        L->rtau.v = _mm512_mask_add_ps(L->rtau.v, seg, L->rtau.v, P->Q.tau);
        L->ropen |= seg;
    }
    if (seg) {
        /* cvr_compose_segs: C += T_acc C_s, T_acc *= T_s while T_acc > 1 - early_termination */
        const __m512 aT = L->aT.v;
        const __mmask16 live = seg & _mm512_cmp_ps_mask(aT, _mm512_set1_ps(1.0f - rc->et), _CMP_GT_OQ);
        __m512 c[3] = { P->Q.C[0], P->Q.C[1], P->Q.C[2] };
        if (shade) {   /* lit colour c lit + spec (1 - T), as cvr_compose_segs */
            const __m512 sp = _mm512_mul_ps(P->spec, _mm512_sub_ps(_mm512_set1_ps(1.0f), P->Q.T));
            for (int k = 0; k < 3; k++) c[k] = _mm512_add_ps(_mm512_mul_ps(c[k], P->lit), sp);
        }
        L->ar.v = _mm512_mask_add_ps(L->ar.v, live, L->ar.v, _mm512_mul_ps(aT, c[0]));
        L->ag.v = _mm512_mask_add_ps(L->ag.v, live, L->ag.v, _mm512_mul_ps(aT, c[1]));
        L->ab.v = _mm512_mask_add_ps(L->ab.v, live, L->ab.v, _mm512_mul_ps(aT, c[2]));
        L->aT.v = _mm512_mask_mul_ps(aT, live, aT, P->Q.T);
        L->tau.v = _mm512_mask_add_ps(L->tau.v, seg, L->tau.v, P->Q.tau);
    }
    L->pin.v = _mm512_mask_mov_epi32(L->pin.v, G, P->ib);
    const __m512 tau = L->tau.v;
    L->steps.v = _mm512_mask_add_epi32(steps, G, steps, _mm512_set1_epi32(1));
    tc->cells += (uint64_t)__builtin_popcount(G);
    const __mmask16 fin = seg & _mm512_cmp_ps_mask(tau, K->tau_max, _CMP_GE_OQ);
    /* cross the exit face */
    const __mmask16 go = G & (__mmask16)~fin;
    const __m512i f = _mm512_srli_epi32(t, 1);
    const __m512i nb = _mm512_add_epi32(base, _mm512_permutexvar_epi32(f, K->fstride));
    /* out of the grid: the exit face's axis field is the boundary's (the
     * first cell, or the last); else one add moves to the neighbour (its
     * field stays inside the axis: no carry) */
    const __m512i cp = L->cpos.v;
    __mmask16 out = _mm512_mask_testn_epi32_mask(go, _mm512_xor_si512(cp, _mm512_permutexvar_epi32(f, K->cbound)),
                                                 _mm512_permutexvar_epi32(f, K->cmask));
    const __m512i ncp = _mm512_add_epi32(cp, _mm512_permutexvar_epi32(f, K->cdelta));
    if (CVR_UNLIKELY(rc->blank != NULL)) {
        int32_t nbv[NL];
        _mm512_storeu_si512(nbv, nb);
        for (unsigned m = go & (__mmask16)~out; m; m &= m - 1) {
            const int k = __builtin_ctz(m);
            if (!cvr_cell_live(rc, nbv[k])) out |= (__mmask16)(1u << k);
        }
    }
    const __mmask16 cont = go & (__mmask16)~out;
    L->prev2_base.v = _mm512_mask_mov_epi32(L->prev2_base.v, cont, L->prev_base.v);
    L->prev2_exit.v = _mm512_mask_xor_epi32(L->prev2_exit.v, cont, L->entry.v, _mm512_set1_epi32(2));
    L->prev_base.v = _mm512_mask_mov_epi32(L->prev_base.v, cont, base);
    L->base.v = _mm512_mask_mov_epi32(base, cont, nb);
    L->cpos.v = _mm512_mask_mov_epi32(cp, cont, ncp);
    L->entry.v = _mm512_mask_xor_epi32(L->entry.v, cont, t, _mm512_set1_epi32(2));   /* ((f ^ 1) << 1) | (t & 1) */
    L->zin.v = _mm512_mask_mov_ps(L->zin.v, cont, z);
    L->sin.v = _mm512_mask_mov_ps(L->sin.v, cont, s);
    *leave = out;
    *done = fin;
}

/* Two groups of 16 lanes, stepped side by side: each group's corner
 * gathers are issued well before its step (the other group's work
 * between hides their latency), and the two groups' segments that cross
 * transfer-function pieces are finished together. */
typedef struct lane_group {
    lanes_t        L;
    lane_corners_t C;
    lane_pend_t    P;
    __mmask16      act;
} lane_group_t;

/* The lanes of group g that need a scalar step (slow), leave the grid at
 * depth P->z (leave) or are finished (done): the scalar walk, then each
 * goes on or takes the tile's next ray. */
static void lanes_events(tile_ctx_t *tc, lane_group_t *g, __mmask16 slow, __mmask16 leave, __mmask16 done,
                         int *next, int x0, int y0, int w, int npix)
{
    lanes_t *L = &g->L;
    const int runs = tc->rc->runs;
    for (unsigned m = slow; m; m &= m - 1) {
        const int l = __builtin_ctz(m);
        lane_spill(tc->rc, L, l);
        const int alive = CVR_UNLIKELY(runs) ? walk_step(tc, &L->walks[l], 1) : walk_step(tc, &L->walks[l], 0);
        lane_next(tc, L, l, alive, &g->act, next, x0, y0, w, npix);
    }
    if (leave) {
        const cvr_rctx_t *rc = tc->rc;
        v16f_t z;
        v16i_t t;
        z.v = g->P.z, t.v = g->P.t;
        for (unsigned m = leave; m; m &= m - 1) {
            const int l = __builtin_ctz(m);
            walk_t *wk = &L->walks[l];
            lane_spill(rc, L, l);
            if (CVR_UNLIKELY(rc->nsurf)) {   /* an opaque surface ends the ray (as walk_advance) */
                const cvr_surface_t *sf = surface_at(rc, wk->pos, t.i[l] >> 1);
                if (sf) {
                    emit_surface(tc, wk, sf, wk->base, t.i[l], z.f[l]);
                    lane_next(tc, L, l, 0, &g->act, next, x0, y0, w, npix);
                    continue;
                }
            }
            wk->zcur = z.f[l];
            if (CVR_UNLIKELY(runs)) run_close(tc, wk, z.f[l]);
            lane_next(tc, L, l, walk_enter(tc, wk), &g->act, next, x0, y0, w, npix);
        }
    }
    for (unsigned m = done; m; m &= m - 1) {
        const int l = __builtin_ctz(m);
        lane_spill(tc->rc, L, l);
        if (CVR_UNLIKELY(runs)) {   /* early termination: the run ends at the exit (as walk_advance) */
            v16f_t z;
            z.v = g->P.z;
            run_close(tc, &L->walks[l], z.f[l]);
        }
        lane_next(tc, L, l, 0, &g->act, next, x0, y0, w, npix);
    }
}

/* ---- ray starts, sixteen at a time ------------------------------------------
 * Where the render has no opaque surfaces or near-plane clipping, a
 * lane's next ray does not go through walk_begin / walk_enter /
 * lane_fill: the tile's next pixels with bucket entries are found by
 * vector compares of pix_start, 16 pixels a compare, and the start of up
 * to 64 of their rays - the first entry's cell, (i, j, k), triangle,
 * orientation, depth, scalar and piece, the pixel's length per unit depth
 * - computed in vector form (lanes_starts); lanes_start hands them to the
 * lanes that need a ray.  Every value is the one the scalar start
 * computes: the first entry is always taken (the ray is at -inf), the
 * length per depth is cvr_view_ray_scale's double sqrt of the same terms
 * rounded once, (i, j, k) are the exact integer quotients (quot_pd), the
 * piece is cvr_pi_find's (pi_find16).  The
 * ray's walk_t is set up only if the lane needs scalar work on it
 * (lane_walk): most rays leave the grid or stop without any, and a
 * finished ray's pixel takes the lanes' accumulator directly. */

/* Starts are found and computed NS at a time (four vectors): the chain of
 * one vector's start (pix_start, the entry gather, the piece search, the
 * cell's quotients) is latency, and four independent ones overlap. */
#define NS 64

typedef struct lane_starts {
    /* lanes 0..n-1 of each array; NL more of room, for the 16-wide
     * stores of the scan and the loads of lanes_start at any used < n */
    int32_t  pix[NS + NL], px[NS + NL], py[NS + NL], base[NS + NL], cpos[NS + NL];
    int32_t  entry[NS + NL], oneg[NS + NL], pin[NS + NL];
    float    kray[NS + NL], zin[NS + NL], sin[NS + NL], gx[NS + NL], gy[NS + NL], gz[NS + NL];
    uint32_t pa[NS + NL], pb[NS + NL];   /* the scan's: the pixels' pix_start and the next's */
    uint64_t more;       /* rays with bucket entries after the first */
    cpos_layout_t cl;    /* cpos's fields */
    int      n, used;    /* starts held (0..n-1), handed out */
} lane_starts_t;

_Static_assert(sizeof(cvr_bentry_t) == 16 && offsetof(cvr_bentry_t, s) == 4 && offsetof(cvr_bentry_t, base) == 8 &&
                   offsetof(cvr_bentry_t, local) == 12 && offsetof(cvr_bentry_t, o_in) == 13,
               "lanes_starts reads an entry as (z, s) and (base, local | o_in << 8 | pix << 16)");

/* floor(n / d) of integers 0 <= n < 2^31, 1 <= d < 2^31 held as doubles
 * (exact), by the reciprocal rd = 1 / d: n rd is within n / d 2^-52 of
 * n / d, less than 1 / d, so its truncation is the quotient or one less;
 * the remainder (exact) says which.  *r gets n - d floor(n / d). */
static inline __attribute__((always_inline)) __m512d quot_pd(__m512d n, __m512d d, __m512d rd, __m512d *r)
{
    __m512d q = _mm512_roundscale_pd(_mm512_mul_pd(n, rd), _MM_FROUND_TO_ZERO | _MM_FROUND_NO_EXC);
    __m512d rem = _mm512_sub_pd(n, _mm512_mul_pd(q, d));
    const __mmask8 up = _mm512_cmp_pd_mask(rem, d, _CMP_GE_OQ);
    q = _mm512_mask_add_pd(q, up, q, _mm512_set1_pd(1.0));
    *r = _mm512_mask_sub_pd(rem, up, rem, d);
    return q;
}

/* The starts of the rays of lanes 16c..16c+15 of S (lanes in m): their
 * pixels and first entries are in S->pix, S->pa, S->pb. */
static inline __attribute__((always_inline)) void starts_chunk(tile_ctx_t *tc, const lane_consts_t *K,
                                                               lane_starts_t *S, int c, __mmask16 m, int x0, int y0,
                                                               int tw, int shade)
{
    const cvr_rctx_t *rc = tc->rc;
    const int o = NL * c;
    const __m512i p = _mm512_load_si512(S->pix + o), pa = _mm512_load_si512(S->pa + o);
    const __m512i pb = _mm512_load_si512(S->pb + o);
    const __m512i zero = _mm512_setzero_si512();
    S->more |= (uint64_t)_mm512_mask_cmpgt_epi32_mask(m, _mm512_sub_epi32(pb, pa), _mm512_set1_epi32(1)) << o;
    /* the first entry: (z, s) and (base, word 3), qwords 2a and 2a + 1 */
    __m512 zin, sin, bf, wf;
    const __m512i a2 = _mm512_add_epi32(pa, pa);
    lane_pair(tc->ws->sorted, a2, 8, m, &zin, &sin);
    lane_pair((const char *)tc->ws->sorted + 8, a2, 8, m, &bf, &wf);
    const __m512i base = _mm512_castps_si512(bf), w3 = _mm512_castps_si512(wf);
    _mm512_store_ps(S->zin + o, zin), _mm512_store_ps(S->sin + o, sin);
    _mm512_store_si512(S->base + o, base);
    _mm512_store_si512(S->entry + o, _mm512_and_si512(w3, _mm512_set1_epi32(0xff)));
    const __m512i o_in = _mm512_srai_epi32(_mm512_slli_epi32(w3, 16), 24);
    _mm512_store_si512(S->oneg + o, _mm512_maskz_mov_epi32(_mm512_cmplt_epi32_mask(o_in, zero), _mm512_set1_epi32(0x3ffff)));
    _mm512_store_si512(S->pin + o, pi_find16(K, &rc->tf->pi, sin, m));
    /* the cell's (i, j, k): walk_enter's quotients; the pixel's row in the tile */
    const __m512d ni = _mm512_set1_pd(rc->ni), nj = _mm512_set1_pd(rc->nj);
    const __m512d rni = _mm512_set1_pd(1.0 / rc->ni), rnj = _mm512_set1_pd(1.0 / rc->nj);
    const __m512d twd = _mm512_set1_pd(tw), rtw = _mm512_set1_pd(1.0 / tw);
    __m256i ci[2], cj[2], ck[2], yq[2];
    for (int h = 0; h < 2; h++) {
        const __m256i bh = h ? _mm512_extracti64x4_epi64(base, 1) : _mm512_castsi512_si256(base);
        const __m256i ph = h ? _mm512_extracti64x4_epi64(p, 1) : _mm512_castsi512_si256(p);
        const __m512d bd = _mm512_cvtepu32_pd(bh);
        __m512d ri, rj, ry;
        const __m512d q1 = quot_pd(bd, ni, rni, &ri);   /* base / ni: (j, k) as j + k nj */
        ck[h] = _mm512_cvtpd_epi32(quot_pd(q1, nj, rnj, &rj));
        ci[h] = _mm512_cvtpd_epi32(ri), cj[h] = _mm512_cvtpd_epi32(rj);
        yq[h] = _mm512_cvtpd_epi32(quot_pd(_mm512_cvtepi32_pd(ph), twd, rtw, &ry));
    }
#define JOIN(x) _mm512_inserti64x4(_mm512_castsi256_si512(x[0]), x[1], 1)
    const cpos_layout_t *cl = &S->cl;
    _mm512_store_si512(S->cpos + o, _mm512_or_si512(_mm512_or_si512(JOIN(ci), _mm512_sll_epi32(JOIN(cj), _mm_cvtsi32_si128(cl->sh[1]))),
                                                    _mm512_sll_epi32(JOIN(ck), _mm_cvtsi32_si128(cl->sh[2]))));
    const __m512i yt = JOIN(yq);
#undef JOIN
    const __m512i x = _mm512_add_epi32(_mm512_set1_epi32(x0), _mm512_sub_epi32(p, _mm512_mullo_epi32(yt, _mm512_set1_epi32(tw))));
    const __m512i y = _mm512_add_epi32(_mm512_set1_epi32(y0), yt);
    const __m128i sb = _mm_cvtsi32_si128(rc->view.sub_bits);
    _mm512_store_si512(S->px + o, _mm512_sll_epi32(x, sb)), _mm512_store_si512(S->py + o, _mm512_sll_epi32(y, sb));
    /* the length per unit depth: cvr_view_ray_scale */
    if (rc->view.parallel) {
        _mm512_store_ps(S->kray + o, _mm512_set1_ps(1.0f));
    } else if (rc->view.ray_a2) {
        __m256 kh[2];
        for (int h = 0; h < 2; h++) {
            const __m256i xh = h ? _mm512_extracti64x4_epi64(x, 1) : _mm512_castsi512_si256(x);
            const __m256i yh = h ? _mm512_extracti64x4_epi64(y, 1) : _mm512_castsi512_si256(y);
            const __mmask8 mh = (__mmask8)(m >> (8 * h));
            const __m512d ta = _mm512_mask_i32gather_pd(_mm512_setzero_pd(), mh, xh, rc->view.ray_a2, 8);
            const __m512d tb = _mm512_mask_i32gather_pd(_mm512_setzero_pd(), mh, yh, rc->view.ray_b2, 8);
            kh[h] = _mm512_cvtpd_ps(_mm512_sqrt_pd(_mm512_add_pd(_mm512_add_pd(_mm512_set1_pd(1.0), ta), tb)));
        }
        _mm512_store_ps(S->kray + o, _mm512_insertf32x8(_mm512_castps256_ps512(kh[0]), kh[1], 1));
    } else {
        v16i_t xv, yv;
        xv.v = x, yv.v = y;
        for (unsigned q = m; q; q &= q - 1) {
            const int l = __builtin_ctz(q);
            S->kray[o + l] = (float)cvr_view_ray_scale(&rc->view, xv.i[l], yv.i[l]);
        }
    }
    if (shade)   /* the field's gradient where the ray enters (walk_enter) */
        for (unsigned q = m; q; q &= q - 1) {
            const int l = o + __builtin_ctz(q);
            const ray_t ry = ray_at(rc, S->px[l], S->py[l], 0, 0);
            float g[3];
            crossing_grad(rc, &ry, S->base[l], S->entry[l], g);
            S->gx[l] = g[0], S->gy[l] = g[1], S->gz[l] = g[2];
        }
}

/* The next (up to) NS rays of the tile from pixel *next on, into S (S->n
 * of them; 0: none left); *next moves past the last one. */
static __attribute__((noinline)) void lanes_starts(tile_ctx_t *tc, const lane_consts_t *K, lane_starts_t *S,
                                                   int *next, int x0, int y0, int tw, int npix, int shade)
{
    const uint32_t *ps = tc->ws->pix_start;
    const __m512i iota = _mm512_load_si512(IOTA32);
    int n = 0, q = *next;
    while (n < NS && q < npix) {   /* pixels with entries: pix_start[p] != pix_start[p + 1] */
        const __mmask16 in = (__mmask16)(npix - q >= NL ? 0xffffu : (1u << (npix - q)) - 1);
        const __m512i a = _mm512_maskz_loadu_epi32(in, ps + q), b = _mm512_maskz_loadu_epi32(in, ps + q + 1);
        const __mmask16 hit = _mm512_mask_cmpneq_epi32_mask(in, a, b);
        const __mmask16 take = NS - n >= NL ? hit : (__mmask16)_pdep_u32((1u << (NS - n)) - 1, hit);   /* as many as fit */
        _mm512_storeu_si512(S->pix + n, _mm512_maskz_compress_epi32(take, _mm512_add_epi32(iota, _mm512_set1_epi32(q))));
        _mm512_storeu_si512(S->pa + n, _mm512_maskz_compress_epi32(take, a));
        _mm512_storeu_si512(S->pb + n, _mm512_maskz_compress_epi32(take, b));
        n += __builtin_popcount(take);
        q = take != hit ? q + 32 - __builtin_clz(take) : q + NL < npix ? q + NL : npix;
    }
    *next = q;
    S->n = n, S->used = 0, S->more = 0;
    if (!n) return;
    tc->st->rays_hit += (uint64_t)n;
    for (int c = 0; NL * c < n; c++) {
        const int left = n - NL * c;
        starts_chunk(tc, K, S, c, (__mmask16)(left >= NL ? 0xffffu : (1u << left) - 1), x0, y0, tw, shade);
    }
}

/* The lanes in R take the tile's next rays (the lanes' fields as lane_fill
 * would set them); lanes left without one leave *act. */
static inline __attribute__((always_inline)) void lanes_start(tile_ctx_t *tc, const lane_consts_t *K, lanes_t *L,
                                                               lane_starts_t *S, __mmask16 R, __mmask16 *act,
                                                               int *next, int x0, int y0, int tw, int npix, int shade,
                                                               int runs)
{
    while (R) {
        if (S->used == S->n) {
            lanes_starts(tc, K, S, next, x0, y0, tw, npix, shade);
            if (!S->n) break;
        }
        const int k = __builtin_popcount(R) < S->n - S->used ? __builtin_popcount(R) : S->n - S->used;
        const __mmask16 r = (__mmask16)_pdep_u32((1u << k) - 1, R);   /* the lowest k lanes of R */
        /* start used + j to the j-th lane of r */
        const int u = S->used;
#define TAKE_I(x) L->x.v = _mm512_mask_expandloadu_epi32(L->x.v, r, S->x + u)
#define TAKE_F(x) L->x.v = _mm512_mask_expandloadu_ps(L->x.v, r, S->x + u)
        TAKE_I(pix), TAKE_I(px), TAKE_I(py), TAKE_I(base), TAKE_I(cpos);
        TAKE_I(entry), TAKE_I(oneg), TAKE_I(pin);
        TAKE_F(kray), TAKE_F(zin), TAKE_F(sin);
        if (shade) TAKE_F(gx), TAKE_F(gy), TAKE_F(gz);
#undef TAKE_I
#undef TAKE_F
        const __m512 fz = _mm512_setzero_ps();
        L->ar.v = _mm512_mask_mov_ps(L->ar.v, r, fz), L->ag.v = _mm512_mask_mov_ps(L->ag.v, r, fz);
        L->ab.v = _mm512_mask_mov_ps(L->ab.v, r, fz), L->aT.v = _mm512_mask_mov_ps(L->aT.v, r, _mm512_set1_ps(1.0f));
        L->tau.v = _mm512_mask_mov_ps(L->tau.v, r, fz);
        L->steps.v = _mm512_mask_mov_epi32(L->steps.v, r, _mm512_setzero_si512());
        const __m512i none = _mm512_set1_epi32(-1);
        L->prev_base.v = _mm512_mask_mov_epi32(L->prev_base.v, r, none);
        L->prev2_base.v = _mm512_mask_mov_epi32(L->prev2_base.v, r, none);
        L->more = (__mmask16)((L->more & ~r) | _pdep_u32((unsigned)(S->more >> u), r));
        L->lazy |= r;
        if (runs) {   /* no run open (lane_walk: it will start at the first entry) */
            L->rtau.v = _mm512_mask_mov_ps(L->rtau.v, r, fz);
            L->ropen &= (__mmask16)~r;
        }
        S->used += k, R &= (__mmask16)~r;
    }
    *act &= (__mmask16)~R;
}

/* A finished ray's pixel gets lane l's accumulator. */
static inline void lane_pixel(tile_ctx_t *tc, const lanes_t *L, int l)
{
    float *acc = &tc->ws->acc[4 * L->pix.i[l]];
    acc[0] = L->ar.f[l], acc[1] = L->ag.f[l], acc[2] = L->ab.f[l], acc[3] = L->aT.f[l];
}

/* The lanes of group g (rays started by lanes_start) that need a scalar
 * step (slow) or leave the grid with bucket entries left (reenter, exit
 * depth in g->P.z): the scalar walk; *R gets the lanes whose ray ends. */
static __attribute__((noinline)) void lanes_scalar(tile_ctx_t *tc, lane_group_t *g, __mmask16 slow,
                                                   __mmask16 reenter, __mmask16 *R)
{
    lanes_t *L = &g->L;
    const cvr_rctx_t *rc = tc->rc;
    const int runs = rc->runs;
    v16f_t z;
    z.v = g->P.z;
    for (unsigned m = slow | reenter; m; m &= m - 1) {
        const int l = __builtin_ctz(m);
        walk_t *w = &L->walks[l];
        lane_walk(tc, L, l);
        lane_spill(rc, L, l);
        int alive;
        if ((slow >> l) & 1) {
            alive = CVR_UNLIKELY(runs) ? walk_step(tc, w, 1) : walk_step(tc, w, 0);
        } else {   /* as walk_advance */
            w->zcur = z.f[l];
            if (CVR_UNLIKELY(runs)) run_close(tc, w, z.f[l]);
            alive = walk_enter(tc, w);
        }
        if (alive) {
            lane_fill(rc, L, l);
            L->more = (__mmask16)((L->more & ~(1u << l)) | (w->cur < w->ne ? 1u << l : 0u));
        } else {
            memcpy(&tc->ws->acc[4 * w->pix], w->acc, sizeof w->acc);
            *R |= (__mmask16)(1u << l);
        }
    }
}

/* Runs: the finished rays in m whose run is open end it at their exit
 * depth (as run_close). */
static __attribute__((noinline)) void lanes_run_end(tile_ctx_t *tc, lane_group_t *g, __mmask16 m)
{
    lanes_t *L = &g->L;
    v16f_t z;
    z.v = g->P.z;
    for (; m; m &= m - 1) {
        const int l = __builtin_ctz(m);
        lane_walk(tc, L, l);
        float a[4] = { L->ar.f[l], L->ag.f[l], L->ab.f[l], L->aT.f[l] };
        cvr_run_close_acc(tc->rc, tc->ws, (uint32_t)L->pix.i[l], L->walks[l].run_z0, z.f[l], a);
        L->ar.f[l] = a[0], L->ag.f[l] = a[1], L->ab.f[l] = a[2], L->aT.f[l] = a[3];
    }
}

/* lanes_events for tiles whose rays start by lanes_start: a ray that
 * stops, or leaves the grid with no bucket entry left, is finished
 * without the scalar walk (its pixel from the lanes' accumulator). */
static inline __attribute__((always_inline)) void lanes_events_s(tile_ctx_t *tc, lane_group_t *g,
                                                                const lane_consts_t *K, lane_starts_t *S,
                                                                __mmask16 slow, __mmask16 leave, __mmask16 done,
                                                                int *next, int x0, int y0, int tw, int npix,
                                                                int shade, const int runs)
{
    lanes_t *L = &g->L;
    const __mmask16 reenter = leave & L->more;
    __mmask16 R = done | (leave & (__mmask16)~reenter);   /* lanes that need a ray */
    if (runs && (R & L->ropen)) lanes_run_end(tc, g, R & L->ropen);
    for (unsigned m = R; m; m &= m - 1) lane_pixel(tc, L, __builtin_ctz(m));
    if (CVR_UNLIKELY(slow | reenter)) lanes_scalar(tc, g, slow, reenter, &R);
    if (R) lanes_start(tc, K, L, S, R, &g->act, next, x0, y0, tw, npix, shade, runs);
}

/* The rays of a tile, 16 lanes at a time (see the banner above).  shade,
 * runs and clip are constants at every call (trace_tile_lanes): the
 * unshaded walk carries no trace of shading, the single-block one none of
 * runs, the unclipped one none of the near plane. */
static inline __attribute__((always_inline)) void tile_lanes(tile_ctx_t *tc, int x0, int y0, int w, int h,
                                                            const int shade, const int runs, const int clip)
{
    const cvr_rctx_t *rc = tc->rc;
    const cvr_preint_t *pi = &rc->tf->pi;
    lane_consts_t K;
    lane_consts_init(&K, rc);
    lane_group_t grp[2];
    int next = 0, npix = w * h;
    /* rays start 16 at a time (lanes_start) unless a start may need the
     * scalar walk_enter: an opaque surface, a near-plane cap */
    const int vstart = !rc->nsurf && !rc->need_clip && tc->ws->nent < ((size_t)1 << 30);
    lane_starts_t S __attribute__((aligned(64)));
    S.n = S.used = 0;
    cpos_layout(rc, &S.cl);
    for (int k = 0; k < 2; k++) {
        grp[k].act = 0xffff;
        grp[k].L.base.v = _mm512_setzero_si512();   /* idle lanes read cell 0 */
        grp[k].L.ropen = 0, grp[k].L.lazy = 0, grp[k].L.more = 0;
        grp[k].L.x0 = x0, grp[k].L.y0 = y0, grp[k].L.tw = w, grp[k].L.cl = S.cl;
        for (int l = 0; l < NL; l++) grp[k].L.walks[l].pix = -1;
        if (vstart) lanes_start(tc, &K, &grp[k].L, &S, 0xffff, &grp[k].act, &next, x0, y0, w, npix, shade, runs);
        else
            for (int l = 0; l < NL; l++) lane_next(tc, &grp[k].L, l, 0, &grp[k].act, &next, x0, y0, w, npix);
    }
    const int parallel = rc->view.parallel;
    for (int k = 0; k < 2; k++)
        if (grp[k].act) lanes_gather(rc, &grp[k].L, grp[k].act, &grp[k].C, clip);
    for (unsigned round = 1; grp[0].act | grp[1].act; round++) {
        if (CVR_UNLIKELY(!(round & 255)) && cvr_rctx_canceled(rc)) return;   /* cancelled: drop the tile */
        /* both groups' exits and first pieces, then the rest of their
         * integrals together, then each group composites, crosses, and
         * gathers its next corners */
        for (int k = 0; k < 2; k++) {
            lane_group_t *g = &grp[k];
            if (!g->act) {
                g->P.Q.multi = 0;
                continue;
            }
            if (parallel) lanes_step(tc, &g->L, &K, &g->C, g->act, 1, shade, &g->P);
            else lanes_step(tc, &g->L, &K, &g->C, g->act, 0, shade, &g->P);
        }
        if (grp[0].P.Q.multi | grp[1].P.Q.multi) segment16_rest2(&K, pi, tc->qt, &grp[0].P.Q, &grp[1].P.Q);
        for (int k = 0; k < 2; k++) {
            lane_group_t *g = &grp[k];
            if (!g->act) continue;
            __mmask16 leave, done;
            lanes_finish(tc, &g->L, &K, &g->P, shade, runs, &leave, &done);
            const __mmask16 slow = g->P.slow;
            if (CVR_UNLIKELY(slow | leave | done)) {
                if (vstart) lanes_events_s(tc, g, &K, &S, slow, leave, done, &next, x0, y0, w, npix, shade, runs);
                else lanes_events(tc, g, slow, leave, done, &next, x0, y0, w, npix);
            }
            if (g->act) lanes_gather(rc, &g->L, g->act, &g->C, clip);
        }
    }
}

static void trace_tile_lanes(tile_ctx_t *tc, int x0, int y0, int w, int h)
{
    const cvr_rctx_t *rc = tc->rc;
#define TL(shade, runs, clip) tile_lanes(tc, x0, y0, w, h, shade, runs, clip)
    switch ((rc->need_clip ? 4 : 0) | (rc->runs ? 2 : 0) | (rc->shade ? 1 : 0)) {
    case 0: TL(0, 0, 0); break;
    case 1: TL(1, 0, 0); break;
    case 2: TL(0, 1, 0); break;
    case 3: TL(1, 1, 0); break;
    case 4: TL(0, 0, 1); break;
    case 5: TL(1, 0, 1); break;
    case 6: TL(0, 1, 1); break;
    default: TL(1, 1, 1); break;
    }
#undef TL
}
#endif

void cvr_trace_tile(const cvr_rctx_t *rc, cvr_wscratch_t *ws, cvr_wstats_t *st, int x0, int y0, int w, int h)
{
    tile_ctx_t tc;
    tile_ctx_init(&tc, rc, ws, st);
#if CVR_SIMD512
    /* the 16-lane walk covers every tile but those of renders with
     * sub-steps, with vertex indices beyond its 32-bit gathers (shading:
     * gradient indices, 3 a vertex), and the traced pixel's; in a
     * multi-block grid it closes runs itself (lanes_split, run_close); with
     * near-plane clipping the cells it cuts take the scalar step
     * (lanes_gather) */
    const int traced = rc->trace_x >= x0 && rc->trace_x < x0 + w && rc->trace_y >= y0 && rc->trace_y < y0 + h;
    if (!rc->scalar && rc->sdist <= 0 && !traced && rc->n < ((int64_t)1 << 30) &&
        (!rc->shade || rc->n <= INT32_MAX / 3)) {
        trace_tile_lanes(&tc, x0, y0, w, h);
    } else
#endif
    if (CVR_UNLIKELY(rc->runs)) trace_tile_walks(&tc, x0, y0, w, h, 1);
    else trace_tile_walks(&tc, x0, y0, w, h, 0);
    st->cells += tc.cells, st->lost += tc.lost, st->reentries += tc.reentries;
    st->tests += 11 * tc.cells;   /* every step tests the cell's 11 other triangles */
}
