/* soak.c - physarum-soak: a long run of a free-running physarumd with stimuli added,
 * moved, changed and removed all the while, watching memory and blob identities.
 *
 *   physarum-soak --pid PID [--endpoint E] [--lcm-url U] [--prefix P]
 *                 [--steps 1000000] [--seed 1]
 *
 * Checks, on every BLOBS message received over LCM: ids are unique within a message;
 * an id that has disappeared never comes back; a new id is larger than every id seen
 * before (ids are never reused); a parent or absorbed id is older than the blob. On the
 * command side: every request is answered, stimulus ids are unique and increasing, and
 * at the end the daemon holds exactly the stimuli the soak believes it holds. The
 * daemon's resident memory (VmRSS of PID) is sampled once the run is warm and at the
 * end; it must not grow by more than 10 % + 2 MiB (with PHYSARUM_SOAK_RSS_REPORT_ONLY=1,
 * as under AddressSanitizer, it is only reported). Exit 0 only if every check held.
 * Output: one JSON object of figures.
 */
#include "proto.h"

#include "physarum_blobs_t.h"

#include <inttypes.h>
#include <lcm/lcm.h>
#include <msgpack.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <zmq.h>

#define MAX_HELD 48
#define MAX_IDS (1u << 22) /* blob ids tracked (a 10^6-step soak makes a few thousand) */

typedef struct {
    const char *endpoint, *lcm_url, *prefix;
    long pid;
    int64_t steps;
    uint64_t seed;
} options;

typedef struct {
    uint8_t *state; /* per blob id: 0 never seen, 1 alive in the last message, 2 gone */
    uint32_t max_id;
    int64_t messages, blobs_seen, violations, splits, fusions;
    char first[200];
} ids;

typedef struct {
    void *sock;
    uint64_t rng;
    uint32_t held[MAX_HELD];
    int nheld;
    uint32_t last_stim;
    int64_t added, removed, changed, refused, requests;
    int64_t violations;
    char first[200];
} churn;

static options opt;

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + ts.tv_nsec * 1e-9;
}

static uint64_t next_rand(uint64_t *s)
{
    *s += 0x9e3779b97f4a7c15ULL;
    uint64_t z = *s;
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
    return z ^ (z >> 31);
}

static long rss_kb(long pid)
{
    char path[64], line[256];
    snprintf(path, sizeof path, "/proc/%ld/status", pid);
    FILE *f = fopen(path, "r");
    long kb = -1;
    while (f && fgets(line, sizeof line, f))
        if (!strncmp(line, "VmRSS:", 6))
            kb = atol(line + 6);
    if (f)
        fclose(f);
    return kb;
}

/* ---- blob identities ----------------------------------------------------------------- */

static void violation(ids *d, const char *what, uint32_t id)
{
    if (!d->violations++)
        snprintf(d->first, sizeof d->first, "%s (id %u)", what, id);
}

static void on_blobs(const lcm_recv_buf_t *rb, const char *ch, const physarum_blobs_t *m, void *u)
{
    ids *d = u;
    d->messages++;
    uint32_t old_max = d->max_id;
    for (int i = 0; i < m->nblobs; i++) {
        const physarum_blob_t *b = &m->blobs[i];
        uint32_t id = (uint32_t)b->id;
        d->blobs_seen++;
        if (b->id <= 0 || id >= MAX_IDS) {
            violation(d, "id out of range", id);
            continue;
        }
        if (d->state[id] == 3)
            violation(d, "id twice in one message", id);
        else if (d->state[id] == 2)
            violation(d, "an id that had gone came back", id);
        else if (id <= old_max && d->state[id] == 0)
            violation(d, "a new id not above every earlier id", id);
        if (b->parent && (uint32_t)b->parent >= id)
            violation(d, "parent not older than its blob", id);
        for (int k = 0; k < b->nabsorbed; k++)
            if ((uint32_t)b->absorbed[k] >= MAX_IDS || (uint32_t)b->absorbed[k] == id)
                violation(d, "absorbed id not an earlier blob", id);
        if (d->state[id] == 0) {
            d->splits += b->parent != 0;
            d->fusions += b->nabsorbed;
        }
        d->state[id] = 3; /* in this message */
        if (id > d->max_id)
            d->max_id = id;
    }
    for (uint32_t id = 1; id <= d->max_id; id++)
        d->state[id] = d->state[id] == 3 ? 1 : d->state[id] == 1 ? 2 : d->state[id];
}

/* ---- requests ------------------------------------------------------------------------ */

static void kv_str(msgpack_packer *pk, const char *k, const char *v)
{
    msgpack_pack_str_with_body(pk, k, strlen(k));
    msgpack_pack_str_with_body(pk, v, strlen(v));
}

static void kv_num(msgpack_packer *pk, const char *k, double v)
{
    msgpack_pack_str_with_body(pk, k, strlen(k));
    msgpack_pack_double(pk, v);
}

static void fail(churn *c, const char *what)
{
    if (!c->violations++)
        snprintf(c->first, sizeof c->first, "%s", what);
}

/* call sends one request and unpacks its reply into u; false if none came. The
 * unpacked strings point into m, which the caller closes when done with u. */
static bool call(churn *c, msgpack_sbuffer *sb, zmq_msg_t *m, msgpack_unpacked *u)
{
    c->requests++;
    zmq_send(c->sock, sb->data, sb->size, 0);
    zmq_msg_init(m);
    bool ok = zmq_msg_recv(m, c->sock, 0) >= 0;
    size_t off = 0;
    ok = ok &&
         msgpack_unpack_next(u, zmq_msg_data(m), zmq_msg_size(m), &off) == MSGPACK_UNPACK_SUCCESS;
    if (!ok)
        fail(c, "a request got no reply within 10 s");
    return ok;
}

static bool reply_ok(const msgpack_object *o)
{
    const msgpack_object *ok = proto_field(o, "ok");
    return ok && ok->type == MSGPACK_OBJECT_BOOLEAN && ok->via.boolean;
}

static void add_stimulus(churn *c)
{
    msgpack_sbuffer sb;
    msgpack_sbuffer_init(&sb);
    msgpack_packer pk;
    msgpack_packer_init(&pk, &sb, msgpack_sbuffer_write);
    double x = 10 + (double)(next_rand(&c->rng) % 180), y = 10 + (double)(next_rand(&c->rng) % 180);
    int kind = (int)(next_rand(&c->rng) % 4);
    double expires = next_rand(&c->rng) % 3 ? 0 : 200 + (double)(next_rand(&c->rng) % 2000);
    if (kind < 2) {
        msgpack_pack_map(&pk, 5), kv_str(&pk, "cmd", "attract");
        kv_num(&pk, "x", x), kv_num(&pk, "y", y), kv_num(&pk, "radius", kind * 3);
    } else if (kind == 2) {
        msgpack_pack_map(&pk, 7), kv_str(&pk, "cmd", "irradiate");
        kv_num(&pk, "x", x), kv_num(&pk, "y", y), kv_num(&pk, "w", 8), kv_num(&pk, "h", 8);
        kv_num(&pk, "weight", 0.3);
    } else {
        msgpack_pack_map(&pk, 7), kv_str(&pk, "cmd", "irradiate"), kv_str(&pk, "shape", "disc");
        kv_num(&pk, "x", x), kv_num(&pk, "y", y), kv_num(&pk, "r", 5), kv_num(&pk, "weight", 0.3);
    }
    kv_num(&pk, "expires", expires);
    msgpack_unpacked u;
    msgpack_unpacked_init(&u);
    zmq_msg_t m;
    if (call(c, &sb, &m, &u)) {
        const msgpack_object *id = proto_field(&u.data, "stimulus");
        if (!reply_ok(&u.data)) {
            c->refused++; /* the total limit, with other clients' stimuli: allowed */
        } else if (!id || id->type != MSGPACK_OBJECT_POSITIVE_INTEGER ||
                   id->via.u64 <= c->last_stim) {
            fail(c, "a stimulus id not above the previous one");
        } else {
            c->last_stim = (uint32_t)id->via.u64;
            c->added++;
            if (!expires) /* expiring ones remove themselves */
                c->held[c->nheld++] = c->last_stim;
        }
    }
    msgpack_unpacked_destroy(&u);
    zmq_msg_close(&m);
    msgpack_sbuffer_destroy(&sb);
}

/* touch_stimulus moves, changes or removes a held stimulus. */
static void touch_stimulus(churn *c)
{
    int which = (int)(next_rand(&c->rng) % (uint64_t)c->nheld);
    int op = (int)(next_rand(&c->rng) % 3);
    msgpack_sbuffer sb;
    msgpack_sbuffer_init(&sb);
    msgpack_packer pk;
    msgpack_packer_init(&pk, &sb, msgpack_sbuffer_write);
    if (op == 0) {
        msgpack_pack_map(&pk, 2), kv_str(&pk, "cmd", "remove");
    } else if (op == 1) {
        msgpack_pack_map(&pk, 4), kv_str(&pk, "cmd", "move");
        kv_num(&pk, "x", 10 + (double)(next_rand(&c->rng) % 180));
        kv_num(&pk, "y", 10 + (double)(next_rand(&c->rng) % 180));
    } else {
        msgpack_pack_map(&pk, 3), kv_str(&pk, "cmd", "change");
        kv_num(&pk, "expires", 0);
    }
    kv_num(&pk, "stimulus", c->held[which]);
    msgpack_unpacked u;
    msgpack_unpacked_init(&u);
    zmq_msg_t m;
    if (call(c, &sb, &m, &u)) {
        if (!reply_ok(&u.data))
            fail(c, "a held stimulus could not be moved, changed or removed");
        else if (op == 0) {
            c->held[which] = c->held[--c->nheld];
            c->removed++;
        } else {
            c->changed++;
        }
    }
    msgpack_unpacked_destroy(&u);
    zmq_msg_close(&m);
    msgpack_sbuffer_destroy(&sb);
}

/* status returns the daemon's step and its count of stimuli owned by "soak". */
static int64_t status(churn *c, int *owned)
{
    char req[] = "\x81\xa3" /* not const: msgpack_sbuffer holds a char * (call only reads it) */
                 "cmd\xa4list";
    msgpack_sbuffer sb = {sizeof req - 1, req, 0};
    msgpack_unpacked u;
    msgpack_unpacked_init(&u);
    int64_t step = -1;
    zmq_msg_t m;
    if (call(c, &sb, &m, &u)) {
        const msgpack_object *st = proto_field(&u.data, "step"),
                             *list = proto_field(&u.data, "stimuli");
        step = st ? (int64_t)st->via.u64 : -1;
        *owned = 0;
        for (uint32_t i = 0; list && list->type == MSGPACK_OBJECT_ARRAY && i < list->via.array.size;
             i++) {
            char owner[32] = "";
            const msgpack_object *o = proto_field(&list->via.array.ptr[i], "owner"),
                                 *e = proto_field(&list->via.array.ptr[i], "expires");
            if (o)
                proto_obj_str(o, owner, sizeof owner);
            *owned += !strcmp(owner, "soak") && e && e->via.u64 == 0;
        }
    }
    msgpack_unpacked_destroy(&u);
    zmq_msg_close(&m);
    return step;
}

/* ---- main ---------------------------------------------------------------------------- */

static int parse(int argc, char **argv)
{
    opt = (options){
        "tcp://127.0.0.1:7700", "udpm://239.255.76.67:7667?ttl=0", "PHYSARUM_", 0, 1000000, 1};
    for (int i = 1; i + 1 < argc; i += 2) {
        const char *a = argv[i], *v = argv[i + 1];
        char *end = NULL;
        if (!strcmp(a, "--endpoint"))
            opt.endpoint = v;
        else if (!strcmp(a, "--lcm-url"))
            opt.lcm_url = v;
        else if (!strcmp(a, "--prefix"))
            opt.prefix = v;
        else if (!strcmp(a, "--pid"))
            opt.pid = strtol(v, &end, 10);
        else if (!strcmp(a, "--steps"))
            opt.steps = strtoll(v, &end, 10);
        else if (!strcmp(a, "--seed"))
            opt.seed = strtoull(v, &end, 10);
        else
            return -1;
        if (end && (*end || end == v))
            return -1;
    }
    return argc % 2 == 1 && opt.pid > 0 && opt.steps > 0 ? 0 : -1;
}

int main(int argc, char **argv)
{
    if (parse(argc, argv)) {
        fprintf(stderr, "usage: physarum-soak --pid PID [--endpoint E] [--lcm-url U] "
                        "[--prefix P] [--steps N] [--seed S]\n");
        return 2;
    }
    lcm_t *lcm = lcm_create(opt.lcm_url);
    if (!lcm) {
        fprintf(stderr, "physarum-soak: LCM could not start on %s\n", opt.lcm_url);
        return 1;
    }
    ids d = {calloc(MAX_IDS, 1), 0, 0, 0, 0, 0, 0, ""};
    char ch[96];
    snprintf(ch, sizeof ch, "%sBLOBS", opt.prefix);
    physarum_blobs_t_subscription_t *sub = physarum_blobs_t_subscribe(lcm, ch, on_blobs, &d);
    physarum_blobs_t_subscription_set_queue_capacity(sub, 10000);
    void *ctx = zmq_ctx_new();
    churn c = {.sock = zmq_socket(ctx, ZMQ_DEALER), .rng = opt.seed * 7919 + 1};
    int linger = 0, timeout = 10000;
    zmq_setsockopt(c.sock, ZMQ_LINGER, &linger, sizeof linger);
    zmq_setsockopt(c.sock, ZMQ_RCVTIMEO, &timeout, sizeof timeout);
    zmq_setsockopt(c.sock, ZMQ_ROUTING_ID, "soak", 4);
    zmq_connect(c.sock, opt.endpoint);

    int owned = 0;
    int64_t start = status(&c, &owned), step = start, warm_at = start + opt.steps / 20;
    long rss_start = -1, rss_end = -1, rss_max = 0;
    double t0 = now_s();
    while (step >= 0 && step - start < opt.steps && !c.violations) {
        if (c.nheld < MAX_HELD / 2 || (c.nheld < MAX_HELD && next_rand(&c.rng) % 2))
            add_stimulus(&c);
        if (c.nheld)
            touch_stimulus(&c);
        lcm_handle_timeout(lcm, 2); /* also paces the churn: about 300 changes a second */
        if (c.requests % 64 == 0) {
            step = status(&c, &owned);
            long kb = rss_kb(opt.pid);
            rss_max = kb > rss_max ? kb : rss_max;
            if (rss_start < 0 && step >= warm_at)
                rss_start = kb;
        }
    }
    double secs = now_s() - t0;
    for (int i = 0; i < 50; i++) /* the last descriptors */
        lcm_handle_timeout(lcm, 10);
    step = status(&c, &owned);
    rss_end = rss_kb(opt.pid);
    if (owned != c.nheld)
        fail(&c, "the daemon's stimuli differ from those the soak holds");
    bool flat = rss_start > 0 && rss_end > 0 && rss_end <= rss_start * 1.10 + 2048;
    /* Under AddressSanitizer freed memory waits in a 256 MB quarantine, so RSS grows by
     * design: .ci/sanitize asks for the figures only (LeakSanitizer checks leaks). */
    const char *only_report = getenv("PHYSARUM_SOAK_RSS_REPORT_ONLY");
    bool rss_ok = flat || (only_report && *only_report == '1');
    printf("{\"steps\":%" PRId64 ",\"seconds\":%.1f,\"steps_per_s\":%.0f,"
           "\"rss_kb\":{\"start\":%ld,\"end\":%ld,\"max\":%ld,\"flat\":%s},"
           "\"requests\":%" PRId64 ",\"stimuli\":{\"added\":%" PRId64 ",\"removed\":%" PRId64
           ",\"changed\":%" PRId64 ",\"refused\":%" PRId64 ",\"held\":%d,\"daemon_holds\":%d},"
           "\"blobs\":{\"messages\":%" PRId64 ",\"descriptors\":%" PRId64 ",\"max_id\":%u,"
           "\"splits\":%" PRId64 ",\"fusions\":%" PRId64 "},"
           "\"violations\":%" PRId64 ",\"first_violation\":\"%s\"}\n",
           step - start, secs, (step - start) / secs, rss_start, rss_end, rss_max,
           flat ? "true" : "false", c.requests, c.added, c.removed, c.changed, c.refused, c.nheld,
           owned, d.messages, d.blobs_seen, d.max_id, d.splits, d.fusions,
           d.violations + c.violations, c.first[0] ? c.first : d.first);
    physarum_blobs_t_unsubscribe(lcm, sub);
    lcm_destroy(lcm);
    zmq_close(c.sock);
    zmq_ctx_term(ctx);
    bool clean =
        rss_ok && !c.violations && !d.violations && d.messages > 0 && step - start >= opt.steps;
    free(d.state);
    return clean ? 0 : 1;
}
