/* wtele.c - physarum-web's telemetry (web.h): the daemon's LCM channels in, through the
 * client library's checked decoding (phc_subscribe: a datagram that fails its type's
 * layout or the daemon's invariants is counted, never decoded), and channel messages
 * out. Also the walls image, asked of the daemon (`frame` kind "walls") whenever the
 * frames' geometry changes or an event says the walls did. */
#include "web.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#define WALLS_CALL 1u

double web_now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + t.tv_nsec / 1e9;
}

uint64_t web_wall_ns(void)
{
    struct timespec t;
    clock_gettime(CLOCK_REALTIME, &t);
    return (uint64_t)t.tv_sec * 1000000000u + (uint64_t)t.tv_nsec;
}

static bool same_geom(const wch_geom *a, const wch_geom *b)
{
    return a->x0 == b->x0 && a->y0 == b->y0 && a->crop_w == b->crop_w &&
           a->crop_h == b->crop_h && a->ds == b->ds;
}

/* ---- pacing --------------------------------------------------------------------------
 * Anyone on the LCM group may send: 100 forged BLOBS of 256 blobs a second (3.4 MB/s)
 * took the bridge a whole core (29 ms each to turn into annotations, 4 ms into JSON), and
 * the daemon's own frames were lost in the socket's buffer meanwhile. So the channels made
 * of the latest message (blobs, stimuli, status, and the annotations made of blobs and
 * stimuli) are each built at most once a PACE_GAP_S: one that comes sooner is kept as
 * the latest, and built when its turn comes (annotations: at most 5 a second). Frames are not paced (their latency is
 * measured), nor events (each is one). */
#define PACE_GAP_S (1.0 / 30)
#define ANNOTATIONS_GAP_S 0.2

typedef struct {
    lws_sorted_usec_list_t sul; /* first: the timer's callback gets its address */
    web *w;
    wch_id ch;
    double next_at; /* monotonic seconds: built no sooner */
    bool due;       /* the latest waits for its turn */
} pace;

static pace paces[WCH_N];
static physarum_status_t *last_status;
static int64_t annotations_utime;

static void build(web *w, wch_id ch)
{
    static const wch_geom whole = {0, 0, 0, 0, 1, 0, 0};
    size_t len = 0;
    char *json = NULL;
    switch (ch) {
    case WCH_BLOBS:
        json = w->blobs ? wch_blobs_json(w->blobs, &len) : NULL;
        break;
    case WCH_STIMULI:
        json = w->stimuli ? wch_stimuli_json(w->stimuli, &len) : NULL;
        break;
    case WCH_STATUS:
        json = last_status ? wch_status_json(last_status, &len) : NULL;
        break;
    case WCH_ANNOTATIONS:
        if (!w->nconns)
            return; /* nobody to draw them for */
        json = wch_annotations_json(w->have_geom ? &w->geom : &whole, w->blobs, w->stimuli,
                                    annotations_utime, &len);
        break;
    default:
        return;
    }
    if (json)
        wsrv_publish(w, ch, json, len);
}

static void pace_due(lws_sorted_usec_list_t *sul)
{
    pace *p = (pace *)sul;
    if (!p->due)
        return;
    p->due = false;
    p->next_at = web_now() + (p->ch == WCH_ANNOTATIONS ? ANNOTATIONS_GAP_S : PACE_GAP_S);
    build(p->w, p->ch);
}

/* paced builds channel ch from the latest now, or when its turn comes. */
static void paced(web *w, wch_id ch)
{
    pace *p = &paces[ch];
    double now = web_now();
    p->w = w, p->ch = ch;
    if (now >= p->next_at) {
        p->due = true;
        pace_due(&p->sul);
    } else if (!p->due) {
        p->due = true;
        lws_sul_schedule(w->ctx, 0, &p->sul, pace_due,
                         (lws_usec_t)((p->next_at - now) * LWS_US_PER_SEC) + 1);
    }
}

void wtele_cancel(web *w)
{
    (void)w;
    for (int c = 0; c < WCH_N; c++)
        if (paces[c].w)
            lws_sul_cancel(&paces[c].sul), paces[c].due = false;
}

static void annotate(web *w, int64_t utime)
{
    annotations_utime = utime;
    paced(w, WCH_ANNOTATIONS);
}

static void on_flux(const char *ch, const void *msg, void *u)
{
    web *w = u;
    const physarum_flux_frame_t *f = msg;
    size_t len = 0;
    w->tele_at = web_now();
    if (f->kind != 0)
        return; /* an occupancy frame: not the flux */
    wch_geom g = wch_geom_of(f);
    if (!w->have_geom || !same_geom(&g, &w->walls_geom))
        w->walls_wanted = true;
    w->geom = g, w->have_geom = true;
    if (w->walls_wanted)
        wtele_tick(w);
    if (w->nconns) {
        char *json = wch_image_json(f, "lattice", &len);
        wsrv_publish(w, WCH_FLUX, json, len);
    }
}

static void on_blobs(const char *ch, const void *msg, void *u)
{
    web *w = u;
    w->tele_at = web_now();
    if (w->blobs)
        physarum_blobs_t_destroy(w->blobs);
    w->blobs = physarum_blobs_t_copy(msg);
    paced(w, WCH_BLOBS);
    annotate(w, ((const physarum_blobs_t *)msg)->utime);
}

static void on_stimuli(const char *ch, const void *msg, void *u)
{
    web *w = u;
    w->tele_at = web_now();
    if (w->stimuli)
        physarum_stimuli_t_destroy(w->stimuli);
    w->stimuli = physarum_stimuli_t_copy(msg);
    paced(w, WCH_STIMULI);
    annotate(w, ((const physarum_stimuli_t *)msg)->utime);
}

static void on_status(const char *ch, const void *msg, void *u)
{
    web *w = u;
    w->tele_at = web_now();
    if (last_status)
        physarum_status_t_destroy(last_status);
    last_status = physarum_status_t_copy(msg);
    paced(w, WCH_STATUS);
}

static void on_event(const char *ch, const void *msg, void *u)
{
    web *w = u;
    const physarum_event_t *e = msg;
    size_t len = 0;
    w->tele_at = web_now();
    if (!strcmp(e->result, "ok") && (!strcmp(e->command, "add_walls") ||
                                     !strcmp(e->command, "clear_walls") ||
                                     !strcmp(e->command, "reset")))
        w->walls_wanted = true;
    char *json = wch_event_json(e, &len);
    wsrv_publish(w, WCH_EVENTS, json, len);
}

bool wtele_start(web *w)
{
    static const struct {
        const char *suffix;
        phc_type t;
        phc_handler h;
    } subs[5] = {{"FLUX", PHC_FLUX_FRAME, on_flux},
                 {"BLOBS", PHC_BLOBS, on_blobs},
                 {"STIMULI", PHC_STIMULI, on_stimuli},
                 {"STATUS", PHC_STATUS, on_status},
                 {"EVENTS", PHC_EVENT, on_event}};
    ph_msg msg;
    if (!(w->lcm = phc_lcm_open(w->lcm_url, &msg))) {
        fprintf(stderr,
                "physarum-web: %s (a multicast route is needed: run it through "
                "clients/physarum-netns)\n",
                msg.text);
        return false;
    }
    for (int i = 0; i < 5; i++) {
        char ch[128];
        if (!phc_channel_pattern(ch, sizeof ch, w->prefix, subs[i].suffix) ||
            !(w->subs[i] = phc_subscribe(w->lcm, ch, subs[i].t, subs[i].h, w))) {
            fprintf(stderr, "physarum-web: cannot subscribe to %s\n", ch);
            return false;
        }
    }
    /* lws closes what it adopted when it stops, and lcm_destroy closes its own: lws gets
     * a duplicate of the descriptor. */
    lws_sock_file_fd_type fd;
    fd.filefd = dup(lcm_get_fileno(w->lcm));
    if (fd.filefd < 0 || !lws_adopt_descriptor_vhost(w->vh, LWS_ADOPT_RAW_FILE_DESC, fd, "physarum-lcm", NULL)) {
        fprintf(stderr, "physarum-web: cannot watch LCM's descriptor\n");
        return false;
    }
    return true;
}

void wtele_stop(web *w)
{
    for (int i = 0; i < 5; i++)
        phc_unsubscribe(w->lcm, w->subs[i]), w->subs[i] = NULL;
    if (w->lcm)
        lcm_destroy(w->lcm);
    w->lcm = NULL;
    if (w->blobs)
        physarum_blobs_t_destroy(w->blobs);
    if (w->stimuli)
        physarum_stimuli_t_destroy(w->stimuli);
    w->blobs = NULL, w->stimuli = NULL;
    if (last_status)
        physarum_status_t_destroy(last_status);
    last_status = NULL;
}

void wtele_handle(web *w)
{
    /* A bounded batch: what arrived, without starving the sockets. */
    for (int i = 0; i < 64 && lcm_handle_timeout(w->lcm, 0) > 0; i++) {
    }
}

/* What makes the walls wanted (a frame's geometry, a walls event) is anyone's telemetry:
 * 1,765 forged frames of alternating crops in 5 s had the bridge ask the daemon for
 * 1,713 walls frames. At most one call a WALLS_GAP_S, then; the once-a-second tick
 * asks for what is still wanted. */
#define WALLS_GAP_S 1.0

void wtele_tick(web *w)
{
    if (!w->walls_wanted || w->walls_asked || !w->have_geom ||
        (w->walls_at > 0 && web_now() - w->walls_at < WALLS_GAP_S))
        return;
    phc_req *r = phc_req_new("frame");
    if (!r)
        return;
    const wch_geom *g = &w->geom;
    phc_req_str(r, "kind", "walls");
    phc_req_int(r, "x0", g->x0);
    phc_req_int(r, "y0", g->y0);
    phc_req_int(r, "w", g->crop_w);
    phc_req_int(r, "h", g->crop_h);
    phc_req_int(r, "downsample", g->ds);
    if (wsrv_own_call(w, WALLS_CALL, r)) {
        w->walls_asked = true, w->walls_wanted = false;
        w->walls_geom = *g, w->walls_at = web_now();
    }
}

/* walls_image publishes the walls reply as a RawImage laid like the flux frames. */
static void walls_image(web *w, const msgpack_object *m)
{
    const msgpack_object *d = phc_field(m, "data");
    double width, height, x0, y0, ds, step = 0;
    if (!d || d->type != MSGPACK_OBJECT_BIN || !phc_num(m, "width", &width) ||
        !phc_num(m, "height", &height) || !phc_num(m, "x0", &x0) || !phc_num(m, "y0", &y0) ||
        !phc_num(m, "downsample", &ds) || width * height != d->via.bin.size) {
        fprintf(stderr, "physarum-web: the daemon's walls frame is not one\n");
        return;
    }
    phc_num(m, "step", &step);
    physarum_flux_frame_t f = {0};
    f.utime = (int64_t)(web_wall_ns() / 1000);
    f.step = (int64_t)step;
    f.kind = 2;
    f.crop_x0 = (int32_t)x0, f.crop_y0 = (int32_t)y0;
    f.crop_width = w->walls_geom.crop_w, f.crop_height = w->walls_geom.crop_h;
    f.downsample = (int32_t)ds;
    f.width = (int32_t)width, f.height = (int32_t)height;
    f.scale = 1;
    f.size = (int32_t)d->via.bin.size;
    f.data = (uint8_t *)(uintptr_t)d->via.bin.ptr;
    size_t len = 0;
    char *json = wch_image_json(&f, "lattice", &len);
    wsrv_publish(w, WCH_WALLS, json, len);
}

void wtele_reply(web *w, uint32_t call, const phc_reply *reply, const char *why)
{
    ph_msg m;
    if (call != WALLS_CALL)
        return;
    w->walls_asked = false;
    if (!reply) {
        fprintf(stderr, "physarum-web: no walls from the daemon: %s\n", why ? why : "?");
        w->walls_wanted = true; /* asked again at the next tick */
    } else if (!phc_reply_ok(reply, &m)) {
        /* a daemon without walls frames: the page shows none, and we do not ask again */
        fprintf(stderr, "physarum-web: the daemon gives no walls frame: %s\n", m.text);
    } else {
        walls_image(w, phc_reply_map(reply));
    }
}
