/* image_test.c - PGM (P2, P5, 16-bit) and PNG decoding, and hostile headers. */
#include "arena.h"
#include "image.h"
#include "tcase.h"

#include <png.h>
#include <stdlib.h>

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
    {"arena_sizes", test_arena_sizes},
    {NULL, NULL},
};

int main(int argc, char **argv)
{
    return tcase_main(cases, argc, argv);
}
