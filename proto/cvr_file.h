/* cvr_file.h - reading a whole file into memory, bounded: the PLOT3D
 * reader, `cvrd render` (request files) and the `cvr` command (request and
 * transfer-function files) all load their inputs through it.  The size is
 * checked with fstat before anything is allocated, so a huge or growing
 * file never drives a huge allocation.  Any part of cvr may call it.
 */
#ifndef CVR_FILE_H
#define CVR_FILE_H

#include <stddef.h>
#include <stdint.h>

#include "cvr_error.h"

/* Read the regular file `path` of at most `cap` bytes.  Returns 0, *buf
 * (malloc'ed, caller frees; one NUL byte follows the data, so text can be
 * parsed in place) and *len; or CVR_EIO (cannot open, not a regular file,
 * read error), CVR_ELIMIT (larger than cap) or CVR_ENOMEM, with err naming
 * path.  *buf and *len are untouched on failure. */
int cvr_file_read(const char *path, int64_t cap, char **buf, size_t *len, cvr_err_t *err);

#endif
