/* test_blocks.c - multi-block grids render as one volume (RENDERING.md,
 * "Multi-block grids").
 *
 * The oracle: a grid split into blocks along its index axes, the split
 * faces duplicated as PLOT3D multi-block files hold them, must render like
 * the unsplit grid: within 1/255 per channel at every pixel whose ray does
 * not pass through an edge or vertex of a split face (a tie, where the two
 * renders may decide a hair differently).  Warped, concave and re-entrant
 * (C-shaped) grids, with IBLANK holes, 2..8 blocks along each index
 * direction and mixed splits, perspective and parallel cameras and an eye
 * inside the grid, with and without early termination.
 * Also: the runs of a grid's blocks rendered apart (as processes holding
 * some blocks would, run_sink) and merged give the same image bit for bit;
 * splitting and block assembly; images identical across thread counts and
 * tile sizes; the 16-lane walk's runs are the scalar walk's, record for
 * record.  Failing pixels print the command that re-renders them.
 */
#include "testutil.h"

#include "blocks.h"
#include "project.h"
#include "runs.h"

static cvr_pool_t *pool1, *pool2;

typedef struct scene {
    const char    *tag, *gen;
    cvr_gen_opts_t go;
} scene_t;

/* ---- rendering ------------------------------------------------------------ */

/* Cool to Warm over the field's range, opacity ramp 0 -> 0.9 with a short
 * unit distance: many rays reach early termination. */
static cvr_tf_t *scene_tf(const float range[2]) { return tu_ramp_tf(range, 0.9, 0.12); }

/* The render's style beyond the scene's defaults: field, shading,
 * surfaces (check_styled). */
static struct style {
    int           field, shade, nsurf;
    cvr_surface_t surf[4];
} style;

static const char *trace_tag;   /* CVR_TEST_TRACE=scene:split:camera:x,y traces that pixel in both renders */

static int render_set(const cvr_blocks_t *s, const cvr_camera_t *cam, int W, int H, double et, cvr_pool_t *pool,
                      int tile, cvr_image_t *im, cvr_render_stats_t *st)
{
    cvr_tf_t *tf = scene_tf(s->ranges[style.field]);
    cvr_render_opts_t o;
    cvr_render_opts_init(&o);
    o.width = W, o.height = H, o.camera = *cam, o.tf = tf, o.field = style.field;
    o.shading.on = style.shade, o.nsurfaces = style.nsurf;
    memcpy(o.surfaces, style.surf, sizeof style.surf);
    o.early_termination = et, o.keep_float = 1, o.tile_size = tile;
    o.background[0] = 0.1f, o.background[1] = 0.2f, o.background[2] = 0.3f, o.background[3] = 1.0f;
    const char *tr = getenv("CVR_TEST_TRACE");
    size_t tl = trace_tag ? strlen(trace_tag) : 0;
    if (tr && tl && !strncmp(tr, trace_tag, tl) && tr[tl] == ':') {
        sscanf(tr + tl + 1, "%d,%d", &o.trace_x, &o.trace_y);
        fprintf(stderr, "=== %s, %d blocks\n", trace_tag, s->n);
    }
    cvr_err_t err;
    int rc = cvr_render_blocks(pool, s, &o, im, st, &err);
    if (rc) fprintf(stderr, "render: %s\n", err.msg);
    free(tf);
    return rc;
}

/* ---- ties: rays through an edge or vertex of a split face ------------------ */

/* The faces the split created: for each block and axis, the upper face of a
 * block that is not the grid's last along that axis. */
typedef struct split_tris {
    tu_tri_t *t;
    int       n, cap;
} split_tris_t;

static void add_face_tris(split_tris_t *st, const cvr_grid_t *g, int axis)
{
    static const int TRI[2][3] = { { 0, 1, 2 }, { 0, 2, 3 } };   /* p00 p10 p11, p00 p11 p01 */
    const int a = axis, b = a == 0 ? 1 : 0, c = a == 2 ? 1 : 2;
    for (int uc = 0; uc < g->dims[c] - 1; uc++)
        for (int ub = 0; ub < g->dims[b] - 1; ub++) {
            int64_t v[4];
            for (int q = 0; q < 4; q++) {
                int idx[3];
                idx[a] = g->dims[a] - 1;
                idx[b] = ub + (q == 1 || q == 2);
                idx[c] = uc + (q >= 2);
                v[q] = cvr_grid_index(g, idx[0], idx[1], idx[2]);
            }
            for (int h = 0; h < 2; h++) {
                if (st->n == st->cap) st->t = realloc(st->t, sizeof *st->t * (size_t)(st->cap = st->cap ? 2 * st->cap : 256));
                for (int q = 0; q < 3; q++)
                    for (int x = 0; x < 3; x++) st->t[st->n].p[q][x] = g->xyz[3 * v[TRI[h][q]] + x];
                st->n++;
            }
        }
}

/* Does the ray (o, d) pass within eps (barycentric) of an edge of a split
 * triangle in front of it, or run in its plane? */
static int is_tie(const split_tris_t *st, const double o[3], const double d[3], double eps)
{
    for (int q = 0; q < st->n; q++) {
        const double *A = st->t[q].p[0], *B = st->t[q].p[1], *C = st->t[q].p[2];
        double e1[3] = { B[0] - A[0], B[1] - A[1], B[2] - A[2] }, e2[3] = { C[0] - A[0], C[1] - A[1], C[2] - A[2] };
        double p[3] = { d[1] * e2[2] - d[2] * e2[1], d[2] * e2[0] - d[0] * e2[2], d[0] * e2[1] - d[1] * e2[0] };
        double det = e1[0] * p[0] + e1[1] * p[1] + e1[2] * p[2];
        double nx = e1[1] * e2[2] - e1[2] * e2[1], ny = e1[2] * e2[0] - e1[0] * e2[2], nz = e1[0] * e2[1] - e1[1] * e2[0];
        double area = sqrt(nx * nx + ny * ny + nz * nz);
        if (area == 0) continue;
        double tv[3] = { o[0] - A[0], o[1] - A[1], o[2] - A[2] };
        if (fabs(det) < 1e-9 * area) {   /* parallel: a tie if the ray lies in the plane */
            if (fabs(tv[0] * nx + tv[1] * ny + tv[2] * nz) < 1e-7 * area) return 1;
            continue;
        }
        double u = (tv[0] * p[0] + tv[1] * p[1] + tv[2] * p[2]) / det;
        double qv[3] = { tv[1] * e1[2] - tv[2] * e1[1], tv[2] * e1[0] - tv[0] * e1[2], tv[0] * e1[1] - tv[1] * e1[0] };
        double v = (d[0] * qv[0] + d[1] * qv[1] + d[2] * qv[2]) / det;
        double t = (e2[0] * qv[0] + e2[1] * qv[1] + e2[2] * qv[2]) / det;
        double w = 1 - u - v;
        if (t < 0 || u < -eps || v < -eps || w < -eps) continue;
        if (u < eps || v < eps || w < eps) return 1;
    }
    return 0;
}

/* ---- the oracle -------------------------------------------------------------- */

/* The ties compare() excuses when set: these faces' instead of the split
 * faces of `parts` (a set of blocks no regular split describes). */
static const split_tris_t *given_ties;

typedef struct cam_def {
    const char  *tag;
    cvr_camera_t cam;
} cam_def_t;

/* Compare the split render with the unsplit one; returns the largest
 * 8-bit difference outside ties and prints one line. */
static int compare(const scene_t *sc, const char *split, const int32_t parts[3], const cvr_blocks_t *one,
                   const cvr_blocks_t *set, const cam_def_t *cd, int W, int H, double et, double *worst_float)
{
    cvr_image_t a, b;
    cvr_render_stats_t sa, sb;
    static char tag[96];
    snprintf(tag, sizeof tag, "%s:%s:%s", sc->tag, split, cd->tag);
    trace_tag = tag;
    if (render_set(one, &cd->cam, W, H, et, pool2, 16, &a, &sa)) {
        TU_CHECK(0, "%s %s: unsplit render failed", sc->tag, cd->tag);
        return 255;
    }
    if (render_set(set, &cd->cam, W, H, et, pool2, 16, &b, &sb)) {
        TU_CHECK(0, "%s %s %s: split render failed", sc->tag, split, cd->tag);
        cvr_image_free(&a);
        return 255;
    }
    split_tris_t st = { 0 };
    int worst = 0, ties = 0, bad = 0, shown = 0;
    double wf = 0;
    for (int y = 0; y < H; y++)
        for (int x = 0; x < W; x++) {
            const size_t o = 4 * ((size_t)y * W + x);
            int d8 = 0;
            for (int c = 0; c < 4; c++) {
                int d = abs((int)a.rgba8[o + c] - (int)b.rgba8[o + c]);
                if (d > d8) d8 = d;
                double df = fabs((double)a.rgbaf[o + c] - b.rgbaf[o + c]);
                if (df > wf) wf = df;
            }
            if (d8 <= 1) {
                if (d8 > worst) worst = d8;
                continue;
            }
            if (!st.t && !given_ties)   /* the split faces, only once a pixel needs them: the */
                for (int k = 0; k < set->n; k++) {   /* upper faces of all but the last blocks */
                    const int bidx[3] = { k % parts[0], (k / parts[0]) % parts[1], k / (parts[0] * parts[1]) };
                    for (int ax = 0; ax < 3; ax++)
                        if (bidx[ax] < parts[ax] - 1) add_face_tris(&st, set->b[k], ax);
                }
            double ro[3], rd[3];
            tu_ray(&cd->cam, W, H, x, y, ro, rd);
            if (is_tie(given_ties ? given_ties : &st, ro, rd, 1e-3)) {
                ties++;
                continue;
            }
            if (d8 > worst) worst = d8;
            bad++;
            if (shown++ < 3)
                fprintf(stderr, "  %s %s %s pixel %d,%d: rgba %d %d %d %d unsplit, %d %d %d %d split\n", sc->tag, split,
                        cd->tag, x, y, a.rgba8[o], a.rgba8[o + 1], a.rgba8[o + 2], a.rgba8[o + 3], b.rgba8[o],
                        b.rgba8[o + 1], b.rgba8[o + 2], b.rgba8[o + 3]);
        }
    printf("  %-12s %-7s %-8s et %.2f: max 8-bit diff %d (float %.2e), %d ties, %d bad, runs lost %llu/%llu\n",
           sc->tag, split, cd->tag, et, worst, wf, ties, bad, (unsigned long long)sa.lost_rays,
           (unsigned long long)sb.lost_rays);
    TU_CHECK(bad == 0, "%s %s %s et %.2f: %d pixels off by more than 1/255 (not ties)", sc->tag, split, cd->tag, et,
             bad);
    free(st.t);
    cvr_image_free(&a);
    cvr_image_free(&b);
    trace_tag = NULL;
    if (wf > *worst_float) *worst_float = wf;
    return worst;
}

/* compare() over cams[0..ncams) with walls on kmin and imax (the style
 * they leave set), the scene tagged "TAG+walls" in tag: the worst 8-bit
 * difference (and in *wf the worst float one). */
static int walls_compare(const scene_t *sc, char tag[48], const char *split, const int32_t parts[3],
                         const cvr_blocks_t *one, const cvr_blocks_t *set, const cam_def_t *cams, int ncams, int W,
                         int H, double *wf)
{
    style = (struct style){ .field = 1, .shade = 1, .nsurf = 2 };
    style.surf[0] = (cvr_surface_t){ 4, { 0.9f, 0.8f, 0.2f }, { 0, 0 }, { INT32_MAX, INT32_MAX }, -1 };   /* kmin */
    style.surf[1] = (cvr_surface_t){ 1, { 0.3f, 0.9f, 0.4f }, { 0, 0 }, { INT32_MAX, INT32_MAX }, -1 };   /* imax */
    scene_t st = *sc;
    snprintf(tag, 48, "%s+walls", sc->tag);
    st.tag = tag;
    int worst = 0;
    for (int q = 0; q < ncams; q++) {
        const int w = compare(&st, split, parts, one, set, &cams[q], W, H, 0.99, wf);
        if (w > worst) worst = w;
    }
    return worst;
}

static void check_scene(const scene_t *sc, const cam_def_t *cams, int ncams, int W, int H)
{
    cvr_grid_t *g;
    cvr_err_t err;
    if (cvr_generate(sc->gen, &sc->go, &g, &err)) {
        TU_CHECK(0, "%s: generate: %s", sc->tag, err.msg);
        return;
    }
    cvr_blocks_t one;
    cvr_blocks_wrap(&one, g);
    double wf = 0;
    int worst = 0;
    for (int axis = 0; axis < 4; axis++)
        for (int parts = 2; parts <= 8; parts++) {
            int32_t p[3] = { 1, 1, 1 };
            char split[16];
            if (axis < 3) {
                if (parts > g->dims[axis] - 1) continue;
                p[axis] = parts;
                snprintf(split, sizeof split, "%c%d", "ijk"[axis], parts);
            } else {   /* mixed: 2x2x2, 3x2x1 */
                if (parts > 3) break;
                p[0] = parts, p[1] = 2, p[2] = parts == 2 ? 2 : 1;
                snprintf(split, sizeof split, "%dx%dx%d", p[0], p[1], p[2]);
            }
            cvr_blocks_t set;
            if (cvr_blocks_split(g, p, "split", &set, &err)) {
                TU_CHECK(0, "%s %s: split: %s", sc->tag, split, err.msg);
                continue;
            }
            for (int c = 0; c < ncams; c++) {
                int w = compare(sc, split, p, &one, &set, &cams[c], W, H, 0.99, &wf);
                if (w > worst) worst = w;
                if (axis == 3 || parts == 3) compare(sc, split, p, &one, &set, &cams[c], W, H, 1.0, &wf);
            }
            cvr_blocks_free(&set);
        }
    printf("%s: over all splits and cameras: max 8-bit diff %d, max float diff %.2e\n", sc->tag, worst, wf);
    cvr_grid_destroy(g);
}

/* ---- blocks rendered apart, runs merged (as processes would) ------------ */

typedef struct sink {
    cvr_run_t **tile_runs;   /* per tile */
    size_t     *tile_n;
} sink_t;

static void collect(void *arg, int tile, const cvr_run_t *runs, size_t n)
{
    sink_t *sk = arg;   /* each tile is one call: no lock needed */
    sk->tile_runs[tile] = malloc((n ? n : 1) * sizeof *runs);
    memcpy(sk->tile_runs[tile], runs, n * sizeof *runs);
    sk->tile_n[tile] = n;
}

/* The annulus in 2x2x2 blocks, rendered by two "processes" holding blocks
 * {0, 3, 5} and {1, 2, 4, 6, 7}, each handing its tiles' runs to a sink; the
 * runs merged per tile must give the one-process image bit for bit. */
static void check_apart(int W, int H, const cam_def_t *cd)
{
    cvr_gen_opts_t go;
    cvr_gen_opts_init(&go);
    go.blocks[0] = go.blocks[1] = go.blocks[2] = 2;
    cvr_blocks_t all;
    cvr_err_t err;
    TU_CHECK(cvr_generate_blocks("annulus", &go, &all, &err) == 0 && all.n == 8, "annulus in 8 blocks: %s", err.msg);
    if (all.n != 8) return;
    cvr_image_t ref, im;
    cvr_render_stats_t st;
    TU_CHECK(render_set(&all, &cd->cam, W, H, 0.99, pool2, 16, &ref, &st) == 0, "one-process render");
    static const uint32_t part_a[3] = { 0, 3, 5 }, part_b[5] = { 1, 2, 4, 6, 7 };
    const uint32_t *parts[2] = { part_a, part_b };
    const int nparts[2] = { 3, 5 };
    const int ts = 16, tx = (W + ts - 1) / ts, ntiles = tx * ((H + ts - 1) / ts);
    sink_t sk[2];
    cvr_tf_t *tf = scene_tf(all.ranges[0]);
    for (int p = 0; p < 2; p++) {
        cvr_grid_t *bl[8];
        for (int i = 0; i < nparts[p]; i++) bl[i] = all.b[parts[p][i]];
        cvr_blocks_t part = { .n = nparts[p], .b = bl, .index = parts[p] };
        cvr_blocks_update(&part);
        sk[p].tile_runs = calloc((size_t)ntiles, sizeof *sk[p].tile_runs);
        sk[p].tile_n = calloc((size_t)ntiles, sizeof *sk[p].tile_n);
        cvr_render_opts_t o;
        cvr_render_opts_init(&o);
        o.width = W, o.height = H, o.camera = cd->cam, o.tf = tf, o.field = 0, o.tile_size = ts;
        o.view_bounds = all.bounds, o.run_sink = collect, o.run_sink_arg = &sk[p];
        cvr_image_t none;
        TU_CHECK(cvr_render_blocks(pool2, &part, &o, &none, NULL, &err) == 0, "part %d: %s", p, err.msg);
        cvr_image_free(&none);
    }
    cvr_image_init(&im, W, H, 1, NULL);
    const float bg[4] = { 0.1f, 0.2f, 0.3f, 1.0f };
    size_t total = 0;
    for (int t = 0; t < ntiles; t++) {
        const int x0 = (t % tx) * ts, y0 = (t / tx) * ts;
        const int w = W - x0 < ts ? W - x0 : ts, h = H - y0 < ts ? H - y0 : ts;
        size_t n = sk[0].tile_n[t] + sk[1].tile_n[t];
        cvr_run_t *runs = malloc((n ? n : 1) * sizeof *runs), *sorted = malloc((n ? n : 1) * sizeof *runs);
        memcpy(runs, sk[0].tile_runs[t], sk[0].tile_n[t] * sizeof *runs);
        memcpy(runs + sk[0].tile_n[t], sk[1].tile_runs[t], sk[1].tile_n[t] * sizeof *runs);
        uint32_t *st2 = malloc(((size_t)w * h + 1) * sizeof *st2);
        float *acc = malloc((size_t)w * h * 4 * sizeof *acc);
        for (int q = 0; q < w * h; q++) acc[4 * q] = acc[4 * q + 1] = acc[4 * q + 2] = 0, acc[4 * q + 3] = 1;
        cvr_runs_sort(runs, n, w * h, sorted, st2);
        cvr_runs_merge(sorted, st2, w * h, 1.0f - 0.99f, acc);
        cvr_runs_write_tile(&im, bg, acc, x0, y0, w, h);
        total += n;
        free(runs), free(sorted), free(st2), free(acc);
        free(sk[0].tile_runs[t]), free(sk[1].tile_runs[t]);
    }
    for (int p = 0; p < 2; p++) free(sk[p].tile_runs), free(sk[p].tile_n);
    int same = !memcmp(ref.rgbaf, im.rgbaf, (size_t)W * H * 4 * sizeof(float)) &&
               !memcmp(ref.rgba8, im.rgba8, (size_t)W * H * 4);
    printf("  apart %-8s: %zu runs (%.1f per pixel, %zu bytes) merged from two parts: %s\n", cd->tag, total,
           (double)total / (W * H), total * sizeof(cvr_run_t), same ? "bit for bit the one-process image" : "DIFFERENT");
    TU_CHECK(same, "%s: blocks rendered apart and merged differ from the one-process render", cd->tag);
    free(tf);
    cvr_image_free(&ref);
    cvr_image_free(&im);
    cvr_blocks_free(&all);
}

/* The pixels out (cvr_runs_write_tile, as a render writes its tiles): every
 * pixel of random accumulators over tile widths 1..40 - the 16-pixel, the
 * 4-pixel and the one-pixel forms, with and without the float image - is
 * the straight 8-bit colour of the one-pixel formula, written out here in
 * scalar floats (the same operations; -ffp-contract=off). */
static void check_pixels_out(void)
{
    const float bgs[2][4] = { { 0.1f, 0.2f, 0.3f, 1.0f }, { 0.7f, 0.05f, 0.9f, 0.35f } };
    uint32_t seed = 12345;
    int bad = 0, n = 0;
    for (int keep = 0; keep < 2; keep++)
        for (int w = 1; w <= 40; w++) {
            const int h = 24, W = w + 5, x0 = 5;
            cvr_image_t im;
            cvr_image_init(&im, W, h, keep, NULL);
            float *acc = malloc((size_t)w * h * 4 * sizeof *acc);
            for (int q = 0; q < 4 * w * h; q++) {
                seed = seed * 1664525u + 1013904223u;
                const float u = (float)(seed >> 8) / 16777216.0f;   /* [0, 1) */
                acc[q] = (q % 4 == 3) ? (seed & 7) == 0 ? 1.0f : (seed & 7) == 1 ? 0.0f : u : u * 1.2f - 0.1f;
            }
            const float *bgp = bgs[w % 2];
            float bg[4];
            for (int i = 0; i < 3; i++) bg[i] = bgp[i] * bgp[3];
            bg[3] = bgp[3];
            cvr_runs_write_tile(&im, bgp, acc, x0, 0, w, h);
            for (int q = 0; q < w * h; q++, n++) {
                const float *a = acc + 4 * q, T = a[3];
                float pre[4] = { a[0] + T * bg[0], a[1] + T * bg[1], a[2] + T * bg[2], (1.0f - T) + T * bg[3] };
                const float inv = pre[3] > 0 ? 1.0f / pre[3] : 0.0f;
                const uint8_t *px = &im.rgba8[4 * ((size_t)(q / w) * W + x0 + q % w)];
                for (int c = 0; c < 4; c++) {
                    float v = c < 3 ? pre[c] * inv : pre[c];
                    v = v < 0 ? 0 : v > 1 ? 1 : v;
                    if (px[c] != (uint8_t)(int)(v * 255.0f + 0.5f)) bad++;
                }
            }
            free(acc);
            cvr_image_free(&im);
        }
    printf("  pixels out: %d channel values of %d pixels (tile widths 1..40, with and without the float image) "
           "off the one-pixel formula\n", bad, n);
    TU_CHECK(bad == 0, "pixels out: %d channel values off the one-pixel formula", bad);
}

/* ---- the 16-lane walk's runs against the scalar walk's ------------------- */

/* One render of s with o (scalar walk or not), its tiles' runs into sk
 * (ntiles), the image into im.  Returns the render's status. */
static int render_runs(cvr_pool_t *pool, const cvr_blocks_t *s, const cvr_render_opts_t *o0, int scalar, int ntiles,
                       sink_t *sk, cvr_image_t *im)
{
    cvr_render_opts_t o = *o0;
    o.scalar = scalar;
    sk->tile_runs = calloc((size_t)ntiles, sizeof *sk->tile_runs);
    sk->tile_n = calloc((size_t)ntiles, sizeof *sk->tile_n);
    o.run_sink = collect, o.run_sink_arg = sk;
    cvr_image_t none;
    cvr_err_t err;
    int rc = cvr_render_blocks(pool, s, &o, &none, NULL, &err);
    if (!rc) cvr_image_free(&none);
    o.run_sink = NULL;
    return rc || cvr_render_blocks(pool, s, &o, im, NULL, &err);
}

static void sink_free(sink_t *sk, int ntiles)
{
    for (int t = 0; t < ntiles; t++) free(sk->tile_runs[t]);
    free(sk->tile_runs), free(sk->tile_n);
}

/* Multi-block renders through the 16-lane walk and the scalar walk
 * (o.scalar) give the same runs, record for record (the same splits by
 * the early-termination rule, the same depths and sums), and the same
 * image bytes, over thread counts and tile sizes: splits of a warped box,
 * one with holes, the annulus (rays leaving a block and coming back),
 * shaded, with walls, an opaque transfer function (runs split often),
 * early termination 0.9, 0.99 and off, the eye outside and inside. */
static void check_walks(const cam_def_t *box_cams, const cam_def_t *ann_cams)
{
    static const struct { const char *gen; int hole, n; int32_t split[3]; } sc[] = {
        { "warped_box", 0, 16, { 2, 2, 2 } }, { "warped_box", 1, 13, { 1, 3, 2 } }, { "annulus", 0, 0, { 2, 2, 2 } },
    };
    const int W = 90, H = 70;
    int renders = 0, differ = 0;
    size_t nruns = 0;
    for (size_t q = 0; q < sizeof sc / sizeof sc[0]; q++) {
        cvr_gen_opts_t go;
        cvr_gen_opts_init(&go);
        if (sc[q].n) go.dims[0] = go.dims[1] = go.dims[2] = sc[q].n;
        go.hole = sc[q].hole;
        memcpy(go.blocks, sc[q].split, sizeof go.blocks);
        cvr_blocks_t s;
        cvr_err_t err;
        if (cvr_generate_blocks(sc[q].gen, &go, &s, &err)) {
            TU_CHECK(0, "%s: %s", sc[q].gen, err.msg);
            continue;
        }
        const cam_def_t *cams = strcmp(sc[q].gen, "annulus") ? box_cams : ann_cams;
        for (int v = 0; v < 12; v++) {
            const int field = v & 1;
            /* v 0-1: the ramp; 2-3: opaque (a short unit distance); shading on odd views, walls from 4;
             * from 8 the eye inside (near-plane clipping: rays starting at caps) */
            cvr_tf_t *tf = tu_ramp_tf(s.ranges[field], v & 2 ? 1.0 : 0.9, v & 2 ? 0.02 : 0.12);
            cvr_render_opts_t o;
            cvr_render_opts_init(&o);
            o.width = W, o.height = H, o.camera = cams[v < 8 ? v % 3 : 3].cam, o.tf = tf, o.field = field, o.keep_float = 1;
            o.early_termination = v % 3 == 0 ? 0.99 : v % 3 == 1 ? 0.9 : 1.0;
            o.shading.on = v & 1;
            if (v >= 4) {
                o.nsurfaces = 2;
                o.surfaces[0] = (cvr_surface_t){ 4, { 0.9f, 0.8f, 0.2f }, { 0, 0 }, { INT32_MAX, INT32_MAX }, -1 };
                o.surfaces[1] = (cvr_surface_t){ 1, { 0.3f, 0.9f, 0.4f }, { 1, 0 }, { 5, INT32_MAX }, -1 };
            }
            static const int tiles[3] = { 16, 7, 32 };
            for (int k = 0; k < 3; k++) {
                const int ts = tiles[k], tx = (W + ts - 1) / ts, ntiles = tx * ((H + ts - 1) / ts);
                o.tile_size = ts;
                sink_t a, b;
                cvr_image_t ia, ib;
                cvr_pool_t *p = k == 1 ? pool1 : pool2;
                int bad = render_runs(p, &s, &o, 1, ntiles, &a, &ia) | render_runs(p, &s, &o, 0, ntiles, &b, &ib);
                TU_CHECK(!bad, "%s view %d: render failed", sc[q].gen, v);
                for (int t = 0; !bad && t < ntiles; t++) {
                    nruns += a.tile_n[t];
                    if (a.tile_n[t] != b.tile_n[t] || memcmp(a.tile_runs[t], b.tile_runs[t], a.tile_n[t] * sizeof(cvr_run_t))) {
                        fprintf(stderr, "  %s split %dx%dx%d view %d tile size %d: tile %d has %zu runs by the scalar walk, "
                                        "%zu by the 16-lane walk, or different ones\n", sc[q].gen, sc[q].split[0],
                                sc[q].split[1], sc[q].split[2], v, ts, t, a.tile_n[t], b.tile_n[t]);
                        bad = 1;
                        for (size_t i = 0; i < a.tile_n[t] && i < b.tile_n[t]; i++) {
                            const cvr_run_t *x = &a.tile_runs[t][i], *y = &b.tile_runs[t][i];
                            if (!memcmp(x, y, sizeof *x)) continue;
                            fprintf(stderr, "    first at record %zu: pixel %u block %u z %a..%a a %a (scalar), pixel %u "
                                            "block %u z %a..%a a %a (16-lane)\n", i, x->pix, x->block, x->z0, x->z1,
                                    x->c[3], y->pix, y->block, y->z0, y->z1, y->c[3]);
                            break;
                        }
                    }
                }
                if (!bad && (memcmp(ia.rgba8, ib.rgba8, (size_t)W * H * 4) ||
                             memcmp(ia.rgbaf, ib.rgbaf, (size_t)W * H * 4 * sizeof(float)))) {
                    fprintf(stderr, "  %s view %d tile size %d: images differ\n", sc[q].gen, v, ts);
                    bad = 1;
                }
                differ += bad, renders++;
                sink_free(&a, ntiles), sink_free(&b, ntiles);
                cvr_image_free(&ia), cvr_image_free(&ib);
            }
            free(tf);
        }
        cvr_blocks_free(&s);
    }
    printf("  walks: %d multi-block renders (%zu runs), the scalar and the 16-lane walk: %s\n", renders, nruns,
           differ ? "DIFFER" : "the same runs and bytes");
    TU_CHECK(differ == 0, "walks: %d multi-block renders differ between the scalar and the 16-lane walk", differ);
}

/* A multi-block image is the same for any thread count and tile size. */
static void check_determinism(const cam_def_t *cd)
{
    cvr_gen_opts_t go;
    cvr_gen_opts_init(&go);
    go.dims[0] = go.dims[1] = go.dims[2] = 14;
    go.blocks[0] = 3, go.blocks[2] = 2;
    cvr_blocks_t s;
    cvr_err_t err;
    TU_CHECK(cvr_generate_blocks("warped_box", &go, &s, &err) == 0 && s.n == 6, "warped_box 3x1x2: %s", err.msg);
    cvr_image_t a, b;
    cvr_render_stats_t st;
    render_set(&s, &cd->cam, 97, 61, 0.99, pool1, 16, &a, &st);
    const int tiles[3] = { 4, 23, 256 };
    for (int t = 0; t < 3; t++) {
        render_set(&s, &cd->cam, 97, 61, 0.99, pool2, tiles[t], &b, &st);
        TU_CHECK(!memcmp(a.rgbaf, b.rgbaf, 97 * 61 * 16) && !memcmp(a.rgba8, b.rgba8, 97 * 61 * 4),
                 "multi-block image differs between 1 thread / tile 16 and 2 threads / tile %d", tiles[t]);
        cvr_image_free(&b);
    }
    cvr_image_free(&a);
    cvr_blocks_free(&s);
}

/* ---- shading and surfaces on several blocks -------------------------------- */

/* Shaded with walls, a split grid renders as the unsplit one (the same
 * oracle as above).  The field is linear in physical space, so the
 * per-block gradients (one-sided at a block's faces, central inside) are
 * the unsplit grid's exactly; the walls are the grid's boundary faces, and
 * the split faces between blocks (shared: no walls) do not stop a ray.
 * Then "block": a wall on one block's face only is the unsplit grid's wall
 * over that block's cell range (cell ranges count in each block's own
 * indices). */
static void check_styled(const scene_t *sc, const cam_def_t *cams, int ncams, int W, int H)
{
    cvr_grid_t *g;
    cvr_err_t err;
    TU_CHECK(cvr_generate(sc->gen, &sc->go, &g, &err) == 0, "%s: generate", sc->tag);
    cvr_blocks_t one;
    cvr_blocks_wrap(&one, g);
    style = (struct style){ .field = 1, .shade = 1, .nsurf = 2 };
    style.surf[0] = (cvr_surface_t){ 4, { 0.9f, 0.8f, 0.2f }, { 0, 0 }, { INT32_MAX, INT32_MAX }, -1 };   /* kmin */
    style.surf[1] = (cvr_surface_t){ 1, { 0.3f, 0.9f, 0.4f }, { 0, 0 }, { INT32_MAX, INT32_MAX }, -1 };   /* imax */
    static const int32_t splits[4][3] = { { 1, 1, 3 }, { 2, 1, 1 }, { 2, 2, 2 }, { 1, 4, 1 } };
    static const char *const names[4] = { "k3", "i2", "2x2x2", "j4" };
    double wf = 0;
    int worst = 0;
    scene_t st = *sc;
    char tag[48];
    snprintf(tag, sizeof tag, "%s+shade+walls", sc->tag);
    st.tag = tag;
    for (int q = 0; q < 4; q++) {
        cvr_blocks_t set;
        TU_CHECK(cvr_blocks_split(g, splits[q], "split", &set, &err) == 0, "split %s", names[q]);
        for (int c = 0; c < ncams; c++) {
            const int w = compare(&st, names[q], splits[q], &one, &set, &cams[c], W, H, 0.99, &wf);
            if (w > worst) worst = w;
        }
        cvr_blocks_free(&set);
    }
    /* one block's wall: kmin of block 0 of an i2 split = kmin over its i cells */
    cvr_blocks_t set;
    TU_CHECK(cvr_blocks_split(g, (const int32_t[3]){ 2, 1, 1 }, "split", &set, &err) == 0, "split i2");
    const int cells0 = set.b[0]->dims[0] - 1;
    style = (struct style){ .field = 1, .shade = 0, .nsurf = 1 };
    style.surf[0] = (cvr_surface_t){ 4, { 0.9f, 0.8f, 0.2f }, { 0, 0 }, { cells0 - 1, INT32_MAX }, -1 };
    cvr_image_t a, b;
    cvr_render_stats_t sa;
    int ok = render_set(&one, &cams[0].cam, W, H, 0.99, pool2, 16, &a, &sa) == 0;
    style.surf[0].hi[0] = INT32_MAX, style.surf[0].block = 0;
    ok = ok && render_set(&set, &cams[0].cam, W, H, 0.99, pool2, 16, &b, &sa) == 0;
    int d = 0, walled = 0;
    for (size_t i = 0; ok && i < (size_t)W * H * 4; i++) {
        const int e = abs((int)a.rgba8[i] - (int)b.rgba8[i]);
        if (e > d) d = e;
    }
    /* the wall shows: the render without it differs */
    style.nsurf = 0;
    cvr_image_t c;
    ok = ok && render_set(&set, &cams[0].cam, W, H, 0.99, pool2, 16, &c, &sa) == 0;
    for (size_t i = 0; ok && i < (size_t)W * H * 4; i += 4) walled += memcmp(&b.rgba8[i], &c.rgba8[i], 4) != 0;
    printf("  %s: the wall of block 0 alone vs the unsplit grid's over i 0..%d: max 8-bit diff %d, %d pixels walled\n",
           sc->tag, cells0 - 1, d, walled);
    TU_CHECK(ok && d <= 1 && walled > W * H / 50, "%s: block 0's kmin wall (diff %d, %d walled pixels)", sc->tag, d,
             walled);
    if (ok) cvr_image_free(&a), cvr_image_free(&b), cvr_image_free(&c);
    cvr_blocks_free(&set);
    printf("%s: shaded, with walls, over the splits: max 8-bit diff %d, max float diff %.2e\n", tag, worst, wf);
    style = (struct style){ 0 };
    cvr_grid_destroy(g);
}

/* Which faces are shared: the split faces of a 3x2x1 split; two hand-made
 * blocks meeting with one's j reversed (orientation); no face of a lone box. */
static void check_shared_faces(void)
{
    cvr_gen_opts_t go;
    cvr_gen_opts_init(&go);
    go.dims[0] = 7, go.dims[1] = 5, go.dims[2] = 4;
    go.blocks[0] = 3, go.blocks[1] = 2;
    cvr_blocks_t s;
    cvr_err_t err;
    TU_CHECK(cvr_generate_blocks("warped_box", &go, &s, &err) == 0 && s.n == 6, "warped_box 3x2x1: %s", err.msg);
    uint8_t mask[CVR_MAX_BLOCKS];
    cvr_blocks_shared_faces(&s, mask);
    int good = 1;
    for (int b = 0; b < 6; b++) {
        const int bi = b % 3, bj = b / 3;
        const uint8_t want = (uint8_t)((bi > 0) << 0 | (bi < 2) << 1 | (bj > 0) << 2 | (bj < 1) << 3);
        good &= mask[b] == want;
    }
    TU_CHECK(good, "3x2x1 split: the split faces and only those are shared");
    cvr_blocks_free(&s);
    const int32_t d[3] = { 3, 3, 3 };
    cvr_grid_t *A, *B;
    cvr_grid_create(d, 0, NULL, 0, &A, NULL);
    cvr_grid_create(d, 0, NULL, 0, &B, NULL);
    for (int k = 0; k < 3; k++)
        for (int j = 0; j < 3; j++)
            for (int i = 0; i < 3; i++) {
                float *a = A->xyz + 3 * cvr_grid_index(A, i, j, k), *b = B->xyz + 3 * cvr_grid_index(B, i, j, k);
                a[0] = 0.5f * i, a[1] = 0.5f * j, a[2] = 0.5f * k;
                b[0] = 1.0f + 0.5f * i, b[1] = 1.0f - 0.5f * j, b[2] = 0.5f * k;
            }
    cvr_grid_update_bounds(A), cvr_grid_update_bounds(B);
    cvr_blocks_init(&s);
    cvr_blocks_add(&s, A, "a", NULL), cvr_blocks_add(&s, B, "b", NULL);
    cvr_blocks_shared_faces(&s, mask);
    TU_CHECK(mask[0] == 1 << 1 && mask[1] == 1 << 0, "A's imax is B's imin with j reversed (masks %#x %#x)", mask[0],
             mask[1]);
    B->xyz[3 * cvr_grid_index(B, 0, 2, 2)] += 1e-6f;   /* one vertex off: not shared */
    cvr_blocks_shared_faces(&s, mask);
    TU_CHECK(mask[0] == 0 && mask[1] == 0, "a face shared but for one vertex is not shared");
    cvr_blocks_free(&s);
}

/* Block b of s, taken out of it (s keeps a NULL there). */
static cvr_grid_t *take_block(cvr_blocks_t *s, int b)
{
    cvr_grid_t *g = s->b[b];
    s->b[b] = NULL;
    return g;
}

/* g split along i in two, the second half along j in two: an L of blocks
 * whose first block's imax meets two blocks (a face shared in parts).  With
 * drop_last, the third block is left out (the first's imax half shared). */
static void l_blocks(const cvr_grid_t *g, int drop_last, cvr_blocks_t *out)
{
    cvr_blocks_t ab, cd;
    cvr_err_t err;
    TU_CHECK(cvr_blocks_split(g, (const int32_t[3]){ 2, 1, 1 }, "split", &ab, &err) == 0 &&
                 cvr_blocks_split(ab.b[1], (const int32_t[3]){ 1, 2, 1 }, "split", &cd, &err) == 0,
             "L split: %s", err.msg);
    cvr_blocks_init(out);
    cvr_blocks_add(out, take_block(&ab, 0), "a", NULL);
    cvr_blocks_add(out, take_block(&cd, 0), "c", NULL);
    if (!drop_last) cvr_blocks_add(out, take_block(&cd, 1), "d", NULL);
    cvr_blocks_free(&ab);
    cvr_blocks_free(&cd);
}

static int part_is(const cvr_shared_t *sh, int f, int p, int u0, int v0, int u1, int v1)
{
    const cvr_face_part_t *q = &sh->part[f][p];
    return p < sh->nparts[f] && q->lo[0] == u0 && q->lo[1] == v0 && q->hi[0] == u1 && q->hi[1] == v1;
}

/* Faces shared in part (cvr_blocks_shared): an L of three blocks (every
 * cell of the first's imax is held, by two blocks: shared whole), the same
 * without its third block (half of that face: one part), a C-grid's wake
 * cut (two cells of a face held by two other cells of the same face), a
 * lone box (nothing); and a render of the L with walls on imax and kmin,
 * shaded, against the unsplit grid, off ties within 1/255: the first
 * block's imax, inside the volume, is no wall. */
static void check_shared_parts(const scene_t *sc, const cam_def_t *cams, int ncams, int W, int H)
{
    cvr_gen_opts_t go;
    cvr_gen_opts_init(&go);
    go.dims[0] = 7, go.dims[1] = 5, go.dims[2] = 4;
    cvr_grid_t *g;
    cvr_err_t err;
    TU_CHECK(cvr_generate("warped_box", &go, &g, &err) == 0, "warped_box 7x5x4");
    cvr_blocks_t s;
    cvr_shared_t sh[3];
    l_blocks(g, 0, &s);
    const int ci = s.b[0]->dims[0], cj = s.b[1]->dims[1];   /* vertices of a along i, of c along j */
    TU_CHECK(cvr_blocks_shared(&s, NULL, sh) == 0, "L: cvr_blocks_shared");
    printf("shared in part: L of blocks %dx5x4, %dx%dx4, %dx%dx4: whole %#x %#x %#x, parts %d %d %d\n", ci,
           s.b[1]->dims[0], cj, s.b[2]->dims[0], s.b[2]->dims[1], sh[0].whole, sh[1].whole, sh[2].whole,
           sh[0].nparts[1], sh[1].nparts[0], sh[2].nparts[0]);
    TU_CHECK(sh[0].whole == 1 << 1 && sh[1].whole == (1 << 0 | 1 << 3) && sh[2].whole == (1 << 0 | 1 << 2),
             "L: a's imax held by c and d together, c's imin and jmax, d's imin and jmin (whole %#x %#x %#x)",
             sh[0].whole, sh[1].whole, sh[2].whole);
    uint8_t mask[3];
    cvr_blocks_shared_faces(&s, mask);
    TU_CHECK(mask[0] == 0 && mask[1] == 1 << 3 && mask[2] == 1 << 2,
             "L: held whole by one face: only c's jmax and d's jmin (%#x %#x %#x)", mask[0], mask[1], mask[2]);
    const uint8_t want[3] = { 1 << 1, 0, 0 };
    TU_CHECK(cvr_blocks_shared(&s, want, sh) == 0 && sh[0].whole == 1 << 1 && sh[1].whole == 1 << 3 &&
                 sh[2].whole == 1 << 2,
             "L, parts wanted on a's imax only: found there, elsewhere whole faces only (%#x %#x %#x)",
             sh[0].whole, sh[1].whole, sh[2].whole);
    cvr_blocks_free(&s);
    l_blocks(g, 1, &s);
    TU_CHECK(cvr_blocks_shared(&s, NULL, sh) == 0 && sh[0].whole == 0 && sh[0].nparts[1] == 1 &&
                 part_is(&sh[0], 1, 0, 0, 0, cj - 2, 2) && sh[1].whole == 1 << 0,
             "half of a's imax (j cells 0..%d, k 0..2) held by c: whole %#x, %d parts, first %d..%d x %d..%d",
             cj - 2, sh[0].whole, sh[0].nparts[1], sh[0].part[1][0].lo[0], sh[0].part[1][0].hi[0],
             sh[0].part[1][0].lo[1], sh[0].part[1][0].hi[1]);
    cvr_blocks_free(&s);
    /* a C-grid's wake: along jmin, vertices 5 and 6 are vertices 1 and 0 */
    cvr_grid_t *c;
    cvr_grid_create((const int32_t[3]){ 7, 3, 2 }, 0, NULL, 0, &c, NULL);
    for (int k = 0; k < 2; k++)
        for (int j = 0; j < 3; j++)
            for (int i = 0; i < 7; i++) {
                float *p = c->xyz + 3 * cvr_grid_index(c, i, j, k);
                const int ii = j == 0 && i >= 5 ? 6 - i : i;
                p[0] = 0.5f * ii, p[1] = 0.5f * j, p[2] = (float)k;
            }
    cvr_grid_update_bounds(c);
    cvr_blocks_t one;
    cvr_blocks_wrap(&one, c);
    TU_CHECK(cvr_blocks_shared(&one, NULL, sh) == 0 && sh[0].whole == 0 && sh[0].nparts[2] == 2 &&
                 part_is(&sh[0], 2, 0, 0, 0, 0, 0) && part_is(&sh[0], 2, 1, 5, 0, 5, 0),
             "C-grid wake: jmin cells 0 and 5 held by each other (whole %#x, %d parts)", sh[0].whole,
             sh[0].nparts[2]);
    cvr_grid_destroy(c);
    cvr_blocks_wrap(&one, g);
    TU_CHECK(cvr_blocks_shared(&one, NULL, sh) == 0 && sh[0].whole == 0 &&
                 !(sh[0].nparts[0] | sh[0].nparts[1] | sh[0].nparts[2] | sh[0].nparts[3] | sh[0].nparts[4] |
                   sh[0].nparts[5]),
             "a lone box shares nothing");
    cvr_grid_destroy(g);

    /* the L rendered with walls against the unsplit grid */
    TU_CHECK(cvr_generate(sc->gen, &sc->go, &g, &err) == 0, "%s: generate", sc->tag);
    cvr_blocks_wrap(&one, g);
    l_blocks(g, 0, &s);
    /* ties: the split faces of a 2 x 2 x 1 split hold the L's (and more) */
    double wf = 0;
    char tag[48];
    const int worst = walls_compare(sc, tag, "L", (const int32_t[3]){ 2, 2, 1 }, &one, &s, cams, ncams, W, H, &wf);
    printf("%s: an L of blocks, walls on imax and kmin: max 8-bit diff %d, max float diff %.2e\n", tag, worst, wf);
    style = (struct style){ 0 };
    cvr_blocks_free(&s);
    cvr_grid_destroy(g);
}

/* g's first half along i whole, then the even ones of its second half cut
 * along j in 9 (a 2 x 9 split's blocks 1, 5, 9, 13, 17): a comb whose first
 * block's imax meets 5 blocks, with gaps between them, more than
 * CVR_FACE_PARTS rectangles of shared cells.  oracle: the same volume with
 * the first half in its 9 j blocks too, every face held whole or not at
 * all (no parts). */
static void comb_blocks(const cvr_grid_t *g, cvr_blocks_t *comb, cvr_blocks_t *oracle)
{
    cvr_blocks_t half, s1, s2;
    cvr_err_t err;
    TU_CHECK(cvr_blocks_split(g, (const int32_t[3]){ 2, 1, 1 }, "split", &half, &err) == 0 &&
                 cvr_blocks_split(g, (const int32_t[3]){ 2, 9, 1 }, "split", &s1, &err) == 0 &&
                 cvr_blocks_split(g, (const int32_t[3]){ 2, 9, 1 }, "split", &s2, &err) == 0,
             "comb split: %s", err.msg);
    cvr_blocks_init(comb);
    cvr_blocks_init(oracle);
    cvr_blocks_add(comb, take_block(&half, 0), "a", NULL);
    for (int p = 0; p < 9; p++) cvr_blocks_add(oracle, take_block(&s2, 2 * p), "a", NULL);
    for (int p = 0; p < 9; p += 2) {
        cvr_blocks_add(comb, take_block(&s1, 2 * p + 1), "tooth", NULL);
        cvr_blocks_add(oracle, take_block(&s2, 2 * p + 1), "tooth", NULL);
    }
    cvr_blocks_free(&half);
    cvr_blocks_free(&s1);
    cvr_blocks_free(&s2);
}

/* Every cell of every face answers alike in a and b. */
static int same_answers(const cvr_blocks_t *s, const cvr_shared_t *a, const cvr_shared_t *b)
{
    for (int k = 0; k < s->n; k++)
        for (int f = 0; f < 6; f++) {
            const int ax = f >> 1, u = ax == 0 ? 1 : 0, v = ax == 2 ? 1 : 2;
            for (int y = 0; y + 1 < s->b[k]->dims[v]; y++)
                for (int x = 0; x + 1 < s->b[k]->dims[u]; x++)
                    if (cvr_shared_at(&a[k], f, x, y) != cvr_shared_at(&b[k], f, x, y)) return 0;
        }
    return 1;
}

/* A face meeting 5 blocks (a patched interface, the comb above): every
 * cell of its first block's imax is shared exactly where a tooth holds it
 * (rectangles beyond CVR_FACE_PARTS: the rest bits); the shared cells as
 * bytes and back (cvr_shared_pack / unpack) answer alike, and a damaged
 * message is refused; rendered with walls on imax and kmin, shaded, the
 * comb is the oracle's image (off ties within 1/255): no wall inside the
 * volume. */
static void check_patched(const scene_t *sc, const cam_def_t *cams, int ncams, int W, int H)
{
    cvr_gen_opts_t go = sc->go;
    go.dims[0] = 13, go.dims[1] = 19, go.dims[2] = 6;   /* j: 18 cells, 9 blocks of 2 */
    cvr_grid_t *g;
    cvr_err_t err;
    TU_CHECK(cvr_generate(sc->gen, &go, &g, &err) == 0, "%s 13x19x6", sc->gen);
    cvr_blocks_t comb, oracle;
    comb_blocks(g, &comb, &oracle);
    cvr_shared_t sh[6];
    TU_CHECK(cvr_blocks_shared(&comb, NULL, sh) == 0, "comb: cvr_blocks_shared");
    int wrong = 0, shared = 0;
    for (int v = 0; v < 5; v++)
        for (int u = 0; u < 18; u++) {
            const int want = (u / 2) % 2 == 0, got = cvr_shared_at(&sh[0], 1, u, v);
            wrong += want != got, shared += got;
        }
    int teeth = 1;
    for (int t = 1; t < 6; t++) teeth &= sh[t].whole == 1 << 0 && !sh[t].rest[0];
    printf("patched: a's imax meets 5 blocks: %d of 90 cells shared (%d parts, rest bits %s), %d wrong\n", shared,
           sh[0].nparts[1], sh[0].rest[1] ? "yes" : "no", wrong);
    TU_CHECK(wrong == 0 && !(sh[0].whole >> 1 & 1) && teeth,
             "comb: a's imax shared exactly where the 5 teeth hold it (%d of 90 cells wrong), each tooth's imin whole",
             wrong);
    /* as bytes: the same answers; damaged bytes refused, out untouched */
    int32_t dims[6][3];
    for (int b = 0; b < comb.n; b++) memcpy(dims[b], comb.b[b]->dims, sizeof dims[b]);
    const size_t len = cvr_shared_packed_size(sh, comb.n, (const int32_t(*)[3])dims);
    uint8_t *buf = malloc(len + 1);
    cvr_shared_pack(sh, comb.n, (const int32_t(*)[3])dims, buf);
    cvr_shared_t back[6];
    TU_CHECK(len <= cvr_shared_packed_max(comb.n, (const int32_t(*)[3])dims) &&
                 cvr_shared_unpack(buf, len, comb.n, (const int32_t(*)[3])dims, back) == 0 &&
                 same_answers(&comb, sh, back),
             "comb: packed (%zu bytes) and unpacked, the same answers on every face cell", len);
    memset(back, 0x5a, sizeof back);
    int refused = cvr_shared_unpack(buf, len - 1, comb.n, (const int32_t(*)[3])dims, back) == CVR_EINVAL;
    buf[len] = 0;
    refused += cvr_shared_unpack(buf, len + 1, comb.n, (const int32_t(*)[3])dims, back) == CVR_EINVAL;
    int32_t small[6][3];
    memcpy(small, dims, sizeof small);
    small[0][1] = 10;   /* a's rest bits are longer than such a block's face */
    refused += cvr_shared_unpack(buf, len, comb.n, (const int32_t(*)[3])small, back) == CVR_EINVAL;
    buf[2 + 1] = CVR_FACE_PARTS + 1;   /* nparts of a's imax */
    refused += cvr_shared_unpack(buf, len, comb.n, (const int32_t(*)[3])dims, back) == CVR_EINVAL;
    cvr_shared_pack(sh, comb.n, (const int32_t(*)[3])dims, buf);
    int32_t hi = 18;   /* a's first imax part ends beyond its 18 j cells */
    memcpy(buf + 8 + 8, &hi, sizeof hi);
    refused += cvr_shared_unpack(buf, len, comb.n, (const int32_t(*)[3])dims, back) == CVR_EINVAL;
    cvr_shared_pack(sh, comb.n, (const int32_t(*)[3])dims, buf);
    buf[0] |= 1 << 1;   /* a's imax whole and with parts */
    refused += cvr_shared_unpack(buf, len, comb.n, (const int32_t(*)[3])dims, back) == CVR_EINVAL;
    const uint8_t *raw = (const uint8_t *)back;
    int untouched = 1;
    for (size_t i = 0; i < sizeof back; i++) untouched &= raw[i] == 0x5a;
    TU_CHECK(refused == 6 && untouched, "comb: %d of 6 damaged messages refused, out untouched: %d", refused,
             untouched);
    free(buf);
    cvr_shared_free(sh, comb.n);

    /* rendered against the oracle; ties: a's imax and the oracle's j splits */
    split_tris_t ties = { 0 };
    add_face_tris(&ties, comb.b[0], 0);
    for (int p = 0; p < 8; p++) add_face_tris(&ties, oracle.b[p], 1);
    given_ties = &ties;
    double wf = 0;
    char tag[48];
    const int worst =
        walls_compare(sc, tag, "comb", (const int32_t[3]){ 1, 1, 1 }, &oracle, &comb, cams, ncams, W, H, &wf);
    printf("%s: a face meeting 5 blocks, walls on imax and kmin: max 8-bit diff %d, max float diff %.2e\n", tag, worst,
           wf);
    given_ties = NULL;
    free(ties.t);
    style = (struct style){ 0 };
    cvr_blocks_free(&comb);
    cvr_blocks_free(&oracle);
    cvr_grid_destroy(g);
}

/* ---- sets: assembly, splitting, sorting --------------------------------------- */

static void check_sets(void)
{
    cvr_err_t err;
    const char *ab[2] = { "a", "b" }, *ba[2] = { "b", "a" }, *ac[2] = { "a", "c" };
    const int32_t d[3] = { 3, 4, 5 };
    cvr_grid_t *g1, *g2, *g3;
    cvr_grid_create(d, 2, ab, 0, &g1, NULL);
    cvr_grid_create(d, 2, ba, 0, &g2, NULL);
    cvr_grid_create(d, 2, ac, 0, &g3, NULL);
    g2->fields[0].values[0] = 7.0f;   /* field "b" of block 1 */
    cvr_grid_update_ranges(g2);
    cvr_blocks_t s;
    cvr_blocks_init(&s);
    TU_CHECK(cvr_blocks_add(&s, g1, "blocks[0]", &err) == 0, "first block");
    TU_CHECK(cvr_blocks_add(&s, g2, "blocks[1]", &err) == 0, "same fields in another order: %s", err.msg);
    TU_CHECK(s.n == 2 && !strcmp(s.b[1]->fields[0].name, "a") && s.b[1]->fields[1].values[0] == 7.0f,
             "block 1's fields are put in block 0's order");
    TU_CHECK(s.ranges[1][1] == 7.0f && s.ranges[0][1] == 0.0f, "union ranges per field");
    TU_CHECK(cvr_blocks_add(&s, g3, "blocks[2]", &err) == CVR_EINVAL && !strcmp(err.field, "blocks[2]") &&
                 strstr(err.msg, "a, c") && s.n == 2,
             "different field sets are refused, naming the block: %s", err.msg);
    TU_CHECK(cvr_blocks_vertices(&s) == 120, "vertices of all blocks");
    cvr_blocks_free(&s);

    cvr_grid_t *g;
    cvr_gen_opts_t go;
    cvr_gen_opts_init(&go);
    go.dims[0] = 9, go.dims[1] = 5, go.dims[2] = 4, go.hole = 1;
    cvr_generate("warped_box", &go, &g, NULL);
    const int32_t p[3] = { 3, 2, 1 };
    TU_CHECK(cvr_blocks_split(g, p, "split", &s, &err) == 0 && s.n == 6, "3x2x1 split: %s", err.msg);
    /* i: 8 cells in 3 parts: 3 3 2 cells, vertex layers 0..3, 3..6, 6..8 */
    TU_CHECK(s.b[0]->dims[0] == 4 && s.b[1]->dims[0] == 4 && s.b[2]->dims[0] == 3 && s.b[0]->dims[1] == 3 &&
                 s.b[3]->dims[1] == 3 && s.b[5]->dims[2] == 4,
             "block dims share the cells out, faces duplicated");
    int same = 1;
    for (int k = 0; k < 4; k++)
        for (int j = 0; j < 3; j++)
            for (int i = 0; i < 3; i++) {   /* block 5 = (bi 2, bj 1): vertices i 6..8, j 2..4 */
                int64_t vb = cvr_grid_index(s.b[5], i, j, k), vg = cvr_grid_index(g, 6 + i, 2 + j, k);
                same &= !memcmp(s.b[5]->xyz + 3 * vb, g->xyz + 3 * vg, 12) &&
                        s.b[5]->fields[0].values[vb] == g->fields[0].values[vg] && s.b[5]->blank[vb] == g->blank[vg];
            }
    TU_CHECK(same, "block 5 holds the grid's vertices, fields and IBLANK exactly");
    TU_CHECK(!memcmp(s.bounds, g->bounds, sizeof s.bounds), "union bounds are the grid's");
    cvr_blocks_free(&s);
    const int32_t bad[3] = { 9, 1, 1 }, many[3] = { 8, 4, 3 };
    TU_CHECK(cvr_blocks_split(g, bad, "generator.blocks", &s, &err) == CVR_EINVAL && s.n == 0 &&
                 !strcmp(err.field, "generator.blocks"),
             "more blocks than cells along i: %s", err.msg);
    cvr_generate("warped_box", NULL, &g3, NULL);
    TU_CHECK(cvr_blocks_split(g3, (const int32_t[3]){ 8, 8, 8 }, "b", &s, &err) == CVR_ELIMIT && strstr(err.msg, "max_blocks"),
             "512 blocks exceed max_blocks: %s", err.msg);
    (void)many;
    cvr_grid_destroy(g3);
    cvr_grid_destroy(g);
}

static void check_sort(void)
{
    /* pixel 1: block 2 at z 5, block 0 at z 1 and 3; pixel 0: two blocks tied at z 2 */
    const cvr_run_t in[5] = { { 5, 6, { 0 }, 2, 1 }, { 2, 3, { 0 }, 1, 0 }, { 1, 2, { 0 }, 0, 1 },
                              { 3, 4, { 0 }, 0, 1 }, { 2, 2.5f, { 0 }, 0, 0 } };
    cvr_run_t out[5];
    uint32_t st[3];
    cvr_runs_sort(in, 5, 2, out, st);
    TU_CHECK(st[0] == 0 && st[1] == 2 && st[2] == 5, "pixel ranges");
    TU_CHECK(out[0].block == 0 && out[1].block == 1 && out[2].z0 == 1 && out[3].z0 == 3 && out[4].z0 == 5,
             "sorted by pixel, depth, block");
    /* front to back: a half-opaque red run in front of an opaque blue one */
    cvr_run_t m[2] = { { 0, 1, { 0.5f, 0, 0, 0.5f }, 0, 0 }, { 1, 2, { 0, 0, 1, 1 }, 1, 0 } };
    uint32_t ms[2] = { 0, 2 };
    float acc[4] = { 0, 0, 0, 1 };
    cvr_runs_merge(m, ms, 1, 0.0f, acc);
    TU_CHECK(acc[0] == 0.5f && acc[2] == 0.5f && acc[3] == 0.0f, "merge: C += T c, T *= 1 - a");
    float acc2[4] = { 0, 0, 0, 1 };
    cvr_runs_merge(m, ms, 1, 0.6f, acc2);
    TU_CHECK(acc2[0] == 0.5f && acc2[2] == 0.0f && acc2[3] == 0.5f, "merge stops once T <= 1 - early termination");
}

int main(void)
{
    cvr_err_t err;
    if (cvr_pool_create(1, &pool1, &err) || cvr_pool_create(2, &pool2, &err)) {
        fprintf(stderr, "pool: %s\n", err.msg);
        return 1;
    }
    const int W = 120, H = 100;
    scene_t wb = { "warped_box", "warped_box" }, cb = { "concave_box", "concave_box" }, an = { "annulus", "annulus" };
    cvr_gen_opts_init(&wb.go), cvr_gen_opts_init(&cb.go), cvr_gen_opts_init(&an.go);
    wb.go.dims[0] = wb.go.dims[1] = wb.go.dims[2] = 16;
    cb.go.dims[0] = cb.go.dims[1] = cb.go.dims[2] = 12;
    /* Concave cells (non-planar, bent faces) but no two cells overlapping:
     * at the generator's default 0.35 some neighbours overlap, the volume
     * is covered twice there, and blocks cannot all be "the" grid. */
    cb.go.amplitude = 0.25;
    cam_def_t box_cams[4], ann_cams[4];
    const scene_t *scenes[3] = { &wb, &cb, &an };
    for (int s = 0; s < 3; s++) {
        cvr_grid_t *g;
        cvr_generate(scenes[s]->gen, &scenes[s]->go, &g, NULL);
        cam_def_t *cd = s < 2 ? box_cams : ann_cams;
        double asp = (double)W / H;
        cvr_camera_init(&cd[0].cam), cd[0].tag = "orbit";
        cvr_camera_reset(&cd[0].cam, g->bounds, asp);
        cvr_camera_azimuth(&cd[0].cam, 30), cvr_camera_elevation(&cd[0].cam, 20);
        cvr_camera_init(&cd[1].cam), cd[1].tag = "steep";
        cvr_camera_reset(&cd[1].cam, g->bounds, asp);
        cvr_camera_azimuth(&cd[1].cam, -70), cvr_camera_elevation(&cd[1].cam, 55), cvr_camera_zoom(&cd[1].cam, 1.4);
        cvr_camera_init(&cd[2].cam), cd[2].tag = "parallel";
        cd[2].cam.parallel = 1;
        cvr_camera_reset(&cd[2].cam, g->bounds, asp);
        cvr_camera_azimuth(&cd[2].cam, 115), cvr_camera_elevation(&cd[2].cam, -25);
        cd[3].tag = "inside";
        if (s < 2) tu_cam(&cd[3].cam, 0.37, 0.43, 0.41, 0.9, 0.7, 0.95, 0, 0, 1, 75, 0, 1);
        else tu_cam(&cd[3].cam, 0.72 * cos(0.3), 0.72 * sin(0.3), 0.23, 0.1, 0.8, 0.26, 0, 0, 1, 80, 0, 1);
        cvr_grid_destroy(g);
    }
    check_scene(&wb, box_cams, 4, W, H);
    check_scene(&cb, box_cams, 4, W, H);
    check_scene(&an, ann_cams, 4, W, H);
    scene_t ho = { "holed", "warped_box" };
    cvr_gen_opts_init(&ho.go);
    ho.go.dims[0] = ho.go.dims[1] = ho.go.dims[2] = 13, ho.go.hole = 1;
    check_scene(&ho, box_cams, 4, W, H);
    check_styled(&wb, box_cams, 4, W, H);
    check_styled(&an, ann_cams, 4, W, H);
    check_shared_faces();
    check_shared_parts(&wb, box_cams, 4, W, H);
    check_patched(&wb, box_cams, 4, W, H);
    check_apart(W, H, &ann_cams[0]);
    check_apart(W, H, &ann_cams[3]);
    check_determinism(&box_cams[3]);
    check_walks(box_cams, ann_cams);
    check_sets();
    check_sort();
    check_pixels_out();
    cvr_pool_destroy(pool1);
    cvr_pool_destroy(pool2);
    return tu_summary("test_blocks");
}
