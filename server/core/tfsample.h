/* tfsample.h - the compiled transfer-function lookup shared by the
 * traversal (optical depth, for early termination) and the compositor
 * (internal header).  Nearest entry of CVR_TF_SAMPLES over [lo, hi]. */
#ifndef CVR_TFSAMPLE_H
#define CVR_TFSAMPLE_H

#include <immintrin.h>

#include "tf.h"

static inline int cvr_tf_index(const cvr_tf_t *tf, float s)
{
    /* maxss/minss: branch-free clamp; maxss(NaN, 0) gives 0 */
    __m128 u = _mm_set_ss((s - tf->flo) * tf->finv + 0.5f);
    u = _mm_min_ss(_mm_max_ss(u, _mm_setzero_ps()), _mm_set_ss((float)(CVR_TF_SAMPLES - 1)));
    return _mm_cvttss_si32(u);
}

static inline const float *cvr_tf_lookup(const cvr_tf_t *tf, float s) { return tf->table[cvr_tf_index(tf, s)]; }

/* Extinction per world unit at s. */
static inline float cvr_tf_sigma(const cvr_tf_t *tf, float s) { return tf->sigma[cvr_tf_index(tf, s)]; }

#endif
