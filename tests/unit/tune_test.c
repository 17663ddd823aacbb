/* tune_test.c - the tuner that chooses whether a step uses the pool (tune.h), fed with
 * made-up step times, and the sim that uses it: whichever way it steps, the bits are those
 * of one thread, and it measures again when the world changes much. */
#include "pool.h"
#include "sim.h"
#include "tcase.h"
#include "tune.h"
#include "world.h"

#define MEASURE (2 * TUNE_ROUNDS * (TUNE_BLOCK + 1)) /* steps of one measurement */

/* feed steps t through one measurement: a step alone takes alone_ns, on the pool pool_ns.
 * Returns how many steps each way it asked for. */
static void measure(tune_t *t, uint64_t alone_ns, uint64_t pool_ns, int asked[2])
{
    asked[0] = asked[1] = 0;
    for (int i = 0; i < MEASURE; i++) {
        bool pool = tune_pool_next(t);
        asked[pool]++;
        tune_took(t, pool ? pool_ns : alone_ns);
    }
}

/* hold steps t through its hold with steps of ns each; returns how many it held, or -1
 * if a held step went the other way. */
static long hold(tune_t *t, uint64_t ns)
{
    bool way = tune_pool_next(t);
    long steps = 0;
    while (t->at >= MEASURE) {
        if (tune_pool_next(t) != way)
            return -1;
        tune_took(t, ns);
        steps++;
    }
    return steps;
}

static void test_measures_both_ways_then_holds(void)
{
    tune_t t;
    tune_init(&t);
    int asked[2];
    measure(&t, 100000, 70000, asked);
    CHECKF(asked[0] == MEASURE / 2 && asked[1] == MEASURE / 2, "asked %d alone, %d pool",
           asked[0], asked[1]);
    CHECK(t.measurements == 1 && t.last_ns[0] == 100000 && t.last_ns[1] == 70000);
    CHECK(tune_pool_next(&t));
    long held = hold(&t, 70000); /* the pool for 1 s of its steps */
    CHECKF(held == (long)(TUNE_HOLD_MIN_NS / 70000) + 1, "held %ld steps", held);
    /* Confirmed, the choice holds twice as long; changed, the least time again. */
    measure(&t, 100000, 70000, asked);
    CHECK(t.measurements == 2 && tune_pool_next(&t) && t.hold_ns == 2 * TUNE_HOLD_MIN_NS);
    CHECK(hold(&t, 70000) == (long)(2 * TUNE_HOLD_MIN_NS / 70000) + 1);
    measure(&t, 50000, 70000, asked); /* now the caller alone is the faster */
    CHECK(t.measurements == 3 && !tune_pool_next(&t) && t.hold_ns == TUNE_HOLD_MIN_NS);
    for (int i = 0; i < 12; i++) {
        hold(&t, 50000);
        measure(&t, 50000, 70000, asked);
    }
    CHECKF(t.hold_ns == TUNE_HOLD_MAX_NS, "hold %llu ns", (unsigned long long)t.hold_ns);
}

/* Slow steps (10^6 particles): a hold is at least TUNE_HOLD_RATIO measurements long, so
 * that the slower way's steps stay a small part of the time. */
static void test_hold_outlasts_the_measurement(void)
{
    tune_t t;
    tune_init(&t);
    int asked[2];
    measure(&t, 30000000, 15000000, asked);
    uint64_t probe = (uint64_t)MEASURE / 2 * (30000000 + 15000000);
    CHECKF(t.hold_ns == TUNE_HOLD_RATIO * probe, "hold %llu ns after a measurement of %llu",
           (unsigned long long)t.hold_ns, (unsigned long long)probe);
}

static void test_pool_must_be_clearly_faster(void)
{
    tune_t t;
    tune_init(&t);
    int asked[2];
    uint64_t alone = 100000, close = (uint64_t)(alone * (1 - TUNE_MARGIN)) + 500;
    measure(&t, alone, close, asked);
    CHECKF(!tune_pool_next(&t), "the pool chosen at %llu ns against %llu alone",
           (unsigned long long)close, (unsigned long long)alone);
    tune_again(&t);
    measure(&t, alone, (uint64_t)(alone * (1 - TUNE_MARGIN)) - 500, asked);
    CHECK(tune_pool_next(&t));
}

/* One slow block (the daemon's I/O thread took the CPU, say) and each block's first step
 * (the switch between the cores' caches) do not decide: each way keeps its best block. */
static void test_a_slow_block_does_not_decide(void)
{
    tune_t t;
    tune_init(&t);
    for (int i = 0; i < MEASURE; i++) {
        bool pool = tune_pool_next(&t);
        uint64_t ns = pool ? 80000 : 100000;
        if (i % (TUNE_BLOCK + 1) == 0)
            ns = 10000000; /* a block's first step */
        if (pool && i < 2 * (TUNE_BLOCK + 1))
            ns = 5000000; /* the pool's whole first block */
        tune_took(&t, ns);
    }
    CHECKF(tune_pool_next(&t) && t.last_ns[1] == 80000 && t.last_ns[0] == 100000,
           "pool %d, best %llu alone and %llu pool", tune_pool_next(&t),
           (unsigned long long)t.last_ns[0], (unsigned long long)t.last_ns[1]);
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
        {"hold_outlasts_the_measurement", test_hold_outlasts_the_measurement},
        {"pool_must_be_clearly_faster", test_pool_must_be_clearly_faster},
        {"a_slow_block_does_not_decide", test_a_slow_block_does_not_decide},
        {"sim_auto_same_bits", test_sim_auto_same_bits},
        {NULL, NULL},
    };
    return tcase_main(cases, argc, argv);
}
