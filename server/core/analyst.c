/* analyst.c - the analysis thread of analyst.h. */
#include "analyst.h"

#include "pool.h"

#include <pthread.h>
#include <signal.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

/* The copy: each buffer grows to the largest view seen and is kept, so that a steady
 * world copies into memory already mapped (a fresh 34 MB would fault page by page). */
typedef struct {
    uint8_t *cell;
    float *trail;
    size_t cells_cap; /* grid entries, border included */
    sim_particle *p;
    size_t np_cap;
    sim_view v; /* the copy's view: the original's with its pointers into the buffers */
    bool taken; /* v is a whole copy */
} copy;

struct analyst {
    pthread_mutex_t mu;
    pthread_cond_t cv; /* a job came, a job is done, or quit */
    bool started;      /* the thread runs */
    bool busy, ready, quit;
    blob_tracker *t;
    copy c;
    ph_err result;
    double seconds;
    pthread_t tid;
};

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static void *analyst_main(void *arg)
{
    analyst_t *a = arg;
    /* Nicer than the stepping thread: the loop's requests come first. Not SCHED_IDLE, as
     * the pool's workers are (pool.c, idle_priority): an analysis must end, and beside
     * two CPU-bound processes a SCHED_IDLE analysis thread published nothing in 20 s. */
    pool_lower_priority();
    pthread_mutex_lock(&a->mu);
    for (;;) {
        while (!a->quit && !(a->busy && !a->ready))
            pthread_cond_wait(&a->cv, &a->mu);
        if (a->quit)
            break;
        pthread_mutex_unlock(&a->mu);
        double t0 = now_s();
        ph_err e = blob_analyze(a->t, &a->c.v);
        double took = now_s() - t0;
        pthread_mutex_lock(&a->mu);
        a->result = e, a->seconds = took, a->ready = true;
        pthread_cond_broadcast(&a->cv);
    }
    pthread_mutex_unlock(&a->mu);
    return NULL;
}

analyst_t *analyst_create(void)
{
    analyst_t *a = calloc(1, sizeof *a);
    if (!a)
        return NULL;
    pthread_mutex_init(&a->mu, NULL);
    pthread_cond_init(&a->cv, NULL);
    return a;
}

void analyst_destroy(analyst_t *a)
{
    if (!a)
        return;
    analyst_finish(a, NULL);
    if (a->started) {
        pthread_mutex_lock(&a->mu);
        a->quit = true;
        pthread_cond_broadcast(&a->cv);
        pthread_mutex_unlock(&a->mu);
        pthread_join(a->tid, NULL);
    }
    pthread_cond_destroy(&a->cv);
    pthread_mutex_destroy(&a->mu);
    free(a->c.cell), free(a->c.trail), free(a->c.p);
    free(a);
}

/* reserve grows the copy's buffers to hold v; false on no memory (the old ones stay). */
static bool reserve(copy *c, size_t cells, size_t np)
{
    if (cells > c->cells_cap) {
        uint8_t *cell = malloc(cells);
        float *trail = malloc(cells * sizeof *trail);
        if (!cell || !trail) {
            free(cell), free(trail);
            return false;
        }
        free(c->cell), free(c->trail);
        c->cell = cell, c->trail = trail, c->cells_cap = cells;
    }
    if (np > c->np_cap) {
        sim_particle *p = malloc(np * sizeof *p);
        if (!p)
            return false;
        free(c->p);
        c->p = p, c->np_cap = np;
    }
    return true;
}

/* take copies the view's grids (border included: sim_view_index reaches into it) and
 * its particles. */
static bool take(copy *c, const sim_view *v)
{
    size_t cells = (size_t)v->stride * ((size_t)v->h + 2 * SIM_BORDER);
    c->taken = false;
    if (!reserve(c, cells, v->n ? v->n : 1))
        return false;
    memcpy(c->cell, v->cell, cells);
    memcpy(c->trail, v->trail, cells * sizeof *c->trail);
    if (v->n) /* a world of no particles may have no array: memcpy from NULL is undefined */
        memcpy(c->p, v->p, (size_t)v->n * sizeof *c->p);
    c->v = *v;
    c->v.cell = c->cell, c->v.trail = c->trail, c->v.p = c->p;
    c->taken = true;
    return true;
}

/* launch starts the thread with its signals blocked: no signal is a background thread's
 * to take (the daemon's go to a thread of their own). */
static bool launch(analyst_t *a)
{
    sigset_t all, old;
    sigfillset(&all);
    pthread_sigmask(SIG_SETMASK, &all, &old);
    a->started = pthread_create(&a->tid, NULL, analyst_main, a) == 0;
    pthread_sigmask(SIG_SETMASK, &old, NULL);
    return a->started;
}

ph_err analyst_start(analyst_t *a, blob_tracker *t, const sim_view *v, ph_msg *msg)
{
    if (a->busy)
        return ph_fail(msg, PH_EINVAL, "an analysis is already under way");
    if (!take(&a->c, v))
        return ph_fail(msg, PH_ENOMEM, "no memory for a copy of the %dx%d world to analyse",
                       v->w, v->h);
    if (!a->started && !launch(a))
        return ph_fail(msg, PH_ENOMEM, "cannot start the analysis thread");
    pthread_mutex_lock(&a->mu);
    a->t = t, a->busy = true, a->ready = false;
    pthread_cond_broadcast(&a->cv);
    pthread_mutex_unlock(&a->mu);
    return PH_OK;
}

bool analyst_busy(const analyst_t *a)
{
    return a->busy; /* only the owner's thread changes it */
}

bool analyst_ready(analyst_t *a)
{
    pthread_mutex_lock(&a->mu);
    bool ready = a->busy && a->ready;
    pthread_mutex_unlock(&a->mu);
    return ready;
}

ph_err analyst_finish(analyst_t *a, double *seconds)
{
    if (!a->busy)
        return PH_OK;
    pthread_mutex_lock(&a->mu);
    while (!a->ready)
        pthread_cond_wait(&a->cv, &a->mu);
    ph_err e = a->result;
    if (seconds)
        *seconds = a->seconds;
    a->busy = false, a->ready = false, a->t = NULL;
    pthread_mutex_unlock(&a->mu);
    return e;
}

ph_err analyst_again(analyst_t *a, blob_tracker *t)
{
    if (a->busy || !a->c.taken)
        return PH_EINVAL;
    return blob_analyze(t, &a->c.v);
}
