/* sim_test.c - invariants of the scheduler step, determinism, and the validation of
 * parameters, stimuli and population edits. */
#include "tcase.h"
#include "world.h"

#include <stdlib.h>
#include <string.h>

static params_t osc_params(double pid)
{
    params_t p = params_default();
    p.oscillatory = true;
    p.pID = pid;
    return p;
}

/* occupancy_consistent: every particle on its own occupied cell, no cell twice, and
 * the number of occupied cells equal to the particle count. */
static bool occupancy_consistent(const sim_t *s)
{
    sim_view v = sim_get_view(s);
    uint8_t *seen = calloc((size_t)v.stride * (v.h + 2 * SIM_BORDER), 1);
    bool ok = true;
    for (uint32_t i = 0; i < v.n && ok; i++) {
        size_t c = sim_view_index(&v, v.p[i].x, v.p[i].y);
        ok = v.cell[c] == SIM_OCCUPIED && !seen[c];
        seen[c] = 1;
    }
    uint32_t occupied = 0;
    for (size_t c = 0; c < (size_t)v.stride * (v.h + 2 * SIM_BORDER); c++)
        occupied += v.cell[c] == SIM_OCCUPIED;
    free(seen);
    return ok && occupied == v.n;
}

static void test_occupancy_invariant(void)
{
    for (int osc = 0; osc <= 1; osc++) {
        params_t p = osc ? osc_params(0.01) : params_default();
        sim_t *s = world_box(96, &p, 7 + osc);
        world_blob(s, 48, 48, 1500);
        world_blob(s, 6, 6, 40); /* against the corner: reflections and walls */
        uint32_t n = sim_particle_count(s);
        bool ok = true;
        for (int i = 0; i < 400 && ok; i++) {
            sim_step(s);
            ok = occupancy_consistent(s) && sim_particle_count(s) == n;
        }
        CHECKF(ok, "oscillatory=%d", osc);
        sim_destroy(s);
    }
}

static void test_deposit_equals_moves(void)
{
    params_t p = osc_params(0.05);
    p.damping = 0.0; /* diffusion then conserves mass exactly (up to float rounding) */
    sim_t *s = world_box(128, &p, 3);
    world_blob(s, 64, 64, 800);
    world_run(s, 20);
    for (int i = 0; i < 20; i++) {
        double before = sim_trail_mass(s);
        sim_step(s);
        double gained = sim_trail_mass(s) - before;
        double expect = p.depT * sim_moves_last(s);
        CHECKF(fabs(gained - expect) <= 1e-4 * (before + expect) + 1e-3,
               "gained %.4f, depT x moves = %.4f", gained, expect);
        CHECK(sim_moves_last(s) > 0);
    }
    sim_destroy(s);
}

static void test_diffusion_keeps_one_minus_damping(void)
{
    params_t p = params_default();
    sim_t *s = world_box(64, &p, 1);
    stim_t a = sim_stim_attract(s, shape_disc(32, 32, 3));
    a.value = 100;
    a.expires = 1; /* projects once, then goes */
    ph_msg msg;
    CHECK(sim_stim_add(s, &a, 0, NULL, &msg) == PH_OK);
    sim_stage_project(s);
    for (int i = 0; i < 10; i++) {
        double before = sim_trail_mass(s);
        sim_stage_diffuse(s);
        double after = sim_trail_mass(s);
        CHECKF(fabs(after / before - (1.0 - p.damping)) < 1e-5, "ratio %.7f", after / before);
    }
    sim_destroy(s);
}

static void test_walls_absorb_and_hold_zero(void)
{
    params_t p = params_default();
    sim_t *s = world_box(64, &p, 1);
    shape_t wall = shape_rect(34, 20, 2, 24);
    CHECK(sim_set_walls(s, &wall, true, NULL, NULL) == PH_OK);
    stim_t a = sim_stim_attract(s, shape_disc(32, 32, 2));
    CHECK(sim_stim_add(s, &a, 0, NULL, NULL) == PH_OK);
    world_run(s, 50);
    sim_view v = sim_get_view(s);
    for (int y = 20; y < 44; y++)
        CHECK(v.trail[sim_view_index(&v, 34, y)] == 0.0f);
    CHECK(v.trail[sim_view_index(&v, 33, 32)] > 0.0f); /* next to the wall, it spread */
    sim_destroy(s);
}

static void test_blocked_oscillatory_keeps_heading(void)
{
    for (int osc = 1; osc >= 0; osc--) {
        params_t p = osc ? osc_params(0.0) : params_default();
        int kept = 0;
        for (uint64_t seed = 1; seed <= 20; seed++) {
            sim_t *s = world_box(32, &p, seed);
            shape_t wall = shape_rect(12, 10, 1, 1);
            sim_set_walls(s, &wall, true, NULL, NULL);
            CHECK(sim_put_particle(s, 10, 10, 0.0, NULL) == PH_OK); /* pushes into B */
            CHECK(sim_put_particle(s, 11, 10, 0.0, NULL) == PH_OK); /* B: into the wall */
            sim_stage_motor(s);
            sim_view v = sim_get_view(s);
            const sim_particle *a = v.p[0].x == 10 ? &v.p[0] : &v.p[1];
            CHECK(a->x == 10 && a->y == 10);
            if (a->heading == sim_heading_from_deg(0.0)) {
                kept++;
                if (osc)
                    CHECKF(a->fx > 10.9f, "advanced internal position kept, fx %.3f", a->fx);
            }
            sim_destroy(s);
        }
        if (osc)
            CHECKF(kept == 20, "oscillatory: %d of 20 kept their heading", kept);
        else
            CHECKF(kept == 0, "non-oscillatory: %d of 20 kept their heading", kept);
    }
}

static uint64_t scripted_run(uint64_t seed, int steps, uint64_t *hashes)
{
    params_t p = osc_params(0.02);
    sim_t *s = world_box(128, &p, seed);
    world_blob(s, 64, 64, 1200);
    for (int i = 0; i < steps; i++) {
        if (i == 10) {
            stim_t l = sim_stim_light(shape_rect(40, 40, 20, 50), 0.4);
            sim_stim_add(s, &l, 0, NULL, NULL);
        }
        if (i == 20) {
            stim_t a = sim_stim_attract(s, shape_point(90, 64));
            sim_stim_add(s, &a, 0, NULL, NULL);
            sim_set_param(s, "pID", 0.01, NULL);
        }
        sim_step(s);
        if (hashes)
            hashes[i] = sim_hash(s);
    }
    uint64_t h = sim_hash(s);
    sim_destroy(s);
    return h;
}

static void test_determinism_by_hash(void)
{
    uint64_t a[60], b[60];
    scripted_run(42, 60, a);
    scripted_run(42, 60, b);
    int equal = 0;
    for (int i = 0; i < 60; i++)
        equal += a[i] == b[i];
    CHECKF(equal == 60, "%d of 60 steps hashed equal", equal);
    CHECK(scripted_run(43, 60, NULL) != a[59]);
    for (int i = 1; i < 60; i++)
        CHECK(a[i] != a[i - 1]);
}

static void test_sensory_order_cannot_matter(void)
{
    params_t p = osc_params(0.05);
    sim_t *s1 = world_box(96, &p, 5), *s2 = world_box(96, &p, 5);
    world_blob(s1, 48, 48, 1500);
    world_blob(s2, 48, 48, 1500);
    world_run(s1, 30);
    world_run(s2, 30);
    sim_set_literal_order(s2, true);
    sim_stage_sensory(s1);
    sim_stage_sensory(s2); /* shuffled order this time */
    sim_view v1 = sim_get_view(s1), v2 = sim_get_view(s2);
    CHECK(v1.n == v2.n && memcmp(v1.p, v2.p, v1.n * sizeof *v1.p) == 0);
    sim_destroy(s1);
    sim_destroy(s2);
}

static void test_parameter_validation(void)
{
    params_t p = params_default();
    sim_t *s = world_box(32, &p, 1);
    world_blob(s, 16, 16, 50);
    uint64_t h = sim_hash(s);
    ph_msg msg;
    CHECK(sim_set_param(s, "SA", 200, &msg) == PH_ERANGE);
    CHECK(strstr(msg.text, "SA") && strstr(msg.text, "[0, 180]"));
    CHECK(sim_set_param(s, "pID", NAN, &msg) == PH_ERANGE && strstr(msg.text, "pID"));
    CHECK(sim_set_param(s, "damping", INFINITY, &msg) == PH_ERANGE);
    CHECK(sim_set_param(s, "SS", 0, &msg) == PH_ERANGE && strstr(msg.text, "(0, 1]"));
    CHECK(sim_set_param(s, "oscillatory", 0.5, &msg) == PH_ETYPE);
    CHECK(sim_set_param(s, "sa", 90, &msg) == PH_EUNKNOWN && strstr(msg.text, "'sa'"));
    CHECK(sim_hash(s) == h);
    CHECK(sim_set_param(s, "oscillatory", 1, &msg) == PH_OK && sim_params(s)->oscillatory);
    CHECK(sim_set_param(s, "SO", 9, &msg) == PH_OK && sim_params(s)->SO == 9);
    CHECK(sim_hash(s) != h);
    params_t d = params_default();
    CHECK(d.SA == 90 && d.RA == 45 && d.SO == 15 && d.SS == 1 && d.depT == 5);
    CHECK(d.damping == 0.07 && d.pID == 0.05 && d.pCD == 0 && !d.oscillatory);
    sim_destroy(s);
}

static void test_stimulus_validation(void)
{
    params_t p = params_default();
    sim_t *s = world_box(64, &p, 1);
    uint64_t h = sim_hash(s);
    ph_msg msg;
    stim_t l = sim_stim_light(shape_rect(0, 0, 10, 10), 1.5);
    CHECK(sim_stim_add(s, &l, 0, NULL, &msg) == PH_ERANGE && strstr(msg.text, "weight"));
    l.weight = 0;
    CHECK(sim_stim_add(s, &l, 0, NULL, &msg) == PH_ERANGE);
    l = sim_stim_light(shape_disc(NAN, 3, 4), 0.5);
    CHECK(sim_stim_add(s, &l, 0, NULL, &msg) == PH_ERANGE && strstr(msg.text, "position"));
    l = sim_stim_light(shape_rect(0, 0, -3, 10), 0.5);
    CHECK(sim_stim_add(s, &l, 0, NULL, &msg) == PH_ERANGE && strstr(msg.text, "size"));
    l.shape.kind = SHAPE_POLYGON;
    l.shape.nverts = 2;
    CHECK(sim_stim_add(s, &l, 0, NULL, &msg) == PH_ERANGE && strstr(msg.text, "vertices"));
    stim_t a = sim_stim_attract(s, shape_rect(3, 3, 4, 4));
    CHECK(sim_stim_add(s, &a, 0, NULL, &msg) == PH_EINVAL && strstr(msg.text, "point or disc"));
    a = sim_stim_attract(s, shape_point(10, 10));
    a.value = -1;
    CHECK(sim_stim_add(s, &a, 0, NULL, &msg) == PH_ERANGE && strstr(msg.text, "value"));
    a.value = 10;
    a.shape.x = 1e9;
    CHECK(sim_stim_add(s, &a, 0, NULL, &msg) == PH_ERANGE);
    CHECK(sim_stim_remove(s, 99, &msg) == PH_ENOTFOUND && strstr(msg.text, "99"));
    CHECK(stim_count(sim_stimuli(s)) == 0 && sim_hash(s) == h);
    a.shape.x = 10;
    uint32_t id1 = 0, id2 = 0;
    CHECK(sim_stim_add(s, &a, 1, &id1, &msg) == PH_OK && id1 == 1);
    CHECK(sim_stim_add(s, &a, 1, &id2, &msg) == PH_ELIMIT);
    CHECK(sim_stim_add(s, &a, 0, &id2, &msg) == PH_OK && id2 == 2);
    l = sim_stim_light(shape_disc(5, 5, 3), 0.5);
    CHECK(sim_stim_update(s, id1, &l, &msg) == PH_EINVAL); /* kind cannot change */
    a.shape = shape_disc(40, 40, 3);
    CHECK(sim_stim_update(s, id1, &a, &msg) == PH_OK);
    CHECK(stim_find(sim_stimuli(s), id1)->shape.x == 40);
    CHECK(sim_stim_remove(s, id1, &msg) == PH_OK && stim_count(sim_stimuli(s)) == 1);
    sim_destroy(s);
}

static void test_attractant_capacity_and_expiry(void)
{
    params_t p = params_default();
    sim_t *s = world_box(64, &p, 1);
    CHECK(sim_put_particle(s, 20, 20, 0, NULL) == PH_OK);
    stim_t a = sim_stim_attract(s, shape_point(20, 20));
    a.capacity = 10; /* covered projects 2.5 a step: exhausted after 4 covered steps */
    uint32_t id;
    CHECK(sim_stim_add(s, &a, 0, &id, NULL) == PH_OK);
    sim_stage_project(s);
    CHECK(stim_find(sim_stimuli(s), id)->is_covered);
    CHECK(fabs(stim_find(sim_stimuli(s), id)->remaining - 7.5) < 1e-9);
    sim_stage_project(s);
    sim_stage_project(s);
    sim_stage_project(s);
    CHECK(stim_find(sim_stimuli(s), id) == NULL);
    stim_t b = sim_stim_attract(s, shape_point(40, 40));
    b.expires = 3;
    CHECK(sim_stim_add(s, &b, 0, &id, NULL) == PH_OK);
    world_run(s, 3);
    CHECK(stim_find(sim_stimuli(s), id) != NULL);
    sim_step(s);
    CHECK(stim_find(sim_stimuli(s), id) == NULL);
    sim_destroy(s);
}

static void test_light_weights_samples(void)
{
    params_t p = params_default();
    sim_t *s = world_box(64, &p, 1);
    stim_t l1 = sim_stim_light(shape_rect(10, 10, 10, 10), 0.5);
    stim_t l2 = sim_stim_light(shape_disc(15, 15, 2), 0.5);
    sim_stim_add(s, &l1, 0, NULL, NULL);
    sim_stim_add(s, &l2, 0, NULL, NULL);
    CHECK(sim_light_at(s, 12, 12) == 0.5);
    CHECK(sim_light_at(s, 15, 15) == 0.25);
    CHECK(sim_light_at(s, 25, 25) == 1.0);
    sim_stim_clear(s, NULL);
    CHECK(sim_light_at(s, 12, 12) == 1.0);
    sim_destroy(s);
}

static void test_placement(void)
{
    params_t p = params_default();
    sim_t *s = world_box(32, &p, 1);
    ph_msg msg;
    CHECK(sim_place(s, SIM_PLACE_ALL, NULL, 32 * 32 + 1, &msg) == PH_ENOSPACE);
    CHECK(strstr(msg.text, "1025") && sim_particle_count(s) == 0);
    CHECK(sim_add_blob(s, 16, 16, 2000, &msg) == PH_ENOSPACE && sim_particle_count(s) == 0);
    CHECK(sim_add_blob(s, 99, 16, 10, &msg) == PH_ERANGE);
    shape_t d = shape_disc(16, 16, 5);
    CHECK(sim_place(s, SIM_PLACE_SHAPE, &d, 60, &msg) == PH_OK && sim_particle_count(s) == 60);
    sim_view v = sim_get_view(s);
    for (uint32_t i = 0; i < v.n; i++)
        CHECK(shape_contains(&d, v.p[i].x, v.p[i].y));
    CHECK(sim_place(s, SIM_PLACE_START, NULL, 1, &msg) == PH_ENOSPACE); /* no start region */
    uint32_t removed = 0;
    shape_t half = shape_rect(0, 0, 16, 32);
    CHECK(sim_remove_particles(s, &half, &removed, &msg) == PH_OK && removed > 0);
    CHECK(sim_particle_count(s) == 60 - removed && occupancy_consistent(s));
    shape_t wall = shape_rect(16, 0, 4, 32);
    CHECK(sim_set_walls(s, &wall, true, &removed, &msg) == PH_OK && removed > 0);
    CHECK(occupancy_consistent(s));
    CHECK(sim_set_walls(s, &wall, false, NULL, &msg) == PH_OK);
    CHECK(sim_place(s, SIM_PLACE_ALL, NULL, 32 * 32 - sim_particle_count(s), &msg) == PH_OK);
    sim_destroy(s);
}

static void test_start_region_from_image(void)
{
    image_t img = {40, 30, calloc(40 * 30, 1)};
    for (int i = 0; i < 40 * 30; i++)
        img.px[i] = 255;
    for (int y = 10; y < 20; y++)
        for (int x = 5; x < 15; x++)
            img.px[y * 40 + x] = 128; /* start region */
    for (int y = 0; y < 30; y++)
        img.px[y * 40 + 30] = 0; /* a wall column */
    ph_msg msg;
    arena_t *a = arena_from_image(&img, &msg);
    CHECK(a && arena_count(a, ARENA_START) == 100 && arena_count(a, ARENA_WALL) == 30);
    params_t p = params_default();
    sim_t *s = sim_create(a, &p, 9, &msg);
    CHECK(sim_place(s, SIM_PLACE_START, NULL, 101, &msg) == PH_ENOSPACE);
    CHECK(sim_place(s, SIM_PLACE_START, NULL, 100, &msg) == PH_OK);
    sim_view v = sim_get_view(s);
    for (uint32_t i = 0; i < v.n; i++)
        CHECK(v.p[i].x >= 5 && v.p[i].x < 15 && v.p[i].y >= 10 && v.p[i].y < 20);
    sim_destroy(s);
    arena_destroy(a);
    image_free(&img);
}

static void test_periodic_wraps(void)
{
    params_t p = params_default();
    p.periodic = true;
    sim_t *s = world_box(16, &p, 1);
    CHECK(sim_put_particle(s, 15, 8, 0.0, NULL) == PH_OK);
    sim_stage_motor(s);
    sim_view v = sim_get_view(s);
    CHECK(v.p[0].x == 0 && v.p[0].y == 8);
    sim_destroy(s);
    p.periodic = false;
    s = world_box(16, &p, 1);
    CHECK(sim_put_particle(s, 15, 8, 0.0, NULL) == PH_OK);
    sim_stage_motor(s);
    v = sim_get_view(s);
    CHECK(v.p[0].x == 15); /* reflected, not wrapped */
    CHECK(fabs(sim_heading_to_deg(v.p[0].heading) - 180.0) < 1e-6);
    sim_destroy(s);
}

static const tcase cases[] = {
    {"occupancy_invariant", test_occupancy_invariant},
    {"deposit_equals_moves", test_deposit_equals_moves},
    {"diffusion_keeps_one_minus_damping", test_diffusion_keeps_one_minus_damping},
    {"walls_absorb_and_hold_zero", test_walls_absorb_and_hold_zero},
    {"blocked_oscillatory_keeps_heading", test_blocked_oscillatory_keeps_heading},
    {"determinism_by_hash", test_determinism_by_hash},
    {"sensory_order_cannot_matter", test_sensory_order_cannot_matter},
    {"parameter_validation", test_parameter_validation},
    {"stimulus_validation", test_stimulus_validation},
    {"attractant_capacity_and_expiry", test_attractant_capacity_and_expiry},
    {"light_weights_samples", test_light_weights_samples},
    {"placement", test_placement},
    {"start_region_from_image", test_start_region_from_image},
    {"periodic_wraps", test_periodic_wraps},
    {NULL, NULL},
};

int main(int argc, char **argv)
{
    return tcase_main(cases, argc, argv);
}
