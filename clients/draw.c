/* draw.c - drawing primitives and a 3x5 bitmap font for physarum-snap (draw.h). No
 * dependency: the glyphs are below, five rows of three bits each, top row first.
 */
#include "draw.h"

#include <ctype.h>
#include <math.h>
#include <stddef.h>

void draw_put(draw_canvas *cv, int x, int y, draw_rgb c, double a)
{
    if (x < 0 || y < 0 || x >= cv->w || y >= cv->h)
        return;
    uint8_t *p = cv->rgb + 3 * ((size_t)y * cv->w + x);
    p[0] = (uint8_t)(p[0] * (1 - a) + c.r * a);
    p[1] = (uint8_t)(p[1] * (1 - a) + c.g * a);
    p[2] = (uint8_t)(p[2] * (1 - a) + c.b * a);
}

void draw_rect(draw_canvas *cv, int x, int y, int w, int h, draw_rgb c)
{
    for (int j = y; j < y + h; j++)
        for (int i = x; i < x + w; i++)
            draw_put(cv, i, j, c, 1);
}

void draw_frame(draw_canvas *cv, int x, int y, int w, int h, int t, draw_rgb c)
{
    draw_rect(cv, x, y, w, t, c);
    draw_rect(cv, x, y + h - t, w, t, c);
    draw_rect(cv, x, y, t, h, c);
    draw_rect(cv, x + w - t, y, t, h, c);
}

void draw_disc(draw_canvas *cv, int x, int y, int r, draw_rgb c)
{
    for (int dy = -r; dy <= r; dy++)
        for (int dx = -r; dx <= r; dx++)
            if (dx * dx + dy * dy <= r * r)
                draw_put(cv, x + dx, y + dy, c, 1);
}

void draw_ring(draw_canvas *cv, int x, int y, int r, int t, draw_rgb c)
{
    int in = r - t;
    for (int dy = -r; dy <= r; dy++)
        for (int dx = -r; dx <= r; dx++) {
            int d2 = dx * dx + dy * dy;
            if (d2 <= r * r && d2 > in * in)
                draw_put(cv, x + dx, y + dy, c, 1);
        }
}

static uint8_t mix(uint8_t a, uint8_t b, double f)
{
    return (uint8_t)lround(a + (b - a) * f);
}

void draw_line(draw_canvas *cv, double x0, double y0, double x1, double y1, int t, draw_rgb c0,
               draw_rgb c1)
{
    double len = hypot(x1 - x0, y1 - y0);
    int n = (int)ceil(len) + 1, lo = -(t - 1) / 2;
    for (int i = 0; i < n; i++) {
        double f = n > 1 ? (double)i / (n - 1) : 0;
        draw_rgb c = {mix(c0.r, c1.r, f), mix(c0.g, c1.g, f), mix(c0.b, c1.b, f)};
        int x = (int)floor(x0 + (x1 - x0) * f), y = (int)floor(y0 + (y1 - y0) * f);
        draw_rect(cv, x + lo, y + lo, t, t, c);
    }
}

/* Five rows of three bits, top row in bits 14-12. */
static uint16_t glyph(int ch)
{
    static const uint16_t digits[10] = {0x7B6F, 0x2492, 0x73E7, 0x73CF, 0x5BC9,
                                        0x79CF, 0x79EF, 0x7249, 0x7BEF, 0x7BCF};
    static const uint16_t letters[26] = {0x2BED, 0x6BAE, 0x3923, 0x6B6E, 0x79A7, 0x79A4, 0x396B,
                                         0x5BED, 0x7497, 0x126A, 0x5BAD, 0x4927, 0x5FED, 0x6B6D,
                                         0x2B6A, 0x6BA4, 0x2B73, 0x6BAD, 0x388E, 0x7492, 0x5B6F,
                                         0x5B6A, 0x5BFD, 0x5AAD, 0x5A92, 0x72A7};
    ch = toupper(ch);
    if (ch >= '0' && ch <= '9')
        return digits[ch - '0'];
    if (ch >= 'A' && ch <= 'Z')
        return letters[ch - 'A'];
    switch (ch) {
    case '.':
        return 0x0002;
    case '-':
        return 0x01C0;
    case '+':
        return 0x05D0;
    case ':':
        return 0x0410;
    case '/':
        return 0x12A4;
    default:
        return 0;
    }
}

int draw_text_width(const char *s, int u)
{
    int n = 0;
    while (s[n])
        n++;
    return n ? (4 * n - 1) * u : 0;
}

void draw_text(draw_canvas *cv, int x, int y, const char *s, int u, draw_rgb c)
{
    for (int i = 0; s[i]; i++) {
        uint16_t g = glyph((unsigned char)s[i]);
        for (int row = 0; row < 5; row++)
            for (int col = 0; col < 3; col++)
                if (g >> (14 - row * 3 - col) & 1)
                    draw_rect(cv, x + (i * 4 + col) * u, y + row * u, u, u, c);
    }
}

int draw_label(draw_canvas *cv, int x, int y, const char *s, int u, draw_rgb c)
{
    int w = draw_text_width(s, u) + 2 * u;
    draw_rect(cv, x, y, w, 7 * u, (draw_rgb){255, 255, 255});
    draw_text(cv, x + u, y + u, s, u, c);
    return w;
}
