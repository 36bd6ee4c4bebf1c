/* error.c - cvr_strerror/cvr_errname from the X-macro table, and cvr_err_set. */
#include "error.h"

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
#define CVR_ERR_TEXT(name, value, jcode, text) case (value): return text;
        CVR_ERRORS(CVR_ERR_TEXT)
#undef CVR_ERR_TEXT
    }
    return "unknown error";
}

const char *cvr_errname(int code)
{
    switch (code) {
#define CVR_ERR_NAME(name, value, jcode, text) case (value): return jcode;
        CVR_ERRORS(CVR_ERR_NAME)
#undef CVR_ERR_NAME
    }
    return "unknown_error";
}
