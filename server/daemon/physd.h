/* physd.h - the daemon's state, shared by the command handlers (cmd.c), telemetry
 * (tele.c), the command server (srv.c) and the main loop (main.c).
 *
 * One thread owns all of it: the loop polls sockets, applies commands between steps,
 * steps, and publishes, in that order.
 */
#ifndef PHYSD_H
#define PHYSD_H

#include "blob.h"
#include "config.h"
#include "log.h"
#include "sim.h"
#include "srv.h"
#include "world.h"

#include <stdint.h>

typedef struct tele tele_t;
typedef struct persist persist_t;

/* Rejected requests cost a peer nothing, so their EVENTS are coalesced (cmd.c). */
#define PHYSD_REJECT_SLOTS 64
typedef struct {
    double window_start;
    uint32_t published; /* individual rejection events in this window */
    uint32_t n;
    struct {
        char client[STIM_OWNER_MAX];
        char code[24]; /* the first rejection's error code */
        uint64_t count;
    } slot[PHYSD_REJECT_SLOTS];
    uint64_t others; /* rejections of clients beyond the slots */
} physd_rejects;

typedef struct {
    uint64_t instance; /* random at each start (main.c); a restored state would keep it */
    cfg_t *cfg;        /* owned */
    world_t *world;    /* owned: the model, mode, rate, setup, schedule, step queue */
    uint64_t served, rejected;
    uint64_t refused;  /* connections refused by CURVE authentication (srv.c) */
    double refused_published; /* when a refusal last published status at once */
    uint64_t released; /* stimuli released for clients that left or fell silent */
    uint32_t clients;  /* clients heard from recently (srv.c counts them) */
    bool status_dirty; /* something status reports changed: publish now */
    tele_t *tele;      /* may be NULL: no telemetry */
    srv_t *srv;        /* borrowed, may be NULL: where kept step requests are answered */
    srv_stats net;     /* what the command socket holds (srv.c) */
    persist_t *persist; /* owned, may be NULL: snapshots and the journal (persist.h) */
    physd_rejects rejects;
    /* Lines each departing peer causes, paced (log.h): releases, barrier members dropped */
    log_pace released_log, dropped_log;
} physd;

/* physd_create builds a daemon in memory on cfg (owned from here on, also on failure):
 * the world reset to the config's seed with its setup run. NULL with msg on failure.
 * Tests and fuzzers use it as main does. */
physd *physd_create(cfg_t *cfg, uint64_t instance, ph_msg *msg);

/* physd_destroy frees the world and the config; telemetry is the caller's. */
void physd_destroy(physd *d);

/* physd_scheduled runs one scheduled action of the config, as the config: the
 * world_action_fn of world_step and world_run_schedule. */
void physd_scheduled(void *ctx, world_t *w, const cfg_action *a);

/* physd_schedule_due runs the config's actions due at a paused or lockstep model's step
 * (a mark journals it), so that every request served at that step comes after them; a
 * barrier with members keeps its own order (its commands, then the schedule, in
 * world_step). Running models run them in world_step. */
void physd_schedule_due(physd *d);

/* physd_serve connects the command socket to the commands: its requests, closed
 * connections, silent clients and refusals, and the step requests that wait in the
 * world's queue for their replies. */
void physd_serve(physd *d, srv_t *srv);

#endif
