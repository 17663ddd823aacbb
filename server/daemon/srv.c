/* srv.c - the ROUTER socket: receiving requests, envelopes, replies kept for later. */
#include "srv.h"
#include "mono.h"

#include "conn.h"
#include "hash.h"
#include "log.h"
#include "utf8.h"
#include "wake.h"

#include <errno.h>
#include <inttypes.h>
#include <malloc.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <zmq.h>

#define MAX_FRAMES 4     /* identity, delimiter, body; more is a malformed request */
#define BATCH 256        /* requests handled per poll before the model steps again */
#define MAX_CLIENTS 4096 /* client records kept at first; more only while all are live */
#define ZAP_ENDPOINT "inproc://zeromq.zap.01" /* fixed by the ZAP specification (RFC 27) */
#define MONITOR_ENDPOINT "inproc://physarum.monitor"
#define ZAP_DOMAIN "physarum"
#define LOGGED_REFUSALS 20 /* then one line per 1000, so a flood cannot flood the log */
#define CHECK_S 0.01       /* how often connections are measured (conn.h) */
#define CHECK_ALERT_S 0.002 /* ... while one may be holding an unfinished message */
/* A poll skipped because the watcher saw nothing (wake.h) is made anyway this long after
 * the last: what a request waits at worst should the watcher ever miss one. */
#define REAL_POLL_S 0.01
/* ... and it is armed once no request has come for QUIET_S: each arming wakes the
 * watcher, and clients sending back to back (a round trip apart, under 1 ms) would pay
 * two context switches a request on a machine whose CPUs they share. Until it is armed
 * the loop polls for real after each step, which costs the step (README): 5 ms after
 * each of 50 requests a second cost the daemon about 2 % of its steps. */
#define QUIET_S 0.001
#define TRIM_QUIET_S 0.5   /* memory freed by closed peers is returned once closing stops */
#define HELD_READER 65536  /* a client holding less at the last check is reading its replies */
/* Complete requests libzmq queues per connection before it stops reading it (the rest
 * wait in TCP): at most RCVHWM * max_message_bytes held for a client that pipelines. */
#define RCVHWM 8
#define HANDSHAKE_MS 5000 /* a peer that has not finished its handshake by then is closed */
/* Under CURVE (see the handover in srv_create): a connection's handshake and first
 * request come within this (the handshake alone may take HANDSHAKE_MS), and TCP
 * keepalive finds a peer gone in KEEPALIVE_IDLE_S + KEEPALIVE_COUNT x KEEPALIVE_INTVL_S.
 * Not ZMTP heartbeats: their PONGs are bytes received that no request explains, and
 * conn.h would count them as an unfinished message growing for as long as a client idles
 * (about 40 bytes a second under CURVE: 100 idle controllers past in_total in minutes). */
#define REQUEST_WITHIN_S 5.0
#define KEEPALIVE_IDLE_S 10
#define KEEPALIVE_INTVL_S 2
#define KEEPALIVE_COUNT 3
/* The kernel's send buffer per connection. Autotuned, it grows to 4 MiB for a peer that
 * does not read: kernel memory the budgets cannot see, per connection. */
#define SNDBUF (256 << 10)
#define SNDHWM 10000       /* replies queued per connection; their bytes are bounded too */

typedef struct {
    zmq_msg_t env[MAX_FRAMES - 1];
    int nenv;
} envelope;

/* A request whose reply waits (srv_keep): its envelope and connection. */
struct srv_kept {
    envelope env;
    int fd;
};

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
    srv_hooks hooks;
    client_seen *clients;
    uint32_t nclients, cap_clients;
    uint64_t refused;
    uint64_t revoked;        /* requests of revoked keys answered denied (srv_denied) */
    double next_revoked_log; /* when the next of them may be logged */
    double next_sweep;       /* when to look for silent clients next */
    conn_table *conns;
    struct zap_wait *zap_waits; /* ZAP replies held back (zap_reply) */
    uint32_t nzap_waits;
    double next_check;
    double next_count;  /* when to count recent clients again (status reads it) */
    uint32_t recent;    /* clients heard from in the last minute, as last counted */
    conn_limits lim;    /* the budgets, derived once from the config */
    double last_close; /* when a connection last closed */
    bool trim_due;     /* a peer's memory was freed: give it back to the system */
    /* The watcher (wake.h) lets a poll with nothing to wait for be skipped. A socket
     * operation may take libzmq's signal for a message from the watcher's eyes (a send
     * processes the socket's pending commands), so after any operation the next poll
     * is real: dirty. */
    wake_t *wake;
    bool dirty;
    double next_real; /* the loop polls for real at least this often, watcher or not */
    double last_busy; /* when a poll last found a request */
    uint64_t polls, polls_skipped; /* real polls made, and skipped (srv_stats) */
    double busy_s;                 /* spent handling requests by the last srv_poll */
};


static void serve_monitor(srv_t *s);

/* start_zap binds the ZAP handler before the ROUTER binds, so no handshake can happen
 * without it: libzmq admits every CURVE client when no handler is bound. Without CURVE
 * it admits every handshake (and would be where to refuse one before its first message). */
static bool start_zap(srv_t *s)
{
    const cfg_t *cfg = s->cfg;
    int server = 1;
    s->zap = zmq_socket(s->ctx, ZMQ_ROUTER); /* ROUTER: replies may wait (zap_reply) */
    if (!s->zap || zmq_bind(s->zap, ZAP_ENDPOINT) != 0)
        return false;
    if (cfg->curve &&
        (zmq_setsockopt(s->sock, ZMQ_CURVE_SERVER, &server, sizeof server) ||
         zmq_setsockopt(s->sock, ZMQ_CURVE_SECRETKEY, cfg->curve_secret.z85, KEYS_Z85_LEN + 1)))
        return false;
    return !zmq_setsockopt(s->sock, ZMQ_ZAP_DOMAIN, ZAP_DOMAIN, strlen(ZAP_DOMAIN));
}

/* start_monitor subscribes to the ROUTER's events: closed connections (to release a
 * client's stimuli) and failed handshakes (refusals to count). */
static bool start_monitor(srv_t *s)
{
    int events = ZMQ_EVENT_ACCEPTED | ZMQ_EVENT_DISCONNECTED |
                 ZMQ_EVENT_HANDSHAKE_FAILED_NO_DETAIL | ZMQ_EVENT_HANDSHAKE_FAILED_PROTOCOL;
    if (zmq_socket_monitor(s->sock, MONITOR_ENDPOINT, events) != 0)
        return false;
    s->monitor = zmq_socket(s->ctx, ZMQ_PAIR);
    return s->monitor && zmq_connect(s->monitor, MONITOR_ENDPOINT) == 0;
}

/* start_watcher hands the descriptors libzmq signals each socket's activity on to the
 * watcher (wake.h). */
static bool start_watcher(srv_t *s, ph_msg *msg)
{
    void *socks[3] = {s->sock, s->monitor, s->zap};
    int fds[3], n = 0;
    for (int i = 0; i < 3; i++) {
        size_t len = sizeof fds[n];
        if (!socks[i])
            continue;
        if (zmq_getsockopt(socks[i], ZMQ_FD, &fds[n], &len) != 0)
            return !ph_fail(msg, PH_EIO, "cannot watch the command socket: %s",
                            zmq_strerror(zmq_errno()));
        n++;
    }
    return (s->wake = wake_create(fds, n, msg)) != NULL;
}

/* limits divides commands.memory_budget_mib between the two kinds of bytes a peer
 * can make libzmq hold (conn.h). An unfinished message costs up to 32 times its wire
 * size (an empty frame is 2 bytes on the wire and a 64-byte zmq_msg_t in the queue), so
 * 1/128 of the budget on the wire is a quarter of it in memory, which leaves room for
 * what arrives between two checks (measured: the 10 ms between them let many parallel
 * floods reach 73 MiB with 1/64). Complete requests waiting to be read cost about their
 * wire size: all of them together get an eighth (8 MiB by default: 15 clients each
 * keeping RCVHWM requests of max_message_bytes in flight), and at least 4 such clients.
 * Unread replies get a quarter, and 1/16 per connection: a queued reply costs more than
 * its bytes (allocator slack, the copy being packed), measured at about twice. Neither total is
 * below what one legitimate request or reply needs. The rest is for the connections themselves
 * (about 25 KiB each) and the step queue. */
static conn_limits limits(const cfg_t *cfg)
{
    uint64_t budget = (uint64_t)cfg->memory_budget_mib << 20;
    uint64_t frame_in = (uint64_t)cfg->max_message_bytes * 4 + 8192;
    /* what one client keeping RCVHWM requests in flight makes libzmq hold */
    uint64_t waiting = (uint64_t)(RCVHWM + 2) * (cfg->max_message_bytes + 9);
    uint64_t frame_out = (uint64_t)cfg->max_frame_bytes + 65536;
    conn_limits l = {
        .max_total = cfg->max_connections,
        .max_per_addr = cfg->max_connections_per_address,
        .in_per_conn = frame_in,
        .in_total = budget / 128 > frame_in ? budget / 128 : frame_in,
        .in_waiting = budget / 8 > 4 * waiting ? budget / 8 : 4 * waiting,
        .out_per_conn = budget / 16 > frame_out ? budget / 16 : frame_out,
        .out_total = budget / 4 > 2 * frame_out ? budget / 4 : 2 * frame_out,
        .curve = cfg->curve,
        .request_within_s = cfg->curve ? REQUEST_WITHIN_S : 0,
    };
    return l;
}

/* Large replies are allocated on one thread and freed on libzmq's, in bursts a peer can
 * time; glibc's heap then grows where freed blocks are not reused (measured: 70 MiB of
 * RSS above idle while 13 MiB were queued). Blocks from 24 KiB up are mapped instead,
 * and go back to the system when freed. (libzmq's 16 KiB queue chunks stay below.) */
#define MMAP_FROM (24 << 10)

srv_t *srv_create(const cfg_t *cfg, ph_msg *msg)
{
    mallopt(M_MMAP_THRESHOLD, MMAP_FROM);
    srv_t *s = calloc(1, sizeof *s);
    conn_limits lim = limits(cfg);
    if (!s || !(s->clients = calloc(MAX_CLIENTS, sizeof *s->clients)) ||
        !(s->conns = conn_create(&lim))) {
        if (s)
            free(s->clients);
        free(s);
        ph_fail(msg, PH_ENOMEM, "no memory for the command server");
        return NULL;
    }
    s->cap_clients = MAX_CLIENTS;
    s->cfg = cfg;
    s->lim = lim;
    s->ctx = zmq_ctx_new();
    s->sock = s->ctx ? zmq_socket(s->ctx, ZMQ_ROUTER) : NULL;
    /* Protect memory with a hard cap well above the protocol's own limit, so a request
     * between the two still gets a proper "limit_exceeded" reply. */
    int64_t hard = (int64_t)cfg->max_message_bytes * 4 + 1024;
    /* Handover: a connection under a routing id already in use takes it over, and the
     * older connection is closed. Without it libzmq ignores the newcomer's identity
     * race and a reconnecting controller may never be answered (PROTOCOL.md). Not under
     * CURVE: the routing id is not authenticated there, and a connection of another key
     * under it took every reply sent to it, also without sending a request. There the
     * newcomer is ignored, and closed if it sends no request (conn.h), and keepalive
     * closes a connection whose peer has gone in about 16 s, so that a
     * controller that reconnects under its routing id is answered soon after. */
    int linger = 0, mandatory = 1, hwm = SNDHWM, handover = !cfg->curve, rcvhwm = RCVHWM,
        handshake = HANDSHAKE_MS, sndbuf = SNDBUF, keep = 1, idle = KEEPALIVE_IDLE_S,
        intvl = KEEPALIVE_INTVL_S, count = KEEPALIVE_COUNT;
    if (!s->sock || zmq_setsockopt(s->sock, ZMQ_MAXMSGSIZE, &hard, sizeof hard) ||
        zmq_setsockopt(s->sock, ZMQ_LINGER, &linger, sizeof linger) ||
        zmq_setsockopt(s->sock, ZMQ_ROUTER_MANDATORY, &mandatory, sizeof mandatory) ||
        zmq_setsockopt(s->sock, ZMQ_SNDHWM, &hwm, sizeof hwm) ||
        zmq_setsockopt(s->sock, ZMQ_RCVHWM, &rcvhwm, sizeof rcvhwm) ||
        zmq_setsockopt(s->sock, ZMQ_HANDSHAKE_IVL, &handshake, sizeof handshake) ||
        zmq_setsockopt(s->sock, ZMQ_SNDBUF, &sndbuf, sizeof sndbuf) ||
        zmq_setsockopt(s->sock, ZMQ_ROUTER_HANDOVER, &handover, sizeof handover) ||
        (cfg->curve && (zmq_setsockopt(s->sock, ZMQ_TCP_KEEPALIVE, &keep, sizeof keep) ||
                        zmq_setsockopt(s->sock, ZMQ_TCP_KEEPALIVE_IDLE, &idle, sizeof idle) ||
                        zmq_setsockopt(s->sock, ZMQ_TCP_KEEPALIVE_INTVL, &intvl, sizeof intvl) ||
                        zmq_setsockopt(s->sock, ZMQ_TCP_KEEPALIVE_CNT, &count, sizeof count))) ||
        !start_monitor(s)) {
        ph_fail(msg, PH_EIO, "cannot create the command socket: %s", zmq_strerror(zmq_errno()));
        srv_destroy(s);
        return NULL;
    }
    if (!start_zap(s)) {
        ph_fail(msg, PH_EIO, "cannot start the handshake handler (ZAP): %s",
                zmq_strerror(zmq_errno()));
        srv_destroy(s);
        return NULL;
    }
    if (zmq_bind(s->sock, cfg->endpoint) != 0) {
        ph_fail(msg, PH_EIO, "cannot bind the command endpoint '%s': %s", cfg->endpoint,
                zmq_strerror(zmq_errno()));
        srv_destroy(s);
        return NULL;
    }
    if (!start_watcher(s, msg)) {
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
    wake_destroy(s->wake); /* first: it polls the sockets' descriptors */
    if (s->sock)
        zmq_close(s->sock);
    if (s->zap)
        zmq_close(s->zap);
    if (s->monitor)
        zmq_close(s->monitor);
    if (s->ctx)
        zmq_ctx_term(s->ctx);
    conn_destroy(s->conns);
    free(s->zap_waits);
    free(s->clients);
    free(s);
}

/* A name is shown in lists, events and logs, where it must look like no other: code
 * points that print as nothing or as space, or reorder the text around them, would let
 * "ctl\u200b-host" pass for "ctl-host". Ranges of spaces (Zs), format characters (Cf),
 * separators (Zl, Zp), variation selectors, private use and noncharacters. */
static const uint32_t unseen[][2] = {
    {0x00a0, 0x00a0},   {0x00ad, 0x00ad},   {0x034f, 0x034f},   {0x0600, 0x0605},
    {0x061c, 0x061c},   {0x06dd, 0x06dd},   {0x070f, 0x070f},   {0x115f, 0x1160},
    {0x1680, 0x1680},   {0x17b4, 0x17b5},   {0x180b, 0x180f},   {0x2000, 0x200f},
    {0x2800, 0x2800},   {0x13430, 0x1343f}, {0x1bca0, 0x1bca3},
    {0x2028, 0x202f},   {0x205f, 0x206f},   {0x3000, 0x3000},   {0x3164, 0x3164},
    {0xe000, 0xf8ff},   {0xfdd0, 0xfdef},   {0xfe00, 0xfe0f},   {0xfeff, 0xfeff},
    {0xffa0, 0xffa0},   {0xfff0, 0xfffb},   {0x110bd, 0x110bd}, {0x1d173, 0x1d17a},
    {0xe0000, 0xe0fff}, {0xf0000, 0x10ffff}};
/* Combining marks (the main blocks): they join the character before them, so a name may
 * not begin with one. */
static const uint32_t combining[][2] = {
    {0x0300, 0x036f}, {0x0483, 0x0489}, {0x0591, 0x05c7}, {0x0610, 0x061a}, {0x064b, 0x065f},
    {0x0670, 0x0670}, {0x06d6, 0x06ed}, {0x0900, 0x0903}, {0x093a, 0x094f}, {0x0e31, 0x0e3a},
    {0x0e47, 0x0e4e}, {0x1ab0, 0x1aff}, {0x1dc0, 0x1dff}, {0x20d0, 0x20ff}, {0x302a, 0x302f},
    {0x3099, 0x309a}, {0xfe20, 0xfe2f}};

static bool in_ranges(uint32_t cp, const uint32_t (*r)[2], size_t n)
{
    for (size_t i = 0; i < n; i++)
        if (cp >= r[i][0] && cp <= r[i][1])
            return true;
    return false;
}

/* name_printable: printable ASCII without spaces, or printable UTF-8 of visible
 * characters (none of `unseen`, and no combining mark first); noncharacters U+nFFFE and
 * U+nFFFF too. */
static bool name_printable(const unsigned char *b, size_t n)
{
    for (size_t i = 0, k; i < n; i += k) {
        k = b[i] > 32 && b[i] < 127 ? 1 : utf8_seq(b + i, n - i);
        if (!k)
            return false;
        uint32_t cp = utf8_code_point(b + i, k);
        if (k > 1 && (in_ranges(cp, unseen, sizeof unseen / sizeof *unseen) ||
                      (cp & 0xfffe) == 0xfffe ||
                      (i == 0 && in_ranges(cp, combining, sizeof combining / sizeof *combining))))
            return false;
    }
    return n > 0;
}

/* name_reserved: names a client's identity must not take verbatim. "c-" starts the hex
 * form, so a chosen "c-01" cannot pass for the identity 0x01; "config" owns the config's
 * own stimuli (exempt from the per-client limit); "?" marks requests with no identity;
 * "k-" starts the names of CURVE keys. */
static bool name_reserved(const unsigned char *b, size_t n)
{
    return (n >= 2 && (!memcmp(b, "c-", 2) || !memcmp(b, "k-", 2))) ||
           (n == strlen(CFG_OWNER) && !memcmp(b, CFG_OWNER, n)) || (n == 1 && b[0] == '?');
}

/* client_name makes the client's name. With CURVE it is "k-" and the public key the
 * handshake proved (the ZAP user id, srv.c zap_answer), whatever identity the client
 * chose, so every per-client limit and every owner follows the key. Without CURVE it
 * is the identity frame itself when printable and not reserved, else "c-" and its full
 * hex: distinct identities always give distinct names (STIM_OWNER_MAX holds the hex of
 * the longest identity libzmq accepts, 255 bytes). */
static void client_name(zmq_msg_t *id, zmq_msg_t *body, bool curve, char *out, size_t cap)
{
    const char *key = curve ? zmq_msg_gets(body, "User-Id") : NULL;
    if (curve) {
        snprintf(out, cap, "k-%s", key && *key ? key : "?");
        return;
    }
    const unsigned char *b = zmq_msg_data(id); /* libzmq takes no const message */
    size_t n = zmq_msg_size(id);
    if (n < cap && name_printable(b, n) && !name_reserved(b, n)) {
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
static void release(srv_t *s, client_seen *c, const char *why)
{
    if (c->released)
        return;
    c->released = true;
    s->hooks.release(s->hooks.ctx, c->name, why);
}

/* client_slot finds room for a new client record: a free slot, else the oldest record
 * of a client whose connection has closed (released now if it was watched, as it can be
 * watched no longer). A live connection's record is never taken: when every record is
 * live the table grows, which max_connections bounds (one name a connection at most). */
static client_seen *client_slot(srv_t *s)
{
    if (s->nclients < s->cap_clients)
        return &s->clients[s->nclients++];
    uint32_t oldest = UINT32_MAX;
    for (uint32_t i = 0; i < s->nclients; i++)
        if (s->clients[i].fd < 0 &&
            (oldest == UINT32_MAX || s->clients[i].seen < s->clients[oldest].seen))
            oldest = i;
    if (oldest != UINT32_MAX) {
        client_seen *c = &s->clients[oldest];
        if (s->cfg->release_on_disconnect || s->cfg->release_after_s > 0)
            release(s, c, "forgotten (too many clients)");
        return c;
    }
    client_seen *grown = realloc(s->clients, 2 * (size_t)s->cap_clients * sizeof *grown);
    if (!grown)
        return NULL;
    s->clients = grown, s->cap_clients *= 2;
    return &s->clients[s->nclients++];
}

/* note_client records that name was heard on descriptor fd, now. */
static void note_client(srv_t *s, const char *name, int fd)
{
    double t = mono_s();
    uint32_t self = s->nclients;
    bool reused = false; /* another client was last heard on this descriptor */
    for (uint32_t i = 0; i < s->nclients; i++) {
        client_seen *c = &s->clients[i];
        if (!strcmp(c->name, name))
            self = i;
        else if (fd >= 0 && c->fd == fd)
            reused = true;
    }
    /* That client's connection has closed and the kernel gave its number to this one.
     * libzmq queues a connection's DISCONNECTED event before it closes the descriptor,
     * so the event is already waiting: handle it now, or, read later, it would be taken
     * for this client's connection and release it. */
    if (reused)
        serve_monitor(s);
    bool known = self < s->nclients;
    client_seen *c = known ? &s->clients[self] : client_slot(s);
    if (!c) {
        log_error("no memory to remember client %s", name);
        return;
    }
    if (!known)
        snprintf(c->name, sizeof c->name, "%s", name);
    c->seen = t, c->fd = fd, c->released = false;
}

/* sweep_silent releases the stimuli of clients silent for release_after_s. */
static void sweep_silent(srv_t *s)
{
    double t = mono_s();
    if (s->cfg->release_after_s <= 0 || t < s->next_sweep)
        return;
    s->next_sweep = t + 0.25;
    for (uint32_t i = 0; i < s->nclients; i++)
        if (t - s->clients[i].seen > s->cfg->release_after_s)
            release(s, &s->clients[i], "silent");
}

/* count_recent counts the clients heard from in the last minute. */
static uint32_t count_recent(const srv_t *s, double t)
{
    uint32_t n = 0;
    for (uint32_t i = 0; i < s->nclients; i++)
        n += t - s->clients[i].seen < 60.0;
    return n;
}

uint32_t srv_clients(const srv_t *s)
{
    return s->recent;
}

/* send_reply sends the envelope then the body to the connection fd; a client that
 * left is not an error. The identity frame is the ROUTER's and not on the wire. */
static void send_reply(srv_t *s, envelope *e, int fd, const msgpack_sbuffer *body)
{
    s->dirty = true;
    uint64_t wire = conn_frame_bytes(s->conns, body->size);
    for (int i = 1; i < e->nenv; i++)
        wire += conn_frame_bytes(s->conns, zmq_msg_size(&e->env[i]));
    for (int i = 0; i < e->nenv; i++)
        if (zmq_msg_send(&e->env[i], s->sock, ZMQ_SNDMORE | ZMQ_DONTWAIT) < 0)
            goto gone;
    if (zmq_send(s->sock, body->data, body->size, ZMQ_DONTWAIT) < 0)
        goto gone;
    conn_sent(s->conns, fd, wire);
    envelope_close(e);
    return;
gone:
    log_debug("reply dropped: %s", zmq_strerror(zmq_errno()));
    envelope_close(e);
}

/* a request as received: its envelope and body, the connection it came on, and what
 * it was on the wire. */
struct srv_call {
    envelope env;
    zmq_msg_t body;
    int fd;
    uint64_t wire;
    bool malformed;
    bool gone; /* its connection has closed: no one is left to answer */
};
typedef struct srv_call request;

/* receive reads one multipart message: all frames but the last into the envelope, the
 * last into the body. Returns false when nothing was waiting. */
static bool receive(srv_t *s, request *q)
{
    envelope *e = &q->env;
    e->nenv = 0;
    q->malformed = false;
    q->wire = 0;
    zmq_msg_init(&q->body);
    if (zmq_msg_recv(&q->body, s->sock, ZMQ_DONTWAIT) < 0) {
        zmq_msg_close(&q->body);
        conn_drained(s->conns); /* a non-blocking read takes in every pipe's news first */
        return false;
    }
    /* Frames arrive whole: once the first is here, the rest of the message is too. */
    for (int n = 0; zmq_msg_more(&q->body); n++) {
        if (n)
            q->wire += conn_frame_bytes(s->conns, zmq_msg_size(&q->body));
        if (e->nenv == MAX_FRAMES - 1) {
            q->malformed = true;
            zmq_msg_close(&q->body);
        } else {
            e->env[e->nenv++] = q->body;
        }
        zmq_msg_init(&q->body);
        if (zmq_msg_recv(&q->body, s->sock, 0) < 0)
            break;
    }
    q->wire += conn_frame_bytes(s->conns, zmq_msg_size(&q->body));
    if (e->nenv == 0)
        q->malformed = true; /* ROUTER always prepends an identity; be safe anyway */
    q->fd = zmq_msg_get(&q->body, ZMQ_SRCFD);
    /* Its connection's ACCEPTED event may still be queued: read it first, or the
     * message's bytes would count for no connection. */
    if (q->fd >= 0 && !conn_known(s->conns, q->fd))
        serve_monitor(s);
    q->gone = q->fd >= 0 && !conn_alive(s->conns, q->fd);
    conn_read(s->conns, q->fd, q->wire);
    return true;
}

srv_kept *srv_keep(srv_call *q)
{
    srv_kept *k = malloc(sizeof *k);
    if (!k)
        return NULL;
    k->env = q->env;
    k->fd = q->fd;
    q->env.nenv = 0; /* the frames now belong to the kept request */
    return k;
}

void srv_answer(srv_t *s, srv_kept *k, const msgpack_sbuffer *reply)
{
    send_reply(s, &k->env, k->fd, reply);
    free(k);
}

void srv_forget(srv_kept *k)
{
    envelope_close(&k->env);
    free(k);
}

/* unread_refusal says why a client with too many unread replies is refused, or NULL. */
static const char *unread_refusal(srv_t *s, int fd, uint64_t owner, char *buf, size_t cap)
{
    const conn_limits l = s->lim;
    uint64_t unread = conn_unread(s->conns, fd), all = conn_unread_total(s->conns);
    uint64_t mine = conn_owner_unread(s->conns, owner);
    if (mine >= l.out_per_conn) /* a bound of what it holds: measured before it is refused */
        mine = conn_owner_unread_now(s->conns, owner);
    if (mine >= l.out_per_conn)
        snprintf(buf, cap, "%" PRIu64 " bytes of replies to this client are unread (limit "
                 "%" PRIu64 "): read them first", mine, l.out_per_conn);
    else if (conn_held(s->conns, fd) >= HELD_READER && all >= l.out_total)
        snprintf(buf, cap, "%" PRIu64 " bytes of replies are unread by all clients (limit %" PRIu64
                 "), %" PRIu64 " of them by this connection: read them first", all, l.out_total,
                 unread);
    else
        return NULL;
    return buf;
}

static void refused(srv_t *s, const char *why, const char *who)
{
    s->hooks.refused(s->hooks.ctx, ++s->refused);
    if (s->refused <= LOGGED_REFUSALS || s->refused % 1000 == 0)
        log_warn("refused a client (%" PRIu64 " so far): %s %s", s->refused, why, who);
}

/* srv_denied (srv.h) counts a revoked key's request, logged at most once a second. Not
 * refused(), which is for handshakes: it publishes status at once for each (a revoked
 * key's flood of cheap requests became as many STATUS multicasts), and logs only the
 * first LOGGED_REFUSALS, which the flood would use up, hiding the handshakes refused
 * after it. */
bool srv_denied(srv_t *s, const char *name)
{
    if (!srv_revoked(s, name))
        return false;
    double t = mono_s();
    if (++s->revoked == 1 || t >= s->next_revoked_log) {
        log_warn("denied a request of revoked CURVE key %s (%" PRIu64 " such so far)", name,
                 s->revoked);
        s->next_revoked_log = t + 1.0;
    }
    return true;
}

/* libzmq cannot close one peer of a ROUTER, so each request of a revoked key is refused
 * instead (cmd.c, with the request's id). */
bool srv_revoked(const srv_t *s, const char *name)
{
    keys_key k = {""};
    if (!s->cfg->curve || strlen(name) != 2 + KEYS_Z85_LEN)
        return s->cfg->curve;
    memcpy(k.z85, name + 2, KEYS_Z85_LEN);
    return !cfg_key_allowed(s->cfg, &k);
}

void srv_keys_reloaded(srv_t *s)
{
    for (uint32_t i = 0; i < s->nclients; i++) {
        const char *n = s->clients[i].name; /* a key put back is allowed again */
        conn_set_revoked(s->conns, hash_bytes(HASH_INIT, n, strlen(n)), srv_revoked(s, n));
    }
}

static void handle(srv_t *s, request *q)
{
    envelope *e = &q->env;
    char name[STIM_OWNER_MAX] = "?", why[160];
    if (e->nenv)
        client_name(&e->env[0], &q->body, s->cfg->curve, name, sizeof name);
    /* A newer connection under this routing id: the older is closed, and what was kept
     * for it (its queued steps, its barrier_step) forgotten, not answered to this one. */
    int older = e->nenv ? conn_set_route(s->conns, q->fd,
                                         hash_bytes(HASH_INIT, zmq_msg_data(&e->env[0]),
                                                    zmq_msg_size(&e->env[0])))
                        : -1;
    if (older >= 0) {
        conn_taken_over(s->conns, older);
        s->hooks.closed(s->hooks.ctx, older);
    }
    note_client(s, name, q->fd);
    uint64_t owner = hash_bytes(HASH_INIT, name, strlen(name));
    conn_set_owner(s->conns, q->fd, owner);
    if (s->cfg->curve && srv_revoked(s, name)) /* also one whose record was forgotten */
        conn_set_revoked(s->conns, owner, true);
    msgpack_sbuffer out;
    msgpack_sbuffer_init(&out);
    size_t len = zmq_msg_size(&q->body);
    const char *unread = unread_refusal(s, q->fd, owner, why, sizeof why);
    const srv_hooks *h = &s->hooks;
    if (q->malformed) {
        h->reject(h->ctx, name, PH_EFORMAT, "a request is one frame after the envelope", &out);
    } else if (len > s->cfg->max_message_bytes) {
        snprintf(why, sizeof why, "request of %zu bytes exceeds max_message_bytes %u", len,
                 s->cfg->max_message_bytes);
        h->reject(h->ctx, name, PH_ELIMIT, why, &out);
    } else if (unread) {
        h->reject(h->ctx, name, PH_ELIMIT, unread, &out);
    } else if (!h->request(h->ctx, q, name, q->fd, zmq_msg_data(&q->body), len, &out)) {
        msgpack_sbuffer_destroy(&out); /* kept: answered later */
        return;
    }
    if (e->nenv)
        send_reply(s, e, q->fd, &out);
    msgpack_sbuffer_destroy(&out);
}

/* zap_request: the frames of one ZAP request (RFC 27: version, request id, domain,
 * address, identity, mechanism, credentials; more than 8 are dropped), after the
 * envelope the ROUTER adds: the asking session's route and an empty delimiter. */
typedef struct {
    zmq_msg_t route;
    zmq_msg_t f[8];
    int n;
} zap_request;

/* A reply held back: the address of the handshake is cooling down (conn.h). */
#define ZAP_WAIT_MAX 256
#define ZAP_ID_MAX 64
typedef struct zap_wait {
    uint8_t route[ZAP_ID_MAX], reqid[ZAP_ID_MAX];
    size_t nroute, nreqid;
    char code[4], text[32], user[48];
    double due;
} zap_wait;

static void zap_send(srv_t *s, const void *route, size_t nroute, const void *reqid,
                     size_t nreqid, const char *code, const char *text, const char *user)
{
    s->dirty = true;
    zmq_send(s->zap, route, nroute, ZMQ_SNDMORE);
    zmq_send(s->zap, "", 0, ZMQ_SNDMORE);
    zmq_send(s->zap, "1.0", 3, ZMQ_SNDMORE);
    zmq_send(s->zap, reqid, nreqid, ZMQ_SNDMORE);
    zmq_send(s->zap, code, 3, ZMQ_SNDMORE);
    zmq_send(s->zap, text, strlen(text), ZMQ_SNDMORE);
    zmq_send(s->zap, user, strlen(user), ZMQ_SNDMORE); /* user id: messages carry it */
    zmq_send(s->zap, "", 0, 0);                        /* metadata */
}

/* zap_hold keeps a reply until due; false when it cannot be kept (then it is sent). */
static bool zap_hold(srv_t *s, zap_request *q, const char *code, const char *text,
                     const char *user, double due)
{
    size_t nroute = zmq_msg_size(&q->route), nreqid = q->n >= 2 ? zmq_msg_size(&q->f[1]) : 0;
    if (!s->zap_waits && !(s->zap_waits = calloc(ZAP_WAIT_MAX, sizeof *s->zap_waits)))
        return false;
    if (s->nzap_waits == ZAP_WAIT_MAX || nroute > ZAP_ID_MAX || nreqid > ZAP_ID_MAX)
        return false;
    zap_wait *w = &s->zap_waits[s->nzap_waits++];
    memcpy(w->route, zmq_msg_data(&q->route), nroute);
    if (nreqid)
        memcpy(w->reqid, zmq_msg_data(&q->f[1]), nreqid);
    w->nroute = nroute, w->nreqid = nreqid;
    snprintf(w->code, sizeof w->code, "%s", code);
    snprintf(w->text, sizeof w->text, "%s", text);
    snprintf(w->user, sizeof w->user, "%s", user);
    w->due = due;
    return true;
}

/* zap_release sends the held replies that are due. */
static void zap_release(srv_t *s)
{
    double t = mono_s();
    for (uint32_t i = 0; i < s->nzap_waits;) {
        zap_wait *w = &s->zap_waits[i];
        if (w->due > t) {
            i++;
            continue;
        }
        zap_send(s, w->route, w->nroute, w->reqid, w->nreqid, w->code, w->text, w->user);
        *w = s->zap_waits[--s->nzap_waits];
    }
}

/* zap_reply answers a handshake: at once, or, when its address is cooling down after a
 * connection of it was shed, when the cool-down ends. Delayed rather than refused: on
 * loopback every client shares the attacker's address. */
static void zap_reply(srv_t *s, zap_request *q, const char *code, const char *text,
                      const char *user)
{
    char peer[64] = "";
    if (q->n >= 4)
        snprintf(peer, sizeof peer, "%.*s", (int)zmq_msg_size(&q->f[3]),
                 (const char *)zmq_msg_data(&q->f[3]));
    double until = conn_cooling_until(s->conns, peer);
    if (until > 0 && zap_hold(s, q, code, text, user, until))
        return;
    zap_send(s, zmq_msg_data(&q->route), zmq_msg_size(&q->route),
             q->n >= 2 ? zmq_msg_data(&q->f[1]) : "", q->n >= 2 ? zmq_msg_size(&q->f[1]) : 0, code,
             text, user);
}

static bool frame_is(zmq_msg_t *m, const char *text)
{
    return zmq_msg_size(m) == strlen(text) && !memcmp(zmq_msg_data(m), text, strlen(text));
}

static void zap_answer(srv_t *s, zap_request *q)
{
    char peer[64] = "?";
    if (q->n >= 4)
        snprintf(peer, sizeof peer, "%.*s", (int)zmq_msg_size(&q->f[3]),
                 (const char *)zmq_msg_data(&q->f[3]));
    if (!s->cfg->curve) {
        zap_reply(s, q, "200", "OK", "");
        return;
    }
    keys_key k = {""};
    bool curve = q->n == 7 && frame_is(&q->f[0], "1.0") && frame_is(&q->f[5], "CURVE") &&
                 zmq_msg_size(&q->f[6]) == 32;
    if (curve)
        zmq_z85_encode(k.z85, zmq_msg_data(&q->f[6]), 32);
    if (curve && cfg_key_allowed(s->cfg, &k)) {
        zap_reply(s, q, "200", "OK", k.z85); /* the owner of what this client places */
        log_debug("admitted %s with key %s", peer, k.z85);
        return;
    }
    char what[128];
    snprintf(what, sizeof what, "%s (key %s)", peer, curve ? k.z85 : "none");
    refused(s, "unlisted CURVE key from", what);
    zap_reply(s, q, "400", "key not allowed", ""); /* every request gets its answer */
}

/* zap_receive reads one whole request if one is waiting; false if none is. */
static bool zap_receive(srv_t *s, zap_request *q)
{
    q->n = 0;
    zmq_msg_init(&q->route);
    if (zmq_msg_recv(&q->route, s->zap, ZMQ_DONTWAIT) < 0)
        return false;
    int frame = 0;
    for (int more = zmq_msg_more(&q->route); more; frame++) {
        zmq_msg_t m;
        zmq_msg_init(&m);
        if (zmq_msg_recv(&m, s->zap, 0) < 0) {
            zmq_msg_close(&m);
            break;
        }
        more = zmq_msg_more(&m);
        if (frame > 0 && q->n < 8) /* frame 0: the empty delimiter */
            q->f[q->n++] = m;
        else
            zmq_msg_close(&m);
    }
    return true;
}

static void serve_zap(srv_t *s)
{
    zap_request q;
    while (zap_receive(s, &q)) {
        zap_answer(s, &q);
        for (int i = 0; i < q.n; i++)
            zmq_msg_close(&q.f[i]);
        zmq_msg_close(&q.route);
    }
}

/* closed forgets a connection: what the commands kept of it (its queued steps), its
 * clients' fd, and their stimuli if so configured. With CURVE a client is a key, which
 * may have other connections (a one-shot physarum-ctl beside a controller): it has left
 * only with the last of them. Without, other connections under its name are ones a
 * newer connection took over (ZMQ_ROUTER_HANDOVER), which nothing reaches. */
static void closed(srv_t *s, int fd)
{
    conn_closed(s->conns, fd);
    s->hooks.closed(s->hooks.ctx, fd);
    s->trim_due = true;
    s->last_close = mono_s();
    for (uint32_t i = 0; i < s->nclients; i++)
        if (s->clients[i].fd == fd) {
            client_seen *c = &s->clients[i];
            c->fd = s->cfg->curve
                        ? conn_owner_fd(s->conns, hash_bytes(HASH_INIT, c->name, strlen(c->name)))
                        : -1;
            if (c->fd < 0 && s->cfg->release_on_disconnect)
                release(s, c, "disconnected");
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

static void serve_monitor(srv_t *s)
{
    uint16_t event;
    uint32_t value;
    char why[160];
    while (next_event(s, &event, &value)) {
        if (event == ZMQ_EVENT_ACCEPTED)
            conn_accepted(s->conns, (int)value, why, sizeof why);
        else if (event == ZMQ_EVENT_DISCONNECTED)
            closed(s, (int)value);
        else if ((event == ZMQ_EVENT_HANDSHAKE_FAILED_PROTOCOL ||
                  event == ZMQ_EVENT_HANDSHAKE_FAILED_NO_DETAIL) &&
                 !conn_was_shut(s->conns))
            refused(s, "failed handshake:",
                    s->cfg->curve ? "no CURVE, a wrong server key, or garbage" : "not a ZMTP peer");
    }
}

/* housekeeping measures the connections (shedding those that hold too much) and
 * returns freed memory to the system: glibc keeps what a closed peer's queues used.
 * Trimming walks every heap (about 5 ms after an attack), so it waits until connections
 * stop closing: during a flood the freed memory is reused, within the budget. */
static void zap_release(srv_t *s);

static void housekeeping(srv_t *s)
{
    double t = mono_s();
    if (s->nzap_waits)
        zap_release(s);
    if (t >= s->next_check) {
        if (conn_check(s->conns))
            s->trim_due = true, s->last_close = t;
        s->next_check = t + (conn_alert(s->conns) ? CHECK_ALERT_S : CHECK_S);
    }
    if (s->trim_due && t - s->last_close >= TRIM_QUIET_S) {
        malloc_trim(0);
        s->trim_due = false;
    }
}

static int serve(srv_t *s, const zmq_pollitem_t *items, double budget_s);

void srv_set_hooks(srv_t *s, const srv_hooks *h)
{
    s->hooks = *h;
}

/* timers runs what srv_poll does after the requests, whether or not it polled. */
static void timers(srv_t *s)
{
    /* After the requests that were ready: what is left held is what nobody can read. */
    housekeeping(s);
    /* A scan of the client table: a few times a second is fresh enough for status, and
     * keeps it off the loop that runs once per step. */
    double t = mono_s();
    if (t >= s->next_count) {
        s->recent = count_recent(s, t);
        s->next_count = t + 0.25;
    }
}

/* skippable: a poll that would not wait need not be made. Nothing became readable
 * since the last real poll found nothing (wake.h), no socket operation since could
 * have hidden a message from the watcher, and the last real poll is recent. */
static bool skippable(const srv_t *s, long timeout_ms)
{
    return timeout_ms == 0 && srv_idle(s) && mono_s() < s->next_real;
}

bool srv_idle(const srv_t *s)
{
    return !s->dirty && wake_quiet(s->wake);
}

int srv_poll(srv_t *s, long timeout_ms, double budget_s)
{
    s->busy_s = 0;
    if (!s->hooks.request) /* not connected to the commands yet (srv_set_hooks) */
        return 0;
    if (skippable(s, timeout_ms)) {
        s->polls_skipped++;
        sweep_silent(s);
        timers(s);
        return 0;
    }
    zmq_pollitem_t items[3] = {
        {s->sock, 0, ZMQ_POLLIN, 0}, {s->monitor, 0, ZMQ_POLLIN, 0}, {s->zap, 0, ZMQ_POLLIN, 0}};
    long check_ms = (long)((conn_alert(s->conns) ? CHECK_ALERT_S : CHECK_S) * 1000);
    if (timeout_ms > check_ms)
        timeout_ms = check_ms;
    s->dirty = false;
    int n = zmq_poll(items, s->zap ? 3 : 2, timeout_ms), served = 0;
    s->next_real = mono_s() + REAL_POLL_S;
    sweep_silent(s);
    s->polls++;
    if (n >= 0 && !(items[0].revents & ZMQ_POLLIN))
        conn_drained(s->conns);
    else if (n > 0)
        conn_polled(s->conns);
    if (n > 0) {
        wake_disarm(s->wake); /* its signal may have been taken before the watcher saw it */
        s->dirty = true;      /* what it reads changes what the sockets have to say */
        double t0 = mono_s();
        served = serve(s, items, budget_s);
        s->last_busy = mono_s();
        s->busy_s = s->last_busy - t0;
    }
    timers(s);
    /* Only a loop that would poll again at once needs the watcher: one that waited in
     * the poll waits there again. */
    if (n == 0 && timeout_ms == 0 && !s->dirty && mono_s() - s->last_busy >= QUIET_S)
        wake_arm(s->wake);
    return served;
}

static int serve(srv_t *s, const zmq_pollitem_t *items, double budget_s)
{
    if (items[1].revents & ZMQ_POLLIN) /* first: a handshake's connection is known */
        serve_monitor(s);
    if (s->zap && (items[2].revents & ZMQ_POLLIN))
        serve_zap(s);
    double until = mono_s() + budget_s;
    int i = 0;
    for (; i < BATCH && (items[0].revents & ZMQ_POLLIN) && (i == 0 || mono_s() < until); i++) {
        request q;
        if (!receive(s, &q))
            break;
        /* What a closed connection left unread is dropped, as the network would have:
         * unanswerable, its replies could only pile up in a dying pipe. */
        if (!q.gone)
            handle(s, &q);
        zmq_msg_close(&q.body);
        envelope_close(&q.env);
    }
    return i + ((items[1].revents & ZMQ_POLLIN) ? 1 : 0);
}

double srv_busy_s(const srv_t *s)
{
    return s->busy_s;
}

srv_stats srv_get_stats(const srv_t *s)
{
    conn_stats c = conn_get_stats(s->conns);
    srv_stats st = {c.open,    c.refused,  c.shed,   c.in_held,       c.out_held,
                    c.in_peak, c.out_peak, s->polls, s->polls_skipped};
    return st;
}
