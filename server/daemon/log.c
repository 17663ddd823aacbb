/* log.c - the daemon's log lines. */
#include "log.h"
#include "mono.h"

#include <inttypes.h>
#include <stdarg.h>
#include <stdio.h>
#include <time.h>

static log_level threshold = LOG_INFO;

void log_set_level(log_level level)
{
    threshold = level;
}

void log_msg(log_level level, const char *fmt, ...)
{
    static const char *const names[] = {"DEBUG", "INFO", "WARN", "ERROR"};
    if (level < threshold)
        return;
    struct timespec ts;
    clock_gettime(CLOCK_REALTIME, &ts);
    struct tm tm;
    gmtime_r(&ts.tv_sec, &tm);
    char stamp[32];
    strftime(stamp, sizeof stamp, "%Y-%m-%dT%H:%M:%S", &tm);
    char line[1024];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(line, sizeof line, fmt, ap);
    va_end(ap);
    /* One fprintf per line, so lines from a crash handler or a child never interleave. */
    fprintf(stderr, "%s.%03ldZ %s %s\n", stamp, ts.tv_nsec / 1000000, names[level], line);
}


/* pace_refill adds the tokens earned since p was last reckoned: one a second, at most a
 * burst; a fresh pace starts with a whole burst. */
static void pace_refill(log_pace *p)
{
    double now = mono_s();
    p->tokens = p->last > 0 ? p->tokens + (now - p->last) : LOG_PACE_BURST;
    if (p->tokens > LOG_PACE_BURST)
        p->tokens = LOG_PACE_BURST;
    p->last = now;
}

void log_paced(log_pace *p, log_level level, const char *fmt, ...)
{
    if (level < threshold)
        return;
    pace_refill(p);
    if (p->tokens < 1) {
        p->skipped++;
        return;
    }
    p->tokens -= 1;
    char line[900];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(line, sizeof line, fmt, ap);
    va_end(ap);
    if (p->skipped)
        log_msg(level, "%s (and %" PRIu64 " such lines not logged before it: %d at once, then one "
                "a second)", line, p->skipped, LOG_PACE_BURST);
    else
        log_msg(level, "%s", line);
    p->skipped = 0;
}

void log_pace_flush(log_pace *p, log_level level, const char *what)
{
    if (!p->skipped || level < threshold)
        return;
    pace_refill(p);
    if (p->tokens < 1)
        return;
    p->tokens -= 1;
    log_msg(level, "%" PRIu64 " lines of %s not logged (%d at once, then one a second)",
            p->skipped, what, LOG_PACE_BURST);
    p->skipped = 0;
}
