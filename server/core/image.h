/* image.h - an RGBA image: 8-bit straight alpha (what the PNG holds) and,
 * on request, the float premultiplied values before quantisation (tests).
 * Row 0 is the top row.  A 500x500 image is 1 MB (8-bit) + 4 MB (float).
 * cvr_render fills one; png.c encodes it; its caller frees it.
 */
#ifndef CVR_IMAGE_H
#define CVR_IMAGE_H

#include <stdint.h>

#include "cvr_error.h"

typedef struct cvr_image {
    int      width, height;
    uint8_t *rgba8;   /* width*height*4, straight alpha */
    float   *rgbaf;   /* NULL, or width*height*4 premultiplied, [0,1] */
} cvr_image_t;

/* Allocate; with_float also allocates rgbaf.  Returns 0 or CVR_ENOMEM. */
int  cvr_image_init(cvr_image_t *im, int width, int height, int with_float, cvr_err_t *err);
void cvr_image_free(cvr_image_t *im);   /* frees buffers; im itself is the caller's */

#endif
