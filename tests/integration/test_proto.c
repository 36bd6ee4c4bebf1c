/* test_proto.c - the protocol's single sources against what restates them.
 *
 *   limits   proto/cvr_limits.h vs the JSON Schemas (proto/schema/,
 *            read with jansson: every minimum, maximum, length, pattern and
 *            default that states a limit) and the sentences of API.md and
 *            DECISIONS.md that quote a number;
 *   errors   proto/cvr_error.h: every code's name and status survive the
 *            round trip the daemon and libcvrclient make (code -> status +
 *            name -> code), an unknown name falls back on its status, and
 *            error.schema.json lists exactly the table's names.
 * Needs $CVR_SOURCE_ROOT (set by meson).  One line per failure, exit 1.
 */
#include <jansson.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cvr_error.h"
#include "cvr_file.h"
#include "cvr_limits.h"
#include "testutil.h"

static const char *root_dir(void)
{
    const char *r = getenv("CVR_SOURCE_ROOT");
    return r && *r ? r : ".";
}

static json_t *load_schema(const char *name)
{
    char path[4096];
    snprintf(path, sizeof path, "%s/proto/schema/%s", root_dir(), name);
    json_error_t je;
    json_t *j = json_load_file(path, JSON_REJECT_DUPLICATES, &je);
    TU_CHECK(j != NULL, "%s: %s (line %d)", path, je.text, je.line);
    return j;
}

/* The value at a dotted path ("properties.width.maximum"). */
static json_t *at(json_t *j, const char *path)
{
    char buf[256];
    snprintf(buf, sizeof buf, "%s", path);
    for (char *save = NULL, *k = strtok_r(buf, ".", &save); k && j; k = strtok_r(NULL, ".", &save))
        j = json_object_get(j, k);
    return j;
}

static void num(json_t *s, const char *file, const char *path, double want)
{
    json_t *v = at(s, path);
    TU_CHECK(v && json_is_number(v), "%s: %s is missing", file, path);
    if (v && json_is_number(v))
        TU_CHECK(json_number_value(v) == want, "%s: %s is %.17g, cvr_limits.h says %.17g", file, path,
                 json_number_value(v), want);
}

static void str(json_t *s, const char *file, const char *path, const char *want)
{
    const char *v = json_string_value(at(s, path));
    TU_CHECK(v && !strcmp(v, want), "%s: %s is '%s', cvr_limits.h gives '%s'", file, path, v ? v : "(none)",
             want);
}

static void contains(json_t *s, const char *file, const char *path, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));
static void contains(json_t *s, const char *file, const char *path, const char *fmt, ...)
{
    char want[256];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(want, sizeof want, fmt, ap);
    va_end(ap);
    const char *v = json_string_value(at(s, path));
    TU_CHECK(v && strstr(v, want), "%s: %s does not say '%s'", file, path, want);
}

static void test_schemas(void)
{
    char id_pat[64], name_pat[64];
    snprintf(id_pat, sizeof id_pat, "^[A-Za-z0-9_.-]{1,%d}$", CVR_ID_MAX);
    snprintf(name_pat, sizeof name_pat, "^[A-Za-z0-9_.-]{1,%d}$", CVR_FIELD_NAME_MAX - 1);

    const char *f = "render-request.schema.json";
    json_t *s = load_schema(f);
    if (s) {
        num(s, f, "properties.field.maxLength", CVR_FIELD_NAME_MAX - 1);
        const char *side[] = { "width", "height" };
        for (int i = 0; i < 2; i++) {
            char p[64];
            snprintf(p, sizeof p, "properties.%s.minimum", side[i]);
            num(s, f, p, 1);
            snprintf(p, sizeof p, "properties.%s.maximum", side[i]);
            num(s, f, p, CVR_MAX_IMAGE_SIDE);
            snprintf(p, sizeof p, "properties.%s.default", side[i]);
            num(s, f, p, CVR_DEFAULT_IMAGE_SIDE);
        }
        contains(s, f, "$comment", "width * height <= %d", CVR_MAX_IMAGE_PIXELS);
        num(s, f, "properties.early_termination.default", CVR_EARLY_TERMINATION_DEFAULT);
        contains(s, f, "properties.sample_distance.description", "diagonal / %d (limit max_samples_per_ray",
                 CVR_MAX_SAMPLES_PER_RAY);
        num(s, f, "properties.png_compression.minimum", 0);
        num(s, f, "properties.png_compression.maximum", CVR_PNG_LEVEL_MAX);
        num(s, f, "properties.png_compression.default", CVR_PNG_DEFAULT_LEVEL);
        num(s, f, "properties.tile_size.minimum", CVR_TILE_SIZE_MIN);
        num(s, f, "properties.tile_size.maximum", CVR_TILE_SIZE_MAX);
        num(s, f, "properties.tile_size.default", CVR_TILE_SIZE_DEFAULT);
        str(s, f, "$defs.id.pattern", id_pat);
        num(s, f, "$defs.transfer_function.properties.rgb_points.maxItems", 4 * CVR_TF_MAX_POINTS);
        num(s, f, "$defs.transfer_function.properties.opacity_points.maxItems", 2 * CVR_TF_MAX_POINTS);
        json_decref(s);
    }

    f = "grid-create.schema.json";
    if ((s = load_schema(f))) {
        str(s, f, "properties.id.pattern", id_pat);
        num(s, f, "properties.fields.maxItems", CVR_MAX_FIELDS);
        str(s, f, "properties.fields.items.pattern", name_pat);
        num(s, f, "$defs.dims.items.minimum", CVR_MIN_DIM);
        num(s, f, "$defs.dims.items.maximum", CVR_MAX_DIM);
        num(s, f, "$defs.plot3d.properties.xyz.maxLength", CVR_PATH_LEN_MAX);
        num(s, f, "$defs.plot3d.properties.q.maxLength", CVR_PATH_LEN_MAX);
        num(s, f, "$defs.plot3d.properties.block.maximum", CVR_PLOT3D_MAX_BLOCKS - 1);
        num(s, f, "properties.blocks.maxItems", CVR_MAX_BLOCKS);
        num(s, f, "$defs.generator.properties.blocks.items.maximum", CVR_MAX_BLOCKS);
        num(s, f, "$defs.inline_source.properties.blocks.maxItems", CVR_MAX_BLOCKS);
        num(s, f, "$defs.generator.properties.seed.maximum", UINT32_MAX);   /* gen.h: uint32_t seed */
        json_decref(s);
    }

    f = "grid.schema.json";
    if ((s = load_schema(f))) {
        num(s, f, "properties.blocks.minItems", 1);
        num(s, f, "properties.blocks.maxItems", CVR_MAX_BLOCKS);
        json_decref(s);
    }

    f = "field-upload.schema.json";
    if ((s = load_schema(f))) {
        contains(s, f, "description", "at most %d", CVR_MAX_FIELDS);
        json_decref(s);
    }
    f = "presets.schema.json";
    if ((s = load_schema(f))) {
        num(s, f, "properties.presets.items.properties.rgb_points.maxItems", 4 * CVR_TF_MAX_POINTS);
        json_decref(s);
    }
}

/* 16777216 -> "16,777,216", as the prose writes large numbers. */
static const char *grouped(long long v)
{
    static char bufs[8][32];
    static int next;
    char *out = bufs[next++ % 8], digits[32];
    int n = snprintf(digits, sizeof digits, "%lld", v), o = 0;
    for (int i = 0; i < n; i++) {
        if (i && (n - i) % 3 == 0) out[o++] = ',';
        out[o++] = digits[i];
    }
    out[o] = '\0';
    return out;
}

/* A document quotes a number in a sentence we know. */
static void says(const char *doc, const char *text, const char *fmt, ...) __attribute__((format(printf, 3, 4)));
static void says(const char *doc, const char *text, const char *fmt, ...)
{
    char want[256];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(want, sizeof want, fmt, ap);
    va_end(ap);
    TU_CHECK(text && strstr(text, want), "%s does not say \"%s\" (cvr_limits.h)", doc, want);
}

static char *load_doc(const char *name)
{
    char path[4096], *buf = NULL;
    size_t len;
    cvr_err_t e;
    snprintf(path, sizeof path, "%s/proto/%s", root_dir(), name);
    TU_CHECK(cvr_file_read(path, 1 << 22, &buf, &len, &e) == 0, "%s", e.msg);
    return buf;
}

static void test_docs(void)
{
    char *api = load_doc("API.md"), *dec = load_doc("DECISIONS.md");
    says("API.md", api, "1..%d (ids) / 1..%d (fields)", CVR_ID_MAX, CVR_FIELD_NAME_MAX - 1);
    says("API.md", api, "image side > %d, pixels > %s, vertices > `--max-vertices`, > %d fields, > %d blocks, > %d TF points",
         CVR_MAX_IMAGE_SIDE, grouped(CVR_MAX_IMAGE_PIXELS), CVR_MAX_FIELDS, CVR_MAX_BLOCKS, CVR_TF_MAX_POINTS);
    says("API.md", api, "`--max-body` (default %lld MiB", CVR_MAX_BODY_DEFAULT >> 20);
    says("API.md", api, "`--max-vertices` (%s per grid, all its blocks together), %d blocks per grid\n"
         "  (`max_blocks`, one shared-memory segment each), %d per image side and %s pixels",
         grouped(CVR_SERVE_MAX_VERTICES), CVR_MAX_BLOCKS, CVR_MAX_IMAGE_SIDE, grouped(CVR_MAX_IMAGE_PIXELS));
    says("API.md", api, "A grid holds 1..%d **blocks** (`max_blocks`)", CVR_MAX_BLOCKS);
    says("API.md", api, "`blocks: [SOURCE, ...]`: 1..%d sources", CVR_MAX_BLOCKS);
    says("API.md", api, "`--max-queue` (%d renders", CVR_MAX_QUEUE_DEFAULT);
    says("API.md", api, "`--max-connections` (%d) in total and `--max-connections-per-ip` (%d from one client",
         CVR_MAX_CONNECTIONS_DEFAULT, CVR_MAX_PER_IP_DEFAULT);
    says("API.md", api, "`--header-timeout` (%d s)", CVR_HEADER_TIMEOUT_DEFAULT_S);
    says("API.md", api, "`--body-timeout` (%d s)", CVR_BODY_TIMEOUT_DEFAULT_S);
    says("API.md", api, "`--timeout` (%d s)", CVR_TIMEOUT_DEFAULT_S);
    says("API.md", api, "N 1..%d (default %d)", CVR_HIST_BINS_MAX, CVR_HIST_BINS_DEFAULT);
    says("API.md", api, "| %d | 1..%d, product <= %s", CVR_DEFAULT_IMAGE_SIDE, CVR_MAX_IMAGE_SIDE,
         grouped(CVR_MAX_IMAGE_PIXELS));
    says("API.md", api, "| `tile_size` | integer | %d | %d..%d pixels", CVR_TILE_SIZE_DEFAULT, CVR_TILE_SIZE_MIN,
         CVR_TILE_SIZE_MAX);
    says("API.md", api, "at most %d points", CVR_TF_MAX_POINTS);
    says("API.md", api, "at least the grid's bounding-box diagonal / %d (`limit_exceeded`, `max_samples_per_ray`: "
         "at most %d sub-steps along any ray)", CVR_MAX_SAMPLES_PER_RAY, CVR_MAX_SAMPLES_PER_RAY);
    says("API.md", api, "`sample_distance` < diagonal / %d |", CVR_MAX_SAMPLES_PER_RAY);
    says("API.md", api, "at most %d\nsub-steps along any ray (`max_samples_per_ray`: `sample_distance` >= the grid's "
         "bounding-box\ndiagonal / %d)", CVR_MAX_SAMPLES_PER_RAY, CVR_MAX_SAMPLES_PER_RAY);
    says("DECISIONS.md", dec, "`sample_distance` >= the grid's bounding-box diagonal / %d\n    (`max_samples_per_ray`",
         CVR_MAX_SAMPLES_PER_RAY);
    says("API.md", api, "[--max-queue %d] [--max-body %lld]", CVR_MAX_QUEUE_DEFAULT, CVR_MAX_BODY_DEFAULT);
    says("API.md", api, "[--max-vertices %lld] [--max-connections %d] [--max-connections-per-ip %d]",
         CVR_SERVE_MAX_VERTICES, CVR_MAX_CONNECTIONS_DEFAULT, CVR_MAX_PER_IP_DEFAULT);
    says("API.md", api, "[--timeout %d] [--header-timeout %d] [--body-timeout %d]", CVR_TIMEOUT_DEFAULT_S,
         CVR_HEADER_TIMEOUT_DEFAULT_S, CVR_BODY_TIMEOUT_DEFAULT_S);
    says("DECISIONS.md", dec, "`--max-body` %lld MiB", CVR_MAX_BODY_DEFAULT >> 20);
    says("DECISIONS.md", dec, "`--max-connections` (default %d)", CVR_MAX_CONNECTIONS_DEFAULT);
    says("DECISIONS.md", dec, "`--timeout` %d s", CVR_TIMEOUT_DEFAULT_S);
    says("DECISIONS.md", dec, "`--max-connections-per-ip`, default %d", CVR_MAX_PER_IP_DEFAULT);
    says("DECISIONS.md", dec, "`--header-timeout` (%d s)", CVR_HEADER_TIMEOUT_DEFAULT_S);
    says("DECISIONS.md", dec, "`--body-timeout` (%d s)", CVR_BODY_TIMEOUT_DEFAULT_S);
    says("DECISIONS.md", dec, "`--max-vertices` %s per grid", grouped(CVR_SERVE_MAX_VERTICES));
    says("DECISIONS.md", dec, "`--max-queue` %d", CVR_MAX_QUEUE_DEFAULT);
    says("DECISIONS.md", dec, "Room for %d fields", CVR_MAX_FIELDS);
    says("DECISIONS.md", dec, "1..%d chars", CVR_FIELD_NAME_MAX - 1);
    says("DECISIONS.md", dec, "`png_compression` 0..%d (default %d), `tile_size` %d..%d (default %d)",
         CVR_PNG_LEVEL_MAX, CVR_PNG_DEFAULT_LEVEL, CVR_TILE_SIZE_MIN, CVR_TILE_SIZE_MAX, CVR_TILE_SIZE_DEFAULT);
    free(api);
    free(dec);
}

static void test_errors(void)
{
    static const struct { int code, status; const char *name; } T[] = {
#define ROW(n, value, jcode, text, st) { value, st, jcode },
        CVR_ERRORS(ROW)
#undef ROW
    };
    int n = (int)(sizeof T / sizeof T[0]);
    for (int i = 0; i < n; i++) {
        TU_CHECK(cvr_error_status(T[i].code) == T[i].status, "%s: status %d", T[i].name,
                 cvr_error_status(T[i].code));
        TU_CHECK(!strcmp(cvr_errname(T[i].code), T[i].name), "%s: name", T[i].name);
        if (T[i].code == CVR_OK) continue;
        /* What libcvrclient does with the daemon's error body. */
        TU_CHECK(cvr_error_from_status(T[i].name, T[i].status) == T[i].code, "%s round trip", T[i].name);
        /* A code it does not know: one of the same status. */
        int c = cvr_error_from_status("a_newer_code", T[i].status);
        TU_CHECK(cvr_error_status(c) == T[i].status, "unknown code at %d -> %s (%d)", T[i].status,
                 cvr_errname(c), cvr_error_status(c));
    }
    TU_CHECK(cvr_error_from_status(NULL, 400) == CVR_EINVAL, "400 without a body: invalid_argument");
    TU_CHECK(cvr_error_from_status(NULL, 418) == CVR_EINVAL, "an unlisted 4xx: invalid_argument");
    TU_CHECK(cvr_error_from_status(NULL, 502) == CVR_EINTERNAL, "an unlisted 5xx: internal_error");
    TU_CHECK(cvr_error_status(12345) == 500, "not a code: 500");

    json_t *s = load_schema("error.schema.json");
    json_t *e = s ? at(s, "properties.error.properties.code.enum") : NULL;
    TU_CHECK(e && json_is_array(e), "error.schema.json lists the codes");
    if (e) {
        TU_CHECK((int)json_array_size(e) == n - 1, "error.schema.json lists %zu codes, the table %d",
                 json_array_size(e), n - 1);
        for (int i = 1; i < n; i++) {
            int found = 0;
            for (size_t k = 0; k < json_array_size(e); k++)
                found |= !strcmp(json_string_value(json_array_get(e, k)), T[i].name);
            TU_CHECK(found, "error.schema.json lacks %s", T[i].name);
        }
    }
    json_decref(s);
}

int main(void)
{
    test_schemas();
    test_docs();
    test_errors();
    return tu_summary("test_proto");
}
