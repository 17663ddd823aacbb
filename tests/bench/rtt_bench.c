/* rtt_bench.c - command round trips against a running physarumd: N client threads, each
 * sending M requests one after another (status, attract with a short expiry, get, list),
 * timing each reply. Prints one JSON line: requests, errors, p50, p99 and max in ms.
 * A C client, so the figures are the daemon's and not a scripting runtime's. An error is
 * a reply that is missing, not one map (phc_reply_parse), or not "ok": true; the reply is
 * decoded, not judged by a byte at a fixed offset (a status reply of 18 fields starts
 * with a map16 header, and was once counted as an error for it).
 *
 * Usage: rtt_bench ENDPOINT CLIENTS REQUESTS_PER_CLIENT
 */
#include "phc.h"

#include <msgpack.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <zmq.h>

typedef struct {
    void *ctx;
    const char *endpoint;
    int k, n;
    double *times;
    int errors;
} job;

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + ts.tv_nsec * 1e-9;
}

static void pack_request(msgpack_sbuffer *sb, int k, int i)
{
    msgpack_packer pk;
    msgpack_packer_init(&pk, sb, msgpack_sbuffer_write);
    static const char *const cmds[] = {"status", "attract", "get", "list"};
    const char *cmd = cmds[i % 4];
    int extra = i % 4 == 1 ? 3 : i % 4 == 2 ? 1 : 0;
    msgpack_pack_map(&pk, 1 + extra);
    msgpack_pack_str_with_body(&pk, "cmd", 3);
    msgpack_pack_str_with_body(&pk, cmd, strlen(cmd));
    if (i % 4 == 1) {
        msgpack_pack_str_with_body(&pk, "x", 1);
        msgpack_pack_int(&pk, 20 + k);
        msgpack_pack_str_with_body(&pk, "y", 1);
        msgpack_pack_int(&pk, 20);
        msgpack_pack_str_with_body(&pk, "expires", 7);
        msgpack_pack_int(&pk, 5);
    } else if (i % 4 == 2) {
        msgpack_pack_str_with_body(&pk, "name", 4);
        msgpack_pack_str_with_body(&pk, "pID", 3);
    }
}

/* reply_ok: data[0..len) is one map saying "ok": true. */
static bool reply_ok(const void *data, size_t len)
{
    ph_msg why;
    phc_reply *r = data ? phc_reply_parse(data, len, &why) : NULL;
    bool ok = r && phc_reply_ok(r, &why);
    phc_reply_free(r);
    return ok;
}

static void *client(void *arg)
{
    job *j = arg;
    void *s = zmq_socket(j->ctx, ZMQ_DEALER);
    int linger = 0, timeout = 10000;
    zmq_setsockopt(s, ZMQ_LINGER, &linger, sizeof linger);
    zmq_setsockopt(s, ZMQ_RCVTIMEO, &timeout, sizeof timeout);
    zmq_connect(s, j->endpoint);
    for (int i = 0; i < j->n; i++) {
        msgpack_sbuffer sb;
        msgpack_sbuffer_init(&sb);
        pack_request(&sb, j->k, i);
        double t = now();
        zmq_send(s, sb.data, sb.size, 0);
        zmq_msg_t m;
        zmq_msg_init(&m);
        int got = zmq_msg_recv(&m, s, 0);
        j->times[i] = now() - t;
        msgpack_sbuffer_destroy(&sb);
        j->errors += !reply_ok(got >= 0 ? zmq_msg_data(&m) : NULL, got >= 0 ? (size_t)got : 0);
        zmq_msg_close(&m);
    }
    zmq_close(s);
    return NULL;
}

static int cmp(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

int main(int argc, char **argv)
{
    if (argc != 4) {
        fprintf(stderr, "usage: rtt_bench ENDPOINT CLIENTS REQUESTS_PER_CLIENT\n");
        return 2;
    }
    int clients = atoi(argv[2]), n = atoi(argv[3]);
    if (clients < 1 || clients > 256 || n < 1 || n > 1000000) {
        fprintf(stderr, "rtt_bench: 1..256 clients, 1..1000000 requests each\n");
        return 2;
    }
    void *ctx = zmq_ctx_new();
    pthread_t *th = calloc(clients, sizeof *th);
    job *jobs = calloc(clients, sizeof *jobs);
    double *all = calloc((size_t)clients * n, sizeof *all);
    for (int k = 0; k < clients; k++) {
        jobs[k] = (job){ctx, argv[1], k, n, all + (size_t)k * n, 0};
        pthread_create(&th[k], NULL, client, &jobs[k]);
    }
    int errors = 0;
    for (int k = 0; k < clients; k++) {
        pthread_join(th[k], NULL);
        errors += jobs[k].errors;
    }
    size_t total = (size_t)clients * n;
    qsort(all, total, sizeof *all, cmp);
    printf("{\"bench\":\"daemon_round_trip\",\"clients\":%d,\"requests\":%zu,\"errors\":%d,"
           "\"p50_ms\":%.3f,\"p99_ms\":%.3f,\"max_ms\":%.3f}\n",
           clients, total, errors, all[total / 2] * 1e3, all[(size_t)(total * 0.99)] * 1e3,
           all[total - 1] * 1e3);
    zmq_ctx_term(ctx);
    free(th), free(jobs), free(all);
    return 0;
}
