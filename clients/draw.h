/* draw.h - the few drawing primitives physarum-snap needs, on an RGB canvas: pixels,
 * rectangles, frames, discs, rings, thick lines and text in a built-in 3x5 bitmap font.
 * Everything clips at the canvas edges; coordinates are pixels, colours 0-255 RGB.
 */
#ifndef DRAW_H
#define DRAW_H

#include <stdint.h>

typedef struct {
    int w, h;     /* pixels */
    uint8_t *rgb; /* w * h * 3 bytes, rows top to bottom; owned by the caller */
} draw_canvas;

typedef struct {
    uint8_t r, g, b;
} draw_rgb;

/* draw_put blends colour c over pixel (x, y) with opacity a in [0, 1]. */
void draw_put(draw_canvas *cv, int x, int y, draw_rgb c, double a);
/* draw_rect fills the w x h rectangle at (x, y). */
void draw_rect(draw_canvas *cv, int x, int y, int w, int h, draw_rgb c);
/* draw_frame outlines the w x h rectangle at (x, y) with lines t pixels wide, inside it. */
void draw_frame(draw_canvas *cv, int x, int y, int w, int h, int t, draw_rgb c);
/* draw_disc fills the disc of radius r centred on (x, y). */
void draw_disc(draw_canvas *cv, int x, int y, int r, draw_rgb c);
/* draw_ring draws the circle of radius r centred on (x, y), t pixels thick. */
void draw_ring(draw_canvas *cv, int x, int y, int r, int t, draw_rgb c);
/* draw_line draws a segment from (x0, y0) to (x1, y1), t pixels thick, in colour c0 at
 * its start fading linearly to c1 at its end. */
void draw_line(draw_canvas *cv, double x0, double y0, double x1, double y1, int t, draw_rgb c0,
               draw_rgb c1);
/* draw_text writes s with its top-left corner at (x, y), each font dot u x u pixels.
 * The font has the digits, space, '.', '-', '+', ':', '/' and the letters A-Z (lower
 * case is drawn as upper case); other characters are drawn as a blank. */
void draw_text(draw_canvas *cv, int x, int y, const char *s, int u, draw_rgb c);
/* draw_text_width returns the width in pixels of s drawn with dots of u pixels (each
 * glyph 3 dots and a 1-dot space, without the space after the last); height is 5 * u. */
int draw_text_width(const char *s, int u);
/* draw_label writes s on a white box with a margin of u pixels, the box's top-left at
 * (x, y): readable on dark flux. Returns the box's width; its height is 7 * u. */
int draw_label(draw_canvas *cv, int x, int y, const char *s, int u, draw_rgb c);

#endif
