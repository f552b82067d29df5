"""`ResolvedRateController`: one QP over actuator-length changes per control step.

The QP is stated exactly in ccik.control.formulation; the limits in ccik.control.limits; the
solvers in ccik.control.qp. This module validates inputs, runs the step and packages the result.
With solver="osqp" and no user rows, the step loads the QP through ccik.control.fastpath (the same
data as build_qp, written into preallocated buffers, in C when a compiler is available): a step is
~20 µs from Python on octarm (`ccik bench control`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from ..errors import SingularConfigurationError
from ..model import Model
from .fastpath import make_loader
from .formulation import QP, Weights, build_qp
from .limits import Limit, LimitSet, project, robot_limits
from .qp import OSQPWorkspace, QpsolversBackend
from .reference import Reference, as_reference

STATUSES = ("solved", "inaccurate", "max_iter", "infeasible", "error", "model_error")


@dataclass(slots=True)
class ControlStep:
    """Result of one controller step.

    q_next: commanded actuator lengths [m] (satisfies every length, pressure, rate and sum limit).
    dq: q_next − q [m]. pressures: at q_next [Pa], None if the robot has no pressure model.
    error: task error at the input state, (3,) [m] or (6,) [m, rad] (formulation.task_error).
    position_error [m], orientation_error [rad] (nan for position references): its norms.
    status: "solved"; "inaccurate" or "max_iter" (solver iterate, or its exact refinement when
        that passes its KKT check (ccik.control.qp), projected onto the limits);
        "infeasible", "error" (QP not solved) or "model_error" (FK/Jacobian failed): fallback
        step = projection of δq = 0, i.e. hold, or move back towards the limits.
    iterations: QP solver iterations (0 if unknown). solve_time: QP solve [s].
    """

    q_next: np.ndarray
    dq: np.ndarray
    pressures: np.ndarray | None
    error: np.ndarray
    position_error: float
    orientation_error: float
    status: str
    iterations: int
    solve_time: float

    @property
    def ok(self) -> bool:
        return self.status == "solved"


def _positive(name, value, allow_zero=False):
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise ValueError(f"{name} must be {'non-negative' if allow_zero else 'positive'} and finite, got {value!r}")
    return v


class ResolvedRateController:
    """Resolved-rate tip controller over actuator lengths, one QP per step (formulation docs).

    model: the controller's ccik Model. dt: control period [s].
    Options (defaults in brackets):
      gain K_p [1/s] (0.5/dt: halves the error each step), orientation_gain K_o [= gain];
      position_weight w_p [1.0 /m²], orientation_weight w_o [0.01 /rad²: 1 rad ~ 10 cm];
      damping λ [1e-6 /m²], rest_weight μ [1e-4 /m²] towards q_rest [robot rest lengths];
      solver ["osqp": persistent workspace, warm-started; with a C compiler its solution is refined
        to the exact QP optimum (ccik.control.qp), otherwise exact in the tip motion to ≪ 1 µm
        but only to ~0.1 mm in the redundant directions; or any qpsolvers name, e.g. "daqp":
        exact active-set solution, the reference for ports],
      solver_options [dict]: solver settings; for "osqp" also refine [True]; limits [robot_limits(robot)]: a list of ccik.control.limits.Limit;
      constraints: extra Limit objects (e.g. LinearConstraint rows) added to `limits`.
    Requires 0 ≤ K·dt ≤ 1 (no overshoot of the discrete error dynamics).
    """

    _OPTIONS = ("gain", "orientation_gain", "position_weight", "orientation_weight", "damping",
                "rest_weight", "q_rest", "solver", "solver_options", "limits", "constraints")

    def __init__(self, model: Model, dt: float, **options):
        if not isinstance(model, Model):
            raise ValueError(f"model must be a ccik Model (ccik.make_model), got {type(model).__name__}")
        unknown = set(options) - set(self._OPTIONS)
        if unknown:
            raise ValueError(f"unknown option(s) {', '.join(sorted(unknown))}; allowed: {', '.join(self._OPTIONS)}")
        self.model, self.robot = model, model.robot
        n = self.n = model.n_actuators
        self.dt = dt = _positive("dt", dt)
        gain = _positive("gain", options.get("gain", 0.5 / dt), allow_zero=True)
        ogain = _positive("orientation_gain", options.get("orientation_gain", gain), allow_zero=True)
        for name, k in (("gain", gain), ("orientation_gain", ogain)):
            if k * dt > 1 + 1e-12:
                raise ValueError(f"{name}·dt must be ≤ 1 (got {k * dt:g}): the error would overshoot")
        q_rest = options.get("q_rest")
        q_rest = self.robot.rest_lengths if q_rest is None else self.robot._vector("q_rest", q_rest)
        damping = _positive("damping", options.get("damping", 1e-6), allow_zero=True)
        rest_weight = _positive("rest_weight", options.get("rest_weight", 1e-4), allow_zero=True)
        if damping + rest_weight <= 0:
            raise ValueError("damping + rest_weight must be positive (the QP must be strictly convex)")
        self.weights = Weights(gain, ogain, _positive("position_weight", options.get("position_weight", 1.0)),
                               _positive("orientation_weight", options.get("orientation_weight", 0.01)),
                               damping, rest_weight, np.array(q_rest, dtype=float))
        limits = options.get("limits")
        limits = robot_limits(self.robot) if limits is None else list(limits)
        extra = options.get("constraints") or []
        extra = [extra] if isinstance(extra, Limit) else list(extra)
        self.limits = LimitSet(limits + extra, n, dt)
        L = self.limits
        half = np.minimum(L.rate_hi, -L.rate_lo)
        span = L.pos_hi - L.pos_lo
        scale = np.where(np.isfinite(half), half, np.where(np.isfinite(span), span, 1.0))
        self.scale = np.where(scale > 0, scale, 1.0)
        solver = options.get("solver", "osqp")
        sopts = dict(options.get("solver_options") or {})
        if not isinstance(solver, str):
            raise ValueError(f"solver must be a name (str), got {solver!r}")
        self.solver = solver
        refine = bool(sopts.pop("refine", True)) if solver == "osqp" else False
        if solver == "osqp":
            finite = bool(np.all(np.isfinite(np.minimum(L.rate_hi, L.pos_hi - L.pos_lo))) and not L.dynamic)
            self.backend = OSQPWorkspace(n, L.S, L.C, self.scale, finite_box=finite, **sopts)
        else:
            self.backend = QpsolversBackend(solver, n, self.scale, **sopts)
        # The hot path (fastpath module): OSQP without user rows. Otherwise build_qp + solve.
        self._fused = make_loader(self.backend, self.weights, L, dt) if solver == "osqp" else None
        if refine and getattr(self._fused, "can_refine", False):
            self.backend.refine = self._fused.refine
        self._no_groups = not L.groups
        self._pressure = None
        if self.robot.has_pressure.all():
            if all(s.actuator.is_affine for s in self.robot.sections):
                g = np.repeat([s.actuator.gain for s in self.robot.sections], 3)
                self._p0 = np.repeat([s.actuator.reference_pressure for s in self.robot.sections], 3)
                self._L0 = self.robot.rest_lengths.copy()
                self._inv_gain = 1.0 / g
                self._pressure = self._affine_pressures
            else:
                # states outside the limits (recovery) have pressures outside theirs: extrapolate
                self._pressure = lambda q: self.robot.pressures_from_lengths(q, allow_outside_limits=True)

    def __repr__(self):
        return f"ResolvedRateController({self.model!r}, dt={self.dt}, solver={self.solver!r})"

    # ------------------------------------------------------------------------------------
    def qp(self, q, reference, tip_pose=None) -> QP:
        """The QP this controller would solve at q (formulation.build_qp), for inspection/ports."""
        q = self._check_q(q)
        ref = as_reference(reference)
        T, J = self.model.fk_jacobian(q)
        if tip_pose is not None:
            T = self._check_pose(tip_pose)
        return build_qp(q, T, J, ref, self.weights, self.limits, self.dt)

    def step(self, q, reference, tip_pose=None) -> ControlStep:
        """One control step from actuator lengths q [m] towards `reference` (a Reference, a
        position (3,) or a pose (4, 4)). tip_pose: a measured tip pose (4, 4) to use for the
        error instead of the model's FK (the Jacobian still comes from the model).

        Raises ValueError at once for NaN/inf or misshapen input; otherwise never raises: a QP
        or model failure gives a fallback step and a status (ControlStep)."""
        q = self._check_q(q)
        ref = reference if type(reference) is Reference else as_reference(reference)
        T_meas = None if tip_pose is None else self._check_pose(tip_pose)
        try:
            T, J = self.model.fk_jacobian(q)
            ok = True
        except (SingularConfigurationError, ValueError, ArithmeticError):
            # positive finite lengths passed _check_q: the model itself failed at this state
            ok = False
        if ok and self._fused is not None:
            box, targets, error = self._fused.load(q, T if T_meas is None else T_meas, J, ref)
            t0 = time.perf_counter()
            dq, status, iters = self.backend.run()
            solve_time = time.perf_counter() - t0
        elif ok:
            qp = build_qp(q, T if T_meas is None else T_meas, J, ref, self.weights, self.limits, self.dt)
            t0 = time.perf_counter()
            dq, status, iters = self.backend.solve(qp)
            solve_time = time.perf_counter() - t0
            box, targets, error = qp.box, qp.t, qp.error
        else:
            box = self.limits.delta_bounds(q).copy()
            targets = self.limits.sum_targets(q, box)
            dq, status, iters, solve_time = np.zeros(self.n), "model_error", 0, 0.0
            error = np.full(6 if ref.is_pose else 3, np.nan)
        if status in ("infeasible", "error"):
            dq = np.zeros(self.n)  # hold (projection below moves an out-of-limit start back)
        if self._no_groups:  # the exact projection onto the box is a clip (dq is ours: in place)
            np.maximum(dq, box[0], out=dq)
            np.minimum(dq, box[1], out=dq)
        else:
            dq = project(dq, box, self.limits.groups, targets)
        q_next = q + dq
        e = error.tolist()
        pe = math.sqrt(e[0] ** 2 + e[1] ** 2 + e[2] ** 2)
        oe = math.sqrt(e[3] ** 2 + e[4] ** 2 + e[5] ** 2) if len(e) == 6 else math.nan
        p = self._pressure(q_next) if self._pressure is not None else None
        return ControlStep(q_next, dq, p, error, pe, oe, status, iters, solve_time)

    def _affine_pressures(self, q: np.ndarray) -> np.ndarray:
        """p = (q − L0)/gain + p_ref [Pa] for affine actuators (robot.pressures_from_lengths
        without its per-section Python loop)."""
        p = np.subtract(q, self._L0)
        p *= self._inv_gain
        p += self._p0
        return p

    # ------------------------------------------------------------------------------------
    def _check_q(self, q) -> np.ndarray:
        if type(q) is not np.ndarray or q.dtype != np.float64:
            try:
                q = np.asarray(q, dtype=float)
            except (TypeError, ValueError):
                raise ValueError(f"q must be an array of {self.n} actuator lengths [m]") from None
        if q.shape != (self.n,):
            raise ValueError(f"q must have shape ({self.n},), got {q.shape}")
        # min > 0 is False for −inf, and the sum is non-finite for any NaN or ±inf; on a 9-list
        # in Python both beat numpy's reductions (~0.3 µs against ~1.5 µs).
        x = q.tolist()
        if not (min(x) > 0 and math.isfinite(sum(x))):
            if not np.isfinite(q).all():
                raise ValueError(f"q must be finite, got {q.tolist()}")
            raise ValueError(f"q must be positive actuator lengths [m], got {q.tolist()}")
        return q

    def _check_pose(self, T) -> np.ndarray:
        T = np.asarray(T, dtype=float)
        if T.shape != (4, 4) or not np.isfinite(T).all():
            raise ValueError("tip_pose must be a finite (4, 4) homogeneous transform")
        return T
