/* sig.h - the daemon's signals, taken by a thread of their own.
 *
 * A handler interrupts whatever system call its thread is in, and libzmq fails a send
 * with EINTR: a SIGHUP storm left 1 request in 4,000 to 9,000 unanswered, and a SIGTERM
 * could drop the reply being sent as the daemon stopped. So SIGHUP, SIGINT and SIGTERM
 * are blocked in every thread (sig_start runs before any thread is made, and threads
 * inherit the mask), and one thread takes them with sigwait(2) and raises flags the loop
 * reads: no system call of any other thread is ever interrupted.
 *
 * Until the daemon serves (sig_serving), a stop signal does what its default action
 * does, at once: a long recovery at start-up is cut short as before. Serving, it asks
 * the loop to stop; a SIGINT again while it stops ends it at once, by its default action
 * (a SIGTERM again does nothing more). A signal sent to one thread
 * (tgkill) stays pending there, never taken: kill(2) and supervisors send to the
 * process. */
#ifndef SIG_H
#define SIG_H

#include "ph_err.h"

#include <stdbool.h>

/* sig_start blocks the three signals in the calling thread, ignores SIGPIPE and starts
 * the signal thread. Call it before any other thread starts. */
ph_err sig_start(ph_msg *msg);

/* sig_serving: from now on SIGINT and SIGTERM ask the loop to stop (sig_stop_requested). */
void sig_serving(void);

/* sig_stop_requested: a SIGINT or SIGTERM came since sig_serving. */
bool sig_stop_requested(void);

/* sig_hup_taken takes a SIGHUP that came since the last call; several count as one. */
bool sig_hup_taken(void);

#endif
