/* gen.c - built-in generators: demo grids and test fixtures.
 *
 * Each generator is a map from the unit index cube (u,v,w) in [0,1]^3 to a
 * position, plus a smooth "scalar" field of position; the "linear" field is
 * x + 2y + 3z everywhere.  Vertex (i,j,k) samples (u,v,w) = (i/(ni-1), ...).
 * The maps are injective for the default amplitudes; concave_box jitters
 * interior vertices with a hash of (seed, i, j, k), so it is reproducible.
 * Sizes: defaults are 16^3 .. 56x54x70 (212k vertices, 2.5 MB of xyz).
 */
#include "gen.h"

#include <math.h>
#include <string.h>

#define PI 3.14159265358979323846

typedef struct gen_ctx {
    double   amp;       /* amplitude, generator-specific meaning */
    uint32_t seed;
    int32_t  dims[3];
} gen_ctx_t;

typedef void (*map_fn)(const gen_ctx_t *c, int i, int j, int k, double p[3]);
typedef double (*field_fn)(const gen_ctx_t *c, const double p[3]);

typedef struct gen_def {
    cvr_gen_info_t info;
    map_fn         map;
    field_fn       field;
} gen_def_t;

static double uvw(const gen_ctx_t *c, int a, int idx) { return (double)idx / (double)(c->dims[a] - 1); }

/* ---- box: the unit cube, uniform spacing ------------------------------- */
static void map_box(const gen_ctx_t *c, int i, int j, int k, double p[3])
{
    p[0] = uvw(c, 0, i), p[1] = uvw(c, 1, j), p[2] = uvw(c, 2, k);
}
static double field_radial(const gen_ctx_t *c, const double p[3])
{
    (void)c;
    double dx = p[0] - 0.5, dy = p[1] - 0.5, dz = p[2] - 0.5;
    return exp(-4.0 * (dx * dx + dy * dy + dz * dz));
}

/* ---- warped_box: smooth warp, curved (non-planar) faces inside and out --- */
static void map_warped(const gen_ctx_t *c, int i, int j, int k, double p[3])
{
    double u = uvw(c, 0, i), v = uvw(c, 1, j), w = uvw(c, 2, k), a = c->amp;
    p[0] = u + a * sin(PI * v) * sin(2 * PI * w);
    p[1] = v + a * sin(PI * w) * sin(2 * PI * u);
    p[2] = w + a * sin(PI * u) * sin(2 * PI * v);
}

/* ---- concave_box: unit cube, interior vertices jittered (concave cells) -- */
static double hash01(uint32_t seed, int i, int j, int k, int axis)
{
    uint32_t h = seed * 0x9E3779B1u ^ (uint32_t)i * 0x85EBCA77u ^ (uint32_t)j * 0xC2B2AE3Du ^
                 (uint32_t)k * 0x27D4EB2Fu ^ (uint32_t)axis * 0x165667B1u;
    h ^= h >> 15, h *= 0x2C1B3C6Du, h ^= h >> 12, h *= 0x297A2D39u, h ^= h >> 15;
    return (double)h / 4294967296.0;
}
static void map_concave(const gen_ctx_t *c, int i, int j, int k, double p[3])
{
    int idx[3] = { i, j, k };
    for (int a = 0; a < 3; a++) {
        p[a] = uvw(c, a, idx[a]);
        int interior = idx[a] > 0 && idx[a] < c->dims[a] - 1;
        if (interior) p[a] += c->amp * (2 * hash01(c->seed, i, j, k, a) - 1) / (c->dims[a] - 1);
    }
}

/* ---- annulus: C-shaped sector r in [0.5,1], theta over 270 deg, z in [0,0.5]:
 *      rays leave one arm and re-enter the other.  amp = opening angle fraction. */
static void map_annulus(const gen_ctx_t *c, int i, int j, int k, double p[3])
{
    double r = 0.5 + 0.5 * uvw(c, 0, i);
    double span = 2 * PI * c->amp;
    double th = PI / 2 + (2 * PI - span) / 2 + span * uvw(c, 1, j); /* gap centred on +y */
    th -= PI; /* gap centred on -y: the C opens downwards */
    p[0] = r * cos(th), p[1] = r * sin(th), p[2] = 0.5 * uvw(c, 2, k);
}
static double field_annulus(const gen_ctx_t *c, const double p[3])
{
    (void)c;
    double r = sqrt(p[0] * p[0] + p[1] * p[1]), th = atan2(p[1], p[0]);
    return sin(3 * th) * 0.5 + 0.5 + (r - 0.75) + p[2];
}

/* ---- blunt_fin: body-fitted half C-grid around a cylinder-nosed fin on a
 *      plate (x downstream, y away from the symmetry plane, z up).  i wraps
 *      around the nose, j leaves the fin surface (clustered at the wall),
 *      k rises from the plate (clustered at the plate).  amp = shock radius. */
static double stretch(double t, double beta) { return (exp(beta * t) - 1) / (exp(beta) - 1); }
static void map_bluntfin(const gen_ctx_t *c, int i, int j, int k, double p[3])
{
    double u = uvw(c, 0, i), v = uvw(c, 1, j), w = uvw(c, 2, k);
    double R = 1.0;                        /* nose radius */
    double rout = 1.0 + c->amp * 2.5;      /* outer boundary radius at the nose */
    double rad = R + (rout - R) * stretch(v, 3.0);
    /* u: 0..0.35 downstream side (straight), 0.35..1 around the nose to the symmetry plane */
    double x, y;
    if (u < 0.35) {
        double s = (0.35 - u) / 0.35;      /* 1 far downstream, 0 at the nose shoulder */
        x = 10.0 * s;
        y = rad;
    } else {
        double th = PI / 2 + (u - 0.35) / 0.65 * (PI / 2); /* 90 .. 180 degrees */
        x = rad * cos(th);
        y = rad * sin(th) + 0.0;
        if (y < 0) y = 0;
    }
    p[0] = x, p[1] = fabs(y), p[2] = 6.0 * stretch(w, 2.5);
}
static double field_bluntfin(const gen_ctx_t *c, const double p[3])
{
    /* Freestream 1, a bow shock ahead of the nose, stagnation rise, wall layer. */
    double rs = 1.0 + c->amp * 1.2;
    double r = sqrt(p[0] * p[0] + p[1] * p[1]);
    double behind = 1.0 / (1.0 + exp((r - rs) / 0.08));            /* inside the shock */
    double nose = exp(-((p[0] + 1) * (p[0] + 1) + p[1] * p[1]) / 0.5);
    double wall = exp(-p[2] / 0.3);
    return 1.0 + 2.2 * behind * (p[0] < 0 ? 1.0 : exp(-p[0] / 4)) + 1.5 * nose - 0.6 * wall;
}

/* ---- delta_wing: half-span C-grid around a thin elliptic section whose
 *      half span grows along the chord (delta planform, 70 deg sweep), with
 *      a symmetry plane at y = 0, as delta-wing flows at zero sideslip are
 *      computed.  i goes around the half section from below (y = 0) over the
 *      leading edge to above (y = 0), j leaves the wing, k runs along the
 *      chord.  amp = angle of attack (radians). */
static void map_delta(const gen_ctx_t *c, int i, int j, int k, double p[3])
{
    double u = uvw(c, 0, i), v = uvw(c, 1, j), w = uvw(c, 2, k);
    double x = 0.05 + 0.95 * w;                       /* chord station */
    double span = x * tan(20.0 * PI / 180.0) + 0.02;  /* half span */
    double thick = 0.04 * span + 0.005;
    double th = PI * (u - 0.5);                       /* -90 .. 90 degrees */
    double g = stretch(v, 3.5);
    double ax = span + (1.2 - span) * g, ay = thick + (1.0 - thick) * g;
    double yy = ax * cos(th), zz = ay * sin(th);
    if (i == 0 || i == c->dims[0] - 1) yy = 0;        /* exactly on the symmetry plane */
    double ca = cos(c->amp), sa = sin(c->amp);
    p[0] = x * ca + zz * sa * 0.2, p[1] = yy, p[2] = zz - x * sa * 0.2;
}
static double field_delta(const gen_ctx_t *c, const double p[3])
{
    /* Leading-edge vortices: low density cores above the wing near the edges. */
    (void)c;
    double x = p[0] < 0.05 ? 0.05 : p[0];
    double yc = 0.7 * x * tan(20.0 * PI / 180.0), zc = 0.12 * x;
    double d1 = (p[1] - yc) * (p[1] - yc) + (p[2] - zc) * (p[2] - zc);
    double d2 = (p[1] + yc) * (p[1] + yc) + (p[2] - zc) * (p[2] - zc);
    double s2 = 0.004 + 0.02 * x * x;
    return 1.0 - 0.6 * (exp(-d1 / s2) + exp(-d2 / s2)) + 0.2 * p[2];
}

static const gen_def_t GENS[] = {
    { { "box", { 16, 16, 16 }, 0.0, "rectilinear unit cube, uniform spacing" }, map_box, field_radial },
    { { "warped_box", { 20, 20, 20 }, 0.06, "unit cube under a smooth warp: curved faces" },
      map_warped, field_radial },
    { { "concave_box", { 12, 12, 12 }, 0.35,
        "unit cube, interior vertices jittered by amplitude cells: concave cells" },
      map_concave, field_radial },
    { { "annulus", { 12, 48, 8 }, 0.75, "C-shaped annular sector: rays leave and re-enter" },
      map_annulus, field_annulus },
    { { "blunt_fin", { 40, 32, 32 }, 1.0, "body-fitted half C-grid around a blunt fin" },
      map_bluntfin, field_bluntfin },
    { { "delta_wing", { 56, 54, 70 }, 0.35,
        "Delta Wing stand-in 56x54x70: half-span grid around a delta planform, symmetry plane y = 0" },
      map_delta, field_delta },
};
#define NGENS ((int)(sizeof GENS / sizeof GENS[0]))

const cvr_gen_info_t *cvr_gen_list(int *count)
{
    static cvr_gen_info_t infos[NGENS];
    for (int g = 0; g < NGENS; g++) infos[g] = GENS[g].info;
    *count = NGENS;
    return infos;
}

void cvr_gen_opts_init(cvr_gen_opts_t *o)
{
    memset(o, 0, sizeof *o);
    o->amplitude = -1;
    o->seed = 1;
}

int cvr_generate(const char *name, const cvr_gen_opts_t *opts, cvr_grid_t **out, cvr_err_t *err)
{
    const gen_def_t *d = NULL;
    for (int g = 0; g < NGENS; g++)
        if (strcmp(GENS[g].info.name, name) == 0) d = &GENS[g];
    if (!d) return cvr_err_set(err, CVR_ENOTFOUND, "generator.name", "unknown generator '%s'", name);
    cvr_gen_opts_t o;
    if (opts) o = *opts;
    else cvr_gen_opts_init(&o);
    gen_ctx_t c = { .amp = o.amplitude >= 0 ? o.amplitude : d->info.default_amplitude, .seed = o.seed };
    for (int a = 0; a < 3; a++) c.dims[a] = o.dims[a] > 0 ? o.dims[a] : d->info.default_dims[a];
    if (!isfinite(c.amp) || c.amp > 100)
        return cvr_err_set(err, CVR_EINVAL, "generator.amplitude", "amplitude %g out of range", c.amp);
    int64_t d64[3] = { c.dims[0], c.dims[1], c.dims[2] };
    int rc = cvr_grid_check_dims(d64, CVR_DEFAULT_MAX_VERTICES, "generator.dims", err);
    if (rc) return rc;
    const char *names[2] = { "scalar", "linear" };
    cvr_grid_t *g;
    rc = cvr_grid_create(c.dims, 2, names, o.hole, &g, err);
    if (rc) return rc;
    for (int k = 0; k < c.dims[2]; k++)
        for (int j = 0; j < c.dims[1]; j++)
            for (int i = 0; i < c.dims[0]; i++) {
                int64_t v = cvr_grid_index(g, i, j, k);
                double p[3];
                d->map(&c, i, j, k, p);
                for (int a = 0; a < 3; a++) g->xyz[3 * v + a] = (float)p[a];
                /* Fields from the stored (rounded) position, so "linear" is
                 * exactly linear in what the renderer sees. */
                double q[3] = { g->xyz[3 * v], g->xyz[3 * v + 1], g->xyz[3 * v + 2] };
                g->fields[0].values[v] = (float)d->field(&c, q);
                g->fields[1].values[v] = (float)cvr_gen_linear(q[0], q[1], q[2]);
                if (o.hole) {
                    /* blank a central block spanning the middle third of each axis */
                    int in = 1, idx[3] = { i, j, k };
                    for (int a = 0; a < 3; a++)
                        in &= idx[a] >= c.dims[a] / 3 && idx[a] <= (2 * c.dims[a]) / 3;
                    if (in) g->blank[v] = 0;
                }
            }
    cvr_grid_update_bounds(g);
    cvr_grid_update_ranges(g);
    *out = g;
    return 0;
}

int cvr_generate_blocks(const char *name, const cvr_gen_opts_t *opts, cvr_blocks_t *out, cvr_err_t *err)
{
    cvr_blocks_init(out);
    cvr_grid_t *g;
    int rc = cvr_generate(name, opts, &g, err);
    if (rc) return rc;
    int32_t parts[3] = { 1, 1, 1 };
    for (int a = 0; opts && a < 3; a++)
        if (opts->blocks[a] > 1) parts[a] = opts->blocks[a];
    if (parts[0] == 1 && parts[1] == 1 && parts[2] == 1) return cvr_blocks_add(out, g, "generator", err);
    rc = cvr_blocks_split(g, parts, "generator.blocks", out, err);
    cvr_grid_destroy(g);
    return rc;
}
