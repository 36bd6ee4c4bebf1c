/* compose.c - front-to-back compositing of ray segments (PROTOCOL §4).
 *
 * The traversal leaves, per ray lane, a buffer of segments in ray order.
 * Without sample_distance a segment carries the table position (idx, frac)
 * of its midpoint scalar and its optical depth x = sigma(s) d; with it, the
 * scalar at both ends and the world length d, sampled at the midpoints of
 * ceil(d / sample_distance) equal sub-steps.  Each sample adds
 * C += T alpha c(s), T -= T alpha, alpha = 1 - exp(-x) = 1 - (1-a)^(d/unit).
 * Accumulators hold premultiplied colour and transmittance T = 1 - A; the
 * background goes under at the end and the PNG gets straight alpha.  In a
 * multi-block render the buffers also carry run ends (cvr_seg_run_end):
 * there the pixel's accumulator becomes a run (runs.h) and starts again.
 */
#include "compose.h"

/* Compositing is per pixel and never compared across phases, so FMAs are
 * welcome here (the rest of the core compiles with -ffp-contract=off). */
#pragma GCC optimize("fp-contract=fast")

#include <immintrin.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "runs.h"

#include "tfsample.h"

/* Opacity of a segment of optical depth x >= 0: 1 - exp(-x) = 1 - 2^t,
 * t = -x log2(e), with the integer part of t built in the exponent bits
 * and 2^f on [0,1) by a degree-6 fit (relative error 5e-9), evaluated in
 * Estrin's scheme.  Branch-free (segments mix short and long ones);
 * absolute error ~1e-7.  The 8-lane form below is the same arithmetic. */
static inline float seg_alpha(float x)
{
    float t = -x * 1.44269504088896341f;
    t = t > -126.0f ? t : -126.0f;
    const float n = __builtin_floorf(t), f = t - n, f2 = f * f;
    const float p01 = 1.0f + 0.693146914f * f, p23 = 0.240230308f + 0.0554821503f * f;
    const float p45 = 0.00967998526f + 0.00124379463f * f, p6 = 0.000216834314f;
    const float p = p01 + f2 * (p23 + f2 * (p45 + f2 * p6));
    union { float f; int32_t i; } u = { .f = p };
    u.i += (int32_t)((uint32_t)(int32_t)n << 23);   /* n < 0: shift as unsigned (no UB) */
    return 1.0f - u.f;
}

#if defined(__AVX2__) && defined(__FMA__)
static inline __m256 seg_alpha8(__m256 x)
{
    __m256 t = _mm256_max_ps(_mm256_mul_ps(x, _mm256_set1_ps(-1.44269504088896341f)), _mm256_set1_ps(-126.0f));
    const __m256 n = _mm256_floor_ps(t), f = _mm256_sub_ps(t, n), f2 = _mm256_mul_ps(f, f);
    const __m256 p01 = _mm256_fmadd_ps(_mm256_set1_ps(0.693146914f), f, _mm256_set1_ps(1.0f));
    const __m256 p23 = _mm256_fmadd_ps(_mm256_set1_ps(0.0554821503f), f, _mm256_set1_ps(0.240230308f));
    const __m256 p45 = _mm256_fmadd_ps(_mm256_set1_ps(0.00124379463f), f, _mm256_set1_ps(0.00967998526f));
    __m256 p = _mm256_fmadd_ps(f2, _mm256_set1_ps(0.000216834314f), p45);
    p = _mm256_fmadd_ps(f2, p, p23);
    p = _mm256_fmadd_ps(f2, p, p01);
    const __m256i e = _mm256_slli_epi32(_mm256_cvtps_epi32(n), 23);
    return _mm256_sub_ps(_mm256_set1_ps(1.0f), _mm256_castsi256_ps(_mm256_add_epi32(_mm256_castps_si256(p), e)));
}
#endif

/* A run ends (multi-block): the pixel's accumulator becomes a run record
 * unless nothing was composited into it, and starts afresh. */
static __attribute__((noinline)) void run_end(const cvr_rctx_t *rc, cvr_wscratch_t *ws, const cvr_seg_t *sg)
{
    const uint32_t pix = sg->pix & ~CVR_SEG_RUN_END;
    float *acc = &ws->acc[4 * pix], z[2];
    memcpy(z, sg, sizeof z);
    if (acc[3] < 1.0f || acc[0] != 0.0f || acc[1] != 0.0f || acc[2] != 0.0f) {
        if (ws->nruns == ws->runs_cap) {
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
        ws->runs[ws->nruns++] = (cvr_run_t){ z[0], z[1], { acc[0], acc[1], acc[2], 1.0f - acc[3] }, rc->block, pix };
    }
reset:
    acc[0] = acc[1] = acc[2] = 0.0f, acc[3] = 1.0f;
}

/* Sub-steps no longer than sample_distance: one segment at a time. */
static void flush_substeps(const cvr_rctx_t *rc, cvr_wscratch_t *ws, const cvr_seg_t *segs, size_t nseg, int runs)
{
    const cvr_tf_t *tf = rc->tf;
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
        for (int m = 0; m < n && acc[3] > tmin; m++) {
            float t[4];
            _mm_storeu_ps(t, cvr_tf_sample(tf, sg->s0 + (sg->s1 - sg->s0) * ((m + 0.5f) / n)));
            const float w = acc[3] * seg_alpha(t[3] * dl);
            acc[0] += w * t[0], acc[1] += w * t[1], acc[2] += w * t[2];
            acc[3] -= w;
        }
    }
}

/* Composite the buffered segments into the pixel accumulators (colour,
 * and transmittance T = 1 - A, kept as is so a flush changes nothing).
 * In chunks: first what each segment contributes on its own (transfer
 * function sample, opacity, 8 at a time), then the serial part per pixel:
 * C += T alpha c, T -= T alpha, until T falls to 1 - early_termination.
 * runs is a constant at both calls below: the single-block compositor has
 * no run-end test. */
static inline __attribute__((always_inline)) void compose_chunks(const cvr_rctx_t *rc, cvr_wscratch_t *ws,
                                                                const cvr_seg_t *segs, size_t nseg, const int runs)
{
    enum { CHUNK = 64 };
    const cvr_tf_t *tf = rc->tf;
    const float tmin = 1.0f - rc->et;
    __m128 col[CHUNK];
    float x[CHUNK] __attribute__((aligned(32))), alpha[CHUNK] __attribute__((aligned(32)));
    for (size_t c0 = 0; c0 < nseg; c0 += CHUNK) {
        const cvr_seg_t *sg = segs + c0;
        const int n = nseg - c0 < CHUNK ? (int)(nseg - c0) : CHUNK;
        for (int i = 0; i < n; i++) {   /* colour at the table position the traversal found */
            const __m128 a = _mm_load_ps(tf->table[sg[i].idx]), b = _mm_load_ps(tf->table[sg[i].idx + 1]);
            col[i] = _mm_add_ps(a, _mm_mul_ps(_mm_set1_ps(sg[i].frac), _mm_sub_ps(b, a)));
            x[i] = sg[i].x;
        }
#if defined(__AVX2__) && defined(__FMA__)
        for (int i = 0; i < n; i += 8) _mm256_store_ps(alpha + i, seg_alpha8(_mm256_load_ps(x + i)));
#else
        for (int i = 0; i < n; i++) alpha[i] = seg_alpha(x[i]);
#endif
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
                const float w = T * alpha[i];
                C = _mm_add_ps(C, _mm_mul_ps(_mm_set1_ps(w), col[i]));
                T -= w;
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
 * renders and for runs composited by cvr_runs_write_tile. */
static void put_tile(cvr_image_t *im, const float bgp[4], const float *accs, int x0, int y0, int w, int h)
{
    const __m128 bg = _mm_loadu_ps(bgp), one = _mm_set1_ps(1.0f), zero = _mm_setzero_ps();
    const __m128 k255 = _mm_set1_ps(255.0f), half = _mm_set1_ps(0.5f);
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++) {
            /* premultiplied: C + T bg.rgb, A + T bg.a; then straight 8-bit */
            const __m128 acc = _mm_loadu_ps(&accs[4 * (y * w + x)]);
            const __m128 T = _mm_shuffle_ps(acc, acc, 0xff);
            const __m128 base = _mm_blend_ps(acc, _mm_sub_ps(one, T), 0x8);   /* r g b A */
            const __m128 pre = _mm_add_ps(base, _mm_mul_ps(T, bg));
            const size_t o = 4 * ((size_t)(y0 + y) * im->width + (size_t)(x0 + x));
            if (im->rgbaf) _mm_storeu_ps(&im->rgbaf[o], pre);
            const float pa = _mm_cvtss_f32(_mm_shuffle_ps(pre, pre, 0xff));
            const __m128 inv = _mm_set1_ps(pa > 0 ? 1.0f / pa : 0.0f);
            __m128 v = _mm_blend_ps(_mm_mul_ps(pre, inv), pre, 0x8);          /* straight r g b, alpha */
            v = _mm_min_ps(_mm_max_ps(v, zero), one);
            const __m128i q = _mm_cvttps_epi32(_mm_add_ps(_mm_mul_ps(v, k255), half));
            const __m128i b8 = _mm_packus_epi16(_mm_packus_epi32(q, q), _mm_setzero_si128());
            const uint32_t px = (uint32_t)_mm_cvtsi128_si32(b8);
            memcpy(&im->rgba8[o], &px, 4);
        }
}

void cvr_compose_tile(const cvr_rctx_t *rc, cvr_wscratch_t *ws, int x0, int y0, int w, int h)
{
    put_tile(rc->img, rc->bg, ws->acc, x0, y0, w, h);
}

void cvr_runs_write_tile(cvr_image_t *im, const float background[4], const float *acc, int x0, int y0, int w,
                         int h)
{
    float bg[4];
    for (int i = 0; i < 3; i++) bg[i] = background[i] * background[3];   /* as the render does */
    bg[3] = background[3];
    put_tile(im, bg, acc, x0, y0, w, h);
}
