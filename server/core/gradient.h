/* gradient.h - the field's gradient at every vertex of a curvilinear grid,
 * for shading (computed per render: a deforming grid or a new field gives
 * new gradients; nothing is kept between renders).
 *
 * In computational space first: differences of the scalar and of the
 * positions along i, j and k (central inside, one-sided on the boundary),
 * i.e. ds/dxi and the Jacobian J = dx/dxi at the vertex; then mapped to
 * physical space, grad s = J^-T ds/dxi (not as if the grid were
 * Cartesian).  A field linear in physical space gets its exact gradient at
 * every vertex however the grid is warped (the same differences give
 * J^T grad exactly).  A singular J (collapsed cells, an axis) gives 0.
 * Output: 3 floats per vertex, xyz interleaved, vertex order of grid.h.
 */
#ifndef CVR_GRADIENT_H
#define CVR_GRADIENT_H

#include <stdint.h>

#include "grid.h"

/* Gradients of `field` (values per vertex) at vertices [first, first +
 * count) into out[3 * v ...]. */
void cvr_gradient_range(const cvr_grid_t *g, const float *field, int64_t first, int64_t count, float *out);

/* The same, one vertex at a time (the definition; with AVX-512
 * cvr_gradient_range takes eight at a time, the same bits). */
void cvr_gradient_range_ref(const cvr_grid_t *g, const float *field, int64_t first, int64_t count, float *out);

#endif
