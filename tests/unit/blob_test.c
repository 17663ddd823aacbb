/* blob_test.c - blob analysis on constructed lattices: connectivity through vacancy
 * domains, separation, strays, and the identity rules on split and fusion. */
#include "snap.h"
#include "tcase.h"
#include "world.h"

#include <stdbool.h>
#include <stdlib.h>
#include <string.h>

/* Allocation failures on demand: the test program's malloc and realloc stand in for
 * libc's (which they call) and fail the fail_at-th call counted from 0. Not under the
 * sanitizers, whose runtimes own malloc. */
#if defined(__SANITIZE_ADDRESS__)
#define FAILING_MALLOC 0
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define FAILING_MALLOC 0
#endif
#endif
#ifndef FAILING_MALLOC
#define FAILING_MALLOC 1
extern void *__libc_malloc(size_t n);
extern void *__libc_realloc(void *p, size_t n);
static int fail_at = -1, calls;
void *malloc(size_t n)
{
    return fail_at >= 0 && calls++ == fail_at ? NULL : __libc_malloc(n);
}
void *realloc(void *p, size_t n)
{
    return fail_at >= 0 && calls++ == fail_at ? NULL : __libc_realloc(p, n);
}
#endif

static void fill_disc(sim_t *s, int cx, int cy, int r, int hole_every)
{
    for (int y = cy - r; y <= cy + r; y++)
        for (int x = cx - r; x <= cx + r; x++) {
            if ((x - cx) * (x - cx) + (y - cy) * (y - cy) > r * r)
                continue;
            /* vacancy domains: 3x3 holes on a grid, as condensed blobs show */
            if (hole_every && ((x - cx + 100) % hole_every < 3) &&
                ((y - cy + 100) % hole_every < 3))
                continue;
            sim_put_particle(s, x, y, 0, NULL);
        }
}

static void fill_rect(sim_t *s, int x0, int y0, int w, int h)
{
    for (int y = y0; y < y0 + h; y++)
        for (int x = x0; x < x0 + w; x++)
            sim_put_particle(s, x, y, 0, NULL);
}

static void clear_rect(sim_t *s, int x0, int y0, int w, int h)
{
    shape_t r = shape_rect(x0, y0, w, h);
    sim_remove_particles(s, &r, NULL, NULL);
}

static sim_t *empty_world(void)
{
    params_t p = params_default();
    return world_box(128, &p, 1);
}

static void analyze(blob_tracker *t, const sim_t *s)
{
    sim_view v = sim_get_view(s);
    CHECK(blob_analyze(t, &v) == PH_OK);
}

static void test_disc_with_holes_is_one(void)
{
    sim_t *s = empty_world();
    fill_disc(s, 60, 60, 25, 7);
    sim_put_particle(s, 60, 100, 0, NULL); /* strays */
    sim_put_particle(s, 10, 10, 0, NULL);
    blob_tracker *t = blob_tracker_create(128, 128, NULL, NULL);
    analyze(t, s);
    CHECK(blob_count(t) == 1);
    CHECK(blob_strays(t) == 2);
    const blob_desc *d = blob_at(t, 0);
    CHECK(d->count == sim_particle_count(s) - 2);
    CHECK(fabs(d->cx - 60) < 0.5 && fabs(d->cy - 60) < 0.5);
    CHECKF(d->circularity > 0.95, "circularity %.3f", d->circularity);
    CHECKF(d->eccentricity < 0.2, "eccentricity %.3f", d->eccentricity);
    CHECK(d->x0 == 35 && d->x1 == 85 && d->y0 == 35 && d->y1 == 85);
    CHECKF(fabs(d->area - M_PI * 25 * 25) < 0.05 * M_PI * 25 * 25, "area %u", d->area);
    blob_tracker_destroy(t);
    sim_destroy(s);
}

static void test_two_discs_are_two(void)
{
    sim_t *s = empty_world();
    fill_disc(s, 30, 60, 15, 6);
    fill_disc(s, 30 + 15 + 15 + 7, 60, 15, 6); /* gap of 6 free cells */
    blob_tracker *t = blob_tracker_create(128, 128, NULL, NULL);
    analyze(t, s);
    CHECK(blob_count(t) == 2);
    blob_tracker_destroy(t);
    sim_destroy(s);
}

static void test_elongated_shape(void)
{
    sim_t *s = empty_world();
    fill_rect(s, 20, 60, 80, 10);
    blob_tracker *t = blob_tracker_create(128, 128, NULL, NULL);
    analyze(t, s);
    CHECK(blob_count(t) == 1);
    const blob_desc *d = blob_at(t, 0);
    CHECKF(fabs(d->orientation) < 1, "orientation %.2f", d->orientation);
    CHECK(d->eccentricity > 0.9 && d->circularity < 0.5);
    blob_tracker_destroy(t);
    sim_destroy(s);
}

static void test_split_keeps_id_for_larger(void)
{
    sim_t *s = empty_world();
    fill_disc(s, 35, 60, 20, 0); /* larger */
    fill_disc(s, 85, 60, 12, 0); /* smaller */
    fill_rect(s, 50, 57, 30, 6); /* bridge */
    blob_tracker *t = blob_tracker_create(128, 128, NULL, NULL);
    analyze(t, s);
    CHECK(blob_count(t) == 1);
    uint32_t id = blob_at(t, 0)->id;
    clear_rect(s, 56, 50, 10, 20);
    analyze(t, s);
    CHECK(blob_count(t) == 2);
    const blob_desc *big = blob_find(t, id);
    CHECK(big && big->cx < 60);
    const blob_desc *other = blob_at(t, 0)->id == id ? blob_at(t, 1) : blob_at(t, 0);
    CHECK(other->id != id && other->parent == id && other->cx > 60);
    CHECK(other->lineage_step == blob_step(t));
    uint32_t other_id = other->id; /* descriptors are replaced by the next analysis */
    analyze(t, s);                 /* ids persist */
    CHECK(blob_find(t, id) && blob_find(t, other_id) && blob_find(t, other_id)->parent == id);
    blob_tracker_destroy(t);
    sim_destroy(s);
}

static void test_fusion_keeps_larger_id(void)
{
    sim_t *s = empty_world();
    fill_disc(s, 30, 60, 12, 0); /* smaller, left */
    fill_disc(s, 85, 60, 20, 0); /* larger, right */
    blob_tracker *t = blob_tracker_create(128, 128, NULL, NULL);
    analyze(t, s);
    CHECK(blob_count(t) == 2);
    const blob_desc *a = blob_at(t, 0), *b = blob_at(t, 1);
    uint32_t small = a->count < b->count ? a->id : b->id;
    uint32_t large = a->count < b->count ? b->id : a->id;
    fill_rect(s, 40, 57, 30, 6);
    analyze(t, s);
    CHECK(blob_count(t) == 1);
    const blob_desc *m = blob_at(t, 0);
    CHECK(m->id == large);
    CHECK(m->nabsorbed == 1 && m->absorbed[0] == small);
    CHECK(m->lineage_step == blob_step(t));
    blob_tracker_destroy(t);
    sim_destroy(s);
}

static void test_velocity(void)
{
    params_t p = params_default();
    sim_t *s = world_box(128, &p, 1);
    blob_options o = blob_default_options();
    blob_tracker *t = blob_tracker_create(128, 128, &o, NULL);
    for (int k = 0; k < 10; k++) {
        shape_t all = shape_rect(0, 0, 128, 128);
        sim_remove_particles(s, &all, NULL, NULL);
        fill_disc(s, 30 + 2 * k, 60, 10, 0);
        sim_step(s); /* advances the step; particles move a little */
        analyze(t, s);
    }
    CHECK(blob_count(t) == 1);
    const blob_desc *d = blob_at(t, 0);
    CHECKF(fabs(d->vx - 2.0) < 0.3 && fabs(d->vy) < 0.3, "velocity %.2f %.2f", d->vx, d->vy);
    blob_tracker_destroy(t);
    sim_destroy(s);
}

static void test_bad_options(void)
{
    blob_options o = blob_default_options();
    o.close_radius = 99;
    ph_msg msg;
    CHECK(blob_tracker_create(64, 64, &o, &msg) == NULL);
    o = blob_default_options();
    o.min_particles = 0;
    CHECK(blob_tracker_create(64, 64, &o, &msg) == NULL);
}

#if FAILING_MALLOC
/* tracker_bytes is everything a tracker keeps (its snapshot section); free it. */
static snap_buf tracker_bytes(const blob_tracker *t)
{
    snap_buf b;
    snap_buf_init(&b, 0);
    blob_tracker_save(t, &b);
    return b;
}

static bool same_bytes(const snap_buf *a, const snap_buf *b)
{
    return a->len == b->len && !memcmp(a->p, b->p, a->len);
}

/* An analysis that runs out of memory leaves the tracker as it was (ids not drawn, the
 * step not moved on), so that making it again gives what it would have given: the
 * daemon retries an analysis it has already journaled (world.c finish_analysis). Each
 * allocation of an analysis that splits a blob in two, failed in turn. */
static sim_t *bridged_discs(void)
{
    sim_t *s = empty_world();
    fill_disc(s, 35, 60, 20, 0);
    fill_disc(s, 85, 60, 12, 0);
    fill_rect(s, 50, 57, 30, 6);
    return s;
}

/* fail_each fails each allocation of analysing `v` in turn, on a new tracker (with or
 * without a first analysis of `first`), and checks that the tracker's bytes are
 * as before it and that the analysis made again gives `after`. Returns the failures. */
static int fail_each(const sim_t *first, const sim_view *v, const snap_buf *after)
{
    int failed = 0;
    for (int k = 0; k < 64; k++) {
        blob_tracker *t = blob_tracker_create(128, 128, NULL, NULL);
        if (first)
            analyze(t, first);
        snap_buf before = tracker_bytes(t);
        fail_at = k, calls = 0;
        ph_err e = blob_analyze(t, v);
        fail_at = -1;
        snap_buf got = tracker_bytes(t);
        if (e == PH_OK) { /* past the last allocation */
            CHECK(same_bytes(&got, after));
            snap_buf_free(&got), snap_buf_free(&before);
            blob_tracker_destroy(t);
            break;
        }
        failed++;
        CHECK(e == PH_ENOMEM);
        CHECKF(same_bytes(&got, &before), "allocation %d failed: the tracker changed", k);
        snap_buf_free(&got);
        CHECK(blob_analyze(t, v) == PH_OK); /* made again: what it would have been */
        got = tracker_bytes(t);
        CHECKF(same_bytes(&got, after), "allocation %d failed: made again, it differs", k);
        snap_buf_free(&got), snap_buf_free(&before);
        blob_tracker_destroy(t);
    }
    return failed;
}
#endif

static void test_failure_changes_nothing(void)
{
#if FAILING_MALLOC
    sim_t *joined = bridged_discs(), *split = bridged_discs();
    sim_step(split); /* a later step: a failure must not take the tracker's step on */
    clear_rect(split, 56, 50, 10, 20);
    sim_view v = sim_get_view(split);
    /* After an analysis of the joined blob: the split draws a new id. */
    blob_tracker *ref = blob_tracker_create(128, 128, NULL, NULL);
    analyze(ref, joined);
    analyze(ref, split);
    CHECK(blob_count(ref) == 2); /* a new id was drawn */
    snap_buf after = tracker_bytes(ref);
    int failed = fail_each(joined, &v, &after);
    CHECKF(failed >= 3, "only %d allocations to fail", failed);
    snap_buf_free(&after);
    blob_tracker_destroy(ref);
    /* On a new tracker: the first analysis also grows the runs and the components. */
    ref = blob_tracker_create(128, 128, NULL, NULL);
    analyze(ref, split);
    after = tracker_bytes(ref);
    int fresh = fail_each(NULL, &v, &after);
    CHECKF(fresh >= failed + 2, "only %d allocations to fail on a new tracker, %d after one "
           "analysis", fresh, failed);
    snap_buf_free(&after);
    blob_tracker_destroy(ref);
    sim_destroy(joined), sim_destroy(split);
#endif
}

/* ---- a reference: the definition in blob.h, a cell at a time -------------------------- */

enum { REF_W = 61, REF_H = 45 }; /* odd sides: no row is a whole number of 8-cell words */

typedef struct {
    uint32_t area, count;
    int x0, y0, x1, y1;
} ref_comp;

/* ref_window: whether every (erode) or any (dilate) cell of g within r of (x, y), on the
 * lattice, is set. */
static bool ref_window(const uint8_t *g, int x, int y, int r, bool erode)
{
    for (int yy = y - r; yy <= y + r; yy++)
        for (int xx = x - r; xx <= x + r; xx++) {
            if (xx < 0 || yy < 0 || xx >= REF_W || yy >= REF_H)
                continue;
            if (g[yy * REF_W + xx] != erode)
                return !erode;
        }
    return erode;
}

/* ref_components closes occ with radius r and floods its 8-connected components in
 * raster order, counting each one's cells and occupied cells; returns how many. */
static int ref_components(const uint8_t *occ, int r, ref_comp *out)
{
    static uint8_t dil[REF_W * REF_H], closed[REF_W * REF_H];
    static int label[REF_W * REF_H], stack[REF_W * REF_H];
    for (int i = 0; i < REF_W * REF_H; i++)
        dil[i] = ref_window(occ, i % REF_W, i / REF_W, r, false);
    for (int i = 0; i < REF_W * REF_H; i++)
        closed[i] = ref_window(dil, i % REF_W, i / REF_W, r, true), label[i] = -1;
    int n = 0;
    for (int i = 0; i < REF_W * REF_H; i++) {
        if (!closed[i] || label[i] >= 0)
            continue;
        ref_comp *c = &out[n];
        *c = (ref_comp){0, 0, REF_W, REF_H, -1, -1};
        int top = 0;
        stack[top++] = i, label[i] = n;
        while (top) {
            int j = stack[--top], x = j % REF_W, y = j / REF_W;
            c->area++, c->count += occ[j];
            c->x0 = x < c->x0 ? x : c->x0, c->x1 = x > c->x1 ? x : c->x1;
            c->y0 = y < c->y0 ? y : c->y0, c->y1 = y > c->y1 ? y : c->y1;
            for (int dy = -1; dy <= 1; dy++)
                for (int dx = -1; dx <= 1; dx++) {
                    int nx = x + dx, ny = y + dy, k = ny * REF_W + nx;
                    if (nx >= 0 && ny >= 0 && nx < REF_W && ny < REF_H && closed[k] &&
                        label[k] < 0)
                        label[k] = n, stack[top++] = k;
                }
        }
        n++;
    }
    return n;
}

static int by_box(const void *a, const void *b)
{
    const ref_comp *p = a, *q = b;
    if (p->y0 != q->y0)
        return p->y0 - q->y0;
    if (p->x0 != q->x0)
        return p->x0 - q->x0;
    return (p->area > q->area) - (p->area < q->area);
}

/* ref_pattern fills occ with pattern k of seed: scattered cells, a checkerboard with
 * gaps, rectangles, or rings, some touching the lattice's edges. */
static void ref_pattern(uint8_t *occ, int k, uint64_t seed)
{
    uint64_t st = seed * 0x9e3779b97f4a7c15ULL + 1;
#define REF_RAND() ((st = st * 6364136223846793005ULL + 1442695040888963407ULL) >> 33)
    memset(occ, 0, REF_W * REF_H);
    for (int y = 0; y < REF_H; y++)
        for (int x = 0; x < REF_W; x++) {
            int dx = x - REF_W / 2, dy = y - REF_H / 2, d2 = dx * dx + dy * dy;
            uint8_t *c = &occ[y * REF_W + x];
            if (k == 0)
                *c = REF_RAND() % 100 < 20 + seed % 50;
            else if (k == 1)
                *c = (x + y) % 2 == 0 && REF_RAND() % 10 != 0;
            else if (k == 2)
                *c = ((x / 7 + y / 5) % 3 == 0 || x < 3 || y >= REF_H - 2) &&
                     REF_RAND() % 8 != 0;
            else
                *c = (d2 / 30) % 2 == 0 && REF_RAND() % 6 != 0;
        }
#undef REF_RAND
}

/* Closing and labelling against the definition, on patterns that have many runs a row,
 * diagonal-only contacts and blobs on every edge, for each closing radius: the same
 * blobs (cells, occupied cells, bounding box) and strays. */
static void test_labels_match_reference(void)
{
    static uint8_t occ[REF_W * REF_H];
    static ref_comp ref[REF_W * REF_H], got[REF_W * REF_H];
    ph_msg msg;
    int checked = 0;
    for (int k = 0; k < 4; k++)
        for (uint64_t seed = 1; seed <= 3; seed++) {
            ref_pattern(occ, k, seed);
            arena_t *a = arena_box(REF_W, REF_H, &msg);
            params_t p = params_default();
            sim_t *s = sim_create(a, &p, 1, &msg);
            arena_destroy(a);
            for (int i = 0; i < REF_W * REF_H; i++)
                if (occ[i])
                    CHECK(sim_put_particle(s, i % REF_W, i / REF_W, 0, NULL) == PH_OK);
            for (int r = 0; r <= 8; r++) {
                blob_options o = {r, 3, 50};
                blob_tracker *t = blob_tracker_create(REF_W, REF_H, &o, &msg);
                analyze(t, s);
                int n = ref_components(occ, r, ref), listed = 0;
                uint32_t strays = 0;
                for (int i = 0; i < n; i++)
                    if (ref[i].count >= o.min_particles)
                        ref[listed++] = ref[i];
                    else
                        strays += ref[i].count;
                CHECKF(blob_count(t) == (uint32_t)listed && blob_strays(t) == strays,
                       "pattern %d seed %llu radius %d: %u blobs, %u strays; expected %d, %u", k,
                       (unsigned long long)seed, r, blob_count(t), blob_strays(t), listed, strays);
                uint32_t m = blob_count(t) < (uint32_t)listed ? blob_count(t) : (uint32_t)listed;
                for (uint32_t i = 0; i < m; i++) {
                    const blob_desc *d = blob_at(t, i);
                    got[i] = (ref_comp){d->area, d->count, d->x0, d->y0, d->x1, d->y1};
                }
                qsort(ref, (size_t)listed, sizeof *ref, by_box);
                qsort(got, m, sizeof *got, by_box);
                for (uint32_t i = 0; i < m; i++)
                    CHECKF(!memcmp(&got[i], &ref[i], sizeof got[i]),
                           "pattern %d seed %llu radius %d: blob at (%d, %d) has %u cells, %u "
                           "particles, box to (%d, %d); expected %u, %u, (%d, %d)",
                           k, (unsigned long long)seed, r, got[i].x0, got[i].y0, got[i].area,
                           got[i].count, got[i].x1, got[i].y1, ref[i].area, ref[i].count,
                           ref[i].x1, ref[i].y1);
                checked += listed;
                blob_tracker_destroy(t);
            }
            sim_destroy(s);
        }
    CHECKF(checked > 300, "only %d blobs compared", checked);
}

/* Every reply and BLOBS message lists every blob: a lattice of many small clumps (walls
 * keep them apart in a live run) made 6,029 blobs at 1024 x 1024, a 1.47 MB `blobs`
 * reply. At most BLOB_MAX_LISTED are listed, the largest; the rest are strays, and the
 * counts still add up to the particles. */
static void test_listed_blobs_are_bounded(void)
{
    params_t p = params_default();
    sim_t *s = world_box(300, &p, 1);
    int clumps = 0;
    for (int y = 2; y + 5 < 300; y += 10)
        for (int x = 2; x + 5 < 300; x += 10, clumps++)
            fill_rect(s, x, y, 5, clumps == 400 ? 5 : 4); /* 20 particles, one of 25 */
    CHECKF(clumps > BLOB_MAX_LISTED, "%d clumps", clumps);
    blob_tracker *t = blob_tracker_create(300, 300, NULL, NULL);
    analyze(t, s);
    CHECKF(blob_count(t) == BLOB_MAX_LISTED, "%u blobs listed", blob_count(t));
    uint64_t listed = 0;
    bool largest = false;
    for (uint32_t i = 0; i < blob_count(t); i++) {
        listed += blob_at(t, i)->count;
        largest |= blob_at(t, i)->count == 25;
    }
    CHECK(largest);
    CHECK(listed + blob_strays(t) == sim_particle_count(s));
    CHECK(blob_strays(t) == (uint32_t)(clumps - BLOB_MAX_LISTED) * 20);
    analyze(t, s); /* again: the same blobs keep their ids */
    CHECK(blob_count(t) == BLOB_MAX_LISTED);
    blob_tracker_destroy(t);
    sim_destroy(s);
}

static const tcase cases[] = {
    {"disc_with_holes_is_one", test_disc_with_holes_is_one},
    {"two_discs_are_two", test_two_discs_are_two},
    {"elongated_shape", test_elongated_shape},
    {"split_keeps_id_for_larger", test_split_keeps_id_for_larger},
    {"fusion_keeps_larger_id", test_fusion_keeps_larger_id},
    {"velocity", test_velocity},
    {"bad_options", test_bad_options},
    {"failure_changes_nothing", test_failure_changes_nothing},
    {"labels_match_reference", test_labels_match_reference},
    {"listed_blobs_are_bounded", test_listed_blobs_are_bounded},
    {NULL, NULL},
};

int main(int argc, char **argv)
{
    return tcase_main(cases, argc, argv);
}
