/* test_libclient.c - libcvrclient against a live cvrd.
 *
 *   test_libclient URL SHM_PREFIX DEAD_URL
 *
 * URL is a running daemon (no token) whose --shm-prefix is SHM_PREFIX;
 * DEAD_URL is a port nothing listens on.  Every check prints "ok"/"FAIL" with
 * what it saw; the last line is "N passed, N failed"; exit 1 on any failure.
 * Covers: grids (create/get/list/delete, 409), uploads (generation advances,
 * size_mismatch, non_finite, round trip through GET vertices), render by
 * struct and raw JSON (PNG size, headers, generation), server errors as
 * codes + JSON message, keep-alive (one connection for the whole run), the
 * server-down path, and the shared-memory writer.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cvr_client.h"

static int passed, failed;

#define CHECK(cond, ...)                                  \
    do {                                                  \
        if (cond) {                                       \
            passed++;                                     \
            printf("ok   ");                              \
        } else {                                          \
            failed++;                                     \
            printf("FAIL ");                              \
        }                                                 \
        printf(__VA_ARGS__);                              \
        printf("\n");                                     \
    } while (0)

enum { NI = 6, NJ = 5, NK = 4, N = NI * NJ * NK };

static void box(float *xyz, float s)
{
    for (int k = 0; k < NK; k++)
        for (int j = 0; j < NJ; j++)
            for (int i = 0; i < NI; i++) {
                float *p = xyz + 3 * (i + NI * (j + NJ * k));
                p[0] = s * i, p[1] = s * j + 0.05f * i * k, p[2] = s * k;
            }
}

static unsigned be32(const unsigned char *p) { return (unsigned)p[0] << 24 | p[1] << 16 | p[2] << 8 | p[3]; }

int main(int argc, char **argv)
{
    if (argc != 4) {
        fprintf(stderr, "usage: test_libclient URL SHM_PREFIX DEAD_URL\n");
        return 2;
    }
    const char *url = argv[1], *prefix = argv[2], *dead = argv[3];
    const char *id = "lc-grid";
    cvr_client_t *c = NULL;
    cvr_client_error_t e;
    static float xyz[3 * N], back[3 * N], vals[N];
    uint64_t g1 = 0, g2 = 0, g3 = 0;
    int rc;

    rc = cvr_client_create(url, NULL, &c, &e);
    CHECK(rc == 0, "create client for %s", url);
    if (rc) return 1;
    CHECK(cvr_client_health(c, &e) == 0, "GET /healthz");
    {   /* the base URL as given, without trailing slashes */
        char slashed[300];
        snprintf(slashed, sizeof slashed, "%s//", url);
        cvr_client_t *c2 = NULL;
        rc = cvr_client_create(slashed, NULL, &c2, &e);
        CHECK(rc == 0 && !strcmp(cvr_client_base_url(c2), url) && !strcmp(cvr_client_base_url(c), url),
              "base URL %s (given %s)", rc ? "-" : cvr_client_base_url(c2), slashed);
        cvr_client_destroy(c2);
    }

    /* ---- grids ---- */
    const int32_t dims[3] = { NI, NJ, NK };
    const char *names[] = { "temperature", "pressure" };
    cvr_grid_info_t info;
    cvr_client_delete_grid(c, id, &e);   /* leftovers of an earlier failed run */
    rc = cvr_client_create_empty(c, id, dims, 2, names, &info, &e);
    CHECK(rc == 0 && info.dims[0] == NI && info.dims[2] == NK && info.nfields == 2 &&
              !strcmp(info.fields[1], "pressure"),
          "create empty grid %dx%dx%d with 2 fields (rc %d: %s)", NI, NJ, NK, rc, e.message);
    rc = cvr_client_create_empty(c, id, dims, 2, names, NULL, &e);
    CHECK(rc == CVR_EEXIST && e.http_status == 409 && e.message[0],
          "creating it again: CVR_EEXIST, 409, message \"%s\"", e.message);
    rc = cvr_client_create_grid_json(c, "{\"id\": \"lc-bad\", \"dims\": [1, 2]}", NULL, &e);
    CHECK(rc < 0 && e.http_status == 400 && e.message[0], "bad POST /v1/grids body: 400 \"%s\"", e.message);

    /* ---- uploads ---- */
    box(xyz, 1.0f);
    rc = cvr_client_put_vertices(c, id, xyz, N, &g1, &e);
    CHECK(rc == 0 && g1 >= 1, "PUT vertices -> generation %llu (%s)", (unsigned long long)g1, rc ? e.message : "");
    box(xyz, 1.5f);
    rc = cvr_client_put_vertices(c, id, xyz, N, &g2, &e);
    CHECK(rc == 0 && g2 > g1, "second PUT advances the generation %llu -> %llu", (unsigned long long)g1,
          (unsigned long long)g2);
    rc = cvr_client_put_vertices(c, id, xyz, N - 1, NULL, &e);
    CHECK(rc == CVR_ESIZE && e.http_status == 400 && !strcmp(e.name, "size_mismatch"),
          "wrong vertex count: CVR_ESIZE, 400 size_mismatch \"%s\"", e.message);
    float keep = xyz[7];
    xyz[7] = NAN;
    rc = cvr_client_put_vertices(c, id, xyz, N, NULL, &e);
    CHECK(rc == CVR_ENONFINITE && e.http_status == 422, "NaN vertex: CVR_ENONFINITE, 422 \"%s\"", e.message);
    xyz[7] = keep;
    for (int n = 0; n < N; n++) vals[n] = (float)(n % NI) * 10.0f - 5.0f;
    rc = cvr_client_put_field(c, id, "temperature", vals, N, &g3, &e);
    CHECK(rc == 0 && g3 > g2, "PUT field temperature -> generation %llu", (unsigned long long)g3);
    rc = cvr_client_put_field(c, id, "pressure", vals, N, NULL, &e);
    CHECK(rc == 0, "PUT field pressure");
    rc = cvr_client_get_grid(c, id, &info, &e);
    CHECK(rc == 0 && info.generation > g3 && fabs(info.field_ranges[0][0] + 5) < 1e-6 &&
              fabs(info.field_ranges[0][1] - 45) < 1e-6,
          "GET grid: generation %llu, temperature range [%g, %g] (want [-5, 45])",
          (unsigned long long)info.generation, info.field_ranges[0][0], info.field_ranges[0][1]);
    CHECK(fabs(info.bounds[1] - 1.5 * (NI - 1)) < 1e-5 && fabs(info.bounds[5] - 1.5 * (NK - 1)) < 1e-5,
          "bounds follow the new vertices (xmax %g, zmax %g)", info.bounds[1], info.bounds[5]);
    uint64_t gv = 0;
    rc = cvr_client_get_vertices(c, id, back, N, &gv, &e);
    CHECK(rc == 0 && !memcmp(back, xyz, sizeof xyz), "GET vertices returns what was PUT (%s)",
          rc ? e.message : "bitwise equal");
    rc = cvr_client_put_vertices(c, "no-such-grid", xyz, N, NULL, &e);
    CHECK(rc == CVR_ENOTFOUND && e.http_status == 404, "PUT to unknown grid: 404 \"%s\"", e.message);

    /* ---- render ---- */
    cvr_render_params_t p;
    cvr_render_params_init(&p);
    p.width = 64, p.height = 48;
    p.field = "temperature";
    p.camera = CVR_CAMERA_ORBIT;
    p.azimuth = 30, p.elevation = 20, p.zoom = 1.2;
    p.preset = "Viridis (matplotlib)";
    cvr_render_result_t r = { 0 };
    rc = cvr_client_render(c, id, &p, &r, &e);
    CHECK(rc == 0 && r.png_size > 33 && be32(r.png + 16) == 64 && be32(r.png + 20) == 48,
          "render by struct: PNG %ux%u (%s)", r.png ? be32(r.png + 16) : 0, r.png ? be32(r.png + 20) : 0,
          rc ? e.message : "");
    CHECK(rc == 0 && r.generation == info.generation, "X-Cvr-Generation %llu == grid generation %llu",
          (unsigned long long)r.generation, (unsigned long long)info.generation);
    CHECK(rc == 0 && r.render_ms >= 0 && r.entry_ms >= 0 && r.traversal_ms >= 0 && r.composite_ms >= 0 &&
              r.encode_ms >= 0,
          "phase times from the headers: entry %.3f traversal %.3f composite %.3f render %.3f encode %.3f ms",
          r.entry_ms, r.traversal_ms, r.composite_ms, r.render_ms, r.encode_ms);
    {   /* the JSON the struct becomes is the same request: the same PNG */
        char *pj = cvr_render_params_to_json(&p, &e);
        cvr_render_result_t r2 = { 0 };
        rc = pj ? cvr_client_render_json(c, id, pj, strlen(pj), &r2, &e) : -1;
        CHECK(rc == 0 && r.png && r2.png_size == r.png_size && !memcmp(r2.png, r.png, r.png_size),
              "cvr_render_params_to_json %s renders the same PNG (%s)", pj ? pj : "NULL", rc ? e.message : "");
        free(pj);
        cvr_render_result_free(&r2);
    }
    cvr_render_result_free(&r);
    const char *raw = "{\"grid\": \"lc-grid\", \"width\": 32, \"height\": 32, \"field\": \"pressure\"}";
    rc = cvr_client_render_json(c, NULL, raw, strlen(raw), &r, &e);
    CHECK(rc == 0 && be32(r.png + 16) == 32, "render raw JSON via POST /v1/render (%s)", rc ? e.message : "");
    cvr_render_result_free(&r);
    rc = cvr_client_render_json(c, id, "{\"width\": ", 10, &r, &e);
    CHECK(rc < 0 && e.http_status == 400 && e.message[0] && !r.png, "malformed JSON: 400 \"%s\"", e.message);
    rc = cvr_client_render_json(c, id, "{\"widht\": 32}", 13, &r, &e);
    CHECK(rc < 0 && e.http_status == 400, "unknown key: 400 %s \"%s\"", e.name, e.message);
    cvr_render_params_init(&p);   /* from here on, only the input at fault differs */
    p.width = p.height = 32;
    p.field = "no_such_field";
    rc = cvr_client_render(c, id, &p, &r, &e);
    CHECK(rc == CVR_ENOTFOUND && e.http_status == 404, "unknown field: 404 \"%s\" field=%s", e.message, e.field);
    p.field = NULL;
    rc = cvr_client_render(c, "no-such-grid", &p, &r, &e);
    CHECK(rc == CVR_ENOTFOUND && e.http_status == 404 && e.message[0], "unknown grid: 404 \"%s\"", e.message);
    cvr_render_params_init(&p);
    p.camera = CVR_CAMERA_EXPLICIT;
    p.position[0] = p.focal_point[0] = 1;   /* position == focal point */
    p.view_up[1] = 1;
    rc = cvr_client_render(c, id, &p, &r, &e);
    CHECK(rc < 0 && e.http_status == 400 && !strncmp(e.field, "camera", 6), "degenerate camera: 400 %s [%s] \"%s\"",
          e.name, e.field, e.message);
    cvr_render_params_init(&p);
    p.width = 40, p.height = 40;
    p.vertices = xyz;
    p.n_vertices = N;
    rc = cvr_client_render(c, id, &p, &r, &e);
    CHECK(rc == 0 && r.generation > info.generation, "inline vertices (multipart) in the render: new generation %llu (%s)",
          (unsigned long long)r.generation, rc ? e.message : "");
    uint64_t g_prev = r.generation;
    cvr_render_result_free(&r);
    static const char *enc_name[] = { "multipart", "base64", "JSON numbers" };
    for (int enc = CVR_VERTICES_MULTIPART; enc <= CVR_VERTICES_JSON; enc++) {
        box(xyz, 1.0f + 0.25f * enc);
        p.vertices_encoding = (cvr_vertices_encoding_t)enc;
        rc = cvr_client_render(c, id, &p, &r, &e);
        CHECK(rc == 0 && r.generation > g_prev, "inline vertices (%s): new generation %llu (%s)", enc_name[enc],
              (unsigned long long)r.generation, rc ? e.message : "");
        if (!rc) g_prev = r.generation;
        cvr_render_result_free(&r);
        rc = cvr_client_get_vertices(c, id, back, N, NULL, &e);
        CHECK(rc == 0 && !memcmp(back, xyz, sizeof xyz), "inline vertices (%s) arrive bitwise", enc_name[enc]);
    }
    p.vertices_encoding = CVR_VERTICES_MULTIPART;
    p.n_vertices = N - 1;
    rc = cvr_client_render(c, id, &p, &r, &e);
    CHECK(rc < 0 && e.http_status == 400 && !r.png, "inline vertices of the wrong length: 400 %s \"%s\"",
          e.name, e.message);

    cvr_grid_info_t *list = NULL;
    int nl = 0, found = 0;
    rc = cvr_client_list_grids(c, &list, &nl, &e);
    for (int i = 0; i < nl; i++) found |= !strcmp(list[i].id, id);
    CHECK(rc == 0 && found, "GET /v1/grids lists %s among %d grids", id, nl);
    free(list);

    /* ---- shared memory ---- */
    cvr_shm_writer_t *w = NULL;
    rc = cvr_shm_writer_attach(prefix, "no-such-grid", &w, &e);
    CHECK(rc == CVR_ENOTFOUND && !w, "attach a missing segment: CVR_ENOTFOUND \"%s\"", e.message);
    rc = cvr_shm_writer_attach(prefix, id, &w, &e);
    CHECK(rc == 0 && cvr_shm_writer_n_vertices(w) == N, "attach %s%s: %lld vertices (%s)", prefix, id,
          (long long)(w ? cvr_shm_writer_n_vertices(w) : -1), rc ? e.message : "");
    if (w) {
        int32_t wd[3] = { 0, 0, 0 };
        cvr_shm_writer_dims(w, wd);
        CHECK(wd[0] == NI && wd[1] == NJ && wd[2] == NK, "shm dims %dx%dx%d (want %dx%dx%d)", wd[0], wd[1], wd[2],
              NI, NJ, NK);
    }
    if (info.shm[0]) {   /* the daemon names the segment in GRID "shm" */
        cvr_shm_writer_t *w2 = NULL;
        rc = cvr_shm_writer_attach_name(info.shm, &w2, &e);
        CHECK(rc == 0 && cvr_shm_writer_n_vertices(w2) == N, "attach by GRID shm name %s", info.shm);
        cvr_shm_writer_detach(w2);
    }
    if (w) {
        rc = cvr_shm_writer_read_vertices(w, back, &e);
        CHECK(rc == 0 && !memcmp(back, xyz, sizeof xyz), "shm holds the published vertices");
        uint64_t before = cvr_shm_writer_generation(w), gs = 0;
        box(xyz, 2.0f);
        rc = cvr_shm_writer_publish(w, xyz, &gs, &e);
        CHECK(rc == 0 && gs > before, "shm publish: generation %llu -> %llu", (unsigned long long)before,
              (unsigned long long)gs);
        rc = cvr_client_get_grid(c, id, &info, &e);
        CHECK(rc == 0 && info.generation == gs && fabs(info.bounds[1] - 2.0 * (NI - 1)) < 1e-5,
              "the daemon sees generation %llu and the new bounds (xmax %g)", (unsigned long long)info.generation,
              info.bounds[1]);
        cvr_render_params_init(&p);
        p.width = p.height = 24;
        rc = cvr_client_render(c, id, &p, &r, &e);
        CHECK(rc == 0 && r.generation == gs, "render after shm publish has generation %llu",
              (unsigned long long)r.generation);
        cvr_render_result_free(&r);
        float *bk = NULL;
        rc = cvr_shm_writer_begin(w, &bk, &e);
        if (!rc) cvr_shm_writer_abort(w);
        CHECK(rc == 0 && bk && cvr_shm_writer_generation(w) == gs, "begin + abort leaves generation %llu",
              (unsigned long long)gs);
        cvr_shm_writer_detach(w);
    }

    /* ---- a grid of several blocks ---- */
    {
        const char *bid = "libtest-blocks";
        cvr_client_delete_grid(c, bid, &e);
        /* box 9 x 4 x 5 split in 3 along i: blocks of 3 x 4 x 5 vertices (split faces twice) */
        rc = cvr_client_create_grid_json(c, "{\"id\": \"libtest-blocks\", \"generator\": {\"name\": \"box\", "
                                            "\"dims\": [7, 4, 5], \"blocks\": [3, 1, 1]}}", &info, &e);
        CHECK(rc == 0 && info.nblocks == 3 && info.n_vertices == 3 * 3 * 4 * 5 && info.dims[0] == 3,
              "POST a box in 3 blocks: %d blocks, %lld vertices (%s)", info.nblocks, (long long)info.n_vertices,
              rc ? e.message : "");
        cvr_block_info_t *bl = NULL;
        int nb = 0;
        rc = cvr_client_get_blocks(c, bid, &bl, &nb, &e);
        CHECK(rc == 0 && nb == 3 && bl[2].n_vertices == 60 && bl[1].dims[0] == 3 && bl[2].generation == 1 &&
              strstr(bl[2].shm, "libtest-blocks@2"), "GRID blocks: 3, block 2 has 60 vertices, segment %s",
              nb == 3 ? bl[2].shm : "?");
        CHECK(nb == 3 && fabs(bl[1].bounds[0] - 1 / 3.0) < 1e-6 && fabs(bl[1].bounds[1] - 2 / 3.0) < 1e-6,
              "block 1 spans x [%g, %g] (want [1/3, 2/3])",
              nb == 3 ? bl[1].bounds[0] : -1, nb == 3 ? bl[1].bounds[1] : -1);
        free(bl);
        float all[3 * 180], one[3 * 60], got[3 * 180];
        for (int i = 0; i < 3 * 180; i++) all[i] = (float)(i % 7) * 0.5f;
        uint64_t gb = 0;
        rc = cvr_client_put_vertices(c, bid, all, 180, &gb, &e);
        CHECK(rc == 0 && gb == 4, "PUT every block's vertices: generation 1 -> 4 (one per block): %llu",
              (unsigned long long)gb);
        rc = cvr_client_get_block_vertices(c, bid, 1, one, 60, NULL, &e);
        CHECK(rc == 0 && !memcmp(one, all + 3 * 60, sizeof one), "GET block 1's vertices: its part of the upload");
        for (int i = 0; i < 3 * 60; i++) one[i] = 9;
        rc = cvr_client_put_block_vertices(c, bid, 2, one, 60, &gb, &e);
        CHECK(rc == 0 && gb == 5, "PUT block 2's vertices: generation 5 (%s)", rc ? e.message : "");
        rc = cvr_client_get_vertices(c, bid, got, 180, NULL, &e);
        CHECK(rc == 0 && !memcmp(got, all, 3 * 120 * sizeof(float)) && got[3 * 120] == 9,
              "GET vertices: blocks 0-1 as uploaded, block 2 replaced");
        rc = cvr_client_put_block_vertices(c, bid, 3, one, 60, &gb, &e);
        CHECK(rc == CVR_ENOTFOUND && e.http_status == 404 && !strcmp(e.field, "block"),
              "PUT block 3 of 3: CVR_ENOTFOUND, field block \"%s\"", e.message);
        rc = cvr_client_put_block_vertices(c, bid, 1, one, 59, &gb, &e);
        CHECK(rc == CVR_ESIZE && e.http_status == 400, "PUT block 1 with 59 vertices: CVR_ESIZE \"%s\"", e.message);
        rc = cvr_client_put_vertices(c, bid, all, 120, &gb, &e);
        CHECK(rc == CVR_ESIZE && e.http_status == 400, "PUT 2 blocks' worth for 3: CVR_ESIZE \"%s\"", e.message);
        float rho[60];
        for (int i = 0; i < 60; i++) rho[i] = 2;
        rc = cvr_client_put_block_field(c, bid, 0, "brand_new", rho, 60, &gb, &e);
        CHECK(rc == CVR_ENOTFOUND && !strcmp(e.field, "name"), "a new field for one block: CVR_ENOTFOUND \"%s\"",
              e.message);
        rc = cvr_client_get_grid(c, bid, &info, &e);
        CHECK(rc == 0 && info.generation == 5, "the failed uploads changed nothing (generation %llu)",
              (unsigned long long)info.generation);

        /* shared memory: blocks 1 and 2 published together, block 0 mapped for the group word */
        cvr_shm_writer_t *bw[2] = { NULL, NULL }, *other = NULL;
        rc = cvr_shm_writer_attach_block(prefix, bid, 1, &bw[0], &e);
        rc = rc ? rc : cvr_shm_writer_attach_block(prefix, bid, 2, &bw[1], &e);
        int nbl = 0;
        CHECK(rc == 0 && cvr_shm_writer_block(bw[1], &nbl) == 2 && nbl == 3 && cvr_shm_writer_n_vertices(bw[0]) == 60,
              "attach blocks 1 and 2 (%s)", rc ? e.message : "");
        rc = cvr_shm_writer_attach_block(prefix, bid, 3, &other, &e);
        CHECK(rc == CVR_ENOTFOUND && !other, "attach block 3 of 3: CVR_ENOTFOUND \"%s\"", e.message);
        if (bw[0] && bw[1]) {
            float p1[3 * 60], p2[3 * 60];
            for (int i = 0; i < 3 * 60; i++) p1[i] = 1, p2[i] = 2;
            const float *parts[2] = { p1, p2 };
            uint64_t gens[2] = { 0, 0 };
            rc = cvr_shm_writer_publish_blocks(bw, 2, parts, gens, &e);
            CHECK(rc == 0 && gens[0] == 3 && gens[1] == 4, "publish blocks 1 and 2 together: block generations %llu %llu (%s)",
                  (unsigned long long)gens[0], (unsigned long long)gens[1], rc ? e.message : "");
            rc = cvr_client_get_grid(c, bid, &info, &e);
            CHECK(rc == 0 && info.generation == 7, "the daemon sees generation 7");
            rc = cvr_client_get_vertices(c, bid, got, 180, NULL, &e);
            CHECK(rc == 0 && got[3 * 60] == 1 && got[3 * 180 - 1] == 2 && !memcmp(got, all, 3 * 60 * sizeof(float)),
                  "both blocks published, block 0 untouched");
            p2[4] = NAN;
            rc = cvr_shm_writer_publish_blocks(bw, 2, parts, gens, &e);
            CHECK(rc == CVR_ENONFINITE && cvr_shm_writer_generation(bw[0]) == 3 && cvr_shm_writer_generation(bw[1]) == 4 &&
                      strstr(e.message, "block 2"), "a NaN in block 2: neither block published \"%s\"", e.message);
            cvr_shm_writer_t *same[2] = { bw[0], bw[0] };
            float *bk;
            rc = cvr_shm_writer_begin(bw[0], &bk, &e);
            rc = rc ? rc : cvr_shm_writer_commit_blocks(same, 2, NULL, &e);
            CHECK(rc == CVR_EINVAL && cvr_shm_writer_generation(bw[0]) == 3, "one block given twice: CVR_EINVAL \"%s\"",
                  e.message);
        }
        cvr_shm_writer_detach(bw[0]);
        cvr_shm_writer_detach(bw[1]);
        rc = cvr_client_delete_grid(c, bid, &e);
        CHECK(rc == 0, "DELETE the grid of blocks");
        rc = cvr_shm_writer_attach_block(prefix, bid, 2, &other, &e);
        CHECK(rc == CVR_ENOTFOUND, "and block 2's segment is gone");
    }

    /* ---- keep-alive, delete, server down ---- */
    long conns = cvr_client_connections(c);
    CHECK(conns == 1, "one TCP connection for all requests (keep-alive): %ld", conns);
    /* (after the keep-alive count: a timeout drops the connection) a request
     * longer than the client's timeout fails with CVR_EIO; the client works
     * again with the timeout restored */
    cvr_client_set_timeout(c, 1);
    cvr_render_params_init(&p);
    p.width = p.height = 2048;
    rc = cvr_client_render(c, id, &p, &r, &e);
    CHECK(rc == CVR_EIO && strstr(e.message, "timed out") && !r.png, "1 ms timeout: CVR_EIO \"%s\"", e.message);
    cvr_render_result_free(&r);
    cvr_client_set_timeout(c, 120000);
    p.width = p.height = 32;
    rc = cvr_client_render(c, id, &p, &r, &e);
    CHECK(rc == 0 && r.png, "timeout restored: render again (%s)", rc ? e.message : "");
    cvr_render_result_free(&r);
    rc = cvr_client_delete_grid(c, id, &e);
    CHECK(rc == 0, "DELETE grid");
    rc = cvr_client_get_grid(c, id, &info, &e);
    CHECK(rc == CVR_ENOTFOUND, "deleted grid is gone: \"%s\"", e.message);
    rc = cvr_shm_writer_attach(prefix, id, &w, &e);
    CHECK(rc == CVR_ENOTFOUND, "and so is its shared memory");
    cvr_client_destroy(c);
    c = NULL;

    rc = cvr_client_create(dead, NULL, &c, &e);
    rc = rc ? rc : cvr_client_health(c, &e);
    CHECK(rc == CVR_EIO && e.http_status == 0 && e.message[0], "server down: CVR_EIO \"%s\"", e.message);
    cvr_client_destroy(c);
    c = NULL;
    rc = cvr_client_create("ftp://x", NULL, &c, &e);
    CHECK(rc == CVR_EINVAL, "non-http URL refused: \"%s\"", e.message);

    printf("%d passed, %d failed\n", passed, failed);
    return failed ? 1 : 0;
}
