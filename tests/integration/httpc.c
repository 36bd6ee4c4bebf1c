/* httpc.c - the test clients' libcurl plumbing and cvrd launcher (httpc.h).
 * Every request goes through perform(): one URL join, one header list
 * (an empty "Expect:" always, so large bodies go out without waiting for
 * 100-continue), the same body and header callbacks, one status read;
 * httpc_request and httpc_request_mime differ only in how the body is
 * attached.  The timeout is set once per handle, so it covers both.
 * The daemon's port comes from its own log line: it binds 127.0.0.1:0.
 */
#include "httpc.h"

#include <dirent.h>
#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

extern char **environ;

struct httpc {
    CURL *curl;
    char  base[256];
};

/* ---- the client ------------------------------------------------------------ */

httpc_t *httpc_create(const char *base, long timeout_s)
{
    httpc_t *h = calloc(1, sizeof *h);
    if (!h || !(h->curl = curl_easy_init())) {
        free(h);
        return NULL;
    }
    snprintf(h->base, sizeof h->base, "%s", base);
    curl_easy_setopt(h->curl, CURLOPT_TIMEOUT, timeout_s);
    return h;
}

void httpc_destroy(httpc_t *h)
{
    if (!h) return;
    curl_easy_cleanup(h->curl);
    free(h);
}

void httpc_reply_free(httpc_reply_t *r)
{
    free(r->body.p);
    r->body = (httpc_buf_t){ 0 };
}

static size_t on_body(char *d, size_t sz, size_t nm, void *u)
{
    httpc_buf_t *b = u;
    size_t n = sz * nm;
    if (b->n + n + 1 > b->cap) {
        size_t cap = (b->n + n + 1) * 2;
        char *p = realloc(b->p, cap);
        if (!p) return 0;   /* libcurl fails the transfer: CURLE_WRITE_ERROR */
        b->p = p, b->cap = cap;
    }
    memcpy(b->p + b->n, d, n);
    b->n += n;
    b->p[b->n] = '\0';
    return n;
}

/* The value after "Name:" when the header line is that header, else NULL.
 * Lines end in CRLF, so the number parsers below stop inside the line. */
static const char *header_value(const char *line, size_t n, const char *name)
{
    size_t k = strlen(name);
    return n > k && !strncasecmp(line, name, k) ? line + k : NULL;
}

static size_t on_header(char *d, size_t sz, size_t nm, void *u)
{
    httpc_reply_t *r = u;
    size_t n = sz * nm;
    const char *v;
    if ((v = header_value(d, n, "X-Cvr-Generation:"))) r->generation = strtoull(v, NULL, 10);
    else if ((v = header_value(d, n, "X-Cvr-Time-Render:"))) r->render_ms = atof(v);
    else if ((v = header_value(d, n, "X-Cvr-Time-Encode:"))) r->encode_ms = atof(v);
    else if ((v = header_value(d, n, "X-Cvr-Time-Entry:"))) r->entry_ms = atof(v);
    else if ((v = header_value(d, n, "X-Cvr-Time-Traversal:"))) r->traversal_ms = atof(v);
    else if ((v = header_value(d, n, "X-Cvr-Time-Composite:"))) r->composite_ms = atof(v);
    return n;
}

/* Runs the request the caller has attached a body (or none) to; takes
 * ownership of hdr.  Returns as httpc_request. */
static int perform(httpc_t *h, const char *method, const char *path, struct curl_slist *hdr, httpc_reply_t *r)
{
    CURL *c = h->curl;
    char url[512];
    snprintf(url, sizeof url, "%s%s", h->base, path);
    r->status = 0;
    r->body.n = 0;
    if (r->body.p) r->body.p[0] = '\0';
    r->generation = 0;
    r->render_ms = r->encode_ms = r->entry_ms = r->traversal_ms = r->composite_ms = 0;
    hdr = curl_slist_append(hdr, "Expect:");
    curl_easy_setopt(c, CURLOPT_URL, url);
    curl_easy_setopt(c, CURLOPT_HTTPHEADER, hdr);
    curl_easy_setopt(c, CURLOPT_WRITEFUNCTION, on_body);
    curl_easy_setopt(c, CURLOPT_WRITEDATA, &r->body);
    curl_easy_setopt(c, CURLOPT_HEADERFUNCTION, on_header);
    curl_easy_setopt(c, CURLOPT_HEADERDATA, r);
    CURLcode rc = curl_easy_perform(c);
    curl_easy_setopt(c, CURLOPT_HTTPHEADER, NULL);
    curl_slist_free_all(hdr);
    if (rc != CURLE_OK) {
        fprintf(stderr, "httpc: %s %s: %s\n", method, path, curl_easy_strerror(rc));
        return -1;
    }
    curl_easy_getinfo(c, CURLINFO_RESPONSE_CODE, &r->status);
    return 0;
}

int httpc_request(httpc_t *h, const char *method, const char *path, const char *ctype, const void *body,
                  size_t len, httpc_reply_t *r)
{
    CURL *c = h->curl;
    struct curl_slist *hdr = NULL;
    if (ctype) {
        char ct[128];
        snprintf(ct, sizeof ct, "Content-Type: %s", ctype);
        hdr = curl_slist_append(hdr, ct);
    }
    if (body) {
        curl_easy_setopt(c, CURLOPT_POSTFIELDS, body);
        curl_easy_setopt(c, CURLOPT_POSTFIELDSIZE_LARGE, (curl_off_t)len);
    } else {
        /* Why this order: setting POSTFIELDS (even to NULL) makes the handle
         * POST again; HTTPGET then turns that back into a bodiless request. */
        curl_easy_setopt(c, CURLOPT_POSTFIELDS, NULL);
        curl_easy_setopt(c, CURLOPT_HTTPGET, 1L);
    }
    curl_easy_setopt(c, CURLOPT_CUSTOMREQUEST, method);
    return perform(h, method, path, hdr, r);
}

curl_mime *httpc_mime_render(httpc_t *h, const char *json, size_t json_len, const void *vertices, size_t nbytes)
{
    curl_mime *mime = curl_mime_init(h->curl);
    if (!mime) return NULL;
    curl_mimepart *p = curl_mime_addpart(mime);
    curl_mime_name(p, "request");
    curl_mime_type(p, "application/json");
    curl_mime_data(p, json, json_len);
    p = curl_mime_addpart(mime);
    curl_mime_name(p, "vertices");
    curl_mime_type(p, "application/octet-stream");
    curl_mime_data(p, (const char *)vertices, nbytes);
    return mime;
}

int httpc_request_mime(httpc_t *h, const char *path, curl_mime *mime, httpc_reply_t *r)
{
    CURL *c = h->curl;
    if (!mime) {
        fprintf(stderr, "httpc: POST %s: no multipart body (out of memory?)\n", path);
        return -1;
    }
    curl_easy_setopt(c, CURLOPT_CUSTOMREQUEST, NULL);
    curl_easy_setopt(c, CURLOPT_POSTFIELDS, NULL);
    curl_easy_setopt(c, CURLOPT_MIMEPOST, mime);
    int rc = perform(h, "POST", path, NULL, r);
    curl_easy_setopt(c, CURLOPT_MIMEPOST, NULL);   /* the caller frees mime */
    return rc;
}

/* ---- the daemon ------------------------------------------------------------ */

/* The port of cvrd's "listening on http://127.0.0.1:PORT" line in log, or 0. */
static int listening_port(const char *log)
{
    static const char tag[] = "listening on http://127.0.0.1:";
    FILE *f = fopen(log, "r");
    char line[512];
    int port = 0;
    while (f && !port && fgets(line, sizeof line, f)) {
        const char *p = strstr(line, tag);
        if (p) port = atoi(p + sizeof tag - 1);
    }
    if (f) fclose(f);
    return port;
}

int httpc_daemon_start(httpc_daemon_t *d, const char *cvrd, const char *prefix, const char *const *args,
                       const char *log, double wait_s)
{
    memset(d, 0, sizeof *d);
    snprintf(d->prefix, sizeof d->prefix, "%s", prefix);
    char *argv[32] = { (char *)cvrd, "serve", "--listen", "127.0.0.1:0", "--shm-prefix", d->prefix, "--no-demo" };
    int n = 7;
    for (; args && *args; args++) {
        if (n == (int)(sizeof argv / sizeof *argv) - 1) return -1;
        argv[n++] = (char *)*args;
    }
    argv[n] = NULL;
    posix_spawn_file_actions_t fa;
    posix_spawn_file_actions_init(&fa);
    posix_spawn_file_actions_addopen(&fa, 2, log, O_WRONLY | O_CREAT | O_TRUNC, 0644);
    posix_spawn_file_actions_addopen(&fa, 1, "/dev/null", O_WRONLY, 0);
    pid_t pid;
    int bad = posix_spawn(&pid, cvrd, &fa, NULL, argv, environ);
    posix_spawn_file_actions_destroy(&fa);
    if (bad) return -1;
    for (int i = 0; i < (int)(wait_s / 0.05); i++) {   /* polled every 50 ms */
        int port = listening_port(log);
        if (port > 0) {
            d->pid = pid;
            snprintf(d->url, sizeof d->url, "http://127.0.0.1:%d", port);
            return 0;
        }
        if (waitpid(pid, NULL, WNOHANG) == pid) return -1;
        usleep(50000);
    }
    kill(pid, SIGKILL);
    waitpid(pid, NULL, 0);
    return -1;
}

/* Unlinks /dev/shm/PREFIX* (prefix without its leading '/'); 0 or -1. */
static int remove_shm(const char *prefix)
{
    DIR *dir = opendir("/dev/shm");
    if (!dir) return -1;
    size_t k = strlen(prefix);
    int rc = 0;
    for (struct dirent *e; (e = readdir(dir));)
        if (k && !strncmp(e->d_name, prefix, k) && unlinkat(dirfd(dir), e->d_name, 0) != 0) rc = -1;
    closedir(dir);
    return rc;
}

int httpc_daemon_stop(httpc_daemon_t *d)
{
    if (!d || d->pid <= 0) return -1;
    int st = -1;
    kill(d->pid, SIGTERM);
    if (waitpid(d->pid, &st, 0) != d->pid) st = -1;
    d->pid = 0;
    const char *name = d->prefix[0] == '/' ? d->prefix + 1 : d->prefix;
    if (remove_shm(name) != 0) fprintf(stderr, "httpc: could not remove /dev/shm/%s*\n", name);
    return st;
}
