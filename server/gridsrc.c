/* gridsrc.c - grid sources (gridsrc.h): JSON -> cvr_grid_source_t, then
 * the PLOT3D reader, a generator, an empty grid, or a list of these, into a
 * set of blocks.  Strict like the render request: unknown keys are
 * CVR_EUNKNOWN and err->field names the member ("grid.plot3d.xyz",
 * "fields[2]", "blocks[1].generator.dims").
 */
#include "gridsrc.h"

#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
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
    src->p3d = (cvr_plot3d_opts_t){ .block = CVR_PLOT3D_ALL_BLOCKS, .iblank = CVR_IBLANK_HONOR };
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
    static const char *const keys[] = { "name", "dims", "amplitude", "seed", "hole", "blocks", NULL };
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
    if ((v = json_object_get(o, "blocks"))) {   /* [bi, bj, bk]: the split (gen.h) */
        snprintf(f, sizeof f, "%s.blocks", prefix);
        if (!json_is_array(v)) return cvr_json_wrong_type(f, v, "an array of 3 integers", err);
        if (json_array_size(v) != 3)
            return cvr_err_set(err, CVR_EINVAL, f, "%s must have 3 integers [bi, bj, bk], not %zu", f,
                               json_array_size(v));
        for (int a = 0; a < 3; a++) {
            long long x = 0;
            char fa[176];
            snprintf(fa, sizeof fa, "%s[%d]", f, a);
            if ((rc = cvr_json_int(json_array_get(v, (size_t)a), fa, 1, CVR_MAX_BLOCKS, &x, err))) return rc;
            src->gen.blocks[a] = (int32_t)x;
        }
    }
    return 0;
}

/* The field names of an empty grid ("fields" at `path`). */
static int parse_fields(const json_t *fl, const char *path, cvr_grid_source_t *src, cvr_err_t *err)
{
    if (!json_is_array(fl)) return cvr_json_wrong_type(path, fl, "an array of field names", err);
    size_t nf = json_array_size(fl);
    if (nf > CVR_MAX_FIELDS)
        return cvr_err_set(err, CVR_ELIMIT, path, "%zu fields exceeds the limit max_fields=%d", nf,
                           CVR_MAX_FIELDS);
    for (size_t i = 0; i < nf; i++) {
        char f[96];
        snprintf(f, sizeof f, "%s[%zu]", path, i);
        int rc = cvr_json_string(json_array_get(fl, i), f, CVR_FIELD_NAME_MAX - 1, src->fields[i],
                                 CVR_FIELD_NAME_MAX, err);
        if (rc || (rc = cvr_check_field_name(src->fields[i], f, err))) return rc;
        for (size_t j = 0; j < i; j++)
            if (!strcmp(src->fields[i], src->fields[j]))
                return cvr_err_set(err, CVR_EINVAL, f, "field name '%s' is given twice", src->fields[i]);
    }
    src->nfields = (int)nf;
    return 0;
}

static int parse_members(const json_t *o, const char *at, int top, cvr_grid_source_t *src, cvr_err_t *err);

/* "blocks": [SOURCE, ...] at path `at` + "blocks". */
static int parse_blocks(const json_t *v, const char *at, cvr_grid_source_t *src, cvr_err_t *err)
{
    char f[64];
    snprintf(f, sizeof f, "%sblocks", at);
    if (*at)   /* one level: a part is a source of blocks, not a list of them */
        return cvr_err_set(err, CVR_EINVAL, f, "%s: a block source cannot hold blocks of its own", f);
    if (!json_is_array(v))
        return cvr_json_wrong_type(f, v, "an array of sources ({\"plot3d\"}, {\"generator\"}, {\"dims\"})", err);
    size_t n = json_array_size(v);
    if (n < 1 || n > CVR_MAX_BLOCKS)
        return cvr_err_set(err, n ? CVR_ELIMIT : CVR_EINVAL, f,
                           n ? "%s: %zu sources exceeds the limit max_blocks=%d" : "%s is empty%.0zu%.0d", f, n,
                           CVR_MAX_BLOCKS);
    src->kind = CVR_GRIDSRC_BLOCKS;
    src->parts = calloc(n, sizeof *src->parts);
    if (!src->parts) return cvr_err_set(err, CVR_ENOMEM, f, "out of memory");
    src->nparts = (int)n;
    for (size_t i = 0; i < n; i++) {
        cvr_grid_source_t *p = &src->parts[i];
        snprintf(p->at, sizeof p->at, "blocks[%zu].", i);
        const json_t *o = json_array_get(v, i);
        if (!json_is_object(o)) {
            char fi[64];
            snprintf(fi, sizeof fi, "blocks[%zu]", i);
            return cvr_json_wrong_type(fi, o, "an object {\"plot3d\"}, {\"generator\"} or {\"dims\"}", err);
        }
        int rc = parse_members(o, p->at, 0, p, err);
        if (rc) return rc;
    }
    return 0;
}

/* The members of a source at member path prefix `at` ("" or "blocks[2]."):
 * exactly one of plot3d, generator, blocks, or dims with optional fields;
 * nothing else but, at the top (POST /v1/grids), the id (read by the
 * caller). */
static int parse_members(const json_t *o, const char *at, int top, cvr_grid_source_t *src, cvr_err_t *err)
{
    static const char *const top_keys[] = { "id", "plot3d", "generator", "blocks", "dims", "fields", NULL };
    const char *const *keys = top ? top_keys : top_keys + 1;
    char f[64], pre[32];
    snprintf(pre, sizeof pre, "%.*s", (int)(strlen(at) ? strlen(at) - 1 : 0), at);   /* "blocks[2]" */
    int rc = cvr_json_check_keys(o, keys, pre, err);
    if (rc) return rc;
    const json_t *p = json_object_get(o, "plot3d"), *g = json_object_get(o, "generator"),
                 *b = json_object_get(o, "blocks"), *d = json_object_get(o, "dims"),
                 *fl = json_object_get(o, "fields");
    int n = !!p + !!g + !!b + !!d;
    if (fl && !d) {
        snprintf(f, sizeof f, "%sfields", at);
        return cvr_err_set(err, CVR_EINVAL, f, "%s is only allowed with dims (an empty grid)", f);
    }
    if (n != 1)
        return cvr_err_set(err, n ? CVR_EINVAL : CVR_EMISSING, pre,
                           n ? "%s%sgive only one of plot3d, generator, blocks or dims"
                             : "%s%sgive one of plot3d, generator, blocks or dims (+ fields)",
                           pre, *pre ? ": " : "");
    if (p) {
        snprintf(f, sizeof f, "%splot3d", at);
        return parse_plot3d(p, f, src, err);
    }
    if (g) {
        snprintf(f, sizeof f, "%sgenerator", at);
        return parse_generator(g, f, src, err);
    }
    if (b) return parse_blocks(b, at, src, err);
    src->kind = CVR_GRIDSRC_EMPTY;
    snprintf(f, sizeof f, "%sdims", at);
    if ((rc = parse_dims(d, f, src->dims, err))) return rc;
    snprintf(f, sizeof f, "%sfields", at);
    return fl ? parse_fields(fl, f, src, err) : 0;
}

int cvr_grid_source_parse_inline(const json_t *o, const char *prefix, cvr_grid_source_t *src,
                                 cvr_err_t *err)
{
    static const char *const keys[] = { "plot3d", "generator", "blocks", NULL };
    char f[160];
    if (!json_is_object(o))
        return cvr_json_wrong_type(prefix, o, "an object {\"plot3d\": ...}, {\"generator\": ...} or {\"blocks\": [...]}",
                                   err);
    int rc = cvr_json_check_keys(o, keys, prefix, err);
    if (rc) return rc;
    const json_t *p = json_object_get(o, "plot3d"), *g = json_object_get(o, "generator"),
                 *b = json_object_get(o, "blocks");
    if (!!p + !!g + !!b > 1)
        return cvr_err_set(err, CVR_EINVAL, prefix, "%s: give one of plot3d, generator or blocks", prefix);
    if (!p && !g && !b)
        return cvr_err_set(err, CVR_EMISSING, prefix, "%s needs a plot3d, generator or blocks member", prefix);
    if (b) return parse_blocks(b, "", src, err);
    snprintf(f, sizeof f, "%s%s%s", prefix, *prefix ? "." : "", p ? "plot3d" : "generator");
    return p ? parse_plot3d(p, f, src, err) : parse_generator(g, f, src, err);
}

static int parse_grid_source_obj(const json_t *root, cvr_grid_source_t *src, cvr_err_t *err)
{
    const json_t *id = json_object_get(root, "id");
    if (!id) return cvr_err_set(err, CVR_EMISSING, "id", "id (the new grid's name) is required");
    int rc = cvr_json_string(id, "id", CVR_ID_MAX, src->id, sizeof src->id, err);
    if (rc || (rc = cvr_check_id(src->id, "id", err))) return rc;
    return parse_members(root, "", 1, src, err);
}

int cvr_grid_source_parse(const char *json, size_t len, cvr_grid_source_t *src, cvr_err_t *err)
{
    json_t *root;
    memset(src, 0, sizeof *src);
    int rc = cvr_json_load(json, len, &root, err);
    if (rc) return rc;
    rc = json_is_object(root) ? parse_grid_source_obj(root, src, err)
                              : cvr_json_wrong_type("", root, "an object", err);
    json_decref(root);
    if (rc) cvr_grid_source_free(src);
    return rc;
}

void cvr_grid_source_free(cvr_grid_source_t *src)
{
    if (!src) return;
    for (int i = 0; i < src->nparts; i++) cvr_grid_source_free(&src->parts[i]);
    free(src->parts);
    src->parts = NULL;
    src->nparts = 0;
}

int cvr_grid_source_reads_files(const cvr_grid_source_t *src)
{
    if (src->kind == CVR_GRIDSRC_PLOT3D) return 1;
    for (int i = 0; i < src->nparts; i++)
        if (cvr_grid_source_reads_files(&src->parts[i])) return 1;
    return 0;
}

/* ===================================================================== */
/* Loading                                                               */
/* ===================================================================== */

/* files (may be NULL): the blocks of out, from first on, came from file
 * pair xyz, q; 0 or CVR_ENOMEM. */
static int note_file(cvr_grid_files_t *files, int first, const cvr_blocks_t *out, const char *xyz, const char *q,
                     const cvr_plot3d_opts_t *o, cvr_err_t *err)
{
    if (!files) return 0;
    cvr_grid_file_t *f = realloc(files->file, ((size_t)files->nfiles + 1) * sizeof *f);
    if (!f) return cvr_err_set(err, CVR_ENOMEM, "", "out of memory");
    files->file = f;
    f += files->nfiles;
    snprintf(f->xyz, sizeof f->xyz, "%s", xyz);
    snprintf(f->q, sizeof f->q, "%s", q ? q : "");
    f->iblank = o->iblank;
    for (int b = 0; b < out->n && first + b < CVR_MAX_BLOCKS; b++) {   /* beyond: the list is refused */
        files->file_of[first + b] = files->nfiles;
        files->block_in_file[first + b] = o->block >= 0 ? o->block : b;
    }
    files->nfiles++;
    return 0;
}

/* One source that is not a list; its blocks are blocks first.. of the
 * grid (files, may be NULL: where they were read from). */
static int load_one(const cvr_grid_source_t *src, const char *base_dir, int confine, int64_t max_vertices,
                    cvr_blocks_t *out, cvr_grid_files_t *files, int first, cvr_err_t *err)
{
    char f[64], g[64];
    switch (src->kind) {
    case CVR_GRIDSRC_PLOT3D: {
        char xyz[PATH_MAX], q[PATH_MAX];
        snprintf(f, sizeof f, "%splot3d.xyz", src->at);
        snprintf(g, sizeof g, "%splot3d.q", src->at);
        int rc = cvr_confine_path(base_dir, src->xyz, confine, f, xyz, err);
        if (rc) return rc;
        if (src->q[0] && (rc = cvr_confine_path(base_dir, src->q, confine, g, q, err))) return rc;
        cvr_plot3d_opts_t o = src->p3d;
        o.max_vertices = max_vertices;
        rc = cvr_plot3d_load_blocks(xyz, src->q[0] ? q : NULL, &o, out, err);
        if (rc && err && !strcmp(err->field, "block"))   /* the reader names its option: say where it is */
            snprintf(err->field, sizeof err->field, "%splot3d.block", src->at);
        if (!rc && (rc = note_file(files, first, out, xyz, src->q[0] ? q : NULL, &o, err))) cvr_blocks_free(out);
        return rc;
    }
    case CVR_GRIDSRC_GENERATOR: {
        int count;
        const cvr_gen_info_t *gi = cvr_gen_list(&count), *info = NULL;
        for (int i = 0; i < count; i++)
            if (!strcmp(gi[i].name, src->gen_name)) info = &gi[i];
        snprintf(f, sizeof f, "%sgenerator.name", src->at);
        if (!info) {
            char list[256] = "";
            for (int i = 0; i < count; i++) {
                size_t l = strlen(list);
                snprintf(list + l, sizeof list - l, "%s%s", l ? ", " : "", gi[i].name);
            }
            return cvr_err_set(err, CVR_ENOTFOUND, f, "unknown generator '%s' (known: %s)", src->gen_name, list);
        }
        int64_t d[3];
        for (int a = 0; a < 3; a++) d[a] = src->gen.dims[a] > 0 ? src->gen.dims[a] : info->default_dims[a];
        snprintf(f, sizeof f, "%sgenerator.dims", src->at);
        int rc = cvr_grid_check_dims(d, max_vertices, f, err);
        if (rc) return rc;
        if ((rc = cvr_generate_blocks(src->gen_name, &src->gen, out, err))) {
            /* the split's messages name generator.blocks: say where */
            if (err && *src->at && !strncmp(err->field, "generator", 9)) {
                snprintf(g, sizeof g, "%s%.40s", src->at, err->field);
                snprintf(err->field, sizeof err->field, "%s", g);
            }
            return rc;
        }
        /* the split faces are held twice */
        if (cvr_blocks_vertices(out) > max_vertices) {
            snprintf(f, sizeof f, "%sgenerator.blocks", src->at);
            rc = cvr_err_set(err, CVR_ELIMIT, f, "%s: %lld vertices in blocks exceeds the limit max_vertices=%lld", f,
                             (long long)cvr_blocks_vertices(out), (long long)max_vertices);
            cvr_blocks_free(out);
        }
        return rc;
    }
    case CVR_GRIDSRC_EMPTY: {
        int64_t d[3] = { src->dims[0], src->dims[1], src->dims[2] };
        snprintf(f, sizeof f, "%sdims", src->at);
        int rc = cvr_grid_check_dims(d, max_vertices, f, err);
        if (rc) return rc;
        const char *names[CVR_MAX_FIELDS];
        for (int i = 0; i < src->nfields; i++) names[i] = src->fields[i];
        cvr_grid_t *grid;
        if ((rc = cvr_grid_create(src->dims, src->nfields, names, 0, &grid, err))) return rc;
        cvr_grid_update_bounds(grid);
        cvr_grid_update_ranges(grid);
        cvr_blocks_init(out);
        return cvr_blocks_add(out, grid, f, err);
    }
    default:
        return cvr_err_set(err, CVR_EINVAL, "grid", "not an inline grid source");
    }
}

static int load_list(const cvr_grid_source_t *src, const char *base_dir, int confine, int64_t max_vertices,
                     cvr_blocks_t *out, cvr_grid_files_t *files, cvr_err_t *err);

void cvr_grid_files_free(cvr_grid_files_t *files)
{
    if (!files) return;
    free(files->file);
    files->file = NULL;
    files->nfiles = 0;
}

int cvr_grid_source_load(const cvr_grid_source_t *src, const char *base_dir, int confine,
                         int64_t max_vertices, cvr_blocks_t *out, cvr_err_t *err)
{
    return cvr_grid_source_load_files(src, base_dir, confine, max_vertices, out, NULL, err);
}

int cvr_grid_source_load_files(const cvr_grid_source_t *src, const char *base_dir, int confine,
                               int64_t max_vertices, cvr_blocks_t *out, cvr_grid_files_t *files, cvr_err_t *err)
{
    int rc = 0;
    cvr_blocks_init(out);
    if (files) {
        memset(files, 0, sizeof *files);
        memset(files->file_of, 0xff, sizeof files->file_of);   /* -1: not from a file */
    }
    if (max_vertices <= 0) max_vertices = CVR_DEFAULT_MAX_VERTICES;
    if (src->kind != CVR_GRIDSRC_BLOCKS) rc = load_one(src, base_dir, confine, max_vertices, out, files, 0, err);
    else rc = load_list(src, base_dir, confine, max_vertices, out, files, err);
    if (files) {
        files->nblocks = rc ? 0 : out->n;
        if (rc) cvr_grid_files_free(files);
    }
    return rc;
}

static int load_list(const cvr_grid_source_t *src, const char *base_dir, int confine, int64_t max_vertices,
                     cvr_blocks_t *out, cvr_grid_files_t *files, cvr_err_t *err)
{
    /* A list: each part's blocks appended in order (cvr_blocks_add checks
     * the fields agree), all of them within max_vertices together.  A part
     * is loaded before the sum is checked, so at most twice max_vertices
     * is ever held. */
    for (int i = 0; i < src->nparts; i++) {
        cvr_blocks_t part;
        cvr_blocks_init(&part);
        int rc = load_one(&src->parts[i], base_dir, confine, max_vertices, &part, files, out->n, err);
        if (!rc && cvr_blocks_vertices(out) + cvr_blocks_vertices(&part) > max_vertices)
            rc = cvr_err_set(err, CVR_ELIMIT, "blocks", "blocks: %lld vertices in all blocks exceeds the limit "
                             "max_vertices=%lld", (long long)(cvr_blocks_vertices(out) + cvr_blocks_vertices(&part)),
                             (long long)max_vertices);
        char what[32];
        snprintf(what, sizeof what, "blocks[%d]", i);
        int b = 0;
        for (; !rc && b < part.n; b++) rc = cvr_blocks_add(out, part.b[b], what, err);   /* takes the block */
        if (rc)
            for (; b < part.n; b++) cvr_grid_destroy(part.b[b]);
        part.owned = 0;   /* its blocks are out's now, or destroyed */
        cvr_blocks_free(&part);
        if (rc) {
            cvr_blocks_free(out);
            return rc;
        }
    }
    return 0;
}
