/* gen.h - built-in grid generators: the embedded demo grids and the test
 * fixtures, each with analytic fields.
 *
 * Every generator yields the fields "scalar" (a smooth field that shows the
 * grid's structure) and "linear" (exactly x + 2y + 3z, for interpolation
 * tests).  Geometry is a pure function of (name, opts): the same options
 * always give bitwise the same grid.
 * Callers: gridsrc.c ("generator" sources), serve.c (the demo grids),
 * `cvrd bench`, the tests and cvrt.
 */
#ifndef CVR_GEN_H
#define CVR_GEN_H

#include <stdint.h>

#include "blocks.h"
#include "grid.h"

typedef struct cvr_gen_opts {
    int32_t  dims[3];     /* 0 in any slot -> the generator's default dims */
    double   amplitude;   /* warp / jitter strength; < 0 -> generator default */
    uint32_t seed;        /* jitter seed (concave_box) */
    int      hole;        /* 1: blank an interior block of vertices (IBLANK) */
    int32_t  blocks[3];   /* cvr_generate_blocks: split into blocks[0] x [1] x [2] blocks (0 = 1) */
} cvr_gen_opts_t;

typedef struct cvr_gen_info {
    const char *name;
    int32_t     default_dims[3];
    double      default_amplitude;
    const char *description;
} cvr_gen_info_t;

/* The generator table; *count receives its length. */
const cvr_gen_info_t *cvr_gen_list(int *count);

/* Default options: dims 0 (defaults), amplitude -1, seed 1, no hole, one block. */
void cvr_gen_opts_init(cvr_gen_opts_t *o);

/* Build grid `name`.  Returns 0 and *out (caller frees), or CVR_ENOTFOUND for
 * an unknown name / CVR_EINVAL for bad dims, *out untouched. */
int cvr_generate(const char *name, const cvr_gen_opts_t *opts, cvr_grid_t **out,
                 cvr_err_t *err);

/* Build grid `name` as a set of blocks: the grid of cvr_generate split
 * along its index axes into opts->blocks[0] x [1] x [2] blocks with the
 * split faces duplicated (cvr_blocks_split), or one block.  Returns 0 and
 * *out (an owning set, caller frees), or a code with *out empty. */
int cvr_generate_blocks(const char *name, const cvr_gen_opts_t *opts, cvr_blocks_t *out, cvr_err_t *err);

/* The analytic "linear" field. */
static inline double cvr_gen_linear(double x, double y, double z) { return x + 2.0 * y + 3.0 * z; }

#endif
