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

from ..inputs import positive_number, real_array

KIND_POSITION, KIND_POSE, KIND_POINTING = 0, 1, 2
GODAGE_SIZED = 1.0  # max |RᵀR − I| up to which a truncated series (Godage, low order) may explain it
ORTHONORMAL_TOL = 1e-9  # max |RᵀR − I| taken as a rotation as it is (rounding)
# max |RᵀR − I| accepted and re-orthonormalised (nearest rotation, polar factor). Truncated
# models return slightly non-orthonormal rotations: Godage's order-8 series (the default is 9)
# reaches 2.1e-2 on octarm at the corners of its limits (order 12: 4e-5, order 4: 0.9).
ROTATION_TOL = 0.05


def finite_vector(name: str, x, n: int) -> np.ndarray:
    """x as a float array of shape (n,); ValueError naming `name` (and the first bad entry)."""
    a = np.array(real_array(x, name), dtype=float)  # numbers only: no strings, bools or None
    if a.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {a.shape}")
    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        raise ValueError(f"{name} must be finite: {name}[{bad[0]}] = {a[bad[0]]}")
    return a


def check_orientation_weight(w) -> float | None:
    return None if w is None else positive_number("orientation_weight", w, unit="m/rad")


@dataclass(frozen=True)
class PositionTarget:
    """Tip position p [m], base frame."""

    position: np.ndarray
    kind: int = field(default=KIND_POSITION, init=False, repr=False)
    orientation_weight: None = field(default=None, init=False, repr=False)

    def __post_init__(self):
        object.__setattr__(self, "position", finite_vector("target position", self.position, 3))


def nearest_rotation(R) -> np.ndarray:
    """The rotation nearest to R (3, 3) in the Frobenius norm: the orthogonal polar factor U·Vᵀ
    of R = U·S·Vᵀ. ValueError if det R ≤ 0 (a reflection, or rank-deficient)."""
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        raise ValueError("nearest_rotation needs a finite (3, 3) matrix")
    if not np.linalg.det(R) > 0:
        raise ValueError(f"nearest_rotation: det R = {np.linalg.det(R):.3g} is not positive")
    U, _, Vt = np.linalg.svd(R)
    return U @ Vt


@dataclass(frozen=True)
class PoseTarget:
    """Tip pose T (4, 4) [m], base frame, last row (0, 0, 0, 1).

    The rotation R must be a rotation to within ROTATION_TOL = 0.05 (max |RᵀR − I|, det > 0).
    Beyond rounding (1e-9) it is replaced by its nearest rotation, and `rotation_deviation`
    records how far it was (solve_ik says so in its status): poses from a truncated model such
    as Godage's series are off by up to 2e-2 at large bends. Farther is an error."""

    pose: np.ndarray
    orientation_weight: float | None = None
    kind: int = field(default=KIND_POSE, init=False, repr=False)
    rotation_deviation: float = field(default=0.0, init=False, repr=False)  # max |RᵀR − I| as given

    def __post_init__(self):
        T = np.array(real_array(self.pose, "target pose"), dtype=float)
        if T.shape != (4, 4):
            raise ValueError(f"target pose must have shape (4, 4), got {T.shape}")
        if not np.all(np.isfinite(T)):
            raise ValueError("target pose must be finite")
        if np.max(np.abs(T[3] - [0, 0, 0, 1])) > ORTHONORMAL_TOL:
            raise ValueError(f"target pose: last row must be (0, 0, 0, 1), got {T[3]}")
        R = T[:3, :3]
        dev = float(np.max(np.abs(R.T @ R - np.eye(3))))
        det = float(np.linalg.det(R))
        if dev > ROTATION_TOL or not det > 0:
            what = f"max |RᵀR − I| = {dev:.2e}, det = {det:.6f}"
            if not det > 0 and dev <= ROTATION_TOL:
                raise ValueError(f"target pose: det = {det:.6f}: a reflection, not a rotation ({what}); "
                                 "a right-handed rotation has det = +1")
            hint = ""
            if det > 0 and dev <= GODAGE_SIZED:
                hint = (". If the pose came from a truncated model (Godage's series at a low order), raise its "
                        "order (make_model(robot, 'godage', order=12)) or pass ccik.ik.nearest_rotation(R) yourself")
            raise ValueError(
                f"target pose: rotation is not a rotation ({what}; accepted up to {ROTATION_TOL:g} with det > 0 "
                f"and then re-orthonormalised){hint}"
            )
        T = T.copy()
        T[3] = (0.0, 0.0, 0.0, 1.0)
        if dev > ORTHONORMAL_TOL:
            T[:3, :3] = nearest_rotation(R)
        object.__setattr__(self, "pose", T)
        object.__setattr__(self, "rotation_deviation", dev)
        object.__setattr__(self, "orientation_weight", check_orientation_weight(self.orientation_weight))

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
        object.__setattr__(self, "orientation_weight", check_orientation_weight(self.orientation_weight))


Target = PositionTarget | PoseTarget | PointingTarget


def unit_pointing(position: np.ndarray, direction: np.ndarray, orientation_weight=None) -> PointingTarget:
    """A PointingTarget whose `direction` is already unit (one that a PointingTarget normalised):
    kept as it is, since normalising it again can move it by an ulp."""
    out = PointingTarget(position, direction, orientation_weight)
    object.__setattr__(out, "direction", np.array(direction, dtype=float))
    return out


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
            out = PoseTarget(target.pose, orientation_weight)
            object.__setattr__(out, "rotation_deviation", target.rotation_deviation)
            return out
        return unit_pointing(target.position, target.direction, orientation_weight)
    try:
        a = real_array(target, "target")
    except ValueError as exc:
        raise ValueError(f"{exc}: give a position (3,), a pose (4, 4) or a ccik target object") from None
    if a.shape == (3,):
        if orientation_weight is not None:
            raise ValueError("orientation_weight does not apply to a position target")
        return PositionTarget(a)
    if a.shape == (4, 4):
        return PoseTarget(a, orientation_weight)
    raise ValueError(f"target must be a position (3,) or a pose (4, 4), got shape {a.shape}")
