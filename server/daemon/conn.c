/* conn.c - connections of the command socket and the bytes each makes the daemon hold. */
#include "conn.h"
#include "mono.h"

#include "log.h"

#include <arpa/inet.h>
#include <inttypes.h>
#include <linux/sockios.h>
#include <linux/tcp.h>
#include <netinet/in.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <time.h>

#define REFINE_BYTES 4096 /* below this, the cheap upper bound is taken as it is */
#define LOGGED 20         /* log lines of each kind; then one per 1000 */
#define ALERT_BYTES 16384 /* held by a stuck connection: worth watching closely */
#define IDLE_EVICT_S 5.0  /* at a cap, a connection silent this long makes room */
#define COOL_S 1.0        /* a shed peer's address has its new handshakes delayed this long */
#define COOL_SLOTS 64     /* addresses remembered as cooling; the oldest is forgotten */

typedef struct {
    int fd;
    bool tcp;
    bool shut; /* shed by the daemon; libzmq has yet to report it closed */
    char addr[INET6_ADDRSTRLEN]; /* the peer, without the port */
    uint16_t port;
    uint64_t read_wire, sent_wire; /* counted by the daemon */
    uint64_t in_held, out_held;    /* measured at the last check */
    uint64_t in_before;            /* in_held at the check before the last */
    uint64_t out_since;            /* sent since the last check */
    uint64_t read_at_check;        /* read_wire at the last check: did it progress? */
    double active;                 /* when it was accepted or last sent a request */
    uint64_t owner;                /* hash of its client's name (the key's, with CURVE) */
    uint64_t route;                /* hash of its routing id, once a request came */
    bool routed;
    bool revoked; /* its key is no longer in allowed_keys_file (conn_set_revoked) */
    ino_t ino;    /* its socket's inode: the descriptor's identity (same_socket) */
} conn;

typedef struct {
    char addr[INET6_ADDRSTRLEN];
    double until;
} cooling;

struct conn_table {
    cooling cool[COOL_SLOTS];
    conn_limits lim;
    conn **by_fd; /* indexed by descriptor */
    int nby_fd;
    int *open; /* descriptors of the open connections, in no order */
    uint32_t nopen, cap_open;
    conn_stats st;
    bool alert; /* a stuck connection holds more than ALERT_BYTES: check sooner */
    uint64_t out_now;         /* reply bytes queued in all: the last check plus sends since */
    uint64_t shut_unreported; /* shut connections whose failed handshake is not yet read */
    uint64_t logged_total, logged_addr; /* refusals of each kind, for the log's pacing */
    uint64_t taken_over; /* connections closed for a newer one under their routing id */
    uint64_t mute;       /* connections closed for sending no request (close_mute) */
    /* Whether, since the last check, the daemon has read every complete message libzmq
     * then held (conn_drained, or a round of reads counted from conn_polled): only then
     * does a connection from which nothing was read hold nothing complete. */
    bool fair, polled;
    uint32_t reads_since_poll;
};

conn_table *conn_create(const conn_limits *l)
{
    conn_table *t = calloc(1, sizeof *t);
    if (!t)
        return NULL;
    t->lim = *l;
    return t;
}

void conn_destroy(conn_table *t)
{
    if (!t)
        return;
    for (int i = 0; i < t->nby_fd; i++)
        free(t->by_fd[i]);
    free(t->by_fd);
    free(t->open);
    free(t);
}

static conn *find(const conn_table *t, int fd)
{
    return fd >= 0 && fd < t->nby_fd ? t->by_fd[fd] : NULL;
}

bool conn_known(const conn_table *t, int fd)
{
    return find(t, fd) != NULL;
}

bool conn_alive(const conn_table *t, int fd)
{
    const conn *c = find(t, fd);
    return c && !c->shut;
}

/* peer reads fd's peer address; false when fd is not a connected inet socket. */
static bool peer(int fd, char *addr, size_t cap, uint16_t *port)
{
    struct sockaddr_storage ss;
    socklen_t len = sizeof ss;
    if (getpeername(fd, (struct sockaddr *)&ss, &len) != 0)
        return false;
    if (ss.ss_family == AF_INET) {
        const struct sockaddr_in *a = (const struct sockaddr_in *)&ss;
        *port = ntohs(a->sin_port);
        return inet_ntop(AF_INET, &a->sin_addr, addr, (socklen_t)cap) != NULL;
    }
    if (ss.ss_family == AF_INET6) {
        const struct sockaddr_in6 *a = (const struct sockaddr_in6 *)&ss;
        *port = ntohs(a->sin6_port);
        return inet_ntop(AF_INET6, &a->sin6_addr, addr, (socklen_t)cap) != NULL;
    }
    return false;
}

/* same_socket: fd is still the connection c describes. libzmq closes a descriptor on its
 * own thread, and the kernel may give the number to a newer connection before the
 * daemon reads the DISCONNECTED event: never shut a descriptor that changed hands. The
 * socket's inode tells, for ipc:// as for TCP (the peer's address told only for TCP, and
 * an ipc:// connection marked shut was never closed: every later request of it dropped). */
static bool same_socket(const conn *c)
{
    struct stat st;
    return fstat(c->fd, &st) == 0 && S_ISSOCK(st.st_mode) && st.st_ino == c->ino;
}

/* shut_conn marks c shut (measured no more, its requests dropped until libzmq reports it
 * closed); whether its descriptor is still its own, for the caller to hang up. */
static bool shut_conn(conn *c)
{
    bool same = same_socket(c);
    c->tcp = false, c->shut = true;
    c->in_held = c->out_held = 0;
    return same;
}

/* hang_up makes libzmq close fd: it reads end-of-file and drops the connection with all
 * it held. A zero linger turns libzmq's close into a reset, so the peer learns at once
 * and no half-closed socket lingers in the kernel with a full window. */
static void hang_up(int fd)
{
    struct linger lg = {1, 0};
    setsockopt(fd, SOL_SOCKET, SO_LINGER, &lg, sizeof lg);
    shutdown(fd, SHUT_RDWR);
}

static bool logged(uint64_t n)
{
    return n <= LOGGED || n % 1000 == 0;
}

static bool grow(conn_table *t, int fd)
{
    if (fd >= t->nby_fd) {
        int n = fd + 64;
        conn **b = realloc(t->by_fd, (size_t)n * sizeof *b);
        if (!b)
            return false;
        memset(b + t->nby_fd, 0, (size_t)(n - t->nby_fd) * sizeof *b);
        t->by_fd = b, t->nby_fd = n;
    }
    if (t->nopen == t->cap_open) {
        uint32_t n = t->cap_open ? t->cap_open * 2 : 64;
        int *o = realloc(t->open, n * sizeof *o);
        if (!o)
            return false;
        t->open = o, t->cap_open = n;
    }
    return true;
}


/* cool_down marks addr as cooling for COOL_S: a peer shed for what it held would come
 * straight back, and each round costs the daemon a connection's worth of decoding. Its
 * new handshakes are delayed (srv.c), not refused: every local client shares 127.0.0.1. */
static void cool_down(conn_table *t, const char *addr)
{
    uint32_t slot = 0;
    for (uint32_t i = 0; i < COOL_SLOTS; i++) {
        if (!strcmp(t->cool[i].addr, addr)) {
            slot = i;
            break;
        }
        if (t->cool[i].until < t->cool[slot].until)
            slot = i;
    }
    snprintf(t->cool[slot].addr, sizeof t->cool[slot].addr, "%s", addr);
    t->cool[slot].until = mono_s() + COOL_S;
}

double conn_cooling_until(const conn_table *t, const char *addr)
{
    double now = mono_s();
    for (uint32_t i = 0; i < COOL_SLOTS; i++)
        if (t->cool[i].until > now && !strcmp(t->cool[i].addr, addr))
            return t->cool[i].until;
    return 0;
}

static uint32_t from_addr(const conn_table *t, const char *addr)
{
    uint32_t n = 0;
    for (uint32_t i = 0; i < t->nopen; i++)
        n += !strcmp(t->by_fd[t->open[i]]->addr, addr);
    return n;
}

static void shed(conn_table *t, conn *c, const char *what, uint64_t held, uint64_t limit,
                 bool cool);

/* make_room closes a connection (from addr, or any when addr is NULL) to make room for a
 * new one: the oldest that has sent no request yet (with CURVE, one that may never have
 * had a key) or is of a key no longer allowed, else the one silent longest, if for
 * IDLE_EVICT_S. A revoked key's connections stay open (each request answered denied),
 * and one request every few seconds on each kept them from ever being the silent ones:
 * 63 of them held their address's slots after the key was taken out. Connections that never
 * send a request, or never finish their handshake, must not hold the slots of clients
 * that would: replaced before they were IDLE_EVICT_S old, they held every slot (a
 * listed client's connection refused for as long as that went on) while the idle
 * controllers that had spoken were the ones closed. A new connection takes the slot of
 * the oldest that has not spoken, so it is closed in its turn only after every
 * connection that came before it and has not spoken either. */
static bool make_room(conn_table *t, const char *addr)
{
    conn *idlest = NULL, *mute = NULL;
    for (uint32_t i = 0; i < t->nopen; i++) {
        conn *c = t->by_fd[t->open[i]];
        if (c->shut || (addr && strcmp(c->addr, addr)))
            continue;
        if ((!c->routed || c->revoked) && (!mute || c->active < mute->active))
            mute = c;
        if (!idlest || c->active < idlest->active)
            idlest = c;
    }
    if (mute) {
        shed(t, mute,
             mute->revoked ? "a revoked key at a connection cap (seconds since its last request)"
                           : "no request yet at a connection cap (seconds open)",
             (uint64_t)(mono_s() - mute->active), 0, false);
        conn_closed(t, mute->fd);
        return true;
    }
    if (!idlest || mono_s() - idlest->active < IDLE_EVICT_S)
        return false;
    shed(t, idlest, "silence at a connection cap (seconds idle)", (uint64_t)(mono_s() - idlest->active),
         (uint64_t)IDLE_EVICT_S, false);
    conn_closed(t, idlest->fd); /* its slot is free now; its DISCONNECTED event finds nothing */
    return true;
}

/* refuse shuts a connection a cap refuses. Each cap's refusals are logged at their own
 * pace, so that a flood of one kind does not hide the other. */
static void refuse(conn_table *t, int fd, uint64_t *kind, const char *why)
{
    hang_up(fd);
    t->st.refused++;
    t->shut_unreported++;
    if (logged(++*kind))
        log_warn("refused a connection (%" PRIu64 " so far): %s", t->st.refused, why);
}

bool conn_was_shut(conn_table *t)
{
    if (!t->shut_unreported)
        return false;
    t->shut_unreported--;
    return true;
}

bool conn_accepted(conn_table *t, int fd, char *why, size_t cap)
{
    char addr[INET6_ADDRSTRLEN] = "local";
    uint16_t port = 0;
    bool tcp = peer(fd, addr, sizeof addr, &port);
    if (find(t, fd)) /* its DISCONNECTED event was lost: the number is reused */
        conn_closed(t, fd);
    if (t->nopen >= t->lim.max_total && !make_room(t, NULL)) {
        snprintf(why, cap, "from %s: the daemon already has %u connections "
                 "(commands.max_connections)", addr, t->nopen);
        refuse(t, fd, &t->logged_total, why);
        return false;
    }
    uint32_t same = tcp ? from_addr(t, addr) : 0;
    if (tcp && same >= t->lim.max_per_addr && make_room(t, addr))
        same--;
    if (tcp && same >= t->lim.max_per_addr) {
        snprintf(why, cap, "%s already has %u connections (commands.max_connections_per_address)",
                 addr, same);
        refuse(t, fd, &t->logged_addr, why);
        return false;
    }
    conn *c = calloc(1, sizeof *c);
    if (!c || !grow(t, fd)) {
        free(c);
        snprintf(why, cap, "no memory for another connection");
        hang_up(fd);
        return false;
    }
    struct stat st;
    c->fd = fd, c->tcp = tcp, c->port = port;
    c->ino = fstat(fd, &st) == 0 ? st.st_ino : 0;
    c->active = mono_s();
    snprintf(c->addr, sizeof c->addr, "%s", addr);
    t->by_fd[fd] = c;
    t->open[t->nopen++] = fd;
    t->st.open = t->nopen;
    return true;
}

void conn_closed(conn_table *t, int fd)
{
    conn *c = find(t, fd);
    if (!c)
        return;
    for (uint32_t i = 0; i < t->nopen; i++)
        if (t->open[i] == fd) {
            t->open[i] = t->open[--t->nopen];
            break;
        }
    t->by_fd[fd] = NULL;
    free(c);
    t->st.open = t->nopen;
}

/* ZMTP 3: a frame is a flags byte, a 1- or 8-byte size, then the body. CURVE wraps each
 * frame's flags and payload in a MESSAGE command: name (8), nonce (8), MAC (16) and
 * the flags byte (1). */
uint64_t conn_frame_bytes(const conn_table *t, size_t n)
{
    uint64_t body = t->lim.curve ? n + 33 : n;
    return body + (body > 255 ? 9 : 2);
}

void conn_read(conn_table *t, int fd, uint64_t wire)
{
    conn *c = find(t, fd);
    /* libzmq's ROUTER reads its pipes in turn, one message each, and a zmq_poll takes
     * in every pipe that has a message: nopen + 2 reads after one (the ROUTER keeps one
     * message ahead) have taken one from every connection that had one at the poll. */
    if (t->polled && ++t->reads_since_poll >= t->nopen + 2)
        t->fair = true;
    if (c) {
        c->read_wire += wire;
        c->active = mono_s();
    }
}

void conn_sent(conn_table *t, int fd, uint64_t wire)
{
    conn *c = find(t, fd);
    if (c) {
        c->sent_wire += wire;
        c->out_since += wire;
        t->out_now += wire;
    }
}

void conn_set_owner(conn_table *t, int fd, uint64_t owner)
{
    conn *c = find(t, fd);
    if (c)
        c->owner = owner;
}

uint64_t conn_owner_unread(const conn_table *t, uint64_t owner)
{
    uint64_t n = 0;
    for (uint32_t i = 0; i < t->nopen; i++) {
        const conn *c = t->by_fd[t->open[i]];
        if (c->owner == owner)
            n += c->out_held + c->out_since;
    }
    return n;
}

int conn_set_route(conn_table *t, int fd, uint64_t route)
{
    conn *c = find(t, fd);
    if (!c || c->routed) /* a connection's routing id is fixed at its handshake */
        return -1;
    c->route = route, c->routed = true;
    for (uint32_t i = 0; i < t->nopen; i++) {
        const conn *o = t->by_fd[t->open[i]];
        if (o != c && o->routed && o->route == route && !o->shut)
            return o->fd;
    }
    return -1;
}

void conn_set_revoked(conn_table *t, uint64_t owner, bool revoked)
{
    for (uint32_t i = 0; i < t->nopen; i++) {
        conn *c = t->by_fd[t->open[i]];
        if (c->owner == owner)
            c->revoked = revoked;
    }
}

void conn_taken_over(conn_table *t, int fd)
{
    conn *c = find(t, fd);
    if (!c || c->shut || !shut_conn(c))
        return;
    hang_up(fd);
    if (logged(++t->taken_over))
        log_info("closed the connection from %s:%u (%" PRIu64 " so far): a newer connection "
                 "took over its routing id (ZMQ_ROUTER_HANDOVER)", c->addr, c->port, t->taken_over);
}

int conn_owner_fd(const conn_table *t, uint64_t owner)
{
    for (uint32_t i = 0; i < t->nopen; i++) {
        const conn *c = t->by_fd[t->open[i]];
        if (c->owner == owner && !c->shut)
            return c->fd;
    }
    return -1;
}

/* measure is below: the kernel's counts of one connection. */
static void measure(conn *c);

uint64_t conn_owner_unread_now(conn_table *t, uint64_t owner)
{
    for (uint32_t i = 0; i < t->nopen; i++) {
        conn *c = t->by_fd[t->open[i]];
        if (c->owner != owner || c->shut)
            continue;
        uint64_t was = c->out_held + c->out_since, in = c->in_held;
        measure(c);
        c->in_held = in; /* what it received is judged at the checks (conn_check) */
        t->out_now = (t->out_now > was ? t->out_now - was : 0) + c->out_held;
    }
    return conn_owner_unread(t, owner);
}

uint64_t conn_held(const conn_table *t, int fd)
{
    const conn *c = find(t, fd);
    return c ? c->out_held : 0;
}

uint64_t conn_unread_total(const conn_table *t)
{
    return t->out_now;
}

uint64_t conn_unread(const conn_table *t, int fd)
{
    const conn *c = find(t, fd);
    return c ? c->out_held + c->out_since : 0;
}

static uint64_t minus(uint64_t a, uint64_t b)
{
    return a > b ? a - b : 0;
}

/* measure: what libzmq holds for c, from the kernel's counts. Data still in the kernel's
 * buffers is not the daemon's memory; it is asked for only when the cheap bound is big. */
static void measure(conn *c)
{
    struct tcp_info ti;
    socklen_t len = sizeof ti;
    c->out_since = 0;
    if (!c->tcp || getsockopt(c->fd, IPPROTO_TCP, TCP_INFO, &ti, &len) != 0 ||
        len < offsetof(struct tcp_info, tcpi_bytes_received) + sizeof ti.tcpi_bytes_received) {
        c->in_held = c->out_held = 0;
        return;
    }
    c->in_held = minus(ti.tcpi_bytes_received, c->read_wire);
    c->out_held = minus(c->sent_wire, ti.tcpi_bytes_acked);
    int q = 0;
    if (c->in_held > REFINE_BYTES && ioctl(c->fd, SIOCINQ, &q) == 0)
        c->in_held = minus(c->in_held, (uint64_t)q);
    if (c->out_held > REFINE_BYTES && ioctl(c->fd, SIOCOUTQ, &q) == 0)
        c->out_held = minus(c->out_held, (uint64_t)q);
}

static void shed(conn_table *t, conn *c, const char *what, uint64_t held, uint64_t limit,
                 bool cool)
{
    if (!shut_conn(c))
        return;
    hang_up(c->fd);
    if (cool) /* it held too much (rather than idled at a cap) */
        cool_down(t, c->addr);
    t->shut_unreported++;
    if (logged(++t->st.shed))
        log_warn("closed the connection from %s:%u (%" PRIu64 " so far): it holds %" PRIu64
                 " bytes of %s (limit %" PRIu64 ")",
                 c->addr, c->port, t->st.shed, held, what, limit);
}

void conn_drained(conn_table *t)
{
    t->fair = true;
}

void conn_polled(conn_table *t)
{
    if (!t->polled)
        t->polled = true, t->reads_since_poll = 0;
}

/* unfinished: the bytes c held at the check before the last that belong to no complete
 * message. If nothing was read from c since that check although the daemon has since
 * read every complete message libzmq had (fair), what c held then was all unfinished:
 * a message that never ends holds up everything behind it on its connection. Complete
 * requests waiting their turn are read in a fair round, however many there are; a loop
 * that pauses (a long step, a long request) makes no round, and so sheds no one. */
static uint64_t unfinished(const conn_table *t, const conn *c)
{
    return t->fair && !c->shut && c->read_wire == c->read_at_check ? c->in_before : 0;
}

/* shed_unfinished sheds the connections with the most unfinished bytes until all of
 * them together hold at most limit. */
static uint32_t shed_unfinished(conn_table *t, uint64_t total, uint64_t limit)
{
    uint32_t n = 0;
    while (total > limit) {
        conn *worst = NULL;
        for (uint32_t i = 0; i < t->nopen; i++) {
            conn *c = t->by_fd[t->open[i]];
            if (unfinished(t, c) && (!worst || unfinished(t, c) > unfinished(t, worst)))
                worst = c;
        }
        if (!worst)
            break;
        total -= unfinished(t, worst);
        shed(t, worst, "unfinished messages (all connections)", worst->in_held, limit, true);
        n++;
    }
    return n;
}

/* shed_largest sheds the largest holders until the total is within limit: for the
 * inbound bytes, whatever they hold (the daemon is not keeping up with what it reads,
 * conn_limits in_waiting); for the outbound, the largest unread replies. */
static uint32_t shed_largest(conn_table *t, bool in, uint64_t total, uint64_t limit)
{
    uint32_t n = 0;
    while (total > limit) {
        conn *worst = NULL;
        for (uint32_t i = 0; i < t->nopen; i++) {
            conn *c = t->by_fd[t->open[i]];
            uint64_t h = in ? c->in_held : c->out_held;
            if (h && (!worst || h > (in ? worst->in_held : worst->out_held)))
                worst = c;
        }
        if (!worst)
            break;
        uint64_t h = in ? worst->in_held : worst->out_held;
        total -= h;
        shed(t, worst,
             in ? "received messages unread (all connections)" : "unread replies (all connections)",
             h, limit, true);
        n++;
    }
    return n;
}

/* next_round starts what the next check judges from: what each connection holds and
 * has been read now, and a round still to be made. */
static void next_round(conn_table *t)
{
    for (uint32_t i = 0; i < t->nopen; i++) {
        conn *c = t->by_fd[t->open[i]];
        c->read_at_check = c->read_wire;
        c->in_before = c->in_held;
    }
    t->fair = t->polled = false;
}

/* close_mute closes c if it has sent no request within request_within_s of its
 * connection (conn.h). Its client's libzmq connects again by itself. Only after a fair
 * round (the daemon read all libzmq had): a busy loop may not yet have read a first
 * request that came in time. */
static bool close_mute(conn_table *t, conn *c, double now)
{
    if (t->lim.request_within_s <= 0 || c->routed || c->shut || !t->fair ||
        now - c->active < t->lim.request_within_s)
        return false;
    if (!shut_conn(c))
        return true;
    if (logged(++t->mute)) /* first: its peer may look for the cause as soon as it is closed */
        log_info("closed the connection from %s:%u (%" PRIu64 " so far): no request in %.0f s "
                 "(under CURVE a routing id in use is not read: ROUTER_HANDOVER is off)",
                 c->addr, c->port, t->mute, t->lim.request_within_s);
    hang_up(c->fd);
    return true;
}

uint32_t conn_check(conn_table *t)
{
    double now = t->lim.request_within_s > 0 ? mono_s() : 0;
    uint64_t in = 0, out = 0, stuck = 0;
    uint32_t n = 0;
    t->alert = false;
    for (uint32_t i = 0; i < t->nopen; i++) {
        conn *c = t->by_fd[t->open[i]];
        if (close_mute(t, c, now)) {
            n++;
            continue;
        }
        measure(c);
        uint64_t u = unfinished(t, c);
        if (u > t->lim.in_per_conn) {
            shed(t, c, "unfinished messages", c->in_held, t->lim.in_per_conn, true), n++;
            continue;
        }
        /* Possibly unfinished: judged at the next check, which comes sooner. */
        if (c->in_held > ALERT_BYTES && c->read_wire == c->read_at_check)
            t->alert = true;
        in += c->in_held, out += c->out_held, stuck += u;
    }
    uint32_t m = shed_unfinished(t, stuck, t->lim.in_total);
    n += m;
    if (!m)
        n += shed_largest(t, true, in, t->lim.in_waiting);
    next_round(t);
    t->st.in_held = in, t->st.out_held = out;
    t->out_now = out;
    if (in > t->st.in_peak)
        t->st.in_peak = in;
    if (out > t->st.out_peak)
        t->st.out_peak = out;
    n += shed_largest(t, false, out, t->lim.out_total);
    return n;
}

bool conn_alert(const conn_table *t)
{
    return t->alert;
}

conn_stats conn_get_stats(const conn_table *t)
{
    return t->st;
}
