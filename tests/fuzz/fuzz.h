/* fuzz.h - what every fuzz target defines. libFuzzer calls LLVMFuzzerTestOneInput;
 * replay.c (the normal build's regression runner) calls it too, and checks each kept
 * reproducer's outcome against the one recorded beside it (NAME.expect): fuzz_fresh
 * first, so that the outcome does not depend on the inputs before it, then
 * fuzz_outcome after it. */
#ifndef FUZZ_H
#define FUZZ_H

#include <stddef.h>

int LLVMFuzzerTestOneInput(const unsigned char *data, size_t len);

/* fuzz_fresh returns the target to the state it starts in (a no-op when it keeps none). */
void fuzz_fresh(void);

/* fuzz_outcome says in one line what the last input got: for the command target the
 * reply ("ok", or its error code and field); for a decoder or loader "accepted" or
 * "refused" (or which stage refused it). */
const char *fuzz_outcome(void);

#endif
