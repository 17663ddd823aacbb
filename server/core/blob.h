/* blob.h - reading the collective: connected blobs, their descriptors, and their
 * identities over time (split and fusion lineage).
 *
 * Definition. A blob is a connected component (8-neighbourhood) of the occupancy after a
 * morphological closing with a square of radius `close_radius` (default 2): occupied
 * cells are dilated by the radius, then the dilation is eroded by it. The closing fills
 * the vacancy domains and gaps narrower than 2 * radius + 1 cells inside a blob, and
 * keeps apart collectives separated by a wider gap (5 cells or more by default). A
 * component with fewer than `min_particles` particles (default 20) is stray: its
 * particles are counted, not listed; so are those of the components beyond the
 * BLOB_MAX_LISTED largest, which bounds every reply and message that lists the blobs.
 *
 * Identity. Each analysis is matched with the previous one by where the particles of a
 * new blob stood in the previous blob map. A new blob takes the id of the previous blob
 * most of its particles stood on (ties: the larger previous blob); when several new
 * blobs claim one id (a split), the one with most particles keeps it and the others get
 * new ids whose parent is it; previous blobs merged into a blob that kept another id are
 * recorded as absorbed (a fusion).
 *
 * Measures. Count, centroid, mean flux and velocity come from the particles; area,
 * bounding box and the shape measures (second moments: orientation, eccentricity, axes,
 * circularity) from the cells of the closed component, so vacancy domains do not bias
 * the shape. Blob analysis treats the lattice as bounded even when the model runs with
 * periodic boundaries: a blob straddling a periodic edge is reported as two.
 */
#ifndef BLOB_H
#define BLOB_H

#include "ph_err.h"
#include "sim.h"
#include "snap.h"

#include <stdint.h>

#define BLOB_MAX_ABSORBED 8
/* Blobs listed at most, the largest (ties: the first found); smaller ones count as strays. */
#define BLOB_MAX_LISTED 256
/* The largest blob id: BLOBS carries ids as int32 (msgs/blob_t.lcm), and receivers refuse
 * one below 1 as forged. Past it, ids start again at 1, passing over those in use. */
#define BLOB_ID_MAX 2147483647u

typedef struct {
    uint32_t id;
    uint32_t parent;     /* id this blob split from; 0 if it never split off */
    uint32_t count;      /* particles */
    uint32_t area;       /* cells of the closed component */
    double cx, cy;       /* centroid of its particles, cells */
    int x0, y0, x1, y1;  /* bounding box of the closed component, inclusive */
    double orientation;  /* major axis angle, degrees in (-90, 90], from +x */
    double eccentricity; /* sqrt(1 - minor/major) of the second moments, 0 = round */
    double major, minor; /* standard deviations along the axes, cells */
    double circularity;  /* area / (2 pi (var_major + var_minor)): 1 for a filled disc,
                            lower for elongated or ragged shapes */
    double mean_flux;    /* mean trail over the cells of its particles */
    double vx, vy;       /* centroid velocity over the recent past, cells/step */
    uint64_t born;       /* step of the analysis in which its id appeared */
    uint32_t absorbed[BLOB_MAX_ABSORBED]; /* ids absorbed by fusion, most recent first */
    uint32_t nabsorbed;                   /* entries of absorbed[] in use */
    uint64_t lineage_step;                /* step of its last split or fusion; 0 = none */
} blob_desc;

typedef struct {
    int close_radius;         /* closing radius, cells. Default 2. */
    uint32_t min_particles;   /* smallest listed blob. Default 20. */
    uint32_t velocity_window; /* steps over which velocity is measured. Default 50. */
} blob_options;

typedef struct blob_tracker blob_tracker;

blob_options blob_default_options(void);

/* blob_tracker_create makes a tracker for a w x h lattice; NULL with msg on bad options
 * (radius 0..8, min_particles >= 1, window 1..100000) or no memory. */
blob_tracker *blob_tracker_create(int w, int h, const blob_options *o, ph_msg *msg);
void blob_tracker_destroy(blob_tracker *t);

/* blob_tracker_reset forgets all identities (ids restart at 1). */
void blob_tracker_reset(blob_tracker *t);

/* blob_analyze labels the collective in v, matches it with the previous analysis, and
 * makes the descriptors available through blob_count/blob_at (sorted by id). PH_EINVAL
 * for a view of another size, PH_ENOMEM: then the tracker is as before the call, and the
 * same analysis can be made again. */
ph_err blob_analyze(blob_tracker *t, const sim_view *v);

uint32_t blob_count(const blob_tracker *t);
const blob_desc *blob_at(const blob_tracker *t, uint32_t i);
const blob_desc *blob_find(const blob_tracker *t, uint32_t id);

/* blob_strays returns the particles outside listed blobs at the last analysis. */
uint32_t blob_strays(const blob_tracker *t);

/* blob_step returns the step of the last analysis. */
uint64_t blob_step(const blob_tracker *t);

/* blob_tracker_save appends the tracker's section (BLOB) to b: its options, the ids of
 * the last analysis cell by cell, the descriptors with their lineage and velocity
 * history, and the next id, which together decide every later id. blob_tracker_load
 * makes a tracker of such a section for a w x h lattice into *out: PH_EFORMAT with msg
 * naming what is wrong, or PH_ENOMEM, and *out NULL on refusal. */
void blob_tracker_save(const blob_tracker *t, snap_buf *b);
ph_err blob_tracker_load(const snap_file *f, int w, int h, blob_tracker **out, ph_msg *msg);

#endif
