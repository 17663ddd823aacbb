/* tele.c - publishing the collective over LCM with the generated physarum_* types. */
#include "tele.h"

#include "frame.h"
#include "log.h"
#include "persist.h"

#include "physarum_blobs_t.h"
#include "physarum_event_t.h"
#include "physarum_flux_frame_t.h"
#include "physarum_status_t.h"
#include "physarum_stimuli_t.h"

#include <lcm/lcm.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/time.h>

struct tele {
    lcm_t *lcm;
    const cfg_t *cfg;
    char prefix[32];
    tele_stats stats;
    uint8_t *frame; /* pixel buffer of frame_cap bytes; grows when a client asks */
    size_t frame_cap;
};

static int64_t utime_now(void)
{
    struct timeval tv;
    gettimeofday(&tv, NULL);
    return (int64_t)tv.tv_sec * 1000000 + tv.tv_usec;
}

tele_t *tele_create(const cfg_t *cfg, ph_msg *msg)
{
    tele_t *t = calloc(1, sizeof *t);
    if (!t) {
        ph_fail(msg, PH_ENOMEM, "no memory for telemetry");
        return NULL;
    }
    t->cfg = cfg;
    snprintf(t->prefix, sizeof t->prefix, "%s", cfg->prefix);
    t->frame = malloc(cfg->live.frame_max_bytes);
    t->frame_cap = cfg->live.frame_max_bytes;
    t->lcm = t->frame ? lcm_create(cfg->lcm_url) : NULL;
    if (!t->lcm) {
        ph_fail(msg, PH_EIO,
                "LCM could not start on '%s' (for udpm a multicast route is needed: see "
                "README \"Running\", Telemetry needs a multicast route; or set telemetry.required to false to run without)",
                cfg->lcm_url);
        tele_destroy(t);
        return NULL;
    }
    return t;
}

void tele_destroy(tele_t *t)
{
    if (!t)
        return;
    if (t->lcm)
        lcm_destroy(t->lcm);
    free(t->frame);
    free(t);
}

void tele_channel(const tele_t *t, const char *suffix, char *out, size_t cap)
{
    snprintf(out, cap, "%s%s", t->prefix, suffix);
}

static void count(tele_t *t, int rc)
{
    if (rc == 0)
        t->stats.sent++;
    else
        t->stats.errors++;
}

tele_stats tele_get_stats(const tele_t *t)
{
    return t->stats;
}

/* LCM's generated types declare strings `char *` and arrays `T *`, though publishing only
 * reads them. What a message describes is const here (the core's blobs and stimuli, the
 * callers' strings), so a message points into copies made for it, never into that data
 * through a cast. copy_text and copy_nums append to such a copy and advance its cursor. */
static char *copy_text(char **cursor, const char *s)
{
    size_t n = strlen(s) + 1;
    char *out = memcpy(*cursor, s, n);
    *cursor += n;
    return out;
}

static double *copy_nums(double **cursor, const double *v, int n)
{
    double *out = *cursor;
    if (n > 0)
        memcpy(out, v, (size_t)n * sizeof *v);
    *cursor += n;
    return out;
}

/* fill_blob fills o from b; absorbed holds BLOB_MAX_ABSORBED ids for it. */
static void fill_blob(physarum_blob_t *o, const blob_desc *b, int32_t *absorbed)
{
    o->id = (int32_t)b->id, o->parent = (int32_t)b->parent;
    o->count = (int32_t)b->count, o->area = (int32_t)b->area;
    o->cx = b->cx, o->cy = b->cy;
    o->x0 = b->x0, o->y0 = b->y0, o->x1 = b->x1, o->y1 = b->y1;
    o->orientation = b->orientation, o->eccentricity = b->eccentricity;
    o->major = b->major, o->minor = b->minor, o->circularity = b->circularity;
    o->mean_flux = b->mean_flux, o->vx = b->vx, o->vy = b->vy;
    o->born = (int64_t)b->born, o->lineage_step = (int64_t)b->lineage_step;
    o->nabsorbed = (int32_t)(b->nabsorbed < BLOB_MAX_ABSORBED ? b->nabsorbed : BLOB_MAX_ABSORBED);
    for (int32_t k = 0; k < o->nabsorbed; k++)
        absorbed[k] = (int32_t)b->absorbed[k]; /* ids stay below 2^31 */
    o->absorbed = absorbed;
}

void tele_blobs(tele_t *t, physd *d)
{
    const blob_tracker *bt = world_blobs(d->world);
    uint32_t n = blob_count(bt);
    physarum_blob_t *items = calloc(n ? n : 1, sizeof *items);
    int32_t *absorbed = calloc((size_t)(n ? n : 1) * BLOB_MAX_ABSORBED, sizeof *absorbed);
    if (!items || !absorbed) {
        free(items), free(absorbed);
        t->stats.errors++;
        return;
    }
    /* Every particle is in a blob or a stray: the count of the step analysed, which an
     * analysis on its own thread publishes a few steps later (world_blobs_soon). */
    uint32_t particles = blob_strays(bt);
    for (uint32_t i = 0; i < n; i++) {
        fill_blob(&items[i], blob_at(bt, i), absorbed + (size_t)i * BLOB_MAX_ABSORBED);
        particles += blob_at(bt, i)->count;
    }
    physarum_blobs_t m = {utime_now(),
                          (int64_t)blob_step(bt),
                          (int32_t)particles,
                          (int32_t)blob_strays(bt),
                          (int32_t)n,
                          items};
    char ch[64];
    tele_channel(t, "BLOBS", ch, sizeof ch);
    count(t, physarum_blobs_t_publish(t->lcm, ch, &m));
    free(items);
    free(absorbed);
}

#define MAX_DOWNSAMPLE 64

static size_t frame_bytes(int w, int h, int f)
{
    return (size_t)((w + f - 1) / f) * (size_t)((h + f - 1) / f);
}

int tele_frame_downsample(const cfg_t *cfg, int w, int h)
{
    if (cfg->live.frame_downsample)
        return (int)cfg->live.frame_downsample;
    int f = 1;
    while (f < MAX_DOWNSAMPLE && frame_bytes(w, h, f) > cfg->live.frame_max_bytes)
        f++;
    return f;
}

const char *tele_frame_misfit(int w, int h, uint32_t max_bytes, uint32_t downsample, char *why,
                              size_t cap)
{
    int f = downsample ? (int)downsample : MAX_DOWNSAMPLE;
    size_t n = frame_bytes(w, h, f);
    if (n <= max_bytes)
        return NULL;
    snprintf(why, cap, "a %dx%d lattice downsampled by %d is a %zu-byte frame, more than "
             "frame_max_bytes %u: no flux frame could ever be published", w, h, f, n, max_bytes);
    return downsample ? "frame_downsample" : "frame_max_bytes";
}

void tele_frame(tele_t *t, physd *d)
{
    sim_view v = sim_get_view(world_sim(d->world));
    frame_spec fs = frame_default_spec();
    fs.downsample = tele_frame_downsample(t->cfg, v.w, v.h);
    frame_info fi;
    ph_msg m;
    if (t->cfg->live.frame_max_bytes > t->frame_cap) { /* the telemetry command raised it */
        uint8_t *bigger = realloc(t->frame, t->cfg->live.frame_max_bytes);
        if (!bigger) {
            t->stats.errors++;
            return;
        }
        t->frame = bigger, t->frame_cap = t->cfg->live.frame_max_bytes;
    }
    if (frame_render(&v, &fs, t->frame, t->cfg->live.frame_max_bytes, &fi, &m) != PH_OK) {
        /* A configured downsample too small for frame_max_bytes: skip, and say so once. */
        if (!t->stats.frames_skipped++)
            log_warn("flux frames skipped: %s", m.text);
        return;
    }
    physarum_flux_frame_t f = {utime_now(),
                               (int64_t)v.step,
                               0,
                               fi.x0,
                               fi.y0,
                               fi.w,
                               fi.h,
                               fs.downsample,
                               fi.out_w,
                               fi.out_h,
                               fi.scale,
                               fs.auto_scale,
                               fi.out_w * fi.out_h,
                               t->frame};
    char ch[64];
    tele_channel(t, "FLUX", ch, sizeof ch);
    count(t, physarum_flux_frame_t_publish(t->lcm, ch, &f));
}

static const char *stim_kind_name(const stim_t *s)
{
    return s->kind == STIM_LIGHT ? "light" : "attract";
}

static int stim_vertices(const stim_t *s)
{
    return s->shape.kind == SHAPE_POLYGON ? s->shape.nverts : 0;
}

/* stim_text_bytes is what fill_stimulus copies to the text cursor for s. */
static size_t stim_text_bytes(const stim_t *s)
{
    size_t names = strlen(stim_kind_name(s)) + strlen(shape_kind_name(s->shape.kind));
    return names + strlen(s->owner) + 3; /* three strings, each with its NUL */
}

/* fill_stimulus fills o from s, copying its strings and vertices (stim_text_bytes and
 * 2 stim_vertices) to the cursors. */
static void fill_stimulus(physarum_stimulus_t *o, const stim_t *s, char **text, double **nums)
{
    memset(o, 0, sizeof *o);
    o->id = (int32_t)s->id;
    o->kind = copy_text(text, stim_kind_name(s));
    o->shape = copy_text(text, shape_kind_name(s->shape.kind));
    o->x = s->shape.x, o->y = s->shape.y, o->w = s->shape.w, o->h = s->shape.h;
    o->r = s->shape.r;
    o->nverts = stim_vertices(s);
    o->vx = copy_nums(nums, s->shape.vx, o->nverts);
    o->vy = copy_nums(nums, s->shape.vy, o->nverts);
    o->value = s->value, o->covered = s->covered, o->capacity = s->capacity;
    o->remaining = s->remaining, o->is_covered = s->is_covered, o->weight = s->weight;
    o->placed = (int64_t)s->placed, o->expires = (int64_t)s->expires;
    o->owner = copy_text(text, s->owner);
}

size_t tele_stimuli(tele_t *t, physd *d)
{
    const stim_store *ss = sim_stimuli(world_sim(d->world));
    uint32_t n = stim_count(ss);
    size_t text_bytes = 1, vertices = 1;
    for (uint32_t i = 0; i < n; i++) {
        text_bytes += stim_text_bytes(stim_at(ss, i));
        vertices += 2 * (size_t)stim_vertices(stim_at(ss, i));
    }
    physarum_stimulus_t *items = calloc(n ? n : 1, sizeof *items);
    char *text = malloc(text_bytes), *tc = text;
    double *nums = malloc(vertices * sizeof *nums), *nc = nums;
    if (!items || !text || !nums) {
        free(items), free(text), free(nums);
        t->stats.errors++;
        return 0;
    }
    for (uint32_t i = 0; i < n; i++)
        fill_stimulus(&items[i], stim_at(ss, i), &tc, &nc);
    physarum_stimuli_t m = {utime_now(), (int64_t)sim_step_count(world_sim(d->world)), (int32_t)n,
                            items};
    char ch[64];
    tele_channel(t, "STIMULI", ch, sizeof ch);
    int size = physarum_stimuli_t_encoded_size(&m);
    count(t, physarum_stimuli_t_publish(t->lcm, ch, &m));
    free(items);
    free(text);
    free(nums);
    return size > 0 ? (size_t)size : 0;
}

void tele_status(tele_t *t, physd *d, double steps_per_s)
{
    char mode[16]; /* a copy: see copy_text */
    snprintf(mode, sizeof mode, "%s", cfg_mode_name(world_mode(d->world)));
    persist_status ps;
    persist_get_status(d->persist, &ps);
    physarum_status_t m = {
        .utime = utime_now(),
        .step = (int64_t)sim_step_count(world_sim(d->world)),
        .steps_per_s = steps_per_s,
        .target_rate = world_rate(d->world),
        .mode = mode,
        .particles = (int32_t)sim_particle_count(world_sim(d->world)),
        .blobs = (int32_t)world_blob_count(d->world),
        .clients = (int32_t)d->clients,
        .commands_served = (int64_t)d->served,
        .commands_rejected = (int64_t)d->rejected,
        .clients_refused = (int64_t)d->refused,
        .stimuli_released = (int64_t)d->released,
        .messages_sent = (int64_t)t->stats.sent + 1, /* this one included */
        .frames_skipped = (int64_t)t->stats.frames_skipped,
        .publish_errors = (int64_t)t->stats.errors,
        .seed = (int64_t)world_seed(d->world),
        .config_hash = (int64_t)d->cfg->hash,
        .state_hash = (int64_t)sim_hash(world_sim(d->world)),
        .instance_id = (int64_t)d->instance,
        .prefix = t->prefix,
        .endpoint = (char *)d->cfg->endpoint,
        .auth = (char *)(d->cfg->curve ? "curve" : "none"),
        .width = sim_get_view(world_sim(d->world)).w,
        .height = sim_get_view(world_sim(d->world)).h,
        .durable_step = ps.on ? (int64_t)ps.durable_step : -1,
        .journal_bytes = (int64_t)ps.journal_bytes,
        .last_snapshot = ps.last_snapshot,
        .persistence_error = ps.error,
    };
    char ch[64];
    tele_channel(t, "STATUS", ch, sizeof ch);
    count(t, physarum_status_t_publish(t->lcm, ch, &m));
}

void tele_event(tele_t *t, uint64_t step, const char *client, const char *command, const char *args,
                const char *result, const char *message)
{
    const char *in[5] = {client, command, args, result, message ? message : ""};
    size_t bytes = 0;
    for (int i = 0; i < 5; i++)
        bytes += strlen(in[i]) + 1;
    char *text = malloc(bytes), *tc = text, *out[5]; /* copies: see copy_text */
    if (!text) {
        t->stats.errors++;
        return;
    }
    for (int i = 0; i < 5; i++)
        out[i] = copy_text(&tc, in[i]);
    physarum_event_t m = {utime_now(), (int64_t)step, out[0], out[1], out[2], out[3], out[4]};
    char ch[64];
    tele_channel(t, "EVENTS", ch, sizeof ch);
    count(t, physarum_event_t_publish(t->lcm, ch, &m));
    free(text);
}
