/* world.h - small helpers shared by the core's tests: worlds and measurements. */
#ifndef WORLD_H
#define WORLD_H

#include "blob.h"
#include "sim.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>

/* world_scheduler puts s on the scheduler PHYSARUM_TEST_SCHEDULER names, if set (ctest
 * runs unit.sim and unit.behaviour under each, and tests/mutants catches its mutants
 * under each); an unknown name aborts. */
static inline void world_scheduler(sim_t *s)
{
    const char *name = getenv("PHYSARUM_TEST_SCHEDULER");
    sim_scheduler k;
    if (!name)
        return;
    if (!sim_scheduler_parse(name, &k)) {
        fprintf(stderr, "PHYSARUM_TEST_SCHEDULER: no scheduler '%s'\n", name);
        abort();
    }
    sim_set_scheduler(s, k);
}

/* world_box makes a side x side empty arena with parameters p and seed (aborts on
 * failure: a test that cannot build its world has nothing to say). */
static inline sim_t *world_box(int side, const params_t *p, uint64_t seed)
{
    ph_msg msg;
    arena_t *a = arena_box(side, side, &msg);
    sim_t *s = a ? sim_create(a, p, seed, &msg) : NULL;
    arena_destroy(a);
    if (!s) {
        fprintf(stderr, "world_box: %s\n", msg.text);
        abort();
    }
    world_scheduler(s);
    return s;
}

/* world_blob adds n particles in a loose disc at (x, y), aborting on failure. */
static inline void world_blob(sim_t *s, double x, double y, uint32_t n)
{
    ph_msg msg;
    if (sim_add_blob(s, x, y, n, &msg) != PH_OK) {
        fprintf(stderr, "world_blob: %s\n", msg.text);
        abort();
    }
}

/* world_stim adds a stimulus (owned by the config), aborting on failure. */
static inline void world_stim(sim_t *s, stim_t st)
{
    ph_msg msg;
    if (sim_stim_add(s, &st, 0, NULL, &msg) != PH_OK) {
        fprintf(stderr, "world_stim: %s\n", msg.text);
        abort();
    }
}

/* world_params sets the parameters, aborting on failure. */
static inline void world_params(sim_t *s, const params_t *p)
{
    ph_msg msg;
    if (sim_set_params(s, p, &msg) != PH_OK) {
        fprintf(stderr, "world_params: %s\n", msg.text);
        abort();
    }
}

static inline void world_run(sim_t *s, int steps)
{
    for (int i = 0; i < steps; i++)
        sim_step(s);
}

/* world_centroid gives the mean particle position. */
static inline void world_centroid(const sim_t *s, double *cx, double *cy)
{
    sim_view v = sim_get_view(s);
    double x = 0, y = 0;
    for (uint32_t i = 0; i < v.n; i++)
        x += v.p[i].x, y += v.p[i].y;
    *cx = v.n ? x / v.n : 0, *cy = v.n ? y / v.n : 0;
}

/* world_largest analyses s with t and returns the blob with most particles (or NULL). */
static inline const blob_desc *world_largest(blob_tracker *t, const sim_t *s)
{
    sim_view v = sim_get_view(s);
    if (blob_analyze(t, &v) != PH_OK)
        return NULL;
    const blob_desc *best = NULL;
    for (uint32_t i = 0; i < blob_count(t); i++)
        if (!best || blob_at(t, i)->count > best->count)
            best = blob_at(t, i);
    return best;
}

#endif
