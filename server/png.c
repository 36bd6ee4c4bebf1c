/* png.c - libpng encoder to a growable memory buffer, whole or by row bands.
 *
 * Speed matters more than size here: the PNG is encoded on the request path
 * of every render (the daemon feeds it the rows of finished tiles while the
 * render goes on: the row stream), so the default level 1 uses a fixed
 * filter and Z_RLE (measurements at configure()).  Errors from libpng arrive
 * by longjmp; everything that must be freed on that path lives in the
 * stream, never in locals modified after setjmp.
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

/* ---- the row stream ---------------------------------------------------------
 * libpng's sequential writer (png_write_info, png_write_row per row,
 * png_write_end): the very calls png_write_png makes, so the bytes do not
 * depend on when the rows arrive.  Every entry point sets its own setjmp;
 * a libpng error marks the stream failed and later calls do nothing. */
struct cvr_png_stream {
    png_structp png;
    png_infop   info;
    enc_t       e;
    int         width, height, next_row;
    int         failed;     /* a libpng error (or out of memory) happened */
    double      work_ms;    /* time spent inside the encoder */
};

static void stream_free(cvr_png_stream_t *s)
{
    if (!s) return;
    if (s->png) png_destroy_write_struct(&s->png, s->info ? &s->info : NULL);
    free(s->e.buf);
    free(s);
}

/* libpng's structures and the header; 0 or -1. */
static int stream_open(cvr_png_stream_t *s, int level)
{
    s->png = png_create_write_struct(PNG_LIBPNG_VER_STRING, NULL, error_fn, warn_fn);
    s->info = s->png ? png_create_info_struct(s->png) : NULL;
    if (!s->png || !s->info) return -1;
    if (setjmp(png_jmpbuf(s->png))) return -1;
    png_set_write_fn(s->png, &s->e, write_fn, flush_fn);
    configure(s->png, level);
    png_set_IHDR(s->png, s->info, (png_uint_32)s->width, (png_uint_32)s->height, 8, PNG_COLOR_TYPE_RGB_ALPHA,
                 PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
    png_write_info(s->png, s->info);
    return 0;
}

int cvr_png_stream_begin(int width, int height, int level, cvr_png_stream_t **out, cvr_err_t *err)
{
    *out = NULL;
    if (width < 1 || height < 1) return cvr_err_set(err, CVR_EINVAL, "", "no image to encode");
    if (level < 0 || level > CVR_PNG_LEVEL_MAX) level = CVR_PNG_DEFAULT_LEVEL;
    const double t0 = cvr_now_ms();
    cvr_png_stream_t *s = calloc(1, sizeof *s);
    if (!s) return cvr_err_set(err, CVR_ENOMEM, "", "out of memory encoding the PNG");
    s->width = width, s->height = height;
    /* A first guess that avoids most reallocations: a quarter of raw. */
    s->e.cap = (size_t)width * height + 1024;
    s->e.buf = malloc(s->e.cap);
    if (!s->e.buf) s->e.cap = 0;
    if (stream_open(s, level) == 0) {
        s->work_ms = cvr_now_ms() - t0;
        *out = s;
        return 0;
    }
    const int oom = s->e.oom || !s->png || !s->info;
    stream_free(s);
    return cvr_err_set(err, oom ? CVR_ENOMEM : CVR_EINTERNAL, "",
                       oom ? "out of memory encoding the PNG" : "PNG encoder failed");
}

int cvr_png_stream_rows(cvr_png_stream_t *s, const uint8_t *rgba8, int y0, int y1)
{
    if (s->failed) return -1;
    if (y0 != s->next_row || y1 < y0 || y1 > s->height) {   /* rows out of order: the caller's bug */
        s->failed = 1;
        return -1;
    }
    const double t0 = cvr_now_ms();
    if (setjmp(png_jmpbuf(s->png))) {
        s->failed = 1;
        return -1;
    }
    const size_t stride = (size_t)s->width * 4;
    for (int y = y0; y < y1; y++) png_write_row(s->png, (png_const_bytep)(rgba8 + (size_t)y * stride));
    s->next_row = y1;
    s->work_ms += cvr_now_ms() - t0;
    return 0;
}

int cvr_png_stream_end(cvr_png_stream_t *s, const cvr_image_t *im, cvr_png_t *out, cvr_err_t *err)
{
    memset(out, 0, sizeof *out);
    if (!s) return cvr_err_set(err, CVR_EINTERNAL, "", "PNG encoder failed");
    if (im && im->rgba8 && im->width == s->width && im->height == s->height && s->next_row < s->height)
        cvr_png_stream_rows(s, im->rgba8, s->next_row, s->height);   /* the rows not handed on */
    const double t0 = cvr_now_ms();
    if (!s->failed && s->next_row == s->height) {
        if (setjmp(png_jmpbuf(s->png))) {
            s->failed = 1;
        } else {
            png_write_end(s->png, s->info);
        }
    } else {
        s->failed = 1;
    }
    if (s->failed) {
        const int oom = s->e.oom;
        stream_free(s);
        return cvr_err_set(err, oom ? CVR_ENOMEM : CVR_EINTERNAL, "",
                           oom ? "out of memory encoding the PNG" : "PNG encoder failed");
    }
    png_destroy_write_struct(&s->png, &s->info);
    out->data = s->e.buf;
    out->len = s->e.len;
    out->encode_ms = s->work_ms + (cvr_now_ms() - t0);
    s->e.buf = NULL;
    stream_free(s);
    return 0;
}

void cvr_png_stream_abort(cvr_png_stream_t *s) { stream_free(s); }

int cvr_png_encode(const cvr_image_t *im, int level, cvr_png_t *out, cvr_err_t *err)
{
    memset(out, 0, sizeof *out);
    if (!im || !im->rgba8 || im->width < 1 || im->height < 1)
        return cvr_err_set(err, CVR_EINVAL, "", "no image to encode");
    cvr_png_stream_t *s;
    int rc = cvr_png_stream_begin(im->width, im->height, level, &s, err);
    if (rc) return rc;
    return cvr_png_stream_end(s, im, out, err);   /* every row, from im */
}

void cvr_png_free(cvr_png_t *p)
{
    if (!p) return;
    free(p->data);
    p->data = NULL;
    p->len = 0;
}
