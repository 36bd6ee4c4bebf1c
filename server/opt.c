/* opt.c - strict option values (opt.h). */
#include "opt.h"

#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* A decimal whole number at s, ended by `stop` (or the end of the string
 * when stop is '\0'); *next points past it.  -1 on anything else. */
static int whole(const char *s, char stop, long long lo, long long hi, long long *out, const char **next)
{
    const char *d = s[0] == '-' ? s + 1 : s;
    if (*d < '0' || *d > '9') return -1;   /* strtoll would skip spaces and take '+' */
    char *end;
    errno = 0;
    long long v = strtoll(s, &end, 10);
    if (errno || *end != stop || v < lo || v > hi) return -1;
    *out = v;
    if (next) *next = stop ? end + 1 : end;
    return 0;
}

int cvrd_parse_ll(const char *s, long long lo, long long hi, long long *out)
{
    return whole(s, '\0', lo, hi, out, NULL);
}

static int pair(const char *s, char sep, int lo, int hi, int *a, int *b)
{
    long long x, y;
    const char *rest;
    if (whole(s, sep, lo, hi, &x, &rest) || whole(rest, '\0', lo, hi, &y, NULL)) return -1;
    *a = (int)x;
    *b = (int)y;
    return 0;
}

int cvrd_parse_size(const char *s, int lo, int hi, int *w, int *h) { return pair(s, 'x', lo, hi, w, h); }
int cvrd_parse_xy(const char *s, int lo, int hi, int *x, int *y) { return pair(s, ',', lo, hi, x, y); }

int cvrd_opt_ll(const char *cmd, const char *opt, const char *s, long long lo, long long hi,
                long long *out)
{
    if (!cvrd_parse_ll(s, lo, hi, out)) return 0;
    fprintf(stderr, "cvrd %s: %s needs a whole number in %lld..%lld, got '%s'\n", cmd, opt, lo, hi, s);
    return -1;
}

int cvrd_opt_int(const char *cmd, const char *opt, const char *s, int lo, int hi, int *out)
{
    long long v;
    if (cvrd_opt_ll(cmd, opt, s, lo, hi, &v)) return -1;
    *out = (int)v;
    return 0;
}

int cvrd_opt_size(const char *cmd, const char *opt, const char *s, int lo, int hi, int *w, int *h)
{
    if (!cvrd_parse_size(s, lo, hi, w, h)) return 0;
    fprintf(stderr, "cvrd %s: %s needs WxH with W and H in %d..%d, got '%s'\n", cmd, opt, lo, hi, s);
    return -1;
}

int cvrd_opt_xy(const char *cmd, const char *opt, const char *s, int lo, int hi, int *x, int *y)
{
    if (!cvrd_parse_xy(s, lo, hi, x, y)) return 0;
    fprintf(stderr, "cvrd %s: %s needs X,Y with X and Y in %d..%d, got '%s'\n", cmd, opt, lo, hi, s);
    return -1;
}
