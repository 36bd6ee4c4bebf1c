/* preint.c - building the segment integrator (preint.h): the pieces of a
 * transfer function and the table of Q.
 *
 * Pieces: between consecutive breakpoints the exact model (colour in its
 * colour space, sigma = -ln(1 - a) / unit) is compared at 1/4, 1/2 and 3/4
 * with the straight line between the ends; an interval that deviates by
 * more than the tolerances is halved, recursively.  Q table: Q(a, b) on a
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

/* (r, g, b, sigma) of the model at s; *opaque when a = 1 there. */
static void model(const build_t *b, double s, double v[4], int *opaque)
{
    double rgba[4];
    b->eval(b->arg, s, rgba);
    double a = rgba[3] < 0 ? 0 : rgba[3];
    *opaque = a >= 1;
    if (a > CVR_PI_AMAX) a = CVR_PI_AMAX;
    v[0] = rgba[0], v[1] = rgba[1], v[2] = rgba[2];
    v[3] = -log1p(-a) / b->unit;
}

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

/* Is the straight line between the ends within the tolerances at t? */
static int linear_enough(const build_t *b, double x0, double w, const double v0[4], const double v1[4], double t)
{
    double v[4];
    int op;
    model(b, x0 + t * w, v, &op);
    if (!b->rgb_linear)
        for (int c = 0; c < 3; c++)
            if (fabs(v[c] - (v0[c] + t * (v1[c] - v0[c]))) > b->ctol) return 0;
    const double sl = v0[3] + t * (v1[3] - v0[3]);
    return fabs(sl - v[3]) <= b->stol * v[3] + 1e-12 / b->unit;
}

/* [x0, x1) with the model's values at x0 (right limit) and x1 (left limit). */
static void refine(build_t *b, double x0, double x1, const double v0[4], const double v1[4], int depth)
{
    double vm[4];
    int opm;
    const double w = x1 - x0, xm = x0 + 0.5 * w;
    model(b, xm, vm, &opm);
    if (opm) {   /* a linear opacity is 1 at the midpoint only if it is 1 throughout */
        add_piece(b, x0, x1, v0, v1, 1);
        return;
    }
    if (depth >= 40 || w <= 1e-7 * (fabs(x0) + fabs(x1)) ||
        (linear_enough(b, x0, w, v0, v1, 0.25) && linear_enough(b, x0, w, v0, v1, 0.5) &&
         linear_enough(b, x0, w, v0, v1, 0.75))) {
        add_piece(b, x0, x1, v0, v1, 0);
        return;
    }
    refine(b, x0, xm, v0, vm, depth + 1);
    refine(b, xm, x1, vm, v1, depth + 1);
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
        model(b, x0, v, &op0);
        model(b, nextafter(x1, -INFINITY), v1, &op1);
        refine(b, x0, x1, v, v1, 0);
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
    /* cumulative optical depth (per world unit) from lo, of the float values
     * the evaluation uses; opaque pieces are counted instead */
    double cum = 0;
    int nop = 0;
    pi->piece[0].cum = 0, pi->piece[0].nopaque = 0;
    for (int i = 1; i < n; i++) {
        cvr_pi_piece_t *p = &pi->piece[i], *q = &pi->piece[i - 1];
        if (i > 1) {
            if (!(q->v0[3] < INFINITY)) nop++;
            else cum += 0.5 * ((double)p->s0 - q->s0) * (2.0 * q->v0[3] + ((double)p->s0 - q->s0) * q->dv[3]);
        }
        p->cum = cum, p->nopaque = nop;
    }
    if (!(pi->piece[0].v0[3] < INFINITY)) /* below lo opaque: everything above is behind it */
        for (int i = 1; i < n; i++) pi->piece[i].nopaque++;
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
