/* steer.c - physarum-steer: the closed-loop controller. It drives one blob to a goal, or
 * along waypoints, only by stimuli: light at its rear (push), an attractant ahead of it
 * (pull), or both, moving its stimuli as the blob moves instead of piling up new ones.
 *
 * Three ways to run. Lockstep (--lockstep): it puts the daemon in lockstep and steps it
 * itself, reading the descriptors from each step reply, so a run is deterministic; for
 * a world of its own. Barrier (--barrier): it joins the daemon's lockstep barrier and
 * steps with the other members, its stimulus commands riding in its barrier_step
 * requests, so several controllers share a deterministic world (msgs/PROTOCOL.md
 * "The barrier"). Free-running: it reads the descriptors from LCM and updates its stimuli
 * on each BLOBS message. Anyone on the multicast group can publish there, so
 * descriptors that are not finite, off the lattice or inconsistent are ignored, and
 * neither an arrival, a lost blob nor a spent step budget is believed until the daemon
 * confirms it over the command channel (msgs/PROTOCOL.md "Trust").
 *
 * Several controllers share a world: each has a name of its own (--name, by default
 * steer-HOST-PID), follows its own blob through splits and fusions by the lineage the
 * descriptors carry, can keep clear of the other blobs (--avoid), and removes its
 * stimuli when it ends (--cleanup, the default), also on SIGINT and SIGTERM.
 *
 * Exit status: 0 the blob's centroid came within --tolerance of the last goal; 1 the
 * step or time budget ran out (a summary says how close it got); 2 bad usage (also a goal
 * off the lattice, or a --blob that does not exist); 3 the daemon did not answer (or
 * refused the CURVE handshake: stderr says which); 4 the blob was lost: it fused into
 * another with --on-fusion stop, or it is gone; 130 or 143 interrupted by SIGINT or
 * SIGTERM.
 */
#include "phc.h"

#include "physarum_blobs_t.h"

#include <math.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#define MAX_WAYPOINTS 64
#define MAX_BLOBS 256
#define CONFIRM_GAP_S 0.2 /* at most five confirmations a second, whatever LCM claims */
#define NAME_MAX_LEN 200  /* a ZeroMQ routing id is at most 255 bytes */

enum { ARRIVED = 0, BUDGET = 1, USAGE = 2, DAEMON = 3, LOST = 4 };

typedef enum { PUSH = 1, PULL = 2, BOTH = 3 } strategy;
typedef enum { FOLLOW, STOP } on_fusion;

typedef struct {
    const char *endpoint, *lcm_url, *prefix, *name;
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
    double margin;       /* --avoid: the gap to keep to other blobs, cells */
    long every;          /* lockstep and barrier: steps between control updates */
    long max_steps;
    long quorum;    /* barrier: members to wait for before the first round */
    double timeout; /* seconds, free-running */
    long blob;      /* id to follow; 0 = the largest */
    on_fusion fusion;
    bool lockstep, barrier, quiet, cleanup, avoid;
} options;

/* A descriptor, with the lineage that says where a followed blob went. */
typedef struct {
    uint32_t id, parent;
    double cx, cy, area;
    int count;
    uint32_t absorbed[8];
    int nabsorbed;
} blob;

/* What the controller wants its stimuli to be at the next update. */
typedef struct {
    bool light, attract, shield;
    double lx, ly, lr; /* light: centre and radius */
    double ax, ay;     /* attractant: centre */
    double sx, sy, sr; /* --avoid: a light in the gap to the nearest blob (off the lattice
                          when none is near) */
} want;

typedef struct {
    phc_link *link;
    char name[NAME_MAX_LEN + 1];
    uint32_t light, attract, shield; /* our stimuli, 0 = not yet placed */
    uint32_t blob;
    uint32_t last_child; /* the highest id seen split off our blob (reported once) */
    int goal;
    int w, h;         /* the lattice, from the daemon's status */
    long steps;       /* since start_step */
    long start_step;  /* the daemon's step when we began */
    double best;      /* closest confirmed approach to the current goal */
    long reply_ms;    /* how long to wait for a reply */
    bool trusted;     /* descriptors come over the command channel (lockstep, barrier) */
    double confirmed; /* when we last asked the daemon to confirm, s */
    long ignored;     /* LCM messages ignored as implausible */
    long unconfirmed; /* arrivals LCM claimed that the daemon did not confirm */
    int lineage;      /* splits and fusions of the followed blob seen */
    double t0;        /* when we began, s (monotonic) */
    want next;        /* barrier: the commands of the next barrier_step */
} controller;

static volatile sig_atomic_t interrupted; /* the signal's number */

static void on_signal(int sig)
{
    interrupted = sig;
}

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
    if (!reply && !interrupted)
        fprintf(stderr, "physarum-steer: %s\n", why.text);
    phc_reply_free(reply);
    return reply != NULL;
}

/* ---- descriptors --------------------------------------------------------------------- */

static uint32_t clamp_id(double v)
{
    return (uint32_t)fmax(0, fmin(v, 4e9));
}

static void read_lineage(const msgpack_object *m, blob *b)
{
    const msgpack_object *abs = phc_field(m, "absorbed");
    double v = 0;
    phc_num(m, "parent", &v);
    b->parent = clamp_id(v);
    b->nabsorbed = 0;
    for (uint32_t i = 0;
         abs && abs->type == MSGPACK_OBJECT_ARRAY && i < abs->via.array.size && b->nabsorbed < 8;
         i++)
        if (phc_obj_num(&abs->via.array.ptr[i], &v))
            b->absorbed[b->nabsorbed++] = clamp_id(v);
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
        blob b;
        memset(&b, 0, sizeof b);
        phc_num(m, "id", &id), phc_num(m, "cx", &b.cx), phc_num(m, "cy", &b.cy);
        phc_num(m, "area", &b.area), phc_num(m, "count", &count);
        b.id = clamp_id(id), b.count = (int)fmax(0, fmin(count, 2e9));
        read_lineage(m, &b);
        out[n++] = b;
    }
    return n;
}

static const blob *find_blob(const blob *b, int n, uint32_t id)
{
    for (int i = 0; i < n; i++)
        if (b[i].id == id)
            return &b[i];
    return NULL;
}

/* ---- following the blob -------------------------------------------------------------- */

typedef enum { FOUND, GONE_BY_FUSION, GONE } whereabouts;

/* trace finds where the followed blob is: itself, the blob it fused into (*into), or
 * the largest part it split into (*into, FOUND with *split) when its id went with none
 * of them; GONE when nothing carries it on. */
static whereabouts trace(const controller *c, const blob *b, int n, const blob **into, bool *split)
{
    *split = false;
    if ((*into = find_blob(b, n, c->blob)))
        return FOUND;
    for (int i = 0; i < n; i++)
        for (int k = 0; k < b[i].nabsorbed; k++)
            if (b[i].absorbed[k] == c->blob) {
                *into = &b[i];
                return GONE_BY_FUSION;
            }
    for (int i = 0; i < n; i++)
        if (b[i].parent == c->blob && (!*into || b[i].count > (*into)->count))
            *into = &b[i];
    *split = *into != NULL;
    return *into ? FOUND : GONE;
}

static void say(const controller *c, const char *fmt, ...) __attribute__((format(printf, 2, 3)));

/* say reports a change of what is followed: on stderr, so that it shows with --quiet. */
static void say(const controller *c, const char *fmt, ...)
{
    va_list ap;
    fprintf(stderr, "physarum-steer: %s: step %ld: ", c->name, c->steps);
    va_start(ap, fmt);
    vfprintf(stderr, fmt, ap);
    va_end(ap);
    fputc('\n', stderr);
}

/* report_splits says which blobs broke away from the followed one since last time: those
 * of a tenth of its particles or more (an oscillating blob sheds small fragments all the
 * time, and they are no news). */
static void report_splits(controller *c, const blob *b, int n, int count)
{
    for (int i = 0; i < n; i++)
        if (b[i].parent == c->blob && b[i].id > c->last_child && b[i].count * 10 >= count) {
            say(c, "blob %u split: blob %u (%d particles) broke away; still following %u", c->blob,
                b[i].id, b[i].count, c->blob);
            c->last_child = b[i].id;
            c->lineage++;
        }
}

/* pick finds the followed blob in b: 1 with *out, 0 when there is nothing to follow in
 * this message, LOST (negative) when it stopped for good. The first time with no --blob
 * it takes the largest. */
static int pick(controller *c, const options *o, const blob *b, int n, blob *out)
{
    if (!c->blob) {
        for (int i = 0; i < n; i++)
            if (!c->blob || b[i].count > find_blob(b, n, c->blob)->count)
                c->blob = b[i].id;
        if (!c->blob)
            return 0;
        if (!o->quiet)
            say(c, "following blob %u, the largest", c->blob);
    }
    if (!c->last_child) /* splits before we began are no news */
        for (int i = 0; i < n; i++)
            c->last_child = b[i].id > c->last_child ? b[i].id : c->last_child;
    const blob *at;
    bool split;
    whereabouts w = trace(c, b, n, &at, &split);
    if (w == GONE) {
        say(c, "blob %u is gone: no blob absorbed it or split from it; stopping", c->blob);
        return -LOST;
    }
    if (w == GONE_BY_FUSION && o->fusion == STOP) {
        say(c, "blob %u fused into blob %u; stopping (--on-fusion stop)", c->blob, at->id);
        return -LOST;
    }
    if (w == GONE_BY_FUSION || split) {
        say(c, "blob %u %s blob %u; now following blob %u", c->blob,
            split ? "split, and its id went with neither part: the largest part is" : "fused into",
            at->id, at->id);
        c->blob = at->id;
        c->lineage++;
    }
    report_splits(c, b, n, at->count);
    *out = *at;
    return 1;
}

/* ---- control ------------------------------------------------------------------------- */

static double clampd(double v, double lo, double hi)
{
    return v < lo ? lo : (v > hi ? hi : v);
}

/* heading is the direction to drive b in, towards (gx, gy). With --avoid, other blobs
 * closer than the margin (edge to edge) push it away and turn it past them, on the side
 * nearer the goal: fusion follows from the blobs' mutual attraction once their trails
 * meet, so they are kept apart before that. *near is the nearest of them (NULL none). */
static void heading(const options *o, const blob *me, const blob *bs, int n, double gx, double gy,
                    double *ux, double *uy, const blob **near)
{
    double nearest = INFINITY;
    *near = NULL;
    double dx = gx - me->cx, dy = gy - me->cy, d = hypot(dx, dy);
    double hx = dx / d, hy = dy / d, r = sqrt(me->area / M_PI);
    *ux = hx, *uy = hy;
    if (!o->avoid)
        return;
    double px = 0, py = 0;
    for (int i = 0; i < n; i++) {
        const blob *b = &bs[i];
        double ox = me->cx - b->cx, oy = me->cy - b->cy, dist = hypot(ox, oy);
        double gap = dist - r - sqrt(b->area / M_PI);
        if (b->id == me->id || dist <= 0 || gap >= o->margin)
            continue;
        if (gap < nearest)
            nearest = gap, *near = b;
        double k = (o->margin - gap) / o->margin; /* 0 at the margin, 1 touching */
        double ax = ox / dist, ay = oy / dist;
        double tx = -ay, ty = ax; /* along the other blob's edge, towards the goal */
        if (tx * hx + ty * hy < 0)
            tx = -tx, ty = -ty;
        px += 2 * k * ax + k * tx, py += 2 * k * ay + k * ty;
    }
    double vx = hx + px, vy = hy + py, v = hypot(vx, vy);
    if (v > 1e-9)
        *ux = vx / v, *uy = vy / v;
}

/* aim works out where the stimuli go for blob b: a light behind it, an attractant ahead;
 * with --avoid a shield: a light in the middle of the gap to the nearest blob within the
 * margin, which dims the other's trail where our particles would sense it (and ours
 * where its particles would), so that the two do not draw each other in. */
static void aim(const controller *c, const options *o, const blob *b, const blob *bs, int n,
                want *w)
{
    double ux, uy, r = sqrt(b->area / M_PI);
    const blob *near;
    heading(o, b, bs, n, o->gx[c->goal], o->gy[c->goal], &ux, &uy, &near);
    w->light = o->how & PUSH, w->attract = o->how & PULL, w->shield = o->avoid;
    w->sx = -c->w, w->sy = -c->h, w->sr = 2; /* parked off the lattice: lights may be */
    if (near) {
        double dx = near->cx - b->cx, dy = near->cy - b->cy, d = hypot(dx, dy);
        double rn = sqrt(near->area / M_PI), gap = fmax(d - r - rn, 0);
        double mid = r + gap / 2; /* from our centroid towards the other's */
        w->sx = b->cx + dx / d * mid, w->sy = b->cy + dy / d * mid;
        w->sr = fmax(3.0, gap / 2 + 2);
    }
    w->lx = clampd(b->cx - ux * r * o->light_offset, 0, c->w - 1);
    w->ly = clampd(b->cy - uy * r * o->light_offset, 0, c->h - 1);
    w->lr = fmax(2.0, r * o->light_size);
    w->ax = clampd(b->cx + ux * (r + o->lead), 0, c->w - 1);
    w->ay = clampd(b->cy + uy * (r + o->lead), 0, c->h - 1);
}

/* place_disc places a light disc into *id, or moves and resizes the one there. */
static bool place_disc(controller *c, uint32_t *id, double x, double y, double r, double weight)
{
    phc_req *q;
    if (!*id) {
        q = phc_req_new("irradiate");
        phc_req_str(q, "shape", "disc");
        phc_req_num(q, "x", x), phc_req_num(q, "y", y), phc_req_num(q, "r", r);
        phc_req_num(q, "weight", weight);
        return call_simple(c, q, id);
    }
    q = phc_req_new("move");
    phc_req_int(q, "stimulus", *id), phc_req_num(q, "x", x), phc_req_num(q, "y", y);
    if (!call_simple(c, q, NULL))
        return false;
    q = phc_req_new("change");
    phc_req_int(q, "stimulus", *id), phc_req_num(q, "r", r);
    return call_simple(c, q, NULL);
}

/* place_now keeps one stimulus of each kind: placed once, then moved. */
static bool place_now(controller *c, const options *o, const want *w)
{
    phc_req *q;
    if (w->light && !place_disc(c, &c->light, w->lx, w->ly, w->lr, o->weight))
        return false;
    if (w->shield && !place_disc(c, &c->shield, w->sx, w->sy, w->sr, o->weight))
        return false;
    if (w->attract && !c->attract) {
        q = phc_req_new("attract");
        phc_req_num(q, "x", w->ax), phc_req_num(q, "y", w->ay), phc_req_num(q, "value", o->value);
        return call_simple(c, q, &c->attract);
    }
    if (w->attract) {
        q = phc_req_new("move");
        phc_req_int(q, "stimulus", c->attract), phc_req_num(q, "x", w->ax);
        phc_req_num(q, "y", w->ay);
        return call_simple(c, q, NULL);
    }
    return true;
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
    blob bs[MAX_BLOBS];
    int n = read_blobs(phc_reply_map(reply), bs, MAX_BLOBS);
    phc_reply_free(reply);
    const blob *b = find_blob(bs, n, c->blob);
    if (!b)
        return 0;
    double d = hypot(o->gx[c->goal] - b->cx, o->gy[c->goal] - b->cy);
    c->best = fmin(c->best, d);
    c->unconfirmed += d > o->tolerance;
    return d <= o->tolerance;
}

/* lineage_holds: telemetry says the followed blob is gone or fused; the daemon's own
 * analysis over the command channel decides (a forged BLOBS must not stop us). 1 it
 * does, 0 it does not, -1 the daemon fails us. */
static int lineage_holds(controller *c, blob *bs, int *n)
{
    if (c->trusted)
        return 1;
    ph_msg why;
    phc_reply *reply = call(c, phc_req_new("blobs"), &why);
    if (!reply) {
        fprintf(stderr, "physarum-steer: blobs: %s\n", why.text);
        return -1;
    }
    int m = read_blobs(phc_reply_map(reply), bs, MAX_BLOBS);
    phc_reply_free(reply);
    if (find_blob(bs, m, c->blob)) {
        c->ignored++;
        return 0;
    }
    *n = m;
    return 1;
}

/* control: one update from the blobs; the stimuli are placed at once, or kept in c->next
 * for the next barrier_step (batch). Returns 1 when the last goal is reached, 0 to go
 * on, -DAEMON on a daemon error, -LOST when the blob is lost. */
static int control(controller *c, const options *o, const blob *bs_in, int n, bool batch)
{
    blob bs[MAX_BLOBS], b;
    memcpy(bs, bs_in, sizeof *bs * (size_t)n);
    if (c->blob && !find_blob(bs, n, c->blob)) {
        int held = lineage_holds(c, bs, &n);
        if (held <= 0)
            return held < 0 ? -DAEMON : 0;
    }
    int got = pick(c, o, bs, n, &b);
    if (got <= 0)
        return got;
    double dx = o->gx[c->goal] - b.cx, dy = o->gy[c->goal] - b.cy, d = hypot(dx, dy);
    if (!o->quiet)
        printf("%.1f s step %ld blob %u at %.1f %.1f: %.1f cells to goal %d (%.0f, %.0f)\n",
               now_s() - c->t0, c->steps, b.id, b.cx, b.cy, d, c->goal + 1, o->gx[c->goal],
               o->gy[c->goal]);
    if (d <= o->tolerance) {
        int sure = confirm(c, o);
        if (sure <= 0)
            return sure < 0 ? -DAEMON : 0; /* a claimed arrival the daemon denies */
        c->best = fmin(c->best, d);
        if (!o->quiet)
            printf("%.1f s step %ld: %s %d of %d (%.0f, %.0f) reached\n", now_s() - c->t0, c->steps,
                   o->ngoals > 1 ? "waypoint" : "goal", c->goal + 1, o->ngoals, o->gx[c->goal],
                   o->gy[c->goal]);
        if (c->goal + 1 == o->ngoals)
            return 1;
        c->goal++;
        c->best = INFINITY;
        return control(c, o, bs, n, batch);
    }
    c->best = fmin(c->best, d);
    want w;
    aim(c, o, &b, bs, n, &w);
    if (batch) {
        c->next = w;
        return 0;
    }
    return place_now(c, o, &w) ? 0 : -DAEMON;
}

/* ---- the daemon's world -------------------------------------------------------------- */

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
    } else if (!interrupted) {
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
    int n = read_blobs(phc_reply_map(reply), bs, MAX_BLOBS);
    phc_reply_free(reply);
    bool found = find_blob(bs, n, c->blob) != NULL;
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
        return USAGE;
    int found = c->blob ? blob_exists(c) : 1;
    return found < 0 ? DAEMON : found ? 0 : USAGE;
}

/* outcome turns control's result into the exit status. */
static int outcome(int r)
{
    return r > 0 ? ARRIVED : -r;
}

/* ---- lockstep, alone ----------------------------------------------------------------- */

static int run_lockstep(controller *c, const options *o)
{
    if (!call_simple(c, phc_req_new("lockstep"), NULL))
        return DAEMON;
    c->trusted = true;
    blob bs[MAX_BLOBS];
    while (c->steps < o->max_steps && !interrupted) {
        phc_req *q = phc_req_new("step");
        phc_req_int(q, "n", o->every);
        ph_msg why;
        phc_reply *reply = call(c, q, &why);
        if (!reply) {
            if (!interrupted)
                fprintf(stderr, "physarum-steer: step: %s\n", why.text);
            return DAEMON;
        }
        c->steps += o->every;
        int n = read_blobs(phc_reply_map(reply), bs, MAX_BLOBS);
        phc_reply_free(reply);
        int r = control(c, o, bs, n, false);
        if (r)
            return outcome(r);
    }
    return BUDGET;
}

/* ---- lockstep, with the others: the barrier ------------------------------------------ */

static void pack_kv_num(msgpack_packer *pk, const char *k, double v)
{
    phc_pack_str(pk, k);
    msgpack_pack_double(pk, v);
}

#define MAX_BATCH 8

/* pack_disc packs a light disc's commands: an irradiate for a new one (placed[] records
 * which stimulus its id is for), else a move and a change of its radius. */
static int pack_disc(msgpack_packer *pk, uint32_t *id, double x, double y, double r, double weight,
                     uint32_t **placed, int i)
{
    if (!*id) {
        msgpack_pack_map(pk, 6);
        phc_pack_str(pk, "cmd"), phc_pack_str(pk, "irradiate");
        phc_pack_str(pk, "shape"), phc_pack_str(pk, "disc");
        pack_kv_num(pk, "x", x), pack_kv_num(pk, "y", y), pack_kv_num(pk, "r", r);
        pack_kv_num(pk, "weight", weight);
        placed[i] = id;
        return 1;
    }
    msgpack_pack_map(pk, 4);
    phc_pack_str(pk, "cmd"), phc_pack_str(pk, "move");
    pack_kv_num(pk, "stimulus", *id), pack_kv_num(pk, "x", x), pack_kv_num(pk, "y", y);
    msgpack_pack_map(pk, 3);
    phc_pack_str(pk, "cmd"), phc_pack_str(pk, "change");
    pack_kv_num(pk, "stimulus", *id), pack_kv_num(pk, "r", r);
    return 2;
}

/* pack_commands packs what c->next asks for as barrier_step "commands"; placed[i] is the
 * stimulus whose id the reply of command i gives (NULL for the others). */
static void pack_commands(controller *c, const options *o, msgpack_packer *pk, uint32_t **placed)
{
    const want *w = &c->next;
    int n = (w->light ? (c->light ? 2 : 1) : 0) + (w->shield ? (c->shield ? 2 : 1) : 0) +
            (w->attract ? 1 : 0),
        i = 0;
    for (int k = 0; k < MAX_BATCH; k++)
        placed[k] = NULL;
    msgpack_pack_array(pk, (size_t)n);
    if (w->light)
        i += pack_disc(pk, &c->light, w->lx, w->ly, w->lr, o->weight, placed, i);
    if (w->shield)
        i += pack_disc(pk, &c->shield, w->sx, w->sy, w->sr, o->weight, placed, i);
    if (w->attract && !c->attract) {
        msgpack_pack_map(pk, 4);
        phc_pack_str(pk, "cmd"), phc_pack_str(pk, "attract");
        pack_kv_num(pk, "x", w->ax), pack_kv_num(pk, "y", w->ay);
        pack_kv_num(pk, "value", o->value);
        placed[i] = &c->attract;
    } else if (w->attract) {
        msgpack_pack_map(pk, 4);
        phc_pack_str(pk, "cmd"), phc_pack_str(pk, "move");
        pack_kv_num(pk, "stimulus", c->attract), pack_kv_num(pk, "x", w->ax);
        pack_kv_num(pk, "y", w->ay);
    }
    memset(&c->next, 0, sizeof c->next);
}

/* pack_removal packs the removal of every stimulus of ours. */
static void pack_removal(controller *c, msgpack_packer *pk)
{
    uint32_t *ids[3] = {&c->light, &c->shield, &c->attract};
    int k = 0;
    for (int i = 0; i < 3; i++)
        k += *ids[i] != 0;
    msgpack_pack_array(pk, (size_t)k);
    for (int i = 0; i < 3; i++)
        if (*ids[i]) {
            msgpack_pack_map(pk, 2);
            phc_pack_str(pk, "cmd"), phc_pack_str(pk, "remove");
            pack_kv_num(pk, "stimulus", *ids[i]);
        }
}

/* read_results takes the ids of stimuli the last barrier_step placed, and says which of
 * its commands the daemon refused: false when one was. */
static bool read_results(const msgpack_object *reply, uint32_t **placed)
{
    const msgpack_object *res = phc_field(reply, "results");
    bool all = true;
    for (uint32_t i = 0; res && res->type == MSGPACK_OBJECT_ARRAY && i < res->via.array.size; i++) {
        const msgpack_object *r = &res->via.array.ptr[i], *ok = phc_field(r, "ok");
        double id = 0;
        if (!ok || ok->type != MSGPACK_OBJECT_BOOLEAN || !ok->via.boolean) {
            char text[300] = "";
            const msgpack_object *m = phc_field(r, "message");
            if (!m || !phc_obj_str(m, text, sizeof text))
                snprintf(text, sizeof text, "refused");
            fprintf(stderr, "physarum-steer: barrier_step: command %u: %s\n", i, text);
            all = false;
            continue;
        }
        if (i < MAX_BATCH && placed[i] && phc_num(r, "stimulus", &id))
            *placed[i] = clamp_id(id);
    }
    return all;
}

/* barrier_step asks for n_steps with the commands c->next asks for (or, remove, with the
 * removal of our stimuli); the reply's descriptors go into bs. Returns how many, or -1
 * when the daemon failed us. */
static int barrier_step(controller *c, const options *o, long n_steps, bool remove, blob *bs)
{
    phc_req *q = phc_req_new("barrier_step");
    uint32_t *placed[MAX_BATCH] = {NULL};
    if (!q)
        return -1;
    phc_req_int(q, "n", n_steps);
    msgpack_packer *pk = phc_req_key(q, "commands");
    if (remove) /* the last round: our stimuli go at a step every run agrees on */
        pack_removal(c, pk);
    else
        pack_commands(c, o, pk, placed);
    ph_msg why;
    phc_reply *reply = call(c, q, &why);
    if (!reply) {
        if (!interrupted)
            fprintf(stderr, "physarum-steer: barrier_step: %s\n", why.text);
        return -1;
    }
    if (!read_results(phc_reply_map(reply), placed) && !remove) {
        phc_reply_free(reply);
        return -1;
    }
    if (remove)
        c->light = c->shield = c->attract = 0;
    int n = read_blobs(phc_reply_map(reply), bs, MAX_BLOBS);
    phc_reply_free(reply);
    return n;
}

static int run_barrier(controller *c, const options *o)
{
    phc_req *j = phc_req_new("barrier_join");
    phc_req_int(j, "quorum", o->quorum);
    if (!call_simple(c, phc_req_new("lockstep"), NULL) || !call_simple(c, j, NULL))
        return DAEMON;
    c->trusted = true;
    blob bs[MAX_BLOBS];
    int r = 0;
    while (!r && c->steps < o->max_steps && !interrupted) {
        int n = barrier_step(c, o, o->every, false, bs);
        if (n < 0)
            r = -DAEMON;
        else
            c->steps += o->every, r = control(c, o, bs, n, true);
    }
    /* Ending: our stimuli are removed in one last round of one step, so that the others'
     * runs stay the same whatever our timing; then we leave. */
    if (!interrupted && r != -DAEMON && o->cleanup && (c->light || c->shield || c->attract) &&
        barrier_step(c, o, 1, true, bs) >= 0)
        c->steps++;
    if (interrupted || r != -DAEMON) /* interrupted: our request is answered as we leave */
        call_simple(c, phc_req_new("barrier_leave"), NULL);
    return r ? outcome(r) : BUDGET;
}

/* ---- free-running -------------------------------------------------------------------- */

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
        blob *o = &bs[n++];
        memset(o, 0, sizeof *o);
        o->id = (uint32_t)b->id, o->parent = (uint32_t)b->parent;
        o->cx = b->cx, o->cy = b->cy, o->area = b->area, o->count = b->count;
        for (int k = 0; k < b->nabsorbed && k < 8; k++)
            if (b->absorbed[k] > 0)
                o->absorbed[o->nabsorbed++] = (uint32_t)b->absorbed[k];
    }
    long long since;
    if (__builtin_sub_overflow(m->step, (long long)l->c->start_step, &since)) {
        l->c->ignored++; /* a step no daemon reaches */
        return;
    }
    l->c->steps = (long)since;
    if (!l->result)
        l->result = control(l->c, l->o, bs, n, false);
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

static int run_live(controller *c, const options *o)
{
    ph_msg msg;
    lcm_t *lcm = phc_lcm_open(o->lcm_url, &msg);
    if (!lcm) {
        fprintf(stderr,
                "physarum-steer: %s (run through clients/physarum-netns, or use "
                "--lockstep)\n",
                msg.text);
        return DAEMON;
    }
    char ch[80];
    live l = {c, o, 0};
    phc_sub *sub = phc_channel_pattern(ch, sizeof ch, o->prefix, "BLOBS")
                       ? phc_subscribe(lcm, ch, PHC_BLOBS, on_blobs, &l) : NULL;
    double t0 = now_s();
    while (sub && !l.result && !interrupted && now_s() - t0 <= o->timeout) {
        if (c->steps > o->max_steps && budget_spent(c, o))
            break;
        lcm_handle_timeout(lcm, 200);
    }
    c->ignored += phc_sub_dropped(sub);
    phc_unsubscribe(lcm, sub);
    lcm_destroy(lcm);
    return l.result ? outcome(l.result) : BUDGET;
}

/* cleanup removes our stimuli (--cleanup): whatever ended the run, the light does not
 * stay on to push the blob on, nor take room under max_stimuli_per_client. */
static void cleanup(controller *c)
{
    uint32_t ids[3] = {c->light, c->shield, c->attract};
    c->reply_ms = 2000;
    for (int i = 0; i < 3; i++) {
        if (!ids[i])
            continue;
        phc_req *q = phc_req_new("remove");
        phc_req_int(q, "stimulus", ids[i]);
        ph_msg why;
        phc_reply *reply = call(c, q, &why);
        if (!reply)
            fprintf(stderr, "physarum-steer: could not remove stimulus %u: %s\n", ids[i], why.text);
        phc_reply_free(reply);
    }
    c->light = c->shield = c->attract = 0;
}

/* ---- flags --------------------------------------------------------------------------- */

static void usage(FILE *f)
{
    fprintf(f, "usage: physarum-steer (--goal X,Y | --waypoints X1,Y1:X2,Y2:...) [options]\n"
               "  --strategy push|pull|both   light at the rear, attractant ahead, or both (push)\n"
               "  --tolerance T      cells from the goal that count as arrived (8)\n"
               "  --lockstep         step the daemon itself (deterministic); else follow LCM\n"
               "  --barrier          step with the other members of the daemon's barrier\n"
               "                     (deterministic with several controllers)\n"
               "  --quorum K         barrier: wait for K members before the first round (1)\n"
               "  --every K          lockstep, barrier: steps between control updates (20)\n"
               "  --max-steps N      step budget (200000)\n"
               "  --timeout S        free-running: time budget in seconds (600)\n"
               "  --blob ID          the blob to drive (default: the largest)\n"
               "  --on-fusion follow|stop   when the blob fuses into another: follow the\n"
               "                     fused blob, or stop with exit status 4 (follow)\n"
               "  --avoid            steer around the other blobs, keeping --margin cells\n"
               "  --margin M         --avoid: the gap kept to other blobs, edge to edge (35)\n"
               "  --name N           this controller's name and its stimuli's owner\n"
               "                     (default steer-HOST-PID)\n"
               "  --no-cleanup       leave the stimuli in place at the end (default: remove)\n"
               "  --weight W         light weight, (0, 1) (0.3)\n"
               "  --light-offset G   light centre behind the centroid, in blob radii (1.0)\n"
               "  --light-size G     light radius, in blob radii (1.0)\n"
               "  --lead L           attractant this many cells ahead of the edge (6)\n"
               "  --value V          attractant projection (10)\n"
               "  --endpoint E --lcm-url U --prefix P   where the daemon is\n"
               "  --server-key K --key F   CURVE: the daemon's public key (Z85 or .pub file)\n"
               "                           and this client's secret key file\n"
               "  --quiet            only the summary (and what happens to the blob)\n"
               "Exit: 0 arrived, 1 budget spent, 2 bad usage, 3 no daemon, 4 blob lost,\n"
               "  130/143 interrupted (SIGINT/SIGTERM).\n");
}

/* parse_points reads "X1,Y1:X2,Y2:..." into o's goals: -1 when s is not such a list or
 * holds more than MAX_WAYPOINTS points (the rest was dropped unsaid: steer "arrived" at
 * the 64th point, which was not the goal given). */
static int parse_points(const char *s, options *o)
{
    o->ngoals = 0;
    while (*s) {
        if (o->ngoals == MAX_WAYPOINTS)
            return -1;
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

/* parse_value handles the flags that take a value; 1 when a is none of them. */
static int parse_value(const char *a, const char *v, options *o)
{
    double x;
    if (!strcmp(a, "--goal") || !strcmp(a, "--waypoints")) {
        if (parse_points(v, o)) {
            fprintf(stderr, "physarum-steer: %s needs X,Y points separated by ':' (at most %d)\n",
                    a, MAX_WAYPOINTS);
            return -1;
        }
        return 0;
    }
    if (!strcmp(a, "--strategy")) {
        o->how = !strcmp(v, "push")   ? PUSH
                 : !strcmp(v, "pull") ? PULL
                 : !strcmp(v, "both") ? BOTH
                                      : 0;
        if (!o->how) {
            fprintf(stderr, "physarum-steer: --strategy is push, pull or both\n");
            return -1;
        }
        return 0;
    }
    if (!strcmp(a, "--on-fusion")) {
        if (strcmp(v, "follow") && strcmp(v, "stop")) {
            fprintf(stderr, "physarum-steer: --on-fusion is follow or stop\n");
            return -1;
        }
        o->fusion = !strcmp(v, "stop") ? STOP : FOLLOW;
        return 0;
    }
    if (!strcmp(a, "--server-key") || !strcmp(a, "--key")) {
        *(a[2] == 's' ? &o->server_key : &o->key) = v;
        return 0;
    }
    if (!strcmp(a, "--prefix") && !phc_prefix_ok(v)) {
        fprintf(stderr, "physarum-steer: --prefix is a daemon's: at most %d printable "
                        "characters\n", PHC_PREFIX_MAX);
        return -1;
    }
    if (!strcmp(a, "--endpoint") || !strcmp(a, "--lcm-url") || !strcmp(a, "--prefix") ||
        !strcmp(a, "--name")) {
        *(a[2] == 'e'   ? &o->endpoint
          : a[2] == 'l' ? &o->lcm_url
          : a[2] == 'p' ? &o->prefix
                        : &o->name) = v;
        return 0;
    }
    struct {
        const char *flag;
        double lo, hi, *out;
    } nums[] = {{"--tolerance", 0.5, 1e5, &o->tolerance},
                {"--weight", 0.001, 0.999, &o->weight},
                {"--light-offset", 0, 10, &o->light_offset},
                {"--light-size", 0.1, 10, &o->light_size},
                {"--lead", 0, 1000, &o->lead},
                {"--value", 0, 1e6, &o->value},
                {"--margin", 1, 1000, &o->margin},
                {"--timeout", 0.1, 1e6, &o->timeout}};
    for (size_t k = 0; k < sizeof nums / sizeof nums[0]; k++)
        if (!strcmp(a, nums[k].flag))
            return parse_num(a, v, nums[k].lo, nums[k].hi, nums[k].out);
    struct {
        const char *flag;
        double lo, hi;
        long *out;
    } ints[] = {{"--every", 1, 100000, &o->every},
                {"--max-steps", 1, 1e12, &o->max_steps},
                {"--quorum", 1, 1024, &o->quorum},
                {"--blob", 0, 4e9, &o->blob}};
    for (size_t k = 0; k < sizeof ints / sizeof ints[0]; k++)
        if (!strcmp(a, ints[k].flag)) {
            if (parse_num(a, v, ints[k].lo, ints[k].hi, &x) || x != floor(x))
                return -1;
            *ints[k].out = (long)x;
            return 0;
        }
    return 1;
}

/* name_ok: a name the daemon takes as it is (PROTOCOL.md "Names"): printable, no
 * spaces, not reserved; a name it would rewrite would make --name a lie. */
static bool name_ok(const char *n)
{
    size_t len = strlen(n);
    for (const char *p = n; *p; p++)
        if (*p <= ' ' || *p == 0x7f)
            return false;
    return len >= 1 && len <= NAME_MAX_LEN && strncmp(n, "c-", 2) && strncmp(n, "k-", 2) &&
           strcmp(n, "config") && strcmp(n, "?");
}

static int parse(int argc, char **argv, options *o)
{
    memset(o, 0, sizeof *o);
    o->endpoint = "tcp://127.0.0.1:7700";
    o->lcm_url = "udpm://239.255.76.67:7667?ttl=0";
    o->prefix = "PHYSARUM_";
    o->how = PUSH, o->tolerance = 8, o->weight = 0.3, o->light_offset = 1.0;
    o->light_size = 1.0, o->lead = 6, o->value = 10, o->margin = 35, o->every = 20;
    o->max_steps = 200000, o->quorum = 1, o->timeout = 600, o->fusion = FOLLOW;
    o->cleanup = true;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--help")) {
            usage(stdout);
            exit(0);
        } else if (!strcmp(a, "--lockstep") || !strcmp(a, "--barrier") || !strcmp(a, "--quiet") ||
                   !strcmp(a, "--avoid") || !strcmp(a, "--cleanup") || !strcmp(a, "--no-cleanup")) {
            bool *flag = !strcmp(a, "--lockstep")  ? &o->lockstep
                         : !strcmp(a, "--barrier") ? &o->barrier
                         : !strcmp(a, "--quiet")   ? &o->quiet
                         : !strcmp(a, "--avoid")   ? &o->avoid
                                                   : &o->cleanup;
            *flag = strcmp(a, "--no-cleanup") != 0;
        } else if (phc_missing_value("physarum-steer", a, v)) {
            return -1;
        } else {
            int r = parse_value(a, v, o);
            if (r > 0)
                fprintf(stderr, "physarum-steer: unknown option '%s' (see --help)\n", a);
            if (r)
                return -1;
            i++;
        }
    }
    if (o->lockstep && o->barrier) {
        fprintf(stderr, "physarum-steer: --lockstep steps alone, --barrier with others: "
                        "give one\n");
        return -1;
    }
    if (o->name && !name_ok(o->name)) {
        fprintf(stderr,
                "physarum-steer: --name needs 1 to %d printable characters without "
                "spaces, not starting c- or k- and not 'config'\n",
                NAME_MAX_LEN);
        return -1;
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

/* catch makes SIGINT and SIGTERM interrupt a wait (no SA_RESTART), so that a run ends
 * with its stimuli removed instead of dying with them on. */
static void catch (void)
{
    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = on_signal;
    sigemptyset(&sa.sa_mask);
    sigaction(SIGINT, &sa, NULL);
    sigaction(SIGTERM, &sa, NULL);
}

static void print_json_str(const char *s)
{
    putchar('"');
    for (; *s; s++)
        printf(*s == '"' || *s == '\\' ? "\\%c" : "%c", *s); /* name_ok allows no controls */
    putchar('"');
}

static const char *result_name(int rc)
{
    static const char *const names[] = {"arrived", "timeout", "bad_usage", "error", "lost"};
    return interrupted ? "interrupted" : rc >= 0 && rc <= LOST ? names[rc] : "error";
}

int main(int argc, char **argv)
{
    options o;
    if (parse(argc, argv, &o))
        return USAGE;
    /* The first reply shows whether a daemon is there at all: wait briefly for it. */
    controller c = {.blob = (uint32_t)o.blob, .best = INFINITY, .reply_ms = 5000, .t0 = now_s()};
    if (o.name)
        snprintf(c.name, sizeof c.name, "%s", o.name);
    else
        phc_default_name("steer", c.name, sizeof c.name);
    catch ();
    /* Replies are matched to requests by id: one a signal made us give up on must not be
     * taken for the reply to the cleanup that follows. */
    phc_link_opts lo = {o.endpoint, c.name, o.server_key, o.key, true};
    ph_msg m;
    int rc;
    bool placed = false;
    if (!(c.link = phc_link_open(&lo, &m))) {
        fprintf(stderr, "physarum-steer: %s\n", m.text);
        rc = USAGE;
    } else if (!status(&c, &c.w, &c.h, &c.start_step)) {
        rc = DAEMON;
    } else if ((rc = preflight(&c, &o)) != 0) {
        /* refused before anything was placed */
    } else {
        c.reply_ms = 120000; /* a step request may take a while */
        rc = o.barrier ? run_barrier(&c, &o) : o.lockstep ? run_lockstep(&c, &o) : run_live(&c, &o);
        placed = true;
    }
    if (placed && o.cleanup)
        cleanup(&c);
    if (interrupted)
        rc = 128 + interrupted;
    printf("{\"result\":\"%s\",\"name\":", result_name(rc));
    print_json_str(c.name);
    printf(",\"goal\":%d,\"goals\":%d,\"steps\":%ld,"
           "\"blob\":%u,\"lineage\":%d,\"closest\":%.2f,\"ignored\":%ld,\"unconfirmed\":%ld,"
           "\"seconds\":%.1f}\n",
           c.goal + 1, o.ngoals, c.steps, c.blob, c.lineage, isfinite(c.best) ? c.best : -1.0,
           c.ignored, c.unconfirmed, now_s() - c.t0);
    phc_link_close(c.link);
    return rc;
}
