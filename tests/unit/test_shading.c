/* test_shading.c - gradient shading and opaque boundary surfaces:
 *   - a field linear in physical space on a strongly warped grid has its
 *     constant gradient at every vertex (computational-space differences
 *     through the inverse Jacobian), to float tolerance;
 *   - a sphere-like field (distance from the centre, opaque inside radius
 *     0.5) under the headlight: each pixel follows ambient + diffuse cos +
 *     specular cos^p of the sphere's normal, falling off to the rim;
 *   - surfaces on a hand-made box: the lit colour where rays reach the face
 *     (from inside, behind a volume of known opacity, and from outside),
 *     only within the given index range; bad surfaces and shading values
 *     are refused.
 */
#include "gradient.h"
#include "testutil.h"

static cvr_pool_t *pool;

static cvr_grid_t *box(int n, double lo, double hi)
{
    cvr_gen_opts_t go;
    cvr_gen_opts_init(&go);
    go.dims[0] = go.dims[1] = go.dims[2] = n;
    cvr_grid_t *g;
    cvr_generate("box", &go, &g, NULL);
    for (int64_t v = 0; v < 3 * g->n_vertices; v++) g->xyz[v] = (float)(lo + (hi - lo) * g->xyz[v]);
    cvr_grid_update_bounds(g);
    return g;
}

static void check_linear_gradient(void)
{
    cvr_gen_opts_t go;
    cvr_gen_opts_init(&go);
    go.dims[0] = 17, go.dims[1] = 13, go.dims[2] = 11;
    go.amplitude = 0.12;   /* strongly warped */
    cvr_grid_t *g;
    cvr_generate("warped_box", &go, &g, NULL);
    const double a[3] = { 0.3, -1.2, 2.5 };
    float *f = g->fields[1].values;
    for (int64_t v = 0; v < g->n_vertices; v++)
        f[v] = (float)(a[0] * g->xyz[3 * v] + a[1] * g->xyz[3 * v + 1] + a[2] * g->xyz[3 * v + 2]);
    float *gr = malloc((size_t)g->n_vertices * 3 * sizeof *gr);
    cvr_gradient_range(g, f, 0, g->n_vertices, gr);
    double worst = 0, warp = 0;
    for (int64_t v = 0; v < g->n_vertices; v++)
        for (int c = 0; c < 3; c++) worst = fmax(worst, fabs(gr[3 * v + c] - a[c]));
    /* how far from Cartesian: a vertex's offset from its straight position */
    for (int64_t v = 0; v < g->n_vertices; v++) {
        const int i = (int)(v % 17);
        warp = fmax(warp, fabs(g->xyz[3 * v] - i / 16.0));
    }
    printf("  linear field on a warped grid (max offset %.3f of the unit box): gradient max error %.2e\n", warp,
           worst);
    TU_CHECK(warp > 0.05, "the grid is not warped (%.3g)", warp);
    TU_CHECK(worst < 2e-3, "gradient of a linear field off by %.3g", worst);
    /* ... and wrong if taken as if the grid were Cartesian: (s[i+1]-s[i-1]) / (2h) along x */
    const int64_t v = 8 + 17 * (6 + 13 * 5);
    const double naive = (f[v + 1] - f[v - 1]) * 8.0;
    TU_CHECK(fabs(naive - a[0]) > 10 * worst, "the test cannot tell (naive %.4g)", naive);
    free(gr);
    cvr_grid_destroy(g);
}

static int render(const cvr_grid_t *g, const cvr_render_opts_t *o0, cvr_image_t *im)
{
    cvr_err_t err;
    int rc = cvr_render(pool, g, o0, im, NULL, &err);
    if (rc) fprintf(stderr, "render: %s\n", err.msg);
    return rc;
}

/* White, opaque where s < 0.5 (the step right-continuous: transparent from 0.5 on). */
static void sphere_tf(cvr_tf_t *tf)
{
    cvr_tf_init(tf);
    const double rgb[4] = { 0, 1, 1, 1 }, op[8] = { 0, 1, 0.5, 1, 0.5, 0, 2, 0 };
    cvr_tf_set_rgb(tf, rgb, 1, "rgb", NULL);
    cvr_tf_set_opacity(tf, op, 4, "op", NULL);
    const float r[2] = { 0, 2 };
    cvr_tf_compile(tf, r, NULL);
}

static void check_sphere(void)
{
    cvr_grid_t *g = box(33, -1, 1);
    float *f = g->fields[1].values;
    for (int64_t v = 0; v < g->n_vertices; v++)
        f[v] = sqrtf(g->xyz[3 * v] * g->xyz[3 * v] + g->xyz[3 * v + 1] * g->xyz[3 * v + 1] +
                     g->xyz[3 * v + 2] * g->xyz[3 * v + 2]);
    cvr_tf_t *tf = malloc(sizeof *tf);
    sphere_tf(tf);
    cvr_render_opts_t o;
    cvr_render_opts_init(&o);
    const int W = 64;
    o.width = o.height = W, o.tf = tf, o.field = 1, o.keep_float = 1, o.early_termination = 1;
    tu_cam(&o.camera, 0, 0, 3, 0, 0, 0, 0, 1, 0, 30, 1, 1.0);
    o.shading = (cvr_shading_t){ 1, 0.1, 0.7, 0.2, 10 };
    cvr_image_t im;
    if (render(g, &o, &im)) {
        TU_CHECK(0, "sphere: render failed");
        return;
    }
    double sum = 0, worst = 0, ring[5] = { 0 };
    int n = 0, nring[5] = { 0 };
    for (int y = 0; y < W; y++)
        for (int x = 0; x < W; x++) {
            double o3[3], d[3];
            tu_ray(&o.camera, W, W, x, y, o3, d);
            const double rho = hypot(o3[0], o3[1]) / 0.5;
            if (rho > 0.9) continue;   /* the rim: normals from coarse cells, and the silhouette */
            const double c = sqrt(1 - rho * rho), want = 0.1 + 0.7 * c + 0.2 * pow(c, 10);
            const double got = im.rgbaf[4 * (y * W + x)];
            const double e = fabs(got - want);
            sum += e, n++;
            worst = fmax(worst, e);
            const int r = (int)(rho * 5 / 0.9);
            ring[r < 5 ? r : 4] += got, nring[r < 5 ? r : 4]++;
        }
    printf("  sphere under the headlight: %d pixels, mean |error| %.4f, max %.4f; brightness centre -> rim:", n,
           sum / n, worst);
    int falls = 1;
    for (int r = 0; r < 5; r++) {
        ring[r] /= nring[r] ? nring[r] : 1;
        printf(" %.3f", ring[r]);
        if (r && ring[r] >= ring[r - 1]) falls = 0;
    }
    printf("\n");
    TU_CHECK(n > 500, "sphere: only %d pixels", n);
    TU_CHECK(sum / n < 0.02 && worst < 0.1, "sphere shading off: mean %.4f max %.4f", sum / n, worst);
    TU_CHECK(falls, "sphere: brightness does not fall off towards the rim");
    /* unshaded, the same sphere is flat white */
    cvr_image_free(&im);
    o.shading.on = 0;
    if (render(g, &o, &im) == 0) {
        const float c = im.rgbaf[4 * (W / 2 * W + W / 2)], e = im.rgbaf[4 * (W / 2 * W + W / 2 + 12)];
        TU_CHECK(fabsf(c - 1) < 1e-4 && fabsf(e - 1) < 1e-4, "unshaded sphere not white: %g %g", c, e);
        cvr_image_free(&im);
    }
    free(tf);
    cvr_grid_destroy(g);
}

static void check_surfaces(void)
{
    cvr_grid_t *g = box(5, 0, 1);
    cvr_tf_t *tf = malloc(sizeof *tf);
    const double a = 0.3, u = 2.0;
    tu_const_tf(tf, a, u);   /* white, opacity 0.3 per 2 units */
    cvr_render_opts_t o;
    cvr_render_opts_init(&o);
    const int W = 40;
    o.width = o.height = W, o.tf = tf, o.field = 1, o.keep_float = 1, o.early_termination = 1;
    o.nsurfaces = 1;
    o.surfaces[0] = (cvr_surface_t){ 4, { 0.2f, 0.6f, 1.0f }, { 0, 0 }, { 1, 3 }, -1 };   /* kmin, cells i 0..1 */
    o.surfaces[0].lo[0] = 0, o.surfaces[0].hi[0] = 1;
    o.surfaces[0].lo[1] = 0, o.surfaces[0].hi[1] = 3;
    /* the face square to the headlight: c (ambient + diffuse) + specular */
    const double T = pow(1 - a, 1.0 / u), lit[3] = { 0.2 * 0.8 + 0.2, 0.6 * 0.8 + 0.2, 1.0 };
    const double want_in[3] = { (1 - T) + T * lit[0], (1 - T) + T * lit[1], (1 - T) + T * lit[2] };
    int bad = 0, seen = 0, outside = 0;
    for (int side = 0; side < 2; side++) {   /* 0: from above, through the volume; 1: from below */
        tu_cam(&o.camera, 0.5, 0.5, side ? -3 : 4, 0.5, 0.5, 0.5, 0, 1, 0, 30, 1, 0.6);
        cvr_image_t im;
        if (render(g, &o, &im)) {
            TU_CHECK(0, "surfaces: render failed");
            continue;
        }
        for (int y = 0; y < W; y++)
            for (int x = 0; x < W; x++) {
                double p[3], d[3];
                tu_ray(&o.camera, W, W, x, y, p, d);
                if (p[0] < 0.01 || p[0] > 0.99 || p[1] < 0.01 || p[1] > 0.99 || fabs(p[0] - 0.5) < 0.01) continue;
                const float *px = &im.rgbaf[4 * (y * W + x)];
                if (p[0] < 0.5) {   /* on the surface */
                    seen++;
                    for (int c = 0; c < 3; c++) {
                        const double want = side ? lit[c] : want_in[c];
                        if (fabs(px[c] - want) > 1e-4 && bad++ < 3)
                            fprintf(stderr, "  surface side %d pixel %d,%d ch %d: %.5f want %.5f\n", side, x, y, c,
                                    px[c], want);
                    }
                    if (fabs(px[3] - 1) > 1e-6) bad++;
                } else {   /* beside it: the volume only (white), alpha of the whole chord */
                    outside++;
                    if (fabs(px[3] - (1 - T)) > 1e-4 || fabs(px[0] - (1 - T)) > 1e-4) bad++;
                }
            }
        cvr_image_free(&im);
    }
    printf("  surfaces: %d pixels on the kmin surface (from inside and outside), %d beside it, %d wrong\n", seen,
           outside, bad);
    TU_CHECK(seen > 300 && outside > 300, "surfaces: %d on, %d beside", seen, outside);
    TU_CHECK(bad == 0, "surfaces: %d pixels wrong", bad);
    /* refused: a face out of range, a colour outside [0,1], negative shading */
    cvr_image_t im;
    cvr_err_t err;
    o.surfaces[0].face = 6;
    TU_CHECK(cvr_render(pool, g, &o, &im, NULL, &err) == CVR_EINVAL && !strcmp(err.field, "surfaces"),
             "face 6 accepted");
    o.surfaces[0].face = 4, o.surfaces[0].color[1] = 1.5f;
    TU_CHECK(cvr_render(pool, g, &o, &im, NULL, &err) == CVR_EINVAL, "colour 1.5 accepted");
    o.surfaces[0].color[1] = 0.6f, o.shading.diffuse = -1;
    TU_CHECK(cvr_render(pool, g, &o, &im, NULL, &err) == CVR_EINVAL && !strcmp(err.field, "shading.diffuse"),
             "diffuse -1 accepted");
    free(tf);
    cvr_grid_destroy(g);
}

int main(void)
{
    if (cvr_pool_create(2, &pool, NULL)) return 2;
    printf("gradients and shading:\n");
    check_linear_gradient();
    check_sphere();
    printf("opaque surfaces:\n");
    check_surfaces();
    cvr_pool_destroy(pool);
    return tu_summary("test_shading");
}
