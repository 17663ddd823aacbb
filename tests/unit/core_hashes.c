/* core_hashes.c - prints the state hash of a few scripted runs of the core, one line each,
 * after a line naming the build and what the CPU offers. Built twice (tests/unit/
 * CMakeLists.txt): against physarum_core, whose diffusion has an AVX2 clone and whose
 * sensory stage an AVX2 loop, chosen at run time, and against physarum_core_baseline,
 * compiled without them; avx2_baseline.sh
 * requires the two to print the same hashes. The runs cover diffusion on fixed and
 * periodic lattices, with and without light, and the motor and sensory stages' plain
 * and prefetching variants (a lattice past the cache threshold, and the threshold
 * lowered on a small one), and the sensory stage's AVX2 loop and its tail. */
#include "world.h"

#include <inttypes.h>
#include <string.h>

#ifndef CORE_VARIANT
#error "CORE_VARIANT names the core build this program is linked with"
#endif

static void print(const char *name, sim_t *s)
{
    printf("%-26s step %6" PRIu64 "  hash %016" PRIx64 "\n", name, sim_step_count(s), sim_hash(s));
    sim_destroy(s);
}

/* The pinned run of invariants_test.c (test_pinned_hash): its hash is written there. */
static void pinned(void)
{
    params_t p = params_default();
    p.oscillatory = true;
    sim_t *s = world_box(64, &p, 11);
    world_blob(s, 32, 32, 400);
    world_stim(s, sim_stim_attract(s, shape_point(50, 32)));
    world_stim(s, sim_stim_light(shape_rect(5, 5, 10, 10), 0.5));
    world_run(s, 150);
    p.periodic = true;
    world_params(s, &p);
    world_run(s, 50);
    p.periodic = false;
    world_params(s, &p);
    world_run(s, 50);
    print("pinned", s);
}

/* A periodic world whose blob straddles a corner, so diffusion wraps both ways. */
static void periodic(void)
{
    params_t p = params_default();
    p.periodic = true;
    sim_t *s = world_box(96, &p, 21);
    world_blob(s, 2, 2, 1500);
    world_run(s, 300);
    print("periodic", s);
}

/* Fixed boundaries, non-oscillatory, with a light and an attractant. */
static void lit_fixed(void)
{
    params_t p = params_default();
    sim_t *s = world_box(128, &p, 5);
    world_blob(s, 64, 64, 3000);
    world_stim(s, sim_stim_light(shape_disc(50, 64, 15), 0.3));
    world_stim(s, sim_stim_attract(s, shape_disc(100, 64, 3)));
    world_run(s, 300);
    print("lit_fixed", s);
}

/* The prefetching variants through the test hook, oscillatory and lit. */
static void prefetch_hook(void)
{
    params_t p = params_default();
    p.oscillatory = true;
    sim_t *s = world_box(128, &p, 8);
    sim_set_cache_bytes(s, 0);
    world_blob(s, 64, 64, 2500);
    world_stim(s, sim_stim_light(shape_rect(40, 40, 30, 20), 0.4));
    world_run(s, 200);
    print("prefetch_hook", s);
}

/* A lattice past the cache threshold (1100 x 1100 cells of trail: 4.8 MB), periodic, two
 * blobs: the prefetching variants as they run at scale, and diffusion over many rows. */
static void large(void)
{
    params_t p = params_default();
    p.periodic = true;
    sim_t *s = world_box(1100, &p, 3);
    world_blob(s, 550, 550, 20000);
    world_blob(s, 5, 1095, 5000);
    world_run(s, 40);
    print("large_periodic", s);
}

/* A count of particles that is not a multiple of eight, lit, on the strips scheduler: the
 * AVX2 sensory loop's eight at a time, then its tail, over an array in strip order. */
static void odd_count(void)
{
    params_t p = params_default();
    p.oscillatory = true;
    sim_t *s = world_box(96, &p, 17);
    sim_set_scheduler(s, SIM_SCHED_STRIPS);
    world_blob(s, 48, 48, 1003);
    world_stim(s, sim_stim_light(shape_rect(30, 30, 20, 20), 0.4));
    world_run(s, 200);
    print("odd_count_strips", s);
}

int main(void)
{
    __builtin_cpu_init();
    printf("core %s; cpu avx2 %s\n", CORE_VARIANT, __builtin_cpu_supports("avx2") ? "yes" : "no");
    pinned();
    periodic();
    lit_fixed();
    prefetch_hook();
    large();
    odd_count();
    return 0;
}
