/* steer.c - physarum-steer: the closed-loop controller. It drives one blob to a goal, or
 * along waypoints, only by stimuli: light at its rear (push), an attractant ahead of it
 * (pull), or both, moving its stimuli as the blob moves instead of piling up new ones.
 *
 * Lockstep (--lockstep): it puts the daemon in lockstep and steps it itself, reading the
 * descriptors from each step reply, so a run is deterministic. Free-running: it reads the
 * descriptors from LCM and updates its stimuli on each BLOBS message.
 *
 * Exit status: 0 the blob's centroid came within --tolerance of the last goal; 1 the
 * step or time budget ran out (a summary says how close it got); 2 bad usage; 3 the
 * daemon did not answer (or refused the CURVE handshake: stderr says which).
 */
#include "keys.h"
#include "proto.h"

#include "physarum_blobs_t.h"

#include <lcm/lcm.h>
#include <math.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <zmq.h>

#define MAX_WAYPOINTS 64

typedef enum { PUSH = 1, PULL = 2, BOTH = 3 } strategy;

typedef struct {
    const char *endpoint, *lcm_url, *prefix;
    const char *server_key, *key; /* CURVE: both or neither */
    double gx[MAX_WAYPOINTS], gy[MAX_WAYPOINTS];
    int ngoals;
    strategy how;
    double tolerance;    /* cells */
    double weight;       /* light weight */
    double light_offset; /* light centre behind the centroid, in blob radii */
    double light_size;   /* light radius, in blob radii */
    double lead;         /* attractant ahead of the edge, cells */
    double value;        /* attractant projection */
    long every;          /* lockstep: steps between control updates */
    long max_steps;
    double timeout; /* seconds, free-running */
    long blob;      /* id to follow; 0 = the largest */
    bool lockstep, quiet;
} options;

typedef struct {
    void *ctx, *sock;
    void *mon;               /* the socket's failed handshakes, to say why nothing answers */
    uint32_t light, attract; /* our stimuli, 0 = not yet placed */
    uint32_t blob;
    int goal;
    long steps;
    double best;     /* closest approach to the current goal */
    long reply_ms;   /* how long to wait for a reply */
    zmq_msg_t reply; /* the last reply: unpacked strings point into it */
} controller;

/* ---- requests ------------------------------------------------------------------------ */

typedef struct {
    msgpack_sbuffer sb;
    msgpack_packer pk;
} req;

static void req_begin(req *r, const char *cmd, int fields)
{
    msgpack_sbuffer_init(&r->sb);
    msgpack_packer_init(&r->pk, &r->sb, msgpack_sbuffer_write);
    msgpack_pack_map(&r->pk, fields + 1);
    proto_pack_str(&r->pk, "cmd");
    proto_pack_str(&r->pk, cmd);
}

static void req_num(req *r, const char *k, double v)
{
    proto_pack_str(&r->pk, k);
    msgpack_pack_double(&r->pk, v);
}

static void req_int(req *r, const char *k, int64_t v)
{
    proto_pack_str(&r->pk, k);
    msgpack_pack_int64(&r->pk, v);
}

static void req_str(req *r, const char *k, const char *v)
{
    proto_pack_str(&r->pk, k);
    proto_pack_str(&r->pk, v);
}

/* call sends r and unpacks the reply into u; false (and a message) when the daemon does
 * not answer or refuses. */
static bool call(controller *c, req *r, msgpack_unpacked *u, const char **why)
{
    static char text[300];
    zmq_send(c->sock, r->sb.data, r->sb.size, 0);
    msgpack_sbuffer_destroy(&r->sb);
    zmq_pollitem_t it = {c->sock, 0, ZMQ_POLLIN, 0};
    *why = NULL;
    if (zmq_poll(&it, 1, c->reply_ms) <= 0) {
        *why = "no reply from the daemon";
        return false;
    }
    /* msgpack-c's strings point into the received bytes, so the message stays open in
     * the controller until the next call replaces it. */
    zmq_msg_close(&c->reply);
    zmq_msg_init(&c->reply);
    zmq_msg_recv(&c->reply, c->sock, 0);
    size_t off = 0;
    bool ok = msgpack_unpack_next(u, zmq_msg_data(&c->reply), zmq_msg_size(&c->reply), &off) ==
                  MSGPACK_UNPACK_SUCCESS &&
              u->data.type == MSGPACK_OBJECT_MAP;
    const msgpack_object *okv = ok ? proto_field(&u->data, "ok") : NULL;
    if (!okv || okv->type != MSGPACK_OBJECT_BOOLEAN || !okv->via.boolean) {
        const msgpack_object *msg = ok ? proto_field(&u->data, "message") : NULL;
        snprintf(text, sizeof text, "refused");
        if (msg)
            proto_obj_str(msg, text, sizeof text);
        *why = text;
        return false;
    }
    return true;
}

static bool call_simple(controller *c, req *r, uint32_t *id_out)
{
    msgpack_unpacked u;
    msgpack_unpacked_init(&u);
    const char *why;
    bool ok = call(c, r, &u, &why);
    if (ok && id_out) {
        const msgpack_object *id = proto_field(&u.data, "stimulus");
        *id_out = id ? (uint32_t)id->via.u64 : 0;
    }
    if (!ok)
        fprintf(stderr, "physarum-steer: %s\n", why);
    msgpack_unpacked_destroy(&u);
    return ok;
}

/* ---- control ------------------------------------------------------------------------- */

typedef struct {
    uint32_t id;
    double cx, cy, area;
    int count;
} blob;

static bool pick(controller *c, const blob *b, int n, blob *out)
{
    int best = -1;
    for (int i = 0; i < n; i++) {
        if (c->blob && b[i].id == c->blob) {
            *out = b[i];
            return true;
        }
        if (best < 0 || b[i].count > b[best].count)
            best = i;
    }
    if (best < 0)
        return false;
    c->blob = b[best].id; /* the followed blob is gone (or none chosen): take the largest */
    *out = b[best];
    return true;
}

/* place_or_move keeps one stimulus of each kind: placed once, then moved. */
static bool place_light(controller *c, const options *o, double x, double y, double r)
{
    req q;
    if (!c->light) {
        req_begin(&q, "irradiate", 5);
        req_str(&q, "shape", "disc");
        req_num(&q, "x", x), req_num(&q, "y", y), req_num(&q, "r", r);
        req_num(&q, "weight", o->weight);
        return call_simple(c, &q, &c->light);
    }
    req_begin(&q, "move", 3);
    req_int(&q, "stimulus", c->light), req_num(&q, "x", x), req_num(&q, "y", y);
    if (!call_simple(c, &q, NULL))
        return false;
    req_begin(&q, "change", 2);
    req_int(&q, "stimulus", c->light), req_num(&q, "r", r);
    return call_simple(c, &q, NULL);
}

static bool place_attract(controller *c, const options *o, double x, double y)
{
    req q;
    if (!c->attract) {
        req_begin(&q, "attract", 3);
        req_num(&q, "x", x), req_num(&q, "y", y), req_num(&q, "value", o->value);
        return call_simple(c, &q, &c->attract);
    }
    req_begin(&q, "move", 3);
    req_int(&q, "stimulus", c->attract), req_num(&q, "x", x), req_num(&q, "y", y);
    return call_simple(c, &q, NULL);
}

static double clampd(double v, double lo, double hi)
{
    return v < lo ? lo : (v > hi ? hi : v);
}

/* control: one update from the blobs. Returns 1 when the last goal is reached, 0 to go
 * on, -1 on a daemon error. */
static int control(controller *c, const options *o, const blob *bs, int n, int w, int h)
{
    blob b;
    if (!pick(c, bs, n, &b))
        return 0;
    double dx = o->gx[c->goal] - b.cx, dy = o->gy[c->goal] - b.cy, d = hypot(dx, dy);
    if (d < c->best)
        c->best = d;
    if (!o->quiet)
        printf("step %ld blob %u at %.1f %.1f: %.1f cells to goal %d (%.0f, %.0f)\n", c->steps,
               b.id, b.cx, b.cy, d, c->goal + 1, o->gx[c->goal], o->gy[c->goal]);
    if (d <= o->tolerance) {
        if (c->goal + 1 == o->ngoals)
            return 1;
        c->goal++;
        c->best = INFINITY;
        return control(c, o, bs, n, w, h);
    }
    double ux = dx / d, uy = dy / d, r = sqrt(b.area / M_PI);
    if (o->how & PUSH) {
        double lx = clampd(b.cx - ux * r * o->light_offset, 0, w - 1);
        double ly = clampd(b.cy - uy * r * o->light_offset, 0, h - 1);
        if (!place_light(c, o, lx, ly, fmax(2.0, r * o->light_size)))
            return -1;
    }
    if (o->how & PULL) {
        double ax = clampd(b.cx + ux * (r + o->lead), 0, w - 1);
        double ay = clampd(b.cy + uy * (r + o->lead), 0, h - 1);
        if (!place_attract(c, o, ax, ay))
            return -1;
    }
    return 0;
}

/* ---- the two loops ------------------------------------------------------------------- */

static int read_blobs(const msgpack_object *reply, blob *out, int cap)
{
    const msgpack_object *arr = proto_field(reply, "blobs");
    int n = 0;
    if (!arr || arr->type != MSGPACK_OBJECT_ARRAY)
        return 0;
    for (uint32_t i = 0; i < arr->via.array.size && n < cap; i++) {
        const msgpack_object *m = &arr->via.array.ptr[i], *v;
        double x;
        blob b = {0, 0, 0, 0, 0};
        if ((v = proto_field(m, "id")) && proto_obj_num(v, &x))
            b.id = (uint32_t)x;
        if ((v = proto_field(m, "cx")) && proto_obj_num(v, &x))
            b.cx = x;
        if ((v = proto_field(m, "cy")) && proto_obj_num(v, &x))
            b.cy = x;
        if ((v = proto_field(m, "area")) && proto_obj_num(v, &x))
            b.area = x;
        if ((v = proto_field(m, "count")) && proto_obj_num(v, &x))
            b.count = (int)x;
        out[n++] = b;
    }
    return n;
}

/* explain_silence says why the daemon did not answer: libzmq gives a refused CURVE
 * client nothing but a failed handshake, which only the socket's monitor reports. */
static void explain_silence(controller *c, const options *o, const char *why)
{
    const char *refusal = keys_refusal(c->mon, o->server_key != NULL);
    if (refusal)
        fprintf(stderr, "physarum-steer: %s %s\n", o->endpoint, refusal);
    else
        fprintf(stderr, "physarum-steer: %s (endpoint: is physarumd running?)\n", why);
}

static bool lattice_size(controller *c, const options *o, int *w, int *h)
{
    req q;
    req_begin(&q, "status", 0);
    msgpack_unpacked u;
    msgpack_unpacked_init(&u);
    const char *why;
    bool ok = call(c, &q, &u, &why);
    double x;
    if (ok) {
        const msgpack_object *v;
        *w = (v = proto_field(&u.data, "width")) && proto_obj_num(v, &x) ? (int)x : 0;
        *h = (v = proto_field(&u.data, "height")) && proto_obj_num(v, &x) ? (int)x : 0;
    } else {
        explain_silence(c, o, why);
    }
    msgpack_unpacked_destroy(&u);
    return ok && *w > 0;
}

static int run_lockstep(controller *c, const options *o, int w, int h)
{
    req q;
    req_begin(&q, "lockstep", 0);
    if (!call_simple(c, &q, NULL))
        return 3;
    blob bs[256];
    while (c->steps < o->max_steps) {
        req_begin(&q, "step", 1);
        req_int(&q, "n", o->every);
        msgpack_unpacked u;
        msgpack_unpacked_init(&u);
        const char *why;
        if (!call(c, &q, &u, &why)) {
            fprintf(stderr, "physarum-steer: step: %s\n", why);
            msgpack_unpacked_destroy(&u);
            return 3;
        }
        c->steps += o->every;
        int n = read_blobs(&u.data, bs, 256);
        msgpack_unpacked_destroy(&u);
        int r = control(c, o, bs, n, w, h);
        if (r)
            return r > 0 ? 0 : 3;
    }
    return 1;
}

typedef struct {
    controller *c;
    const options *o;
    int w, h, result;
    long last_step;
} live;

static void on_blobs(const lcm_recv_buf_t *rb, const char *ch, const physarum_blobs_t *m, void *u)
{
    (void)rb, (void)ch;
    live *l = u;
    blob bs[256];
    int n = 0;
    for (int i = 0; i < m->nblobs && n < 256; i++)
        bs[n++] = (blob){(uint32_t)m->blobs[i].id, m->blobs[i].cx, m->blobs[i].cy, m->blobs[i].area,
                         m->blobs[i].count};
    if (l->last_step < 0)
        l->last_step = m->step;
    l->c->steps = m->step - l->last_step;
    if (!l->result)
        l->result = control(l->c, l->o, bs, n, l->w, l->h);
}

static volatile sig_atomic_t interrupted;

static void on_int(int sig)
{
    (void)sig;
    interrupted = 1;
}

static int run_live(controller *c, const options *o, int w, int h)
{
    lcm_t *lcm = lcm_create(o->lcm_url);
    if (!lcm) {
        fprintf(stderr,
                "physarum-steer: LCM could not start on %s (run through "
                "clients/physarum-netns, or use --lockstep)\n",
                o->lcm_url);
        return 3;
    }
    char ch[80];
    snprintf(ch, sizeof ch, "%sBLOBS", o->prefix);
    live l = {c, o, w, h, 0, -1};
    physarum_blobs_t_subscription_t *sub = physarum_blobs_t_subscribe(lcm, ch, on_blobs, &l);
    struct timespec t0, t;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    while (!l.result && !interrupted) {
        clock_gettime(CLOCK_MONOTONIC, &t);
        double el = (t.tv_sec - t0.tv_sec) + (t.tv_nsec - t0.tv_nsec) * 1e-9;
        if (el > o->timeout || c->steps > o->max_steps)
            break;
        lcm_handle_timeout(lcm, 200);
    }
    physarum_blobs_t_unsubscribe(lcm, sub); /* the generated wrapper is ours to free */
    lcm_destroy(lcm);
    return l.result > 0 ? 0 : l.result < 0 ? 3 : 1;
}

/* ---- flags --------------------------------------------------------------------------- */

static void usage(FILE *f)
{
    fprintf(f, "usage: physarum-steer (--goal X,Y | --waypoints X1,Y1:X2,Y2:...) [options]\n"
               "  --strategy push|pull|both   light at the rear, attractant ahead, or both (push)\n"
               "  --tolerance T      cells from the goal that count as arrived (8)\n"
               "  --lockstep         step the daemon itself (deterministic); else follow LCM\n"
               "  --every K          lockstep: steps between control updates (20)\n"
               "  --max-steps N      step budget (200000)\n"
               "  --timeout S        free-running: time budget in seconds (600)\n"
               "  --blob ID          the blob to drive (default: the largest)\n"
               "  --weight W         light weight, (0, 1) (0.3)\n"
               "  --light-offset G   light centre behind the centroid, in blob radii (1.0)\n"
               "  --light-size G     light radius, in blob radii (1.0)\n"
               "  --lead L           attractant this many cells ahead of the edge (6)\n"
               "  --value V          attractant projection (10)\n"
               "  --endpoint E --lcm-url U --prefix P   where the daemon is\n"
               "  --server-key K --key F   CURVE: the daemon's public key (Z85 or .pub file)\n"
               "                           and this client's secret key file\n"
               "  --quiet            only the summary\n");
}

static int parse_points(const char *s, options *o)
{
    o->ngoals = 0;
    while (*s && o->ngoals < MAX_WAYPOINTS) {
        char *end;
        double x = strtod(s, &end);
        if (end == s || *end != ',')
            return -1;
        s = end + 1;
        double y = strtod(s, &end);
        if (end == s || !isfinite(x) || !isfinite(y))
            return -1;
        o->gx[o->ngoals] = x, o->gy[o->ngoals] = y, o->ngoals++;
        s = end;
        if (*s == ':')
            s++;
        else if (*s)
            return -1;
    }
    return o->ngoals ? 0 : -1;
}

static int parse_num(const char *flag, const char *v, double lo, double hi, double *out)
{
    char *end;
    double x = v ? strtod(v, &end) : NAN;
    if (!v || *end || !(x >= lo && x <= hi)) {
        fprintf(stderr, "physarum-steer: %s needs a number in [%g, %g]\n", flag, lo, hi);
        return -1;
    }
    *out = x;
    return 0;
}

static int parse(int argc, char **argv, options *o)
{
    *o = (options){"tcp://127.0.0.1:7700",
                   "udpm://239.255.76.67:7667?ttl=0",
                   "PHYSARUM_",
                   NULL,
                   NULL,
                   {0},
                   {0},
                   0,
                   PUSH,
                   8,
                   0.3,
                   1.0,
                   1.0,
                   6,
                   10,
                   20,
                   200000,
                   600,
                   0,
                   false,
                   false};
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        double x;
        if (!strcmp(a, "--help")) {
            usage(stdout);
            exit(0);
        } else if (!strcmp(a, "--lockstep")) {
            o->lockstep = true;
        } else if (!strcmp(a, "--quiet")) {
            o->quiet = true;
        } else if (!v) {
            fprintf(stderr, "physarum-steer: %s needs a value (see --help)\n", a);
            return -1;
        } else if (!strcmp(a, "--goal") || !strcmp(a, "--waypoints")) {
            if (parse_points(v, o)) {
                fprintf(stderr, "physarum-steer: %s needs X,Y points separated by ':'\n", a);
                return -1;
            }
            i++;
        } else if (!strcmp(a, "--strategy")) {
            o->how = !strcmp(v, "push")   ? PUSH
                     : !strcmp(v, "pull") ? PULL
                     : !strcmp(v, "both") ? BOTH
                                          : 0;
            if (!o->how) {
                fprintf(stderr, "physarum-steer: --strategy is push, pull or both\n");
                return -1;
            }
            i++;
        } else if (!strcmp(a, "--server-key") || !strcmp(a, "--key")) {
            *(a[2] == 's' ? &o->server_key : &o->key) = v;
            i++;
        } else if (!strcmp(a, "--endpoint") || !strcmp(a, "--lcm-url") || !strcmp(a, "--prefix")) {
            *(a[2] == 'e' ? &o->endpoint : a[2] == 'l' ? &o->lcm_url : &o->prefix) = v;
            i++;
        } else {
            struct {
                const char *flag;
                double lo, hi, *out;
            } nums[] = {{"--tolerance", 0.5, 1e5, &o->tolerance},
                        {"--weight", 0.001, 0.999, &o->weight},
                        {"--light-offset", 0, 10, &o->light_offset},
                        {"--light-size", 0.1, 10, &o->light_size},
                        {"--lead", 0, 1000, &o->lead},
                        {"--value", 0, 1e6, &o->value},
                        {"--timeout", 0.1, 1e6, &o->timeout}};
            bool done = false;
            for (size_t k = 0; k < sizeof nums / sizeof nums[0] && !done; k++)
                if (!strcmp(a, nums[k].flag)) {
                    if (parse_num(a, v, nums[k].lo, nums[k].hi, nums[k].out))
                        return -1;
                    done = true;
                }
            struct {
                const char *flag;
                double lo, hi;
                long *out;
            } ints[] = {{"--every", 1, 100000, &o->every},
                        {"--max-steps", 1, 1e12, &o->max_steps},
                        {"--blob", 0, 4e9, &o->blob}};
            for (size_t k = 0; k < sizeof ints / sizeof ints[0] && !done; k++)
                if (!strcmp(a, ints[k].flag)) {
                    if (parse_num(a, v, ints[k].lo, ints[k].hi, &x) || x != floor(x))
                        return -1;
                    *ints[k].out = (long)x;
                    done = true;
                }
            if (!done) {
                fprintf(stderr, "physarum-steer: unknown option '%s' (see --help)\n", a);
                return -1;
            }
            i++;
        }
    }
    if (!o->server_key != !o->key) {
        fprintf(stderr, "physarum-steer: CURVE needs both --server-key and --key\n");
        return -1;
    }
    if (!o->ngoals) {
        fprintf(stderr, "physarum-steer: give --goal X,Y or --waypoints X1,Y1:X2,Y2:...\n");
        return -1;
    }
    return 0;
}

int main(int argc, char **argv)
{
    options o;
    if (parse(argc, argv, &o))
        return 2;
    /* The first reply shows whether a daemon is there at all: wait briefly for it. */
    controller c = {
        .ctx = zmq_ctx_new(), .blob = (uint32_t)o.blob, .best = INFINITY, .reply_ms = 5000};
    zmq_msg_init(&c.reply);
    c.sock = zmq_socket(c.ctx, ZMQ_DEALER);
    int linger = 0;
    zmq_setsockopt(c.sock, ZMQ_LINGER, &linger, sizeof linger);
    zmq_setsockopt(c.sock, ZMQ_ROUTING_ID, "steer", 5);
    signal(SIGINT, on_int);
    int w, h, rc;
    ph_msg m;
    if (o.server_key && keys_client(c.sock, o.server_key, o.key, &m)) {
        fprintf(stderr, "physarum-steer: %s\n", m.text);
        rc = 2;
    } else if (!(c.mon = keys_monitor(c.ctx, c.sock))) {
        fprintf(stderr, "physarum-steer: cannot monitor the handshake\n");
        rc = 2;
    } else if (zmq_connect(c.sock, o.endpoint) != 0) {
        fprintf(stderr, "physarum-steer: bad endpoint '%s'\n", o.endpoint);
        rc = 2;
    } else if (!lattice_size(&c, &o, &w, &h)) {
        rc = 3;
    } else {
        c.reply_ms = 120000; /* a step request may take a while */
        rc = o.lockstep ? run_lockstep(&c, &o, w, h) : run_live(&c, &o, w, h);
    }
    printf("{\"result\":\"%s\",\"goal\":%d,\"goals\":%d,\"steps\":%ld,\"blob\":%u,"
           "\"closest\":%.2f}\n",
           rc == 0   ? "arrived"
           : rc == 1 ? "timeout"
                     : "error",
           c.goal + 1, o.ngoals, c.steps, c.blob, isfinite(c.best) ? c.best : -1.0);
    zmq_msg_close(&c.reply);
    if (c.mon)
        zmq_close(c.mon);
    zmq_close(c.sock);
    zmq_ctx_term(c.ctx);
    return rc;
}
