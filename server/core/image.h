/* image.h - decoding of arena images (PGM P2/P5 and PNG) into 8-bit greyscale.
 *
 * Decoding works on bytes in memory so that the fuzzers and the file loader share one
 * path. Every size and header field is hostile until checked.
 */
#ifndef IMAGE_H
#define IMAGE_H

#include "ph_err.h"

#include <stddef.h>
#include <stdint.h>

#define IMAGE_MAX_SIDE 4096                /* largest accepted width or height, pixels */
#define IMAGE_MAX_FILE (64u * 1024 * 1024) /* largest accepted file, bytes */

typedef struct {
    int w, h;
    uint8_t *px; /* w * h grey values, row-major, row 0 first; owned by the image */
} image_t;

/* image_decode decodes a PGM or PNG held in data[0..len) into *out (grey, 8 bits; 16-bit
 * and colour input is reduced). Returns PH_EFORMAT for malformed or unsupported data,
 * PH_ELIMIT for images larger than IMAGE_MAX_SIDE; *out is untouched on failure. The
 * caller owns out->px and frees it with image_free. */
ph_err image_decode(const uint8_t *data, size_t len, image_t *out, ph_msg *msg);

/* image_load reads and decodes the file at path: PH_EIO (naming the path) if it is not
 * a regular file of at most IMAGE_MAX_FILE bytes that opens at once (see file.h). */
ph_err image_load(const char *path, image_t *out, ph_msg *msg);

/* image_free releases img->px; harmless on a zeroed image. */
void image_free(image_t *img);

#endif
