/* ident.h - the names of the protocol (PROTOCOL §6): grid ids, 1..64
 * characters of [A-Za-z0-9_.-] (CVR_ID_MAX), and field names, 1..31 of the
 * same (CVR_FIELD_NAME_MAX).  A grid id becomes part of a shared-memory
 * object name, so the request parsers, the routes (api.c) and the store
 * (store.c) all check names here before using them.
 */
#ifndef CVR_IDENT_H
#define CVR_IDENT_H

#include "cvr_error.h"
#include "cvr_limits.h"

/* 0 if `id` is a valid grid id, else CVR_EINVAL naming `field`. */
int cvr_check_id(const char *id, const char *field, cvr_err_t *err);
/* 0 if `name` is a valid field name, else CVR_EINVAL naming `field`. */
int cvr_check_field_name(const char *name, const char *field, cvr_err_t *err);

#endif
