/* tfsample.h - the compiled transfer-function lookup shared by the
 * traversal (optical depth, for early termination) and the compositor
 * (internal header).  Nearest entry of CVR_TF_SAMPLES over [lo, hi]. */
#ifndef CVR_TFSAMPLE_H
#define CVR_TFSAMPLE_H

#include "tf.h"

static inline const float *cvr_tf_lookup(const cvr_tf_t *tf, float s)
{
    float u = (float)((s - tf->lo) * tf->inv_step);
    int i = !(u > 0) ? 0 : u >= CVR_TF_SAMPLES - 1 ? CVR_TF_SAMPLES - 1 : (int)(u + 0.5f);
    return tf->table[i];
}

#endif
