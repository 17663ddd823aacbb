/* srv.c - the ROUTER socket: receiving requests, envelopes, replies, queued steps. */
#include "srv.h"

#include "cmd.h"
#include "log.h"

#include <errno.h>
#include <inttypes.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <zmq.h>

#define MAX_FRAMES 4     /* identity, delimiter, body; more is a malformed request */
#define BATCH 256        /* requests handled per poll before the model steps again */
#define MAX_CLIENTS 4096 /* distinct clients remembered for the status count */
#define ZAP_ENDPOINT "inproc://zeromq.zap.01" /* fixed by the ZAP specification (RFC 27) */
#define MONITOR_ENDPOINT "inproc://physarum.monitor"
#define ZAP_DOMAIN "physarum"
#define LOGGED_REFUSALS 20 /* then one line per 1000, so a flood cannot flood the log */

typedef struct {
    zmq_msg_t env[MAX_FRAMES - 1];
    int nenv;
} envelope;

typedef struct waiting {
    envelope env;
    cmd_pending p;
    struct waiting *next;
} waiting;

typedef struct {
    char name[STIM_OWNER_MAX];
    double seen;
    int fd;        /* the connection its last request came on; -1 once it closed */
    bool released; /* its stimuli were released; cleared when it is heard again */
} client_seen;

struct srv {
    void *ctx, *sock;
    void *zap;     /* the ZAP handler's REP socket, when CURVE is on */
    void *monitor; /* PAIR receiving the ROUTER's connection events */
    const cfg_t *cfg;
    waiting *head, *tail;
    client_seen *clients;
    uint32_t nclients;
    uint64_t refused;
    double next_sweep; /* when to look for silent clients next */
};

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + ts.tv_nsec * 1e-9;
}

/* start_zap binds the ZAP handler before the ROUTER binds, so no handshake can happen
 * without it: libzmq admits every CURVE client when no handler is bound. */
static bool start_zap(srv_t *s)
{
    const cfg_t *cfg = s->cfg;
    int server = 1;
    s->zap = zmq_socket(s->ctx, ZMQ_REP);
    return s->zap && zmq_bind(s->zap, ZAP_ENDPOINT) == 0 &&
           !zmq_setsockopt(s->sock, ZMQ_CURVE_SERVER, &server, sizeof server) &&
           !zmq_setsockopt(s->sock, ZMQ_CURVE_SECRETKEY, cfg->curve_secret.z85, KEYS_Z85_LEN + 1) &&
           !zmq_setsockopt(s->sock, ZMQ_ZAP_DOMAIN, ZAP_DOMAIN, strlen(ZAP_DOMAIN));
}

/* start_monitor subscribes to the ROUTER's events: closed connections (to release a
 * client's stimuli) and failed handshakes (refusals to count). */
static bool start_monitor(srv_t *s)
{
    int events = ZMQ_EVENT_DISCONNECTED | ZMQ_EVENT_HANDSHAKE_FAILED_NO_DETAIL |
                 ZMQ_EVENT_HANDSHAKE_FAILED_PROTOCOL;
    if (zmq_socket_monitor(s->sock, MONITOR_ENDPOINT, events) != 0)
        return false;
    s->monitor = zmq_socket(s->ctx, ZMQ_PAIR);
    return s->monitor && zmq_connect(s->monitor, MONITOR_ENDPOINT) == 0;
}

srv_t *srv_create(const cfg_t *cfg, ph_msg *msg)
{
    srv_t *s = calloc(1, sizeof *s);
    if (!s || !(s->clients = calloc(MAX_CLIENTS, sizeof *s->clients))) {
        free(s);
        ph_fail(msg, PH_ENOMEM, "no memory for the command server");
        return NULL;
    }
    s->cfg = cfg;
    s->ctx = zmq_ctx_new();
    s->sock = s->ctx ? zmq_socket(s->ctx, ZMQ_ROUTER) : NULL;
    /* Protect memory with a hard cap well above the protocol's own limit, so a request
     * between the two still gets a proper "limit_exceeded" reply. */
    int64_t hard = (int64_t)cfg->max_message_bytes * 4 + 1024;
    int linger = 0, mandatory = 1, hwm = 10000;
    if (!s->sock || zmq_setsockopt(s->sock, ZMQ_MAXMSGSIZE, &hard, sizeof hard) ||
        zmq_setsockopt(s->sock, ZMQ_LINGER, &linger, sizeof linger) ||
        zmq_setsockopt(s->sock, ZMQ_ROUTER_MANDATORY, &mandatory, sizeof mandatory) ||
        zmq_setsockopt(s->sock, ZMQ_SNDHWM, &hwm, sizeof hwm) || !start_monitor(s)) {
        ph_fail(msg, PH_EIO, "cannot create the command socket: %s", zmq_strerror(zmq_errno()));
        srv_destroy(s);
        return NULL;
    }
    if (cfg->curve && !start_zap(s)) {
        ph_fail(msg, PH_EIO, "cannot start CURVE authentication: %s", zmq_strerror(zmq_errno()));
        srv_destroy(s);
        return NULL;
    }
    if (zmq_bind(s->sock, cfg->endpoint) != 0) {
        ph_fail(msg, PH_EIO, "cannot bind the command endpoint '%s': %s", cfg->endpoint,
                zmq_strerror(zmq_errno()));
        srv_destroy(s);
        return NULL;
    }
    return s;
}

static void envelope_close(envelope *e)
{
    for (int i = 0; i < e->nenv; i++)
        zmq_msg_close(&e->env[i]);
    e->nenv = 0;
}

void srv_destroy(srv_t *s)
{
    if (!s)
        return;
    while (s->head) {
        waiting *w = s->head;
        s->head = w->next;
        envelope_close(&w->env);
        free(w->p.id);
        free(w);
    }
    if (s->sock)
        zmq_close(s->sock);
    if (s->zap)
        zmq_close(s->zap);
    if (s->monitor)
        zmq_close(s->monitor);
    if (s->ctx)
        zmq_ctx_term(s->ctx);
    free(s->clients);
    free(s);
}

/* client_name makes a printable name of the identity frame: itself when printable (a
 * client may choose it with ZMQ_ROUTING_ID), else "c-" and hex. */
static void client_name(const zmq_msg_t *id, char *out, size_t cap)
{
    const unsigned char *b = zmq_msg_data((zmq_msg_t *)id);
    size_t n = zmq_msg_size((zmq_msg_t *)id);
    bool printable = n > 0 && n < cap;
    for (size_t i = 0; i < n && printable; i++)
        printable = b[i] > 32 && b[i] < 127;
    if (printable) {
        memcpy(out, b, n);
        out[n] = 0;
        return;
    }
    size_t o = (size_t)snprintf(out, cap, "c-");
    for (size_t i = 0; i < n && o + 2 < cap; i++)
        o += (size_t)snprintf(out + o, cap - o, "%02x", b[i]);
}

/* release gives up a client's stimuli, when the config asks for it (for controllers
 * that crash and leave a light burning). */
static void release(srv_t *s, physd *d, client_seen *c, const char *why)
{
    if (c->released)
        return;
    c->released = true;
    cmd_release(d, c->name, why);
}

static void serve_monitor(srv_t *s, physd *d);

/* note_client records that name was heard on descriptor fd, now. */
static void note_client(srv_t *s, physd *d, const char *name, int fd)
{
    double t = now_s();
    uint32_t oldest = 0, self = s->nclients;
    bool reused = false; /* another client was last heard on this descriptor */
    for (uint32_t i = 0; i < s->nclients; i++) {
        client_seen *c = &s->clients[i];
        if (!strcmp(c->name, name))
            self = i;
        else if (fd >= 0 && c->fd == fd)
            reused = true;
        if (c->seen < s->clients[oldest].seen)
            oldest = i;
    }
    /* That client's connection has closed and the kernel gave its number to this one.
     * libzmq queues a connection's DISCONNECTED event before it closes the descriptor,
     * so the event is already waiting: handle it now, or, read later, it would be taken
     * for this client's connection and release it. */
    if (reused)
        serve_monitor(s, d);
    if (self < s->nclients) {
        client_seen *c = &s->clients[self];
        c->seen = t, c->fd = fd, c->released = false;
        return;
    }
    uint32_t slot = s->nclients < MAX_CLIENTS ? s->nclients++ : oldest;
    client_seen *c = &s->clients[slot];
    /* A client forgotten to make room can no longer be watched: release it now. */
    if (slot == oldest && s->nclients == MAX_CLIENTS && c->name[0] &&
        (s->cfg->release_on_disconnect || s->cfg->release_after_s > 0))
        release(s, d, c, "forgotten (too many clients)");
    snprintf(c->name, sizeof c->name, "%s", name);
    c->seen = t, c->fd = fd, c->released = false;
}

/* sweep_silent releases the stimuli of clients silent for release_after_s. */
static void sweep_silent(srv_t *s, physd *d)
{
    double t = now_s();
    if (s->cfg->release_after_s <= 0 || t < s->next_sweep)
        return;
    s->next_sweep = t + 0.25;
    for (uint32_t i = 0; i < s->nclients; i++)
        if (t - s->clients[i].seen > s->cfg->release_after_s)
            release(s, d, &s->clients[i], "silent");
}

uint32_t srv_clients(srv_t *s)
{
    double t = now_s();
    uint32_t n = 0;
    for (uint32_t i = 0; i < s->nclients; i++)
        n += t - s->clients[i].seen < 60.0;
    return n;
}

/* send_reply sends the envelope then the body; a client that left is not an error. */
static void send_reply(srv_t *s, envelope *e, const msgpack_sbuffer *body)
{
    for (int i = 0; i < e->nenv; i++)
        if (zmq_msg_send(&e->env[i], s->sock, ZMQ_SNDMORE | ZMQ_DONTWAIT) < 0)
            goto gone;
    if (zmq_send(s->sock, body->data, body->size, ZMQ_DONTWAIT) < 0)
        goto gone;
    envelope_close(e);
    return;
gone:
    log_debug("reply dropped: %s", zmq_strerror(zmq_errno()));
    envelope_close(e);
}

/* receive reads one multipart message: all frames but the last into e, the last into
 * body. Returns false when nothing was waiting. */
static bool receive(srv_t *s, envelope *e, zmq_msg_t *body, bool *malformed)
{
    e->nenv = 0;
    *malformed = false;
    zmq_msg_init(body);
    if (zmq_msg_recv(body, s->sock, ZMQ_DONTWAIT) < 0) {
        zmq_msg_close(body);
        return false;
    }
    /* Frames arrive whole: once the first is here, the rest of the message is too. */
    while (zmq_msg_more(body)) {
        if (e->nenv == MAX_FRAMES - 1) {
            *malformed = true;
            zmq_msg_close(body);
        } else {
            e->env[e->nenv++] = *body;
        }
        zmq_msg_init(body);
        if (zmq_msg_recv(body, s->sock, 0) < 0)
            break;
    }
    if (e->nenv == 0)
        *malformed = true; /* ROUTER always prepends an identity; be safe anyway */
    return true;
}

static void enqueue(srv_t *s, envelope *e, const cmd_pending *p)
{
    waiting *w = calloc(1, sizeof *w);
    if (!w) {
        free(p->id);
        envelope_close(e);
        log_error("no memory to queue a step request; its client gets no reply");
        return;
    }
    w->env = *e;
    w->p = *p;
    if (s->tail)
        s->tail->next = w;
    else
        s->head = w;
    s->tail = w;
    e->nenv = 0; /* the frames now belong to the queue */
}

static void handle(srv_t *s, physd *d, envelope *e, zmq_msg_t *body, bool malformed)
{
    char name[STIM_OWNER_MAX] = "?";
    if (e->nenv)
        client_name(&e->env[0], name, sizeof name);
    note_client(s, d, name, zmq_msg_get(body, ZMQ_SRCFD));
    msgpack_sbuffer out;
    msgpack_sbuffer_init(&out);
    size_t len = zmq_msg_size(body);
    if (malformed) {
        cmd_reject(d, name, PH_EFORMAT, "a request is one frame after the envelope", &out);
    } else if (len > s->cfg->max_message_bytes) {
        char m[128];
        snprintf(m, sizeof m, "request of %zu bytes exceeds max_message_bytes %u", len,
                 s->cfg->max_message_bytes);
        cmd_reject(d, name, PH_ELIMIT, m, &out);
    } else {
        cmd_pending p = {0, NULL, 0};
        if (!cmd_execute(d, name, zmq_msg_data(body), len, &out, &p)) {
            enqueue(s, e, &p);
            msgpack_sbuffer_destroy(&out);
            return;
        }
    }
    if (e->nenv)
        send_reply(s, e, &out);
    msgpack_sbuffer_destroy(&out);
}

static void refused(srv_t *s, physd *d, const char *why, const char *who)
{
    d->refused = ++s->refused;
    d->status_dirty = true;
    if (s->refused <= LOGGED_REFUSALS || s->refused % 1000 == 0)
        log_warn("refused a client (%" PRIu64 " so far): %s %s", s->refused, why, who);
}

static bool key_allowed(const cfg_t *cfg, const keys_key *k)
{
    for (int i = 0; i < cfg->ncurve_allowed; i++)
        if (!memcmp(cfg->curve_allowed[i].z85, k->z85, KEYS_Z85_LEN))
            return true;
    return false;
}

/* zap_request: the frames of one ZAP request (RFC 27: version, request id, domain,
 * address, identity, mechanism, credentials); more than 8 are dropped. */
typedef struct {
    zmq_msg_t f[8];
    int n;
} zap_request;

static void zap_reply(srv_t *s, zap_request *q, const char *code, const char *text)
{
    zmq_send(s->zap, "1.0", 3, ZMQ_SNDMORE);
    if (q->n >= 2)
        zmq_send(s->zap, zmq_msg_data(&q->f[1]), zmq_msg_size(&q->f[1]), ZMQ_SNDMORE);
    else
        zmq_send(s->zap, "", 0, ZMQ_SNDMORE);
    zmq_send(s->zap, code, 3, ZMQ_SNDMORE);
    zmq_send(s->zap, text, strlen(text), ZMQ_SNDMORE);
    zmq_send(s->zap, "", 0, ZMQ_SNDMORE); /* user id */
    zmq_send(s->zap, "", 0, 0);           /* metadata */
}

static bool frame_is(zmq_msg_t *m, const char *text)
{
    return zmq_msg_size(m) == strlen(text) && !memcmp(zmq_msg_data(m), text, strlen(text));
}

static void zap_answer(srv_t *s, physd *d, zap_request *q)
{
    char peer[64] = "?";
    if (q->n >= 4)
        snprintf(peer, sizeof peer, "%.*s", (int)zmq_msg_size(&q->f[3]),
                 (const char *)zmq_msg_data(&q->f[3]));
    keys_key k = {""};
    bool curve = q->n == 7 && frame_is(&q->f[0], "1.0") && frame_is(&q->f[5], "CURVE") &&
                 zmq_msg_size(&q->f[6]) == 32;
    if (curve)
        zmq_z85_encode(k.z85, zmq_msg_data(&q->f[6]), 32);
    if (curve && key_allowed(s->cfg, &k)) {
        zap_reply(s, q, "200", "OK");
        log_debug("admitted %s with key %s", peer, k.z85);
        return;
    }
    char what[128];
    snprintf(what, sizeof what, "%s (key %s)", peer, curve ? k.z85 : "none");
    refused(s, d, "unlisted CURVE key from", what);
    zap_reply(s, q, "400", "key not allowed"); /* a REP socket must answer every request */
}

/* zap_receive reads one whole request if one is waiting; false if none is. */
static bool zap_receive(srv_t *s, zap_request *q)
{
    q->n = 0;
    for (int more = 1; more;) {
        zmq_msg_t m;
        zmq_msg_init(&m);
        if (zmq_msg_recv(&m, s->zap, q->n ? 0 : ZMQ_DONTWAIT) < 0) {
            zmq_msg_close(&m);
            break;
        }
        more = zmq_msg_more(&m);
        if (q->n < 8)
            q->f[q->n++] = m;
        else
            zmq_msg_close(&m);
    }
    return q->n > 0;
}

static void serve_zap(srv_t *s, physd *d)
{
    zap_request q;
    while (zap_receive(s, &q)) {
        zap_answer(s, d, &q);
        for (int i = 0; i < q.n; i++)
            zmq_msg_close(&q.f[i]);
    }
}

/* closed forgets a connection: its clients' fd, and their stimuli if so configured. */
static void closed(srv_t *s, physd *d, int fd)
{
    for (uint32_t i = 0; i < s->nclients; i++)
        if (s->clients[i].fd == fd) {
            s->clients[i].fd = -1;
            if (s->cfg->release_on_disconnect)
                release(s, d, &s->clients[i], "disconnected");
        }
}

/* next_event reads one monitor event (6 bytes: event, value; then an address frame);
 * false when none is waiting. */
static bool next_event(srv_t *s, uint16_t *event, uint32_t *value)
{
    zmq_msg_t m;
    zmq_msg_init(&m);
    bool got = zmq_msg_recv(&m, s->monitor, ZMQ_DONTWAIT) >= 0;
    *event = 0, *value = 0;
    if (got && zmq_msg_size(&m) == 6) {
        memcpy(event, zmq_msg_data(&m), 2);
        memcpy(value, (char *)zmq_msg_data(&m) + 2, 4);
    }
    while (got && zmq_msg_more(&m) && zmq_msg_recv(&m, s->monitor, 0) >= 0) {
    }
    zmq_msg_close(&m);
    return got;
}

static void serve_monitor(srv_t *s, physd *d)
{
    uint16_t event;
    uint32_t value;
    while (next_event(s, &event, &value)) {
        if (event == ZMQ_EVENT_DISCONNECTED)
            closed(s, d, (int)value);
        else if (event == ZMQ_EVENT_HANDSHAKE_FAILED_PROTOCOL ||
                 event == ZMQ_EVENT_HANDSHAKE_FAILED_NO_DETAIL)
            refused(s, d, "failed handshake:",
                    s->cfg->curve ? "no CURVE, a wrong server key, or garbage" : "not a ZMTP peer");
    }
}

void srv_poll(srv_t *s, physd *d, long timeout_ms, double budget_s)
{
    zmq_pollitem_t items[3] = {
        {s->sock, 0, ZMQ_POLLIN, 0}, {s->monitor, 0, ZMQ_POLLIN, 0}, {s->zap, 0, ZMQ_POLLIN, 0}};
    int n = zmq_poll(items, s->zap ? 3 : 2, timeout_ms);
    sweep_silent(s, d);
    if (n <= 0)
        return;
    if (s->zap && (items[2].revents & ZMQ_POLLIN))
        serve_zap(s, d);
    if (items[1].revents & ZMQ_POLLIN)
        serve_monitor(s, d);
    double until = now_s() + budget_s;
    for (int i = 0; i < BATCH && (items[0].revents & ZMQ_POLLIN) && (i == 0 || now_s() < until);
         i++) {
        envelope e;
        zmq_msg_t body;
        bool malformed;
        if (!receive(s, &e, &body, &malformed))
            break;
        handle(s, d, &e, &body, malformed);
        zmq_msg_close(&body);
        envelope_close(&e);
    }
    d->clients = srv_clients(s);
}

bool srv_want_step(const srv_t *s)
{
    return s->head != NULL;
}

void srv_stepped(srv_t *s, physd *d)
{
    waiting *w = s->head;
    if (!w || --w->p.remaining > 0)
        return;
    msgpack_sbuffer out;
    msgpack_sbuffer_init(&out);
    cmd_finish_step(d, &w->p, &out);
    send_reply(s, &w->env, &out);
    msgpack_sbuffer_destroy(&out);
    s->head = w->next;
    if (!s->head)
        s->tail = NULL;
    free(w);
}

void srv_drain(srv_t *s, physd *d, const char *why)
{
    while (s->head) {
        waiting *w = s->head;
        msgpack_sbuffer out;
        msgpack_sbuffer_init(&out);
        cmd_reject(d, "?", PH_ESTATE, why, &out);
        send_reply(s, &w->env, &out);
        msgpack_sbuffer_destroy(&out);
        free(w->p.id);
        s->head = w->next;
        free(w);
    }
    s->tail = NULL;
}
