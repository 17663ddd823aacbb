/* core_bench.c - throughput of the simulation core, printed as one JSON object a line.
 *
 * Scenarios (issue 2): (a) paper scale, 9,380 particles on 256x256, SA90 RA45 SO15,
 * oscillatory, pID 0.05; (b) 100,000 on 1024x1024; (c) 1,000,000 on 2048x2048; and blob
 * analysis and frame extraction on their own. Single-threaded. Not a test: it asserts
 * nothing, it measures.
 *
 * Usage: core_bench [--quick] [--only NAME]
 */
#include "blob.h"
#include "frame.h"
#include "sim.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + ts.tv_nsec * 1e-9;
}

/* make_world: n particles in a disc of density 0.5 at the centre of a side x side box. */
static sim_t *make_world(int side, uint32_t n, uint64_t seed)
{
    ph_msg msg;
    arena_t *a = arena_box(side, side, &msg);
    params_t p = params_default();
    p.oscillatory = true;
    p.pID = 0.05;
    sim_t *s = a ? sim_create(a, &p, seed, &msg) : NULL;
    arena_destroy(a);
    shape_t d = shape_disc(side / 2.0, side / 2.0, sqrt(2.0 * n / M_PI) + 1);
    if (!s || sim_place(s, SIM_PLACE_SHAPE, &d, n, &msg) != PH_OK) {
        fprintf(stderr, "core_bench: %s\n", msg.text);
        exit(1);
    }
    return s;
}

static int cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

/* bench_steps times `reps` consecutive windows of `steps` steps and reports the best and
 * the median window: on a shared virtual machine the best is the figure that repeats,
 * the median shows what interference costs. */
static void bench_steps(const char *name, int side, uint32_t n, int warm, int steps, int reps)
{
    sim_t *s = make_world(side, n, 1);
    for (int i = 0; i < warm; i++)
        sim_step(s);
    double dt[32] = {0}, total = 0;
    reps = reps < 1 ? 1 : reps > 32 ? 32 : reps;
    for (int r = 0; r < reps; r++) {
        double t0 = now();
        for (int i = 0; i < steps; i++)
            sim_step(s);
        dt[r] = now() - t0;
        total += dt[r];
    }
    qsort(dt, reps, sizeof dt[0], cmp_double);
    double best = dt[0], median = dt[reps / 2];
    printf("{\"bench\":\"%s\",\"lattice\":%d,\"particles\":%u,\"steps\":%d,\"windows\":%d,"
           "\"steps_per_s\":%.1f,\"steps_per_s_median\":%.1f,\"steps_per_s_overall\":%.1f,"
           "\"particle_steps_per_s\":%.4g,\"state_hash\":\"%016llx\"}\n",
           name, side, n, steps, reps, steps / best, steps / median, steps * reps / total,
           (double)n * steps / best, (unsigned long long)sim_hash(s));
    fflush(stdout);
    sim_destroy(s);
}

static void bench_analysis(const char *name, int side, uint32_t n, int reps)
{
    sim_t *s = make_world(side, n, 2);
    for (int i = 0; i < 200; i++)
        sim_step(s);
    sim_view v = sim_get_view(s);
    blob_tracker *t = blob_tracker_create(side, side, NULL, NULL);
    double t0 = now();
    for (int i = 0; i < reps; i++)
        blob_analyze(t, &v);
    double blob_dt = (now() - t0) / reps;
    frame_spec fs = frame_default_spec();
    uint8_t *buf = malloc((size_t)side * side);
    frame_info fi;
    t0 = now();
    for (int i = 0; i < reps; i++)
        frame_render(&v, &fs, buf, (size_t)side * side, &fi, NULL);
    double frame_dt = (now() - t0) / reps;
    fs.downsample = 4;
    t0 = now();
    for (int i = 0; i < reps; i++)
        frame_render(&v, &fs, buf, (size_t)side * side, &fi, NULL);
    double frame4_dt = (now() - t0) / reps;
    printf("{\"bench\":\"%s\",\"lattice\":%d,\"particles\":%u,\"blobs\":%u,"
           "\"blob_analysis_ms\":%.3f,\"flux_frame_ms\":%.3f,\"flux_frame_ds4_ms\":%.3f}\n",
           name, side, n, blob_count(t), blob_dt * 1e3, frame_dt * 1e3, frame4_dt * 1e3);
    fflush(stdout);
    free(buf);
    blob_tracker_destroy(t);
    sim_destroy(s);
}

int main(int argc, char **argv)
{
    int quick = 0;
    const char *only = NULL;
    for (int i = 1; i < argc; i++) {
        if (strcmp(argv[i], "--quick") == 0)
            quick = 1;
        else if (strcmp(argv[i], "--only") == 0 && i + 1 < argc)
            only = argv[++i];
        else {
            fprintf(stderr, "usage: core_bench [--quick] [--only a|b|c|analysis]\n");
            return 2;
        }
    }
    int k = quick ? 10 : 1;
    if (!only || !strcmp(only, "a"))
        bench_steps("a_paper_9380_256", 256, 9380, 500, 1000 / k, 15);
    if (!only || !strcmp(only, "b"))
        bench_steps("b_100k_1024", 1024, 100000, 50, 100 / k, 5);
    if (!only || !strcmp(only, "c"))
        bench_steps("c_1M_2048", 2048, 1000000, 5, 20 / k < 2 ? 2 : 20 / k, 5);
    if (!only || !strcmp(only, "analysis")) {
        bench_analysis("analysis_paper_256", 256, 9380, 200 / k);
        bench_analysis("analysis_1M_2048", 2048, 1000000, 10 / k < 2 ? 2 : 10 / k);
    }
    return 0;
}
