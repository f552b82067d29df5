"""Rotations SO(3) (numpy): hat, vee, exp and log; `log_casadi` for CasADi expressions. Rotation
vectors are in the frame the matrices act in; angles in radians. csrc/ccik_so3.h (the IK's and
the generated controller's C) mirrors `log_angle` line by line."""

from __future__ import annotations

import math

import numpy as np

NEAR_PI = 1e-3  # below this sin θ (with cos θ < 0) the rotation vector is taken from the symmetric part of R


def hat(w) -> np.ndarray:
    """Skew matrix [w]× with [w]× v = w × v."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def vee(W) -> np.ndarray:
    """w (3,) of a skew matrix W = [w]× (the antisymmetric part of W when W is not skew)."""
    W = np.asarray(W, dtype=float)
    return 0.5 * np.array([W[2, 1] - W[1, 2], W[0, 2] - W[2, 0], W[1, 0] - W[0, 1]])


def exp(w) -> np.ndarray:
    """Rotation exp([w]×) (Rodrigues)."""
    w = np.asarray(w, dtype=float)
    th = math.sqrt(float(w @ w))
    K = hat(w)
    if th < 1e-8:
        return np.eye(3) + K + 0.5 * K @ K
    return np.eye(3) + (math.sin(th) / th) * K + ((1 - math.cos(th)) / th**2) * K @ K


def log_angle(R) -> tuple[np.ndarray, float]:
    """Rotation vector φ (3,) with exp([φ]×) = R, and its angle θ = |φ| ∈ [0, π]; accurate near 0
    and near π."""
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    v = 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])  # sin θ · axis
    s = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    theta = math.atan2(s, c)
    if c < 0.0 and s < NEAR_PI:
        # θ near π: v = sin θ·a has lost its digits; a·aᵀ = (sym(R) − c·I)/(1 − c).
        B = 0.5 * (R + R.T) - c * np.eye(3)
        k = int(np.argmax(np.diag(B)))
        a = B[:, k] / math.sqrt(max(B[k, k] * (1.0 - c), 1e-300))
        if a @ v < 0.0:
            a = -a
        return theta * a, theta
    if s < 1e-8:
        factor = 1.0 + theta * theta / 6.0
    else:
        factor = theta / s
    return factor * v, theta


def log(R) -> np.ndarray:
    """Rotation vector φ (3,) with exp([φ]×) = R, |φ| ∈ [0, π]."""
    return log_angle(np.asarray(R, dtype=float))[0]


def log_casadi(R):
    """`log` of a CasADi (3, 3) rotation expression R: the same branches as log_angle, selected by
    if_else (both are evaluated; each is guarded so that the unselected one stays finite)."""
    import casadi as ca

    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    v = 0.5 * ca.vertcat(R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1])
    s = ca.sqrt(ca.sumsqr(v))
    theta = ca.atan2(s, c)
    regular = ca.if_else(s < 1e-8, 1.0 + theta * theta / 6.0, theta / ca.fmax(s, 1e-300)) * v
    B = 0.5 * (R + R.T) - c * ca.SX.eye(3)
    d0, d1, d2 = B[0, 0], B[1, 1], B[2, 2]
    cols = [B[:, k] / ca.sqrt(ca.fmax(B[k, k] * (1.0 - c), 1e-300)) for k in range(3)]
    a = ca.if_else(ca.logic_and(d0 >= d1, d0 >= d2), cols[0], ca.if_else(d1 >= d2, cols[1], cols[2]))
    a = ca.if_else(ca.dot(a, v) < 0.0, -a, a)
    return ca.if_else(ca.logic_and(c < 0.0, s < NEAR_PI), theta * a, regular)
