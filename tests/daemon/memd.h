/* memd.h - a daemon built in memory, for the tests and fuzzers that drive the command
 * layer without sockets: tests/daemon/cmd_test.c, tests/fuzz/fuzz_command.c and
 * tests/adversary/cpu_test.c.
 *
 * This header is the one place where they touch the daemon's internals (how it is built,
 * where its world, mode and step queue live). When the daemon's structure changes, fix
 * it here, not in the tests: they speak to the daemon in packed msgpack requests
 * (memd_request) and read its replies, as a client does.
 */
#ifndef MEMD_H
#define MEMD_H

#include "cmd.h"
#include "persist.h"
#include "proto.h"

#include <inttypes.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct {
    physd *d;
} memd;

/* memd_open builds a daemon from config text as physarumd's start does (physd_create:
 * mode, rate and seed from the config, then the setup; with persistence.dir set, its
 * recovery from that directory and a new journal), with no sockets and no telemetry.
 * NULL with msg when the config, its setup or its data directory is refused. */
static inline memd *memd_open(const char *config_text, uint64_t instance, ph_msg *msg)
{
    memd *m = calloc(1, sizeof *m);
    cfg_t *cfg = m ? cfg_parse(config_text, strlen(config_text), "memd", ".", msg) : NULL;
    if (!m)
        ph_fail(msg, PH_ENOMEM, "no memory for the daemon");
    if (!cfg || !(m->d = physd_create(cfg, instance, msg))) { /* owns cfg from here */
        free(m);
        return NULL;
    }
    persist_start none = {0};
    if (persist_open(m->d, &none, msg) || persist_begin(m->d, msg)) {
        physd_destroy(m->d);
        free(m);
        return NULL;
    }
    return m;
}

static inline void memd_close(memd *m)
{
    if (!m)
        return;
    physd_destroy(m->d);
    free(m);
}

/* The world, read only for what no reply carries in full (the fuzzer's bounds). */
static inline const sim_t *memd_sim(const memd *m)
{
    return world_sim(m->d->world);
}

/* memd_hash: the state hash (what `status` with hash: true reports). */
static inline uint64_t memd_hash(const memd *m)
{
    return sim_hash(world_sim(m->d->world));
}

static inline cfg_mode memd_mode(const memd *m)
{
    return world_mode(m->d->world);
}

/* memd_stim_next: the id the next stimulus will get; a refused command must not use one. */
static inline uint32_t memd_stim_next(const memd *m)
{
    return stim_next_id(sim_stimuli(world_sim(m->d->world)));
}

/* memd_stim_base: the id before this instance's first stimulus. */
static inline uint32_t memd_stim_base(const memd *m)
{
    return cmd_stim_base(m->d->instance);
}

/* memd_scheduled runs a scheduled config action when its step comes, as main.c does. */
static inline void memd_scheduled(void *ctx, world_t *w, const cfg_action *a)
{
    ph_msg msg;
    (void)w;
    cmd_run_action(ctx, a, &msg);
}

/* One reply: the packed bytes and the decoded map (map NULL when out does not decode). */
typedef struct {
    msgpack_sbuffer out;
    msgpack_unpacked u;
    const msgpack_object *map;
    bool waited; /* it was a lockstep step, answered after its steps ran */
} memd_reply;

/* memd_step_pending runs the steps a lockstep step request waits for, as the main loop
 * would with no other request queued, and packs its reply into out. */
static inline void memd_step_pending(memd *m, cmd_pending *p, msgpack_sbuffer *out)
{
    for (uint64_t i = 0; i < p->remaining; i++)
        world_step(m->d->world, memd_scheduled, m->d);
    p->remaining = 0;
    cmd_finish_step(m->d, p, out);
}

/* memd_decode decodes r->out: one map with string keys, none twice (what the daemon
 * asks of requests, it gives in replies), and nothing after it; else r->map stays NULL. */
static inline void memd_decode(memd_reply *r)
{
    msgpack_unpacked_init(&r->u);
    size_t off = 0;
    proto_error e;
    r->map = NULL;
    if (msgpack_unpack_next(&r->u, r->out.data, r->out.size, &off) == MSGPACK_UNPACK_SUCCESS &&
        off == r->out.size && proto_check_request(&r->u.data, &e) == PH_OK)
        r->map = &r->u.data;
}

/* memd_request runs one packed request from client and decodes its reply into r
 * (release it with memd_reply_free). */
static inline void memd_request(memd *m, const char *client, const void *data, size_t len,
                                memd_reply *r)
{
    msgpack_sbuffer_init(&r->out);
    cmd_pending p = {0};
    r->waited = !cmd_execute(m->d, client, data, len, &r->out, &p);
    if (r->waited)
        memd_step_pending(m, &p, &r->out);
    memd_decode(r);
}

/* memd_step_interrupted: the reply to a step request of `remaining` steps stopped after
 * `done` of them, as at shutdown (the steps themselves are not run). */
static inline void memd_step_interrupted(memd *m, uint64_t remaining, uint64_t done,
                                         const char *why, memd_reply *r)
{
    msgpack_sbuffer_init(&r->out);
    cmd_pending p = {0};
    p.remaining = remaining;
    cmd_interrupt_step(m->d, &p, done, why, &r->out);
    r->waited = true;
    memd_decode(r);
}

static inline void memd_reply_free(memd_reply *r)
{
    msgpack_unpacked_destroy(&r->u);
    msgpack_sbuffer_destroy(&r->out);
}

/* memd_outcome writes what a reply says in one line: "ok", or the error code and, when
 * one field is at fault, its name ("out_of_range x"); "(no reply)" when out is not one
 * reply map with a boolean ok. */
static inline void memd_outcome(const memd_reply *r, char *out, size_t cap)
{
    const msgpack_object *ok = r->map ? proto_field(r->map, "ok") : NULL;
    if (!ok || ok->type != MSGPACK_OBJECT_BOOLEAN) {
        snprintf(out, cap, "(no reply)");
        return;
    }
    if (ok->via.boolean) {
        snprintf(out, cap, "ok");
        return;
    }
    char code[32] = "?", at[64] = "";
    const msgpack_object *e = proto_field(r->map, "error"), *f = proto_field(r->map, "field");
    if (e)
        proto_obj_str(e, code, sizeof code);
    if (f)
        proto_obj_str(f, at, sizeof at);
    snprintf(out, cap, "%s%s%s", code, at[0] ? " " : "", at);
}

#endif
