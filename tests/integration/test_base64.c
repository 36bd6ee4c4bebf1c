/* test_base64.c - the base64 float decoder on its first use by several
 * threads at once: CHILDREN processes (each a first use) start THREADS
 * threads on one barrier, and every thread decodes the same valid base64
 * vertex string right after it; each must get the exact floats back.  Run
 * under ThreadSanitizer too (the TSan stage), where any unsynchronised
 * write to shared decoder state is reported.  One line per failure, exit 1.
 */
#include <jansson.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <unistd.h>

#include "jsonval.h"
#include "testutil.h"

enum { CHILDREN = 64, THREADS = 8, NFLOATS = 96 };

static pthread_barrier_t start;
static json_t *text;               /* the base64 string, shared read-only */
static float want[NFLOATS];

static void *decode(void *arg)
{
    (void)arg;
    pthread_barrier_wait(&start);
    float *v = NULL;
    int64_t n = 0;
    cvr_err_t err;
    int rc = cvr_json_floats(text, "vertices", &v, &n, &err);
    int ok = rc == 0 && n == NFLOATS && !memcmp(v, want, sizeof want);
    if (!ok) fprintf(stderr, "FAIL concurrent first decode: rc %d (%s), %lld floats\n", rc, rc ? err.msg : "",
                     (long long)n);
    free(v);
    return (void *)(intptr_t)!ok;
}

/* One process's first use: THREADS decodes released together; returns the
 * number that failed. */
static int first_use(void)
{
    pthread_t t[THREADS];
    pthread_barrier_init(&start, NULL, THREADS);
    int bad = 0;
    for (int i = 0; i < THREADS; i++)
        if (pthread_create(&t[i], NULL, decode, NULL)) return THREADS;
    for (int i = 0; i < THREADS; i++) {
        void *r;
        pthread_join(t[i], &r);
        bad += (int)(intptr_t)r;
    }
    pthread_barrier_destroy(&start);
    return bad;
}

static void encode(const uint8_t *b, size_t n, char *out)
{
    static const char A[] = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    size_t o = 0;
    for (size_t i = 0; i < n; i += 3) {
        uint32_t v = (uint32_t)b[i] << 16 | (i + 1 < n ? (uint32_t)b[i + 1] << 8 : 0) | (i + 2 < n ? b[i + 2] : 0);
        out[o++] = A[v >> 18 & 63], out[o++] = A[v >> 12 & 63];
        out[o++] = i + 1 < n ? A[v >> 6 & 63] : '=';
        out[o++] = i + 2 < n ? A[v & 63] : '=';
    }
    out[o] = '\0';
}

int main(void)
{
    char b64[4 * (4 * NFLOATS + 2) / 3 + 8];
    for (int i = 0; i < NFLOATS; i++) want[i] = 0.37f * (float)i - 7.1f;
    encode((const uint8_t *)want, sizeof want, b64);
    text = json_string(b64);
    TU_CHECK(text != NULL, "json_string");
    int failed_children = 0;
    for (int c = 0; c < CHILDREN; c++) {
        pid_t pid = fork();
        if (pid == 0) _exit(first_use() ? 1 : 0);
        int st = 0;
        TU_CHECK(pid > 0 && waitpid(pid, &st, 0) == pid, "fork/wait");
        if (!(WIFEXITED(st) && WEXITSTATUS(st) == 0)) failed_children++;
    }
    TU_CHECK(failed_children == 0, "%d of %d processes rejected valid base64 on first use", failed_children,
             CHILDREN);
    /* And the decoder still refuses what is not base64, in this process's
     * first use too. */
    json_t *bad = json_string("AAAA*AAA");
    float *v = NULL;
    int64_t n;
    cvr_err_t err;
    TU_CHECK(cvr_json_floats(bad, "vertices", &v, &n, &err) == CVR_EINVAL, "'*' refused");
    free(v);
    json_decref(bad);
    json_decref(text);
    return tu_summary("test_base64");
}
