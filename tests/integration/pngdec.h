/* pngdec.h - decoding the daemon's PNGs back to pixels, for the tests and
 * the cvrt test tool (pixel diffs, hashes, round trips); not in the
 * product libraries.
 */
#ifndef CVR_TEST_PNGDEC_H
#define CVR_TEST_PNGDEC_H

#include <stddef.h>

#include "image.h"

/* Decode a PNG from memory into 8-bit RGBA.  Returns 0 and *im (free with
 * cvr_image_free), or CVR_EFORMAT (not a PNG, or larger than 65536 per
 * side / 2^28 pixels). */
int tu_png_decode(const void *data, size_t len, cvr_image_t *im, cvr_err_t *err);

#endif
