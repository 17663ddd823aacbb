/* frame.c - block-averaged, scaled 8-bit renderings of the trail and the occupancy. */
#include "frame.h"

#include <math.h>
#include <stdlib.h>

frame_spec frame_default_spec(void)
{
    frame_spec s = {FRAME_FLUX, 0, 0, 0, 0, 1, true, 1.0};
    return s;
}

ph_err frame_size(const sim_view *v, const frame_spec *spec, frame_info *info, ph_msg *msg)
{
    int x0 = spec->x0, y0 = spec->y0, w = spec->w, h = spec->h;
    if (w == 0 && h == 0)
        x0 = 0, y0 = 0, w = v->w, h = v->h;
    if (x0 < 0 || y0 < 0 || w <= 0 || h <= 0 || x0 > v->w - w || y0 > v->h - h)
        return ph_fail(msg, PH_ERANGE, "crop %dx%d at (%d, %d) must lie inside the %dx%d lattice",
                       w, h, x0, y0, v->w, v->h);
    if (spec->downsample < 1 || spec->downsample > 64)
        return ph_fail(msg, PH_ERANGE, "downsample must be in [1, 64], got %d", spec->downsample);
    if (spec->kind == FRAME_FLUX && !spec->auto_scale &&
        (!isfinite(spec->scale) || spec->scale <= 0))
        return ph_fail(msg, PH_ERANGE, "a fixed flux scale must be finite and > 0, got %g",
                       spec->scale);
    if (spec->kind != FRAME_FLUX && spec->kind != FRAME_OCCUPANCY && spec->kind != FRAME_WALLS)
        return ph_fail(msg, PH_EINVAL, "unknown frame kind %d", (int)spec->kind);
    int f = spec->downsample;
    info->x0 = x0, info->y0 = y0, info->w = w, info->h = h;
    info->out_w = (w + f - 1) / f, info->out_h = (h + f - 1) / f;
    info->scale = spec->auto_scale ? 0 : spec->scale;
    return PH_OK;
}

static double cell_value(const sim_view *v, frame_kind kind, size_t i)
{
    if (kind == FRAME_FLUX)
        return v->trail[i];
    return v->cell[i] == (kind == FRAME_WALLS ? SIM_WALL : SIM_OCCUPIED) ? 1.0 : 0.0;
}

/* block_mean averages output pixel (ox, oy) of the crop. */
static double block_mean(const sim_view *v, const frame_info *in, frame_kind kind, int f, int ox,
                         int oy)
{
    int bx = in->x0 + ox * f, by = in->y0 + oy * f;
    int ex = bx + f > in->x0 + in->w ? in->x0 + in->w : bx + f;
    int ey = by + f > in->y0 + in->h ? in->y0 + in->h : by + f;
    double sum = 0;
    for (int y = by; y < ey; y++)
        for (int x = bx; x < ex; x++)
            sum += cell_value(v, kind, sim_view_index(v, x, y));
    return sum / ((double)(ex - bx) * (ey - by));
}

ph_err frame_render(const sim_view *v, const frame_spec *spec, uint8_t *out, size_t cap,
                    frame_info *info, ph_msg *msg)
{
    ph_err e = frame_size(v, spec, info, msg);
    if (e)
        return e;
    size_t n = (size_t)info->out_w * info->out_h;
    if (cap < n)
        return ph_fail(msg, PH_ELIMIT, "frame needs %zu bytes, buffer has %zu", n, cap);
    int f = spec->downsample;
    /* Block means go through out-of-band doubles only for auto scaling, which needs the
     * maximum before any pixel can be written. */
    double *vals = malloc(n * sizeof *vals);
    if (!vals)
        return ph_fail(msg, PH_ENOMEM, "no memory for a %zu-pixel frame", n);
    double mx = 0;
    for (int oy = 0; oy < info->out_h; oy++)
        for (int ox = 0; ox < info->out_w; ox++) {
            double m = block_mean(v, info, spec->kind, f, ox, oy);
            vals[(size_t)oy * info->out_w + ox] = m;
            mx = m > mx ? m : mx;
        }
    double scale = spec->kind != FRAME_FLUX       ? 1.0
                   : spec->auto_scale            ? (mx > 0 ? mx : 1.0)
                                                 : spec->scale;
    for (size_t i = 0; i < n; i++) {
        double p = 255.0 * vals[i] / scale;
        out[i] = (uint8_t)(p >= 255.0 ? 255 : (p <= 0 ? 0 : lround(p)));
    }
    info->scale = scale;
    free(vals);
    return PH_OK;
}
