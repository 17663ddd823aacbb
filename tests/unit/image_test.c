/* image_test.c - PGM (P2, P5, 16-bit) and PNG decoding, and hostile headers. */
#include "arena.h"
#include "image.h"
#include "tcase.h"

#include <png.h>
#include <stdlib.h>
#include <time.h>
#include <zlib.h>

static void test_pgm_binary_and_ascii(void)
{
    const char ascii[] = "P2\n# a comment\n3 2\n255\n0 128 255\n10 20 30\n";
    image_t img;
    CHECK(image_decode((const uint8_t *)ascii, sizeof ascii - 1, &img, NULL) == PH_OK);
    CHECK(img.w == 3 && img.h == 2 && img.px[1] == 128 && img.px[5] == 30);
    image_free(&img);
    uint8_t bin[] = {'P', '5', '\n', '2', ' ', '2', '\n', '1', '5', '\n', 0, 15, 5, 10};
    CHECK(image_decode(bin, sizeof bin, &img, NULL) == PH_OK);
    CHECK(img.px[0] == 0 && img.px[1] == 255 && img.px[2] == 85);
    image_free(&img);
    uint8_t b16[] = {'P', '5', ' ', '1', ' ', '1', ' ', '6', '5', '5', '3', '5', '\n', 0xff, 0xff};
    CHECK(image_decode(b16, sizeof b16, &img, NULL) == PH_OK && img.px[0] == 255);
    image_free(&img);
}

static void test_pgm_hostile(void)
{
    image_t img = {0, 0, NULL};
    ph_msg msg;
    const char *bad[] = {"P5\n3 2\n255\n\1\2",
                         "P5\n99999 2\n255\n",
                         "P2\n2 2\n255\n1 2 3",
                         "P2\n2 2\n255\n1 2 3 999",
                         "P5\n-1 2\n255\n",
                         "P5\n2 2\n0\n1234",
                         "P6\n1 1\n255\n123",
                         "P5 1",
                         ""};
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        ph_err e = image_decode((const uint8_t *)bad[i], strlen(bad[i]), &img, &msg);
        CHECKF(e == PH_EFORMAT || e == PH_ELIMIT, "case %zu gave %d", i, e);
        CHECK(img.px == NULL);
    }
}

static void write_png(const char *path, int w, int h, int color)
{
    FILE *f = fopen(path, "wb");
    png_structp p = png_create_write_struct(PNG_LIBPNG_VER_STRING, NULL, NULL, NULL);
    png_infop info = png_create_info_struct(p);
    png_init_io(p, f);
    png_set_IHDR(p, info, w, h, 8, color ? PNG_COLOR_TYPE_RGB : PNG_COLOR_TYPE_GRAY,
                 PNG_INTERLACE_NONE, PNG_COMPRESSION_TYPE_DEFAULT, PNG_FILTER_TYPE_DEFAULT);
    png_write_info(p, info);
    int bpp = color ? 3 : 1;
    uint8_t *row = malloc((size_t)w * bpp);
    for (int y = 0; y < h; y++) {
        for (int x = 0; x < w * bpp; x++)
            row[x] = x / bpp < 4 ? 0 : (y < 4 ? 128 : 255);
        png_write_row(p, row);
    }
    png_write_end(p, NULL);
    png_destroy_write_struct(&p, &info);
    free(row);
    fclose(f);
}

static void test_png_and_arena(void)
{
    const char *path = "image_test_arena.png";
    for (int color = 0; color <= 1; color++) {
        write_png(path, 20, 10, color);
        ph_msg msg;
        arena_t *a = arena_load(path, &msg);
        CHECKF(a != NULL, "%s", msg.text);
        if (!a)
            continue;
        CHECK(arena_width(a) == 20 && arena_height(a) == 10);
        CHECK(arena_count(a, ARENA_WALL) == 40);
        CHECK(arena_count(a, ARENA_START) == 16 * 4);
        CHECK(arena_at(a, 10, 8) == ARENA_FREE && arena_at(a, 1, 1) == ARENA_WALL);
        arena_destroy(a);
    }
    remove(path);
}

static void test_png_hostile(void)
{
    uint8_t sig[] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n', 0,    0, 0,
                     13,   'I', 'H', 'D', 'R',  0xff, 0xff, 0xff, 0xff, 0, 0,
                     0,    1,   8,   0,   0,    0,    0,    0,    0,    0, 0};
    image_t img = {0, 0, NULL};
    ph_msg msg;
    CHECK(image_decode(sig, sizeof sig, &img, &msg) == PH_EFORMAT && img.px == NULL);
    CHECK(image_decode(sig, 12, &img, &msg) == PH_EFORMAT);
    CHECK(image_load("/nonexistent/arena.png", &img, &msg) == PH_EIO);
    CHECK(strstr(msg.text, "/nonexistent/arena.png") != NULL);
}

/* put_chunk appends a PNG chunk (length, type, data, CRC) at *at. */
static void put_chunk(uint8_t *buf, size_t *at, const char *type, const uint8_t *data, size_t n)
{
    uint8_t *p = buf + *at;
    p[0] = (uint8_t)(n >> 24), p[1] = (uint8_t)(n >> 16), p[2] = (uint8_t)(n >> 8),
    p[3] = (uint8_t)n;
    memcpy(p + 4, type, 4);
    if (n)
        memcpy(p + 8, data, n);
    uLong crc = crc32(crc32(0L, Z_NULL, 0), p + 4, (uInt)(n + 4));
    p[8 + n] = (uint8_t)(crc >> 24), p[9 + n] = (uint8_t)(crc >> 16),
          p[10 + n] = (uint8_t)(crc >> 8), p[11 + n] = (uint8_t)crc;
    *at += n + 12;
}

/* A zTXt chunk of a few KB inflates to 64 MiB, and libpng inflated each whole before its
 * size limit refused it: 40 of them in 2.6 MB cost seconds, at every load and reset.
 * Text chunks are skipped unread now. */
static void test_png_text_bomb(void)
{
    size_t big = 64u << 20, zcap = compressBound((uLong)big);
    uint8_t *zeros = calloc(big, 1), *z = malloc(zcap + 3);
    z[0] = 'k', z[1] = 0, z[2] = 0; /* keyword "k", its NUL, compression method 0 */
    uLongf zlen = (uLongf)zcap;
    CHECK(compress2(z + 3, &zlen, zeros, (uLong)big, 9) == Z_OK);
    free(zeros);
    enum { W = 8, H = 8, BOMBS = 40 };
    uint8_t raw[H * (W + 1)], idat[256];
    memset(raw, 255, sizeof raw);
    for (int y = 0; y < H; y++)
        raw[y * (W + 1)] = 0; /* filter type none */
    uLongf ilen = sizeof idat;
    CHECK(compress2(idat, &ilen, raw, sizeof raw, 9) == Z_OK);
    size_t cap = 1024 + BOMBS * (zlen + 3 + 12), at = 8;
    uint8_t *png = malloc(cap);
    memcpy(png, "\x89PNG\r\n\x1a\n", 8);
    const uint8_t ihdr[13] = {0, 0, 0, W, 0, 0, 0, H, 8, 0, 0, 0, 0};
    put_chunk(png, &at, "IHDR", ihdr, sizeof ihdr);
    for (int i = 0; i < BOMBS; i++)
        put_chunk(png, &at, "zTXt", z, zlen + 3);
    put_chunk(png, &at, "IDAT", idat, ilen);
    put_chunk(png, &at, "IEND", NULL, 0);
    image_t img = {0, 0, NULL};
    ph_msg msg;
    clock_t t0 = clock();
    ph_err e = image_decode(png, at, &img, &msg);
    double s = (double)(clock() - t0) / CLOCKS_PER_SEC;
    CHECKF(e == PH_OK, "%s", msg.text);
    CHECK(img.w == W && img.h == H && img.px && img.px[0] == 255);
    CHECKF(s < 0.25, "decoding %zu bytes of text chunks took %.3f s", at, s);
    image_free(&img);
    free(png);
    free(z);
}

/* palette_png makes a W x H 8-bit palette PNG of `entries` grey entries whose pixel x of
 * each row is index x (so indices from `entries` on lie beyond the palette). */
static size_t palette_png(uint8_t *png, size_t cap, int entries)
{
    enum { W = 8, H = 4 };
    uint8_t raw[H * (W + 1)], idat[256], plte[3 * 256];
    for (int y = 0; y < H; y++) {
        raw[y * (W + 1)] = 0; /* filter type none */
        for (int x = 0; x < W; x++)
            raw[y * (W + 1) + 1 + x] = (uint8_t)x;
    }
    for (int i = 0; i < 3 * entries; i++)
        plte[i] = (uint8_t)(255 * (i / 3) / (entries > 1 ? entries - 1 : 1));
    uLongf ilen = sizeof idat;
    CHECK(compress2(idat, &ilen, raw, sizeof raw, 9) == Z_OK);
    size_t at = 8;
    CHECK(cap >= 1024);
    memcpy(png, "\x89PNG\r\n\x1a\n", 8);
    const uint8_t ihdr[13] = {0, 0, 0, W, 0, 0, 0, H, 8, 3, 0, 0, 0};
    put_chunk(png, &at, "IHDR", ihdr, sizeof ihdr);
    put_chunk(png, &at, "PLTE", plte, (size_t)3 * entries);
    put_chunk(png, &at, "IDAT", idat, ilen);
    put_chunk(png, &at, "IEND", NULL, 0);
    return at;
}

/* A pixel's palette index beyond the palette is no colour at all: libpng expanded it to
 * black, so the arena got a wall nobody drew. Refused, naming the index. */
static void test_png_palette_index(void)
{
    uint8_t png[1024];
    image_t img = {0, 0, NULL};
    ph_msg msg;
    size_t n = palette_png(png, sizeof png, 8);
    CHECKF(image_decode(png, n, &img, &msg) == PH_OK, "%s", msg.text);
    CHECK(img.w == 8 && img.px && img.px[0] == 0 && img.px[7] == 255);
    image_free(&img);
    n = palette_png(png, sizeof png, 3);
    CHECK(image_decode(png, n, &img, &msg) == PH_EFORMAT && img.px == NULL);
    CHECKF(strstr(msg.text, "palette index 7") && strstr(msg.text, "3 entries"), "[%s]", msg.text);
}

static void test_arena_sizes(void)
{
    ph_msg msg;
    CHECK(arena_box(4, 100, &msg) == NULL && strstr(msg.text, "4x100"));
    CHECK(arena_box(100, ARENA_MAX_SIDE + 1, &msg) == NULL);
    arena_t *a = arena_box(100, 50, &msg);
    CHECK(a && arena_count(a, ARENA_FREE) == 5000 && arena_at(a, -1, 0) == ARENA_WALL);
    arena_destroy(a);
}

static const tcase cases[] = {
    {"pgm_binary_and_ascii", test_pgm_binary_and_ascii},
    {"pgm_hostile", test_pgm_hostile},
    {"png_and_arena", test_png_and_arena},
    {"png_hostile", test_png_hostile},
    {"png_text_bomb", test_png_text_bomb},
    {"png_palette_index", test_png_palette_index},
    {"arena_sizes", test_arena_sizes},
    {NULL, NULL},
};

int main(int argc, char **argv)
{
    return tcase_main(cases, argc, argv);
}
