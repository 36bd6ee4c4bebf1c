/* request.c - render requests (PROTOCOL §2, §3, §5) from JSON (jansson)
 * into the plain structs of request.h, then resolved against a grid into
 * cvr_render_opts_t.
 *
 * Parsing is strict and total: every member is type- and range-checked,
 * unknown keys are CVR_EUNKNOWN (also inside camera / transfer_function /
 * grid sources), and err->field names the member at fault with a path such
 * as "transfer_function.opacity_points[6]".  On failure *out is freed and
 * zeroed, so a caller never sees half a request.  The only allocations are
 * the TF (about 110 KB) and the inline vertex array (12 bytes per vertex).
 */
#include "request.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "ident.h"
#include "jsonval.h"

/* ===================================================================== */
/* Camera (PROTOCOL §2)                                                  */
/* ===================================================================== */

static int parse_camera(const json_t *o, cvr_camera_req_t *c, cvr_err_t *err)
{
    static const char *const keys[] = { "position", "focal_point", "view_up", "view_angle",
                                        "parallel_projection", "parallel_scale", "azimuth",
                                        "elevation", "zoom", NULL };
    if (!json_is_object(o)) return cvr_json_wrong_type("camera", o, "an object", err);
    int rc = cvr_json_check_keys(o, keys, "camera", err);
    if (rc) return rc;
    c->given = 1;
    const json_t *v;
    if ((v = json_object_get(o, "position"))) {
        if ((rc = cvr_json_vec(v, "camera.position", 3, c->position, err))) return rc;
        c->has_position = 1;
    }
    if ((v = json_object_get(o, "focal_point"))) {
        if ((rc = cvr_json_vec(v, "camera.focal_point", 3, c->focal_point, err))) return rc;
        c->has_focal_point = 1;
    }
    if ((v = json_object_get(o, "view_up"))) {
        if ((rc = cvr_json_vec(v, "camera.view_up", 3, c->view_up, err))) return rc;
        c->has_view_up = 1;
    }
    if ((v = json_object_get(o, "view_angle"))) {
        if ((rc = cvr_json_number(v, "camera.view_angle", &c->view_angle, err))) return rc;
        if (!(c->view_angle > 0 && c->view_angle < 180))
            return cvr_err_set(err, CVR_ECAMERA, "camera.view_angle",
                               "view_angle %g is outside (0, 180) degrees", c->view_angle);
        c->has_view_angle = 1;
    }
    if ((v = json_object_get(o, "parallel_projection"))) {
        if ((rc = cvr_json_bool(v, "camera.parallel_projection", &c->parallel, err))) return rc;
        c->has_parallel = 1;
    }
    if ((v = json_object_get(o, "parallel_scale"))) {
        if ((rc = cvr_json_number(v, "camera.parallel_scale", &c->parallel_scale, err))) return rc;
        if (!(c->parallel_scale > 0))
            return cvr_err_set(err, CVR_ECAMERA, "camera.parallel_scale",
                               "parallel_scale %g must be > 0", c->parallel_scale);
        c->has_parallel_scale = 1;
    }
    if ((v = json_object_get(o, "azimuth"))) {
        if ((rc = cvr_json_number(v, "camera.azimuth", &c->azimuth, err))) return rc;
        c->has_azimuth = 1;
    }
    if ((v = json_object_get(o, "elevation"))) {
        if ((rc = cvr_json_number(v, "camera.elevation", &c->elevation, err))) return rc;
        c->has_elevation = 1;
    }
    if ((v = json_object_get(o, "zoom"))) {
        if ((rc = cvr_json_number(v, "camera.zoom", &c->zoom, err))) return rc;
        if (!(c->zoom > 0))
            return cvr_err_set(err, CVR_ECAMERA, "camera.zoom", "zoom %g must be > 0", c->zoom);
        c->has_zoom = 1;
    }
    if (c->has_position != c->has_focal_point)
        return cvr_err_set(err, CVR_EMISSING, c->has_position ? "camera.focal_point" : "camera.position",
                           "an explicit camera needs both position and focal_point");
    if (c->has_position) {
        /* Degeneracy that needs no grid is reported at parse time. */
        cvr_camera_t cam;
        cvr_camera_init(&cam);
        memcpy(cam.position, c->position, sizeof cam.position);
        memcpy(cam.focal_point, c->focal_point, sizeof cam.focal_point);
        if (c->has_view_up) memcpy(cam.view_up, c->view_up, sizeof cam.view_up);
        if ((rc = cvr_camera_check(&cam, err))) return rc;
    } else if (c->has_view_up) {
        double n = sqrt(c->view_up[0] * c->view_up[0] + c->view_up[1] * c->view_up[1] +
                        c->view_up[2] * c->view_up[2]);
        if (!(n > 0))
            return cvr_err_set(err, CVR_ECAMERA, "camera.view_up", "camera view_up is the zero vector");
    }
    return 0;
}

/* ===================================================================== */
/* Transfer function (PROTOCOL §3)                                       */
/* ===================================================================== */

/* Points (stride 4: s r g b, or 2: s a) as doubles, each finite, s sorted,
 * values in [0,1].  *pts is malloc'ed (caller frees). */
static int parse_points(const json_t *v, const char *field, int stride, double **pts, int *npts,
                        cvr_err_t *err)
{
    char f[200];
    const char *what = stride == 4 ? "[s, r, g, b, ...]" : "[s, a, ...]";
    if (!json_is_array(v)) return cvr_err_set(err, CVR_ETYPE, field, "%s must be an array %s", field, what);
    size_t n = json_array_size(v);
    if (n == 0 || n % (size_t)stride)
        return cvr_err_set(err, CVR_ETF, field, "%s must hold a non-zero multiple of %d numbers %s, not %zu",
                           field, stride, what, n);
    if (n / (size_t)stride > CVR_TF_MAX_POINTS)
        return cvr_err_set(err, CVR_ELIMIT, field, "%s has %zu points, over the limit max_tf_points=%d",
                           field, n / (size_t)stride, CVR_TF_MAX_POINTS);
    double *p = malloc(n * sizeof *p);
    if (!p) return cvr_err_set(err, CVR_ENOMEM, field, "out of memory");
    for (size_t i = 0; i < n; i++) {
        snprintf(f, sizeof f, "%s[%zu]", field, i);
        int rc = cvr_json_number(json_array_get(v, i), f, &p[i], err);
        if (!rc && i % (size_t)stride && (p[i] < 0 || p[i] > 1))
            rc = cvr_err_set(err, CVR_ETF, f, "%s = %g is outside [0, 1]", f, p[i]);
        if (!rc && i % (size_t)stride == 0 && i > 0 && p[i] < p[i - (size_t)stride])
            rc = cvr_err_set(err, CVR_ETF, f, "%s: points must be sorted by s (%g < %g)", f, p[i],
                             p[i - (size_t)stride]);
        if (rc) {
            free(p);
            return rc;
        }
    }
    *pts = p;
    *npts = (int)(n / (size_t)stride);
    return 0;
}

/* A ParaView preset object (or a one-element array of one, as ParaView
 * exports): RGBPoints is required, ColorSpace "Diverging" selects Msh
 * interpolation.  Other members (Name, NanColor, Creator, ...) are ignored:
 * they are ParaView's, not ours. */
static int parse_preset_object(const json_t *v, cvr_tf_t *tf, cvr_err_t *err)
{
    if (json_is_array(v)) {
        if (json_array_size(v) != 1 || !json_is_object(json_array_get(v, 0)))
            return cvr_err_set(err, CVR_ETF, "transfer_function.preset",
                               "a preset array must hold exactly one ParaView preset object");
        v = json_array_get(v, 0);
    }
    const json_t *rgb = json_object_get(v, "RGBPoints");
    if (!rgb)
        return cvr_err_set(err, CVR_EMISSING, "transfer_function.preset.RGBPoints",
                           "a ParaView preset object needs RGBPoints");
    double *p;
    int n, rc = parse_points(rgb, "transfer_function.preset.RGBPoints", 4, &p, &n, err);
    if (rc) return rc;
    rc = cvr_tf_set_rgb(tf, p, n, "transfer_function.preset.RGBPoints", err);
    free(p);
    if (rc) return rc;
    tf->preset_range = 1;
    tf->diverging = 0;
    tf->lab = 0;
    const json_t *cs = json_object_get(v, "ColorSpace");
    if (cs) {
        if (!json_is_string(cs)) return cvr_json_wrong_type("transfer_function.preset.ColorSpace", cs, "a string", err);
        const char *name = json_string_value(cs);
        tf->diverging = !strcmp(name, "Diverging");
        tf->lab = !strcmp(name, "Lab") || !strcmp(name, "CIELAB");
    }
    return 0;
}

static int parse_tf(const json_t *o, cvr_tf_t *tf, cvr_err_t *err)
{
    static const char *const keys[] = { "preset", "rgb_points", "opacity_points", "range",
                                        "unit_distance", NULL };
    if (!json_is_object(o)) return cvr_json_wrong_type("transfer_function", o, "an object", err);
    int rc = cvr_json_check_keys(o, keys, "transfer_function", err);
    if (rc) return rc;
    const json_t *preset = json_object_get(o, "preset"), *rgb = json_object_get(o, "rgb_points"),
                 *op = json_object_get(o, "opacity_points"), *range = json_object_get(o, "range"),
                 *ud = json_object_get(o, "unit_distance");
    if (preset) {
        if (json_is_string(preset)) {
            rc = cvr_tf_set_preset(tf, json_string_value(preset), err);
            if (rc) {
                /* The core names the member; make sure, and list the choices. */
                char list[256] = "";
                for (const char *const *p = cvr_tf_preset_names(); p && *p; p++) {
                    size_t l = strlen(list);
                    snprintf(list + l, sizeof list - l, "%s\"%s\"", l ? ", " : "", *p);
                }
                return cvr_err_set(err, CVR_ETF, "transfer_function.preset",
                                   "unknown preset '%.64s' (known: %s)", json_string_value(preset), list);
            }
        } else if (json_is_object(preset) || json_is_array(preset)) {
            if ((rc = parse_preset_object(preset, tf, err))) return rc;
        } else {
            return cvr_json_wrong_type("transfer_function.preset", preset,
                              "a preset name or a ParaView preset object", err);
        }
    }
    if (rgb) {
        double *p;
        int n;
        if ((rc = parse_points(rgb, "transfer_function.rgb_points", 4, &p, &n, err))) return rc;
        rc = cvr_tf_set_rgb(tf, p, n, "transfer_function.rgb_points", err);
        free(p);
        if (rc) return rc;
        tf->preset_range = 0;   /* explicit points: their s values are data values */
        tf->diverging = 0;
        tf->lab = 0;
    }
    if (op) {
        double *p;
        int n;
        if ((rc = parse_points(op, "transfer_function.opacity_points", 2, &p, &n, err))) return rc;
        rc = cvr_tf_set_opacity(tf, p, n, "transfer_function.opacity_points", err);
        free(p);
        if (rc) return rc;
    }
    if (range) {
        double r[2];
        if ((rc = cvr_json_vec(range, "transfer_function.range", 2, r, err))) return rc;
        if (!(r[0] < r[1]))
            return cvr_err_set(err, CVR_ETF, "transfer_function.range",
                               "transfer_function.range [%g, %g] must have lo < hi", r[0], r[1]);
        tf->has_range = 1;
        tf->range[0] = r[0];
        tf->range[1] = r[1];
    }
    if (ud) {
        double u;
        if ((rc = cvr_json_number(ud, "transfer_function.unit_distance", &u, err))) return rc;
        if (!(u > 0))
            return cvr_err_set(err, CVR_ETF, "transfer_function.unit_distance",
                               "unit_distance %g must be > 0", u);
        tf->unit_distance = u;
    }
    return 0;
}

/* ===================================================================== */
/* The render request (PROTOCOL §5)                                      */
/* ===================================================================== */

/* Inline vertices: 3N numbers. */
static int parse_vertices(const json_t *v, cvr_render_request_t *r, cvr_err_t *err)
{
    if (json_is_array(v) && (json_array_size(v) == 0 || json_array_size(v) % 3))
        return cvr_err_set(err, CVR_ESIZE, "vertices",
                           "vertices must hold 3 numbers per vertex; %zu is not a multiple of 3",
                           json_array_size(v));
    int rc = cvr_json_floats(v, "vertices", &r->vertices, &r->n_vertex_floats, err);
    if (!rc && (r->n_vertex_floats == 0 || r->n_vertex_floats % 3)) {
        rc = cvr_err_set(err, CVR_ESIZE, "vertices",
                         "vertices must hold 3 numbers per vertex; %lld is not a multiple of 3",
                         (long long)r->n_vertex_floats);
        free(r->vertices);
        r->vertices = NULL;
        r->n_vertex_floats = 0;
    }
    return rc;
}

int cvr_parse_array_body(const char *json, size_t len, const char *key, float **out,
                         int64_t *count, cvr_err_t *err)
{
    json_t *root;
    *out = NULL;
    *count = 0;
    int rc = cvr_json_load(json, len, &root, err);
    if (rc) return rc;
    const char *const keys[] = { key, NULL };
    if (!(rc = cvr_json_check_keys(root, keys, "", err))) {
        const json_t *v = json_object_get(root, key);
        if (!v) rc = cvr_err_set(err, CVR_EMISSING, key, "the body needs {\"%s\": [...]}", key);
        else rc = cvr_json_floats(v, key, out, count, err);
    }
    json_decref(root);
    return rc;
}

void cvr_request_init(cvr_render_request_t *r)
{
    memset(r, 0, sizeof *r);
    r->width = r->height = CVR_DEFAULT_IMAGE_SIDE;
    r->early_termination = CVR_EARLY_TERMINATION_DEFAULT;
    cvr_render_opts_t o;
    cvr_render_opts_init(&o);
    r->shading = o.shading;
    r->png_compression = CVR_PNG_DEFAULT_LEVEL;
    r->tile_size = CVR_TILE_SIZE_DEFAULT;
}

/* Image side: 1..CVR_MAX_IMAGE_SIDE; above is the protocol's limit, named as such. */
static int get_side(const json_t *v, const char *field, int *out, cvr_err_t *err)
{
    if (!json_is_integer(v)) return cvr_json_wrong_type(field, v, "an integer", err);
    long long x = json_integer_value(v);
    if (x < 1)
        return cvr_err_set(err, CVR_EINVAL, field, "%s = %lld is outside [1, %d] (and width x height <= %d)",
                           field, x, CVR_MAX_IMAGE_SIDE, CVR_MAX_IMAGE_PIXELS);
    if (x > CVR_MAX_IMAGE_SIDE)
        return cvr_err_set(err, CVR_ELIMIT, field, "%s = %lld exceeds the limit max_image_side=%d",
                           field, x, CVR_MAX_IMAGE_SIDE);
    *out = (int)x;
    return 0;
}

/* "shading": true/false/null, or {"ambient", "diffuse", "specular",
 * "specular_power"} (on, unnamed members at vtkVolumeProperty's defaults). */
static int parse_shading(const json_t *v, cvr_shading_t *sh, cvr_err_t *err)
{
    if (json_is_null(v)) return 0;
    if (json_is_boolean(v)) {
        sh->on = json_is_true(v);
        return 0;
    }
    if (!json_is_object(v)) return cvr_json_wrong_type("shading", v, "true, false or an object", err);
    static const char *const keys[] = { "ambient", "diffuse", "specular", "specular_power", NULL };
    int rc = cvr_json_check_keys(v, keys, "shading.", err);
    if (rc) return rc;
    double *dst[4] = { &sh->ambient, &sh->diffuse, &sh->specular, &sh->specular_power };
    static const char *const field[4] = { "shading.ambient", "shading.diffuse", "shading.specular",
                                          "shading.specular_power" };
    for (int i = 0; i < 4; i++) {
        const json_t *m = json_object_get(v, keys[i]);
        if (!m) continue;
        if ((rc = cvr_json_number(m, field[i], dst[i], err))) return rc;
        const double hi = i < 3 ? 1.0 : 128.0;
        if (!(*dst[i] >= 0 && *dst[i] <= hi))
            return cvr_err_set(err, CVR_EINVAL, field[i], "%s = %g is outside [0, %g]", field[i], *dst[i], hi);
    }
    sh->on = 1;
    return 0;
}

/* "surfaces": [{"face": "imin".."kmax", "color": [r, g, b], "i"/"j"/"k":
 * [lo, hi] cell ranges along the face's two axes, "block": b (default:
 * every block)}, ...]. */
static int parse_surfaces(const json_t *v, cvr_render_request_t *r, cvr_err_t *err)
{
    static const char *const faces[6] = { "imin", "imax", "jmin", "jmax", "kmin", "kmax" };
    static const char *const axes[3] = { "i", "j", "k" };
    if (json_is_null(v)) return 0;
    if (!json_is_array(v)) return cvr_json_wrong_type("surfaces", v, "an array of surface objects", err);
    if (json_array_size(v) > CVR_MAX_SURFACES)
        return cvr_err_set(err, CVR_ELIMIT, "surfaces", "%zu surfaces exceed the limit of %d",
                           json_array_size(v), CVR_MAX_SURFACES);
    size_t idx;
    const json_t *e;
    json_array_foreach(v, idx, e) {
        char f[48];
        snprintf(f, sizeof f, "surfaces[%zu]", idx);
        if (!json_is_object(e)) return cvr_json_wrong_type(f, e, "a surface object", err);
        static const char *const keys[] = { "face", "color", "i", "j", "k", "block", NULL };
        char prefix[64];
        snprintf(prefix, sizeof prefix, "%s.", f);
        int rc = cvr_json_check_keys(e, keys, prefix, err);
        if (rc) return rc;
        cvr_surface_t *sf = &r->surfaces[idx];
        *sf = (cvr_surface_t){ .face = -1, .color = { 0.8f, 0.8f, 0.8f }, .lo = { 0, 0 },
                               .hi = { INT32_MAX, INT32_MAX }, .block = -1 };
        char ff[64];
        snprintf(ff, sizeof ff, "%s.face", f);
        const json_t *m = json_object_get(e, "face");
        if (!m) return cvr_err_set(err, CVR_EMISSING, ff, "%s is required (imin, imax, jmin, jmax, kmin, kmax)", ff);
        if (!json_is_string(m)) return cvr_json_wrong_type(ff, m, "a face name", err);
        for (int k = 0; k < 6; k++)
            if (!strcmp(json_string_value(m), faces[k])) sf->face = k;
        if (sf->face < 0)
            return cvr_err_set(err, CVR_EINVAL, ff, "%s '%s' is not imin, imax, jmin, jmax, kmin or kmax", ff,
                               json_string_value(m));
        if ((m = json_object_get(e, "color"))) {
            double c[3];
            snprintf(ff, sizeof ff, "%s.color", f);
            if ((rc = cvr_json_vec(m, ff, 3, c, err))) return rc;
            for (int k = 0; k < 3; k++) {
                if (!(c[k] >= 0 && c[k] <= 1))
                    return cvr_err_set(err, CVR_EINVAL, ff, "%s[%d] = %g is outside [0, 1]", ff, k, c[k]);
                sf->color[k] = (float)c[k];
            }
        }
        if ((m = json_object_get(e, "block"))) {
            snprintf(ff, sizeof ff, "%s.block", f);
            if (!json_is_integer(m) || json_integer_value(m) < 0 || json_integer_value(m) >= CVR_MAX_BLOCKS)
                return cvr_err_set(err, CVR_EINVAL, ff, "%s must be a block index, 0..%d", ff, CVR_MAX_BLOCKS - 1);
            sf->block = (int)json_integer_value(m);
        }
        const int a = sf->face >> 1;
        for (int ax = 0, slot = 0; ax < 3; ax++) {
            snprintf(ff, sizeof ff, "%s.%s", f, axes[ax]);
            m = json_object_get(e, axes[ax]);
            if (ax == a) {
                if (m) return cvr_err_set(err, CVR_EINVAL, ff, "%s: %s is the axis across the face", ff, axes[ax]);
                continue;
            }
            if (m) {
                double lh[2];
                if ((rc = cvr_json_vec(m, ff, 2, lh, err))) return rc;
                if (!(lh[0] >= 0 && lh[0] <= lh[1] && lh[1] < CVR_MAX_DIM) || lh[0] != floor(lh[0]) ||
                    lh[1] != floor(lh[1]))
                    return cvr_err_set(err, CVR_EINVAL, ff, "%s must be [lo, hi], whole cell indices, 0 <= lo <= hi",
                                       ff);
                sf->lo[slot] = (int)lh[0], sf->hi[slot] = (int)lh[1];
            }
            slot++;
        }
    }
    r->nsurfaces = (int)json_array_size(v);
    return 0;
}

static int parse_request_obj(const json_t *root, cvr_req_mode_t mode, cvr_render_request_t *r,
                             cvr_err_t *err)
{
    static const char *const keys[] = { "grid", "field", "width", "height", "camera",
                                        "transfer_function", "background", "early_termination",
                                        "sample_distance", "vertices", "png_compression",
                                        "tile_size", "shading", "surfaces", NULL };
    int rc = cvr_json_check_keys(root, keys, "", err);
    if (rc) return rc;
    r->tf = malloc(sizeof *r->tf);
    if (!r->tf) return cvr_err_set(err, CVR_ENOMEM, "", "cannot allocate the transfer function");
    cvr_tf_init(r->tf);

    const json_t *v = json_object_get(root, "grid");
    switch (mode) {
    case CVR_REQ_BY_ID:
        if (!v) return cvr_err_set(err, CVR_EMISSING, "grid", "grid (a grid id) is required");
        if (!json_is_string(v)) return cvr_json_wrong_type("grid", v, "a grid id string", err);
        if ((rc = cvr_json_string(v, "grid", CVR_ID_MAX, r->grid.id, sizeof r->grid.id, err))) return rc;
        if ((rc = cvr_check_id(r->grid.id, "grid", err))) return rc;
        r->grid.kind = CVR_GRIDSRC_ID;
        break;
    case CVR_REQ_INLINE:
        if (!v) return cvr_err_set(err, CVR_EMISSING, "grid", "grid (an inline plot3d or generator source) is required");
        if ((rc = cvr_grid_source_parse_inline(v, "grid", &r->grid, err))) return rc;
        break;
    case CVR_REQ_NO_GRID:
        if (v)
            return cvr_err_set(err, CVR_EUNKNOWN, "grid",
                               "grid is given by the URL here; remove the grid member");
        break;
    }
    if ((v = json_object_get(root, "field"))) {
        if ((rc = cvr_json_string(v, "field", CVR_FIELD_NAME_MAX - 1, r->field, sizeof r->field, err)))
            return rc;
    }
    long long x = 0;
    if ((v = json_object_get(root, "width"))) {
        if ((rc = get_side(v, "width", &r->width, err))) return rc;
    }
    if ((v = json_object_get(root, "height"))) {
        if ((rc = get_side(v, "height", &r->height, err))) return rc;
    }
    if ((int64_t)r->width * r->height > CVR_MAX_IMAGE_PIXELS)
        return cvr_err_set(err, CVR_ELIMIT, "",
                           "%d x %d image exceeds the limit max_pixels=%d", r->width, r->height,
                           CVR_MAX_IMAGE_PIXELS);
    if ((v = json_object_get(root, "camera")) && !json_is_null(v)) {
        if ((rc = parse_camera(v, &r->camera, err))) return rc;
    }
    if ((v = json_object_get(root, "transfer_function")) && !json_is_null(v)) {
        if ((rc = parse_tf(v, r->tf, err))) return rc;
    }
    if ((v = json_object_get(root, "background"))) {
        double b[4] = { 0, 0, 0, 1 };
        if (json_is_array(v) && json_array_size(v) == 3) rc = cvr_json_vec(v, "background", 3, b, err);
        else rc = cvr_json_vec(v, "background", 4, b, err);
        if (rc) return rc;
        for (int i = 0; i < 4; i++) {
            if (b[i] < 0 || b[i] > 1)
                return cvr_err_set(err, CVR_EINVAL, "background",
                                   "background[%d] = %g is outside [0, 1]", i, b[i]);
            r->background[i] = (float)b[i];
        }
    }
    if ((v = json_object_get(root, "early_termination"))) {
        if ((rc = cvr_json_number(v, "early_termination", &r->early_termination, err))) return rc;
        if (!(r->early_termination > 0 && r->early_termination <= 1))
            return cvr_err_set(err, CVR_EINVAL, "early_termination",
                               "early_termination %g is outside (0, 1]", r->early_termination);
    }
    if ((v = json_object_get(root, "sample_distance")) && !json_is_null(v)) {
        if ((rc = cvr_json_number(v, "sample_distance", &r->sample_distance, err))) return rc;
        if (!(r->sample_distance > 0))
            return cvr_err_set(err, CVR_EINVAL, "sample_distance",
                               "sample_distance %g must be > 0 (or null)", r->sample_distance);
    }
    if ((v = json_object_get(root, "shading"))) {
        if ((rc = parse_shading(v, &r->shading, err))) return rc;
    }
    if ((v = json_object_get(root, "surfaces"))) {
        if ((rc = parse_surfaces(v, r, err))) return rc;
    }
    if ((v = json_object_get(root, "png_compression"))) {
        if ((rc = cvr_json_int(v, "png_compression", 0, CVR_PNG_LEVEL_MAX, &x, err))) return rc;
        r->png_compression = (int)x;
    }
    if ((v = json_object_get(root, "tile_size"))) {
        if ((rc = cvr_json_int(v, "tile_size", CVR_TILE_SIZE_MIN, CVR_TILE_SIZE_MAX, &x, err))) return rc;
        r->tile_size = (int)x;
    }
    if ((v = json_object_get(root, "vertices"))) {
        if ((rc = parse_vertices(v, r, err))) return rc;
    }
    return 0;
}

int cvr_request_parse_value(const json_t *root, cvr_req_mode_t mode,
                            cvr_render_request_t *out, cvr_err_t *err)
{
    cvr_request_init(out);
    if (!json_is_object(root)) {
        int rc = cvr_json_wrong_type("request", root, "a JSON object", err);
        err->field[0] = '\0';
        return rc;
    }
    int rc = parse_request_obj(root, mode, out, err);
    if (rc) cvr_request_free(out);
    return rc;
}

int cvr_request_parse(const char *json, size_t len, cvr_req_mode_t mode, cvr_render_request_t *out,
                      cvr_err_t *err)
{
    json_t *root;
    cvr_request_init(out);
    int rc = cvr_json_load(json, len, &root, err);
    if (rc) return rc;
    rc = cvr_request_parse_value(root, mode, out, err);
    json_decref(root);
    return rc;
}

void cvr_request_free(cvr_render_request_t *r)
{
    if (!r) return;
    free(r->tf);
    free(r->vertices);
    cvr_grid_source_free(&r->grid);
    cvr_request_init(r);
}

/* ===================================================================== */
/* Resolution against a grid                                             */
/* ===================================================================== */

int cvr_request_resolve(cvr_render_request_t *r, const cvr_blocks_t *g, cvr_render_opts_t *opts,
                        cvr_err_t *err)
{
    int field = 0, rc;
    if (g->n < 1 || g->nfields == 0)
        return cvr_err_set(err, CVR_ENOTFOUND, "field",
                           "the grid has no fields to render (load it with a Q file or PUT a field)");
    if (r->field[0]) {
        field = cvr_blocks_find_field(g, r->field);
        if (field < 0) {
            char list[256] = "";
            for (int f = 0; f < g->nfields; f++) {
                size_t l = strlen(list);
                snprintf(list + l, sizeof list - l, "%s%s", l ? ", " : "", g->b[0]->fields[f].name);
            }
            return cvr_err_set(err, CVR_ENOTFOUND, "field", "unknown field '%s' (the grid has: %s)",
                               r->field, list);
        }
    }
    const int64_t nv = cvr_blocks_vertices(g);
    if (r->vertices && r->n_vertex_floats != 3 * nv)
        return cvr_err_set(err, CVR_ESIZE, "vertices",
                           "vertices has %lld numbers; the grid needs 3 x %lld = %lld%s",
                           (long long)r->n_vertex_floats, (long long)nv, (long long)(3 * nv),
                           g->n > 1 ? " (every block's vertices, in block order)" : "");
    /* With inline vertices, g is taken as it will be once they replace its
     * positions: the default camera frames their bounds (fields, ranges and
     * dims do not change with positions).  So a caller can resolve, and
     * refuse a bad request, before it publishes anything.  The bounds of
     * all blocks' vertices in one array are the union of the blocks'. */
    const float *bounds = g->bounds;
    cvr_grid_t moved = { .xyz = r->vertices, .n_vertices = nv };
    if (r->vertices) {
        cvr_grid_update_bounds(&moved);
        bounds = moved.bounds;
    }

    cvr_render_opts_t o;
    cvr_render_opts_init(&o);
    o.width = r->width;
    o.height = r->height;
    o.field = field;
    memcpy(o.background, r->background, sizeof o.background);
    o.early_termination = r->early_termination;
    o.sample_distance = r->sample_distance;
    /* The work bound: at most CVR_MAX_SAMPLES_PER_RAY sub-steps along the
     * grid's diagonal (render.h), checked here on the bounds to be rendered. */
    const double sd_min = cvr_render_min_sample_distance(bounds);
    if (r->sample_distance > 0 && r->sample_distance < sd_min)
        return cvr_err_set(err, CVR_ELIMIT, "sample_distance",
                           "sample_distance %g is below %g, the grid's bounding-box diagonal / %d "
                           "(the limit max_samples_per_ray=%d)",
                           r->sample_distance, sd_min, CVR_MAX_SAMPLES_PER_RAY, CVR_MAX_SAMPLES_PER_RAY);
    o.shading = r->shading;
    o.nsurfaces = r->nsurfaces;
    memcpy(o.surfaces, r->surfaces, sizeof o.surfaces);
    o.tile_size = r->tile_size;

    /* Camera: explicit, or VTK's ResetCamera then Azimuth/Elevation/Zoom. */
    const cvr_camera_req_t *c = &r->camera;
    cvr_camera_t *cam = &o.camera;
    cvr_camera_init(cam);
    if (c->has_view_angle) cam->view_angle = c->view_angle;
    if (c->has_parallel) cam->parallel = c->parallel;
    if (c->has_position) {
        memcpy(cam->position, c->position, sizeof cam->position);
        memcpy(cam->focal_point, c->focal_point, sizeof cam->focal_point);
        if (c->has_view_up) memcpy(cam->view_up, c->view_up, sizeof cam->view_up);
        cam->parallel_scale = c->has_parallel_scale ? c->parallel_scale : 1.0;
    } else {
        if (c->has_view_up) memcpy(cam->view_up, c->view_up, sizeof cam->view_up);
        cvr_camera_reset(cam, bounds, (double)r->width / r->height);
        if (c->has_parallel_scale) cam->parallel_scale = c->parallel_scale;
    }
    if (c->has_azimuth) cvr_camera_azimuth(cam, c->azimuth);
    if (c->has_elevation) cvr_camera_elevation(cam, c->elevation);
    if (c->has_zoom) cvr_camera_zoom(cam, c->zoom);
    if ((rc = cvr_camera_check(cam, err))) return rc;

    /* The table depends only on the TF and the field range: a resolve
     * after new vertices (same fields) reuses it. */
    const float *fr = g->ranges[field];
    if (!(r->tf_compiled && r->tf_range[0] == fr[0] && r->tf_range[1] == fr[1])) {
        r->tf_compiled = 0;
        if ((rc = cvr_tf_compile_cached(r->tf, fr, err))) {
            if (err && !err->field[0]) snprintf(err->field, sizeof err->field, "transfer_function");
            return rc;
        }
        r->tf_compiled = 1;
        r->tf_range[0] = fr[0];
        r->tf_range[1] = fr[1];
    }
    o.tf = r->tf;
    *opts = o;
    return 0;
}
