/* render.c - one render as three batches of jobs on the pool:
 *
 *   project (vertex ranges) -> bin (slices of grid planes) -> tiles
 *
 * A tile job builds its pixels' entry buckets, casts their rays and
 * composites them, all in the worker's scratch; nothing in a tile depends
 * on another tile or on the tile size, so images are bitwise identical for
 * any thread count and tile size.  The only memory of the render itself is
 * the projected vertices (16 bytes per vertex) and the bin lists; tile
 * scratch belongs to the worker and is reused (no allocation per ray or,
 * in steady state, per tile).
 *
 * Several blocks: one render context per block (its vertices, bins and
 * strides; the view, transfer function and image shared), the projection
 * and bin jobs of all blocks in one batch each, and a tile job that casts
 * every block's rays of the tile in turn, collecting runs (runs.h), then
 * sorts and merges them per pixel.  One block takes the path it always
 * took: the same jobs, the same bits.
 */
#include "render.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "bucket.h"
#include "clip.h"
#include "compose.h"
#include "gradient.h"
#include "rctx.h"
#include "traverse.h"

/* Segments per ray lane before a flush: 4096 x 24 bytes = 96 KB a lane.
 * Why not more: a flush composites and changes no bit (compose.c), a ray
 * of a 256^3 grid crosses some 800 cells, and a worker's buffers then stay
 * in its L2; 32768 a lane (1.5 MB a worker) was memory of every render
 * that only the longest rays ever filled. */
#define SEG_CAP (1 << 12)
#define FACES_PER_ITEM 1024

void cvr_render_opts_init(cvr_render_opts_t *o)
{
    memset(o, 0, sizeof *o);
    o->width = o->height = CVR_DEFAULT_IMAGE_SIDE;
    cvr_camera_init(&o->camera);
    o->early_termination = CVR_EARLY_TERMINATION_DEFAULT;
    o->tile_size = CVR_TILE_SIZE_DEFAULT;
    o->trace_x = o->trace_y = -1;
    o->shading = (cvr_shading_t){ 0, 0.1, 0.7, 0.2, 10.0 };
}

/* ---- worker scratch ------------------------------------------------------ */
static void scratch_free(void *p)
{
    cvr_wscratch_t *ws = p;
    if (!ws) return;
    free(ws->ent);
    free(ws->sorted);
    free(ws->pix_start);
    free(ws->seg);
    free(ws->acc);
    free(ws->runs);
    free(ws->runs_sorted);
    free(ws->clip);
    free(ws);
}

static cvr_wscratch_t *scratch_get(cvr_pool_t *pool, int worker, int npix)
{
    cvr_pool_slot_t *sl = cvr_pool_worker_slot(pool, worker, CVR_POOL_SLOT_RENDER);
    cvr_wscratch_t *ws = sl->ptr;
    if (!ws) {
        ws = calloc(1, sizeof *ws);
        if (!ws) return NULL;
        ws->seg = malloc((size_t)CVR_LANES * SEG_CAP * sizeof *ws->seg);
        if (!ws->seg) {
            free(ws);
            return NULL;
        }
        ws->seg_cap = SEG_CAP;
        ws->bytes = sizeof *ws + (size_t)CVR_LANES * SEG_CAP * sizeof *ws->seg;
        sl->ptr = ws;
        sl->free_fn = scratch_free;
    }
    if (ws->pix_cap < npix) {
        uint32_t *ps = realloc(ws->pix_start, ((size_t)npix + 2) * sizeof *ps);   /* (cvr_tile_buckets) */
        if (ps) ws->pix_start = ps;
        float *acc = realloc(ws->acc, (size_t)npix * 4 * sizeof *acc);
        if (acc) ws->acc = acc;
        if (!ps || !acc) return NULL;
        ws->bytes += (size_t)(npix - ws->pix_cap) * (sizeof *ps + 4 * sizeof *acc);
        ws->pix_cap = npix;
    }
    return ws;
}

/* ---- the render: per-block contexts and their jobs ------------------------ */
typedef struct proj_job {
    int     block;
    int64_t first, count;
} proj_job_t;

typedef struct render {
    cvr_rctx_t   *rc;        /* one per block */
    int           nb;
    proj_job_t   *pj;
    int64_t      *behind;    /* per projection job: vertices behind the near plane */
    int           npj;
    int          *bin_block; /* per bin job of the batch: its block and its job there */
    int          *bin_local;
    int           nbin;
    const cvr_render_opts_t *o;
    /* opts->on_rows: per row of tiles, its tiles finished (a worker adds
     * one, releasing the tile's pixels); who hands rows on now (rows_busy,
     * a try-lock), the first row not yet handed on, and whether on_rows
     * asked for no more (both written only under rows_busy). */
    atomic_int   *row_tiles;
    atomic_int    rows_busy, row_next, rows_stop;
} render_t;

static void project_job(void *ctx, int job, int worker)
{
    render_t *R = ctx;
    const proj_job_t *pj = &R->pj[job];
    cvr_rctx_t *rc = &R->rc[pj->block];
    double t0 = cvr_now_ms();
    const float *field = rc->o->field >= 0 ? rc->g->fields[rc->o->field].values : NULL;
    R->behind[job] = cvr_project_range(&rc->view, rc->g, field, pj->first, pj->count, rc->pv);
    rc->wst[worker].t_entry += cvr_now_ms() - t0;
}

static void grad_job(void *ctx, int job, int worker)
{
    render_t *R = ctx;
    const proj_job_t *pj = &R->pj[job];
    cvr_rctx_t *rc = &R->rc[pj->block];
    double t0 = cvr_now_ms();
    cvr_gradient_range(rc->g, rc->g->fields[rc->o->field].values, pj->first, pj->count, rc->grad);
    rc->wst[worker].t_entry += cvr_now_ms() - t0;
}

static void bin_job(void *ctx, int job, int worker)
{
    render_t *R = ctx;
    cvr_bin_job(&R->rc[R->bin_block[job]], R->bin_local[job], worker);
}

/* ---- rows handed on as they are finished (opts->on_rows) ---------------- */
/* Is the first row not yet handed on finished (all its tiles)? */
static int row_ready(render_t *R)
{
    const cvr_rctx_t *rc = &R->rc[0];
    const int r = atomic_load(&R->row_next);
    return r < rc->ty && !atomic_load(&R->rows_stop) && atomic_load(&R->row_tiles[r]) == rc->tx;
}

/* Hands every row of tiles whose tiles are all finished to opts->on_rows,
 * in order, unless another thread is doing so (it then takes these rows
 * too: whoever lets go of rows_busy looks again).  Called by the worker
 * that finished a row's last tile, and by the render once the tiles are
 * done.  Why on the workers rather than on the waiting caller's thread: the
 * caller woken for each row was a third thread on the workers' cores; it
 * got the CPU late, and at the end of a Blunt Fin frame 4-6 of its 16 rows
 * of tiles were still to encode, after the last tile. */
static void rows_ready(render_t *R)
{
    const cvr_rctx_t *rc = &R->rc[0];
    while (row_ready(R)) {
        if (atomic_exchange(&R->rows_busy, 1)) return;   /* the holder looks again when it lets go */
        while (row_ready(R)) {
            const int r = atomic_load_explicit(&R->row_next, memory_order_relaxed);
            const int y0 = r * rc->ts, y1 = y0 + rc->ts < rc->view.height ? y0 + rc->ts : rc->view.height;
            atomic_store_explicit(&R->row_next, r + 1, memory_order_relaxed);
            if (R->o->on_rows(R->o->on_rows_arg, rc->img, y0, y1)) atomic_store(&R->rows_stop, 1);
        }
        atomic_store(&R->rows_busy, 0);
    }
}

/* A tile of row `row` is finished: its pixels are final. */
static void tile_done(render_t *R, const cvr_rctx_t *rc, int row)
{
    if (atomic_fetch_add(&R->row_tiles[row], 1) + 1 == rc->tx && !cvr_rctx_canceled(rc)) rows_ready(R);
}

/* The tile's pixel rectangle. */
static void tile_rect(const cvr_rctx_t *rc, int tile, int *x0, int *y0, int *w, int *h)
{
    *x0 = (tile % rc->tx) * rc->ts, *y0 = (tile / rc->tx) * rc->ts;
    *w = rc->view.width - *x0 < rc->ts ? rc->view.width - *x0 : rc->ts;
    *h = rc->view.height - *y0 < rc->ts ? rc->view.height - *y0 : rc->ts;
}

static void acc_clear(cvr_wscratch_t *ws, int npix)
{
    /* accumulators: premultiplied colour 0, transmittance 1 */
    for (int p = 0; p < npix; p++)
        ws->acc[4 * p] = ws->acc[4 * p + 1] = ws->acc[4 * p + 2] = 0.0f, ws->acc[4 * p + 3] = 1.0f;
}

/* One block's rays of the tile: buckets, then traversal and compositing
 * (into pixels, or into runs); with clear, the accumulators are cleared
 * first if any ray enters (else they are left as they are: the caller
 * writes the background).  Returns 0 or CVR_ENOMEM. */
static int tile_block(const cvr_rctx_t *rc, cvr_wscratch_t *ws, cvr_wstats_t *st, int tile, int x0, int y0, int w,
                      int h, int clear)
{
    double t0 = cvr_now_ms();
    if (CVR_UNLIKELY(rc->need_clip)) {   /* clip points cached per tile and block (clip.h) */
        if (!ws->clip && (ws->clip = calloc(1, sizeof *ws->clip))) ws->bytes += sizeof *ws->clip;
        if (ws->clip) ws->clip->gen++;
    }
    if (cvr_tile_buckets(rc, ws, tile, x0, y0, w, h)) return CVR_ENOMEM;
    double t1 = cvr_now_ms();
    st->t_entry += t1 - t0;
    st->entries += ws->nent;
    double comp0 = st->t_comp;
    if (ws->nent && clear) acc_clear(ws, w * h);
    if (ws->nent) cvr_trace_tile(rc, ws, st, x0, y0, w, h);
    double t2 = cvr_now_ms();
    st->t_trav += (t2 - t1) - (st->t_comp - comp0);
    return 0;
}

/* A tile of a single-block grid: its pixels straight from the segments. */
static void tile_job(void *ctx, int tile, int worker)
{
    render_t *R = ctx;
    cvr_rctx_t *rc = &R->rc[0];
    cvr_wstats_t *st = &rc->wst[worker];
    cvr_wscratch_t *ws = scratch_get(rc->pool, worker, rc->ts * rc->ts);
    if (!ws) {
        rc->fail = 1;
        return;
    }
    int x0, y0, w, h;
    tile_rect(rc, tile, &x0, &y0, &w, &h);
    if (tile_block(rc, ws, st, tile, x0, y0, w, h, 1)) {
        rc->fail = 1;
        return;
    }
    double t2 = cvr_now_ms();
    /* (most tiles of a frame no ray enters: nothing to clear, one pixel) */
    if (ws->nent) cvr_compose_tile(rc, ws, x0, y0, w, h);
    else cvr_compose_tile_empty(rc, x0, y0, w, h);
    st->t_comp += cvr_now_ms() - t2;
    st->scratch = ws->bytes;
    if (R->row_tiles) tile_done(R, rc, tile / rc->tx);
}

/* A tile of a multi-block grid: every block's runs, sorted and merged. */
static void tile_job_blocks(void *ctx, int tile, int worker)
{
    render_t *R = ctx;
    cvr_rctx_t *rc0 = &R->rc[0];
    cvr_wstats_t *st = &rc0->wst[worker];
    cvr_wscratch_t *ws = scratch_get(rc0->pool, worker, rc0->ts * rc0->ts);
    if (!ws) {
        rc0->fail = 1;
        return;
    }
    int x0, y0, w, h;
    tile_rect(rc0, tile, &x0, &y0, &w, &h);
    const int npix = w * h;
    acc_clear(ws, npix);
    ws->nruns = 0, ws->runs_fail = 0;
    const uint64_t hit0 = st->rays_hit;
    for (int b = 0; b < R->nb; b++) {
        if (cvr_rctx_canceled(rc0)) return;   /* cancelled: no further block, no merge */
        if (tile_block(&R->rc[b], ws, st, tile, x0, y0, w, h, 0)) {
            rc0->fail = 1;
            return;
        }
    }
    if (ws->runs_fail) {
        rc0->fail = 1;
        return;
    }
    double t = cvr_now_ms();
    cvr_runs_sort(ws->runs, ws->nruns, npix, ws->runs_sorted, ws->pix_start);
    st->rays_hit = hit0;   /* a ray is one however many blocks it meets: rays with a run */
    for (int p = 0; p < npix; p++) st->rays_hit += ws->pix_start[p + 1] > ws->pix_start[p];
    if (R->o->run_sink) {
        R->o->run_sink(R->o->run_sink_arg, tile, ws->runs_sorted, ws->nruns);
    } else {
        acc_clear(ws, npix);
        cvr_runs_merge(ws->runs_sorted, ws->pix_start, npix, 1.0f - rc0->et, ws->acc);
        cvr_compose_tile(rc0, ws, x0, y0, w, h);
        if (R->row_tiles) tile_done(R, rc0, tile / rc0->tx);
    }
    st->t_comp += cvr_now_ms() - t;
    st->scratch = ws->bytes;
}

/* ---- the bin work list ------------------------------------------------------- */
static int build_items(cvr_rctx_t *rc, int workers)
{
    const int n[3] = { rc->ni, rc->nj, rc->nk };
    int cap = 64, count = 0;
    cvr_binitem_t *it = malloc((size_t)cap * sizeof *it);
    if (!it) return CVR_ENOMEM;
    for (int a = 0; a < 4; a++) {
        if (a == 3 && !rc->need_clip) break;
        int b = a == 0 ? 1 : 0, c = a == 2 ? 1 : 2;
        int rows = a < 3 ? n[c] - 1 : rc->nk - 1;
        int per_row = a < 3 ? n[b] - 1 : (rc->ni - 1) * (rc->nj - 1);
        int step = FACES_PER_ITEM / per_row;
        if (step < 1) step = 1;
        int nplanes = a == 3 ? 1 : rc->blank ? n[a] : 2;
        for (int q = 0; q < nplanes; q++) {
            int plane = a == 3 ? 0 : rc->blank ? q : (q == 0 ? 0 : n[a] - 1);
            for (int r = 0; r < rows; r += step) {
                if (count == cap) {
                    cap *= 2;
                    cvr_binitem_t *t = realloc(it, (size_t)cap * sizeof *t);
                    if (!t) {
                        free(it);
                        return CVR_ENOMEM;
                    }
                    it = t;
                }
                it[count++] = (cvr_binitem_t){ a, plane, r, r + step < rows ? r + step : rows };
            }
        }
    }
    rc->items = it;
    rc->nitems = count;
    /* Jobs: contiguous runs of items, a few per worker for balance. */
    rc->nbj = count < 4 * workers ? count : 4 * workers;
    rc->bj = calloc((size_t)rc->nbj, sizeof *rc->bj);
    if (!rc->bj) return CVR_ENOMEM;
    for (int j = 0; j < rc->nbj; j++) {
        rc->bj[j].item0 = (int)((int64_t)count * j / rc->nbj);
        rc->bj[j].item1 = (int)((int64_t)count * (j + 1) / rc->nbj);
    }
    return 0;
}

static void free_bins(cvr_rctx_t *rc)
{
    for (int j = 0; j < rc->nbj; j++) {
        free(rc->bj[j].tri_start);
        free(rc->bj[j].tri);
        free(rc->bj[j].cap_start);
        free(rc->bj[j].cap);
    }
    free(rc->bj);
    free(rc->items);
}

/* ---- validation ---------------------------------------------------------------- */
double cvr_render_min_sample_distance(const float bounds[6])
{
    double d2 = 0;
    for (int a = 0; a < 3; a++) {
        const double e = (double)bounds[2 * a + 1] - (double)bounds[2 * a];
        d2 += e * e;
    }
    return sqrt(d2) / CVR_MAX_SAMPLES_PER_RAY;
}

static int check_opts(const cvr_blocks_t *gs, const cvr_render_opts_t *o, cvr_err_t *err)
{
    if (o->width < 1 || o->width > CVR_MAX_IMAGE_SIDE)
        return cvr_err_set(err, CVR_EINVAL, "width", "width %d outside 1..%d", o->width, CVR_MAX_IMAGE_SIDE);
    if (o->height < 1 || o->height > CVR_MAX_IMAGE_SIDE)
        return cvr_err_set(err, CVR_EINVAL, "height", "height %d outside 1..%d", o->height,
                           CVR_MAX_IMAGE_SIDE);
    if ((int64_t)o->width * o->height > CVR_MAX_IMAGE_PIXELS)
        return cvr_err_set(err, CVR_ELIMIT, "width", "%d x %d exceeds the limit max_pixels=%d", o->width,
                           o->height, CVR_MAX_IMAGE_PIXELS);
    if (o->tile_size < CVR_TILE_SIZE_MIN || o->tile_size > CVR_TILE_SIZE_MAX)
        return cvr_err_set(err, CVR_EINVAL, "tile_size", "tile_size %d outside %d..%d", o->tile_size,
                           CVR_TILE_SIZE_MIN, CVR_TILE_SIZE_MAX);
    if (!o->tf) return cvr_err_set(err, CVR_EINVAL, "transfer_function", "no transfer function");
    if (!(o->early_termination > 0 && o->early_termination <= 1))
        return cvr_err_set(err, CVR_EINVAL, "early_termination", "early_termination must be in (0, 1]");
    if (!(o->sample_distance >= 0) || !isfinite(o->sample_distance))
        return cvr_err_set(err, CVR_EINVAL, "sample_distance", "sample_distance must be >= 0");
    if (o->sample_distance > 0 && o->sample_distance < cvr_render_min_sample_distance(gs->bounds))
        return cvr_err_set(err, CVR_ELIMIT, "sample_distance",
                           "sample_distance %g is below the grid's diagonal / %d (the limit max_samples_per_ray=%d)",
                           o->sample_distance, CVR_MAX_SAMPLES_PER_RAY, CVR_MAX_SAMPLES_PER_RAY);
    for (int i = 0; i < 4; i++)
        if (!(o->background[i] >= 0 && o->background[i] <= 1))
            return cvr_err_set(err, CVR_EINVAL, "background", "background components must be in [0, 1]");
    if (gs->n < 1 || gs->n > CVR_MAX_BLOCKS)
        return cvr_err_set(err, CVR_EINVAL, "grid", "%d blocks: a grid has 1..%d", gs->n, CVR_MAX_BLOCKS);
    for (int b = 0; b < gs->n; b++) {
        const cvr_grid_t *g = gs->b[b];
        if (o->field < -1 || o->field >= g->nfields)
            return cvr_err_set(err, CVR_EINVAL, "field", "field index %d out of range", o->field);
        for (int a = 0; a < 3; a++)
            if (g->dims[a] < 2)
                return cvr_err_set(err, CVR_EINVAL, "grid", "grid dimension %d is %d, must be >= 2", a, g->dims[a]);
        if (g->n_vertices > CVR_RENDER_MAX_VERTICES)
            return cvr_err_set(err, CVR_ELIMIT, "grid", "grid of %lld vertices exceeds the renderer's limit",
                               (long long)g->n_vertices);
    }
    const cvr_shading_t *sh = &o->shading;
    const double k[4] = { sh->ambient, sh->diffuse, sh->specular, sh->specular_power };
    static const char *const kname[4] = { "shading.ambient", "shading.diffuse", "shading.specular",
                                          "shading.specular_power" };
    for (int i = 0; i < 4; i++)
        if (!(k[i] >= 0) || !isfinite(k[i]) || (i < 3 && k[i] > 1) || (i == 3 && k[i] > 128))
            return cvr_err_set(err, CVR_EINVAL, kname[i], "%s %g outside [0, %s]", kname[i], k[i],
                               i < 3 ? "1" : "128");
    if (sh->on && o->field < 0)
        return cvr_err_set(err, CVR_EINVAL, "shading", "shading needs a field (its gradient)");
    if (o->nsurfaces < 0 || o->nsurfaces > CVR_MAX_SURFACES)
        return cvr_err_set(err, CVR_EINVAL, "surfaces", "at most %d surfaces", CVR_MAX_SURFACES);
    for (int i = 0; i < o->nsurfaces; i++) {
        const cvr_surface_t *sf = &o->surfaces[i];
        if (sf->face < 0 || sf->face > 5)
            return cvr_err_set(err, CVR_EINVAL, "surfaces", "surface %d: face %d is not imin..kmax", i, sf->face);
        if (sf->block < -1 || (!gs->index && sf->block >= gs->n))
            return cvr_err_set(err, CVR_EINVAL, "surfaces", "surface %d: block %d outside -1..%d", i, sf->block,
                               gs->n - 1);
        for (int c = 0; c < 3; c++)
            if (!(sf->color[c] >= 0 && sf->color[c] <= 1))
                return cvr_err_set(err, CVR_EINVAL, "surfaces", "surface %d: colour components must be in [0, 1]", i);
    }
    return 0;
}

void cvr_surfaces_want(const cvr_blocks_t *s, const cvr_render_opts_t *o, uint8_t *want)
{
    for (int b = 0; b < s->n; b++) {
        const uint32_t index = s->index ? s->index[b] : (uint32_t)b;
        want[b] = 0;
        for (int q = 0; q < o->nsurfaces; q++)
            if (o->surfaces[q].block < 0 || (uint32_t)o->surfaces[q].block == index)
                want[b] |= (uint8_t)(1u << o->surfaces[q].face);
    }
}

/* The per-block part of a render context. */
static void block_setup(cvr_rctx_t *rc, const cvr_grid_t *g, uint32_t index)
{
    rc->g = g;
    rc->block = index;
    rc->n = g->n_vertices;
    rc->ni = g->dims[0], rc->nj = g->dims[1], rc->nk = g->dims[2];
    rc->sj = rc->ni, rc->sk = (int64_t)rc->ni * rc->nj;
    for (int c = 0; c < 8; c++) rc->off[c] = (c & 1) + ((c >> 1) & 1) * rc->sj + ((c >> 2) & 1) * rc->sk;
    for (int t = 0; t < 12; t++)
        for (int q = 0; q < 3; q++) rc->toff[t][q] = rc->off[CVR_TRI[t][q]];
    /* a mask without a hole is no mask: every cell is live (and the walks
     * skip the liveness test of every crossing) */
    rc->blank = g->blank && memchr(g->blank, 0, (size_t)g->n_vertices) ? g->blank : NULL;
    rc->max_steps = 8 * (rc->ni + rc->nj + rc->nk) + 1024;
}

int cvr_render(cvr_pool_t *pool, const cvr_grid_t *g, const cvr_render_opts_t *o, cvr_image_t *image,
               cvr_render_stats_t *stats, cvr_err_t *err)
{
    cvr_blocks_t one;
    cvr_blocks_wrap(&one, (cvr_grid_t *)g);   /* read only */
    return cvr_render_blocks(pool, &one, o, image, stats, err);
}

int cvr_render_blocks(cvr_pool_t *pool, const cvr_blocks_t *gs, const cvr_render_opts_t *o, cvr_image_t *image,
                      cvr_render_stats_t *stats, cvr_err_t *err)
{
    double t_start = cvr_now_ms();
    memset(image, 0, sizeof *image);
    int rcode = check_opts(gs, o, err);
    if (rcode) return rcode;
    const int nb = gs->n;
    render_t R = { .nb = nb, .o = o };
    size_t pv_cap = 0;
    cvr_pvert_t *pv = NULL;   /* the projected vertices of all blocks */
    cvr_rctx_t rc = { 0 };   /* what the blocks share */
    cvr_shared_t *own_sh = NULL;   /* shared faces found here (o->shared_faces NULL) */
    rc.o = o, rc.pool = pool, rc.tf = o->tf;
    /* The union bounds of one block are its own, bit for bit. */
    rcode = cvr_view_setup(&rc.view, &o->camera, o->width, o->height, o->view_bounds ? o->view_bounds : gs->bounds,
                           err);
    if (rcode) return rcode;
    double *ray_terms = malloc(((size_t)o->width + (size_t)o->height) * sizeof *ray_terms);
    if (!ray_terms) return cvr_err_set(err, CVR_ENOMEM, "", "out of memory for the render context");
    cvr_view_ray_tables(&rc.view, ray_terms);   /* (before the blocks copy the view) */
    int workers = cvr_pool_size(pool);
    if (o->max_workers > 0 && o->max_workers < workers) workers = o->max_workers;
    rc.scalar = o->scalar;
    rc.ts = o->tile_size;
    rc.tx = (o->width + rc.ts - 1) / rc.ts, rc.ty = (o->height + rc.ts - 1) / rc.ts;
    rc.ntiles = rc.tx * rc.ty;
    rc.et = (float)o->early_termination;
    rc.tau_max = o->early_termination >= 1 ? INFINITY : (float)-log(1.0 - o->early_termination);
    rc.sdist = (float)o->sample_distance;
    for (int i = 0; i < 3; i++) rc.bg[i] = o->background[i] * o->background[3];
    rc.bg[3] = o->background[3];
    rc.trace_x = o->trace_x, rc.trace_y = o->trace_y;
    rc.trace = o->trace ? o->trace : o->on_segment ? NULL : stderr;
    rc.runs = nb > 1 || o->run_sink;
    {
        const double tmin = 1.0 - o->early_termination;
        rc.run_split = tmin > CVR_RUN_MERGE_ERROR ? (float)-log(1.0 - CVR_RUN_MERGE_ERROR / tmin) : INFINITY;
    }
    rc.shade = o->shading.on;
    rc.ka = (float)o->shading.ambient, rc.kd = (float)o->shading.diffuse;
    rc.ks = (float)o->shading.specular, rc.kp = (float)o->shading.specular_power;
    for (int a = 0; a < 3; a++) rc.light[a] = (float)-rc.view.D[a];
    rc.nsurf = o->nsurfaces, rc.surf = o->surfaces;

    rc.wst = calloc((size_t)cvr_pool_size(pool), sizeof *rc.wst);
    for (int w = 0; rc.wst && w < cvr_pool_size(pool); w++) rc.wst[w].lost_x = rc.wst[w].lost_y = -1;
    R.rc = calloc((size_t)nb, sizeof *R.rc);
    if (!rc.wst || !R.rc) {
        free(rc.wst);
        free(R.rc);
        free(ray_terms);
        return cvr_err_set(err, CVR_ENOMEM, "", "out of memory for the render context");
    }
    int64_t nvert = 0;
    for (int b = 0; b < nb; b++) {
        R.rc[b] = rc;
        block_setup(&R.rc[b], gs->b[b], gs->index ? gs->index[b] : (uint32_t)b);
        nvert += gs->b[b]->n_vertices;
        /* Projection jobs: chunks of at least 16k vertices, a few per worker. */
        int np = (int)((R.rc[b].n + 16383) / 16384);
        if (np > 8 * workers) np = 8 * workers;
        if (np < 1) np = 1;
        R.npj += np;
    }
    R.pj = calloc((size_t)R.npj, sizeof *R.pj);
    R.behind = calloc((size_t)R.npj, sizeof *R.behind);
    if (o->on_rows && !o->run_sink) {
        R.row_tiles = calloc((size_t)rc.ty, sizeof *R.row_tiles);
        if (!R.row_tiles) {
            rcode = cvr_err_set(err, CVR_ENOMEM, "", "out of memory for the render context");
            goto done;
        }
    }
    /* The projected vertices of all blocks in one buffer, the pool's spare;
     * each block's part starts on a cache line (for the streaming stores). */
    size_t pv_n = 0;
    for (int b = 0; b < nb; b++) pv_n += ((size_t)R.rc[b].n + 7) / 8 * 8;
    pv = cvr_pool_buf_take(pool, pv_n * sizeof *pv, &pv_cap);
    for (size_t at = 0, b = 0; pv && b < (size_t)nb; b++) {
        R.rc[b].pv = pv + at;
        at += ((size_t)R.rc[b].n + 7) / 8 * 8;
    }
    if (!pv || !R.pj || !R.behind) {
        rcode = cvr_err_set(err, CVR_ENOMEM, "", "cannot allocate %lld projected vertices", (long long)nvert);
        goto done;
    }
    R.npj = 0;
    for (int b = 0; b < nb; b++) {
        const int64_t n = R.rc[b].n;
        int np = (int)((n + 16383) / 16384);
        if (np > 8 * workers) np = 8 * workers;
        if (np < 1) np = 1;
        /* chunks of whole cache lines (4 vertices), for the streaming stores */
        const int64_t chunk = ((n + np - 1) / np + 7) / 8 * 8;
        for (int64_t first = 0; first < n; first += chunk)
            R.pj[R.npj++] = (proj_job_t){ b, first, first + chunk <= n ? chunk : n - first };
    }
    if (!o->run_sink) {
        rcode = cvr_image_init(image, o->width, o->height, o->keep_float, err);
        if (rcode) goto done;
    }
    for (int b = 0; b < nb; b++) R.rc[b].img = image;
    if (o->nsurfaces > 0) {   /* faces two blocks (or an O-grid seam) share are no walls */
        if (o->shared_faces) {
            for (int b = 0; b < nb; b++) R.rc[b].shared = o->shared_faces[b];
        } else {
            uint8_t want[CVR_MAX_BLOCKS];
            cvr_surfaces_want(gs, o, want);
            own_sh = calloc((size_t)nb, sizeof *own_sh);   /* its rest bits live until the end */
            if (!own_sh) {
                rcode = cvr_err_set(err, CVR_ENOMEM, NULL, "out of memory (shared faces)");
                goto done;
            }
            rcode = cvr_blocks_shared(gs, want, own_sh);
            for (int b = 0; b < nb; b++) R.rc[b].shared = own_sh[b];
            if (rcode) {
                cvr_err_set(err, rcode, NULL, "out of memory (shared faces)");
                goto done;
            }
        }
    }

    /* 1. project every vertex once */
    rcode = cvr_pool_run(pool, project_job, &R, R.npj, workers, o->cancel);
    if (rcode) goto canceled;
    for (int j = 0; j < R.npj; j++) R.rc[R.pj[j].block].need_clip |= R.behind[j] > 0;
    if (rc.shade) {   /* per-vertex gradients of this frame's blocks and field, per block */
        for (int b = 0; b < nb; b++) {
            R.rc[b].grad = malloc((size_t)R.rc[b].n * 3 * sizeof *R.rc[b].grad);
            if (!R.rc[b].grad) {
                rcode = cvr_err_set(err, CVR_ENOMEM, "", "cannot allocate %lld gradients", (long long)R.rc[b].n);
                goto done;
            }
        }
        rcode = cvr_pool_run(pool, grad_job, &R, R.npj, workers, o->cancel);
        if (rcode) goto canceled;
    }

    /* 2. bin exterior triangles (and caps) to tiles */
    for (int b = 0; b < nb; b++) {
        if (build_items(&R.rc[b], workers)) {
            rcode = cvr_err_set(err, CVR_ENOMEM, "", "out of memory for the tile bins");
            goto done;
        }
        R.nbin += R.rc[b].nbj;
    }
    R.bin_block = malloc(((size_t)R.nbin + 1) * sizeof *R.bin_block);
    R.bin_local = malloc(((size_t)R.nbin + 1) * sizeof *R.bin_local);
    if (!R.bin_block || !R.bin_local) {
        rcode = cvr_err_set(err, CVR_ENOMEM, "", "out of memory for the tile bins");
        goto done;
    }
    R.nbin = 0;
    for (int b = 0; b < nb; b++)
        for (int j = 0; j < R.rc[b].nbj; j++) R.bin_block[R.nbin] = b, R.bin_local[R.nbin++] = j;
    rcode = cvr_pool_run(pool, bin_job, &R, R.nbin, workers, o->cancel);
    if (rcode) goto canceled;
    for (int b = 0; b < nb; b++)
        for (int j = 0; j < R.rc[b].nbj; j++)
            if (R.rc[b].bj[j].rc) {
                rcode = cvr_err_set(err, CVR_ENOMEM, "", "out of memory while binning exterior triangles");
                goto done;
            }

    if (o->trace_x >= 0 && o->trace_y >= 0 && rc.trace)
        for (int b = 0; b < nb; b++)
            fprintf(rc.trace, "trace: %s%u%s%dx%d %s z_near=%.9g need_clip=%d f=%.9g\n", nb > 1 ? "block " : "",
                    R.rc[b].block, nb > 1 ? ": " : "", o->width, o->height, rc.view.parallel ? "parallel" : "perspective",
                    rc.view.z_near, R.rc[b].need_clip, rc.view.f);

    /* 3. tiles: buckets, traversal, compositing (per block: runs, merged) */
    rcode = cvr_pool_run(pool, rc.runs ? tile_job_blocks : tile_job, &R, rc.ntiles, workers, o->cancel);
    if (rcode || cvr_rctx_canceled(&rc)) goto canceled;   /* (tiles stop part-way when cancelled) */
    if (R.rc[0].fail) {
        rcode = cvr_err_set(err, CVR_ENOMEM, "", "out of memory in a tile job");
        goto done;
    }
    if (R.row_tiles) rows_ready(&R);   /* (every row is handed on by now, unless on_rows said stop) */

    if (stats) {
        memset(stats, 0, sizeof *stats);
        stats->lost_x = stats->lost_y = -1;
        uint64_t bins = 0;
        for (int b = 0; b < nb; b++)
            for (int j = 0; j < R.rc[b].nbj; j++) {
                const cvr_binjob_t *bj = &R.rc[b].bj[j];
                stats->exterior_triangles += bj->n_front;
                bins += ((uint64_t)rc.ntiles + 1) * 4 + (uint64_t)bj->tri_start[rc.ntiles] * 8;
                if (bj->cap_start) bins += ((uint64_t)rc.ntiles + 1) * 4 + (uint64_t)bj->cap_start[rc.ntiles] * 4;
            }
        double te = 0, tt = 0, tc = 0;
        for (int w = 0; w < cvr_pool_size(pool); w++) {
            const cvr_wstats_t *s = &rc.wst[w];
            te += s->t_entry, tt += s->t_trav, tc += s->t_comp;
            stats->rays_hit += s->rays_hit;
            stats->cells_visited += s->cells;
            stats->triangle_tests += s->tests;
            stats->lost_rays += s->lost;
            if (s->lost_x >= 0) stats->lost_x = s->lost_x, stats->lost_y = s->lost_y;
            stats->reentries += s->reentries;
            stats->bucket_entries += s->entries;
        }
        /* Scratch as each worker saw it after its tiles of this render (a
         * worker's own scratch may be growing in another render's tile). */
        uint64_t scratch = 0;
        for (int w = 0; w < cvr_pool_size(pool); w++) scratch += rc.wst[w].scratch;
        stats->workers = workers;
        stats->entry_ms = te / workers;
        stats->traversal_ms = tt / workers;
        stats->composite_ms = tc / workers;
        stats->rays = (uint64_t)o->width * o->height;
        stats->bytes = (uint64_t)pv_cap + bins + scratch +
                       (o->run_sink ? 0 : (uint64_t)o->width * o->height * 4 * (o->keep_float ? 5 : 1));
        stats->total_ms = cvr_now_ms() - t_start;
    }
    goto done;
canceled:
    rcode = cvr_err_set(err, CVR_ECANCELED, "", "render canceled");
done:
    for (int b = 0; b < nb; b++) {
        if (R.rc[b].bj) free_bins(&R.rc[b]);
        free(R.rc[b].grad);
    }
    cvr_pool_buf_give(pool, pv, pv_cap);
    free(R.rc);
    free(R.pj);
    free(R.behind);
    free(R.bin_block);
    free(R.bin_local);
    free(R.row_tiles);
    free(rc.wst);
    free(ray_terms);
    cvr_shared_free(own_sh, own_sh ? nb : 0);
    free(own_sh);
    if (rcode) cvr_image_free(image);
    return rcode;
}
