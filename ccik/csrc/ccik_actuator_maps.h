/*
 * ccik_actuator_maps.h -- the actuator maps of ccik.actuators in C, for the compiled controller
 * step: lengths -> pressures at q+, and the pressure-rate box at q (ccik.control.limits.
 * PressureRateLimit), in the same floating-point operations as the Python (same results).
 *
 * Per actuator j: deg[j] = 0 no map; -1 affine, p = p_ref + (l - L0) / coef[0] (coef[0] the
 * gain [m/Pa]); K >= 1 a polynomial l - L0 = sum_k coef[k-1] (p - p_ref)^k, strictly increasing
 * on [p_lo, p_hi] and continued linearly beyond (limits._extension).
 */
#ifndef CCIK_ACTUATOR_MAPS_H
#define CCIK_ACTUATOR_MAPS_H

#include "ccik_real.h"

#define CCIK_MAP_MAX 10 /* ccik.actuators.MAX_COEFFICIENTS */

typedef struct {
    int n;
    const int *deg;                     /* n */
    const ccik_real *coef;              /* n x CCIK_MAP_MAX */
    const ccik_real *p_ref, *L0;        /* n each [Pa], [m] */
    const ccik_real *p_lo, *p_hi;       /* pressure limits [Pa] */
    const ccik_real *p_step;            /* pdot_max dt [Pa] (inf: none) */
    const ccik_real *rate_lo0, *rate_hi0; /* the static rate box [m] (the other rate limits) */
} ccik_actuator_maps;

/* robot.pressures_from_lengths(l, allow_outside_limits=True) for actuator j [Pa] */
ccik_real ccik_map_pressure(const ccik_actuator_maps *m, int j, ccik_real l);

/* The rate box on dq at q [m]: the static one intersected with the pressure-rate box. */
void ccik_map_rate_box(const ccik_actuator_maps *m, const ccik_real *q, ccik_real *rate_lo, ccik_real *rate_hi);

#endif /* CCIK_ACTUATOR_MAPS_H */
