/* sig.c - the signal thread (sig.h). */
#define _GNU_SOURCE /* pthread_setname_np */
#include "sig.h"
#include "log.h"

#include <pthread.h>
#include <signal.h>
#include <stdatomic.h>
#include <string.h>

static atomic_bool serving, stop, hup;

/* Never runs (the signals are blocked): installed so that an inherited SIG_IGN (nohup,
 * a shell's background job) is undone, since an ignored signal is never delivered. */
static void on_signal(int sig)
{
    (void)sig;
}

static void stop_set(sigset_t *set)
{
    sigemptyset(set);
    sigaddset(set, SIGHUP);
    sigaddset(set, SIGINT);
    sigaddset(set, SIGTERM);
}

/* die_by ends the process by sig's default action, as if no one had caught it (a
 * supervisor sees the signal in the exit status, as before the daemon served). */
static void die_by(int sig)
{
    signal(sig, SIG_DFL);
    sigset_t one;
    sigemptyset(&one);
    sigaddset(&one, sig);
    pthread_sigmask(SIG_UNBLOCK, &one, NULL);
    pthread_kill(pthread_self(), sig);
}

/* insist ends a daemon that a SIGINT asked to stop and that is still stopping (a large
 * world's last snapshot, say), as Redis does on Ctrl-C twice. Nothing acknowledged is
 * lost: each command was written to the journal before its reply (and a clean stop's
 * snapshot only saves the next start replaying it); the replies still owed are not sent.
 * A second SIGTERM still waits: a supervisor that means it follows with SIGKILL. */
static void insist(void)
{
    log_warn("SIGINT again while stopping: ending now, without the stop's snapshot (the "
             "next start replays the journal)");
    die_by(SIGINT);
}

static void *signal_main(void *unused)
{
    (void)unused;
    pthread_setname_np(pthread_self(), "signals"); /* sigwait unblocks them: tell it apart */
    sigset_t set;
    stop_set(&set);
    for (;;) {
        int sig;
        if (sigwait(&set, &sig) != 0)
            continue;
        if (sig == SIGHUP)
            atomic_store(&hup, true);
        else if (!atomic_load(&serving))
            die_by(sig);
        else if (atomic_exchange(&stop, true) && sig == SIGINT)
            insist();
    }
    return NULL;
}

ph_err sig_start(ph_msg *msg)
{
    sigset_t set;
    stop_set(&set);
    pthread_sigmask(SIG_BLOCK, &set, NULL);
    signal(SIGHUP, on_signal);
    signal(SIGINT, on_signal);
    signal(SIGTERM, on_signal);
    signal(SIGPIPE, SIG_IGN);
    pthread_t tid;
    pthread_attr_t attr;
    int rc = pthread_attr_init(&attr);
    if (!rc) {
        pthread_attr_setdetachstate(&attr, PTHREAD_CREATE_DETACHED);
        rc = pthread_create(&tid, &attr, signal_main, NULL);
        pthread_attr_destroy(&attr);
    }
    if (rc)
        return ph_fail(msg, PH_EIO, "cannot start the signal thread: %s", strerror(rc));
    return PH_OK;
}

void sig_serving(void)
{
    atomic_store(&serving, true);
}

bool sig_stop_requested(void)
{
    return atomic_load_explicit(&stop, memory_order_relaxed);
}

bool sig_hup_taken(void)
{
    return atomic_exchange(&hup, false);
}
