/* phc_text.c - strings from the network shown on a terminal. A status message's mode is
 * any bytes anyone on the multicast group chose: printed raw, ESC sequences in it could
 * retitle, clear or reprogram the user's terminal. And names a user typed, matched
 * against the names a client knows, for "did you mean" suggestions. */
#include "phc.h"

#include <ctype.h>
#include <stdio.h>
#include <string.h>
#include <strings.h>

char *phc_escape(const char *s, char *out, size_t cap)
{
    static const char hex[] = "0123456789abcdef";
    size_t o = 0;
    for (; *s; s++) {
        unsigned char c = (unsigned char)*s;
        bool plain = c >= 0x20 && c < 0x7f && c != '\\';
        size_t need = plain ? 1 : c == '\\' ? 2 : 4;
        if (o + need >= cap)
            break;
        if (plain) {
            out[o++] = (char)c;
        } else if (c == '\\') {
            out[o++] = '\\', out[o++] = '\\';
        } else {
            out[o++] = '\\', out[o++] = 'x', out[o++] = hex[c >> 4], out[o++] = hex[c & 15];
        }
    }
    out[o] = 0;
    return out;
}

/* distance is the Levenshtein distance of a and b ignoring case, capped at 99 (names on a
 * command line are short; a long one is no typo of a known name anyway). */
static int distance(const char *a, const char *b)
{
    size_t la = strlen(a), lb = strlen(b);
    int row[64];
    if (la >= 63 || lb >= 63)
        return 99;
    for (size_t j = 0; j <= lb; j++)
        row[j] = (int)j;
    for (size_t i = 1; i <= la; i++) {
        int diag = row[0];
        row[0] = (int)i;
        for (size_t j = 1; j <= lb; j++) {
            int up = row[j];
            int same = tolower((unsigned char)a[i - 1]) == tolower((unsigned char)b[j - 1]);
            int best = diag + !same;
            best = up + 1 < best ? up + 1 : best;
            best = row[j - 1] + 1 < best ? row[j - 1] + 1 : best;
            row[j] = best;
            diag = up;
        }
    }
    return row[lb];
}

const char *phc_closest(const char *word, const char *const *names, size_t n)
{
    const char *best = NULL;
    int bd = 99, limit = strlen(word) <= 4 ? 1 : 2; /* more would suggest anything for "x" */
    for (size_t i = 0; i < n; i++) {
        if (!strcasecmp(word, names[i]))
            return names[i]; /* only the case differs: surely meant */
        int d = distance(word, names[i]);
        if (d < bd)
            bd = d, best = names[i];
    }
    return bd <= limit ? best : NULL;
}

bool phc_missing_value(const char *prog, const char *option, const char *v)
{
    if (!v)
        fprintf(stderr, "%s: %s needs a value (see --help)\n", prog, option);
    else if (!strncmp(v, "--", 2))
        fprintf(stderr, "%s: %s needs a value, not the option '%s' (see --help)\n", prog,
                option, v);
    return !v || !strncmp(v, "--", 2);
}
