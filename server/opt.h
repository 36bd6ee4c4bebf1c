/* opt.h - option values of the cvrd subcommands (serve, render, bench):
 * whole numbers in a range, WxH image sizes and X,Y pixel coordinates.
 *
 * Every form is strict: the whole argument must be the value (no spaces,
 * no '+', no trailing junk such as "500x500junk" or "1,2x"), a number that
 * overflows is refused, and so is one outside [lo, hi].  The cvrd_parse_*
 * functions only answer (0, or -1 with the outputs untouched); the
 * cvrd_opt_* ones also print one line "cvrd CMD: OPT needs ..., got 'S'"
 * to stderr, after which the command exits 2.
 */
#ifndef CVRD_OPT_H
#define CVRD_OPT_H

int cvrd_parse_ll(const char *s, long long lo, long long hi, long long *out);
/* "WxH", each side in [lo, hi]. */
int cvrd_parse_size(const char *s, int lo, int hi, int *w, int *h);
/* "X,Y", each in [lo, hi]. */
int cvrd_parse_xy(const char *s, int lo, int hi, int *x, int *y);

int cvrd_opt_ll(const char *cmd, const char *opt, const char *s, long long lo, long long hi,
                long long *out);
int cvrd_opt_int(const char *cmd, const char *opt, const char *s, int lo, int hi, int *out);
int cvrd_opt_size(const char *cmd, const char *opt, const char *s, int lo, int hi, int *w, int *h);
int cvrd_opt_xy(const char *cmd, const char *opt, const char *s, int lo, int hi, int *x, int *y);

#endif
