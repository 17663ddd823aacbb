/* core_bench.c - throughput of the simulation core, printed as one JSON object a line.
 *
 * Scenarios (issue 2): (a) paper scale, 9,380 particles on 256x256, SA90 RA45 SO15,
 * oscillatory, pID 0.05; (b) 100,000 on 1024x1024; (c) 1,000,000 on 2048x2048; and blob
 * analysis and frame extraction on their own; and the machine's own limits (a compute
 * loop and STREAM's copy, 1 thread against N). Each step scenario runs both schedulers on
 * one thread, on N (the pool on every step), and on N as the daemon steps (the pool where
 * the step's own timings find it faster, tune.h), window by window in turn, and prints
 * each one's ratio to one thread. Not a test: it asserts nothing, it measures.
 *
 * Usage: core_bench [--quick] [--only NAME] [--threads N] [--scheduler serial|strips
 * [--split]]
 */
#include "analyst.h"
#include "blob.h"
#include "frame.h"
#include "pool.h"
#include "sim.h"

#include <math.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + ts.tv_nsec * 1e-9;
}

/* make_world: n particles in a disc of density 0.5 at the centre of a side x side box. */
static sim_t *make_world(int side, uint32_t n, uint64_t seed)
{
    ph_msg msg;
    arena_t *a = arena_box(side, side, &msg);
    params_t p = params_default();
    p.oscillatory = true;
    p.pID = 0.05;
    sim_t *s = a ? sim_create(a, &p, seed, &msg) : NULL;
    arena_destroy(a);
    shape_t d = shape_disc(side / 2.0, side / 2.0, sqrt(2.0 * n / M_PI) + 1);
    if (!s || sim_place(s, SIM_PLACE_SHAPE, &d, n, &msg) != PH_OK) {
        fprintf(stderr, "core_bench: %s\n", msg.text);
        exit(1);
    }
    return s;
}

/* A configuration: a scheduler on a pool of some threads. */
typedef struct {
    sim_scheduler sched;
    uint32_t threads;
    pool_t *pool;
    int split; /* use the pool on every step (sim_set_split_cells 0), else as the daemon */
    sim_t *s;
    double dt[32];
} config;

static int cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static void print_config(const char *name, int side, uint32_t n, int steps, int reps,
                         config *c, const config *base)
{
    double total = 0, sorted[32] = {0}, bsorted[32] = {0};
    for (int r = 0; r < reps; r++)
        total += c->dt[r], sorted[r] = c->dt[r], bsorted[r] = base->dt[r];
    qsort(sorted, reps, sizeof sorted[0], cmp_double);
    qsort(bsorted, reps, sizeof bsorted[0], cmp_double);
    double best = sorted[0], median = sorted[reps / 2];
    sim_tuning tu = sim_get_tuning(c->s);
    printf("{\"bench\":\"%s\",\"scheduler\":\"%s\",\"threads\":%u,\"pool\":\"%s\","
           "\"last_step_threads\":%u,\"tuned_ns\":[%llu,%llu],\"lattice\":%d,"
           "\"particles\":%u,\"steps\":%d,\"windows\":%d,\"steps_per_s\":%.1f,"
           "\"steps_per_s_median\":%.1f,\"steps_per_s_overall\":%.1f,"
           "\"particle_steps_per_s\":%.4g,\"vs_1_thread_best\":%.3f,"
           "\"vs_1_thread_median\":%.3f,\"same_bits_as_1_thread\":%s,"
           "\"state_hash\":\"%016llx\"}\n",
           name, sim_scheduler_name(c->sched), c->threads,
           c->threads == 1 ? "none" : tu.timed ? "auto" : "every_step", sim_step_threads(c->s),
           (unsigned long long)tu.alone_ns, (unsigned long long)tu.pool_ns,
           side, n, steps, reps, steps / best,
           steps / median, steps * reps / total, (double)n * steps / best, bsorted[0] / best,
           bsorted[reps / 2] / median, sim_hash(c->s) == sim_hash(base->s) ? "true" : "false",
           (unsigned long long)sim_hash(c->s));
    fflush(stdout);
}

/* bench_steps times `reps` windows of `steps` steps for each configuration, taking the
 * configurations in turn window by window, so that the machine's changing speed falls
 * on all of them alike; it reports each one's best and median window, and its ratio to
 * the same scheduler on one thread (whose state must be the same bits). */
static void bench_steps(const char *name, int side, uint32_t n, int warm, int steps, int reps,
                        config *cs, int ncs)
{
    reps = reps < 1 ? 1 : reps > 32 ? 32 : reps;
    for (int k = 0; k < ncs; k++) {
        ph_msg msg;
        cs[k].s = make_world(side, n, 1);
        sim_set_scheduler(cs[k].s, cs[k].sched);
        /* split: the pool on every step, to measure what the threads do; else as the
         * daemon steps, on the pool where the step's timings find it faster (tune.h). */
        if (cs[k].split)
            sim_set_split_cells(cs[k].s, 0);
        if (sim_set_pool(cs[k].s, cs[k].pool, &msg) != PH_OK) {
            fprintf(stderr, "core_bench: %s\n", msg.text);
            exit(1);
        }
        for (int i = 0; i < warm; i++)
            sim_step(cs[k].s);
    }
    for (int r = 0; r < reps; r++)
        for (int k = 0; k < ncs; k++) {
            double t0 = now();
            for (int i = 0; i < steps; i++)
                sim_step(cs[k].s);
            cs[k].dt[r] = now() - t0;
        }
    for (int k = 0; k < ncs; k++) {
        const config *base = &cs[k];
        for (int j = 0; j < ncs; j++)
            if (cs[j].sched == cs[k].sched && cs[j].threads == 1)
                base = &cs[j];
        print_config(name, side, n, steps, reps, &cs[k], base);
    }
    for (int k = 0; k < ncs; k++)
        sim_destroy(cs[k].s);
}

static void bench_analysis(const char *name, int side, uint32_t n, int reps)
{
    sim_t *s = make_world(side, n, 2);
    for (int i = 0; i < 200; i++)
        sim_step(s);
    sim_view v = sim_get_view(s);
    blob_tracker *t = blob_tracker_create(side, side, NULL, NULL);
    double t0 = now();
    for (int i = 0; i < reps; i++)
        blob_analyze(t, &v);
    double blob_dt = (now() - t0) / reps;
    /* On the analysis thread (analyst.h): the stepping thread pays only the copy. The
     * first round is not counted: it maps the copy's memory, which the daemon keeps. */
    analyst_t *a = analyst_create();
    blob_tracker *ta = blob_tracker_create(side, side, NULL, NULL);
    double copy_dt = 0, thread_dt = 0;
    for (int i = 0; i <= reps; i++) {
        t0 = now();
        if (!a || analyst_start(a, ta, &v, NULL) != PH_OK)
            abort();
        double copied = now() - t0, took = 0;
        analyst_finish(a, &took);
        copy_dt += i ? copied : 0, thread_dt += i ? took : 0;
    }
    analyst_destroy(a);
    blob_tracker_destroy(ta);
    frame_spec fs = frame_default_spec();
    uint8_t *buf = malloc((size_t)side * side);
    frame_info fi;
    t0 = now();
    for (int i = 0; i < reps; i++)
        frame_render(&v, &fs, buf, (size_t)side * side, &fi, NULL);
    double frame_dt = (now() - t0) / reps;
    fs.downsample = 4;
    t0 = now();
    for (int i = 0; i < reps; i++)
        frame_render(&v, &fs, buf, (size_t)side * side, &fi, NULL);
    double frame4_dt = (now() - t0) / reps;
    printf("{\"bench\":\"%s\",\"lattice\":%d,\"particles\":%u,\"blobs\":%u,"
           "\"blob_analysis_ms\":%.3f,\"analysis_thread_copy_ms\":%.3f,"
           "\"analysis_thread_ms\":%.3f,\"flux_frame_ms\":%.3f,\"flux_frame_ds4_ms\":%.3f}\n",
           name, side, n, blob_count(t), blob_dt * 1e3, copy_dt / reps * 1e3,
           thread_dt / reps * 1e3, frame_dt * 1e3, frame4_dt * 1e3);
    fflush(stdout);
    free(buf);
    blob_tracker_destroy(t);
    sim_destroy(s);
}

/* ---- the machine's own limits --------------------------------------------------------- */

typedef struct {
    float *a, *b;
    size_t n;
    int reps;
    uint64_t lcg;
} machine_job;

/* copy_job: STREAM's copy kernel over this thread's half of the arrays. */
static void copy_job(void *ctx, uint32_t item, uint32_t thread)
{
    (void)thread;
    machine_job *m = ctx;
    size_t lo = m->n * item / 64, hi = m->n * (item + 1) / 64;
    for (int r = 0; r < m->reps; r++) {
        memcpy(m->b + lo, m->a + lo, (hi - lo) * sizeof(float));
        m->a[lo] += m->b[hi - 1]; /* a dependency, so no pass can be dropped */
    }
}

static volatile uint64_t sink;

/* lcg_job: a chain of dependent multiplies, touching no memory: the cores alone. */
static void lcg_job(void *ctx, uint32_t item, uint32_t thread)
{
    (void)thread;
    machine_job *m = ctx;
    uint64_t x = item + 1;
    for (uint64_t i = 0; i < m->lcg; i++)
        x = x * 6364136223846793005ULL + 1442695040888963407ULL;
    sink = x;
}

/* A cache line's round trip between two threads: each writes its own line, and waits
 * to see the other's answer. What every wait of a step's stages for another thread costs
 * at the least (the pool's hand-over of a job takes two or three). */
typedef struct {
    _Alignas(64) _Atomic long ping;
    _Alignas(64) _Atomic long pong;
    long rounds;
} ping_pong;

static void *pong_main(void *arg)
{
    ping_pong *pp = arg;
    for (long i = 1; i <= pp->rounds; i++) {
        while (atomic_load_explicit(&pp->ping, memory_order_acquire) != i)
            ;
        atomic_store_explicit(&pp->pong, i, memory_order_release);
    }
    return NULL;
}

/* line_round_trip_ns: the median of 5 runs of `rounds` round trips, in ns each (0 when a
 * thread cannot be started). */
static double line_round_trip_ns(long rounds)
{
    double runs[5];
    for (int r = 0; r < 5; r++) {
        static ping_pong pp;
        atomic_store(&pp.ping, 0), atomic_store(&pp.pong, 0), pp.rounds = rounds;
        pthread_t t;
        if (pthread_create(&t, NULL, pong_main, &pp) != 0)
            return 0;
        double t0 = now();
        for (long i = 1; i <= rounds; i++) {
            atomic_store_explicit(&pp.ping, i, memory_order_release);
            while (atomic_load_explicit(&pp.pong, memory_order_acquire) != i)
                ;
        }
        runs[r] = (now() - t0) / (double)rounds * 1e9;
        pthread_join(t, NULL);
    }
    qsort(runs, 5, sizeof runs[0], cmp_double);
    return runs[2];
}

/* bench_machine measures what N threads can get out of this machine against one, in the
 * same run: a compute loop, and STREAM's copy bandwidth (64 MiB per array, far past the
 * caches; and 256 KiB, within them). The step's ratios are to be read against these. */
static void bench_machine(pool_t *pool, int quick)
{
    static const size_t sizes[] = {(size_t)16 << 20, (size_t)64 << 10}; /* floats */
    machine_job m = {0};
    m.lcg = quick ? 2000000 : 20000000;
    double t[2];
    for (int k = 0; k < 2; k++) {
        double t0 = now();
        pool_run(k ? pool : NULL, lcg_job, &m, 64);
        t[k] = now() - t0;
    }
    printf("{\"bench\":\"machine_compute\",\"threads\":%u,\"vs_1_thread\":%.3f}\n",
           pool_threads(pool), t[0] / t[1]);
    printf("{\"bench\":\"machine_line_round_trip\",\"ns\":%.0f}\n",
           line_round_trip_ns(quick ? 20000 : 200000));
    for (int z = 0; z < 2; z++) {
        m.n = sizes[z];
        m.a = calloc(m.n, sizeof(float)), m.b = calloc(m.n, sizeof(float));
        m.reps = (int)((quick ? 2e8 : 2e9) / (m.n * sizeof(float)));
        pool_run(NULL, copy_job, &m, 64); /* first touch */
        double bw[2];
        for (int k = 0; k < 2; k++) {
            double t0 = now();
            pool_run(k ? pool : NULL, copy_job, &m, 64);
            bw[k] = 2.0 * m.n * sizeof(float) * m.reps / (now() - t0) / 1e9;
        }
        printf("{\"bench\":\"machine_copy_%zu_KiB\",\"threads\":%u,\"gb_per_s_1\":%.2f,"
               "\"gb_per_s_n\":%.2f,\"vs_1_thread\":%.3f}\n",
               m.n * sizeof(float) >> 10, pool_threads(pool), bw[0], bw[1], bw[1] / bw[0]);
        fflush(stdout);
        free(m.a), free(m.b);
    }
}

static void usage(void)
{
    fprintf(stderr, "usage: core_bench [--quick] [--only a|b|c|analysis|machine] [--threads N] "
                    "[--scheduler serial|strips [--split]]\n"
                    "  without --scheduler: both schedulers, on 1 thread, on N (default: the\n"
                    "  online CPUs) with the pool on every step, and on N as the daemon steps\n"
                    "  (the pool where the step's own timings find it faster), windows taken in\n"
                    "  turn; with it: that one configuration as the daemon steps, or with\n"
                    "  --split the pool on every step\n");
    exit(2);
}

int main(int argc, char **argv)
{
    int quick = 0, one = 0, split = 0;
    const char *only = NULL;
    uint32_t threads = pool_online_cpus();
    sim_scheduler sched = SIM_SCHED_SERIAL;
    for (int i = 1; i < argc; i++) {
        if (strcmp(argv[i], "--quick") == 0)
            quick = 1;
        else if (strcmp(argv[i], "--split") == 0)
            split = 1;
        else if (strcmp(argv[i], "--only") == 0 && i + 1 < argc)
            only = argv[++i];
        else if (strcmp(argv[i], "--threads") == 0 && i + 1 < argc) {
            char *end;
            long t = strtol(argv[++i], &end, 10);
            if (*end || t < 1 || t > POOL_MAX_THREADS)
                usage();
            threads = (uint32_t)t;
        } else if (strcmp(argv[i], "--scheduler") == 0 && i + 1 < argc) {
            if (!sim_scheduler_parse(argv[++i], &sched))
                usage();
            one = 1;
        } else
            usage();
    }
    ph_msg msg;
    pool_t *pool = pool_create(threads, &msg);
    if (!pool) {
        fprintf(stderr, "core_bench: %s\n", msg.text);
        return 1;
    }
    config cs[6] = {{SIM_SCHED_SERIAL, 1, NULL, 1, NULL, {0}},
                    {SIM_SCHED_SERIAL, threads, pool, 1, NULL, {0}},
                    {SIM_SCHED_SERIAL, threads, pool, 0, NULL, {0}},
                    {SIM_SCHED_STRIPS, 1, NULL, 1, NULL, {0}},
                    {SIM_SCHED_STRIPS, threads, pool, 1, NULL, {0}},
                    {SIM_SCHED_STRIPS, threads, pool, 0, NULL, {0}}};
    int ncs = 6;
    if (one) {
        cs[0] = (config){sched, threads, threads > 1 ? pool : NULL, split, NULL, {0}};
        ncs = 1;
    } else if (threads == 1) {
        cs[1] = cs[3], ncs = 2;
    }
    int k = quick ? 10 : 1;
    if (!only || !strcmp(only, "machine"))
        bench_machine(pool, quick);
    if (!only || !strcmp(only, "a"))
        bench_steps("a_paper_9380_256", 256, 9380, 500, 1000 / k, 15, cs, ncs);
    if (!only || !strcmp(only, "b"))
        bench_steps("b_100k_1024", 1024, 100000, 50, 100 / k, 5, cs, ncs);
    if (!only || !strcmp(only, "c"))
        bench_steps("c_1M_2048", 2048, 1000000, 5, 20 / k < 2 ? 2 : 20 / k, 5, cs, ncs);
    if (!only || !strcmp(only, "analysis")) {
        bench_analysis("analysis_paper_256", 256, 9380, 200 / k);
        bench_analysis("analysis_1M_2048", 2048, 1000000, 10 / k < 2 ? 2 : 10 / k);
    }
    pool_destroy(pool);
    return 0;
}
