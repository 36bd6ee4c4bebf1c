/* lf_body.c - libFuzzer harness: float32 array bodies - base64 vertex
 * strings and JSON number arrays (PUT vertices / fields, inline vertices).
 *
 * Input: byte 0 picks the form: even = the rest is the base64 text of a
 * "vertices" string, odd = the rest is a JSON body {"values": [...]}.
 * Oracle: ASan/UBSan; every decoded value finite; a decoded base64 array
 * encoded again decodes to the same bits.
 * Run: tests/fuzz/run.sh body SECONDS (corpus: tests/fuzz/corpus/body).
 */
#include <jansson.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "jsonval.h"
#include "request.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

static char *encode(const uint8_t *b, size_t n)
{
    static const char A[] = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    char *out = malloc(4 * (n / 3 + 1) + 1);
    size_t o = 0;
    for (size_t i = 0; out && i < n; i += 3) {
        uint32_t v = (uint32_t)b[i] << 16 | (i + 1 < n ? (uint32_t)b[i + 1] << 8 : 0) | (i + 2 < n ? b[i + 2] : 0);
        out[o++] = A[v >> 18 & 63], out[o++] = A[v >> 12 & 63];
        out[o++] = i + 1 < n ? A[v >> 6 & 63] : '=';
        out[o++] = i + 2 < n ? A[v & 63] : '=';
    }
    if (out) out[o] = '\0';
    return out;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (size < 1) return 0;
    float *v = NULL;
    int64_t n = 0;
    cvr_err_t err;
    if (data[0] % 2 == 0) {
        json_t *s = json_stringn_nocheck((const char *)data + 1, size - 1);
        if (!s) return 0;
        if (cvr_json_floats(s, "vertices", &v, &n, &err) == 0) {
            for (int64_t i = 0; i < n; i++)
                if (!isfinite(v[i])) abort();
            char *again = encode((const uint8_t *)v, (size_t)n * 4);
            json_t *s2 = again ? json_string(again) : NULL;
            float *w = NULL;
            int64_t m = 0;
            if (s2 && (cvr_json_floats(s2, "vertices", &w, &m, &err) != 0 || m != n ||
                       (n && memcmp(v, w, (size_t)n * 4))))
                abort();
            free(w), free(again), json_decref(s2);
            free(v);
        }
        json_decref(s);
    } else if (cvr_parse_array_body((const char *)data + 1, size - 1, "values", &v, &n, &err) == 0) {
        for (int64_t i = 0; i < n; i++)
            if (!isfinite(v[i])) abort();
        free(v);
    }
    return 0;
}
