/* wq.c - a browser's outgoing messages, bounded per channel and in all (wq.h). The
 * queue is short (tens of items), so it is an array kept in order, and a drop from its
 * middle is a memmove. */
#include "wq.h"

#include <stdlib.h>
#include <string.h>

struct wq {
    size_t pre, max_items, max_bytes;
    wq_item *items; /* [0, n) oldest first */
    size_t n, bytes;
    size_t per_chan[WQ_MAX_CHANNELS];
    uint64_t dropped;
};

wq *wq_create(size_t pre, size_t max_items, size_t max_bytes)
{
    wq *q = calloc(1, sizeof *q);
    if (!q || !max_items || !(q->items = calloc(max_items, sizeof *q->items))) {
        free(q);
        return NULL;
    }
    q->pre = pre, q->max_items = max_items, q->max_bytes = max_bytes;
    return q;
}

void wq_destroy(wq *q)
{
    if (!q)
        return;
    for (size_t i = 0; i < q->n; i++)
        free(q->items[i].buf);
    free(q->items);
    free(q);
}

void wq_clear(wq *q)
{
    for (size_t i = 0; i < q->n; i++)
        free(q->items[i].buf);
    q->n = q->bytes = 0;
    memset(q->per_chan, 0, sizeof q->per_chan);
}

static void drop_at(wq *q, size_t i)
{
    wq_item *it = &q->items[i];
    if (it->chan != WQ_CONTROL) {
        q->per_chan[it->chan]--;
        q->dropped++;
    }
    q->bytes -= it->len;
    free(it->buf);
    memmove(it, it + 1, (q->n - i - 1) * sizeof *it);
    q->n--;
}

/* oldest_of is the index of the oldest message of chan (any telemetry channel when
 * chan is WQ_CONTROL), or n when there is none. (A message handed to libwebsockets is
 * popped at once: lws keeps what the socket did not take, so none here is half sent.) */
static size_t oldest_of(const wq *q, int chan)
{
    for (size_t i = 0; i < q->n; i++)
        if (q->items[i].chan != WQ_CONTROL && (chan == WQ_CONTROL || q->items[i].chan == chan))
            return i;
    return q->n;
}

/* make_room drops telemetry until len more bytes and one more item fit. */
static bool make_room(wq *q, size_t len)
{
    while (q->n >= q->max_items || q->bytes + len > q->max_bytes) {
        size_t i = oldest_of(q, WQ_CONTROL);
        if (i == q->n)
            return false;
        drop_at(q, i);
    }
    return true;
}

bool wq_push(wq *q, int chan, size_t chan_cap, bool binary, const void *head, size_t hlen,
             const void *body, size_t blen)
{
    bool control = chan == WQ_CONTROL;
    size_t len = hlen + blen;
    if (!control && (chan < 0 || chan >= WQ_MAX_CHANNELS))
        return false;
    if (!control && chan_cap == 0) {
        q->dropped++;
        return true;
    }
    while (!control && q->per_chan[chan] >= chan_cap) {
        size_t i = oldest_of(q, chan);
        if (i == q->n)
            break;
        drop_at(q, i);
    }
    if (len > q->max_bytes || !make_room(q, len)) {
        if (control)
            return false;
        q->dropped++; /* telemetry that cannot fit even alone is this one dropped */
        return true;
    }
    uint8_t *buf = malloc(q->pre + len + 1);
    if (!buf)
        return control ? false : (q->dropped++, true);
    if (hlen)
        memcpy(buf + q->pre, head, hlen);
    if (blen)
        memcpy(buf + q->pre + hlen, body, blen);
    q->items[q->n++] = (wq_item){buf, len, binary, chan};
    q->bytes += len;
    if (!control)
        q->per_chan[chan]++;
    return true;
}

const wq_item *wq_front(const wq *q)
{
    return q->n ? &q->items[0] : NULL;
}

void wq_pop(wq *q)
{
    if (!q->n)
        return;
    wq_item *it = &q->items[0];
    if (it->chan != WQ_CONTROL)
        q->per_chan[it->chan]--;
    q->bytes -= it->len;
    free(it->buf);
    memmove(it, it + 1, (q->n - 1) * sizeof *it);
    q->n--;
}

size_t wq_count(const wq *q)
{
    return q->n;
}

size_t wq_bytes(const wq *q)
{
    return q->bytes;
}

uint64_t wq_dropped(const wq *q)
{
    return q->dropped;
}
