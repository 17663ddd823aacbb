/* dupkey.c - duplicate keys found with a hash set under a secret key (see dupkey.h).
 *
 * The hash is SipHash-1-3 keyed by 128 random bits drawn once per process, as Redis and
 * Python key their tables: without the key no one can choose keys that collide, so the
 * set stays O(1) a key for any input. The answer never depends on the key, only the
 * time it takes.
 */
#include "dupkey.h"

#include <stdbool.h>
#include <stdlib.h>
#include <string.h>
#include <sys/random.h>
#include <time.h>
#include <unistd.h>

static uint64_t sip_key[2];
static bool sip_keyed;

static void draw_key(void)
{
    if (getrandom(sip_key, sizeof sip_key, GRND_NONBLOCK) != (ssize_t)sizeof sip_key) {
        /* No entropy this early in boot: weaker, but still not known in advance. */
        struct timespec ts;
        clock_gettime(CLOCK_REALTIME, &ts);
        sip_key[0] ^= (uint64_t)ts.tv_nsec << 32 ^ (uint64_t)ts.tv_sec ^ (uint64_t)getpid();
        sip_key[1] ^= (uint64_t)(uintptr_t)&ts * 0x9e3779b97f4a7c15u;
    }
    sip_keyed = true;
}

static uint64_t rotl(uint64_t x, int b)
{
    return x << b | x >> (64 - b);
}

static void sip_round(uint64_t v[4])
{
    v[0] += v[1], v[1] = rotl(v[1], 13), v[1] ^= v[0], v[0] = rotl(v[0], 32);
    v[2] += v[3], v[3] = rotl(v[3], 16), v[3] ^= v[2];
    v[0] += v[3], v[3] = rotl(v[3], 21), v[3] ^= v[0];
    v[2] += v[1], v[1] = rotl(v[1], 17), v[1] ^= v[2], v[2] = rotl(v[2], 32);
}

static void sip_absorb(uint64_t v[4], uint64_t m)
{
    v[3] ^= m;
    sip_round(v);
    v[0] ^= m;
}

/* sip13 is SipHash-1-3 of p[0..n). */
static uint64_t sip13(const char *p, size_t n)
{
    uint64_t v[4] = {sip_key[0] ^ 0x736f6d6570736575u, sip_key[1] ^ 0x646f72616e646f6du,
                     sip_key[0] ^ 0x6c7967656e657261u, sip_key[1] ^ 0x7465646279746573u};
    size_t i = 0;
    for (; i + 8 <= n; i += 8) {
        uint64_t m = 0;
        for (int b = 7; b >= 0; b--)
            m = m << 8 | (unsigned char)p[i + b]; /* little-endian, as specified */
        sip_absorb(v, m);
    }
    uint64_t last = (uint64_t)n << 56;
    for (int b = 0; i + b < n; b++)
        last |= (uint64_t)(unsigned char)p[i + b] << (8 * b);
    sip_absorb(v, last);
    v[2] ^= 0xff;
    for (int r = 0; r < 3; r++)
        sip_round(v);
    return v[0] ^ v[1] ^ v[2] ^ v[3];
}

static bool same(const dupkey_span *a, const dupkey_span *b)
{
    return a->n == b->n && (a->n == 0 || memcmp(a->p, b->p, a->n) == 0);
}

/* few: a handful of keys is cheaper to compare pairwise than to hash. */
static size_t few(const dupkey_span *keys, size_t n)
{
    for (size_t i = 1; i < n; i++)
        for (size_t j = 0; j < i; j++)
            if (same(&keys[i], &keys[j]))
                return keys[i].at;
    return DUPKEY_NONE;
}

size_t dupkey_first(const dupkey_span *keys, size_t n)
{
    if (n <= DUPKEY_SMALL)
        return few(keys, n);
    if (n >= UINT32_MAX / 2)
        return DUPKEY_NOMEM;
    if (!sip_keyed)
        draw_key();
    size_t mask = 1;
    while (mask < 2 * n)
        mask <<= 1;
    mask--;
    uint32_t *slot = calloc(mask + 1, sizeof *slot); /* index + 1 of a key, 0 = empty */
    if (!slot)
        return DUPKEY_NOMEM;
    size_t found = DUPKEY_NONE;
    for (size_t i = 0; i < n && found == DUPKEY_NONE; i++) {
        size_t h = (size_t)sip13(keys[i].p, keys[i].n) & mask;
        while (slot[h] && !same(&keys[slot[h] - 1], &keys[i]))
            h = (h + 1) & mask;
        if (slot[h])
            found = keys[i].at; /* keys come in map order: this is the first repeat */
        slot[h] = (uint32_t)i + 1;
    }
    free(slot);
    return found;
}
