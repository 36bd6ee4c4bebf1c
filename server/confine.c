/* confine.c - cvr_confine_path (confine.h).
 *
 * The decision is made on realpath() of the joined path, so symlinks are
 * followed before the prefix test; "inside" means equal to the base or
 * below it at a '/' boundary ("/data2" is not inside "/data").  A path that
 * does not resolve is normalised lexically only to choose between 403 and
 * 404.  The file could change between this check and its open (the daemon
 * trusts whoever may write its data directory, not its requests).
 */
#include "confine.h"

#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

/* Lexically normalise an absolute path ("." and ".." segments, repeated
 * slashes) into out; used only to decide 403 vs 404 for a path that does
 * not exist, so an outside path never reveals whether it exists. */
static void lexical_normalize(const char *in, char *out, size_t outsz)
{
    char tmp[PATH_MAX * 2];
    size_t o = 0;
    snprintf(tmp, sizeof tmp, "%s", in);
    out[0] = '\0';
    for (char *save = NULL, *seg = strtok_r(tmp, "/", &save); seg; seg = strtok_r(NULL, "/", &save)) {
        if (!strcmp(seg, ".")) continue;
        if (!strcmp(seg, "..")) {
            while (o > 0 && out[o - 1] != '/') o--;
            if (o > 0) o--;
            out[o] = '\0';
            continue;
        }
        int n = snprintf(out + o, outsz - o, "/%s", seg);
        if (n < 0 || (size_t)n >= outsz - o) break;
        o += (size_t)n;
    }
    if (o == 0) snprintf(out, outsz, "/");
}

static int inside(const char *path, const char *base)
{
    size_t n = strlen(base);
    if (n == 1 && base[0] == '/') return 1;
    return !strncmp(path, base, n) && (path[n] == '\0' || path[n] == '/');
}

int cvr_confine_path(const char *base_dir, const char *rel, int confine, const char *field,
                     char out[PATH_MAX], cvr_err_t *err)
{
    char base[PATH_MAX], joined[PATH_MAX * 2];
    if (!realpath(base_dir ? base_dir : ".", base))
        return cvr_err_set(err, CVR_EIO, field, "data directory '%s' is not accessible: %s",
                           base_dir ? base_dir : ".", strerror(errno));
    if (rel[0] == '/') snprintf(joined, sizeof joined, "%s", rel);
    else snprintf(joined, sizeof joined, "%s/%s", base, rel);
    if (!realpath(joined, out)) {
        int e = errno;
        char norm[PATH_MAX * 2];
        lexical_normalize(joined, norm, sizeof norm);
        if (confine && !inside(norm, base))
            return cvr_err_set(err, CVR_EFORBIDDEN, field, "%s '%s' is outside the data directory",
                               field, rel);
        if (e == ENOENT || e == ENOTDIR)
            return cvr_err_set(err, CVR_ENOTFOUND, field, "%s '%s' does not exist", field, rel);
        return cvr_err_set(err, CVR_EIO, field, "%s '%s': %s", field, rel, strerror(e));
    }
    if (confine && !inside(out, base))
        return cvr_err_set(err, CVR_EFORBIDDEN, field,
                           "%s '%s' resolves outside the data directory", field, rel);
    struct stat st;
    if (stat(out, &st) != 0 || !S_ISREG(st.st_mode))
        return cvr_err_set(err, CVR_EINVAL, field, "%s '%s' is not a regular file", field, rel);
    return 0;
}
