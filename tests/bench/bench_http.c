/* bench_http.c - cvrd through HTTP on loopback: what a client sees.
 *
 *   bench_http [--cvrd PATH | --url URL] [--data DIR] [--size WxH] [--threads N]
 *              [--frames N] [--json]
 *
 * Starts its own cvrd (or uses --url), loads Blunt Fin (density) with
 * POST /v1/grids, then:
 *   1. the bench orbit: 36 views, azimuth 0,10,..,350 at elevation 20, the
 *      default distance, TF low = green, high = red, opacity ramp 0 -> 0.5
 *      over the field range: POST /v1/render round trips;
 *   2. deform-and-render: every frame new vertices (a small time-dependent
 *      bend of the fin) inline in POST /v1/grids/{id}/render, as a
 *      simulator would stream them - as a multipart body (JSON request +
 *      binary float32 part), as base64 float32 inside the JSON, and as a
 *      JSON array of numbers (the plain PROTOCOL §5 form).
 * For each it prints median / p99 of the round trip beside the core's own
 * render time (X-Cvr-Time-Render) and the PNG encode, so the HTTP + JSON +
 * PNG overhead is visible, and frames per second for the deform loop.
 */
#include <jansson.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "httpc.h"

/* The benchmark's requests, JSON bodies or (mime set) a multipart one: a
 * failed transfer or an HTTP status >= 300 prints a line and returns -1,
 * which ends the run. */
static int request(httpc_t *h, const char *method, const char *path, const char *body, size_t len, curl_mime *mime,
                   httpc_reply_t *r)
{
    int rc = mime ? httpc_request_mime(h, path, mime, r)
                  : httpc_request(h, method, path, "application/json", body, len, r);
    if (rc) return -1;
    if (r->status >= 300) {
        fprintf(stderr, "bench_http: %s %s: HTTP %ld %s\n", method, path, r->status, r->body.p ? r->body.p : "");
        return -1;
    }
    return 0;
}

static int cmp_d(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return x < y ? -1 : x > y;
}

/* Median and p99 (nearest rank) of v[0..n). */
static void stats(const double *v, int n, double *med, double *p99)
{
    double *s = malloc((size_t)n * sizeof *s);
    memcpy(s, v, (size_t)n * sizeof *s);
    qsort(s, (size_t)n, sizeof *s, cmp_d);
    *med = n % 2 ? s[n / 2] : 0.5 * (s[n / 2 - 1] + s[n / 2]);
    int r = (int)ceil(0.99 * n) - 1;
    *p99 = s[r < 0 ? 0 : r];
    free(s);
}

/* Append the vertices as a JSON array.  %.7g keeps float32 positions to
 * about 1e-7 relative, ample for a displacement stream. */
static size_t put_vertices(char *out, const float *xyz, int64_t n)
{
    size_t o = 0;
    for (int64_t i = 0; i < n; i++) {
        if (i) out[o++] = ',';
        o += (size_t)snprintf(out + o, 32, "%.7g", (double)xyz[i]);
    }
    return o;
}

/* Append the vertices as base64 of little-endian float32 (the compact
 * form the daemon accepts for "vertices"). */
static size_t put_vertices_b64(char *out, const float *xyz, int64_t n)
{
    static const char *a = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    const unsigned char *b = (const unsigned char *)xyz;
    size_t len = (size_t)n * 4, o = 0, i = 0;
    out[o++] = '"';
    for (; i + 3 <= len; i += 3) {
        uint32_t v = (uint32_t)b[i] << 16 | (uint32_t)b[i + 1] << 8 | b[i + 2];
        out[o++] = a[v >> 18], out[o++] = a[v >> 12 & 63], out[o++] = a[v >> 6 & 63], out[o++] = a[v & 63];
    }
    if (len - i == 1) {
        uint32_t v = (uint32_t)b[i] << 16;
        out[o++] = a[v >> 18], out[o++] = a[v >> 12 & 63], out[o++] = '=', out[o++] = '=';
    } else if (len - i == 2) {
        uint32_t v = (uint32_t)b[i] << 16 | (uint32_t)b[i + 1] << 8;
        out[o++] = a[v >> 18], out[o++] = a[v >> 12 & 63], out[o++] = a[v >> 6 & 63], out[o++] = '=';
    }
    out[o++] = '"';
    return o;
}

typedef struct deform_result {
    double rt[2], core[2], enc[2], ovh[2], build[2], fps, mb;
} deform_result_t;

/* Frames of deform-and-render: a bend that grows and shrinks. */
static int deform(httpc_t *h, const char *id, const char *tf, const float *base, int64_t nf, int frames,
                  int b64, deform_result_t *res)
{
    httpc_reply_t r = { 0 };
    double *rt = malloc((size_t)frames * sizeof *rt), *core = malloc((size_t)frames * sizeof *core),
           *enc = malloc((size_t)frames * sizeof *enc), *ovh = malloc((size_t)frames * sizeof *ovh),
           *build = malloc((size_t)frames * sizeof *build);
    float *xyz = malloc((size_t)nf * sizeof *xyz);
    size_t cap = (size_t)nf * 16 + 4096;
    char *big = malloc(cap), path[256];
    snprintf(path, sizeof path, "/v1/grids/%s/render", id);
    int rc = 0;
    double wall0 = cvr_now_ms();
    for (int f = 0; f < frames; f++) {
        double t0 = cvr_now_ms(), ph = 2 * M_PI * f / 36.0;
        for (int64_t v = 0; v < nf / 3; v++) {
            float x = base[3 * v], y = base[3 * v + 1], z = base[3 * v + 2];
            xyz[3 * v] = x;
            xyz[3 * v + 1] = y + 0.15f * (float)sin(ph) * (z / 6.0f) * (z / 6.0f);
            xyz[3 * v + 2] = z + 0.05f * (float)sin(ph + 0.3 * x);
        }
        size_t n;
        curl_mime *mime = NULL;
        if (b64 == 2) {   /* multipart: JSON part + binary part */
            n = (size_t)snprintf(big, cap, "{%s,\"camera\":{\"azimuth\":30,\"elevation\":20}}", tf);
            mime = httpc_mime_render(h, big, n, xyz, (size_t)nf * 4);
            n += (size_t)nf * 4;
        } else {
            n = (size_t)snprintf(big, cap, "{%s,\"camera\":{\"azimuth\":30,\"elevation\":20},\"vertices\":%s", tf,
                                 b64 ? "" : "[");
            n += b64 ? put_vertices_b64(big + n, xyz, nf) : put_vertices(big + n, xyz, nf);
            n += (size_t)snprintf(big + n, cap - n, b64 ? "}" : "]}");
        }
        double t1 = cvr_now_ms();
        int bad = request(h, "POST", path, big, n, mime, &r);
        curl_mime_free(mime);
        if (bad) {
            rc = -1;
            break;
        }
        double t2 = cvr_now_ms();
        build[f] = t1 - t0, rt[f] = t2 - t1, core[f] = r.render_ms, enc[f] = r.encode_ms, ovh[f] = rt[f] - r.render_ms;
        res->mb = n / 1e6;
    }
    double wall = cvr_now_ms() - wall0;
    if (!rc) {
        stats(rt, frames, &res->rt[0], &res->rt[1]);
        stats(core, frames, &res->core[0], &res->core[1]);
        stats(enc, frames, &res->enc[0], &res->enc[1]);
        stats(ovh, frames, &res->ovh[0], &res->ovh[1]);
        stats(build, frames, &res->build[0], &res->build[1]);
        res->fps = frames / (wall / 1000.0);
    }
    free(rt), free(core), free(enc), free(ovh), free(build), free(xyz), free(big);
    httpc_reply_free(&r);
    return rc;
}

static void print_deform(const char *title, const deform_result_t *d, int frames)
{
    printf("deform-and-render, inline vertices as %s (%.2f MB body, %d frames)\n", title, d->mb, frames);
    printf("  round trip                    %8.1f %8.1f\n", d->rt[0], d->rt[1]);
    printf("  core render                   %8.1f %8.1f\n", d->core[0], d->core[1]);
    printf("  PNG encode                    %8.1f %8.1f\n", d->enc[0], d->enc[1]);
    printf("  overhead (round trip - core)  %8.1f %8.1f\n", d->ovh[0], d->ovh[1]);
    printf("  client: build the body        %8.1f %8.1f\n", d->build[0], d->build[1]);
    printf("  frames per second             %8.1f            target >= 25: %s\n", d->fps,
           d->fps >= 25 ? "met" : "MISSED");
}

int main(int argc, char **argv)
{
    const char *cvrd = NULL, *url = NULL, *data = getenv("CVR_DATA_DIR");
    int width = 500, height = 500, threads = 0, frames = 72, json_out = 0;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--cvrd") && i + 1 < argc) cvrd = argv[++i];
        else if (!strcmp(argv[i], "--url") && i + 1 < argc) url = argv[++i];
        else if (!strcmp(argv[i], "--data") && i + 1 < argc) data = argv[++i];
        else if (!strcmp(argv[i], "--threads") && i + 1 < argc) threads = atoi(argv[++i]);
        else if (!strcmp(argv[i], "--frames") && i + 1 < argc) frames = atoi(argv[++i]);
        else if (!strcmp(argv[i], "--json")) json_out = 1;
        else if (!strcmp(argv[i], "--size") && i + 1 < argc) {
            if (sscanf(argv[++i], "%dx%d", &width, &height) != 2) width = -1;
        } else {
            fprintf(stderr, "usage: bench_http [--cvrd PATH | --url URL] [--data DIR] [--size WxH] "
                            "[--threads N] [--frames N] [--json]\n");
            return 2;
        }
    }
    if ((!cvrd && !url) || !data || width < 1 || height < 1 || frames < 2) {
        fprintf(stderr, "bench_http: need --cvrd or --url, and --data (or $CVR_DATA_DIR)\n");
        return 2;
    }
    curl_global_init(CURL_GLOBAL_ALL);
    httpc_daemon_t d = { 0 };
    if (!url) {
        char prefix[64], log[] = "/tmp/cvrd-bench-XXXXXX", th[16];
        snprintf(prefix, sizeof prefix, "/cvrd-bench-%d-", (int)getpid());
        snprintf(th, sizeof th, "%d", threads);
        const char *args[] = { "--data-dir", data, threads > 0 ? "--threads" : NULL, th, NULL };
        int fd = mkstemp(log);
        if (fd < 0) return 1;
        close(fd);
        if (httpc_daemon_start(&d, cvrd, prefix, args, log, 10.0)) {
            fprintf(stderr, "bench_http: cvrd did not start (log %s)\n", log);
            return 1;
        }
        url = d.url;   /* the log stays in /tmp for a look afterwards */
    }

    httpc_t *h = httpc_create(url, 120L);
    if (!h) {
        httpc_daemon_stop(&d);
        return 1;
    }
    httpc_reply_t r = { 0 };
    char id[64];
    snprintf(id, sizeof id, "bench%d", (int)getpid());
    char body[4096];
    snprintf(body, sizeof body,
             "{\"id\":\"%s\",\"plot3d\":{\"xyz\":\"bluntfin/bluntfinxyz.bin\",\"q\":\"bluntfin/bluntfinq.bin\"}}", id);
    int rc = 1;
    if (request(h, "POST", "/v1/grids", body, strlen(body), NULL, &r)) goto out;
    json_error_t je;
    json_t *grid = json_loadb(r.body.p, r.body.n, 0, &je);
    json_t *range = json_object_get(json_object_get(grid, "field_ranges"), "density");
    double lo = json_number_value(json_array_get(range, 0)), hi = json_number_value(json_array_get(range, 1));
    json_decref(grid);
    char path[256];
    snprintf(path, sizeof path, "/v1/grids/%s/vertices", id);
    if (request(h, "GET", path, NULL, 0, NULL, &r)) goto out;
    int64_t nf = (int64_t)(r.body.n / 4);
    float *base = malloc(r.body.n);
    memcpy(base, r.body.p, r.body.n);
    char tf[512];
    snprintf(tf, sizeof tf,
             "\"field\":\"density\",\"width\":%d,\"height\":%d,\"transfer_function\":{\"rgb_points\":[0,0,1,0,1,1,0,0],"
             "\"opacity_points\":[0,0,1,0.5],\"range\":[%.9g,%.9g]}",
             width, height, lo, hi);

    /* 1. the orbit */
    enum { VIEWS = 36 };
    double rt[VIEWS], core[VIEWS], enc[VIEWS], ovh[VIEWS];
    for (int pass = 0; pass < 2; pass++)   /* pass 0 warms caches and connections */
        for (int v = 0; v < VIEWS; v++) {
            snprintf(body, sizeof body, "{\"grid\":\"%s\",%s,\"camera\":{\"azimuth\":%d,\"elevation\":20}}", id, tf, v * 10);
            double t0 = cvr_now_ms();
            if (request(h, "POST", "/v1/render", body, strlen(body), NULL, &r)) goto out;
            double t = cvr_now_ms() - t0;
            if (pass == 0 && v >= 3) break;
            if (pass == 1) rt[v] = t, core[v] = r.render_ms, enc[v] = r.encode_ms, ovh[v] = t - r.render_ms;
        }

    /* 2. deform and render, base64 float32 (the fast form) and a JSON array */
    deform_result_t dm = { 0 }, d0 = { 0 }, db = { 0 }, da = { 0 };
    if (deform(h, id, tf, base, nf, frames, 2, &dm)) goto out;
    char tf0[600];   /* the same with an uncompressed PNG: loopback clients may prefer it */
    snprintf(tf0, sizeof tf0, "%s,\"png_compression\":0", tf);
    if (deform(h, id, tf0, base, nf, frames, 2, &d0)) goto out;
    if (deform(h, id, tf, base, nf, frames, 1, &db)) goto out;
    if (deform(h, id, tf, base, nf, frames, 0, &da)) goto out;

    double m[4][2];
    stats(rt, VIEWS, &m[0][0], &m[0][1]);
    stats(core, VIEWS, &m[1][0], &m[1][1]);
    stats(enc, VIEWS, &m[2][0], &m[2][1]);
    stats(ovh, VIEWS, &m[3][0], &m[3][1]);
    printf("cvrd over HTTP, 127.0.0.1: Blunt Fin 40x32x32 density, %dx%d, %d render threads\n", width, height,
           threads > 0 ? threads : (int)sysconf(_SC_NPROCESSORS_ONLN));
    printf("                                  median      p99   (ms)\n");
    printf("orbit POST /v1/render (36 views)\n");
    printf("  round trip                    %8.1f %8.1f\n", m[0][0], m[0][1]);
    printf("  core render (X-Cvr-Time-Render)%7.1f %8.1f\n", m[1][0], m[1][1]);
    printf("  PNG encode                    %8.1f %8.1f\n", m[2][0], m[2][1]);
    printf("  overhead (round trip - core)  %8.1f %8.1f   target <= 10 ms: %s\n", m[3][0], m[3][1],
           m[3][0] <= 10 ? "met" : "MISSED");
    print_deform("multipart binary float32", &dm, frames);
    print_deform("multipart, png_compression 0", &d0, frames);
    print_deform("base64 float32 in JSON", &db, frames);
    print_deform("a JSON array", &da, frames);
    if (json_out)
        printf("{\"orbit_rt_median_ms\":%.2f,\"orbit_rt_p99_ms\":%.2f,\"orbit_core_median_ms\":%.2f,"
               "\"orbit_overhead_median_ms\":%.2f,\"deform_mp_rt_median_ms\":%.2f,\"deform_mp_rt_p99_ms\":%.2f,"
               "\"deform_mp_overhead_median_ms\":%.2f,\"deform_mp_fps\":%.2f,\"deform_b64_rt_median_ms\":%.2f,\"deform_b64_rt_p99_ms\":%.2f,"
               "\"deform_b64_overhead_median_ms\":%.2f,\"deform_b64_fps\":%.2f,\"deform_json_rt_median_ms\":%.2f,"
               "\"deform_json_overhead_median_ms\":%.2f,\"deform_json_fps\":%.2f}\n",
               m[0][0], m[0][1], m[1][0], m[3][0], dm.rt[0], dm.rt[1], dm.ovh[0], dm.fps, db.rt[0], db.rt[1], db.ovh[0], db.fps, da.rt[0], da.ovh[0], da.fps);
    rc = 0;
    free(base);
out:
    snprintf(path, sizeof path, "/v1/grids/%s", id);
    request(h, "DELETE", path, NULL, 0, NULL, &r);
    httpc_reply_free(&r);
    httpc_destroy(h);
    httpc_daemon_stop(&d);   /* no-op with --url */
    curl_global_cleanup();
    return rc;
}
