/* cpu_test.c - adversary: the most expensive requests and configs an attacker can build
 * within the size limits cost little. Each request is at most 64 KiB (the default
 * commands.max_message_bytes; larger ones are refused by srv.c before parsing) and runs
 * through cmd_execute on a live in-memory world, as the daemon runs it: it must take
 * under 5 ms, be refused with the expected error, and leave the state hash as it was.
 * Rendering it for the events channel (proto_to_json) must be as cheap. A config of
 * several MiB (the loader's limit is 4 MiB) must load, or be refused, in under a second.
 *
 *   cpu_test [CASE]     prints each case's cost
 */
#include "cmd.h"
#include "proto.h"

#include "tcase.h"

#include <inttypes.h>
#include <stdlib.h>
#include <time.h>

#define REQUEST_MAX 65536
#define REQUEST_BUDGET_S 0.005
#define CONFIG_BUDGET_S 1.0

/* Under AddressSanitizer every call costs several times more (.ci/sanitize); the budgets
 * grow tenfold there, which still fails the quadratic scans this test was written for
 * (300 ms a request, minutes a config). */
#if defined(__SANITIZE_ADDRESS__)
#define SANITIZED 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define SANITIZED 1
#endif
#endif
#ifndef SANITIZED
#define SANITIZED 0
#endif

static double budget(double release_s)
{
    const char *env = getenv("PHYSARUM_ADVERSARY_SANITIZED");
    return SANITIZED || (env && !strcmp(env, "1")) ? 10 * release_s : release_s;
}

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + ts.tv_nsec * 1e-9;
}

/* ---- the world ----------------------------------------------------------------------- */

static physd *world;

static physd *get_world(void)
{
    if (world)
        return world;
    ph_msg m = {""};
    const char *text = cfg_default_text();
    cfg_t *c = cfg_parse(text, strlen(text), "cpu_test", ".", &m);
    if (c)
        c->mode = CFG_LOCKSTEP;
    if (!c || !(world = physd_create(c, 0, &m))) {
        fprintf(stderr, "cannot build the world: %s\n", m.text);
        exit(2);
    }
    return world;
}

/* ---- building requests --------------------------------------------------------------- */

typedef struct {
    msgpack_sbuffer sb;
    msgpack_packer pk;
} req;

static void req_init(req *r)
{
    msgpack_sbuffer_init(&r->sb);
    msgpack_packer_init(&r->pk, &r->sb, msgpack_sbuffer_write);
}

static void pack_s(req *r, const char *s)
{
    proto_pack_str(&r->pk, s);
}

/* pack_key2 packs the i-th distinct two-byte key (no NUL byte: 255^2 of them). */
static void pack_key2(req *r, uint32_t i)
{
    char k[2] = {(char)(1 + i % 255), (char)(1 + i / 255 % 255)};
    msgpack_pack_str(&r->pk, 2);
    msgpack_pack_str_body(&r->pk, k, 2);
}

/* 16,000 distinct keys in 64 KB: the old duplicate check compared every pair. */
static void build_distinct_keys(req *r)
{
    msgpack_pack_map(&r->pk, 16000);
    pack_s(r, "cmd"), pack_s(r, "status");
    for (uint32_t i = 0; i < 15999; i++)
        pack_key2(r, i), msgpack_pack_nil(&r->pk);
}

/* ... and the same with the only duplicate last. */
static void build_duplicate_last(req *r)
{
    msgpack_pack_map(&r->pk, 16000);
    pack_s(r, "cmd"), pack_s(r, "status");
    for (uint32_t i = 0; i < 15998; i++)
        pack_key2(r, i), msgpack_pack_nil(&r->pk);
    pack_key2(r, 7), msgpack_pack_nil(&r->pk);
}

/* Long keys that differ only in their last bytes, so every comparison reads them all. */
static void build_long_keys(req *r)
{
    msgpack_pack_map(&r->pk, 1300);
    pack_s(r, "cmd"), pack_s(r, "status");
    for (uint32_t i = 0; i < 1299; i++) {
        char k[48];
        snprintf(k, sizeof k, "%041d%06" PRIu32, 0, i);
        pack_s(r, k), msgpack_pack_nil(&r->pk);
    }
}

/* set with a params map of 16,000 distinct unknown names. */
static void build_params_distinct(req *r)
{
    msgpack_pack_map(&r->pk, 2);
    pack_s(r, "cmd"), pack_s(r, "set");
    pack_s(r, "params");
    msgpack_pack_map(&r->pk, 16000);
    for (uint32_t i = 0; i < 16000; i++)
        pack_key2(r, i), msgpack_pack_nil(&r->pk);
}

/* set with one valid parameter 16,000 times: a duplicate key, like any other. */
static void build_params_repeated(req *r)
{
    msgpack_pack_map(&r->pk, 2);
    pack_s(r, "cmd"), pack_s(r, "set");
    pack_s(r, "params");
    msgpack_pack_map(&r->pk, 16000);
    for (uint32_t i = 0; i < 16000; i++)
        pack_s(r, "SA"), msgpack_pack_int(&r->pk, 90);
}

/* 8,000 small maps in the id, the last one with a duplicate key. */
static void build_many_maps(req *r)
{
    msgpack_pack_map(&r->pk, 2);
    pack_s(r, "cmd"), pack_s(r, "status");
    pack_s(r, "id");
    msgpack_pack_array(&r->pk, 8000);
    for (uint32_t i = 0; i < 8000; i++) {
        msgpack_pack_map(&r->pk, 2);
        pack_s(r, "a"), msgpack_pack_nil(&r->pk);
        pack_s(r, i == 7999 ? "a" : "b"), msgpack_pack_nil(&r->pk);
    }
}

/* An id nested as deep as 64 KB allows. */
static void build_deep(req *r)
{
    msgpack_pack_map(&r->pk, 2);
    pack_s(r, "cmd"), pack_s(r, "status");
    pack_s(r, "id");
    for (int i = 0; i < 65000; i++)
        msgpack_pack_array(&r->pk, 1);
    msgpack_pack_nil(&r->pk);
}

/* Nested 32 deep, the most msgpack-c decodes, in a map at every level. */
static void build_deep_maps(req *r)
{
    msgpack_pack_map(&r->pk, 2);
    pack_s(r, "cmd"), pack_s(r, "nope");
    pack_s(r, "id");
    for (int i = 0; i < 30; i++) {
        msgpack_pack_map(&r->pk, 1);
        pack_s(r, "k");
    }
    msgpack_pack_nil(&r->pk);
}

static void pack_polygon_head(req *r, const char *cmd, uint32_t npoints)
{
    msgpack_pack_map(&r->pk, 3);
    pack_s(r, "cmd"), pack_s(r, cmd);
    pack_s(r, "shape"), pack_s(r, "polygon");
    pack_s(r, "points");
    msgpack_pack_array(&r->pk, npoints);
}

/* A polygon of 16,000 points (at most 64 are allowed). */
static void build_polygon_many(req *r)
{
    pack_polygon_head(r, "irradiate", 16000);
    for (uint32_t i = 0; i < 16000; i++) {
        msgpack_pack_array(&r->pk, 2);
        msgpack_pack_int(&r->pk, (int)(i % 100)), msgpack_pack_int(&r->pk, 3);
    }
}

/* The largest polygon over the whole lattice, with a bad last point. */
static void build_polygon_bad_last(req *r)
{
    pack_polygon_head(r, "add_walls", 64);
    for (int i = 0; i < 63; i++) {
        msgpack_pack_array(&r->pk, 2);
        msgpack_pack_double(&r->pk, 100 + 300 * cos(i * 0.1)),
            msgpack_pack_double(&r->pk, 100 + 300 * sin(i * 0.1));
    }
    msgpack_pack_array(&r->pk, 2);
    pack_s(r, "x"), pack_s(r, "y");
}

/* A number field holding an array of 65,000 elements. */
static void build_wide_value(req *r)
{
    msgpack_pack_map(&r->pk, 4);
    pack_s(r, "cmd"), pack_s(r, "attract");
    pack_s(r, "y"), msgpack_pack_int(&r->pk, 5);
    pack_s(r, "radius"), msgpack_pack_int(&r->pk, 5);
    pack_s(r, "x");
    msgpack_pack_array(&r->pk, 65000);
    for (int i = 0; i < 65000; i++)
        msgpack_pack_nil(&r->pk);
}

/* A 64 KB string where a number belongs. */
static void build_long_string(req *r)
{
    static char s[65000];
    memset(s, 'A', sizeof s);
    msgpack_pack_map(&r->pk, 4);
    pack_s(r, "cmd"), pack_s(r, "attract");
    pack_s(r, "x"), msgpack_pack_int(&r->pk, 5);
    pack_s(r, "y"), msgpack_pack_int(&r->pk, 5);
    pack_s(r, "value");
    msgpack_pack_str(&r->pk, sizeof s);
    msgpack_pack_str_body(&r->pk, s, sizeof s);
}

/* An unknown command whose id (echoed in the reply) is 16,000 integers. */
static void build_big_id(req *r)
{
    msgpack_pack_map(&r->pk, 2);
    pack_s(r, "cmd"), pack_s(r, "no_such_command");
    pack_s(r, "id");
    msgpack_pack_array(&r->pk, 16000);
    for (int i = 0; i < 16000; i++)
        msgpack_pack_int(&r->pk, 1000 + i);
}

/* ---- running one ----------------------------------------------------------------------- */

typedef struct {
    const char *name;
    void (*build)(req *r);
    const char *error; /* the expected error code */
} req_case;

static const req_case requests[] = {
    {"distinct_keys", build_distinct_keys, "unknown_name"},
    {"duplicate_last", build_duplicate_last, "bad_format"},
    {"long_keys", build_long_keys, "unknown_name"},
    {"params_distinct", build_params_distinct, "unknown_name"},
    {"params_repeated", build_params_repeated, "bad_format"},
    {"many_maps", build_many_maps, "bad_format"},
    {"deep", build_deep, "bad_format"},
    {"deep_maps", build_deep_maps, "unknown_name"},
    {"polygon_many", build_polygon_many, "out_of_range"},
    {"polygon_bad_last", build_polygon_bad_last, "wrong_type"},
    {"wide_value", build_wide_value, "wrong_type"},
    {"long_string", build_long_string, "wrong_type"},
    {"big_id", build_big_id, "unknown_name"},
    {NULL, NULL, NULL},
};

/* reply_error copies the reply's error code into code ("" when it succeeded). */
static void reply_error(const msgpack_sbuffer *out, char *code, size_t cap)
{
    msgpack_unpacked u;
    msgpack_unpacked_init(&u);
    size_t off = 0;
    code[0] = 0;
    if (msgpack_unpack_next(&u, out->data, out->size, &off) == MSGPACK_UNPACK_SUCCESS &&
        u.data.type == MSGPACK_OBJECT_MAP) {
        const msgpack_object *e = proto_field(&u.data, "error");
        if (!e || !proto_obj_str(e, code, cap))
            snprintf(code, cap, "%s", e ? "?" : "");
    } else {
        snprintf(code, cap, "(no reply map)");
    }
    msgpack_unpacked_destroy(&u);
}

/* execute_once runs the request and returns its cost in seconds. */
static double execute_once(physd *d, const req *r, char *code, size_t cap)
{
    msgpack_sbuffer out;
    msgpack_sbuffer_init(&out);
    cmd_pending p = {0};
    double t0 = now_s();
    bool done = cmd_execute(d, "attacker", r->sb.data, r->sb.size, &out, &p);
    double cost = now_s() - t0;
    if (done)
        reply_error(&out, code, cap);
    else
        snprintf(code, cap, "(pending)"), cmd_pending_free(&p);
    msgpack_sbuffer_destroy(&out);
    return cost;
}

/* render_cost times the event-log rendering of the request (0 if it does not parse). */
static double render_cost(const req *r)
{
    msgpack_unpacked u;
    msgpack_unpacked_init(&u);
    size_t off = 0;
    double cost = 0;
    if (msgpack_unpack_next(&u, r->sb.data, r->sb.size, &off) == MSGPACK_UNPACK_SUCCESS) {
        char json[512];
        double t0 = now_s();
        proto_to_json(&u.data, json, sizeof json);
        cost = now_s() - t0;
    }
    msgpack_unpacked_destroy(&u);
    return cost;
}

/* A cost is the best of three runs: the algorithm's, not the scheduler's. */
static void run_request(const req_case *rc)
{
    physd *d = get_world();
    req r;
    req_init(&r);
    rc->build(&r);
    CHECKF(r.sb.size <= REQUEST_MAX, "%s is %zu bytes", rc->name, r.sb.size);
    uint64_t hash = sim_hash(world_sim(d->world));
    uint32_t stimuli = stim_count(sim_stimuli(world_sim(d->world)));
    double best = 1e9;
    char code[48] = "";
    for (int i = 0; i < 3; i++) {
        double t = execute_once(d, &r, code, sizeof code);
        best = t < best ? t : best;
        CHECKF(!strcmp(code, rc->error), "%s: error '%s', expected '%s'", rc->name, code,
               rc->error);
    }
    double render = render_cost(&r);
    fprintf(stderr, "  %-18s %6zu bytes  %8.3f ms  (events rendering %.3f ms)\n", rc->name,
            r.sb.size, best * 1e3, render * 1e3);
    CHECKF(best < budget(REQUEST_BUDGET_S), "%s costs %.3f ms", rc->name, best * 1e3);
    CHECKF(render < budget(REQUEST_BUDGET_S), "%s renders in %.3f ms", rc->name, render * 1e3);
    CHECK(sim_hash(world_sim(d->world)) == hash);
    CHECK(stim_count(sim_stimuli(world_sim(d->world))) == stimuli);
    msgpack_sbuffer_destroy(&r.sb);
}

static void worst_requests(void)
{
    for (const req_case *rc = requests; rc->name; rc++)
        run_request(rc);
}

/* ---- configs ------------------------------------------------------------------------- */

#define CONFIG_BYTES (3800u * 1024)

typedef struct {
    char *p;
    size_t n, cap;
} text;

static void put(text *t, const char *s)
{
    size_t k = strlen(s);
    if (t->n + k + 1 > t->cap) {
        t->cap = (t->n + k + 1) * 2;
        t->p = realloc(t->p, t->cap);
        if (!t->p)
            abort();
    }
    memcpy(t->p + t->n, s, k + 1);
    t->n += k;
}

/* put_keys writes distinct keys "k0": 0, ... until the text is about `bytes` long. */
static void put_keys(text *t, size_t bytes)
{
    char kv[48];
    for (uint32_t i = 0; t->n < bytes; i++) {
        snprintf(kv, sizeof kv, "%s\"k%" PRIu32 "\":0", i ? "," : "", i);
        put(t, kv);
    }
}

/* One top-level object of about 400,000 distinct keys: refused for the first unknown. */
static void config_top_keys(text *t)
{
    put(t, "{");
    put_keys(t, CONFIG_BYTES);
    put(t, "}");
}

/* As many parameters: refused for the first, after the duplicate check of them all. */
static void config_params_keys(text *t)
{
    put(t, "{\"params\": {");
    put_keys(t, CONFIG_BYTES);
    put(t, "}}");
}

/* A setup action of as many keys: accepted by the loader (the command refuses it). */
static void config_action_keys(text *t)
{
    put(t, "{\"setup\": [{\"cmd\": \"status\",");
    put_keys(t, CONFIG_BYTES);
    put(t, "}]}");
}

/* 100,000 setup actions (the most allowed), each a small nested object. */
static void config_many_actions(text *t)
{
    put(t, "{\"setup\": [");
    for (int i = 0; i < 100000; i++)
        put(t, i ? ",{\"cmd\":\"get\",\"a\":{\"b\":[1,{\"c\":2}]}}"
                 : "{\"cmd\":\"get\",\"a\":{\"b\":[1,{\"c\":2}]}}");
    put(t, "]}");
}

/* Objects nested as deep as cJSON parses (1000), many times over. */
static void config_deep(text *t)
{
    put(t, "{\"setup\": [");
    for (int a = 0; t->n < CONFIG_BYTES - 8000; a++) {
        put(t, a ? ",{\"cmd\":\"get\"" : "{\"cmd\":\"get\"");
        for (int i = 0; i < 990; i++)
            put(t, ",\"a\":{\"b\":1");
        for (int i = 0; i < 990; i++)
            put(t, "}");
        put(t, "}");
    }
    put(t, "]}");
}

typedef struct {
    const char *name;
    void (*build)(text *t);
    bool valid;
    const char *error; /* a part of the expected message, when not valid */
} config_case;

static const config_case configs[] = {
    {"top_keys", config_top_keys, false, "unknown key \"k0\""},
    {"params_keys", config_params_keys, false, "params.k0: unknown parameter"},
    {"action_keys", config_action_keys, true, NULL},
    {"many_actions", config_many_actions, true, NULL},
    {"deep", config_deep, true, NULL},
    {NULL, NULL, false, NULL},
};

static void run_config(const config_case *cc)
{
    text t = {NULL, 0, 0};
    cc->build(&t);
    ph_msg m = {""};
    double t0 = now_s();
    cfg_t *cfg = cfg_parse(t.p, t.n, "big.json", ".", &m);
    double cost = now_s() - t0;
    fprintf(stderr, "  %-18s %8zu bytes  %8.3f ms  %s\n", cc->name, t.n, cost * 1e3,
            cfg ? "valid" : m.text);
    CHECKF(cost < budget(CONFIG_BUDGET_S), "%s loads in %.3f s", cc->name, cost);
    CHECKF(!!cfg == cc->valid, "%s: %s", cc->name, cfg ? "valid" : m.text);
    if (!cfg && cc->error)
        CHECKF(strstr(m.text, cc->error), "%s: '%s' lacks '%s'", cc->name, m.text, cc->error);
    cfg_destroy(cfg);
    free(t.p);
}

static void worst_configs(void)
{
    for (const config_case *cc = configs; cc->name; cc++)
        run_config(cc);
}

static const tcase cases[] = {
    {"worst_requests", worst_requests},
    {"worst_configs", worst_configs},
    {NULL, NULL},
};

int main(int argc, char **argv)
{
    int rc = tcase_main(cases, argc, argv);
    physd_destroy(world);
    return rc;
}
