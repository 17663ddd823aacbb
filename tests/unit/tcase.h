/* tcase.h - a minimal table-driven test harness: each test file lists named cases;
 * `prog` runs them all, `prog NAME` runs one. A failed CHECK reports file, line and
 * expression, and the case goes on so that one run shows every failure. */
#ifndef TCASE_H
#define TCASE_H

#include <math.h>
#include <stdio.h>
#include <string.h>

typedef struct {
    const char *name;
    void (*fn)(void);
} tcase;

static int tcase_failures;

#define CHECK(cond)                                                                                \
    do {                                                                                           \
        if (!(cond)) {                                                                             \
            fprintf(stderr, "  FAIL %s:%d: %s\n", __FILE__, __LINE__, #cond);                      \
            tcase_failures++;                                                                      \
        }                                                                                          \
    } while (0)

#define CHECKF(cond, ...)                                                                          \
    do {                                                                                           \
        if (!(cond)) {                                                                             \
            fprintf(stderr, "  FAIL %s:%d: %s: ", __FILE__, __LINE__, #cond);                      \
            fprintf(stderr, __VA_ARGS__);                                                          \
            fputc('\n', stderr);                                                                   \
            tcase_failures++;                                                                      \
        }                                                                                          \
    } while (0)

static inline int tcase_main(const tcase *cases, int argc, char **argv)
{
    int ran = 0, failed = 0;
    for (const tcase *c = cases; c->name; c++) {
        if (argc > 1 && strcmp(argv[1], c->name) != 0)
            continue;
        int before = tcase_failures;
        c->fn();
        ran++;
        if (tcase_failures != before) {
            failed++;
            fprintf(stderr, "not ok %s\n", c->name);
        } else {
            fprintf(stderr, "ok %s\n", c->name);
        }
    }
    if (!ran) {
        fprintf(stderr, "no test case matched\n");
        return 2;
    }
    fprintf(stderr, "%d cases, %d failed\n", ran, failed);
    return failed ? 1 : 0;
}

#endif
