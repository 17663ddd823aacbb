/* stim.h - the stimuli: attractants (nutrient sources that project into the trail) and
 * light regions (that weaken what sensors read inside them).
 *
 * A stim_store belongs to one simulation and knows its lattice. It validates every
 * stimulus it is given, owns copies of them, and hands out ids that are never reused
 * within a run (ids are shared by both kinds and start at 1).
 */
#ifndef STIM_H
#define STIM_H

#include "ph_err.h"
#include "shape.h"
#include "snap.h"

#include <stdbool.h>
#include <stdint.h>

/* An owner name with its NUL: the daemon's names reach 2 + 2 * 255 bytes (the hex of the
 * longest ZeroMQ identity). */
#define STIM_OWNER_MAX 520
/* The largest stimulus id: STIMULI carries ids as int32 (msgs/stimulus_t.lcm). Past it
 * ids start again at 1, passing over the ids in use (stim_add). */
#define STIM_ID_MAX 2147483647u

typedef enum { STIM_ATTRACT = 0, STIM_LIGHT = 1 } stim_kind;

typedef struct {
    uint32_t id; /* assigned by the store; ignored on add */
    stim_kind kind;
    shape_t shape;              /* attractants: point or disc; lights: rect, disc or polygon */
    double value;               /* attractant: trail added per cell per step while uncovered */
    double covered;             /* attractant: trail added per cell per step while covered */
    double capacity;            /* attractant: amount that can be consumed; 0 = inexhaustible */
    double remaining;           /* attractant: capacity left (set by the store on add) */
    double weight;              /* light: factor in (0, 1) applied to samples taken inside */
    uint64_t expires;           /* lifetime in steps from placement; 0 = never expires */
    uint64_t placed;            /* step of placement (set by the store) */
    bool is_covered;            /* attractant: a particle stood on it at the last projection */
    char owner[STIM_OWNER_MAX]; /* free text: who placed it (the daemon's client name) */
} stim_t;

typedef struct stim_store stim_store;

/* stim_create makes an empty store for a w x h lattice whose grids use row stride
 * `stride` and a border of `border` cells (cell (x, y) is at index
 * (y + border) * stride + x + border). */
stim_store *stim_create(int w, int h, int stride, int border);
void stim_destroy(stim_store *s);

/* stim_validate checks a stimulus description against the lattice; msg names the field. */
ph_err stim_validate(const stim_store *s, const stim_t *st, ph_msg *msg);

/* stim_add validates st and stores a copy placed at `step`; *id receives its id: the next
 * after the last issued, up to STIM_ID_MAX and then from 1 again, that no stimulus holds.
 * Fails with PH_ELIMIT when `max` (0 = unlimited) stimuli are already active. */
ph_err stim_add(stim_store *s, const stim_t *st, uint64_t step, uint32_t max, uint32_t *id,
                ph_msg *msg);

/* The stimuli's cost per step (projecting each attractant) and per light change (painting
 * each light) grows with the cells they cover: stim_area_of counts those of st (inside the
 * lattice); stim_area is the total of the active ones, overlaps counted, and
 * stim_area_owned that of one owner's. stim_set_max_area bounds the total (0 = no bound):
 * stim_add and stim_update then fail with PH_ELIMIT past it, and it fails, changing
 * nothing, if the stimuli already cover more. */
uint32_t stim_area_of(const stim_store *s, const stim_t *st);
uint64_t stim_area(const stim_store *s);
uint64_t stim_area_owned(const stim_store *s, const char *owner);
ph_err stim_set_max_area(stim_store *s, uint64_t cells, ph_msg *msg);

/* stim_update replaces the description of stimulus id (a move or change), keeping its
 * id, kind, placement step and consumption so far. PH_ENOTFOUND for an unknown id. */
ph_err stim_update(stim_store *s, uint32_t id, const stim_t *st, ph_msg *msg);

/* stim_remove deletes stimulus id; PH_ENOTFOUND when there is none. */
ph_err stim_remove(stim_store *s, uint32_t id, ph_msg *msg);

/* stim_clear removes every stimulus (owner NULL) or those of one owner; returns how
 * many went. */
uint32_t stim_clear(stim_store *s, const char *owner);

/* stim_count / stim_at enumerate the active stimuli in id order; stim_find by id. */
uint32_t stim_count(const stim_store *s);
const stim_t *stim_at(const stim_store *s, uint32_t i);
const stim_t *stim_find(const stim_store *s, uint32_t id);

/* stim_version increases whenever the set of stimuli or any of them changes (also by
 * expiry or exhaustion), so observers can republish or rebuild only on change. */
uint64_t stim_version(const stim_store *s);
/* stim_light_version increases only when the lights change. */
uint64_t stim_light_version(const stim_store *s);

/* stim_expire removes stimuli whose lifetime ends before `step`. */
void stim_expire(stim_store *s, uint64_t step);

/* stim_project adds every attractant to the trail (free cells only; `cell` holds
 * the values of cell.h: 0 free, 1 occupied, 2 wall), consuming capacity while
 * covered and removing exhausted sources. */
void stim_project(stim_store *s, const uint8_t *cell, float *trail);

/* stim_build_light writes the light weight of every cell into `light` (1 where no light
 * shines, border included; the product of the weights where several overlap); returns whether any
 * light is active. */
bool stim_build_light(const stim_store *s, float *light);

/* stim_set_base makes ids start at base + 1 (base <= STIM_ID_MAX), so that ids of
 * different runs need not meet; the hash sees ids relative to the base. Only on a store
 * that has never issued an id; false otherwise. */
bool stim_set_base(stim_store *s, uint32_t base);

/* stim_wrapped: whether the ids have passed STIM_ID_MAX and started again at 1 (so any id
 * may have been issued). */
bool stim_wrapped(const stim_store *s);
/* stim_base and stim_next_id: the base, and the id the next stimulus will get. */
uint32_t stim_base(const stim_store *s);
uint32_t stim_next_id(const stim_store *s);

/* stim_save writes the store's complete state (the id sequence, every stimulus with
 * its consumption and cover) into the open section of b; stim_load reads it into an
 * empty store, refusing (PH_EFORMAT, naming the stimulus) what stim_add would refuse,
 * ids out of order or outside the sequence, a consumption or a placement no live store
 * holds (one placed after `step`, the model's), and a section of other than count
 * stimuli (before it builds any). */
void stim_save(const stim_store *s, snap_buf *b);
ph_err stim_load(stim_store *s, snap_reader *r, uint32_t count, uint64_t step, ph_msg *msg);

/* stim_hash_into mixes the store's complete state into a running hash. */
uint64_t stim_hash_into(const stim_store *s, uint64_t h);

#endif
