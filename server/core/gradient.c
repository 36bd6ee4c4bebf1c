/* gradient.c - per-vertex gradients through the inverse Jacobian
 * (gradient.h).  Double inside; one vertex touches its 6 neighbours. */
#include "gradient.h"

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

void cvr_gradient_range(const cvr_grid_t *g, const float *field, int64_t first, int64_t count, float *out)
{
    const int ni = g->dims[0], nj = g->dims[1], nk = g->dims[2];
    const int64_t sj = ni, sk = (int64_t)ni * nj;
    for (int64_t v = first; v < first + count; v++) {
        const int i = (int)(v % ni), j = (int)((v / ni) % nj), k = (int)(v / sk);
        double d[3][4];   /* row a: dx/dxi_a, dy/dxi_a, dz/dxi_a, ds/dxi_a */
        diff_axis(g, field, v, i, ni, 1, d[0]);
        diff_axis(g, field, v, j, nj, sj, d[1]);
        diff_axis(g, field, v, k, nk, sk, d[2]);
        /* J^T grad = ds/dxi, with J^T's rows the d[a][0..2]: Cramer */
        const double (*M)[4] = d;
        const double det = M[0][0] * (M[1][1] * M[2][2] - M[1][2] * M[2][1]) -
                           M[0][1] * (M[1][0] * M[2][2] - M[1][2] * M[2][0]) +
                           M[0][2] * (M[1][0] * M[2][1] - M[1][1] * M[2][0]);
        float *o = out + 3 * v;
        double scale = 0;
        for (int a = 0; a < 3; a++) scale = fmax(scale, fabs(M[a][0]) + fabs(M[a][1]) + fabs(M[a][2]));
        if (!(fabs(det) > 1e-12 * scale * scale * scale)) {
            o[0] = o[1] = o[2] = 0;
            continue;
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
}
