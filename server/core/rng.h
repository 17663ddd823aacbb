/* rng.h - the simulation's source of randomness: SplitMix64 (Steele, Lea and Flood,
 * "Fast splittable pseudorandom number generators", 2014; Java's SplittableRandom).
 *
 * Chosen for the hot loops: one draw is an add, two multiplies and three xor-shifts,
 * its 64 bits serve two 32-bit decisions, and the state advances by a constant add,
 * so successive draws overlap in the pipeline. It passes BigCrush. The state is a
 * plain value: copying it snapshots the stream.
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
    uint64_t z = (r->s += 0x9e3779b97f4a7c15ULL);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
    return z ^ (z >> 31);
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
