/* log.h - the daemon's log: one line per event on stderr, with a UTC
 * timestamp and a level; requests get exactly one line each (method, path,
 * status, bytes, ms).  Thread-safe (one fprintf per line, stderr unbuffered
 * at line granularity).  Level names: error, warn, info, debug.
 */
#ifndef CVR_LOG_H
#define CVR_LOG_H

typedef enum { CVR_LOG_ERROR = 0, CVR_LOG_WARN, CVR_LOG_INFO, CVR_LOG_DEBUG } cvr_log_level_t;

/* Parse "error" / "warn" / "info" / "debug"; -1 if unknown. */
int  cvr_log_parse_level(const char *s);
void cvr_log_set_level(cvr_log_level_t level);
int  cvr_log_enabled(cvr_log_level_t level);

void cvr_log(cvr_log_level_t level, const char *fmt, ...) __attribute__((format(printf, 2, 3)));

/* The per-request line: "... info GET /v1/render 200 51234B 23.4ms". */
void cvr_log_request(const char *method, const char *path, int status, unsigned long long bytes,
                     double ms);

#endif
