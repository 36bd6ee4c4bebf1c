/* tf.h - transfer functions (PROTOCOL §3): colour and opacity as piecewise
 * linear functions of the scalar, named ParaView presets, range rescaling,
 * and the compiled form the renderer integrates.
 *
 * Colours interpolate in RGB, or as ParaView's ColorSpace says for presets
 * ("Diverging": Moreland's Msh; "Lab": CIELAB).
 * Build a cvr_tf_t with cvr_tf_init, set what the request gives, then
 * cvr_tf_compile with the field's data range.  Compiled: the pieces of the
 * exact segment integrator (preint.h) over the span of the points after
 * rescaling, ~200 KB of which a render reads the few pieces its scalars
 * fall in; outside the span the end values hold.  Opacity becomes an
 * extinction per world unit, sigma = -ln(1 - a) / unit_distance, so a
 * segment of length d with constant a has alpha = 1 - (1-a)^(d/u).
 * Callers: request.c (a request's transfer function), the core's render
 * and compositing stages, and the tests.
 */
#ifndef CVR_TF_H
#define CVR_TF_H

#include "cvr_error.h"
#include "cvr_limits.h"   /* CVR_TF_MAX_POINTS */
#include "preint.h"

typedef struct cvr_tf {
    int    n_rgb;                          /* points: s r g b */
    double rgb[CVR_TF_MAX_POINTS * 4];
    int    diverging;                      /* ColorSpace "Diverging": Msh interpolation */
    int    lab;                            /* ColorSpace "Lab"/"CIELAB": Lab interpolation */
    int    n_opacity;                      /* points: s a */
    double opacity[CVR_TF_MAX_POINTS * 2];
    int    has_range;
    double range[2];
    int    preset_range;                   /* rgb came from a preset: rescale to data range */
    double unit_distance;                  /* > 0, default 1 */
    /* compiled (the members above are the inputs: cvr_tf_compile_cached) */
    double lo, hi;                         /* span of the points */
    int    coarse;                         /* too many pieces for the error bound (see preint.h) */
    cvr_preint_t pi;                       /* the segment integrator */
} cvr_tf_t;

/* Defaults of PROTOCOL §3: "Cool to Warm", opacity ramp 0 -> 0.5, unit 1. */
void cvr_tf_init(cvr_tf_t *tf);

/* Names of the built-in presets (NULL-terminated). */
const char *const *cvr_tf_preset_names(void);

/* Use a named preset's colours.  CVR_ETF (field "transfer_function.preset")
 * for an unknown name. */
int cvr_tf_set_preset(cvr_tf_t *tf, const char *name, cvr_err_t *err);

/* Set colour points (s r g b)*n or opacity points (s a)*n.  Points must be
 * sorted by s, values finite, colours/opacities in [0,1]: else CVR_ETF with
 * err->field = `field` and nothing changed. */
int cvr_tf_set_rgb(cvr_tf_t *tf, const double *pts, int n, const char *field, cvr_err_t *err);
int cvr_tf_set_opacity(cvr_tf_t *tf, const double *pts, int n, const char *field, cvr_err_t *err);

/* Resolve ranges and build the table.  data_range is the field's [min,max]
 * (used for presets without an explicit range and for the default opacity
 * ramp).  Returns 0 or CVR_ETF. */
int cvr_tf_compile(cvr_tf_t *tf, const float data_range[2], cvr_err_t *err);

/* cvr_tf_compile, remembering the last few results process-wide (thread
 * safe): the same inputs (every member before `lo`, byte for byte) and
 * data_range again give a copy of the kept result, the very bytes
 * cvr_tf_compile would write.  For the daemon, whose clients send the same
 * transfer function with every frame.  Returns 0 or CVR_ETF (nothing kept). */
int cvr_tf_compile_cached(cvr_tf_t *tf, const float data_range[2], cvr_err_t *err);

/* The paper's kind of transfer function (Hong & Kaufman's figures, `cvrd
 * bench`): green at range[0] to red at range[1], opacity ramp 0 -> 0.5 over
 * the range, unit distance 1; compiled. */
void cvr_tf_paper(cvr_tf_t *tf, const float range[2]);

/* The compiled pieces at s (what the renderer integrates): rgb straight in
 * out[0..2], opacity (not extinction) in out[3]. */
void cvr_tf_eval(const cvr_tf_t *tf, double s, double out[4]);

/* The compiled colours as points [s, r, g, b, ...] (at most max): between
 * two neighbours the renderer's colour is linear in RGB, so a colour bar
 * drawn from them with linear interpolation shows exactly the colours the
 * renderer integrates (a preset's colour space included).  Where two
 * pieces meet apart, two points share s (a step).  Returns the number of
 * points. */
int cvr_tf_colors(const cvr_tf_t *tf, double *out, int max);

/* The colours of preset `name` over its own s range, as cvr_tf_colors
 * gives them (opacity plays no part).  Returns the number of points, or
 * -1 for an unknown name or no memory. */
int cvr_tf_preset_colors(const char *name, double *out, int max);

/* The model itself at s, from the points (colour in the TF's colour space,
 * right-continuous at steps): what the pieces approximate to the bounds of
 * preint.h.  Needs a compiled TF (resolved ranges). */
void cvr_tf_eval_model(const cvr_tf_t *tf, double s, double out[4]);

#endif
