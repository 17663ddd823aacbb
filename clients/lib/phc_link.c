/* phc_link.c - a client's connection to physarumd's command socket: a DEALER, a CURVE
 * client when given keys, and a monitor on its handshakes. libzmq gives a client that the
 * daemon refuses nothing but silence; only the monitor sees the failed handshake, so a
 * call that times out can say "refused" instead of "is physarumd running?".
 */
#include "phc.h"
#include "phc_int.h"

#include <ctype.h>
#include <errno.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>
#include <zmq.h>

/* Replies are at most a frame of commands.max_frame_bytes (64 MiB) and its map. */
#define PHC_REPLY_MAX ((int64_t)65 << 20)

struct phc_link {
    void *ctx, *sock;
    void *mon; /* PAIR: the socket's failed handshakes */
    bool curve;
    bool tag_ids;  /* phc_link_opts.tag_ids */
    uint64_t next; /* the next request's id when tagging */
    char endpoint[200];
};

static ph_err set_curve(void *sock, const phc_link_opts *o, ph_msg *msg)
{
    phc_key server, secret, pub;
    ph_err e;
    if (!o->key)
        return ph_fail(msg, PH_EINVAL, "CURVE needs both --server-key and --key");
    if ((e = phc_key_arg(o->server_key, &server, msg)) ||
        (e = phc_key_read(o->key, true, &secret, msg)))
        return e;
    if (zmq_curve_public(pub.z85, secret.z85) != 0)
        return ph_fail(msg, PH_EINVAL, "%s: not a CURVE secret key", o->key);
    if (zmq_setsockopt(sock, ZMQ_CURVE_SERVERKEY, server.z85, PHC_Z85_LEN + 1) ||
        zmq_setsockopt(sock, ZMQ_CURVE_PUBLICKEY, pub.z85, PHC_Z85_LEN + 1) ||
        zmq_setsockopt(sock, ZMQ_CURVE_SECRETKEY, secret.z85, PHC_Z85_LEN + 1))
        return ph_fail(msg, PH_EINVAL, "cannot set CURVE keys: %s", zmq_strerror(zmq_errno()));
    return PH_OK;
}

/* watch starts the monitor; it must exist before the connection does. An unlisted key
 * fails with AUTH; no keys with PROTOCOL, or with NO_DETAIL when the CURVE daemon hangs
 * up first (both seen); a wrong server key only with NO_DETAIL (the daemon cannot
 * decrypt the hello and hangs up). */
static void *watch(void *ctx, void *sock)
{
    char ep[64];
    int events = ZMQ_EVENT_HANDSHAKE_FAILED_AUTH | ZMQ_EVENT_HANDSHAKE_FAILED_PROTOCOL |
                 ZMQ_EVENT_HANDSHAKE_FAILED_NO_DETAIL;
    snprintf(ep, sizeof ep, "inproc://phc.monitor.%p", sock);
    if (zmq_socket_monitor(sock, ep, events))
        return NULL;
    void *mon = zmq_socket(ctx, ZMQ_PAIR);
    if (mon && zmq_connect(mon, ep) != 0) {
        zmq_close(mon);
        return NULL;
    }
    return mon;
}

static ph_err setup(phc_link *l, const phc_link_opts *o, ph_msg *msg)
{
    int linger = 0;
    int64_t max = PHC_REPLY_MAX;
    if (!l->ctx || !(l->sock = zmq_socket(l->ctx, ZMQ_DEALER)))
        return ph_fail(msg, PH_ENOMEM, "cannot make a ZeroMQ socket");
    zmq_setsockopt(l->sock, ZMQ_LINGER, &linger, sizeof linger);
    zmq_setsockopt(l->sock, ZMQ_MAXMSGSIZE, &max, sizeof max);
    if (o->name && zmq_setsockopt(l->sock, ZMQ_ROUTING_ID, o->name, strlen(o->name)))
        return ph_fail(msg, PH_EINVAL, "bad client name '%s'", o->name);
    ph_err e = l->curve ? set_curve(l->sock, o, msg) : PH_OK;
    if (e)
        return e;
    /* Watched with or without CURVE: a daemon that requires CURVE fails a plain client's
     * handshake without a word, and the monitor is the only way to tell the user why. */
    if (!(l->mon = watch(l->ctx, l->sock)))
        return ph_fail(msg, PH_EINVAL, "cannot monitor the handshake");
    if (zmq_connect(l->sock, o->endpoint) != 0)
        return ph_fail(msg, PH_EINVAL, "bad endpoint '%s': %s", o->endpoint,
                       zmq_strerror(zmq_errno()));
    return PH_OK;
}

phc_link *phc_link_open(const phc_link_opts *o, ph_msg *msg)
{
    phc_link *l = calloc(1, sizeof *l);
    if (!l) {
        ph_fail(msg, PH_ENOMEM, "no memory");
        return NULL;
    }
    l->ctx = zmq_ctx_new();
    l->curve = o->server_key != NULL;
    l->tag_ids = o->tag_ids;
    l->next = 1;
    snprintf(l->endpoint, sizeof l->endpoint, "%s", o->endpoint);
    if (setup(l, o, msg)) {
        phc_link_close(l);
        return NULL;
    }
    return l;
}

void phc_link_close(phc_link *l)
{
    if (!l)
        return;
    /* The monitor is stopped before either socket closes: its inproc pair otherwise can
     * outlive them and hold zmq_ctx_term (and the user) forever, e.g. after a bad
     * endpoint. */
    if (l->sock && l->mon)
        zmq_socket_monitor(l->sock, NULL, 0);
    if (l->mon)
        zmq_close(l->mon);
    if (l->sock)
        zmq_close(l->sock);
    if (l->ctx)
        zmq_ctx_term(l->ctx);
    free(l);
}

void *phc_link_socket(phc_link *l)
{
    return l->sock;
}

void *phc_link_monitor(phc_link *l)
{
    return l->mon;
}

static long now_ms(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (long)t.tv_sec * 1000 + t.tv_nsec / 1000000;
}

/* refused is true when the monitor saw a handshake fail; it does not wait. */
static bool refused(phc_link *l)
{
    bool seen = false;
    zmq_msg_t m;
    zmq_msg_init(&m);
    while (zmq_msg_recv(&m, l->mon, ZMQ_DONTWAIT) >= 0) {
        seen |= zmq_msg_size(&m) == 6; /* the event frame; only failures are watched */
        while (zmq_msg_more(&m) && zmq_msg_recv(&m, l->mon, 0) >= 0) {
        }
    }
    zmq_msg_close(&m);
    return seen;
}

static ph_err silence(phc_link *l, long timeout_ms, ph_msg *msg)
{
    if (!refused(l))
        return ph_fail(msg, PH_EIO, "no reply from %s within %g s (is physarumd running?)",
                       l->endpoint, timeout_ms / 1000.0);
    if (l->curve)
        return ph_fail(msg, PH_EDENIED,
                       "%s refused this client's CURVE key (or the server key is wrong)",
                       l->endpoint);
    return ph_fail(msg, PH_EDENIED,
                   "%s failed the handshake: a daemon with CURVE on needs --server-key and --key "
                   "(or it is not physarumd)",
                   l->endpoint);
}

/* wait_reply waits until deadline (now_ms) for a reply: 1 when one is there, 0 when
 * none came, -1 when a signal interrupted the wait. It watches the monitor too, and
 * gives up at once when a handshake failed: the daemon will never answer a client it
 * refused, so waiting out the timeout would only hide why. */
static int wait_reply(phc_link *l, long deadline)
{
    zmq_pollitem_t it[2] = {{l->sock, 0, ZMQ_POLLIN, 0}, {l->mon, 0, ZMQ_POLLIN, 0}};
    long left;
    while ((left = deadline - now_ms()) > 0) {
        int n = zmq_poll(it, 2, left);
        if (n < 0)
            return zmq_errno() == EINTR ? -1 : 0;
        if (n == 0)
            return 0;
        if (it[0].revents & ZMQ_POLLIN)
            return 1;
        if (it[1].revents & ZMQ_POLLIN)
            return 0; /* silence() reads the event and says what failed */
    }
    return 0;
}

/* echoes: the reply carries id as its "id" (the daemon echoes it unchanged). */
static bool echoes(const phc_reply *reply, uint64_t id)
{
    const msgpack_object *o = phc_field(phc_reply_map(reply), "id");
    return o && o->type == MSGPACK_OBJECT_POSITIVE_INTEGER && o->via.u64 == id;
}

/* receive takes the next reply, or NULL with msg when it is not one map. */
static phc_reply *receive(phc_link *l, ph_msg *msg)
{
    phc_reply *reply = NULL;
    zmq_msg_t m;
    zmq_msg_init(&m);
    if (zmq_msg_recv(&m, l->sock, 0) >= 0)
        reply = phc_reply_parse(zmq_msg_data(&m), zmq_msg_size(&m), msg);
    else
        ph_fail(msg, PH_EIO, "cannot receive from %s", l->endpoint);
    zmq_msg_close(&m);
    return reply;
}

ph_err phc_call(phc_link *l, const phc_req *r, long timeout_ms, phc_reply **out, ph_msg *msg)
{
    msgpack_sbuffer sb;
    msgpack_sbuffer_init(&sb);
    uint64_t id = l->next++;
    if (l->tag_ids)
        phc_req_bytes_id(r, id, &sb);
    else
        phc_req_bytes(r, &sb);
    int sent = zmq_send(l->sock, sb.data, sb.size, 0);
    msgpack_sbuffer_destroy(&sb);
    *out = NULL;
    if (sent < 0)
        return ph_fail(msg, PH_EIO, "cannot send to %s: %s", l->endpoint,
                       zmq_strerror(zmq_errno()));
    long deadline = now_ms() + timeout_ms;
    for (;;) {
        int got = wait_reply(l, deadline);
        if (got < 0)
            return ph_fail(msg, PH_EINTR, "interrupted while waiting for %s", l->endpoint);
        if (!got)
            return silence(l, timeout_ms, msg);
        phc_reply *reply = receive(l, msg);
        if (!reply)
            return PH_EFORMAT;
        if (!l->tag_ids || echoes(reply, id)) {
            *out = reply;
            return PH_OK;
        }
        phc_reply_free(reply); /* the reply to a call given up on */
    }
}

char *phc_default_name(const char *program, char *out, size_t cap)
{
    char host[64] = "";
    if (gethostname(host, sizeof host) != 0 || !host[0])
        snprintf(host, sizeof host, "host");
    host[sizeof host - 1] = 0;
    for (char *p = host; *p; p++)
        if (!isalnum((unsigned char)*p) && *p != '.' && *p != '-' && *p != '_')
            *p = '_';
    snprintf(out, cap, "%s-%s-%ld", program, host, (long)getpid());
    return out;
}
