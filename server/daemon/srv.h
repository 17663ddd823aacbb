/* srv.h - the command endpoint: a ZeroMQ ROUTER socket serving any number of clients.
 *
 * Each request (a REQ client's [identity, "", body] or a DEALER's [identity, body]) is
 * answered exactly once, with the same envelope. Lockstep step requests wait in a queue,
 * capped in total and per client, that clients take turns in; the main loop runs their
 * steps and srv_stepped answers them when done. A connection's queued steps are dropped
 * when it closes. Connections are capped and measured by conn.h.
 */
#ifndef SRV_H
#define SRV_H

#include "config.h"
#include "physd.h"

#include <stdbool.h>

typedef struct srv srv_t;

/* srv_create binds cfg->endpoint; NULL with msg naming the endpoint on failure (e.g. the
 * port is in use). */
srv_t *srv_create(const cfg_t *cfg, ph_msg *msg);
void srv_destroy(srv_t *s);

/* srv_poll waits up to timeout_ms (0 = do not wait) for requests and handles those that
 * have arrived, until budget_s seconds are spent or a batch limit is reached, so that a
 * flood of requests cannot stop the model. */
void srv_poll(srv_t *s, physd *d, long timeout_ms, double budget_s);

/* srv_want_step tells whether a queued step request needs another step. */
bool srv_want_step(const srv_t *s);

/* srv_stepped counts one step against the head of the queue and answers it when done. */
void srv_stepped(srv_t *s, physd *d);

/* srv_drain answers every queued step request with an error (at shutdown or reset). */
void srv_drain(srv_t *s, physd *d, const char *why);

/* srv_get_stats: connections, what they hold, and the step queue (status reports it). */
physd_net srv_get_stats(const srv_t *s);

/* srv_clients returns the number of clients heard from in the last 60 seconds. */
uint32_t srv_clients(srv_t *s);

#endif
