/* fuzz_image.c - libFuzzer target: arbitrary bytes as an arena image (PGM or PNG). */
#include "arena.h"
#include "fuzz.h"
#include "image.h"

static const char *outcome = "(none)";

void fuzz_fresh(void) {}

/* "refused" by the decoder, "no arena" when it decodes but makes no arena, "accepted". */
const char *fuzz_outcome(void)
{
    return outcome;
}

int LLVMFuzzerTestOneInput(const unsigned char *data, size_t len)
{
    image_t img = {0, 0, NULL};
    ph_msg m;
    outcome = "refused";
    if (image_decode(data, len, &img, &m) == PH_OK) {
        arena_t *a = arena_from_image(&img, &m);
        outcome = a ? "accepted" : "no arena";
        arena_destroy(a);
    }
    image_free(&img);
    return 0;
}
