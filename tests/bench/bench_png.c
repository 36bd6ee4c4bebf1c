/* bench_png.c - PNG encoding speed of real frames: the daemon's encoder
 * (cvr_png_encode at levels 0, 1, 6) and libpng filter / zlib strategy
 * candidates for its default level, on RGBA images (PNG files, e.g. written
 * by `cvrd render`).  Every encode is decoded again and compared with the
 * image pixel for pixel (a lossless encoder must give it back exactly).
 *
 *   bench_png [--runs N] [--only K] FRAME.png...
 *
 * --only K runs candidate K alone (0-based, in the table's order; -1: none,
 * only the decoding), for instruction counts under callgrind, which do not
 * depend on the machine's load.
 *
 * The candidates run interleaved (one encode of each in turn, N rounds), so
 * a noisy neighbour slows all of them alike; the table gives per frame the
 * median and the minimum time over the rounds and the encoded size.
 * Not a test: it prints a table and fails only when a round trip differs.
 */
/* libpng's header by its versioned path: "png.h" below is the daemon's
 * encoder, whose directory is on the include path. */
#include <libpng16/png.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <zlib.h>

#include "cvr_clock.h"
#include "png.h"
#include "pngdec.h"

typedef struct cand {
    const char *name;
    int level;      /* cvr_png_encode level, or the zlib level of a candidate */
    int product;    /* 1: cvr_png_encode; 0: libpng with the settings below */
    int filter, strategy, window_bits, mem_level;
} cand_t;

/* The daemon's levels, then libpng + zlib settings at zlib level 1: a
 * fixed filter (or none), the strategy (Z_RLE: runs only; HUFFMAN: no
 * matches; FAST: level 1's matcher), window bits and memLevel (the block
 * buffer: 2^(memLevel+6) symbols). */
static const cand_t CANDS[] = {
    { "cvr_png_encode level 0", 0, 1, 0, 0, 0, 0 },
    { "cvr_png_encode level 1", 1, 1, 0, 0, 0, 0 },
    { "cvr_png_encode level 6", 6, 1, 0, 0, 0, 0 },
    { "L1 SUB  RLE mem8", 1, 0, PNG_FILTER_SUB, Z_RLE, 15, 8 },
    { "L1 SUB  RLE mem9", 1, 0, PNG_FILTER_SUB, Z_RLE, 15, 9 },
    { "L1 SUB  RLE mem7", 1, 0, PNG_FILTER_SUB, Z_RLE, 15, 7 },
    { "L1 SUB  RLE mem6", 1, 0, PNG_FILTER_SUB, Z_RLE, 15, 6 },
    { "L1 SUB  RLE mem4", 1, 0, PNG_FILTER_SUB, Z_RLE, 15, 4 },
    { "L1 UP   RLE mem8", 1, 0, PNG_FILTER_UP, Z_RLE, 15, 8 },
    { "L1 NONE RLE mem8", 1, 0, PNG_FILTER_NONE, Z_RLE, 15, 8 },
    { "L1 SUB  HUFFMAN mem8", 1, 0, PNG_FILTER_SUB, Z_HUFFMAN_ONLY, 15, 8 },
    { "L1 SUB  FAST mem8", 1, 0, PNG_FILTER_SUB, Z_DEFAULT_STRATEGY, 15, 8 },
    { "L1 NONE FAST mem8", 1, 0, PNG_FILTER_NONE, Z_DEFAULT_STRATEGY, 15, 8 },
};
enum { NC = sizeof CANDS / sizeof CANDS[0] };

typedef struct mem {
    uint8_t *p;
    size_t   n, cap;
} mem_t;

static void mem_write(png_structp png, png_bytep d, png_size_t n)
{
    mem_t *m = png_get_io_ptr(png);
    if (m->n + n > m->cap) {
        size_t cap = m->cap ? m->cap : 65536;
        while (cap < m->n + n) cap *= 2;
        uint8_t *p = realloc(m->p, cap);
        if (!p) png_error(png, "out of memory");
        m->p = p, m->cap = cap;
    }
    memcpy(m->p + m->n, d, n);
    m->n += n;
}
static void mem_flush(png_structp png) { (void)png; }

/* A candidate encode with libpng: 0 and m filled, or -1. */
static int encode_cand(const cvr_image_t *im, const cand_t *c, mem_t *m, png_bytep *rows)
{
    m->n = 0;
    png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, NULL, NULL, NULL);
    png_infop info = png ? png_create_info_struct(png) : NULL;
    if (!png || !info || setjmp(png_jmpbuf(png))) {
        png_destroy_write_struct(&png, info ? &info : NULL);
        return -1;
    }
    png_set_write_fn(png, m, mem_write, mem_flush);
    png_set_compression_level(png, c->level);
    png_set_filter(png, 0, c->filter);
    png_set_compression_strategy(png, c->strategy);
    png_set_compression_window_bits(png, c->window_bits);
    png_set_compression_mem_level(png, c->mem_level);
    png_set_compression_buffer_size(png, 256 * 1024);
    png_set_IHDR(png, info, (png_uint_32)im->width, (png_uint_32)im->height, 8, PNG_COLOR_TYPE_RGB_ALPHA,
                 PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
    for (int y = 0; y < im->height; y++) rows[y] = im->rgba8 + (size_t)y * im->width * 4;
    png_set_rows(png, info, rows);
    png_write_png(png, info, PNG_TRANSFORM_IDENTITY, NULL);
    png_destroy_write_struct(&png, &info);
    return 0;
}

static int dcmp(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static int same_pixels(const cvr_image_t *im, const void *data, size_t len)
{
    cvr_image_t back = { 0 };
    cvr_err_t err;
    if (tu_png_decode(data, len, &back, &err)) return 0;
    int same = back.width == im->width && back.height == im->height &&
               !memcmp(back.rgba8, im->rgba8, (size_t)im->width * im->height * 4);
    cvr_image_free(&back);
    return same;
}

int main(int argc, char **argv)
{
    int runs = 21, first = 1, only = -2;
    for (; first + 1 < argc && argv[first][0] == '-'; first += 2) {
        if (!strcmp(argv[first], "--runs")) runs = atoi(argv[first + 1]);
        else if (!strcmp(argv[first], "--only")) only = atoi(argv[first + 1]);
        else break;
    }
    if (first >= argc || runs < 1 || only < -2 || only >= NC) {
        fprintf(stderr, "usage: bench_png [--runs N] [--only K] FRAME.png...\n");
        return 2;
    }
    int bad = 0;
    printf("%-28s %-14s %9s %9s %9s\n", "encoder", "frame", "median ms", "min ms", "bytes");
    for (int f = first; f < argc; f++) {
        FILE *fp = fopen(argv[f], "rb");
        if (!fp) {
            fprintf(stderr, "bench_png: cannot open %s\n", argv[f]);
            return 1;
        }
        mem_t file = { 0 };
        uint8_t buf[65536];
        for (size_t n; (n = fread(buf, 1, sizeof buf, fp)) > 0;) {
            if (file.n + n > file.cap) {
                file.cap = (file.n + n) * 2;
                file.p = realloc(file.p, file.cap);
            }
            memcpy(file.p + file.n, buf, n);
            file.n += n;
        }
        fclose(fp);
        cvr_image_t im = { 0 };
        cvr_err_t err;
        if (tu_png_decode(file.p, file.n, &im, &err)) {
            fprintf(stderr, "bench_png: %s: %s\n", argv[f], err.msg);
            return 1;
        }
        free(file.p);
        const char *base = strrchr(argv[f], '/') ? strrchr(argv[f], '/') + 1 : argv[f];
        double *ms = calloc((size_t)NC * runs, sizeof *ms);
        size_t size[NC] = { 0 };
        png_bytep *rows = malloc((size_t)im.height * sizeof *rows);
        mem_t m = { 0 };
        for (int r = 0; r < runs; r++)
            for (int c = 0; c < NC; c++) {
                if (only != -2 && c != only) continue;
                const double t0 = cvr_now_ms();
                if (CANDS[c].product) {
                    cvr_png_t out;
                    if (cvr_png_encode(&im, CANDS[c].level, &out, &err)) {
                        fprintf(stderr, "bench_png: encode: %s\n", err.msg);
                        return 1;
                    }
                    ms[c * runs + r] = cvr_now_ms() - t0;
                    size[c] = out.len;
                    if (r == 0 && !same_pixels(&im, out.data, out.len)) {
                        fprintf(stderr, "bench_png: %s: %s does not decode to the image\n", base, CANDS[c].name);
                        bad = 1;
                    }
                    cvr_png_free(&out);
                } else {
                    if (encode_cand(&im, &CANDS[c], &m, rows)) {
                        fprintf(stderr, "bench_png: candidate %s failed\n", CANDS[c].name);
                        return 1;
                    }
                    ms[c * runs + r] = cvr_now_ms() - t0;
                    size[c] = m.n;
                    if (r == 0 && !same_pixels(&im, m.p, m.n)) {
                        fprintf(stderr, "bench_png: %s: %s does not decode to the image\n", base, CANDS[c].name);
                        bad = 1;
                    }
                }
            }
        for (int c = 0; c < NC; c++) {
            if (only != -2 && c != only) continue;
            double *v = ms + c * runs;
            qsort(v, (size_t)runs, sizeof *v, dcmp);
            printf("%-28s %-14s %9.2f %9.2f %9zu\n", CANDS[c].name, base, v[runs / 2], v[0], size[c]);
        }
        free(m.p);
        free(rows);
        free(ms);
        cvr_image_free(&im);
    }
    return bad;
}
