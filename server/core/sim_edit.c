/* sim_edit.c - the population and the walls, changed between steps: particles placed,
 * added and removed, walls drawn and erased (sim_int.h). */
#include "sim_int.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

/* ---- population ---------------------------------------------------------------------- */

ph_err sim_reserve(sim_t *s, uint32_t extra, ph_msg *msg)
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
    e = sim_reserve(s, n, msg);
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
            e = sim_reserve(s, n, msg);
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
    ph_err e = sim_reserve(s, 1, msg);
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
        sim_derive_keep(s);
    }
    if (removed)
        *removed = r;
    return PH_OK;
}
