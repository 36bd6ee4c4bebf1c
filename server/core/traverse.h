/* traverse.h - cell-to-cell ray traversal (declared in rctx.h: cvr_trace_tile). */
#ifndef CVR_TRAVERSE_H
#define CVR_TRAVERSE_H
#include "rctx.h"
#endif
