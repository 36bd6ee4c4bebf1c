/* p3d_synth.h - test-side PLOT3D writer: synthetic grids in any encoding.
 *
 * Shared by tests/unit/test_plot3d.c and the fuzz tests; written from the
 * format description (plot3d.h; README, "The NASA data"), independently of
 * the reader.
 * A block holds its values as doubles; float32 files store (float)value, so a
 * reader is exact iff grid value == (float)value.  Values have full
 * mantissas (1/3 offsets) so misread float64 data never looks like zeros.
 * Every function here abort()s on allocation failure: this is test code.  Also here:
 * p3s_slurp, reading a whole file back (the NASA data, files written here).
 */
#ifndef P3D_SYNTH_H
#define P3D_SYNTH_H

#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct p3s_buf {
    uint8_t *p;
    size_t   len, cap;
} p3s_buf_t;

typedef struct p3s_enc {
    int    be;              /* 1 big-endian */
    int    markers;         /* 0, 4 or 8 */
    int    multi;           /* write a block count */
    int    prec;            /* 4 or 8 */
    int    iblank;          /* XYZ: int32 IBLANK after z */
    size_t trailing;        /* bytes appended after the last block */
    int    trailing_garbage;/* 1: non-zero trailing bytes, else zeros */
} p3s_enc_t;

typedef struct p3s_block {
    int32_t dims[3];
    int64_t n;
    double *xyz[3];         /* n each */
    int32_t *ib;            /* n */
    double *q[5];           /* n each: rho, rho u, rho v, rho w, rho e0 */
    double  qhead[4];       /* mach alpha re time */
} p3s_block_t;

static inline void *p3s_xmalloc(size_t n)
{
    void *p = malloc(n ? n : 1);
    if (!p) {
        fprintf(stderr, "p3d_synth: out of memory (%zu bytes)\n", n);
        abort();
    }
    return p;
}

static inline void p3s_reserve(p3s_buf_t *b, size_t extra)
{
    if (b->len + extra <= b->cap) return;
    size_t cap = b->cap ? b->cap : 256;
    while (cap < b->len + extra) cap *= 2;
    uint8_t *p = realloc(b->p, cap);
    if (!p) abort();
    b->p = p;
    b->cap = cap;
}

static inline void p3s_put_bytes(p3s_buf_t *b, const void *src, size_t n)
{
    p3s_reserve(b, n);
    memcpy(b->p + b->len, src, n);
    b->len += n;
}

static inline void p3s_put_uint(p3s_buf_t *b, uint64_t v, int width, int be)
{
    uint8_t t[8];
    if (width != 4 && width != 8) abort();
    for (int i = 0; i < width; i++)
        t[be ? width - 1 - i : i] = (uint8_t)(v >> (8 * i));
    p3s_put_bytes(b, t, (size_t)width);
}

static inline void p3s_put_i32(p3s_buf_t *b, int32_t v, int be) { p3s_put_uint(b, (uint32_t)v, 4, be); }

static inline void p3s_put_real(p3s_buf_t *b, double v, int prec, int be)
{
    if (prec == 4) {
        float f = (float)v;
        uint32_t u;
        memcpy(&u, &f, 4);
        p3s_put_uint(b, u, 4, be);
    } else {
        uint64_t u;
        memcpy(&u, &v, 8);
        p3s_put_uint(b, u, 8, be);
    }
}

/* Overwrite 4 bytes at off with v. */
static inline void p3s_patch_i32(p3s_buf_t *b, size_t off, int32_t v, int be)
{
    uint32_t u = (uint32_t)v;
    for (int i = 0; i < 4; i++) b->p[off + (size_t)(be ? 3 - i : i)] = (uint8_t)(u >> (8 * i));
}

/* Records: begin writes a placeholder marker, end patches both markers. */
static inline size_t p3s_begin(p3s_buf_t *b, const p3s_enc_t *e)
{
    size_t at = b->len;
    if (e->markers) p3s_put_uint(b, 0, e->markers, e->be);
    return at;
}

static inline void p3s_end(p3s_buf_t *b, const p3s_enc_t *e, size_t at)
{
    if (!e->markers) return;
    uint64_t n = b->len - at - (size_t)e->markers;
    size_t save = b->len;
    b->len = at;
    p3s_put_uint(b, n, e->markers, e->be);
    b->len = save;
    p3s_put_uint(b, n, e->markers, e->be);
}

static inline void p3s_header(p3s_buf_t *b, const p3s_enc_t *e, const p3s_block_t *blk, int nb)
{
    size_t r;
    if (e->multi) {
        r = p3s_begin(b, e);
        p3s_put_i32(b, nb, e->be);
        p3s_end(b, e, r);
    }
    r = p3s_begin(b, e);
    for (int i = 0; i < nb; i++)
        for (int a = 0; a < 3; a++) p3s_put_i32(b, blk[i].dims[a], e->be);
    p3s_end(b, e, r);
}

static inline void p3s_trailer(p3s_buf_t *b, const p3s_enc_t *e)
{
    for (size_t i = 0; i < e->trailing; i++) {
        uint8_t c = e->trailing_garbage ? (uint8_t)(0x5a + 13 * i) | 1 : 0;
        p3s_put_bytes(b, &c, 1);
    }
}

static inline void p3s_write_xyz(p3s_buf_t *b, const p3s_enc_t *e, const p3s_block_t *blk, int nb)
{
    p3s_header(b, e, blk, nb);
    for (int i = 0; i < nb; i++) {
        size_t r = p3s_begin(b, e);
        for (int a = 0; a < 3; a++)
            for (int64_t v = 0; v < blk[i].n; v++) p3s_put_real(b, blk[i].xyz[a][v], e->prec, e->be);
        if (e->iblank)
            for (int64_t v = 0; v < blk[i].n; v++) p3s_put_i32(b, blk[i].ib[v], e->be);
        p3s_end(b, e, r);
    }
    p3s_trailer(b, e);
}

static inline void p3s_write_q(p3s_buf_t *b, const p3s_enc_t *e, const p3s_block_t *blk, int nb)
{
    p3s_header(b, e, blk, nb);
    for (int i = 0; i < nb; i++) {
        size_t r = p3s_begin(b, e);
        for (int h = 0; h < 4; h++) p3s_put_real(b, blk[i].qhead[h], e->prec, e->be);
        p3s_end(b, e, r);
        r = p3s_begin(b, e);
        for (int a = 0; a < 5; a++)
            for (int64_t v = 0; v < blk[i].n; v++) p3s_put_real(b, blk[i].q[a][v], e->prec, e->be);
        p3s_end(b, e, r);
    }
    p3s_trailer(b, e);
}

static inline uint32_t p3s_hash(uint64_t x)
{
    x ^= x >> 33;
    x *= 0xff51afd7ed558ccdULL;
    x ^= x >> 33;
    x *= 0xc4ceb9fe1a85ec53ULL;
    x ^= x >> 33;
    return (uint32_t)x;
}

/* A block with deterministic values from `seed`.  IBLANK cycles through
 * 1, 1, 0, -1, 2, -3 starting with 1; density is positive except at vertex
 * 3 (zero, to exercise the guard) when n > 3. */
static inline void p3s_block_make(p3s_block_t *blk, int32_t ni, int32_t nj, int32_t nk, uint32_t seed)
{
    static const int32_t ibp[6] = { 1, 1, 0, -1, 2, -3 };
    memset(blk, 0, sizeof *blk);
    blk->dims[0] = ni;
    blk->dims[1] = nj;
    blk->dims[2] = nk;
    blk->n = (int64_t)ni * nj * nk;
    size_t n = (size_t)blk->n;
    for (int a = 0; a < 3; a++) blk->xyz[a] = p3s_xmalloc(n * sizeof(double));
    for (int a = 0; a < 5; a++) blk->q[a] = p3s_xmalloc(n * sizeof(double));
    blk->ib = p3s_xmalloc(n * sizeof(int32_t));
    for (size_t v = 0; v < n; v++) {
        for (int a = 0; a < 3; a++) {
            uint32_t h = p3s_hash(((uint64_t)seed << 40) ^ ((uint64_t)a << 32) ^ v) & 0xffff;
            blk->xyz[a][v] = ((double)h - 32768.0) / 64.0 + 1.0 / 3.0;
        }
        for (int a = 0; a < 5; a++) {
            uint32_t h = p3s_hash(((uint64_t)seed << 40) ^ ((uint64_t)(a + 8) << 32) ^ v) & 0xffff;
            double x = ((double)h - 32768.0) / 4096.0 + 1.0 / 3.0;
            if (a == 0) x = 0.05 + (double)h / 8192.0 + 1.0 / 3.0; /* density > 0 */
            if (a == 4) x = 10.0 + (double)h / 1024.0 + 1.0 / 7.0; /* energy */
            blk->q[a][v] = x;
        }
        if (v == 3) blk->q[0][v] = 0.0;
        blk->ib[v] = ibp[v % 6];
    }
    blk->qhead[0] = 2.5 + seed;      /* mach */
    blk->qhead[1] = 0.25 * seed;     /* alpha */
    blk->qhead[2] = 2.0e6 + seed;    /* re */
    blk->qhead[3] = 1.0 / 3.0;       /* time */
}

static inline void p3s_block_free(p3s_block_t *blk)
{
    for (int a = 0; a < 3; a++) free(blk->xyz[a]);
    for (int a = 0; a < 5; a++) free(blk->q[a]);
    free(blk->ib);
    memset(blk, 0, sizeof *blk);
}

/* The whole file at path: a malloc'd buffer (caller frees) and its size in
 * *len; NULL when it cannot be opened or read, *len then untouched. */
static inline uint8_t *p3s_slurp(const char *path, size_t *len)
{
    FILE *f = fopen(path, "rb");
    if (!f) return NULL;
    fseek(f, 0, SEEK_END);
    long n = ftell(f);
    fseek(f, 0, SEEK_SET);
    if (n < 0) {
        fclose(f);
        return NULL;
    }
    uint8_t *p = p3s_xmalloc((size_t)n);
    size_t got = fread(p, 1, (size_t)n, f);
    fclose(f);
    if (got != (size_t)n) {
        free(p);
        return NULL;
    }
    *len = (size_t)n;
    return p;
}

#endif
