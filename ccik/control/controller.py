"""`ResolvedRateController`: one resolved-rate step over actuator-length changes per control period.

Every controller is tasks + limits, assembled into one CasADi Function of (q, task parameters,
limit parameters, dt) that states each lexicographic stage's QP (ccik.control.assemble), and one
stage driver that solves the stages (ccik.control.stages: compiled C, csrc/ccik_stages.c with
csrc/ccik_qp.c). The default controller (no tasks=) is the tip task (TipPosition, or TipPose for
pose references) at priority 0 and the posture (Posture) at priority 1. Other backends
("osqp", any qpsolvers name) solve the same stages' scaled QPs from Python and have their
answers certified (qp.certify).
"""

from __future__ import annotations

import math
import threading
import warnings
from dataclasses import dataclass, fields

import numpy as np

from ..compiled import compiler, load_fastcall
from ..ik.targets import ROTATION_TOL, nearest_rotation
from ..inputs import positive_number, real_array
from ..model import Model
from .formulation import QP, Tuning
from .limits import Limit, LimitSet, project, robot_limits
from .qp import QpsolversBackend
from .reference import Reference, as_reference
from .stages import StageController
from .step import STATUSES, ControlStep, TaskStep, norm3  # noqa: F401 - re-exported
from .tasks import Posture, TipPose, TipPosition

FALLBACK_STATUSES = ("infeasible", "error", "model_error")
# solver="osqp": its ADMM iterate names the active set; qp.certify then solves that face exactly,
# and an iterate it cannot certify is finished by the exact dense QP started from that set
# (StageController._solve_one). No OSQP polishing (certify does it; OSQP's prints "Polishing not
# needed" to stdout on some steps).
OSQP_FAST = {"eps_abs": 1e-6, "eps_rel": 1e-6, "polish": False, "max_iter": 4000}
MIN_EXACT_DAMPING = 1e-8  # [1/m²]: below it δq is not determined to 1e-9 m in the redundant directions
_warned_no_compiler = []

__all__ = ["ResolvedRateController", "ControlStep", "TaskStep", "STATUSES", "norm3"]


@dataclass(frozen=True)
class ControllerSettings:
    """The validated options of one controller (ResolvedRateController's docstring)."""

    tuning: Tuning
    secondary: str
    limits: LimitSet
    scale: np.ndarray
    time_limit: float
    solver: str
    solver_options: dict
    tasks: list | None
    climits: list


def _settings(model: Model, dt: float, options: dict) -> ControllerSettings:
    robot, n = model.robot, model.n_actuators
    gain = positive_number("gain", options.get("gain", 0.5 / dt), allow_zero=True)
    ogain = positive_number("orientation_gain", options.get("orientation_gain", gain), allow_zero=True)
    for name, k in (("gain", gain), ("orientation_gain", ogain)):
        if k * dt > 1 + 1e-12:
            raise ValueError(f"{name}·dt must be ≤ 1 (got {k * dt:g}): the error would overshoot")
    q_rest = options.get("q_rest")
    q_rest = robot.rest_lengths if q_rest is None else robot._vector("q_rest", q_rest)
    damping = positive_number("damping", options.get("damping", 1e-6), allow_zero=True)
    rest_weight = positive_number("rest_weight", options.get("rest_weight", 1e-4), allow_zero=True)
    if damping + rest_weight <= 0:
        raise ValueError("damping + rest_weight must be positive (the QP must be strictly convex)")
    if damping < MIN_EXACT_DAMPING:
        warnings.warn(f"damping = {damping:g} /m² is below {MIN_EXACT_DAMPING:g}: the task QP is ill-conditioned in "
                      "the arm's redundant directions, so δq there is determined only to ~1e-16/damping of "
                      "its size (up to ~1e-7 m at damping 1e-10; the tip motion is not affected): 'solved' "
                      "means solved to that precision; the default 1e-6 keeps it < 1e-9 m",
                      RuntimeWarning, stacklevel=3)
    secondary = options.get("secondary", "lexicographic")
    if secondary not in ("lexicographic", "weighted"):
        raise ValueError(f"secondary must be 'lexicographic' or 'weighted', got {secondary!r}")
    pgain = positive_number("posture_gain", options.get("posture_gain", 0.1), allow_zero=True)
    if pgain * dt > 1 + 1e-12:
        given = "posture_gain" in options
        raise ValueError(
            f"dt = {dt:g} s is too long for posture_gain = {pgain:g} /s{'' if given else ' (the default)'}: "
            f"posture_gain·dt = {pgain * dt:g} must be ≤ 1 (the posture stage would overshoot q_rest); "
            f"use dt ≤ {1 / pgain:g} s or pass posture_gain={1 / dt:.3g} (≤ 1/dt)")
    tuning = Tuning(gain, ogain, positive_number("position_weight", options.get("position_weight", 1.0)),
                    positive_number("orientation_weight", options.get("orientation_weight", 0.01)),
                    damping, rest_weight, np.array(q_rest, dtype=float), pgain)
    limits = options.get("limits")
    limits = robot_limits(robot) if limits is None else list(limits)
    extra = options.get("constraints") or []
    extra = [extra] if isinstance(extra, Limit) else list(extra)
    L = LimitSet(limits + [c for c in extra if isinstance(c, Limit)], n, dt)
    tl = options.get("time_limit")
    solver = options.get("solver", "ccik")
    if not isinstance(solver, str):
        raise ValueError(f"solver must be a name (str), got {solver!r}")
    tasks = options.get("tasks")
    return ControllerSettings(tuning, secondary, L, _scale(L), max(dt, 1.0) if tl is None else
                              positive_number("time_limit", tl, unit="s"), solver,
                              dict(options.get("solver_options") or {}), None if tasks is None else list(tasks),
                              [c for c in extra if not isinstance(c, Limit)])


def _scale(L: LimitSet) -> np.ndarray:
    """The per-actuator variable scale s [m] (u = δq / s): the rate box half-width, else the length
    span, else 1 m; capped to [1e-9, span] so that a huge rate limit does not make the scaled box
    degenerate."""
    half = np.minimum(L.rate_hi, -L.rate_lo)
    span = L.pos_hi - L.pos_lo
    scale = np.where(np.isfinite(half), half, np.where(np.isfinite(span), span, 1.0))
    scale = np.where(scale > 0, scale, 1.0)
    return np.clip(scale, 1e-9, np.maximum(np.where(np.isfinite(span), span, 1.0), 1e-9))


def default_tasks(tuning: Tuning, secondary: str, dt: float, pose: bool) -> list:
    """The default controller's tasks: the tip (TipPosition, or TipPose with the log-map
    orientation error for pose references) and, with rest_weight > 0, the posture: a later stage
    ("lexicographic") or beside the tip in one stage with gain 1/dt ("weighted": the single
    weighted QP, biased wherever q is far from q_rest; for comparison)."""
    w = tuning
    if pose:
        tip = TipPose(weight=[w.position_weight] * 3 + [w.orientation_weight] * 3,
                      gain=[w.gain] * 3 + [w.orientation_gain] * 3, rotation_error="log")
    else:
        tip = TipPosition(weight=w.position_weight, gain=w.gain)
    if not w.rest_weight > 0:
        return [tip]
    if secondary == "weighted":
        return [tip, Posture(w.q_rest, w.rest_weight, 1.0 / dt, priority=0)]
    return [tip, Posture(w.q_rest, w.rest_weight, w.posture_gain, priority=1)]


class ResolvedRateController:
    """Resolved-rate controller over actuator lengths: per step the stages of its tasks
    (lexicographic QPs over δq [m]), then the exact projection onto the limits.

    model: the controller's ccik Model. dt: control period [s].
    Options (defaults in brackets):
      tasks [the default: tip task, then posture]: ccik.control.tasks objects (TipPosition,
        TipPose, TipPointing, BackbonePoint, Posture, ActuatorEffort, or a user Task); results
        are then TaskStep. `step(q, reference)` sets the tip task's target, `step(q)` steps
        towards the tasks' current targets (set_target between steps);
      gain K_p [1/s] (0.5/dt: halves the error each step), orientation_gain K_o [= gain];
      position_weight w_p [1.0 /m²], orientation_weight w_o [0.01 /rad²: 1 rad ~ 10 cm];
      damping λ [1e-6 /m²] (bounded steps near singularities; a relative bias σ²/(σ² + λ) along
        a singular direction of value σ),
      rest_weight μ [1e-4 /m²] towards q_rest [robot rest lengths] at posture_gain K_r [0.1 /s];
        the posture never biases the tip: secondary ["lexicographic"; or "weighted" (one
        weighted QP) for comparison];
      solver ["ccik": the compiled stage driver, exact dual active-set QPs (solved cold);
        without a C compiler it falls back to "osqp" with one warning. "osqp" or any qpsolvers
        name, e.g. "daqp": each stage's scaled QP from Python, the answer certified];
      solver_options [dict]: "ccik": max_iter [0: ccik_qp's default]; others: the solver's settings;
      time_limit [max(dt, 1 s)]: the step's time budget [s] for the Python backends (qp.QpsolversBackend;
        past it: status "error" with the fallback step). "ccik" is bounded in iterations instead;
      limits [robot_limits(robot)]: a list of ccik.control.limits.Limit;
      constraints: extra Limit objects (e.g. LinearConstraint rows) and configuration-dependent
        limits (ObstacleAvoidance, a user ConfigurationLimit).
    Requires 0 ≤ K·dt ≤ 1 (no overshoot of the discrete error dynamics).

    Threads: `step` is safe to call from several threads on one controller. The compiled C step
    (ccik_fastcall's Stepper) holds the GIL from its first read to its last write; every other
    path holds the controller's lock around its buffers. Steps are therefore serialised: for
    parallel speed use one controller per thread. Settings (dt, tuning, limits, solver, ...)
    are fixed once built, and a controller is not copied or pickled: build another.
    """

    _OPTIONS = ("gain", "orientation_gain", "position_weight", "orientation_weight", "damping",
                "rest_weight", "q_rest", "solver", "solver_options", "limits", "constraints", "secondary",
                "posture_gain", "time_limit", "tasks")

    def __init__(self, model: Model, dt: float, **options):
        if not isinstance(model, Model):
            raise ValueError(f"model must be a ccik Model (ccik.make_model), got {type(model).__name__}")
        unknown = set(options) - set(self._OPTIONS)
        if unknown:
            raise ValueError(f"unknown option(s) {', '.join(sorted(unknown))}; allowed: {', '.join(self._OPTIONS)}")
        self.model, self.robot = model, model.robot
        self.n = n = model.n_actuators
        self.dt = dt = positive_number("dt", dt)
        s = _settings(model, dt, options)
        self.tuning, self.secondary, self.limits, self.scale = s.tuning, s.secondary, s.limits, s.scale
        self.time_limit = s.time_limit
        self.has_pressures = bool(self.robot.has_pressure.all())
        self._lock = threading.Lock()
        self.solver, self.backend, max_iter = self._backend(s)
        self._buffers = dict(q=np.zeros(n), ref=np.zeros(18), out=np.zeros(3 * n + 6), info=np.zeros(4, np.intc))
        self._climits = s.climits
        self._max_iter = max_iter
        self._tasks_mode = s.tasks is not None
        self._result = TaskStep if (self._tasks_mode or s.climits) else ControlStep
        self._pos = np.concatenate([self.limits.pos_lo, self.limits.pos_hi])
        if self._tasks_mode:
            self._stages = self._stage_controller(s.tasks)
            self._kinds = {"task": self._stages}
        else:
            self._stages = self._stage_controller(default_tasks(self.tuning, self.secondary, dt, pose=False))
            self._kinds = {"position": self._stages}
        self._install_stepper()
        # The settings' arrays too are fixed (the compiled step holds its own copies).
        L = self.limits
        for a in (self.scale, self.tuning.q_rest, L.pos_lo, L.pos_hi, L.rate_lo, L.rate_hi, L.S, L.b, L.C, L.c_lo,
                  L.c_hi):
            a.setflags(write=False)
        self._built = True

    def _backend(self, s: ControllerSettings):
        """(solver name, Python backend or None, max_iter of the compiled driver)."""
        solver, sopts = s.solver, dict(s.solver_options)
        if solver == "ccik" and compiler() is None:
            if not _warned_no_compiler:
                _warned_no_compiler.append(True)
                warnings.warn("ccik: no C compiler for the compiled controller step; using solver='osqp' "
                              "(about 1 ms per step instead of a few µs)", RuntimeWarning, stacklevel=3)
            solver, sopts = "osqp", {}
        if solver == "ccik":
            max_iter = positive_number("solver_options['max_iter']", sopts.pop("max_iter", 0), integer=True,
                                       allow_zero=True)
            if max_iter > 10**6:
                raise ValueError(f"solver_options['max_iter'] must be at most 1000000 (0: ccik_qp's default), "
                                 f"got {max_iter}")
            if sopts:
                raise ValueError(f"unknown solver option(s) for 'ccik': {', '.join(sorted(sopts))}")
            return solver, None, max_iter
        if solver == "osqp":
            sopts = {**OSQP_FAST, **sopts}
        return solver, QpsolversBackend(solver, self.n, self.scale, self.time_limit, **sopts), 0

    def _stage_controller(self, tasks) -> StageController:
        return StageController(self, tasks, self._climits, self._result, self.backend, self._buffers, self._max_iter)

    def _kind(self, pose: bool) -> StageController:
        """The default controller's assembly for position or pose references (the pose one built
        at its first use, or by prepare_pose(); the Stepper is then rebuilt to call it too)."""
        key = "pose" if pose else "position"
        st = self._kinds.get(key)
        if st is None:
            st = self._kinds[key] = self._stage_controller(default_tasks(self.tuning, self.secondary, self.dt, pose))
            self._install_stepper()
        return st

    def prepare_pose(self) -> None:
        """Build the pose references' assembly now (else at the first pose reference: a step that
        then also generates, and on a fresh cache compiles, its C)."""
        with self._lock:
            self._kind(True)

    # Settings are read-only once built: the compiled step baked them in.
    _READ_ONLY = frozenset({"model", "robot", "n", "dt", "tuning", "limits", "scale", "solver", "secondary",
                            "backend", "time_limit"})

    def __setattr__(self, name, value):
        if name in self._READ_ONLY and getattr(self, "_built", False):
            raise AttributeError(f"ResolvedRateController.{name} is fixed when the controller is built; "
                                 f"build a new one (ResolvedRateController(model, dt, **options))")
        object.__setattr__(self, name, value)

    def __copy__(self):
        raise TypeError("a ResolvedRateController holds compiled workspaces and a lock: build a new one "
                        "with the same arguments instead of copying it")

    __deepcopy__ = __reduce_ex__ = lambda self, *args: self.__copy__()  # noqa: E731

    def __repr__(self):
        return f"ResolvedRateController({self.model!r}, dt={self.dt}, solver={self.solver!r})"

    def _install_stepper(self) -> None:
        """With the ccik_fastcall extension, the instance's `step` is its C method (csrc/ccik_fastcall.c,
        Stepper): a step from a float64 (n,) q towards a (3,) position or a Reference, without a
        measured tip pose, that ends "solved" inside the limits is one C call (no Python frame).
        Every other call goes to `step` below with its arguments. Not used with Python backends,
        q-dependent rate limits the C step does not compute itself (user Limit subclasses), or a
        subclass that overrides `step`."""
        if self.backend is not None or type(self).step is not ResolvedRateController.step:
            return
        if self._tasks_mode:
            st = self._stages
            kinds = [st if type(st.tip) is TipPosition else None, st if type(st.tip) is TipPose else None]
        else:
            kinds = [self._kinds.get("position"), self._kinds.get("pose")]
        kinds = [k if k is not None and k.fast else None for k in kinds]
        fast = load_fastcall()
        if fast is None or not any(kinds):
            return
        b, first = self._buffers, next(k for k in kinds if k is not None)
        fallback = ResolvedRateController.step.__get__(self)  # strong: the Stepper supports GC
        names = tuple(f.name for f in fields(self._result))
        stepper = fast.stepper(*[None if k is None else k.stepper_binding() for k in kinds],
                               b["q"].ctypes.data, b["ref"].ctypes.data, b["out"].ctypes.data, b["info"].ctypes.data,
                               self._pos.ctypes.data, self.n, self.has_pressures, self, self._result, names, Reference,
                               fallback, first.labels())
        object.__setattr__(self, "step", stepper.step)

    # ------------------------------------------------------------------------------------
    def qp(self, q, reference) -> QP:
        """The tip stage's QP this controller would solve at q (the assembled Function's stage 0)."""
        q = self._check_q(q)
        ref = as_reference(reference)
        st = self._stages if self._tasks_mode else self._kind(ref.orientation is not None)
        with self._lock:
            st.set_reference(ref)
            qp = st.stage_qp(q, 0)
        if st.tip is not None:
            qp.error = qp.error[st.assembly.task_slices[st.tasks.index(st.tip)]]
        return qp

    def reset(self) -> None:
        """Nothing to forget: every QP is solved cold."""

    def pressures(self, q) -> np.ndarray | None:
        """The pressures [Pa] of lengths q (robot.pressures_from_lengths, extrapolated outside the
        limits), None if the robot has no pressure model on every actuator."""
        if not self.has_pressures:
            return None
        return self.robot.pressures_from_lengths(q, allow_outside_limits=True)

    def step(self, q, reference=None, tip_pose=None):
        """One control step from actuator lengths q [m] towards `reference` (a Reference, a
        position (3,) or a pose (4, 4)); a controller with tasks= also takes step(q) (the tasks'
        current targets). tip_pose: a measured tip pose (4, 4) to use for the tip error instead
        of the model's FK (the Jacobian still comes from the model).

        Raises ValueError at once for NaN/inf or misshapen input; otherwise never raises: a QP or
        model failure gives a fallback step and a status (ControlStep)."""
        q = self._check_q(q)
        T_meas = None if tip_pose is None else self._check_pose(tip_pose)
        if self._tasks_mode:
            st = self._stages
            with self._lock:
                if reference is not None:
                    st.set_reference(reference)
                if self._gross(q):
                    return self._rescue(q, st)
                return st.step(q, None, T_meas)
        if reference is None:
            raise ValueError("step(q, reference): the default controller needs a reference (a position (3,), "
                             "a pose (4, 4) or a Reference)")
        ref = reference if type(reference) is Reference else as_reference(reference)
        with self._lock:
            st = self._kind(ref.orientation is not None)
            if self._gross(q):
                return self._rescue(q, st)
            return st.step(q, ref, T_meas)

    def _gross(self, q) -> bool:
        """q lies more than one length span outside a length limit: not a drift to recover from
        at the rate limits (e.g. q = 1e200 m)."""
        L = self.limits
        span = L.pos_hi - L.pos_lo
        return bool(np.any(q < L.pos_lo - span) or np.any(q > L.pos_hi + span))

    def _rescue(self, q, st: StageController):
        """Status "error" from a grossly outside state: q_next = q clipped to the length limits,
        then projected onto the sums (the rate limits cannot apply: no rate-limited step reaches
        the limits), so that q_next is within every position limit."""
        L = self.limits
        box = np.vstack([L.pos_lo, L.pos_hi])
        x = np.minimum(np.maximum(q, box[0]), box[1])
        if L.groups:
            x = project(x, box, L.groups, L.b)
        errors = [np.full(t.size, math.nan) for t in st.tasks]
        return st._result(q, x - q, "error", 0, 0.0, 0, [], errors, None, 1.0, 0, q_next=x)

    # ------------------------------------------------------------------------------------
    def _check_q(self, q) -> np.ndarray:
        if type(q) is not np.ndarray or q.dtype != np.float64:
            q = real_array(q, "q (actuator lengths [m])")
        if q.shape != (self.n,):
            raise ValueError(f"q must have shape ({self.n},), got {q.shape}")
        # min > 0 is False for −inf, and the sum is non-finite for any NaN or ±inf (or on
        # overflow of huge finite lengths: then the exact test decides).
        x = q.tolist()
        if not (min(x) > 0 and math.isfinite(sum(x))):
            if not np.isfinite(q).all():
                raise ValueError(f"q must be finite, got {q.tolist()}")
            if not np.all(q > 0):
                raise ValueError(f"q must be positive actuator lengths [m], got {q.tolist()}")
        return q

    def _check_pose(self, T) -> np.ndarray:
        """A measured tip pose: finite (4, 4), last row (0, 0, 0, 1), rotation part a rotation to
        within ROTATION_TOL (as reference orientations), re-orthonormalised."""
        T = real_array(T, "tip_pose")
        if T.shape != (4, 4) or not np.isfinite(T).all():
            raise ValueError("tip_pose must be a finite (4, 4) homogeneous transform")
        if np.abs(T[3] - [0.0, 0.0, 0.0, 1.0]).max() > 1e-9:
            raise ValueError(f"tip_pose's last row must be (0, 0, 0, 1), got {T[3].tolist()}")
        R = T[:3, :3]
        dev = float(np.abs(R.T @ R - np.eye(3)).max())
        if dev > ROTATION_TOL or np.linalg.det(R) <= 0:
            raise ValueError(f"tip_pose's rotation part must be a rotation (RᵀR = I within {ROTATION_TOL:g}, det +1); "
                             f"got max |RᵀR − I| = {dev:.3g}, det {np.linalg.det(R):.3g}")
        if dev > 1e-12:
            T = T.copy()
            T[:3, :3] = nearest_rotation(R)
        return T
