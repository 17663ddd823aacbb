/* persist_seeds.c - writes the seed corpora of fuzz_snapshot and fuzz_journal: the
 * snapshots and journals of a small world that placed, moved and removed stimuli,
 * changed parameters and telemetry settings, stepped and analysed its blobs, in the
 * formats of msgs/SNAPSHOT.md. Run by hand when a format changes:
 *   persist_seeds tests/fuzz/corpus */
#include "cmd.h"
#include "persist.h"

#include <cjson/cJSON.h>
#include <dirent.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

static void ask(physd *d, const char *client, const char *json)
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
    if (msgpack_unpack_next(&u, sb.data, sb.size, &off) == MSGPACK_UNPACK_SUCCESS) {
        proto_reply r;
        proto_error e;
        proto_reply_init(&r);
        if (cmd_run(d, CMD_FROM_CLIENT, client, &u.data, &r, &e))
            fprintf(stderr, "refused: %s: %s\n", json, e.msg.text);
        proto_reply_destroy(&r);
    }
    msgpack_unpacked_destroy(&u);
    msgpack_sbuffer_destroy(&sb);
}

static void steps(physd *d, int n)
{
    for (int i = 0; i < n; i++) {
        world_step(d->world, NULL, NULL);
        if (sim_step_count(world_sim(d->world)) % 5 == 0)
            world_blobs_now(d->world);
    }
    persist_mark(d->persist, d->world);
}

static void copy(const char *from, const char *to)
{
    FILE *in = fopen(from, "rb"), *out = in ? fopen(to, "wb") : NULL;
    char buf[65536];
    size_t n;
    while (out && (n = fread(buf, 1, sizeof buf, in)) > 0)
        fwrite(buf, 1, n, out);
    if (in)
        fclose(in);
    if (out)
        fclose(out);
}

/* open_world starts a daemon in memory on the config text, with its data directory. */
static physd *open_world(const char *text)
{
    ph_msg m;
    cfg_t *c = cfg_parse(text, strlen(text), "seeds", ".", &m);
    physd *d = c ? physd_create(c, 0, &m) : NULL;
    persist_start ps = {NULL, false, false, false, 0};
    if (!d || persist_open(d, &ps, &m) || persist_begin(d, &m)) {
        fprintf(stderr, "persist_seeds: %s\n", m.text);
        exit(1);
    }
    return d;
}

/* strips_seed saves a world on the strips scheduler, whose SIMS section is longer. */
static int strips_seed(const char *dir, const char *corpus)
{
    char text[512], from[512], to[512];
    snprintf(text, sizeof text,
             "{\"arena\": {\"width\": 32, \"height\": 32}, \"params\": {\"oscillatory\": true},"
             "\"setup\": [{\"cmd\": \"add_blob\", \"x\": 16, \"y\": 16, \"n\": 80}], "
             "\"telemetry\": {\"enabled\": false}, \"run\": {\"mode\": \"lockstep\", "
             "\"scheduler\": \"strips\"}, \"persistence\": {\"dir\": \"%s\"}}", dir);
    physd *d = open_world(text);
    ph_msg m;
    persist_saved s;
    steps(d, 6);
    if (persist_save(d, "", "strips", &s, &m)) {
        fprintf(stderr, "persist_seeds: %s\n", m.text);
        return 1;
    }
    physd_destroy(d);
    snprintf(from, sizeof from, "%s/saved/strips.snap", dir);
    snprintf(to, sizeof to, "%s/snapshot/strips.snap", corpus);
    copy(from, to);
    snprintf(text, sizeof text, "rm -rf '%s'", dir);
    return system(text) != 0;
}

int main(int argc, char **argv)
{
    if (argc != 2) {
        fprintf(stderr, "usage: persist_seeds CORPUS_DIR\n");
        return 2;
    }
    char dir[] = "/tmp/persist_seeds-XXXXXX", text[1024], from[512], to[512];
    if (!mkdtemp(dir))
        return 1;
    snprintf(text, sizeof text,
             "{\"arena\": {\"width\": 40, \"height\": 40}, \"setup\": [{\"cmd\": \"add_blob\", "
             "\"x\": 20, \"y\": 20, \"n\": 120}], \"telemetry\": {\"enabled\": false},"
             "\"run\": {\"mode\": \"lockstep\"}, \"persistence\": {\"dir\": \"%s\", "
             "\"snapshot_every_s\": 0, \"snapshot_every_steps\": 0}}", dir);
    physd *d = open_world(text);
    ph_msg m;
    steps(d, 12);
    ask(d, "ann", "{\"cmd\": \"attract\", \"x\": 8, \"y\": 30, \"capacity\": 50}");
    ask(d, "bob", "{\"cmd\": \"irradiate\", \"shape\": \"polygon\", \"points\": [[1, 1], "
                  "[12, 3], [6, 11]], \"weight\": 0.4}");
    steps(d, 9);
    ask(d, "ann", "{\"cmd\": \"move\", \"stimulus\": 1, \"x\": 30, \"y\": 8}");
    ask(d, "ann", "{\"cmd\": \"set\", \"params\": {\"SA\": 45, \"oscillatory\": true}}");
    ask(d, "bob", "{\"cmd\": \"telemetry\", \"blobs_every\": 3}");
    cmd_release(d, "bob", "disconnected");
    steps(d, 7);
    persist_saved s;
    persist_save(d, "", "late", &s, &m);
    ask(d, "ann", "{\"cmd\": \"remove\", \"stimulus\": 1}");
    ask(d, "cy", "{\"cmd\": \"add_walls\", \"x\": 0, \"y\": 0, \"w\": 40, \"h\": 2}");
    steps(d, 4);
    physd_destroy(d);
    snprintf(from, sizeof from, "%s/snap-0000000001.snap", dir);
    snprintf(to, sizeof to, "%s/snapshot/start.snap", argv[1]);
    copy(from, to);
    snprintf(from, sizeof from, "%s/saved/late.snap", dir);
    snprintf(to, sizeof to, "%s/snapshot/late.snap", argv[1]);
    copy(from, to);
    snprintf(from, sizeof from, "%s/journal-0000000001.log", dir);
    snprintf(to, sizeof to, "%s/journal/run.log", argv[1]);
    copy(from, to);
    snprintf(text, sizeof text, "rm -rf '%s'", dir);
    if (system(text) != 0 || !mkdtemp(strcpy(dir, "/tmp/persist_seeds-XXXXXX")))
        return 1;
    return strips_seed(dir, argv[1]);
}
