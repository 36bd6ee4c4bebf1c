/* test_request.c - the request parser and PNG codec without the daemon:
 * a table of JSON requests with the code and err->field each must give,
 * camera resolution against a generated box (explicit vs default camera,
 * azimuth/elevation/zoom order), TF setters reached, and a PNG round trip
 * at every compression level.  Prints one line per failure and exits 1.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <unistd.h>

#include "confine.h"
#include "png.h"
#include "pngdec.h"
#include "request.h"
#include "testutil.h"

typedef struct {
    cvr_req_mode_t mode;
    const char    *json;
    int            code;
    const char    *field;   /* expected err.field (NULL: do not check) */
} case_t;

static const case_t CASES[] = {
    /* accepted */
    { CVR_REQ_BY_ID, "{\"grid\":\"demo\"}", 0, NULL },
    { CVR_REQ_BY_ID, "{\"grid\":\"a.b-c_9\",\"width\":8192,\"height\":2048}", 0, NULL },
    { CVR_REQ_NO_GRID, "{}", 0, NULL },
    { CVR_REQ_NO_GRID, "{\"shading\":true}", 0, NULL },
    { CVR_REQ_NO_GRID, "{\"shading\":{\"ambient\":0.3,\"specular_power\":40}}", 0, NULL },
    { CVR_REQ_NO_GRID, "{\"surfaces\":[{\"face\":\"kmin\",\"color\":[1,0,0],\"i\":[0,3],\"j\":[2,2]}]}", 0, NULL },
    { CVR_REQ_NO_GRID, "{\"shading\":null,\"surfaces\":null}", 0, NULL },
    { CVR_REQ_NO_GRID, "{\"surfaces\":[{\"face\":\"imax\",\"block\":3}]}", 0, NULL },
    { CVR_REQ_NO_GRID, "{\"camera\":{\"azimuth\":30,\"elevation\":20,\"zoom\":1.5}}", 0, NULL },
    { CVR_REQ_NO_GRID, "{\"camera\":{\"position\":[0,0,5],\"focal_point\":[0,0,0]}}", 0, NULL },
    { CVR_REQ_NO_GRID, "{\"transfer_function\":{\"preset\":\"Cool to Warm\",\"range\":[0,1]}}", 0, NULL },
    { CVR_REQ_NO_GRID, "{\"transfer_function\":{\"preset\":{\"Name\":\"x\",\"ColorSpace\":\"Diverging\",\"RGBPoints\":[0,0,0,1,1,1,0,0]}}}", 0, NULL },
    { CVR_REQ_NO_GRID, "{\"transfer_function\":{\"preset\":[{\"RGBPoints\":[0,0,0,1,1,1,0,0]}]}}", 0, NULL },
    { CVR_REQ_NO_GRID, "{\"sample_distance\":null,\"background\":[1,1,1],\"png_compression\":9,\"tile_size\":16}", 0, NULL },
    { CVR_REQ_NO_GRID, "{\"tile_size\":256}", 0, NULL },
    { CVR_REQ_NO_GRID, "{\"vertices\":[0,0,0,1,1,1]}", 0, NULL },
    { CVR_REQ_NO_GRID, "{\"vertices\":\"AACAPwAAgD8AAIA/\"}", 0, NULL },
    { CVR_REQ_NO_GRID, "{\"vertices\":\"AACAPwAAgD8AAIA\"}", CVR_ESIZE, "vertices" },
    { CVR_REQ_NO_GRID, "{\"vertices\":\"AACAPwAAgD8=\"}", CVR_ESIZE, "vertices" },
    { CVR_REQ_NO_GRID, "{\"vertices\":\"AACAPwAA*D8AAIA/\"}", CVR_EINVAL, "vertices" },
    { CVR_REQ_NO_GRID, "{\"vertices\":\"AACAPwAAwH8AAIA/\"}", CVR_ENONFINITE, "vertices[1]" },
    { CVR_REQ_NO_GRID, "{\"vertices\":\"\"}", CVR_ESIZE, "vertices" },
    { CVR_REQ_INLINE, "{\"grid\":{\"generator\":{\"name\":\"box\",\"dims\":[4,5,6],\"hole\":true}}}", 0, NULL },
    { CVR_REQ_INLINE, "{\"grid\":{\"plot3d\":{\"xyz\":\"a.bin\",\"q\":\"b.bin\",\"block\":0,\"iblank\":\"ignore\"}}}", 0, NULL },
    /* rejected */
    { CVR_REQ_BY_ID, "", CVR_EJSON, "" },
    { CVR_REQ_BY_ID, "{\"grid\":", CVR_EJSON, "" },
    { CVR_REQ_BY_ID, "[1,2]", CVR_ETYPE, "" },
    { CVR_REQ_BY_ID, "{\"grid\":\"a\",\"grid\":\"b\"}", CVR_EJSON, "" },
    { CVR_REQ_BY_ID, "{\"width\":10}", CVR_EMISSING, "grid" },
    { CVR_REQ_BY_ID, "{\"grid\":7}", CVR_ETYPE, "grid" },
    { CVR_REQ_BY_ID, "{\"grid\":\"a/b\"}", CVR_EINVAL, "grid" },
    { CVR_REQ_BY_ID, "{\"grid\":\"\"}", CVR_EINVAL, "grid" },
    { CVR_REQ_NO_GRID, "{\"grid\":\"x\"}", CVR_EUNKNOWN, "grid" },
    { CVR_REQ_NO_GRID, "{\"widht\":5}", CVR_EUNKNOWN, "widht" },
    { CVR_REQ_NO_GRID, "{\"width\":0}", CVR_EINVAL, "width" },
    { CVR_REQ_NO_GRID, "{\"width\":8193}", CVR_ELIMIT, "width" },
    { CVR_REQ_NO_GRID, "{\"width\":8192,\"height\":8192}", CVR_ELIMIT, "" },
    { CVR_REQ_NO_GRID, "{\"width\":10.5}", CVR_ETYPE, "width" },
    { CVR_REQ_NO_GRID, "{\"height\":\"10\"}", CVR_ETYPE, "height" },
    { CVR_REQ_NO_GRID, "{\"field\":\"\"}", CVR_EINVAL, "field" },
    { CVR_REQ_NO_GRID, "{\"camera\":[]}", CVR_ETYPE, "camera" },
    { CVR_REQ_NO_GRID, "{\"camera\":{\"fov\":30}}", CVR_EUNKNOWN, "camera.fov" },
    { CVR_REQ_NO_GRID, "{\"camera\":{\"position\":[0,0]}}", CVR_EINVAL, "camera.position" },
    { CVR_REQ_NO_GRID, "{\"camera\":{\"position\":[0,0,1]}}", CVR_EMISSING, "camera.focal_point" },
    { CVR_REQ_NO_GRID, "{\"camera\":{\"position\":[1,1,1],\"focal_point\":[1,1,1]}}", CVR_ECAMERA, "camera.position" },
    { CVR_REQ_NO_GRID, "{\"camera\":{\"position\":[0,0,1],\"focal_point\":[0,0,0],\"view_up\":[0,0,1]}}", CVR_ECAMERA, "camera.view_up" },
    { CVR_REQ_NO_GRID, "{\"camera\":{\"view_angle\":180}}", CVR_ECAMERA, "camera.view_angle" },
    { CVR_REQ_NO_GRID, "{\"camera\":{\"parallel_scale\":0}}", CVR_ECAMERA, "camera.parallel_scale" },
    { CVR_REQ_NO_GRID, "{\"camera\":{\"zoom\":-1}}", CVR_ECAMERA, "camera.zoom" },
    { CVR_REQ_NO_GRID, "{\"shading\":{\"diffuse\":1.5}}", CVR_EINVAL, "shading.diffuse" },
    { CVR_REQ_NO_GRID, "{\"shading\":{\"shine\":1}}", CVR_EUNKNOWN, NULL },
    { CVR_REQ_NO_GRID, "{\"shading\":\"on\"}", CVR_ETYPE, "shading" },
    { CVR_REQ_NO_GRID, "{\"surfaces\":[{\"face\":\"top\"}]}", CVR_EINVAL, "surfaces[0].face" },
    { CVR_REQ_NO_GRID, "{\"surfaces\":[{\"color\":[1,1,1]}]}", CVR_EMISSING, "surfaces[0].face" },
    { CVR_REQ_NO_GRID, "{\"surfaces\":[{\"face\":\"imin\",\"i\":[0,1]}]}", CVR_EINVAL, "surfaces[0].i" },
    { CVR_REQ_NO_GRID, "{\"surfaces\":[{\"face\":\"jmax\",\"k\":[3,1]}]}", CVR_EINVAL, "surfaces[0].k" },
    { CVR_REQ_NO_GRID, "{\"surfaces\":[{\"face\":\"jmax\",\"color\":[2,0,0]}]}", CVR_EINVAL, "surfaces[0].color" },
    { CVR_REQ_NO_GRID, "{\"surfaces\":[{\"face\":\"jmax\",\"block\":-1}]}", CVR_EINVAL, "surfaces[0].block" },
    { CVR_REQ_NO_GRID, "{\"surfaces\":[{\"face\":\"jmax\",\"block\":1.5}]}", CVR_EINVAL, "surfaces[0].block" },
    { CVR_REQ_NO_GRID, "{\"camera\":{\"position\":[0,\"a\",0],\"focal_point\":[0,0,0]}}", CVR_ETYPE, "camera.position[1]" },
    { CVR_REQ_NO_GRID, "{\"camera\":{\"parallel_projection\":1}}", CVR_ETYPE, "camera.parallel_projection" },
    { CVR_REQ_NO_GRID, "{\"transfer_function\":{\"colors\":[]}}", CVR_EUNKNOWN, "transfer_function.colors" },
    { CVR_REQ_NO_GRID, "{\"transfer_function\":{\"preset\":\"Nope\"}}", CVR_ETF, "transfer_function.preset" },
    { CVR_REQ_NO_GRID, "{\"transfer_function\":{\"preset\":5}}", CVR_ETYPE, "transfer_function.preset" },
    { CVR_REQ_NO_GRID, "{\"transfer_function\":{\"preset\":{\"Name\":\"x\"}}}", CVR_EMISSING, "transfer_function.preset.RGBPoints" },
    { CVR_REQ_NO_GRID, "{\"transfer_function\":{\"rgb_points\":[0,0,0]}}", CVR_ETF, "transfer_function.rgb_points" },
    { CVR_REQ_NO_GRID, "{\"transfer_function\":{\"rgb_points\":[1,0,0,0,0,1,1,1]}}", CVR_ETF, "transfer_function.rgb_points[4]" },
    { CVR_REQ_NO_GRID, "{\"transfer_function\":{\"rgb_points\":[0,0,0,2]}}", CVR_ETF, "transfer_function.rgb_points[3]" },
    { CVR_REQ_NO_GRID, "{\"transfer_function\":{\"opacity_points\":[0,0,1,0.5,0.5,1]}}", CVR_ETF, "transfer_function.opacity_points[4]" },
    { CVR_REQ_NO_GRID, "{\"transfer_function\":{\"opacity_points\":[0,0,1]}}", CVR_ETF, "transfer_function.opacity_points" },
    { CVR_REQ_NO_GRID, "{\"transfer_function\":{\"range\":[1,1]}}", CVR_ETF, "transfer_function.range" },
    { CVR_REQ_NO_GRID, "{\"transfer_function\":{\"range\":[0]}}", CVR_EINVAL, "transfer_function.range" },
    { CVR_REQ_NO_GRID, "{\"transfer_function\":{\"unit_distance\":0}}", CVR_ETF, "transfer_function.unit_distance" },
    { CVR_REQ_NO_GRID, "{\"background\":[0,0,0,2]}", CVR_EINVAL, "background" },
    { CVR_REQ_NO_GRID, "{\"background\":[0,0]}", CVR_EINVAL, "background" },
    { CVR_REQ_NO_GRID, "{\"early_termination\":0}", CVR_EINVAL, "early_termination" },
    { CVR_REQ_NO_GRID, "{\"sample_distance\":-1}", CVR_EINVAL, "sample_distance" },
    { CVR_REQ_NO_GRID, "{\"png_compression\":10}", CVR_EINVAL, "png_compression" },
    { CVR_REQ_NO_GRID, "{\"tile_size\":2}", CVR_EINVAL, "tile_size" },
    { CVR_REQ_NO_GRID, "{\"tile_size\":257}", CVR_EINVAL, "tile_size" },   /* bucket pixels are uint16_t */
    { CVR_REQ_NO_GRID, "{\"vertices\":[0,0]}", CVR_ESIZE, "vertices" },
    { CVR_REQ_NO_GRID, "{\"vertices\":[]}", CVR_ESIZE, "vertices" },
    { CVR_REQ_NO_GRID, "{\"vertices\":[0,0,1e39]}", CVR_ENONFINITE, "vertices[2]" },
    { CVR_REQ_NO_GRID, "{\"vertices\":[0,null,0]}", CVR_ETYPE, "vertices[1]" },
    { CVR_REQ_NO_GRID, "{\"vertices\":[NaN,0,0]}", CVR_EJSON, "" },
    { CVR_REQ_INLINE, "{}", CVR_EMISSING, "grid" },
    { CVR_REQ_INLINE, "{\"grid\":{\"plot3d\":{}}}", CVR_EMISSING, "grid.plot3d.xyz" },
    { CVR_REQ_INLINE, "{\"grid\":{\"plot3d\":{\"xyz\":\"a\",\"iblank\":\"maybe\"}}}", CVR_EINVAL, "grid.plot3d.iblank" },
    { CVR_REQ_INLINE, "{\"grid\":{\"plot3d\":{\"xyz\":\"a\",\"bogus\":1}}}", CVR_EUNKNOWN, "grid.plot3d.bogus" },
    { CVR_REQ_INLINE, "{\"grid\":{\"generator\":{\"name\":\"box\",\"dims\":[1,2,2]}}}", CVR_EINVAL, "grid.generator.dims[0]" },
    { CVR_REQ_INLINE, "{\"grid\":{\"generator\":{\"name\":\"box\"},\"plot3d\":{\"xyz\":\"a\"}}}", CVR_EINVAL, "grid" },
};

static void test_table(void)
{
    for (size_t i = 0; i < sizeof CASES / sizeof CASES[0]; i++) {
        const case_t *c = &CASES[i];
        cvr_render_request_t r;
        cvr_err_t err;
        cvr_err_clear(&err);
        int rc = cvr_request_parse(c->json, strlen(c->json), c->mode, &r, &err);
        TU_CHECK(rc == c->code, "case %zu %s: code %d (%s) want %d; msg: %s", i, c->json, rc,
                 cvr_errname(rc), c->code, err.msg);
        if (c->code && c->field)
            TU_CHECK(!strcmp(err.field, c->field), "case %zu %s: field '%s' want '%s' (%s)", i,
                     c->json, err.field, c->field, err.msg);
        if (c->code) TU_CHECK(r.tf == NULL && r.vertices == NULL, "case %zu: output not freed", i);
        if (c->code) TU_CHECK(err.msg[0] != '\0', "case %zu: empty message", i);
        cvr_request_free(&r);
    }
}

static const char *const GRID_CASES[][3] = {
    { "{\"id\":\"g\",\"generator\":{\"name\":\"box\"}}", "0", NULL },
    { "{\"id\":\"g\",\"dims\":[2,3,4],\"fields\":[\"a\",\"b\"]}", "0", NULL },
    { "{\"id\":\"g\",\"plot3d\":{\"xyz\":\"x.bin\"}}", "0", NULL },
    { "{\"generator\":{\"name\":\"box\"}}", "-16", "id" },
    { "{\"id\":\"bad id\",\"generator\":{\"name\":\"box\"}}", "-1", "id" },
    { "{\"id\":\"g\"}", "-16", "" },
    { "{\"id\":\"g\",\"dims\":[2,2,2],\"generator\":{\"name\":\"box\"}}", "-1", "" },
    { "{\"id\":\"g\",\"fields\":[\"a\"]}", "-1", "fields" },
    { "{\"id\":\"g\",\"dims\":[2,2,2],\"fields\":[\"a\",\"a\"]}", "-1", "fields[1]" },
    { "{\"id\":\"g\",\"dims\":[2,2,2],\"fields\":[\"a b\"]}", "-1", "fields[0]" },
    { "{\"id\":\"g\",\"dims\":[2,2],\"fields\":[]}", "-1", "dims" },
    { "{\"id\":\"g\",\"generator\":{\"name\":\"box\",\"seed\":-1}}", "-1", "generator.seed" },
    { "{\"id\":\"g\",\"extra\":1,\"generator\":{\"name\":\"box\"}}", "-17", "extra" },
    /* blocks: a generator split, a list of sources */
    { "{\"id\":\"g\",\"generator\":{\"name\":\"box\",\"blocks\":[2,1,3]}}", "0", NULL },
    { "{\"id\":\"g\",\"generator\":{\"name\":\"box\",\"blocks\":[0,1,1]}}", "-1", "generator.blocks[0]" },
    { "{\"id\":\"g\",\"generator\":{\"name\":\"box\",\"blocks\":[2,2]}}", "-1", "generator.blocks" },
    { "{\"id\":\"g\",\"blocks\":[{\"generator\":{\"name\":\"box\"}},{\"dims\":[3,3,3],\"fields\":[\"t\"]}]}",
      "0", NULL },
    { "{\"id\":\"g\",\"blocks\":[]}", "-1", "blocks" },
    { "{\"id\":\"g\",\"blocks\":{}}", "-15", "blocks" },
    { "{\"id\":\"g\",\"blocks\":[{\"generator\":{\"name\":\"box\"}},{\"dim\":[3,3,3]}]}", "-17", "blocks[1].dim" },
    { "{\"id\":\"g\",\"blocks\":[{\"id\":\"x\",\"generator\":{\"name\":\"box\"}}]}", "-17", "blocks[0].id" },
    { "{\"id\":\"g\",\"blocks\":[{\"blocks\":[{\"generator\":{\"name\":\"box\"}}]}]}", "-1", "blocks[0].blocks" },
    { "{\"id\":\"g\",\"blocks\":[{\"dims\":[3,3,1]}]}", "-1", "blocks[0].dims[2]" },
    { "{\"id\":\"g\",\"blocks\":[{\"plot3d\":{\"xyz\":\"a.bin\",\"block\":-1}}]}", "-1", "blocks[0].plot3d.block" },
    { "{\"id\":\"g\",\"blocks\":[{}]}", "-16", "blocks[0]" },
    { "{\"id\":\"g\",\"blocks\":[5]}", "-15", "blocks[0]" },
    { "{\"id\":\"g\",\"blocks\":[{\"generator\":{\"name\":\"box\"}}],\"dims\":[2,2,2]}", "-1", "" },
};

static void test_grid_source(void)
{
    for (size_t i = 0; i < sizeof GRID_CASES / sizeof GRID_CASES[0]; i++) {
        cvr_grid_source_t src;
        cvr_err_t err;
        cvr_err_clear(&err);
        int rc = cvr_grid_source_parse(GRID_CASES[i][0], strlen(GRID_CASES[i][0]), &src, &err);
        int want = atoi(GRID_CASES[i][1]);
        TU_CHECK(rc == want, "grid case %zu %s: %d want %d (%s)", i, GRID_CASES[i][0], rc, want, err.msg);
        if (want && GRID_CASES[i][2])
            TU_CHECK(!strcmp(err.field, GRID_CASES[i][2]), "grid case %zu: field '%s' want '%s'", i,
                     err.field, GRID_CASES[i][2]);
        cvr_grid_source_free(&src);
    }
    /* A generator source loads, bounded by max_vertices. */
    cvr_grid_source_t src;
    cvr_err_t err;
    const char *j = "{\"id\":\"g\",\"generator\":{\"name\":\"box\",\"dims\":[5,6,7]}}";
    TU_CHECK(cvr_grid_source_parse(j, strlen(j), &src, &err) == 0, "generator parse: %s", err.msg);
    cvr_blocks_t g;
    TU_CHECK(cvr_grid_source_load(&src, NULL, 0, 1000, &g, &err) == 0, "generator load: %s", err.msg);
    TU_CHECK(g.n == 1 && g.b[0]->dims[0] == 5 && g.b[0]->dims[1] == 6 && g.b[0]->dims[2] == 7, "generator dims");
    cvr_blocks_free(&g);
    TU_CHECK(cvr_grid_source_load(&src, NULL, 0, 100, &g, &err) == CVR_ELIMIT && g.n == 0,
             "max_vertices enforced: %s", err.msg);
    TU_CHECK(strstr(err.msg, "max_vertices") != NULL, "limit named: %s", err.msg);
    /* Unknown generator: 404 naming the member. */
    j = "{\"id\":\"g\",\"generator\":{\"name\":\"teapot\"}}";
    cvr_grid_source_parse(j, strlen(j), &src, &err);
    TU_CHECK(cvr_grid_source_load(&src, NULL, 0, 0, &g, &err) == CVR_ENOTFOUND, "unknown generator");
    TU_CHECK(!strcmp(err.field, "generator.name"), "unknown generator field '%s'", err.field);
    /* A split generator: blocks along i and k, the split faces held twice
     * (5 vertices along i in 2 blocks: 3 + 3). */
    j = "{\"id\":\"g\",\"generator\":{\"name\":\"box\",\"dims\":[5,4,7],\"blocks\":[2,1,3]}}";
    cvr_grid_source_parse(j, strlen(j), &src, &err);
    TU_CHECK(cvr_grid_source_load(&src, NULL, 0, 1000, &g, &err) == 0 && g.n == 6, "split generator: %s", err.msg);
    TU_CHECK(g.n == 6 && g.b[0]->dims[0] == 3 && g.b[1]->dims[0] == 3 && g.b[0]->dims[2] == 3 &&
                 cvr_blocks_vertices(&g) == 2 * 3 * 4 * (3 + 3 + 3),
             "split generator: block dims");
    cvr_blocks_free(&g);
    TU_CHECK(cvr_grid_source_load(&src, NULL, 0, 140, &g, &err) == CVR_ELIMIT && !strcmp(err.field, "generator.blocks"),
             "split faces count against max_vertices: %s", err.msg);
    j = "{\"id\":\"g\",\"generator\":{\"name\":\"box\",\"dims\":[5,4,7],\"blocks\":[5,1,1]}}";
    cvr_grid_source_parse(j, strlen(j), &src, &err);
    TU_CHECK(cvr_grid_source_load(&src, NULL, 0, 0, &g, &err) == CVR_EINVAL && !strcmp(err.field, "generator.blocks"),
             "more blocks than cells: %s (%s)", err.msg, err.field);
    /* A list: the blocks of each source in order; their fields must agree. */
    j = "{\"id\":\"g\",\"blocks\":[{\"generator\":{\"name\":\"box\",\"dims\":[3,3,3]}},"
        "{\"generator\":{\"name\":\"annulus\",\"blocks\":[1,2,1]}}]}";
    TU_CHECK(cvr_grid_source_parse(j, strlen(j), &src, &err) == 0, "list parse: %s", err.msg);
    TU_CHECK(cvr_grid_source_load(&src, NULL, 0, 0, &g, &err) == 0 && g.n == 3 && g.b[0]->dims[0] == 3 &&
                 g.b[1]->dims[0] == 12 && g.nfields == 2,
             "list: 1 + 2 blocks: %s", err.msg);
    cvr_blocks_free(&g);
    TU_CHECK(cvr_grid_source_load(&src, NULL, 0, 4710, &g, &err) == CVR_ELIMIT && !strcmp(err.field, "blocks") &&
                 strstr(err.msg, "max_vertices"),
             "a list is bounded by max_vertices as a whole: %s", err.msg);
    cvr_grid_source_free(&src);
    j = "{\"id\":\"g\",\"blocks\":[{\"generator\":{\"name\":\"box\",\"dims\":[3,3,3]}},"
        "{\"dims\":[3,3,3],\"fields\":[\"linear\",\"t\"]}]}";
    cvr_grid_source_parse(j, strlen(j), &src, &err);
    TU_CHECK(cvr_grid_source_load(&src, NULL, 0, 0, &g, &err) == CVR_EINVAL && !strcmp(err.field, "blocks[1]") &&
                 g.n == 0 && strstr(err.msg, "linear, t") && strstr(err.msg, "scalar, linear"),
             "blocks whose fields differ: %s (%s)", err.msg, err.field);
    cvr_grid_source_free(&src);
    j = "{\"id\":\"g\",\"blocks\":[{\"dims\":[3,3,3]},{\"plot3d\":{\"xyz\":\"no-such-file-here.bin\"}}]}";
    cvr_grid_source_parse(j, strlen(j), &src, &err);
    TU_CHECK(cvr_grid_source_reads_files(&src), "a list with a PLOT3D source reads files");
    TU_CHECK(cvr_grid_source_load(&src, "/tmp", 1, 0, &g, &err) == CVR_ENOTFOUND &&
                 !strcmp(err.field, "blocks[1].plot3d.xyz"),
             "a part's file names its member: %s (%s)", err.msg, err.field);
    cvr_grid_source_free(&src);
    /* Confinement: a path leaving the base is 403 whether it exists or not. */
    j = "{\"id\":\"g\",\"plot3d\":{\"xyz\":\"../../../../etc/passwd\"}}";
    cvr_grid_source_parse(j, strlen(j), &src, &err);
    TU_CHECK(cvr_grid_source_load(&src, "/tmp", 1, 0, &g, &err) == CVR_EFORBIDDEN, "traversal: %s", err.msg);
    j = "{\"id\":\"g\",\"plot3d\":{\"xyz\":\"../no/such/file\"}}";
    cvr_grid_source_parse(j, strlen(j), &src, &err);
    TU_CHECK(cvr_grid_source_load(&src, "/tmp", 1, 0, &g, &err) == CVR_EFORBIDDEN, "lexical traversal: %s", err.msg);
    j = "{\"id\":\"g\",\"plot3d\":{\"xyz\":\"no-such-file-here.bin\"}}";
    cvr_grid_source_parse(j, strlen(j), &src, &err);
    TU_CHECK(cvr_grid_source_load(&src, "/tmp", 1, 0, &g, &err) == CVR_ENOTFOUND, "missing file: %s", err.msg);
    TU_CHECK(!strcmp(err.field, "plot3d.xyz"), "missing file field '%s'", err.field);
}

/* An outside path gets the same 403 and the same message whether it
 * exists or not: "..", absolute, through a symlinked directory, a symlink
 * to a file and a dangling one.  Inside, a missing file is 404. */
static void test_confine(void)
{
    char base[] = "/tmp/cvr-confine-XXXXXX", out[] = "/tmp/cvr-outside-XXXXXX", p[PATH_MAX], q[PATH_MAX];
    TU_CHECK(mkdtemp(base) && mkdtemp(out), "mkdtemp");
    snprintf(p, sizeof p, "%s/exists.bin", out);
    FILE *f = fopen(p, "w");
    TU_CHECK(f != NULL, "create %s", p);
    if (f) fclose(f);
    snprintf(p, sizeof p, "%s/dir", base);
    TU_CHECK(symlink(out, p) == 0, "symlink dir");
    snprintf(p, sizeof p, "%s/file", base), snprintf(q, sizeof q, "%s/exists.bin", out);
    TU_CHECK(symlink(q, p) == 0, "symlink file");
    snprintf(p, sizeof p, "%s/dangling", base), snprintf(q, sizeof q, "%s/nosuch.bin", out);
    TU_CHECK(symlink(q, p) == 0, "symlink dangling");
    snprintf(p, sizeof p, "%s/rel", base), snprintf(q, sizeof q, "../%s/nosuch.bin", out + 5);
    TU_CHECK(symlink(q, p) == 0, "symlink relative dangling");
    char pairs[5][2][256];
    snprintf(pairs[0][0], 256, "../%s/exists.bin", out + 5);
    snprintf(pairs[0][1], 256, "../%s/nosuch.bin", out + 5);
    snprintf(pairs[1][0], 256, "%s/exists.bin", out);
    snprintf(pairs[1][1], 256, "%s/nosuch.bin", out);
    snprintf(pairs[2][0], 256, "dir/exists.bin");
    snprintf(pairs[2][1], 256, "dir/nosuch/deeper.bin");
    snprintf(pairs[3][0], 256, "file");
    snprintf(pairs[3][1], 256, "dangling");
    snprintf(pairs[4][0], 256, "dir/./exists.bin");
    snprintf(pairs[4][1], 256, "rel");
    for (int i = 0; i < 5; i++)
        for (int k = 0; k < 2; k++) {
            char real[PATH_MAX], want[320];
            cvr_err_t err;
            int rc = cvr_confine_path(base, pairs[i][k], 1, "plot3d.xyz", real, &err);
            snprintf(want, sizeof want, "plot3d.xyz '%.255s' is outside the data directory", pairs[i][k]);
            TU_CHECK(rc == CVR_EFORBIDDEN && !strcmp(err.field, "plot3d.xyz") && !strcmp(err.msg, want),
                     "%s outside path %s: %d '%s'", k ? "missing" : "existing", pairs[i][k], rc, err.msg);
        }
    char real[PATH_MAX];
    cvr_err_t err;
    TU_CHECK(cvr_confine_path(base, "nosuch.bin", 1, "plot3d.xyz", real, &err) == CVR_ENOTFOUND,
             "missing inside: 404 (%s)", err.msg);
    TU_CHECK(cvr_confine_path(base, "file", 0, "plot3d.xyz", real, &err) == 0, "unconfined: %s", err.msg);
    const char *names[] = { "dir", "file", "dangling", "rel" };
    for (int i = 0; i < 4; i++) snprintf(p, sizeof p, "%s/%s", base, names[i]), unlink(p);
    snprintf(p, sizeof p, "%s/exists.bin", out), unlink(p);
    rmdir(base), rmdir(out);
}

static double dist(const double a[3], const double b[3])
{
    return sqrt((a[0] - b[0]) * (a[0] - b[0]) + (a[1] - b[1]) * (a[1] - b[1]) + (a[2] - b[2]) * (a[2] - b[2]));
}

/* sample_distance >= the bounding-box diagonal / CVR_MAX_SAMPLES_PER_RAY of
 * the grid as rendered (inline vertices: theirs), refused by resolve
 * (named limit) and by the renderer for its other callers. */
static void test_work_bound(const cvr_grid_t *g)
{
    double dmin = cvr_render_min_sample_distance(g->bounds), d2 = 0;
    for (int a = 0; a < 3; a++) d2 += pow((double)g->bounds[2 * a + 1] - g->bounds[2 * a], 2);
    TU_CHECK(fabs(dmin - sqrt(d2) / CVR_MAX_SAMPLES_PER_RAY) < 1e-15, "min sample distance %g", dmin);
    const double sds[] = { 1e-30, 1e-6, 0.999 * dmin, 1.001 * dmin };
    cvr_err_t err;
    cvr_blocks_t gs;   /* resolve takes the grid as its blocks: here one */
    cvr_blocks_wrap(&gs, (cvr_grid_t *)g);
    for (int i = 0; i < 4; i++) {
        char j[128];
        snprintf(j, sizeof j, "{\"sample_distance\":%.17g}", sds[i]);
        cvr_render_request_t r;
        cvr_render_opts_t o;
        TU_CHECK(cvr_request_parse(j, strlen(j), CVR_REQ_NO_GRID, &r, &err) == 0, "parse %s: %s", j, err.msg);
        int rc = cvr_request_resolve(&r, &gs, &o, &err);
        if (i < 3)
            TU_CHECK(rc == CVR_ELIMIT && !strcmp(err.field, "sample_distance") &&
                         strstr(err.msg, "limit max_samples_per_ray=4096"),
                     "sample_distance %g: %d %s", sds[i], rc, err.msg);
        else
            TU_CHECK(rc == 0, "sample_distance %g at the limit: %s", sds[i], err.msg);
        cvr_request_free(&r);
    }
    /* The renderer refuses it too. */
    cvr_pool_t *pool = NULL;
    TU_CHECK(cvr_pool_create(1, &pool, &err) == 0, "pool");
    cvr_tf_t *tf = malloc(sizeof *tf);
    tu_const_tf(tf, 0.5, 1.0);
    cvr_render_opts_t o;
    cvr_render_opts_init(&o);
    o.width = o.height = 4, o.tf = tf, o.sample_distance = 1e-30;
    cvr_camera_reset(&o.camera, g->bounds, 1.0);
    cvr_image_t im;
    TU_CHECK(cvr_render(pool, g, &o, &im, NULL, &err) == CVR_ELIMIT && !strcmp(err.field, "sample_distance"),
             "cvr_render sample_distance 1e-30: %s", err.msg);
    o.sample_distance = 1.001 * dmin;
    TU_CHECK(cvr_render(pool, g, &o, &im, NULL, &err) == 0, "cvr_render at the limit: %s", err.msg);
    cvr_image_free(&im);
    free(tf);
    cvr_pool_destroy(pool);
    /* With inline vertices: the bound of the moved grid (scaled by 10). */
    size_t n = (size_t)(3 * g->n_vertices), cap = n * 24 + 64, len = 0;
    char *j = malloc(cap);
    len += (size_t)snprintf(j + len, cap - len, "{\"sample_distance\":%.17g,\"vertices\":[", 2 * dmin);
    for (size_t k = 0; k < n; k++) len += (size_t)snprintf(j + len, cap - len, "%s%.9g", k ? "," : "", 10 * g->xyz[k]);
    snprintf(j + len, cap - len, "]}");
    cvr_render_request_t r;
    TU_CHECK(cvr_request_parse(j, strlen(j), CVR_REQ_NO_GRID, &r, &err) == 0, "parse moved: %s", err.msg);
    TU_CHECK(cvr_request_resolve(&r, &gs, &o, &err) == CVR_ELIMIT, "2x the limit of the unmoved grid, 0.2x the moved");
    cvr_request_free(&r);
    free(j);
}

static void test_resolve(void)
{
    cvr_gen_opts_t go;
    cvr_gen_opts_init(&go);
    cvr_grid_t *g = NULL;
    cvr_err_t err;
    TU_CHECK(cvr_generate("box", &go, &g, &err) == 0, "box: %s", err.msg);
    if (!g) return;
    cvr_blocks_t gs;   /* resolve takes the grid as its blocks: here one */
    cvr_blocks_wrap(&gs, g);
    cvr_render_request_t r;
    cvr_render_opts_t o;
    const char *j = "{\"width\":300,\"height\":200}";
    TU_CHECK(cvr_request_parse(j, strlen(j), CVR_REQ_NO_GRID, &r, &err) == 0, "parse: %s", err.msg);
    TU_CHECK(cvr_request_resolve(&r, &gs, &o, &err) == 0, "resolve: %s", err.msg);
    /* Default camera == ResetCamera on the bounds, looking down -z. */
    cvr_camera_t ref;
    cvr_camera_init(&ref);
    cvr_camera_reset(&ref, g->bounds, 1.5);
    TU_CHECK(dist(o.camera.position, ref.position) < 1e-12 && dist(o.camera.focal_point, ref.focal_point) < 1e-12,
             "default camera = reset camera");
    TU_CHECK(o.width == 300 && o.height == 200 && o.field == 0 && o.tf == r.tf && o.tile_size == 32,
             "opts copied");
    cvr_request_free(&r);

    /* azimuth, elevation, zoom are applied in that order to the reset camera. */
    j = "{\"camera\":{\"azimuth\":40,\"elevation\":25,\"zoom\":2}}";
    TU_CHECK(cvr_request_parse(j, strlen(j), CVR_REQ_NO_GRID, &r, &err) == 0, "parse: %s", err.msg);
    TU_CHECK(cvr_request_resolve(&r, &gs, &o, &err) == 0, "resolve: %s", err.msg);
    cvr_camera_init(&ref);
    cvr_camera_reset(&ref, g->bounds, 1.0);
    cvr_camera_azimuth(&ref, 40);
    cvr_camera_elevation(&ref, 25);
    cvr_camera_zoom(&ref, 2);
    TU_CHECK(dist(o.camera.position, ref.position) < 1e-12 && fabs(o.camera.view_angle - 15) < 1e-12,
             "azimuth/elevation/zoom order");
    cvr_request_free(&r);

    /* Explicit camera used as given; view_up defaults to +y. */
    j = "{\"camera\":{\"position\":[3,4,5],\"focal_point\":[0.5,0.5,0.5],\"view_angle\":40}}";
    TU_CHECK(cvr_request_parse(j, strlen(j), CVR_REQ_NO_GRID, &r, &err) == 0, "parse: %s", err.msg);
    TU_CHECK(cvr_request_resolve(&r, &gs, &o, &err) == 0, "resolve: %s", err.msg);
    double p[3] = { 3, 4, 5 };
    TU_CHECK(dist(o.camera.position, p) == 0 && o.camera.view_up[1] == 1 && o.camera.view_angle == 40,
             "explicit camera");
    cvr_request_free(&r);

    /* Unknown field: 404 naming "field"; vertex count mismatch: size_mismatch. */
    j = "{\"field\":\"nope\"}";
    cvr_request_parse(j, strlen(j), CVR_REQ_NO_GRID, &r, &err);
    TU_CHECK(cvr_request_resolve(&r, &gs, &o, &err) == CVR_ENOTFOUND && !strcmp(err.field, "field"),
             "unknown field: %s", err.msg);
    cvr_request_free(&r);
    j = "{\"field\":\"linear\",\"vertices\":[0,0,0]}";
    cvr_request_parse(j, strlen(j), CVR_REQ_NO_GRID, &r, &err);
    TU_CHECK(cvr_request_resolve(&r, &gs, &o, &err) == CVR_ESIZE && !strcmp(err.field, "vertices"),
             "vertex count: %s", err.msg);
    cvr_request_free(&r);
    cvr_request_free(&r); /* idempotent */
    /* Inline vertices: one resolve gives the camera of the grid with them
     * applied (the default camera frames the new bounds), and leaves g as
     * it is. */
    {
        int64_t n = g->n_vertices;
        cvr_render_request_t rv;
        j = "{\"camera\":{\"azimuth\":30},\"vertices\":[0,0,0]}";
        TU_CHECK(cvr_request_parse(j, strlen(j), CVR_REQ_NO_GRID, &rv, &err) == 0, "parse: %s", err.msg);
        float *moved = malloc(sizeof(float) * 3 * (size_t)n), *orig = malloc(sizeof(float) * 3 * (size_t)n);
        TU_CHECK(moved && orig, "alloc");
        if (moved && orig) {
            for (int64_t i = 0; i < 3 * n; i++) moved[i] = 2.0f * g->xyz[i] + (i % 3 == 0 ? 5.0f : 0.0f);
            memcpy(orig, g->xyz, sizeof(float) * 3 * (size_t)n);
            float b0[6];
            memcpy(b0, g->bounds, sizeof b0);
            free(rv.vertices);
            rv.vertices = moved;
            rv.n_vertex_floats = 3 * n;
            moved = NULL;
            cvr_render_opts_t ov, oa;
            TU_CHECK(cvr_request_resolve(&rv, &gs, &ov, &err) == 0, "resolve with vertices: %s", err.msg);
            TU_CHECK(!memcmp(g->xyz, orig, sizeof(float) * 3 * (size_t)n) && !memcmp(g->bounds, b0, sizeof b0),
                     "resolve leaves the grid alone");
            memcpy(g->xyz, rv.vertices, sizeof(float) * 3 * (size_t)n);   /* applied, as cvrd render does */
            cvr_grid_update_bounds(g);
            cvr_blocks_update(&gs);
            float *keep = rv.vertices;
            rv.vertices = NULL;
            TU_CHECK(cvr_request_resolve(&rv, &gs, &oa, &err) == 0, "resolve after: %s", err.msg);
            TU_CHECK(dist(ov.camera.position, oa.camera.position) == 0 &&
                     dist(ov.camera.focal_point, oa.camera.focal_point) == 0 &&
                     ov.camera.parallel_scale == oa.camera.parallel_scale,
                     "camera from the new bounds: (%g %g %g) vs applied (%g %g %g)", ov.camera.position[0],
                     ov.camera.position[1], ov.camera.position[2], oa.camera.position[0],
                     oa.camera.position[1], oa.camera.position[2]);
            TU_CHECK(dist(ov.camera.focal_point, (double[3]){ 0.5 * (b0[0] + b0[1]), 0.5 * (b0[2] + b0[3]),
                                                             0.5 * (b0[4] + b0[5]) }) > 1,
                     "and not the camera of the old bounds");
            memcpy(g->xyz, orig, sizeof(float) * 3 * (size_t)n);
            cvr_grid_update_bounds(g);
            cvr_blocks_update(&gs);
            free(keep);
        }
        free(moved);
        free(orig);
        cvr_request_free(&rv);
    }
    /* ParaView ColorSpace selects the interpolation space */
    j = "{\"transfer_function\":{\"preset\":{\"ColorSpace\":\"Lab\",\"RGBPoints\":[0,0,0,0,1,1,1,1]}}}";
    TU_CHECK(cvr_request_parse(j, strlen(j), CVR_REQ_NO_GRID, &r, &err) == 0 && r.tf->lab == 1 &&
              r.tf->diverging == 0 && r.tf->preset_range == 1,
             "ColorSpace Lab -> tf->lab");
    cvr_request_free(&r);
    j = "{\"transfer_function\":{\"preset\":{\"ColorSpace\":\"Diverging\",\"RGBPoints\":[0,0,0,0,1,1,1,1]}}}";
    TU_CHECK(cvr_request_parse(j, strlen(j), CVR_REQ_NO_GRID, &r, &err) == 0 && r.tf->diverging == 1 && r.tf->lab == 0,
             "ColorSpace Diverging -> tf->diverging");
    cvr_request_free(&r);
    j = "{\"width\":0}";
    TU_CHECK(cvr_request_parse(j, strlen(j), CVR_REQ_NO_GRID, &r, &err) == CVR_EINVAL && strstr(err.msg, "[1, 8192]"),
             "width 0 names [1, 8192]: %s", err.msg);
    /* base64 vertices decode to the same floats as the array form */
    j = "{\"vertices\":\"AACAPwAAAEAAAEBA\"}";
    TU_CHECK(cvr_request_parse(j, strlen(j), CVR_REQ_NO_GRID, &r, &err) == 0, "base64: %s", err.msg);
    TU_CHECK(r.n_vertex_floats == 3 && r.vertices[0] == 1 && r.vertices[1] == 2 && r.vertices[2] == 3,
             "base64 float32 little-endian");
    cvr_request_free(&r);
    test_work_bound(g);
    cvr_grid_destroy(g);
}

static void test_png(void)
{
    cvr_image_t im;
    cvr_err_t err;
    TU_CHECK(cvr_image_init(&im, 37, 23, 0, &err) == 0, "image");
    for (int i = 0; i < 37 * 23 * 4; i++) im.rgba8[i] = (uint8_t)(i * 7 + (i >> 5));
    for (int level = 0; level <= 9; level++) {
        cvr_png_t png;
        TU_CHECK(cvr_png_encode(&im, level, &png, &err) == 0, "encode level %d: %s", level, err.msg);
        TU_CHECK(png.len > 8 && !memcmp(png.data, "\x89PNG\r\n\x1a\n", 8), "PNG signature");
        cvr_image_t back;
        TU_CHECK(tu_png_decode(png.data, png.len, &back, &err) == 0, "decode: %s", err.msg);
        TU_CHECK(back.width == 37 && back.height == 23 && !memcmp(back.rgba8, im.rgba8, 37 * 23 * 4),
                 "round trip level %d (row 0 top, straight RGBA)", level);
        cvr_image_free(&back);
        /* the row stream, in bands of 1, 5 and all rows: the same bytes */
        for (int band = 1; band <= 23; band = band == 1 ? 5 : band == 5 ? 23 : 24) {
            cvr_png_stream_t *ps;
            cvr_png_t sp;
            TU_CHECK(cvr_png_stream_begin(37, 23, level, &ps, &err) == 0, "stream begin: %s", err.msg);
            for (int y = 0; y < 23; y += band) cvr_png_stream_rows(ps, im.rgba8, y, y + band < 23 ? y + band : 23);
            TU_CHECK(cvr_png_stream_end(ps, NULL, &sp, &err) == 0, "stream end: %s", err.msg);
            TU_CHECK(sp.len == png.len && !memcmp(sp.data, png.data, png.len),
                     "level %d in bands of %d rows: the bytes of the whole-image encode", level, band);
            cvr_png_free(&sp);
        }
        cvr_png_free(&png);
    }
    /* rows missing or out of order: an error at the end, nothing out */
    {
        cvr_png_stream_t *ps;
        cvr_png_t sp;
        TU_CHECK(cvr_png_stream_begin(37, 23, 1, &ps, &err) == 0, "stream begin: %s", err.msg);
        TU_CHECK(cvr_png_stream_rows(ps, im.rgba8, 0, 10) == 0, "rows 0..9");
        TU_CHECK(cvr_png_stream_end(ps, NULL, &sp, &err) == CVR_EINTERNAL && !sp.data, "rows 10..22 missing");
        /* the rows not handed on, from the image at the end: the same bytes */
        cvr_png_t whole;
        TU_CHECK(cvr_png_encode(&im, 1, &whole, &err) == 0, "encode: %s", err.msg);
        TU_CHECK(cvr_png_stream_begin(37, 23, 1, &ps, &err) == 0, "stream begin: %s", err.msg);
        TU_CHECK(cvr_png_stream_rows(ps, im.rgba8, 0, 7) == 0, "rows 0..6");
        TU_CHECK(cvr_png_stream_end(ps, &im, &sp, &err) == 0 && sp.len == whole.len &&
                     !memcmp(sp.data, whole.data, whole.len), "rows 7..22 taken from the image at the end");
        cvr_png_free(&sp);
        cvr_png_free(&whole);
        TU_CHECK(cvr_png_stream_begin(37, 23, 1, &ps, &err) == 0, "stream begin: %s", err.msg);
        TU_CHECK(cvr_png_stream_rows(ps, im.rgba8, 5, 10) == -1, "rows 5..9 before 0..4");
        TU_CHECK(cvr_png_stream_rows(ps, im.rgba8, 0, 23) == -1, "a failed stream takes no rows");
        TU_CHECK(cvr_png_stream_end(ps, &im, &sp, &err) == CVR_EINTERNAL && !sp.data, "out of order");
        cvr_png_stream_abort(NULL);
    }
    cvr_image_t bad;
    TU_CHECK(tu_png_decode("not a png", 9, &bad, &err) == CVR_EFORMAT, "decode garbage");
    cvr_image_free(&im);
}

int main(void)
{
    test_table();
    test_grid_source();
    test_confine();
    test_resolve();
    test_png();
    return tu_summary("test_request");
}
