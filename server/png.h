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
    double   encode_ms;  /* wall clock of the encode */
} cvr_png_t;

/* Encode im->rgba8 at zlib level `level` (0..9; out of range -> default).
 * Returns 0 and *out, or CVR_ENOMEM / CVR_EINTERNAL with *out empty. */
int  cvr_png_encode(const cvr_image_t *im, int level, cvr_png_t *out, cvr_err_t *err);
void cvr_png_free(cvr_png_t *p);   /* frees data; NULL and empty are no-ops */

#endif
