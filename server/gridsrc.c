/* gridsrc.c - grid sources (gridsrc.h): JSON -> cvr_grid_source_t, then
 * the PLOT3D reader, a generator, or an empty grid.  Strict like the render
 * request: unknown keys are CVR_EUNKNOWN and err->field names the member
 * ("grid.plot3d.xyz", "fields[2]").
 */
#include "gridsrc.h"

#include <limits.h>
#include <stdio.h>
#include <string.h>

#include "confine.h"
#include "ident.h"
#include "jsonval.h"

/* ===================================================================== */
/* Parsing                                                               */
/* ===================================================================== */

static int parse_plot3d(const json_t *o, const char *prefix, cvr_grid_source_t *src, cvr_err_t *err)
{
    static const char *const keys[] = { "xyz", "q", "block", "iblank", NULL };
    char f[160];
    if (!json_is_object(o)) return cvr_json_wrong_type(prefix, o, "an object", err);
    int rc = cvr_json_check_keys(o, keys, prefix, err);
    if (rc) return rc;
    src->kind = CVR_GRIDSRC_PLOT3D;
    src->p3d = (cvr_plot3d_opts_t){ .block = 0, .iblank = CVR_IBLANK_HONOR };
    const json_t *v = json_object_get(o, "xyz");
    snprintf(f, sizeof f, "%s.xyz", prefix);
    if (!v) return cvr_err_set(err, CVR_EMISSING, f, "%s (the PLOT3D grid file) is required", f);
    if ((rc = cvr_json_string(v, f, sizeof src->xyz - 1, src->xyz, sizeof src->xyz, err))) return rc;
    if ((v = json_object_get(o, "q")) && !json_is_null(v)) {
        snprintf(f, sizeof f, "%s.q", prefix);
        if ((rc = cvr_json_string(v, f, sizeof src->q - 1, src->q, sizeof src->q, err))) return rc;
    }
    if ((v = json_object_get(o, "block"))) {
        long long b = 0;
        snprintf(f, sizeof f, "%s.block", prefix);
        if ((rc = cvr_json_int(v, f, 0, CVR_PLOT3D_MAX_BLOCKS - 1, &b, err))) return rc;
        src->p3d.block = (int)b;
    }
    if ((v = json_object_get(o, "iblank"))) {
        char s[16];
        snprintf(f, sizeof f, "%s.iblank", prefix);
        if ((rc = cvr_json_string(v, f, 15, s, sizeof s, err))) return rc;
        if (!strcmp(s, "honor")) src->p3d.iblank = CVR_IBLANK_HONOR;
        else if (!strcmp(s, "ignore")) src->p3d.iblank = CVR_IBLANK_IGNORE;
        else return cvr_err_set(err, CVR_EINVAL, f, "%s must be \"honor\" or \"ignore\"", f);
    }
    return 0;
}

static int parse_dims(const json_t *v, const char *field, int32_t dims[3], cvr_err_t *err)
{
    char f[200];
    if (!json_is_array(v)) return cvr_json_wrong_type(field, v, "an array of 3 integers", err);
    if (json_array_size(v) != 3)
        return cvr_err_set(err, CVR_EINVAL, field, "%s must have 3 integers [ni, nj, nk], not %zu",
                           field, json_array_size(v));
    for (int a = 0; a < 3; a++) {
        long long x = 0;
        snprintf(f, sizeof f, "%s[%d]", field, a);
        int rc = cvr_json_int(json_array_get(v, (size_t)a), f, CVR_MIN_DIM, CVR_MAX_DIM, &x, err);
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
    if (!json_is_object(o)) return cvr_json_wrong_type(prefix, o, "an object", err);
    int rc = cvr_json_check_keys(o, keys, prefix, err);
    if (rc) return rc;
    src->kind = CVR_GRIDSRC_GENERATOR;
    cvr_gen_opts_init(&src->gen);
    const json_t *v = json_object_get(o, "name");
    snprintf(f, sizeof f, "%s.name", prefix);
    if (!v) return cvr_err_set(err, CVR_EMISSING, f, "%s (the generator) is required", f);
    if ((rc = cvr_json_string(v, f, sizeof src->gen_name - 1, src->gen_name, sizeof src->gen_name, err)))
        return rc;
    if ((v = json_object_get(o, "dims"))) {
        snprintf(f, sizeof f, "%s.dims", prefix);
        if ((rc = parse_dims(v, f, src->gen.dims, err))) return rc;
    }
    if ((v = json_object_get(o, "amplitude"))) {
        snprintf(f, sizeof f, "%s.amplitude", prefix);
        if ((rc = cvr_json_number(v, f, &src->gen.amplitude, err))) return rc;
    }
    if ((v = json_object_get(o, "seed"))) {
        long long s = 0;
        snprintf(f, sizeof f, "%s.seed", prefix);
        if ((rc = cvr_json_int(v, f, 0, UINT32_MAX, &s, err))) return rc;
        src->gen.seed = (uint32_t)s;
    }
    if ((v = json_object_get(o, "hole"))) {
        snprintf(f, sizeof f, "%s.hole", prefix);
        if ((rc = cvr_json_bool(v, f, &src->gen.hole, err))) return rc;
    }
    return 0;
}

int cvr_grid_source_parse_inline(const json_t *o, const char *prefix, cvr_grid_source_t *src,
                                 cvr_err_t *err)
{
    static const char *const keys[] = { "plot3d", "generator", NULL };
    char f[160];
    if (!json_is_object(o)) return cvr_json_wrong_type(prefix, o, "an object {\"plot3d\": ...} or {\"generator\": ...}", err);
    int rc = cvr_json_check_keys(o, keys, prefix, err);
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
    int rc = cvr_json_check_keys(root, keys, "", err);
    if (rc) return rc;
    const json_t *id = json_object_get(root, "id");
    if (!id) return cvr_err_set(err, CVR_EMISSING, "id", "id (the new grid's name) is required");
    if ((rc = cvr_json_string(id, "id", CVR_ID_MAX, src->id, sizeof src->id, err))) return rc;
    if ((rc = cvr_check_id(src->id, "id", err))) return rc;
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
        if (!json_is_array(fl)) return cvr_json_wrong_type("fields", fl, "an array of field names", err);
        size_t nf = json_array_size(fl);
        if (nf > CVR_MAX_FIELDS)
            return cvr_err_set(err, CVR_ELIMIT, "fields",
                               "%zu fields exceeds the limit max_fields=%d", nf, CVR_MAX_FIELDS);
        for (size_t i = 0; i < nf; i++) {
            char f[32];
            snprintf(f, sizeof f, "fields[%zu]", i);
            if ((rc = cvr_json_string(json_array_get(fl, i), f, CVR_FIELD_NAME_MAX - 1, src->fields[i],
                                 CVR_FIELD_NAME_MAX, err)))
                return rc;
            if ((rc = cvr_check_field_name(src->fields[i], f, err))) return rc;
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
    int rc = cvr_json_load(json, len, &root, err);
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
/* Loading                                                               */
/* ===================================================================== */

int cvr_grid_source_load(const cvr_grid_source_t *src, const char *base_dir, int confine,
                         int64_t max_vertices, cvr_grid_t **out, cvr_err_t *err)
{
    if (max_vertices <= 0) max_vertices = CVR_DEFAULT_MAX_VERTICES;
    switch (src->kind) {
    case CVR_GRIDSRC_PLOT3D: {
        char xyz[PATH_MAX], q[PATH_MAX];
        int rc = cvr_confine_path(base_dir, src->xyz, confine, "plot3d.xyz", xyz, err);
        if (rc) return rc;
        if (src->q[0] && (rc = cvr_confine_path(base_dir, src->q, confine, "plot3d.q", q, err))) return rc;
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
