/* hash.c - word-at-a-time multiply-xorshift mixing; fast enough to hash a 2048x2048
 * trail (16 MB) in a few milliseconds. */
#include "hash.h"

#include <string.h>

static inline uint64_t mix(uint64_t h, uint64_t v)
{
    h ^= v * 0x9e3779b97f4a7c15ULL;
    h = (h ^ (h >> 32)) * 0xd6e8feb86659fd93ULL;
    return h ^ (h >> 29);
}

uint64_t hash_u64(uint64_t h, uint64_t v)
{
    return mix(h, v);
}

uint64_t hash_f64(uint64_t h, double v)
{
    uint64_t bits;
    memcpy(&bits, &v, sizeof bits);
    return mix(h, bits);
}

uint64_t hash_bytes(uint64_t h, const void *data, size_t n)
{
    const unsigned char *p = data;
    /* Four independent lanes keep the multiplier pipeline busy on large buffers. */
    uint64_t lane[4] = {h, h ^ 1, h ^ 2, h ^ 3};
    size_t i = 0;
    for (; i + 32 <= n; i += 32) {
        for (int k = 0; k < 4; k++) {
            uint64_t v;
            memcpy(&v, p + i + 8 * k, 8);
            lane[k] = mix(lane[k], v);
        }
    }
    for (; i + 8 <= n; i += 8) {
        uint64_t v;
        memcpy(&v, p + i, 8);
        lane[0] = mix(lane[0], v);
    }
    uint64_t tail = 0;
    if (n > i) /* an empty buffer may come as a NULL pointer */
        memcpy(&tail, p + i, n - i);
    h = mix(lane[0], tail);
    for (int k = 1; k < 4; k++)
        h = mix(h, lane[k]);
    return mix(h, n);
}
