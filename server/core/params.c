/* params.c - the parameter table and the one place that validates parameters. */
#include "params.h"

#include <math.h>
#include <stddef.h>
#include <string.h>

typedef struct {
    param_info info;
    size_t offset;
} param_row;

#define REAL(field, lo, hi, open, d, unit, help)                                                   \
    {                                                                                              \
        {#field, PARAM_REAL, lo, hi, open, d, unit, help}, offsetof(params_t, field)               \
    }
#define BOOL(field, d, help)                                                                       \
    {                                                                                              \
        {#field, PARAM_BOOL, 0, 1, false, d, "bool", help}, offsetof(params_t, field)              \
    }

/* Bounds: SS is at most 1 so that a move never jumps over a cell (and so over a wall);
 * SO at most 32 (the grids' border is that wide, and the caches want it narrow) is
 * twice the paper's 15. */
static const param_row rows[] = {
    REAL(SA, 0, 180, false, 90, "deg", "sensor angle"),
    REAL(RA, 0, 180, false, 45, "deg", "rotation angle"),
    REAL(SO, 1, 32, false, 15, "cells", "sensor offset"),
    REAL(SS, 0, 1, true, 1, "cells", "step size"),
    REAL(depT, 0, 1e6, false, 5, "trail", "deposit per successful move"),
    REAL(damping, 0, 1, false, 0.07, "1", "diffusion damping"),
    REAL(pID, 0, 1, false, 0.05, "1",
         "oscillatory: probability of resetting the internal position"),
    REAL(pCD, 0, 1, false, 0, "1", "probability of a random direction change"),
    BOOL(oscillatory, 0, "oscillatory (flux-resistant) motor mode"),
    BOOL(turn_random, 0, "both side sensors stronger: turn randomly instead of to the larger"),
    BOOL(periodic, 0, "periodic boundaries instead of fixed ones"),
    REAL(attract_value, 0, 1e6, false, 10, "trail/step", "default projection of a new attractant"),
    REAL(attract_covered, 0, 1e6, false, 2.5, "trail/step",
         "default projection of an attractant while covered"),
};

#define NROWS ((int)(sizeof rows / sizeof rows[0]))

static const param_row *find_row(const char *name)
{
    if (!name)
        return NULL;
    for (int i = 0; i < NROWS; i++)
        if (strcmp(rows[i].info.name, name) == 0)
            return &rows[i];
    return NULL;
}

static double read_field(const params_t *p, const param_row *r)
{
    const char *base = (const char *)p + r->offset;
    if (r->info.type == PARAM_BOOL)
        return *(const bool *)base ? 1.0 : 0.0;
    return *(const double *)base;
}

static void write_field(params_t *p, const param_row *r, double v)
{
    char *base = (char *)p + r->offset;
    if (r->info.type == PARAM_BOOL)
        *(bool *)base = v != 0.0;
    else
        *(double *)base = v;
}

static ph_err check_value(const param_row *r, double v, ph_msg *msg)
{
    const param_info *in = &r->info;
    if (in->type == PARAM_BOOL) {
        if (v != 0.0 && v != 1.0)
            return ph_fail(msg, PH_ETYPE, "parameter %s is a boolean (true/false or 0/1)",
                           in->name);
        return PH_OK;
    }
    bool low_ok = in->min_open ? v > in->min : v >= in->min;
    if (!isfinite(v) || !low_ok || v > in->max)
        return ph_fail(msg, PH_ERANGE, "parameter %s must be in %c%g, %g] (%s), got %g", in->name,
                       in->min_open ? '(' : '[', in->min, in->max, in->unit, v);
    return PH_OK;
}

params_t params_default(void)
{
    params_t p;
    memset(&p, 0, sizeof p);
    for (int i = 0; i < NROWS; i++)
        write_field(&p, &rows[i], rows[i].info.def);
    return p;
}

int params_count(void)
{
    return NROWS;
}

const param_info *params_info(int i)
{
    return (i >= 0 && i < NROWS) ? &rows[i].info : NULL;
}

const param_info *params_find(const char *name)
{
    const param_row *r = find_row(name);
    return r ? &r->info : NULL;
}

ph_err params_get(const params_t *p, const char *name, double *value, ph_msg *msg)
{
    const param_row *r = find_row(name);
    if (!r)
        return ph_fail(msg, PH_EUNKNOWN, "unknown parameter '%s'", name ? name : "(null)");
    *value = read_field(p, r);
    return PH_OK;
}

ph_err params_set(params_t *p, const char *name, double value, ph_msg *msg)
{
    const param_row *r = find_row(name);
    if (!r)
        return ph_fail(msg, PH_EUNKNOWN, "unknown parameter '%s'", name ? name : "(null)");
    ph_err e = check_value(r, value, msg);
    if (e == PH_OK)
        write_field(p, r, value);
    return e;
}

ph_err params_validate(const params_t *p, ph_msg *msg)
{
    for (int i = 0; i < NROWS; i++) {
        ph_err e = check_value(&rows[i], read_field(p, &rows[i]), msg);
        if (e != PH_OK)
            return e;
    }
    return PH_OK;
}
