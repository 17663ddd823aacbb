/* utf8.h - reading UTF-8 as text shown to people: the daemon's client names (srv.c) and
 * the clients' JSON output (phc_req.c) accept the same sequences. */
#ifndef UTF8_H
#define UTF8_H

#include <stddef.h>
#include <stdint.h>

/* utf8_seq returns the length of the valid UTF-8 sequence at b[0..n) encoding a
 * printable code point (U+00A0 and up; no C1 controls, surrogates or overlongs), or 0;
 * n >= 1. */
size_t utf8_seq(const unsigned char *b, size_t n);

/* utf8_code_point decodes the len bytes of a sequence utf8_seq accepted (or one ASCII
 * byte, len 1). */
uint32_t utf8_code_point(const unsigned char *b, size_t len);

#endif
