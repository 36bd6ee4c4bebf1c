/* compose.c - front-to-back compositing of ray segments (PROTOCOL §4).
 *
 * The traversal leaves, per tile, a buffer of segments (scalar at both
 * ends, world length, pixel) in ray order; here each segment becomes
 * colour and opacity: C += (1-A) alpha c(s), A += (1-A) alpha, with
 * alpha = 1 - exp(-sigma(s) d) = 1 - (1-a)^(d/unit), sampled at the
 * segment midpoint or at sub-steps no longer than sample_distance.  Pixel
 * accumulators are premultiplied; the background goes under at the end and
 * the PNG gets straight alpha.
 */
#include "compose.h"

#include <math.h>

#include "tfsample.h"

/* Opacity of a segment of optical depth x >= 0: 1 - exp(-x).  Small x
 * (most segments: one cell) by the series of -expm1(-x), which keeps its
 * relative accuracy; larger x as 1 - 2^(-x log2 e) with the integer power
 * built in the exponent bits and a degree-6 fit of 2^f on [0,1) (relative
 * error 5e-9).  Why not expf: it runs once per segment and libm's call and
 * range handling cost as much as the rest of the compositing. */
static inline float seg_alpha(float x)
{
    if (x < 0.5f) {   /* x - x^2/2 + x^3/6 - ... to x^8: error < 2e-8 */
        float p = 1.0f / 40320;
        p = p * x - 1.0f / 5040;
        p = p * x + 1.0f / 720;
        p = p * x - 1.0f / 120;
        p = p * x + 1.0f / 24;
        p = p * x - 1.0f / 6;
        p = p * x + 0.5f;
        p = p * x - 1.0f;
        return -p * x;
    }
    float t = -x * 1.44269504088896341f;
    if (t < -126.0f) return 1.0f;
    float n = __builtin_floorf(t), f = t - n;
    float p = 0.000216834314f;
    p = p * f + 0.00124379463f;
    p = p * f + 0.00967998526f;
    p = p * f + 0.0554821503f;
    p = p * f + 0.240230308f;
    p = p * f + 0.693146914f;
    p = p * f + 1.0f;
    union { float f; int32_t i; } u = { .f = p };
    u.i += (int32_t)((uint32_t)(int32_t)n << 23);   /* n < 0: shift as unsigned (no UB) */
    return 1.0f - u.f;
}

/* Composite the buffered segments into the pixel accumulators.  Segments
 * of one ray are consecutive, so each run of one pixel keeps its colour and
 * transmittance T = 1 - A in registers: the only serial dependency per
 * segment is T -= T alpha. */
void cvr_compose_flush(const cvr_rctx_t *rc, cvr_wscratch_t *ws)
{
    const cvr_tf_t *tf = rc->tf;
    const float tmin = 1.0f - rc->et, sd = rc->sdist;
    const cvr_seg_t *sg = ws->seg, *end = ws->seg + ws->nseg;
    while (sg < end) {
        const uint32_t pix = sg->pix;
        float *acc = &ws->acc[4 * pix];
        float r = acc[0], g = acc[1], b = acc[2], T = acc[3];
        for (; sg < end && sg->pix == pix; sg++) {
            if (T <= tmin) continue;   /* terminated: the rest of this ray is hidden */
            if (sd <= 0) {
                float t[4];
                _mm_storeu_ps(t, cvr_tf_sample(tf, 0.5f * (sg->s0 + sg->s1)));
                const float w = T * seg_alpha(t[3] * sg->len);
                r += w * t[0], g += w * t[1], b += w * t[2];
                T -= w;
                continue;
            }
            int n = (int)ceilf(sg->len / sd);
            if (n < 1) n = 1;
            const float dl = sg->len / n;
            for (int m = 0; m < n && T > tmin; m++) {
                float t[4];
                _mm_storeu_ps(t, cvr_tf_sample(tf, sg->s0 + (sg->s1 - sg->s0) * ((m + 0.5f) / n)));
                const float w = T * seg_alpha(t[3] * dl);
                r += w * t[0], g += w * t[1], b += w * t[2];
                T -= w;
            }
        }
        acc[0] = r, acc[1] = g, acc[2] = b, acc[3] = T;   /* T kept as is: flushes change nothing */
    }
    ws->nseg = 0;
}

static inline uint8_t to8(float v)
{
    v = v < 0 ? 0 : v > 1 ? 1 : v;
    return (uint8_t)(v * 255.0f + 0.5f);
}

void cvr_compose_tile(const cvr_rctx_t *rc, cvr_wscratch_t *ws, int x0, int y0, int w, int h)
{
    cvr_compose_flush(rc, ws);
    const float *bg = rc->bg;
    cvr_image_t *im = rc->img;
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++) {
            const float *acc = &ws->acc[4 * (y * w + x)];
            float T = acc[3], A = 1.0f - T;
            float pr = acc[0] + T * bg[0], pg = acc[1] + T * bg[1], pb = acc[2] + T * bg[2];
            float pa = A + T * bg[3];
            size_t o = 4 * ((size_t)(y0 + y) * im->width + (size_t)(x0 + x));
            if (im->rgbaf) {
                im->rgbaf[o] = pr, im->rgbaf[o + 1] = pg, im->rgbaf[o + 2] = pb, im->rgbaf[o + 3] = pa;
            }
            float inv = pa > 0 ? 1.0f / pa : 0.0f;
            im->rgba8[o] = to8(pr * inv);
            im->rgba8[o + 1] = to8(pg * inv);
            im->rgba8[o + 2] = to8(pb * inv);
            im->rgba8[o + 3] = to8(pa);
        }
}
