/* request.c - render requests (PROTOCOL §2, §3, §5) and grid sources from
 * JSON (jansson) into the plain structs of request.h, then resolved against
 * a grid into cvr_render_opts_t.
 *
 * Parsing is strict and total: every member is type- and range-checked,
 * unknown keys are CVR_EUNKNOWN (also inside camera / transfer_function /
 * grid sources), and err->field names the member at fault with a path such
 * as "transfer_function.opacity_points[6]".  On failure *out is freed and
 * zeroed, so a caller never sees half a request.  The only allocations are
 * the TF (about 110 KB) and the inline vertex array (12 bytes per vertex).
 */
#include "request.h"

#include <errno.h>
#include <float.h>
#include <jansson.h>
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "likely.h"

/* The PLOT3D reader (server/core/plot3d.c) is built by another branch; a
 * weak reference keeps the daemon linking while it is a placeholder, and a
 * missing reader is a clean CVR_EINTERNAL instead of a link error. */
extern __typeof__(cvr_plot3d_load) cvr_plot3d_load __attribute__((weak));

#define JSON_FLAGS (JSON_REJECT_DUPLICATES)

/* ===================================================================== */
/* Small typed accessors: each returns 0 or a code with err->field set.  */
/* ===================================================================== */

static const char *jtype_name(const json_t *v)
{
    switch (json_typeof(v)) {
    case JSON_OBJECT: return "an object";
    case JSON_ARRAY: return "an array";
    case JSON_STRING: return "a string";
    case JSON_INTEGER: return "an integer";
    case JSON_REAL: return "a number";
    case JSON_TRUE:
    case JSON_FALSE: return "a boolean";
    case JSON_NULL: return "null";
    }
    return "?";
}

static int wrong_type(const char *field, const json_t *v, const char *want, cvr_err_t *err)
{
    return cvr_err_set(err, CVR_ETYPE, field, "%s must be %s, not %s", field, want, jtype_name(v));
}

/* An unknown member: list what is allowed so a typo is obvious. */
static int check_keys(const json_t *obj, const char *const *allowed, const char *prefix,
                      cvr_err_t *err)
{
    const char *key;
    json_t *val;
    json_object_foreach((json_t *)obj, key, val) {
        int ok = 0;
        for (const char *const *a = allowed; *a; a++)
            if (!strcmp(key, *a)) ok = 1;
        if (ok) continue;
        char list[256] = "", field[160];
        for (const char *const *a = allowed; *a; a++) {
            size_t l = strlen(list);
            snprintf(list + l, sizeof list - l, "%s%s", l ? ", " : "", *a);
        }
        snprintf(field, sizeof field, "%s%s%.100s", prefix, *prefix ? "." : "", key);
        return cvr_err_set(err, CVR_EUNKNOWN, field, "unknown key '%.100s'%s%s (allowed: %s)", key,
                           *prefix ? " in " : "", prefix, list);
    }
    return 0;
}

static int get_number(const json_t *v, const char *field, double *out, cvr_err_t *err)
{
    if (!json_is_number(v)) return wrong_type(field, v, "a number", err);
    double d = json_number_value(v);
    if (!isfinite(d)) return cvr_err_set(err, CVR_ENONFINITE, field, "%s is not finite", field);
    *out = d;
    return 0;
}

static int get_int(const json_t *v, const char *field, long long lo, long long hi, long long *out,
                   cvr_err_t *err)
{
    if (!json_is_integer(v)) return wrong_type(field, v, "an integer", err);
    long long x = json_integer_value(v);
    if (x < lo || x > hi)
        return cvr_err_set(err, CVR_EINVAL, field, "%s = %lld is outside [%lld, %lld]", field, x, lo,
                           hi);
    *out = x;
    return 0;
}

static int get_string(const json_t *v, const char *field, size_t maxlen, char *out, size_t outsz,
                      cvr_err_t *err)
{
    if (!json_is_string(v)) return wrong_type(field, v, "a string", err);
    size_t n = json_string_length(v);
    const char *s = json_string_value(v);
    if (n == 0) return cvr_err_set(err, CVR_EINVAL, field, "%s must not be empty", field);
    if (n > maxlen || n >= outsz)
        return cvr_err_set(err, CVR_EINVAL, field, "%s is longer than %zu characters", field, maxlen);
    if (strlen(s) != n) return cvr_err_set(err, CVR_EINVAL, field, "%s contains a NUL character", field);
    memcpy(out, s, n + 1);
    return 0;
}

/* A fixed-length array of finite numbers. */
static int get_vec(const json_t *v, const char *field, size_t n, double *out, cvr_err_t *err)
{
    char f[200];
    if (!json_is_array(v)) return wrong_type(field, v, "an array of numbers", err);
    if (json_array_size(v) != n)
        return cvr_err_set(err, CVR_EINVAL, field, "%s must have %zu numbers, not %zu", field, n,
                           json_array_size(v));
    for (size_t i = 0; i < n; i++) {
        snprintf(f, sizeof f, "%s[%zu]", field, i);
        int rc = get_number(json_array_get(v, i), f, &out[i], err);
        if (rc) return rc;
    }
    return 0;
}

static int get_bool(const json_t *v, const char *field, int *out, cvr_err_t *err)
{
    if (!json_is_boolean(v)) return wrong_type(field, v, "a boolean", err);
    *out = json_is_true(v);
    return 0;
}

/* Parse JSON text; a syntax error names line and column. */
static int load_json(const char *text, size_t len, json_t **out, cvr_err_t *err)
{
    json_error_t je;
    json_t *root = json_loadb(text, len, JSON_FLAGS, &je);
    if (!root)
        return cvr_err_set(err, CVR_EJSON, "", "malformed JSON at line %d column %d: %s", je.line,
                           je.column, je.text);
    if (!json_is_object(root)) {
        int rc = wrong_type("request body", root, "a JSON object", err);
        err->field[0] = '\0';
        json_decref(root);
        return rc;
    }
    *out = root;
    return 0;
}

int cvr_request_check_id(const char *id, const char *field, cvr_err_t *err)
{
    size_t n = strlen(id);
    if (n < 1 || n > CVR_ID_MAX)
        return cvr_err_set(err, CVR_EINVAL, field, "%s must be 1..%d characters of [A-Za-z0-9_.-]",
                           field, CVR_ID_MAX);
    for (size_t i = 0; i < n; i++) {
        unsigned char c = (unsigned char)id[i];
        int ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
                 c == '_' || c == '.' || c == '-';
        if (!ok)
            return cvr_err_set(err, CVR_EINVAL, field,
                               "%s '%.64s' has a character outside [A-Za-z0-9_.-]", field, id);
    }
    return 0;
}

int cvr_request_check_field_name(const char *name, const char *field, cvr_err_t *err)
{
    size_t n = strlen(name);
    if (n < 1 || n >= CVR_FIELD_NAME_MAX)
        return cvr_err_set(err, CVR_EINVAL, field, "%s must be 1..%d characters of [A-Za-z0-9_.-]",
                           field, CVR_FIELD_NAME_MAX - 1);
    for (size_t i = 0; i < n; i++) {
        unsigned char c = (unsigned char)name[i];
        int ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
                 c == '_' || c == '.' || c == '-';
        if (!ok)
            return cvr_err_set(err, CVR_EINVAL, field,
                               "%s '%.31s' has a character outside [A-Za-z0-9_.-]", field, name);
    }
    return 0;
}

/* ===================================================================== */
/* Grid sources                                                          */
/* ===================================================================== */

static int parse_plot3d(const json_t *o, const char *prefix, cvr_grid_source_t *src, cvr_err_t *err)
{
    static const char *const keys[] = { "xyz", "q", "block", "iblank", NULL };
    char f[160];
    if (!json_is_object(o)) return wrong_type(prefix, o, "an object", err);
    int rc = check_keys(o, keys, prefix, err);
    if (rc) return rc;
    src->kind = CVR_GRIDSRC_PLOT3D;
    src->p3d = (cvr_plot3d_opts_t){ .block = 0, .iblank = CVR_IBLANK_HONOR };
    const json_t *v = json_object_get(o, "xyz");
    snprintf(f, sizeof f, "%s.xyz", prefix);
    if (!v) return cvr_err_set(err, CVR_EMISSING, f, "%s (the PLOT3D grid file) is required", f);
    if ((rc = get_string(v, f, sizeof src->xyz - 1, src->xyz, sizeof src->xyz, err))) return rc;
    if ((v = json_object_get(o, "q")) && !json_is_null(v)) {
        snprintf(f, sizeof f, "%s.q", prefix);
        if ((rc = get_string(v, f, sizeof src->q - 1, src->q, sizeof src->q, err))) return rc;
    }
    if ((v = json_object_get(o, "block"))) {
        long long b = 0;
        snprintf(f, sizeof f, "%s.block", prefix);
        if ((rc = get_int(v, f, 0, CVR_PLOT3D_MAX_BLOCKS - 1, &b, err))) return rc;
        src->p3d.block = (int)b;
    }
    if ((v = json_object_get(o, "iblank"))) {
        char s[16];
        snprintf(f, sizeof f, "%s.iblank", prefix);
        if ((rc = get_string(v, f, 15, s, sizeof s, err))) return rc;
        if (!strcmp(s, "honor")) src->p3d.iblank = CVR_IBLANK_HONOR;
        else if (!strcmp(s, "ignore")) src->p3d.iblank = CVR_IBLANK_IGNORE;
        else return cvr_err_set(err, CVR_EINVAL, f, "%s must be \"honor\" or \"ignore\"", f);
    }
    return 0;
}

static int parse_dims(const json_t *v, const char *field, int32_t dims[3], cvr_err_t *err)
{
    char f[200];
    if (!json_is_array(v)) return wrong_type(field, v, "an array of 3 integers", err);
    if (json_array_size(v) != 3)
        return cvr_err_set(err, CVR_EINVAL, field, "%s must have 3 integers [ni, nj, nk], not %zu",
                           field, json_array_size(v));
    for (int a = 0; a < 3; a++) {
        long long x = 0;
        snprintf(f, sizeof f, "%s[%d]", field, a);
        int rc = get_int(json_array_get(v, (size_t)a), f, 2, CVR_MAX_DIM, &x, err);
        if (rc) return rc;
        dims[a] = (int32_t)x;
    }
    return 0;
}

static int parse_generator(const json_t *o, const char *prefix, cvr_grid_source_t *src,
                           cvr_err_t *err)
{
    static const char *const keys[] = { "name", "dims", "amplitude", "seed", "hole", NULL };
    char f[160];
    if (!json_is_object(o)) return wrong_type(prefix, o, "an object", err);
    int rc = check_keys(o, keys, prefix, err);
    if (rc) return rc;
    src->kind = CVR_GRIDSRC_GENERATOR;
    cvr_gen_opts_init(&src->gen);
    const json_t *v = json_object_get(o, "name");
    snprintf(f, sizeof f, "%s.name", prefix);
    if (!v) return cvr_err_set(err, CVR_EMISSING, f, "%s (the generator) is required", f);
    if ((rc = get_string(v, f, sizeof src->gen_name - 1, src->gen_name, sizeof src->gen_name, err)))
        return rc;
    if ((v = json_object_get(o, "dims"))) {
        snprintf(f, sizeof f, "%s.dims", prefix);
        if ((rc = parse_dims(v, f, src->gen.dims, err))) return rc;
    }
    if ((v = json_object_get(o, "amplitude"))) {
        snprintf(f, sizeof f, "%s.amplitude", prefix);
        if ((rc = get_number(v, f, &src->gen.amplitude, err))) return rc;
    }
    if ((v = json_object_get(o, "seed"))) {
        long long s = 0;
        snprintf(f, sizeof f, "%s.seed", prefix);
        if ((rc = get_int(v, f, 0, UINT32_MAX, &s, err))) return rc;
        src->gen.seed = (uint32_t)s;
    }
    if ((v = json_object_get(o, "hole"))) {
        snprintf(f, sizeof f, "%s.hole", prefix);
        if ((rc = get_bool(v, f, &src->gen.hole, err))) return rc;
    }
    return 0;
}

/* Inline source object {"plot3d": {...}} or {"generator": {...}}. */
static int parse_inline_source(const json_t *o, const char *prefix, cvr_grid_source_t *src,
                               cvr_err_t *err)
{
    static const char *const keys[] = { "plot3d", "generator", NULL };
    char f[160];
    if (!json_is_object(o)) return wrong_type(prefix, o, "an object {\"plot3d\": ...} or {\"generator\": ...}", err);
    int rc = check_keys(o, keys, prefix, err);
    if (rc) return rc;
    const json_t *p = json_object_get(o, "plot3d"), *g = json_object_get(o, "generator");
    if (p && g)
        return cvr_err_set(err, CVR_EINVAL, prefix, "%s: give one of plot3d or generator, not both",
                           prefix);
    if (!p && !g)
        return cvr_err_set(err, CVR_EMISSING, prefix, "%s needs a plot3d or a generator member", prefix);
    snprintf(f, sizeof f, "%s%s%s", prefix, *prefix ? "." : "", p ? "plot3d" : "generator");
    return p ? parse_plot3d(p, f, src, err) : parse_generator(g, f, src, err);
}

static int parse_grid_source_obj(const json_t *root, cvr_grid_source_t *src, cvr_err_t *err)
{
    static const char *const keys[] = { "id", "plot3d", "generator", "dims", "fields", NULL };
    memset(src, 0, sizeof *src);
    int rc = check_keys(root, keys, "", err);
    if (rc) return rc;
    const json_t *id = json_object_get(root, "id");
    if (!id) return cvr_err_set(err, CVR_EMISSING, "id", "id (the new grid's name) is required");
    if ((rc = get_string(id, "id", CVR_ID_MAX, src->id, sizeof src->id, err))) return rc;
    if ((rc = cvr_request_check_id(src->id, "id", err))) return rc;
    const json_t *p = json_object_get(root, "plot3d"), *g = json_object_get(root, "generator"),
                 *d = json_object_get(root, "dims"), *fl = json_object_get(root, "fields");
    int n = !!p + !!g + !!d;
    if (fl && !d)
        return cvr_err_set(err, CVR_EINVAL, "fields", "fields is only allowed with dims (an empty grid)");
    if (n == 0)
        return cvr_err_set(err, CVR_EMISSING, "", "give one of plot3d, generator or dims (+ fields)");
    if (n > 1)
        return cvr_err_set(err, CVR_EINVAL, "", "give only one of plot3d, generator or dims");
    if (p) return parse_plot3d(p, "plot3d", src, err);
    if (g) return parse_generator(g, "generator", src, err);
    src->kind = CVR_GRIDSRC_EMPTY;
    if ((rc = parse_dims(d, "dims", src->dims, err))) return rc;
    if (fl) {
        if (!json_is_array(fl)) return wrong_type("fields", fl, "an array of field names", err);
        size_t nf = json_array_size(fl);
        if (nf > CVR_MAX_FIELDS)
            return cvr_err_set(err, CVR_ELIMIT, "fields",
                               "%zu fields exceeds the limit max_fields=%d", nf, CVR_MAX_FIELDS);
        for (size_t i = 0; i < nf; i++) {
            char f[32];
            snprintf(f, sizeof f, "fields[%zu]", i);
            if ((rc = get_string(json_array_get(fl, i), f, CVR_FIELD_NAME_MAX - 1, src->fields[i],
                                 CVR_FIELD_NAME_MAX, err)))
                return rc;
            if ((rc = cvr_request_check_field_name(src->fields[i], f, err))) return rc;
            for (size_t j = 0; j < i; j++)
                if (!strcmp(src->fields[i], src->fields[j]))
                    return cvr_err_set(err, CVR_EINVAL, f, "field name '%s' is given twice",
                                       src->fields[i]);
        }
        src->nfields = (int)nf;
    }
    return 0;
}

int cvr_grid_source_parse(const char *json, size_t len, cvr_grid_source_t *src, cvr_err_t *err)
{
    json_t *root;
    int rc = load_json(json, len, &root, err);
    if (rc) {
        memset(src, 0, sizeof *src);
        return rc;
    }
    rc = parse_grid_source_obj(root, src, err);
    json_decref(root);
    if (rc) memset(src, 0, sizeof *src);
    return rc;
}

/* ===================================================================== */
/* Camera (PROTOCOL §2)                                                  */
/* ===================================================================== */

static int parse_camera(const json_t *o, cvr_camera_req_t *c, cvr_err_t *err)
{
    static const char *const keys[] = { "position", "focal_point", "view_up", "view_angle",
                                        "parallel_projection", "parallel_scale", "azimuth",
                                        "elevation", "zoom", NULL };
    if (!json_is_object(o)) return wrong_type("camera", o, "an object", err);
    int rc = check_keys(o, keys, "camera", err);
    if (rc) return rc;
    c->given = 1;
    const json_t *v;
    if ((v = json_object_get(o, "position"))) {
        if ((rc = get_vec(v, "camera.position", 3, c->position, err))) return rc;
        c->has_position = 1;
    }
    if ((v = json_object_get(o, "focal_point"))) {
        if ((rc = get_vec(v, "camera.focal_point", 3, c->focal_point, err))) return rc;
        c->has_focal_point = 1;
    }
    if ((v = json_object_get(o, "view_up"))) {
        if ((rc = get_vec(v, "camera.view_up", 3, c->view_up, err))) return rc;
        c->has_view_up = 1;
    }
    if ((v = json_object_get(o, "view_angle"))) {
        if ((rc = get_number(v, "camera.view_angle", &c->view_angle, err))) return rc;
        if (!(c->view_angle > 0 && c->view_angle < 180))
            return cvr_err_set(err, CVR_ECAMERA, "camera.view_angle",
                               "view_angle %g is outside (0, 180) degrees", c->view_angle);
        c->has_view_angle = 1;
    }
    if ((v = json_object_get(o, "parallel_projection"))) {
        if ((rc = get_bool(v, "camera.parallel_projection", &c->parallel, err))) return rc;
        c->has_parallel = 1;
    }
    if ((v = json_object_get(o, "parallel_scale"))) {
        if ((rc = get_number(v, "camera.parallel_scale", &c->parallel_scale, err))) return rc;
        if (!(c->parallel_scale > 0))
            return cvr_err_set(err, CVR_ECAMERA, "camera.parallel_scale",
                               "parallel_scale %g must be > 0", c->parallel_scale);
        c->has_parallel_scale = 1;
    }
    if ((v = json_object_get(o, "azimuth"))) {
        if ((rc = get_number(v, "camera.azimuth", &c->azimuth, err))) return rc;
        c->has_azimuth = 1;
    }
    if ((v = json_object_get(o, "elevation"))) {
        if ((rc = get_number(v, "camera.elevation", &c->elevation, err))) return rc;
        c->has_elevation = 1;
    }
    if ((v = json_object_get(o, "zoom"))) {
        if ((rc = get_number(v, "camera.zoom", &c->zoom, err))) return rc;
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
        int rc = get_number(json_array_get(v, i), f, &p[i], err);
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
        if (!json_is_string(cs)) return wrong_type("transfer_function.preset.ColorSpace", cs, "a string", err);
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
    if (!json_is_object(o)) return wrong_type("transfer_function", o, "an object", err);
    int rc = check_keys(o, keys, "transfer_function", err);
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
            return wrong_type("transfer_function.preset", preset,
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
        if ((rc = get_vec(range, "transfer_function.range", 2, r, err))) return rc;
        if (!(r[0] < r[1]))
            return cvr_err_set(err, CVR_ETF, "transfer_function.range",
                               "transfer_function.range [%g, %g] must have lo < hi", r[0], r[1]);
        tf->has_range = 1;
        tf->range[0] = r[0];
        tf->range[1] = r[1];
    }
    if (ud) {
        double u;
        if ((rc = get_number(ud, "transfer_function.unit_distance", &u, err))) return rc;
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

/* Base64 (RFC 4648, standard alphabet, '=' padding optional) of
 * little-endian float32, the compact form of a float array: a 40k-vertex
 * frame is 655 KB of base64 instead of 1.2 MB of decimal numbers, and it
 * decodes in about a millisecond where jansson needs 20-40 ms to build
 * 123k number nodes (measured; see proto/API.md).  Returns 0 and *out. */
static int decode_base64_floats(const char *s, size_t len, const char *field, float **out,
                                int64_t *count, cvr_err_t *err)
{
    static signed char map[256];
    static const char *alpha = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    if (!map[0]) { /* benign race: every thread writes the same bytes */
        memset(map, -1, sizeof map);
        for (int i = 0; i < 64; i++) map[(unsigned char)alpha[i]] = (signed char)i;
    }
    while (len > 0 && s[len - 1] == '=') len--;
    if (len % 4 == 1)
        return cvr_err_set(err, CVR_EINVAL, field, "%s is not valid base64 (length)", field);
    size_t nbytes = len / 4 * 3 + (len % 4 ? len % 4 - 1 : 0);
    uint8_t *b = malloc(nbytes ? nbytes : 1);
    if (!b) return cvr_err_set(err, CVR_ENOMEM, field, "out of memory");
    size_t o = 0;
    uint32_t acc = 0;
    int bits = 0;
    for (size_t i = 0; i < len; i++) {
        int d = map[(unsigned char)s[i]];
        if (CVR_UNLIKELY(d < 0)) {
            free(b);
            return cvr_err_set(err, CVR_EINVAL, field, "%s is not valid base64 (character %zu)", field, i);
        }
        acc = acc << 6 | (uint32_t)d;
        bits += 6;
        if (bits >= 8) {
            bits -= 8;
            b[o++] = (uint8_t)(acc >> bits);
        }
    }
    if (nbytes % 4) {
        free(b);
        return cvr_err_set(err, CVR_ESIZE, field, "%s: %zu bytes is not a whole number of float32",
                           field, nbytes);
    }
    float *a = (float *)(void *)b;   /* malloc'ed: aligned; the host is little-endian (api.c) */
    int64_t n = (int64_t)(nbytes / 4);
    for (int64_t i = 0; i < n; i++)
        if (CVR_UNLIKELY(!isfinite(a[i]))) {
            char f[80];
            snprintf(f, sizeof f, "%s[%lld]", field, (long long)i);
            free(b);
            return cvr_err_set(err, CVR_ENONFINITE, f, "%s is not finite (NaN or Inf)", f);
        }
    *out = a;
    *count = n;
    return 0;
}

/* A JSON array of finite numbers as float32 (malloc'ed into *out), or a
 * base64 string of float32 (above).  A value that is finite as a double
 * but overflows float32 is non-finite. */
static int parse_float_array(const json_t *v, const char *field, float **out, int64_t *count,
                             cvr_err_t *err)
{
    if (json_is_string(v))
        return decode_base64_floats(json_string_value(v), json_string_length(v), field, out, count, err);
    if (!json_is_array(v)) return wrong_type(field, v, "an array of numbers (or a base64 string of float32)", err);
    size_t n = json_array_size(v);
    float *a = malloc((n ? n : 1) * sizeof *a);
    if (!a) return cvr_err_set(err, CVR_ENOMEM, field, "cannot allocate %zu numbers", n);
    for (size_t i = 0; i < n; i++) {
        const json_t *e = json_array_get(v, i);
        double d;
        if (CVR_LIKELY(json_is_real(e))) d = json_real_value(e);
        else if (json_is_integer(e)) d = (double)json_integer_value(e);
        else {
            char f[80];
            snprintf(f, sizeof f, "%s[%zu]", field, i);
            free(a);
            return wrong_type(f, e, "a number", err);
        }
        if (CVR_UNLIKELY(!(fabs(d) <= FLT_MAX))) {
            char f[80];
            snprintf(f, sizeof f, "%s[%zu]", field, i);
            free(a);
            return cvr_err_set(err, CVR_ENONFINITE, f, "%s = %g is not a finite float32", f, d);
        }
        a[i] = (float)d;
    }
    *out = a;
    *count = (int64_t)n;
    return 0;
}

/* Inline vertices: 3N numbers. */
static int parse_vertices(const json_t *v, cvr_render_request_t *r, cvr_err_t *err)
{
    if (json_is_array(v) && (json_array_size(v) == 0 || json_array_size(v) % 3))
        return cvr_err_set(err, CVR_ESIZE, "vertices",
                           "vertices must hold 3 numbers per vertex; %zu is not a multiple of 3",
                           json_array_size(v));
    int rc = parse_float_array(v, "vertices", &r->vertices, &r->n_vertex_floats, err);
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
    int rc = load_json(json, len, &root, err);
    if (rc) return rc;
    const char *const keys[] = { key, NULL };
    if (!(rc = check_keys(root, keys, "", err))) {
        const json_t *v = json_object_get(root, key);
        if (!v) rc = cvr_err_set(err, CVR_EMISSING, key, "the body needs {\"%s\": [...]}", key);
        else rc = parse_float_array(v, key, out, count, err);
    }
    json_decref(root);
    return rc;
}

void cvr_request_init(cvr_render_request_t *r)
{
    memset(r, 0, sizeof *r);
    r->width = r->height = 512;
    r->early_termination = 0.99;
    r->png_compression = 1;
    r->tile_size = 32;
}

/* Image side: 1..8192; above is the protocol's limit, named as such. */
static int get_side(const json_t *v, const char *field, int *out, cvr_err_t *err)
{
    if (!json_is_integer(v)) return wrong_type(field, v, "an integer", err);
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

static int parse_request_obj(const json_t *root, cvr_req_mode_t mode, cvr_render_request_t *r,
                             cvr_err_t *err)
{
    static const char *const keys[] = { "grid", "field", "width", "height", "camera",
                                        "transfer_function", "background", "early_termination",
                                        "sample_distance", "vertices", "png_compression",
                                        "tile_size", NULL };
    int rc = check_keys(root, keys, "", err);
    if (rc) return rc;
    r->tf = malloc(sizeof *r->tf);
    if (!r->tf) return cvr_err_set(err, CVR_ENOMEM, "", "cannot allocate the transfer function");
    cvr_tf_init(r->tf);

    const json_t *v = json_object_get(root, "grid");
    switch (mode) {
    case CVR_REQ_BY_ID:
        if (!v) return cvr_err_set(err, CVR_EMISSING, "grid", "grid (a grid id) is required");
        if (!json_is_string(v)) return wrong_type("grid", v, "a grid id string", err);
        if ((rc = get_string(v, "grid", CVR_ID_MAX, r->grid.id, sizeof r->grid.id, err))) return rc;
        if ((rc = cvr_request_check_id(r->grid.id, "grid", err))) return rc;
        r->grid.kind = CVR_GRIDSRC_ID;
        break;
    case CVR_REQ_INLINE:
        if (!v) return cvr_err_set(err, CVR_EMISSING, "grid", "grid (an inline plot3d or generator source) is required");
        if ((rc = parse_inline_source(v, "grid", &r->grid, err))) return rc;
        break;
    case CVR_REQ_NO_GRID:
        if (v)
            return cvr_err_set(err, CVR_EUNKNOWN, "grid",
                               "grid is given by the URL here; remove the grid member");
        break;
    }
    if ((v = json_object_get(root, "field"))) {
        if ((rc = get_string(v, "field", CVR_FIELD_NAME_MAX - 1, r->field, sizeof r->field, err)))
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
        if (json_is_array(v) && json_array_size(v) == 3) rc = get_vec(v, "background", 3, b, err);
        else rc = get_vec(v, "background", 4, b, err);
        if (rc) return rc;
        for (int i = 0; i < 4; i++) {
            if (b[i] < 0 || b[i] > 1)
                return cvr_err_set(err, CVR_EINVAL, "background",
                                   "background[%d] = %g is outside [0, 1]", i, b[i]);
            r->background[i] = (float)b[i];
        }
    }
    if ((v = json_object_get(root, "early_termination"))) {
        if ((rc = get_number(v, "early_termination", &r->early_termination, err))) return rc;
        if (!(r->early_termination > 0 && r->early_termination <= 1))
            return cvr_err_set(err, CVR_EINVAL, "early_termination",
                               "early_termination %g is outside (0, 1]", r->early_termination);
    }
    if ((v = json_object_get(root, "sample_distance")) && !json_is_null(v)) {
        if ((rc = get_number(v, "sample_distance", &r->sample_distance, err))) return rc;
        if (!(r->sample_distance > 0))
            return cvr_err_set(err, CVR_EINVAL, "sample_distance",
                               "sample_distance %g must be > 0 (or null)", r->sample_distance);
    }
    if ((v = json_object_get(root, "png_compression"))) {
        if ((rc = get_int(v, "png_compression", 0, 9, &x, err))) return rc;
        r->png_compression = (int)x;
    }
    if ((v = json_object_get(root, "tile_size"))) {
        if ((rc = get_int(v, "tile_size", 4, 512, &x, err))) return rc;
        r->tile_size = (int)x;
    }
    if ((v = json_object_get(root, "vertices"))) {
        if ((rc = parse_vertices(v, r, err))) return rc;
    }
    return 0;
}

int cvr_request_parse_value(const struct json_t *root, cvr_req_mode_t mode,
                            cvr_render_request_t *out, cvr_err_t *err)
{
    cvr_request_init(out);
    if (!json_is_object(root)) {
        int rc = wrong_type("request", root, "a JSON object", err);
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
    int rc = load_json(json, len, &root, err);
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
    cvr_request_init(r);
}

/* ===================================================================== */
/* Resolution against a grid                                             */
/* ===================================================================== */

int cvr_request_resolve(cvr_render_request_t *r, const cvr_grid_t *g, cvr_render_opts_t *opts,
                        cvr_err_t *err)
{
    int field = 0, rc;
    if (g->nfields == 0)
        return cvr_err_set(err, CVR_ENOTFOUND, "field",
                           "the grid has no fields to render (load it with a Q file or PUT a field)");
    if (r->field[0]) {
        field = cvr_grid_find_field(g, r->field);
        if (field < 0) {
            char list[256] = "";
            for (int f = 0; f < g->nfields; f++) {
                size_t l = strlen(list);
                snprintf(list + l, sizeof list - l, "%s%s", l ? ", " : "", g->fields[f].name);
            }
            return cvr_err_set(err, CVR_ENOTFOUND, "field", "unknown field '%s' (the grid has: %s)",
                               r->field, list);
        }
    }
    if (r->vertices && r->n_vertex_floats != 3 * g->n_vertices)
        return cvr_err_set(err, CVR_ESIZE, "vertices",
                           "vertices has %lld numbers; the grid needs 3 x %lld = %lld",
                           (long long)r->n_vertex_floats, (long long)g->n_vertices,
                           (long long)(3 * g->n_vertices));

    cvr_render_opts_t o;
    cvr_render_opts_init(&o);
    o.width = r->width;
    o.height = r->height;
    o.field = field;
    memcpy(o.background, r->background, sizeof o.background);
    o.early_termination = r->early_termination;
    o.sample_distance = r->sample_distance;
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
        cvr_camera_reset(cam, g->bounds, (double)r->width / r->height);
        if (c->has_parallel_scale) cam->parallel_scale = c->parallel_scale;
    }
    if (c->has_azimuth) cvr_camera_azimuth(cam, c->azimuth);
    if (c->has_elevation) cvr_camera_elevation(cam, c->elevation);
    if (c->has_zoom) cvr_camera_zoom(cam, c->zoom);
    if ((rc = cvr_camera_check(cam, err))) return rc;

    /* The table depends only on the TF and the field range: a resolve
     * after new vertices (same fields) reuses it. */
    const float *fr = g->fields[field].range;
    if (!(r->tf_compiled && r->tf_range[0] == fr[0] && r->tf_range[1] == fr[1])) {
        r->tf_compiled = 0;
        if ((rc = cvr_tf_compile(r->tf, fr, err))) {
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

/* ===================================================================== */
/* Loading inline sources                                                */
/* ===================================================================== */

/* Lexically normalise an absolute path ("." and ".." segments, repeated
 * slashes) into out; used only to decide 403 vs 404 for a path that does
 * not exist, so an outside path never reveals whether it exists. */
static void lexical_normalize(const char *in, char *out, size_t outsz)
{
    char tmp[PATH_MAX * 2];
    size_t o = 0;
    snprintf(tmp, sizeof tmp, "%s", in);
    out[0] = '\0';
    for (char *save = NULL, *seg = strtok_r(tmp, "/", &save); seg; seg = strtok_r(NULL, "/", &save)) {
        if (!strcmp(seg, ".")) continue;
        if (!strcmp(seg, "..")) {
            while (o > 0 && out[o - 1] != '/') o--;
            if (o > 0) o--;
            out[o] = '\0';
            continue;
        }
        int n = snprintf(out + o, outsz - o, "/%s", seg);
        if (n < 0 || (size_t)n >= outsz - o) break;
        o += (size_t)n;
    }
    if (o == 0) snprintf(out, outsz, "/");
}

static int inside(const char *path, const char *base)
{
    size_t n = strlen(base);
    if (n == 1 && base[0] == '/') return 1;
    return !strncmp(path, base, n) && (path[n] == '\0' || path[n] == '/');
}

/* Resolve `rel` against base_dir into out (a real path).  With confine, a
 * path leaving base_dir (lexically or through a symlink) is CVR_EFORBIDDEN. */
static int resolve_path(const char *base_dir, const char *rel, int confine, const char *field,
                        char *out, cvr_err_t *err)
{
    char base[PATH_MAX], joined[PATH_MAX * 2];
    if (!realpath(base_dir ? base_dir : ".", base))
        return cvr_err_set(err, CVR_EIO, field, "data directory '%s' is not accessible: %s",
                           base_dir ? base_dir : ".", strerror(errno));
    if (rel[0] == '/') snprintf(joined, sizeof joined, "%s", rel);
    else snprintf(joined, sizeof joined, "%s/%s", base, rel);
    if (!realpath(joined, out)) {
        int e = errno;
        char norm[PATH_MAX * 2];
        lexical_normalize(joined, norm, sizeof norm);
        if (confine && !inside(norm, base))
            return cvr_err_set(err, CVR_EFORBIDDEN, field, "%s '%s' is outside the data directory",
                               field, rel);
        if (e == ENOENT || e == ENOTDIR)
            return cvr_err_set(err, CVR_ENOTFOUND, field, "%s '%s' does not exist", field, rel);
        return cvr_err_set(err, CVR_EIO, field, "%s '%s': %s", field, rel, strerror(e));
    }
    if (confine && !inside(out, base))
        return cvr_err_set(err, CVR_EFORBIDDEN, field,
                           "%s '%s' resolves outside the data directory", field, rel);
    struct stat st;
    if (stat(out, &st) != 0 || !S_ISREG(st.st_mode))
        return cvr_err_set(err, CVR_EINVAL, field, "%s '%s' is not a regular file", field, rel);
    return 0;
}

int cvr_grid_source_load(const cvr_grid_source_t *src, const char *base_dir, int confine,
                         int64_t max_vertices, cvr_grid_t **out, cvr_err_t *err)
{
    if (max_vertices <= 0) max_vertices = CVR_DEFAULT_MAX_VERTICES;
    switch (src->kind) {
    case CVR_GRIDSRC_PLOT3D: {
        char xyz[PATH_MAX], q[PATH_MAX];
        int rc = resolve_path(base_dir, src->xyz, confine, "plot3d.xyz", xyz, err);
        if (rc) return rc;
        if (src->q[0] && (rc = resolve_path(base_dir, src->q, confine, "plot3d.q", q, err))) return rc;
        if (!cvr_plot3d_load)
            return cvr_err_set(err, CVR_EINTERNAL, "plot3d", "this cvrd was built without the PLOT3D reader");
        cvr_plot3d_opts_t o = src->p3d;
        o.max_vertices = max_vertices;
        return cvr_plot3d_load(xyz, src->q[0] ? q : NULL, &o, out, err);
    }
    case CVR_GRIDSRC_GENERATOR: {
        int count;
        const cvr_gen_info_t *gi = cvr_gen_list(&count), *info = NULL;
        for (int i = 0; i < count; i++)
            if (!strcmp(gi[i].name, src->gen_name)) info = &gi[i];
        if (!info) {
            char list[256] = "";
            for (int i = 0; i < count; i++) {
                size_t l = strlen(list);
                snprintf(list + l, sizeof list - l, "%s%s", l ? ", " : "", gi[i].name);
            }
            return cvr_err_set(err, CVR_ENOTFOUND, "generator.name",
                               "unknown generator '%s' (known: %s)", src->gen_name, list);
        }
        int64_t d[3];
        for (int a = 0; a < 3; a++) d[a] = src->gen.dims[a] > 0 ? src->gen.dims[a] : info->default_dims[a];
        int rc = cvr_grid_check_dims(d, max_vertices, "generator.dims", err);
        if (rc) return rc;
        return cvr_generate(src->gen_name, &src->gen, out, err);
    }
    case CVR_GRIDSRC_EMPTY: {
        int64_t d[3] = { src->dims[0], src->dims[1], src->dims[2] };
        int rc = cvr_grid_check_dims(d, max_vertices, "dims", err);
        if (rc) return rc;
        const char *names[CVR_MAX_FIELDS];
        for (int f = 0; f < src->nfields; f++) names[f] = src->fields[f];
        if ((rc = cvr_grid_create(src->dims, src->nfields, names, 0, out, err))) return rc;
        cvr_grid_update_bounds(*out);
        cvr_grid_update_ranges(*out);
        return 0;
    }
    default:
        return cvr_err_set(err, CVR_EINVAL, "grid", "not an inline grid source");
    }
}
