"""Task residuals and their exact Jacobians (numpy; mirrored line by line in csrc/ccik_ik.c).

Given the tip pose T and the model Jacobian J (rows 0–2 ∂p/∂q, rows 3–5 ω with Ṙ = [ω]×R,
base frame), each target kind defines a weighted residual r(q) and ∂r/∂q:

- position: r = p − p*, ∂r/∂q = J_p.
- pose: r = (p − p*, w·φ) with φ = log(R·R*ᵀ) (rotation vector, base frame);
  ∂φ/∂q = J_l⁻¹(φ)·J_ω, the inverse left Jacobian of SO(3), because R·R*ᵀ is perturbed on the
  left by ω. So the Jacobian is exact, not the common approximation ∂φ/∂q ≈ J_ω.
- pointing: r = (p − p*, w·(z − z*)) with z the tip frame's z axis; ∂z/∂q = −[z]×·J_ω.
"""

from __future__ import annotations

import math

import numpy as np

from .targets import KIND_POINTING, KIND_POSE, KIND_POSITION

NEAR_PI = 1e-3  # below this sin θ the rotation vector is taken from the symmetric part of R


def skew(v) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def log_so3(Re: np.ndarray) -> tuple[np.ndarray, float]:
    """Rotation vector φ (3,) and angle θ = |φ| ∈ [0, π] of a rotation matrix."""
    c = 0.5 * (Re[0, 0] + Re[1, 1] + Re[2, 2] - 1.0)
    v = 0.5 * np.array([Re[2, 1] - Re[1, 2], Re[0, 2] - Re[2, 0], Re[1, 0] - Re[0, 1]])
    s = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    theta = math.atan2(s, c)
    if c < 0.0 and s < NEAR_PI:
        # θ near π: v = sin θ·a has lost its digits; a·aᵀ = (sym(Re) − c·I)/(1 − c).
        B = 0.5 * (Re + Re.T) - c * np.eye(3)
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


def inv_left_jacobian(phi: np.ndarray, theta: float) -> np.ndarray:
    """J_l⁻¹(φ) = I − ½[φ]× + α[φ]×², α = 1/θ² − (1 + cos θ)/(2θ sin θ)."""
    if theta < 1e-4:
        alpha = 1.0 / 12.0 + theta * theta / 720.0
    else:
        alpha = 1.0 / (theta * theta) - (1.0 + math.cos(theta)) / (2.0 * theta * max(math.sin(theta), 1e-6))
    P = skew(phi)
    return np.eye(3) - 0.5 * P + alpha * (P @ P)


def angle_between(a: np.ndarray, b: np.ndarray) -> float:
    """Angle [rad] between two unit vectors, accurate near 0 and π."""
    return math.atan2(float(np.linalg.norm(np.cross(a, b))), float(a @ b))


def residual(kind: int, target_p, target_R, target_z, w: float, T: np.ndarray, J: np.ndarray, jacobian=True):
    """(r, ∂r/∂q or None, position error [m], orientation error [rad] or nan)."""
    p = T[:3, 3]
    ep = p - target_p
    pos_err = math.hypot(*ep)  # no overflow for huge targets
    if kind == KIND_POSITION:
        return ep, (J[:3] if jacobian else None), pos_err, math.nan
    R = T[:3, :3]
    if kind == KIND_POSE:
        phi, theta = log_so3(R @ target_R.T)
        r = np.concatenate([ep, w * phi])
        Jr = None
        if jacobian:
            Jr = np.vstack([J[:3], w * (inv_left_jacobian(phi, theta) @ J[3:])])
        return r, Jr, pos_err, theta
    if kind == KIND_POINTING:
        z = R[:, 2]
        r = np.concatenate([ep, w * (z - target_z)])
        Jr = None
        if jacobian:
            Jr = np.vstack([J[:3], -w * (skew(z) @ J[3:])])
        return r, Jr, pos_err, angle_between(z, target_z)
    raise ValueError(f"unknown target kind {kind}")
