/* utf8.c - see utf8.h. */
#include "utf8.h"

#include <stdbool.h>

size_t utf8_seq(const unsigned char *b, size_t n)
{
    size_t len = b[0] >= 0xf0 ? 4 : b[0] >= 0xe0 ? 3 : b[0] >= 0xc2 ? 2 : 0;
    if (!len || len > n || b[0] > 0xf4)
        return 0;
    uint32_t cp = b[0] & (0x7f >> len);
    for (size_t i = 1; i < len; i++) {
        if ((b[i] & 0xc0) != 0x80)
            return 0;
        cp = cp << 6 | (b[i] & 0x3f);
    }
    bool overlong = (len == 3 && cp < 0x800) || (len == 4 && cp < 0x10000);
    bool bad = cp < 0xa0 || (cp >= 0xd800 && cp < 0xe000) || cp > 0x10ffff;
    return overlong || bad ? 0 : len;
}

uint32_t utf8_code_point(const unsigned char *b, size_t len)
{
    uint32_t cp = len == 1 ? b[0] : b[0] & (0x7f >> len);
    for (size_t i = 1; i < len; i++)
        cp = cp << 6 | (b[i] & 0x3f);
    return cp;
}
