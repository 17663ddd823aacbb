/* pool.h - a small fixed pool of worker threads for the stages of one step.
 *
 * pool_run hands out the items 0..n-1 of a job to the calling thread and the workers,
 * each item to exactly one of them, and returns when every item is done. Which thread
 * runs which item varies from run to run, so a job's items must be independent: the
 * stages that use it give the same bits for any number of threads. The caller (and every
 * even-numbered worker) takes items from the front, odd-numbered workers from the back:
 * a job that numbers its items in lattice order keeps each of two threads on its own
 * part of the lattice, and its data in its own core's cache.
 *
 * Between jobs the workers poll for POOL_SPIN_NS (the stages of one step follow each
 * other within microseconds), then sleep on a futex, so an idle daemon's
 * pool costs no CPU and cannot starve its I/O thread. A pool of more threads than online
 * CPUs does not poll at all. The workers run SCHED_IDLE (or, where that is refused,
 * POOL_NICE nicer than the process), so that when all CPUs step, the daemon's I/O threads
 * take a worker's CPU at once, not the caller's.
 */
#ifndef POOL_H
#define POOL_H

#include "ph_err.h"

#include <stdint.h>

typedef struct pool pool_t;

/* A job's function: run item `item`; `thread` (0 = the caller, 1..n-1 the workers) is
 * for per-thread scratch space. */
typedef void (*pool_fn)(void *ctx, uint32_t item, uint32_t thread);

/* The most threads a pool may have (and so the config's run.threads). */
#define POOL_MAX_THREADS 64

/* How long a worker polls for the next job before it sleeps. */
#define POOL_SPIN_NS 200000

/* How long the caller yields while it waits for an item a worker began, before it naps
 * POOL_NAP_NS at a time (pool.c, wait_done). */
#define POOL_STALL_NS 200000
#define POOL_NAP_NS 20000

/* The niceness above the process's of pool_lower_priority (the analysis thread's, and
 * the workers' where SCHED_IDLE is refused). */
#define POOL_NICE 10

/* pool_lower_priority makes the calling thread POOL_NICE nicer than the process: for
 * threads of background work whose work must end (analyst.h). */
void pool_lower_priority(void);

/* pool_create makes a pool of `threads` threads in all, the caller included (so 1 starts
 * none and runs every job inline), 1 <= threads <= POOL_MAX_THREADS. NULL with msg set
 * when threads is out of range or a thread cannot be started. */
pool_t *pool_create(uint32_t threads, ph_msg *msg);

/* pool_destroy stops and joins the workers; harmless on NULL. */
void pool_destroy(pool_t *p);

/* pool_threads returns the pool's thread count (1 for NULL). */
uint32_t pool_threads(const pool_t *p);

/* pool_run runs fn(ctx, i, thread) for every i in [0, items) and returns when all are
 * done. With a NULL pool it runs them in order on the caller. Not reentrant: one job at
 * a time, from one thread. */
void pool_run(pool_t *p, pool_fn fn, void *ctx, uint32_t items);

/* pool_online_cpus returns the number of online CPUs (at least 1, at most
 * POOL_MAX_THREADS). */
uint32_t pool_online_cpus(void);

#endif
