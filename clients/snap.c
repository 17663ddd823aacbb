/* snap.c - physarum-snap: PNG pictures of a run, live from LCM or from an lcm-logger log.
 *
 *   physarum-snap frame      --out F.png [--step N]         one picture (from a log without
 *                                                            --step: its last frame)
 *   physarum-snap montage    --out F.png --steps A,B,C...   the frames at those steps, side by side
 *                                                            (the first at or after each; how
 *                                                            far off is reported: "off")
 *   physarum-snap trajectory --out F.png [--until N]        blob centroids over time on the arena
 * Common: [--log FILE | --lcm-url U] [--prefix P] [--scale K] [--no-overlay] [--timeout S]
 *         [--arena IMAGE]   draw the walls of the run's arena image
 *
 * The flux is drawn as the paper shows it: inverted greyscale (dark = more flux), scaled
 * up by K without blur, with contrast stretched so the 99.5th percentile of the frame's
 * non-zero pixels is black. Overlays: lights as translucent yellow regions, attractants as
 * red discs, blobs as a blue cross at the centroid with their id. Exit: 0 written, 1 the
 * requested frames never came, 2 bad usage (also --out not .png, or an --arena of
 * another size than the run's lattice), 3 no LCM or unreadable log. Live, it says what it
 * is still waiting for every 5 s (default --timeout 20 s).
 * Live or logged, every message is checked by phc_lcm_decode before it is used: anyone
 * on the multicast group can publish on the channels, and a log holds what they sent.
 */
#include "arena.h"
#include "phc.h"

#include "physarum_blobs_t.h"
#include "physarum_flux_frame_t.h"
#include "physarum_stimuli_t.h"

#include <lcm/lcm.h>
#include <math.h>
#include <png.h>
#include <signal.h>
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <time.h>

#define MAX_SHOTS 32
#define MAX_TRACK 200000

typedef struct {
    physarum_flux_frame_t *frame;
    physarum_stimuli_t *stimuli;
    physarum_blobs_t *blobs;
} shot;

typedef struct {
    int64_t step;
    int32_t id;
    float x, y;
} point;

typedef struct {
    const char *mode, *out, *log, *url, *prefix;
    arena_t *arena; /* --arena: walls to draw, from the run's arena image */
    int scale;
    bool overlay;
    double timeout;
    int64_t steps[MAX_SHOTS];
    int nsteps;
    int64_t until;
    /* state */
    physarum_stimuli_t *stimuli;
    physarum_blobs_t *blobs;
    physarum_flux_frame_t *last;
    shot shots[MAX_SHOTS];
    int taken;
    point *track;
    int ntrack;
    bool done;
} snap;

/* ---- drawing ------------------------------------------------------------------------- */

typedef struct {
    int w, h;
    uint8_t *rgb;
} canvas;

static void put(canvas *c, int x, int y, uint8_t r, uint8_t g, uint8_t b, double a)
{
    if (x < 0 || y < 0 || x >= c->w || y >= c->h)
        return;
    uint8_t *p = c->rgb + 3 * ((size_t)y * c->w + x);
    p[0] = (uint8_t)(p[0] * (1 - a) + r * a);
    p[1] = (uint8_t)(p[1] * (1 - a) + g * a);
    p[2] = (uint8_t)(p[2] * (1 - a) + b * a);
}

/* The 3x5 digits of the blob labels, one row of three bits per nibble. */
static const uint16_t digits[10] = {0x7B6F, 0x2492, 0x73E7, 0x73CF, 0x5BC9,
                                    0x79CF, 0x79EF, 0x7249, 0x7BEF, 0x7BCF};

static void label(canvas *c, int x, int y, int v, int k)
{
    char s[12];
    snprintf(s, sizeof s, "%d", v);
    for (int i = 0; s[i] >= '0' && s[i] <= '9'; i++)
        for (int row = 0; row < 5; row++)
            for (int col = 0; col < 3; col++)
                if (digits[s[i] - '0'] >> (14 - row * 3 - col) & 1)
                    for (int dy = 0; dy < k; dy++)
                        for (int dx = 0; dx < k; dx++)
                            put(c, x + (i * 4 + col) * k + dx, y + row * k + dy, 0, 0, 200, 1);
}

typedef struct {
    double x0, y0, ds, k; /* lattice -> pixel: (v - origin) / downsample * k */
} mapping;

static double px(const mapping *m, double v, double origin)
{
    return (v - origin + 0.5) / m->ds * m->k;
}

static bool inside_stim(const physarum_stimulus_t *s, double x, double y)
{
    if (!strcmp(s->shape, "rect"))
        return x >= s->x && x < s->x + s->w && y >= s->y && y < s->y + s->h;
    if (!strcmp(s->shape, "disc"))
        return hypot(x - s->x, y - s->y) <= s->r;
    if (!strcmp(s->shape, "point"))
        return fabs(x - round(s->x)) <= 1 && fabs(y - round(s->y)) <= 1;
    bool in = false;
    for (int i = 0, j = s->nverts - 1; i < s->nverts; j = i++)
        if ((s->vy[i] > y) != (s->vy[j] > y) &&
            x < (s->vx[j] - s->vx[i]) * (y - s->vy[i]) / (s->vy[j] - s->vy[i]) + s->vx[i])
            in = !in;
    return in;
}

static void draw_stimuli(canvas *c, const mapping *m, const physarum_stimuli_t *st)
{
    for (int i = 0; st && i < st->count; i++) {
        const physarum_stimulus_t *s = &st->items[i];
        bool light = !strcmp(s->kind, "light");
        for (int y = 0; y < c->h; y++)
            for (int x = 0; x < c->w; x++) {
                double lx = m->x0 + (x + 0.5) / m->k * m->ds - 0.5;
                double ly = m->y0 + (y + 0.5) / m->k * m->ds - 0.5;
                if (inside_stim(s, lx, ly))
                    light ? put(c, x, y, 255, 210, 0, 0.35) : put(c, x, y, 220, 0, 0, 0.8);
            }
    }
}

static void draw_walls(canvas *c, const mapping *m, const arena_t *a)
{
    for (int y = 0; a && y < c->h; y++)
        for (int x = 0; x < c->w; x++) {
            int lx = (int)floor(m->x0 + (x + 0.5) / m->k * m->ds);
            int ly = (int)floor(m->y0 + (y + 0.5) / m->k * m->ds);
            if (lx < arena_width(a) && ly < arena_height(a) && arena_at(a, lx, ly) == ARENA_WALL)
                put(c, x, y, 120, 120, 140, 1);
        }
}

static void draw_blobs(canvas *c, const mapping *m, const physarum_blobs_t *b)
{
    int k = m->k >= 3 ? 2 : 1;
    for (int i = 0; b && i < b->nblobs; i++) {
        /* phc_lcm_decode keeps centroids finite and on a lattice: the casts are defined. */
        int x = (int)px(m, b->blobs[i].cx, m->x0), y = (int)px(m, b->blobs[i].cy, m->y0);
        for (int d = -4 * k; d <= 4 * k; d++) {
            put(c, x + d, y, 0, 0, 255, 1);
            put(c, x, y + d, 0, 0, 255, 1);
        }
        label(c, x + 3 * k, y + 3 * k, b->blobs[i].id, k);
    }
}

/* stretch returns the pixel value drawn darkest: the 99.5th percentile of the frame's
 * non-zero pixels, so that one strong attractant does not wash out the collective. */
static int stretch(const physarum_flux_frame_t *f)
{
    long hist[256] = {0}, nonzero = 0;
    for (int32_t i = 0; i < f->size; i++)
        hist[f->data[i]]++;
    for (int v = 1; v < 256; v++)
        nonzero += hist[v];
    long seen = 0;
    for (int v = 1; v < 256; v++)
        if ((seen += hist[v]) >= nonzero * 0.995)
            return v;
    return 255;
}

static void draw_flux(canvas *c, const physarum_flux_frame_t *f, int k, int ox)
{
    int top = stretch(f);
    for (int y = 0; y < f->height * k; y++)
        for (int x = 0; x < f->width * k; x++) {
            int d = f->data[(size_t)(y / k) * f->width + x / k] * 255 / top;
            uint8_t v = (uint8_t)(255 - (d > 255 ? 255 : d));
            uint8_t *p = c->rgb + 3 * ((size_t)y * c->w + ox + x);
            p[0] = p[1] = p[2] = v;
        }
}

static int write_png(const char *path, const canvas *c)
{
    FILE *f = fopen(path, "wb");
    if (!f)
        return -1;
    png_structp p = png_create_write_struct(PNG_LIBPNG_VER_STRING, NULL, NULL, NULL);
    png_infop info = p ? png_create_info_struct(p) : NULL;
    if (!info || setjmp(png_jmpbuf(p))) {
        png_destroy_write_struct(&p, info ? &info : NULL);
        fclose(f);
        return -1;
    }
    png_init_io(p, f);
    png_set_IHDR(p, info, c->w, c->h, 8, PNG_COLOR_TYPE_RGB, PNG_INTERLACE_NONE,
                 PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
    png_write_info(p, info);
    for (int y = 0; y < c->h; y++)
        png_write_row(p, c->rgb + (size_t)y * c->w * 3);
    png_write_end(p, NULL);
    png_destroy_write_struct(&p, &info);
    return fclose(f) == 0 ? 0 : -1;
}

/* render draws one shot at horizontal offset ox: the flux, then the overlays, which
 * are drawn on a copy of that window so that they clip at its edges. */
static void render(canvas *c, const snap *s, const shot *sh, int ox)
{
    const physarum_flux_frame_t *f = sh->frame;
    draw_flux(c, f, s->scale, ox);
    mapping m = {f->crop_x0, f->crop_y0, f->downsample, s->scale};
    if (!s->overlay && !s->arena)
        return;
    canvas win = {f->width * s->scale, c->h, malloc((size_t)f->width * s->scale * c->h * 3)};
    if (!win.rgb)
        return;
    size_t row = (size_t)win.w * 3;
    for (int y = 0; y < win.h; y++)
        memcpy(win.rgb + y * row, c->rgb + 3 * ((size_t)y * c->w + ox), row);
    draw_walls(&win, &m, s->arena);
    if (s->overlay) {
        draw_stimuli(&win, &m, sh->stimuli);
        draw_blobs(&win, &m, sh->blobs);
    }
    for (int y = 0; y < win.h; y++)
        memcpy(c->rgb + 3 * ((size_t)y * c->w + ox), win.rgb + y * row, row);
    free(win.rgb);
}

static void draw_track(canvas *c, const snap *s, const physarum_flux_frame_t *f)
{
    mapping m = {f->crop_x0, f->crop_y0, f->downsample, s->scale};
    for (int i = 0; i < s->ntrack; i++) {
        const point *p = &s->track[i];
        uint8_t r = (uint8_t)(60 * p->id), g = (uint8_t)(120 + 40 * p->id),
                b = (uint8_t)(200 - 30 * p->id);
        int x = (int)px(&m, p->x, m.x0), y = (int)px(&m, p->y, m.y0);
        for (int dy = -1; dy <= 1; dy++)
            for (int dx = -1; dx <= 1; dx++)
                put(c, x + dx, y + dy, r, g, b, 1);
    }
}

/* ---- messages ------------------------------------------------------------------------ */

static bool wanted(const snap *s, int64_t step, int *slot)
{
    /* A picture with overlays waits until it knows the stimuli and the blobs, except a
     * montage panel's exact step (telemetry frame_every), which comes once: step 0 is
     * published before any blobs are. */
    bool exact = !strcmp(s->mode, "montage") && s->taken < s->nsteps && step == s->steps[s->taken];
    if (s->overlay && (!s->stimuli || !s->blobs) && !exact)
        return false;
    if (!strcmp(s->mode, "frame")) {
        *slot = 0;
        if (s->log && s->nsteps == 0)
            return true; /* from a log, the last frame: each one replaces the one before */
        return s->taken == 0 && (s->nsteps == 0 || step >= s->steps[0]);
    }
    if (!strcmp(s->mode, "montage") && s->taken < s->nsteps && step >= s->steps[s->taken]) {
        *slot = s->taken;
        return true;
    }
    return false;
}

static void drop_shot(shot *sh)
{
    physarum_flux_frame_t_destroy(sh->frame);
    if (sh->stimuli)
        physarum_stimuli_t_destroy(sh->stimuli);
    if (sh->blobs)
        physarum_blobs_t_destroy(sh->blobs);
    *sh = (shot){NULL, NULL, NULL};
}

static void on_frame(snap *s, const physarum_flux_frame_t *f)
{
    if (f->kind != 0)
        return;
    int slot;
    if (s->last)
        physarum_flux_frame_t_destroy(s->last);
    s->last = physarum_flux_frame_t_copy(f);
    if (wanted(s, f->step, &slot)) {
        shot *sh = &s->shots[slot];
        if (slot < s->taken)
            drop_shot(sh), s->taken--; /* replaced: the last frame of a log */
        sh->frame = physarum_flux_frame_t_copy(f);
        sh->stimuli = s->stimuli ? physarum_stimuli_t_copy(s->stimuli) : NULL;
        sh->blobs = s->blobs ? physarum_blobs_t_copy(s->blobs) : NULL;
        s->taken++;
    }
    if (!strcmp(s->mode, "frame"))
        s->done = s->taken == 1 && !(s->log && s->nsteps == 0);
    else if (!strcmp(s->mode, "montage"))
        s->done = s->taken == s->nsteps;
    else
        s->done = s->until >= 0 && f->step >= s->until;
}

static void on_blobs(snap *s, const physarum_blobs_t *b)
{
    if (s->blobs)
        physarum_blobs_t_destroy(s->blobs);
    s->blobs = physarum_blobs_t_copy(b);
    for (int i = 0; i < b->nblobs && s->ntrack < MAX_TRACK; i++)
        s->track[s->ntrack++] =
            (point){b->step, b->blobs[i].id, (float)b->blobs[i].cx, (float)b->blobs[i].cy};
}

static void on_stimuli(snap *s, const physarum_stimuli_t *st)
{
    if (s->stimuli)
        physarum_stimuli_t_destroy(s->stimuli);
    s->stimuli = physarum_stimuli_t_copy(st);
}

static void dispatch(snap *s, const char *channel, const void *data, size_t len)
{
    size_t pl = strlen(s->prefix);
    if (strncmp(channel, s->prefix, pl))
        return;
    const char *suffix = channel + pl;
    phc_msg m;
    if (!strcmp(suffix, "FLUX") && !phc_lcm_decode(PHC_FLUX_FRAME, data, len, &m, NULL)) {
        on_frame(s, &m.flux_frame);
        phc_lcm_release(PHC_FLUX_FRAME, &m);
    } else if (!strcmp(suffix, "BLOBS") && !phc_lcm_decode(PHC_BLOBS, data, len, &m, NULL)) {
        on_blobs(s, &m.blobs);
        phc_lcm_release(PHC_BLOBS, &m);
    } else if (!strcmp(suffix, "STIMULI") && !phc_lcm_decode(PHC_STIMULI, data, len, &m, NULL)) {
        on_stimuli(s, &m.stimuli);
        phc_lcm_release(PHC_STIMULI, &m);
    }
}

static void on_raw(const lcm_recv_buf_t *rb, const char *channel, void *user)
{
    dispatch(user, channel, rb->data, rb->data_size);
}

static volatile sig_atomic_t interrupted;

static void on_int(int sig)
{
    (void)sig;
    interrupted = 1;
}

static void progress(const snap *s, double waited)
{
    if (!s->last)
        fprintf(stderr, "physarum-snap: waiting for %sFLUX on %s (%.0f of %g s)...\n", s->prefix,
                s->url, waited, s->timeout);
    else if (s->overlay && (!s->stimuli || !s->blobs))
        fprintf(stderr, "physarum-snap: waiting for %s%s on %s (%.0f of %g s)...\n", s->prefix,
                s->stimuli ? "BLOBS" : "STIMULI", s->url, waited, s->timeout);
    else
        fprintf(stderr, "physarum-snap: %d of the frames asked for; at step %lld (%.0f of %g s)\n",
                s->taken, (long long)s->last->step, waited, s->timeout);
}

static int read_live(snap *s)
{
    lcm_t *lcm = lcm_create(s->url);
    if (!lcm) {
        fprintf(stderr,
                "physarum-snap: LCM could not start on %s (run through "
                "clients/physarum-netns)\n",
                s->url);
        return 3;
    }
    char re[96];
    snprintf(re, sizeof re, "%s.*", s->prefix);
    lcm_subscribe(lcm, re, on_raw, s);
    signal(SIGINT, on_int);
    struct timespec t0, t;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (int ticks = 0; !s->done && !interrupted; ticks++) {
        clock_gettime(CLOCK_MONOTONIC, &t);
        double waited = (t.tv_sec - t0.tv_sec) + (t.tv_nsec - t0.tv_nsec) * 1e-9;
        if (waited > s->timeout)
            break;
        /* Silence looks like a hang: say what is awaited, every 5 s until it comes. */
        if (ticks % 50 == 20)
            progress(s, waited);
        lcm_handle_timeout(lcm, 100);
    }
    lcm_destroy(lcm);
    return 0;
}

static int read_log(snap *s)
{
    lcm_eventlog_t *log = lcm_eventlog_create(s->log, "r");
    if (!log) {
        fprintf(stderr, "physarum-snap: cannot read the log '%s'\n", s->log);
        return 3;
    }
    lcm_eventlog_event_t *ev;
    while (!s->done && (ev = lcm_eventlog_read_next_event(log))) {
        dispatch(s, ev->channel, ev->data, ev->datalen > 0 ? (size_t)ev->datalen : 0);
        lcm_eventlog_free_event(ev);
    }
    lcm_eventlog_destroy(log);
    return 0;
}

/* ---- output -------------------------------------------------------------------------- */

/* arena_mismatch: --arena is not the run's arena when its size is not the lattice the
 * frames show (published frames cover the whole lattice); its walls would be drawn in
 * the wrong places. */
static bool arena_mismatch(const snap *s, const physarum_flux_frame_t *f)
{
    if (!s->arena || f->crop_x0 != 0 || f->crop_y0 != 0)
        return false;
    if (arena_width(s->arena) == f->crop_width && arena_height(s->arena) == f->crop_height)
        return false;
    fprintf(stderr,
            "physarum-snap: --arena is %d x %d cells, but the run's lattice is %d x %d: "
            "not this run's arena\n",
            arena_width(s->arena), arena_height(s->arena), f->crop_width, f->crop_height);
    return true;
}

/* off_by returns how many steps panel i's frame lies after the step asked for (0 = the
 * exact step; montage only). */
static int64_t off_by(const snap *s, int i)
{
    if (strcmp(s->mode, "montage"))
        return 0;
    return s->shots[i].frame->step - s->steps[i];
}

/* report_off says which panels are not at their step, and how to get exact ones. */
static void report_off(const snap *s, int n)
{
    bool any = false;
    for (int i = 0; i < n; i++) {
        int64_t d = off_by(s, i);
        if (d != 0)
            fprintf(stderr, "physarum-snap: panel %d: asked step %lld, got %lld (%+lld steps)\n",
                    i + 1, (long long)s->steps[i], (long long)s->shots[i].frame->step,
                    (long long)d);
        any |= d != 0;
    }
    if (any)
        fprintf(stderr, "physarum-snap: for exact steps, publish them: physarum-ctl telemetry "
                        "--frame_every N (README \"Exact steps\")\n");
}

static int output(snap *s)
{
    int n = !strcmp(s->mode, "montage") ? s->nsteps : 1;
    if (!strcmp(s->mode, "trajectory")) {
        if (!s->last)
            goto missing;
        s->shots[0] = (shot){s->last, NULL, NULL};
    } else if (s->taken < n) {
        goto missing;
    }
    if (arena_mismatch(s, s->shots[0].frame))
        return 2;
    int fw = s->shots[0].frame->width * s->scale, fh = s->shots[0].frame->height * s->scale;
    int gap = n > 1 ? 4 : 0;
    canvas c = {fw * n + gap * (n - 1), fh, NULL};
    if (!(c.rgb = malloc((size_t)c.w * c.h * 3))) {
        fprintf(stderr, "physarum-snap: no memory for a %d x %d picture\n", c.w, c.h);
        return 3;
    }
    memset(c.rgb, 255, (size_t)c.w * c.h * 3);
    for (int i = 0; i < n; i++) {
        shot sh = s->shots[i];
        if (sh.frame->width * s->scale != fw || sh.frame->height * s->scale != fh)
            continue; /* a frame of another size (a reset to another arena): leave blank */
        if (!strcmp(s->mode, "trajectory")) {
            bool keep = s->overlay;
            s->overlay = false;
            render(&c, s, &sh, 0);
            s->overlay = keep;
            draw_track(&c, s, sh.frame);
        } else {
            render(&c, s, &sh, i * (fw + gap));
        }
    }
    int rc = write_png(s->out, &c);
    free(c.rgb);
    report_off(s, n);
    if (rc) {
        fprintf(stderr, "physarum-snap: cannot write '%s'\n", s->out);
        return 3;
    }
    printf("{\"out\":\"%s\",\"width\":%d,\"height\":%d,\"frames\":%d,\"steps\":[", s->out, c.w, c.h,
           n);
    for (int i = 0; i < n; i++)
        printf("%s%lld", i ? "," : "", (long long)s->shots[i].frame->step);
    printf("],\"off\":[");
    for (int i = 0; i < n; i++)
        printf("%s%lld", i ? "," : "", (long long)off_by(s, i));
    printf("],\"track_points\":%d}\n", s->ntrack);
    return 0;
missing:
    fprintf(stderr, "physarum-snap: the frames asked for never came (%d of %d)\n", s->taken, n);
    return 1;
}

static void usage(FILE *f)
{
    fprintf(
        f,
        "usage: physarum-snap frame|montage|trajectory --out F.png [--step N] [--steps A,B,...]\n"
        "       [--until N] [--log FILE | --lcm-url U] [--prefix P] [--scale K]\n"
        "       [--no-overlay] [--timeout S] [--arena IMAGE]\n");
}

static int parse(int argc, char **argv, snap *s)
{
    if (argc < 2 ||
        (strcmp(argv[1], "frame") && strcmp(argv[1], "montage") && strcmp(argv[1], "trajectory"))) {
        usage(stderr);
        return -1;
    }
    s->mode = argv[1];
    for (int i = 2; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--no-overlay")) {
            s->overlay = false;
            continue;
        }
        if (!v) {
            fprintf(stderr, "physarum-snap: %s needs a value\n", a);
            return -1;
        }
        i++;
        char *end = NULL;
        if (!strcmp(a, "--out"))
            s->out = v;
        else if (!strcmp(a, "--log"))
            s->log = v;
        else if (!strcmp(a, "--lcm-url"))
            s->url = v;
        else if (!strcmp(a, "--prefix"))
            s->prefix = v;
        else if (!strcmp(a, "--arena")) {
            ph_msg msg;
            if (!(s->arena = arena_load(v, &msg))) {
                fprintf(stderr, "physarum-snap: --arena: %s\n", msg.text);
                return -1;
            }
        } else if (!strcmp(a, "--scale") && (s->scale = (int)strtol(v, &end, 10), !*end) &&
                   s->scale >= 1 && s->scale <= 16)
            ;
        else if (!strcmp(a, "--timeout") && (s->timeout = strtod(v, &end), !*end) && s->timeout > 0)
            ;
        else if (!strcmp(a, "--until") && (s->until = strtoll(v, &end, 10), !*end) && s->until >= 0)
            ;
        else if (!strcmp(a, "--step") || !strcmp(a, "--steps")) {
            for (const char *p = v; *p && s->nsteps < MAX_SHOTS;) {
                s->steps[s->nsteps++] = strtoll(p, &end, 10);
                if (end == p || (*end && *end != ',')) {
                    fprintf(stderr, "physarum-snap: %s needs steps like 100,500,900\n", a);
                    return -1;
                }
                p = *end ? end + 1 : end;
            }
        } else {
            fprintf(stderr, "physarum-snap: bad option or value: %s %s\n", a, v);
            return -1;
        }
    }
    if (!s->out || (!strcmp(s->mode, "montage") && s->nsteps < 1)) {
        fprintf(stderr, "physarum-snap: --out is required; montage needs --steps\n");
        return -1;
    }
    size_t n = strlen(s->out);
    if (n < 4 || strcasecmp(s->out + n - 4, ".png")) {
        /* PNG bytes under a .jpg name would only mislead whoever opens the file. */
        fprintf(stderr, "physarum-snap: --out %s: physarum-snap writes PNG only: name it .png\n",
                s->out);
        return -1;
    }
    return 0;
}

/* release frees every message the run kept. */
static void release(snap *s)
{
    for (int i = 0; i < s->taken && i < MAX_SHOTS; i++)
        drop_shot(&s->shots[i]);
    if (s->last)
        physarum_flux_frame_t_destroy(s->last);
    if (s->stimuli)
        physarum_stimuli_t_destroy(s->stimuli);
    if (s->blobs)
        physarum_blobs_t_destroy(s->blobs);
    free(s->track);
    arena_destroy(s->arena);
}

int main(int argc, char **argv)
{
    snap s = {.url = "udpm://239.255.76.67:7667?ttl=0",
              .prefix = "PHYSARUM_",
              .scale = 3,
              .overlay = true,
              .timeout = 20,
              .until = -1};
    if (parse(argc, argv, &s))
        return 2;
    s.track = calloc(MAX_TRACK, sizeof *s.track);
    int rc = s.log ? read_log(&s) : read_live(&s);
    if (!rc)
        rc = output(&s);
    release(&s);
    return rc;
}
