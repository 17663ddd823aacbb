/* snap.c - the snapshot format's writer, reader and frame (snap.h, msgs/SNAPSHOT.md).
 * Every value is little-endian; on a little-endian host arrays are plain copies, which
 * is what keeps taking a snapshot of 10^6 particles within the loop's budget. */
#include "snap.h"

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <zlib.h>

#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__
#define SNAP_LE 1
#else
#define SNAP_LE 0
#endif

/* Header field offsets (SNAPSHOT.md "Header"). */
enum {
    H_VERSION = 8,
    H_BYTES = 12,
    H_STEP = 16,
    H_SEED = 24,
    H_CONFIG = 32,
    H_INSTANCE = 40,
    H_TICKS = 48,
    H_GENERATION = 56,
    H_WIDTH = 64,
    H_HEIGHT = 68,
    H_PARTICLES = 72,
    H_STIMULI = 76,
    H_SECTIONS = 80,
    H_SIZE = 84,
    H_CRC = 92,
};
_Static_assert(H_CRC + 4 == SNAP_HEADER_BYTES, "the header's checksum ends it");

void snap_put_le(uint8_t *p, uint64_t v, int n)
{
    for (int i = 0; i < n; i++)
        p[i] = (uint8_t)(v >> (8 * i));
}

uint64_t snap_get_le(const uint8_t *p, int n)
{
    uint64_t v = 0;
    for (int i = 0; i < n; i++)
        v |= (uint64_t)p[i] << (8 * i);
    return v;
}

uint32_t snap_crc(uint32_t c, const uint8_t *p, size_t n)
{
    /* zlib's crc32 takes a uInt length: feed large sections in pieces. */
    while (n) {
        uInt k = n > (1u << 30) ? (1u << 30) : (uInt)n;
        c = (uint32_t)crc32(c, p, k);
        p += k, n -= k;
    }
    return c;
}

uint32_t snap_crc_shift(uint32_t c, size_t n)
{
    return (uint32_t)crc32_combine(c, 0, (z_off_t)n);
}

/* ---- writing ------------------------------------------------------------------------- */

void snap_buf_init(snap_buf *b, size_t expect)
{
    memset(b, 0, sizeof *b);
    size_t cap = expect > SNAP_HEADER_BYTES ? expect : 4096;
    b->p = malloc(cap);
    b->failed = !b->p;
    b->cap = b->p ? cap : 0;
    if (b->p) {
        memset(b->p, 0, SNAP_HEADER_BYTES);
        b->len = SNAP_HEADER_BYTES;
    }
}

void snap_buf_reset(snap_buf *b)
{
    uint8_t *p = b->p;
    size_t cap = b->cap;
    memset(b, 0, sizeof *b);
    b->p = p, b->cap = cap, b->failed = !p || cap < SNAP_HEADER_BYTES;
    if (!b->failed) {
        memset(b->p, 0, SNAP_HEADER_BYTES);
        b->len = SNAP_HEADER_BYTES;
    }
}

void snap_buf_free(snap_buf *b)
{
    free(b->p);
    memset(b, 0, sizeof *b);
    b->failed = true;
}

bool snap_buf_ok(const snap_buf *b)
{
    return !b->failed;
}

uint8_t *snap_space(snap_buf *b, size_t n)
{
    if (b->failed)
        return NULL;
    if (n > b->cap - b->len) {
        size_t cap = b->cap;
        while (n > cap - b->len) {
            if (cap > SIZE_MAX / 2) {
                b->failed = true;
                return NULL;
            }
            cap *= 2;
        }
        uint8_t *np = realloc(b->p, cap);
        if (!np) {
            b->failed = true;
            return NULL;
        }
        b->p = np, b->cap = cap;
    }
    uint8_t *at = b->p + b->len;
    b->len += n;
    return at;
}

static void put(snap_buf *b, uint64_t v, int n)
{
    uint8_t *p = snap_space(b, (size_t)n);
    if (p)
        snap_put_le(p, v, n);
}

void snap_u8(snap_buf *b, uint8_t v)
{
    put(b, v, 1);
}

void snap_u16(snap_buf *b, uint16_t v)
{
    put(b, v, 2);
}

void snap_u32(snap_buf *b, uint32_t v)
{
    put(b, v, 4);
}

void snap_u64(snap_buf *b, uint64_t v)
{
    put(b, v, 8);
}

void snap_f32(snap_buf *b, float v)
{
    uint32_t bits;
    memcpy(&bits, &v, sizeof bits);
    put(b, bits, 4);
}

void snap_f64(snap_buf *b, double v)
{
    uint64_t bits;
    memcpy(&bits, &v, sizeof bits);
    put(b, bits, 8);
}

void snap_bytes(snap_buf *b, const void *data, size_t n)
{
    uint8_t *p = snap_space(b, n);
    if (p && n)
        memcpy(p, data, n);
}

void snap_str(snap_buf *b, const char *s)
{
    size_t n = strlen(s);
    if (n > 65535) {
        b->failed = true;
        return;
    }
    snap_u16(b, (uint16_t)n);
    snap_bytes(b, s, n);
}

void snap_f32s(snap_buf *b, const float *v, size_t n)
{
    if (SNAP_LE) {
        snap_bytes(b, v, n * sizeof *v);
        return;
    }
    for (size_t i = 0; i < n; i++)
        snap_f32(b, v[i]);
}

void snap_u32s(snap_buf *b, const uint32_t *v, size_t n)
{
    if (SNAP_LE) {
        snap_bytes(b, v, n * sizeof *v);
        return;
    }
    for (size_t i = 0; i < n; i++)
        snap_u32(b, v[i]);
}

void snap_begin(snap_buf *b, const char tag[4])
{
    if (b->nsec >= SNAP_MAX_SECTIONS || b->open) {
        b->failed = true;
        return;
    }
    size_t at = b->len;
    uint8_t *p = snap_space(b, SNAP_SECTION_HEAD);
    if (!p)
        return;
    memcpy(p, tag, 4);
    memset(p + 4, 0, SNAP_SECTION_HEAD - 4);
    b->sec[b->nsec++] = at;
    b->open = at;
}

void snap_end(snap_buf *b)
{
    if (b->failed || !b->open)
        return;
    snap_put_le(b->p + b->open + 8, b->len - b->open - SNAP_SECTION_HEAD, 8);
    b->open = 0;
}

void snap_finish(snap_buf *b, const snap_header *h)
{
    if (b->failed)
        return;
    if (b->open) {
        b->failed = true;
        return;
    }
    uint8_t *p = b->p;
    memcpy(p, SNAP_MAGIC, 8);
    snap_put_le(p + H_VERSION, SNAP_VERSION, 4);
    snap_put_le(p + H_BYTES, SNAP_HEADER_BYTES, 4);
    snap_put_le(p + H_STEP, h->step, 8);
    snap_put_le(p + H_SEED, h->seed, 8);
    snap_put_le(p + H_CONFIG, h->config_hash, 8);
    snap_put_le(p + H_INSTANCE, h->instance, 8);
    snap_put_le(p + H_TICKS, h->ticks, 8);
    snap_put_le(p + H_GENERATION, h->generation, 8);
    snap_put_le(p + H_WIDTH, h->width, 4);
    snap_put_le(p + H_HEIGHT, h->height, 4);
    snap_put_le(p + H_PARTICLES, h->particles, 4);
    snap_put_le(p + H_STIMULI, h->stimuli, 4);
    snap_put_le(p + H_SECTIONS, b->nsec, 4);
    snap_put_le(p + H_SIZE, b->len, 8);
}

/* section_crc: over the tag, the length and the payload (not the checksum itself), so
 * that a damaged tag or length is caught as surely as damaged data. */
static uint32_t section_crc(const uint8_t *head, size_t len)
{
    uint32_t c = snap_crc(0, head, 4);
    c = snap_crc(c, head + 8, 8);
    return snap_crc(c, head + SNAP_SECTION_HEAD, len);
}

void snap_seal(snap_buf *b)
{
    if (b->failed)
        return;
    for (uint32_t i = 0; i < b->nsec; i++) {
        uint8_t *head = b->p + b->sec[i];
        snap_put_le(head + 4, section_crc(head, (size_t)snap_get_le(head + 8, 8)), 4);
    }
    snap_put_le(b->p + H_CRC, snap_crc(0, b->p, H_CRC), 4);
}

/* ---- reading ------------------------------------------------------------------------- */

ph_err snap_peek_header(const uint8_t *p, snap_header *h, ph_msg *msg)
{
    memset(h, 0, sizeof *h);
    if (memcmp(p, SNAP_MAGIC, 8))
        return ph_fail(msg, PH_EFORMAT, "offset 0: not a physarumd snapshot (wrong magic)");
    h->version = (uint32_t)snap_get_le(p + H_VERSION, 4);
    if (h->version != SNAP_VERSION)
        return ph_fail(msg, PH_EFORMAT, "offset %d: format version %u, this build reads %u%s",
                       H_VERSION, h->version, SNAP_VERSION,
                       h->version > SNAP_VERSION ? " (written by a newer physarumd)" : "");
    if (snap_get_le(p + H_BYTES, 4) != SNAP_HEADER_BYTES)
        return ph_fail(msg, PH_EFORMAT, "offset %d: header size %u, version 1 has %d", H_BYTES,
                       (unsigned)snap_get_le(p + H_BYTES, 4), SNAP_HEADER_BYTES);
    if ((uint32_t)snap_get_le(p + H_CRC, 4) != snap_crc(0, p, H_CRC))
        return ph_fail(msg, PH_EFORMAT, "offset %d: header checksum mismatch", H_CRC);
    h->step = snap_get_le(p + H_STEP, 8);
    h->seed = snap_get_le(p + H_SEED, 8);
    h->config_hash = snap_get_le(p + H_CONFIG, 8);
    h->instance = snap_get_le(p + H_INSTANCE, 8);
    h->ticks = snap_get_le(p + H_TICKS, 8);
    h->generation = snap_get_le(p + H_GENERATION, 8);
    h->width = (uint32_t)snap_get_le(p + H_WIDTH, 4);
    h->height = (uint32_t)snap_get_le(p + H_HEIGHT, 4);
    h->particles = (uint32_t)snap_get_le(p + H_PARTICLES, 4);
    h->stimuli = (uint32_t)snap_get_le(p + H_STIMULI, 4);
    h->sections = (uint32_t)snap_get_le(p + H_SECTIONS, 4);
    h->size = snap_get_le(p + H_SIZE, 8);
    if (h->sections > SNAP_MAX_SECTIONS)
        return ph_fail(msg, PH_EFORMAT, "offset %d: %u sections, at most %d", H_SECTIONS,
                       h->sections, SNAP_MAX_SECTIONS);
    return PH_OK;
}

ph_err snap_read_header(const uint8_t *p, size_t len, snap_header *h, ph_msg *msg)
{
    memset(h, 0, sizeof *h);
    if (len < SNAP_HEADER_BYTES)
        return ph_fail(msg, PH_EFORMAT, "offset %zu: %zu bytes are too short for a snapshot "
                       "(the header alone is %d)", len, len, SNAP_HEADER_BYTES);
    ph_err e = snap_peek_header(p, h, msg);
    if (e)
        return e;
    if (h->size != len)
        return ph_fail(msg, PH_EFORMAT, "offset %zu: the header says the snapshot has %llu bytes, "
                       "the file has %zu (%s)", h->size < len ? (size_t)h->size : len,
                       (unsigned long long)h->size, len,
                       h->size < len ? "trailing bytes" : "truncated");
    return PH_OK;
}

ph_err snap_check_head(const void *head, size_t n, uint64_t size, void *ctx, ph_msg *msg)
{
    snap_header h;
    (void)ctx;
    if (n < SNAP_HEADER_BYTES) /* the file is shorter than a header: say so */
        return snap_read_header(head, n, &h, msg);
    if (size > SIZE_MAX)
        return ph_fail(msg, PH_EFORMAT, "the file has %llu bytes, more than can be read",
                       (unsigned long long)size);
    return snap_read_header(head, (size_t)size, &h, msg);
}

/* The sections of version 1 (SNAPSHOT.md), each read and checked by its module. Any
 * other tag is refused: no code would check what it holds, and a file with content no
 * reader looked at is not a file whose every byte was validated. */
static const char known_tags[][5] = {"PARM", "SIMS", "ARNA", "PART", "TRAL",
                                     "STIM", "BLOB", "WRLD", "LIVE"};

static bool known_tag(const char tag[4])
{
    for (size_t i = 0; i < sizeof known_tags / sizeof known_tags[0]; i++)
        if (!memcmp(known_tags[i], tag, 4))
            return true;
    return false;
}

static ph_err open_section(snap_file *f, size_t *at, ph_msg *msg)
{
    const uint8_t *head = f->p + *at;
    char tag[5] = {0};
    if (f->len - *at < SNAP_SECTION_HEAD)
        return ph_fail(msg, PH_EFORMAT, "offset %zu: a section head needs %d bytes, %zu are left",
                       *at, SNAP_SECTION_HEAD, f->len - *at);
    for (int i = 0; i < 4; i++) /* a damaged tag is printed, not sent raw to a log */
        tag[i] = head[i] >= 0x20 && head[i] < 0x7f ? (char)head[i] : '?';
    uint64_t len = snap_get_le(head + 8, 8);
    if (len > f->len - *at - SNAP_SECTION_HEAD)
        return ph_fail(msg, PH_EFORMAT, "section %s at offset %zu: its %llu bytes run past the "
                       "end of the file", tag, *at, (unsigned long long)len);
    if ((uint32_t)snap_get_le(head + 4, 4) != section_crc(head, (size_t)len))
        return ph_fail(msg, PH_EFORMAT, "section %s at offset %zu: checksum mismatch", tag, *at);
    if (!known_tag(tag))
        return ph_fail(msg, PH_EFORMAT, "section %s at offset %zu: not a section of version %u "
                       "(PARM, SIMS, ARNA, PART, TRAL, STIM, BLOB, WRLD, LIVE)", tag, *at,
                       SNAP_VERSION);
    for (uint32_t i = 0; i < f->nsec; i++)
        if (!memcmp(f->sec[i].tag, tag, 4))
            return ph_fail(msg, PH_EFORMAT, "section %s at offset %zu: a second section %s", tag,
                           *at, tag);
    snap_section *s = &f->sec[f->nsec++];
    memcpy(s->tag, tag, 5);
    s->at = *at + SNAP_SECTION_HEAD;
    s->len = (size_t)len;
    *at = s->at + s->len;
    return PH_OK;
}

ph_err snap_open(const uint8_t *p, size_t len, snap_file *f, ph_msg *msg)
{
    memset(f, 0, sizeof *f);
    f->p = p, f->len = len;
    ph_err e = snap_read_header(p, len, &f->h, msg);
    size_t at = SNAP_HEADER_BYTES;
    for (uint32_t i = 0; !e && i < f->h.sections; i++)
        e = open_section(f, &at, msg);
    if (!e && at != len) /* cannot be: the sizes add up to the header's; kept for safety */
        e = ph_fail(msg, PH_EFORMAT, "offset %zu: %zu bytes after the last section", at, len - at);
    return e;
}

ph_err snap_section_reader(const snap_file *f, const char tag[4], snap_reader *r, ph_msg *msg)
{
    memset(r, 0, sizeof *r);
    memcpy(r->tag, tag, 4);
    for (uint32_t i = 0; i < f->nsec; i++)
        if (!memcmp(f->sec[i].tag, tag, 4)) {
            r->p = f->p + f->sec[i].at;
            r->len = f->sec[i].len;
            r->base = f->sec[i].at;
            return PH_OK;
        }
    r->bad = true;
    return ph_fail(msg, PH_EFORMAT, "section %.4s: missing", tag);
}

const uint8_t *snap_get_bytes(snap_reader *r, size_t n)
{
    if (r->bad || n > r->len - r->off) {
        r->bad = true;
        return NULL;
    }
    const uint8_t *at = r->p + r->off;
    r->off += n;
    return at;
}

static uint64_t get(snap_reader *r, int n)
{
    const uint8_t *p = snap_get_bytes(r, (size_t)n);
    return p ? snap_get_le(p, n) : 0;
}

uint8_t snap_get_u8(snap_reader *r)
{
    return (uint8_t)get(r, 1);
}

uint16_t snap_get_u16(snap_reader *r)
{
    return (uint16_t)get(r, 2);
}

uint32_t snap_get_u32(snap_reader *r)
{
    return (uint32_t)get(r, 4);
}

uint64_t snap_get_u64(snap_reader *r)
{
    return get(r, 8);
}

float snap_get_f32(snap_reader *r)
{
    uint32_t bits = (uint32_t)get(r, 4);
    float v;
    memcpy(&v, &bits, sizeof v);
    return v;
}

double snap_get_f64(snap_reader *r)
{
    uint64_t bits = get(r, 8);
    double v;
    memcpy(&v, &bits, sizeof v);
    return v;
}

void snap_get_str(snap_reader *r, char *out, size_t cap)
{
    size_t n = snap_get_u16(r);
    const uint8_t *p = snap_get_bytes(r, n);
    out[0] = 0;
    if (!p || n >= cap || memchr(p, 0, n)) {
        r->bad = true;
        return;
    }
    memcpy(out, p, n);
    out[n] = 0;
}

void snap_get_f32s(snap_reader *r, float *out, size_t n)
{
    if (n > (r->len - r->off) / sizeof *out) {
        r->bad = true;
        return;
    }
    if (SNAP_LE) {
        memcpy(out, snap_get_bytes(r, n * sizeof *out), n * sizeof *out);
        return;
    }
    for (size_t i = 0; i < n; i++)
        out[i] = snap_get_f32(r);
}

void snap_get_u32s(snap_reader *r, uint32_t *out, size_t n)
{
    if (n > (r->len - r->off) / sizeof *out) {
        r->bad = true;
        return;
    }
    if (SNAP_LE) {
        memcpy(out, snap_get_bytes(r, n * sizeof *out), n * sizeof *out);
        return;
    }
    for (size_t i = 0; i < n; i++)
        out[i] = snap_get_u32(r);
}

size_t snap_left(const snap_reader *r)
{
    return r->bad ? 0 : r->len - r->off;
}

ph_err snap_fail(const snap_reader *r, ph_msg *msg, const char *fmt, ...)
{
    char what[200];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(what, sizeof what, fmt, ap);
    va_end(ap);
    return ph_fail(msg, PH_EFORMAT, "section %s at offset %zu: %s", r->tag, r->base + r->off,
                   what);
}

ph_err snap_done(const snap_reader *r, ph_msg *msg)
{
    if (r->bad)
        return ph_fail(msg, PH_EFORMAT, "section %s at offset %zu: its %zu bytes end too soon "
                       "for what it holds", r->tag, r->base, r->len);
    if (r->off != r->len)
        return ph_fail(msg, PH_EFORMAT, "section %s at offset %zu: %zu bytes left over",
                       r->tag, r->base + r->off, r->len - r->off);
    return PH_OK;
}
