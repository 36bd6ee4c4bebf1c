/* cmd_render.c - `cvrd render REQUEST.json -o OUT.png`: one render request
 * (PROTOCOL §5, grid given inline: plot3d paths relative to the current
 * directory, a generator, or a list of blocks), rendered on a private pool
 * and written as a PNG.  --stats prints one JSON line of per-phase times and counters;
 * --trace X,Y prints the traversal of one pixel to stderr.
 */
#include <errno.h>
#include <getopt.h>
#include <jansson.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "commands.h"
#include "cvr_file.h"
#include "opt.h"
#include "png.h"
#include "render.h"
#include "request.h"

static void usage(FILE *f)
{
    fprintf(f,
            "usage: cvrd render REQUEST.json -o OUT.png [--threads N] [--tile N] [--stats]\n"
            "                   [--trace X,Y]\n"
            "\n"
            "Render one render request (proto/API.md section 3) on this machine and write\n"
            "the PNG.  The request's \"grid\" is an inline source: {\"plot3d\": {\"xyz\": PATH,\n"
            "\"q\": PATH}} (paths relative to the current directory; every block of a\n"
            "multi-block file, or \"block\": K), {\"generator\": {\"name\": NAME, \"dims\":\n"
            "[ni, nj, nk]}} (\"blocks\": [bi, bj, bk] splits it into blocks), or {\"blocks\":\n"
            "[SOURCE, ...]} (the blocks of several sources, with the same fields, as one\n"
            "grid of at most %d blocks).  Inline \"vertices\" replace the grid's positions\n"
            "(every block's, in block order) before the render.  The file may be at most\n"
            "%lld MiB.\n"
            "\n"
            "Options:\n"
            "  -o, --output FILE   the PNG to write (required)\n"
            "  --threads N         worker threads, 1..%d (default: one per core)\n"
            "  --tile N            tile size in pixels, %d..%d (default: the request's\n"
            "                      tile_size, else %d); the image is the same for any\n"
            "  --stats             print one JSON line: entry_ms traversal_ms composite_ms\n"
            "                      total_ms encode_ms rays rays_hit cells_visited\n"
            "                      triangle_tests lost_rays reentries bucket_entries\n"
            "                      exterior_triangles threads bytes blocks (lost_pixel if\n"
            "                      any)\n"
            "  --trace X,Y         print the traversal of pixel (X, Y) to stderr (0-based,\n"
            "                      row 0 at the top; default: no trace)\n"
            "  -h, --help          this text\n"
            "\n"
            "Exit status:\n"
            "  0  the PNG was written\n"
            "  1  the request, the grid, the render or the output failed (one line)\n"
            "  2  bad command line\n"
            "\n"
            "Example:\n"
            "  echo '{\"grid\": {\"generator\": {\"name\": \"blunt_fin\"}}, \"width\": 300,\n"
            "        \"height\": 300, \"camera\": {\"azimuth\": 30}}' >fin.json\n"
            "  cvrd render fin.json -o fin.png --stats --trace 150,150\n",
            CVR_MAX_BLOCKS, CVR_REQUEST_FILE_MAX >> 20, CVR_MAX_THREADS, CVR_TILE_SIZE_MIN, CVR_TILE_SIZE_MAX,
            CVR_TILE_SIZE_DEFAULT);
}

static int fail(const char *what, const cvr_err_t *e)
{
    if (e->field[0] && !strstr(e->msg, e->field))
        fprintf(stderr, "cvrd render: %s: %s (%s)\n", what, e->msg, e->field);
    else fprintf(stderr, "cvrd render: %s: %s\n", what, e->msg);
    return 1;
}

int cvrd_cmd_render(int argc, char **argv)
{
    static const struct option longopts[] = {
        { "output", required_argument, NULL, 'o' }, { "threads", required_argument, NULL, 't' },
        { "tile", required_argument, NULL, 'T' },   { "stats", no_argument, NULL, 's' },
        { "trace", required_argument, NULL, 'x' },  { "help", no_argument, NULL, 'h' },
        { NULL, 0, NULL, 0 },
    };
    const char *out = NULL;
    int threads = 0, tile = 0, stats = 0, tx = -1, ty = -1, c;
    optind = 1;
    while ((c = getopt_long(argc, argv, "o:h", longopts, NULL)) != -1) {
        switch (c) {
        case 'o': out = optarg; break;
        case 't':
            if (cvrd_opt_int("render", "--threads", optarg, 1, CVR_MAX_THREADS, &threads)) return 2;
            break;
        case 'T':
            if (cvrd_opt_int("render", "--tile", optarg, CVR_TILE_SIZE_MIN, CVR_TILE_SIZE_MAX, &tile)) return 2;
            break;
        case 's': stats = 1; break;
        case 'x':
            if (cvrd_opt_xy("render", "--trace", optarg, 0, CVR_MAX_IMAGE_SIDE - 1, &tx, &ty)) return 2;
            break;
        case 'h': usage(stdout); return 0;
        default: usage(stderr); return 2;
        }
    }
    if (optind != argc - 1 || !out) {
        fprintf(stderr, "cvrd render: %s (try 'cvrd render --help')\n",
                !out ? "missing -o OUT.png" : "expected exactly one REQUEST.json");
        return 2;
    }
    const char *req_path = argv[optind];
    cvr_err_t err = { 0 };
    int status = 1;
    cvr_render_request_t req;
    cvr_blocks_t g;
    cvr_blocks_init(&g);
    cvr_pool_t *pool = NULL;
    cvr_image_t im = { 0 };
    cvr_png_t png = { 0 };
    size_t len = 0;
    char *json = NULL;
    if (cvr_file_read(req_path, CVR_REQUEST_FILE_MAX, &json, &len, &err)) return fail("request", &err);
    int rc = cvr_request_parse(json, len, CVR_REQ_INLINE, &req, &err);
    free(json);
    if (rc) return fail(req_path, &err);
    if (cvr_grid_source_load(&req.grid, NULL, 0, CVR_DEFAULT_MAX_VERTICES, &g, &err)) {
        fail("grid", &err);
        goto done;
    }
    cvr_render_opts_t opts;
    if (cvr_request_resolve(&req, &g, &opts, &err)) {   /* with the vertices applied */
        fail(req_path, &err);
        goto done;
    }
    if (req.vertices) { /* deformation: new positions for every vertex, block after block (count checked) */
        const float *v = req.vertices;
        for (int b = 0; b < g.n; v += 3 * g.b[b]->n_vertices, b++) {
            memcpy(g.b[b]->xyz, v, sizeof(float) * 3 * (size_t)g.b[b]->n_vertices);
            cvr_grid_update_bounds(g.b[b]);
        }
        cvr_blocks_update(&g);
    }
    if (tile) opts.tile_size = tile;
    opts.trace_x = tx, opts.trace_y = ty;
    if (cvr_pool_create(threads, &pool, &err)) {
        fail("threads", &err);
        goto done;
    }
    cvr_render_stats_t st;
    if (cvr_render_blocks(pool, &g, &opts, &im, &st, &err)) {
        fail("render", &err);
        goto done;
    }
    if (cvr_png_encode(&im, req.png_compression, &png, &err)) {
        fail("png", &err);
        goto done;
    }
    FILE *f = fopen(out, "wb");
    if (!f || fwrite(png.data, 1, png.len, f) != png.len || fclose(f) != 0) {
        fprintf(stderr, "cvrd render: cannot write %s: %s\n", out, strerror(errno));
        if (f) fclose(f);
        goto done;
    }
    if (stats) {
        json_t *o = json_pack("{s:f,s:f,s:f,s:f,s:f,s:I,s:I,s:I,s:I,s:I,s:I,s:I,s:I,s:i,s:I,s:i}",
                              "entry_ms", st.entry_ms, "traversal_ms", st.traversal_ms, "composite_ms",
                              st.composite_ms, "total_ms", st.total_ms, "encode_ms", png.encode_ms, "rays",
                              (json_int_t)st.rays, "rays_hit", (json_int_t)st.rays_hit, "cells_visited",
                              (json_int_t)st.cells_visited, "triangle_tests", (json_int_t)st.triangle_tests,
                              "lost_rays", (json_int_t)st.lost_rays, "reentries", (json_int_t)st.reentries,
                              "bucket_entries", (json_int_t)st.bucket_entries, "exterior_triangles",
                              (json_int_t)st.exterior_triangles, "threads", st.workers, "bytes",
                              (json_int_t)st.bytes, "blocks", g.n);
        if (o && st.lost_rays > 0) /* where to look: cvrd render ... --trace X,Y */
            json_object_set_new(o, "lost_pixel", json_pack("[i,i]", st.lost_x, st.lost_y));
        char *s = o ? json_dumps(o, JSON_COMPACT | JSON_REAL_PRECISION(6)) : NULL;
        if (s) puts(s);
        free(s);
        json_decref(o);
    }
    status = 0;
done:
    cvr_png_free(&png);
    cvr_image_free(&im);
    cvr_pool_destroy(pool);
    cvr_blocks_free(&g);
    cvr_request_free(&req);
    return status;
}
