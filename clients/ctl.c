/* ctl.c - physarum-ctl: every physarumd command from the shell, replies as JSON.
 *
 *   physarum-ctl [--endpoint E] [--timeout S] [--name N] COMMAND [ARGS] [--FIELD VALUE]...
 *   physarum-ctl raw '{"cmd": "status"}'
 *   physarum-ctl watch [--lcm-url U] [--prefix P]
 *   physarum-ctl discover [--lcm-url U] [--seconds S]
 *
 * Each `--field value` after the command becomes a request field (numbers, true/false
 * and strings are told apart by their text). Exit status: 0 success, 1 the daemon
 * refused (its message on stderr, with a "did you mean" for a mistyped name), 2 bad
 * usage, 3 no daemon answered in time, 4 the --out file could not be written.
 */
#include "jnum.h"
#include "phc.h"

#include "physarum_blobs_t.h"
#include "physarum_status_t.h"

#include <cjson/cJSON.h>
#include <errno.h>
#include <lcm/lcm.h>
#include <math.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <time.h>
#include <unistd.h>
#include <zmq.h>

typedef struct {
    const char *name;   /* as typed */
    const char *cmd;    /* as sent */
    const char *pos[4]; /* positional fields, in order */
    int required;       /* how many of them are required */
    bool shape;         /* positional geometry: SHAPE COORDS... */
} spec;

static const spec specs[] = {
    {"status", "status", {0}, 0, false},
    {"blobs", "blobs", {0}, 0, false},
    {"list", "list", {0}, 0, false},
    {"attract", "attract", {"x", "y"}, 2, false},
    {"irradiate", "irradiate", {0}, 0, true},
    {"move", "move", {"stimulus", "x", "y"}, 3, false},
    {"change", "change", {"stimulus"}, 1, false},
    {"remove", "remove", {"stimulus"}, 1, false},
    {"clear", "clear", {0}, 0, false},
    {"place", "place", {"n"}, 1, false},
    {"add-blob", "add_blob", {"x", "y", "n"}, 3, false},
    {"remove-particles", "remove_particles", {0}, 0, true},
    {"add-walls", "add_walls", {0}, 0, true},
    {"clear-walls", "clear_walls", {0}, 0, true},
    {"set", "set", {"name", "value"}, 2, false},
    {"get", "get", {"name"}, 0, false},
    {"pause", "pause", {0}, 0, false},
    {"resume", "resume", {0}, 0, false},
    {"lockstep", "lockstep", {0}, 0, false},
    {"rate", "rate", {"steps_per_s"}, 1, false},
    {"step", "step", {"n"}, 0, false},
    {"reset", "reset", {"seed"}, 0, false},
    {"frame", "frame", {0}, 0, false},
    {"telemetry", "telemetry", {0}, 0, false},
    {"barrier-join", "barrier_join", {"quorum"}, 0, false},
    {"barrier-leave", "barrier_leave", {0}, 0, false},
    {"barrier-step", "barrier_step", {"n"}, 0, false},
    {"save", "save", {"name"}, 0, false},
    {"load", "load", {"name"}, 1, false},
    {"snapshots", "snapshots", {0}, 0, false},
};

static void usage(FILE *f)
{
    fprintf(f, "usage: physarum-ctl [--endpoint E] [--timeout S] [--name N] "
               "[--server-key K --key F] COMMAND [ARGS] [--FIELD VALUE]...\n"
               "  status | blobs | list | pause | resume | lockstep | clear [--owner O]\n"
               "  attract X Y [--radius R] [--value V] [--covered C] [--capacity C] [--expires N]\n"
               "  irradiate rect X Y W H | disc X Y R | polygon X1 Y1 X2 Y2 X3 Y3... [--weight W]\n"
               "  move ID X Y | change ID [--value V] [--weight W] ... | remove ID\n"
               "  place N [--where all|start] | add-blob X Y N\n"
               "  remove-particles SHAPE... | add-walls SHAPE... | clear-walls SHAPE...\n"
               "  set NAME VALUE | get [NAME] | rate STEPS_PER_S | step [N] | reset [SEED]\n"
               "  frame [--kind flux|occupancy] [--downsample D] [--x0 X --y0 Y --w W --h H] "
               "[--out F.pgm [--invert]]\n"
               "  barrier-join [QUORUM] | barrier-leave | barrier-step [N]   the shared lockstep\n"
               "                  (a barrier_step's commands: use raw)\n"
               "  raw JSON        send a JSON object as the request\n"
               "  watch [--lcm-url U] [--prefix P]   live blobs and status from LCM, until Ctrl-C\n"
               "  discover [--lcm-url U] [--seconds S]   every daemon heard on the LCM group in S\n"
               "                  seconds (3): one JSON object each (prefix, endpoint, ...)\n"
               "  telemetry [--frame_hz F] [--frame_every N] [--frame_max_bytes B] [--blobs_every N] ...\n"
               "  save [NAME] | load NAME [--ignore_config_hash true] | snapshots\n"
               "CURVE: --server-key the daemon's public key (Z85, or its .pub file), --key this\n"
               "  client's secret key file (physarum-keygen NAME makes NAME.key and NAME.pub).\n"
               "Defaults: --endpoint tcp://127.0.0.1:7700 --timeout 10 (seconds),\n"
               "  --name ctl-HOST-PID (the daemon's name for this client, and its stimuli's owner).\n"
               "Exit: 0 ok, 1 refused by the daemon, 2 bad usage, 3 no reply in time (discover:\n"
               "  no daemon heard),\n"
               "  4 the --out file could not be written.\n"
               "See msgs/PROTOCOL.md for every command and field.\n");
}

/* pack_token packs a command-line word as a bool, a number or a string. */
static void pack_token(msgpack_packer *pk, const char *t)
{
    char *end;
    if (!strcmp(t, "true") || !strcmp(t, "false")) {
        t[0] == 't' ? msgpack_pack_true(pk) : msgpack_pack_false(pk);
        return;
    }
    errno = 0;
    double v = strtod(t, &end);
    if (*t && !*end && !errno && isfinite(v)) {
        if (v == floor(v) && fabs(v) < 9.0e15)
            msgpack_pack_int64(pk, (int64_t)v);
        else
            msgpack_pack_double(pk, v);
        return;
    }
    if (*t && !*end &&
        (!strcasecmp(t, "nan") || !strncasecmp(t, "inf", 3) || !strncasecmp(t, "-inf", 4))) {
        msgpack_pack_double(pk, v); /* let the daemon say what it thinks of NaN */
        return;
    }
    phc_pack_str(pk, t);
}

static int shape_fields(const char *shape, const char **names)
{
    static const char *const point[] = {"x", "y"}, *const disc[] = {"x", "y", "r"},
                             *const rect[] = {"x", "y", "w", "h"};
    const char *const *src = !strcmp(shape, "point")  ? point
                             : !strcmp(shape, "disc") ? disc
                             : !strcmp(shape, "rect") ? rect
                                                      : NULL;
    int n = src == point ? 2 : src == disc ? 3 : src == rect ? 4 : -1;
    for (int i = 0; i < n; i++)
        names[i] = src[i];
    return n;
}

typedef struct {
    phc_req *req;
    const char *out_file; /* --out: where a frame reply's pixels go */
    bool invert;          /* --invert: the paper's style, dark flux on white */
    char param[64];       /* the parameter named (set, get), for a did-you-mean */
} request;

/* Every request field of msgs/PROTOCOL.md: what a mistyped --FIELD is matched against. */
static const char *const known_fields[] = {
    "x",         "y",         "w",           "h",         "r",          "radius",
    "value",     "covered",   "capacity",    "expires",   "shape",      "points",
    "weight",    "stimulus",  "owner",       "n",         "where",      "name",
    "params",    "steps_per_s", "seed",      "kind",      "x0",         "y0",
    "downsample", "scale",    "frame_hz",    "frame_max_bytes", "frame_downsample",
    "blobs_every", "blobs_hz", "frame_every", "hash",     "id",        "cmd",
    "quorum",    "commands",  "ignore_config_hash"};

static msgpack_packer *field(request *r, const char *key)
{
    return phc_req_key(r->req, key);
}

static int pack_shape(request *r, int argc, char **argv, int *i)
{
    if (*i >= argc || argv[*i][0] == '-') {
        fprintf(stderr, "physarum-ctl: give a shape: rect X Y W H, disc X Y R, point X Y or "
                        "polygon X1 Y1 X2 Y2 X3 Y3...\n");
        return -1;
    }
    const char *shape = argv[(*i)++];
    phc_req_str(r->req, "shape", shape);
    if (!strcmp(shape, "polygon")) {
        int start = *i;
        while (*i < argc && strncmp(argv[*i], "--", 2))
            (*i)++;
        int n = *i - start;
        if (n < 6 || n % 2) {
            fprintf(stderr, "physarum-ctl: a polygon needs at least 3 points: X1 Y1 X2 Y2 X3 Y3\n");
            return -1;
        }
        msgpack_packer *pk = field(r, "points");
        msgpack_pack_array(pk, n / 2);
        for (int k = 0; k < n; k += 2) {
            msgpack_pack_array(pk, 2);
            pack_token(pk, argv[start + k]);
            pack_token(pk, argv[start + k + 1]);
        }
        return 0;
    }
    const char *names[4];
    int n = shape_fields(shape, names);
    if (n < 0) {
        fprintf(stderr, "physarum-ctl: unknown shape '%s' (rect, disc, point, polygon)\n", shape);
        return -1;
    }
    for (int k = 0; k < n; k++, (*i)++) {
        if (*i >= argc) {
            fprintf(stderr, "physarum-ctl: %s needs %d numbers\n", shape, n);
            return -1;
        }
        pack_token(field(r, names[k]), argv[*i]);
    }
    return 0;
}

/* build packs the request for argv[i...] into r->req; returns -1 on bad usage. */
static int build(request *r, const spec *s, int argc, char **argv, int i)
{
    int npos = 0;
    if (!(r->req = phc_req_new(s->cmd)) || (s->shape && pack_shape(r, argc, argv, &i)))
        return -1;
    for (; i < argc; i++) {
        const char *a = argv[i];
        if (!strcmp(a, "--invert")) {
            r->invert = true; /* ours, not a field: it takes no value */
            continue;
        }
        if (!strncmp(a, "--", 2) && a[2] && !(a[2] >= '0' && a[2] <= '9')) {
            if (i + 1 >= argc) {
                fprintf(stderr, "physarum-ctl: %s needs a value\n", a);
                return -1;
            }
            if (!strcmp(a, "--out")) {
                r->out_file = argv[++i];
                continue;
            }
            pack_token(field(r, a + 2), argv[++i]);
        } else if (npos < 4 && s->pos[npos]) {
            if (!strcmp(s->pos[npos], "name")) { /* a name, even one made of digits */
                snprintf(r->param, sizeof r->param, "%s", a);
                phc_pack_str(field(r, s->pos[npos++]), a);
                continue;
            }
            pack_token(field(r, s->pos[npos++]), a);
        } else {
            fprintf(stderr, "physarum-ctl: unexpected argument '%s' for %s\n", a, s->name);
            return -1;
        }
    }
    if (npos < s->required) {
        fprintf(stderr, "physarum-ctl: %s needs", s->name);
        for (int k = 0; k < s->required; k++)
            fprintf(stderr, " %s", s->pos[k]);
        fprintf(stderr, " (see --help)\n");
        return -1;
    }
    return 0;
}

/* build_raw sends a JSON object as it is, "cmd" and all; only one JSON value, without
 * a NUL (phc_json_strict): cJSON alone read '{"cmd":"status"} {"cmd":"reset"}' as the
 * status, and '{"cmd":"set","params":{"SO\u0000x":9}}' set SO. */
static int build_raw(request *r, const char *json)
{
    size_t n, big = jnum_beyond(json, strlen(json), &n);
    if (big != JNUM_NONE) {
        fprintf(stderr, "physarum-ctl: raw: %.*s%s (at character %zu) is beyond 2^53, where "
                "JSON's numbers would be read rounded; no field goes that high\n",
                (int)(n < 24 ? n : 24), json + big, n > 24 ? "..." : "", big + 1);
        return -1;
    }
    char why[160];
    cJSON *j = phc_json_strict(json, strlen(json), why, sizeof why), *v;
    if (!j) {
        fprintf(stderr, "physarum-ctl: raw: %s\n", why);
        return -1;
    }
    if (!cJSON_IsObject(j) || !(r->req = phc_req_new(NULL))) {
        fprintf(stderr, "physarum-ctl: raw needs a JSON object, e.g. '{\"cmd\": \"status\"}'\n");
        cJSON_Delete(j);
        return -1;
    }
    for (v = j->child; v; v = v->next)
        phc_pack_json(phc_req_key(r->req, v->string), v);
    cJSON_Delete(j);
    return 0;
}

/* ---- the exchange -------------------------------------------------------------------- */

/* How to reach the daemon: the command-line options. */
typedef struct {
    phc_link_opts link;
    double timeout;
} link_opts;

/* write_pgm writes a frame reply's pixels as a PGM; inverted, as the paper shows flux. */
static int write_pgm(const char *path, const msgpack_object *reply, bool invert)
{
    const msgpack_object *d = phc_field(reply, "data");
    double w, h;
    errno = 0; /* a reply without a frame fails with errno 0, and says so */
    /* The header must say what the pixels are, or the file is not a picture. */
    if (!phc_num(reply, "width", &w) || !phc_num(reply, "height", &h) || !d ||
        d->type != MSGPACK_OBJECT_BIN || w * h != d->via.bin.size)
        return -1;
    FILE *f = fopen(path, "wb");
    if (!f)
        return -1;
    fprintf(f, "P5\n%.0f %.0f\n255\n", w, h);
    size_t n = 0;
    for (uint32_t i = 0; i < d->via.bin.size; i++) {
        unsigned char v = (unsigned char)d->via.bin.ptr[i];
        n += fputc(invert ? 255 - v : v, f) != EOF;
    }
    return fclose(f) == 0 && n == d->via.bin.size ? 0 : -1;
}

/* print_reply prints the reply as JSON; with --out, without the pixels, which go to
 * the file instead of filling the terminal with base64. */
static void print_reply(const msgpack_object *map, const request *r)
{
    msgpack_object_kv kv[64];
    msgpack_object shown = *map;
    if (r->out_file && map->type == MSGPACK_OBJECT_MAP && map->via.map.size <= 64) {
        uint32_t n = 0;
        for (uint32_t i = 0; i < map->via.map.size; i++) {
            const msgpack_object *k = &map->via.map.ptr[i].key;
            if (!(k->type == MSGPACK_OBJECT_STR && k->via.str.size == 4 &&
                  !memcmp(k->via.str.ptr, "data", 4)))
                kv[n++] = map->via.map.ptr[i];
        }
        shown.via.map.ptr = kv, shown.via.map.size = n;
    }
    phc_print_json(stdout, &shown);
    putchar('\n');
}

/* param_names asks the daemon for its parameters' names (into out, of cap); how many. */
static size_t param_names(phc_link *l, const link_opts *o, char (*out)[32], size_t cap)
{
    phc_req *q = phc_req_new("get");
    phc_reply *reply = NULL;
    ph_msg why;
    size_t n = 0;
    if (q && phc_call(l, q, (long)(o->timeout * 1000), &reply, &why) == PH_OK) {
        const msgpack_object *p = phc_field(phc_reply_map(reply), "params");
        for (uint32_t i = 0; p && p->type == MSGPACK_OBJECT_MAP && i < p->via.map.size && n < cap;
             i++)
            n += phc_obj_str(&p->via.map.ptr[i].key, out[n], sizeof out[n]);
    }
    phc_reply_free(reply);
    phc_req_free(q);
    return n;
}

/* suggest prints "did you mean" for a refused name: a parameter (against the daemon's
 * own list) or a field (against the protocol's). */
static void suggest(phc_link *l, const link_opts *o, const msgpack_object *map, const request *r)
{
    char err[32] = "", fld[64] = "", names[64][32];
    const char *best = NULL;
    if (!phc_obj_str(phc_field(map, "error"), err, sizeof err) || strcmp(err, "unknown_name") ||
        !phc_obj_str(phc_field(map, "field"), fld, sizeof fld))
        return;
    if (!strcmp(fld, "name") && r->param[0]) {
        const char *ptrs[64];
        size_t n = param_names(l, o, names, 64);
        for (size_t i = 0; i < n; i++)
            ptrs[i] = names[i];
        best = phc_closest(r->param, ptrs, n);
    } else {
        best = phc_closest(fld, known_fields, sizeof known_fields / sizeof known_fields[0]);
    }
    if (best)
        fprintf(stderr, "physarum-ctl: did you mean '%s'?\n", best);
}

/* answer prints the reply and judges it: 0 ok, 1 refused, 4 the --out file failed. */
static int answer(phc_link *l, const link_opts *o, const phc_reply *reply, const request *r)
{
    const msgpack_object *map = phc_reply_map(reply);
    ph_msg why;
    print_reply(map, r);
    if (!phc_reply_ok(reply, &why)) {
        fprintf(stderr, "physarum-ctl: %s\n", why.text);
        suggest(l, o, map, r);
        return 1;
    }
    if (r->out_file && write_pgm(r->out_file, map, r->invert)) {
        fprintf(stderr, "physarum-ctl: cannot write '%s': %s\n", r->out_file,
                errno ? strerror(errno) : "the reply holds no frame");
        return 4;
    }
    return 0;
}

static int exchange(const link_opts *o, const request *r)
{
    ph_msg why;
    phc_link *l = phc_link_open(&o->link, &why);
    if (!l) {
        fprintf(stderr, "physarum-ctl: %s\n", why.text);
        return 2;
    }
    phc_reply *reply;
    ph_err e = phc_call(l, r->req, (long)(o->timeout * 1000), &reply, &why);
    int rc = e == PH_OK ? answer(l, o, reply, r) : e == PH_EIO ? 3 : 1;
    if (e)
        fprintf(stderr, "physarum-ctl: %s\n", why.text);
    phc_reply_free(reply);
    phc_link_close(l);
    return rc;
}

/* ---- watch --------------------------------------------------------------------------- */

static volatile sig_atomic_t stop;

static void on_int(int sig)
{
    (void)sig;
    stop = 1;
}

typedef struct {
    physarum_status_t *status;
    int lines;     /* printed last time, to redraw in place */
    long received; /* messages so far: none yet means the user needs to be told */
} watch_state;

static void on_status(const char *ch, const void *msg, void *u)
{
    watch_state *w = u;
    w->received++;
    if (w->status)
        physarum_status_t_destroy(w->status);
    w->status = physarum_status_t_copy(msg);
}

static void on_blobs(const char *ch, const void *msg, void *u)
{
    const physarum_blobs_t *m = msg;
    watch_state *w = u;
    w->received++;
    if (w->lines)
        printf("\033[%dA\033[J", w->lines); /* back to the top of the last block */
    int lines = 0;
    if (w->status) {
        char mode[64]; /* anyone's bytes: escaped, never sent raw to the terminal */
        printf("step %lld  %.0f steps/s  %s  particles %d  clients %d\n",
               (long long)w->status->step, w->status->steps_per_s,
               phc_escape(w->status->mode, mode, sizeof mode), w->status->particles,
               w->status->clients);
        lines++;
    }
    printf("blobs at step %lld: %d (strays %d)\n", (long long)m->step, m->nblobs, m->strays);
    lines++;
    for (int i = 0; i < m->nblobs && i < 30; i++, lines++) {
        const physarum_blob_t *b = &m->blobs[i];
        printf("  id %-4d centroid %7.1f %7.1f  area %6d  v %+6.3f %+6.3f  parent %d\n", b->id,
               b->cx, b->cy, b->area, b->vx, b->vy, b->parent);
    }
    fflush(stdout);
    w->lines = lines;
}

/* open_lcm starts LCM on url for watch and discover, saying why when it cannot. */
static lcm_t *open_lcm(const char *url)
{
    ph_msg msg;
    lcm_t *lcm = phc_lcm_open(url, &msg);
    if (!lcm)
        fprintf(stderr,
                "physarum-ctl: %s (a multicast route is needed: run it through "
                "clients/physarum-netns)\n",
                msg.text);
    return lcm;
}

static int watch(int argc, char **argv, int i)
{
    const char *url = "udpm://239.255.76.67:7667?ttl=0", *prefix = "PHYSARUM_";
    for (; i < argc; i++) {
        if (!strcmp(argv[i], "--lcm-url") && i + 1 < argc)
            url = argv[++i];
        else if (!strcmp(argv[i], "--prefix") && i + 1 < argc && phc_prefix_ok(argv[i + 1]))
            prefix = argv[++i];
        else {
            fprintf(stderr, "physarum-ctl: watch takes --lcm-url U and --prefix P (a daemon's: "
                            "at most %d printable characters)\n", PHC_PREFIX_MAX);
            return 2;
        }
    }
    lcm_t *lcm = open_lcm(url);
    if (!lcm)
        return 3;
    watch_state w = {NULL, 0, 0};
    char ch[80];
    phc_sub *ss = phc_channel_pattern(ch, sizeof ch, prefix, "STATUS")
                      ? phc_subscribe(lcm, ch, PHC_STATUS, on_status, &w) : NULL;
    phc_sub *bs = phc_channel_pattern(ch, sizeof ch, prefix, "BLOBS")
                      ? phc_subscribe(lcm, ch, PHC_BLOBS, on_blobs, &w) : NULL;
    signal(SIGINT, on_int);
    signal(SIGTERM, on_int);
    /* Silence looks like a hang: after a second without a message, say what we wait for
     * (and again every 10 s), on stderr so that stdout stays the display. */
    for (int ticks = 0; !stop; ticks++) {
        lcm_handle_timeout(lcm, 200);
        if (!w.received && ticks % 50 == 5)
            fprintf(stderr, "physarum-ctl: waiting for %sSTATUS and %sBLOBS on %s (%d s)...\n",
                    prefix, prefix, url, (ticks + 1) / 5);
    }
    if (w.status)
        physarum_status_t_destroy(w.status);
    phc_unsubscribe(lcm, ss);
    phc_unsubscribe(lcm, bs);
    lcm_destroy(lcm);
    return 0;
}

/* ---- discover ------------------------------------------------------------------------ */

#define MAX_DAEMONS 256 /* forged STATUS messages cannot make discover hold more */

/* One daemon heard: its latest STATUS, and on which channel. */
typedef struct {
    physarum_status_t *last;
    char channel[64];
    long heard;
} heard;

typedef struct {
    heard d[MAX_DAEMONS];
    int n;
    long mismatched, beyond; /* prefix not the channel's; daemons past MAX_DAEMONS */
} discovery;

static void on_announce(const char *ch, const void *msg, void *u)
{
    const physarum_status_t *m = msg;
    discovery *dv = u;
    size_t plen = strlen(m->prefix);
    /* A daemon publishes STATUS on its own prefix: a message that says otherwise is not
     * one (or was relayed under another name), and would send a client the wrong way. */
    if (strncmp(ch, m->prefix, plen) || strcmp(ch + plen, "STATUS")) {
        dv->mismatched++;
        return;
    }
    int i = 0;
    while (i < dv->n &&
           !(dv->d[i].last->instance_id == m->instance_id && !strcmp(dv->d[i].channel, ch)))
        i++;
    if (i == dv->n) {
        if (dv->n == MAX_DAEMONS) {
            dv->beyond++;
            return;
        }
        dv->n++;
        dv->d[i].heard = 0;
        dv->d[i].last = NULL;
        snprintf(dv->d[i].channel, sizeof dv->d[i].channel, "%s", ch);
    }
    if (dv->d[i].last)
        physarum_status_t_destroy(dv->d[i].last);
    dv->d[i].last = physarum_status_t_copy(m);
    dv->d[i].heard++;
}

static int by_prefix(const void *a, const void *b)
{
    const heard *x = a, *y = b;
    int c = strcmp(x->last->prefix, y->last->prefix);
    return c ? c : x->last->instance_id < y->last->instance_id ? -1 : 1;
}

static void print_daemon(const heard *h)
{
    const physarum_status_t *m = h->last;
    printf("{\"prefix\":");
    phc_print_json_str(stdout, m->prefix);
    printf(",\"endpoint\":");
    phc_print_json_str(stdout, m->endpoint);
    printf(",\"instance\":\"%016llx\",\"auth\":", (unsigned long long)m->instance_id);
    phc_print_json_str(stdout, m->auth);
    printf(",\"width\":%d,\"height\":%d,\"mode\":", m->width, m->height);
    phc_print_json_str(stdout, m->mode);
    printf(",\"step\":%lld,\"steps_per_s\":", (long long)m->step);
    /* anyone's number: NaN or infinity printed as %f is not JSON, and a reader (jq)
     * stops at it, losing the daemons listed after it */
    isfinite(m->steps_per_s) ? printf("%.1f", m->steps_per_s) : printf("null");
    printf(",\"particles\":%d,\"blobs\":%d,\"clients\":%d,\"seed\":%lld,\"heard\":%ld}\n",
           m->particles, m->blobs, m->clients, (long long)m->seed, h->heard);
}

/* discover listens to every STATUS channel on the group for a few seconds and lists the
 * daemons heard, one JSON object each, by prefix. STATUS comes once a second by
 * default, so 3 s hears every daemon at least twice. What it lists is what the daemons
 * claim: telemetry is not authenticated (PROTOCOL.md "Trust"). */
static int discover(int argc, char **argv, int i)
{
    const char *url = "udpm://239.255.76.67:7667?ttl=0";
    double seconds = 3;
    for (; i < argc; i++) {
        char *end = NULL;
        if (!strcmp(argv[i], "--lcm-url") && i + 1 < argc) {
            url = argv[++i];
        } else if (!strcmp(argv[i], "--seconds") && i + 1 < argc &&
                   (seconds = strtod(argv[++i], &end), !*end) && seconds >= 0.1 &&
                   seconds <= 3600) {
        } else {
            fprintf(stderr, "physarum-ctl: discover takes --lcm-url U and --seconds S "
                            "(0.1 to 3600)\n");
            return 2;
        }
    }
    lcm_t *lcm = open_lcm(url);
    if (!lcm)
        return 3;
    discovery *dv = calloc(1, sizeof *dv);
    phc_sub *sub = dv ? phc_subscribe(lcm, ".*STATUS", PHC_STATUS, on_announce, dv) : NULL;
    struct timespec t0, t;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    signal(SIGINT, on_int);
    for (double left = seconds; sub && left > 0 && !stop;) {
        lcm_handle_timeout(lcm, (int)fmin(200, ceil(left * 1000)));
        clock_gettime(CLOCK_MONOTONIC, &t);
        left = seconds - (t.tv_sec - t0.tv_sec) - (t.tv_nsec - t0.tv_nsec) * 1e-9;
    }
    int rc = 3;
    if (dv && dv->n) {
        qsort(dv->d, (size_t)dv->n, sizeof dv->d[0], by_prefix);
        for (int k = 0; k < dv->n; k++)
            print_daemon(&dv->d[k]);
        rc = 0;
    } else {
        fprintf(stderr, "physarum-ctl: no daemon heard on %s within %g s\n", url, seconds);
    }
    if (dv && (dv->mismatched || dv->beyond))
        fprintf(stderr,
                "physarum-ctl: ignored %ld STATUS messages whose prefix is not their "
                "channel's, and %ld from daemons beyond the first %d\n",
                dv->mismatched, dv->beyond, MAX_DAEMONS);
    for (int k = 0; dv && k < dv->n; k++)
        physarum_status_t_destroy(dv->d[k].last);
    phc_unsubscribe(lcm, sub);
    free(dv);
    lcm_destroy(lcm);
    return rc;
}

/* unknown_command says so, with the command most likely meant. */
static void unknown_command(const char *cmd)
{
    const char *names[sizeof specs / sizeof specs[0] + 3] = {"raw", "watch", "discover"};
    size_t n = 3;
    for (size_t k = 0; k < sizeof specs / sizeof specs[0]; k++)
        names[n++] = specs[k].name;
    const char *best = phc_closest(cmd, names, n);
    fprintf(stderr, "physarum-ctl: unknown command '%s'", cmd);
    if (best)
        fprintf(stderr, " (did you mean '%s'?)", best);
    fprintf(stderr, " (see --help)\n");
}

int main(int argc, char **argv)
{
    link_opts o = {{"tcp://127.0.0.1:7700", NULL, NULL, NULL, false}, 10};
    int i = 1;
    for (; i < argc && !strncmp(argv[i], "--", 2); i++) {
        const char *a = argv[i];
        if (!strcmp(a, "--help")) {
            usage(stdout);
            return 0;
        }
        if (phc_missing_value("physarum-ctl", a, i + 1 < argc ? argv[i + 1] : NULL))
            return 2;
        if (!strcmp(a, "--endpoint"))
            o.link.endpoint = argv[++i];
        else if (!strcmp(a, "--name"))
            o.link.name = argv[++i];
        else if (!strcmp(a, "--server-key"))
            o.link.server_key = argv[++i];
        else if (!strcmp(a, "--key"))
            o.link.key = argv[++i];
        else if (!strcmp(a, "--timeout")) {
            char *end;
            o.timeout = strtod(argv[++i], &end);
            if (*end || !(o.timeout > 0 && o.timeout <= 3600)) {
                fprintf(stderr, "physarum-ctl: --timeout needs seconds in (0, 3600]\n");
                return 2;
            }
        } else {
            fprintf(stderr, "physarum-ctl: unknown option '%s' (see --help)\n", a);
            return 2;
        }
    }
    if (i >= argc) {
        usage(stderr);
        return 2;
    }
    if (!o.link.server_key != !o.link.key) {
        fprintf(stderr, "physarum-ctl: CURVE needs both --server-key and --key\n");
        return 2;
    }
    const char *cmd = argv[i++];
    if (!strcmp(cmd, "watch"))
        return watch(argc, argv, i);
    if (!strcmp(cmd, "discover"))
        return discover(argc, argv, i);
    if (!o.link.name) { /* distinct from every other client's, and readable in events */
        static char name[128];
        o.link.name = phc_default_name("ctl", name, sizeof name);
    }
    request r = {0};
    int rc = -1;
    if (!strcmp(cmd, "raw")) {
        rc = i + 1 == argc ? build_raw(&r, argv[i]) : -1;
        if (i + 1 != argc)
            fprintf(stderr, "physarum-ctl: raw takes one JSON object\n");
    } else {
        for (size_t k = 0; k < sizeof specs / sizeof specs[0]; k++)
            if (!strcmp(specs[k].name, cmd))
                rc = build(&r, &specs[k], argc, argv, i);
        if (rc == -1 && argc > 0) {
            bool known = false;
            for (size_t k = 0; k < sizeof specs / sizeof specs[0]; k++)
                known |= !strcmp(specs[k].name, cmd);
            if (!known)
                unknown_command(cmd);
        }
    }
    if (rc == 0)
        rc = exchange(&o, &r);
    else
        rc = 2;
    phc_req_free(r.req);
    return rc;
}
