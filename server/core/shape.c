/* shape.c - membership and bounds of the shapes used for stimuli and regions. */
#include "shape.h"

#include <math.h>
#include <string.h>

shape_t shape_point(double x, double y)
{
    shape_t s;
    memset(&s, 0, sizeof s);
    s.kind = SHAPE_POINT;
    s.x = x;
    s.y = y;
    return s;
}

shape_t shape_rect(double x, double y, double w, double h)
{
    shape_t s = shape_point(x, y);
    s.kind = SHAPE_RECT;
    s.w = w;
    s.h = h;
    return s;
}

shape_t shape_disc(double x, double y, double r)
{
    shape_t s = shape_point(x, y);
    s.kind = SHAPE_DISC;
    s.r = r;
    return s;
}

const char *shape_kind_name(shape_kind k)
{
    switch (k) {
    case SHAPE_POINT:
        return "point";
    case SHAPE_RECT:
        return "rect";
    case SHAPE_DISC:
        return "disc";
    case SHAPE_POLYGON:
        return "polygon";
    }
    return "unknown";
}

static bool coord_ok(double v, double limit)
{
    return isfinite(v) && fabs(v) <= limit;
}

shape_fault shape_fault_of(const shape_t *s, int w, int h)
{
    double limit = 4.0 * (w > h ? w : h);
    switch (s->kind) {
    case SHAPE_POLYGON:
        if (s->nverts < 3 || s->nverts > SHAPE_MAX_VERTICES)
            return SHAPE_FAULT_VERTICES;
        for (int i = 0; i < s->nverts; i++)
            if (!coord_ok(s->vx[i], limit) || !coord_ok(s->vy[i], limit))
                return coord_ok(s->vx[i], limit) ? SHAPE_FAULT_VERTEX_Y : SHAPE_FAULT_VERTEX_X;
        return SHAPE_FAULT_NONE;
    case SHAPE_RECT:
        if (!coord_ok(s->w, limit) || s->w <= 0)
            return SHAPE_FAULT_W;
        if (!coord_ok(s->h, limit) || s->h <= 0)
            return SHAPE_FAULT_H;
        break;
    case SHAPE_DISC:
        if (!coord_ok(s->r, limit) || s->r <= 0)
            return SHAPE_FAULT_R;
        break;
    case SHAPE_POINT:
        break;
    default:
        return SHAPE_FAULT_KIND;
    }
    if (!coord_ok(s->x, limit))
        return SHAPE_FAULT_X;
    return coord_ok(s->y, limit) ? SHAPE_FAULT_NONE : SHAPE_FAULT_Y;
}

ph_err shape_validate(const shape_t *s, int w, int h, ph_msg *msg)
{
    double limit = 4.0 * (w > h ? w : h);
    switch (shape_fault_of(s, w, h)) {
    case SHAPE_FAULT_NONE:
        return PH_OK;
    case SHAPE_FAULT_VERTICES:
        return ph_fail(msg, PH_ERANGE, "polygon needs 3 to %d vertices, got %d", SHAPE_MAX_VERTICES,
                       s->nverts);
    case SHAPE_FAULT_VERTEX_X:
    case SHAPE_FAULT_VERTEX_Y:
        for (int i = 0; i < s->nverts; i++)
            if (!coord_ok(s->vx[i], limit) || !coord_ok(s->vy[i], limit))
                return ph_fail(msg, PH_ERANGE, "polygon vertex %d must be finite and within %g", i,
                               limit);
        break;
    case SHAPE_FAULT_W:
    case SHAPE_FAULT_H:
        return ph_fail(msg, PH_ERANGE, "rect size must be in (0, %g], got %g x %g", limit, s->w,
                       s->h);
    case SHAPE_FAULT_R:
        return ph_fail(msg, PH_ERANGE, "disc radius must be in (0, %g], got %g", limit, s->r);
    case SHAPE_FAULT_X:
    case SHAPE_FAULT_Y:
        return ph_fail(msg, PH_ERANGE,
                       "%s position must be finite and within [-%g, %g], got (%g, %g)",
                       shape_kind_name(s->kind), limit, limit, s->x, s->y);
    case SHAPE_FAULT_KIND:
        break;
    }
    return ph_fail(msg, PH_EINVAL, "unknown shape kind %d", (int)s->kind);
}

/* crossing_x is where the edge from vertex i to j crosses row py: shared by
 * polygon_contains and the row scan, so that both decide every cell alike. */
static double crossing_x(const shape_t *s, int i, int j, double py)
{
    double xi = s->vx[i], yi = s->vy[i], xj = s->vx[j], yj = s->vy[j];
    return (xj - xi) * (py - yi) / (yj - yi) + xi;
}

static bool polygon_contains(const shape_t *s, double px, double py)
{
    bool in = false;
    for (int i = 0, j = s->nverts - 1; i < s->nverts; j = i++)
        if ((s->vy[i] > py) != (s->vy[j] > py) && px < crossing_x(s, i, j, py))
            in = !in;
    return in;
}

bool shape_contains(const shape_t *s, double cx, double cy)
{
    switch (s->kind) {
    case SHAPE_POINT:
        return fabs(cx - round(s->x)) <= 1.0 && fabs(cy - round(s->y)) <= 1.0;
    case SHAPE_RECT:
        return cx >= s->x && cx < s->x + s->w && cy >= s->y && cy < s->y + s->h;
    case SHAPE_DISC: {
        double dx = cx - s->x, dy = cy - s->y;
        return dx * dx + dy * dy <= s->r * s->r;
    }
    case SHAPE_POLYGON:
        return polygon_contains(s, cx, cy);
    }
    return false;
}

void shape_row_start(const shape_t *s, double cy, shape_row *row)
{
    row->s = s, row->cy = cy, row->ncross = 0, row->passed = 0;
    if (s->kind != SHAPE_POLYGON)
        return;
    for (int i = 0, j = s->nverts - 1; i < s->nverts; j = i++) {
        if ((s->vy[i] > cy) == (s->vy[j] > cy))
            continue;
        double x = crossing_x(s, i, j, cy);
        int k = row->ncross++;
        for (; k > 0 && row->cross[k - 1] > x; k--) /* insertion: at most 64 */
            row->cross[k] = row->cross[k - 1];
        row->cross[k] = x;
    }
}

bool shape_row_contains(shape_row *row, double cx)
{
    if (row->s->kind != SHAPE_POLYGON)
        return shape_contains(row->s, cx, row->cy);
    /* polygon_contains counts the crossings with cx < x: the ones not yet passed. */
    while (row->passed < row->ncross && row->cross[row->passed] <= cx)
        row->passed++;
    return (row->ncross - row->passed) & 1;
}

static void raw_bounds(const shape_t *s, double *x0, double *y0, double *x1, double *y1)
{
    switch (s->kind) {
    case SHAPE_POINT:
        *x0 = round(s->x) - 1, *x1 = round(s->x) + 1, *y0 = round(s->y) - 1, *y1 = round(s->y) + 1;
        return;
    case SHAPE_RECT:
        *x0 = s->x, *y0 = s->y, *x1 = s->x + s->w, *y1 = s->y + s->h;
        return;
    case SHAPE_DISC:
        *x0 = s->x - s->r, *x1 = s->x + s->r, *y0 = s->y - s->r, *y1 = s->y + s->r;
        return;
    case SHAPE_POLYGON:
        *x0 = *x1 = s->vx[0], *y0 = *y1 = s->vy[0];
        for (int i = 1; i < s->nverts; i++) {
            *x0 = fmin(*x0, s->vx[i]), *x1 = fmax(*x1, s->vx[i]);
            *y0 = fmin(*y0, s->vy[i]), *y1 = fmax(*y1, s->vy[i]);
        }
        return;
    }
    *x0 = *y0 = 1, *x1 = *y1 = 0;
}

/* cell_in is v as a cell index clamped to [lo, hi] (NaN: lo). A bound far off the lattice
 * (a disc at y = 7.5e247, in a barrier batch checked before its fields) made (int) of a
 * double beyond int's range: undefined behaviour (fuzz_command under UBSan). */
static int cell_in(double v, int lo, int hi)
{
    return !(v >= lo) ? lo : v > hi ? hi : (int)v;
}

bool shape_bounds(const shape_t *s, int w, int h, int *x0, int *y0, int *x1, int *y1)
{
    double a, b, c, d;
    raw_bounds(s, &a, &b, &c, &d);
    /* Widen by a cell: membership is decided per cell centre below, so the range only
     * has to be generous, never exact. A range wholly off the lattice comes out empty. */
    a = floor(a) - 1, b = floor(b) - 1, c = ceil(c) + 1, d = ceil(d) + 1;
    *x0 = cell_in(a, 0, w), *y0 = cell_in(b, 0, h);
    *x1 = cell_in(c, -1, w - 1), *y1 = cell_in(d, -1, h - 1);
    return *x0 <= *x1 && *y0 <= *y1;
}

void shape_translate(shape_t *s, double x, double y)
{
    if (s->kind == SHAPE_POLYGON) {
        double dx = x - s->vx[0], dy = y - s->vy[0];
        for (int i = 0; i < s->nverts; i++)
            s->vx[i] += dx, s->vy[i] += dy;
    }
    s->x = x;
    s->y = y;
}
