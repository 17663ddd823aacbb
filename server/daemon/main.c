/* main.c - physarumd: flags, start-up, and the one loop.
 *
 * The loop reads as phases (libuv's uv_run, Redis's serverCron): poll the command
 * socket until the next step is due, apply scheduled actions, step, publish telemetry
 * on schedule. Signals only set a flag; the loop finishes the current step, publishes a
 * final status and exits 0.
 */
#include "cmd.h"
#include "endpoint.h"
#include "hash.h"
#include "log.h"
#include "mono.h"
#include "persist.h"
#include "pool.h"
#include "recover.h"
#include "sig.h"
#include "srv.h"
#include "tele.h"
#include "tune.h"

#include <errno.h>
#include <inttypes.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/random.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

/* PHYSARUMD_VERSION comes from project(VERSION) in CMakeLists.txt, its one source. */
#ifndef PHYSARUMD_VERSION
#error "PHYSARUMD_VERSION is defined by the build (server/CMakeLists.txt)"
#endif

#define STIMULI_GAP_S 0.1 /* STIMULI is published at most 10 times a second for changes */
/* ... and at most this many bytes a second, changes and repeats together: each is the
 * whole list, and 1,024 polygons of 64 vertices under long owners' names made 1.3 MB a
 * message, so 50 moves a second (3 KB/s of requests) became 13 MB/s of multicast, and
 * the repeats alone 1.3 MB/s for as long as they stayed. */
#define STIMULI_BYTES_PER_S (512.0 * 1024)

#define HUP_CHECK_S 0.05 /* the least time between two reloads of the keys (SIGHUP) */

static bool key_revoked(void *srv, const char *name)
{
    return srv_revoked(srv, name);
}

/* reload_keys takes curve.allowed_keys_file again (SIGHUP), as sshd reads authorized_keys
 * at each login: a key taken out is refused at its next handshake and its next request,
 * without a restart that would drop every client. A file that cannot be used keeps the
 * keys as they were. */
static void reload_keys(physd *d)
{
    static bool said_off; /* without CURVE a storm logged a warning per reload, 20 a second */
    int before, after;
    ph_msg m;
    if (!d->cfg->curve) {
        if (!said_off)
            log_info("SIGHUP: CURVE is off, so there are no keys to reload (said once)");
        said_off = true;
        return;
    }
    if (cfg_reload_keys(d->cfg, &before, &after, &m)) {
        log_warn("SIGHUP: the %d client keys stay: %s", before, m.text);
        return;
    }
    log_info("SIGHUP: %d client keys allowed (%d before), from %s", after, before,
             d->cfg->curve_keys_file);
    /* Its queued steps and its barrier membership were requests too: a key taken out
     * stepped the world on for up to max_step steps, or held the barrier's members. */
    world_drop_owners(d->world, key_revoked, d->srv, "its key is no longer allowed");
    if (d->srv)
        srv_keys_reloaded(d->srv);
}

typedef struct {
    const char *config; /* NULL: the embedded default */
    bool check_only;
    bool has_seed, has_rate, has_threads, has_scheduler;
    uint32_t threads;
    sim_scheduler scheduler;
    uint64_t seed;
    double rate;
    const char *endpoint, *lcm_url, *prefix;
    bool has_mode;
    cfg_mode mode;
    bool no_telemetry;
    const char *data_dir, *restore, *replay; /* persistence (persist.h) */
    bool ignore_config_hash, recover_truncate, has_until;
    uint64_t until;
} options;


static void usage(FILE *f)
{
    fprintf(f,
            "usage: physarumd [options]\n"
            "  Runs the Jones-Adamatzky slime mould model and serves it: telemetry over LCM,\n"
            "  commands over ZeroMQ + msgpack (msgs/PROTOCOL.md). With no --config it runs the\n"
            "  embedded default (configs/default.json).\n"
            "\n"
            "  --config FILE          run FILE (JSON, see README \"Configuration\")\n"
            "  --check-config FILE    validate FILE and its setup, then exit (0 = valid, 2 = not)\n"
            "  --print-default-config print the embedded default configuration and exit\n"
            "  --seed N               override the seed\n"
            "  --rate R               override the target rate in steps/s (0 = unlimited)\n"
            "  --mode M               override the run mode: running, paused or lockstep\n"
            "  --threads N            threads for the step (0 = one per online CPU; the state\n"
            "                         is the same for any number)\n"
            "  --scheduler S          the motor stage's scheduler: serial or strips\n"
            "  --endpoint E           override the command endpoint (e.g. tcp://127.0.0.1:7700)\n"
            "  --lcm-url U            override the LCM URL\n"
            "  --prefix P             override the LCM channel prefix\n"
            "  --no-telemetry         run without LCM\n"
            "  --data-dir DIR         keep snapshots and a journal in DIR, and recover from it\n"
            "                         at start (overrides persistence.dir)\n"
            "  --restore FILE         start from the snapshot FILE (with --seed: a fork)\n"
            "  --ignore-config-hash   accept a snapshot or data dir of another config\n"
            "  --recover-truncate     accept what recovery would lose instead of stopping: cut a\n"
            "                         journal damaged in its middle, start short of a load's\n"
            "                         damaged generation or of commands replay refuses\n"
            "  --replay DIR           re-run the run recorded in DIR, offline, publishing its\n"
            "                         telemetry at --rate; --until STEP stops there and saves\n"
            "  --verbose              log debug lines\n"
            "  --help, --version\n");
}

static int parse_number(const char *flag, const char *text, double lo, double hi, double *out)
{
    char *end;
    errno = 0;
    double v = text ? strtod(text, &end) : 0;
    if (!text || !*text || *end || errno || !isfinite(v) || v < lo || v > hi) {
        fprintf(stderr, "physarumd: %s needs a number in [%g, %g], got '%s'\n", flag, lo, hi,
                text ? text : "");
        return -1;
    }
    *out = v;
    return 0;
}

/* parse_seed reads a whole number in [0, 2^53] exactly (for flag): as a double,
 * 2^53 + 1 would silently become 2^53. */
static int parse_seed(const char *flag, const char *text, uint64_t *out)
{
    char *end;
    errno = 0;
    unsigned long long v = strtoull(text, &end, 10);
    if (!*text || *text == '-' || *end || errno || v > (unsigned long long)CFG_SEED_MAX) {
        fprintf(stderr, "physarumd: %s needs a whole number in [0, 2^53], got '%s'\n", flag,
                text);
        return -1;
    }
    *out = (uint64_t)v;
    return 0;
}

static const char *need(int argc, char **argv, int *i)
{
    if (*i + 1 >= argc) {
        fprintf(stderr, "physarumd: %s needs a value (see --help)\n", argv[*i]);
        return NULL;
    }
    /* `--seed --no-telemetry` is a forgotten value, not a seed of that name (a value
     * that begins with "--" cannot be given: no seed, path, URL or name needs one). */
    if (!strncmp(argv[*i + 1], "--", 2)) {
        fprintf(stderr, "physarumd: %s needs a value, not the flag '%s' (see --help)\n",
                argv[*i], argv[*i + 1]);
        return NULL;
    }
    return argv[++*i];
}

/* parse_args returns 0 to run, 1 to exit 0 (help, version), -1 on a bad flag. */
static int parse_args(int argc, char **argv, options *o)
{
    memset(o, 0, sizeof *o);
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v = NULL;
        if (!strcmp(a, "--help") || !strcmp(a, "-h")) {
            usage(stdout);
            return 1;
        } else if (!strcmp(a, "--version")) {
            printf("physarumd %s\n", PHYSARUMD_VERSION);
            return 1;
        } else if (!strcmp(a, "--print-default-config")) {
            fputs(cfg_default_text(), stdout);
            return 1;
        } else if (!strcmp(a, "--no-telemetry")) {
            o->no_telemetry = true;
        } else if (!strcmp(a, "--verbose")) {
            log_set_level(LOG_DEBUG);
        } else if (!strcmp(a, "--config") || !strcmp(a, "--check-config")) {
            if (!(v = need(argc, argv, &i)))
                return -1;
            if (o->config) { /* the last one would win silently: a check that starts */
                fprintf(stderr, "physarumd: give one of --config and --check-config, once\n");
                return -1;
            }
            o->config = v;
            o->check_only = !strcmp(a, "--check-config");
        } else if (!strcmp(a, "--ignore-config-hash")) {
            o->ignore_config_hash = true;
        } else if (!strcmp(a, "--recover-truncate")) {
            o->recover_truncate = true;
        } else if (!strcmp(a, "--data-dir") || !strcmp(a, "--restore") || !strcmp(a, "--replay")) {
            if (!(v = need(argc, argv, &i)))
                return -1;
            if (!*v || strlen(v) >= CFG_PATH_MAX / 2) {
                fprintf(stderr, "physarumd: %s needs a path of 1 to %d characters\n", a,
                        CFG_PATH_MAX / 2 - 1);
                return -1;
            }
            *(!strcmp(a, "--data-dir") ? &o->data_dir
              : !strcmp(a, "--restore") ? &o->restore : &o->replay) = v;
        } else if (!strcmp(a, "--until")) {
            if (!(v = need(argc, argv, &i)) || parse_seed(a, v, &o->until))
                return -1;
            o->has_until = true;
        } else if (!strcmp(a, "--seed")) {
            if (!(v = need(argc, argv, &i)) || parse_seed(a, v, &o->seed))
                return -1;
            o->has_seed = true;
        } else if (!strcmp(a, "--rate")) {
            if (!(v = need(argc, argv, &i)) || parse_number(a, v, 0, 1e6, &o->rate))
                return -1;
            if (o->rate > 0 && o->rate < 0.01) {
                fprintf(stderr, "physarumd: --rate must be 0 (unlimited) or at least 0.01, "
                                "got '%s'\n", v);
                return -1;
            }
            o->has_rate = true;
        } else if (!strcmp(a, "--threads")) {
            double t;
            if (!(v = need(argc, argv, &i)) || parse_number(a, v, 0, POOL_MAX_THREADS, &t))
                return -1;
            if (t != floor(t)) {
                fprintf(stderr, "physarumd: --threads needs a whole number, got '%s'\n", v);
                return -1;
            }
            o->threads = (uint32_t)t, o->has_threads = true;
        } else if (!strcmp(a, "--scheduler")) {
            if (!(v = need(argc, argv, &i)))
                return -1;
            if (!sim_scheduler_parse(v, &o->scheduler)) {
                fprintf(stderr, "physarumd: --scheduler must be serial or strips, got '%s'\n", v);
                return -1;
            }
            o->has_scheduler = true;
        } else if (!strcmp(a, "--mode")) {
            if (!(v = need(argc, argv, &i)))
                return -1;
            if (!cfg_mode_parse(v, &o->mode)) {
                fprintf(stderr, "physarumd: --mode must be %s, got '%s'\n", cfg_mode_names(), v);
                return -1;
            }
            o->has_mode = true;
        } else if (!strcmp(a, "--endpoint") || !strcmp(a, "--lcm-url") || !strcmp(a, "--prefix")) {
            if (!(v = need(argc, argv, &i)))
                return -1;
            if (!*v || strlen(v) >= 200) {
                fprintf(stderr, "physarumd: %s needs 1 to 199 characters\n", a);
                return -1;
            }
            *(a[2] == 'e' ? &o->endpoint : a[2] == 'l' ? &o->lcm_url : &o->prefix) = v;
            char why[96];
            if (a[2] == 'e' && !endpoint_valid(v, why, sizeof why)) {
                fprintf(stderr, "physarumd: --endpoint %s: %s\n", v, why);
                return -1;
            }
        } else {
            fprintf(stderr, "physarumd: unknown option '%s' (see --help)\n", a);
            return -1;
        }
    }
    if (o->replay && (o->data_dir || o->restore)) {
        fprintf(stderr, "physarumd: --replay reads its own directory: not with --data-dir or "
                        "--restore\n");
        return -1;
    }
    if (o->has_until && !o->replay) {
        fprintf(stderr, "physarumd: --until goes with --replay\n");
        return -1;
    }
    char why[96];
    if (o->prefix && !cfg_prefix_valid(o->prefix, why, sizeof why)) {
        fprintf(stderr, "physarumd: --prefix %s\n", why);
        return -1;
    }
    return 0;
}

static void apply_overrides(cfg_t *c, const options *o)
{
    if (o->has_seed)
        c->seed = o->seed;
    if (o->has_rate)
        c->rate = o->rate;
    if (o->has_mode)
        c->mode = o->mode;
    if (o->has_threads)
        c->threads = o->threads;
    /* The scheduler decides the states a run goes through, so it is part of the config's
     * identity (snapshots and journals are checked against it); serial, the default,
     * leaves the hash of the config's text as it was. */
    if (o->has_scheduler && o->scheduler != c->scheduler) {
        c->scheduler = o->scheduler;
        c->hash = hash_u64(c->hash, 0x5343484400000000ULL | c->scheduler);
    }
    if (o->endpoint)
        snprintf(c->endpoint, sizeof c->endpoint, "%s", o->endpoint);
    if (o->lcm_url)
        snprintf(c->lcm_url, sizeof c->lcm_url, "%s", o->lcm_url);
    if (o->prefix)
        snprintf(c->prefix, sizeof c->prefix, "%s", o->prefix);
    if (o->no_telemetry)
        c->telemetry = false;
    if (o->data_dir)
        snprintf(c->data_dir, sizeof c->data_dir, "%s", o->data_dir);
    if (o->replay)
        c->data_dir[0] = 0; /* a replay journals nothing */
}

/* ---- the loop ------------------------------------------------------------------------ */

typedef struct {
    double next_step; /* when the next free-running step is due */
    double next_frame, next_status, next_stimuli, next_blobs;
    double next_every;   /* frame_every: the earliest its next frame may go (max_frame_hz) */
    uint64_t every_last; /* frame_every: the step of its last frame, UINT64_MAX = none */
    const void *every_sim; /* ... and of which model: a reset starts again at step 0 */
    double last_stimuli;             /* when STIMULI was last published */
    double stimuli_gap; /* the least time to the next: its size over STIMULI_BYTES_PER_S */
    double rate, frame_hz, blobs_hz; /* the rates the deadlines were set for */
    uint64_t stim_version;
    double rate_t0; /* steps/s measurement */
    uint64_t rate_steps0;
    double steps_per_s;
    double step_cost; /* seconds a step takes, smoothed */
    double debt;      /* seconds of stepping owed to a running model (owed) */
} schedule;

/* every_waits: the next step is a multiple of frame_every and its frame would exceed
 * max_frame_hz, so the step waits: an exact-step frame is delayed, never skipped. */
static bool every_waits(const physd *d, const schedule *sc, double t)
{
    uint32_t n = d->cfg->live.frame_every;
    return d->tele && n > 0 && (sim_step_count(world_sim(d->world)) + 1) % n == 0 &&
           t < sc->next_every;
}

static bool step_due(physd *d, schedule *sc, double t)
{
    const world_t *w = d->world;
    double rate = world_rate(w);
    if (every_waits(d, sc, t))
        return false;
    if (world_mode(w) != CFG_RUNNING)
        return world_wants_step(w);
    if (rate <= 0)
        return true;
    if (t < sc->next_step)
        return false;
    /* Fall behind by more than a quarter second and the schedule restarts rather than
     * bursting to catch up. */
    sc->next_step = t - sc->next_step > 0.25 ? t + 1.0 / rate : sc->next_step + 1.0 / rate;
    return true;
}

static long poll_timeout(physd *d, const schedule *sc, double t)
{
    const world_t *w = d->world;
    bool waits = every_waits(d, sc, t), running = world_mode(w) == CFG_RUNNING;
    if (!waits && world_wants_step(w))
        return 0;
    if (!waits && running && world_rate(w) <= 0)
        return 0;
    /* Only what will happen counts: without telemetry, or with frame_hz 0, the times of
     * the next status or frame are never advanced, and waiting for a past one would
     * poll without sleeping for good (one `telemetry frame_hz 0` made an idle daemon
     * spin a core). */
    double until = 1.0; /* nothing due: the cap below bounds the wait */
    if (d->tele) {
        until = sc->next_status - t;
        if (d->cfg->live.frame_hz > 0)
            until = fmin(until, sc->next_frame - t);
    }
    if (running && !waits)
        until = fmin(until, sc->next_step - t);
    if (waits)
        until = fmin(until, sc->next_every - t);
    /* An analysis on its thread is published soon after it ends, not a step later. */
    long cap = world_blobs_pending(w) ? 1 : 100, ms = (long)ceil(until * 1000.0);
    return ms < 0 ? 0 : (ms > cap ? cap : ms);
}

/* blobs_due: every blobs_every steps; free-running, also at most blobs_hz a second, so
 * that a fast model does not spend its time on analysis. Lockstep and paused runs
 * analyse on every due step, which keeps their descriptors deterministic. */
static bool blobs_due(const physd *d, schedule *sc, double t)
{
    if (sim_step_count(world_sim(d->world)) % d->cfg->live.blobs_every)
        return false;
    if (world_mode(d->world) == CFG_RUNNING && d->cfg->live.blobs_hz > 0) {
        /* Capped, an analysis still under way on its thread makes this step's wait: it
         * is the cap the analysis's own speed sets. */
        if (t < sc->next_blobs || world_blobs_pending(d->world))
            return false;
        sc->next_blobs = t + 1.0 / d->cfg->live.blobs_hz;
    }
    return true;
}

/* Free-running, the loop steps for up to BURST_S between two turns of its other work
 * (the sockets, the timers) while no request is waiting (srv_idle): the turn costs about
 * 2 % of a step at the paper's scale. A request ends the burst at the next step. */
#define BURST_S 0.0005

/* burst_allows: another step before the next turn. Never with frame_every, which takes
 * its frame right after its step, in the loop. */
static bool burst_allows(const physd *d, const srv_t *srv, double polled, double t)
{
    return !sig_stop_requested() && world_mode(d->world) == CFG_RUNNING &&
           d->cfg->live.frame_every == 0 && t - polled < BURST_S && srv_idle(srv);
}

static void do_step(physd *d, schedule *sc, double t)
{
    if (!world_step(d->world, physd_scheduled, d)) {
        /* The schedule answered the step's requests and no step ran: a mark tells a
         * replay that the actions ran at this tick (a reset takes the schedule's index
         * back, which the records after it alone would not show). */
        if (d->persist)
            persist_mark(d->persist, d->world);
        return;
    }
    double took = mono_s() - t;
    sc->step_cost = 0.9 * sc->step_cost + 0.1 * took;
    sc->debt = sc->debt > took ? sc->debt - took : 0;
    if (blobs_due(d, sc, t)) {
        world_blobs_collect(d->world, true); /* uncapped, each due step is analysed */
        if (world_blobs_soon(d->world) && d->tele)
            tele_blobs(d->tele, d);
    }
    if (world_wants_step(d->world))
        world_stepped(d->world);
}

/* every_frame publishes the frame of a step that is a multiple of frame_every (step 0
 * included), once. The loop steps at most once between two calls, so this is the frame
 * right after that step; it is in addition to frame_hz's, which keep their own clock. */
static void every_frame(physd *d, schedule *sc)
{
    uint32_t n = d->cfg->live.frame_every;
    const sim_t *sim = world_sim(d->world);
    uint64_t step = sim_step_count(sim);
    /* reset builds the new model before freeing the old, so a new model has a new address */
    if (n == 0 || step % n != 0 || (step == sc->every_last && sim == sc->every_sim))
        return;
    tele_frame(d->tele, d);
    sc->every_last = step, sc->every_sim = sim;
    sc->next_every = mono_s() + 1.0 / d->cfg->max_frame_hz;
}

static void publish_due(physd *d, schedule *sc, double t)
{
    uint64_t step = sim_step_count(world_sim(d->world));
    if (t - sc->rate_t0 >= 1.0) {
        sc->steps_per_s = (double)(step - sc->rate_steps0) / (t - sc->rate_t0);
        sc->rate_t0 = t, sc->rate_steps0 = step;
    }
    if (!d->tele)
        return;
    if (d->cfg->live.frame_hz > 0 && t >= sc->next_frame) {
        tele_frame(d->tele, d);
        sc->next_frame = t + 1.0 / d->cfg->live.frame_hz;
    }
    every_frame(d, sc);
    /* A change is published within STIMULI_GAP_S, not at once: each publication is the
     * whole list (up to max_stimuli polygons), and a 26-byte `move` a millisecond must
     * not become megabytes of multicast a second. */
    uint64_t v = stim_version(sim_stimuli(world_sim(d->world)));
    if ((v != sc->stim_version && t >= sc->last_stimuli + sc->stimuli_gap) ||
        t >= sc->next_stimuli) {
        double gap = (double)tele_stimuli(d->tele, d) / STIMULI_BYTES_PER_S;
        sc->stim_version = v;
        sc->last_stimuli = t;
        sc->stimuli_gap = gap > STIMULI_GAP_S ? gap : STIMULI_GAP_S;
        sc->next_stimuli = t + (gap > d->cfg->stimuli_period ? gap : d->cfg->stimuli_period);
    }
    if (d->status_dirty || t >= sc->next_status) {
        tele_status(d->tele, d, sc->steps_per_s);
        d->status_dirty = false;
        sc->next_status = t + 1.0 / d->cfg->status_hz;
    }
}

/* serve_budget: how long requests may be served before the model steps again. While
 * the model waits to step, requests get as much time as a step takes (and always at
 * least one request), so a flood of clients shares the daemon with the model instead
 * of stopping it. */
static double serve_budget(const physd *d, const schedule *sc)
{
    if (world_mode(d->world) != CFG_RUNNING && !world_wants_step(d->world))
        return 0.05;
    return sc->step_cost;
}

/* owed: a running model is owed one and a half times what the last requests took, and
 * steps for as long before any more are served. serve_budget shares the loop's time
 * only between requests that each take less than a step: one `frame` of a 1024 x 1024
 * world took 20 ms, a hundred steps, and one client keeping 4 in flight took the model
 * from 5,072 steps/s to 94. Paid back, whatever a request costs, the model keeps 60 % of
 * the loop's time while it wants it; a model at its rate wants no more (step_due), and
 * one paused or in lockstep steps for the requests themselves. Not once: what the loop
 * does not see (libzmq's thread sending the replies, the clients on the same cores)
 * left the model 42 to 56 % of its idle speed; not twice: paced clients needing a third
 * of the loop then queued (a p99 of 297 ms, README "Load and soak"). */
#define DEBT_SHARE 1.5        /* seconds of stepping owed for each second of requests */
/* The most owed at once: the debt is paid without polling, so one long request (a
 * 2 s load) would otherwise leave telemetry and every client 3 s without a turn. */
#define DEBT_MAX_S 0.1
#define PAID_FLAT_OUT_S 0.001 /* a debt this long is paid by a flat-out run (tune.h) */

static bool owed(const physd *d, const schedule *sc)
{
    return sc->debt > 0 && world_mode(d->world) == CFG_RUNNING;
}

/* pays: the loop steps on while the model is owed, as in a burst (not with frame_every,
 * whose frame is taken right after its step, in the loop). */
static bool pays(const physd *d, const schedule *sc)
{
    return !sig_stop_requested() && owed(d, sc) && d->cfg->live.frame_every == 0;
}

/* retime brings a deadline forward when its rate rose: set for the old rate, it could
 * lie hours away (a rate of 0.01 a second is one step per 100 s). */
static void retime_one(double *next, double *seen, double now_rate, double t)
{
    if (now_rate == *seen)
        return;
    if (now_rate > 0 && *next > t + 1.0 / now_rate)
        *next = t + 1.0 / now_rate;
    *seen = now_rate;
}

static void retime(const physd *d, schedule *sc, double t)
{
    retime_one(&sc->next_step, &sc->rate, world_rate(d->world), t);
    retime_one(&sc->next_frame, &sc->frame_hz, d->cfg->live.frame_hz, t);
    retime_one(&sc->next_blobs, &sc->blobs_hz, d->cfg->live.blobs_hz, t);
}

/* thread_done publishes an analysis from the analysis thread (world_set_thread_done). */
static void thread_done(void *ctx)
{
    physd *d = ctx;
    if (d->tele)
        tele_blobs(d->tele, d);
}

static void run(physd *d, srv_t *srv)
{
    double t = mono_s();
    sim_t *sim = world_sim(d->world);
    schedule sc = {.next_step = t,
                   .next_frame = t,
                   .next_status = t,
                   .next_stimuli = t,
                   .next_blobs = t,
                   .next_every = t,
                   .every_last = UINT64_MAX,
                   .last_stimuli = t - 1.0,
                   .stimuli_gap = STIMULI_GAP_S,
                   .rate = world_rate(d->world),
                   .frame_hz = d->cfg->live.frame_hz,
                   .blobs_hz = d->cfg->live.blobs_hz,
                   .stim_version = UINT64_MAX,
                   .rate_t0 = t,
                   .rate_steps0 = sim_step_count(sim)};
    double last_log = t, next_hup = t;
    world_set_thread_done(d->world, thread_done, d);
    while (!sig_stop_requested()) {
        if (t >= next_hup && sig_hup_taken()) { /* a storm is a reload per HUP_CHECK_S */
            next_hup = t + HUP_CHECK_S;
            reload_keys(d);
        }
        long timeout = 0;
        int served = 0;
        if (!owed(d, &sc)) {
            timeout = poll_timeout(d, &sc, mono_s());
            served = srv_poll(srv, timeout, serve_budget(d, &sc));
            if (world_mode(d->world) == CFG_RUNNING)
                sc.debt = fmin(DEBT_MAX_S, sc.debt + DEBT_SHARE * srv_busy_s(srv));
        }
        /* The next step does not run flat out (tune.h), unless it pays for the requests:
         * then the model steps a millisecond or more flat out. */
        if ((timeout > 0 || served) && sc.debt < PAID_FLAT_OUT_S)
            sim_note_wait(world_sim(d->world));
        d->net = srv_get_stats(srv);
        d->clients = srv_clients(srv);
        t = mono_s();
        retime(d, &sc, t);
        cmd_flush_rejections(d, t);
        world_barrier_expire(d->world, t); /* a silent member must not hold the others */
        double polled = t;
        if (step_due(d, &sc, t)) {
            do_step(d, &sc, t);
            while ((burst_allows(d, srv, polled, t = mono_s()) || pays(d, &sc)) &&
                   step_due(d, &sc, t))
                do_step(d, &sc, t);
        } else {
            sc.debt = 0; /* the model has every step it wants: its rate, or its requests' */
            /* Paused at a scheduled step with no request since: its actions run here
             * (each request runs them first too: physd_schedule_due). */
            physd_schedule_due(d);
        }
        persist_tick(d, t);
        world_blobs_collect(d->world, false);
        publish_due(d, &sc, t);
        if (t - last_log >= 10.0) {
            sim = world_sim(d->world);
            log_info("step %" PRIu64 ", %.0f steps/s, %s, %u particles, %u clients",
                     sim_step_count(sim), sc.steps_per_s, cfg_mode_name(world_mode(d->world)),
                     sim_particle_count(sim), d->clients);
            last_log = t;
        }
    }
    world_blobs_collect(d->world, true); /* the last analysis is published too */
    world_set_thread_done(d->world, NULL, NULL);
    world_drain(d->world, "the daemon is shutting down");
    persist_stop(d); /* a clean stop resumes where it stopped */
    if (d->tele)
        tele_status(d->tele, d, sc.steps_per_s);
}

/* ---- start-up ------------------------------------------------------------------------ */

/* start loads the config and builds the daemon on it; NULL with the reason printed. */
static physd *start(const options *o, uint64_t instance)
{
    ph_msg m;
    cfg_t *cfg = cfg_load(o->config, &m);
    if (!cfg) {
        fprintf(stderr, "physarumd: %s\n", m.text);
        return NULL;
    }
    apply_overrides(cfg, o);
    physd *d = physd_create(cfg, instance, &m);
    if (!d) {
        fprintf(stderr, "physarumd: %s\n", m.text);
        return NULL;
    }
    sim_view v = sim_get_view(world_sim(d->world));
    const cfg_live *l = &d->cfg->live;
    bool frames = l->frame_hz > 0 || l->frame_every > 0;
    const char *field = frames ? tele_frame_misfit(v.w, v.h, l->frame_max_bytes,
                                                   l->frame_downsample, m.text, sizeof m.text)
                               : NULL;
    if (field) {
        fprintf(stderr, "physarumd: %s: telemetry.%s: %s\n", d->cfg->source, field, m.text);
        physd_destroy(d);
        return NULL;
    }
    return d;
}

/* raise_fd_limit: every connection is a descriptor, and the soft limit (often 1024) is
 * what locks clients out first. Raise it to the hard limit, and keep the connection cap
 * below it, with room for the daemon's own files and sockets. */
static void raise_fd_limit(cfg_t *c)
{
    struct rlimit rl;
    if (getrlimit(RLIMIT_NOFILE, &rl) != 0)
        return;
    if (rl.rlim_cur < rl.rlim_max) {
        rlim_t was = rl.rlim_cur;
        rl.rlim_cur = rl.rlim_max;
        if (setrlimit(RLIMIT_NOFILE, &rl) != 0)
            getrlimit(RLIMIT_NOFILE, &rl);
        else
            log_debug("descriptor limit raised from %lu to %lu", (unsigned long)was,
                      (unsigned long)rl.rlim_cur);
    }
    rlim_t room = rl.rlim_cur > 128 ? rl.rlim_cur - 64 : rl.rlim_cur / 2;
    if (rl.rlim_cur != RLIM_INFINITY && c->max_connections > room) {
        log_warn("commands.max_connections lowered from %u to %lu: the descriptor limit is %lu",
                 c->max_connections, (unsigned long)room, (unsigned long)rl.rlim_cur);
        c->max_connections = (uint32_t)room;
    }
}

static tele_t *start_telemetry(physd *d, int *rc)
{
    ph_msg m;
    *rc = 0;
    if (!d->cfg->telemetry) {
        log_info("telemetry off");
        return NULL;
    }
    tele_t *t = tele_create(d->cfg, &m);
    if (!t && d->cfg->telemetry_required) {
        log_error("%s", m.text);
        *rc = 1;
    } else if (!t) {
        log_warn("running without telemetry: %s", m.text);
    }
    return t;
}

static void warn_if_exposed(const cfg_t *c)
{
    if (c->curve) {
        keys_key pub = {""}; /* logged so that clients' server keys can be checked */
        keys_public(&c->curve_secret, &pub, NULL);
        log_info("CURVE on: %d client keys allowed, server public key %s", c->ncurve_allowed,
                 pub.z85);
        return;
    }
    char why[96];
    if (endpoint_exposed(c->endpoint, why, sizeof why)) /* by what it binds, not its spelling */
        log_warn("the command endpoint %s is not loopback (%s): anyone who can reach it can "
                 "command the blob (configure \"curve\" to admit only known keys)",
                 c->endpoint, why);
}

/* new_instance draws the instance id: random at each start, so that clients can tell a
 * restart (PROTOCOL.md "Instance"). A state restored by persistence would keep its own. */
static uint64_t new_instance(void)
{
    uint64_t v = 0;
    if (getrandom(&v, sizeof v, 0) != (ssize_t)sizeof v) {
        struct timespec ts;
        clock_gettime(CLOCK_REALTIME, &ts);
        v = (uint64_t)ts.tv_sec * 1000000007u ^ (uint64_t)ts.tv_nsec ^ (uint64_t)getpid() << 40;
    }
    return v;
}

/* log_threads says what steps the model: by default the pool where the step's own
 * timings find it faster, else as run.split_cells says (sim.h). */
static void log_threads(world_t *w)
{
    const sim_t *s = world_sim(w);
    const char *sched = sim_scheduler_name(sim_get_scheduler(s));
    uint32_t t = world_threads(w);
    size_t split = sim_split_cells(s);
    if (t > 1 && split == SIM_SPLIT_AUTO)
        log_info("stepping on 1 or %u threads, whichever the step measures faster (again "
                 "after %.0f s, up to %.0f s while the choice stands: status "
                 "step_threads), %s scheduler", t, TUNE_HOLD_MIN_NS / 1e9,
                 TUNE_HOLD_MAX_NS / 1e9, sched);
    else if (t > 1 && sim_step_threads(s) == 1)
        log_info("stepping on 1 thread, %s scheduler (a pool of %u threads is kept, for "
                 "lattices of %zu cells and more)", sched, t, split);
    else
        log_info("stepping on %u thread%s, %s scheduler", t, t == 1 ? "" : "s", sched);
}

/* serve runs the daemon until a signal: returns the exit code. */
static int serve(physd *d)
{
    raise_fd_limit(d->cfg);
    ph_msg m;
    int rc = 0;
    srv_t *srv = srv_create(d->cfg, &m);
    if (!srv) {
        log_error("%s", m.text);
        return 1;
    }
    physd_serve(d, srv);
    if ((d->tele = start_telemetry(d, &rc)), rc == 0) {
        warn_if_exposed(d->cfg);
        log_info("physarumd %s: %s, seed %" PRIu64 ", %s, commands on %s, telemetry %s %s",
                 PHYSARUMD_VERSION, d->cfg->source, world_seed(d->world),
                 cfg_mode_name(world_mode(d->world)), d->cfg->endpoint,
                 d->tele ? d->cfg->lcm_url : "off", d->tele ? d->cfg->prefix : "");
        log_threads(d->world);
        sig_serving();
        run(d, srv);
        sim_t *sim = world_sim(d->world);
        log_info("stopped at step %" PRIu64 ", state hash %016" PRIx64, sim_step_count(sim),
                 sim_hash(sim));
    }
    srv_destroy(srv);
    tele_destroy(d->tele);
    d->tele = NULL, d->srv = NULL;
    return rc;
}

/* ---- persistence at start, and replay ------------------------------------------------ */

/* open_persistence recovers or restores the world (persist.h), puts the command line's
 * mode and rate back over what was recovered, and starts the journal. */
static int open_persistence(physd *d, const options *o)
{
    persist_start ps = {o->restore, o->ignore_config_hash, o->recover_truncate,
                        o->restore && o->has_seed, o->seed};
    ph_msg m;
    if (persist_open(d, &ps, &m)) {
        fprintf(stderr, "physarumd: %s\n", m.text);
        return 2;
    }
    if ((d->persist || o->restore) && o->has_mode)
        world_set_mode(d->world, o->mode);
    if ((d->persist || o->restore) && o->has_rate)
        world_set_rate(d->world, o->rate);
    if (d->persist && o->has_seed && !o->restore)
        log_warn("--seed is the seed of resets: the recovered world keeps seed %" PRIu64,
                 world_seed(d->world));
    if (persist_begin(d, &m)) {
        fprintf(stderr, "physarumd: %s\n", m.text);
        return 1;
    }
    return 0;
}

/* save_replayed writes the replayed world as DIR/saved/replay-STEP.snap. */
static int save_replayed(const physd *d, const char *dir)
{
    char path[CFG_PATH_MAX * 2];
    snprintf(path, sizeof path, "%s/saved", dir);
    if (mkdir(path, 0700) != 0 && errno != EEXIST)
        log_warn("cannot create %s: %s", path, strerror(errno));
    uint64_t step = sim_step_count(world_sim(d->world));
    snprintf(path, sizeof path, "%s/saved/replay-%" PRIu64 ".snap", dir, step);
    snap_buf b;
    persist_snapshot(d, 0, &b);
    snap_seal(&b);
    ph_msg m;
    ph_err e = snap_buf_ok(&b) ? persist_write_file(path, &b, &m) : PH_ENOMEM;
    snap_buf_free(&b);
    if (e) {
        log_error("%s", e == PH_ENOMEM ? "no memory for the snapshot" : m.text);
        return 1;
    }
    log_info("saved %s", path);
    return 0;
}

/* nap_until sleeps until time `until` in slices, so that a stop is taken within 50 ms
 * at any rate (no signal interrupts the sleep: sig.h). */
static void nap_until(double until)
{
    for (double t = mono_s(); t < until && !sig_stop_requested(); t = mono_s())
        usleep((useconds_t)(fmin(until - t, 0.05) * 1e6));
}

/* replay re-runs the run recorded in o->replay: its oldest snapshot, then its journals,
 * a step at a time at the run's rate, with its telemetry. */
static int replay(physd *d, const options *o)
{
    recover_opts ro = {o->recover_truncate, o->ignore_config_hash, true, true,
                       d->cfg->fsync_always, false};
    recover_cursor *c;
    recover_result r;
    ph_msg m;
    char save_as[40];
    snprintf(save_as, sizeof save_as, "replay-%" PRIu64, o->until);
    int lock = persist_replay_hold(o->replay, d->cfg, o->has_until ? save_as : NULL, &m);
    if (lock == -2) {
        fprintf(stderr, "physarumd: --replay %s: %s\n", o->replay, m.text);
        return 2;
    }
    ph_err e = recover_begin(d, o->replay, &ro, &c, &r, &m);
    if (e || !c) {
        fprintf(stderr, "physarumd: --replay %s: %s\n", o->replay,
                e ? m.text : "no snapshot and no journal there: nothing was recorded");
        if (lock >= 0)
            close(lock);
        return 2;
    }
    uint64_t first = sim_step_count(world_sim(d->world));
    if (o->has_until && first > o->until) {
        fprintf(stderr, "physarumd: --replay %s: the recording begins at step %" PRIu64
                ", after --until %" PRIu64 "\n", o->replay, first, o->until);
        recover_finish(c, &r);
        if (lock >= 0)
            close(lock);
        return 2;
    }
    sig_serving(); /* a SIGHUP does nothing here: no keys are used */
    int rc = 0;
    d->tele = start_telemetry(d, &rc);
    log_info("replaying %s from generation %" PRIu64 " at step %" PRIu64 ", %s steps/s",
             o->replay, r.generation, r.snapshot_step, o->has_rate ? "the given" : "the config's");
    double rate = o->has_rate ? o->rate : d->cfg->rate, next = mono_s();
    schedule sc = {.next_frame = next, .next_status = next, .next_stimuli = next,
                   .next_blobs = next, .next_every = next, .every_last = UINT64_MAX,
                   .last_stimuli = next - 1.0, .stimuli_gap = STIMULI_GAP_S,
                   .stim_version = UINT64_MAX, .rate_t0 = next};
    bool more = true;
    while (!rc && more && !sig_stop_requested()) {
        const sim_t *sim = world_sim(d->world);
        if (o->has_until && sim_step_count(sim) >= o->until)
            break;
        int64_t analysed = world_blob_step(d->world);
        more = recover_advance(c, d);
        if (d->tele && world_blob_step(d->world) != analysed)
            tele_blobs(d->tele, d);
        double t = mono_s();
        publish_due(d, &sc, t);
        if (rate > 0) {
            next += 1.0 / rate;
            if (next > t)
                nap_until(next);
            else if (t - next > 0.25)
                next = t;
        }
    }
    recover_settle(c, d); /* what was recorded at the step it stopped at */
    recover_finish(c, &r);
    const sim_t *sim = world_sim(d->world);
    log_info("replay ended at step %" PRIu64 " with state hash %016" PRIx64 ": %" PRIu64
             " records, %" PRIu64 " steps%s%s", sim_step_count(sim), sim_hash(sim), r.records,
             r.steps, r.stopped ? "; " : "", r.stopped ? r.why.text : "");
    if (d->tele)
        tele_status(d->tele, d, sc.steps_per_s);
    if (!rc && o->has_until && sim_step_count(sim) < o->until) {
        log_error("%s at step %" PRIu64 ", before --until %" PRIu64 ": nothing saved",
                  sig_stop_requested() ? "interrupted" : "the recording ends", sim_step_count(sim),
                  o->until);
        rc = 1;
    } else if (!rc && o->has_until) {
        rc = save_replayed(d, o->replay);
    } else if (!rc && r.stopped && !sig_stop_requested()) {
        /* The chain ended before its journals did (a journal missing between others, say):
         * what the later ones hold was not re-run, and a script must not take this
         * replay for the recording's. */
        log_error("the replay did not reach the recording's end (said above)");
        rc = 1;
    }
    tele_destroy(d->tele);
    d->tele = NULL;
    if (lock >= 0)
        close(lock);
    if (r.diverged)
        log_error("%" PRIu64 " records were not at the model's step: this is not the run "
                  "recorded", r.diverged);
    return rc ? rc : (r.refused || r.diverged ? 1 : 0);
}

/* check_config reports a valid config (start built it) and its data directory:
 * persist_check, exit status 2 when a daemon could not persist there. */
static int check_config(const physd *d, const options *o)
{
    const sim_t *sim = world_sim(d->world);
    char say[300];
    ph_msg m;
    if (persist_check(d->cfg, o->ignore_config_hash, say, sizeof say, &m)) {
        fprintf(stderr, "physarumd: %s: %s\n", d->cfg->source, m.text);
        return 2;
    }
    printf("%s: valid (%dx%d arena, %u particles after setup, %u scheduled actions; data "
           "directory: %s)\n", d->cfg->source, sim_get_view(sim).w, sim_get_view(sim).h,
           sim_particle_count(sim), d->cfg->nschedule, say);
    return 0;
}

int main(int argc, char **argv)
{
    options o;
    int rc = parse_args(argc, argv, &o);
    if (rc)
        return rc > 0 ? 0 : 2;
    ph_msg m;
    if (sig_start(&m)) { /* before start makes the threads (sig.h) */
        fprintf(stderr, "physarumd: %s\n", m.text);
        return 2;
    }
    physd *d = start(&o, new_instance());
    if (!d)
        return 2;
    if (o.check_only) {
        rc = check_config(d, &o);
    } else if (o.replay) {
        rc = replay(d, &o);
    } else if (!(rc = open_persistence(d, &o))) {
        rc = serve(d);
    }
    physd_destroy(d);
    return rc;
}
