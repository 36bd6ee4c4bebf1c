/* test_preint.c - the exact segment integral (preint.h) against numerical
 * integrals computed here, independently of its tables:
 *   - Q(a, b) against adaptive Simpson in long double, a and b from 0 to
 *     1e6, and densely where its series gives way to its table: |dQ| <=
 *     7e-4 (1 - e^-tau) (the bound RENDERING.md states);
 *   - whole segments through random transfer functions (narrow peaks up to
 *     opacity 1, steps, colour ramps, opaque plateaus; seeded) against
 *     front-to-back compositing with 10000 sub-steps (400000 where that
 *     sum is in doubt) of the model evaluated from the points here: colour
 *     and alpha within 1/255;
 *   - the optical depth cvr_pi_tau agrees with the segment's transmittance;
 *   - every compiled piece within the tolerances at 64 points inside it
 *     (the builder checks a few), for presets, random colour maps in
 *     Diverging and Lab and random opacities;
 *   - opacity 1 over an interval is an opaque wall (alpha exactly 1, the
 *     colour at its edge); opacity 1 at a single point is not.
 */
#include <float.h>

#include "preint.h"
#include "testutil.h"
#include "tf.h"

/* ---- Q by adaptive Simpson ------------------------------------------------- */
typedef long double ld;

static ld qf(ld a, ld b, ld u) { return -expm1l(-(a * u + 0.5L * (b - a) * u * u)); }

static ld simpson(ld a, ld b, ld x0, ld x1, ld f0, ld fm, ld f1, ld whole, int depth)
{
    const ld m = 0.5L * (x0 + x1), l = 0.5L * (x0 + m), r = 0.5L * (m + x1);
    const ld fl = qf(a, b, l), fr = qf(a, b, r);
    const ld left = (m - x0) / 6 * (f0 + 4 * fl + fm), right = (x1 - m) / 6 * (fm + 4 * fr + f1);
    if (depth > 48 || fabsl(left + right - whole) < 1e-13L * (x1 - x0 + 1e-30L)) return left + right;
    return simpson(a, b, x0, m, f0, fl, fm, left, depth + 1) + simpson(a, b, m, x1, fm, fr, f1, right, depth + 1);
}

static double q_ref(double a, double b)
{
    const ld f0 = qf(a, b, 0), fm = qf(a, b, 0.5L), f1 = qf(a, b, 1);
    return (double)simpson(a, b, 0, 1, f0, fm, f1, (f0 + 4 * fm + f1) / 6, 0);
}

static uint64_t rng = 0x9e3779b97f4a7c15ull;   /* the seed */
static double urand(void) { return tu_urand(&rng); }

static void check_q(void)
{
    double worst = 0, wa = 0, wb = 0, worst_abs = 0;
    int bad = 0;
    for (int n = 0; n < 20000; n++) {
        double a = exp(-14 + 28 * urand()), b = exp(-14 + 28 * urand());
        if (n % 5 == 1) a = 0;
        if (n % 5 == 2) b = 0;
        if (n % 5 == 3) b = a * (1 + 1e-3 * urand());
        const double ref = q_ref(a, b), got = cvr_preint_q((float)a, (float)b);
        const double e = fabs(got - ref), al = -expm1(-0.5 * (a + b));
        if (e > worst_abs) worst_abs = e;
        if (al > 0 && e / al > worst) worst = e / al, wa = a, wb = b;
        if (e > 7e-4 * al + 1e-7 && bad++ < 3) fprintf(stderr, "  Q(%g, %g) = %.7g, integral %.7g\n", a, b, got, ref);
    }
    printf("  Q(a, b): max |dQ| %.2e, max |dQ| / (1 - T) %.2e (at a %.3g b %.3g), 20000 points\n", worst_abs, worst,
           wa, wb);
    TU_CHECK(bad == 0, "Q: %d points off by more than 7e-4 (1 - T)", bad);
}

/* Q where the series gives way to the table (CVR_PI_SERIES_TAU): tau =
 * (a + b) / 2 on a grid from 0.01 to 1 across it, the front's share of the
 * optical depth from 0 to 1 - the series' remainder grows as tau^5, so a
 * threshold set beyond where it holds the bound fails here. */
static void check_q_seam(void)
{
    double worst = 0, wt = 0;
    int bad = 0;
    for (int n = 1; n <= 100; n++)
        for (int k = 0; k <= 100; k++) {
            const float tau = 0.01f * (float)n, a = 2 * tau * 0.01f * (float)k, b = 2 * tau - a;
            const double ref = q_ref(a, b), got = cvr_preint_q(a, b), al = -expm1(-0.5 * ((double)a + b));
            const double e = fabs(got - ref) / al;
            if (e > worst) worst = e, wt = tau;
            if (e > 7e-4 && bad++ < 3) fprintf(stderr, "  Q(%g, %g) = %.7g, integral %.7g\n", a, b, got, ref);
        }
    printf("  Q(a, b) across the series' threshold %.2f: max |dQ| / (1 - T) %.2e (at tau %.2f), 10100 points\n",
           (double)CVR_PI_SERIES_TAU, worst, wt);
    TU_CHECK(bad == 0, "Q at the series' threshold: %d points off by more than 7e-4 (1 - T)", bad);
}

/* Front-to-back compositing with m equal sub-steps (midpoint samples). */
static void reference(const tu_tf_t *t, double sf, double sb, double d, int m, double out[4])
{
    double C[3] = { 0, 0, 0 }, T = 1;
    for (int k = 0; k < m && T > 0; k++) {
        double v[4];
        tu_tf_eval((void *)t, sf + (sb - sf) * (k + 0.5) / m, v);
        const double al = v[3] >= 1 ? 1 : -expm1(log1p(-v[3]) * (d / m) / t->unit);
        for (int c = 0; c < 3; c++) C[c] += T * al * v[c];
        T *= 1 - al;
    }
    out[0] = C[0], out[1] = C[1], out[2] = C[2], out[3] = 1 - T;
}

static cvr_preint_t pi;

static void check_segments(void)
{
    const float *qt = cvr_preint_qtable();
    double worst = 0, worst_tau = 0;
    int bad = 0, bad_tau = 0, nseg = 0, maxpieces = 0;
    for (int f = 0; f < 60; f++) {
        tu_tf_t t;
        tu_tf_random(&t, f % 3 == 0, &rng);
        double bp[160];
        const int nbp = tu_tf_breaks(&t, bp);
        int rc = cvr_preint_build(&pi, bp, nbp, tu_tf_eval, &t, t.unit, 1);
        TU_CHECK(rc == 0, "tf %d: build overflow", f);
        if (pi.n > maxpieces) maxpieces = pi.n;
        for (int k = 0; k < 150; k++) {
            double sf = -0.1 + 1.2 * urand(), sb = urand() < 0.2 ? sf : -0.1 + 1.2 * urand();
            if (k % 7 == 0) sb = sf + 0.01 * (urand() - 0.5);   /* short spans: one or two pieces */
            sf = (float)sf, sb = (float)sb;
            const double d = exp(log(1e-3) + urand() * log(1e4));
            __m128 C;
            const float T = cvr_pi_segment(&pi, qt, (float)sf, (float)sb, (float)d, &C);
            float c[4];
            _mm_storeu_ps(c, C);
            double ref[4];
            reference(&t, sf, sb, d, 10000, ref);
            double e = fabs((1 - T) - ref[3]);
            for (int ch = 0; ch < 3; ch++) e = tu_worse(e, fabs(c[ch] - ref[ch]));
            if (e > 0.25 / 255) {   /* the 10000-step sum itself may be that far off: refine it */
                reference(&t, sf, sb, d, 400000, ref);
                e = fabs((1 - T) - ref[3]);
                for (int ch = 0; ch < 3; ch++) e = tu_worse(e, fabs(c[ch] - ref[ch]));
            }
            nseg++;
            if (e > worst) worst = e;
            if (e > 1.0 / 255 && bad++ < 4)
                fprintf(stderr, "  tf %d segment %.6f -> %.6f d %.4g: rgba %.4f %.4f %.4f %.4f, reference %.4f %.4f "
                        "%.4f %.4f\n", f, sf, sb, d, c[0], c[1], c[2], 1 - T, ref[0], ref[1], ref[2], ref[3]);
            /* optical depth: the same integral */
            const float tau = cvr_pi_tau(&pi, (float)sf, (float)sb, (float)d);
            const double want = T > 0 ? -log((double)T) : INFINITY;
            const double et = want < 60 ? fabs(tau - want) / fmax(1, want) : (tau >= 60 ? 0 : 1);
            if (et > worst_tau) worst_tau = et;
            if (et > 2e-3 && bad_tau++ < 3)
                fprintf(stderr, "  tf %d segment %.6f -> %.6f d %.4g: tau %.6g, -ln T %.6g\n", f, sf, sb, d, tau, want);
        }
    }
    printf("  segments: %d through 60 random transfer functions (up to %d pieces): max error %.2e = %.2f/255; "
           "optical depth max relative error %.1e\n", nseg, maxpieces, worst, worst * 255, worst_tau);
    TU_CHECK(bad == 0, "segments: %d of %d off by more than 1/255", bad, nseg);
    TU_CHECK(bad_tau == 0, "segments: %d optical depths disagree with the transmittance", bad_tau);
}

/* Opacity 1 on [0.4, 0.6] (a wall), 1 at the single point 0.2 (not one). */
static void check_opaque(void)
{
    tu_tf_t t = { .nc = 2, .no = 7, .unit = 1 };
    const double c[2][4] = { { 0, 1, 0, 0 }, { 1, 0, 0, 1 } };
    const double o[7][2] = { { 0, 0 }, { 0.1, 0 }, { 0.2, 1 }, { 0.3, 0 }, { 0.4, 1 }, { 0.6, 1 }, { 1, 0 } };
    memcpy(t.c, c, sizeof c), memcpy(t.o, o, sizeof o);
    double bp[9];
    const int nbp = tu_tf_breaks(&t, bp);
    cvr_preint_build(&pi, bp, nbp, tu_tf_eval, &t, 1, 1);
    const float *qt = cvr_preint_qtable();
    __m128 C;
    float v[4];
    /* into the wall from below: stops at 0.4 with the colour there */
    float T = cvr_pi_segment(&pi, qt, 0.35f, 0.5f, 1e-4f, &C);
    _mm_storeu_ps(v, C);
    double ref[4];
    reference(&t, 0.35, 0.4, 1e-4 * (0.05 / 0.15), 2000, ref);
    const double want_r = ref[0] + (1 - ref[3]) * 0.6, want_b = ref[2] + (1 - ref[3]) * 0.4;
    TU_CHECK(T == 0 && fabs(v[0] - want_r) < 1e-4 && fabs(v[2] - want_b) < 1e-4,
             "wall from below: T %g rgb %.5f %.5f %.5f (want r %.5f b %.5f)", T, v[0], v[1], v[2], want_r, want_b);
    /* a tiny step inside the wall is opaque too; from above it stops at 0.6 */
    T = cvr_pi_segment(&pi, qt, 0.5f, 0.5f, 1e-6f, &C);
    TU_CHECK(T == 0, "inside the wall: T %g", T);
    TU_CHECK(cvr_pi_tau(&pi, 0.7f, 0.3f, 1) == INFINITY && cvr_pi_tau(&pi, 0.5f, 0.5f, 1e-6f) == INFINITY,
             "wall: optical depth not infinite");
    T = cvr_pi_segment(&pi, qt, 0.7f, 0.3f, 1.0f, &C);
    _mm_storeu_ps(v, C);
    reference(&t, 0.7, 0.6, 0.25, 20000, ref);
    TU_CHECK(T == 0 && fabs(v[0] - (ref[0] + (1 - ref[3]) * 0.4)) < 1e-3, "wall from above: T %g r %.5f", T, v[0]);
    /* through the single point of opacity 1: finite, as the integral */
    T = cvr_pi_segment(&pi, qt, 0.15f, 0.25f, 0.05f, &C);
    reference(&t, 0.15, 0.25, 0.05, 200000, ref);
    TU_CHECK(T > 0 && fabs((1 - T) - ref[3]) < 1.0 / 255, "point of opacity 1: alpha %.5f, integral %.5f", 1 - T,
             ref[3]);
    printf("  opacity 1 on an interval is a wall (alpha 1, colour at its edge); at a point it is integrable\n");
}

/* The colour bar's points (cvr_tf_preset_colors, GET /v1/presets "colors"):
 * interpolated linearly in RGB they are the preset's colour map in its own
 * colour space (the model, from the points) within the refinement
 * tolerance, and they are what the renderer integrates (cvr_tf_eval, the
 * compiled pieces, under a constant opacity; another opacity refines the
 * pieces elsewhere, within the same tolerance of the model).  For contrast, the preset's RGBPoints interpolated in
 * RGB miss a Diverging or Lab preset by far more. */
static void lerp_at(const double *pts, int n, double s, double out[3])
{
    if (s >= pts[4 * (n - 1)]) {   /* right-continuous: from the last point on, its colour */
        for (int c = 0; c < 3; c++) out[c] = pts[4 * (n - 1) + 1 + c];
        return;
    }
    int i = 0;
    while (i < n - 2 && pts[4 * (i + 1)] <= s) i++;
    const double s0 = pts[4 * i], s1 = pts[4 * (i + 1)], t = s1 > s0 ? (s - s0) / (s1 - s0) : 0;
    for (int c = 0; c < 3; c++) out[c] = pts[4 * i + 1 + c] + t * (pts[4 * (i + 1) + 1 + c] - pts[4 * i + 1 + c]);
}

static void check_colour_bar(void)
{
    static double col[4 * CVR_PI_MAX_PIECES];
    const char *const *names = cvr_tf_preset_names();
    double worst_model = 0, worst_pieces = 0, worst_rgb = 0;
    const char *worst_rgb_name = "";
    int npresets = 0, min_pts = 1 << 30, max_pts = 0;
    cvr_tf_t *tf = malloc(sizeof *tf);
    for (int p = 0; names[p]; p++, npresets++) {
        const int n = cvr_tf_preset_colors(names[p], col, CVR_PI_MAX_PIECES);
        TU_CHECK(n >= 2, "%s: %d colour points", names[p], n);
        if (n < 2) continue;
        min_pts = n < min_pts ? n : min_pts, max_pts = n > max_pts ? n : max_pts;
        cvr_tf_init(tf);
        cvr_tf_set_preset(tf, names[p], NULL);
        const double *rp = tf->rgb;
        const int nr = tf->n_rgb;
        double rgbp[4 * CVR_TF_MAX_POINTS];
        memcpy(rgbp, rp, sizeof(double) * 4 * (size_t)nr);
        const float range[2] = { (float)rgbp[0], (float)rgbp[4 * (nr - 1)] };
        const double op[4] = { range[0], 0.5, range[1], 0.5 };   /* another opacity refines other pieces */
        cvr_tf_set_opacity(tf, op, 2, "opacity_points", NULL);
        cvr_tf_compile(tf, range, NULL);
        TU_CHECK(col[0] == range[0] && col[4 * (n - 1)] == range[1], "%s: the points span the preset's range",
                 names[p]);
        for (int k = 0; k <= 2000; k++) {
            const double s = range[0] + (range[1] - range[0]) * k / 2000.0;
            double bar[3], model[4], pieces[4], naive[3];
            lerp_at(col, n, s, bar);
            cvr_tf_eval_model(tf, s, model);
            cvr_tf_eval(tf, s, pieces);
            if (nr >= 2) lerp_at(rgbp, nr, s, naive);
            for (int c = 0; c < 3; c++) {
                worst_model = tu_worse(worst_model, fabs(bar[c] - model[c]));
                worst_pieces = tu_worse(worst_pieces, fabs(bar[c] - pieces[c]));
                if (nr >= 2 && fabs(naive[c] - model[c]) > worst_rgb)
                    worst_rgb = fabs(naive[c] - model[c]), worst_rgb_name = names[p];
            }
        }
    }
    free(tf);
    printf("  colour bar points of %d presets (%d..%d each): vs the colour-space model max %.3f/255, vs the "
           "renderer's pieces %.4f/255; RGBPoints interpolated in RGB would be off by %.1f/255 (%s)\n",
           npresets, min_pts, max_pts, 255 * worst_model, 255 * worst_pieces, 255 * worst_rgb, worst_rgb_name);
    TU_CHECK(worst_model <= CVR_PI_COLOR_TOL + 1e-6, "colour bar vs model: %.3f/255", 255 * worst_model);
    TU_CHECK(worst_pieces <= 1e-5, "colour bar vs the renderer's pieces: %.5f/255", 255 * worst_pieces);
    TU_CHECK(worst_rgb > 4.0 / 255, "a bar from RGBPoints in RGB would differ visibly (%.1f/255)", 255 * worst_rgb);
}

/* cvr_tf_compile_cached gives the bytes of cvr_tf_compile: presets at two
 * ranges, with and without opacity points, each three times running (kept
 * ones found again), more of them than are kept (the oldest replaced), and
 * the same opacity points but one value. */
static void check_compile_cached(void)
{
    const char *const *names = cvr_tf_preset_names();
    cvr_tf_t *a = malloc(sizeof *a), *b = malloc(sizeof *b);
    int differ = 0, cases = 0;
    for (int p = 0; names[p] && p < 6; p++)
        for (int r = 0; r < 2; r++)
            for (int pass = 0; pass < 3; pass++) {
                const float range[2] = { r ? -2.5f : 0.1926f, r ? 7.0f : 4.9775f };
                cvr_tf_init(a);
                cvr_tf_set_preset(a, names[p], NULL);
                if (p % 2) {
                    const double op[6] = { range[0], 0.0, 0.5 * (range[0] + range[1]), pass == 2 ? 0.3 : 0.2, range[1], 0.6 };
                    cvr_tf_set_opacity(a, op, 3, "opacity_points", NULL);
                }
                memcpy(b, a, sizeof *a);
                TU_CHECK(cvr_tf_compile(a, range, NULL) == 0 && cvr_tf_compile_cached(b, range, NULL) == 0,
                         "%s: compiles", names[p]);
                differ += memcmp(a, b, sizeof *a) != 0;
                cases++;
            }
    free(a);
    free(b);
    printf("  cached compile: %d of %d transfer functions differ from a fresh compile\n", differ, cases);
    TU_CHECK(differ == 0 && cases > 12, "cached compile: %d of %d differ", differ, cases);
}

/* ---- the placement of the pieces, sampled densely -------------------------
 * Every compiled piece against the model at 64 points inside it (the
 * builder checks a few per piece; between them nothing else holds it): the
 * colour within CVR_PI_COLOR_TOL per channel, sigma within CVR_PI_SIGMA_TOL
 * relative (both plus float rounding).  Pieces at the builder's resolution
 * floor (1e-7 of |s|: where opacity reaches 1 at a point, sigma's log
 * singularity) are exempt.  Presets (their colour spaces) under several
 * opacities at three ranges and random colour maps in Diverging and Lab
 * through cvr_tf_compile, and the random transfer functions above through
 * cvr_preint_build. */
typedef struct dense {
    double worst_c, worst_s;   /* in units of the tolerances */
    int    pieces, bad;
    const char *what;
} dense_t;

static void dense_pieces(dense_t *d, const cvr_preint_t *p, cvr_pi_eval_fn eval, void *arg, double unit, int rgb_linear)
{
    for (int i = 1; i + 1 < p->n; i++) {
        const cvr_pi_piece_t *q = &p->piece[i];
        const double s0 = q->s0, s1 = p->start[i + 1];
        if (!(q->v0[3] < INFINITY) || s1 - s0 <= 4e-7 * (fabs(s0) + fabs(s1))) continue;
        d->pieces++;
        for (int j = 1; j < 64; j++) {
            const float s = (float)(s0 + (s1 - s0) * j / 64.0);
            if (!(s > s0 && s < s1)) continue;
            float v[4];
            _mm_storeu_ps(v, cvr_pi_at(q, s));
            double m[4];
            eval(arg, s, m);
            const double a = m[3] < 0 ? 0 : m[3] > CVR_PI_AMAX ? CVR_PI_AMAX : m[3], sig = -log1p(-a) / unit;
            double ec = 0;
            if (!rgb_linear)
                for (int c = 0; c < 3; c++) ec = tu_worse(ec, fabs(v[c] - m[c]) / CVR_PI_COLOR_TOL);
            /* float rounding: of v0 + (s - s0) dv, and of the piece's start to float (an ulp of s times
             * the slope: where sigma is steep, near opacity 1, or small next to a large s) */
            const double slack = 4 * FLT_EPSILON * (fabs(q->v0[3]) + fabs((s - s0) * q->dv[3])) +
                                 2 * FLT_EPSILON * fabs((double)s) * fabs((double)q->dv[3]);
            const double es = fabs(v[3] - sig) / (CVR_PI_SIGMA_TOL * sig + 1e-12 / unit + slack);
            d->worst_c = tu_worse(d->worst_c, ec), d->worst_s = tu_worse(d->worst_s, es);
            if ((ec > 1 + 1e-4 || es > 1) && d->bad++ < 4)
                fprintf(stderr, "  %s: piece %d [%.9g, %.9g) at %.9g: rgb %.6f %.6f %.6f sigma %.7g, model %.6f %.6f "
                        "%.6f sigma %.7g\n", d->what, i, s0, s1, s, v[0], v[1], v[2], v[3], m[0], m[1], m[2], sig);
        }
    }
}

static void tf_model(void *arg, double s, double rgba[4]) { cvr_tf_eval_model(arg, s, rgba); }

static void check_placement(void)
{
    dense_t d = { 0 };
    const char *const *names = cvr_tf_preset_names();
    cvr_tf_t *tf = malloc(sizeof *tf);
    int ntf = 0;
    for (int p = 0; names[p]; p++)
        for (int r = 0; r < 3; r++)
            for (int o = 0; o < 5; o++) {
                /* [0, 1]: s near 0 where opacity starts from 0 or 1, float rounding of s harmless */
                const float range[2] = { r == 2 ? 0.0f : r ? -2.5f : 0.1926f, r == 2 ? 1.0f : r ? 7.0f : 4.9775f };
                const double lo = range[0], hi = range[1], m = 0.5 * (lo + hi);
                cvr_tf_init(tf);
                cvr_tf_set_preset(tf, names[p], NULL);
                if (o == 1) {   /* constant: the colour space's pieces only */
                    const double op[4] = { lo, 0.5, hi, 0.5 };
                    cvr_tf_set_opacity(tf, op, 2, "opacity_points", NULL);
                } else if (o == 2) {   /* up to opacity 1 at a point and back */
                    const double op[6] = { lo, 0.0, m, 1.0, hi, 0.05 };
                    cvr_tf_set_opacity(tf, op, 3, "opacity_points", NULL);
                } else if (o == 3) {   /* small opacities, a step */
                    const double op[8] = { lo, 1e-3, m, 0.02, m, 0.3, hi, 0.9 };
                    cvr_tf_set_opacity(tf, op, 4, "opacity_points", NULL);
                } else if (o == 4) {   /* from opacity 1 down (through the clamp 1 - 1e-6) */
                    const double op[4] = { lo, 1.0, hi, 0.0 };
                    cvr_tf_set_opacity(tf, op, 2, "opacity_points", NULL);
                }   /* o == 0: the default ramp 0 -> 0.5 */
                cvr_tf_compile(tf, range, NULL);
                d.what = names[p];
                dense_pieces(&d, &tf->pi, tf_model, tf, tf->unit_distance, !tf->diverging && !tf->lab);
                ntf++;
            }
    for (int f = 0; f < 40; f++) {   /* random colour points in Diverging and Lab, random opacity points */
        double rgb[4 * 8], op[2 * 12];
        const int nc = 2 + (int)(6 * urand()), no = 2 + (int)(10 * urand());
        for (int k = 0; k < nc; k++) {
            rgb[4 * k] = k == 0 ? 0 : k == nc - 1 ? 1 : rgb[4 * (k - 1)] + (1 - rgb[4 * (k - 1)]) * urand() * 0.6;
            for (int c = 1; c < 4; c++) rgb[4 * k + c] = urand();
        }
        for (int k = 0; k < no; k++)
            op[2 * k] = k == 0 ? 0 : k == no - 1 ? 1 : op[2 * (k - 1)] + (1 - op[2 * (k - 1)]) * urand() * 0.5,
                   op[2 * k + 1] = urand() < 0.15 ? 1.0 : urand() < 0.2 ? 0.0 : urand();
        cvr_tf_init(tf);
        TU_CHECK(cvr_tf_set_rgb(tf, rgb, nc, "rgb_points", NULL) == 0 &&
                 cvr_tf_set_opacity(tf, op, no, "opacity_points", NULL) == 0, "random tf %d: points", f);
        tf->diverging = f % 2 == 0, tf->lab = f % 2 == 1;
        const float range[2] = { 0, 1 };
        cvr_tf_compile(tf, range, NULL);
        d.what = tf->lab ? "random Lab" : "random Diverging";
        dense_pieces(&d, &tf->pi, tf_model, tf, tf->unit_distance, 0);
        ntf++;
    }
    free(tf);
    for (int f = 0; f < 60; f++) {
        tu_tf_t t;
        tu_tf_random(&t, f % 3 == 0, &rng);
        double bp[160];
        const int nbp = tu_tf_breaks(&t, bp);
        cvr_preint_build(&pi, bp, nbp, tu_tf_eval, &t, t.unit, 1);
        d.what = "random";
        dense_pieces(&d, &pi, tu_tf_eval, &t, t.unit, 1);
        ntf++;
    }
    printf("  placement: %d pieces of %d transfer functions at 64 points each: max colour error %.3f x "
           "CVR_PI_COLOR_TOL, max sigma error %.3f x CVR_PI_SIGMA_TOL (relative)\n", d.pieces, ntf, d.worst_c,
           d.worst_s);
    TU_CHECK(d.bad == 0, "placement: %d samples beyond the tolerances", d.bad);
}

int main(void)
{
    printf("pre-integration (preint.h):\n");
    check_q();
    check_q_seam();
    check_segments();
    check_opaque();
    check_placement();
    check_colour_bar();
    check_compile_cached();
    return tu_summary("test_preint");
}
