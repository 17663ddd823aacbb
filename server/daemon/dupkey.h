/* dupkey.h - finding a repeated key among many in time linear in their number.
 *
 * Requests and configs are hostile: a 64 KB request holds 16,000 keys and a config
 * hundreds of thousands, so comparing every pair (as both once did) lets one message
 * cost seconds. A hash set does it in one pass; its hash is keyed by a secret, so that
 * no one can choose keys that collide and make it quadratic again.
 */
#ifndef DUPKEY_H
#define DUPKEY_H

#include <stddef.h>
#include <stdint.h>

/* A key: n bytes at p (not NUL-terminated, may be NULL when n is 0), at position `at`
 * of its map or object. */
typedef struct {
    const char *p;
    size_t n;
    size_t at;
} dupkey_span;

/* Up to DUPKEY_SMALL keys are compared pairwise, and fit a caller's stack array. */
#define DUPKEY_SMALL 16
#define DUPKEY_NONE SIZE_MAX        /* no key repeats */
#define DUPKEY_NOMEM (SIZE_MAX - 1) /* no memory to look */

/* dupkey_first returns the position (`at`) of the first of keys[0..n) (given in map
 * order) that repeats an earlier one: the key a pairwise scan would name. DUPKEY_NONE
 * when all differ, DUPKEY_NOMEM without memory. Not thread-safe on its first call (it
 * draws the process's hash key). */
size_t dupkey_first(const dupkey_span *keys, size_t n);

#endif
