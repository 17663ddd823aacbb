/* shape.h - the geometry shared by stimuli, placement, removal and walls.
 *
 * Coordinates are in cells: cell (x, y) covers [x - 0.5, x + 0.5) x [y - 0.5, y + 0.5),
 * so its centre is (x, y). A cell belongs to a shape when its centre does.
 */
#ifndef SHAPE_H
#define SHAPE_H

#include "ph_err.h"

#include <stdbool.h>

#define SHAPE_MAX_VERTICES 64

typedef enum {
    SHAPE_POINT,   /* the 3x3 cells around (x, y) */
    SHAPE_RECT,    /* x, y = lower corner cell, w x h cells */
    SHAPE_DISC,    /* centre (x, y), radius r */
    SHAPE_POLYGON, /* nverts vertices vx, vy; even-odd rule */
} shape_kind;

typedef struct {
    shape_kind kind;
    double x, y; /* point, disc centre, rectangle corner */
    double w, h; /* rectangle size, cells */
    double r;    /* disc radius, cells */
    int nverts;
    double vx[SHAPE_MAX_VERTICES], vy[SHAPE_MAX_VERTICES];
} shape_t;

/* Constructors for the common cases. */
shape_t shape_point(double x, double y);
shape_t shape_rect(double x, double y, double w, double h);
shape_t shape_disc(double x, double y, double r);

/* shape_kind_name returns "point", "rect", "disc" or "polygon". */
const char *shape_kind_name(shape_kind k);

/* shape_validate checks that s is finite and sane for a lattice of w x h cells: sizes
 * positive, at least 3 and at most SHAPE_MAX_VERTICES polygon vertices, and coordinates
 * within a generous margin of the lattice (|coord| <= 4 * max(w, h)). A shape may extend
 * past the lattice; only its cells inside count. */
ph_err shape_validate(const shape_t *s, int w, int h, ph_msg *msg);

/* What shape_validate refuses in a shape, so that a refusal can name the field at fault. */
typedef enum {
    SHAPE_FAULT_NONE,
    SHAPE_FAULT_KIND,
    SHAPE_FAULT_VERTICES, /* too few or too many */
    SHAPE_FAULT_VERTEX_X, /* a vertex's x (or, next, y) is not finite or too far */
    SHAPE_FAULT_VERTEX_Y,
    SHAPE_FAULT_W, /* a rect's size */
    SHAPE_FAULT_H,
    SHAPE_FAULT_R, /* a disc's radius */
    SHAPE_FAULT_X, /* the position */
    SHAPE_FAULT_Y
} shape_fault;

/* shape_fault_of: the first thing shape_validate(s, w, h) refuses, in its order. */
shape_fault shape_fault_of(const shape_t *s, int w, int h);

/* shape_contains tells whether the cell centre (cx, cy) lies in s. */
bool shape_contains(const shape_t *s, double cx, double cy);

/* A row of cells being scanned for membership, left to right. A polygon's crossings
 * with the row are found once (O(vertices)), so a scan of a polygon costs O(cells +
 * rows x vertices) instead of O(cells x vertices): 64 vertices over a 4096 x 4096
 * lattice took 1.7 s a request. */
typedef struct {
    const shape_t *s;
    double cy;
    int ncross, passed;               /* crossings, and how many lie at or left of cx */
    double cross[SHAPE_MAX_VERTICES]; /* a polygon's crossings with the row, sorted */
} shape_row;

/* shape_row_start prepares the scan of row cy of s (s must outlive the row). */
void shape_row_start(const shape_t *s, double cy, shape_row *row);

/* shape_row_contains answers exactly as shape_contains(s, cx, cy) does, bit for bit;
 * successive calls on one row must come with cx not decreasing. */
bool shape_row_contains(shape_row *row, double cx);

/* shape_bounds gives the cell range [*x0, *x1] x [*y0, *y1] that may hold cells of s,
 * clipped to a w x h lattice; returns false when that range is empty. */
bool shape_bounds(const shape_t *s, int w, int h, int *x0, int *y0, int *x1, int *y1);

/* shape_translate moves s so that its reference point (centre, corner or first vertex)
 * is at (x, y); polygons move rigidly. */
void shape_translate(shape_t *s, double x, double y);

#endif
