/* cvr_clock.h - the one monotonic clock of cvr: milliseconds of
 * CLOCK_MONOTONIC as a double (sub-microsecond resolution, never steps
 * back).  Phase times, request durations, lock timeouts and the client's
 * round trips all read it.  Header only; any part of cvr may include it. */
#ifndef CVR_CLOCK_H
#define CVR_CLOCK_H

#include <time.h>

static inline double cvr_now_ms(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec * 1e3 + (double)ts.tv_nsec * 1e-6;
}

#endif
