/* camera.h - the VTK-convention camera of PROTOCOL §2.
 *
 * Position / focal point / view up, full vertical view angle in degrees,
 * parallel projection with parallel_scale = half the view height.  The
 * default camera is VTK's ResetCamera on bounds; azimuth, elevation and zoom
 * act exactly as vtkCamera::Azimuth/Elevation/Zoom (view up is not
 * re-orthogonalised by Elevation, as in VTK).  Used by request.c (resolve),
 * the renderer, cvrd bench and the tests.
 */
#ifndef CVR_CAMERA_H
#define CVR_CAMERA_H

#include "cvr_error.h"

typedef struct cvr_camera {
    double position[3];
    double focal_point[3];
    double view_up[3];
    double view_angle;      /* degrees, (0, 180) */
    int    parallel;        /* 0 perspective, 1 parallel */
    double parallel_scale;  /* > 0 */
} cvr_camera_t;

/* VTK's default camera: at (0,0,1) looking at the origin, up +y, 30 degrees. */
void cvr_camera_init(cvr_camera_t *c);

/* vtkRenderer::ResetCamera(bounds) for an image of aspect = width/height:
 * focal point at the bounds centre, position along the current view plane
 * normal at the distance where the bounding sphere fills the view, and
 * parallel_scale = radius (divided by aspect for tall images). */
void cvr_camera_reset(cvr_camera_t *c, const float bounds[6], double aspect);

/* vtkCamera::SetViewAngle's clamp, which Zoom goes through. */
#define CVR_VIEW_ANGLE_MIN 1e-8
#define CVR_VIEW_ANGLE_MAX 179.0

void cvr_camera_azimuth(cvr_camera_t *c, double degrees);
void cvr_camera_elevation(cvr_camera_t *c, double degrees);
/* vtkCamera::Zoom: factor > 1 zooms in; factor <= 0 (or NaN) changes
 * nothing; perspective: view_angle / factor clamped to [CVR_VIEW_ANGLE_MIN,
 * CVR_VIEW_ANGLE_MAX]; parallel: parallel_scale / factor. */
void cvr_camera_zoom(cvr_camera_t *c, double factor);

/* 0, or CVR_ECAMERA with err->field set ("camera.position", "camera.view_up",
 * "camera.view_angle", "camera.parallel_scale") for a degenerate camera. */
int cvr_camera_check(const cvr_camera_t *c, cvr_err_t *err);

#endif
