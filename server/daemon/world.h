/* world.h - the world the daemon serves: the model, its blob tracker, the seed, the run
 * mode and rate, the config's setup and schedule, and the queue of lockstep step
 * requests. One owner for all of them, so that a reset, a mode change and a step each
 * leave them consistent with one another:
 *   - a reset builds the new world aside and swaps it in only when its setup succeeded,
 *     so a failed reset changes nothing (not even the seed), and a successful one answers
 *     every queued step request, whose steps were meant for the old world;
 *   - a switch to running answers the queued step requests with the steps they got,
 *     since a free-running model would otherwise run them on top later;
 *   - the queue is capped in total and per client, and clients take turns in it.
 *
 * The world knows nothing of commands or sockets. A queued request is the transport's
 * opaque token, handed back through world_queue_ops; the setup and schedule are run by
 * the commands layer through the callbacks given to world_reset and world_run_schedule.
 */
#ifndef WORLD_H
#define WORLD_H

#include "blob.h"
#include "config.h"
#include "sim.h"

#include <stdbool.h>
#include <stdint.h>

typedef struct world world_t;

/* What becomes of a queued step request: finished answers it after `done` of its `asked`
 * steps (why is NULL when all ran, else what stopped it); forget drops it unanswered
 * (its connection closed). Each token is given back exactly once. A barrier request
 * (world_barrier_enqueue) is given to start when its first step is about to run (its
 * commands apply then, members in name order); dropped hears of a member the barrier
 * dropped (its connection closed, or it held the others up past the timeout). start
 * and dropped may be NULL. */
typedef struct {
    void *ctx;
    void (*finished)(void *ctx, void *token, uint64_t done, uint64_t asked, const char *why);
    void (*forget)(void *ctx, void *token);
    void (*start)(void *ctx, void *token, const char *member);
    void (*dropped)(void *ctx, const char *member, const char *why);
} world_queue_ops;

/* world_create makes a world with the config's mode and rate and no model yet: build one
 * with world_reset. cfg is borrowed and must outlive the world. Stimulus ids of the
 * first model start after stim_base. */
world_t *world_create(const cfg_t *cfg, uint32_t stim_base);

/* world_destroy forgets any queued request (ops.forget) and frees the model. */
void world_destroy(world_t *w);

void world_set_queue_ops(world_t *w, const world_queue_ops *ops);

sim_t *world_sim(const world_t *w);

/* world_threads returns how many threads step the model (run.threads, resolved). */
uint32_t world_threads(const world_t *w);
/* world_blobs: the tracker, its last analysis finished (world_blobs_soon): this may wait
 * for the analysis thread. */
const blob_tracker *world_blobs(world_t *w);
uint64_t world_seed(const world_t *w);
cfg_mode world_mode(const world_t *w);
double world_rate(const world_t *w);
bool world_in_setup(const world_t *w);

/* world_blob_step: the step of the last blob analysis finished, or -1 when none ran
 * yet; world_blob_count: how many blobs it listed. Neither waits for one under way. */
int64_t world_blob_step(const world_t *w);
uint32_t world_blob_count(const world_t *w);

/* The config's setup, run on a freshly built model (the world's model is the new one
 * while it runs): false with msg naming the action that failed and why, and *code its
 * error code. */
typedef bool (*world_setup_fn)(void *ctx, world_t *w, ph_err *code, ph_msg *msg);

/* world_reset builds the world again from the config with seed and runs the setup. On
 * failure it returns the cause's code (PH_EIO for an unreadable arena image, the failing
 * action's code for the setup, PH_ENOMEM) with msg, and the world is exactly as it was.
 * On success the schedule starts again and queued step requests are answered. */
ph_err world_reset(world_t *w, uint64_t seed, world_setup_fn setup, void *ctx, ph_msg *msg);

/* world_set_mode changes the run mode; returns whether it changed. Switching to running
 * answers the queued step requests (outside a setup, which a failed reset undoes). */
bool world_set_mode(world_t *w, cfg_mode mode);

void world_set_rate(world_t *w, double steps_per_s);

/* A scheduled action of the config, run when its step comes (world_run_schedule). */
typedef void (*world_action_fn)(void *ctx, world_t *w, const cfg_action *a);

/* world_run_schedule runs every scheduled action whose step has come, in order; whether
 * it ran any. */
bool world_run_schedule(world_t *w, world_action_fn run, void *ctx);

/* world_schedule_due: whether a scheduled action's step has come and it has not run. */
bool world_schedule_due(const world_t *w);

/* world_step runs the due scheduled actions, then one step of the model. When the step
 * is a barrier round's (world_wants_step said so), the members' requests that begin with
 * it are started first (ops.start, in name order). False, with no step run (the ticks
 * stay), when the step was asked for and a scheduled action answered every request
 * that asked (a reset, in a paused or lockstep model): the world waits at its new step
 * for a request, as after any reset. */
bool world_step(world_t *w, world_action_fn run, void *ctx);

/* world_blobs_now analyses the collective unless the last analysis is of this step. An
 * analysis under way on the thread is finished first (waited for). */
void world_blobs_now(world_t *w);

/* world_blobs_soon is world_blobs_now for the loop's due steps. Free-running, an analysis
 * may run on a thread of their own (run.analysis_thread; lockstep and paused runs
 * analyse here, as their replies wait for the descriptors anyway): "auto" sends one there
 * when the last took over 2 ms, as at 10^6 particles (28 ms), so that the model steps on
 * meanwhile. It copies the state and the analysis reads the copy, so the descriptors and
 * ids are those of an analysis here at this step, to the bit; the analysed callback runs
 * at once either way. Returns true when it analysed here (the descriptors are new now),
 * false when the analysis runs on (world_blobs_collect) or there was nothing to do. */
bool world_blobs_soon(world_t *w);

/* world_blobs_pending: an analysis is under way on the thread. */
bool world_blobs_pending(const world_t *w);

/* world_blobs_collect finishes an analysis from the thread that has ended (with wait:
 * waits for one under way), which calls the thread_done callback. Whatever else reads
 * the tracker finishes it too, before it can analyse again, so the callback sees every
 * analysis from the thread. */
void world_blobs_collect(world_t *w, bool wait);

/* ---- the step queue ------------------------------------------------------------------ */

/* world_step_room says why owner cannot queue another step request (into buf), or NULL
 * when it can. */
const char *world_step_room(const world_t *w, const char *owner, char *buf, size_t cap);

/* world_enqueue queues a request of n steps from owner on connection conn; false when
 * there is no memory (the caller still holds the token). Check world_step_room first. */
bool world_enqueue(world_t *w, const char *owner, int conn, uint64_t n, void *token);

/* world_wants_step: a queued request waits for a step, and the mode lets it run. */
bool world_wants_step(const world_t *w);

/* world_stepped counts one step against the head of the queue and, when that request
 * has all its steps, answers it and gives the next client its turn. */
void world_stepped(world_t *w);

/* world_drop_conn forgets the requests that came on conn: no one is left to answer, and
 * the model should not go on stepping for a client that left. */
void world_drop_conn(world_t *w, int conn);

/* world_drop_owners answers, with why, the queued requests of each client that gone
 * says is gone, and drops it from the barrier: a CURVE key taken out by a reload, whose
 * connection stays open (libzmq cannot close it), must not go on stepping the world. */
void world_drop_owners(world_t *w, bool (*gone)(void *ctx, const char *name), void *ctx,
                       const char *why);

/* world_drain answers every queued request, with why (at shutdown). */
void world_drain(world_t *w, const char *why);

uint32_t world_queued(const world_t *w);

/* ---- the lockstep barrier ------------------------------------------------------------
 * Members, known by client name, step the world together (msgs/PROTOCOL.md "The barrier").
 * Each member's barrier request is a credit of steps: the world steps while every
 * member has steps left, each step counts against all of them, and a request is answered
 * when its steps are done. So the steps between two of a member's requests depend only
 * on the members' own requests, never on who asked first. The first round waits for the
 * quorum (the largest any member gave when joining); after that a member that joins
 * takes part from the next step, and one that holds the others up (they have asked, it
 * has not) for commands.barrier_timeout_s is dropped. While the barrier has members,
 * plain step requests are refused (cmd.c) and those queued before run first. */

/* world_barrier_join makes name a member (again: its quorum is updated); PH_ELIMIT with
 * why when commands.max_barrier_members are members. */
ph_err world_barrier_join(world_t *w, const char *name, uint32_t quorum, char *why, size_t cap);

/* world_barrier_leave removes member name, answering its request (why); false when it
 * was no member. */
bool world_barrier_leave(world_t *w, const char *name, const char *why);

/* world_barrier_seen: member name's latest request came on conn (a request of anyone
 * else changes nothing); when that connection closes, the member is dropped. */
void world_barrier_seen(world_t *w, const char *name, int conn);

uint32_t world_barrier_count(const world_t *w);

/* world_barrier_wanted: a client not a member was refused a step for the members: its
 * silent members now hold the world up (world_barrier_expire). */
void world_barrier_wanted(world_t *w);

/* world_barrier_at: member i in name order (NULL past the last); *asked is whether it
 * has a request in. */
const char *world_barrier_at(const world_t *w, uint32_t i, bool *asked);

/* world_barrier_started: the quorum was reached (and members remain since). */
bool world_barrier_started(const world_t *w);
uint32_t world_barrier_quorum(const world_t *w);

/* world_barrier_room says whether name can send a barrier request now: PH_ESTATE when it
 * is not a member, PH_ELIMIT when one of its requests is in (why, into buf), else PH_OK. */
ph_err world_barrier_room(const world_t *w, const char *name, char *buf, size_t cap);

/* world_barrier_enqueue puts member name's request of n steps in; false (the caller still
 * holds the token) when world_barrier_room would not have let it. */
bool world_barrier_enqueue(world_t *w, const char *name, uint64_t n, void *token);

/* world_barrier_expire drops the members that have held the others up for longer than
 * commands.barrier_timeout_s (now: a monotonic clock in seconds; called by the loop). */
void world_barrier_expire(world_t *w, double now);

/* ---- persistence --------------------------------------------------------------------- */

/* world_ticks counts the steps world_step has run since the world was created (or since
 * world_set_ticks): unlike the model's step count it never goes back, not at a reset
 * nor at a load, so it orders a journal (persist.h). */
uint64_t world_ticks(const world_t *w);
void world_set_ticks(world_t *w, uint64_t ticks);

/* world_reseed restarts the model's random streams from seed (sim_reseed) and makes it
 * the world's seed: the same state with another seed forks its future. */
void world_reseed(world_t *w, uint64_t seed);

/* world_schedule_next: the index of the config's next scheduled action to run. */
uint32_t world_schedule_next(const world_t *w);

/* world_set_analysed: fn(ctx) is called after each blob analysis (they decide blob ids,
 * so a journal records when they ran); NULL to stop. */
void world_set_analysed(world_t *w, void (*fn)(void *ctx), void *ctx);

/* world_set_thread_done: fn(ctx) is called when an analysis from the thread is finished
 * (world_blobs_soon), its descriptors readable through world_blobs: the loop publishes
 * them there. A reset or load finishes the analysis under way, and so calls it, first. */
void world_set_thread_done(world_t *w, void (*fn)(void *ctx), void *ctx);

/* world_save appends the world's sections to b: the model's (sim_save), the blob
 * tracker's and WRLD (seed, mode, rate, schedule position, last analysis step), after
 * an analysis under way has finished. */
void world_save(world_t *w, snap_buf *b);

/* world_load replaces the model, tracker, seed, mode, rate and schedule position by a
 * checked snapshot's. The new world is built aside: on refusal (PH_EFORMAT with msg
 * naming the section, or PH_ENOMEM) the world is exactly as it was. On success queued
 * step requests are answered, as after a reset. The ticks go on. */
ph_err world_load(world_t *w, const snap_file *f, ph_msg *msg);

#endif
