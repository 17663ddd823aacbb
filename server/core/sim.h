/* sim.h - the Jones-Adamatzky particle model: one world, stepped on demand.
 *
 * A sim_t owns its lattice (walls, occupancy, trail), its particles, its stimuli and its
 * random stream. It does no I/O and keeps no globals: the same seed and the same calls at
 * the same steps give bit-identical states (sim_hash proves it).
 *
 * Coordinates: x grows along a row, y across rows (image row 0 is y = 0). A heading of
 * 0 degrees points to +x, 90 degrees to +y.
 */
#ifndef SIM_H
#define SIM_H

#include "arena.h"
#include "cell.h"
#include "params.h"
#include "ph_err.h"
#include "shape.h"
#include "snap.h"
#include "stim.h"

#include <stdbool.h>
#include <stdint.h>

typedef struct sim sim_t;
typedef struct pool pool_t;

/* The motor stage's schedulers (MODEL.md "One scheduler step", README "Threads").
 * SIM_SCHED_SERIAL visits every particle once in one uniformly random order, on one
 * thread. SIM_SCHED_STRIPS cuts the lattice into strips of rows at a random offset each
 * step and moves the particles of every other strip at once, then the rest, each strip
 * in its own uniformly random order: the same bits for any number of threads. */
typedef enum { SIM_SCHED_SERIAL, SIM_SCHED_STRIPS, SIM_SCHED_COUNT } sim_scheduler;

/* sim_scheduler_name gives "serial" or "strips"; sim_scheduler_parse the reverse (false
 * for any other name). */
const char *sim_scheduler_name(sim_scheduler k);
bool sim_scheduler_parse(const char *name, sim_scheduler *out);

/* The cell states of the lattice grid seen through sim_view. */

/* One particle. The heading is a binary angle: a full turn is 2^32, so turning wraps for
 * free and sums of turns are exact (degrees = heading * 360 / 2^32). */
typedef struct {
    float fx, fy;     /* internal position, cells */
    uint32_t heading; /* binary angle */
    uint16_t x, y;    /* the cell it stands on */
} sim_particle;

/* SIM_TRAIL_MAX bounds the trail: diffusion clamps to it, and a snapshot holding more is
 * refused. What feeds a cell in one step: a successful move's depT (at most 1e6, the
 * parameter table's bound; at most one a cell a step, since the mover then occupies it)
 * and each attractant's value (at most 1e6; a daemon holds at most commands.max_stimuli,
 * itself at most 1e6, so at most 1e12 a step). Diffusion's mean of 9 cells times
 * (1 - damping) never raises the field's maximum but by rounding, so after k steps no
 * cell holds more than k * (1e12 + 1e6): 1e30 is 10^18 steps of the worst stacking there
 * is (30,000 years at 10^6 steps/s). With damping d > 0 the field settles below (what
 * feeds a cell) * (1 - d) / d: about 200 at the paper's depT 5 and damping 0.07 beside an
 * attractant of 10. The clamp
 * makes the bound an invariant of the step (with damping 0 rounding could otherwise
 * creep up), and from a field at the bound no step can overflow: projection adds at most
 * 2^31 ids * 1e6 < 3e15, a move 1e6, and the 9-cell sum stays below 1e31, far under
 * FLT_MAX (3.4e38). A trail of FLT_MAX, accepted before, overflowed that sum to inf. */
#define SIM_TRAIL_MAX 1e30f

/* Grids carry a border of SIM_BORDER cells on every side, wide enough that a sensor at
 * the largest offset (SO <= 32) off any lattice cell still reads valid memory. */
#define SIM_BORDER 33

/* A read-only window on the state, valid until the next call that changes the sim.
 * Cell (x, y) of a grid is at index sim_view_index(v, x, y). */
typedef struct {
    int w, h, stride;
    const uint8_t *cell; /* SIM_FREE, SIM_OCCUPIED or SIM_WALL */
    const float *trail;  /* the chemoattractant (flux) field */
    uint32_t n;          /* particle count */
    const sim_particle *p;
    uint64_t step; /* completed steps */
} sim_view;

/* Where initial or added particles go. */
typedef enum {
    SIM_PLACE_ALL,   /* any free cell of the arena */
    SIM_PLACE_START, /* the arena's start region */
    SIM_PLACE_SHAPE, /* free cells inside a shape */
} sim_place_kind;

/* sim_create makes a world on a copy of arena with parameters p (validated) and seed.
 * It has no particles yet. Returns NULL with msg set on failure. */
sim_t *sim_create(const arena_t *arena, const params_t *p, uint64_t seed, ph_msg *msg);

/* sim_destroy frees s; harmless on NULL. */
void sim_destroy(sim_t *s);

/* sim_step runs one scheduler step: project stimuli, motor stage, sensory stage,
 * diffusion. The four stages are public for tests and profiling; sim_step is exactly
 * them in this order followed by the step count increment. */
void sim_step(sim_t *s);
void sim_stage_project(sim_t *s);
void sim_stage_motor(sim_t *s);
void sim_stage_sensory(sim_t *s);
void sim_stage_diffuse(sim_t *s);

/* sim_set_literal_order makes the sensory stage shuffle its order even when the order
 * cannot change the result (see sim_stage_sensory in sim_settle.c); for tests that prove
 * that claim. The random stream then advances differently, so hashes differ. */
void sim_set_literal_order(sim_t *s, bool literal);

/* sim_set_cache_bytes sets the field size above which the stages prefetch (for tests:
 * both variants must give the same bits). */
void sim_set_cache_bytes(sim_t *s, size_t bytes);

/* sim_set_split_cells sets the lattice size (cells) from which the stages use the pool:
 * 0 on any lattice, SIM_SPLIT_AUTO (the default) where the sim's own timings find it
 * faster (tune.h: a short measurement of both ways, again after 1 s to 32 s). Neither
 * changes a bit of the state; only the speed. */
#define SIM_SPLIT_AUTO SIZE_MAX
void sim_set_split_cells(sim_t *s, size_t cells);

/* sim_split_cells is what sim_set_split_cells set (SIM_SPLIT_AUTO by default). */
size_t sim_split_cells(const sim_t *s);

/* sim_step_threads is how many threads s's last step used (before any step: the first
 * one's): its pool's, or 1. */
uint32_t sim_step_threads(const sim_t *s);

/* sim_note_wait tells s that its caller waited since the last step (slept for a rate or
 * for clients, or served requests): the next step is not part of a flat-out run, where
 * one thread keeps up. It runs alone, and so do the steps of the next millisecond, none
 * of them timed for the tuner (tune.h). */
void sim_note_wait(sim_t *s);

/* What the tuner measured: with SIM_SPLIT_AUTO and a pool of two threads or more,
 * `timed` is true, and after the first measurement (`measurements` > 0) the mean step
 * of the fastest block alone and on the pool, in ns. */
typedef struct {
    bool timed;
    uint64_t measurements;
    uint64_t alone_ns, pool_ns;
} sim_tuning;
sim_tuning sim_get_tuning(const sim_t *s);

/* sim_set_scheduler chooses the motor stage's scheduler (part of the state: sim_hash and
 * snapshots cover it). A new sim is SIM_SCHED_SERIAL. */
void sim_set_scheduler(sim_t *s, sim_scheduler k);
sim_scheduler sim_get_scheduler(const sim_t *s);

/* sim_set_pool lends s a worker pool (pool.h) for its stages, or NULL for none; the
 * caller keeps it alive while s uses it. Only the speed changes: every stage gives the
 * same bits with any pool. PH_ENOMEM (and no change) if the per-thread scratch cannot
 * be had. */
ph_err sim_set_pool(sim_t *s, pool_t *pool, ph_msg *msg);

sim_view sim_get_view(const sim_t *s);

static inline size_t sim_view_index(const sim_view *v, int x, int y)
{
    return (size_t)(y + SIM_BORDER) * v->stride + (size_t)(x + SIM_BORDER);
}
uint64_t sim_step_count(const sim_t *s);
uint64_t sim_seed(const sim_t *s);
uint32_t sim_particle_count(const sim_t *s);

/* sim_moves_last returns the successful moves of the last motor stage; sim_moves_total
 * those since creation. */
uint32_t sim_moves_last(const sim_t *s);
uint64_t sim_moves_total(const sim_t *s);

/* sim_trail_mass returns the sum of the trail over the lattice (in double). */
double sim_trail_mass(const sim_t *s);

/* Parameters. sim_set_param validates through the table of params.h; on failure the
 * state is unchanged and msg names the parameter and its allowed range. */
const params_t *sim_params(const sim_t *s);
ph_err sim_set_param(sim_t *s, const char *name, double value, ph_msg *msg);
ph_err sim_set_params(sim_t *s, const params_t *p, ph_msg *msg);

/* sim_place puts n particles on random free cells of the region (shape is used for
 * SIM_PLACE_SHAPE only), each with a random heading. Fails with PH_ENOSPACE, placing
 * nothing, when the region has fewer than n free cells. */
ph_err sim_place(sim_t *s, sim_place_kind where, const shape_t *shape, uint32_t n, ph_msg *msg);

/* sim_add_blob puts n particles on random free cells of a disc centred on (x, y) whose
 * area is about twice n (a loose blob that condenses), widening the disc around walls
 * and neighbours when needed. PH_ENOSPACE, placing nothing, when the arena cannot hold
 * them. */
ph_err sim_add_blob(sim_t *s, double x, double y, uint32_t n, ph_msg *msg);

/* sim_put_particle puts one particle on cell (x, y) with a heading in degrees;
 * PH_ESTATE when the cell is not free. For tests and exact set-ups. */
ph_err sim_put_particle(sim_t *s, int x, int y, double heading_deg, ph_msg *msg);

/* sim_remove_particles removes the particles whose cells lie in shape; *removed (may be
 * NULL) receives their number. */
ph_err sim_remove_particles(sim_t *s, const shape_t *shape, uint32_t *removed, ph_msg *msg);

/* sim_set_walls makes every cell of shape a wall (wall = true) or free. A new wall
 * removes the particles on it (counted in *removed, may be NULL) and its trail. */
ph_err sim_set_walls(sim_t *s, const shape_t *shape, bool wall, uint32_t *removed, ph_msg *msg);

/* Stimuli. The sim owns the store; these validate, apply between steps, and keep the
 * light map in step. max_active: 0 = unlimited. */
ph_err sim_stim_add(sim_t *s, const stim_t *st, uint32_t max_active, uint32_t *id, ph_msg *msg);
ph_err sim_stim_update(sim_t *s, uint32_t id, const stim_t *st, ph_msg *msg);
/* sim_stim_set_max_area: stim_set_max_area on the simulation's store. */
ph_err sim_stim_set_max_area(sim_t *s, uint64_t cells, ph_msg *msg);
ph_err sim_stim_remove(sim_t *s, uint32_t id, ph_msg *msg);
uint32_t sim_stim_clear(sim_t *s, const char *owner);
const stim_store *sim_stimuli(const sim_t *s);
/* sim_stim_set_base: stim_set_base on the simulation's store. */
bool sim_stim_set_base(sim_t *s, uint32_t base);

/* sim_stim_attract / sim_stim_light fill a stimulus description with the defaults
 * (attractant projections from the parameters; light weight 0.5). */
stim_t sim_stim_attract(const sim_t *s, shape_t shape);
stim_t sim_stim_light(shape_t shape, double weight);

/* sim_light_at returns the light weight of cell (x, y) (1 = unlit), as the sensory stage
 * reads it: from the light map, which it first rebuilds if the lights changed since (so
 * it may write to s; the map derives from the stimuli, which sim_hash covers). */
double sim_light_at(sim_t *s, int x, int y);

/* sim_hash returns a 64-bit hash of the complete state: parameters, step, random
 * stream, particles (in storage order), lattice, trail and stimuli. */
uint64_t sim_hash(const sim_t *s);

/* Snapshots (snap.h, msgs/SNAPSHOT.md). sim_save appends the model's sections (PARM,
 * SIMS, ARNA, PART, TRAL, STIM) to b: everything that decides its future, so that
 * sim_load of them gives a model with the same sim_hash that steps on to the same
 * states. Only copies: safe to call between any two steps. */
void sim_save(const sim_t *s, snap_buf *b);

/* sim_load builds a model from a checked snapshot's sections, refusing (PH_EFORMAT,
 * msg naming the section and what is wrong) anything a model could not have held: a
 * particle on a wall or on another's cell, a position off the lattice, a negative or
 * non-finite trail, a parameter out of range, a stimulus the store would refuse; or
 * PH_ENOMEM. *out is the new model on success, else NULL. */
ph_err sim_load(const snap_file *f, sim_t **out, ph_msg *msg);

/* sim_reseed restarts both random streams from seed, as sim_create seeds them: the
 * same state with another seed forks its future. */
void sim_reseed(sim_t *s, uint64_t seed);

/* sim_arena returns the model's arena: its walls (kept in step with wall edits) and its
 * start region. */
const arena_t *sim_arena(const sim_t *s);

/* Conversions between degrees and binary angles. */
uint32_t sim_heading_from_deg(double deg);
double sim_heading_to_deg(uint32_t heading);

#endif
