/* pngdec.c - PNG from memory to 8-bit RGBA for the tests (libpng's
 * simplified API); the product only encodes. */
#include "pngdec.h"

#include <png.h>
#include <string.h>

int tu_png_decode(const void *data, size_t len, cvr_image_t *im, cvr_err_t *err)
{
    png_image pi;
    memset(&pi, 0, sizeof pi);
    memset(im, 0, sizeof *im);
    pi.version = PNG_IMAGE_VERSION;
    if (!png_image_begin_read_from_memory(&pi, data, len))
        return cvr_err_set(err, CVR_EFORMAT, "", "not a PNG: %s", pi.message);
    pi.format = PNG_FORMAT_RGBA;
    if (pi.width < 1 || pi.height < 1 || pi.width > 65536 || pi.height > 65536 ||
        (uint64_t)pi.width * pi.height > (1u << 28)) {
        png_image_free(&pi);
        return cvr_err_set(err, CVR_EFORMAT, "", "PNG of %ux%u is too large", pi.width, pi.height);
    }
    int rc = cvr_image_init(im, (int)pi.width, (int)pi.height, 0, err);
    if (rc) {
        png_image_free(&pi);
        return rc;
    }
    if (!png_image_finish_read(&pi, NULL, im->rgba8, 0, NULL)) {
        cvr_image_free(im);
        return cvr_err_set(err, CVR_EFORMAT, "", "bad PNG: %s", pi.message);
    }
    return 0;
}
