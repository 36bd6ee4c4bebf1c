/* project.h - the per-frame view: camera basis, pixel mapping, near plane,
 * and the projection of every vertex to fixed-point screen coordinates.
 *
 * Camera coordinates of a point p: r = (p-eye).R, s = (p-eye).U,
 * z = (p-eye).D.  Pixel (x, y) has its centre at x = cx + f r/z,
 * y = cy - f s/z (perspective) or x = cx + f r, y = cy - f s (parallel),
 * with cx = W/2 - 1/2, cy = H/2 - 1/2: exactly the rays of PROTOCOL §2.
 * Fixed point: X = round(x * 2^sub_bits).  When the grid's bounding box is
 * wholly in front of the eye, sub_bits is as fine as its projection allows
 * (up to 14 bits) and no vertex is clipped.  Otherwise sub_bits = 8 and the
 * near plane z_near keeps every projected coordinate within CVR_FIX_LIMIT;
 * vertices behind it are marked CVR_PV_INVALID and their triangles are
 * clipped (clip.c).
 * Internal to the core: render.c runs the projection, the later stages
 * read its output through rctx.h; tests may call it directly.
 */
#ifndef CVR_PROJECT_H
#define CVR_PROJECT_H

#include <stdint.h>

#include "camera.h"
#include "cell.h"
#include "grid.h"

typedef struct cvr_view {
    int    width, height, parallel;
    double eye[3], R[3], U[3], D[3];
    double f;        /* pixels per unit of r/z (perspective) or of r (parallel) */
    double cx, cy;
    double z_near;   /* > 0 perspective, 0 parallel */
    int    sub_bits; /* fixed-point sub-pixel bits of this frame */
    double sub;      /* 2^sub_bits */
    /* NULL, or ((x - cx) / f)^2 for every column and ((cy - y) / f)^2 for
     * every row (cvr_view_ray_tables): cvr_view_ray_scale from them is one
     * sqrt a ray instead of two divisions and a sqrt, with the same bits. */
    const double *ray_a2, *ray_b2;
} cvr_view_t;

/* Build the view for `cam` and the grid bounds.  Returns 0, or CVR_ECAMERA
 * (degenerate camera, or a parallel zoom so deep the grid would span more
 * than CVR_FIX_LIMIT sub-pixels). */
int cvr_view_setup(cvr_view_t *v, const cvr_camera_t *cam, int width, int height,
                   const float bounds[6], cvr_err_t *err);

/* World -> camera coordinates (r, s, z). */
static inline void cvr_view_cam(const cvr_view_t *v, const float p[3], double c[3])
{
    double d0 = (double)p[0] - v->eye[0], d1 = (double)p[1] - v->eye[1], d2 = (double)p[2] - v->eye[2];
    c[0] = d0 * v->R[0] + d1 * v->R[1] + d2 * v->R[2];
    c[1] = d0 * v->U[0] + d1 * v->U[1] + d2 * v->U[2];
    c[2] = d0 * v->D[0] + d1 * v->D[1] + d2 * v->D[2];
}

/* Camera coordinates -> fixed-point screen position (no validity check). */
static inline void cvr_view_screen(const cvr_view_t *v, const double c[3], int32_t *X, int32_t *Y)
{
    double k = v->parallel ? v->f : v->f / c[2];
    double x = v->cx + k * c[0], y = v->cy - k * c[1];
    double lim = (double)CVR_FIX_LIMIT - 1;
    double fx = x * v->sub, fy = y * v->sub;
    /* Only reachable for clip points, which lie in front by construction. */
    if (fx > lim) fx = lim;
    if (fx < -lim) fx = -lim;
    if (fy > lim) fy = lim;
    if (fy < -lim) fy = -lim;
    *X = (int32_t)__builtin_lrint(fx);
    *Y = (int32_t)__builtin_lrint(fy);
}

/* Project vertices [first, first+count) into out[first..]; the scalar of
 * `field` (may be NULL: 0) is copied in.  Returns how many vertices lie
 * behind the near plane. */
int64_t cvr_project_range(const cvr_view_t *v, const cvr_grid_t *g, const float *field,
                          int64_t first, int64_t count, cvr_pvert_t *out);

/* World length of the ray of pixel (x, y) per unit of depth. */
double cvr_view_ray_scale(const cvr_view_t *v, int x, int y);

/* Fill buf (width + height doubles, the caller's, kept while v is used)
 * with the terms of cvr_view_ray_scale and point v at them. */
void cvr_view_ray_tables(cvr_view_t *v, double *buf);

/* Camera-space origin and direction of the ray of pixel (x, y) (direction
 * has z component 1, so the ray parameter is the depth). */
void cvr_view_ray(const cvr_view_t *v, int x, int y, double org[3], double dir[3]);

#endif
