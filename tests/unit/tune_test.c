/* tune_test.c - the tuner that chooses whether a step uses the pool (tune.h), fed with
 * made-up step times, and the sim that uses it: whichever way it steps, the bits are those
 * of one thread, and it measures again when the world changes much. */
#include "pool.h"
#include "sim.h"
#include "tcase.h"
#include "tune.h"
#include "world.h"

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

/* step tells the tuner of a step of ns, ending gap ns after the last one ended. */
static void step(bench *b, uint64_t ns, uint64_t gap)
{
    b->now += gap;
    tune_took(&b->t, ns, b->now);
}

/* measure steps b through one measurement, flat out: a step alone takes alone_ns, on the
 * pool pool_ns. Returns whether every step went the way the blocks' turns say. */
static bool measure(bench *b, uint64_t alone_ns, uint64_t pool_ns)
{
    bool in_turn = true;
    for (int i = 0; i < MEASURE; i++) {
        bool pool = tune_pool_next(&b->t);
        in_turn &= pool == ((i / BLOCK_STEPS) % 2 == 1);
        step(b, pool ? pool_ns : alone_ns, pool ? pool_ns : alone_ns);
    }
    return in_turn;
}

/* hold steps b through its hold, steps of ns every gap ns; returns how many steps it
 * held, or -1 if a held step went the other way. */
static long hold(bench *b, uint64_t ns, uint64_t gap)
{
    bool way = tune_pool_next(&b->t);
    long steps = 0;
    while (b->t.at >= MEASURE) {
        if (tune_pool_next(&b->t) != way)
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
    CHECK(tune_pool_next(&b.t) && b.t.hold_ns == TUNE_HOLD_MIN_NS);
    /* The hold is wall time: steps of 70 us every 5 ms (a daemon at 200 steps/s). */
    long held = hold(&b, 70000, 5000000);
    CHECKF(held == (long)(TUNE_HOLD_MIN_NS / 5000000), "held %ld steps", held);
    /* Confirmed, the choice holds twice as long; changed, the least time again. */
    CHECK(measure(&b, 100000, 70000));
    CHECK(b.t.measurements == 2 && tune_pool_next(&b.t) && b.t.hold_ns == 2 * TUNE_HOLD_MIN_NS);
    CHECK(hold(&b, 70000, 70000) == (long)(2 * TUNE_HOLD_MIN_NS / 70000) + 1);
    CHECK(measure(&b, 50000, 70000)); /* now the caller alone is the faster */
    CHECK(b.t.measurements == 3 && !tune_pool_next(&b.t) && b.t.hold_ns == TUNE_HOLD_MIN_NS);
    for (int i = 0; i < 12; i++) {
        hold(&b, 50000, 50000);
        measure(&b, 50000, 70000);
    }
    CHECKF(b.t.hold_ns == TUNE_HOLD_MAX_NS, "hold %llu ns", (unsigned long long)b.t.hold_ns);
}

/* The first choice holds the least time, whichever it is. */
static void test_first_choice_holds_least(void)
{
    bench b;
    bench_init(&b);
    measure(&b, 50000, 70000);
    CHECK(!tune_pool_next(&b.t) && b.t.hold_ns == TUNE_HOLD_MIN_NS);
}

/* Slow steps (10^6 particles): a hold lasts at least TUNE_HOLD_RATIO measurements at the
 * measured speeds, up to TUNE_FLOOR_MAX_NS; a stopped process (one step of an hour) does
 * not make it longer. */
static void test_hold_outlasts_the_measurement(void)
{
    bench b;
    bench_init(&b);
    for (int i = 0; i < MEASURE; i++) {
        bool pool = tune_pool_next(&b.t);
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
    CHECKF(!tune_pool_next(&b.t), "the pool chosen at %llu ns against %llu alone",
           (unsigned long long)close, (unsigned long long)alone);
    tune_again(&b.t);
    measure(&b, alone, (uint64_t)(alone * (1 - TUNE_MARGIN)) - 500);
    CHECK(tune_pool_next(&b.t));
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
            bool pool = tune_pool_next(&b.t);
            int round = i / (2 * BLOCK_STEPS);
            uint64_t ns = pool ? 80000 : 100000;
            if (i % BLOCK_STEPS == 0)
                ns = 10000000; /* a block's first step */
            if (pool && round == slow)
                ns = 5000000; /* one of the pool's blocks */
            step(&b, ns, ns);
        }
        CHECKF(tune_pool_next(&b.t) && b.t.last_ns[1] == 80000 && b.t.last_ns[0] == 100000,
               "slow round %d: pool %d, best %llu alone and %llu pool", slow,
               tune_pool_next(&b.t), (unsigned long long)b.t.last_ns[0],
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

/* sim_step in its default, on a pool of 2: the bits of no pool at every step, both ways
 * measured, and a new measurement when the particles grow by half. */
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
    for (int i = 0; i < MEASURE + 20; i++) {
        sim_step(a), sim_step(b);
        used[sim_step_threads(b)]++;
        if (sim_hash(a) != sim_hash(b)) {
            CHECKF(false, "step %d: the hashes part", i);
            break;
        }
    }
    CHECKF(used[1] >= MEASURE / 2 && used[2] >= MEASURE / 2, "%d steps alone, %d on 2",
           used[1], used[2]);
    sim_tuning t = sim_get_tuning(b);
    CHECK(t.measurements == 1 && t.alone_ns > 0 && t.pool_ns > 0);
    world_blob(b, 30, 30, 1500); /* 75 % more particles: measured again, not held */
    world_run(b, MEASURE);
    CHECKF(sim_get_tuning(b).measurements == 2, "measurements %llu",
           (unsigned long long)sim_get_tuning(b).measurements);
    shape_t cut = shape_rect(0, 0, 128, 50);
    uint32_t removed = 0;
    CHECK(sim_remove_particles(b, &cut, &removed, &msg) == PH_OK);
    CHECKF(removed * 4 > 3500, "removed %u of 3500", removed); /* a quarter fewer */
    world_run(b, MEASURE);
    CHECK(sim_get_tuning(b).measurements == 3);
    sim_set_scheduler(b, sim_get_scheduler(b)); /* the schedulers scale differently */
    world_run(b, MEASURE);
    CHECK(sim_get_tuning(b).measurements == 4);
    CHECK(sim_set_param(b, "SO", 12, &msg) == PH_OK); /* a stage may cost otherwise */
    world_run(b, MEASURE);
    CHECK(sim_get_tuning(b).measurements == 5);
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
        {"hold_outlasts_the_measurement", test_hold_outlasts_the_measurement},
        {"soon", test_soon},
        {"pool_must_be_clearly_faster", test_pool_must_be_clearly_faster},
        {"a_slow_block_does_not_decide", test_a_slow_block_does_not_decide},
        {"sim_auto_same_bits", test_sim_auto_same_bits},
        {NULL, NULL},
    };
    return tcase_main(cases, argc, argv);
}
