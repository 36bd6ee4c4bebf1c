/* png.c - libpng encoder to a growable memory buffer, and a small decoder.
 *
 * Speed matters more than size here: the PNG is encoded on the request path
 * after every render, so the default level 1 uses a fixed filter and Z_RLE
 * (measurements at configure()).  Errors from libpng arrive by longjmp; everything
 * that must be freed on that path lives in the `enc_t` context, never in
 * locals modified after setjmp.
 */
#include "png.h"

#include <png.h>
#include <stdlib.h>
#include <string.h>
#include <zlib.h>

#include "cvr_clock.h"

typedef struct enc {
    uint8_t *buf;
    size_t   len, cap;
    int      oom;
} enc_t;

static void write_fn(png_structp png, png_bytep data, png_size_t n)
{
    enc_t *e = png_get_io_ptr(png);
    if (e->oom) return;
    if (e->len + n > e->cap) {
        size_t cap = e->cap ? e->cap : 4096;
        while (cap < e->len + n) cap *= 2;
        uint8_t *nb = realloc(e->buf, cap);
        if (!nb) {
            e->oom = 1;
            png_error(png, "out of memory");
        }
        e->buf = nb;
        e->cap = cap;
    }
    memcpy(e->buf + e->len, data, n);
    e->len += n;
}

static void flush_fn(png_structp png) { (void)png; }

static void error_fn(png_structp png, png_const_charp msg)
{
    (void)msg;
    png_longjmp(png, 1);
}

static void warn_fn(png_structp png, png_const_charp msg) { (void)png; (void)msg; }

/* Encoder settings, per level.  CHOICE, measured (best of 5, 2-core dev box)
 * on a real 500x500 Blunt Fin frame (smooth colour, transparent surround):
 *   level 1  SUB + Z_RLE      2.9 ms  66 KB   <- default
 *   level 1  UP + Z_RLE       3.2 ms  74 KB
 *   level 1  none + default   3.6 ms  89 KB
 *   level 1  libpng adaptive  7.7 ms  67 KB   (per-row filter heuristic: slow)
 *   level 6  UP + default    14.2 ms  49 KB
 *   level 6  adaptive        18.7 ms  45 KB
 * A fixed SUB filter is as small as libpng's adaptive choice at 40% of the
 * time, and Z_RLE beats the default matcher on such images.  Levels 2..3
 * keep the fixed filter with the default strategy; >= 4 let libpng choose
 * filters per row (smallest output, for archiving).
 * Level 1 also takes zlib memLevel 6 (a 4k-symbol block buffer instead of
 * 16k): 8-14% fewer instructions per frame at the same size (within 2%),
 * counted under callgrind by tests/bench/bench_png.c on five 500x500 NASA
 * frames (32-41M instructions a frame at memLevel 8, 28-37M at 6; memLevel
 * 4 and 9, UP, NONE, Huffman-only and the fast matcher were slower or
 * larger; proto/RENDERING.md, "PNG encoding"). */
static void configure(png_structp png, int level)
{
    png_set_compression_level(png, level);
    if (level == 0) {
        png_set_filter(png, 0, PNG_FILTER_NONE);
    } else if (level == 1) {
        png_set_filter(png, 0, PNG_FILTER_SUB);
        png_set_compression_strategy(png, Z_RLE);
        png_set_compression_mem_level(png, 6);
    } else if (level <= 3) {
        png_set_filter(png, 0, PNG_FILTER_SUB);
        png_set_compression_strategy(png, Z_DEFAULT_STRATEGY);
    } else {
        png_set_filter(png, 0, PNG_ALL_FILTERS);
        png_set_compression_strategy(png, Z_DEFAULT_STRATEGY);
    }
    png_set_compression_buffer_size(png, 256 * 1024);
}

int cvr_png_encode(const cvr_image_t *im, int level_in, cvr_png_t *out, cvr_err_t *err)
{
    memset(out, 0, sizeof *out);
    volatile int level = (level_in < 0 || level_in > CVR_PNG_LEVEL_MAX) ? CVR_PNG_DEFAULT_LEVEL : level_in;
    if (!im || !im->rgba8 || im->width < 1 || im->height < 1)
        return cvr_err_set(err, CVR_EINVAL, "", "no image to encode");
    double t0 = cvr_now_ms();
    enc_t *e = calloc(1, sizeof *e);
    png_bytep *rows = malloc((size_t)im->height * sizeof *rows);
    if (!e || !rows) {
        free(e);
        free(rows);
        return cvr_err_set(err, CVR_ENOMEM, "", "out of memory encoding the PNG");
    }
    /* A first guess that avoids most reallocations: a quarter of raw. */
    e->cap = (size_t)im->width * im->height + 1024;
    e->buf = malloc(e->cap);
    if (!e->buf) e->cap = 0;
    png_structp png = png_create_write_struct(PNG_LIBPNG_VER_STRING, NULL, error_fn, warn_fn);
    png_infop info = png ? png_create_info_struct(png) : NULL;
    if (!png || !info) goto fail;
    if (setjmp(png_jmpbuf(png))) goto fail;
    png_set_write_fn(png, e, write_fn, flush_fn);
    configure(png, level);
    png_set_IHDR(png, info, (png_uint_32)im->width, (png_uint_32)im->height, 8,
                 PNG_COLOR_TYPE_RGB_ALPHA, PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT,
                 PNG_FILTER_TYPE_DEFAULT);
    for (int y = 0; y < im->height; y++) rows[y] = im->rgba8 + (size_t)y * im->width * 4;
    png_set_rows(png, info, rows);
    png_write_png(png, info, PNG_TRANSFORM_IDENTITY, NULL);
    png_destroy_write_struct(&png, &info);
    free(rows);
    out->data = e->buf;
    out->len = e->len;
    out->encode_ms = cvr_now_ms() - t0;
    free(e);
    return 0;
fail:
    if (png) png_destroy_write_struct(&png, info ? &info : NULL);
    int oom = e->oom;
    free(e->buf);
    free(e);
    free(rows);
    return cvr_err_set(err, oom ? CVR_ENOMEM : CVR_EINTERNAL, "",
                       oom ? "out of memory encoding the PNG" : "PNG encoder failed");
}

void cvr_png_free(cvr_png_t *p)
{
    if (!p) return;
    free(p->data);
    p->data = NULL;
    p->len = 0;
}
