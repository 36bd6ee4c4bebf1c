/* cvr_error.h - the error table of the protocol: one X-macro row per code
 * gives the enum, the snake_case "code" of JSON error bodies, the default
 * text (cvr_strerror) and the HTTP status.  The daemon (server/api.c) sends
 * the status of a code's row; libcvrclient maps a status back to a code
 * with the same table, so the two cannot drift.  Every fallible function in
 * cvr returns 0 (CVR_OK) or a negative CVR_E* code; the detailed message
 * travels in a cvr_err_t the caller owns, filled only on failure.
 * Included by the renderer, the daemon, libcvrclient and its users.
 */
#ifndef CVR_ERROR_H
#define CVR_ERROR_H

#include <stddef.h>

/* 499 is nginx's "client closed request": logged for a cancelled render,
 * never sent (the client is gone).  507: RAM or shared memory exhausted.
 *
 *   X(enum,        value, JSON code,               default text,               HTTP) */
#define CVR_ERRORS(X)                                                                   \
    X(OK,              0,  "ok",                     "success",                   200)  \
    X(EINVAL,         -1,  "invalid_argument",       "invalid argument",          400)  \
    X(ENOMEM,         -2,  "out_of_memory",          "out of memory",             507)  \
    X(EIO,            -3,  "io_error",               "input/output error",        500)  \
    X(EFORMAT,        -4,  "bad_format",             "malformed input file",      422)  \
    X(ELIMIT,         -5,  "limit_exceeded",         "a limit was exceeded",      400)  \
    X(ENOTFOUND,      -6,  "not_found",              "not found",                 404)  \
    X(EEXIST,         -7,  "already_exists",         "already exists",            409)  \
    X(EFORBIDDEN,     -8,  "forbidden",              "forbidden",                 403)  \
    X(ESIZE,          -9,  "size_mismatch",          "array length mismatch",     400)  \
    X(ENONFINITE,    -10,  "non_finite",             "non-finite number",         422)  \
    X(EBUSY,         -11,  "overloaded",             "render queue full",         503)  \
    X(ECANCELED,     -12,  "canceled",               "canceled",                  499)  \
    X(EAUTH,         -13,  "unauthorized",           "authorization required",    401)  \
    X(EJSON,         -14,  "bad_json",               "malformed JSON",            400)  \
    X(ETYPE,         -15,  "wrong_type",             "wrong JSON type",           400)  \
    X(EMISSING,      -16,  "missing_field",          "required field missing",    400)  \
    X(EUNKNOWN,      -17,  "unknown_key",            "unknown key",               400)  \
    X(ECAMERA,       -18,  "bad_camera",             "degenerate camera",         400)  \
    X(ETF,           -19,  "bad_transfer_function",  "invalid transfer function", 400)  \
    X(EVERSION,      -20,  "version_mismatch",       "incompatible version",      409)  \
    X(EMETHOD,       -21,  "method_not_allowed",     "method not allowed",        405)  \
    X(EMEDIA,        -22,  "unsupported_media_type", "unsupported media type",    415)  \
    X(ETOOLARGE,     -23,  "payload_too_large",      "request body too large",    413)  \
    X(EINTERNAL,     -24,  "internal_error",         "internal error",            500)

enum {
#define CVR_ERR_ENUM(name, value, code, text, status) CVR_##name = (value),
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
/* The HTTP status of a code (500 if not a code). */
int cvr_error_status(int code);
/* The code a client takes for an HTTP error response: the code named by
 * the body's JSON "code" when it is one of the table's, else the first row
 * with that status, else CVR_EINTERNAL (5xx) or CVR_EINVAL.  name may be NULL. */
int cvr_error_from_status(const char *name, int status);

#endif
