/* image.c - RGBA image buffers. */
#include "image.h"

#include <stdlib.h>

int cvr_image_init(cvr_image_t *im, int width, int height, int with_float, cvr_err_t *err)
{
    size_t n = (size_t)width * (size_t)height * 4;
    im->width = width;
    im->height = height;
    im->rgba8 = calloc(n, 1);
    im->rgbaf = with_float ? calloc(n, sizeof(float)) : NULL;
    if (!im->rgba8 || (with_float && !im->rgbaf)) {
        cvr_image_free(im);
        return cvr_err_set(err, CVR_ENOMEM, "", "cannot allocate a %dx%d image", width, height);
    }
    return 0;
}

void cvr_image_free(cvr_image_t *im)
{
    if (!im) return;
    free(im->rgba8);
    free(im->rgbaf);
    im->rgba8 = NULL;
    im->rgbaf = NULL;
}
