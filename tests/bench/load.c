/* load.c - cvrd under a mixed load on loopback, for a bounded time.
 *
 *   load --cvrd PATH [--seconds 60] [--clients 8] [--work DIR] [--check]
 *        [--max-rss-growth MB]
 *
 * Starts its own cvrd (private --shm-prefix, 127.0.0.1, port 0), creates
 * the grids, then runs N client threads until the time is up.  The first
 * requests, across all threads, take each kind once (cheap ones first), so
 * that even a short run on a slow machine (sanitizers, a loaded host: a few
 * requests a client) has every kind; after that each thread picks its next
 * request at random (fixed seed per thread): renders of
 * three sizes (POST), GET renders, listings, vertex PUTs and DELETE +
 * re-create of its own grid; and among them slow clients (a request head
 * trickled over ~1.5 s) and hang-ups (a large render abandoned after
 * 50 ms).  It prints requests/s, p50/p99 per kind, the statuses of all
 * answers, and cvrd's RSS and open fds at the start and the end.
 * With --check it exits 1 unless every answer was the expected one (503
 * only for renders, the render queue's deliberate refusal), every kind
 * ran, and fds did not grow by more than 16 - the short run in the suite;
 * and, with --max-rss-growth, unless cvrd's RSS grew by at most MB (the
 * suite's release build: its allocator must not hoard freed blocks).
 */
#include <arpa/inet.h>
#include <dirent.h>
#include <errno.h>
#include <math.h>
#include <netinet/in.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#include "httpc.h"

enum { K_SMALL, K_MEDIUM, K_LARGE, K_GET, K_LIST, K_PUT, K_DELETE, K_CREATE, K_SLOW, K_HANGUP, NKINDS };
static const char *const KIND[NKINDS] = { "render 64x64", "render 256x256", "render 512x512", "GET render 128",
                                          "GET /v1/grids", "PUT vertices", "DELETE grid", "POST grid",
                                          "slow client", "hang-up" };

#define MAXSTATUS 600

typedef struct kind_stats {
    double *ms;
    int     n, cap;
} kind_stats_t;

typedef struct client {
    int          k;
    const char  *url;
    int          port;
    double       until_ms;
    kind_stats_t kinds[NKINDS];
    long         status[NKINDS][MAXSTATUS];   /* [kind][status], 0 = no answer */
    long         unexpected;
    unsigned     seed;
} client_t;

static float *g_vertices;    /* the per-client grid's vertices, once */
/* The kinds the first requests take, one each (DELETE brings its POST). */
static const int FIRST[] = { K_LIST, K_SMALL, K_GET, K_PUT, K_DELETE, K_SLOW, K_HANGUP, K_MEDIUM, K_LARGE };
static atomic_int g_started;   /* requests begun, all clients */
static size_t g_vbytes;

static void record(client_t *c, int kind, long status, double ms)
{
    kind_stats_t *s = &c->kinds[kind];
    if (s->n == s->cap) s->ms = realloc(s->ms, (size_t)(s->cap = s->cap * 2 + 256) * sizeof *s->ms);
    s->ms[s->n++] = ms;
    c->status[kind][status >= 0 && status < MAXSTATUS ? status : 0]++;
    int want = kind == K_DELETE ? 204 : kind == K_CREATE ? 201 : 200;
    int ok = status == want || (status == 503 && kind <= K_GET) || (kind == K_HANGUP && status == 0);
    if (!ok) c->unexpected++;
}

static int raw_connect(int port)
{
    int fd = socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
    struct sockaddr_in a = { .sin_family = AF_INET, .sin_port = htons((uint16_t)port) };
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    if (fd >= 0 && connect(fd, (struct sockaddr *)&a, sizeof a) != 0) {
        close(fd);
        fd = -1;
    }
    return fd;
}

static void sleep_ms(int ms)
{
    struct timespec ts = { ms / 1000, (ms % 1000) * 1000000L };
    nanosleep(&ts, NULL);
}

/* A client that trickles its head over ~1.5 s (well within the header
 * timeout), then reads the answer's status. */
static long slow_request(int port)
{
    int fd = raw_connect(port);
    if (fd < 0) return 0;
    const char *parts[] = { "GET /healthz HTTP/1.1\r\n", "Host: x\r\n", "X-Slow: 1\r\n", "Connection: close\r\n\r\n" };
    for (int i = 0; i < 4; i++) {
        if (send(fd, parts[i], strlen(parts[i]), MSG_NOSIGNAL) < 0) break;
        if (i < 3) sleep_ms(500);
    }
    char buf[256] = "";
    ssize_t n = recv(fd, buf, sizeof buf - 1, 0);
    close(fd);
    long st = 0;
    if (n > 12) sscanf(buf, "HTTP/1.%*d %ld", &st);
    return st;
}

/* A client that asks for a large render and hangs up after 50 ms. */
static long hangup_request(int port)
{
    int fd = raw_connect(port);
    if (fd < 0) return -1;
    const char *body = "{\"grid\":\"wb\",\"width\":1024,\"height\":1024,\"sample_distance\":0.002}";
    char head[256];
    snprintf(head, sizeof head, "POST /v1/render HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                                "Content-Length: %zu\r\n\r\n", strlen(body));
    send(fd, head, strlen(head), MSG_NOSIGNAL);
    send(fd, body, strlen(body), MSG_NOSIGNAL);
    sleep_ms(50);
    close(fd);
    return 0;   /* no answer, by design */
}

static void *client_main(void *arg)
{
    client_t *c = arg;
    httpc_t *h = httpc_create(c->url, 60);
    httpc_reply_t r = { 0 };
    char path[128], body[256];
    int have_grid = 1;
    while (cvr_now_ms() < c->until_ms) {
        const int nth = atomic_fetch_add(&g_started, 1);
        int pick = (int)(rand_r(&c->seed) % 100), kind;
        /* mix: renders 40%, GET renders 12%, listings 12%, PUTs 14%,
         * delete + re-create 8%, slow clients 8%, hang-ups 6% */
        if (pick < 20) kind = K_SMALL;
        else if (pick < 32) kind = K_MEDIUM;
        else if (pick < 40) kind = K_LARGE;
        else if (pick < 52) kind = K_GET;
        else if (pick < 64) kind = K_LIST;
        else if (pick < 78) kind = K_PUT;
        else if (pick < 86) kind = K_DELETE;
        else if (pick < 94) kind = K_SLOW;
        else kind = K_HANGUP;
        if (nth < (int)(sizeof FIRST / sizeof FIRST[0])) kind = FIRST[nth];
        double t0 = cvr_now_ms();
        long st = 0;
        int rc = 0;
        switch (kind) {
        case K_SMALL:
        case K_MEDIUM:
        case K_LARGE: {
            int w = kind == K_SMALL ? 64 : kind == K_MEDIUM ? 256 : 512;
            snprintf(body, sizeof body, "{\"grid\":\"%s\",\"width\":%d,\"height\":%d,\"camera\":{\"azimuth\":%d}}",
                     kind == K_SMALL ? "box" : "wb", w, w, (int)(rand_r(&c->seed) % 360));
            rc = httpc_request(h, "POST", "/v1/render", "application/json", body, strlen(body), &r);
            break;
        }
        case K_GET:
            snprintf(path, sizeof path, "/v1/render?grid=box&width=128&height=128");
            rc = httpc_request(h, "GET", path, NULL, NULL, 0, &r);
            break;
        case K_LIST: rc = httpc_request(h, "GET", "/v1/grids", NULL, NULL, 0, &r); break;
        case K_PUT:
            if (!have_grid) continue;
            snprintf(path, sizeof path, "/v1/grids/c%d/vertices", c->k);
            rc = httpc_request(h, "PUT", path, "application/octet-stream", g_vertices, g_vbytes, &r);
            break;
        case K_DELETE:
            snprintf(path, sizeof path, "/v1/grids/c%d", c->k);
            rc = httpc_request(h, "DELETE", path, NULL, NULL, 0, &r);
            st = rc ? 0 : r.status;
            record(c, K_DELETE, st, cvr_now_ms() - t0);
            have_grid = st != 204;
            snprintf(body, sizeof body, "{\"id\":\"c%d\",\"generator\":{\"name\":\"warped_box\",\"dims\":[24,24,24]}}", c->k);
            t0 = cvr_now_ms();
            rc = httpc_request(h, "POST", "/v1/grids", "application/json", body, strlen(body), &r);
            kind = K_CREATE;
            if (!rc && r.status == 201) have_grid = 1;
            break;
        case K_SLOW: st = slow_request(c->port); break;
        case K_HANGUP: st = hangup_request(c->port); break;
        }
        if (kind != K_SLOW && kind != K_HANGUP) st = rc ? 0 : r.status;
        record(c, kind, st, cvr_now_ms() - t0);
        if (st == 503) sleep_ms(100);   /* the Retry-After of a polite client, shortened */
    }
    httpc_reply_free(&r);
    httpc_destroy(h);
    return NULL;
}

/* VmRSS of pid in KiB, and its open fds. */
static void proc_usage(pid_t pid, long *rss_kib, int *fds)
{
    char p[64], line[256];
    *rss_kib = -1;
    *fds = -1;
    snprintf(p, sizeof p, "/proc/%d/status", (int)pid);
    FILE *f = fopen(p, "r");
    if (f) {
        while (fgets(line, sizeof line, f))
            if (!strncmp(line, "VmRSS:", 6)) *rss_kib = atol(line + 6);
        fclose(f);
    }
    snprintf(p, sizeof p, "/proc/%d/fd", (int)pid);
    DIR *d = opendir(p);
    if (d) {
        int n = 0;
        struct dirent *e;
        while ((e = readdir(d))) n += e->d_name[0] != '.';
        closedir(d);
        *fds = n;
    }
}

static int cmp_d(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return x < y ? -1 : x > y;
}

static double pct(double *s, int n, double q)
{
    int r = (int)ceil(q * n) - 1;
    return s[r < 0 ? 0 : r];
}

int main(int argc, char **argv)
{
    const char *cvrd = NULL, *work = "load.work";
    double seconds = 60;
    int nclients = 8, check = 0;
    long max_growth_mb = -1;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--cvrd") && i + 1 < argc) cvrd = argv[++i];
        else if (!strcmp(argv[i], "--seconds") && i + 1 < argc) seconds = atof(argv[++i]);
        else if (!strcmp(argv[i], "--clients") && i + 1 < argc) nclients = atoi(argv[++i]);
        else if (!strcmp(argv[i], "--work") && i + 1 < argc) work = argv[++i];
        else if (!strcmp(argv[i], "--check")) check = 1;
        else if (!strcmp(argv[i], "--max-rss-growth") && i + 1 < argc) max_growth_mb = atol(argv[++i]);
        else cvrd = NULL, i = argc;
    }
    if (!cvrd || seconds <= 0 || seconds > 600 || nclients < 1 || nclients > 64 || max_growth_mb > 100000) {
        fprintf(stderr, "usage: load --cvrd PATH [--seconds 1..600] [--clients 1..64] [--work DIR] [--check]"
                        " [--max-rss-growth MB]\n");
        return 2;
    }
    mkdir(work, 0755);
    char log[512], prefix[64];
    snprintf(log, sizeof log, "%s/cvrd.log", work);
    snprintf(prefix, sizeof prefix, "/cvrd-load-%d-", (int)getpid());
    httpc_daemon_t d;
    if (httpc_daemon_start(&d, cvrd, prefix, NULL, log, 30)) {
        fprintf(stderr, "load: cvrd did not start (see %s)\n", log);
        return 1;
    }
    int port = atoi(strrchr(d.url, ':') + 1);
    httpc_t *h = httpc_create(d.url, 60);
    httpc_reply_t r = { 0 };
    int setup_ok = 1;
    char body[256];
    const char *grids[] = { "{\"id\":\"box\",\"generator\":{\"name\":\"box\"}}",
                            "{\"id\":\"wb\",\"generator\":{\"name\":\"warped_box\",\"dims\":[40,40,40]}}" };
    for (int i = 0; i < 2; i++)
        setup_ok &= !httpc_request(h, "POST", "/v1/grids", "application/json", grids[i], strlen(grids[i]), &r) &&
                    r.status == 201;
    for (int k = 0; k < nclients; k++) {
        snprintf(body, sizeof body, "{\"id\":\"c%d\",\"generator\":{\"name\":\"warped_box\",\"dims\":[24,24,24]}}", k);
        setup_ok &= !httpc_request(h, "POST", "/v1/grids", "application/json", body, strlen(body), &r) &&
                    r.status == 201;
    }
    setup_ok &= !httpc_request(h, "GET", "/v1/grids/c0/vertices", NULL, NULL, 0, &r) && r.status == 200;
    if (!setup_ok) {
        fprintf(stderr, "load: setting up the grids failed (HTTP %ld)\n", r.status);
        httpc_daemon_stop(&d);
        return 1;
    }
    g_vbytes = r.body.n;
    g_vertices = malloc(g_vbytes);
    memcpy(g_vertices, r.body.p, g_vbytes);
    long rss0, rss1;
    int fds0, fds1;
    proc_usage(d.pid, &rss0, &fds0);

    client_t *c = calloc((size_t)nclients, sizeof *c);
    pthread_t *th = calloc((size_t)nclients, sizeof *th);
    double t0 = cvr_now_ms();
    for (int k = 0; k < nclients; k++) {
        c[k] = (client_t){ .k = k, .url = d.url, .port = port, .until_ms = t0 + seconds * 1e3, .seed = 1234u + (unsigned)k };
        pthread_create(&th[k], NULL, client_main, &c[k]);
    }
    for (int k = 0; k < nclients; k++) pthread_join(th[k], NULL);
    double wall_s = (cvr_now_ms() - t0) / 1e3;
    sleep_ms(500);   /* hang-ups and slow clients: let their connections close */
    httpc_request(h, "GET", "/healthz", NULL, NULL, 0, &r);
    long healthz = r.status;
    proc_usage(d.pid, &rss1, &fds1);

    printf("load: %d clients for %.1f s against %s\n\n", nclients, wall_s, d.url);
    printf("%-16s %8s %8s %10s %10s  statuses\n", "kind", "count", "req/s", "p50 ms", "p99 ms");
    long total = 0, unexpected = 0, total503 = 0;
    int kinds_run = 0;
    for (int kind = 0; kind < NKINDS; kind++) {
        int n = 0;
        for (int k = 0; k < nclients; k++) n += c[k].kinds[kind].n;
        double *all = malloc((size_t)(n ? n : 1) * sizeof *all);
        int m = 0;
        long st[MAXSTATUS] = { 0 };
        for (int k = 0; k < nclients; k++) {
            if (c[k].kinds[kind].n) memcpy(all + m, c[k].kinds[kind].ms, (size_t)c[k].kinds[kind].n * sizeof *all);
            m += c[k].kinds[kind].n;
            for (int s = 0; s < MAXSTATUS; s++) st[s] += c[k].status[kind][s];
        }
        qsort(all, (size_t)n, sizeof *all, cmp_d);
        char sts[200] = "";
        for (int s = 0; s < MAXSTATUS; s++)
            if (st[s]) snprintf(sts + strlen(sts), sizeof sts - strlen(sts), "%s%d:%ld", sts[0] ? " " : "",
                                s, st[s]);
        printf("%-16s %8d %8.1f %10.1f %10.1f  %s\n", KIND[kind], n, n / wall_s, n ? pct(all, n, 0.5) : 0,
               n ? pct(all, n, 0.99) : 0, sts);
        total += n;
        total503 += st[503];
        kinds_run += n > 0;
        free(all);
    }
    for (int k = 0; k < nclients; k++) unexpected += c[k].unexpected;
    printf("\n%ld requests, %.1f req/s; %ld deliberate 503 (render queue full); %ld unexpected answers\n", total,
           total / wall_s, total503, unexpected);
    printf("cvrd: RSS %ld -> %ld KiB, fds %d -> %d; /healthz afterwards %ld\n", rss0, rss1, fds0, fds1, healthz);
    int st = httpc_daemon_stop(&d);
    int ok = unexpected == 0 && kinds_run == NKINDS && fds1 >= 0 && fds1 <= fds0 + 16 && healthz == 200 && st == 0;
    if (max_growth_mb >= 0 && (rss0 < 0 || rss1 < 0 || rss1 - rss0 > max_growth_mb * 1024)) {
        printf("cvrd's RSS grew by %ld KiB, more than %ld MB\n", rss1 - rss0, max_growth_mb);
        ok = 0;
    }
    if (check) printf("%s\n", ok ? "1 passed, 0 failed" : "0 passed, 1 failed");
    httpc_reply_free(&r);
    httpc_destroy(h);
    for (int k = 0; k < nclients; k++)
        for (int kind = 0; kind < NKINDS; kind++) free(c[k].kinds[kind].ms);
    free(c);
    free(th);
    free(g_vertices);
    return check && !ok ? 1 : 0;
}
