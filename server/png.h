/* png.h - PNG encoding of a cvr_image_t into memory (libpng).
 *
 * Output: 8-bit RGBA, straight alpha, row 0 at the top, no interlace - the
 * PROTOCOL §5 image format.  Compression level 0..9 (zlib); level 1 is the
 * daemon's default because the encode sits on every request's latency path
 * (see png.c for the filter/strategy choice and its measurement).
 * A 500x500 frame is 1 MB raw and typically 50..300 KB encoded.  Called by
 * api.c and cmd_render.c (the tests decode with tests/integration/pngdec.h).
 */
#ifndef CVR_PNG_H
#define CVR_PNG_H

#include <stddef.h>
#include <stdint.h>

#include "cvr_error.h"
#include "cvr_limits.h"   /* CVR_PNG_DEFAULT_LEVEL, CVR_PNG_LEVEL_MAX */
#include "image.h"

typedef struct cvr_png {
    uint8_t *data;       /* malloc'ed; caller frees with cvr_png_free (or free()) */
    size_t   len;
    double   encode_ms;  /* time spent encoding */
} cvr_png_t;

/* Encode im->rgba8 at zlib level `level` (0..9; out of range -> default).
 * Returns 0 and *out, or CVR_ENOMEM / CVR_EINTERNAL with *out empty. */
int  cvr_png_encode(const cvr_image_t *im, int level, cvr_png_t *out, cvr_err_t *err);
void cvr_png_free(cvr_png_t *p);   /* frees data; NULL and empty are no-ops */

/* The same encoding, fed row bands in order as they are ready (the daemon
 * encodes the rows of finished tiles while the render goes on): the bytes
 * are those of cvr_png_encode.  begin: 0 and *out, or CVR_EINVAL /
 * CVR_ENOMEM / CVR_EINTERNAL.  rows: rows [y0, y1) of rgba8 (width x 4
 * bytes a row, row 0 at the top), y0 the first row not yet given; 0, or -1
 * once the stream failed (the error is reported by end).  end: the rows not
 * given yet from im (NULL: none), then 0 and *out (encode_ms = time spent
 * inside the encoder, not the wall clock from begin), or CVR_ENOMEM /
 * CVR_EINTERNAL (also when rows are still missing), *out empty; it frees
 * the stream either way.  abort frees a stream not ended (NULL: no-op). */
typedef struct cvr_png_stream cvr_png_stream_t;
int  cvr_png_stream_begin(int width, int height, int level, cvr_png_stream_t **out, cvr_err_t *err);
int  cvr_png_stream_rows(cvr_png_stream_t *s, const uint8_t *rgba8, int y0, int y1);
int  cvr_png_stream_end(cvr_png_stream_t *s, const cvr_image_t *im, cvr_png_t *out, cvr_err_t *err);
void cvr_png_stream_abort(cvr_png_stream_t *s);

#endif
