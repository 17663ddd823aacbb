/* mono.h - the daemon's one clock for rates, timeouts, buckets and pacing: the monotonic
 * clock in seconds, never the wall clock (which an operator or NTP may set back). */
#ifndef MONO_H
#define MONO_H

#include <time.h>

static inline double mono_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

#endif
