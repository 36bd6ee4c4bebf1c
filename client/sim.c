/* sim.c - bend-and-twist deformation for `cvr stream` (see sim.h).
 * One pass over the vertices per frame, no allocation: Blunt Fin (41k
 * vertices) deforms in well under a millisecond.
 */
#include "sim.h"

#include <math.h>

void cvr_sim_init(cvr_sim_t *s, const float *rest, int64_t n)
{
    s->rest = rest;
    s->n = n;
    for (int a = 0; a < 3; a++) s->lo[a] = INFINITY, s->hi[a] = -INFINITY;
    for (int64_t i = 0; i < n; i++)
        for (int a = 0; a < 3; a++) {
            double v = rest[3 * i + a];
            if (v < s->lo[a]) s->lo[a] = v;
            if (v > s->hi[a]) s->hi[a] = v;
        }
    double ext[3];
    for (int a = 0; a < 3; a++) {
        if (n == 0) s->lo[a] = s->hi[a] = 0;
        ext[a] = s->hi[a] - s->lo[a];
        s->centre[a] = 0.5 * (s->lo[a] + s->hi[a]);
    }
    s->axis = ext[0] >= ext[1] && ext[0] >= ext[2] ? 0 : ext[1] >= ext[2] ? 1 : 2;
    int b1 = (s->axis + 1) % 3, b2 = (s->axis + 2) % 3;
    s->bend_axis = ext[b1] >= ext[b2] ? b1 : b2;
    s->bend = 0.12;
    s->twist = 0.6;
    s->period = 48;
}

void cvr_sim_frame(const cvr_sim_t *s, int frame, float *out)
{
    const int a = s->axis, b = (a + 1) % 3, c = (a + 2) % 3, ba = s->bend_axis;
    const double L = s->hi[a] - s->lo[a];
    const double inv = L > 0 ? 1.0 / L : 0.0;
    const double amp = sin(2.0 * 3.14159265358979323846 * (frame + 1) / (s->period > 0 ? s->period : 48));
    const double twist = s->twist * amp, bend = s->bend * L * amp;
    const double cb = s->centre[b], cc = s->centre[c], lo = s->lo[a];
    for (int64_t i = 0; i < s->n; i++) {
        const float *p = s->rest + 3 * i;
        float *o = out + 3 * i;
        double t = (p[a] - lo) * inv;
        double th = twist * t, ct = cos(th), st = sin(th);
        double yb = p[b] - cb, yc = p[c] - cc;
        double q[3];
        q[a] = p[a];
        q[b] = cb + ct * yb - st * yc;
        q[c] = cc + st * yb + ct * yc;
        q[ba] += bend * t * t;
        o[0] = (float)q[0], o[1] = (float)q[1], o[2] = (float)q[2];
    }
}
