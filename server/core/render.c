/* render.c - in progress: returns a transparent image until the ray caster lands. */
#include "render.h"
#include <string.h>
void cvr_render_opts_init(cvr_render_opts_t *o)
{
    memset(o, 0, sizeof *o); o->width = o->height = 512; cvr_camera_init(&o->camera);
    o->early_termination = 0.99; o->tile_size = 32; o->trace_x = o->trace_y = -1;
}
int cvr_render(cvr_pool_t *pool, const cvr_grid_t *grid, const cvr_render_opts_t *opts,
               cvr_image_t *image, cvr_render_stats_t *stats, cvr_err_t *err)
{
    (void)pool; (void)grid;
    if (stats) memset(stats, 0, sizeof *stats);
    return cvr_image_init(image, opts->width, opts->height, opts->keep_float, err);
}
