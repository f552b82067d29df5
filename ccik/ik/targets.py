"""IK targets: what the tip should reach, in the robot's base frame (SI: m, rad).

Three kinds, each a small frozen dataclass:

- `PositionTarget(p)`: tip position p (3,) [m]; 3 task rows.
- `PoseTarget(T)`: tip pose T (4, 4) [m]; 6 task rows (position, then w·log(R·R_targetᵀ)).
- `PointingTarget(p, z)`: position plus the direction z (3,) of the tip frame's z axis
  (the backbone tangent); 6 rows of rank 5: (position, w·(z_tip − z)).

`orientation_weight` w [m/rad] trades orientation against position error. It only matters when
the target is unreachable (reachable targets are met exactly either way) and for the path the
solver takes; None means the robot's total rest length (one radian ≈ one arm length of travel).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

KIND_POSITION, KIND_POSE, KIND_POINTING = 0, 1, 2
ORTHONORMAL_TOL = 1e-9


def finite_vector(name: str, x, n: int) -> np.ndarray:
    """x as a float array of shape (n,); ValueError naming `name` (and the first bad entry)."""
    try:
        a = np.array(x, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an array of {n} numbers") from None
    if a.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {a.shape}")
    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        raise ValueError(f"{name} must be finite: {name}[{bad[0]}] = {a[bad[0]]}")
    return a


def _weight(w) -> float | None:
    if w is None:
        return None
    if isinstance(w, bool):
        raise ValueError(f"orientation_weight must be a positive number [m/rad], got {w!r}")
    try:
        w = float(w)
    except (TypeError, ValueError):
        raise ValueError(f"orientation_weight must be a positive number [m/rad], got {w!r}") from None
    if not (np.isfinite(w) and w > 0):
        raise ValueError(f"orientation_weight must be positive and finite [m/rad], got {w}")
    return w


@dataclass(frozen=True)
class PositionTarget:
    """Tip position p [m], base frame."""

    position: np.ndarray
    kind: int = field(default=KIND_POSITION, init=False, repr=False)
    orientation_weight: None = field(default=None, init=False, repr=False)

    def __post_init__(self):
        object.__setattr__(self, "position", finite_vector("target position", self.position, 3))


@dataclass(frozen=True)
class PoseTarget:
    """Tip pose T (4, 4) [m], base frame. The rotation must be orthonormal (‖RᵀR − I‖ ≤ 1e-9,
    det +1) and the last row (0, 0, 0, 1)."""

    pose: np.ndarray
    orientation_weight: float | None = None
    kind: int = field(default=KIND_POSE, init=False, repr=False)

    def __post_init__(self):
        try:
            T = np.array(self.pose, dtype=float)
        except (TypeError, ValueError):
            raise ValueError("target pose must be a 4x4 array of numbers") from None
        if T.shape != (4, 4):
            raise ValueError(f"target pose must have shape (4, 4), got {T.shape}")
        if not np.all(np.isfinite(T)):
            raise ValueError("target pose must be finite")
        if np.max(np.abs(T[3] - [0, 0, 0, 1])) > ORTHONORMAL_TOL:
            raise ValueError(f"target pose: last row must be (0, 0, 0, 1), got {T[3]}")
        R = T[:3, :3]
        dev = np.max(np.abs(R.T @ R - np.eye(3)))
        if dev > ORTHONORMAL_TOL or np.linalg.det(R) < 0:
            raise ValueError(
                f"target pose: rotation is not orthonormal with det +1 (max |RᵀR − I| = {dev:.2e}, "
                f"det = {np.linalg.det(R):.6f})"
            )
        object.__setattr__(self, "pose", T)
        object.__setattr__(self, "orientation_weight", _weight(self.orientation_weight))

    @property
    def position(self) -> np.ndarray:
        return self.pose[:3, 3]

    @property
    def rotation(self) -> np.ndarray:
        return self.pose[:3, :3]


@dataclass(frozen=True)
class PointingTarget:
    """Tip position p [m] and pointing direction z (unit after normalisation) of the tip frame's
    z axis, base frame: a 5-DoF task (rotation about z is free)."""

    position: np.ndarray
    direction: np.ndarray
    orientation_weight: float | None = None
    kind: int = field(default=KIND_POINTING, init=False, repr=False)

    def __post_init__(self):
        object.__setattr__(self, "position", finite_vector("target position", self.position, 3))
        z = finite_vector("target direction", self.direction, 3)
        norm = np.linalg.norm(z)
        if not norm > 1e-12:
            raise ValueError("target direction must be a non-zero vector")
        object.__setattr__(self, "direction", z / norm)
        object.__setattr__(self, "orientation_weight", _weight(self.orientation_weight))


Target = PositionTarget | PoseTarget | PointingTarget


def as_target(target, orientation_weight=None) -> Target:
    """A target from an array ((3,) position, (4, 4) pose) or a target object. A weight given
    here overrides the target's own."""
    if isinstance(target, PositionTarget):
        if orientation_weight is not None:
            raise ValueError("orientation_weight does not apply to a position target")
        return target
    if isinstance(target, (PoseTarget, PointingTarget)):
        if orientation_weight is None:
            return target
        if isinstance(target, PoseTarget):
            return PoseTarget(target.pose, orientation_weight)
        return PointingTarget(target.position, target.direction, orientation_weight)
    try:
        a = np.asarray(target, dtype=float)
    except (TypeError, ValueError):
        raise ValueError("target must be a position (3,), a pose (4, 4) or a ccik target object") from None
    if a.shape == (3,):
        if orientation_weight is not None:
            raise ValueError("orientation_weight does not apply to a position target")
        return PositionTarget(a)
    if a.shape == (4, 4):
        return PoseTarget(a, orientation_weight)
    raise ValueError(f"target must be a position (3,) or a pose (4, 4), got shape {a.shape}")
