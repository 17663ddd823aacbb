/* main.c - physarumd's entry point.
 *
 * This first version runs the simulation core on the embedded default world and logs
 * what the collective does (step rate, blobs, their centroids) to stderr once a second.
 * Telemetry (LCM), commands (ZeroMQ + msgpack) and JSON configuration come with the
 * daemon issue; the loop below already has their phases' shape.
 */
#include "blob.h"
#include "sim.h"

#include <errno.h>
#include <inttypes.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#define PHYSARUMD_VERSION "0.1.0"

static volatile sig_atomic_t stop_requested;

static void on_signal(int sig)
{
    (void)sig;
    stop_requested = 1;
}

typedef struct {
    uint64_t seed;
    uint64_t steps; /* 0 = run until signalled */
} options;

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + ts.tv_nsec * 1e-9;
}

static void log_line(const char *level, const char *fmt, ...)
{
    char stamp[32];
    time_t t = time(NULL);
    struct tm tm;
    gmtime_r(&t, &tm);
    strftime(stamp, sizeof stamp, "%Y-%m-%dT%H:%M:%SZ", &tm);
    fprintf(stderr, "%s %s ", stamp, level);
    va_list ap;
    va_start(ap, fmt);
    vfprintf(stderr, fmt, ap);
    va_end(ap);
    fputc('\n', stderr);
}

static void usage(FILE *f)
{
    fprintf(f, "usage: physarumd [--seed N] [--steps N] [--help] [--version]\n"
               "  Runs the Jones-Adamatzky slime mould model on the embedded default world\n"
               "  (3000 particles in a 200x200 arena, oscillatory, pID 0.05) and logs the\n"
               "  collective once a second.\n"
               "  --seed N    random seed (default 1)\n"
               "  --steps N   stop after N steps (default: run until SIGINT/SIGTERM)\n");
}

/* parse_u64 accepts a whole decimal number and nothing else. */
static int parse_u64(const char *flag, const char *text, uint64_t *out)
{
    char *end;
    errno = 0;
    if (!text || !*text || *text == '-') {
        fprintf(stderr, "physarumd: %s needs a non-negative whole number\n", flag);
        return -1;
    }
    unsigned long long v = strtoull(text, &end, 10);
    if (errno || *end) {
        fprintf(stderr, "physarumd: %s: '%s' is not a non-negative whole number\n", flag, text);
        return -1;
    }
    *out = v;
    return 0;
}

static int parse_args(int argc, char **argv, options *o)
{
    o->seed = 1, o->steps = 0;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        if (!strcmp(a, "--help") || !strcmp(a, "-h")) {
            usage(stdout);
            exit(0);
        } else if (!strcmp(a, "--version")) {
            printf("physarumd %s\n", PHYSARUMD_VERSION);
            exit(0);
        } else if (!strcmp(a, "--seed")) {
            if (parse_u64(a, i + 1 < argc ? argv[++i] : NULL, &o->seed))
                return -1;
        } else if (!strcmp(a, "--steps")) {
            if (parse_u64(a, i + 1 < argc ? argv[++i] : NULL, &o->steps))
                return -1;
        } else {
            fprintf(stderr, "physarumd: unknown option '%s' (see --help)\n", a);
            return -1;
        }
    }
    return 0;
}

static sim_t *default_world(uint64_t seed)
{
    ph_msg msg;
    params_t p = params_default();
    p.oscillatory = true;
    arena_t *a = arena_box(200, 200, &msg);
    sim_t *s = a ? sim_create(a, &p, seed, &msg) : NULL;
    arena_destroy(a);
    if (s && sim_add_blob(s, 100, 100, 3000, &msg) != PH_OK) {
        sim_destroy(s);
        s = NULL;
    }
    if (!s)
        log_line("ERROR", "cannot build the default world: %s", msg.text);
    return s;
}

static void log_status(const sim_t *s, blob_tracker *t, double rate)
{
    sim_view v = sim_get_view(s);
    blob_analyze(t, &v);
    char blobs[256] = "";
    size_t used = 0;
    for (uint32_t i = 0; i < blob_count(t) && i < 4 && used < sizeof blobs; i++) {
        const blob_desc *d = blob_at(t, i);
        used += snprintf(blobs + used, sizeof blobs - used, " [id %u n %u at %.1f,%.1f circ %.2f]",
                         d->id, d->count, d->cx, d->cy, d->circularity);
    }
    log_line("INFO", "step %" PRIu64 " %.0f steps/s particles %u blobs %u%s", v.step, rate, v.n,
             blob_count(t), blobs);
}

int main(int argc, char **argv)
{
    options o;
    if (parse_args(argc, argv, &o))
        return 2;
    signal(SIGINT, on_signal);
    signal(SIGTERM, on_signal);
    sim_t *s = default_world(o.seed);
    blob_tracker *t = s ? blob_tracker_create(200, 200, NULL, NULL) : NULL;
    if (!t) {
        sim_destroy(s);
        return 1;
    }
    log_line("INFO", "physarumd %s: default world, seed %" PRIu64, PHYSARUMD_VERSION, o.seed);
    double last = now();
    uint64_t last_step = 0;
    while (!stop_requested && (!o.steps || sim_step_count(s) < o.steps)) {
        sim_step(s);
        double t_now = now();
        if (t_now - last >= 1.0) {
            log_status(s, t, (sim_step_count(s) - last_step) / (t_now - last));
            last = t_now, last_step = sim_step_count(s);
        }
    }
    log_status(s, t, 0);
    log_line("INFO", "stopped at step %" PRIu64 ", state hash %016" PRIx64, sim_step_count(s),
             sim_hash(s));
    blob_tracker_destroy(t);
    sim_destroy(s);
    return 0;
}
