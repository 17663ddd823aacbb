/* arena.h - the static layout of the world: which cells are walls, which are free, and
 * which free cells form the start region for initial placement.
 *
 * Image grey values (documented in README "Arena images"):
 *   0..63    wall   (black)
 *   64..191  free, start region (mid grey, e.g. 128)
 *   192..255 free   (white)
 * Image row 0 is lattice row y = 0.
 */
#ifndef ARENA_H
#define ARENA_H

#include "image.h"
#include "ph_err.h"

#include <stdbool.h>
#include <stdint.h>

#define ARENA_MAX_SIDE IMAGE_MAX_SIDE

typedef enum { ARENA_FREE = 0, ARENA_WALL = 1, ARENA_START = 2 } arena_cell;

typedef struct arena arena_t;

/* arena_box creates an empty w x h arena (all free, no start region).
 * Returns NULL with msg set when a side is outside 8..ARENA_MAX_SIDE. */
arena_t *arena_box(int w, int h, ph_msg *msg);

/* arena_from_image creates an arena from grey pixels by the table above. */
arena_t *arena_from_image(const image_t *img, ph_msg *msg);

/* arena_load reads an image file (PGM or PNG) and makes an arena of it. */
arena_t *arena_load(const char *path, ph_msg *msg);

/* arena_copy returns an independent copy of a (NULL on allocation failure). */
arena_t *arena_copy(const arena_t *a);

/* arena_digest fingerprints a's size and every cell: equal for the same lattice, whatever
 * image file it came from. */
uint64_t arena_digest(const arena_t *a);

/* arena_destroy frees a; harmless on NULL. */
void arena_destroy(arena_t *a);

int arena_width(const arena_t *a);
int arena_height(const arena_t *a);

/* arena_at returns the kind of cell (x, y); cells outside the lattice are walls. */
arena_cell arena_at(const arena_t *a, int x, int y);

/* arena_set changes cell (x, y) (ignored outside the lattice). */
void arena_set(arena_t *a, int x, int y, arena_cell kind);

/* arena_cells returns the w * h cells, row by row, as arena_cell values (for
 * snapshots); arena_from_cells makes an arena of such cells, refusing (PH_EFORMAT) a
 * value that is no arena_cell. */
const uint8_t *arena_cells(const arena_t *a);
arena_t *arena_from_cells(int w, int h, const uint8_t *cells, ph_msg *msg);

/* arena_count returns how many cells are of the given kind. */
long arena_count(const arena_t *a, arena_cell kind);

#endif
