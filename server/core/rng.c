/* rng.c - seeding and the slower helpers of the generator. */
#include "rng.h"

void rng_seed(rng_t *r, uint64_t seed)
{
    /* Scramble the seed once, so that nearby seeds (1, 2, 3...) start far apart in the
     * sequence rather than one increment from each other. */
    rng_t mix = {seed};
    r->s = rng_u64(&mix) ^ seed;
}

uint32_t rng_threshold(double p)
{
    if (!(p > 0.0))
        return 0;
    if (p >= 1.0)
        return UINT32_MAX;
    return (uint32_t)(p * 4294967296.0);
}

double rng_double(rng_t *r)
{
    return (double)(rng_u64(r) >> 11) * (1.0 / 9007199254740992.0);
}
