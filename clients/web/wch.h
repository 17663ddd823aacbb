/* wch.h - the channels physarum-web offers a Foxglove client, and the JSON of each.
 *
 * One table names every channel: its topic, its schema name and its JSON schema. The
 * daemon's own types (blobs, stimuli, status, events) are described by field tables
 * that give both the schema and the encoding, so the two cannot disagree. Flux frames
 * (and the arena's walls) go out as foxglove.RawImage mono8; blobs and stimuli also as
 * foxglove.ImageAnnotations over that image, so a stock Foxglove Image panel shows them.
 *
 * foxglove.RawImage has no metadata field: the frame's scale (the trail value shown as
 * 255), its crop, downsample and simulation step travel in an extra "metadata" array of
 * {key, value} strings (the shape of foxglove.KeyValuePair, as in SceneEntity), which
 * Foxglove ignores and physarum-web's page reads. JSON schemas allow extra properties.
 */
#ifndef WCH_H
#define WCH_H

#include "physarum_blobs_t.h"
#include "physarum_event_t.h"
#include "physarum_flux_frame_t.h"
#include "physarum_status_t.h"
#include "physarum_stimuli_t.h"

#include <stddef.h>

typedef enum {
    WCH_FLUX,        /* /physarum/flux, foxglove.RawImage */
    WCH_WALLS,       /* /physarum/walls, foxglove.RawImage (255 = wall) */
    WCH_ANNOTATIONS, /* /physarum/annotations, foxglove.ImageAnnotations */
    WCH_BLOBS,       /* /physarum/blobs, physarum.blobs_t */
    WCH_STIMULI,     /* /physarum/stimuli, physarum.stimuli_t */
    WCH_STATUS,      /* /physarum/status, physarum.status_t */
    WCH_EVENTS,      /* /physarum/events, physarum.event_t */
    WCH_BRIDGE,      /* /physarum/bridge, physarum.bridge: the bridge's own health */
    WCH_N
} wch_id;

/* The Foxglove channel id of channel c is c + 1 (ids are never 0). */
#define WCH_FOX_ID(c) ((unsigned)(c) + 1)

const char *wch_topic(wch_id c);
const char *wch_schema_name(wch_id c);

/* wch_advertise is the JSON text of the advertise message for every channel (caller
 * frees); NULL when out of memory. */
char *wch_advertise(void);

/* Where a frame lies on the lattice: image pixel (px, py) covers the cells
 * [x0 + px*ds, x0 + (px+1)*ds) x [y0 + py*ds, ...). Annotations are drawn in it. */
typedef struct {
    int x0, y0, crop_w, crop_h; /* the crop, cells */
    int ds, width, height;      /* the downsample; the image, pixels */
} wch_geom;

wch_geom wch_geom_of(const physarum_flux_frame_t *f);

/* Each wch_*_json returns the message's JSON text (caller frees, length in *len), NULL
 * when out of memory. frame_id names the image (a Foxglove panel matches annotations to
 * it). */
char *wch_image_json(const physarum_flux_frame_t *f, const char *frame_id, size_t *len);
char *wch_blobs_json(const physarum_blobs_t *b, size_t *len);
char *wch_stimuli_json(const physarum_stimuli_t *s, size_t *len);
char *wch_status_json(const physarum_status_t *s, size_t *len);
char *wch_event_json(const physarum_event_t *e, size_t *len);

/* wch_annotations_json draws blobs (an ellipse outline, the centroid and the id) and
 * stimuli (lights filled translucent, attractants as circles) over the image g; either
 * may be NULL. utime stamps it. */
char *wch_annotations_json(const wch_geom *g, const physarum_blobs_t *b,
                           const physarum_stimuli_t *s, int64_t utime, size_t *len);

#endif
