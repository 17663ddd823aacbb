/* config.c - strict JSON configuration: a table of settings per section, parsed and
 * validated in one place; unknown keys, wrong types, out-of-range values and duplicate
 * keys are errors that name the file and the key path. */
#include "config.h"

#include "dupkey.h"
#include "endpoint.h"
#include "file.h"
#include "hash.h"
#include "image.h"
#include "jnum.h"
#include "pool.h"
#include "proto.h"

#include <cjson/cJSON.h>
#include <math.h>
#include <msgpack.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static const char default_text[] =
    "{\n"
    "  \"seed\": 1,\n"
    "  \"params\": {\"oscillatory\": true, \"pID\": 0.05},\n"
    "  \"arena\": {\"width\": 240, \"height\": 240},\n"
    "  \"setup\": [\n"
    "    {\"cmd\": \"add_walls\", \"x\": 0, \"y\": 0, \"w\": 240, \"h\": 20},\n"
    "    {\"cmd\": \"add_walls\", \"x\": 0, \"y\": 220, \"w\": 240, \"h\": 20},\n"
    "    {\"cmd\": \"add_walls\", \"x\": 0, \"y\": 20, \"w\": 20, \"h\": 200},\n"
    "    {\"cmd\": \"add_walls\", \"x\": 220, \"y\": 20, \"w\": 20, \"h\": 200},\n"
    "    {\"cmd\": \"add_blob\", \"x\": 120, \"y\": 120, \"n\": 3000}\n"
    "  ],\n"
    "  \"schedule\": [],\n"
    "  \"run\": {\"mode\": \"running\", \"rate\": 200},\n"
    "  \"telemetry\": {\n"
    "    \"enabled\": true,\n"
    "    \"required\": true,\n"
    "    \"lcm_url\": \"udpm://239.255.76.67:7667?ttl=0\",\n"
    "    \"prefix\": \"PHYSARUM_\",\n"
    "    \"blobs_every\": 10,\n"
    "    \"blobs_hz\": 30,\n"
    "    \"frame_hz\": 5,\n"
    "    \"frame_every\": 0,\n"
    "    \"frame_max_bytes\": 60000,\n"
    "    \"frame_downsample\": 0,\n"
    "    \"status_hz\": 1,\n"
    "    \"stimuli_period\": 1\n"
    "  },\n"
    "  \"blobs\": {\"close_radius\": 2, \"min_particles\": 20, \"velocity_window\": 50},\n"
    "  \"commands\": {\n"
    "    \"endpoint\": \"tcp://127.0.0.1:7700\",\n"
    "    \"max_message_bytes\": 65536,\n"
    "    \"max_step\": 100000,\n"
    "    \"max_stimuli\": 1024,\n"
    "    \"max_particles\": 4000000,\n"
    "    \"max_frame_bytes\": 4194304,\n"
    "    \"max_stimuli_per_client\": 256,\n"
    "    \"max_frame_hz\": 60,\n"
    "    \"release_on_disconnect\": false,\n"
    "    \"release_after_s\": 0,\n"
    "    \"max_connections\": 256,\n"
    "    \"max_connections_per_address\": 64,\n"
    "    \"memory_budget_mib\": 64,\n"
    "    \"max_queued_steps\": 64,\n"
    "    \"max_queued_steps_per_client\": 4,\n"
    "    \"max_barrier_members\": 16,\n"
    "    \"barrier_timeout_s\": 10\n"
    "  }\n"
    "}\n";

const char *cfg_default_text(void)
{
    return default_text;
}

static const char *const mode_names[] = {[CFG_RUNNING] = "running",
                                         [CFG_PAUSED] = "paused",
                                         [CFG_LOCKSTEP] = "lockstep"};
#define NMODES (sizeof mode_names / sizeof mode_names[0])

const char *cfg_mode_name(cfg_mode m)
{
    return (size_t)m < NMODES ? mode_names[m] : "running";
}

/* name_index: the index of name in names[0..n), or -1. */
static int name_index(const char *const *names, size_t n, const char *name)
{
    for (size_t i = 0; i < n; i++)
        if (!strcmp(name, names[i]))
            return (int)i;
    return -1;
}

bool cfg_mode_parse(const char *name, cfg_mode *out)
{
    int i = name_index(mode_names, NMODES, name);
    if (i >= 0)
        *out = (cfg_mode)i;
    return i >= 0;
}

const char *cfg_mode_names(void)
{
    static char list[64];
    if (!list[0]) {
        size_t used = 0;
        for (size_t i = 0; i < NMODES; i++)
            used += (size_t)snprintf(list + used, sizeof list - used, "%s\"%s\"",
                                     i == 0 ? "" : i + 1 == NMODES ? " or " : ", ", mode_names[i]);
    }
    return list;
}

/* ---- the settings tables ------------------------------------------------------------- */

typedef enum { S_NUM, S_U32, S_BOOL, S_STR } setting_type;

typedef struct {
    const char *name;
    setting_type type;
    size_t offset;
    double lo, hi; /* numbers; for strings, hi is the buffer size */
} setting;

#define NUM(n, f, lo, hi)                                                                          \
    {                                                                                              \
        n, S_NUM, offsetof(cfg_t, f), lo, hi                                                       \
    }
#define U32(n, f, lo, hi)                                                                          \
    {                                                                                              \
        n, S_U32, offsetof(cfg_t, f), lo, hi                                                       \
    }
#define BOOL(n, f)                                                                                 \
    {                                                                                              \
        n, S_BOOL, offsetof(cfg_t, f), 0, 1                                                        \
    }
#define STR(n, f)                                                                                  \
    {                                                                                              \
        n, S_STR, offsetof(cfg_t, f), 1, sizeof(((cfg_t *)0)->f)                                   \
    }

static const setting telemetry_rows[] = {
    BOOL("enabled", telemetry),
    BOOL("required", telemetry_required),
    STR("lcm_url", lcm_url),
    STR("prefix", prefix),
#define LIVE_HZ(n, lo, hi) NUM(#n, live.n, lo, hi)
#define LIVE_U32(n, lo, hi) U32(#n, live.n, lo, hi)
#define LIVE_ROW(n, kind, lo, hi) LIVE_##kind(n, lo, hi),
    CFG_LIVE_SETTINGS(LIVE_ROW)
    NUM("status_hz", status_hz, 0.1, 100),
    NUM("stimuli_period", stimuli_period, 0.05, 3600),
    {NULL, 0, 0, 0, 0},
};

static const cfg_live_row live_rows[] = {
#define LIVE_PUBLIC(n, kind, lo, hi) {#n, #kind[0] == 'H', lo, hi, offsetof(cfg_live, n)},
    CFG_LIVE_SETTINGS(LIVE_PUBLIC)
};

const cfg_live_row *cfg_live_rows(size_t *n)
{
    *n = sizeof live_rows / sizeof live_rows[0];
    return live_rows;
}

static const setting command_rows[] = {
    STR("endpoint", endpoint),
    U32("max_message_bytes", max_message_bytes, 64, 16777216),
    U32("max_step", max_step, 1, 1e9),
    U32("max_stimuli", max_stimuli, 1, 1e6),
    U32("max_particles", max_particles, 1, 16777216),
    U32("max_frame_bytes", max_frame_bytes, 1024, 67108864),
    U32("max_stimuli_per_client", max_stimuli_per_client, 1, 1e6),
    NUM("max_stimulus_lattices", max_stimulus_lattices, 0.01, 4096),
    NUM("max_stimulus_lattices_per_client", max_stimulus_lattices_per_client, 0.01, 4096),
    NUM("max_frame_hz", max_frame_hz, 0, 1000),
    BOOL("release_on_disconnect", release_on_disconnect),
    NUM("release_after_s", release_after_s, 0, 1e7),
    U32("max_connections", max_connections, 1, 1e6),
    U32("max_connections_per_address", max_connections_per_address, 1, 1e6),
    U32("memory_budget_mib", memory_budget_mib, 16, 1 << 20),
    U32("max_queued_steps", max_queued_steps, 1, 1e6),
    U32("max_queued_steps_per_client", max_queued_steps_per_client, 1, 1e6),
    U32("max_barrier_members", max_barrier_members, 1, 1024),
    NUM("barrier_timeout_s", barrier_timeout_s, 0.1, 86400),
    {NULL, 0, 0, 0, 0},
};

/* The persistence section: its dir is resolved like the arena image, its fsync policy
 * read by name (read_persistence). */
static const setting persistence_rows[] = {
    NUM("mark_s", mark_s, 0.01, 3600),
    NUM("snapshot_every_s", snapshot_every_s, 0, 1e7),
    U32("snapshot_every_steps", snapshot_every_steps, 0, 4e9),
    U32("max_journal_mib", max_journal_mib, 1, 1024),
    U32("keep", keep, 1, 1000),
    U32("max_saved", max_saved, 0, 10000),
    NUM("save_interval_s", save_interval_s, 0, 3600),
    {NULL, 0, 0, 0, 0},
};

/* ---- helpers ------------------------------------------------------------------------- */

typedef struct {
    const char *source;
    ph_msg *msg;
} ctx;

static ph_err bad(ctx *c, ph_err e, const char *path, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));
static ph_err bad(ctx *c, ph_err e, const char *path, const char *fmt, ...)
{
    char what[200];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(what, sizeof what, fmt, ap);
    va_end(ap);
    return ph_fail(c->msg, e, "%s: %s: %s", c->source, path, what);
}

static const char *type_name(const cJSON *j)
{
    if (cJSON_IsNumber(j))
        return "a number";
    if (cJSON_IsString(j))
        return "a string";
    if (cJSON_IsBool(j))
        return "a boolean";
    if (cJSON_IsNull(j))
        return "null";
    if (cJSON_IsArray(j))
        return "an array";
    return "an object";
}

/* first_repeat returns the position of the first key of object j that repeats an
 * earlier one, or DUPKEY_NONE or DUPKEY_NOMEM; in time linear in the keys, since a
 * config may hold hundreds of thousands. */
static size_t first_repeat(const cJSON *j)
{
    size_t n = 0, i = 0;
    for (const cJSON *v = j->child; v; v = v->next)
        n++;
    dupkey_span small[DUPKEY_SMALL] = {{NULL, 0, 0}};
    dupkey_span *keys = n <= DUPKEY_SMALL ? small : malloc(n * sizeof *keys);
    if (!keys)
        return DUPKEY_NOMEM;
    for (const cJSON *v = j->child; v; v = v->next, i++)
        keys[i] = (dupkey_span){v->string, strlen(v->string), i};
    size_t at = dupkey_first(keys, n);
    if (keys != small)
        free(keys);
    return at;
}

static bool is_allowed(const char *key, const char *const *allowed)
{
    for (const char *const *k = allowed; *k; k++)
        if (strcmp(*k, key) == 0)
            return true;
    return false;
}

static ph_err unknown_key(ctx *c, const char *path, const char *key, const char *const *allowed)
{
    char list[256] = "";
    for (const char *const *k = allowed; *k; k++)
        snprintf(list + strlen(list), sizeof list - strlen(list), "%s%s", k == allowed ? "" : ", ",
                 *k);
    return bad(c, PH_EUNKNOWN, path, "unknown key \"%s\" (allowed: %s)", key, list);
}

/* check_object: j is an object, its keys are unique and all in allowed (NULL ends).
 * The first fault in file order is the one named, as a reader would come to it. */
static ph_err check_object(ctx *c, const cJSON *j, const char *path, const char *const *allowed)
{
    if (!cJSON_IsObject(j))
        return bad(c, PH_ETYPE, path, "must be an object, not %s", type_name(j));
    size_t repeat = first_repeat(j), i = 0;
    if (repeat == DUPKEY_NOMEM)
        return bad(c, PH_ENOMEM, path, "no memory to check the keys");
    for (const cJSON *a = j->child; a; a = a->next, i++) {
        if (i == repeat)
            return bad(c, PH_EFORMAT, path, "duplicate key \"%s\"", a->string);
        if (allowed && !is_allowed(a->string, allowed))
            return unknown_key(c, path, a->string, allowed);
    }
    return PH_OK;
}

static ph_err read_setting(ctx *c, cfg_t *cfg, const setting *s, const cJSON *v, const char *path)
{
    char *base = (char *)cfg + s->offset;
    switch (s->type) {
    case S_BOOL:
        if (!cJSON_IsBool(v))
            return bad(c, PH_ETYPE, path, "must be true or false, not %s", type_name(v));
        *(bool *)base = cJSON_IsTrue(v);
        return PH_OK;
    case S_STR:
        if (!cJSON_IsString(v))
            return bad(c, PH_ETYPE, path, "must be a string, not %s", type_name(v));
        if (strlen(v->valuestring) >= (size_t)s->hi || !v->valuestring[0])
            return bad(c, PH_ERANGE, path, "must be 1 to %d characters", (int)s->hi - 1);
        strcpy(base, v->valuestring);
        return PH_OK;
    case S_NUM:
    case S_U32:
        if (!cJSON_IsNumber(v))
            return bad(c, PH_ETYPE, path, "must be a number, not %s", type_name(v));
        /* valueint saturates, so ranges are checked on valuedouble. */
        if (!isfinite(v->valuedouble) || v->valuedouble < s->lo || v->valuedouble > s->hi)
            return bad(c, PH_ERANGE, path, "must be in [%g, %g], got %g", s->lo, s->hi,
                       v->valuedouble);
        if (s->type == S_U32) {
            if (v->valuedouble != floor(v->valuedouble))
                return bad(c, PH_ETYPE, path, "must be a whole number, got %g", v->valuedouble);
            *(uint32_t *)base = (uint32_t)v->valuedouble;
        } else {
            *(double *)base = v->valuedouble;
        }
        return PH_OK;
    }
    return PH_EINVAL;
}

static ph_err read_section(ctx *c, cfg_t *cfg, const cJSON *j, const char *name,
                           const setting *rows)
{
    const char *allowed[24];
    int n = 0;
    for (const setting *s = rows; s->name && n < 23; s++)
        allowed[n++] = s->name;
    allowed[n] = NULL;
    ph_err e = check_object(c, j, name, allowed);
    for (const cJSON *v = j->child; !e && v; v = v->next) {
        char path[96];
        snprintf(path, sizeof path, "%s.%s", name, v->string);
        for (const setting *s = rows; s->name; s++)
            if (strcmp(s->name, v->string) == 0)
                e = read_setting(c, cfg, s, v, path);
    }
    return e;
}

/* ---- sections with their own shape --------------------------------------------------- */

static ph_err read_params(ctx *c, cfg_t *cfg, const cJSON *j)
{
    ph_err e = check_object(c, j, "params", NULL);
    for (const cJSON *v = j->child; !e && v; v = v->next) {
        char path[96];
        snprintf(path, sizeof path, "params.%s", v->string);
        const param_info *pi = params_find(v->string);
        if (!pi)
            return bad(c, PH_EUNKNOWN, path, "unknown parameter (see msgs/PROTOCOL.md \"Parameters\")");
        double value;
        if (pi->type == PARAM_BOOL) {
            if (!cJSON_IsBool(v))
                return bad(c, PH_ETYPE, path, "must be true or false, not %s", type_name(v));
            value = cJSON_IsTrue(v);
        } else {
            if (!cJSON_IsNumber(v))
                return bad(c, PH_ETYPE, path, "must be a number, not %s", type_name(v));
            value = v->valuedouble;
        }
        ph_msg inner;
        if ((e = params_set(&cfg->params, v->string, value, &inner)))
            return bad(c, e, path, "%s", inner.text);
    }
    return e;
}

/* resolve makes a path relative to the config's directory. */
static bool resolve(const char *dir, const char *p, char *out, size_t cap)
{
    int n = p[0] == '/' ? snprintf(out, cap, "%s", p) : snprintf(out, cap, "%s/%s", dir, p);
    return n >= 0 && (size_t)n < cap;
}

static ph_err read_arena(ctx *c, cfg_t *cfg, const cJSON *j, const char *dir)
{
    static const char *const allowed[] = {"width", "height", "image", NULL};
    ph_err e = check_object(c, j, "arena", allowed);
    if (e)
        return e;
    const cJSON *img = cJSON_GetObjectItemCaseSensitive(j, "image");
    const cJSON *w = cJSON_GetObjectItemCaseSensitive(j, "width");
    const cJSON *h = cJSON_GetObjectItemCaseSensitive(j, "height");
    if (img) {
        if (w || h)
            return bad(c, PH_EINVAL, "arena", "give either \"image\" or \"width\" and \"height\"");
        if (!cJSON_IsString(img) || !img->valuestring[0])
            return bad(c, PH_ETYPE, "arena.image", "must be a file path");
        if (!resolve(dir, img->valuestring, cfg->arena_image, sizeof cfg->arena_image))
            return bad(c, PH_ERANGE, "arena.image", "path too long");
        /* Read at every reset, and decoded now too: a bad one is named now, and its lattice
         * is part of the config's hash, so that a journal or snapshot made on other walls
         * is not taken for this config's (README "Persistence"). */
        ph_msg m;
        if (file_check(cfg->arena_image, "arena image", IMAGE_MAX_FILE, &m))
            return bad(c, PH_EIO, "arena.image", "%s", m.text);
        arena_t *a = arena_load(cfg->arena_image, &m);
        if (!a)
            return bad(c, PH_EFORMAT, "arena.image", "%s: %s", cfg->arena_image, m.text);
        cfg->arena_digest = arena_digest(a);
        arena_destroy(a);
        return PH_OK;
    }
    const cJSON *dims[2] = {w, h};
    int *out[2] = {&cfg->arena_w, &cfg->arena_h};
    const char *names[2] = {"arena.width", "arena.height"};
    for (int i = 0; i < 2; i++) {
        if (!dims[i])
            return bad(c, PH_EMISSING, names[i], "missing (or give \"image\")");
        if (!cJSON_IsNumber(dims[i]) || dims[i]->valuedouble != floor(dims[i]->valuedouble) ||
            dims[i]->valuedouble < 8 || dims[i]->valuedouble > ARENA_MAX_SIDE)
            return bad(c, PH_ERANGE, names[i], "must be a whole number in [8, %d]", ARENA_MAX_SIDE);
        *out[i] = (int)dims[i]->valuedouble;
    }
    return PH_OK;
}

#define CURVE_MAX_KEYS 4096

static int key_order(const void *a, const void *b)
{
    return memcmp(((const keys_key *)a)->z85, ((const keys_key *)b)->z85, KEYS_Z85_LEN);
}

bool cfg_key_allowed(const cfg_t *c, const keys_key *k)
{
    return c->ncurve_allowed > 0 &&
           bsearch(k, c->curve_allowed, (size_t)c->ncurve_allowed, sizeof *k, key_order);
}

/* read_key_file reads the keys of an allowed_keys_file into to[0 .. room), returning how
 * many; -1 with msg naming the trouble, -2 when they do not fit. */
static int read_key_file(const char *path, keys_key *to, int room, ph_msg *msg)
{
    keys_key *keys = NULL;
    int n = keys_read_list(path, &keys, CURVE_MAX_KEYS, msg);
    if (n < 0)
        return -1;
    if (n > room) {
        free(keys);
        ph_fail(msg, PH_ELIMIT, "at most %d allowed keys", CURVE_MAX_KEYS);
        return -2;
    }
    memcpy(to, keys, (size_t)n * sizeof *keys);
    free(keys);
    return n;
}

static ph_err add_keys_from_file(ctx *c, cfg_t *cfg, const cJSON *v, const char *dir)
{
    if (!cJSON_IsString(v) || !v->valuestring[0])
        return bad(c, PH_ETYPE, "curve.allowed_keys_file", "must be a file path");
    if (!resolve(dir, v->valuestring, cfg->curve_keys_file, sizeof cfg->curve_keys_file))
        return bad(c, PH_ERANGE, "curve.allowed_keys_file", "path too long");
    ph_msg m;
    int n = read_key_file(cfg->curve_keys_file, cfg->curve_allowed + cfg->ncurve_allowed,
                          CURVE_MAX_KEYS - cfg->ncurve_allowed, &m);
    if (n < 0)
        return bad(c, n == -2 ? PH_ELIMIT : PH_EFORMAT,
                   n == -2 ? "curve" : "curve.allowed_keys_file", "%s", m.text);
    cfg->ncurve_allowed += n;
    return PH_OK;
}

static ph_err add_keys_inline(ctx *c, cfg_t *cfg, const cJSON *v)
{
    if (!cJSON_IsArray(v))
        return bad(c, PH_ETYPE, "curve.allowed_keys", "must be an array of Z85 public keys");
    int i = 0;
    for (const cJSON *k = v->child; k; k = k->next, i++) {
        if (cfg->ncurve_allowed == CURVE_MAX_KEYS)
            return bad(c, PH_ELIMIT, "curve", "at most %d allowed keys", CURVE_MAX_KEYS);
        if (!cJSON_IsString(k) ||
            !keys_parse(k->valuestring, &cfg->curve_allowed[cfg->ncurve_allowed]))
            return bad(c, PH_EFORMAT, "curve.allowed_keys",
                       "entry %d is not a Z85 public key (40 characters)", i);
        cfg->ncurve_allowed++;
    }
    return PH_OK;
}

/* secret_is_listed: the daemon's "secret" is one of the client public keys keys[0..n),
 * which is what a config naming a .pub file as the secret looks like. */
static bool secret_is_listed(const cfg_t *cfg, const keys_key *keys, int n)
{
    for (int i = 0; i < n; i++)
        if (!strcmp(keys[i].z85, cfg->curve_secret.z85))
            return true;
    return false;
}

/* read_curve: the section's presence turns CURVE on; it needs the daemon's secret key
 * and at least one allowed client key, since admitting nobody is surely a mistake. */
static ph_err read_curve(ctx *c, cfg_t *cfg, const cJSON *j, const char *dir)
{
    static const char *const allowed[] = {"secret_key_file", "allowed_keys", "allowed_keys_file",
                                          NULL};
    ph_err e = check_object(c, j, "curve", allowed);
    if (e)
        return e;
    const cJSON *sk = cJSON_GetObjectItemCaseSensitive(j, "secret_key_file");
    if (!sk)
        return bad(c, PH_EMISSING, "curve.secret_key_file",
                   "missing (make one with physarum-keygen)");
    char path[CFG_PATH_MAX];
    if (!cJSON_IsString(sk) || !sk->valuestring[0])
        return bad(c, PH_ETYPE, "curve.secret_key_file", "must be a file path");
    if (!resolve(dir, sk->valuestring, path, sizeof path))
        return bad(c, PH_ERANGE, "curve.secret_key_file", "path too long");
    ph_msg m;
    if ((e = keys_read_secret(path, &cfg->curve_secret, &m)))
        return bad(c, e, "curve.secret_key_file", "%s", m.text);
    cfg->curve_allowed = calloc(CURVE_MAX_KEYS, sizeof *cfg->curve_allowed);
    if (!cfg->curve_allowed)
        return bad(c, PH_ENOMEM, "curve", "no memory");
    const cJSON *list = cJSON_GetObjectItemCaseSensitive(j, "allowed_keys");
    const cJSON *file = cJSON_GetObjectItemCaseSensitive(j, "allowed_keys_file");
    if (list && (e = add_keys_inline(c, cfg, list)))
        return e;
    cfg->ncurve_inline = cfg->ncurve_allowed;
    cfg->curve_inline = malloc(sizeof *cfg->curve_inline * (size_t)(cfg->ncurve_inline + 1));
    if (!cfg->curve_inline)
        return bad(c, PH_ENOMEM, "curve", "no memory");
    memcpy(cfg->curve_inline, cfg->curve_allowed, sizeof *cfg->curve_inline * (size_t)cfg->ncurve_inline);
    if (file && (e = add_keys_from_file(c, cfg, file, dir)))
        return e;
    if (cfg->ncurve_allowed == 0)
        return bad(c, PH_EMISSING, "curve",
                   "no client may connect: give allowed_keys or allowed_keys_file");
    if (secret_is_listed(cfg, cfg->curve_allowed, cfg->ncurve_allowed))
        return bad(c, PH_EINVAL, "curve.secret_key_file",
                   "holds a key listed as an allowed client key: a public key, not the "
                   "daemon's secret key");
    qsort(cfg->curve_allowed, (size_t)cfg->ncurve_allowed, sizeof *cfg->curve_allowed, key_order);
    cfg->curve = true;
    return PH_OK;
}

ph_err cfg_reload_keys(cfg_t *c, int *before, int *after, ph_msg *msg)
{
    *before = *after = c->ncurve_allowed;
    if (!c->curve)
        return ph_fail(msg, PH_ESTATE, "CURVE is off: no keys to reload");
    if (!c->curve_keys_file[0])
        return ph_fail(msg, PH_ESTATE, "the config names no curve.allowed_keys_file");
    keys_key *next = calloc(CURVE_MAX_KEYS, sizeof *next);
    if (!next)
        return ph_fail(msg, PH_ENOMEM, "no memory for the keys");
    memcpy(next, c->curve_inline, (size_t)c->ncurve_inline * sizeof *next);
    ph_msg m;
    int n = read_key_file(c->curve_keys_file, next + c->ncurve_inline,
                          CURVE_MAX_KEYS - c->ncurve_inline, &m);
    ph_err e = PH_OK;
    if (n < 0)
        e = ph_fail(msg, n == -2 ? PH_ELIMIT : PH_EFORMAT, "%s", m.text);
    else if (c->ncurve_inline + n == 0)
        e = ph_fail(msg, PH_EMISSING, "%s lists no key: no client could connect",
                    c->curve_keys_file);
    else if (secret_is_listed(c, next, c->ncurve_inline + n))
        e = ph_fail(msg, PH_EINVAL, "%s lists the daemon's secret key", c->curve_keys_file);
    if (e) {
        free(next);
        return e;
    }
    qsort(next, (size_t)(c->ncurve_inline + n), sizeof *next, key_order);
    free(c->curve_allowed);
    c->curve_allowed = next;
    c->ncurve_allowed = *after = c->ncurve_inline + n;
    return PH_OK;
}

static ph_err read_persistence(ctx *c, cfg_t *cfg, const cJSON *j, const char *dir)
{
    static const char *const allowed[] = {"dir", "fsync", "mark_s", "snapshot_every_s",
                                          "snapshot_every_steps", "max_journal_mib", "keep", "max_saved",
                                          "save_interval_s", NULL};
    ph_err e = check_object(c, j, "persistence", allowed);
    if (e)
        return e;
    const cJSON *d = cJSON_GetObjectItemCaseSensitive(j, "dir");
    if (d) {
        if (!cJSON_IsString(d) || !d->valuestring[0] ||
            strlen(d->valuestring) >= sizeof cfg->data_dir / 2)
            return bad(c, PH_EINVAL, "persistence.dir", "must be a directory's path, 1 to %d "
                       "characters", (int)sizeof cfg->data_dir / 2 - 1);
        if (!resolve(dir, d->valuestring, cfg->data_dir, sizeof cfg->data_dir))
            return bad(c, PH_ERANGE, "persistence.dir", "the path is too long");
    }
    const cJSON *f = cJSON_GetObjectItemCaseSensitive(j, "fsync");
    if (f) {
        bool always = cJSON_IsString(f) && !strcmp(f->valuestring, "always");
        if (!always && !(cJSON_IsString(f) && !strcmp(f->valuestring, "everysec")))
            return bad(c, PH_EINVAL, "persistence.fsync", "must be \"always\" or \"everysec\"");
        cfg->fsync_always = always;
    }
    for (const cJSON *v = j->child; !e && v; v = v->next) {
        char path[96];
        snprintf(path, sizeof path, "persistence.%s", v->string);
        for (const setting *s = persistence_rows; s->name; s++)
            if (!strcmp(s->name, v->string))
                e = read_setting(c, cfg, s, v, path);
    }
    return e;
}

/* The largest run.split_cells: larger than any lattice the config allows, so "never". */
#define MAX_SPLIT_CELLS 1e12
_Static_assert(SIZE_MAX / 1000000 > 1000000, "run.split_cells needs a size_t above 1e12");

/* read_threads reads run.threads, run.scheduler, run.split_cells and run.analysis_thread
 * (README "Threads and schedulers"). */
static ph_err read_threads(ctx *c, cfg_t *cfg, const cJSON *j)
{
    const cJSON *t = cJSON_GetObjectItemCaseSensitive(j, "threads");
    if (t) {
        double v = cJSON_IsNumber(t) ? t->valuedouble : -1;
        if (!(v >= 0 && v <= POOL_MAX_THREADS && v == floor(v)))
            return bad(c, PH_ERANGE, "run.threads",
                       "must be a whole number in [0, %d] (0 = one per online CPU)",
                       POOL_MAX_THREADS);
        cfg->threads = (uint32_t)v;
    }
    const cJSON *k = cJSON_GetObjectItemCaseSensitive(j, "scheduler");
    if (k && !sim_scheduler_parse(cJSON_IsString(k) ? k->valuestring : "", &cfg->scheduler))
        return bad(c, PH_EINVAL, "run.scheduler", "must be \"serial\" or \"strips\"");
    const cJSON *sc = cJSON_GetObjectItemCaseSensitive(j, "split_cells");
    if (sc && cJSON_IsString(sc) && !strcmp(sc->valuestring, "auto")) {
        cfg->split_cells = SIM_SPLIT_AUTO;
    } else if (sc) {
        double v = cJSON_IsNumber(sc) ? sc->valuedouble : -1;
        if (!(v >= 0 && v <= MAX_SPLIT_CELLS && v == floor(v)))
            return bad(c, PH_ERANGE, "run.split_cells",
                       "must be \"auto\" (the default: the step times both ways) or a whole "
                       "number of cells in [0, 1e12] (0 = the threads on any lattice)");
        cfg->split_cells = (size_t)v;
    }
    static const char *const analysis[] = {[CFG_ANALYSIS_AUTO] = "auto",
                                           [CFG_ANALYSIS_ALWAYS] = "always",
                                           [CFG_ANALYSIS_NEVER] = "never"};
    const cJSON *a = cJSON_GetObjectItemCaseSensitive(j, "analysis_thread");
    if (a) {
        int i = name_index(analysis, sizeof analysis / sizeof analysis[0],
                           cJSON_IsString(a) ? a->valuestring : "");
        if (i < 0)
            return bad(c, PH_EINVAL, "run.analysis_thread",
                       "must be \"auto\" (the default), \"always\" or \"never\"");
        cfg->analysis_thread = (cfg_analysis)i;
    }
    return PH_OK;
}

static ph_err read_run(ctx *c, cfg_t *cfg, const cJSON *j)
{
    static const char *const allowed[] = {"mode",        "rate",            "threads", "scheduler",
                                          "split_cells", "analysis_thread", NULL};
    ph_err e = check_object(c, j, "run", allowed);
    if (e)
        return e;
    const cJSON *m = cJSON_GetObjectItemCaseSensitive(j, "mode");
    if (m) {
        if (!cfg_mode_parse(cJSON_IsString(m) ? m->valuestring : "", &cfg->mode))
            return bad(c, PH_EINVAL, "run.mode", "must be %s", cfg_mode_names());
    }
    const cJSON *r = cJSON_GetObjectItemCaseSensitive(j, "rate");
    if (r) {
        if (!cJSON_IsNumber(r) || !isfinite(r->valuedouble) || r->valuedouble < 0 ||
            r->valuedouble > 1e6)
            return bad(c, PH_ERANGE, "run.rate",
                       "must be a number of steps/s in [0, 1e6] "
                       "(0 = as fast as possible)");
        cfg->rate = r->valuedouble;
    }
    return read_threads(c, cfg, j);
}

static ph_err read_blobs(ctx *c, cfg_t *cfg, const cJSON *j)
{
    static const char *const allowed[] = {"close_radius", "min_particles", "velocity_window", NULL};
    ph_err e = check_object(c, j, "blobs", allowed);
    if (e)
        return e;
    struct {
        const char *name;
        double lo, hi;
        void *out;
        bool is_int;
    } rows[] = {{"close_radius", 0, 8, &cfg->blob.close_radius, true},
                {"min_particles", 1, 1e7, &cfg->blob.min_particles, false},
                {"velocity_window", 1, 100000, &cfg->blob.velocity_window, false}};
    for (int i = 0; i < 3; i++) {
        const cJSON *v = cJSON_GetObjectItemCaseSensitive(j, rows[i].name);
        if (!v)
            continue;
        char path[64];
        snprintf(path, sizeof path, "blobs.%s", rows[i].name);
        if (!cJSON_IsNumber(v) || v->valuedouble != floor(v->valuedouble) ||
            v->valuedouble < rows[i].lo || v->valuedouble > rows[i].hi)
            return bad(c, PH_ERANGE, path, "must be a whole number in [%g, %g]", rows[i].lo,
                       rows[i].hi);
        if (rows[i].is_int)
            *(int *)rows[i].out = (int)v->valuedouble;
        else
            *(uint32_t *)rows[i].out = (uint32_t)v->valuedouble;
    }
    return PH_OK;
}

/* ---- actions: JSON objects become msgpack requests ----------------------------------- */

/* check_tree rejects duplicate keys anywhere inside an action. */
static ph_err check_tree(ctx *c, const cJSON *j, const char *path)
{
    if (cJSON_IsObject(j)) {
        ph_err e = check_object(c, j, path, NULL);
        for (const cJSON *v = j->child; !e && v; v = v->next)
            e = check_tree(c, v, path);
        return e;
    }
    for (const cJSON *v = cJSON_IsArray(j) ? j->child : NULL; v; v = v->next) {
        ph_err e = check_tree(c, v, path);
        if (e)
            return e;
    }
    return PH_OK;
}

/* pack_action packs v as the action's msgpack request. A packer's buffer starts at
 * 8 KiB, so the action keeps an exact copy: 100,000 small actions (a 4 MiB config)
 * would otherwise hold 800 MB. */
static bool pack_action(cfg_action *a, const cJSON *v, bool timed)
{
    msgpack_sbuffer sb;
    msgpack_sbuffer_init(&sb);
    msgpack_packer pk;
    msgpack_packer_init(&pk, &sb, msgpack_sbuffer_write);
    proto_pack_json(&pk, v, timed ? "step" : NULL);
    a->data = malloc(sb.size ? sb.size : 1); /* owned by the action */
    if (a->data && sb.size)
        memcpy(a->data, sb.data, sb.size);
    a->len = a->data ? sb.size : 0;
    msgpack_sbuffer_destroy(&sb);
    return a->data != NULL;
}

static ph_err read_actions(ctx *c, const cJSON *j, const char *name, bool timed, cfg_action **out,
                           uint32_t *count)
{
    if (!cJSON_IsArray(j))
        return bad(c, PH_ETYPE, name, "must be an array of commands, not %s", type_name(j));
    int n = cJSON_GetArraySize(j);
    if (n > 100000)
        return bad(c, PH_ELIMIT, name, "at most 100000 entries");
    *out = calloc(n ? (size_t)n : 1, sizeof **out);
    if (!*out)
        return bad(c, PH_ENOMEM, name, "no memory");
    int i = 0;
    for (const cJSON *v = j->child; v; v = v->next, i++) {
        cfg_action *a = &(*out)[i];
        snprintf(a->where, sizeof a->where, "%s[%d]", name, i);
        ph_err e = check_tree(c, v, a->where);
        if (!e && !cJSON_IsObject(v))
            e = bad(c, PH_ETYPE, a->where, "must be a command object");
        const cJSON *cmd = e ? NULL : cJSON_GetObjectItemCaseSensitive(v, "cmd");
        if (!e && !cJSON_IsString(cmd))
            e = bad(c, PH_EMISSING, a->where, "needs \"cmd\": the command's name");
        if (!e && timed) {
            const cJSON *st = cJSON_GetObjectItemCaseSensitive(v, "step");
            if (!cJSON_IsNumber(st) || st->valuedouble != floor(st->valuedouble) ||
                st->valuedouble < 0 || st->valuedouble > 9.0e15)
                e = bad(c, PH_ERANGE, a->where, "needs \"step\": a whole number >= 0");
            else
                a->step = (uint64_t)st->valuedouble;
            /* a reset takes the step to 0 and the schedule to its start, where this
             * action is due again: the daemon would reset without end (at 100 % CPU, a
             * log line each time) and serve nothing */
            if (!e && a->step == 0 && !strcmp(cmd->valuestring, "reset"))
                e = bad(c, PH_EINVAL, a->where, "a reset at step 0 would be due again at "
                        "once, and run without end: schedule it at step 1 or later");
        }
        if (e) {
            *count = (uint32_t)i;
            return e;
        }
        if (!pack_action(a, v, timed)) {
            *count = (uint32_t)i;
            return bad(c, PH_ENOMEM, a->where, "no memory");
        }
    }
    *count = (uint32_t)n;
    return PH_OK;
}

static int by_step(const void *x, const void *y)
{
    const cfg_action *a = x, *b = y;
    if (a->step != b->step)
        return a->step < b->step ? -1 : 1;
    return strcmp(a->where, b->where) < 0 ? -1 : 1; /* stable: file order */
}

/* ---- entry points -------------------------------------------------------------------- */

static void set_defaults(cfg_t *cfg)
{
    cfg->seed = 1;
    cfg->params = params_default();
    cfg->arena_w = cfg->arena_h = 200;
    cfg->mode = CFG_RUNNING;
    cfg->rate = 200;
    /* One per online CPU, used where the step's own timings find them faster
     * (SIM_SPLIT_AUTO, tune.h): elsewhere the command thread's core is left alone
     * (README "Threads and schedulers"). */
    cfg->threads = 0;
    cfg->split_cells = SIM_SPLIT_AUTO;
    cfg->telemetry = true;
    cfg->telemetry_required = true;
    strcpy(cfg->lcm_url, "udpm://239.255.76.67:7667?ttl=0");
    strcpy(cfg->prefix, "PHYSARUM_");
    cfg->live.blobs_every = 10;
    cfg->live.blobs_hz = 30;
    cfg->live.frame_hz = 5;
    cfg->live.frame_every = 0;
    cfg->live.frame_max_bytes = 60000;
    cfg->live.frame_downsample = 0;
    cfg->status_hz = 1;
    cfg->stimuli_period = 1;
    cfg->blob = blob_default_options();
    strcpy(cfg->endpoint, "tcp://127.0.0.1:7700");
    cfg->max_message_bytes = 65536;
    cfg->max_step = 100000;
    cfg->max_stimuli = 1024;
    cfg->max_particles = 4000000;
    cfg->max_frame_bytes = 4194304;
    cfg->max_stimuli_per_client = 256;
    cfg->max_stimulus_lattices = 8;
    cfg->max_stimulus_lattices_per_client = 2;
    cfg->max_frame_hz = 60;
    cfg->max_connections = 256;
    cfg->max_connections_per_address = 64;
    cfg->memory_budget_mib = 64;
    cfg->max_queued_steps = 64;
    cfg->max_queued_steps_per_client = 4;
    cfg->max_barrier_members = 16;
    cfg->barrier_timeout_s = 10;
    cfg->mark_s = 1;
    cfg->snapshot_every_s = 300;
    cfg->snapshot_every_steps = 50000;
    cfg->max_journal_mib = 256;
    cfg->keep = 3;
    cfg->max_saved = 64;
    cfg->save_interval_s = 1;
}

static ph_err read_seed(ctx *c, cfg_t *cfg, const cJSON *v)
{
    if (!cJSON_IsNumber(v) || v->valuedouble != floor(v->valuedouble) || v->valuedouble < 0 ||
        v->valuedouble > CFG_SEED_MAX)
        return bad(c, PH_ERANGE, "seed", "must be a whole number in [0, 2^53]");
    cfg->seed = (uint64_t)v->valuedouble;
    return PH_OK;
}

/* fault names the live setting at fault, with why formatted; for cfg_check_live. */
static const char *fault(const char *field, char *why, size_t cap, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));
static const char *fault(const char *field, char *why, size_t cap, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(why, cap, fmt, ap);
    va_end(ap);
    return field;
}

const char *cfg_check_live(const cfg_live *l, const cfg_t *cfg, ph_err *code, char *why,
                           size_t cap)
{
    const double hz[] = {l->frame_hz, l->blobs_hz};
    const char *const hz_name[] = {"frame_hz", "blobs_hz"};
    *code = PH_ERANGE;
    for (int i = 0; i < 2; i++) /* 0 means off */
        if (hz[i] > 0 && hz[i] < CFG_MIN_HZ)
            return fault(hz_name[i], why, cap, "must be 0 or at least %g, not %g", CFG_MIN_HZ,
                         hz[i]);
    *code = PH_ELIMIT;
    if (l->frame_hz > cfg->max_frame_hz)
        return fault("frame_hz", why, cap, "%g frames/s exceeds commands.max_frame_hz %g",
                     l->frame_hz, cfg->max_frame_hz);
    /* frame_every is paced by max_frame_hz (README "Exact steps"): 0 would stop the run. */
    if (l->frame_every > 0 && cfg->max_frame_hz <= 0)
        return fault("frame_every", why, cap, "needs commands.max_frame_hz > 0");
    if (l->frame_max_bytes > cfg->max_frame_bytes)
        return fault("frame_max_bytes", why, cap, "%u bytes exceeds commands.max_frame_bytes %u",
                     l->frame_max_bytes, cfg->max_frame_bytes);
    return NULL;
}

bool cfg_prefix_valid(const char *p, char *why, size_t cap)
{
    size_t n = strlen(p);
    if (n < 1 || n > CFG_PREFIX_MAX) {
        snprintf(why, cap, "must be 1 to %d characters, not %zu", CFG_PREFIX_MAX, n);
        return false;
    }
    for (size_t i = 0; i < n; i++)
        if (p[i] < 0x20 || p[i] > 0x7e) {
            snprintf(why, cap, "must be printable ASCII (byte %zu is 0x%02x)", i,
                     (unsigned char)p[i]);
            return false;
        }
    return true;
}

/* check_limits: the configured telemetry must itself respect the limits a client would
 * be held to. */
static ph_err check_limits(ctx *c, const cfg_t *cfg)
{
    if (cfg->rate > 0 && cfg->rate < CFG_MIN_HZ) /* 0 means as fast as possible */
        return bad(c, PH_ERANGE, "run.rate", "must be 0 or at least %g, not %g", CFG_MIN_HZ,
                   cfg->rate);
    char why[160], path[48];
    ph_err code;
    const char *field = cfg_check_live(&cfg->live, cfg, &code, why, sizeof why);
    if (!field)
        return PH_OK;
    snprintf(path, sizeof path, "telemetry.%s", field);
    return bad(c, code, path, "%s", why);
}

static ph_err read_telemetry(ctx *c, cfg_t *cfg, const cJSON *j)
{
    ph_err e = read_section(c, cfg, j, "telemetry", telemetry_rows);
    char why[96];
    if (!e && !cfg_prefix_valid(cfg->prefix, why, sizeof why))
        return bad(c, PH_EINVAL, "telemetry.prefix", "%s", why);
    return e;
}

static ph_err read_commands(ctx *c, cfg_t *cfg, const cJSON *j)
{
    ph_err e = read_section(c, cfg, j, "commands", command_rows);
    char why[96];
    if (!e && !endpoint_valid(cfg->endpoint, why, sizeof why))
        return bad(c, PH_EINVAL, "commands.endpoint", "%s", why);
    return e;
}

static ph_err read_top(ctx *c, cfg_t *cfg, const cJSON *root, const char *dir)
{
    static const char *const allowed[] = {"seed",     "params", "arena", "setup",
                                          "schedule", "run",    "blobs", "telemetry",
                                          "commands", "curve",  "persistence", NULL};
    ph_err e = check_object(c, root, "(top level)", allowed);
    for (const cJSON *v = root->child; !e && v; v = v->next) {
        const char *k = v->string;
        if (!strcmp(k, "seed"))
            e = read_seed(c, cfg, v);
        else if (!strcmp(k, "params"))
            e = read_params(c, cfg, v);
        else if (!strcmp(k, "arena"))
            e = read_arena(c, cfg, v, dir);
        else if (!strcmp(k, "setup"))
            e = read_actions(c, v, "setup", false, &cfg->setup, &cfg->nsetup);
        else if (!strcmp(k, "schedule"))
            e = read_actions(c, v, "schedule", true, &cfg->schedule, &cfg->nschedule);
        else if (!strcmp(k, "run"))
            e = read_run(c, cfg, v);
        else if (!strcmp(k, "blobs"))
            e = read_blobs(c, cfg, v);
        else if (!strcmp(k, "telemetry"))
            e = read_telemetry(c, cfg, v);
        else if (!strcmp(k, "commands"))
            e = read_commands(c, cfg, v);
        else if (!strcmp(k, "curve"))
            e = read_curve(c, cfg, v, dir);
        else if (!strcmp(k, "persistence"))
            e = read_persistence(c, cfg, v, dir);
    }
    if (!e)
        e = check_limits(c, cfg);
    if (!e && cfg->nschedule)
        qsort(cfg->schedule, cfg->nschedule, sizeof *cfg->schedule, by_step);
    return e;
}

/* nul_line is the line of the first NUL in text, raw or written \u0000 inside a string,
 * or 0 if there is none. cJSON keeps strings NUL-terminated, so "seed\u0000evil" would be
 * read as the key "seed" (past the duplicate-key check, which saw another name) and
 * "add_blob\u0000zzz" as add_blob; after a raw NUL the rest of the file went unread. */
static size_t nul_line(const char *text, size_t len)
{
    size_t line = 1;
    bool in_string = false;
    for (size_t i = 0; i < len; i++) {
        if (text[i] == 0)
            return line;
        line += text[i] == '\n';
        if (text[i] == '"')
            in_string = !in_string;
        else if (in_string && text[i] == '\\' && i + 1 < len) {
            if (text[i + 1] == 'u' && i + 5 < len && !memcmp(text + i + 2, "0000", 4))
                return line;
            i++; /* the escaped character: \" does not end the string */
        }
    }
    return 0;
}

/* line_at is the line of text[at] (at <= the text's length). */
static size_t line_at(const char *text, size_t at)
{
    size_t line = 1;
    for (size_t i = 0; i < at; i++)
        line += text[i] == '\n';
    return line;
}

/* big_number refuses a number that cJSON would read rounded (jnum.h), naming its line. */
static ph_err big_number(const char *text, size_t len, const char *source, ph_msg *msg)
{
    size_t n, at = jnum_beyond(text, len, &n);
    if (at == JNUM_NONE)
        return PH_OK;
    return ph_fail(msg, PH_ERANGE, "%s: line %zu: %.*s%s is beyond 2^53, where JSON's numbers "
                   "(doubles) would read it rounded; no setting goes that high", source,
                   line_at(text, at),
                   (int)(n < 24 ? n : 24), text + at, n > 24 ? "..." : "");
}

cfg_t *cfg_parse(const char *text, size_t len, const char *source, const char *dir, ph_msg *msg)
{
    ctx c = {source, msg};
    cfg_t *cfg = calloc(1, sizeof *cfg);
    if (!cfg) {
        ph_fail(msg, PH_ENOMEM, "%s: no memory", source);
        return NULL;
    }
    set_defaults(cfg);
    snprintf(cfg->source, sizeof cfg->source, "%s", source);
    if (len && !text[len - 1])
        len--; /* a C string's own terminator, counted in: not a NUL inside */
    size_t nul = nul_line(text, len);
    if (nul) {
        ph_fail(msg, PH_EFORMAT, "%s: line %zu: a NUL character (raw or \\u0000), which no "
                "setting may hold", source, nul);
        cfg_destroy(cfg);
        return NULL;
    }
    if (big_number(text, len, source, msg)) {
        cfg_destroy(cfg);
        return NULL;
    }
    const char *end = NULL;
    cJSON *root = cJSON_ParseWithLengthOpts(text, len, &end, false);
    ph_err e = PH_OK;
    if (!root) {
        size_t at = end && end >= text ? (size_t)(end - text) : 0;
        e = ph_fail(msg, PH_EFORMAT, "%s: line %zu: not valid JSON", source,
                    line_at(text, at < len ? at : len));
    } else {
        /* cJSON stops at the end of the first value: anything after it but space is an
         * error, not something to ignore. */
        size_t at = (size_t)(end - text);
        while (at < len && strchr(" \t\r\n", text[at]) && text[at])
            at++;
        if (at < len && text[at])
            e = ph_fail(msg, PH_EFORMAT, "%s: text after the JSON value", source);
        else
            e = read_top(&c, cfg, root, dir);
    }
    cJSON_Delete(root);
    if (e) {
        cfg_destroy(cfg);
        return NULL;
    }
    cfg->hash = hash_bytes(HASH_INIT, text, len);
    if (cfg->arena_image[0])
        cfg->hash = hash_u64(cfg->hash, cfg->arena_digest);
    return cfg;
}

cfg_t *cfg_load(const char *path, ph_msg *msg)
{
    if (!path)
        return cfg_parse(default_text, strlen(default_text), "(embedded default)", ".", msg);
    file_data f;
    if (file_read(path, "config", CFG_MAX_FILE, &f, msg))
        return NULL;
    char dir[CFG_PATH_MAX];
    snprintf(dir, sizeof dir, "%s", path);
    char *slash = strrchr(dir, '/');
    if (slash)
        *slash = 0;
    else
        strcpy(dir, ".");
    cfg_t *cfg = cfg_parse(f.data, f.len, path, dir, msg);
    file_free(&f);
    return cfg;
}

static void free_actions(cfg_action *a, uint32_t n)
{
    for (uint32_t i = 0; a && i < n; i++)
        free(a[i].data);
    free(a);
}

void cfg_destroy(cfg_t *c)
{
    if (!c)
        return;
    free_actions(c->setup, c->nsetup);
    free_actions(c->schedule, c->nschedule);
    free(c->curve_allowed);
    free(c->curve_inline);
    free(c);
}
