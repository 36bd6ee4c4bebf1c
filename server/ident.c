/* ident.c - grid id and field name checks (ident.h). */
#include "ident.h"

#include <string.h>

/* 1..max characters of [A-Za-z0-9_.-]. */
static int check_name(const char *s, int max, const char *field, cvr_err_t *err)
{
    size_t n = strlen(s);
    if (n < 1 || n > (size_t)max)
        return cvr_err_set(err, CVR_EINVAL, field, "%s must be 1..%d characters of [A-Za-z0-9_.-]",
                           field, max);
    for (size_t i = 0; i < n; i++) {
        unsigned char c = (unsigned char)s[i];
        int ok = (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
                 c == '_' || c == '.' || c == '-';
        if (!ok)
            return cvr_err_set(err, CVR_EINVAL, field,
                               "%s '%.*s' has a character outside [A-Za-z0-9_.-]", field, max, s);
    }
    return 0;
}

int cvr_check_id(const char *id, const char *field, cvr_err_t *err)
{
    return check_name(id, CVR_ID_MAX, field, err);
}

int cvr_check_field_name(const char *name, const char *field, cvr_err_t *err)
{
    return check_name(name, CVR_FIELD_NAME_MAX - 1, field, err);
}
