/*
 * ccik_so3.h -- the SO(3) log of ccik/so3.py (log_angle) in C, float or double: the one C
 * counterpart, included by the IK (ccik_ik.c) and the generated controller (ccik_rr.c).
 * Static inline, so that each translation unit holds its own copy of the same text.
 */
#ifndef CCIK_SO3_LOG_H
#define CCIK_SO3_LOG_H

#include <math.h>

#include "ccik_real.h"

/* below this sin(theta), with cos(theta) < 0, the axis comes from the symmetric part of R (so3.NEAR_PI) */
#define CCIK_SO3_NEAR_PI ((ccik_real)1e-3)

static inline ccik_real ccik_so3sqrt(ccik_real x)
{
    return sizeof(ccik_real) == sizeof(float) ? (ccik_real)sqrtf((float)x) : (ccik_real)sqrt((double)x);
}

static inline ccik_real ccik_so3atan2(ccik_real y, ccik_real x)
{
    return sizeof(ccik_real) == sizeof(float) ? (ccik_real)atan2f((float)y, (float)x)
                                              : (ccik_real)atan2((double)y, (double)x);
}

/* Rotation vector phi (3) with exp([phi]x) = R (row-major 3 x 3), and its angle in [0, pi]
 * (returned); accurate near 0 and near pi. */
static inline ccik_real ccik_so3_log(const ccik_real R[9], ccik_real phi[3])
{
    ccik_real c = (ccik_real)0.5 * (R[0] + R[4] + R[8] - (ccik_real)1.0);
    ccik_real v[3], s, theta, factor;
    int i;
    v[0] = (ccik_real)0.5 * (R[7] - R[5]);
    v[1] = (ccik_real)0.5 * (R[2] - R[6]);
    v[2] = (ccik_real)0.5 * (R[3] - R[1]);
    s = ccik_so3sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    theta = ccik_so3atan2(s, c);
    if (c < (ccik_real)0.0 && s < CCIK_SO3_NEAR_PI) {
        ccik_real B[9], a[3], d;
        int k = 0;
        for (i = 0; i < 9; ++i) B[i] = (ccik_real)0.5 * (R[i] + R[(i % 3) * 3 + i / 3]);
        B[0] -= c;
        B[4] -= c;
        B[8] -= c;
        if (B[4] > B[0]) k = 1;
        if (B[8] > B[k * 4]) k = 2;
        d = B[k * 4] * ((ccik_real)1.0 - c);
        d = ccik_so3sqrt(d > (ccik_real)1e-300 ? d : (ccik_real)1e-300);
        for (i = 0; i < 3; ++i) a[i] = B[i * 3 + k] / d;
        if (a[0] * v[0] + a[1] * v[1] + a[2] * v[2] < (ccik_real)0.0)
            for (i = 0; i < 3; ++i) a[i] = -a[i];
        for (i = 0; i < 3; ++i) phi[i] = theta * a[i];
        return theta;
    }
    factor = s < (ccik_real)1e-8 ? (ccik_real)1.0 + theta * theta / (ccik_real)6.0 : theta / s;
    for (i = 0; i < 3; ++i) phi[i] = factor * v[i];
    return theta;
}

#endif /* CCIK_SO3_LOG_H */
