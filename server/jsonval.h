/* jsonval.h - typed reading of jansson values, for the request parsers
 * (request.c, gridsrc.c, form.c) and nobody else.
 *
 * Each accessor checks one member's JSON type, range and finiteness and, on
 * failure, fills err with a CVR_E* code and err->field = the member's path
 * as the caller names it ("camera.position[1]"), so every parser reports a
 * bad member the same way.  All return 0 or the negative code; outputs are
 * untouched on failure.  Numbers beyond double (1e400) and NaN literals are
 * already refused by jansson (CVR_EJSON).
 */
#ifndef CVR_JSONVAL_H
#define CVR_JSONVAL_H

#include <jansson.h>
#include <stddef.h>
#include <stdint.h>

#include "cvr_error.h"

/* Parse JSON text that must be an object; duplicate keys are refused.  A
 * syntax error (CVR_EJSON) names line and column.  *out: caller decrefs. */
int cvr_json_load(const char *text, size_t len, json_t **out, cvr_err_t *err);

/* CVR_ETYPE: "FIELD must be WANT, not an array". */
int cvr_json_wrong_type(const char *field, const json_t *v, const char *want, cvr_err_t *err);
/* CVR_EUNKNOWN for the first key of obj not in the NULL-terminated
 * `allowed`, naming "PREFIX.KEY" and listing what is allowed. */
int cvr_json_check_keys(const json_t *obj, const char *const *allowed, const char *prefix,
                        cvr_err_t *err);

int cvr_json_number(const json_t *v, const char *field, double *out, cvr_err_t *err);
/* An integer in [lo, hi] (CVR_EINVAL outside). */
int cvr_json_int(const json_t *v, const char *field, long long lo, long long hi, long long *out,
                 cvr_err_t *err);
/* A non-empty string of at most maxlen bytes without NUL, copied into out. */
int cvr_json_string(const json_t *v, const char *field, size_t maxlen, char *out, size_t outsz,
                    cvr_err_t *err);
/* An array of exactly n finite numbers. */
int cvr_json_vec(const json_t *v, const char *field, size_t n, double *out, cvr_err_t *err);
int cvr_json_bool(const json_t *v, const char *field, int *out, cvr_err_t *err);

/* A float32 array: a JSON array of numbers within float32 (1e39 is
 * CVR_ENONFINITE), or a base64 string of little-endian float32 (every
 * value finite).  *out is malloc'ed (caller frees) with *count floats. */
int cvr_json_floats(const json_t *v, const char *field, float **out, int64_t *count,
                    cvr_err_t *err);

#endif
