/* journal.c - laying out and reading journal records (journal.h, msgs/SNAPSHOT.md). */
#include "journal.h"
#include "snap.h"

#include <stdlib.h>
#include <string.h>

/* After a bad record, recovery searches the whole rest of the file for a good one (README
 * "Persistence": only a torn tail, with nothing good after it, may be cut). The search
 * checks every offset's checksum at a cost linear in the file (search_after), settling
 * each record-shaped spot when the scan reaches its end. A torn write holds a handful of
 * such spots; past these bounds (about a microsecond each, a pending entry 24 bytes) the
 * search cannot rule out a good record and says so: recovery then refuses, never cuts. */
#define SEARCH_PENDING ((size_t)1 << 20)
#define SEARCH_SPOTS ((size_t)1 << 22)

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

/* framed: whether the bytes at p[at..len) are laid out as a record (a plausible length, in
 * the file, the client's and the data's lengths filling the body); *body its length. The
 * kind and the checksum are not looked at. */
static bool framed(const uint8_t *p, size_t len, size_t at, size_t *body)
{
    /* no plausible length has a top byte above JOURNAL_MAX_RECORD's (a record of 16 MiB
     * has one: a shortcut that refused every top byte read such a record as torn) */
    if (len - at < JOURNAL_RECORD_HEAD || p[at + 3] > (JOURNAL_MAX_RECORD >> 24))
        return false;
    size_t n = (size_t)snap_get_le(p + at, 4);
    if (n < JOURNAL_RECORD_FIXED + 6 || n > JOURNAL_MAX_RECORD ||
        n > len - at - JOURNAL_RECORD_HEAD)
        return false;
    const uint8_t *b = p + at + JOURNAL_RECORD_HEAD;
    size_t cl = (size_t)snap_get_le(b + 21, 2);
    if (cl > n - JOURNAL_RECORD_FIXED - 6 ||
        (size_t)snap_get_le(b + 23 + cl, 4) != n - JOURNAL_RECORD_FIXED - 6 - cl)
        return false;
    *body = n;
    return true;
}

/* How the bytes at an offset read. */
typedef enum {
    REC_BAD,     /* not a whole record: partial, or its checksum fails */
    REC_OK,      /* a good record */
    REC_UNKNOWN, /* whole, its checksum holds, but of a kind this build does not know */
} rec_state;

/* parse reads the record at p[at..len). */
static rec_state parse(const uint8_t *p, size_t len, size_t at, journal_record *r)
{
    size_t body;
    if (!framed(p, len, at, &body))
        return REC_BAD;
    const uint8_t *b = p + at + JOURNAL_RECORD_HEAD;
    if ((uint32_t)snap_get_le(p + at + 4, 4) != snap_crc(snap_crc(0, p + at, 4), b, body))
        return REC_BAD;
    if (b[0] < JOURNAL_COMMAND || b[0] > JOURNAL_ANALYSIS)
        return REC_UNKNOWN;
    size_t cl = (size_t)snap_get_le(b + 21, 2);
    r->kind = (journal_kind)b[0];
    r->ticks = snap_get_le(b + 1, 8);
    r->step = snap_get_le(b + 9, 8);
    r->schedule_next = (uint32_t)snap_get_le(b + 17, 4);
    r->client = (const char *)b + 23, r->client_len = cl;
    r->data = (const char *)b + 27 + cl, r->data_len = body - JOURNAL_RECORD_FIXED - 6 - cl;
    r->offset = at, r->size = JOURNAL_RECORD_HEAD + body;
    return REC_OK;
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

/* ---- the search after a bad record --------------------------------------------------- */

/* A record-shaped spot at `at`: its checksum holds when the CRC-32 of the file from the
 * search's origin to `end` is `want`. With C(x) that CRC up to x, a body [s, e) has
 * CRC C(e) ^ shift(C(s), e - s) (zlib's crc32_combine is that shift), so a record's
 * checksum R = shift(crc(length), n) ^ crc(body) holds iff C(e) = R ^ shift(crc(length) ^
 * C(s), n): known at s, settled at e, one pass over the bytes for every spot. */
typedef struct {
    size_t end, at;
    uint32_t want;
} pending;

typedef struct {
    const uint8_t *p;
    size_t len;
    size_t cur;    /* the CRC has reached here */
    uint32_t crc;  /* of the bytes from the origin to cur */
    pending *heap; /* by end, soonest first */
    size_t n, cap;
} search;

static void advance(search *s, size_t to)
{
    s->crc = snap_crc(s->crc, s->p + s->cur, to - s->cur);
    s->cur = to;
}

static bool heap_push(search *s, pending v)
{
    if (s->n == s->cap) {
        size_t cap = s->cap ? s->cap * 2 : 64;
        pending *nh = realloc(s->heap, cap * sizeof *nh);
        if (!nh)
            return false;
        s->heap = nh, s->cap = cap;
    }
    size_t i = s->n++;
    for (; i > 0 && s->heap[(i - 1) / 2].end > v.end; i = (i - 1) / 2)
        s->heap[i] = s->heap[(i - 1) / 2];
    s->heap[i] = v;
    return true;
}

static pending heap_pop(search *s)
{
    pending top = s->heap[0], last = s->heap[--s->n];
    size_t i = 0;
    for (;;) {
        size_t c = 2 * i + 1;
        if (c >= s->n)
            break;
        if (c + 1 < s->n && s->heap[c + 1].end < s->heap[c].end)
            c++;
        if (s->heap[c].end >= last.end)
            break;
        s->heap[i] = s->heap[c], i = c;
    }
    if (s->n)
        s->heap[i] = last;
    return top;
}

/* settle checks every spot that ends by `upto`; the offset of a whole record (its checksum
 * holds, confirmed by parse), or 0. */
static size_t settle(search *s, size_t upto)
{
    while (s->n && s->heap[0].end <= upto) {
        pending v = heap_pop(s);
        advance(s, v.end);
        journal_record r;
        if (v.want == s->crc && parse(s->p, s->len, v.at, &r) != REC_BAD)
            return v.at;
    }
    return 0;
}

typedef enum { AFTER_NOTHING, AFTER_GOOD, AFTER_UNSURE } after;

/* search_after: whether a whole record (a good one, or one of an unknown kind) starts
 * anywhere in p(bad..len); *found its offset. */
static after search_after(const uint8_t *p, size_t len, size_t bad, size_t *found)
{
    search s = {p, len, bad + 1, 0, NULL, 0, 0};
    after v = AFTER_NOTHING;
    size_t spots = 0;
    *found = 0;
    for (size_t at = bad + 1; at + JOURNAL_RECORD_HEAD <= len && v == AFTER_NOTHING; at++) {
        size_t body;
        if (!framed(p, len, at, &body))
            continue;
        size_t start = at + JOURNAL_RECORD_HEAD;
        if ((*found = settle(&s, start))) {
            v = AFTER_GOOD;
            break;
        }
        advance(&s, start);
        uint32_t lead = snap_crc(0, p + at, 4) ^ s.crc;
        pending e = {start + body, at,
                     (uint32_t)snap_get_le(p + at + 4, 4) ^ snap_crc_shift(lead, body)};
        if (++spots > SEARCH_SPOTS || s.n >= SEARCH_PENDING || !heap_push(&s, e))
            v = AFTER_UNSURE;
    }
    if (v == AFTER_NOTHING && (*found = settle(&s, len)))
        v = AFTER_GOOD;
    free(s.heap);
    return v;
}

/* bad_record says what the bad record at `at` is, from what follows it. */
static void bad_record(const uint8_t *p, size_t len, size_t at, journal_scan *out)
{
    size_t found;
    after a = search_after(p, len, at, &found);
    out->end = a == AFTER_NOTHING ? JOURNAL_TORN : JOURNAL_CORRUPT;
    if (a == AFTER_NOTHING)
        ph_fail(&out->why, PH_EFORMAT, "offset %zu: a partial or damaged last record (%zu bytes "
                "from there to the end, no whole record among them)", at, len - at);
    else if (a == AFTER_GOOD)
        ph_fail(&out->why, PH_EFORMAT, "offset %zu: a damaged record, with a whole record at "
                "offset %zu after it (%zu bytes from there to the end)", at, found, len - at);
    else
        ph_fail(&out->why, PH_EFORMAT, "offset %zu: a damaged record, followed by too many "
                "record-like bytes to rule out a whole record among them (%zu bytes to the end)",
                at, len - at);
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
        rec_state st = parse(p, len, at, &r);
        if (st == REC_UNKNOWN) { /* written whole: no torn write makes one */
            out->end = JOURNAL_CORRUPT;
            ph_fail(&out->why, PH_EFORMAT, "offset %zu: a record of unknown kind %u (its "
                    "checksum holds; this build reads kinds %d to %d)", at,
                    p[at + JOURNAL_RECORD_HEAD], JOURNAL_COMMAND, JOURNAL_ANALYSIS);
            break;
        }
        if (st == REC_BAD) {
            bad_record(p, len, at, out);
            break;
        }
        out->records++;
        at += r.size;
        out->good = at;
        if (visit && !visit(ctx, &r))
            return;
    }
}
