/* wq.h - the bounded queue of what physarum-web has still to send to one browser.
 *
 * A browser is sent messages only as fast as its socket takes them (one per writeable
 * callback); what arrives meanwhile waits here, within two bounds that make a slow
 * browser cost a fixed amount of memory and nothing for the others:
 *   - each telemetry channel keeps at most its own cap of messages waiting (a flux frame
 *     waits alone: a newer one replaces it), the oldest of the channel dropped first;
 *   - all messages together stay within max_bytes and max_items: telemetry is dropped,
 *     oldest first, to make room; control messages (replies, statuses, the handshake)
 *     are never dropped, and when even they do not fit wq_push fails, and the caller
 *     closes the connection.
 * Each item holds its bytes after `pre` bytes of headroom (libwebsockets' LWS_PRE).
 */
#ifndef WQ_H
#define WQ_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define WQ_CONTROL (-1) /* the channel of messages that are never dropped */
#define WQ_MAX_CHANNELS 16

typedef struct wq wq;

typedef struct {
    uint8_t *buf; /* pre bytes of headroom, then len bytes */
    size_t len;
    bool binary;
    int chan; /* WQ_CONTROL or a channel in [0, WQ_MAX_CHANNELS) */
} wq_item;

/* wq_create makes an empty queue; NULL when out of memory. wq_destroy(NULL) is harmless. */
wq *wq_create(size_t pre, size_t max_items, size_t max_bytes);
void wq_destroy(wq *q);

/* wq_push appends head[0..hlen) + body[0..blen) as one message of channel chan, which
 * keeps at most chan_cap messages waiting. Returns false (and queues nothing) only when
 * a control message does not fit, or when out of memory. */
bool wq_push(wq *q, int chan, size_t chan_cap, bool binary, const void *head, size_t hlen,
             const void *body, size_t blen);

/* wq_front is the oldest message, NULL when empty; it stays valid until wq_pop. */
const wq_item *wq_front(const wq *q);
void wq_pop(wq *q);

/* wq_clear drops every message waiting, control messages too (the connection is being
 * closed: nothing more will be sent). */
void wq_clear(wq *q);

size_t wq_count(const wq *q);
size_t wq_bytes(const wq *q);

/* wq_dropped counts the telemetry messages dropped since the queue was made. */
uint64_t wq_dropped(const wq *q);

#endif
