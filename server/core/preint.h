/* preint.h - the exact integral of a ray segment through a transfer
 * function (PROTOCOL §4's model), by partial pre-integration.
 *
 * Model: along a segment of world length d the scalar is linear from s_f
 * to s_b; colour c(s) and opacity a(s) are the transfer function's, and the
 * extinction sigma(s) = -ln(1 - a(s)) / unit_distance.  The segment adds
 * C = int c sigma T dt with T = exp(-int sigma): the limit of front-to-back
 * compositing with vanishing step.
 *
 * Compiled form: the scalar axis cut into pieces on which colour and sigma
 * are both linear in s (breakpoints of the TF's points, refined where the
 * colour space (Msh, Lab) or sigma = -ln(1-a) is not linear, to the bounds
 * below).  On one piece, with a = sigma_f L and b = sigma_b L (L the world
 * length in the piece), T = exp(-(a+b)/2) exactly and, integrating by parts
 * (sigma T = -dT/dt):
 *     C = c_b (1 - T) + (c_f - c_b) Q(a, b),  Q = 1 - int_0^1 T(u L) du,
 * Q from a 4-term series when (a+b)/2 < 0.5 (within 2.1e-4 (1 - T) there;
 * why so far: the series costs nothing more, every lane computes it, while
 * the table's lookups cost a vector's every lane where one needs it), else
 * from a 128 x 128 table over x = 1 - 1/sqrt(1 + a/2) (exact where a or b is
 * 0 or large: the table ends follow Q's asymptotics).  A segment is split at the pieces it
 * crosses (usually none: one piece, two lookups and an exp).
 *
 * Error (RENDERING.md derives it; test_preint checks it): colour refinement
 * <= CVR_PI_COLOR_TOL per channel, sigma refinement <= CVR_PI_SIGMA_TOL
 * relative (everywhere in a piece, not only where the builder checks it:
 * test_preint samples each densely; a piece's line meets the model at the
 * breakpoints, between them it may pass above or below), |dQ| <= 7e-4
 * (1 - T) per piece; <= 1/255 per pixel in all.
 * Opacity 1 over an interval is an opaque wall: a segment reaching it stops
 * there with the colour at its edge (no speckles).  Opacity reaching 1 at
 * a single point is not a wall (-ln(1-a) is integrable there): a is
 * clamped to 1 - 1e-6 in pieces that are not opaque throughout.
 *
 * Sizes: at most CVR_PI_MAX_PIECES pieces (48 bytes each, only those a
 * render touches are read), an index of CVR_PI_INDEX entries.
 */
#ifndef CVR_PREINT_H
#define CVR_PREINT_H

#include <immintrin.h>
#include <math.h>
#include <stdint.h>

#include "likely.h"

#define CVR_PI_MAX_PIECES 4096
#define CVR_PI_INDEX      2048
#define CVR_PI_COLOR_TOL  (0.5 / 255)   /* colour refinement, per channel */
#define CVR_PI_SIGMA_TOL  1e-3          /* sigma refinement, relative */
#define CVR_PI_AMAX       (1 - 1e-6)    /* opacity clamp outside opaque pieces */
#define CVR_PI_QN         128           /* Q table side */
#define CVR_PI_QK         2.0f          /* Q table axis scale */
#define CVR_PI_SERIES_TAU 0.5f          /* below: Q from its series */

/* One piece: at scalar s in it, (r, g, b, sigma) = v0 + (s - s0) dv.  An
 * opaque piece has sigma = +inf and dv = 0. */
typedef struct cvr_pi_piece {
    float v0[4] __attribute__((aligned(16)));
    float dv[4];
    float s0;
} cvr_pi_piece_t;

/* The compiled segment integrator.  Piece 0 is s < lo and piece n-1 is s >=
 * hi (constant: the end values, s0 = lo and hi); start[i] is piece i's
 * first scalar (s0 for the others), start[0] = -inf, start[n] = +inf.  index[m] is the piece holding lo + m /
 * minv. */
typedef struct cvr_preint {
    int            n;
    float          lo, hi, minv;
    uint16_t       index[CVR_PI_INDEX];
    float          start[CVR_PI_MAX_PIECES + 1];
    cvr_pi_piece_t piece[CVR_PI_MAX_PIECES];
} cvr_preint_t;

/* The transfer function as the model defines it, for cvr_preint_build:
 * rgb straight and opacity at s, right-continuous at steps (rgba[3] in [0,1]). */
typedef void (*cvr_pi_eval_fn)(void *arg, double s, double rgba[4]);

/* Build from the breakpoints bp[0..nbp) (sorted, duplicates allowed: steps),
 * the evaluator, the unit distance and whether the colour between
 * breakpoints is linear in RGB (else it is refined).  Returns 0, or -1 when
 * the refinement would need more than CVR_PI_MAX_PIECES pieces (the
 * transfer function is then built with coarser pieces and the bound does not
 * hold; cvr_tf_compile reports it). */
int cvr_preint_build(cvr_preint_t *pi, const double *bp, int nbp, cvr_pi_eval_fn eval, void *arg, double unit,
                     int rgb_linear);

/* Q(a, b) = 1 - int_0^1 exp(-a u - (b - a) u^2 / 2) du for a, b >= 0 finite
 * (the front-weight of a linear piece, see above). */
float cvr_preint_q(float a, float b);

/* The table behind cvr_preint_q (built once per process, thread-safe). */
const float *cvr_preint_qtable(void);

/* ---- per-segment evaluation (inline: the compositor's and the traversal's hot loop) ---- */

/* The piece holding s (right-continuous); NaN goes to piece 0. */
static inline int cvr_pi_find(const cvr_preint_t *pi, float s)
{
    __m128 u = _mm_set_ss((s - pi->lo) * pi->minv);
    u = _mm_min_ss(_mm_max_ss(u, _mm_setzero_ps()), _mm_set_ss((float)(CVR_PI_INDEX - 1)));
    int i = pi->index[(int)_mm_cvtss_f32(u)];
    if (!(s >= pi->lo)) return 0;
    while (pi->start[i + 1] <= s) i++;
    return i;
}

/* (x, y, z of rgb; w of a), in SSE2: builds for any x86-64 (-Dsimd=off),
 * where _mm_blend_ps (SSE4.1) is not there. */
static inline __m128 cvr_sel_w(__m128 rgb, __m128 a)
{
    const __m128 m = _mm_castsi128_ps(_mm_setr_epi32(0, 0, 0, -1));
    return _mm_or_ps(_mm_andnot_ps(m, rgb), _mm_and_ps(m, a));
}

/* v0 + (s - s0) dv in fused multiply-adds (exactly rounded: the 16-lane
 * walk's piece16 gets the same bits; without FMA instructions fmaf). */
static inline __m128 cvr_pi_at(const cvr_pi_piece_t *p, float s)
{
#ifdef __FMA__
    return _mm_fmadd_ps(_mm_set1_ps(s - p->s0), _mm_loadu_ps(p->dv), _mm_load_ps(p->v0));
#else
    const float d = s - p->s0;
    return _mm_setr_ps(fmaf(d, p->dv[0], p->v0[0]), fmaf(d, p->dv[1], p->v0[1]), fmaf(d, p->dv[2], p->v0[2]),
                       fmaf(d, p->dv[3], p->v0[3]));
#endif
}

/* exp(-x) for x >= 0 (relative error ~1e-7, 0 beyond x = 87): 2^t, t =
 * -x log2 e, the integer part in the exponent bits, 2^f by a degree-6 fit. */
static inline float cvr_pi_exp_neg(float x)
{
    float t = x * -1.44269504088896341f;
    if (!(t > -126.0f)) return 0.0f;
    const float n = __builtin_floorf(t), f = t - n, f2 = f * f;
    /* (fused multiply-adds: exactly rounded, the same bits in exp_neg16) */
    const float p01 = __builtin_fmaf(0.693146914f, f, 1.0f), p23 = __builtin_fmaf(0.0554821503f, f, 0.240230308f);
    const float p45 = __builtin_fmaf(0.00124379463f, f, 0.00967998526f), p6 = 0.000216834314f;
    const float p = __builtin_fmaf(f2, __builtin_fmaf(f2, __builtin_fmaf(f2, p6, p45), p23), p01);
    union { float f; int32_t i; } v = { .f = p };
    v.i += (int32_t)((uint32_t)(int32_t)n << 23);
    return v.f;
}

/* The series' coefficients: Q = sum of CVR_PI_Qij a^i c^j, c = (b - a) / 2
 * (from m1 - m2/2 + m3/6 - m4/24; test_preint checks the series against
 * the quadrature). */
#define CVR_PI_Q01 (1.0f / 3)
#define CVR_PI_Q02 (-1.0f / 10)
#define CVR_PI_Q03 (1.0f / 42)
#define CVR_PI_Q04 (-1.0f / 216)
#define CVR_PI_Q10 0.5f
#define CVR_PI_Q11 (-0.25f)
#define CVR_PI_Q12 (1.0f / 12)
#define CVR_PI_Q13 (-1.0f / 48)
#define CVR_PI_Q20 (-1.0f / 6)
#define CVR_PI_Q21 (1.0f / 10)
#define CVR_PI_Q22 (-1.0f / 28)
#define CVR_PI_Q30 (1.0f / 24)
#define CVR_PI_Q31 (-1.0f / 36)
#define CVR_PI_Q40 (-1.0f / 120)

/* Q for a piece: the series below CVR_PI_SERIES_TAU, else the table. */
static inline float cvr_pi_q(const float *qt, float a, float b)
{
    const float tau = 0.5f * (a + b);
    if (tau < CVR_PI_SERIES_TAU) {
        /* Q = m1 - m2/2 + m3/6 - m4/24, m_n = int_0^1 g^n, g = a u + c u^2
         * (the next term is below tau^5/120), as a polynomial in a whose
         * coefficients are polynomials in c, by Horner's rule in fused
         * multiply-adds (exactly rounded, so the 16-lane walk's q16 gets
         * the same bits): 16 operations where the moments took 41. */
        const float c = 0.5f * (b - a);
        const float p0 = c * __builtin_fmaf(c, __builtin_fmaf(c, __builtin_fmaf(c, CVR_PI_Q04, CVR_PI_Q03), CVR_PI_Q02), CVR_PI_Q01);
        const float p1 = __builtin_fmaf(c, __builtin_fmaf(c, __builtin_fmaf(c, CVR_PI_Q13, CVR_PI_Q12), CVR_PI_Q11), CVR_PI_Q10);
        const float p2 = __builtin_fmaf(c, __builtin_fmaf(c, CVR_PI_Q22, CVR_PI_Q21), CVR_PI_Q20);
        const float p3 = __builtin_fmaf(c, CVR_PI_Q31, CVR_PI_Q30);
        return __builtin_fmaf(a, __builtin_fmaf(a, __builtin_fmaf(a, __builtin_fmaf(a, CVR_PI_Q40, p3), p2), p1), p0);
    }
    const float sc = (float)(CVR_PI_QN - 1);
    float x = (1.0f - 1.0f / sqrtf(1.0f + a * (1.0f / CVR_PI_QK))) * sc;
    float y = (1.0f - 1.0f / sqrtf(1.0f + b * (1.0f / CVR_PI_QK))) * sc;
    x = x < sc ? x : sc, y = y < sc ? y : sc;   /* inf -> the last row */
    int i = (int)x, j = (int)y;
    i = i < CVR_PI_QN - 2 ? i : CVR_PI_QN - 2, j = j < CVR_PI_QN - 2 ? j : CVR_PI_QN - 2;
    const float fx = x - (float)i, fy = y - (float)j;
    const float *r0 = qt + i * CVR_PI_QN + j, *r1 = r0 + CVR_PI_QN;
    const float q0 = r0[0] + fy * (r0[1] - r0[0]), q1 = r1[0] + fy * (r1[1] - r1[0]);
    return q0 + fx * (q1 - q0);
}

/* One piece's contribution between scalars u_f (front) and u_b of world
 * length L: *C = premultiplied colour, returns T.  An opaque piece gives the
 * colour at u_f and T = 0. */
static inline float cvr_pi_piece_eval(const float *qt, const cvr_pi_piece_t *p, float uf, float ub, float L,
                                      __m128 *C)
{
    const __m128 vf = cvr_pi_at(p, uf), vb = cvr_pi_at(p, ub);
    const float sf = _mm_cvtss_f32(_mm_shuffle_ps(vf, vf, 0xff)), sb = _mm_cvtss_f32(_mm_shuffle_ps(vb, vb, 0xff));
    if (CVR_UNLIKELY(!(sf < INFINITY))) {   /* opaque: the colour where the ray meets it */
        *C = cvr_sel_w(vf, _mm_setzero_ps());
        return 0.0f;
    }
    const float a = sf * L, b = sb * L, T = cvr_pi_exp_neg(0.5f * (a + b));
    const float q = cvr_pi_q(qt, a, b);
    /* (vf - vb) q + vb (1 - T), the sum fused */
#ifdef __FMA__
    *C = _mm_fmadd_ps(_mm_sub_ps(vf, vb), _mm_set1_ps(q), _mm_mul_ps(vb, _mm_set1_ps(1.0f - T)));
#else
    {
        float f[4], b[4];
        _mm_storeu_ps(f, vf), _mm_storeu_ps(b, vb);
        for (int k = 0; k < 4; k++) f[k] = fmaf(f[k] - b[k], q, b[k] * (1.0f - T));
        *C = _mm_loadu_ps(f);
    }
#endif
    return T;
}

/* The whole segment s_f -> s_b, world length d: premultiplied colour in *C
 * (lane 3 undefined) and the transmittance returned. */
static inline float cvr_pi_segment(const cvr_preint_t *pi, const float *qt, float s_f, float s_b, float d,
                                   __m128 *C)
{
    const int i_f = cvr_pi_find(pi, s_f), i_b = cvr_pi_find(pi, s_b);
    if (CVR_LIKELY(i_f == i_b)) return cvr_pi_piece_eval(qt, &pi->piece[i_f], s_f, s_b, d, C);
    /* across pieces: front to back, each part's length in proportion to its scalar span */
    const float k = d / __builtin_fabsf(s_b - s_f);
    const int step = i_b > i_f ? 1 : -1;
    __m128 acc = _mm_setzero_ps();
    float T = 1.0f, u = s_f;
    for (int i = i_f;; i += step) {
        const float v = i == i_b ? s_b : step > 0 ? pi->start[i + 1] : pi->start[i];
        __m128 c;
        const float t = cvr_pi_piece_eval(qt, &pi->piece[i], u, v, k * __builtin_fabsf(v - u), &c);
        acc = _mm_add_ps(acc, _mm_mul_ps(_mm_set1_ps(T), c));
        T *= t;
        if (i == i_b || T == 0.0f) break;
        u = v;
    }
    *C = acc;
    return T;
}

/* Optical depth of the segment s_f -> s_b, world length d, as
 * cvr_pi_segment integrates it: within one piece 0.5 (sigma_f + sigma_b) d;
 * across pieces the sum, front to back, of each part's 0.5 (a + b) (the
 * exponent of its transmittance, at cvr_pi_segment's lengths and sigmas;
 * the 16-lane walk sums the same terms); +inf if it reaches an opaque
 * piece. */
static inline float cvr_pi_sigma(const cvr_pi_piece_t *p, float s)   /* lane 3 of cvr_pi_at */
{
    return __builtin_fmaf(s - p->s0, p->dv[3], p->v0[3]);
}

static inline float cvr_pi_tau(const cvr_preint_t *pi, float s_f, float s_b, float d)
{
    const int i_f = cvr_pi_find(pi, s_f), i_b = cvr_pi_find(pi, s_b);
    if (CVR_LIKELY(i_f == i_b)) {   /* inf for an opaque piece */
        const cvr_pi_piece_t *p = &pi->piece[i_f];
        return 0.5f * (cvr_pi_sigma(p, s_f) + cvr_pi_sigma(p, s_b)) * d;
    }
    const float k = d / __builtin_fabsf(s_b - s_f);
    const int step = i_b > i_f ? 1 : -1;
    float tau = 0.0f, u = s_f;
    for (int i = i_f;; i += step) {
        const cvr_pi_piece_t *p = &pi->piece[i];
        const float v = i == i_b ? s_b : step > 0 ? pi->start[i + 1] : pi->start[i], L = k * __builtin_fabsf(v - u);
        const float sf = cvr_pi_sigma(p, u), sb = cvr_pi_sigma(p, v);
        tau += sf < INFINITY ? 0.5f * (sf * L + sb * L) : INFINITY;
        if (i == i_b) return tau;
        u = v;
    }
}

#endif
