/* world.c - the world's one owner: building and resetting it, its mode, its schedule,
 * and the queue of lockstep step requests (world.h). */
#include "world.h"
#include "mono.h"

#include "analyst.h"
#include "file.h"
#include "image.h"
#include "log.h"
#include "pool.h"

#include <inttypes.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

typedef struct waiting {
    void *token;               /* the transport's; given back exactly once */
    int conn;                  /* the connection it came on */
    uint64_t asked, remaining; /* steps */
    char owner[STIM_OWNER_MAX];
    struct waiting *next;
} waiting;

/* A member of the barrier; kept in name order (strcmp), the order their requests start. */
typedef struct {
    char name[STIM_OWNER_MAX];
    int conn;        /* its latest request's connection; -1 none yet */
    uint32_t quorum; /* what it asked for when joining */
    void *token;     /* its request, NULL when it has none in */
    uint64_t asked, remaining;
    bool started;      /* its request's first step ran (its commands applied) */
    double held_since; /* when it was first seen holding the others up; 0 = not */
} member;

typedef struct {
    member *m;
    uint32_t n, cap;
    bool started; /* the quorum was reached; false again when the last member goes */
    bool wanted;      /* a non-member was refused since the last expiry (world_barrier_wanted) */
    double wanted_at; /* when the expiry last saw one; 0 = never */
    bool round;   /* the step being run is a barrier round's (world_step to world_stepped) */
} barrier;

/* What a reset replaces as one: the swap and the restore cannot forget a field. */
typedef struct {
    sim_t *sim;
    blob_tracker *blobs;
    uint64_t seed;
    int64_t blob_step;      /* -1: no analysis of this model yet */
    uint32_t schedule_next; /* the next scheduled action to run */
    cfg_mode mode;          /* the setup may change these two */
    double rate;
} model;

struct world {
    const cfg_t *cfg;
    pool_t *pool; /* the step's threads, lent to every model */
    uint32_t stim_base; /* where the first model's stimulus ids start */
    model m;
    uint64_t ticks; /* steps run by world_step, never going back */
    int arena_w, arena_h; /* the config's arena, as the last reset built it */
    void (*analysed)(void *ctx);
    void *analysed_ctx;
    void (*thread_done)(void *ctx);
    void *thread_done_ctx;
    analyst_t *analyst;  /* the analysis thread's (world_blobs_soon); NULL until needed */
    int64_t pending;     /* the step of the analysis under way there; -1 = none */
    uint32_t listed;     /* while one is: the blobs of the analysis before it */
    double analysis_s;   /* how long the last analysis took */
    bool analyst_warned; /* the analysis thread could not be had: said once */
    bool in_setup;
    world_queue_ops ops;
    waiting *head, *tail;
    uint32_t queued;
    barrier b;
};

world_t *world_create(const cfg_t *cfg, uint32_t stim_base)
{
    world_t *w = calloc(1, sizeof *w);
    if (!w)
        return NULL;
    ph_msg msg;
    w->pool = pool_create(cfg->threads ? cfg->threads : pool_online_cpus(), &msg);
    if (!w->pool) {
        free(w);
        return NULL;
    }
    w->cfg = cfg;
    w->stim_base = stim_base;
    w->m.mode = cfg->mode;
    w->m.rate = cfg->rate;
    w->m.blob_step = -1;
    w->pending = -1;
    return w;
}

static void free_model(model *m)
{
    blob_tracker_destroy(m->blobs);
    sim_destroy(m->sim);
    m->blobs = NULL, m->sim = NULL;
}

static void finish_analysis(world_t *w);

void world_destroy(world_t *w)
{
    if (!w)
        return;
    finish_analysis(w);
    analyst_destroy(w->analyst);
    while (w->head) {
        waiting *q = w->head;
        w->head = q->next;
        if (w->ops.forget)
            w->ops.forget(w->ops.ctx, q->token);
        free(q);
    }
    for (uint32_t i = 0; i < w->b.n; i++)
        if (w->b.m[i].token && w->ops.forget)
            w->ops.forget(w->ops.ctx, w->b.m[i].token);
    free(w->b.m);
    free_model(&w->m);
    pool_destroy(w->pool);
    free(w);
}

void world_set_queue_ops(world_t *w, const world_queue_ops *ops)
{
    w->ops = *ops;
}

sim_t *world_sim(const world_t *w)
{
    return w->m.sim;
}

uint32_t world_threads(const world_t *w)
{
    return pool_threads(w->pool);
}

const blob_tracker *world_blobs(world_t *w)
{
    finish_analysis(w);
    return w->m.blobs;
}

uint32_t world_blob_count(const world_t *w)
{
    return w->pending >= 0 ? w->listed : blob_count(w->m.blobs);
}

uint64_t world_seed(const world_t *w)
{
    return w->m.seed;
}

cfg_mode world_mode(const world_t *w)
{
    return w->m.mode;
}

double world_rate(const world_t *w)
{
    return w->m.rate;
}

bool world_in_setup(const world_t *w)
{
    return w->in_setup;
}

int64_t world_blob_step(const world_t *w)
{
    return w->m.blob_step;
}

/* ---- building ------------------------------------------------------------------------ */

/* stimulus_cells is the config's bound on the cells all stimuli of a w x h world cover. */
static uint64_t stimulus_cells(const cfg_t *cfg, int w, int h)
{
    double cells = cfg->max_stimulus_lattices * (double)w * (double)h;
    return cells < 1 ? 1 : (uint64_t)cells;
}

/* build makes a model and its tracker from the config; the arena image is read again, so
 * one that has become unreadable since (gone, a FIFO, too large) is an io_error naming
 * it, and so is one whose walls have changed: the journal records a reset as a reset,
 * and replayed on other walls it would lead to another state. */
static ph_err build(const cfg_t *cfg, pool_t *pool, uint64_t seed, model *out, ph_msg *msg)
{
    const char *image = cfg->arena_image;
    ph_err err = image[0] ? file_check(image, "arena image", IMAGE_MAX_FILE, msg) : PH_OK;
    if (err)
        return err;
    arena_t *a = image[0] ? arena_load(image, msg) : arena_box(cfg->arena_w, cfg->arena_h, msg);
    if (!a) /* the config's arena was valid at start: now its image is not, or no memory */
        return image[0] ? PH_EFORMAT : PH_ENOMEM;
    if (image[0] && arena_digest(a) != cfg->arena_digest) {
        arena_destroy(a);
        return ph_fail(msg, PH_EIO,
                       "arena image %s has changed since the config was loaded: put the "
                       "original back, or restart the daemon to use the new one",
                       image);
    }
    sim_t *s = sim_create(a, &cfg->params, seed, msg); /* the config validated all else */
    arena_destroy(a);
    blob_tracker *t = NULL;
    if (s) {
        sim_set_scheduler(s, cfg->scheduler);
        sim_set_split_cells(s, cfg->split_cells);
    }
    if (s && sim_set_pool(s, pool, msg) == PH_OK) {
        sim_view v = sim_get_view(s);
        sim_stim_set_max_area(s, stimulus_cells(cfg, v.w, v.h), NULL); /* none yet */
        t = blob_tracker_create(v.w, v.h, &cfg->blob, msg);
    }
    if (!t) {
        sim_destroy(s);
        return PH_ENOMEM;
    }
    out->sim = s, out->blobs = t, out->seed = seed;
    out->blob_step = -1, out->schedule_next = 0;
    return PH_OK;
}

ph_err world_reset(world_t *w, uint64_t seed, world_setup_fn setup, void *ctx, ph_msg *msg)
{
    finish_analysis(w); /* its tracker may be freed below */
    model fresh = w->m, old = w->m;
    ph_err err = build(w->cfg, w->pool, seed, &fresh, msg);
    if (err)
        return err;
    /* Stimulus ids go on from the last model's, or, in a new instance, from a base drawn
     * from its id, so that an id a client kept from before names nothing. */
    sim_stim_set_base(fresh.sim, old.sim ? stim_next_id(sim_stimuli(old.sim)) - 1 : w->stim_base);
    sim_view v = sim_get_view(fresh.sim);
    w->arena_w = v.w, w->arena_h = v.h;
    w->m = fresh;
    w->in_setup = true;
    bool ok = !setup || setup(ctx, w, &err, msg);
    w->in_setup = false;
    if (!ok) {
        free_model(&w->m);
        w->m = old;
        return err ? err : PH_EINVAL;
    }
    free_model(&old);
    world_drain(w, "interrupted by a reset: the world it stepped is gone");
    return PH_OK;
}

/* ---- mode and schedule --------------------------------------------------------------- */

bool world_set_mode(world_t *w, cfg_mode mode)
{
    if (w->m.mode == mode)
        return false;
    w->m.mode = mode;
    if (mode == CFG_RUNNING && !w->in_setup)
        world_drain(w, "interrupted by resume: the model now runs freely");
    return true;
}

void world_set_rate(world_t *w, double steps_per_s)
{
    w->m.rate = steps_per_s;
}

bool world_run_schedule(world_t *w, world_action_fn run, void *ctx)
{
    const cfg_t *cfg = w->cfg;
    uint64_t step = sim_step_count(w->m.sim);
    bool ran = false;
    if (!run) /* a world with no commands layer (tests): no schedule to run */
        return false;
    /* An action may reset the world, which starts the schedule again: re-read it each
     * time round. */
    while (w->m.schedule_next < cfg->nschedule && cfg->schedule[w->m.schedule_next].step <= step) {
        const cfg_action *a = &cfg->schedule[w->m.schedule_next++];
        run(ctx, w, a);
        step = sim_step_count(w->m.sim);
        ran = true;
    }
    return ran;
}

bool world_schedule_due(const world_t *w)
{
    uint32_t i = w->m.schedule_next;
    return i < w->cfg->nschedule && w->cfg->schedule[i].step <= sim_step_count(w->m.sim);
}

static bool barrier_due(const world_t *w);
static void barrier_start(world_t *w);

/* answered_by_schedule: the step was asked for (a queued step, a barrier round) and a
 * scheduled action answered every request that asked (a reset rebuilt the world; the
 * model is still paused or in lockstep): no one asks for the step any more. */
static bool answered_by_schedule(const world_t *w, bool asked)
{
    return asked && w->m.mode != CFG_RUNNING && !world_wants_step(w);
}

bool world_step(world_t *w, world_action_fn run, void *ctx)
{
    /* The members' commands first, then the schedule, then the step: as the loop applies
     * requests that arrived before the scheduled actions. */
    bool asked = world_wants_step(w);
    w->b.round = barrier_due(w);
    if (w->b.round)
        barrier_start(w);
    world_run_schedule(w, run, ctx);
    /* A scheduled reset inside a lockstep request stepped the new world once more, a step
     * no request asked for and no record covered: the reply said step 0, the world was
     * at 1, and a restart after a kill -9 came back at 0 (its twin went on from 1). */
    if (answered_by_schedule(w, asked)) {
        w->b.round = false;
        return false;
    }
    sim_step(w->m.sim);
    w->ticks++;
    return true;
}

/* ---- blob analysis ------------------------------------------------------------------- */


/* finish_analysis waits for the analysis under way on the analyst, if any: its tracker is
 * the model's again, its step the last analysed. Every reader of the tracker comes here
 * first, so that an analysis on the thread reads as one made at its step. */
static void finish_analysis(world_t *w)
{
    if (w->pending < 0)
        return;
    ph_err e = analyst_finish(w->analyst, &w->analysis_s);
    int64_t step = w->pending;
    if (e) /* a failed analysis leaves the tracker as it was (blob.h): try the copy here */
        e = analyst_again(w->analyst, w->m.blobs);
    w->pending = -1;
    if (e) { /* journaled when it started: a replay would make it, and its ids differ */
        log_error("the blob analysis of step %" PRId64 " failed twice (%s): blob ids may differ "
                  "from here in a replay or recovery", step, ph_errcode(e));
        return;
    }
    w->m.blob_step = step;
    if (w->thread_done) /* published before anything can analyse again */
        w->thread_done(w->thread_done_ctx);
}

/* analysed_at says whether the model's current step is analysed or being analysed. */
static bool analysed_at(const world_t *w, uint64_t step)
{
    return w->m.blob_step == (int64_t)step || w->pending == (int64_t)step;
}

static void analyse_here(world_t *w, uint64_t step)
{
    sim_view v = sim_get_view(w->m.sim);
    double t0 = mono_s();
    if (blob_analyze(w->m.blobs, &v) == PH_OK) {
        w->analysis_s = mono_s() - t0;
        w->m.blob_step = (int64_t)step;
        if (w->analysed)
            w->analysed(w->analysed_ctx);
    }
}

void world_blobs_now(world_t *w)
{
    finish_analysis(w);
    uint64_t step = sim_step_count(w->m.sim);
    if (!analysed_at(w, step))
        analyse_here(w, step);
}

/* WORLD_ANALYST_S: with run.analysis_thread "auto", an analysis goes to the thread once
 * the last took this long. Below it a copy of the state and two handovers would cost more
 * of the stepping thread than they save (the paper's scale analyses in 0.3 ms). */
#define WORLD_ANALYST_S 0.002

static bool to_thread(const world_t *w)
{
    switch (w->cfg->analysis_thread) {
    case CFG_ANALYSIS_ALWAYS:
        return true;
    case CFG_ANALYSIS_NEVER:
        return false;
    default:
        return w->analysis_s > WORLD_ANALYST_S;
    }
}

/* analyse_there starts an analysis of this step on the analyst; false when it cannot
 * (no memory for the copy or the thread), and the caller analyses here instead. It is
 * journaled at once: it is of this step, wherever it runs. */
static bool analyse_there(world_t *w, uint64_t step)
{
    ph_msg msg;
    if (!w->analyst && !(w->analyst = analyst_create()))
        return false;
    sim_view v = sim_get_view(w->m.sim);
    uint32_t listed = blob_count(w->m.blobs);
    if (analyst_start(w->analyst, w->m.blobs, &v, &msg)) {
        if (!w->analyst_warned)
            log_warn("blob analysis stays on the stepping thread: %s (said once until it "
                     "can move)", msg.text);
        w->analyst_warned = true;
        return false;
    }
    w->analyst_warned = false;
    w->pending = (int64_t)step, w->listed = listed;
    if (w->analysed)
        w->analysed(w->analysed_ctx);
    return true;
}

bool world_blobs_soon(world_t *w)
{
    finish_analysis(w);
    uint64_t step = sim_step_count(w->m.sim);
    if (analysed_at(w, step))
        return false;
    if (w->m.mode == CFG_RUNNING && to_thread(w) && analyse_there(w, step))
        return false;
    analyse_here(w, step);
    return w->m.blob_step == (int64_t)step;
}

bool world_blobs_pending(const world_t *w)
{
    return w->pending >= 0;
}

void world_blobs_collect(world_t *w, bool wait)
{
    if (w->pending >= 0 && (wait || analyst_ready(w->analyst)))
        finish_analysis(w);
}

/* ---- the step queue ------------------------------------------------------------------ */

static uint32_t queued_by(const world_t *w, const char *owner)
{
    uint32_t n = 0;
    for (const waiting *q = w->head; q; q = q->next)
        n += !strcmp(q->owner, owner);
    return n;
}

const char *world_step_room(const world_t *w, const char *owner, char *buf, size_t cap)
{
    const cfg_t *cfg = w->cfg;
    if (w->queued >= cfg->max_queued_steps)
        snprintf(buf, cap, "%u step requests are queued (commands.max_queued_steps)", w->queued);
    else if (queued_by(w, owner) >= cfg->max_queued_steps_per_client)
        snprintf(buf, cap, "this client has %u step requests queued "
                 "(commands.max_queued_steps_per_client): wait for their replies",
                 queued_by(w, owner));
    else
        return NULL;
    return buf;
}

bool world_enqueue(world_t *w, const char *owner, int conn, uint64_t n, void *token)
{
    waiting *q = calloc(1, sizeof *q);
    if (!q)
        return false;
    q->token = token, q->conn = conn;
    q->asked = q->remaining = n;
    snprintf(q->owner, sizeof q->owner, "%s", owner);
    if (w->tail)
        w->tail->next = q;
    else
        w->head = q;
    w->tail = q;
    w->queued++;
    return true;
}

bool world_wants_step(const world_t *w)
{
    return (w->head || barrier_due(w)) && w->m.mode != CFG_RUNNING;
}

/* pop removes the head of the queue and returns it. */
static waiting *pop(world_t *w)
{
    waiting *q = w->head;
    w->head = q->next;
    if (!w->head)
        w->tail = NULL;
    w->queued--;
    return q;
}

/* next_turn puts at the head the oldest request of a client other than the one just
 * answered, so that clients take turns and none waits behind another's whole queue. */
static void next_turn(world_t *w, const char *last)
{
    waiting *prev = NULL;
    for (waiting *q = w->head; q; prev = q, q = q->next) {
        if (!strcmp(q->owner, last))
            continue;
        if (prev) {
            prev->next = q->next;
            if (w->tail == q)
                w->tail = prev;
            q->next = w->head;
            w->head = q;
        }
        return;
    }
}

static void barrier_stepped(world_t *w);

void world_stepped(world_t *w)
{
    if (w->b.round) {
        barrier_stepped(w);
        return;
    }
    if (!w->head || --w->head->remaining > 0)
        return;
    waiting *q = pop(w);
    next_turn(w, q->owner);
    w->ops.finished(w->ops.ctx, q->token, q->asked, q->asked, NULL);
    free(q);
}

static void barrier_drop_conn(world_t *w, int conn);

void world_drop_conn(world_t *w, int conn)
{
    barrier_drop_conn(w, conn);
    waiting **link = &w->head, *last = NULL;
    while (*link) {
        waiting *q = *link;
        if (q->conn != conn) {
            last = q, link = &q->next;
            continue;
        }
        *link = q->next;
        w->queued--;
        w->ops.forget(w->ops.ctx, q->token);
        free(q);
    }
    w->tail = last;
}

void world_drain(world_t *w, const char *why)
{
    /* Detach the queue first: answering may run a client's code paths that look at it. */
    waiting *q = w->head;
    w->head = w->tail = NULL;
    w->queued = 0;
    while (q) {
        waiting *next = q->next;
        w->ops.finished(w->ops.ctx, q->token, q->asked - q->remaining, q->asked, why);
        free(q);
        q = next;
    }
    for (uint32_t i = 0; i < w->b.n; i++) {
        member *m = &w->b.m[i];
        void *token = m->token;
        if (!token)
            continue;
        m->token = NULL, m->started = false;
        w->ops.finished(w->ops.ctx, token, m->asked - m->remaining, m->asked, why);
    }
}

uint32_t world_queued(const world_t *w)
{
    return w->queued;
}

/* ---- the lockstep barrier ------------------------------------------------------------ */

/* find returns the index of member name, or where it would go (*found false). */
static uint32_t find(const barrier *b, const char *name, bool *found)
{
    uint32_t i = 0;
    int c = 1;
    while (i < b->n && (c = strcmp(b->m[i].name, name)) < 0)
        i++;
    *found = i < b->n && c == 0;
    return i;
}

static uint32_t quorum_of(const barrier *b)
{
    uint32_t q = 0;
    for (uint32_t i = 0; i < b->n; i++)
        q = b->m[i].quorum > q ? b->m[i].quorum : q;
    return q;
}

/* check_start starts the barrier once the quorum is there; it stays started while it
 * has members, so a dropped member does not stop the others. */
static void check_start(barrier *b)
{
    if (!b->n)
        b->started = false;
    else if (!b->started && b->n >= quorum_of(b))
        b->started = true;
}

ph_err world_barrier_join(world_t *w, const char *name, uint32_t quorum, char *why, size_t cap)
{
    barrier *b = &w->b;
    bool found;
    uint32_t i = find(b, name, &found);
    if (!found) {
        if (b->n >= w->cfg->max_barrier_members) {
            b->wanted = true; /* members that never ask must not keep it full */
            snprintf(why, cap, "the barrier has %u members (commands.max_barrier_members)", b->n);
            return PH_ELIMIT;
        }
        if (b->n == b->cap) {
            uint32_t more = b->cap ? b->cap * 2 : 4;
            member *m = realloc(b->m, more * sizeof *m);
            if (!m) {
                snprintf(why, cap, "no memory for another member");
                return PH_ENOMEM;
            }
            b->m = m, b->cap = more;
        }
        memmove(&b->m[i + 1], &b->m[i], (b->n - i) * sizeof *b->m);
        b->n++;
        b->m[i] = (member){.conn = -1};
        snprintf(b->m[i].name, sizeof b->m[i].name, "%s", name);
    }
    b->m[i].quorum = quorum;
    check_start(b);
    return PH_OK;
}

/* remove_at takes member i out; its request is answered with why (finish) or forgotten. */
static void remove_at(world_t *w, uint32_t i, const char *why, bool finish)
{
    barrier *b = &w->b;
    member m = b->m[i];
    memmove(&b->m[i], &b->m[i + 1], (b->n - i - 1) * sizeof *b->m);
    b->n--;
    check_start(b);
    if (m.token && finish)
        w->ops.finished(w->ops.ctx, m.token, m.asked - m.remaining, m.asked, why);
    else if (m.token)
        w->ops.forget(w->ops.ctx, m.token);
}

bool world_barrier_leave(world_t *w, const char *name, const char *why)
{
    bool found;
    uint32_t i = find(&w->b, name, &found);
    if (found)
        remove_at(w, i, why, true);
    return found;
}

void world_barrier_seen(world_t *w, const char *name, int conn)
{
    bool found;
    uint32_t i = find(&w->b, name, &found);
    if (found)
        w->b.m[i].conn = conn;
}

void world_barrier_wanted(world_t *w)
{
    if (w->b.n)
        w->b.wanted = true;
}

uint32_t world_barrier_count(const world_t *w)
{
    return w->b.n;
}

const char *world_barrier_at(const world_t *w, uint32_t i, bool *asked)
{
    if (i >= w->b.n)
        return NULL;
    *asked = w->b.m[i].token != NULL;
    return w->b.m[i].name;
}

bool world_barrier_started(const world_t *w)
{
    return w->b.started;
}

uint32_t world_barrier_quorum(const world_t *w)
{
    return quorum_of(&w->b);
}

ph_err world_barrier_room(const world_t *w, const char *name, char *buf, size_t cap)
{
    bool found;
    uint32_t i = find(&w->b, name, &found);
    if (!found) {
        snprintf(buf, cap, "%s is not a member of the barrier: send barrier_join first", name);
        return PH_ESTATE;
    }
    if (w->b.m[i].token) {
        snprintf(buf, cap,
                 "a barrier_step of %s is in (%" PRIu64 " of its %" PRIu64
                 " steps to go): wait for its reply",
                 name, w->b.m[i].remaining, w->b.m[i].asked);
        return PH_ELIMIT;
    }
    return PH_OK;
}

bool world_barrier_enqueue(world_t *w, const char *name, uint64_t n, void *token)
{
    bool found;
    uint32_t i = find(&w->b, name, &found);
    if (!found || w->b.m[i].token)
        return false;
    member *m = &w->b.m[i];
    m->token = token;
    m->asked = m->remaining = n;
    m->started = false;
    m->held_since = 0;
    return true;
}

/* barrier_due: a round can run: the plain queue is empty (those requests came first),
 * the quorum was reached, and every member has steps left. */
static bool barrier_due(const world_t *w)
{
    const barrier *b = &w->b;
    if (w->head || !b->started || !b->n)
        return false;
    for (uint32_t i = 0; i < b->n; i++)
        if (!b->m[i].token)
            return false;
    return true;
}

/* barrier_start starts the requests that begin with this step, in name order: their
 * commands apply in an order no timing can change. */
static void barrier_start(world_t *w)
{
    for (uint32_t i = 0; i < w->b.n; i++) {
        member *m = &w->b.m[i];
        if (m->started)
            continue;
        m->started = true;
        if (w->ops.start)
            w->ops.start(w->ops.ctx, m->token, m->name);
    }
}

/* barrier_stepped counts the step against every member and answers, in name order, the
 * requests it completed. A scheduled action of the step may have answered them already
 * (a scheduled resume or reset): those have no token. */
static void barrier_stepped(world_t *w)
{
    w->b.round = false;
    for (uint32_t i = 0; i < w->b.n; i++) {
        member *m = &w->b.m[i];
        if (!m->token || --m->remaining > 0)
            continue;
        void *token = m->token;
        m->token = NULL, m->started = false;
        w->ops.finished(w->ops.ctx, token, m->asked, m->asked, NULL);
    }
}

static void dropped(world_t *w, const char *name, const char *why)
{
    if (w->ops.dropped)
        w->ops.dropped(w->ops.ctx, name, why);
}

static void barrier_drop_conn(world_t *w, int conn)
{
    for (uint32_t i = 0; i < w->b.n;) {
        if (w->b.m[i].conn != conn) {
            i++;
            continue;
        }
        char name[STIM_OWNER_MAX];
        snprintf(name, sizeof name, "%s", w->b.m[i].name);
        remove_at(w, i, NULL, false);
        dropped(w, name, "its connection closed");
    }
}

void world_drop_owners(world_t *w, bool (*gone)(void *ctx, const char *name), void *ctx,
                       const char *why)
{
    for (uint32_t i = 0; i < w->b.n;) {
        if (!gone(ctx, w->b.m[i].name)) {
            i++;
            continue;
        }
        char name[STIM_OWNER_MAX];
        snprintf(name, sizeof name, "%s", w->b.m[i].name);
        remove_at(w, i, why, true);
        dropped(w, name, why);
    }
    /* Taken out of the queue first, answered after, as world_drain does: answering may
     * run a client's code paths that look at it. */
    waiting **link = &w->head, *last = NULL, *out = NULL, **out_tail = &out;
    while (*link) {
        waiting *q = *link;
        if (!gone(ctx, q->owner)) {
            last = q, link = &q->next;
            continue;
        }
        *link = q->next;
        w->queued--;
        q->next = NULL;
        *out_tail = q, out_tail = &q->next;
    }
    w->tail = last;
    while (out) {
        waiting *next = out->next;
        w->ops.finished(w->ops.ctx, out->token, out->asked - out->remaining, out->asked, why);
        free(out);
        out = next;
    }
}

void world_barrier_expire(world_t *w, double now)
{
    barrier *b = &w->b;
    uint32_t in = 0;
    for (uint32_t i = 0; i < b->n; i++)
        in += b->m[i].token != NULL;
    /* The barrier is held up while someone wants it to step: a member waiting (for the
     * quorum too: a member that joined with a quorum no one else gave, and never asks,
     * would hold the others for ever), or a client refused a step or a join for its
     * members (members that never ask would otherwise keep it to themselves, full, for
     * ever): a member silent for barrier_timeout_s since then is dropped, so a refusal
     * holds it up for twice that (one refusal, then the timeout, then some slack). The
     * time counts from when each silent member was first seen holding it. */
    if (b->wanted)
        b->wanted = false, b->wanted_at = now;
    bool outsider = b->wanted_at > 0 && now - b->wanted_at <= 2 * w->cfg->barrier_timeout_s;
    bool held = (in > 0 || outsider) && in < b->n && w->m.mode != CFG_RUNNING;
    for (uint32_t i = 0; i < b->n;) {
        member *m = &b->m[i];
        if (!held || m->token) {
            m->held_since = 0;
            i++;
        } else if (m->held_since == 0) {
            m->held_since = now;
            i++;
        } else if (now - m->held_since >= w->cfg->barrier_timeout_s) {
            char name[STIM_OWNER_MAX], why[160];
            snprintf(name, sizeof name, "%s", m->name);
            if (in)
                snprintf(why, sizeof why,
                         "silent for %.1f s while %u member%s waited "
                         "(commands.barrier_timeout_s)",
                         now - m->held_since, in, in == 1 ? "" : "s");
            else
                snprintf(why, sizeof why,
                         "silent for %.1f s while a client not a member was refused "
                         "(commands.barrier_timeout_s)",
                         now - m->held_since);
            remove_at(w, i, NULL, false);
            dropped(w, name, why);
        } else {
            i++;
        }
    }
}

/* ---- persistence --------------------------------------------------------------------- */

uint64_t world_ticks(const world_t *w)
{
    return w->ticks;
}

void world_set_ticks(world_t *w, uint64_t ticks)
{
    w->ticks = ticks;
}

void world_reseed(world_t *w, uint64_t seed)
{
    sim_reseed(w->m.sim, seed);
    w->m.seed = seed;
}

uint32_t world_schedule_next(const world_t *w)
{
    return w->m.schedule_next;
}

void world_set_analysed(world_t *w, void (*fn)(void *ctx), void *ctx)
{
    w->analysed = fn, w->analysed_ctx = ctx;
}

void world_set_thread_done(world_t *w, void (*fn)(void *ctx), void *ctx)
{
    w->thread_done = fn, w->thread_done_ctx = ctx;
}

void world_save(world_t *w, snap_buf *b)
{
    finish_analysis(w); /* the tracker saved is the one of blob_step */
    sim_save(w->m.sim, b);
    blob_tracker_save(w->m.blobs, b);
    snap_begin(b, "WRLD");
    snap_u64(b, w->m.seed), snap_u64(b, (uint64_t)w->m.blob_step);
    snap_u32(b, w->m.schedule_next), snap_u8(b, (uint8_t)w->m.mode), snap_f64(b, w->m.rate);
    snap_end(b);
}

/* load_rest reads WRLD into m, whose model is the snapshot's. */
/* blobs_not_ahead refuses blobs analysed after the model's step: no live world has them.
 * Loaded, the next analysis kept their history samples from that future step, and the
 * world's own snapshot was then refused (fuzz_snapshot found it). */
static ph_err blobs_not_ahead(const model *m, uint64_t step, ph_msg *msg)
{
    uint64_t at = blob_step(m->blobs);
    if (at > step)
        return ph_fail(msg, PH_EFORMAT, "section BLOB: blobs analysed at step %" PRIu64
                       ", after the model's step %" PRIu64, at, step);
    return PH_OK;
}

static ph_err load_rest(const world_t *w, const snap_file *f, model *m, ph_msg *msg)
{
    snap_reader r;
    ph_err e = snap_section_reader(f, "WRLD", &r, msg);
    if (e)
        return e;
    m->seed = snap_get_u64(&r), m->blob_step = (int64_t)snap_get_u64(&r);
    m->schedule_next = snap_get_u32(&r);
    uint8_t mode = snap_get_u8(&r);
    m->rate = snap_get_f64(&r);
    if (r.bad)
        return snap_done(&r, msg);
    uint64_t step = sim_step_count(m->sim);
    if (m->seed != sim_seed(m->sim))
        return snap_fail(&r, msg, "seed %llu, the model's is %llu", (unsigned long long)m->seed,
                         (unsigned long long)sim_seed(m->sim));
    if (m->blob_step < -1 || m->blob_step > (int64_t)step)
        return snap_fail(&r, msg, "last blob analysis at step %lld of a model at step %llu",
                         (long long)m->blob_step, (unsigned long long)step);
    if (mode > CFG_LOCKSTEP)
        return snap_fail(&r, msg, "run mode %u, not 0 (running), 1 (paused) or 2 (lockstep)", mode);
    if (!(m->rate == 0 || (m->rate >= CFG_MIN_HZ && m->rate <= 1e6)))
        return snap_fail(&r, msg, "rate %g: 0 or in [%g, 1e6] steps/s", m->rate, CFG_MIN_HZ);
    m->mode = (cfg_mode)mode;
    /* A snapshot of another config (loaded on purpose) may be further on in its
     * schedule than this one has actions: it has run them all. */
    if (m->schedule_next > w->cfg->nschedule)
        m->schedule_next = w->cfg->nschedule;
    return snap_done(&r, msg);
}

/* within_limits holds a snapshot to the limits commands are held to: a file is input too,
 * and a hand-made one with 100,000 lights made one step take 22 s. The header's counts are
 * checked here, before anything is built; sim_load checks that the sections agree. The
 * arena may not have more cells than the config's: every per-cell cost (a step, each
 * stimulus's footprint, a light map's rebuild) grows with it, and a 64x64 config took a
 * 4096x4096 snapshot, whose 64 full-lattice attractants held 4.4 GiB. Nor may its grids,
 * whose borders (SIM_BORDER cells each side) make a thin arena cost far more than its
 * cells: an 8x4096 one (sim_load takes sides of 8 to 4096) under a 181x181 config would
 * hold 5 times the grids. */
static uint64_t bordered(uint64_t w, uint64_t h)
{
    return (w + 2 * SIM_BORDER) * (h + 2 * SIM_BORDER);
}

static ph_err within_limits(const world_t *w, const snap_file *f, ph_msg *msg)
{
    if ((uint64_t)f->h.width * f->h.height > (uint64_t)w->arena_w * (uint64_t)w->arena_h)
        return ph_fail(msg, PH_ELIMIT, "its %ux%u arena has more cells than this config's "
                       "(%dx%d): load it under a config whose arena is at least as large",
                       f->h.width, f->h.height, w->arena_w, w->arena_h);
    if (bordered(f->h.width, f->h.height) > bordered((uint64_t)w->arena_w, (uint64_t)w->arena_h))
        return ph_fail(msg, PH_ELIMIT, "its %ux%u arena, with the %d-cell border every grid "
                       "has on each side, takes more memory than this config's (%dx%d): load "
                       "it under a config whose arena is at least as wide and as high",
                       f->h.width, f->h.height, SIM_BORDER, w->arena_w, w->arena_h);
    if (f->h.stimuli > w->cfg->max_stimuli)
        return ph_fail(msg, PH_ELIMIT, "it holds %u stimuli, more than this config's max_stimuli "
                       "(%u)", f->h.stimuli, w->cfg->max_stimuli);
    if (f->h.particles > w->cfg->max_particles)
        return ph_fail(msg, PH_ELIMIT, "it holds %u particles, more than this config's "
                       "max_particles (%u)", f->h.particles, w->cfg->max_particles);
    return PH_OK;
}

ph_err world_load(world_t *w, const snap_file *f, ph_msg *msg)
{
    finish_analysis(w); /* its tracker may be freed below */
    model fresh = w->m;
    fresh.blobs = NULL;
    ph_err e = within_limits(w, f, msg);
    if (e)
        return e;
    e = sim_load(f, &fresh.sim, msg);
    if (!e) {
        sim_view v = sim_get_view(fresh.sim);
        e = sim_stim_set_max_area(fresh.sim, stimulus_cells(w->cfg, v.w, v.h), msg);
        if (e)
            sim_destroy(fresh.sim);
    }
    if (!e && (e = sim_set_pool(fresh.sim, w->pool, msg)))
        sim_destroy(fresh.sim);
    if (!e)
        sim_set_split_cells(fresh.sim, w->cfg->split_cells);
    if (e)
        return e;
    sim_view v = sim_get_view(fresh.sim);
    if (!(e = blob_tracker_load(f, v.w, v.h, &fresh.blobs, msg)))
        e = blobs_not_ahead(&fresh, v.step, msg);
    if (!e)
        e = load_rest(w, f, &fresh, msg);
    if (e) {
        free_model(&fresh);
        return e;
    }
    model old = w->m;
    w->m = fresh;
    free_model(&old);
    world_drain(w, "interrupted by a load: the world it stepped is gone");
    return PH_OK;
}
