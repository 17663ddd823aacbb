/* persist.h - worlds that survive: snapshots and the command journal on disk, recovery
 * after a crash, named snapshots (save, load, snapshots), restore and replay.
 *
 * The data directory (persistence.dir or --data-dir) holds a chain of generations:
 *   snap-GGGGGGGGGG.snap     the world when generation G began (msgs/SNAPSHOT.md);
 *   journal-GGGGGGGGGG.log   everything that changed it after that, record by record;
 *   saved/NAME.snap          snapshots saved by name, outside the chain;
 *   lock                     held (flock) by the daemon that uses the directory.
 * Recovery loads the newest valid snapshot and replays its journal, and any later ones,
 * each record at its point between steps, stepping in between: the world comes back as
 * it was after the last record on disk. A new generation begins at every start, every
 * snapshot_every_s seconds or snapshot_every_steps steps, and at every load; the last
 * `keep` snapshots, and the journals after the oldest of them, are kept.
 *
 * Durability. With fsync "always" a command's record is on disk (fdatasync) before its
 * reply is sent, and so is the step marker of a lockstep step's reply; with "everysec"
 * a background thread syncs once a second. A state-changing command is refused with
 * io_error, changing nothing, when the journal cannot take its record (room for it is
 * reserved ahead, so a full disk refuses commands instead of losing them).
 *
 * Snapshots are copied into memory on the loop (world_save) and checksummed and written
 * by a background thread: a temporary file, fsync, rename, fsync of the directory.
 * Named saves and loads, which reply with their outcome, write on the loop.
 */
#ifndef PERSIST_H
#define PERSIST_H

#include "physd.h"
#include "snap.h"

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define PERSIST_NAME_MAX 64                   /* a snapshot name's characters */
#define PERSIST_MAX_FILE ((size_t)1 << 30)    /* the largest snapshot read, bytes */

typedef struct persist persist_t;

/* How the daemon starts (main.c's flags). */
typedef struct {
    const char *restore;     /* --restore FILE: start from this snapshot, or NULL */
    bool ignore_config_hash; /* --ignore-config-hash: restore one of another config */
    bool recover_truncate;   /* --recover-truncate: accept losses (recover_opts.truncate) */
    bool reseed;             /* with restore: --seed was given, fork the future */
    uint64_t seed;
} persist_start;

/* persist_open starts persistence for d on d->cfg->data_dir: creates and locks the
 * directory and recovers the world from it, or restores o->restore (which needs no
 * data dir). It logs what recovery did. On failure (a directory in use, damage that
 * recovery will not cut, a snapshot of another config) it returns the cause's code
 * with msg, and d must not be served. d->persist is set (NULL without a data dir). */
ph_err persist_open(physd *d, const persist_start *o, ph_msg *msg);

/* persist_begin starts the journal: a new generation, its snapshot written at once
 * (what the command line changed after persist_open included), and the background
 * writer. PH_EIO when the disk refuses. Harmless without a data dir. */
ph_err persist_begin(physd *d, ph_msg *msg);

/* persist_close finishes the snapshots being written, syncs the journal, releases the
 * directory and frees p; harmless on NULL. */
void persist_close(persist_t *p);

/* ---- the journal's hooks ------------------------------------------------------------- */

/* persist_journaled: whether a command of this name that changes state is journaled (all
 * but step, whose effect is its steps; the barrier's join, leave and step, whose
 * membership is not kept and whose batches' commands are journaled each; and save and
 * load, which are not commands on the world's state but on files). */
bool persist_journaled(const char *command);

/* persist_ready says why the journal cannot take another record now (into why), or
 * returns true. A command that would be journaled is refused when it cannot. */
bool persist_ready(persist_t *p, char *why, size_t cap);

/* persist_command journals a client's command that succeeded: request[0..len) as it
 * came, at the world's current point; with fsync always, synced before returning. */
void persist_command(persist_t *p, const world_t *w, const char *client, const char *request,
                     size_t len);

/* persist_release journals the release of client's stimuli (synced under always). */
void persist_release(persist_t *p, const world_t *w, const char *client, const char *why);

/* persist_stop is the loop's last word at a clean stop: a step marker, so that the next
 * start resumes where this one stopped; after a journal that took no more records
 * (closed while free-running, or broken), first a snapshot if the disk takes one now. */
void persist_stop(physd *d);

/* persist_mark journals a step marker: for a lockstep step about to be answered, and at
 * a clean stop (synced under always). */
void persist_mark(persist_t *p, const world_t *w);

/* persist_sync: under always, syncs what the journal holds (before a reply that shows
 * the effect of records that were not synced by themselves: blob analyses). */
void persist_sync(persist_t *p);

/* persist_tick runs the loop's share, between steps: step markers every mark_s while
 * free-running, a new generation when one is due, the results of snapshots written in
 * the background, and retries after a journal error. now: monotonic seconds. */
void persist_tick(physd *d, double now);

/* ---- snapshots as commands ----------------------------------------------------------- */

/* persist_name_check: whether name is a snapshot name: 1 to PERSIST_NAME_MAX of
 * [A-Za-z0-9._-], not starting with '.' (so never "." or ".."), never a path. */
bool persist_name_check(const char *name, char *why, size_t cap);

typedef struct {
    char name[PERSIST_NAME_MAX + 16];
    uint64_t step, state_hash, bytes;
} persist_saved;

/* persist_save writes a snapshot of d's world as saved/NAME.snap (name NULL or "": one
 * made of the step). PH_EINVAL for a bad name, PH_ELIMIT past persistence.max_saved,
 * PH_ESTATE without a data dir, PH_EIO when the disk refuses (nothing is left behind).
 * Saves and loads are bounded per client (persistence.save_interval_s) and for all
 * clients together: PH_ELIMIT, saying how long to wait. */
ph_err persist_save(physd *d, const char *client, const char *name, persist_saved *out,
                    ph_msg *msg);

/* persist_load replaces d's world by saved/NAME.snap (or an automatic snap-G by its
 * name), refusing one of another config unless ignore_config_hash; then begins a new
 * generation, so that the load survives a crash. The world is unchanged on failure. */
ph_err persist_load(physd *d, const char *client, const char *name, bool ignore_config_hash,
                    persist_saved *out, ph_msg *msg);

typedef struct {
    char name[PERSIST_NAME_MAX + 16];
    bool automatic; /* a generation's (snap-G), not a saved one */
    uint64_t step, bytes, generation;
    double mtime; /* seconds since the epoch */
    bool valid;   /* its header reads and its size agrees (sections are not checked) */
} persist_entry;

/* persist_list lists the saved and automatic snapshots, newest first, at most cap;
 * returns how many (and *total, all there are). */
size_t persist_list(persist_t *p, persist_entry *out, size_t cap, size_t *total);

/* What status reports. */
typedef struct {
    bool on;
    uint64_t durable_step;  /* the step of the last record known to be on disk */
    uint64_t journal_bytes; /* of the current generation's journal */
    uint64_t generation;
    char last_snapshot[PERSIST_NAME_MAX + 16]; /* the last one written, "" = none yet */
    char error[512];                           /* the journal's or snapshots' last error */
} persist_status;

void persist_get_status(persist_t *p, persist_status *out);

/* ---- snapshots as files and bytes ---------------------------------------------------- */

/* persist_snapshot writes d's whole state into b (initialised here): the world's
 * sections, the live telemetry settings, the header. Not yet sealed (snap_seal). */
void persist_snapshot(const physd *d, uint64_t generation, snap_buf *b);

/* persist_apply puts a checked snapshot into d: the world (world_load), the live
 * settings, and with keep_identity the instance id. Refused, changing nothing, when its
 * config hash differs (unless ignore_config_hash) or its content is impossible. */
ph_err persist_apply(physd *d, const snap_file *f, bool keep_identity, bool ignore_config_hash,
                     ph_msg *msg);

/* persist_read_file reads and checks a snapshot file: *data (free it) holds its bytes,
 * f points into them. Errors name the file. */
ph_err persist_read_file(const char *path, uint8_t **data, snap_file *f, ph_msg *msg);

/* persist_check is --check-config's look at cfg's data directory, changing nothing in
 * it (no file made, locked or cut): whether a daemon could persist there (the directory
 * passes the daemon's own checks and this user may write it; or, absent, its parent
 * would let the daemon create it), and whether the start would take its chain: the
 * newest snapshot must be of this config, unless ignore_config_hash. The newest
 * snapshot's usability beyond its header, and the journals, are read only by a start.
 * say gets a line on what it found (a running daemon holding the directory is said, not
 * an error: a config is often checked beside the daemon it will replace). */
ph_err persist_check(const cfg_t *cfg, bool ignore_config_hash, char *say, size_t cap,
                     ph_msg *msg);

/* persist_replay_hold holds data directory dir for a --replay: dir (and, with save_as,
 * its saved/) must pass the daemon's own checks (no other user may write to it); a
 * shared hold on its lock (made if missing), so that no daemon writes it, rotating away
 * what is read, while the replay runs, and none can start on it; and, with save_as (a
 * name the replay will save under saved/), room for it under cfg's max_saved. Returns the
 * lock's fd to close when done, -1 when dir has no lock and none can be made there (a
 * read-only directory, where no daemon can run either), or -2 with msg. */
int persist_replay_hold(const char *dir, const cfg_t *cfg, const char *save_as, ph_msg *msg);

/* persist_write_file writes a sealed snapshot atomically: path.tmp, fsync, rename,
 * fsync of the directory; nothing is left behind on failure (PH_EIO naming the step). */
ph_err persist_write_file(const char *path, const snap_buf *b, ph_msg *msg);

#endif
