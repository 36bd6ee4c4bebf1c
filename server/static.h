/* static.h - the web page: files under --web-dir served read-only.
 *
 * Paths are decoded URL paths; "/" is "/index.html".  A path with a ".."
 * or hidden (".name") segment, or one whose resolved form (symlinks
 * included) leaves the web root, is not served.  Content types come from
 * the extension (html, js, mjs, css, json, svg, png, jpg, ico, wasm, txt,
 * map, woff2); anything else is application/octet-stream.  Called by api.c.
 */
#ifndef CVR_STATIC_H
#define CVR_STATIC_H

#include "cvr_error.h"
#include "http.h"

const char *cvr_static_content_type(const char *path);

/* Fill resp with the file for url_path under web_root (a real path).
 * Returns 0, or CVR_ENOTFOUND / CVR_EFORBIDDEN / CVR_EIO with resp untouched. */
int cvr_static_serve(const char *web_root, const char *url_path, cvr_http_resp_t *resp,
                     cvr_err_t *err);

#endif
