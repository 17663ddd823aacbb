/* persist.c - snapshots and the journal on disk (persist.h): the data directory, the
 * journal's appends and syncs, generations, the background writer, and the snapshot
 * commands. Reading a chain back is recover.c's; the bytes are snap.c's and journal.c's.
 */
#define _GNU_SOURCE /* fallocate */
#include "persist.h"
#include "mono.h"

#include "cmd.h"
#include "file.h"
#include "journal.h"
#include "log.h"
#include "recover.h"

#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <inttypes.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#define RESERVE_CHUNK ((uint64_t)64 << 10) /* journal room reserved beyond what is needed */
#define RESERVE_SMALL ((uint64_t)4 << 10)  /* kept for records that cannot be refused */
#define RETRY_S 5.0                        /* a broken journal tries a new generation */
/* While snapshots fail, one journal takes what would have been this many generations
 * (by steps, time or size) before it closes: recovery replays everything since the last
 * snapshot that was written, so that bounds the replay and the journal. */
#define FAILING_SPAN 4
/* What a closed journal's error says before the snapshot's (FAILING_SPAN, RETRY_S); first,
 * since a reply's message may be cut at 255 bytes and the snapshot's names its path. */
#define CLOSED_SAYS                                                                        \
    "journal closed (%d generations' worth since the last snapshot): state-changing "      \
    "commands are refused until a snapshot is written, tried every 5 s; "

/* A snapshot for the writer thread. */
typedef struct job {
    snap_buf b;
    uint64_t generation;
    char path[CFG_PATH_MAX + 64];
    struct job *next;
} job;

/* What the writer made of one. */
typedef struct result {
    uint64_t generation, bytes;
    bool ok;
    ph_msg why;
    struct result *next;
} result;

/* Saves and loads (too_soon): each client at most one per save_interval_s, all together
 * at most IO_SHARE per save_interval_s and a 1/IO_SHARE share of the loop's time. */
#define IO_CLIENTS 64 /* clients whose last save or load is remembered */
#define IO_SHARE 4
typedef struct {
    char client[STIM_OWNER_MAX];
    double last; /* when its last save or load began; 0 = never */
} io_seen;

struct persist {
    const cfg_t *cfg;
    char dir[CFG_PATH_MAX];
    int lock_fd, dir_fd;
    bool continues;      /* the next generation continues the last one (recovery reached its end) */
    bool restored;       /* the world is --restore's, in no file of this directory */
    uint64_t prev_bytes; /* ... whose journal had this many bytes */
    /* the journal, owned by the loop */
    int jfd;
    uint64_t generation, jsize;
    bool broken;     /* a write failed: this generation's journal takes no more */
    bool room_error; /* the error is that the journal could not reserve room */
    bool snap_failed; /* the last snapshot attempted was not written: retried every RETRY_S,
                         written first (a generation's journal needs its snapshot) */
    bool closed;      /* ... and this journal reached FAILING_SPAN generations' worth:
                         it takes no command */
    bool silent;      /* ... and, closed while free-running, no record at all: the journal
                         ends there, as if the daemon had stopped (a later record would
                         follow a gap), until a snapshot begins a generation afresh */
    uint64_t last_ticks, gen_ticks;
    double gen_time, last_mark, retry_at;
    io_seen io[IO_CLIENTS]; /* who saved or loaded last, and when (too_soon) */
    double io_next;         /* when anyone may save or load next (io_done) */
    char error[512];
    uint8_t *rec;
    size_t rec_cap;
    char last_snapshot[PERSIST_NAME_MAX + 16];
    uint64_t pending; /* snapshots queued and not yet reported */
    /* shared with the writer thread, under mu */
    pthread_mutex_t mu;
    pthread_cond_t cv;
    pthread_t thread;
    bool thread_on, stop;
    job *jobs, *jobs_tail;
    result *done;
    snap_buf spare; /* a written snapshot's memory, kept for the next: fresh memory costs a
                       page fault per 4 KiB on the loop (170 ms for 54 MB) */
    int sync_fd;       /* the thread's own descriptor of the journal, for everysec */
    uint64_t sync_gen; /* ... of this generation */
    int retired[16]; /* of journals the loop has left: synced, then closed */
    int nretired;
    uint64_t written_step, durable_step, synced_bytes, written_bytes;
    /* Room reserved in the journal ahead of what is written (fallocate). The writer keeps
     * it topped up, so that the loop seldom waits for the file system (an fallocate can
     * wait several ms for the journal commit of a concurrent fsync). */
    uint64_t reserved;   /* the current journal's offset up to which room is reserved */
    uint64_t room_gen;   /* the generation `reserved` is of */
    bool no_reserve;     /* the file system cannot reserve: a full disk fails a write */
    bool want_room;      /* the loop asks the writer to top it up */
};

/* ---- small helpers ------------------------------------------------------------------- */


static void gen_path(const persist_t *p, const char *prefix, uint64_t g, const char *suffix,
                     char *out, size_t cap)
{
    snprintf(out, cap, "%s/%s-%010" PRIu64 ".%s", p->dir, prefix, g, suffix);
}

/* set_error records the journal's or snapshots' trouble for status, logging it once. */
static void set_error(persist_t *p, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static void set_error(persist_t *p, const char *fmt, ...)
{
    char e[sizeof p->error];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(e, sizeof e, fmt, ap);
    va_end(ap);
    if (strcmp(e, p->error))
        log_error("persistence: %s", e);
    snprintf(p->error, sizeof p->error, "%s", e);
}

static void clear_error(persist_t *p)
{
    if (p->error[0])
        log_info("persistence: recovered from \"%s\"", p->error);
    p->error[0] = 0;
}

static int fsync_dir(const char *dir)
{
    int fd = open(dir, O_RDONLY | O_DIRECTORY | O_CLOEXEC);
    if (fd < 0)
        return -1;
    int rc = fsync(fd);
    close(fd);
    return rc;
}

static bool write_all(int fd, const uint8_t *p, size_t n, uint64_t at)
{
    while (n) {
        ssize_t w = pwrite(fd, p, n > (1u << 30) ? (1u << 30) : n, (off_t)at);
        if (w < 0 && errno == EINTR)
            continue;
        if (w <= 0) {
            if (w == 0)
                errno = EIO;
            return false;
        }
        p += w, n -= (size_t)w, at += (uint64_t)w;
    }
    return true;
}

/* ---- snapshots as bytes and files ---------------------------------------------------- */

/* expected: a snapshot's size, near enough to allocate it at once (the trail, the blob
 * ids, the arena and the particles are nearly all of it). */
static size_t expected(const physd *d)
{
    sim_view v = sim_get_view(world_sim(d->world));
    return (size_t)v.w * v.h * 9 + (size_t)v.n * 16 + 65536;
}

/* snapshot_into writes d's snapshot into b, which holds memory to reuse or none. */
static void snapshot_into(const physd *d, uint64_t generation, snap_buf *b)
{
    const sim_t *s = world_sim(d->world);
    sim_view v = sim_get_view(s);
    if (b->p && b->cap >= expected(d))
        snap_buf_reset(b);
    else {
        snap_buf_free(b);
        snap_buf_init(b, expected(d));
    }
    world_save(d->world, b);
    size_t n;
    const cfg_live_row *rows = cfg_live_rows(&n);
    snap_begin(b, "LIVE");
    snap_u32(b, (uint32_t)n);
    for (size_t i = 0; i < n; i++) {
        const char *at = (const char *)&d->cfg->live + rows[i].offset;
        snap_str(b, rows[i].name);
        snap_f64(b, rows[i].hz ? *(const double *)(const void *)at
                               : *(const uint32_t *)(const void *)at);
    }
    snap_end(b);
    snap_header h = {0};
    h.step = v.step, h.seed = world_seed(d->world), h.config_hash = d->cfg->hash;
    h.instance = d->instance, h.ticks = world_ticks(d->world), h.generation = generation;
    h.width = (uint32_t)v.w, h.height = (uint32_t)v.h, h.particles = v.n;
    h.stimuli = stim_count(sim_stimuli(s));
    snap_finish(b, &h);
}

void persist_snapshot(const physd *d, uint64_t generation, snap_buf *b)
{
    memset(b, 0, sizeof *b);
    snapshot_into(d, generation, b);
}

/* load_live reads LIVE into out (a copy of the current settings): every setting of this
 * build, in its range and within this config's limits. */
static ph_err load_live(const physd *d, const snap_file *f, cfg_live *out, ph_msg *msg)
{
    snap_reader r;
    ph_err e = snap_section_reader(f, "LIVE", &r, msg);
    if (e)
        return e;
    size_t n;
    const cfg_live_row *rows = cfg_live_rows(&n);
    *out = d->cfg->live;
    uint32_t count = snap_get_u32(&r);
    if (!r.bad && count != n)
        return snap_fail(&r, msg, "%u telemetry settings, this build has %zu", count, n);
    for (size_t i = 0; i < n && !r.bad; i++) {
        char name[32];
        snap_get_str(&r, name, sizeof name);
        double v = snap_get_f64(&r);
        if (r.bad)
            break;
        if (strcmp(name, rows[i].name) || !(v >= rows[i].lo && v <= rows[i].hi) ||
            (!rows[i].hz && v != (double)(uint32_t)v))
            return snap_fail(&r, msg, "telemetry setting %zu (%s = %g) is not %s in [%g, %g]", i,
                             name, v, rows[i].name, rows[i].lo, rows[i].hi);
        char *at = (char *)out + rows[i].offset;
        if (rows[i].hz)
            *(double *)(void *)at = v;
        else
            *(uint32_t *)(void *)at = (uint32_t)v;
    }
    if ((e = snap_done(&r, msg)))
        return e;
    char why[160];
    const char *field = cfg_check_live(out, d->cfg, &e, why, sizeof why);
    return field ? snap_fail(&r, msg, "telemetry.%s: %s", field, why) : PH_OK;
}

ph_err persist_apply(physd *d, const snap_file *f, bool keep_identity, bool ignore_config_hash,
                     ph_msg *msg)
{
    if (!ignore_config_hash && f->h.config_hash != d->cfg->hash)
        return ph_fail(msg, PH_ESTATE, "it was taken under another config (hash %016" PRIx64
                       ", this one is %016" PRIx64 "); ask for it explicitly to load it anyway",
                       f->h.config_hash, d->cfg->hash);
    cfg_live live;
    ph_err e = load_live(d, f, &live, msg);
    if (!e)
        e = world_load(d->world, f, msg);
    if (e)
        return e;
    d->cfg->live = live;
    if (keep_identity)
        d->instance = f->h.instance;
    d->status_dirty = true;
    return PH_OK;
}

ph_err persist_read_file(const char *path, uint8_t **data, snap_file *f, ph_msg *msg)
{
    file_data fd;
    *data = NULL;
    ph_err e = file_read_checked(path, "snapshot", PERSIST_MAX_FILE, SNAP_HEADER_BYTES,
                                 snap_check_head, NULL, &fd, msg);
    if (e)
        return e;
    ph_msg m;
    if ((e = snap_open((const uint8_t *)fd.data, fd.len, f, &m))) {
        ph_fail(msg, e, "snapshot \"%s\": %s", path, m.text);
        file_free(&fd);
        return e;
    }
    *data = (uint8_t *)fd.data;
    return PH_OK;
}

/* create_new creates path as a new file of ours: whatever is there is removed first
 * (unlink takes away a symlink, not what it points to), and O_EXCL | O_NOFOLLOW refuse
 * anything planted between the two, so a write never goes through a link. */
static int create_new(const char *path)
{
    if (unlink(path) != 0 && errno != ENOENT)
        return -1;
    return open(path, O_WRONLY | O_CREAT | O_EXCL | O_NOFOLLOW | O_CLOEXEC, 0600);
}

ph_err persist_write_file(const char *path, const snap_buf *b, ph_msg *msg)
{
    char tmp[CFG_PATH_MAX + 80];
    snprintf(tmp, sizeof tmp, "%s.tmp", path);
    int fd = create_new(tmp);
    const char *step = fd < 0 ? "create" : !write_all(fd, b->p, b->len, 0) ? "write"
                                          : fsync(fd) != 0                 ? "fsync"
                                                                           : NULL;
    int err = errno;
    if (fd >= 0 && close(fd) != 0 && !step)
        step = "close", err = errno;
    if (!step && rename(tmp, path) != 0)
        step = "rename", err = errno;
    if (step) {
        unlink(tmp); /* a partial snapshot would only fill the disk further */
        ph_fail(msg, PH_EIO, "cannot %s snapshot \"%s\": %s", step, path, strerror(err));
        errno = err; /* the cause, for persist_begin (a full disk is waited out) */
        return PH_EIO;
    }
    char dir[CFG_PATH_MAX + 64];
    snprintf(dir, sizeof dir, "%s", path);
    char *slash = strrchr(dir, '/');
    if (slash)
        *slash = 0;
    if (fsync_dir(slash ? dir : ".") != 0)
        return ph_fail(msg, PH_EIO, "cannot fsync the directory of \"%s\": %s", path,
                       strerror(errno));
    return PH_OK;
}

/* ---- the writer thread --------------------------------------------------------------- */

/* room_ahead: how much room the writer keeps reserved beyond what is written. */
static uint64_t room_ahead(const persist_t *p);

/* keep_spare keeps b's memory for the next snapshot (or frees it if one is kept). */
static void keep_spare(persist_t *p, snap_buf *b)
{
    pthread_mutex_lock(&p->mu);
    if (!p->spare.p && b->p) {
        p->spare = *b;
        memset(b, 0, sizeof *b);
    }
    pthread_mutex_unlock(&p->mu);
    snap_buf_free(b);
}

/* take_spare gives b the kept memory, if any (else b holds none). */
static void take_spare(persist_t *p, snap_buf *b)
{
    pthread_mutex_lock(&p->mu);
    *b = p->spare;
    memset(&p->spare, 0, sizeof p->spare);
    pthread_mutex_unlock(&p->mu);
}

/* top_up keeps room reserved ahead of the journal's end, from the writer thread. */
static void top_up(persist_t *p)
{
    pthread_mutex_lock(&p->mu);
    p->want_room = false;
    int fd = p->sync_fd;
    uint64_t g = p->sync_gen, end = p->written_bytes, ahead = room_ahead(p);
    bool due = fd >= 0 && !p->no_reserve &&
               (p->room_gen != g || p->reserved < end + ahead / 2);
    uint64_t from = p->room_gen == g && p->reserved > end ? p->reserved : end;
    pthread_mutex_unlock(&p->mu);
    if (!due)
        return;
    uint64_t len = end + ahead - from;
    int rc = fallocate(fd, FALLOC_FL_KEEP_SIZE, (off_t)from, (off_t)len);
    int err = errno;
    pthread_mutex_lock(&p->mu);
    if (rc == 0 && p->sync_gen == g)
        p->reserved = from + len, p->room_gen = g;
    else if (rc != 0 && (err == EOPNOTSUPP || err == ENOSYS))
        p->no_reserve = true;
    /* else the disk is full: the loop tries itself before it refuses a command */
    pthread_mutex_unlock(&p->mu);
}

static void sync_journal(persist_t *p, double *last)
{
    top_up(p);
    pthread_mutex_lock(&p->mu);
    int fd = p->sync_fd, retired[16], nr = p->nretired;
    memcpy(retired, p->retired, sizeof retired);
    p->nretired = 0;
    uint64_t step = p->written_step, bytes = p->written_bytes;
    bool due = fd >= 0 && bytes != p->synced_bytes && mono_s() - *last >= 1.0;
    pthread_mutex_unlock(&p->mu);
    /* The journals the loop has left first: a later one must not be on disk before them. */
    for (int i = 0; i < nr; i++) {
        fdatasync(retired[i]);
        /* and the room reserved past its end given back (a truncation to its own size):
         * it kept 136 KiB of disk a journal (the largest command's), for good, so that
         * 20 kept journals of 5 KB held 2.7 MB, and on a full disk the journals of
         * failed snapshots took what room was left */
        struct stat st;
        if (fstat(retired[i], &st) == 0)
            (void)!ftruncate(retired[i], st.st_size);
        close(retired[i]);
    }
    if (nr)
        fsync_dir(p->dir); /* the new journal's name */
    if (!due)
        return;
    *last = mono_s();
    if (fdatasync(fd) == 0) {
        pthread_mutex_lock(&p->mu);
        p->durable_step = step, p->synced_bytes = bytes;
        pthread_mutex_unlock(&p->mu);
    }
}

/* prune removes the automatic snapshots beyond the newest `keep`, and the journals older
 * than the oldest kept snapshot (recovery never reads them). On the writer thread: the
 * unlink of a large file took up to 8 ms on the loop. */
static void prune(persist_t *p)
{
    uint64_t *snaps = NULL, *journals = NULL;
    size_t n = recover_gens(p->dir, "snap", "snap", false, &snaps);
    if (n > p->cfg->keep) { /* sorted up: the newest `keep` are the last */
        uint64_t oldest = snaps[n - p->cfg->keep];
        char path[CFG_PATH_MAX + 64];
        for (size_t i = 0; i < n - p->cfg->keep; i++) {
            gen_path(p, "snap", snaps[i], "snap", path, sizeof path);
            unlink(path);
        }
        /* the journals that are there, not every number below (a stray low name) */
        size_t nj = recover_gens(p->dir, "journal", "log", false, &journals);
        for (size_t i = 0; i < nj && journals[i] < oldest; i++) {
            gen_path(p, "journal", journals[i], "log", path, sizeof path);
            unlink(path);
        }
    }
    free(snaps), free(journals);
}

static void write_job(persist_t *p, job *j)
{
    result *r = calloc(1, sizeof *r);
    snap_seal(&j->b);
    ph_msg m;
    bool ok = persist_write_file(j->path, &j->b, &m) == PH_OK;
    if (ok)
        prune(p);
    if (r) {
        r->generation = j->generation, r->bytes = j->b.len, r->ok = ok, r->why = m;
        pthread_mutex_lock(&p->mu);
        r->next = p->done, p->done = r;
        pthread_mutex_unlock(&p->mu);
    }
    keep_spare(p, &j->b);
    free(j);
}

static void *writer(void *arg)
{
    persist_t *p = arg;
    double last = mono_s();
    for (;;) {
        pthread_mutex_lock(&p->mu);
        while (!p->stop && !p->jobs && !p->nretired && !p->want_room) {
            struct timespec until; /* monotonic (create): a wall clock stepped back an
                                      hour held the everysec sync off for that hour */
            clock_gettime(CLOCK_MONOTONIC, &until);
            until.tv_nsec += 250000000;
            if (until.tv_nsec >= 1000000000)
                until.tv_sec++, until.tv_nsec -= 1000000000;
            if (pthread_cond_timedwait(&p->cv, &p->mu, &until) == ETIMEDOUT)
                break;
        }
        job *jobs = p->jobs;
        p->jobs = p->jobs_tail = NULL;
        bool stop = p->stop;
        pthread_mutex_unlock(&p->mu);
        sync_journal(p, &last);
        while (jobs) {
            job *next = jobs->next;
            write_job(p, jobs);
            jobs = next;
        }
        if (stop)
            break;
    }
    last = 0; /* a last sync, whatever the second */
    sync_journal(p, &last);
    return NULL;
}

/* queue hands a snapshot to the writer (which owns it from here). */
static void queue(persist_t *p, job *j)
{
    pthread_mutex_lock(&p->mu);
    if (p->jobs_tail)
        p->jobs_tail->next = j;
    else
        p->jobs = j;
    p->jobs_tail = j;
    p->pending++;
    pthread_cond_signal(&p->cv);
    pthread_mutex_unlock(&p->mu);
}

/* ---- the journal --------------------------------------------------------------------- */

/* reserve makes sure the journal has room for `need` more bytes beyond what is written
 * (and RESERVE_SMALL after them). The writer reserves ahead; only when it has not caught
 * up does the loop reserve itself. False with errno when the disk has no room. */
static bool reserve(persist_t *p, uint64_t need)
{
    pthread_mutex_lock(&p->mu);
    bool ok = p->no_reserve || (p->room_gen == p->generation &&
                                p->reserved >= p->jsize + need + RESERVE_SMALL);
    bool low = !ok || p->reserved < p->jsize + room_ahead(p) / 2;
    if (low) {
        p->want_room = true;
        pthread_cond_signal(&p->cv); /* top it up */
    }
    pthread_mutex_unlock(&p->mu);
    if (ok)
        return true;
    uint64_t len = need + RESERVE_SMALL + RESERVE_CHUNK;
    if (fallocate(p->jfd, FALLOC_FL_KEEP_SIZE, (off_t)p->jsize, (off_t)len) == 0) {
        pthread_mutex_lock(&p->mu);
        p->reserved = p->jsize + len, p->room_gen = p->generation;
        pthread_mutex_unlock(&p->mu);
        return true;
    }
    if (errno == EOPNOTSUPP || errno == ENOSYS) {
        pthread_mutex_lock(&p->mu);
        p->no_reserve = true;
        pthread_mutex_unlock(&p->mu);
        return true;
    }
    return false;
}

/* largest: the room a journaled command may need. */
static uint64_t largest(const persist_t *p)
{
    return journal_record_size(STIM_OWNER_MAX, p->cfg->max_message_bytes);
}

static uint64_t room_ahead(const persist_t *p)
{
    return largest(p) + RESERVE_SMALL + RESERVE_CHUNK;
}

bool persist_ready(persist_t *p, char *why, size_t cap)
{
    if (p->closed) {
        snprintf(why, cap, "%s: nothing was changed", p->error);
        return false;
    }
    if (p->jfd < 0 || p->broken) {
        snprintf(why, cap, "the journal cannot record it (%s): nothing was changed",
                 p->error[0] ? p->error : "no journal");
        return false;
    }
    if (reserve(p, largest(p))) {
        if (p->room_error) { /* the disk has room again */
            p->room_error = false;
            if (!p->snap_failed) /* whose error stays until a snapshot is written */
                clear_error(p);
        }
        return true;
    }
    set_error(p, "the journal %s cannot grow: %s", p->dir, strerror(errno));
    p->room_error = true;
    snprintf(why, cap, "the journal cannot record it (%s): nothing was changed", p->error);
    return false;
}

/* append writes one record; false (the journal is then broken) when the disk refused. */
static bool append(persist_t *p, const world_t *w, journal_kind kind, const char *client,
                   const char *data, size_t len, bool sync)
{
    if (p->jfd < 0 || p->broken || p->silent)
        return false;
    size_t cl = client ? strlen(client) : 0;
    size_t n = journal_record_size(cl, len);
    if (n > p->rec_cap) {
        uint8_t *nr = realloc(p->rec, n);
        if (!nr) {
            set_error(p, "no memory for a journal record of %zu bytes", n);
            return false;
        }
        p->rec = nr, p->rec_cap = n;
    }
    const sim_t *s = world_sim(w);
    journal_record r = {kind, world_ticks(w), sim_step_count(s), world_schedule_next(w),
                        client, cl, data, len, 0, 0};
    journal_record_write(&r, p->rec);
    if (!reserve(p, n) || !write_all(p->jfd, p->rec, n, p->jsize) ||
        (sync && fdatasync(p->jfd) != 0)) {
        int err = errno;
        /* Cut what may have reached the file: a later record must never follow a torn one. */
        if (ftruncate(p->jfd, (off_t)p->jsize) != 0)
            log_error("persistence: cannot cut the journal back to %" PRIu64 " bytes: %s",
                      p->jsize, strerror(errno));
        p->broken = true;
        set_error(p, "the journal of generation %" PRIu64 " failed at offset %" PRIu64 ": %s; "
                  "state-changing commands are refused until a new generation begins",
                  p->generation, p->jsize, strerror(err));
        p->retry_at = mono_s() + RETRY_S;
        return false;
    }
    p->jsize += n;
    p->last_ticks = r.ticks;
    pthread_mutex_lock(&p->mu);
    p->written_step = r.step, p->written_bytes = p->jsize;
    if (sync)
        p->durable_step = r.step, p->synced_bytes = p->jsize;
    pthread_mutex_unlock(&p->mu);
    return true;
}

bool persist_journaled(const char *command)
{
    /* The barrier's own requests are a thing of connections, like queued steps: its
     * members are in no snapshot, its steps are their marks and its batches' commands
     * are journaled each. Journaled, a leave after a generation began was refused on
     * replay (the start then refused the directory), and a join made a member no
     * client was behind. */
    return strcmp(command, "step") && strcmp(command, "save") && strcmp(command, "load") &&
           strncmp(command, "barrier_", 8);
}

void persist_command(persist_t *p, const world_t *w, const char *client, const char *request,
                     size_t len)
{
    append(p, w, JOURNAL_COMMAND, client, request, len, p->cfg->fsync_always);
}

void persist_release(persist_t *p, const world_t *w, const char *client, const char *why)
{
    append(p, w, JOURNAL_RELEASE, client, why, strlen(why), p->cfg->fsync_always);
}

void persist_mark(persist_t *p, const world_t *w)
{
    append(p, w, JOURNAL_MARK, NULL, NULL, 0, p->cfg->fsync_always);
}

/* on_analysed journals a blob analysis. Not synced by itself: analyses come many a
 * second, and a reply that shows their ids syncs first (a step's marker, persist_sync
 * for blobs), which takes every record before it to the disk too. */
static void on_analysed(void *ctx)
{
    physd *d = ctx;
    append(d->persist, d->world, JOURNAL_ANALYSIS, NULL, NULL, 0, false);
}

void persist_sync(persist_t *p)
{
    if (!p || !p->cfg->fsync_always || p->jfd < 0 || p->broken)
        return;
    pthread_mutex_lock(&p->mu);
    bool due = p->synced_bytes != p->written_bytes;
    uint64_t step = p->written_step, bytes = p->written_bytes;
    pthread_mutex_unlock(&p->mu);
    if (due && fdatasync(p->jfd) == 0) {
        pthread_mutex_lock(&p->mu);
        p->durable_step = step, p->synced_bytes = bytes;
        pthread_mutex_unlock(&p->mu);
    }
}

/* ---- generations --------------------------------------------------------------------- */

/* open_journal creates generation g's journal with its header; -1 with errno. */
static int open_journal(persist_t *p, const physd *d, uint64_t g, bool continues)
{
    char path[CFG_PATH_MAX + 64];
    gen_path(p, "journal", g, "log", path, sizeof path);
    int fd = create_new(path);
    if (fd < 0)
        return -1;
    journal_header h = {g, world_ticks(d->world), sim_step_count(world_sim(d->world)),
                        d->cfg->hash, d->instance, continues, p->prev_bytes};
    uint8_t head[JOURNAL_HEADER_BYTES];
    journal_header_write(&h, head);
    if (!write_all(fd, head, sizeof head, 0) ||
        (p->cfg->fsync_always && (fdatasync(fd) != 0 || fsync(p->dir_fd) != 0))) {
        int err = errno;
        close(fd);
        unlink(path);
        errno = err;
        return -1;
    }
    return fd;
}

/* switch_journal makes fd (generation g's) the journal: the old one is synced and
 * closed by the writer, or here under always, before anything reaches the new one. */
static void switch_journal(persist_t *p, const physd *d, int fd, uint64_t g)
{
    if (p->jfd >= 0) {
        if (p->cfg->fsync_always && !p->broken)
            fdatasync(p->jfd);
        close(p->jfd);
    }
    int dup_fd = dup(fd);
    pthread_mutex_lock(&p->mu);
    if (p->sync_fd >= 0 && p->nretired < 16)
        p->retired[p->nretired++] = p->sync_fd;
    else if (p->sync_fd >= 0)
        close(p->sync_fd);
    p->sync_fd = dup_fd, p->sync_gen = g;
    p->written_bytes = p->synced_bytes = JOURNAL_HEADER_BYTES;
    p->written_step = sim_step_count(world_sim(d->world));
    pthread_cond_signal(&p->cv);
    pthread_mutex_unlock(&p->mu);
    p->jfd = fd, p->generation = g, p->jsize = JOURNAL_HEADER_BYTES;
    p->broken = false;
    p->last_ticks = p->gen_ticks = world_ticks(d->world);
    p->gen_time = mono_s();
    p->continues = true;
}

/* begin_generation starts generation g + 1: its journal, and its snapshot (written now
 * when sync, else by the writer). On failure nothing changes but the error. */
static ph_err begin_generation(persist_t *p, physd *d, bool sync, ph_msg *msg)
{
    uint64_t g = p->generation + 1;
    if (g > RECOVER_GEN_MAX) /* its name would have a digit more, which recovery ignores */
        return ph_fail(msg, PH_ESTATE, "the data directory %s is at generation %" PRIu64
                       ", the last a name can hold", p->dir, p->generation);
    job *j = calloc(1, sizeof *j);
    if (!j)
        return ph_fail(msg, PH_ENOMEM, "no memory for a snapshot");
    take_spare(p, &j->b);
    snapshot_into(d, g, &j->b);
    j->generation = g;
    gen_path(p, "snap", g, "snap", j->path, sizeof j->path);
    if (!snap_buf_ok(&j->b)) {
        snap_buf_free(&j->b);
        free(j);
        return ph_fail(msg, PH_ENOMEM, "no memory for a snapshot");
    }
    ph_err e = PH_OK;
    if (sync) { /* the snapshot first: a journal must never lack the snapshot it follows */
        snap_seal(&j->b);
        e = persist_write_file(j->path, &j->b, msg);
    }
    int fd = e ? -1 : open_journal(p, d, g, p->continues);
    int err = errno; /* the cause of a failure, given back in errno (persist_begin) */
    if (!e && fd < 0) {
        e = ph_fail(msg, PH_EIO, "cannot create the journal of generation %" PRIu64 " in %s: %s",
                    g, p->dir, strerror(err));
        /* The snapshot written above must not outlive the failure: recovery takes the
         * newest snapshot, and this one (a refused load's world) would pass over every
         * record the current journal takes from here on. */
        if (sync && unlink(j->path) == 0)
            fsync_dir(p->dir);
    }
    if (e) {
        snap_buf_free(&j->b);
        free(j);
        errno = err;
        return e;
    }
    p->prev_bytes = 0;
    switch_journal(p, d, fd, g);
    if (sync) { /* the snapshot is on disk: all that happened to here is durable */
        if (p->snap_failed) /* a load's, or rotate's retry */
            clear_error(p);
        p->snap_failed = p->closed = p->silent = false;
        pthread_mutex_lock(&p->mu);
        p->durable_step = sim_step_count(world_sim(d->world));
        pthread_mutex_unlock(&p->mu);
        snprintf(p->last_snapshot, sizeof p->last_snapshot, "snap-%010" PRIu64, g);
        keep_spare(p, &j->b);
        free(j);
        /* A generation begun here (a load) is not the writer's, which prunes its own:
         * without this, a load a second would keep every generation. A prune racing the
         * writer's only removes generations older than the keep newest it sees. */
        prune(p);
    } else {
        queue(p, j);
    }
    return PH_OK;
}

/* rotate begins a generation from the loop, its snapshot written in the background; or,
 * after a journal error, written first: a broken journal lost records, so no replay may
 * run across into the new one, whose records are worth only as much as its snapshot. */
static void rotate(persist_t *p, physd *d)
{
    ph_msg m;
    bool lost = p->broken || p->jfd < 0 || p->silent;
    /* After a snapshot failed, the next is written first: begun in the background, every
     * failure left a generation's journal that continued the one before, and each was
     * kept, with all the steps recovery would replay, for as long as snapshots failed. */
    bool heal = lost || p->snap_failed;
    p->prev_bytes = p->jsize;
    p->continues = !lost;
    if (begin_generation(p, d, heal, &m)) {
        if (p->closed)
            set_error(p, CLOSED_SAYS "%s", FAILING_SPAN, m.text);
        else
            set_error(p, "%s", m.text);
        p->retry_at = mono_s() + RETRY_S;
        return;
    }
    if (!p->broken)
        clear_error(p);
}

/* collect takes the writer's results: errors for status, and old generations away. */
static void collect(persist_t *p)
{
    pthread_mutex_lock(&p->mu);
    result *r = p->done;
    p->done = NULL;
    pthread_mutex_unlock(&p->mu);
    while (r) {
        result *next = r->next;
        p->pending--;
        if (r->ok) {
            snprintf(p->last_snapshot, sizeof p->last_snapshot, "snap-%010" PRIu64, r->generation);
            log_debug("snapshot of generation %" PRIu64 " written (%" PRIu64 " bytes)",
                      r->generation, r->bytes);
            if (!p->broken && !strncmp(p->error, "cannot", 6))
                clear_error(p);
        } else {
            set_error(p, "%s", r->why.text);
            p->snap_failed = true;
            p->retry_at = mono_s() + RETRY_S;
        }
        free(r);
        r = next;
    }
}

/* wait_pending waits for the snapshot writer to finish what it was given, up to
 * PENDING_WAIT_S: a writer stuck on a hung disk must not freeze the loop (and a SIGTERM)
 * for good; past it the journal grows on, as before, until the writer is back. */
#define PENDING_WAIT_S 10.0

static void wait_pending(persist_t *p)
{
    for (int ms = 0; p->pending && ms < PENDING_WAIT_S * 1000; ms++) {
        collect(p);
        if (p->pending)
            nanosleep(&(struct timespec){0, 1000000}, NULL);
    }
}

/* past_span: whether a journal begun while snapshots fail has taken FAILING_SPAN
 * generations' worth (max_journal_mib alone: it is a cap of its own). */
static bool past_span(const persist_t *p, uint64_t ran, double now)
{
    const cfg_t *c = p->cfg;
    return p->jsize >= ((uint64_t)c->max_journal_mib << 20) ||
           (c->snapshot_every_steps && ran >= (uint64_t)FAILING_SPAN * c->snapshot_every_steps) ||
           (c->snapshot_every_s > 0 && now - p->gen_time >= FAILING_SPAN * c->snapshot_every_s);
}

/* close_journal stops the journal taking commands while snapshots fail; free-running
 * with no step owed to anyone, it takes nothing more (silent), so that neither it nor
 * the replay grows for as long as that lasts. Called again, it can go silent later. */
static void close_journal(persist_t *p, const world_t *w)
{
    bool quiet = world_mode(w) == CFG_RUNNING && world_barrier_count(w) == 0 &&
                 world_queued(w) == 0;
    if (p->closed && (p->silent || !quiet))
        return;
    if (!p->closed)
        set_error(p, CLOSED_SAYS "%s", FAILING_SPAN, p->error);
    p->closed = true;
    p->silent = quiet;
    if (quiet)
        log_error("persistence: the steps from %" PRIu64 " on are not journaled until a "
                  "snapshot is written", sim_step_count(world_sim(w)));
}

void persist_tick(physd *d, double now)
{
    persist_t *p = d->persist;
    if (!p)
        return;
    world_t *w = d->world;
    if (p->pending)
        collect(p);
    if (p->broken || p->jfd < 0) {
        if (now >= p->retry_at && !p->pending)
            rotate(p, d);
        return;
    }
    uint64_t ran = world_ticks(w) - p->gen_ticks;
    if (p->snap_failed && (p->closed || past_span(p, ran, now)))
        close_journal(p, w);
    if (world_mode(w) == CFG_RUNNING && world_ticks(w) != p->last_ticks &&
        now - p->last_mark >= p->cfg->mark_s) {
        append(p, w, JOURNAL_MARK, NULL, NULL, 0, false);
        p->last_mark = now;
    }
    bool by_time = p->cfg->snapshot_every_s > 0 && now - p->gen_time >= p->cfg->snapshot_every_s &&
                   (ran || p->jsize > JOURNAL_HEADER_BYTES);
    bool by_steps = p->cfg->snapshot_every_steps > 0 && ran >= p->cfg->snapshot_every_steps;
    /* Commands alone (each with an id of up to max_message_bytes) can fill a journal
     * faster than time or steps rotate it: tens of MB a second, paused. Past
     * max_journal_mib a new generation starts, so no journal outgrows what recovery
     * reads back (recover.c's 2 GiB) nor the disk between two rotations. */
    uint64_t cap = (uint64_t)p->cfg->max_journal_mib << 20;
    bool by_size = p->jsize >= cap;
    /* A rotation waits for the snapshot before it, and a flood of commands does not: the
     * journal of a 1 MiB cap reached 3.9 MB behind a slow writer. At twice the cap the
     * loop waits for the writer (one snapshot's write) rather than let it grow on. */
    if (by_size && p->pending && p->jsize >= 2 * cap)
        wait_pending(p);
    /* A rotation that failed (no room or inode for the new journal) waits RETRY_S, as a
     * broken journal's does: retried at every pass, each a copy of the whole world, it
     * took the model from 9,400 to 2,900 steps/s. */
    if ((by_time || by_steps || by_size || p->snap_failed) && !p->pending && now >= p->retry_at)
        rotate(p, d);
}

void persist_stop(physd *d)
{
    persist_t *p = d->persist;
    if (!p)
        return;
    wait_pending(p);
    collect(p);
    /* A journal that took no more records (silent, broken, or none) would bring the world
     * back at its last record: one more snapshot, if the disk takes it now, keeps it all. */
    if ((p->silent || p->broken || p->jfd < 0) && !p->pending)
        rotate(p, d);
    append(p, d->world, JOURNAL_MARK, NULL, NULL, 0, p->cfg->fsync_always);
}

/* ---- opening and closing ------------------------------------------------------------- */

/* trusted: whether a file of owner uid can be trusted not to be turned against the
 * daemon: its own user's, or root's. */
static bool trusted(uid_t uid)
{
    return uid == geteuid() || uid == 0;
}

/* check_dir refuses a data directory (or its saved/) that other users could plant links
 * or files in, where snapshots and journals go (the daemon often runs as root), as sshd
 * refuses a writable ~/.ssh: one writable by its group or every user, one of another
 * owner than the daemon's user or root, or a symbolic link of such an owner (which it
 * could point anywhere). */
static ph_err check_dir(const char *dir, ph_msg *msg)
{
    struct stat st;
    if (lstat(dir, &st) != 0)
        return ph_fail(msg, PH_EIO, "cannot read the data directory \"%s\": %s", dir,
                       strerror(errno));
    if (S_ISLNK(st.st_mode) && !trusted(st.st_uid))
        return ph_fail(msg, PH_EDENIED, "the data directory \"%s\" is a symbolic link of uid %u, "
                       "neither the daemon's user (uid %u) nor root: it could point anywhere",
                       dir, (unsigned)st.st_uid, (unsigned)geteuid());
    if (S_ISLNK(st.st_mode) && stat(dir, &st) != 0)
        return ph_fail(msg, PH_EIO, "the data directory \"%s\" is a dangling link", dir);
    if (!S_ISDIR(st.st_mode))
        return ph_fail(msg, PH_EIO, "the data directory \"%s\" is not a directory", dir);
    if (st.st_mode & (S_IWGRP | S_IWOTH))
        return ph_fail(msg, PH_EDENIED, "the data directory \"%s\" is writable by %s (mode %04o): "
                       "make it the daemon user's alone (chmod go-w)", dir,
                       st.st_mode & S_IWOTH ? "every user" : "its group",
                       (unsigned)(st.st_mode & 07777));
    if (!trusted(st.st_uid))
        return ph_fail(msg, PH_EDENIED, "the data directory \"%s\" belongs to uid %u, neither the "
                       "daemon's user (uid %u) nor root: its owner could plant links in it", dir,
                       (unsigned)st.st_uid, (unsigned)geteuid());
    return PH_OK;
}

/* make_dir creates dir (mode 0700) unless it exists, and checks it (check_dir). */
static ph_err make_dir(const char *dir, ph_msg *msg)
{
    if (mkdir(dir, 0700) != 0 && errno != EEXIST)
        return ph_fail(msg, PH_EIO, "cannot create the data directory \"%s\": %s", dir,
                       strerror(errno));
    return check_dir(dir, msg);
}

/* open_lock opens DIR/lock (created if create) as a regular file of its own: never
 * through a link, and without waiting for a writer if it is a FIFO. -1 with msg and
 * *why (the open's errno, or EINVAL for what is not a regular file). */
static int open_lock(const char *dir, bool create, int *why, ph_msg *msg)
{
    char path[CFG_PATH_MAX + 16];
    snprintf(path, sizeof path, "%s/lock", dir);
    int flags = (create ? O_RDWR | O_CREAT : O_RDONLY) | O_NOFOLLOW | O_NONBLOCK | O_CLOEXEC;
    int fd = open(path, flags, 0600);
    struct stat st;
    if (fd < 0) {
        *why = errno;
        ph_fail(msg, PH_EIO, "cannot open \"%s\": %s", path, strerror(*why));
        return -1;
    }
    if (fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
        close(fd);
        *why = EINVAL;
        ph_fail(msg, PH_EIO, "\"%s\" is not a regular file", path);
        return -1;
    }
    return fd;
}

/* remove_temporaries deletes snapshots a crash left half written. */
static void remove_temporaries(const char *dir)
{
    DIR *dd = opendir(dir);
    struct dirent *e;
    while (dd && (e = readdir(dd))) {
        size_t n = strlen(e->d_name);
        if (n > 9 && !strcmp(e->d_name + n - 9, ".snap.tmp")) {
            char path[CFG_PATH_MAX + 300];
            snprintf(path, sizeof path, "%s/%s", dir, e->d_name);
            unlink(path);
        }
    }
    if (dd)
        closedir(dd);
}

static ph_err lock_dir(persist_t *p, ph_msg *msg)
{
    int why;
    p->lock_fd = open_lock(p->dir, true, &why, msg);
    if (p->lock_fd < 0)
        return PH_EIO;
    if (flock(p->lock_fd, LOCK_EX | LOCK_NB) != 0)
        return ph_fail(msg, PH_ESTATE, "the data directory \"%s\" is in use by another physarumd",
                       p->dir);
    p->dir_fd = open(p->dir, O_RDONLY | O_DIRECTORY | O_CLOEXEC);
    if (p->dir_fd < 0)
        return ph_fail(msg, PH_EIO, "cannot open \"%s\": %s", p->dir, strerror(errno));
    return PH_OK;
}

/* restore starts d from a snapshot file (--restore): under its instance's stimulus ids,
 * with this daemon's own instance id; with reseed, a new future from its state. */
static ph_err restore(physd *d, const persist_start *o, ph_msg *msg)
{
    uint8_t *data;
    snap_file f;
    ph_err e = persist_read_file(o->restore, &data, &f, msg);
    if (e)
        return e;
    ph_msg m;
    if ((e = persist_apply(d, &f, false, o->ignore_config_hash, &m)))
        ph_fail(msg, e, "snapshot \"%s\": %s%s", o->restore, m.text,
                e == PH_ESTATE ? " (--ignore-config-hash)" : "");
    free(data);
    if (e)
        return e;
    if (o->reseed)
        world_reseed(d->world, o->seed);
    log_info("restored \"%s\": step %" PRIu64 ", state hash %016" PRIx64 "%s", o->restore,
             sim_step_count(world_sim(d->world)), sim_hash(world_sim(d->world)),
             o->reseed ? " (reseeded: a fork)" : "");
    return PH_OK;
}

static persist_t *create(const cfg_t *cfg)
{
    persist_t *p = calloc(1, sizeof *p);
    if (!p)
        return NULL;
    p->cfg = cfg;
    snprintf(p->dir, sizeof p->dir, "%s", cfg->data_dir);
    p->lock_fd = p->dir_fd = p->jfd = p->sync_fd = -1;
    pthread_mutex_init(&p->mu, NULL);
    pthread_condattr_t ca;
    pthread_condattr_init(&ca);
    pthread_condattr_setclock(&ca, CLOCK_MONOTONIC);
    pthread_cond_init(&p->cv, &ca);
    pthread_condattr_destroy(&ca);
    return p;
}

static ph_err recover(physd *d, persist_t *p, const persist_start *o, ph_msg *msg)
{
    recover_opts ro = {o->recover_truncate, o->ignore_config_hash, false, false,
                       d->cfg->fsync_always, true};
    recover_result r;
    double t0 = mono_s();
    ph_err e = recover_run(d, p->dir, &ro, &r, msg);
    if (e)
        return e;
    p->generation = r.last_generation;
    if (!r.generation) {
        log_info("data directory %s: empty, a new world", p->dir);
        p->continues = false;
        return PH_OK;
    }
    const sim_t *s = world_sim(d->world);
    log_info("recovered from %s: snapshot of generation %" PRIu64 " at step %" PRIu64 ", %" PRIu64
             " journal records replayed (%" PRIu64 " steps), resumed at step %" PRIu64 " with state "
             "hash %016" PRIx64 ", in %.3f s", p->dir, r.generation, r.snapshot_step, r.records,
             r.steps, sim_step_count(s), sim_hash(s), mono_s() - t0);
    /* Either only with --recover-truncate, which accepts it (recover_opts.whole). */
    if (r.stopped)
        log_warn("recovery: %s; accepted (--recover-truncate)", r.why.text);
    if (r.refused)
        log_error("recovery: %" PRIu64 " journaled commands were refused on replay: this state "
                  "is not the one the journal recorded; accepted (--recover-truncate)", r.refused);
    if (r.diverged)
        log_error("recovery: %" PRIu64 " journal records were not at the model's step on replay: "
                  "this state is not the one the journal recorded; accepted (--recover-truncate)",
                  r.diverged);
    /* The next generation runs on from this one only if nothing of it was left out. */
    p->continues = !r.stopped && r.end_generation == r.last_generation;
    char path[CFG_PATH_MAX + 64];
    struct stat st;
    gen_path(p, "journal", r.end_generation, "log", path, sizeof path);
    p->prev_bytes = p->continues && stat(path, &st) == 0 ? (uint64_t)st.st_size : 0;
    return PH_OK;
}

ph_err persist_open(physd *d, const persist_start *o, ph_msg *msg)
{
    d->persist = NULL;
    if (!d->cfg->data_dir[0])
        return o->restore ? restore(d, o, msg) : PH_OK;
    persist_t *p = create(d->cfg);
    if (!p)
        return ph_fail(msg, PH_ENOMEM, "no memory for persistence");
    char saved[CFG_PATH_MAX + 16];
    snprintf(saved, sizeof saved, "%s/saved", p->dir);
    ph_err e = make_dir(p->dir, msg);
    if (!e && !(e = lock_dir(p, msg)) && !(e = make_dir(saved, msg))) {
        remove_temporaries(p->dir);
        remove_temporaries(saved);
        if (o->restore) { /* a new chain, after whatever the directory holds */
            e = restore(d, o, msg);
            p->generation = recover_last_generation(p->dir);
            p->continues = false;
            p->restored = true;
        } else {
            e = recover(d, p, o, msg);
        }
    }
    if (e) {
        persist_close(p);
        return e;
    }
    d->persist = p;
    return PH_OK;
}

ph_err persist_begin(physd *d, ph_msg *msg)
{
    persist_t *p = d->persist;
    if (!p)
        return PH_OK;
    ph_err e = begin_generation(p, d, true, msg);
    if (e == PH_EIO && (errno == ENOSPC || errno == EDQUOT) && !p->restored) {
        /* No room for the start's snapshot (a crash while snapshots failed on a full
         * disk): the world is the chain's, on disk already, so the daemon serves it,
         * refusing what the journal would take, and writes the snapshot once it can, as
         * after a failed journal (persist_tick, every RETRY_S). Refused, the start failed
         * for as long as the disk stayed full, and a supervisor restarted it in vain. */
        set_error(p, "%s", msg->text);
        p->snap_failed = true;
        p->retry_at = mono_s() + RETRY_S;
        p->durable_step = sim_step_count(world_sim(d->world));
        e = PH_OK;
    }
    if (e)
        return e;
    if (pthread_create(&p->thread, NULL, writer, p) != 0)
        return ph_fail(msg, PH_ENOMEM, "cannot start the snapshot writer: %s", strerror(errno));
    p->thread_on = true;
    p->last_mark = mono_s();
    world_set_analysed(d->world, on_analysed, d);
    log_info("persistence: generation %" PRIu64 " in %s, fsync %s, snapshots every %g s / %u "
             "steps, %u kept", p->generation, p->dir, p->cfg->fsync_always ? "always" : "everysec",
             p->cfg->snapshot_every_s, p->cfg->snapshot_every_steps, p->cfg->keep);
    return PH_OK;
}

void persist_close(persist_t *p)
{
    if (!p)
        return;
    if (p->thread_on) {
        pthread_mutex_lock(&p->mu);
        p->stop = true;
        pthread_cond_signal(&p->cv);
        pthread_mutex_unlock(&p->mu);
        pthread_join(p->thread, NULL);
        collect(p);
    }
    while (p->jobs) { /* queued but never started (no thread) */
        job *j = p->jobs;
        p->jobs = j->next;
        snap_buf_free(&j->b);
        free(j);
    }
    if (p->jfd >= 0) {
        if (!p->broken)
            fdatasync(p->jfd);
        close(p->jfd);
    }
    if (p->sync_fd >= 0)
        close(p->sync_fd);
    for (int i = 0; i < p->nretired; i++)
        close(p->retired[i]);
    if (p->dir_fd >= 0)
        close(p->dir_fd);
    if (p->lock_fd >= 0)
        close(p->lock_fd); /* and with it the lock */
    snap_buf_free(&p->spare);
    pthread_mutex_destroy(&p->mu);
    pthread_cond_destroy(&p->cv);
    free(p->rec);
    free(p);
}

void persist_get_status(persist_t *p, persist_status *out)
{
    memset(out, 0, sizeof *out);
    if (!p)
        return;
    out->on = true;
    pthread_mutex_lock(&p->mu);
    out->durable_step = p->durable_step;
    pthread_mutex_unlock(&p->mu);
    out->journal_bytes = p->jfd >= 0 ? p->jsize : 0;
    out->generation = p->generation;
    snprintf(out->last_snapshot, sizeof out->last_snapshot, "%s", p->last_snapshot);
    snprintf(out->error, sizeof out->error, "%s", p->error);
}

/* ---- snapshots as commands ----------------------------------------------------------- */

bool persist_name_check(const char *name, char *why, size_t cap)
{
    size_t n = strlen(name);
    if (n == 0 || n > PERSIST_NAME_MAX) {
        snprintf(why, cap, "a snapshot name has 1 to %d characters", PERSIST_NAME_MAX);
        return false;
    }
    if (name[0] == '.') {
        snprintf(why, cap, "a snapshot name must not start with '.'");
        return false;
    }
    for (size_t i = 0; i < n; i++) {
        char ch = name[i];
        bool ok = (ch >= 'a' && ch <= 'z') || (ch >= 'A' && ch <= 'Z') || (ch >= '0' && ch <= '9') ||
                  ch == '.' || ch == '_' || ch == '-';
        if (!ok) {
            snprintf(why, cap, "a snapshot name is made of letters, digits, '.', '_' and '-' "
                     "(a name, not a path): character %zu is not", i + 1);
            return false;
        }
    }
    return true;
}

/* automatic: whether name is an automatic snapshot's (snap-GGGGGGGGGG). */
static bool automatic(const char *name)
{
    if (strlen(name) != 15 || strncmp(name, "snap-", 5))
        return false;
    for (int i = 5; i < 15; i++)
        if (name[i] < '0' || name[i] > '9')
            return false;
    return true;
}

static void name_path(const persist_t *p, const char *name, char *out, size_t cap)
{
    if (automatic(name))
        snprintf(out, cap, "%s/%s.snap", p->dir, name);
    else
        snprintf(out, cap, "%s/saved/%s.snap", p->dir, name);
}

/* count_saved counts the saved snapshots of data directory data, and whether one called
 * name is among them. */
static size_t count_saved(const char *data, const char *name, bool *exists)
{
    char dir[CFG_PATH_MAX + 16];
    snprintf(dir, sizeof dir, "%s/saved", data);
    DIR *dd = opendir(dir);
    size_t n = 0, len = strlen(name);
    struct dirent *e;
    *exists = false;
    while (dd && (e = readdir(dd))) {
        size_t k = strlen(e->d_name);
        if (k < 6 || strcmp(e->d_name + k - 5, ".snap"))
            continue;
        n++;
        *exists |= k == len + 5 && !strncmp(e->d_name, name, len);
    }
    if (dd)
        closedir(dd);
    return n;
}

/* header_of reads a snapshot file's header: 1 when it reads and the file's size agrees,
 * 0 when the file is there but its header does not (h and st then hold what was read),
 * -1 when it cannot be opened or is not a regular file of a header's size. */
static int header_of(const char *path, snap_header *h, struct stat *st)
{
    memset(h, 0, sizeof *h);
    int fd = open(path, O_RDONLY | O_NONBLOCK | O_CLOEXEC);
    uint8_t head[SNAP_HEADER_BYTES];
    if (fd < 0)
        return -1;
    int got = -1;
    if (fstat(fd, st) == 0 && S_ISREG(st->st_mode) && read(fd, head, sizeof head) == sizeof head)
        got = snap_peek_header(head, h, NULL) == PH_OK && h->size == (uint64_t)st->st_size;
    close(fd);
    return got;
}

/* check_parent: an absent data directory is made by the daemon (one level, make_dir),
 * so its parent must be a directory this user may write. */
static ph_err check_parent(const char *dir, char *say, size_t cap, ph_msg *msg)
{
    char parent[CFG_PATH_MAX];
    snprintf(parent, sizeof parent, "%s", dir);
    char *slash = strrchr(parent, '/');
    while (slash && slash > parent && slash[1] == 0) /* "a/b/" is b's */
        *slash = 0, slash = strrchr(parent, '/');
    if (!slash)
        snprintf(parent, sizeof parent, ".");
    else
        slash[slash == parent] = 0; /* "/d": the parent is "/" */
    struct stat st;
    if (stat(parent, &st) != 0 || !S_ISDIR(st.st_mode))
        return ph_fail(msg, PH_EIO, "the data directory \"%s\" is absent, and so is its parent "
                       "\"%s\" (the daemon makes one level only)", dir, parent);
    if (access(parent, W_OK | X_OK) != 0)
        return ph_fail(msg, PH_EDENIED, "the data directory \"%s\" is absent, and this user "
                       "(uid %u) may not make it in \"%s\": %s", dir, (unsigned)geteuid(),
                       parent, strerror(errno));
    snprintf(say, cap, "absent: the daemon will make it (mode 0700)");
    return PH_OK;
}

/* held: whether a running daemon holds dir's lock. */
static bool held(const char *dir)
{
    int why;
    ph_msg m;
    int fd = open_lock(dir, false, &why, &m);
    bool busy = fd >= 0 && flock(fd, LOCK_SH | LOCK_NB) != 0;
    if (fd >= 0)
        close(fd);
    return busy;
}

/* check_chain says what dir holds, and fails when its newest snapshot, by its header, is
 * of another config (the start would refuse it; an unreadable one it would pass over). */
static ph_err check_chain(const char *dir, const cfg_t *cfg, bool ignore_hash, char *say,
                          size_t cap, ph_msg *msg)
{
    uint64_t last = recover_last_generation(dir), g = recover_newest_snapshot(dir);
    const char *busy = held(dir) ? "; in use by a running physarumd now" : "";
    if (!last) {
        snprintf(say, cap, "empty: a fresh start%s", busy);
        return PH_OK;
    }
    if (!g) /* recover_begin: "holds journals but no usable snapshot" */
        return ph_fail(msg, PH_EFORMAT, "the data directory \"%s\" holds journals (up to "
                       "generation %" PRIu64 ") but no snapshot: a start would refuse it",
                       dir, last);
    char path[CFG_PATH_MAX + 32];
    snap_header h;
    struct stat st;
    snprintf(path, sizeof path, "%s/snap-%010" PRIu64 ".snap", dir, g);
    bool valid = header_of(path, &h, &st) > 0;
    if (valid && h.config_hash != cfg->hash && !ignore_hash)
        return ph_fail(msg, PH_ESTATE, "the data directory \"%s\": its newest snapshot (generation "
                       "%" PRIu64 ") is of another config: a start would refuse it "
                       "(--ignore-config-hash)", dir, g);
    snprintf(say, cap, "generations up to %" PRIu64 "; the newest snapshot %s%s", last,
             !valid ? "unreadable by its header"
             : h.config_hash == cfg->hash ? "of this config" : "of another config", busy);
    return PH_OK;
}

ph_err persist_check(const cfg_t *cfg, bool ignore_config_hash, char *say, size_t cap,
                     ph_msg *msg)
{
    const char *dir = cfg->data_dir;
    struct stat st;
    if (!dir[0]) {
        snprintf(say, cap, "none: nothing is persisted");
        return PH_OK;
    }
    if (lstat(dir, &st) != 0 && errno == ENOENT)
        return check_parent(dir, say, cap, msg);
    ph_err e = check_dir(dir, msg);
    if (e)
        return e;
    if (access(dir, R_OK | W_OK | X_OK) != 0)
        return ph_fail(msg, PH_EDENIED, "the data directory \"%s\" is not readable and writable "
                       "by this user (uid %u): %s", dir, (unsigned)geteuid(), strerror(errno));
    /* what persist_open does next, without making anything: its lock (lock_dir) must be
     * a regular file of its own if it is there, and its saved/ pass check_dir */
    int why;
    int fd = open_lock(dir, false, &why, msg);
    if (fd >= 0)
        close(fd);
    else if (why != ENOENT)
        return PH_EIO;
    char saved[CFG_PATH_MAX + 16];
    snprintf(saved, sizeof saved, "%s/saved", dir);
    if (lstat(saved, &st) == 0 && (e = check_dir(saved, msg)))
        return e;
    return check_chain(dir, cfg, ignore_config_hash, say, cap, msg);
}

int persist_replay_hold(const char *dir, const cfg_t *cfg, const char *save_as, ph_msg *msg)
{
    char saved[CFG_PATH_MAX + 16];
    snprintf(saved, sizeof saved, "%s/saved", dir);
    struct stat st;
    if (check_dir(dir, msg) || (save_as && lstat(saved, &st) == 0 && check_dir(saved, msg)))
        return -2;
    /* The lock is made if it is missing, so that no daemon starts on the directory while it
     * is read; on a directory the replay may not write (read-only media), no daemon can
     * run either, and the lock is only read if it is there. */
    int why = 0;
    int fd = open_lock(dir, true, &why, msg);
    if (fd < 0 && (why == EROFS || why == EACCES || why == EPERM))
        fd = open_lock(dir, false, &why, msg);
    if (fd < 0 && why != ENOENT)
        return -2;
    if (fd >= 0 && flock(fd, LOCK_SH | LOCK_NB) != 0) {
        close(fd);
        ph_fail(msg, PH_ESTATE, "the data directory \"%s\" is in use by a running physarumd, "
                "which may rotate away what the replay reads: stop it, or replay a copy "
                "(cp -a)", dir);
        return -2;
    }
    bool exists;
    if (save_as && count_saved(dir, save_as, &exists) >= cfg->max_saved && !exists) {
        if (fd >= 0)
            close(fd);
        ph_fail(msg, PH_ELIMIT, "%u snapshots are saved in \"%s/saved\" "
                "(persistence.max_saved): --until would save one more", cfg->max_saved, dir);
        return -2;
    }
    return fd;
}

/* io_slot is client's entry (known), or the one to give it: the least recently used. */
static io_seen *io_slot(persist_t *p, const char *client, bool *known)
{
    io_seen *oldest = &p->io[0];
    *known = true;
    for (int i = 0; i < IO_CLIENTS; i++) {
        if (p->io[i].last > 0 && !strcmp(p->io[i].client, client))
            return &p->io[i];
        if (p->io[i].last < oldest->last)
            oldest = &p->io[i];
    }
    *known = false;
    return oldest;
}

/* too_soon refuses a save or load that comes within persistence.save_interval_s of the
 * same client's last one, or while saves and loads have had their share of the loop
 * (io_done): each serializes (or reads) and fsyncs the whole world on the loop, a few ms
 * at paper scale and about 0.3 s at 10^6 particles, so without a bound one client
 * sending them back to back would stall the model and every other client. Per client, so
 * that one client saving each second cannot keep every other from saving (one slot for
 * all clients did). */
static ph_err too_soon(persist_t *p, const char *client, const char *what, ph_msg *msg)
{
    double now = mono_s(), interval = p->cfg->save_interval_s;
    if (interval <= 0)
        return PH_OK;
    bool known;
    io_seen *e = io_slot(p, client, &known);
    if (known && now < e->last + interval)
        return ph_fail(msg, PH_ELIMIT, "%s: one save or load per client per %g s "
                       "(persistence.save_interval_s): try again in %.2f s",
                       what, interval, e->last + interval - now);
    if (now < p->io_next)
        return ph_fail(msg, PH_ELIMIT, "%s: saves and loads of all clients take at most %d per "
                       "%g s and a quarter of the daemon's time: try again in %.2f s", what,
                       IO_SHARE, interval, p->io_next - now);
    snprintf(e->client, sizeof e->client, "%s", client);
    e->last = now;
    return PH_OK;
}

/* io_done: a save or load that began at t0 has ended; the next, of anyone, waits a
 * quarter of the interval, and three times as long as this one took. */
static void io_done(persist_t *p, double t0)
{
    double now = mono_s(), spacing = p->cfg->save_interval_s / IO_SHARE;
    double share = now + (IO_SHARE - 1) * (now - t0);
    p->io_next = t0 + spacing > share ? t0 + spacing : share;
}

ph_err persist_save(physd *d, const char *client, const char *name, persist_saved *out,
                    ph_msg *msg)
{
    persist_t *p = d->persist;
    const sim_t *s = world_sim(d->world);
    char why[160], made[PERSIST_NAME_MAX + 16];
    if (!p)
        return ph_fail(msg, PH_ESTATE, "persistence is off: start the daemon with --data-dir "
                       "DIR or persistence.dir to save snapshots");
    if (!name || !name[0]) {
        snprintf(made, sizeof made, "step-%" PRIu64, sim_step_count(s));
        name = made;
    }
    if (!persist_name_check(name, why, sizeof why) || automatic(name))
        return ph_fail(msg, PH_EINVAL, "%s", automatic(name) ? "names snap-GGGGGGGGGG are the "
                       "automatic snapshots'" : why);
    bool exists;
    if (count_saved(p->dir, name, &exists) >= p->cfg->max_saved && !exists)
        return ph_fail(msg, PH_ELIMIT, "%u snapshots are saved (persistence.max_saved): replace "
                       "one by saving under its name, or remove some", p->cfg->max_saved);
    ph_err soon = too_soon(p, client, "save", msg);
    if (soon)
        return soon;
    double t0 = mono_s();
    snap_buf b;
    persist_snapshot(d, 0, &b);
    snap_seal(&b);
    char path[CFG_PATH_MAX + 96];
    name_path(p, name, path, sizeof path);
    ph_err e = snap_buf_ok(&b) ? persist_write_file(path, &b, msg)
                               : ph_fail(msg, PH_ENOMEM, "no memory for the snapshot");
    if (!e) {
        snprintf(out->name, sizeof out->name, "%s", name);
        out->step = sim_step_count(s), out->state_hash = sim_hash(s), out->bytes = b.len;
        log_info("saved snapshot %s: step %" PRIu64 ", %zu bytes", name, out->step, b.len);
    } else { /* the reply says so; status reports the journal's health, not this */
        log_error("persistence: save: %s", msg->text);
    }
    snap_buf_free(&b);
    io_done(p, t0);
    return e;
}

/* load_now replaces d's world by the snapshot at path (persist_load). */
static ph_err load_now(physd *d, persist_t *p, const char *path, const char *name,
                       bool ignore_config_hash, persist_saved *out, ph_msg *msg)
{
    /* The world as it is, in memory: put back if the load cannot be made durable. */
    snap_buf old;
    persist_snapshot(d, 0, &old);
    uint8_t *data = NULL;
    snap_file f, of;
    ph_err e = snap_buf_ok(&old) ? persist_read_file(path, &data, &f, msg)
                                 : ph_fail(msg, PH_ENOMEM, "no memory to keep the world");
    if (e) {
        snap_buf_free(&old);
        return e;
    }
    ph_msg m;
    bool applied = !(e = persist_apply(d, &f, false, ignore_config_hash, &m));
    if (!applied)
        ph_fail(msg, e, "snapshot %s: %s", name, m.text);
    free(data);
    if (applied) {
        /* The loaded world becomes a generation of its own, on disk before the reply;
         * its journal does not continue the last one. */
        p->prev_bytes = p->jsize;
        p->continues = false;
        e = begin_generation(p, d, true, msg);
    }
    if (applied && e) { /* not durable: put the world back as it was, exactly */
        snap_seal(&old);
        if (snap_open(old.p, old.len, &of, NULL) == PH_OK)
            persist_apply(d, &of, true, true, NULL);
        log_error("persistence: load: %s", msg->text);
    }
    snap_buf_free(&old);
    if (e)
        return e;
    const sim_t *s = world_sim(d->world);
    snprintf(out->name, sizeof out->name, "%s", name);
    out->step = sim_step_count(s), out->state_hash = sim_hash(s), out->bytes = f.len;
    log_info("loaded snapshot %s: step %" PRIu64 ", state hash %016" PRIx64 ", generation %" PRIu64,
             name, out->step, out->state_hash, p->generation);
    return PH_OK;
}

ph_err persist_load(physd *d, const char *client, const char *name, bool ignore_config_hash,
                    persist_saved *out, ph_msg *msg)
{
    persist_t *p = d->persist;
    char why[320], path[CFG_PATH_MAX + 96]; /* why: a closed journal says much */
    if (!p)
        return ph_fail(msg, PH_ESTATE, "persistence is off: start the daemon with --data-dir "
                       "DIR or persistence.dir to load snapshots");
    if (!persist_name_check(name, why, sizeof why))
        return ph_fail(msg, PH_EINVAL, "%s", why);
    name_path(p, name, path, sizeof path);
    if (access(path, F_OK) != 0)
        return ph_fail(msg, PH_ENOTFOUND, "no snapshot called %s (see snapshots)", name);
    if (!persist_ready(p, why, sizeof why))
        return ph_fail(msg, PH_EIO, "%s", why);
    ph_err soon = too_soon(p, client, "load", msg);
    if (soon)
        return soon;
    double t0 = mono_s();
    ph_err e = load_now(d, p, path, name, ignore_config_hash, out, msg);
    io_done(p, t0);
    return e;
}

static void entry_of(const char *path, const char *name, bool is_auto, persist_entry *out)
{
    memset(out, 0, sizeof *out);
    snprintf(out->name, sizeof out->name, "%.*s", (int)(strlen(name) - 5), name);
    out->automatic = is_auto;
    struct stat st;
    snap_header h;
    int got = header_of(path, &h, &st);
    if (got < 0)
        return;
    out->valid = got > 0;
    out->step = h.step, out->generation = h.generation;
    out->bytes = (uint64_t)st.st_size;
    out->mtime = (double)st.st_mtim.tv_sec + st.st_mtim.tv_nsec * 1e-9;
}

static int newest_first(const void *a, const void *b)
{
    const persist_entry *x = a, *y = b;
    return (x->mtime < y->mtime) - (x->mtime > y->mtime);
}

static void list_dir(const char *dir, bool is_auto, persist_entry **all, size_t *n, size_t *cap)
{
    DIR *dd = opendir(dir);
    struct dirent *e;
    while (dd && (e = readdir(dd))) {
        size_t k = strlen(e->d_name);
        if (k < 6 || strcmp(e->d_name + k - 5, ".snap") || (is_auto && k != 20) ||
            (is_auto && strncmp(e->d_name, "snap-", 5)))
            continue;
        if (*n == *cap) {
            persist_entry *ne = realloc(*all, (*cap = *cap ? *cap * 2 : 32) * sizeof *ne);
            if (!ne)
                break;
            *all = ne;
        }
        char path[CFG_PATH_MAX + 300];
        snprintf(path, sizeof path, "%s/%s", dir, e->d_name);
        entry_of(path, e->d_name, is_auto, &(*all)[(*n)++]);
    }
    if (dd)
        closedir(dd);
}

size_t persist_list(persist_t *p, persist_entry *out, size_t cap, size_t *total)
{
    persist_entry *all = NULL;
    size_t n = 0, acap = 0;
    char saved[CFG_PATH_MAX + 16];
    snprintf(saved, sizeof saved, "%s/saved", p->dir);
    list_dir(saved, false, &all, &n, &acap);
    list_dir(p->dir, true, &all, &n, &acap);
    if (n)
        qsort(all, n, sizeof *all, newest_first);
    size_t k = n < cap ? n : cap;
    if (k)
        memcpy(out, all, k * sizeof *out);
    free(all);
    *total = n;
    return k;
}
