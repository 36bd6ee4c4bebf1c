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
 * depths are exact (Sterbenz), so segment lengths telescope.
 */
#include "traverse.h"

#include <math.h>

#include "bucket.h"
#include "clip.h"
#include "compose.h"
#include "tfsample.h"

#if defined(__AVX2__) && defined(__FMA__)
#include <immintrin.h>
#define CVR_SIMD 1
#else
#define CVR_SIMD 0
#endif
/* x86-64-v4 builds: the fast step does 16 edges and all 12 triangles per
 * instruction. */
#if CVR_SIMD && defined(__AVX512F__) && defined(__AVX512DQ__) && defined(__AVX512VL__)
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
static void clipped_hits(const ray_t *ry, int64_t base, int entry, int o_in, float zlo, unsigned invalid,
                         unsigned *excl, cell_exit_t *best, cell_exit_t *back, int trace)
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
        if (!cvr_clip_tri_test(rc, vid, ry->x, ry->y, &z, &s, &o2d)) continue;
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
static __attribute__((noinline)) int cell_exit(const ray_t *ry, int64_t base, int entry, unsigned back_tri,
                                              int o_in, float z_in, cell_exit_t *ex, int trace)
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
            clipped_hits(ry, base, entry, o_in, zlo, invalid, &excl, &best, &back, trace);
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

/* Optical depth of a segment, sampled as the compositor samples it. */
static inline float seg_tau(const cvr_tf_t *tf, float sdist, float s0, float s1, float len)
{
    if (sdist <= 0) return cvr_tf_sigma(tf, 0.5f * (s0 + s1)) * len;
    int n = (int)ceilf(len / sdist);
    if (n < 1) n = 1;
    float dl = len / n, tau = 0;
    for (int m = 0; m < n; m++) tau += cvr_tf_sigma(tf, s0 + (s1 - s0) * ((m + 0.5f) / n)) * dl;
    return tau;
}

/* One ray's walk: its pixel, its bucket entries, where it is. */
typedef struct walk {
    ray_t               ry;
    float               kray;
    int                 pix, traced, trace, fast, used, cur, ne, steps, entry, o_in;
    const cvr_bentry_t *e;
    int64_t             base, prev_base, prev2_base;
    uint64_t            pos;
    int                 prev_exit, prev2_exit;
    float               z_in, z0, s_in, tau, zcur;
    cvr_seg_t          *seg, *seg0, *seg_end;   /* this walk's segment buffer */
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
} tile_ctx_t;

static const uint8_t FSHIFT[6] = { 0, 0, 21, 21, 42, 42 };

static void tile_ctx_init(tile_ctx_t *tc, const cvr_rctx_t *rc, cvr_wscratch_t *ws, cvr_wstats_t *st)
{
    *tc = (tile_ctx_t){ rc, ws, st, { -1, 1, -rc->sj, rc->sj, -rc->sk, rc->sk },
                        { (uint64_t)-1, 1, (uint64_t)-1 << 21, 1ull << 21, (uint64_t)-1 << 42, 1ull << 42 },
                        { (uint64_t)rc->ni - 2, (uint64_t)rc->ni - 2, (uint64_t)rc->nj - 2, (uint64_t)rc->nj - 2,
                          (uint64_t)rc->nk - 2, (uint64_t)rc->nk - 2 }, 0, 0, 0 };
}

/* Composite buffered segments; their time counts as compositing. */
static void compose_timed(tile_ctx_t *tc, const cvr_seg_t *segs, size_t n)
{
    double t = cvr_now_ms();
    cvr_compose_segs(tc->rc, tc->ws, segs, n);
    tc->st->t_comp += cvr_now_ms() - t;
}

/* Composite a walk's full segment buffer. */
static void walk_flush(tile_ctx_t *tc, walk_t *w)
{
    compose_timed(tc, w->seg0, (size_t)(w->seg - w->seg0));
    w->seg = w->seg0;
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
        w->s_in = en->s;
        w->steps = 0;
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
static int walk_begin(tile_ctx_t *tc, walk_t *w, int x, int y, int pix, cvr_seg_t *seg0, size_t nseg)
{
    const cvr_rctx_t *rc = tc->rc;
    const uint32_t a = tc->ws->pix_start[pix], b = tc->ws->pix_start[pix + 1];
    if (a == b) return 0;
    w->ry = (ray_t){ rc, rc->pv, rc->sj, rc->sk, x << rc->view.sub_bits, y << rc->view.sub_bits, x, y,
                     rc->need_clip, rc->scalar, rc->view.parallel };
    w->kray = (float)cvr_view_ray_scale(&rc->view, x, y);
    w->pix = pix;
    w->traced = CVR_UNLIKELY(x == rc->trace_x && y == rc->trace_y);
    w->trace = w->traced && rc->trace != NULL;
    w->fast = CVR_SIMD && !rc->scalar && !rc->need_clip && !w->traced;
    w->e = tc->ws->sorted + a, w->ne = (int)(b - a), w->cur = 0, w->used = 0;
    w->tau = 0, w->zcur = -INFINITY;
    w->seg0 = seg0, w->seg = seg0 + nseg, w->seg_end = seg0 + tc->ws->seg_cap;
#if CVR_SIMD
    w->pxv = _mm256_set1_epi32(w->ry.px), w->pyv = _mm256_set1_epi32(w->ry.py);
#endif
    tc->st->rays_hit++;
    if (w->trace)
        fprintf(rc->trace, "pixel %d,%d: %d bucket entries, length per depth %.9g\n", x, y, w->ne, w->kray);
    return walk_enter(tc, w);
}

/* After the exit ex of the current cell: the segment, the optical depth,
 * the crossing.  Returns 1 while the ray goes on, 0 when it is finished. */
static inline __attribute__((always_inline)) int walk_advance(tile_ctx_t *tc, walk_t *w, const cell_exit_t *ex)
{
    const cvr_rctx_t *rc = tc->rc;
    const cvr_tf_t *tf = rc->tf;
    tc->cells++;
    const float len = (ex->z - w->z0) * w->kray;
    if (CVR_UNLIKELY(w->traced)) {
        if (w->trace)
            fprintf(rc->trace, "  cell (%d,%d,%d) exit tri %d z=%.9g s=%.7g len=%.7g\n", POS_I(w->pos), POS_J(w->pos),
                    POS_K(w->pos), ex->local, ex->z, ex->s, len);
        if (rc->o->on_segment) rc->o->on_segment(rc->o->on_segment_arg, w->z0, ex->z, w->s_in, ex->s);
    }
    if (len > 0) {
        if (CVR_UNLIKELY(w->seg == w->seg_end)) walk_flush(tc, w);   /* buffer full */
        cvr_seg_t *sg = w->seg++;
        if (CVR_LIKELY(rc->sdist <= 0)) {   /* one sample, at the midpoint scalar */
            float frac;
            const int i = cvr_tf_pos(tf, 0.5f * (w->s_in + ex->s), &frac);
            const float x = cvr_tf_sigma_at(tf, i, frac) * len;
            sg->x = x, sg->frac = frac, sg->idx = i;
            w->tau += x;
        } else {
            sg->s0 = w->s_in, sg->s1 = ex->s, sg->len = len;
            w->tau += seg_tau(tf, rc->sdist, w->s_in, ex->s, len);
        }
        sg->pix = (uint32_t)w->pix;
        if (w->tau >= rc->tau_max) {
            if (w->trace) fprintf(rc->trace, "  early termination (optical depth %.6g)\n", w->tau);
            return 0;
        }
    }
    /* Cross the exit face to the neighbour, unless that leaves the grid or
     * enters a hole. */
    const int f = ex->local >> 1;
    const int64_t nb = w->base + tc->fstride[f];
    const uint64_t npos = w->pos + tc->fdelta[f];   /* below 0 borrows: the field reads as 2^21-1 */
    if (((npos >> FSHIFT[f]) & POS_MASK) > tc->flim[f] ||
        (CVR_UNLIKELY(rc->blank != NULL) && !cvr_cell_live(rc, nb))) {
        w->zcur = ex->z;
        if (w->trace) fprintf(rc->trace, "  leave the grid at z=%.9g\n", w->zcur);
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
        CVR_UNLIKELY(!cell_exit(&w->ry, w->base, w->entry, back_tri, w->o_in, w->z_in, ex, w->trace))) {
        tc->lost++;
        tc->st->lost_x = w->ry.x, tc->st->lost_y = w->ry.y;
        if (w->trace)
            fprintf(tc->rc->trace, "  LOST in cell (%d,%d,%d) after %d steps\n", POS_I(w->pos), POS_J(w->pos),
                    POS_K(w->pos), w->steps);
        w->zcur = w->z_in;
        return 0;
    }
    if (CVR_UNLIKELY(w->o_in == 0)) w->o_in = -ex->o;
    return 1;
}

/* One step of the walk.  Returns 1 while the ray goes on. */
static inline __attribute__((always_inline)) int walk_step(tile_ctx_t *tc, walk_t *w)
{
    cell_exit_t ex;
    w->steps++;
#if CVR_SIMD
    if (CVR_LIKELY(w->fast) && CVR_LIKELY(w->o_in != 0) && CVR_LIKELY(w->steps <= tc->rc->max_steps)) {
        const unsigned back_tri = w->base == w->prev2_base ? 1u << w->prev2_exit : 0u;
        ex.local = fast_exit(w->ry.pv + w->base, w->ry.sj, w->ry.sk, w->pxv, w->pyv, w->entry, back_tri, w->o_in,
                             w->z_in, tc->rc->toff, w->ry.parallel, &ex.z, &ex.s);
        if (CVR_LIKELY(ex.local >= 0)) return walk_advance(tc, w, &ex);
    }
#endif
    if (!walk_slow_exit(tc, w, &ex)) return walk_enter(tc, w);
    return walk_advance(tc, w, &ex);
}

/* Give a lane the tile's next pixel whose ray hits the grid: 1, or 0 when
 * the tile has none left. */
static int lane_take(tile_ctx_t *tc, walk_t *w, cvr_seg_t *seg0, size_t nseg, int *next, int x0, int y0, int tw,
                     int npix)
{
    while (*next < npix) {
        const int p = (*next)++;
        if (walk_begin(tc, w, x0 + p % tw, y0 + p / tw, p, seg0, nseg)) return 1;
    }
    return 0;
}

void cvr_trace_tile(const cvr_rctx_t *rc, cvr_wscratch_t *ws, cvr_wstats_t *st, int x0, int y0, int w, int h)
{
    tile_ctx_t tc;
    tile_ctx_init(&tc, rc, ws, st);
    walk_t walks[CVR_LANES];
    size_t nseg[CVR_LANES] = { 0 };
    int active[CVR_LANES], next = 0, npix = w * h;
    for (int k = 0; k < CVR_LANES; k++)
        active[k] = lane_take(&tc, &walks[k], ws->seg + (size_t)k * ws->seg_cap, 0, &next, x0, y0, w, npix);
    /* Step the walks side by side (independent dependency chains the CPU
     * overlaps); a finished walk takes the tile's next pixel. */
    for (int busy = 1; busy;) {
        busy = 0;
        for (int k = 0; k < CVR_LANES; k++) {
            if (!active[k]) continue;
            busy = 1;
            if (CVR_LIKELY(walk_step(&tc, &walks[k]))) continue;
            nseg[k] = (size_t)(walks[k].seg - walks[k].seg0);
            active[k] = lane_take(&tc, &walks[k], walks[k].seg0, nseg[k], &next, x0, y0, w, npix);
        }
    }
    for (int k = 0; k < CVR_LANES; k++)
        if (nseg[k]) compose_timed(&tc, ws->seg + (size_t)k * ws->seg_cap, nseg[k]);
    st->cells += tc.cells, st->lost += tc.lost, st->reentries += tc.reentries;
    st->tests += 11 * tc.cells;   /* every step tests the cell's 11 other triangles */
}
