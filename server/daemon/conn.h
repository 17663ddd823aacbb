/* conn.h - the command socket's connections, each with the bytes a peer makes the
 * daemon hold, and the caps that bound them.
 *
 * libzmq bounds neither of the two ways a peer can make a ROUTER hold memory: the
 * parts of a multi-part message that never ends (the high-water mark counts whole
 * messages only, so the parts pile up where the daemon cannot read them), and replies
 * that are never read (the high-water mark counts messages, not bytes). It does tell
 * the daemon each connection's descriptor (monitor events, ZMQ_SRCFD), and the kernel
 * counts each TCP connection's bytes (TCP_INFO). The difference between what arrived
 * and what the daemon has read is what libzmq holds for that peer; likewise between
 * what the daemon sent and what left the socket. conn measures both, and sheds the
 * connection that holds the most when a total is exceeded: shutdown(2) on its
 * descriptor makes libzmq close it and free what it held. A connection is shed for an
 * unfinished message only when nothing was read from it while the daemon read every
 * complete message libzmq had (conn_drained): an unfinished message holds up its
 * connection, while complete ones waiting their turn (at most RCVHWM, srv.c) are read,
 * and never count against it. Only if all connections together hold more than
 * in_waiting unread, complete or not (the daemon is not keeping up), is the largest
 * holder shed whatever it holds. The shed peer's address has its new handshakes
 * delayed by a second, so that it cannot at once make the daemon decode its flood
 * again; other clients from that address are delayed, not refused. At a connection cap, the
 * oldest connection that has sent no request (or is of a revoked key) makes room, else
 * the one silent longest if it has been silent for 5 s. Under CURVE a
 * connection must send its first request within request_within_s: libzmq, without
 * handover there (srv.c), never reads a newcomer under a routing id in use, and closing
 * it lets its client's libzmq connect again, and be read once that routing id is free.
 *
 * Connections that are not TCP (ipc://) carry no byte counts: they are counted, and
 * closed at a cap or for sending no request as TCP ones are.
 */
#ifndef CONN_H
#define CONN_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

typedef struct conn_table conn_table;

typedef struct {
    uint32_t max_total;    /* connections at once */
    uint32_t max_per_addr; /* connections at once from one peer address */
    uint64_t in_per_conn;  /* wire bytes of unfinished messages, per connection */
    uint64_t in_total;     /* ... over all connections */
    uint64_t in_waiting;   /* wire bytes received and not yet read, complete or not, in all */
    uint64_t out_per_conn; /* reply bytes queued in libzmq, per connection */
    uint64_t out_total;    /* ... over all connections */
    bool curve;            /* frames carry CURVE's MESSAGE framing */
    double request_within_s; /* a connection with no request this long is closed (0: never) */
} conn_limits;

typedef struct {
    uint32_t open;          /* connections now */
    uint64_t refused;       /* connections shut at accept by a cap */
    uint64_t shed;          /* connections shut for holding too many bytes */
    uint64_t in_held;       /* bytes received and unread, at the last check */
    uint64_t out_held;      /* reply bytes queued, at the last check */
    uint64_t in_peak, out_peak;
} conn_stats;

conn_table *conn_create(const conn_limits *l);
void conn_destroy(conn_table *t);

/* conn_accepted registers a new connection. When a cap refuses it, it is shut down,
 * why says which cap, and false is returned. */
bool conn_accepted(conn_table *t, int fd, char *why, size_t cap);

/* conn_cooling_until: when addr's cool-down ends (a connection of it was shed for what
 * it held less than a second ago), or 0. Its new handshakes wait until then. */
double conn_cooling_until(const conn_table *t, const char *addr);

/* conn_closed forgets fd's connection. */
void conn_closed(conn_table *t, int fd);

/* conn_was_shut: whether a failed handshake just reported is of a connection the table
 * shut (its cap refused it, or it held too much). Each call accounts for one. */
bool conn_was_shut(conn_table *t);

/* conn_known tells whether fd is a connection of the table. */
bool conn_known(const conn_table *t, int fd);

/* conn_alive: fd is known and was not shed (a shed connection's unread requests are
 * dropped: its replies could only pile up in a pipe that is closing). */
bool conn_alive(const conn_table *t, int fd);

/* conn_frame_bytes is the size on the wire of one frame of n payload bytes. */
uint64_t conn_frame_bytes(const conn_table *t, size_t n);

/* conn_read counts wire bytes of a message the daemon read from fd; conn_sent, of one
 * it queued for fd. */
void conn_read(conn_table *t, int fd, uint64_t wire);
void conn_sent(conn_table *t, int fd, uint64_t wire);

/* conn_drained: the ROUTER had no complete message left (a read or a poll found none),
 * so every connection's complete messages were read. conn_polled: a zmq_poll found one;
 * the reads after it are counted (conn_read) towards a round that reads every
 * connection's. A connection is judged to hold an unfinished message only by a check
 * after such a round (conn_check). */
void conn_drained(conn_table *t);
void conn_polled(conn_table *t);

/* conn_unread returns the reply bytes fd's peer has not taken yet (as of the last
 * check, plus what was sent since). */
uint64_t conn_unread(const conn_table *t, int fd);

/* conn_set_owner records whose fd is (a hash of the client's name: with CURVE, of its
 * key), and conn_owner_unread sums the unread replies of all of that owner's connections:
 * the unread-reply budget is the client's, however many connections it opens. */
void conn_set_owner(conn_table *t, int fd, uint64_t owner);
uint64_t conn_owner_unread(const conn_table *t, uint64_t owner);

/* conn_set_route records the routing id (its hash) of fd's first request, and returns
 * another open connection that had it, or -1. libzmq's handover gives the newer the id
 * and leaves the older open but unread: its peer, never told, would wait for ever, and
 * the replies owed to it would go to the newer connection, with CURVE maybe another key's. */
int conn_set_route(conn_table *t, int fd, uint64_t route);

/* conn_set_revoked marks owner's connections as of a key no longer allowed (at a
 * connection cap they make room first, as connections that never spoke do), or again
 * allowed. */
void conn_set_revoked(conn_table *t, uint64_t owner, bool revoked);

/* conn_taken_over closes fd, whose routing id a newer connection took over. */
void conn_taken_over(conn_table *t, int fd);

/* conn_owner_fd: an open connection of owner that was not shed, or -1. */
int conn_owner_fd(const conn_table *t, uint64_t owner);

/* conn_owner_unread_now: the same, measured now. Between checks every reply sent counts
 * as unread, and a client reading 64 KB replies as fast as they came (thousands a
 * second, 8 requests in flight) passed 4 MiB in one 10 ms interval while holding none. */
uint64_t conn_owner_unread_now(conn_table *t, uint64_t owner);

/* conn_held: fd's unread reply bytes at the last check only. */
uint64_t conn_held(const conn_table *t, int fd);

/* conn_unread_total: the same over all connections. */
uint64_t conn_unread_total(const conn_table *t);

/* conn_check measures every connection and sheds those over a limit, the largest
 * holders first while a total is exceeded. Returns how many it shed; each is logged. */
uint32_t conn_check(conn_table *t);

/* conn_alert: at the last check, some connection held more than a few KiB with nothing
 * read from it: check again soon (an empty frame on the wire is 32 times its size in
 * memory, and libzmq decodes about a megabyte of them in 10 ms). */
bool conn_alert(const conn_table *t);

conn_stats conn_get_stats(const conn_table *t);

#endif
