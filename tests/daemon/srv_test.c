/* srv_test.c - the command socket (srv.c) with its watcher (wake.c), over real ZeroMQ on
 * loopback TCP: once no request has come for a while, srv_poll skips its system call,
 * and a request that comes then is still taken at the next srv_poll, not at the next
 * periodic real poll (10 ms on). */
#include "srv.h"
#include "tcase.h"

#include <stdlib.h>
#include <time.h>
#include <unistd.h>
#include <zmq.h>

static double mono_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + ts.tv_nsec * 1e-9;
}

/* ---- hooks: every request is answered "ok" at once ----------------------------------- */

static int requests;

static bool on_request(void *ctx, srv_call *call, const char *client, int conn, const char *data,
                       size_t len, msgpack_sbuffer *out)
{
    (void)ctx, (void)call, (void)client, (void)conn, (void)data, (void)len;
    requests++;
    msgpack_sbuffer_write(out, "ok", 2);
    return true;
}

static void on_reject(void *ctx, const char *client, ph_err code, const char *why,
                      msgpack_sbuffer *out)
{
    (void)ctx, (void)client, (void)code, (void)why;
    msgpack_sbuffer_write(out, "no", 2);
}

static void on_closed(void *ctx, int conn)
{
    (void)ctx, (void)conn;
}

static void on_release(void *ctx, const char *client, const char *why)
{
    (void)ctx, (void)client, (void)why;
}

static void on_refused(void *ctx, uint64_t n)
{
    (void)ctx, (void)n;
}

/* ---- a server and a client ----------------------------------------------------------- */

typedef struct {
    cfg_t *cfg;
    srv_t *srv;
    void *ctx, *client;
} rig;

static bool rig_open(rig *r)
{
    char text[160], ep[64];
    snprintf(ep, sizeof ep, "tcp://127.0.0.1:%d", 20000 + (int)(getpid() % 20000));
    snprintf(text, sizeof text, "{\"commands\": {\"endpoint\": \"%s\"}}", ep);
    ph_msg m;
    r->cfg = cfg_parse(text, strlen(text), "srv_test", ".", &m);
    r->srv = r->cfg ? srv_create(r->cfg, &m) : NULL;
    CHECKF(r->srv != NULL, "%s", m.text);
    if (!r->srv)
        return false;
    srv_hooks h = {NULL, on_request, on_reject, on_closed, on_release, on_refused};
    srv_set_hooks(r->srv, &h);
    r->ctx = zmq_ctx_new();
    r->client = zmq_socket(r->ctx, ZMQ_DEALER);
    int linger = 0;
    zmq_setsockopt(r->client, ZMQ_LINGER, &linger, sizeof linger);
    return zmq_connect(r->client, ep) == 0;
}

static void rig_close(rig *r)
{
    if (r->client)
        zmq_close(r->client);
    if (r->ctx)
        zmq_ctx_term(r->ctx);
    srv_destroy(r->srv);
    cfg_destroy(r->cfg);
}

/* ask sends one request and polls the server, as the daemon's loop does when it runs
 * flat out, until the request is taken; the seconds that took, or -1 after 2 s. */
static double ask(rig *r)
{
    int before = requests;
    double t0 = mono_s();
    zmq_send(r->client, "status", 6, 0);
    while (requests == before && mono_s() < t0 + 2.0)
        srv_poll(r->srv, 0, 0.001);
    double took = requests > before ? mono_s() - t0 : -1;
    char reply[8];
    CHECK(zmq_recv(r->client, reply, sizeof reply, 0) == 2); /* the reply came back */
    return took;
}

/* spin polls the server for s seconds; the calls made. */
static long spin(rig *r, double s)
{
    long calls = 0;
    for (double until = mono_s() + s; mono_s() < until; calls++)
        srv_poll(r->srv, 0, 0.001);
    return calls;
}

static void test_quiet_polls_are_skipped(void)
{
    rig r = {0};
    if (!rig_open(&r)) {
        rig_close(&r);
        return;
    }
    CHECK(ask(&r) >= 0);
    spin(&r, 0.02); /* past the 1 ms of quiet after which the watcher is armed */
    srv_stats a = srv_get_stats(r.srv);
    long calls = spin(&r, 0.1);
    srv_stats b = srv_get_stats(r.srv);
    uint64_t real = b.polls - a.polls, skipped = b.polls_skipped - a.polls_skipped;
    /* at most one real poll per 10 ms (REAL_POLL_S), and a few the watcher woke for */
    CHECKF(real <= 15 && skipped + real == (uint64_t)calls,
           "%ld calls in 0.1 s: %llu real, %llu skipped", calls, (unsigned long long)real,
           (unsigned long long)skipped);
    CHECKF(skipped > 1000, "only %llu polls skipped in 0.1 s", (unsigned long long)skipped);
    rig_close(&r);
}

static int by_value(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static void test_requests_seen_while_skipping(void)
{
    rig r = {0};
    if (!rig_open(&r)) {
        rig_close(&r);
        return;
    }
    double took[30];
    int late = 0, lost = 0;
    for (int i = 0; i < 30; i++) {
        spin(&r, 0.006 + 0.0005 * i); /* quiet: the watcher armed; at varied phases */
        took[i] = ask(&r);
        lost += took[i] < 0;
        late += took[i] > 0.009;
    }
    qsort(took, 30, sizeof took[0], by_value);
    /* a lost wake-up waits for the periodic poll: a median near 5 ms, up to 10 */
    CHECKF(lost == 0 && took[15] < 0.003 && late <= 2,
           "median %.2f ms, %d over 9 ms, %d never taken", took[15] * 1e3, late, lost);
    rig_close(&r);
}

int main(int argc, char **argv)
{
    static const tcase cases[] = {
        {"quiet_polls_are_skipped", test_quiet_polls_are_skipped},
        {"requests_seen_while_skipping", test_requests_seen_while_skipping},
        {NULL, NULL}};
    return tcase_main(cases, argc, argv);
}
