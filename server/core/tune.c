/* tune.c - the pool-or-alone tuner of tune.h.
 *
 * A measurement is 2 * TUNE_ROUNDS blocks of TUNE_BLOCK + 1 steps, alone and on the pool
 * in turn. A block's first step is not timed: it is the one that moves the state between
 * the cores' caches after a switch, which holding the choice then avoids. Each way keeps
 * its fastest block (a block that an interrupt or the daemon's I/O thread slowed down says
 * less about the way than about the moment).
 */
#include "tune.h"

#define BLOCK_STEPS (TUNE_BLOCK + 1)
#define PROBE_STEPS (2 * TUNE_ROUNDS * BLOCK_STEPS)

void tune_init(tune_t *t)
{
    *t = (tune_t){0};
    t->hold_ns = TUNE_HOLD_MIN_NS;
    tune_again(t);
}

void tune_again(tune_t *t)
{
    t->at = 0;
    t->block_ns = 0;
    t->best_ns[0] = t->best_ns[1] = UINT64_MAX;
}

void tune_soon(tune_t *t)
{
    if (t->at >= PROBE_STEPS)
        tune_again(t);
}

/* The block a measurement's step falls in alternates: alone, pool, alone, ... */
static bool probe_pool(uint32_t at)
{
    return (at / BLOCK_STEPS) % 2 == 1;
}

/* quiet: the next step begins within TUNE_QUIET_NS of a step that followed a wait (the
 * last step's end stands for the next one's start: the caller steps again at once, or
 * else the next step is idle itself). */
static bool quiet(const tune_t *t, bool idle)
{
    return idle || t->last_end_ns < t->quiet_until_ns;
}

bool tune_pool_next(const tune_t *t, bool idle)
{
    if (quiet(t, idle))
        return false;
    return t->at < PROBE_STEPS ? probe_pool(t->at) : t->pool;
}

/* hold_for is how long a choice holds: twice the last if it confirms the last, else the
 * least; and at least TUNE_HOLD_RATIO measurements at the speeds just measured (the
 * blocks' best means, not the raw sum, which a stopped process would make any size). */
static uint64_t hold_for(const tune_t *t, bool confirmed)
{
    uint64_t h = TUNE_HOLD_MIN_NS;
    if (confirmed)
        h = 2 * t->hold_ns < TUNE_HOLD_MAX_NS ? 2 * t->hold_ns : TUNE_HOLD_MAX_NS;
    double cost = (double)TUNE_ROUNDS * BLOCK_STEPS *
                  ((double)t->best_ns[0] + (double)t->best_ns[1]) * TUNE_HOLD_RATIO;
    if (cost > (double)TUNE_FLOOR_MAX_NS)
        cost = (double)TUNE_FLOOR_MAX_NS;
    return cost > (double)h ? (uint64_t)cost : h;
}

/* decide ends a measurement: the pool if its best block beats the caller's by
 * TUNE_MARGIN. */
static void decide(tune_t *t, uint64_t now_ns)
{
    uint64_t alone = t->best_ns[0], pool = t->best_ns[1];
    bool was = t->pool, first = t->measurements == 0;
    t->pool = (double)pool < (double)alone * (1.0 - TUNE_MARGIN);
    t->hold_ns = hold_for(t, !first && t->pool == was);
    t->since_ns = now_ns;
    t->last_ns[0] = alone, t->last_ns[1] = pool;
    t->measurements++;
}

void tune_took(tune_t *t, uint64_t ns, uint64_t now_ns, bool idle)
{
    bool alone = quiet(t, idle); /* as tune_pool_next said: the state is the same */
    t->last_end_ns = now_ns;
    if (idle)
        t->quiet_until_ns = now_ns + TUNE_QUIET_NS;
    if (t->at >= PROBE_STEPS) {
        if (now_ns - t->since_ns >= t->hold_ns)
            tune_again(t);
        return;
    }
    if (idle) { /* the block under way is void: it begins again when the steps run flat out */
        t->at -= t->at % BLOCK_STEPS;
        t->block_ns = 0;
        return;
    }
    if (alone) /* a quiet step ran alone, outside the blocks' turns */
        return;
    uint32_t in_block = t->at % BLOCK_STEPS;
    if (in_block > 0)
        t->block_ns += ns;
    if (in_block == TUNE_BLOCK) {
        uint64_t mean = t->block_ns / TUNE_BLOCK, *best = &t->best_ns[probe_pool(t->at)];
        if (mean < *best)
            *best = mean;
        t->block_ns = 0;
    }
    if (++t->at == PROBE_STEPS)
        decide(t, now_ns);
}
