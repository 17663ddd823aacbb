/* world_test.c - the world's one owner (world.c), in process: the step queue against mode
 * changes and resets, a failed reset changing nothing, and the settings that the config
 * and the telemetry command share (issue 19's bugs 1 to 3). Requests go through cmd_run,
 * written as JSON for reading's sake. */
#include "cmd.h"
#include "tcase.h"

#include <cjson/cJSON.h>
#include <inttypes.h>
#include <stdlib.h>
#include <string.h>

/* ---- a daemon in memory -------------------------------------------------------------- */

/* build makes a lockstep daemon of instance 0 (stimulus ids start at 1) on config text. */
static physd *build(const char *text)
{
    ph_msg m;
    cfg_t *c = cfg_parse(text, strlen(text), "world_test", ".", &m);
    if (c)
        c->mode = CFG_LOCKSTEP;
    physd *d = c ? physd_create(c, 0, &m) : NULL;
    if (!d)
        fprintf(stderr, "cannot build: %s\n", m.text);
    return d;
}

/* run_packed runs one packed request in process and returns its error code. */
static ph_err run_packed(physd *d, const msgpack_sbuffer *sb)
{
    msgpack_unpacked u;
    msgpack_unpacked_init(&u);
    size_t off = 0;
    ph_err err = PH_EFORMAT;
    if (msgpack_unpack_next(&u, sb->data, sb->size, &off) == MSGPACK_UNPACK_SUCCESS) {
        proto_reply r;
        proto_error e;
        proto_reply_init(&r);
        err = cmd_run(d, CMD_FROM_CLIENT, "tester", &u.data, &r, &e);
        proto_reply_destroy(&r);
    }
    msgpack_unpacked_destroy(&u);
    return err;
}

/* ask runs one request given as JSON and returns its error code (PH_OK on success). */
static ph_err ask(physd *d, const char *json)
{
    cJSON *j = cJSON_Parse(json);
    msgpack_sbuffer sb;
    msgpack_sbuffer_init(&sb);
    msgpack_packer pk;
    msgpack_packer_init(&pk, &sb, msgpack_sbuffer_write);
    proto_pack_json(&pk, j, NULL);
    cJSON_Delete(j);
    ph_err err = run_packed(d, &sb);
    msgpack_sbuffer_destroy(&sb);
    return err;
}

/* reset_to asks for a reset to seed, packed as a msgpack integer (JSON's doubles cannot
 * hold 2^53 + 1). */
static ph_err reset_to(physd *d, uint64_t seed)
{
    msgpack_sbuffer sb;
    msgpack_sbuffer_init(&sb);
    msgpack_packer pk;
    msgpack_packer_init(&pk, &sb, msgpack_sbuffer_write);
    msgpack_pack_map(&pk, 2);
    proto_pack_str(&pk, "cmd");
    proto_pack_str(&pk, "reset");
    proto_pack_str(&pk, "seed");
    msgpack_pack_uint64(&pk, seed);
    ph_err err = run_packed(d, &sb);
    msgpack_sbuffer_destroy(&sb);
    return err;
}

static uint64_t hash_of(const physd *d)
{
    return sim_hash(world_sim(d->world));
}

/* ---- a fake transport: records what the world gives back ----------------------------- */

typedef struct {
    int finished, forgotten;
    uint64_t done[16], asked[16];
    char why[16][96];
    int order[16]; /* the tokens, in the order they were given back */
} record;

static void on_finished(void *ctx, void *token, uint64_t done, uint64_t asked, const char *why)
{
    record *r = ctx;
    int i = r->finished + r->forgotten;
    r->done[i] = done, r->asked[i] = asked;
    snprintf(r->why[i], sizeof r->why[i], "%s", why ? why : "");
    r->order[i] = (int)(intptr_t)token;
    r->finished++;
}

static void on_forget(void *ctx, void *token)
{
    record *r = ctx;
    r->order[r->finished + r->forgotten] = -(int)(intptr_t)token;
    r->forgotten++;
}

static const char small[] = "{\"arena\": {\"width\": 48, \"height\": 48}, \"setup\": "
                            "[{\"cmd\": \"add_blob\", \"x\": 24, \"y\": 24, \"n\": 200}]}";

static physd *build_recorded(record *r)
{
    physd *d = build(small);
    memset(r, 0, sizeof *r);
    world_queue_ops ops = {r, on_finished, on_forget, NULL, NULL};
    if (d)
        world_set_queue_ops(d->world, &ops);
    return d;
}

/* run_steps steps the world as the main loop does while a request waits. */
static void run_steps(world_t *w, int n)
{
    for (int i = 0; i < n && world_wants_step(w); i++) {
        world_step(w, NULL, NULL);
        world_stepped(w);
    }
}

/* ---- bug 1: resume and the queue ----------------------------------------------------- */

static void test_resume_answers_queued_steps(void)
{
    record r;
    physd *d = build_recorded(&r);
    CHECK(d);
    if (!d)
        return;
    world_t *w = d->world;
    CHECK(world_enqueue(w, "a", 1, 50, (void *)1));
    CHECK(world_enqueue(w, "b", 2, 50, (void *)2));
    run_steps(w, 10);
    CHECK(r.finished == 0);
    CHECK(ask(d, "{\"cmd\": \"resume\"}") == PH_OK);
    /* Both answered at once, with the steps they got; nothing stays queued to run on top
     * of the free-running steps later. */
    CHECKF(r.finished == 2, "%d answered", r.finished);
    CHECK(r.order[0] == 1 && r.done[0] == 10 && r.asked[0] == 50);
    CHECK(r.order[1] == 2 && r.done[1] == 0);
    CHECK(strstr(r.why[0], "resume") != NULL);
    CHECK(world_queued(w) == 0 && !world_wants_step(w));
    uint64_t step = sim_step_count(world_sim(w));
    CHECK(ask(d, "{\"cmd\": \"pause\"}") == PH_OK);
    CHECK(!world_wants_step(w) && sim_step_count(world_sim(w)) == step);
    physd_destroy(d);
}

static void test_pause_and_lockstep_keep_queued_steps(void)
{
    record r;
    physd *d = build_recorded(&r);
    if (!d)
        return;
    world_t *w = d->world;
    CHECK(world_enqueue(w, "a", 1, 20, (void *)1));
    run_steps(w, 5);
    CHECK(ask(d, "{\"cmd\": \"pause\"}") == PH_OK);
    CHECK(r.finished == 0 && world_wants_step(w)); /* both modes step for the queue */
    CHECK(ask(d, "{\"cmd\": \"lockstep\"}") == PH_OK);
    run_steps(w, 100);
    CHECK(r.finished == 1 && r.done[0] == 20 && r.why[0][0] == 0);
    CHECK(sim_step_count(world_sim(w)) == 20);
    physd_destroy(d);
}

static void test_reset_drains_queued_steps(void)
{
    record r;
    physd *d = build_recorded(&r);
    if (!d)
        return;
    world_t *w = d->world;
    CHECK(world_enqueue(w, "a", 1, 30, (void *)1));
    run_steps(w, 7);
    CHECK(ask(d, "{\"cmd\": \"reset\", \"seed\": 9}") == PH_OK);
    CHECK(r.finished == 1 && r.done[0] == 7 && strstr(r.why[0], "reset"));
    CHECK(world_queued(w) == 0 && sim_step_count(world_sim(w)) == 0);
    physd_destroy(d);
}

static void test_queue_caps_turns_and_closed_connections(void)
{
    record r;
    physd *d = build_recorded(&r);
    if (!d)
        return;
    world_t *w = d->world;
    char why[160];
    for (uintptr_t i = 1; i <= 4; i++) /* max_queued_steps_per_client is 4 by default */
        CHECK(world_enqueue(w, "a", 1, 1, (void *)i));
    CHECK(world_step_room(w, "a", why, sizeof why) != NULL);
    CHECK(strstr(why, "max_queued_steps_per_client") != NULL);
    CHECK(world_step_room(w, "b", why, sizeof why) == NULL);
    CHECK(world_enqueue(w, "b", 2, 1, (void *)5));
    CHECK(world_enqueue(w, "c", 3, 1, (void *)6));
    world_drop_conn(w, 3); /* c left: forgotten, never answered */
    CHECK(r.forgotten == 1 && r.order[0] == -6);
    run_steps(w, 10);
    /* a's first, then b takes its turn before a's other three */
    CHECK(r.finished == 5);
    CHECK(r.order[1] == 1 && r.order[2] == 5 && r.order[3] == 2 && r.order[5] == 4);
    physd_destroy(d);
}

/* ---- bug 2: a failed reset changes nothing ------------------------------------------- */

/* The setup removes the stimulus it placed by id: at start the id is 1, after a reset
 * ids go on from the last world's, so the same setup fails there with not_found. */
static const char fragile[] =
    "{\"seed\": 3, \"arena\": {\"width\": 48, \"height\": 48}, "
    "\"setup\": [{\"cmd\": \"add_blob\", \"x\": 24, \"y\": 24, \"n\": 200},"
    "{\"cmd\": \"telemetry\", \"frame_hz\": 2},"
    "{\"cmd\": \"attract\", \"x\": 5, \"y\": 5}, {\"cmd\": \"remove\", \"stimulus\": 1}]}";

static void test_failed_reset_changes_nothing(void)
{
    physd *d = build(fragile);
    CHECK(d);
    if (!d)
        return;
    CHECK(ask(d, "{\"cmd\": \"telemetry\", \"frame_hz\": 3}") == PH_OK);
    CHECK(ask(d, "{\"cmd\": \"rate\", \"steps_per_s\": 50}") == PH_OK);
    CHECK(ask(d, "{\"cmd\": \"attract\", \"x\": 30, \"y\": 30}") == PH_OK);
    for (int i = 0; i < 5; i++)
        world_step(d->world, NULL, NULL);
    uint64_t hash = hash_of(d), step = sim_step_count(world_sim(d->world));
    sim_t *sim = world_sim(d->world);
    ph_msg m;
    ph_err err = cmd_reset(d, 5, &m);
    CHECKF(err == PH_ENOTFOUND, "%s: %s", ph_errcode(err), m.text);
    CHECK(strstr(m.text, "setup[3]") != NULL);
    CHECKF(world_seed(d->world) == 3, "seed %" PRIu64, world_seed(d->world));
    CHECK(world_sim(d->world) == sim && hash_of(d) == hash);
    CHECK(sim_step_count(world_sim(d->world)) == step);
    CHECK(d->cfg->live.frame_hz == 3); /* the setup's frame_hz 2 was undone */
    CHECK(world_rate(d->world) == 50 && world_mode(d->world) == CFG_LOCKSTEP);
    CHECK(!world_in_setup(d->world));
    /* The command reports the cause, not bad_state. */
    CHECK(ask(d, "{\"cmd\": \"reset\", \"seed\": 5}") == PH_ENOTFOUND);
    CHECK(world_seed(d->world) == 3);
    physd_destroy(d);
}

/* ---- bug 3: one range for each setting, one bound for the seed ----------------------- */

static ph_err config_with(const char *name, double v)
{
    char text[512];
    snprintf(text, sizeof text,
             "{\"arena\": {\"width\": 48, \"height\": 48}, \"commands\": {\"max_frame_hz\": 1000, "
             "\"max_frame_bytes\": 67108864}, \"telemetry\": {\"%s\": %.17g}}",
             name, v);
    ph_msg m;
    cfg_t *c = cfg_parse(text, strlen(text), "world_test", ".", &m);
    cfg_destroy(c);
    return c ? PH_OK : PH_ERANGE;
}

static void test_config_and_command_agree(void)
{
    physd *d = build("{\"arena\": {\"width\": 48, \"height\": 48}, \"commands\": "
                     "{\"max_frame_hz\": 1000, \"max_frame_bytes\": 67108864}}");
    if (!d)
        return;
    size_t n;
    const cfg_live_row *rows = cfg_live_rows(&n);
    CHECK(n == 6);
    for (size_t i = 0; i < n; i++) {
        char req[160];
        /* the top of the range: both accept it; just past it: both refuse it */
        double edges[2] = {rows[i].hi, rows[i].hi + 1};
        for (int k = 0; k < 2; k++) {
            snprintf(req, sizeof req, "{\"cmd\": \"telemetry\", \"%s\": %.17g}", rows[i].name,
                     edges[k]);
            bool by_command = ask(d, req) == PH_OK, by_config = !config_with(rows[i].name, edges[k]);
            CHECKF(by_command == by_config && by_command == (k == 0),
                   "%s = %g: command %d, config %d", rows[i].name, edges[k], by_command,
                   by_config);
        }
    }
    /* Settings that publish no frame need not fit one, in the config as in the command;
     * asking for frames then is refused, as a config asking for them is. */
    CHECK(ask(d, "{\"cmd\": \"telemetry\", \"frame_hz\": 0, \"frame_every\": 0, "
                 "\"frame_downsample\": 1, \"frame_max_bytes\": 1024}") == PH_OK);
    CHECK(ask(d, "{\"cmd\": \"telemetry\", \"frame_hz\": 5}") == PH_EINVAL);
    CHECK(d->cfg->live.frame_hz == 0);
    CHECK(ask(d, "{\"cmd\": \"telemetry\", \"frame_downsample\": 0, \"frame_max_bytes\": "
                 "60000}") == PH_OK);
    /* 8 MiB frames: refused by --check-config before, accepted by the command */
    CHECK(config_with("frame_max_bytes", 8388608) == PH_OK);
    CHECK(ask(d, "{\"cmd\": \"telemetry\", \"frame_max_bytes\": 8388608}") == PH_OK);
    physd_destroy(d);
}

static void test_seed_bound(void)
{
    physd *d = build(small);
    if (!d)
        return;
    CHECK(reset_to(d, 9007199254740992ULL) == PH_OK);
    CHECK(world_seed(d->world) == 9007199254740992ULL);
    CHECK(reset_to(d, 9007199254740993ULL) == PH_ERANGE); /* --seed could not give it */
    CHECK(reset_to(d, UINT64_MAX) == PH_ERANGE);
    /* a config's setup may reset to the largest seed too: JSON gives it as a double */
    CHECK(ask(d, "{\"cmd\": \"reset\", \"seed\": 9007199254740992}") == PH_OK);
    CHECK(world_seed(d->world) == 9007199254740992ULL);
    ph_msg m;
    cfg_t *c = cfg_parse("{\"seed\": 9007199254740992}", 27, "world_test", ".", &m);
    CHECK(c != NULL);
    cfg_destroy(c);
    /* 2^53 + 1 in JSON is read as 2^53 (a double): refused, naming the line, not rounded */
    c = cfg_parse("{\n\"seed\": 9007199254740993}", 28, "world_test", ".", &m);
    CHECKF(!c && strstr(m.text, "line 2: 9007199254740993 is beyond 2^53"), "%s", m.text);
    cfg_destroy(c);
    physd_destroy(d);
}

/* A scheduled reset at step 0 is due again once it has run (the step 0 again, the
 * schedule at its start): the daemon reset without end at start-up, serving nothing. */
static void test_schedule_reset_at_step_0(void)
{
    static const char at0[] = "{\"schedule\": [{\"step\": 0, \"cmd\": \"reset\"}]}";
    static const char at1[] = "{\"schedule\": [{\"step\": 1, \"cmd\": \"reset\"}]}";
    ph_msg m;
    cfg_t *c = cfg_parse(at0, strlen(at0), "world_test", ".", &m);
    CHECKF(!c && strstr(m.text, "schedule[0]") && strstr(m.text, "step 1 or later"), "%s",
           c ? "accepted" : m.text);
    cfg_destroy(c);
    c = cfg_parse(at1, strlen(at1), "world_test", ".", &m);
    CHECKF(c != NULL, "%s", m.text);
    cfg_destroy(c);
}


/* ---- the lockstep barrier (world.h) -------------------------------------------------- */

typedef struct {
    record r;
    char started[16][16]; /* members whose requests started, in order */
    int nstarted;
    char dropped[8][16], why[8][120];
    int ndropped;
} barrier_record;

static void on_start(void *ctx, void *token, const char *member)
{
    barrier_record *b = ctx;
    (void)token;
    if (b->nstarted < 16)
        snprintf(b->started[b->nstarted++], 16, "%s", member);
}

static void on_dropped(void *ctx, const char *member, const char *why)
{
    barrier_record *b = ctx;
    if (b->ndropped < 8) {
        snprintf(b->dropped[b->ndropped], 16, "%s", member);
        snprintf(b->why[b->ndropped++], 120, "%s", why);
    }
}

static void b_finished(void *ctx, void *token, uint64_t done, uint64_t asked, const char *why)
{
    on_finished(&((barrier_record *)ctx)->r, token, done, asked, why);
}

static void b_forget(void *ctx, void *token)
{
    on_forget(&((barrier_record *)ctx)->r, token);
}

static const char small_barrier[] =
    "{\"arena\": {\"width\": 48, \"height\": 48}, \"setup\": "
    "[{\"cmd\": \"add_blob\", \"x\": 24, \"y\": 24, \"n\": 200}], "
    "\"commands\": {\"max_barrier_members\": 3, \"barrier_timeout_s\": 2}}";

static physd *build_barrier(barrier_record *b)
{
    physd *d = build(small_barrier);
    memset(b, 0, sizeof *b);
    world_queue_ops ops = {b, b_finished, b_forget, on_start, on_dropped};
    if (d)
        world_set_queue_ops(d->world, &ops);
    return d;
}

static void join(physd *d, const char *name, uint32_t quorum)
{
    char why[160];
    CHECKF(world_barrier_join(d->world, name, quorum, why, sizeof why) == PH_OK, "%s", why);
}

/* Each request is a credit of steps: the world steps while every member has some, and
 * who asked first changes nothing. */
static void test_barrier_credits(void)
{
    barrier_record b;
    physd *d = build_barrier(&b);
    if (!d)
        return;
    world_t *w = d->world;
    join(d, "zed", 1);
    join(d, "amy", 1);
    world_barrier_enqueue(w, "zed", 5, (void *)1);
    CHECK(!world_wants_step(w)); /* amy has not asked */
    world_barrier_enqueue(w, "amy", 3, (void *)2);
    uint64_t s0 = sim_step_count(world_sim(w));
    run_steps(w, 100);
    /* amy's 3 steps ran, then the barrier waits for her again: zed has 2 left */
    CHECK(sim_step_count(world_sim(w)) == s0 + 3);
    CHECK(b.r.finished == 1 && b.r.order[0] == 2 && b.r.done[0] == 3);
    /* the requests started in name order, whatever the order they came in */
    CHECK(b.nstarted == 2 && !strcmp(b.started[0], "amy") && !strcmp(b.started[1], "zed"));
    char why[200];
    CHECK(world_barrier_room(w, "zed", why, sizeof why) == PH_ELIMIT); /* one at a time */
    CHECK(!world_barrier_enqueue(w, "zed", 1, (void *)9));
    CHECK(world_barrier_room(w, "bob", why, sizeof why) == PH_ESTATE); /* not a member */
    CHECK(!world_barrier_enqueue(w, "bob", 1, (void *)9));
    CHECK(world_barrier_room(w, "amy", why, sizeof why) == PH_OK);
    world_barrier_enqueue(w, "amy", 4, (void *)3);
    run_steps(w, 100);
    CHECK(sim_step_count(world_sim(w)) == s0 + 5);
    CHECK(b.r.finished == 2 && b.r.order[1] == 1 && b.r.done[1] == 5);
    /* only amy's new request started: zed's was running already */
    CHECK(b.nstarted == 3 && !strcmp(b.started[2], "amy"));
    /* a plain step would step the members without their asking */
    CHECK(ask(d, "{\"cmd\": \"step\", \"n\": 1}") == PH_ESTATE);
    /* leaving answers one's own request; the others go on without */
    world_barrier_enqueue(w, "zed", 1, (void *)4);
    CHECK(world_barrier_leave(w, "amy", "left"));
    CHECK(b.r.finished == 3 && b.r.order[2] == 3 && b.r.done[2] == 2 && b.r.asked[2] == 4);
    CHECK(!world_barrier_leave(w, "amy", "left"));
    run_steps(w, 100);
    CHECK(sim_step_count(world_sim(w)) == s0 + 6 && b.r.finished == 4);
    physd_destroy(d);
}

/* The first round waits for the quorum; a late joiner takes part from the next step. */
static void test_barrier_quorum_and_late_joiner(void)
{
    barrier_record b;
    physd *d = build_barrier(&b);
    if (!d)
        return;
    world_t *w = d->world;
    join(d, "a", 2);
    world_barrier_enqueue(w, "a", 10, (void *)1);
    CHECK(!world_barrier_started(w) && !world_wants_step(w));
    join(d, "b", 1);
    CHECK(world_barrier_started(w) && world_barrier_quorum(w) == 2);
    world_barrier_enqueue(w, "b", 10, (void *)2);
    uint64_t s0 = sim_step_count(world_sim(w));
    run_steps(w, 4);
    join(d, "c", 1); /* mid-request: the next step waits for c */
    CHECK(!world_wants_step(w));
    world_barrier_enqueue(w, "c", 2, (void *)3);
    run_steps(w, 100);
    CHECK(sim_step_count(world_sim(w)) == s0 + 6 && b.r.finished == 1 && b.r.order[0] == 3);
    char why[160];
    CHECK(world_barrier_join(w, "d", 1, why, sizeof why) == PH_ELIMIT); /* max 3 members */
    CHECK(strstr(why, "max_barrier_members") != NULL);
    join(d, "a", 1); /* joining again is no error, and keeps the request */
    CHECK(world_barrier_count(w) == 3);
    /* resume answers every member's request with the steps it got */
    CHECK(world_set_mode(w, CFG_RUNNING));
    CHECK(b.r.finished == 3 && b.r.done[1] == 6 && b.r.done[2] == 6);
    CHECK(strstr(b.r.why[1], "resume") != NULL);
    physd_destroy(d);
}

/* A member that holds the others up past the timeout, or whose connection closes, is
 * dropped, with an event; the others go on. */
static void test_barrier_drops(void)
{
    barrier_record b;
    physd *d = build_barrier(&b);
    if (!d)
        return;
    world_t *w = d->world;
    join(d, "a", 1);
    join(d, "b", 1);
    join(d, "c", 1);
    world_barrier_seen(w, "c", 7);
    world_barrier_seen(w, "nobody", 8); /* not a member: nothing */
    world_barrier_enqueue(w, "a", 3, (void *)1);
    world_barrier_enqueue(w, "c", 3, (void *)2);
    world_barrier_expire(w, 100.0); /* b holds a and c up from now */
    world_barrier_expire(w, 101.9);
    CHECK(b.ndropped == 0 && world_barrier_count(w) == 3);
    world_barrier_expire(w, 102.1);
    CHECK(b.ndropped == 1 && !strcmp(b.dropped[0], "b") &&
          strstr(b.why[0], "barrier_timeout_s") != NULL);
    run_steps(w, 100);
    CHECK(b.r.finished == 2);
    /* nobody waits: silence is no fault */
    world_barrier_expire(w, 200.0);
    world_barrier_expire(w, 300.0);
    CHECK(b.ndropped == 1);
    world_barrier_enqueue(w, "c", 5, (void *)3);
    world_drop_conn(w, 7);
    CHECK(b.ndropped == 2 && !strcmp(b.dropped[1], "c") && b.r.forgotten == 1);
    CHECK(world_barrier_count(w) == 1);
    physd_destroy(d);
}

int main(int argc, char **argv)
{
    static const tcase cases[] = {
        {"resume_answers_queued_steps", test_resume_answers_queued_steps},
        {"pause_and_lockstep_keep_queued_steps", test_pause_and_lockstep_keep_queued_steps},
        {"reset_drains_queued_steps", test_reset_drains_queued_steps},
        {"queue_caps_turns_and_closed_connections", test_queue_caps_turns_and_closed_connections},
        {"failed_reset_changes_nothing", test_failed_reset_changes_nothing},
        {"config_and_command_agree", test_config_and_command_agree},
        {"seed_bound", test_seed_bound},
        {"schedule_reset_at_step_0", test_schedule_reset_at_step_0},
        {"barrier_credits", test_barrier_credits},
        {"barrier_quorum_and_late_joiner", test_barrier_quorum_and_late_joiner},
        {"barrier_drops", test_barrier_drops},
        {NULL, NULL}};
    return tcase_main(cases, argc, argv);
}
