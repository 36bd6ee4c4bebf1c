/* cvr_finite.h - the finiteness scan every upload path shares (the daemon's
 * store and form parser through cvr_all_finite, the shared-memory protocol
 * of daemon and libcvrclient in cvr_shm.c).  Internal header. */
#ifndef CVR_FINITE_H
#define CVR_FINITE_H

#include <math.h>
#include <stdint.h>
#include <string.h>

/* Index of the first non-finite value of v[0..n), or -1.  Why blocks of 64
 * without a branch inside: the compiler vectorizes the test (an exponent of
 * all ones), and only a block that has a non-finite value is searched one
 * by one. */
static inline int64_t cvr_first_nonfinite(const float *v, int64_t n)
{
    int64_t i = 0;
    for (; i + 64 <= n; i += 64) {
        uint32_t any = 0;
        for (int k = 0; k < 64; k++) {
            uint32_t u;
            memcpy(&u, v + i + k, sizeof u);
            any |= (u & 0x7f800000u) == 0x7f800000u;
        }
        if (any) break;
    }
    for (; i < n; i++)
        if (!isfinite(v[i])) return i;
    return -1;
}

#endif
