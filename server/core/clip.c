/* clip.c - the near-plane slow path: triangles with a vertex behind the
 * near plane, and the caps where the near plane cuts a cell.
 *
 * Why it exists: with the eye inside or close to the grid, some vertices
 * cannot be projected.  A triangle crossing the near plane is clipped
 * (Sutherland-Hodgman against z = z_near) to a convex polygon of 3 or 4
 * vertices whose new corners ("clip points") are computed from the edge in
 * canonical order (lower vertex first), so every triangle sharing that
 * edge gets the same point.  Polygon edges are tested like triangle edges:
 * exact int64, one canonical direction per edge (ordered by the (lo, hi)
 * keys of their end points), the same tie rule.  Where the near plane cuts
 * a cell, the cut face (the cap) is bounded by the clip edges of the
 * cell's triangles; rays whose near-plane point lies in a cap start in that
 * cell.  Only cells touching invalid vertices ever come here.  Clip points
 * are cached per worker (cvr_clipcache_t, clip.h): a tile tests the same
 * few clipped triangles for many rays.
 */
#include "clip.h"

#include <math.h>

typedef struct cpt {
    int32_t  X, Y;
    uint64_t k1, k2;   /* vertex v: (v, v); clip point of edge lo-hi: (lo, hi) */
} cpt_t;

static inline int valid(const cvr_rctx_t *rc, int64_t v) { return rc->pv[v].X != CVR_PV_INVALID; }

static void vertex_pt(const cvr_rctx_t *rc, int64_t v, cpt_t *p)
{
    p->X = rc->pv[v].X, p->Y = rc->pv[v].Y;
    p->k1 = p->k2 = (uint64_t)v;
}

/* Point where edge a-b (exactly one end valid) meets the near plane, in
 * camera coordinates; also its scalar. */
static void clip_cam(const cvr_rctx_t *rc, int64_t a, int64_t b, double c[3], double *s)
{
    int64_t lo = a < b ? a : b, hi = a < b ? b : a;
    double cl[3], ch[3];
    cvr_view_cam(&rc->view, rc->g->xyz + 3 * lo, cl);
    cvr_view_cam(&rc->view, rc->g->xyz + 3 * hi, ch);
    double zn = rc->view.z_near;
    double t = (zn - cl[2]) / (ch[2] - cl[2]);
    for (int i = 0; i < 2; i++) c[i] = cl[i] + t * (ch[i] - cl[i]);
    c[2] = zn;
    if (s) *s = rc->pv[lo].s + t * (rc->pv[hi].s - rc->pv[lo].s);
}

static void clip_pt(const cvr_rctx_t *rc, cvr_clipcache_t *cc, int64_t a, int64_t b, cpt_t *p)
{
    p->k1 = (uint64_t)(a < b ? a : b);
    p->k2 = (uint64_t)(a < b ? b : a);
    if (cc) {
        const uint64_t h = (p->k1 * 0x9e3779b97f4a7c15ull) ^ (p->k2 * 0xc2b2ae3d27d4eb4full);
        __typeof__(cc->e[0]) *e = &cc->e[(h >> 40) & (CVR_CLIPCACHE_N - 1)];
        if (e->gen == cc->gen && e->lo == p->k1 && e->hi == p->k2) {
            p->X = e->X, p->Y = e->Y;
            return;
        }
        double c[3];
        clip_cam(rc, a, b, c, NULL);
        cvr_view_screen(&rc->view, c, &p->X, &p->Y);
        e->lo = p->k1, e->hi = p->k2, e->gen = cc->gen, e->X = p->X, e->Y = p->Y;
        return;
    }
    double c[3];
    clip_cam(rc, a, b, c, NULL);
    cvr_view_screen(&rc->view, c, &p->X, &p->Y);
}

/* The visible polygon of triangle vid[0..3) in cyclic order; returns its
 * vertex count (0, 3 or 4).  `clip_edge` receives the index of the polygon
 * edge that runs along the near plane (-1 if none). */
static int clip_poly(const cvr_rctx_t *rc, cvr_clipcache_t *cc, const int64_t vid[3], cpt_t poly[4], int *clip_edge)
{
    int n = 0;
    for (int e = 0; e < 3; e++) {
        int64_t a = vid[e], b = vid[(e + 1) % 3];
        int va = valid(rc, a), vb = valid(rc, b);
        if (va) vertex_pt(rc, a, &poly[n++]);
        if (va != vb) clip_pt(rc, cc, a, b, &poly[n++]);
    }
    *clip_edge = -1;
    for (int i = 0; i < n; i++) {
        const cpt_t *P = &poly[i], *Q = &poly[(i + 1) % n];
        if (P->k1 != P->k2 && Q->k1 != Q->k2) *clip_edge = i;
    }
    return n;
}

static inline int key_less(const cpt_t *p, const cpt_t *q)
{
    return p->k1 < q->k1 || (p->k1 == q->k1 && p->k2 < q->k2);
}

/* Perturbed sign of the edge function of P->Q at pixel (px, py). */
static inline int poly_edge_sign(const cpt_t *P, const cpt_t *Q, int32_t px, int32_t py)
{
    int flip = key_less(Q, P);
    if (flip) {
        const cpt_t *t = P;
        P = Q, Q = t;
    }
    int64_t v;
    int s = cvr_edge_sign((int64_t)P->X - px, (int64_t)P->Y - py, (int64_t)Q->X - px,
                          (int64_t)Q->Y - py, &v);
    return flip ? -s : s;
}

int cvr_clip_tri_test(const cvr_rctx_t *rc, cvr_clipcache_t *cc, const int64_t vid[3], int x, int y,
                      double *z, double *s, int *o2d)
{
    cpt_t poly[4];
    int ce, n = clip_poly(rc, cc, vid, poly, &ce);
    if (n < 3) return 0;
    const int32_t px = x << rc->view.sub_bits, py = y << rc->view.sub_bits;
    int s0 = poly_edge_sign(&poly[0], &poly[1], px, py);
    if (s0 == 0) return 0;
    for (int i = 1; i < n; i++)
        if (poly_edge_sign(&poly[i], &poly[(i + 1) % n], px, py) != s0) return 0;
    *o2d = s0;
    /* Depth and scalar from the 3D ray / triangle-plane intersection. */
    double A[3], B[3], C[3], org[3], dir[3];
    cvr_view_cam(&rc->view, rc->g->xyz + 3 * vid[0], A);
    cvr_view_cam(&rc->view, rc->g->xyz + 3 * vid[1], B);
    cvr_view_cam(&rc->view, rc->g->xyz + 3 * vid[2], C);
    cvr_view_ray(&rc->view, x, y, org, dir);
    double e1[3] = { B[0] - A[0], B[1] - A[1], B[2] - A[2] }, e2[3] = { C[0] - A[0], C[1] - A[1], C[2] - A[2] };
    double p[3] = { dir[1] * e2[2] - dir[2] * e2[1], dir[2] * e2[0] - dir[0] * e2[2], dir[0] * e2[1] - dir[1] * e2[0] };
    double det = e1[0] * p[0] + e1[1] * p[1] + e1[2] * p[2];
    float sa = rc->pv[vid[0]].s, sb = rc->pv[vid[1]].s, sc = rc->pv[vid[2]].s;
    if (fabs(det) < 1e-300) { /* edge-on: keep the decision, place it at the near plane */
        *z = rc->view.z_near;
        *s = (sa + sb + sc) / 3.0;
        return 1;
    }
    double tv[3] = { org[0] - A[0], org[1] - A[1], org[2] - A[2] };
    double u = (tv[0] * p[0] + tv[1] * p[1] + tv[2] * p[2]) / det;
    double q[3] = { tv[1] * e1[2] - tv[2] * e1[1], tv[2] * e1[0] - tv[0] * e1[2], tv[0] * e1[1] - tv[1] * e1[0] };
    double w = (dir[0] * q[0] + dir[1] * q[1] + dir[2] * q[2]) / det;
    double t = (e2[0] * q[0] + e2[1] * q[1] + e2[2] * q[2]) / det;
    if (t < rc->view.z_near) t = rc->view.z_near;
    *z = t;
    *s = (1 - u - w) * sa + u * sb + w * sc;
    return 1;
}

int cvr_clip_tri_bbox(const cvr_rctx_t *rc, cvr_clipcache_t *cc, const int64_t vid[3], int32_t bb[4], int *o2d)
{
    cpt_t poly[4];
    int ce, n = clip_poly(rc, cc, vid, poly, &ce);
    if (n < 3) return 0;
    bb[0] = bb[2] = INT32_MAX, bb[1] = bb[3] = INT32_MIN;
    __int128 area = 0;
    for (int i = 0; i < n; i++) {
        const cpt_t *P = &poly[i], *Q = &poly[(i + 1) % n];
        if (P->X < bb[0]) bb[0] = P->X;
        if (P->X > bb[1]) bb[1] = P->X;
        if (P->Y < bb[2]) bb[2] = P->Y;
        if (P->Y > bb[3]) bb[3] = P->Y;
        area += (__int128)P->X * Q->Y - (__int128)P->Y * Q->X;
    }
    if (area == 0) return 0;
    *o2d = area > 0 ? 1 : -1;
    return 1;
}

/* Visit the clip edges of cell `base`, each oriented outward (as the cell's
 * closed surface winds): fn(P, Q, arg). */
static int cap_edges(const cvr_rctx_t *rc, cvr_clipcache_t *cc, int64_t base,
                     void (*fn)(const cpt_t *, const cpt_t *, void *), void *arg)
{
    int count = 0;
    for (int t = 0; t < 12; t++) {
        const uint8_t *tc = CVR_TRI[t];
        int64_t vid[3] = { base + rc->off[tc[0]], base + rc->off[tc[1]], base + rc->off[tc[2]] };
        int nv = valid(rc, vid[0]) + valid(rc, vid[1]) + valid(rc, vid[2]);
        if (nv == 0 || nv == 3) continue;
        cpt_t poly[4];
        int ce, n = clip_poly(rc, cc, vid, poly, &ce);
        if (n < 3 || ce < 0) continue;
        const cpt_t *P = &poly[ce], *Q = &poly[(ce + 1) % n];
        if (CVR_FACE_OUT[t >> 1] < 0) {
            const cpt_t *tmp = P;
            P = Q, Q = tmp;
        }
        fn(P, Q, arg);
        count++;
    }
    return count;
}

static void bbox_fn(const cpt_t *P, const cpt_t *Q, void *arg)
{
    int32_t *bb = arg;
    const cpt_t *pts[2] = { P, Q };
    for (int i = 0; i < 2; i++) {
        if (pts[i]->X < bb[0]) bb[0] = pts[i]->X;
        if (pts[i]->X > bb[1]) bb[1] = pts[i]->X;
        if (pts[i]->Y < bb[2]) bb[2] = pts[i]->Y;
        if (pts[i]->Y > bb[3]) bb[3] = pts[i]->Y;
    }
}

int cvr_cap_bbox(const cvr_rctx_t *rc, cvr_clipcache_t *cc, int64_t base, int32_t bb[4])
{
    bb[0] = bb[2] = INT32_MAX, bb[1] = bb[3] = INT32_MIN;
    return cap_edges(rc, cc, base, bbox_fn, bb) > 0;
}

typedef struct wind_arg {
    int32_t px, py;
    int     winding;
} wind_arg_t;

/* Crossing of the rightward horizontal ray from the perturbed pixel
 * centre: a point is above it iff its dy > 0 (the centre sits at +eps^2). */
static void wind_fn(const cpt_t *P, const cpt_t *Q, void *arg)
{
    wind_arg_t *w = arg;
    int up_p = (int64_t)P->Y - w->py > 0, up_q = (int64_t)Q->Y - w->py > 0;
    if (up_p == up_q) return;
    int side = poly_edge_sign(P, Q, w->px, w->py);
    if (up_q && side > 0) w->winding++;
    else if (up_p && side < 0) w->winding--;
}

/* Trilinear interpolation of corner values f[c], c = di + 2 dj + 4 dk, at
 * local coordinates u in [0,1]^3. */
static double trilinear(const double f[8], const double u[3])
{
    const double x = u[0], y = u[1], z = u[2];
    const double f00 = f[0] + x * (f[1] - f[0]), f10 = f[2] + x * (f[3] - f[2]);
    const double f01 = f[4] + x * (f[5] - f[4]), f11 = f[6] + x * (f[7] - f[6]);
    const double g0 = f00 + y * (f10 - f00), g1 = f01 + y * (f11 - f01);
    return g0 + z * (g1 - g0);
}

/* Local coordinates u of point P in the cell with corners p (Newton on the
 * trilinear map, clamped to the cell). */
static void trilinear_inverse(const double p[8][3], const double P[3], double u[3])
{
    u[0] = u[1] = u[2] = 0.5;
    for (int it = 0; it < 32; it++) {
        /* X(u) and its Jacobian columns dX/du_a */
        double X[3], J[3][3];
        for (int k = 0; k < 3; k++) {
            const double f[8] = { p[0][k], p[1][k], p[2][k], p[3][k], p[4][k], p[5][k], p[6][k], p[7][k] };
            X[k] = trilinear(f, u);
            const double x = u[0], y = u[1], z = u[2];
            J[k][0] = (1 - y) * (1 - z) * (f[1] - f[0]) + y * (1 - z) * (f[3] - f[2]) + (1 - y) * z * (f[5] - f[4]) +
                      y * z * (f[7] - f[6]);
            J[k][1] = (1 - x) * (1 - z) * (f[2] - f[0]) + x * (1 - z) * (f[3] - f[1]) + (1 - x) * z * (f[6] - f[4]) +
                      x * z * (f[7] - f[5]);
            J[k][2] = (1 - x) * (1 - y) * (f[4] - f[0]) + x * (1 - y) * (f[5] - f[1]) + (1 - x) * y * (f[6] - f[2]) +
                      x * y * (f[7] - f[3]);
        }
        const double r[3] = { P[0] - X[0], P[1] - X[1], P[2] - X[2] };
        /* solve J du = r (Cramer; a degenerate cell keeps the last estimate) */
        const double det = J[0][0] * (J[1][1] * J[2][2] - J[1][2] * J[2][1]) -
                           J[0][1] * (J[1][0] * J[2][2] - J[1][2] * J[2][0]) +
                           J[0][2] * (J[1][0] * J[2][1] - J[1][1] * J[2][0]);
        if (!(fabs(det) > 1e-300)) break;
        double du[3];
        for (int a = 0; a < 3; a++) {
            double M[3][3];
            for (int i = 0; i < 3; i++)
                for (int j = 0; j < 3; j++) M[i][j] = j == a ? r[i] : J[i][j];
            du[a] = (M[0][0] * (M[1][1] * M[2][2] - M[1][2] * M[2][1]) - M[0][1] * (M[1][0] * M[2][2] - M[1][2] * M[2][0]) +
                     M[0][2] * (M[1][0] * M[2][1] - M[1][1] * M[2][0])) / det;
        }
        double step = 0;
        for (int a = 0; a < 3; a++) {
            /* stay near the cell: the point is in it up to the cap's straight edges */
            const double v = u[a] + du[a];
            u[a] = v < -0.5 ? -0.5 : v > 1.5 ? 1.5 : v;
            step = fmax(step, fabs(du[a]));
        }
        if (step < 1e-12) break;
    }
    for (int a = 0; a < 3; a++) u[a] = u[a] < 0 ? 0 : u[a] > 1 ? 1 : u[a];
}

int cvr_cap_test(const cvr_rctx_t *rc, cvr_clipcache_t *cc, int64_t base, int x, int y, float *s)
{
    wind_arg_t w = { x << rc->view.sub_bits, y << rc->view.sub_bits, 0 };
    cap_edges(rc, cc, base, wind_fn, &w);
    if (w.winding == 0) return 0;
    /* Scalar where the ray starts: the cell's trilinear map inverted at the
     * ray's near-plane point (Newton from the centre), then the corners'
     * scalars interpolated there (exact for fields linear in a box). */
    double org[3], dir[3], P0[3], cam[8][3], sc[8];
    cvr_view_ray(&rc->view, x, y, org, dir);
    for (int a = 0; a < 3; a++) P0[a] = org[a] + rc->view.z_near * dir[a];
    for (int c = 0; c < 8; c++) {
        const int64_t v = base + rc->off[c];
        cvr_view_cam(&rc->view, rc->g->xyz + 3 * v, cam[c]);
        sc[c] = rc->pv[v].s;
    }
    double u[3];
    trilinear_inverse(cam, P0, u);
    *s = (float)trilinear(sc, u);
    return 1;
}
