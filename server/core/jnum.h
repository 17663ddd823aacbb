/* jnum.h - JSON number literals beyond what a double holds exactly.
 *
 * cJSON reads every number as a double, which holds each whole number up to 2^53 and
 * rounds beyond it: a config's "seed": 9007199254740993 was read as 2^53 and used, and
 * physarum-ctl raw sent it so. Nothing a config, a command or a browser gives may be
 * that large (the largest bound anywhere is 2^53), so the readers look at the text before
 * cJSON does and refuse such a literal, naming where it is (config.c, ctl.c, wsp.c). */
#ifndef JNUM_H
#define JNUM_H

#include <stddef.h>

#define JNUM_NONE ((size_t)-1)

/* jnum_beyond returns the offset in text[0..n) of the first number literal outside a
 * string whose magnitude is above 2^53 (9007199254740992), in any notation ("1e16",
 * "9007199254740992.5"), or JNUM_NONE. Malformed JSON is scanned all the same (the
 * parser refuses it after). *len, when not NULL, is set to the literal's length. */
size_t jnum_beyond(const char *text, size_t n, size_t *len);

#endif
