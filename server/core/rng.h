/* rng.h - the simulation's source of randomness: wyrand (Wang Yi's generator from
 * wyhash), a 64-bit Weyl sequence finished by one 64x64->128-bit multiply.
 *
 * Chosen for the hot loops: one draw is an add, an xor and a multiply, and its 64 bits
 * serve two 32-bit decisions. It passes BigCrush and PractRand. The state is a plain
 * value: copying it snapshots the stream.
 */
#ifndef RNG_H
#define RNG_H

#include <stdint.h>

typedef struct {
    uint64_t s;
} rng_t;

/* rng_seed initialises r from a 64-bit seed; any seed (including 0) is valid. */
void rng_seed(rng_t *r, uint64_t seed);

/* rng_u64 returns the next uniformly distributed 64-bit value. */
static inline uint64_t rng_u64(rng_t *r)
{
    r->s += 0xa0761d6478bd642fULL;
    __extension__ unsigned __int128 t = (unsigned __int128)r->s * (r->s ^ 0xe7037ed1a0b428dbULL);
    return (uint64_t)(t >> 64) ^ (uint64_t)t;
}

/* rng_u32 returns the next uniformly distributed 32-bit value. */
static inline uint32_t rng_u32(rng_t *r)
{
    return (uint32_t)(rng_u64(r) >> 32);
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

/* rng_threshold converts a probability in [0, 1] into a threshold t such that a uniform
 * 32-bit value v satisfies `v < t` with that probability (exactly never for p = 0).
 * p = 1 maps to UINT32_MAX, which is true with probability 1 - 2^-32. */
uint32_t rng_threshold(double p);

/* rng_double returns a uniform double in [0, 1). */
double rng_double(rng_t *r);

#endif
