/* sim.h - the toy "simulation" of `cvr stream`: a FEM-like deformation that
 * bends and twists a grid's body about its bounding box over time.
 *
 * The rest shape (3N floats) is captured once; frame f writes rest deformed
 * by phase 2*pi*(f+1)/period into out.  Along the box's longest axis a, with
 * s = (p_a - min_a)/L_a in [0,1]: a twist about the axis through the centre
 * of the other two, by twist*s*sin(phase) radians, then a bend along the
 * second-longest axis by bend*L_a*s^2*sin(phase).  s = 0 stays fixed (the
 * clamped end), so every frame is a smooth, non-degenerate deformation.
 */
#ifndef CVR_SIM_H
#define CVR_SIM_H

#include <stdint.h>

typedef struct cvr_sim {
    const float *rest;      /* 3N, not owned */
    int64_t      n;
    int          axis, bend_axis;
    double       lo[3], hi[3], centre[3];
    double       bend, twist;   /* defaults 0.12, 0.6 rad */
    int          period;        /* frames per cycle, default 48 */
} cvr_sim_t;

/* Capture the rest shape's bounding box; sets the defaults. */
void cvr_sim_init(cvr_sim_t *s, const float *rest, int64_t n);
/* Deformed positions of frame f into out[3N] (out != rest). */
void cvr_sim_frame(const cvr_sim_t *s, int frame, float *out);

#endif
