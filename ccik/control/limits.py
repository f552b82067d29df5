"""Actuator limits as small composable objects that the controller turns into QP data.

Every limit constrains the next actuator lengths q⁺ = q + δq [m] in one of four ways:

- a *position box* on q⁺ (length bounds, pressure bounds through the actuator map);
- a *rate box* on δq (length-rate and pressure-rate limits over one control period dt);
- *equality rows* S q⁺ = b (the inextensible-section sum l1 + l2 + l3 = 3·L0);
- *general rows* c_lo ≤ C q⁺ ≤ c_hi (user constraints).

`LimitSet` combines them: one position box, one rate box (rate_bounds: the q-dependent ones
intersected at q), the equalities and the rows. The assembler (ccik.control.assemble) turns them
into each stage's box on δq, sum targets and row bounds, including the rule that moves a start
outside the limits back at the rate limits.

Pressure limits are *exact* length limits here: each actuator map p ↦ l is strictly increasing
(ccik.actuators), so p ∈ [p_min, p_max] ⇔ l ∈ [l(p_min), l(p_max)], and
|p(l⁺) − p(l)| ≤ ṗ_max·dt ⇔ l⁺ ∈ [l(p − ṗ_max·dt), l(p + ṗ_max·dt)]. For affine maps these are
linear constraints; for nonlinear maps this exact 1-D image replaces a
linearisation (same cost, no linearisation error, so the limits hold exactly).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..robot import ACTUATORS_PER_SECTION, Robot


def _as_matrix(name, value, n):
    a = np.array(value, dtype=float)
    if a.ndim == 1:
        a = a.reshape(1, -1)
    if a.ndim != 2 or a.shape[1] != n:
        raise ValueError(f"{name} must have shape (m, {n}), got {np.shape(value)}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite")
    return a


def _as_vector(name, value, n, allow_inf=False):
    a = np.array(value, dtype=float)
    if a.ndim == 0:
        a = np.full(n, float(a))
    if a.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {a.shape}")
    if np.any(np.isnan(a)) or (not allow_inf and not np.all(np.isfinite(a))):
        raise ValueError(f"{name} must be {'non-NaN' if allow_inf else 'finite'}, got {a.tolist()}")
    return a


class Limit:
    """Base class. Subclasses override the hooks they need; `static` boxes do not depend on q."""

    static = True

    def position_box(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """(lo, hi) on q⁺ [m], or None."""
        return None

    def rate_box(self, q: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray] | None:
        """(lo, hi) on δq [m] for one period dt [s], containing 0, or None."""
        return None

    def equalities(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(S, b) with S q⁺ = b, or None."""
        return None

    def rows(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(C, lo, hi) with lo ≤ C q⁺ ≤ hi, or None."""
        return None


@dataclass(frozen=True, eq=False)
class LengthBounds(Limit):
    """lower ≤ q⁺ ≤ upper [m] per actuator."""

    lower: np.ndarray
    upper: np.ndarray

    def __post_init__(self):
        lo, hi = np.array(self.lower, dtype=float), np.array(self.upper, dtype=float)
        if lo.shape != hi.shape or lo.ndim != 1 or np.any(np.isnan(lo)) or np.any(np.isnan(hi)):
            raise ValueError("length bounds: lower and upper must be 1-D, same shape, not NaN")
        if np.any(lo > hi):
            raise ValueError(f"length bounds need lower ≤ upper, got {lo.tolist()} and {hi.tolist()}")
        object.__setattr__(self, "lower", lo)
        object.__setattr__(self, "upper", hi)

    def position_box(self, q):
        return self.lower, self.upper


@dataclass(frozen=True, eq=False)
class PressureBounds(Limit):
    """Pressure limits of every actuator with a pressure model, as the exact length box between
    L0 + Δl(p_min) and L0 + Δl(p_max) (the map is strictly monotone: increasing, or decreasing
    for a contracting muscle)."""

    robot: Robot

    def position_box(self, q):
        n = self.robot.n_actuators
        lo, hi = np.full(n, -np.inf), np.full(n, np.inf)
        L0 = self.robot.rest_lengths
        for j, a in enumerate(self.robot.actuators):
            if a is not None:
                e = a.extension(np.array(a.pressure_limits))  # decreasing for a contracting muscle
                lo[j], hi[j] = L0[j] + min(e[0], e[1]), L0[j] + max(e[0], e[1])
        return lo, hi


@dataclass(frozen=True, eq=False)
class LengthRateLimit(Limit):
    """|δq| ≤ rate·dt, rate [m/s] per actuator (inf: unlimited)."""

    rate: np.ndarray

    def __post_init__(self):
        r = np.array(self.rate, dtype=float)
        if r.ndim != 1 or np.any(np.isnan(r)) or np.any(r <= 0):
            raise ValueError(f"length rate limits must be positive, got {r.tolist()}")
        object.__setattr__(self, "rate", r)

    def rate_box(self, q, dt):
        return -self.rate * dt, self.rate * dt


def _extension(actuator, p):
    """Δl(p) [m], continued linearly beyond the pressure limits (as actuator.pressure is)."""
    p = np.asarray(p, dtype=float)
    lo, hi = actuator.pressure_limits
    inside = np.clip(p, lo, hi)
    e = actuator.extension(inside)
    if actuator.is_affine:
        return actuator.extension(p)
    return e + np.where(p < lo, (p - lo) * actuator.slope(lo), 0.0) + np.where(p > hi, (p - hi) * actuator.slope(hi), 0.0)


@dataclass(frozen=True, eq=False)
class PressureRateLimit(Limit):
    """|p(q⁺) − p(q)| ≤ ṗ_max·dt [Pa] per actuator with a pressure model, as the exact length box
    [L0 + Δl(p − ṗ_max·dt), L0 + Δl(p + ṗ_max·dt)] − q. For affine maps that is ±gain·ṗ_max·dt."""

    robot: Robot

    def __post_init__(self):
        object.__setattr__(self, "static", all(a is None or a.is_affine for a in self.robot.actuators))

    def rate_box(self, q, dt):
        n = self.robot.n_actuators
        lo, hi = np.full(n, -np.inf), np.full(n, np.inf)
        L0 = self.robot.rest_lengths
        for j, a in enumerate(self.robot.actuators):  # each muscle its own map
            if a is None or not math.isfinite(a.pressure_rate_limit):
                continue
            step = a.pressure_rate_limit * dt
            if a.is_affine:
                lo[j], hi[j] = -abs(a.gain) * step, abs(a.gain) * step
                continue
            e = q[j] - L0[j]
            p = a.pressure(e)
            # A decreasing (contracting) map is the mirror of the increasing case: p + step gives
            # the lower length, p − step the upper one.
            down, up = float(_extension(a, p - step)) - e, float(_extension(a, p + step)) - e
            lo[j] = min(down, up, 0.0)
            hi[j] = max(down, up, 0.0)
        return lo, hi


@dataclass(frozen=True, eq=False)
class SumConstraint(Limit):
    """S q⁺ = b. Rows must have 0/1 entries on disjoint supports (one row per inextensible
    section), which lets the final projection enforce them exactly."""

    S: np.ndarray
    b: np.ndarray

    def __post_init__(self):
        S = np.array(self.S, dtype=float).reshape(len(np.atleast_1d(self.b)), -1)
        if not np.all((S == 0) | (S == 1)) or np.any(S.sum(axis=0) > 1):
            raise ValueError("SumConstraint rows must be 0/1 with disjoint supports; use LinearConstraint")
        object.__setattr__(self, "S", S)
        object.__setattr__(self, "b", np.array(self.b, dtype=float).reshape(-1))

    def equalities(self):
        return self.S, self.b


@dataclass(frozen=True, eq=False)
class LinearConstraint(Limit):
    """User rows lower ≤ C q⁺ ≤ upper (lower = upper for an equality; ±inf for one side).
    Imposed by the QP to the solver's tolerance (not by the exact final projection)."""

    C: np.ndarray
    lower: np.ndarray
    upper: np.ndarray

    def __post_init__(self):
        C = np.array(self.C, dtype=float)
        C = C.reshape(1, -1) if C.ndim == 1 else C
        if C.ndim != 2 or not np.all(np.isfinite(C)):
            raise ValueError("LinearConstraint C must be a finite (m, n) matrix")
        m = C.shape[0]
        lo, hi = _as_vector("LinearConstraint lower", self.lower, m, True), _as_vector("LinearConstraint upper", self.upper, m, True)
        if np.any(lo > hi):
            raise ValueError("LinearConstraint needs lower ≤ upper")
        object.__setattr__(self, "C", C)
        object.__setattr__(self, "lower", lo)
        object.__setattr__(self, "upper", hi)

    def rows(self):
        return self.C, self.lower, self.upper


def robot_limits(robot: Robot) -> list[Limit]:
    """The robot's own limits: length bounds, pressure bounds, length-rate and pressure-rate
    limits, and the sum constraint of each inextensible section."""
    out: list[Limit] = [LengthBounds(robot.length_limits[:, 0], robot.length_limits[:, 1])]
    maps = [a for a in robot.actuators if a is not None]
    contracting = [a for a in maps if float(a.extension(a.pressure_limits[1])) < float(a.extension(a.pressure_limits[0]))]
    rates = robot.length_rate_limits
    if contracting:
        # Contracting muscles (decreasing maps): the pressure box is exactly the robot's feasible
        # length box (sorted images), and for affine maps |δp| ≤ ṗ_max·dt ⇔ |δl| ≤ |gain|·ṗ_max·dt.
        b = robot.feasible_length_bounds
        out.append(LengthBounds(b[:, 0], b[:, 1]))
        rates = np.array([min(r, abs(a.gain) * a.pressure_rate_limit) if a is not None and a.is_affine else r
                          for r, a in zip(rates, robot.actuators)])
        if any(not a.is_affine and math.isfinite(a.pressure_rate_limit) for a in maps):
            # nonlinear maps: the exact per-step image of the pressure-rate limit (sign-general)
            out.append(PressureRateLimit(robot))
    elif robot.has_pressure.any():
        out += [PressureBounds(robot), PressureRateLimit(robot)]
    out.append(LengthRateLimit(rates))
    S, b = robot.sum_constraints()
    if S.shape[0] and robot.standard_layout:
        out.append(SumConstraint(S, b))
    elif S.shape[0]:
        # m > 3 actuators or routed tendons: the consistency rows (and inextensible arc lengths)
        # are general equality rows, not 0/1 sums on disjoint supports
        out.append(LinearConstraint(S, b, b))
    return out


@dataclass(eq=False)
class LimitSet:
    """All limits of one controller, compiled for dimension n and period dt [s].

    Static boxes are intersected once; dynamic ones (nonlinear pressure-rate) each step.
    """

    limits: list
    n: int
    dt: float
    pos_lo: np.ndarray = field(init=False)
    pos_hi: np.ndarray = field(init=False)
    rate_lo: np.ndarray = field(init=False)
    rate_hi: np.ndarray = field(init=False)

    def __post_init__(self):
        n = self.n
        self.limits = list(self.limits)
        for i, lim in enumerate(self.limits):
            if not isinstance(lim, Limit):
                raise ValueError(f"limits[{i}] must be a ccik.control.limits.Limit, got {type(lim).__name__}")
        self.pos_lo, self.pos_hi = np.full(n, -np.inf), np.full(n, np.inf)
        self.rate_lo, self.rate_hi = np.full(n, -np.inf), np.full(n, np.inf)
        q0 = np.ones(n)
        self.dynamic = [lim for lim in self.limits if not lim.static]
        for lim in self.limits:
            box = lim.position_box(q0)
            if box is not None:
                lo, hi = (np.broadcast_to(np.asarray(v, dtype=float), (n,)) for v in box)
                self.pos_lo, self.pos_hi = np.maximum(self.pos_lo, lo), np.minimum(self.pos_hi, hi)
            if lim.static:
                box = lim.rate_box(q0, self.dt)
                if box is not None:
                    lo, hi = (np.broadcast_to(np.asarray(v, dtype=float), (n,)) for v in box)
                    self.rate_lo, self.rate_hi = np.maximum(self.rate_lo, lo), np.minimum(self.rate_hi, hi)
        if np.any(self.pos_lo > self.pos_hi):
            i = int(np.flatnonzero(self.pos_lo > self.pos_hi)[0])
            raise ValueError(f"limits do not overlap for actuator {i}: [{self.pos_lo[i]}, {self.pos_hi[i]}] m")
        if np.any(self.rate_lo > 0) or np.any(self.rate_hi < 0):
            raise ValueError("rate limits must allow δq = 0")
        eqs = [lim.equalities() for lim in self.limits if lim.equalities() is not None]
        self.S = np.vstack([e[0] for e in eqs]).reshape(-1, n) if eqs else np.zeros((0, n))
        self.b = np.concatenate([e[1] for e in eqs]) if eqs else np.zeros(0)
        if self.S.shape[0] and np.any(self.S.sum(axis=0) > 1):
            raise ValueError("sum constraints must have disjoint supports")
        self.groups = [np.flatnonzero(row) for row in self.S]
        rows = [lim.rows() for lim in self.limits if lim.rows() is not None]
        for r in rows:
            if r[0].shape[1] != n:
                raise ValueError(f"LinearConstraint C must have {n} columns, got {r[0].shape[1]}")
        self.C = np.vstack([r[0] for r in rows]) if rows else np.zeros((0, n))
        self.c_lo = np.concatenate([r[1] for r in rows]) if rows else np.zeros(0)
        self.c_hi = np.concatenate([r[2] for r in rows]) if rows else np.zeros(0)
        if self.C.shape[0]:
            self._check_rows_feasible()

    def _check_rows_feasible(self) -> None:
        """ValueError when no lengths within the length limits meet the sums and the user rows
        (an LP, HiGHS): a controller could only drive the arm towards its limits for ever."""
        from scipy.optimize import linprog

        bounds = [(None if not np.isfinite(lo) else lo, None if not np.isfinite(hi) else hi)
                  for lo, hi in zip(self.pos_lo, self.pos_hi)]
        up, dn = np.isfinite(self.c_hi), np.isfinite(self.c_lo)
        G = np.vstack([self.C[up], -self.C[dn]])
        h = np.concatenate([self.c_hi[up], -self.c_lo[dn]])
        res = linprog(np.zeros(self.n), A_ub=G if G.shape[0] else None, b_ub=h if G.shape[0] else None,
                      A_eq=self.S if self.S.shape[0] else None, b_eq=self.b if self.S.shape[0] else None,
                      bounds=bounds, method="highs")
        if res.status == 2:
            raise ValueError("LinearConstraint rows: no actuator lengths within the length limits (and the "
                             "inextensible sums) satisfy them (an LP proves it); check their lower/upper bounds")

    def rate_bounds(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The rate box on δq [m] at q: the intersection of all rate limits."""
        if not self.dynamic:
            return self.rate_lo, self.rate_hi
        lo, hi = self.rate_lo.copy(), self.rate_hi.copy()
        for lim in self.dynamic:
            box = lim.rate_box(q, self.dt)
            if box is not None:
                np.maximum(lo, box[0], out=lo)
                np.minimum(hi, box[1], out=hi)
        return lo, hi


def project(dq: np.ndarray, box: np.ndarray, groups: list, targets: np.ndarray) -> np.ndarray:
    """Euclidean projection of δq onto {lo ≤ δq ≤ hi, Σ_{i∈G_j} δq_i = t_j} (disjoint groups G_j).

    For each group the projection is δq_i(ν) = clip(δq_i − ν, lo_i, hi_i) with the ν that meets
    the sum; Σ δq_i(ν) is piecewise linear and non-increasing in ν, so ν is found exactly from its
    breakpoints (no iteration). The result satisfies the box exactly and each sum to rounding
    (|residual| ≲ 1e-16·Σ|δq|), provided Σ lo ≤ t ≤ Σ hi (the assembler's sum targets are).
    """
    out = np.minimum(np.maximum(dq, box[0]), box[1])
    for G, t in zip(groups, targets):
        x, lo, hi = dq[G], box[0, G], box[1, G]
        f = lambda nu: float(np.minimum(np.maximum(x - nu, lo), hi).sum())  # noqa: E731
        if f(0.0) == t:
            continue
        knots = np.unique(np.concatenate([x - hi, x - lo]))
        vals = np.array([f(k) for k in knots])  # non-increasing
        if t >= vals[0]:
            nu = knots[0]
        elif t <= vals[-1]:
            nu = knots[-1]
        else:
            j = int(np.searchsorted(-vals, -t, side="right"))  # vals[j-1] ≥ t > vals[j]
            k0, k1, v0, v1 = knots[j - 1], knots[j], vals[j - 1], vals[j]
            nu = k0 + (v0 - t) * (k1 - k0) / (v0 - v1)
        y = np.minimum(np.maximum(x - nu, lo), hi)
        # Put the last rounding residual on a free coordinate (strictly inside its box) if any.
        r = t - y.sum()
        free = np.flatnonzero((y + r > lo) & (y + r < hi))
        if free.size:
            y[free[0]] += r
        out[G] = y
    return out
