/* serve.c - `cvrd serve`: options, start-up, signals, graceful shutdown.
 *
 * Start-up order: options -> token / listen policy -> store (prefix lock,
 * re-attach segments) -> demo grids (only those missing) -> worker pool ->
 * API -> HTTP (bind).  SIGINT/SIGTERM are blocked in every thread and taken
 * by sigwait here: on the first one the daemon stops accepting connections,
 * lets requests in progress finish (renders included, at most 60 s), then
 * stops; the shared-memory segments are kept for the next
 * start.  A second signal skips the wait.
 */
#include <errno.h>
#include <getopt.h>
#include <limits.h>
#include <malloc.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#include "api.h"
#include "commands.h"
#include "cvr_clock.h"
#include "gen.h"
#include "http.h"
#include "log.h"
#include "metrics.h"
#include "opt.h"
#include "pool.h"
#include "store.h"
#ifdef CVR_WITH_MPI
#include "cluster.h"
#endif

#ifndef CVR_DEFAULT_WEB_DIR
#define CVR_DEFAULT_WEB_DIR ""
#endif

/* CHOICE: 30 s, a large frame on a loaded machine; at most an hour. */
#define MPI_TIMEOUT_DEFAULT_MS 30000
#define MPI_TIMEOUT_MAX_MS     3600000

typedef struct serve_opts {
    const char *listen, *data_dir, *web_dir, *shm_prefix, *token_file, *log_level;
    int         threads, max_queue, max_connections, max_per_ip, timeout_s, header_timeout_s,
                body_timeout_s, insecure, no_demo, mpi, mpi_timeout_ms;
    long long   max_body, max_vertices;
} serve_opts_t;

static void usage(FILE *f)
{
    fprintf(f,
            "usage: cvrd serve [OPTIONS]\n"
            "\n"
            "Serve the HTTP/JSON API of PROTOCOL v1 (proto/API.md): grids of 1..256 blocks\n"
            "(rendered as one volume) kept in POSIX shared memory, a segment per block,\n"
            "deformed by PUT or by a co-located simulator, rendered to PNG on one worker\n"
            "pool.  The built-in demo grids are created at start (those already in shared\n"
            "memory are kept); the web page is served at /.  Logs one line per request\n"
            "on stderr.  SIGTERM or SIGINT stops accepting connections, lets requests in\n"
            "progress finish (at most 60 s; a second signal cuts it short) and exits; the\n"
            "grids stay in shared memory for the next start.\n"
            "\n"
            "Options:\n"
            "  --listen HOST:PORT    address to bind (default 127.0.0.1:8080; port 0: any\n"
            "                        free port, the log names it)\n"
            "  --data-dir DIR        PLOT3D files for POST /v1/grids, paths confined to DIR\n"
            "                        (default: none, PLOT3D loading refused)\n"
            "  --web-dir DIR         the web page served at / (default: " CVR_DEFAULT_WEB_DIR ")\n"
            "  --threads N           render worker threads, 1..%d (default: one per core)\n"
            "  --shm-prefix P        shared-memory object prefix (default /cvrd-)\n"
            "  --token-file F        require 'Authorization: Bearer TOKEN', TOKEN = F's first\n"
            "                        line (default: no auth; then only loopback addresses)\n"
            "  --max-queue N         renders running or waiting before 503, 1..%d (default %d)\n"
            "  --max-body BYTES      largest request body, %lld..%lld (default %lld = %lld MiB)\n"
            "  --max-vertices N      largest grid, 8..%lld (default %lld)\n"
            "  --max-connections N   open connections, 1..%d (default %d); a new one over the\n"
            "                        limit takes the place of one that waited over 1 s for a\n"
            "                        request, else its requests get 503\n"
            "  --max-connections-per-ip N\n"
            "                        the same per client address, 0..%d (default %d; 0: none)\n"
            "  --timeout S           idle connection timeout in seconds, 1..%d (default %d)\n"
            "  --header-timeout S    a request head must be whole S seconds after the connection\n"
            "                        opened or its previous response, else the connection is\n"
            "                        closed; 1..%d (default %d)\n"
            "  --body-timeout S      a request body must be whole S seconds after its head,\n"
            "                        1..%d (default %d)\n"
            "  --insecure            allow a non-loopback --listen without --token-file\n"
            "  --no-demo             do not create the demo grids\n"
            "  --log-level L         error, warn, info (one line per request), debug\n"
            "                        (default info)\n"
            "  --mpi                 one rank of an MPI job (mpirun -n N cvrd serve --mpi ...):\n"
            "                        rank 0 serves HTTP, the blocks of every grid are spread\n"
            "                        over all ranks, which render each frame together\n"
            "                        (proto/MPI.md; needs a cvrd built with MPI); every rank\n"
            "                        keeps the segments of its blocks under --shm-prefix, in\n"
            "                        which %%r stands for the rank (one machine: /cvrd-%%r-)\n"
            "  --mpi-timeout MS      a rank that does not answer for MS ms fails the render\n"
            "                        and stops the distributed renderer; 100..%d (default %d)\n"
            "  -h, --help            this text\n"
            "\n"
            "Exit status:\n"
            "  0  stopped by a signal (or --help)\n"
            "  1  start-up failed: address in use, shared memory, another daemon on the prefix\n"
            "  2  bad command line, token file or listen policy\n"
            "\n"
            "Example:\n"
            "  cvrd serve --data-dir /srv/plot3d --threads 8 &\n"
            "  curl -o demo.png 'http://127.0.0.1:8080/v1/render?grid=demo&azimuth=30'\n",
            CVR_MAX_THREADS, CVR_MAX_QUEUE_HARD, CVR_MAX_QUEUE_DEFAULT, (long long)CVR_MAX_BODY_MIN, CVR_MAX_BODY_HARD,
            CVR_MAX_BODY_DEFAULT, CVR_MAX_BODY_DEFAULT >> 20, CVR_MAX_VERTICES_HARD, CVR_SERVE_MAX_VERTICES,
            CVR_MAX_CONNECTIONS_HARD, CVR_MAX_CONNECTIONS_DEFAULT, CVR_MAX_CONNECTIONS_HARD, CVR_MAX_PER_IP_DEFAULT,
            CVR_TIMEOUT_MAX_S, CVR_TIMEOUT_DEFAULT_S, CVR_TIMEOUT_MAX_S, CVR_HEADER_TIMEOUT_DEFAULT_S,
            CVR_TIMEOUT_MAX_S, CVR_BODY_TIMEOUT_DEFAULT_S, MPI_TIMEOUT_MAX_MS, MPI_TIMEOUT_DEFAULT_MS);
}

static int parse_args(int argc, char **argv, serve_opts_t *o)
{
    static const struct option longopts[] = {
        { "listen", required_argument, 0, 'l' },         { "data-dir", required_argument, 0, 'd' },
        { "web-dir", required_argument, 0, 'w' },        { "threads", required_argument, 0, 't' },
        { "shm-prefix", required_argument, 0, 's' },     { "token-file", required_argument, 0, 'k' },
        { "max-queue", required_argument, 0, 'q' },      { "max-body", required_argument, 0, 'b' },
        { "max-vertices", required_argument, 0, 'v' },   { "max-connections", required_argument, 0, 'c' },
        { "timeout", required_argument, 0, 'T' },        { "insecure", no_argument, 0, 'I' },
        { "max-connections-per-ip", required_argument, 0, 'P' },
        { "header-timeout", required_argument, 0, 'H' }, { "body-timeout", required_argument, 0, 'B' },
        { "log-level", required_argument, 0, 'L' },      { "no-demo", no_argument, 0, 'N' },
        { "mpi", no_argument, 0, 'M' },                  { "mpi-timeout", required_argument, 0, 'm' },
        { "help", no_argument, 0, 'h' },                 { 0, 0, 0, 0 },
    };
    *o = (serve_opts_t){ .listen = "127.0.0.1:8080", .shm_prefix = "/cvrd-", .log_level = "info",
                         .max_queue = CVR_MAX_QUEUE_DEFAULT, .max_connections = CVR_MAX_CONNECTIONS_DEFAULT,
                         .max_per_ip = CVR_MAX_PER_IP_DEFAULT, .timeout_s = CVR_TIMEOUT_DEFAULT_S,
                         .header_timeout_s = CVR_HEADER_TIMEOUT_DEFAULT_S,
                         .body_timeout_s = CVR_BODY_TIMEOUT_DEFAULT_S, .max_body = CVR_MAX_BODY_DEFAULT,
                         .max_vertices = CVR_SERVE_MAX_VERTICES, .mpi_timeout_ms = MPI_TIMEOUT_DEFAULT_MS };
    optind = 1;
    opterr = 0;
    int c;
    while ((c = getopt_long(argc, argv, "h", longopts, NULL)) != -1) {
        switch (c) {
        case 'l': o->listen = optarg; break;
        case 'd': o->data_dir = optarg; break;
        case 'w': o->web_dir = optarg; break;
        case 's': o->shm_prefix = optarg; break;
        case 'k': o->token_file = optarg; break;
        case 'L': o->log_level = optarg; break;
        case 'I': o->insecure = 1; break;
        case 'N': o->no_demo = 1; break;
        case 'M': o->mpi = 1; break;
        case 'm':
            if (cvrd_opt_int("serve", "--mpi-timeout", optarg, 100, MPI_TIMEOUT_MAX_MS, &o->mpi_timeout_ms)) return 2;
            break;
        case 't':
            if (cvrd_opt_int("serve", "--threads", optarg, 1, CVR_MAX_THREADS, &o->threads)) return 2;
            break;
        case 'q':
            if (cvrd_opt_int("serve", "--max-queue", optarg, 1, CVR_MAX_QUEUE_HARD, &o->max_queue)) return 2;
            break;
        case 'c':
            if (cvrd_opt_int("serve", "--max-connections", optarg, 1, CVR_MAX_CONNECTIONS_HARD,
                             &o->max_connections))
                return 2;
            break;
        case 'T':
            if (cvrd_opt_int("serve", "--timeout", optarg, 1, CVR_TIMEOUT_MAX_S, &o->timeout_s)) return 2;
            break;
        case 'P':
            if (cvrd_opt_int("serve", "--max-connections-per-ip", optarg, 0, CVR_MAX_CONNECTIONS_HARD,
                             &o->max_per_ip))
                return 2;
            break;
        case 'H':
            if (cvrd_opt_int("serve", "--header-timeout", optarg, 1, CVR_TIMEOUT_MAX_S, &o->header_timeout_s))
                return 2;
            break;
        case 'B':
            if (cvrd_opt_int("serve", "--body-timeout", optarg, 1, CVR_TIMEOUT_MAX_S, &o->body_timeout_s))
                return 2;
            break;
        case 'b':
            if (cvrd_opt_ll("serve", "--max-body", optarg, CVR_MAX_BODY_MIN, CVR_MAX_BODY_HARD, &o->max_body))
                return 2;
            break;
        case 'v':
            if (cvrd_opt_ll("serve", "--max-vertices", optarg, 8, CVR_MAX_VERTICES_HARD, &o->max_vertices))
                return 2;
            break;
        case 'h': usage(stdout); return 1;
        case '?':
        default:
            if (optopt)
                fprintf(stderr, "cvrd serve: option '%s' needs a value or is unknown (try --help)\n",
                        argv[optind - 1]);
            else fprintf(stderr, "cvrd serve: unknown option '%s' (try --help)\n", argv[optind - 1]);
            return 2;
        }
    }
    if (optind < argc) {
        fprintf(stderr, "cvrd serve: unexpected argument '%s' (try --help)\n", argv[optind]);
        return 2;
    }
    return 0;
}

/* The token: the file's first line without surrounding white space. */
static char *read_token(const char *path)
{
    FILE *f = fopen(path, "r");
    if (!f) {
        fprintf(stderr, "cvrd serve: --token-file %s: %s\n", path, strerror(errno));
        return NULL;
    }
    char buf[1024];
    if (!fgets(buf, sizeof buf, f)) buf[0] = '\0';
    fclose(f);
    char *s = buf;
    while (*s == ' ' || *s == '\t') s++;
    size_t n = strlen(s);
    while (n && (s[n - 1] == '\n' || s[n - 1] == '\r' || s[n - 1] == ' ' || s[n - 1] == '\t')) s[--n] = '\0';
    if (n < 8) {
        fprintf(stderr, "cvrd serve: --token-file %s: the token must be at least 8 characters\n", path);
        return NULL;
    }
    for (size_t i = 0; i < n; i++)
        if ((unsigned char)s[i] < 0x21 || (unsigned char)s[i] > 0x7e) {
            fprintf(stderr, "cvrd serve: --token-file %s: the token must be printable ASCII without spaces\n", path);
            return NULL;
        }
    return strdup(s);
}

static char *real_dir(const char *opt, const char *path)
{
    char buf[PATH_MAX];
    struct stat st;
    if (!realpath(path, buf) || stat(buf, &st) != 0 || !S_ISDIR(st.st_mode)) {
        fprintf(stderr, "cvrd serve: %s %s: not a directory\n", opt, path);
        return NULL;
    }
    return strdup(buf);
}

/* Every generator under its own name, "demo" (= blunt_fin, else the first
 * generator) and "demo_blocks" (demo in 2 x 2 x 2 blocks: one volume all
 * the same); grids already in shared memory are kept as they are. */
static int load_demo_grids(cvr_store_t *st, int64_t max_vertices)
{
    int count;
    const cvr_gen_info_t *gens = cvr_gen_list(&count);
    const char *demo = count > 0 ? gens[0].name : NULL;
    for (int i = 0; i < count; i++)
        if (!strcmp(gens[i].name, "blunt_fin")) demo = gens[i].name;
    for (int i = 0; i <= count + 1; i++) {
        const char *id = i < count ? gens[i].name : i == count ? "demo" : "demo_blocks";
        const char *gen = i < count ? gens[i].name : demo;
        if (!gen || cvr_store_exists(st, id)) continue;
        cvr_err_t e;
        cvr_gen_opts_t go;
        cvr_gen_opts_init(&go);
        if (i == count + 1) go.blocks[0] = go.blocks[1] = go.blocks[2] = 2;
        cvr_blocks_t g;
        int rc = cvr_generate_blocks(gen, &go, &g, &e);
        if (!rc && cvr_blocks_vertices(&g) > max_vertices)
            rc = cvr_err_set(&e, CVR_ELIMIT, "", "%lld vertices exceeds the limit max_vertices=%lld",
                             (long long)cvr_blocks_vertices(&g), (long long)max_vertices);
        if (!rc) rc = cvr_store_create(st, id, &g, &e);
        cvr_blocks_free(&g);
        if (rc) {
            cvr_log(CVR_LOG_WARN, "demo grid '%s' (generator %s) not created: %s", id, gen, e.msg);
            continue;
        }
        cvr_log(CVR_LOG_INFO, "created demo grid '%s' (generator %s)", id, gen);
    }
    return 0;
}

#ifdef CVR_WITH_MPI
/* Ranks 1..: no HTTP, no store; the blocks they own, frame after frame,
 * until rank 0 stops.  Returns the exit status. */
static int serve_rank(const serve_opts_t *o, cvr_mpi_t *mpi)
{
    cvr_pool_t *pool = NULL;
    cvr_cluster_t *cluster = NULL;
    cvr_err_t e;
    int status = 1;
    if (cvr_pool_create(o->threads, &pool, &e) || cvr_cluster_create(mpi, pool, &cluster, &e) ||
        cvr_cluster_set_shm_prefix(cluster, o->shm_prefix, &e)) {
        fprintf(stderr, "cvrd serve: rank %d: %s\n", cvr_mpi_rank(mpi), e.msg);
    } else {
        cvr_log(CVR_LOG_INFO, "MPI: rank %d of %d (pid %d, %d render threads): rendering the blocks it owns",
                cvr_mpi_rank(mpi), cvr_mpi_size(mpi), (int)getpid(), cvr_pool_size(pool));
        status = cvr_cluster_serve(cluster) ? 1 : 0;
    }
    cvr_cluster_destroy(cluster);
    cvr_pool_destroy(pool);
    cvr_mpi_stop(mpi);
    return status;
}
#endif

int cvrd_cmd_serve(int argc, char **argv)
{
    serve_opts_t o;
    int rc = parse_args(argc, argv, &o);
    if (rc) return rc == 1 ? 0 : rc;
    int level = cvr_log_parse_level(o.log_level);
    if (level < 0) {
        fprintf(stderr, "cvrd serve: --log-level '%s': use error, warn, info or debug\n", o.log_level);
        return 2;
    }
    cvr_log_set_level((cvr_log_level_t)level);
    /* A daemon's memory should not creep.  glibc gives each thread that
     * allocates under contention an arena of its own (up to 8 per core), and
     * each keeps the large blocks freed into it (images, PNG buffers,
     * uploads: its mmap threshold rises with them) instead of giving them
     * back: tests/bench/load had RSS 10 -> 100 MB in 90 s.  Two arenas keep
     * that bounded (fixed mmap thresholds would too, but fault every large
     * block in again on every render). */
    mallopt(M_ARENA_MAX, 2);

    int status = 1, loopback = 0;
    char *token = NULL, *data_dir = NULL, *web_dir = NULL;
    cvr_store_t *store = NULL;
    cvr_pool_t *pool = NULL;
    cvr_metrics_t *metrics = NULL;
    cvr_api_t *api = NULL;
    cvr_http_t *http = NULL;
    cvr_err_t e;
    cvr_err_clear(&e);

    if (cvr_http_parse_listen(o.listen, &loopback, &e)) {
        fprintf(stderr, "cvrd serve: %s\n", e.msg);
        return 2;
    }
    if (o.token_file && !(token = read_token(o.token_file))) return 2;
    if (!loopback && !token && !o.insecure) {
        fprintf(stderr, "cvrd serve: refusing to listen on non-loopback %s without --token-file "
                        "(add --insecure to allow it)\n", o.listen);
        return 2;
    }
    if (o.data_dir && !(data_dir = real_dir("--data-dir", o.data_dir))) goto out;
    if (o.web_dir) {
        if (!(web_dir = real_dir("--web-dir", o.web_dir))) goto out;
    } else if (CVR_DEFAULT_WEB_DIR[0]) {
        struct stat st;
        char buf[PATH_MAX];
        if (stat(CVR_DEFAULT_WEB_DIR, &st) == 0 && S_ISDIR(st.st_mode) && realpath(CVR_DEFAULT_WEB_DIR, buf))
            web_dir = strdup(buf);
    }

    /* Signals: taken by sigwait below, never delivered to other threads. */
    sigset_t sigs;
    sigemptyset(&sigs);
    sigaddset(&sigs, SIGINT);
    sigaddset(&sigs, SIGTERM);
    pthread_sigmask(SIG_BLOCK, &sigs, NULL);
    signal(SIGPIPE, SIG_IGN);
#ifdef CVR_WITH_MPI
    /* After the signal mask: MPI's own threads must not take SIGTERM. */
    cvr_mpi_t *mpi = NULL;
    cvr_cluster_t *cluster = NULL;
    char mpi_prefix[128];
    if (o.mpi) {
        if (cvr_mpi_start(NULL, NULL, o.mpi_timeout_ms, &mpi, &e)) {
            fprintf(stderr, "cvrd serve: %s\n", e.msg);
            goto out;
        }
        /* "%r" in the prefix: the rank (ranks sharing a machine keep apart) */
        char *r = strstr(o.shm_prefix, "%r");
        if (r) {
            snprintf(mpi_prefix, sizeof mpi_prefix, "%.*s%d%s", (int)(r - o.shm_prefix), o.shm_prefix,
                     cvr_mpi_rank(mpi), r + 2);
            o.shm_prefix = mpi_prefix;
        }
        if (cvr_mpi_rank(mpi) != 0) {   /* no HTTP, no store on this rank */
            free(token), free(data_dir), free(web_dir);
            return serve_rank(&o, mpi);
        }
    }
#else
    if (o.mpi) {
        fprintf(stderr, "cvrd serve: --mpi: this cvrd was built without MPI (meson option mpi; Debian: "
                        "libopenmpi-dev)\n");
        status = 2;
        goto out;
    }
#endif

    if (cvr_store_open(o.shm_prefix, o.timeout_s * 1000, &store, &e)) {
        fprintf(stderr, "cvrd serve: %s\n", e.msg);
        goto out;
    }
    if (!o.no_demo) load_demo_grids(store, o.max_vertices);
    if (cvr_pool_create(o.threads, &pool, &e)) {
        fprintf(stderr, "cvrd serve: %s\n", e.msg);
        goto out;
    }
    if (cvr_metrics_create(&metrics)) {
        fprintf(stderr, "cvrd serve: out of memory\n");
        goto out;
    }
    cvr_api_config_t ac = { .store = store, .pool = pool, .metrics = metrics, .data_dir = data_dir,
                            .web_dir = web_dir, .token = token, .max_queue = o.max_queue,
                            .max_body = (size_t)o.max_body, .max_vertices = o.max_vertices,
                            .max_connections = o.max_connections, .max_connections_per_ip = o.max_per_ip };
#ifdef CVR_WITH_MPI
    if (mpi) {
        if (cvr_cluster_create(mpi, pool, &cluster, &e)) {
            fprintf(stderr, "cvrd serve: %s\n", e.msg);
            goto out;
        }
        ac.render_fn = cvr_cluster_render, ac.grid_gone_fn = cvr_cluster_forget, ac.render_arg = cluster;
        ac.grid_created_fn = cvr_cluster_created, ac.metrics_fn = cvr_cluster_metrics;
        cvr_log(CVR_LOG_INFO, "MPI: rank 0 of %d (pid %d); renders of multi-block grids use every rank (timeout %d ms)",
                cvr_mpi_size(mpi), (int)getpid(), o.mpi_timeout_ms);
    }
#endif
    if (cvr_api_create(&ac, &api, &e)) {
        fprintf(stderr, "cvrd serve: %s\n", e.msg);
        goto out;
    }
    cvr_http_config_t hc = { .listen = o.listen, .max_connections = (unsigned)o.max_connections,
                             .max_per_ip = (unsigned)o.max_per_ip, .timeout_s = (unsigned)o.timeout_s,
                             .header_timeout_s = (unsigned)o.header_timeout_s,
                             .body_timeout_s = (unsigned)o.body_timeout_s, .max_body = (size_t)o.max_body,
                             .early = cvr_api_early, .handle = cvr_api_handle, .done = cvr_api_done,
                             .ctx = api };
    if (cvr_http_start(&hc, &http, &e)) {
        fprintf(stderr, "cvrd serve: %s\n", e.msg);
        goto out;
    }
    cvr_log(CVR_LOG_INFO, "listening on http://%s (%d render threads, shm prefix %s, auth %s, data %s, web %s)",
            cvr_http_address(http), cvr_pool_size(pool), o.shm_prefix, token ? "on" : "off",
            data_dir ? data_dir : "-", web_dir ? web_dir : "-");

    int sig = 0;
    while (sigwait(&sigs, &sig) != 0) {
    }
    cvr_log(CVR_LOG_INFO, "%s: no new connections; finishing %d request(s) in progress",
            sig == SIGINT ? "SIGINT" : "SIGTERM", cvr_http_inflight(http));
    cvr_http_quiesce(http);
    cvr_api_stop(api);
    /* CHOICE: up to 60 s for requests in progress (a large render); a
     * second signal cuts it short. */
    double deadline = cvr_now_ms() + 60000.0;
    struct timespec tick = { 0, 10 * 1000 * 1000 };
    while (cvr_http_inflight(http) > 0 && cvr_now_ms() < deadline) {
        if (sigtimedwait(&sigs, NULL, &tick) > 0) {
            cvr_log(CVR_LOG_WARN, "second signal: stopping without waiting");
            break;
        }
    }
    status = 0;
out:
    cvr_http_stop(http);
    cvr_api_destroy(api);
#ifdef CVR_WITH_MPI
    cvr_cluster_quit(cluster);
    cvr_cluster_destroy(cluster);
#endif
    cvr_pool_destroy(pool);
    cvr_metrics_destroy(metrics);
    cvr_store_close(store);
    if (status == 0) cvr_log(CVR_LOG_INFO, "stopped; grids stay in shared memory");
    free(token);
    free(data_dir);
    free(web_dir);
#ifdef CVR_WITH_MPI
    cvr_mpi_stop(mpi);
#endif
    return status;
}
