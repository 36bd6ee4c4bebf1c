/* test_render.c - the renderer against known answers (STYLE habit 8).
 *
 * 1. Constant opacity a, unit u: every pixel's alpha must be
 *    1 - (1-a)^(L/u) within 1/255, L the exact chord: by the slab method for
 *    boxes, by brute force over all exterior triangles (same diagonal rule,
 *    IBLANK holes included) for non-convex, concave, warped, holed grids,
 *    with perspective and parallel cameras, an eye inside the grid, and
 *    rays that run exactly along grid lines and through vertices.
 * 2. A linear field is reproduced at every face intersection.
 * 3. Images are bitwise identical across thread counts and tile sizes.
 * Every failing pixel prints the command that re-renders it with a trace.
 */
#include "cell.h"
#include "cvr_clock.h"
#include "testutil.h"

static cvr_pool_t *pool1, *pool2;
static int force_scalar;   /* render with the scalar cell test instead of SIMD */
static double sample_dist; /* 0: one sample per segment */

typedef struct scene {
    const char    *tag, *gen;
    cvr_gen_opts_t go;
    cvr_camera_t   cam;
    int            W, H;
    double         a, u;
    int            box_exact;   /* unit cube: slab-method chord */
} scene_t;

static double slab_chord(const double o[3], const double d[3])
{
    double t0 = 0, t1 = INFINITY;
    for (int a = 0; a < 3; a++) {
        if (fabs(d[a]) < 1e-300) {
            if (o[a] < 0 || o[a] > 1) return 0;
            continue;
        }
        double ta = (0 - o[a]) / d[a], tb = (1 - o[a]) / d[a];
        if (ta > tb) { double t = ta; ta = tb; tb = t; }
        if (ta > t0) t0 = ta;
        if (tb < t1) t1 = tb;
    }
    return t1 > t0 ? t1 - t0 : 0;
}

/* on_rows as the daemon's encoder sees it: a copy of each band when it is
 * handed on (the render goes on meanwhile), and whether the bands came in
 * order, each row once. */
typedef struct rows_probe {
    uint8_t *copy;
    int      next, bad;
} rows_probe_t;
static rows_probe_t *rows_probe;   /* when set, render_scene passes it as on_rows */

static int probe_rows(void *arg, const cvr_image_t *im, int y0, int y1)
{
    rows_probe_t *p = arg;
    if (y0 != p->next || y1 <= y0 || y1 > im->height) p->bad = 1;
    else memcpy(p->copy + (size_t)y0 * im->width * 4, im->rgba8 + (size_t)y0 * im->width * 4,
                (size_t)(y1 - y0) * im->width * 4);
    p->next = y1;
    return 0;
}

static int render_scene(const scene_t *sc, cvr_grid_t *g, cvr_pool_t *pool, int tile, cvr_image_t *im,
                        cvr_render_stats_t *st)
{
    cvr_tf_t *tf = malloc(sizeof *tf);
    tu_const_tf(tf, sc->a, sc->u);
    cvr_render_opts_t o;
    cvr_render_opts_init(&o);
    o.width = sc->W, o.height = sc->H, o.camera = sc->cam, o.tf = tf, o.field = 0;
    o.early_termination = 1.0, o.keep_float = 1, o.tile_size = tile, o.scalar = force_scalar;
    o.sample_distance = sample_dist;
    if (rows_probe) o.on_rows = probe_rows, o.on_rows_arg = rows_probe;
    /* CVR_TEST_TRACE=tag:x,y traces one pixel of one scene */
    const char *tr = getenv("CVR_TEST_TRACE");
    size_t tl = strlen(sc->tag);
    if (tr && !strncmp(tr, sc->tag, tl) && tr[tl] == ':') sscanf(tr + tl + 1, "%d,%d", &o.trace_x, &o.trace_y);
    cvr_err_t err;
    int rc = cvr_render(pool, g, &o, im, st, &err);
    if (rc) fprintf(stderr, "render %s: %s\n", sc->tag, err.msg);
    free(tf);
    return rc;
}

static void check_chords(const scene_t *sc)
{
    cvr_grid_t *g;
    cvr_err_t err;
    if (cvr_generate(sc->gen, &sc->go, &g, &err)) {
        TU_CHECK(0, "%s: generate: %s", sc->tag, err.msg);
        return;
    }
    cvr_image_t im;
    cvr_render_stats_t st;
    if (render_scene(sc, g, pool2, 16, &im, &st)) {
        TU_CHECK(0, "%s: render failed", sc->tag);
        cvr_grid_destroy(g);
        return;
    }
    int ntri = 0;
    tu_tri_t *tris = sc->box_exact ? NULL : tu_exterior(g, &ntri);
    int bad = 0, skipped = 0, hit = 0, shown = 0;
    double worst = 0;
    for (int y = 0; y < sc->H; y++)
        for (int x = 0; x < sc->W; x++) {
            double o[3], d[3];
            /* The renderer decides pixel centres on edges as if moved by
             * (eps, eps^2): so does the exact box chord. */
            if (sc->box_exact) tu_rayf(&sc->cam, sc->W, sc->H, x + 1e-7, y + 1e-11, o, d);
            else tu_ray(&sc->cam, sc->W, sc->H, x, y, o, d);
            double L = sc->box_exact ? slab_chord(o, d) : tu_chord(tris, ntri, o, d, 1e-7);
            if (L < 0) {
                skipped++;
                continue;
            }
            if (L > 0) hit++;
            double want = 1 - pow(1 - sc->a, L / sc->u);
            double got = im.rgbaf[4 * ((size_t)y * sc->W + x) + 3];
            double e = fabs(got - want);
            if (e > worst) worst = e;
            if (e > 1.0 / 255) {
                bad++;
                if (shown++ < 3) {
                    fprintf(stderr, "  %s pixel %d,%d: alpha %.6f, chord %.6f gives %.6f\n", sc->tag, x, y, got,
                            L, want);
                    tu_repro(sc->tag, sc->gen, &sc->go, &sc->cam, sc->W, sc->H, sc->a, sc->u, x, y);
                }
            }
        }
    printf("  %-22s %dx%d: %5d hit pixels, %3d undecidable by the oracle, max |alpha error| %.2e, "
           "lost %llu, re-entries %llu, cells %llu\n", sc->tag, sc->W, sc->H, hit, skipped, worst,
           (unsigned long long)st.lost_rays, (unsigned long long)st.reentries,
           (unsigned long long)st.cells_visited);
    TU_CHECK(bad == 0, "%s: %d pixels off by more than 1/255", sc->tag, bad);
    TU_CHECK(hit > sc->W * sc->H / 20, "%s: only %d pixels hit the grid", sc->tag, hit);
    TU_CHECK(skipped * 50 <= hit, "%s: oracle undecidable on %d of %d pixels", sc->tag, skipped, hit);
    TU_CHECK(st.lost_rays == 0, "%s: %llu lost rays", sc->tag, (unsigned long long)st.lost_rays);
    free(tris);
    cvr_image_free(&im);
    cvr_grid_destroy(g);
}

/* ---- linear field at the faces ---------------------------------------------- */
typedef struct seg_probe {
    const cvr_camera_t *cam;
    int W, H, x, y, nseg, bad;
    double worst;
} seg_probe_t;

static void probe_point(seg_probe_t *p, double z, double s)
{
    /* The point at depth z on the pixel's ray, from PROTOCOL §2 alone. */
    double o[3], d[3];
    tu_ray(p->cam, p->W, p->H, p->x, p->y, o, d);
    double D[3], n = 0;
    for (int a = 0; a < 3; a++) D[a] = p->cam->focal_point[a] - p->cam->position[a], n += D[a] * D[a];
    n = sqrt(n);
    double cosang = (d[0] * D[0] + d[1] * D[1] + d[2] * D[2]) / n;
    double t = z / cosang, P[3];
    for (int a = 0; a < 3; a++) P[a] = o[a] + t * d[a];
    double want = cvr_gen_linear(P[0], P[1], P[2]);
    double e = fabs(want - s);
    if (e > p->worst) p->worst = e;
    if (e > 1e-4) p->bad++;
}

static void on_seg(void *arg, double z0, double z1, double s0, double s1)
{
    seg_probe_t *p = arg;
    if (p->nseg++ == 0) probe_point(p, z0, s0);
    probe_point(p, z1, s1);
}

static void check_linear_field(int parallel)
{
    cvr_gen_opts_t go;
    cvr_gen_opts_init(&go);
    go.dims[0] = 5, go.dims[1] = 6, go.dims[2] = 7;
    cvr_grid_t *g;
    cvr_generate("box", &go, &g, NULL);
    cvr_camera_t cam;
    tu_cam(&cam, 2.2, 1.7, 2.9, 0.5, 0.45, 0.55, 0, 1, 0, 35, parallel, 0.9);
    cvr_tf_t *tf = malloc(sizeof *tf);
    tu_const_tf(tf, 0.01, 1);
    int W = 40, H = 36, probes = 0, bad = 0, segs = 0;
    double worst = 0;
    for (int y = 1; y < H; y += 5)
        for (int x = 2; x < W; x += 5) {
            seg_probe_t p = { &cam, W, H, x, y, 0, 0, 0 };
            cvr_render_opts_t o;
            cvr_render_opts_init(&o);
            o.width = W, o.height = H, o.camera = cam, o.tf = tf, o.field = 1, o.early_termination = 1;
            o.trace_x = x, o.trace_y = y, o.on_segment = on_seg, o.on_segment_arg = &p;
            cvr_image_t im;
            cvr_render_stats_t st;
            if (cvr_render(pool1, g, &o, &im, &st, NULL)) {
                TU_CHECK(0, "linear: render failed");
                continue;
            }
            cvr_image_free(&im);
            probes += p.nseg > 0;
            segs += p.nseg;
            bad += p.bad;
            if (p.worst > worst) worst = p.worst;
            if (p.bad) fprintf(stderr, "  linear field off at pixel %d,%d (max error %.3g)\n", x, y, p.worst);
        }
    printf("  linear field (%s): %d pixels, %d segments, max |s - (x+2y+3z)| = %.2e\n",
           parallel ? "parallel" : "perspective", probes, segs, worst);
    TU_CHECK(probes > 20, "linear: only %d probed pixels hit", probes);
    TU_CHECK(bad == 0, "linear: %d face intersections off by more than 1e-4", bad);
    free(tf);
    cvr_grid_destroy(g);
}

/* Eye inside the grid: the scalar where each ray starts (in the cell that
 * holds the eye) is the trilinear interpolation at the eye's point, so a
 * field linear in a box is reproduced there (to the near-plane offset,
 * ~5e-4 of the grid's size, times the gradient). */
typedef struct first_seg {
    int    n;
    double s0;
} first_seg_t;

static void on_first(void *arg, double z0, double z1, double s0, double s1)
{
    (void)z0, (void)z1, (void)s1;
    first_seg_t *f = arg;
    if (f->n++ == 0) f->s0 = s0;
}

/* The unit box generator's grid, n vertices along each axis. */
static cvr_grid_t *unit_box(int n)
{
    cvr_gen_opts_t go;
    cvr_gen_opts_init(&go);
    go.dims[0] = go.dims[1] = go.dims[2] = n;
    cvr_grid_t *g;
    cvr_generate("box", &go, &g, NULL);
    return g;
}

static void check_eye_start(void)
{
    cvr_grid_t *g = unit_box(6);
    cvr_tf_t *tf = malloc(sizeof *tf);
    tu_const_tf(tf, 0.01, 1);
    double worst = 0;
    int probes = 0;
    const double eyes[3][3] = { { 0.31, 0.47, 0.53 }, { 0.77, 0.13, 0.41 }, { 0.52, 0.66, 0.88 } };
    for (int e = 0; e < 3; e++) {
        cvr_camera_t cam;
        tu_cam(&cam, eyes[e][0], eyes[e][1], eyes[e][2], 0.5, 0.5, -1, 0, 1, 0, 60, 0, 1);
        const double want = cvr_gen_linear(eyes[e][0], eyes[e][1], eyes[e][2]);
        for (int y = 1; y < 24; y += 6)
            for (int x = 2; x < 24; x += 6) {
                first_seg_t f = { 0, 0 };
                cvr_render_opts_t o;
                cvr_render_opts_init(&o);
                o.width = o.height = 24, o.camera = cam, o.tf = tf, o.field = 1, o.early_termination = 1;
                o.trace_x = x, o.trace_y = y, o.on_segment = on_first, o.on_segment_arg = &f;
                cvr_image_t im;
                if (cvr_render(pool1, g, &o, &im, NULL, NULL)) continue;
                cvr_image_free(&im);
                if (!f.n) continue;
                probes++;
                worst = tu_worse(worst, fabs(f.s0 - want));
            }
    }
    printf("  eye inside: %d rays start at the eye's scalar within %.2e (field x+2y+3z)\n", probes, worst);
    TU_CHECK(probes >= 40, "eye inside: only %d rays started", probes);
    TU_CHECK(worst < 1e-3, "eye inside: start scalar off by %.3g", worst);
    free(tf);
    cvr_grid_destroy(g);
}

/* White, opacity ramp 0 at s = 0 to 1 at s = hi, unit distance 1. */
static void white_ramp_tf(cvr_tf_t *tf, float hi)
{
    cvr_tf_init(tf);
    const double rgb[4] = { 0, 1, 1, 1 }, op[4] = { 0, 0, hi, 1 };
    cvr_tf_set_rgb(tf, rgb, 1, "rgb", NULL);
    cvr_tf_set_opacity(tf, op, 2, "op", NULL);
    const float r[2] = { 0, hi };
    cvr_tf_compile(tf, r, NULL);
}
/* ---- opacity reaching 1: no speckles ------------------------------------------
 * Linear field s = x + 2y + 3z on the unit cube, opacity ramp 0 -> 1 over
 * [0, 6]: where the ray nears the corner (1,1,1) the extinction -ln(1-a)
 * diverges.  Every pixel's alpha must follow a fine numerical integration
 * of the same transfer function along its ray (the renderer samples each
 * segment once, hence the tolerance); an interval next to the opaque end
 * must not turn a pixel opaque. */
static void check_ramp_to_one(void)
{
    cvr_grid_t *g = unit_box(13);
    cvr_camera_t cam;
    tu_cam(&cam, 2.3, 2.1, 2.6, 0.55, 0.5, 0.5, 0, 1, 0, 30, 0, 1);
    cvr_tf_t *tf = malloc(sizeof *tf);
    white_ramp_tf(tf, 6);
    const int W = 64, H = 64;
    cvr_render_opts_t o;
    cvr_render_opts_init(&o);
    o.width = W, o.height = H, o.camera = cam, o.tf = tf, o.field = 1, o.early_termination = 1, o.keep_float = 1;
    cvr_image_t im;
    cvr_render_stats_t st;
    if (cvr_render(pool2, g, &o, &im, &st, NULL)) {
        TU_CHECK(0, "ramp: render failed");
        free(tf), cvr_grid_destroy(g);
        return;
    }
    double worst = 0;
    int bad = 0, hit = 0;
    for (int y = 0; y < H; y++)
        for (int x = 0; x < W; x++) {
            double org[3], d[3];
            tu_rayf(&cam, W, H, x + 1e-7, y + 1e-11, org, d);
            double t0 = 0, t1 = INFINITY;
            for (int a = 0; a < 3; a++) {
                double ta = (0 - org[a]) / d[a], tb = (1 - org[a]) / d[a];
                if (ta > tb) { double t = ta; ta = tb; tb = t; }
                if (ta > t0) t0 = ta;
                if (tb < t1) t1 = tb;
            }
            double tau = 0;
            if (t1 > t0) {
                hit++;
                const int n = 4000;
                for (int k = 0; k < n; k++) {
                    double t = t0 + (t1 - t0) * (k + 0.5) / n, P[3];
                    for (int a = 0; a < 3; a++) P[a] = org[a] + t * d[a];
                    double aa = cvr_gen_linear(P[0], P[1], P[2]) / 6;
                    aa = aa > 1 - 1e-12 ? 1 - 1e-12 : aa;
                    tau += -log1p(-aa) * (t1 - t0) / n;
                }
            }
            double want = 1 - exp(-tau), got = im.rgbaf[4 * (y * W + x) + 3], e = fabs(got - want);
            if (e > worst) worst = e;
            if (e > 0.04 && bad++ < 3)
                fprintf(stderr, "  ramp pixel %d,%d: alpha %.4f, integral gives %.4f\n", x, y, got, want);
        }
    printf("  opacity ramp to 1: %d hit pixels, max |alpha error| %.3f\n", hit, worst);
    TU_CHECK(hit > 500, "ramp: only %d pixels hit", hit);
    TU_CHECK(bad == 0, "ramp: %d pixels off by more than 0.04 (speckles?)", bad);
    cvr_image_free(&im);
    free(tf);
    cvr_grid_destroy(g);
}

/* Just below the end where the opacity reaches 1, the compiled pieces must
 * not blend towards "infinite" extinction: a short segment there is not
 * opaque, and at the end (and beyond, clamped) it is. */
static void check_opaque_end(void)
{
    cvr_tf_t *tf = malloc(sizeof *tf);
    white_ramp_tf(tf, 1);
    int bad = 0;
    for (int k = 1; k <= 4; k++) {
        double s = 1.0 - 1e-3 * k, v[4];
        cvr_tf_eval(tf, s, v);
        double sigma = -log1p(-fmin(v[3], 1 - 1e-300));
        if (!(sigma < 50)) bad++, fprintf(stderr, "  opacity at s=%.6f: extinction %.3g per unit\n", s, sigma);
    }
    double v[4];
    cvr_tf_eval(tf, 1.0, v);
    TU_CHECK(v[3] == 1.0, "opacity at the opaque end: %.17g", v[3]);
    TU_CHECK(bad == 0, "opaque end: %d samples before the opaque entry are all but opaque", bad);
    printf("  extinction just below the opaque end stays finite\n");
    free(tf);
}

/* ---- the exact segment integral ------------------------------------------------
 * A 4^3-cell unit box whose field is x, and random transfer functions whose
 * narrow peaks (widths 1e-3..3e-2 of the range), steps, colour ramps and
 * opaque plateaus lie inside single cells (each cell spans 0.25 of the
 * range).  Each pixel against front-to-back compositing of the model along
 * its ray, evaluated here from the points (tu_tf_eval), with 10000 steps
 * over the ray's chord through the box (400000 where that sum is in doubt).
 * Pixels whose ray meets the box within 1e-3 of an edge (silhouettes) are
 * not compared.  Then sample_distance -> 0 converges to the default image. */
static void set_tu_tf(cvr_tf_t *tf, const tu_tf_t *t)
{
    cvr_tf_init(tf);
    cvr_tf_set_rgb(tf, &t->c[0][0], t->nc, "rgb", NULL);
    cvr_tf_set_opacity(tf, &t->o[0][0], t->no, "op", NULL);
    tf->unit_distance = t->unit;
    const float r[2] = { 0, 1 };
    cvr_tf_compile(tf, r, NULL);
}

/* The ray's chord [t0, t1] through the unit cube; 0 if it misses or meets
 * the cube within eps of an edge. */
static int cube_chord(const double o[3], const double d[3], double eps, double *t0, double *t1)
{
    double a = 0, b = INFINITY;
    for (int k = 0; k < 3; k++) {
        double ta = (0 - o[k]) / d[k], tb = (1 - o[k]) / d[k];
        if (ta > tb) { double t = ta; ta = tb; tb = t; }
        a = fmax(a, ta), b = fmin(b, tb);
    }
    if (!(b > a)) return 0;
    const double ts[2] = { a, b };
    for (int e = 0; e < 2; e++) {   /* both ends well inside a face */
        int inner = 0;
        for (int k = 0; k < 3; k++) {
            const double x = o[k] + ts[e] * d[k];
            inner += x > eps && x < 1 - eps;
        }
        if (inner < 2) return 0;
    }
    *t0 = a, *t1 = b;
    return 1;
}

/* The oracles' grid: the unit box, 4^3 cells, field 1 = x over [0, 1]. */
static cvr_grid_t *x_box(void)
{
    cvr_grid_t *g = unit_box(5);
    for (int64_t v = 0; v < g->n_vertices; v++) g->fields[1].values[v] = g->xyz[3 * v];
    g->fields[1].range[0] = 0, g->fields[1].range[1] = 1;
    return g;
}

/* One fine sample of the reference integral: colour and opacity v over a
 * step dt, opacity corrected to the TF's unit distance, composited front to
 * back into C, T. */
static inline void model_sample(double C[3], double *T, const double v[4], double dt, double unit)
{
    const double al = v[3] >= 1 ? 1 : -expm1(log1p(-v[3]) * dt / unit);
    for (int c = 0; c < 3; c++) C[c] += *T * al * v[c];
    *T *= 1 - al;
}

static void model_ray(const tu_tf_t *t, const double o[3], const double d[3], double t0, double t1, int m,
                      double out[4])
{
    double C[3] = { 0, 0, 0 }, T = 1, dt = (t1 - t0) / m;
    for (int k = 0; k < m && T > 0; k++) {
        double v[4];
        tu_tf_eval((void *)t, o[0] + (t0 + (k + 0.5) * dt) * d[0], v);
        model_sample(C, &T, v, dt, t->unit);
    }
    out[0] = C[0], out[1] = C[1], out[2] = C[2], out[3] = 1 - T;
}

static int render_x_box(cvr_grid_t *g, const cvr_camera_t *cam, const cvr_tf_t *tf, int W, int H, double sd,
                        cvr_image_t *im)
{
    cvr_render_opts_t o;
    cvr_render_opts_init(&o);
    o.width = W, o.height = H, o.camera = *cam, o.tf = tf, o.field = 1, o.early_termination = 1, o.keep_float = 1;
    o.sample_distance = sd;
    return cvr_render(pool2, g, &o, im, NULL, NULL);
}

static double pixel_err(const float *px, const double ref[4])
{
    double e = 0;
    for (int c = 0; c < 4; c++) e = tu_worse(e, fabs(px[c] - ref[c]));
    return e;
}

static void check_exact_integral(void)
{
    cvr_grid_t *g = x_box();
    cvr_camera_t cam;
    tu_cam(&cam, 2.1, 1.4, 2.6, 0.5, 0.5, 0.5, 0, 1, 0, 30, 0, 1);
    const int W = 48, H = 48, NTF = 12;
    cvr_tf_t *tf = malloc(sizeof *tf);
    uint64_t rng = 20261216;   /* the seed */
    double worst = 0;
    int compared = 0, over1 = 0, over25 = 0, worst_tf = -1;
    for (int f = 0; f < NTF; f++) {
        tu_tf_t t;
        tu_tf_random(&t, f % 3 == 1, &rng);
        set_tu_tf(tf, &t);
        cvr_image_t im;
        if (render_x_box(g, &cam, tf, W, H, 0, &im)) {
            TU_CHECK(0, "exact integral: render failed");
            continue;
        }
        for (int y = 0; y < H; y++)
            for (int x = 0; x < W; x++) {
                double o[3], d[3], t0, t1, ref[4];
                tu_ray(&cam, W, H, x, y, o, d);
                if (!cube_chord(o, d, 1e-3, &t0, &t1)) continue;
                const float *px = &im.rgbaf[4 * (y * W + x)];
                model_ray(&t, o, d, t0, t1, 10000, ref);
                double e = pixel_err(px, ref);
                if (e > 0.5 / 255) model_ray(&t, o, d, t0, t1, 400000, ref), e = pixel_err(px, ref);
                compared++;
                if (e > worst) worst = e, worst_tf = f;
                over25 += e > 2.5 / 255;
                if (e > 1.0 / 255 && over1++ < 4)
                    fprintf(stderr, "  exact integral tf %d pixel %d,%d: rgba %.4f %.4f %.4f %.4f, model %.4f %.4f %.4f "
                            "%.4f\n", f, x, y, px[0], px[1], px[2], px[3], ref[0], ref[1], ref[2], ref[3]);
            }
        cvr_image_free(&im);
    }
    printf("  exact integral: %d random transfer functions, %d pixels compared: worst %.3f/255 (tf %d), %d over "
           "1/255, %d over 2.5/255\n", NTF, compared, worst * 255, worst_tf, over1, over25);
    TU_CHECK(compared > 12 * 800, "exact integral: only %d pixels compared", compared);
    TU_CHECK(over1 == 0, "exact integral: %d pixels off by more than 1/255", over1);

    /* sample_distance -> 0: the sub-stepped image converges to the default one
     * (a transfer function with peaks no narrower than 1e-2 of the range) */
    tu_tf_t t = { .nc = 3, .no = 7, .unit = 0.3 };
    const double c[3][4] = { { 0, 0.1, 0.2, 0.9 }, { 0.5, 0.9, 0.9, 0.2 }, { 1, 0.8, 0.1, 0.1 } };
    const double op[7][2] = { { 0, 0 }, { 0.3, 0 }, { 0.32, 0.9 }, { 0.34, 0 }, { 0.6, 0.1 }, { 0.7, 0.6 }, { 1, 0.2 } };
    memcpy(t.c, c, sizeof c), memcpy(t.o, op, sizeof op);
    set_tu_tf(tf, &t);
    cvr_image_t ref;
    double prev = INFINITY;
    int monotone = 1;
    if (render_x_box(g, &cam, tf, W, H, 0, &ref) == 0) {
        const double sds[4] = { 0.05, 0.0125, 0.003, 0.0008 };
        for (int k = 0; k < 4; k++) {
            cvr_image_t im;
            if (render_x_box(g, &cam, tf, W, H, sds[k], &im)) continue;
            double mx = 0;
            for (int i = 0; i < 4 * W * H; i++) mx = tu_worse(mx, fabs(im.rgbaf[i] - ref.rgbaf[i]));
            printf("  sample_distance %.4f: max difference to the exact integral %.3f/255\n", sds[k], mx * 255);
            monotone &= mx < prev;
            prev = mx;
            cvr_image_free(&im);
        }
        cvr_image_free(&ref);
    }
    TU_CHECK(monotone, "sample_distance -> 0: the difference to the default image does not shrink");
    TU_CHECK(prev < 1.0 / 255, "sample_distance 0.0008: still %.3f/255 from the default image", prev * 255);
    free(tf);
    cvr_grid_destroy(g);
}

/* The oracle's box under random transfer functions with opaque plateaus
 * (and peaks reaching opacity 1), and one of few pieces with an opaque
 * interval: the 16-lane walk's segments through
 * opaque pieces give the scalar walk's bits, every channel finite. */
static void check_opaque_walks(void)
{
    cvr_grid_t *g = x_box();
    cvr_camera_t cam;
    tu_cam(&cam, 2.1, 1.4, 2.6, 0.5, 0.5, 0.5, 0, 1, 0, 30, 0, 1);
    const int W = 48, H = 48, NTF = 8;
    const size_t n = (size_t)W * H * 4;
    cvr_tf_t *tf = malloc(sizeof *tf);
    uint64_t rng = 20261222;   /* the seed */
    int same = 0, finite = 1, pmin = 1 << 30, pmax = 0;
    for (int f = 0; f <= NTF; f++) {
        tu_tf_t t;
        if (f < NTF) {
            tu_tf_random(&t, 1, &rng);
        } else {   /* and one of few pieces (the walk's tables by permutes, not gathers) */
            tu_tf_t few = { .nc = 2, .no = 6, .unit = 0.2 };
            const double c[2][4] = { { 0, 0.9, 0.2, 0.1 }, { 1, 0.1, 0.5, 0.9 } };
            const double op[6][2] = { { 0, 0.05 }, { 0.4, 0.05 }, { 0.4, 1 }, { 0.6, 1 }, { 0.6, 0.1 }, { 1, 0.1 } };
            memcpy(few.c, c, sizeof c), memcpy(few.o, op, sizeof op);
            t = few;
        }
        set_tu_tf(tf, &t);
        pmin = tf->pi.n < pmin ? tf->pi.n : pmin, pmax = tf->pi.n > pmax ? tf->pi.n : pmax;
        cvr_image_t im[2];
        int ok = 1;
        for (int k = 0; k < 2; k++) {
            force_scalar = k;
            cvr_render_opts_t o;
            cvr_render_opts_init(&o);
            o.width = W, o.height = H, o.camera = cam, o.tf = tf, o.field = 1, o.early_termination = 1;
            o.keep_float = 1, o.scalar = force_scalar;
            ok &= cvr_render(pool2, g, &o, &im[k], NULL, NULL) == 0;
        }
        force_scalar = 0;
        TU_CHECK(ok, "opaque plateaus: render failed");
        if (!ok) continue;
        for (size_t i = 0; i < n; i++) finite &= isfinite(im[0].rgbaf[i]) != 0;
        const int eq = memcmp(im[0].rgbaf, im[1].rgbaf, n * sizeof(float)) == 0 && memcmp(im[0].rgba8, im[1].rgba8, n) == 0;
        TU_CHECK(eq, "opaque plateaus: tf %d: the 16-lane walk's image differs from the scalar walk's", f);
        same += eq;
        cvr_image_free(&im[0]), cvr_image_free(&im[1]);
    }
    TU_CHECK(finite, "opaque plateaus: a channel of the 16-lane walk's image is not finite");
    printf("  opaque plateaus: %d of %d transfer functions (%d..%d pieces), the 16-lane and the scalar walk the same "
           "bits\n", same, NTF + 1, pmin, pmax);
    free(tf);
    cvr_grid_destroy(g);
}

/* ---- the exact integral on unseen transfer functions ---------------------------
 * The oracle above, over many more transfer functions of the same kinds,
 * drawn from a wider generator than the one the renderer was tuned on
 * (seeded; CVR_TEST_SEED picks another draw): opacity peaks (symmetric or
 * not, widths 1e-3..0.1 of the range, up to opacity 1), steps up and down
 * (zero width: two points at one s) and plateaus, ramps of width 1e-3..0.2
 * (a cell spans 0.25), colour ramps as narrow and colour steps; a quarter
 * with a preset's colours (Diverging, Lab: the colour-space model); unit
 * distances 0.03..3; each under its own camera (orbit, distance, some
 * parallel).  The reference: front-to-back compositing of the model along
 * the ray, cut exactly at every breakpoint the ray's scalar crosses and
 * sub-stepped within (2000 steps; 16000 where the pixel is off by more
 * than 0.3/255, 128000 where still by more than 0.6/255).  Pixels whose ray meets the box within 1e-3 of an edge
 * (silhouettes) are not compared.  Asserted: 99.5% of the pixels within
 * 2.5/255, and every one within 1/255 (RENDERING.md's bound). */
#define HID_TABLE 65536
typedef struct hid_tf {
    tu_tf_t   t;
    cvr_tf_t *model;   /* a preset's colours: evaluated by the colour-space model, else NULL (RGB points) */
    float    *table;   /* the model's colours at HID_TABLE + 1 scalars over [0, 1] (interpolated: ~1e-9 off) */
} hid_tf_t;

/* A preset's colour at s from the table of its model. */
static void hid_colour(const hid_tf_t *h, double s, double v[3])
{
    const double u = fmin(1, fmax(0, s)) * HID_TABLE;
    const int i = u >= HID_TABLE ? HID_TABLE - 1 : (int)u;
    const double f = u - i;
    for (int c = 0; c < 3; c++) v[c] = h->table[3 * i + c] + f * (h->table[3 * i + 3 + c] - h->table[3 * i + c]);
}

static int cmp_double(const void *a, const void *b)
{
    const double x = *(const double *)a, y = *(const double *)b;
    return x < y ? -1 : x > y;
}

static void hid_random(hid_tf_t *h, uint64_t *rng, cvr_tf_t *model_store, float *table)
{
    tu_tf_t *t = &h->t;
    double pts[96][2];
    int n = 0;
    pts[n][0] = 0, pts[n++][1] = 0.03 * tu_urand(rng);
    const int nfeat = 2 + (int)(5 * tu_urand(rng));
    for (int k = 0; k < nfeat && n < 80; k++) {
        const double c = 0.03 + 0.94 * tu_urand(rng), u = tu_urand(rng);
        const double w = exp(log(1e-3) + tu_urand(rng) * log(100.0)), h0 = tu_urand(rng) < 0.25 ? 1 : tu_urand(rng);
        const double base = 0.02 * tu_urand(rng);
        if (u < 0.35) {   /* a peak, sometimes lopsided */
            const double w2 = tu_urand(rng) < 0.5 ? w : exp(log(1e-3) + tu_urand(rng) * log(100.0));
            pts[n][0] = c - w, pts[n++][1] = base;
            pts[n][0] = c, pts[n++][1] = h0;
            pts[n][0] = c + w2, pts[n++][1] = base;
        } else if (u < 0.6) {   /* a plateau between two zero-width steps */
            pts[n][0] = c, pts[n++][1] = base;
            pts[n][0] = c, pts[n++][1] = h0 * 0.8;
            pts[n][0] = c + 2 * w, pts[n++][1] = h0 * 0.8;
            pts[n][0] = c + 2 * w, pts[n++][1] = base;
        } else if (u < 0.8) {   /* a ramp up (or down) narrower than a cell, then flat */
            const int up = tu_urand(rng) < 0.5;
            pts[n][0] = c, pts[n++][1] = up ? base : h0 * 0.7;
            pts[n][0] = c + 2 * w, pts[n++][1] = up ? h0 * 0.7 : base;
            pts[n][0] = c + 2 * w + 0.05, pts[n++][1] = up ? h0 * 0.7 : base;
            pts[n][0] = c + 2 * w + 0.06, pts[n++][1] = base;
        } else {   /* a step up that stays until the next feature */
            pts[n][0] = c, pts[n++][1] = base;
            pts[n][0] = c, pts[n++][1] = 0.5 * h0;
        }
    }
    pts[n][0] = 1, pts[n++][1] = 0.03 * tu_urand(rng);
    for (int i = 1; i < n; i++)   /* stable sort by s */
        for (int j = i; j > 0 && pts[j][0] < pts[j - 1][0]; j--) {
            double a = pts[j][0], b = pts[j][1];
            pts[j][0] = pts[j - 1][0], pts[j][1] = pts[j - 1][1], pts[j - 1][0] = a, pts[j - 1][1] = b;
        }
    t->no = 0;
    for (int i = 0; i < n; i++) t->o[t->no][0] = fmin(1, fmax(0, pts[i][0])), t->o[t->no++][1] = pts[i][1];
    /* colours: a few broad points, then narrow ramps and steps between them */
    double cs[64];
    int nc = 2 + (int)(4 * tu_urand(rng));
    for (int i = 0; i < nc; i++) cs[i] = (double)i / (nc - 1);
    const int nnarrow = (int)(4 * tu_urand(rng));
    for (int k = 0; k < nnarrow; k++) {
        const double c = 0.05 + 0.9 * tu_urand(rng), w = tu_urand(rng) < 0.4 ? 0 : exp(log(1e-3) + tu_urand(rng) * log(100.0));
        cs[nc++] = c, cs[nc++] = fmin(1, c + w);
    }
    qsort(cs, (size_t)nc, sizeof *cs, cmp_double);
    t->nc = nc;
    for (int i = 0; i < nc; i++) {
        t->c[i][0] = cs[i];
        for (int c = 1; c < 4; c++) t->c[i][c] = tu_urand(rng);
    }
    t->unit = exp(log(0.03) + tu_urand(rng) * log(100.0));
    h->model = NULL;
    if (tu_urand(rng) < 0.25) {   /* a preset's colours in its colour space, this opacity */
        static const char *const pr[3] = { "Cool to Warm", "Blue Orange (divergent)", "Viridis (matplotlib)" };
        cvr_tf_init(model_store);
        cvr_tf_set_preset(model_store, pr[(int)(3 * tu_urand(rng)) % 3], NULL);
        cvr_tf_set_opacity(model_store, &t->o[0][0], t->no, "op", NULL);
        model_store->unit_distance = t->unit;
        const float r[2] = { 0, 1 };
        cvr_tf_compile(model_store, r, NULL);
        h->model = model_store, h->table = table;
        for (int i = 0; i <= HID_TABLE; i++) {
            double m[4];
            cvr_tf_eval_model(model_store, (double)i / HID_TABLE, m);
            for (int c = 0; c < 3; c++) table[3 * i + c] = (float)m[c];
        }
    }
}

/* Front-to-back compositing of the model along the ray's chord [t0, t1]
 * (scalar x = o[0] + t d[0]), cut at the breakpoints bp[0..nbp) and with
 * about m sub-steps in all, at least 4 per cut. */
static void hid_ray(const hid_tf_t *h, const double *bp, int nbp, const double o[3], const double d[3], double t0,
                    double t1, int m, double out[4])
{
    double ts[200];
    int nt = 0;
    ts[nt++] = t0;
    for (int i = 0; i < nbp && nt < 198; i++) {
        const double t = (bp[i] - o[0]) / d[0];
        if (t > t0 && t < t1) ts[nt++] = t;
    }
    ts[nt++] = t1;
    qsort(ts, (size_t)nt, sizeof *ts, cmp_double);
    double C[3] = { 0, 0, 0 }, T = 1;
    for (int k = 0; k + 1 < nt && T > 0; k++) {
        const double len = ts[k + 1] - ts[k];
        if (!(len > 0)) continue;
        int ns = (int)ceil(m * len / (t1 - t0));
        if (ns < 4) ns = 4;
        const double dt = len / ns;
        /* no breakpoint inside the cut: the points' values are linear in t
         * there, known from two evaluations strictly inside */
        double va[4], vb[4];
        const double ta = ts[k] + 0.25 * len, tb = ts[k] + 0.75 * len;
        tu_tf_eval((void *)&h->t, o[0] + ta * d[0], va);
        tu_tf_eval((void *)&h->t, o[0] + tb * d[0], vb);
        for (int q = 0; q < ns && T > 0; q++) {
            const double t = ts[k] + (q + 0.5) * dt, f = (t - ta) / (tb - ta);
            double v[4];
            for (int c = 0; c < 4; c++) v[c] = va[c] + f * (vb[c] - va[c]);
            if (h->model) hid_colour(h, o[0] + t * d[0], v);
            model_sample(C, &T, v, dt, h->t.unit);
        }
    }
    out[0] = C[0], out[1] = C[1], out[2] = C[2], out[3] = 1 - T;
}

static void check_unseen_tfs(void)
{
    cvr_grid_t *g = x_box();
    const char *seed_env = getenv("CVR_TEST_SEED");
    uint64_t rng = seed_env ? strtoull(seed_env, NULL, 0) : 0x5eed2026u;
    if (!rng) rng = 1;
    const uint64_t seed = rng;
    const int W = 32, H = 32, NTF = 160;
    const double t_start = cvr_now_ms();
    cvr_tf_t *tf = malloc(sizeof *tf), *model = malloc(sizeof *model);
    float *table = malloc(3 * (HID_TABLE + 1) * sizeof *table);
    double worst = 0, worst_ref[4] = { 0 };
    float worst_px[4] = { 0 };
    int compared = 0, over1 = 0, over25 = 0, worst_tf = -1, refined = 0, presets = 0;
    for (int f = 0; f < NTF; f++) {
        hid_tf_t h;
        hid_random(&h, &rng, model, table);
        presets += h.model != NULL;
        if (h.model) {   /* the renderer gets the same: the preset's colours, these opacity points */
            memcpy(tf, model, sizeof *tf);
        } else {
            set_tu_tf(tf, &h.t);
            tf->unit_distance = h.t.unit;
        }
        if (!h.model) {
            const float r[2] = { 0, 1 };
            cvr_tf_compile(tf, r, NULL);
        }
        /* a camera of its own: around the box, 1.9..3.5 from its centre */
        const double az = 2 * M_PI * tu_urand(&rng), el = 1.2 * (tu_urand(&rng) - 0.5), r = 1.9 + 1.6 * tu_urand(&rng);
        const int par = tu_urand(&rng) < 0.2;
        cvr_camera_t cam;
        tu_cam(&cam, 0.5 + r * cos(el) * cos(az), 0.5 + r * sin(el), 0.5 + r * cos(el) * sin(az), 0.5, 0.5, 0.5, 0, 1,
               0, 30, par, 0.9);
        cvr_image_t im;
        if (render_x_box(g, &cam, tf, W, H, 0, &im)) {
            TU_CHECK(0, "unseen tf %d: render failed", f);
            continue;
        }
        double bp[256];
        int nbp = 0;
        for (int i = 0; i < h.t.no; i++) bp[nbp++] = h.t.o[i][0];
        if (!h.model)
            for (int i = 0; i < h.t.nc; i++) bp[nbp++] = h.t.c[i][0];
        else   /* the preset's points (its own s range, 0..1) */
            for (int i = 0; i < tf->n_rgb && nbp < 256; i++) bp[nbp++] = tf->rgb[4 * i];
        for (int y = 0; y < H; y++)
            for (int x = 0; x < W; x++) {
                double o[3], d[3], t0, t1, ref[4];
                tu_ray(&cam, W, H, x, y, o, d);
                if (!cube_chord(o, d, 1e-3, &t0, &t1)) continue;
                const float *px = &im.rgbaf[4 * (y * W + x)];
                hid_ray(&h, bp, nbp, o, d, t0, t1, 2000, ref);
                double e = pixel_err(px, ref);
                if (e > 0.3 / 255) {   /* the reference at 8 times the steps, then 64 times */
                    hid_ray(&h, bp, nbp, o, d, t0, t1, 16000, ref);
                    e = pixel_err(px, ref);
                    if (e > 0.6 / 255) hid_ray(&h, bp, nbp, o, d, t0, t1, 128000, ref), e = pixel_err(px, ref), refined++;
                }
                compared++;
                if (e > worst) worst = e, worst_tf = f, memcpy(worst_ref, ref, sizeof ref), memcpy(worst_px, px, sizeof worst_px);
                over25 += e > 2.5 / 255;
                if (e > 1.0 / 255 && over1++ < 4)
                    fprintf(stderr, "  unseen tf %d pixel %d,%d: rgba %.4f %.4f %.4f %.4f, model %.4f %.4f %.4f %.4f\n",
                            f, x, y, px[0], px[1], px[2], px[3], ref[0], ref[1], ref[2], ref[3]);
            }
        cvr_image_free(&im);
    }
    printf("  unseen transfer functions (seed %#llx): %d (%d with a preset's colour space), %d pixels: worst "
           "%.3f/255 (tf %d: rgba %.4f %.4f %.4f %.4f, model %.4f %.4f %.4f %.4f), %d over 1/255, %d over 2.5/255 "
           "(%.3f%%); %d references refined; %.1f s\n",
           (unsigned long long)seed, NTF, presets, compared, worst * 255, worst_tf, worst_px[0], worst_px[1],
           worst_px[2], worst_px[3], worst_ref[0], worst_ref[1], worst_ref[2], worst_ref[3], over1, over25,
           100.0 * over25 / (compared ? compared : 1), refined, (cvr_now_ms() - t_start) / 1000);
    TU_CHECK(compared > NTF * 200, "unseen tfs: only %d pixels compared", compared);
    TU_CHECK(over25 <= compared / 200, "unseen tfs: %d of %d pixels over 2.5/255", over25, compared);
    TU_CHECK(over1 == 0, "unseen tfs: %d pixels over 1/255", over1);
    free(tf);
    free(model);
    free(table);
    cvr_grid_destroy(g);
}

/* ---- determinism -------------------------------------------------------------- */
static void check_determinism(const scene_t *sc)
{
    cvr_grid_t *g;
    cvr_generate(sc->gen, &sc->go, &g, NULL);
    cvr_image_t ref;
    cvr_render_stats_t st;
    if (render_scene(sc, g, pool1, 32, &ref, &st)) {
        TU_CHECK(0, "determinism: reference render failed");
        cvr_grid_destroy(g);
        return;
    }
    const int tiles[] = { 4, 8, 13, 16, 64, 256 };
    const size_t n = (size_t)sc->W * sc->H * 4;
    rows_probe_t probe = { malloc(n), 0, 0 };
    for (int t = 0; t < 6; t++)
        for (int p = 0; p < 2; p++) {
            cvr_image_t im;
            /* every other render hands its rows on as they are finished */
            probe.next = probe.bad = 0;
            rows_probe = (t + p) % 2 ? &probe : NULL;
            int rc = render_scene(sc, g, p ? pool2 : pool1, tiles[t], &im, &st);
            rows_probe = NULL;
            if (rc) {
                TU_CHECK(0, "determinism: render failed");
                continue;
            }
            TU_CHECK(memcmp(im.rgba8, ref.rgba8, n) == 0 && memcmp(im.rgbaf, ref.rgbaf, n * sizeof(float)) == 0,
                     "%s: image differs with %d threads, tile %d", sc->tag, p + 1, tiles[t]);
            if ((t + p) % 2)
                TU_CHECK(!probe.bad && probe.next == sc->H && memcmp(probe.copy, im.rgba8, n) == 0,
                         "%s: on_rows with %d threads, tile %d: rows in order, each once, all, final when handed on",
                         sc->tag, p + 1, tiles[t]);
            cvr_image_free(&im);
        }
    free(probe.copy);
    /* the scalar cell test must give the same bits as the SIMD one */
    cvr_image_t sim;
    force_scalar = 1;
    if (render_scene(sc, g, pool2, 16, &sim, &st) == 0) {
        TU_CHECK(memcmp(sim.rgba8, ref.rgba8, n) == 0 && memcmp(sim.rgbaf, ref.rgbaf, n * sizeof(float)) == 0,
                 "%s: scalar cell test differs from SIMD", sc->tag);
        cvr_image_free(&sim);
    } else {
        TU_CHECK(0, "determinism: scalar render failed");
    }
    force_scalar = 0;
    printf("  determinism %-16s identical over 1-2 threads x tiles 4..256, SIMD and scalar\n", sc->tag);
    cvr_image_free(&ref);
    cvr_grid_destroy(g);
}

/* ---- a cell at the eye --------------------------------------------------------
 * One or two sheared cells of a slab [-1, 1]^2 x [0, th] with the eye just
 * in front of it looking through it, one corner pushed behind the near
 * plane (on the slab's front, so rays start at caps, or its back, so they
 * leave by clipped triangles): the other corners lie so close to the eye
 * plane that they project thousands of pixels off the image.  Any cell
 * with a corner behind the near plane must take the scalar step;
 * in the usual views the 16-lane test's float error bound, grown by that
 * corner's X = CVR_PV_INVALID, sends it there anyway - here it does not,
 * and only the corner test does.  Random slabs (fixed seed), the 16-lane
 * walk against the scalar walk over threads and tiles: the same bytes. */
/* cell.h's tables against CVR_TRI: each triangle's cyclic edges (lower
 * corner first, the direction's sign as CVR_TRI_ESIGN), their edge sets and
 * positive sets, and the pick trees of the 16-lane step - corner k and the
 * edge opposite it - for every triangle. */
static void check_cell_tables(void)
{
    for (int t = 0; t < 12; t++) {
        uint32_t mask = 0, pos = 0;
        for (int j = 0; j < 3; j++) {
            const int a = CVR_TRI[t][j], b = CVR_TRI[t][(j + 1) % 3], e = CVR_TRI_EDGE[t][j];
            TU_CHECK(CVR_EDGE[e][0] == (a < b ? a : b) && CVR_EDGE[e][1] == (a < b ? b : a),
                     "triangle %d edge %d: CVR_EDGE[%d] is (%d, %d), not corners %d, %d", t, j, e,
                     CVR_EDGE[e][0], CVR_EDGE[e][1], a, b);
            TU_CHECK(CVR_TRI_ESIGN[t & 1][j] == (a < b ? 1 : -1), "triangle %d edge %d: direction sign", t, j);
            mask |= 1u << e;
            if (a < b) pos |= 1u << e;
        }
        TU_CHECK(CVR_TRI_EMASK[t] == mask && CVR_TRI_EMASK_V[t] == mask, "triangle %d: edge set 0x%x, not 0x%x", t,
                 CVR_TRI_EMASK[t], mask);
        TU_CHECK(CVR_TRI_EPOS[t] == pos && CVR_TRI_EPOS_V[t] == pos && CVR_TRI_ENEG_V[t] == (mask ^ pos),
                 "triangle %d: positive set 0x%x, not 0x%x", t, CVR_TRI_EPOS[t], pos);
        TU_CHECK(((CVR_TRI_OUTWARD >> t) & 1) == (CVR_FACE_OUT[t >> 1] > 0), "triangle %d: CVR_TRI_OUTWARD", t);
        for (int k = 0; k < 3; k++) {
            const int c = cvr_pick_eval(CVR_PICK_CORNER[k], CVR_PICK_CORNER_N[k], t);
            const int e = cvr_pick_eval(CVR_PICK_WEIGHT[k], CVR_PICK_WEIGHT_N[k], t);
            TU_CHECK(c == CVR_TRI[t][k], "triangle %d: corner pick %d gives corner %d, not %d", t, k, c, CVR_TRI[t][k]);
            TU_CHECK(e == CVR_TRI_EDGE[t][(k + 1) % 3], "triangle %d: weight pick %d gives edge %d, not %d", t, k, e,
                     CVR_TRI_EDGE[t][(k + 1) % 3]);
        }
    }
}

static void check_clip_slabs(void)
{
    cvr_tf_t *tf = malloc(sizeof *tf);
    tu_const_tf(tf, 0.3, 0.003);
    uint64_t rng = 777;
    const int W = 96, H = 96, nviews = 48;
    int clipped = 0, differ = 0, renders = 0;
    for (int it = 0; it < nviews; it++) {
        cvr_gen_opts_t go;
        cvr_gen_opts_init(&go);
        go.dims[0] = go.dims[1] = 2 + (int)(2 * tu_urand(&rng)), go.dims[2] = 2;
        cvr_grid_t *g;
        if (cvr_generate("box", &go, &g, NULL)) {
            TU_CHECK(0, "clip slab %d: generate", it);
            continue;
        }
        const double push = pow(10, -3 - 3 * tu_urand(&rng)), angle = 40 + 100 * tu_urand(&rng);
        /* about the near plane's depth (project.c: f rmax / 2^21) */
        const double zn = W / (2 * tan(angle * M_PI / 360)) * 1.6 / 2097000.0;
        const double ez = -zn * pow(10, 0.2 + 1.5 * tu_urand(&rng));
        const double th = zn * pow(10, 2.5 * tu_urand(&rng));
        const double shx = tu_urand(&rng) - 0.5, shy = tu_urand(&rng) - 0.5;
        /* a front corner (rays start at caps) or a back one (rays leave by clipped triangles) */
        const int64_t behind = it % 2 ? (int64_t)go.dims[0] * go.dims[1] : 0;
        for (int64_t v = 0; v < g->n_vertices; v++) {
            float *p = g->xyz + 3 * v;
            p[0] = (float)(2 * p[0] - 1 + shx * p[2]), p[1] = (float)(2 * p[1] - 1 + shy * p[2]);
            p[2] = (float)(p[2] * th);
            if (v == behind) p[2] = (float)(2 * ez - push);   /* behind the eye */
        }
        cvr_grid_update_bounds(g);
        const double e[3] = { 0.6 * (tu_urand(&rng) - 0.5), 0.6 * (tu_urand(&rng) - 0.5), ez };
        const double tl = pow(10, -3 - 3 * tu_urand(&rng));
        const double d[3] = { tl * (tu_urand(&rng) - 0.5), tl * (tu_urand(&rng) - 0.5), 1 };
        cvr_render_opts_t o;
        cvr_render_opts_init(&o);
        o.width = W, o.height = H, o.tf = tf, o.field = 0, o.keep_float = 1, o.early_termination = 1;
        tu_cam(&o.camera, e[0], e[1], e[2], e[0] + d[0], e[1] + d[1], e[2] + d[2], 0, 1, 0, angle, 0, 1);
        clipped += tu_need_clip(pool1, g, &o) == 1;
        const struct { cvr_pool_t *p; int tile, scalar; } alt[] = { { pool2, 16, 1 }, { pool1, 8, 1 },
                                                                     { pool2, 8, 0 }, { pool1, 13, 0 } };
        cvr_image_t ref, im;
        cvr_err_t err;
        o.tile_size = 32, o.scalar = 0;
        if (cvr_render(pool1, g, &o, &ref, NULL, &err)) {
            TU_CHECK(0, "clip slab %d: render: %s", it, err.msg);
            cvr_grid_destroy(g);
            continue;
        }
        renders++;
        for (int k = 0; k < 4; k++) {
            o.tile_size = alt[k].tile, o.scalar = alt[k].scalar;
            if (cvr_render(alt[k].p, g, &o, &im, NULL, &err)) {
                TU_CHECK(0, "clip slab %d: render: %s", it, err.msg);
                continue;
            }
            renders++;
            const size_t n = (size_t)W * H * 4;
            if (memcmp(im.rgba8, ref.rgba8, n) || memcmp(im.rgbaf, ref.rgbaf, n * sizeof(float))) {
                differ++;
                fprintf(stderr, "  clip slab %d: the %s walk, tile %d, %d thread(s) differs from the 16-lane walk's\n",
                        it, alt[k].scalar ? "scalar" : "16-lane", alt[k].tile, alt[k].p == pool1 ? 1 : 2);
            }
            cvr_image_free(&im);
        }
        cvr_image_free(&ref);
        cvr_grid_destroy(g);
    }
    printf("  cells at the eye: %d slabs (%d clip), %d renders: 16-lane and scalar walks agree: %s\n", nviews,
           clipped, renders, differ ? "NO" : "yes");
    TU_CHECK(clipped == nviews, "clip slabs: %d of %d views clip at the near plane", clipped, nviews);
    TU_CHECK(renders == 5 * nviews && differ == 0, "clip slabs: %d of %d renders differ", differ, renders);
    free(tf);
}

/* The scene clips at the near plane (so its determinism check pits the
 * 16-lane walk's handling of clipped cells against the scalar walk). */
static void check_clips(const scene_t *sc)
{
    cvr_grid_t *g;
    cvr_generate(sc->gen, &sc->go, &g, NULL);
    cvr_tf_t *tf = malloc(sizeof *tf);
    tu_const_tf(tf, sc->a, sc->u);
    cvr_render_opts_t o;
    cvr_render_opts_init(&o);
    o.width = sc->W, o.height = sc->H, o.camera = sc->cam, o.tf = tf, o.field = 0;
    TU_CHECK(tu_need_clip(pool1, g, &o) == 1, "%s: the view does not clip at the near plane", sc->tag);
    free(tf);
    cvr_grid_destroy(g);
}

static scene_t mk(const char *tag, const char *gen, int ni, int nj, int nk, double amp, int hole,
                  cvr_camera_t cam, int W, int H, double a, double u, int box_exact)
{
    scene_t s = { tag, gen, { { 0 } }, cam, W, H, a, u, box_exact };
    cvr_gen_opts_init(&s.go);
    s.go.dims[0] = ni, s.go.dims[1] = nj, s.go.dims[2] = nk;
    s.go.amplitude = amp;
    s.go.hole = hole;
    return s;
}

/* zoom is vtkCamera::Zoom: view_angle / factor clamped to [1e-8, 179] as
 * vtkCamera::SetViewAngle does, parallel_scale / factor, factor <= 0 (and
 * NaN) ignored; a far zoom-out stays a camera that renders. */
static void check_zoom(void)
{
    cvr_camera_t c;
    cvr_camera_init(&c);
    cvr_camera_zoom(&c, 3);
    TU_CHECK(c.view_angle == 10.0, "zoom 3 of 30 degrees: %.17g", c.view_angle);
    cvr_camera_zoom(&c, 0.25);
    TU_CHECK(c.view_angle == 40.0, "zoom 0.25 of 10 degrees: %.17g", c.view_angle);
    cvr_camera_zoom(&c, 0.1);
    TU_CHECK(c.view_angle == 179.0, "zoom 0.1 of 40 degrees clamps to 179: %.17g", c.view_angle);
    cvr_camera_zoom(&c, 1e300);
    TU_CHECK(c.view_angle == 1e-8, "zoom 1e300 clamps to 1e-8 degrees: %.17g", c.view_angle);
    const double nan = NAN;
    double bad[3] = { 0, -2, nan };
    for (int k = 0; k < 3; k++) {
        cvr_camera_zoom(&c, bad[k]);
        TU_CHECK(c.view_angle == 1e-8, "zoom %g changed the view angle to %.17g", bad[k], c.view_angle);
    }
    c.parallel = 1, c.parallel_scale = 2, c.view_angle = 30;
    cvr_camera_zoom(&c, 0.001);
    TU_CHECK(c.parallel_scale == 2000.0 && c.view_angle == 30, "parallel zoom 0.001: scale %.17g angle %.17g",
             c.parallel_scale, c.view_angle);
    cvr_camera_zoom(&c, 1e6);
    TU_CHECK(c.parallel_scale == 2000.0 / 1e6, "parallel zoom 1e6: scale %.17g (no clamp)", c.parallel_scale);

    cvr_grid_t *g = unit_box(4);
    cvr_tf_t *tf = malloc(sizeof *tf);
    tu_const_tf(tf, 0.5, 1);
    cvr_render_opts_t o;
    cvr_render_opts_init(&o);
    o.width = o.height = 16, o.tf = tf;
    cvr_camera_init(&o.camera);
    cvr_camera_reset(&o.camera, g->bounds, 1.0);
    cvr_camera_zoom(&o.camera, 0.05);
    cvr_image_t im;
    cvr_err_t err;
    int rc = cvr_render(pool1, g, &o, &im, NULL, &err);
    TU_CHECK(rc == 0 && o.camera.view_angle == 179.0, "zoom 0.05 render: %d %s, angle %g", rc, rc ? err.msg : "",
             o.camera.view_angle);
    if (rc == 0) cvr_image_free(&im);
    free(tf);
    cvr_grid_destroy(g);
    printf("  zoom: vtkCamera::Zoom, view angle clamped to [1e-8, 179]\n");
}

int main(void)
{
    if (cvr_pool_create(1, &pool1, NULL) || cvr_pool_create(2, &pool2, NULL)) return 2;
    cvr_camera_t c;
    scene_t sc[32];
    int n = 0;
    printf("cell tables:\n");
    check_cell_tables();
    printf("chord-length oracle, constant opacity:\n");
    tu_cam(&c, 2.3, 1.6, 3.1, 0.5, 0.5, 0.5, 0, 1, 0, 30, 0, 1);
    sc[n++] = mk("box-persp", "box", 5, 4, 6, 0, 0, c, 64, 48, 0.3, 0.25, 1);
    tu_cam(&c, -1.5, 2.4, 2.0, 0.5, 0.5, 0.5, 0.2, 1, 0, 30, 1, 1.1);
    sc[n++] = mk("box-parallel", "box", 7, 7, 7, 0, 0, c, 50, 60, 0.5, 0.4, 1);
    /* rays exactly along grid lines and through vertices: pixel centres at
     * every vertex column of a 9^3 cube (1/16 spacing) */
    tu_cam(&c, 0.5, 0.5, 3, 0.5, 0.5, 0, 0, 1, 0, 30, 1, 17.0 / 32);
    sc[n++] = mk("gridlines-parallel", "box", 9, 9, 9, 0, 0, c, 17, 17, 0.4, 0.3, 1);
    tu_cam(&c, 0.5, 0.5, 3, 0.5, 0.5, 0, 0, 1, 0, 20, 0, 1);
    sc[n++] = mk("gridlines-persp", "box", 9, 9, 9, 0, 0, c, 33, 33, 0.4, 0.3, 1);
    tu_cam(&c, 2.0, 2.1, 2.6, 0.5, 0.5, 0.5, 0, 1, 0, 30, 0, 1);
    sc[n++] = mk("warped-persp", "warped_box", 10, 10, 10, 0.06, 0, c, 56, 56, 0.35, 0.3, 0);
    tu_cam(&c, 2.4, -1.1, 1.9, 0.5, 0.5, 0.5, 0, 0, 1, 30, 0, 1);
    sc[n++] = mk("concave-persp", "concave_box", 8, 8, 8, 0.35, 0, c, 56, 56, 0.3, 0.25, 0);
    tu_cam(&c, -1.0, 2.0, -1.7, 0.5, 0.5, 0.5, 0, 1, 0, 30, 1, 0.95);
    sc[n++] = mk("concave-parallel", "concave_box", 7, 9, 8, 0.4, 0, c, 48, 52, 0.3, 0.25, 0);
    tu_cam(&c, 0.2, 2.3, 1.6, 0, 0, 0.25, 0, 0, 1, 40, 0, 1);
    sc[n++] = mk("annulus-reentry", "annulus", 6, 24, 4, 0.75, 0, c, 64, 64, 0.4, 0.2, 0);
    tu_cam(&c, 3.0, 0.1, 0.3, 0, 0, 0.25, 0, 0, 1, 1, 1, 1.1);
    sc[n++] = mk("annulus-parallel-side", "annulus", 8, 32, 5, 0.75, 0, c, 64, 40, 0.4, 0.2, 0);
    tu_cam(&c, 1.9, 2.2, 2.4, 0.5, 0.5, 0.5, 0, 1, 0, 30, 0, 1);
    sc[n++] = mk("iblank-hole", "box", 9, 9, 9, 0, 1, c, 56, 56, 0.5, 0.2, 0);
    tu_cam(&c, -1.2, 1.9, 2.1, 0.5, 0.5, 0.5, 0, 1, 0, 30, 0, 1);
    sc[n++] = mk("iblank-concave", "concave_box", 10, 10, 10, 0.3, 1, c, 56, 56, 0.5, 0.2, 0);
    tu_cam(&c, 0.46, 0.52, 0.47, 1.3, 0.9, 0.7, 0, 1, 0, 100, 0, 1);
    sc[n++] = mk("eye-inside-warped", "warped_box", 9, 9, 9, 0.06, 0, c, 48, 48, 0.3, 0.3, 0);
    tu_cam(&c, 0.55, 0.41, 0.5, -0.2, 0.1, 0.9, 0.3, 1, 0, 90, 0, 1);
    sc[n++] = mk("eye-inside-concave", "concave_box", 8, 8, 8, 0.3, 0, c, 40, 40, 0.3, 0.3, 0);
    tu_cam(&c, 0.5, 0.5, 0.5, 0.5, 0.5, -1, 0, 1, 0, 60, 0, 1);
    sc[n++] = mk("eye-inside-box", "box", 6, 6, 6, 0, 0, c, 32, 32, 0.3, 0.3, 1);
    tu_cam(&c, 0.45, 0.5, 0.5, 0.45, 0.5, -1, 0, 1, 0, 30, 1, 0.7);
    sc[n++] = mk("eye-inside-parallel", "concave_box", 8, 8, 8, 0.3, 0, c, 40, 40, 0.3, 0.3, 0);
    /* A ray grazing the fold of a non-planar face: the float depths of its
     * two crossings came out in the wrong order and the ray bounced between
     * the two cells until it was lost (found through the web page). */
    {
        cvr_gen_opts_t go;
        cvr_gen_opts_init(&go);
        go.dims[0] = 24, go.dims[1] = 20, go.dims[2] = 16;
        cvr_grid_t *wg;
        cvr_generate("warped_box", &go, &wg, NULL);
        cvr_camera_init(&c);
        cvr_camera_reset(&c, wg->bounds, 350.0 / 320);
        cvr_camera_azimuth(&c, -34);
        cvr_camera_elevation(&c, 12);
        cvr_camera_zoom(&c, 3);
        cvr_grid_destroy(wg);
        sc[n++] = mk("warped-fold-graze", "warped_box", 24, 20, 16, 0.06, 0, c, 350, 320, 0.3, 0.3, 0);
    }
    /* the eye just outside the grid, beside it, which reaches behind the
     * eye: rays enter through clipped triangles of its side (near-plane
     * clipping without caps in view) */
    tu_cam(&c, 1.08, 0.55, 0.62, 0.35, 0.45, -0.6, 0, 1, 0, 80, 0, 1);
    sc[n++] = mk("eye-near-warped", "warped_box", 12, 11, 13, 0.06, 0, c, 64, 56, 0.3, 0.3, 0);
    for (int i = 0; i < n; i++) check_chords(&sc[i]);
    /* sub-steps no longer than sample_distance: the same answers */
    printf("chord-length oracle with sample_distance 0.03:\n");
    sample_dist = 0.03;
    check_chords(&sc[5]);
    check_chords(&sc[7]);
    check_chords(&sc[11]);
    sample_dist = 0;

    printf("exact segment integral (box, field x, random transfer functions):\n");
    check_unseen_tfs();
    check_exact_integral();
    check_opaque_walks();
    printf("eye inside the grid:\n");
    check_eye_start();
    printf("camera:\n");
    check_zoom();
    printf("linear field at the faces:\n");
    check_linear_field(0);
    check_linear_field(1);

    printf("transfer function reaching opacity 1:\n");
    check_ramp_to_one();
    check_opaque_end();

    printf("determinism:\n");
    check_determinism(&sc[5]);
    check_determinism(&sc[7]);
    check_determinism(&sc[11]);
    /* near-plane clipping: the 16-lane walk against the scalar walk */
    for (int i = 0; i < n; i++)
        if (!strncmp(sc[i].tag, "eye-", 4)) {
            check_clips(&sc[i]);
            if (i != 11) check_determinism(&sc[i]);   /* (sc[11] above) */
        }
    check_clip_slabs();

    cvr_pool_destroy(pool1);
    cvr_pool_destroy(pool2);
    return tu_summary("test_render");
}
