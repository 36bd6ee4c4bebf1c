/* preint.c - building the segment integrator (preint.h): the pieces of a
 * transfer function and the table of Q.
 *
 * Pieces: from each breakpoint on, greedily the longest straight line
 * that stays within the tolerances of the exact model (colour in its colour
 * space, sigma = -ln(1 - a) / unit) at up to 8 checks, its width guessed
 * from the last piece's error ("placement" below).  Q table: Q(a, b) on a
 * 128 x 128 grid of x = 1 - 1/sqrt(1 + a/2), by Gauss-Legendre quadrature of
 * the integral up to where its exponent reaches 40 (e^-40 is below float
 * resolution), built once per process (~1 M exps, a few ms).
 */
#include "preint.h"

#include <float.h>
#include <pthread.h>
#include <string.h>

/* ---- Q table -------------------------------------------------------------- */

static float qtab[CVR_PI_QN * CVR_PI_QN];
static pthread_once_t qonce = PTHREAD_ONCE_INIT;

static const double GLX[8] = { -0.96028985649753623, -0.79666647741362674, -0.52553240991632899,
                               -0.18343464249564980, 0.18343464249564980,  0.52553240991632899,
                               0.79666647741362674,  0.96028985649753623 };
static const double GLW[8] = { 0.10122853629037626, 0.22238103445337447, 0.31370662789644383,
                               0.36268378337836198, 0.36268378337836198, 0.31370662789644383,
                               0.22238103445337447, 0.10122853629037626 };

/* Q(a, b) in double: int_0^1 (1 - e^-g), g(u) = a u + (b - a) u^2 / 2
 * (increasing), split at U where g reaches 40 (beyond, 1 - e^-g is 1). */
static double q_exact(double a, double b)
{
    const double c = 0.5 * (b - a), G = 40.0;
    double U = 1.0;
    if (a + c > G) {   /* g(1) > G: the root of c u^2 + a u - G in (0, 1) */
        U = fabs(c) < 1e-12 * a ? G / a : (-a + sqrt(a * a + 4 * c * G)) / (2 * c);
        if (!(U > 0 && U < 1)) U = 1.0;
    }
    const int m = 8;   /* g grows by at most 5 per interval: GL8 error ~1e-7 */
    double s = 0;
    for (int k = 0; k < m; k++) {
        const double lo = U * k / m, h = 0.5 * U / m, mid = lo + h;
        for (int q = 0; q < 8; q++) {
            const double u = mid + h * GLX[q];
            s += GLW[q] * h * (1.0 - exp(-(a * u + c * u * u)));   /* double: no cancellation that matters */
        }
    }
    return s + (1.0 - U);
}

/* Node x of the table axis -> a (x = 1 is +inf). */
static double axis_value(int i)
{
    const double x = (double)i / (CVR_PI_QN - 1);
    return i == CVR_PI_QN - 1 ? INFINITY : CVR_PI_QK * (1.0 / ((1 - x) * (1 - x)) - 1.0);
}

static void qtab_build(void)
{
    for (int i = 0; i < CVR_PI_QN; i++)
        for (int j = 0; j < CVR_PI_QN; j++) {
            const double a = axis_value(i), b = axis_value(j);
            /* either end infinitely thick: nothing gets through past the front */
            qtab[i * CVR_PI_QN + j] = (float)(isinf(a) || isinf(b) ? 1.0 : q_exact(a, b));
        }
}

const float *cvr_preint_qtable(void)
{
    pthread_once(&qonce, qtab_build);
    return qtab;
}

float cvr_preint_q(float a, float b) { return cvr_pi_q(cvr_preint_qtable(), a, b); }

/* ---- pieces ----------------------------------------------------------------- */

typedef struct build {
    cvr_preint_t  *pi;
    cvr_pi_eval_fn eval;
    void          *arg;
    double         unit, ctol, stol;
    int            rgb_linear, overflow;
} build_t;

/* (r, g, b, sigma) of the model at s; *opaque when a = 1 there; the opacity
 * before the clamp in *alpha (if not NULL). */
static void model_a(const build_t *b, double s, double v[4], int *opaque, double *alpha)
{
    double rgba[4];
    b->eval(b->arg, s, rgba);
    double a = rgba[3] < 0 ? 0 : rgba[3];
    *opaque = a >= 1;
    if (alpha) *alpha = a;
    if (a > CVR_PI_AMAX) a = CVR_PI_AMAX;
    v[0] = rgba[0], v[1] = rgba[1], v[2] = rgba[2];
    v[3] = -log1p(-a) / b->unit;
}

static void model(const build_t *b, double s, double v[4], int *opaque) { model_a(b, s, v, opaque, NULL); }

static void add_piece(build_t *b, double x0, double x1, const double v0[4], const double v1[4], int opaque)
{
    cvr_preint_t *pi = b->pi;
    if ((float)x0 == (float)x1) return;   /* below float resolution: nothing samples it */
    if (pi->n >= CVR_PI_MAX_PIECES - 1) {
        b->overflow = 1;
        return;
    }
    cvr_pi_piece_t *p = &pi->piece[pi->n++];
    const double w = x1 - x0;
    for (int c = 0; c < 4; c++) {
        p->v0[c] = (float)v0[c];
        p->dv[c] = w > 0 ? (float)((v1[c] - v0[c]) / w) : 0.0f;
    }
    if (opaque) p->v0[3] = INFINITY, p->dv[3] = 0;
    p->s0 = (float)x0;
}

/* An outer piece: constant values from s0 on (room is kept for it). */
static void add_const(cvr_preint_t *pi, double s0, const double v[4], int opaque)
{
    cvr_pi_piece_t *p = &pi->piece[pi->n++];
    for (int c = 0; c < 4; c++) p->v0[c] = (float)v[c], p->dv[c] = 0;
    if (opaque) p->v0[3] = INFINITY;
    p->s0 = (float)s0;
}

/* ---- placement ---------------------------------------------------------------
 * Greedy, piece by piece from each breakpoint: a candidate end is guessed
 * from the last piece's error (it grows as the width squared), the straight
 * line to it is checked against the model, and a failing guess shrinks by
 * the same rule (a failing candidate usually costs two evaluations: its end
 * and its middle, checked first).  Why not halving: dyadic widths are up to
 * twice too narrow (halving cuts Cool to Warm into 42 pieces, this into 28;
 * past 32 pieces the 16-lane walk's table lookups are slower, and more
 * pieces, more segments crossing them).
 *
 * Checks: 1/2, 1/4, 3/4 of the candidate; 1/32 from an end where sigma is
 * below a quarter of the other end's (sigma's relative error peaks at such an
 * end, not inside); then, unless those were all below PI_SKIP, 1/8, 3/8, 5/8
 * and 7/8.  A candidate passes at PI_ACCEPT of the tolerances: the margin for
 * the error between checks (a parabola's peak is at most 1/64 of it above
 * the nearest check 1/16 away, 1/16 of it above one 1/8 away; test_preint
 * samples every piece at 64 points).
 *
 * Ends: a piece's line does not run through the model at its ends but is
 * moved (per channel) by half the model's deviation from the chord at the
 * middle, at most PI_OFFSET of the tolerance there, so that it runs through
 * the curve instead of above or below it: the largest error of a parabola
 * falls from its peak to half of it, a piece may be ~1.4 times as wide.
 * Neighbours share their common end (the pieces stay continuous); at the
 * breakpoints the line meets the model exactly (the points' values, zero
 * opacity stays zero).
 *
 * Kinks: the checks bound a smooth error; where the model has a kink no
 * check need be near it, so kinks are boundaries too: where the (linear)
 * opacity crosses the clamp CVR_PI_AMAX (build_once), where a colour
 * channel is clamped to the RGB cube (clamp_kink: a passing line whose
 * samples straddle a clamped channel is checked at the kink, found by
 * bisection, and cut there if it fails there), and diverging paths' white
 * points (tf.c makes them breakpoints). */
#define PI_ACCEPT 0.9    /* a candidate passes at this fraction of the tolerances */
#define PI_TARGET 0.85   /* the width guessed for this error */
#define PI_SKIP   0.5    /* below at 1/4, 1/2, 3/4: the 1/8 checks are skipped */
#define PI_OFFSET 0.8    /* a piece end's offset from the model, at most, in tolerances */

/* The tolerance of channel c (r, g, b, sigma) at model value v. */
static double tol(const build_t *b, int c, const double v[4])
{
    return c < 3 ? b->ctol : b->stol * v[3] + 1e-12 / b->unit;
}

/* The error of the line u0 -> u1 at fraction t against the model's v, in
 * units of the tolerances there. */
static double line_error(const build_t *b, double t, const double u0[4], const double u1[4], const double v[4])
{
    double e = 0;
    for (int c = b->rgb_linear ? 3 : 0; c < 4; c++)
        e = fmax(e, fabs(v[c] - (u0[c] + t * (u1[c] - u0[c]))) / tol(b, c, v));
    return e;
}

/* The model where a candidate was checked (for clamp_kink). */
typedef struct samples {
    int    n;
    double t[8], v[8][4];   /* where, as fractions of the width, and the model there */
} samples_t;

/* A candidate piece [x0, x0 + w) whose line starts at u0 (the model's f0
 * there, moved by the previous piece's offset) and ends at the model's f1,
 * moved (unless pin) as above; fm: the model at the middle if known (else
 * NULL).  Sets u1 to the line's end; returns its largest error at the checks
 * in units of the tolerances, or a value above `stop` as soon as one is;
 * the samples in *sm. */
static double piece_error(const build_t *b, double x0, double w, const double f0[4], const double u0[4],
                          const double f1[4], const double *fm, int pin, double stop, double u1[4], samples_t *sm)
{
    static const double fine[4] = { 0.125, 0.875, 0.375, 0.625 };
    double ts[4], e = 0;
    int nt = 0, op;
    ts[nt++] = 0.5, ts[nt++] = 0.25, ts[nt++] = 0.75;
    if (f0[3] < 0.25 * f1[3]) ts[nt++] = 1.0 / 32;
    else if (f1[3] < 0.25 * f0[3]) ts[nt++] = 31.0 / 32;
    const int c0 = b->rgb_linear ? 3 : 0;   /* RGB-linear colour is exact: sigma alone */
    sm->n = 0;
    for (int k = 0; k < nt + 4 && e <= stop; k++) {
        if (k == nt && e < PI_SKIP) break;
        const double t = k < nt ? ts[k] : fine[k - nt];
        double *v = sm->v[sm->n];
        sm->t[sm->n++] = t;
        if (k == 0 && fm) memcpy(v, fm, 4 * sizeof *v);
        else model(b, x0 + t * w, v, &op);
        if (k == 0)
            for (int c = 0; c < 4; c++) {
                const double dev = 0.5 * (v[c] - 0.5 * (f0[c] + f1[c])), lim = PI_OFFSET * tol(b, c, f1);
                u1[c] = f1[c] + (pin || c < c0 ? 0 : fmax(-lim, fmin(lim, dev)));
            }
        e = fmax(e, line_error(b, t, u0, u1, v));
    }
    return e;
}

static int at_edge(double c) { return c <= 0 || c >= 1; }

/* A colour channel at 0 or 1 (clamped: the colour space's path left the
 * RGB cube) at a sample of the candidate [x0, x0 + w) and not at its
 * neighbour (the ends f0, f1 included): the model has a kink between them
 * that no line fits across.  Returns its s, by bisection to 1e-4 of the
 * width, or NAN if there is none away from the ends (within 1e-3 of the
 * width of an end, a kink costs at most that fraction of a slope). */
static double clamp_kink(const build_t *b, double x0, double w, const double f0[4], const double f1[4],
                         const samples_t *sm)
{
    double t[10];
    const double *v[10];
    int n = 0, op;
    t[n] = 0, v[n++] = f0;
    t[n] = 1, v[n++] = f1;
    for (int k = 0; k < sm->n; k++) t[n] = sm->t[k], v[n++] = sm->v[k];
    for (int i = 1; i < n; i++)   /* by t */
        for (int j = i; j > 0 && t[j] < t[j - 1]; j--) {
            const double tt = t[j];
            const double *vv = v[j];
            t[j] = t[j - 1], v[j] = v[j - 1], t[j - 1] = tt, v[j - 1] = vv;
        }
    for (int i = 0; i + 1 < n; i++)
        for (int c = 0; c < 3; c++) {
            if (at_edge(v[i][c]) == at_edge(v[i + 1][c])) continue;
            double lo = t[i], hi = t[i + 1];   /* at_edge(lo side) stays as at t[i] */
            const int side = at_edge(v[i][c]);
            /* an end at 0 or 1 may be a point's own value: a kink only if the model is at the
             * edge just inside it too */
            const double in = i == 0 ? 1e-3 : 1 - 1e-3;
            if ((i == 0 && side) || (i + 2 == n && !side)) {
                double vp[4];
                model(b, x0 + in * w, vp, &op);
                if (!at_edge(vp[c])) continue;
                if (i == 0) lo = in;
                else hi = in;
            }
            while (hi - lo > 1e-4) {
                const double m = 0.5 * (lo + hi);
                double vm[4];
                model(b, x0 + m * w, vm, &op);
                if (at_edge(vm[c]) == side) lo = m;
                else hi = m;
            }
            const double k = 0.5 * (lo + hi);
            if (k > 1e-3 && k < 1 - 1e-3) return x0 + k * w;
        }
    return NAN;
}

/* [x0, x1) between two breakpoints, with the model's values at x0 (right
 * limit) and x1 (left limit). */
static void place(build_t *b, double x0, double x1, const double v0[4], const double v1[4])
{
    double fm[4];
    int op;
    model(b, x0 + 0.5 * (x1 - x0), fm, &op);
    if (op) {   /* a linear opacity is 1 at the midpoint only if it is 1 throughout */
        add_piece(b, x0, x1, v0, v1, 1);
        return;
    }
    /* the floor: float resolution of s, or 2^-40 of the interval (where opacity reaches 1 at a
     * point, sigma's log singularity is refined to it) */
    const double floor_w = fmax(1e-7 * (fabs(x0) + fabs(x1)), 0x1p-40 * (x1 - x0));
    double a = x0, fa[4], ua[4], w = x1 - x0;
    double xe = x1, fe[4];   /* the end aimed at: x1, or a kink before it (both met exactly) */
    memcpy(fa, v0, sizeof fa), memcpy(ua, v0, sizeof ua), memcpy(fe, v1, sizeof fe);
    while (a < x1 && !b->overflow) {
        if (a >= xe) xe = x1, memcpy(fe, v1, sizeof fe);
        double rest = xe - a;
        if (w >= rest) w = rest;
        else if (w > 0.5 * rest) w = 0.5 * rest;   /* two of about equal width, not one and a sliver */
        for (;;) {
            const int last = w >= rest;
            const double e1 = last ? xe : a + w;
            double fb[4], ub[4];
            samples_t sm;
            if (last) memcpy(fb, fe, sizeof fb);
            else model(b, e1, fb, &op);
            const double e = piece_error(b, a, e1 - a, fa, ua, fb, last && a == x0 && xe == x1 ? fm : NULL, last,
                                         PI_ACCEPT, ub, &sm);
            if (e <= PI_ACCEPT && !b->rgb_linear) {
                /* a passing line across a kink: its error at the kink, where no check may be */
                const double k = clamp_kink(b, a, e1 - a, fa, fb, &sm);
                double vk[4];
                if (k > a + floor_w) model(b, k, vk, &op);
                if (k > a + floor_w && line_error(b, (k - a) / (e1 - a), ua, ub, vk) > PI_ACCEPT) {
                    xe = k, memcpy(fe, vk, sizeof fe);   /* up to the kink, then on from it */
                    w = rest = k - a;
                    continue;
                }
            }
            if (e <= PI_ACCEPT || e1 - a <= floor_w) {
                add_piece(b, a, e1, ua, ub, 0);
                /* the next guess: error ~ width^2; after a piece cut short by an end, the rest */
                w = last ? INFINITY : (e1 - a) * fmin(4.0, sqrt(PI_TARGET / fmax(e, 1e-6)));
                a = e1;
                memcpy(fa, fb, sizeof fa), memcpy(ua, ub, sizeof ua);
                break;
            }
            w = (e1 - a) * fmax(0.1, fmin(0.9, sqrt(PI_TARGET / e)));   /* NaN: 0.9 */
        }
    }
}

static void build_once(build_t *b, const double *bp, int nbp)
{
    cvr_preint_t *pi = b->pi;
    const double lo = bp[0], hi = bp[nbp - 1];
    double v[4], v1[4];
    int op;
    pi->n = 0;
    b->overflow = 0;
    model(b, lo - fmax(1.0, fabs(lo)), v, &op);   /* below lo: the first points' values */
    add_const(pi, lo, v, op);
    for (int k = 0; k + 1 < nbp; k++) {
        const double x0 = bp[k], x1 = bp[k + 1];
        if (!(x1 > x0)) continue;   /* a step: the next interval starts with the new value */
        int op0, op1;
        double a0, a1;
        model_a(b, x0, v, &op0, &a0);
        model_a(b, nextafter(x1, -INFINITY), v1, &op1, &a1);
        /* where the (linear) opacity crosses the clamp CVR_PI_AMAX: sigma's kink, a piece boundary */
        const double sc = x0 + (CVR_PI_AMAX - a0) / (a1 - a0) * (x1 - x0);
        if ((a0 > CVR_PI_AMAX) != (a1 > CVR_PI_AMAX) && sc > x0 && sc < x1) {
            double vc[4];
            model(b, sc, vc, &op);
            place(b, x0, sc, v, vc);
            place(b, sc, x1, vc, v1);
        } else {
            place(b, x0, x1, v, v1);
        }
    }
    model(b, hi, v, &op);   /* at and above hi: the last points' values */
    add_const(pi, hi, v, op);
}

int cvr_preint_build(cvr_preint_t *pi, const double *bp, int nbp, cvr_pi_eval_fn eval, void *arg, double unit,
                     int rgb_linear)
{
    build_t b = { pi, eval, arg, unit, CVR_PI_COLOR_TOL, CVR_PI_SIGMA_TOL, rgb_linear, 0 };
    int rc = 0;
    for (;;) {
        build_once(&b, bp, nbp);
        if (!b.overflow) break;
        rc = -1;   /* too many pieces: coarser tolerances (the bound no longer holds) */
        b.ctol *= 4, b.stol *= 4;
    }
    const int n = pi->n;
    pi->lo = pi->piece[0].s0, pi->hi = pi->piece[n - 1].s0;
    pi->start[0] = -INFINITY;
    for (int i = 1; i < n; i++) pi->start[i] = pi->piece[i].s0;
    pi->start[n] = INFINITY;
    pi->minv = pi->hi > pi->lo ? (float)(CVR_PI_INDEX / ((double)pi->hi - pi->lo)) : 0.0f;
    int i = 0;
    for (int m = 0; m < CVR_PI_INDEX; m++) {
        /* the piece just before the cell start: float rounding of (s - lo) minv
         * may put s a hair below it */
        const double x = pi->minv > 0 ? pi->lo + (m - 1e-3) / pi->minv : -INFINITY;
        while (i + 1 < n && pi->start[i + 1] <= x) i++;
        pi->index[m] = (uint16_t)i;
    }
    cvr_preint_qtable();
    return rc;
}
