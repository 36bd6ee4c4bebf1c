/* camera.c - vtkCamera semantics: ResetCamera, Azimuth, Elevation, Zoom.
 *
 * Everything in double.  Rotations are vtkTransform::RotateWXYZ (right-hand
 * rule about a unit axis, angle in degrees) about the focal point.
 */
#include "camera.h"

#include <math.h>

static const double DEG = 3.14159265358979323846 / 180.0;

static double dot3(const double a[3], const double b[3]) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
static void cross3(const double a[3], const double b[3], double o[3])
{
    double t[3] = { a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0] };
    o[0] = t[0], o[1] = t[1], o[2] = t[2];
}
static double norm3(double v[3])
{
    double n = sqrt(dot3(v, v));
    if (n > 0) v[0] /= n, v[1] /= n, v[2] /= n;
    return n;
}

/* Rotate p about the unit axis through `centre` by `deg` degrees. */
static void rotate_about(double p[3], const double centre[3], const double axis_in[3], double deg)
{
    double k[3] = { axis_in[0], axis_in[1], axis_in[2] };
    if (norm3(k) == 0) return;
    double v[3] = { p[0] - centre[0], p[1] - centre[1], p[2] - centre[2] };
    double c = cos(deg * DEG), s = sin(deg * DEG), kv[3];
    cross3(k, v, kv);
    double kd = dot3(k, v) * (1 - c);
    for (int a = 0; a < 3; a++) p[a] = centre[a] + v[a] * c + kv[a] * s + k[a] * kd;
}

void cvr_camera_init(cvr_camera_t *c)
{
    *c = (cvr_camera_t){ .position = { 0, 0, 1 }, .focal_point = { 0, 0, 0 }, .view_up = { 0, 1, 0 },
                         .view_angle = 30.0, .parallel = 0, .parallel_scale = 1.0 };
}

void cvr_camera_reset(cvr_camera_t *c, const float bounds[6], double aspect)
{
    double centre[3], r2 = 0;
    for (int a = 0; a < 3; a++) {
        centre[a] = 0.5 * ((double)bounds[2 * a] + bounds[2 * a + 1]);
        double w = (double)bounds[2 * a + 1] - bounds[2 * a];
        r2 += w * w;
    }
    double radius = sqrt(r2 == 0 ? 1.0 : r2) * 0.5;
    double angle = c->view_angle * DEG, pscale = radius;
    if (aspect < 1.0) { /* tall window: the horizontal angle is the limit */
        angle = 2.0 * atan(tan(angle * 0.5) * aspect);
        pscale = pscale / aspect;
    }
    double distance = radius / sin(angle * 0.5);
    double vn[3] = { c->position[0] - c->focal_point[0], c->position[1] - c->focal_point[1],
                     c->position[2] - c->focal_point[2] };
    if (norm3(vn) == 0) vn[0] = 0, vn[1] = 0, vn[2] = 1;
    double up[3] = { c->view_up[0], c->view_up[1], c->view_up[2] };
    norm3(up);
    if (fabs(dot3(up, vn)) > 0.999) { /* as VTK: pick another up */
        double t[3] = { -c->view_up[2], c->view_up[0], c->view_up[1] };
        c->view_up[0] = t[0], c->view_up[1] = t[1], c->view_up[2] = t[2];
    }
    for (int a = 0; a < 3; a++) {
        c->focal_point[a] = centre[a];
        c->position[a] = centre[a] + distance * vn[a];
    }
    c->parallel_scale = pscale;
}

void cvr_camera_azimuth(cvr_camera_t *c, double degrees)
{
    rotate_about(c->position, c->focal_point, c->view_up, degrees);
}

void cvr_camera_elevation(cvr_camera_t *c, double degrees)
{
    /* Axis: minus the first row of VTK's view matrix, i.e. -(up x vpn). */
    double vpn[3] = { c->position[0] - c->focal_point[0], c->position[1] - c->focal_point[1],
                      c->position[2] - c->focal_point[2] };
    norm3(vpn);
    double side[3];
    cross3(c->view_up, vpn, side);
    norm3(side);
    double axis[3] = { -side[0], -side[1], -side[2] };
    rotate_about(c->position, c->focal_point, axis, degrees);
}

/* vtkCamera::Zoom: amount <= 0 is ignored; parallel_scale / amount
 * unclamped; view_angle / amount through vtkCamera::SetViewAngle, which
 * clamps to [1e-8, 179] degrees (so zooming far out stays a valid camera). */
void cvr_camera_zoom(cvr_camera_t *c, double factor)
{
    if (!(factor > 0)) return;
    if (c->parallel) {
        c->parallel_scale /= factor;
    } else {
        const double a = c->view_angle / factor;
        c->view_angle = a < CVR_VIEW_ANGLE_MIN ? CVR_VIEW_ANGLE_MIN : a > CVR_VIEW_ANGLE_MAX ? CVR_VIEW_ANGLE_MAX : a;
    }
}

int cvr_camera_check(const cvr_camera_t *c, cvr_err_t *err)
{
    for (int a = 0; a < 3; a++) {
        if (!isfinite(c->position[a]))
            return cvr_err_set(err, CVR_ECAMERA, "camera.position", "camera position is not finite");
        if (!isfinite(c->focal_point[a]))
            return cvr_err_set(err, CVR_ECAMERA, "camera.focal_point", "camera focal point is not finite");
        if (!isfinite(c->view_up[a]))
            return cvr_err_set(err, CVR_ECAMERA, "camera.view_up", "camera view_up is not finite");
    }
    double d[3] = { c->focal_point[0] - c->position[0], c->focal_point[1] - c->position[1],
                    c->focal_point[2] - c->position[2] };
    double scale = fmax(1e-30, fmax(sqrt(dot3(c->position, c->position)),
                                    sqrt(dot3(c->focal_point, c->focal_point))));
    if (norm3(d) <= 1e-12 * scale)
        return cvr_err_set(err, CVR_ECAMERA, "camera.position",
                           "camera position equals the focal point: no view direction");
    double up[3] = { c->view_up[0], c->view_up[1], c->view_up[2] }, r[3];
    if (norm3(up) == 0)
        return cvr_err_set(err, CVR_ECAMERA, "camera.view_up", "camera view_up is the zero vector");
    cross3(d, up, r);
    if (sqrt(dot3(r, r)) < 1e-9)
        return cvr_err_set(err, CVR_ECAMERA, "camera.view_up",
                           "camera view_up is parallel to the view direction");
    if (!isfinite(c->view_angle) || c->view_angle <= 0 || c->view_angle >= 180)
        return cvr_err_set(err, CVR_ECAMERA, "camera.view_angle",
                           "view_angle %g is outside (0, 180) degrees", c->view_angle);
    if (!isfinite(c->parallel_scale) || c->parallel_scale <= 0)
        return cvr_err_set(err, CVR_ECAMERA, "camera.parallel_scale",
                           "parallel_scale %g must be > 0", c->parallel_scale);
    return 0;
}
