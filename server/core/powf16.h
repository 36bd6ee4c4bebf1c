/* powf16.h - powf for 16 lanes (AVX-512), bit for bit the libm powf the
 * scalar shading calls (internal header: traverse.c's 16-lane walk; the
 * unit test compares it with powf).
 *
 * The algorithm is glibc's (sysdeps/ieee754/flt-32/e_powf.c, from ARM's
 * optimized-routines, glibc 2.28 on) as its x86-64 FMA build runs it: log2
 * of x from a 16-entry table and a degree-5 polynomial in double, times y,
 * 2^ that from a 32-entry table and a cubic, rounded to float; every a*b+c
 * of the C source is one fused operation there, and here.  Tables and
 * constants are glibc's (__powf_log2_data, __exp2f_data).  Lanes this does
 * not take (x not in [0, +inf), y zero or not finite, |y log2 x| >= 126
 * other than its underflow to 0 or 2^-149) come back in *rest, for the
 * caller to give to powf.  A libm with another powf differs somewhere:
 * traverse.c compares the two once per process before trusting this, and
 * test_shading every float in [0, 1] to the default power.
 */
#ifndef CVR_POWF16_H
#define CVR_POWF16_H

#include <immintrin.h>
#include <math.h>
#include <stdint.h>

#if defined(__AVX512F__) && defined(__AVX512DQ__)

static const uint64_t CVR_POWF_LOG2_TAB[2][16] __attribute__((aligned(64))) = {
    {   /* invc */
        0x3ff661ec79f8f3be, 0x3ff571ed4aaf883d, 0x3ff49539f0f010b0, 0x3ff3c995b0b80385,
        0x3ff30d190c8864a5, 0x3ff25e227b0b8ea0, 0x3ff1bb4a4a1a343f, 0x3ff12358f08ae5ba,
        0x3ff0953f419900a7, 0x3ff0000000000000, 0x3fee608cfd9a47ac, 0x3feca4b31f026aa0,
        0x3feb2036576afce6, 0x3fe9c2d163a1aa2d, 0x3fe886e6037841ed, 0x3fe767dcf5534862,
    },
    {   /* logc */
        0xbfdefec65b963019, 0xbfdb0b6832d4fca4, 0xbfd7418b0a1fb77b, 0xbfd39de91a6dcf7b,
        0xbfd01d9bf3f2b631, 0xbfc97c1d1b3b7af0, 0xbfc2f9e393af3c9f, 0xbfb960cbbf788d5c,
        0xbfaa6f9db6475fce, 0x0000000000000000, 0x3fb338ca9f24f53d, 0x3fc476a9543891ba,
        0x3fce840b4ac4e4d2, 0x3fd40645f0c6651c, 0x3fd88e9c2c1b9ff8, 0x3fdce0a44eb17bcc,
    },
};
static const uint64_t CVR_POWF_LOG2_POLY[5] = {
    0x3fd27616c9496e0b, 0xbfd71969a075c67a, 0x3fdec70a6ca7badd, 0xbfe7154748bef6c8, 0x3ff71547652ab82b,
};
static const uint64_t CVR_POWF_EXP2_TAB[32] __attribute__((aligned(64))) = {
    0x3ff0000000000000, 0x3fefd9b0d3158574, 0x3fefb5586cf9890f, 0x3fef9301d0125b51,
    0x3fef72b83c7d517b, 0x3fef54873168b9aa, 0x3fef387a6e756238, 0x3fef1e9df51fdee1,
    0x3fef06fe0a31b715, 0x3feef1a7373aa9cb, 0x3feedea64c123422, 0x3feece086061892d,
    0x3feebfdad5362a27, 0x3feeb42b569d4f82, 0x3feeab07dd485429, 0x3feea47eb03a5585,
    0x3feea09e667f3bcd, 0x3fee9f75e8ec5f74, 0x3feea11473eb0187, 0x3feea589994cce13,
    0x3feeace5422aa0db, 0x3feeb737b0cdc5e5, 0x3feec49182a3f090, 0x3feed503b23e255d,
    0x3feee89f995ad3ad, 0x3feeff76f2fb5e47, 0x3fef199bdd85529c, 0x3fef3720dcef9069,
    0x3fef5818dcfba487, 0x3fef7c97337b9b5f, 0x3fefa4afa2a490da, 0x3fefd0765b6e4540,
};
/* shift_scaled 0x1.8p52/32, then poly C0..C2 */
static const uint64_t CVR_POWF_EXP2_C[4] = { 0x42e8000000000000, 0x3fac6af84b912394, 0x3fcebfce50fac4f3,
                                             0x3fe62e42ff0c52d6 };

static inline __m512d cvr_powf_c(uint64_t u) { return _mm512_castsi512_pd(_mm512_set1_epi64((long long)u)); }

/* 8 lanes of log2_inline and exp2_inline: from x's table index i, its
 * reduced mantissa z (asfloat(iz)) and exponent k (int32 each), y in
 * double.  Returns x^y in double, before its rounding to float, and y
 * log2 x in *ylx (the special cases are decided on it). */
static inline __attribute__((always_inline)) __m512d cvr_powf8(__m256i i, __m256 zf, __m256i k, __m512d yd,
                                                              __m512d *ylx)
{
    const __m512i i64 = _mm512_cvtepu32_epi64(i);
    const double *lt = (const double *)CVR_POWF_LOG2_TAB;
    const __m512d invc = _mm512_permutex2var_pd(_mm512_load_pd(lt), i64, _mm512_load_pd(lt + 8));
    const __m512d logc = _mm512_permutex2var_pd(_mm512_load_pd(lt + 16), i64, _mm512_load_pd(lt + 24));
    const __m512d z = _mm512_cvtps_pd(zf);
    /* log2(x) = log1p(z/c - 1)/ln2 + log2(c) + k */
    const __m512d r = _mm512_fmadd_pd(z, invc, cvr_powf_c(0xbff0000000000000));   /* z invc - 1 */
    const __m512d y0 = _mm512_add_pd(logc, _mm512_cvtepi32_pd(k));
    const __m512d r2 = _mm512_mul_pd(r, r);
    __m512d y = _mm512_fmadd_pd(r, cvr_powf_c(CVR_POWF_LOG2_POLY[0]), cvr_powf_c(CVR_POWF_LOG2_POLY[1]));
    const __m512d p = _mm512_fmadd_pd(r, cvr_powf_c(CVR_POWF_LOG2_POLY[2]), cvr_powf_c(CVR_POWF_LOG2_POLY[3]));
    const __m512d r4 = _mm512_mul_pd(r2, r2);
    __m512d q = _mm512_fmadd_pd(r, cvr_powf_c(CVR_POWF_LOG2_POLY[4]), y0);
    q = _mm512_fmadd_pd(p, r2, q);
    y = _mm512_fmadd_pd(y, r4, q);
    const __m512d ylogx = _mm512_mul_pd(yd, y);
    *ylx = ylogx;
    /* 2^ylogx = 2^(j/32) 2^rr, |rr| <= 1/64 */
    const __m512d shift = cvr_powf_c(CVR_POWF_EXP2_C[0]);
    const __m512d kd0 = _mm512_add_pd(ylogx, shift);
    const __m512i ki = _mm512_castpd_si512(kd0);
    const __m512d rr = _mm512_sub_pd(ylogx, _mm512_sub_pd(kd0, shift));
    const __m512i j = _mm512_and_si512(ki, _mm512_set1_epi64(31));
    const __m512i tl = _mm512_permutex2var_epi64(_mm512_load_si512(CVR_POWF_EXP2_TAB), j,
                                                 _mm512_load_si512(CVR_POWF_EXP2_TAB + 8));
    const __m512i th = _mm512_permutex2var_epi64(_mm512_load_si512(CVR_POWF_EXP2_TAB + 16), j,
                                                 _mm512_load_si512(CVR_POWF_EXP2_TAB + 24));
    __m512i t = _mm512_mask_blend_epi64(_mm512_test_epi64_mask(j, _mm512_set1_epi64(16)), tl, th);
    t = _mm512_add_epi64(t, _mm512_slli_epi64(ki, 47));   /* sign_bias 0: x > 0 */
    const __m512d zz = _mm512_fmadd_pd(rr, cvr_powf_c(CVR_POWF_EXP2_C[1]), cvr_powf_c(CVR_POWF_EXP2_C[2]));
    const __m512d rr2 = _mm512_mul_pd(rr, rr);
    __m512d e = _mm512_fmadd_pd(rr, cvr_powf_c(CVR_POWF_EXP2_C[3]), _mm512_set1_pd(1.0));
    e = _mm512_fmadd_pd(zz, rr2, e);
    return _mm512_mul_pd(e, _mm512_castsi512_pd(t));
}

/* powf(x[l], y) for the lanes in m.  *rest: the lanes of m to give to powf
 * (see the banner); their results here are meaningless. */
static inline __attribute__((always_inline)) __m512 cvr_powf16(__m512 x, float y, __mmask16 m, __mmask16 *rest)
{
    uint32_t yb;
    __builtin_memcpy(&yb, &y, sizeof yb);
    if (2 * yb - 1 >= 2u * 0x7f800000 - 1) {   /* y zero, inf or nan */
        *rest = m;
        return _mm512_setzero_ps();
    }
    const __m512i one = _mm512_set1_epi32(1);
    __m512i ix = _mm512_castps_si512(x);
    const __mmask16 zero = _mm512_cmpeq_epi32_mask(ix, _mm512_setzero_si512());
    /* positive subnormal x: scaled by 2^23 and the exponent taken back, as powf does */
    const __mmask16 sub = _mm512_cmplt_epu32_mask(_mm512_sub_epi32(ix, one), _mm512_set1_epi32(0x007fffff));
    if (__builtin_expect(sub != 0, 0)) {
        const __m512i nx = _mm512_sub_epi32(_mm512_and_si512(_mm512_castps_si512(_mm512_mul_ps(x, _mm512_set1_ps(0x1p23f))),
                                                             _mm512_set1_epi32(0x7fffffff)),
                                            _mm512_set1_epi32(23 << 23));
        ix = _mm512_mask_mov_epi32(ix, sub, nx);
    }
    const __mmask16 ok = m & (sub | _mm512_cmplt_epu32_mask(_mm512_sub_epi32(ix, _mm512_set1_epi32(0x00800000)),
                                                          _mm512_set1_epi32(0x7f800000 - 0x00800000)));
    /* x = 2^k z, z in [OFF, 2 OFF), table interval i */
    const __m512i tmp = _mm512_sub_epi32(ix, _mm512_set1_epi32(0x3f330000));
    const __m512i i = _mm512_and_si512(_mm512_srli_epi32(tmp, 19), _mm512_set1_epi32(15));
    const __m512i top = _mm512_and_si512(tmp, _mm512_set1_epi32((int32_t)0xff800000));
    const __m512 zf = _mm512_castsi512_ps(_mm512_sub_epi32(ix, top));
    const __m512i k = _mm512_srai_epi32(top, 23);
    const __m512d yd = _mm512_set1_pd((double)y);
    __m512d ylx[2], v[2];
    for (int h = 0; h < 2; h++)
        v[h] = cvr_powf8(h ? _mm512_extracti64x4_epi64(i, 1) : _mm512_castsi512_si256(i),
                         h ? _mm512_extractf32x8_ps(zf, 1) : _mm512_castps512_ps256(zf),
                         h ? _mm512_extracti64x4_epi64(k, 1) : _mm512_castsi512_si256(k), yd, &ylx[h]);
    __m512 res = _mm512_insertf32x8(_mm512_castps256_ps512(_mm512_cvtpd_ps(v[0])), _mm512_cvtpd_ps(v[1]), 1);
    /* |y log2 x| >= 126 by powf's test (the 16 bits after the sign): at or
     * below -150 it returns 0, below -149 2^-149 (its underflow results),
     * above 0 it checks for overflow (left to it); the rest is as above */
    __mmask16 big = 0, u150 = 0, u149 = 0;
    for (int h = 0; h < 2; h++) {
        const __m512i top16 = _mm512_and_si512(_mm512_srli_epi64(_mm512_castpd_si512(ylx[h]), 47),
                                               _mm512_set1_epi64(0xffff));
        const __mmask8 b = _mm512_cmpge_epu64_mask(top16, _mm512_set1_epi64(0x80bf));
        const __mmask8 neg = _mm512_cmp_pd_mask(ylx[h], _mm512_setzero_pd(), _CMP_LT_OQ);
        const __mmask8 le150 = _mm512_cmp_pd_mask(ylx[h], _mm512_set1_pd(-150.0), _CMP_LE_OQ);
        const __mmask8 lt149 = _mm512_cmp_pd_mask(ylx[h], _mm512_set1_pd(-149.0), _CMP_LT_OQ);
        big |= (__mmask16)((unsigned)(b & (__mmask8)~neg) << (8 * h));
        u150 |= (__mmask16)((unsigned)(b & le150) << (8 * h));
        u149 |= (__mmask16)((unsigned)(b & lt149 & (__mmask8)~le150) << (8 * h));
    }
    res = _mm512_mask_mov_ps(res, u150, _mm512_setzero_ps());
    res = _mm512_mask_mov_ps(res, u149, _mm512_set1_ps(0x1p-149f));
    /* +0 to a positive power: +0 (a negative one is left to powf) */
    const __mmask16 z0 = m & zero & (__mmask16)(y > 0 ? 0xffff : 0);
    res = _mm512_mask_mov_ps(res, z0, _mm512_setzero_ps());
    *rest = m & (__mmask16)~((ok & (__mmask16)~big) | z0);
    return res;
}

#endif
#endif
