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
#include <curl/curl.h>
#include <errno.h>
#include <fcntl.h>
#include <jansson.h>
#include <pthread.h>
#include <signal.h>
#include <spawn.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include "../../server/png.h"
#include "cvr_shm.h"

extern char **environ;

#define K        4          /* vertex sets */
#define READERS  3
#define RUN_S    4.0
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

#define RENDER_JSON "{\"width\":64,\"height\":64," \
    "\"camera\":{\"position\":[0.5,0.5,4],\"focal_point\":[0.5,0.5,0.5],\"view_angle\":40}}"
static char g_url[128], g_prefix[64];
static float *g_sets[K];
static char *g_sets_json[K];
static int64_t g_nv;
static uint64_t g_ref[K];
static atomic_int g_set_of[MAXGEN];
static atomic_int g_stop;
static const char *CAMERA =
    "\"camera\":{\"position\":[0.5,0.5,4],\"focal_point\":[0.5,0.5,0.5],\"view_angle\":40}";

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + ts.tv_nsec * 1e-9;
}

/* ---- a minimal libcurl client ------------------------------------------ */

typedef struct buf {
    char  *p;
    size_t n, cap;
} buf_t;

typedef struct reply {
    long     status;
    buf_t    body;
    uint64_t generation;
} reply_t;

static size_t on_body(char *d, size_t sz, size_t nm, void *u)
{
    buf_t *b = u;
    size_t n = sz * nm;
    if (b->n + n + 1 > b->cap) {
        b->cap = (b->n + n + 1) * 2;
        b->p = realloc(b->p, b->cap);
    }
    memcpy(b->p + b->n, d, n);
    b->n += n;
    b->p[b->n] = '\0';
    return n;
}

static size_t on_header(char *d, size_t sz, size_t nm, void *u)
{
    reply_t *r = u;
    size_t n = sz * nm;
    if (n > 17 && !strncasecmp(d, "X-Cvr-Generation:", 17)) r->generation = strtoull(d + 17, NULL, 10);
    return n;
}

static int request(CURL *c, const char *method, const char *path, const char *ctype, const void *body,
                   size_t len, reply_t *r)
{
    char url[512];
    snprintf(url, sizeof url, "%s%s", g_url, path);
    r->body.n = 0;
    r->generation = 0;
    r->status = 0;
    struct curl_slist *h = NULL;
    char ct[128];
    if (ctype) {
        snprintf(ct, sizeof ct, "Content-Type: %s", ctype);
        h = curl_slist_append(h, ct);
    }
    h = curl_slist_append(h, "Expect:");
    curl_easy_setopt(c, CURLOPT_URL, url);
    curl_easy_setopt(c, CURLOPT_CUSTOMREQUEST, method);
    curl_easy_setopt(c, CURLOPT_HTTPHEADER, h);
    curl_easy_setopt(c, CURLOPT_WRITEFUNCTION, on_body);
    curl_easy_setopt(c, CURLOPT_WRITEDATA, &r->body);
    curl_easy_setopt(c, CURLOPT_HEADERFUNCTION, on_header);
    curl_easy_setopt(c, CURLOPT_HEADERDATA, r);
    curl_easy_setopt(c, CURLOPT_TIMEOUT, 30L);
    if (body) {
        curl_easy_setopt(c, CURLOPT_POSTFIELDS, body);
        curl_easy_setopt(c, CURLOPT_POSTFIELDSIZE_LARGE, (curl_off_t)len);
    } else {
        curl_easy_setopt(c, CURLOPT_POSTFIELDS, NULL);
        curl_easy_setopt(c, CURLOPT_HTTPGET, 1L);
        curl_easy_setopt(c, CURLOPT_CUSTOMREQUEST, method);
    }
    CURLcode rc = curl_easy_perform(c);
    curl_slist_free_all(h);
    if (rc != CURLE_OK) {
        fprintf(stderr, "curl %s %s: %s\n", method, path, curl_easy_strerror(rc));
        return -1;
    }
    curl_easy_getinfo(c, CURLINFO_RESPONSE_CODE, &r->status);
    return 0;
}

/* POST .../render as multipart: the JSON request + binary vertices. */
static int request_multipart(CURL *c, const char *path, const float *xyz, size_t nfloats, reply_t *r)
{
    char url[512];
    snprintf(url, sizeof url, "%s%s", g_url, path);
    r->body.n = 0;
    r->generation = 0;
    r->status = 0;
    curl_mime *mime = curl_mime_init(c);
    curl_mimepart *p = curl_mime_addpart(mime);
    curl_mime_name(p, "request");
    curl_mime_data(p, RENDER_JSON, CURL_ZERO_TERMINATED);
    p = curl_mime_addpart(mime);
    curl_mime_name(p, "vertices");
    curl_mime_type(p, "application/octet-stream");
    curl_mime_data(p, (const char *)xyz, nfloats * 4);
    struct curl_slist *h = curl_slist_append(NULL, "Expect:");
    curl_easy_setopt(c, CURLOPT_URL, url);
    curl_easy_setopt(c, CURLOPT_CUSTOMREQUEST, NULL);
    curl_easy_setopt(c, CURLOPT_POSTFIELDS, NULL);
    curl_easy_setopt(c, CURLOPT_HTTPHEADER, h);
    curl_easy_setopt(c, CURLOPT_MIMEPOST, mime);
    curl_easy_setopt(c, CURLOPT_WRITEFUNCTION, on_body);
    curl_easy_setopt(c, CURLOPT_WRITEDATA, &r->body);
    curl_easy_setopt(c, CURLOPT_HEADERFUNCTION, on_header);
    curl_easy_setopt(c, CURLOPT_HEADERDATA, r);
    CURLcode rc = curl_easy_perform(c);
    curl_easy_setopt(c, CURLOPT_MIMEPOST, NULL);
    curl_slist_free_all(h);
    curl_mime_free(mime);
    if (rc != CURLE_OK) return -1;
    curl_easy_getinfo(c, CURLINFO_RESPONSE_CODE, &r->status);
    return 0;
}

static uint64_t png_hash(const reply_t *r)
{
    cvr_image_t im;
    cvr_err_t e;
    if (cvr_png_decode(r->body.p, r->body.n, &im, &e)) return 0;
    uint64_t h = 1469598103934665603ull;
    for (size_t i = 0; i < (size_t)im.width * im.height * 4; i++) h = (h ^ im.rgba8[i]) * 1099511628211ull;
    cvr_image_free(&im);
    return h;
}

static uint64_t json_u64(const reply_t *r, const char *key)
{
    json_error_t je;
    json_t *o = json_loadb(r->body.p, r->body.n, 0, &je);
    uint64_t v = o ? (uint64_t)json_integer_value(json_object_get(o, key)) : 0;
    json_decref(o);
    return v;
}

static const char RENDER_BODY[] = "{\"width\":64,\"height\":64,"
                                  "\"camera\":{\"position\":[0.5,0.5,4],\"focal_point\":[0.5,0.5,0.5],\"view_angle\":40}}";

/* ---- the daemon ------------------------------------------------------------ */

static pid_t start_daemon(const char *cvrd, const char *log)
{
    posix_spawn_file_actions_t fa;
    posix_spawn_file_actions_init(&fa);
    posix_spawn_file_actions_addopen(&fa, 2, log, O_WRONLY | O_CREAT | O_TRUNC, 0644);
    posix_spawn_file_actions_addopen(&fa, 1, "/dev/null", O_WRONLY, 0);
    char *argv[] = { (char *)cvrd, "serve", "--listen", "127.0.0.1:0", "--shm-prefix", g_prefix,
                     "--threads", "2", "--no-demo", NULL };
    pid_t pid;
    if (posix_spawn(&pid, cvrd, &fa, NULL, argv, environ) != 0) return -1;
    posix_spawn_file_actions_destroy(&fa);
    for (int i = 0; i < 400; i++) {
        FILE *f = fopen(log, "r");
        char line[512];
        while (f && fgets(line, sizeof line, f)) {
            char *p = strstr(line, "listening on http://127.0.0.1:");
            if (p) {
                snprintf(g_url, sizeof g_url, "http://127.0.0.1:%d", atoi(p + 30));
                fclose(f);
                return pid;
            }
        }
        if (f) fclose(f);
        if (waitpid(pid, NULL, WNOHANG) == pid) return -1;
        usleep(50000);
    }
    kill(pid, SIGKILL);
    return -1;
}

/* ---- the clients ---------------------------------------------------------- */

typedef struct obs {
    uint64_t gen, hash;
} obs_t;

typedef struct reader_arg {
    obs_t *obs;
    int    n, cap, errors;
} reader_arg_t;

static void *reader_main(void *arg)
{
    reader_arg_t *a = arg;
    CURL *c = curl_easy_init();
    reply_t r = { 0 };
    while (!atomic_load(&g_stop)) {
        if (request(c, "POST", "/v1/grids/cbox/render", "application/json", RENDER_BODY,
                    sizeof RENDER_BODY - 1, &r) != 0 || r.status != 200) {
            a->errors++;
            continue;
        }
        if (a->n == a->cap) a->obs = realloc(a->obs, (size_t)(a->cap = a->cap * 2 + 64) * sizeof *a->obs);
        a->obs[a->n++] = (obs_t){ r.generation, png_hash(&r) };
    }
    free(r.body.p);
    curl_easy_cleanup(c);
    return NULL;
}

typedef struct writer_arg {
    int http_updates, shm_updates, errors;
    char shm_name[160];
} writer_arg_t;

static void *writer_main(void *arg)
{
    writer_arg_t *a = arg;
    CURL *c = curl_easy_init();
    reply_t r = { 0 };
    cvr_shm_t *shm = NULL;
    char msg[256];
    if (cvr_shm_map(a->shm_name, &shm, msg, sizeof msg) != 0) {
        fprintf(stderr, "writer: map %s: %s\n", a->shm_name, msg);
        a->errors++;
    }
    for (int i = 0; !atomic_load(&g_stop); i++) {
        int k = i % K;
        uint64_t g = 0;
        if (shm && i % 3 == 2) {
            if (cvr_shm_publish_vertices(shm, g_sets[k], 3 * g_nv, 5000, &g, msg, sizeof msg) != 0) {
                fprintf(stderr, "writer: shm publish: %s\n", msg);
                a->errors++;
                continue;
            }
            a->shm_updates++;
        } else {
            if (request(c, "PUT", "/v1/grids/cbox/vertices", "application/octet-stream", g_sets[k],
                        (size_t)g_nv * 12, &r) != 0 || r.status != 200) {
                a->errors++;
                continue;
            }
            g = json_u64(&r, "generation");
            a->http_updates++;
        }
        if (g > 0 && g < MAXGEN) atomic_store(&g_set_of[g], k);
        usleep(2000);
    }
    cvr_shm_unmap(shm);
    free(r.body.p);
    curl_easy_cleanup(c);
    return NULL;
}

typedef struct inline_arg {
    int frames, mismatches, errors;
} inline_arg_t;

static void *inline_main(void *arg)
{
    inline_arg_t *a = arg;
    CURL *c = curl_easy_init();
    reply_t r = { 0 };
    uint64_t last = 0;
    for (int i = 0; !atomic_load(&g_stop); i++) {
        int k = (i * 3 + 1) % K;
        /* even frames: vertices in the JSON; odd frames: multipart binary */
        int bad = i % 2 ? request_multipart(c, "/v1/grids/cbox/render", g_sets[k], (size_t)(3 * g_nv), &r)
                        : request(c, "POST", "/v1/grids/cbox/render", "application/json", g_sets_json[k],
                                  strlen(g_sets_json[k]), &r);
        if (bad != 0 || r.status != 200) {
            a->errors++;
            continue;
        }
        uint64_t g = r.generation;
        if (g > 0 && g < MAXGEN) atomic_store(&g_set_of[g], k);
        if (png_hash(&r) != g_ref[k] || g <= last) a->mismatches++;
        last = g;
        a->frames++;
    }
    free(r.body.p);
    curl_easy_cleanup(c);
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
    snprintf(g_prefix, sizeof g_prefix, "/cvrd-conc-%d-", (int)getpid());
    char log[1024];
    snprintf(log, sizeof log, "%s/concurrency-cvrd.log", argv[2]);
    char mk[1100];
    snprintf(mk, sizeof mk, "mkdir -p '%s'", argv[2]);
    if (system(mk) != 0) return 2;
    curl_global_init(CURL_GLOBAL_ALL);
    pid_t pid = start_daemon(argv[1], log);
    CHECK(pid > 0, "cvrd starts (log %s)", log);
    if (pid <= 0) return 1;

    CURL *c = curl_easy_init();
    reply_t r = { 0 };
    const char *create = "{\"id\":\"cbox\",\"generator\":{\"name\":\"box\",\"dims\":[12,12,12]}}";
    request(c, "POST", "/v1/grids", "application/json", create, strlen(create), &r);
    CHECK(r.status == 201, "create cbox: %ld %s", r.status, r.body.p ? r.body.p : "");
    char shm_name[160] = "";
    {
        json_error_t je;
        json_t *o = json_loadb(r.body.p, r.body.n, 0, &je);
        const char *s = json_string_value(json_object_get(o, "shm"));
        snprintf(shm_name, sizeof shm_name, "%s", s ? s : "");
        json_decref(o);
    }
    request(c, "GET", "/v1/grids/cbox/vertices", NULL, NULL, 0, &r);
    CHECK(r.status == 200 && r.body.n == 12 * 12 * 12 * 12, "get vertices");
    g_nv = (int64_t)(r.body.n / 12);
    for (int k = 0; k < K; k++) {
        g_sets[k] = malloc(r.body.n);
        memcpy(g_sets[k], r.body.p, r.body.n);
        float dx = 0.16f * (float)k - 0.24f, dy = (k % 2) ? 0.12f : -0.08f;
        for (int64_t v = 0; v < g_nv; v++) g_sets[k][3 * v] += dx, g_sets[k][3 * v + 1] += dy;
        size_t cap = (size_t)g_nv * 3 * 16 + 512, n = 0;
        char *j = malloc(cap);
        n += (size_t)snprintf(j + n, cap - n, "{\"width\":64,\"height\":64,%s,\"vertices\":[", CAMERA);
        for (int64_t i = 0; i < 3 * g_nv; i++)
            n += (size_t)snprintf(j + n, cap - n, "%s%.9g", i ? "," : "", (double)g_sets[k][i]);
        snprintf(j + n, cap - n, "]}");
        g_sets_json[k] = j;
    }
    /* References, one per set, rendered twice (determinism). */
    for (int k = 0; k < K; k++) {
        request(c, "PUT", "/v1/grids/cbox/vertices", "application/octet-stream", g_sets[k],
                (size_t)g_nv * 12, &r);
        uint64_t g = json_u64(&r, "generation");
        CHECK(r.status == 200 && g == (uint64_t)k + 2, "reference set %d -> generation %llu", k, (unsigned long long)g);
        atomic_store(&g_set_of[g], k);
        request(c, "POST", "/v1/grids/cbox/render", "application/json", RENDER_BODY, sizeof RENDER_BODY - 1, &r);
        g_ref[k] = png_hash(&r);
        CHECK(r.status == 200 && r.generation == g && g_ref[k] != 0, "reference render %d", k);
        request(c, "POST", "/v1/grids/cbox/render", "application/json", RENDER_BODY, sizeof RENDER_BODY - 1, &r);
        CHECK(png_hash(&r) == g_ref[k], "reference %d is deterministic", k);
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
    double t0 = now_s();
    while (now_s() - t0 < RUN_S) usleep(50000);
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
    CHECK(renders >= 30, "enough renders (%ld)", renders);
    CHECK(wa.http_updates >= 10 && wa.shm_updates >= 5, "the writer streamed (%d HTTP, %d shm)", wa.http_updates,
          wa.shm_updates);
    CHECK(gmax > gmin + 5, "renders saw many generations (%llu..%llu)", (unsigned long long)gmin, (unsigned long long)gmax);
    CHECK(unknown == 0, "every rendered generation was published by someone (%ld unknown)", unknown);
    CHECK(wrong == 0, "every image is exactly its generation's reference (%ld of %ld wrong)", wrong, renders);
    CHECK(ia.frames >= 5 && ia.mismatches == 0,
          "deform-and-render: each image shows exactly the vertices sent, generations increase (%d of %d wrong)",
          ia.mismatches, ia.frames);

    request(c, "GET", "/healthz", NULL, NULL, 0, &r);
    CHECK(r.status == 200, "daemon healthy afterwards");
    free(r.body.p);
    curl_easy_cleanup(c);
    kill(pid, SIGTERM);
    int st;
    waitpid(pid, &st, 0);
    CHECK(WIFEXITED(st) && WEXITSTATUS(st) == 0, "clean shutdown");
    char grep[1200];
    snprintf(grep, sizeof grep, "grep -q -E 'runtime error:|AddressSanitizer|LeakSanitizer' '%s'", log);
    CHECK(system(grep) != 0, "no sanitizer report in %s", log);
    char rm[256];
    snprintf(rm, sizeof rm, "rm -f /dev/shm/%s*", g_prefix + 1);
    if (system(rm) != 0) fprintf(stderr, "cleanup failed\n");
    for (int k = 0; k < K; k++) free(g_sets[k]), free(g_sets_json[k]);
    curl_global_cleanup();
    printf("%d checks, %d failures\n", checks, failures);
    return failures ? 1 : 0;
}
