/* tf.c - transfer functions: setters with validation, range resolution,
 * ParaView presets, colour interpolation (RGB, or Moreland's diverging
 * Msh space for "Diverging" presets such as Cool to Warm, CIELAB for "Lab"
 * ones), and compiling into the pieces of the segment integrator (preint.h).
 */
#include "tf.h"

#include <math.h>
#include <pthread.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "presets.h"

static const double PI = 3.14159265358979323846;

void cvr_tf_init(cvr_tf_t *tf)
{
    memset(tf, 0, sizeof *tf);
    cvr_tf_set_preset(tf, "Cool to Warm", NULL);
    tf->unit_distance = 1.0;
}

const char *const *cvr_tf_preset_names(void)
{
    static const char *names[64];
    if (!names[0])
        for (int i = 0; i < cvr_npresets && i < 63; i++) names[i] = cvr_presets[i].name;
    return names;
}

int cvr_tf_set_preset(cvr_tf_t *tf, const char *name, cvr_err_t *err)
{
    for (int i = 0; i < cvr_npresets; i++) {
        const cvr_preset_t *p = &cvr_presets[i];
        if (strcmp(p->name, name) != 0) continue;
        memcpy(tf->rgb, p->rgb, sizeof(double) * 4 * (size_t)p->npoints);
        tf->n_rgb = p->npoints;
        tf->diverging = p->space == CVR_CS_DIVERGING;
        tf->lab = p->space == CVR_CS_LAB;
        tf->preset_range = 1;
        return 0;
    }
    return cvr_err_set(err, CVR_ETF, "transfer_function.preset", "unknown preset '%s'", name);
}

static int check_points(const double *pts, int n, int stride, const char *field, cvr_err_t *err)
{
    if (n < 1 || n > CVR_TF_MAX_POINTS)
        return cvr_err_set(err, CVR_ETF, field, "%s needs 1..%d points, got %d", field, CVR_TF_MAX_POINTS, n);
    for (int i = 0; i < n; i++) {
        for (int c = 0; c < stride; c++) {
            double v = pts[i * stride + c];
            if (!isfinite(v))
                return cvr_err_set(err, CVR_ENONFINITE, field, "%s point %d is not finite", field, i);
            if (c > 0 && (v < 0 || v > 1))
                return cvr_err_set(err, CVR_ETF, field, "%s point %d: value %g outside [0, 1]", field, i, v);
        }
        if (i > 0 && pts[i * stride] < pts[(i - 1) * stride])
            return cvr_err_set(err, CVR_ETF, field, "%s points are not sorted by scalar (point %d: %g < %g)",
                               field, i, pts[i * stride], pts[(i - 1) * stride]);
    }
    return 0;
}

int cvr_tf_set_rgb(cvr_tf_t *tf, const double *pts, int n, const char *field, cvr_err_t *err)
{
    int rc = check_points(pts, n, 4, field, err);
    if (rc) return rc;
    memcpy(tf->rgb, pts, sizeof(double) * 4 * (size_t)n);
    tf->n_rgb = n;
    tf->diverging = 0;
    tf->lab = 0;
    tf->preset_range = 0;
    return 0;
}

int cvr_tf_set_opacity(cvr_tf_t *tf, const double *pts, int n, const char *field, cvr_err_t *err)
{
    int rc = check_points(pts, n, 2, field, err);
    if (rc) return rc;
    memcpy(tf->opacity, pts, sizeof(double) * 2 * (size_t)n);
    tf->n_opacity = n;
    return 0;
}

/* ---- colour spaces (sRGB D65 <-> CIELAB <-> Msh), as VTK does ---------- */
static double lin(double c) { return c > 0.04045 ? pow((c + 0.055) / 1.055, 2.4) : c / 12.92; }
static double gam(double c) { return c > 0.0031308 ? 1.055 * pow(c, 1 / 2.4) - 0.055 : 12.92 * c; }
static const double XN = 0.9505, YN = 1.0, ZN = 1.089;
static double labf(double t) { return t > 0.008856 ? cbrt(t) : 7.787 * t + 16.0 / 116.0; }
static double labfi(double t) { return t * t * t > 0.008856 ? t * t * t : (t - 16.0 / 116.0) / 7.787; }

static void rgb_to_lab(const double rgb[3], double lab[3])
{
    double r = lin(rgb[0]), g = lin(rgb[1]), b = lin(rgb[2]);
    double x = r * 0.4124 + g * 0.3576 + b * 0.1805;
    double y = r * 0.2126 + g * 0.7152 + b * 0.0722;
    double z = r * 0.0193 + g * 0.1192 + b * 0.9505;
    lab[0] = 116 * labf(y / YN) - 16;
    lab[1] = 500 * (labf(x / XN) - labf(y / YN));
    lab[2] = 200 * (labf(y / YN) - labf(z / ZN));
}

static void lab_to_rgb(const double lab[3], double rgb[3])
{
    double L = lab[0], A = lab[1], B = lab[2];
    double fy = (L + 16) / 116, fx = fy + A / 500, fz = fy - B / 200;
    double x = XN * labfi(fx), y = YN * labfi(fy), z = ZN * labfi(fz);
    double r = x * 3.2406 + y * -1.5372 + z * -0.4986;
    double g = x * -0.9689 + y * 1.8758 + z * 0.0415;
    double b = x * 0.0557 + y * -0.2040 + z * 1.0570;
    rgb[0] = gam(r), rgb[1] = gam(g), rgb[2] = gam(b);
    for (int i = 0; i < 3; i++) rgb[i] = rgb[i] < 0 ? 0 : rgb[i] > 1 ? 1 : rgb[i];
}

static void rgb_to_msh(const double rgb[3], double msh[3])
{
    double lab[3];
    rgb_to_lab(rgb, lab);
    double L = lab[0], A = lab[1], B = lab[2];
    msh[0] = sqrt(L * L + A * A + B * B);
    msh[1] = msh[0] > 0.001 ? acos(L / msh[0]) : 0;
    msh[2] = msh[1] > 0.001 ? atan2(B, A) : 0;
}

static void msh_to_rgb(const double msh[3], double rgb[3])
{
    double lab[3] = { msh[0] * cos(msh[1]), msh[0] * sin(msh[1]) * cos(msh[2]),
                      msh[0] * sin(msh[1]) * sin(msh[2]) };
    lab_to_rgb(lab, rgb);
}

static double adjust_hue(const double msh[3], double m_unsat)
{
    if (msh[0] >= m_unsat - 0.1) return msh[2];
    double spin = msh[1] * sqrt(m_unsat * m_unsat - msh[0] * msh[0]) / (msh[0] * sin(msh[1]));
    return msh[2] > -PI / 3 ? msh[2] + spin : msh[2] - spin;
}

/* Does the diverging path between colours of Msh m1 and m2 pass through a
 * white at x = 0.5 (both saturated, hues more than 60 degrees apart)?  Its
 * colour has a kink there. */
static int diverging_splits(const double m1[3], const double m2[3])
{
    double dh = fabs(m1[2] - m2[2]);
    if (dh > PI) dh = 2 * PI - dh;
    return m1[1] > 0.05 && m2[1] > 0.05 && dh > PI / 3;
}

/* Moreland's diverging interpolation between two colours. */
static void diverging(const double c1[3], const double c2[3], double x, double out[3])
{
    double m1[3], m2[3];
    rgb_to_msh(c1, m1);
    rgb_to_msh(c2, m2);
    if (diverging_splits(m1, m2)) {
        double mid = fmax(fmax(m1[0], m2[0]), 88.0);
        if (x < 0.5) {
            m2[0] = mid, m2[1] = 0, m2[2] = 0;
            x = 2 * x;
        } else {
            m1[0] = mid, m1[1] = 0, m1[2] = 0;
            x = 2 * x - 1;
        }
    }
    if (m1[1] < 0.05 && m2[1] > 0.05) m1[2] = adjust_hue(m2, m1[0]);
    else if (m2[1] < 0.05 && m1[1] > 0.05) m2[2] = adjust_hue(m1, m2[0]);
    /* hue is an angle: interpolate the short way round (as VTK does since
     * it was fixed for Viridis, whose teal crosses atan2's branch cut) */
    if (m2[2] - m1[2] > PI) m2[2] -= 2 * PI;
    else if (m1[2] - m2[2] > PI) m2[2] += 2 * PI;
    double m[3];
    for (int i = 0; i < 3; i++) m[i] = (1 - x) * m1[i] + x * m2[i];
    msh_to_rgb(m, out);
}

/* ---- evaluation of point lists ------------------------------------------- */
/* Piecewise linear over points (s, v...) with `stride` doubles each,
 * clamped outside: the value is (1-f) * point i0 + f * point i1.  Where
 * several points share s, the last of them wins (right-continuous). */
static void locate(const double *pts, int n, int stride, double s, int *i0, int *i1, double *f)
{
    *f = 0;
    if (n == 1 || s < pts[0]) {
        *i0 = *i1 = 0;
        return;
    }
    if (s >= pts[(n - 1) * stride]) {
        *i0 = *i1 = n - 1;
        return;
    }
    int lo = 0, hi = n - 1;   /* pts[lo].s <= s < pts[hi].s */
    while (hi - lo > 1) {
        int mid = (lo + hi) / 2;
        if (pts[mid * stride] <= s) lo = mid;
        else hi = mid;
    }
    *i0 = lo, *i1 = hi;
    *f = (s - pts[lo * stride]) / (pts[hi * stride] - pts[lo * stride]);
}

static void eval_rgb(const cvr_tf_t *tf, double s, double out[3])
{
    int i0, i1;
    double f;
    locate(tf->rgb, tf->n_rgb, 4, s, &i0, &i1, &f);
    const double *p0 = &tf->rgb[i0 * 4 + 1], *p1 = &tf->rgb[i1 * 4 + 1];
    if (tf->diverging && i0 != i1) {
        diverging(p0, p1, f, out);
        return;
    }
    if (tf->lab && i0 != i1) {
        double l0[3], l1[3], l[3];
        rgb_to_lab(p0, l0);
        rgb_to_lab(p1, l1);
        for (int c = 0; c < 3; c++) l[c] = (1 - f) * l0[c] + f * l1[c];
        lab_to_rgb(l, out);
        return;
    }
    for (int c = 0; c < 3; c++) out[c] = (1 - f) * p0[c] + f * p1[c];
}

static double eval_opacity(const cvr_tf_t *tf, double s)
{
    int i0, i1;
    double f;
    locate(tf->opacity, tf->n_opacity, 2, s, &i0, &i1, &f);
    return (1 - f) * tf->opacity[i0 * 2 + 1] + f * tf->opacity[i1 * 2 + 1];
}

static void model_eval(void *arg, double s, double rgba[4]) { cvr_tf_eval_model(arg, s, rgba); }

static void rescale(double *pts, int n, int stride, double lo, double hi)
{
    double a = pts[0], b = pts[(n - 1) * stride];
    for (int i = 0; i < n; i++) {
        double t = b > a ? (pts[i * stride] - a) / (b - a) : (n > 1 ? (double)i / (n - 1) : 0.0);
        pts[i * stride] = lo + t * (hi - lo);
    }
}

int cvr_tf_compile(cvr_tf_t *tf, const float data_range[2], cvr_err_t *err)
{
    if (tf->n_rgb < 1) return cvr_err_set(err, CVR_ETF, "transfer_function.rgb_points", "no colour points");
    if (!(tf->unit_distance > 0) || !isfinite(tf->unit_distance))
        return cvr_err_set(err, CVR_ETF, "transfer_function.unit_distance", "unit_distance must be > 0");
    double dlo = data_range[0], dhi = data_range[1];
    if (!isfinite(dlo) || !isfinite(dhi) || dlo > dhi) dlo = 0, dhi = 1;
    if (tf->has_range) {
        if (!isfinite(tf->range[0]) || !isfinite(tf->range[1]) || tf->range[0] > tf->range[1])
            return cvr_err_set(err, CVR_ETF, "transfer_function.range", "range must be [lo, hi] with lo <= hi");
        rescale(tf->rgb, tf->n_rgb, 4, tf->range[0], tf->range[1]);
        if (tf->n_opacity) rescale(tf->opacity, tf->n_opacity, 2, tf->range[0], tf->range[1]);
        dlo = tf->range[0], dhi = tf->range[1];
    } else if (tf->preset_range) {
        rescale(tf->rgb, tf->n_rgb, 4, dlo, dhi);
    }
    tf->has_range = 0, tf->preset_range = 0;   /* resolved: compile is idempotent */
    if (tf->n_opacity == 0) {
        tf->opacity[0] = dlo, tf->opacity[1] = 0.0;
        tf->opacity[2] = dhi, tf->opacity[3] = 0.5;
        tf->n_opacity = 2;
    }
    double lo = fmin(tf->rgb[0], tf->opacity[0]);
    double hi = fmax(tf->rgb[(tf->n_rgb - 1) * 4], tf->opacity[(tf->n_opacity - 1) * 2]);
    if (!(hi > lo)) { /* a constant field or single points: any span works */
        double pad = fmax(fabs(lo) * 1e-6, 1e-12);
        lo -= pad, hi += pad;
    }
    tf->lo = lo, tf->hi = hi;
    /* breakpoints: every point of both lists and the white points of diverging
     * paths (kinks: cut there, not refined), sorted (merge of two sorted lists) */
    double cs[2 * CVR_TF_MAX_POINTS], bp[3 * CVR_TF_MAX_POINTS + 2], m0[3], m1[3];
    int ncs = 0, nbp = 0, i = 0, j = 0;
    for (int k = 0; k < tf->n_rgb; k++) {
        const double s1 = tf->rgb[4 * k];
        if (tf->diverging) {
            rgb_to_msh(&tf->rgb[4 * k + 1], m1);
            if (k > 0 && s1 > cs[ncs - 1] && diverging_splits(m0, m1)) {
                cs[ncs] = cs[ncs - 1] + 0.5 * (s1 - cs[ncs - 1]);
                ncs++;
            }
            memcpy(m0, m1, sizeof m0);
        }
        cs[ncs++] = s1;
    }
    while (i < ncs || j < tf->n_opacity) {
        const double a = i < ncs ? cs[i] : INFINITY, b = j < tf->n_opacity ? tf->opacity[2 * j] : INFINITY;
        if (a <= b) bp[nbp++] = a, i++;
        else bp[nbp++] = b, j++;
    }
    if (!(bp[nbp - 1] > bp[0])) bp[0] = lo, bp[nbp++] = hi;   /* constant field: the padded span */
    tf->coarse = cvr_preint_build(&tf->pi, bp, nbp, model_eval, tf, tf->unit_distance,
                                  !tf->diverging && !tf->lab) != 0;
    return 0;
}

/* ---- compiled transfer functions, kept -------------------------------------
 * Why: a client streaming frames sends one transfer function with every
 * request, and compiling it (the integrator's pieces) is some 0.08-0.1 ms
 * of each Blunt Fin frame's serial part, before any worker starts; a copy
 * of the 260 KB result is about a tenth of that.  TF_KEEP results, the
 * least recently used replaced; the key is the inputs' bytes and the range
 * (a miss where two inputs differ only in unused point slots is harmless). */
#define TF_KEEP 4
#define TF_IN   offsetof(cvr_tf_t, lo)   /* bytes of the inputs */
static struct {
    cvr_tf_t *in, *out;   /* the inputs as given, the compiled result (NULL: empty) */
    float     range[2];
    uint64_t  used;       /* last use, for the replacement */
} kept[TF_KEEP];
static uint64_t kept_clock;
static pthread_mutex_t kept_mu = PTHREAD_MUTEX_INITIALIZER;

int cvr_tf_compile_cached(cvr_tf_t *tf, const float data_range[2], cvr_err_t *err)
{
    pthread_mutex_lock(&kept_mu);
    for (int k = 0; k < TF_KEEP; k++)
        if (kept[k].out && !memcmp(kept[k].range, data_range, sizeof kept[k].range) &&
            !memcmp(kept[k].in, tf, TF_IN)) {
            memcpy(tf, kept[k].out, sizeof *tf);
            kept[k].used = ++kept_clock;
            pthread_mutex_unlock(&kept_mu);
            return 0;
        }
    pthread_mutex_unlock(&kept_mu);
    cvr_tf_t *in = malloc(TF_IN);
    if (in) memcpy(in, tf, TF_IN);
    const int rc = cvr_tf_compile(tf, data_range, err);
    cvr_tf_t *out = !rc && in ? malloc(sizeof *out) : NULL;
    if (!out) {   /* failed, or no memory to keep it: compiled all the same */
        free(in);
        return rc;
    }
    memcpy(out, tf, sizeof *out);
    pthread_mutex_lock(&kept_mu);
    int v = 0;
    for (int k = 1; k < TF_KEEP; k++)
        if (kept[k].used < kept[v].used) v = k;
    free(kept[v].in), free(kept[v].out);
    kept[v].in = in, kept[v].out = out;
    memcpy(kept[v].range, data_range, sizeof kept[v].range);
    kept[v].used = ++kept_clock;
    pthread_mutex_unlock(&kept_mu);
    return 0;
}

void cvr_tf_eval_model(const cvr_tf_t *tf, double s, double out[4])
{
    eval_rgb(tf, s, out);
    const double a = eval_opacity(tf, s);
    out[3] = a < 0 ? 0 : a > 1 ? 1 : a;
}

void cvr_tf_eval(const cvr_tf_t *tf, double s, double out[4])
{
    const cvr_pi_piece_t *p = &tf->pi.piece[cvr_pi_find(&tf->pi, (float)s)];
    float v[4];
    _mm_storeu_ps(v, cvr_pi_at(p, (float)s));
    for (int c = 0; c < 3; c++) out[c] = v[c];
    out[3] = v[3] < INFINITY ? -expm1(-(double)v[3] * tf->unit_distance) : 1.0;
}

int cvr_tf_colors(const cvr_tf_t *tf, double *out, int max)
{
    const cvr_preint_t *pi = &tf->pi;
    int n = 0;
    for (int i = 1; i < pi->n && n < max; i++) {   /* piece 0 is below lo; n-1 the constant end at hi */
        const cvr_pi_piece_t *p = &pi->piece[i], *prev = &pi->piece[i - 1];
        if (i > 1) {   /* where the previous piece ends apart from this one's start: a step */
            double end[3];
            int step = 0;
            for (int c = 0; c < 3; c++) {
                end[c] = (double)prev->v0[c] + ((double)p->s0 - prev->s0) * prev->dv[c];
                step |= fabs(end[c] - p->v0[c]) > 1e-6;
            }
            if (step && n + 1 < max) {
                out[4 * n] = p->s0;
                for (int c = 0; c < 3; c++) out[4 * n + 1 + c] = end[c];
                n++;
            }
        }
        out[4 * n] = p->s0;
        for (int c = 0; c < 3; c++) out[4 * n + 1 + c] = p->v0[c];
        n++;
    }
    return n;
}

int cvr_tf_preset_colors(const char *name, double *out, int max)
{
    const cvr_preset_t *p = NULL;
    for (int i = 0; i < cvr_npresets; i++)
        if (!strcmp(cvr_presets[i].name, name)) p = &cvr_presets[i];
    cvr_tf_t *tf = p ? malloc(sizeof *tf) : NULL;
    if (!tf) return -1;
    cvr_tf_init(tf);
    cvr_tf_set_preset(tf, name, NULL);
    const float range[2] = { (float)p->rgb[0], (float)p->rgb[4 * (p->npoints - 1)] };
    const double op[4] = { range[0], 0.5, range[1], 0.5 };   /* constant: no pieces of its own */
    cvr_tf_set_opacity(tf, op, 2, "opacity_points", NULL);
    cvr_tf_compile(tf, range, NULL);
    const int n = cvr_tf_colors(tf, out, max);
    free(tf);
    return n;
}

void cvr_tf_paper(cvr_tf_t *tf, const float range[2])
{
    cvr_tf_init(tf);
    const double lo = range[0], hi = range[1];
    const double rgb[8] = { lo, 0, 1, 0, hi, 1, 0, 0 }, op[4] = { lo, 0, hi, 0.5 };
    cvr_tf_set_rgb(tf, rgb, 2, "rgb_points", NULL);
    cvr_tf_set_opacity(tf, op, 2, "opacity_points", NULL);
    cvr_tf_compile(tf, range, NULL);
}
