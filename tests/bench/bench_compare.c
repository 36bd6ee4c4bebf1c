/* bench_compare.c - two cvrd builds side by side, through the daemon.
 *
 *   bench_compare --cvrd NEW [--compare OLD] [--data DIR] [--size WxH] [--threads N]
 *                 [--views N] [--rounds N] [--big-views N] [--frames N] [--only LIST]
 *
 * Starts one daemon per build (127.0.0.1, port 0, a private --shm-prefix
 * each, the same --threads), loads the same grids into both and renders
 * the same requests on both, interleaved: for every view, round after
 * round, one render on each, alternating which goes first, so machine
 * noise (other jobs on a shared box) falls on both alike.  Renders are
 * warm (one untimed render per data set and daemon first) and use the
 * default transfer function (Cool to Warm over the field's range, opacity
 * 0 -> 0.5), the orbit of `cvrd bench` (azimuth 0, 360/N, ... at elevation
 * 20).  Printed, per data set: medians of the core render (X-Cvr-Time-Render)
 * and of the round trip, old / new; the phases (X-Cvr-Time-*); memory per
 * render (`cvrd render --stats` bytes, and the peak RSS of that process);
 * then deform-and-render on Blunt Fin: PUT /v1/grids/{id}/vertices (binary
 * float32) + POST /v1/grids/{id}/render per frame, frames per second.
 * Without --compare it measures one build alone.
 *
 * Data sets (--only takes a comma list): bluntfin (density), loxpost
 * (velocity_magnitude), delta (the Delta Wing stand-in, scalar), warped256
 * (warped_box 256^3 = 16.7M vertices; --big-views views, one round).
 */
#include <fcntl.h>
#include <jansson.h>
#include <math.h>
#include <spawn.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include "httpc.h"
#include "median.h"

extern char **environ;

typedef struct dataset {
    const char *name, *label, *field;
    const char *xyz, *q;   /* PLOT3D files under --data, or NULL */
    const char *gen;       /* generator source JSON, or NULL */
    int         big;       /* long renders: --big-views views, one round */
} dataset_t;

static const dataset_t SETS[] = {
    { "bluntfin", "Blunt Fin", "density", "bluntfin/bluntfinxyz.bin", "bluntfin/bluntfinq.bin", NULL, 0 },
    { "loxpost", "LOX Post", "velocity_magnitude", "lox-post/postxyz.bin", "lox-post/postq.bin", NULL, 0 },
    { "delta", "Delta Wing stand-in", "scalar", NULL, NULL, "{\"name\":\"delta_wing\"}", 0 },
    { "warped256", "warped_box 256^3", "scalar", NULL, NULL, "{\"name\":\"warped_box\",\"dims\":[256,256,256]}", 1 },
};
#define NSETS ((int)(sizeof SETS / sizeof SETS[0]))

typedef struct side {
    const char    *cvrd;
    httpc_daemon_t d;
    httpc_t       *h;
} side_t;

/* One timed request's numbers. */
typedef struct sample {
    double rt, core, entry, trav, comp, enc;
} sample_t;

/* Median of one field of samples[0..n). */
static double med_of(const sample_t *s, int n, size_t off)
{
    double *v = malloc((size_t)n * sizeof *v);
    for (int i = 0; i < n; i++) v[i] = *(const double *)((const char *)&s[i] + off);
    double m = bench_median(v, n);
    free(v);
    return m;
}
#define MED(s, n, f) med_of(s, n, offsetof(sample_t, f))

/* A request that must succeed: 0, or -1 with a line on stderr. */
static int call(side_t *sd, const char *method, const char *path, const char *ctype, const void *body, size_t len,
                httpc_reply_t *r)
{
    if (httpc_request(sd->h, method, path, ctype, body, len, r)) return -1;
    if (r->status >= 300) {
        fprintf(stderr, "bench_compare: %s: %s %s: HTTP %ld %.300s\n", sd->cvrd, method, path, r->status,
                r->body.p ? r->body.p : "");
        return -1;
    }
    return 0;
}

static int render(side_t *sd, const char *body, sample_t *s)
{
    httpc_reply_t r = { 0 };
    double t0 = cvr_now_ms();
    int rc = call(sd, "POST", "/v1/render", "application/json", body, strlen(body), &r);
    s->rt = cvr_now_ms() - t0;
    s->core = r.render_ms, s->entry = r.entry_ms, s->trav = r.traversal_ms, s->comp = r.composite_ms;
    s->enc = r.encode_ms;
    httpc_reply_free(&r);
    return rc;
}

/* `cvrd render --stats` of the data set at azimuth 30: the render's own
 * byte count and the process's peak RSS (MB).  0 or -1. */
static int render_memory(const char *cvrd, const char *data, const dataset_t *ds, int W, int H, int threads,
                         double *bytes_mb, double *rss_mb)
{
    char req[] = "/tmp/cvr-compare-req-XXXXXX", png[64], th[16];
    int fd = mkstemp(req);
    if (fd < 0) return -1;
    FILE *f = fdopen(fd, "w");
    if (ds->gen) fprintf(f, "{\"grid\":{\"generator\":%s}", ds->gen);
    else fprintf(f, "{\"grid\":{\"plot3d\":{\"xyz\":\"%s/%s\",\"q\":\"%s/%s\"}}", data, ds->xyz, data, ds->q);
    fprintf(f, ",\"field\":\"%s\",\"width\":%d,\"height\":%d,\"camera\":{\"azimuth\":30,\"elevation\":20}}\n",
            ds->field, W, H);
    fclose(f);
    snprintf(png, sizeof png, "%s.png", req);
    snprintf(th, sizeof th, "%d", threads);
    char *argv[] = { (char *)cvrd, "render", req, "-o", png, "--stats", "--threads", th, NULL };
    int pfd[2];
    if (pipe(pfd)) return -1;
    posix_spawn_file_actions_t fa;
    posix_spawn_file_actions_init(&fa);
    posix_spawn_file_actions_adddup2(&fa, pfd[1], 1);
    posix_spawn_file_actions_addclose(&fa, pfd[0]);
    pid_t pid;
    int bad = posix_spawn(&pid, cvrd, &fa, NULL, argv, environ);
    posix_spawn_file_actions_destroy(&fa);
    close(pfd[1]);
    char out[4096] = { 0 };
    size_t n = 0;
    for (ssize_t k; !bad && n < sizeof out - 1 && (k = read(pfd[0], out + n, sizeof out - 1 - n)) > 0;) n += (size_t)k;
    close(pfd[0]);
    int st = -1;
    struct rusage ru;
    if (!bad && wait4(pid, &st, 0, &ru) != pid) st = -1;
    unlink(req);
    unlink(png);
    if (bad || st != 0) {
        fprintf(stderr, "bench_compare: %s render %s failed\n", cvrd, ds->name);
        return -1;
    }
    json_error_t je;
    json_t *j = json_loads(out, JSON_DISABLE_EOF_CHECK, &je);
    *bytes_mb = json_number_value(json_object_get(j, "bytes")) / 1e6;
    json_decref(j);
    *rss_mb = ru.ru_maxrss / 1024.0;
    return 0;
}

/* The grid of ds in both daemons as id ds->name; 0 or -1. */
static int load(side_t *sides, int nsides, const dataset_t *ds)
{
    char body[1024], path[128];
    if (ds->gen) snprintf(body, sizeof body, "{\"id\":\"%s\",\"generator\":%s}", ds->name, ds->gen);
    else
        snprintf(body, sizeof body, "{\"id\":\"%s\",\"plot3d\":{\"xyz\":\"%s\",\"q\":\"%s\"}}", ds->name, ds->xyz,
                 ds->q);
    snprintf(path, sizeof path, "/v1/grids/%s", ds->name);
    for (int s = 0; s < nsides; s++) {
        httpc_reply_t r = { 0 };
        httpc_request(sides[s].h, "DELETE", path, NULL, NULL, 0, &r);   /* a leftover of an earlier set */
        int rc = call(&sides[s], "POST", "/v1/grids", "application/json", body, strlen(body), &r);
        httpc_reply_free(&r);
        if (rc) return -1;
    }
    return 0;
}

static void unload(side_t *sides, int nsides, const dataset_t *ds)
{
    char path[128];
    snprintf(path, sizeof path, "/v1/grids/%s", ds->name);
    for (int s = 0; s < nsides; s++) {
        httpc_reply_t r = { 0 };
        httpc_request(sides[s].h, "DELETE", path, NULL, NULL, 0, &r);
        httpc_reply_free(&r);
    }
}

static void render_body(char *b, size_t cap, const dataset_t *ds, int W, int H, double az)
{
    snprintf(b, cap,
             "{\"grid\":\"%s\",\"field\":\"%s\",\"width\":%d,\"height\":%d,"
             "\"camera\":{\"azimuth\":%.6g,\"elevation\":20}}",
             ds->name, ds->field, W, H, az);
}

/* The orbit on every side, interleaved; samples[s][0..*n). */
static int orbit(side_t *sides, int nsides, const dataset_t *ds, int W, int H, int views, int rounds,
                 sample_t *samples[2], int *n)
{
    char body[1024];
    sample_t warm;
    render_body(body, sizeof body, ds, W, H, 0);
    for (int s = 0; s < nsides; s++)
        if (render(&sides[s], body, &warm)) return -1;
    *n = 0;
    for (int v = 0; v < views; v++) {
        render_body(body, sizeof body, ds, W, H, 360.0 * v / views);
        for (int r = 0; r < rounds; r++, (*n)++)
            for (int k = 0; k < nsides; k++) {
                int s = (v + r + k) % nsides;   /* who goes first alternates */
                if (render(&sides[s], body, &samples[s][*n])) return -1;
            }
    }
    return 0;
}

/* Deform-and-render frames on Blunt Fin (grid "bluntfin" loaded): per
 * frame PUT the bent vertices, then render; per side the frame times. */
static int deform(side_t *sides, int nsides, int W, int H, int frames, double *ft[2], double *put[2])
{
    httpc_reply_t r = { 0 };
    if (call(&sides[0], "GET", "/v1/grids/bluntfin/vertices", NULL, NULL, 0, &r)) return -1;
    size_t nf = r.body.n / 4;
    float *base = malloc(nf * sizeof *base), *xyz = malloc(nf * sizeof *xyz);
    memcpy(base, r.body.p, nf * sizeof *base);
    char body[1024];
    snprintf(body, sizeof body,
             "{\"field\":\"density\",\"width\":%d,\"height\":%d,\"camera\":{\"azimuth\":30,\"elevation\":20}}", W,
             H);
    int rc = 0;
    for (int f = -1; f < frames && !rc; f++) {   /* f = -1: warm-up */
        double ph = 2 * M_PI * (f < 0 ? 0 : f) / 36.0;
        for (size_t v = 0; v < nf / 3; v++) {
            float x = base[3 * v], y = base[3 * v + 1], z = base[3 * v + 2];
            xyz[3 * v] = x;
            xyz[3 * v + 1] = y + 0.15f * (float)sin(ph) * (z / 6.0f) * (z / 6.0f);
            xyz[3 * v + 2] = z + 0.05f * (float)sin(ph + 0.3 * x);
        }
        for (int k = 0; k < nsides && !rc; k++) {
            int s = (f + 1 + k) % nsides;
            double t0 = cvr_now_ms();
            rc = call(&sides[s], "PUT", "/v1/grids/bluntfin/vertices", "application/octet-stream", xyz,
                      nf * sizeof *xyz, &r);
            double t1 = cvr_now_ms();
            if (!rc) rc = call(&sides[s], "POST", "/v1/grids/bluntfin/render", "application/json", body, strlen(body), &r);
            if (f >= 0) ft[s][f] = cvr_now_ms() - t0, put[s][f] = t1 - t0;
        }
    }
    free(base);
    free(xyz);
    httpc_reply_free(&r);
    return rc;
}

static void usage(FILE *f)
{
    fputs("usage: bench_compare --cvrd NEW [--compare OLD] [--data DIR] [--size WxH] [--threads N]\n"
          "                     [--views N] [--rounds N] [--big-views N] [--frames N] [--only LIST]\n"
          "  Runs one daemon per build and renders the same orbit on both, interleaved (medians;\n"
          "  ratio = old / new).  Data sets: bluntfin, loxpost, delta, warped256 (LIST: comma list).\n"
          "  Defaults: --data ../shared/data (or $CVR_DATA_DIR), 500x500, one thread per core,\n"
          "  36 views x 3 rounds, 12 views x 1 round for warped256, 60 deform frames.\n", f);
}

int main(int argc, char **argv)
{
    const char *data = getenv("CVR_DATA_DIR"), *only = NULL;
    side_t sides[2] = { { 0 }, { 0 } };   /* [0] new, [1] old */
    int W = 500, H = 500, threads = 0, views = 36, rounds = 3, big_views = 12, frames = 60;
    if (!data) data = "../shared/data";
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--help")) {
            usage(stdout);
            return 0;
        }
        if (!v) {
            usage(stderr);
            return 2;
        }
        i++;
        if (!strcmp(a, "--cvrd")) sides[0].cvrd = v;
        else if (!strcmp(a, "--compare")) sides[1].cvrd = v;
        else if (!strcmp(a, "--data")) data = v;
        else if (!strcmp(a, "--only")) only = v;
        else if (!strcmp(a, "--threads")) threads = atoi(v);
        else if (!strcmp(a, "--views")) views = atoi(v);
        else if (!strcmp(a, "--rounds")) rounds = atoi(v);
        else if (!strcmp(a, "--big-views")) big_views = atoi(v);
        else if (!strcmp(a, "--frames")) frames = atoi(v);
        else if (!strcmp(a, "--size")) {
            if (sscanf(v, "%dx%d", &W, &H) != 2) W = -1;
        } else {
            usage(stderr);
            return 2;
        }
    }
    if (!sides[0].cvrd || W < 1 || H < 1 || W > 8192 || H > 8192 || views < 1 || views > 360 || rounds < 1 ||
        rounds > 20 || big_views < 1 || big_views > 360 || frames < 0 || frames > 10000 || threads < 0) {
        usage(stderr);
        return 2;
    }
    if (threads == 0) threads = (int)sysconf(_SC_NPROCESSORS_ONLN);
    const int nsides = sides[1].cvrd ? 2 : 1;
    curl_global_init(CURL_GLOBAL_ALL);
    int rc = 1;
    char th[16];
    snprintf(th, sizeof th, "%d", threads);
    const char *args[] = { "--data-dir", data, "--threads", th, "--max-vertices", "16777216", NULL };
    for (int s = 0; s < nsides; s++) {
        char prefix[64], log[64];
        snprintf(prefix, sizeof prefix, "/cvrd-compare-%d-%d-", (int)getpid(), s);
        snprintf(log, sizeof log, "/tmp/cvrd-compare-%d-%d.log", (int)getpid(), s);
        if (httpc_daemon_start(&sides[s].d, sides[s].cvrd, prefix, args, log, 20.0)) {
            fprintf(stderr, "bench_compare: %s did not start (log %s)\n", sides[s].cvrd, log);
            goto out;
        }
        if (!(sides[s].h = httpc_create(sides[s].d.url, 600L))) goto out;
    }
    printf("bench_compare: %dx%d, %d render threads per daemon, default transfer function, warm renders\n", W, H,
           threads);
    printf("  new: %s\n", sides[0].cvrd);
    if (nsides == 2) printf("  old: %s\n", sides[1].cvrd);
    printf("  medians over %d views x %d rounds (warped256: %d x 1), old and new interleaved\n\n", views, rounds,
           big_views);
    printf("%-20s %-12s %9s %9s %7s   %9s %9s %7s   %s\n", "data set", "", "old ms", "new ms", "ratio", "old rt",
           "new rt", "ratio", "new phases: entry / traversal / composite / encode ms");
    int bad = 0;
    for (int d = 0; d < NSETS && !bad; d++) {
        const dataset_t *ds = &SETS[d];
        if (only && !strstr(only, ds->name)) continue;
        int nv = ds->big ? big_views : views, nr = ds->big ? 1 : rounds, n = 0;
        sample_t *smp[2] = { calloc((size_t)nv * nr, sizeof(sample_t)), calloc((size_t)nv * nr, sizeof(sample_t)) };
        if (load(sides, nsides, ds) || orbit(sides, nsides, ds, W, H, nv, nr, smp, &n)) {
            bad = 1;
        } else {
            double core[2], rt[2];
            for (int s = 0; s < nsides; s++) core[s] = MED(smp[s], n, core), rt[s] = MED(smp[s], n, rt);
            if (nsides == 2)
                printf("%-20s %-12s %9.2f %9.2f %6.2fx   %9.2f %9.2f %6.2fx   ", ds->label, "render", core[1],
                       core[0], core[1] / core[0], rt[1], rt[0], rt[1] / rt[0]);
            else
                printf("%-20s %-12s %9s %9.2f %7s   %9s %9.2f %7s   ", ds->label, "render", "", core[0], "", "",
                       rt[0], "");
            printf("%.2f / %.2f / %.2f / %.2f\n", MED(smp[0], n, entry), MED(smp[0], n, trav), MED(smp[0], n, comp),
                   MED(smp[0], n, enc));
            if (nsides == 2)
                printf("%-20s %-12s %62s %.2f / %.2f / %.2f / %.2f\n", "", "", "old phases:", MED(smp[1], n, entry),
                       MED(smp[1], n, trav), MED(smp[1], n, comp), MED(smp[1], n, enc));
            double mb[2], rss[2];
            int ok = 1;
            for (int s = 0; s < nsides && ok; s++)
                ok = !render_memory(sides[s].cvrd, data, ds, W, H, threads, &mb[s], &rss[s]);
            if (ok && nsides == 2)
                printf("%-20s %-12s %9.1f %9.1f %6.2fx   %9.1f %9.1f %6.2fx   (MB: render bytes, then peak RSS of "
                       "cvrd render)\n", "", "memory", mb[1], mb[0], mb[1] / mb[0], rss[1], rss[0], rss[1] / rss[0]);
            else if (ok)
                printf("%-20s %-12s %9s %9.1f %7s   %9s %9.1f %7s   (MB)\n", "", "memory", "", mb[0], "", "", rss[0],
                       "");
            if (!strcmp(ds->name, "bluntfin") && frames > 0) {
                double *ft[2] = { calloc((size_t)frames, sizeof(double)), calloc((size_t)frames, sizeof(double)) };
                double *put[2] = { calloc((size_t)frames, sizeof(double)), calloc((size_t)frames, sizeof(double)) };
                if (deform(sides, nsides, W, H, frames, ft, put)) {
                    bad = 1;
                } else {
                    double fps[2], med[2], pm[2];
                    for (int s = 0; s < nsides; s++) {
                        double sum = 0;
                        for (int f = 0; f < frames; f++) sum += ft[s][f];
                        fps[s] = frames / (sum / 1e3);
                        med[s] = bench_median(ft[s], frames);
                        pm[s] = bench_median(put[s], frames);
                    }
                    if (nsides == 2)
                        printf("%-20s %-12s %9.2f %9.2f %6.2fx   %9.2f %9.2f %6.2fx   (frames/s; frame ms = PUT "
                               "vertices + render; PUT %.2f / %.2f ms)\n", "", "deform fps", fps[1], fps[0],
                               fps[0] / fps[1], med[1], med[0], med[1] / med[0], pm[1], pm[0]);
                    else
                        printf("%-20s %-12s %9s %9.2f %7s   %9s %9.2f %7s   (frames/s, frame ms; PUT %.2f ms)\n", "",
                               "deform fps", "", fps[0], "", "", med[0], "", pm[0]);
                }
                for (int s = 0; s < 2; s++) free(ft[s]), free(put[s]);
            }
            fflush(stdout);
        }
        unload(sides, nsides, ds);
        free(smp[0]);
        free(smp[1]);
    }
    rc = bad;
out:
    for (int s = 0; s < 2; s++) {
        httpc_destroy(sides[s].h);
        httpc_daemon_stop(&sides[s].d);
    }
    curl_global_cleanup();
    return rc;
}
