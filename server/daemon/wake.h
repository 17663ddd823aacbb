/* wake.h - a thread that watches descriptors for the loop, so that the loop need not.
 *
 * Polling the command socket is a system call, and on this project's VMs one system
 * call after each step makes the step itself slower (README, "The loop does not poll
 * when nothing has come"). A watcher
 * blocks in poll(2) on the descriptors libzmq signals with (ZMQ_FD) and raises a flag
 * the loop reads for free. The protocol:
 *
 *   - the loop polls for real, finds nothing, and arms the watcher (wake_arm);
 *   - while wake_quiet is true, nothing has become readable since: the loop may skip
 *     its poll;
 *   - once a descriptor is readable the watcher stops watching (it would see the same
 *     readiness again and again) until the loop has polled for real and armed it anew;
 *   - a real poll that found something disarms it (wake_disarm): the loop may have taken
 *     that readiness before the watcher saw it.
 *
 * The descriptors are level-triggered (eventfds), so readiness that comes between the
 * loop's poll and its wake_arm is seen as soon as the watcher looks. The watcher only
 * reads the flag's descriptors' state: it never reads them, so it takes nothing from
 * the socket's owner.
 */
#ifndef WAKE_H
#define WAKE_H

#include "ph_err.h"

#include <stdbool.h>

#define WAKE_MAX_FDS 4

typedef struct wake wake_t;

/* wake_create starts the watcher over fds[0..n), not armed; NULL with msg on failure.
 * The descriptors must stay open until wake_destroy. */
wake_t *wake_create(const int *fds, int n, ph_msg *msg);

/* wake_destroy stops the watcher and waits for it; NULL is ignored. */
void wake_destroy(wake_t *w);

/* wake_arm: the loop has polled and found nothing; tell it when a descriptor becomes
 * readable. Costs a system call only when the watcher was not already watching. */
void wake_arm(wake_t *w);

/* wake_disarm: the loop found something on its own; quiet no more until armed again. */
void wake_disarm(wake_t *w);

/* wake_quiet: armed, and no descriptor has become readable since. */
bool wake_quiet(const wake_t *w);

#endif
