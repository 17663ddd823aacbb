/* tune.h - whether the step uses the pool, chosen by timing both ways.
 *
 * A step on the pool and a step on the caller alone give the same bits (unit.threads),
 * so the choice is only one of speed, and which is faster depends on the machine as much
 * as on the world. At the paper's scale two threads were 0.68x of one on one of this
 * project's VMs (a cache line written by the other core cost 4 times a local one) and
 * 1.22x on another; at 10^6 particles they were faster on both. A fixed lattice size
 * from which to use the pool was right on one machine and wrong on the next, so the
 * sim times its own steps instead: a few short blocks of steps each way, taken in turn
 * so that a world that changes meanwhile favours neither, then the faster way (the pool
 * only if clearly faster, since the caller alone leaves a CPU to the daemon's I/O) for a
 * hold time, then again. The hold is wall-clock time, since what changes the answer (the
 * hypervisor moving the vCPUs) happens in it: it starts at TUNE_HOLD_MIN_NS and doubles
 * each time a measurement confirms the choice, up to TUNE_HOLD_MAX_NS. It is also at
 * least TUNE_HOLD_RATIO times what a measurement costs at the measured speeds (up to
 * TUNE_FLOOR_MAX_NS), for slow steps: measuring steps the slower way too, and on the pool
 * it takes the CPU the daemon's I/O thread would have had, so at a fixed 4,096 steps
 * (0.6 s at the paper's scale) it showed in the command round trips' p99.
 *
 * The pool is for throughput: a step that follows a wait (the caller slept for a rate,
 * for its clients in lockstep, or served their requests: sim_note_wait) is not part of a
 * flat-out run, where one thread keeps up. It runs alone, and so do the steps that begin
 * within TUNE_QUIET_NS of its end: while clients send request after request, the other
 * CPUs are left to the I/O. The step after the wait voids the block of a measurement
 * under way (the blocks done are kept, so slow steps between sporadic requests still get
 * measured), the quiet steps are left out of it, and neither ends a hold: a client asking
 * for status 50 times a second must not make the tuner measure 50 times a second (with
 * the pool faster, that cost the daemon 6 % of its steps). A client sending a request
 * every millisecond or so keeps every step alone: the pool's gain is given up for the
 * CPU the I/O needs.
 *
 * The tuner is a plain value (like rng_t) with no clock of its own: the sim passes it
 * each step's duration and the time it ended, so its decisions can be tested with any
 * timings.
 */
#ifndef TUNE_H
#define TUNE_H

#include <stdbool.h>
#include <stdint.h>

#define TUNE_BLOCK 8    /* steps timed in one block; a block's first step is not timed */
#define TUNE_ROUNDS 3   /* blocks each way per measurement */
#define TUNE_HOLD_MIN_NS 1000000000ull    /* the first hold: 1 s */
#define TUNE_HOLD_MAX_NS 32000000000ull   /* the longest: 32 s */
#define TUNE_HOLD_RATIO 50                /* a hold lasts this many measurements' cost... */
#define TUNE_FLOOR_MAX_NS 600000000000ull /* ...up to 10 minutes */
#define TUNE_MARGIN 0.05 /* the pool must be this much faster (a fraction) to be chosen */
#define TUNE_QUIET_NS 1000000ull /* after a step that followed a wait, steps stay alone */

typedef struct {
    uint32_t at;           /* steps into the measurement; 2 * TUNE_ROUNDS * (TUNE_BLOCK + 1): done */
    bool pool;             /* the choice (while holding) */
    uint64_t since_ns;     /* when the choice was made (the clock the sim passes) */
    uint64_t hold_ns;      /* how long it holds */
    uint64_t block_ns;     /* the block being timed, so far */
    uint64_t best_ns[2];   /* the fastest block's mean step each way [alone, pool] */
    uint64_t last_ns[2];   /* the same, of the last finished measurement (0: none yet) */
    uint64_t measurements; /* finished measurements */
    uint64_t last_end_ns;  /* when the last step ended */
    uint64_t quiet_until_ns; /* steps beginning before this run alone (TUNE_QUIET_NS) */
} tune_t;

/* tune_init makes a tuner that starts by measuring. */
void tune_init(tune_t *t);

/* tune_pool_next says whether the next step should use the pool; idle: it follows a wait
 * (then never). */
bool tune_pool_next(const tune_t *t, bool idle);

/* tune_took records that the step tune_pool_next asked for took ns nanoseconds and ended
 * at now_ns (a monotonic clock); idle: it followed a wait (as told to tune_pool_next). */
void tune_took(tune_t *t, uint64_t ns, uint64_t now_ns, bool idle);

/* tune_again measures anew from the next step (the world changed much). */
void tune_again(tune_t *t);

/* tune_soon ends a hold at the next step, but lets a measurement under way go on (the
 * parameters changed: a controller may change them every step). */
void tune_soon(tune_t *t);

#endif
