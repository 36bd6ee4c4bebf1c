/* tf.c - in progress: defaults and compile only. */
#include "tf.h"
#include <math.h>
#include <string.h>
static const char *const NAMES[] = { "Cool to Warm", NULL };
const char *const *cvr_tf_preset_names(void) { return NAMES; }
void cvr_tf_init(cvr_tf_t *tf)
{
    memset(tf, 0, sizeof *tf);
    double rgb[] = { 0, 0.23137254902, 0.298039215686, 0.752941176471, 0.5, 0.865, 0.865, 0.865, 1, 0.705882352941, 0.0156862745098, 0.149019607843 };
    memcpy(tf->rgb, rgb, sizeof rgb); tf->n_rgb = 3; tf->preset_range = 1;
    tf->unit_distance = 1.0;
}
int cvr_tf_set_preset(cvr_tf_t *tf, const char *name, cvr_err_t *err) { (void)tf; return strcmp(name, "Cool to Warm") ? cvr_err_set(err, CVR_ETF, "transfer_function.preset", "unknown preset '%s'", name) : 0; }
int cvr_tf_set_rgb(cvr_tf_t *tf, const double *p, int n, const char *f, cvr_err_t *e) { (void)tf; (void)p; (void)n; (void)f; (void)e; return 0; }
int cvr_tf_set_opacity(cvr_tf_t *tf, const double *p, int n, const char *f, cvr_err_t *e) { (void)tf; (void)p; (void)n; (void)f; (void)e; return 0; }
int cvr_tf_compile(cvr_tf_t *tf, const float r[2], cvr_err_t *e) { (void)e; tf->lo = r[0]; tf->hi = r[1]; return 0; }
void cvr_tf_eval(const cvr_tf_t *tf, double s, double out[4]) { (void)tf; (void)s; out[0] = out[1] = out[2] = out[3] = 0; }
