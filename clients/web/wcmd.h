/* wcmd.h - physarum-web's calls to the daemon: one worker thread with one command link
 * (a DEALER, CURVE as physarum-ctl has it), so that a slow reply (a long `step`) never
 * stalls the WebSocket loop and the frames of the other browsers.
 *
 * Calls are pipelined: each is sent the moment it is submitted, tagged with an id of
 * the link's (the browser's own "id" is kept inside it and given back in the reply),
 * and its reply is matched by that id, so one browser's slow calls delay no other's:
 * the daemon serves other commands between the steps it runs. At most max_waiting are
 * held at once (the caller bounds each browser's share). Each reply, or the reason there
 * is none (refused, no daemon, or no answer to this call within timeout_ms while the
 * daemon answers others), comes back through wcmd_take, and the worker calls wake (from
 * its own thread) whenever one is ready. A reply that comes after its call was given up
 * on is dropped.
 */
#ifndef WCMD_H
#define WCMD_H

#include "phc.h"

#include <stdbool.h>
#include <stdint.h>

typedef struct wcmd wcmd;

/* The conn of the bridge's own calls: their reply comes as the map, not as JSON. */
#define WCMD_OWN 0

typedef struct {
    uint64_t conn;  /* as given to wcmd_submit */
    uint32_t call;  /* as given to wcmd_submit */
    bool ok;        /* true: json holds the daemon's reply (any "ok" value) */
    char *json;     /* the reply as JSON text (caller frees), when ok */
    size_t len;
    phc_reply *reply; /* instead of json for conn WCMD_OWN (caller frees) */
    char why[300];  /* when !ok: why there is no reply */
} wcmd_done;

/* wcmd_create opens the link and starts the worker; NULL with msg on bad keys or
 * endpoint. wcmd_destroy(NULL) is harmless; it waits for the call running. */
wcmd *wcmd_create(const phc_link_opts *o, long timeout_ms, size_t max_waiting,
                  void (*wake)(void *), void *wake_u, ph_msg *msg);
void wcmd_destroy(wcmd *w);

/* wcmd_submit queues req (wcmd owns it from here, in every case); false when
 * max_waiting calls are already waiting. */
bool wcmd_submit(wcmd *w, uint64_t conn, uint32_t call, phc_req *req);

/* wcmd_take moves one finished call into out; false when none is finished. */
bool wcmd_take(wcmd *w, wcmd_done *out);

/* wcmd_waiting counts the calls queued, running, or finished and not yet taken. */
size_t wcmd_waiting(wcmd *w);

#endif
