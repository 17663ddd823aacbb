/* rng.h - the simulation's only source of randomness: xoshiro128++ seeded by splitmix64.
 *
 * Small, fast and fully specified, so that a seed gives the same stream on every build.
 * The state is a plain value: copying it snapshots the stream.
 */
#ifndef RNG_H
#define RNG_H

#include <stdint.h>

typedef struct {
    uint32_t s[4];
} rng_t;

/* rng_seed initialises r from a 64-bit seed; any seed (including 0) is valid. */
void rng_seed(rng_t *r, uint64_t seed);

static inline uint32_t rng_rotl(uint32_t x, int k)
{
    return (x << k) | (x >> (32 - k));
}

/* rng_u32 returns the next uniformly distributed 32-bit value. */
static inline uint32_t rng_u32(rng_t *r)
{
    uint32_t *s = r->s;
    uint32_t out = rng_rotl(s[0] + s[3], 7) + s[0];
    uint32_t t = s[1] << 9;
    s[2] ^= s[0];
    s[3] ^= s[1];
    s[1] ^= s[2];
    s[0] ^= s[3];
    s[2] ^= t;
    s[3] = rng_rotl(s[3], 11);
    return out;
}

/* rng_below returns a uniform integer in [0, n) for n >= 1 (Lemire's method, unbiased). */
static inline uint32_t rng_below(rng_t *r, uint32_t n)
{
    uint64_t m = (uint64_t)rng_u32(r) * n;
    uint32_t low = (uint32_t)m;
    if (low < n) {
        uint32_t threshold = (uint32_t)(-n) % n;
        while (low < threshold) {
            m = (uint64_t)rng_u32(r) * n;
            low = (uint32_t)m;
        }
    }
    return (uint32_t)(m >> 32);
}

/* rng_threshold converts a probability in [0, 1] into a threshold t such that
 * `rng_u32(r) < t` happens with that probability (exactly 0 for p = 0). p = 1 maps to
 * UINT32_MAX, which is true with probability 1 - 2^-32. */
uint32_t rng_threshold(double p);

/* rng_double returns a uniform double in [0, 1). */
double rng_double(rng_t *r);

#endif
