/* jsonval.c - the typed jansson accessors of jsonval.h, and the two
 * encodings of a float32 array: JSON numbers, and base64 of little-endian
 * float32 (decoded here by hand: jansson has no binary type).
 */
#include "jsonval.h"

#include <float.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "likely.h"

#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__
#error "base64 float arrays are little-endian float32; a big-endian host needs byte swapping here"
#endif

/* ===================================================================== */
/* Typed accessors                                                       */
/* ===================================================================== */

static const char *jtype_name(const json_t *v)
{
    switch (json_typeof(v)) {
    case JSON_OBJECT: return "an object";
    case JSON_ARRAY: return "an array";
    case JSON_STRING: return "a string";
    case JSON_INTEGER: return "an integer";
    case JSON_REAL: return "a number";
    case JSON_TRUE:
    case JSON_FALSE: return "a boolean";
    case JSON_NULL: return "null";
    }
    return "?";
}

int cvr_json_wrong_type(const char *field, const json_t *v, const char *want, cvr_err_t *err)
{
    return cvr_err_set(err, CVR_ETYPE, field, "%s must be %s, not %s", field, want, jtype_name(v));
}

/* An unknown member: list what is allowed so a typo is obvious. */
int cvr_json_check_keys(const json_t *obj, const char *const *allowed, const char *prefix,
                      cvr_err_t *err)
{
    const char *key;
    json_t *val;
    json_object_foreach((json_t *)obj, key, val) {
        int ok = 0;
        for (const char *const *a = allowed; *a; a++)
            if (!strcmp(key, *a)) ok = 1;
        if (ok) continue;
        char list[256] = "", field[160];
        for (const char *const *a = allowed; *a; a++) {
            size_t l = strlen(list);
            snprintf(list + l, sizeof list - l, "%s%s", l ? ", " : "", *a);
        }
        snprintf(field, sizeof field, "%s%s%.100s", prefix, *prefix ? "." : "", key);
        return cvr_err_set(err, CVR_EUNKNOWN, field, "unknown key '%.100s'%s%s (allowed: %s)", key,
                           *prefix ? " in " : "", prefix, list);
    }
    return 0;
}

int cvr_json_number(const json_t *v, const char *field, double *out, cvr_err_t *err)
{
    if (!json_is_number(v)) return cvr_json_wrong_type(field, v, "a number", err);
    double d = json_number_value(v);
    if (!isfinite(d)) return cvr_err_set(err, CVR_ENONFINITE, field, "%s is not finite", field);
    *out = d;
    return 0;
}

int cvr_json_int(const json_t *v, const char *field, long long lo, long long hi, long long *out,
                   cvr_err_t *err)
{
    if (!json_is_integer(v)) return cvr_json_wrong_type(field, v, "an integer", err);
    long long x = json_integer_value(v);
    if (x < lo || x > hi)
        return cvr_err_set(err, CVR_EINVAL, field, "%s = %lld is outside [%lld, %lld]", field, x, lo,
                           hi);
    *out = x;
    return 0;
}

int cvr_json_string(const json_t *v, const char *field, size_t maxlen, char *out, size_t outsz,
                      cvr_err_t *err)
{
    if (!json_is_string(v)) return cvr_json_wrong_type(field, v, "a string", err);
    size_t n = json_string_length(v);
    const char *s = json_string_value(v);
    if (n == 0) return cvr_err_set(err, CVR_EINVAL, field, "%s must not be empty", field);
    if (n > maxlen || n >= outsz)
        return cvr_err_set(err, CVR_EINVAL, field, "%s is longer than %zu characters", field, maxlen);
    if (strlen(s) != n) return cvr_err_set(err, CVR_EINVAL, field, "%s contains a NUL character", field);
    memcpy(out, s, n + 1);
    return 0;
}

/* A fixed-length array of finite numbers. */
int cvr_json_vec(const json_t *v, const char *field, size_t n, double *out, cvr_err_t *err)
{
    char f[200];
    if (!json_is_array(v)) return cvr_json_wrong_type(field, v, "an array of numbers", err);
    if (json_array_size(v) != n)
        return cvr_err_set(err, CVR_EINVAL, field, "%s must have %zu numbers, not %zu", field, n,
                           json_array_size(v));
    for (size_t i = 0; i < n; i++) {
        snprintf(f, sizeof f, "%s[%zu]", field, i);
        int rc = cvr_json_number(json_array_get(v, i), f, &out[i], err);
        if (rc) return rc;
    }
    return 0;
}

int cvr_json_bool(const json_t *v, const char *field, int *out, cvr_err_t *err)
{
    if (!json_is_boolean(v)) return cvr_json_wrong_type(field, v, "a boolean", err);
    *out = json_is_true(v);
    return 0;
}

/* Parse JSON text; a syntax error names line and column. */
int cvr_json_load(const char *text, size_t len, json_t **out, cvr_err_t *err)
{
    json_error_t je;
    json_t *root = json_loadb(text, len, JSON_REJECT_DUPLICATES, &je);
    if (!root)
        return cvr_err_set(err, CVR_EJSON, "", "malformed JSON at line %d column %d: %s", je.line,
                           je.column, je.text);
    if (!json_is_object(root)) {
        int rc = cvr_json_wrong_type("request body", root, "a JSON object", err);
        err->field[0] = '\0';
        json_decref(root);
        return rc;
    }
    *out = root;
    return 0;
}

/* ===================================================================== */
/* Float32 arrays                                                        */
/* ===================================================================== */

/* The value of each base64 digit (RFC 4648 standard alphabet: A-Z a-z 0-9
 * + /), -1 for every other byte; 16 bytes a row. */
static const signed char B64_DIGIT[256] = {
    -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1,
    -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1,
    -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, 62, -1, -1, -1, 63,
    52, 53, 54, 55, 56, 57, 58, 59, 60, 61, -1, -1, -1, -1, -1, -1,
    -1,  0,  1,  2,  3,  4,  5,  6,  7,  8,  9, 10, 11, 12, 13, 14,
    15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, -1, -1, -1, -1, -1,
    -1, 26, 27, 28, 29, 30, 31, 32, 33, 34, 35, 36, 37, 38, 39, 40,
    41, 42, 43, 44, 45, 46, 47, 48, 49, 50, 51, -1, -1, -1, -1, -1,
    -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1,
    -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1,
    -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1,
    -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1,
    -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1,
    -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1,
    -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1,
    -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1, -1,
};

/* Base64 (RFC 4648, standard alphabet, '=' padding optional) of
 * little-endian float32, the compact form of a float array: a 40k-vertex
 * frame is 655 KB of base64 instead of 1.2 MB of decimal numbers, and it
 * decodes in about a millisecond where jansson needs 20-40 ms to build
 * 123k number nodes (measured; see proto/API.md).  Returns 0 and *out.
 * The digit table is constant data: the first requests, however many run
 * at once, need no initialisation. */
static int decode_base64_floats(const char *s, size_t len, const char *field, float **out,
                                int64_t *count, cvr_err_t *err)
{
    while (len > 0 && s[len - 1] == '=') len--;
    if (len % 4 == 1)
        return cvr_err_set(err, CVR_EINVAL, field, "%s is not valid base64 (length)", field);
    size_t nbytes = len / 4 * 3 + (len % 4 ? len % 4 - 1 : 0);
    uint8_t *b = malloc(nbytes ? nbytes : 1);
    if (!b) return cvr_err_set(err, CVR_ENOMEM, field, "out of memory");
    size_t o = 0;
    uint32_t acc = 0;
    int bits = 0;
    for (size_t i = 0; i < len; i++) {
        int d = B64_DIGIT[(unsigned char)s[i]];
        if (CVR_UNLIKELY(d < 0)) {
            free(b);
            return cvr_err_set(err, CVR_EINVAL, field, "%s is not valid base64 (character %zu)", field, i);
        }
        acc = acc << 6 | (uint32_t)d;
        bits += 6;
        if (bits >= 8) {
            bits -= 8;
            b[o++] = (uint8_t)(acc >> bits);
        }
    }
    if (nbytes % 4) {
        free(b);
        return cvr_err_set(err, CVR_ESIZE, field, "%s: %zu bytes is not a whole number of float32",
                           field, nbytes);
    }
    float *a = (float *)(void *)b;   /* malloc'ed: aligned; the host is little-endian (above) */
    int64_t n = (int64_t)(nbytes / 4);
    for (int64_t i = 0; i < n; i++)
        if (CVR_UNLIKELY(!isfinite(a[i]))) {
            char f[80];
            snprintf(f, sizeof f, "%s[%lld]", field, (long long)i);
            free(b);
            return cvr_err_set(err, CVR_ENONFINITE, f, "%s is not finite (NaN or Inf)", f);
        }
    *out = a;
    *count = n;
    return 0;
}

/* A JSON array of finite numbers as float32 (malloc'ed into *out), or a
 * base64 string of float32 (above).  A value that is finite as a double
 * but overflows float32 is non-finite. */
int cvr_json_floats(const json_t *v, const char *field, float **out, int64_t *count,
                             cvr_err_t *err)
{
    if (json_is_string(v))
        return decode_base64_floats(json_string_value(v), json_string_length(v), field, out, count, err);
    if (!json_is_array(v)) return cvr_json_wrong_type(field, v, "an array of numbers (or a base64 string of float32)", err);
    size_t n = json_array_size(v);
    float *a = malloc((n ? n : 1) * sizeof *a);
    if (!a) return cvr_err_set(err, CVR_ENOMEM, field, "cannot allocate %zu numbers", n);
    for (size_t i = 0; i < n; i++) {
        const json_t *e = json_array_get(v, i);
        double d;
        if (CVR_LIKELY(json_is_real(e))) d = json_real_value(e);
        else if (json_is_integer(e)) d = (double)json_integer_value(e);
        else {
            char f[80];
            snprintf(f, sizeof f, "%s[%zu]", field, i);
            free(a);
            return cvr_json_wrong_type(f, e, "a number", err);
        }
        if (CVR_UNLIKELY(!(fabs(d) <= FLT_MAX))) {
            char f[80];
            snprintf(f, sizeof f, "%s[%zu]", field, i);
            free(a);
            return cvr_err_set(err, CVR_ENONFINITE, f, "%s = %g is not a finite float32", f, d);
        }
        a[i] = (float)d;
    }
    *out = a;
    *count = (int64_t)n;
    return 0;
}
