/* tune_test.c - the tuner that chooses whether a step uses the pool (tune.h), fed with
 * made-up step times, and the sim that uses it: whichever way it steps, the bits are those
 * of one thread, and it measures again when the world changes much. */
#include "pool.h"
#include "sim.h"
#include "tcase.h"
#include "tune.h"
#include "world.h"

#include <time.h>

#define MEASURE (2 * TUNE_ROUNDS * (TUNE_BLOCK + 1)) /* steps of one measurement */
#define BLOCK_STEPS (TUNE_BLOCK + 1)

/* A tuner and a made-up clock. */
typedef struct {
    tune_t t;
    uint64_t now;
} bench;

static void bench_init(bench *b)
{
    tune_init(&b->t);
    b->now = 1000;
}

/* step tells the tuner of a step of ns, ending gap ns after the last one ended, run flat
 * out; idle_step, of one that followed a wait. */
static void step(bench *b, uint64_t ns, uint64_t gap)
{
    b->now += gap;
    tune_took(&b->t, ns, b->now, false);
}

static void idle_step(bench *b, uint64_t ns, uint64_t gap)
{
    b->now += gap;
    tune_took(&b->t, ns, b->now, true);
}

/* measure steps b through one measurement, flat out: a step alone takes alone_ns, on the
 * pool pool_ns. Returns whether every step went the way the blocks' turns say. */
static bool measure(bench *b, uint64_t alone_ns, uint64_t pool_ns)
{
    bool in_turn = true;
    for (int i = 0; i < MEASURE; i++) {
        bool pool = tune_pool_next(&b->t, false);
        in_turn &= pool == ((i / BLOCK_STEPS) % 2 == 1);
        step(b, pool ? pool_ns : alone_ns, pool ? pool_ns : alone_ns);
    }
    return in_turn;
}

/* hold steps b through its hold, steps of ns every gap ns; returns how many steps it
 * held, or -1 if a held step went the other way. */
static long hold(bench *b, uint64_t ns, uint64_t gap)
{
    bool way = tune_pool_next(&b->t, false);
    long steps = 0;
    while (b->t.at >= MEASURE) {
        if (tune_pool_next(&b->t, false) != way)
            return -1;
        step(b, ns, gap);
        steps++;
    }
    return steps;
}

static void test_measures_both_ways_then_holds(void)
{
    bench b;
    bench_init(&b);
    CHECK(measure(&b, 100000, 70000)); /* alone, pool, alone, ... in blocks */
    CHECK(b.t.measurements == 1 && b.t.last_ns[0] == 100000 && b.t.last_ns[1] == 70000);
    CHECK(tune_pool_next(&b.t, false) && b.t.hold_ns == TUNE_HOLD_MIN_NS);
    /* The hold is wall time: steps of 70 us every 100 us (the daemon's loop between). */
    long held = hold(&b, 70000, 100000);
    CHECKF(held == (long)(TUNE_HOLD_MIN_NS / 100000), "held %ld steps", held);
    /* Confirmed, the choice holds twice as long; changed, the least time again. */
    CHECK(measure(&b, 100000, 70000));
    CHECK(b.t.measurements == 2 && tune_pool_next(&b.t, false) &&
          b.t.hold_ns == 2 * TUNE_HOLD_MIN_NS);
    CHECK(hold(&b, 70000, 70000) == (long)(2 * TUNE_HOLD_MIN_NS / 70000) + 1);
    CHECK(measure(&b, 50000, 70000)); /* now the caller alone is the faster */
    CHECK(b.t.measurements == 3 && !tune_pool_next(&b.t, false) && b.t.hold_ns == TUNE_HOLD_MIN_NS);
    for (int i = 0; i < 12; i++) {
        hold(&b, 50000, 50000);
        measure(&b, 50000, 70000);
    }
    CHECKF(b.t.hold_ns == TUNE_HOLD_MAX_NS, "hold %llu ns", (unsigned long long)b.t.hold_ns);
}

/* Steps that follow a wait (a daemon at 200 steps/s) do not run flat out: one thread
 * keeps up, and no measurement begins or goes on. */
static void test_idle_steps_stay_alone(void)
{
    bench b;
    bench_init(&b);
    bool alone = true;
    for (int i = 0; i < 1000; i++) {
        alone &= !tune_pool_next(&b.t, true);
        idle_step(&b, 70000, 5000000);
    }
    CHECK(alone && b.t.at == 0 && b.t.measurements == 0);
    /* Flat out: after the quiet millisecond, the measurement begins. */
    int q = (int)((TUNE_QUIET_NS + 69999) / 70000);
    for (int i = 0; i < q + 30; i++)
        step(&b, 70000, 70000);
    CHECK(b.t.at == 30);
    idle_step(&b, 70000, 5000000); /* a wait voids the block under way (the fourth) */
    CHECK(b.t.at == 3 * (TUNE_BLOCK + 1) && b.t.measurements == 0);
    /* The steps of the millisecond after the wait run alone, outside the measurement. */
    int steps = 0;
    for (; steps < MEASURE + 100 && b.t.measurements == 0; steps++)
        step(&b, tune_pool_next(&b.t, false) ? 50000 : 70000, 70000);
    CHECKF(steps == MEASURE - 3 * (TUNE_BLOCK + 1) + q, "measured in %d steps", steps);
    CHECK(b.t.measurements == 1 && tune_pool_next(&b.t, false));
    step(&b, 50000, 60000);
    CHECK(tune_pool_next(&b.t, false)); /* flat out: the pool holds */
    CHECK(!tune_pool_next(&b.t, true)); /* a step after a wait runs alone... */
    idle_step(&b, 50000, 5000000);
    /* ... and so do those that begin within TUNE_QUIET_NS of its end (clients sending one
     * request after another), but the hold goes on: no measurement for each request. */
    int quiet = 0;
    while (!tune_pool_next(&b.t, false) && quiet <= 100) {
        step(&b, 70000, 70000);
        quiet++;
    }
    CHECKF(quiet == q, "%d steps alone", quiet);
    CHECK(b.t.at == MEASURE && b.t.measurements == 1);
}

/* requests steps b for secs of its clock, a step alone taking alone_ns and on the pool
 * pool_ns, with a request (a wait) every 20 ms; the fraction of steps on the pool. */
static double requests(bench *b, uint64_t alone_ns, uint64_t pool_ns, double secs)
{
    uint64_t pool_steps = 0, steps = 0, end = b->now + (uint64_t)(secs * 1e9), next = b->now;
    while (b->now < end) {
        bool idle = b->now >= next;
        if (idle)
            next += 20000000;
        bool pool = tune_pool_next(&b->t, idle);
        uint64_t ns = pool ? pool_ns : alone_ns;
        b->now += ns;
        tune_took(&b->t, ns, b->now, idle);
        pool_steps += pool, steps++;
    }
    return (double)pool_steps / (double)steps;
}

/* A client asking for status 50 times a second, the pool faster: the pool steps all but
 * the steps of the millisecond after each request, and the tuner measures only when its
 * hold ends (it measured at each request before: 6 % of the daemon's steps lost). With
 * slow steps too: a request voids only the block under way, so a measurement of 54 steps
 * of 1 ms still ends between requests 20 ms apart. */
static void test_sporadic_requests_keep_the_pool(void)
{
    static const uint64_t ways[][2] = {{70000, 50000}, {400000, 200000}, {1000000, 500000}};
    for (int k = 0; k < 3; k++) {
        bench b;
        bench_init(&b);
        double share = requests(&b, ways[k][0], ways[k][1], 16.0);
        /* holds of 1, 2, 4 and 8 s: a measurement at each end, and the first */
        CHECKF(b.t.measurements >= 2 && b.t.measurements <= 6, "%u us steps: %llu measurements",
               (unsigned)(ways[k][0] / 1000), (unsigned long long)b.t.measurements);
        CHECKF(share > 0.85, "%u us steps: %.3f of the steps on the pool",
               (unsigned)(ways[k][0] / 1000), share);
    }
}

/* The first choice holds the least time, whichever it is. */
static void test_first_choice_holds_least(void)
{
    bench b;
    bench_init(&b);
    measure(&b, 50000, 70000);
    CHECK(!tune_pool_next(&b.t, false) && b.t.hold_ns == TUNE_HOLD_MIN_NS);
}

/* Slow steps (10^6 particles): a hold lasts at least TUNE_HOLD_RATIO measurements at the
 * measured speeds, up to TUNE_FLOOR_MAX_NS; a stopped process (one step of an hour) does
 * not make it longer. */
static void test_hold_outlasts_the_measurement(void)
{
    bench b;
    bench_init(&b);
    for (int i = 0; i < MEASURE; i++) {
        bool pool = tune_pool_next(&b.t, false);
        uint64_t ns = i == BLOCK_STEPS * 2 ? 3600000000000ull : pool ? 15000000 : 30000000;
        step(&b, ns, ns);
    }
    uint64_t want = (uint64_t)TUNE_HOLD_RATIO * TUNE_ROUNDS * BLOCK_STEPS * (30000000 + 15000000);
    CHECKF(b.t.hold_ns == want, "hold %llu ns, want %llu", (unsigned long long)b.t.hold_ns,
           (unsigned long long)want);
    bench_init(&b);
    measure(&b, 10000000000ull, 9000000000ull); /* 10 s steps */
    CHECK(b.t.hold_ns == TUNE_FLOOR_MAX_NS);
}

static void test_pool_must_be_clearly_faster(void)
{
    bench b;
    bench_init(&b);
    uint64_t alone = 100000, close = (uint64_t)(alone * (1 - TUNE_MARGIN)) + 500;
    measure(&b, alone, close);
    CHECKF(!tune_pool_next(&b.t, false), "the pool chosen at %llu ns against %llu alone",
           (unsigned long long)close, (unsigned long long)alone);
    tune_again(&b.t);
    measure(&b, alone, (uint64_t)(alone * (1 - TUNE_MARGIN)) - 500);
    CHECK(tune_pool_next(&b.t, false));
}

/* Slow blocks (the daemon's I/O thread took the CPU, say), first, middle or last, and
 * each block's first step (the switch between the cores' caches) do not decide: each way
 * keeps its best block. */
static void test_a_slow_block_does_not_decide(void)
{
    for (int slow = 0; slow < TUNE_ROUNDS; slow++) {
        bench b;
        bench_init(&b);
        for (int i = 0; i < MEASURE; i++) {
            bool pool = tune_pool_next(&b.t, false);
            int round = i / (2 * BLOCK_STEPS);
            uint64_t ns = pool ? 80000 : 100000;
            if (i % BLOCK_STEPS == 0)
                ns = 10000000; /* a block's first step */
            if (pool && round == slow)
                ns = 5000000; /* one of the pool's blocks */
            step(&b, ns, ns);
        }
        CHECKF(tune_pool_next(&b.t, false) && b.t.last_ns[1] == 80000 && b.t.last_ns[0] == 100000,
               "slow round %d: pool %d, best %llu alone and %llu pool", slow,
               tune_pool_next(&b.t, false), (unsigned long long)b.t.last_ns[0],
               (unsigned long long)b.t.last_ns[1]);
    }
}

/* tune_soon ends a hold, but not a measurement under way. */
static void test_soon(void)
{
    bench b;
    bench_init(&b);
    for (int i = 0; i < 20; i++)
        step(&b, 1000, 1000);
    tune_soon(&b.t);
    CHECK(b.t.at == 20);
    for (int i = 20; i < MEASURE; i++)
        step(&b, 1000, 1000);
    CHECK(b.t.at == MEASURE && b.t.measurements == 1);
    tune_soon(&b.t);
    CHECK(b.t.at == 0 && b.t.measurements == 1);
}

static uint64_t clock_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000u + (uint64_t)ts.tv_nsec;
}

/* until_measured steps b (its default, on a pool) back to back until its tuner has
 * finished `want` measurements (at most 20 measurements' worth of steps), counting the
 * threads its steps used into used[]; then a (no pool) as many steps, and the two must
 * have the same bits. Within the least hold (1 s), a new measurement is the edit's doing,
 * not the hold's end: then `quick` is set. */
static void until_measured(sim_t *a, sim_t *b, uint64_t want, int used[3], const char *phase,
                           bool *quick)
{
    uint64_t t0 = clock_ns();
    int n = 0;
    while (sim_get_tuning(b).measurements < want && n < 20 * MEASURE) {
        sim_step(b);
        used[sim_step_threads(b)]++;
        n++;
    }
    *quick = clock_ns() - t0 < TUNE_HOLD_MIN_NS;
    CHECKF(sim_get_tuning(b).measurements == want, "%s: %llu measurements after %d steps", phase,
           (unsigned long long)sim_get_tuning(b).measurements, n);
    world_run(a, n);
    CHECKF(sim_hash(a) == sim_hash(b), "%s: the hashes part", phase);
}

/* sim_step in its default, on a pool of 2: the bits of no pool, both ways measured, and a
 * new measurement when the particles are a quarter more or fewer, the scheduler is set
 * or a parameter changes. */
static void test_sim_auto_same_bits(void)
{
    params_t p = params_default();
    p.oscillatory = true;
    p.pID = 0.05;
    ph_msg msg;
    pool_t *two = pool_create(2, &msg);
    CHECKF(two, "%s", msg.text);
    sim_t *a = world_box(128, &p, 5), *b = world_box(128, &p, 5);
    CHECK(sim_split_cells(b) == SIM_SPLIT_AUTO);
    CHECKF(sim_set_pool(b, two, &msg) == PH_OK, "%s", msg.text);
    world_blob(a, 64, 64, 2000), world_blob(b, 64, 64, 2000);
    CHECK(!sim_get_tuning(a).timed && sim_get_tuning(b).timed);
    int used[3] = {0};
    bool quick, all_quick = true;
    until_measured(a, b, 1, used, "first", &quick);
    CHECKF(used[1] >= MEASURE / 2 && used[2] >= MEASURE / 2, "%d steps alone, %d on 2", used[1],
           used[2]);
    sim_tuning t = sim_get_tuning(b);
    CHECK(t.alone_ns > 0 && t.pool_ns > 0);
    world_blob(a, 30, 30, 1500), world_blob(b, 30, 30, 1500); /* 75 % more particles */
    until_measured(a, b, 2, used, "more particles", &quick);
    all_quick &= quick;
    shape_t cut = shape_rect(0, 0, 128, 50);
    uint32_t removed = 0;
    CHECK(sim_remove_particles(a, &cut, &removed, &msg) == PH_OK);
    CHECK(sim_remove_particles(b, &cut, &removed, &msg) == PH_OK);
    CHECKF(removed * 4 > 3500, "removed %u of 3500", removed); /* a quarter fewer */
    until_measured(a, b, 3, used, "fewer particles", &quick);
    all_quick &= quick;
    sim_set_scheduler(b, sim_get_scheduler(b)); /* the schedulers scale differently */
    until_measured(a, b, 4, used, "scheduler", &quick);
    all_quick &= quick;
    CHECK(sim_set_param(a, "SO", 12, &msg) == PH_OK); /* a stage may cost otherwise */
    CHECK(sim_set_param(b, "SO", 12, &msg) == PH_OK);
    until_measured(a, b, 5, used, "parameter", &quick);
    all_quick &= quick;
    /* Each edit was measured again well before a hold could end (on a machine so slow
     * that it was not, this says nothing, and says so). */
    if (!all_quick)
        fprintf(stderr, "  note: steps too slow to tell an edit's measurement from a hold's end\n");
    /* A caller that waits before each step (a rate, a client in lockstep) never gets a
     * measurement done, and never the pool: one thread keeps up. (One that waits now and
     * then does get measured, between its waits: tune.h, and the case above.) */
    sim_set_split_cells(b, SIM_SPLIT_AUTO);
    uint64_t m0 = sim_get_tuning(b).measurements;
    bool alone = true;
    for (int i = 0; i < 4 * MEASURE; i++) {
        sim_note_wait(b);
        sim_step(b);
        alone &= sim_step_threads(b) == 1;
    }
    CHECK(sim_get_tuning(b).measurements == m0 && alone);
    sim_set_split_cells(b, 0);
    world_run(b, 3);
    CHECK(sim_step_threads(b) == 2 && !sim_get_tuning(b).timed);
    sim_set_split_cells(b, (size_t)128 * 128 + 1);
    world_run(b, 3);
    CHECK(sim_step_threads(b) == 1);
    sim_destroy(a), sim_destroy(b);
    pool_destroy(two);
}

int main(int argc, char **argv)
{
    static const tcase cases[] = {
        {"measures_both_ways_then_holds", test_measures_both_ways_then_holds},
        {"first_choice_holds_least", test_first_choice_holds_least},
        {"idle_steps_stay_alone", test_idle_steps_stay_alone},
        {"sporadic_requests_keep_the_pool", test_sporadic_requests_keep_the_pool},
        {"hold_outlasts_the_measurement", test_hold_outlasts_the_measurement},
        {"soon", test_soon},
        {"pool_must_be_clearly_faster", test_pool_must_be_clearly_faster},
        {"a_slow_block_does_not_decide", test_a_slow_block_does_not_decide},
        {"sim_auto_same_bits", test_sim_auto_same_bits},
        {NULL, NULL},
    };
    return tcase_main(cases, argc, argv);
}
