/* testutil.h - what the C tests share (unit, fuzz, integration:
 * include it by relative path): TU_CHECK (tucheck.h) counting checks and failures, the
 * NASA data directory (skipped or required), a constant transfer function, the rays of PROTOCOL §2 computed independently of the
 * renderer, a brute-force chord oracle over all exterior triangles, and the
 * command that re-renders one failing pixel with a trace (written as a
 * request file for `cvrd render`), whether a render clips at the near plane.  Needs the core headers on the include
 * path (core_dep, or serve_dep which carries it); every function is inline, so
 * a test pays only for what it uses.
 */
#ifndef CVR_TESTUTIL_H
#define CVR_TESTUTIL_H

#include <math.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "camera.h"
#include "gen.h"
#include "grid.h"
#include "pool.h"
#include "render.h"
#include "tf.h"
#include "tucheck.h"

/* ---- errors ---------------------------------------------------------------- */
/* The larger of a running worst error and d, NaN once either is: fmax
 * drops a NaN, so a NaN channel would pass every "worst < tol" check. */
static inline double tu_worse(double worst, double d)
{
    return (d > worst || d != d) ? d : worst;
}

/* ---- the NASA data ------------------------------------------------------ */
static int tu_data_state;   /* 0 not looked up, 1 present, -1 absent */

/* The NASA data directory $CVR_DATA_DIR (meson sets it from the option
 * data_dir), or NULL when that directory does not exist.  Then, with
 * CVR_REQUIRE_DATA set (CI), one failed check; otherwise one line "SKIP ..."
 * and tu_status() ends the test with 77 (meson's skip) unless a check
 * failed.  A directory that exists but lacks a file is the caller's
 * failure, not a skip. */
static inline const char *tu_data_dir(void)
{
    const char *dir = getenv("CVR_DATA_DIR"), *req = getenv("CVR_REQUIRE_DATA");
    struct stat st;
    if (tu_data_state == 0) {
        tu_data_state = dir && *dir && stat(dir, &st) == 0 && S_ISDIR(st.st_mode) ? 1 : -1;
        if (tu_data_state < 0 && req && *req && strcmp(req, "0") != 0) {
            TU_CHECK(0, "no NASA data directory '%s' (meson option data_dir), and CVR_REQUIRE_DATA is set",
                     dir ? dir : "");
        } else if (tu_data_state < 0) {
            printf("SKIP: no NASA data directory '%s' (meson option data_dir): the checks that need it "
                   "did not run\n", dir ? dir : "");
        }
    }
    return tu_data_state > 0 ? dir : NULL;
}

/* The exit status of the test: 1 if a check failed, else 77 if the NASA
 * data was skipped, else 0. */
static inline int tu_status(void)
{
    return tu_failures ? 1 : tu_data_state < 0 ? 77 : 0;
}

/* Prints "NAME: N checks, M failures"; the exit status of the test
 * (tu_status). */
static inline int tu_summary(const char *name)
{
    printf("%s: %d checks, %d failures\n", name, tu_checks, tu_failures);
    return tu_status();
}

/* Constant colour white, constant opacity a, unit distance u. */
static inline void tu_const_tf(cvr_tf_t *tf, double a, double u)
{
    cvr_tf_init(tf);
    double rgb[4] = { 0, 1, 1, 1 }, op[2] = { 0, a };
    cvr_tf_set_rgb(tf, rgb, 1, "rgb", NULL);
    cvr_tf_set_opacity(tf, op, 1, "op", NULL);
    tf->unit_distance = u;
    float r[2] = { 0, 1 };
    cvr_tf_compile(tf, r, NULL);
}

/* The default colours (Cool to Warm) over range, opacity ramp 0 -> top over
 * it, unit distance u; allocated, compiled (the scenes of the split-grid and
 * distributed oracles). */
static inline cvr_tf_t *tu_ramp_tf(const float range[2], double top, double u)
{
    cvr_tf_t *tf = malloc(sizeof *tf);
    cvr_tf_init(tf);
    double op[4] = { range[0], 0.0, range[1], top };
    cvr_tf_set_opacity(tf, op, 2, "op", NULL);
    tf->unit_distance = u;
    cvr_tf_compile(tf, range, NULL);
    return tf;
}

static inline void tu_cam(cvr_camera_t *c, double px, double py, double pz, double fx, double fy, double fz,
                          double ux, double uy, double uz, double angle, int parallel, double scale)
{
    *c = (cvr_camera_t){ { px, py, pz }, { fx, fy, fz }, { ux, uy, uz }, angle, parallel, scale };
}

/* The ray through image point (x, y) (pixel centres at integers) per
 * PROTOCOL §2: world origin and unit direction. */
static inline void tu_rayf(const cvr_camera_t *c, int W, int H, double x, double y, double o[3], double d[3])
{
    double D[3], R[3], U[3], n;
    for (int a = 0; a < 3; a++) D[a] = c->focal_point[a] - c->position[a];
    n = sqrt(D[0] * D[0] + D[1] * D[1] + D[2] * D[2]);
    for (int a = 0; a < 3; a++) D[a] /= n;
    const double *up = c->view_up;
    R[0] = D[1] * up[2] - D[2] * up[1], R[1] = D[2] * up[0] - D[0] * up[2], R[2] = D[0] * up[1] - D[1] * up[0];
    n = sqrt(R[0] * R[0] + R[1] * R[1] + R[2] * R[2]);
    for (int a = 0; a < 3; a++) R[a] /= n;
    U[0] = R[1] * D[2] - R[2] * D[1], U[1] = R[2] * D[0] - R[0] * D[2], U[2] = R[0] * D[1] - R[1] * D[0];
    double u = 2.0 * (x + 0.5) / W - 1, v = 1 - 2.0 * (y + 0.5) / H, asp = (double)W / H;
    if (c->parallel) {
        for (int a = 0; a < 3; a++) {
            o[a] = c->position[a] + u * c->parallel_scale * asp * R[a] + v * c->parallel_scale * U[a];
            d[a] = D[a];
        }
        return;
    }
    double t = tan(c->view_angle * M_PI / 360.0);
    for (int a = 0; a < 3; a++) {
        o[a] = c->position[a];
        d[a] = D[a] + u * t * asp * R[a] + v * t * U[a];
    }
    n = sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
    for (int a = 0; a < 3; a++) d[a] /= n;
}

static inline void tu_ray(const cvr_camera_t *c, int W, int H, int x, int y, double o[3], double d[3])
{
    tu_rayf(c, W, H, x, y, o, d);
}

/* ---- random transfer functions (exact-integral oracles) ---------------------- */
/* xorshift64: uniform in [0, 1). */
static inline double tu_urand(uint64_t *s)
{
    *s ^= *s << 13, *s ^= *s >> 7, *s ^= *s << 17;
    return (double)(*s >> 11) / 9007199254740992.0;
}

/* Points of a transfer function, evaluated here (piecewise linear in RGB,
 * clamped, right-continuous at steps) independently of the renderer. */
typedef struct tu_tf {
    int    nc, no;
    double c[64][4];   /* s r g b */
    double o[96][2];   /* s a */
    double unit;
} tu_tf_t;

/* piecewise linear, clamped, right-continuous where points share s */
static inline void tu_tf_lin(const double *p, int n, int stride, int comps, double s, double *out)
{
    if (s < p[0] || n == 1) {
        for (int c = 0; c < comps; c++) out[c] = p[1 + c];
        return;
    }
    if (s >= p[(n - 1) * stride]) {
        for (int c = 0; c < comps; c++) out[c] = p[(n - 1) * stride + 1 + c];
        return;
    }
    int i = 0;
    while (p[(i + 1) * stride] <= s) i++;
    const double *a = p + i * stride, *b = a + stride, f = (s - a[0]) / (b[0] - a[0]);
    for (int c = 0; c < comps; c++) out[c] = a[1 + c] + f * (b[1 + c] - a[1 + c]);
}

static inline void tu_tf_eval(void *arg, double s, double rgba[4])
{
    const tu_tf_t *t = arg;
    tu_tf_lin(&t->c[0][0], t->nc, 4, 3, s, rgba);
    tu_tf_lin(&t->o[0][0], t->no, 2, 1, s, rgba + 3);
}

/* Range [0, 1]: a low base, 2..5 narrow peaks (widths 1e-3..3e-2, heights up
 * to 1), 0..2 steps, sometimes an opaque plateau; 2..12 random colours. */
static inline void tu_tf_random(tu_tf_t *t, int plateau, uint64_t *rng)
{
    double pts[96][2];
    int n = 0;
    pts[n][0] = 0, pts[n++][1] = 0.02 * tu_urand(rng);
    const int npk = 2 + (int)(4 * tu_urand(rng)), nst = (int)(3 * tu_urand(rng));
    for (int k = 0; k < npk; k++) {
        const double c = 0.05 + 0.9 * tu_urand(rng), w = exp(log(1e-3) + tu_urand(rng) * log(30.0)), h = tu_urand(rng) < 0.3 ? 1 : tu_urand(rng);
        pts[n][0] = c - w, pts[n++][1] = 0.01;
        pts[n][0] = c, pts[n++][1] = h;
        pts[n][0] = c + w, pts[n++][1] = 0.01;
    }
    for (int k = 0; k < nst; k++) {
        const double c = 0.05 + 0.9 * tu_urand(rng), h = 0.6 * tu_urand(rng);
        pts[n][0] = c, pts[n++][1] = 0.01;
        pts[n][0] = c, pts[n++][1] = h;
        pts[n][0] = c + 0.02, pts[n++][1] = h;
        pts[n][0] = c + 0.02, pts[n++][1] = 0.01;
    }
    if (plateau) {
        const double c = 0.3 + 0.4 * tu_urand(rng);
        pts[n][0] = c, pts[n++][1] = 0.2;
        pts[n][0] = c + 1e-3, pts[n++][1] = 1;
        pts[n][0] = c + 0.05, pts[n++][1] = 1;
        pts[n][0] = c + 0.051, pts[n++][1] = 0.2;
    }
    pts[n][0] = 1, pts[n++][1] = 0.02 * tu_urand(rng);
    /* sort by s (stable, so steps keep their order) */
    for (int i = 1; i < n; i++)
        for (int j = i; j > 0 && pts[j][0] < pts[j - 1][0]; j--) {
            double a = pts[j][0], b = pts[j][1];
            pts[j][0] = pts[j - 1][0], pts[j][1] = pts[j - 1][1], pts[j - 1][0] = a, pts[j - 1][1] = b;
        }
    /* overlapping features: keep the points sorted, clamp into [0, 1] */
    t->no = 0;
    for (int i = 0; i < n; i++) {
        t->o[t->no][0] = fmin(1, fmax(0, pts[i][0]));
        t->o[t->no++][1] = pts[i][1];
    }
    t->nc = 2 + (int)(11 * tu_urand(rng));
    for (int i = 0; i < t->nc; i++) {
        t->c[i][0] = (double)i / (t->nc - 1) + (i > 0 && i < t->nc - 1 ? 0.02 * (tu_urand(rng) - 0.5) : 0);
        for (int c = 1; c < 4; c++) t->c[i][c] = tu_urand(rng);
    }
    t->unit = exp(log(0.05) + tu_urand(rng) * log(40.0));
}

static inline int tu_tf_breaks(const tu_tf_t *t, double *bp)
{
    int n = 0;
    for (int i = 0; i < t->nc; i++) bp[n++] = t->c[i][0];
    for (int i = 0; i < t->no; i++) bp[n++] = t->o[i][0];
    for (int i = 1; i < n; i++)
        for (int j = i; j > 0 && bp[j] < bp[j - 1]; j--) {
            double x = bp[j];
            bp[j] = bp[j - 1], bp[j - 1] = x;
        }
    return n;
}

/* ---- brute-force chord oracle ---------------------------------------------- */
typedef struct tu_tri {
    double p[3][3];
} tu_tri_t;

static inline int tu_live(const cvr_grid_t *g, int i, int j, int k)
{
    if (i < 0 || j < 0 || k < 0 || i >= g->dims[0] - 1 || j >= g->dims[1] - 1 || k >= g->dims[2] - 1) return 0;
    if (!g->blank) return 1;
    for (int c = 0; c < 8; c++)
        if (!g->blank[cvr_grid_index(g, i + (c & 1), j + ((c >> 1) & 1), k + ((c >> 2) & 1))]) return 0;
    return 1;
}

/* All exterior triangles: faces of live cells whose neighbour is absent. */
static inline tu_tri_t *tu_exterior(const cvr_grid_t *g, int *count)
{
    /* two triangles per face, faces -i +i -j +j -k +k; corner c = i + 2j + 4k */
    static const int TU_TRI[12][3] = { { 0, 2, 6 }, { 0, 6, 4 }, { 1, 3, 7 }, { 1, 7, 5 }, { 0, 1, 5 }, { 0, 5, 4 },
                                       { 2, 3, 7 }, { 2, 7, 6 }, { 0, 1, 3 }, { 0, 3, 2 }, { 4, 5, 7 }, { 4, 7, 6 } };
    int n = 0, cap = 1024;
    tu_tri_t *t = malloc(sizeof *t * cap);
    for (int k = 0; k < g->dims[2] - 1; k++)
        for (int j = 0; j < g->dims[1] - 1; j++)
            for (int i = 0; i < g->dims[0] - 1; i++) {
                if (!tu_live(g, i, j, k)) continue;
                int nb[6][3] = { { i - 1, j, k }, { i + 1, j, k }, { i, j - 1, k },
                                 { i, j + 1, k }, { i, j, k - 1 }, { i, j, k + 1 } };
                for (int f = 0; f < 6; f++) {
                    if (tu_live(g, nb[f][0], nb[f][1], nb[f][2])) continue;
                    for (int h = 0; h < 2; h++) {
                        if (n == cap) t = realloc(t, sizeof *t * (cap *= 2));
                        for (int q = 0; q < 3; q++) {
                            int c = TU_TRI[2 * f + h][q];
                            int64_t v = cvr_grid_index(g, i + (c & 1), j + ((c >> 1) & 1), k + ((c >> 2) & 1));
                            for (int a = 0; a < 3; a++) t[n].p[q][a] = g->xyz[3 * v + a];
                        }
                        n++;
                    }
                }
            }
    *count = n;
    return t;
}

static inline int tu_dcmp(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

/* Chord length inside the grid along the ray (o, d) for t >= 0.  Returns
 * -1 when the ray passes within `eps` (barycentric) of a triangle edge,
 * where the oracle itself cannot decide. */
static inline double tu_chord(const tu_tri_t *tris, int n, const double o[3], const double d[3], double eps)
{
    double hits[4096];
    int nh = 0;
    for (int q = 0; q < n; q++) {
        const double *A = tris[q].p[0], *B = tris[q].p[1], *C = tris[q].p[2];
        double e1[3] = { B[0] - A[0], B[1] - A[1], B[2] - A[2] }, e2[3] = { C[0] - A[0], C[1] - A[1], C[2] - A[2] };
        double p[3] = { d[1] * e2[2] - d[2] * e2[1], d[2] * e2[0] - d[0] * e2[2], d[0] * e2[1] - d[1] * e2[0] };
        double det = e1[0] * p[0] + e1[1] * p[1] + e1[2] * p[2];
        double area = sqrt(pow(e1[1] * e2[2] - e1[2] * e2[1], 2) + pow(e1[2] * e2[0] - e1[0] * e2[2], 2) +
                           pow(e1[0] * e2[1] - e1[1] * e2[0], 2));
        if (area == 0) continue;
        if (fabs(det) < 1e-12 * area) {
            /* ray parallel to the triangle plane: ill-conditioned only if it lies in it */
            continue;
        }
        double tv[3] = { o[0] - A[0], o[1] - A[1], o[2] - A[2] };
        double u = (tv[0] * p[0] + tv[1] * p[1] + tv[2] * p[2]) / det;
        double qv[3] = { tv[1] * e1[2] - tv[2] * e1[1], tv[2] * e1[0] - tv[0] * e1[2], tv[0] * e1[1] - tv[1] * e1[0] };
        double v = (d[0] * qv[0] + d[1] * qv[1] + d[2] * qv[2]) / det;
        double t = (e2[0] * qv[0] + e2[1] * qv[1] + e2[2] * qv[2]) / det;
        double w = 1 - u - v;
        if (u < -eps || v < -eps || w < -eps) continue;
        if (u < eps || v < eps || w < eps) return -1;   /* too close to an edge to decide */
        if (fabs(t) < 1e-9) return -1;
        if (t > 0 && nh < 4096) hits[nh++] = t;
    }
    qsort(hits, nh, sizeof hits[0], tu_dcmp);
    double L = 0;
    int inside = nh % 2;   /* odd number of crossings ahead: the origin is inside */
    double from = 0;
    for (int h = 0; h < nh; h++) {
        if (inside) L += hits[h] - from;
        else from = hits[h];
        inside = !inside;
    }
    return L;
}

/* Whether the render o of g clips at the near plane (some vertex behind
 * it, so cells there take the scalar step): the render's trace header
 * says need_clip=1.  Renders once more (pixel 0,0 traced, into memory);
 * -1 if that render fails. */
static inline int tu_need_clip(cvr_pool_t *pool, const cvr_grid_t *g, const cvr_render_opts_t *o)
{
    cvr_render_opts_t t = *o;
    char *buf = NULL;
    size_t len = 0;
    FILE *f = open_memstream(&buf, &len);
    if (!f) return -1;
    t.trace_x = t.trace_y = 0, t.trace = f, t.on_segment = NULL, t.on_rows = NULL;
    cvr_image_t im;
    const int rc = cvr_render(pool, g, &t, &im, NULL, NULL);
    fclose(f);
    const int clips = rc ? -1 : strstr(buf, "need_clip=1") != NULL;
    if (!rc) cvr_image_free(&im);
    free(buf);
    return clips;
}

/* Write a request reproducing a generator scene, and print the command
 * that re-renders pixel (x, y) with a trace. */
static inline void tu_repro(const char *tag, const char *gen, const cvr_gen_opts_t *go, const cvr_camera_t *c,
                            int W, int H, double a, double u, int x, int y)
{
    char path[256];
    snprintf(path, sizeof path, "/tmp/cvr-repro-%s.json", tag);
    FILE *f = fopen(path, "w");
    if (!f) return;
    fprintf(f, "{\"grid\": {\"generator\": {\"name\": \"%s\", \"dims\": [%d, %d, %d], \"amplitude\": %.17g, "
               "\"seed\": %u, \"hole\": %s}},\n", gen, go->dims[0], go->dims[1], go->dims[2], go->amplitude,
            go->seed, go->hole ? "true" : "false");
    fprintf(f, " \"width\": %d, \"height\": %d, \"early_termination\": 1.0,\n", W, H);
    fprintf(f, " \"camera\": {\"position\": [%.17g, %.17g, %.17g], \"focal_point\": [%.17g, %.17g, %.17g], "
               "\"view_up\": [%.17g, %.17g, %.17g], \"view_angle\": %.17g, \"parallel_projection\": %s, "
               "\"parallel_scale\": %.17g},\n", c->position[0], c->position[1], c->position[2],
            c->focal_point[0], c->focal_point[1], c->focal_point[2], c->view_up[0], c->view_up[1], c->view_up[2],
            c->view_angle, c->parallel ? "true" : "false", c->parallel_scale);
    fprintf(f, " \"transfer_function\": {\"rgb_points\": [0, 1, 1, 1], \"opacity_points\": [0, %.17g], "
               "\"unit_distance\": %.17g}}\n", a, u);
    fclose(f);
    fprintf(stderr, "  reproduce: cvrd render %s -o /tmp/cvr-repro-%s.png --trace %d,%d\n", path, tag, x, y);
}

#endif
