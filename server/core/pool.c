/* pool.c - the worker pool of pool.h.
 *
 * One job at a time. The caller writes the job (function, context) into one of two slots,
 * by generation parity, and publishes it in one 64-bit word: the generation and the
 * range [front, back) of items not yet taken. A thread takes an item by a
 * compare-and-swap on that word that also checks the generation, so a worker that wakes
 * late cannot take an item of a later job, and reads the job's slot only after its claim
 * succeeded (the slot is rewritten two generations on, which needs this item done
 * first). Each finished item counts in `done` (release); the caller, which takes items
 * too, waits until all are done (acquire), so it never waits for a worker that did not
 * start, only for items begun: when another process holds the cores, the caller simply
 * does the job itself.
 *
 * The caller takes items from the front, odd-numbered workers from the back. The stages
 * number their items in lattice order (bands of rows, strips, particles in strip order),
 * so on two threads each thread keeps working on the same half of the lattice from stage
 * to stage and step to step, and its data stays in its own core's cache. Handing items
 * out in one order had the halves change cores at random: diffusion at the paper's scale
 * took twice as long on two threads as on one (28 against 14 us), the time of moving the
 * trail between the cores' caches.
 */
#define _GNU_SOURCE /* SCHED_IDLE */
#include "pool.h"

#include <errno.h>
#include <linux/futex.h>
#include <pthread.h>
#include <sched.h>
#include <sys/resource.h>
#include <sys/syscall.h>
#include <stdatomic.h>
#include <stdbool.h>
#include <stdlib.h>
#include <time.h>
#include <unistd.h>

/* Built with -DPHYSARUM_HELGRIND, the pool tells Valgrind's race detector about the order
 * its atomics create (which Helgrind cannot see), so that it reports only real races of
 * the jobs themselves: `valgrind --tool=helgrind build/tests/unit/threads_test`
 * (README "Threads and schedulers"). Otherwise these are no-ops. */
#ifdef PHYSARUM_HELGRIND
#include <valgrind/helgrind.h>
#else
#define ANNOTATE_HAPPENS_BEFORE(obj) ((void)(obj))
#define ANNOTATE_HAPPENS_AFTER(obj) ((void)(obj))
#endif

typedef struct {
    pool_t *pool;
    uint32_t index;
} pool_worker;

typedef struct {
    pool_fn fn;
    void *ctx;
    uint32_t base; /* a job of more than ITEM_MASK items runs in rounds */
} pool_job;

/* The job word: generation (bits 40..63), front (bits 20..39), back (bits 0..19); the
 * items not yet taken are [front, back). */
#define ITEM_BITS 20
#define ITEM_MASK ((1u << ITEM_BITS) - 1)
#define GEN_SHIFT (2 * ITEM_BITS)
#define WORD_GEN(w) ((w) >> GEN_SHIFT)
#define WORD_FRONT(w) ((uint32_t)((w) >> ITEM_BITS) & ITEM_MASK)
#define WORD_BACK(w) ((uint32_t)(w)&ITEM_MASK)
#define GEN_MASK ((1u << (64 - GEN_SHIFT)) - 1)

struct pool {
    uint32_t n, started;
    uint64_t spin_ns; /* POOL_SPIN_NS, or 0 when there are more threads than CPUs */
    pthread_t tid[POOL_MAX_THREADS];
    pool_worker arg[POOL_MAX_THREADS];
    pool_job job[2];
    /* Each counter on a cache line of its own: workers poll the word while items end. */
    _Alignas(64) _Atomic uint64_t word;
    _Alignas(64) _Atomic uint32_t done;
    /* Sleeping workers wait on the bell (a futex), which rings once per job that finds a
     * sleeper and at the end. No lock: a pthread mutex here was taken by the caller to
     * signal, and a SCHED_IDLE worker preempted while holding it (just woken, not yet
     * unlocked) would have held the step until a busy machine gave it a turn. */
    _Alignas(64) _Atomic uint32_t sleepers;
    _Atomic uint32_t bell;
    _Atomic bool quit;
};

/* cpu_relax is the body of the polling loops. Not the x86 PAUSE instruction: under KVM a
 * vCPU that executes many PAUSEs in a row is taken for a spinning lock waiter and
 * descheduled (pause-loop exiting), and on this project's VMs that parked the workers
 * for longer than POOL_SPIN_NS, after which they slept and the caller did the jobs
 * alone (measured: the worker took 1 item in 10, and a step on 2 threads was slower
 * than on 1). A compiler barrier keeps the loop re-reading the atomics. */
static inline void cpu_relax(void)
{
    __asm__ volatile("" ::: "memory");
}

static uint64_t now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000u + (uint64_t)ts.tv_nsec;
}

/* drain takes and runs items of generation gen until there are none left: from the
 * front on even threads (the caller is 0), from the back on odd ones. */
static void drain(pool_t *p, uint64_t gen, uint32_t thread)
{
    const bool back = thread & 1;
    const uint64_t step = back ? 1 : (uint64_t)1 << ITEM_BITS;
    uint64_t w = atomic_load_explicit(&p->word, memory_order_acquire);
    for (;;) {
        if (WORD_GEN(w) != gen || WORD_FRONT(w) >= WORD_BACK(w))
            return;
        uint64_t taken = back ? w - step : w + step;
        if (!atomic_compare_exchange_weak_explicit(&p->word, &w, taken, memory_order_acquire,
                                                   memory_order_acquire))
            continue; /* w now holds the word as it is */
        ANNOTATE_HAPPENS_AFTER(&p->word);
        const pool_job *j = &p->job[gen & 1];
        j->fn(j->ctx, j->base + (back ? WORD_BACK(w) - 1 : WORD_FRONT(w)), thread);
        ANNOTATE_HAPPENS_BEFORE(&p->done);
        atomic_fetch_add_explicit(&p->done, 1, memory_order_release);
        w = atomic_load_explicit(&p->word, memory_order_acquire);
    }
}

static uint64_t gen_of(pool_t *p)
{
    return WORD_GEN(atomic_load_explicit(&p->word, memory_order_acquire));
}

/* wait_job returns the generation after `seen`: polled for spin_ns, then slept for on
 * the bell. A sleeper is counted, then reads the bell, then the word; the caller
 * publishes the word, then reads the count (all sequentially consistent). So either the
 * worker sees the new generation, or the caller sees the sleeper and rings, after which
 * the futex wait returns at once (the bell is not what the worker read) or is woken. */
static uint64_t wait_job(pool_t *p, uint64_t seen)
{
    uint64_t g, t0 = now_ns();
    for (unsigned i = 1;; i++) {
        if ((g = gen_of(p)) != seen || atomic_load_explicit(&p->quit, memory_order_relaxed))
            return g;
        cpu_relax();
        if ((i & 255) == 0 && now_ns() - t0 >= p->spin_ns)
            break;
    }
    atomic_fetch_add(&p->sleepers, 1);
    for (;;) {
        uint32_t rung = atomic_load(&p->bell);
        /* A sequentially consistent load, as the count's increment and the caller's
         * publishing are: with acquire, C11 would let both miss the other's store. */
        if ((g = WORD_GEN(atomic_load(&p->word))) != seen || atomic_load(&p->quit))
            break;
        /* Returns at once if the bell has rung since it was read (EAGAIN). */
        (void)syscall(SYS_futex, &p->bell, FUTEX_WAIT_PRIVATE, rung, NULL, NULL, 0);
    }
    atomic_fetch_sub(&p->sleepers, 1);
    return g;
}

/* pool_lower_priority gives the calling thread POOL_NICE more niceness than the process
 * (Linux keeps one per thread). When the daemon's I/O threads wake while both CPUs are
 * busy, the scheduler then runs them in place of this thread rather than of the caller.
 * Measured on the workers (which are SCHED_IDLE now: idle_priority) with daemon_bench
 * --threads 2 --split, 16 clients: round trip p99 4.6 ms at the same niceness, 3.4 at +10
 * (p50 0.90 and 0.74). Failure (a sandbox that forbids it) changes only that. */
void pool_lower_priority(void)
{
    id_t tid = (id_t)syscall(SYS_gettid);
    errno = 0;
    int nice = getpriority(PRIO_PROCESS, tid);
    if (errno == 0)
        (void)setpriority(PRIO_PROCESS, tid, nice + POOL_NICE);
}

/* idle_priority puts a worker in SCHED_IDLE, where it runs only on a CPU that nothing
 * else wants: a thread that wakes preempts it at once. A worker only at a higher nice
 * value kept its CPU for the rest of its time slice (EEVDF's protection of a running
 * task), and the daemon's I/O threads, woken by a request while both CPUs stepped, waited
 * for it. The step loses little: a worker that is not running takes no items, and the
 * caller runs them (pool_run). daemon_bench --threads 2 --scheduler strips --split, two
 * runs each, 2026-12-24: 16 clients' round trip p99 1.91 and 1.93 ms, against 4.48 and
 * 3.60 at nice +10 (one thread: 1.68 to 3.52); a lone client's p99 0.44 to 0.74 ms,
 * against 1.27 to 1.37 (one thread: 0.46 to 0.74); the daemon at 0.97 of the core
 * either way. Where SCHED_IDLE is refused, the worker is made nicer instead. Not for the
 * analysis thread (analyst.c), whose work must end: beside two CPU-bound processes, a
 * SCHED_IDLE analysis thread published no blob descriptor in 20 s. */
static void idle_priority(void)
{
    struct sched_param none = {0};
    if (pthread_setschedparam(pthread_self(), SCHED_IDLE, &none) != 0)
        pool_lower_priority();
}

static void *worker_main(void *arg)
{
    pool_worker *w = arg;
    pool_t *p = w->pool;
    uint64_t seen = 0;
    idle_priority();
    for (;;) {
        seen = wait_job(p, seen);
        if (atomic_load(&p->quit))
            return NULL;
        drain(p, seen, w->index);
    }
}

/* ring wakes every worker asleep on the bell. */
static void ring(pool_t *p)
{
    atomic_fetch_add(&p->bell, 1);
    (void)syscall(SYS_futex, &p->bell, FUTEX_WAKE_PRIVATE, INT32_MAX, NULL, NULL, 0);
}

/* wake rings the bell if a worker sleeps. */
static void wake(pool_t *p)
{
    if (atomic_load(&p->sleepers))
        ring(p);
}

void pool_destroy(pool_t *p)
{
    if (!p)
        return;
    atomic_store(&p->quit, true);
    ring(p);
    for (uint32_t i = 0; i < p->started; i++)
        pthread_join(p->tid[i], NULL);
    free(p);
}

pool_t *pool_create(uint32_t threads, ph_msg *msg)
{
    if (threads < 1 || threads > POOL_MAX_THREADS) {
        ph_fail(msg, PH_ERANGE, "threads must be in [1, %d], not %u", POOL_MAX_THREADS, threads);
        return NULL;
    }
    pool_t *p = calloc(1, sizeof *p);
    if (!p) {
        ph_fail(msg, PH_ENOMEM, "out of memory for the thread pool");
        return NULL;
    }
    p->n = threads;
    /* More threads than CPUs (the config allows up to 64): a polling worker would only
     * take a CPU from the one with work, so every worker sleeps between jobs. */
    p->spin_ns = threads <= pool_online_cpus() ? POOL_SPIN_NS : 0;
    for (uint32_t i = 1; i < threads; i++) {
        p->arg[i - 1] = (pool_worker){p, i};
        if (pthread_create(&p->tid[i - 1], NULL, worker_main, &p->arg[i - 1]) != 0) {
            ph_fail(msg, PH_ENOMEM, "cannot start worker thread %u of %u", i, threads - 1);
            pool_destroy(p);
            return NULL;
        }
        p->started++;
    }
    return p;
}

uint32_t pool_threads(const pool_t *p)
{
    return p ? p->n : 1;
}

/* wait_done waits for the items other threads began. They are normally a few
 * microseconds from their end. If one's thread is not running (its core taken by another
 * process), yielding lets it where it shares the caller's core; but a SCHED_IDLE worker
 * queued behind a CPU-bound process on the other core gets a turn there only every few
 * hundred milliseconds, so after POOL_STALL_NS the caller naps instead, which leaves its
 * own core idle, and the kernel moves the worker onto it. Measured beside one `yes`
 * process, strips at the paper's scale, the pool on every step (2026-12-24): yielding
 * only, 3,649 to 5,695 steps/s over a run whose median window did 5,032 to 5,998;
 * napping, 5,989 to 6,005 against 5,957 to 6,031. Napping sooner (after 4,096 polls,
 * about 8 us) cost more than it saved: waits that long are common on two threads, and a
 * nap lasts at least the timer's slack (50 us): 2,615 steps/s without the other process. */
static void wait_done(pool_t *p, uint32_t items)
{
    uint64_t since = 0;
    for (unsigned i = 0; atomic_load_explicit(&p->done, memory_order_acquire) != items; i++) {
        if (i < 4096) {
            cpu_relax();
            continue;
        }
        if (since == 0)
            since = now_ns();
        if (now_ns() - since < POOL_STALL_NS)
            sched_yield();
        else
            nanosleep(&(struct timespec){0, POOL_NAP_NS}, NULL);
    }
    ANNOTATE_HAPPENS_AFTER(&p->done);
}

/* run_round runs items [base, base + items) as one generation. */
static void run_round(pool_t *p, pool_fn fn, void *ctx, uint32_t base, uint32_t items)
{
    uint64_t gen = (gen_of(p) + 1) & GEN_MASK;
    p->job[gen & 1] = (pool_job){fn, ctx, base};
    atomic_store_explicit(&p->done, 0, memory_order_relaxed);
    ANNOTATE_HAPPENS_BEFORE(&p->word);
    atomic_store(&p->word, (gen << GEN_SHIFT) | items);
    wake(p);
    drain(p, gen, 0);
    wait_done(p, items);
}

void pool_run(pool_t *p, pool_fn fn, void *ctx, uint32_t items)
{
    if (!p || p->n == 1 || items <= 1) {
        for (uint32_t i = 0; i < items; i++)
            fn(ctx, i, 0);
        return;
    }
    for (uint32_t base = 0; base < items; base += ITEM_MASK)
        run_round(p, fn, ctx, base, items - base < ITEM_MASK ? items - base : ITEM_MASK);
}

uint32_t pool_online_cpus(void)
{
    long n = sysconf(_SC_NPROCESSORS_ONLN);
    return n < 1 ? 1 : n > POOL_MAX_THREADS ? POOL_MAX_THREADS : (uint32_t)n;
}
