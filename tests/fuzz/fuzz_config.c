/* fuzz_config.c - libFuzzer target: arbitrary text as a configuration file. */
#include "config.h"

#include <stdlib.h>

int LLVMFuzzerTestOneInput(const unsigned char *data, size_t len)
{
    ph_msg m;
    cfg_t *c = cfg_parse((const char *)data, len, "fuzz", "/nonexistent", &m);
    cfg_destroy(c);
    return 0;
}
