/* test_realdata.c - the renderer on NASA's Blunt Fin, LOX Post (IBLANK,
 * an O-grid seam) and Combustor, and the Delta Wing stand-in (a seam, a
 * collapsed apex region), read from $CVR_DATA_DIR (skipped where the
 * directory does not exist, a failure with CVR_REQUIRE_DATA set):
 *   - chord oracle: constant opacity, every pixel's alpha against
 *     brute-force intersection with all exterior triangles (degenerate
 *     cells, zero-length edges and seams included), several views;
 *   - LOX Post is closed all round its post: every ray through the annulus
 *     between the post and the outer wall gets at least the opacity of its
 *     chord through that annulus (the seam points carry IBLANK -1, live);
 *   - no lost rays over an orbit, with the paper's transfer function;
 *   - bitwise identical images over thread counts, tile sizes, and the
 *     SIMD and scalar cell tests; shaded and with walls too (the 16-lane
 *     walk against the scalar walk); with the eye inside and beside the
 *     grid (near-plane clipping) too;
 *   - LOX Post's seam faces (jmin, jmax) are shared, so no wall; split into
 *     blocks, with the post as a wall, it renders as the one block does;
 *   - early termination on a thick default transfer function: the 16-lane
 *     and the scalar walk stop every ray in the same cell (the same cells
 *     visited, the same bytes; their optical depths across pieces agree).
 */
#include "blocks.h"
#include "plot3d.h"
#include "testutil.h"

static cvr_pool_t *pool1, *pool2;

static cvr_grid_t *load(const char *dir, const char *xyz, const char *q)
{
    char a[4096], b[4096];
    snprintf(a, sizeof a, "%s/%s", dir, xyz);
    snprintf(b, sizeof b, "%s/%s", dir, q);
    cvr_grid_t *g = NULL;
    cvr_err_t err;
    if (cvr_plot3d_load(a, b, NULL, &g, &err)) {
        TU_CHECK(0, "load %s: %s", xyz, err.msg);
        return NULL;
    }
    return g;
}

static void default_cam(const cvr_grid_t *g, double az, double el, double zoom, int W, int H, cvr_camera_t *c)
{
    cvr_camera_init(c);
    cvr_camera_reset(c, g->bounds, (double)W / H);
    cvr_camera_azimuth(c, az);
    cvr_camera_elevation(c, el);
    cvr_camera_zoom(c, zoom);
}

static int render(const cvr_grid_t *g, cvr_pool_t *pool, const cvr_camera_t *cam, const cvr_tf_t *tf, int field,
                  int W, int H, int tile, int scalar, cvr_image_t *im, cvr_render_stats_t *st)
{
    cvr_render_opts_t o;
    cvr_render_opts_init(&o);
    o.width = W, o.height = H, o.camera = *cam, o.tf = tf, o.field = field, o.tile_size = tile;
    o.early_termination = 1.0, o.keep_float = 1, o.scalar = scalar;
    cvr_err_t err;
    int rc = cvr_render(pool, g, &o, im, st, &err);
    if (rc) fprintf(stderr, "render: %s\n", err.msg);
    return rc;
}

static void chord_oracle(const char *name, const cvr_grid_t *g, double az, double el, double zoom)
{
    const int W = 56, H = 56;
    const double a = 0.2, u = 2.0;
    cvr_camera_t cam;
    default_cam(g, az, el, zoom, W, H, &cam);
    cvr_tf_t *tf = malloc(sizeof *tf);
    tu_const_tf(tf, a, u);
    cvr_image_t im;
    cvr_render_stats_t st;
    if (render(g, pool2, &cam, tf, 0, W, H, 16, 0, &im, &st)) {
        TU_CHECK(0, "%s: render failed", name);
        free(tf);
        return;
    }
    int ntri;
    tu_tri_t *tris = tu_exterior(g, &ntri);
    int bad = 0, skipped = 0, hit = 0;
    double worst = 0;
    for (int y = 0; y < H; y++)
        for (int x = 0; x < W; x++) {
            double o[3], d[3];
            tu_ray(&cam, W, H, x, y, o, d);
            double L = tu_chord(tris, ntri, o, d, 1e-7);
            if (L < 0) {
                skipped++;
                continue;
            }
            hit += L > 0;
            double want = 1 - pow(1 - a, L / u), got = im.rgbaf[4 * (y * W + x) + 3];
            double e = fabs(got - want);
            if (e > worst) worst = e;
            if (e > 1.0 / 255 && bad++ < 3)
                fprintf(stderr, "  %s az %g el %g zoom %g pixel %d,%d: alpha %.6f, chord %.6f gives %.6f\n", name,
                        az, el, zoom, x, y, got, L, want);
        }
    printf("  oracle %-10s az %5.1f el %5.1f zoom %.1f: %4d hit, %3d undecidable, max error %.2e, lost %llu, "
           "re-entries %llu\n", name, az, el, zoom, hit, skipped, worst, (unsigned long long)st.lost_rays,
           (unsigned long long)st.reentries);
    TU_CHECK(bad == 0, "%s: %d pixels off by more than 1/255", name, bad);
    TU_CHECK(hit > 100, "%s: only %d pixels hit", name, hit);
    TU_CHECK(skipped * 50 <= hit, "%s: oracle undecidable on %d pixels", name, skipped);
    TU_CHECK(st.lost_rays == 0, "%s: %llu lost rays", name, (unsigned long long)st.lost_rays);
    free(tris);
    cvr_image_free(&im);
    free(tf);
}

/* Length of the part of the line o + t d (t >= 0, |d| = 1) inside the
 * annulus rin <= hypot(x, y) <= rout, z0 <= z <= z1; *wedge: the part inside
 * also lies at an angle atan2(y, x) within [w0, w1] degrees. */
static double annulus_chord(const double o[3], const double d[3], double rin, double rout, double z0, double z1,
                            double w0, double w1, double *wedge)
{
    double ta = 0, tb = INFINITY;   /* slab */
    if (fabs(d[2]) < 1e-15) {
        if (o[2] < z0 || o[2] > z1) return *wedge = 0, 0;
    } else {
        double u0 = (z0 - o[2]) / d[2], u1 = (z1 - o[2]) / d[2];
        ta = fmax(ta, fmin(u0, u1)), tb = fmin(tb, fmax(u0, u1));
    }
    if (!(tb > ta)) return *wedge = 0, 0;
    /* sample finely: the annulus and wedge tests are cheap, the figure need
     * only be a lower bound good to a few percent */
    const int n = 4000;
    double L = 0, W = 0, dt = (tb - ta) / n;
    if (!isfinite(dt)) return *wedge = 0, 0;
    for (int m = 0; m < n; m++) {
        double t = ta + (m + 0.5) * dt, x = o[0] + t * d[0], y = o[1] + t * d[1], r = hypot(x, y);
        if (r < rin || r > rout) continue;
        L += dt;
        double ang = atan2(y, x) * 180 / M_PI;
        if (ang >= w0 && ang <= w1) W += dt;
    }
    *wedge = W;
    return L;
}

/* LOX Post: an O-grid around a post of radius 0.5 inside a wall of radius
 * 15, whose seam layers j = 0, 74, 75 carry IBLANK -1 (angles -4.8..4.8
 * degrees; the cells next to them span -9.6..4.8).  With only IBLANK 0 a
 * hole, the volume is closed: every ray's alpha is at least that of its
 * chord through the annulus (radii taken inside the polygonal walls). */
static void lox_no_wedge(const cvr_grid_t *lox, double az, double el, int parallel)
{
    const int W = 64, H = 64;
    const double a = 0.3, u = 2.0, sigma = -log(1 - a) / u;
    cvr_camera_t cam;
    default_cam(lox, az, el, 1.0, W, H, &cam);
    cam.parallel = parallel;
    double rin = 0, rout = INFINITY, z0 = -INFINITY, z1 = INFINITY;
    const int ni = lox->dims[0], nj = lox->dims[1], nk = lox->dims[2];
    for (int k = 0; k < nk; k++)
        for (int j = 0; j < nj; j++) {
            const float *p0 = lox->xyz + 3 * (size_t)(0 + ni * (j + (size_t)nj * k));
            const float *p1 = lox->xyz + 3 * (size_t)(ni - 1 + ni * (j + (size_t)nj * k));
            rin = fmax(rin, hypot(p0[0], p0[1]));
            rout = fmin(rout, hypot(p1[0], p1[1]) * cos(M_PI / (nj - 1)));   /* inside the polygon */
            if (k == 0) z0 = fmax(z0, p0[2]), z0 = fmax(z0, p1[2]);
            if (k == nk - 1) z1 = fmin(z1, p0[2]), z1 = fmin(z1, p1[2]);
        }
    cvr_tf_t *tf = malloc(sizeof *tf);
    tu_const_tf(tf, a, u);
    cvr_image_t im;
    cvr_render_stats_t st;
    if (render(lox, pool2, &cam, tf, 0, W, H, 16, 0, &im, &st)) {
        TU_CHECK(0, "lox wedge: render failed");
        free(tf);
        return;
    }
    int checked = 0, wedge_rays = 0, bad = 0;
    double worst = 0;
    for (int y = 0; y < H; y++)
        for (int x = 0; x < W; x++) {
            double o[3], d[3], Lw;
            tu_ray(&cam, W, H, x, y, o, d);
            double L = annulus_chord(o, d, rin, rout, z0, z1, -9.6, 4.8, &Lw);
            if (L < 0.05) continue;
            checked++;
            wedge_rays += Lw > 0.05;
            double want = 1 - exp(-sigma * L * 0.99), got = im.rgbaf[4 * (y * W + x) + 3];
            if (want - got > worst) worst = want - got;
            if (got < want - 1e-4 && bad++ < 3)
                fprintf(stderr, "  loxpost az %g el %g pixel %d,%d: alpha %.5f below %.5f (annulus chord %.4f, "
                        "%.4f of it in the seam wedge)\n", az, el, x, y, got, want, L, Lw);
        }
    printf("  loxpost closed  az %5.1f el %5.1f %s: %d rays through the annulus (%d through the seam wedge), "
           "%d short of the chord's opacity\n", az, el, parallel ? "parallel" : "perspective", checked, wedge_rays,
           bad);
    TU_CHECK(bad == 0, "loxpost az %g el %g: %d rays lack opacity (a wedge is missing)", az, el, bad);
    TU_CHECK(wedge_rays > 40, "loxpost az %g el %g: only %d rays cross the seam wedge", az, el, wedge_rays);
    cvr_image_free(&im);
    free(tf);
}

/* The paper's TF over an orbit: no lost rays; and all code paths agree. */
/* LOX Post: the O-grid seam (jmin == jmax) is found shared, Blunt Fin has
 * no shared face; then LOX Post in 2 x 3 x 2 blocks with the post wall
 * (imin of every block; the split faces are no walls) and a thin default
 * transfer function against the single block: within 1/255 but at rays
 * through a split face's edges (ties, a few per mille). */
static void lox_blocks(const cvr_grid_t *lox, const cvr_grid_t *bf)
{
    cvr_blocks_t one;
    uint8_t mask[CVR_MAX_BLOCKS];
    cvr_blocks_wrap(&one, (cvr_grid_t *)bf);
    cvr_blocks_shared_faces(&one, mask);
    TU_CHECK(mask[0] == 0, "bluntfin: no shared face (mask %#x)", mask[0]);
    cvr_blocks_wrap(&one, (cvr_grid_t *)lox);
    cvr_blocks_shared_faces(&one, mask);
    TU_CHECK(mask[0] == (1 << 2 | 1 << 3), "loxpost: jmin and jmax are the seam (mask %#x)", mask[0]);
    cvr_blocks_t set;
    cvr_err_t err;
    if (cvr_blocks_split(lox, (const int32_t[3]){ 2, 3, 2 }, "split", &set, &err)) {
        TU_CHECK(0, "loxpost split: %s", err.msg);
        return;
    }
    const int W = 160, H = 120;
    cvr_camera_t cam;
    default_cam(lox, 30, 25, 2.5, W, H, &cam);
    cvr_tf_t *tf = malloc(sizeof *tf);
    cvr_tf_init(tf);
    const int f = cvr_grid_find_field(lox, "velocity_magnitude");
    tf->unit_distance = 20;   /* thin: the post shows through the flow */
    cvr_tf_compile(tf, lox->fields[f].range, NULL);
    cvr_render_opts_t o;
    cvr_render_opts_init(&o);
    o.width = W, o.height = H, o.camera = cam, o.tf = tf, o.field = f;
    o.nsurfaces = 1;
    o.surfaces[0] = (cvr_surface_t){ 0, { 0.85f, 0.85f, 0.85f }, { 0, 0 }, { INT32_MAX, INT32_MAX }, -1 };
    cvr_image_t a, b, c;
    int ok = cvr_render_blocks(pool2, &one, &o, &a, NULL, &err) == 0;
    ok = ok && cvr_render_blocks(pool2, &set, &o, &b, NULL, &err) == 0;
    o.nsurfaces = 0;
    ok = ok && cvr_render_blocks(pool2, &one, &o, &c, NULL, &err) == 0;
    TU_CHECK(ok, "loxpost blocks: render: %s", err.msg);
    int off = 0, worst = 0, walled = 0;
    for (int p = 0; ok && p < W * H; p++) {
        int d = 0;
        for (int c = 0; c < 4; c++) d = abs(a.rgba8[4 * p + c] - b.rgba8[4 * p + c]) > d ? abs(a.rgba8[4 * p + c] - b.rgba8[4 * p + c]) : d;
        off += d > 1, worst = d > worst ? d : worst;
        walled += memcmp(&a.rgba8[4 * p], &c.rgba8[4 * p], 4) != 0;   /* the post wall shows there */
    }
    printf("  loxpost in 12 blocks with the post wall: %d of %d pixels off by more than 1/255 (worst %d), "
           "the wall changes %d pixels\n", off, W * H, worst, walled);
    TU_CHECK(ok && off <= W * H / 200 && walled > W * H / 200, "loxpost in blocks: %d pixels off, %d walled", off,
             walled);
    if (ok) cvr_image_free(&a), cvr_image_free(&b), cvr_image_free(&c);
    cvr_blocks_free(&set);
    free(tf);
}

/* The paper's transfer function over field_name's range (*field its
 * index), or NULL (a failed check) when g has no such field. */
static cvr_tf_t *paper_tf(const char *name, const cvr_grid_t *g, const char *field_name, int *field)
{
    *field = cvr_grid_find_field(g, field_name);
    TU_CHECK(*field >= 0, "%s: no field %s", name, field_name);
    if (*field < 0) return NULL;
    cvr_tf_t *tf = malloc(sizeof *tf);
    cvr_tf_paper(tf, g->fields[*field].range);
    return tf;
}

static void orbit_and_paths(const char *name, const cvr_grid_t *g, const char *field_name)
{
    int field;
    cvr_tf_t *tf = paper_tf(name, g, field_name, &field);
    if (!tf) return;
    const int W = 120, H = 100;
    uint64_t lost = 0, hits = 0, cells = 0;
    int views = 0, differ = 0;
    for (int v = 0; v < 12; v++) {
        cvr_camera_t cam;
        default_cam(g, 30.0 * v, v % 3 == 0 ? 20 : v % 3 == 1 ? -35 : 70, v % 4 == 3 ? 2.5 : 1.0, W, H, &cam);
        cvr_image_t ref;
        cvr_render_stats_t st;
        if (render(g, pool2, &cam, tf, field, W, H, 32, 0, &ref, &st)) {
            TU_CHECK(0, "%s view %d: render failed", name, v);
            continue;
        }
        views++;
        lost += st.lost_rays, hits += st.rays_hit, cells += st.cells_visited;
        if (v % 3 == 0) { /* other paths must give the same bits */
            const struct { cvr_pool_t *p; int tile, scalar; } alt[] = { { pool1, 8, 0 }, { pool2, 64, 1 }, { pool1, 19, 1 } };
            for (int k = 0; k < 3; k++) {
                cvr_image_t im;
                if (render(g, alt[k].p, &cam, tf, field, W, H, alt[k].tile, alt[k].scalar, &im, &st)) continue;
                size_t n = (size_t)W * H * 4;
                if (memcmp(im.rgba8, ref.rgba8, n) || memcmp(im.rgbaf, ref.rgbaf, n * sizeof(float))) {
                    differ++;
                    fprintf(stderr, "  %s view %d differs with tile %d, %s\n", name, v, alt[k].tile,
                            alt[k].scalar ? "scalar" : "SIMD");
                }
                cvr_image_free(&im);
            }
        }
        cvr_image_free(&ref);
    }
    printf("  orbit  %-10s %d views: %llu rays hit, %llu cells, %llu lost; paths agree: %s\n", name, views,
           (unsigned long long)hits, (unsigned long long)cells, (unsigned long long)lost, differ ? "NO" : "yes");
    TU_CHECK(views == 12, "%s: %d of 12 views rendered", name, views);
    TU_CHECK(lost == 0, "%s: %llu lost rays over the orbit", name, (unsigned long long)lost);
    TU_CHECK(hits > 1000, "%s: only %llu rays hit", name, (unsigned long long)hits);
    TU_CHECK(differ == 0, "%s: %d renders differ between threads / tiles / SIMD and scalar", name, differ);
    free(tf);
}

/* o rendered by the 16-lane walk on two threads (pool2), tile 32 - the
 * reference - and by each of alt[0..4) (a pool, a tile size, the scalar
 * walk or not): how many of them differ from it in any byte (each named
 * on stderr after `what`); *renders counts the renders made. */
typedef struct alt { cvr_pool_t *p; int tile, scalar; } alt_t;
static int paths_differ4(cvr_pool_t *two, cvr_pool_t *one, const cvr_grid_t *g, cvr_render_opts_t *o,
                         const alt_t alt[4], const char *what, int *renders)
{
    cvr_image_t ref, im;
    cvr_err_t err;
    o->tile_size = 32, o->scalar = 0;
    if (cvr_render(two, g, o, &ref, NULL, &err)) {
        TU_CHECK(0, "%s: render: %s", what, err.msg);
        return 0;
    }
    ++*renders;
    int differ = 0;
    for (int k = 0; k < 4; k++) {
        o->tile_size = alt[k].tile, o->scalar = alt[k].scalar;
        if (cvr_render(alt[k].p, g, o, &im, NULL, &err)) {
            TU_CHECK(0, "%s: render: %s", what, err.msg);
            continue;
        }
        ++*renders;
        const size_t n = (size_t)o->width * o->height * 4;
        if (memcmp(im.rgba8, ref.rgba8, n) || memcmp(im.rgbaf, ref.rgbaf, n * sizeof(float))) {
            differ++;
            fprintf(stderr, "  %s: the %s walk, tile %d, %d thread(s) differs from the 16-lane walk's\n", what,
                    alt[k].scalar ? "scalar" : "16-lane", alt[k].tile, alt[k].p == one ? 1 : 2);
        }
        cvr_image_free(&im);
    }
    cvr_image_free(&ref);
    return differ;
}

/* Shading and walls (the faces in `walls`, a bit per face) through the
 * 16-lane walk and the scalar walk, over threads and tiles: the same bytes. */
static void shaded_paths(const char *name, const cvr_grid_t *g, const char *field_name, unsigned walls)
{
    int field;
    cvr_tf_t *tf = paper_tf(name, g, field_name, &field);
    if (!tf) return;
    const int W = 100, H = 90;
    int renders = 0, differ = 0;
    for (int v = 0; v < 4; v++) {
        cvr_camera_t cam;
        default_cam(g, 30.0 + 95.0 * v, v == 1 ? -40 : 20, v == 3 ? 2.2 : 1.0, W, H, &cam);
        for (int mode = 0; mode < 3; mode++) {   /* shading, walls, both */
            cvr_render_opts_t o;
            cvr_render_opts_init(&o);
            o.width = W, o.height = H, o.camera = cam, o.tf = tf, o.field = field, o.keep_float = 1;
            o.early_termination = v == 2 ? 0.95 : 1.0;
            o.shading = (cvr_shading_t){ mode != 1, 0.1, 0.7, 0.2, v == 2 ? 100 : 10 };
            if (mode) {
                for (int f = 0; f < 6; f++)
                    if (walls >> f & 1)
                        o.surfaces[o.nsurfaces++] = (cvr_surface_t){ f, { 0.85f, 0.8f, 0.7f }, { 0, 0 },
                                                                     { INT32_MAX, INT32_MAX }, -1 };
            }
            const alt_t alt[4] = { { pool2, 32, 1 }, { pool1, 8, 1 }, { pool1, 19, 0 }, { pool2, 64, 1 } };
            char what[64];
            snprintf(what, sizeof what, "%s view %d %s", name, v,
                     mode == 0 ? "shaded" : mode == 1 ? "walls" : "shaded, walls");
            differ += paths_differ4(pool2, pool1, g, &o, alt, what, &renders);
        }
    }
    printf("  shaded %-10s %d renders (shading, walls, both; 4 views): 16-lane and scalar walks agree: %s\n", name,
           renders, differ ? "NO" : "yes");
    TU_CHECK(renders == 60 && differ == 0, "%s: %d of %d shaded / walled renders differ", name, differ, renders);
    free(tf);
}

/* The eye inside the grid and beside it (some vertices behind the near
 * plane: clipped triangles, rays starting at caps), unshaded and shaded:
 * the 16-lane walk (cells touching the near plane take the scalar step)
 * against the scalar walk, over threads and tiles - the same bytes. */
static void eye_paths(const char *name, const cvr_grid_t *g, const char *field_name)
{
    int field;
    cvr_tf_t *tf = paper_tf(name, g, field_name, &field);
    if (!tf) return;
    const int W = 100, H = 90;
    /* eye and focal point as fractions of the bounding box; the view angle */
    static const double views[][7] = {
        { 0.5, 0.5, 0.5, 0.9, 0.7, 0.2, 90 },    { 0.3, 0.6, 0.4, 0.3, 0.1, 0.9, 70 },
        { 0.7, 0.2, 0.6, -0.4, 0.8, 0.5, 110 },  { 0.15, 0.85, 0.8, 0.9, 0.2, 0.1, 60 },
        { 1.03, 0.5, 0.5, 0.9, 0.95, 0.45, 100 },   /* beside the box, the grid beside and behind the eye */
    };
    const int nv = (int)(sizeof views / sizeof views[0]);
    int renders = 0, differ = 0, clipped = 0;
    for (int v = 0; v < nv; v++) {
        cvr_camera_t cam;
        double e[3], f[3];
        for (int a = 0; a < 3; a++) {
            const double lo = g->bounds[2 * a], w = (double)g->bounds[2 * a + 1] - lo;
            e[a] = lo + views[v][a] * w, f[a] = lo + views[v][3 + a] * w;
        }
        tu_cam(&cam, e[0], e[1], e[2], f[0], f[1], f[2], 0, 0, 1, views[v][6], 0, 1);
        if (fabs(f[0] - e[0]) + fabs(f[1] - e[1]) < 1e-3 * (fabs(f[2] - e[2]) + 1e-30)) cam.view_up[1] = 1;
        for (int shade = 0; shade < 2; shade++) {
            cvr_render_opts_t o;
            cvr_render_opts_init(&o);
            o.width = W, o.height = H, o.camera = cam, o.tf = tf, o.field = field, o.keep_float = 1;
            o.early_termination = shade ? 0.97 : 1.0;
            o.shading = (cvr_shading_t){ shade, 0.1, 0.7, 0.2, 10 };
            if (!shade) clipped += tu_need_clip(pool1, g, &o) == 1;
            const alt_t alt[4] = { { pool2, 64, 1 }, { pool1, 8, 1 }, { pool1, 19, 0 }, { pool2, 13, 0 } };
            char what[64];
            snprintf(what, sizeof what, "%s eye view %d%s", name, v, shade ? " shaded" : "");
            differ += paths_differ4(pool2, pool1, g, &o, alt, what, &renders);
        }
    }
    printf("  eye    %-10s %d renders (%d views inside or beside the grid, %d clip; shaded too): 16-lane and "
           "scalar walks agree: %s\n", name, renders, nv, clipped, differ ? "NO" : "yes");
    TU_CHECK(clipped == nv, "%s: %d of %d eye views clip at the near plane", name, clipped, nv);
    TU_CHECK(renders == 10 * nv && differ == 0, "%s: %d of %d eye-view renders differ", name, differ, renders);
    free(tf);
}

/* Early termination where most rays stop inside the grid: the default
 * transfer function with a unit distance of 1/400 of the bounding box's
 * diagonal, early_termination 0.99.  A ray stops at the segment where its
 * optical depth (the walk's sum of cvr_pi_tau, across pieces the sum of the
 * parts') reaches -ln(0.01): the 16-lane and the scalar walk must stop each
 * ray at the same segment, so visit as many cells, and give the same bytes. */
static void stop_paths(const char *name, const cvr_grid_t *g, const char *field_name)
{
    const int field = cvr_grid_find_field(g, field_name);
    TU_CHECK(field >= 0, "%s: no field %s", name, field_name);
    if (field < 0) return;
    const float *b = g->bounds;
    const double diag = sqrt(((double)b[1] - b[0]) * (b[1] - b[0]) + ((double)b[3] - b[2]) * (b[3] - b[2]) +
                             ((double)b[5] - b[4]) * (b[5] - b[4]));
    cvr_tf_t *tf = malloc(sizeof *tf);
    cvr_tf_init(tf);
    tf->unit_distance = diag / 400;
    cvr_err_t err;
    if (cvr_tf_compile(tf, g->fields[field].range, &err)) {
        TU_CHECK(0, "%s: compile: %s", name, err.msg);
        free(tf);
        return;
    }
    const int W = 120, H = 100;
    int differ = 0, renders = 0;
    uint64_t cells_all = 0, cells_stop = 0;
    for (int v = 0; v < 4; v++) {
        cvr_camera_t cam;
        default_cam(g, 40.0 + 90.0 * v, v & 1 ? -30 : 25, 1.0, W, H, &cam);
        cvr_render_opts_t o;
        cvr_render_opts_init(&o);
        o.width = W, o.height = H, o.camera = cam, o.tf = tf, o.field = field, o.keep_float = 1;
        cvr_image_t im[3];
        cvr_render_stats_t st[3];
        /* 16-lane, scalar (early termination 0.99); 16-lane without it */
        const struct { cvr_pool_t *p; int tile, scalar; double et; } alt[3] = {
            { pool2, 32, 0, 0.99 }, { pool1, 19, 1, 0.99 }, { pool2, 32, 0, 1.0 } };
        int ok = 1;
        for (int k = 0; k < 3; k++) {
            o.tile_size = alt[k].tile, o.scalar = alt[k].scalar, o.early_termination = alt[k].et;
            if (cvr_render(alt[k].p, g, &o, &im[k], &st[k], &err)) {
                TU_CHECK(0, "%s view %d: render: %s", name, v, err.msg);
                for (int j = 0; j < k; j++) cvr_image_free(&im[j]);
                ok = 0;
                break;
            }
        }
        if (!ok) continue;
        renders++;
        const size_t n = (size_t)W * H * 4;
        if (st[0].cells_visited != st[1].cells_visited || memcmp(im[0].rgba8, im[1].rgba8, n) ||
            memcmp(im[0].rgbaf, im[1].rgbaf, n * sizeof(float))) {
            differ++;
            fprintf(stderr, "  %s view %d: the 16-lane walk visits %llu cells, the scalar walk %llu%s\n", name, v,
                    (unsigned long long)st[0].cells_visited, (unsigned long long)st[1].cells_visited,
                    memcmp(im[0].rgbaf, im[1].rgbaf, n * sizeof(float)) ? ", the images differ" : "");
        }
        cells_stop += st[0].cells_visited, cells_all += st[2].cells_visited;
        for (int k = 0; k < 3; k++) cvr_image_free(&im[k]);
    }
    printf("  stop   %-10s %d views: %llu cells with early termination, %llu without; 16-lane and scalar "
           "walks agree: %s\n", name, renders, (unsigned long long)cells_stop, (unsigned long long)cells_all,
           differ ? "NO" : "yes");
    TU_CHECK(renders == 4 && differ == 0, "%s: %d of %d early-termination renders differ", name, differ, renders);
    TU_CHECK(cells_stop * 10 < cells_all * 7, "%s: early termination stops too few rays (%llu of %llu cells)", name,
             (unsigned long long)cells_stop, (unsigned long long)cells_all);
    free(tf);
}

int main(void)
{
    const char *dir = tu_data_dir();
    if (!dir) return tu_summary("test_realdata");
    if (cvr_pool_create(1, &pool1, NULL) || cvr_pool_create(2, &pool2, NULL)) return 2;
    cvr_grid_t *bf = load(dir, "bluntfin/bluntfinxyz.bin", "bluntfin/bluntfinq.bin");
    cvr_grid_t *lox = load(dir, "lox-post/postxyz.bin", "lox-post/postq.bin");
    cvr_grid_t *comb = load(dir, "combustor/combxyz.bin", "combustor/combq.bin");
    cvr_grid_t *delta = NULL;
    TU_CHECK(cvr_generate("delta_wing", NULL, &delta, NULL) == 0, "delta_wing generator");
    if (!bf || !lox || !comb || !delta) return tu_summary("test_realdata");
    printf("chord oracle on the real grids (constant opacity):\n");
    chord_oracle("bluntfin", bf, 30, 20, 1);
    chord_oracle("bluntfin", bf, 200, -50, 1.8);
    chord_oracle("loxpost", lox, 0, 20, 1);
    chord_oracle("loxpost", lox, 120, 70, 1.5);
    chord_oracle("combustor", comb, 60, 10, 1);
    chord_oracle("delta", delta, 250, 25, 1.3);
    printf("LOX Post has no missing wedge (IBLANK -1 seam points are live):\n");
    lox_no_wedge(lox, 0, 0, 1);      /* top view, down -z */
    lox_no_wedge(lox, 90, 35, 0);    /* from the seam's side (+x), looking down on it */
    printf("shared faces and blocks on real data:\n");
    lox_blocks(lox, bf);
    /* the four sets and their fields, in the order the checks below take them */
    const struct { const char *name; cvr_grid_t *g; const char *field; } set[4] = {
        { "bluntfin", bf, "density" }, { "loxpost", lox, "velocity_magnitude" },
        { "combustor", comb, "density" }, { "delta", delta, "scalar" },
    };
    printf("orbits with the paper's transfer function:\n");
    for (int i = 0; i < 4; i++) orbit_and_paths(set[i].name, set[i].g, set[i].field);
    printf("shading and walls, the 16-lane and the scalar walk:\n");
    shaded_paths("bluntfin", bf, "density", 1u << 2 | 1u << 4);   /* jmin (the fin), kmin (the plate) */
    shaded_paths("loxpost", lox, "velocity_magnitude", 1u << 0);  /* imin: the post */
    shaded_paths("delta", delta, "scalar", 1u << 4);
    printf("the eye inside and beside the grid (near-plane clipping), the 16-lane and the scalar walk:\n");
    for (int i = 0; i < 4; i++) eye_paths(set[i].name, set[i].g, set[i].field);
    printf("early termination, the 16-lane and the scalar walk:\n");
    for (int i = 0; i < 3; i++) stop_paths(set[i].name, set[i].g, set[i].field);   /* (not the stand-in) */
    cvr_grid_destroy(bf);
    cvr_grid_destroy(lox);
    cvr_grid_destroy(comb);
    cvr_grid_destroy(delta);
    cvr_pool_destroy(pool1);
    cvr_pool_destroy(pool2);
    return tu_summary("test_realdata");
}
