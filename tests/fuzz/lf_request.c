/* lf_request.c - libFuzzer harness: the render request parser and resolver.
 *
 * Input: byte 0 picks the mode (POST /v1/render, POST /v1/grids/{id}/render,
 * `cvrd render`'s inline grid), the rest is the JSON body.  A request that
 * parses is resolved against an 8x8x8 box; one that resolves to at most
 * 1024 pixels is rendered on a one-thread pool.  The same bytes also go
 * through the array-upload parser of PUT vertices.  Oracle: ASan/UBSan, and
 * a parsed request must hold only values in the documented ranges.
 * Run: tests/fuzz/run.sh request SECONDS (corpus: tests/fuzz/corpus/request).
 */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "blocks.h"
#include "request.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

static cvr_grid_t *g_box;
static cvr_blocks_t g_boxes;   /* g_box as the set of one block that resolve takes */
static cvr_pool_t *g_pool;

static void setup(void)
{
    cvr_gen_opts_t go;
    cvr_gen_opts_init(&go);
    go.dims[0] = go.dims[1] = go.dims[2] = 8;
    cvr_err_t err;
    if (cvr_generate("box", &go, &g_box, &err) || cvr_pool_create(1, &g_pool, &err)) abort();
    cvr_blocks_wrap(&g_boxes, g_box);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (!g_box) setup();
    if (size < 1) return 0;
    const cvr_req_mode_t mode = (cvr_req_mode_t)(data[0] % 3);
    const char *json = (const char *)data + 1;
    const size_t len = size - 1;
    cvr_render_request_t r;
    cvr_err_t err;
    if (cvr_request_parse(json, len, mode, &r, &err) == 0) {
        if (r.width < 1 || r.width > CVR_MAX_IMAGE_SIDE || r.height < 1 || r.height > CVR_MAX_IMAGE_SIDE ||
            (int64_t)r.width * r.height > CVR_MAX_IMAGE_PIXELS || r.tile_size < CVR_TILE_SIZE_MIN ||
            r.tile_size > CVR_TILE_SIZE_MAX || !(r.sample_distance >= 0) || !r.tf)
            abort();
        cvr_render_opts_t o;
        if (mode != CVR_REQ_INLINE && cvr_request_resolve(&r, &g_boxes, &o, &err) == 0 &&
            (int64_t)o.width * o.height <= 1024 && !r.vertices) {
            cvr_image_t im;
            if (cvr_render(g_pool, g_box, &o, &im, NULL, &err) == 0) cvr_image_free(&im);
        }
        cvr_request_free(&r);
    } else if (err.code >= 0) {
        abort();   /* a failure must carry its code */
    }
    float *v = NULL;
    int64_t n = 0;
    if (cvr_parse_array_body(json, len, "vertices", &v, &n, &err) == 0) {
        for (int64_t i = 0; i < n; i++)
            if (!(v[i] == v[i]) || v[i] - v[i] != 0) abort();   /* every value finite */
        free(v);
    }
    return 0;
}
