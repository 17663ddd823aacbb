/* shape_test.c - shapes: the row scan (shape_row_contains) decides every cell exactly as
 * shape_contains does, for polygons of every kind, so that scanning by rows changes no
 * bit of any run. */
#include "rng.h"
#include "shape.h"
#include "tcase.h"

#include <math.h>

/* compare scans rows y0..y1 of s and counts the cells where the two tests differ. */
static long compare(const shape_t *s, int x0, int y0, int x1, int y1, double step)
{
    long differ = 0;
    shape_row row;
    for (double y = y0; y <= y1; y += step) {
        shape_row_start(s, y, &row);
        for (double x = x0; x <= x1; x += step)
            differ += shape_row_contains(&row, x) != shape_contains(s, x, y);
    }
    return differ;
}

static shape_t random_polygon(rng_t *r, int n, bool on_grid)
{
    shape_t s = shape_point(0, 0);
    s.kind = SHAPE_POLYGON;
    s.nverts = n;
    for (int i = 0; i < n; i++) {
        double x = rng_double(r) * 60 - 5, y = rng_double(r) * 60 - 5;
        s.vx[i] = on_grid ? floor(x) : x; /* on cell centres: edges through them */
        s.vy[i] = on_grid ? floor(y) : y;
    }
    s.x = s.vx[0], s.y = s.vy[0];
    return s;
}

static void test_row_scan_matches_polygons(void)
{
    rng_t r;
    rng_seed(&r, 7);
    for (int t = 0; t < 400; t++) {
        shape_t s = random_polygon(&r, 3 + t % (SHAPE_MAX_VERTICES - 2), t % 2);
        long d = compare(&s, -8, -8, 58, 58, t % 3 ? 1.0 : 0.25);
        CHECKF(d == 0, "polygon %d: %ld cells differ", t, d);
    }
}

static void test_row_scan_matches_other_shapes(void)
{
    shape_t shapes[] = {shape_point(10.4, 9.6), shape_rect(3, 4, 10.5, 7), shape_disc(20, 20, 6.5)};
    for (int i = 0; i < 3; i++)
        CHECKF(compare(&shapes[i], 0, 0, 40, 40, 0.5) == 0, "shape %d", i);
}

static void test_row_scan_is_exact_on_edges(void)
{
    /* A square with horizontal edges on rows and vertical edges on columns. */
    shape_t s = shape_point(0, 0);
    s.kind = SHAPE_POLYGON, s.nverts = 4;
    const double vx[] = {2, 8, 8, 2}, vy[] = {2, 2, 8, 8};
    for (int i = 0; i < 4; i++)
        s.vx[i] = vx[i], s.vy[i] = vy[i];
    CHECK(compare(&s, 0, 0, 10, 10, 1.0) == 0);
    shape_row row;
    shape_row_start(&s, 5, &row);
    CHECK(shape_row_contains(&row, 2) && !shape_row_contains(&row, 8));
}

/* Bounds far off the lattice, or not numbers, give an empty range: they were cast to int
 * from beyond its range (undefined behaviour: a barrier batch's disc at y = 7.5e247). */
static void test_bounds_of_any_shape(void)
{
    const double far[] = {7.5e247, -7.5e247, 1e10, -1e10, NAN, INFINITY, -INFINITY};
    int x0, y0, x1, y1;
    for (size_t i = 0; i < sizeof far / sizeof far[0]; i++) {
        shape_t d = shape_disc(10, far[i], 3), r = shape_rect(far[i], 5, 4, 4);
        CHECKF(!shape_bounds(&d, 64, 64, &x0, &y0, &x1, &y1), "a disc at y = %g", far[i]);
        CHECKF(!shape_bounds(&r, 64, 64, &x0, &y0, &x1, &y1), "a rect at x = %g", far[i]);
    }
    shape_t big = shape_disc(32, 32, 1e300);
    CHECK(shape_bounds(&big, 64, 64, &x0, &y0, &x1, &y1) && x0 == 0 && y0 == 0 && x1 == 63 &&
          y1 == 63);
    shape_t in = shape_disc(20, 30, 2);
    CHECK(shape_bounds(&in, 64, 64, &x0, &y0, &x1, &y1) && x0 == 17 && y0 == 27 && x1 == 23 &&
          y1 == 33);
}

static const tcase cases[] = {
    {"bounds_of_any_shape", test_bounds_of_any_shape},
    {"row_scan_matches_polygons", test_row_scan_matches_polygons},
    {"row_scan_matches_other_shapes", test_row_scan_matches_other_shapes},
    {"row_scan_is_exact_on_edges", test_row_scan_is_exact_on_edges},
    {NULL, NULL},
};

int main(int argc, char **argv)
{
    return tcase_main(cases, argc, argv);
}
