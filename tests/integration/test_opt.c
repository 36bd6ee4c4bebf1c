/* test_opt.c - the strict option values of cvrd (server/opt.c): whole
 * numbers, WxH and X,Y; every accepted form gives its value, every refused
 * one (junk, signs, spaces, overflow, out of range) leaves the outputs
 * alone.  The command-line side (one line, exit 2) is in smoke.sh. */
#include <limits.h>
#include <stdio.h>
#include <string.h>

#include "opt.h"
#include "testutil.h"

static void test_whole(void)
{
    static const struct { const char *s; long long lo, hi; int ok; long long v; } C[] = {
        { "0", 0, 10, 1, 0 },          { "10", 0, 10, 1, 10 },         { "-3", -5, 5, 1, -3 },
        { "9223372036854775807", 0, LLONG_MAX, 1, LLONG_MAX },
        { "11", 0, 10, 0, 0 },         { "-1", 0, 10, 0, 0 },          { "", 0, 10, 0, 0 },
        { "2x", 0, 10, 0, 0 },         { " 2", 0, 10, 0, 0 },          { "+2", 0, 10, 0, 0 },
        { "2 ", 0, 10, 0, 0 },         { "0x10", 0, 100, 0, 0 },       { "1e3", 0, 5000, 0, 0 },
        { "-", -5, 5, 0, 0 },          { "99999999999999999999", 0, LLONG_MAX, 0, 0 },
    };
    for (size_t i = 0; i < sizeof C / sizeof C[0]; i++) {
        long long v = 42;
        int rc = cvrd_parse_ll(C[i].s, C[i].lo, C[i].hi, &v);
        TU_CHECK((rc == 0) == C[i].ok, "'%s' in %lld..%lld: rc %d", C[i].s, C[i].lo, C[i].hi, rc);
        TU_CHECK(C[i].ok ? v == C[i].v : v == 42, "'%s': value %lld", C[i].s, v);
    }
}

static void test_pairs(void)
{
    static const struct { const char *s; int size, ok, a, b; } C[] = {
        { "500x300", 1, 1, 500, 300 },  { "1x8192", 1, 1, 1, 8192 },
        { "500x500junk", 1, 0, 0, 0 },  { "500x", 1, 0, 0, 0 },      { "x500", 1, 0, 0, 0 },
        { "500X500", 1, 0, 0, 0 },      { "500x500x2", 1, 0, 0, 0 }, { "0x5", 1, 0, 0, 0 },
        { "8193x5", 1, 0, 0, 0 },       { "500,500", 1, 0, 0, 0 },   { "4294967797x5", 1, 0, 0, 0 },
        { "1,2", 0, 1, 1, 2 },          { "0,0", 0, 1, 0, 0 },       { "8191,8191", 0, 1, 8191, 8191 },
        { "1,2x", 0, 0, 0, 0 },         { "1,", 0, 0, 0, 0 },        { ",2", 0, 0, 0, 0 },
        { "-1,2", 0, 0, 0, 0 },         { "1, 2", 0, 0, 0, 0 },      { "8192,0", 0, 0, 0, 0 },
        { "1x2", 0, 0, 0, 0 },
    };
    for (size_t i = 0; i < sizeof C / sizeof C[0]; i++) {
        int a = -7, b = -7;
        int rc = C[i].size ? cvrd_parse_size(C[i].s, 1, 8192, &a, &b) : cvrd_parse_xy(C[i].s, 0, 8191, &a, &b);
        TU_CHECK((rc == 0) == C[i].ok, "%s '%s': rc %d", C[i].size ? "WxH" : "X,Y", C[i].s, rc);
        if (C[i].ok) TU_CHECK(a == C[i].a && b == C[i].b, "'%s' -> %d, %d", C[i].s, a, b);
        else TU_CHECK(a == -7 && b == -7, "'%s' refused but wrote %d, %d", C[i].s, a, b);
    }
}

/* The loud forms print exactly one line. */
static void test_message(void)
{
    FILE *saved = stderr, *f = tmpfile();
    TU_CHECK(f != NULL, "tmpfile");
    if (!f) return;
    stderr = f;
    int w, h, x, y, n;
    int r1 = cvrd_opt_size("bench", "--size", "500x500junk", 1, 8192, &w, &h);
    int r2 = cvrd_opt_xy("render", "--trace", "1,2x", 0, 8191, &x, &y);
    int r3 = cvrd_opt_int("serve", "--threads", "0", 1, 256, &n);
    stderr = saved;
    TU_CHECK(r1 == -1 && r2 == -1 && r3 == -1, "loud forms refuse (%d %d %d)", r1, r2, r3);
    char buf[512] = "";
    rewind(f);
    size_t got = fread(buf, 1, sizeof buf - 1, f);
    buf[got] = '\0';
    fclose(f);
    int lines = 0;
    for (const char *p = buf; *p; p++) lines += *p == '\n';
    TU_CHECK(lines == 3, "one line each, got: %s", buf);
    TU_CHECK(strstr(buf, "cvrd bench: --size needs WxH") && strstr(buf, "'500x500junk'"), "size message: %s", buf);
    TU_CHECK(strstr(buf, "cvrd render: --trace needs X,Y") && strstr(buf, "'1,2x'"), "xy message: %s", buf);
}

int main(void)
{
    test_whole();
    test_pairs();
    test_message();
    return tu_summary("test_opt");
}
