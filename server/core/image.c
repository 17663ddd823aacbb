/* image.c - PGM and PNG decoding for arenas. PNG goes through libpng from memory. */
#include "image.h"

#include "file.h"

#include <png.h>
#include <setjmp.h>
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* ---- PGM ---------------------------------------------------------------------------- */

typedef struct {
    const uint8_t *p, *end;
} cursor;

static void skip_space(cursor *c)
{
    while (c->p < c->end) {
        if (*c->p == '#') {
            while (c->p < c->end && *c->p != '\n')
                c->p++;
        } else if (*c->p == ' ' || *c->p == '\t' || *c->p == '\r' || *c->p == '\n') {
            c->p++;
        } else {
            break;
        }
    }
}

/* read_uint parses a decimal header field, refusing anything above limit. */
static int read_uint(cursor *c, long limit, long *out)
{
    skip_space(c);
    long v = 0;
    int digits = 0;
    while (c->p < c->end && *c->p >= '0' && *c->p <= '9') {
        v = v * 10 + (*c->p - '0');
        if (v > limit)
            return -1;
        c->p++;
        digits++;
    }
    if (!digits)
        return -1;
    *out = v;
    return 0;
}

static ph_err pgm_header(cursor *c, int *w, int *h, long *maxval, ph_msg *msg)
{
    long lw, lh;
    if (read_uint(c, 1L << 20, &lw) || read_uint(c, 1L << 20, &lh) || read_uint(c, 65535, maxval))
        return ph_fail(msg, PH_EFORMAT,
                       "PGM header: width, height and maxval must be decimal "
                       "numbers (maxval 1..65535)");
    if (*maxval < 1)
        return ph_fail(msg, PH_EFORMAT, "PGM maxval must be at least 1");
    if (lw < 1 || lh < 1 || lw > IMAGE_MAX_SIDE || lh > IMAGE_MAX_SIDE)
        return ph_fail(msg, PH_ELIMIT, "PGM size %ldx%ld: each side must be 1..%d", lw, lh,
                       IMAGE_MAX_SIDE);
    *w = (int)lw, *h = (int)lh;
    return PH_OK;
}

static uint8_t scale_grey(long v, long maxval)
{
    return (uint8_t)((v * 255 + maxval / 2) / maxval);
}

static ph_err pgm_pixels(cursor *c, bool binary, long maxval, uint8_t *px, size_t n, ph_msg *msg)
{
    if (binary) {
        size_t bpp = maxval > 255 ? 2 : 1;
        if (c->p >= c->end || (size_t)(c->end - c->p - 1) < n * bpp)
            return ph_fail(msg, PH_EFORMAT, "PGM data truncated: need %zu bytes", n * bpp);
        c->p++; /* the single whitespace byte after maxval */
        for (size_t i = 0; i < n; i++) {
            long v = bpp == 2 ? (c->p[2 * i] << 8) | c->p[2 * i + 1] : c->p[i];
            if (v > maxval)
                return ph_fail(msg, PH_EFORMAT, "PGM sample %zu exceeds maxval %ld", i, maxval);
            px[i] = scale_grey(v, maxval);
        }
        return PH_OK;
    }
    for (size_t i = 0; i < n; i++) {
        long v;
        if (read_uint(c, maxval, &v))
            return ph_fail(msg, PH_EFORMAT, "PGM sample %zu missing or above maxval %ld", i,
                           maxval);
        px[i] = scale_grey(v, maxval);
    }
    return PH_OK;
}

static ph_err decode_pgm(const uint8_t *data, size_t len, image_t *out, ph_msg *msg)
{
    cursor c = {data + 2, data + len};
    bool binary = data[1] == '5';
    int w = 0, h = 0;
    long maxval = 0;
    ph_err e = pgm_header(&c, &w, &h, &maxval, msg);
    if (e)
        return e;
    uint8_t *px = malloc((size_t)w * h);
    if (!px)
        return ph_fail(msg, PH_ENOMEM, "no memory for a %dx%d image", w, h);
    e = pgm_pixels(&c, binary, maxval, px, (size_t)w * h, msg);
    if (e) {
        free(px);
        return e;
    }
    out->w = w, out->h = h, out->px = px;
    return PH_OK;
}

/* ---- PNG ---------------------------------------------------------------------------- */

typedef struct {
    const uint8_t *data;
    size_t len, pos;
    char error[160];
} png_source;

static void png_read_mem(png_structp png, png_bytep dst, png_size_t n)
{
    png_source *src = png_get_io_ptr(png);
    if (n > src->len - src->pos)
        png_error(png, "truncated PNG data");
    memcpy(dst, src->data + src->pos, n);
    src->pos += n;
}

static void png_on_error(png_structp png, png_const_charp text)
{
    png_source *src = png_get_error_ptr(png);
    snprintf(src->error, sizeof src->error, "%s", text);
    png_longjmp(png, 1);
}

static void png_on_warning(png_structp png, png_const_charp text)
{
    (void)png, (void)text; /* warnings are not errors; an arena loader stays quiet */
}

/* png_to_grey sets the transformations that turn any PNG into 8-bit grey. */
static void png_to_grey(png_structp png, png_infop info)
{
    int type = png_get_color_type(png, info);
    if (type == PNG_COLOR_TYPE_PALETTE)
        png_set_palette_to_rgb(png);
    if (type == PNG_COLOR_TYPE_GRAY && png_get_bit_depth(png, info) < 8)
        png_set_expand_gray_1_2_4_to_8(png);
    if (png_get_bit_depth(png, info) == 16)
        png_set_strip_16(png);
    if (type & PNG_COLOR_MASK_ALPHA || png_get_valid(png, info, PNG_INFO_tRNS))
        png_set_strip_alpha(png);
    if (type & PNG_COLOR_MASK_COLOR || type == PNG_COLOR_TYPE_PALETTE)
        png_set_rgb_to_gray_fixed(png, 1, -1, -1);
    png_set_interlace_handling(png);
    png_read_update_info(png, info);
}

/* png_open starts reading src: its error handling (the caller's setjmp), limits and the
 * chunks skipped, up to the header read. */
static void png_open(png_structp png, png_infop info, png_source *src)
{
    png_set_read_fn(png, src, png_read_mem);
    png_set_user_limits(png, IMAGE_MAX_SIDE, IMAGE_MAX_SIDE);
    /* Only the pixels make an arena: text chunks are skipped unread. libpng inflates a
     * zTXt or iTXt chunk whole before its size limit refuses it, so a 60 MB file of 294
     * zTXt chunks of 200 MB each took 17 s to load, at start and again at every reset. */
    static const png_byte text_chunks[] = "tEXt\0zTXt\0iTXt";
    png_set_keep_unknown_chunks(png, PNG_HANDLE_CHUNK_NEVER, text_chunks, 3);
    png_read_info(png, info);
}

/* palette_top reads a palette image's indices (one a byte) and returns the largest. */
static int palette_top(png_structp png, uint8_t *row, int w, int h)
{
    int top = 0, passes = png_set_interlace_handling(png);
    for (int pass = 0; pass < passes; pass++)
        for (int y = 0; y < h; y++) {
            png_read_row(png, row, NULL);
            for (int x = 0; x < w; x++)
                top = row[x] > top ? row[x] : top;
        }
    return top;
}

/* A pass over a PNG: what to do with it once its header is read, inside png_run's error
 * handling (libpng longjmps out of it on damage). What it allocates it leaves in ctx,
 * for its caller to free either way. */
typedef ph_err (*png_pass)(png_structp png, png_infop info, void *ctx, ph_msg *msg);

/* png_run reads data's header (png_open) and runs pass on it: the decoder's setup, error
 * handling and cleanup, shared by the two passes below. */
static ph_err png_run(const uint8_t *data, size_t len, png_pass pass, void *ctx, ph_msg *msg)
{
    png_source src = {data, len, 0, ""};
    png_structp png =
        png_create_read_struct(PNG_LIBPNG_VER_STRING, &src, png_on_error, png_on_warning);
    png_infop info = png ? png_create_info_struct(png) : NULL;
    ph_err e;
    if (!info) {
        e = ph_fail(msg, PH_ENOMEM, "no memory for the PNG decoder");
    } else if (setjmp(png_jmpbuf(png))) {
        e = ph_fail(msg, PH_EFORMAT, "PNG: %s", src.error[0] ? src.error : "decode failed");
    } else {
        png_open(png, info, &src);
        e = pass(png, info, ctx, msg);
    }
    png_destroy_read_struct(png ? &png : NULL, info ? &info : NULL, NULL);
    return e;
}

/* palette_pass refuses a palette image with a pixel whose index lies beyond the palette:
 * the grey reading expands it to black (a wall nobody drew), and libpng checks indices
 * only after that expansion, that is never. So the indices are read on their own (into
 * the row *ctx), before the grey reading. */
static ph_err palette_pass(png_structp png, png_infop info, void *ctx, ph_msg *msg)
{
    uint8_t **row = ctx;
    png_colorp palette;
    int entries = 0;
    if (png_get_color_type(png, info) != PNG_COLOR_TYPE_PALETTE)
        return PH_OK;
    if (!png_get_PLTE(png, info, &palette, &entries))
        return ph_fail(msg, PH_EFORMAT, "PNG: a palette image without a palette");
    png_set_packing(png);
    png_read_update_info(png, info);
    int w = (int)png_get_image_width(png, info), h = (int)png_get_image_height(png, info);
    if (!(*row = calloc((size_t)w, 1)))
        return ph_fail(msg, PH_ENOMEM, "no memory for a %dx%d image", w, h);
    int top = palette_top(png, *row, w, h);
    if (top >= entries)
        return ph_fail(msg, PH_EFORMAT, "PNG: palette index %d beyond the palette's %d entries",
                       top, entries);
    return PH_OK;
}

/* The grey reading's buffers: out gets px once the whole image is read. */
typedef struct {
    image_t *out;
    uint8_t *px;
    png_bytep *rows;
} grey_read;

static ph_err grey_pass(png_structp png, png_infop info, void *ctx, ph_msg *msg)
{
    grey_read *g = ctx;
    png_to_grey(png, info);
    int w = (int)png_get_image_width(png, info), h = (int)png_get_image_height(png, info);
    if (png_get_rowbytes(png, info) != (size_t)w)
        return ph_fail(msg, PH_EFORMAT, "PNG: could not reduce to 8-bit grey");
    g->px = malloc((size_t)w * h);
    g->rows = malloc(sizeof(png_bytep) * h);
    if (!g->px || !g->rows)
        return ph_fail(msg, PH_ENOMEM, "no memory for a %dx%d image", w, h);
    for (int y = 0; y < h; y++)
        g->rows[y] = g->px + (size_t)y * w;
    png_read_image(png, g->rows);
    g->out->w = w, g->out->h = h, g->out->px = g->px;
    g->px = NULL;
    return PH_OK;
}

static ph_err decode_png(const uint8_t *data, size_t len, image_t *out, ph_msg *msg)
{
    uint8_t *row = NULL;
    ph_err e = png_run(data, len, palette_pass, &row, msg);
    free(row);
    if (e)
        return e;
    grey_read g = {out, NULL, NULL};
    e = png_run(data, len, grey_pass, &g, msg);
    free(g.rows);
    free(g.px);
    return e;
}

/* ---- entry points ------------------------------------------------------------------- */

ph_err image_decode(const uint8_t *data, size_t len, image_t *out, ph_msg *msg)
{
    if (len >= 8 && png_sig_cmp(data, 0, 8) == 0)
        return decode_png(data, len, out, msg);
    if (len >= 3 && data[0] == 'P' && (data[1] == '2' || data[1] == '5'))
        return decode_pgm(data, len, out, msg);
    return ph_fail(msg, PH_EFORMAT, "not a PGM (P2/P5) or PNG image");
}

ph_err image_load(const char *path, image_t *out, ph_msg *msg)
{
    file_data f;
    ph_err e = file_read(path, "arena image", IMAGE_MAX_FILE, &f, msg);
    if (e)
        return e;
    ph_msg inner;
    e = image_decode((const uint8_t *)f.data, f.len, out, &inner);
    if (e)
        ph_fail(msg, e, "image '%s': %s", path, inner.text);
    file_free(&f);
    return e;
}

void image_free(image_t *img)
{
    if (img) {
        free(img->px);
        img->px = NULL;
    }
}
