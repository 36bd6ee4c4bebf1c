/* grid.c - owning grid allocation, bounds and field ranges. */
#include "grid.h"

#include "cvr_finite.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

int cvr_grid_check_dims(const int64_t dims[3], int64_t max_vertices,
                        const char *what, cvr_err_t *err)
{
    int64_t n = 1;
    for (int a = 0; a < 3; a++) {
        if (dims[a] < 2 || dims[a] > CVR_MAX_DIM)
            return cvr_err_set(err, CVR_EINVAL, what,
                               "%s: dimension %c = %lld outside [2, %d]", what, "ijk"[a],
                               (long long)dims[a], CVR_MAX_DIM);
        n *= dims[a]; /* <= 2^60, no overflow */
    }
    if (n > max_vertices)
        return cvr_err_set(err, CVR_ELIMIT, what,
                           "%s: %lld vertices exceeds the limit max_vertices=%lld", what,
                           (long long)n, (long long)max_vertices);
    return 0;
}

int cvr_grid_create(const int32_t dims[3], int nfields, const char *const *names,
                    int with_blank, cvr_grid_t **out, cvr_err_t *err)
{
    int64_t d64[3] = { dims[0], dims[1], dims[2] };
    int rc = cvr_grid_check_dims(d64, INT64_MAX / 64, "dims", err);
    if (rc) return rc;
    if (nfields < 0 || nfields > CVR_MAX_FIELDS)
        return cvr_err_set(err, CVR_ELIMIT, "fields", "%d fields exceeds the limit max_fields=%d",
                           nfields, CVR_MAX_FIELDS);
    for (int f = 0; f < nfields; f++) {
        size_t len = strlen(names[f]);
        if (len == 0 || len >= CVR_FIELD_NAME_MAX)
            return cvr_err_set(err, CVR_EINVAL, "fields", "field name '%s' must be 1..%d chars",
                               names[f], CVR_FIELD_NAME_MAX - 1);
    }
    int64_t n = d64[0] * d64[1] * d64[2];
    size_t bytes = (size_t)n * sizeof(float) * (size_t)(3 + nfields) + (with_blank ? (size_t)n : 0);
    cvr_grid_t *g = calloc(1, sizeof *g);
    void *block = calloc(1, bytes);
    if (!g || !block) {
        free(g);
        free(block);
        return cvr_err_set(err, CVR_ENOMEM, "", "cannot allocate %zu bytes for the grid", bytes);
    }
    g->storage = block;
    memcpy(g->dims, dims, sizeof g->dims);
    g->n_vertices = n;
    g->xyz = block;
    float *p = g->xyz + 3 * n;
    for (int f = 0; f < nfields; f++, p += n) {
        snprintf(g->fields[f].name, sizeof g->fields[f].name, "%s", names[f]);
        g->fields[f].values = p;
    }
    g->nfields = nfields;
    if (with_blank) {
        g->blank = (uint8_t *)p;
        memset(g->blank, 1, (size_t)n);
    }
    *out = g;
    return 0;
}

void cvr_grid_destroy(cvr_grid_t *g)
{
    if (!g) return;
    free(g->storage);
    free(g);
}

void cvr_grid_update_bounds(cvr_grid_t *g)
{
    float b[6] = { INFINITY, -INFINITY, INFINITY, -INFINITY, INFINITY, -INFINITY };
    const float *p = g->xyz;
    for (int64_t v = 0; v < g->n_vertices; v++, p += 3)
        for (int a = 0; a < 3; a++) {
            if (p[a] < b[2 * a]) b[2 * a] = p[a];
            if (p[a] > b[2 * a + 1]) b[2 * a + 1] = p[a];
        }
    memcpy(g->bounds, b, sizeof b);
}

void cvr_grid_update_range(cvr_grid_t *g, int f)
{
    float lo = INFINITY, hi = -INFINITY;
    const float *v = g->fields[f].values;
    for (int64_t i = 0; i < g->n_vertices; i++) {
        if (!isfinite(v[i])) continue;
        if (v[i] < lo) lo = v[i];
        if (v[i] > hi) hi = v[i];
    }
    if (lo > hi) lo = hi = 0.0f; /* no finite value */
    g->fields[f].range[0] = lo;
    g->fields[f].range[1] = hi;
}

void cvr_grid_update_ranges(cvr_grid_t *g)
{
    for (int f = 0; f < g->nfields; f++) cvr_grid_update_range(g, f);
}

int cvr_grid_find_field(const cvr_grid_t *g, const char *name)
{
    for (int f = 0; f < g->nfields; f++)
        if (strcmp(g->fields[f].name, name) == 0) return f;
    return -1;
}

int cvr_all_finite(const float *v, int64_t n, int64_t *bad)
{
    const int64_t i = cvr_first_nonfinite(v, n);
    if (i >= 0 && bad) *bad = i;
    return i < 0;
}
