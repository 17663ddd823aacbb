/* sim_snap.c - a world to a snapshot and back (msgs/SNAPSHOT.md, sim_int.h). */
#include "sim_int.h"

#include "hash.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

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
    if (n && (e = sim_reserve(s, n, msg)))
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
