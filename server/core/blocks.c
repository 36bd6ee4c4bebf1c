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

/* A hash of a position's bits (equal positions, as == compares, hash alike). */
static uint64_t point_hash(const float *p)
{
    uint64_t x = 0x9e3779b97f4a7c15ull;
    for (int c = 0; c < 3; c++) {
        const float q = p[c] + 0.0f;   /* -0 as 0, as == compares */
        uint32_t bits;
        memcpy(&bits, &q, sizeof bits);
        x = (x ^ bits) * 0xff51afd7ed558ccdull;
        x ^= x >> 33;
    }
    return x;
}

/* A hash of a face's vertex positions that no orientation changes (a sum
 * over its vertices): faces compared vertex by vertex only when equal. */
static uint64_t face_hash(const face_t *F)
{
    uint64_t h = 0;
    for (int v = 0; v < F->nc; v++)
        for (int u = 0; u < F->nb; u++) {
            h += point_hash(face_xyz(F, u, v));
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

/* ---- faces shared in part ---------------------------------------------------- */

typedef struct fbox {
    float lo[3], hi[3];
} fbox_t;

static fbox_t face_box(const face_t *F)
{
    fbox_t B = { { INFINITY, INFINITY, INFINITY }, { -INFINITY, -INFINITY, -INFINITY } };
    for (int v = 0; v < F->nc; v++)
        for (int u = 0; u < F->nb; u++) {
            const float *p = face_xyz(F, u, v);
            for (int c = 0; c < 3; c++) B.lo[c] = fminf(B.lo[c], p[c]), B.hi[c] = fmaxf(B.hi[c], p[c]);
        }
    return B;
}

static int in_box(const fbox_t *B, const float *p)
{
    return p[0] >= B->lo[0] && p[0] <= B->hi[0] && p[1] >= B->lo[1] && p[1] <= B->hi[1] && p[2] >= B->lo[2] &&
           p[2] <= B->hi[2];
}

static int boxes_touch(const fbox_t *A, const fbox_t *B)
{
    for (int c = 0; c < 3; c++)
        if (A->hi[c] < B->lo[c] || B->hi[c] < A->lo[c]) return 0;
    return 1;
}

/* Face G's vertices inside a box: position -> (u, v), the first of equal
 * positions.  Open addressing; slot 0 empty, else 1 + u + nb v. */
typedef struct vtab {
    uint32_t *slot;
    size_t    mask, n, dups;   /* vertices inside the box, those equal to an earlier one */
    const face_t *G;
} vtab_t;

static int vtab_build(vtab_t *T, const face_t *G, const fbox_t *box)
{
    /* sized for every vertex of G, so one pass fills it (a pass over a
     * face is the cost: its vertices are strided in the block) */
    size_t cap = 16;
    while (cap < 2 * (size_t)G->nb * (size_t)G->nc) cap *= 2;
    T->slot = calloc(cap, sizeof *T->slot);
    if (!T->slot) return -1;
    T->mask = cap - 1, T->G = G, T->n = 0, T->dups = 0;
    for (int v = 0; v < G->nc; v++)
        for (int u = 0; u < G->nb; u++) {
            const float *p = face_xyz(G, u, v);
            if (!in_box(box, p)) continue;
            T->n++;
            for (size_t h = point_hash(p) & T->mask;; h = (h + 1) & T->mask) {
                const uint32_t e = T->slot[h];
                if (!e) {
                    T->slot[h] = 1u + (uint32_t)u + (uint32_t)G->nb * (uint32_t)v;
                    break;
                }
                const uint32_t k = e - 1;
                if (same_point(face_xyz(G, (int)(k % (uint32_t)G->nb), (int)(k / (uint32_t)G->nb)), p)) {
                    T->dups++;
                    break;
                }
            }
        }
    return 0;
}

/* G's (u, v) at position p, or -1. */
static int64_t vtab_find(const vtab_t *T, const float *p)
{
    for (size_t h = point_hash(p) & T->mask;; h = (h + 1) & T->mask) {
        const uint32_t e = T->slot[h];
        if (!e) return -1;
        const uint32_t k = e - 1;
        const int u = (int)(k % (uint32_t)T->G->nb), v = (int)(k / (uint32_t)T->G->nb);
        if (same_point(face_xyz(T->G, u, v), p)) return (int64_t)u | (int64_t)v << 32;
    }
}

/* Per face of a block, a bit per face cell: held by another face cell. */
typedef struct cellbits {
    uint8_t *bit;
    int      nu, nv;   /* face cells */
} cellbits_t;

static int bits_get(cellbits_t *C, const face_t *F)
{
    if (C->bit) return 0;
    C->nu = F->nb - 1, C->nv = F->nc - 1;
    C->bit = calloc((size_t)C->nu * (size_t)C->nv, 1);
    return C->bit ? 0 : -1;
}

/* The cells of F whose corners are a cell of G, vertex for vertex (not
 * the same cell when G is F): marked in both faces' bits. */
static int match_cells(const face_t *F, const fbox_t *BF, cellbits_t *CF, const face_t *G, const fbox_t *BG,
                       cellbits_t *CG, int self)
{
    vtab_t T;
    if (vtab_build(&T, G, BF)) return -1;
    int rc = 0;
    /* a cell of a face held by another cell of it needs equal positions */
    if (T.n < 4 || (self && !T.dups)) goto out;
    for (int v = 0; v + 1 < F->nc; v++)
        for (int u = 0; u + 1 < F->nb; u++) {
            const float *P[4] = { face_xyz(F, u, v), face_xyz(F, u + 1, v), face_xyz(F, u, v + 1),
                                  face_xyz(F, u + 1, v + 1) };
            int64_t q[4];
            int ok = 1;
            for (int k = 0; k < 4 && ok; k++) ok = in_box(BG, P[k]) && (q[k] = vtab_find(&T, P[k])) >= 0;
            if (!ok) continue;
            int gu[4], gv[4], mu = INT32_MAX, mv = INT32_MAX;
            for (int k = 0; k < 4; k++) {
                gu[k] = (int)(q[k] & 0xffffffff), gv[k] = (int)(q[k] >> 32);
                mu = gu[k] < mu ? gu[k] : mu, mv = gv[k] < mv ? gv[k] : mv;
            }
            /* the four corners of one cell of G: within a 2 x 2 block, and
             * F's diagonals G's (corners 0, 3 and 1, 2 differ in both) */
            for (int k = 0; k < 4 && ok; k++) ok = gu[k] - mu <= 1 && gv[k] - mv <= 1;
            ok = ok && mu + 1 < G->nb && mv + 1 < G->nc && gu[0] != gu[3] && gv[0] != gv[3] && gu[1] != gu[2] &&
                 gv[1] != gv[2];
            if (!ok || (self && mu == u && mv == v)) continue;
            if (bits_get(CF, F) || bits_get(CG, G)) {
                rc = -1;
                goto out;
            }
            CF->bit[(size_t)v * (size_t)CF->nu + (size_t)u] = 1;
            CG->bit[(size_t)mv * (size_t)CG->nu + (size_t)mu] = 1;
        }
out:
    free(T.slot);
    return rc;
}

/* The marked cells as rectangles, row-major greedy, up to CVR_FACE_PARTS,
 * and the cells they leave as rest bits; a face all marked is held whole.
 * 0, or -1 (no memory for the bits: the rectangles only). */
static int bits_to_parts(cellbits_t *C, cvr_shared_t *sh, int f)
{
    const size_t ncell = (size_t)C->nu * (size_t)C->nv;
    size_t all = 1;
    for (size_t i = 0; i < ncell && all; i++) all = C->bit[i];
    if (all) {
        sh->whole |= (uint8_t)(1u << f), sh->nparts[f] = 0;
        return 0;
    }
    for (int v = 0; v < C->nv && sh->nparts[f] < CVR_FACE_PARTS; v++)
        for (int u = 0; u < C->nu && sh->nparts[f] < CVR_FACE_PARTS; u++) {
            if (!C->bit[(size_t)v * C->nu + u]) continue;
            int u1 = u, v1 = v;
            while (u1 + 1 < C->nu && C->bit[(size_t)v * C->nu + u1 + 1]) u1++;
            for (int full = 1; full && v1 + 1 < C->nv;) {
                for (int x = u; x <= u1 && full; x++) full = C->bit[(size_t)(v1 + 1) * C->nu + x];
                if (full) v1++;
            }
            for (int y = v; y <= v1; y++) memset(&C->bit[(size_t)y * C->nu + u], 0, (size_t)(u1 - u + 1));
            sh->part[f][sh->nparts[f]++] = (cvr_face_part_t){ { u, v }, { u1, v1 } };
        }
    size_t left = 0;   /* cells beyond the rectangles (cleared as they were taken) */
    for (size_t i = 0; i < ncell && !left; i++) left = C->bit[i];
    if (!left) return 0;
    uint8_t *r = calloc((ncell + 7) / 8, 1);
    if (!r) return -1;
    for (size_t i = 0; i < ncell; i++)
        if (C->bit[i]) r[i >> 3] |= (uint8_t)(1u << (i & 7));
    sh->rest[f] = r, sh->rest_nu[f] = C->nu;
    return 0;
}

void cvr_shared_free(cvr_shared_t *out, int n)
{
    for (int b = 0; out && b < n; b++)
        for (int f = 0; f < 6; f++) {
            free((void *)out[b].rest[f]);   /* cvr_blocks_shared's own allocation */
            out[b].rest[f] = NULL, out[b].rest_nu[f] = 0;
        }
}

int cvr_blocks_shared(const cvr_blocks_t *s, const uint8_t *want, cvr_shared_t *out)
{
    uint8_t mask[CVR_MAX_BLOCKS];
    cvr_blocks_shared_faces(s, mask);
    int need = 0;
    for (int b = 0; b < s->n; b++) {
        memset(&out[b], 0, sizeof out[b]);
        out[b].whole = mask[b];
        need |= (want ? want[b] : 0x3f) & ~mask[b] & 0x3f;
    }
    if (!need) return 0;
    const int nf = 6 * s->n;
    fbox_t *box = malloc((size_t)nf * sizeof *box);
    cellbits_t *bits = calloc((size_t)nf, sizeof *bits);
    int rc = box && bits ? 0 : CVR_ENOMEM;
    /* boxes of the faces not held whole only: the others take no part
     * (most faces of a grid split in blocks; each box is a pass over a face) */
    for (int x = 0; !rc && x < nf; x++)
        if (!(mask[x / 6] >> (x % 6) & 1)) {
            const face_t F = face_of(s->b[x / 6], x % 6);
            box[x] = face_box(&F);
        }
    for (int x = 0; !rc && x < nf; x++) {
        const int b = x / 6, f = x % 6;
        if (!((want ? want[b] : 0x3f) >> f & 1) || (mask[b] >> f & 1)) continue;
        const face_t F = face_of(s->b[b], f);
        if (F.nb < 2 || F.nc < 2) continue;
        for (int y = 0; !rc && y < nf; y++) {
            const int b2 = y / 6, f2 = y % 6;
            if ((mask[b2] >> f2 & 1) || !boxes_touch(&box[x], &box[y])) continue;
            const face_t G = face_of(s->b[b2], f2);
            if (G.nb < 2 || G.nc < 2) continue;
            if (match_cells(&F, &box[x], &bits[x], &G, &box[y], &bits[y], x == y)) rc = CVR_ENOMEM;
        }
    }
    /* after every pass: a pass also marks the cells its lookups found in the
     * other face (where equal positions within one face make the lookup one
     * way miss a cell the other way finds) */
    for (int x = 0; bits && x < nf; x++)
        if (bits[x].bit && ((want ? want[x / 6] : 0x3f) >> (x % 6) & 1) && bits_to_parts(&bits[x], &out[x / 6], x % 6))
            rc = CVR_ENOMEM;
    for (int x = 0; bits && x < nf; x++) free(bits[x].bit);
    free(bits);
    free(box);
    return rc;
}

/* ---- the shared cells as bytes ------------------------------------------------ */

/* Cells of face f of a block of these vertex dims along the face's two axes. */
static void face_cells(const int32_t d[3], int f, int *nu, int *nv)
{
    const int a = f >> 1, b = a == 0 ? 1 : 0, c = a == 2 ? 1 : 2;
    *nu = d[b] > 1 ? d[b] - 1 : 0, *nv = d[c] > 1 ? d[c] - 1 : 0;
}

static size_t rest_bytes(const int32_t d[3], int f)
{
    int nu, nv;
    face_cells(d, f, &nu, &nv);
    return ((size_t)nu * (size_t)nv + 7) / 8;
}

#define PACK_HEAD 8   /* whole, rest faces, nparts[6] */

size_t cvr_shared_packed_size(const cvr_shared_t *sh, int n, const int32_t (*dims)[3])
{
    size_t z = 0;
    for (int b = 0; b < n; b++) {
        z += PACK_HEAD;
        for (int f = 0; f < 6; f++) {
            z += (size_t)sh[b].nparts[f] * sizeof(cvr_face_part_t);
            if (sh[b].rest[f]) z += rest_bytes(dims[b], f);
        }
    }
    return z;
}

size_t cvr_shared_packed_max(int n, const int32_t (*dims)[3])
{
    size_t z = 0;
    for (int b = 0; b < n; b++) {
        z += PACK_HEAD + 6 * CVR_FACE_PARTS * sizeof(cvr_face_part_t);
        for (int f = 0; f < 6; f++) z += rest_bytes(dims[b], f);
    }
    return z;
}

void cvr_shared_pack(const cvr_shared_t *sh, int n, const int32_t (*dims)[3], uint8_t *buf)
{
    for (int b = 0; b < n; b++) {
        const cvr_shared_t *s = &sh[b];
        uint8_t rmask = 0;
        for (int f = 0; f < 6; f++) rmask |= (uint8_t)((s->rest[f] != NULL) << f);
        *buf++ = s->whole, *buf++ = rmask;
        memcpy(buf, s->nparts, 6), buf += 6;
        for (int f = 0; f < 6; f++) {
            memcpy(buf, s->part[f], (size_t)s->nparts[f] * sizeof *s->part[f]);
            buf += (size_t)s->nparts[f] * sizeof *s->part[f];
        }
        for (int f = 0; f < 6; f++)
            if (s->rest[f]) {
                const size_t z = rest_bytes(dims[b], f);
                memcpy(buf, s->rest[f], z), buf += z;
            }
    }
}

int cvr_shared_unpack(const uint8_t *buf, size_t len, int n, const int32_t (*dims)[3], cvr_shared_t *out)
{
    /* checked in full before out is written: a bad message changes nothing */
    size_t at = 0;
    for (int b = 0; b < n; b++) {
        if (len - at < PACK_HEAD) return CVR_EINVAL;
        const uint8_t whole = buf[at], rmask = buf[at + 1], *np = buf + at + 2;
        if ((whole | rmask) & 0xc0 || whole & rmask) return CVR_EINVAL;
        at += PACK_HEAD;
        for (int f = 0; f < 6; f++) {
            int nu, nv;
            face_cells(dims[b], f, &nu, &nv);
            if (np[f] > CVR_FACE_PARTS || (np[f] && whole >> f & 1) ||
                len - at < (size_t)np[f] * sizeof(cvr_face_part_t))
                return CVR_EINVAL;
            for (int p = 0; p < np[f]; p++, at += sizeof(cvr_face_part_t)) {
                cvr_face_part_t q;
                memcpy(&q, buf + at, sizeof q);
                if (q.lo[0] < 0 || q.lo[1] < 0 || q.lo[0] > q.hi[0] || q.lo[1] > q.hi[1] || q.hi[0] >= nu ||
                    q.hi[1] >= nv)
                    return CVR_EINVAL;
            }
        }
        for (int f = 0; f < 6; f++)
            if (rmask >> f & 1) {
                const size_t z = rest_bytes(dims[b], f);
                if (!z || np[f] != CVR_FACE_PARTS || len - at < z) return CVR_EINVAL;
                at += z;
            }
    }
    if (at != len) return CVR_EINVAL;
    at = 0;
    for (int b = 0; b < n; b++) {
        cvr_shared_t *s = &out[b];
        memset(s, 0, sizeof *s);
        s->whole = buf[at];
        const uint8_t rmask = buf[at + 1];
        memcpy(s->nparts, buf + at + 2, 6);
        at += PACK_HEAD;
        for (int f = 0; f < 6; f++) {
            memcpy(s->part[f], buf + at, (size_t)s->nparts[f] * sizeof *s->part[f]);
            at += (size_t)s->nparts[f] * sizeof *s->part[f];
        }
        for (int f = 0; f < 6; f++)
            if (rmask >> f & 1) {
                int nu, nv;
                face_cells(dims[b], f, &nu, &nv);
                s->rest[f] = buf + at, s->rest_nu[f] = nu;
                at += rest_bytes(dims[b], f);
            }
    }
    return 0;
}
