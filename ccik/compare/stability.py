"""Numerical stability near the straight configuration, against a 50-digit reference.

Every section is bent by the same small actuator length difference δ = l_max − l_min [m],
from 1e-1 m down to 1e-15 m and then exactly 0 (all lengths equal). At each δ, each model's tip
position and Jacobian are compared with the exact arc evaluated in mpmath at 50 digits, for
exactly the float64 lengths the model sees. The error of a model that is exact in exact
arithmetic (Jones, Allen) is then pure rounding; for Godage and Walker–Frazelle it also contains
their approximation error, which shrinks with δ.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import SingularConfigurationError
from ..model import Model
from ..robot import ACTUATORS_PER_SECTION, Robot

EPS = float(np.finfo(float).eps)  # 2.2e-16, one unit of float64 relative rounding
DISTANCES = tuple(10.0 ** -k for k in range(1, 16)) + (0.0,)  # [m]
QUICK_DISTANCES = (1e-1, 1e-3, 1e-6, 1e-9, 1e-12, 1e-15, 0.0)
# Bending direction of each section in the sweep [rad]: generic (no ties between actuators, so
# Walker–Frazelle stays on one branch) and different per section.
DIRECTIONS = (0.7, 2.9, 4.4)


@dataclass
class SweepPoint:
    """One model at one distance from straight. Errors are relative, in the max norm:
    max|Δp_i|/max|p_ref,i| for the tip position and max|ΔJ_ij|/max|J_ref,ij| for the Jacobian;
    NaN where the model did not give a value."""

    distance: float  # δ [m]
    fk_error: float
    jacobian_error: float
    fk_status: str  # "ok", or "raised SingularConfigurationError (nan)" / "... (inf)"
    jacobian_status: str
    tip: list = field(default_factory=list)  # the model's tip position [m] (empty where it gave none)

    @property
    def fk_digits_lost(self) -> float:
        return digits_lost(self.fk_error)

    @property
    def jacobian_digits_lost(self) -> float:
        return digits_lost(self.jacobian_error)


@dataclass
class StabilityResult:
    distances: list[float]  # [m]
    points: dict[str, list[SweepPoint]] = field(default_factory=dict)  # model label → per distance
    lengths: list[list[float]] = field(default_factory=list)  # the swept configurations [m]
    tip_scale: list[float] = field(default_factory=list)  # max |p_ref,i| [m] per distance (the fk error's unit)
    bend_offset: list[float] = field(default_factory=list)  # [m] see lateral_offset_effect
    skipped: list[float] = field(default_factory=list)  # [m] distances that need a non-positive length

    def tip_distance_m(self, a: str, b: str) -> list[float]:
        """Distance [m] between two models' tips per distance (NaN where either gave none)."""
        return [float(np.linalg.norm(np.subtract(p.tip, r.tip))) if p.tip and r.tip else math.nan
                for p, r in zip(self.points[a], self.points[b])]

    def tip_error_m(self, label: str) -> list[float]:
        """Un-normalised tip error [m] per distance (NaN where the model gave no value)."""
        return [p.fk_error * scale for p, scale in zip(self.points[label], self.tip_scale)]

    def worst(self, label: str, what: str = "fk") -> tuple[float, float]:
        """(largest finite relative error, the largest δ [m] where it is reached to within 10 %)."""
        errors = [(getattr(p, f"{what}_error"), p.distance) for p in self.points[label]]
        errors = [e for e in errors if math.isfinite(e[0])]
        if not errors:
            return math.nan, math.nan
        worst = max(e for e, _ in errors)
        return worst, max(d for e, d in errors if e >= 0.9 * worst)

    def singular_at(self, label: str) -> list[tuple[float, str, str]]:
        """(δ, fk status, Jacobian status) wherever either did not give a finite value."""
        return [(p.distance, p.fk_status, p.jacobian_status) for p in self.points[label]
                if p.fk_status != "ok" or p.jacobian_status != "ok"]


def digits_lost(relative_error: float) -> float:
    """log10(error / ε), at least 0: how many of float64's ~16 digits are gone; NaN if no value."""
    if not math.isfinite(relative_error):
        return math.nan
    return max(0.0, math.log10(relative_error / EPS)) if relative_error > 0 else 0.0


def sweep_lengths(robot: Robot, distance: float) -> np.ndarray:
    """(n,) lengths [m]: every section at the middle of its feasible range, bent so that its
    actuator lengths span exactly `distance` (before rounding to float64)."""
    bounds = robot.feasible_length_bounds
    psi = np.arange(ACTUATORS_PER_SECTION) * (2 * math.pi / 3)
    q = np.empty(robot.n_actuators)
    for i in range(robot.n_sections):
        rows = slice(ACTUATORS_PER_SECTION * i, ACTUATORS_PER_SECTION * (i + 1))
        s = float(np.mean(bounds[rows]))
        u = -np.cos(psi - DIRECTIONS[i % len(DIRECTIONS)])  # shorter on the bending side
        q[rows] = s + distance * u / (u.max() - u.min())
    return q


def _raw_kind(model: Model, q: np.ndarray, jacobian: bool) -> str:
    """What the published formula gives where the compiled call refused: nan or inf."""
    T, J = model.symbolic.fk_jacobian(q, model.geometry)
    values = np.array(J if jacobian else T, dtype=float).ravel()
    return "nan" if np.isnan(values).any() else ("inf" if np.isinf(values).any() else "finite")


def lateral_offset_effect(q, geometry) -> float:
    """[m] max-norm change of the exact tip when every section's own lateral offset
    ((1 − cos θ)/κ, the term that rounds away near straight) is dropped and its rotation kept:
    the tip error of a model that has lost that term entirely (50 digits)."""
    from ..truth import exact_arc

    mp = exact_arc.mp
    with exact_arc.digits():
        R, p, p_dropped = mp.eye(3), mp.matrix([0, 0, 0]), mp.matrix([0, 0, 0])
        for i in range(len(q) // ACTUATORS_PER_SECTION):
            d, offset = mp.mpf(float(geometry[4 * i + 1])), mp.mpf(float(geometry[4 * i + 2]))
            s, theta, beta = exact_arc.arc_parameters(*(mp.mpf(float(x)) for x in q[3 * i : 3 * i + 3]), d)
            Ri, pi = exact_arc.arc_transform(s, theta, beta + offset)
            p = p + R * pi
            p_dropped = p_dropped + R * mp.matrix([0, 0, pi[2]])
            R = R * Ri
        return float(max(abs(p[k] - p_dropped[k]) for k in range(3)))


def sweep(robot: Robot, models: dict[str, Model], distances=DISTANCES, progress=None) -> StabilityResult:
    """Tip-position and Jacobian errors of each model against the 50-digit arc at each δ."""
    from ..truth import exact_arc

    feasible, skipped = [], []
    for d in distances:
        # a distance that would make an actuator length non-positive cannot be swept on this robot
        # (the sweep may leave the length limits a little: the models are defined beyond them)
        (feasible if np.all(sweep_lengths(robot, float(d)) > 0) else skipped).append(float(d))
    if not feasible:
        raise ValueError(f"stability sweep: no distance of {list(distances)} gives positive lengths on robot '{robot.name}'")
    distances = feasible
    result = StabilityResult(distances=feasible, skipped=skipped)
    for label in models:
        result.points[label] = []
    for delta in distances:
        q = sweep_lengths(robot, delta)
        result.lengths.append(q.tolist())
        T_ref = exact_arc.tip_pose(q, robot.geometry)
        J_ref = exact_arc.jacobian(q, robot.geometry)
        p_ref = T_ref[:3, 3]
        result.tip_scale.append(float(max(abs(v) for v in p_ref)))
        result.bend_offset.append(lateral_offset_effect(q, robot.geometry))
        for label, model in models.items():
            fk_status = jac_status = "ok"
            fk_err = jac_err = math.nan
            tip = []
            try:
                T = model.fk(q, allow_outside_limits=True)
                tip = T[:3, 3].tolist()
                fk_err = exact_arc.relative_error(T[:3, 3].reshape(3, 1), p_ref)
            except SingularConfigurationError:
                fk_status = f"raised SingularConfigurationError ({_raw_kind(model, q, False)})"
            try:
                J = model.jacobian(q, allow_outside_limits=True)
                jac_err = exact_arc.relative_error(J, J_ref)
            except SingularConfigurationError:
                jac_status = f"raised SingularConfigurationError ({_raw_kind(model, q, True)})"
            if fk_status == "ok" and not math.isfinite(fk_err):  # pragma: no cover - fk checks finiteness
                fk_status = "nan"
            result.points[label].append(SweepPoint(float(delta), fk_err, jac_err, fk_status, jac_status, tip))
        if progress:
            progress(f"stability: δ = {delta:.0e} m done")
    return result


# The printed radicand's study: many distances, since whether it is NaN depends on rounding.
RADICAND_DISTANCES = tuple(float(10.0 ** (-k / 4)) for k in range(24, 61))  # 1e-6 … 1e-15 m, 4 per decade


@dataclass
class LiteralSweep:
    """A formula evaluated literally (no check, no substitution beyond the model's own) at many
    distances δ [m]: tip error [m] against the 50-digit arc, NaN where the formula gave NaN;
    lateral_offset: the sections' lateral offsets' effect on the tip [m] (lateral_offset_effect)."""

    label: str
    distances: list[float]
    tip_error: list[float]
    lateral_offset: list[float]

    @property
    def nan_at(self) -> list[float]:
        return [d for d, e in zip(self.distances, self.tip_error) if not math.isfinite(e)]

    @property
    def finite_at(self) -> list[float]:
        return [d for d, e in zip(self.distances, self.tip_error) if math.isfinite(e)]

    def ratios(self) -> list[float]:
        """tip error / lateral offsets' effect, at the finite distances (NaN where the effect is 0)."""
        return [e / o if o > 0 else math.nan for e, o in zip(self.tip_error, self.lateral_offset) if math.isfinite(e)]

    def worst_ratio(self, below: float = math.inf) -> tuple[float, float]:
        """(largest tip error / lateral offsets' effect, its δ) over finite distances δ ≤ below."""
        pairs = [(e / o, d) for d, e, o in zip(self.distances, self.tip_error, self.lateral_offset)
                 if math.isfinite(e) and o > 0 and d <= below]
        return max(pairs) if pairs else (math.nan, math.nan)


def literal_sweep(robot: Robot, model, label: str, distances=RADICAND_DISTANCES) -> LiteralSweep:
    """The tip of `model` as its formula gives it (model.symbolic.fk_jacobian, no finiteness
    check) at each δ of `distances` on sweep_lengths, against the 50-digit arc."""
    from ..truth import exact_arc

    out = LiteralSweep(label, [], [], [])
    for delta in distances:
        q = sweep_lengths(robot, float(delta))
        if not np.all(q > 0):
            continue
        T, _ = model.symbolic.fk_jacobian(q, model.geometry)
        tip = np.array(T, dtype=float).reshape(4, 4)[:3, 3]
        with exact_arc.digits():
            ref = exact_arc.tip_pose(q, robot.geometry)
            err = (float(max(abs(exact_arc.mp.mpf(float(tip[k])) - ref[k, 3]) for k in range(3)))
                   if np.isfinite(tip).all() else math.nan)
        out.distances.append(float(delta))
        out.tip_error.append(err)
        out.lateral_offset.append(lateral_offset_effect(q, robot.geometry))
    return out
