/* phc_lcm.c - telemetry decoded safely. lcm-gen's decoders trust every length on the wire:
 * a count of 2^31-1 makes them allocate, fail, and write through NULL, and a truncated
 * message leaks what they allocated before it ended. So each message is first walked
 * against a table of its type's layout (the .lcm files of msgs/, field by field), without
 * allocating; only a message whose every count fits in its own bytes reaches the
 * generated decoder, which then cannot fail half way.
 *
 * The wire format (LCM): an 8-byte fingerprint, then the fields in order, big-endian;
 * a string is an int32 length counting its NUL, then the bytes and the NUL; an array
 * repeats its element count times, the count being an earlier int32 field; nested
 * structs carry no fingerprint.
 */
#include "phc.h"

#include "physarum_blobs_t.h"
#include "physarum_event_t.h"
#include "physarum_flux_frame_t.h"
#include "physarum_status_t.h"
#include "physarum_stimuli_t.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

/* ---- layouts ------------------------------------------------------------------------- */

typedef enum { FIXED, STRING, STRUCT } kind;

typedef struct layout layout;

typedef struct {
    const char *name;
    kind k;
    uint8_t size;      /* FIXED: bytes of one element (1, 4 or 8) */
    int8_t count;      /* -1 for one element, else the index of the int32 count field */
    const layout *sub; /* STRUCT */
} field;

struct layout {
    const char *name;
    int n;
    const field *f;
};

/* clang-format off */
#define I8(n) {n, FIXED, 1, -1, NULL} /* int8_t and boolean */
#define I32(n) {n, FIXED, 4, -1, NULL}
#define I64(n) {n, FIXED, 8, -1, NULL} /* int64_t and double */
#define STR(n) {n, STRING, 0, -1, NULL}
#define ARR(n, size, count) {n, FIXED, size, count, NULL} /* count: the count field's index */
#define SUBS(n, sub, count) {n, STRUCT, 0, count, &sub}
#define LAYOUT(name, f) {name, (int)(sizeof f / sizeof f[0]), f}

/* Each table is its .lcm file, in order. phc_test walks every type's sample, each of its
 * truncations and a lie in each of its counts, so a table that drifts fails there. */
static const field blob_f[] = {
    I32("id"), I32("parent"), I32("count"), I32("area"), I64("cx"), I64("cy"),
    I32("x0"), I32("y0"), I32("x1"), I32("y1"), I64("orientation"), I64("eccentricity"),
    I64("major"), I64("minor"), I64("circularity"), I64("mean_flux"), I64("vx"), I64("vy"),
    I64("born"), I64("lineage_step"), I32("nabsorbed"), ARR("absorbed", 4, 20)};
static const layout blob_l = LAYOUT("blob_t", blob_f);

static const field blobs_f[] = {
    I64("utime"), I64("step"), I32("particles"), I32("strays"), I32("nblobs"),
    SUBS("blobs", blob_l, 4)};
static const layout blobs_l = LAYOUT("blobs_t", blobs_f);

static const field stimulus_f[] = {
    I32("id"), STR("kind"), STR("shape"), I64("x"), I64("y"), I64("w"), I64("h"), I64("r"),
    I32("nverts"), ARR("vx", 8, 8), ARR("vy", 8, 8), I64("value"), I64("covered"),
    I64("capacity"), I64("remaining"), I8("is_covered"), I64("weight"), I64("placed"),
    I64("expires"), STR("owner")};
static const layout stimulus_l = LAYOUT("stimulus_t", stimulus_f);

static const field stimuli_f[] = {
    I64("utime"), I64("step"), I32("count"), SUBS("items", stimulus_l, 2)};
static const layout stimuli_l = LAYOUT("stimuli_t", stimuli_f);

static const field frame_f[] = {
    I64("utime"), I64("step"), I8("kind"), I32("crop_x0"), I32("crop_y0"), I32("crop_width"),
    I32("crop_height"), I32("downsample"), I32("width"), I32("height"), I64("scale"),
    I8("auto_scale"), I32("size"), ARR("data", 1, 12)};
static const layout frame_l = LAYOUT("flux_frame_t", frame_f);

static const field status_f[] = {
    I64("utime"), I64("step"), I64("steps_per_s"), I64("target_rate"), STR("mode"),
    I32("particles"), I32("blobs"), I32("clients"), I64("commands_served"),
    I64("commands_rejected"), I64("clients_refused"), I64("stimuli_released"),
    I64("messages_sent"), I64("frames_skipped"), I64("publish_errors"), I64("seed"),
    I64("config_hash"), I64("state_hash"), I64("instance_id"), STR("prefix"), STR("endpoint"),
    STR("auth"), I32("width"), I32("height"), I64("durable_step"), I64("journal_bytes"),
    STR("last_snapshot"), STR("persistence_error")};
static const layout status_l = LAYOUT("status_t", status_f);

static const field event_f[] = {
    I64("utime"), I64("step"), STR("client"), STR("command"), STR("args"), STR("result"),
    STR("message")};
static const layout event_l = LAYOUT("event_t", event_f);
/* clang-format on */

/* ---- the walk ------------------------------------------------------------------------ */

typedef struct {
    const uint8_t *p;
    size_t len, pos;
    ph_msg *msg;
} cursor;

static uint64_t be(const uint8_t *p, int n)
{
    uint64_t v = 0;
    for (int i = 0; i < n; i++)
        v = v << 8 | p[i];
    return v;
}

/* min_size is the fewest bytes one element of l can take: its arrays empty, its strings
 * holding only their NUL. */
static size_t min_size(const layout *l)
{
    size_t n = 0;
    for (int i = 0; i < l->n; i++)
        if (l->f[i].count < 0)
            n += l->f[i].k == STRING   ? 5
                 : l->f[i].k == STRUCT ? min_size(l->f[i].sub)
                                       : l->f[i].size;
    return n;
}

static ph_err bad(cursor *c, const layout *l, const field *f, const char *why)
{
    return ph_fail(c->msg, PH_EFORMAT, "%s.%s at byte %zu of %zu: %s", l->name, f->name, c->pos,
                   c->len, why);
}

static ph_err walk(cursor *c, const layout *l);

static ph_err walk_string(cursor *c, const layout *l, const field *f)
{
    if (c->len - c->pos < 4)
        return bad(c, l, f, "truncated");
    int32_t n = (int32_t)be(c->p + c->pos, 4);
    c->pos += 4;
    /* The length counts the NUL: 0 would leave the decoded string unterminated. */
    if (n < 1 || (size_t)n > c->len - c->pos)
        return bad(c, l, f, n < 1 ? "string length below 1" : "string longer than the message");
    const uint8_t *s = c->p + c->pos;
    if (s[n - 1] != 0 || memchr(s, 0, (size_t)n - 1))
        return bad(c, l, f, "a string must end in its only NUL");
    c->pos += (size_t)n;
    return PH_OK;
}

/* walk_elements walks count elements of f; count was read and is >= 0. */
static ph_err walk_elements(cursor *c, const layout *l, const field *f, int64_t count)
{
    size_t least = f->k == FIXED ? f->size : f->k == STRING ? 5 : min_size(f->sub);
    /* Before any loop: a claim of 2^31 elements is refused by arithmetic alone. */
    if ((uint64_t)count > (c->len - c->pos) / (least ? least : 1))
        return bad(c, l, f, "count larger than the bytes left can hold");
    if (f->k == FIXED) {
        c->pos += (size_t)count * f->size;
        return PH_OK;
    }
    for (int64_t i = 0; i < count; i++) {
        ph_err e = f->k == STRING ? walk_string(c, l, f) : walk(c, f->sub);
        if (e)
            return e;
    }
    return PH_OK;
}

/* walk checks one element of l at the cursor, remembering int32 fields for the arrays
 * whose counts they are. */
static ph_err walk(cursor *c, const layout *l)
{
    int64_t value[32] = {0}; /* the tables have fewer fields */
    for (int i = 0; i < l->n; i++) {
        const field *f = &l->f[i];
        if (f->count >= 0) {
            int64_t n = value[f->count];
            if (n < 0)
                return bad(c, l, f, "negative count");
            if (walk_elements(c, l, f, n))
                return PH_EFORMAT;
        } else if (f->k == FIXED) {
            if (c->len - c->pos < f->size)
                return bad(c, l, f, "truncated");
            value[i] = f->size == 4 ? (int32_t)be(c->p + c->pos, 4) : 0;
            c->pos += f->size;
        } else if ((f->k == STRING ? walk_string(c, l, f) : walk(c, f->sub)) != PH_OK) {
            return PH_EFORMAT;
        }
    }
    return PH_OK;
}

/* ---- the types ----------------------------------------------------------------------- */

typedef struct {
    const layout *l;
    int64_t (*hash)(void);
    int (*decode)(const void *buf, int offset, int maxlen, void *out);
    int (*cleanup)(void *msg);
    ph_err (*consistent)(const void *msg, ph_msg *m); /* NULL: nothing beyond the layout */
} type_info;

static ph_err frame_consistent(const void *msg, ph_msg *m);
static ph_err blobs_consistent(const void *msg, ph_msg *m);
static ph_err blob_consistent(const void *msg, ph_msg *m);
static ph_err stimulus_consistent(const void *msg, ph_msg *m);
static ph_err stimuli_consistent(const void *msg, ph_msg *m);

/* Typed wrappers of the generated functions, so that the table calls each through a
 * pointer of its own type. */
#define PHC_TYPE_FNS(e, t)                                                                         \
    static int decode_##t(const void *buf, int offset, int maxlen, void *out)                      \
    {                                                                                              \
        return physarum_##t##_decode(buf, offset, maxlen, out);                                    \
    }                                                                                              \
    static int cleanup_##t(void *msg)                                                              \
    {                                                                                              \
        return physarum_##t##_decode_cleanup(msg);                                                 \
    }
PHC_LCM_TYPES(PHC_TYPE_FNS)
#undef PHC_TYPE_FNS

#define TYPE_INFO(t, l, check)                                                                     \
    {                                                                                              \
        &l, __physarum_##t##_get_hash, decode_##t, cleanup_##t, check                              \
    }

static const type_info types[PHC_NTYPES] = {
    [PHC_FLUX_FRAME] = TYPE_INFO(flux_frame_t, frame_l, frame_consistent),
    [PHC_BLOB] = TYPE_INFO(blob_t, blob_l, blob_consistent),
    [PHC_BLOBS] = TYPE_INFO(blobs_t, blobs_l, blobs_consistent),
    [PHC_STIMULUS] = TYPE_INFO(stimulus_t, stimulus_l, stimulus_consistent),
    [PHC_STIMULI] = TYPE_INFO(stimuli_t, stimuli_l, stimuli_consistent),
    [PHC_STATUS] = TYPE_INFO(status_t, status_l, NULL),
    [PHC_EVENT] = TYPE_INFO(event_t, event_l, NULL),
};

bool phc_prefix_ok(const char *prefix)
{
    size_t n = strlen(prefix);
    for (size_t i = 0; i < n; i++)
        if (prefix[i] < 0x20 || prefix[i] > 0x7e)
            return false;
    return n <= PHC_PREFIX_MAX;
}

bool phc_channel_pattern(char *out, size_t cap, const char *prefix, const char *rest)
{
    size_t k = 0;
    for (const char *p = prefix; *p; p++) {
        if (strchr(".[]()*+?{}|^$\\", *p) && k + 1 < cap)
            out[k++] = '\\';
        if (k + 1 >= cap)
            return false;
        out[k++] = *p;
    }
    int w = snprintf(out + k, cap - k, "%s", rest);
    return w >= 0 && (size_t)w < cap - k;
}

const char *phc_lcm_type_name(phc_type t)
{
    return (unsigned)t < PHC_NTYPES ? types[t].l->name : "?";
}

ph_err phc_lcm_check(phc_type t, const void *data, size_t len, ph_msg *msg)
{
    if ((unsigned)t >= PHC_NTYPES)
        return ph_fail(msg, PH_EINVAL, "no LCM type %d", (int)t);
    const type_info *ti = &types[t];
    if (len > PHC_LCM_MAX_BYTES)
        return ph_fail(msg, PH_ELIMIT, "%s: %zu bytes, more than %zu", ti->l->name, len,
                       PHC_LCM_MAX_BYTES);
    if (len < 8 || be(data, 8) != (uint64_t)ti->hash())
        return ph_fail(msg, PH_EFORMAT, "%s: not its fingerprint", ti->l->name);
    cursor c = {data, len, 8, msg};
    ph_err e = walk(&c, ti->l);
    if (!e && c.pos != len)
        return ph_fail(msg, PH_EFORMAT, "%s: %zu bytes after the message", ti->l->name,
                       len - c.pos);
    return e;
}

ph_err phc_lcm_decode(phc_type t, const void *data, size_t len, void *out, ph_msg *msg)
{
    ph_err e = phc_lcm_check(t, data, len, msg);
    if (e)
        return e;
    const type_info *ti = &types[t];
    /* After the walk only running out of memory can fail it, and it would not say so
     * safely; the walk bounds what it allocates by a small multiple of len. */
    if (ti->decode(data, 0, (int)len, out) != (int)len)
        return ph_fail(msg, PH_ENOMEM, "%s: the decoder failed", ti->l->name);
    if (ti->consistent && (e = ti->consistent(out, msg)) != PH_OK)
        ti->cleanup(out);
    return e;
}

void phc_lcm_release(phc_type t, void *out)
{
    if ((unsigned)t < PHC_NTYPES && out)
        types[t].cleanup(out);
}

/* ---- invariants the daemon keeps ----------------------------------------------------- */

static ph_err frame_consistent(const void *msg, ph_msg *m)
{
    const physarum_flux_frame_t *f = msg;
    /* Readers index data by width and height: they must be what size says. */
    if (f->width < 0 || f->height < 0 || f->width > PHC_LATTICE_MAX ||
        f->height > PHC_LATTICE_MAX || (int64_t)f->width * f->height != f->size)
        return ph_fail(m, PH_EFORMAT, "flux_frame_t: %d x %d pixels but %d bytes", f->width,
                       f->height, f->size);
    if ((f->kind != 0 && f->kind != 1) || f->downsample < 1 || f->downsample > 64 ||
        !isfinite(f->scale))
        return ph_fail(m, PH_EFORMAT, "flux_frame_t: kind, downsample or scale out of range");
    /* The crop is a piece of a lattice, and the pixels are it downsampled (frame.c rounds
     * up): a receiver lays the frame over the lattice by it, and physarum-web asks the
     * daemon for walls of its geometry. */
    int64_t x0 = f->crop_x0, y0 = f->crop_y0, cw = f->crop_width, chh = f->crop_height;
    if (x0 < 0 || y0 < 0 || cw < 1 || chh < 1 || x0 + cw > PHC_LATTICE_MAX ||
        y0 + chh > PHC_LATTICE_MAX || (cw + f->downsample - 1) / f->downsample != f->width ||
        (chh + f->downsample - 1) / f->downsample != f->height)
        return ph_fail(m, PH_EFORMAT, "flux_frame_t: a %d x %d crop at (%d, %d) is not its pixels",
                       f->crop_width, f->crop_height, f->crop_x0, f->crop_y0);
    return PH_OK;
}

static bool on_lattice(double v)
{
    return isfinite(v) && v >= 0 && v <= PHC_LATTICE_MAX;
}

static ph_err blob_consistent(const void *msg, ph_msg *m)
{
    const physarum_blob_t *b = msg;
    if (!on_lattice(b->cx) || !on_lattice(b->cy))
        return ph_fail(m, PH_EFORMAT, "blob %d: centroid not on a lattice", b->id);
    if (b->id < 1 || b->parent < 0 || b->count < 1 || b->area < 1)
        return ph_fail(m, PH_EFORMAT, "blob %d: parent %d, count %d, area %d", b->id, b->parent,
                       b->count, b->area);
    /* The daemon lists at most PHC_MAX_ABSORBED: one forged blob absorbing 16 M ids (64 MB)
     * cost physarum-web 8 s and 1.4 GB to turn into JSON. */
    if (b->nabsorbed > PHC_MAX_ABSORBED)
        return ph_fail(m, PH_EFORMAT, "blob %d: %d absorbed ids, more than %d", b->id,
                       b->nabsorbed, PHC_MAX_ABSORBED);
    return PH_OK;
}

static ph_err blobs_consistent(const void *msg, ph_msg *m)
{
    const physarum_blobs_t *bs = msg;
    /* The daemon lists the PHC_MAX_BLOBS largest: 1,500 forged blobs (198 KB) cost
     * physarum-web 200 ms to draw as annotations. */
    if (bs->nblobs > PHC_MAX_BLOBS)
        return ph_fail(m, PH_EFORMAT, "blobs_t: %d blobs, more than %d", bs->nblobs,
                       PHC_MAX_BLOBS);
    /* Every particle is in one listed blob or a stray, counted at the same analysis. */
    int64_t sum = bs->strays;
    for (int i = 0; i < bs->nblobs; i++) {
        ph_err e = blob_consistent(&bs->blobs[i], m);
        if (e)
            return e;
        sum += bs->blobs[i].count;
    }
    if (bs->strays < 0 || sum != bs->particles)
        return ph_fail(m, PH_EFORMAT, "blobs_t: %d particles, but the blobs and strays hold %lld",
                       bs->particles, (long long)sum);
    return PH_OK;
}

static bool one_of(const char *v, const char *const *names)
{
    for (; *names; names++)
        if (!strcmp(v, *names))
            return true;
    return false;
}

/* A stimulus is drawn by its shape: the costs of drawing are pixels times vertices, so a
 * forged polygon of 12,000 vertices stalled snap for seconds. The daemon sends at most
 * PHC_MAX_VERTICES, with finite coordinates near the lattice. */
static ph_err stimulus_consistent(const void *msg, ph_msg *m)
{
    static const char *const kinds[] = {"attract", "light", NULL};
    static const char *const shapes[] = {"point", "disc", "rect", "polygon", NULL};
    const physarum_stimulus_t *st = msg;
    if (!one_of(st->kind, kinds) || !one_of(st->shape, shapes))
        return ph_fail(m, PH_EFORMAT, "stimulus %d: unknown kind or shape", st->id);
    if (st->nverts > PHC_MAX_VERTICES)
        return ph_fail(m, PH_EFORMAT, "stimulus %d: %d vertices (at most %d)", st->id, st->nverts,
                       PHC_MAX_VERTICES);
    double lo = -PHC_LATTICE_MAX, hi = 2.0 * PHC_LATTICE_MAX;
    bool ok = st->x >= lo && st->x <= hi && st->y >= lo && st->y <= hi && st->w >= 0 &&
              st->w <= hi && st->h >= 0 && st->h <= hi && st->r >= 0 && st->r <= hi;
    for (int i = 0; ok && i < st->nverts; i++)
        ok = st->vx[i] >= lo && st->vx[i] <= hi && st->vy[i] >= lo && st->vy[i] <= hi;
    if (!ok) /* NaN fails every comparison */
        return ph_fail(m, PH_EFORMAT, "stimulus %d: coordinates not finite or far off a lattice",
                       st->id);
    return PH_OK;
}

static ph_err stimuli_consistent(const void *msg, ph_msg *m)
{
    const physarum_stimuli_t *ss = msg;
    for (int i = 0; i < ss->count; i++) {
        ph_err e = stimulus_consistent(&ss->items[i], m);
        if (e)
            return e;
    }
    return PH_OK;
}

/* ---- subscriptions ------------------------------------------------------------------- */

struct phc_sub {
    lcm_subscription_t *lcm_sub;
    phc_type t;
    phc_handler h;
    void *user;
    long dropped;
};

static void on_raw(const lcm_recv_buf_t *rb, const char *channel, void *user)
{
    phc_sub *s = user;
    phc_msg m;
    if (phc_lcm_decode(s->t, rb->data, rb->data_size, &m, NULL) != PH_OK) {
        s->dropped++;
        return;
    }
    s->h(channel, &m, s->user);
    phc_lcm_release(s->t, &m);
}

phc_sub *phc_subscribe(lcm_t *lcm, const char *channel, phc_type t, phc_handler h, void *user)
{
    phc_sub *s = (unsigned)t < PHC_NTYPES ? calloc(1, sizeof *s) : NULL;
    if (!s)
        return NULL;
    *s = (phc_sub){NULL, t, h, user, 0};
    if (!(s->lcm_sub = lcm_subscribe(lcm, channel, on_raw, s))) {
        free(s);
        return NULL;
    }
    return s;
}

void phc_unsubscribe(lcm_t *lcm, phc_sub *s)
{
    if (!s)
        return;
    lcm_unsubscribe(lcm, s->lcm_sub);
    free(s);
}

long phc_sub_dropped(const phc_sub *s)
{
    return s ? s->dropped : 0;
}
