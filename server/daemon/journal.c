/* journal.c - laying out and reading journal records (journal.h, msgs/SNAPSHOT.md). */
#include "journal.h"
#include "snap.h"

#include <string.h>

/* How far past a bad record recovery looks for a good one, to tell damage in the middle
 * (good records follow) from a torn tail (nothing does); and how many bytes it may
 * checksum doing so. */
#define RESYNC_WINDOW ((size_t)1 << 20)
#define RESYNC_BUDGET ((size_t)256 << 20)


/* Header offsets. */
enum { H_VERSION = 8, H_BYTES = 12, H_GEN = 16, H_TICKS = 24, H_STEP = 32, H_CONFIG = 40,
       H_INSTANCE = 48, H_PREV = 56, H_FLAGS = 64, H_CRC = 68 };

void journal_header_write(const journal_header *h, uint8_t *out)
{
    memset(out, 0, JOURNAL_HEADER_BYTES);
    memcpy(out, JOURNAL_MAGIC, 8);
    snap_put_le(out + H_VERSION, JOURNAL_VERSION, 4);
    snap_put_le(out + H_BYTES, JOURNAL_HEADER_BYTES, 4);
    snap_put_le(out + H_GEN, h->generation, 8);
    snap_put_le(out + H_TICKS, h->base_ticks, 8);
    snap_put_le(out + H_STEP, h->base_step, 8);
    snap_put_le(out + H_CONFIG, h->config_hash, 8);
    snap_put_le(out + H_INSTANCE, h->instance, 8);
    snap_put_le(out + H_PREV, h->prev_bytes, 8);
    snap_put_le(out + H_FLAGS, h->continues ? 1 : 0, 4);
    snap_put_le(out + H_CRC, snap_crc(0, out, H_CRC), 4);
}

size_t journal_record_size(size_t client_len, size_t data_len)
{
    return JOURNAL_RECORD_HEAD + JOURNAL_RECORD_FIXED + 2 + client_len + 4 + data_len;
}

void journal_record_write(const journal_record *r, uint8_t *out)
{
    size_t body = journal_record_size(r->client_len, r->data_len) - JOURNAL_RECORD_HEAD;
    uint8_t *b = out + JOURNAL_RECORD_HEAD;
    b[0] = (uint8_t)r->kind;
    snap_put_le(b + 1, r->ticks, 8);
    snap_put_le(b + 9, r->step, 8);
    snap_put_le(b + 17, r->schedule_next, 4);
    snap_put_le(b + 21, r->client_len, 2);
    if (r->client_len)
        memcpy(b + 23, r->client, r->client_len);
    snap_put_le(b + 23 + r->client_len, r->data_len, 4);
    if (r->data_len)
        memcpy(b + 27 + r->client_len, r->data, r->data_len);
    snap_put_le(out, body, 4);
    snap_put_le(out + 4, snap_crc(snap_crc(0, out, 4), b, body), 4);
}

/* parse reads the record at p[at..len); false when it is not a good one. */
static bool parse(const uint8_t *p, size_t len, size_t at, journal_record *r)
{
    if (len - at < JOURNAL_RECORD_HEAD)
        return false;
    size_t body = (size_t)snap_get_le(p + at, 4);
    if (body < JOURNAL_RECORD_FIXED + 6 || body > JOURNAL_MAX_RECORD ||
        body > len - at - JOURNAL_RECORD_HEAD)
        return false;
    const uint8_t *b = p + at + JOURNAL_RECORD_HEAD;
    if (b[0] < JOURNAL_COMMAND || b[0] > JOURNAL_ANALYSIS)
        return false;
    if ((uint32_t)snap_get_le(p + at + 4, 4) != snap_crc(snap_crc(0, p + at, 4), b, body))
        return false;
    size_t cl = (size_t)snap_get_le(b + 21, 2);
    if (cl > body - JOURNAL_RECORD_FIXED - 6)
        return false;
    size_t dl = (size_t)snap_get_le(b + 23 + cl, 4);
    if (dl != body - JOURNAL_RECORD_FIXED - 6 - cl)
        return false;
    r->kind = (journal_kind)b[0];
    r->ticks = snap_get_le(b + 1, 8);
    r->step = snap_get_le(b + 9, 8);
    r->schedule_next = (uint32_t)snap_get_le(b + 17, 4);
    r->client = (const char *)b + 23, r->client_len = cl;
    r->data = (const char *)b + 27 + cl, r->data_len = dl;
    r->offset = at, r->size = JOURNAL_RECORD_HEAD + body;
    return true;
}

static bool read_header(const uint8_t *p, size_t len, journal_scan *out)
{
    journal_header *h = &out->h;
    if (len < JOURNAL_HEADER_BYTES || memcmp(p, JOURNAL_MAGIC, 8)) {
        ph_fail(&out->why, PH_EFORMAT, "offset 0: not a physarumd journal (%s)",
                len < JOURNAL_HEADER_BYTES ? "too short for its header" : "wrong magic");
        return false;
    }
    uint32_t v = (uint32_t)snap_get_le(p + H_VERSION, 4);
    if (v != JOURNAL_VERSION || snap_get_le(p + H_BYTES, 4) != JOURNAL_HEADER_BYTES) {
        ph_fail(&out->why, PH_EFORMAT, "offset %d: format version %u, this build reads %u",
                H_VERSION, v, JOURNAL_VERSION);
        return false;
    }
    if ((uint32_t)snap_get_le(p + H_CRC, 4) != snap_crc(0, p, H_CRC)) {
        ph_fail(&out->why, PH_EFORMAT, "offset %d: header checksum mismatch", H_CRC);
        return false;
    }
    h->generation = snap_get_le(p + H_GEN, 8);
    h->base_ticks = snap_get_le(p + H_TICKS, 8);
    h->base_step = snap_get_le(p + H_STEP, 8);
    h->config_hash = snap_get_le(p + H_CONFIG, 8);
    h->instance = snap_get_le(p + H_INSTANCE, 8);
    h->prev_bytes = snap_get_le(p + H_PREV, 8);
    h->continues = snap_get_le(p + H_FLAGS, 4) & 1;
    return true;
}

/* good_after: whether a good record starts anywhere in the window after a bad one. */
static bool good_after(const uint8_t *p, size_t len, size_t bad)
{
    size_t end = len - bad > RESYNC_WINDOW ? bad + RESYNC_WINDOW : len, spent = 0;
    journal_record r;
    for (size_t at = bad + 1; at + JOURNAL_RECORD_HEAD <= end && spent < RESYNC_BUDGET; at++) {
        size_t body = (size_t)snap_get_le(p + at, 4);
        if (body < JOURNAL_RECORD_FIXED + 6 || body > len - at - JOURNAL_RECORD_HEAD)
            continue;
        spent += body;
        if (parse(p, len, at, &r))
            return true;
    }
    return false;
}

void journal_read(const uint8_t *p, size_t len, bool (*visit)(void *ctx, const journal_record *r),
                  void *ctx, journal_scan *out)
{
    memset(out, 0, sizeof *out);
    if (!read_header(p, len, out)) {
        out->end = JOURNAL_BAD_HEADER;
        return;
    }
    size_t at = JOURNAL_HEADER_BYTES;
    out->good = at;
    journal_record r;
    while (at < len) {
        if (!parse(p, len, at, &r)) {
            bool more = good_after(p, len, at);
            out->end = more ? JOURNAL_CORRUPT : JOURNAL_TORN;
            ph_fail(&out->why, PH_EFORMAT, "offset %zu: a %s record (%zu bytes from there to the "
                    "end%s)", at, more ? "damaged" : "partial or damaged last", len - at,
                    more ? ", with good records after it" : "");
            break;
        }
        out->records++;
        at += r.size;
        out->good = at;
        if (visit && !visit(ctx, &r))
            return;
    }
}
