/* cmd.h - the commands of the protocol: one table, one handler each (msgs/PROTOCOL.md).
 *
 * cmd_execute decodes one request, validates it completely, applies it between steps
 * and writes exactly one reply, unless the command is a lockstep `step`, whose reply
 * waits for its steps: then the caller gets a cmd_pending to finish with cmd_finish_step.
 * A refused command changes nothing.
 */
#ifndef CMD_H
#define CMD_H

#include "physd.h"
#include "proto.h"

#include <msgpack.h>
#include <stdbool.h>

typedef struct {
    uint64_t remaining; /* steps still to run */
    char *id;           /* the request's packed "id", echoed in the reply (owned) */
    size_t id_len;
    /* barrier_step: it goes to the world's barrier, not its step queue; its commands
     * (packed, owned; NULL for none) apply when its first step starts
     * (cmd_barrier_start), and their replies go into its own, as "results". */
    bool barrier;
    /* barrier_join or barrier_step accepted: the member is now on this connection (with
     * CURVE a key has several; its other requests must not move it, world.h) */
    bool membership;
    char *batch;
    size_t batch_len;
    msgpack_sbuffer results;
    uint32_t nresults;
} cmd_pending;

/* cmd_pending_free frees what a pending request holds, unanswered. */
void cmd_pending_free(cmd_pending *pending);

/* cmd_barrier_start applies the commands of a barrier_step of member, in their order,
 * keeping their replies for the barrier_step's own (world.h: members in name order). */
void cmd_barrier_start(physd *d, cmd_pending *pending, const char *member);

/* The command table's field types (cmd.c), for validation and for tests. */
typedef enum {
    CMD_NUM,
    CMD_INT,
    CMD_STR,
    CMD_BOOL,
    CMD_POINTS,
    CMD_MAP,
    CMD_ANY,
    CMD_LIST
} cmd_type;
#define CMD_MAX_FIELDS 16
typedef struct {
    const char *name;
    cmd_type type;
    double lo, hi;  /* CMD_NUM, CMD_INT: the range (closed, or open when `open`) */
    bool required;
    bool open;
} cmd_field;

/* cmd_info returns the name of command i and its fields, or NULL past the last one. */
const char *cmd_info(size_t i, const cmd_field **fields, size_t *nfields);

/* Who a command comes from: a client over the wire, or the config's setup and schedule
 * (the operator: exempt from per-client limits, and its stimuli are owned by
 * CMD_CONFIG_OWNER, a name no client can take). */
typedef enum { CMD_FROM_CLIENT, CMD_FROM_CONFIG } cmd_origin;

/* cmd_run runs one request given as a msgpack map, in process: it validates it as
 * cmd_execute does, applies it, and leaves the result's entries in r (initialised by the
 * caller) or the error in e. A step cannot run this way (it waits for the loop). */
ph_err cmd_run(physd *d, cmd_origin origin, const char *client, const msgpack_object *req,
               proto_reply *r, proto_error *e);

/* cmd_execute handles request data[0..len) from client `client` and packs the reply
 * into out (initialised by the caller). Returns true when the reply is complete, false
 * when it is pending in *pending (a step command). */
bool cmd_execute(physd *d, const char *client, const char *data, size_t len, msgpack_sbuffer *out,
                 cmd_pending *pending);

/* cmd_finish_step packs the reply of a completed step command and frees what pending
 * holds. */
void cmd_finish_step(physd *d, cmd_pending *pending, msgpack_sbuffer *out);

/* cmd_interrupt_step answers a step request stopped by shutdown after `done` of its
 * steps: ok false, error "interrupted" (or "bad_state" when none ran, as nothing
 * changed), steps_done; frees what pending holds. */
void cmd_interrupt_step(physd *d, cmd_pending *pending, uint64_t done, const char *why,
                        msgpack_sbuffer *out);

/* cmd_reject packs an error reply without a request (e.g. an oversized message). */
void cmd_reject(physd *d, const char *client, ph_err code, const char *message,
                msgpack_sbuffer *out);

/* cmd_flush_rejections publishes, once a second, how many rejections of each client
 * were counted instead of published (now: a monotonic clock in seconds), and logs how
 * many paced lines were left out (log.h). */
void cmd_flush_rejections(physd *d, double now);

/* The owner of the config's own stimuli. No client can take this name (srv.c). */
#define CMD_CONFIG_OWNER CFG_OWNER

/* cmd_run_action runs a config action (setup or schedule) with cmd_run; its error code
 * with msg on refusal. */
ph_err cmd_run_action(physd *d, const cfg_action *a, ph_msg *msg);

/* cmd_release removes the stimuli of client (which left: why says how) and publishes
 * the event; returns how many were removed. */
uint32_t cmd_release(physd *d, const char *client, const char *why);

/* cmd_stim_base: where the stimulus ids of an instance start (from its id). */
uint32_t cmd_stim_base(uint64_t instance);

/* cmd_reset rebuilds the world from the config with seed and runs its setup. On failure
 * it returns the cause's code with msg, and nothing changed (world_reset), the
 * telemetry settings included. */
ph_err cmd_reset(physd *d, uint64_t seed, ph_msg *msg);

#endif
