/* behaviour_test.c - short runs on several seeds with thresholds that the model of
 * MODEL.md passes and a broken one fails:
 * - a non-oscillatory blob stays round and in place;
 * - oscillatory with pID 0.01 moves the centroid clearly more than non-oscillatory;
 * - a blob half covered by light leaves the light;
 * - an attractant just outside a blob's edge draws the centroid towards it.
 * Each case prints its measurements, so a failure shows by how much.
 */
#include "tcase.h"
#include "world.h"

#define SIDE 160
#define N 3000
#define SEEDS 3

/* condensed makes a blob of N particles at the centre and lets it condense. */
static sim_t *condensed(const params_t *p, uint64_t seed)
{
    sim_t *s = world_box(SIDE, p, seed);
    world_blob(s, SIDE / 2.0, SIDE / 2.0, N);
    world_run(s, 300);
    return s;
}

static double net_displacement(sim_t *s, int steps)
{
    double x0, y0, x1, y1;
    world_centroid(s, &x0, &y0);
    world_run(s, steps);
    world_centroid(s, &x1, &y1);
    return hypot(x1 - x0, y1 - y0);
}

static void test_nonoscillatory_stays_round_and_in_place(void)
{
    for (uint64_t seed = 1; seed <= SEEDS; seed++) {
        params_t p = params_default();
        sim_t *s = condensed(&p, seed);
        double drift = net_displacement(s, 1000);
        blob_tracker *t = blob_tracker_create(SIDE, SIDE, NULL, NULL);
        const blob_desc *d = world_largest(t, s);
        fprintf(stderr, "  seed %llu: drift %.2f, circularity %.3f, blobs %u\n",
                (unsigned long long)seed, drift, d ? d->circularity : 0, blob_count(t));
        CHECK(drift < 4.0);
        CHECK(d && d->circularity > 0.85 && d->count > 0.95 * N && blob_count(t) == 1);
        blob_tracker_destroy(t);
        sim_destroy(s);
    }
}

static void test_oscillatory_moves_more(void)
{
    for (uint64_t seed = 1; seed <= SEEDS; seed++) {
        params_t p = params_default();
        sim_t *still = condensed(&p, seed), *moving = condensed(&p, seed);
        sim_set_param(moving, "oscillatory", 1, NULL);
        sim_set_param(moving, "pID", 0.01, NULL);
        double d_still = net_displacement(still, 1500);
        double d_moving = net_displacement(moving, 1500);
        fprintf(stderr, "  seed %llu: non-oscillatory %.2f, oscillatory pID 0.01 %.2f\n",
                (unsigned long long)seed, d_still, d_moving);
        CHECK(d_moving > 8.0 && d_moving > 3.0 * d_still);
        sim_destroy(still);
        sim_destroy(moving);
    }
}

static double lit_fraction(const sim_t *s, const shape_t *light)
{
    sim_view v = sim_get_view(s);
    uint32_t in = 0;
    for (uint32_t i = 0; i < v.n; i++)
        in += shape_contains(light, v.p[i].x, v.p[i].y);
    return (double)in / v.n;
}

/* An oscillating blob wanders by itself, so each stimulus case runs a control on the
 * same seed without the stimulus and asserts the difference the stimulus makes. */
static void test_half_lit_blob_leaves_light(void)
{
    double sum_after = 0, sum_unlit = 0;
    for (uint64_t seed = 1; seed <= SEEDS; seed++) {
        params_t p = params_default();
        p.oscillatory = true;
        p.pID = 0.05;
        sim_t *s = condensed(&p, seed), *control = condensed(&p, seed);
        double cx, cy;
        world_centroid(s, &cx, &cy);
        shape_t half = shape_rect(0, 0, cx, SIDE); /* everything left of the centroid */
        stim_t l = sim_stim_light(half, 0.5);
        sim_stim_add(s, &l, 0, NULL, NULL);
        double before = lit_fraction(s, &half);
        world_run(s, 800);
        world_run(control, 800);
        double after = lit_fraction(s, &half), unlit = lit_fraction(control, &half);
        fprintf(stderr, "  seed %llu: fraction in the lit half %.3f -> %.3f (control %.3f)\n",
                (unsigned long long)seed, before, after, unlit);
        CHECK(before > 0.4 && after < 0.15);
        sum_after += after, sum_unlit += unlit;
        sim_destroy(s);
        sim_destroy(control);
    }
    /* Unlit, a wandering blob stays in that half about half the time. */
    CHECKF(sum_after / SEEDS < sum_unlit / SEEDS - 0.2, "mean %.3f lit vs %.3f unlit",
           sum_after / SEEDS, sum_unlit / SEEDS);
}

static void test_attractant_draws_centroid(void)
{
    double sum_gap = 0, sum_control = 0;
    for (uint64_t seed = 1; seed <= SEEDS; seed++) {
        params_t p = params_default();
        p.oscillatory = true;
        p.pID = 0.05;
        sim_t *s = condensed(&p, seed), *control = condensed(&p, seed);
        blob_tracker *t = blob_tracker_create(SIDE, SIDE, NULL, NULL);
        const blob_desc *d = world_largest(t, s);
        double cx = d->cx, cy = d->cy, sx = d->x1 + 6;
        stim_t a = sim_stim_attract(s, shape_point(sx, cy));
        sim_stim_add(s, &a, 0, NULL, NULL);
        world_run(s, 600);
        world_run(control, 600);
        double x1, y1, xc, yc;
        world_centroid(s, &x1, &y1);
        world_centroid(control, &xc, &yc);
        double gap0 = hypot(sx - cx, cy - cy), gap = hypot(sx - x1, cy - y1),
               gapc = hypot(sx - xc, cy - yc);
        fprintf(stderr, "  seed %llu: centroid to source %.1f -> %.1f (control %.1f)\n",
                (unsigned long long)seed, gap0, gap, gapc);
        CHECK(gap < gap0 - 10.0);
        sum_gap += gap, sum_control += gapc;
        blob_tracker_destroy(t);
        sim_destroy(s);
        sim_destroy(control);
    }
    CHECKF(sum_gap / SEEDS < sum_control / SEEDS - 8.0, "mean gap %.1f vs control %.1f",
           sum_gap / SEEDS, sum_control / SEEDS);
}

static const tcase cases[] = {
    {"nonoscillatory_stays_round_and_in_place", test_nonoscillatory_stays_round_and_in_place},
    {"oscillatory_moves_more", test_oscillatory_moves_more},
    {"half_lit_blob_leaves_light", test_half_lit_blob_leaves_light},
    {"attractant_draws_centroid", test_attractant_draws_centroid},
    {NULL, NULL},
};

int main(int argc, char **argv)
{
    return tcase_main(cases, argc, argv);
}
