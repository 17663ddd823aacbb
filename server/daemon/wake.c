/* wake.c - the watcher thread of wake.h. */
#include "wake.h"

#include <errno.h>
#include <poll.h>
#include <pthread.h>
#include <signal.h>
#include <stdatomic.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <sys/eventfd.h>
#include <unistd.h>

/* IDLE and FIRED: the watcher waits for wake_arm on ctl; ARMED: it polls the fds too. */
enum { WAKE_IDLE, WAKE_ARMED, WAKE_FIRED };

struct wake {
    int fds[WAKE_MAX_FDS];
    int n;
    int ctl; /* eventfd: wake_arm and wake_destroy write it */
    atomic_int state;
    atomic_bool quit;
    pthread_t tid;
};

static void drain(int fd)
{
    eventfd_t v;
    (void)eventfd_read(fd, &v); /* non-blocking: EAGAIN when already drained */
}

/* wait_armed blocks until the loop arms the watcher; false when it must stop. */
static bool wait_armed(struct wake *w)
{
    while (!atomic_load(&w->quit) && atomic_load(&w->state) != WAKE_ARMED) {
        struct pollfd p = {w->ctl, POLLIN, 0};
        if (poll(&p, 1, -1) > 0)
            drain(w->ctl);
    }
    return !atomic_load(&w->quit);
}

/* watch polls the descriptors and ctl; true when a descriptor is readable (or in
 * error: the loop's own poll will say what). */
static bool watch(struct wake *w)
{
    struct pollfd p[WAKE_MAX_FDS + 1];
    for (int i = 0; i < w->n; i++)
        p[i] = (struct pollfd){w->fds[i], POLLIN, 0};
    p[w->n] = (struct pollfd){w->ctl, POLLIN, 0};
    if (poll(p, (nfds_t)w->n + 1, -1) <= 0)
        return false; /* EINTR: look again */
    if (p[w->n].revents)
        drain(w->ctl);
    for (int i = 0; i < w->n; i++)
        if (p[i].revents)
            return true;
    return false;
}

static void *watcher_main(void *arg)
{
    struct wake *w = arg;
    while (wait_armed(w))
        if (watch(w)) {
            int armed = WAKE_ARMED;
            /* Not a plain store: the loop may have armed again meanwhile. */
            atomic_compare_exchange_strong(&w->state, &armed, WAKE_FIRED);
        }
    return NULL;
}

wake_t *wake_create(const int *fds, int n, ph_msg *msg)
{
    if (n < 1 || n > WAKE_MAX_FDS) {
        ph_fail(msg, PH_EINVAL, "a watcher takes 1 to %d descriptors, not %d", WAKE_MAX_FDS, n);
        return NULL;
    }
    struct wake *w = calloc(1, sizeof *w);
    if (!w || (w->ctl = eventfd(0, EFD_CLOEXEC | EFD_NONBLOCK)) < 0) {
        ph_fail(msg, PH_ENOMEM, "cannot create the socket watcher: %s", strerror(errno));
        free(w);
        return NULL;
    }
    memcpy(w->fds, fds, (size_t)n * sizeof *fds);
    w->n = n;
    atomic_init(&w->state, WAKE_IDLE);
    atomic_init(&w->quit, false);
    /* No signal is the watcher's: the daemon's go to its signal thread (sig.h). */
    sigset_t all, old;
    sigfillset(&all);
    pthread_sigmask(SIG_SETMASK, &all, &old);
    int rc = pthread_create(&w->tid, NULL, watcher_main, w);
    pthread_sigmask(SIG_SETMASK, &old, NULL);
    if (rc != 0) {
        ph_fail(msg, PH_ENOMEM, "cannot start the socket watcher: %s", strerror(rc));
        close(w->ctl);
        free(w);
        return NULL;
    }
    return w;
}

void wake_destroy(wake_t *w)
{
    if (!w)
        return;
    atomic_store(&w->quit, true);
    (void)eventfd_write(w->ctl, 1);
    pthread_join(w->tid, NULL);
    close(w->ctl);
    free(w);
}

void wake_arm(wake_t *w)
{
    if (atomic_exchange(&w->state, WAKE_ARMED) != WAKE_ARMED)
        (void)eventfd_write(w->ctl, 1);
}

void wake_disarm(wake_t *w)
{
    int armed = WAKE_ARMED;
    /* The watcher, still in its poll, finds the state changed when it next wakes. */
    atomic_compare_exchange_strong(&w->state, &armed, WAKE_IDLE);
}

bool wake_quiet(const wake_t *w)
{
    return atomic_load(&w->state) == WAKE_ARMED;
}
