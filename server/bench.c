/* bench.c - `cvrd bench`: the paper's tables on the NASA data sets.
 *
 * For each data set (Blunt Fin density, LOX Post velocity magnitude, the
 * Delta Wing stand-in, Combustor density) and image size (500x500,
 * 300x300), renders an orbit of 36 views (azimuth 0, 10, ... 350 at
 * elevation 20, default distance) with the paper's kind of transfer
 * function (low values green, high red, opacity 0 -> 0.5 over the field
 * range) and prints, as medians over the orbit: per-phase seconds beside
 * Hong & Kaufman's Tables 1-3, memory beside Tables 4-6, and 1 thread vs
 * all threads per phase beside Tables 7-9, and the time per (ray, cell)
 * step and per ray on one thread (about 10 cycles per step is the bound of
 * a 16-wide SIMD step, see proto/RENDERING.md).  One warm-up render per
 * case fills the worker scratch first.  The NASA sets come from --data DIR
 * (no default: `ninja -C build bench` passes the meson option data_dir);
 * only the stand-in runs without it.
 */
#include <getopt.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "commands.h"
#include "gen.h"
#include "opt.h"
#include "plot3d.h"
#include "render.h"

typedef struct dataset {
    const char *name, *label, *xyz, *q, *field, *gen;
    /* the paper's figures (seconds; MB), 0 where it has none */
    double paper_entry, paper_trav, paper_comp, paper_total;   /* Tables 1-3, 500x500, R10000 */
    double paper_300_s, paper_300_mb;                          /* Tables 4-6, 300x300 */
    double paper_1p, paper_16p;                                /* Tables 7-9, 500x500 total */
} dataset_t;

static const dataset_t DATASETS[] = {
    { "bluntfin", "Blunt Fin", "bluntfin/bluntfinxyz.bin", "bluntfin/bluntfinq.bin", "density", NULL,
      0.43, 18.63, 0.65, 19.71, 7.09, 1.8, 19.57, 1.77 },
    { "loxpost", "Liquid Oxygen Post", "lox-post/postxyz.bin", "lox-post/postq.bin", "velocity_magnitude",
      NULL, 0.69, 38.17, 1.51, 40.37, 14.60, 3.7, 40.88, 3.44 },
    { "delta", "Delta Wing (stand-in 56x54x70)", NULL, NULL, "scalar", "delta_wing",
      0.75, 38.93, 1.15, 40.83, 14.79, 5.7, 40.92, 3.56 },
    { "combustor", "Combustor", "combustor/combxyz.bin", "combustor/combq.bin", "density", NULL,
      0, 0, 0, 0, 0, 0, 0, 0 },
};
#define NDATASETS ((int)(sizeof DATASETS / sizeof DATASETS[0]))

typedef struct phase_med {
    double entry, trav, comp, total;
    double cells, rays_hit, bytes, lost;
    double ns_cell_trav, ns_cell_total, us_ray_total;   /* per view, then the median */
} phase_med_t;
#define NCOL 11

static int dcmp(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static double median(double *v, int n)
{
    qsort(v, (size_t)n, sizeof *v, dcmp);
    return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

/* Render the orbit; medians into *m.  Returns 0 or a negative code. */
static int bench_tile = 32;

static int run_orbit(cvr_pool_t *pool, int workers, const cvr_grid_t *g, int field, const cvr_tf_t *tf,
                     int W, int H, int views, phase_med_t *m, cvr_err_t *err)
{
    double *e = calloc((size_t)views * NCOL, sizeof *e);
    if (!e) return cvr_err_set(err, CVR_ENOMEM, "", "out of memory");
    int rc = 0;
    for (int v = -1; v < views && !rc; v++) {   /* v = -1: warm-up */
        cvr_render_opts_t o;
        cvr_render_opts_init(&o);
        o.width = W, o.height = H, o.tf = tf, o.field = field, o.max_workers = workers;
        o.tile_size = bench_tile;
        cvr_camera_init(&o.camera);
        cvr_camera_reset(&o.camera, g->bounds, (double)W / H);
        cvr_camera_azimuth(&o.camera, v < 0 ? 0 : 360.0 * v / views);
        cvr_camera_elevation(&o.camera, 20);
        cvr_image_t im;
        cvr_render_stats_t st;
        rc = cvr_render(pool, g, &o, &im, &st, err);
        if (rc) break;
        cvr_image_free(&im);
        if (v < 0) continue;
        double *r = e + NCOL * v;
        r[0] = st.entry_ms, r[1] = st.traversal_ms, r[2] = st.composite_ms, r[3] = st.total_ms;
        r[4] = (double)st.cells_visited, r[5] = (double)st.rays_hit, r[6] = (double)st.bytes;
        r[7] = (double)st.lost_rays;
        /* time per (ray, cell) step and per ray, as if on one worker */
        const double cells = st.cells_visited ? (double)st.cells_visited : 1, rays = st.rays_hit ? (double)st.rays_hit : 1;
        r[8] = 1e6 * st.traversal_ms * st.workers / cells;
        r[9] = 1e6 * st.total_ms * st.workers / cells;
        r[10] = 1e3 * st.total_ms * st.workers / rays;
    }
    if (!rc) {
        double col[NCOL][64];
        int n = views > 64 ? 64 : views;
        for (int c = 0; c < NCOL; c++)
            for (int v = 0; v < n; v++) col[c][v] = e[NCOL * v + c];
        m->entry = median(col[0], n), m->trav = median(col[1], n), m->comp = median(col[2], n);
        m->total = median(col[3], n), m->cells = median(col[4], n), m->rays_hit = median(col[5], n);
        m->bytes = median(col[6], n);
        m->ns_cell_trav = median(col[8], n), m->ns_cell_total = median(col[9], n);
        m->us_ray_total = median(col[10], n);
        double lost = 0;
        for (int v = 0; v < n; v++) lost += col[7][v];
        m->lost = lost;
    }
    free(e);
    return rc;
}

static void usage(FILE *f)
{
    fprintf(f,
            "usage: cvrd bench --data DIR [--size WxH] [--threads N] [--views N]\n"
            "                  [--only NAME] [--tile N]\n"
            "\n"
            "Render Blunt Fin, LOX Post, the Delta Wing stand-in and Combustor over an orbit\n"
            "of views (elevation 20, azimuth in equal steps) at 500x500 and 300x300 and print\n"
            "the paper's tables beside Hong & Kaufman's figures: per-phase median times,\n"
            "memory, and 1 thread vs all threads.  A benchmark, not a test: it prints.\n"
            "\n"
            "Options:\n"
            "  --data DIR     the NASA PLOT3D sets (bluntfin/, lox-post/, combustor/; see\n"
            "                 README); required unless --only delta\n"
            "  --size WxH     only this image size, each side 1..%d (default: both)\n"
            "  --threads N    threads of the 'all threads' runs, 1..%d (default: one per core)\n"
            "  --views N      views in the orbit, 1..%d (default 36)\n"
            "  --only NAME    one data set: bluntfin, loxpost, delta, combustor (default: all)\n"
            "  --tile N       tile size in pixels, %d..%d (default %d)\n"
            "  -h, --help     this text\n"
            "\n"
            "Exit status:\n"
            "  0  every table was printed\n"
            "  1  a data set could not be loaded or rendered (one line)\n"
            "  2  bad command line (no --data), or unknown data set\n"
            "\n"
            "Example:\n"
            "  cvrd bench --data ../shared/data --only bluntfin --size 500x500 --views 12\n",
            CVR_MAX_IMAGE_SIDE, CVR_MAX_THREADS, CVR_BENCH_MAX_VIEWS, CVR_TILE_SIZE_MIN,
            CVR_TILE_SIZE_MAX, CVR_TILE_SIZE_DEFAULT);
}

int cvrd_cmd_bench(int argc, char **argv)
{
    static const struct option longopts[] = {
        { "data", required_argument, NULL, 'd' },    { "size", required_argument, NULL, 's' },
        { "threads", required_argument, NULL, 't' }, { "views", required_argument, NULL, 'v' },
        { "only", required_argument, NULL, 'o' },    { "tile", required_argument, NULL, 'T' },
        { "help", no_argument, NULL, 'h' },
        { NULL, 0, NULL, 0 },
    };
    const char *data = NULL, *only = NULL;
    int sizes[2][2] = { { 500, 500 }, { 300, 300 } }, nsizes = 2, threads = 0, views = 36, c;
    optind = 1;
    while ((c = getopt_long(argc, argv, "h", longopts, NULL)) != -1) {
        switch (c) {
        case 'd': data = optarg; break;
        case 's':
            if (cvrd_opt_size("bench", "--size", optarg, 1, CVR_MAX_IMAGE_SIDE, &sizes[0][0], &sizes[0][1]))
                return 2;
            nsizes = 1;
            break;
        case 't':
            if (cvrd_opt_int("bench", "--threads", optarg, 1, CVR_MAX_THREADS, &threads)) return 2;
            break;
        case 'v':
            if (cvrd_opt_int("bench", "--views", optarg, 1, CVR_BENCH_MAX_VIEWS, &views)) return 2;
            break;
        case 'o': only = optarg; break;
        case 'T':
            if (cvrd_opt_int("bench", "--tile", optarg, CVR_TILE_SIZE_MIN, CVR_TILE_SIZE_MAX, &bench_tile))
                return 2;
            break;
        case 'h': usage(stdout); return 0;
        default: usage(stderr); return 2;
        }
    }
    if (optind != argc) {
        fprintf(stderr, "cvrd bench: unexpected argument '%s'\n", argv[optind]);
        return 2;
    }
    if (!data && !(only && strcmp(only, "delta") == 0)) {
        fprintf(stderr, "cvrd bench: --data DIR is required (the NASA PLOT3D sets; see README)\n");
        return 2;
    }
    if (threads == 0) {
        long n = sysconf(_SC_NPROCESSORS_ONLN);
        threads = n > 0 ? (int)n : 1;
    }
    cvr_err_t err = { 0 };
    cvr_pool_t *pool = NULL;
    if (cvr_pool_create(threads, &pool, &err)) {
        fprintf(stderr, "cvrd bench: %s\n", err.msg);
        return 1;
    }
    printf("cvrd bench: %d views (azimuth step %g deg, elevation 20), medians; %d threads (\"all\") vs 1\n"
           "times in seconds as in Hong & Kaufman 1998 (one 194 MHz R10000; 16 for the parallel column)\n\n",
           views, 360.0 / views, threads);
    int status = 0, found = 0;
    for (int d = 0; d < NDATASETS; d++) {
        const dataset_t *ds = &DATASETS[d];
        if (only && strcmp(only, ds->name)) continue;
        found = 1;
        cvr_grid_t *g = NULL;
        if (ds->gen) {
            status = cvr_generate(ds->gen, NULL, &g, &err);
        } else {
            char xyz[4096], q[4096];
            snprintf(xyz, sizeof xyz, "%s/%s", data, ds->xyz);
            snprintf(q, sizeof q, "%s/%s", data, ds->q);
            status = cvr_plot3d_load(xyz, q, NULL, &g, &err);
        }
        if (status) {
            fprintf(stderr, "cvrd bench: %s: %s\n", ds->label, err.msg);
            status = 1;
            break;
        }
        int field = cvr_grid_find_field(g, ds->field);
        if (field < 0) {
            fprintf(stderr, "cvrd bench: %s has no field %s\n", ds->label, ds->field);
            cvr_grid_destroy(g);
            status = 1;
            break;
        }
        cvr_tf_t *tf = malloc(sizeof *tf);
        if (!tf) {
            fprintf(stderr, "cvrd bench: out of memory\n");
            cvr_grid_destroy(g);
            status = 1;
            break;
        }
        cvr_tf_paper(tf, g->fields[field].range);
        const float lo = g->fields[field].range[0], hi = g->fields[field].range[1];
        double grid_mb = (double)g->n_vertices * (12.0 + 4.0 * g->nfields + (g->blank ? 1 : 0)) / 1e6;
        printf("== %s (%dx%dx%d, %s, range [%g, %g]%s)\n", ds->label, g->dims[0], g->dims[1], g->dims[2],
               ds->field, lo, hi, g->blank ? ", IBLANK" : "");
        phase_med_t all[2], one[2];
        for (int s = 0; s < nsizes && !status; s++) {
            int W = sizes[s][0], H = sizes[s][1];
            if (run_orbit(pool, threads, g, field, tf, W, H, views, &all[s], &err) ||
                run_orbit(pool, 1, g, field, tf, W, H, views, &one[s], &err)) {
                fprintf(stderr, "cvrd bench: %s: %s\n", ds->label, err.msg);
                status = 1;
            }
        }
        if (!status) {
            for (int s = 0; s < nsizes; s++) {
                int W = sizes[s][0], H = sizes[s][1];
                const phase_med_t *a = &all[s], *o = &one[s];
                int paper = W == 500 && H == 500 && ds->paper_total > 0;
                printf("\n  %dx%d, seconds (median)     cvr %d thr   cvr 1 thr%s\n", W, H, threads,
                       paper ? "   paper (R10000)" : "");
                const char *names[4] = { "First-Entry & Re-Entry", "Traversal & Interpolations",
                                         "Color & Opacity Compositing", "Total" };
                double va[4] = { a->entry, a->trav, a->comp, a->total }, vo[4] = { o->entry, o->trav, o->comp, o->total };
                double vp[4] = { ds->paper_entry, ds->paper_trav, ds->paper_comp, ds->paper_total };
                for (int r = 0; r < 4; r++) {
                    printf("  %-28s %10.4f  %10.4f", names[r], va[r] / 1e3, vo[r] / 1e3);
                    if (paper) printf("   %10.2f", vp[r]);
                    printf("\n");
                }
                printf("  rays hitting %.0f, cells visited %.0f, lost rays over the orbit %.0f\n", a->rays_hit,
                       a->cells, a->lost);
                printf("  speedup 1 -> %d threads: entry %.2fx, traversal %.2fx, compositing %.2fx, total %.2fx\n",
                       threads, o->entry / a->entry, o->trav / a->trav, o->comp / a->comp, o->total / a->total);
                printf("  1 thread, per (ray, cell) step: traversal %.1f ns, whole render %.1f ns; per hitting ray "
                       "%.2f us\n", o->ns_cell_trav, o->ns_cell_total, o->us_ray_total);
            }
            printf("\n  memory (MB)                  grid   per render%s\n",
                   ds->paper_300_mb > 0 ? "   paper total (300x300)" : "");
            for (int s = 0; s < nsizes; s++) {
                printf("  %4dx%-4d                  %7.2f   %10.2f", sizes[s][0], sizes[s][1], grid_mb,
                       all[s].bytes / 1e6);
                if (ds->paper_300_mb > 0 && sizes[s][0] == 300 && sizes[s][1] == 300)
                    printf("   %10.1f", ds->paper_300_mb);
                printf("\n");
            }
            if (ds->paper_total > 0)
                for (int s = 0; s < nsizes; s++)
                    if (sizes[s][0] == 300 && sizes[s][1] == 300)
                        printf("  300x300 render: cvr %.4f s (%d thr) vs paper %.2f s (1 R10000)\n",
                               all[s].total / 1e3, threads, ds->paper_300_s);
            if (ds->paper_1p > 0 && sizes[0][0] == 500)
                printf("  500x500 parallel: cvr 1 thr %.4f s -> %d thr %.4f s (%.2fx); paper 1 proc %.2f s -> "
                       "16 proc %.2f s (%.2fx)\n", one[0].total / 1e3, threads, all[0].total / 1e3,
                       one[0].total / all[0].total, ds->paper_1p, ds->paper_16p, ds->paper_1p / ds->paper_16p);
            printf("\n");
        }
        free(tf);
        cvr_grid_destroy(g);
        if (status) break;
    }
    if (!found && !status) {
        fprintf(stderr, "cvrd bench: unknown data set '%s' (bluntfin, loxpost, delta, combustor)\n", only);
        status = 2;
    }
    cvr_pool_destroy(pool);
    fflush(stdout);
    return status;
}
