/* ctl.c - physarum-ctl: every physarumd command from the shell, replies as JSON.
 *
 *   physarum-ctl [--endpoint E] [--timeout S] [--name N] COMMAND [ARGS] [--FIELD VALUE]...
 *   physarum-ctl raw '{"cmd": "status"}'
 *   physarum-ctl watch [--lcm-url U] [--prefix P]
 *
 * Each `--field value` after the command becomes a request field (numbers, true/false
 * and strings are told apart by their text). Exit status: 0 success, 1 the daemon
 * refused (its message on stderr), 2 bad usage, 3 no daemon answered in time.
 */
#include "keys.h"
#include "proto.h"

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
               "[--out F.pgm]\n"
               "  raw JSON        send a JSON object as the request\n"
               "  watch [--lcm-url U] [--prefix P]   live blobs and status from LCM, until Ctrl-C\n"
               "  telemetry [--frame_hz F] [--frame_max_bytes B] [--blobs_every N] ...\n"
               "CURVE: --server-key the daemon's public key (Z85, or its .pub file), --key this\n"
               "  client's secret key file (physarum-keygen NAME makes NAME.key and NAME.pub).\n"
               "Defaults: --endpoint tcp://127.0.0.1:7700 --timeout 10 (seconds).\n"
               "Exit: 0 ok, 1 refused by the daemon, 2 bad usage, 3 no reply in time.\n"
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
    proto_pack_str(pk, t);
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
    msgpack_sbuffer sb;
    msgpack_packer pk;
    uint32_t n;
    msgpack_sbuffer body;
    msgpack_packer bpk;
    const char *out_file;
} request;

static void field(request *r, const char *key)
{
    proto_pack_str(&r->bpk, key);
    r->n++;
}

static int pack_shape(request *r, int argc, char **argv, int *i)
{
    if (*i >= argc || argv[*i][0] == '-') {
        fprintf(stderr, "physarum-ctl: give a shape: rect X Y W H, disc X Y R, point X Y or "
                        "polygon X1 Y1 X2 Y2 X3 Y3...\n");
        return -1;
    }
    const char *shape = argv[(*i)++];
    field(r, "shape");
    proto_pack_str(&r->bpk, shape);
    if (!strcmp(shape, "polygon")) {
        int start = *i;
        while (*i < argc && strncmp(argv[*i], "--", 2))
            (*i)++;
        int n = *i - start;
        if (n < 6 || n % 2) {
            fprintf(stderr, "physarum-ctl: a polygon needs at least 3 points: X1 Y1 X2 Y2 X3 Y3\n");
            return -1;
        }
        field(r, "points");
        msgpack_pack_array(&r->bpk, n / 2);
        for (int k = 0; k < n; k += 2) {
            msgpack_pack_array(&r->bpk, 2);
            pack_token(&r->bpk, argv[start + k]);
            pack_token(&r->bpk, argv[start + k + 1]);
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
        field(r, names[k]);
        pack_token(&r->bpk, argv[*i]);
    }
    return 0;
}

/* build packs the request for argv[i...] into r->sb; returns -1 on bad usage. */
static int build(request *r, const spec *s, int argc, char **argv, int i)
{
    int npos = 0;
    if (s->shape && pack_shape(r, argc, argv, &i))
        return -1;
    for (; i < argc; i++) {
        const char *a = argv[i];
        if (!strncmp(a, "--", 2) && a[2] && !(a[2] >= '0' && a[2] <= '9')) {
            if (i + 1 >= argc) {
                fprintf(stderr, "physarum-ctl: %s needs a value\n", a);
                return -1;
            }
            if (!strcmp(a, "--out")) {
                r->out_file = argv[++i];
                continue;
            }
            field(r, a + 2);
            pack_token(&r->bpk, argv[++i]);
        } else if (npos < 4 && s->pos[npos]) {
            field(r, s->pos[npos++]);
            pack_token(&r->bpk, a);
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
    msgpack_pack_map(&r->pk, r->n + 1);
    proto_pack_str(&r->pk, "cmd");
    proto_pack_str(&r->pk, s->cmd);
    msgpack_sbuffer_write(&r->sb, r->body.data, r->body.size);
    return 0;
}

static int build_raw(request *r, const char *json)
{
    cJSON *j = cJSON_Parse(json);
    if (!j || !cJSON_IsObject(j)) {
        fprintf(stderr, "physarum-ctl: raw needs a JSON object, e.g. '{\"cmd\": \"status\"}'\n");
        cJSON_Delete(j);
        return -1;
    }
    proto_pack_json(&r->pk, j, NULL);
    cJSON_Delete(j);
    return 0;
}

/* ---- the exchange -------------------------------------------------------------------- */

static int write_pgm(const char *path, const msgpack_object *reply)
{
    const msgpack_object *w = proto_field(reply, "width"), *h = proto_field(reply, "height"),
                         *d = proto_field(reply, "data");
    if (!w || !h || !d || d->type != MSGPACK_OBJECT_BIN)
        return -1;
    FILE *f = fopen(path, "wb");
    if (!f)
        return -1;
    fprintf(f, "P5\n%lu %lu\n255\n", (unsigned long)w->via.u64, (unsigned long)h->via.u64);
    size_t n = fwrite(d->via.bin.ptr, 1, d->via.bin.size, f);
    return fclose(f) == 0 && n == d->via.bin.size ? 0 : -1;
}

/* How to reach the daemon: the command-line options. */
typedef struct {
    const char *endpoint, *name;
    const char *server_key, *key; /* CURVE: both or neither */
    double timeout;
} link_opts;

static int exchange(const link_opts *o, request *r)
{
    const char *endpoint = o->endpoint;
    double timeout = o->timeout;
    void *ctx = zmq_ctx_new();
    void *s = zmq_socket(ctx, ZMQ_DEALER);
    int linger = 0;
    zmq_setsockopt(s, ZMQ_LINGER, &linger, sizeof linger);
    if (o->name)
        zmq_setsockopt(s, ZMQ_ROUTING_ID, o->name, strlen(o->name));
    ph_msg why;
    void *mon = NULL;
    bool bad_key = o->server_key && keys_client(s, o->server_key, o->key, &why);
    /* Watched with or without CURVE: a daemon that requires CURVE fails a plain client's
     * handshake without a word, and the monitor is the only way to tell the user why. */
    if (!bad_key && !(mon = keys_monitor(ctx, s)))
        bad_key = true, snprintf(why.text, sizeof why.text, "cannot monitor the handshake");
    if (bad_key) {
        fprintf(stderr, "physarum-ctl: %s\n", why.text);
        zmq_close(s), zmq_ctx_term(ctx);
        return 2;
    }
    if (zmq_connect(s, endpoint) != 0) {
        fprintf(stderr, "physarum-ctl: bad endpoint '%s': %s\n", endpoint,
                zmq_strerror(zmq_errno()));
        zmq_close(s), zmq_ctx_term(ctx);
        return 2;
    }
    zmq_send(s, r->sb.data, r->sb.size, 0);
    zmq_pollitem_t it = {s, 0, ZMQ_POLLIN, 0};
    int rc = 3;
    if (zmq_poll(&it, 1, (long)(timeout * 1000)) <= 0) {
        const char *refusal = keys_refusal(mon, o->server_key != NULL);
        if (refusal) {
            fprintf(stderr, "physarum-ctl: %s %s\n", endpoint, refusal);
            rc = 1;
        } else {
            fprintf(stderr, "physarum-ctl: no reply from %s within %g s (is physarumd running?)\n",
                    endpoint, timeout);
        }
    } else {
        zmq_msg_t m;
        zmq_msg_init(&m);
        zmq_msg_recv(&m, s, 0);
        msgpack_unpacked u;
        msgpack_unpacked_init(&u);
        size_t off = 0;
        if (msgpack_unpack_next(&u, zmq_msg_data(&m), zmq_msg_size(&m), &off) !=
                MSGPACK_UNPACK_SUCCESS ||
            u.data.type != MSGPACK_OBJECT_MAP) {
            fprintf(stderr, "physarum-ctl: the reply is not a msgpack map\n");
            rc = 1;
        } else {
            size_t cap = zmq_msg_size(&m) * 2 + 4096;
            char *json = malloc(cap);
            proto_to_json(&u.data, json, cap);
            puts(json);
            free(json);
            const msgpack_object *ok = proto_field(&u.data, "ok");
            rc = ok && ok->type == MSGPACK_OBJECT_BOOLEAN && ok->via.boolean ? 0 : 1;
            if (rc) {
                char text[512] = "(no message)";
                const msgpack_object *msg = proto_field(&u.data, "message");
                if (msg)
                    proto_obj_str(msg, text, sizeof text);
                fprintf(stderr, "physarum-ctl: %s\n", text);
            } else if (r->out_file && write_pgm(r->out_file, &u.data)) {
                fprintf(stderr, "physarum-ctl: cannot write '%s'\n", r->out_file);
                rc = 1;
            }
        }
        msgpack_unpacked_destroy(&u);
        zmq_msg_close(&m);
    }
    if (mon)
        zmq_close(mon);
    zmq_close(s);
    zmq_ctx_term(ctx);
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
    int lines; /* printed last time, to redraw in place */
} watch_state;

static void on_status(const lcm_recv_buf_t *rb, const char *ch, const physarum_status_t *m, void *u)
{
    (void)rb, (void)ch;
    watch_state *w = u;
    if (w->status)
        physarum_status_t_destroy(w->status);
    w->status = physarum_status_t_copy(m);
}

static void on_blobs(const lcm_recv_buf_t *rb, const char *ch, const physarum_blobs_t *m, void *u)
{
    (void)rb, (void)ch;
    watch_state *w = u;
    if (w->lines)
        printf("\033[%dA\033[J", w->lines); /* back to the top of the last block */
    int lines = 0;
    if (w->status) {
        printf("step %lld  %.0f steps/s  %s  particles %d  clients %d\n",
               (long long)w->status->step, w->status->steps_per_s, w->status->mode,
               w->status->particles, w->status->clients);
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

static int watch(int argc, char **argv, int i)
{
    const char *url = "udpm://239.255.76.67:7667?ttl=0", *prefix = "PHYSARUM_";
    for (; i < argc; i++) {
        if (!strcmp(argv[i], "--lcm-url") && i + 1 < argc)
            url = argv[++i];
        else if (!strcmp(argv[i], "--prefix") && i + 1 < argc)
            prefix = argv[++i];
        else {
            fprintf(stderr, "physarum-ctl: watch takes --lcm-url U and --prefix P\n");
            return 2;
        }
    }
    lcm_t *lcm = lcm_create(url);
    if (!lcm) {
        fprintf(stderr,
                "physarum-ctl: LCM could not start on %s (a multicast route is "
                "needed: run it through clients/physarum-netns)\n",
                url);
        return 3;
    }
    watch_state w = {NULL, 0};
    char ch[80];
    snprintf(ch, sizeof ch, "%sSTATUS", prefix);
    physarum_status_t_subscription_t *ss = physarum_status_t_subscribe(lcm, ch, on_status, &w);
    snprintf(ch, sizeof ch, "%sBLOBS", prefix);
    physarum_blobs_t_subscription_t *bs = physarum_blobs_t_subscribe(lcm, ch, on_blobs, &w);
    signal(SIGINT, on_int);
    signal(SIGTERM, on_int);
    while (!stop)
        lcm_handle_timeout(lcm, 200);
    if (w.status)
        physarum_status_t_destroy(w.status);
    physarum_status_t_unsubscribe(lcm, ss);
    physarum_blobs_t_unsubscribe(lcm, bs);
    lcm_destroy(lcm);
    return 0;
}

int main(int argc, char **argv)
{
    link_opts o = {"tcp://127.0.0.1:7700", NULL, NULL, NULL, 10};
    int i = 1;
    for (; i < argc && !strncmp(argv[i], "--", 2); i++) {
        const char *a = argv[i];
        if (!strcmp(a, "--help")) {
            usage(stdout);
            return 0;
        }
        if (i + 1 >= argc) {
            fprintf(stderr, "physarum-ctl: %s needs a value\n", a);
            return 2;
        }
        if (!strcmp(a, "--endpoint"))
            o.endpoint = argv[++i];
        else if (!strcmp(a, "--name"))
            o.name = argv[++i];
        else if (!strcmp(a, "--server-key"))
            o.server_key = argv[++i];
        else if (!strcmp(a, "--key"))
            o.key = argv[++i];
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
    if (!o.server_key != !o.key) {
        fprintf(stderr, "physarum-ctl: CURVE needs both --server-key and --key\n");
        return 2;
    }
    const char *cmd = argv[i++];
    if (!strcmp(cmd, "watch"))
        return watch(argc, argv, i);
    request r = {.n = 0, .out_file = NULL};
    msgpack_sbuffer_init(&r.sb);
    msgpack_packer_init(&r.pk, &r.sb, msgpack_sbuffer_write);
    msgpack_sbuffer_init(&r.body);
    msgpack_packer_init(&r.bpk, &r.body, msgpack_sbuffer_write);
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
                fprintf(stderr, "physarum-ctl: unknown command '%s' (see --help)\n", cmd);
        }
    }
    if (rc == 0)
        rc = exchange(&o, &r);
    else
        rc = 2;
    msgpack_sbuffer_destroy(&r.sb);
    msgpack_sbuffer_destroy(&r.body);
    return rc;
}
