"""Waypoint trajectories: tip positions (and optionally orientations) at given times, interpolated.

Positions: a clamped cubic spline per coordinate through every waypoint, with zero velocity at
the first and last waypoint. It is C² (position, velocity and acceleration continuous) and is the
unique such piecewise cubic; between waypoints it is the cubic Hermite polynomial with the
knot velocities m_i that solve, for the interior knots i = 1..N−2 (h_i = t_{i+1} − t_i),
    m_{i−1}/h_{i−1} + 2(1/h_{i−1} + 1/h_i) m_i + m_{i+1}/h_i
        = 3((p_i − p_{i−1})/h_{i−1}² + (p_{i+1} − p_i)/h_i²),   m_0 = m_{N−1} = 0.
Orientations: on each interval [t_i, t_{i+1}], R(t) = R_i exp([s(u) φ_i]×) with φ_i = log(R_iᵀ R_{i+1})
(the shorter rotation; |φ_i| ≤ π − 0.001 rad is required), u = (t − t_i)/h_i and s(u) = 10u³ − 15u⁴ + 6u⁵ (quintic
smoothstep): the orientation passes through every waypoint with zero angular velocity and
acceleration there, so ω(t) = s'(u)/h_i · R_i φ_i [rad/s, base frame] is continuous.

Units: SI (s, m, rad); `ccik.control.trajectory` converts a file's declared units first.
"""

from __future__ import annotations

import math

import numpy as np

from .reference import Reference, so3_exp, so3_log


def clamped_spline_slopes(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Knot velocities m (N, d) of the clamped (zero end velocity) C² cubic spline through
    y (N, d) at strictly increasing times t (N,) [units of y per s]."""
    n = len(t)
    m = np.zeros_like(y)
    if n <= 2:
        return m
    h = np.diff(t)
    inv = 1.0 / h
    # tridiagonal system for m_1..m_{n-2} (Thomas algorithm: diagonally dominant, no pivoting)
    lower, upper = inv[:-1].copy(), inv[1:].copy()
    diag = 2.0 * (inv[:-1] + inv[1:])
    d = np.diff(y, axis=0) * (inv**2)[:, None]
    rhs = 3.0 * (d[:-1] + d[1:])
    k = n - 2
    c, r = np.empty(k), np.empty_like(rhs)
    c[0], r[0] = upper[0] / diag[0], rhs[0] / diag[0]
    for i in range(1, k):
        den = diag[i] - lower[i] * c[i - 1]
        c[i] = upper[i] / den
        r[i] = (rhs[i] - lower[i] * r[i - 1]) / den
    m[k] = r[k - 1]
    for i in range(k - 2, -1, -1):
        m[i + 1] = r[i] - c[i] * m[i + 2]
    return m


class WaypointPath:
    """The interpolant of waypoints (module docstring): `reference(t)` for t ∈ [t_0, t_{N−1}]
    (clamped outside). times (N,) [s] strictly increasing, positions (N, 3) [m], rotations
    (N, 3, 3) or None."""

    def __init__(self, times: np.ndarray, positions: np.ndarray, rotations: np.ndarray | None = None):
        self.times = np.asarray(times, dtype=float)
        self.positions = np.asarray(positions, dtype=float)
        self.slopes = clamped_spline_slopes(self.times, self.positions)
        self.rotations = None if rotations is None else np.asarray(rotations, dtype=float)
        if self.rotations is not None:
            self.steps = np.array([so3_log(a.T @ b) for a, b in zip(self.rotations[:-1], self.rotations[1:])])

    def _segment(self, t: float) -> tuple[int, float, float]:
        ts = self.times
        t = min(max(t, ts[0]), ts[-1])
        i = min(int(np.searchsorted(ts, t, side="right")) - 1, len(ts) - 2)
        h = ts[i + 1] - ts[i]
        return i, (t - ts[i]) / h, h

    def position_velocity(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Position [m] and velocity [m/s] at time t [s]."""
        i, u, h = self._segment(t)
        p0, p1, m0, m1 = self.positions[i], self.positions[i + 1], self.slopes[i], self.slopes[i + 1]
        u2, u3 = u * u, u * u * u
        pos = (2 * u3 - 3 * u2 + 1) * p0 + (u3 - 2 * u2 + u) * h * m0 + (3 * u2 - 2 * u3) * p1 + (u3 - u2) * h * m1
        vel = ((6 * u2 - 6 * u) * (p0 - p1)) / h + (3 * u2 - 4 * u + 1) * m0 + (3 * u2 - 2 * u) * m1
        return pos, vel

    def reference(self, t: float) -> Reference:
        pos, vel = self.position_velocity(t)
        if self.rotations is None:
            return Reference(pos, velocity=vel)
        i, u, h = self._segment(t)
        s = u**3 * (10 - 15 * u + 6 * u * u)
        ds = 30 * u * u * (1 - u) ** 2 / h
        phi = self.steps[i]
        R = self.rotations[i] @ so3_exp(s * phi)
        return Reference(pos, R, vel, ds * (self.rotations[i] @ phi))


def check_waypoints(where: str, times, positions, rotations=None, rotation_field: str = "rotation_vectors"):
    """Validated (times (N,), positions (N, 3), rotations (N, 3, 3) or None), or ValueError naming
    the field. `rotations` may be rotation vectors (N, 3) [rad] or unit quaternions (N, 4)
    (w, x, y, z; normalised here), as `rotation_field` says ("rotation_vectors" or "quaternions")."""
    t = _array(where, "times", times, 1)
    if t.size < 2:
        raise ValueError(f"{where}: times needs at least 2 waypoints, got {t.size}")
    if t[0] != 0.0:
        raise ValueError(f"{where}: times must start at 0 s, got times[0] = {t[0]:g}")
    steps = np.diff(t)
    if not np.all(steps > 0):
        k = int(np.flatnonzero(~(steps > 0))[0]) + 1
        raise ValueError(f"{where}: times must be strictly increasing, got times[{k}] = {t[k]:g} after {t[k - 1]:g}")
    p = _array(where, "positions", positions, 2)
    if p.shape != (t.size, 3):
        raise ValueError(f"{where}: positions must be {t.size} rows of 3 numbers (one per time), got shape {p.shape}")
    if rotations is None:
        return t, p, None
    width = 4 if rotation_field == "quaternions" else 3
    r = _array(where, rotation_field, rotations, 2)
    if r.shape != (t.size, width):
        raise ValueError(f"{where}: {rotation_field} must be {t.size} rows of {width} numbers (one per time), "
                         f"got shape {r.shape}")
    if width == 4:
        norms = np.linalg.norm(r, axis=1)
        if not np.all(norms > 1e-9):
            k = int(np.flatnonzero(~(norms > 1e-9))[0])
            raise ValueError(f"{where}: quaternions[{k}] is zero: not a rotation")
        Rs = np.array([_quaternion_matrix(q / nq) for q, nq in zip(r, norms)])
    else:
        Rs = np.array([so3_exp(w) for w in r])
    for k in range(t.size - 1):
        angle = float(np.linalg.norm(so3_log(Rs[k].T @ Rs[k + 1])))
        if angle > math.pi - 1e-3:  # a half turn: which way is ill-defined
            raise ValueError(f"{where}: {rotation_field}[{k}] to [{k + 1}] turn by {math.degrees(angle):.1f}°: "
                             f"consecutive orientations must differ by less than 180° (add a waypoint between)")
    return t, p, Rs


def _quaternion_matrix(q) -> np.ndarray:
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def _array(where: str, name: str, value, ndim: int) -> np.ndarray:
    if isinstance(value, (str, bytes, dict)) or value is None:
        raise ValueError(f"{where}: {name} must be {'a list' if ndim == 1 else 'a list of lists'} of numbers, "
                         f"got {type(value).__name__}")
    try:
        a = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{where}: {name} must be {'a list' if ndim == 1 else 'rows'} of numbers of equal "
                         f"length, got {_short(value)}") from None
    if _has_bool(value):
        raise ValueError(f"{where}: {name} must hold numbers, got a boolean")
    if a.ndim != ndim:
        raise ValueError(f"{where}: {name} must be {'a list' if ndim == 1 else 'a list of rows'} of numbers, "
                         f"got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        idx = tuple(int(v) for v in np.argwhere(~np.isfinite(a))[0])
        raise ValueError(f"{where}: {name}[{']['.join(map(str, idx))}] must be finite, got {a[idx]}")
    return a


def _has_bool(v) -> bool:
    if isinstance(v, bool):
        return True
    return isinstance(v, (list, tuple)) and any(_has_bool(x) for x in v)


def _short(value) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."
