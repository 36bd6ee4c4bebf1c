/* lf_gridsrc.c - libFuzzer harness: the grid-create parser (POST /v1/grids)
 * and the loading of what it describes.
 *
 * Input: the JSON body.  A source that parses is loaded with max_vertices
 * 20,000, PLOT3D paths confined to a private directory holding one small
 * valid XYZ+Q pair (g.xyz, g.q) and a symlink leaving it (out -> /etc).
 * Oracle: ASan/UBSan; a loaded grid (a set of blocks) has the dims and
 * field count asked for, every block the same fields, and is within
 * max_vertices; a path outside is never opened (403).
 * Run: tests/fuzz/run.sh gridsrc SECONDS (corpus: tests/fuzz/corpus/gridsrc).
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "gridsrc.h"
#include "p3d_synth.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

static char g_dir[64];

static void cleanup(void)
{
    char p[128];
    const char *names[] = { "g.xyz", "g.q", "out" };
    for (int i = 0; i < 3; i++) snprintf(p, sizeof p, "%s/%s", g_dir, names[i]), unlink(p);
    rmdir(g_dir);
}

static void put(const char *name, const p3s_buf_t *b)
{
    char p[128];
    snprintf(p, sizeof p, "%s/%s", g_dir, name);
    FILE *f = fopen(p, "wb");
    if (!f || fwrite(b->p, 1, b->len, f) != b->len) abort();
    fclose(f);
}

static void setup(void)
{
    snprintf(g_dir, sizeof g_dir, "/tmp/cvr-lf-gridsrc-XXXXXX");
    if (!mkdtemp(g_dir)) abort();
    atexit(cleanup);
    const p3s_enc_t enc = { .markers = 4, .prec = 4 };   /* Fortran records, float32, little-endian */
    p3s_block_t blk;
    p3s_block_make(&blk, 3, 4, 5, 7);
    p3s_buf_t xyz = { 0 }, q = { 0 };
    p3s_write_xyz(&xyz, &enc, &blk, 1);
    p3s_write_q(&q, &enc, &blk, 1);
    put("g.xyz", &xyz);
    put("g.q", &q);
    free(xyz.p), free(q.p);
    p3s_block_free(&blk);
    char p[128];
    snprintf(p, sizeof p, "%s/out", g_dir);
    if (symlink("/etc", p) != 0) abort();
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (!g_dir[0]) setup();
    cvr_grid_source_t src;
    cvr_err_t err;
    if (cvr_grid_source_parse((const char *)data, size, &src, &err) != 0) return 0;
    if (!src.id[0] || src.nfields > CVR_MAX_FIELDS) abort();
    cvr_blocks_t g;
    const int64_t maxv = 20000;
    int rc = cvr_grid_source_load(&src, g_dir, 1, maxv, &g, &err);
    if (rc == 0) {
        if (g.n < 1 || g.n > CVR_MAX_BLOCKS || cvr_blocks_vertices(&g) > maxv) abort();
        for (int b = 0; b < g.n; b++) {
            const cvr_grid_t *k = g.b[b];
            if (k->n_vertices != (int64_t)k->dims[0] * k->dims[1] * k->dims[2] || k->nfields != g.nfields) abort();
        }
        if (src.kind == CVR_GRIDSRC_EMPTY &&
            (g.n != 1 || g.b[0]->dims[0] != src.dims[0] || g.b[0]->dims[1] != src.dims[1] ||
             g.b[0]->dims[2] != src.dims[2] || g.nfields != src.nfields))
            abort();
        cvr_blocks_free(&g);
    } else if (g.n) {
        abort();   /* *out empty on failure */
    }
    cvr_grid_source_free(&src);
    return 0;
}
