/* sim.c - the sim module's object (sim_int.h): its creation and derived state, its
 * settings (pool, scheduler), the scheduler step of MODEL.md stage by stage, queries,
 * parameters, stimuli and the fingerprint. The stages and the edits between steps are
 * in the other sim_*.c files.
 *
 * Data layout, chosen for speed at paper scale (9,380 particles on 256x256):
 * - particles are 16-byte structs in one array. The motor stage shuffles the array
 *   itself as it goes (Fisher-Yates, moving each particle as it is drawn), so a visit
 *   touches one cache line and the sensory stage that follows reads the fresh order in
 *   storage; only the random-turning sensory stage uses an index array;
 * - headings are exact binary angles; direction vectors and sensor offsets come from
 *   tables of 2^12 directions (0.088 degree apart, far below any angle that matters:
 *   at SO 15 a sensor moves by 0.02 cells), so no step calls sin or cos, and the tables
 *   (32 KB and 8 KB) stay in the L1 cache;
 * - grids carry a border of SIM_BORDER cells, which holds -1 in the trail: no trail
 *   value is ever negative, so a sensor off a fixed lattice shows itself by reading a
 *   negative value, with no bounds test. With fixed boundaries diffusion counts the
 *   outside as 0 without reading it (its edge columns and rows are summed apart); with
 *   periodic ones it reads the opposite edge, copied into the border's inner ring.
 */
#include "sim_int.h"

#include "hash.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

uint32_t sim_heading_from_deg(double deg)
{
    double turns = fmod(deg / 360.0, 1.0);
    if (turns < 0)
        turns += 1.0;
    return (uint32_t)(uint64_t)llround(turns * 4294967296.0);
}

double sim_heading_to_deg(uint32_t heading)
{
    return heading * (360.0 / 4294967296.0);
}

/* ---- creation and derived state ------------------------------------------------------ */

static void derive_tables(sim_t *s)
{
    for (uint32_t b = 0; b < DIR_N; b++) {
        double a = (b + 0.5) * (2.0 * M_PI / DIR_N);
        double c = cos(a), sn = sin(a);
        s->stepv[b][0] = (float)(s->par.SS * c);
        s->stepv[b][1] = (float)(s->par.SS * sn);
        s->sens[b][0] = (int8_t)lround(s->par.SO * c);
        s->sens[b][1] = (int8_t)lround(s->par.SO * sn);
        s->sens_off[b] = s->sens[b][1] * s->stride + s->sens[b][0];
    }
}

void sim_derive_keep(sim_t *s)
{
    s->keep = (float)((1.0 - s->par.damping) / 9.0);
}


/* derive recomputes everything that depends on the parameters. */
static void derive(sim_t *s, const params_t *old)
{
    s->sa_b = sim_heading_from_deg(s->par.SA);
    s->ra_b = sim_heading_from_deg(s->par.RA);
    s->pid_thr = rng_threshold(s->par.pID);
    s->pcd_thr = rng_threshold(s->par.pCD);
    s->dep = (float)s->par.depT;
    if (!old || old->SS != s->par.SS || old->SO != s->par.SO)
        derive_tables(s);
    if (!old || old->damping != s->par.damping)
        sim_derive_keep(s);
    /* A periodic run leaves the wrapped trail in the rings; fixed boundaries need them
     * to read as off-lattice (diffusion writes no ring, so each buffer keeps its -1). */
    if (old && old->periodic && !s->par.periodic) {
        sim_set_ring(s, s->trail, -1.0f);
        sim_set_ring(s, s->next, -1.0f);
    }
}

/* fill_sentinel sets the border of a field to -1 and the lattice to 0. */
static void fill_sentinel(const sim_t *s, float *t)
{
    for (size_t i = 0; i < s->ncells; i++)
        t[i] = -1.0f;
    for (int y = 0; y < s->h; y++)
        memset(t + pidx(s, 0, y), 0, sizeof(float) * s->w);
}

static void init_cells(sim_t *s)
{
    memset(s->cell, SIM_WALL, s->ncells);
    for (int y = 0; y < s->h; y++)
        for (int x = 0; x < s->w; x++)
            if (arena_at(s->arena, x, y) != ARENA_WALL)
                s->cell[pidx(s, x, y)] = SIM_FREE;
}


/* lines_alloc gives zeroed room for `words` 4-byte words, whole lines on a line. */
static void *lines_alloc(size_t words)
{
    size_t bytes = line_words(words) * 4;
    void *p = aligned_alloc(LINE_WORDS * 4, bytes ? bytes : LINE_WORDS * 4);
    if (p)
        memset(p, 0, bytes);
    return p;
}


static bool alloc_grids(sim_t *s)
{
    s->cell = malloc(s->ncells);
    s->trail = calloc(s->ncells, sizeof(float));
    s->next = calloc(s->ncells, sizeof(float));
    s->rowsum = lines_alloc(rows_stride(s));
    s->light = calloc(s->ncells, sizeof(float));
    s->stepv = malloc(DIR_N * sizeof *s->stepv);
    s->sens = malloc(DIR_N * sizeof *s->sens);
    s->sens_off = malloc(DIR_N * sizeof *s->sens_off);
    s->stim = stim_create(s->w, s->h, s->stride, SIM_BORDER);
    strip_plan *sp = &s->sp;
    int m = s->h / (COLOURS * STRIP_ROWS);
    sp->k = COLOURS * (uint32_t)(m > 0 ? m : 1);
    sp->strip_of = malloc(sizeof(uint32_t) * s->h);
    sp->lo = malloc(sizeof(uint32_t) * (sp->k + 1));
    sp->count = malloc(sizeof(uint32_t) * (sp->k + 1));
    sp->vacated = malloc(sizeof(uint32_t) * (sp->k + 1));
    sp->moves = malloc(sizeof(uint32_t) * (sp->k + 1));
    sp->list = malloc(sizeof(uint32_t) * sp->k);
    sp->item_of = malloc(sizeof(uint32_t) * sp->k);
    sp->cnt_stride = (uint32_t)line_words(sp->k + 1);
    sp->cnt = lines_alloc((size_t)MAX_CHUNKS * sp->cnt_stride);
    return s->cell && s->trail && s->next && s->rowsum && s->light && s->stepv && s->sens &&
           s->sens_off && s->stim && sp->strip_of && sp->lo && sp->count && sp->vacated &&
           sp->moves && sp->list && sp->item_of && sp->cnt;
}

sim_t *sim_create(const arena_t *arena, const params_t *p, uint64_t seed, ph_msg *msg)
{
    if (params_validate(p, msg) != PH_OK)
        return NULL;
    sim_t *s = calloc(1, sizeof *s);
    if (!s) {
        ph_fail(msg, PH_ENOMEM, "no memory for the simulation");
        return NULL;
    }
    s->w = arena_width(arena), s->h = arena_height(arena), s->stride = s->w + 2 * SIM_BORDER;
    s->ncells = (size_t)s->stride * (s->h + 2 * SIM_BORDER);
    s->arena = arena_copy(arena);
    if (!s->arena || !alloc_grids(s)) {
        sim_destroy(s);
        ph_fail(msg, PH_ENOMEM, "no memory for a %dx%d lattice", s->w, s->h);
        return NULL;
    }
    s->par = *p;
    s->seed = seed;
    s->cache_bytes = CACHE_BYTES;
    s->split_cells = SIM_SPLIT_AUTO;
    tune_init(&s->tune);
    rng_seed(&s->rng, seed);
    /* A second stream for visiting orders lets the motor stage draw its order ahead of
     * the particles it visits (see sim_stage_motor) without reordering model draws. */
    rng_seed(&s->order_rng, seed ^ 0x5bd1e9955bd1e995ULL);
    init_cells(s);
    fill_sentinel(s, s->trail);
    fill_sentinel(s, s->next);
    derive(s, NULL);
    return s;
}

void sim_destroy(sim_t *s)
{
    if (!s)
        return;
    free(s->cell), free(s->trail), free(s->next), free(s->rowsum);
    free(s->light), free(s->stepv), free(s->sens), free(s->sens_off), free(s->p), free(s->order);
    free(s->tmp), free(s->sp.strip_of), free(s->sp.lo), free(s->sp.count), free(s->sp.vacated);
    free(s->sp.moves), free(s->sp.list), free(s->sp.item_of);
    free(s->sp.cnt);
    stim_destroy(s->stim);
    arena_destroy(s->arena);
    free(s);
}

void sim_set_literal_order(sim_t *s, bool literal)
{
    s->literal_order = literal;
}

/* choose_pool decides whether this step's stages use the pool: never without a pool of
 * two threads or more; by default as the tuner's timings say (tune.h); else from the
 * lattice size sim_set_split_cells set. */
static void choose_pool(sim_t *s)
{
    if (pool_threads(s->pool) < 2)
        s->on_pool = false;
    else if (s->split_cells == SIM_SPLIT_AUTO)
        s->on_pool = tune_pool_next(&s->tune, s->waited);
    else
        s->on_pool = (size_t)s->w * (size_t)s->h >= s->split_cells;
}

void sim_set_split_cells(sim_t *s, size_t cells)
{
    s->split_cells = cells;
    tune_again(&s->tune);
    choose_pool(s);
}

size_t sim_split_cells(const sim_t *s)
{
    return s->split_cells;
}


uint32_t sim_step_threads(const sim_t *s)
{
    return pool_threads(step_pool(s));
}

/* tuned: the default (SIM_SPLIT_AUTO) with a pool to choose, so the steps are timed. */
static bool tuned(const sim_t *s)
{
    return s->split_cells == SIM_SPLIT_AUTO && pool_threads(s->pool) > 1;
}

void sim_note_wait(sim_t *s)
{
    s->waited = true;
}

sim_tuning sim_get_tuning(const sim_t *s)
{
    bool timed = tuned(s);
    return (sim_tuning){timed, timed ? s->tune.measurements : 0,
                        timed ? s->tune.last_ns[0] : 0, timed ? s->tune.last_ns[1] : 0};
}

void sim_set_cache_bytes(sim_t *s, size_t bytes)
{
    s->cache_bytes = bytes;
}

static const char *const sched_names[SIM_SCHED_COUNT] = {[SIM_SCHED_SERIAL] = "serial",
                                                         [SIM_SCHED_STRIPS] = "strips"};

const char *sim_scheduler_name(sim_scheduler k)
{
    return (unsigned)k < SIM_SCHED_COUNT ? sched_names[k] : "serial";
}

bool sim_scheduler_parse(const char *name, sim_scheduler *out)
{
    for (int k = 0; name && k < SIM_SCHED_COUNT; k++)
        if (!strcmp(name, sched_names[k])) {
            *out = (sim_scheduler)k;
            return true;
        }
    return false;
}

void sim_set_scheduler(sim_t *s, sim_scheduler k)
{
    s->sched = (unsigned)k < SIM_SCHED_COUNT ? k : SIM_SCHED_SERIAL;
    tune_again(&s->tune); /* the schedulers scale differently */
}

sim_scheduler sim_get_scheduler(const sim_t *s)
{
    return s->sched;
}

ph_err sim_set_pool(sim_t *s, pool_t *pool, ph_msg *msg)
{
    size_t t = pool_threads(pool);
    float *r = lines_alloc(t * rows_stride(s));
    if (!r)
        return ph_fail(msg, PH_ENOMEM, "no memory for the diffusion rows of %zu threads", t);
    free(s->rowsum);
    s->rowsum = r;
    s->pool = pool;
    tune_again(&s->tune);
    choose_pool(s);
    return PH_OK;
}

/* set_ring writes v into the ring of cells just outside the lattice. */
static uint64_t now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000000u + (uint64_t)ts.tv_nsec;
}

/* retune starts a new measurement when the particles are a quarter more or fewer than
 * when the last began: the way that was faster may not be now. */
static void retune(sim_t *s)
{
    uint64_t n = s->n, was = s->tune_n;
    if (s->tune.at > 0 && (4 * n < 3 * was || 4 * n > 5 * was))
        tune_again(&s->tune);
    if (s->tune.at == 0)
        s->tune_n = s->n;
}

/* sim_step runs the four stages. With SIM_SPLIT_AUTO it times them for the tuner: the
 * clock is read twice a step (about 50 ns), and neither way changes a bit. */
void sim_step(sim_t *s)
{
    bool timed = tuned(s);
    if (timed)
        retune(s);
    choose_pool(s);
    uint64_t t0 = timed ? now_ns() : 0;
    sim_stage_project(s);
    sim_stage_motor(s);
    sim_settle(s);
    s->step++;
    if (timed) {
        uint64_t t1 = now_ns();
        tune_took(&s->tune, t1 - t0, t1, s->waited);
    }
    s->waited = false;
}

/* ---- queries ------------------------------------------------------------------------- */

sim_view sim_get_view(const sim_t *s)
{
    sim_view v = {s->w, s->h, s->stride, s->cell, s->trail, s->n, s->p, s->step};
    return v;
}

uint64_t sim_step_count(const sim_t *s)
{
    return s->step;
}

uint64_t sim_seed(const sim_t *s)
{
    return s->seed;
}

uint32_t sim_particle_count(const sim_t *s)
{
    return s->n;
}

uint32_t sim_moves_last(const sim_t *s)
{
    return s->moves_last;
}

uint64_t sim_moves_total(const sim_t *s)
{
    return s->moves_total;
}

double sim_trail_mass(const sim_t *s)
{
    double m = 0;
    for (int y = 0; y < s->h; y++)
        for (int x = 0; x < s->w; x++)
            m += s->trail[pidx(s, x, y)];
    return m;
}

double sim_light_at(sim_t *s, int x, int y)
{
    if (x < 0 || y < 0 || x >= s->w || y >= s->h)
        return 1.0;
    sim_refresh_light(s);
    return s->lit ? s->light[pidx(s, x, y)] : 1.0;
}

/* ---- parameters ---------------------------------------------------------------------- */

const params_t *sim_params(const sim_t *s)
{
    return &s->par;
}

ph_err sim_set_params(sim_t *s, const params_t *p, ph_msg *msg)
{
    ph_err e = params_validate(p, msg);
    if (e)
        return e;
    params_t old = s->par;
    s->par = *p;
    derive(s, &old);
    tune_soon(&s->tune); /* a stage may cost otherwise (random turning, periodic, SO) */
    return PH_OK;
}

ph_err sim_set_param(sim_t *s, const char *name, double value, ph_msg *msg)
{
    params_t p = s->par;
    ph_err e = params_set(&p, name, value, msg);
    return e ? e : sim_set_params(s, &p, msg);
}

/* ---- stimuli ------------------------------------------------------------------------- */

ph_err sim_stim_add(sim_t *s, const stim_t *st, uint32_t max_active, uint32_t *id, ph_msg *msg)
{
    return stim_add(s->stim, st, s->step, max_active, id, msg);
}

ph_err sim_stim_update(sim_t *s, uint32_t id, const stim_t *st, ph_msg *msg)
{
    return stim_update(s->stim, id, st, msg);
}

ph_err sim_stim_set_max_area(sim_t *s, uint64_t cells, ph_msg *msg)
{
    return stim_set_max_area(s->stim, cells, msg);
}

ph_err sim_stim_remove(sim_t *s, uint32_t id, ph_msg *msg)
{
    return stim_remove(s->stim, id, msg);
}

uint32_t sim_stim_clear(sim_t *s, const char *owner)
{
    return stim_clear(s->stim, owner);
}

const stim_store *sim_stimuli(const sim_t *s)
{
    return s->stim;
}

bool sim_stim_set_base(sim_t *s, uint32_t base)
{
    return stim_set_base(s->stim, base);
}

stim_t sim_stim_attract(const sim_t *s, shape_t shape)
{
    stim_t st;
    memset(&st, 0, sizeof st);
    st.kind = STIM_ATTRACT;
    st.shape = shape;
    st.value = s->par.attract_value;
    st.covered = s->par.attract_covered;
    return st;
}

stim_t sim_stim_light(shape_t shape, double weight)
{
    stim_t st;
    memset(&st, 0, sizeof st);
    st.kind = STIM_LIGHT;
    st.shape = shape;
    st.weight = weight;
    return st;
}

/* ---- fingerprint --------------------------------------------------------------------- */

uint64_t sim_hash(const sim_t *s)
{
    uint64_t h = HASH_INIT;
    for (int i = 0; i < params_count(); i++) {
        double v = 0;
        params_get(&s->par, params_info(i)->name, &v, NULL);
        h = hash_f64(h, v);
    }
    h = hash_u64(hash_u64(h, s->step), s->seed);
    h = hash_u64(hash_u64(h, s->rng.s), s->order_rng.s);
    h = hash_u64(hash_u64(h, s->n), s->moves_total);
    if (s->sched != SIM_SCHED_SERIAL) /* a serial world hashes as it always did */
        h = hash_u64(h, 0x5343484400000000ULL | s->sched);
    h = hash_bytes(h, s->p, (size_t)s->n * sizeof *s->p);
    h = hash_bytes(h, s->cell, s->ncells);
    for (int y = 0; y < s->h; y++)
        h = hash_bytes(h, s->trail + pidx(s, 0, y), sizeof(float) * s->w);
    /* The start region decides where `place where=start` puts particles; walls are in
     * the cells already. An arena without one hashes as it always did. */
    const uint8_t *ac = arena_cells(s->arena);
    size_t na = (size_t)s->w * s->h;
    for (size_t i = 0; i < na; i++)
        if (ac[i] == ARENA_START) {
            h = hash_bytes(hash_u64(h, ARENA_START), ac, na);
            break;
        }
    return stim_hash_into(s->stim, h);
}
