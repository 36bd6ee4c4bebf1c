/* confine.h - path confinement, a security boundary: every file a request
 * names (the PLOT3D paths of POST /v1/grids) is resolved here, and with
 * confinement on, a path whose real form (after "..", repeated slashes and
 * every symlink) leaves the data directory is refused with 403 - whether
 * it exists or not, so an outside path never reveals its existence.  Only
 * regular files pass.  Called by gridsrc.c; the daemon confines to
 * --data-dir, `cvrd render` (the user's own files) does not confine.
 */
#ifndef CVR_CONFINE_H
#define CVR_CONFINE_H

#include <limits.h>

#include "cvr_error.h"

/* Resolve `rel` (relative to base_dir, NULL: the current directory; or
 * absolute) into out, a real path of PATH_MAX bytes.  Returns 0, or
 * CVR_EFORBIDDEN (outside base_dir, when `confine`), CVR_ENOTFOUND (no such
 * file), CVR_EINVAL (not a regular file) or CVR_EIO, naming `field`. */
int cvr_confine_path(const char *base_dir, const char *rel, int confine, const char *field,
                     char out[PATH_MAX], cvr_err_t *err);

#endif
