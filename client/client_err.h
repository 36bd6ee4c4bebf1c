/* client_err.h - libcvrclient internal: filling a cvr_client_error_t.
 * Shared by client.c (HTTP) and shm.c (shared memory); not installed. */
#ifndef CVR_CLIENT_ERR_H
#define CVR_CLIENT_ERR_H
#include "cvr_client.h"

/* Set *e (if not NULL) to code, HTTP status (0: none) and a formatted
 * message; returns code. */
int cvrc_set_err(cvr_client_error_t *e, int code, int status, const char *fmt, ...)
    __attribute__((format(printf, 4, 5), visibility("hidden")));
#endif
