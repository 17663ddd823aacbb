/* frame.h - 8-bit pictures of the state: the flux (trail) field and the occupancy.
 *
 * A frame is a crop of the lattice, optionally downsampled by an integer factor (each
 * output pixel is the mean of a factor x factor block; partial blocks at the right and
 * bottom edges average the cells they have). Row 0 is lattice row y0 of the crop.
 *
 * Flux scaling: pixel = round(255 * min(1, value / scale)). With a fixed scale the
 * caller gives `scale`; with automatic scaling it is the largest block value in the
 * crop (1 when the crop is all zero). The scale used is reported, so a receiver can map
 * pixels back to trail values: value ~= pixel * scale / 255.
 * Occupancy: pixel = round(255 * occupied fraction of the block); walls count as empty.
 * Walls: pixel = round(255 * wall fraction of the block), for clients that draw the arena.
 */
#ifndef FRAME_H
#define FRAME_H

#include "ph_err.h"
#include "sim.h"

#include <stddef.h>
#include <stdint.h>

typedef enum { FRAME_FLUX = 0, FRAME_OCCUPANCY = 1, FRAME_WALLS = 2 } frame_kind;

typedef struct {
    frame_kind kind;
    int x0, y0, w, h; /* crop in cells; w = h = 0 means the whole lattice */
    int downsample;   /* block size, 1..64. Default 1. */
    bool auto_scale;  /* flux: scale by the crop's maximum. Default true. */
    double scale;     /* flux with fixed scaling: the value shown as 255. */
} frame_spec;

typedef struct {
    int x0, y0, w, h; /* the crop actually used */
    int out_w, out_h; /* output size in pixels */
    double scale;     /* flux: the scale applied (value shown as 255) */
} frame_info;

/* frame_default_spec: a flux frame of the whole lattice, automatic scale. */
frame_spec frame_default_spec(void);

/* frame_size validates spec against the view and reports the output size in *info.
 * PH_ERANGE when the crop leaves the lattice or has no area, the factor is outside
 * 1..64, or a fixed scale is not finite and positive. */
ph_err frame_size(const sim_view *v, const frame_spec *spec, frame_info *info, ph_msg *msg);

/* frame_render writes the frame into out (out_w * out_h bytes, row-major); cap is the
 * size of out, PH_ELIMIT when it is too small. */
ph_err frame_render(const sim_view *v, const frame_spec *spec, uint8_t *out, size_t cap,
                    frame_info *info, ph_msg *msg);

#endif
