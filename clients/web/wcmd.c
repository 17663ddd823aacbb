/* wcmd.c - the command link of physarum-web (wcmd.h): one thread holding one DEALER, with
 * every call sent as it comes and its reply matched by id, so that a slow call (a long
 * `step`) holds up only its own reply, never another browser's. */
#include "wcmd.h"

#include <errno.h>
#include <pthread.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/eventfd.h>
#include <time.h>
#include <unistd.h>
#include <zmq.h>

/* A reply without an id answers a request the daemon could not read (PROTOCOL.md
 * "Request envelope"), and goes to the oldest call in flight that is not a step; so what
 * the daemon cannot read is not sent (a repeated key; more than WCMD_MAX_REQUEST bytes,
 * commands.max_message_bytes by default), and the in-order calls given up on are
 * remembered (LOST_MAX of them), so that a late id-less reply to one of them is not
 * taken for the next browser's. */
#define WCMD_MAX_REQUEST 65536
#define LOST_MAX 64

typedef struct job {
    uint64_t conn;
    uint32_t call;
    phc_req *req;
    uint64_t tag;    /* our id of it: the daemon echoes it as the first of "id" */
    bool in_order;   /* answered in the order sent: any command but a step */
    long sent_ms;
    wcmd_done done;
    struct job *next;
} job;

typedef struct {
    job *head, *tail;
    size_t n;
} jobs;

struct wcmd {
    phc_link_opts opts;
    char *endpoint, *name, *server_key, *key; /* the copies opts points into */
    phc_link *link;
    void *sock, *mon; /* the link's DEALER, and the PAIR of its failed handshakes */
    int efd;       /* eventfd: a call was submitted, or stop */
    long timeout_ms;
    size_t max_waiting;
    void (*wake)(void *);
    void *wake_u;
    pthread_t thread;
    pthread_mutex_t mu;
    jobs in, out;  /* under mu */
    size_t held;   /* under mu: calls submitted and not yet taken */
    jobs flight;   /* the worker's: sent, no reply yet, oldest first */
    uint64_t next_tag;
    uint64_t lost[LOST_MAX]; /* in-order calls given up on, unanswered: their tags, up */
    size_t nlost;
    long answered_ms; /* when the daemon last answered anything; -1: never */
    long refused_ms;  /* when the monitor last saw a handshake fail, since the last
                         answer; -1: none */
    bool stop, started;
};

static long now_ms(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (long)t.tv_sec * 1000 + t.tv_nsec / 1000000;
}

/* ---- job lists ----------------------------------------------------------------------- */

static void push(jobs *q, job *j)
{
    j->next = NULL;
    if (q->tail)
        q->tail->next = j;
    else
        q->head = j;
    q->tail = j;
    q->n++;
}

/* unlink_job takes j (which must be in q) out of q. */
static void unlink_job(jobs *q, job *j)
{
    job *prev = NULL;
    for (job *k = q->head; k; prev = k, k = k->next)
        if (k == j) {
            if (prev)
                prev->next = j->next;
            else
                q->head = j->next;
            if (q->tail == j)
                q->tail = prev;
            q->n--;
            return;
        }
}

static job *pop(jobs *q)
{
    job *j = q->head;
    if (j)
        unlink_job(q, j);
    return j;
}

static void free_jobs(jobs *q)
{
    job *j;
    while ((j = pop(q))) {
        phc_req_free(j->req);
        free(j->done.json);
        phc_reply_free(j->done.reply);
        free(j);
    }
}

/* ---- the link ------------------------------------------------------------------------ */

static ph_err open_link(wcmd *w, ph_msg *msg)
{
    if (!(w->link = phc_link_open(&w->opts, msg)))
        return PH_EINVAL;
    w->sock = phc_link_socket(w->link), w->mon = phc_link_monitor(w->link);
    return PH_OK;
}

static void close_link(wcmd *w)
{
    phc_link_close(w->link);
    w->link = NULL, w->sock = w->mon = NULL;
}

/* ---- ids ----------------------------------------------------------------------------- */

static bool is_str(const msgpack_object *o, const char *s)
{
    size_t n = strlen(s);
    return o->type == MSGPACK_OBJECT_STR && o->via.str.size == n && !memcmp(o->via.str.ptr, s, n);
}

/* tag packs j's request with each "id" v replaced by [tag, v], or "id": [tag] added when
 * it has none: the daemon echoes id unchanged, so the reply names its call whatever id
 * the browser chose, and reply_json gives the browser its own back. */
static bool tag(job *j, msgpack_sbuffer *out)
{
    msgpack_sbuffer raw;
    msgpack_sbuffer_init(&raw);
    phc_req_bytes(j->req, &raw);
    msgpack_unpacked u;
    msgpack_unpacked_init(&u);
    bool ok = msgpack_unpack_next(&u, raw.data, raw.size, NULL) == MSGPACK_UNPACK_SUCCESS &&
              u.data.type == MSGPACK_OBJECT_MAP;
    if (ok) {
        const msgpack_object_map *m = &u.data.via.map;
        bool has_id = false;
        for (uint32_t i = 0; i < m->size; i++)
            has_id |= is_str(&m->ptr[i].key, "id");
        msgpack_packer pk;
        msgpack_packer_init(&pk, out, msgpack_sbuffer_write);
        msgpack_pack_map(&pk, m->size + !has_id);
        for (uint32_t i = 0; i < m->size; i++) {
            const msgpack_object_kv *kv = &m->ptr[i];
            msgpack_pack_object(&pk, kv->key);
            if (is_str(&kv->key, "cmd") && (is_str(&kv->val, "step") ||
                                            is_str(&kv->val, "barrier_step")))
                j->in_order = false; /* its reply comes after its steps */
            if (is_str(&kv->key, "id")) {
                msgpack_pack_array(&pk, 2);
                msgpack_pack_uint64(&pk, j->tag);
            }
            msgpack_pack_object(&pk, kv->val);
        }
        if (!has_id) {
            phc_pack_str(&pk, "id");
            msgpack_pack_array(&pk, 1);
            msgpack_pack_uint64(&pk, j->tag);
        }
    }
    msgpack_unpacked_destroy(&u);
    msgpack_sbuffer_destroy(&raw);
    return ok;
}

/* reply_json is the reply as JSON with the browser's own id in place of ours (none when
 * it gave none). */
static char *reply_json(const msgpack_object *map, size_t *len)
{
    const msgpack_object_map *m = &map->via.map;
    msgpack_object_kv *kv = malloc((m->size ? m->size : 1) * sizeof *kv);
    if (!kv)
        return NULL;
    uint32_t n = 0;
    for (uint32_t i = 0; i < m->size; i++) {
        kv[n] = m->ptr[i];
        if (is_str(&kv[n].key, "id")) {
            const msgpack_object *v = &kv[n].val;
            if (v->type != MSGPACK_OBJECT_ARRAY || v->via.array.size != 2)
                continue;
            kv[n].val = v->via.array.ptr[1];
        }
        n++;
    }
    msgpack_object copy = {.type = MSGPACK_OBJECT_MAP, .via.map = {n, kv}};
    char *s = phc_json_text(&copy, len);
    free(kv);
    return s;
}

/* ---- calls --------------------------------------------------------------------------- */

static void finish(wcmd *w, job *j)
{
    phc_req_free(j->req);
    j->req = NULL;
    j->done.conn = j->conn, j->done.call = j->call;
    pthread_mutex_lock(&w->mu);
    push(&w->out, j);
    pthread_mutex_unlock(&w->mu);
    w->wake(w->wake_u);
}

static void fail_job(wcmd *w, job *j, const char *why)
{
    snprintf(j->done.why, sizeof j->done.why, "%s", why);
    finish(w, j);
}

static int by_key(const void *a, const void *b)
{
    const msgpack_object *p = *(const msgpack_object *const *)a, *q = *(const msgpack_object *const *)b;
    if (p->via.str.size != q->via.str.size)
        return p->via.str.size < q->via.str.size ? -1 : 1;
    return memcmp(p->via.str.ptr, q->via.str.ptr, p->via.str.size);
}

/* repeats_key: whether a map in o (at any depth) holds one key twice, which the daemon
 * refuses (bad_format) without reading the request's id. Sorted, not pairwise. */
static bool repeats_key(const msgpack_object *o)
{
    if (o->type == MSGPACK_OBJECT_ARRAY) {
        for (uint32_t i = 0; i < o->via.array.size; i++)
            if (repeats_key(&o->via.array.ptr[i]))
                return true;
        return false;
    }
    if (o->type != MSGPACK_OBJECT_MAP || !o->via.map.size)
        return false;
    const msgpack_object_map *m = &o->via.map;
    const msgpack_object **keys = malloc(m->size * sizeof *keys);
    bool twice = !keys;
    for (uint32_t i = 0; keys && i < m->size; i++) {
        keys[i] = &m->ptr[i].key;
        twice |= keys[i]->type != MSGPACK_OBJECT_STR || repeats_key(&m->ptr[i].val);
    }
    if (!twice) {
        qsort(keys, m->size, sizeof *keys, by_key);
        for (uint32_t i = 1; i < m->size && !twice; i++)
            twice = !by_key(&keys[i - 1], &keys[i]);
    }
    free(keys);
    return twice;
}

/* unreadable says why the daemon could not read the packed request, or NULL. */
static const char *unreadable(const msgpack_sbuffer *sb)
{
    if (sb->size > WCMD_MAX_REQUEST)
        return "the request is larger than the daemon takes (65,536 bytes as msgpack)";
    msgpack_unpacked u;
    msgpack_unpacked_init(&u);
    bool twice = msgpack_unpack_next(&u, sb->data, sb->size, NULL) == MSGPACK_UNPACK_SUCCESS &&
                 repeats_key(&u.data);
    msgpack_unpacked_destroy(&u);
    return twice ? "the request holds a key twice" : NULL;
}

static void send_job(wcmd *w, job *j)
{
    msgpack_sbuffer sb;
    msgpack_sbuffer_init(&sb);
    j->tag = w->next_tag++;
    j->in_order = true;
    j->sent_ms = now_ms();
    const char *bad = NULL;
    if (!tag(j, &sb)) {
        fail_job(w, j, "the request cannot be passed on: it nests deeper than the daemon "
                       "takes (32 levels)");
    } else if ((bad = unreadable(&sb))) {
        fail_job(w, j, bad);
    } else if (zmq_send(w->sock, sb.data, sb.size, ZMQ_DONTWAIT) < 0) {
        char why[300];
        snprintf(why, sizeof why, "cannot send to %s: %s", w->opts.endpoint,
                 zmq_strerror(zmq_errno()));
        fail_job(w, j, why);
    } else {
        push(&w->flight, j);
    }
    msgpack_sbuffer_destroy(&sb);
}

/* owner is the call a reply answers: the one its id names, or, for a reply without one
 * (a request the daemon could not read), the oldest in flight that is not a step
 * (PROTOCOL.md "Request envelope"). NULL: a call given up on. */
/* forget_lost drops the lost tags below `below` (all, with UINT64_MAX), or the one equal
 * to `only`; returns whether it dropped any. */
static bool forget_lost(wcmd *w, uint64_t below, uint64_t only)
{
    size_t k = 0;
    for (size_t i = 0; i < w->nlost; i++)
        if (!(w->lost[i] < below || w->lost[i] == only))
            w->lost[k++] = w->lost[i];
    bool dropped = k < w->nlost;
    w->nlost = k;
    return dropped;
}

static job *owner(wcmd *w, const phc_reply *r)
{
    const msgpack_object *id = phc_field(phc_reply_map(r), "id");
    bool tagged = id && id->type == MSGPACK_OBJECT_ARRAY && id->via.array.size >= 1 &&
                  id->via.array.ptr[0].type == MSGPACK_OBJECT_POSITIVE_INTEGER;
    uint64_t t = tagged ? id->via.array.ptr[0].via.u64 : 0;
    for (job *j = w->flight.head; j; j = j->next) {
        if (!tagged && j->in_order) {
            /* a call given up on before it came first: the reply is its, late */
            if (w->nlost && w->lost[0] < j->tag) {
                memmove(w->lost, w->lost + 1, --w->nlost * sizeof *w->lost);
                return NULL;
            }
            return j;
        }
        if (tagged && t == j->tag) {
            if (j->in_order) /* the daemon answers in order: those before it were */
                forget_lost(w, j->tag, 0);
            return j;
        }
    }
    if (!tagged && w->nlost)
        memmove(w->lost, w->lost + 1, --w->nlost * sizeof *w->lost);
    else if (tagged)
        forget_lost(w, 0, t); /* late, for a call given up on */
    return NULL;
}

static void answer(wcmd *w, job *j, phc_reply *r)
{
    unlink_job(&w->flight, j);
    if (j->conn == WCMD_OWN) {
        j->done.reply = r, j->done.ok = true;
        r = NULL;
    } else if ((j->done.json = reply_json(phc_reply_map(r), &j->done.len))) {
        j->done.ok = true;
    } else {
        snprintf(j->done.why, sizeof j->done.why, "out of memory for the reply");
    }
    phc_reply_free(r);
    finish(w, j);
}

static void receive_all(wcmd *w)
{
    zmq_msg_t m;
    zmq_msg_init(&m);
    while (zmq_msg_recv(&m, w->sock, ZMQ_DONTWAIT) >= 0) {
        ph_msg why;
        phc_reply *r = phc_reply_parse(zmq_msg_data(&m), zmq_msg_size(&m), &why);
        job *j = r ? owner(w, r) : NULL;
        w->answered_ms = now_ms(), w->refused_ms = -1;
        if (j)
            answer(w, j, r);
        else
            phc_reply_free(r); /* late, for a call given up on; or not a reply at all */
    }
    zmq_msg_close(&m);
}

/* silence says why a call got no reply: refused, the daemon busy with others' calls
 * (it answered something since this one was sent), or no daemon at all. */
static void silence(wcmd *w, const job *j, char *why, size_t cap)
{
    double s = w->timeout_ms / 1000.0;
    if (w->refused_ms >= 0)
        snprintf(why, cap, w->opts.server_key
                               ? "%s refused this client's CURVE key (or the server key is wrong)"
                               : "%s failed the handshake: a daemon with CURVE on needs "
                                 "--server-key and --key (or it is not physarumd)",
                 w->opts.endpoint);
    else if (w->answered_ms >= j->sent_ms)
        snprintf(why, cap, "physarumd answers, but not this call within %g s (--timeout): "
                           "a long step? Its reply, if it comes, is dropped", s);
    else
        snprintf(why, cap, "no reply from %s within %g s (is physarumd running?)",
                 w->opts.endpoint, s);
}

/* expire fails the calls past their time; returns ms until the next one's, -1: none. */
static long expire(wcmd *w)
{
    long now = now_ms(), next = -1;
    job *j = w->flight.head, *after;
    for (; j; j = after) {
        after = j->next;
        long left = j->sent_ms + w->timeout_ms - now;
        /* the daemon never answers a client it refused: waiting would only hide why */
        if (left <= 0 || w->refused_ms >= j->sent_ms) {
            unlink_job(&w->flight, j);
            if (j->in_order) { /* its reply may come late, without an id: see owner */
                if (w->nlost == LOST_MAX)
                    memmove(w->lost, w->lost + 1, --w->nlost * sizeof *w->lost);
                w->lost[w->nlost++] = j->tag;
            }
            silence(w, j, j->done.why, sizeof j->done.why);
            finish(w, j);
        } else if (next < 0 || left < next) {
            next = left;
        }
    }
    return next;
}

static void watch_handshakes(wcmd *w)
{
    zmq_msg_t m;
    zmq_msg_init(&m);
    while (zmq_msg_recv(&m, w->mon, ZMQ_DONTWAIT) >= 0) {
        if (zmq_msg_size(&m) == 6) /* the event frame; only failures are watched */
            w->refused_ms = now_ms();
        while (zmq_msg_more(&m) && zmq_msg_recv(&m, w->mon, 0) >= 0) {
        }
    }
    zmq_msg_close(&m);
}

/* send_new sends what was submitted; false when it is time to stop. */
static bool send_new(wcmd *w)
{
    uint64_t n;
    if (read(w->efd, &n, sizeof n) < 0 && errno != EAGAIN) {
        /* nothing to do: the eventfd is only a doorbell */
    }
    pthread_mutex_lock(&w->mu);
    jobs fresh = w->in;
    w->in = (jobs){NULL, NULL, 0};
    bool stop = w->stop;
    pthread_mutex_unlock(&w->mu);
    job *j;
    while ((j = pop(&fresh)))
        if (stop)
            push(&w->flight, j); /* freed by wcmd_destroy */
        else
            send_job(w, j);
    return !stop;
}

static void *worker(void *arg)
{
    wcmd *w = arg;
    while (send_new(w)) {
        zmq_pollitem_t it[3] = {{w->sock, 0, ZMQ_POLLIN, 0},
                                {w->mon, 0, ZMQ_POLLIN, 0},
                                {NULL, w->efd, ZMQ_POLLIN, 0}};
        if (zmq_poll(it, 3, expire(w)) < 0 && zmq_errno() != EINTR)
            break;
        if (it[1].revents & ZMQ_POLLIN)
            watch_handshakes(w);
        if (it[0].revents & ZMQ_POLLIN)
            receive_all(w);
        expire(w);
    }
    return NULL;
}

/* ---- the interface ------------------------------------------------------------------- */

static char *dup_or_null(const char *s)
{
    return s ? strdup(s) : NULL;
}

wcmd *wcmd_create(const phc_link_opts *o, long timeout_ms, size_t max_waiting,
                  void (*wake)(void *), void *wake_u, ph_msg *msg)
{
    wcmd *w = calloc(1, sizeof *w);
    if (!w) {
        ph_fail(msg, PH_ENOMEM, "no memory");
        return NULL;
    }
    w->efd = -1;
    w->endpoint = dup_or_null(o->endpoint), w->name = dup_or_null(o->name);
    w->server_key = dup_or_null(o->server_key), w->key = dup_or_null(o->key);
    w->opts = (phc_link_opts){w->endpoint, w->name, w->server_key, w->key, false};
    w->timeout_ms = timeout_ms, w->max_waiting = max_waiting;
    w->wake = wake, w->wake_u = wake_u;
    w->next_tag = 1;
    w->answered_ms = w->refused_ms = -1;
    pthread_mutex_init(&w->mu, NULL);
    if ((w->efd = eventfd(0, EFD_NONBLOCK | EFD_CLOEXEC)) < 0) {
        ph_fail(msg, PH_EIO, "cannot make an eventfd: %s", strerror(errno));
        wcmd_destroy(w);
        return NULL;
    }
    if (open_link(w, msg)) {
        wcmd_destroy(w);
        return NULL;
    }
    /* Signals are the main loop's: the worker never takes SIGINT or SIGTERM. */
    sigset_t all, old;
    sigfillset(&all);
    pthread_sigmask(SIG_BLOCK, &all, &old);
    w->started = pthread_create(&w->thread, NULL, worker, w) == 0;
    pthread_sigmask(SIG_SETMASK, &old, NULL);
    if (!w->started) {
        ph_fail(msg, PH_ENOMEM, "cannot start the command thread");
        wcmd_destroy(w);
        return NULL;
    }
    return w;
}

static void ring(wcmd *w)
{
    uint64_t one = 1;
    if (write(w->efd, &one, sizeof one) < 0) {
        /* EAGAIN: the counter is full, so the worker is woken anyway */
    }
}

void wcmd_destroy(wcmd *w)
{
    if (!w)
        return;
    if (w->started) {
        pthread_mutex_lock(&w->mu);
        w->stop = true;
        pthread_mutex_unlock(&w->mu);
        ring(w);
        pthread_join(w->thread, NULL);
    }
    free_jobs(&w->in);
    free_jobs(&w->flight);
    free_jobs(&w->out);
    close_link(w);
    if (w->efd >= 0)
        close(w->efd);
    pthread_mutex_destroy(&w->mu);
    free(w->endpoint), free(w->name), free(w->server_key), free(w->key);
    free(w);
}

bool wcmd_submit(wcmd *w, uint64_t conn, uint32_t call, phc_req *req)
{
    job *j = calloc(1, sizeof *j);
    pthread_mutex_lock(&w->mu);
    bool room = j && w->held < w->max_waiting;
    if (room) {
        j->conn = conn, j->call = call, j->req = req;
        push(&w->in, j);
        w->held++;
    }
    pthread_mutex_unlock(&w->mu);
    if (room) {
        ring(w);
    } else {
        free(j);
        phc_req_free(req);
    }
    return room;
}

bool wcmd_take(wcmd *w, wcmd_done *out)
{
    pthread_mutex_lock(&w->mu);
    job *j = pop(&w->out);
    w->held -= j != NULL;
    pthread_mutex_unlock(&w->mu);
    if (!j)
        return false;
    *out = j->done;
    free(j);
    return true;
}

size_t wcmd_waiting(wcmd *w)
{
    pthread_mutex_lock(&w->mu);
    size_t n = w->held;
    pthread_mutex_unlock(&w->mu);
    return n;
}
