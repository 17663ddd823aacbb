/* cmd_test.c - every command of the protocol, in process: a daemon built in memory
 * (memd.h) and requests packed as a client packs them. No sockets, no LCM, no root.
 *
 * Two parts:
 * - `cases`: one table of (request, expected outcome) rows. A row is a success (the
 *   reply's fields as msgs/PROTOCOL.md promises, and its effect on the world) or a
 *   refusal (its error code and field, and that it changed nothing: the state hash, the
 *   stimuli, the parameters, mode, rate, seed, step and telemetry settings are as
 *   before). Each row runs on a new daemon, so rows do not depend on each other.
 *   `coverage` fails when a command of the daemon's table (cmd_info) has no success row
 *   or no refusal row here: a new command comes with its rows, below.
 * - `table`: cases derived from the daemon's own command table, so that a new field
 *   cannot escape them: for every command and field, a wrong type, a value out of range,
 *   NaN and a missing required field each give their error code, name the field and
 *   change nothing.
 * Then what a row cannot say: a reset inside the config's setup, stimulus ids across
 * instances and resets, a step interrupted by shutdown.
 */
#include "memd.h"
#include "params.h"
#include "tcase.h"

#include <cJSON.h>
#include <ctype.h>
#include <dirent.h>
#include <inttypes.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#define INSTANCE 0x1234567890abcdefULL
#define CLIENT "tester"

/* The world of every row unless it says otherwise: 48 x 48, 200 particles, the config's
 * attractant ($1) and light ($2), and limits small enough to reach. */
static const char BASE[] =
    "{'seed': 1, 'arena': {'width': 48, 'height': 48},"
    " 'run': {'mode': 'lockstep', 'rate': 50},"
    " 'setup': [{'cmd': 'add_blob', 'x': 24, 'y': 24, 'n': 200},"
    "           {'cmd': 'attract', 'x': 40, 'y': 40, 'radius': 2},"
    "           {'cmd': 'irradiate', 'x': 2, 'y': 2, 'w': 6, 'h': 6, 'weight': 0.3}],"
    " 'commands': {'max_step': 20, 'max_frame_bytes': 2048, 'max_stimuli': 6,"
    "              'max_stimuli_per_client': 3, 'max_particles': 1000, 'max_frame_hz': 30},"
    " 'telemetry': {'frame_max_bytes': 2048, 'frame_hz': 5}}";

/* Frames published at downsample 1 (48 x 48 = 2304 bytes), within the limits. */
static const char FULL_FRAMES[] =
    "{'arena': {'width': 48, 'height': 48}, 'run': {'mode': 'lockstep'},"
    " 'commands': {'max_frame_bytes': 4096},"
    " 'telemetry': {'frame_max_bytes': 4096, 'frame_downsample': 1}}";

/* Room for more particles than the lattice has cells. */
static const char MANY_PARTICLES[] =
    "{'arena': {'width': 48, 'height': 48}, 'run': {'mode': 'lockstep'},"
    " 'commands': {'max_particles': 100000}}";

/* No frame rate allowed at all. */
static const char NO_FRAME_HZ[] =
    "{'arena': {'width': 48, 'height': 48}, 'run': {'mode': 'lockstep'},"
    " 'commands': {'max_frame_hz': 0}, 'telemetry': {'frame_hz': 0}}";

/* An arena read from an image (image_config, written at start): white, its bottom rows
 * grey (the start region). */
static char image_dir[64], image_path[128], image_config[512];

/* A world with a data directory (persist_config, under image_dir): each row of it starts
 * on an empty directory (clear_data). */
static char data_dir[96], persist_config[1024], slow_saves_config[1024];
static void clear_data(void);

/* ---- requests as text ---------------------------------------------------------------- */

/* json_text turns the tables' notation into JSON: ' for ", and $N for the id of the Nth
 * stimulus this instance issued (ids count from the instance's base). */
static void json_text(const char *in, uint32_t base, char *out, size_t cap)
{
    size_t o = 0;
    for (const char *p = in; *p; p++) {
        if (o + 24 >= cap)
            abort(); /* a table entry too long for the buffers: make them larger */
        if (*p == '$' && isdigit((unsigned char)p[1])) {
            char *end;
            unsigned long n = strtoul(p + 1, &end, 10);
            o += (size_t)snprintf(out + o, cap - o, "%lu", (unsigned long)base + n);
            p = end - 1;
        } else {
            out[o++] = *p == '\'' ? '"' : *p;
        }
    }
    out[o] = 0;
}

static cJSON *parse(memd *m, const char *text)
{
    static char buf[8192];
    json_text(text, memd_stim_base(m), buf, sizeof buf);
    cJSON *j = cJSON_Parse(buf);
    if (!j) {
        fprintf(stderr, "cmd_test: a table entry is not JSON: %s\n", buf);
        abort();
    }
    return j;
}

typedef memd_reply reply;

/* send_json sends request j as a client would (as its "as", else CLIENT), with "id": id
 * added when id >= 0; the reply goes into r. */
static const msgpack_object *send_json(memd *m, const cJSON *j, int64_t id, reply *r)
{
    const cJSON *as = cJSON_GetObjectItemCaseSensitive(j, "as");
    cJSON *copy = cJSON_Duplicate(j, 1);
    if (id >= 0)
        cJSON_AddNumberToObject(copy, "id", (double)id);
    msgpack_sbuffer sb;
    msgpack_packer pk;
    msgpack_sbuffer_init(&sb);
    msgpack_packer_init(&pk, &sb, msgpack_sbuffer_write);
    proto_pack_json(&pk, copy, "as");
    memd_request(m, cJSON_IsString(as) ? as->valuestring : CLIENT, sb.data, sb.size, r);
    msgpack_sbuffer_destroy(&sb);
    cJSON_Delete(copy);
    return r->map;
}

/* ask sends request text (the tables' notation); free r with done. */
static const msgpack_object *ask(memd *m, const char *text, reply *r)
{
    cJSON *j = parse(m, text);
    const msgpack_object *o = send_json(m, j, -1, r);
    cJSON_Delete(j);
    return o;
}

static void done(reply *r)
{
    memd_reply_free(r);
}

static const msgpack_object *entry(const msgpack_object *map, const char *key)
{
    return map && map->type == MSGPACK_OBJECT_MAP ? proto_field(map, key) : NULL;
}

/* entry_str copies a string field into out; false when absent or not a string. */
static bool entry_str(const msgpack_object *map, const char *key, char *out, size_t cap)
{
    const msgpack_object *o = entry(map, key);
    return o && proto_obj_str(o, out, cap);
}

/* num reads a number field; NAN when absent or not a number. */
static double num(const msgpack_object *map, const char *key)
{
    double v;
    const msgpack_object *o = entry(map, key);
    return o && proto_obj_num(o, &v) ? v : NAN;
}

static bool is_ok(const msgpack_object *map)
{
    const msgpack_object *o = entry(map, "ok");
    return o && o->type == MSGPACK_OBJECT_BOOLEAN && o->via.boolean;
}

/* ask_num sends a query that must succeed and reads one number of its reply. */
static double ask_num(memd *m, const char *text, const char *key)
{
    reply r;
    const msgpack_object *o = ask(m, text, &r);
    CHECKF(is_ok(o), "%s refused", text);
    double v = num(o, key);
    done(&r);
    return v;
}

static bool hex16(const msgpack_object *o, uint64_t *out)
{
    char s[24];
    if (!o || !proto_obj_str(o, s, sizeof s) || strlen(s) != 16)
        return false;
    for (int i = 0; i < 16; i++)
        if (!isxdigit((unsigned char)s[i]) || isupper((unsigned char)s[i]))
            return false;
    if (out)
        *out = strtoull(s, NULL, 16);
    return true;
}

/* ---- matching a reply against the tables' JSON ---------------------------------------- */

/* match says whether o contains pattern p: every key of a pattern map is in o (null: the
 * key is absent) and matches; arrays match element by element, whole; numbers within
 * 1e-9; and "~any", "~int", "~num", "~bool", "~str", "~array", "~hex16" (16 lower-case hex
 * digits), "~bin:N" (N bytes) match by kind. On a mismatch, path says where. */
static bool match(const msgpack_object *o, const cJSON *p, char *path, size_t cap);

static bool match_kind(const msgpack_object *o, const char *kind)
{
    double v;
    if (!strcmp(kind, "~any"))
        return true;
    if (!strcmp(kind, "~int"))
        return o->type == MSGPACK_OBJECT_POSITIVE_INTEGER ||
               o->type == MSGPACK_OBJECT_NEGATIVE_INTEGER;
    if (!strcmp(kind, "~num"))
        return proto_obj_num(o, &v);
    if (!strcmp(kind, "~bool"))
        return o->type == MSGPACK_OBJECT_BOOLEAN;
    if (!strcmp(kind, "~str"))
        return o->type == MSGPACK_OBJECT_STR;
    if (!strcmp(kind, "~array"))
        return o->type == MSGPACK_OBJECT_ARRAY;
    if (!strcmp(kind, "~hex16"))
        return hex16(o, NULL);
    if (!strncmp(kind, "~bin:", 5))
        return o->type == MSGPACK_OBJECT_BIN && o->via.bin.size == strtoul(kind + 5, NULL, 10);
    fprintf(stderr, "cmd_test: unknown pattern %s\n", kind);
    abort();
}

static bool match_map(const msgpack_object *o, const cJSON *p, char *path, size_t cap)
{
    if (o->type != MSGPACK_OBJECT_MAP)
        return false;
    size_t len = strlen(path);
    for (const cJSON *e = p->child; e; e = e->next) {
        snprintf(path + len, cap - len, ".%s", e->string);
        const msgpack_object *v = proto_field(o, e->string);
        if (cJSON_IsNull(e) ? v != NULL : !v || !match(v, e, path, cap))
            return false;
    }
    path[len] = 0;
    return true;
}

static bool match_array(const msgpack_object *o, const cJSON *p, char *path, size_t cap)
{
    if (o->type != MSGPACK_OBJECT_ARRAY || o->via.array.size != (uint32_t)cJSON_GetArraySize(p))
        return false;
    size_t len = strlen(path);
    uint32_t i = 0;
    for (const cJSON *e = p->child; e; e = e->next, i++) {
        snprintf(path + len, cap - len, "[%u]", i);
        if (!match(&o->via.array.ptr[i], e, path, cap))
            return false;
    }
    path[len] = 0;
    return true;
}

static bool match(const msgpack_object *o, const cJSON *p, char *path, size_t cap)
{
    double v;
    if (cJSON_IsObject(p))
        return match_map(o, p, path, cap);
    if (cJSON_IsArray(p))
        return match_array(o, p, path, cap);
    if (cJSON_IsString(p) && p->valuestring[0] == '~')
        return match_kind(o, p->valuestring);
    if (cJSON_IsString(p)) {
        char s[256];
        return proto_obj_str(o, s, sizeof s) && !strcmp(s, p->valuestring);
    }
    if (cJSON_IsBool(p))
        return o->type == MSGPACK_OBJECT_BOOLEAN && o->via.boolean == cJSON_IsTrue(p);
    if (cJSON_IsNumber(p))
        return proto_obj_num(o, &v) && fabs(v - p->valuedouble) <= 1e-9 * fmax(1, fabs(v));
    return false;
}

/* matches checks reply map o against pattern text, reporting where it differs. */
static bool matches(memd *m, const msgpack_object *o, const char *pattern, const char *what)
{
    cJSON *p = parse(m, pattern);
    char path[256] = "";
    bool ok = o && match(o, p, path, sizeof path);
    if (!ok) {
        char got[2048] = "(none)";
        if (o)
            proto_to_json(o, got, sizeof got);
        fprintf(stderr, "  %s: at '%s' differs from %s\n    reply: %s\n", what, path, pattern, got);
    }
    cJSON_Delete(p);
    return ok;
}

/* ---- what a refusal must leave as it was ------------------------------------------------ */

typedef struct {
    reply status, list, params, tele;
    uint64_t hash;
    uint32_t next_id;
    cfg_mode mode;
} snapshot;

static void snap_take(memd *m, snapshot *s)
{
    ask(m, "{'cmd': 'status', 'hash': true}", &s->status);
    ask(m, "{'cmd': 'list'}", &s->list);
    ask(m, "{'cmd': 'get'}", &s->params);
    ask(m, "{'cmd': 'telemetry'}", &s->tele); /* no field: the current settings */
    CHECK(is_ok(s->status.map) && is_ok(s->list.map) && is_ok(s->params.map) && is_ok(s->tele.map));
    s->hash = memd_hash(m);
    s->next_id = memd_stim_next(m);
    s->mode = memd_mode(m);
}

static void snap_free(snapshot *s)
{
    done(&s->status), done(&s->list), done(&s->params), done(&s->tele);
}

/* same_fields: every field of map a but the skipped ones is equal in b. */
static bool same_fields(const msgpack_object *a, const msgpack_object *b, const char *const *skip,
                        const char *what, const char *label)
{
    bool same = a && b;
    for (uint32_t i = 0; same && i < a->via.map.size; i++) {
        char k[48];
        proto_obj_str(&a->via.map.ptr[i].key, k, sizeof k);
        bool skipped = false;
        for (const char *const *s = skip; *s; s++)
            skipped |= !strcmp(*s, k);
        const msgpack_object *v = proto_field(b, k);
        if (!skipped && (!v || !msgpack_object_equal(a->via.map.ptr[i].val, *v))) {
            fprintf(stderr, "  %s: %s.%s changed\n", label, what, k);
            same = false;
        }
    }
    return same;
}

/* snap_same checks that nothing a client can see changed between a and b. */
static void snap_same(const snapshot *a, const snapshot *b, const char *label)
{
    static const char *const counters[] = {"commands_served", "commands_rejected",
                                           "journal_bytes", "durable_step", NULL};
    static const char *const none[] = {NULL};
    CHECKF(a->hash == b->hash, "%s: state hash %016" PRIx64 " -> %016" PRIx64, label, a->hash,
           b->hash);
    CHECKF(same_fields(a->status.map, b->status.map, counters, "status", label), "%s", label);
    CHECKF(same_fields(a->list.map, b->list.map, none, "list", label), "%s", label);
    CHECKF(same_fields(a->params.map, b->params.map, none, "params", label), "%s", label);
    CHECKF(same_fields(a->tele.map, b->tele.map, none, "telemetry", label), "%s", label);
    CHECKF(a->next_id == b->next_id, "%s: a stimulus id was used", label);
    CHECKF(a->mode == b->mode, "%s: mode", label);
}

/* ---- effects: what a success must have changed ----------------------------------------- */

typedef void (*effect)(memd *m, const snapshot *before, const msgpack_object *reply);

static double before_num(const snapshot *b, const char *key)
{
    return num(b->status.map, key);
}

/* listed_stim returns stimulus id as listed in list reply map l, or NULL. */
static const msgpack_object *listed_stim(const msgpack_object *l, double id)
{
    const msgpack_object *a = entry(l, "stimuli");
    for (uint32_t i = 0; a && a->type == MSGPACK_OBJECT_ARRAY && i < a->via.array.size; i++)
        if (num(&a->via.array.ptr[i], "stimulus") == id)
            return &a->via.array.ptr[i];
    return NULL;
}

static double stimuli_now(memd *m)
{
    return ask_num(m, "{'cmd': 'status'}", "stimuli");
}

/* A new stimulus, with the next id. */
static void fx_added(memd *m, const snapshot *b, const msgpack_object *r)
{
    CHECK(num(r, "stimulus") == b->next_id);
    CHECK(stimuli_now(m) == before_num(b, "stimuli") + 1);
    CHECK(memd_stim_next(m) == b->next_id + 1);
}

/* The same stimuli, one of them changed (checked by the row's `listed`). */
static void fx_kept(memd *m, const snapshot *b, const msgpack_object *r)
{
    (void)r;
    CHECK(stimuli_now(m) == before_num(b, "stimuli"));
    CHECK(memd_hash(m) != b->hash); /* the hash covers the stimuli */
}

static void fx_removed(memd *m, const snapshot *b, const msgpack_object *r)
{
    reply l;
    CHECK(!listed_stim(ask(m, "{'cmd': 'list'}", &l), num(r, "stimulus")));
    CHECK(listed_stim(b->list.map, num(r, "stimulus")));
    done(&l);
    CHECK(stimuli_now(m) == before_num(b, "stimuli") - 1);
}

/* clear: `removed` stimuli fewer, none of them the client's when it named one. */
static void fx_cleared(memd *m, const snapshot *b, const msgpack_object *r)
{
    CHECK(stimuli_now(m) == before_num(b, "stimuli") - num(r, "removed"));
}

static void fx_cleared_testers(memd *m, const snapshot *b, const msgpack_object *r)
{
    fx_cleared(m, b, r);
    reply l;
    const msgpack_object *a = entry(ask(m, "{'cmd': 'list'}", &l), "stimuli");
    for (uint32_t i = 0; a && i < a->via.array.size; i++) {
        char owner[32] = "";
        entry_str(&a->via.array.ptr[i], "owner", owner, sizeof owner);
        CHECKF(strcmp(owner, CLIENT), "a stimulus of %s was left", owner);
    }
    CHECK(a && a->via.array.size == 3); /* the config's two and the other client's */
    done(&l);
}

/* Population: the reply's `particles` is the new total, status agrees, and it moved by
 * what the reply says was placed, added or removed. */
static void fx_population(memd *m, const snapshot *b, const msgpack_object *r)
{
    double total = num(r, "particles"), was = before_num(b, "particles");
    double in = isnan(num(r, "placed")) ? num(r, "added") : num(r, "placed");
    double out = num(r, "removed");
    CHECKF(total == was + (isnan(in) ? 0 : in) - (isnan(out) ? 0 : out),
           "%g particles, %g before, +%g -%g", total, was, in, out);
    CHECK(ask_num(m, "{'cmd': 'status'}", "particles") == total);
}

/* New walls over the top ten rows: no particle can be placed there; where particles stood
 * they were removed. */
static void fx_walled(memd *m, const snapshot *b, const msgpack_object *r)
{
    fx_population(m, b, r);
    reply q;
    ask(m,
        "{'cmd': 'place', 'n': 1, 'where': 'shape', 'shape': 'rect', 'x': 0, 'y': 0, 'w': 48,"
        " 'h': 10}",
        &q);
    CHECK(matches(m, q.map, "{'ok': false, 'error': 'no_space'}", "place on walls"));
    done(&q);
}

static void fx_unwalled(memd *m, const snapshot *b, const msgpack_object *r)
{
    fx_population(m, b, r);
    reply q;
    ask(m,
        "{'cmd': 'place', 'n': 400, 'where': 'shape', 'shape': 'rect', 'x': 0, 'y': 0, 'w': 48,"
        " 'h': 10}",
        &q);
    CHECK(matches(m, q.map, "{'ok': true, 'placed': 400}", "place where walls were"));
    done(&q);
}

static void fx_mode(memd *m, const msgpack_object *r, cfg_mode want)
{
    char s[16] = "";
    entry_str(r, "mode", s, sizeof s);
    CHECKF(memd_mode(m) == want && !strcmp(s, cfg_mode_name(want)), "mode %s", s);
}

static void fx_paused(memd *m, const snapshot *b, const msgpack_object *r)
{
    (void)b;
    fx_mode(m, r, CFG_PAUSED);
}

static void fx_running(memd *m, const snapshot *b, const msgpack_object *r)
{
    (void)b;
    fx_mode(m, r, CFG_RUNNING);
}

static void fx_lockstep(memd *m, const snapshot *b, const msgpack_object *r)
{
    (void)b;
    fx_mode(m, r, CFG_LOCKSTEP);
}

/* step: the reply's state_hash is the state's, status agrees, and the reply carries the
 * blobs of this step. */
static void fx_stepped(memd *m, const snapshot *b, const msgpack_object *r)
{
    uint64_t h = 0;
    CHECK(hex16(entry(r, "state_hash"), &h) && h == memd_hash(m));
    CHECK(h != b->hash);
    reply s;
    uint64_t hs = 0;
    CHECK(hex16(entry(ask(m, "{'cmd': 'status', 'hash': true}", &s), "state_hash"), &hs) &&
          hs == h);
    CHECK(num(s.map, "step") == num(r, "step"));
    done(&s);
    const msgpack_object *blobs = entry(r, "blobs");
    CHECK(blobs && blobs->type == MSGPACK_OBJECT_ARRAY && blobs->via.array.size >= 1);
}

/* reset: same seed, same state; another seed, another state. */
static void fx_reset(memd *m, const snapshot *b, const msgpack_object *r)
{
    (void)b;
    uint64_t h = memd_hash(m);
    char seed[64];
    snprintf(seed, sizeof seed, "{'cmd': 'reset', 'seed': %.0f}", num(r, "seed"));
    reply q;
    ask(m, "{'cmd': 'step', 'n': 4}", &q), done(&q);
    CHECK(memd_hash(m) != h);
    ask(m, seed, &q), done(&q);
    CHECKF(memd_hash(m) == h, "the same seed built another world");
    ask(m, "{'cmd': 'reset', 'seed': 77}", &q), done(&q);
    CHECKF(memd_hash(m) != h, "seeds 77 and %.0f built the same world", num(r, "seed"));
}

static void fx_status_hash(memd *m, const snapshot *b, const msgpack_object *r)
{
    (void)b;
    uint64_t h = 0;
    CHECK(hex16(entry(r, "state_hash"), &h) && h == memd_hash(m));
}

/* blobs: every descriptor has the fields PROTOCOL.md lists, and the blobs' particles and
 * the strays are all the particles. */
static void fx_blobs(memd *m, const snapshot *b, const msgpack_object *r)
{
    (void)m;
    const msgpack_object *a = entry(r, "blobs");
    double counted = num(r, "strays");
    CHECK(a && a->type == MSGPACK_OBJECT_ARRAY && a->via.array.size >= 1);
    for (uint32_t i = 0; a && i < a->via.array.size; i++) {
        CHECK(matches(m, &a->via.array.ptr[i],
                      "{'id': '~int', 'parent': '~int', 'count': '~int', 'area': '~int',"
                      " 'cx': '~num', 'cy': '~num', 'x0': '~int', 'y0': '~int', 'x1': '~int',"
                      " 'y1': '~int', 'orientation': '~num', 'eccentricity': '~num',"
                      " 'major': '~num', 'minor': '~num', 'circularity': '~num',"
                      " 'mean_flux': '~num', 'vx': '~num', 'vy': '~num', 'born': '~int',"
                      " 'lineage_step': '~int', 'absorbed': '~array'}",
                      "blob"));
        counted += num(&a->via.array.ptr[i], "count");
    }
    CHECKF(counted == before_num(b, "particles"), "%g particles in blobs and strays", counted);
}

/* frame: width x height bytes. */
static void fx_frame(memd *m, const snapshot *b, const msgpack_object *r)
{
    (void)m, (void)b;
    const msgpack_object *d = entry(r, "data");
    CHECK(d && d->type == MSGPACK_OBJECT_BIN &&
          d->via.bin.size == num(r, "width") * num(r, "height"));
}

/* An occupancy frame of the blob's middle shows particles; one of an empty corner none. */
static void fx_frame_occupied(memd *m, const snapshot *b, const msgpack_object *r)
{
    fx_frame(m, b, r);
    const msgpack_object *d = entry(r, "data");
    int lit = 0;
    for (uint32_t i = 0; d && i < d->via.bin.size; i++)
        lit += (unsigned char)d->via.bin.ptr[i] > 0; /* bin bytes are char */
    CHECKF(lit > 0, "no occupied cell in the blob's middle");
    reply q;
    d = entry(
        ask(m, "{'cmd': 'frame', 'kind': 'occupancy', 'x0': 0, 'y0': 20, 'w': 4, 'h': 4}", &q),
        "data");
    for (uint32_t i = 0; d && i < d->via.bin.size; i++)
        CHECKF(d->via.bin.ptr[i] == 0, "an occupied cell far from the blob");
    done(&q);
}

/* ---- the cases ------------------------------------------------------------------------- */

typedef struct {
    const char *config; /* NULL: BASE */
    const char *before; /* a JSON array of requests that must succeed first */
    void (*hook)(void); /* then: a change from outside the protocol (a file) */
    const char *req;    /* the request under test: its "cmd" is the command tested */
    /* a refusal: */
    const char *refused; /* the outcome: "CODE FIELD", or "CODE" when field is "" */
    /* a success: */
    const char *want;   /* JSON the reply contains (see match) */
    const char *listed; /* JSON the stimulus the reply names is listed as */
    const char *then;   /* a JSON array of [query, JSON its reply contains] */
    effect fx;          /* a check of the world after */
} cmd_case;

static void remove_image(void);
static void write_image(int w, int h);

static void shrink_image(void)
{
    write_image(16, 16);
}

#define ATTRACT_LISTED(geometry)                                                                   \
    "{'kind': 'attract', 'shape': 'disc', 'geometry': " geometry ", 'owner': 'config'}"

/* Rows are grouped by command, successes first; $1 is the config's attractant (a disc of
 * radius 2 at (40, 40)), $2 its light (a rect at (2, 2), 6 x 6, weight 0.3), $3 on the
 * stimuli placed in `before`. */
static const cmd_case cases[] = {
    /* -- attract -- */
    {.req = "{'cmd': 'attract', 'x': 10, 'y': 12, 'radius': 3, 'value': 7, 'covered': 1.5,"
            " 'capacity': 100, 'expires': 50}",
     .want = "{'stimulus': $3, 'step': 0}",
     .listed = "{'kind': 'attract', 'shape': 'disc', 'geometry': [10, 12, 0, 0, 3], 'value': 7,"
               " 'covered': 1.5, 'capacity': 100, 'remaining': 100, 'expires': 50,"
               " 'placed': 0, 'owner': 'tester', 'is_covered': '~bool'}",
     .fx = fx_added},
    {.req = "{'cmd': 'attract', 'x': 5, 'y': 6}",
     .listed = "{'shape': 'point', 'geometry': [5, 6, 0, 0, 0], 'value': 10, 'covered': 2.5,"
               " 'capacity': 0, 'expires': 0}",
     .fx = fx_added},
    {.before = "[{'cmd': 'attract', 'x': 5, 'y': 5}, {'cmd': 'attract', 'x': 6, 'y': 5},"
               " {'cmd': 'attract', 'x': 7, 'y': 5}]",
     .req = "{'cmd': 'attract', 'x': 8, 'y': 5, 'as': 'other'}", /* the limit is per client */
     .listed = "{'owner': 'other'}",
     .fx = fx_added},
    {.req = "{'cmd': 'attract', 'x': -50, 'y': 10}", .refused = "out_of_range x"},
    /* A size out of range names the size, not the position (the limit is 4 x 48). */
    {.req = "{'cmd': 'attract', 'x': 10, 'y': 12, 'radius': 1000}",
     .refused = "out_of_range radius"},
    {.req = "{'cmd': 'attract', 'x': 10, 'y': 60, 'radius': 2}", .refused = "out_of_range y"},
    {.req = "{'cmd': 'attract', 'x': 1000, 'y': 10}", .refused = "out_of_range x"},
    {.before = "[{'cmd': 'attract', 'x': 5, 'y': 5}, {'cmd': 'attract', 'x': 6, 'y': 5},"
               " {'cmd': 'irradiate', 'x': 7, 'y': 5, 'w': 2, 'h': 2}]",
     .req = "{'cmd': 'attract', 'x': 8, 'y': 5}",
     .refused = "limit_exceeded"},
    {.before = "[{'cmd': 'attract', 'x': 5, 'y': 5}, {'cmd': 'attract', 'x': 6, 'y': 5},"
               " {'cmd': 'attract', 'x': 7, 'y': 5, 'as': 'other'},"
               " {'cmd': 'attract', 'x': 8, 'y': 5, 'as': 'third'}]",
     .req = "{'cmd': 'attract', 'x': 9, 'y': 5}",
     .refused = "limit_exceeded"}, /* max_stimuli */
    {.req = "{'cmd': 'attract', 'x': 5, 'y': 5, 'colour': 'red'}",
     .refused = "unknown_name colour"},
    /* -- irradiate -- */
    {.req = "{'cmd': 'irradiate', 'x': 30, 'y': 5, 'w': 10, 'h': 4, 'weight': 0.25,"
            " 'expires': 9}",
     .want = "{'stimulus': $3}",
     .listed = "{'kind': 'light', 'shape': 'rect', 'geometry': [30, 5, 10, 4, 0],"
               " 'weight': 0.25, 'active': 1, 'expires': 9, 'placed': 0, 'owner': 'tester'}",
     .fx = fx_added},
    {.req = "{'cmd': 'irradiate', 'shape': 'polygon', 'points': [[1, 1], [20, 1], [10, 15]]}",
     .listed = "{'shape': 'polygon', 'geometry': [[1, 1], [20, 1], [10, 15]], 'weight': 0.5}",
     .fx = fx_added},
    {.req = "{'cmd': 'irradiate', 'shape': 'disc', 'x': 20, 'y': 21, 'r': 4}",
     .listed = "{'shape': 'disc', 'geometry': [20, 21, 0, 0, 4]}",
     .fx = fx_added},
    {.req = "{'cmd': 'irradiate', 'x': -100, 'y': -100, 'w': 5, 'h': 5}", /* wholly outside */
     .listed = "{'geometry': [-100, -100, 5, 5, 0]}",
     .fx = fx_added},
    {.req = "{'cmd': 'irradiate', 'shape': 'point', 'x': 1, 'y': 1}",
     .refused = "invalid_argument shape"},
    {.req = "{'cmd': 'irradiate', 'shape': 'hexagon', 'x': 1, 'y': 1}",
     .refused = "invalid_argument shape"},
    {.req = "{'cmd': 'irradiate', 'shape': 'polygon'}", .refused = "missing_field points"},
    {.req = "{'cmd': 'irradiate', 'shape': 'polygon', 'points': [[1, 1], [5, 5]]}",
     .refused = "out_of_range points"},
    {.req = "{'cmd': 'irradiate', 'shape': 'polygon', 'points': [[1, 1], [5, 5], [1]]}",
     .refused = "wrong_type points"},
    {.req = "{'cmd': 'irradiate', 'shape': 'disc', 'x': 5, 'y': 5}", .refused = "missing_field r"},
    {.req = "{'cmd': 'irradiate', 'x': 5, 'y': 5, 'w': 4}", .refused = "missing_field h"},
    {.req = "{'cmd': 'irradiate', 'x': 5, 'y': 5, 'w': 0, 'h': 4}", .refused = "out_of_range w"},
    {.req = "{'cmd': 'irradiate', 'x': 0, 'y': 0, 'w': 1e6, 'h': 10}", .refused = "out_of_range w"},
    {.req = "{'cmd': 'irradiate', 'x': 0, 'y': 0, 'w': 10, 'h': 1000}",
     .refused = "out_of_range h"},
    {.req = "{'cmd': 'irradiate', 'shape': 'disc', 'x': 5, 'y': 0, 'r': 5000}",
     .refused = "out_of_range r"},
    {.req = "{'cmd': 'irradiate', 'x': 5, 'y': 5, 'w': 3, 'h': 3, 'weight': 1}",
     .refused = "out_of_range weight"},
    {.req = "{'cmd': 'irradiate', 'x': 5000, 'y': 5, 'w': 3, 'h': 3}", .refused = "out_of_range x"},
    {.before = "[{'cmd': 'irradiate', 'x': 5, 'y': 5, 'w': 2, 'h': 2},"
               " {'cmd': 'irradiate', 'x': 6, 'y': 5, 'w': 2, 'h': 2},"
               " {'cmd': 'attract', 'x': 7, 'y': 5}]",
     .req = "{'cmd': 'irradiate', 'x': 8, 'y': 5, 'w': 2, 'h': 2}",
     .refused = "limit_exceeded"},
    /* -- move -- */
    {.req = "{'cmd': 'move', 'stimulus': $1, 'x': 20, 'y': 21}",
     .want = "{'stimulus': $1}",
     .listed = ATTRACT_LISTED("[20, 21, 0, 0, 2]"),
     .fx = fx_kept},
    {.req = "{'cmd': 'move', 'stimulus': $2, 'x': -30, 'y': 5}", /* a light may leave */
     .listed = "{'shape': 'rect', 'geometry': [-30, 5, 6, 6, 0]}",
     .fx = fx_kept},
    {.before = "[{'cmd': 'irradiate', 'shape': 'polygon', 'points': [[1, 1], [20, 1], [10, 15]]}]",
     .req = "{'cmd': 'move', 'stimulus': $3, 'x': 5, 'y': 5}", /* by its first vertex */
     .listed = "{'geometry': [[5, 5], [24, 5], [14, 19]]}",
     .fx = fx_kept},
    {.req = "{'cmd': 'move', 'stimulus': 1, 'x': 5, 'y': 5}", .refused = "not_found stimulus"},
    {.req = "{'cmd': 'move', 'stimulus': $9, 'x': 5, 'y': 5}", /* not issued yet */
     .refused = "not_found stimulus"},
    {.before = "[{'cmd': 'remove', 'stimulus': $1}]",
     .req = "{'cmd': 'move', 'stimulus': $1, 'x': 5, 'y': 5}",
     .refused = "not_found stimulus"},
    {.req = "{'cmd': 'move', 'stimulus': $1, 'x': -100, 'y': 5}", .refused = "out_of_range x"},
    /* A polygon's vertex pushed past the bounds: the move's x or y, not "points". */
    {.before = "[{'cmd': 'irradiate', 'shape': 'polygon', 'points': [[1, 1], [-100, 1], [1, 20]]}]",
     .req = "{'cmd': 'move', 'stimulus': $3, 'x': -150, 'y': 5}", .refused = "out_of_range x"},
    {.before = "[{'cmd': 'irradiate', 'shape': 'polygon', 'points': [[1, 1], [1, -100], [20, 1]]}]",
     .req = "{'cmd': 'move', 'stimulus': $3, 'x': 5, 'y': -150}", .refused = "out_of_range y"},
    {.req = "{'cmd': 'move', 'stimulus': $1, 'x': 5}", .refused = "missing_field y"},
    /* -- change -- */
    {.req = "{'cmd': 'change', 'stimulus': $1, 'value': 3, 'covered': 1, 'capacity': 50}",
     .want = "{'stimulus': $1}",
     .listed = "{'value': 3, 'covered': 1, 'capacity': 50, 'remaining': 50,"
               " 'geometry': [40, 40, 0, 0, 2]}",
     .fx = fx_kept},
    {.req = "{'cmd': 'change', 'stimulus': $1, 'radius': 0}", /* a disc becomes a point */
     .listed = "{'shape': 'point', 'geometry': [40, 40, 0, 0, 0]}",
     .fx = fx_kept},
    {.before = "[{'cmd': 'attract', 'x': 10, 'y': 10}]",
     .req = "{'cmd': 'change', 'stimulus': $3, 'radius': 4}",
     .listed = "{'shape': 'disc', 'geometry': [10, 10, 0, 0, 4]}",
     .fx = fx_kept},
    {.req = "{'cmd': 'change', 'stimulus': $1, 'r': 3}",
     .listed = "{'shape': 'disc', 'geometry': [40, 40, 0, 0, 3]}",
     .fx = fx_kept},
    {.req = "{'cmd': 'change', 'stimulus': $2, 'weight': 0.6, 'w': 8, 'h': 3, 'expires': 100}",
     .listed = "{'weight': 0.6, 'geometry': [2, 2, 8, 3, 0], 'expires': 100}",
     .fx = fx_kept},
    {.req = "{'cmd': 'change', 'stimulus': 1, 'value': 3}", .refused = "not_found stimulus"},
    {.req = "{'cmd': 'change', 'stimulus': $1, 'w': 3}", .refused = "invalid_argument w"},
    {.req = "{'cmd': 'change', 'stimulus': $1, 'weight': 0.5}",
     .refused = "invalid_argument weight"},
    {.req = "{'cmd': 'change', 'stimulus': $2, 'value': 3}", .refused = "invalid_argument value"},
    {.req = "{'cmd': 'change', 'stimulus': $2, 'capacity': 3}",
     .refused = "invalid_argument capacity"},
    {.req = "{'cmd': 'change', 'stimulus': $2, 'radius': 3}", .refused = "invalid_argument radius"},
    {.req = "{'cmd': 'change', 'stimulus': $2, 'r': 3}", .refused = "invalid_argument r"},
    {.before = "[{'cmd': 'attract', 'x': 10, 'y': 10}]",
     .req = "{'cmd': 'change', 'stimulus': $3, 'r': 3}",
     .refused = "invalid_argument r"},
    {.req = "{'cmd': 'change', 'stimulus': $1}", .refused = "missing_field"},
    {.req = "{'cmd': 'change', 'stimulus': $2, 'w': 0}", .refused = "out_of_range w"},
    {.req = "{'cmd': 'change', 'stimulus': $1, 'radius': 1e6}", .refused = "out_of_range radius"},
    {.req = "{'cmd': 'change', 'stimulus': $1, 'r': 1000}", .refused = "out_of_range r"},
    {.req = "{'cmd': 'change', 'stimulus': $2, 'h': 1000}", .refused = "out_of_range h"},
    {.req = "{'cmd': 'change', 'stimulus': $2, 'weight': 0.6, 'value': 1}", /* all or nothing */
     .refused = "invalid_argument value"},
    /* -- remove -- */
    {.req = "{'cmd': 'remove', 'stimulus': $1}", .want = "{'stimulus': $1}", .fx = fx_removed},
    {.req = "{'cmd': 'remove', 'stimulus': 1}", .refused = "not_found stimulus"},
    {.before = "[{'cmd': 'remove', 'stimulus': $2}]",
     .req = "{'cmd': 'remove', 'stimulus': $2}",
     .refused = "not_found stimulus"},
    /* -- clear -- */
    {.before = "[{'cmd': 'attract', 'x': 5, 'y': 5}]",
     .req = "{'cmd': 'clear'}",
     .want = "{'removed': 3}",
     .then = "[[{'cmd': 'list'}, {'stimuli': []}]]",
     .fx = fx_cleared},
    {.before = "[{'cmd': 'attract', 'x': 5, 'y': 5}, {'cmd': 'irradiate', 'x': 5, 'y': 5, 'w': 2,"
               " 'h': 2}, {'cmd': 'attract', 'x': 6, 'y': 5, 'as': 'other'}]",
     .req = "{'cmd': 'clear', 'owner': 'tester'}",
     .want = "{'removed': 2}",
     .fx = fx_cleared_testers},
    {.req = "{'cmd': 'clear', 'owner': 'nobody'}", .want = "{'removed': 0}", .fx = fx_cleared},
    {.req = "{'cmd': 'clear', 'owner': ''}", .refused = "invalid_argument owner"},
    /* -- list -- */
    {.req = "{'cmd': 'list'}",
     .want = "{'stimuli': [{'stimulus': $1, 'kind': 'attract', 'shape': 'disc',"
             " 'geometry': [40, 40, 0, 0, 2], 'placed': 0, 'expires': 0, 'owner': 'config',"
             " 'value': 10, 'covered': 2.5, 'capacity': 0, 'remaining': '~num',"
             " 'is_covered': '~bool'},"
             " {'stimulus': $2, 'kind': 'light', 'shape': 'rect', 'geometry': [2, 2, 6, 6, 0],"
             " 'placed': 0, 'expires': 0, 'owner': 'config', 'weight': 0.3, 'active': 1}]}"},
    {.req = "{'cmd': 'list', 'owner': 'tester'}", .refused = "unknown_name owner"},
    /* -- place -- */
    {.req = "{'cmd': 'place', 'n': 50}",
     .want = "{'placed': 50, 'particles': 250}",
     .fx = fx_population},
    {.req = "{'cmd': 'place', 'n': 10, 'where': 'shape', 'x': 10, 'y': 10, 'r': 3}",
     .want = "{'placed': 10, 'particles': 210}",
     .fx = fx_population},
    {.req = "{'cmd': 'place', 'n': 20, 'where': 'shape', 'shape': 'rect', 'x': 0, 'y': 0,"
            " 'w': 8, 'h': 8}",
     .want = "{'placed': 20}",
     .fx = fx_population},
    {.config = image_config,
     .req = "{'cmd': 'place', 'n': 30, 'where': 'start'}",
     .want = "{'placed': 30, 'particles': 230}",
     .fx = fx_population},
    {.req = "{'cmd': 'place', 'n': 1, 'where': 'start'}", .refused = "no_space n"}, /* no start */
    {.req = "{'cmd': 'place', 'n': 5, 'where': 'everywhere'}", .refused = "invalid_argument where"},
    {.req = "{'cmd': 'place', 'n': 801}", .refused = "limit_exceeded n"}, /* max_particles */
    {.req = "{'cmd': 'place', 'n': 50, 'where': 'shape', 'x': 10, 'y': 10, 'r': 1}",
     .refused = "no_space n"},
    {.req = "{'cmd': 'place', 'n': 5, 'where': 'shape', 'shape': 'polygon',"
            " 'points': [[1, 1], [2, 2]]}",
     .refused = "out_of_range points"},
    /* -- add_blob -- */
    {.req = "{'cmd': 'add_blob', 'x': 10, 'y': 10, 'n': 30}",
     .want = "{'added': 30, 'particles': 230}",
     .fx = fx_population},
    {.req = "{'cmd': 'add_blob', 'x': 48, 'y': 10, 'n': 5}", .refused = "out_of_range x"},
    {.req = "{'cmd': 'add_blob', 'x': 10, 'y': -1, 'n': 5}", .refused = "out_of_range y"},
    {.req = "{'cmd': 'add_blob', 'x': 10, 'y': 10, 'n': 801}", .refused = "limit_exceeded n"},
    /* More than the lattice holds: the count is at fault, not the centre (the disc it
     * would make is past the size limit). */
    {.config = MANY_PARTICLES, .req = "{'cmd': 'add_blob', 'x': 10, 'y': 10, 'n': 60000}",
     .refused = "no_space n"},
    {.config = MANY_PARTICLES, .req = "{'cmd': 'place', 'n': 60000}", .refused = "no_space n"},
    {.before = "[{'cmd': 'add_walls', 'x': 0, 'y': 0, 'w': 48, 'h': 40}]",
     .req = "{'cmd': 'add_blob', 'x': 24, 'y': 44, 'n': 500}",
     .refused = "no_space n"},
    /* -- remove_particles -- */
    {.req = "{'cmd': 'remove_particles', 'x': 0, 'y': 0, 'w': 48, 'h': 48}",
     .want = "{'removed': 200, 'particles': 0}",
     .fx = fx_population},
    {.req = "{'cmd': 'remove_particles', 'shape': 'disc', 'x': 24, 'y': 24, 'r': 3}",
     .want = "{'removed': '~int'}",
     .fx = fx_population},
    {.req = "{'cmd': 'remove_particles', 'shape': 'blob', 'x': 1, 'y': 1}",
     .refused = "invalid_argument shape"},
    {.req = "{'cmd': 'remove_particles', 'x': 0, 'y': 0, 'w': 4, 'h': 0}",
     .refused = "out_of_range h"},
    /* -- add_walls, clear_walls -- */
    {.req = "{'cmd': 'add_walls', 'x': 0, 'y': 0, 'w': 48, 'h': 10}",
     .want = "{'removed': 0, 'particles': 200}",
     .fx = fx_walled},
    {.req = "{'cmd': 'add_walls', 'shape': 'disc', 'x': 24, 'y': 24, 'r': 4}", /* on the blob */
     .want = "{'removed': '~int'}",
     .fx = fx_population},
    {.req = "{'cmd': 'add_walls', 'shape': 'wall', 'x': 1, 'y': 1}",
     .refused = "invalid_argument shape"},
    {.req = "{'cmd': 'add_walls', 'x': 1000, 'y': 0, 'w': 5, 'h': 5}", .refused = "out_of_range x"},
    {.req = "{'cmd': 'add_walls', 'x': 0, 'y': 0, 'w': 1, 'h': 1e6}", .refused = "out_of_range h"},
    {.req = "{'cmd': 'clear_walls', 'shape': 'disc', 'x': 1, 'y': 1, 'r': 1000}",
     .refused = "out_of_range r"},
    {.before = "[{'cmd': 'add_walls', 'x': 0, 'y': 0, 'w': 48, 'h': 10}]",
     .req = "{'cmd': 'clear_walls', 'x': 0, 'y': 0, 'w': 48, 'h': 10}",
     .want = "{'removed': 0, 'particles': 200}",
     .fx = fx_unwalled},
    {.req = "{'cmd': 'clear_walls', 'shape': 'triangle', 'x': 1, 'y': 1}",
     .refused = "invalid_argument shape"},
    {.req = "{'cmd': 'clear_walls', 'shape': 'disc', 'x': 1, 'y': 1, 'r': 0}",
     .refused = "out_of_range r"},
    /* -- set, get -- */
    {.req = "{'cmd': 'set', 'name': 'SA', 'value': 30}",
     .then = "[[{'cmd': 'get', 'name': 'SA'}, {'name': 'SA', 'value': 30}]]"},
    {.req = "{'cmd': 'set', 'name': 'turn_random', 'value': true}",
     .then = "[[{'cmd': 'get', 'name': 'turn_random'}, {'value': true}]]"},
    {.req = "{'cmd': 'set', 'params': {'SA': 60, 'RA': 30, 'oscillatory': true}}",
     .then = "[[{'cmd': 'get'}, {'params': {'SA': 60, 'RA': 30, 'oscillatory': true,"
             " 'SO': 15}}]]"},
    {.req = "{'cmd': 'set', 'params': {'SA': 60}, 'name': 'RA'}",
     .refused = "invalid_argument params"},
    {.req = "{'cmd': 'set', 'name': 'XYZ', 'value': 1}", .refused = "unknown_name name"},
    {.req = "{'cmd': 'set', 'params': {'XYZ': 1}}", .refused = "unknown_name name"},
    {.req = "{'cmd': 'set', 'name': 'oscillatory', 'value': 1}", .refused = "wrong_type value"},
    {.req = "{'cmd': 'set', 'name': 'periodic', 'value': 0}", .refused = "wrong_type value"},
    {.req = "{'cmd': 'set', 'params': {'turn_random': 1}}", .refused = "wrong_type value"},
    {.req = "{'cmd': 'set', 'name': 'SA', 'value': true}", .refused = "wrong_type value"},
    {.req = "{'cmd': 'set', 'name': 'SA', 'value': 500}", .refused = "out_of_range value"},
    {.req = "{'cmd': 'set', 'params': {'SA': 60, 'RA': 500}}", /* all or nothing */
     .refused = "out_of_range RA"},
    {.req = "{'cmd': 'set', 'name': 'SA'}", .refused = "missing_field value"},
    {.req = "{'cmd': 'get', 'name': 'SA'}", .want = "{'name': 'SA', 'value': 90}"},
    {.req = "{'cmd': 'get', 'name': 'oscillatory'}", .want = "{'value': false}"},
    {.req = "{'cmd': 'get'}",
     .want = "{'params': {'SA': 90, 'RA': 45, 'SO': 15, 'SS': 1, 'depT': 5, 'damping': 0.07,"
             " 'pID': 0.05, 'pCD': 0, 'oscillatory': false, 'turn_random': false,"
             " 'periodic': false, 'attract_value': 10, 'attract_covered': 2.5}}"},
    {.req = "{'cmd': 'get', 'name': 'XYZ'}", .refused = "unknown_name name"},
    /* -- pause, resume, lockstep, rate -- */
    {.req = "{'cmd': 'pause'}",
     .want = "{'mode': 'paused'}",
     .then = "[[{'cmd': 'status'}, {'mode': 'paused'}]]",
     .fx = fx_paused},
    {.req = "{'cmd': 'resume'}",
     .want = "{'mode': 'running'}",
     .then = "[[{'cmd': 'status'}, {'mode': 'running'}]]",
     .fx = fx_running},
    {.before = "[{'cmd': 'pause'}]",
     .req = "{'cmd': 'lockstep'}",
     .want = "{'mode': 'lockstep'}",
     .then = "[[{'cmd': 'status'}, {'mode': 'lockstep'}]]",
     .fx = fx_lockstep},
    {.req = "{'cmd': 'pause', 'n': 1}", .refused = "unknown_name n"},
    {.req = "{'cmd': 'resume', 'rate': 5}", .refused = "unknown_name rate"},
    {.req = "{'cmd': 'lockstep', 'n': 1}", .refused = "unknown_name n"},
    {.req = "{'cmd': 'rate', 'steps_per_s': 10}",
     .want = "{'rate': 10}",
     .then = "[[{'cmd': 'status'}, {'rate': 10}]]"},
    {.req = "{'cmd': 'rate', 'steps_per_s': 0}",
     .want = "{'rate': 0}",
     .then = "[[{'cmd': 'status'}, {'rate': 0}]]"},
    {.req = "{'cmd': 'rate', 'steps_per_s': 0.001}", .refused = "out_of_range steps_per_s"},
    {.req = "{'cmd': 'rate'}", .refused = "missing_field steps_per_s"},
    /* -- the barrier (BASE is in lockstep) -- */
    {.req = "{'cmd': 'barrier_join', 'quorum': 2}",
     .want = "{'members': ['tester'], 'quorum': 2, 'started': false}"},
    {.req = "{'cmd': 'barrier_join', 'quorum': 17}", .refused = "out_of_range quorum"},
    {.req = "{'cmd': 'barrier_join', 'quorum': 0}", .refused = "out_of_range quorum"},
    {.before = "[{'cmd': 'barrier_join'}]",
     .req = "{'cmd': 'barrier_leave'}",
     .want = "{'members': []}"},
    {.req = "{'cmd': 'barrier_leave'}", .refused = "bad_state"}, /* not a member */
    {.before = "[{'cmd': 'barrier_join'}]",
     .req = "{'cmd': 'barrier_step', 'n': 2}",
     .want = "{'step': 2, 'state_hash': '~hex16'}"},
    {.before = "[{'cmd': 'barrier_join'}, {'cmd': 'resume'}]",
     .req = "{'cmd': 'barrier_step', 'n': 2}",
     .refused = "bad_state"},
    {.before = "[{'cmd': 'barrier_join'}]",
     .req = "{'cmd': 'barrier_step', 'n': 21}",
     .refused = "limit_exceeded n"},
    {.before = "[{'cmd': 'barrier_join'}]",
     .req = "{'cmd': 'barrier_step', 'commands': [{'cmd': 'nonsense'}]}",
     .refused = "unknown_name commands"},
    /* load ends the round it would run in; list's reply grows with the stimuli */
    {.config = persist_config,
     .before = "[{'cmd': 'save', 'name': 's'}, {'cmd': 'barrier_join'}]",
     .req = "{'cmd': 'barrier_step', 'commands': [{'cmd': 'load', 'name': 's'}]}",
     .refused = "invalid_argument commands"},
    {.before = "[{'cmd': 'barrier_join'}]",
     .req = "{'cmd': 'barrier_step', 'commands': [{'cmd': 'status'}, {'cmd': 'list'}]}",
     .refused = "invalid_argument commands"},
    /* What a batch works over is bounded: 2 lattices of cells (BARRIER_MAX_LATTICES). */
    {.before = "[{'cmd': 'barrier_join'}]",
     .req = "{'cmd': 'barrier_step', 'commands': [{'cmd': 'add_walls', 'x': 0, 'y': 0, 'w': 48,"
            " 'h': 48}, {'cmd': 'clear_walls', 'shape': 'disc', 'x': 24, 'y': 24, 'r': 192}]}",
     .want = "{'step': 1}"}, /* accepted (this harness does not run batches) */
    {.before = "[{'cmd': 'barrier_join'}]",
     .req = "{'cmd': 'barrier_step', 'commands': [{'cmd': 'add_walls', 'x': 0, 'y': 0, 'w': 48,"
            " 'h': 48}, {'cmd': 'clear_walls', 'shape': 'disc', 'x': 24, 'y': 24, 'r': 192},"
            " {'cmd': 'add_walls', 'x': 0, 'y': 0, 'w': 1, 'h': 1}]}",
     .refused = "limit_exceeded commands"},
    {.before = "[{'cmd': 'barrier_join'}]",
     .req = "{'cmd': 'barrier_step', 'commands': [{'cmd': 'status', 'hash': true},"
            " {'cmd': 'add_blob', 'x': 5, 'y': 5, 'n': 1}, {'cmd': 'place', 'n': 1}]}",
     .refused = "limit_exceeded commands"},
    {.before = "[{'cmd': 'barrier_join'}]", /* a stimulus not there yet may be any size */
     .req = "{'cmd': 'barrier_step', 'commands': [{'cmd': 'change', 'stimulus': $9, 'r': 1},"
            " {'cmd': 'move', 'stimulus': $9, 'x': 1, 'y': 1},"
            " {'cmd': 'change', 'stimulus': $9, 'r': 1}]}",
     .refused = "limit_exceeded commands"},
    {.before = "[{'cmd': 'barrier_join'}]", /* small stimuli count as small */
     .req = "{'cmd': 'barrier_step', 'commands': [{'cmd': 'move', 'stimulus': $1, 'x': 10,"
            " 'y': 10}, {'cmd': 'change', 'stimulus': $1, 'radius': 3}, {'cmd': 'move',"
            " 'stimulus': $1, 'x': 12, 'y': 10}, {'cmd': 'status', 'hash': false}]}",
     .want = "{'step': 1}"},
    /* -- snapshots (persist_config has a data directory, BASE none) -- */
    {.config = persist_config,
     .before = "[{'cmd': 'step', 'n': 2}]",
     .req = "{'cmd': 'save', 'name': 'condensed-1'}",
     .want = "{'name': 'condensed-1', 'snapshot_step': 2, 'state_hash': '~hex16', 'bytes': '~int'}",
     .then = "[[{'cmd': 'snapshots'}, {'snapshots': '~array'}]]"},
    {.config = persist_config, .req = "{'cmd': 'save'}", .want = "{'name': '~str'}"},
    {.req = "{'cmd': 'save', 'name': 'a'}", .refused = "bad_state"},
    {.config = persist_config, .req = "{'cmd': 'save', 'name': '../out'}",
     .refused = "invalid_argument name"},
    {.config = persist_config, .req = "{'cmd': 'save', 'name': '/etc/passwd'}",
     .refused = "invalid_argument name"},
    {.config = persist_config, .req = "{'cmd': 'save', 'name': 7}", .refused = "wrong_type name"},
    /* one save or load per persistence.save_interval_s: each writes the whole world */
    {.config = slow_saves_config, .before = "[{'cmd': 'save', 'name': 'a'}]",
     .req = "{'cmd': 'save', 'name': 'b'}", .refused = "limit_exceeded"},
    {.config = slow_saves_config, .before = "[{'cmd': 'save', 'name': 'a'}]",
     .req = "{'cmd': 'load', 'name': 'a'}", .refused = "limit_exceeded"},
    {.config = persist_config,
     .before = "[{'cmd': 'save', 'name': 'start'}, {'cmd': 'step', 'n': 3}]",
     .req = "{'cmd': 'load', 'name': 'start'}",
     .want = "{'name': 'start', 'snapshot_step': 0, 'state_hash': '~hex16'}",
     .then = "[[{'cmd': 'status'}, {'step': 0}]]"},
    {.req = "{'cmd': 'load', 'name': 'start'}", .refused = "bad_state"},
    {.config = persist_config, .req = "{'cmd': 'load', 'name': 'nothing-saved'}",
     .refused = "not_found name"},
    {.config = persist_config, .req = "{'cmd': 'load', 'name': '..'}",
     .refused = "invalid_argument name"},
    {.config = persist_config, .req = "{'cmd': 'load'}", .refused = "missing_field name"},
    {.config = persist_config, .req = "{'cmd': 'snapshots'}", .want = "{'snapshots': '~array'}"},
    {.req = "{'cmd': 'snapshots'}", .refused = "bad_state"},
    /* -- step -- */
    {.req = "{'cmd': 'step', 'n': 3}",
     .want = "{'step': 3, 'blobs': '~array', 'strays': '~int', 'blobs_step': 3,"
             " 'state_hash': '~hex16'}",
     .fx = fx_stepped},
    {.req = "{'cmd': 'step'}", .want = "{'step': 1}", .fx = fx_stepped},
    {.before = "[{'cmd': 'pause'}]",
     .req = "{'cmd': 'step', 'n': 20}",
     .want = "{'step': 20}",
     .then = "[[{'cmd': 'status'}, {'step': 20, 'mode': 'paused'}]]",
     .fx = fx_stepped},
    {.before = "[{'cmd': 'resume'}]", .req = "{'cmd': 'step', 'n': 2}", .refused = "bad_state"},
    {.req = "{'cmd': 'step', 'n': 21}", .refused = "limit_exceeded n"}, /* max_step */
    {.req = "{'cmd': 'step', 'n': 0}", .refused = "out_of_range n"},
    /* -- reset -- */
    {.before = "[{'cmd': 'attract', 'x': 5, 'y': 5}, {'cmd': 'step', 'n': 3},"
               " {'cmd': 'place', 'n': 5}]",
     .req = "{'cmd': 'reset', 'seed': 5}",
     .want = "{'seed': 5, 'step': 0}",
     /* the setup's world again, its stimuli with new ids ($4, $5) */
     .then = "[[{'cmd': 'status'}, {'seed': 5, 'step': 0, 'particles': 200, 'stimuli': 2}],"
             " [{'cmd': 'list'}, {'stimuli': [{'stimulus': $4, 'kind': 'attract'},"
             " {'stimulus': $5, 'kind': 'light'}]}]]",
     .fx = fx_reset},
    {.req = "{'cmd': 'reset'}", .want = "{'seed': 1}", .fx = fx_reset}, /* the current seed */
    {.config = image_config,
     .req = "{'cmd': 'reset', 'seed': 3}",
     .want = "{'seed': 3}",
     .fx = fx_reset},
    {.config = image_config,
     .hook = remove_image,
     .req = "{'cmd': 'reset', 'seed': 5}",
     .refused = "io_error"},
    /* the image shrank: other walls than the config's (whose lattice is in its hash), so
     * refused before anything is built, and the seed stays 1 */
    {.config = image_config,
     .hook = shrink_image,
     .req = "{'cmd': 'reset', 'seed': 5}",
     .refused = "io_error",
     .then = "[[{'cmd': 'status'}, {'seed': 1}]]"},
    {.req = "{'cmd': 'reset', 'seed': -1}", .refused = "out_of_range seed"},
    /* -- status, blobs -- */
    {.req = "{'cmd': 'status'}",
     .want = "{'instance': '1234567890abcdef', 'mode': 'lockstep', 'rate': 50, 'particles': 200,"
             " 'blobs': 0, 'blobs_step': -1, 'stimuli': 2, 'seed': 1, 'clients': 0,"
             " 'commands_served': '~int', 'commands_rejected': '~int', 'auth': 'none',"
             " 'clients_refused': 0, 'stimuli_released': 0, 'connections': 0,"
             " 'connections_refused': 0, 'connections_shed': 0, 'held_in_bytes': 0,"
             " 'held_out_bytes': 0, 'queued_steps': 0, 'frames_too_large': 0,"
             " 'config_hash': '~hex16', 'width': 48, 'height': 48, 'state_hash': null}"},
    {.req = "{'cmd': 'status', 'hash': true}",
     .want = "{'state_hash': '~hex16'}",
     .fx = fx_status_hash},
    {.before = "[{'cmd': 'blobs'}, {'cmd': 'step', 'n': 2}]", /* the last analysis */
     .req = "{'cmd': 'status', 'hash': false}",
     .want = "{'blobs': 1, 'blobs_step': 2, 'step': 2, 'state_hash': null}"},
    {.req = "{'cmd': 'status', 'hash': 'yes'}", .refused = "wrong_type hash"},
    {.req = "{'cmd': 'blobs'}",
     .want = "{'blobs': '~array', 'strays': '~int', 'blobs_step': 0}",
     .fx = fx_blobs},
    {.before = "[{'cmd': 'step', 'n': 5}]",
     .req = "{'cmd': 'blobs'}",
     .want = "{'blobs_step': 5}",
     .fx = fx_blobs},
    {.req = "{'cmd': 'blobs', 'n': 1}", .refused = "unknown_name n"},
    /* -- telemetry -- */
    {.req = "{'cmd': 'telemetry', 'frame_hz': 10, 'frame_max_bytes': 1500,"
            " 'frame_downsample': 2, 'blobs_every': 7, 'blobs_hz': 12, 'frame_every': 5}",
     .want = "{'frame_hz': 10, 'frame_max_bytes': 1500, 'frame_downsample': 2,"
             " 'blobs_every': 7, 'blobs_hz': 12, 'frame_every': 5}",
     .then = "[[{'cmd': 'telemetry'}, {'frame_hz': 10, 'frame_max_bytes': 1500,"
             " 'frame_downsample': 2, 'blobs_every': 7, 'blobs_hz': 12, 'frame_every': 5}]]"},
    {.req = "{'cmd': 'telemetry'}",
     .want = "{'frame_hz': 5, 'frame_max_bytes': 2048, 'frame_downsample': 0,"
             " 'blobs_every': 10, 'blobs_hz': 30, 'frame_every': 0}"},
    {.before = "[{'cmd': 'telemetry', 'frame_hz': 0}]",
     .req = "{'cmd': 'telemetry'}",
     .want = "{'frame_hz': 0}"},
    {.req = "{'cmd': 'telemetry', 'frame_hz': 31}", .refused = "limit_exceeded frame_hz"},
    {.req = "{'cmd': 'telemetry', 'frame_hz': 0.001}", .refused = "out_of_range frame_hz"},
    {.req = "{'cmd': 'telemetry', 'blobs_hz': 0.005}", .refused = "out_of_range blobs_hz"},
    {.req = "{'cmd': 'telemetry', 'frame_max_bytes': 4096}",
     .refused = "limit_exceeded frame_max_bytes"},
    {.req = "{'cmd': 'telemetry', 'frame_downsample': 1}", /* 2304 bytes > 2048 */
     .refused = "invalid_argument frame_downsample"},
    {.config = FULL_FRAMES,
     .req = "{'cmd': 'telemetry', 'frame_max_bytes': 2048}",
     .refused = "invalid_argument frame_max_bytes"},
    {.config = NO_FRAME_HZ,
     .req = "{'cmd': 'telemetry', 'frame_every': 5}",
     .refused = "limit_exceeded frame_every"},
    {.req = "{'cmd': 'telemetry', 'blobs_every': 7, 'frame_hz': 1000}", /* all or nothing */
     .refused = "limit_exceeded frame_hz"},
    /* -- frame -- */
    {.req = "{'cmd': 'frame', 'downsample': 2}",
     .want = "{'kind': 'flux', 'width': 24, 'height': 24, 'x0': 0, 'y0': 0, 'downsample': 2,"
             " 'scale': '~num', 'data': '~bin:576'}",
     .fx = fx_frame},
    {.req = "{'cmd': 'frame', 'x0': 4, 'y0': 6, 'w': 10, 'h': 5}",
     .want = "{'width': 10, 'height': 5, 'x0': 4, 'y0': 6, 'downsample': 1, 'data': '~bin:50'}",
     .fx = fx_frame},
    {.req = "{'cmd': 'frame', 'downsample': 5, 'scale': 2.5}",
     .want = "{'width': 10, 'height': 10, 'scale': 2.5, 'data': '~bin:100'}",
     .fx = fx_frame},
    {.req = "{'cmd': 'frame', 'kind': 'occupancy', 'x0': 20, 'y0': 20, 'w': 8, 'h': 8}",
     .want = "{'kind': 'occupancy', 'width': 8, 'height': 8, 'scale': 1, 'data': '~bin:64'}",
     .fx = fx_frame_occupied},
    {.config = FULL_FRAMES,
     .req = "{'cmd': 'frame'}",
     .want = "{'width': 48, 'height': 48, 'data': '~bin:2304'}",
     .fx = fx_frame},
    {.req = "{'cmd': 'frame'}", .refused = "limit_exceeded downsample"}, /* max_frame_bytes */
    {.req = "{'cmd': 'frame', 'x0': 0, 'y0': 0, 'w': 4}", .refused = "missing_field h"},
    {.req = "{'cmd': 'frame', 'y0': 0, 'w': 4, 'h': 4}", .refused = "missing_field x0"},
    {.req = "{'cmd': 'frame', 'x0': 40, 'y0': 0, 'w': 20, 'h': 4}", .refused = "out_of_range w"},
    {.req = "{'cmd': 'frame', 'x0': 48, 'y0': 0, 'w': 1, 'h': 4}", .refused = "out_of_range x0"},
    {.req = "{'cmd': 'frame', 'x0': 0, 'y0': 0, 'w': 4, 'h': 50}", .refused = "out_of_range h"},
    {.req = "{'cmd': 'frame', 'kind': 'heat', 'downsample': 2}",
     .refused = "invalid_argument kind"},
    {.req = "{'cmd': 'frame', 'downsample': 2, 'scale': 0}", .refused = "out_of_range scale"},
    /* -- the envelope -- */
    {.req = "{'cmd': 'explode'}", .refused = "unknown_name cmd"},
    {.req = "{'x': 1}", .refused = "missing_field cmd"},
};

#define NCASES (sizeof cases / sizeof cases[0])

/* ---- running a case -------------------------------------------------------------------- */

static void run_before(memd *m, const char *before, const char *label)
{
    cJSON *list = parse(m, before);
    for (const cJSON *j = list->child; j; j = j->next) {
        reply r;
        send_json(m, j, -1, &r);
        char *text = cJSON_PrintUnformatted(j);
        CHECKF(is_ok(r.map), "%s: before it, %s was refused", label, text);
        free(text);
        done(&r);
    }
    cJSON_Delete(list);
}

/* check_envelope: every reply is one map with ok, step, instance and the echoed id; a
 * refusal also has error, message and field. */
static void check_envelope(const msgpack_object *o, int64_t id, bool refused, const char *label)
{
    char s[32] = "";
    CHECKF(o, "%s: no reply map", label);
    if (!o)
        return;
    const msgpack_object *ok = entry(o, "ok");
    CHECKF(ok && ok->type == MSGPACK_OBJECT_BOOLEAN, "%s: ok", label);
    CHECKF(num(o, "step") >= 0, "%s: step", label);
    CHECKF(entry_str(o, "instance", s, sizeof s) && !strcmp(s, "1234567890abcdef"), "%s: instance",
           label);
    CHECKF(num(o, "id") == (double)id, "%s: id not echoed", label);
    if (refused) {
        char msg[300] = "";
        CHECKF(entry_str(o, "message", msg, sizeof msg) && msg[0], "%s: message", label);
        CHECKF(entry(o, "field") && entry(o, "field")->type == MSGPACK_OBJECT_STR, "%s: field",
               label);
    }
}

/* check_listed: the stimulus the reply names is listed as the pattern says. */
static void check_listed(memd *m, const msgpack_object *o, const char *pattern, const char *label)
{
    reply l;
    const msgpack_object *s = listed_stim(ask(m, "{'cmd': 'list'}", &l), num(o, "stimulus"));
    CHECKF(s && matches(m, s, pattern, label), "%s: not listed as %s", label, pattern);
    done(&l);
}

static void check_then(memd *m, const char *then, const char *label)
{
    cJSON *list = parse(m, then);
    for (const cJSON *pair = list->child; pair; pair = pair->next) {
        reply r;
        send_json(m, cJSON_GetArrayItem(pair, 0), -1, &r);
        char *want = cJSON_PrintUnformatted(cJSON_GetArrayItem(pair, 1));
        CHECKF(matches(m, r.map, want, label), "%s: then %s", label, want);
        free(want);
        done(&r);
    }
    cJSON_Delete(list);
}

static void run_case(const cmd_case *k, int64_t id)
{
    const char *label = k->req;
    ph_msg msg;
    if (k->config == image_config)
        write_image(48, 48);
    if (k->config == persist_config || k->config == slow_saves_config)
        clear_data();
    char config[2048];
    json_text(k->config ? k->config : BASE, 0, config, sizeof config);
    memd *m = memd_open(config, INSTANCE, &msg);
    CHECKF(m, "%s: the config is refused: %s", label, msg.text);
    if (!m)
        return;
    if (k->before)
        run_before(m, k->before, label);
    if (k->hook)
        k->hook();
    snapshot before, after;
    snap_take(m, &before);
    cJSON *req = parse(m, k->req);
    reply r;
    const msgpack_object *o = send_json(m, req, id, &r);
    cJSON_Delete(req);
    check_envelope(o, id, k->refused != NULL, label);
    if (k->refused) {
        char got[96];
        memd_outcome(&r, got, sizeof got);
        CHECKF(!strcmp(got, k->refused), "%s: \"%s\", expected \"%s\"", label, got, k->refused);
        snap_take(m, &after);
        snap_same(&before, &after, label);
        snap_free(&after);
    } else {
        char got[96];
        memd_outcome(&r, got, sizeof got);
        CHECKF(is_ok(o), "%s: refused (%s)", label, got);
        if (k->want)
            CHECKF(matches(m, o, k->want, label), "%s: the reply", label);
        if (k->listed)
            check_listed(m, o, k->listed, label);
        if (k->then)
            check_then(m, k->then, label);
        if (k->fx)
            k->fx(m, &before, o);
    }
    done(&r);
    snap_free(&before);
    memd_close(m);
}

static void test_cases(void)
{
    size_t refusals = 0;
    for (size_t i = 0; i < NCASES; i++) {
        run_case(&cases[i], (int64_t)i + 100);
        refusals += cases[i].refused != NULL;
    }
    fprintf(stderr, "  %zu rows: %zu successes, %zu refusals\n", NCASES, NCASES - refusals,
            refusals);
}

/* case_command: the command a row tests (its request's "cmd"). */
static void case_command(const cmd_case *k, char *out, size_t cap)
{
    char buf[8192];
    json_text(k->req, 0, buf, sizeof buf);
    cJSON *j = cJSON_Parse(buf), *c = cJSON_GetObjectItemCaseSensitive(j, "cmd");
    snprintf(out, cap, "%s", cJSON_IsString(c) ? c->valuestring : "");
    cJSON_Delete(j);
}

/* Every command of the daemon's table has a success row and a refusal row above. */
static void test_coverage(void)
{
    const cmd_field *fs;
    size_t n;
    const char *cmd;
    for (size_t c = 0; (cmd = cmd_info(c, &fs, &n)); c++) {
        int ok = 0, refused = 0;
        for (size_t i = 0; i < NCASES; i++) {
            char name[32];
            case_command(&cases[i], name, sizeof name);
            if (!strcmp(name, cmd))
                cases[i].refused ? refused++ : ok++;
        }
        CHECKF(ok > 0 && refused > 0, "command %s: %d success rows, %d refusal rows in cases[]",
               cmd, ok, refused);
    }
}

/* ---- cases derived from the command table ---------------------------------------------- */

static memd *table_world;

/* A request under construction, packed directly (for NaN and exact types). */
typedef struct {
    msgpack_sbuffer sb;
    msgpack_packer pk;
} req;

static void req_start(req *q, const char *cmd, uint32_t extra)
{
    msgpack_sbuffer_init(&q->sb);
    msgpack_packer_init(&q->pk, &q->sb, msgpack_sbuffer_write);
    msgpack_pack_map(&q->pk, 1 + extra);
    proto_pack_str(&q->pk, "cmd");
    proto_pack_str(&q->pk, cmd);
}

/* expect_refusal sends q and checks its outcome and that nothing changed. */
static void expect_refusal(req *q, const char *want, const char *label)
{
    memd *m = table_world;
    snapshot before, after;
    snap_take(m, &before);
    reply r;
    memd_request(m, CLIENT, q->sb.data, q->sb.size, &r);
    msgpack_sbuffer_destroy(&q->sb);
    char got[96];
    memd_outcome(&r, got, sizeof got);
    CHECKF(!strcmp(got, want), "%s: \"%s\", expected \"%s\"", label, got, want);
    done(&r);
    snap_take(m, &after);
    snap_same(&before, &after, label);
    snap_free(&before), snap_free(&after);
}

/* A value to pack for a field. */
typedef enum { V_STR, V_NUM, V_NAN, V_LIST, V_VALID, V_BOOL_AS_INT } vkind;

static void pack_valid(msgpack_packer *pk, const cmd_field *f)
{
    switch (f->type) {
    case CMD_NUM:
    case CMD_INT:
        /* inside the range: its middle if open, else lo when positive, else 1 or hi */
        msgpack_pack_double(pk, f->open     ? (f->lo + f->hi) / 2
                                : f->lo > 0 ? f->lo
                                : f->hi < 1 ? f->hi
                                            : 1);
        break;
    case CMD_STR:
        proto_pack_str(pk, "x");
        break;
    case CMD_BOOL:
        msgpack_pack_true(pk);
        break;
    default:
        msgpack_pack_nil(pk);
    }
}

static void pack_value(msgpack_packer *pk, const cmd_field *f, vkind k, double v)
{
    if (k == V_STR)
        proto_pack_str(pk, "a string");
    else if (k == V_NUM)
        msgpack_pack_double(pk, v);
    else if (k == V_NAN)
        msgpack_pack_double(pk, NAN);
    else if (k == V_LIST)
        msgpack_pack_array(pk, 0);
    else if (k == V_BOOL_AS_INT)
        msgpack_pack_int(pk, 1);
    else
        pack_valid(pk, f);
}

/* pack_required packs every required field of fs but `but`, valid. */
static void pack_required(req *q, const cmd_field *fs, size_t n, const cmd_field *but)
{
    for (size_t i = 0; i < n; i++)
        if (fs[i].required && &fs[i] != but) {
            proto_pack_str(&q->pk, fs[i].name);
            pack_valid(&q->pk, &fs[i]);
        }
}

static uint32_t count_required(const cmd_field *fs, size_t n, const cmd_field *but)
{
    uint32_t k = 0;
    for (size_t i = 0; i < n; i++)
        k += fs[i].required && &fs[i] != but;
    return k;
}

/* probe sends command `cmd` with field f set as asked and the other required fields
 * valid: the error code must be `want`, naming the field. */
static void probe(const char *cmd, const cmd_field *fs, size_t n, const cmd_field *f, vkind k,
                  double v, const char *want)
{
    req q;
    req_start(&q, cmd, count_required(fs, n, f) + 1);
    pack_required(&q, fs, n, f);
    proto_pack_str(&q.pk, f->name);
    pack_value(&q.pk, f, k, v);
    char label[96], outcome[96];
    snprintf(label, sizeof label, "%s.%s (kind %d, %g)", cmd, f->name, (int)k, v);
    snprintf(outcome, sizeof outcome, "%s %s", want, f->name);
    expect_refusal(&q, outcome, label);
}

/* missing sends command `cmd` with every required field but f. */
static void missing(const char *cmd, const cmd_field *fs, size_t n, const cmd_field *f)
{
    req q;
    req_start(&q, cmd, count_required(fs, n, f));
    pack_required(&q, fs, n, f);
    char label[96], outcome[96];
    snprintf(label, sizeof label, "%s without %s", cmd, f->name);
    snprintf(outcome, sizeof outcome, "missing_field %s", f->name);
    expect_refusal(&q, outcome, label);
}

static void test_table(void)
{
    ph_msg msg;
    char config[2048];
    json_text(BASE, 0, config, sizeof config);
    table_world = memd_open(config, INSTANCE, &msg);
    CHECKF(table_world, "%s", msg.text);
    if (!table_world)
        return;
    const cmd_field *fs;
    size_t n, cases_run = 0;
    const char *cmd;
    for (size_t c = 0; (cmd = cmd_info(c, &fs, &n)); c++) {
        for (size_t i = 0; i < n; i++) {
            const cmd_field *f = &fs[i];
            bool number = f->type == CMD_NUM || f->type == CMD_INT;
            if (f->type != CMD_ANY)
                probe(cmd, fs, n, f, f->type == CMD_STR ? V_NUM : V_STR, 1, "wrong_type"),
                    cases_run++;
            if (f->type == CMD_POINTS || f->type == CMD_MAP || f->type == CMD_BOOL)
                probe(cmd, fs, n, f, f->type == CMD_MAP ? V_LIST : V_BOOL_AS_INT, 0, "wrong_type"),
                    cases_run++;
            if (number) {
                probe(cmd, fs, n, f, V_NAN, 0, "out_of_range"), cases_run++;
                if (f->hi < 9e18)
                    probe(cmd, fs, n, f, V_NUM, f->hi * 2 + 1, "out_of_range"), cases_run++;
                probe(cmd, fs, n, f, V_NUM, f->lo > -1e300 ? f->lo - 1 : -INFINITY, "out_of_range"),
                    cases_run++;
            }
            if (f->required)
                missing(cmd, fs, n, f), cases_run++;
        }
    }
    CHECKF(cases_run > 150, "only %zu cases", cases_run);
    fprintf(stderr, "  %zu cases from the command table\n", cases_run);
    memd_close(table_world);
}

/* ---- what the table cannot say --------------------------------------------------------- */

/* reset inside the setup is refused: the config that asks for it does not load. */
static void test_reset_in_setup(void)
{
    ph_msg msg = {""};
    char config[512];
    json_text("{'arena': {'width': 16, 'height': 16}, 'setup': [{'cmd': 'reset'}]}", 0, config,
              sizeof config);
    memd *m = memd_open(config, INSTANCE, &msg);
    CHECKF(!m && strstr(msg.text, "reset cannot run inside the setup") &&
               strstr(msg.text, "bad_state") && strstr(msg.text, "setup[0]"),
           "%s", msg.text);
    memd_close(m);
}

/* Ids start above the instance's base, go on (not restart) after a reset, and do not
 * enter the hash: two instances, the same commands, the same state. */
static void test_ids(void)
{
    ph_msg msg;
    char config[2048];
    json_text(BASE, 0, config, sizeof config);
    memd *a = memd_open(config, INSTANCE, &msg), *b = memd_open(config, ~INSTANCE, &msg);
    CHECK(a && b);
    if (!a || !b)
        return;
    CHECK(memd_stim_base(a) != memd_stim_base(b) && memd_stim_base(a) > 0);
    double id = ask_num(a, "{'cmd': 'attract', 'x': 10, 'y': 10}", "stimulus");
    CHECK(id == memd_stim_base(a) + 3);
    ask_num(b, "{'cmd': 'attract', 'x': 10, 'y': 10}", "stimulus");
    CHECK(memd_hash(a) == memd_hash(b));
    ask_num(a, "{'cmd': 'reset'}", "seed");
    CHECK(ask_num(a, "{'cmd': 'attract', 'x': 10, 'y': 10}", "stimulus") == id + 3);
    memd_close(a), memd_close(b);
}

/* A step stopped by shutdown is answered interrupted with steps_done. */
static void test_interrupted(void)
{
    ph_msg msg;
    char config[2048];
    json_text(BASE, 0, config, sizeof config);
    memd *m = memd_open(config, INSTANCE, &msg);
    CHECK(m);
    if (!m)
        return;
    reply r;
    memd_step_interrupted(m, 7, 3, "shutting down", &r);
    CHECK(matches(m, r.map, "{'ok': false, 'error': 'interrupted', 'steps_done': 3}", "step"));
    done(&r);
    memd_step_interrupted(m, 7, 0, "shutting down", &r); /* none ran: nothing changed */
    CHECK(matches(m, r.map, "{'ok': false, 'error': 'bad_state', 'steps_done': 0}", "step"));
    done(&r);
    memd_close(m);
}

/* ---- the arena image ------------------------------------------------------------------- */

static void write_image(int w, int h)
{
    FILE *f = fopen(image_path, "wb");
    if (!f)
        abort();
    fprintf(f, "P5\n%d %d\n255\n", w, h);
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++)
            fputc(y >= h - 4 ? 128 : 255, f); /* the bottom 4 rows: the start region */
    fclose(f);
}

static void remove_image(void)
{
    unlink(image_path);
}

/* remove_tree removes path and what it holds (a data directory: files and one level of
 * subdirectories, saved/). */
static void remove_tree(const char *path)
{
    DIR *d = opendir(path);
    struct dirent *e;
    while (d && (e = readdir(d))) {
        if (!strcmp(e->d_name, ".") || !strcmp(e->d_name, ".."))
            continue;
        char sub[512];
        snprintf(sub, sizeof sub, "%s/%s", path, e->d_name);
        if (unlink(sub) != 0)
            remove_tree(sub);
    }
    if (d)
        closedir(d);
    rmdir(path);
}

static void clear_data(void)
{
    remove_tree(data_dir);
}

static void make_image_config(void)
{
    snprintf(image_dir, sizeof image_dir, "/tmp/cmd_test.XXXXXX");
    if (!mkdtemp(image_dir))
        abort();
    snprintf(image_path, sizeof image_path, "%s/arena.pgm", image_dir);
    snprintf(image_config, sizeof image_config,
             "{'arena': {'image': '%s'}, 'run': {'mode': 'lockstep'},"
             " 'setup': [{'cmd': 'add_blob', 'x': 24, 'y': 24, 'n': 200}],"
             " 'commands': {'max_frame_bytes': 4096}, 'telemetry': {'frame_max_bytes': 4096}}",
             image_path);
    snprintf(data_dir, sizeof data_dir, "%s/data", image_dir);
    char base[sizeof BASE];
    snprintf(base, sizeof base, "%s", BASE);
    base[strlen(base) - 1] = 0; /* BASE with one more section */
    snprintf(persist_config, sizeof persist_config,
             "%s, 'persistence': {'dir': '%s', 'fsync': 'always', 'save_interval_s': 0}}",
             base, data_dir);
    snprintf(slow_saves_config, sizeof slow_saves_config,
             "%s, 'persistence': {'dir': '%s', 'save_interval_s': 60}}", base, data_dir);
}

/* get's describe gives every parameter's type and range from the parameter table (the
 * web page builds its sliders from it), and frame kind "walls" the arena's walls. */
static void test_describe_and_walls(void)
{
    ph_msg msg;
    char config[2048];
    json_text(BASE, 0, config, sizeof config);
    memd *m = memd_open(config, INSTANCE, &msg);
    CHECK(m);
    if (!m)
        return;
    reply r;
    const msgpack_object *o = ask(m, "{'cmd': 'get', 'describe': true}", &r);
    const msgpack_object *info = entry(o, "info");
    CHECK(is_ok(o) && info && info->type == MSGPACK_OBJECT_MAP &&
          info->via.map.size == (uint32_t)params_count() && entry(o, "params"));
    for (int i = 0; info && i < params_count(); i++) {
        const param_info *pi = params_info(i);
        const msgpack_object *one = entry(info, pi->name);
        char type[16] = "";
        CHECKF(entry_str(one, "type", type, sizeof type) &&
                   !strcmp(type, pi->type == PARAM_REAL ? "number" : "boolean"),
               "%s: type", pi->name);
        if (one && pi->type == PARAM_REAL)
            CHECKF(num(one, "min") == pi->min && num(one, "max") == pi->max,
                   "%s: [%g, %g] described as [%g, %g]", pi->name, pi->min, pi->max,
                   num(one, "min"), num(one, "max"));
    }
    done(&r);
    o = ask(m, "{'cmd': 'get', 'name': 'SS', 'describe': true}", &r);
    const msgpack_object *open = entry(entry(o, "info"), "min_open");
    CHECK(is_ok(o) && open && open->type == MSGPACK_OBJECT_BOOLEAN && open->via.boolean);
    done(&r);
    o = ask(m, "{'cmd': 'frame', 'kind': 'walls', 'downsample': 2}", &r); /* BASE: 2 KB */
    const msgpack_object *px = entry(o, "data");
    CHECK(is_ok(o) && px && px->type == MSGPACK_OBJECT_BIN && px->via.bin.size == 24 * 24);
    done(&r);
    memd_close(m);
}

int main(int argc, char **argv)
{
    static const tcase tests[] = {{"cases", test_cases}, {"coverage", test_coverage},
                                  {"table", test_table}, {"reset_in_setup", test_reset_in_setup},
                                  {"ids", test_ids},     {"interrupted", test_interrupted},
                                  {"describe_and_walls", test_describe_and_walls},
                                  {NULL, NULL}};
    make_image_config();
    int rc = tcase_main(tests, argc, argv);
    remove_image();
    clear_data();
    rmdir(image_dir);
    return rc;
}
