/* snap_test.c - snapshots of the core in memory (snap.c, sim_save/sim_load,
 * blob_tracker_save/load): a round trip gives the same hash and the same future, blob
 * ids and lineage included; every section is checked; a snapshot whose content a model
 * could not hold is refused; and everything a snapshot holds is covered by sim_hash. */
#include "file.h"
#include "tcase.h"
#include "world.h"

#include <fcntl.h>
#include <float.h>
#include <inttypes.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include <zlib.h>

/* ---- a world worth saving ------------------------------------------------------------ */

/* busy builds a world with walls, a start region, two blobs, an exhaustible attractant,
 * a polygon light and changed parameters, run for `steps`, analysed every 10 steps by t
 * (made here when *t is NULL), with a split on the way so that blobs have lineage. */
static sim_t *busy(int steps, blob_tracker **t)
{
    params_t p = params_default();
    p.oscillatory = true;
    ph_msg m;
    arena_t *a = arena_box(96, 64, &m);
    for (int y = 30; y < 40; y++)
        for (int x = 5; x < 15; x++)
            arena_set(a, x, y, ARENA_START);
    sim_t *s = sim_create(a, &p, 77, &m);
    arena_destroy(a);
    shape_t wall = shape_rect(30, 0, 2, 12);
    CHECK(sim_set_walls(s, &wall, true, NULL, NULL) == PH_OK);
    world_blob(s, 24, 32, 300);
    world_blob(s, 72, 32, 200);
    CHECK(sim_place(s, SIM_PLACE_START, NULL, 20, NULL) == PH_OK);
    stim_t at = sim_stim_attract(s, shape_disc(40, 10, 2));
    at.capacity = 400;
    stim_t li = sim_stim_light(shape_rect(0, 0, 3, 3), 0.5);
    li.shape.kind = SHAPE_POLYGON, li.shape.nverts = 3;
    li.shape.vx[0] = 2, li.shape.vy[0] = 40, li.shape.vx[1] = 20, li.shape.vy[1] = 46;
    li.shape.vx[2] = 2, li.shape.vy[2] = 46;
    snprintf(li.owner, sizeof li.owner, "someone");
    CHECK(sim_stim_set_base(s, 1000));
    CHECK(sim_stim_add(s, &at, 0, NULL, NULL) == PH_OK);
    CHECK(sim_stim_add(s, &li, 0, NULL, NULL) == PH_OK);
    CHECK(sim_set_param(s, "SO", 9, NULL) == PH_OK);
    if (!*t)
        *t = blob_tracker_create(96, 64, NULL, NULL);
    for (int i = 0; i < steps; i++) {
        if (i == steps / 2 - 1) { /* cut the first blob in two: a split, lineage */
            shape_t cut = shape_rect(20, 0, 9, 64);
            CHECK(sim_remove_particles(s, &cut, NULL, NULL) == PH_OK);
        }
        sim_step(s);
        if (sim_step_count(s) % 10 == 0) {
            sim_view v = sim_get_view(s);
            CHECK(blob_analyze(*t, &v) == PH_OK);
        }
    }
    return s;
}

/* save_all writes a sealed snapshot of s and t into b. */
static void save_all(const sim_t *s, const blob_tracker *t, snap_buf *b)
{
    snap_buf_init(b, 0);
    sim_save(s, b);
    if (t)
        blob_tracker_save(t, b);
    sim_view v = sim_get_view(s);
    snap_header h = {0};
    h.step = v.step, h.seed = sim_seed(s), h.width = (uint32_t)v.w, h.height = (uint32_t)v.h;
    h.particles = v.n, h.stimuli = stim_count(sim_stimuli(s));
    snap_finish(b, &h);
    snap_seal(b);
    CHECK(snap_buf_ok(b));
}

static sim_t *load_all(const snap_buf *b, blob_tracker **t, ph_msg *m)
{
    snap_file f;
    sim_t *s = NULL;
    if (snap_open(b->p, b->len, &f, m) || sim_load(&f, &s, m))
        return NULL;
    if (t && blob_tracker_load(&f, (int)f.h.width, (int)f.h.height, t, m)) {
        sim_destroy(s);
        return NULL;
    }
    return s;
}

/* same_blobs compares every descriptor field that identity and lineage consist of. */
static bool same_blobs(const blob_tracker *a, const blob_tracker *b)
{
    if (blob_count(a) != blob_count(b) || blob_strays(a) != blob_strays(b))
        return false;
    for (uint32_t i = 0; i < blob_count(a); i++) {
        const blob_desc *x = blob_at(a, i), *y = blob_at(b, i);
        if (x->id != y->id || x->parent != y->parent || x->born != y->born ||
            x->lineage_step != y->lineage_step || x->nabsorbed != y->nabsorbed ||
            memcmp(x->absorbed, y->absorbed, sizeof x->absorbed) || x->vx != y->vx ||
            x->vy != y->vy || x->count != y->count)
            return false;
    }
    return true;
}

/* ---- cases --------------------------------------------------------------------------- */

static void test_round_trip_same_future(void)
{
    blob_tracker *t = NULL, *t2 = NULL;
    sim_t *s = busy(400, &t);
    snap_buf b;
    save_all(s, t, &b);
    ph_msg m;
    sim_t *c = load_all(&b, &t2, &m);
    CHECKF(c != NULL, "%s", m.text);
    if (!c)
        return;
    CHECK(sim_hash(c) == sim_hash(s));
    CHECK(same_blobs(t, t2));
    bool lineage = false;
    for (uint32_t i = 0; i < blob_count(t); i++)
        lineage |= blob_at(t, i)->parent != 0 || blob_at(t, i)->nabsorbed != 0;
    CHECKF(lineage, "the scenario must produce lineage for this test to mean anything");
    /* 1000 more steps, with the same commands at the same steps, on both. */
    sim_t *both[2] = {s, c};
    blob_tracker *tr[2] = {t, t2};
    for (int k = 0; k < 2; k++)
        for (int i = 0; i < 1000; i++) {
            if (i == 300) {
                stim_t at = sim_stim_attract(both[k], shape_point(10, 10));
                CHECK(sim_stim_add(both[k], &at, 0, NULL, NULL) == PH_OK);
                CHECK(sim_set_param(both[k], "RA", 30, NULL) == PH_OK);
            }
            if (i == 600)
                CHECK(sim_place(both[k], SIM_PLACE_START, NULL, 10, NULL) == PH_OK);
            sim_step(both[k]);
            if (sim_step_count(both[k]) % 10 == 0) {
                sim_view v = sim_get_view(both[k]);
                CHECK(blob_analyze(tr[k], &v) == PH_OK);
            }
        }
    CHECKF(sim_hash(c) == sim_hash(s), "%016" PRIx64 " vs %016" PRIx64, sim_hash(c), sim_hash(s));
    CHECK(same_blobs(t, t2));
    /* The lineage went on: a tracker started afresh would know none of it. */
    lineage = false;
    for (uint32_t i = 0; i < blob_count(t2); i++)
        lineage |= blob_at(t2, i)->id > 1 || blob_at(t2, i)->nabsorbed != 0;
    CHECK(lineage);
    snap_buf_free(&b);
    sim_destroy(s), sim_destroy(c);
    blob_tracker_destroy(t), blob_tracker_destroy(t2);
}

static void test_reseed_forks(void)
{
    blob_tracker *t = NULL;
    sim_t *s = busy(100, &t);
    snap_buf b;
    save_all(s, NULL, &b);
    sim_t *c = load_all(&b, NULL, NULL), *d = load_all(&b, NULL, NULL);
    sim_reseed(d, 5);
    world_run(c, 100), world_run(d, 100), world_run(s, 100);
    CHECK(sim_hash(c) == sim_hash(s));
    CHECK(sim_hash(d) != sim_hash(s));
    CHECK(sim_seed(d) == 5);
    snap_buf_free(&b);
    sim_destroy(s), sim_destroy(c), sim_destroy(d);
    blob_tracker_destroy(t);
}

/* find_section returns the offset of the section head called tag in b. */
static size_t find_section(const snap_buf *b, const char *tag)
{
    for (uint32_t i = 0; i < b->nsec; i++)
        if (!memcmp(b->p + b->sec[i], tag, 4))
            return b->sec[i];
    return 0;
}

static void test_bit_flip_names_section(void)
{
    blob_tracker *t = NULL;
    sim_t *s = busy(50, &t);
    snap_buf b;
    save_all(s, t, &b);
    const char *tags[] = {"PARM", "SIMS", "ARNA", "PART", "TRAL", "STIM", "BLOB"};
    for (size_t i = 0; i < sizeof tags / sizeof tags[0]; i++) {
        size_t at = find_section(&b, tags[i]);
        size_t len = 0;
        for (int k = 0; k < 8; k++)
            len |= (size_t)b.p[at + 8 + k] << (8 * k);
        /* A bit of the payload's middle, and of the section's length. */
        const size_t spots[] = {at + 16 + len / 2, at + 8};
        for (int k = 0; k < 2; k++) {
            b.p[spots[k]] ^= 0x10;
            snap_file f;
            ph_msg m;
            ph_err e = snap_open(b.p, b.len, &f, &m);
            CHECKF(e == PH_EFORMAT && strstr(m.text, tags[i]), "%s: %s", tags[i], m.text);
            b.p[spots[k]] ^= 0x10;
        }
    }
    snap_file f;
    CHECK(snap_open(b.p, b.len, &f, NULL) == PH_OK);
    snap_buf_free(&b);
    sim_destroy(s);
    blob_tracker_destroy(t);
}

static void test_frame_refusals(void)
{
    blob_tracker *t = NULL;
    sim_t *s = busy(20, &t);
    snap_buf b;
    save_all(s, t, &b);
    snap_file f;
    ph_msg m;
    /* truncated, trailing bytes, wrong magic, newer version, damaged header */
    CHECK(snap_open(b.p, b.len - 1, &f, &m) == PH_EFORMAT && strstr(m.text, "truncated"));
    uint8_t *more = malloc(b.len + 3);
    memcpy(more, b.p, b.len);
    memset(more + b.len, 0, 3);
    CHECK(snap_open(more, b.len + 3, &f, &m) == PH_EFORMAT && strstr(m.text, "trailing"));
    free(more);
    b.p[0] ^= 1;
    CHECK(snap_open(b.p, b.len, &f, &m) == PH_EFORMAT && strstr(m.text, "magic"));
    b.p[0] ^= 1;
    b.p[8] = 2;
    CHECK(snap_open(b.p, b.len, &f, &m) == PH_EFORMAT && strstr(m.text, "newer"));
    b.p[8] = 1;
    b.p[20] ^= 4; /* the step, under the header's checksum */
    CHECK(snap_open(b.p, b.len, &f, &m) == PH_EFORMAT && strstr(m.text, "header checksum"));
    b.p[20] ^= 4;
    CHECK(snap_open(b.p, b.len, &f, &m) == PH_OK);
    CHECK(snap_open(b.p, 10, &f, &m) == PH_EFORMAT && strstr(m.text, "offset"));
    snap_buf_free(&b);
    sim_destroy(s);
    blob_tracker_destroy(t);
}

/* reseal recomputes the checksums after an edit of the content. */
static void reseal(snap_buf *b)
{
    snap_seal(b);
}

static void test_impossible_content_refused(void)
{
    blob_tracker *t = NULL;
    sim_t *s = busy(20, &t);
    snap_buf b;
    save_all(s, t, &b);
    ph_msg m;
    sim_view v = sim_get_view(s);
    size_t part = find_section(&b, "PART") + 16 + 4; /* the first particle record */
    /* onto a wall: the wall at x = 30, y = 0 */
    uint8_t keep[16];
    memcpy(keep, b.p + part, 16);
    b.p[part + 12] = 30, b.p[part + 13] = 0, b.p[part + 14] = 0, b.p[part + 15] = 0;
    reseal(&b);
    CHECK(!load_all(&b, NULL, &m) && strstr(m.text, "PART") && strstr(m.text, "wall"));
    /* onto another particle's cell */
    memcpy(b.p + part + 12, &v.p[1].x, 2);
    memcpy(b.p + part + 14, &v.p[1].y, 2);
    reseal(&b);
    CHECK(!load_all(&b, NULL, &m) && strstr(m.text, "another particle"));
    /* a position off the lattice */
    memcpy(b.p + part, keep, 16);
    float far = 1e9f;
    memcpy(b.p + part, &far, 4);
    reseal(&b);
    CHECK(!load_all(&b, NULL, &m) && strstr(m.text, "off the lattice"));
    memcpy(b.p + part, keep, 16);
    /* a negative trail */
    size_t tral = find_section(&b, "TRAL") + 16;
    float neg = -1.0f, tk;
    memcpy(&tk, b.p + tral, 4);
    memcpy(b.p + tral, &neg, 4);
    reseal(&b);
    CHECK(!load_all(&b, NULL, &m) && strstr(m.text, "TRAL"));
    /* -0, which the sensory stage would read as off the lattice */
    neg = -0.0f;
    memcpy(b.p + tral, &neg, 4);
    reseal(&b);
    CHECK(!load_all(&b, NULL, &m) && strstr(m.text, "TRAL") && strstr(m.text, "-0"));
    memcpy(b.p + tral, &tk, 4);
    /* a parameter out of range: SA is the first, after its count and name */
    size_t parm = find_section(&b, "PARM") + 16 + 4 + 2 + 2;
    double sa, big = 500;
    memcpy(&sa, b.p + parm, 8);
    memcpy(b.p + parm, &big, 8);
    reseal(&b);
    CHECK(!load_all(&b, NULL, &m) && strstr(m.text, "PARM") && strstr(m.text, "SA"));
    memcpy(b.p + parm, &sa, 8);
    reseal(&b);
    sim_t *c = load_all(&b, NULL, &m);
    CHECKF(c && sim_hash(c) == sim_hash(s), "%s", m.text);
    sim_destroy(c);
    snap_buf_free(&b);
    sim_destroy(s);
    blob_tracker_destroy(t);
}

/* The scheduler rides at the end of SIMS: absent means serial (so snapshots from before
 * it read as before), 1 is strips, and anything else is refused by name rather than
 * taken for some scheduler. */
static void test_scheduler_field(void)
{
    blob_tracker *t = NULL;
    sim_t *s = busy(20, &t);
    sim_set_scheduler(s, SIM_SCHED_STRIPS);
    world_run(s, 5);
    snap_buf b;
    save_all(s, NULL, &b);
    ph_msg m;
    size_t field = find_section(&b, "SIMS") + 16 + 44; /* after seed .. moves_last */
    uint32_t v;
    memcpy(&v, b.p + field, 4);
    CHECKF(v == SIM_SCHED_STRIPS, "the field holds %u", v);
    sim_t *c = load_all(&b, NULL, &m);
    CHECKF(c && sim_get_scheduler(c) == SIM_SCHED_STRIPS && sim_hash(c) == sim_hash(s), "%s",
           c ? "" : m.text);
    sim_destroy(c);
    const uint32_t bad[] = {SIM_SCHED_SERIAL, SIM_SCHED_COUNT, 0xffffffffu};
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        memcpy(b.p + field, &bad[i], 4);
        reseal(&b);
        c = load_all(&b, NULL, &m);
        CHECKF(!c && strstr(m.text, "SIMS") && strstr(m.text, "scheduler"),
               "scheduler %u: %s", bad[i], c ? "loaded" : m.text);
        sim_destroy(c);
    }
    snap_buf_free(&b);
    /* a serial world writes no field, and loads as serial */
    sim_set_scheduler(s, SIM_SCHED_SERIAL);
    save_all(s, NULL, &b);
    c = load_all(&b, NULL, &m);
    CHECKF(c && sim_get_scheduler(c) == SIM_SCHED_SERIAL, "%s", c ? "strips" : m.text);
    sim_destroy(c);
    snap_buf_free(&b);
    sim_destroy(s);
    blob_tracker_destroy(t);
}

/* Every byte of the model's sections decides the future (but the last motor stage's
 * move count, a statistic). So any change to one that still loads must change sim_hash:
 * one bit of every byte is flipped in turn, resealed and loaded. A change that loads
 * and hashes the same is state the hash does not cover. */
static void test_hash_covers_snapshot(void)
{
    params_t p = params_default();
    ph_msg m;
    arena_t *a = arena_box(12, 10, &m);
    arena_set(a, 2, 2, ARENA_START);
    sim_t *s = sim_create(a, &p, 3, &m);
    arena_destroy(a);
    world_blob(s, 6, 5, 12);
    stim_t at = sim_stim_attract(s, shape_point(3, 3));
    at.capacity = 50;
    stim_t li = sim_stim_light(shape_disc(8, 8, 2), 0.5);
    snprintf(li.owner, sizeof li.owner, "ab");
    CHECK(sim_stim_add(s, &at, 0, NULL, NULL) == PH_OK);
    CHECK(sim_stim_add(s, &li, 0, NULL, NULL) == PH_OK);
    world_run(s, 7);
    snap_buf b;
    save_all(s, NULL, &b);
    uint64_t h0 = sim_hash(s);
    size_t sims = find_section(&b, "SIMS") + 16, moves_last = sims + 40;
    int loaded = 0, unhashed = 0;
    for (size_t i = SNAP_HEADER_BYTES; i < b.len; i++) {
        bool head = false;
        for (uint32_t k = 0; k < b.nsec; k++)
            head |= i >= b.sec[k] && i < b.sec[k] + 16;
        if (head || (i >= moves_last && i < moves_last + 4))
            continue;
        uint8_t bit = (uint8_t)(1u << (i % 8));
        b.p[i] ^= bit;
        /* the header's counts are checked against the sections: keep them agreeing */
        reseal(&b);
        sim_t *c = load_all(&b, NULL, NULL);
        if (c) {
            loaded++;
            if (sim_hash(c) == h0) {
                unhashed++;
                fprintf(stderr, "  byte %zu (bit %u) changes the state but not the hash\n", i,
                        bit);
            }
            sim_destroy(c);
        }
        b.p[i] ^= bit;
    }
    CHECKF(unhashed == 0, "%d of %d loadable changes were not hashed", unhashed, loaded);
    CHECKF(loaded > 500, "only %d changes loaded", loaded);
    snap_buf_free(&b);
    sim_destroy(s);
}

static void test_writer_reader(void)
{
    snap_buf b;
    snap_buf_init(&b, 0);
    snap_begin(&b, "PARM"); /* a tag of version 1: the frame refuses others */
    snap_u8(&b, 0xab), snap_u16(&b, 0x1234), snap_u32(&b, 0xdeadbeef);
    snap_u64(&b, UINT64_C(0x0102030405060708)), snap_f32(&b, 1.5f), snap_f64(&b, -2.25);
    snap_str(&b, "hello");
    snap_end(&b);
    snap_header h = {0};
    snap_finish(&b, &h);
    snap_seal(&b);
    /* little-endian on the wire, whatever the host */
    CHECK(b.p[SNAP_HEADER_BYTES + 16 + 1] == 0x34 && b.p[SNAP_HEADER_BYTES + 16 + 2] == 0x12);
    snap_file f;
    snap_reader r;
    CHECK(snap_open(b.p, b.len, &f, NULL) == PH_OK);
    CHECK(snap_section_reader(&f, "PARM", &r, NULL) == PH_OK);
    CHECK(snap_get_u8(&r) == 0xab && snap_get_u16(&r) == 0x1234);
    CHECK(snap_get_u32(&r) == 0xdeadbeef && snap_get_u64(&r) == UINT64_C(0x0102030405060708));
    CHECK(snap_get_f32(&r) == 1.5f && snap_get_f64(&r) == -2.25);
    char s[8];
    snap_get_str(&r, s, sizeof s);
    CHECK(!strcmp(s, "hello") && snap_done(&r, NULL) == PH_OK);
    CHECK(snap_get_u8(&r) == 0 && r.bad); /* past the end: zero, and bad */
    ph_msg m;
    CHECK(snap_section_reader(&f, "NONE", &r, &m) == PH_EFORMAT && strstr(m.text, "NONE"));
    /* the checksum is zlib's crc32 over tag, length and payload */
    uLong c = crc32(0, b.p + SNAP_HEADER_BYTES, 4);
    c = crc32(c, b.p + SNAP_HEADER_BYTES + 8, 8);
    c = crc32(c, b.p + SNAP_HEADER_BYTES + 16, (uInt)(b.len - SNAP_HEADER_BYTES - 16));
    uint32_t stored = 0;
    for (int k = 0; k < 4; k++)
        stored |= (uint32_t)b.p[SNAP_HEADER_BYTES + 4 + k] << (8 * k);
    CHECK(stored == (uint32_t)c);
    snap_buf_free(&b);
}

/* ---- what no live world holds, and what it does --------------------------------------- */

/* put_trail sets every trail value of a snapshot of s: v on free cells, 0 on walls. */
static void put_trail(snap_buf *b, const sim_t *s, float v)
{
    sim_view sv = sim_get_view(s);
    uint8_t *t = b->p + find_section(b, "TRAL") + 16;
    for (int y = 0; y < sv.h; y++)
        for (int x = 0; x < sv.w; x++) {
            float c = sv.cell[sim_view_index(&sv, x, y)] == SIM_WALL ? 0.0f : v;
            memcpy(t + ((size_t)y * sv.w + x) * 4, &c, 4);
        }
    reseal(b);
}

/* trail_ok: every trail value of s is finite, not negative and at most SIM_TRAIL_MAX. */
static bool trail_ok(const sim_t *s)
{
    sim_view v = sim_get_view(s);
    for (int y = 0; y < v.h; y++)
        for (int x = 0; x < v.w; x++) {
            float t = v.trail[sim_view_index(&v, x, y)];
            if (!(t >= 0.0f && t <= SIM_TRAIL_MAX))
                return false;
        }
    return true;
}

/* A trail of FLT_MAX loaded, and the next diffusion's sums overflowed to inf: the world's
 * own snapshot was then refused. A trail above SIM_TRAIL_MAX is refused; one at it, driven
 * as hard as the model allows (no damping, the largest deposit, stacked attractants of
 * the largest value), stays finite and at most the bound, and saves and loads again. */
static void test_trail_bound(void)
{
    blob_tracker *t = NULL;
    sim_t *s = busy(20, &t);
    snap_buf b;
    save_all(s, NULL, &b);
    ph_msg m;
    put_trail(&b, s, FLT_MAX);
    sim_t *c = load_all(&b, NULL, &m);
    CHECKF(!c && strstr(m.text, "TRAL") && strstr(m.text, "above"), "%s",
           c ? "a trail of FLT_MAX loaded" : m.text);
    sim_destroy(c);
    put_trail(&b, s, nextafterf(SIM_TRAIL_MAX, FLT_MAX));
    CHECK(!load_all(&b, NULL, &m) && strstr(m.text, "TRAL"));
    /* trail on a wall: walls hold 0 (set_wall_cell clears it, diffusion writes 0) */
    put_trail(&b, s, 1.0f);
    sim_view sv = sim_get_view(s);
    float one = 1.0f;
    memcpy(b.p + find_section(&b, "TRAL") + 16 + (size_t)(5 * sv.w + 30) * 4, &one, 4);
    reseal(&b);
    c = load_all(&b, NULL, &m);
    CHECKF(!c && strstr(m.text, "TRAL") && strstr(m.text, "wall"), "%s",
           c ? "trail on a wall loaded" : m.text);
    sim_destroy(c);
    put_trail(&b, s, SIM_TRAIL_MAX);
    c = load_all(&b, NULL, &m);
    CHECKF(c != NULL, "a trail at the bound: %s", m.text);
    if (c) {
        CHECK(sim_set_param(c, "damping", 0, NULL) == PH_OK);
        CHECK(sim_set_param(c, "depT", 1e6, NULL) == PH_OK);
        for (int i = 0; i < 20; i++) {
            stim_t at = sim_stim_attract(c, shape_disc(48, 32, 20));
            at.value = at.covered = 1e6;
            CHECK(sim_stim_add(c, &at, 0, NULL, NULL) == PH_OK);
        }
        world_run(c, 30);
        CHECK(trail_ok(c));
        snap_buf b2;
        save_all(c, NULL, &b2);
        sim_t *d = load_all(&b2, NULL, &m);
        CHECKF(d && sim_hash(d) == sim_hash(c), "its own snapshot: %s",
               d ? "another hash" : m.text);
        sim_destroy(d);
        snap_buf_free(&b2);
    }
    sim_destroy(c);
    snap_buf_free(&b);
    sim_destroy(s);
    blob_tracker_destroy(t);
}

/* SNAPSHOT.md: the reader refuses a section it does not know how to check. */
static void test_unknown_section_refused(void)
{
    blob_tracker *t = NULL;
    sim_t *s = busy(20, &t);
    snap_buf b;
    snap_buf_init(&b, 0);
    sim_save(s, &b);
    blob_tracker_save(t, &b);
    snap_begin(&b, "XTRA");
    snap_u32(&b, 42);
    snap_end(&b);
    sim_view v = sim_get_view(s);
    snap_header h = {0};
    h.step = v.step, h.seed = sim_seed(s), h.width = (uint32_t)v.w, h.height = (uint32_t)v.h;
    h.particles = v.n, h.stimuli = stim_count(sim_stimuli(s));
    snap_finish(&b, &h);
    snap_seal(&b);
    snap_file f;
    ph_msg m;
    ph_err e = snap_open(b.p, b.len, &f, &m);
    CHECKF(e == PH_EFORMAT && strstr(m.text, "XTRA") && strstr(m.text, "not a section"), "%s",
           e ? m.text : "an unknown section was taken");
    snap_buf_free(&b);
    sim_destroy(s);
    blob_tracker_destroy(t);
}

/* blob_refused: the snapshot b, with its first blob's field at `off` (in the descriptor)
 * set to the n bytes of v, is refused naming BLOB and `what`. */
static void blob_refused(snap_buf *b, size_t off, const void *v, size_t n, const char *what)
{
    size_t d = find_section(b, "BLOB") + 16 + 40; /* the options, step, ids: 40 bytes */
    uint8_t keep[8];
    memcpy(keep, b->p + d + off, n);
    memcpy(b->p + d + off, v, n);
    reseal(b);
    blob_tracker *t = NULL;
    ph_msg m;
    sim_t *s = load_all(b, &t, &m);
    CHECKF(!s && strstr(m.text, "BLOB") && strstr(m.text, what), "%s: %s", what,
           s ? "loaded" : m.text);
    sim_destroy(s);
    blob_tracker_destroy(t);
    memcpy(b->p + d + off, keep, n);
    reseal(b);
}

/* A descriptor is what an analysis made: m_blob_nan's count of 2^32 - 1 and NaN centroid
 * were served by `blobs` as "count":4294967295,"cx":null. */
static void test_blob_descriptors_checked(void)
{
    blob_tracker *t = NULL;
    sim_t *s = busy(50, &t);
    CHECKF(blob_count(t) > 0, "the scenario must have blobs");
    snap_buf b;
    save_all(s, t, &b);
    uint32_t huge = 0xffffffffu, zero = 0;
    double nan = NAN, big = 1e9;
    blob_refused(&b, 8, &huge, 4, "count");
    blob_refused(&b, 8, &zero, 4, "count");
    blob_refused(&b, 12, &huge, 4, "area");
    blob_refused(&b, 24, &huge, 4, "box"); /* x1 */
    blob_refused(&b, 68, &nan, 8, "cx");
    blob_refused(&b, 76, &big, 8, "cy");
    blob_refused(&b, 92, &nan, 8, "eccentricity");
    blob_refused(&b, 124, &nan, 8, "mean flux");
    blob_refused(&b, 132, &big, 8, "vx");
    uint64_t later = UINT64_MAX;
    blob_refused(&b, 148, &later, 8, "born");
    /* and the untouched snapshot still loads, the same */
    blob_tracker *t2 = NULL;
    ph_msg m;
    sim_t *c = load_all(&b, &t2, &m);
    CHECKF(c && same_blobs(t, t2), "%s", c ? "other blobs" : m.text);
    sim_destroy(c);
    blob_tracker_destroy(t2);
    snap_buf_free(&b);
    sim_destroy(s);
    blob_tracker_destroy(t);
}

/* Blob ids are int32 in BLOBS: one of 2^31 or more went out negative, and every C and
 * Python receiver refused the whole message as forged (blob_consistent: id < 1); at 2^32
 * the next id wrapped to 0, and the tracker's own snapshot was refused ("next id 0"). A
 * snapshot whose next id is 2 below the bound stands for weeks of splits: the ids go on
 * to the bound, then start again at 1, passing over those still in use, and the state
 * saves and loads again, the same. */
static void test_blob_ids_wrap_below_int32(void)
{
    blob_tracker *t = NULL;
    sim_t *s = busy(50, &t);
    uint32_t nold = blob_count(t), old[BLOB_MAX_LISTED];
    CHECKF(nold > 0 && blob_at(t, 0)->id == 1, "the scenario must hold blob 1");
    for (uint32_t i = 0; i < nold; i++)
        old[i] = blob_at(t, i)->id;
    snap_buf b;
    save_all(s, t, &b);
    uint32_t next = BLOB_ID_MAX - 1;
    memcpy(b.p + find_section(&b, "BLOB") + 16 + 28, &next, 4);
    reseal(&b);
    blob_tracker *t2 = NULL, *t3 = NULL;
    ph_msg m;
    sim_t *c = load_all(&b, &t2, &m);
    CHECKF(c != NULL, "%s", m.text);
    snap_buf_free(&b);
    if (!c)
        goto out;
    const double at[][2] = {{50, 52}, {88, 56}, {88, 6}}; /* three new blobs: new ids */
    for (size_t i = 0; i < sizeof at / sizeof at[0]; i++)
        world_blob(c, at[i][0], at[i][1], 60);
    sim_step(c);
    sim_view v = sim_get_view(c);
    CHECK(blob_analyze(t2, &v) == PH_OK);
    bool high = false, wrapped = false;
    for (uint32_t i = 0; i < blob_count(t2); i++) {
        uint32_t id = blob_at(t2, i)->id;
        CHECKF(id >= 1 && id <= BLOB_ID_MAX, "blob %u has id %u, beyond %u", i, id,
               (unsigned)BLOB_ID_MAX);
        CHECKF(i == 0 || id > blob_at(t2, i - 1)->id, "blob %u: id %u twice", i, id);
        high |= id == BLOB_ID_MAX;
        bool was = false;
        for (uint32_t k = 0; k < nold; k++)
            was |= old[k] == id;
        wrapped |= id < BLOB_ID_MAX - 1 && !was;
    }
    CHECKF(high && wrapped, "%u blobs: the ids reached the bound (%d) and began again (%d)",
           blob_count(t2), high, wrapped);
    save_all(c, t2, &b);
    sim_t *d = load_all(&b, &t3, &m);
    CHECKF(d && same_blobs(t2, t3), "%s", d ? "other blobs" : m.text);
    sim_destroy(d);
    snap_buf_free(&b);
out:
    sim_destroy(c);
    blob_tracker_destroy(t2);
    blob_tracker_destroy(t3);
    sim_destroy(s);
    blob_tracker_destroy(t);
}

/* The first stimulus's values (busy's attractant: a disc, no vertices): after the id
 * base, next id, count (12 bytes), its id and four u8 (8) and its geometry (40). */
#define STIM_VALUES (12 + 8 + 40)

static void stim_put(snap_buf *b, size_t off, const void *v, size_t n)
{
    memcpy(b->p + find_section(b, "STIM") + 16 + STIM_VALUES + off, v, n);
    reseal(b);
}

/* Consumption and placement as the live store makes them: remaining is the capacity or
 * less, above 0, and 0 for an endless one; placed is a step the model has reached. */
static void test_stimuli_consumption_and_placement(void)
{
    blob_tracker *t = NULL;
    sim_t *s = busy(20, &t);
    snap_buf b;
    save_all(s, NULL, &b);
    uint8_t keep[56];
    memcpy(keep, b.p + find_section(&b, "STIM") + 16 + STIM_VALUES, sizeof keep);
    const struct {
        size_t off;
        double v;
        const char *what;
    } bad[] = {
        {24, 1e300, "remaining"}, /* capacity 400 */
        {24, 401, "remaining"},
        {24, 0, "remaining"}, /* exhausted: it is removed then */
        {16, 0, "endless"},   /* capacity 0 with some remaining */
    };
    ph_msg m;
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        stim_put(&b, bad[i].off, &bad[i].v, 8);
        sim_t *c = load_all(&b, NULL, &m);
        CHECKF(!c && strstr(m.text, "STIM") && strstr(m.text, bad[i].what), "%s %g: %s",
               bad[i].what, bad[i].v, c ? "loaded" : m.text);
        sim_destroy(c);
        stim_put(&b, 0, keep, sizeof keep);
    }
    /* m_stim_placed_future (listed as "placed":-1) and m_stim_placed_wrap (an expiry of
     * 100 after 2^64 - 50, which wrapped: gone at once) */
    const uint64_t placed[][2] = {{0, UINT64_MAX}, {100, UINT64_MAX - 49}, {0, 21}};
    for (size_t i = 0; i < sizeof placed / sizeof placed[0]; i++) {
        stim_put(&b, 40, placed[i], 16);
        sim_t *c = load_all(&b, NULL, &m);
        CHECKF(!c && strstr(m.text, "STIM") && strstr(m.text, "placed"), "placed %" PRIu64 ": %s",
               placed[i][1], c ? "loaded" : m.text);
        sim_destroy(c);
        stim_put(&b, 0, keep, sizeof keep);
    }
    sim_t *c = load_all(&b, NULL, &m);
    CHECKF(c && sim_hash(c) == sim_hash(s), "%s", c ? "another hash" : m.text);
    sim_destroy(c);
    snap_buf_free(&b);
    sim_destroy(s);
    blob_tracker_destroy(t);
}

/* Stimulus ids went past 2^31 - 1 (negative in STIMULI's int32), a reset then could not go
 * on from the last id and started again at 1 silently, and at 2^32 the id 0 was issued,
 * which no request names, and the store's own snapshot was refused. Now past STIM_ID_MAX
 * they start again at 1, passing over the ids in use, and the store keeps its id order. */
static void test_stim_ids_wrap_below_int32(void)
{
    blob_tracker *t = NULL;
    sim_t *s = busy(20, &t);
    snap_buf b;
    save_all(s, NULL, &b);
    uint32_t next = STIM_ID_MAX - 1;
    memcpy(b.p + find_section(&b, "STIM") + 16 + 4, &next, 4);
    reseal(&b);
    ph_msg m;
    sim_t *c = load_all(&b, NULL, &m), *d = NULL;
    CHECKF(c != NULL, "%s", m.text);
    snap_buf_free(&b);
    if (!c)
        goto out;
    const stim_store *ss = sim_stimuli(c);
    uint32_t live = stim_count(ss);
    stim_t at = sim_stim_attract(c, shape_disc(60, 50, 2));
    uint32_t id = 0, got[4];
    for (uint32_t want = STIM_ID_MAX - 1; want <= STIM_ID_MAX; want++) {
        CHECK(sim_stim_add(c, &at, 0, &id, &m) == PH_OK);
        CHECKF(id == want, "id %u, not %u", id, want);
    }
    CHECK(!stim_wrapped(ss));
    /* past the bound, from 1 again (this world's ids in use are 1001 on) */
    for (int i = 0; i < 4; i++) {
        CHECKF(sim_stim_add(c, &at, 0, &got[i], &m) == PH_OK, "%s", m.text);
        CHECKF(got[i] == (uint32_t)i + 1, "id %u after the bound, not %d", got[i], i + 1);
    }
    CHECK(stim_wrapped(ss) && stim_count(ss) == live + 6);
    for (uint32_t i = 1; i < stim_count(ss); i++)
        CHECKF(stim_at(ss, i - 1)->id < stim_at(ss, i)->id, "ids out of order at %u", i);
    for (uint32_t i = 0; i < stim_count(ss); i++)
        CHECK(stim_find(ss, stim_at(ss, i)->id) == stim_at(ss, i));
    save_all(c, NULL, &b);
    d = load_all(&b, NULL, &m);
    CHECKF(d && sim_hash(d) == sim_hash(c), "%s", d ? "another hash" : m.text);
    CHECK(d && stim_wrapped(sim_stimuli(d)));
    snap_buf_free(&b);
    /* ids in use are passed over: a world holding 1 and 3, its next id at the bound */
    params_t q = params_default();
    sim_t *w = world_box(64, &q, 1), *x = NULL;
    for (int i = 0; i < 3; i++)
        CHECK(sim_stim_add(w, &at, 0, &id, NULL) == PH_OK && id == (uint32_t)i + 1);
    CHECK(sim_stim_remove(w, 2, NULL) == PH_OK);
    save_all(w, NULL, &b);
    next = STIM_ID_MAX;
    memcpy(b.p + find_section(&b, "STIM") + 16 + 4, &next, 4);
    reseal(&b);
    x = load_all(&b, NULL, &m);
    CHECKF(x != NULL, "%s", m.text);
    snap_buf_free(&b);
    if (x) {
        uint32_t want[] = {STIM_ID_MAX, 2, 4};
        for (int i = 0; i < 3; i++) {
            CHECK(sim_stim_add(x, &at, 0, &id, &m) == PH_OK);
            CHECKF(id == want[i], "id %u, not %u (1 and 3 are in use)", id, want[i]);
        }
        const stim_store *xs = sim_stimuli(x);
        CHECK(stim_count(xs) == 5 && stim_at(xs, 0)->id == 1 && stim_at(xs, 4)->id == STIM_ID_MAX);
    }
    sim_destroy(w);
    sim_destroy(x);
    /* a reset goes on from the last id (world_reset) */
    params_t p = params_default();
    sim_t *fresh = world_box(64, &p, 1);
    CHECKF(sim_stim_set_base(fresh, stim_next_id(ss) - 1), "a reset after id %u cannot go on",
           stim_next_id(ss) - 1);
    sim_destroy(fresh);
out:
    sim_destroy(c);
    sim_destroy(d);
    sim_destroy(s);
    blob_tracker_destroy(t);
}

/* An expiry is an age: placed + expires wrapped for a model near step 2^64, and the
 * stimulus vanished at its first step. */
static void test_expiry_does_not_wrap(void)
{
    blob_tracker *t = NULL;
    sim_t *s = busy(20, &t);
    snap_buf b;
    save_all(s, NULL, &b);
    uint64_t step = UINT64_MAX - 10, expiry[2] = {100, UINT64_MAX - 10};
    memcpy(b.p + 16, &step, 8);                                /* the header's step */
    memcpy(b.p + find_section(&b, "SIMS") + 16 + 8, &step, 8); /* and the model's */
    stim_put(&b, 40, expiry, 16);
    ph_msg m;
    sim_t *c = load_all(&b, NULL, &m);
    CHECKF(c != NULL, "%s", m.text);
    if (c) {
        uint32_t n = stim_count(sim_stimuli(c));
        world_run(c, 3);
        CHECKF(stim_count(sim_stimuli(c)) == n, "%u stimuli, then %u", n,
               stim_count(sim_stimuli(c)));
    }
    sim_destroy(c);
    snap_buf_free(&b);
    sim_destroy(s);
    blob_tracker_destroy(t);
}

/* The internal position's reach is the lattice, not a neighbourhood of its cell: a
 * blocked oscillatory particle keeps pushing (MODEL.md 2.5) across whatever is occupied
 * ahead of it, and a wall may be added under where it has got to. So a snapshot with a
 * position far from its cell, or rounding to a wall, is a live world's, and loads with
 * the same future (m_part_far and m_part_inwall hold such states). */
static void test_far_positions_are_live(void)
{
    params_t p = params_default();
    p.oscillatory = true, p.pID = 0.001, p.SO = 9;
    sim_t *s = world_box(32, &p, 11);
    world_blob(s, 16, 16, 900);
    float reach = 0;
    uint32_t far = 0;
    for (int i = 0; i < 3000 && reach < 12; i++) {
        sim_step(s);
        sim_view v = sim_get_view(s);
        for (uint32_t k = 0; k < v.n; k++) {
            float d = fmaxf(fabsf(v.p[k].fx - v.p[k].x), fabsf(v.p[k].fy - v.p[k].y));
            if (d > reach)
                reach = d, far = k;
        }
    }
    CHECKF(reach >= 12, "a live run took positions %g cells from their cells, no further", reach);
    /* a wall under the far particle's position (not under its cell: 12 cells off) */
    sim_view v = sim_get_view(s);
    int wx = (int)floorf(v.p[far].fx + 0.5f), wy = (int)floorf(v.p[far].fy + 0.5f);
    shape_t wall = shape_rect(wx, wy, 1, 1);
    CHECK(sim_set_walls(s, &wall, true, NULL, NULL) == PH_OK);
    snap_buf b;
    save_all(s, NULL, &b);
    ph_msg m;
    sim_t *c = load_all(&b, NULL, &m);
    CHECKF(c && sim_hash(c) == sim_hash(s), "%s", c ? "another hash" : m.text);
    if (c) {
        world_run(c, 50), world_run(s, 50);
        CHECK(sim_hash(c) == sim_hash(s));
    }
    sim_destroy(c);
    snap_buf_free(&b);
    sim_destroy(s);
}

/* A snapshot file's header is held to the file's size before the rest is read: a 1 GiB
 * sparse file whose header says a few KB took 8 s and 1 GB of memory to refuse. */
static void test_file_size_checked_first(void)
{
    blob_tracker *t = NULL;
    sim_t *s = busy(5, &t);
    snap_buf b;
    save_all(s, t, &b);
    char path[] = "/tmp/snap_test.XXXXXX";
    int fd = mkstemp(path);
    CHECK(fd >= 0 && write(fd, b.p, b.len) == (ssize_t)b.len);
    file_data fdata;
    ph_msg m;
    CHECK(file_read_checked(path, "snapshot", (size_t)1 << 31, SNAP_HEADER_BYTES,
                            snap_check_head, NULL, &fdata, &m) == PH_OK);
    CHECK(fdata.len == b.len && !memcmp(fdata.data, b.p, b.len));
    file_free(&fdata);
    CHECK(ftruncate(fd, (off_t)1 << 30) == 0);
    close(fd);
    ph_err e = file_read_checked(path, "snapshot", (size_t)1 << 31, SNAP_HEADER_BYTES,
                                 snap_check_head, NULL, &fdata, &m);
    CHECKF(e == PH_EFORMAT && strstr(m.text, "trailing bytes") && strstr(m.text, path) &&
           fdata.data == NULL, "%s", e ? m.text : "read");
    /* shorter than the header says, and shorter than a header */
    CHECK(truncate(path, (off_t)b.len - 1) == 0);
    e = file_read_checked(path, "snapshot", (size_t)1 << 31, SNAP_HEADER_BYTES, snap_check_head,
                          NULL, &fdata, &m);
    CHECKF(e == PH_EFORMAT && strstr(m.text, "truncated"), "%s", e ? m.text : "read");
    CHECK(truncate(path, 50) == 0);
    e = file_read_checked(path, "snapshot", (size_t)1 << 31, SNAP_HEADER_BYTES, snap_check_head,
                          NULL, &fdata, &m);
    CHECKF(e == PH_EFORMAT && strstr(m.text, "too short"), "%s", e ? m.text : "read");
    unlink(path);
    snap_buf_free(&b);
    sim_destroy(s);
    blob_tracker_destroy(t);
}

static const tcase cases[] = {
    {"writer_reader", test_writer_reader},
    {"round_trip_same_future", test_round_trip_same_future},
    {"reseed_forks", test_reseed_forks},
    {"bit_flip_names_section", test_bit_flip_names_section},
    {"frame_refusals", test_frame_refusals},
    {"impossible_content_refused", test_impossible_content_refused},
    {"scheduler_field", test_scheduler_field},
    {"hash_covers_snapshot", test_hash_covers_snapshot},
    {"trail_bound", test_trail_bound},
    {"unknown_section_refused", test_unknown_section_refused},
    {"blob_descriptors_checked", test_blob_descriptors_checked},
    {"blob_ids_wrap_below_int32", test_blob_ids_wrap_below_int32},
    {"stimuli_consumption_and_placement", test_stimuli_consumption_and_placement},
    {"stim_ids_wrap_below_int32", test_stim_ids_wrap_below_int32},
    {"expiry_does_not_wrap", test_expiry_does_not_wrap},
    {"far_positions_are_live", test_far_positions_are_live},
    {"file_size_checked_first", test_file_size_checked_first},
    {NULL, NULL},
};

int main(int argc, char **argv)
{
    return tcase_main(cases, argc, argv);
}
