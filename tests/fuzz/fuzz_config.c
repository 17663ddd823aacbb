/* fuzz_config.c - libFuzzer target: arbitrary text as a configuration file. */
#include "config.h"
#include "fuzz.h"

#include <stdlib.h>

static const char *outcome = "(none)";

void fuzz_fresh(void) {}

const char *fuzz_outcome(void)
{
    return outcome;
}

int LLVMFuzzerTestOneInput(const unsigned char *data, size_t len)
{
    ph_msg m;
    cfg_t *c = cfg_parse((const char *)data, len, "fuzz", "/nonexistent", &m);
    outcome = c ? "accepted" : "refused";
    cfg_destroy(c);
    return 0;
}
