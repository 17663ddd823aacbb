/* srv.c - the ROUTER socket: receiving requests, envelopes, replies, queued steps. */
#include "srv.h"

#include "cmd.h"
#include "log.h"

#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <zmq.h>

#define MAX_FRAMES 4     /* identity, delimiter, body; more is a malformed request */
#define BATCH 256        /* requests handled per poll before the model steps again */
#define MAX_CLIENTS 4096 /* distinct clients remembered for the status count */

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
} client_seen;

struct srv {
    void *ctx, *sock;
    const cfg_t *cfg;
    waiting *head, *tail;
    client_seen *clients;
    uint32_t nclients;
};

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + ts.tv_nsec * 1e-9;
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
        zmq_setsockopt(s->sock, ZMQ_SNDHWM, &hwm, sizeof hwm) ||
        zmq_bind(s->sock, cfg->endpoint) != 0) {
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

static void note_client(srv_t *s, const char *name)
{
    double t = now_s();
    uint32_t oldest = 0;
    for (uint32_t i = 0; i < s->nclients; i++) {
        if (!strcmp(s->clients[i].name, name)) {
            s->clients[i].seen = t;
            return;
        }
        if (s->clients[i].seen < s->clients[oldest].seen)
            oldest = i;
    }
    uint32_t slot = s->nclients < MAX_CLIENTS ? s->nclients++ : oldest;
    snprintf(s->clients[slot].name, sizeof s->clients[slot].name, "%s", name);
    s->clients[slot].seen = t;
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
    note_client(s, name);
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

void srv_poll(srv_t *s, physd *d, long timeout_ms)
{
    zmq_pollitem_t item = {s->sock, 0, ZMQ_POLLIN, 0};
    if (zmq_poll(&item, 1, timeout_ms) <= 0)
        return;
    for (int i = 0; i < BATCH; i++) {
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
