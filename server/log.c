/* log.c - leveled, timestamped lines on stderr.  A line is formatted into a
 * local buffer and written with one fputs under the stdio lock, so lines
 * from concurrent connection threads never interleave. */
#include "log.h"

#include <stdarg.h>
#include <stdatomic.h>
#include <stdio.h>
#include <string.h>
#include <sys/time.h>
#include <time.h>

static atomic_int g_level = CVR_LOG_INFO;
static const char *const NAMES[] = { "error", "warn", "info", "debug" };

int cvr_log_parse_level(const char *s)
{
    for (int i = 0; i < 4; i++)
        if (!strcmp(s, NAMES[i])) return i;
    if (!strcmp(s, "warning")) return CVR_LOG_WARN;
    return -1;
}

void cvr_log_set_level(cvr_log_level_t level) { atomic_store(&g_level, (int)level); }
int cvr_log_enabled(cvr_log_level_t level) { return (int)level <= atomic_load(&g_level); }

static void emit(cvr_log_level_t level, const char *fmt, va_list ap)
{
    char line[1024];
    struct timeval tv;
    struct tm tm;
    gettimeofday(&tv, NULL);
    gmtime_r(&tv.tv_sec, &tm);
    int n = (int)strftime(line, sizeof line, "%Y-%m-%dT%H:%M:%S", &tm);
    n += snprintf(line + n, sizeof line - (size_t)n, ".%03dZ %-5s ", (int)(tv.tv_usec / 1000),
                  NAMES[level]);
    if (n < (int)sizeof line) vsnprintf(line + n, sizeof line - (size_t)n, fmt, ap);
    size_t len = strlen(line);
    if (len > sizeof line - 2) len = sizeof line - 2;
    line[len] = '\n';
    line[len + 1] = '\0';
    flockfile(stderr);
    fputs(line, stderr);
    fflush(stderr);
    funlockfile(stderr);
}

void cvr_log(cvr_log_level_t level, const char *fmt, ...)
{
    if (!cvr_log_enabled(level)) return;
    va_list ap;
    va_start(ap, fmt);
    emit(level, fmt, ap);
    va_end(ap);
}

static void emit_args(cvr_log_level_t level, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    emit(level, fmt, ap);
    va_end(ap);
}

void cvr_log_request(const char *method, const char *path, int status, unsigned long long bytes,
                     double ms)
{
    if (!cvr_log_enabled(CVR_LOG_INFO)) return;
    /* Paths come from the network: print at most 200 chars, no controls. */
    char safe[201];
    size_t i = 0;
    for (; path && path[i] && i < 200; i++) {
        unsigned char c = (unsigned char)path[i];
        safe[i] = (c < 0x20 || c == 0x7f) ? '?' : (char)c;
    }
    safe[i] = '\0';
    emit_args(CVR_LOG_INFO, "%s %s %d %lluB %.1fms", method, safe, status, bytes, ms);
}
