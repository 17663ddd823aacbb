/* jnum.c - JSON number literals beyond 2^53 (jnum.h). The literal is compared with 2^53
 * in decimal, digit by digit, since reading it as a double is the rounding in question. */
#include "jnum.h"

#include <limits.h>
#include <stdbool.h>
#include <string.h>

static const char two53[] = "9007199254740992"; /* 16 digits */

static bool digit(char c)
{
    return c >= '0' && c <= '9';
}

/* literal_end is the end of the number literal that begins at i: the characters a number
 * may hold, taken greedily (a malformed one is the parser's to refuse). */
static size_t literal_end(const char *t, size_t n, size_t i)
{
    while (i < n && (digit(t[i]) || strchr("+-.eE", t[i])))
        i++;
    return i;
}

/* beyond: whether the literal t[0..n) is above 2^53 in magnitude. Its digits (integer and
 * fraction, leading zeros dropped) are d, and it has m digits before the point once its
 * exponent is applied: more than 16 is beyond, fewer is not, and 16 compares d with 2^53,
 * any nonzero digit after the 16th making an equal prefix beyond. */
static bool beyond(const char *t, size_t n)
{
    char d[18];
    size_t nd = 0, i = t[0] == '-';
    long m = 0, exp = 0;
    bool frac = false, more = false;
    /* |m| <= n: an exponent past n + 16 decides by its sign alone, and is held there (a
     * fixed cap let "0.<a million zeros>9007199254740993e1000016" through as small) */
    long cap = n < (size_t)(LONG_MAX / 20) ? (long)n + 17 : LONG_MAX / 20;
    for (; i < n && (digit(t[i]) || t[i] == '.'); i++) {
        if (t[i] == '.') {
            frac = true;
            continue;
        }
        if (!nd && t[i] == '0') { /* a leading zero: after the point, one place smaller */
            m -= frac;
            continue;
        }
        m += !frac;
        if (nd < 16)
            d[nd++] = t[i];
        else
            more |= t[i] != '0';
    }
    if (i < n && (t[i] == 'e' || t[i] == 'E')) {
        bool neg = ++i < n && t[i] == '-';
        i += i < n && (t[i] == '-' || t[i] == '+');
        for (; i < n && digit(t[i]); i++)
            if (exp < cap)
                exp = exp * 10 + (t[i] - '0');
        exp = neg ? -exp : exp;
    }
    if (!nd)
        return false; /* zero */
    m += exp;
    if (m != 16)
        return m > 16;
    while (nd < 16)
        d[nd++] = '0';
    int c = memcmp(d, two53, 16);
    return c > 0 || (c == 0 && more);
}

size_t jnum_beyond(const char *text, size_t n, size_t *len)
{
    bool in_string = false;
    for (size_t i = 0; i < n; i++) {
        char c = text[i];
        if (in_string) {
            if (c == '\\')
                i++; /* the escaped character: \" does not end the string */
            else if (c == '"')
                in_string = false;
        } else if (c == '"') {
            in_string = true;
        } else if (c == '-' || digit(c)) {
            size_t end = literal_end(text, n, i);
            if (beyond(text + i, end - i)) {
                if (len)
                    *len = end - i;
                return i;
            }
            i = end - 1;
        }
    }
    return JNUM_NONE;
}
