/* sim_motor.c - the motor stage (MODEL.md), under the serial scheduler and the strips
 * scheduler, and the regions that give each thread one part of the lattice (sim_int.h). */
#include "sim_int.h"

#include <stdlib.h>
#include <string.h>

/* ---- the scheduler step -------------------------------------------------------------- */


/* shuffle fills the index array with a fresh uniformly random order (Fisher-Yates,
 * drawing from the order stream). */
void sim_shuffle(sim_t *s)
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
