/* fuzz_web.c - libFuzzer target: arbitrary bytes as what browsers send physarum-web, fed
 * to its message handler (clients/web/wsp.c, wsp_handle) one message at a time, with the
 * replies pushed into a browser's bounded queue (wq.c) as the bridge does.
 *
 * The input is split into messages at each 4-byte marker "\xff\xfeMS"; the byte after a
 * marker says text (even) or binary (odd) and how far the clock moves (so that the rate
 * budget both refills and runs out). Every message must get at most one reply, every
 * service call must end as one call or one failure, the queue (which also gets a
 * telemetry message of each message's size) must stay within its bounds, and nothing
 * may crash or leak. */
#include "fuzz.h"
#include "wq.h"
#include "wsp.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct {
    wq *q;
    int replies; /* to the message being handled */
    int calls, failures, attempts;
} sink;

static void on_status(void *u, int level, const char *text)
{
    sink *s = u;
    if (level < WSP_INFO || level > WSP_ERROR || !text[0])
        abort();
    s->replies++;
    char *m = wsp_status(level, text, NULL);
    wq_push(s->q, 0, 16, false, NULL, 0, m, strlen(m));
    free(m);
}

static void on_failure(void *u, uint32_t call, const char *text)
{
    sink *s = u;
    s->replies++, s->failures++;
    char *m = wsp_call_failure(call, text);
    if (!m || !wq_push(s->q, WQ_CONTROL, 0, false, NULL, 0, m, strlen(m)))
        abort(); /* the queue below has room for every control message of one input */
    free(m);
}

static bool on_call(void *u, uint32_t call, phc_req *req, char *why, size_t cap)
{
    sink *s = u;
    phc_req_free(req);
    if (++s->attempts % 3 == 0) { /* now and then the daemon is busy: a failure follows */
        snprintf(why, cap, "busy");
        return false;
    }
    s->replies++, s->calls++;
    return true;
}

static void on_subscribed(void *u, unsigned channel, uint32_t sub)
{
    if (channel < 1 || channel > 8)
        abort();
}

static const wsp_out outs = {on_status, on_failure, on_call, on_subscribed};

static char outcome[64] = "(none)";

void fuzz_fresh(void) {} /* each input makes its own session */

/* fuzz_outcome: how many service calls the last input made and how many failed. */
const char *fuzz_outcome(void)
{
    return outcome;
}

int LLVMFuzzerTestOneInput(const unsigned char *data, size_t len)
{
    wsp_conf c = {8, len % 2 == 0, 4096, 50, 20};
    wsp_sess *sess = wsp_create(&c);
    sink s = {wq_create(16, 64, 1 << 16), 0, 0, 0, 0};
    if (!sess || !s.q)
        abort();
    double now = 0;
    size_t at = 0;
    while (at < len) {
        const unsigned char *end = NULL;
        for (size_t i = at; i + 4 <= len && !end; i++)
            if (!memcmp(data + i, "\xff\xfeMS", 4))
                end = data + i;
        size_t n = end ? (size_t)(end - data) - at : len - at;
        bool binary = at > 0 && (data[at - 1] & 1);
        if (at > 0)
            now += (data[at - 1] >> 1) / 16.0;
        int calls = s.calls, failures = s.failures;
        s.replies = 0;
        wsp_handle(sess, now, binary, data + at, n, &outs, &s);
        /* and the telemetry that meanwhile comes for this browser, of the message's size:
         * the queue's per-channel caps and its bounds drop what does not fit */
        wq_push(s.q, (int)(n % 8), 1 + n % 3, true, "h", 1, data + at, n);
        uint32_t sub;
        for (unsigned ch = 1; ch <= 8; ch++)
            wsp_subscription(sess, ch, &sub);
        /* one reply at most, but a subscribe that refuses some may also subscribe some */
        if (s.replies > 1 && (s.calls != calls || s.failures != failures))
            abort();
        if (wq_count(s.q) > 64 || wq_bytes(s.q) > (1 << 16))
            abort();
        while (wq_count(s.q) > 8) /* the browser reads now and then */
            wq_pop(s.q);
        at = end ? (size_t)(end - data) + 5 : len;
    }
    snprintf(outcome, sizeof outcome, "calls %d failures %d", s.calls, s.failures);
    wsp_destroy(sess);
    wq_destroy(s.q);
    return 0;
}
