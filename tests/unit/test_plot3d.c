/* test_plot3d.c - the PLOT3D reader against known answers.
 *
 * 1. The three NASA data sets from $CVR_DATA_DIR (tu_data_dir: where the
 *    directory does not exist parts 1, 3's real files and 4 are skipped, or
 *    fail with CVR_REQUIRE_DATA set):
 *    dims, ranges, IBLANK counts, Q headers, and every value checked against
 *    an independent big-endian decoder written here, derived fields included.
 * 2. Synthetic files in every encoding (byte order x markers none/4/8 x
 *    single/multi-block x float32/64 x IBLANK x trailing bytes), written by
 *    tests/fuzz/p3d_synth.h, through both the path and the memory API: exact.
 * 3. Malformed files: truncation at every offset, bad dims, bad block counts,
 *    Q/XYZ mismatches, garbage: a negative code, a message, *out untouched.
 * 4. `cvrd info` ($CVR_BUILD_ROOT/server/cvrd) on the six files and on errors.
 */
#include <errno.h>
#include <float.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include "blocks.h"
#include "plot3d.h"
#include "testutil.h"
#include "p3d_synth.h"

static char tmpdir[256];

/* ------------------------------------------------------------------------ */
/* Files and buffers                                                         */
/* ------------------------------------------------------------------------ */

static void spit(const char *path, const void *p, size_t n)
{
    FILE *f = fopen(path, "wb");
    if (!f || fwrite(p, 1, n, f) != n) {
        fprintf(stderr, "cannot write %s: %s\n", path, strerror(errno));
        exit(1);
    }
    fclose(f);
}

/* Independent big-endian decoding of the NASA files. */
static int32_t be_i32(const uint8_t *p)
{
    uint32_t u = ((uint32_t)p[0] << 24) | ((uint32_t)p[1] << 16) | ((uint32_t)p[2] << 8) | p[3];
    return (int32_t)u;
}

static float be_f32(const uint8_t *p)
{
    uint32_t u = ((uint32_t)p[0] << 24) | ((uint32_t)p[1] << 16) | ((uint32_t)p[2] << 8) | p[3];
    float f;
    memcpy(&f, &u, 4);
    return f;
}

static int close_rel(double a, double b, double tol)
{
    return fabs(a - b) <= tol * fmax(1.0, fmax(fabs(a), fabs(b)));
}

/* The derived fields, computed here from the five Q values. */
static void derive(double rho, double mx, double my, double mz, double e, double *p, double *vm)
{
    double m2 = mx * mx + my * my + mz * mz;
    if (rho == 0.0) {
        *p = *vm = 0.0;
        return;
    }
    *p = 0.4 * (e - 0.5 * m2 / rho);
    *vm = sqrt(m2) / rho;
}

static const char *const fnames[7] = { "density",  "momentum_x", "momentum_y", "momentum_z",
                                       "energy",   "pressure",   "velocity_magnitude" };

/* ------------------------------------------------------------------------ */
/* 1. The NASA data sets                                                     */
/* ------------------------------------------------------------------------ */

typedef struct real_set {
    const char *dir, *xyz, *q;
    int32_t     dims[3];
    int         iblank;
} real_set_t;

static const real_set_t real_sets[3] = {
    { "bluntfin", "bluntfinxyz.bin", "bluntfinq.bin", { 40, 32, 32 }, 0 },
    { "lox-post", "postxyz.bin", "postq.bin", { 38, 76, 38 }, 1 },
    { "combustor", "combxyz.bin", "combq.bin", { 57, 33, 25 }, 0 },
};

/* Every vertex of g against the raw bytes. */
static void check_against_raw(const real_set_t *s, const cvr_grid_t *g, const uint8_t *xb,
                              size_t xl, const uint8_t *qb, size_t ql)
{
    const int64_t n = (int64_t)s->dims[0] * s->dims[1] * s->dims[2];
    TU_CHECK(be_i32(xb) == s->dims[0] && be_i32(xb + 4) == s->dims[1] && be_i32(xb + 8) == s->dims[2],
             "%s raw header", s->xyz);
    TU_CHECK(xl == (size_t)(12 + 12 * n + (s->iblank ? 4 * n : 0)), "%s size %zu", s->xyz, xl);
    TU_CHECK(ql >= (size_t)(28 + 20 * n), "%s size %zu", s->q, ql);
    int64_t bad_xyz = 0, bad_q = 0, bad_derived = 0, bad_blank = 0;
    float lo[3] = { INFINITY, INFINITY, INFINITY }, hi[3] = { -INFINITY, -INFINITY, -INFINITY };
    for (int64_t v = 0; v < n; v++) {
        for (int a = 0; a < 3; a++) {
            float x = be_f32(xb + 12 + 4 * (a * n + v));
            if (g->xyz[3 * v + a] != x) bad_xyz++;
            lo[a] = fminf(lo[a], x);
            hi[a] = fmaxf(hi[a], x);
        }
        if (s->iblank) {
            int32_t ib = be_i32(xb + 12 + 12 * n + 4 * v);
            if (!g->blank || g->blank[v] != (ib != 0)) bad_blank++;   /* only 0 is a hole */
        }
        double d[5];
        for (int a = 0; a < 5; a++) {
            float x = be_f32(qb + 28 + 4 * (a * n + v));
            d[a] = x;
            if (g->fields[a].values[v] != x) bad_q++;
        }
        double p, vm;
        derive(d[0], d[1], d[2], d[3], d[4], &p, &vm);
        if (!close_rel(g->fields[5].values[v], p, 1e-6) || !close_rel(g->fields[6].values[v], vm, 1e-6))
            bad_derived++;
    }
    TU_CHECK(bad_xyz == 0, "%s: %lld xyz values differ from the raw file", s->xyz, (long long)bad_xyz);
    TU_CHECK(bad_q == 0, "%s: %lld Q values differ from the raw file", s->q, (long long)bad_q);
    TU_CHECK(bad_derived == 0, "%s: %lld derived values differ", s->q, (long long)bad_derived);
    TU_CHECK(bad_blank == 0, "%s: %lld blank flags differ", s->xyz, (long long)bad_blank);
    for (int a = 0; a < 3; a++)
        TU_CHECK(g->bounds[2 * a] == lo[a] && g->bounds[2 * a + 1] == hi[a], "%s bounds axis %d",
                 s->xyz, a);

    /* Spot values, spelled out: vertex (i,j,k) -> pressure, |v|. */
    const int64_t spots[4][3] = { { 0, 0, 0 }, { 1, 2, 3 }, { 17, 11, 5 },
                                  { s->dims[0] - 1, s->dims[1] - 1, s->dims[2] - 1 } };
    for (int t = 0; t < 4; t++) {
        int64_t v = cvr_grid_index(g, spots[t][0], spots[t][1], spots[t][2]);
        double rho = be_f32(qb + 28 + 4 * v), mx = be_f32(qb + 28 + 4 * (n + v)),
               my = be_f32(qb + 28 + 4 * (2 * n + v)), mz = be_f32(qb + 28 + 4 * (3 * n + v)),
               e = be_f32(qb + 28 + 4 * (4 * n + v));
        double p = 0.4 * (e - 0.5 * (mx * mx + my * my + mz * mz) / rho);
        double vm = sqrt(mx * mx + my * my + mz * mz) / rho;
        TU_CHECK(close_rel(g->fields[5].values[v], p, 1e-6), "%s pressure at %lld: %.9g vs %.9g",
                 s->q, (long long)v, g->fields[5].values[v], p);
        TU_CHECK(close_rel(g->fields[6].values[v], vm, 1e-6), "%s |v| at %lld: %.9g vs %.9g", s->q,
                 (long long)v, g->fields[6].values[v], vm);
    }
}

/* Calls fn on each of the three NASA sets under dir: its paths and their
 * contents (NULL where a file cannot be read), freed after the call. */
typedef void real_fn(int si, const real_set_t *s, const char *xp, const char *qp, const uint8_t *xb,
                     size_t xl, const uint8_t *qb, size_t ql);

static void each_real_set(const char *dir, real_fn *fn)
{
    for (int si = 0; si < 3; si++) {
        const real_set_t *s = &real_sets[si];
        char xp[1024], qp[1024];
        snprintf(xp, sizeof xp, "%s/%s/%s", dir, s->dir, s->xyz);
        snprintf(qp, sizeof qp, "%s/%s/%s", dir, s->dir, s->q);
        size_t xl = 0, ql = 0;
        uint8_t *xb = p3s_slurp(xp, &xl), *qb = p3s_slurp(qp, &ql);
        fn(si, s, xp, qp, xb, xl, qb, ql);
        free(xb);
        free(qb);
    }
}

/* One set through the path and memory APIs, swapped files, both probes. */
static void check_real_set(int si, const real_set_t *s, const char *xp, const char *qp, const uint8_t *xb,
                           size_t xl, const uint8_t *qb, size_t ql)
{
    TU_CHECK(xb && qb, "cannot read %s or %s: the NASA data is required", xp, qp);
    if (!xb || !qb) return;
    cvr_grid_t *g = NULL;
    cvr_err_t err;
    cvr_err_clear(&err);
    int rc = cvr_plot3d_load(xp, qp, NULL, &g, &err);
    TU_CHECK(rc == 0 && g, "%s: load failed: %d %s", s->dir, rc, err.msg);
    if (rc == 0) {
        TU_CHECK(!memcmp(g->dims, s->dims, sizeof s->dims), "%s dims %dx%dx%d", s->dir, g->dims[0],
                 g->dims[1], g->dims[2]);
        TU_CHECK(g->n_vertices == (int64_t)s->dims[0] * s->dims[1] * s->dims[2], "%s n", s->dir);
        TU_CHECK(g->nfields == 7, "%s nfields %d", s->dir, g->nfields);
        for (int f = 0; f < 7 && f < g->nfields; f++)
            TU_CHECK(!strcmp(g->fields[f].name, fnames[f]), "%s field %d is %s", s->dir, f,
                     g->fields[f].name);
        TU_CHECK((g->blank != NULL) == s->iblank, "%s blank %p", s->dir, (void *)g->blank);
        if (g->nfields == 7) check_against_raw(s, g, xb, xl, qb, ql);

        if (si == 0) { /* Blunt Fin: README density range */
            TU_CHECK(fabs(g->fields[0].range[0] - 0.1926) < 1e-6 &&
                     fabs(g->fields[0].range[1] - 4.9775) < 1e-6,
                     "bluntfin density range [%.7g, %.7g]", g->fields[0].range[0],
                     g->fields[0].range[1]);
        }
        if (si == 1) { /* LOX Post: 105412 IBLANK 1 and 4332 -1 (seam), all live; density 1 */
            int64_t live = 0, dead = 0;
            for (int64_t v = 0; g->blank && v < g->n_vertices; v++) {
                if (g->blank[v] == 1) live++;
                else if (g->blank[v] == 0) dead++;
            }
            TU_CHECK(live == 109744 && dead == 0, "lox blank: %lld live %lld blanked",
                     (long long)live, (long long)dead);
            TU_CHECK(g->fields[0].range[0] == 1.0f && g->fields[0].range[1] == 1.0f,
                     "lox density [%g, %g]", g->fields[0].range[0], g->fields[0].range[1]);
        }
        if (si == 2) /* Combustor: energy zero everywhere */
            TU_CHECK(g->fields[4].range[0] == 0.0f && g->fields[4].range[1] == 0.0f,
                     "combustor energy [%g, %g]", g->fields[4].range[0], g->fields[4].range[1]);
    }
    cvr_grid_destroy(g);

    /* The memory API gives the same grid; IBLANK ignore drops the mask. */
    cvr_plot3d_opts_t o = { .block = 0, .iblank = CVR_IBLANK_IGNORE };
    cvr_grid_t *g2 = NULL;
    rc = cvr_plot3d_load_mem(xb, xl, s->xyz, NULL, 0, NULL, &o, &g2, &err);
    TU_CHECK(rc == 0 && g2 && g2->blank == NULL && g2->nfields == 0, "%s ignore: %d %s", s->dir,
             rc, err.msg);
    cvr_grid_destroy(g2);

    /* The two files swapped are an error naming the file. */
    g2 = NULL;
    rc = cvr_plot3d_load_mem(qb, ql, s->q, NULL, 0, NULL, NULL, &g2, &err);
    TU_CHECK(rc == CVR_EFORMAT && g2 == NULL && strstr(err.msg, s->q), "%s as XYZ: %d %s", s->q,
             rc, err.msg);
    rc = cvr_plot3d_load_mem(xb, xl, s->xyz, xb, xl, s->xyz, NULL, &g2, &err);
    TU_CHECK(rc == CVR_EFORMAT && g2 == NULL, "%s as Q: %d %s", s->xyz, rc, err.msg);

    /* Probe both. */
    static cvr_plot3d_info_t in;
    rc = cvr_plot3d_probe(xp, &in, &err);
    TU_CHECK(rc == 0, "probe %s: %s", xp, err.msg);
    if (rc == 0) {
        TU_CHECK(in.kind == 'X' && in.big_endian == 1 && in.record_markers == 0 &&
                 in.multiblock == 0 && in.nblocks == 1 && in.precision == 4,
                 "%s encoding: kind %c be %d m %d mb %d nb %d p %d", s->xyz, in.kind,
                 in.big_endian, in.record_markers, in.multiblock, in.nblocks, in.precision);
        TU_CHECK(!memcmp(in.dims[0], s->dims, sizeof s->dims), "%s probe dims", s->xyz);
        TU_CHECK(in.has_iblank == s->iblank, "%s has_iblank %d", s->xyz, in.has_iblank);
        TU_CHECK(in.file_bytes == (int64_t)xl && in.trailing_bytes == 0, "%s bytes", s->xyz);
        TU_CHECK(in.nranges == 3, "%s nranges", s->xyz);
        if (si == 1)
            TU_CHECK(in.iblank_pos == 105412 && in.iblank_zero == 0 && in.iblank_neg == 4332,
                     "lox IBLANK counts %lld %lld %lld", (long long)in.iblank_pos,
                     (long long)in.iblank_zero, (long long)in.iblank_neg);
        else
            TU_CHECK(in.iblank_pos + in.iblank_zero + in.iblank_neg == 0, "%s counts", s->xyz);
    }
    rc = cvr_plot3d_probe(qp, &in, &err);
    TU_CHECK(rc == 0, "probe %s: %s", qp, err.msg);
    if (rc == 0) {
        TU_CHECK(in.kind == 'Q' && in.big_endian == 1 && in.record_markers == 0 &&
                 in.multiblock == 0 && in.nblocks == 1 && in.precision == 4,
                 "%s encoding", s->q);
        TU_CHECK(!memcmp(in.dims[0], s->dims, sizeof s->dims), "%s probe dims", s->q);
        TU_CHECK(in.nranges == 5, "%s nranges", s->q);
        TU_CHECK(in.file_bytes == (int64_t)ql, "%s file_bytes", s->q);
        for (int h = 0; h < 4; h++)
            TU_CHECK(in.q_header[h] == be_f32(qb + 12 + 4 * h), "%s q_header[%d] %g", s->q, h,
                     in.q_header[h]);
        if (si == 0) {
            TU_CHECK(in.trailing_bytes == 484, "bluntfinq trailing %lld",
                     (long long)in.trailing_bytes);
            TU_CHECK(fabs(in.q_header[0] - 2.95) < 1e-6 && in.q_header[1] == 0 &&
                     fabs(in.q_header[2] - 2.1e6) < 1, "bluntfin mach/alpha/re %g %g %g",
                     in.q_header[0], in.q_header[1], in.q_header[2]);
            TU_CHECK(fabs(in.ranges[0][0] - 0.1926) < 1e-6 && fabs(in.ranges[0][1] - 4.9775) < 1e-6,
                     "bluntfin probe density range");
        } else {
            TU_CHECK(in.trailing_bytes == 0, "%s trailing %lld", s->q, (long long)in.trailing_bytes);
        }
        if (si == 2)
            TU_CHECK(in.q_header[0] == 0 && in.q_header[1] == 0 && in.q_header[2] == 0 &&
                     in.q_header[3] == 0, "combustor Q header not all zero");
    }
}

static void test_real(void)
{
    const char *dir = tu_data_dir();
    if (!dir) return;
    each_real_set(dir, check_real_set);
}

/* ------------------------------------------------------------------------ */
/* 2. Synthetic files in every encoding                                      */
/* ------------------------------------------------------------------------ */

static const int32_t multi_dims[3][3] = { { 3, 4, 5 }, { 2, 2, 2 }, { 5, 3, 2 } };
static const int32_t single_dims[3] = { 4, 3, 5 };

static int make_blocks(p3s_block_t *blk, int multi)
{
    if (!multi) {
        p3s_block_make(&blk[0], single_dims[0], single_dims[1], single_dims[2], 1);
        return 1;
    }
    for (int b = 0; b < 3; b++)
        p3s_block_make(&blk[b], multi_dims[b][0], multi_dims[b][1], multi_dims[b][2], (uint32_t)b + 2);
    return 3;
}

static void enc_name(char *s, size_t n, const p3s_enc_t *e)
{
    snprintf(s, n, "%s-m%d-%s-f%d-%s-t%zu%s", e->be ? "be" : "le", e->markers,
             e->multi ? "multi" : "single", e->prec * 8, e->iblank ? "ib" : "noib", e->trailing,
             e->trailing_garbage ? "g" : "");
}

/* g must be block b exactly. */
static int grid_matches(const cvr_grid_t *g, const p3s_block_t *blk, int with_q, int q_prec,
                        int with_blank, const char *what)
{
    int before = tu_failures;
    TU_CHECK(!memcmp(g->dims, blk->dims, sizeof blk->dims), "%s dims %dx%dx%d", what, g->dims[0],
             g->dims[1], g->dims[2]);
    TU_CHECK(g->n_vertices == blk->n, "%s n", what);
    if (tu_failures != before) return 0;
    int64_t bad = 0;
    for (int64_t v = 0; v < blk->n; v++)
        for (int a = 0; a < 3; a++)
            if (g->xyz[3 * v + a] != (float)blk->xyz[a][v]) bad++;
    TU_CHECK(bad == 0, "%s: %lld xyz values differ", what, (long long)bad);
    TU_CHECK((g->blank != NULL) == with_blank, "%s blank %p", what, (void *)g->blank);
    if (g->blank) {
        bad = 0;
        for (int64_t v = 0; v < blk->n; v++)
            if (g->blank[v] != (blk->ib[v] != 0)) bad++;   /* 1, 2, -1, -3 live */
        TU_CHECK(bad == 0, "%s: %lld blank flags differ", what, (long long)bad);
    }
    TU_CHECK(g->nfields == (with_q ? 7 : 0), "%s nfields %d", what, g->nfields);
    if (with_q && g->nfields == 7) {
        bad = 0;
        int64_t bad_d = 0;
        for (int64_t v = 0; v < blk->n; v++) {
            for (int a = 0; a < 5; a++)
                if (g->fields[a].values[v] != (float)blk->q[a][v]) bad++;
            double d[5], p, vm; /* from the values as stored in the file */
            for (int a = 0; a < 5; a++) d[a] = q_prec == 4 ? (double)(float)blk->q[a][v] : blk->q[a][v];
            derive(d[0], d[1], d[2], d[3], d[4], &p, &vm);
            if (!close_rel(g->fields[5].values[v], p, 1e-6) ||
                !close_rel(g->fields[6].values[v], vm, 1e-6))
                bad_d++;
        }
        TU_CHECK(bad == 0, "%s: %lld Q values differ", what, (long long)bad);
        TU_CHECK(bad_d == 0, "%s: %lld derived values differ", what, (long long)bad_d);
        /* density 0 at vertex 3: derived values 0, not NaN/Inf */
        TU_CHECK(blk->n > 3 && g->fields[5].values[3] == 0.0f && g->fields[6].values[3] == 0.0f,
                 "%s density-0 guard: %g %g", what, g->fields[5].values[3], g->fields[6].values[3]);
        for (int f = 0; f < 7; f++)
            TU_CHECK(cvr_all_finite(g->fields[f].values, g->n_vertices, NULL), "%s field %d finite",
                     what, f);
    }
    float lo = INFINITY, hi = -INFINITY;
    for (int64_t v = 0; v < blk->n; v++) {
        lo = fminf(lo, (float)blk->xyz[0][v]);
        hi = fmaxf(hi, (float)blk->xyz[0][v]);
    }
    TU_CHECK(g->bounds[0] == lo && g->bounds[1] == hi, "%s x bounds", what);
    return tu_failures == before;
}

static void check_probe(const char *path, const p3s_enc_t *e, int kind, const p3s_block_t *blk,
                        int nb, size_t len)
{
    static cvr_plot3d_info_t in;
    cvr_err_t err;
    int rc = cvr_plot3d_probe(path, &in, &err);
    TU_CHECK(rc == 0, "probe %s: %s", path, err.msg);
    if (rc) return;
    TU_CHECK(in.kind == kind, "%s kind %c", path, in.kind);
    TU_CHECK(in.big_endian == e->be && in.record_markers == e->markers && in.multiblock == e->multi &&
             in.precision == e->prec, "%s encoding be %d m %d mb %d p %d", path, in.big_endian,
             in.record_markers, in.multiblock, in.precision);
    TU_CHECK(in.nblocks == nb, "%s nblocks %d", path, in.nblocks);
    for (int b = 0; b < nb && b < in.nblocks; b++)
        TU_CHECK(!memcmp(in.dims[b], blk[b].dims, sizeof blk[b].dims), "%s block %d dims", path, b);
    TU_CHECK(in.file_bytes == (int64_t)len && in.trailing_bytes == (int64_t)e->trailing,
             "%s bytes %lld trailing %lld", path, (long long)in.file_bytes, (long long)in.trailing_bytes);
    int64_t pos = 0, zero = 0, neg = 0;
    double lo = INFINITY, hi = -INFINITY;
    for (int b = 0; b < nb; b++)
        for (int64_t v = 0; v < blk[b].n; v++) {
            pos += blk[b].ib[v] > 0;
            zero += blk[b].ib[v] == 0;
            neg += blk[b].ib[v] < 0;
            double x = kind == 'X' ? blk[b].xyz[1][v] : blk[b].q[1][v];
            if (e->prec == 4) x = (float)x;
            lo = fmin(lo, x);
            hi = fmax(hi, x);
        }
    TU_CHECK(in.ranges[1][0] == lo && in.ranges[1][1] == hi, "%s range[1] [%g %g] vs [%g %g]", path,
             in.ranges[1][0], in.ranges[1][1], lo, hi);
    if (kind == 'X') {
        TU_CHECK(in.has_iblank == e->iblank && in.nranges == 3, "%s has_iblank %d", path, in.has_iblank);
        if (e->iblank)
            TU_CHECK(in.iblank_pos == pos && in.iblank_zero == zero && in.iblank_neg == neg,
                     "%s IBLANK counts %lld %lld %lld", path, (long long)in.iblank_pos,
                     (long long)in.iblank_zero, (long long)in.iblank_neg);
    } else {
        TU_CHECK(in.nranges == 5, "%s nranges", path);
        for (int h = 0; h < 4; h++) {
            double want = e->prec == 4 ? (double)(float)blk[0].qhead[h] : blk[0].qhead[h];
            TU_CHECK(in.q_header[h] == want, "%s q_header[%d] %.17g vs %.17g", path, h,
                     in.q_header[h], want);
        }
    }
}

static int n_encodings;

static void test_encoding(const p3s_enc_t *e)
{
    p3s_block_t blk[3];
    int nb = make_blocks(blk, e->multi);
    p3s_buf_t xb = { 0 }, qb = { 0 };
    p3s_write_xyz(&xb, e, blk, nb);
    p3s_enc_t eq = *e;
    eq.iblank = 0;
    p3s_write_q(&qb, &eq, blk, nb);

    char name[96], xp[512], qp[512];
    enc_name(name, sizeof name, e);
    snprintf(xp, sizeof xp, "%s/%s.xyz", tmpdir, name);
    snprintf(qp, sizeof qp, "%s/%s.q", tmpdir, name);
    spit(xp, xb.p, xb.len);
    spit(qp, qb.p, qb.len);
    n_encodings++;

    for (int b = 0; b < nb; b++) {
        for (int ign = 0; ign < 2; ign++) {
            cvr_plot3d_opts_t o = { .block = b, .iblank = ign ? CVR_IBLANK_IGNORE : CVR_IBLANK_HONOR };
            cvr_grid_t *g = NULL;
            cvr_err_t err;
            char what[160];
            snprintf(what, sizeof what, "%s block %d%s", name, b, ign ? " ignore" : "");
            int rc = cvr_plot3d_load(xp, qp, &o, &g, &err);
            TU_CHECK(rc == 0 && g, "%s: load: %d %s", what, rc, err.msg);
            if (g) grid_matches(g, &blk[b], 1, e->prec, e->iblank && !ign, what);
            cvr_grid_destroy(g);
            g = NULL;
            rc = cvr_plot3d_load_mem(xb.p, xb.len, "x", NULL, 0, NULL, &o, &g, &err);
            TU_CHECK(rc == 0 && g, "%s: load_mem: %d %s", what, rc, err.msg);
            if (g) grid_matches(g, &blk[b], 0, 0, e->iblank && !ign, what);
            cvr_grid_destroy(g);
        }
    }
    /* Every block at once (the multi-block reader): the same grids, each
     * block's IBLANK read as in a one-block load (only 0 a hole). */
    for (int ign = 0; ign < 2; ign++) {
        cvr_plot3d_opts_t o = { .block = CVR_PLOT3D_ALL_BLOCKS, .iblank = ign ? CVR_IBLANK_IGNORE : CVR_IBLANK_HONOR };
        cvr_blocks_t set;
        cvr_err_t err;
        char what[160];
        int rc = cvr_plot3d_load_blocks(xp, qp, &o, &set, &err);
        TU_CHECK(rc == 0 && set.n == nb, "%s: load_blocks%s: %d %s", name, ign ? " ignore" : "", rc, err.msg);
        for (int b = 0; rc == 0 && b < set.n && b < nb; b++) {
            snprintf(what, sizeof what, "%s all blocks: block %d%s", name, b, ign ? " ignore" : "");
            grid_matches(set.b[b], &blk[b], 1, e->prec, e->iblank && !ign, what);
        }
        if (rc == 0) cvr_blocks_free(&set);
    }
    /* Chosen blocks, last first (the mapped reader): each the block it names. */
    if (nb > 1) {
        int want[CVR_MAX_BLOCKS], nw = 0;
        for (int b = nb - 1; b >= 0; b -= 2) want[nw++] = b;
        cvr_plot3d_opts_t oc = { .block = CVR_PLOT3D_ALL_BLOCKS, .iblank = CVR_IBLANK_HONOR };
        cvr_blocks_t set;
        cvr_err_t err;
        int rc = cvr_plot3d_load_chosen(xp, qp, &oc, want, nw, &set, &err);
        TU_CHECK(rc == 0 && set.n == nw, "%s: load_chosen of %d blocks: %d %s", name, nw, rc, err.msg);
        for (int i = 0; rc == 0 && i < set.n; i++) {
            char what[160];
            snprintf(what, sizeof what, "%s chosen: block %d", name, want[i]);
            grid_matches(set.b[i], &blk[want[i]], 1, e->prec, e->iblank, what);
        }
        if (rc == 0) cvr_blocks_free(&set);
        want[0] = nb;   /* one past the last: refused, nothing loaded */
        rc = cvr_plot3d_load_chosen(xp, qp, &oc, want, 1, &set, &err);
        TU_CHECK(rc == CVR_EINVAL && err.msg[0], "%s: load_chosen of block %d: %d %s", name, nb, rc, err.msg);
    }
    /* One past the last block. */
    cvr_plot3d_opts_t o = { .block = nb };
    cvr_grid_t *sentinel = (cvr_grid_t *)&o, *g = sentinel;
    cvr_err_t err;
    int rc = cvr_plot3d_load(xp, qp, &o, &g, &err);
    TU_CHECK(rc == CVR_EINVAL && g == sentinel && err.msg[0], "%s block %d: %d %s", name, nb, rc, err.msg);

    check_probe(xp, e, 'X', blk, nb, xb.len);
    check_probe(qp, &eq, 'Q', blk, nb, qb.len);
    unlink(xp);
    unlink(qp);
    free(xb.p);
    free(qb.p);
    for (int b = 0; b < nb; b++) p3s_block_free(&blk[b]);
}

static void test_encodings(void)
{
    for (int be = 0; be < 2; be++)
        for (int m = 0; m <= 8; m += 4)
            for (int multi = 0; multi < 2; multi++)
                for (int prec = 4; prec <= 8; prec += 4)
                    for (int ib = 0; ib < 2; ib++) {
                        /* trailing: none; 484 zeros (bluntfinq.bin); 3 zeros;
                         * 7 non-zero bytes (delimited by markers only) */
                        static const size_t tl[4] = { 0, 484, 3, 7 };
                        for (int t = 0; t < 4; t++) {
                            if (t == 3 && m == 0) continue;
                            p3s_enc_t e = { be, m, multi, prec, ib, tl[t], t == 3 };
                            test_encoding(&e);
                        }
                    }

    /* XYZ and Q in different encodings still pair up. */
    p3s_block_t blk;
    p3s_block_make(&blk, 6, 5, 4, 9);
    p3s_enc_t ex = { 0, 8, 0, 8, 1, 0, 0 }, eq = { 1, 0, 0, 4, 0, 16, 0 };
    p3s_buf_t xb = { 0 }, qb = { 0 };
    p3s_write_xyz(&xb, &ex, &blk, 1);
    p3s_write_q(&qb, &eq, &blk, 1);
    cvr_grid_t *g = NULL;
    cvr_err_t err;
    int rc = cvr_plot3d_load_mem(xb.p, xb.len, "le8.xyz", qb.p, qb.len, "be0.q", NULL, &g, &err);
    TU_CHECK(rc == 0, "mixed encodings: %s", err.msg);
    if (g) grid_matches(g, &blk, 1, eq.prec, 1, "mixed encodings");
    cvr_grid_destroy(g);
    free(xb.p);
    free(qb.p);
    p3s_block_free(&blk);
}

/* ------------------------------------------------------------------------ */
/* 3. Malformed input                                                        */
/* ------------------------------------------------------------------------ */

/* Expect failure with code `want` (0: any negative code), a one-line
 * message naming `must1` (default: the XYZ name) and `must2` when non-NULL,
 * err->code set, and *out untouched. */
static void expect_fail(const void *x, size_t xl, const char *xn, const void *q, size_t ql,
                        const char *qn, const cvr_plot3d_opts_t *o, int want, const char *must1,
                        const char *must2, const char *what)
{
    cvr_grid_t *sentinel = (cvr_grid_t *)&tu_checks, *g = sentinel;
    cvr_err_t err;
    cvr_err_clear(&err);
    int rc = cvr_plot3d_load_mem(x, xl, xn, q, ql, qn, o, &g, &err);
    TU_CHECK(rc < 0 && (want == 0 || rc == want), "%s: rc %d (want %d) msg '%s'", what, rc, want, err.msg);
    TU_CHECK(g == sentinel, "%s: *out was changed", what);
    if (g != sentinel) cvr_grid_destroy(g);
    TU_CHECK(err.code == rc && err.msg[0] && !strchr(err.msg, '\n'), "%s: message '%s'", what, err.msg);
    if (!must1) must1 = xn;
    TU_CHECK(strstr(err.msg, must1) != NULL, "%s: message '%s' does not name %s", what, err.msg, must1);
    if (must2)
        TU_CHECK(strstr(err.msg, must2) != NULL, "%s: message '%s' does not name %s", what, err.msg, must2);
}

/* The sizes of the complete files whose header is the first bytes of buf
 * (own byte order), read both as a single block (first three ints) and as a
 * multi-block file (a count first).  Without record markers a cut file of
 * exactly such a size, or followed only by zeros, IS a valid file of another
 * layout: the format's own ambiguity (e.g. a 3-block header "3, 3 4 5, ..."
 * also reads as dims 3x3x4; a cut 1..3 bytes into an IBLANK array starting
 * with 00 00 00 01 leaves a file without IBLANK and zero padding). */
static int layout_ends(const uint8_t *buf, size_t len, int be, int is_q, uint64_t *ends)
{
    int n = 0;
    if (len < 16) return 0;
    int32_t h[4];
    for (int i = 0; i < 4; i++) {
        const uint8_t *q = buf + 4 * i;
        uint32_t u = be ? ((uint32_t)q[0] << 24 | (uint32_t)q[1] << 16 | (uint32_t)q[2] << 8 | q[3])
                        : ((uint32_t)q[3] << 24 | (uint32_t)q[2] << 16 | (uint32_t)q[1] << 8 | q[0]);
        h[i] = (int32_t)u;
    }
    for (int multi = 0; multi < 2; multi++) {
        int64_t nb = multi ? h[0] : 1, head = multi ? 4 + 12 * nb : 12;
        if (nb < 1 || nb > CVR_PLOT3D_MAX_BLOCKS || (size_t)head > len) continue;
        uint64_t total = 0;
        int ok = 1;
        for (int64_t b = 0; b < nb && ok; b++) {
            uint64_t prod = 1;
            for (int a = 0; a < 3; a++) {
                const uint8_t *q = buf + (multi ? 4 : 0) + 12 * b + 4 * a;
                int32_t d = (int32_t)(be ? ((uint32_t)q[0] << 24 | (uint32_t)q[1] << 16 |
                                            (uint32_t)q[2] << 8 | q[3])
                                         : ((uint32_t)q[3] << 24 | (uint32_t)q[2] << 16 |
                                            (uint32_t)q[1] << 8 | q[0]));
                if (d < 1 || d > CVR_MAX_DIM) ok = 0;
                else prod *= (uint64_t)d;
            }
            total += prod;
        }
        if (!ok || total > len) continue;
        if (is_q) {
            ends[n++] = (uint64_t)head + 16 * (uint64_t)nb + 20 * total;
            ends[n++] = (uint64_t)head + 32 * (uint64_t)nb + 40 * total;
        } else {
            for (int k = 0; k < 4; k++) ends[n++] = (uint64_t)head + (uint64_t)(12 + 4 * k) * total;
        }
    }
    return n;
}

static int complete_or_padded(const uint8_t *p, size_t len, const uint64_t *ends, int nends)
{
    for (int i = 0; i < nends; i++) {
        if (ends[i] > len) continue;
        size_t k = (size_t)ends[i];
        while (k < len && p[k] == 0) k++;
        if (k == len) return 1;
    }
    return 0;
}

static int64_t n_truncations, n_ambiguous;

/* Cut buf at every offset (every step-th away from the ends) below its
 * length.  Each cut must fail, unless (no record markers) it is a complete
 * file of another layout, when it may also load, as a sound grid. */
static void truncations(const uint8_t *buf, size_t len, const char *name, int is_q, int markers,
                        int be, size_t step, const void *xyz_for_q, size_t xyz_len)
{
    uint64_t ends[16];
    int nends = markers ? 0 : layout_ends(buf, len, be, is_q, ends);
    for (size_t cut = 0; cut < len; cut += (cut < 64 || len - cut < 64) ? 1 : step) {
        uint8_t *p = p3s_xmalloc(cut);
        memcpy(p, buf, cut);
        char what[160];
        snprintf(what, sizeof what, "%s cut at %zu of %zu", name, cut, len);
        n_truncations++;
        if (complete_or_padded(p, cut, ends, nends)) {
            n_ambiguous++;
            cvr_grid_t *g = NULL;
            cvr_err_t err;
            cvr_err_clear(&err);
            int rc = is_q ? cvr_plot3d_load_mem(xyz_for_q, xyz_len, "x", p, cut, name, NULL, &g, &err)
                          : cvr_plot3d_load_mem(p, cut, name, NULL, 0, NULL, NULL, &g, &err);
            if (rc == 0 || rc == CVR_ENONFINITE) /* misread data may be non-finite */
                TU_CHECK(rc || (g && g->dims[0] >= 2 && g->dims[1] >= 2 && g->dims[2] >= 2 &&
                         cvr_all_finite(g->xyz, 3 * g->n_vertices, NULL)),
                         "%s (a complete file of another layout): unsound grid", what);
            else
                TU_CHECK(rc == CVR_EFORMAT && g == NULL && strstr(err.msg, name),
                         "%s (a complete file of another layout): %d %s", what, rc, err.msg);
            cvr_grid_destroy(g);
        } else if (is_q) {
            expect_fail(xyz_for_q, xyz_len, "x", p, cut, name, NULL, 0, name, NULL, what);
        } else {
            expect_fail(p, cut, name, NULL, 0, NULL, NULL, 0, NULL, NULL, what);
        }
        free(p);
    }
}

/* One real set cut at every offset near its ends and every 997th between;
 * the messages of truncated files. */
static void truncate_real_set(int si, const real_set_t *s, const char *xp, const char *qp,
                              const uint8_t *xb, size_t xl, const uint8_t *qb, size_t ql)
{
    if (!xb || !qb) return; /* already a failure in test_real */
    const size_t n = (size_t)s->dims[0] * s->dims[1] * s->dims[2];
    const size_t qend = 28 + 20 * n;
    truncations(xb, xl, s->xyz, 0, 0, 1, 997, NULL, 0);
    truncations(qb, qend, s->q, 1, 0, 1, 997, xb, xl);
    cvr_grid_t *g = NULL;
    cvr_err_t err;
    if (si == 0) { /* bluntfinq.bin cut inside its zero padding: complete */
        for (size_t k = 0; k <= 484; k += 121) {
            int rc = cvr_plot3d_load_mem(xb, xl, "x", qb, qend + k, "q", NULL, &g, &err);
            TU_CHECK(rc == 0 && g && g->nfields == 7, "bluntfinq cut %zu bytes into its padding: %s",
                     k, err.msg);
            cvr_grid_destroy(g);
            g = NULL;
        }
    }
    /* the message of a truncated file says what the file should hold */
    const char *want_msg[3] = { "40x32x32 float32 XYZ: needs 491532 bytes but the file has 400000 (truncated)",
                                "38x76x38 float32 XYZ+IBLANK: needs 1755916 bytes but the file has 1700000 (truncated)",
                                "57x33x25 float32 XYZ: needs 564312 bytes but the file has 400000 (truncated)" };
    int rc = cvr_plot3d_load_mem(xb, si == 1 ? 1700000 : 400000, s->xyz, NULL, 0, NULL, NULL, &g, &err);
    TU_CHECK(rc == CVR_EFORMAT && strstr(err.msg, want_msg[si]) && strstr(err.msg, s->xyz),
             "truncated %s: '%s'", s->xyz, err.msg);
    rc = cvr_plot3d_load_mem(xb, xl, s->xyz, qb, qend - 1000, s->q, NULL, &g, &err);
    TU_CHECK(rc == CVR_EFORMAT && strstr(err.msg, "float32 Q: needs") && strstr(err.msg, s->q),
             "truncated %s: '%s'", s->q, err.msg);
    if (si == 1) /* postxyz.bin cut 1..8 bytes into IBLANK (it starts with -1s) */
        for (size_t k = 1; k <= 8; k++)
            expect_fail(xb, 12 + 12 * n + k, "postxyz.bin", NULL, 0, NULL, NULL, CVR_EFORMAT,
                        NULL, NULL, "postxyz.bin cut just into IBLANK");
}

static void test_truncation(void)
{
    /* Every synthetic encoding, every offset. */
    for (int be = 0; be < 2; be++)
        for (int m = 0; m <= 8; m += 4)
            for (int multi = 0; multi < 2; multi++)
                for (int prec = 4; prec <= 8; prec += 4)
                    for (int ib = 0; ib < 2; ib++) {
                        p3s_block_t blk[3];
                        int nb = make_blocks(blk, multi);
                        p3s_enc_t e = { be, m, multi, prec, ib, 0, 0 };
                        p3s_buf_t xb = { 0 }, qb = { 0 };
                        p3s_write_xyz(&xb, &e, blk, nb);
                        char name[96];
                        enc_name(name, sizeof name, &e);
                        truncations(xb.p, xb.len, name, 0, m, be, 1, NULL, 0);
                        if (!ib) {
                            p3s_write_q(&qb, &e, blk, nb);
                            p3s_buf_t x0 = { 0 };
                            p3s_enc_t e0 = { 1, 0, multi, 4, 0, 0, 0 };
                            p3s_write_xyz(&x0, &e0, blk, nb);
                            strcat(name, ".q");
                            truncations(qb.p, qb.len, name, 1, m, be, 1, x0.p, x0.len);
                            free(x0.p);
                        }
                        free(xb.p);
                        free(qb.p);
                        for (int b = 0; b < nb; b++) p3s_block_free(&blk[b]);
                    }

    /* The real files, every offset near the ends and every 997th between. */
    const char *dir = tu_data_dir();
    if (!dir) return;
    each_real_set(dir, truncate_real_set);
}

static void test_malformed(void)
{
    p3s_block_t blk;
    p3s_block_make(&blk, 4, 3, 5, 1);
    const p3s_enc_t be0 = { 1, 0, 0, 4, 0, 0, 0 };
    p3s_buf_t good = { 0 }, gq = { 0 };
    p3s_write_xyz(&good, &be0, &blk, 1);
    p3s_write_q(&gq, &be0, &blk, 1);
    p3s_buf_t b = { 0 };
    cvr_plot3d_opts_t o = { 0 };

#define COPY_GOOD() (b.len = 0, p3s_put_bytes(&b, good.p, good.len))

    /* negative, zero and absurd dims */
    const int32_t bad_dims[][3] = { { -4, 3, 5 }, { 4, -3, 5 }, { 4, 3, -5 }, { 0, 3, 5 },
                                    { 4, 3, INT32_MIN }, { CVR_MAX_DIM + 1, 3, 5 } };
    for (size_t i = 0; i < sizeof bad_dims / sizeof bad_dims[0]; i++) {
        COPY_GOOD();
        for (int a = 0; a < 3; a++) p3s_patch_i32(&b, 4 * (size_t)a, bad_dims[i][a], 1);
        char what[64];
        snprintf(what, sizeof what, "dims %d %d %d", bad_dims[i][0], bad_dims[i][1], bad_dims[i][2]);
        expect_fail(b.p, b.len, "bad.xyz", NULL, 0, NULL, NULL, CVR_EFORMAT, NULL, NULL, what);
    }
    { /* the message says what is wrong */
        cvr_err_t err;
        cvr_grid_t *g = NULL;
        COPY_GOOD();
        p3s_patch_i32(&b, 4, -3, 1);
        cvr_plot3d_load_mem(b.p, b.len, "neg.xyz", NULL, 0, NULL, NULL, &g, &err);
        TU_CHECK(strstr(err.msg, "negative") && strstr(err.msg, "neg.xyz"), "message '%s'", err.msg);
    }

    /* dims whose product does not match the size: too few, too many */
    const int32_t off_dims[][3] = { { 4, 3, 6 }, { 4, 3, 4 }, { 5, 3, 5 }, { 60, 1, 2 } };
    for (size_t i = 0; i < 4; i++) {
        COPY_GOOD();
        for (int a = 0; a < 3; a++) p3s_patch_i32(&b, 4 * (size_t)a, off_dims[i][a], 1);
        char what[64];
        snprintf(what, sizeof what, "dims %dx%dx%d for 4x3x5 data", off_dims[i][0], off_dims[i][1],
                 off_dims[i][2]);
        expect_fail(b.p, b.len, "mismatch.xyz", NULL, 0, NULL, NULL, CVR_EFORMAT, NULL, NULL, what);
    }

    /* huge dims, tiny file: refused before any allocation (ASan would
     * report a failed multi-GB malloc as an error) */
    const int32_t huge[][3] = { { 1000000, 1000000, 1000000 }, { CVR_MAX_DIM, CVR_MAX_DIM, CVR_MAX_DIM },
                                { 100000, 100000, 2 }, { 2, 2, 1000000 } };
    for (size_t i = 0; i < 4; i++) {
        b.len = 0;
        for (int a = 0; a < 3; a++) p3s_put_i32(&b, huge[i][a], 1);
        for (int k = 0; k < 25; k++) p3s_put_i32(&b, 0x3f800000, 1);
        expect_fail(b.p, b.len, "huge.xyz", NULL, 0, NULL, NULL, CVR_EFORMAT, NULL, NULL, "huge dims");
        /* the same header as a Q file */
        expect_fail(good.p, good.len, "x", b.p, b.len, "huge.q", NULL, CVR_EFORMAT, "huge.q", NULL, "huge Q dims");
    }

    /* block counts */
    const int32_t counts[] = { 0, -1, CVR_PLOT3D_MAX_BLOCKS + 1, 5000, INT32_MAX, INT32_MIN };
    for (size_t i = 0; i < sizeof counts / sizeof counts[0]; i++)
        for (int m = 0; m <= 8; m += 4) {
            p3s_enc_t e = { 1, m, 1, 4, 0, 0, 0 };
            b.len = 0;
            p3s_write_xyz(&b, &e, &blk, 1);
            p3s_patch_i32(&b, (size_t)m, counts[i], 1);
            char what[64];
            snprintf(what, sizeof what, "block count %d markers %d", counts[i], m);
            expect_fail(b.p, b.len, "count.xyz", NULL, 0, NULL, NULL, CVR_EFORMAT, NULL, NULL, what);
        }

    /* block index out of range, negative */
    o.block = 1;
    expect_fail(good.p, good.len, "one.xyz", NULL, 0, NULL, &o, CVR_EINVAL, NULL, NULL, "block 1 of 1");
    o.block = -1;
    expect_fail(good.p, good.len, "one.xyz", NULL, 0, NULL, &o, CVR_EINVAL, NULL, NULL, "block -1");
    o.block = 0;
    o.iblank = 7;
    expect_fail(good.p, good.len, "one.xyz", NULL, 0, NULL, &o, CVR_EINVAL, NULL, NULL, "iblank mode 7");
    o.iblank = CVR_IBLANK_HONOR;

    /* Q dims differ (same vertex count: 3x5x4 vs 4x3x5) */
    p3s_block_t other;
    p3s_block_make(&other, 3, 5, 4, 1);
    b.len = 0;
    p3s_write_q(&b, &be0, &other, 1);
    expect_fail(good.p, good.len, "a.xyz", b.p, b.len, "b.q", NULL, CVR_EFORMAT, "b.q", "a.xyz",
                "Q dims mismatch (names both)");
    {
        cvr_err_t err;
        cvr_grid_t *g = NULL;
        cvr_plot3d_load_mem(good.p, good.len, "a.xyz", b.p, b.len, "b.q", NULL, &g, &err);
        TU_CHECK(strstr(err.msg, "a.xyz") && strstr(err.msg, "b.q"), "names both: '%s'", err.msg);
    }
    p3s_block_free(&other);
    /* Q with another block count */
    {
        p3s_block_t two[2];
        p3s_block_make(&two[0], 4, 3, 5, 1);
        p3s_block_make(&two[1], 2, 2, 2, 1);
        p3s_enc_t em = { 1, 0, 1, 4, 0, 0, 0 };
        b.len = 0;
        p3s_write_q(&b, &em, two, 2);
        expect_fail(good.p, good.len, "a.xyz", b.p, b.len, "two.q", NULL, CVR_EFORMAT, "two.q",
                    "a.xyz", "Q block count mismatch");
        p3s_block_free(&two[0]);
        p3s_block_free(&two[1]);
    }

    /* record markers that disagree */
    for (int m = 4; m <= 8; m += 4) {
        p3s_enc_t e = { 0, m, 0, 4, 1, 0, 0 };
        p3s_buf_t mb = { 0 };
        p3s_write_xyz(&mb, &e, &blk, 1);
        size_t offs[4] = { 0, (size_t)m + 12, (size_t)2 * m + 12, mb.len - (size_t)m };
        for (int i = 0; i < 4; i++) {
            b.len = 0;
            p3s_put_bytes(&b, mb.p, mb.len);
            b.p[offs[i]] ^= 0x04;
            char what[64];
            snprintf(what, sizeof what, "marker %d at byte %zu", m, offs[i]);
            expect_fail(b.p, b.len, "mark.xyz", NULL, 0, NULL, NULL, CVR_EFORMAT, NULL, NULL, what);
        }
        free(mb.p);
    }

    /* IBLANK: only 0 is a hole.  All -1 (every point also in another block)
     * is a grid with no hole; all 0 is indistinguishable from zero padding
     * after a file without IBLANK, and reads as that (never as all holes). */
    {
        p3s_enc_t eib = { 1, 0, 0, 4, 1, 0, 0 };
        for (int val = -1; val <= 0; val++) {
            p3s_block_t b1 = blk;
            int32_t ibv[60];
            for (int v = 0; v < 60; v++) ibv[v] = val;
            b1.ib = ibv;
            p3s_buf_t ib = { 0 };
            p3s_write_xyz(&ib, &eib, &b1, 1);
            cvr_grid_t *g = NULL;
            cvr_err_t err;
            int rc = cvr_plot3d_load_mem(ib.p, ib.len, "ib.xyz", NULL, 0, NULL, NULL, &g, &err);
            int64_t holes = 0;
            for (int64_t v = 0; g && g->blank && v < g->n_vertices; v++) holes += g->blank[v] == 0;
            TU_CHECK(rc == 0 && g && (g->blank != NULL) == (val != 0) && holes == 0,
                     "IBLANK all %d: rc %d %s, mask %d, %lld holes", val, rc, err.msg, g && g->blank, (long long)holes);
            cvr_grid_destroy(g);
            free(ib.p);
        }
    }

    /* A cut 1..3 bytes into an IBLANK array starting 00 00 00 01 leaves a
     * complete file without IBLANK plus zero padding: loads, without IBLANK;
     * 4 bytes in, the 01 is a non-zero trailing byte: an error. */
    {
        p3s_enc_t eib = { 1, 0, 0, 4, 1, 0, 0 };
        p3s_buf_t ib = { 0 };
        p3s_write_xyz(&ib, &eib, &blk, 1);
        TU_CHECK(blk.ib[0] == 1, "fixture IBLANK starts with 1");
        for (size_t k = 1; k <= 3; k++) {
            cvr_grid_t *g = NULL;
            cvr_err_t err;
            int rc = cvr_plot3d_load_mem(ib.p, 12 + 12 * 60 + k, "ib.xyz", NULL, 0, NULL, NULL, &g, &err);
            TU_CHECK(rc == 0 && g && !g->blank, "cut %zu bytes into IBLANK: %d %s", k, rc, err.msg);
            if (g) grid_matches(g, &blk, 0, 0, 0, "cut into IBLANK");
            cvr_grid_destroy(g);
        }
        expect_fail(ib.p, 12 + 12 * 60 + 4, "ib.xyz", NULL, 0, NULL, NULL, CVR_EFORMAT, NULL, NULL,
                    "cut 4 bytes into IBLANK");
        free(ib.p);
    }

    /* non-zero trailing bytes without record markers */
    COPY_GOOD();
    p3s_put_i32(&b, 12345, 1);
    expect_fail(b.p, b.len, "tail.xyz", NULL, 0, NULL, NULL, CVR_EFORMAT, NULL, NULL, "non-zero trailing");

    /* garbage, empty, short, all zeros, all 0xff */
    uint64_t st = 12345;
    for (int i = 0; i < 300; i++) {
        size_t n = (size_t)(i < 20 ? i : (i * 37) % 3000);
        b.len = 0;
        for (size_t k = 0; k < n; k++) {
            st = st * 6364136223846793005ULL + 1442695040888963407ULL;
            uint8_t c = (uint8_t)(st >> 56);
            p3s_put_bytes(&b, &c, 1);
        }
        expect_fail(b.p ? b.p : (uint8_t *)"", b.len, "garbage.xyz", NULL, 0, NULL, NULL,
                    CVR_EFORMAT, NULL, NULL, "garbage");
        expect_fail(good.p, good.len, "g.xyz", b.p ? b.p : (uint8_t *)"", b.len, "garbage.q",
                    NULL, CVR_EFORMAT, "garbage.q", NULL, "garbage Q");
    }
    for (int fill = 0; fill < 2; fill++) {
        b.len = 0;
        for (int k = 0; k < 1000; k++) {
            uint8_t c = fill ? 0xff : 0;
            p3s_put_bytes(&b, &c, 1);
        }
        expect_fail(b.p, b.len, "fill.xyz", NULL, 0, NULL, NULL, CVR_EFORMAT, NULL, NULL, "filled");
    }

    /* non-finite values */
    COPY_GOOD();
    p3s_patch_i32(&b, 12 + 4 * 7, 0x7fc00000, 1); /* NaN x */
    expect_fail(b.p, b.len, "nan.xyz", NULL, 0, NULL, NULL, CVR_ENONFINITE, NULL, NULL, "NaN x");
    b.len = 0;
    p3s_put_bytes(&b, gq.p, gq.len);
    p3s_patch_i32(&b, 28 + 4 * 60 * 2 + 8, 0x7f800000, 1); /* +Inf momentum_y */
    expect_fail(good.p, good.len, "x", b.p, b.len, "inf.q", NULL, CVR_ENONFINITE, "inf.q", NULL,
                "Inf Q");
    {
        p3s_block_t big;
        p3s_block_make(&big, 2, 2, 2, 1);
        big.xyz[2][5] = 1e300; /* fits float64, not float32 */
        p3s_enc_t e8 = { 0, 0, 0, 8, 0, 0, 0 };
        b.len = 0;
        p3s_write_xyz(&b, &e8, &big, 1);
        expect_fail(b.p, b.len, "big.xyz", NULL, 0, NULL, NULL, CVR_ENONFINITE, NULL, NULL, "1e300");
        p3s_block_free(&big);
    }

    /* limits and dims the renderer cannot take */
    o.max_vertices = 59;
    expect_fail(good.p, good.len, "max.xyz", NULL, 0, NULL, &o, CVR_ELIMIT, NULL, NULL, "max_vertices");
    o.max_vertices = 60;
    {
        cvr_grid_t *g = NULL;
        cvr_err_t err;
        TU_CHECK(cvr_plot3d_load_mem(good.p, good.len, "max.xyz", NULL, 0, NULL, &o, &g, &err) == 0,
                 "max_vertices = n: %s", err.msg);
        cvr_grid_destroy(g);
    }
    o.max_vertices = 0;
    {
        p3s_block_t flat;
        p3s_block_make(&flat, 4, 3, 1, 1);
        b.len = 0;
        p3s_write_xyz(&b, &be0, &flat, 1);
        expect_fail(b.p, b.len, "flat.xyz", NULL, 0, NULL, NULL, CVR_EINVAL, NULL, NULL, "nk = 1");
        p3s_block_free(&flat);
    }

    /* files: missing, a directory, malformed on disk (message names the path) */
    cvr_grid_t *sentinel = (cvr_grid_t *)&b, *g = sentinel;
    cvr_err_t err;
    char p1[512];
    snprintf(p1, sizeof p1, "%s/does-not-exist.xyz", tmpdir);
    int rc = cvr_plot3d_load(p1, NULL, NULL, &g, &err);
    TU_CHECK(rc == CVR_EIO && g == sentinel && strstr(err.msg, p1), "missing file: %d %s", rc, err.msg);
    rc = cvr_plot3d_load(tmpdir, NULL, NULL, &g, &err);
    TU_CHECK(rc == CVR_EIO && g == sentinel && strstr(err.msg, tmpdir), "directory: %d %s", rc, err.msg);
    snprintf(p1, sizeof p1, "%s/short.xyz", tmpdir);
    spit(p1, good.p, good.len - 5);
    rc = cvr_plot3d_load(p1, NULL, NULL, &g, &err);
    TU_CHECK(rc == CVR_EFORMAT && g == sentinel && strstr(err.msg, p1), "short file: %d %s", rc, err.msg);
    static cvr_plot3d_info_t in;
    rc = cvr_plot3d_probe(p1, &in, &err);
    TU_CHECK(rc == CVR_EFORMAT && strstr(err.msg, p1), "probe short file: %d %s", rc, err.msg);
    char p2[512];
    snprintf(p2, sizeof p2, "%s/good.xyz", tmpdir);
    spit(p2, good.p, good.len);
    rc = cvr_plot3d_load(p2, p1, NULL, &g, &err);
    TU_CHECK(rc == CVR_EFORMAT && g == sentinel && strstr(err.msg, p1), "short Q file: %d %s", rc, err.msg);
    unlink(p1);
    unlink(p2);

    free(b.p);
    free(good.p);
    free(gq.p);
    p3s_block_free(&blk);
}

/* ------------------------------------------------------------------------ */
/* 4. cvrd info                                                              */
/* ------------------------------------------------------------------------ */

/* Run a shell command; *out gets stdout+stderr (caller frees); returns the
 * exit status, or -1 if it did not exit normally. */
static int run(const char *cmd, char **out)
{
    FILE *f = popen(cmd, "r");
    if (!f) return -1;
    size_t cap = 1 << 16, len = 0;
    char *buf = p3s_xmalloc(cap);
    size_t r;
    while ((r = fread(buf + len, 1, cap - 1 - len, f)) > 0) {
        len += r;
        if (len + 1 == cap) {
            cap *= 2;
            char *nb = realloc(buf, cap);
            if (!nb) abort();
            buf = nb;
        }
    }
    buf[len] = '\0';
    *out = buf;
    int st = pclose(f);
    return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
}

static void test_cmd_info(void)
{
    const char *build = getenv("CVR_BUILD_ROOT"), *dir = tu_data_dir();
    TU_CHECK(build, "CVR_BUILD_ROOT not set (run under meson test)");
    if (!build || !dir) return;
    char cmd[4096], *out = NULL;
    snprintf(cmd, sizeof cmd,
             "'%s/server/cvrd' info '%s'/bluntfin/bluntfinxyz.bin '%s'/bluntfin/bluntfinq.bin "
             "'%s'/lox-post/postxyz.bin '%s'/lox-post/postq.bin '%s'/combustor/combxyz.bin "
             "'%s'/combustor/combq.bin 2>&1", build, dir, dir, dir, dir, dir, dir);
    int st = run(cmd, &out);
    TU_CHECK(st == 0, "cvrd info on the six files: exit %d\n%s", st, out ? out : "");
    static const char *const want[] = {
        "bluntfinxyz.bin: PLOT3D XYZ file, 491532 bytes",
        "bluntfinq.bin: PLOT3D Q file, 819712 bytes",
        "  encoding:   big-endian, no record markers, single block (no block count), float32",
        "    block 0: 40 x 32 x 32",
        "  Q header:   mach 2.95, alpha 0, re 2.1e+06,",
        "  density:    [0.1926, 4.9775]",
        "  trailing:   484 bytes",
        "    block 0: 38 x 76 x 38",
        "  IBLANK:     yes: 0 holes (= 0), 109744 live (105412 > 0, 4332 < 0: also in another block)",
        "  density:    [1, 1]",
        "    block 0: 57 x 33 x 25",
        "  Q header:   mach 0, alpha 0, re 0, time 0",
        "  energy:     [0, 0]",
    };
    for (size_t i = 0; out && i < sizeof want / sizeof want[0]; i++)
        TU_CHECK(strstr(out, want[i]) != NULL, "cvrd info output lacks '%s'", want[i]);
    free(out);
    out = NULL;

    /* one bad file among good ones: the others are still described, exit 1 */
    snprintf(cmd, sizeof cmd, "'%s/server/cvrd' info '%s/nope.xyz' '%s'/bluntfin/bluntfinxyz.bin 2>&1 >/dev/null",
             build, tmpdir, dir);
    st = run(cmd, &out);
    TU_CHECK(st == 1 && out && !strncmp(out, "cvrd info: ", 11) && strstr(out, "nope.xyz") &&
             strchr(out, '\n') == out + strlen(out) - 1,
             "cvrd info on a missing file: exit %d, stderr '%s'", st, out ? out : "");
    free(out);
    out = NULL;
    snprintf(cmd, sizeof cmd, "'%s/server/cvrd' info '%s/nope.xyz' '%s'/bluntfin/bluntfinxyz.bin 2>/dev/null",
             build, tmpdir, dir);
    st = run(cmd, &out);
    TU_CHECK(st == 1 && out && strstr(out, "bluntfinxyz.bin: PLOT3D XYZ file"), "the good file is still described");
    free(out);
    out = NULL;

    snprintf(cmd, sizeof cmd, "'%s/server/cvrd' info 2>&1", build);
    st = run(cmd, &out);
    TU_CHECK(st == 2 && out && strstr(out, "cvrd info: "), "cvrd info without files: exit %d '%s'", st, out);
    free(out);
    out = NULL;
    snprintf(cmd, sizeof cmd, "'%s/server/cvrd' info --bogus x 2>&1", build);
    st = run(cmd, &out);
    TU_CHECK(st == 2, "cvrd info --bogus: exit %d", st);
    free(out);
    out = NULL;
    snprintf(cmd, sizeof cmd, "'%s/server/cvrd' info --help", build);
    st = run(cmd, &out);
    TU_CHECK(st == 0 && out && strstr(out, "usage: cvrd info FILE..."), "cvrd info --help: exit %d", st);
    free(out);
}

int main(void)
{
    snprintf(tmpdir, sizeof tmpdir, "%s/cvr-plot3d-XXXXXX", getenv("TMPDIR") ? getenv("TMPDIR") : "/tmp");
    if (!mkdtemp(tmpdir)) {
        fprintf(stderr, "mkdtemp %s: %s\n", tmpdir, strerror(errno));
        return 1;
    }
    test_real();
    printf("real data sets:  %d checks so far, %d failed\n", tu_checks, tu_failures);
    test_encodings();
    printf("encodings:       %d files pairs round-tripped, %d checks so far, %d failed\n",
           n_encodings, tu_checks, tu_failures);
    test_truncation();
    /* The ambiguous cuts are the format's, and rare: if they were common the
     * truncation test would be testing nothing. */
    TU_CHECK(n_ambiguous * 100 < n_truncations, "%lld of %lld cuts ambiguous", (long long)n_ambiguous,
             (long long)n_truncations);
    printf("truncations:     %lld cuts (%lld complete files of another layout), %d checks so far, "
           "%d failed\n", (long long)n_truncations, (long long)n_ambiguous, tu_checks, tu_failures);
    test_malformed();
    test_cmd_info();
    printf("malformed, info: %d checks in all, %d failed\n", tu_checks, tu_failures);
    rmdir(tmpdir);
    return tu_status();
}
