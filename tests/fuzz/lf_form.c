/* lf_form.c - libFuzzer harness: the two HTTP forms of a render request,
 * multipart/form-data bodies and GET /v1/render query strings (form.c).
 *
 * Both forms read the request through libmicrohttpd (the post processor
 * takes the boundary from the connection's Content-Type; the query comes
 * from the parsed URL), so the harness runs a real MHD daemon in-process
 * with no listening socket, hands it one end of a socketpair per input and
 * calls form.c from the access handler on that connection.
 * Input: byte 0 picks the form.  Multipart (even): the first line of the
 * rest is the boundary (bchars kept, at most 70), the remainder the body.
 * Query (odd): the rest, percent-encoded where needed, is the query string.
 * Oracle: ASan/UBSan; a request that parses holds values in range.
 * Run: tests/fuzz/run.sh form SECONDS (corpus: tests/fuzz/corpus/form).
 */
#include <microhttpd.h>
#include <netinet/in.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <unistd.h>

#include "form.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

static struct MHD_Daemon *g_d;
static int g_multipart, g_called;
static char *g_body;
static size_t g_len;

static void check(const cvr_render_request_t *r)
{
    if (r->width < 1 || r->width > CVR_MAX_IMAGE_SIDE || r->height < 1 || r->height > CVR_MAX_IMAGE_SIDE ||
        (int64_t)r->width * r->height > CVR_MAX_IMAGE_PIXELS || !r->tf ||
        (r->vertices && (r->n_vertex_floats <= 0 || r->n_vertex_floats % 3)))
        abort();
}

static enum MHD_Result handler(void *cls, struct MHD_Connection *c, const char *url, const char *method,
                               const char *version, const char *upload, size_t *upload_size, void **state)
{
    (void)cls, (void)version, (void)upload, (void)upload_size, (void)state;
    g_called = 1;
    cvr_http_req_t req;
    memset(&req, 0, sizeof req);
    req.conn = c, req.method = method, req.path = url, req.body = g_body, req.body_len = g_len;
    req.content_length = (int64_t)g_len;
    cvr_render_request_t r;
    cvr_err_t err;
    int rc = g_multipart ? cvr_form_parse_multipart(&req, CVR_REQ_NO_GRID, &r, &err)
                         : cvr_form_parse_query(&req, &r, &err);
    if (rc == 0) {
        check(&r);
        cvr_request_free(&r);
    } else if (r.tf || r.vertices) {
        abort();   /* *r empty on failure */
    }
    return MHD_NO;   /* close the connection: the form is all we wanted */
}

static void setup(void)
{
    g_d = MHD_start_daemon(MHD_USE_NO_LISTEN_SOCKET, 0, NULL, NULL, handler, NULL, MHD_OPTION_END);
    if (!g_d) abort();
}

static int is_bchar(int c)
{
    return (c >= '0' && c <= '9') || (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || strchr("'()+_,-./:=?", c);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (!g_d) setup();
    if (size < 1 || size > 65536) return 0;
    g_multipart = data[0] % 2 == 0;
    data++, size--;
    char *head = malloc(3 * size + 256);
    size_t hl = 0;
    if (g_multipart) {
        const uint8_t *nl = memchr(data, '\n', size);
        size_t bl = nl ? (size_t)(nl - data) : 0;
        char boundary[71];
        size_t k = 0;
        for (size_t i = 0; i < bl && k < 70; i++)
            if (is_bchar(data[i])) boundary[k++] = (char)data[i];
        boundary[k] = '\0';
        size_t skip = nl ? bl + 1 : 0;
        g_len = size - skip;
        g_body = malloc(g_len + 1);
        memcpy(g_body, data + skip, g_len);
        g_body[g_len] = '\0';
        hl = (size_t)sprintf(head,
                             "POST /v1/grids/box/render HTTP/1.1\r\nHost: x\r\n"
                             "Content-Type: multipart/form-data; boundary=%s\r\nContent-Length: 0\r\n\r\n",
                             boundary);
    } else {
        g_body = NULL, g_len = 0;
        hl = (size_t)sprintf(head, "GET /v1/render?");
        for (size_t i = 0; i < size; i++) {
            const int c = data[i];
            if ((c >= '0' && c <= '9') || (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c && strchr("&=._~-", c)))
                head[hl++] = (char)c;
            else
                hl += (size_t)sprintf(head + hl, "%%%02X", c);
        }
        hl += (size_t)sprintf(head + hl, " HTTP/1.1\r\nHost: x\r\n\r\n");
    }
    int sv[2];
    if (socketpair(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0, sv) != 0) abort();
    struct sockaddr_in a = { .sin_family = AF_INET, .sin_port = htons(1) };
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    g_called = 0;
    if (write(sv[1], head, hl) == (ssize_t)hl &&
        MHD_add_connection(g_d, sv[0], (struct sockaddr *)&a, sizeof a) == MHD_YES) {
        for (int i = 0; i < 100 && !g_called; i++) MHD_run(g_d);
    } else {
        close(sv[0]);
    }
    close(sv[1]);
    for (int i = 0; i < 4; i++) MHD_run(g_d);   /* let MHD close its end */
    free(head);
    free(g_body);
    g_body = NULL;
    return 0;
}
