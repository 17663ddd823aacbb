/* persist_bench.c - what persistence costs, printed as JSON lines (not a test):
 *   the loop's stall to take a snapshot (persist_tick when a generation begins: the
 *   copy into the memory of the last one, the new journal; checksums and the write are
 *   the background thread's), its size, the copy into fresh memory (what a save pays:
 *   a page fault per 4 KiB), the checksums and the write;
 *   the recovery time of 100,000 journaled steps (steps, a blob analysis every 10, a
 *   marker every 100, a command every 1,000) from the snapshot before them.
 * At paper scale (9,380 particles on 256x256) and at 10^6 particles on 2048x2048.
 * Usage: persist_bench [DIR] [--quick]   (DIR: where the data directories go, /tmp) */
#include "cmd.h"
#include "persist.h"
#include "recover.h"

#include <cjson/cJSON.h>
#include <inttypes.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + ts.tv_nsec * 1e-9;
}

/* cpu_s: this thread's CPU time, which a preemption by another process does not add to
 * (the machine is shared: the wall-clock stall also counts waits for a core). */
static double cpu_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
    return ts.tv_sec + ts.tv_nsec * 1e-9;
}

static char text[4096];

/* build makes the world of core_bench's scenarios: n particles in a disc of density 0.5
 * at the centre of a side x side box, oscillatory, pID 0.05; lockstep. */
static physd *build(const char *dir, int side, uint32_t n, int every_steps, bool begin)
{
    if (dir)
        snprintf(text, sizeof text,
                 "{\"seed\": 1, \"params\": {\"oscillatory\": true, \"pID\": 0.05},"
                 " \"arena\": {\"width\": %d, \"height\": %d},"
                 " \"setup\": [{\"cmd\": \"place\", \"n\": %u, \"where\": \"shape\","
                 " \"shape\": \"disc\", \"x\": %g, \"y\": %g, \"r\": %.17g}],"
                 " \"run\": {\"mode\": \"running\", \"rate\": 0}, \"telemetry\": {\"enabled\": false},"
                 " \"commands\": {\"max_particles\": 4000000},"
                 " \"persistence\": {\"dir\": \"%s\", \"snapshot_every_s\": 0,"
                 " \"snapshot_every_steps\": %d, \"mark_s\": 1000, \"keep\": 2}}",
                 side, side, n, side / 2.0, side / 2.0, sqrt(2.0 * n / M_PI) + 1, dir,
                 every_steps);
    ph_msg m;
    cfg_t *c = cfg_parse(text, strlen(text), "persist_bench", ".", &m);
    physd *d = c ? physd_create(c, 1, &m) : NULL;
    if (d && !dir)
        d->cfg->data_dir[0] = 0;
    persist_start ps = {NULL, false, false, false, 0};
    if (!d || persist_open(d, &ps, &m) || (begin && persist_begin(d, &m))) {
        fprintf(stderr, "persist_bench: %s\n", m.text);
        exit(1);
    }
    return d;
}

static void ask(physd *d, const char *json)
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
    msgpack_unpack_next(&u, sb.data, sb.size, &off);
    proto_reply r;
    proto_error e;
    proto_reply_init(&r);
    cmd_run(d, CMD_FROM_CLIENT, "bench", &u.data, &r, &e);
    proto_reply_destroy(&r);
    msgpack_unpacked_destroy(&u);
    msgpack_sbuffer_destroy(&sb);
}

static long file_size(const char *path)
{
    struct stat st;
    return stat(path, &st) == 0 ? (long)st.st_size : -1;
}

/* stalls times persist_tick at each of `rounds` generations begun every `every` steps. */
static void stalls(const char *base, const char *name, int side, uint32_t n, int every, int rounds)
{
    char dir[512];
    snprintf(dir, sizeof dir, "%s/persist_bench-%s-%d", base, name, (int)getpid());
    physd *d = build(dir, side, n, every, true);
    double worst = 0, sum = 0, ser = 0, all[64] = {0}, cpu_worst = 0;
    int seen = 0;
    persist_status st;
    for (int i = 0; seen < rounds; i++) {
        world_step(d->world, NULL, NULL);
        persist_get_status(d->persist, &st);
        uint64_t g = st.generation;
        double t0 = now_s(), c0 = cpu_s();
        persist_tick(d, t0);
        double dt = now_s() - t0, dc = cpu_s() - c0;
        persist_get_status(d->persist, &st);
        if (st.generation != g) {
            all[seen % 64] = dt;
            seen++;
            sum += dt;
            worst = dt > worst ? dt : worst;
            cpu_worst = dc > cpu_worst ? dc : cpu_worst;
            usleep(200000); /* let the writer finish: the next stall alone on the CPU */
        }
    }
    int kept = seen < 64 ? seen : 64;
    for (int i = 1; i < kept; i++) /* few: insertion sort, for the median */
        for (int k = i; k > 0 && all[k - 1] > all[k]; k--) {
            double t = all[k];
            all[k] = all[k - 1], all[k - 1] = t;
        }
    snap_buf b;
    double t0 = now_s();
    persist_snapshot(d, 0, &b); /* the copy into fresh memory, as a save makes it */
    ser = now_s() - t0;
    t0 = now_s();
    snap_seal(&b); /* what the thread adds: checksums */
    double seal = now_s() - t0;
    t0 = now_s();
    char path[600];
    snprintf(path, sizeof path, "%s/bench.snap", dir);
    ph_msg m;
    persist_write_file(path, &b, &m);
    double write = now_s() - t0;
    snap_buf_free(&b);
    printf("{\"bench\": \"snapshot_%s\", \"particles\": %u, \"side\": %d, \"rounds\": %d, "
           "\"loop_stall_ms_mean\": %.3f, \"loop_stall_ms_median\": %.3f, "
           "\"loop_stall_ms_max\": %.3f, \"loop_stall_cpu_ms_max\": %.3f, "
           "\"copy_into_fresh_memory_ms\": %.3f, \"checksums_ms\": %.3f, "
           "\"write_fsync_rename_ms\": %.3f, \"bytes\": %ld}\n",
           name, n, side, rounds, sum / rounds * 1e3, all[kept / 2] * 1e3, worst * 1e3,
           cpu_worst * 1e3, ser * 1e3, seal * 1e3,
           write * 1e3, file_size(path));
    fflush(stdout);
    physd_destroy(d);
    snprintf(path, sizeof path, "rm -rf '%s'", dir);
    if (system(path) != 0)
        fprintf(stderr, "persist_bench: could not remove %s\n", dir);
}

/* recovery journals `steps` steps after a snapshot and times their recovery. */
static void recovery(const char *base, const char *name, int side, uint32_t n, int steps)
{
    char dir[512], cmd[600];
    snprintf(dir, sizeof dir, "%s/persist_bench-rec-%s-%d", base, name, (int)getpid());
    physd *d = build(dir, side, n, 0, true);
    double t0 = now_s();
    for (int i = 1; i <= steps; i++) {
        world_step(d->world, NULL, NULL);
        if (i % 10 == 0)
            world_blobs_now(d->world);
        if (i % 100 == 0)
            persist_mark(d->persist, d->world);
        if (i % 1000 == 0) {
            snprintf(cmd, sizeof cmd, "{\"cmd\": \"attract\", \"x\": %d, \"y\": %d}",
                     (i / 1000 * 37) % side, (i / 1000 * 53) % side);
            ask(d, cmd);
        }
    }
    double live = now_s() - t0;
    uint64_t hash = sim_hash(world_sim(d->world));
    persist_close(d->persist);
    d->persist = NULL;
    physd_destroy(d);
    char jpath[600];
    snprintf(jpath, sizeof jpath, "%s/journal-0000000001.log", dir);
    long jbytes = file_size(jpath);
    physd *r = build(NULL, side, n, 0, false);
    recover_opts o = {false, false, false, true, false, false};
    recover_result res;
    ph_msg m;
    t0 = now_s();
    ph_err e = recover_run(r, dir, &o, &res, &m);
    double took = now_s() - t0;
    printf("{\"bench\": \"recovery_%s\", \"particles\": %u, \"side\": %d, \"journaled_steps\": %d,"
           " \"records\": %" PRIu64 ", \"journal_bytes\": %ld, \"live_s\": %.2f,"
           " \"recovery_s\": %.2f, \"same_hash\": %s}\n",
           name, n, side, steps, res.records, jbytes, live, took,
           !e && sim_hash(world_sim(r->world)) == hash ? "true" : "false");
    fflush(stdout);
    physd_destroy(r);
    snprintf(cmd, sizeof cmd, "rm -rf '%s'", dir);
    if (system(cmd) != 0)
        fprintf(stderr, "persist_bench: could not remove %s\n", dir);
}

int main(int argc, char **argv)
{
    const char *base = "/tmp";
    bool quick = false;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--quick"))
            quick = true;
        else
            base = argv[i];
    }
    stalls(base, "paper", 256, 9380, 50, quick ? 5 : 40);
    stalls(base, "1M", 2048, 1000000, 2, quick ? 2 : 5);
    recovery(base, "paper", 256, 9380, quick ? 10000 : 100000);
    return 0;
}
