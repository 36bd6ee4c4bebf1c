/* lf_shm.c - libFuzzer harness: the shared-memory segment validator.
 *
 * Input: the image of a segment's header (shorter inputs are zero-padded to
 * the 4096-byte header).  The image is laid at the start of a buffer of the
 * size its header claims (at most 1 MiB; else header size), the rest
 * zero, as if mapped from a file of that size, and validated.  A header the
 * validator accepts must be one every reader can use: each slot's
 * positions, fields and the blank mask are read in full, and ASan fails the
 * run on any byte outside the buffer (a hostile segment steering reads
 * elsewhere).  Run: tests/fuzz/run.sh shm SECONDS (corpus: tests/fuzz/corpus/shm).
 */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "cvr_shm.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

static volatile float g_sink;

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    cvr_shm_header_t h;
    memset(&h, 0, sizeof h);
    memcpy(&h, data, size < sizeof h ? size : sizeof h);
    uint64_t bytes = h.segment_bytes >= sizeof h && h.segment_bytes <= (1u << 20) ? h.segment_bytes : sizeof h;
    uint8_t *seg = calloc(1, bytes);
    if (!seg) return 0;
    memcpy(seg, &h, sizeof h);
    if (size > sizeof h) memcpy(seg + sizeof h, data + sizeof h, size - sizeof h < bytes - sizeof h ? size - sizeof h : bytes - sizeof h);
    char msg[CVR_SHM_MSG_MAX];
    const cvr_shm_header_t *hd = (const cvr_shm_header_t *)(void *)seg;
    if (cvr_shm_validate(hd, bytes, msg, sizeof msg) == 0) {
        const int64_t n = hd->n_vertices;
        float acc = 0;
        for (int s = 0; s < 2; s++) {
            const cvr_shm_slot_t *sl = &hd->slot[s];
            const float *xyz = (const float *)(const void *)(seg + sl->xyz_offset);
            for (int64_t i = 0; i < 3 * n; i++) acc += xyz[i];
            const uint32_t nf = sl->nfields < CVR_SHM_MAX_FIELDS ? sl->nfields : CVR_SHM_MAX_FIELDS;   /* as readers clamp */
            for (uint32_t f = 0; f < nf; f++) {
                const float *v = (const float *)(const void *)(seg + sl->field_offset[f]);
                for (int64_t i = 0; i < n; i++) acc += v[i];
            }
        }
        if (hd->blank_offset)
            for (int64_t i = 0; i < n; i++) acc += seg[hd->blank_offset + i];
        if (!memchr(hd->id, 0, sizeof hd->id)) abort();
        g_sink = acc;
    }
    free(seg);
    return 0;
}
