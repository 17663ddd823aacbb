/* fuzz_journal.c - libFuzzer target: arbitrary bytes as a journal, read (journal_read)
 * and replayed onto a small live daemon as recovery replays one (recover_bytes: each
 * record at its point, commands through the command table, stepping in between, at
 * most 4 steps an input). Every input must be read to a good prefix and replayed
 * without a sanitizer report; the good prefix must read again the same. Each input is
 * also tried with its records' checksums recomputed, so that mutations reach the
 * records' contents and their replay. */
#include "cmd.h"
#include "fuzz.h"
#include "journal.h"
#include "recover.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <zlib.h>

static physd *world;
static char outcome[128] = "(none)";
static const char *const ends[] = {"clean", "torn", "corrupt", "bad header"};

/* The world is rebuilt from its config, so that an outcome cannot depend on inputs
 * before it. */
void fuzz_fresh(void)
{
    physd_destroy(world);
    world = NULL;
}

/* "<how the scan ended> <good records>/<records applied>/<refused>" for the input as
 * it came, then "|" and the same for it with its checksums recomputed. */
const char *fuzz_outcome(void)
{
    return outcome;
}

static void setup(void)
{
    ph_msg m;
    static const char cfg[] = "{\"arena\": {\"width\": 24, \"height\": 24}, \"setup\": "
                              "[{\"cmd\": \"add_blob\", \"x\": 12, \"y\": 12, \"n\": 60}],"
                              "\"schedule\": [{\"step\": 3, \"cmd\": \"attract\", \"x\": 5, "
                              "\"y\": 5}], \"telemetry\": {\"enabled\": false},"
                              "\"commands\": {\"max_step\": 20}}";
    cfg_t *c = cfg_parse(cfg, strlen(cfg), "fuzz", ".", &m);
    if (c)
        c->mode = CFG_LOCKSTEP;
    if (!c || !(world = physd_create(c, 0, &m)))
        abort();
}

static bool count(void *ctx, const journal_record *r)
{
    (void)r;
    ++*(uint64_t *)ctx;
    return true;
}

static void put(uint8_t *p, uint32_t v)
{
    for (int i = 0; i < 4; i++)
        p[i] = (uint8_t)(v >> (8 * i));
}

/* reseal recomputes the header's checksum and each record's, as far as the records'
 * lengths lead within the bytes (msgs/SNAPSHOT.md "The journal"). */
static void reseal(uint8_t *p, size_t len)
{
    if (len < JOURNAL_HEADER_BYTES)
        return;
    put(p + 68, (uint32_t)crc32(0, p, 68));
    for (size_t at = JOURNAL_HEADER_BYTES; len - at >= JOURNAL_RECORD_HEAD;) {
        size_t body = (size_t)p[at] | (size_t)p[at + 1] << 8 | (size_t)p[at + 2] << 16 |
                      (size_t)p[at + 3] << 24;
        if (body > len - at - JOURNAL_RECORD_HEAD)
            break;
        uLong c = crc32(crc32(0, p + at, 4), p + at + JOURNAL_RECORD_HEAD, (uInt)body);
        put(p + at + 4, (uint32_t)c);
        at += JOURNAL_RECORD_HEAD + body;
    }
}

static void replay(const unsigned char *data, size_t len, char *out, size_t cap)
{
    journal_scan s, again;
    uint64_t n = 0;
    journal_read(data, len, count, &n, &s);
    if (s.end != JOURNAL_BAD_HEADER) {
        if (s.good > len || n != s.records)
            abort();
        journal_read(data, s.good, NULL, NULL, &again); /* the good prefix is clean */
        if (again.end != JOURNAL_CLEAN || again.records != s.records)
            abort();
    }
    recover_result r;
    ph_msg m;
    recover_bytes(world, data, len, 4, &r, &m);
    snprintf(out, cap, "%s %llu/%llu/%llu", ends[s.end], (unsigned long long)s.records,
             (unsigned long long)r.records, (unsigned long long)r.refused);
    sim_t *sim = world_sim(world->world);
    if (sim_particle_count(sim) > 2000 || stim_count(sim_stimuli(sim)) > 200 ||
        sim_step_count(sim) > 10000) {
        ph_msg x;
        cmd_reset(world, 1, &x);
    }
}

int LLVMFuzzerTestOneInput(const unsigned char *data, size_t len)
{
    if (!world)
        setup();
    if (len > (1u << 20))
        return 0;
    char raw[60], sealed[60] = "-";
    replay(data, len, raw, sizeof raw);
    snprintf(outcome, sizeof outcome, "%s|-", raw);
    uint8_t *copy = malloc(len ? len : 1);
    if (!copy)
        return 0;
    memcpy(copy, data, len);
    reseal(copy, len);
    replay(copy, len, sealed, sizeof sealed);
    free(copy);
    snprintf(outcome, sizeof outcome, "%s|%s", raw, sealed);
    return 0;
}
