/* sim_int.h - what the files of the sim module share; sim.h is its interface.
 *
 * The module is one object (sim_t) in five files: sim.c (creation, settings, the step,
 * queries, stimuli, the fingerprint), sim_motor.c (the motor stage under both
 * schedulers, and the strips' regions), sim_settle.c (the sensory stage and diffusion),
 * sim_edit.c (particles and walls placed and removed between steps) and sim_snap.c
 * (snapshots). What they share is here: the struct, its constants, and the few small
 * functions more than one of them calls (inline, so that splitting the file costs no
 * call in a stage's loop). Nothing outside server/core/sim*.c includes it.
 */
#ifndef SIM_INT_H
#define SIM_INT_H

#include "sim.h"

#include "pool.h"
#include "rng.h"
#include "tune.h"

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define DIR_BITS 12
#define DIR_N (1u << DIR_BITS)
#define DIR_SHIFT (32 - DIR_BITS)
#define HALF_TURN 0x80000000u

/* Diffusion sets values below TRAIL_FLOOR to 0 (this also does MODEL.md's clamp of
 * negatives). Far from the collective the damped field decays by orders of magnitude
 * per cell until it reaches subnormal floats, on which every operation costs a hundred
 * times more; 1e-20 is 20 orders of magnitude below a single deposit, so no sensor
 * decision that matters can see the difference. */
#define TRAIL_FLOOR 1e-20f

/* Grids larger than this (bytes of one field; 1024x1024 cells) no longer fit the caches:
 * the stages then prefetch, which costs more instructions than it saves below it. */
#define CACHE_BYTES ((size_t)1 << 22)
/* The strips scheduler (sim_stage_motor): K strips of rows, an even number. */
#define STRIP_ROWS 8    /* the least height of a strip */
#define COLOURS 4       /* strips k and k + COLOURS move at once; K is a multiple */
#define MAX_CHUNKS 256  /* the particle array's most pieces in the parallel sort */
/* A job item of the sort takes LANES chunks: scattering, it moves a particle of each in
 * turn. Consecutive particles mostly go to one strip (the array is in the last step's
 * strip order), so one chunk's places chain each store to the increment before it
 * through memory; four chains run at once (scattering at the paper's scale on one thread:
 * 15 us a step with one chunk, 6.7 with four). */
#define LANES 4
/* What two threads write must not share a cache line: on this project's VMs a line
 * written in turn by both cores costs 200 to 400 ns each time it moves. The per-thread
 * diffusion rows and the sort's per-chunk counts are therefore each cut to whole lines
 * (LINE_WORDS 4-byte words) and allocated on a line: with the rows of two threads in one
 * line, diffusion at the paper's scale took 19 us on two threads against 13.7 on one (10
 * once apart). */
#define LINE_WORDS 16
typedef struct {
    uint32_t k;           /* strips */
    uint32_t *strip_of;   /* per row: its strip this step */
    uint32_t *lo, *count; /* per strip (and the bucket K of particles that stay put) */
    uint32_t *vacated, *moves; /* per strip: deferred vacates, successful moves */
    uint32_t *list;       /* the strips of one colour, in lattice order from row 0 */
    uint32_t *item_of;    /* per entry of list: the pool item that moves it (balance) */
    uint32_t *cnt;        /* per chunk and bucket: particles, then where they go */
    uint32_t cnt_stride;  /* a chunk's counts: K + 1 rounded up to whole lines */
    uint64_t draw_key, strip_key;
    uint32_t chunks, groups; /* chunks of the sort: LANES per group, a group per item */
    uint32_t top; /* where the particles of the strip holding row 0 begin, after a step */
    uint32_t first; /* the group holding top: the pool's item 0 (see group_of) */
    /* This step's regions (plan_regions): region r is the strips [from[r], from[r + 1])
     * in lattice order from the one holding row 0, the particles [at[r], at[r + 1])
     * counted from top round the array, and the rows [row[r], row[r + 1]). */
    uint32_t regions;
    uint32_t from[POOL_MAX_THREADS + 1], at[POOL_MAX_THREADS + 1];
    int row[POOL_MAX_THREADS + 1];
    uint64_t planned_step; /* the step the regions were planned for, with ... */
    uint32_t planned_n, planned_threads; /* ... this many particles and threads */
} strip_plan;

struct sim {
    int w, h, stride;
    size_t ncells;       /* padded cells: stride * (h + 2 * SIM_BORDER) */
    uint8_t *cell;       /* SIM_FREE / SIM_OCCUPIED / SIM_WALL; the border is wall */
    float *trail, *next; /* the field, and the buffer diffusion writes into */
    float *rowsum;       /* diffusion scratch: three rows per pool thread */
    float keep;          /* (1 - damping) / 9: what a free cell keeps of its 3x3 sum */
    float *light;        /* light weight per cell, valid when lit */
    bool lit;
    uint64_t light_version;
    arena_t *arena; /* walls and start region, kept in step with wall edits */
    sim_particle *p;
    uint32_t *order; /* a visiting order; the strips scheduler's buckets, then vacates */
    sim_particle *tmp; /* the strips scheduler sorts p into it */
    uint32_t n, cap;
    rng_t rng;       /* the model's draws: pID, pCD, new headings, placement */
    rng_t order_rng; /* the visiting orders of the stages */
    uint64_t seed, step;
    params_t par;
    /* Derived from par by derive(). */
    uint32_t sa_b, ra_b, pid_thr, pcd_thr;
    float dep;
    float (*stepv)[2]; /* SS * (cos, sin) per direction */
    int8_t (*sens)[2]; /* rounded SO * (cos, sin) per direction (SO <= 32) */
    int32_t *sens_off; /* the same offsets as grid index differences */
    stim_store *stim;
    uint32_t moves_last;
    uint64_t moves_total;
    bool literal_order; /* shuffle the sensory stage even when order cannot matter */
    size_t cache_bytes; /* CACHE_BYTES; tests lower it to run the prefetching variants */
    pool_t *pool;       /* borrowed; NULL runs every stage on the caller */
    size_t split_cells; /* SIM_SPLIT_AUTO, or the lattice size from which the pool is used */
    bool on_pool;       /* whether this step's stages use the pool (choose_pool) */
    tune_t tune;        /* with SIM_SPLIT_AUTO: the timings that choose */
    uint32_t tune_n;    /* the particles when the tuner last began to measure */
    bool waited;        /* sim_note_wait since the last step */
    sim_scheduler sched;
    strip_plan sp; /* the strips scheduler's bookkeeping (see "strips" below) */
};

#define AHEAD 16 /* prefetch distance, in particles (a power of two) */

#define GOLDEN 0x9e3779b97f4a7c15ULL

/* draw_at is particle i's draw of this step: a wyrand step from a key spaced by i. */
static inline uint64_t draw_at(uint64_t key, uint32_t i)
{
    rng_t r = {key + (uint64_t)i * GOLDEN};
    return rng_u64(&r);
}

static inline size_t pidx(const sim_t *s, int x, int y)
{
    return (size_t)(y + SIM_BORDER) * s->stride + (size_t)(x + SIM_BORDER);
}

/* step_pool: the pool this step's stages run on, or NULL (choose_pool, sim.c). */
static inline pool_t *step_pool(const sim_t *s)
{
    return s->on_pool ? s->pool : NULL;
}

/* line_words rounds a count of 4-byte words up to whole cache lines. */
static inline size_t line_words(size_t words)
{
    return (words + LINE_WORDS - 1) / LINE_WORDS * LINE_WORDS;
}

/* rows_stride is one thread's diffusion scratch: three rows, in whole lines. */
static inline size_t rows_stride(const sim_t *s)
{
    return line_words((size_t)3 * s->w);
}

/* regions_fresh: whether the regions were planned for this step's particles (the
 * sensory and diffusion stages run alone in tests, and particles come and go between
 * steps; stale regions would cost only speed, but a count that no longer fits must not
 * be used). */
static inline bool regions_fresh(const sim_t *s)
{
    return s->sched == SIM_SCHED_STRIPS && s->sp.planned_step == s->step &&
           s->sp.planned_n == s->n && s->sp.planned_threads == pool_threads(step_pool(s));
}

/* Across the files (each defined where its comment is). */
void sim_derive_keep(sim_t *s);                            /* sim.c */
void sim_shuffle(sim_t *s);                                /* sim_motor.c */
void sim_refresh_light(sim_t *s);                          /* sim_settle.c */
void sim_set_ring(const sim_t *s, float *t, float v);      /* sim_settle.c */
void sim_settle(sim_t *s);                                 /* sim_settle.c */
ph_err sim_reserve(sim_t *s, uint32_t extra, ph_msg *msg); /* sim_edit.c */

#endif
