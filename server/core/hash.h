/* hash.h - a small 64-bit hash for state fingerprints (not cryptographic).
 *
 * Used to prove determinism: equal states give equal hashes on one build; the chance
 * that two different states collide is about 2^-64 per comparison.
 */
#ifndef HASH_H
#define HASH_H

#include <stddef.h>
#include <stdint.h>

#define HASH_INIT 0x6a09e667f3bcc908ULL

/* hash_bytes mixes n bytes into h and returns the new value. */
uint64_t hash_bytes(uint64_t h, const void *data, size_t n);

/* hash_u64 and hash_f64 mix one value (doubles by bit pattern). */
uint64_t hash_u64(uint64_t h, uint64_t v);
uint64_t hash_f64(uint64_t h, double v);

#endif
