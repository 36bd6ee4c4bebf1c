/* tfsample.h - the compiled transfer-function lookup shared by the
 * traversal (optical depth, for early termination), the compositor and
 * cvr_tf_eval (internal header of the core).  The table has CVR_TF_SAMPLES
 * entries over [lo, hi]; a lookup interpolates linearly between the two
 * entries around s (scalars outside clamp to the end entries), except next
 * to an opaque entry, where it takes the nearest (cvr_tf_sigma_at). */
#ifndef CVR_TFSAMPLE_H
#define CVR_TFSAMPLE_H

#include <immintrin.h>

#include "likely.h"
#include "tf.h"

/* Table position of s: index i and fraction f, clamped to the table. */
static inline int cvr_tf_pos(const cvr_tf_t *tf, float s, float *f)
{
    /* maxss/minss: a branch-free clamp; maxss(NaN, 0) gives 0 */
    __m128 u = _mm_set_ss((s - tf->flo) * tf->finv);
    u = _mm_min_ss(_mm_max_ss(u, _mm_setzero_ps()), _mm_set_ss((float)(CVR_TF_SAMPLES - 1)));
    const float uf = _mm_cvtss_f32(u);
    const int i = (int)uf;
    *f = uf - (float)i;
    return i;
}

/* Extinction at table position (i, f).  Linear between entries, except
 * next to an opaque entry (opacity 1: sigma 1e30), where the nearest entry
 * is taken: interpolating towards "infinite" would make a whole interval
 * all but opaque (speckles where the transfer function reaches 1). */
#define CVR_SIGMA_OPAQUE 1e29f
static inline float cvr_tf_sigma_at(const cvr_tf_t *tf, int i, float f)
{
    const float a = tf->sigma[i], b = tf->sigma[i + 1];
    if (CVR_UNLIKELY(a > CVR_SIGMA_OPAQUE || b > CVR_SIGMA_OPAQUE)) return f < 0.5f ? a : b;
    return a + f * (b - a);
}

/* Colour (straight r, g, b) and extinction sigma at s, interpolated (sigma
 * as cvr_tf_sigma_at). */
static inline __m128 cvr_tf_sample(const cvr_tf_t *tf, float s)
{
    float f;
    const int i = cvr_tf_pos(tf, s, &f);
    const __m128 a = _mm_load_ps(tf->table[i]), b = _mm_load_ps(tf->table[i + 1]);
    const __m128 v = _mm_add_ps(a, _mm_mul_ps(_mm_set1_ps(f), _mm_sub_ps(b, a)));
    return _mm_insert_ps(v, _mm_set_ss(cvr_tf_sigma_at(tf, i, f)), 0x30);
}

/* Extinction per world unit at s. */
static inline float cvr_tf_sigma(const cvr_tf_t *tf, float s)
{
    float f;
    const int i = cvr_tf_pos(tf, s, &f);
    return cvr_tf_sigma_at(tf, i, f);
}

#endif
