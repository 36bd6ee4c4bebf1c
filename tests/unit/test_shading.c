/* test_shading.c - gradient shading and opaque boundary surfaces:
 *   - a field linear in physical space on a strongly warped grid has its
 *     constant gradient at every vertex (computational-space differences
 *     through the inverse Jacobian), to float tolerance;
 *   - cvr_gradient_range (eight vertices at a time with AVX-512) gives the
 *     bits of the one-vertex definition (cvr_gradient_range_ref) on warped,
 *     concave, annulus and degenerate grids, in ranges that start and end
 *     anywhere in a row;
 *   - a sphere-like field (distance from the centre, opaque inside radius
 *     0.5) under the headlight: each pixel follows ambient + diffuse cos +
 *     specular cos^p of the sphere's normal, falling off to the rim;
 *   - surfaces on a hand-made box: the lit colour where rays reach the face
 *     (from inside, behind a volume of known opacity, and from outside),
 *     only within the given index range; bad surfaces and shading values
 *     are refused;
 *   - the 16-lane powf (powf16.h) gives libm's powf bits: one float in 13
 *     of [0, 1] to the default specular power 10, a sample to other powers,
 *     and the hard cases (where one fused operation taken apart changes
 *     the result: found by sweeping every float);
 *   - shaded and surfaced renders of the built-in grids give the same bytes
 *     through the 16-lane walk and the scalar walk, over thread counts and
 *     tile sizes (perspective and parallel, early termination on and off,
 *     high and zero specular powers, walls entered from outside and left
 *     from inside).
 */
#include "gradient.h"
#include "powf16.h"
#include "testutil.h"

static cvr_pool_t *pool, *pool1;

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
        for (int c = 0; c < 3; c++) worst = tu_worse(worst, fabs(gr[3 * v + c] - a[c]));
    /* how far from Cartesian: a vertex's offset from its straight position */
    for (int64_t v = 0; v < g->n_vertices; v++) {
        const int i = (int)(v % 17);
        warp = tu_worse(warp, fabs(g->xyz[3 * v] - i / 16.0));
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

/* The gradient pass against its one-vertex definition, bit for bit. */
static void check_gradient_lanes(void)
{
    static const struct {
        const char *gen;
        int         dims[3];
    } G[] = { { "warped_box", { 37, 23, 19 } }, { "warped_box", { 3, 4, 5 } }, { "warped_box", { 2, 6, 6 } },
              { "concave_box", { 21, 9, 12 } }, { "annulus", { 30, 11, 9 } },   { "blunt_fin", { 0, 0, 0 } } };
    int worst = 0, grids = 0;
    for (size_t q = 0; q < sizeof G / sizeof G[0]; q++) {
        cvr_gen_opts_t go;
        cvr_gen_opts_init(&go);
        for (int a = 0; a < 3; a++)
            if (G[q].dims[a]) go.dims[a] = G[q].dims[a];
        cvr_grid_t *g;
        if (cvr_generate(G[q].gen, &go, &g, NULL)) {
            TU_CHECK(0, "generate %s", G[q].gen);
            continue;
        }
        /* a vertex collapsed onto its neighbours: a singular Jacobian (0) */
        memcpy(g->xyz + 3 * (g->dims[0] + 1), g->xyz + 3 * (g->dims[0] + 2), 3 * sizeof(float));
        memcpy(g->xyz, g->xyz + 3, 3 * sizeof(float));
        const int64_t n = g->n_vertices;
        float *a = malloc((size_t)n * 3 * sizeof *a), *b = malloc((size_t)n * 3 * sizeof *b);
        for (int f = 0; f < g->nfields; f++) {
            cvr_gradient_range_ref(g, g->fields[f].values, 0, n, a);
            memset(b, 0x7f, (size_t)n * 3 * sizeof *b);
            /* in chunks of 1, 7, 29, ... vertices, as the render's jobs split them */
            for (int64_t v = 0, c = 1; v < n; v += c, c = c * 4 + 3)
                cvr_gradient_range(g, g->fields[f].values, v, v + c <= n ? c : n - v, b);
            int64_t off = 0;
            for (int64_t i = 0; i < 3 * n; i++) off += memcmp(&a[i], &b[i], sizeof a[i]) != 0;
            if (off) printf("  %s %dx%dx%d field %d: %lld of %lld gradient components differ\n", G[q].gen, g->dims[0],
                            g->dims[1], g->dims[2], f, (long long)off, (long long)(3 * n));
            worst = off > worst ? (int)off : worst;
        }
        grids++;
        free(a), free(b);
        cvr_grid_destroy(g);
    }
    printf("  gradient pass, eight vertices at a time against one at a time: %d grids, %d components differ\n", grids,
           worst);
    TU_CHECK(worst == 0, "the gradient pass differs from its definition (%d components)", worst);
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
            worst = tu_worse(worst, e);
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

#if defined(__AVX512F__) && defined(__AVX512DQ__)
/* cvr_powf16 against powf: x from bit pattern lo to hi in steps of
 * `stride`, 16 at a time; the lanes it leaves to powf are counted apart. */
static void powf16_sweep(float y, uint32_t lo, uint32_t hi, uint32_t stride, uint64_t *n, uint64_t *bad,
                         uint64_t *rest)
{
    for (uint64_t b = lo; b <= hi; b += 16 * (uint64_t)stride) {
        float x[16], v[16];
        for (int l = 0; l < 16; l++) {
            const uint64_t u64 = b + (uint64_t)l * stride;
            const uint32_t u = u64 <= hi ? (uint32_t)u64 : hi;
            memcpy(&x[l], &u, sizeof u);
        }
        __mmask16 r;
        _mm512_storeu_ps(v, cvr_powf16(_mm512_loadu_ps(x), y, 0xffff, &r));
        for (int l = 0; l < 16; l++) {
            ++*n;
            if (r >> l & 1) {
                ++*rest;
                continue;
            }
            const float p = powf(x[l], y);
            if (memcmp(&p, &v[l], sizeof p) && ++*bad <= 3)
                fprintf(stderr, "  powf16(%a, %a) = %a, powf %a\n", x[l], y, v[l], p);
        }
    }
}
#endif

static void check_powf16(void)
{
#if defined(__AVX512F__) && defined(__AVX512DQ__)
    uint64_t n = 0, bad = 0, rest = 0;
    /* x^10 with log2's z invc - 1 as a product and a difference */
    static const uint32_t hard10[] = { 0x3f20f857u };
    for (size_t q = 0; q < sizeof hard10 / sizeof hard10[0]; q++)
        powf16_sweep(10.0f, hard10[q], hard10[q], 1, &n, &bad, &rest);
    powf16_sweep(10.0f, 0, 0x3f800000u, 13, &n, &bad, &rest);
    static const float ys[] = { 0.5f, 1.0f, 2.5f, 37.3f, 100.0f, 128.0f, 0.01f };
    for (size_t q = 0; q < sizeof ys / sizeof ys[0]; q++) powf16_sweep(ys[q], 0, 0x3f800000u, 997, &n, &bad, &rest);
    printf("  powf16: %llu x in [0, 1] against powf: %llu differ, %llu left to powf\n", (unsigned long long)n,
           (unsigned long long)bad, (unsigned long long)rest);
    TU_CHECK(bad == 0 && rest == 0, "powf16: %llu differ, %llu left to powf", (unsigned long long)bad,
             (unsigned long long)rest);
    /* beyond [0, 1] (shading never goes there): the same bits or left to powf */
    uint64_t n2 = 0, bad2 = 0, rest2 = 0;
    powf16_sweep(3.7f, 0x3f800000u, 0xffffffffu, 4093, &n2, &bad2, &rest2);
    powf16_sweep(0.0f, 0, 0x3f800000u, 65537, &n2, &bad2, &rest2);
    TU_CHECK(bad2 == 0, "powf16 beyond [0, 1]: %llu differ", (unsigned long long)bad2);
#else
    printf("  powf16: not built (no AVX-512)\n");
#endif
}

/* The render of o on g by other paths - one and two threads, tile sizes,
 * the scalar walk (o.scalar) and the 16-lane walk - against the 16-lane
 * walk's on two threads: the number that differ in any byte. */
static int paths_differ(const char *tag, const cvr_grid_t *g, const cvr_render_opts_t *o0)
{
    cvr_render_opts_t o = *o0;
    o.keep_float = 1, o.tile_size = 32, o.scalar = 0;
    cvr_image_t ref;
    if (cvr_render(pool, g, &o, &ref, NULL, NULL)) {
        TU_CHECK(0, "%s: render failed", tag);
        return 1;
    }
    int covered = 0;   /* (the scene must show something) */
    for (int p = 0; p < o.width * o.height; p++) covered += ref.rgbaf[4 * p + 3] > 0.02f;
    TU_CHECK(covered > o.width * o.height / 20, "%s: only %d pixels covered", tag, covered);
    const struct { cvr_pool_t *p; int tile, scalar; } alt[] = {
        { pool, 32, 1 }, { pool1, 8, 1 }, { pool1, 19, 0 }, { pool, 64, 1 }, { pool, 256, 0 },
    };
    int differ = 0;
    for (size_t k = 0; k < sizeof alt / sizeof alt[0]; k++) {
        cvr_image_t im;
        o.tile_size = alt[k].tile, o.scalar = alt[k].scalar;
        if (cvr_render(alt[k].p, g, &o, &im, NULL, NULL)) {
            TU_CHECK(0, "%s: render failed", tag);
            differ++;
            continue;
        }
        const size_t n = (size_t)o.width * o.height * 4;
        if (memcmp(im.rgba8, ref.rgba8, n) || memcmp(im.rgbaf, ref.rgbaf, n * sizeof(float))) {
            size_t p = 0;
            while (p < n && !memcmp(&im.rgbaf[p & ~(size_t)3], &ref.rgbaf[p & ~(size_t)3], 4 * sizeof(float))) p += 4;
            p /= 4;
            fprintf(stderr, "  %s: %s walk, %d thread(s), tile %d differs from the 16-lane walk's (2 threads, "
                            "tile 32) first at pixel %d,%d: r %a vs %a\n", tag, alt[k].scalar ? "scalar" : "16-lane",
                    alt[k].p == pool1 ? 1 : 2, alt[k].tile, (int)(p % (size_t)o.width), (int)(p / (size_t)o.width),
                    p < n / 4 ? im.rgbaf[4 * p] : 0.0f, p < n / 4 ? ref.rgbaf[4 * p] : 0.0f);
            differ++;
        }
        cvr_image_free(&im);
    }
    cvr_image_free(&ref);
    return differ;
}

static void check_walks_agree(void)
{
    static const char *const gens[] = { "warped_box", "concave_box", "annulus", "blunt_fin", "delta_wing" };
    int renders = 0, differ = 0;
    for (size_t q = 0; q < sizeof gens / sizeof gens[0]; q++) {
        cvr_grid_t *g;
        if (cvr_generate(gens[q], NULL, &g, NULL)) {
            TU_CHECK(0, "generator %s", gens[q]);
            continue;
        }
        const int field = 0;
        cvr_tf_t *tf = malloc(sizeof *tf);
        cvr_tf_paper(tf, g->fields[field].range);   /* 27 pieces, coloured */
        for (int v = 0; v < 4; v++) {
            cvr_render_opts_t o;
            cvr_render_opts_init(&o);
            o.width = 72, o.height = 60, o.tf = tf, o.field = field;
            cvr_camera_init(&o.camera);
            o.camera.parallel = v == 2;
            cvr_camera_reset(&o.camera, g->bounds, (double)o.width / o.height);
            cvr_camera_azimuth(&o.camera, 35.0 + 100.0 * v);
            cvr_camera_elevation(&o.camera, v == 3 ? -60.0 : 20.0);
            o.early_termination = v == 1 ? 0.9 : 1.0;
            char tag[96];
            /* shading alone */
            o.shading = (cvr_shading_t){ 1, 0.1, 0.7, 0.2, 10 };
            if (v == 1) o.shading = (cvr_shading_t){ 1, 0.3, 0.5, 0.6, 128 };   /* many underflowing powers */
            if (v == 3) o.shading.specular_power = 0;
            snprintf(tag, sizeof tag, "%s view %d shading", gens[q], v);
            differ += paths_differ(tag, g, &o), renders++;
            /* walls: left from inside and entered from outside; then shaded too */
            o.shading.on = 0;
            o.nsurfaces = 3;
            o.surfaces[0] = (cvr_surface_t){ 4, { 0.8f, 0.5f, 0.2f }, { 0, 0 }, { INT32_MAX, INT32_MAX }, -1 };
            o.surfaces[1] = (cvr_surface_t){ 1, { 0.2f, 0.9f, 0.4f }, { 0, 0 }, { INT32_MAX, INT32_MAX }, -1 };
            o.surfaces[2] = (cvr_surface_t){ 2, { 0.6f, 0.6f, 0.9f }, { 1, 2 }, { 6, INT32_MAX }, -1 };
            snprintf(tag, sizeof tag, "%s view %d surfaces", gens[q], v);
            differ += paths_differ(tag, g, &o), renders++;
            o.shading.on = 1;
            snprintf(tag, sizeof tag, "%s view %d shading and surfaces", gens[q], v);
            differ += paths_differ(tag, g, &o), renders++;
        }
        free(tf);
        cvr_grid_destroy(g);
    }
    printf("  %d shaded / surfaced renders of 5 built-in grids: the scalar and 16-lane walks over threads and "
           "tiles %s\n", renders, differ ? "DIFFER" : "agree byte for byte");
    TU_CHECK(differ == 0, "walks: %d renders differ", differ);
}

int main(void)
{
    if (cvr_pool_create(2, &pool, NULL) || cvr_pool_create(1, &pool1, NULL)) return 2;
    printf("gradients and shading:\n");
    check_linear_gradient();
    check_gradient_lanes();
    check_sphere();
    printf("opaque surfaces:\n");
    check_surfaces();
    printf("the scalar and 16-lane walks:\n");
    check_powf16();
    check_walks_agree();
    cvr_pool_destroy(pool);
    cvr_pool_destroy(pool1);
    return tu_summary("test_shading");
}
