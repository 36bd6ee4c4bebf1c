/* test_cancel.c - the work one render may ask for, and how soon a cancelled
 * render lets go of its workers, on the single-block path and on the
 * multi-block path (per-block runs, merged): the unit cube whole and split
 * into 4 blocks along the view axis, so every ray crosses every block.
 *
 *   limit    sample_distance below the grid's bounding-box diagonal /
 *            CVR_MAX_SAMPLES_PER_RAY is CVR_ELIMIT naming sample_distance
 *            (1e-30, just below); for blocks the diagonal is the union's:
 *            a value the blocks' own diagonals would allow is refused; just
 *            above renders.
 *   cancel   a render of one costly tile (sampled at the limit, no early
 *            termination, its cost D >= 300 ms measured first) is cancelled
 *            from inside its tile, at the first segment of its first pixel:
 *            it must return CVR_ECANCELED within D / 4 (a running tile used
 *            to finish first: about D).
 * The cancel is set by the tile itself, so nothing depends on when the
 * threads are scheduled.  One line per failure, exit 1.
 */
#include "testutil.h"

#include <stdatomic.h>

#include "blocks.h"
#include "cvr_clock.h"
#include "cvr_limits.h"

typedef struct cancel_at {
    atomic_int flag;
    double     t_set;   /* ms, when the first segment set the flag */
} cancel_at_t;

static void cancel_on_segment(void *arg, double z0, double z1, double s0, double s1)
{
    (void)z0, (void)z1, (void)s0, (void)s1;
    cancel_at_t *c = arg;
    if (!atomic_load(&c->flag)) {
        c->t_set = cvr_now_ms();
        atomic_store(&c->flag, 1);
    }
}

static double diagonal(const float b[6])
{
    double d2 = 0;
    for (int a = 0; a < 3; a++) d2 += ((double)b[2 * a + 1] - b[2 * a]) * ((double)b[2 * a + 1] - b[2 * a]);
    return sqrt(d2);
}

/* One tile of S x S pixels looking down the z axis (parallel, the view
 * inside the cube's face: every ray through the whole depth). */
static void costly_opts(cvr_render_opts_t *o, const cvr_tf_t *tf, int S, double sd)
{
    cvr_render_opts_init(o);
    o->width = o->height = o->tile_size = S;
    o->tf = tf, o->field = 0, o->max_workers = 1;
    o->early_termination = 1.0, o->sample_distance = sd;
    tu_cam(&o->camera, 0.5, 0.5, 3.0, 0.5, 0.5, 0.5, 0, 1, 0, 30.0, 1, 0.45);
}

static void run(cvr_pool_t *pool, const int32_t parts[3])
{
    cvr_gen_opts_t go;
    cvr_gen_opts_init(&go);
    memcpy(go.blocks, parts, sizeof go.blocks);
    cvr_blocks_t s;
    cvr_err_t err;
    if (cvr_generate_blocks("box", &go, &s, &err)) {
        TU_CHECK(0, "box %dx%dx%d: %s", parts[0], parts[1], parts[2], err.msg);
        return;
    }
    const char *tag = s.n > 1 ? "4 blocks" : "1 block";
    cvr_tf_t tf;
    tu_const_tf(&tf, 0.02, 1.0);   /* faint: no ray gets opaque */
    const double lim = diagonal(s.bounds) / CVR_MAX_SAMPLES_PER_RAY;
    cvr_render_opts_t o;
    cvr_image_t im = { 0 };
    cvr_render_stats_t st;

    /* ---- limit ---------------------------------------------------------- */
    double refused[3] = { 1e-30, 0.99 * lim, 0 };
    int nref = 2;
    if (s.n > 1) {
        double own = 0;   /* the largest block diagonal: below the union's */
        for (int b = 0; b < s.n; b++) own = fmax(own, diagonal(s.b[b]->bounds));
        TU_CHECK(own < 0.95 * diagonal(s.bounds), "%s: block diagonal %g vs %g", tag, own, diagonal(s.bounds));
        refused[nref++] = 0.5 * (own + diagonal(s.bounds)) / CVR_MAX_SAMPLES_PER_RAY;
    }
    for (int i = 0; i < nref; i++) {
        costly_opts(&o, &tf, 8, refused[i]);
        int rc = cvr_render_blocks(pool, &s, &o, &im, &st, &err);
        TU_CHECK(rc == CVR_ELIMIT && !strcmp(err.field, "sample_distance"), "%s: sample_distance %g: %d %s", tag,
                 refused[i], rc, rc ? err.msg : "rendered");
        if (!rc) cvr_image_free(&im);
    }
    costly_opts(&o, &tf, 8, 1.01 * lim);
    int rc = cvr_render_blocks(pool, &s, &o, &im, &st, &err);
    TU_CHECK(rc == 0, "%s: sample_distance at the limit: %d %s", tag, rc, rc ? err.msg : "");
    if (!rc) cvr_image_free(&im);

    /* ---- the cost D of one costly tile ----------------------------------- */
    int S = 16;
    double D = 0;
    for (;; S *= 2) {
        costly_opts(&o, &tf, S, 1.01 * lim);
        const double t0 = cvr_now_ms();
        rc = cvr_render_blocks(pool, &s, &o, &im, &st, &err);
        D = cvr_now_ms() - t0;
        TU_CHECK(rc == 0, "%s: calibration %d: %d %s", tag, S, rc, rc ? err.msg : "");
        if (!rc) cvr_image_free(&im);
        if (rc || D >= 300 || S == 256) break;
    }

    /* ---- cancelled from inside the running tile -------------------------- */
    cancel_at_t c = { .t_set = 0 };
    atomic_init(&c.flag, 0);
    costly_opts(&o, &tf, S, 1.01 * lim);
    o.cancel = &c.flag;
    o.trace_x = o.trace_y = 0;
    o.on_segment = cancel_on_segment, o.on_segment_arg = &c;
    const double t0 = cvr_now_ms();
    rc = cvr_render_blocks(pool, &s, &o, &im, &st, &err);
    const double t1 = cvr_now_ms();
    if (!rc) cvr_image_free(&im);
    const int set = atomic_load(&c.flag);
    printf("%s: one %dx%d tile %.0f ms; cancelled %.0f ms into it, returned %.1f ms later\n", tag, S, S, D,
           set ? c.t_set - t0 : -1.0, set ? t1 - c.t_set : -1.0);
    TU_CHECK(set, "%s: the traced pixel gave no segment", tag);
    TU_CHECK(rc == CVR_ECANCELED, "%s: cancelled render returned %d", tag, rc);
    TU_CHECK(set && t1 - c.t_set < D / 4, "%s: the cancelled tile ran on %.0f ms (the whole tile: %.0f ms)", tag,
             t1 - c.t_set, D);
    cvr_blocks_free(&s);
}

int main(void)
{
    cvr_pool_t *pool;
    cvr_err_t err;
    if (cvr_pool_create(2, &pool, &err)) {
        fprintf(stderr, "FAIL pool: %s\n", err.msg);
        return 1;
    }
    run(pool, (const int32_t[3]){ 1, 1, 1 });
    run(pool, (const int32_t[3]){ 1, 1, 4 });
    cvr_pool_destroy(pool);
    return tu_summary("cancel");
}
