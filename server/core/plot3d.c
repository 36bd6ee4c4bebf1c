/* plot3d.c - PLOT3D whole-grid binary reader (XYZ + Q) and probe.
 *
 * A file is tried under every layout it could have (byte order x record
 * markers 4/8/none x single/multi-block x float32/64 x IBLANK) and each one is
 * walked record by record against the file length without allocating; the
 * layout kept is the one that consumes the file exactly, else (zero padding)
 * the one that ends earliest -- see detect().  Only then is the grid
 * allocated, so a header can never make us allocate more than the file
 * backs.  Files are read whole (Blunt Fin xyz is 0.5 MB, LOX Post q 2 MB).
 * Byte offsets are size_t, sizes saturate or use __builtin_*_overflow.
 */
#include "plot3d.h"

#include <errno.h>
#include <fcntl.h>
#include <float.h>
#include <math.h>
#include <stdarg.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include "cvr_file.h"
#include "likely.h"

#define GAMMA 1.4

/* An IBLANK is 0 (hole) or live: 1 (field point), minus the number of a
 * block that holds the same point (seam, block interface), 2 (overset
 * fringe).  Only 0 blanks (PROTOCOL §1, as VTK reads it), in every block.
 * Small integers: float32 data read as int32 is >= 2^23 in magnitude
 * unless zero or denormal, the high word of a float64 >= 2^20, so this
 * bound tells real IBLANK arrays from misread floats. */
#define IBLANK_LIMIT (1 << 20)

/* Whole-file reads: never more than this, whatever max_vertices says. */
#define MAX_FILE_BYTES ((int64_t)4 << 30)

static const char *const q_names[7] = { "density",  "momentum_x", "momentum_y",
                                        "momentum_z", "energy",    "pressure",
                                        "velocity_magnitude" };

/* ------------------------------------------------------------------------ */
/* Byte decoding                                                             */
/* ------------------------------------------------------------------------ */

static inline uint32_t get_u32(const uint8_t *p, int be)
{
    if (be)
        return (uint32_t)p[0] << 24 | (uint32_t)p[1] << 16 | (uint32_t)p[2] << 8 | p[3];
    return (uint32_t)p[3] << 24 | (uint32_t)p[2] << 16 | (uint32_t)p[1] << 8 | p[0];
}

static inline uint64_t get_u64(const uint8_t *p, int be)
{
    uint64_t a = get_u32(p, be), b = get_u32(p + 4, be);
    return be ? a << 32 | b : b << 32 | a;
}

static inline int32_t get_i32(const uint8_t *p, int be)
{
    uint32_t u = get_u32(p, be);
    int32_t i;
    memcpy(&i, &u, sizeof i);
    return i;
}

static inline double get_real(const uint8_t *p, int prec, int be)
{
    if (prec == 4) {
        uint32_t u = get_u32(p, be);
        float f;
        memcpy(&f, &u, sizeof f);
        return f;
    }
    uint64_t u = get_u64(p, be);
    double d;
    memcpy(&d, &u, sizeof d);
    return d;
}

/* ------------------------------------------------------------------------ */
/* Layouts and walking them                                                  */
/* ------------------------------------------------------------------------ */

typedef struct layout {
    int      kind;      /* 'X' or 'Q' */
    int      be;        /* 1 big-endian */
    int      markers;   /* record marker width: 0, 4 or 8 */
    int      multi;     /* leading block count */
    int      prec;      /* 4 or 8 */
    int      iblank;    /* XYZ: an int32 IBLANK per vertex after z */
    int      nblocks;   /* set by a successful walk */
    uint64_t end;       /* set by a successful walk: bytes of the complete blocks */
} layout_t;

/* Where one block lives in the file. */
typedef struct block_loc {
    int     index;
    int32_t dims[3];
    int64_t n;          /* vertices */
    size_t  data;       /* XYZ: first x; Q: first density */
    size_t  qhead;      /* Q: mach, alpha, re, time */
} block_loc_t;

typedef int (*visit_fn)(void *ctx, const layout_t *L, const uint8_t *buf,
                        const block_loc_t *loc);

/* Failure stages: the failed layout that got furthest explains the error. */
enum { LV_STRUCT = 1, LV_DIMS = 2, LV_SIZE = 3, LV_CONTENT = 4 };

typedef struct walk {
    const uint8_t *buf;
    size_t         len;
    size_t         pos;
    layout_t      *L;
    int            level;   /* on failure */
    int            header_ok; /* block count and dims records read and plausible */
    uint64_t       need;    /* with header_ok: bytes the layout needs (saturated) */
    char           shape[96]; /* with header_ok: "40x32x32 float32 XYZ" for messages */
    char           why[256];
} walk_t;

static const char *kind_name(int kind) { return kind == 'Q' ? "Q" : "XYZ"; }

static int wfail(walk_t *w, int level, const char *fmt, ...) __attribute__((format(printf, 3, 4)));
static int wfail(walk_t *w, int level, const char *fmt, ...)
{
    const layout_t *L = w->L;
    int k = snprintf(w->why, sizeof w->why, "as %s-endian, %s, %s: ",
                     L->be ? "big" : "little",
                     L->markers == 0 ? "no record markers"
                                     : L->markers == 4 ? "4-byte record markers"
                                                       : "8-byte record markers",
                     L->multi ? "multi-block" : "single block");
    if (k < 0 || (size_t)k >= sizeof w->why) k = 0;
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(w->why + k, sizeof w->why - (size_t)k, fmt, ap);
    va_end(ap);
    w->level = level;
    return -1;
}

/* Consume one record of n payload bytes at w->pos; *at receives the payload
 * offset.  With markers the leading and trailing markers must both be n.
 * `what` names the record in messages. */
static int record(walk_t *w, uint64_t n, size_t *at, const char *what, int level)
{
    const size_t m = (size_t)w->L->markers;
    const size_t left = w->len - w->pos;
    if (m) {
        if (left < m)
            return wfail(w, level, "%s: record marker missing at byte %zu of %zu (truncated)",
                         what, w->pos, w->len);
        uint64_t v = m == 4 ? get_u32(w->buf + w->pos, w->L->be)
                            : get_u64(w->buf + w->pos, w->L->be);
        if (v != n)
            return wfail(w, level, "%s: record marker %llu at byte %zu, expected %llu", what,
                         (unsigned long long)v, w->pos, (unsigned long long)n);
        if (n > left - m || left - m - n < m)
            return wfail(w, LV_SIZE,
                         "%s: record of %llu bytes at byte %zu runs past the end of the "
                         "%zu-byte file (truncated)",
                         what, (unsigned long long)n, w->pos, w->len);
        size_t tail = w->pos + m + (size_t)n;
        uint64_t v2 = m == 4 ? get_u32(w->buf + tail, w->L->be) : get_u64(w->buf + tail, w->L->be);
        if (v2 != n)
            return wfail(w, level, "%s: trailing record marker %llu at byte %zu, expected %llu",
                         what, (unsigned long long)v2, tail, (unsigned long long)n);
        *at = w->pos + m;
        w->pos = tail + m;
        return 0;
    }
    if (n > left)
        return wfail(w, level,
                     "%s: needs %llu bytes at byte %zu but the file ends at %zu (truncated)",
                     what, (unsigned long long)n, w->pos, w->len);
    *at = w->pos;
    w->pos += (size_t)n;
    return 0;
}

/* With record markers the marker says how long the data record is: when it
 * fits no precision/IBLANK combination, say so (one message for all four). */
static int data_marker_mismatch(walk_t *w, const block_loc_t *b, const uint64_t *per_var,
                                int nvar, const char *what)
{
    const size_t m = (size_t)w->L->markers;
    if (!m || w->len - w->pos < m) return 0;
    uint64_t v = m == 4 ? get_u32(w->buf + w->pos, w->L->be) : get_u64(w->buf + w->pos, w->L->be);
    for (int i = 0; i < nvar; i++)
        if (v == per_var[i]) return 0;
    if (nvar == 4)
        return wfail(w, LV_SIZE,
                     "block %d (%dx%dx%d): %s record of %llu bytes at byte %zu fits no layout "
                     "(%llu float32, %llu float32+IBLANK, %llu float64, %llu float64+IBLANK)",
                     b->index, b->dims[0], b->dims[1], b->dims[2], what, (unsigned long long)v,
                     w->pos, (unsigned long long)per_var[0], (unsigned long long)per_var[1],
                     (unsigned long long)per_var[2], (unsigned long long)per_var[3]);
    return wfail(w, LV_SIZE,
                 "block %d (%dx%dx%d): %s record of %llu bytes at byte %zu fits neither "
                 "%llu (float32) nor %llu (float64)",
                 b->index, b->dims[0], b->dims[1], b->dims[2], what, (unsigned long long)v, w->pos,
                 (unsigned long long)per_var[0], (unsigned long long)per_var[1]);
}

/* Walk the whole file under layout *w->L.  Returns 0 (L->nblocks, L->end
 * set; visit called for each block in order, and its non-zero return stops
 * the walk and is returned) or -1 with w->level and w->why set. */
static int walk(walk_t *w, visit_fn visit, void *ctx)
{
    layout_t *L = w->L;
    const int be = L->be;
    size_t at;
    int64_t nb = 1;
    int any_live = 0;
    w->pos = 0;
    if (L->multi) {
        if (record(w, 4, &at, "block count", LV_STRUCT)) return -1;
        nb = get_i32(w->buf + at, be);
        if (nb < 1 || nb > CVR_PLOT3D_MAX_BLOCKS)
            return wfail(w, LV_STRUCT, "block count %lld is not in [1, %d]", (long long)nb,
                         CVR_PLOT3D_MAX_BLOCKS);
    }
    size_t dims_at;
    if (record(w, (uint64_t)(12 * nb), &dims_at, "dimensions", LV_STRUCT)) return -1;
    for (int64_t b = 0; b < nb; b++)
        for (int a = 0; a < 3; a++) {
            int32_t d = get_i32(w->buf + dims_at + 12 * (size_t)b + 4 * (size_t)a, be);
            if (d < 1 || d > CVR_MAX_DIM) {
                char blk[32] = "";
                if (L->multi) snprintf(blk, sizeof blk, "block %lld: ", (long long)b);
                return wfail(w, LV_DIMS, "%sdimension %c = %ld is %s", blk, "ijk"[a], (long)d,
                             d < 0 ? "negative" : d == 0 ? "zero" : "larger than the maximum");
            }
        }
    w->header_ok = 1;

    /* The whole size this layout needs (saturating: a header may claim
     * 2^60 vertices), checked before walking any data record so that a
     * truncated file gets one message in whole-file terms. */
    {
        const uint64_t m2 = 2 * (uint64_t)L->markers;
        uint64_t need = w->pos, total_n = 0;
        for (int64_t b = 0; b < nb; b++) {
            uint64_t n = 1, rec, per;
            for (int a = 0; a < 3; a++)
                n *= (uint64_t)get_i32(w->buf + dims_at + 12 * (size_t)b + 4 * (size_t)a, be);
            if (__builtin_add_overflow(total_n, n, &total_n)) total_n = UINT64_MAX;
            if (L->kind == 'X') {
                per = 3 * (uint64_t)L->prec + (L->iblank ? 4 : 0);
                if (__builtin_mul_overflow(n, per, &rec) || __builtin_add_overflow(rec, m2, &rec))
                    rec = UINT64_MAX;
            } else {
                per = 5 * (uint64_t)L->prec;
                if (__builtin_mul_overflow(n, per, &rec) ||
                    __builtin_add_overflow(rec, 2 * m2 + 4 * (uint64_t)L->prec, &rec))
                    rec = UINT64_MAX;
            }
            if (__builtin_add_overflow(need, rec, &need)) need = UINT64_MAX;
        }
        w->need = need;
        if (nb == 1)
            snprintf(w->shape, sizeof w->shape, "%dx%dx%d %s %s", get_i32(w->buf + dims_at, be),
                     get_i32(w->buf + dims_at + 4, be), get_i32(w->buf + dims_at + 8, be),
                     L->prec == 8 ? "float64" : "float32",
                     L->kind == 'Q' ? "Q" : L->iblank ? "XYZ+IBLANK" : "XYZ");
        else
            snprintf(w->shape, sizeof w->shape, "%lld blocks (%llu vertices) of %s %s",
                     (long long)nb, (unsigned long long)total_n,
                     L->prec == 8 ? "float64" : "float32",
                     L->kind == 'Q' ? "Q" : L->iblank ? "XYZ+IBLANK" : "XYZ");
        if (need == UINT64_MAX)
            return wfail(w, LV_SIZE, "%s: needs more bytes than any file holds, the file has %zu",
                         w->shape, w->len);
        if (need > w->len)
            return wfail(w, LV_SIZE, "%s: needs %llu bytes but the file has %zu (truncated)",
                         w->shape, (unsigned long long)need, w->len);
    }

    for (int64_t b = 0; b < nb; b++) {
        block_loc_t loc = { .index = (int)b };
        for (int a = 0; a < 3; a++)
            loc.dims[a] = get_i32(w->buf + dims_at + 12 * (size_t)b + 4 * (size_t)a, be);
        loc.n = (int64_t)loc.dims[0] * loc.dims[1] * loc.dims[2]; /* <= 2^60 */
        const uint64_t n = (uint64_t)loc.n;
        if (L->kind == 'X') {
            uint64_t var[4], need;
            const uint64_t per[4] = { 12, 16, 24, 28 };
            for (int i = 0; i < 4; i++)
                if (__builtin_mul_overflow(n, per[i], &var[i])) var[i] = UINT64_MAX;
            need = var[(L->prec == 8 ? 2 : 0) + (L->iblank ? 1 : 0)];
            if (need == UINT64_MAX)
                return wfail(w, LV_SIZE, "block %lld: %dx%dx%d vertices need more bytes than "
                             "any file holds (%zu bytes)", (long long)b, loc.dims[0], loc.dims[1],
                             loc.dims[2], w->len);
            if (data_marker_mismatch(w, &loc, var, 4, "xyz")) return -1;
            char what[64];
            snprintf(what, sizeof what, "block %lld (%dx%dx%d) xyz%s", (long long)b, loc.dims[0],
                     loc.dims[1], loc.dims[2], L->iblank ? "+IBLANK" : "");
            if (record(w, need, &loc.data, what, LV_SIZE)) return -1;
            if (L->iblank) {
                const uint8_t *ib = w->buf + loc.data + 3 * (size_t)L->prec * (size_t)n;
                for (uint64_t v = 0; v < n; v++) {
                    int32_t x = get_i32(ib + 4 * v, be);
                    any_live |= x != 0;
                    if (x <= -IBLANK_LIMIT || x >= IBLANK_LIMIT)
                        return wfail(w, LV_CONTENT,
                                     "block %lld: IBLANK %ld at vertex %llu is not a blanking "
                                     "value (no IBLANK in this file?)",
                                     (long long)b, (long)x, (unsigned long long)v);
                }
            }
        } else {
            uint64_t var[2];
            if (__builtin_mul_overflow(n, 20, &var[0])) var[0] = UINT64_MAX;
            if (__builtin_mul_overflow(n, 40, &var[1])) var[1] = UINT64_MAX;
            uint64_t need = var[L->prec == 8];
            if (need == UINT64_MAX)
                return wfail(w, LV_SIZE, "block %lld: %dx%dx%d vertices need more bytes than "
                             "any file holds (%zu bytes)", (long long)b, loc.dims[0], loc.dims[1],
                             loc.dims[2], w->len);
            char what[64];
            snprintf(what, sizeof what, "block %lld Q header", (long long)b);
            uint64_t hv[2] = { 16, 32 };
            if (data_marker_mismatch(w, &loc, hv, 2, "Q header")) return -1;
            if (record(w, 4 * (uint64_t)L->prec, &loc.qhead, what, LV_SIZE)) return -1;
            snprintf(what, sizeof what, "block %lld (%dx%dx%d) Q data", (long long)b, loc.dims[0],
                     loc.dims[1], loc.dims[2]);
            if (data_marker_mismatch(w, &loc, var, 2, "Q data")) return -1;
            if (record(w, need, &loc.data, what, LV_SIZE)) return -1;
        }
        if (visit) {
            int rc = visit(ctx, L, w->buf, &loc);
            if (rc) return rc;
        }
    }
    /* An IBLANK array that blanks every vertex is far more likely zero
     * padding (or zero data) misread as one than a grid with nothing in it. */
    if (L->kind == 'X' && L->iblank && !any_live)
        return wfail(w, LV_CONTENT, "every IBLANK value is 0 (every vertex a hole): "
                     "not an IBLANK array?");
    L->nblocks = (int)nb;
    L->end = w->pos;
    return 0;
}

static int all_zero(const uint8_t *p, size_t n)
{
    for (size_t i = 0; i < n; i++)
        if (p[i]) return 0;
    return 1;
}

/* A count is plausible as a first int (a dimension, block count or marker). */
static int plausible(uint32_t v) { return v >= 1 && v <= (uint32_t)CVR_MAX_DIM; }

/* Find the layout of buf.  kind 'X' or 'Q', or 0 for either (probe).
 * Accepted: a layout whose blocks all fit; the bytes after them must be zero
 * when there are no record markers.  Why: nothing else delimits the data, and
 * a truncated IBLANK or float64 file reads as a complete file of a smaller
 * layout followed by its remains (which are not zeros); padding is zeros
 * (bluntfinq.bin: 484).  Choice: an exact fit wins; else the layout that ends
 * earliest, because a larger layout ending inside the zero padding would
 * swallow padding as data (on a small grid 484 zero bytes can hold a whole
 * IBLANK array, or the tail of a float64 reading); ties go to the first
 * tried.  Returns 0 and *out, or CVR_EFORMAT with the explanation of the
 * layout that got furthest. */
static int detect(const uint8_t *buf, size_t len, const char *name, int kind, layout_t *out,
                  cvr_err_t *err)
{
    if (len < 12)
        return cvr_err_set(err, CVR_EFORMAT, name, "%s: %zu bytes is too short for a PLOT3D %s file",
                           name, len, kind ? kind_name(kind) : "XYZ or Q");
    /* Try the byte order that makes the first int a plausible count first,
     * so that messages about garbage speak of the likelier reading. */
    int be_first = plausible(get_u32(buf, 1)) || !plausible(get_u32(buf, 0));
    const int kinds[2] = { kind ? kind : 'X', kind ? 0 : 'Q' };
    int found = 0, best_level = 0, framed = 0;
    uint64_t best_miss = 0;
    uint64_t best_trailing = 0;
    char why[256] = "";
    for (int ki = 0; ki < 2 && kinds[ki]; ki++)
        for (int mi = 1; mi <= 3; mi++) /* markers 4, 8, then none (see framed) */
            for (int e = 0; e < 2; e++)
                for (int multi = 0; multi < 2; multi++)
                    for (int pi = 0; pi < 2; pi++)
                        for (int ib = 0; ib < (kinds[ki] == 'X' ? 2 : 1); ib++) {
                            layout_t L = { .kind = kinds[ki], .be = e == 0 ? be_first : !be_first,
                                           .markers = (mi % 3) * 4, .multi = multi,
                                           .prec = pi ? 8 : 4, .iblank = ib };
                            walk_t w = { .buf = (const uint8_t *)buf, .len = len, .L = &L };
                            int rc;
                            if (!L.markers && framed) {
                                /* Leading records framed by matching markers around a
                                 * plausible header: a Fortran file, whatever else its
                                 * first bytes could be read as ("4 3 4" is the framing of a
                                 * 3-block header, and also dims). */
                                rc = wfail(&w, LV_STRUCT, "record markers frame the header");
                            } else {
                                rc = walk(&w, NULL, NULL);
                                if (L.markers && w.header_ok) framed = 1;
                            }
                            if (!rc) {
                                uint64_t trailing = len - L.end;
                                if (trailing && !L.markers && !all_zero(buf + L.end, trailing)) {
                                    rc = wfail(&w, LV_CONTENT,
                                               "%s: ends at byte %llu but %llu bytes follow "
                                               "that are not zero padding (truncated, or "
                                               "another layout?)",
                                               w.shape, (unsigned long long)L.end,
                                               (unsigned long long)trailing);
                                } else if (!found || (best_trailing && (trailing == 0 ||
                                                                        trailing > best_trailing))) {
                                    found = 1;
                                    best_trailing = trailing;
                                    *out = L;
                                }
                            }
                            /* The explanation: among layouts whose header made sense,
                             * the one whose size is nearest the file's (a truncated
                             * IBLANK file is best explained by the IBLANK layout, not
                             * by a smaller one that fits but leaves junk); else the
                             * one that got furthest; ties go to the first tried. */
                            if (rc && !found) {
                                int better;
                                uint64_t miss = 0;
                                if (w.level >= LV_SIZE) {
                                    miss = w.need > len ? w.need - len : len - w.need;
                                    better = best_level < LV_SIZE || miss < best_miss;
                                } else {
                                    better = best_level < LV_SIZE && w.level > best_level;
                                }
                                if (better) {
                                    best_level = w.level;
                                    best_miss = miss;
                                    memcpy(why, w.why, sizeof why);
                                }
                            }
                        }
    if (found) return 0;
    return cvr_err_set(err, CVR_EFORMAT, name, "%s: not a valid PLOT3D %s file: %s", name,
                       kind ? kind_name(kind) : "XYZ or Q", why);
}

/* ------------------------------------------------------------------------ */
/* Loading                                                                   */
/* ------------------------------------------------------------------------ */

/* Every block's location, in order (L->nblocks of them, known from detect). */
typedef struct locs {
    block_loc_t *loc;
    int          n, cap;
} locs_t;

static int locs_visit(void *ctx, const layout_t *L, const uint8_t *buf, const block_loc_t *loc)
{
    (void)L;
    (void)buf;
    locs_t *p = ctx;
    if (p->n < p->cap) p->loc[p->n++] = *loc;
    return 0;
}

/* Locations of all L->nblocks blocks (the walk was validated by detect()).
 * Returns a malloc'ed array, or NULL when out of memory or inconsistent. */
static block_loc_t *locate_all(const uint8_t *buf, size_t len, layout_t *L)
{
    locs_t p = { .loc = malloc((size_t)L->nblocks * sizeof *p.loc), .cap = L->nblocks };
    if (!p.loc) return NULL;
    walk_t w = { .buf = buf, .len = len, .L = L };
    if (walk(&w, locs_visit, &p) != 0 || p.n != L->nblocks) {
        free(p.loc);
        return NULL;
    }
    return p.loc;
}

/* float64 -> float32 for stored values: must stay finite. */
static inline int to_f32(double v, float *out)
{
    float f = (float)v;
    *out = f;
    return isfinite(f);
}

/* Derived values are finite doubles that may exceed float32 (a momentum
 * over a denormal density): saturate rather than store an Inf the renderer
 * would have to special-case. */
static inline float sat_f32(double v)
{
    if (v > FLT_MAX) return FLT_MAX;
    if (v < -FLT_MAX) return -FLT_MAX;
    return (float)v;
}

/* One block of the file into a new owning grid: xyz (and IBLANK) from
 * block bx of the XYZ file, the Q arrays and derived fields from block bq
 * of the Q file when qb is non-NULL.  Returns 0 and *out, or a code with a
 * message naming the file and the block. */
static int load_block(const uint8_t *xb, const layout_t *LX, const block_loc_t *bx, const char *xyz_name,
                      const uint8_t *qb, const layout_t *LQ, const block_loc_t *bq, const char *q_name,
                      int iblank, cvr_grid_t **out, cvr_err_t *err)
{
    cvr_grid_t *g = NULL;
    int rc = cvr_grid_create(bx->dims, qb ? 7 : 0, q_names, LX->iblank && iblank == CVR_IBLANK_HONOR, &g, err);
    if (rc) return rc;
    const int b = bx->index;
    const int64_t n = bx->n;
    const int px = LX->prec, bex = LX->be;
    for (int a = 0; a < 3; a++) {
        const uint8_t *src = xb + bx->data + (size_t)a * (size_t)px * (size_t)n;
        for (int64_t v = 0; v < n; v++)
            if (CVR_UNLIKELY(!to_f32(get_real(src + (size_t)px * (size_t)v, px, bex),
                                     &g->xyz[3 * v + a]))) {
                rc = cvr_err_set(err, CVR_ENONFINITE, xyz_name,
                                 "%s: block %d: %c of vertex %lld is %g (not a finite float32)",
                                 xyz_name, b, "xyz"[a], (long long)v,
                                 get_real(src + (size_t)px * (size_t)v, px, bex));
                goto fail;
            }
    }
    if (g->blank) {
        const uint8_t *src = xb + bx->data + 3 * (size_t)px * (size_t)n;
        for (int64_t v = 0; v < n; v++) g->blank[v] = get_i32(src + 4 * (size_t)v, bex) != 0;
    }

    if (qb) {
        const int pq = LQ->prec, beq = LQ->be;
        const size_t stride = (size_t)pq * (size_t)n;
        const uint8_t *src = qb + bq->data;
        float *f[7];
        for (int i = 0; i < 7; i++) f[i] = g->fields[i].values;
        for (int64_t v = 0; v < n; v++) {
            double d[5];
            for (int i = 0; i < 5; i++) {
                d[i] = get_real(src + (size_t)i * stride + (size_t)pq * (size_t)v, pq, beq);
                if (CVR_UNLIKELY(!to_f32(d[i], &f[i][v]))) {
                    rc = cvr_err_set(err, CVR_ENONFINITE, q_name,
                                     "%s: block %d: %s of vertex %lld is %g (not a finite float32)",
                                     q_name, b, q_names[i], (long long)v, d[i]);
                    goto fail;
                }
            }
            const double m2 = d[1] * d[1] + d[2] * d[2] + d[3] * d[3];
            double p = 0.0, vm = 0.0; /* density 0: no meaningful value, keep 0 */
            if (d[0] != 0.0) {
                p = (GAMMA - 1.0) * (d[4] - 0.5 * m2 / d[0]);
                vm = sqrt(m2) / d[0];
            }
            f[5][v] = sat_f32(p);
            f[6][v] = sat_f32(vm);
        }
    }
    cvr_grid_update_bounds(g);
    cvr_grid_update_ranges(g);
    *out = g;
    return 0;
fail:
    cvr_grid_destroy(g);
    return rc;
}

/* The blocks want[0..nwant) (NULL: opts->block, or every block) of the
 * pair in memory. */
static int load_list_mem(const void *xyz, size_t xyz_len, const char *xyz_name, const void *q, size_t q_len,
                         const char *q_name, const cvr_plot3d_opts_t *opts, const int *want, int nwant,
                         cvr_blocks_t *out, cvr_err_t *err)
{
    cvr_plot3d_opts_t o = { 0, CVR_IBLANK_HONOR, 0 };
    if (opts) o = *opts;
    if (!xyz_name) xyz_name = "xyz";
    if (!q_name) q_name = "q";
    if (!xyz || !out)
        return cvr_err_set(err, CVR_EINVAL, "xyz", "cvr_plot3d_load_blocks_mem: no XYZ buffer");
    if (o.max_vertices <= 0) o.max_vertices = CVR_DEFAULT_MAX_VERTICES;
    if (o.iblank != CVR_IBLANK_HONOR && o.iblank != CVR_IBLANK_IGNORE)
        return cvr_err_set(err, CVR_EINVAL, "iblank", "%s: iblank mode %d is not honor or ignore",
                           xyz_name, o.iblank);
    if (o.block < CVR_PLOT3D_ALL_BLOCKS)
        return cvr_err_set(err, CVR_EINVAL, "block", "%s: block %d is negative", xyz_name, o.block);

    const uint8_t *xb = xyz, *qb = q;
    layout_t LX, LQ;
    int rc = detect(xb, xyz_len, xyz_name, 'X', &LX, err);
    if (rc) return rc;
    if (o.block >= LX.nblocks)
        return cvr_err_set(err, CVR_EINVAL, "block", "%s: block %d does not exist (%d block%s)",
                           xyz_name, o.block, LX.nblocks, LX.nblocks == 1 ? "" : "s");
    int range[CVR_MAX_BLOCKS];
    if (!want) {
        const int first = o.block >= 0 ? o.block : 0, last = o.block >= 0 ? o.block : LX.nblocks - 1;
        if (last - first + 1 > CVR_MAX_BLOCKS)
            return cvr_err_set(err, CVR_ELIMIT, "block",
                               "%s: %d blocks exceeds the limit max_blocks=%d (load one with \"block\")",
                               xyz_name, LX.nblocks, CVR_MAX_BLOCKS);
        nwant = last - first + 1;
        for (int i = 0; i < nwant; i++) range[i] = first + i;
        want = range;
    } else {
        if (nwant < 1 || nwant > CVR_MAX_BLOCKS)
            return cvr_err_set(err, CVR_ELIMIT, "block", "%s: %d blocks asked for (1..%d)", xyz_name, nwant,
                               CVR_MAX_BLOCKS);
        for (int i = 0; i < nwant; i++)
            if (want[i] < 0 || want[i] >= LX.nblocks)
                return cvr_err_set(err, CVR_EINVAL, "block", "%s: block %d does not exist (%d block%s)", xyz_name,
                                   want[i], LX.nblocks, LX.nblocks == 1 ? "" : "s");
    }
    if (qb) {
        rc = detect(qb, q_len, q_name, 'Q', &LQ, err);
        if (rc) return rc;
        if (LQ.nblocks != LX.nblocks)
            return cvr_err_set(err, CVR_EFORMAT, q_name, "%s: %d block%s but %s has %d",
                               q_name, LQ.nblocks, LQ.nblocks == 1 ? "" : "s", xyz_name,
                               LX.nblocks);
    }
    block_loc_t *lx = locate_all(xb, xyz_len, &LX), *lq = qb ? locate_all(qb, q_len, &LQ) : NULL;
    if (!lx || (qb && !lq)) {
        rc = cvr_err_set(err, CVR_ENOMEM, xyz_name, "%s: out of memory for the block table", xyz_name);
        goto done;
    }
    /* Every size is checked before anything is allocated: the blocks
     * loaded together are bounded by max_vertices as one grid. */
    int64_t total = 0;
    for (int i = 0; i < nwant; i++) {
        const int b = want[i];
        int64_t d64[3] = { lx[b].dims[0], lx[b].dims[1], lx[b].dims[2] };
        if ((rc = cvr_grid_check_dims(d64, o.max_vertices, xyz_name, err))) goto done;
        total += lx[b].n;
        if (total > o.max_vertices) {
            rc = cvr_err_set(err, CVR_ELIMIT, xyz_name,
                             "%s: blocks %d..%d hold more than the limit max_vertices=%lld vertices",
                             xyz_name, want[0], b, (long long)o.max_vertices);
            goto done;
        }
        if (qb && memcmp(lq[b].dims, lx[b].dims, sizeof lx[b].dims)) {
            rc = cvr_err_set(err, CVR_EFORMAT, q_name,
                             "%s: block %d is %dx%dx%d but %dx%dx%d in %s", q_name, b,
                             lq[b].dims[0], lq[b].dims[1], lq[b].dims[2], lx[b].dims[0], lx[b].dims[1],
                             lx[b].dims[2], xyz_name);
            goto done;
        }
    }
    cvr_blocks_t set;
    cvr_blocks_init(&set);
    for (int i = 0; i < nwant && !rc; i++) {
        const int b = want[i];
        cvr_grid_t *g = NULL;
        rc = load_block(xb, &LX, &lx[b], xyz_name, qb, &LQ, qb ? &lq[b] : NULL, q_name, o.iblank, &g, err);
        if (!rc) rc = cvr_blocks_add(&set, g, xyz_name, err);
    }
    if (rc) cvr_blocks_free(&set);
    else *out = set;
done:
    free(lx);
    free(lq);
    return rc;
}

int cvr_plot3d_load_blocks_mem(const void *xyz, size_t xyz_len, const char *xyz_name,
                               const void *q, size_t q_len, const char *q_name,
                               const cvr_plot3d_opts_t *opts, cvr_blocks_t *out, cvr_err_t *err)
{
    return load_list_mem(xyz, xyz_len, xyz_name, q, q_len, q_name, opts, NULL, 0, out, err);
}

int cvr_plot3d_load_mem(const void *xyz, size_t xyz_len, const char *xyz_name,
                        const void *q, size_t q_len, const char *q_name,
                        const cvr_plot3d_opts_t *opts, cvr_grid_t **out, cvr_err_t *err)
{
    cvr_plot3d_opts_t o = { 0, CVR_IBLANK_HONOR, 0 };
    if (opts) o = *opts;
    if (o.block < 0)
        return cvr_err_set(err, CVR_EINVAL, "block", "%s: block %d is negative", xyz_name ? xyz_name : "xyz",
                           o.block);
    if (!out) return cvr_err_set(err, CVR_EINVAL, "xyz", "cvr_plot3d_load_mem: no output");
    cvr_blocks_t set;
    int rc = cvr_plot3d_load_blocks_mem(xyz, xyz_len, xyz_name, q, q_len, q_name, &o, &set, err);
    if (rc) return rc;
    *out = set.b[0];
    set.owned = 0;   /* the one block is the caller's now */
    cvr_blocks_free(&set);
    return 0;
}

/* The largest file worth reading for max_vertices: the widest encoding is a
 * float64 Q file, 40 bytes per vertex; 64 KiB covers headers and padding. */
static int64_t file_cap(int64_t max_vertices)
{
    if (max_vertices > (MAX_FILE_BYTES - 65536) / 40) return MAX_FILE_BYTES;
    return 65536 + 40 * max_vertices;
}

/* Read the file pair whole (bounded by what max_vertices could need). */
static int read_pair(const char *xyz_path, const char *q_path, const cvr_plot3d_opts_t *opts, char **xb,
                     size_t *xl, char **qb, size_t *ql, cvr_err_t *err)
{
    int64_t maxv = opts && opts->max_vertices > 0 ? opts->max_vertices : CVR_DEFAULT_MAX_VERTICES;
    *xb = *qb = NULL;
    *xl = *ql = 0;
    int rc = cvr_file_read(xyz_path, file_cap(maxv), xb, xl, err);
    if (rc) return rc;
    if (q_path && (rc = cvr_file_read(q_path, file_cap(maxv), qb, ql, err))) {
        free(*xb);
        *xb = NULL;
    }
    return rc;
}

int cvr_plot3d_load(const char *xyz_path, const char *q_path, const cvr_plot3d_opts_t *opts,
                    cvr_grid_t **out, cvr_err_t *err)
{
    if (!xyz_path || !out)
        return cvr_err_set(err, CVR_EINVAL, "xyz", "cvr_plot3d_load: no XYZ path");
    char *xb, *qb;
    size_t xl, ql;
    int rc = read_pair(xyz_path, q_path, opts, &xb, &xl, &qb, &ql, err);
    if (rc) return rc;
    rc = cvr_plot3d_load_mem(xb, xl, xyz_path, qb, ql, q_path, opts, out, err);
    free(qb);
    free(xb);
    return rc;
}

int cvr_plot3d_load_blocks(const char *xyz_path, const char *q_path, const cvr_plot3d_opts_t *opts,
                           cvr_blocks_t *out, cvr_err_t *err)
{
    if (!xyz_path || !out)
        return cvr_err_set(err, CVR_EINVAL, "xyz", "cvr_plot3d_load_blocks: no XYZ path");
    char *xb, *qb;
    size_t xl, ql;
    int rc = read_pair(xyz_path, q_path, opts, &xb, &xl, &qb, &ql, err);
    if (rc) return rc;
    rc = cvr_plot3d_load_blocks_mem(xb, xl, xyz_path, qb, ql, q_path, opts, out, err);
    free(qb);
    free(xb);
    return rc;
}

/* A file mapped read-only (only the pages the reader touches are read). */
static int map_file(const char *path, int64_t cap, const uint8_t **buf, size_t *len, cvr_err_t *err)
{
    int fd = open(path, O_RDONLY | O_CLOEXEC);
    struct stat sb;
    if (fd < 0) return cvr_err_set(err, CVR_EIO, path, "%s: %s", path, strerror(errno));
    if (fstat(fd, &sb) || !S_ISREG(sb.st_mode) || sb.st_size <= 0 || sb.st_size > cap) {
        close(fd);
        return cvr_err_set(err, CVR_EIO, path, "%s: not a regular file of 1..%lld bytes", path, (long long)cap);
    }
    void *p = mmap(NULL, (size_t)sb.st_size, PROT_READ, MAP_PRIVATE, fd, 0);
    close(fd);
    if (p == MAP_FAILED) return cvr_err_set(err, CVR_EIO, path, "%s: mmap: %s", path, strerror(errno));
    *buf = p, *len = (size_t)sb.st_size;
    return 0;
}

int cvr_plot3d_load_chosen(const char *xyz_path, const char *q_path, const cvr_plot3d_opts_t *opts,
                           const int *want, int nwant, cvr_blocks_t *out, cvr_err_t *err)
{
    if (!xyz_path || !out || !want)
        return cvr_err_set(err, CVR_EINVAL, "xyz", "cvr_plot3d_load_chosen: no XYZ path or blocks");
    const int64_t cap = file_cap(opts && opts->max_vertices > 0 ? opts->max_vertices : CVR_DEFAULT_MAX_VERTICES);
    const uint8_t *xb = NULL, *qb = NULL;
    size_t xl = 0, ql = 0;
    int rc = map_file(xyz_path, cap, &xb, &xl, err);
    if (!rc && q_path && (rc = map_file(q_path, cap, &qb, &ql, err))) qb = NULL;
    if (!rc) rc = load_list_mem(xb, xl, xyz_path, qb, ql, q_path, opts, want, nwant, out, err);
    if (xb) munmap((void *)xb, xl);
    if (qb) munmap((void *)qb, ql);
    return rc;
}

/* ------------------------------------------------------------------------ */
/* Probe and print                                                           */
/* ------------------------------------------------------------------------ */

static int info_visit(void *ctx, const layout_t *L, const uint8_t *buf, const block_loc_t *loc)
{
    cvr_plot3d_info_t *info = ctx;
    const int p = L->prec, be = L->be;
    const size_t n = (size_t)loc->n;
    int narr = L->kind == 'Q' ? 5 : 3;
    if (loc->index < CVR_PLOT3D_MAX_BLOCKS)
        memcpy(info->dims[loc->index], loc->dims, sizeof loc->dims);
    for (int a = 0; a < narr; a++) {
        const uint8_t *src = buf + loc->data + (size_t)a * (size_t)p * n;
        double *r = info->ranges[a];
        for (size_t v = 0; v < n; v++) {
            double x = get_real(src + (size_t)p * v, p, be);
            if (!isfinite(x)) continue;
            if (x < r[0]) r[0] = x;
            if (x > r[1]) r[1] = x;
        }
    }
    if (L->kind == 'X' && L->iblank) {
        const uint8_t *src = buf + loc->data + 3 * (size_t)p * n;
        for (size_t v = 0; v < n; v++) {
            int32_t x = get_i32(src + 4 * v, be);
            if (x > 0) info->iblank_pos++;
            else if (x == 0) info->iblank_zero++;
            else info->iblank_neg++;
        }
    }
    if (L->kind == 'Q' && loc->index == 0)
        for (int i = 0; i < 4; i++) info->q_header[i] = get_real(buf + loc->qhead + (size_t)i * (size_t)p, p, be);
    return 0;
}

int cvr_plot3d_probe(const char *path, cvr_plot3d_info_t *info, cvr_err_t *err)
{
    if (!path || !info) return cvr_err_set(err, CVR_EINVAL, "path", "cvr_plot3d_probe: no path");
    char *buf = NULL;
    size_t len = 0;
    int rc = cvr_file_read(path, file_cap(CVR_DEFAULT_MAX_VERTICES), &buf, &len, err);
    if (rc) return rc;
    layout_t L;
    rc = detect((const uint8_t *)buf, len, path, 0, &L, err);
    if (rc) goto done;
    memset(info, 0, sizeof *info);
    info->kind = L.kind;
    info->big_endian = L.be;
    info->record_markers = L.markers;
    info->multiblock = L.multi;
    info->nblocks = L.nblocks;
    info->precision = L.prec;
    info->has_iblank = L.kind == 'X' && L.iblank;
    info->nranges = L.kind == 'Q' ? 5 : 3;
    for (int a = 0; a < info->nranges; a++) {
        info->ranges[a][0] = INFINITY;
        info->ranges[a][1] = -INFINITY;
    }
    info->file_bytes = (int64_t)len;
    info->trailing_bytes = (int64_t)(len - L.end);
    walk_t w = { .buf = (const uint8_t *)buf, .len = len, .L = &L };
    walk(&w, info_visit, info);
    for (int a = 0; a < info->nranges; a++)
        if (info->ranges[a][0] > info->ranges[a][1]) info->ranges[a][0] = info->ranges[a][1] = 0;
done:
    free(buf);
    return rc;
}

void cvr_plot3d_print_info(FILE *f, const char *path, const cvr_plot3d_info_t *in)
{
    static const char *const xyz_names[3] = { "x", "y", "z" };
    static const char *const q_arrays[5] = { "density", "momentum_x", "momentum_y", "momentum_z",
                                             "energy" };
    int64_t total = 0;
    for (int b = 0; b < in->nblocks && b < CVR_PLOT3D_MAX_BLOCKS; b++)
        total += (int64_t)in->dims[b][0] * in->dims[b][1] * in->dims[b][2];
    fprintf(f, "%s: PLOT3D %s file, %lld bytes\n", path, in->kind == 'Q' ? "Q" : "XYZ",
            (long long)in->file_bytes);
    fprintf(f, "  encoding:   %s-endian, %s, %s, %s\n", in->big_endian ? "big" : "little",
            in->record_markers == 0 ? "no record markers"
                                    : in->record_markers == 4 ? "4-byte record markers"
                                                              : "8-byte record markers",
            in->multiblock ? "multi-block" : "single block (no block count)",
            in->precision == 8 ? "float64" : "float32");
    fprintf(f, "  blocks:     %d (%lld vertices)\n", in->nblocks, (long long)total);
    for (int b = 0; b < in->nblocks && b < CVR_PLOT3D_MAX_BLOCKS; b++)
        fprintf(f, "    block %d: %d x %d x %d\n", b, in->dims[b][0], in->dims[b][1],
                in->dims[b][2]);
    if (in->kind == 'X') {
        if (in->has_iblank)
            fprintf(f, "  IBLANK:     yes: %lld holes (= 0), %lld live (%lld > 0, %lld < 0: also in "
                    "another block)\n",
                    (long long)in->iblank_zero, (long long)(in->iblank_pos + in->iblank_neg),
                    (long long)in->iblank_pos, (long long)in->iblank_neg);
        else
            fprintf(f, "  IBLANK:     no\n");
    } else {
        fprintf(f, "  Q header:   mach %g, alpha %g, re %g, time %g\n", in->q_header[0],
                in->q_header[1], in->q_header[2], in->q_header[3]);
    }
    /* Enough digits to read, not to round-trip: this is for people. */
    const int digits = in->precision == 8 ? 12 : 7;
    for (int a = 0; a < in->nranges && a < 8; a++) {
        char label[32];
        snprintf(label, sizeof label, "%s:", in->kind == 'Q' ? q_arrays[a] : xyz_names[a]);
        fprintf(f, "  %-11s [%.*g, %.*g]\n", label, digits, in->ranges[a][0], digits,
                in->ranges[a][1]);
    }
    fprintf(f, "  trailing:   %lld bytes\n", (long long)in->trailing_bytes);
}
