/* lf_shared.c - libFuzzer harness: the shared-cells message of a multi-block
 * render (cvr_shared_unpack), which an MPI rank reads from another.
 *
 * Input: byte 0 gives the block count n (1..4), the next 3 n bytes each
 * block's vertex counts (1..32 along i, j, k), the rest is the message.  A
 * message the reader accepts must be one cvr_shared_pack writes: packing
 * what was read gives the message back byte for byte, at
 * cvr_shared_packed_size and within cvr_shared_packed_max; and every part
 * and rest bit it names is inside its face (ASan fails the run on a read
 * outside the message).  A refused message leaves the output untouched.
 * Run: tests/fuzz/run.sh shared SECONDS (corpus: tests/fuzz/corpus/shared).
 */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "blocks.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

static volatile unsigned g_sink;

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (size < 1) return 0;
    const int n = 1 + data[0] % 4;
    if (size < 1 + 3 * (size_t)n) return 0;
    int32_t dims[4][3];
    for (int b = 0; b < n; b++)
        for (int a = 0; a < 3; a++) dims[b][a] = 1 + data[1 + 3 * b + a] % 32;
    const size_t at = 1 + 3 * (size_t)n, len = size - at;
    uint8_t *msg = malloc(len ? len : 1);   /* its own buffer: ASan sees a read past its end */
    if (!msg) return 0;
    memcpy(msg, data + at, len);
    cvr_shared_t out[4], before[4];
    memset(out, 0xa5, sizeof out);
    memcpy(before, out, sizeof out);
    if (cvr_shared_unpack(msg, len, n, (const int32_t(*)[3])dims, out) != 0) {
        if (memcmp(out, before, sizeof out)) abort();   /* refused: nothing written */
        free(msg);
        return 0;
    }
    unsigned acc = 0;
    for (int b = 0; b < n; b++)
        for (int f = 0; f < 6; f++) {
            const int a = f >> 1, u = a == 0 ? 1 : 0, v = a == 2 ? 1 : 2;
            const int nu = dims[b][u] > 1 ? dims[b][u] - 1 : 0, nv = dims[b][v] > 1 ? dims[b][v] - 1 : 0;
            const cvr_shared_t *s = &out[b];
            if (s->nparts[f] > CVR_FACE_PARTS || ((s->whole >> f & 1) && s->nparts[f])) abort();
            for (int p = 0; p < s->nparts[f]; p++) {
                const cvr_face_part_t *q = &s->part[f][p];
                if (q->lo[0] < 0 || q->lo[1] < 0 || q->hi[0] >= nu || q->hi[1] >= nv || q->lo[0] > q->hi[0] ||
                    q->lo[1] > q->hi[1])
                    abort();
            }
            if (s->rest[f]) {
                if (s->rest_nu[f] != nu) abort();
                for (int c = 0; c < nu * nv; c++) acc += s->rest[f][c >> 3] >> (c & 7) & 1;
            }
        }
    const size_t z = cvr_shared_packed_size(out, n, (const int32_t(*)[3])dims);
    if (z != len || z > cvr_shared_packed_max(n, (const int32_t(*)[3])dims)) abort();
    uint8_t *again = malloc(z ? z : 1);
    if (!again) abort();
    cvr_shared_pack(out, n, (const int32_t(*)[3])dims, again);
    if (memcmp(again, msg, z)) abort();   /* read back as written */
    free(again);
    free(msg);
    g_sink = acc;
    return 0;
}
