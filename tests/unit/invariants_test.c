/* invariants_test.c - the core's invariants and its less travelled paths: derived state
 * re-derived when a parameter changes it, the random turn, pCD, and a pinned hash. */
#include "tcase.h"
#include "world.h"

#include <inttypes.h>

/* Switching `periodic` off must leave the border ring reading as off-lattice (-1): the
 * fast sensory path takes any value there for a lattice cell. Periodic runs leave the
 * wrapped trail in the ring, and the next step's sensing comes before diffusion. */
static void test_periodic_off_clears_ring(void)
{
    params_t p = params_default();
    p.periodic = true;
    sim_t *s = world_box(32, &p, 3);
    world_blob(s, 2, 16, 120); /* against an edge, so the trail wraps into the ring */
    world_run(s, 40);
    p.periodic = false;
    ph_msg msg;
    CHECK(sim_set_params(s, &p, &msg) == PH_OK);
    sim_view v = sim_get_view(s);
    int positive = 0;
    for (int y = -1; y <= v.h; y++)
        for (int x = -1; x <= v.w; x++)
            if ((x < 0 || y < 0 || x == v.w || y == v.h) && v.trail[sim_view_index(&v, x, y)] >= 0)
                positive++;
    CHECKF(positive == 0, "%d ring cells read as lattice after periodic was switched off",
           positive);
    sim_destroy(s);
}

/* turn_random: with the front sensor empty and both side sensors on equal trail, a
 * particle turns by RA to one side at random (the 2010 paper's rule, MODEL.md): over
 * many seeds, both sides. (The default turns to the larger side, here -RA always.) */
static void test_turn_random_both_ways(void)
{
    params_t p = params_default();
    p.pID = 0, p.SA = 45, p.RA = 45, p.SO = 9;
    p.turn_random = true;
    int left = 0, right = 0, other = 0;
    for (uint64_t seed = 1; seed <= 100; seed++) {
        sim_t *s = world_box(64, &p, seed);
        CHECK(sim_put_particle(s, 20, 20, 0.0, NULL) == PH_OK);
        /* SO 9 at +-45 degrees rounds to (6, +-6); the front sensor is at (29, 20). */
        stim_t a = sim_stim_attract(s, shape_disc(26, 26, 1));
        stim_t b = sim_stim_attract(s, shape_disc(26, 14, 1));
        CHECK(sim_stim_add(s, &a, 10, NULL, NULL) == PH_OK);
        CHECK(sim_stim_add(s, &b, 10, NULL, NULL) == PH_OK);
        sim_stage_project(s);
        sim_stage_sensory(s);
        double deg = sim_heading_to_deg(sim_get_view(s).p[0].heading);
        if (fabs(deg - 45.0) < 1e-6)
            left++;
        else if (fabs(deg - 315.0) < 1e-6)
            right++;
        else
            other++;
        sim_destroy(s);
    }
    CHECKF(other == 0 && left >= 30 && right >= 30, "turns: %d one way, %d the other, %d neither",
           left, right, other);
}

/* occupied copies the occupancy of the lattice (particles are reordered in storage
 * every step, so they are compared as a set of cells). */
static uint8_t *occupied(const sim_t *s)
{
    sim_view v = sim_get_view(s);
    uint8_t *o = calloc((size_t)v.w * v.h, 1);
    for (uint32_t i = 0; i < v.n; i++)
        o[(size_t)v.p[i].y * v.w + v.p[i].x] = 1;
    return o;
}

static uint32_t heading_sum(const sim_t *s)
{
    sim_view v = sim_get_view(s);
    uint32_t sum = 0;
    for (uint32_t i = 0; i < v.n; i++)
        sum += v.p[i].heading;
    return sum;
}

/* pCD 1: every particle takes a new random heading each step and does not move. */
static void test_pcd_changes_direction_in_place(void)
{
    params_t p = params_default();
    p.pCD = 1.0;
    sim_t *s = world_box(64, &p, 5);
    world_blob(s, 32, 32, 200);
    uint8_t *before = occupied(s);
    uint32_t h0 = heading_sum(s);
    world_run(s, 3);
    uint8_t *after = occupied(s);
    sim_view v = sim_get_view(s);
    CHECK(!memcmp(before, after, (size_t)v.w * v.h));
    CHECK(sim_moves_total(s) == 0);
    CHECK(heading_sum(s) != h0);
    free(before), free(after);
    /* And pCD 0: the same blob moves. */
    p.pCD = 0;
    CHECK(sim_set_params(s, &p, NULL) == PH_OK);
    world_run(s, 3);
    CHECK(sim_moves_total(s) > 0);
    sim_destroy(s);
}

/* A short scripted run with its hash written here: any change that reorders random
 * draws or alters an operation fails this test, and must be made on purpose (then
 * update the value, and say why in the commit). */
static void test_pinned_hash(void)
{
    params_t p = params_default();
    p.oscillatory = true;
    sim_t *s = world_box(64, &p, 11);
    world_blob(s, 32, 32, 400);
    stim_t a = sim_stim_attract(s, shape_point(50, 32));
    stim_t l = sim_stim_light(shape_rect(5, 5, 10, 10), 0.5);
    CHECK(sim_stim_add(s, &a, 10, NULL, NULL) == PH_OK);
    CHECK(sim_stim_add(s, &l, 10, NULL, NULL) == PH_OK);
    world_run(s, 150);
    p.periodic = true;
    CHECK(sim_set_params(s, &p, NULL) == PH_OK);
    world_run(s, 50);
    p.periodic = false;
    CHECK(sim_set_params(s, &p, NULL) == PH_OK);
    world_run(s, 50);
    uint64_t h = sim_hash(s);
    const uint64_t pinned = UINT64_C(0xf10dfd44678fc56b);
    CHECKF(h == pinned, "hash %016" PRIx64 ", pinned %016" PRIx64, h, pinned);
    sim_destroy(s);
}

static const tcase cases[] = {
    {"periodic_off_clears_ring", test_periodic_off_clears_ring},
    {"turn_random_both_ways", test_turn_random_both_ways},
    {"pcd_changes_direction_in_place", test_pcd_changes_direction_in_place},
    {"pinned_hash", test_pinned_hash},
    {NULL, NULL},
};

int main(int argc, char **argv)
{
    return tcase_main(cases, argc, argv);
}
