/* rng.c - seeding and the slower helpers of the generator. */
#include "rng.h"

static uint64_t splitmix64(uint64_t *x)
{
    uint64_t z = (*x += 0x9e3779b97f4a7c15ULL);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
    return z ^ (z >> 31);
}

void rng_seed(rng_t *r, uint64_t seed)
{
    uint64_t x = seed;
    uint64_t a = splitmix64(&x), b = splitmix64(&x);
    r->s[0] = (uint32_t)a;
    r->s[1] = (uint32_t)(a >> 32);
    r->s[2] = (uint32_t)b;
    r->s[3] = (uint32_t)(b >> 32);
    /* xoshiro must not start from the all-zero state; splitmix64 makes that
     * astronomically unlikely, but a seed that hits it still gets a valid stream. */
    if ((r->s[0] | r->s[1] | r->s[2] | r->s[3]) == 0) r->s[0] = 1;
}

uint32_t rng_threshold(double p)
{
    if (!(p > 0.0)) return 0;
    if (p >= 1.0) return UINT32_MAX;
    return (uint32_t)(p * 4294967296.0);
}

double rng_double(rng_t *r)
{
    uint64_t hi = rng_u32(r), lo = rng_u32(r);
    return (double)((hi << 21) ^ (lo >> 11)) * (1.0 / 9007199254740992.0);
}
