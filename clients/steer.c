/* steer.c - physarum-steer: the closed-loop controller. It drives one blob to a goal, or
 * along waypoints, only by stimuli: light at its rear (push), an attractant ahead of it
 * (pull), or both, moving its stimuli as the blob moves instead of piling up new ones.
 *
 * Lockstep (--lockstep): it puts the daemon in lockstep and steps it itself, reading the
 * descriptors from each step reply, so a run is deterministic. Free-running: it reads the
 * descriptors from LCM and updates its stimuli on each BLOBS message. Anyone on the
 * multicast group can publish there, so descriptors that are not finite, off the lattice
 * or inconsistent are ignored, and neither an arrival nor a spent step budget is believed
 * until the daemon confirms it over the command channel (msgs/PROTOCOL.md "Trust").
 *
 * Exit status: 0 the blob's centroid came within --tolerance of the last goal; 1 the
 * step or time budget ran out (a summary says how close it got); 2 bad usage (also a goal
 * off the lattice, or a --blob that does not exist); 3 the
 * daemon did not answer (or refused the CURVE handshake: stderr says which).
 */
#include "phc.h"

#include "physarum_blobs_t.h"

#include <math.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#define MAX_WAYPOINTS 64
#define MAX_BLOBS 256
#define CONFIRM_GAP_S 0.2 /* at most five confirmations a second, whatever LCM claims */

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
    phc_link *link;
    uint32_t light, attract; /* our stimuli, 0 = not yet placed */
    uint32_t blob;
    int goal;
    int w, h;         /* the lattice, from the daemon's status */
    long steps;       /* since start_step */
    long start_step;  /* the daemon's step when we began */
    double best;      /* closest confirmed approach to the current goal */
    long reply_ms;    /* how long to wait for a reply */
    bool trusted;     /* descriptors come over the command channel (lockstep) */
    double confirmed; /* when we last asked the daemon to confirm, s */
    long ignored;     /* LCM messages ignored as implausible */
    long unconfirmed; /* arrivals LCM claimed that the daemon did not confirm */
    double t0;        /* when we began, s (monotonic) */
} controller;

/* ---- requests ------------------------------------------------------------------------ */

static double now_s(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec + t.tv_nsec * 1e-9;
}

/* call sends r (and frees it) and returns the daemon's reply when it says ok; NULL with
 * why otherwise. */
static phc_reply *call(controller *c, phc_req *r, ph_msg *why)
{
    phc_reply *reply = NULL;
    if (!r)
        snprintf(why->text, sizeof why->text, "no memory");
    else if (phc_call(c->link, r, c->reply_ms, &reply, why) == PH_OK && !phc_reply_ok(reply, why))
        phc_reply_free(reply), reply = NULL;
    phc_req_free(r);
    return reply;
}

static bool call_simple(controller *c, phc_req *r, uint32_t *id_out)
{
    ph_msg why;
    phc_reply *reply = call(c, r, &why);
    double id;
    if (reply && id_out)
        *id_out = phc_num(phc_reply_map(reply), "stimulus", &id) ? (uint32_t)id : 0;
    if (!reply)
        fprintf(stderr, "physarum-steer: %s\n", why.text);
    phc_reply_free(reply);
    return reply != NULL;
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
    phc_req *q;
    if (!c->light) {
        q = phc_req_new("irradiate");
        phc_req_str(q, "shape", "disc");
        phc_req_num(q, "x", x), phc_req_num(q, "y", y), phc_req_num(q, "r", r);
        phc_req_num(q, "weight", o->weight);
        return call_simple(c, q, &c->light);
    }
    q = phc_req_new("move");
    phc_req_int(q, "stimulus", c->light), phc_req_num(q, "x", x), phc_req_num(q, "y", y);
    if (!call_simple(c, q, NULL))
        return false;
    q = phc_req_new("change");
    phc_req_int(q, "stimulus", c->light), phc_req_num(q, "r", r);
    return call_simple(c, q, NULL);
}

static bool place_attract(controller *c, const options *o, double x, double y)
{
    phc_req *q;
    if (!c->attract) {
        q = phc_req_new("attract");
        phc_req_num(q, "x", x), phc_req_num(q, "y", y), phc_req_num(q, "value", o->value);
        return call_simple(c, q, &c->attract);
    }
    q = phc_req_new("move");
    phc_req_int(q, "stimulus", c->attract), phc_req_num(q, "x", x), phc_req_num(q, "y", y);
    return call_simple(c, q, NULL);
}

static double clampd(double v, double lo, double hi)
{
    return v < lo ? lo : (v > hi ? hi : v);
}

static int read_blobs(const msgpack_object *reply, blob *out, int cap)
{
    const msgpack_object *arr = phc_field(reply, "blobs");
    int n = 0;
    if (!arr || arr->type != MSGPACK_OBJECT_ARRAY)
        return 0;
    for (uint32_t i = 0; i < arr->via.array.size && n < cap; i++) {
        const msgpack_object *m = &arr->via.array.ptr[i];
        double id = 0, count = 0;
        blob b = {0, 0, 0, 0, 0};
        phc_num(m, "id", &id), phc_num(m, "cx", &b.cx), phc_num(m, "cy", &b.cy);
        phc_num(m, "area", &b.area), phc_num(m, "count", &count);
        b.id = (uint32_t)fmax(0, fmin(id, 4e9)), b.count = (int)fmax(0, fmin(count, 2e9));
        out[n++] = b;
    }
    return n;
}

/* confirm asks the daemon where the followed blob is: 1 when it is within tolerance of
 * the current goal, 0 when not (or asked too recently), -1 when the daemon fails us. */
static int confirm(controller *c, const options *o)
{
    if (c->trusted)
        return 1;
    if (now_s() - c->confirmed < CONFIRM_GAP_S)
        return 0;
    c->confirmed = now_s();
    ph_msg why;
    phc_reply *reply = call(c, phc_req_new("blobs"), &why);
    if (!reply) {
        fprintf(stderr, "physarum-steer: blobs: %s\n", why.text);
        return -1;
    }
    blob bs[MAX_BLOBS], b;
    int n = read_blobs(phc_reply_map(reply), bs, MAX_BLOBS);
    phc_reply_free(reply);
    if (!pick(c, bs, n, &b))
        return 0;
    double d = hypot(o->gx[c->goal] - b.cx, o->gy[c->goal] - b.cy);
    c->best = fmin(c->best, d);
    c->unconfirmed += d > o->tolerance;
    return d <= o->tolerance;
}

/* control: one update from the blobs. Returns 1 when the last goal is reached, 0 to go
 * on, -1 on a daemon error. */
static int control(controller *c, const options *o, const blob *bs, int n)
{
    blob b;
    if (!pick(c, bs, n, &b))
        return 0;
    double dx = o->gx[c->goal] - b.cx, dy = o->gy[c->goal] - b.cy, d = hypot(dx, dy);
    if (!o->quiet)
        printf("%.1f s step %ld blob %u at %.1f %.1f: %.1f cells to goal %d (%.0f, %.0f)\n",
               now_s() - c->t0, c->steps, b.id, b.cx, b.cy, d, c->goal + 1, o->gx[c->goal],
               o->gy[c->goal]);
    if (d <= o->tolerance) {
        int sure = confirm(c, o);
        if (sure <= 0)
            return sure; /* a claimed arrival the daemon denies: nothing to steer by */
        c->best = fmin(c->best, d);
        if (!o->quiet)
            printf("%.1f s step %ld: %s %d of %d (%.0f, %.0f) reached\n", now_s() - c->t0,
                   c->steps, o->ngoals > 1 ? "waypoint" : "goal", c->goal + 1, o->ngoals,
                   o->gx[c->goal], o->gy[c->goal]);
        if (c->goal + 1 == o->ngoals)
            return 1;
        c->goal++;
        c->best = INFINITY;
        return control(c, o, bs, n);
    }
    c->best = fmin(c->best, d);
    double ux = dx / d, uy = dy / d, r = sqrt(b.area / M_PI);
    if (o->how & PUSH) {
        double lx = clampd(b.cx - ux * r * o->light_offset, 0, c->w - 1);
        double ly = clampd(b.cy - uy * r * o->light_offset, 0, c->h - 1);
        if (!place_light(c, o, lx, ly, fmax(2.0, r * o->light_size)))
            return -1;
    }
    if (o->how & PULL) {
        double ax = clampd(b.cx + ux * (r + o->lead), 0, c->w - 1);
        double ay = clampd(b.cy + uy * (r + o->lead), 0, c->h - 1);
        if (!place_attract(c, o, ax, ay))
            return -1;
    }
    return 0;
}

/* ---- the two loops ------------------------------------------------------------------- */

/* status asks the daemon for its lattice and step: the first call, which shows whether
 * a daemon is there at all. */
static bool status(controller *c, int *w, int *h, long *step)
{
    ph_msg why;
    phc_reply *reply = call(c, phc_req_new("status"), &why);
    double x = 0, y = 0, s = 0;
    if (reply) {
        const msgpack_object *map = phc_reply_map(reply);
        phc_num(map, "width", &x), phc_num(map, "height", &y), phc_num(map, "step", &s);
        *w = (int)fmin(x, PHC_LATTICE_MAX), *h = (int)fmin(y, PHC_LATTICE_MAX);
        *step = (long)fmin(fmax(s, 0), 9e18);
    } else {
        fprintf(stderr, "physarum-steer: %s\n", why.text);
    }
    phc_reply_free(reply);
    return reply && x >= 1 && y >= 1;
}

/* goals_on_lattice refuses, before anything moves, a goal the blob can never reach
 * because it is off the daemon's lattice. */
static bool goals_on_lattice(const controller *c, const options *o)
{
    for (int k = 0; k < o->ngoals; k++)
        if (!(o->gx[k] >= 0 && o->gx[k] <= c->w - 1 && o->gy[k] >= 0 && o->gy[k] <= c->h - 1)) {
            fprintf(stderr,
                    "physarum-steer: %s %d (%g, %g) is off the daemon's %d x %d lattice "
                    "(x in [0, %d], y in [0, %d])\n",
                    o->ngoals > 1 ? "waypoint" : "goal", k + 1, o->gx[k], o->gy[k], c->w, c->h,
                    c->w - 1, c->h - 1);
            return false;
        }
    return true;
}

/* blob_exists: --blob ID names a blob the daemon has now (else it is a mistake, not a
 * request to drive the largest). 1 yes, 0 no, -1 the daemon failed us. */
static int blob_exists(controller *c)
{
    ph_msg why;
    phc_reply *reply = call(c, phc_req_new("blobs"), &why);
    if (!reply) {
        fprintf(stderr, "physarum-steer: blobs: %s\n", why.text);
        return -1;
    }
    blob bs[MAX_BLOBS];
    int n = read_blobs(phc_reply_map(reply), bs, MAX_BLOBS), found = 0;
    phc_reply_free(reply);
    for (int i = 0; i < n; i++)
        found |= bs[i].id == c->blob;
    if (!found) {
        fprintf(stderr, "physarum-steer: there is no blob %u (%d blob%s now:", c->blob, n,
                n == 1 ? "" : "s");
        for (int i = 0; i < n && i < 10; i++)
            fprintf(stderr, " %u", bs[i].id);
        fprintf(stderr, "; see physarum-ctl blobs)\n");
    }
    return found;
}

/* preflight checks the request against the daemon's world: 0 go, 2 bad usage, 3 the
 * daemon failed us. */
static int preflight(controller *c, const options *o)
{
    if (!goals_on_lattice(c, o))
        return 2;
    int found = c->blob ? blob_exists(c) : 1;
    return found < 0 ? 3 : found ? 0 : 2;
}

static int run_lockstep(controller *c, const options *o)
{
    if (!call_simple(c, phc_req_new("lockstep"), NULL))
        return 3;
    c->trusted = true;
    blob bs[MAX_BLOBS];
    while (c->steps < o->max_steps) {
        phc_req *q = phc_req_new("step");
        phc_req_int(q, "n", o->every);
        ph_msg why;
        phc_reply *reply = call(c, q, &why);
        if (!reply) {
            fprintf(stderr, "physarum-steer: step: %s\n", why.text);
            return 3;
        }
        c->steps += o->every;
        int n = read_blobs(phc_reply_map(reply), bs, MAX_BLOBS);
        phc_reply_free(reply);
        int r = control(c, o, bs, n);
        if (r)
            return r > 0 ? 0 : 3;
    }
    return 1;
}

typedef struct {
    controller *c;
    const options *o;
    int result;
} live;

/* plausible: a descriptor the daemon could have sent for this lattice. */
static bool plausible(const physarum_blob_t *b, const controller *c)
{
    return b->cx >= -0.5 && b->cx <= c->w - 0.5 && b->cy >= -0.5 && b->cy <= c->h - 0.5 &&
           b->area <= (int64_t)c->w * c->h && b->x0 <= b->x1 && b->y0 <= b->y1 && b->x0 >= 0 &&
           b->y0 >= 0 && b->x1 < c->w && b->y1 < c->h;
}

static void on_blobs(const char *ch, const void *msg, void *u)
{
    const physarum_blobs_t *m = msg; /* finite, counts adding up: phc_lcm_decode checked */
    live *l = u;
    blob bs[MAX_BLOBS];
    int n = 0;
    for (int i = 0; i < m->nblobs && n < MAX_BLOBS; i++) {
        const physarum_blob_t *b = &m->blobs[i];
        if (!plausible(b, l->c)) {
            l->c->ignored++; /* one impossible descriptor: the whole message is not the daemon's */
            return;
        }
        bs[n++] = (blob){(uint32_t)b->id, b->cx, b->cy, b->area, b->count};
    }
    long long since;
    if (__builtin_sub_overflow(m->step, (long long)l->c->start_step, &since)) {
        l->c->ignored++; /* a step no daemon reaches */
        return;
    }
    l->c->steps = (long)since;
    if (!l->result)
        l->result = control(l->c, l->o, bs, n);
}

/* budget_spent: LCM says the step budget is spent; the daemon's own step decides. */
static bool budget_spent(controller *c, const options *o)
{
    if (now_s() - c->confirmed < CONFIRM_GAP_S)
        return false;
    c->confirmed = now_s();
    long step;
    int w, h;
    bool ok = status(c, &w, &h, &step);
    if (ok)
        c->steps = step - c->start_step;
    return !ok || c->steps > o->max_steps;
}

static volatile sig_atomic_t interrupted;

static void on_int(int sig)
{
    (void)sig;
    interrupted = 1;
}

static int run_live(controller *c, const options *o)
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
    live l = {c, o, 0};
    phc_sub *sub = phc_subscribe(lcm, ch, PHC_BLOBS, on_blobs, &l);
    double t0 = now_s();
    while (sub && !l.result && !interrupted && now_s() - t0 <= o->timeout) {
        if (c->steps > o->max_steps && budget_spent(c, o))
            break;
        lcm_handle_timeout(lcm, 200);
    }
    c->ignored += phc_sub_dropped(sub);
    phc_unsubscribe(lcm, sub);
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
    controller c = {.blob = (uint32_t)o.blob, .best = INFINITY, .reply_ms = 5000, .t0 = now_s()};
    signal(SIGINT, on_int);
    phc_link_opts lo = {o.endpoint, "steer", o.server_key, o.key};
    ph_msg m;
    int rc;
    if (!(c.link = phc_link_open(&lo, &m))) {
        fprintf(stderr, "physarum-steer: %s\n", m.text);
        rc = 2;
    } else if (!status(&c, &c.w, &c.h, &c.start_step)) {
        rc = 3;
    } else if ((rc = preflight(&c, &o)) != 0) {
        /* refused before anything was placed */
    } else {
        c.reply_ms = 120000; /* a step request may take a while */
        rc = o.lockstep ? run_lockstep(&c, &o) : run_live(&c, &o);
    }
    printf("{\"result\":\"%s\",\"goal\":%d,\"goals\":%d,\"steps\":%ld,\"blob\":%u,"
           "\"closest\":%.2f,\"ignored\":%ld,\"unconfirmed\":%ld,\"seconds\":%.1f}\n",
           rc == 0   ? "arrived"
           : rc == 1 ? "timeout"
           : rc == 2 ? "bad_usage"
                     : "error",
           c.goal + 1, o.ngoals, c.steps, c.blob, isfinite(c.best) ? c.best : -1.0, c.ignored,
           c.unconfirmed, now_s() - c.t0);
    phc_link_close(c.link);
    return rc;
}
