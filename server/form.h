/* form.h - the two HTTP forms of a render request besides a JSON body:
 *   multipart/form-data  part "request" = the JSON request, optional part
 *                        "vertices" = little-endian float32 (3N), decoded
 *                        by libmicrohttpd's post processor;
 *   GET /v1/render?...   query parameters, turned into the same JSON object.
 * Both end in request.c's parser, so one set of rules validates every
 * form.  Callers: api.c's render handlers, nobody else.
 */
#ifndef CVR_FORM_H
#define CVR_FORM_H

#include "http.h"
#include "request.h"

/* Decode req's multipart body into *r (free with cvr_request_free).
 * Returns 0, or a negative code with *r empty: CVR_EUNKNOWN (a part of another
 * name, field = that name), CVR_EMISSING (no "request" part), CVR_ESIZE /
 * CVR_ENONFINITE (vertices part), CVR_EINVAL (malformed body, or vertices
 * given twice), or the request parser's code. */
int cvr_form_parse_multipart(cvr_http_req_t *req, cvr_req_mode_t mode, cvr_render_request_t *r,
                             cvr_err_t *err);

/* Build the render request of a GET /v1/render query (grid, width, height,
 * field, azimuth, elevation, zoom, preset, shading, png_compression) into *r.
 * Numbers must parse completely; err->field names the query parameter
 * ("zoom", not "camera.zoom").  Returns 0 or a negative code, *r empty. */
int cvr_form_parse_query(cvr_http_req_t *req, cvr_render_request_t *r, cvr_err_t *err);

#endif
