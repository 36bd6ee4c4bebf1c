/* gradient.c - per-vertex gradients through the inverse Jacobian
 * (gradient.h).  Double inside; one vertex touches its 6 neighbours.
 *
 * The per-vertex form (grad_vertex) is the definition.  With AVX-512 the
 * vertices of a row (fixed j, k) that are not at its ends take eight at a
 * time, each lane the very operations of grad_vertex in the same order
 * (x / 2 as x * 0.5: the same correctly rounded value), so the bits are the
 * same (tests/unit/test_shading.c compares the two over whole grids). */
#include "gradient.h"

#include <immintrin.h>
#include <math.h>

/* Difference of f (stride 1 value per vertex, or xyz) along one axis at
 * index a of n: central inside, one-sided at the ends. */
static void diff_axis(const cvr_grid_t *g, const float *field, int64_t v, int a, int n, int64_t stride,
                      double d[4])
{
    int64_t lo = a > 0 ? v - stride : v, hi = a < n - 1 ? v + stride : v;
    const double h = (double)((hi - lo) / stride);
    for (int c = 0; c < 3; c++) d[c] = ((double)g->xyz[3 * hi + c] - g->xyz[3 * lo + c]) / h;
    d[3] = ((double)field[hi] - field[lo]) / h;
}

static void grad_vertex(const cvr_grid_t *g, const float *field, int64_t v, int i, int j, int k, float *o)
{
    const int ni = g->dims[0], nj = g->dims[1], nk = g->dims[2];
    const int64_t sj = ni, sk = (int64_t)ni * nj;
    double d[3][4];   /* row a: dx/dxi_a, dy/dxi_a, dz/dxi_a, ds/dxi_a */
    diff_axis(g, field, v, i, ni, 1, d[0]);
    diff_axis(g, field, v, j, nj, sj, d[1]);
    diff_axis(g, field, v, k, nk, sk, d[2]);
    /* J^T grad = ds/dxi, with J^T's rows the d[a][0..2]: Cramer */
    const double (*M)[4] = d;
    const double det = M[0][0] * (M[1][1] * M[2][2] - M[1][2] * M[2][1]) -
                       M[0][1] * (M[1][0] * M[2][2] - M[1][2] * M[2][0]) +
                       M[0][2] * (M[1][0] * M[2][1] - M[1][1] * M[2][0]);
    double scale = 0;
    for (int a = 0; a < 3; a++) scale = fmax(scale, fabs(M[a][0]) + fabs(M[a][1]) + fabs(M[a][2]));
    if (!(fabs(det) > 1e-12 * scale * scale * scale)) {
        o[0] = o[1] = o[2] = 0;
        return;
    }
    for (int c = 0; c < 3; c++) {
        double A[3][3];
        for (int r = 0; r < 3; r++)
            for (int q = 0; q < 3; q++) A[r][q] = q == c ? M[r][3] : M[r][q];
        const double dc = A[0][0] * (A[1][1] * A[2][2] - A[1][2] * A[2][1]) -
                          A[0][1] * (A[1][0] * A[2][2] - A[1][2] * A[2][0]) +
                          A[0][2] * (A[1][0] * A[2][1] - A[1][1] * A[2][0]);
        o[c] = (float)(dc / det);
    }
}

#if defined(__AVX512F__) && defined(__AVX512DQ__)
/* The three coordinates of vertices v .. v+7 (lanes in m), as doubles. */
static inline __attribute__((always_inline)) void load_xyz8(const float *xyz, int64_t v, __mmask8 m, __m512d p[3])
{
    static const int32_t IX[3][16] __attribute__((aligned(64))) = {
        { 0, 3, 6, 9, 12, 15, 18, 21 }, { 1, 4, 7, 10, 13, 16, 19, 22 }, { 2, 5, 8, 11, 14, 17, 20, 23 }
    };
    /* lanes l < 8 in m: floats 3l..3l+2 */
    uint32_t fm = 0;
    for (int l = 0; l < 8; l++)
        if (m >> l & 1) fm |= 7u << (3 * l);
    const __m512 a = _mm512_maskz_loadu_ps((__mmask16)(fm & 0xffff), xyz + 3 * v);
    const __m512 b = _mm512_maskz_loadu_ps((__mmask16)(fm >> 16), xyz + 3 * v + 16);
    for (int c = 0; c < 3; c++)
        p[c] = _mm512_cvtps_pd(_mm512_castps512_ps256(_mm512_permutex2var_ps(a, _mm512_load_si512(IX[c]), b)));
}

/* A 3 x 3 determinant of grad_vertex's form, lane by lane. */
static inline __attribute__((always_inline)) __m512d det3(__m512d a00, __m512d a01, __m512d a02, __m512d a10,
                                                          __m512d a11, __m512d a12, __m512d a20, __m512d a21,
                                                          __m512d a22)
{
    const __m512d t0 = _mm512_mul_pd(a00, _mm512_sub_pd(_mm512_mul_pd(a11, a22), _mm512_mul_pd(a12, a21)));
    const __m512d t1 = _mm512_mul_pd(a01, _mm512_sub_pd(_mm512_mul_pd(a10, a22), _mm512_mul_pd(a12, a20)));
    const __m512d t2 = _mm512_mul_pd(a02, _mm512_sub_pd(_mm512_mul_pd(a10, a21), _mm512_mul_pd(a11, a20)));
    return _mm512_add_pd(_mm512_sub_pd(t0, t1), t2);
}

/* Vertices v .. v+7 (lanes in m) of one row, none at the row's ends:
 * along i central; along j and k lo/hi offsets and divisor h as the row's. */
static void grad_row8(const cvr_grid_t *g, const float *field, int64_t v, __mmask8 m, const int64_t off[3][2],
                      const double inv_h[3], float *out)
{
    __m512d M[3][4];
    const __m512d abs_mask = _mm512_castsi512_pd(_mm512_set1_epi64(0x7fffffffffffffffll));
    for (int a = 0; a < 3; a++) {
        __m512d lo[3], hi[3];
        load_xyz8(g->xyz, v + off[a][0], m, lo);
        load_xyz8(g->xyz, v + off[a][1], m, hi);
        const __m512d fl = _mm512_cvtps_pd(_mm256_maskz_loadu_ps(m, field + v + off[a][0]));
        const __m512d fh = _mm512_cvtps_pd(_mm256_maskz_loadu_ps(m, field + v + off[a][1]));
        const __m512d ih = _mm512_set1_pd(inv_h[a]);
        for (int c = 0; c < 3; c++) {
            M[a][c] = _mm512_sub_pd(hi[c], lo[c]);
            if (inv_h[a] != 1.0) M[a][c] = _mm512_mul_pd(M[a][c], ih);
        }
        M[a][3] = _mm512_sub_pd(fh, fl);
        if (inv_h[a] != 1.0) M[a][3] = _mm512_mul_pd(M[a][3], ih);
    }
    const __m512d det = det3(M[0][0], M[0][1], M[0][2], M[1][0], M[1][1], M[1][2], M[2][0], M[2][1], M[2][2]);
    __m512d scale = _mm512_setzero_pd();
    for (int a = 0; a < 3; a++) {
        const __m512d s = _mm512_add_pd(_mm512_add_pd(_mm512_and_pd(M[a][0], abs_mask), _mm512_and_pd(M[a][1], abs_mask)),
                                        _mm512_and_pd(M[a][2], abs_mask));
        scale = _mm512_max_pd(scale, s);   /* finite inputs: fmax */
    }
    const __m512d bound = _mm512_mul_pd(_mm512_mul_pd(_mm512_mul_pd(_mm512_set1_pd(1e-12), scale), scale), scale);
    const __mmask8 ok = _mm512_cmp_pd_mask(_mm512_and_pd(det, abs_mask), bound, _CMP_GT_OQ);
    __m256 o[3];
    o[0] = _mm512_cvtpd_ps(_mm512_div_pd(
        det3(M[0][3], M[0][1], M[0][2], M[1][3], M[1][1], M[1][2], M[2][3], M[2][1], M[2][2]), det));
    o[1] = _mm512_cvtpd_ps(_mm512_div_pd(
        det3(M[0][0], M[0][3], M[0][2], M[1][0], M[1][3], M[1][2], M[2][0], M[2][3], M[2][2]), det));
    o[2] = _mm512_cvtpd_ps(_mm512_div_pd(
        det3(M[0][0], M[0][1], M[0][3], M[1][0], M[1][1], M[1][3], M[2][0], M[2][1], M[2][3]), det));
    float t[3][8];
    for (int c = 0; c < 3; c++) _mm256_storeu_ps(t[c], _mm256_maskz_mov_ps(ok, o[c]));
    float *p = out + 3 * v;
    for (int l = 0; l < 8; l++)
        if (m >> l & 1) p[3 * l] = t[0][l], p[3 * l + 1] = t[1][l], p[3 * l + 2] = t[2][l];
}
#endif

void cvr_gradient_range_ref(const cvr_grid_t *g, const float *field, int64_t first, int64_t count, float *out)
{
    const int ni = g->dims[0], nj = g->dims[1];
    const int64_t sk = (int64_t)ni * nj;
    for (int64_t v = first; v < first + count; v++)
        grad_vertex(g, field, v, (int)(v % ni), (int)((v / ni) % nj), (int)(v / sk), out + 3 * v);
}

void cvr_gradient_range(const cvr_grid_t *g, const float *field, int64_t first, int64_t count, float *out)
{
#if defined(__AVX512F__) && defined(__AVX512DQ__)
    const int ni = g->dims[0], nj = g->dims[1], nk = g->dims[2];
    const int64_t sj = ni, sk = (int64_t)ni * nj, end = first + count;
    if (ni < 3 || nj < 2 || nk < 2) {
        cvr_gradient_range_ref(g, field, first, count, out);
        return;
    }
    for (int64_t v = first; v < end;) {
        const int i = (int)(v % ni), j = (int)((v / ni) % nj), k = (int)(v / sk);
        const int64_t row_end = v - i + ni < end ? v - i + ni : end;   /* this row's part of the range */
        /* the row's offsets and divisors along i (interior: central), j, k */
        const int64_t off[3][2] = { { -1, 1 }, { j > 0 ? -sj : 0, j < nj - 1 ? sj : 0 },
                                    { k > 0 ? -sk : 0, k < nk - 1 ? sk : 0 } };
        double inv_h[3];
        for (int a = 0; a < 3; a++) inv_h[a] = (off[a][1] - off[a][0]) == 2 * (a == 0 ? 1 : a == 1 ? sj : sk) ? 0.5 : 1.0;
        if (i == 0) {
            grad_vertex(g, field, v, i, j, k, out + 3 * v);
            v++;
            continue;
        }
        /* interior vertices of the row: i in [i, ni - 2] */
        const int64_t stop = row_end < v - i + ni - 1 ? row_end : v - i + ni - 1;
        for (; v < stop; v += 8) {
            const int64_t n = stop - v < 8 ? stop - v : 8;
            grad_row8(g, field, v, (__mmask8)((1u << n) - 1), off, inv_h, out);
        }
        v = stop;
        if (v < row_end) {   /* i = ni - 1 */
            grad_vertex(g, field, v, ni - 1, j, k, out + 3 * v);
            v++;
        }
    }
#else
    cvr_gradient_range_ref(g, field, first, count, out);
#endif
}
