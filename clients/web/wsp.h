/* wsp.h - the Foxglove WebSocket protocol v1 (subprotocol foxglove.websocket.v1), as
 * physarum-web speaks it: what a client may send, checked and turned into actions, and
 * the server's messages.
 *
 * A session is one client's protocol state: its subscriptions and its message budget
 * (counted in cost, which grows with a message's size: wsp_conf).
 * wsp_handle takes one whole message from the client, never trusts it, and answers
 * every fault with a clear status (or, for a service call, a serviceCallFailure) naming
 * what is wrong; nothing it is given can make it hold more than a fixed amount. It does
 * no I/O: replies go through the wsp_out callbacks, so a fuzzer drives it alone
 * (tests/fuzz/fuzz_web.c).
 *
 * Offered: channels (subscribe, unsubscribe) and one service, WSP_SERVICE_ID
 * "/physarum/command": a JSON request of msgs/PROTOCOL.md in, the daemon's reply as
 * JSON out. Not offered: clientPublish, parameters, time, connectionGraph, assets.
 */
#ifndef WSP_H
#define WSP_H

#include "phc.h"

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define WSP_SUBPROTOCOL "foxglove.websocket.v1"
#define WSP_SERVICE_ID 1u
#define WSP_SERVICE_NAME "/physarum/command"
#define WSP_DATA_HEADER 13     /* opcode, subscription id, timestamp */
#define WSP_RESPONSE_HEADER 17 /* opcode, service id, call id, encoding length, "json" */

enum { WSP_INFO = 0, WSP_WARNING = 1, WSP_ERROR = 2 };

typedef struct {
    unsigned nchannels; /* channel ids 1..nchannels exist */
    bool read_only;     /* the service takes queries only (status, get, list, blobs) */
    size_t max_message; /* bytes; a larger message is refused */
    /* the budget: units a second a client may spend on average, and at once; a message
     * costs 1 + its length / WSP_COST_BYTES units */
    double rate, burst;
} wsp_conf;

#define WSP_COST_BYTES 1024

typedef struct {
    /* status: a status message for this client (level WSP_*). */
    void (*status)(void *u, int level, const char *text);
    /* failure: a serviceCallFailure for call_id. */
    void (*failure)(void *u, uint32_t call_id, const char *text);
    /* call: the request of call_id for the daemon; the callee owns req in every case.
     * false, with why, when it cannot be taken now (the reply is then a failure). */
    bool (*call)(void *u, uint32_t call_id, phc_req *req, char *why, size_t cap);
    /* subscribed: channel was just subscribed as sub (to send it the latest at once);
     * may be NULL. */
    void (*subscribed)(void *u, unsigned channel, uint32_t sub);
} wsp_out;

typedef struct wsp_sess wsp_sess;

/* wsp_create makes a session with no subscriptions; NULL when out of memory.
 * wsp_destroy(NULL) is harmless. */
wsp_sess *wsp_create(const wsp_conf *c);
void wsp_destroy(wsp_sess *s);

/* wsp_handle acts on one message of the client (binary or text), received at now_s
 * (seconds, any monotonic clock). */
void wsp_handle(wsp_sess *s, double now_s, bool binary, const void *data, size_t len,
                const wsp_out *o, void *u);

/* wsp_subscription: true, with its subscription id, when channel is subscribed. */
bool wsp_subscription(const wsp_sess *s, unsigned channel, uint32_t *sub);

/* wsp_ignored counts the messages ignored for going over the rate. */
uint64_t wsp_ignored(const wsp_sess *s);

/* ---- the server's messages (JSON texts the caller frees; NULL when out of memory) -- */

/* wsp_server_info: name, the services capability, supportedEncodings ["json"], and
 * metadata (read_only, the daemon's endpoint) and a sessionId. */
char *wsp_server_info(const char *name, bool read_only, const char *endpoint,
                      const char *session_id);
char *wsp_advertise_services(bool read_only);
char *wsp_status(int level, const char *text, const char *id);
char *wsp_call_failure(uint32_t call_id, const char *text);

/* wsp_data_header writes a Message Data header; wsp_response_header a Service Call
 * Response header (encoding "json"). Each returns its length. */
size_t wsp_data_header(uint8_t out[WSP_DATA_HEADER], uint32_t sub, uint64_t time_ns);
size_t wsp_response_header(uint8_t out[WSP_RESPONSE_HEADER], uint32_t call_id);

#endif
