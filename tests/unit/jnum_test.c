/* jnum_test.c - number literals beyond 2^53 (jnum.h): named cases, then random literals
 * near 2^53 judged against long double, which holds them exactly enough (64-bit
 * mantissa: 2^53 plus a tenth is still above 2^53). */
#include "jnum.h"
#include "rng.h"
#include "tcase.h"

#include <stdbool.h>
#include <stdlib.h>
#include <string.h>

static size_t at(const char *text)
{
    return jnum_beyond(text, strlen(text), NULL);
}

static void test_named(void)
{
    static const struct {
        const char *text;
        size_t want;
    } cases[] = {
        {"{\"seed\": 9007199254740993}", 9},
        {"{\"seed\": 9007199254740992}", JNUM_NONE},  /* 2^53 itself is exact */
        {"{\"seed\": 9007199254740991}", JNUM_NONE},
        {"[-9007199254740993]", 1},
        {"[9007199254740992.0, 9007199254740992.5]", 21},
        {"[1e16]", 1},
        {"[0.0001e19, 0.00009007199254740992e20]", JNUM_NONE}, /* 1e15, 2^53 */
        {"[0.0001e21]", 1},
        {"[1E+15, 9.007199254740992e15, 0.9007199254740993e16]", 30},
        {"[90071992547409920e-1, 90071992547409921e-1]", 23},
        {"[0.0000000000000000000001, 1e-400, 0, -0.0, 123.456e3]", JNUM_NONE},
        {"[1e99999999999999999999]", 1},
        {"{\"99999999999999999999\": \"1e20 in a string\", \"x\\\"1e20\": 1}", JNUM_NONE},
        {"{\"a\": \"\\\\\", \"b\": 1e17}", 17}, /* an escaped backslash ends its string */
        {"", JNUM_NONE},
        {"-", JNUM_NONE},
        {"1e", JNUM_NONE},
    };
    for (size_t i = 0; i < sizeof cases / sizeof *cases; i++)
        CHECKF(at(cases[i].text) == cases[i].want, "%s: %zu, not %zu", cases[i].text,
               at(cases[i].text), cases[i].want);
    size_t len = 0;
    jnum_beyond("[12345678901234567890, 1]", 25, &len);
    CHECK(len == 20);
}

/* test_long_literals: a literal far longer than its exponent's digits, its point moved
 * back by a million places, or forward: judged by its value (a config may be 4 MiB). */
static void test_long_literals(void)
{
    size_t z = 1000000, cap = z + 64;
    char *t = malloc(cap);
    CHECK(t != NULL);
    if (!t)
        return;
    /* 0.<z zeros>9007199254740993e(z + 16) is 2^53 + 1 */
    int n = snprintf(t, cap, "[0.");
    memset(t + n, '0', z);
    n += (int)z;
    n += snprintf(t + n, cap - (size_t)n, "9007199254740993e%zu]", z + 16);
    CHECKF(jnum_beyond(t, (size_t)n, NULL) == 1, "2^53 + 1 with its point a million places "
           "on: %zu", jnum_beyond(t, (size_t)n, NULL));
    /* 9007199254740992<z zeros>e-z is 2^53 */
    n = snprintf(t, cap, "[9007199254740992");
    memset(t + n, '0', z);
    n += (int)z;
    n += snprintf(t + n, cap - (size_t)n, "e-%zu]", z);
    CHECKF(jnum_beyond(t, (size_t)n, NULL) == JNUM_NONE, "2^53 with a million zeros and "
           "e-%zu: %zu", z, jnum_beyond(t, (size_t)n, NULL));
    free(t);
}

/* random_literal writes a literal of about 2^53: 15 to 17 digits, maybe a one-digit
 * fraction, maybe an exponent that moves the point back. */
static void random_literal(rng_t *r, char *out, size_t cap)
{
    char digits[24];
    uint32_t nd = 15 + rng_below(r, 3);
    uint64_t base = 9007199254740992ull / (nd == 15 ? 10 : 1) * (nd == 17 ? 10 : 1);
    uint64_t v = base - 50 + rng_below(r, 100);
    snprintf(digits, sizeof digits, "%llu", (unsigned long long)v);
    int shift = rng_below(r, 3) == 0 ? (int)rng_below(r, 3) : 0;
    char frac[4] = "";
    if (rng_below(r, 2))
        snprintf(frac, sizeof frac, ".%u", rng_below(r, 10));
    if (shift)
        snprintf(out, cap, "%s%s%se%d", rng_below(r, 2) ? "-" : "", digits, frac, -shift);
    else
        snprintf(out, cap, "%s%s%s", rng_below(r, 2) ? "-" : "", digits, frac);
}

static void test_random_against_long_double(void)
{
    rng_t r;
    rng_seed(&r, 53);
    int wrong = 0, above = 0;
    for (int i = 0; i < 200000; i++) {
        char lit[48];
        random_literal(&r, lit, sizeof lit);
        bool want = fabsl(strtold(lit, NULL)) > 9007199254740992.0L;
        bool got = at(lit) == 0;
        above += want;
        if (got != want && wrong++ < 5)
            fprintf(stderr, "  %s: %s, not %s\n", lit, got ? "beyond" : "within",
                    want ? "beyond" : "within");
    }
    CHECKF(wrong == 0, "%d of 200000 judged wrong", wrong);
    CHECKF(above > 20000 && above < 180000, "%d beyond: the literals straddle 2^53", above);
}

int main(int argc, char **argv)
{
    static const tcase cases[] = {
        {"named", test_named},
        {"long_literals", test_long_literals},
        {"random_against_long_double", test_random_against_long_double},
        {NULL, NULL},
    };
    return tcase_main(cases, argc, argv);
}
