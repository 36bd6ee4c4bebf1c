/* concurrency.c CVRD WORKDIR - several clients render while another
 * streams vertex updates; every returned image must be exactly the image of
 * one complete generation.
 *
 * The grid is a box moved by one of K offsets per generation, seen by a
 * fixed camera, so generation g renders to reference image ref[set(g)].
 * References are rendered once per set, up front, and must be distinct.
 * Then for a few seconds: R render threads (POST .../render, the generation
 * read from X-Cvr-Generation), one writer alternating PUT vertices over
 * HTTP and publishes through the shared-memory segment (proto/cvr_shm.c,
 * as a co-located simulator would), and one deform-and-render client
 * (inline vertices, JSON and multipart in turn) whose image must show
 * exactly the set it sent.
 */
#include <jansson.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <unistd.h>

#include "pngdec.h"
#include "cvr_shm.h"
#include "httpc.h"

#define K        4          /* vertex sets */
#define READERS  3
#define RUN_S    4.0        /* at least; then on until every client made progress ... */
#define MAX_S    60.0       /* ... or this passes (the checks below then fail) */
#define MAXGEN   200000
#define W        64

static int failures, checks;
static pthread_mutex_t check_mu = PTHREAD_MUTEX_INITIALIZER;
#define CHECK(cond, ...)                                            \
    do {                                                            \
        pthread_mutex_lock(&check_mu);                              \
        checks++;                                                   \
        if (!(cond)) {                                              \
            failures++;                                             \
            fprintf(stderr, "FAIL %s:%d: ", __FILE__, __LINE__);    \
            fprintf(stderr, __VA_ARGS__);                           \
            fputc('\n', stderr);                                    \
        }                                                           \
        pthread_mutex_unlock(&check_mu);                            \
    } while (0)

/* The render every reference and reader uses; the inline client sends the
 * same with its vertices. */
#define CAMERA "\"camera\":{\"position\":[0.5,0.5,4],\"focal_point\":[0.5,0.5,0.5],\"view_angle\":40}"
static const char RENDER_BODY[] = "{\"width\":64,\"height\":64," CAMERA "}";

static httpc_daemon_t g_cvrd;
static float *g_sets[K];
static char *g_sets_json[K];
static int64_t g_nv;
static uint64_t g_ref[K];
static atomic_int g_set_of[MAXGEN];
static atomic_int g_stop;

static uint64_t png_hash(const httpc_reply_t *r)
{
    cvr_image_t im;
    cvr_err_t e;
    if (tu_png_decode(r->body.p, r->body.n, &im, &e)) return 0;
    uint64_t h = 1469598103934665603ull;
    for (size_t i = 0; i < (size_t)im.width * im.height * 4; i++) h = (h ^ im.rgba8[i]) * 1099511628211ull;
    cvr_image_free(&im);
    return h;
}

static uint64_t json_u64(const httpc_reply_t *r, const char *key)
{
    json_error_t je;
    json_t *o = json_loadb(r->body.p, r->body.n, 0, &je);
    uint64_t v = o ? (uint64_t)json_integer_value(json_object_get(o, key)) : 0;
    json_decref(o);
    return v;
}

/* ---- the requests ---------------------------------------------------------- */

/* What the clients have done so far, for the main thread to watch. */
static struct {
    atomic_long renders, http, shm, frames;
} g_progress;

/* The progress the checks below ask for. */
#define MIN_RENDERS 30
#define MIN_HTTP    10
#define MIN_SHM     5
#define MIN_FRAMES  5

static int enough_progress(void)
{
    return atomic_load(&g_progress.renders) >= MIN_RENDERS && atomic_load(&g_progress.http) >= MIN_HTTP &&
           atomic_load(&g_progress.shm) >= MIN_SHM && atomic_load(&g_progress.frames) >= MIN_FRAMES;
}

typedef struct obs {
    uint64_t gen, hash;
} obs_t;

/* POST /v1/grids/cbox/render with json, as multipart with xyz (3 * g_nv
 * floats) when xyz is set.  o gets the reply's generation and image hash
 * (0: no PNG) whatever happened; 0 on HTTP 200, -1 otherwise. */
static int render_cbox(httpc_t *h, httpc_reply_t *r, const char *json, const float *xyz, obs_t *o)
{
    int rc;
    if (xyz) {
        curl_mime *mime = httpc_mime_render(h, json, strlen(json), xyz, (size_t)g_nv * 12);
        rc = httpc_request_mime(h, "/v1/grids/cbox/render", mime, r);
        curl_mime_free(mime);
    } else {
        rc = httpc_request(h, "POST", "/v1/grids/cbox/render", "application/json", json, strlen(json), r);
    }
    *o = (obs_t){ r->generation, png_hash(r) };
    return rc == 0 && r->status == 200 ? 0 : -1;
}

/* PUT vertex set k over HTTP; *gen = the generation the reply names (0:
 * none).  0 on HTTP 200, -1 otherwise. */
static int put_set(httpc_t *h, httpc_reply_t *r, int k, uint64_t *gen)
{
    int rc = httpc_request(h, "PUT", "/v1/grids/cbox/vertices", "application/octet-stream", g_sets[k],
                           (size_t)g_nv * 12, r);
    *gen = json_u64(r, "generation");
    return rc == 0 && r->status == 200 ? 0 : -1;
}

/* ---- the clients: one connection each, until g_stop ---------------------- */

typedef struct reader_arg {
    obs_t *obs;
    int    n, cap, errors;
} reader_arg_t;

static void *reader_main(void *arg)
{
    reader_arg_t *a = arg;
    httpc_t *h = httpc_create(g_cvrd.url, 30L);
    httpc_reply_t r = { 0 };
    a->errors += !h;
    while (h && !atomic_load(&g_stop)) {
        obs_t o;
        if (render_cbox(h, &r, RENDER_BODY, NULL, &o)) {
            a->errors++;
            continue;
        }
        if (a->n == a->cap) a->obs = realloc(a->obs, (size_t)(a->cap = a->cap * 2 + 64) * sizeof *a->obs);
        a->obs[a->n++] = o;
        atomic_fetch_add(&g_progress.renders, 1);
    }
    httpc_reply_free(&r);
    httpc_destroy(h);
    return NULL;
}

typedef struct writer_arg {
    int http_updates, shm_updates, errors;
    char shm_name[160];
} writer_arg_t;

static void *writer_main(void *arg)
{
    writer_arg_t *a = arg;
    httpc_t *h = httpc_create(g_cvrd.url, 30L);
    httpc_reply_t r = { 0 };
    a->errors += !h;
    cvr_shm_t *shm = NULL;
    char msg[256];
    if (cvr_shm_map(a->shm_name, &shm, msg, sizeof msg) != 0) {
        fprintf(stderr, "writer: map %s: %s\n", a->shm_name, msg);
        a->errors++;
    }
    for (int i = 0; h && !atomic_load(&g_stop); i++) {
        int k = i % K;
        uint64_t g = 0;
        if (shm && i % 3 == 2) {
            if (cvr_shm_publish_vertices(shm, g_sets[k], 3 * g_nv, 5000, &g, msg, sizeof msg) != 0) {
                fprintf(stderr, "writer: shm publish: %s\n", msg);
                a->errors++;
                continue;
            }
            a->shm_updates++;
            atomic_fetch_add(&g_progress.shm, 1);
        } else {
            if (put_set(h, &r, k, &g)) {
                a->errors++;
                continue;
            }
            a->http_updates++;
            atomic_fetch_add(&g_progress.http, 1);
        }
        if (g > 0 && g < MAXGEN) atomic_store(&g_set_of[g], k);
        usleep(2000);
    }
    cvr_shm_unmap(shm);
    httpc_reply_free(&r);
    httpc_destroy(h);
    return NULL;
}

typedef struct inline_arg {
    int frames, mismatches, errors;
} inline_arg_t;

static void *inline_main(void *arg)
{
    inline_arg_t *a = arg;
    httpc_t *h = httpc_create(g_cvrd.url, 30L);
    httpc_reply_t r = { 0 };
    a->errors += !h;
    uint64_t last = 0;
    for (int i = 0; h && !atomic_load(&g_stop); i++) {
        int k = (i * 3 + 1) % K;
        /* even frames: vertices in the JSON; odd frames: multipart binary */
        obs_t o;
        if (i % 2 ? render_cbox(h, &r, RENDER_BODY, g_sets[k], &o) : render_cbox(h, &r, g_sets_json[k], NULL, &o)) {
            a->errors++;
            continue;
        }
        if (o.gen > 0 && o.gen < MAXGEN) atomic_store(&g_set_of[o.gen], k);
        if (o.hash != g_ref[k] || o.gen <= last) a->mismatches++;
        last = o.gen;
        a->frames++;
        atomic_fetch_add(&g_progress.frames, 1);
    }
    httpc_reply_free(&r);
    httpc_destroy(h);
    return NULL;
}

/* ---- main ------------------------------------------------------------------ */

int main(int argc, char **argv)
{
    if (argc != 3) {
        fprintf(stderr, "usage: concurrency CVRD WORKDIR\n");
        return 2;
    }
    for (int i = 0; i < MAXGEN; i++) atomic_init(&g_set_of[i], -1);
    setenv("UBSAN_OPTIONS", "print_stacktrace=1:halt_on_error=1", 0);
    char prefix[64], log[1024];
    snprintf(prefix, sizeof prefix, "/cvrd-conc-%d-", (int)getpid());
    snprintf(log, sizeof log, "%s/concurrency-cvrd.log", argv[2]);
    char mk[1100];
    snprintf(mk, sizeof mk, "mkdir -p '%s'", argv[2]);
    if (system(mk) != 0) return 2;
    curl_global_init(CURL_GLOBAL_ALL);
    const char *args[] = { "--threads", "2", NULL };
    int bad = httpc_daemon_start(&g_cvrd, argv[1], prefix, args, log, 20.0);
    CHECK(!bad, "cvrd starts (log %s)", log);
    if (bad) return 1;

    httpc_t *h = httpc_create(g_cvrd.url, 30L);
    if (!h) return 1;
    httpc_reply_t r = { 0 };
    const char *create = "{\"id\":\"cbox\",\"generator\":{\"name\":\"box\",\"dims\":[12,12,12]}}";
    httpc_request(h, "POST", "/v1/grids", "application/json", create, strlen(create), &r);
    CHECK(r.status == 201, "create cbox: %ld %s", r.status, r.body.p ? r.body.p : "");
    char shm_name[160] = "";
    {
        json_error_t je;
        json_t *o = json_loadb(r.body.p, r.body.n, 0, &je);
        const char *s = json_string_value(json_object_get(o, "shm"));
        snprintf(shm_name, sizeof shm_name, "%s", s ? s : "");
        json_decref(o);
    }
    httpc_request(h, "GET", "/v1/grids/cbox/vertices", NULL, NULL, 0, &r);
    CHECK(r.status == 200 && r.body.n == 12 * 12 * 12 * 12, "get vertices");
    g_nv = (int64_t)(r.body.n / 12);
    for (int k = 0; k < K; k++) {
        g_sets[k] = malloc(r.body.n);
        memcpy(g_sets[k], r.body.p, r.body.n);
        float dx = 0.16f * (float)k - 0.24f, dy = (k % 2) ? 0.12f : -0.08f;
        for (int64_t v = 0; v < g_nv; v++) g_sets[k][3 * v] += dx, g_sets[k][3 * v + 1] += dy;
        size_t cap = (size_t)g_nv * 3 * 16 + 512, n = 0;
        char *j = malloc(cap);
        n += (size_t)snprintf(j + n, cap - n, "{\"width\":64,\"height\":64," CAMERA ",\"vertices\":[");
        for (int64_t i = 0; i < 3 * g_nv; i++)
            n += (size_t)snprintf(j + n, cap - n, "%s%.9g", i ? "," : "", (double)g_sets[k][i]);
        snprintf(j + n, cap - n, "]}");
        g_sets_json[k] = j;
    }
    /* References, one per set, rendered twice (determinism). */
    for (int k = 0; k < K; k++) {
        uint64_t g;
        bad = put_set(h, &r, k, &g);
        CHECK(!bad && g == (uint64_t)k + 2, "reference set %d -> generation %llu", k, (unsigned long long)g);
        atomic_store(&g_set_of[g], k);
        obs_t o;
        bad = render_cbox(h, &r, RENDER_BODY, NULL, &o);
        g_ref[k] = o.hash;
        CHECK(!bad && o.gen == g && g_ref[k] != 0, "reference render %d", k);
        render_cbox(h, &r, RENDER_BODY, NULL, &o);
        CHECK(o.hash == g_ref[k], "reference %d is deterministic", k);
    }
    for (int a = 0; a < K; a++)
        for (int b = a + 1; b < K; b++)
            CHECK(g_ref[a] != g_ref[b], "sets %d and %d render to distinct images", a, b);

    /* The run. */
    pthread_t rt[READERS], wt, it;
    reader_arg_t ra[READERS];
    memset(ra, 0, sizeof ra);
    writer_arg_t wa = { 0 };
    snprintf(wa.shm_name, sizeof wa.shm_name, "%s", shm_name);
    inline_arg_t ia = { 0 };
    for (int i = 0; i < READERS; i++) pthread_create(&rt[i], NULL, reader_main, &ra[i]);
    pthread_create(&wt, NULL, writer_main, &wa);
    pthread_create(&it, NULL, inline_main, &ia);
    double t0 = cvr_now_ms();
    /* A fixed time is no guarantee that every thread ran on a busy machine:
     * go on until each has made its share of progress (bounded). */
    while (cvr_now_ms() - t0 < RUN_S * 1e3 || (!enough_progress() && cvr_now_ms() - t0 < MAX_S * 1e3))
        usleep(50000);
    atomic_store(&g_stop, 1);
    for (int i = 0; i < READERS; i++) pthread_join(rt[i], NULL);
    pthread_join(wt, NULL);
    pthread_join(it, NULL);

    long renders = 0, unknown = 0, wrong = 0, errors = 0;
    uint64_t gmin = UINT64_MAX, gmax = 0;
    for (int i = 0; i < READERS; i++) {
        errors += ra[i].errors;
        for (int j = 0; j < ra[i].n; j++) {
            obs_t o = ra[i].obs[j];
            renders++;
            if (o.gen < gmin) gmin = o.gen;
            if (o.gen > gmax) gmax = o.gen;
            int k = o.gen < MAXGEN ? atomic_load(&g_set_of[o.gen]) : -1;
            if (k < 0) unknown++;
            else if (o.hash != g_ref[k]) wrong++;
        }
        free(ra[i].obs);
    }
    printf("%ld renders over generations %llu..%llu; writer: %d HTTP + %d shm updates; inline: %d frames\n",
           renders, (unsigned long long)gmin, (unsigned long long)gmax, wa.http_updates, wa.shm_updates, ia.frames);
    CHECK(errors == 0 && wa.errors == 0 && ia.errors == 0, "no request failed (%ld readers, %d writer, %d inline)",
          errors, wa.errors, ia.errors);
    CHECK(renders >= MIN_RENDERS, "enough renders (%ld)", renders);
    CHECK(wa.http_updates >= MIN_HTTP && wa.shm_updates >= MIN_SHM, "the writer streamed (%d HTTP, %d shm)",
          wa.http_updates, wa.shm_updates);
    CHECK(gmax > gmin + 5, "renders saw many generations (%llu..%llu)", (unsigned long long)gmin, (unsigned long long)gmax);
    CHECK(unknown == 0, "every rendered generation was published by someone (%ld unknown)", unknown);
    CHECK(wrong == 0, "every image is exactly its generation's reference (%ld of %ld wrong)", wrong, renders);
    CHECK(ia.frames >= MIN_FRAMES && ia.mismatches == 0,
          "deform-and-render: each image shows exactly the vertices sent, generations increase (%d of %d wrong)",
          ia.mismatches, ia.frames);

    httpc_request(h, "GET", "/healthz", NULL, NULL, 0, &r);
    CHECK(r.status == 200, "daemon healthy afterwards");
    httpc_reply_free(&r);
    httpc_destroy(h);
    int st = httpc_daemon_stop(&g_cvrd);   /* also removes its /dev/shm segments */
    CHECK(WIFEXITED(st) && WEXITSTATUS(st) == 0, "clean shutdown");
    char grep[1200];
    snprintf(grep, sizeof grep, "grep -q -E 'runtime error:|AddressSanitizer|LeakSanitizer' '%s'", log);
    CHECK(system(grep) != 0, "no sanitizer report in %s", log);
    for (int k = 0; k < K; k++) free(g_sets[k]), free(g_sets_json[k]);
    curl_global_cleanup();
    printf("%d checks, %d failures\n", checks, failures);
    return failures ? 1 : 0;
}
