/* static.c - read-only file serving for the web page (see static.h).
 * The file is opened once without blocking, checked with fstat on the open
 * descriptor (so what is checked is what is sent: a regular file, never a
 * FIFO, device or directory), and handed to libmicrohttpd, which sends it
 * with sendfile where it can. */
#include "static.h"

#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>
#include <unistd.h>

const char *cvr_static_content_type(const char *path)
{
    static const char *const map[][2] = {
        { "html", "text/html; charset=utf-8" },  { "htm", "text/html; charset=utf-8" },
        { "js", "text/javascript; charset=utf-8" }, { "mjs", "text/javascript; charset=utf-8" },
        { "css", "text/css; charset=utf-8" },    { "json", "application/json" },
        { "svg", "image/svg+xml" },              { "png", "image/png" },
        { "jpg", "image/jpeg" },                 { "jpeg", "image/jpeg" },
        { "ico", "image/x-icon" },               { "wasm", "application/wasm" },
        { "txt", "text/plain; charset=utf-8" },  { "map", "application/json" },
        { "woff2", "font/woff2" },               { "md", "text/markdown; charset=utf-8" },
    };
    const char *slash = strrchr(path, '/');
    const char *dot = strrchr(slash ? slash : path, '.');
    if (dot)
        for (size_t i = 0; i < sizeof map / sizeof map[0]; i++)
            if (!strcasecmp(dot + 1, map[i][0])) return map[i][1];
    return "application/octet-stream";
}

/* 1 if every segment is a plain name: no "", ".", "..", hidden or control. */
static int clean_path(const char *p)
{
    if (p[0] != '/') return 0;
    for (const char *s = p + 1; *s;) {
        const char *e = strchr(s, '/');
        size_t n = e ? (size_t)(e - s) : strlen(s);
        if (n == 0 || s[0] == '.') return 0;
        for (size_t i = 0; i < n; i++)
            if ((unsigned char)s[i] < 0x20 || s[i] == '\\') return 0;
        s += n;
        if (*s == '/') s++;
    }
    return 1;
}

int cvr_static_serve(const char *web_root, const char *url_path, cvr_http_resp_t *resp,
                     cvr_err_t *err)
{
    const char *p = !strcmp(url_path, "/") ? "/index.html" : url_path;
    if (strlen(p) > 1024 || !clean_path(p))
        return cvr_err_set(err, CVR_ENOTFOUND, "", "no such file: %.200s", url_path);
    char joined[PATH_MAX + 1100], real[PATH_MAX];
    snprintf(joined, sizeof joined, "%s%s", web_root, p);
    if (!realpath(joined, real))
        return cvr_err_set(err, CVR_ENOTFOUND, "", "no such file: %.200s", url_path);
    size_t n = strlen(web_root);
    if (strncmp(real, web_root, n) != 0 || real[n] != '/')
        return cvr_err_set(err, CVR_ENOTFOUND, "", "no such file: %.200s", url_path);
    /* O_NONBLOCK: opening a FIFO (or a device) must not wait for a writer;
     * fstat below then refuses everything but a regular file. */
    int fd = open(real, O_RDONLY | O_CLOEXEC | O_NONBLOCK | O_NOCTTY);
    if (fd < 0) return cvr_err_set(err, CVR_ENOTFOUND, "", "no such file: %.200s", url_path);
    struct stat st;
    if (fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
        close(fd);
        return cvr_err_set(err, CVR_ENOTFOUND, "", "no such file: %.200s", url_path);
    }
    resp->status = 200;
    resp->fd = fd;
    resp->fd_size = (uint64_t)st.st_size;
    resp->content_type = cvr_static_content_type(real);
    cvr_http_resp_header(resp, "X-Content-Type-Options", "nosniff");
    cvr_http_resp_header(resp, "Cache-Control", "no-cache");
    return 0;
}
