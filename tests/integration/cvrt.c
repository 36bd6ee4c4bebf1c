/* cvrt.c - the small test tool of the curl-driven integration scripts, so
 * they need neither jq nor python: JSON member extraction (jansson), PNG
 * pixel hashes and diffs (libpng), float32 array files (binary and JSON).
 *
 *   cvrt json FILE PATH        print the value at PATH ("error.code",
 *                              "grids.0.id", "grids.#" = array length);
 *                              exit 1 if absent or FILE is not JSON
 *   cvrt pnghash FILE          "WxH HASH" of the decoded RGBA pixels
 *   cvrt pngdiff A B           number of differing pixels (exit 1 if sizes differ)
 *   cvrt pngmaxdiff A B        the largest difference of any channel of any pixel, the
 *                              number of pixels that differ by more than 1, then "x,y"
 *                              of up to 5 of them
 *   cvrt pngalpha FILE         count of pixels with alpha > 0
 *   cvrt floats N VALUE OUT    N float32 (little-endian) equal to VALUE ("nan", "inf" ok)
 *   cvrt shift IN OUT DX DY DZ add (DX,DY,DZ) to every xyz triple of a float32 file
 *   cvrt tojson IN KEY OUT     {"KEY": [floats of IN]}
 *   cvrt p3d GEN NI NJ NK BI BJ BK be|le iblank|noiblank XYZ Q
 *                              write generator GEN (NI x NJ x NK, a hole when
 *                              iblank) as a PLOT3D XYZ + Q file pair, split
 *                              into BI x BJ x BK blocks (split faces held by
 *                              both blocks, IBLANK -n there: "block n also
 *                              holds it"); 1 1 1 writes a single-block file.
 *                              Q: density 1 + scalar, momentum (linear, 0.5,
 *                              -0.25), energy 3 + scalar.
 *                              GEN "file:XYZ:Q" (NI NJ NK ignored): block 0
 *                              of that PLOT3D pair instead, its own Q arrays
 *                              (and IBLANK, with iblank).
 *   cvrt p3dpatch GEN NI NJ NK N KEEP XYZ Q
 *                              a patched interface (big-endian, no IBLANK,
 *                              Q as p3d's): GEN's first half along i, its
 *                              third quarter, then of its last quarter cut
 *                              along j in N blocks those listed in KEEP
 *                              ("0,2,4"): the third quarter's imax meets the
 *                              kept blocks (N 2 KEEP 0: an L; 9 and
 *                              0,2,4,6,8: five blocks with gaps between)
 *   cvrt shmset NAME OFFSET V  write the uint32 V at byte OFFSET of the shared-memory
 *                              object NAME ("/cvrd-x"), as an old or foreign writer would
 */
#include <errno.h>
#include <jansson.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "blocks.h"
#include "gen.h"
#include "p3d_synth.h"
#include "plot3d.h"
#include "pngdec.h"

static void *slurp(const char *path, size_t *len)
{
    FILE *f = fopen(path, "rb");
    if (!f) return NULL;
    size_t cap = 1 << 16, n = 0;
    char *buf = malloc(cap);
    for (;;) {
        if (n == cap) buf = realloc(buf, cap *= 2);
        size_t r = fread(buf + n, 1, cap - n, f);
        if (r == 0) break;
        n += r;
    }
    fclose(f);
    *len = n;
    return buf;
}

static int cmd_json(const char *file, const char *path)
{
    size_t len;
    char *text = slurp(file, &len);
    if (!text) return 1;
    json_error_t je;
    json_t *root = json_loadb(text, len, JSON_DECODE_ANY, &je), *v = root;
    free(text);
    if (!root) return 1;
    char buf[512];
    snprintf(buf, sizeof buf, "%s", path);
    for (char *save = NULL, *seg = strtok_r(buf, ".", &save); seg && v; seg = strtok_r(NULL, ".", &save)) {
        if (json_is_array(v) && !strcmp(seg, "#")) {
            printf("%zu\n", json_array_size(v));
            json_decref(root);
            return 0;
        }
        if (json_is_array(v)) {
            char *end;
            long i = strtol(seg, &end, 10);
            v = *end ? NULL : json_array_get(v, (size_t)i);
        } else if (json_is_object(v)) {
            v = json_object_get(v, seg);
        } else {
            v = NULL;
        }
    }
    int rc = 1;
    if (v) {
        if (json_is_string(v)) printf("%s\n", json_string_value(v));
        else {
            char *s = json_dumps(v, JSON_COMPACT | JSON_ENCODE_ANY | JSON_REAL_PRECISION(15));
            printf("%s\n", s);
            free(s);
        }
        rc = 0;
    }
    json_decref(root);
    return rc;
}

static int load_png(const char *file, cvr_image_t *im)
{
    size_t len;
    void *data = slurp(file, &len);
    if (!data) {
        fprintf(stderr, "cvrt: cannot read %s\n", file);
        return 1;
    }
    cvr_err_t e;
    int rc = tu_png_decode(data, len, im, &e);
    free(data);
    if (rc) fprintf(stderr, "cvrt: %s: %s\n", file, e.msg);
    return rc ? 1 : 0;
}

static int cmd_pnghash(const char *file)
{
    cvr_image_t im;
    if (load_png(file, &im)) return 1;
    uint64_t h = 1469598103934665603ull;
    size_t n = (size_t)im.width * im.height * 4;
    for (size_t i = 0; i < n; i++) h = (h ^ im.rgba8[i]) * 1099511628211ull;
    printf("%dx%d %016llx\n", im.width, im.height, (unsigned long long)h);
    cvr_image_free(&im);
    return 0;
}

/* Two PNGs of one size: 0; else 2 (unreadable) or 1 (sizes printed). */
static int load_pair(const char *a, const char *b, cvr_image_t *x, cvr_image_t *y)
{
    if (load_png(a, x)) return 2;
    if (load_png(b, y)) return 2;
    if (x->width != y->width || x->height != y->height) {
        printf("size %dx%d vs %dx%d\n", x->width, x->height, y->width, y->height);
        return 1;
    }
    return 0;
}

static int cmd_pngdiff(const char *a, const char *b)
{
    cvr_image_t x, y;
    int rc = load_pair(a, b, &x, &y);
    if (rc) return rc;
    long d = 0;
    for (long p = 0; p < (long)x.width * x.height; p++) d += memcmp(x.rgba8 + 4 * p, y.rgba8 + 4 * p, 4) != 0;
    printf("%ld\n", d);
    cvr_image_free(&x);
    cvr_image_free(&y);
    return 0;
}

static int cmd_pngmaxdiff(const char *a, const char *b)
{
    cvr_image_t x, y;
    int rc = load_pair(a, b, &x, &y);
    if (rc) return rc;
    int m = 0, shown = 0;
    char where[128] = "";
    for (long p = 0; p < (long)x.width * x.height; p++) {
        int d = 0;
        for (int c = 0; c < 4; c++) {
            int e = abs((int)x.rgba8[4 * p + c] - (int)y.rgba8[4 * p + c]);
            if (e > d) d = e;
        }
        if (d > m) m = d;
        if (d > 1 && shown++ < 5) {
            size_t l = strlen(where);
            snprintf(where + l, sizeof where - l, " %ld,%ld", p % x.width, p / x.width);
        }
    }
    printf("%d %d%s\n", m, shown, where);
    cvr_image_free(&x);
    cvr_image_free(&y);
    return 0;
}

static int cmd_pngalpha(const char *file)
{
    cvr_image_t im;
    if (load_png(file, &im)) return 1;
    long n = 0;
    for (long p = 0; p < (long)im.width * im.height; p++) n += im.rgba8[4 * p + 3] > 0;
    printf("%ld\n", n);
    cvr_image_free(&im);
    return 0;
}

static int cmd_floats(const char *count, const char *value, const char *out)
{
    long n = strtol(count, NULL, 10);
    float v = strtof(value, NULL);
    FILE *f = fopen(out, "wb");
    if (!f || n < 0) return 1;
    for (long i = 0; i < n; i++) fwrite(&v, 4, 1, f);
    return fclose(f) ? 1 : 0;
}

static int cmd_shift(const char *in, const char *out, const char *dx, const char *dy, const char *dz)
{
    size_t len;
    float *v = slurp(in, &len);
    if (!v || len % 12) return 1;
    float d[3] = { strtof(dx, NULL), strtof(dy, NULL), strtof(dz, NULL) };
    for (size_t i = 0; i < len / 4; i++) v[i] += d[i % 3];
    FILE *f = fopen(out, "wb");
    if (!f) return 1;
    fwrite(v, 1, len, f);
    free(v);
    return fclose(f) ? 1 : 0;
}

static int cmd_tojson(const char *in, const char *key, const char *out)
{
    size_t len;
    float *v = slurp(in, &len);
    if (!v) return 1;
    FILE *f = fopen(out, "w");
    if (!f) return 1;
    fprintf(f, "{\"%s\":[", key);
    for (size_t i = 0; i < len / 4; i++) fprintf(f, "%s%.9g", i ? "," : "", (double)v[i]);
    fprintf(f, "]}");
    free(v);
    return fclose(f) ? 1 : 0;
}

static int write_file(const char *path, const p3s_buf_t *b)
{
    FILE *f = fopen(path, "wb");
    if (!f || fwrite(b->p, 1, b->len, f) != b->len) {
        if (f) fclose(f);
        return 1;
    }
    return fclose(f) ? 1 : 0;
}

static int cmd_p3d(char **a)
{
    cvr_gen_opts_t go;
    cvr_gen_opts_init(&go);
    for (int k = 0; k < 3; k++) go.dims[k] = atoi(a[1 + k]);
    const int32_t parts[3] = { atoi(a[4]), atoi(a[5]), atoi(a[6]) };
    const int be = !strcmp(a[7], "be"), ib = !strcmp(a[8], "iblank");
    go.hole = ib;
    cvr_grid_t *g = NULL;
    cvr_blocks_t set;
    cvr_err_t e;
    const int file = !strncmp(a[0], "file:", 5);
    int rc;
    if (file) {   /* "file:XYZ:Q" */
        char path[2048];
        snprintf(path, sizeof path, "%s", a[0] + 5);
        char *q = strchr(path, ':');
        if (q) *q++ = '\0';
        cvr_plot3d_opts_t po = { .block = 0, .iblank = ib ? CVR_IBLANK_HONOR : CVR_IBLANK_IGNORE };
        rc = cvr_plot3d_load(path, q, &po, &g, &e);
        if (!rc && (!q || g->nfields < 5)) rc = cvr_err_set(&e, CVR_EINVAL, "", "file: needs XYZ:Q");
    } else {
        rc = cvr_generate(a[0], &go, &g, &e);
    }
    if (rc || cvr_blocks_split(g, parts, "split", &set, &e)) {
        fprintf(stderr, "cvrt p3d: %s\n", e.msg);
        return 1;
    }
    const int nb = set.n;
    p3s_block_t *blk = calloc((size_t)nb, sizeof *blk);
    for (int b = 0; b < nb; b++) {
        const cvr_grid_t *k = set.b[b];
        const int bidx[3] = { b % parts[0], (b / parts[0]) % parts[1], b / (parts[0] * parts[1]) };
        p3s_block_make(&blk[b], k->dims[0], k->dims[1], k->dims[2], (uint32_t)b);
        for (int64_t v = 0; v < k->n_vertices; v++) {
            for (int x = 0; x < 3; x++) blk[b].xyz[x][v] = k->xyz[3 * v + x];
            if (file) {   /* density, momentum, energy: the file's own */
                for (int i = 0; i < 5; i++) blk[b].q[i][v] = k->fields[i].values[v];
            } else {
                const double sc = k->fields[0].values[v], lin = k->fields[1].values[v];
                blk[b].q[0][v] = 1.0 + sc, blk[b].q[1][v] = lin, blk[b].q[2][v] = 0.5, blk[b].q[3][v] = -0.25;
                blk[b].q[4][v] = 3.0 + sc;
            }
            blk[b].ib[v] = k->blank && !k->blank[v] ? 0 : 1;
            /* a vertex on a split face: the neighbouring block (1-based) holds it too */
            const int idx[3] = { (int)(v % k->dims[0]), (int)(v / k->dims[0] % k->dims[1]),
                                 (int)(v / ((int64_t)k->dims[0] * k->dims[1])) };
            for (int x = 0; x < 3 && blk[b].ib[v]; x++) {
                int nbr = -1;
                if (idx[x] == 0 && bidx[x] > 0) nbr = b - (x == 0 ? 1 : x == 1 ? parts[0] : parts[0] * parts[1]);
                if (idx[x] == k->dims[x] - 1 && bidx[x] < parts[x] - 1)
                    nbr = b + (x == 0 ? 1 : x == 1 ? parts[0] : parts[0] * parts[1]);
                if (nbr >= 0) blk[b].ib[v] = -(nbr + 1);
            }
        }
    }
    p3s_enc_t enc = { .be = be, .multi = nb > 1, .prec = 4, .iblank = ib };
    p3s_buf_t x = { 0 }, q = { 0 };
    p3s_write_xyz(&x, &enc, blk, nb);
    enc.iblank = 0;
    p3s_write_q(&q, &enc, blk, nb);
    rc = write_file(a[9], &x) || write_file(a[10], &q);
    if (rc) fprintf(stderr, "cvrt p3d: cannot write %s / %s\n", a[9], a[10]);
    for (int b = 0; b < nb; b++) p3s_block_free(&blk[b]);
    free(blk), free(x.p), free(q.p);
    cvr_blocks_free(&set);
    cvr_grid_destroy(g);
    return rc;
}

/* The blocks of a set as a big-endian PLOT3D XYZ + Q pair, no IBLANK, Q
 * from a generated grid's fields as cmd_p3d writes them. */
static int write_set(const cvr_blocks_t *set, const char *xyz, const char *qpath)
{
    const int nb = set->n;
    p3s_block_t *blk = calloc((size_t)nb, sizeof *blk);
    for (int b = 0; b < nb; b++) {
        const cvr_grid_t *k = set->b[b];
        p3s_block_make(&blk[b], k->dims[0], k->dims[1], k->dims[2], (uint32_t)b);
        for (int64_t v = 0; v < k->n_vertices; v++) {
            for (int x = 0; x < 3; x++) blk[b].xyz[x][v] = k->xyz[3 * v + x];
            const double sc = k->fields[0].values[v], lin = k->fields[1].values[v];
            blk[b].q[0][v] = 1.0 + sc, blk[b].q[1][v] = lin, blk[b].q[2][v] = 0.5, blk[b].q[3][v] = -0.25;
            blk[b].q[4][v] = 3.0 + sc;
            blk[b].ib[v] = 1;
        }
    }
    p3s_enc_t enc = { .be = 1, .multi = nb > 1, .prec = 4, .iblank = 0 };
    p3s_buf_t x = { 0 }, q = { 0 };
    p3s_write_xyz(&x, &enc, blk, nb);
    p3s_write_q(&q, &enc, blk, nb);
    int rc = write_file(xyz, &x) || write_file(qpath, &q);
    if (rc) fprintf(stderr, "cvrt: cannot write %s / %s\n", xyz, qpath);
    for (int b = 0; b < nb; b++) p3s_block_free(&blk[b]);
    free(blk), free(x.p), free(q.p);
    return rc;
}

static int cmd_p3dpatch(char **a)
{
    cvr_gen_opts_t go;
    cvr_gen_opts_init(&go);
    for (int k = 0; k < 3; k++) go.dims[k] = atoi(a[1 + k]);
    const int n = atoi(a[4]);
    cvr_grid_t *g = NULL;
    cvr_blocks_t h, q, t, out;
    cvr_err_t e;
    const int32_t halves[3] = { 2, 1, 1 }, cut[3] = { 1, n, 1 };
    if (cvr_generate(a[0], &go, &g, &e) || cvr_blocks_split(g, halves, "split", &h, &e) ||
        cvr_blocks_split(h.b[1], halves, "split", &q, &e) || cvr_blocks_split(q.b[1], cut, "split", &t, &e)) {
        fprintf(stderr, "cvrt p3dpatch: %s\n", e.msg);
        return 1;
    }
    cvr_blocks_init(&out);
    out.owned = 0;   /* views of h, q, t's blocks */
    cvr_blocks_add(&out, h.b[0], "half", NULL);
    cvr_blocks_add(&out, q.b[0], "quarter", NULL);
    for (const char *p = a[5]; *p;) {
        char *end;
        const long k = strtol(p, &end, 10);
        if (end == p || k < 0 || k >= t.n) {
            fprintf(stderr, "cvrt p3dpatch: KEEP '%s': block numbers 0..%d, comma separated\n", a[5], t.n - 1);
            return 1;
        }
        cvr_blocks_add(&out, t.b[k], "kept", NULL);
        p = *end == ',' ? end + 1 : end;
    }
    const int rc = write_set(&out, a[6], a[7]);
    cvr_blocks_free(&out);
    cvr_blocks_free(&t), cvr_blocks_free(&q), cvr_blocks_free(&h);
    cvr_grid_destroy(g);
    return rc;
}

static int cmd_shmset(const char *name, const char *off, const char *val)
{
    char path[512];
    snprintf(path, sizeof path, "/dev/shm%s", name);
    FILE *f = fopen(path, "r+b");
    uint32_t v = (uint32_t)strtoul(val, NULL, 0);
    if (!f || fseek(f, atol(off), SEEK_SET) || fwrite(&v, sizeof v, 1, f) != 1) {
        fprintf(stderr, "cvrt shmset: %s: %s\n", path, strerror(errno));
        if (f) fclose(f);
        return 1;
    }
    return fclose(f) ? 1 : 0;
}

int main(int argc, char **argv)
{
    if (argc == 4 && !strcmp(argv[1], "json")) return cmd_json(argv[2], argv[3]);
    if (argc == 3 && !strcmp(argv[1], "pnghash")) return cmd_pnghash(argv[2]);
    if (argc == 4 && !strcmp(argv[1], "pngdiff")) return cmd_pngdiff(argv[2], argv[3]);
    if (argc == 3 && !strcmp(argv[1], "pngalpha")) return cmd_pngalpha(argv[2]);
    if (argc == 4 && !strcmp(argv[1], "pngmaxdiff")) return cmd_pngmaxdiff(argv[2], argv[3]);
    if (argc == 5 && !strcmp(argv[1], "floats")) return cmd_floats(argv[2], argv[3], argv[4]);
    if (argc == 7 && !strcmp(argv[1], "shift")) return cmd_shift(argv[2], argv[3], argv[4], argv[5], argv[6]);
    if (argc == 5 && !strcmp(argv[1], "tojson")) return cmd_tojson(argv[2], argv[3], argv[4]);
    if (argc == 13 && !strcmp(argv[1], "p3d")) return cmd_p3d(argv + 2);
    if (argc == 10 && !strcmp(argv[1], "p3dpatch")) return cmd_p3dpatch(argv + 2);
    if (argc == 5 && !strcmp(argv[1], "shmset")) return cmd_shmset(argv[2], argv[3], argv[4]);
    fprintf(stderr, "usage: cvrt json FILE PATH | pnghash FILE | pngdiff A B | pngmaxdiff A B | pngalpha FILE |\n"
                    "       floats N VALUE OUT | shift IN OUT DX DY DZ | tojson IN KEY OUT |\n"
                    "       p3d GEN NI NJ NK BI BJ BK be|le iblank|noiblank XYZ Q | shmset NAME OFFSET V |\n"
                    "       p3dpatch GEN NI NJ NK N KEEP XYZ Q\n");
    return 2;
}
