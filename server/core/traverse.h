/* traverse.h - cell-to-cell ray traversal (declared in rctx.h: cvr_cast_ray). */
#ifndef CVR_TRAVERSE_H
#define CVR_TRAVERSE_H
#include "rctx.h"
#endif
