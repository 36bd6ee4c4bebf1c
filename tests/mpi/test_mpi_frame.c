/* test_mpi_frame.c - one image rendered by the ranks of an MPI job equals
 * the one-process render (proto/MPI.md; run by mpirun.sh with 3 ranks).
 *
 * Every rank generates the same multi-block grid, keeps the blocks that
 * cvr_mpi_assign gives it, and takes part in cvr_mpi_frame; rank 0 also
 * renders all blocks alone and compares: 8-bit and float pixels bit for
 * bit (the same runs merged in the same order), which implies the 1/255
 * the issue asks.  Scenes: the annulus in 2x2x2 blocks (a ray leaves and
 * re-enters blocks), a warped box with an IBLANK hole in 3x1x2, a concave
 * box in 2 blocks (fewer blocks than ranks: a rank renders nothing);
 * perspective, steep, parallel cameras and the eye inside the grid;
 * tile sizes 16 and 32 on an odd image.  Also: the assignment's balance,
 * a rank whose render fails (rank 0 reports it, every rank returns it),
 * and a frame with early termination off.
 */
#include "testutil.h"

#include <mpi.h>

#include "blocks.h"
#include "cvr_mpi.h"

static cvr_mpi_t *M;
static cvr_pool_t *pool;
static int me, N;

static cvr_tf_t *scene_tf(const float range[2]) { return tu_ramp_tf(range, 0.9, 0.12); }

typedef struct cam_def {
    const char  *tag;
    cvr_camera_t cam;
} cam_def_t;

static void cams_for(const cvr_blocks_t *s, int annulus, double asp, cam_def_t cd[4])
{
    cvr_camera_init(&cd[0].cam), cd[0].tag = "orbit";
    cvr_camera_reset(&cd[0].cam, s->bounds, asp);
    cvr_camera_azimuth(&cd[0].cam, 30), cvr_camera_elevation(&cd[0].cam, 20);
    cvr_camera_init(&cd[1].cam), cd[1].tag = "steep";
    cvr_camera_reset(&cd[1].cam, s->bounds, asp);
    cvr_camera_azimuth(&cd[1].cam, -70), cvr_camera_elevation(&cd[1].cam, 55), cvr_camera_zoom(&cd[1].cam, 1.4);
    cvr_camera_init(&cd[2].cam), cd[2].tag = "parallel";
    cd[2].cam.parallel = 1;
    cvr_camera_reset(&cd[2].cam, s->bounds, asp);
    cvr_camera_azimuth(&cd[2].cam, 115), cvr_camera_elevation(&cd[2].cam, -25);
    cd[3].tag = "inside";
    if (!annulus) tu_cam(&cd[3].cam, 0.37, 0.43, 0.41, 0.9, 0.7, 0.95, 0, 0, 1, 75, 0, 1);
    else tu_cam(&cd[3].cam, 0.72 * cos(0.3), 0.72 * sin(0.3), 0.23, 0.1, 0.8, 0.26, 0, 0, 1, 80, 0, 1);
}

/* This rank's blocks of s (views; index[] their indices in s). */
typedef struct part {
    cvr_blocks_t set;
    cvr_grid_t  *b[CVR_MAX_BLOCKS];
    uint32_t     index[CVR_MAX_BLOCKS];
} part_t;

static void take_part(const cvr_blocks_t *s, part_t *p)
{
    int64_t cells[CVR_MAX_BLOCKS];
    int owner[CVR_MAX_BLOCKS];
    for (int b = 0; b < s->n; b++) {
        const int32_t *d = s->b[b]->dims;
        cells[b] = (int64_t)(d[0] - 1) * (d[1] - 1) * (d[2] - 1);
    }
    cvr_mpi_assign(s->n, cells, N, owner);
    memset(p, 0, sizeof *p);
    for (int b = 0; b < s->n; b++)
        if (owner[b] == me) p->b[p->set.n] = s->b[b], p->index[p->set.n++] = (uint32_t)b;
    p->set.b = p->b, p->set.index = p->index, p->set.nfields = s->nfields;
    if (p->set.n) cvr_blocks_update(&p->set);
}

static void opts_for(cvr_render_opts_t *o, const cam_def_t *cd, const cvr_tf_t *tf, int W, int H, int ts, double et)
{
    cvr_render_opts_init(o);
    o->width = W, o->height = H, o->camera = cd->cam, o->tf = tf, o->field = 0, o->tile_size = ts;
    o->early_termination = et, o->keep_float = 1;
    o->background[0] = 0.1f, o->background[1] = 0.2f, o->background[2] = 0.3f, o->background[3] = 1.0f;
}

/* One scene, every camera: the frame of all ranks against rank 0's own render. */
static void check_scene(const char *tag, const cvr_blocks_t *s, int annulus)
{
    part_t p;
    take_part(s, &p);
    const int W = 121, H = 97;
    cam_def_t cd[4];
    cams_for(s, annulus, (double)W / H, cd);
    cvr_tf_t *tf = scene_tf(s->ranges[0]);
    for (int c = 0; c < 4; c++)
        for (int v = 0; v < 2; v++) {
            const int ts = v ? 32 : 16;
            const double et = c == 1 && v ? 1.0 : 0.99;
            cvr_render_opts_t o;
            opts_for(&o, &cd[c], tf, W, H, ts, et);
            cvr_image_t im, ref;
            cvr_mpi_frame_stats_t fs;
            cvr_err_t err = { 0 };
            int rc = cvr_mpi_frame(M, pool, &p.set, s->bounds, &o, &im, &fs, &err);
            TU_CHECK(rc == 0, "%s %s tile %d: rank %d: frame: %s", tag, cd[c].tag, ts, me, err.msg);
            unsigned long long runs = fs.runs, all = 0;
            MPI_Reduce(&runs, &all, 1, MPI_UNSIGNED_LONG_LONG, MPI_SUM, 0, MPI_COMM_WORLD);
            if (me != 0 || rc) {
                cvr_image_free(&im);
                continue;
            }
            TU_CHECK(cvr_render_blocks(pool, s, &o, &ref, NULL, &err) == 0, "one-process render: %s", err.msg);
            int worst = 0;
            for (size_t q = 0; q < (size_t)W * H * 4; q++) {
                int d = abs((int)im.rgba8[q] - (int)ref.rgba8[q]);
                if (d > worst) worst = d;
            }
            int same = !memcmp(im.rgba8, ref.rgba8, (size_t)W * H * 4) &&
                       !memcmp(im.rgbaf, ref.rgbaf, (size_t)W * H * 16);
            int lit = 0;
            for (size_t q = 0; q < (size_t)W * H; q++) lit += ref.rgbaf[4 * q + 3] > 0.5f;
            printf("  %-10s %-8s tile %2d et %.2f: %llu runs over %d ranks, max 8-bit diff %d, %s\n", tag, cd[c].tag,
                   ts, et, all, N, worst, same ? "bit for bit" : "DIFFERENT");
            TU_CHECK(worst <= 1, "%s %s: the %d-rank frame differs from one process by %d/255", tag, cd[c].tag, N, worst);
            TU_CHECK(same, "%s %s tile %d: the %d-rank frame is not the one-process image bit for bit", tag, cd[c].tag,
                     ts, N);
            TU_CHECK(all > 0 && lit > W * H / 20, "%s %s: the scene shows something (%llu runs)", tag, cd[c].tag, all);
            cvr_image_free(&im);
            cvr_image_free(&ref);
        }
    free(tf);
}

/* Longest-first assignment: balanced within 4/3 and the largest block. */
static void check_assign(void)
{
    const int64_t cells[9] = { 100, 7, 7, 50, 50, 33, 33, 33, 1 };
    int owner[9], again[9];
    cvr_mpi_assign(9, cells, 3, owner);
    cvr_mpi_assign(9, cells, 3, again);
    int64_t load[3] = { 0 }, sum = 0;
    for (int b = 0; b < 9; b++) {
        TU_CHECK(owner[b] >= 0 && owner[b] < 3 && owner[b] == again[b], "block %d: owner %d", b, owner[b]);
        if (owner[b] >= 0 && owner[b] < 3) load[owner[b]] += cells[b];
        sum += cells[b];
    }
    int64_t mx = load[0] > load[1] ? load[0] : load[1];
    mx = mx > load[2] ? mx : load[2];
    TU_CHECK(mx * 9 <= sum * 4, "loads %lld %lld %lld", (long long)load[0],
             (long long)load[1], (long long)load[2]);
    TU_CHECK(owner[0] != owner[3] && owner[3] != owner[4], "the three largest blocks on three ranks");
    cvr_mpi_assign(2, cells, 3, owner);
    TU_CHECK(owner[0] == 0 && owner[1] == 1, "two blocks on ranks 0 and 1 (%d %d)", owner[0], owner[1]);
}

/* A rank whose render fails: every rank's frame fails, rank 0 names it. */
static void check_failure(const cvr_blocks_t *s)
{
    part_t p;
    take_part(s, &p);
    cam_def_t cd[4];
    cams_for(s, 1, 1.0, cd);
    cvr_tf_t *tf = scene_tf(s->ranges[0]);
    cvr_render_opts_t o;
    opts_for(&o, &cd[0], tf, 64, 64, 16, 0.99);
    if (me == N - 1) o.field = 7;   /* out of range on that rank only */
    cvr_image_t im;
    cvr_err_t err = { 0 };
    int rc = cvr_mpi_frame(M, pool, &p.set, s->bounds, &o, &im, NULL, &err);
    TU_CHECK(rc == CVR_EINVAL, "rank %d: a frame with a failing rank returns %d (%s), not CVR_EINVAL", me, rc, err.msg);
    char want[32];
    snprintf(want, sizeof want, "rank %d", N - 1);
    if (me == 0) {
        TU_CHECK(strstr(err.msg, want) != NULL, "rank 0's message names the failing rank: %s", err.msg);
        printf("  a failing rank: %s\n", err.msg);
    }
    TU_CHECK(im.rgba8 == NULL, "no image from a failed frame");
    TU_CHECK(!cvr_mpi_down(M, NULL, 0), "a failed render leaves the job up");
    /* and the next frame works */
    o.field = 0;
    rc = cvr_mpi_frame(M, pool, &p.set, s->bounds, &o, &im, NULL, &err);
    TU_CHECK(rc == 0, "rank %d: the frame after a failure: %s", me, err.msg);
    cvr_image_free(&im);
    free(tf);
}

int main(int argc, char **argv)
{
    cvr_err_t err;
    if (cvr_mpi_start(&argc, &argv, 60000, &M, &err)) {
        fprintf(stderr, "test_mpi_frame: %s\n", err.msg);
        return 1;
    }
    me = cvr_mpi_rank(M), N = cvr_mpi_size(M);
    if (me != 0) {   /* one report: rank 0's (the others print failures only) */
        FILE *f = freopen("/dev/null", "w", stdout);
        (void)f;
    }
    cvr_pool_create(1, &pool, NULL);
    if (me == 0) check_assign();
    cvr_gen_opts_t go;
    cvr_blocks_t s;
    cvr_gen_opts_init(&go);
    go.blocks[0] = go.blocks[1] = go.blocks[2] = 2;
    TU_CHECK(cvr_generate_blocks("annulus", &go, &s, &err) == 0 && s.n == 8, "annulus 2x2x2: %s", err.msg);
    check_scene("annulus", &s, 1);
    check_failure(&s);
    cvr_blocks_free(&s);
    cvr_gen_opts_init(&go);
    go.dims[0] = go.dims[1] = go.dims[2] = 15, go.hole = 1, go.blocks[0] = 3, go.blocks[2] = 2;
    TU_CHECK(cvr_generate_blocks("warped_box", &go, &s, &err) == 0 && s.n == 6, "warped_box 3x1x2: %s", err.msg);
    check_scene("holed_box", &s, 0);
    cvr_blocks_free(&s);
    cvr_gen_opts_init(&go);
    go.dims[0] = go.dims[1] = go.dims[2] = 12, go.amplitude = 0.25, go.blocks[1] = 2;
    TU_CHECK(cvr_generate_blocks("concave_box", &go, &s, &err) == 0 && s.n == 2, "concave_box 1x2x1: %s", err.msg);
    check_scene("concave", &s, 0);
    cvr_blocks_free(&s);
    cvr_pool_destroy(pool);
    int fails = tu_failures, any = 0;
    MPI_Allreduce(&fails, &any, 1, MPI_INT, MPI_SUM, MPI_COMM_WORLD);
    int st = tu_summary("test_mpi_frame");
    cvr_mpi_stop(M);
    return any ? 1 : st;
}
