/* recover.h - reading a data directory's chain back into a daemon (persist.h): the
 * newest valid snapshot (or, for a replay, the oldest), then its journal and the later
 * ones, each record applied at its point between steps with world_step in between, so
 * that the config's schedule runs again exactly as it ran live.
 *
 * A journal's torn tail (a bad record with nothing whole after it, journal.h) is cut at
 * the last good record with a warning naming the offset and the bytes dropped. Damage
 * with any whole record after it, or a record of an unknown kind, stops recovery unless
 * `truncate`. A damaged snapshot falls back to the one before, whose journals then lead
 * up to the same point; when they cannot (a load began the generation), or records go
 * back in time, or replay refuses a command, a daemon's start (`whole`) stops too.
 */
#ifndef RECOVER_H
#define RECOVER_H

#include "physd.h"

#include <stdbool.h>
#include <stdint.h>

typedef struct {
    bool truncate;           /* accept losses (--recover-truncate): cut damage in the
                                middle too, and see whole */
    bool ignore_config_hash; /* accept a chain of another config */
    bool oldest;             /* start from the oldest valid snapshot (a replay) */
    bool read_only;          /* never cut a file (a replay) */
    bool fsync_always;       /* the chain was written under "always" (how torn it may be) */
    bool whole;              /* a daemon's start: fail, cutting nothing, when the chain stops
                                short of the newest state (a later generation's snapshot
                                unusable and its journal not continuing, records out of
                                order), a journaled command is refused on replay or a
                                record's step is not the model's there; unless
                                truncate, which accepts the loss */
} recover_opts;

typedef struct {
    uint64_t generation;    /* of the snapshot started from; 0: the directory held none */
    uint64_t last_generation; /* the highest generation in the directory */
    uint64_t end_generation;  /* the last whose journal was replayed (to its end, or cut) */
    uint64_t snapshot_step; /* the model's step in that snapshot */
    uint64_t records;       /* journal records applied */
    uint64_t refused;       /* journaled commands refused on replay (must be 0) */
    uint64_t diverged;      /* records whose step is not the model's there (must be 0) */
    uint64_t steps;         /* steps run */
    uint64_t dropped;       /* bytes cut from torn or damaged journals */
    bool stopped;           /* the chain ended before its journals did (see why) */
    ph_msg why;
} recover_result;

typedef struct recover_cursor recover_cursor;

/* recover_begin loads the chosen snapshot of dir into d and reads the journals after
 * it. PH_OK with *out NULL when dir holds no snapshot and no journal (a fresh start).
 * Fails, changing nothing, when no snapshot is valid but journals exist, when every
 * snapshot is of another config, or when a journal is damaged in its middle (unless
 * truncate). */
ph_err recover_begin(physd *d, const char *dir, const recover_opts *o, recover_cursor **out,
                     recover_result *res, ph_msg *msg);

/* recover_settle applies every record at the world's current point; whether any remain
 * (after a step). */
bool recover_settle(recover_cursor *c, physd *d);

/* recover_advance settles and, if records remain, runs one step; false once the chain
 * has ended (then the world is at its last record's point). */
bool recover_advance(recover_cursor *c, physd *d);

/* recover_finish cuts the torn journal (unless read_only), fills res and frees c. */
void recover_finish(recover_cursor *c, recover_result *res);

/* recover_bytes replays one journal's bytes onto d, taken to hold the state of the
 * journal's snapshot (the world's ticks are set to where the journal begins), running at
 * most max_steps steps: the fuzzer's way in, with recovery's reader and recovery's
 * application of records. Fills res (stopped when the steps ran
 * out); PH_EFORMAT when even the header is bad. */
ph_err recover_bytes(physd *d, const uint8_t *p, size_t len, uint64_t max_steps,
                     recover_result *res, ph_msg *msg);

/* A generation's number in a file's name: exactly this many decimal digits, as the daemon
 * writes them (snap-0000000042.snap); the chain ends at the largest. */
#define RECOVER_GEN_DIGITS 10
#define RECOVER_GEN_MAX 9999999999ull

/* recover_gen_of reads the generation of a chain file's name, PREFIX-GGGGGGGGGG.SUFFIX
 * with RECOVER_GEN_DIGITS digits and nothing else (no sign, no space); false for any
 * other name. */
bool recover_gen_of(const char *name, const char *prefix, const char *suffix, uint64_t *g);

/* recover_gens lists the generations of dir's PREFIX-GGGGGGGGGG.SUFFIX files, sorted up
 * (*out malloc'd, NULL when none). With warn, names that look like them but are not are
 * logged as ignored, the first few by name and the rest as a count. */
size_t recover_gens(const char *dir, const char *prefix, const char *suffix, bool warn,
                    uint64_t **out);

/* recover_last_generation: the highest generation of dir's snapshots and journals. */
uint64_t recover_last_generation(const char *dir);

/* recover_newest_snapshot: the highest generation of dir's snapshots (0: none). */
uint64_t recover_newest_snapshot(const char *dir);

/* recover_run is begin, advance to the end, finish. */
ph_err recover_run(physd *d, const char *dir, const recover_opts *o, recover_result *res,
                   ph_msg *msg);

#endif
