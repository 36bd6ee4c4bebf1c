/* runs.c - sorting a tile's runs by pixel and depth, and compositing them. */
#include "runs.h"

#include <string.h>

static inline int run_less(const cvr_run_t *p, const cvr_run_t *q)
{
    if (p->z0 != q->z0) return p->z0 < q->z0;
    return p->block < q->block;
}

void cvr_runs_sort(const cvr_run_t *runs, size_t n, int npix, cvr_run_t *out, uint32_t *st)
{
    /* Counting sort by pixel (stable), then insertion sort of each pixel's
     * runs by (depth, block): stable too, and near linear because each
     * block's runs already come in depth order. */
    memset(st, 0, ((size_t)npix + 1) * sizeof *st);
    for (size_t i = 0; i < n; i++) st[runs[i].pix + 1]++;
    for (int p = 0; p < npix; p++) st[p + 1] += st[p];
    for (size_t i = 0; i < n; i++) out[st[runs[i].pix]++] = runs[i];
    for (int p = npix; p > 0; p--) st[p] = st[p - 1];
    st[0] = 0;
    for (int p = 0; p < npix; p++) {
        cvr_run_t *r = out + st[p];
        const int k = (int)(st[p + 1] - st[p]);
        for (int i = 1; i < k; i++) {
            const cvr_run_t v = r[i];
            int j = i - 1;
            while (j >= 0 && run_less(&v, &r[j])) {
                r[j + 1] = r[j];
                j--;
            }
            r[j + 1] = v;
        }
    }
}

void cvr_runs_merge(const cvr_run_t *runs, const uint32_t *st, int npix, float tmin, float *acc)
{
    for (int p = 0; p < npix; p++) {
        float *a = acc + 4 * (size_t)p, T = a[3];
        for (uint32_t i = st[p]; i < st[p + 1] && T > tmin; i++) {
            const float *c = runs[i].c;
            a[0] += T * c[0], a[1] += T * c[1], a[2] += T * c[2];
            T *= 1.0f - c[3];
        }
        a[3] = T;
    }
}
