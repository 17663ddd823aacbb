/* stim.c - storage, validation, projection and light maps of the stimuli. */
#include "stim.h"

#include "cell.h"
#include "hash.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

typedef struct {
    stim_t st;
    uint32_t *cells; /* attractants: padded indices of the footprint inside the lattice */
    uint32_t ncells;
    uint32_t area; /* cells of the lattice its shape covers (stim_area_of) */
} entry;

struct stim_store {
    int w, h, stride, border;
    entry *e;
    uint32_t n, cap;
    uint64_t area, max_area; /* cells covered by all, counted with overlaps; 0 = no bound */
    uint32_t next_id;
    uint32_t base; /* ids start after it (stim_set_base); hashed relative to it */
    bool wrapped;  /* ids have passed STIM_ID_MAX and started again at 1 (issue_id) */
    uint64_t version, light_version;
};

stim_store *stim_create(int w, int h, int stride, int border)
{
    stim_store *s = calloc(1, sizeof *s);
    if (!s)
        return NULL;
    s->w = w, s->h = h, s->stride = stride, s->border = border;
    s->next_id = 1;
    return s;
}

void stim_destroy(stim_store *s)
{
    if (!s)
        return;
    for (uint32_t i = 0; i < s->n; i++)
        free(s->e[i].cells);
    free(s->e);
    free(s);
}

static ph_err validate_attract(const stim_t *st, ph_msg *msg)
{
    if (st->shape.kind != SHAPE_POINT && st->shape.kind != SHAPE_DISC)
        return ph_fail(msg, PH_EINVAL, "attractant shape must be point or disc, got %s",
                       shape_kind_name(st->shape.kind));
    if (!isfinite(st->value) || st->value < 0 || st->value > 1e6)
        return ph_fail(msg, PH_ERANGE, "attractant value must be in [0, 1e6], got %g", st->value);
    if (!isfinite(st->covered) || st->covered < 0 || st->covered > 1e6)
        return ph_fail(msg, PH_ERANGE, "attractant covered value must be in [0, 1e6], got %g",
                       st->covered);
    if (!isfinite(st->capacity) || st->capacity < 0 || st->capacity > 1e12)
        return ph_fail(msg, PH_ERANGE,
                       "attractant capacity must be in [0, 1e12] (0 = endless), got %g",
                       st->capacity);
    return PH_OK;
}

static ph_err validate_light(const stim_t *st, ph_msg *msg)
{
    if (st->shape.kind == SHAPE_POINT)
        return ph_fail(msg, PH_EINVAL, "light shape must be rect, disc or polygon, got point");
    if (!isfinite(st->weight) || st->weight <= 0 || st->weight >= 1)
        return ph_fail(msg, PH_ERANGE, "light weight must be in (0, 1), got %g", st->weight);
    return PH_OK;
}

ph_err stim_validate(const stim_store *s, const stim_t *st, ph_msg *msg)
{
    if (st->kind != STIM_ATTRACT && st->kind != STIM_LIGHT)
        return ph_fail(msg, PH_EINVAL, "unknown stimulus kind %d", (int)st->kind);
    ph_err e = shape_validate(&st->shape, s->w, s->h, msg);
    if (e)
        return e;
    if (st->expires > (uint64_t)1 << 53)
        return ph_fail(msg, PH_ERANGE, "expiry must be in [0, 2^53] steps (0 = never)");
    if (memchr(st->owner, 0, sizeof st->owner) == NULL)
        return ph_fail(msg, PH_EINVAL, "owner must be shorter than %d bytes", STIM_OWNER_MAX);
    return st->kind == STIM_ATTRACT ? validate_attract(st, msg) : validate_light(st, msg);
}

uint32_t stim_area_of(const stim_store *s, const stim_t *st)
{
    int x0, y0, x1, y1;
    if (!shape_bounds(&st->shape, s->w, s->h, &x0, &y0, &x1, &y1))
        return 0;
    uint32_t n = 0;
    shape_row row;
    for (int y = y0; y <= y1; y++) {
        shape_row_start(&st->shape, y, &row);
        for (int x = x0; x <= x1; x++)
            n += shape_row_contains(&row, x);
    }
    return n;
}

/* over_budget: whether covering `more` cells in place of `less` would pass the bound. */
static bool over_budget(const stim_store *s, uint64_t less, uint64_t more, ph_msg *msg)
{
    if (!s->max_area || s->area - less + more <= s->max_area)
        return false;
    ph_fail(msg, PH_ELIMIT, "stimuli may cover at most %llu cells in all, overlaps counted "
            "(commands.max_stimulus_lattices): %llu are covered, and this one covers %llu",
            (unsigned long long)s->max_area, (unsigned long long)(s->area - less),
            (unsigned long long)more);
    return true;
}

ph_err stim_set_max_area(stim_store *s, uint64_t cells, ph_msg *msg)
{
    if (cells && s->area > cells)
        return ph_fail(msg, PH_ELIMIT, "the stimuli cover %llu cells, overlaps counted; this "
                       "config allows %llu (commands.max_stimulus_lattices)",
                       (unsigned long long)s->area, (unsigned long long)cells);
    s->max_area = cells;
    return PH_OK;
}

uint64_t stim_area(const stim_store *s)
{
    return s->area;
}

uint64_t stim_area_owned(const stim_store *s, const char *owner)
{
    uint64_t n = 0;
    for (uint32_t i = 0; i < s->n; i++)
        if (!strcmp(s->e[i].st.owner, owner))
            n += s->e[i].area;
    return n;
}

/* footprint lists the lattice cells of an attractant's shape, so that projection costs
 * a pass over a short array instead of a shape test per cell per step. */
static ph_err footprint(const stim_store *s, entry *en)
{
    free(en->cells);
    en->cells = NULL;
    en->ncells = 0;
    if (en->st.kind != STIM_ATTRACT)
        return PH_OK;
    int x0, y0, x1, y1;
    if (!shape_bounds(&en->st.shape, s->w, s->h, &x0, &y0, &x1, &y1))
        return PH_OK;
    size_t cap = (size_t)(x1 - x0 + 1) * (y1 - y0 + 1);
    en->cells = malloc(cap * sizeof *en->cells);
    if (!en->cells)
        return PH_ENOMEM;
    shape_row row;
    for (int y = y0; y <= y1; y++) {
        shape_row_start(&en->st.shape, y, &row);
        for (int x = x0; x <= x1; x++)
            if (shape_row_contains(&row, x))
                en->cells[en->ncells++] =
                    (uint32_t)((size_t)(y + s->border) * s->stride + x + s->border);
    }
    return PH_OK;
}

static void touch(stim_store *s, stim_kind kind)
{
    s->version++;
    if (kind == STIM_LIGHT)
        s->light_version++;
}

/* lower_bound is the place of the first entry whose id is at least id. Entries stay in
 * id order (stim_add inserts in order, removal keeps it). */
static uint32_t lower_bound(const stim_store *s, uint32_t id)
{
    uint32_t lo = 0, hi = s->n;
    while (lo < hi) {
        uint32_t mid = (lo + hi) / 2;
        if (s->e[mid].st.id < id)
            lo = mid + 1;
        else
            hi = mid;
    }
    return lo;
}

/* issue_id gives the next stimulus id. Ids stay at most STIM_ID_MAX, as STIMULI carries
 * them as int32: past it an id went out negative, and at 2^32 it wrapped to 0, which no
 * request can name and the store's own snapshot refused. So they start again at 1,
 * passing over the ids in use: an id comes back only after 2^31 - 2 others, while a
 * world that stopped at the bound would have placed no stimulus ever again (one client
 * issued 26,000 ids a second: 17 hours from a base of 2^29). */
static uint32_t issue_id(stim_store *s)
{
    for (;;) {
        if (s->next_id == 0 || s->next_id > STIM_ID_MAX)
            s->next_id = 1, s->wrapped = true;
        uint32_t id = s->next_id++;
        uint32_t at = lower_bound(s, id);
        if (at == s->n || s->e[at].st.id != id)
            return id;
    }
}

ph_err stim_add(stim_store *s, const stim_t *st, uint64_t step, uint32_t max, uint32_t *id,
                ph_msg *msg)
{
    ph_err e = stim_validate(s, st, msg);
    if (e)
        return e;
    if (max && s->n >= max)
        return ph_fail(msg, PH_ELIMIT, "at most %u stimuli may be active", max);
    uint32_t area = stim_area_of(s, st);
    if (over_budget(s, 0, area, msg))
        return PH_ELIMIT;
    if (s->n == s->cap) {
        uint32_t cap = s->cap ? s->cap * 2 : 16;
        entry *ne = realloc(s->e, cap * sizeof *ne);
        if (!ne)
            return ph_fail(msg, PH_ENOMEM, "no memory for another stimulus");
        s->e = ne, s->cap = cap;
    }
    entry en;
    memset(&en, 0, sizeof en);
    en.st = *st;
    en.st.id = issue_id(s);
    en.st.placed = step;
    en.st.remaining = st->capacity;
    en.st.is_covered = false;
    if (footprint(s, &en) != PH_OK)
        return ph_fail(msg, PH_ENOMEM, "no memory for the stimulus footprint");
    en.area = area, s->area += area;
    /* In id order (find): at the end, but before the old ids still in use once the ids
     * have started again. */
    uint32_t at = lower_bound(s, en.st.id);
    memmove(&s->e[at + 1], &s->e[at], (s->n - at) * sizeof *s->e);
    s->e[at] = en;
    s->n++;
    s->next_id = en.st.id + 1;
    touch(s, st->kind);
    if (id)
        *id = en.st.id;
    return PH_OK;
}

static entry *find(const stim_store *s, uint32_t id)
{
    uint32_t at = lower_bound(s, id);
    return (at < s->n && s->e[at].st.id == id) ? &s->e[at] : NULL;
}

ph_err stim_update(stim_store *s, uint32_t id, const stim_t *st, ph_msg *msg)
{
    entry *en = find(s, id);
    if (!en)
        return ph_fail(msg, PH_ENOTFOUND, "no stimulus with id %u", id);
    if (st->kind != en->st.kind)
        return ph_fail(msg, PH_EINVAL, "stimulus %u is %s; its kind cannot change", id,
                       en->st.kind == STIM_LIGHT ? "a light" : "an attractant");
    ph_err e = stim_validate(s, st, msg);
    if (e)
        return e;
    uint32_t area = stim_area_of(s, st);
    if (over_budget(s, en->area, area, msg))
        return PH_ELIMIT;
    entry old = *en;
    en->st = *st;
    en->st.id = id;
    en->st.placed = old.st.placed;
    en->st.is_covered = old.st.is_covered;
    /* A changed capacity restarts consumption; an unchanged one keeps what was eaten. */
    en->st.remaining = st->capacity == old.st.capacity ? old.st.remaining : st->capacity;
    en->cells = NULL;
    if (footprint(s, en) != PH_OK) {
        free(en->cells);
        *en = old;
        return ph_fail(msg, PH_ENOMEM, "no memory for the stimulus footprint");
    }
    free(old.cells);
    s->area = s->area - old.area + area, en->area = area;
    touch(s, st->kind);
    return PH_OK;
}

static void remove_at(stim_store *s, uint32_t i)
{
    stim_kind kind = s->e[i].st.kind;
    s->area -= s->e[i].area;
    free(s->e[i].cells);
    memmove(&s->e[i], &s->e[i + 1], (s->n - i - 1) * sizeof *s->e);
    s->n--;
    touch(s, kind);
}

ph_err stim_remove(stim_store *s, uint32_t id, ph_msg *msg)
{
    entry *en = find(s, id);
    if (!en)
        return ph_fail(msg, PH_ENOTFOUND, "no stimulus with id %u", id);
    remove_at(s, (uint32_t)(en - s->e));
    return PH_OK;
}

uint32_t stim_clear(stim_store *s, const char *owner)
{
    uint32_t removed = 0;
    for (uint32_t i = s->n; i-- > 0;) {
        if (!owner || strcmp(s->e[i].st.owner, owner) == 0) {
            remove_at(s, i);
            removed++;
        }
    }
    return removed;
}

uint32_t stim_count(const stim_store *s)
{
    return s->n;
}

const stim_t *stim_at(const stim_store *s, uint32_t i)
{
    return i < s->n ? &s->e[i].st : NULL;
}

const stim_t *stim_find(const stim_store *s, uint32_t id)
{
    entry *en = find(s, id);
    return en ? &en->st : NULL;
}

uint64_t stim_version(const stim_store *s)
{
    return s->version;
}

uint64_t stim_light_version(const stim_store *s)
{
    return s->light_version;
}

void stim_expire(stim_store *s, uint64_t step)
{
    for (uint32_t i = s->n; i-- > 0;) {
        const stim_t *st = &s->e[i].st;
        /* The age, not placed + expires: that sum wraps for a placement near 2^64, and
         * placed is never after the model's step (stim_load holds snapshots to it). */
        if (st->expires && step - st->placed >= st->expires)
            remove_at(s, i);
    }
}

/* project_one adds one attractant; returns false when it is exhausted. */
static bool project_one(entry *en, const uint8_t *cell, float *trail)
{
    stim_t *st = &en->st;
    bool covered = false;
    for (uint32_t k = 0; k < en->ncells && !covered; k++)
        covered = cell[en->cells[k]] == SIM_OCCUPIED;
    float v = (float)(covered ? st->covered : st->value);
    for (uint32_t k = 0; k < en->ncells; k++)
        if (cell[en->cells[k]] != SIM_WALL)
            trail[en->cells[k]] += v;
    st->is_covered = covered;
    if (covered && st->capacity > 0) {
        st->remaining -= st->covered;
        return st->remaining > 0;
    }
    return true;
}

void stim_project(stim_store *s, const uint8_t *cell, float *trail)
{
    for (uint32_t i = 0; i < s->n;) {
        if (s->e[i].st.kind == STIM_ATTRACT && !project_one(&s->e[i], cell, trail)) {
            remove_at(s, i);
            continue;
        }
        i++;
    }
}

static void paint_light(const stim_store *s, const stim_t *st, float *light)
{
    int x0, y0, x1, y1;
    if (!shape_bounds(&st->shape, s->w, s->h, &x0, &y0, &x1, &y1))
        return;
    float wgt = (float)st->weight;
    shape_row row;
    for (int y = y0; y <= y1; y++) {
        shape_row_start(&st->shape, y, &row);
        for (int x = x0; x <= x1; x++)
            if (shape_row_contains(&row, x))
                light[(size_t)(y + s->border) * s->stride + x + s->border] *= wgt;
    }
}

bool stim_build_light(const stim_store *s, float *light)
{
    size_t n = (size_t)s->stride * (s->h + 2 * s->border);
    for (size_t i = 0; i < n; i++)
        light[i] = 1.0f;
    bool any = false;
    for (uint32_t i = 0; i < s->n; i++) {
        if (s->e[i].st.kind == STIM_LIGHT) {
            paint_light(s, &s->e[i].st, light);
            any = true;
        }
    }
    return any;
}

static uint64_t hash_stim(uint64_t h, const stim_t *st, uint32_t base)
{
    const shape_t *sh = &st->shape;
    h = hash_u64(h, st->id - base);
    h = hash_u64(h, (uint64_t)st->kind << 8 | (uint64_t)sh->kind << 1 | st->is_covered);
    double f[] = {sh->x,     sh->y,       sh->w,        sh->h,         sh->r,
                  st->value, st->covered, st->capacity, st->remaining, st->weight};
    for (size_t i = 0; i < sizeof f / sizeof f[0]; i++)
        h = hash_f64(h, f[i]);
    h = hash_u64(h, (uint64_t)sh->nverts);
    for (int i = 0; i < sh->nverts && i < SHAPE_MAX_VERTICES; i++)
        h = hash_f64(hash_f64(h, sh->vx[i]), sh->vy[i]);
    h = hash_u64(hash_u64(h, st->expires), st->placed);
    return hash_bytes(h, st->owner, strnlen(st->owner, sizeof st->owner));
}

uint64_t stim_hash_into(const stim_store *s, uint64_t h)
{
    /* Relative ids: the same commands give the same state whatever the base. */
    h = hash_u64(hash_u64(h, s->n), s->next_id - s->base);
    for (uint32_t i = 0; i < s->n; i++)
        h = hash_stim(h, &s->e[i].st, s->base);
    return h;
}

bool stim_wrapped(const stim_store *s)
{
    return s->wrapped;
}

bool stim_set_base(stim_store *s, uint32_t base)
{
    if (s->n || s->next_id != s->base + 1 || base > STIM_ID_MAX)
        return false;
    s->base = base;
    s->next_id = base + 1;
    return true;
}

uint32_t stim_base(const stim_store *s)
{
    return s->base;
}

uint32_t stim_next_id(const stim_store *s)
{
    return s->next_id;
}

/* ---- snapshots ----------------------------------------------------------------------- */

static void save_one(const stim_t *st, snap_buf *b)
{
    const shape_t *sh = &st->shape;
    snap_u32(b, st->id);
    snap_u8(b, (uint8_t)st->kind), snap_u8(b, st->is_covered), snap_u8(b, (uint8_t)sh->kind);
    snap_u8(b, (uint8_t)sh->nverts);
    double g[] = {sh->x, sh->y, sh->w, sh->h, sh->r};
    for (size_t i = 0; i < sizeof g / sizeof g[0]; i++)
        snap_f64(b, g[i]);
    for (int i = 0; i < sh->nverts; i++)
        snap_f64(b, sh->vx[i]), snap_f64(b, sh->vy[i]);
    double v[] = {st->value, st->covered, st->capacity, st->remaining, st->weight};
    for (size_t i = 0; i < sizeof v / sizeof v[0]; i++)
        snap_f64(b, v[i]);
    snap_u64(b, st->expires), snap_u64(b, st->placed);
    snap_str(b, st->owner);
}

void stim_save(const stim_store *s, snap_buf *b)
{
    snap_u32(b, s->base), snap_u32(b, s->next_id), snap_u32(b, s->n);
    for (uint32_t i = 0; i < s->n; i++)
        save_one(&s->e[i].st, b);
}

static ph_err load_one(snap_reader *r, stim_t *st)
{
    memset(st, 0, sizeof *st);
    shape_t *sh = &st->shape;
    st->id = snap_get_u32(r);
    uint8_t kind = snap_get_u8(r), covered = snap_get_u8(r), shape = snap_get_u8(r);
    sh->nverts = snap_get_u8(r);
    st->kind = kind == STIM_LIGHT ? STIM_LIGHT : STIM_ATTRACT; /* others refused below */
    st->is_covered = covered != 0;
    sh->kind = shape <= SHAPE_POLYGON ? (shape_kind)shape : SHAPE_POINT;
    double *g[] = {&sh->x, &sh->y, &sh->w, &sh->h, &sh->r};
    for (size_t i = 0; i < sizeof g / sizeof g[0]; i++)
        *g[i] = snap_get_f64(r);
    if (sh->nverts > SHAPE_MAX_VERTICES)
        return PH_EFORMAT;
    for (int i = 0; i < sh->nverts; i++)
        sh->vx[i] = snap_get_f64(r), sh->vy[i] = snap_get_f64(r);
    double *v[] = {&st->value, &st->covered, &st->capacity, &st->remaining, &st->weight};
    for (size_t i = 0; i < sizeof v / sizeof v[0]; i++)
        *v[i] = snap_get_f64(r);
    st->expires = snap_get_u64(r), st->placed = snap_get_u64(r);
    snap_get_str(r, st->owner, sizeof st->owner);
    return (kind > STIM_LIGHT || covered > 1 || shape > SHAPE_POLYGON) ? PH_EINVAL : PH_OK;
}

/* restore appends a stimulus exactly as it was saved: its id, placement, consumption
 * and cover, which stim_add would set afresh. */
static ph_err restore(stim_store *s, const stim_t *st)
{
    if (s->n == s->cap) {
        uint32_t cap = s->cap ? s->cap * 2 : 16;
        entry *ne = realloc(s->e, cap * sizeof *ne);
        if (!ne)
            return PH_ENOMEM;
        s->e = ne, s->cap = cap;
    }
    entry *en = &s->e[s->n];
    memset(en, 0, sizeof *en);
    en->st = *st;
    if (footprint(s, en) != PH_OK)
        return PH_ENOMEM;
    en->area = stim_area_of(s, st), s->area += en->area;
    s->n++;
    touch(s, st->kind);
    return PH_OK;
}

/* consumption_refusal: what is impossible in a stimulus's consumption, or NULL. The live
 * code sets remaining to the capacity when either is set (stim_add, stim_update), only
 * lowers it while covered with a capacity, and removes the stimulus once it is not above
 * 0; lights have no capacity (irradiate and change set none). */
static const char *consumption_refusal(const stim_t *st)
{
    if (st->kind == STIM_LIGHT && (st->capacity != 0 || st->remaining != 0))
        return "a light has no capacity: both are 0";
    if (st->capacity == 0 && st->remaining != 0)
        return "an endless one (capacity 0) has none remaining (0)";
    if (st->capacity > 0 && !(st->remaining > 0 && st->remaining <= st->capacity))
        return "what remains is above 0 (it is removed then) and at most its capacity";
    return NULL;
}

/* load_refusal checks what stim_validate does not: consumption, cover and placement. */
static ph_err load_refusal(snap_reader *r, const stim_t *st, uint32_t i, uint64_t step,
                           ph_msg *msg)
{
    const char *why = consumption_refusal(st);
    if (why)
        return snap_fail(r, msg, "stimulus %u (id %u): capacity %g, remaining %g: %s", i, st->id,
                         st->capacity, st->remaining, why);
    if (st->kind == STIM_LIGHT && st->is_covered)
        return snap_fail(r, msg, "stimulus %u (id %u): a light is never covered", i, st->id);
    /* placed is the model's step when it was added, and the step only goes forward. */
    if (st->placed > step)
        return snap_fail(r, msg, "stimulus %u (id %u): placed at step %llu, after the model's "
                         "step %llu", i, st->id, (unsigned long long)st->placed,
                         (unsigned long long)step);
    return PH_OK;
}

/* issued_before: whether id was issued, ids running from base + 1 to next - 1. */
static bool issued_before(uint32_t base, uint32_t next, uint32_t id)
{
    return id > base && id < next;
}

ph_err stim_load(stim_store *s, snap_reader *r, uint32_t count, uint64_t step, ph_msg *msg)
{
    uint32_t base = snap_get_u32(r), next = snap_get_u32(r), n = snap_get_u32(r);
    if (r->bad)
        return snap_done(r, msg);
    /* Before anything is built: each stimulus may hold a footprint of the whole lattice,
     * and the count the caller checked against its limits is the header's. */
    if (n != count)
        return snap_fail(r, msg, "%u stimuli, the header says %u", n, count);
    /* Once ids have started again at 1 (issue_id), any ids in order fit: the store notes
     * it (for not_found's message) where the ids show it. */
    if (s->n || base > STIM_ID_MAX || next == 0 || next > STIM_ID_MAX + 1)
        return snap_fail(r, msg, "id base %u, next id %u and %u stimuli do not fit together", base,
                         next, n);
    s->base = base, s->next_id = next, s->wrapped = next <= base;
    uint32_t last = 0;
    for (uint32_t i = 0; i < n; i++) {
        stim_t st;
        ph_msg m;
        ph_err e = load_one(r, &st);
        if (r->bad)
            return snap_done(r, msg);
        if (e)
            return snap_fail(r, msg, "stimulus %u: its kind, cover or shape has no meaning", i);
        if (stim_validate(s, &st, &m))
            return snap_fail(r, msg, "stimulus %u (id %u): %s", i, st.id, m.text);
        if (st.id <= last || st.id > STIM_ID_MAX)
            return snap_fail(r, msg, "stimulus %u has id %u, not in (%u, %u]: ids rise", i, st.id,
                             last, STIM_ID_MAX);
        s->wrapped |= !issued_before(base, next, st.id);
        if ((e = load_refusal(r, &st, i, step, msg)))
            return e;
        if (restore(s, &st))
            return ph_fail(msg, PH_ENOMEM, "no memory for stimulus %u", i);
        last = st.id;
    }
    return PH_OK;
}
