/* physd.c - building the daemon's state, and connecting the command socket (srv.c, a
 * transport) to the commands (cmd.c) and to the world's step queue (world.c).
 *
 * A lockstep step request travels: srv hands it to on_request; cmd_execute accepts it
 * as pending; it is kept (srv_keep) and queued in the world with a token; the world
 * gives the token back through on_finished (its steps ran, or a reset, resume or
 * shutdown stopped it) or on_forget (its connection closed). A barrier_step travels the
 * same way into the world's barrier, and on_start applies its commands when its first
 * step comes.
 */
#include "physd.h"

#include "cmd.h"
#include "log.h"
#include "tele.h"
#include "persist.h"

#include <inttypes.h>
#include <stdlib.h>
#include <time.h>

/* A queued step request, as the world holds it. */
typedef struct {
    srv_kept *kept;
    cmd_pending p;
} token;

physd *physd_create(cfg_t *cfg, uint64_t instance, ph_msg *msg)
{
    physd *d = calloc(1, sizeof *d);
    if (!d || !(d->world = world_create(cfg, cmd_stim_base(instance)))) {
        free(d);
        cfg_destroy(cfg);
        ph_fail(msg, PH_ENOMEM, "no memory for the daemon");
        return NULL;
    }
    d->cfg = cfg;
    d->instance = instance;
    if (cmd_reset(d, cfg->seed, msg)) {
        physd_destroy(d);
        return NULL;
    }
    return d;
}

void physd_destroy(physd *d)
{
    if (!d)
        return;
    persist_close(d->persist);
    world_destroy(d->world);
    cfg_destroy(d->cfg);
    free(d);
}

/* ---- the schedule --------------------------------------------------------------------- */

void physd_scheduled(void *ctx, world_t *w, const cfg_action *a)
{
    ph_msg m;
    if (cmd_run_action(ctx, a, &m))
        log_warn("%s (step %" PRIu64 ") refused: %s", a->where, a->step, m.text);
    else
        log_info("%s applied at step %" PRIu64, a->where, sim_step_count(world_sim(w)));
}

/* A paused or lockstep model's actions due at its step ran in the loop only once a poll
 * came back with nothing more to serve: a client that answered a step's reply at once
 * had its commands of that step applied before them, one that waited 0.3 s after them,
 * and the two runs of the same commands at the same steps differed (a scheduled `set`
 * won or lost against the client's own). Every request (and release) now finds them
 * applied, whenever it comes. The mark tells a replay where they ran (a scheduled reset
 * takes the schedule's index back, which a later record alone would not show). */
void physd_schedule_due(physd *d)
{
    world_t *w = d->world;
    if (world_mode(w) == CFG_RUNNING || world_in_setup(w) || world_barrier_count(w) > 0)
        return;
    if (world_run_schedule(w, physd_scheduled, d) && d->persist)
        persist_mark(d->persist, w);
}

/* ---- the world's queue --------------------------------------------------------------- */

static void on_finished(void *ctx, void *tok, uint64_t done, uint64_t asked, const char *why)
{
    physd *d = ctx;
    token *t = tok;
    msgpack_sbuffer out;
    msgpack_sbuffer_init(&out);
    if (!why)
        world_blobs_now(d->world); /* the reply's analysis, journaled before the marker */
    if (done && d->persist) /* the steps the reply acknowledges are on disk first */
        persist_mark(d->persist, d->world);
    if (why)
        cmd_interrupt_step(d, &t->p, done, why, &out);
    else
        cmd_finish_step(d, &t->p, &out);
    (void)asked;
    srv_answer(d->srv, t->kept, &out);
    msgpack_sbuffer_destroy(&out);
    free(t);
}

static void on_forget(void *ctx, void *tok)
{
    token *t = tok;
    (void)ctx;
    srv_forget(t->kept);
    cmd_pending_free(&t->p);
    free(t);
}

static void on_start(void *ctx, void *tok, const char *member)
{
    token *t = tok;
    cmd_barrier_start(ctx, &t->p, member);
}

/* on_dropped: the barrier dropped a member without its asking; everyone hears of it. */
static void on_dropped(void *ctx, const char *member, const char *why)
{
    physd *d = ctx;
    log_paced(&d->dropped_log, LOG_INFO, "barrier: dropped %s: %s", member, why);
    if (d->tele)
        tele_event(d->tele, sim_step_count(world_sim(d->world)), member, "barrier_drop", "{}", "ok",
                   why);
}

/* ---- the transport's hooks ----------------------------------------------------------- */

/* on_request runs a request; a lockstep step is kept and queued in the world, to be
 * answered when its steps have run. */
static bool on_request(void *ctx, srv_call *call, const char *client, int conn, const char *data,
                       size_t len, msgpack_sbuffer *out)
{
    physd *d = ctx;
    cmd_pending p = {0};
    physd_schedule_due(d); /* a request at a scheduled step comes after its actions */
    bool done = cmd_execute(d, client, data, len, out, &p);
    /* A member is dropped with the connection of its latest barrier request: with CURVE a
     * key may have others (a one-shot physarum-ctl), whose closing must not drop it. */
    if (p.membership)
        world_barrier_seen(d->world, client, conn);
    if (done)
        return true;
    token *t = malloc(sizeof *t);
    srv_kept *k = t ? srv_keep(call) : NULL;
    if (!k) {
        free(t);
        log_error("no memory to queue a step request of %s", client);
        cmd_interrupt_step(d, &p, 0, "no memory to queue it", out);
        return true;
    }
    t->kept = k, t->p = p;
    if (p.barrier ? world_barrier_enqueue(d->world, client, p.remaining, t)
                  : world_enqueue(d->world, client, conn, p.remaining, t))
        return false;
    log_error("could not queue a step request of %s", client); /* no memory */
    cmd_interrupt_step(d, &t->p, 0, "it could not be queued", out);
    srv_answer(d->srv, k, out);
    free(t);
    return false;
}

static void on_reject(void *ctx, const char *client, ph_err code, const char *why,
                      msgpack_sbuffer *out)
{
    cmd_reject(ctx, client, code, why, out);
}

static void on_closed(void *ctx, int conn)
{
    physd *d = ctx;
    world_drop_conn(d->world, conn);
}

static void on_release(void *ctx, const char *client, const char *why)
{
    physd_schedule_due(ctx);
    cmd_release(ctx, client, why);
}

/* A refusal publishes status at once at most once a second; the others are in the next
 * regular one (status_hz). Each refused handshake costs a peer one TCP connection and a
 * 64-byte greeting (a bare connect and close is one too), and at once each published a
 * STATUS: 5,663 multicasts a second from two local peers (1 a second idle), the daemon's
 * loop half a core. */
#define REFUSED_PUBLISH_S 1.0

static void on_refused(void *ctx, uint64_t so_far)
{
    physd *d = ctx;
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    double t = ts.tv_sec + ts.tv_nsec * 1e-9;
    d->refused = so_far;
    if (d->refused_published == 0 || t - d->refused_published >= REFUSED_PUBLISH_S) {
        d->status_dirty = true;
        d->refused_published = t;
    }
}

void physd_serve(physd *d, srv_t *srv)
{
    srv_hooks h = {d, on_request, on_reject, on_closed, on_release, on_refused};
    world_queue_ops ops = {d, on_finished, on_forget, on_start, on_dropped};
    d->srv = srv;
    srv_set_hooks(srv, &h);
    world_set_queue_ops(d->world, &ops);
}
