/* snap.c - physarum-snap: PNG pictures of a run, live from LCM or from an lcm-logger log.
 *
 *   physarum-snap frame      --out F.png [--step N]         one picture (from a log without
 *                                                            --step: its last frame)
 *   physarum-snap montage    --out F.png --steps A,B,C...   the frames at those steps, side by side
 *                                                            (the first at or after each; how
 *                                                            far off is reported: "off")
 *   physarum-snap trajectory --out F.png [--until N]        blob centroids over time on the arena
 *                [--goal X,Y | --waypoints X1,Y1:X2,Y2:...]   and the goal steer was given
 * Common: [--log FILE | --lcm-url U] [--prefix P] [--scale K] [--no-overlay] [--timeout S]
 *         [--arena IMAGE]   draw the walls of the run's arena image
 *         [--label [step|time]]   the step (and the time) on each panel
 *
 * The flux is drawn as the paper shows it: inverted greyscale (dark = more flux), scaled
 * up by K without blur, with contrast stretched so the 99.5th percentile of the frame's
 * non-zero pixels is black. Overlays: lights as translucent yellow regions, attractants as
 * red discs, blobs as a blue cross at the centroid with their id; lines, markers and
 * text are sized by K (draw.c). A trajectory is each blob's path coloured by time, blue
 * to red, from a green disc at its start to an orange square at its end, with the
 * goal and waypoints as purple rings and the stimuli as outlines. Exit: 0 written, 1 the
 * requested frames never came, 2 bad usage (also --out not .png, or an --arena of
 * another size than the run's lattice), 3 no LCM or unreadable log. Live, it says what it
 * is still waiting for every 5 s (default --timeout 20 s).
 * Live or logged, every message is checked by phc_lcm_decode before it is used: anyone
 * on the multicast group can publish on the channels, and a log holds what they sent.
 */
#include "arena.h"
#include "draw.h"
#include "phc.h"

#include "physarum_blobs_t.h"
#include "physarum_flux_frame_t.h"
#include "physarum_stimuli_t.h"

#include <errno.h>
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
#define MAX_GOALS 64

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
    int label;                           /* --label: 0 none, 1 the step, 2 step and time */
    double gx[MAX_GOALS], gy[MAX_GOALS]; /* --goal, --waypoints: cells; the last is the goal */
    int ngoals;
    /* state */
    physarum_stimuli_t *stimuli;
    physarum_blobs_t *blobs;
    physarum_flux_frame_t *last;
    shot shots[MAX_SHOTS];
    int taken;
    point *track;
    int ntrack;
    int64_t utime0; /* the first frame's utime: --label time counts from it; 0 = none yet */
    bool done;
} snap;

/* ---- drawing ------------------------------------------------------------------------- */

typedef draw_canvas canvas;

static const draw_rgb BLUE = {0, 0, 255}, LIGHT = {255, 210, 0}, ATTRACT = {220, 0, 0},
                      START = {0, 170, 0}, END = {240, 120, 0}, GOAL = {110, 0, 160},
                      BORDER = {150, 150, 150}, WALL = {120, 120, 140};

/* unit returns the width in pixels of overlay lines and font dots at output scale k. */
static int unit(int k)
{
    return (k + 1) / 2;
}

typedef struct {
    double x0, y0, ds, k; /* lattice -> pixel: (v - origin) / downsample * k */
    int u;                /* overlay line width and font dot, pixels (unit) */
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

/* The stimuli's masks: a message may hold up to the daemon's max_stimuli (1,024 by
 * default, 64 vertices each), and anyone can send one. Tested pixel by pixel, five times
 * over for the outline, each polygon cost 0.1 s at 200x200 and 50 of them 5.4 s; now a
 * polygon is filled row by row from its edges' crossings (the same test, the same
 * arithmetic, so the same pixels) within its bounding box, once, and at most
 * SNAP_MAX_STIMULI are drawn. */
#define SNAP_MAX_STIMULI 1024

typedef struct {
    int w, h, pad; /* the canvas, and the margin around it (the outline's reach) */
    uint8_t *in;   /* (w + 2 pad) x (h + 2 pad), 1 inside */
} stim_mask;

static double lattice_x(const mapping *m, int x)
{
    return m->x0 + (x + 0.5) / m->k * m->ds - 0.5;
}

static double lattice_y(const mapping *m, int y)
{
    return m->y0 + (y + 0.5) / m->k * m->ds - 0.5;
}

static int cmp_double(const void *a, const void *b)
{
    double p = *(const double *)a, q = *(const double *)b;
    return (p > q) - (p < q);
}

/* polygon_row marks row y's pixels [x0, x1) inside polygon s: an odd count of edge
 * crossings right of the pixel, as inside_stim counts them. */
static void polygon_row(const mapping *m, const physarum_stimulus_t *s, int y, int x0, int x1,
                        uint8_t *row)
{
    double ly = lattice_y(m, y), cross[PHC_MAX_VERTICES] = {0};
    int n = 0; /* decoding keeps nverts at most PHC_MAX_VERTICES (phc_lcm.c) */
    for (int i = 0, j = s->nverts - 1; i < s->nverts && n < PHC_MAX_VERTICES; j = i++)
        if ((s->vy[i] > ly) != (s->vy[j] > ly))
            cross[n++] = (s->vx[j] - s->vx[i]) * (ly - s->vy[i]) / (s->vy[j] - s->vy[i]) + s->vx[i];
    qsort(cross, (size_t)n, sizeof *cross, cmp_double);
    int right = n, k = 0; /* crossings right of the pixel: those not yet passed */
    for (int x = x0; x < x1; x++) {
        double lx = lattice_x(m, x);
        while (k < n && !(lx < cross[k]))
            k++, right--;
        row[x] = right & 1;
    }
}

/* stim_box gives the canvas pixels [x0, x1) x [y0, y1) outside which s holds no pixel. */
static void stim_box(const mapping *m, const physarum_stimulus_t *s, const stim_mask *k, int *x0,
                     int *y0, int *x1, int *y1)
{
    double lo_x = s->x - s->r - 1, hi_x = s->x + s->r + 1, lo_y = s->y - s->r - 1, hi_y = s->y + s->r + 1;
    if (!strcmp(s->shape, "rect"))
        lo_x = s->x, hi_x = s->x + s->w, lo_y = s->y, hi_y = s->y + s->h;
    else if (!strcmp(s->shape, "point")) /* the cells within 1 of its rounded cell */
        lo_x = round(s->x) - 1.5, hi_x = round(s->x) + 1.5, lo_y = round(s->y) - 1.5,
        hi_y = round(s->y) + 1.5;
    else if (!strcmp(s->shape, "polygon"))
        for (int i = 0; i < s->nverts; i++) {
            lo_x = i ? fmin(lo_x, s->vx[i]) : s->vx[i], hi_x = i ? fmax(hi_x, s->vx[i]) : s->vx[i];
            lo_y = i ? fmin(lo_y, s->vy[i]) : s->vy[i], hi_y = i ? fmax(hi_y, s->vy[i]) : s->vy[i];
        }
    double a = floor(px(m, lo_x, m->x0)) - 2, b = ceil(px(m, hi_x, m->x0)) + 2;
    double c = floor(px(m, lo_y, m->y0)) - 2, d = ceil(px(m, hi_y, m->y0)) + 2;
    *x0 = (int)fmax(-k->pad, a), *x1 = (int)fmin(k->w + k->pad, fmax(a, b));
    *y0 = (int)fmax(-k->pad, c), *y1 = (int)fmin(k->h + k->pad, fmax(c, d));
}

/* fill_mask marks the pixels of s in its box [x0, x1) x [y0, y1), the margin included
 * (the rest of the mask is 0); clear_mask empties the box again. */
static void fill_mask(const mapping *m, const physarum_stimulus_t *s, stim_mask *k, int x0,
                      int y0, int x1, int y1)
{
    bool polygon = !strcmp(s->shape, "polygon");
    for (int y = y0; y < y1; y++) {
        uint8_t *row = k->in + (size_t)(y + k->pad) * (k->w + 2 * k->pad) + k->pad; /* row[x] */
        if (polygon)
            polygon_row(m, s, y, x0, x1, row);
        else
            for (int x = x0; x < x1; x++)
                row[x] = inside_stim(s, lattice_x(m, x), lattice_y(m, y));
    }
}

static void clear_mask(stim_mask *k, int x0, int y0, int x1, int y1)
{
    for (int y = y0; y < y1 && x1 > x0; y++)
        memset(k->in + (size_t)(y + k->pad) * (k->w + 2 * k->pad) + k->pad + x0, 0,
               (size_t)(x1 - x0));
}

static bool mask_at(const stim_mask *k, int x, int y)
{
    return k->in[(size_t)(y + k->pad) * (k->w + 2 * k->pad) + (x + k->pad)];
}

/* draw_stimuli fills each stimulus (translucent, if fill) and outlines it, u wide: a pixel
 * is on the outline when a pixel u away in x or y is outside. */
static void draw_stimuli(canvas *c, const mapping *m, const physarum_stimuli_t *st, bool fill)
{
    stim_mask k = {c->w, c->h, m->u, NULL};
    int n = st ? (st->count < SNAP_MAX_STIMULI ? st->count : SNAP_MAX_STIMULI) : 0;
    if (n && !(k.in = calloc((size_t)(c->w + 2 * k.pad), (size_t)(c->h + 2 * k.pad))))
        return;
    for (int i = 0; i < n; i++) {
        const physarum_stimulus_t *s = &st->items[i];
        bool light = !strcmp(s->kind, "light");
        draw_rgb col = light ? LIGHT : ATTRACT;
        int u = m->u, x0, y0, x1, y1;
        stim_box(m, s, &k, &x0, &y0, &x1, &y1);
        fill_mask(m, s, &k, x0, y0, x1, y1);
        for (int y = y0 < 0 ? 0 : y0; y < y1 && y < c->h; y++)
            for (int x = x0 < 0 ? 0 : x0; x < x1 && x < c->w; x++) {
                if (!mask_at(&k, x, y))
                    continue;
                if (!mask_at(&k, x - u, y) || !mask_at(&k, x + u, y) || !mask_at(&k, x, y - u) ||
                    !mask_at(&k, x, y + u))
                    draw_put(c, x, y, col, 1);
                else if (fill)
                    draw_put(c, x, y, col, light ? 0.35 : 0.8);
            }
        clear_mask(&k, x0, y0, x1, y1);
    }
    free(k.in);
}

static void draw_walls(canvas *c, const mapping *m, const arena_t *a)
{
    for (int y = 0; a && y < c->h; y++)
        for (int x = 0; x < c->w; x++) {
            int lx = (int)floor(m->x0 + (x + 0.5) / m->k * m->ds);
            int ly = (int)floor(m->y0 + (y + 0.5) / m->k * m->ds);
            if (lx < arena_width(a) && ly < arena_height(a) && arena_at(a, lx, ly) == ARENA_WALL)
                draw_put(c, x, y, WALL, 1);
        }
}

static void draw_blobs(canvas *c, const mapping *m, const physarum_blobs_t *b)
{
    int u = m->u;
    for (int i = 0; b && i < b->nblobs; i++) {
        /* phc_lcm_decode keeps centroids finite and on a lattice: the casts are defined. */
        int x = (int)px(m, b->blobs[i].cx, m->x0), y = (int)px(m, b->blobs[i].cy, m->y0);
        int lo = x - (u - 1) / 2, top = y - (u - 1) / 2;
        draw_rect(c, x - 4 * u, top, 8 * u + 1, u, BLUE);
        draw_rect(c, lo, y - 4 * u, u, 8 * u + 1, BLUE);
        char id[12];
        snprintf(id, sizeof id, "%d", b->blobs[i].id);
        draw_text(c, x + 3 * u, y + 3 * u, id, u, (draw_rgb){0, 0, 200});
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
    mapping m = {f->crop_x0, f->crop_y0, f->downsample, s->scale, unit(s->scale)};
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
        draw_stimuli(&win, &m, sh->stimuli, true);
        draw_blobs(&win, &m, sh->blobs);
    }
    for (int y = 0; y < win.h; y++)
        memcpy(c->rgb + 3 * ((size_t)y * c->w + ox), win.rgb + y * row, row);
    free(win.rgb);
}

static int by_id_then_step(const void *a, const void *b)
{
    const point *p = a, *q = b;
    if (p->id != q->id)
        return p->id < q->id ? -1 : 1;
    return (p->step > q->step) - (p->step < q->step);
}

/* time_colour is blue at the track's first step, red at its last. */
static draw_rgb time_colour(int64_t step, int64_t first, int64_t last)
{
    double f = last > first ? (double)(step - first) / (double)(last - first) : 0;
    return (draw_rgb){(uint8_t)lround(255 * f), 0, (uint8_t)lround(255 * (1 - f))};
}

/* draw_paths draws each blob's path, sorted (by id, then step), coloured by time. */
static void draw_paths(canvas *c, const mapping *m, const point *t, int n)
{
    int64_t first = INT64_MAX, last = INT64_MIN;
    for (int i = 0; i < n; i++)
        first = t[i].step < first ? t[i].step : first, last = t[i].step > last ? t[i].step : last;
    for (int i = 0; i < n; i++) {
        const point *a = i > 0 && t[i - 1].id == t[i].id ? &t[i - 1] : &t[i], *b = &t[i];
        draw_line(c, px(m, a->x, m->x0), px(m, a->y, m->y0), px(m, b->x, m->x0), px(m, b->y, m->y0),
                  m->u, time_colour(a->step, first, last), time_colour(b->step, first, last));
    }
}

/* draw_ends marks where each blob's path starts (green disc) and ends (orange square). */
static void draw_ends(canvas *c, const mapping *m, const point *t, int n)
{
    int r = 3 * m->u;
    for (int i = 0; i < n; i++)
        if (i == 0 || t[i - 1].id != t[i].id)
            draw_disc(c, (int)px(m, t[i].x, m->x0), (int)px(m, t[i].y, m->y0), r, START);
    for (int i = 0; i < n; i++)
        if (i == n - 1 || t[i + 1].id != t[i].id)
            draw_rect(c, (int)px(m, t[i].x, m->x0) - r, (int)px(m, t[i].y, m->y0) - r, 2 * r + 1,
                      2 * r + 1, END);
}

/* draw_goals marks the waypoints as numbered rings and the goal, the last, as a ring
 * around a dot. */
static void draw_goals(canvas *c, const mapping *m, const snap *s)
{
    int u = m->u;
    for (int i = 0; i < s->ngoals; i++) {
        int x = (int)px(m, s->gx[i], m->x0), y = (int)px(m, s->gy[i], m->y0);
        draw_ring(c, x, y, 5 * u, u, GOAL);
        if (i == s->ngoals - 1) {
            draw_disc(c, x, y, u, GOAL);
        } else {
            char k[12];
            snprintf(k, sizeof k, "%d", i + 1);
            draw_text(c, x + 5 * u, y + 5 * u, k, u, GOAL);
        }
    }
}

/* draw_track draws the trajectory picture's overlays over the last frame: stimuli as
 * outlines, the paths, their ends, the goals. The track is sorted in place. */
static void draw_track(canvas *c, snap *s, const physarum_flux_frame_t *f)
{
    mapping m = {f->crop_x0, f->crop_y0, f->downsample, s->scale, unit(s->scale)};
    if (s->overlay)
        draw_stimuli(c, &m, s->stimuli, false);
    qsort(s->track, (size_t)s->ntrack, sizeof *s->track, by_id_then_step);
    draw_paths(c, &m, s->track, s->ntrack);
    draw_ends(c, &m, s->track, s->ntrack);
    draw_goals(c, &m, s);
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
    if (!s->utime0)
        s->utime0 = f->utime;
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
    ph_msg msg;
    lcm_t *lcm = phc_lcm_open(s->url, &msg);
    if (!lcm) {
        fprintf(stderr, "physarum-snap: %s (run through clients/physarum-netns)\n",
                msg.text);
        return 3;
    }
    char re[96];
    if (!phc_channel_pattern(re, sizeof re, s->prefix, ".*") || !lcm_subscribe(lcm, re, on_raw, s)) {
        fprintf(stderr, "physarum-snap: cannot subscribe to the channels of prefix '%s'\n",
                s->prefix);
        lcm_destroy(lcm);
        return 3;
    }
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

/* read_log reads the events of an lcm-logger log through phc_log (not liblcm's reader,
 * which a 51-byte log with a 2^31 - 1 data length crashed, and a FIFO or /dev/zero held
 * for ever), and says what it could not use. */
static int read_log(snap *s)
{
    ph_msg msg;
    phc_log *log = phc_log_open(s->log, &msg);
    if (!log) {
        fprintf(stderr, "physarum-snap: cannot read the log: %s\n", msg.text);
        return 3;
    }
    phc_log_event ev;
    while (!s->done && phc_log_next(log, &ev) == 1)
        dispatch(s, ev.channel, ev.data, ev.len);
    if (phc_log_skipped(log))
        fprintf(stderr, "physarum-snap: the log '%s': %ld damaged or oversized events skipped\n",
                s->log, phc_log_skipped(log));
    if (phc_log_cut(log))
        fprintf(stderr, "physarum-snap: the log '%s' ends inside an event (cut short?): its "
                        "events before that are used\n",
                s->log);
    phc_log_close(log);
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

/* draw_caption writes the panel's step (and, with --label time, the seconds since the
 * first frame) on a white box at its top-left corner, 2 units in. */
static void draw_caption(canvas *c, const snap *s, const physarum_flux_frame_t *f, int ox)
{
    char text[64];
    int n = snprintf(text, sizeof text, "STEP %lld", (long long)f->step);
    if (s->label == 2)
        snprintf(text + n, sizeof text - n, " T %.1fS", (f->utime - s->utime0) * 1e-6);
    int u = unit(s->scale);
    draw_label(c, ox + 2 * u, 2 * u, text, u, (draw_rgb){0, 0, 0});
}

/* draw_panel draws shot i at horizontal offset ox: the picture, its caption, and in a
 * montage a 1-pixel frame, so that panels of white open arena stay apart. */
static void draw_panel(canvas *c, snap *s, int i, int ox, int n)
{
    shot sh = s->shots[i];
    if (!strcmp(s->mode, "trajectory")) {
        bool keep = s->overlay;
        s->overlay = false;
        render(c, s, &sh, 0);
        s->overlay = keep;
        draw_track(c, s, sh.frame);
    } else {
        render(c, s, &sh, ox);
    }
    if (s->label)
        draw_caption(c, s, sh.frame, ox);
    if (n > 1)
        draw_frame(c, ox, 0, sh.frame->width * s->scale, c->h, 1, BORDER);
}

/* print_tracks prints each blob's first and last centroid, cells, and their steps
 * (trajectory only; the track is sorted by draw_track). */
static void print_tracks(const snap *s)
{
    printf(",\"tracks\":[");
    for (int i = 0, j; i < s->ntrack; i = j + 1) {
        for (j = i; j + 1 < s->ntrack && s->track[j + 1].id == s->track[i].id;)
            j++;
        const point *a = &s->track[i], *b = &s->track[j];
        printf("%s{\"id\":%d,\"start\":[%.3f,%.3f,%lld],\"end\":[%.3f,%.3f,%lld]}", i ? "," : "",
               a->id, a->x, a->y, (long long)a->step, b->x, b->y, (long long)b->step);
    }
    printf("]");
}

static void print_result(const snap *s, const canvas *c, int n)
{
    printf("{\"out\":\"%s\",\"width\":%d,\"height\":%d,\"frames\":%d,\"steps\":[", s->out, c->w,
           c->h, n);
    for (int i = 0; i < n; i++)
        printf("%s%lld", i ? "," : "", (long long)s->shots[i].frame->step);
    printf("],\"off\":[");
    for (int i = 0; i < n; i++)
        printf("%s%lld", i ? "," : "", (long long)off_by(s, i));
    printf("],\"track_points\":%d", s->ntrack);
    if (!strcmp(s->mode, "trajectory"))
        print_tracks(s);
    printf("}\n");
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
        const physarum_flux_frame_t *f = s->shots[i].frame;
        /* a frame of another size (a reset to another arena): leave its panel blank */
        if (f->width * s->scale == fw && f->height * s->scale == fh)
            draw_panel(&c, s, i, i * (fw + gap), n);
    }
    int rc = write_png(s->out, &c);
    free(c.rgb);
    report_off(s, n);
    if (rc) {
        fprintf(stderr, "physarum-snap: cannot write '%s'\n", s->out);
        return 3;
    }
    print_result(s, &c, n);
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
        "       [--no-overlay] [--timeout S] [--arena IMAGE] [--label [step|time]]\n"
        "       [--goal X,Y | --waypoints X1,Y1:X2,Y2:...]   (trajectory)\n"
        "  frame: one picture of the flux at --step (the next frame without it);\n"
        "  montage: a panel per --steps; trajectory: each blob's path until --until.\n"
        "  Live from LCM, or from an lcm-logger --log. Exit: 0 written, 1 the frames\n"
        "  asked for never came, 2 bad usage, 3 no LCM or an unreadable log.\n");
}

/* parse_points reads "X1,Y1:X2,Y2:..." (cells) into s's goals, as physarum-steer takes
 * them. Returns 0, or -1 when v is not such a list or holds more than MAX_GOALS points
 * (the rest was dropped unsaid, and the goal drawn was not the last point given). */
static int parse_points(const char *v, snap *s)
{
    s->ngoals = 0;
    while (*v) {
        if (s->ngoals == MAX_GOALS)
            return -1;
        char *end;
        double x = strtod(v, &end);
        if (end == v || *end != ',')
            return -1;
        v = end + 1;
        double y = strtod(v, &end);
        if (end == v || !isfinite(x) || !isfinite(y) || fabs(x) > 1e6 || fabs(y) > 1e6)
            return -1;
        s->gx[s->ngoals] = x, s->gy[s->ngoals] = y, s->ngoals++;
        v = *end == ':' ? end + 1 : end;
        if (*end && *end != ':')
            return -1;
    }
    return s->ngoals ? 0 : -1;
}

/* parse_steps appends the steps "A,B,C" to s's: -1 when v is not such a list, holds a
 * step below 0 or beyond int64, or takes s past MAX_SHOTS (steps past it were dropped
 * unsaid: a montage of 41 steps came out as 32 panels, exit 0). */
static int parse_steps(const char *v, snap *s)
{
    for (const char *p = v;;) {
        char *end;
        errno = 0;
        long long step = strtoll(p, &end, 10);
        if (end == p || errno || step < 0 || (*end && *end != ',') || s->nsteps == MAX_SHOTS)
            return -1;
        s->steps[s->nsteps++] = step;
        if (!*end)
            return 0;
        p = end + 1;
    }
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
        if (!strcmp(a, "--label")) { /* its value is optional: step (the default) or time */
            bool given = v && (!strcmp(v, "step") || !strcmp(v, "time"));
            s->label = given && !strcmp(v, "time") ? 2 : 1;
            i += given;
            continue;
        }
        if (phc_missing_value("physarum-snap", a, v))
            return -1;
        i++;
        char *end = NULL;
        if (!strcmp(a, "--out"))
            s->out = v;
        else if (!strcmp(a, "--log"))
            s->log = v;
        else if (!strcmp(a, "--lcm-url"))
            s->url = v;
        else if (!strcmp(a, "--prefix") && phc_prefix_ok(v))
            s->prefix = v;
        else if (!strcmp(a, "--prefix")) {
            fprintf(stderr, "physarum-snap: --prefix is a daemon's: at most %d printable "
                            "characters\n", PHC_PREFIX_MAX);
            return -1;
        }
        else if (!strcmp(a, "--arena")) {
            ph_msg msg;
            if (!(s->arena = arena_load(v, &msg))) {
                fprintf(stderr, "physarum-snap: --arena: %s\n", msg.text);
                return -1;
            }
        } else if (!strcmp(a, "--goal") || !strcmp(a, "--waypoints")) {
            if (parse_points(v, s)) {
                fprintf(stderr, "physarum-snap: %s needs points like 120,60:150,140 (at most %d)\n",
                        a, MAX_GOALS);
                return -1;
            }
        } else if (!strcmp(a, "--scale")) {
            /* checked as the long strtol gives: cast to int first, 4294967299 was 3 */
            long k = strtol(v, &end, 10);
            if (end == v || *end || k < 1 || k > 16) {
                fprintf(stderr, "physarum-snap: --scale needs a whole number in [1, 16], got '%s'\n",
                        v);
                return -1;
            }
            s->scale = (int)k;
        }
        else if (!strcmp(a, "--timeout") && (s->timeout = strtod(v, &end), !*end) && s->timeout > 0)
            ;
        else if (!strcmp(a, "--until") && (s->until = strtoll(v, &end, 10), !*end) && s->until >= 0)
            ;
        else if (!strcmp(a, "--step") || !strcmp(a, "--steps")) {
            if (parse_steps(v, s)) {
                fprintf(stderr, "physarum-snap: %s needs steps like 100,500,900: whole numbers "
                                "from 0, at most %d\n",
                        a, MAX_SHOTS);
                return -1;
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
    if (argc == 2 && (!strcmp(argv[1], "--help") || !strcmp(argv[1], "-h"))) {
        usage(stdout);
        return 0;
    }
    if (parse(argc, argv, &s))
        return 2;
    s.track = calloc(MAX_TRACK, sizeof *s.track);
    int rc = s.log ? read_log(&s) : read_live(&s);
    if (!rc)
        rc = output(&s);
    release(&s);
    return rc;
}
