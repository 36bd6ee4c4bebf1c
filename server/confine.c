/* confine.c - cvr_confine_path (confine.h).
 *
 * The decision is made on realpath() of the joined path, so symlinks are
 * followed before the prefix test; "inside" means equal to the base or
 * below it at a '/' boundary ("/data2" is not inside "/data").  A path that
 * does not resolve is decided on its longest prefix that does (symlinks
 * followed, a dangling one too), the rest normalised lexically: so
 * "link-to-etc/nosuch" is as outside as "link-to-etc/passwd", and every
 * outside path gets the one 403 message, whether it exists or not.  The
 * file could change between this check and its open (the daemon trusts
 * whoever may write its data directory, not its requests).
 */
#include "confine.h"

#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

/* Lexically normalise an absolute path ("." and ".." segments, repeated
 * slashes) into out. */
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

/* Where the absolute path `in`, which does not resolve, would lead: the
 * real path of its longest existing prefix, then the rest lexically.  A
 * dangling symlink as the first missing component is followed (at most
 * `depth` times) as the kernel would once its target exists. */
static void resolve_missing(const char *in, char *out, size_t outsz, int depth)
{
    char pre[PATH_MAX * 2], real[PATH_MAX], next[PATH_MAX * 3];
    snprintf(pre, sizeof pre, "%s", in);
    for (char *cut = strrchr(pre, '/'); cut; cut = strrchr(pre, '/')) {
        const char *rest = in + (cut - pre) + 1;   /* the components after pre */
        *cut = '\0';
        if (!realpath(pre[0] ? pre : "/", real)) continue;
        size_t first = strcspn(rest, "/");
        char link[PATH_MAX * 3], target[PATH_MAX];
        snprintf(link, sizeof link, "%s/%.*s", real, (int)first, rest);
        ssize_t n = depth > 0 ? readlink(link, target, sizeof target - 1) : -1;
        if (n > 0) {
            target[n] = '\0';
            if (target[0] == '/') snprintf(next, sizeof next, "%s%s", target, rest + first);
            else snprintf(next, sizeof next, "%s/%s%s", real, target, rest + first);
            resolve_missing(next, out, outsz, depth - 1);
            return;
        }
        snprintf(next, sizeof next, "%s/%s", real, rest);
        lexical_normalize(next, out, outsz);
        return;
    }
    lexical_normalize(in, out, outsz);
}

static int inside(const char *path, const char *base)
{
    size_t n = strlen(base);
    if (n == 1 && base[0] == '/') return 1;
    return !strncmp(path, base, n) && (path[n] == '\0' || path[n] == '/');
}

/* The one answer for every path outside, existing or not. */
static int outside(cvr_err_t *err, const char *field, const char *rel)
{
    return cvr_err_set(err, CVR_EFORBIDDEN, field, "%s '%s' is outside the data directory", field, rel);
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
        char where[PATH_MAX * 2];
        resolve_missing(joined, where, sizeof where, 8);
        if (confine && !inside(where, base)) return outside(err, field, rel);
        if (e == ENOENT || e == ENOTDIR)
            return cvr_err_set(err, CVR_ENOTFOUND, field, "%s '%s' does not exist", field, rel);
        return cvr_err_set(err, CVR_EIO, field, "%s '%s': %s", field, rel, strerror(e));
    }
    if (confine && !inside(out, base)) return outside(err, field, rel);
    struct stat st;
    if (stat(out, &st) != 0 || !S_ISREG(st.st_mode))
        return cvr_err_set(err, CVR_EINVAL, field, "%s '%s' is not a regular file", field, rel);
    return 0;
}
