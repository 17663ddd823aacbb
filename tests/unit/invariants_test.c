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

/* The fast sensory pass with light (per-sample weights read from the light map) must
 * decide as the slow path does (sample(), which the literal order forces): the same
 * particles, bit for bit, after one sensory stage on identical states. */
static void test_lit_fast_path_matches_slow(void)
{
    params_t p = params_default();
    p.oscillatory = true;
    sim_t *s1 = world_box(96, &p, 9), *s2 = world_box(96, &p, 9);
    sim_t *both[2] = {s1, s2};
    for (int i = 0; i < 2; i++) {
        world_blob(both[i], 48, 48, 1500);
        stim_t l = sim_stim_light(shape_rect(30, 30, 20, 40), 0.3);
        CHECK(sim_stim_add(both[i], &l, 10, NULL, NULL) == PH_OK);
        world_run(both[i], 30);
    }
    sim_set_literal_order(s2, true);
    sim_stage_sensory(s1);
    sim_stage_sensory(s2);
    sim_view v1 = sim_get_view(s1), v2 = sim_get_view(s2);
    CHECK(v1.n == v2.n && memcmp(v1.p, v2.p, v1.n * sizeof *v1.p) == 0);
    sim_destroy(s1);
    sim_destroy(s2);
}

/* The prefetching variants of the motor and sensory stages, which run on grids past the
 * caches, must give the same bits as the plain ones. */
static void test_prefetch_variants_same_bits(void)
{
    for (int lit = 0; lit < 2; lit++) {
        params_t p = params_default();
        p.oscillatory = lit;
        uint64_t h[2];
        for (int far = 0; far < 2; far++) {
            sim_t *s = world_box(128, &p, 4);
            if (far)
                sim_set_cache_bytes(s, 0);
            world_blob(s, 64, 64, 2500);
            stim_t l = sim_stim_light(shape_disc(50, 64, 12), 0.4);
            if (lit)
                CHECK(sim_stim_add(s, &l, 10, NULL, NULL) == PH_OK);
            world_run(s, 60);
            h[far] = sim_hash(s);
            sim_destroy(s);
        }
        CHECKF(h[0] == h[1], "lit %d: plain %016" PRIx64 ", prefetching %016" PRIx64, lit, h[0],
               h[1]);
    }
}

/* Periodic sensing: a sensor past the right edge reads the left edge's trail. With
 * fixed boundaries the same sensor is off the lattice, and the particle turns +RA. */
static void test_periodic_sensing_wraps(void)
{
    for (int periodic = 0; periodic < 2; periodic++) {
        params_t p = params_default();
        p.pID = 0, p.SA = 45, p.RA = 45, p.SO = 9;
        p.periodic = periodic;
        sim_t *s = world_box(64, &p, 2);
        CHECK(sim_put_particle(s, 58, 20, 0.0, NULL) == PH_OK);
        stim_t a = sim_stim_attract(s, shape_disc(3, 20, 1)); /* 58 + 9 = 67 = 3 mod 64 */
        CHECK(sim_stim_add(s, &a, 10, NULL, NULL) == PH_OK);
        sim_stage_project(s);
        sim_stage_sensory(s);
        double deg = sim_heading_to_deg(sim_get_view(s).p[0].heading);
        if (periodic)
            CHECKF(fabs(deg) < 1e-6, "periodic: heading %g, want 0 (the front sees the trail)", deg);
        else
            CHECKF(fabs(deg - 45.0) < 1e-6, "fixed: heading %g, want +RA", deg);
        sim_destroy(s);
    }
}

/* Periodic diffusion over many steps loses only the damping: what crosses an edge comes
 * back on the other side. With fixed boundaries the same field also leaks at the edge. */
static void test_periodic_diffusion_conserves(void)
{
    double ratio[2];
    for (int periodic = 0; periodic < 2; periodic++) {
        params_t p = params_default();
        p.periodic = periodic;
        sim_t *s = world_box(48, &p, 6);
        world_blob(s, 1, 24, 150); /* across the left edge, when periodic */
        world_run(s, 100);
        double worst = 1.0;
        for (int k = 0; k < 50; k++) { /* diffusion alone, step after step */
            double before = sim_trail_mass(s);
            sim_stage_diffuse(s);
            double r = sim_trail_mass(s) / before / (1.0 - p.damping);
            if (fabs(r - 1.0) > fabs(worst - 1.0))
                worst = r;
        }
        ratio[periodic] = worst;
        sim_destroy(s);
    }
    CHECKF(fabs(ratio[1] - 1.0) < 1e-4, "periodic diffusion kept %.6f of 1 - damping", ratio[1]);
    CHECKF(ratio[0] < 0.999, "fixed diffusion kept %.6f: no leak at the edge?", ratio[0]);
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
    {"lit_fast_path_matches_slow", test_lit_fast_path_matches_slow},
    {"prefetch_variants_same_bits", test_prefetch_variants_same_bits},
    {"periodic_sensing_wraps", test_periodic_sensing_wraps},
    {"periodic_diffusion_conserves", test_periodic_diffusion_conserves},
    {"pinned_hash", test_pinned_hash},
    {NULL, NULL},
};

int main(int argc, char **argv)
{
    return tcase_main(cases, argc, argv);
}
