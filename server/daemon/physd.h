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
#include "sim.h"

#include <stdint.h>

typedef struct tele tele_t;

/* What the command socket holds (srv.c, conn.h), for status. */
typedef struct {
    uint32_t connections;
    uint64_t connections_refused, connections_shed;
    uint64_t in_held, out_held, in_peak, out_peak; /* bytes */
    uint32_t queued_steps;
} physd_net;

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
    uint64_t instance;   /* random at each start (main.c); a restored state would keep it */
    cfg_t *cfg;          /* owned */
    sim_t *sim;          /* owned; rebuilt by reset */
    blob_tracker *blobs; /* owned */
    uint64_t seed;       /* the current seed (reset may change it) */
    cfg_mode mode;
    double rate; /* target steps/s, 0 = unlimited */
    uint64_t served, rejected;
    uint64_t refused;       /* connections refused by CURVE authentication (srv.c) */
    uint64_t released;      /* stimuli released for clients that left or fell silent */
    uint64_t blob_step;     /* step of the last blob analysis; UINT64_MAX = never */
    uint32_t schedule_next; /* next scheduled action to apply */
    uint32_t clients;       /* clients heard from recently (kept by srv.c) */
    bool status_dirty;      /* something status reports changed: publish now */
    bool in_setup;          /* applying the config's setup: reset is refused */
    bool from_config;       /* the request running is the config's own (cmd.c), not a client's */
    tele_t *tele;           /* may be NULL: no telemetry */
    physd_net net;          /* kept by srv.c */
    const char *step_refusal; /* set by srv.c while a request runs: why a step cannot queue */
    physd_rejects rejects;
} physd;

#endif
