/* load.c - physarum-load: many clients at once against a running physarumd, checking
 * every reply and cross-checking the EVENTS channel, then printing the figures.
 *
 *   physarum-load [--endpoint E] [--lcm-url U] [--prefix P] [--clients 32]
 *                 [--requests 2000] [--lockstep 8] [--window 8] [--seed 1]
 *
 * Each client thread sends its own deterministic mix of valid and invalid requests
 * (status, attract, remove, irradiate, get, set, blobs, list, frame; a missing field,
 * an unknown command, bytes that are not msgpack, a step while running). The first
 * --lockstep clients wait for each reply before the next request; the others keep
 * --window requests in flight. Every request must get exactly one reply, in order,
 * with its id and the expected outcome; every state-changing request (and every
 * unparsable one) must appear exactly once on EVENTS. Exit status 0 only if nothing
 * was lost, duplicated or wrong. Output: one JSON object of figures.
 */
#include "proto.h"

#include "physarum_event_t.h"
#include "physarum_status_t.h"

#include <inttypes.h>
#include <lcm/lcm.h>
#include <math.h>
#include <msgpack.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <zmq.h>

#define MAX_CLIENTS 256
#define OWN_MAX 16 /* stimuli a client keeps at once, below max_stimuli_per_client */

typedef enum {
    K_STATUS,
    K_ATTRACT,
    K_REMOVE,
    K_IRRADIATE,
    K_GET,
    K_SET,
    K_BLOBS,
    K_LIST,
    K_FRAME,
    K_MISSING,
    K_UNKNOWN,
    K_GARBAGE,
    K_STEP,
    K_NKINDS
} kind;

/* The mix, in percent; the remove share rises when a client holds many stimuli. */
static const int mix[K_NKINDS] = {14, 16, 14, 4, 8, 4, 6, 6, 4, 8, 5, 5, 6};
static const char *const kind_names[K_NKINDS] = {
    "status", "attract", "remove",  "irradiate", "get",     "set", "blobs",
    "list",   "frame",   "missing", "unknown",   "garbage", "step"};
/* The reply each kind must get: NULL = ok, else the error code. */
static const char *const expected_error[K_NKINDS] = {
    NULL,           NULL,         NULL,       NULL, NULL, NULL, NULL, NULL, NULL, "missing_field",
    "unknown_name", "bad_format", "bad_state"};
/* Kinds the daemon publishes on EVENTS (state-changing, or not even a known command). */
static const bool evented[K_NKINDS] = {false, true,  true, true, false, true, false,
                                       false, false, true, true, true,  true};

typedef struct {
    int64_t id; /* -1: garbage, no id */
    kind k;
    double sent;
    uint32_t stim; /* for remove: which */
} pending;

typedef struct {
    int index;
    char name[32];
    int requests, window;
    uint64_t rng;
    double *rtt;
    int nrtt;
    uint32_t own[OWN_MAX];
    int nown;
    /* results */
    int replies, wrong, lost, dup_or_stray;
    int expected_events;
    int by_kind[K_NKINDS];
    char first_error[200];
} client;

typedef struct {
    const char *endpoint, *lcm_url, *prefix;
    int clients, requests, lockstep, window;
    double pace; /* requests/s per client; 0 = as fast as replies come */
    uint64_t seed;
} options;

static void *zctx;
static options opt;

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + ts.tv_nsec * 1e-9;
}

static void sleep_s(double s)
{
    nanosleep(&(struct timespec){(time_t)s, (long)(fmod(s, 1) * 1e9)}, NULL);
}

static uint64_t next_rand(uint64_t *s)
{
    *s += 0x9e3779b97f4a7c15ULL;
    uint64_t z = *s;
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
    return z ^ (z >> 31);
}

/* ---- requests ------------------------------------------------------------------------ */

static kind pick(client *c)
{
    int r = (int)(next_rand(&c->rng) % 100), acc = 0;
    kind k = K_STATUS;
    for (int i = 0; i < K_NKINDS; i++) {
        acc += mix[i];
        if (r < acc) {
            k = (kind)i;
            break;
        }
    }
    if (k == K_ATTRACT && c->nown >= OWN_MAX)
        k = K_REMOVE;
    if (k == K_REMOVE && c->nown == 0)
        k = K_ATTRACT;
    return k;
}

static void kv_str(msgpack_packer *pk, const char *k, const char *v)
{
    msgpack_pack_str_with_body(pk, k, strlen(k));
    msgpack_pack_str_with_body(pk, v, strlen(v));
}

static void kv_int(msgpack_packer *pk, const char *k, int64_t v)
{
    msgpack_pack_str_with_body(pk, k, strlen(k));
    msgpack_pack_int64(pk, v);
}

/* pack writes request p; for remove it takes the client's oldest stimulus. */
static void pack(client *c, pending *p, msgpack_sbuffer *sb)
{
    msgpack_packer pk;
    msgpack_packer_init(&pk, sb, msgpack_sbuffer_write);
    int x = 20 + (int)(next_rand(&c->rng) % 200), y = 20 + (int)(next_rand(&c->rng) % 200);
    switch (p->k) {
    case K_ATTRACT:
        msgpack_pack_map(&pk, 5), kv_str(&pk, "cmd", "attract"), kv_int(&pk, "x", x);
        kv_int(&pk, "y", y), kv_int(&pk, "radius", 2);
        break;
    case K_REMOVE:
        p->stim = c->own[0];
        memmove(c->own, c->own + 1, (size_t)--c->nown * sizeof *c->own);
        msgpack_pack_map(&pk, 3), kv_str(&pk, "cmd", "remove"), kv_int(&pk, "stimulus", p->stim);
        break;
    case K_IRRADIATE:
        msgpack_pack_map(&pk, 7), kv_str(&pk, "cmd", "irradiate"), kv_int(&pk, "x", x);
        kv_int(&pk, "y", y), kv_int(&pk, "w", 4), kv_int(&pk, "h", 4);
        kv_int(&pk, "expires", 1); /* gone by the next step: the arena stays unlit */
        break;
    case K_GET:
        msgpack_pack_map(&pk, 3), kv_str(&pk, "cmd", "get"), kv_str(&pk, "name", "pID");
        break;
    case K_SET:
        msgpack_pack_map(&pk, 4), kv_str(&pk, "cmd", "set"), kv_str(&pk, "name", "depT");
        kv_int(&pk, "value", 5);
        break;
    case K_FRAME:
        msgpack_pack_map(&pk, 3), kv_str(&pk, "cmd", "frame"), kv_int(&pk, "downsample", 8);
        break;
    case K_MISSING:
        msgpack_pack_map(&pk, 3), kv_str(&pk, "cmd", "attract"), kv_int(&pk, "x", x);
        break;
    case K_UNKNOWN:
        msgpack_pack_map(&pk, 2), kv_str(&pk, "cmd", "explode");
        break;
    case K_STEP:
        msgpack_pack_map(&pk, 3), kv_str(&pk, "cmd", "step"), kv_int(&pk, "n", 1);
        break;
    case K_GARBAGE:
        msgpack_sbuffer_write(sb, "\xc1\xc1garbage", 9);
        return;
    default:
        msgpack_pack_map(&pk, 2), kv_str(&pk, "cmd", kind_names[p->k]);
        break;
    }
    kv_int(&pk, "id", p->id);
}

/* ---- replies ------------------------------------------------------------------------- */

static void wrong(client *c, const char *fmt, const char *a, const char *b)
{
    c->wrong++;
    if (!c->first_error[0])
        snprintf(c->first_error, sizeof c->first_error, fmt, a, b);
}

/* check matches one reply against the oldest request in flight. */
static void check(client *c, const pending *p, const char *data, size_t len)
{
    msgpack_unpacked u;
    msgpack_unpacked_init(&u);
    size_t off = 0;
    if (msgpack_unpack_next(&u, data, len, &off) != MSGPACK_UNPACK_SUCCESS ||
        u.data.type != MSGPACK_OBJECT_MAP) {
        wrong(c, "%s: reply is not a map%s", kind_names[p->k], "");
        msgpack_unpacked_destroy(&u);
        return;
    }
    const msgpack_object *ok = proto_field(&u.data, "ok"), *id = proto_field(&u.data, "id");
    const msgpack_object *err = proto_field(&u.data, "error");
    char code[32] = "";
    if (err)
        proto_obj_str(err, code, sizeof code);
    bool is_ok = ok && ok->type == MSGPACK_OBJECT_BOOLEAN && ok->via.boolean;
    bool id_ok = p->id < 0 ? id == NULL
                           : id && id->type == MSGPACK_OBJECT_POSITIVE_INTEGER &&
                                 (int64_t)id->via.u64 == p->id;
    const char *want = expected_error[p->k];
    if (!id_ok)
        wrong(c, "%s: reply for another request (order or id) %s", kind_names[p->k], "");
    else if (want ? is_ok || strcmp(code, want) : !is_ok)
        wrong(c, "%s: got error '%s'", kind_names[p->k], code);
    else if (p->k == K_ATTRACT) {
        const msgpack_object *s = proto_field(&u.data, "stimulus");
        if (s && s->type == MSGPACK_OBJECT_POSITIVE_INTEGER && c->nown < OWN_MAX)
            c->own[c->nown++] = (uint32_t)s->via.u64;
    }
    msgpack_unpacked_destroy(&u);
}

/* ---- a client ------------------------------------------------------------------------ */

static bool receive_one(client *c, void *s, pending *q, int *head, int inflight)
{
    zmq_msg_t m;
    zmq_msg_init(&m);
    if (zmq_msg_recv(&m, s, 0) < 0) {
        zmq_msg_close(&m);
        return false;
    }
    double t = now_s();
    if (inflight == 0) {
        c->dup_or_stray++;
    } else {
        pending *p = &q[*head % c->window];
        check(c, p, zmq_msg_data(&m), zmq_msg_size(&m));
        c->rtt[c->nrtt++] = (t - p->sent) * 1e3;
        c->replies++;
        (*head)++;
    }
    zmq_msg_close(&m);
    return true;
}

static void send_one(client *c, void *s, pending *p, int n)
{
    p->k = pick(c);
    /* A remove waits for the attract replies that give it ids. */
    if (p->k == K_REMOVE && c->nown == 0)
        p->k = K_STATUS;
    p->id = p->k == K_GARBAGE ? -1 : (int64_t)c->index * 10000000 + n;
    msgpack_sbuffer sb;
    msgpack_sbuffer_init(&sb);
    pack(c, p, &sb);
    c->by_kind[p->k]++;
    c->expected_events += evented[p->k];
    p->sent = now_s();
    zmq_send(s, sb.data, sb.size, 0);
    msgpack_sbuffer_destroy(&sb);
}

static void *run_client(void *arg)
{
    client *c = arg;
    void *s = zmq_socket(zctx, ZMQ_DEALER);
    int linger = 0, timeout = 10000;
    zmq_setsockopt(s, ZMQ_LINGER, &linger, sizeof linger);
    zmq_setsockopt(s, ZMQ_RCVTIMEO, &timeout, sizeof timeout);
    zmq_setsockopt(s, ZMQ_ROUTING_ID, c->name, strlen(c->name));
    zmq_connect(s, opt.endpoint);
    pending *q = calloc((size_t)c->window, sizeof *q);
    int sent = 0, head = 0;
    double next_send = now_s();
    while (head < c->requests) {
        double t = now_s();
        bool can_send = sent < c->requests && sent - head < c->window;
        if (can_send && t >= next_send) {
            send_one(c, s, &q[sent % c->window], sent);
            sent++;
            next_send = opt.pace > 0 ? fmax(next_send + 1.0 / opt.pace, t - 1.0) : t;
            continue;
        }
        if (sent == head) { /* nothing in flight: wait for the next send */
            sleep_s(next_send - t);
            continue;
        }
        /* Wait for a reply, but not past the next send; 10 s of silence is a loss. */
        long ms = can_send ? (long)ceil((next_send - t) * 1e3) : 10000;
        zmq_pollitem_t it = {s, 0, ZMQ_POLLIN, 0};
        if (zmq_poll(&it, 1, ms) > 0)
            receive_one(c, s, q, &head, sent - head);
        else if (!can_send) {
            c->lost = sent - head;
            break;
        }
    }
    /* Anything more would be a duplicate. */
    int brief = 300;
    zmq_setsockopt(s, ZMQ_RCVTIMEO, &brief, sizeof brief);
    while (receive_one(c, s, q, &head, 0)) {
    }
    free(q);
    zmq_close(s);
    return NULL;
}

/* ---- the events channel -------------------------------------------------------------- */

typedef struct {
    lcm_t *lcm;
    atomic_bool stop;
    int64_t count[MAX_CLIENTS];
    int64_t other;
    uint8_t *seen; /* per (client, request): how many times on EVENTS */
    int64_t step;  /* the last status step */
    double step_time;
    int64_t duplicates;
} listener;

static int client_of(const char *name)
{
    int k;
    char tail;
    if (sscanf(name, "load-%d%c", &k, &tail) != 1 || k < 0 || k >= opt.clients)
        return -1;
    return k;
}

static void on_event(const lcm_recv_buf_t *rb, const char *ch, const physarum_event_t *m, void *u)
{
    listener *l = u;
    int k = client_of(m->client);
    if (k < 0) {
        l->other++;
        return;
    }
    /* Rejections beyond the daemon's per-second allowance arrive counted, one event per
     * client a second (PROTOCOL.md, EVENTS). */
    const char *counted = strstr(m->args, "\"rejected\":");
    if (!strcmp(m->result, "rejected") && counted) {
        l->count[k] += atoll(counted + 11);
        return;
    }
    l->count[k]++;
    const char *at = strstr(m->args, "\"id\":");
    if (!at)
        return; /* garbage: counted, no id to match */
    long long id = atoll(at + 5);
    long long i = id - (long long)k * 10000000;
    if (i >= 0 && i < opt.requests && l->seen[(size_t)k * opt.requests + i]++)
        l->duplicates++;
}

static void on_status(const lcm_recv_buf_t *rb, const char *ch, const physarum_status_t *m, void *u)
{
    listener *l = u;
    l->step = m->step;
    l->step_time = now_s();
}

static void *listen_thread(void *arg)
{
    listener *l = arg;
    while (!atomic_load(&l->stop))
        lcm_handle_timeout(l->lcm, 100);
    return NULL;
}

/* ---- figures ------------------------------------------------------------------------- */

static int by_value(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static double pct(const double *v, int n, double p)
{
    return n ? v[(int)fmin(n - 1, floor(p * n))] : 0;
}

/* daemon_step asks the daemon for its step count. */
static int64_t daemon_step(void)
{
    void *s = zmq_socket(zctx, ZMQ_DEALER);
    int linger = 0, timeout = 5000;
    zmq_setsockopt(s, ZMQ_LINGER, &linger, sizeof linger);
    zmq_setsockopt(s, ZMQ_RCVTIMEO, &timeout, sizeof timeout);
    zmq_connect(s, opt.endpoint);
    zmq_send(s,
             "\x81\xa3"
             "cmd\xa6status",
             12, 0);
    char buf[4096];
    int n = zmq_recv(s, buf, sizeof buf, 0);
    int64_t step = -1;
    msgpack_unpacked u;
    msgpack_unpacked_init(&u);
    size_t off = 0;
    if (n > 0 && msgpack_unpack_next(&u, buf, (size_t)(n < 4096 ? n : 4096), &off) ==
                     MSGPACK_UNPACK_SUCCESS) {
        const msgpack_object *st = proto_field(&u.data, "step");
        step = st ? (int64_t)st->via.u64 : -1;
    }
    msgpack_unpacked_destroy(&u);
    zmq_close(s);
    return step;
}

static int parse_int(const char *flag, const char *v, int lo, int hi, int *out)
{
    char *end;
    long x = v ? strtol(v, &end, 10) : 0;
    if (!v || *end || x < lo || x > hi) {
        fprintf(stderr, "physarum-load: %s needs an integer in [%d, %d]\n", flag, lo, hi);
        return -1;
    }
    *out = (int)x;
    return 0;
}

static int parse(int argc, char **argv)
{
    opt = (options){"tcp://127.0.0.1:7700",
                    "udpm://239.255.76.67:7667?ttl=0",
                    "PHYSARUM_",
                    32,
                    2000,
                    8,
                    8,
                    0,
                    1};
    for (int i = 1; i < argc; i += 2) { /* every option takes a value */
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        int seed = 0, rc = 0;
        if (!strcmp(a, "--endpoint") && v)
            opt.endpoint = v;
        else if (!strcmp(a, "--lcm-url") && v)
            opt.lcm_url = v;
        else if (!strcmp(a, "--prefix") && v)
            opt.prefix = v;
        else if (!strcmp(a, "--clients"))
            rc = parse_int(a, v, 1, MAX_CLIENTS, &opt.clients);
        else if (!strcmp(a, "--requests"))
            rc = parse_int(a, v, 1, 1000000, &opt.requests);
        else if (!strcmp(a, "--lockstep"))
            rc = parse_int(a, v, 0, MAX_CLIENTS, &opt.lockstep);
        else if (!strcmp(a, "--window"))
            rc = parse_int(a, v, 1, 1000, &opt.window);
        else if (!strcmp(a, "--pace") && v && (opt.pace = atof(v)) >= 0 && opt.pace <= 1e6)
            ;
        else if (!strcmp(a, "--seed"))
            rc = parse_int(a, v, 0, 1 << 30, &seed), opt.seed = (uint64_t)seed;
        else {
            fprintf(stderr, "usage: physarum-load [--endpoint E] [--lcm-url U] [--prefix P] "
                            "[--clients N] [--requests N] [--lockstep N] [--window N] "
                            "[--pace REQUESTS_PER_S] [--seed S]\n");
            return -1;
        }
        if (rc)
            return -1;
    }
    return 0;
}

static void report(client *cs, listener *l, double idle, double loaded, double secs)
{
    int n = 0, replies = 0, wrongs = 0, lost = 0, dups = 0, ls_n = 0;
    int64_t expected = 0, events = 0, mismatched = 0;
    for (int k = 0; k < opt.clients; k++)
        n += cs[k].nrtt;
    double *all = malloc((size_t)(n ? n : 1) * sizeof *all),
           *ls = malloc((size_t)(n ? n : 1) * sizeof *ls);
    n = 0;
    const char *first = "";
    for (int k = 0; k < opt.clients; k++) {
        client *c = &cs[k];
        memcpy(all + n, c->rtt, (size_t)c->nrtt * sizeof *all);
        n += c->nrtt;
        if (k < opt.lockstep)
            memcpy(ls + ls_n, c->rtt, (size_t)c->nrtt * sizeof *ls), ls_n += c->nrtt;
        replies += c->replies, wrongs += c->wrong, lost += c->lost, dups += c->dup_or_stray;
        expected += c->expected_events, events += l->count[k];
        mismatched += c->expected_events != l->count[k];
        if (!first[0] && c->first_error[0])
            first = c->first_error;
    }
    qsort(all, (size_t)n, sizeof *all, by_value);
    qsort(ls, (size_t)ls_n, sizeof *ls, by_value);
    printf("{\"clients\":%d,\"lockstep_clients\":%d,\"window\":%d,\"pace\":%g,\"requests\":%d,"
           "\"replies\":%d,\"wrong\":%d,\"lost\":%d,\"duplicated\":%d,"
           "\"events_expected\":%" PRId64 ",\"events_seen\":%" PRId64
           ",\"events_duplicated\":%" PRId64 ",\"clients_with_event_mismatch\":%" PRId64 ","
           "\"seconds\":%.2f,\"requests_per_s\":%.0f,"
           "\"rtt_ms\":{\"p50\":%.3f,\"p99\":%.3f,\"max\":%.3f},"
           "\"lockstep_rtt_ms\":{\"p50\":%.3f,\"p99\":%.3f,\"max\":%.3f},"
           "\"steps_per_s\":{\"idle\":%.0f,\"loaded\":%.0f,\"ratio\":%.3f},"
           "\"first_error\":\"%s\"}\n",
           opt.clients, opt.lockstep < opt.clients ? opt.lockstep : opt.clients, opt.window,
           opt.pace, opt.clients * opt.requests, replies, wrongs, lost, dups, expected, events,
           l->duplicates, mismatched, secs, replies / secs, pct(all, n, 0.5), pct(all, n, 0.99),
           n ? all[n - 1] : 0, pct(ls, ls_n, 0.5), pct(ls, ls_n, 0.99), ls_n ? ls[ls_n - 1] : 0,
           idle, loaded, idle > 0 ? loaded / idle : 0, first);
    free(all);
    free(ls);
}

int main(int argc, char **argv)
{
    if (parse(argc, argv))
        return 2;
    zctx = zmq_ctx_new();
    listener *l = calloc(1, sizeof *l);
    l->seen = calloc((size_t)opt.clients * opt.requests, 1);
    l->lcm = lcm_create(opt.lcm_url);
    if (!l->lcm) {
        fprintf(stderr, "physarum-load: LCM could not start on %s\n", opt.lcm_url);
        free(l->seen);
        free(l);
        return 1;
    }
    char ch[96];
    snprintf(ch, sizeof ch, "%sEVENTS", opt.prefix);
    physarum_event_t_subscription_t *se = physarum_event_t_subscribe(l->lcm, ch, on_event, l);
    /* LCM drops messages beyond a subscription's queue (30 by default): count them all. */
    physarum_event_t_subscription_set_queue_capacity(se, 1000000);
    snprintf(ch, sizeof ch, "%sSTATUS", opt.prefix);
    physarum_status_t_subscription_t *ss = physarum_status_t_subscribe(l->lcm, ch, on_status, l);
    pthread_t lt;
    pthread_create(&lt, NULL, listen_thread, l);
    double t_idle = now_s();
    int64_t s_idle = daemon_step();
    sleep_s(2.0);
    double t0 = now_s();
    int64_t s0 = daemon_step();
    double idle = (double)(s0 - s_idle) / (t0 - t_idle);
    client *cs = calloc((size_t)opt.clients, sizeof *cs);
    pthread_t th[MAX_CLIENTS];
    for (int k = 0; k < opt.clients; k++) {
        client *c = &cs[k];
        c->index = k, c->requests = opt.requests;
        c->window = k < opt.lockstep ? 1 : opt.window;
        c->rng = opt.seed * 1000003u + (uint64_t)k;
        c->rtt = calloc((size_t)opt.requests, sizeof *c->rtt);
        snprintf(c->name, sizeof c->name, "load-%d", k);
        pthread_create(&th[k], NULL, run_client, c);
    }
    for (int k = 0; k < opt.clients; k++)
        pthread_join(th[k], NULL);
    double t1 = now_s();
    int64_t s1 = daemon_step();
    double secs = t1 - t0 - 0.3; /* less each client's wait for stray replies */
    double loaded = (double)(s1 - s0) / secs;
    sleep_s(1.0); /* the last events arrive */
    atomic_store(&l->stop, true);
    pthread_join(lt, NULL);
    report(cs, l, idle, loaded, secs);
    bool clean = true;
    int64_t expected = 0, seen = 0;
    for (int k = 0; k < opt.clients; k++) {
        clean &= !cs[k].wrong && !cs[k].lost && !cs[k].dup_or_stray &&
                 cs[k].replies == opt.requests && cs[k].expected_events == l->count[k];
        expected += cs[k].expected_events, seen += l->count[k];
        free(cs[k].rtt);
    }
    clean &= l->duplicates == 0 && expected == seen;
    physarum_event_t_unsubscribe(l->lcm, se);
    physarum_status_t_unsubscribe(l->lcm, ss);
    lcm_destroy(l->lcm);
    free(l->seen);
    free(l);
    free(cs);
    zmq_ctx_term(zctx);
    return clean ? 0 : 1;
}
