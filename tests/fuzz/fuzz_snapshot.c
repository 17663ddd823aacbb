/* fuzz_snapshot.c - libFuzzer target: arbitrary bytes as a snapshot file, checked
 * (snap_open) and, when whole, loaded into a small live daemon (persist_apply: the
 * model, its stimuli, the blob tracker, the world and the telemetry settings), which
 * then steps and analyses. Every input must be refused with a message or load into a
 * state the model can step without a sanitizer report, and whose own snapshot, taken
 * then, loads again.
 *
 * Mutated bytes rarely keep their checksums, so each input is also tried with every
 * checksum recomputed (msgs/SNAPSHOT.md's frame): that is what takes the fuzzer past
 * the frame into the sections' own checks. */
#include "cmd.h"
#include "fuzz.h"
#include "persist.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <zlib.h>

static physd *world;
static char outcome[64] = "(none)";

/* The world is rebuilt from its config, so that an outcome cannot depend on inputs
 * before it. */
void fuzz_fresh(void)
{
    physd_destroy(world);
    world = NULL;
}

/* "<as it came>|<with its checksums recomputed>", each "refused" (by the frame's
 * checks), "not loaded" (by a section's) or "loaded". */
const char *fuzz_outcome(void)
{
    return outcome;
}

static void setup(void)
{
    ph_msg m;
    static const char cfg[] = "{\"arena\": {\"width\": 40, \"height\": 40}, \"setup\": "
                              "[{\"cmd\": \"add_blob\", \"x\": 20, \"y\": 20, \"n\": 100}],"
                              "\"telemetry\": {\"enabled\": false}}";
    cfg_t *c = cfg_parse(cfg, strlen(cfg), "fuzz", ".", &m);
    if (c)
        c->mode = CFG_LOCKSTEP;
    if (!c || !(world = physd_create(c, 0, &m)))
        abort();
}

static uint64_t le(const uint8_t *p, int n)
{
    uint64_t v = 0;
    for (int i = 0; i < n; i++)
        v |= (uint64_t)p[i] << (8 * i);
    return v;
}

static void put(uint8_t *p, uint32_t v)
{
    for (int i = 0; i < 4; i++)
        p[i] = (uint8_t)(v >> (8 * i));
}

/* reseal recomputes the checksums of a snapshot's sections and header, as far as its
 * section lengths lead within the bytes. */
static void reseal(uint8_t *p, size_t len)
{
    if (len < SNAP_HEADER_BYTES)
        return;
    uint32_t n = (uint32_t)le(p + 80, 4);
    size_t at = SNAP_HEADER_BYTES;
    for (uint32_t i = 0; i < n && i < SNAP_MAX_SECTIONS && len - at >= SNAP_SECTION_HEAD; i++) {
        uint64_t body = le(p + at + 8, 8);
        if (body > len - at - SNAP_SECTION_HEAD)
            break;
        uLong c = crc32(0, p + at, 4);
        c = crc32(c, p + at + 8, 8);
        c = crc32(c, p + at + SNAP_SECTION_HEAD, (uInt)body);
        put(p + at + 4, (uint32_t)c);
        at += SNAP_SECTION_HEAD + body;
    }
    put(p + 92, (uint32_t)crc32(0, p, 92));
}

/* save_again: a loaded world behaves like a live one, so what it saves after stepping
 * must load again (a trail of FLT_MAX loaded, overflowed to inf in the next diffusion,
 * and the daemon's own snapshots were then refused: with keep 1 the data directory could
 * not be recovered), and as the same state. Aborts, saying which, otherwise. */
static void save_again(void)
{
    snap_buf b;
    persist_snapshot(world, 0, &b);
    snap_seal(&b);
    uint64_t hash = sim_hash(world_sim(world->world));
    snap_file f;
    ph_msg m;
    m.text[0] = 0;
    if (snap_buf_ok(&b) && (snap_open(b.p, b.len, &f, &m) != PH_OK ||
                            persist_apply(world, &f, true, true, &m) != PH_OK)) {
        fprintf(stderr, "a loaded world's own snapshot was refused: %s\n", m.text);
        abort();
    }
    if (snap_buf_ok(&b) && sim_hash(world_sim(world->world)) != hash) {
        fprintf(stderr, "a loaded world's own snapshot loads as another state\n");
        abort();
    }
    snap_buf_free(&b); /* without memory it was not made: nothing to check */
}

static const char *load(const unsigned char *data, size_t len)
{
    snap_file f;
    ph_msg m;
    m.text[0] = 0;
    if (snap_open(data, len, &f, &m) != PH_OK) {
        if (!m.text[0])
            abort(); /* a refusal always says why */
        return "refused";
    }
    m.text[0] = 0;
    if (persist_apply(world, &f, true, true, &m) != PH_OK) {
        if (!m.text[0])
            abort();
        return "not loaded";
    }
    for (int i = 0; i < 3; i++)
        world_step(world->world, NULL, NULL);
    world_blobs_now(world->world);
    sim_hash(world_sim(world->world));
    save_again();
    /* A big world loaded stays loaded: shrink it back for the next input. */
    if (sim_particle_count(world_sim(world->world)) > 5000) {
        ph_msg r;
        cmd_reset(world, 1, &r);
    }
    return "loaded";
}

int LLVMFuzzerTestOneInput(const unsigned char *data, size_t len)
{
    if (!world)
        setup();
    const char *raw = load(data, len);
    snprintf(outcome, sizeof outcome, "%s|-", raw);
    uint8_t *copy = malloc(len ? len : 1);
    if (!copy)
        return 0;
    memcpy(copy, data, len);
    reseal(copy, len);
    snprintf(outcome, sizeof outcome, "%s|%s", raw, load(copy, len));
    free(copy);
    return 0;
}
