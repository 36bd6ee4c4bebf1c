/* fuzz_plot3d.c - deterministic mutation fuzzing of cvr_plot3d_load_mem.
 *
 * Seeds: synthetic XYZ/Q pairs in many encodings (p3d_synth.h) and the six
 * NASA files from $CVR_DATA_DIR (tu_data_dir: without the directory the
 * run uses the synthetic seeds alone and ends as skipped, or fails with
 * CVR_REQUIRE_DATA set).  Each
 * iteration mutates a seed (bit flips, interesting int32s at header and
 * marker positions, truncation, extension, splices) and loads it, alone or
 * with a matching/mutated Q, under random options.  A load must either
 * succeed with a sound grid no larger than the file backs, or fail with a
 * negative code, a one-line message and *out untouched.  Fixed seed, fixed
 * iteration count (CVR_FUZZ_ITERS overrides), wall-clock cap of 15 s.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "plot3d.h"
#include "p3d_synth.h"
#include "testutil.h"

typedef struct seed {
    char     name[64];
    uint8_t *x, *q;
    size_t   xl, ql;
} seed_t;

#define MAX_SEEDS 64
static seed_t seeds[MAX_SEEDS];
static int nseeds;

static uint64_t rng = 0x9e3779b97f4a7c15ULL;
static uint64_t next(void)
{
    rng ^= rng << 13;
    rng ^= rng >> 7;
    rng ^= rng << 17;
    return rng;
}
static size_t below(size_t n) { return n ? (size_t)(next() % n) : 0; }

static uint8_t *dup_bytes(const uint8_t *p, size_t n)
{
    uint8_t *d = p3s_xmalloc(n);
    if (n) memcpy(d, p, n);
    return d;
}

static void add_synth(const p3s_enc_t *e, int nb, const int32_t (*dims)[3])
{
    p3s_block_t blk[4];
    for (int b = 0; b < nb; b++) p3s_block_make(&blk[b], dims[b][0], dims[b][1], dims[b][2], (uint32_t)b + 1);
    p3s_buf_t xb = { 0 }, qb = { 0 };
    p3s_write_xyz(&xb, e, blk, nb);
    p3s_enc_t eq = *e;
    eq.iblank = 0;
    p3s_write_q(&qb, &eq, blk, nb);
    seed_t *s = &seeds[nseeds++];
    snprintf(s->name, sizeof s->name, "synth-%s-m%d-%s-f%d-%s", e->be ? "be" : "le", e->markers,
             e->multi ? "multi" : "single", 8 * e->prec, e->iblank ? "ib" : "noib");
    s->x = xb.p;
    s->xl = xb.len;
    s->q = qb.p;
    s->ql = qb.len;
    for (int b = 0; b < nb; b++) p3s_block_free(&blk[b]);
}

/* Mutate a copy of p[0..n): returns the new buffer and *out_n. */
static uint8_t *mutate(const uint8_t *p, size_t n, size_t *out_n)
{
    static const int32_t interesting[] = { 0,  1,  -1, 2,  3,  4,  8,  12, 16, 24, 28, 40,
                                           -2, 255, 256, 65535, 65536, 1 << 20, (1 << 20) + 1,
                                           INT32_MAX, INT32_MIN, 0x7fc00000, 0x7f800000,
                                           0x3f800000 };
    size_t cap = n + 4096;
    uint8_t *d = p3s_xmalloc(cap);
    memcpy(d, p, n);
    size_t len = n;
    int rounds = 1 + (int)below(4);
    for (int r = 0; r < rounds; r++) {
        switch (below(9)) {
        case 0: /* flip bits anywhere */
            for (int k = 0, m = 1 + (int)below(8); k < m && len; k++) d[below(len)] ^= (uint8_t)(1u << below(8));
            break;
        case 1: /* an interesting int32 in the first 64 bytes (header, markers) */
        case 2: {
            if (len < 4) break;
            size_t lim = len - 3 < 64 ? len - 3 : 64;
            size_t at = below(lim) & ~(size_t)(below(4) ? 3 : 0);
            uint32_t u = (uint32_t)interesting[below(sizeof interesting / sizeof interesting[0])];
            if (below(3) == 0) u += (uint32_t)below(5) - 2u;   /* wraps, no signed overflow */
            if (below(2)) u = __builtin_bswap32(u);
            memcpy(d + at, &u, 4);
            break;
        }
        case 3: /* an interesting int32 near the end (trailing markers, IBLANK) */
            if (len >= 4) {
                size_t back = below(len - 3 < 64 ? len - 3 : 64); /* <= len - 4 */
                size_t at = len - 4 - back;
                uint32_t u = (uint32_t)interesting[below(sizeof interesting / sizeof interesting[0])];
                memcpy(d + at, &u, 4);
            }
            break;
        case 4: /* truncate */
            len = below(len + 1);
            break;
        case 5: /* truncate a little */
            len -= below(len < 16 ? len + 1 : 16);
            break;
        case 6: { /* extend with zeros or noise */
            size_t add = below(cap - len + 1);
            int noise = (int)below(2);
            for (size_t k = 0; k < add; k++) d[len + k] = noise ? (uint8_t)next() : 0;
            len += add;
            break;
        }
        case 7: { /* copy a chunk over another place */
            if (len < 2) break;
            size_t a = below(len), b = below(len), m = below(len - (a > b ? a : b) + 1);
            memmove(d + b, d + a, m);
            break;
        }
        case 8: /* random bytes in a random range */
            for (size_t k = 0, at = below(len + 1), m = below(64); k < m && at + k < len; k++)
                d[at + k] = (uint8_t)next();
            break;
        }
    }
    *out_n = len;
    return d;
}

static long n_ok, n_fail, n_bad;

static void check_one(const uint8_t *x, size_t xl, const uint8_t *q, size_t ql,
                      const cvr_plot3d_opts_t *o, const char *what, long it)
{
    cvr_grid_t *sentinel = (cvr_grid_t *)&n_ok, *g = sentinel;
    cvr_err_t err;
    cvr_err_clear(&err);
    int rc = cvr_plot3d_load_mem(x, xl, "fuzz.xyz", q, ql, "fuzz.q", o, &g, &err);
    const char *bad = NULL;
    if (rc == 0) {
        int64_t maxv = o->max_vertices > 0 ? o->max_vertices : CVR_DEFAULT_MAX_VERTICES;
        if (g == sentinel || !g) bad = "success without a grid";
        else if (g->dims[0] < 2 || g->dims[1] < 2 || g->dims[2] < 2) bad = "dims < 2";
        else if (g->n_vertices != (int64_t)g->dims[0] * g->dims[1] * g->dims[2]) bad = "n != product";
        else if (g->n_vertices > maxv) bad = "more than max_vertices";
        else if ((uint64_t)g->n_vertices * 12 > xl) bad = "more vertices than the XYZ file backs";
        else if (q && (uint64_t)g->n_vertices * 20 > ql) bad = "more vertices than the Q file backs";
        else if (g->nfields != (q ? 7 : 0)) bad = "wrong field count";
        else if (o->iblank == CVR_IBLANK_IGNORE && g->blank) bad = "blank with iblank=ignore";
        else if (!cvr_all_finite(g->xyz, 3 * g->n_vertices, NULL)) bad = "non-finite xyz";
        else
            for (int f = 0; f < g->nfields; f++)
                if (!cvr_all_finite(g->fields[f].values, g->n_vertices, NULL)) bad = "non-finite field";
        if (!bad && g->blank)
            for (int64_t v = 0; v < g->n_vertices; v++)
                if (g->blank[v] > 1) bad = "blank not 0/1";
        if (g != sentinel) cvr_grid_destroy(g);
        n_ok++;
    } else {
        if (rc > 0) bad = "positive return code";
        else if (g != sentinel) bad = "*out changed on failure";
        else if (!err.msg[0]) bad = "failure without a message";
        else if (strchr(err.msg, '\n')) bad = "message is not one line";
        else if (err.code != rc) bad = "err.code != rc";
        else if (rc != CVR_EFORMAT && rc != CVR_EINVAL && rc != CVR_ELIMIT && rc != CVR_ENONFINITE)
            bad = "unexpected error code";
        n_fail++;
    }
    if (bad) {
        n_bad++;
        fprintf(stderr, "FAIL iteration %ld (%s): %s (rc %d, msg '%s')\n", it, what, bad, rc, err.msg);
    }
}

int main(void)
{
    /* synthetic seeds: every byte order x marker width, mixed others */
    static const int32_t d1[1][3] = { { 4, 3, 5 } };
    static const int32_t d3[3][3] = { { 3, 4, 5 }, { 2, 2, 2 }, { 5, 3, 2 } };
    for (int be = 0; be < 2; be++)
        for (int m = 0; m <= 8; m += 4)
            for (int v = 0; v < 4; v++) {
                p3s_enc_t e = { be, m, v & 1, (v & 2) ? 8 : 4, (v == 1 || v == 2), v == 3 ? 484 : 0, 0 };
                if (v & 1) add_synth(&e, 3, d3);
                else add_synth(&e, 1, d1);
            }
    const char *dir = tu_data_dir();
    static const char *const real[3][3] = { { "bluntfin", "bluntfinxyz.bin", "bluntfinq.bin" },
                                            { "lox-post", "postxyz.bin", "postq.bin" },
                                            { "combustor", "combxyz.bin", "combq.bin" } };
    int first_real = nseeds;
    if (!dir && tu_failures) return 1;   /* data required and absent */
    for (int i = 0; dir && i < 3; i++) {
        char xp[1024], qp[1024];
        snprintf(xp, sizeof xp, "%s/%s/%s", dir, real[i][0], real[i][1]);
        snprintf(qp, sizeof qp, "%s/%s/%s", dir, real[i][0], real[i][2]);
        seed_t *s = &seeds[nseeds];
        s->x = p3s_slurp(xp, &s->xl);
        s->q = p3s_slurp(qp, &s->ql);
        if (!s->x || !s->q) {
            fprintf(stderr, "FAIL: cannot read %s / %s\n", xp, qp);
            return 1;
        }
        snprintf(s->name, sizeof s->name, "%s", real[i][0]);
        nseeds++;
    }

    /* Every seed must load as is: otherwise the mutations start from nothing. */
    for (int i = 0; i < nseeds; i++) {
        cvr_grid_t *g = NULL;
        cvr_err_t err;
        if (cvr_plot3d_load_mem(seeds[i].x, seeds[i].xl, "x", seeds[i].q, seeds[i].ql, "q", NULL, &g, &err)) {
            fprintf(stderr, "FAIL: seed %s does not load: %s\n", seeds[i].name, err.msg);
            return 1;
        }
        cvr_grid_destroy(g);
    }

    long iters = 150000; /* ~5 s optimized; ASan stops at the cap */
    if (getenv("CVR_FUZZ_ITERS")) iters = atol(getenv("CVR_FUZZ_ITERS"));
    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    long it = 0;
    double secs = 0;
    for (; it < iters; it++) {
        /* real files are ~1000x larger: pick them 1 time in 50 */
        int si = below(50) == 0 && nseeds > first_real ? first_real + (int)below(3)
                                                        : (int)below((size_t)first_real);
        const seed_t *s = &seeds[si];
        cvr_plot3d_opts_t o = { 0 };
        o.block = below(8) == 0 ? (int)below(5) - 1 : 0;
        o.iblank = below(2) ? CVR_IBLANK_HONOR : CVR_IBLANK_IGNORE;
        o.max_vertices = below(10) == 0 ? (int64_t)below(200) : 0;
        size_t xl, ql;
        uint8_t *x, *q = NULL;
        char what[128];
        switch (below(3)) {
        case 0: /* mutated XYZ alone */
            x = mutate(s->x, s->xl, &xl);
            snprintf(what, sizeof what, "%.64s: xyz mutated", s->name);
            check_one(x, xl, NULL, 0, &o, what, it);
            break;
        case 1: /* mutated XYZ, intact Q */
            x = mutate(s->x, s->xl, &xl);
            q = dup_bytes(s->q, s->ql);
            ql = s->ql;
            snprintf(what, sizeof what, "%.64s: xyz mutated + q", s->name);
            check_one(x, xl, q, ql, &o, what, it);
            break;
        default: /* intact XYZ, mutated Q */
            x = dup_bytes(s->x, s->xl);
            xl = s->xl;
            q = mutate(s->q, s->ql, &ql);
            snprintf(what, sizeof what, "%.64s: q mutated", s->name);
            check_one(x, xl, q, ql, &o, what, it);
            break;
        }
        free(x);
        free(q);
        if ((it & 255) == 255) {
            clock_gettime(CLOCK_MONOTONIC, &t1);
            secs = (double)(t1.tv_sec - t0.tv_sec) + 1e-9 * (double)(t1.tv_nsec - t0.tv_nsec);
            if (secs > 15.0) {
                it++;
                break;
            }
        }
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    secs = (double)(t1.tv_sec - t0.tv_sec) + 1e-9 * (double)(t1.tv_nsec - t0.tv_nsec);
    printf("fuzz_plot3d: %ld iterations over %d seeds in %.1f s: %ld loaded, %ld rejected, %ld bad\n",
           it, nseeds, secs, n_ok, n_fail, n_bad);
    for (int i = 0; i < nseeds; i++) {
        free(seeds[i].x);
        free(seeds[i].q);
    }
    /* A fuzzer that never gets past detection, or never rejects, tests nothing. */
    if (n_ok == 0 || n_fail == 0) {
        fprintf(stderr, "FAIL: degenerate run (%ld loaded, %ld rejected)\n", n_ok, n_fail);
        return 1;
    }
    return n_bad ? 1 : tu_status();
}
