/* cvr_error.c - names, texts and HTTP statuses from the X-macro table of
 * cvr_error.h, and the cvr_err_t setter.  Compiled into the renderer's
 * library and into libcvrclient. */
#include "cvr_error.h"

#include <stdarg.h>
#include <stdio.h>
#include <string.h>

int cvr_err_set(cvr_err_t *e, int code, const char *field, const char *fmt, ...)
{
    if (e) {
        e->code = code;
        snprintf(e->field, sizeof e->field, "%s", field ? field : "");
        va_list ap;
        va_start(ap, fmt);
        vsnprintf(e->msg, sizeof e->msg, fmt, ap);
        va_end(ap);
    }
    return code;
}

void cvr_err_clear(cvr_err_t *e)
{
    if (e) {
        e->code = 0;
        e->field[0] = '\0';
        e->msg[0] = '\0';
    }
}

const char *cvr_strerror(int code)
{
    switch (code) {
#define CVR_ERR_TEXT(name, value, jcode, text, status) case (value): return text;
        CVR_ERRORS(CVR_ERR_TEXT)
#undef CVR_ERR_TEXT
    }
    return "unknown error";
}

const char *cvr_errname(int code)
{
    switch (code) {
#define CVR_ERR_NAME(name, value, jcode, text, status) case (value): return jcode;
        CVR_ERRORS(CVR_ERR_NAME)
#undef CVR_ERR_NAME
    }
    return "unknown_error";
}

int cvr_error_status(int code)
{
    switch (code) {
#define CVR_ERR_STATUS(name, value, jcode, text, status) case (value): return status;
        CVR_ERRORS(CVR_ERR_STATUS)
#undef CVR_ERR_STATUS
    }
    return 500;
}

int cvr_error_from_status(const char *name, int status)
{
    if (name) {
#define CVR_ERR_BY_NAME(n, value, jcode, text, st) if ((value) != 0 && !strcmp(name, jcode)) return (value);
        CVR_ERRORS(CVR_ERR_BY_NAME)
#undef CVR_ERR_BY_NAME
    }
    /* A code this table does not know (a newer daemon): the first row
     * with that status stands for it. */
#define CVR_ERR_BY_STATUS(n, value, jcode, text, st) if ((value) != 0 && (st) == status) return (value);
    CVR_ERRORS(CVR_ERR_BY_STATUS)
#undef CVR_ERR_BY_STATUS
    return status >= 500 ? CVR_EINTERNAL : CVR_EINVAL;
}
