/* log.h - plain timestamped lines on stderr, with a level:
 * 2026-12-13T00:06:13.123Z INFO message */
#ifndef LOG_H
#define LOG_H

#include <stdint.h>

typedef enum { LOG_DEBUG, LOG_INFO, LOG_WARN, LOG_ERROR } log_level;

/* log_set_level drops messages below level (default LOG_INFO). */
void log_set_level(log_level level);

void log_msg(log_level level, const char *fmt, ...) __attribute__((format(printf, 2, 3)));

#define log_info(...) log_msg(LOG_INFO, __VA_ARGS__)
#define log_warn(...) log_msg(LOG_WARN, __VA_ARGS__)
#define log_error(...) log_msg(LOG_ERROR, __VA_ARGS__)
#define log_debug(...) log_msg(LOG_DEBUG, __VA_ARGS__)

/* A kind of line that peers cause once each (a client's stimuli released as it leaves, a
 * barrier member dropped with its connection) comes as fast as peers come and go: 20,000
 * peers that each placed a light and left wrote 20,000 lines, 1.7 MB, at 170 KB/s. Such a
 * kind is paced: LOG_PACE_BURST lines at once, then one a second, the count of those left
 * out said with the next written (what they said is on EVENTS and in the journal too).
 * A log_pace starts zeroed; the one thread that logs the kind owns it. */
#define LOG_PACE_BURST 20
typedef struct {
    double tokens, last; /* lines that may be written now, and when that was reckoned */
    uint64_t skipped;    /* lines left out since the last written */
} log_pace;

/* log_paced writes the line if p allows one now, else counts it. */
void log_paced(log_pace *p, log_level level, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));

/* log_pace_flush says how many lines of `what` were left out, once p allows a line: call
 * it now and then, so that the count of a flood that ended is not left unsaid. */
void log_pace_flush(log_pace *p, log_level level, const char *what);

#endif
