/* error.h - error codes as values, one X-macro table for code, name and text.
 *
 * Every fallible function in cvr returns 0 (CVR_OK) or a negative CVR_E* code.
 * The table below is the single source of truth: it yields the enum, the
 * snake_case name used in JSON error bodies ("code"), and cvr_strerror().
 * A detailed, human message travels in a cvr_err_t that the caller owns; the
 * callee fills it only on failure.  The HTTP layer maps codes to statuses in
 * one place (server/api.c), nowhere else.
 */
#ifndef CVR_ERROR_H
#define CVR_ERROR_H

#include <stddef.h>

/*        enum        value  json code               default text */
#define CVR_ERRORS(X)                                                              \
    X(OK,             0,   "ok",                     "success")                    \
    X(EINVAL,        -1,   "invalid_argument",       "invalid argument")           \
    X(ENOMEM,        -2,   "out_of_memory",          "out of memory")              \
    X(EIO,           -3,   "io_error",               "input/output error")         \
    X(EFORMAT,       -4,   "bad_format",             "malformed input file")       \
    X(ELIMIT,        -5,   "limit_exceeded",         "a limit was exceeded")       \
    X(ENOTFOUND,     -6,   "not_found",              "not found")                  \
    X(EEXIST,        -7,   "already_exists",         "already exists")             \
    X(EFORBIDDEN,    -8,   "forbidden",              "forbidden")                  \
    X(ESIZE,         -9,   "size_mismatch",          "array length mismatch")      \
    X(ENONFINITE,   -10,   "non_finite",             "non-finite number")          \
    X(EBUSY,        -11,   "overloaded",             "render queue full")          \
    X(ECANCELED,    -12,   "canceled",               "canceled")                   \
    X(EAUTH,        -13,   "unauthorized",           "authorization required")     \
    X(EJSON,        -14,   "bad_json",               "malformed JSON")             \
    X(ETYPE,        -15,   "wrong_type",             "wrong JSON type")            \
    X(EMISSING,     -16,   "missing_field",          "required field missing")     \
    X(EUNKNOWN,     -17,   "unknown_key",            "unknown key")                \
    X(ECAMERA,      -18,   "bad_camera",             "degenerate camera")          \
    X(ETF,          -19,   "bad_transfer_function",  "invalid transfer function")  \
    X(EVERSION,     -20,   "version_mismatch",       "incompatible version")       \
    X(EMETHOD,      -21,   "method_not_allowed",     "method not allowed")         \
    X(EMEDIA,       -22,   "unsupported_media_type", "unsupported media type")     \
    X(ETOOLARGE,    -23,   "payload_too_large",      "request body too large")     \
    X(EINTERNAL,    -24,   "internal_error",         "internal error")

enum {
#define CVR_ERR_ENUM(name, value, code, text) CVR_##name = (value),
    CVR_ERRORS(CVR_ERR_ENUM)
#undef CVR_ERR_ENUM
};

/* A detailed error, owned by the caller.  `field` names the one input at
 * fault ("camera.position", "bluntfinq.bin") or is empty. */
typedef struct cvr_err {
    int  code;
    char field[128];
    char msg[384];
} cvr_err_t;

/* Fill *e (which may be NULL) and return `code`, so callers can write
 * `return cvr_err_set(err, CVR_EINVAL, "width", "width %d out of range", w);` */
int cvr_err_set(cvr_err_t *e, int code, const char *field, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));
void cvr_err_clear(cvr_err_t *e);

const char *cvr_strerror(int code);  /* default text; "unknown error" if not a code */
const char *cvr_errname(int code);   /* snake_case JSON code */

#define CVR_LIKELY(x)   __builtin_expect(!!(x), 1)
#define CVR_UNLIKELY(x) __builtin_expect(!!(x), 0)

#endif
