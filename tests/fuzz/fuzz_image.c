/* fuzz_image.c - libFuzzer target: arbitrary bytes as an arena image (PGM or PNG). */
#include "arena.h"
#include "image.h"

int LLVMFuzzerTestOneInput(const unsigned char *data, size_t len)
{
    image_t img = {0, 0, NULL};
    ph_msg m;
    if (image_decode(data, len, &img, &m) == PH_OK) {
        arena_t *a = arena_from_image(&img, &m);
        arena_destroy(a);
    }
    image_free(&img);
    return 0;
}
