/* analyst_test.c - blob analysis on its own thread (analyst.h): the same results to the
 * bit as on the caller's, though the model steps on while it runs. */
#include "analyst.h"
#include "snap.h"
#include "tcase.h"
#include "world.h"

#include <stdint.h>
#include <string.h>
#include <time.h>

/* A collective that moves, splits and fuses: two oscillatory blobs in a box. */
static sim_t *lively_world(void)
{
    params_t p = params_default();
    p.oscillatory = true;
    sim_t *s = world_box(128, &p, 7);
    world_blob(s, 32, 32, 700);
    world_blob(s, 96, 96, 700);
    return s;
}

static blob_tracker *tracker(void)
{
    blob_options o = blob_default_options();
    ph_msg msg;
    blob_tracker *t = blob_tracker_create(128, 128, &o, &msg);
    if (!t)
        abort();
    return t;
}

/* same_tracker compares everything a tracker keeps (its snapshot section's bytes):
 * descriptors, lineage, velocity history, the id map and the next id. */
static bool same_tracker(const blob_tracker *a, const blob_tracker *b)
{
    snap_buf x, y;
    snap_buf_init(&x, 0), snap_buf_init(&y, 0);
    blob_tracker_save(a, &x), blob_tracker_save(b, &y);
    bool same = snap_buf_ok(&x) && snap_buf_ok(&y) && x.len == y.len && !memcmp(x.p, y.p, x.len);
    snap_buf_free(&x), snap_buf_free(&y);
    return same;
}

/* The thread analyses a copy: the model steps while it works, and each of 30 analyses
 * equals the one made on this thread of the state at its start. */
static void test_same_as_here_while_stepping(void)
{
    sim_t *s = lively_world();
    blob_tracker *here = tracker(), *there = tracker();
    analyst_t *a = analyst_create();
    ph_msg msg;
    CHECK(a != NULL);
    int differ = 0;
    uint32_t splits = 0;
    for (int k = 0; k < 30; k++) {
        for (int i = 0; i < 7; i++)
            sim_step(s);
        sim_view v = sim_get_view(s);
        CHECK(blob_analyze(here, &v) == PH_OK);
        CHECK(analyst_start(a, there, &v, &msg) == PH_OK);
        for (int i = 0; i < 3; i++) /* while it runs: the live grids change under it */
            sim_step(s);
        double took = -1;
        CHECK(analyst_finish(a, &took) == PH_OK);
        CHECK(took >= 0);
        differ += !same_tracker(here, there);
        splits = blob_count(here) > splits ? blob_count(here) : splits;
    }
    CHECKF(differ == 0, "%d of 30 analyses differ", differ);
    CHECKF(splits >= 2, "at most %u blobs: the world tests no lineage", splits);
    analyst_destroy(a);
    blob_tracker_destroy(here), blob_tracker_destroy(there);
    sim_destroy(s);
}

static void test_one_job_at_a_time(void)
{
    sim_t *s = lively_world();
    blob_tracker *t = tracker(), *u = tracker();
    analyst_t *a = analyst_create();
    ph_msg msg;
    CHECK(!analyst_busy(a) && !analyst_ready(a));
    CHECK(analyst_finish(a, NULL) == PH_OK); /* no job: nothing to wait for */
    sim_view v = sim_get_view(s);
    CHECK(analyst_start(a, t, &v, &msg) == PH_OK);
    CHECK(analyst_busy(a));
    CHECK(analyst_start(a, u, &v, &msg) == PH_EINVAL);
    CHECK(strstr(msg.text, "under way") != NULL);
    /* ready comes without a finish: the loop polls it without waiting */
    struct timespec pause = {0, 1000000};
    for (int i = 0; i < 5000 && !analyst_ready(a); i++)
        nanosleep(&pause, NULL);
    CHECK(analyst_ready(a) && analyst_busy(a));
    CHECK(analyst_finish(a, NULL) == PH_OK);
    CHECK(!analyst_busy(a) && !analyst_ready(a));
    CHECK(blob_count(t) == 2 && blob_step(t) == 0);
    analyst_destroy(a);
    blob_tracker_destroy(t), blob_tracker_destroy(u);
    sim_destroy(s);
}

/* A lattice of another size is blob_analyze's refusal, passed back by finish. */
static void test_refusal_is_returned(void)
{
    sim_t *s = lively_world();
    blob_options o = blob_default_options();
    ph_msg msg;
    blob_tracker *t = blob_tracker_create(64, 64, &o, &msg);
    analyst_t *a = analyst_create();
    sim_view v = sim_get_view(s);
    CHECK(analyst_start(a, t, &v, &msg) == PH_OK);
    CHECK(analyst_finish(a, NULL) == PH_EINVAL);
    analyst_destroy(a);
    blob_tracker_destroy(t);
    sim_destroy(s);
}

/* Destroyed with a job under way, it waits for the job (ASan sees no use after free). */
static void test_destroy_while_busy(void)
{
    sim_t *s = lively_world();
    blob_tracker *t = tracker();
    analyst_t *a = analyst_create();
    ph_msg msg;
    sim_view v = sim_get_view(s);
    CHECK(analyst_start(a, t, &v, &msg) == PH_OK);
    analyst_destroy(a);
    CHECK(blob_count(t) == 2);
    blob_tracker_destroy(t);
    analyst_destroy(NULL);
    sim_destroy(s);
}

/* A world with no particles (they may all be removed): its view has no particle array,
 * and the copy took it with memcpy from NULL, undefined (UBSan, in integration.world). */
static void test_no_particles(void)
{
    params_t p = params_default();
    sim_t *s = world_box(128, &p, 7);
    blob_tracker *t = tracker();
    analyst_t *a = analyst_create();
    ph_msg msg;
    sim_view v = sim_get_view(s);
    CHECK(v.n == 0);
    CHECK(analyst_start(a, t, &v, &msg) == PH_OK);
    CHECK(analyst_finish(a, NULL) == PH_OK);
    CHECK(blob_count(t) == 0);
    analyst_destroy(a);
    blob_tracker_destroy(t);
    sim_destroy(s);
}

static const tcase cases[] = {
    {"same_as_here_while_stepping", test_same_as_here_while_stepping},
    {"one_job_at_a_time", test_one_job_at_a_time},
    {"refusal_is_returned", test_refusal_is_returned},
    {"destroy_while_busy", test_destroy_while_busy},
    {"no_particles", test_no_particles},
    {NULL, NULL},
};

int main(int argc, char **argv)
{
    return tcase_main(cases, argc, argv);
}
