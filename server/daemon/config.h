/* config.h - physarumd's configuration: one JSON file (or the embedded default),
 * validated strictly in one place.
 *
 * The world is set up, and changed on schedule, by commands of the protocol itself
 * ("setup" and "schedule"), so a config can do exactly what a client can and nothing
 * needs to be said twice. See README "Configuration" for every key.
 */
#ifndef CONFIG_H
#define CONFIG_H

#include "blob.h"
#include "keys.h"
#include "params.h"
#include "sim.h"
#include "ph_err.h"

#include <limits.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

/* The longest telemetry.prefix (and --prefix): the clients' PHC_PREFIX_MAX. */
#define CFG_PREFIX_MAX 31
#define CFG_PATH_MAX 1024
#define CFG_MAX_FILE (4u << 20) /* the largest config file, bytes */

typedef enum { CFG_RUNNING = 0, CFG_PAUSED = 1, CFG_LOCKSTEP = 2 } cfg_mode;

/* Where a free-running model's blob analyses run (run.analysis_thread, world.h). */
typedef enum {
    CFG_ANALYSIS_AUTO = 0, /* on a thread of their own once one takes over WORLD_ANALYST_S */
    CFG_ANALYSIS_ALWAYS,
    CFG_ANALYSIS_NEVER,
} cfg_analysis;

/* The largest seed: 2^53, so that every seed survives JSON (a double) and the flags, and
 * a seed a client chose can be given again with --seed or in a config. */
#define CFG_SEED_MAX 9007199254740992.0

/* The telemetry settings that both the config's "telemetry" section and the telemetry
 * command change: one row each, one range, expanded by config.c into its settings table
 * and by cmd.c into the command's fields. X(name, kind, lo, hi); kind U32 is a whole
 * number, HZ a rate that is 0 (off) or at least CFG_MIN_HZ. The limits in commands.*
 * (max_frame_hz, max_frame_bytes) bind both as well (cfg_check_live). */
#define CFG_LIVE_SETTINGS(X)                                                                       \
    X(blobs_every, U32, 1, 1e6)                                                                    \
    X(blobs_hz, HZ, 0, 10000)                                                                      \
    X(frame_hz, HZ, 0, 1000)                                                                       \
    X(frame_every, U32, 0, 1e6)                                                                    \
    X(frame_max_bytes, U32, 1024, 67108864)                                                        \
    X(frame_downsample, U32, 0, 64)

/* The name that owns the config's own stimuli: no client can take it (srv.c). */
#define CFG_OWNER "config"

#define CFG_MIN_HZ 0.01 /* the slowest rate that is not 0: a tinier one is centuries a step */

typedef struct {
    uint32_t blobs_every; /* steps between blob analyses */
    double blobs_hz;      /* running: at most this many analyses a second; 0 = no cap */
    double frame_hz;      /* 0 = no flux frames */
    uint32_t frame_every; /* also a frame after every step that is a multiple; 0 = off */
    uint32_t frame_max_bytes;
    uint32_t frame_downsample; /* 0 = the smallest that fits frame_max_bytes */
} cfg_live;

/* One row of CFG_LIVE_SETTINGS, for code that walks them (cfg_live_rows). */
typedef struct {
    const char *name;
    bool hz; /* else a whole number */
    double lo, hi;
    size_t offset; /* in cfg_live; a uint32_t or, for hz, a double */
} cfg_live_row;

/* A command of the config: msgpack bytes of one request map, applied at `step`. */
typedef struct {
    uint64_t step;
    char *data;
    size_t len;
    char where[48]; /* "setup[2]" or "schedule[0]", for messages */
} cfg_action;

typedef struct {
    char source[CFG_PATH_MAX]; /* the file, or "(embedded default)" */
    uint64_t seed;
    params_t params;
    int arena_w, arena_h;           /* generated arena, when no image */
    char arena_image[CFG_PATH_MAX]; /* resolved path, or "" */
    cfg_action *setup, *schedule;   /* schedule sorted by step (stable) */
    uint32_t nsetup, nschedule;
    cfg_mode mode;
    double rate;           /* steps/s, 0 = as fast as possible */
    uint32_t threads;      /* the step's threads (default 0: one per online CPU) */
    sim_scheduler scheduler; /* the motor stage's scheduler (sim.h) */
    size_t split_cells;      /* lattices from which the step uses the threads; SIM_SPLIT_AUTO:
                              * where the step's own timings find them faster */
    cfg_analysis analysis_thread;
    /* telemetry */
    bool telemetry;
    bool telemetry_required; /* exit if LCM cannot start, instead of running without */
    char lcm_url[256];
    char prefix[CFG_PREFIX_MAX + 1];
    cfg_live live; /* the telemetry command changes these */
    double status_hz;
    double stimuli_period; /* seconds between unchanged stimuli messages */
    blob_options blob;
    /* commands */
    char endpoint[256];
    uint32_t max_message_bytes;
    uint32_t max_step;
    uint32_t max_stimuli;
    uint32_t max_particles;
    uint32_t max_frame_bytes; /* largest flux frame, queried or published */
    uint32_t max_stimuli_per_client;
    /* The cells all stimuli may cover, overlaps counted, in lattices (w x h cells): each
     * step projects every attractant and each light change paints every light. */
    double max_stimulus_lattices, max_stimulus_lattices_per_client;
    double max_frame_hz;        /* the telemetry command may not ask for more */
    bool release_on_disconnect; /* remove a client's stimuli when its connection closes */
    double release_after_s;     /* ... or when it has been silent this long; 0 = never */
    uint32_t max_connections;             /* at once, in total */
    uint32_t max_connections_per_address; /* at once, from one peer address */
    uint32_t memory_budget_mib; /* what peers can make the daemon hold (srv.c, conn.h) */
    uint32_t max_queued_steps;  /* lockstep step requests waiting, in total */
    uint32_t max_queued_steps_per_client;
    uint32_t max_barrier_members; /* clients stepping together (world.h "barrier") */
    double barrier_timeout_s;     /* a member holding the others up longer is dropped */
    /* CURVE: on when curve_secret is set */
    bool curve;
    keys_key curve_secret;
    keys_key *curve_allowed; /* owned; sorted (cfg_key_allowed) */
    int ncurve_allowed;
    keys_key *curve_inline;            /* owned: allowed_keys, kept for a reload */
    int ncurve_inline;
    char curve_keys_file[CFG_PATH_MAX]; /* allowed_keys_file resolved; "" = none */
    /* persistence (persist.h): off when data_dir is "" */
    char data_dir[CFG_PATH_MAX];   /* resolved path; "" = no snapshots, no journal */
    bool fsync_always;             /* "always": fsync before the reply; else "everysec" */
    double mark_s;                 /* free-running: a step marker at least this often. Default 1. */
    double snapshot_every_s;       /* 0 = never by time. Default 300. */
    uint32_t snapshot_every_steps; /* 0 = never by steps. Default 50000. */
    uint32_t max_journal_mib;      /* ... or once the journal is this large (MiB): what
                                    * commands can make one journal hold. Default 256. */
    uint32_t keep;                 /* automatic snapshots kept. Default 3. */
    uint32_t max_saved;            /* named snapshots (save) at most. Default 64. */
    double save_interval_s;        /* save and load, which write or read the whole world on
                                    * the loop, at most once in this long. Default 1. */
    uint64_t arena_digest; /* the arena image's lattice (arena_digest), read at load */
    uint64_t hash; /* of the config text, and of the arena image's lattice */
} cfg_t;

/* cfg_default_text returns the embedded default configuration (JSON). */
const char *cfg_default_text(void);

/* cfg_parse validates JSON text and returns a new config, or NULL with msg naming the
 * source, the key path and what is allowed. dir is where relative paths start. */
cfg_t *cfg_parse(const char *text, size_t len, const char *source, const char *dir, ph_msg *msg);

/* cfg_load reads and parses a file (NULL path: the embedded default): a regular file
 * of at most CFG_MAX_FILE bytes, else PH_EIO naming it (file.h). */
cfg_t *cfg_load(const char *path, ph_msg *msg);

void cfg_destroy(cfg_t *c);

/* cfg_key_allowed: whether k is one of the allowed CURVE client keys. */
bool cfg_key_allowed(const cfg_t *c, const keys_key *k);

/* cfg_reload_keys reads allowed_keys_file again (SIGHUP) and takes its keys with the
 * inline ones, as the config's checks would; on any error (unreadable, a bad line, no
 * key left, more than the limit, the daemon's secret key listed) it keeps the keys it had
 * and says why in msg. *before and *after: the counts. */
ph_err cfg_reload_keys(cfg_t *c, int *before, int *after, ph_msg *msg);

/* The run modes' names, written once: "running", "paused", "lockstep". */
const char *cfg_mode_name(cfg_mode m);

/* cfg_mode_parse reads a mode's name; false when it names none. */
bool cfg_mode_parse(const char *name, cfg_mode *out);

/* cfg_prefix_valid: whether p can name telemetry channels (1 to CFG_PREFIX_MAX printable
 * ASCII characters, as every client takes: physarum-ctl refuses others as bad usage);
 * else false, why saying what is wrong. */
bool cfg_prefix_valid(const char *p, char *why, size_t cap);

/* cfg_mode_names lists the names for messages: "running", "paused" or "lockstep". */
const char *cfg_mode_names(void);

/* cfg_live_rows returns the rows of CFG_LIVE_SETTINGS and their count. */
const cfg_live_row *cfg_live_rows(size_t *n);

/* cfg_check_live checks live settings against each other and against the limits of
 * cfg's commands section: a rate in (0, CFG_MIN_HZ), frame_hz over max_frame_hz,
 * frame_every without max_frame_hz, frame_max_bytes over max_frame_bytes. Returns the
 * setting at fault (its name), or NULL, with why filled. */
const char *cfg_check_live(const cfg_live *l, const cfg_t *cfg, ph_err *code, char *why,
                           size_t cap);

#endif
