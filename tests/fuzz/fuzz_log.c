/* fuzz_log.c - libFuzzer target: arbitrary bytes as an lcm-logger log, read by the
 * client library's reader (clients/lib/phc_log.c, physarum-snap --log) and each event's
 * data decoded as telemetry of the type its channel names, as physarum-snap does.
 *
 * The reader takes a path, so each input becomes a memory file (memfd_create: a regular
 * file, with no disk behind it) opened through /proc/self/fd. */
#define _GNU_SOURCE /* memfd_create */
#include "fuzz.h"
#include "phc.h"

#include <stdio.h>
#include <string.h>
#include <sys/mman.h>
#include <unistd.h>

static const char *outcome = "(none)";
static char summary[96];

void fuzz_fresh(void) {}

/* "no log" when the reader refuses the file, else the events read, skipped and whether
 * the log ended inside one ("read 2, skipped 1, cut"). */
const char *fuzz_outcome(void)
{
    return outcome;
}

/* decode_event decodes an event's data as the type its channel's suffix names (the
 * daemon's channels are PREFIX_FLUX, PREFIX_BLOBS and PREFIX_STIMULI), as
 * physarum-snap does with what it reads. */
static void decode_event(const phc_log_event *ev)
{
    static const struct {
        const char *suffix;
        phc_type type;
    } kinds[] = {{"_FLUX", PHC_FLUX_FRAME}, {"_BLOBS", PHC_BLOBS}, {"_STIMULI", PHC_STIMULI}};
    size_t n = strlen(ev->channel);
    for (size_t i = 0; i < sizeof kinds / sizeof kinds[0]; i++) {
        size_t k = strlen(kinds[i].suffix);
        phc_msg m;
        if (n >= k && !strcmp(ev->channel + n - k, kinds[i].suffix) &&
            phc_lcm_decode(kinds[i].type, ev->data, ev->len, &m, NULL) == PH_OK)
            phc_lcm_release(kinds[i].type, &m);
    }
}

int LLVMFuzzerTestOneInput(const unsigned char *data, size_t len)
{
    outcome = "no log";
    int fd = memfd_create("fuzz_log", 0);
    if (fd < 0)
        return 0;
    char path[64];
    snprintf(path, sizeof path, "/proc/self/fd/%d", fd);
    ph_msg msg;
    phc_log *l = write(fd, data, len) == (ssize_t)len ? phc_log_open(path, &msg) : NULL;
    close(fd);
    if (!l)
        return 0;
    long read = 0;
    phc_log_event ev;
    while (phc_log_next(l, &ev) == 1) {
        read++;
        decode_event(&ev);
    }
    snprintf(summary, sizeof summary, "read %ld, skipped %ld%s", read, phc_log_skipped(l),
             phc_log_cut(l) ? ", cut" : "");
    outcome = summary;
    phc_log_close(l);
    return 0;
}
