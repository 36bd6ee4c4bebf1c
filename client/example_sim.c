/* example_sim.c - the smallest simulator that streams into cvrd.
 *
 *   example_sim [--shm] SERVER_URL OUTDIR [FRAMES]
 *
 * Creates an empty grid "example-sim" (a curved slab of 33x17x9 vertices with
 * a "temperature" field), then each frame moves the vertices (a travelling
 * wave through the slab, the way a structural solver deforms its mesh),
 * publishes them (HTTP PUT, or in place through shared memory with --shm),
 * renders a 256x256 PNG with the new generation and saves it to OUTDIR.
 * The grid is deleted at the end.  Exit status 0 on success, 1 on error.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cvr_client.h"

enum { NI = 33, NJ = 17, NK = 9, N = NI * NJ * NK };

/* Vertex positions at time t: an annular slab, bent by a travelling wave. */
static void shape(double t, float *xyz)
{
    for (int k = 0; k < NK; k++)
        for (int j = 0; j < NJ; j++)
            for (int i = 0; i < NI; i++) {
                double u = (double)i / (NI - 1), v = (double)j / (NJ - 1), w = (double)k / (NK - 1);
                double ang = 2.2 * (u - 0.5), r = 1.0 + 0.35 * v;
                double wave = 0.18 * sin(6.0 * u - 2.0 * t) * u;
                float *p = xyz + 3 * (i + NI * (j + NJ * k));
                p[0] = (float)(r * sin(ang));
                p[1] = (float)(r * cos(ang) - 1.0 + wave);
                p[2] = (float)(0.6 * w + 0.1 * wave);
            }
}

static int die(const char *what, const cvr_client_error_t *e)
{
    fprintf(stderr, "example_sim: %s: %s%s%s\n", what, e->message,
            e->http_status ? " " : "", e->http_status ? e->name : "");
    return 1;
}

int main(int argc, char **argv)
{
    int use_shm = argc > 1 && !strcmp(argv[1], "--shm");
    if (argc - use_shm < 3) {
        fprintf(stderr, "usage: example_sim [--shm] SERVER_URL OUTDIR [FRAMES]\n");
        return 2;
    }
    const char *url = argv[1 + use_shm], *outdir = argv[2 + use_shm];
    int frames = argc - use_shm > 3 ? atoi(argv[3 + use_shm]) : 8;
    const char *id = "example-sim";
    cvr_client_t *c = NULL;
    cvr_shm_writer_t *w = NULL;
    cvr_client_error_t e;
    int rc = 1;
    static float xyz[3 * N], temp[N];

    if (cvr_client_create(url, getenv("CVR_TOKEN"), &c, &e)) return die("connect", &e);

    /* 1. An empty grid of the right size (reuse it if a previous run left it). */
    const int32_t dims[3] = { NI, NJ, NK };
    const char *fields[] = { "temperature" };
    if (cvr_client_create_empty(c, id, dims, 1, fields, NULL, &e) && e.code != CVR_EEXIST) {
        die("create grid", &e);
        goto out;
    }
    /* 2. Initial state: positions and a field (hot at one end, cool at the other). */
    shape(0, xyz);
    for (int n = 0; n < N; n++) temp[n] = 300.0f + 400.0f * (float)((n % NI) / (double)(NI - 1));
    if (cvr_client_put_vertices(c, id, xyz, N, NULL, &e) ||
        cvr_client_put_field(c, id, "temperature", temp, N, NULL, &e)) {
        die("upload", &e);
        goto out;
    }
    /* 3. Co-located? Map the grid's shared memory once (the daemon names the
     *    segment in the grid's "shm"), then publish without HTTP. */
    cvr_grid_info_t info;
    if (use_shm && (cvr_client_get_grid(c, id, &info, &e) ||
                    (info.shm[0] ? cvr_shm_writer_attach_name(info.shm, &w, &e)
                                 : cvr_shm_writer_attach(NULL, id, &w, &e)))) {
        die("attach shared memory", &e);
        goto out;
    }
    cvr_render_params_t p;
    cvr_render_params_init(&p);
    p.width = p.height = 256;
    p.camera = CVR_CAMERA_ORBIT;
    p.azimuth = 30, p.elevation = 25;
    p.preset = "Inferno (matplotlib)";

    /* 4. The time loop: deform, publish, render, save. */
    for (int f = 1; f <= frames; f++) {
        uint64_t gen;
        shape(0.4 * f, xyz);
        int err = w ? cvr_shm_writer_publish(w, xyz, &gen, &e)
                    : cvr_client_put_vertices(c, id, xyz, N, &gen, &e);
        if (err) {
            die("publish vertices", &e);
            goto out;
        }
        cvr_render_result_t img = { 0 };
        if (cvr_client_render(c, id, &p, &img, &e)) {
            die("render", &e);
            goto out;
        }
        char path[1024];
        snprintf(path, sizeof path, "%s/sim-%03d.png", outdir, f);
        FILE *fp = fopen(path, "wb");
        int ok = fp && fwrite(img.png, 1, img.png_size, fp) == img.png_size;
        if (fp && fclose(fp)) ok = 0;
        printf("frame %d: generation %llu (pushed %llu), render %.1f ms, %s\n", f,
               (unsigned long long)img.generation, (unsigned long long)gen, img.render_ms, path);
        cvr_render_result_free(&img);
        if (!ok) {
            fprintf(stderr, "example_sim: cannot write %s\n", path);
            goto out;
        }
    }
    rc = 0;
out:
    cvr_shm_writer_detach(w);
    if (cvr_client_delete_grid(c, id, &e) && !rc) rc = die("delete grid", &e);
    cvr_client_destroy(c);
    return rc;
}
