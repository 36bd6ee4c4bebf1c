/* gen.c - in progress: only "box" for now. */
#include "gen.h"
#include <string.h>
static const cvr_gen_info_t GENS[] = { { "box", { 16, 16, 16 }, 0.0, "rectilinear box [0,1]^3" } };
const cvr_gen_info_t *cvr_gen_list(int *count) { *count = 1; return GENS; }
void cvr_gen_opts_init(cvr_gen_opts_t *o) { memset(o, 0, sizeof *o); o->amplitude = -1; o->seed = 1; }
int cvr_generate(const char *name, const cvr_gen_opts_t *opts, cvr_grid_t **out, cvr_err_t *err)
{
    if (strcmp(name, "box")) return cvr_err_set(err, CVR_ENOTFOUND, "generator.name", "unknown generator '%s'", name);
    int32_t d[3] = { 16, 16, 16 };
    if (opts && opts->dims[0] > 0) memcpy(d, opts->dims, sizeof d);
    const char *names[2] = { "scalar", "linear" };
    cvr_grid_t *g;
    int rc = cvr_grid_create(d, 2, names, 0, &g, err);
    if (rc) return rc;
    for (int k = 0; k < d[2]; k++) for (int j = 0; j < d[1]; j++) for (int i = 0; i < d[0]; i++) {
        int64_t v = cvr_grid_index(g, i, j, k);
        float x = (float)i / (d[0] - 1), y = (float)j / (d[1] - 1), z = (float)k / (d[2] - 1);
        g->xyz[3 * v] = x; g->xyz[3 * v + 1] = y; g->xyz[3 * v + 2] = z;
        g->fields[0].values[v] = x * x + y * y + z * z;
        g->fields[1].values[v] = (float)cvr_gen_linear(x, y, z);
    }
    cvr_grid_update_bounds(g); cvr_grid_update_ranges(g);
    *out = g; return 0;
}
