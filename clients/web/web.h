/* web.h - what the parts of physarum-web share: the bridge's state, one per process.
 *
 *   web.c    options, start-up (the URL and its token, printed once), the main loop
 *   wsrv.c   libwebsockets: the page over HTTP, the Foxglove WebSocket, each browser's
 *            connection and queue, the admission checks (Origin, token, count)
 *   wtele.c  LCM in (through phc_subscribe's checked decoding), channel messages out,
 *            the annotations and the walls image
 *   wsp.c    the Foxglove protocol, with no I/O; wch.c the channels and their JSON;
 *   wq.c     a browser's bounded queue; wcmd.c the calls to the daemon, on a thread
 */
#ifndef WEB_H
#define WEB_H

#include "phc.h"
#include "wch.h"
#include "wcmd.h"
#include "wq.h"
#include "wsp.h"

#include <libwebsockets.h>
#include <stdbool.h>
#include <stdint.h>

#define WEB_MAX_ORIGINS 8
#define WEB_MAX_MESSAGE 65600  /* a browser's message: a 64 KiB request and its header */
#define WEB_QUEUE_ITEMS 256    /* messages waiting for one browser */
#define WEB_QUEUE_BYTES (8u << 20)
#define WEB_CALLS_PER_CONN 4   /* service calls one browser may have waiting */
#define WEB_CALLS_TOTAL 64     /* ... all browsers together */
#define WEB_MAX_REPLY (1u << 20) /* a daemon reply forwarded, as JSON */
#define WEB_MAX_SOCKETS 4096   /* connections lws may hold, HTTP and WebSocket */
#define WEB_FD_RESERVE 64      /* descriptors kept for all else (ZeroMQ, LCM, files) */
#define WEB_IDLE_S 5           /* a connection that sends no request is closed after */
/* What all browsers' messages of more than WEB_SHARED_FROM bytes may cost together, on top of
 * each one's own budget (wsp_conf: 50 units a second, 200 at once): CPU in the bridge
 * grows with a message's size, and 64 clients each within their own budget could still
 * take a core from the flux stream. Smaller messages never draw on it. */
#define WEB_SHARED_FROM 256
#define WEB_SHARED_BYTES_S (1u << 20)
#define WEB_SHARED_BURST (2u << 20)
/* What one browser's socket is read at: past it the bridge stops reading it (TCP holds
 * the rest) until the second's tick, as reading and unmasking cost CPU too: messages the
 * budget ignored were still read at 900 MB/s, a core. */
#define WEB_RX_BYTES_S (256u << 10)
#define WEB_RX_BURST (1u << 20)
/* ... counting each frame as this many bytes more than its payload (its header and its
 * handling), and at each tick the bytes of frames the bridge never sees (pings, pongs:
 * lws answers them) from the socket's own count, TCP_INFO. */
#define WEB_RX_FRAME_COST 64
#define WEB_RX_CHECK_US 100000
#define WEB_STATUS_CHAN WCH_N  /* the queue channel of error statuses (dropped, not fatal) */

typedef struct conn conn;

/* The latest message of a channel, for a browser that subscribes after it was sent. */
typedef struct {
    char *json;
    size_t len;
    uint64_t time_ns;
} web_cache;

typedef struct {
    /* options */
    char host[64];   /* numeric address to bind */
    int port;
    bool loopback;   /* host is a loopback address */
    bool read_only;
    const char *origins[WEB_MAX_ORIGINS]; /* --allow-origin */
    int norigins;
    int max_clients;
    unsigned max_sockets; /* what lws may hold (web.c fd_budget) */
    const char *page_dir, *lcm_url, *prefix;
    phc_link_opts link;
    double timeout_s;
    char token[33];  /* random at each start: required of every WebSocket */
    char session[20];

    /* running */
    struct lws_context *ctx;
    struct lws_vhost *vh;
    lcm_t *lcm;
    phc_sub *subs[5];
    wcmd *cmd;
    conn *conns;
    int nconns;
    uint64_t next_serial;
    web_cache cache[WCH_N];
    physarum_blobs_t *blobs;     /* the latest, for the annotations */
    physarum_stimuli_t *stimuli;
    wch_geom geom;               /* of the latest flux frame */
    bool have_geom;
    wch_geom walls_geom;         /* of the walls image asked for or held */
    bool walls_wanted;           /* ask the daemon for the walls again */
    bool walls_asked;            /* a walls call is on its way */
    double walls_at;             /* monotonic seconds of the last walls call */
    double tele_at;              /* monotonic seconds of the latest telemetry; 0: none */
    long refused_origin, refused_token, refused_full;
    double shared_left, shared_at; /* the shared budget: bytes left, when last filled */
} web;

/* ---- wsrv.c -------------------------------------------------------------------------- */

/* wsrv_start creates the lws context serving the page and the WebSocket; false with a
 * message on stderr when it cannot (the port is taken, the page is missing). */
bool wsrv_start(web *w);
void wsrv_stop(web *w);

/* wsrv_publish sends a channel message to every browser subscribed to it, and keeps it
 * as the channel's latest. */
void wsrv_publish(web *w, wch_id ch, char *json, size_t len);

/* wsrv_own_call queues a call of the bridge's own (its reply goes to wtele_reply). */
bool wsrv_own_call(web *w, uint32_t call, phc_req *req);

/* wsrv_tick runs once a second: the bridge channel, drop reports. */
void wsrv_tick(web *w);

/* ---- wtele.c ------------------------------------------------------------------------- */

/* wtele_start subscribes to the daemon's channels and adds LCM's descriptor to the
 * loop; false with a message on stderr when LCM cannot start. */
bool wtele_start(web *w);
void wtele_stop(web *w);

/* wtele_handle reads what LCM has received (called when its descriptor is readable). */
void wtele_handle(web *w);

/* wtele_reply takes the reply to one of the bridge's own calls (reply may be NULL). */
void wtele_reply(web *w, uint32_t call, const phc_reply *reply, const char *why);

/* wtele_cancel stops the timers of paced channels (before the lws context goes). */
void wtele_cancel(web *w);

/* wtele_tick asks for the walls when they are wanted. */
void wtele_tick(web *w);

/* web_now is monotonic seconds; web_wall_ns the wall clock in nanoseconds. */
double web_now(void);
uint64_t web_wall_ns(void);

#endif
