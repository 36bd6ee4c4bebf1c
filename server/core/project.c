/* project.c - view setup and vertex projection (one pass per frame). */
#include "project.h"

#include <math.h>

static void normalize(double v[3])
{
    double n = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    v[0] /= n, v[1] /= n, v[2] /= n;
}

int cvr_view_setup(cvr_view_t *v, const cvr_camera_t *cam, int width, int height,
                   const float bounds[6], cvr_err_t *err)
{
    int rc = cvr_camera_check(cam, err);
    if (rc) return rc;
    v->width = width, v->height = height, v->parallel = cam->parallel;
    for (int a = 0; a < 3; a++) {
        v->eye[a] = cam->position[a];
        v->D[a] = cam->focal_point[a] - cam->position[a];
    }
    normalize(v->D);
    const double *up = cam->view_up;
    v->R[0] = v->D[1] * up[2] - v->D[2] * up[1];
    v->R[1] = v->D[2] * up[0] - v->D[0] * up[2];
    v->R[2] = v->D[0] * up[1] - v->D[1] * up[0];
    normalize(v->R);
    v->U[0] = v->R[1] * v->D[2] - v->R[2] * v->D[1];
    v->U[1] = v->R[2] * v->D[0] - v->R[0] * v->D[2];
    v->U[2] = v->R[0] * v->D[1] - v->R[1] * v->D[0];
    v->cx = 0.5 * width - 0.5;
    v->cy = 0.5 * height - 0.5;
    /* Farthest bounding-box corner from the eye bounds every |r|, |s|, |z|. */
    double rmax = 0;
    for (int c = 0; c < 8; c++) {
        double d2 = 0;
        for (int a = 0; a < 3; a++) {
            double p = bounds[2 * a + ((c >> a) & 1)] - v->eye[a];
            d2 += p * p;
        }
        rmax = fmax(rmax, sqrt(d2));
    }
    if (!isfinite(rmax)) rmax = 1;
    /* Largest projected coordinate of the bounding box, if it is wholly in
     * front of the eye (a linear-fractional map peaks at a corner). */
    double zmin = INFINITY, cmax = 0;
    if (cam->parallel) v->f = height / (2.0 * cam->parallel_scale);
    else v->f = height / (2.0 * tan(cam->view_angle * 3.14159265358979323846 / 360.0));
    for (int c = 0; c < 8; c++) {
        float p[3] = { bounds[(c & 1)], bounds[2 + ((c >> 1) & 1)], bounds[4 + ((c >> 2) & 1)] };
        double cc[3];
        cvr_view_cam(v, p, cc);
        zmin = fmin(zmin, cc[2]);
        double k = cam->parallel ? v->f : v->f / cc[2];
        cmax = fmax(cmax, fmax(fabs(v->cx + k * cc[0]), fabs(v->cy - k * cc[1])));
    }
    const double half = (double)CVR_FIX_LIMIT / 2;
    int bits = CVR_SUBPIXEL_MAX_BITS;
    int in_front = cam->parallel || zmin > 1e-6 * rmax;
    if (in_front) {
        while (bits > 0 && cmax * (double)(1 << bits) > half) bits--;
    }
    if (cam->parallel) {
        if (bits < 2)
            return cvr_err_set(err, CVR_ECAMERA, "camera.parallel_scale",
                               "parallel_scale %g is too small for this grid: its image would span "
                               "%.0f pixels", cam->parallel_scale, cmax);
        v->z_near = 0;
    } else if (in_front && bits >= CVR_SUBPIXEL_MIN_BITS) {
        v->z_near = 0.5 * zmin;   /* below every vertex: nothing is clipped */
    } else {
        bits = CVR_SUBPIXEL_MIN_BITS;
        double lim_px = half / (1 << bits) - fmax(width, height) - 2;
        /* Why: a vertex at depth z >= z_near with |r| <= rmax projects
         * within lim_px, so fixed-point differences fit int32. */
        v->z_near = fmax(v->f * rmax / lim_px, 1e-9 * rmax);
    }
    v->sub_bits = bits;
    v->sub = (double)(1 << bits);
    return 0;
}

int64_t cvr_project_range(const cvr_view_t *v, const cvr_grid_t *g, const float *field,
                          int64_t first, int64_t count, cvr_pvert_t *out)
{
    int64_t behind = 0;
    const float *p = g->xyz + 3 * first;
    for (int64_t i = first; i < first + count; i++, p += 3) {
        double c[3];
        cvr_view_cam(v, p, c);
        cvr_pvert_t *o = &out[i];
        o->s = field ? field[i] : 0.0f;
        if (c[2] < v->z_near || (v->parallel && c[2] < 0)) {
            o->X = CVR_PV_INVALID;
            o->Y = 0;
            o->q = 0;
            behind++;
            continue;
        }
        cvr_view_screen(v, c, &o->X, &o->Y);
        o->q = v->parallel ? (float)c[2] : (float)(1.0 / c[2]);
    }
    return behind;
}

double cvr_view_ray_scale(const cvr_view_t *v, int x, int y)
{
    if (v->parallel) return 1.0;
    double a = (x - v->cx) / v->f, b = (v->cy - y) / v->f;
    return sqrt(1.0 + a * a + b * b);
}

void cvr_view_ray(const cvr_view_t *v, int x, int y, double org[3], double dir[3])
{
    if (v->parallel) {
        org[0] = (x - v->cx) / v->f, org[1] = (v->cy - y) / v->f, org[2] = 0;
        dir[0] = 0, dir[1] = 0, dir[2] = 1;
    } else {
        org[0] = org[1] = org[2] = 0;
        dir[0] = (x - v->cx) / v->f, dir[1] = (v->cy - y) / v->f, dir[2] = 1;
    }
}
