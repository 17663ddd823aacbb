/* sim.c - the scheduler step of MODEL.md and the edits made between steps.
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
#include "sim.h"

#include "hash.h"
#include "pool.h"
#include "rng.h"
#include "tune.h"

#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#define DIR_BITS 12
#define DIR_N (1u << DIR_BITS)
#define DIR_SHIFT (32 - DIR_BITS)
#define HALF_TURN 0x80000000u

/* Diffusion sets values below TRAIL_FLOOR to 0 (this also does MODEL.md's clamp of
 * negatives). Far from the collective the damped field decays by orders of magnitude
 * per cell until it reaches subnormal floats, on which every operation costs a hundred
 * times more; 1e-20 is 20 orders of magnitude below a single deposit, so no sensor
 * decision that matters can see the difference. */
#define TRAIL_FLOOR 1e-20f

/* Grids larger than this (bytes of one field; 1024x1024 cells) no longer fit the caches:
 * the stages then prefetch, which costs more instructions than it saves below it. */
#define CACHE_BYTES ((size_t)1 << 22)
/* The strips scheduler (sim_stage_motor): K strips of rows, an even number. */
#define STRIP_ROWS 8    /* the least height of a strip */
#define COLOURS 4       /* strips k and k + COLOURS move at once; K is a multiple */
#define MAX_CHUNKS 256  /* the particle array's most pieces in the parallel sort */
/* A job item of the sort takes LANES chunks: scattering, it moves a particle of each in
 * turn. Consecutive particles mostly go to one strip (the array is in the last step's
 * strip order), so one chunk's places chain each store to the increment before it
 * through memory; four chains run at once (scattering at the paper's scale on one thread:
 * 15 us a step with one chunk, 6.7 with four). */
#define LANES 4
/* What two threads write must not share a cache line: on this project's VMs a line
 * written in turn by both cores costs 200 to 400 ns each time it moves. The per-thread
 * diffusion rows and the sort's per-chunk counts are therefore each cut to whole lines
 * (LINE_WORDS 4-byte words) and allocated on a line: with the rows of two threads in one
 * line, diffusion at the paper's scale took 19 us on two threads against 13.7 on one (10
 * once apart). */
#define LINE_WORDS 16
typedef struct {
    uint32_t k;           /* strips */
    uint32_t *strip_of;   /* per row: its strip this step */
    uint32_t *lo, *count; /* per strip (and the bucket K of particles that stay put) */
    uint32_t *vacated, *moves; /* per strip: deferred vacates, successful moves */
    uint32_t *list;       /* the strips of one colour, in lattice order from row 0 */
    uint32_t *item_of;    /* per entry of list: the pool item that moves it (balance) */
    uint32_t *cnt;        /* per chunk and bucket: particles, then where they go */
    uint32_t cnt_stride;  /* a chunk's counts: K + 1 rounded up to whole lines */
    uint64_t draw_key, strip_key;
    uint32_t chunks, groups; /* chunks of the sort: LANES per group, a group per item */
    uint32_t top; /* where the particles of the strip holding row 0 begin, after a step */
    uint32_t first; /* the group holding top: the pool's item 0 (see group_of) */
    /* This step's regions (plan_regions): region r is the strips [from[r], from[r + 1])
     * in lattice order from the one holding row 0, the particles [at[r], at[r + 1])
     * counted from top round the array, and the rows [row[r], row[r + 1]). */
    uint32_t regions;
    uint32_t from[POOL_MAX_THREADS + 1], at[POOL_MAX_THREADS + 1];
    int row[POOL_MAX_THREADS + 1];
    uint64_t planned_step; /* the step the regions were planned for, with ... */
    uint32_t planned_n, planned_threads; /* ... this many particles and threads */
} strip_plan;

struct sim {
    int w, h, stride;
    size_t ncells;       /* padded cells: stride * (h + 2 * SIM_BORDER) */
    uint8_t *cell;       /* SIM_FREE / SIM_OCCUPIED / SIM_WALL; the border is wall */
    float *trail, *next; /* the field, and the buffer diffusion writes into */
    float *rowsum;       /* diffusion scratch: three rows per pool thread */
    float keep;          /* (1 - damping) / 9: what a free cell keeps of its 3x3 sum */
    float *light;        /* light weight per cell, valid when lit */
    bool lit;
    uint64_t light_version;
    arena_t *arena; /* walls and start region, kept in step with wall edits */
    sim_particle *p;
    uint32_t *order; /* a visiting order; the strips scheduler's buckets, then vacates */
    sim_particle *tmp; /* the strips scheduler sorts p into it */
    uint32_t n, cap;
    rng_t rng;       /* the model's draws: pID, pCD, new headings, placement */
    rng_t order_rng; /* the visiting orders of the stages */
    uint64_t seed, step;
    params_t par;
    /* Derived from par by derive(). */
    uint32_t sa_b, ra_b, pid_thr, pcd_thr;
    float dep;
    float (*stepv)[2]; /* SS * (cos, sin) per direction */
    int8_t (*sens)[2]; /* rounded SO * (cos, sin) per direction (SO <= 32) */
    int32_t *sens_off; /* the same offsets as grid index differences */
    stim_store *stim;
    uint32_t moves_last;
    uint64_t moves_total;
    bool literal_order; /* shuffle the sensory stage even when order cannot matter */
    size_t cache_bytes; /* CACHE_BYTES; tests lower it to run the prefetching variants */
    pool_t *pool;       /* borrowed; NULL runs every stage on the caller */
    size_t split_cells; /* SIM_SPLIT_AUTO, or the lattice size from which the pool is used */
    bool on_pool;       /* whether this step's stages use the pool (choose_pool) */
    tune_t tune;        /* with SIM_SPLIT_AUTO: the timings that choose */
    uint32_t tune_n;    /* the particles when the tuner last began to measure */
    bool waited;        /* sim_note_wait since the last step */
    sim_scheduler sched;
    strip_plan sp; /* the strips scheduler's bookkeeping (see "strips" below) */
};

static pool_t *step_pool(const sim_t *s);

static inline size_t pidx(const sim_t *s, int x, int y)
{
    return (size_t)(y + SIM_BORDER) * s->stride + (size_t)(x + SIM_BORDER);
}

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

static void derive_keep(sim_t *s)
{
    s->keep = (float)((1.0 - s->par.damping) / 9.0);
}

static void set_ring(const sim_t *s, float *t, float v);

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
        derive_keep(s);
    /* A periodic run leaves the wrapped trail in the rings; fixed boundaries need them
     * to read as off-lattice (diffusion writes no ring, so each buffer keeps its -1). */
    if (old && old->periodic && !s->par.periodic) {
        set_ring(s, s->trail, -1.0f);
        set_ring(s, s->next, -1.0f);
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

/* line_words rounds a count of 4-byte words up to whole cache lines. */
static inline size_t line_words(size_t words)
{
    return (words + LINE_WORDS - 1) / LINE_WORDS * LINE_WORDS;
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

/* rows_stride is one thread's diffusion scratch: three rows, in whole lines. */
static inline size_t rows_stride(const sim_t *s)
{
    return line_words((size_t)3 * s->w);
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

/* ---- the scheduler step -------------------------------------------------------------- */

#define AHEAD 16 /* prefetch distance, in particles (a power of two) */

/* shuffle fills the index array with a fresh uniformly random order (Fisher-Yates,
 * drawing from the order stream). */
static void shuffle(sim_t *s)
{
    uint32_t *o = s->order;
    rng_t r = s->order_rng; /* a local copy: stores through o cannot alias it */
    for (uint32_t i = 0; i < s->n; i++)
        o[i] = i;
    for (uint32_t i = s->n; i > 1; i--) {
        uint32_t j = rng_below(&r, i);
        uint32_t t = o[i - 1];
        o[i - 1] = o[j];
        o[j] = t;
    }
    s->order_rng = r;
}

void sim_stage_project(sim_t *s)
{
    stim_expire(s->stim, s->step);
    stim_project(s->stim, s->cell, s->trail);
}

/* geom is what a particle's step needs of the world, copied into locals by the motor
 * loops: through `sim_t *` every byte store to the cells might alias it, and the compiler
 * would reload it per particle. */
typedef struct {
    const float (*stepv)[2];
    int w, h;
    bool periodic;
} geom;

static inline geom geom_of(const sim_t *s)
{
    return (geom){.stepv = (const float(*)[2])s->stepv, .w = s->w, .h = s->h,
                  .periodic = s->par.periodic};
}

/* bound keeps an advanced internal position on the lattice: fixed boundaries reflect it
 * and mirror the heading, periodic ones wrap it. */
static inline void bound(const geom *g, float *nx, float *ny, uint32_t *heading)
{
    float hx = (float)g->w - 0.5f, hy = (float)g->h - 0.5f;
    if (g->periodic) {
        if (*nx < -0.5f)
            *nx += (float)g->w;
        else if (*nx >= hx)
            *nx -= (float)g->w;
        if (*ny < -0.5f)
            *ny += (float)g->h;
        else if (*ny >= hy)
            *ny -= (float)g->h;
        return;
    }
    if (*nx < -0.5f || *nx >= hx) {
        *nx = *nx < -0.5f ? -1.0f - *nx : 2.0f * hx - *nx;
        *heading = HALF_TURN - *heading;
    }
    if (*ny < -0.5f || *ny >= hy) {
        *ny = *ny < -0.5f ? -1.0f - *ny : 2.0f * hy - *ny;
        *heading = 0u - *heading;
    }
}

static inline void reset_position(sim_particle *q)
{
    q->fx = q->x;
    q->fy = q->y;
}

/* The pieces of the motor stage both schedulers share, so that a change to the model
 * (or a mutant of tests/mutants) reaches both. */

static inline bool oscillatory(const sim_t *s)
{
    return s->par.oscillatory;
}

/* nearest rounds a coordinate to the nearest cell: positions are > -1.5 (a step is at
 * most one cell), so adding 1.5 makes truncation a floor. */
static inline int nearest(float v)
{
    return (int)(v + 1.5f) - 1;
}

/* aim is MODEL.md's step 3: the advanced internal position (*nx, *ny), kept on the
 * lattice (which may mirror *heading), and the cell (*tx, *ty) it rounds to. Both
 * schedulers call it; the strips scheduler twice, so that the strip a particle is given
 * to is the strip of the cell it then aims at. */
static inline void aim(const geom *g, const sim_particle *q, uint32_t *heading, float *nx,
                       float *ny, int *tx, int *ty)
{
    uint32_t b = *heading >> DIR_SHIFT;
    *nx = q->fx + g->stepv[b][0], *ny = q->fy + g->stepv[b][1];
    *tx = nearest(*nx), *ty = nearest(*ny);
    if ((unsigned)*tx >= (unsigned)g->w || (unsigned)*ty >= (unsigned)g->h) {
        bound(g, nx, ny, heading);
        /* A position reflected onto the very edge may round one cell off the lattice:
         * that cell is border, a wall, and the particle is simply blocked. */
        *tx = nearest(*nx), *ty = nearest(*ny);
    }
}

/* land is steps 5 and 6 at the target cell: a free one is taken and gets depT (the old
 * cell is the caller's to free). Returns what the cell held: SIM_FREE means it moved. */
static inline uint8_t land(uint8_t *restrict cell, float *restrict trail, size_t to, float dep)
{
    uint8_t c = cell[to];
    if (c == SIM_FREE) {
        cell[to] = SIM_OCCUPIED;
        trail[to] += dep;
    }
    return c;
}

/* resets: a blocked particle resets its position and heading at a wall and, outside
 * oscillatory mode, at any occupied cell but its own. */
static inline bool resets(uint8_t c, bool osc, size_t to, size_t from)
{
    return c == SIM_WALL || (!osc && to != from);
}

/* motor_ctx holds the loop invariants of the motor stage in locals the compiler can
 * keep in registers (through `sim_t *` every store might alias them). */
typedef struct {
    uint8_t *restrict cell;
    float *restrict trail;
    geom g;
    rng_t rng;
    size_t S;
    uint32_t pid_thr, pcd_thr;
    float dep;
    uint32_t moves;
} motor_ctx;

static inline __attribute__((always_inline)) void motor_one(motor_ctx *m, sim_particle *q,
                                                            const bool osc, const bool pcd)
{
    /* One draw serves two decisions: its low half the pID reset, its high half the
     * heading a reset particle takes (used only then). */
    uint64_t draw = rng_u64(&m->rng);
    if (osc && (uint32_t)draw < m->pid_thr)
        reset_position(q);
    if (pcd && rng_u32(&m->rng) < m->pcd_thr) {
        q->heading = rng_u32(&m->rng);
        reset_position(q);
        return;
    }
    float nx, ny;
    int tx, ty;
    aim(&m->g, q, &q->heading, &nx, &ny, &tx, &ty);
    size_t from = (q->y + SIM_BORDER) * m->S + q->x + SIM_BORDER;
    size_t to = (ty + SIM_BORDER) * m->S + tx + SIM_BORDER;
    /* Dense collectives block most moves, so "blocked" is the predicted branch. */
    uint8_t c = land(m->cell, m->trail, to, m->dep);
    if (c == SIM_FREE) {
        m->cell[from] = SIM_FREE;
        q->x = (uint16_t)tx, q->y = (uint16_t)ty;
        q->fx = nx, q->fy = ny;
        m->moves++;
    } else if (resets(c, osc, to, from)) {
        reset_position(q);
        q->heading = (uint32_t)(draw >> 32);
    } else {
        /* Oscillatory and blocked: keep heading and the advanced position, so the
         * particle keeps pushing; this inertia is the whole oscillation mechanism.
         * (A target that is its own cell is no block at all: it advances too.) */
        q->fx = nx, q->fy = ny;
    }
}

/* prefetch_target asks for the cells a particle will probably move to (a hint only:
 * a reset of its internal position may change the target). */
static inline void prefetch_target(const motor_ctx *m, const sim_particle *q)
{
    uint32_t b = q->heading >> DIR_SHIFT;
    int tx = (int)(q->fx + m->g.stepv[b][0] + 0.5f);
    int ty = (int)(q->fy + m->g.stepv[b][1] + 0.5f); /* a hint: any border cell will do */
    size_t to = (ty + SIM_BORDER) * m->S + tx + SIM_BORDER;
    __builtin_prefetch(&m->cell[to], 1);
    __builtin_prefetch(&m->trail[to], 1);
}

/* swap_particles exchanges two 16-byte particles as two vector moves. */
static inline void swap_particles(sim_particle *a, sim_particle *b)
{
    unsigned char ta[sizeof *a], tb[sizeof *b];
    memcpy(ta, a, sizeof ta);
    memcpy(tb, b, sizeof tb);
    memcpy(a, tb, sizeof tb);
    memcpy(b, ta, sizeof ta);
}

/* The motor stage visits the particles in a fresh uniformly random order by running
 * the forward Fisher-Yates shuffle of the particle array itself and moving each particle
 * as soon as it is drawn: position i receives a uniform pick among positions i..n-1.
 * The picks come from their own stream, drawn 2 * AHEAD positions early, so the picked
 * particle and, AHEAD positions early, the cells it will probably move to are already
 * being fetched when it is its turn. */
#define PICKS (2 * AHEAD)
_Static_assert((PICKS & (PICKS - 1)) == 0, "PICKS indexes a ring by masking: a power of two");

/* motor_pass is the loop of the motor stage; osc, pcd and far are constants at each
 * call below, so each of the variants compiles without their tests. */
static inline __attribute__((always_inline)) void motor_pass(sim_t *s, motor_ctx *m, const bool osc,
                                                             const bool pcd, const bool far)
{
    sim_particle *p = s->p;
    const uint32_t n = s->n;
    rng_t order = s->order_rng;
    uint32_t pick[PICKS];
    for (uint32_t i = 0; i < PICKS && i < n; i++) {
        pick[i] = i + rng_below(&order, n - i);
        __builtin_prefetch(&p[pick[i]], 1);
    }
    for (uint32_t i = 0; i < n; i++) {
        uint32_t j = pick[i & (PICKS - 1)];
        if (i + PICKS < n) {
            uint32_t ahead = i + PICKS + rng_below(&order, n - i - PICKS);
            pick[i & (PICKS - 1)] = ahead;
            __builtin_prefetch(&p[ahead], 1);
        }
        if (far && i + AHEAD < n)
            prefetch_target(m, &p[pick[(i + AHEAD) & (PICKS - 1)]]);
        swap_particles(&p[i], &p[j]);
        motor_one(m, &p[i], osc, pcd);
    }
    s->order_rng = order;
}

static void motor_serial(sim_t *s)
{
    motor_ctx m = {.cell = s->cell,
                   .trail = s->trail,
                   .g = geom_of(s),
                   .rng = s->rng,
                   .S = (size_t)s->stride,
                   .pid_thr = s->pid_thr,
                   .pcd_thr = s->pcd_thr,
                   .dep = s->dep,
                   .moves = 0};
    bool osc = oscillatory(s), pcd = s->pcd_thr != 0;
    /* Within the caches the target prefetch costs more instructions than it saves. */
    bool far = s->ncells * sizeof(float) > s->cache_bytes;
    if (far)
        motor_pass(s, &m, osc, pcd, true);
    else if (osc && !pcd)
        motor_pass(s, &m, true, false, false);
    else if (!osc && !pcd)
        motor_pass(s, &m, false, false, false);
    else
        motor_pass(s, &m, osc, pcd, false);
    s->rng = m.rng;
    s->moves_last = m.moves;
    s->moves_total += m.moves;
}

/* ---- the strips scheduler -------------------------------------------------------------
 *
 * The serial motor stage cannot be split: two particles may aim at one cell, and which
 * moves depends on which goes first. The strips scheduler gives each particle to the
 * strip of rows its target lies in (the cell its advanced internal position rounds to,
 * which after MODEL.md's pID reset is one step from its own cell). Strips of one colour
 * (k mod COLOURS) hold disjoint targets, so their particles can move at once: a strip's
 * particles read and write only cells of their own strip, except that a mover leaves its
 * old cell, which may lie in another strip. If that strip is of another colour it is not
 * being processed, and the cell is freed at once; if it is of the same colour (a particle
 * whose internal position has run 3 strips or more ahead of its cell), the cell stays
 * occupied until the phase ends, as if the mover had come after that strip's particles.
 * (With 2 colours that happened from 9 rows on, often in an oscillating blob; with 4,
 * from 25.)
 *
 * What stays random: the strips' offset and the colours' order are drawn each step,
 * so that no row is a boundary for long; each strip visits its particles in a fresh
 * uniformly random order from its own stream (derived from the model's stream, the step
 * and the strip); the pID and pCD draws of particle i come from a hash of a per-step key
 * and i. None of it depends on which thread runs what, so the state is the same for any
 * number of threads (unit.threads).
 *
 * One step: plan (offset, colours, keys) -> classify and count per chunk (parallel) ->
 * prefix sums -> scatter the particles into strip order (parallel) -> for each colour in
 * turn, its strips (parallel), then its deferred vacates. The particle array
 * ends in strip order, random within each strip, which also keeps a strip's cells in the
 * cache at a million particles.
 */

#define GOLDEN 0x9e3779b97f4a7c15ULL

/* draw_at is particle i's draw of this step: a wyrand step from a key spaced by i. */
static inline uint64_t draw_at(uint64_t key, uint32_t i)
{
    rng_t r = {key + (uint64_t)i * GOLDEN};
    return rng_u64(&r);
}

/* plan_strips draws the step's offset, colour order and keys, and maps rows to strips. */
static void plan_strips(sim_t *s, uint32_t order[COLOURS])
{
    strip_plan *sp = &s->sp;
    uint32_t offset = rng_below(&s->order_rng, (uint32_t)s->h);
    for (uint32_t c = 0; c < COLOURS; c++)
        order[c] = c;
    for (uint32_t c = COLOURS; c > 1; c--) {
        uint32_t j = rng_below(&s->order_rng, c), t = order[c - 1];
        order[c - 1] = order[j], order[j] = t;
    }
    sp->draw_key = rng_u64(&s->order_rng);
    sp->strip_key = rng_u64(&s->rng);
    for (int y = 0; y < s->h; y++) {
        uint32_t r = ((uint32_t)y + (uint32_t)s->h - offset) % (uint32_t)s->h;
        sp->strip_of[y] = (uint32_t)((uint64_t)r * sp->k / (uint32_t)s->h);
    }
}

/* target_row is the row a particle will aim at. */
static inline int target_row(const geom *g, const sim_particle *q)
{
    uint32_t hd = q->heading;
    float nx, ny;
    int tx, ty;
    aim(g, q, &hd, &nx, &ny, &tx, &ty);
    /* One row off the lattice is border (a wall): reading it races with nothing. */
    return ty < 0 ? 0 : ty >= g->h ? g->h - 1 : ty;
}

/* classify_ctx is what classifying needs, in locals (see geom). */
typedef struct {
    geom g;
    const uint32_t *strip_of;
    uint64_t draw_key;
    uint32_t k, pid_thr, pcd_thr;
    bool osc;
} classify_ctx;

/* classify_one makes particle i's pID and pCD decisions and returns its bucket: the
 * strip of its target, or k for a particle that turned at random and stays put. */
static inline uint32_t classify_one(const classify_ctx *x, sim_particle *q, uint32_t i)
{
    uint64_t d = draw_at(x->draw_key, i);
    if (x->osc && (uint32_t)d < x->pid_thr)
        reset_position(q);
    if (x->pcd_thr && (uint32_t)(d >> 32) < x->pcd_thr) {
        q->heading = (uint32_t)draw_at(x->draw_key ^ GOLDEN, i);
        reset_position(q);
        return x->k;
    }
    return x->strip_of[target_row(&x->g, q)];
}

static inline void chunk_range(const sim_t *s, uint32_t c, uint32_t *lo, uint32_t *hi)
{
    *lo = (uint32_t)((uint64_t)s->n * c / s->sp.chunks);
    *hi = (uint32_t)((uint64_t)s->n * (c + 1) / s->sp.chunks);
}

/* group_of maps the pool's items onto groups from the one holding row 0's particles, as
 * sense_job does: the caller (items from the front) then sorts the particles of the rows
 * from 0 down that it moved, sensed and diffused in the step before, and a worker (items
 * from the back) those from the last row up, so each finds them in its own cache. Which
 * thread sorts a group changes nothing: each chunk's places are its own (place_buckets). */
static inline uint32_t group_of(const sim_t *s, uint32_t item)
{
    return (item + s->sp.first) % s->sp.groups;
}

/* lanes_of gives group g's chunks (their first particles and lengths) and the least length. */
static uint32_t lanes_of(const sim_t *s, uint32_t g, uint32_t lo[LANES], uint32_t len[LANES])
{
    uint32_t least = UINT32_MAX;
    for (uint32_t l = 0; l < LANES; l++) {
        uint32_t hi;
        chunk_range(s, g * LANES + l, &lo[l], &hi);
        len[l] = hi - lo[l];
        least = len[l] < least ? len[l] : least;
    }
    return least;
}

static void classify_job(void *ctx, uint32_t item, uint32_t thread)
{
    (void)thread;
    sim_t *s = ctx;
    uint32_t g = group_of(s, item), nb = s->sp.k + 1, lo[LANES], len[LANES];
    uint32_t *restrict bucket = s->order;
    sim_particle *restrict p = s->p;
    const classify_ctx x = {.g = geom_of(s),
                            .strip_of = s->sp.strip_of,
                            .draw_key = s->sp.draw_key,
                            .k = s->sp.k,
                            .pid_thr = s->pid_thr,
                            .pcd_thr = s->pcd_thr,
                            .osc = oscillatory(s)};
    (void)lanes_of(s, g, lo, len);
    /* Classifying has enough work of its own to hide the chain: one chunk at a time
     * (taking them in turn, as scatter_job does, was slower: 40 against 29 us). */
    for (uint32_t l = 0; l < LANES; l++) {
        uint32_t *restrict cnt = s->sp.cnt + (size_t)(g * LANES + l) * s->sp.cnt_stride;
        memset(cnt, 0, sizeof(uint32_t) * nb);
        for (uint32_t i = lo[l]; i < lo[l] + len[l]; i++) {
            uint32_t b = classify_one(&x, &p[i], i);
            bucket[i] = b;
            cnt[b]++;
        }
    }
}

/* place_buckets turns the per-chunk counts into where each chunk's particles of each
 * bucket go: a stable counting sort, whose result does not depend on the chunks. */
static void place_buckets(sim_t *s)
{
    strip_plan *sp = &s->sp;
    uint32_t nb = sp->k + 1, at = 0;
    for (uint32_t b = 0; b < nb; b++) {
        sp->lo[b] = at;
        for (uint32_t c = 0; c < sp->chunks; c++) {
            uint32_t *v = &sp->cnt[(size_t)c * sp->cnt_stride + b], m = *v;
            *v = at;
            at += m;
        }
        sp->count[b] = at - sp->lo[b];
    }
}

static void scatter_job(void *ctx, uint32_t item, uint32_t thread)
{
    (void)thread;
    sim_t *s = ctx;
    uint32_t g = group_of(s, item), lo[LANES], len[LANES];
    const uint32_t *restrict bucket = s->order;
    const sim_particle *restrict p = s->p;
    sim_particle *restrict to = s->tmp;
    uint32_t *pos[LANES];
    uint32_t least = lanes_of(s, g, lo, len);
    for (uint32_t l = 0; l < LANES; l++)
        pos[l] = s->sp.cnt + (size_t)(g * LANES + l) * s->sp.cnt_stride;
    for (uint32_t i = 0; i < least; i++)
        for (uint32_t l = 0; l < LANES; l++) {
            uint32_t j = lo[l] + i;
            to[pos[l][bucket[j]]++] = p[j];
        }
    for (uint32_t l = 0; l < LANES; l++)
        for (uint32_t j = lo[l] + least; j < lo[l] + len[l]; j++)
            to[pos[l][bucket[j]]++] = p[j];
}

/* strip_ctx is what moving strip k needs, in locals (see geom). */
typedef struct {
    uint8_t *restrict cell;
    float *restrict trail;
    uint32_t *restrict vacated; /* where the deferred vacates go */
    const uint32_t *strip_of;
    geom g;
    rng_t rng;
    size_t S;
    float dep;
    uint32_t k, deferred;
} strip_ctx;

/* strip_one is motor_one's steps 3 to 6 for a particle of strip k (steps 1 and 2 were
 * taken when it was classified). Returns whether it moved. */
static inline bool strip_one(strip_ctx *x, sim_particle *q, const bool osc)
{
    float nx, ny;
    int tx, ty;
    aim(&x->g, q, &q->heading, &nx, &ny, &tx, &ty);
    size_t from = (q->y + SIM_BORDER) * x->S + q->x + SIM_BORDER;
    size_t to = (ty + SIM_BORDER) * x->S + tx + SIM_BORDER;
    uint8_t c = land(x->cell, x->trail, to, x->dep);
    if (c == SIM_FREE) {
        uint32_t home = x->strip_of[q->y];
        if (home == x->k || home % COLOURS != x->k % COLOURS)
            x->cell[from] = SIM_FREE;
        else /* a cell of a strip being processed now: freed when the phase ends */
            x->vacated[x->deferred++] = (uint32_t)from;
        q->x = (uint16_t)tx, q->y = (uint16_t)ty;
        q->fx = nx, q->fy = ny;
        return true;
    }
    if (resets(c, osc, to, from)) {
        reset_position(q);
        q->heading = rng_u32(&x->rng);
    } else {
        q->fx = nx, q->fy = ny; /* oscillatory and blocked: keep pushing */
    }
    return false;
}

/* strip_pass is run_strip's loop; osc is a constant at each call, as in motor_pass. */
static inline __attribute__((always_inline)) uint32_t strip_pass(strip_ctx *x, sim_particle *p,
                                                                 uint32_t n, const bool osc)
{
    uint32_t moves = 0;
    for (uint32_t i = 0; i < n; i++) {
        swap_particles(&p[i], &p[i + rng_below(&x->rng, n - i)]);
        moves += strip_one(x, &p[i], osc);
    }
    return moves;
}

/* run_strip visits strip k's particles in a fresh uniformly random order (forward
 * Fisher-Yates on its range of the array, moving each particle as it is drawn). */
static void run_strip(sim_t *s, uint32_t k)
{
    strip_plan *sp = &s->sp;
    strip_ctx x = {.cell = s->cell,
                   .trail = s->trail,
                   .vacated = s->order + sp->lo[k],
                   .strip_of = sp->strip_of,
                   .g = geom_of(s),
                   .S = (size_t)s->stride,
                   .dep = s->dep,
                   .k = k,
                   .deferred = 0};
    rng_seed(&x.rng, sp->strip_key + (uint64_t)k * GOLDEN);
    sim_particle *p = s->p + sp->lo[k];
    uint32_t n = sp->count[k];
    sp->moves[k] = oscillatory(s) ? strip_pass(&x, p, n, true) : strip_pass(&x, p, n, false);
    sp->vacated[k] = x.deferred;
}

/* ---- regions: one part of the lattice per thread, for every stage of a step ----------
 *
 * On this project's VMs a cache line written by one core costs the other 200 ns or more
 * to read (a line's round trip between two threads: 370 to 440 ns), so what decides the
 * speed of a step on two threads is whether each stage finds its data where the stage
 * before left it. The strips scheduler therefore cuts each step once into regions, one
 * per thread, of about equal particles, on strip boundaries, and gives region r to the
 * pool as item r in every stage: the strips of each colour (region_job; a few of them
 * moved to another item where the colour's strips are uneven, see balance_colour), the
 * sensory stage's particles and diffusion's rows. The pool's caller takes items from the front
 * and a worker from the back, so the same thread tends to take the same region in every
 * stage (any thread may run any item: the bits never depend on it). */

/* plan_regions cuts this step's strips into one region per pool thread. */
static void plan_regions(sim_t *s)
{
    strip_plan *sp = &s->sp;
    uint32_t t = pool_threads(step_pool(s)), top = sp->strip_of[0], total = 0;
    t = t < sp->k ? t : sp->k;
    for (uint32_t k = 0; k < sp->k; k++)
        total += sp->count[k];
    uint32_t r = 0, sum = 0;
    sp->from[0] = 0, sp->at[0] = 0;
    for (uint32_t j = 0; j < sp->k && r + 1 < t; j++) {
        /* Region r + 1 begins at the strip that holds the (r + 1) / t point of the
         * particles if most of the strip lies past it (else at the strip after it). */
        uint32_t c = sp->count[(top + j) % sp->k];
        if ((2 * (uint64_t)sum + c) * t >= 2 * (uint64_t)total * (r + 1) && j > sp->from[r])
            r++, sp->from[r] = j, sp->at[r] = sum;
        sum += c;
    }
    sp->regions = r + 1;
    sp->from[sp->regions] = sp->k, sp->at[sp->regions] = s->n;
    /* Rows: a region's strips run down from row 0, but the strip holding row 0 also holds
     * the last rows (strips are cut from the step's offset), which go to the last region. */
    int y = 0;
    sp->row[0] = 0;
    for (uint32_t q = 1; q < sp->regions; q++) {
        while (y < s->h && (sp->strip_of[y] + sp->k - top) % sp->k < sp->from[q])
            y++;
        sp->row[q] = y;
    }
    sp->row[sp->regions] = s->h;
    sp->planned_step = s->step, sp->planned_n = s->n;
    sp->planned_threads = pool_threads(step_pool(s));
}

/* regions_fresh: whether the regions were planned for this step's particles (the
 * sensory and diffusion stages run alone in tests, and particles come and go between
 * steps; stale regions would cost only speed, but a count that no longer fits must not
 * be used). */
static bool regions_fresh(const sim_t *s)
{
    return s->sched == SIM_SCHED_STRIPS && s->sp.planned_step == s->step &&
           s->sp.planned_n == s->n && s->sp.planned_threads == pool_threads(step_pool(s));
}

typedef struct {
    sim_t *s;
    uint32_t m; /* the colour's occupied strips: sp->list[0 .. m) */
} colour_ctx;

/* region_job moves the strips of this colour given to item `item`, in lattice order. */
static void region_job(void *ctx, uint32_t item, uint32_t thread)
{
    (void)thread;
    const colour_ctx *x = ctx;
    const strip_plan *sp = &x->s->sp;
    for (uint32_t i = 0; i < x->m; i++)
        if (sp->item_of[i] == item)
            run_strip(x->s, sp->list[i]);
}

/* heaviest_lightest finds the items of most and least particles. */
static void heaviest_lightest(const uint32_t *load, uint32_t items, uint32_t *hi, uint32_t *lo)
{
    *hi = 0, *lo = 0;
    for (uint32_t r = 1; r < items; r++) {
        if (load[r] > load[*hi])
            *hi = r;
        if (load[r] < load[*lo])
            *lo = r;
    }
}

/* balance_colour gives each of a colour's m occupied strips to an item: first its
 * region's (item_of holds the regions on entry: the thread that has their cells in
 * cache), then, while a strip moved from the most loaded item to the least loaded evens
 * them out, the strip that evens them most, at most m times. A colour of the paper's blob
 * has about 5 occupied strips of 300 to 600 particles, and the regions (cut over all four
 * colours) split them 3 to 2: the larger part held 29 % over half the colour's particles,
 * and the other thread waited for it in each colour; after the moves, 8 % (`core_bench
 * --only a`; swaps too gave 7.5 %). Which item moves a strip changes no bit: a colour's
 * strips touch disjoint cells. */
static void balance_colour(strip_plan *sp, uint32_t m)
{
    uint32_t load[POOL_MAX_THREADS] = {0};
    for (uint32_t i = 0; i < m; i++)
        load[sp->item_of[i]] += sp->count[sp->list[i]];
    for (uint32_t moves = 0; moves < m && sp->regions > 1; moves++) {
        uint32_t hi, lo, best = m, best_even = 0;
        heaviest_lightest(load, sp->regions, &hi, &lo);
        uint32_t gap = load[hi] - load[lo];
        for (uint32_t i = 0; i < m; i++) {
            uint32_t c = sp->count[sp->list[i]];
            uint32_t even = c < gap - c ? c : gap - c; /* what the larger side loses */
            if (sp->item_of[i] == hi && c < gap && even > best_even)
                best = i, best_even = even;
        }
        if (best == m)
            break;
        sp->item_of[best] = lo;
        load[hi] -= sp->count[sp->list[best]], load[lo] += sp->count[sp->list[best]];
    }
}

/* run_colour moves the strips of one colour on the pool (see balance_colour), then frees
 * the cells their movers left in each other's strips. The order they run in changes
 * nothing: a colour's strips touch disjoint cells. */
static void run_colour(sim_t *s, uint32_t colour)
{
    strip_plan *sp = &s->sp;
    uint32_t m = 0, top = sp->strip_of[0], r = 0;
    for (uint32_t j = 0; j < sp->k; j++) {
        uint32_t k = (top + j) % sp->k;
        while (j >= sp->from[r + 1])
            r++;
        if (k % COLOURS == colour && sp->count[k])
            sp->item_of[m] = r, sp->list[m++] = k;
    }
    balance_colour(sp, m);
    colour_ctx x = {s, m};
    pool_run(step_pool(s), region_job, &x, sp->regions);
    for (uint32_t i = 0; i < m; i++) {
        uint32_t k = sp->list[i];
        for (uint32_t v = 0; v < sp->vacated[k]; v++)
            s->cell[s->order[sp->lo[k] + v]] = SIM_FREE;
        s->moves_last += sp->moves[k];
    }
}

static void motor_strips(sim_t *s)
{
    strip_plan *sp = &s->sp;
    uint32_t order[COLOURS];
    plan_strips(s, order);
    uint32_t t = pool_threads(step_pool(s));
    sp->groups = t == 1 ? 1 : 4 * t;
    if (sp->groups > MAX_CHUNKS / LANES)
        sp->groups = MAX_CHUNKS / LANES;
    sp->chunks = sp->groups * LANES;
    sp->first = s->n ? (uint32_t)((uint64_t)(sp->top % s->n) * sp->groups / s->n) : 0;
    pool_run(step_pool(s), classify_job, s, sp->groups);
    place_buckets(s);
    plan_regions(s);
    pool_run(step_pool(s), scatter_job, s, sp->groups);
    sim_particle *tmp = s->p;
    s->p = s->tmp, s->tmp = tmp;
    s->moves_last = 0;
    for (uint32_t c = 0; c < COLOURS; c++)
        run_colour(s, order[c]);
    s->moves_total += s->moves_last;
    sp->top = sp->lo[sp->strip_of[0]];
}

void sim_stage_motor(sim_t *s)
{
    if (s->sched == SIM_SCHED_STRIPS)
        motor_strips(s);
    else
        motor_serial(s);
}

static void refresh_light(sim_t *s)
{
    uint64_t v = stim_light_version(s->stim);
    if (v != s->light_version) {
        s->lit = stim_build_light(s->stim, s->light);
        s->light_version = v;
    }
}

static inline int wrap(int v, int n)
{
    v %= n;
    return v < 0 ? v + n : v;
}

/* sample reads the trail at the sensor pointing along `angle`, weighted by light;
 * a sensor off a fixed lattice sets *outside. */
static inline float sample(const sim_t *s, const sim_particle *q, uint32_t angle, bool *outside)
{
    const int8_t *d = s->sens[angle >> DIR_SHIFT];
    int x = q->x + d[0], y = q->y + d[1];
    if ((unsigned)x >= (unsigned)s->w || (unsigned)y >= (unsigned)s->h) {
        if (!s->par.periodic) {
            *outside = true;
            return 0.0f;
        }
        x = wrap(x, s->w), y = wrap(y, s->h);
    }
    size_t i = pidx(s, x, y);
    return s->lit ? s->trail[i] * s->light[i] : s->trail[i];
}

/* turn_of applies the turning rules of MODEL.md as arithmetic rather than branches:
 * the comparisons are unpredictable, and mispredictions dominated this stage.
 * Returns +1 (rotate +RA), -1 (rotate -RA) or 0 (keep). */
static inline int turn_of(float f, float fl, float fr, int random_right)
{
    int keep = (f > fl) & (f > fr);
    if (random_right >= 0 && (f < fl) & (f < fr))
        return keep ? 0 : 2 * random_right - 1;
    /* To the larger side; when both sides are stronger and equal, -RA. With fl >= fr,
     * "both stronger" is f < fr. */
    int minus = (fr < fl) | (f < fr);
    int t = fl < fr ? 1 : -minus;
    return keep ? 0 : t;
}

/* turn_of_bits is turn_of on the bit patterns of non-negative floats, whose integer
 * order is their numeric order: integer compares are cheaper, and a negative pattern
 * (the border's -1) is "off the lattice". */
static inline int turn_of_bits(int32_t f, int32_t fl, int32_t fr)
{
    int keep = (f > fl) & (f > fr);
    int right = fl < fr, minus = (fr < fl) | (f < fr);
    int border = (f | fl | fr) < 0;
    /* Masks rather than ?: (which gcc 12 compiled to two branches, mispredicted on about
     * every second particle: the stage ran at a third of its speed). t is -1, 0 or +1,
     * so "& -bit" keeps or zeroes it. */
    int t = right | -(~right & minus);
    t &= -(~keep & 1);
    return (t & -(~border & 1)) | border;
}

static inline int32_t float_bits(float v)
{
    int32_t b;
    memcpy(&b, &v, sizeof b);
    return b;
}

static inline void sensory_one(const sim_t *s, sim_particle *q, int random_right)
{
    uint32_t h = q->heading;
    bool outside = false;
    float f = sample(s, q, h, &outside);
    float fl = sample(s, q, h - s->sa_b, &outside);
    float fr = sample(s, q, h + s->sa_b, &outside);
    int t = outside ? 1 : turn_of(f, fl, fr, random_right);
    q->heading = h + (uint32_t)t * s->ra_b;
}

static inline void prefetch_sensors(const sim_t *s, const sim_particle *q)
{
    uint32_t hd = q->heading;
    ptrdiff_t c = (ptrdiff_t)(q->y + SIM_BORDER) * s->stride + q->x + SIM_BORDER;
    __builtin_prefetch(&s->trail[c + s->sens_off[hd >> DIR_SHIFT]]);
    __builtin_prefetch(&s->trail[c + s->sens_off[(hd - s->sa_b) >> DIR_SHIFT]]);
    __builtin_prefetch(&s->trail[c + s->sens_off[(hd + s->sa_b) >> DIR_SHIFT]]);
}

/* sense_pass is the sensory stage for the common case (storage order, deterministic
 * turning, fixed boundaries) with every loop invariant in a local. It has no branch a
 * particle can mispredict and no bounds test: a sensor off the lattice lands in the
 * border, reads -1, and turn_of_bits applies the +RA rule. */
static inline __attribute__((always_inline)) void sense_pass(sim_t *s, uint32_t lo, uint32_t hi,
                                                             const bool lit, const bool far)
{
    const float *restrict trail = s->trail;
    const float *restrict light = s->light;
    const int32_t *restrict off = s->sens_off;
    const ptrdiff_t S = s->stride;
    const uint32_t sa = s->sa_b, ra = s->ra_b;
    sim_particle *p = s->p;
    for (uint32_t k = lo; k < hi; k++) {
        if (far && k + AHEAD < hi)
            prefetch_sensors(s, &p[k + AHEAD]);
        sim_particle *q = &p[k];
        uint32_t hd = q->heading;
        ptrdiff_t c = (ptrdiff_t)(q->y + SIM_BORDER) * S + q->x + SIM_BORDER;
        ptrdiff_t i0 = c + off[hd >> DIR_SHIFT], il = c + off[(hd - sa) >> DIR_SHIFT],
                  ir = c + off[(hd + sa) >> DIR_SHIFT];
        float f = trail[i0], fl = trail[il], fr = trail[ir];
        if (lit) /* weights are positive: the border stays negative */
            f *= light[i0], fl *= light[il], fr *= light[ir];
        int t = turn_of_bits(float_bits(f), float_bits(fl), float_bits(fr));
        q->heading = hd + (uint32_t)t * ra;
    }
}

/* With AVX2 the sensory stage takes eight particles at a time: their headings and cells
 * are picked out of the four vectors that hold them, the sensors' offsets and the trail
 * under them come by gathers, and turn_of_bits is the same integer arithmetic on whole
 * vectors (compares give masks of all ones, so "& 1" and andnot stand in for its
 * multiplications by bits). The weights of a light are the same IEEE multiplications, so
 * the bits are those of sense_pass (unit.avx2_baseline compares a build without it,
 * PHYSARUM_NO_CLONES). A lattice's cells fit in 32-bit indices (ARENA_MAX_SIDE 4096). */
#if defined(__x86_64__) && !defined(PHYSARUM_NO_CLONES)
#define SENSE_AVX2 1
#include <immintrin.h>

#define AVX2 __attribute__((target("avx2")))

/* put_headings writes the eight new headings h (lanes: particles 0 2 4 6, then 1 3 5 7)
 * into the particles' four vectors, in place of dwords 2 and 6, and stores them. */
static inline AVX2 void put_headings(sim_particle *q, const __m256i v[4], __m256i h)
{
    for (int i = 0; i < 4; i++) {
        __m256i at = _mm256_permutevar8x32_epi32(h, _mm256_setr_epi32(i, i, i, i, i + 4, i + 4,
                                                                       i + 4, i + 4));
        _mm256_storeu_si256((__m256i *)(q + 2 * i), _mm256_blend_epi32(v[i], at, 0x44));
    }
}

/* turn8 is turn_of_bits on eight lanes: -1, 0 or +1 each. */
static inline AVX2 __m256i turn8(__m256i f, __m256i fl, __m256i fr)
{
    const __m256i one = _mm256_set1_epi32(1);
    __m256i keep = _mm256_and_si256(_mm256_cmpgt_epi32(f, fl), _mm256_cmpgt_epi32(f, fr));
    __m256i right = _mm256_cmpgt_epi32(fr, fl);
    __m256i minus = _mm256_or_si256(_mm256_cmpgt_epi32(fl, fr), _mm256_cmpgt_epi32(fr, f));
    __m256i border = _mm256_srai_epi32(_mm256_or_si256(_mm256_or_si256(f, fl), fr), 31);
    __m256i t = _mm256_or_si256(_mm256_and_si256(right, one), _mm256_andnot_si256(right, minus));
    t = _mm256_andnot_si256(keep, t);
    return _mm256_or_si256(_mm256_and_si256(border, one), _mm256_andnot_si256(border, t));
}

/* sample8 reads the trail (weighted by light when lit) at cells c + off[d >> DIR_SHIFT]. */
static inline AVX2 __m256i sample8(const sim_t *s, __m256i c, __m256i d, bool lit)
{
    __m256i o = _mm256_i32gather_epi32(s->sens_off, _mm256_srli_epi32(d, DIR_SHIFT), 4);
    __m256i i = _mm256_add_epi32(c, o);
    __m256 f = _mm256_i32gather_ps(s->trail, i, 4);
    if (lit)
        f = _mm256_mul_ps(f, _mm256_i32gather_ps(s->light, i, 4));
    return _mm256_castps_si256(f);
}

static inline AVX2 __attribute__((always_inline)) void sense8_pass(sim_t *s, uint32_t lo,
                                                                   uint32_t hi, const bool lit)
{
    const __m256i S = _mm256_set1_epi32(s->stride);
    const __m256i corner = _mm256_set1_epi32(SIM_BORDER * (s->stride + 1));
    const __m256i sa = _mm256_set1_epi32((int32_t)s->sa_b);
    const __m256i ra = _mm256_set1_epi32((int32_t)s->ra_b);
    const __m256i low16 = _mm256_set1_epi32(0xffff);
    sim_particle *p = s->p;
    uint32_t k = lo;
    for (; k + 8 <= hi; k += 8) {
        __m256i v[4];
        for (int i = 0; i < 4; i++)
            v[i] = _mm256_loadu_si256((const __m256i *)(p + k + 2 * i));
        /* Dwords 2 and 3 of each particle (heading; x | y << 16), then apart. */
        __m256 a = _mm256_shuffle_ps(_mm256_castsi256_ps(v[0]), _mm256_castsi256_ps(v[1]), 0xee);
        __m256 b = _mm256_shuffle_ps(_mm256_castsi256_ps(v[2]), _mm256_castsi256_ps(v[3]), 0xee);
        __m256i hd = _mm256_castps_si256(_mm256_shuffle_ps(a, b, 0x88));
        __m256i xy = _mm256_castps_si256(_mm256_shuffle_ps(a, b, 0xdd));
        __m256i c = _mm256_add_epi32(
            _mm256_add_epi32(_mm256_mullo_epi32(_mm256_srli_epi32(xy, 16), S),
                             _mm256_and_si256(xy, low16)),
            corner);
        __m256i f = sample8(s, c, hd, lit);
        __m256i fl = sample8(s, c, _mm256_sub_epi32(hd, sa), lit);
        __m256i fr = sample8(s, c, _mm256_add_epi32(hd, sa), lit);
        __m256i h = _mm256_add_epi32(hd, _mm256_sign_epi32(ra, turn8(f, fl, fr)));
        put_headings(p + k, v, h);
    }
    if (k < hi)
        sense_pass(s, k, hi, lit, false);
}

static AVX2 __attribute__((noinline)) void sense8(sim_t *s, uint32_t lo, uint32_t hi)
{
    if (s->lit)
        sense8_pass(s, lo, hi, true);
    else
        sense8_pass(s, lo, hi, false);
}

static bool has_avx2(void)
{
    return __builtin_cpu_supports("avx2");
}
#endif

static void sense_fast(sim_t *s, uint32_t lo, uint32_t hi)
{
#ifdef SENSE_AVX2
    /* The AVX2 loop's gathers overlap their reads, and it needs no prefetching: a step on
     * one thread at 10^6 particles took 27.0 to 28.8 ms with it, against 31.2 to 32.3 with
     * the prefetching scalar loop, and at the paper's scale on 2 threads 163 to 187 us
     * against 199 to 207 (runs taken in turn, 2026-12-24). */
    if (has_avx2()) {
        sense8(s, lo, hi);
        return;
    }
#endif
    /* Past the caches the three reads are memory round trips: ask for them early. So
     * were they on the pool, along the regions' cuts, from the other core's cache (see
     * "regions"): 7,440 against 6,460 steps/s at the paper's scale on 2 threads. */
    bool far = s->ncells * sizeof(float) > s->cache_bytes || s->on_pool;
    if (far)
        sense_pass(s, lo, hi, s->lit, true);
    else if (s->lit)
        sense_pass(s, lo, hi, true, false);
    else
        sense_pass(s, lo, hi, false, false);
}

/* The pieces the order-free stages are cut into: one on one thread, else a few per
 * thread so that the threads end together. */
static uint32_t pieces(const sim_t *s, uint32_t most)
{
    uint32_t t = pool_threads(step_pool(s)), n = t == 1 ? 1 : 4 * t;
    return n < most ? n : most > 0 ? most : 1;
}

typedef struct {
    sim_t *s;
    uint32_t pieces;
    uint64_t key; /* the strips scheduler's random turns: particle i's is draw_at(key, i) */
    uint32_t base; /* the first particle of piece 0 (pieces go round the array) */
    bool regions;  /* the pieces are the strips scheduler's regions */
} sense_ctx;

static void sense_range(sim_t *s, const sense_ctx *x, uint32_t lo, uint32_t hi)
{
    if (s->par.turn_random) {
        for (uint32_t k = lo; k < hi; k++)
            sensory_one(s, &s->p[k], (int)(draw_at(x->key, k) >> 63));
    } else if (s->par.periodic) {
        for (uint32_t k = lo; k < hi; k++)
            sensory_one(s, &s->p[k], -1);
    } else {
        sense_fast(s, lo, hi);
    }
}

/* sense_job senses piece c of the particles, counted from x->base round the array: the
 * strips scheduler leaves the array in strip order from the step's offset, and starting
 * the pieces at the strip that holds row 0 gives the caller (front) and a worker (back)
 * the halves of the lattice whose rows they diffuse and whose strips they moved. Any cut
 * gives the same bits (the stage is order-free). */
static void sense_job(void *ctx, uint32_t c, uint32_t thread)
{
    (void)thread;
    const sense_ctx *x = ctx;
    sim_t *s = x->s;
    uint32_t n = s->n, base = x->base, lo, hi;
    if (x->regions) { /* the strips scheduler's region c (see "regions") */
        lo = base + s->sp.at[c], hi = base + s->sp.at[c + 1];
    } else {
        lo = base + (uint32_t)((uint64_t)n * c / x->pieces);
        hi = base + (uint32_t)((uint64_t)n * (c + 1) / x->pieces);
    }
    if (lo >= n)
        sense_range(s, x, lo - n, hi - n);
    else if (hi > n)
        sense_range(s, x, lo, n), sense_range(s, x, 0, hi - n);
    else
        sense_range(s, x, lo, hi);
}

/* The sensory stage visits the particles in storage order, which the motor stage has
 * just made a fresh uniformly random permutation. Its order cannot matter anyway: it
 * reads only the trail (unchanged during the stage) and writes only each particle's own
 * heading, so every order gives the identical state, bit for bit (tests/unit/sim_test.c
 * checks this against an independently shuffled run). With random turning, where each
 * particle draws from the stream, the serial scheduler shuffles it independently; the
 * strips scheduler gives particle i a draw of its own, hashed from a per-step key, so
 * that the order is free again. Order-free, the stage is cut into pieces for the pool:
 * sense_plan cuts it, and draws the strips scheduler's key of random turns. */
static sense_ctx sense_plan(sim_t *s)
{
    sense_ctx x = {s, pieces(s, s->n / 256), s->par.turn_random ? rng_u64(&s->rng) : 0,
                   s->sched == SIM_SCHED_STRIPS && s->n ? s->sp.top % s->n : 0,
                   regions_fresh(s)};
    if (x.regions)
        x.pieces = s->sp.regions;
    return x;
}

void sim_stage_sensory(sim_t *s)
{
    refresh_light(s);
    bool strips = s->sched == SIM_SCHED_STRIPS && !s->literal_order;
    if (!strips && (s->par.turn_random || s->literal_order)) {
        shuffle(s);
        for (uint32_t k = 0; k < s->n; k++) {
            int r = s->par.turn_random ? (int)(rng_u32(&s->rng) >> 31) : -1;
            sensory_one(s, &s->p[s->order[k]], r);
        }
    } else {
        sense_ctx x = sense_plan(s);
        pool_run(step_pool(s), sense_job, &x, x.pieces);
    }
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

static pool_t *step_pool(const sim_t *s)
{
    return s->on_pool ? s->pool : NULL;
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
static void set_ring(const sim_t *s, float *t, float v)
{
    int w = s->w, h = s->h;
    for (int x = -1; x <= w; x++)
        t[pidx(s, x, -1)] = t[pidx(s, x, h)] = v;
    for (int y = 0; y < h; y++)
        t[pidx(s, -1, y)] = t[pidx(s, w, y)] = v;
}

/* wrap_ring copies the opposite edges into the ring, for periodic diffusion. */
static void wrap_ring(const sim_t *s, float *t)
{
    int w = s->w, h = s->h;
    memcpy(t + pidx(s, 0, -1), t + pidx(s, 0, h - 1), sizeof(float) * w);
    memcpy(t + pidx(s, 0, h), t + pidx(s, 0, 0), sizeof(float) * w);
    for (int y = -1; y <= h; y++) {
        t[pidx(s, -1, y)] = t[pidx(s, w - 1, y)];
        t[pidx(s, w, y)] = t[pidx(s, 0, y)];
    }
}

static inline void row_sum(const float *restrict tr, float *restrict rr, int w)
{
    for (int x = 0; x < w; x++)
        rr[x] = tr[x - 1] + tr[x] + tr[x + 1];
}

/* row_sum_fixed is row_sum with 0 outside the lattice, not read from the ring: the same
 * bits, since 0 + a is a and a + 0 is a for any trail value (never negative). Writing no
 * ring matters on two threads: the ring's cells share cache lines with the first and
 * last cells of every row, and a ring written by the caller had each band's rows move
 * between the cores' caches at every step (diffusion took twice as long on two threads
 * as on one at the paper's scale). */
static inline void row_sum_fixed(const float *restrict tr, float *restrict rr, int w)
{
    if (w == 1) {
        rr[0] = tr[0];
        return;
    }
    rr[0] = tr[0] + tr[1];
    for (int x = 1; x < w - 1; x++)
        rr[x] = tr[x - 1] + tr[x] + tr[x + 1];
    rr[w - 1] = tr[w - 2] + tr[w - 1];
}

/* edge_sum is row y's sum into rr: zeros for the rows outside a fixed lattice. */
static inline void edge_sum(const sim_t *s, const float *t, int y, float *restrict rr)
{
    const int w = s->w;
    if (s->par.periodic)
        row_sum(t + y * s->stride, rr, w);
    else if (y < 0 || y >= s->h)
        memset(rr, 0, sizeof(float) * w);
    else
        row_sum_fixed(t + y * s->stride, rr, w);
}

static inline void column_sum(const float *restrict a, const float *restrict b,
                              const float *restrict c, const uint8_t *restrict cell, float keep,
                              float *restrict out, int w)
{
    for (int x = 0; x < w; x++) {
        float v = (a[x] + b[x] + c[x]) * (cell[x] == SIM_WALL ? 0.0f : keep);
        float top = v < SIM_TRAIL_MAX ? v : SIM_TRAIL_MAX; /* sim.h: no run comes near */
        out[x] = v > TRAIL_FLOOR ? top : 0.0f;
    }
}

/* Diffusion is the one stage that vectorises; AVX2 doubles its width where the CPU has
 * it. Additions and multiplications are the same IEEE operations in either clone (no
 * contraction), so the result is bit-identical whichever runs (unit.avx2_baseline
 * compares a build without the clone, PHYSARUM_NO_CLONES, to this one). Row sums live in
 * a rolling buffer of three rows, which stays in the L1 cache. */
#ifdef PHYSARUM_NO_CLONES
#define DIFFUSE_CLONES
#else
#define DIFFUSE_CLONES __attribute__((target_clones("avx2", "default")))
#endif
DIFFUSE_CLONES static void diffuse(const sim_t *s, int y0, int y1, float *scratch)
{
    const ptrdiff_t S = s->stride;
    const int w = s->w;
    const float *t = s->trail + pidx(s, 0, 0);
    const uint8_t *cell = s->cell + pidx(s, 0, 0);
    float *out = s->next + pidx(s, 0, 0);
    float *rows[3] = {scratch, scratch + w, scratch + 2 * w};
    edge_sum(s, t, y0 - 1, rows[(y0 + 2) % 3]);
    edge_sum(s, t, y0, rows[y0 % 3]);
    for (int y = y0; y < y1; y++) {
        /* rows[(y + 2) % 3] holds row y - 1 and rows[y % 3] row y; add row y + 1. */
        edge_sum(s, t, y + 1, rows[(y + 1) % 3]);
        column_sum(rows[(y + 2) % 3], rows[y % 3], rows[(y + 1) % 3], cell + y * S, s->keep,
                   out + y * S, w);
    }
}

typedef struct {
    sim_t *s;
    uint32_t bands;
    bool regions; /* the bands are the strips scheduler's regions' rows */
} diffuse_ctx;

/* diffuse_job diffuses band c of rows, with the rolling buffer of its thread: a cell's
 * value comes from the same sums in the same order in any band, so any cut is exact. */
static void diffuse_job(void *ctx, uint32_t c, uint32_t thread)
{
    const diffuse_ctx *x = ctx;
    const sim_t *s = x->s;
    int y0 = (int)((int64_t)s->h * c / x->bands), y1 = (int)((int64_t)s->h * (c + 1) / x->bands);
    if (x->regions)
        y0 = s->sp.row[c], y1 = s->sp.row[c + 1];
    diffuse(s, y0, y1, s->rowsum + rows_stride(s) * thread);
}

static void swap_trail(sim_t *s)
{
    float *tmp = s->trail;
    s->trail = s->next;
    s->next = tmp;
}

static void diffuse_step(sim_t *s)
{
    if (s->par.periodic)
        wrap_ring(s, s->trail);
    diffuse_ctx x = {s, pieces(s, (uint32_t)s->h / 8), regions_fresh(s)};
    if (x.regions)
        x.bands = s->sp.regions;
    pool_run(step_pool(s), diffuse_job, &x, x.bands);
    swap_trail(s);
}

/* sim_stage_diffuse is a plain function around the clones: clang 14 gives a
 * target_clones function with external linkage no symbol of its own name (only
 * NAME.ifunc), so callers in other files (sim_test.c) failed to link in the fuzz build. */
void sim_stage_diffuse(sim_t *s)
{
    diffuse_step(s);
}

/* ---- the sensory stage and diffusion as one job ---------------------------------------
 *
 * The two stages are independent: the sensory stage reads the trail and writes headings,
 * diffusion reads the trail (its ring included, which the sensory stage reads only on a
 * fixed lattice, where it is never wrapped) and writes the other buffer. So on the strips
 * scheduler's regions each thread senses its region's particles and then diffuses its
 * rows in one job, and the step waits for the threads once fewer (each wait moves a few
 * cache lines between the cores: about 1 us on this project's VMs). The bits are those
 * of the two stages one after the other. */
typedef struct {
    sense_ctx sense;
    diffuse_ctx diffuse;
} settle_ctx;

static void settle_job(void *ctx, uint32_t item, uint32_t thread)
{
    settle_ctx *x = ctx;
    sense_job(&x->sense, item, thread);
    diffuse_job(&x->diffuse, item, thread);
}

/* settle_at_once: whether this step's sensory stage and diffusion share one job. */
static bool settle_at_once(const sim_t *s)
{
    return s->sched == SIM_SCHED_STRIPS && !s->literal_order && step_pool(s) &&
           regions_fresh(s) && s->sp.regions > 1;
}

static void settle(sim_t *s)
{
    if (!settle_at_once(s)) {
        sim_stage_sensory(s);
        sim_stage_diffuse(s);
        return;
    }
    refresh_light(s);
    settle_ctx x = {sense_plan(s), {s, s->sp.regions, true}};
    if (s->par.periodic)
        wrap_ring(s, s->trail);
    pool_run(step_pool(s), settle_job, &x, s->sp.regions);
    swap_trail(s);
}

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
    settle(s);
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
    refresh_light(s);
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

/* ---- population ---------------------------------------------------------------------- */

static ph_err reserve(sim_t *s, uint32_t extra, ph_msg *msg)
{
    if ((uint64_t)s->n + extra <= s->cap)
        return PH_OK;
    uint64_t cap = s->cap ? s->cap : 1024;
    while (cap < (uint64_t)s->n + extra)
        cap *= 2;
    sim_particle *np = realloc(s->p, cap * sizeof *np);
    if (np)
        s->p = np;
    uint32_t *no = np ? realloc(s->order, cap * sizeof *no) : NULL;
    if (no)
        s->order = no;
    sim_particle *nt = no ? realloc(s->tmp, cap * sizeof *nt) : NULL;
    if (!np || !no || !nt)
        return ph_fail(msg, PH_ENOMEM, "no memory for %llu particles",
                       (unsigned long long)(s->n + extra));
    s->tmp = nt;
    s->cap = (uint32_t)cap;
    return PH_OK;
}

static void put(sim_t *s, int x, int y, uint32_t heading)
{
    sim_particle *q = &s->p[s->n++];
    q->x = (uint16_t)x, q->y = (uint16_t)y;
    q->fx = (float)x, q->fy = (float)y;
    q->heading = heading;
    s->cell[pidx(s, x, y)] = SIM_OCCUPIED;
}

/* candidates lists the free cells of a region as y * w + x; the caller frees *out. */
static ph_err candidates(const sim_t *s, sim_place_kind where, const shape_t *shape, uint32_t **out,
                         uint32_t *count, ph_msg *msg)
{
    int x0 = 0, y0 = 0, x1 = s->w - 1, y1 = s->h - 1;
    if (where == SIM_PLACE_SHAPE) {
        ph_err e = shape_validate(shape, s->w, s->h, msg);
        if (e)
            return e;
        if (!shape_bounds(shape, s->w, s->h, &x0, &y0, &x1, &y1)) {
            *out = NULL, *count = 0;
            return PH_OK;
        }
    }
    uint32_t *c = malloc(sizeof *c * (size_t)(x1 - x0 + 1) * (y1 - y0 + 1));
    if (!c)
        return ph_fail(msg, PH_ENOMEM, "no memory for placement");
    uint32_t n = 0;
    shape_row row;
    for (int y = y0; y <= y1; y++) {
        if (where == SIM_PLACE_SHAPE)
            shape_row_start(shape, y, &row);
        for (int x = x0; x <= x1; x++) {
            if (s->cell[pidx(s, x, y)] != SIM_FREE)
                continue;
            if (where == SIM_PLACE_START && arena_at(s->arena, x, y) != ARENA_START)
                continue;
            if (where == SIM_PLACE_SHAPE && !shape_row_contains(&row, x))
                continue;
            c[n++] = (uint32_t)y * s->w + x;
        }
    }
    *out = c, *count = n;
    return PH_OK;
}

/* place_from picks n of the m candidate cells uniformly (a partial Fisher-Yates). */
static void place_from(sim_t *s, uint32_t *c, uint32_t m, uint32_t n)
{
    for (uint32_t i = 0; i < n; i++) {
        uint32_t j = i + rng_below(&s->rng, m - i);
        uint32_t t = c[i];
        c[i] = c[j], c[j] = t;
        put(s, (int)(c[i] % s->w), (int)(c[i] / s->w), rng_u32(&s->rng));
    }
}

ph_err sim_place(sim_t *s, sim_place_kind where, const shape_t *shape, uint32_t n, ph_msg *msg)
{
    if (where == SIM_PLACE_SHAPE && !shape)
        return ph_fail(msg, PH_EINVAL, "placement in a shape needs the shape");
    uint32_t *c = NULL, m = 0;
    ph_err e = candidates(s, where, shape, &c, &m, msg);
    if (e)
        return e;
    if (n > m) {
        free(c);
        return ph_fail(msg, PH_ENOSPACE, "asked to place %u particles where only %u cells are free",
                       n, m);
    }
    e = reserve(s, n, msg);
    if (!e)
        place_from(s, c, m, n);
    free(c);
    return e;
}

ph_err sim_add_blob(sim_t *s, double x, double y, uint32_t n, ph_msg *msg)
{
    if (!isfinite(x) || !isfinite(y) || x < 0 || y < 0 || x > s->w - 1 || y > s->h - 1)
        return ph_fail(msg, PH_ERANGE,
                       "blob centre (%g, %g) must lie on the lattice [0, %d] x [0, %d]", x, y,
                       s->w - 1, s->h - 1);
    if (n == 0)
        return ph_fail(msg, PH_ERANGE, "a blob needs at least 1 particle");
    double r = sqrt(2.0 * n / M_PI) + 1.0, rmax = hypot(s->w, s->h);
    for (;;) {
        shape_t d = shape_disc(x, y, r);
        uint32_t *c = NULL, m = 0;
        ph_err e = candidates(s, SIM_PLACE_SHAPE, &d, &c, &m, msg);
        if (e)
            return e;
        if (m >= n) {
            e = reserve(s, n, msg);
            if (!e)
                place_from(s, c, m, n);
            free(c);
            return e;
        }
        free(c);
        if (r >= rmax)
            return ph_fail(msg, PH_ENOSPACE, "no room for %u particles: %u free cells in the arena",
                           n, m);
        r = fmin(r * 1.25, rmax);
    }
}

ph_err sim_put_particle(sim_t *s, int x, int y, double heading_deg, ph_msg *msg)
{
    if (x < 0 || y < 0 || x >= s->w || y >= s->h)
        return ph_fail(msg, PH_ERANGE, "cell (%d, %d) is off the lattice", x, y);
    if (!isfinite(heading_deg))
        return ph_fail(msg, PH_ERANGE, "heading must be finite");
    if (s->cell[pidx(s, x, y)] != SIM_FREE)
        return ph_fail(msg, PH_ESTATE, "cell (%d, %d) is not free", x, y);
    ph_err e = reserve(s, 1, msg);
    if (!e)
        put(s, x, y, sim_heading_from_deg(heading_deg));
    return e;
}

/* remove_where removes the particles standing on cells that `doomed` selects. */
static uint32_t remove_where(sim_t *s,
                             bool (*doomed)(const sim_t *, const sim_particle *, const void *),
                             const void *arg)
{
    uint32_t removed = 0;
    for (uint32_t i = 0; i < s->n;) {
        sim_particle *q = &s->p[i];
        if (doomed(s, q, arg)) {
            size_t c = pidx(s, q->x, q->y);
            if (s->cell[c] == SIM_OCCUPIED)
                s->cell[c] = SIM_FREE;
            s->p[i] = s->p[--s->n];
            removed++;
        } else {
            i++;
        }
    }
    return removed;
}

static bool in_shape(const sim_t *s, const sim_particle *q, const void *shape)
{
    (void)s;
    return shape_contains(shape, q->x, q->y);
}

static bool on_wall(const sim_t *s, const sim_particle *q, const void *unused)
{
    (void)unused;
    return s->cell[pidx(s, q->x, q->y)] == SIM_WALL;
}

/* A polygon's cells as a mask over its bounds: tested particle by particle, 64 edges
 * each, 4 million particles cost a third of a second. */
typedef struct {
    int x0, y0, x1, y1;
    uint8_t *in;
} cell_mask;

static bool in_mask(const sim_t *s, const sim_particle *q, const void *mask)
{
    const cell_mask *m = mask;
    (void)s;
    if (q->x < m->x0 || q->x > m->x1 || q->y < m->y0 || q->y > m->y1)
        return false;
    return m->in[(size_t)(q->y - m->y0) * (m->x1 - m->x0 + 1) + (q->x - m->x0)];
}

/* mask_polygon fills m with the cells of shape; false without memory. A shape off the
 * lattice gets an empty mask (no cells). */
static bool mask_polygon(const sim_t *s, const shape_t *shape, cell_mask *m)
{
    if (!shape_bounds(shape, s->w, s->h, &m->x0, &m->y0, &m->x1, &m->y1)) {
        m->x0 = m->y0 = 1, m->x1 = m->y1 = 0; /* holds nothing */
        return true;
    }
    size_t w = (size_t)(m->x1 - m->x0 + 1);
    if (!(m->in = malloc(w * (size_t)(m->y1 - m->y0 + 1))))
        return false;
    shape_row row;
    for (int y = m->y0; y <= m->y1; y++) {
        shape_row_start(shape, y, &row);
        for (int x = m->x0; x <= m->x1; x++)
            m->in[(size_t)(y - m->y0) * w + (size_t)(x - m->x0)] = shape_row_contains(&row, x);
    }
    return true;
}

ph_err sim_remove_particles(sim_t *s, const shape_t *shape, uint32_t *removed, ph_msg *msg)
{
    ph_err e = shape_validate(shape, s->w, s->h, msg);
    if (e)
        return e;
    cell_mask m = {0, 0, 0, 0, NULL};
    uint32_t r;
    if (shape->kind == SHAPE_POLYGON && mask_polygon(s, shape, &m))
        r = remove_where(s, in_mask, &m);
    else
        r = remove_where(s, in_shape, shape); /* and if the mask could not be made */
    free(m.in);
    if (removed)
        *removed = r;
    return PH_OK;
}

/* set_wall_cell makes cell (x, y) a wall or free; new walls lose their trail (their
 * particles are removed afterwards). */
static void set_wall_cell(sim_t *s, int x, int y, bool wall)
{
    size_t i = pidx(s, x, y);
    bool is_wall = s->cell[i] == SIM_WALL;
    if (wall && !is_wall) {
        /* Occupied cells become walls too; their particles go below. */
        s->cell[i] = SIM_WALL;
        s->trail[i] = s->next[i] = 0.0f;
        arena_set(s->arena, x, y, ARENA_WALL);
    } else if (!wall && is_wall) {
        s->cell[i] = SIM_FREE;
        arena_set(s->arena, x, y, ARENA_FREE);
    }
}

ph_err sim_set_walls(sim_t *s, const shape_t *shape, bool wall, uint32_t *removed, ph_msg *msg)
{
    ph_err e = shape_validate(shape, s->w, s->h, msg);
    if (e)
        return e;
    int x0, y0, x1, y1;
    uint32_t r = 0;
    if (shape_bounds(shape, s->w, s->h, &x0, &y0, &x1, &y1)) {
        shape_row row;
        for (int y = y0; y <= y1; y++) {
            shape_row_start(shape, y, &row);
            for (int x = x0; x <= x1; x++)
                if (shape_row_contains(&row, x))
                    set_wall_cell(s, x, y, wall);
        }
        if (wall)
            r = remove_where(s, on_wall, NULL);
        derive_keep(s);
    }
    if (removed)
        *removed = r;
    return PH_OK;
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

/* ---- snapshots ----------------------------------------------------------------------- */

/* On a little-endian host a particle is already its snapshot record: fx, fy (f32),
 * heading (u32), x, y (u16), 16 bytes (msgs/SNAPSHOT.md "PART"). */
#define PART_BYTES 16
_Static_assert(sizeof(sim_particle) == PART_BYTES && offsetof(sim_particle, heading) == 8 &&
                   offsetof(sim_particle, x) == 12 && offsetof(sim_particle, y) == 14,
               "sim_particle is laid out as its snapshot record");

const arena_t *sim_arena(const sim_t *s)
{
    return s->arena;
}

void sim_reseed(sim_t *s, uint64_t seed)
{
    s->seed = seed;
    rng_seed(&s->rng, seed);
    rng_seed(&s->order_rng, seed ^ 0x5bd1e9955bd1e995ULL);
}

static void save_params(const sim_t *s, snap_buf *b)
{
    snap_begin(b, "PARM");
    snap_u32(b, (uint32_t)params_count());
    for (int i = 0; i < params_count(); i++) {
        double v = 0;
        params_get(&s->par, params_info(i)->name, &v, NULL);
        snap_str(b, params_info(i)->name);
        snap_f64(b, v);
    }
    snap_end(b);
}

static void save_particles(const sim_t *s, snap_buf *b)
{
    snap_begin(b, "PART");
    snap_u32(b, s->n);
#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__
    snap_bytes(b, s->p, (size_t)s->n * PART_BYTES);
#else
    for (uint32_t i = 0; i < s->n; i++) {
        snap_f32(b, s->p[i].fx), snap_f32(b, s->p[i].fy), snap_u32(b, s->p[i].heading);
        snap_u16(b, s->p[i].x), snap_u16(b, s->p[i].y);
    }
#endif
    snap_end(b);
}

void sim_save(const sim_t *s, snap_buf *b)
{
    save_params(s, b);
    snap_begin(b, "SIMS");
    snap_u64(b, s->seed), snap_u64(b, s->step);
    snap_u64(b, s->rng.s), snap_u64(b, s->order_rng.s);
    snap_u64(b, s->moves_total), snap_u32(b, s->moves_last);
    if (s->sched != SIM_SCHED_SERIAL) /* absent: serial, as in snapshots made before */
        snap_u32(b, (uint32_t)s->sched);
    snap_end(b);
    snap_begin(b, "ARNA");
    snap_u32(b, (uint32_t)s->w), snap_u32(b, (uint32_t)s->h);
    snap_bytes(b, arena_cells(s->arena), (size_t)s->w * s->h);
    snap_end(b);
    save_particles(s, b);
    snap_begin(b, "TRAL");
    for (int y = 0; y < s->h; y++)
        snap_f32s(b, s->trail + pidx(s, 0, y), (size_t)s->w);
    snap_end(b);
    snap_begin(b, "STIM");
    stim_save(s->stim, b);
    snap_end(b);
}

/* load_params reads PARM: every parameter of this build, once each, in range. */
static ph_err load_params(const snap_file *f, params_t *p, ph_msg *msg)
{
    snap_reader r;
    ph_err e = snap_section_reader(f, "PARM", &r, msg);
    if (e)
        return e;
    *p = params_default();
    uint32_t n = snap_get_u32(&r);
    uint64_t seen = 0; /* a bit a parameter: the table has 13 */
    if (n != (uint32_t)params_count() || n > 64)
        return snap_fail(&r, msg, "%u parameters, this build has %d", n, params_count());
    for (uint32_t i = 0; i < n && !r.bad; i++) {
        char name[32];
        ph_msg m;
        snap_get_str(&r, name, sizeof name);
        double v = snap_get_f64(&r);
        if (r.bad)
            break;
        int k = 0;
        while (k < params_count() && strcmp(params_info(k)->name, name))
            k++;
        if (k == params_count())
            return snap_fail(&r, msg, "unknown parameter '%s'", name);
        uint64_t bit = (uint64_t)1 << k;
        if (seen & bit)
            return snap_fail(&r, msg, "parameter %s given twice", name);
        seen |= bit;
        if (params_set(p, name, v, &m))
            return snap_fail(&r, msg, "%s", m.text);
    }
    return snap_done(&r, msg);
}

/* load_arena reads ARNA into a new arena; NULL with *err on refusal. */
static arena_t *load_arena(const snap_file *f, ph_err *err, ph_msg *msg)
{
    snap_reader r;
    *err = PH_EFORMAT;
    if (snap_section_reader(f, "ARNA", &r, msg))
        return NULL;
    uint32_t w = snap_get_u32(&r), h = snap_get_u32(&r);
    if (!r.bad && (w != f->h.width || h != f->h.height)) {
        snap_fail(&r, msg, "a %ux%u arena in a snapshot whose header says %ux%u", w, h,
                  f->h.width, f->h.height);
        return NULL;
    }
    if (!r.bad && (w < 8 || h < 8 || w > ARENA_MAX_SIDE || h > ARENA_MAX_SIDE)) {
        snap_fail(&r, msg, "arena size %ux%u: each side must be 8..%d", w, h, ARENA_MAX_SIDE);
        return NULL;
    }
    const uint8_t *cells = r.bad ? NULL : snap_get_bytes(&r, (size_t)w * h);
    if (snap_done(&r, msg))
        return NULL;
    ph_msg m;
    arena_t *a = arena_from_cells((int)w, (int)h, cells, &m);
    if (!a && !strstr(m.text, "no memory"))
        snap_fail(&r, msg, "%s", m.text);
    else if (!a)
        *err = ph_fail(msg, PH_ENOMEM, "%s", m.text);
    return a;
}

static ph_err load_counters(const snap_file *f, sim_t *s, ph_msg *msg)
{
    snap_reader r;
    ph_err e = snap_section_reader(f, "SIMS", &r, msg);
    if (e)
        return e;
    s->seed = snap_get_u64(&r), s->step = snap_get_u64(&r);
    s->rng.s = snap_get_u64(&r), s->order_rng.s = snap_get_u64(&r);
    s->moves_total = snap_get_u64(&r), s->moves_last = snap_get_u32(&r);
    if (!r.bad && snap_left(&r) > 0) {
        uint32_t k = snap_get_u32(&r);
        if (!r.bad && (k == SIM_SCHED_SERIAL || k >= SIM_SCHED_COUNT))
            return snap_fail(&r, msg, "scheduler %u: 1 (strips), or absent for serial", k);
        s->sched = (sim_scheduler)k;
    }
    if (!r.bad && s->step != f->h.step)
        return snap_fail(&r, msg, "step %llu, the header says %llu", (unsigned long long)s->step,
                         (unsigned long long)f->h.step);
    return snap_done(&r, msg);
}

/* on_lattice: a stored position must round to a lattice cell, as every position the
 * motor stage leaves does; any other would send the next move off the grids. */
static bool on_lattice(float v, int n)
{
    if (!isfinite(v) || v < -1.0f || v > (float)n)
        return false;
    int t = (int)(v + 1.5f) - 1;
    return t >= 0 && t < n;
}

static ph_err load_particles(const snap_file *f, sim_t *s, ph_msg *msg)
{
    snap_reader r;
    ph_err e = snap_section_reader(f, "PART", &r, msg);
    if (e)
        return e;
    uint32_t n = snap_get_u32(&r);
    if (!r.bad && (n != f->h.particles || n > snap_left(&r) / PART_BYTES))
        return snap_fail(&r, msg, "%u particles in %zu bytes (the header says %u)", n,
                         snap_left(&r), f->h.particles);
    if (n && (e = reserve(s, n, msg)))
        return e;
    for (uint32_t i = 0; i < n && !r.bad; i++) {
        sim_particle q;
        q.fx = snap_get_f32(&r), q.fy = snap_get_f32(&r), q.heading = snap_get_u32(&r);
        q.x = snap_get_u16(&r), q.y = snap_get_u16(&r);
        if (q.x >= s->w || q.y >= s->h)
            return snap_fail(&r, msg, "particle %u stands on (%u, %u), off the %dx%d lattice", i,
                             q.x, q.y, s->w, s->h);
        uint8_t *c = &s->cell[pidx(s, q.x, q.y)];
        if (*c != SIM_FREE)
            return snap_fail(&r, msg, "particle %u stands on (%u, %u), which is %s", i, q.x, q.y,
                             *c == SIM_WALL ? "a wall" : "another particle's cell");
        if (!on_lattice(q.fx, s->w) || !on_lattice(q.fy, s->h))
            return snap_fail(&r, msg, "particle %u is at (%g, %g), off the lattice", i,
                             (double)q.fx, (double)q.fy);
        *c = SIM_OCCUPIED;
        s->p[s->n++] = q;
    }
    return snap_done(&r, msg);
}

static ph_err load_trail(const snap_file *f, sim_t *s, ph_msg *msg)
{
    snap_reader r;
    ph_err e = snap_section_reader(f, "TRAL", &r, msg);
    if (e)
        return e;
    if (snap_left(&r) != (size_t)s->w * s->h * sizeof(float))
        return snap_fail(&r, msg, "%zu bytes, a %dx%d trail has %zu", snap_left(&r), s->w, s->h,
                         (size_t)s->w * s->h * sizeof(float));
    for (int y = 0; y < s->h; y++) {
        float *row = s->trail + pidx(s, 0, y);
        snap_get_f32s(&r, row, (size_t)s->w);
        /* -0 too: the sensory stage reads a negative sign bit as off the lattice. Above
         * SIM_TRAIL_MAX is what no run reaches, and FLT_MAX overflowed the next
         * diffusion's sums to inf (which then made the daemon's own snapshots unreadable). */
        for (int x = 0; x < s->w; x++)
            if (!(row[x] >= 0.0f && row[x] <= SIM_TRAIL_MAX) || signbit(row[x])) /* NaN too */
                return snap_fail(&r, msg, "trail at (%d, %d) is %g: it is never negative, "
                                 "infinite or above %g (SIM_TRAIL_MAX)", x, y, (double)row[x],
                                 (double)SIM_TRAIL_MAX);
            else if (row[x] != 0.0f && s->cell[pidx(s, x, y)] == SIM_WALL)
                return snap_fail(&r, msg, "trail at (%d, %d) is %g on a wall: walls hold 0 "
                                 "(made walls lose theirs, diffusion writes 0)", x, y,
                                 (double)row[x]);
    }
    return snap_done(&r, msg);
}

static ph_err load_stimuli(const snap_file *f, sim_t *s, ph_msg *msg)
{
    snap_reader r;
    ph_err e = snap_section_reader(f, "STIM", &r, msg);
    if (!e)
        e = stim_load(s->stim, &r, f->h.stimuli, s->step, msg);
    return e ? e : snap_done(&r, msg);
}

ph_err sim_load(const snap_file *f, sim_t **out, ph_msg *msg)
{
    params_t p;
    *out = NULL;
    ph_err e = load_params(f, &p, msg);
    if (e)
        return e;
    arena_t *a = load_arena(f, &e, msg);
    if (!a)
        return e;
    sim_t *s = sim_create(a, &p, 0, msg); /* params and arena are valid: only memory fails */
    arena_destroy(a);
    if (!s)
        return PH_ENOMEM;
    if ((e = load_counters(f, s, msg)) || (e = load_particles(f, s, msg)) ||
        (e = load_trail(f, s, msg)) || (e = load_stimuli(f, s, msg))) {
        sim_destroy(s);
        return e;
    }
    *out = s;
    return PH_OK;
}
