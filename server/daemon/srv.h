/* srv.h - the command endpoint: a ZeroMQ ROUTER socket serving any number of clients,
 * a transport that knows nothing of commands.
 *
 * Each request (a REQ client's [identity, "", body] or a DEALER's [identity, body]) is
 * answered exactly once, with the same envelope: at once by the request hook, or later,
 * when the hook kept the request (srv_keep) and answers it with srv_answer. Connections
 * are capped and measured by conn.h; the hooks hear of what the commands must know:
 * closed connections, silent clients, refused handshakes.
 */
#ifndef SRV_H
#define SRV_H

#include "config.h"

#include <msgpack.h>
#include <stdbool.h>

typedef struct srv srv_t;
typedef struct srv_call srv_call; /* a request being handled */
typedef struct srv_kept srv_kept; /* a request whose reply waits */

/* What the command socket holds (conn.h), for status. */
typedef struct {
    uint32_t connections;
    uint64_t connections_refused, connections_shed;
    uint64_t in_held, out_held, in_peak, out_peak; /* bytes */
    uint64_t polls, polls_skipped; /* srv_poll's real polls, and those skipped (srv_idle) */
} srv_stats;

typedef struct {
    void *ctx;
    /* request: a request of client on connection conn; true with the reply in out, or
     * false when the hook kept the call (srv_keep) to answer later. */
    bool (*request)(void *ctx, srv_call *call, const char *client, int conn, const char *data,
                    size_t len, msgpack_sbuffer *out);
    /* reject: the reply to a request refused before it was read (too large, malformed,
     * its client's replies unread). */
    void (*reject)(void *ctx, const char *client, ph_err code, const char *why,
                   msgpack_sbuffer *out);
    void (*closed)(void *ctx, int conn); /* a connection closed: forget what it kept */
    /* release: client left or fell silent, and the config releases its stimuli. */
    void (*release)(void *ctx, const char *client, const char *why);
    void (*refused)(void *ctx, uint64_t refused_so_far); /* a handshake was refused */
} srv_hooks;

/* srv_create binds cfg->endpoint; NULL with msg naming the endpoint on failure (e.g. the
 * port is in use). */
srv_t *srv_create(const cfg_t *cfg, ph_msg *msg);
void srv_destroy(srv_t *s);

/* srv_set_hooks connects the transport to the commands; srv_poll does nothing before. */
void srv_set_hooks(srv_t *s, const srv_hooks *h);

/* srv_keep takes the call's envelope so that it can be answered after the request hook
 * returns; NULL when there is no memory (then the hook answers at once). */
srv_kept *srv_keep(srv_call *call);

/* srv_answer sends the reply to a kept request and frees it; srv_forget frees it
 * unanswered (its connection closed). Kept requests must be answered or forgotten
 * before srv_destroy. */
void srv_answer(srv_t *s, srv_kept *k, const msgpack_sbuffer *reply);
void srv_forget(srv_kept *k);

/* srv_poll waits up to timeout_ms (0 = do not wait) for requests and handles those that
 * have arrived, until budget_s seconds are spent or a batch limit is reached, so that a
 * flood of requests cannot stop the model. Returns how many requests it took. */
int srv_poll(srv_t *s, long timeout_ms, double budget_s);

/* srv_busy_s: the seconds the last srv_poll spent handling requests (not waiting). */
double srv_busy_s(const srv_t *s);

/* srv_idle: nothing has arrived since a poll last found nothing, and no request came
 * for a millisecond before it. A poll now would take no request, and srv_poll skips
 * it (a poll is a system call, and on this project's VMs one after each step slows the
 * step). A thread watches the sockets for this (wake.h), so it costs a load. */
bool srv_idle(const srv_t *s);

/* srv_get_stats: connections and what they hold (status reports it). */
srv_stats srv_get_stats(const srv_t *s);

/* srv_clients returns the number of clients heard from in the last 60 seconds, as
 * counted at most four times a second. */
uint32_t srv_clients(const srv_t *s);

/* srv_revoked: under CURVE, whether client name ("k-" and its key) is no longer allowed:
 * allowed_keys_file was reloaded without it since its handshake. */
bool srv_revoked(const srv_t *s, const char *name);

/* srv_keys_reloaded: after curve.allowed_keys_file was read again, the connections of
 * the keys taken out are the first to make room at a connection cap (conn.h). */
void srv_keys_reloaded(srv_t *s);

/* srv_denied: srv_revoked, and if so the request counted and now and then logged. */
bool srv_denied(srv_t *s, const char *name);

#endif
