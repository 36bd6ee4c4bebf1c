/* workbound.c CVRD WORKDIR - what one render may cost the others.
 *
 *   limit     sample_distance below the grid's diagonal / max_samples_per_ray
 *             (1e-30, 1e-6, just below) is a 400 limit_exceeded naming
 *             max_samples_per_ray, before any work; just above renders.
 *   fairness  two costly renders of a cube that fills the view (16 alike
 *             tiles each, a tile taking D >= 1.5 s, D measured first on
 *             this machine) keep both workers busy; a small render must
 *             come back within 3 D + 1 s while they still run (D: the
 *             longer of two such tiles rendered at once, as here; with the
 *             workers shared by job count it waited about 8 D).
 *   cancel    both costly clients hang up; the daemon must report both
 *             renders cancelled and its queue empty within 1 s (tiles
 *             already running used to finish first: up to D).
 * Every wait polls /metrics for progress, within a time bound; nothing
 * assumes a schedule.  One line per failure, exit 1.
 */
#include <arpa/inet.h>
#include <jansson.h>
#include <math.h>
#include <netinet/in.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <unistd.h>

#include "httpc.h"
#include "tucheck.h"

static httpc_daemon_t g_cvrd;
static httpc_t *g_h;

/* The value of the first /metrics line starting with `name ` (-1: none). */
static double metric(const char *name)
{
    httpc_reply_t r = { 0 };
    double v = -1;
    if (httpc_request(g_h, "GET", "/metrics", NULL, NULL, 0, &r) == 0 && r.status == 200 && r.body.p) {
        size_t k = strlen(name);
        for (const char *l = r.body.p; l && *l; l = strchr(l, '\n') ? strchr(l, '\n') + 1 : NULL)
            if (!strncmp(l, name, k) && l[k] == ' ') {
                v = atof(l + k + 1);
                break;
            }
    }
    httpc_reply_free(&r);
    return v;
}

/* Poll metric `name` every 10 ms until it equals want; the ms it took, or
 * -1 after limit_ms. */
static double wait_metric(const char *name, double want, double limit_ms)
{
    const double t0 = cvr_now_ms();
    for (;;) {
        if (metric(name) == want) return cvr_now_ms() - t0;
        if (cvr_now_ms() - t0 > limit_ms) return -1;
        usleep(10000);
    }
}

static int post(const char *path, const char *json, httpc_reply_t *r)
{
    return httpc_request(g_h, "POST", path, "application/json", json, strlen(json), r);
}

/* A render sent on a raw connection that is never read: the test hangs up
 * by closing it.  Returns the socket, or -1. */
static int send_raw(const char *url, const char *path, const char *json)
{
    int port = atoi(strrchr(url, ':') + 1);
    int fd = socket(AF_INET, SOCK_STREAM, 0);
    struct sockaddr_in a = { .sin_family = AF_INET, .sin_port = htons((uint16_t)port) };
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    if (fd < 0 || connect(fd, (struct sockaddr *)&a, sizeof a) != 0) {
        if (fd >= 0) close(fd);
        return -1;
    }
    char req[1024];
    int n = snprintf(req, sizeof req,
                     "POST %s HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
                     "Content-Length: %zu\r\n\r\n%s", path, strlen(json), json);
    if (write(fd, req, (size_t)n) != n) {
        close(fd);
        return -1;
    }
    return fd;
}

/* A calibration render on a connection of its own (its own thread). */
typedef struct calib {
    const char *url;
    char        body[512];
    long        status;
    double      ms;
} calib_t;

static void *calib_render(void *arg)
{
    calib_t *c = arg;
    httpc_t *h = httpc_create(c->url, 120);
    httpc_reply_t r = { 0 };
    const double t0 = cvr_now_ms();
    if (h && httpc_request(h, "POST", "/v1/grids/cube/render", "application/json", c->body, strlen(c->body), &r) == 0)
        c->status = r.status;
    c->ms = cvr_now_ms() - t0;
    httpc_reply_free(&r);
    httpc_destroy(h);
    return NULL;
}

static const char *CANCELED = "cvrd_renders_total{result=\"canceled\"}";
static const char *QUEUE = "cvrd_render_queue_depth";

int main(int argc, char **argv)
{
    if (argc != 3) {
        fprintf(stderr, "usage: workbound CVRD WORKDIR\n");
        return 2;
    }
    char log[4096], prefix[64];
    snprintf(log, sizeof log, "%s.log", argv[2]);
    snprintf(prefix, sizeof prefix, "/cvrwb%d-", (int)getpid());
    const char *args[] = { "--threads", "2", "--max-queue", "8", NULL };
    if (httpc_daemon_start(&g_cvrd, argv[1], prefix, args, log, 20) != 0) {
        fprintf(stderr, "FAIL cvrd did not start (log %s)\n", log);
        return 1;
    }
    g_h = httpc_create(g_cvrd.url, 120);
    httpc_reply_t r = { 0 };
    post("/v1/grids", "{\"id\":\"wing\",\"generator\":{\"name\":\"delta_wing\"}}", &r);
    TU_CHECK(r.status == 201, "create wing: %ld", r.status);
    post("/v1/grids", "{\"id\":\"box\",\"generator\":{\"name\":\"box\"}}", &r);
    TU_CHECK(r.status == 201, "create box: %ld", r.status);
    post("/v1/grids", "{\"id\":\"cube\",\"generator\":{\"name\":\"box\"}}", &r);
    TU_CHECK(r.status == 201, "create cube: %ld", r.status);
    httpc_request(g_h, "GET", "/v1/grids/wing", NULL, NULL, 0, &r);
    json_t *g = json_loads(r.body.p ? r.body.p : "", 0, NULL);
    json_t *b = json_object_get(g, "bounds");
    double d2 = 0;
    for (int a = 0; a < 3; a++) {
        const double e = json_number_value(json_array_get(b, 2 * a + 1)) - json_number_value(json_array_get(b, 2 * a));
        d2 += e * e;
    }
    json_decref(g);
    const double sd_min = sqrt(d2) / 4096;   /* CVR_MAX_SAMPLES_PER_RAY, API.md */
    TU_CHECK(sd_min > 0, "wing bounds");

    /* ---- limit --------------------------------------------------------- */
    const double refused[] = { 1e-30, 1e-6, 0.99 * sd_min };
    for (int i = 0; i < 3; i++) {
        char body[256];
        snprintf(body, sizeof body, "{\"width\":8,\"height\":8,\"sample_distance\":%.17g}", refused[i]);
        const double t0 = cvr_now_ms();
        post("/v1/grids/wing/render", body, &r);
        const double ms = cvr_now_ms() - t0;
        json_t *e = json_loads(r.body.p ? r.body.p : "", 0, NULL);
        const char *code = json_string_value(json_object_get(json_object_get(e, "error"), "code"));
        const char *lim = json_string_value(json_object_get(json_object_get(e, "error"), "limit"));
        const char *field = json_string_value(json_object_get(json_object_get(e, "error"), "field"));
        TU_CHECK(r.status == 400 && code && !strcmp(code, "limit_exceeded") && lim &&
                  !strcmp(lim, "max_samples_per_ray") && field && !strcmp(field, "sample_distance"),
              "sample_distance %g: %ld %.200s", refused[i], r.status, e ? r.body.p : "(not JSON)");
        TU_CHECK(ms < 5000, "sample_distance %g refused after %.0f ms", refused[i], ms);
        json_decref(e);
    }
    char sd[64];
    snprintf(sd, sizeof sd, "%.17g", 1.01 * sd_min);
    char body[512];
    snprintf(body, sizeof body, "{\"width\":8,\"height\":8,\"sample_distance\":%s}", sd);
    post("/v1/grids/wing/render", body, &r);
    TU_CHECK(r.status == 200, "sample_distance at the limit renders: %ld", r.status);
    /* The costly renders below: the unit cube (diagonal sqrt 3) filling the
     * view face-on, every ray through its whole depth, sampled at the limit. */
    snprintf(sd, sizeof sd, "%.17g", 1.01 * sqrt(3.0) / 4096);
#define COSTLY "{\"width\":%d,\"height\":%d,\"tile_size\":%d,\"sample_distance\":%s,\"camera\":{\"zoom\":3}}"

    /* ---- the cost of one costly tile on this machine --------------------- */
    /* Two one-tile renders at once, as the fairness case runs them (both
     * workers busy: the cores shared as they will be); D is the longer. */
    int S = 32;
    double D = 0;
    for (;; S *= 2) {
        calib_t cb[2];
        pthread_t th[2];
        int started = 0;
        for (int i = 0; i < 2; i++) {
            cb[i] = (calib_t){ .url = g_cvrd.url };
            snprintf(cb[i].body, sizeof cb[i].body, COSTLY, S, S, S, sd);
            if (pthread_create(&th[i], NULL, calib_render, &cb[i]) == 0) started++;
        }
        TU_CHECK(started == 2, "calibration threads");
        for (int i = 0; i < started; i++) pthread_join(th[i], NULL);
        D = fmax(cb[0].ms, cb[1].ms);
        TU_CHECK(cb[0].status == 200 && cb[1].status == 200, "calibration renders %d: %ld %ld", S, cb[0].status,
              cb[1].status);
        if (D >= 1500 || S == 256 || started != 2 || cb[0].status != 200 || cb[1].status != 200) break;
    }
    printf("one costly tile (two at once): %dx%d, %.0f ms\n", S, S, D);

    /* ---- fairness: a small render beside two costly ones ------------------ */
    snprintf(body, sizeof body, COSTLY, 4 * S, 4 * S, S, sd);
    const double canceled0 = metric(CANCELED);
    int fa = send_raw(g_cvrd.url, "/v1/grids/cube/render", body);
    int fb = send_raw(g_cvrd.url, "/v1/grids/cube/render", body);
    TU_CHECK(fa >= 0 && fb >= 0, "costly requests sent");
    TU_CHECK(wait_metric(QUEUE, 2, 10000) >= 0, "both costly renders admitted");
    usleep(200000);   /* past their projection and binning (milliseconds) */
    const double t0 = cvr_now_ms();
    post("/v1/grids/box/render", "{\"width\":32,\"height\":32}", &r);
    const double small_ms = cvr_now_ms() - t0;
    const double depth = metric(QUEUE);
    printf("small render beside two costly ones: %.0f ms (bound %.0f ms)\n", small_ms, 3 * D + 1000);
    TU_CHECK(r.status == 200, "small render: %ld", r.status);
    TU_CHECK(small_ms < 3 * D + 1000, "small render took %.0f ms beside two costly ones (one costly tile: %.0f ms)",
          small_ms, D);
    TU_CHECK(depth == 2, "the costly renders still run after the small one (queue %g)", depth);

    /* ---- cancel: both costly clients hang up ---------------------------- */
    close(fa);
    close(fb);
    const double t1 = cvr_now_ms();
    const double c_ms = wait_metric(CANCELED, canceled0 + 2, 30000);
    const double q_ms = wait_metric(QUEUE, 0, 30000);
    const double stop_ms = cvr_now_ms() - t1;
    printf("hang-up to both renders cancelled: %.0f ms, queue empty: %.0f ms\n", c_ms, stop_ms);
    TU_CHECK(c_ms >= 0 && q_ms >= 0, "the costly renders were not cancelled within 30 s");
    TU_CHECK(stop_ms < 1000, "cancelled renders held the workers %.0f ms after the hang-up (one tile: %.0f ms)",
          stop_ms, D);
    const double t2 = cvr_now_ms();
    post("/v1/grids/box/render", "{\"width\":32,\"height\":32}", &r);
    printf("small render after the cancel: %.0f ms\n", cvr_now_ms() - t2);
    TU_CHECK(r.status == 200, "small render after the cancel: %ld", r.status);

    httpc_reply_free(&r);
    httpc_destroy(g_h);
    int st = httpc_daemon_stop(&g_cvrd);
    TU_CHECK(st == 0, "cvrd exit status %d (log %s)", st, log);
    printf("workbound: %d checks, %d failures\n", tu_checks, tu_failures);
    return tu_failures != 0;
}
