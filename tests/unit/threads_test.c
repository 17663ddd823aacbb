/* threads_test.c - the step gives the same bits on any number of threads (issue 18).
 *
 * Every scenario runs under both schedulers: once with no pool (every stage on the
 * caller), then with pools of 1, 2, 3, 4 and 8 threads, and the state hash must be the
 * reference's at every step. The scenarios cover what the stages branch on: oscillatory
 * and not, pCD, random turning, walls, stimuli (attractant and light), periodic and fixed
 * boundaries, particles at the lattice's edge, and a lattice past the cache threshold
 * (the prefetching variants). The strips scheduler must also keep the lattice
 * consistent: one particle per occupied cell, no particle on a wall. And the pool's
 * workers wake for a job after they fell asleep (workers_wake) and give way to the
 * daemon's other threads (workers_give_way).
 */
#define _GNU_SOURCE /* SCHED_IDLE */
#include "pool.h"
#include "sim.h"
#include "tcase.h"
#include "world.h"

#include <dirent.h>
#include <limits.h>
#include <pthread.h>
#include <sched.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <sys/resource.h>
#include <time.h>

#define STEPS 120

typedef struct {
    const char *name;
    void (*build)(sim_t *s);
    int side;
    params_t (*params)(void);
} scenario;

static params_t osc(void)
{
    params_t p = params_default();
    p.oscillatory = true;
    p.pID = 0.05;
    return p;
}

static params_t pcd_random(void)
{
    params_t p = params_default();
    p.pCD = 0.02;
    p.turn_random = true;
    return p;
}

static params_t periodic_osc(void)
{
    params_t p = osc();
    p.periodic = true;
    p.pID = 0.01;
    return p;
}

static void blob_centre(sim_t *s)
{
    world_blob(s, 64, 64, 2500);
}

static void walls_and_stimuli(sim_t *s)
{
    ph_msg msg;
    shape_t wall = shape_rect(60, 10, 4, 60);
    if (sim_set_walls(s, &wall, true, NULL, &msg) != PH_OK)
        abort();
    world_blob(s, 40, 64, 2000);
    stim_t a = sim_stim_attract(s, shape_disc(90, 64, 4));
    stim_t l = sim_stim_light(shape_rect(20, 50, 20, 30), 0.3);
    if (sim_stim_add(s, &a, 0, NULL, &msg) != PH_OK || sim_stim_add(s, &l, 0, NULL, &msg) != PH_OK)
        abort();
}

static void blob_at_corner(sim_t *s)
{
    world_blob(s, 8, 8, 600); /* reflections and sensors off the lattice */
    world_blob(s, 120, 64, 900);
}

static void big_lattice(sim_t *s)
{
    sim_set_cache_bytes(s, 1024); /* the prefetching variants, as past the caches */
    world_blob(s, 64, 64, 3000);
}

static const scenario scenarios[] = {
    {"oscillatory", blob_centre, 128, osc},
    {"pcd_random_turns", blob_centre, 128, pcd_random},
    {"walls_stimuli", walls_and_stimuli, 128, osc},
    {"periodic_corner", blob_at_corner, 128, periodic_osc},
    {"fixed_corner_prefetch", blob_at_corner, 128, osc},
    {"prefetch", big_lattice, 128, pcd_random},
};

static sim_t *make(const scenario *sc, sim_scheduler k, pool_t *pool)
{
    params_t p = sc->params();
    sim_t *s = world_box(sc->side, &p, 7);
    ph_msg msg;
    sim_set_scheduler(s, k);
    sim_set_split_cells(s, 0); /* the pool on these small lattices too */
    if (sim_set_pool(s, pool, &msg) != PH_OK)
        abort();
    sc->build(s);
    return s;
}

/* consistent: the cells marked occupied are exactly the particles' cells. */
static bool consistent(const sim_t *s)
{
    sim_view v = sim_get_view(s);
    size_t occupied = 0;
    for (int y = 0; y < v.h; y++)
        for (int x = 0; x < v.w; x++)
            occupied += v.cell[sim_view_index(&v, x, y)] == SIM_OCCUPIED;
    if (occupied != v.n)
        return false;
    for (uint32_t i = 0; i < v.n; i++)
        if (v.cell[sim_view_index(&v, v.p[i].x, v.p[i].y)] != SIM_OCCUPIED)
            return false;
    return true;
}

static void same_bits(sim_scheduler k)
{
    static const uint32_t counts[] = {1, 2, 3, 4, 8};
    for (size_t c = 0; c < sizeof scenarios / sizeof scenarios[0]; c++) {
        const scenario *sc = &scenarios[c];
        uint64_t ref[STEPS];
        sim_t *r = make(sc, k, NULL);
        for (int i = 0; i < STEPS; i++) {
            sim_step(r);
            ref[i] = sim_hash(r);
        }
        CHECKF(k == SIM_SCHED_SERIAL || consistent(r), "%s: lattice and particles disagree",
               sc->name);
        sim_destroy(r);
        for (size_t t = 0; t < sizeof counts / sizeof counts[0]; t++) {
            ph_msg msg;
            pool_t *pool = pool_create(counts[t], &msg);
            sim_t *s = make(sc, k, pool);
            int first_bad = -1;
            for (int i = 0; i < STEPS && first_bad < 0; i++) {
                sim_step(s);
                if (sim_hash(s) != ref[i])
                    first_bad = i;
            }
            CHECKF(first_bad < 0, "%s, %s, %u threads: differs from no pool at step %d",
                   sc->name, sim_scheduler_name(k), counts[t], first_bad + 1);
            CHECKF(consistent(s), "%s, %s, %u threads: lattice and particles disagree",
                   sc->name, sim_scheduler_name(k), counts[t]);
            sim_destroy(s);
            pool_destroy(pool);
        }
    }
}

static void test_serial_same_bits(void)
{
    same_bits(SIM_SCHED_SERIAL);
}

static void test_strips_same_bits(void)
{
    same_bits(SIM_SCHED_STRIPS);
}

/* The scheduler is part of the state: the two give different runs, sim_hash tells them
 * apart, and a snapshot carries it. */
static void test_scheduler_in_state(void)
{
    params_t p = osc();
    sim_t *a = world_box(96, &p, 3), *b = world_box(96, &p, 3);
    sim_set_scheduler(b, SIM_SCHED_STRIPS);
    CHECK(sim_hash(a) != sim_hash(b));
    world_blob(a, 48, 48, 1500), world_blob(b, 48, 48, 1500);
    world_run(b, 50);
    snap_buf buf;
    snap_buf_init(&buf, 1 << 16);
    sim_save(b, &buf);
    sim_view v = sim_get_view(b);
    snap_header h = {0};
    h.step = v.step, h.seed = sim_seed(b), h.width = (uint32_t)v.w, h.height = (uint32_t)v.h;
    h.particles = v.n, h.stimuli = stim_count(sim_stimuli(b));
    snap_finish(&buf, &h);
    snap_seal(&buf);
    snap_file f;
    sim_t *c = NULL;
    ph_msg msg;
    CHECK(snap_buf_ok(&buf) && snap_open(buf.p, buf.len, &f, &msg) == PH_OK &&
          sim_load(&f, &c, &msg) == PH_OK);
    if (c) {
        CHECK(sim_get_scheduler(c) == SIM_SCHED_STRIPS);
        CHECK(sim_hash(c) == sim_hash(b));
        world_run(b, 30), world_run(c, 30);
        CHECK(sim_hash(c) == sim_hash(b));
    }
    snap_buf_free(&buf);
    sim_destroy(a), sim_destroy(b), sim_destroy(c);
}

/* A pool of any size runs every item exactly once, whatever the item count. */
static uint32_t seen[5000];
static void count_item(void *ctx, uint32_t item, uint32_t thread)
{
    (void)ctx, (void)thread;
    __atomic_add_fetch(&seen[item], 1, __ATOMIC_RELAXED);
}

/* pinned_strips runs a fixed strips scenario (pID and pCD, an attractant and a light,
 * periodic for a while, then random turning) on the given pool. */
static uint64_t pinned_strips(pool_t *pool)
{
    params_t p = params_default();
    p.oscillatory = true;
    p.pID = 0.05;
    p.pCD = 0.01;
    sim_t *s = world_box(96, &p, 17);
    sim_set_scheduler(s, SIM_SCHED_STRIPS);
    sim_set_split_cells(s, 0);
    ph_msg msg;
    CHECKF(sim_set_pool(s, pool, &msg) == PH_OK, "%s", msg.text);
    world_blob(s, 48, 48, 1500);
    world_stim(s, sim_stim_attract(s, shape_point(80, 48)));
    world_stim(s, sim_stim_light(shape_rect(10, 10, 20, 30), 0.5));
    world_run(s, 60);
    p.periodic = true;
    world_params(s, &p);
    world_run(s, 30);
    p.periodic = false;
    p.turn_random = true;
    world_params(s, &p);
    world_run(s, 30);
    uint64_t h = sim_hash(s);
    sim_destroy(s);
    return h;
}

/* The strips scheduler's bits are pinned, as the serial one's are (invariants_test.c):
 * a data directory of a strips world must replay the same after an upgrade, so a change
 * of those bits must be a decision, not an accident. The hash is that of commit 3c1f504
 * (1 thread), where the strips scheduler first landed; here on no pool and on 2 threads,
 * which also starts the sensory stage's pieces at another particle. */
static void test_strips_pinned(void)
{
    const uint64_t pinned = UINT64_C(0x1415140ca5dd7a75);
    ph_msg msg;
    pool_t *two = pool_create(2, &msg);
    CHECKF(two, "%s", msg.text);
    uint64_t a = pinned_strips(NULL), b = pinned_strips(two);
    CHECKF(a == pinned && b == pinned, "hashes %016llx and %016llx, pinned %016llx",
           (unsigned long long)a, (unsigned long long)b, (unsigned long long)pinned);
    pool_destroy(two);
}

static void test_pool_items_once(void)
{
    static const uint32_t counts[] = {1, 2, 3, 8};
    static const uint32_t items[] = {0, 1, 2, 7, 64, 4999};
    ph_msg msg;
    CHECK(pool_create(0, &msg) == NULL && strstr(msg.text, "threads"));
    CHECK(pool_create(POOL_MAX_THREADS + 1, &msg) == NULL);
    for (size_t c = 0; c < 4; c++) {
        pool_t *p = pool_create(counts[c], &msg);
        CHECK(p && pool_threads(p) == counts[c]);
        for (int round = 0; round < 200; round++)
            for (size_t k = 0; k < 6; k++) {
                /* Now and then the workers go to sleep between jobs, to be woken by it. */
                if (round % 50 == 49)
                    nanosleep(&(struct timespec){0, 2 * POOL_SPIN_NS}, NULL);
                memset(seen, 0, sizeof seen);
                pool_run(p, count_item, NULL, items[k]);
                for (uint32_t i = 0; i < items[k]; i++)
                    if (seen[i] != 1) {
                        CHECKF(seen[i] == 1, "%u threads, %u items: item %u ran %u times",
                               counts[c], items[k], i, seen[i]);
                        round = 200;
                        break;
                    }
            }
        pool_destroy(p);
    }
}

/* A worker that has fallen asleep wakes for the next job. The caller's item (item 0, the
 * caller's first) waits until an item has run on another thread, so the job cannot end
 * unless a worker woke and took one; each job comes about when the workers fall asleep
 * (POOL_SPIN_NS, give or take 30 us), where a lost wakeup would hide. */
static atomic_int helped;
static void wait_for_help(void *ctx, uint32_t item, uint32_t thread)
{
    (void)ctx, (void)item;
    if (thread != 0) {
        atomic_store(&helped, 1);
        return;
    }
    for (int ms = 0; ms < 10000 && !atomic_load(&helped); ms++)
        nanosleep(&(struct timespec){0, 1000000}, NULL);
}

static void test_workers_wake(void)
{
    static const uint32_t counts[] = {2, 3, 8};
    ph_msg msg;
    for (size_t c = 0; c < 3; c++) {
        pool_t *p = pool_create(counts[c], &msg);
        CHECKF(p, "%s", msg.text);
        for (int round = 0; p && round < 300; round++) {
            long ns = POOL_SPIN_NS + (round % 7 - 3) * 10000;
            nanosleep(&(struct timespec){0, ns}, NULL);
            atomic_store(&helped, 0);
            pool_run(p, wait_for_help, NULL, 2);
            if (!atomic_load(&helped)) {
                CHECKF(0, "%u threads, job %d: no worker woke in 10 s", counts[c], round);
                break;
            }
        }
        pool_destroy(p);
    }
}

/* stat_field reads field `k` (1-based, as in proc(5)) of /proc/self/task/TID/stat into
 * *v; false when the task is gone. Fields are counted after the command's parentheses,
 * since the command may hold spaces. */
static bool stat_field(const char *tid, int k, long *v)
{
    char path[64], buf[1024];
    snprintf(path, sizeof path, "/proc/self/task/%s/stat", tid);
    FILE *f = fopen(path, "r");
    if (!f)
        return false;
    size_t n = fread(buf, 1, sizeof buf - 1, f);
    fclose(f);
    buf[n] = 0;
    char *at = strrchr(buf, ')');
    if (!at)
        return false;
    at += 2; /* field 3 */
    for (int i = 3; i < k && at; i++)
        if ((at = strchr(at, ' ')))
            at++;
    return at && sscanf(at, "%ld", v) == 1;
}

/* tids lists this process's threads into out (at most cap); their count. */
static int tids(long *out, int cap)
{
    DIR *d = opendir("/proc/self/task");
    int n = 0;
    for (struct dirent *e; d && (e = readdir(d)) && n < cap;)
        if (e->d_name[0] != '.')
            out[n++] = strtol(e->d_name, NULL, 10);
    if (d)
        closedir(d);
    return n;
}

/* new_tasks_with counts the threads not in old[0..n) whose policy (field 41) is
 * `policy` and whose nice value (field 19) is `nice`, or any when nice is LONG_MIN:
 * threads that ended just before may linger in /proc for a moment, so only new ones
 * count. */
static int new_tasks_with(const long *old, int n, long policy, long nice)
{
    long now[256];
    int m = tids(now, 256), count = 0;
    for (int i = 0; i < m; i++) {
        bool known = false;
        for (int j = 0; j < n && !known; j++)
            known = old[j] == now[i];
        char tid[32];
        long pol, ni;
        snprintf(tid, sizeof tid, "%ld", now[i]);
        if (!known && stat_field(tid, 41, &pol) && stat_field(tid, 19, &ni) && pol == policy &&
            (nice == LONG_MIN || ni == nice))
            count++;
    }
    return count;
}

/* What a thread may do to itself here: SCHED_IDLE, or else a higher nice value. */
typedef struct {
    bool idle, nicer;
} allowed;

static void *try_idle(void *out)
{
    allowed *a = out;
    struct sched_param none = {0};
    a->idle = pthread_setschedparam(pthread_self(), SCHED_IDLE, &none) == 0;
    a->nicer = setpriority(PRIO_PROCESS, 0, getpriority(PRIO_PROCESS, 0) + 1) == 0;
    return NULL;
}

/* The workers give way: SCHED_IDLE, so that a thread of the daemon's that wakes (a
 * request come in) preempts a worker at once, not at the end of its time slice; where
 * SCHED_IDLE is refused, POOL_NICE nicer than the process. The caller keeps its own. */
static void test_workers_give_way(void)
{
    allowed may = {false, false};
    pthread_t t;
    CHECK(pthread_create(&t, NULL, try_idle, &may) == 0 && pthread_join(t, NULL) == 0);
    if (!may.idle && !may.nicer) {
        printf("workers_give_way: skipped: this sandbox lets a thread neither be SCHED_IDLE "
               "nor lower its priority\n");
        return;
    }
    long nice = getpriority(PRIO_PROCESS, 0), before[256];
    long nicer = nice + POOL_NICE > 19 ? 19 : nice + POOL_NICE; /* the kernel clamps */
    int n = tids(before, 256);
    ph_msg msg;
    pool_t *p = pool_create(3, &msg);
    CHECKF(p, "%s", msg.text);
    /* The workers set their policy as they start: wait for it (up to 2 s). */
    int got = 0;
    for (int i = 0; i < 200 && got < 2; i++) {
        got = may.idle ? new_tasks_with(before, n, SCHED_IDLE, LONG_MIN)
                       : new_tasks_with(before, n, SCHED_OTHER, nicer);
        nanosleep(&(struct timespec){0, 10000000}, NULL);
    }
    CHECKF(got == 2, "%d of 2 workers %s", got,
           may.idle ? "SCHED_IDLE" : "at nice + POOL_NICE (SCHED_IDLE is refused here)");
    CHECKF(sched_getscheduler(0) == SCHED_OTHER && getpriority(PRIO_PROCESS, 0) == nice,
           "the caller's policy or nice value changed");
    pool_destroy(p);
}

int main(int argc, char **argv)
{
    static const tcase cases[] = {
        {"pool_items_once", test_pool_items_once},
        {"workers_wake", test_workers_wake},
        {"serial_same_bits", test_serial_same_bits},
        {"strips_same_bits", test_strips_same_bits},
        {"scheduler_in_state", test_scheduler_in_state},
        {"strips_pinned", test_strips_pinned},
        {"workers_give_way", test_workers_give_way},
        {NULL, NULL},
    };
    return tcase_main(cases, argc, argv);
}
