/*
 * ccik_actuator_maps.c -- see ccik_actuator_maps.h. Horner as numpy's polyval, the safeguarded
 * Newton inverse of PolynomialActuator.pressure.
 */
#include <math.h>

#include "ccik_actuator_maps.h"

static ccik_real map_ext(const ccik_real *c, int K, ccik_real x)
{
    ccik_real acc = c[K - 1];
    int k;
    for (k = K - 2; k >= 0; --k) acc = c[k] + acc * x;
    return 0.0 + acc * x;
}

static ccik_real map_slope(const ccik_real *c, int K, ccik_real x)
{
    ccik_real acc = (ccik_real)K * c[K - 1];
    int k;
    for (k = K - 2; k >= 0; --k) acc = (ccik_real)(k + 1) * c[k] + acc * x;
    return acc;
}

/* PolynomialActuator.pressure: the inverse on [lo, hi], extrapolated linearly beyond; a decreasing
 * (contracting) map is solved as the increasing -f. */
static ccik_real map_inverse(const ccik_real *c, int K, ccik_real p0, ccik_real lo, ccik_real hi, ccik_real t)
{
    ccik_real e_lo = map_ext(c, K, lo - p0), e_hi = map_ext(c, K, hi - p0), a = lo, b = hi, p, f, p_new;
    ccik_real sign = e_hi > e_lo ? 1.0 : -1.0;
    int it;
    if (sign * t <= sign * e_lo) return lo + (t - e_lo) / map_slope(c, K, lo - p0);
    if (sign * t >= sign * e_hi) return hi + (t - e_hi) / map_slope(c, K, hi - p0);
    p = lo + (hi - lo) * (t - e_lo) / (e_hi - e_lo);
    for (it = 0; it < 100; ++it) {
        ccik_real ap, mm;
        f = map_ext(c, K, p - p0) - t;
        if (sign * f > 0) b = p; else a = p;
        p_new = p - f / map_slope(c, K, p - p0);
        if (!(a < p_new && p_new < b)) p_new = 0.5 * (a + b);
        ap = fabs(p);
        mm = ap > 1.0 ? ap : 1.0;
        if (fabs(p_new - p) <= 1e-15 * mm || b - a <= 1e-15 * mm) { p = p_new; break; }
        p = p_new;
    }
    return p;
}

/* limits._extension: the map continued linearly beyond the pressure limits */
static ccik_real map_ext_cont(const ccik_real *c, int K, ccik_real p0, ccik_real lo, ccik_real hi, ccik_real p)
{
    ccik_real inside = p < lo ? lo : (p > hi ? hi : p);
    ccik_real e = map_ext(c, K, inside - p0);
    ccik_real a = p < lo ? (p - lo) * map_slope(c, K, lo - p0) : 0.0;
    ccik_real b = p > hi ? (p - hi) * map_slope(c, K, hi - p0) : 0.0;
    return e + a + b;
}

ccik_real ccik_map_pressure(const ccik_actuator_maps *m, int j, ccik_real l)
{
    const ccik_real *c = m->coef + CCIK_MAP_MAX * j, x = l - m->L0[j];
    if (m->deg[j] == 0) return 0;
    if (m->deg[j] < 0) return m->p_ref[j] + x / c[0];
    return map_inverse(c, m->deg[j], m->p_ref[j], m->p_lo[j], m->p_hi[j], x);
}

void ccik_map_rate_box(const ccik_actuator_maps *m, const ccik_real *q, ccik_real *rate_lo, ccik_real *rate_hi)
{
    int j;
    for (j = 0; j < m->n; ++j) {
        ccik_real lo = -HUGE_VAL, hi = HUGE_VAL, step = m->p_step[j];
        int K = m->deg[j];
        const ccik_real *c = m->coef + CCIK_MAP_MAX * j;
        if (K != 0 && step - step == 0) {
            if (K < 0) {
                ccik_real g = fabs(c[0]);
                lo = -g * step;
                hi = g * step;
            } else { /* a decreasing map: p + step gives the lower length, p - step the upper */
                ccik_real e = q[j] - m->L0[j], p = ccik_map_pressure(m, j, q[j]);
                ccik_real down = map_ext_cont(c, K, m->p_ref[j], m->p_lo[j], m->p_hi[j], p - step) - e;
                ccik_real up = map_ext_cont(c, K, m->p_ref[j], m->p_lo[j], m->p_hi[j], p + step) - e;
                lo = down < up ? down : up;
                lo = lo < 0.0 ? lo : 0.0;
                hi = down > up ? down : up;
                hi = hi > 0.0 ? hi : 0.0;
            }
        }
        rate_lo[j] = m->rate_lo0[j] > lo ? m->rate_lo0[j] : lo;
        rate_hi[j] = m->rate_hi0[j] < hi ? m->rate_hi0[j] : hi;
    }
}
