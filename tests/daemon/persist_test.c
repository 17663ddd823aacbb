/* persist_test.c - persistence in process, on real files (persist.c, recover.c, journal.c):
 * a daemon's data directory copied at arbitrary moments, as a kill -9 would leave it,
 * recovers to exactly the state of its last record (model, stimuli, blob ids and
 * lineage, mode, rate, telemetry settings); a journal cut at every byte of its last
 * record loses only that record; damage is refused or fallen back from; save and load
 * give the same future. Requests go through cmd_run, as a client's would. */
#include "cmd.h"
#include "file.h"
#include "journal.h"
#include "persist.h"
#include "recover.h"
#include "tcase.h"

#include <cjson/cJSON.h>
#include <dirent.h>
#include <fcntl.h>
#include <inttypes.h>
#include <stdlib.h>
#include <time.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/syscall.h>
#include <unistd.h>

/* ---- files --------------------------------------------------------------------------- */

static char base[256];

static void tmpdir(char *out, size_t cap, const char *what)
{
    static int n;
    snprintf(out, cap, "%s/%s-%d", base, what, n++);
    mkdir(out, 0700);
}

static void copy_file(const char *from, const char *to, long cut)
{
    int in = open(from, O_RDONLY), out = open(to, O_WRONLY | O_CREAT | O_TRUNC, 0600);
    char buf[65536];
    long total = 0;
    ssize_t n;
    while (in >= 0 && out >= 0 && (n = read(in, buf, sizeof buf)) > 0) {
        if (cut >= 0 && total + n > cut)
            n = cut - total;
        if (n > 0 && write(out, buf, (size_t)n) != n)
            break;
        total += n;
        if (cut >= 0 && total >= cut)
            break;
    }
    if (in >= 0)
        close(in);
    if (out >= 0)
        close(out);
}

/* copy_dir copies a data directory's files (not its lock), as they are now. */
static void copy_dir(const char *from, const char *to)
{
    DIR *d = opendir(from);
    struct dirent *e;
    mkdir(to, 0700);
    while (d && (e = readdir(d))) {
        if (e->d_name[0] == '.' || !strcmp(e->d_name, "lock") || !strcmp(e->d_name, "saved"))
            continue;
        char a[600], b[600];
        snprintf(a, sizeof a, "%s/%s", from, e->d_name);
        snprintf(b, sizeof b, "%s/%s", to, e->d_name);
        copy_file(a, b, -1);
    }
    if (d)
        closedir(d);
}

static long file_size(const char *path)
{
    struct stat st;
    return stat(path, &st) == 0 ? (long)st.st_size : -1;
}

/* ---- a daemon in memory -------------------------------------------------------------- */

static const char config_fmt[] =
    "{\"arena\": {\"width\": 56, \"height\": 48},"
    " \"setup\": [{\"cmd\": \"add_blob\", \"x\": 20, \"y\": 24, \"n\": 250},"
    "             {\"cmd\": \"add_blob\", \"x\": 40, \"y\": 24, \"n\": 150}],"
    " \"schedule\": [{\"step\": 40, \"cmd\": \"attract\", \"x\": 10, \"y\": 10},"
    "                {\"step\": 90, \"cmd\": \"set\", \"name\": \"RA\", \"value\": 40}],"
    " \"run\": {\"mode\": \"running\", \"rate\": 0},"
    " \"telemetry\": {\"enabled\": false},"
    " \"persistence\": {\"dir\": \"%s\", \"fsync\": \"%s\", \"mark_s\": 0.1,"
    "                   \"snapshot_every_s\": 0, \"snapshot_every_steps\": %d, \"keep\": 50,"
    "                   \"save_interval_s\": 0}}";

/* The config of the live daemon of a case: recovered copies are built of the same text
 * (the same config hash), without persistence of their own. */
static char live_text[2048];

static physd *build(const char *dir, bool always, int every, bool begin)
{
    char text[2048];
    if (dir)
        snprintf(live_text, sizeof live_text, config_fmt, dir, always ? "always" : "everysec",
                 every);
    snprintf(text, sizeof text, "%s", live_text);
    ph_msg m;
    cfg_t *c = cfg_parse(text, strlen(text), "persist_test", ".", &m);
    physd *d = c ? physd_create(c, 0x1234567800000000ull, &m) : NULL;
    persist_start ps = {NULL, false, false, false, 0};
    if (d && !dir)
        d->cfg->data_dir[0] = 0;
    if (d && (persist_open(d, &ps, &m) || (begin && persist_begin(d, &m)))) {
        physd_destroy(d);
        d = NULL;
    }
    if (!d)
        fprintf(stderr, "cannot build: %s\n", m.text);
    return d;
}

/* a bare daemon of the live one's config, without persistence, to recover into */
static physd *bare(void)
{
    return build(NULL, false, 0, false);
}

static ph_err ask(physd *d, const char *client, const char *json)
{
    cJSON *j = cJSON_Parse(json);
    msgpack_sbuffer sb;
    msgpack_sbuffer_init(&sb);
    msgpack_packer pk;
    msgpack_packer_init(&pk, &sb, msgpack_sbuffer_write);
    proto_pack_json(&pk, j, NULL);
    cJSON_Delete(j);
    msgpack_unpacked u;
    msgpack_unpacked_init(&u);
    size_t off = 0;
    ph_err err = PH_EFORMAT;
    if (msgpack_unpack_next(&u, sb.data, sb.size, &off) == MSGPACK_UNPACK_SUCCESS) {
        proto_reply r;
        proto_error e;
        proto_reply_init(&r);
        err = cmd_run(d, CMD_FROM_CLIENT, client, &u.data, &r, &e);
        proto_reply_destroy(&r);
    }
    msgpack_unpacked_destroy(&u);
    msgpack_sbuffer_destroy(&sb);
    return err;
}

static void scheduled(void *ctx, world_t *w, const cfg_action *a)
{
    ph_msg m;
    (void)w;
    cmd_run_action(ctx, a, &m);
}

static uint64_t rng_state = 88172645463325252ull;
static uint32_t draw(uint32_t n)
{
    rng_state ^= rng_state << 13, rng_state ^= rng_state >> 7, rng_state ^= rng_state << 17;
    return (uint32_t)(rng_state % n);
}

/* poke sends one random state-changing command of a random client. */
static void poke(physd *d)
{
    static const char *const who[] = {"ann", "bob", "cy"};
    const char *c = who[draw(3)];
    char req[256];
    const stim_store *ss = sim_stimuli(world_sim(d->world));
    uint32_t n = stim_count(ss);
    uint32_t id = n ? stim_at(ss, draw(n))->id : 1;
    switch (draw(8)) {
    case 0:
    case 1:
        snprintf(req, sizeof req, "{\"cmd\": \"attract\", \"x\": %u, \"y\": %u, \"capacity\": 300}",
                 draw(56), draw(48));
        break;
    case 2:
        snprintf(req, sizeof req, "{\"cmd\": \"move\", \"stimulus\": %u, \"x\": %u, \"y\": %u}", id,
                 draw(56), draw(48));
        break;
    case 3:
        snprintf(req, sizeof req, "{\"cmd\": \"change\", \"stimulus\": %u, \"value\": %u}", id,
                 1 + draw(20));
        break;
    case 4:
        snprintf(req, sizeof req, "{\"cmd\": \"remove\", \"stimulus\": %u}", id);
        break;
    case 5:
        snprintf(req, sizeof req, "{\"cmd\": \"set\", \"name\": \"SA\", \"value\": %u}",
                 20 + draw(70));
        break;
    case 6:
        snprintf(req, sizeof req, "{\"cmd\": \"irradiate\", \"x\": %u, \"y\": %u, \"w\": 6, "
                 "\"h\": 6, \"weight\": 0.5}", draw(50), draw(42));
        break;
    default:
        snprintf(req, sizeof req, "{\"cmd\": \"telemetry\", \"blobs_every\": %u}", 5 + draw(10));
        break;
    }
    ask(d, c, req); /* refusals too: they must leave no trace */
}

/* same_state compares what recovery must restore; a load gives the state, not the
 * ticks (the journal's clock goes on), so those are compared unless ignore_ticks. */
static bool ignore_ticks;
static bool same_state(const physd *a, const physd *b, char *why, size_t cap)
{
    world_t *x = a->world, *y = b->world;
    const blob_tracker *ta = world_blobs(x), *tb = world_blobs(y);
    if (sim_hash(world_sim(x)) != sim_hash(world_sim(y)))
        snprintf(why, cap, "state hash %016" PRIx64 " vs %016" PRIx64 " (steps %" PRIu64
                 " and %" PRIu64 ")", sim_hash(world_sim(x)), sim_hash(world_sim(y)),
                 sim_step_count(world_sim(x)), sim_step_count(world_sim(y)));
    else if (world_mode(x) != world_mode(y) || world_rate(x) != world_rate(y) ||
             world_seed(x) != world_seed(y) ||
             (!ignore_ticks && world_ticks(x) != world_ticks(y)) ||
             world_schedule_next(x) != world_schedule_next(y))
        snprintf(why, cap, "mode, rate, seed, ticks or schedule differ");
    else if (memcmp(&a->cfg->live, &b->cfg->live, sizeof a->cfg->live))
        snprintf(why, cap, "telemetry settings differ");
    else if (world_blob_step(x) != world_blob_step(y) || blob_count(ta) != blob_count(tb))
        snprintf(why, cap, "blob analyses differ (%" PRId64 "/%u vs %" PRId64 "/%u)",
                 world_blob_step(x), blob_count(ta), world_blob_step(y), blob_count(tb));
    else {
        for (uint32_t i = 0; i < blob_count(ta); i++) {
            const blob_desc *p = blob_at(ta, i), *q = blob_at(tb, i);
            if (p->id != q->id || p->parent != q->parent || p->nabsorbed != q->nabsorbed ||
                memcmp(p->absorbed, q->absorbed, sizeof p->absorbed) || p->vx != q->vx) {
                snprintf(why, cap, "blob %u differs", i);
                return false;
            }
        }
        return true;
    }
    return false;
}

/* recover_copy recovers a copy of dir into a bare daemon. */
static physd *recover_copy(const char *dir, bool truncate, recover_result *r, ph_msg *m)
{
    physd *d = bare();
    recover_opts o = {truncate, false, false, false, true, true};
    if (d && recover_run(d, dir, &o, r, m)) {
        physd_destroy(d);
        return NULL;
    }
    return d;
}

/* run drives d for n loop passes: sometimes a command, a step, an analysis every 5th
 * step, the persistence tick on a clock of 10 ms a pass. */
static double clock_s = 1000.0;
static void run(physd *d, int n)
{
    for (int i = 0; i < n; i++) {
        if (draw(4) == 0)
            poke(d);
        if (world_mode(d->world) == CFG_RUNNING || draw(2)) {
            world_step(d->world, scheduled, d);
            if (sim_step_count(world_sim(d->world)) % 5 == 0)
                world_blobs_now(d->world);
        }
        if (draw(40) == 0)
            ask(d, "ann", draw(2) ? "{\"cmd\": \"pause\"}" : "{\"cmd\": \"resume\"}");
        if (world_mode(d->world) != CFG_RUNNING)
            world_run_schedule(d->world, scheduled, d);
        clock_s += 0.01;
        persist_tick(d, clock_s);
    }
}

/* ---- cases --------------------------------------------------------------------------- */

/* A directory copied between any two passes is what a kill -9 there leaves: recovered,
 * it is the live state as of its last record. A marker is written first, so that the
 * last record is now (the steps after a marker are not meant to survive). Snapshots are
 * written in the background meanwhile, so some copies catch one half written. */
static void test_copies_recover_exactly(void)
{
    char dir[300];
    tmpdir(dir, sizeof dir, "live");
    physd *d = build(dir, true, 60, true);
    if (!d)
        return;
    int checked = 0;
    for (int k = 0; k < 25; k++) {
        run(d, 20 + (int)draw(40));
        persist_mark(d->persist, d->world);
        char copy[300];
        tmpdir(copy, sizeof copy, "copy");
        copy_dir(dir, copy);
        recover_result r;
        ph_msg m;
        physd *c = recover_copy(copy, false, &r, &m);
        CHECKF(c != NULL, "copy %d: %s", k, m.text);
        char why[200] = "";
        CHECKF(c && same_state(d, c, why, sizeof why), "copy %d (generation %" PRIu64
               ", %" PRIu64 " records): %s", k, r.generation, r.records, why);
        CHECK(r.refused == 0 && r.diverged == 0);
        checked += c != NULL;
        physd_destroy(c);
    }
    CHECK(checked == 25);
    CHECKF(d->persist && recover_last_generation(dir) >= 5, "%" PRIu64 " generations",
           recover_last_generation(dir));
    physd_destroy(d);
}

/* The same under everysec: the files, if not the disk, hold every record at once. */
static void test_copies_recover_everysec(void)
{
    char dir[300];
    tmpdir(dir, sizeof dir, "every");
    physd *d = build(dir, false, 100, true);
    if (!d)
        return;
    for (int k = 0; k < 6; k++) {
        run(d, 50);
        persist_mark(d->persist, d->world);
        char copy[300];
        tmpdir(copy, sizeof copy, "copy");
        copy_dir(dir, copy);
        recover_result r;
        ph_msg m;
        physd *c = recover_copy(copy, false, &r, &m);
        char why[200] = "";
        CHECKF(c && same_state(d, c, why, sizeof why), "copy %d: %s %s", k, m.text, why);
        physd_destroy(c);
    }
    physd_destroy(d);
}

/* The journal's last record cut at every byte: recovery succeeds, with the state from
 * before that record (the attractant it added is not there). */
static void test_cut_last_record_everywhere(void)
{
    char dir[300];
    tmpdir(dir, sizeof dir, "cut");
    physd *d = build(dir, true, 0, true);
    if (!d)
        return;
    ask(d, "cy", "{\"cmd\": \"pause\"}");
    run(d, 30);
    persist_mark(d->persist, d->world);
    physd *before = NULL;
    char path[400];
    snprintf(path, sizeof path, "%s/journal-%010" PRIu64 ".log", dir, (uint64_t)1);
    long start = file_size(path);
    CHECK(ask(d, "cy", "{\"cmd\": \"attract\", \"x\": 3, \"y\": 3}") == PH_OK);
    long end = file_size(path);
    CHECK(end > start);
    {
        char copy[300];
        tmpdir(copy, sizeof copy, "whole");
        copy_dir(dir, copy);
        recover_result r;
        ph_msg m;
        physd *c = recover_copy(copy, false, &r, &m);
        char why[200] = "";
        CHECKF(c && same_state(d, c, why, sizeof why), "whole: %s", why);
        physd_destroy(c);
    }
    int ok = 0;
    for (long cut = start; cut < end; cut++) {
        char copy[300], to[400];
        tmpdir(copy, sizeof copy, "cut");
        copy_dir(dir, copy);
        snprintf(to, sizeof to, "%s/journal-%010" PRIu64 ".log", copy, (uint64_t)1);
        copy_file(path, to, cut);
        recover_result r;
        ph_msg m;
        physd *c = recover_copy(copy, false, &r, &m);
        if (!before && c)
            before = c, c = NULL;
        char why[200] = "";
        bool same = c ? same_state(before, c, why, sizeof why) : before != NULL;
        bool gone = before && stim_count(sim_stimuli(world_sim(before->world))) + 1 ==
                                  stim_count(sim_stimuli(world_sim(d->world)));
        CHECKF(same && gone, "cut at %ld: %s %s", cut, m.text, why);
        CHECKF(r.dropped == (uint64_t)(cut - start), "cut at %ld: %" PRIu64 " dropped", cut,
               r.dropped);
        CHECK(file_size(to) == start); /* cut back to the last good record */
        ok += same && gone;
        physd_destroy(c);
    }
    CHECKF(ok == end - start, "%d of %ld cuts", ok, end - start);
    physd_destroy(before);
    physd_destroy(d);
}

/* Damage with good records after it stops recovery, naming the offset, unless told to
 * cut there. */
static void test_middle_damage_refused(void)
{
    char dir[300], copy[300], path[400];
    tmpdir(dir, sizeof dir, "mid");
    physd *d = build(dir, true, 0, true);
    if (!d)
        return;
    run(d, 60);
    persist_mark(d->persist, d->world);
    tmpdir(copy, sizeof copy, "mid");
    copy_dir(dir, copy);
    snprintf(path, sizeof path, "%s/journal-%010" PRIu64 ".log", copy, (uint64_t)1);
    long size = file_size(path);
    int fd = open(path, O_RDWR);
    unsigned char b;
    CHECK(pread(fd, &b, 1, size / 2) == 1);
    b ^= 0x40;
    CHECK(pwrite(fd, &b, 1, size / 2) == 1);
    close(fd);
    recover_result r;
    ph_msg m;
    physd *c = recover_copy(copy, false, &r, &m);
    CHECKF(!c && strstr(m.text, "offset") && strstr(m.text, "--recover-truncate"), "%s", m.text);
    CHECK(file_size(path) == size); /* refused: nothing cut */
    c = recover_copy(copy, true, &r, &m);
    CHECKF(c && r.dropped > 0 && file_size(path) < size, "%s", m.text);
    physd_destroy(c);
    physd_destroy(d);
}

/* A damaged snapshot falls back to the one before, whose journals lead to the same state. */
static void test_bad_snapshot_falls_back(void)
{
    char dir[300], copy[300], path[400];
    tmpdir(dir, sizeof dir, "snap");
    physd *d = build(dir, true, 50, true);
    if (!d)
        return;
    run(d, 160);
    persist_mark(d->persist, d->world);
    persist_close(d->persist); /* every snapshot written */
    d->persist = NULL;
    uint64_t last = recover_last_generation(dir);
    CHECK(last >= 3);
    tmpdir(copy, sizeof copy, "snap");
    copy_dir(dir, copy);
    snprintf(path, sizeof path, "%s/snap-%010" PRIu64 ".snap", copy, last);
    long size = file_size(path);
    int fd = open(path, O_RDWR);
    unsigned char b = 0;
    CHECK(pread(fd, &b, 1, size - 100) == 1); /* inside the last section */
    b ^= 1;
    CHECK(pwrite(fd, &b, 1, size - 100) == 1);
    close(fd);
    recover_result r;
    ph_msg m;
    physd *c = recover_copy(copy, false, &r, &m);
    char why[200] = "";
    CHECKF(c && r.generation == last - 1 && same_state(d, c, why, sizeof why),
           "generation %" PRIu64 " of %" PRIu64 ": %s %s", r.generation, last, m.text, why);
    physd_destroy(c);
    physd_destroy(d);
}

/* save, then 1000 steps with commands; load, then the same: the same hash and blobs. */
static void test_save_load_same_future(void)
{
    char dir[300];
    tmpdir(dir, sizeof dir, "save");
    physd *d = build(dir, false, 0, true);
    if (!d)
        return;
    run(d, 200);
    persist_saved s;
    ph_msg m;
    CHECKF(persist_save(d, "", "here", &s, &m) == PH_OK, "%s", m.text);
    uint64_t at = sim_step_count(world_sim(d->world)), hash = sim_hash(world_sim(d->world));
    CHECK(s.step == at && s.state_hash == hash);
    uint64_t keep = rng_state;
    ask(d, "ann", "{\"cmd\": \"resume\"}");
    run(d, 1000);
    persist_mark(d->persist, d->world);
    uint64_t h1 = sim_hash(world_sim(d->world));
    physd *first = bare();
    recover_result r;
    recover_opts o = {false, false, false, true, true, false};
    CHECK(first && recover_run(first, dir, &o, &r, &m) == PH_OK); /* the state at h1 */
    CHECKF(persist_load(d, "", "here", false, &s, &m) == PH_OK, "%s", m.text);
    CHECK(sim_hash(world_sim(d->world)) == hash && sim_step_count(world_sim(d->world)) == at);
    rng_state = keep;
    ask(d, "ann", "{\"cmd\": \"resume\"}");
    run(d, 1000);
    char why[200] = "";
    ignore_ticks = true;
    CHECKF(first && same_state(first, d, why, sizeof why) && sim_hash(world_sim(d->world)) == h1,
           "%s", why);
    ignore_ticks = false;
    /* and the loaded world survives a crash: recovered, it is the state now */
    persist_mark(d->persist, d->world);
    char copy[300];
    tmpdir(copy, sizeof copy, "saved");
    copy_dir(dir, copy);
    physd *c = recover_copy(copy, false, &r, &m);
    CHECKF(c && same_state(d, c, why, sizeof why), "%s %s", m.text, why);
    physd_destroy(c);
    physd_destroy(first);
    physd_destroy(d);
}

static double mono_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + ts.tv_nsec * 1e-9;
}

/* until_ok retries a save (name) or a load (load) of client every 10 ms until it is
 * taken or the deadline passes; the time it was taken, or -1. */
static double until_ok(physd *d, const char *client, const char *name, bool load,
                       double deadline)
{
    persist_saved s;
    ph_msg m;
    struct timespec tick = {0, 10000000};
    while (mono_s() < deadline) {
        ph_err e = load ? persist_load(d, client, name, false, &s, &m)
                        : persist_save(d, client, name, &s, &m);
        if (e == PH_OK)
            return mono_s();
        CHECKF(e == PH_ELIMIT, "%s", m.text);
        nanosleep(&tick, NULL);
    }
    return -1;
}

/* One client saving as often as it may does not shut the others out: each client has its
 * own persistence.save_interval_s, and all together a quarter of it between two. */
static void test_saves_per_client(void)
{
    char dir[300];
    tmpdir(dir, sizeof dir, "fair");
    physd *d = build(dir, false, 0, true);
    if (!d)
        return;
    d->cfg->save_interval_s = 1.0;
    persist_saved s;
    ph_msg m;
    double t0 = mono_s();
    CHECKF(persist_save(d, "hog", "h", &s, &m) == PH_OK, "%s", m.text);
    CHECKF(persist_save(d, "hog", "h", &s, &m) == PH_ELIMIT && strstr(m.text, "per client"), "%s",
           m.text);
    CHECKF(persist_save(d, "ann", "a", &s, &m) == PH_ELIMIT && strstr(m.text, "all clients"),
           "%s", m.text);
    double ann = until_ok(d, "ann", "a", false, t0 + 0.9);
    CHECKF(ann >= t0 + 0.25 && ann < t0 + 0.9, "ann saved %.3f s after the hog", ann - t0);
    CHECKF(persist_save(d, "hog", "h", &s, &m) == PH_ELIMIT && strstr(m.text, "per client"), "%s",
           m.text); /* still inside its own interval */
    double bob = until_ok(d, "bob", "a", true, t0 + 0.99);
    CHECKF(bob >= ann + 0.25 && bob < t0 + 0.99, "bob loaded %.3f s after the hog", bob - t0);
    CHECK(until_ok(d, "hog", "h", false, t0 + 3) >= t0 + 1.0); /* its turn again */
    d->cfg->save_interval_s = 0; /* 0: no bound at all */
    for (int i = 0; i < 3; i++)
        CHECK(persist_save(d, "hog", "h", &s, &m) == PH_OK);
    physd_destroy(d);
}

static void test_names_and_limits(void)
{
    char dir[300];
    tmpdir(dir, sizeof dir, "names");
    physd *d = build(dir, false, 0, true);
    if (!d)
        return;
    const char *bad[] = {"", ".", "..", "../x", "a/b", "/etc/passwd", ".hidden", "a b", "x\n",
                         "snap-0000000001"};
    persist_saved s;
    ph_msg m;
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        char req[128];
        snprintf(req, sizeof req, "{\"cmd\": \"save\", \"name\": \"%s\"}", bad[i]);
        if (bad[i][0] == 'x') /* a raw newline is not JSON: straight to persist_save */
            CHECK(persist_save(d, "", bad[i], &s, &m) == PH_EINVAL);
        else if (bad[i][0])
            CHECKF(ask(d, "ann", req) == PH_EINVAL, "%s", bad[i]);
        CHECK(persist_save(d, "", bad[i][0] ? bad[i] : "a/b", &s, &m) == PH_EINVAL);
    }
    char long_name[80];
    memset(long_name, 'n', 65);
    long_name[65] = 0;
    CHECK(persist_save(d, "", long_name, &s, &m) == PH_EINVAL);
    long_name[64] = 0;
    CHECK(persist_save(d, "", long_name, &s, &m) == PH_OK);
    CHECK(ask(d, "ann", "{\"cmd\": \"load\", \"name\": \"../../etc\"}") == PH_EINVAL);
    CHECK(ask(d, "ann", "{\"cmd\": \"load\", \"name\": \"absent\"}") == PH_ENOTFOUND);
    /* persistence.max_saved bounds what clients can make the disk hold */
    d->cfg->max_saved = 3;
    CHECK(persist_save(d, "", "b", &s, &m) == PH_OK && persist_save(d, "", "c", &s, &m) == PH_OK);
    CHECKF(persist_save(d, "", "d", &s, &m) == PH_ELIMIT, "%s", m.text);
    CHECK(persist_save(d, "", "b", &s, &m) == PH_OK); /* replacing one is fine */
    CHECK(ask(d, "ann", "{\"cmd\": \"save\"}") == PH_ELIMIT);
    persist_entry e[8];
    size_t total;
    size_t n = persist_list(d->persist, e, 8, &total);
    CHECKF(n == total && total == 4, "%zu of %zu", n, total); /* 3 saved + 1 automatic */
    physd_destroy(d);
}

/* A snapshot of another config is refused, unless asked for. */
static void test_other_config_refused(void)
{
    char dir[300], path[400];
    tmpdir(dir, sizeof dir, "other");
    physd *d = build(dir, false, 0, true);
    if (!d)
        return;
    run(d, 20);
    persist_saved s;
    ph_msg m;
    CHECK(persist_save(d, "", "mine", &s, &m) == PH_OK);
    d->cfg->hash ^= 1; /* as if the config had changed */
    CHECK(persist_load(d, "", "mine", false, &s, &m) == PH_ESTATE && strstr(m.text, "config"));
    CHECK(persist_load(d, "", "mine", true, &s, &m) == PH_OK);
    snprintf(path, sizeof path, "%s/saved/mine.snap", dir);
    physd *e = bare();
    persist_start ps = {path, false, false, true, 99};
    e->cfg->hash ^= 1;
    CHECK(e && persist_open(e, &ps, &m) == PH_ESTATE);
    ps.ignore_config_hash = true;
    CHECK(e && persist_open(e, &ps, &m) == PH_OK && world_seed(e->world) == 99);
    physd_destroy(e);
    physd_destroy(d);
}

/* Paused at a scheduled step, the schedule's action runs before the step (main.c), and a
 * command at that step comes after it: replayed, the order must be the same (the
 * config sets RA to 40 at step 90; the client then sets it to 30). */
static void test_schedule_order_at_a_step(void)
{
    char dir[300], copy[300];
    tmpdir(dir, sizeof dir, "order");
    physd *d = build(dir, true, 0, true);
    if (!d)
        return;
    CHECK(ask(d, "ann", "{\"cmd\": \"pause\"}") == PH_OK);
    for (int i = 0; i < 90; i++)
        world_step(d->world, scheduled, d);
    world_run_schedule(d->world, scheduled, d); /* paused at a scheduled step */
    CHECK(sim_params(world_sim(d->world))->RA == 40);
    CHECK(ask(d, "ann", "{\"cmd\": \"set\", \"name\": \"RA\", \"value\": 30}") == PH_OK);
    tmpdir(copy, sizeof copy, "order");
    copy_dir(dir, copy);
    recover_result r;
    ph_msg m;
    physd *c = recover_copy(copy, false, &r, &m);
    char why[200] = "";
    CHECKF(c && same_state(d, c, why, sizeof why), "%s %s", m.text, why);
    CHECK(c && sim_params(world_sim(c->world))->RA == 30);
    physd_destroy(c);
    physd_destroy(d);
}

/* A paused world flooded with commands, each with an id of 60,000 bytes: time and steps
 * never rotate it, persistence.max_journal_mib (1 here) does, so no journal grows much
 * past 1 MiB (one of 2.3 GB made the daemon refuse to start: recovery reads 2 GiB at
 * most), and the chain still recovers to the live state. */
static void test_journal_size_bounded(void)
{
    char dir[300], copy[300], path[400];
    tmpdir(dir, sizeof dir, "flood");
    physd *d = build(dir, false, 0, true);
    if (!d)
        return;
    d->cfg->max_journal_mib = 1;
    CHECK(ask(d, "ann", "{\"cmd\": \"pause\"}") == PH_OK);
    static char req[61000];
    int n = snprintf(req, sizeof req, "{\"cmd\": \"set\", \"name\": \"SA\", \"value\": 30, \"id\": \"");
    memset(req + n, 'x', 60000);
    snprintf(req + n + 60000, sizeof req - (size_t)n - 60000, "\"}");
    for (int i = 0; i < 100; i++) { /* 6 MB of requests */
        CHECK(ask(d, "ann", req) == PH_OK);
        clock_s += 0.01;
        persist_tick(d, clock_s);
        /* A loop pass takes time too: the background writer finishes a generation's
         * snapshot before the next may begin, as it does between the daemon's passes. */
        usleep(5000);
    }
    persist_sync(d->persist);
    uint64_t last = recover_last_generation(dir);
    CHECKF(last >= 5, "%" PRIu64 " generations for 6 MB of journal at 1 MiB each", last);
    long most = 0;
    for (uint64_t g = 1; g <= last; g++) {
        snprintf(path, sizeof path, "%s/journal-%010" PRIu64 ".log", dir, g);
        long size = file_size(path);
        most = size > most ? size : most;
    }
    /* A generation begins once the last one's snapshot is written: what comes in
     * meanwhile overshoots the bound a little. */
    CHECKF(most > 0 && most < (2L << 20), "the largest journal holds %ld bytes", most);
    tmpdir(copy, sizeof copy, "flood");
    copy_dir(dir, copy);
    recover_result r;
    ph_msg m;
    physd *c = recover_copy(copy, false, &r, &m);
    char why[200] = "";
    CHECKF(c && same_state(d, c, why, sizeof why), "%s %s", m.text, why);
    physd_destroy(c);
    physd_destroy(d);
}

/* Each load begins a generation of its own: persistence.keep still bounds how many are
 * kept (25 loads in a row kept all 26 snapshots and journals). */
static void test_loads_keep_bounded(void)
{
    char dir[300];
    tmpdir(dir, sizeof dir, "loads");
    physd *d = build(dir, false, 0, true);
    if (!d)
        return;
    d->cfg->keep = 3;
    CHECK(ask(d, "ann", "{\"cmd\": \"pause\"}") == PH_OK);
    persist_saved s;
    ph_msg m;
    CHECKF(persist_save(d, "", "here", &s, &m) == PH_OK, "%s", m.text);
    for (int i = 0; i < 10; i++)
        CHECKF(persist_load(d, "", "here", false, &s, &m) == PH_OK, "%s", m.text);
    int snaps = 0, journals = 0;
    DIR *dd = opendir(dir);
    struct dirent *e;
    while (dd && (e = readdir(dd))) {
        snaps += !strncmp(e->d_name, "snap-", 5);
        journals += !strncmp(e->d_name, "journal-", 8);
    }
    if (dd)
        closedir(dd);
    CHECKF(snaps == 3 && journals == 3, "%d snapshots and %d journals kept, keep is 3", snaps,
           journals);
    physd_destroy(d);
}

/* The wall clock as this process reads it: `wall_ahead` seconds on while set, as a clock
 * read just before it was stepped back (NTP, an operator) reads from the new one. This
 * definition takes the place of libc's for the daemon's code linked in here. */
static volatile long wall_ahead;
int clock_gettime(clockid_t id, struct timespec *ts)
{
    int rc = (int)syscall(SYS_clock_gettime, id, ts);
    if (rc == 0 && id == CLOCK_REALTIME)
        ts->tv_sec += wall_ahead;
    return rc;
}

/* The wall clock stepped back an hour while the writer waits: under everysec the journal
 * is still synced within about a second. The writer's wait was on the wall clock, so a
 * step back held every sync off for the hour (durable_step stood still). */
static void test_everysec_survives_clock_step(void)
{
    char dir[300];
    tmpdir(dir, sizeof dir, "clock");
    physd *d = build(dir, false, 0, true);
    if (!d)
        return;
    CHECK(ask(d, "ann", "{\"cmd\": \"pause\"}") == PH_OK);
    wall_ahead = 3600;
    usleep(400000); /* the writer's next wait (every 250 ms) begins meanwhile */
    wall_ahead = 0;
    CHECK(ask(d, "ann", "{\"cmd\": \"set\", \"name\": \"SA\", \"value\": 33}") == PH_OK);
    world_step(d->world, scheduled, d);
    world_step(d->world, scheduled, d);
    persist_mark(d->persist, d->world);
    persist_status st;
    for (int i = 0; i < 30; i++) {
        persist_get_status(d->persist, &st);
        if (st.durable_step == 2)
            break;
        usleep(100000);
    }
    CHECKF(st.durable_step == 2, "3 s after a record at step 2, durable_step %" PRIu64,
           st.durable_step);
    physd_destroy(d);
}

/* The room a journal reserves ahead (fallocate, for the largest command) is given back
 * once a newer generation takes over: each journal left behind held 136 KiB of disk for
 * its few hundred bytes, for good (20 kept journals of 5 KB: 2.7 MB). */
static void test_old_journals_give_room_back(void)
{
    char dir[300], path[400];
    tmpdir(dir, sizeof dir, "room");
    physd *d = build(dir, true, 20, true);
    if (!d)
        return;
    CHECK(ask(d, "ann", "{\"cmd\": \"pause\"}") == PH_OK);
    for (int i = 0; i < 10; i++) {
        CHECK(ask(d, "ann", "{\"cmd\": \"set\", \"name\": \"SA\", \"value\": 33}") == PH_OK);
        for (int k = 0; k < 20; k++)
            world_step(d->world, scheduled, d);
        persist_mark(d->persist, d->world);
        clock_s += 0.01;
        persist_tick(d, clock_s);
        usleep(20000); /* the writer's snapshot, before the next generation may begin */
    }
    usleep(500000); /* the writer takes up the journals left behind */
    uint64_t last = recover_last_generation(dir);
    CHECKF(last >= 6, "%" PRIu64 " generations", last);
    for (uint64_t g = 1; g < last; g++) {
        snprintf(path, sizeof path, "%s/journal-%010" PRIu64 ".log", dir, g);
        struct stat st;
        if (stat(path, &st) != 0)
            continue;
        CHECKF((long long)st.st_blocks * 512 <= ((long long)st.st_size + 4095) / 4096 * 4096 + 4096,
               "journal %" PRIu64 " of %lld bytes holds %lld on disk", g, (long long)st.st_size,
               (long long)st.st_blocks * 512);
    }
    physd_destroy(d);
}

/* Removals of a path ending so, counted (this definition takes the place of libc's for
 * the daemon's code linked in here: create_new removes what is in a new file's place). */
static const char *unlink_watch;
static int unlink_seen;
int unlink(const char *path)
{
    size_t n = strlen(path), k = unlink_watch ? strlen(unlink_watch) : 0;
    if (k && n >= k && !strcmp(path + n - k, unlink_watch))
        unlink_seen++;
    return (int)syscall(SYS_unlink, path);
}

/* A generation due whose journal cannot be made (here a directory in its place; a full
 * disk or no inode left live) is tried again after a pause, as a broken journal is, not
 * at every pass of the loop: each try copies the whole world, and live the model went
 * from 9,400 to 2,900 steps/s while it lasted. The journal goes on meanwhile, and once
 * the name is free the generation begins. */
static void test_failed_rotation_waits(void)
{
    char dir[300], path[400];
    tmpdir(dir, sizeof dir, "rot");
    physd *d = build(dir, true, 20, true);
    if (!d)
        return;
    CHECK(ask(d, "ann", "{\"cmd\": \"pause\"}") == PH_OK);
    snprintf(path, sizeof path, "%s/journal-%010d.log", dir, 2);
    CHECK(mkdir(path, 0700) == 0);
    for (int k = 0; k < 25; k++)
        world_step(d->world, scheduled, d);
    unlink_watch = "/journal-0000000002.log", unlink_seen = 0;
    clock_s = mono_s();
    for (int i = 0; i < 200; i++) { /* 2 s of passes */
        clock_s += 0.01;
        persist_tick(d, clock_s);
    }
    CHECKF(unlink_seen >= 1 && unlink_seen <= 2, "a rotation tried %d times in 2 s", unlink_seen);
    CHECK(ask(d, "ann", "{\"cmd\": \"set\", \"name\": \"SA\", \"value\": 33}") == PH_OK);
    rmdir(path);
    clock_s = mono_s() + 6;
    persist_tick(d, clock_s);
    usleep(100000);
    persist_status st;
    persist_get_status(d->persist, &st);
    CHECKF(st.generation == 2, "generation %" PRIu64 " once the name is free", st.generation);
    unlink_watch = NULL;
    physd_destroy(d);
}

/* ---- the journal's reader, in memory -------------------------------------------------- */

/* jbuf: a journal laid out in memory. */
typedef struct {
    uint8_t *p;
    size_t len, cap;
} jbuf;

static void jput(jbuf *b, const void *q, size_t n)
{
    if (b->len + n > b->cap) {
        b->cap = (b->len + n) * 2;
        b->p = realloc(b->p, b->cap);
    }
    memcpy(b->p + b->len, q, n);
    b->len += n;
}

static void jheader(jbuf *b)
{
    journal_header h = {1, 0, 0, 7, 9, false, 0};
    uint8_t head[JOURNAL_HEADER_BYTES];
    journal_header_write(&h, head);
    b->len = 0;
    jput(b, head, sizeof head);
}

/* jrecord appends a record of kind k (a mark, a command...) with data of n bytes. */
static void jrecord(jbuf *b, int kind, uint64_t ticks, const char *data, size_t n)
{
    journal_record r = {(journal_kind)kind, ticks, ticks, 0, "ann", 3, data, n, 0, 0};
    uint8_t rec[4096];
    size_t size = journal_record_size(3, n);
    journal_record_write(&r, rec);
    jput(b, rec, size);
}

/* jbig appends a command record whose data is n bytes (a large id), built on the heap. */
static void jbig(jbuf *b, uint64_t ticks, size_t n)
{
    char *data = malloc(n);
    uint8_t *rec = malloc(journal_record_size(3, n));
    if (!data || !rec)
        abort();
    memset(data, 'x', n);
    journal_record r = {JOURNAL_COMMAND, ticks, ticks, 0, "ann", 3, data, n, 0, 0};
    journal_record_write(&r, rec);
    jput(b, rec, journal_record_size(3, n));
    free(data), free(rec);
}

/* A record of 16 MiB (a command with an id of max_message_bytes at its largest) has a
 * length whose top byte is 1: a search shortcut that refused every top byte read it as
 * torn, last, and cut an acknowledged command. */
static void test_largest_record_is_whole(void)
{
    jbuf b = {0};
    jheader(&b);
    jrecord(&b, JOURNAL_MARK, 1, NULL, 0);
    jbig(&b, 2, (16u << 20) + 1000); /* a body of 16 MiB and more: its top byte is 1 */
    journal_scan s;
    journal_read(b.p, b.len, NULL, NULL, &s);
    CHECKF(s.end == JOURNAL_CLEAN && s.good == b.len, "end %d at %zu of %zu: %s", s.end, s.good,
           b.len, s.why.text);
    jrecord(&b, JOURNAL_MARK, 3, NULL, 0);
    journal_read(b.p, b.len, NULL, NULL, &s);
    CHECKF(s.end == JOURNAL_CLEAN && s.good == b.len, "then a mark: end %d: %s", s.end, s.why.text);
    free(b.p);
}

static void jnoise(jbuf *b, size_t n, bool zeros)
{
    for (size_t i = 0; i < n; i++) {
        uint8_t c = zeros ? 0 : (uint8_t)draw(256);
        jput(b, &c, 1);
    }
}

/* whole_at: the oracle, by brute force: a record laid out at `at` whose checksum holds
 * (journal.c's definition, any kind). */
static bool whole_at(const uint8_t *p, size_t len, size_t at)
{
    if (len - at < JOURNAL_RECORD_HEAD)
        return false;
    size_t n = (size_t)snap_get_le(p + at, 4);
    if (n < JOURNAL_RECORD_FIXED + 6 || n > JOURNAL_MAX_RECORD || n > len - at - 8)
        return false;
    const uint8_t *q = p + at + 8;
    size_t cl = (size_t)snap_get_le(q + 21, 2);
    if (cl > n - 27 || snap_get_le(q + 23 + cl, 4) != n - 27 - cl)
        return false;
    return (uint32_t)snap_get_le(p + at + 4, 4) == snap_crc(snap_crc(0, p + at, 4), q, n);
}

/* Damage in the middle of a journal, of any size, is damage wherever a whole record
 * follows it, however far on: 16 KiB of random bytes before 20 MiB of marks (cut as a
 * torn tail: the search's budget went on the claimed bodies of random lengths), a zero
 * hole of 1.1 MiB (past the search's 1 MiB window). Nothing whole after it: a torn
 * tail, cut, even with 4 MiB of noise to search. */
static void test_middle_damage_any_size(void)
{
    static const struct {
        size_t bytes, marks;
        bool zeros;
    } damage[] = {{1, 1, false},     {7, 1, true},        {512, 1000, false},
                 {16384, 1, false}, {16384, 600000, false}, {1100 << 10, 1, true},
                 {3u << 20, 2, false}};
    jbuf b = {0};
    for (size_t k = 0; k < sizeof damage / sizeof *damage; k++) {
        jheader(&b);
        for (int i = 0; i < 14; i++)
            jrecord(&b, JOURNAL_MARK, (uint64_t)i, NULL, 0);
        size_t bad = b.len;
        jnoise(&b, damage[k].bytes, damage[k].zeros);
        jrecord(&b, JOURNAL_COMMAND, 100, "\x81\xa3" "cmd\xa5pause", 11);
        for (size_t i = 0; i < damage[k].marks; i++)
            jrecord(&b, JOURNAL_MARK, 100, NULL, 0);
        journal_scan s;
        journal_read(b.p, b.len, NULL, NULL, &s);
        CHECKF(s.end == JOURNAL_CORRUPT && s.good == bad && strstr(s.why.text, "damaged record"),
               "%zu %s bytes before %zu marks (%zu bytes): end %d at %zu: %s", damage[k].bytes,
               damage[k].zeros ? "zero" : "random", damage[k].marks, b.len, s.end, s.good,
               s.why.text);
    }
    jheader(&b);
    jrecord(&b, JOURNAL_MARK, 1, NULL, 0);
    size_t good = b.len;
    jnoise(&b, 4u << 20, false);
    double t0 = mono_s();
    journal_scan s;
    journal_read(b.p, b.len, NULL, NULL, &s);
    double took = mono_s() - t0;
    CHECKF(s.end == JOURNAL_TORN && s.good == good, "4 MiB of noise: end %d: %s", s.end,
           s.why.text);
    CHECKF(took < 2.0, "searching 4 MiB took %.2f s", took);
    free(b.p);
}

/* The search against the oracle: short journals whose tails mix noise, zeros, records
 * with a bad checksum, records claiming more than is there and, in half of them, a whole
 * record somewhere: CORRUPT exactly when a whole record starts after the first bad one. */
static void test_search_matches_brute_force(void)
{
    jbuf b = {0};
    int corrupt = 0, torn = 0;
    for (int t = 0; t < 400; t++) {
        jheader(&b);
        for (uint32_t i = draw(4); i > 0; i--)
            jrecord(&b, JOURNAL_MARK, i, NULL, 0);
        size_t bad = b.len;
        for (uint32_t parts = 1 + draw(8); parts > 0; parts--) {
            size_t at = b.len;
            switch (draw(5)) {
            case 0:
                jnoise(&b, draw(3000), false);
                break;
            case 1:
                jnoise(&b, draw(300), true);
                break;
            case 2: /* a record with a flipped bit */
                jrecord(&b, JOURNAL_COMMAND, 5, "abcdefgh", draw(9));
                b.p[at + draw((uint32_t)(b.len - at))] ^= (uint8_t)(1u << draw(8));
                break;
            case 3: /* a length claiming up to 64 KiB more than follows */
                jrecord(&b, JOURNAL_MARK, 5, NULL, 0);
                snap_put_le(b.p + at, 27 + draw(65536), 4);
                break;
            default:
                if (at > bad && draw(2)) /* a whole record after the damage */
                    jrecord(&b, draw(2) ? JOURNAL_MARK : 9, 6, "xy", draw(3));
                else
                    jnoise(&b, 1 + draw(40), false);
                break;
            }
        }
        if (b.len == bad)
            jnoise(&b, 1, false);
        journal_scan s;
        journal_read(b.p, b.len, NULL, NULL, &s);
        if (s.good != bad) /* the noise happened to start with a record: not this case's */
            continue;
        bool whole = false;
        for (size_t at = s.good + 1; at < b.len && !whole; at++)
            whole = whole_at(b.p, b.len, at);
        bool unknown = s.end == JOURNAL_CORRUPT && strstr(s.why.text, "unknown kind");
        CHECKF(unknown || s.end == (whole ? JOURNAL_CORRUPT : JOURNAL_TORN),
               "trial %d (%zu bytes, bad at %zu): end %d, a whole record after it: %d: %s", t,
               b.len, bad, s.end, whole, s.why.text);
        corrupt += s.end == JOURNAL_CORRUPT, torn += s.end == JOURNAL_TORN;
    }
    CHECKF(corrupt > 50 && torn > 50, "%d corrupt, %d torn", corrupt, torn);
    free(b.p);
}

/* ---- what recovery must not do quietly ---------------------------------------------- */

/* last_record: the last good record of a journal file (its ticks, step, schedule). */
static bool keep_last(void *ctx, const journal_record *r)
{
    *(journal_record *)ctx = *r;
    return true;
}

static long append_record(const char *path, int kind, int64_t dticks, int64_t dstep,
                          const char *msgpack, size_t n)
{
    file_data f;
    ph_msg m;
    if (file_read(path, "journal", (size_t)1 << 30, &f, &m))
        return -1;
    journal_record last = {0}, r;
    journal_scan s;
    journal_read((const uint8_t *)f.data, f.len, keep_last, &last, &s);
    file_free(&f);
    r = (journal_record){(journal_kind)kind, last.ticks + (uint64_t)dticks,
                         last.step + (uint64_t)dstep, last.schedule_next, "eve", 3, msgpack, n,
                         0, 0};
    uint8_t rec[512];
    journal_record_write(&r, rec);
    int fd = open(path, O_WRONLY | O_APPEND);
    ssize_t w = fd >= 0 ? write(fd, rec, journal_record_size(3, n)) : -1;
    if (fd >= 0)
        close(fd);
    return w > 0 ? file_size(path) : -1;
}

/* A paused world with a few commands, copied as a kill -9 would leave it. */
static physd *small_live(char *dir, size_t cap, const char *what)
{
    tmpdir(dir, cap, what);
    physd *d = build(dir, true, 0, true);
    if (!d)
        return NULL;
    CHECK(ask(d, "ann", "{\"cmd\": \"pause\"}") == PH_OK);
    run(d, 40);
    CHECK(ask(d, "ann", "{\"cmd\": \"attract\", \"x\": 5, \"y\": 5}") == PH_OK);
    persist_mark(d->persist, d->world);
    return d;
}

/* A record whose checksum holds but whose kind is unknown, one that goes back in time,
 * a command that replay refuses, and records at a step the replay is not at: each stops
 * the start, naming the file and the offset, and cuts nothing (the first was cut as "a
 * partial or damaged last record", the others started with a warning, the third and the
 * last writing a new generation from a state the journal never recorded);
 * --recover-truncate accepts each. */
static void test_bad_records_refused(void)
{
    static const struct {
        int kind;
        int64_t dticks, dstep;
        const char *data;
        size_t n;
        const char *says;
    } bad[] = {
        {9, 0, 0, "", 0, "unknown kind 9"},
        {JOURNAL_COMMAND, -10, -10, "\x81\xa3" "cmd\xa5pause", 11, "out of order"},
        {JOURNAL_COMMAND, 0, 0, "\x83\xa3" "cmd\xa7" "attract\xa1x\xd0\xce\xa1y\xd0\xce", 21,
         "refused on replay"},
        {JOURNAL_COMMAND, 0, 5, "\x81\xa3" "cmd\xa5pause", 11, "says step"},
        {JOURNAL_MARK, 3, -1, "", 0, "says step"},
    };
    char dir[300];
    physd *d = small_live(dir, sizeof dir, "records");
    if (!d)
        return;
    for (size_t k = 0; k < sizeof bad / sizeof *bad; k++) {
        char copy[300], path[400];
        tmpdir(copy, sizeof copy, "records");
        copy_dir(dir, copy);
        snprintf(path, sizeof path, "%s/journal-%010" PRIu64 ".log", copy, (uint64_t)1);
        long size = append_record(path, bad[k].kind, bad[k].dticks, bad[k].dstep, bad[k].data,
                                  bad[k].n);
        CHECK(size > 0);
        recover_result r;
        ph_msg m = {""};
        physd *c = recover_copy(copy, false, &r, &m);
        CHECKF(!c && strstr(m.text, bad[k].says) && strstr(m.text, "journal-0000000001.log") &&
               strstr(m.text, "offset") && strstr(m.text, "--recover-truncate"),
               "case %zu: %s", k, m.text);
        CHECKF(file_size(path) == size, "case %zu: the journal was cut", k);
        physd_destroy(c);
        c = recover_copy(copy, true, &r, &m);
        CHECKF(c != NULL, "case %zu with --recover-truncate: %s", k, m.text);
        physd_destroy(c);
    }
    physd_destroy(d);
}

/* start_on opens a daemon on dir as main.c would (another dir is another config text:
 * the hash is ignored); its error. */
static ph_err start_on(const char *dir, bool truncate, ph_msg *m)
{
    char text[2048];
    snprintf(text, sizeof text, config_fmt, dir, "always", 0);
    cfg_t *c = cfg_parse(text, strlen(text), "persist_test", ".", m);
    physd *d = c ? physd_create(c, 0x1234567800000000ull, m) : NULL;
    if (!d)
        return PH_ENOMEM;
    persist_start ps = {NULL, true, truncate, false, 0};
    ph_err e = persist_open(d, &ps, m);
    if (!e)
        e = persist_begin(d, m);
    physd_destroy(d);
    return e;
}

/* A load begins generation 2; its snapshot then damaged, no chain reaches the state
 * after the load (the journal of 2 does not continue 1): the start is refused, naming
 * the journal, and changes nothing (it came back at the state before the load, with a
 * warning, and wrote generation 3 over the loss); --recover-truncate accepts it. */
static void test_unreachable_load_refused(void)
{
    char dir[300], copy[300], path[400];
    physd *d = small_live(dir, sizeof dir, "loadchain");
    if (!d)
        return;
    persist_saved sv;
    ph_msg m;
    CHECKF(persist_save(d, "", "s", &sv, &m) == PH_OK, "%s", m.text);
    run(d, 10);
    CHECKF(persist_load(d, "", "s", false, &sv, &m) == PH_OK, "%s", m.text);
    CHECK(ask(d, "ann", "{\"cmd\": \"attract\", \"x\": 20, \"y\": 20}") == PH_OK);
    run(d, 7);
    persist_mark(d->persist, d->world);
    uint64_t last = recover_last_generation(dir);
    CHECK(last == 2);
    tmpdir(copy, sizeof copy, "loadchain");
    copy_dir(dir, copy);
    snprintf(path, sizeof path, "%s/snap-%010" PRIu64 ".snap", copy, last);
    long size = file_size(path);
    int fd = open(path, O_RDWR);
    unsigned char byte = 0;
    CHECK(pread(fd, &byte, 1, size / 2) == 1);
    byte ^= 0xff;
    CHECK(pwrite(fd, &byte, 1, size / 2) == 1);
    close(fd);
    recover_result r;
    physd *c = recover_copy(copy, false, &r, &m);
    CHECKF(!c && strstr(m.text, "journal-0000000002.log") && strstr(m.text, "begun by a load") &&
           strstr(m.text, "--recover-truncate"), "%s", m.text);
    physd_destroy(c);
    CHECKF(start_on(copy, false, &m) == PH_ESTATE && strstr(m.text, "the chain ends") &&
           strstr(m.text, "records; --recover-truncate"), "%s", m.text);
    CHECKF(recover_last_generation(copy) == last, "the refused start made generation %" PRIu64,
           recover_last_generation(copy));
    CHECKF(start_on(copy, true, &m) == PH_OK, "%s", m.text);
    CHECK(recover_last_generation(copy) == last + 1);
    physd_destroy(d);
}

/* count_warnings runs recovery of dir with stderr in a file; the WARN lines it logged. */
static int count_warnings(const char *dir, recover_result *r, ph_msg *m, physd **out)
{
    char log[400];
    snprintf(log, sizeof log, "%s.log", dir);
    fflush(stderr);
    int saved = dup(2), fd = open(log, O_WRONLY | O_CREAT | O_TRUNC, 0600);
    dup2(fd, 2);
    close(fd);
    *out = recover_copy(dir, false, r, m);
    fflush(stderr);
    dup2(saved, 2);
    close(saved);
    FILE *f = fopen(log, "r");
    char line[1024];
    int n = 0;
    while (f && fgets(line, sizeof line, f))
        n += strstr(line, " WARN ") != NULL;
    if (f)
        fclose(f);
    return n;
}

/* Generation numbers are 10 digits and nothing else: snap--000000001.snap (sscanf's %llu
 * read it as 2^64 - 1, the next generation wrapped to 0 and recovery came back 30 steps
 * short) and its like are ignored with a warning; thousands of stray files are sorted
 * and tried with a few warnings, not one each. */
static void test_generation_names(void)
{
    static const char *const odd[] = {"snap--000000001.snap", "snap-+000000001.snap",
                                      "snap- 000000001.snap", "snap-00000000001.snap",
                                      "snap-000000001.snap",  "snap-00000000x1.snap"};
    char dir[300], copy[300], from[400], to[400];
    physd *d = small_live(dir, sizeof dir, "names");
    if (!d)
        return;
    tmpdir(copy, sizeof copy, "names");
    copy_dir(dir, copy);
    snprintf(from, sizeof from, "%s/snap-%010d.snap", copy, 1);
    for (size_t k = 0; k < sizeof odd / sizeof *odd; k++) {
        snprintf(to, sizeof to, "%s/%s", copy, odd[k]);
        copy_file(from, to, -1);
    }
    CHECKF(recover_last_generation(copy) == 1, "last generation %" PRIu64,
           recover_last_generation(copy));
    uint64_t g = 0;
    CHECK(recover_gen_of("journal-0000000042.log", "journal", "log", &g) && g == 42);
    CHECK(!recover_gen_of("journal-0000000042.snap", "journal", "log", &g));
    recover_result r;
    ph_msg m;
    physd *c = recover_copy(copy, false, &r, &m);
    char why[200] = "";
    CHECKF(c && same_state(d, c, why, sizeof why), "%s %s", m.text, why);
    physd_destroy(c);
    CHECKF(start_on(copy, false, &m) == PH_OK && recover_last_generation(copy) == 2, "%s: %" PRIu64,
           m.text, recover_last_generation(copy));
    /* 3,000 empty snapshots after the real ones, 3,000 names with a sign */
    tmpdir(copy, sizeof copy, "names");
    copy_dir(dir, copy);
    for (int i = 0; i < 6000; i++) {
        snprintf(to, sizeof to, i < 3000 ? "%s/snap-%010d.snap" : "%s/snap-+%09d.snap", copy,
                 i < 3000 ? 100 + i : i);
        close(open(to, O_WRONLY | O_CREAT, 0600));
    }
    double t0 = mono_s();
    int warnings = count_warnings(copy, &r, &m, &c);
    double took = mono_s() - t0;
    CHECKF(c && r.generation == 1, "%s", m.text);
    CHECKF(warnings <= 12, "%d warnings", warnings);
    CHECKF(took < 2.0, "recovery past 6,000 stray files took %.2f s", took);
    physd_destroy(c);
    physd_destroy(d);
}

static const tcase cases[] = {
    {"loads_keep_bounded", test_loads_keep_bounded},
    {"journal_size_bounded", test_journal_size_bounded},
    {"schedule_order_at_a_step", test_schedule_order_at_a_step},
    {"copies_recover_exactly", test_copies_recover_exactly},
    {"copies_recover_everysec", test_copies_recover_everysec},
    {"cut_last_record_everywhere", test_cut_last_record_everywhere},
    {"middle_damage_refused", test_middle_damage_refused},
    {"bad_snapshot_falls_back", test_bad_snapshot_falls_back},
    {"save_load_same_future", test_save_load_same_future},
    {"names_and_limits", test_names_and_limits},
    {"saves_per_client", test_saves_per_client},
    {"other_config_refused", test_other_config_refused},
    {"middle_damage_any_size", test_middle_damage_any_size},
    {"largest_record_is_whole", test_largest_record_is_whole},
    {"search_matches_brute_force", test_search_matches_brute_force},
    {"bad_records_refused", test_bad_records_refused},
    {"unreachable_load_refused", test_unreachable_load_refused},
    {"generation_names", test_generation_names},
    {"failed_rotation_waits", test_failed_rotation_waits},
    {"everysec_survives_clock_step", test_everysec_survives_clock_step},
    {"old_journals_give_room_back", test_old_journals_give_room_back},
    {NULL, NULL},
};

int main(int argc, char **argv)
{
    snprintf(base, sizeof base, "/tmp/persist_test-XXXXXX");
    if (!mkdtemp(base))
        return 2;
    int rc = tcase_main(cases, argc, argv);
    if (!getenv("KEEP")) {
        char cmd[300];
        snprintf(cmd, sizeof cmd, "rm -rf '%s'", base);
        if (system(cmd) != 0)
            fprintf(stderr, "could not remove %s\n", base);
    }
    return rc;
}
