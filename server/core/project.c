/* project.c - view setup and vertex projection (one pass per frame). */
#include "project.h"

#include <math.h>
#include <stdint.h>

static void normalize(double v[3])
{
    double n = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    v[0] /= n, v[1] /= n, v[2] /= n;
}

int cvr_view_setup(cvr_view_t *v, const cvr_camera_t *cam, int width, int height,
                   const float bounds[6], cvr_err_t *err)
{
    int rc = cvr_camera_check(cam, err);
    if (rc) return rc;
    v->width = width, v->height = height, v->parallel = cam->parallel;
    for (int a = 0; a < 3; a++) {
        v->eye[a] = cam->position[a];
        v->D[a] = cam->focal_point[a] - cam->position[a];
    }
    normalize(v->D);
    const double *up = cam->view_up;
    v->R[0] = v->D[1] * up[2] - v->D[2] * up[1];
    v->R[1] = v->D[2] * up[0] - v->D[0] * up[2];
    v->R[2] = v->D[0] * up[1] - v->D[1] * up[0];
    normalize(v->R);
    v->U[0] = v->R[1] * v->D[2] - v->R[2] * v->D[1];
    v->U[1] = v->R[2] * v->D[0] - v->R[0] * v->D[2];
    v->U[2] = v->R[0] * v->D[1] - v->R[1] * v->D[0];
    v->cx = 0.5 * width - 0.5;
    v->cy = 0.5 * height - 0.5;
    /* Farthest bounding-box corner from the eye bounds every |r|, |s|, |z|. */
    double rmax = 0;
    for (int c = 0; c < 8; c++) {
        double d2 = 0;
        for (int a = 0; a < 3; a++) {
            double p = bounds[2 * a + ((c >> a) & 1)] - v->eye[a];
            d2 += p * p;
        }
        rmax = fmax(rmax, sqrt(d2));
    }
    if (!isfinite(rmax)) rmax = 1;
    /* Largest projected coordinate of the bounding box, if it is wholly in
     * front of the eye (a linear-fractional map peaks at a corner). */
    double zmin = INFINITY, cmax = 0;
    if (cam->parallel) v->f = height / (2.0 * cam->parallel_scale);
    else v->f = height / (2.0 * tan(cam->view_angle * 3.14159265358979323846 / 360.0));
    for (int c = 0; c < 8; c++) {
        float p[3] = { bounds[(c & 1)], bounds[2 + ((c >> 1) & 1)], bounds[4 + ((c >> 2) & 1)] };
        double cc[3];
        cvr_view_cam(v, p, cc);
        zmin = fmin(zmin, cc[2]);
        double k = cam->parallel ? v->f : v->f / cc[2];
        cmax = fmax(cmax, fmax(fabs(v->cx + k * cc[0]), fabs(v->cy - k * cc[1])));
    }
    const double half = (double)CVR_FIX_LIMIT / 2;
    int bits = CVR_SUBPIXEL_MAX_BITS;
    int in_front = cam->parallel || zmin > 1e-6 * rmax;
    if (in_front) {
        while (bits > 0 && cmax * (double)(1 << bits) > half) bits--;
    }
    if (cam->parallel) {
        if (bits < 2)
            return cvr_err_set(err, CVR_ECAMERA, "camera.parallel_scale",
                               "parallel_scale %g is too small for this grid: its image would span "
                               "%.0f pixels", cam->parallel_scale, cmax);
        v->z_near = 0;
    } else if (in_front && bits >= CVR_SUBPIXEL_MIN_BITS) {
        v->z_near = 0.5 * zmin;   /* below every vertex: nothing is clipped */
    } else {
        bits = CVR_SUBPIXEL_MIN_BITS;
        double lim_px = half / (1 << bits) - fmax(width, height) - 2;
        /* Why: a vertex at depth z >= z_near with |r| <= rmax projects
         * within lim_px, so fixed-point differences fit int32. */
        v->z_near = fmax(v->f * rmax / lim_px, 1e-9 * rmax);
    }
    v->sub_bits = bits;
    v->sub = (double)(1 << bits);
    v->ray_a2 = v->ray_b2 = NULL;
    return 0;
}

/* The per-vertex definition (and the tail of the vector loop). */
static int64_t project_scalar(const cvr_view_t *v, const float *xyz, const float *field, int64_t first, int64_t count,
                              cvr_pvert_t *out)
{
    int64_t behind = 0;
    const float *p = xyz + 3 * first;
    for (int64_t i = first; i < first + count; i++, p += 3) {
        double c[3];
        cvr_view_cam(v, p, c);
        cvr_pvert_t *o = &out[i];
        o->s = field ? field[i] : 0.0f;
        if (c[2] < v->z_near || (v->parallel && c[2] < 0)) {
            o->X = CVR_PV_INVALID;
            o->Y = 0;
            o->q = 0;
            behind++;
            continue;
        }
        cvr_view_screen(v, c, &o->X, &o->Y);
        o->q = v->parallel ? (float)c[2] : (float)(1.0 / c[2]);
    }
    return behind;
}

#if defined(__AVX512F__) && defined(__AVX512DQ__) && defined(__AVX512VL__)
#include <immintrin.h>
/* Eight vertices at a time, the arithmetic of cvr_view_cam and
 * cvr_view_screen in the same order (double, no contraction), so every
 * projected vertex is bit for bit the scalar one; big arrays are written
 * with streaming stores (they are read much later, by other tiles). */
static int64_t project8(const cvr_view_t *v, const float *xyz, const float *field, int64_t first, int64_t count,
                        cvr_pvert_t *out, int stream)
{
    static const int32_t IX[16] = { 0, 3, 6, 9, 12, 15, 18, 21 }, IY[16] = { 1, 4, 7, 10, 13, 16, 19, 22 },
                         IZ[16] = { 2, 5, 8, 11, 14, 17, 20, 23 };
    static const int32_t LO[16] = { 0, 8, 16, 24, 1, 9, 17, 25, 2, 10, 18, 26, 3, 11, 19, 27 },
                         HI[16] = { 4, 12, 20, 28, 5, 13, 21, 29, 6, 14, 22, 30, 7, 15, 23, 31 };
    const __m512i ix = _mm512_loadu_si512(IX), iy = _mm512_loadu_si512(IY), iz = _mm512_loadu_si512(IZ);
    const __m512i lo = _mm512_loadu_si512(LO), hi = _mm512_loadu_si512(HI);
    const __m512d ex = _mm512_set1_pd(v->eye[0]), ey = _mm512_set1_pd(v->eye[1]), ez = _mm512_set1_pd(v->eye[2]);
    const __m512d R0 = _mm512_set1_pd(v->R[0]), R1 = _mm512_set1_pd(v->R[1]), R2 = _mm512_set1_pd(v->R[2]);
    const __m512d U0 = _mm512_set1_pd(v->U[0]), U1 = _mm512_set1_pd(v->U[1]), U2 = _mm512_set1_pd(v->U[2]);
    const __m512d D0 = _mm512_set1_pd(v->D[0]), D1 = _mm512_set1_pd(v->D[1]), D2 = _mm512_set1_pd(v->D[2]);
    const __m512d f = _mm512_set1_pd(v->f), cx = _mm512_set1_pd(v->cx), cy = _mm512_set1_pd(v->cy);
    const __m512d sub = _mm512_set1_pd(v->sub), zn = _mm512_set1_pd(v->z_near), one = _mm512_set1_pd(1.0);
    const __m512d lim = _mm512_set1_pd((double)CVR_FIX_LIMIT - 1), nlim = _mm512_set1_pd(-((double)CVR_FIX_LIMIT - 1));
    int64_t behind = 0, i = first;
    for (; i + 8 <= first + count; i += 8) {
        const float *p = xyz + 3 * i;
        const __m512 A = _mm512_loadu_ps(p), B = _mm512_maskz_loadu_ps(0xff, p + 16);
        const __m512d d0 = _mm512_sub_pd(_mm512_cvtps_pd(_mm512_castps512_ps256(_mm512_permutex2var_ps(A, ix, B))), ex);
        const __m512d d1 = _mm512_sub_pd(_mm512_cvtps_pd(_mm512_castps512_ps256(_mm512_permutex2var_ps(A, iy, B))), ey);
        const __m512d d2 = _mm512_sub_pd(_mm512_cvtps_pd(_mm512_castps512_ps256(_mm512_permutex2var_ps(A, iz, B))), ez);
        const __m512d c0 = _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(d0, R0), _mm512_mul_pd(d1, R1)), _mm512_mul_pd(d2, R2));
        const __m512d c1 = _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(d0, U0), _mm512_mul_pd(d1, U1)), _mm512_mul_pd(d2, U2));
        const __m512d c2 = _mm512_add_pd(_mm512_add_pd(_mm512_mul_pd(d0, D0), _mm512_mul_pd(d1, D1)), _mm512_mul_pd(d2, D2));
        __mmask8 bad = _mm512_cmp_pd_mask(c2, zn, _CMP_LT_OQ);
        __m512d k, q;
        if (v->parallel) {
            bad |= _mm512_cmp_pd_mask(c2, _mm512_setzero_pd(), _CMP_LT_OQ);
            k = f, q = c2;
        } else {
            k = _mm512_div_pd(f, c2), q = _mm512_div_pd(one, c2);
        }
        __m512d fx = _mm512_mul_pd(_mm512_add_pd(cx, _mm512_mul_pd(k, c0)), sub);
        __m512d fy = _mm512_mul_pd(_mm512_sub_pd(cy, _mm512_mul_pd(k, c1)), sub);
        fx = _mm512_max_pd(_mm512_min_pd(fx, lim), nlim), fy = _mm512_max_pd(_mm512_min_pd(fy, lim), nlim);
        const __m256i X = _mm256_mask_mov_epi32(_mm512_cvtpd_epi32(fx), bad, _mm256_set1_epi32(CVR_PV_INVALID));
        const __m256i Y = _mm256_maskz_mov_epi32((__mmask8)~bad, _mm512_cvtpd_epi32(fy));
        const __m256 Q = _mm256_maskz_mov_ps((__mmask8)~bad, _mm512_cvtpd_ps(q));
        const __m256 S = field ? _mm256_loadu_ps(field + i) : _mm256_setzero_ps();
        const __m512i XY = _mm512_inserti64x4(_mm512_castsi256_si512(X), Y, 1);
        const __m512i QS = _mm512_inserti64x4(_mm512_castsi256_si512(_mm256_castps_si256(Q)), _mm256_castps_si256(S), 1);
        const __m512i o0 = _mm512_permutex2var_epi32(XY, lo, QS), o1 = _mm512_permutex2var_epi32(XY, hi, QS);
        if (stream) _mm512_stream_si512((__m512i *)(out + i), o0), _mm512_stream_si512((__m512i *)(out + i + 4), o1);
        else _mm512_storeu_si512(out + i, o0), _mm512_storeu_si512(out + i + 4, o1);
        behind += __builtin_popcount(bad);
    }
    if (stream) _mm_sfence();
    return behind + project_scalar(v, xyz, field, i, first + count - i, out);
}
#endif

int64_t cvr_project_range(const cvr_view_t *v, const cvr_grid_t *g, const float *field, int64_t first,
                          int64_t count, cvr_pvert_t *out)
{
#if defined(__AVX512F__) && defined(__AVX512DQ__) && defined(__AVX512VL__)
    /* Why a size threshold: small grids are read right away by the tiles,
     * from cache; big ones would only evict the cache on the way out. */
    const int stream = g->n_vertices * (int64_t)sizeof *out > (16 << 20) && ((uintptr_t)(out + first) & 63) == 0;
    return project8(v, g->xyz, field, first, count, out, stream);
#else
    return project_scalar(v, g->xyz, field, first, count, out);
#endif
}

double cvr_view_ray_scale(const cvr_view_t *v, int x, int y)
{
    if (v->parallel) return 1.0;
    if (v->ray_a2) return sqrt(1.0 + v->ray_a2[x] + v->ray_b2[y]);   /* the same terms, tabled */
    double a = (x - v->cx) / v->f, b = (v->cy - y) / v->f;
    return sqrt(1.0 + a * a + b * b);
}

void cvr_view_ray_tables(cvr_view_t *v, double *buf)
{
    for (int x = 0; x < v->width; x++) {
        const double a = (x - v->cx) / v->f;
        buf[x] = a * a;
    }
    for (int y = 0; y < v->height; y++) {
        const double b = (v->cy - y) / v->f;
        buf[v->width + y] = b * b;
    }
    v->ray_a2 = buf, v->ray_b2 = buf + v->width;
}

void cvr_view_ray(const cvr_view_t *v, int x, int y, double org[3], double dir[3])
{
    if (v->parallel) {
        org[0] = (x - v->cx) / v->f, org[1] = (v->cy - y) / v->f, org[2] = 0;
        dir[0] = 0, dir[1] = 0, dir[2] = 1;
    } else {
        org[0] = org[1] = org[2] = 0;
        dir[0] = (x - v->cx) / v->f, dir[1] = (v->cy - y) / v->f, dir[2] = 1;
    }
}
