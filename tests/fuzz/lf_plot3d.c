/* lf_plot3d.c - libFuzzer harness: the PLOT3D reader.
 *
 * Run: tests/fuzz/run.sh plot3d SECONDS (corpus: tests/fuzz/corpus/plot3d).
 * Input layout: byte 0 = options (bit 0: split into XYZ + Q at the offset
 * in bytes 1..2 scaled to the length; bit 1: iblank ignore; bits 2..3:
 * block; bit 4: load as a set of blocks, bit 5 with it: every block), the
 * rest is the file(s).  The seeds: synthetic encodings of
 * p3d_synth.h, each prefixed with three bytes of options.
 */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "plot3d.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (size < 3) return 0;
    const uint8_t flags = data[0];
    size_t split = ((size_t)data[1] << 8 | data[2]);
    data += 3;
    size -= 3;
    cvr_plot3d_opts_t o = { .block = (flags >> 2) & 3,
                            .iblank = (flags & 2) ? CVR_IBLANK_IGNORE : CVR_IBLANK_HONOR,
                            .max_vertices = 1 << 22 };
    const uint8_t *q = NULL;
    size_t xl = size, ql = 0;
    if (flags & 1) {
        xl = size * split / 65536;
        q = data + xl;
        ql = size - xl;
    }
    cvr_err_t err;
    if (flags & 16) {
        if (flags & 32) o.block = CVR_PLOT3D_ALL_BLOCKS;
        cvr_blocks_t s = { 0 };
        int rc = cvr_plot3d_load_blocks_mem(data, xl, "fuzz.xyz", q, ql, "fuzz.q", &o, &s, &err);
        if (rc == 0) {
            /* each block's positions come from the file; all alike in fields */
            if (s.n < 1 || s.n > CVR_MAX_BLOCKS || cvr_blocks_vertices(&s) * 12 > (int64_t)xl ||
                cvr_blocks_vertices(&s) > o.max_vertices || s.nfields != (q ? 7 : 0))
                abort();
            for (int b = 0; b < s.n; b++)
                if (!s.b[b] || s.b[b]->nfields != s.nfields) abort();
            cvr_blocks_free(&s);
        } else if (s.n || !err.msg[0] || err.code != rc) {
            abort();
        }
        return 0;
    }
    cvr_grid_t *g = NULL;
    int rc = cvr_plot3d_load_mem(data, xl, "fuzz.xyz", q, ql, "fuzz.q", &o, &g, &err);
    if (rc == 0) {
        if (!g || g->n_vertices * 12 > (int64_t)xl || g->nfields != (q ? 7 : 0)) abort();
        cvr_grid_destroy(g);
    } else if (g || !err.msg[0] || err.code != rc) {
        abort();
    }
    return 0;
}
