/* cvr.c - the `cvr` command: libcvrclient from the shell.
 *
 *   cvr [--server URL] [--token-file F] COMMAND [options]
 *   grids [ID] | load ID --plot3d XYZ [--q Q] | render ID -o OUT.png ... |
 *   delete ID | stream ID --frames N [--fps F] [--shm] [--out DIR]
 *
 * Exit status: 0 success, 1 a failed request (one line on stderr naming the
 * command, the server's error code, HTTP status and message), 2 bad arguments.
 * The global options may also follow the command name.
 */
#include <errno.h>
#include <getopt.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>

#include "cvr_client.h"
#include "cvr_clock.h"
#include "cvr_file.h"
#include "sim.h"

typedef struct globals {
    const char *server;
    const char *token_file;
} globals_t;

enum { OPT_SERVER = 1000, OPT_TOKEN_FILE, OPT_HELP };

#define GLOBAL_LONGOPTS                                             \
    { "server", required_argument, NULL, OPT_SERVER },              \
    { "token-file", required_argument, NULL, OPT_TOKEN_FILE },      \
    { "help", no_argument, NULL, 'h' }

static const char *prog_cmd = "cvr";

static int usage_error(const char *fmt, ...) __attribute__((format(printf, 1, 2)));
static int usage_error(const char *fmt, ...)
{
    va_list ap;
    fprintf(stderr, "%s: ", prog_cmd);
    va_start(ap, fmt);
    vfprintf(stderr, fmt, ap);
    va_end(ap);
    fprintf(stderr, " (try '%s --help')\n", prog_cmd);
    return 2;
}

static int fail(const char *what, const cvr_client_error_t *e)
{
    const int fld = e->field[0] != 0;
    if (e->http_status)
        fprintf(stderr, "%s: %s: %s (HTTP %d): %s%s%s%s\n", prog_cmd, what, e->name, e->http_status,
                e->message, fld ? " [field " : "", e->field, fld ? "]" : "");
    else
        fprintf(stderr, "%s: %s: %s\n", prog_cmd, what, e->message);
    return 1;
}

/* getopt's '?' (unknown option) or ':' (missing value), as one line. */
static int bad_opt(char **argv, int c)
{
    const char *arg = optind > 0 ? argv[optind - 1] : "?";
    if (c == ':') return usage_error("option '%s' needs a value", arg);
    if (optopt) return usage_error("unknown option '-%c'", optopt);
    return usage_error("unknown option '%s'", arg);
}

static int global_opt(globals_t *g, int c)
{
    if (c == OPT_SERVER) g->server = optarg;
    else if (c == OPT_TOKEN_FILE) g->token_file = optarg;
    else return 0;
    return 1;
}

/* Read the first line of the token file. */
static int read_token(const char *path, char *out, size_t cap)
{
    FILE *f = fopen(path, "r");
    if (!f) {
        fprintf(stderr, "%s: token file %s: %s\n", prog_cmd, path, strerror(errno));
        return 1;
    }
    if (!fgets(out, (int)cap, f)) out[0] = 0;
    fclose(f);
    out[strcspn(out, "\r\n")] = 0;
    if (!out[0]) {
        fprintf(stderr, "%s: token file %s is empty\n", prog_cmd, path);
        return 1;
    }
    return 0;
}

static int connect_client(const globals_t *g, cvr_client_t **c)
{
    char token[4096] = "";
    if (g->token_file && read_token(g->token_file, token, sizeof token)) return 1;
    cvr_client_error_t e;
    if (cvr_client_create(g->server, token[0] ? token : NULL, c, &e)) return fail("connect", &e);
    cvr_client_set_retries(*c, 3);   /* ride out a briefly full render queue */
    return 0;
}

static int parse_double(const char *s, double *out, const char *opt)
{
    char *end;
    errno = 0;
    double v = strtod(s, &end);
    if (end == s || *end || errno || !isfinite(v)) return usage_error("%s: '%s' is not a number", opt, s);
    *out = v;
    return 0;
}

static int parse_int(const char *s, long lo, long hi, long *out, const char *opt)
{
    char *end;
    errno = 0;
    long v = strtol(s, &end, 10);
    if (end == s || *end || errno || v < lo || v > hi)
        return usage_error("%s: '%s' is not an integer in [%ld, %ld]", opt, s, lo, hi);
    *out = v;
    return 0;
}

/* A request or TF file, whole; NULL after a one-line message.  No file
 * larger than any daemon's request body (--max-body) is worth sending. */
static char *read_file(const char *path, size_t *len)
{
    char *buf;
    size_t n;
    cvr_err_t e;
    if (cvr_file_read(path, CVR_MAX_BODY_HARD, &buf, &n, &e)) {
        fprintf(stderr, "%s: %s\n", prog_cmd, e.msg);
        return NULL;
    }
    if (len) *len = n;
    return buf;
}

static int write_file(const char *path, const void *data, size_t len)
{
    FILE *f = fopen(path, "wb");
    if (!f || fwrite(data, 1, len, f) != len || fclose(f)) {
        fprintf(stderr, "%s: cannot write %s: %s\n", prog_cmd, path, strerror(errno));
        if (f) fclose(f);
        return 1;
    }
    return 0;
}

/* ---- render options, shared by render and stream ---------------------- */

typedef struct render_opts {
    cvr_render_params_t p;
    int have_az, have_el, have_zoom;
    char *tf_json;          /* owned */
    const char *request;    /* --request FILE: raw JSON body */
} render_opts_t;

enum { OPT_FIELD = 2000, OPT_SIZE, OPT_AZ, OPT_EL, OPT_ZOOM, OPT_PRESET, OPT_TF, OPT_RANGE,
       OPT_UNIT, OPT_REQUEST, OPT_FRAMES, OPT_FPS, OPT_SHM, OPT_SHM_PREFIX, OPT_OUT, OPT_PLOT3D,
       OPT_Q, OPT_KEEP, OPT_VERBOSE, OPT_PERIOD, OPT_INLINE, OPT_BLOCK };

#define RENDER_LONGOPTS                                                 \
    { "field", required_argument, NULL, OPT_FIELD },                    \
    { "size", required_argument, NULL, OPT_SIZE },                      \
    { "azimuth", required_argument, NULL, OPT_AZ },                     \
    { "elevation", required_argument, NULL, OPT_EL },                   \
    { "zoom", required_argument, NULL, OPT_ZOOM },                      \
    { "preset", required_argument, NULL, OPT_PRESET },                  \
    { "tf", required_argument, NULL, OPT_TF },                          \
    { "range", required_argument, NULL, OPT_RANGE },                    \
    { "unit-distance", required_argument, NULL, OPT_UNIT }

#define STR_(x) #x
#define STR(x)  STR_(x)
#define RENDER_HELP                                                                       \
    "  --field F            field to render (default: the grid's first)\n"                \
    "  --size WxH           image size, each side 1.." STR(CVR_MAX_IMAGE_SIDE)              \
    " (default: the daemon's, 512x512)\n"                                                 \
    "  --azimuth A, --elevation E, --zoom Z\n"                                            \
    "                       orbit the daemon's default camera: degrees, degrees, a\n"     \
    "                       factor > 0 (default: 0, 0, 1)\n"                              \
    "  --preset P           colour preset, a name of GET /v1/presets (default: the\n"     \
    "                       daemon's, 'Cool to Warm')\n"                                  \
    "  --tf FILE.json       transfer function object (PROTOCOL §3), or a ParaView\n"       \
    "                       preset file (object or array with RGBPoints)\n"               \
    "  --range LO,HI        map the transfer function onto [LO, HI] (default: the\n"      \
    "                       field's range)\n"                                             \
    "  --unit-distance U    opacity unit distance in world units (default 1)\n"

/* What every subcommand's help ends with. */
#define GLOBAL_HELP                                                                       \
    "  --server URL         the daemon (default $CVR_SERVER, else " CVR_CLIENT_DEFAULT_URL ")\n" \
    "  --token-file F       send 'Authorization: Bearer TOKEN', TOKEN = F's first line\n" \
    "  -h, --help           this text\n"
#define EXIT_HELP                                                                         \
    "\nExit status:\n"                                                                    \
    "  0  success\n"                                                                       \
    "  1  the request failed: one line naming the command, the daemon's error code,\n"    \
    "     HTTP status and message (or why the daemon could not be reached)\n"            \
    "  2  bad command line\n"

/* A --tf file: a transfer_function object as is; a ParaView preset (object
 * with RGBPoints, or the exported array of them) becomes {"preset": {...}}. */
static int load_tf(const char *path, char **out)
{
    char *text = read_file(path, NULL);
    if (!text) return 1;
    const char *t = text;
    while (*t == ' ' || *t == '\n' || *t == '\t' || *t == '\r') t++;
    int preset = strstr(text, "\"RGBPoints\"") && !strstr(text, "\"rgb_points\"") &&
                 !strstr(text, "\"preset\"");
    if (*t == '[' || preset) {
        const char *obj = t;
        size_t n = strlen(obj);
        if (*t == '[') {   /* strip the outer array of a ParaView export: keep the first element */
            obj = t + 1;
            const char *end = strrchr(t, ']');
            n = end ? (size_t)(end - obj) : strlen(obj);
        }
        size_t cap = n + 32;
        *out = malloc(cap);
        if (*out) snprintf(*out, cap, "{\"preset\": %.*s}", (int)n, obj);
        free(text);
        if (!*out) return 1;
        /* a multi-preset array leaves "{...},{...}": the server reports it */
        return 0;
    }
    *out = text;
    return 0;
}

/* Returns 1 if c was a render option (consumed), 0 if not, -1 on a bad value. */
static int render_opt(render_opts_t *r, int c)
{
    long w = 0, h = 0;
    char *x;
    switch (c) {
    case OPT_FIELD: r->p.field = optarg; return 1;
    case OPT_SIZE:
        x = strchr(optarg, 'x');
        if (!x) { usage_error("--size: '%s' is not WxH", optarg); return -1; }
        *x = 0;
        if (parse_int(optarg, 1, CVR_MAX_IMAGE_SIDE, &w, "--size width") ||
            parse_int(x + 1, 1, CVR_MAX_IMAGE_SIDE, &h, "--size height"))
            return -1;
        r->p.width = (int)w, r->p.height = (int)h;
        return 1;
    case OPT_AZ: r->have_az = 1; return parse_double(optarg, &r->p.azimuth, "--azimuth") ? -1 : 1;
    case OPT_EL: r->have_el = 1; return parse_double(optarg, &r->p.elevation, "--elevation") ? -1 : 1;
    case OPT_ZOOM:
        r->have_zoom = 1;
        if (parse_double(optarg, &r->p.zoom, "--zoom")) return -1;
        if (!(r->p.zoom > 0)) { usage_error("--zoom must be > 0"); return -1; }
        return 1;
    case OPT_PRESET: r->p.preset = optarg; return 1;
    case OPT_TF:
        free(r->tf_json);
        r->tf_json = NULL;
        if (load_tf(optarg, &r->tf_json)) return -1;
        r->p.tf_json = r->tf_json;
        return 1;
    case OPT_RANGE:
        x = strchr(optarg, ',');
        if (!x) { usage_error("--range: '%s' is not LO,HI", optarg); return -1; }
        *x = 0;
        if (parse_double(optarg, &r->p.range[0], "--range") || parse_double(x + 1, &r->p.range[1], "--range"))
            return -1;
        r->p.has_range = 1;
        return 1;
    case OPT_UNIT:
        if (parse_double(optarg, &r->p.unit_distance, "--unit-distance")) return -1;
        if (!(r->p.unit_distance > 0)) { usage_error("--unit-distance must be > 0"); return -1; }
        return 1;
    }
    return 0;
}

static void render_opts_finish(render_opts_t *r)
{
    if (r->have_az || r->have_el || r->have_zoom) r->p.camera = CVR_CAMERA_ORBIT;
    if (!r->have_zoom) r->p.zoom = 0;
}

/* ---- cvr grids -------------------------------------------------------- */

/* One line per grid; verbose: bounds, shared memory, field ranges, and the
 * blocks (blocks: NULL to leave them out). */
static void print_grid(const cvr_grid_info_t *g, int verbose, const cvr_block_info_t *blocks, int nblocks)
{
    char dims[48];
    if (g->nblocks > 1) snprintf(dims, sizeof dims, "%d blocks", g->nblocks);
    else snprintf(dims, sizeof dims, "%dx%dx%d", g->dims[0], g->dims[1], g->dims[2]);
    printf("%-20s %-14s gen %-6llu %10lld bytes  ", g->id, dims, (unsigned long long)g->generation,
           (long long)g->bytes);
    for (int f = 0; f < g->nfields; f++) printf("%s%s", f ? "," : "", g->fields[f]);
    printf("\n");
    if (!verbose) return;
    printf("  bounds x [%g, %g] y [%g, %g] z [%g, %g]\n", g->bounds[0], g->bounds[1], g->bounds[2],
           g->bounds[3], g->bounds[4], g->bounds[5]);
    if (g->shm[0]) printf("  shared memory %s\n", g->shm);
    for (int f = 0; f < g->nfields; f++)
        printf("  %-20s [%g, %g]\n", g->fields[f], g->field_ranges[f][0], g->field_ranges[f][1]);
    for (int b = 0; blocks && nblocks > 1 && b < nblocks; b++)
        printf("  block %-3d %dx%dx%d, %lld vertices, gen %llu, bounds x [%g, %g] y [%g, %g] z [%g, %g], %s\n", b,
               blocks[b].dims[0], blocks[b].dims[1], blocks[b].dims[2], (long long)blocks[b].n_vertices,
               (unsigned long long)blocks[b].generation, blocks[b].bounds[0], blocks[b].bounds[1],
               blocks[b].bounds[2], blocks[b].bounds[3], blocks[b].bounds[4], blocks[b].bounds[5], blocks[b].shm);
}

static int cmd_grids(globals_t *g, int argc, char **argv)
{
    static const struct option lo[] = { GLOBAL_LONGOPTS, { 0 } };
    int c;
    while ((c = getopt_long(argc, argv, ":h", lo, NULL)) != -1) {
        if (global_opt(g, c)) continue;
        if (c == 'h') {
            printf("usage: cvr grids [ID] [--server URL] [--token-file F]\n"
                   "\n"
                   "List the daemon's grids, one line each: id, dims (or the number of blocks),\n"
                   "generation, shared memory bytes, fields.  With ID, show that grid with its\n"
                   "bounds, its shared-memory segment, its field ranges and, for a grid of\n"
                   "several blocks, every block (dims, vertices, generation, bounds, segment).\n"
                   "\n"
                   "Options:\n" GLOBAL_HELP EXIT_HELP
                   "\nExample:\n"
                   "  cvr grids bluntfin\n");
            return 0;
        }
        return bad_opt(argv, c);
    }
    if (argc - optind > 1) return usage_error("expected at most one grid id");
    cvr_client_t *cl;
    if (connect_client(g, &cl)) return 1;
    cvr_client_error_t e;
    int rc = 0;
    if (optind < argc) {
        cvr_grid_info_t info;
        cvr_block_info_t *blocks = NULL;
        int nb = 0;
        if (cvr_client_get_grid(cl, argv[optind], &info, &e) ||
            cvr_client_get_blocks(cl, argv[optind], &blocks, &nb, &e))
            rc = fail(argv[optind], &e);
        else print_grid(&info, 1, blocks, nb);
        free(blocks);
    } else {
        cvr_grid_info_t *v;
        int n;
        if (cvr_client_list_grids(cl, &v, &n, &e)) rc = fail("list grids", &e);
        else {
            for (int i = 0; i < n; i++) print_grid(&v[i], 0, NULL, 0);
            free(v);
        }
    }
    cvr_client_destroy(cl);
    return rc;
}

/* ---- cvr load --------------------------------------------------------- */

static int cmd_load(globals_t *g, int argc, char **argv)
{
    static const struct option lo[] = { GLOBAL_LONGOPTS, { "plot3d", required_argument, NULL, OPT_PLOT3D },
                                        { "q", required_argument, NULL, OPT_Q },
                                        { "block", required_argument, NULL, OPT_BLOCK }, { 0 } };
    const char *xyz = NULL, *q = NULL;
    long block = -1;
    int c;
    while ((c = getopt_long(argc, argv, ":h", lo, NULL)) != -1) {
        if (global_opt(g, c)) continue;
        if (c == OPT_PLOT3D) xyz = optarg;
        else if (c == OPT_Q) q = optarg;
        else if (c == OPT_BLOCK) {
            if (parse_int(optarg, 0, CVR_PLOT3D_MAX_BLOCKS - 1, &block, "--block")) return 2;
        } else if (c == 'h') {
            printf("usage: cvr load ID --plot3d XYZ [--q Q] [--block K] [--server URL] [--token-file F]\n"
                   "\n"
                   "Load a PLOT3D grid (and the fields of its Q file) into the daemon as grid\n"
                   "ID (1..%d characters of [A-Za-z0-9_.-]).  A multi-block file loads as one\n"
                   "grid of all its blocks (at most %d), rendered as one volume.  The daemon\n"
                   "reads the files: paths are relative to its --data-dir and may not leave it.\n"
                   "\n"
                   "Options:\n"
                   "  --plot3d XYZ         the grid file (required)\n"
                   "  --q Q                the solution file (default: none, a grid without fields)\n"
                   "  --block K            only block K of a multi-block file, 0..%d (default:\n"
                   "                       every block)\n"
                   GLOBAL_HELP EXIT_HELP
                   "\nExample:\n"
                   "  cvr load bluntfin --plot3d bluntfin/bluntfinxyz.bin --q bluntfin/bluntfinq.bin\n",
                   CVR_ID_MAX, CVR_MAX_BLOCKS, CVR_PLOT3D_MAX_BLOCKS - 1);
            return 0;
        } else return bad_opt(argv, c);
    }
    if (argc - optind != 1) return usage_error("expected one grid id");
    if (!xyz) return usage_error("--plot3d XYZ is required");
    cvr_client_t *cl;
    if (connect_client(g, &cl)) return 1;
    cvr_client_error_t e;
    cvr_grid_info_t info;
    int rc = 0;
    char what[128];
    snprintf(what, sizeof what, "load %s", argv[optind]);
    rc = block < 0 ? cvr_client_load_plot3d(cl, argv[optind], xyz, q, &info, &e)
                   : cvr_client_load_plot3d_block(cl, argv[optind], xyz, q, (int)block, &info, &e);
    if (rc) rc = fail(what, &e);
    else print_grid(&info, 0, NULL, 0);
    cvr_client_destroy(cl);
    return rc;
}

/* ---- cvr delete ------------------------------------------------------- */

static int cmd_delete(globals_t *g, int argc, char **argv)
{
    static const struct option lo[] = { GLOBAL_LONGOPTS, { 0 } };
    int c;
    while ((c = getopt_long(argc, argv, ":h", lo, NULL)) != -1) {
        if (global_opt(g, c)) continue;
        if (c == 'h') {
            printf("usage: cvr delete ID [--server URL] [--token-file F]\n"
                   "\n"
                   "Remove grid ID from the daemon and unlink its shared-memory segment\n"
                   "(renders in progress finish on their own mapping).\n"
                   "\n"
                   "Options:\n" GLOBAL_HELP EXIT_HELP
                   "\nExample:\n"
                   "  cvr delete bluntfin\n");
            return 0;
        }
        return bad_opt(argv, c);
    }
    if (argc - optind != 1) return usage_error("expected one grid id");
    cvr_client_t *cl;
    if (connect_client(g, &cl)) return 1;
    cvr_client_error_t e;
    int rc = 0;
    char what[128];
    snprintf(what, sizeof what, "delete %s", argv[optind]);
    if (cvr_client_delete_grid(cl, argv[optind], &e)) rc = fail(what, &e);
    else printf("deleted %s\n", argv[optind]);
    cvr_client_destroy(cl);
    return rc;
}

/* ---- cvr render ------------------------------------------------------- */

static void print_timing(const char *out, const cvr_render_result_t *r)
{
    printf("%s: %zu bytes, generation %llu, render %.2f ms (entry %.2f, traversal %.2f, "
           "composite %.2f), encode %.2f ms, round trip %.2f ms\n",
           out, r->png_size, (unsigned long long)r->generation, r->render_ms, r->entry_ms,
           r->traversal_ms, r->composite_ms, r->encode_ms, r->round_trip_ms);
}

static int cmd_render(globals_t *g, int argc, char **argv)
{
    static const struct option lo[] = { GLOBAL_LONGOPTS, RENDER_LONGOPTS,
                                        { "output", required_argument, NULL, 'o' },
                                        { "request", required_argument, NULL, OPT_REQUEST }, { 0 } };
    render_opts_t r = { 0 };
    cvr_render_params_init(&r.p);
    const char *out = NULL;
    int c, rc = 0;
    while ((c = getopt_long(argc, argv, ":ho:", lo, NULL)) != -1) {
        if (global_opt(g, c)) continue;
        int k = render_opt(&r, c);
        if (k < 0) { rc = 2; goto done; }
        if (k) continue;
        if (c == 'o') out = optarg;
        else if (c == OPT_REQUEST) r.request = optarg;
        else if (c == 'h') {
            printf("usage: cvr render ID -o OUT.png [OPTIONS]\n"
                   "\n"
                   "Render grid ID on the daemon and write the PNG; print its size, the\n"
                   "generation rendered and the phase times (the daemon's X-Cvr-Time-*\n"
                   "headers) and the round trip.\n"
                   "\n"
                   "Options:\n"
                   "  -o, --output FILE    the PNG to write (required)\n" RENDER_HELP
                   "  --request FILE.json  send this render request body as is (PROTOCOL §5,\n"
                   "                       without \"grid\"); the other render options are then\n"
                   "                       ignored (default: a body built from the options)\n"
                   GLOBAL_HELP EXIT_HELP
                   "\nExample:\n"
                   "  cvr render bluntfin -o fin.png --field density --size 800x600 --azimuth 30\n");
            goto done;
        } else { rc = bad_opt(argv, c); goto done; }
    }
    if (argc - optind != 1) { rc = usage_error("expected one grid id"); goto done; }
    if (!out) { rc = usage_error("-o OUT.png is required"); goto done; }
    render_opts_finish(&r);
    cvr_client_t *cl;
    if (connect_client(g, &cl)) { rc = 1; goto done; }
    cvr_client_error_t e;
    cvr_render_result_t res = { 0 };
    char what[128];
    snprintf(what, sizeof what, "render %s", argv[optind]);
    if (r.request) {
        size_t len;
        char *body = read_file(r.request, &len);
        if (!body) rc = 1;
        else if (cvr_client_render_json(cl, argv[optind], body, len, &res, &e)) rc = fail(what, &e);
        free(body);
    } else if (cvr_client_render(cl, argv[optind], &r.p, &res, &e)) {
        rc = fail(what, &e);
    }
    if (!rc && !(rc = write_file(out, res.png, res.png_size))) print_timing(out, &res);
    cvr_render_result_free(&res);
    cvr_client_destroy(cl);
done:
    free(r.tf_json);
    return rc;
}

/* ---- cvr stream ------------------------------------------------------- */

static int cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return x < y ? -1 : x > y;
}

static double percentile(const double *sorted, int n, double p)
{   /* nearest rank */
    if (n == 0) return 0;
    int k = (int)ceil(p / 100.0 * n);
    if (k < 1) k = 1;
    if (k > n) k = n;
    return sorted[k - 1];
}

static void sleep_ms(double ms)
{
    if (ms <= 0) return;
    struct timespec ts = { (time_t)(ms / 1000), (long)(fmod(ms, 1000.0) * 1e6) };
    nanosleep(&ts, NULL);
}

static int cmd_stream(globals_t *g, int argc, char **argv)
{
    static const struct option lo[] = { GLOBAL_LONGOPTS, RENDER_LONGOPTS,
                                        { "frames", required_argument, NULL, OPT_FRAMES },
                                        { "fps", required_argument, NULL, OPT_FPS },
                                        { "shm", no_argument, NULL, OPT_SHM },
                                        { "shm-prefix", required_argument, NULL, OPT_SHM_PREFIX },
                                        { "out", required_argument, NULL, OPT_OUT },
                                        { "period", required_argument, NULL, OPT_PERIOD },
                                        { "keep", no_argument, NULL, OPT_KEEP },
                                        { "inline", no_argument, NULL, OPT_INLINE },
                                        { "verbose", no_argument, NULL, 'v' }, { 0 } };
    render_opts_t r = { 0 };
    cvr_render_params_init(&r.p);
    long frames = -1, period = 48;
    double fps = 0;
    int use_shm = 0, use_inline = 0, keep = 0, verbose = 0, c, rc = 0;
    const char *shm_prefix = NULL, *outdir = NULL;
    while ((c = getopt_long(argc, argv, ":hv", lo, NULL)) != -1) {
        if (global_opt(g, c)) continue;
        int k = render_opt(&r, c);
        if (k < 0) { rc = 2; goto done; }
        if (k) continue;
        switch (c) {
        case OPT_FRAMES: if (parse_int(optarg, 1, 1000000, &frames, "--frames")) { rc = 2; goto done; } break;
        case OPT_FPS:
            if (parse_double(optarg, &fps, "--fps")) { rc = 2; goto done; }
            if (!(fps > 0)) { rc = usage_error("--fps must be > 0"); goto done; }
            break;
        case OPT_PERIOD: if (parse_int(optarg, 2, 1000000, &period, "--period")) { rc = 2; goto done; } break;
        case OPT_SHM: use_shm = 1; break;
        case OPT_SHM_PREFIX: shm_prefix = optarg; break;
        case OPT_OUT: outdir = optarg; break;
        case OPT_KEEP: keep = 1; break;
        case OPT_INLINE: use_inline = 1; break;
        case 'v': verbose = 1; break;
        case 'h':
            printf("usage: cvr stream ID --frames N [--fps F] [--shm | --inline] [--out DIR] [OPTIONS]\n"
                   "\n"
                   "Toy simulation: bend and twist grid ID about its bounding box, frame by\n"
                   "frame; push each frame's vertices (HTTP PUT, or shared memory with --shm),\n"
                   "render it, and report frames per second and latency percentiles\n"
                   "(latency = push + render round trip).  The grid's shape at the start is\n"
                   "the rest shape; it is put back at the end unless --keep.  A grid of\n"
                   "several blocks is bent as one: each frame gives every block its part,\n"
                   "published together (no render sees some blocks of a frame and not others).\n"
                   "\n"
                   "Options:\n"
                   "  --frames N           number of frames (required)\n"
                   "  --fps F              pace the frames at F per second (default: flat out)\n"
                   "  --shm                publish through the grid's shared-memory segments\n"
                   "                       (one per block; default: a binary PUT per frame)\n"
                   "  --inline             send the vertices with the render request (multipart: one\n"
                   "                       round trip per frame) instead of a binary PUT\n"
                   "  --shm-prefix P       the daemon's --shm-prefix (default: the segment the\n"
                   "                       daemon names for the grid, else $CVR_SHM_PREFIX or /cvrd-)\n"
                   "  --out DIR            write frame-NNNN.png into DIR, created if missing\n"
                   "                       (default: the PNGs are not kept)\n"
                   "  --period N           frames per deformation cycle (default 48)\n"
                   "  --keep               leave the last frame's shape on the grid\n"
                   "  -v, --verbose        one line per frame (generation, push, render times)\n"
                   RENDER_HELP GLOBAL_HELP EXIT_HELP
                   "\nExample:\n"
                   "  cvr stream bluntfin --frames 600 --fps 10 --shm --keep\n");
            goto done;
        default: rc = bad_opt(argv, c); goto done;
        }
    }
    if (argc - optind != 1) { rc = usage_error("expected one grid id"); goto done; }
    if (frames < 0) { rc = usage_error("--frames N is required"); goto done; }
    if (use_shm && use_inline) { rc = usage_error("--shm and --inline exclude each other"); goto done; }
    render_opts_finish(&r);
    if (outdir && mkdir(outdir, 0777) && errno != EEXIST) {
        fprintf(stderr, "%s: cannot create %s: %s\n", prog_cmd, outdir, strerror(errno));
        rc = 1;
        goto done;
    }
    const char *id = argv[optind];
    cvr_client_t *cl = NULL;
    cvr_shm_writer_t *ws[CVR_MAX_BLOCKS] = { 0 }, *w = NULL;   /* w: block 0's, the shm flag */
    const float *parts[CVR_MAX_BLOCKS];                           /* each block's part of a frame */
    uint64_t bgen[CVR_MAX_BLOCKS];
    cvr_block_info_t *blocks = NULL;
    int nb = 0;
    float *rest = NULL, *cur = NULL;
    double *lat = NULL;
    cvr_client_error_t e;
    cvr_grid_info_t info;
    char what[160];
    if (connect_client(g, &cl)) { rc = 1; goto done; }
    snprintf(what, sizeof what, "stream %s", id);
    if (cvr_client_get_grid(cl, id, &info, &e)) { rc = fail(what, &e); goto out; }
    int64_t n = info.n_vertices;
    rest = malloc((size_t)n * 12);
    cur = malloc((size_t)n * 12);
    lat = malloc((size_t)frames * sizeof *lat);
    if (!rest || !cur || !lat) {
        fprintf(stderr, "%s: %s: out of memory for %lld vertices\n", prog_cmd, what, (long long)n);
        rc = 1;
        goto out;
    }
    if (use_shm) {
        /* One segment per block; a frame's blocks are published together.
         * The daemon names the segments in GRID "blocks"; --shm-prefix
         * overrides. */
        if (cvr_client_get_blocks(cl, id, &blocks, &nb, &e)) { rc = fail(what, &e); goto out; }
        int64_t at = 0;
        for (int b = 0; b < nb; b++) {
            int arc = !shm_prefix && blocks[b].shm[0] ? cvr_shm_writer_attach_name(blocks[b].shm, &ws[b], &e)
                                                      : cvr_shm_writer_attach_block(shm_prefix, id, b, &ws[b], &e);
            if (arc) { rc = fail(what, &e); goto out; }
            const int64_t nv = cvr_shm_writer_n_vertices(ws[b]);
            if (nv != blocks[b].n_vertices || at + nv > n) {
                fprintf(stderr, "%s: %s: shared memory of block %d holds %lld vertices, the daemon says %lld\n",
                        prog_cmd, what, b, (long long)nv, (long long)blocks[b].n_vertices);
                rc = 1;
                goto out;
            }
            if (cvr_shm_writer_read_vertices(ws[b], rest + 3 * at, &e)) { rc = fail(what, &e); goto out; }
            at += nv;
        }
        w = ws[0];
    } else if (cvr_client_get_vertices(cl, id, rest, n, NULL, &e)) {
        rc = fail(what, &e);
        goto out;
    }
    cvr_sim_t sim;
    cvr_sim_init(&sim, rest, n);
    sim.period = (int)period;
    uint64_t first_gen = 0, last_gen = 0;
    double t_start = cvr_now_ms();
    for (long f = 0; f < frames; f++) {
        if (fps > 0) sleep_ms(t_start + f * 1000.0 / fps - cvr_now_ms());
        double t0 = cvr_now_ms();
        uint64_t gen = 0;
        int err_rc;
        if (w && nb == 1) {
            float *back;
            err_rc = cvr_shm_writer_begin(w, &back, &e);
            if (!err_rc) {
                cvr_sim_frame(&sim, (int)f, back);   /* straight into the back buffer */
                err_rc = cvr_shm_writer_commit(w, &gen, &e);
            }
        } else if (w) {   /* every block's part of the frame into its own segment, published together */
            cvr_sim_frame(&sim, (int)f, cur);
            for (int b = 0, at = 0; b < nb; at += (int)cvr_shm_writer_n_vertices(ws[b]), b++) parts[b] = cur + 3 * (int64_t)at;
            err_rc = cvr_shm_writer_publish_blocks(ws, nb, parts, bgen, &e);
            gen = 1;   /* the grid's generation: 1 + the sum of (block generation - 1) */
            for (int b = 0; b < nb && !err_rc; b++) gen += bgen[b] - 1;
        } else if (use_inline) {   /* deformation travels with the render request */
            cvr_sim_frame(&sim, (int)f, cur);
            r.p.vertices = cur;
            r.p.n_vertices = n;
            err_rc = 0;
        } else {
            cvr_sim_frame(&sim, (int)f, cur);
            err_rc = cvr_client_put_vertices(cl, id, cur, n, &gen, &e);
        }
        if (err_rc) { rc = fail(what, &e); goto out; }
        double t1 = cvr_now_ms();
        cvr_render_result_t res = { 0 };
        if (cvr_client_render(cl, id, &r.p, &res, &e)) { rc = fail(what, &e); goto out; }
        double t2 = cvr_now_ms();
        r.p.vertices = NULL;
        if (use_inline && res.generation <= last_gen && f > 0) {
            fprintf(stderr, "%s: %s: frame %ld with inline vertices did not create a new generation\n",
                    prog_cmd, what, f);
            cvr_render_result_free(&res);
            rc = 1;
            goto out;
        }
        lat[f] = t2 - t0;
        if (res.generation < gen) {
            fprintf(stderr, "%s: %s: frame %ld rendered generation %llu, older than the pushed %llu\n",
                    prog_cmd, what, f, (unsigned long long)res.generation, (unsigned long long)gen);
            cvr_render_result_free(&res);
            rc = 1;
            goto out;
        }
        if (f == 0) first_gen = res.generation;
        last_gen = res.generation;
        if (verbose)
            printf("frame %ld generation %llu push %.2f ms render %.2f ms (server %.2f ms) %zu bytes\n",
                   f, (unsigned long long)res.generation, t1 - t0, t2 - t1, res.render_ms, res.png_size);
        if (outdir) {
            char path[4096];
            snprintf(path, sizeof path, "%s/frame-%04ld.png", outdir, f);
            if (write_file(path, res.png, res.png_size)) {
                cvr_render_result_free(&res);
                rc = 1;
                goto out;
            }
        }
        cvr_render_result_free(&res);
    }
    double wall = cvr_now_ms() - t_start;
    qsort(lat, (size_t)frames, sizeof *lat, cmp_double);
    printf("stream %s (%s): %ld frames in %.3f s: %.2f frames/s; latency p50 %.2f ms p90 %.2f ms "
           "p99 %.2f ms; generations %llu..%llu\n",
           id, w ? "shm" : use_inline ? "inline" : "http", frames, wall / 1000, frames * 1000.0 / wall, percentile(lat, (int)frames, 50),
           percentile(lat, (int)frames, 90), percentile(lat, (int)frames, 99),
           (unsigned long long)first_gen, (unsigned long long)last_gen);
    if (!keep) {   /* put the rest shape back, the same way it was streamed */
        int err_rc = 0;
        for (int b = 0, at = 0; w && b < nb; at += (int)cvr_shm_writer_n_vertices(ws[b]), b++)
            parts[b] = rest + 3 * (int64_t)at;
        if (w) err_rc = cvr_shm_writer_publish_blocks(ws, nb, parts, NULL, &e);
        else err_rc = cvr_client_put_vertices(cl, id, rest, n, NULL, &e);
        if (err_rc) rc = fail(what, &e);
    }
out:
    for (int b = 0; b < nb; b++) cvr_shm_writer_detach(ws[b]);
    free(blocks);
    cvr_client_destroy(cl);
    free(rest);
    free(cur);
    free(lat);
done:
    free(r.tf_json);
    return rc;
}

/* ---- main ------------------------------------------------------------- */

static void usage(FILE *f)
{
    fputs("usage: cvr [--server URL] [--token-file F] COMMAND [OPTIONS]\n"
          "\n"
          "Drive a cvrd daemon from the shell through libcvrclient: list, load and delete\n"
          "grids, render them to PNG, and stream a deforming grid in (over HTTP or the\n"
          "grid's shared memory).  The global options may also follow the command name.\n"
          "\n"
          "Options:\n"
          "  --server URL       the daemon (default $CVR_SERVER, else " CVR_CLIENT_DEFAULT_URL ")\n"
          "  --token-file F     send 'Authorization: Bearer TOKEN', TOKEN = F's first line\n"
          "                     (default: no token)\n"
          "  -h, --help         this text\n"
          "\n"
          "Commands:\n"
          "  grids [ID]                           list grids, or show one\n"
          "  load ID --plot3d XYZ [--q Q]         load a PLOT3D grid (daemon-relative paths)\n"
          "  render ID -o OUT.png [OPTIONS]       render to a PNG\n"
          "  delete ID                            remove a grid\n"
          "  stream ID --frames N [--fps F] [--shm] [--out DIR]\n"
          "                                       deform + render loop, reports frames/s\n"
          "  help                                 this text\n"
          "Run 'cvr COMMAND --help' for a command's options.\n"
          EXIT_HELP
          "\n"
          "Example:\n"
          "  cvr --server http://127.0.0.1:8080 render demo -o demo.png --azimuth 30\n",
          f);
}

int main(int argc, char **argv)
{
    globals_t g = { 0 };
    static const struct option lo[] = { GLOBAL_LONGOPTS, { 0 } };
    int c;
    opterr = 0;   /* bad_opt() prints one line instead */
    while ((c = getopt_long(argc, argv, "+:h", lo, NULL)) != -1) {
        if (global_opt(&g, c)) continue;
        if (c == 'h') {
            usage(stdout);
            return 0;
        }
        return bad_opt(argv, c);
    }
    if (optind >= argc) {
        usage(stderr);
        return 2;
    }
    const char *cmd = argv[optind];
    int sub_argc = argc - optind;
    char **sub_argv = argv + optind;
    static char name[64];
    snprintf(name, sizeof name, "cvr %s", cmd);
    optind = 0;   /* glibc: re-initialise getopt for the subcommand */
    if (!strcmp(cmd, "grids")) return prog_cmd = name, cmd_grids(&g, sub_argc, sub_argv);
    if (!strcmp(cmd, "load")) return prog_cmd = name, cmd_load(&g, sub_argc, sub_argv);
    if (!strcmp(cmd, "render")) return prog_cmd = name, cmd_render(&g, sub_argc, sub_argv);
    if (!strcmp(cmd, "delete")) return prog_cmd = name, cmd_delete(&g, sub_argc, sub_argv);
    if (!strcmp(cmd, "stream")) return prog_cmd = name, cmd_stream(&g, sub_argc, sub_argv);
    if (!strcmp(cmd, "help")) {
        usage(stdout);
        return 0;
    }
    return usage_error("unknown command '%s'", cmd);
}
