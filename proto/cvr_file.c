/* cvr_file.c - cvr_file_read: open, fstat (regular file, size <= cap),
 * one allocation of size + 1, read until done (EINTR retried; a file that
 * shrinks meanwhile is an error, one that grows is read to its old size). */
#include "cvr_file.h"

#include <errno.h>
#include <fcntl.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

int cvr_file_read(const char *path, int64_t cap, char **buf, size_t *len, cvr_err_t *err)
{
    int fd = open(path, O_RDONLY | O_CLOEXEC);
    if (fd < 0) return cvr_err_set(err, CVR_EIO, path, "%s: cannot open: %s", path, strerror(errno));
    struct stat st;
    char *p = NULL;
    int rc;
    if (fstat(fd, &st) != 0) {
        rc = cvr_err_set(err, CVR_EIO, path, "%s: cannot stat: %s", path, strerror(errno));
        goto fail;
    }
    if (!S_ISREG(st.st_mode)) {
        rc = cvr_err_set(err, CVR_EIO, path, "%s: not a regular file", path);
        goto fail;
    }
    if ((int64_t)st.st_size > cap) {
        rc = cvr_err_set(err, CVR_ELIMIT, path, "%s: %lld bytes exceeds the limit of %lld bytes", path,
                         (long long)st.st_size, (long long)cap);
        goto fail;
    }
    size_t n = (size_t)st.st_size, got = 0;
    p = malloc(n + 1);
    if (!p) {
        rc = cvr_err_set(err, CVR_ENOMEM, path, "%s: cannot allocate %zu bytes", path, n + 1);
        goto fail;
    }
    while (got < n) {
        ssize_t r = read(fd, p + got, n - got);
        if (r < 0 && errno == EINTR) continue;
        if (r < 0) {
            rc = cvr_err_set(err, CVR_EIO, path, "%s: read error: %s", path, strerror(errno));
            goto fail;
        }
        if (r == 0) {
            rc = cvr_err_set(err, CVR_EIO, path, "%s: file shrank while being read", path);
            goto fail;
        }
        got += (size_t)r;
    }
    close(fd);
    p[n] = '\0';
    *buf = p;
    *len = n;
    return 0;
fail:
    free(p);
    close(fd);
    return rc;
}
