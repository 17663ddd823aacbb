/* wcmd.c - the command worker of physarum-web (wcmd.h): a queue in, a queue out, one
 * thread between them holding the only phc_link. */
#include "wcmd.h"

#include <pthread.h>
#include <signal.h>
#include <stdlib.h>
#include <string.h>

typedef struct job {
    uint64_t conn;
    uint32_t call;
    phc_req *req;
    wcmd_done done;
    struct job *next;
} job;

typedef struct {
    job *head, *tail;
    size_t n;
} jobs;

struct wcmd {
    phc_link_opts opts;
    char *endpoint, *name, *server_key, *key; /* the copies opts points into */
    phc_link *link;
    long timeout_ms;
    size_t max_waiting;
    void (*wake)(void *);
    void *wake_u;
    pthread_t thread;
    pthread_mutex_t mu;
    pthread_cond_t cv;
    jobs in, out;
    size_t running;
    bool stop, started;
};

static void push(jobs *q, job *j)
{
    j->next = NULL;
    if (q->tail)
        q->tail->next = j;
    else
        q->head = j;
    q->tail = j;
    q->n++;
}

static job *pop(jobs *q)
{
    job *j = q->head;
    if (j && !(q->head = j->next))
        q->tail = NULL;
    q->n -= j != NULL;
    return j;
}

static void free_jobs(jobs *q)
{
    job *j;
    while ((j = pop(q))) {
        phc_req_free(j->req);
        free(j->done.json);
        phc_reply_free(j->done.reply);
        free(j);
    }
}

/* run makes one call; the link is remade after a call that got no reply. */
static void run(wcmd *w, job *j)
{
    phc_reply *reply = NULL;
    ph_msg why;
    if (!w->link) /* the last reopen failed: try again, for this call */
        w->link = phc_link_open(&w->opts, &why);
    ph_err e = w->link ? phc_call(w->link, j->req, w->timeout_ms, &reply, &why)
                       : ph_fail(&why, PH_EIO, "no link to the daemon");
    j->done.conn = j->conn, j->done.call = j->call;
    if (e == PH_OK && j->conn == WCMD_OWN) {
        j->done.reply = reply, j->done.ok = true;
        reply = NULL;
    } else if (e == PH_OK && (j->done.json = phc_json_text(phc_reply_map(reply), &j->done.len))) {
        j->done.ok = true;
    } else {
        snprintf(j->done.why, sizeof j->done.why, "%s",
                 e == PH_OK ? "out of memory for the reply" : why.text);
    }
    phc_reply_free(reply);
    if (e == PH_EIO || e == PH_EFORMAT) {
        phc_link_close(w->link);
        w->link = phc_link_open(&w->opts, &why);
    }
}

static void *worker(void *arg)
{
    wcmd *w = arg;
    pthread_mutex_lock(&w->mu);
    for (;;) {
        while (!w->stop && !w->in.head)
            pthread_cond_wait(&w->cv, &w->mu);
        if (w->stop)
            break;
        job *j = pop(&w->in);
        w->running = 1;
        pthread_mutex_unlock(&w->mu);
        run(w, j);
        phc_req_free(j->req);
        j->req = NULL;
        pthread_mutex_lock(&w->mu);
        w->running = 0;
        push(&w->out, j);
        pthread_mutex_unlock(&w->mu);
        w->wake(w->wake_u);
        pthread_mutex_lock(&w->mu);
    }
    pthread_mutex_unlock(&w->mu);
    return NULL;
}

static char *dup_or_null(const char *s)
{
    return s ? strdup(s) : NULL;
}

wcmd *wcmd_create(const phc_link_opts *o, long timeout_ms, size_t max_waiting,
                  void (*wake)(void *), void *wake_u, ph_msg *msg)
{
    wcmd *w = calloc(1, sizeof *w);
    if (!w) {
        ph_fail(msg, PH_ENOMEM, "no memory");
        return NULL;
    }
    w->endpoint = dup_or_null(o->endpoint), w->name = dup_or_null(o->name);
    w->server_key = dup_or_null(o->server_key), w->key = dup_or_null(o->key);
    w->opts = (phc_link_opts){w->endpoint, w->name, w->server_key, w->key, false};
    w->timeout_ms = timeout_ms, w->max_waiting = max_waiting;
    w->wake = wake, w->wake_u = wake_u;
    pthread_mutex_init(&w->mu, NULL);
    pthread_cond_init(&w->cv, NULL);
    if (!(w->link = phc_link_open(&w->opts, msg))) {
        wcmd_destroy(w);
        return NULL;
    }
    /* Signals are the main loop's: the worker never takes SIGINT or SIGTERM. */
    sigset_t all, old;
    sigfillset(&all);
    pthread_sigmask(SIG_BLOCK, &all, &old);
    w->started = pthread_create(&w->thread, NULL, worker, w) == 0;
    pthread_sigmask(SIG_SETMASK, &old, NULL);
    if (!w->started) {
        ph_fail(msg, PH_ENOMEM, "cannot start the command thread");
        wcmd_destroy(w);
        return NULL;
    }
    return w;
}

void wcmd_destroy(wcmd *w)
{
    if (!w)
        return;
    if (w->started) {
        pthread_mutex_lock(&w->mu);
        w->stop = true;
        pthread_cond_signal(&w->cv);
        pthread_mutex_unlock(&w->mu);
        pthread_join(w->thread, NULL);
    }
    free_jobs(&w->in);
    free_jobs(&w->out);
    phc_link_close(w->link);
    pthread_mutex_destroy(&w->mu);
    pthread_cond_destroy(&w->cv);
    free(w->endpoint), free(w->name), free(w->server_key), free(w->key);
    free(w);
}

bool wcmd_submit(wcmd *w, uint64_t conn, uint32_t call, phc_req *req)
{
    job *j = calloc(1, sizeof *j);
    pthread_mutex_lock(&w->mu);
    bool room = j && w->in.n + w->running + w->out.n < w->max_waiting;
    if (room) {
        *j = (job){conn, call, req, {0}, NULL};
        push(&w->in, j);
        pthread_cond_signal(&w->cv);
    }
    pthread_mutex_unlock(&w->mu);
    if (!room) {
        free(j);
        phc_req_free(req);
    }
    return room;
}

bool wcmd_take(wcmd *w, wcmd_done *out)
{
    pthread_mutex_lock(&w->mu);
    job *j = pop(&w->out);
    pthread_mutex_unlock(&w->mu);
    if (!j)
        return false;
    *out = j->done;
    free(j);
    return true;
}

size_t wcmd_waiting(wcmd *w)
{
    pthread_mutex_lock(&w->mu);
    size_t n = w->in.n + w->running + w->out.n;
    pthread_mutex_unlock(&w->mu);
    return n;
}
