/* recover.c - a data directory's chain read back into a daemon (recover.h). */
#include "recover.h"
#include "mono.h"

#include "cmd.h"
#include "file.h"
#include "journal.h"
#include "log.h"
#include "persist.h"

#include <dirent.h>
#include <inttypes.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#define JOURNAL_MAX_FILE ((size_t)1 << 31) /* the largest journal read back, bytes */

/* One thing to do on the way: reach a generation's start, or apply a record. */
typedef struct {
    bool segment; /* the start of a generation, at base_ticks */
    uint64_t base_ticks;
    uint64_t generation; /* whose journal it is in */
    journal_record r;
    bool reload; /* a segment begun by a load or a restore: from its own snapshot */
} event;

struct recover_cursor {
    recover_opts o;
    char dir[CFG_PATH_MAX];
    file_data *files; /* the journals' bytes, which the events point into */
    size_t nfiles;
    event *ev;
    size_t n, cap, i;
    recover_result res;
    uint64_t config_hash;
    char cut_path[CFG_PATH_MAX + 32]; /* a torn last journal, cut at cut_at */
    size_t cut_at;
    uint64_t reading; /* the generation whose journal is being read */
    ph_msg refusal;   /* the first journaled command refused on replay */
    ph_msg divergence; /* the first record whose step the model did not reach */
};

/* ---- the directory ------------------------------------------------------------------- */

/* Names that look like a chain's files but are not (a sign, a space, another width) are
 * ignored; the first few are named in the log, the rest counted. */
#define NAME_WARNINGS 5

bool recover_gen_of(const char *name, const char *prefix, const char *suffix, uint64_t *g)
{
    size_t pl = strlen(prefix), sl = strlen(suffix);
    if (strlen(name) != pl + 1 + RECOVER_GEN_DIGITS + 1 + sl || strncmp(name, prefix, pl) ||
        name[pl] != '-' || name[pl + 1 + RECOVER_GEN_DIGITS] != '.' ||
        strcmp(name + pl + 2 + RECOVER_GEN_DIGITS, suffix))
        return false;
    uint64_t v = 0; /* digits only: sscanf's %llu also takes signs and spaces (a name with
                       "-1" read as 2^64 - 1 and wrapped the next generation to 0) */
    for (const char *q = name + pl + 1; q < name + pl + 1 + RECOVER_GEN_DIGITS; q++) {
        if (*q < '0' || *q > '9')
            return false;
        v = v * 10 + (uint64_t)(*q - '0'); /* 10 digits: no overflow */
    }
    *g = v;
    return true;
}

/* looks_like: a name with the prefix and the suffix, but not a generation's. */
static bool looks_like(const char *name, const char *prefix, const char *suffix)
{
    size_t n = strlen(name), pl = strlen(prefix), sl = strlen(suffix);
    return n > pl + sl + 1 && !strncmp(name, prefix, pl) && name[pl] == '-' &&
           name[n - sl - 1] == '.' && !strcmp(name + n - sl, suffix);
}

static int cmp_gen(const void *a, const void *b)
{
    uint64_t x = *(const uint64_t *)a, y = *(const uint64_t *)b;
    return x < y ? -1 : x > y;
}

size_t recover_gens(const char *dir, const char *prefix, const char *suffix, bool warn,
                    uint64_t **out)
{
    DIR *d = opendir(dir);
    size_t n = 0, cap = 0, odd = 0;
    *out = NULL;
    struct dirent *e;
    while (d && (e = readdir(d))) {
        uint64_t g;
        if (!recover_gen_of(e->d_name, prefix, suffix, &g)) {
            if (warn && looks_like(e->d_name, prefix, suffix) && odd++ < NAME_WARNINGS)
                log_warn("%s/%s: not a generation's name (%s-%.*s.%s, %d digits): ignored", dir,
                         e->d_name, prefix, RECOVER_GEN_DIGITS, "GGGGGGGGGGGGGGGGGGGG", suffix,
                         RECOVER_GEN_DIGITS);
            continue;
        }
        if (n == cap) {
            uint64_t *ng = realloc(*out, (cap = cap ? cap * 2 : 16) * sizeof *ng);
            if (!ng)
                break;
            *out = ng;
        }
        (*out)[n++] = g;
    }
    if (d)
        closedir(d);
    if (odd > NAME_WARNINGS)
        log_warn("%s: %zu more names like %s-*.%s ignored", dir, odd - NAME_WARNINGS, prefix,
                 suffix);
    if (n)
        qsort(*out, n, sizeof **out, cmp_gen); /* a directory may hold many */
    return n;
}

static size_t gens(const char *dir, const char *prefix, const char *suffix, uint64_t **out)
{
    return recover_gens(dir, prefix, suffix, true, out);
}

static void gen_path(const char *dir, const char *prefix, uint64_t g, const char *suffix,
                     char *out, size_t cap)
{
    snprintf(out, cap, "%s/%s-%010" PRIu64 ".%s", dir, prefix, g, suffix);
}

/* ---- choosing the snapshot ----------------------------------------------------------- */

/* load_snapshot puts snapshot g into d; false (with a warning) when it cannot be used. */
static bool load_snapshot(physd *d, const recover_cursor *c, uint64_t g, ph_msg *msg)
{
    char path[CFG_PATH_MAX + 32];
    gen_path(c->dir, "snap", g, "snap", path, sizeof path);
    uint8_t *data = NULL;
    snap_file f;
    ph_err e = persist_read_file(path, &data, &f, msg);
    if (!e && f.h.generation != g)
        e = ph_fail(msg, PH_EFORMAT, "%s: it says it is generation %" PRIu64, path,
                    f.h.generation);
    if (!e) {
        ph_msg m;
        e = persist_apply(d, &f, true, c->o.ignore_config_hash, &m);
        if (e)
            ph_fail(msg, e, "%s: %s", path, m.text);
    }
    if (!e)
        world_set_ticks(d->world, f.h.ticks);
    free(data);
    return !e;
}

/* ---- reading the journals ------------------------------------------------------------ */

static bool push(recover_cursor *c, const event *e)
{
    if (c->n == c->cap) {
        size_t cap = c->cap ? c->cap * 2 : 256;
        event *ne = realloc(c->ev, cap * sizeof *ne);
        if (!ne)
            return false;
        c->ev = ne, c->cap = cap;
    }
    c->ev[c->n++] = *e;
    return true;
}

static bool visit(void *ctx, const journal_record *r)
{
    recover_cursor *c = ctx;
    event e = {false, 0, c->reading, *r, false};
    return push(c, &e);
}

/* A generation's journal as read: what to do with what follows its good part. */
typedef enum { SEG_ON, SEG_LAST, SEG_STOP, SEG_FAIL } seg_verdict;

/* judge decides what a journal's damage means: the last journal's torn tail is cut; a
 * torn earlier one ends the chain there under everysec (its last second may not have
 * reached the disk before the next one's did) and is damage under always; damage in the
 * middle stops recovery unless truncate. */
static seg_verdict judge(recover_cursor *c, const char *path, const journal_scan *s, bool last,
                         size_t len, ph_msg *msg)
{
    size_t dropped = len - s->good;
    if (s->end == JOURNAL_CLEAN)
        return SEG_ON;
    bool cut = s->end == JOURNAL_TORN && (last || !c->o.fsync_always);
    if (!cut && !c->o.truncate) {
        ph_fail(msg, PH_EFORMAT, "%s: %s; start with --recover-truncate to cut it there and "
                "lose what follows", path, s->why.text);
        return SEG_FAIL;
    }
    log_warn("%s: %s: cut at offset %zu, %zu bytes dropped", path, s->why.text, s->good, dropped);
    c->res.dropped += dropped;
    snprintf(c->cut_path, sizeof c->cut_path, "%s", path);
    c->cut_at = s->good;
    return SEG_LAST;
}

/* read_journal reads generation g's journal into events; its verdict. The first of a
 * chain begins where its snapshot is (base_ticks); a later one must say that it
 * continues the one before, which had prev_len bytes when it began. *len: its good
 * bytes. */
static seg_verdict read_journal(recover_cursor *c, uint64_t g, bool first, uint64_t base_ticks,
                                size_t prev_len, bool last, size_t *len, ph_msg *msg)
{
    char path[CFG_PATH_MAX + 32];
    gen_path(c->dir, "journal", g, "log", path, sizeof path);
    file_data *f = &c->files[c->nfiles];
    if (file_read(path, "journal", JOURNAL_MAX_FILE, f, msg))
        return SEG_FAIL;
    c->nfiles++;
    journal_scan s;
    size_t first_ev = c->n;
    event seg = {true, base_ticks, g, {0}, false};
    c->reading = g;
    if (!push(c, &seg)) {
        ph_fail(msg, PH_ENOMEM, "no memory to read %s", path);
        return SEG_FAIL;
    }
    journal_read((const uint8_t *)f->data, f->len, visit, c, &s);
    *len = s.good;
    if (s.end == JOURNAL_BAD_HEADER && f->len < JOURNAL_HEADER_BYTES) {
        /* Created, and cut off while its header was being written: nothing in it, and
         * the state at its end is the chain's so far. Read on when later journals are
         * there: one the next start began continues it (its prev_bytes this length),
         * one begun from its own snapshot ends the chain or reloads (a replay); ending
         * here passed over every later journal without a word, and an empty first
         * journal with one after it was refused as a bad header. */
        log_warn("%s: %s: an empty journal", path, s.why.text);
        c->n = first_ev;
        c->res.end_generation = g;
        *len = f->len;
        return last ? SEG_LAST : SEG_ON;
    }
    if (s.end == JOURNAL_BAD_HEADER) {
        ph_fail(msg, PH_EFORMAT, "%s: %s", path, s.why.text);
        return SEG_FAIL;
    }
    if (!first && !s.h.continues && !c->o.oldest) {
        /* Begun by a load, a restore or a failed journal, and its snapshot is newer than
         * the chain's first, which choose took as the newest usable: it is unusable, and
         * the chain ends with the journal before. Said here, not at reload_at: a failed or
         * silent journal (snapshots failing while free-running) ends long before this one
         * begins, and the replay ran every step of the gap, as long as the outage lasted
         * (8 s silent, 12 s to a refused start), only to refuse, or under
         * --recover-truncate to come back at a state no journal recorded. */
        c->res.stopped = true;
        ph_fail(&c->res.why, PH_ESTATE, "%s: begun by a load, a restore or a failed journal, "
                "its snapshot unusable: the chain ends at generation %" PRIu64 ", losing that "
                "state and %" PRIu64 " records", path, g - 1, s.records);
        c->n = first_ev;
        return SEG_STOP;
    } else if (!first && !s.h.continues) {
        /* The same in a replay (oldest): it goes on from its own snapshot, which the
         * chain loads when it gets there (reload_at), and stops there if unusable. */
        c->ev[first_ev].reload = true;
    } else if (!first && s.h.prev_bytes != prev_len) {
        /* Recovery cut the journal before: what happened from here on is lost. */
        c->res.stopped = true;
        ph_fail(&c->res.why, PH_ESTATE, "%s: the journal before was cut: the chain ends at "
                "generation %" PRIu64 ", losing that state and %" PRIu64 " records", path,
                g - 1, s.records);
        c->n = first_ev;
        return SEG_STOP;
    }
    if (s.h.generation != g || (first && s.h.base_ticks != base_ticks) ||
        (!c->o.ignore_config_hash && s.h.config_hash != c->config_hash)) {
        ph_fail(msg, PH_EFORMAT, "%s: its header (generation %" PRIu64 ", from tick %" PRIu64
                ", config %016" PRIx64 ") does not fit the chain (generation %" PRIu64
                ", config %016" PRIx64 ")", path, s.h.generation, s.h.base_ticks,
                s.h.config_hash, g, c->config_hash);
        return SEG_FAIL;
    }
    c->ev[first_ev].base_ticks = s.h.base_ticks;
    c->res.end_generation = g;
    return judge(c, path, &s, last, f->len, msg);
}

static bool first_only(void *ctx, const journal_record *r)
{
    (void)ctx, (void)r;
    return false; /* the header is all bridges reads */
}

/* bridges: whether generation g's journal was begun from snapshot g - 1 itself, whose own
 * journal was never made (a crash between that snapshot's rename and its journal's
 * creation, and the start after it began g from the recovered world): it continues, after
 * a journal of no bytes, from the snapshot's ticks. Its records belong on that snapshot
 * when snapshot g cannot be used. */
static bool bridges(const recover_cursor *c, uint64_t g, uint64_t base_ticks)
{
    char path[CFG_PATH_MAX + 32];
    gen_path(c->dir, "journal", g, "log", path, sizeof path);
    file_data f;
    ph_msg m;
    if (file_read(path, "journal", JOURNAL_MAX_FILE, &f, &m))
        return false;
    journal_scan s;
    journal_read((const uint8_t *)f.data, f.len, first_only, NULL, &s);
    file_free(&f);
    return s.end != JOURNAL_BAD_HEADER && s.h.generation == g && s.h.continues &&
           s.h.prev_bytes == 0 && s.h.base_ticks == base_ticks;
}

/* gap ends the chain at generation g, whose journal is missing while later ones are
 * there: what they hold would be lost, and was, without a word, before. */
static void gap(recover_cursor *c, uint64_t g, uint64_t next, size_t later)
{
    c->res.stopped = true;
    ph_fail(&c->res.why, PH_ESTATE, "%s/journal-%010" PRIu64 ".log is missing: the chain ends "
            "at generation %" PRIu64 ", and %zu later journals (from generation %" PRIu64
            ") are not replayed", c->dir, g, g > c->res.generation ? g - 1 : g, later, next);
}

/* read_chain reads the journals of generations base, base + 1, ... as far as they go on
 * one from another. */
static ph_err read_chain(recover_cursor *c, const uint64_t *jg, size_t nj, uint64_t base,
                         uint64_t base_ticks, ph_msg *msg)
{
    c->files = calloc(nj ? nj : 1, sizeof *c->files);
    if (!c->files)
        return ph_fail(msg, PH_ENOMEM, "no memory to read the journals");
    size_t k = 0, len = 0;
    while (k < nj && jg[k] < base)
        k++;
    c->res.end_generation = base; /* a snapshot without its journal: nothing after it */
    uint64_t g = base;
    if (k < nj && jg[k] == base + 1 && bridges(c, base + 1, base_ticks))
        g = base + 1;
    for (uint64_t first = g; k < nj && jg[k] == g; k++, g++) {
        bool last = k + 1 == nj || jg[k + 1] != g + 1;
        seg_verdict v = read_journal(c, g, g == first, base_ticks, len, last, &len, msg);
        if (v == SEG_FAIL)
            return PH_EFORMAT;
        if (v == SEG_LAST && last && k + 1 < nj) /* cut or empty, and a gap after it */
            gap(c, g + 1, jg[k + 1], nj - k - 1);
        if (v != SEG_ON)
            return PH_OK;
    }
    if (k < nj) /* journal g is missing, and a later one is there */
        gap(c, g, jg[k], nj - k);
    return PH_OK;
}

/* ---- applying ------------------------------------------------------------------------ */

static void scheduled(void *ctx, world_t *w, const cfg_action *a)
{
    ph_msg m;
    (void)w;
    if (cmd_run_action(ctx, a, &m))
        log_debug("replay: %s refused again: %s", a->where, m.text);
}

static void apply_command(recover_cursor *c, physd *d, uint64_t gen, const journal_record *r,
                          const char *who)
{
    msgpack_unpacked u;
    msgpack_unpacked_init(&u);
    proto_reply rep;
    proto_error e = {PH_OK, "", {""}};
    const msgpack_object *req = NULL;
    proto_reply_init(&rep);
    /* proto_parse, as for a request off the wire: a journal is a file, and a length in
     * it must not make msgpack allocate what it claims. */
    if (proto_parse(r->data, r->data_len, &u, &req, &e) ||
        cmd_run(d, CMD_FROM_CLIENT, who, req, &rep, &e)) {
        char path[CFG_PATH_MAX + 32];
        gen_path(c->dir, "journal", gen, "log", path, sizeof path);
        if (!c->res.refused++)
            ph_fail(&c->refusal, PH_ESTATE, "%s: the command at offset %zu (step %" PRIu64 ") "
                    "was refused on replay: %s", path, r->offset, r->step, e.msg.text);
        log_warn("%s: the record at offset %zu (step %" PRIu64 "), a command of %s, was "
                 "refused on replay: %s", path, r->offset, r->step, who, e.msg.text);
    }
    proto_reply_destroy(&rep);
    msgpack_unpacked_destroy(&u);
}

/* check_step: a record holds the model's step once it was applied, and a replay that
 * reaches the record's ticks at another step is not following the run that wrote it
 * (another model, or the file was altered and resealed): the state it goes on to
 * is not the one recorded. */
static void check_step(recover_cursor *c, const physd *d, uint64_t gen, const journal_record *r)
{
    uint64_t step = sim_step_count(world_sim(d->world));
    if (step == r->step)
        return;
    char path[CFG_PATH_MAX + 32];
    gen_path(c->dir, "journal", gen, "log", path, sizeof path);
    if (!c->res.diverged++) {
        ph_fail(&c->divergence, PH_ESTATE, "%s: the record at offset %zu says step %" PRIu64
                ", where the replay is at step %" PRIu64, path, r->offset, r->step, step);
        log_warn("%s", c->divergence.text);
    }
}

/* apply does one record. */
static void apply(recover_cursor *c, physd *d, const event *ev)
{
    const journal_record *r = &ev->r;
    world_t *w = d->world;
    char who[STIM_OWNER_MAX];
    snprintf(who, sizeof who, "%.*s", (int)(r->client_len < sizeof who ? r->client_len : 0),
             r->client);
    /* Live, the due scheduled actions may have run at this step before the record: a
     * command's index is past the world's then; a record that changes nothing (a mark,
     * the daemon's own after a paused world's actions ran) finds the world at another
     * index or step (a scheduled reset takes the index back, and the step to 0). */
    if (world_schedule_next(w) < r->schedule_next ||
        (r->kind != JOURNAL_COMMAND && world_schedule_due(w) &&
         (world_schedule_next(w) != r->schedule_next ||
          sim_step_count(world_sim(w)) != r->step)))
        world_run_schedule(w, scheduled, d);
    switch (r->kind) {
    case JOURNAL_COMMAND:
        apply_command(c, d, ev->generation, r, who);
        break;
    case JOURNAL_RELEASE: {
        char why[200];
        snprintf(why, sizeof why, "%.*s", (int)(r->data_len < sizeof why ? r->data_len : 0),
                 r->data);
        cmd_release(d, who, why);
        break;
    }
    case JOURNAL_ANALYSIS:
        world_blobs_now(w);
        break;
    case JOURNAL_MARK:
        break;
    }
    check_step(c, d, ev->generation, r);
    c->res.records++;
}

/* reload_at loads the snapshot of a generation begun by a load (read_journal), as the live
 * run did at this tick: a replay went no further than the load (its end, logged as the
 * live run's, was the state before it). False, the chain stopped, when it is unusable. */
static bool reload_at(recover_cursor *c, physd *d, const event *e)
{
    ph_msg m;
    if (load_snapshot(d, c, e->generation, &m))
        return true;
    char path[CFG_PATH_MAX + 32];
    gen_path(c->dir, "journal", e->generation, "log", path, sizeof path);
    log_warn("%s", m.text);
    size_t records = 0;
    for (size_t k = c->i; k < c->n; k++)
        records += !c->ev[k].segment;
    c->res.stopped = true;
    ph_fail(&c->res.why, PH_ESTATE, "%s: begun by a load, a restore or a failed journal, its "
            "snapshot unusable: the chain ends at generation %" PRIu64 ", losing that state "
            "and %zu records", path, e->generation - 1, records);
    c->i = c->n;
    return false;
}

bool recover_settle(recover_cursor *c, physd *d)
{
    world_t *w = d->world;
    while (c->i < c->n) {
        const event *e = &c->ev[c->i];
        uint64_t target = e->segment ? e->base_ticks : e->r.ticks;
        if (world_ticks(w) < target)
            return true;
        if (world_ticks(w) > target) {
            char path[CFG_PATH_MAX + 32];
            gen_path(c->dir, "journal", e->generation, "log", path, sizeof path);
            c->res.stopped = true;
            ph_fail(&c->res.why, PH_EFORMAT, "%s: %s %zu at tick %" PRIu64 " comes after tick %"
                    PRIu64 ": out of order, losing %zu events", path,
                    e->segment ? "its start, event" : "the record at offset",
                    e->segment ? c->i : e->r.offset, target, world_ticks(w), c->n - c->i);
            c->i = c->n;
            return false;
        }
        c->i++;
        if (e->segment && e->reload && !reload_at(c, d, e))
            return false;
        if (!e->segment)
            apply(c, d, e);
    }
    return false;
}

bool recover_advance(recover_cursor *c, physd *d)
{
    if (!recover_settle(c, d))
        return false;
    world_step(d->world, scheduled, d);
    c->res.steps++;
    return true;
}

/* ---- begin and finish ---------------------------------------------------------------- */

static void free_cursor(recover_cursor *c)
{
    for (size_t i = 0; i < c->nfiles; i++)
        file_free(&c->files[i]);
    free(c->files);
    free(c->ev);
    free(c);
}

/* choose loads the newest (or oldest) usable snapshot; its generation, or 0. */
#define SNAP_WARNINGS 5 /* unusable snapshots named in the log; the rest are counted */
static uint64_t choose(physd *d, recover_cursor *c, const uint64_t *sg, size_t ns,
                       bool *other_config, ph_msg *msg)
{
    uint64_t found = 0;
    size_t k = 0;
    for (; k < ns; k++) {
        uint64_t g = sg[c->o.oldest ? k : ns - 1 - k];
        ph_msg m;
        if (load_snapshot(d, c, g, &m)) {
            found = g;
            break;
        }
        *other_config |= strstr(m.text, "config") != NULL;
        if (k < SNAP_WARNINGS)
            log_warn("%s%s", m.text, k + 1 < ns ? "; trying the one before" : "");
        snprintf(msg->text, sizeof msg->text, "%s", m.text);
    }
    if (k > SNAP_WARNINGS)
        log_warn("%s: %zu more snapshots could not be used either", c->dir, k - SNAP_WARNINGS);
    return found;
}

/* whole: under o.whole, fails when the chain as read or replayed falls short of what the
 * directory holds (acknowledged state would be lost or altered), unless o.truncate
 * accepts it. */
static ph_err whole(const recover_cursor *c, ph_msg *msg)
{
    if (!c->o.whole || c->o.truncate)
        return PH_OK;
    /* the cause first, cut to leave room for the remedy (a ph_msg holds 255 bytes) */
    if (c->res.stopped)
        return ph_fail(msg, PH_ESTATE, "%.210s; --recover-truncate accepts the loss",
                       c->res.why.text);
    if (c->res.refused)
        return ph_fail(msg, PH_ESTATE, "%.185s; %" PRIu64 " refused: not the state recorded; "
                       "--recover-truncate accepts it", c->refusal.text, c->res.refused);
    if (c->res.diverged)
        return ph_fail(msg, PH_ESTATE, "%.175s; %" PRIu64 " records so: not the run recorded; "
                       "--recover-truncate accepts it", c->divergence.text, c->res.diverged);
    return PH_OK;
}

ph_err recover_begin(physd *d, const char *dir, const recover_opts *o, recover_cursor **out,
                     recover_result *res, ph_msg *msg)
{
    *out = NULL;
    memset(res, 0, sizeof *res);
    uint64_t *sg = NULL, *jg = NULL;
    size_t ns = gens(dir, "snap", "snap", &sg), nj = gens(dir, "journal", "log", &jg);
    recover_cursor *c = calloc(1, sizeof *c);
    ph_err e = PH_OK;
    if (!c) {
        free(sg), free(jg);
        return ph_fail(msg, PH_ENOMEM, "no memory for recovery");
    }
    c->o = *o;
    c->config_hash = d->cfg->hash;
    snprintf(c->dir, sizeof c->dir, "%s", dir);
    c->res.last_generation = (ns ? sg[ns - 1] : 0) > (nj ? jg[nj - 1] : 0) ? sg[ns - 1]
                             : nj ? jg[nj - 1] : 0;
    if (ns || nj) {
        bool other = false;
        ph_msg why = {"no snapshot"};
        uint64_t g = choose(d, c, sg, ns, &other, &why);
        if (!g)
            e = ph_fail(msg, other ? PH_ESTATE : PH_EFORMAT, "%s holds journals but no usable "
                        "snapshot (%s)%s", dir, why.text, other ? "; start with "
                        "--ignore-config-hash to recover it under this config" : "");
        else {
            c->res.generation = g;
            c->res.snapshot_step = sim_step_count(world_sim(d->world));
            e = read_chain(c, jg, nj, g, world_ticks(d->world), msg);
            if (!e)
                e = whole(c, msg);
        }
    }
    free(sg), free(jg);
    *res = c->res;
    if (e || !(ns || nj)) {
        free_cursor(c);
        return e;
    }
    *out = c;
    return PH_OK;
}

void recover_finish(recover_cursor *c, recover_result *res)
{
    if (c->cut_path[0] && !c->o.read_only && truncate(c->cut_path, (off_t)c->cut_at) != 0)
        log_error("%s: cannot cut it at offset %zu: %m", c->cut_path, c->cut_at);
    *res = c->res;
    free_cursor(c);
}

ph_err recover_bytes(physd *d, const uint8_t *p, size_t len, uint64_t max_steps,
                     recover_result *res, ph_msg *msg)
{
    recover_cursor *c = calloc(1, sizeof *c);
    memset(res, 0, sizeof *res);
    if (!c)
        return ph_fail(msg, PH_ENOMEM, "no memory");
    journal_scan s;
    memset(&s, 0, sizeof s);
    event seg = {true, 0, 0, {0}, false};
    ph_err e = push(c, &seg) ? PH_OK : ph_fail(msg, PH_ENOMEM, "no memory");
    if (!e)
        journal_read(p, len, visit, c, &s);
    if (!e && s.end == JOURNAL_BAD_HEADER)
        e = ph_fail(msg, PH_EFORMAT, "%s", s.why.text);
    c->ev[0].base_ticks = s.h.base_ticks;
    if (!e) /* the journal begins where its snapshot was */
        world_set_ticks(d->world, s.h.base_ticks);
    while (!e && recover_settle(c, d)) {
        if (c->res.steps >= max_steps) {
            c->res.stopped = true;
            break;
        }
        world_step(d->world, scheduled, d);
        c->res.steps++;
    }
    c->res.dropped = len - s.good;
    *res = c->res;
    free_cursor(c);
    return e;
}

uint64_t recover_last_generation(const char *dir)
{
    uint64_t *sg = NULL, *jg = NULL;
    size_t ns = gens(dir, "snap", "snap", &sg), nj = gens(dir, "journal", "log", &jg);
    uint64_t last = ns ? sg[ns - 1] : 0;
    if (nj && jg[nj - 1] > last)
        last = jg[nj - 1];
    free(sg), free(jg);
    return last;
}

uint64_t recover_newest_snapshot(const char *dir)
{
    uint64_t *sg = NULL;
    size_t ns = gens(dir, "snap", "snap", &sg);
    uint64_t newest = ns ? sg[ns - 1] : 0;
    free(sg);
    return newest;
}

/* target_ticks: the tick of the chain's last event, where the replay ends (the events
 * are in order: an event out of order stops the replay there). */
static uint64_t target_ticks(const recover_cursor *c)
{
    if (!c->n)
        return 0;
    const event *e = &c->ev[c->n - 1];
    return e->segment ? e->base_ticks : e->r.ticks;
}


/* replay runs the chain to its end, saying how far it has to go and, every
 * PROGRESS_S, how far it got: a journal is a file on disk, and one whose last record lies
 * billions of steps on (written so, or damaged and resealed) would otherwise hold the
 * daemon at start-up without a word. Before the loop starts, SIGTERM still ends the
 * process at once. */
#define PROGRESS_S 5.0
static void replay(recover_cursor *c, physd *d)
{
    uint64_t from = world_ticks(d->world), to = target_ticks(c);
    if (to > from)
        log_info("recovery: %zu journal events to replay, over %" PRIu64 " steps (tick %" PRIu64
                 " to %" PRIu64 ")", c->n, to - from, from, to);
    double t0 = mono_s(), next = t0 + PROGRESS_S;
    while (recover_advance(c, d)) {
        if ((c->res.steps & 255) || mono_s() < next)
            continue;
        double rate = (double)c->res.steps / (mono_s() - t0);
        uint64_t at = world_ticks(d->world), left = to > at ? to - at : 0;
        log_info("recovery: tick %" PRIu64 " of %" PRIu64 ", %.0f steps/s, about %.0f s to go",
                 at, to, rate, rate > 0 ? (double)left / rate : 0.0);
        next += PROGRESS_S;
    }
}

ph_err recover_run(physd *d, const char *dir, const recover_opts *o, recover_result *res,
                   ph_msg *msg)
{
    recover_cursor *c;
    ph_err e = recover_begin(d, dir, o, &c, res, msg);
    if (e || !c)
        return e;
    replay(c, d);
    e = whole(c, msg);
    if (e) /* refused: the files stay as they are */
        c->cut_path[0] = 0;
    recover_finish(c, res);
    return e;
}
