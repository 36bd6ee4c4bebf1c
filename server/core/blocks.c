/* blocks.c - sets of blocks: assembly (field sets must agree), unions,
 * and splitting one grid into blocks with duplicated split faces. */
#include "blocks.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

void cvr_blocks_init(cvr_blocks_t *s)
{
    memset(s, 0, sizeof *s);
    s->owned = 1;
}

void cvr_blocks_wrap(cvr_blocks_t *s, cvr_grid_t *g)
{
    memset(s, 0, sizeof *s);
    s->one_ = g;
    s->b = &s->one_;
    s->n = 1;
    s->generation = g->generation;
    cvr_blocks_update(s);
}

void cvr_blocks_free(cvr_blocks_t *s)
{
    if (!s) return;
    if (s->owned)
        for (int i = 0; i < s->n; i++) cvr_grid_destroy(s->b[i]);
    if (s->b != &s->one_) free(s->b);
    int owned = s->owned;
    memset(s, 0, sizeof *s);
    s->owned = owned;
}

void cvr_blocks_update(cvr_blocks_t *s)
{
    float b[6] = { INFINITY, -INFINITY, INFINITY, -INFINITY, INFINITY, -INFINITY };
    s->nfields = s->n ? s->b[0]->nfields : 0;
    for (int f = 0; f < s->nfields; f++) s->ranges[f][0] = INFINITY, s->ranges[f][1] = -INFINITY;
    for (int i = 0; i < s->n; i++) {
        const cvr_grid_t *g = s->b[i];
        for (int a = 0; a < 3; a++) {
            b[2 * a] = fminf(b[2 * a], g->bounds[2 * a]);
            b[2 * a + 1] = fmaxf(b[2 * a + 1], g->bounds[2 * a + 1]);
        }
        for (int f = 0; f < s->nfields; f++) {
            s->ranges[f][0] = fminf(s->ranges[f][0], g->fields[f].range[0]);
            s->ranges[f][1] = fmaxf(s->ranges[f][1], g->fields[f].range[1]);
        }
    }
    memcpy(s->bounds, b, sizeof b);
}

int64_t cvr_blocks_vertices(const cvr_blocks_t *s)
{
    int64_t n = 0;
    for (int i = 0; i < s->n; i++) n += s->b[i]->n_vertices;
    return n;
}

int cvr_blocks_find_field(const cvr_blocks_t *s, const char *name)
{
    return s->n ? cvr_grid_find_field(s->b[0], name) : -1;
}

/* "a, b, c" of a grid's field names, for messages. */
static void field_list(const cvr_grid_t *g, char *out, size_t n)
{
    out[0] = '\0';
    for (int f = 0; f < g->nfields; f++) {
        size_t l = strlen(out);
        snprintf(out + l, n - l, "%s%s", f ? ", " : "", g->fields[f].name);
    }
    if (!g->nfields) snprintf(out, n, "none");
}

int cvr_blocks_add(cvr_blocks_t *s, cvr_grid_t *g, const char *what, cvr_err_t *err)
{
    int rc = 0;
    if (s->n >= CVR_MAX_BLOCKS) {
        rc = cvr_err_set(err, CVR_ELIMIT, what, "%s: more than %d blocks exceeds the limit max_blocks=%d", what,
                         CVR_MAX_BLOCKS, CVR_MAX_BLOCKS);
        goto fail;
    }
    if (s->n > 0) {
        /* Same names, any order: put g's fields in the set's order. */
        const cvr_grid_t *g0 = s->b[0];
        cvr_field_t ordered[CVR_MAX_FIELDS];
        int same = g->nfields == g0->nfields;
        for (int f = 0; same && f < g0->nfields; f++) {
            int k = cvr_grid_find_field(g, g0->fields[f].name);
            if (k < 0) same = 0;
            else ordered[f] = g->fields[k];
        }
        if (!same) {
            char a[CVR_MAX_FIELDS * CVR_FIELD_NAME_MAX], b[CVR_MAX_FIELDS * CVR_FIELD_NAME_MAX];
            field_list(g, a, sizeof a);
            field_list(g0, b, sizeof b);
            rc = cvr_err_set(err, CVR_EINVAL, what,
                             "%s: its fields (%.150s) differ from block 0's (%.150s): the blocks of a grid "
                             "have the same fields", what, a, b);
            goto fail;
        }
        memcpy(g->fields, ordered, (size_t)g0->nfields * sizeof *ordered);
    }
    cvr_grid_t **nb = realloc(s->b == &s->one_ ? NULL : s->b, (size_t)(s->n + 1) * sizeof *nb);
    if (!nb) {
        rc = cvr_err_set(err, CVR_ENOMEM, what, "out of memory for the block list");
        goto fail;
    }
    if (s->b == &s->one_ && s->n) nb[0] = s->one_;
    s->b = nb;
    s->b[s->n++] = g;
    cvr_blocks_update(s);
    return 0;
fail:
    if (s->owned) cvr_grid_destroy(g);
    return rc;
}

/* Vertex layers of part p of `parts` along an axis of n vertices: the
 * n - 1 cells shared out as evenly as possible, the first parts taking
 * the extra ones. */
static void part_range(int n, int parts, int p, int *lo, int *hi)
{
    int cells = n - 1, q = cells / parts, r = cells % parts;
    *lo = p * q + (p < r ? p : r);
    *hi = *lo + q + (p < r ? 1 : 0);
}

int cvr_blocks_split(const cvr_grid_t *g, const int32_t parts[3], const char *what, cvr_blocks_t *out,
                     cvr_err_t *err)
{
    cvr_blocks_init(out);
    int64_t total = 1;
    for (int a = 0; a < 3; a++) {
        if (parts[a] < 1 || parts[a] > g->dims[a] - 1)
            return cvr_err_set(err, CVR_EINVAL, what,
                               "%s: %d blocks along %c: must be 1..%d (every block keeps at least one cell "
                               "of the %d vertices)", what, parts[a], "ijk"[a], g->dims[a] - 1, g->dims[a]);
        total *= parts[a];
    }
    if (total > CVR_MAX_BLOCKS)
        return cvr_err_set(err, CVR_ELIMIT, what, "%s: %lld blocks exceeds the limit max_blocks=%d", what,
                           (long long)total, CVR_MAX_BLOCKS);
    const char *names[CVR_MAX_FIELDS];
    for (int f = 0; f < g->nfields; f++) names[f] = g->fields[f].name;
    for (int bk = 0; bk < parts[2]; bk++)
        for (int bj = 0; bj < parts[1]; bj++)
            for (int bi = 0; bi < parts[0]; bi++) {
                int lo[3], hi[3];
                part_range(g->dims[0], parts[0], bi, &lo[0], &hi[0]);
                part_range(g->dims[1], parts[1], bj, &lo[1], &hi[1]);
                part_range(g->dims[2], parts[2], bk, &lo[2], &hi[2]);
                int32_t d[3] = { hi[0] - lo[0] + 1, hi[1] - lo[1] + 1, hi[2] - lo[2] + 1 };
                cvr_grid_t *b;
                int rc = cvr_grid_create(d, g->nfields, names, g->blank != NULL, &b, err);
                if (rc) {
                    cvr_blocks_free(out);
                    return rc;
                }
                for (int k = 0; k < d[2]; k++)
                    for (int j = 0; j < d[1]; j++) {
                        const int64_t src = cvr_grid_index(g, lo[0], lo[1] + j, lo[2] + k);
                        const int64_t dst = cvr_grid_index(b, 0, j, k);
                        memcpy(b->xyz + 3 * dst, g->xyz + 3 * src, 3 * sizeof(float) * (size_t)d[0]);
                        for (int f = 0; f < g->nfields; f++)
                            memcpy(b->fields[f].values + dst, g->fields[f].values + src,
                                   sizeof(float) * (size_t)d[0]);
                        if (g->blank) memcpy(b->blank + dst, g->blank + src, (size_t)d[0]);
                    }
                cvr_grid_update_bounds(b);
                cvr_grid_update_ranges(b);
                b->generation = g->generation;
                if ((rc = cvr_blocks_add(out, b, what, err))) {
                    cvr_blocks_free(out);
                    return rc;
                }
            }
    out->generation = g->generation;
    return 0;
}

/* ---- faces two blocks share ------------------------------------------------ */

/* Block face f (0..5 = imin..kmax): its vertex layer and its two axes in
 * i, j, k order. */
typedef struct face {
    const cvr_grid_t *g;
    int               a, b, c, layer, nb, nc;   /* nb x nc vertices */
} face_t;

static face_t face_of(const cvr_grid_t *g, int f)
{
    face_t F = { g, f >> 1, 0, 0, 0, 0, 0 };
    F.b = F.a == 0 ? 1 : 0, F.c = F.a == 2 ? 1 : 2;
    F.layer = (f & 1) ? g->dims[F.a] - 1 : 0;
    F.nb = g->dims[F.b], F.nc = g->dims[F.c];
    return F;
}

static const float *face_xyz(const face_t *F, int u, int v)
{
    int64_t ijk[3];
    ijk[F->a] = F->layer, ijk[F->b] = u, ijk[F->c] = v;
    return F->g->xyz + 3 * cvr_grid_index(F->g, ijk[0], ijk[1], ijk[2]);
}

/* G's vertex that orientation t (bit 2: axes swapped, bits 0, 1: flipped)
 * puts at F's (u, v). */
static const float *face_map(const face_t *G, int t, int u, int v)
{
    int p = (t & 4) ? v : u, q = (t & 4) ? u : v;
    if (t & 1) p = G->nb - 1 - p;
    if (t & 2) q = G->nc - 1 - q;
    return face_xyz(G, p, q);
}

static int same_point(const float *p, const float *q)
{
    return p[0] == q[0] && p[1] == q[1] && p[2] == q[2];
}

/* F and G hold the same vertices under some orientation. */
static int faces_match(const face_t *F, const face_t *G)
{
    for (int t = 0; t < 8; t++) {
        const int gb = (t & 4) ? G->nc : G->nb, gc = (t & 4) ? G->nb : G->nc;
        if (gb != F->nb || gc != F->nc) continue;
        const int cu[4] = { 0, F->nb - 1, 0, F->nb - 1 }, cv[4] = { 0, 0, F->nc - 1, F->nc - 1 };
        int ok = 1;
        for (int k = 0; k < 4 && ok; k++) ok = same_point(face_xyz(F, cu[k], cv[k]), face_map(G, t, cu[k], cv[k]));
        for (int v = 0; v < F->nc && ok; v++)
            for (int u = 0; u < F->nb && ok; u++) ok = same_point(face_xyz(F, u, v), face_map(G, t, u, v));
        if (ok) return 1;
    }
    return 0;
}

/* A hash of a face's vertex positions that no orientation changes (a sum
 * over its vertices): faces compared vertex by vertex only when equal. */
static uint64_t face_hash(const face_t *F)
{
    uint64_t h = 0;
    for (int v = 0; v < F->nc; v++)
        for (int u = 0; u < F->nb; u++) {
            const float *p = face_xyz(F, u, v);
            uint64_t x = 0x9e3779b97f4a7c15ull;
            for (int c = 0; c < 3; c++) {
                const float q = p[c] + 0.0f;   /* -0 as 0, as == compares */
                uint32_t bits;
                memcpy(&bits, &q, sizeof bits);
                x = (x ^ bits) * 0xff51afd7ed558ccdull;
                x ^= x >> 33;
            }
            h += x;
        }
    return h;
}

void cvr_blocks_shared_faces(const cvr_blocks_t *s, uint8_t *mask)
{
    uint64_t hash[CVR_MAX_BLOCKS][6];
    for (int b = 0; b < s->n; b++) {
        mask[b] = 0;
        for (int f = 0; f < 6; f++) {
            const face_t F = face_of(s->b[b], f);
            hash[b][f] = face_hash(&F);
        }
    }
    for (int b = 0; b < s->n; b++)
        for (int f = 0; f < 6; f++) {
            if (mask[b] >> f & 1) continue;   /* equal to an earlier face, so to its equals */
            const face_t F = face_of(s->b[b], f);
            for (int b2 = b; b2 < s->n; b2++)
                for (int f2 = b2 == b ? f + 1 : 0; f2 < 6; f2++) {
                    if (hash[b2][f2] != hash[b][f] || (mask[b2] >> f2 & 1)) continue;
                    const face_t G = face_of(s->b[b2], f2);
                    if (faces_match(&F, &G)) mask[b] |= (uint8_t)(1u << f), mask[b2] |= (uint8_t)(1u << f2);
                }
        }
}
