"""`Reference`: what the controller tracks at one instant, and the orientation error; the SO(3)
helpers hat, so3_exp and so3_log are ccik.so3's (hat, exp, log), under the names the control
modules use.

Frames: everything is in the robot's base frame. Units: m, m/s, rad/s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..ik.targets import ROTATION_TOL, nearest_rotation
from ..so3 import exp as so3_exp, hat, log as so3_log  # noqa: F401 (the control modules' names)


def _vec(name: str, value, shape: tuple) -> np.ndarray:
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an array of numbers with shape {shape}") from None
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {a.tolist()}")
    return a


@dataclass(frozen=True, eq=False)
class Reference:
    """Desired tip position [m] (base frame), optionally orientation (3×3 rotation), with
    optional feed-forward velocity [m/s] and angular velocity ω [rad/s] (Ṙ = [ω]×R, base frame).

    A reference without orientation is a position reference (the controller's task is 3-D).
    The orientation must be a rotation to within ROTATION_TOL = 0.05 (max |RᵀR − I|, det > 0, the
    tolerance solve_ik uses); it is replaced by its nearest rotation (re-orthonormalised).
    """

    position: np.ndarray
    orientation: np.ndarray | None = None
    velocity: np.ndarray | None = None
    angular_velocity: np.ndarray | None = None

    def __post_init__(self):
        object.__setattr__(self, "position", _vec("reference position", self.position, (3,)))
        v = np.zeros(3) if self.velocity is None else _vec("reference velocity", self.velocity, (3,))
        object.__setattr__(self, "velocity", v)
        if self.orientation is None:
            if self.angular_velocity is not None:
                raise ValueError("reference angular_velocity needs an orientation")
            return
        R = _vec("reference orientation", self.orientation, (3, 3))
        dev = float(np.abs(R.T @ R - np.eye(3)).max())
        if dev > ROTATION_TOL or np.linalg.det(R) <= 0:
            raise ValueError(f"reference orientation must be a rotation matrix (RᵀR = I within {ROTATION_TOL:g}, "
                             f"det R = +1); got max |RᵀR − I| = {dev:.3g}, det {np.linalg.det(R):.3g}")
        if dev > 1e-12:
            # as solve_ik: poses from a truncated model (Godage's series) are slightly off SO(3)
            R = nearest_rotation(R)
        object.__setattr__(self, "orientation", R)
        w = np.zeros(3) if self.angular_velocity is None else _vec(
            "reference angular_velocity", self.angular_velocity, (3,))
        object.__setattr__(self, "angular_velocity", w)

    @property
    def is_pose(self) -> bool:
        return self.orientation is not None


def as_reference(reference) -> Reference:
    """Accept a Reference, a position (3,), or a pose (4, 4) homogeneous transform."""
    if isinstance(reference, Reference):
        return reference
    a = np.asarray(reference, dtype=float) if not hasattr(reference, "position") else None
    if a is not None and a.shape == (3,):
        return Reference(a)
    if a is not None and a.shape == (4, 4):
        if not np.all(np.isfinite(a)):
            raise ValueError("reference pose must be finite")
        if np.abs(a[3] - [0.0, 0.0, 0.0, 1.0]).max() > 1e-9:
            raise ValueError(f"reference pose's last row must be (0, 0, 0, 1), got {a[3].tolist()}")
        return Reference(a[:3, 3], a[:3, :3])
    if a is None:  # duck-typed target objects (e.g. ccik.ik targets) with position / orientation
        return Reference(reference.position, getattr(reference, "orientation", None))
    raise ValueError(f"reference must be a ccik.control.Reference, a position (3,) or a pose (4, 4); got shape {a.shape}")


def orientation_error(R_ref, R) -> np.ndarray:
    """e_o = log(R_ref Rᵀ)^∨ [rad], base frame: the rotation that takes R to R_ref
    (exp([e_o]×) R = R_ref). Matches the Jacobian's ω rows (Ṙ = [ω]×R)."""
    return so3_log(R_ref @ R.T)
