/* compose.c - front-to-back compositing of ray segments (PROTOCOL §4).
 *
 * The traversal leaves, per tile, a buffer of segments (scalar at both
 * ends, world length, pixel) in ray order; here each segment becomes
 * colour and transmittance: by default its exact integral through the
 * transfer function (preint.h: premultiplied colour C_s and transmittance
 * T_s of the segment on its own), composited C += T C_s, T *= T_s; with
 * sample_distance, sub-steps no longer than it, each sampled at its
 * midpoint: alpha = 1 - exp(-sigma(s) dl) = 1 - (1-a)^(dl/unit).  Pixel
 * accumulators are premultiplied; the background goes under at the end and
 * the PNG gets straight alpha.  In a multi-block render the buffers also
 * carry run ends (cvr_seg_run_end): there the pixel's accumulator becomes
 * a run (runs.h) and starts again.
 */
#include "compose.h"

/* No contraction into FMAs here either (-ffp-contract=off, as the whole
 * core): the 16-lane walk integrates and composites its rays itself with
 * these very operations (traverse.c), and a pixel must come out bit for bit
 * the same whichever did it. */

#include <immintrin.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "preint.h"
#include "runs.h"

void cvr_run_close_acc(const cvr_rctx_t *rc, cvr_wscratch_t *ws, uint32_t pix, float z0, float z1, float acc[4])
{
    if (acc[3] < 1.0f || acc[0] != 0.0f || acc[1] != 0.0f || acc[2] != 0.0f) {
        if (CVR_UNLIKELY(ws->nruns == ws->runs_cap)) {
            size_t cap = ws->runs_cap ? 2 * ws->runs_cap : 4096;
            cvr_run_t *r = realloc(ws->runs, cap * sizeof *r);
            if (r) ws->runs = r;
            cvr_run_t *t = r ? realloc(ws->runs_sorted, cap * sizeof *t) : NULL;
            if (t) ws->runs_sorted = t;
            if (!t) {
                ws->runs_fail = 1;
                goto reset;
            }
            ws->bytes += (cap - ws->runs_cap) * 2 * sizeof *r;
            ws->runs_cap = cap;
        }
        ws->runs[ws->nruns++] = (cvr_run_t){ z0, z1, { acc[0], acc[1], acc[2], 1.0f - acc[3] }, rc->block, pix };
    }
reset:
    acc[0] = acc[1] = acc[2] = 0.0f, acc[3] = 1.0f;
}

/* A run end in a segment buffer: the pixel's accumulator becomes a run. */
static __attribute__((noinline)) void run_end(const cvr_rctx_t *rc, cvr_wscratch_t *ws, const cvr_seg_t *sg)
{
    const uint32_t pix = sg->pix & ~CVR_SEG_RUN_END;
    float z[2];
    memcpy(z, sg, sizeof z);
    cvr_run_close_acc(rc, ws, pix, z[0], z[1], &ws->acc[4 * pix]);
}

/* Sub-steps no longer than sample_distance: one segment at a time, the
 * transfer function's pieces sampled at each sub-step's midpoint. */
static void flush_substeps(const cvr_rctx_t *rc, cvr_wscratch_t *ws, const cvr_seg_t *segs, size_t nseg, int runs)
{
    const cvr_preint_t *pi = &rc->tf->pi;
    const float tmin = 1.0f - rc->et, sd = rc->sdist;
    for (const cvr_seg_t *sg = segs, *end = segs + nseg; sg < end; sg++) {
        /* up to CVR_MAX_SAMPLES_PER_RAY sub-steps a segment: a cancelled
         * render stops here too */
        if (CVR_UNLIKELY(!((sg - segs + 1) & 63)) && cvr_rctx_canceled(rc)) return;
        if (runs && (sg->pix & CVR_SEG_RUN_END)) {
            run_end(rc, ws, sg);
            continue;
        }
        float *acc = &ws->acc[4 * sg->pix];
        int n = (int)ceilf(sg->len / sd);
        if (n < 1) n = 1;
        const float dl = sg->len / n;
        if (CVR_UNLIKELY(sg->len < 0)) {   /* an opaque surface */
            if (acc[3] > tmin) acc[0] += acc[3] * sg->s0, acc[1] += acc[3] * sg->s1, acc[2] += acc[3] * sg->lit;
            acc[3] = 0;
            continue;
        }
        for (int m = 0; m < n && acc[3] > tmin; m++) {
            const float s = sg->s0 + (sg->s1 - sg->s0) * ((m + 0.5f) / n);
            float t[4];
            _mm_storeu_ps(t, cvr_pi_at(&pi->piece[cvr_pi_find(pi, s)], s));
            const float w = acc[3] * (1.0f - cvr_pi_exp_neg(t[3] * dl));
            for (int c = 0; c < 3; c++) acc[c] += w * (t[c] * sg->lit + sg->spec);
            acc[3] -= w;
        }
    }
}

/* Composite the buffered segments into the pixel accumulators (colour,
 * and transmittance T = 1 - A, kept as is so a flush changes nothing).
 * In chunks: first each segment's own integral (independent of the others),
 * then the serial part per pixel: C += T C_s, T *= T_s, until T falls to
 * 1 - early_termination.  runs is a constant at both calls below: the
 * single-block compositor has no run-end test. */
static inline __attribute__((always_inline)) void compose_chunks(const cvr_rctx_t *rc, cvr_wscratch_t *ws,
                                                                const cvr_seg_t *segs, size_t nseg, const int runs)
{
    enum { CHUNK = 64 };
    const cvr_preint_t *pi = &rc->tf->pi;
    const float *qt = cvr_preint_qtable();
    const float tmin = 1.0f - rc->et;
    const int shade = rc->shade;
    __m128 col[CHUNK];
    float trans[CHUNK];
    for (size_t c0 = 0; c0 < nseg; c0 += CHUNK) {
        const cvr_seg_t *sg = segs + c0;
        const int n = nseg - c0 < CHUNK ? (int)(nseg - c0) : CHUNK;
        for (int i = 0; i < n; i++) {
            if (runs && (sg[i].pix & CVR_SEG_RUN_END)) continue;   /* no segment */
            if (CVR_UNLIKELY(sg[i].len < 0)) {   /* an opaque surface: its colour, nothing behind */
                col[i] = _mm_setr_ps(sg[i].s0, sg[i].s1, sg[i].lit, 0.0f);
                trans[i] = 0.0f;
                continue;
            }
            trans[i] = cvr_pi_segment(pi, qt, sg[i].s0, sg[i].s1, sg[i].len, &col[i]);
            if (shade)   /* lit colour c lit + spec (white), weighted as the colour is */
                col[i] = _mm_add_ps(_mm_mul_ps(col[i], _mm_set1_ps(sg[i].lit)),
                                    _mm_set1_ps(sg[i].spec * (1.0f - trans[i])));
        }
        for (int i = 0; i < n;) {
            const uint32_t pix = sg[i].pix;
            if (runs && (pix & CVR_SEG_RUN_END)) {
                run_end(rc, ws, &sg[i++]);
                continue;
            }
            float *acc = &ws->acc[4 * pix];
            __m128 C = _mm_loadu_ps(acc);   /* lane 3 (T) is recomputed below */
            float T = acc[3];
            for (; i < n && sg[i].pix == pix; i++) {
                if (T <= tmin) continue;   /* terminated: the rest of this ray is hidden */
                C = _mm_add_ps(C, _mm_mul_ps(_mm_set1_ps(T), col[i]));
                T *= trans[i];
            }
            _mm_storeu_ps(acc, C);
            acc[3] = T;
        }
    }
}

void cvr_compose_segs(const cvr_rctx_t *rc, cvr_wscratch_t *ws, const cvr_seg_t *segs, size_t nseg)
{
    if (rc->sdist > 0) flush_substeps(rc, ws, segs, nseg, rc->runs);
    else if (CVR_UNLIKELY(rc->runs)) compose_chunks(rc, ws, segs, nseg, 1);
    else compose_chunks(rc, ws, segs, nseg, 0);
}

/* Background under the accumulators, pixels out: one implementation for
 * renders and for runs composited by cvr_runs_write_tile.  Four pixels at a
 * time as four channel vectors (transposed), each lane with exactly the
 * operations of the one-pixel form below it (the same bits), which takes
 * the rest of a row. */
static inline void put_px(cvr_image_t *im, const __m128 bg, const float *acc4, size_t o)
{
    const __m128 one = _mm_set1_ps(1.0f), zero = _mm_setzero_ps();
    const __m128 k255 = _mm_set1_ps(255.0f), half = _mm_set1_ps(0.5f);
    /* premultiplied: C + T bg.rgb, A + T bg.a; then straight 8-bit */
    const __m128 acc = _mm_loadu_ps(acc4);
    const __m128 T = _mm_shuffle_ps(acc, acc, 0xff);
    const __m128 base = cvr_sel_w(acc, _mm_sub_ps(one, T));   /* r g b A */
    const __m128 pre = _mm_add_ps(base, _mm_mul_ps(T, bg));
    if (im->rgbaf) _mm_storeu_ps(&im->rgbaf[o], pre);
    const float pa = _mm_cvtss_f32(_mm_shuffle_ps(pre, pre, 0xff));
    const __m128 inv = _mm_set1_ps(pa > 0 ? 1.0f / pa : 0.0f);
    __m128 v = cvr_sel_w(_mm_mul_ps(pre, inv), pre);          /* straight r g b, alpha */
    v = _mm_min_ps(_mm_max_ps(v, zero), one);
    const __m128i q = _mm_cvttps_epi32(_mm_add_ps(_mm_mul_ps(v, k255), half));
    /* (0..255: the signed pack of SSE2 gives the unsigned one's values) */
    const __m128i b8 = _mm_packus_epi16(_mm_packs_epi32(q, q), _mm_setzero_si128());
    const uint32_t px = (uint32_t)_mm_cvtsi128_si32(b8);
    memcpy(&im->rgba8[o], &px, 4);
}

static void put_tile(cvr_image_t *im, const float bgp[4], const float *accs, int x0, int y0, int w, int h)
{
    const __m128 bg = _mm_loadu_ps(bgp), one = _mm_set1_ps(1.0f), zero = _mm_setzero_ps();
    const __m128 k255 = _mm_set1_ps(255.0f), half = _mm_set1_ps(0.5f);
    const __m128 bgr = _mm_set1_ps(bgp[0]), bgg = _mm_set1_ps(bgp[1]), bgb = _mm_set1_ps(bgp[2]),
                 bga = _mm_set1_ps(bgp[3]);
    for (int y = 0; y < h; y++) {
        const float *a = &accs[4 * (size_t)y * w];
        const size_t o = 4 * ((size_t)(y0 + y) * im->width + (size_t)x0);
        int x = 0;
#if defined(__AVX512F__) && defined(__AVX512BW__)
        /* Sixteen pixels at a time (8-bit out only): four registers of four
         * pixels transposed within their 128-bit lanes, so lane L of the
         * channel vectors holds pixels L, 4+L, 8+L, 12+L; the same
         * operations as below, lane by lane; transposed back, packed, and
         * the pixels put in order by one permute.  Half the instructions of
         * the four-pixel form for a 32-pixel tile row. */
        if (!im->rgbaf) {
            const __m512 one16 = _mm512_set1_ps(1.0f), zero16 = _mm512_setzero_ps();
            const __m512 k25516 = _mm512_set1_ps(255.0f), half16 = _mm512_set1_ps(0.5f);
            const __m512 br = _mm512_set1_ps(bgp[0]), bgv = _mm512_set1_ps(bgp[1]), bb = _mm512_set1_ps(bgp[2]),
                         ba = _mm512_set1_ps(bgp[3]);
            const __m512i order = _mm512_setr_epi32(0, 4, 8, 12, 1, 5, 9, 13, 2, 6, 10, 14, 3, 7, 11, 15);
            for (; x + 16 <= w; x += 16) {
                const float *p = a + 4 * x;
                const __m512 z0 = _mm512_loadu_ps(p), z1 = _mm512_loadu_ps(p + 16), z2 = _mm512_loadu_ps(p + 32),
                             z3 = _mm512_loadu_ps(p + 48);
#define TRANSPOSE4_LANES(r0, r1, r2, r3, o0, o1, o2, o3)                                                       \
    do {                                                                                                      \
        const __m512d t0 = _mm512_castps_pd(_mm512_unpacklo_ps(r0, r1)), t1 = _mm512_castps_pd(_mm512_unpacklo_ps(r2, r3)); \
        const __m512d t2 = _mm512_castps_pd(_mm512_unpackhi_ps(r0, r1)), t3 = _mm512_castps_pd(_mm512_unpackhi_ps(r2, r3)); \
        o0 = _mm512_castpd_ps(_mm512_unpacklo_pd(t0, t1)), o1 = _mm512_castpd_ps(_mm512_unpackhi_pd(t0, t1));   \
        o2 = _mm512_castpd_ps(_mm512_unpacklo_pd(t2, t3)), o3 = _mm512_castpd_ps(_mm512_unpackhi_pd(t2, t3));   \
    } while (0)
                __m512 R, G, B, T;
                TRANSPOSE4_LANES(z0, z1, z2, z3, R, G, B, T);
                const __m512 pr = _mm512_add_ps(R, _mm512_mul_ps(T, br)), pg = _mm512_add_ps(G, _mm512_mul_ps(T, bgv));
                const __m512 pb = _mm512_add_ps(B, _mm512_mul_ps(T, bb));
                const __m512 pa = _mm512_add_ps(_mm512_sub_ps(one16, T), _mm512_mul_ps(T, ba));
                const __m512 inv = _mm512_maskz_div_ps(_mm512_cmp_ps_mask(pa, zero16, _CMP_GT_OS), one16, pa);
                const __m512 vr = _mm512_min_ps(_mm512_max_ps(_mm512_mul_ps(pr, inv), zero16), one16);
                const __m512 vg = _mm512_min_ps(_mm512_max_ps(_mm512_mul_ps(pg, inv), zero16), one16);
                const __m512 vb = _mm512_min_ps(_mm512_max_ps(_mm512_mul_ps(pb, inv), zero16), one16);
                const __m512 va = _mm512_min_ps(_mm512_max_ps(pa, zero16), one16);
                __m512 u0, u1, u2, u3;
                TRANSPOSE4_LANES(vr, vg, vb, va, u0, u1, u2, u3);
#undef TRANSPOSE4_LANES
                const __m512i q0 = _mm512_cvttps_epi32(_mm512_add_ps(_mm512_mul_ps(u0, k25516), half16));
                const __m512i q1 = _mm512_cvttps_epi32(_mm512_add_ps(_mm512_mul_ps(u1, k25516), half16));
                const __m512i q2 = _mm512_cvttps_epi32(_mm512_add_ps(_mm512_mul_ps(u2, k25516), half16));
                const __m512i q3 = _mm512_cvttps_epi32(_mm512_add_ps(_mm512_mul_ps(u3, k25516), half16));
                const __m512i b8 = _mm512_packus_epi16(_mm512_packus_epi32(q0, q1), _mm512_packus_epi32(q2, q3));
                _mm512_storeu_si512((void *)&im->rgba8[o + 4 * x], _mm512_permutexvar_epi32(order, b8));
            }
        }
#endif
        for (; x + 4 <= w; x += 4) {
            __m128 R = _mm_loadu_ps(a + 4 * x), G = _mm_loadu_ps(a + 4 * x + 4), B = _mm_loadu_ps(a + 4 * x + 8),
                   T = _mm_loadu_ps(a + 4 * x + 12);
            _MM_TRANSPOSE4_PS(R, G, B, T);   /* channels of four pixels */
            __m128 pr = _mm_add_ps(R, _mm_mul_ps(T, bgr)), pg = _mm_add_ps(G, _mm_mul_ps(T, bgg));
            __m128 pb = _mm_add_ps(B, _mm_mul_ps(T, bgb)), pa = _mm_add_ps(_mm_sub_ps(one, T), _mm_mul_ps(T, bga));
            const __m128 inv = _mm_and_ps(_mm_cmpgt_ps(pa, zero), _mm_div_ps(one, pa));
            __m128 vr = _mm_min_ps(_mm_max_ps(_mm_mul_ps(pr, inv), zero), one);
            __m128 vg = _mm_min_ps(_mm_max_ps(_mm_mul_ps(pg, inv), zero), one);
            __m128 vb = _mm_min_ps(_mm_max_ps(_mm_mul_ps(pb, inv), zero), one);
            __m128 va = _mm_min_ps(_mm_max_ps(pa, zero), one);
            if (im->rgbaf) {
                _MM_TRANSPOSE4_PS(pr, pg, pb, pa);   /* back to pixels */
                _mm_storeu_ps(&im->rgbaf[o + 4 * x], pr), _mm_storeu_ps(&im->rgbaf[o + 4 * x + 4], pg);
                _mm_storeu_ps(&im->rgbaf[o + 4 * x + 8], pb), _mm_storeu_ps(&im->rgbaf[o + 4 * x + 12], pa);
            }
            _MM_TRANSPOSE4_PS(vr, vg, vb, va);
            const __m128i q0 = _mm_cvttps_epi32(_mm_add_ps(_mm_mul_ps(vr, k255), half));
            const __m128i q1 = _mm_cvttps_epi32(_mm_add_ps(_mm_mul_ps(vg, k255), half));
            const __m128i q2 = _mm_cvttps_epi32(_mm_add_ps(_mm_mul_ps(vb, k255), half));
            const __m128i q3 = _mm_cvttps_epi32(_mm_add_ps(_mm_mul_ps(va, k255), half));
            _mm_storeu_si128((__m128i *)(void *)&im->rgba8[o + 4 * x],
                             _mm_packus_epi16(_mm_packs_epi32(q0, q1), _mm_packs_epi32(q2, q3)));
        }
        for (; x < w; x++) put_px(im, bg, a + 4 * x, o + 4 * (size_t)x);
    }
}

void cvr_compose_tile(const cvr_rctx_t *rc, cvr_wscratch_t *ws, int x0, int y0, int w, int h)
{
    put_tile(rc->img, rc->bg, ws->acc, x0, y0, w, h);
}

void cvr_compose_tile_empty(const cvr_rctx_t *rc, int x0, int y0, int w, int h)
{
    cvr_image_t *im = rc->img;
    static const float clear[4] = { 0.0f, 0.0f, 0.0f, 1.0f };
    /* one row of the tile, then copies of it (put_tile's every path gives
     * each pixel put_px's bits) */
    const size_t o0 = 4 * ((size_t)y0 * im->width + (size_t)x0);
    put_px(im, _mm_loadu_ps(rc->bg), clear, o0);
    for (int x = 1; x < w; x++) memcpy(&im->rgba8[o0 + 4 * (size_t)x], &im->rgba8[o0], 4);
    if (im->rgbaf)
        for (int x = 1; x < w; x++) memcpy(&im->rgbaf[o0 + 4 * (size_t)x], &im->rgbaf[o0], 4 * sizeof(float));
    for (int y = 1; y < h; y++) {
        const size_t o = 4 * ((size_t)(y0 + y) * im->width + (size_t)x0);
        memcpy(&im->rgba8[o], &im->rgba8[o0], 4 * (size_t)w);
        if (im->rgbaf) memcpy(&im->rgbaf[o], &im->rgbaf[o0], 4 * (size_t)w * sizeof(float));
    }
}

void cvr_runs_write_tile(cvr_image_t *im, const float background[4], const float *acc, int x0, int y0, int w,
                         int h)
{
    float bg[4];
    for (int i = 0; i < 3; i++) bg[i] = background[i] * background[3];   /* as the render does */
    bg[3] = background[3];
    put_tile(im, bg, acc, x0, y0, w, h);
}
