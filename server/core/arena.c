/* arena.c - wall/free/start layout, from a size or from an image. */
#include "arena.h"
#include "hash.h"

#include <stdlib.h>
#include <string.h>

struct arena {
    int w, h;
    uint8_t *cell; /* w * h arena_cell values */
};

static arena_t *arena_alloc(int w, int h, ph_msg *msg)
{
    if (w < 8 || h < 8 || w > ARENA_MAX_SIDE || h > ARENA_MAX_SIDE) {
        ph_fail(msg, PH_ERANGE, "arena size %dx%d: each side must be 8..%d", w, h, ARENA_MAX_SIDE);
        return NULL;
    }
    arena_t *a = calloc(1, sizeof *a);
    if (a)
        a->cell = calloc((size_t)w * h, 1);
    if (!a || !a->cell) {
        arena_destroy(a);
        ph_fail(msg, PH_ENOMEM, "no memory for a %dx%d arena", w, h);
        return NULL;
    }
    a->w = w, a->h = h;
    return a;
}

arena_t *arena_box(int w, int h, ph_msg *msg)
{
    return arena_alloc(w, h, msg);
}

static arena_cell grey_kind(uint8_t g)
{
    if (g < 64)
        return ARENA_WALL;
    if (g < 192)
        return ARENA_START;
    return ARENA_FREE;
}

arena_t *arena_from_image(const image_t *img, ph_msg *msg)
{
    arena_t *a = arena_alloc(img->w, img->h, msg);
    if (!a)
        return NULL;
    for (size_t i = 0; i < (size_t)img->w * img->h; i++)
        a->cell[i] = (uint8_t)grey_kind(img->px[i]);
    return a;
}

arena_t *arena_load(const char *path, ph_msg *msg)
{
    image_t img = {0, 0, NULL};
    if (image_load(path, &img, msg) != PH_OK)
        return NULL;
    arena_t *a = arena_from_image(&img, msg);
    image_free(&img);
    return a;
}

arena_t *arena_copy(const arena_t *a)
{
    arena_t *c = arena_alloc(a->w, a->h, NULL);
    if (c)
        memcpy(c->cell, a->cell, (size_t)a->w * a->h);
    return c;
}

void arena_destroy(arena_t *a)
{
    if (!a)
        return;
    free(a->cell);
    free(a);
}

int arena_width(const arena_t *a)
{
    return a->w;
}

int arena_height(const arena_t *a)
{
    return a->h;
}

arena_cell arena_at(const arena_t *a, int x, int y)
{
    if (x < 0 || y < 0 || x >= a->w || y >= a->h)
        return ARENA_WALL;
    return (arena_cell)a->cell[(size_t)y * a->w + x];
}

void arena_set(arena_t *a, int x, int y, arena_cell kind)
{
    if (x >= 0 && y >= 0 && x < a->w && y < a->h)
        a->cell[(size_t)y * a->w + x] = (uint8_t)kind;
}

long arena_count(const arena_t *a, arena_cell kind)
{
    long n = 0;
    for (size_t i = 0; i < (size_t)a->w * a->h; i++)
        n += a->cell[i] == kind;
    return n;
}

const uint8_t *arena_cells(const arena_t *a)
{
    return a->cell;
}

arena_t *arena_from_cells(int w, int h, const uint8_t *cells, ph_msg *msg)
{
    arena_t *a = arena_alloc(w, h, msg);
    if (!a)
        return NULL;
    for (size_t i = 0; i < (size_t)w * h; i++) {
        if (cells[i] > ARENA_START) {
            ph_fail(msg, PH_EFORMAT, "arena cell (%zu, %zu) is %u, not 0 (free), 1 (wall) or "
                    "2 (start)", i % (size_t)w, i / (size_t)w, cells[i]);
            arena_destroy(a);
            return NULL;
        }
        a->cell[i] = cells[i];
    }
    return a;
}

uint64_t arena_digest(const arena_t *a)
{
    uint64_t h = hash_u64(hash_u64(HASH_INIT, (uint64_t)arena_width(a)), (uint64_t)arena_height(a));
    return hash_bytes(h, arena_cells(a), (size_t)arena_width(a) * (size_t)arena_height(a));
}
