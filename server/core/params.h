/* params.h - the model parameters of MODEL.md, described by one table.
 *
 * The table gives every parameter's name, type, bounds, default, unit and meaning; the
 * simulation, the config loader and the command protocol all validate through it, so a
 * bound is written once.
 */
#ifndef PARAMS_H
#define PARAMS_H

#include "ph_err.h"

#include <stdbool.h>

typedef struct {
    double SA;        /* sensor angle, degrees. Default 90. */
    double RA;        /* rotation angle, degrees. Default 45. */
    double SO;        /* sensor offset, cells. Default 15. */
    double SS;        /* step size, cells. Default 1. */
    double depT;      /* trail deposited per successful move. Default 5. */
    double damping;   /* diffusion damping. Default 0.07 (the paper's). */
    double pID;       /* oscillatory mode: P(reset internal position). Default 0.05. */
    double pCD;       /* P(random direction change). Default 0. */
    bool oscillatory; /* motor mode. Default false. */
    bool turn_random; /* both sides stronger: turn randomly, not to the larger. Default false. */
    bool periodic;    /* periodic instead of fixed (wall-like) boundaries. Default false. */
    double attract_value;   /* default projection of a new attractant. Default 10. */
    double attract_covered; /* default projection while covered. Default 2.5. */
} params_t;

typedef enum { PARAM_REAL, PARAM_BOOL } param_type;

typedef struct {
    const char *name;
    param_type type;
    double min, max; /* closed bounds for PARAM_REAL */
    bool min_open;   /* the lower bound itself is excluded */
    double def;
    const char *unit;
    const char *help;
} param_info;

/* params_default returns the defaults of MODEL.md. */
params_t params_default(void);

/* params_count returns the number of parameters; params_info(i) describes the i-th. */
int params_count(void);
const param_info *params_info(int i);

/* params_find returns the description of the parameter called name (case-sensitive), or
 * NULL when there is none. */
const param_info *params_find(const char *name);

/* params_get reads the parameter called name into *value (booleans as 0 or 1).
 * Fails with PH_EUNKNOWN for an unknown name. */
ph_err params_get(const params_t *p, const char *name, double *value, ph_msg *msg);

/* params_set validates value for the parameter called name and stores it in *p.
 * On failure (PH_EUNKNOWN, PH_ERANGE for out of range, NaN or infinity; PH_ETYPE for a
 * non-0/1 boolean) *p is unchanged and msg names the parameter and the allowed range. */
ph_err params_set(params_t *p, const char *name, double value, ph_msg *msg);

/* params_validate checks every field of p; on failure msg names the first bad one. */
ph_err params_validate(const params_t *p, ph_msg *msg);

#endif
