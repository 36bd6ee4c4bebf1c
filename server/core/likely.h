/* likely.h - branch hints for the hot loops (traversal, bucket building,
 * TF lookups, the PLOT3D reader and the request decoders): mark the rare
 * side of a test so the compiler lays out the common path straight. */
#ifndef CVR_LIKELY_H
#define CVR_LIKELY_H

#define CVR_LIKELY(x)   __builtin_expect(!!(x), 1)
#define CVR_UNLIKELY(x) __builtin_expect(!!(x), 0)

#endif
