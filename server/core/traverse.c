/* traverse.c - casting one pixel's ray cell to cell (Hong & Kaufman §2.2).
 *
 * A ray enters the grid at the nearest unused bucket entry, then steps: in
 * the current cell it tests the pixel against the cell's other 11
 * triangles in 2D (bounding-box reject by quadrant bits, exact edge
 * functions, then perspective-correct interpolation).  The exit is the
 * nearest hit beyond the entry depth whose orientation is opposite to the
 * entry's (o2d * face winding), which is exact for convex cells and handles
 * concave ones (a ray may re-enter the same cell later).  Crossing the exit
 * face gives the neighbour and its entry triangle; a face with no live
 * neighbour leaves the grid, and the ray continues at the next bucket
 * entry at or beyond that depth (re-entry).  Steps per entry are bounded; a
 * ray that finds no exit is "lost" and resumes at the next bucket entry.
 */
#include "traverse.h"

#include <math.h>

#include "tfsample.h"

#if defined(__AVX2__) && defined(__FMA__)
#include <immintrin.h>
#define CVR_SIMD 1
#else
#define CVR_SIMD 0
#endif

typedef struct cell_exit {
    int    local;   /* exit triangle */
    int    o;       /* its orientation o2d * face winding */
    double z, s;
} cell_exit_t;

static inline double depth_tol(double z) { return 1e-6 * fabs(z); }

/* Consider a hit at depth z for the exit of a cell entered at z_in. */
static inline void take_hit(int t, int o, double z, double s, double z_in, cell_exit_t *best,
                            cell_exit_t *back)
{
    if (z >= z_in - depth_tol(z_in)) {
        if (z < best->z) best->local = t, best->o = o, best->z = z, best->s = s;
    } else if (z > back->z) {
        back->local = t, back->o = o, back->z = z, back->s = s;
    }
}

/* Find the exit of cell `base` entered through triangle `entry` (-1: the ray
 * starts inside, at a near-plane cap) with orientation o_in (0: any) at
 * depth z_in.  Returns 1 and *ex, or 0 if the ray finds no way out.
 *
 * SIMD path: all 18 edge functions of the cell in three 8-lane float
 * batches (exact int64 only where the float is within its error bound of
 * zero), then all 12 triangles' sign patterns at once; only the hits of
 * exit orientation (usually one) are interpolated.  The scalar path gets
 * the same hits from a bounding-box prefilter and per-edge evaluation. */
static inline int cell_exit(const cvr_rctx_t *rc, int64_t base, int entry, int o_in, double z_in,
                            int x, int y, cell_exit_t *ex, uint64_t *tests, int trace)
{
    const int32_t px = x << rc->view.sub_bits, py = y << rc->view.sub_bits;
    const cvr_pvert_t *p0 = rc->pv + base;
    int32_t dx[8], dy[8];
    float ef[24];          /* float edge functions (see cvr_edge_eval) */
    uint32_t epos = 0;     /* bit e: edge e positive at the perturbed centre */
    uint32_t edeg = 0;     /* bit e: edge e has zero length on screen */
    unsigned excl = entry >= 0 ? 1u << entry : 0u, hpos = 0, hneg = 0, invalid = 0;
    cell_exit_t best = { -1, 0, INFINITY, 0 }, back = { -1, 0, -INFINITY, 0 };
    if (CVR_UNLIKELY(rc->need_clip)) {
        for (int c = 0; c < 8; c++) invalid |= (unsigned)(p0[rc->off[c]].X == CVR_PV_INVALID) << c;
        for (int t = 0; invalid && t < 12; t++) {
            /* triangles touching the near plane take the clipped test */
            const unsigned m = CVR_TRI_MASK[t];
            if (!(invalid & m)) continue;
            excl |= 1u << t;
            if (t == entry || (invalid & m) == m) continue;   /* wholly behind */
            const uint8_t *tc = CVR_TRI[t];
            int64_t vid[3] = { base + rc->off[tc[0]], base + rc->off[tc[1]], base + rc->off[tc[2]] };
            double z, s;
            int o2d;
            (*tests)++;
            if (!cvr_clip_tri_test(rc, vid, x, y, &z, &s, &o2d)) continue;
            int o = o2d * CVR_FACE_OUT[t >> 1];
            if (trace) fprintf(rc->trace, "    tri %2d (clipped) hit z=%.9g s=%.7g o=%+d\n", t, z, s, o);
            if (o_in != 0 && o != -o_in) continue;
            take_hit(t, o, z, s, z_in, &best, &back);
        }
    }
#if CVR_SIMD
    if (CVR_LIKELY(!rc->scalar)) {
        /* Corners in lane order 0 2 4 6 1 3 5 7 (two corners per load). */
        const cvr_pvert_t *p2 = p0 + rc->sj, *p4 = p0 + rc->sk, *p6 = p4 + rc->sj;
        const __m256i A = _mm256_loadu_si256((const __m256i *)p0), B = _mm256_loadu_si256((const __m256i *)p2);
        const __m256i C = _mm256_loadu_si256((const __m256i *)p4), D = _mm256_loadu_si256((const __m256i *)p6);
        const __m256i AB = _mm256_unpacklo_epi32(A, B), CD = _mm256_unpacklo_epi32(C, D);
        const __m256i Xi = _mm256_sub_epi32(_mm256_unpacklo_epi64(AB, CD), _mm256_set1_epi32(px));
        const __m256i Yi = _mm256_sub_epi32(_mm256_unpackhi_epi64(AB, CD), _mm256_set1_epi32(py));
        const __m256 X = _mm256_cvtepi32_ps(Xi), Y = _mm256_cvtepi32_ps(Yi);
        const __m256 absmask = _mm256_castsi256_ps(_mm256_set1_epi32(0x7fffffff));
        const __m256 N = _mm256_add_ps(_mm256_and_ps(X, absmask), _mm256_and_ps(Y, absmask));
        const __m256 eps = _mm256_set1_ps(0x1p-20f), fz = _mm256_setzero_ps();
        uint32_t eunc = 0;   /* bit e: the float is too close to zero to trust */
        for (int q = 0; q < 3; q++) {
            const __m256i ia = _mm256_load_si256((const __m256i *)CVR_EDGE_LANE_A[q]);
            const __m256i ib = _mm256_load_si256((const __m256i *)CVR_EDGE_LANE_B[q]);
            const __m256 xa = _mm256_permutevar8x32_ps(X, ia), ya = _mm256_permutevar8x32_ps(Y, ia);
            const __m256 xb = _mm256_permutevar8x32_ps(X, ib), yb = _mm256_permutevar8x32_ps(Y, ib);
            const __m256 E = _mm256_fmsub_ps(xa, yb, _mm256_mul_ps(ya, xb));
            const __m256 S = _mm256_mul_ps(_mm256_mul_ps(_mm256_permutevar8x32_ps(N, ia),
                                                         _mm256_permutevar8x32_ps(N, ib)), eps);
            _mm256_storeu_ps(ef + 8 * q, E);
            epos |= (uint32_t)_mm256_movemask_ps(_mm256_cmp_ps(E, fz, _CMP_GT_OQ)) << (8 * q);
            eunc |= (uint32_t)_mm256_movemask_ps(_mm256_cmp_ps(_mm256_and_ps(E, absmask), S, _CMP_LE_OQ))
                    << (8 * q);
        }
        eunc &= (1u << 18) - 1;
        if (CVR_UNLIKELY(eunc)) {
            _mm256_storeu_si256((__m256i *)dx, _mm256_permutevar8x32_epi32(
                Xi, _mm256_load_si256((const __m256i *)CVR_CORNER2LANE_V)));
            _mm256_storeu_si256((__m256i *)dy, _mm256_permutevar8x32_epi32(
                Yi, _mm256_load_si256((const __m256i *)CVR_CORNER2LANE_V)));
            for (uint32_t n = eunc; n; n &= n - 1) {
                const int e = __builtin_ctz(n), a = CVR_EDGE[e][0], b = CVR_EDGE[e][1];
                int64_t val;
                const int sgn = cvr_edge_sign(dx[a], dy[a], dx[b], dy[b], &val);
                epos = (epos & ~(1u << e)) | (uint32_t)(sgn > 0) << e;
                edeg |= (uint32_t)(sgn == 0) << e;
            }
        }
        /* All 12 triangles' sign patterns at once. */
        const __m256i bc = _mm256_set1_epi32((int)epos);
        for (int q = 0; q < 2; q++) {
            const __m256i pat = _mm256_and_si256(bc, _mm256_load_si256((const __m256i *)(CVR_TRI_EMASK_V + 8 * q)));
            hpos |= (unsigned)_mm256_movemask_ps(_mm256_castsi256_ps(_mm256_cmpeq_epi32(
                        pat, _mm256_load_si256((const __m256i *)(CVR_TRI_EPOS_V + 8 * q))))) << (8 * q);
            hneg |= (unsigned)_mm256_movemask_ps(_mm256_castsi256_ps(_mm256_cmpeq_epi32(
                        pat, _mm256_load_si256((const __m256i *)(CVR_TRI_ENEG_V + 8 * q))))) << (8 * q);
        }
        *tests += 12 - (unsigned)__builtin_popcount(excl);
    } else
#endif
    {
        unsigned mx = 0, my = 0;
        for (int c = 0; c < 8; c++) {
            dx[c] = p0[rc->off[c]].X - px;   /* |X| < 2^30 and |px| < 2^27: no overflow */
            dy[c] = p0[rc->off[c]].Y - py;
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
            (*tests)++;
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
    const int parallel = rc->view.parallel;
    for (; hits; hits &= hits - 1) {
        const int t = __builtin_ctz(hits);
        const int o2d = (hpos >> t) & 1 ? 1 : -1, o = o2d * CVR_FACE_OUT[t >> 1];
        /* weight of each corner: the edge function of the opposite edge */
        const uint8_t *tc = CVR_TRI[t], *te = CVR_TRI_EDGE[t];
        const int8_t *sg = CVR_TRI_ESIGN[t & 1];
        double l[3];
        l[2] = CVR_POS((float)(o2d * sg[0]) * ef[te[0]]);
        l[0] = CVR_POS((float)(o2d * sg[1]) * ef[te[1]]);
        l[1] = CVR_POS((float)(o2d * sg[2]) * ef[te[2]]);
        double s, z = cvr_interp(parallel, l, p0 + rc->off[tc[0]], p0 + rc->off[tc[1]], p0 + rc->off[tc[2]], &s);
        if (CVR_UNLIKELY(trace)) fprintf(rc->trace, "    tri %2d hit z=%.9g s=%.7g o=%+d\n", t, z, s, o);
        take_hit(t, o, z, s, z_in, &best, &back);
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

/* Append a segment; flush through the compositor when the buffer is full. */
static inline void emit(const cvr_rctx_t *rc, cvr_wscratch_t *ws, cvr_wstats_t *st, int pix, float s0,
                        float s1, float len)
{
    if (CVR_UNLIKELY(ws->nseg == ws->seg_cap)) {
        double t = cvr_now();
        cvr_compose_flush(rc, ws);
        st->t_comp += cvr_now() - t;
    }
    cvr_seg_t *sg = &ws->seg[ws->nseg++];
    sg->s0 = s0, sg->s1 = s1, sg->len = len, sg->pix = (uint32_t)pix;
}

/* Optical depth of a segment, sampled as the compositor samples it. */
static inline float seg_tau(const cvr_rctx_t *rc, float s0, float s1, float len)
{
    if (rc->sdist <= 0) return cvr_tf_lookup(rc->tf, 0.5f * (s0 + s1))[3] * len;
    int n = (int)ceilf(len / rc->sdist);
    if (n < 1) n = 1;
    float dl = len / n, tau = 0;
    for (int m = 0; m < n; m++) tau += cvr_tf_lookup(rc->tf, s0 + (s1 - s0) * ((m + 0.5f) / n))[3] * dl;
    return tau;
}

void cvr_cast_ray(const cvr_rctx_t *rc, cvr_wscratch_t *ws, cvr_wstats_t *st, int x, int y, int pix,
                  const cvr_bentry_t *e, int ne)
{
    if (ne == 0) return;
    const int traced = CVR_UNLIKELY(x == rc->trace_x && y == rc->trace_y);
    const int trace = traced && rc->trace != NULL;   /* print the trace */
    st->rays_hit++;
    const double kray = cvr_view_ray_scale(&rc->view, x, y);
    const int ni1 = rc->ni - 1, nj1 = rc->nj - 1, nk1 = rc->nk - 1;
    float tau = 0;
    double zcur = -INFINITY;
    int used = 0;
    if (trace) fprintf(rc->trace, "pixel %d,%d: %d bucket entries, length per depth %.9g\n", x, y, ne, kray);
    for (int cur = 0; cur < ne; cur++) {
        const cvr_bentry_t *en = &e[cur];
        if (en->z < zcur - depth_tol(zcur)) {
            if (trace) fprintf(rc->trace, "  skip entry z=%.9g (behind %.9g)\n", en->z, zcur);
            continue;
        }
        if (used++) st->reentries++;
        int64_t base = en->base;
        int i = (int)(base % rc->ni), j = (int)((base / rc->ni) % rc->nj), k = (int)(base / rc->sk);
        int entry = en->local == CVR_ENTRY_CAP ? -1 : en->local;
        int o_in = en->o_in;
        double z_in = en->z, z0 = entry < 0 ? 0.0 : z_in;  /* a cap start integrates from the eye */
        float s_in = en->s;
        if (trace)
            fprintf(rc->trace, "  enter cell (%d,%d,%d) via %s%d z=%.9g s=%.7g o_in=%+d\n", i, j, k,
                    entry < 0 ? "cap" : "tri ", entry < 0 ? 0 : entry, z_in, s_in, o_in);
        int steps = 0;
        for (;;) {
            cell_exit_t ex;
            if (CVR_UNLIKELY(++steps > rc->max_steps) ||
                CVR_UNLIKELY(!cell_exit(rc, base, entry, o_in, z_in, x, y, &ex, &st->tests, trace))) {
                st->lost++;
                if (trace) fprintf(rc->trace, "  LOST in cell (%d,%d,%d) after %d steps\n", i, j, k, steps);
                zcur = z_in;
                break;
            }
            st->cells++;
            if (o_in == 0) o_in = -ex.o;
            float len = (float)((ex.z - z0) * kray);
            if (len < 0) len = 0;
            float s_out = (float)ex.s;
            if (trace)
                fprintf(rc->trace, "  cell (%d,%d,%d) exit tri %d z=%.9g s=%.7g len=%.7g\n", i, j, k,
                        ex.local, ex.z, s_out, len);
            if (CVR_UNLIKELY(traced) && rc->o->on_segment)
                rc->o->on_segment(rc->o->on_segment_arg, z0, ex.z, s_in, s_out);
            if (len > 0) {
                emit(rc, ws, st, pix, s_in, s_out, len);
                st->segs++;
                tau += seg_tau(rc, s_in, s_out, len);
                if (tau >= rc->tau_max) {
                    if (trace) fprintf(rc->trace, "  early termination (optical depth %.6g)\n", tau);
                    return;
                }
            }
            /* Cross the exit face. */
            int f = ex.local >> 1, ok;
            int64_t nb;
            switch (f) {
            case 0: ok = i > 0, nb = base - 1, i -= ok; break;
            case 1: ok = i < ni1 - 1, nb = base + 1, i += ok; break;
            case 2: ok = j > 0, nb = base - rc->sj, j -= ok; break;
            case 3: ok = j < nj1 - 1, nb = base + rc->sj, j += ok; break;
            case 4: ok = k > 0, nb = base - rc->sk, k -= ok; break;
            default: ok = k < nk1 - 1, nb = base + rc->sk, k += ok; break;
            }
            if (ok && !cvr_cell_live(rc, nb)) {
                /* undo the index step: the neighbour is a hole */
                switch (f) {
                case 0: i++; break;
                case 1: i--; break;
                case 2: j++; break;
                case 3: j--; break;
                case 4: k++; break;
                default: k--; break;
                }
                ok = 0;
            }
            if (!ok) {
                zcur = ex.z;
                if (trace) fprintf(rc->trace, "  leave the grid at z=%.9g\n", zcur);
                break;
            }
            base = nb;
            entry = ((f ^ 1) << 1) | (ex.local & 1);
            z_in = ex.z, z0 = ex.z, s_in = s_out;
        }
    }
}
