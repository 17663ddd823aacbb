/* blob.c - closing, labelling, measuring and tracking the blobs of the collective. */
#include "blob.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define MAX_OVERLAPS 16 /* previous ids remembered per new component */
#define HISTORY 64      /* centroid samples kept per blob for velocity */

typedef struct {
    uint32_t id, n;
} overlap;

/* comp: one connected component of the closed occupancy, being measured. */
typedef struct {
    /* Cell moments, in integers: every partial sum is a whole number below 2^53 (at most
     * 4096^2 cells times 4095^2), so these are exactly the sums a double would hold, and
     * a run's closed-form sums (add_run) are exact. */
    int64_t sx, sy, sxx, syy, sxy;
    double px, py, flux;          /* particle sums */
    uint32_t area, count;
    int x0, y0, x1, y1;
    overlap ov[MAX_OVERLAPS];
    int nov;
    uint32_t owner, id; /* claimed previous id, final id */
    bool listed;        /* a blob: min_particles or more, and among the BLOB_MAX_LISTED largest */
} comp;

/* run: the cells x0..x1 of one row of the closed occupancy, all of one component.
 * Labelling joins the runs of a component (union-find: `up` is a run of it earlier in
 * raster order, or the run itself) and then numbers them (`comp`). */
typedef struct {
    int32_t x0, x1;
    uint32_t up, comp;
} run;

typedef struct {
    uint64_t step[HISTORY];
    double cx[HISTORY], cy[HISTORY];
    int n, head; /* head: index of the newest sample */
} history;

struct blob_tracker {
    int w, h;
    blob_options o;
    uint8_t *occ, *tmp, *closed;
    uint8_t *pad; /* one row with close_radius cells either side (closing) */
    run *runs;    /* the closed occupancy's runs, row by row, in raster order */
    uint32_t nruns, capruns;
    uint32_t *row_runs; /* h + 1: row y's runs are [row_runs[y], row_runs[y + 1]) */
    uint32_t *idmap; /* blob id per cell at the last analysis, 0 = none */
    /* This analysis's map. During the analysis it holds each cell's component index + 1
     * (0 = none), for measuring; write_idmap then makes it ids and swaps it with idmap. */
    uint32_t *idmap_next;
    comp *c;
    uint32_t nc, capc;
    blob_desc *d;  /* descriptors, sorted by id */
    history *hist; /* parallel to d */
    uint32_t nd, capd;
    struct rank *kept; /* ids kept by the last analysis, sorted */
    uint32_t nkept;
    uint32_t strays, next_id;
    uint64_t step;
};

blob_options blob_default_options(void)
{
    blob_options o = {2, 20, 50};
    return o;
}

blob_tracker *blob_tracker_create(int w, int h, const blob_options *o, ph_msg *msg)
{
    blob_options def = blob_default_options();
    if (!o)
        o = &def;
    if (o->close_radius < 0 || o->close_radius > 8 || o->min_particles < 1 ||
        o->velocity_window < 1 || o->velocity_window > 100000) {
        ph_fail(msg, PH_ERANGE,
                "blob options: close_radius 0..8, min_particles >= 1, "
                "velocity_window 1..100000");
        return NULL;
    }
    blob_tracker *t = calloc(1, sizeof *t);
    size_t n = (size_t)w * h;
    if (t) {
        t->w = w, t->h = h, t->o = *o, t->next_id = 1;
        t->occ = malloc(n), t->tmp = malloc(n), t->closed = malloc(n);
        t->pad = malloc((size_t)w + 2 * (size_t)o->close_radius);
        t->row_runs = malloc(((size_t)h + 1) * sizeof *t->row_runs);
        t->idmap = calloc(n, sizeof *t->idmap), t->idmap_next = calloc(n, sizeof *t->idmap);
    }
    if (!t || !t->occ || !t->tmp || !t->closed || !t->pad || !t->row_runs || !t->idmap ||
        !t->idmap_next) {
        blob_tracker_destroy(t);
        ph_fail(msg, PH_ENOMEM, "no memory for blob analysis of %dx%d", w, h);
        return NULL;
    }
    return t;
}

void blob_tracker_destroy(blob_tracker *t)
{
    if (!t)
        return;
    free(t->occ), free(t->tmp), free(t->closed), free(t->pad), free(t->runs), free(t->row_runs);
    free(t->idmap), free(t->idmap_next), free(t->c), free(t->d), free(t->hist), free(t->kept);
    free(t);
}

void blob_tracker_reset(blob_tracker *t)
{
    memset(t->idmap, 0, sizeof *t->idmap * (size_t)t->w * t->h);
    t->nd = 0, t->strays = 0, t->next_id = 1, t->step = 0;
}

/* ---- closing ------------------------------------------------------------------------- */

/* The closing's filters take the OR (dilation) or AND (erosion) of the cells within
 * `close_radius` along a row, then along a column. Cells off the lattice count as unset
 * for dilation and as set for erosion, so a closing never eats into blobs that touch the
 * lattice edge. Each filter is 2r + 1 whole-row operations that the compiler vectorises,
 * so its cost grows with the radius, where running counts did not; still, at 2048x2048
 * the closing takes 1.3 ms at radius 0, 3.0 at 2 (the default) and 6.7 at 8, against
 * 9 to 12.5 ms for running counts a cell at a time at any radius. */
static void combine(uint8_t *restrict dst, const uint8_t *restrict src, int n, bool erode)
{
    if (erode)
        for (int x = 0; x < n; x++)
            dst[x] &= src[x];
    else
        for (int x = 0; x < n; x++)
            dst[x] |= src[x];
}

/* row_filter filters every row of src into dst, through t->pad: the row with r cells
 * either side that count as off the lattice. */
static void row_filter(blob_tracker *t, const uint8_t *src, uint8_t *dst, bool erode)
{
    int w = t->w, r = t->o.close_radius;
    memset(t->pad, erode, (size_t)r);
    memset(t->pad + r + w, erode, (size_t)r);
    for (int y = 0; y < t->h; y++) {
        uint8_t *out = dst + (size_t)y * w;
        memcpy(t->pad + r, src + (size_t)y * w, (size_t)w);
        memcpy(out, t->pad, (size_t)w);
        for (int d = 1; d <= 2 * r; d++)
            combine(out, t->pad + d, w, erode);
    }
}

/* column_filter filters every column of src into dst (another grid): rows off the
 * lattice change neither an OR nor an AND, so the window is simply clipped. */
static void column_filter(const blob_tracker *t, const uint8_t *src, uint8_t *dst, bool erode)
{
    int w = t->w, h = t->h, r = t->o.close_radius;
    for (int y = 0; y < h; y++) {
        int lo = y - r < 0 ? 0 : y - r, hi = y + r >= h ? h - 1 : y + r;
        uint8_t *out = dst + (size_t)y * w;
        memcpy(out, src + (size_t)lo * w, (size_t)w);
        for (int k = lo + 1; k <= hi; k++)
            combine(out, src + (size_t)k * w, w, erode);
    }
}

static void close_occupancy(blob_tracker *t, const sim_view *v)
{
    for (int y = 0; y < t->h; y++) {
        const uint8_t *row = v->cell + sim_view_index(v, 0, y);
        uint8_t *o = t->occ + (size_t)y * t->w;
        for (int x = 0; x < t->w; x++)
            o[x] = row[x] == SIM_OCCUPIED;
    }
    if (t->o.close_radius == 0) {
        memcpy(t->closed, t->occ, (size_t)t->w * t->h);
        return;
    }
    row_filter(t, t->occ, t->tmp, false);
    column_filter(t, t->tmp, t->closed, false);
    row_filter(t, t->closed, t->tmp, true);
    column_filter(t, t->tmp, t->closed, true);
}

/* ---- labelling and measuring --------------------------------------------------------- */

static comp *new_comp(blob_tracker *t)
{
    if (t->nc == t->capc) {
        uint32_t cap = t->capc ? t->capc * 2 : 64;
        comp *nc = realloc(t->c, cap * sizeof *nc);
        if (!nc)
            return NULL;
        t->c = nc, t->capc = cap;
    }
    comp *c = &t->c[t->nc++];
    memset(c, 0, sizeof *c);
    c->x0 = t->w, c->y0 = t->h, c->x1 = -1, c->y1 = -1;
    return c;
}

/* sum_squares is 0^2 + 1^2 + ... + m^2 (0 for m < 0). */
static int64_t sum_squares(int64_t m)
{
    return m < 0 ? 0 : m * (m + 1) * (2 * m + 1) / 6;
}

/* add_run adds the cells of r, in row y, to c: the same integer sums as adding them one
 * by one. */
static void add_run(comp *c, int y, const run *r)
{
    int64_t n = r->x1 - r->x0 + 1, sx = (int64_t)(r->x0 + r->x1) * n / 2;
    c->area += (uint32_t)n;
    c->sx += sx, c->sy += n * y;
    c->sxx += sum_squares(r->x1) - sum_squares(r->x0 - 1);
    c->syy += n * y * y, c->sxy += sx * y;
    if (r->x0 < c->x0)
        c->x0 = r->x0;
    if (r->x1 > c->x1)
        c->x1 = r->x1;
    if (y < c->y0)
        c->y0 = y;
    if (y > c->y1)
        c->y1 = y;
}

/* first_at returns the first x in [x, w) whose cell in row is set (`set`) or unset, or
 * w: eight cells at a time (cells hold 0 or 1), as a blob's rows are long runs. */
static int first_at(const uint8_t *row, int x, int w, bool set)
{
    const uint64_t flip = set ? 0 : UINT64_C(0x0101010101010101);
    for (; x + 8 <= w; x += 8) {
        uint64_t v;
        memcpy(&v, row + x, sizeof v);
        v ^= flip;
        if (v) /* the first cell's byte is the lowest-addressed one */
#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_BIG_ENDIAN__
            return x + __builtin_clzll(v) / 8;
#else
            return x + __builtin_ctzll(v) / 8;
#endif
    }
    while (x < w && (row[x] != 0) != set)
        x++;
    return x;
}

static ph_err push_run(blob_tracker *t, int x0, int x1)
{
    if (t->nruns == t->capruns) {
        /* A row holds at most (w + 1) / 2 runs (each but the last ends at a gap). */
        uint32_t most = (uint32_t)((t->w + 1) / 2) * (uint32_t)t->h;
        uint32_t cap = t->capruns ? 2 * t->capruns : 4u * (uint32_t)t->h;
        cap = cap < most ? cap : most;
        if (cap <= t->nruns)
            return PH_ENOMEM; /* cannot happen (see most) */
        run *nr = realloc(t->runs, (size_t)cap * sizeof *nr);
        if (!nr)
            return PH_ENOMEM;
        t->runs = nr, t->capruns = cap;
    }
    uint32_t i = t->nruns++;
    t->runs[i] = (run){x0, x1, i, 0};
    return PH_OK;
}

static void fill(uint32_t *row, const run *r, uint32_t v)
{
    for (int x = r->x0; x <= r->x1; x++)
        row[x] = v;
}

/* find_runs cuts every row of the closed occupancy into its runs of set cells. */
static ph_err find_runs(blob_tracker *t)
{
    t->nruns = 0;
    for (int y = 0; y < t->h; y++) {
        const uint8_t *row = t->closed + (size_t)y * t->w;
        t->row_runs[y] = t->nruns;
        for (int x = first_at(row, 0, t->w, true); x < t->w; x = first_at(row, x, t->w, true)) {
            int end = first_at(row, x, t->w, false);
            if (push_run(t, x, end - 1))
                return PH_ENOMEM;
            x = end;
        }
    }
    t->row_runs[t->h] = t->nruns;
    return PH_OK;
}

/* root finds the first run of a's component in raster order, halving the path. Every
 * `up` leads to an earlier run or to the run itself. */
static uint32_t root(run *r, uint32_t a)
{
    while (r[a].up != a) {
        r[a].up = r[r[a].up].up;
        a = r[a].up;
    }
    return a;
}

/* join links two roots, the later run under the earlier, and returns the root. */
static uint32_t join(run *r, uint32_t a, uint32_t b)
{
    if (a < b)
        r[b].up = a;
    else if (b < a)
        r[a].up = b;
    return a < b ? a : b;
}

/* join_rows joins each run of row y with the runs of row y - 1 it touches, diagonally
 * included (8-neighbourhood). A run's root is kept between its joins: single-cell runs
 * (a checkerboard at radius 0, the worst case) join two runs each. */
static void join_rows(blob_tracker *t, int y)
{
    run *r = t->runs;
    uint32_t b = t->row_runs[y - 1], bend = t->row_runs[y];
    for (uint32_t a = t->row_runs[y]; a < t->row_runs[y + 1]; a++) {
        while (b < bend && r[b].x1 < r[a].x0 - 1)
            b++; /* ends left of a: no later run of row y reaches it either */
        uint32_t ra = root(r, a);
        for (uint32_t k = b; k < bend && r[k].x0 <= r[a].x1 + 1; k++)
            ra = join(r, ra, root(r, k));
    }
}

/* write_labels writes each cell's component index + 1 (0 for none) into idmap_next. */
static void write_labels(blob_tracker *t)
{
    for (int y = 0; y < t->h; y++) {
        uint32_t *row = t->idmap_next + (size_t)y * t->w;
        memset(row, 0, sizeof *row * (size_t)t->w);
        for (uint32_t i = t->row_runs[y]; i < t->row_runs[y + 1]; i++)
            fill(row, &t->runs[i], t->runs[i].comp + 1);
    }
}

/* label_components finds the components of the closed occupancy as runs and measures
 * their cells. Components are numbered in raster order of their first cell. */
static ph_err label_components(blob_tracker *t)
{
    t->nc = 0;
    if (find_runs(t))
        return PH_ENOMEM;
    for (int y = 1; y < t->h; y++)
        join_rows(t, y);
    run *r = t->runs;
    for (int y = 0; y < t->h; y++)
        for (uint32_t i = t->row_runs[y]; i < t->row_runs[y + 1]; i++) {
            if (r[i].up == i) {
                if (!new_comp(t))
                    return PH_ENOMEM;
                r[i].comp = t->nc - 1;
            } else {
                r[i].up = r[r[i].up].up; /* earlier runs point at their root by now */
                r[i].comp = r[r[i].up].comp;
            }
            add_run(&t->c[r[i].comp], y, &r[i]);
        }
    write_labels(t);
    return PH_OK;
}

static void note_overlap(comp *c, uint32_t id)
{
    for (int k = 0; k < c->nov; k++)
        if (c->ov[k].id == id) {
            c->ov[k].n++;
            return;
        }
    if (c->nov < MAX_OVERLAPS)
        c->ov[c->nov++] = (overlap){id, 1};
}

/* measure_particles adds each particle to its component. The particles come in no
 * spatial order, so at 10^6 each one's component, id and trail are three cache misses in
 * 48 MB of grids: they are asked for PREFETCH particles ahead. (A binary search of the
 * row's runs in place of the component map was slower: a 2048x2048 blob of 10^6 has a
 * dozen runs a row, and the search's branches cost 24 ns a particle.) */
#define PREFETCH 16
static void measure_particles(blob_tracker *t, const sim_view *v)
{
    for (uint32_t k = 0; k < v->n; k++) {
        if (k + PREFETCH < v->n) {
            const sim_particle *a = &v->p[k + PREFETCH];
            size_t j = (size_t)a->y * t->w + a->x;
            __builtin_prefetch(&t->idmap_next[j]);
            __builtin_prefetch(&t->idmap[j]);
            __builtin_prefetch(&v->trail[sim_view_index(v, a->x, a->y)]);
        }
        const sim_particle *q = &v->p[k];
        size_t i = (size_t)q->y * t->w + q->x;
        uint32_t l = t->idmap_next[i];
        if (l == 0)
            continue; /* cannot happen: the closing contains every occupied cell */
        comp *c = &t->c[l - 1];
        c->count++;
        c->px += q->x, c->py += q->y;
        c->flux += v->trail[sim_view_index(v, q->x, q->y)];
        if (t->idmap[i])
            note_overlap(c, t->idmap[i]);
    }
}

/* ---- identity ------------------------------------------------------------------------ */

static const blob_desc *prev_desc(const blob_tracker *t, uint32_t id)
{
    uint32_t lo = 0, hi = t->nd;
    while (lo < hi) {
        uint32_t mid = (lo + hi) / 2;
        if (t->d[mid].id < id)
            lo = mid + 1;
        else
            hi = mid;
    }
    return (lo < t->nd && t->d[lo].id == id) ? &t->d[lo] : NULL;
}

static uint32_t prev_count(const blob_tracker *t, uint32_t id)
{
    const blob_desc *d = prev_desc(t, id);
    return d ? d->count : 0;
}

/* claim_owners: each listed component claims the previous blob most of its particles
 * came from (ties: the larger previous blob, then the lower id). By majority, not by
 * the size of whatever it touches: two blobs side by side swap a few particles between
 * analyses, and the smaller must not lose its id to the larger for that. */
static void claim_owners(blob_tracker *t)
{
    for (uint32_t i = 0; i < t->nc; i++) {
        comp *c = &t->c[i];
        c->owner = 0, c->id = 0;
        if (!c->listed)
            continue;
        uint32_t best = 0, best_shared = 0, best_n = 0;
        for (int k = 0; k < c->nov; k++) {
            uint32_t shared = c->ov[k].n, n = prev_count(t, c->ov[k].id);
            if (shared > best_shared || (shared == best_shared && n > best_n) ||
                (shared == best_shared && n == best_n && c->ov[k].id < best)) {
                best = c->ov[k].id;
                best_shared = shared, best_n = n;
            }
        }
        c->owner = best;
    }
}

typedef struct rank {
    uint32_t key, count, idx; /* key: owner id for splits, kept id for lookups */
} rank;

static int by_key_then_count(const void *a, const void *b)
{
    const rank *x = a, *y = b;
    if (x->key != y->key)
        return (x->key > y->key) - (x->key < y->key);
    if (x->count != y->count)
        return (x->count < y->count) - (x->count > y->count); /* more particles first */
    return (x->idx > y->idx) - (x->idx < y->idx);
}

static int by_count_then_index(const void *a, const void *b)
{
    const rank *x = a, *y = b;
    if (x->count != y->count)
        return (x->count < y->count) - (x->count > y->count); /* more particles first */
    return (x->idx > y->idx) - (x->idx < y->idx);
}

/* choose_listed marks the components listed as blobs: those of min_particles or more,
 * and of those only the BLOB_MAX_LISTED largest (ties to the lower index): every reply
 * and BLOBS message carries every listed blob, and a lattice walled into cells of 20
 * particles each made 6,029 blobs at 1024 x 1024, a 1.47 MB `blobs` reply and 12.7 MB/s
 * of BLOBS multicast. The rest count as strays. */
static ph_err choose_listed(blob_tracker *t)
{
    uint32_t n = 0;
    for (uint32_t i = 0; i < t->nc; i++)
        n += t->c[i].listed = t->c[i].count >= t->o.min_particles;
    if (n <= BLOB_MAX_LISTED)
        return PH_OK;
    rank *r = malloc(n * sizeof *r);
    if (!r)
        return PH_ENOMEM;
    n = 0;
    for (uint32_t i = 0; i < t->nc; i++)
        if (t->c[i].listed)
            r[n++] = (rank){0, t->c[i].count, i};
    qsort(r, n, sizeof *r, by_count_then_index);
    for (uint32_t k = BLOB_MAX_LISTED; k < n; k++)
        t->c[r[k].idx].listed = false;
    free(r);
    return PH_OK;
}

/* resolve_splits: of the components claiming one id, the one with most particles keeps
 * it (ties to the lower index, which is deterministic); the rest get fresh ids later.
 * Leaves the kept ids, sorted, in t->kept for id_kept. */
static ph_err resolve_splits(blob_tracker *t)
{
    uint32_t n = 0;
    rank *r = malloc((t->nc ? t->nc : 1) * sizeof *r);
    if (!r)
        return PH_ENOMEM;
    for (uint32_t i = 0; i < t->nc; i++)
        if (t->c[i].listed && t->c[i].owner)
            r[n++] = (rank){t->c[i].owner, t->c[i].count, i};
    qsort(r, n, sizeof *r, by_key_then_count);
    uint32_t nk = 0;
    for (uint32_t k = 0; k < n; k++)
        if (k == 0 || r[k].key != r[k - 1].key) {
            t->c[r[k].idx].id = r[k].key;
            r[nk++].key = r[k].key; /* r is sorted by key, so the kept ids stay sorted */
        }
    free(t->kept);
    t->kept = r, t->nkept = nk;
    return PH_OK;
}

static bool id_kept(const blob_tracker *t, uint32_t id)
{
    uint32_t lo = 0, hi = t->nkept;
    while (lo < hi) {
        uint32_t mid = (lo + hi) / 2;
        if (t->kept[mid].key < id)
            lo = mid + 1;
        else
            hi = mid;
    }
    return lo < t->nkept && t->kept[lo].key == id;
}

/* ---- descriptors --------------------------------------------------------------------- */

static void shape_measures(const comp *c, blob_desc *d)
{
    double a = c->area, mx = (double)c->sx / a, my = (double)c->sy / a;
    double vxx = (double)c->sxx / a - mx * mx, vyy = (double)c->syy / a - my * my,
           vxy = (double)c->sxy / a - mx * my;
    /* A single cell has zero variance; a cell is a square of variance 1/12 per axis. */
    vxx += 1.0 / 12, vyy += 1.0 / 12;
    double tr = vxx + vyy, det = vxx * vyy - vxy * vxy;
    double disc = sqrt(fmax(0.0, tr * tr / 4 - det));
    double l1 = tr / 2 + disc, l2 = fmax(tr / 2 - disc, 0.0);
    d->major = sqrt(l1), d->minor = sqrt(l2);
    d->eccentricity = l1 > 0 ? sqrt(fmax(0.0, 1.0 - l2 / l1)) : 0.0;
    d->orientation = 0.5 * atan2(2 * vxy, vxx - vyy) * (180.0 / M_PI);
    if (d->orientation <= -90.0)
        d->orientation += 180.0;
    d->circularity = fmin(1.0, a / (2.0 * M_PI * tr));
}

static void velocity(const blob_tracker *t, history *hs, blob_desc *d)
{
    d->vx = d->vy = 0;
    int oldest = hs->head;
    for (int k = 1; k < hs->n; k++) {
        int idx = (hs->head - k + HISTORY) % HISTORY;
        if (t->step - hs->step[idx] > t->o.velocity_window)
            break;
        oldest = idx;
    }
    uint64_t dt = t->step - hs->step[oldest];
    if (dt > 0) {
        d->vx = (d->cx - hs->cx[oldest]) / (double)dt;
        d->vy = (d->cy - hs->cy[oldest]) / (double)dt;
    }
}

static void push_history(history *hs, uint64_t step, double cx, double cy)
{
    if (hs->n > 0 && hs->step[hs->head] == step) {
        hs->cx[hs->head] = cx, hs->cy[hs->head] = cy;
        return;
    }
    hs->head = (hs->head + 1) % HISTORY;
    hs->step[hs->head] = step, hs->cx[hs->head] = cx, hs->cy[hs->head] = cy;
    if (hs->n < HISTORY)
        hs->n++;
}

static void record_absorbed(const blob_tracker *t, const comp *c, blob_desc *d)
{
    for (int k = 0; k < c->nov; k++) {
        uint32_t j = c->ov[k].id;
        if (j == c->id || id_kept(t, j))
            continue;
        memmove(d->absorbed + 1, d->absorbed, sizeof d->absorbed[0] * (BLOB_MAX_ABSORBED - 1));
        d->absorbed[0] = j;
        if (d->nabsorbed < BLOB_MAX_ABSORBED)
            d->nabsorbed++;
        d->lineage_step = t->step;
    }
}

/* describe fills the descriptor of a listed component, inheriting what its id carries. */
static void describe(const blob_tracker *t, const comp *c, blob_desc *d, history *hs,
                     const history *old_hs, const blob_desc *old)
{
    memset(d, 0, sizeof *d);
    memset(hs, 0, sizeof *hs);
    if (old) {
        d->parent = old->parent, d->born = old->born, d->lineage_step = old->lineage_step;
        d->nabsorbed = old->nabsorbed;
        memcpy(d->absorbed, old->absorbed, sizeof d->absorbed);
        *hs = *old_hs;
    } else {
        d->born = t->step;
        if (c->owner) {
            d->parent = c->owner;
            d->lineage_step = t->step;
        }
    }
    d->id = c->id;
    d->count = c->count, d->area = c->area;
    d->cx = c->px / c->count, d->cy = c->py / c->count;
    d->x0 = c->x0, d->y0 = c->y0, d->x1 = c->x1, d->y1 = c->y1;
    d->mean_flux = c->flux / c->count;
    shape_measures(c, d);
    if (old)
        record_absorbed(t, c, d);
    push_history(hs, t->step, d->cx, d->cy);
    velocity(t, hs, d);
}

static int by_id(const void *a, const void *b)
{
    uint32_t x = *(const uint32_t *)a, y = *(const uint32_t *)b;
    return (x > y) - (x < y);
}

/* issue_id draws a new blob id. Ids stay at most BLOB_ID_MAX, since BLOBS carries them as
 * int32: one of 2^31 went out negative and every receiver refused the message, and at
 * 2^32 the next id wrapped to 0 (the tracker's own snapshot was then refused). Past the
 * bound they start again at 1, passing over the previous analysis's ids: those are every
 * id a component can keep (claim_owners takes them from the id map, which holds only
 * them), so no two blobs share one. Reaching it takes 2^31 new blobs. */
static uint32_t issue_id(blob_tracker *t)
{
    for (;;) {
        if (t->next_id == 0 || t->next_id > BLOB_ID_MAX)
            t->next_id = 1;
        uint32_t id = t->next_id++;
        if (!prev_desc(t, id))
            return id;
    }
}

static ph_err build_descriptors(blob_tracker *t)
{
    uint32_t listed = 0;
    for (uint32_t i = 0; i < t->nc; i++)
        listed += t->c[i].listed;
    blob_desc *nd = malloc((listed ? listed : 1) * sizeof *nd);
    history *nh = malloc((listed ? listed : 1) * sizeof *nh);
    uint32_t(*order)[2] = malloc((listed ? listed : 1) * sizeof *order);
    if (!nd || !nh || !order) { /* before any new id is drawn: see blob_analyze */
        free(nd), free(nh), free(order);
        return PH_ENOMEM;
    }
    for (uint32_t i = 0; i < t->nc; i++)
        if (t->c[i].listed && !t->c[i].id)
            t->c[i].id = issue_id(t);
    uint32_t k = 0;
    t->strays = 0;
    for (uint32_t i = 0; i < t->nc; i++) {
        if (!t->c[i].listed)
            t->strays += t->c[i].count;
        else
            order[k][0] = t->c[i].id, order[k][1] = i, k++;
    }
    qsort(order, listed, sizeof *order, by_id);
    for (k = 0; k < listed; k++) {
        const comp *c = &t->c[order[k][1]];
        const blob_desc *old = prev_desc(t, c->id);
        describe(t, c, &nd[k], &nh[k], old ? &t->hist[old - t->d] : NULL, old);
    }
    free(order);
    free(t->d), free(t->hist);
    t->d = nd, t->hist = nh, t->nd = listed, t->capd = listed;
    return PH_OK;
}

/* write_idmap turns the component map into this analysis's ids, a run at a time (the
 * cells of no component already hold 0), and makes it the map the next analysis reads. */
static void write_idmap(blob_tracker *t)
{
    for (int y = 0; y < t->h; y++) {
        uint32_t *row = t->idmap_next + (size_t)y * t->w;
        for (uint32_t i = t->row_runs[y]; i < t->row_runs[y + 1]; i++)
            fill(row, &t->runs[i], t->c[t->runs[i].comp].id);
    }
    uint32_t *tmp = t->idmap;
    t->idmap = t->idmap_next;
    t->idmap_next = tmp;
}

/* A failure leaves what the next analysis reads (descriptors, histories, id map, next id,
 * strays, step) as it was: only scratch space has changed, so the analysis can be made
 * again. Every allocation comes before the first of those changes. */
ph_err blob_analyze(blob_tracker *t, const sim_view *v)
{
    if (v->w != t->w || v->h != t->h)
        return PH_EINVAL;
    uint64_t last = t->step;
    t->step = v->step; /* the velocities are measured to it */
    close_occupancy(t, v);
    ph_err e = label_components(t);
    if (!e) {
        measure_particles(t, v);
        e = choose_listed(t);
    }
    if (!e) {
        claim_owners(t);
        e = resolve_splits(t);
    }
    if (!e)
        e = build_descriptors(t);
    if (e) {
        t->step = last;
        return e;
    }
    write_idmap(t);
    return PH_OK;
}

uint32_t blob_count(const blob_tracker *t)
{
    return t->nd;
}

const blob_desc *blob_at(const blob_tracker *t, uint32_t i)
{
    return i < t->nd ? &t->d[i] : NULL;
}

const blob_desc *blob_find(const blob_tracker *t, uint32_t id)
{
    return prev_desc(t, id);
}

uint32_t blob_strays(const blob_tracker *t)
{
    return t->strays;
}

uint64_t blob_step(const blob_tracker *t)
{
    return t->step;
}

/* ---- snapshots ----------------------------------------------------------------------- */

/* One descriptor's bytes: 9 + 8 (absorbed) u32, 10 f64, 2 u64, the history's n and head
 * and its HISTORY samples of step, cx and cy. */
#define DESC_BYTES (17 * 4 + 10 * 8 + 2 * 8 + 2 * 4 + HISTORY * 24)

static void save_desc(const blob_desc *d, const history *hs, snap_buf *b)
{
    uint32_t u[] = {d->id, d->parent, d->count, d->area, (uint32_t)d->x0, (uint32_t)d->y0,
                    (uint32_t)d->x1, (uint32_t)d->y1, d->nabsorbed};
    for (size_t i = 0; i < sizeof u / sizeof u[0]; i++)
        snap_u32(b, u[i]);
    snap_u32s(b, d->absorbed, BLOB_MAX_ABSORBED);
    double f[] = {d->cx,     d->cy,        d->orientation, d->eccentricity, d->major,
                  d->minor,  d->circularity, d->mean_flux, d->vx,           d->vy};
    for (size_t i = 0; i < sizeof f / sizeof f[0]; i++)
        snap_f64(b, f[i]);
    snap_u64(b, d->born), snap_u64(b, d->lineage_step);
    snap_u32(b, (uint32_t)hs->n), snap_u32(b, (uint32_t)hs->head);
    for (int i = 0; i < HISTORY; i++)
        snap_u64(b, hs->step[i]), snap_f64(b, hs->cx[i]), snap_f64(b, hs->cy[i]);
}

void blob_tracker_save(const blob_tracker *t, snap_buf *b)
{
    snap_begin(b, "BLOB");
    snap_u32(b, (uint32_t)t->w), snap_u32(b, (uint32_t)t->h);
    snap_u32(b, (uint32_t)t->o.close_radius), snap_u32(b, t->o.min_particles);
    snap_u32(b, t->o.velocity_window);
    snap_u64(b, t->step), snap_u32(b, t->next_id), snap_u32(b, t->strays), snap_u32(b, t->nd);
    for (uint32_t i = 0; i < t->nd; i++)
        save_desc(&t->d[i], &t->hist[i], b);
    snap_u32s(b, t->idmap, (size_t)t->w * t->h);
    snap_end(b);
}

/* load_desc reads one descriptor; false when it is impossible (the reader's bad flag
 * covers a short section). */
static bool load_desc(snap_reader *r, blob_desc *d, history *hs)
{
    uint32_t u[9];
    for (size_t i = 0; i < 9; i++)
        u[i] = snap_get_u32(r);
    memset(d, 0, sizeof *d);
    d->id = u[0], d->parent = u[1], d->count = u[2], d->area = u[3];
    d->x0 = (int32_t)u[4], d->y0 = (int32_t)u[5], d->x1 = (int32_t)u[6], d->y1 = (int32_t)u[7];
    d->nabsorbed = u[8];
    snap_get_u32s(r, d->absorbed, BLOB_MAX_ABSORBED);
    double *f[] = {&d->cx,    &d->cy,          &d->orientation, &d->eccentricity, &d->major,
                   &d->minor, &d->circularity, &d->mean_flux,   &d->vx,           &d->vy};
    for (size_t i = 0; i < sizeof f / sizeof f[0]; i++)
        *f[i] = snap_get_f64(r);
    d->born = snap_get_u64(r), d->lineage_step = snap_get_u64(r);
    uint32_t n = snap_get_u32(r), head = snap_get_u32(r);
    memset(hs, 0, sizeof *hs);
    for (int i = 0; i < HISTORY; i++)
        hs->step[i] = snap_get_u64(r), hs->cx[i] = snap_get_f64(r), hs->cy[i] = snap_get_f64(r);
    hs->n = (int)(n <= HISTORY ? n : 0), hs->head = (int)(head < HISTORY ? head : 0);
    return d->id && d->nabsorbed <= BLOB_MAX_ABSORBED && n <= HISTORY && head < HISTORY;
}

/* box_refusal: a descriptor's box and counts, as an analysis of a w x h lattice leaves
 * them (describe): the box of its component inside the lattice, the component's cells at
 * most the box's, and its particles at least 1 and at most its cells (each stands on a
 * cell of the closed component, one a cell). Writes why into `why`; false when possible. */
static bool box_refusal(const blob_tracker *t, const blob_desc *d, char *why, size_t cap)
{
    if (d->x0 < 0 || d->y0 < 0 || d->x0 > d->x1 || d->y0 > d->y1 || d->x1 >= t->w ||
        d->y1 >= t->h) {
        snprintf(why, cap, "box (%d, %d)-(%d, %d) is not inside the %dx%d lattice", d->x0,
                 d->y0, d->x1, d->y1, t->w, t->h);
        return true;
    }
    uint64_t box = (uint64_t)(d->x1 - d->x0 + 1) * (uint64_t)(d->y1 - d->y0 + 1);
    if (d->area == 0 || d->area > box) {
        snprintf(why, cap, "area %u, its box has %llu cells", d->area, (unsigned long long)box);
        return true;
    }
    if (d->count == 0 || d->count > d->area) {
        snprintf(why, cap, "count %u, not in [1, %u] (its area: one particle a cell)", d->count,
                 d->area);
        return true;
    }
    return false;
}

/* in_range: v is a number in [lo, hi] (NaN is not). */
static bool in_range(double v, double lo, double hi)
{
    return v >= lo && v <= hi;
}

/* measure_refusal: the measures, as shape_measures and velocity make them. The centroid
 * is a mean of particles' cells inside the box; a standard deviation of cells of the
 * lattice is below its diagonal; a velocity is a centroid's change over at least one
 * step; the mean flux is a mean of trail values (0 to SIM_TRAIL_MAX; twice that leaves
 * room for the sum's rounding). */
static bool measure_refusal(const blob_tracker *t, const blob_desc *d, char *why, size_t cap)
{
    double diag = hypot(t->w, t->h), side = t->w > t->h ? t->w : t->h;
    const struct {
        const char *name;
        double v, lo, hi;
    } m[] = {
        {"cx", d->cx, d->x0, d->x1},
        {"cy", d->cy, d->y0, d->y1},
        {"orientation", d->orientation, -90, 90},
        {"eccentricity", d->eccentricity, 0, 1},
        {"major", d->major, 0, diag},
        {"minor", d->minor, 0, d->major},
        {"circularity", d->circularity, 0, 1},
        {"mean flux", d->mean_flux, 0, 2.0 * SIM_TRAIL_MAX},
        {"vx", d->vx, -side, side},
        {"vy", d->vy, -side, side},
    };
    for (size_t i = 0; i < sizeof m / sizeof m[0]; i++)
        if (!in_range(m[i].v, m[i].lo, m[i].hi)) {
            snprintf(why, cap, "%s %g, not in [%g, %g]", m[i].name, m[i].v, m[i].lo, m[i].hi);
            return true;
        }
    if (d->orientation == -90) { /* (-90, 90]: shape_measures turns -90 into 90 */
        snprintf(why, cap, "orientation -90, not in (-90, 90]");
        return true;
    }
    return false;
}

/* history_refusal: the steps of its birth, its lineage and its held samples are of
 * analyses, none after the tracker's last; a sample is a centroid on the lattice. */
static bool history_refusal(const blob_tracker *t, const blob_desc *d, const history *hs,
                            char *why, size_t cap)
{
    if (d->born > t->step || d->lineage_step > t->step) {
        snprintf(why, cap, "born at step %llu, lineage at %llu: after the last analysis (%llu)",
                 (unsigned long long)d->born, (unsigned long long)d->lineage_step,
                 (unsigned long long)t->step);
        return true;
    }
    for (int k = 0; k < hs->n; k++) {
        int i = (hs->head - k + HISTORY) % HISTORY;
        if (hs->step[i] > t->step || !in_range(hs->cx[i], 0, t->w - 1) ||
            !in_range(hs->cy[i], 0, t->h - 1)) {
            snprintf(why, cap, "history sample %d: (%g, %g) at step %llu, not a centroid on the "
                     "lattice at or before step %llu", i, hs->cx[i], hs->cy[i],
                     (unsigned long long)hs->step[i], (unsigned long long)t->step);
            return true;
        }
    }
    return false;
}

/* desc_refusal: why a loaded descriptor is one no analysis makes, or NULL. */
static const char *desc_refusal(const blob_tracker *t, const blob_desc *d, const history *hs,
                                char *why, size_t cap)
{
    if (box_refusal(t, d, why, cap) || measure_refusal(t, d, why, cap) ||
        history_refusal(t, d, hs, why, cap))
        return why;
    return NULL;
}

/* idmap_stranger: the first cell whose id is none of the descriptors', or the cell count.
 * An analysis maps only listed blobs' ids, and issue_id relies on it: it passes over the
 * descriptors' ids only. Runs of one id are looked up once. */
static size_t idmap_stranger(const blob_tracker *t)
{
    size_t cells = (size_t)t->w * t->h;
    uint32_t known = 0;
    for (size_t i = 0; i < cells; i++) {
        uint32_t id = t->idmap[i];
        if (id == 0 || id == known)
            continue;
        if (!prev_desc(t, id))
            return i;
        known = id;
    }
    return cells;
}

/* load_state reads what follows the options into t, which was made for them. */
static ph_err load_state(snap_reader *r, blob_tracker *t, ph_msg *msg)
{
    t->step = snap_get_u64(r), t->next_id = snap_get_u32(r), t->strays = snap_get_u32(r);
    uint32_t nd = snap_get_u32(r);
    /* A count the section cannot hold is refused before it is allocated. Ids start again
     * at 1 past BLOB_ID_MAX (issue_id), so blobs may hold ids above the next. */
    if (r->bad || t->next_id == 0 || t->next_id > BLOB_ID_MAX + 1 ||
        nd > snap_left(r) / DESC_BYTES)
        return snap_fail(r, msg, "%u blobs with next id %u do not fit (ids 1 to %u)", nd,
                         t->next_id, BLOB_ID_MAX);
    t->d = malloc((nd ? nd : 1) * sizeof *t->d);
    t->hist = malloc((nd ? nd : 1) * sizeof *t->hist);
    if (!t->d || !t->hist)
        return ph_fail(msg, PH_ENOMEM, "no memory for %u blobs", nd);
    t->capd = nd;
    uint64_t particles = 0;
    for (uint32_t i = 0; i < nd; i++) {
        bool ok = load_desc(r, &t->d[i], &t->hist[i]);
        if (r->bad)
            break;
        t->nd = i + 1;
        if (!ok || t->d[i].id > BLOB_ID_MAX || (i && t->d[i].id <= t->d[i - 1].id))
            return snap_fail(r, msg, "blob %u (id %u) is impossible: ids rise up to %u, at "
                             "most %d absorbed, a history of at most %d", i, t->d[i].id,
                             BLOB_ID_MAX, BLOB_MAX_ABSORBED, HISTORY);
        char why[160];
        if (desc_refusal(t, &t->d[i], &t->hist[i], why, sizeof why))
            return snap_fail(r, msg, "blob %u (id %u): %s", i, t->d[i].id, why);
        particles += t->d[i].count;
    }
    /* Each particle was counted once, in a blob or as a stray, and stands on a cell. */
    size_t cells = (size_t)t->w * t->h;
    if (particles + t->strays > cells)
        return snap_fail(r, msg, "%llu particles in blobs and %u strays, more than the %zu cells",
                         (unsigned long long)particles, t->strays, cells);
    if (snap_left(r) != cells * sizeof *t->idmap)
        return snap_fail(r, msg, "%zu bytes for the id map of %zu cells", snap_left(r), cells);
    snap_get_u32s(r, t->idmap, cells);
    size_t bad = idmap_stranger(t);
    if (bad < cells)
        return snap_fail(r, msg, "cell (%zu, %zu) holds blob id %u, which no blob has",
                         bad % (size_t)t->w, bad / (size_t)t->w, t->idmap[bad]);
    return snap_done(r, msg);
}

ph_err blob_tracker_load(const snap_file *f, int w, int h, blob_tracker **out, ph_msg *msg)
{
    snap_reader r;
    *out = NULL;
    ph_err e = snap_section_reader(f, "BLOB", &r, msg);
    if (e)
        return e;
    uint32_t tw = snap_get_u32(&r), th = snap_get_u32(&r);
    blob_options o;
    uint32_t radius = snap_get_u32(&r);
    o.close_radius = radius <= 8 ? (int)radius : -1;
    o.min_particles = snap_get_u32(&r), o.velocity_window = snap_get_u32(&r);
    if (r.bad)
        return snap_done(&r, msg);
    if ((int)tw != w || (int)th != h)
        return snap_fail(&r, msg, "blobs of a %ux%u lattice for a %dx%d model", tw, th, w, h);
    ph_msg m;
    blob_tracker *t = blob_tracker_create(w, h, &o, &m);
    if (!t)
        return strstr(m.text, "no memory") ? ph_fail(msg, PH_ENOMEM, "%s", m.text)
                                           : snap_fail(&r, msg, "%s", m.text);
    if ((e = load_state(&r, t, msg))) {
        blob_tracker_destroy(t);
        return e;
    }
    *out = t;
    return PH_OK;
}
