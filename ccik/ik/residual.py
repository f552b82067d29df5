"""Task residuals and their exact Jacobians (numpy; mirrored line by line in csrc/ccik_ik.c;
the rotation log is ccik.so3's).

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

from ..so3 import hat as skew
from ..so3 import log_angle as log_so3
from .targets import KIND_POINTING, KIND_POSE, KIND_POSITION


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
