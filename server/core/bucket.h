/* bucket.h - exterior triangles -> tiles -> per-pixel entry buckets
 * (declared in rctx.h: cvr_bin_job, cvr_tile_buckets). */
#ifndef CVR_BUCKET_H
#define CVR_BUCKET_H
#include "rctx.h"
#endif
