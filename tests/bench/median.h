/* median.h - the benchmarks' median (bench_compare, bench_mpi; include it by
 * relative path): sorts v[0..n) in place; the mean of the middle two for an
 * even n, NAN for none. */
#ifndef CVR_BENCH_MEDIAN_H
#define CVR_BENCH_MEDIAN_H

#include <math.h>
#include <stdlib.h>

static inline int bench_cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static inline double bench_median(double *v, int n)
{
    if (n <= 0) return NAN;
    qsort(v, (size_t)n, sizeof *v, bench_cmp_double);
    return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

#endif
