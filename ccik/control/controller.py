"""`ResolvedRateController`: one resolved-rate step over actuator-length changes per control period.

The QP is stated exactly in ccik.control.formulation (a task stage and a lexicographic posture
stage); the limits in ccik.control.limits; the backends in ccik.control.qp. The default backend
"ccik" runs the whole step (FK + Jacobian, both QPs, projection) in one call into compiled C
(ccik.control.native: csrc/ccik_rr.c + csrc/ccik_qp.c, the code the generated C controller
uses too). Other backends ("osqp", any qpsolvers name) solve the same scaled QPs from Python
and have their answers certified (qp.certify: solved exactly on their active set, or within a
bounded distance of the optimum).
"""

from __future__ import annotations

import ctypes
import math
import threading
import time
import warnings
from dataclasses import dataclass, fields, replace

import numpy as np

from ..compiled import load_fastcall
from ..errors import SingularConfigurationError
from ..ik.targets import ROTATION_TOL, nearest_rotation
from ..inputs import positive_number, real_array
from ..model import Model
from .fastpath import make_loader
from .formulation import QP, Weights, build_qp, posture_qp, saturate_reference, task_error
from .limits import Limit, LimitSet, project, robot_limits
from .qp import OSQPWorkspace, QpsolversBackend, certify, scaled_problem
from .reference import Reference, as_reference

_NATIVE_STATUS = {0: "solved", 1: "max_iter", 2: "infeasible", 3: "error", 4: "model_error", 5: "error"}
STATUSES = ("solved", "recovering", "inaccurate", "max_iter", "infeasible", "error", "model_error")
FALLBACK_STATUSES = ("infeasible", "error", "model_error")
# solver="osqp": stage 2 and retries. No OSQP polishing: qp.certify solves the answer's active set
# exactly anyway (and OSQP's polish prints "Polishing not needed" to stdout on some steps).
OSQP_EXACT = {"eps_abs": 1e-11, "eps_rel": 1e-11, "polish": False, "max_iter": 20000}
OUTSIDE_TOL = 1e-9  # [m]: a state further than this off a limit is "outside" (status "recovering")
MIN_EXACT_DAMPING = 1e-8  # [1/m²]: below it δq is not determined to 1e-9 m in the redundant directions
_warned_no_compiler = []
# The compiled step evaluates nonlinear actuator maps itself (native.compiled_maps: the
# pressure-rate box at q, the pressures of q⁺). False: in Python (the reference the tests compare to).
COMPILE_ACTUATOR_MAPS = True


@dataclass(slots=True)
class ControlStep:
    """Result of one controller step.

    q_next: commanded actuator lengths [m] (satisfies every length, pressure, rate and sum limit
        when q does; from a q outside them it moves back at the rate limits; from a q more than
        one length span outside a length limit, e.g. 1e200 m, it is q clipped to the limits and
        projected onto the sums, status "error", rate limits not applied).
    dq: q_next − q [m]. pressures: at q_next [Pa], None if the robot has no pressure model.
    error: task error at the input state, (3,) [m] or (6,) [m, rad] (formulation.task_error).
    position_error [m]; orientation_error [rad], None for position references (as IKResult).
    status: "solved" (the task QP solved exactly, or certified by qp.certify);
        "recovering": solved, but q was outside a length/pressure bound, a sum constraint or a
        user row by more than 1e-9 m: q_next moves back towards the limits at the rate limits;
        "inaccurate" or "max_iter": the solver's iterate (not at the optimum), projected onto
        the limits; "infeasible", "error" (QP not solved, not solved within the step's
        time_limit (Python backends), or non-finite data such as a reference 1e300 m away) or
        "model_error" (FK/Jacobian failed): fallback step = projection of δq = 0, i.e. hold, or
        move back towards the limits.
    iterations: QP solver iterations, both stages (0 if unknown). solve_time: the step's solve [s]
        (for the default backend: the whole compiled call, FK + Jacobian + both QPs).
    posture_skipped: the lexicographic posture stage was due (stage 1 solved, rest_weight > 0)
        but its answer was not applied (its QP was not solved or failed the KKT check): q_next is
        the stage-1 step (task-optimal, without the posture bias). Counted in the tracking summary.
    """

    q_next: np.ndarray
    dq: np.ndarray
    pressures: np.ndarray | None
    error: np.ndarray
    position_error: float
    orientation_error: float | None
    status: str
    iterations: int
    solve_time: float
    posture_skipped: bool = False

    @property
    def ok(self) -> bool:
        """The QP was solved ("solved" or "recovering")."""
        return self.status == "solved" or self.status == "recovering"


def norm3(a: float, b: float, c: float) -> float:
    """|(a, b, c)| as the C step computes it (csrc/ccik_fastcall.c, norm3), so that both paths
    report the same bits: scaled by the largest entry (no overflow or underflow)."""
    m = max(abs(a), abs(b), abs(c))
    if not (0 < m < math.inf):
        return math.hypot(a, b, c)  # 0, inf or NaN
    a, b, c = a / m, b / m, c / m
    return m * math.sqrt(a * a + b * b + c * c)


class ResolvedRateController:
    """Resolved-rate tip controller over actuator lengths: per step a task QP and a posture QP
    (ccik.control.formulation), then the exact projection onto the limits.

    model: the controller's ccik Model. dt: control period [s].
    Options (defaults in brackets):
      gain K_p [1/s] (0.5/dt: halves the error each step), orientation_gain K_o [= gain];
      position_weight w_p [1.0 /m²], orientation_weight w_o [0.01 /rad²: 1 rad ~ 10 cm];
      damping λ [1e-6 /m²] (bounded steps near singularities; its accuracy cost: formulation),
      rest_weight μ [1e-4 /m²] towards q_rest [robot rest lengths] at posture_gain K_r [0.1 /s];
        the posture never biases the task: secondary ["lexicographic"; or "nullspace",
        "weighted" (the pre-0.2 single QP) for comparison];
      solver ["ccik": compiled C, exact dual active-set QP (solved cold), ~3.5 µs per step from
        Python on octarm (`ccik bench control`); without a C compiler it falls back to "osqp" with one
        warning. "osqp": a persistent OSQP workspace (stage 1; with a compiler refined to the
        exact optimum when there are no sum rows); or any qpsolvers name, e.g. "daqp"];
      solver_options [dict]: backend settings ("osqp": OSQP settings and refine [True];
        "ccik": max_iter [0: ccik_qp's default]);
      time_limit [max(dt, 1 s)]: the step's time budget [s] for the Python backends (every
        qpsolvers name and "osqp"): each solver gets the time left as its own limit where it has one
        (qp.NATIVE_TIME_LIMIT), backends other than daqp and osqp run under a watchdog thread
        (qp.Watchdog: the step returns at the limit, the solve finishing in the background), and
        a task stage not done in time gives status "error" with the fallback step (a posture
        stage: posture_skipped). "ccik" is bounded in iterations instead (microseconds);
      limits [robot_limits(robot)]: a list of ccik.control.limits.Limit;
      constraints: extra Limit objects (e.g. LinearConstraint rows) added to `limits`.
    Requires 0 ≤ K·dt ≤ 1 (no overshoot of the discrete error dynamics).

    Threads: `step` is safe to call from several threads on one controller. The default
    backend's C step (ccik_fastcall) holds the GIL from its first read to its last write; every
    other path holds the controller's lock around its buffers. Steps are
    therefore serialised: for parallel speed use one controller per thread.
    Settings (dt, weights, limits, solver, ...) are fixed once built, and a controller is not
    copied or pickled: build another with the same arguments.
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
        n = self.n = model.n_actuators
        self.dt = dt = positive_number("dt", dt)
        gain = positive_number("gain", options.get("gain", 0.5 / dt), allow_zero=True)
        ogain = positive_number("orientation_gain", options.get("orientation_gain", gain), allow_zero=True)
        for name, k in (("gain", gain), ("orientation_gain", ogain)):
            if k * dt > 1 + 1e-12:
                raise ValueError(f"{name}·dt must be ≤ 1 (got {k * dt:g}): the error would overshoot")
        q_rest = options.get("q_rest")
        q_rest = self.robot.rest_lengths if q_rest is None else self.robot._vector("q_rest", q_rest)
        damping = positive_number("damping", options.get("damping", 1e-6), allow_zero=True)
        rest_weight = positive_number("rest_weight", options.get("rest_weight", 1e-4), allow_zero=True)
        if damping + rest_weight <= 0:
            raise ValueError("damping + rest_weight must be positive (the QP must be strictly convex)")
        if damping < MIN_EXACT_DAMPING:
            warnings.warn(f"damping = {damping:g} /m² is below {MIN_EXACT_DAMPING:g}: the task QP is ill-conditioned in "
                          "the arm's redundant directions, so δq there is determined only to ~1e-16/damping of "
                          "its size (up to ~1e-7 m at damping 1e-10; the tip motion is not affected): 'solved' "
                          "means solved to that precision; the default 1e-6 keeps it < 1e-9 m",
                          RuntimeWarning, stacklevel=2)
        secondary = options.get("secondary", "lexicographic")
        if secondary not in ("lexicographic", "nullspace", "weighted"):
            raise ValueError(f"secondary must be 'lexicographic', 'nullspace' or 'weighted', got {secondary!r}")
        self.secondary = secondary
        pgain = positive_number("posture_gain", options.get("posture_gain", 0.1), allow_zero=True)
        if pgain * dt > 1 + 1e-12:
            given = "posture_gain" in options
            raise ValueError(
                f"dt = {dt:g} s is too long for posture_gain = {pgain:g} /s{'' if given else ' (the default)'}: "
                f"posture_gain·dt = {pgain * dt:g} must be ≤ 1 (the posture stage would overshoot q_rest); "
                f"use dt ≤ {1 / pgain:g} s or pass posture_gain={1 / dt:.3g} (≤ 1/dt)")
        self.weights = Weights(gain, ogain, positive_number("position_weight", options.get("position_weight", 1.0)),
                               positive_number("orientation_weight", options.get("orientation_weight", 0.01)),
                               damping, rest_weight, np.array(q_rest, dtype=float), pgain)
        limits = options.get("limits")
        limits = robot_limits(self.robot) if limits is None else list(limits)
        extra = options.get("constraints") or []
        extra = [extra] if isinstance(extra, Limit) else list(extra)
        # tasks= or configuration-dependent limits (ccik.control.assemble): the stage driver
        # (ccik.control.stages) replaces `step`; without them nothing below changes.
        tasks = options.get("tasks")
        climits = [c for c in extra if not isinstance(c, Limit)]
        extra = [c for c in extra if isinstance(c, Limit)]
        self.limits = LimitSet(limits + extra, n, dt)
        L = self.limits
        half = np.minimum(L.rate_hi, -L.rate_lo)
        span = L.pos_hi - L.pos_lo
        # Scale: the rate box half-width, else the length span, else 1 m; capped to [1e-9, 1] m
        # so that a huge rate limit (1e10 m/s) does not make the scaled box degenerate.
        scale = np.where(np.isfinite(half), half, np.where(np.isfinite(span), span, 1.0))
        scale = np.where(scale > 0, scale, 1.0)
        self.scale = np.clip(scale, 1e-9, np.maximum(np.where(np.isfinite(span), span, 1.0), 1e-9))
        tl = options.get("time_limit")
        self.time_limit = max(dt, 1.0) if tl is None else positive_number("time_limit", tl, unit="s")
        solver = options.get("solver", "ccik")
        sopts = dict(options.get("solver_options") or {})
        if not isinstance(solver, str):
            raise ValueError(f"solver must be a name (str), got {solver!r}")
        self._pressure = None
        affine = None
        if self.robot.has_pressure.all():
            maps = self.robot.actuators  # per muscle
            if all(a.is_affine for a in maps):
                g = np.array([a.gain for a in maps])
                self._p0 = np.array([a.reference_pressure for a in maps])
                self._L0 = self.robot.rest_lengths.copy()
                self._inv_gain = 1.0 / g
                self._pressure = self._affine_pressures
                affine = (self._p0, self._inv_gain, self._L0)
            else:
                # states outside the limits (recovery) have pressures outside theirs: extrapolate
                self._pressure = lambda q: self.robot.pressures_from_lengths(q, allow_outside_limits=True)
        self._lock = threading.Lock()
        self._native = self._fast_workspace = None
        self._rates_in_c = False
        if solver == "ccik":
            from .native import CompiledStep, load_library

            lib = load_library() if model._kernels is not None else None
            if lib is None:
                if not _warned_no_compiler:
                    _warned_no_compiler.append(True)
                    warnings.warn("ccik: no C compiler for the compiled controller step; using solver='osqp' "
                                  "(about 1 ms per step instead of ~3 µs)",
                                  RuntimeWarning, stacklevel=2)
                solver = "osqp"
                sopts = {}
            else:
                max_iter = positive_number("solver_options['max_iter']", sopts.pop("max_iter", 0), integer=True,
                                           allow_zero=True)
                if max_iter > 10**6:
                    raise ValueError(f"solver_options['max_iter'] must be at most 1000000 (0: ccik_qp's default), "
                                     f"got {max_iter}")
                if sopts:
                    raise ValueError(f"unknown solver option(s) for 'ccik': {', '.join(sorted(sopts))}")
                maps = None
                if COMPILE_ACTUATOR_MAPS and (L.dynamic or (self._pressure is not None and affine is None)):
                    from .native import compiled_maps

                    maps = compiled_maps(self.robot, L, dt)

                def workspace():
                    return CompiledStep(lib, model, self.weights, L, self.scale, dt, secondary, max_iter, affine, maps)

                self._native = workspace()
                c_pressures = affine is not None or (maps is not None and maps["pressures"])
                self._n_native_p = self._pressure is not None and not c_pressures
                self._rates_in_c = maps is not None and maps["dyn_rate"]
                self._install_fast_step(lib, workspace, c_pressures)
        self.solver = solver
        self.backend = None
        self._fused = None
        if self._native is None:
            stage1_weights = self.weights if secondary == "weighted" else replace(self.weights, rest_weight=0.0)
            self._stage1_weights = stage1_weights
            refine = bool(sopts.pop("refine", True)) if solver == "osqp" else False
            if solver == "osqp":
                finite = bool(np.all(np.isfinite(np.minimum(L.rate_hi, L.pos_hi - L.pos_lo))) and not L.dynamic)
                sopts.setdefault("time_limit", self.time_limit)
                self.backend = OSQPWorkspace(n, L.S, L.C, self.scale, finite_box=finite, **sopts)
                if secondary != "nullspace":
                    self._fused = make_loader(self.backend, stage1_weights, L, dt)
                if refine and getattr(self._fused, "can_refine", False):
                    self.backend.refine = self._fused.refine
                self._posture_backend = None
                try:
                    # Tight tolerances (certify then polishes): with OSQP's defaults (1e-3) its posture answer
                    # never passed the KKT check, so the posture stage was never applied.
                    self._posture_backend = QpsolversBackend("osqp", n, self.scale, self.time_limit, **OSQP_EXACT)
                except (ValueError, ImportError):  # pragma: no cover - qpsolvers without osqp
                    pass
            else:
                self.backend = QpsolversBackend(solver, n, self.scale, self.time_limit, **sopts)
                self._posture_backend = self.backend
        self._no_groups = not L.groups
        if tasks is not None or climits:
            from .native import load_library
            from .stages import StageController
            from .tasks import Posture, TipPosition

            if tasks is None:
                tasks = [TipPosition(weight=self.weights.position_weight),
                         Posture(self.weights.q_rest, self.weights.rest_weight, self.weights.posture_gain)]
            self._stages = StageController(self, tasks, climits, load_library() if model._kernels is not None else None)
            self.step = self._stages.step
        self._dynamic = bool(L.dynamic) and not self._rates_in_c  # rate box rewritten from Python per step
        # The settings' arrays too are fixed (the compiled step holds its own copies: an edit in
        # place would change the Python backends only).
        for a in (self.scale, self.weights.q_rest, L.pos_lo, L.pos_hi, L.rate_lo, L.rate_hi, L.S, L.b, L.C, L.c_lo,
                  L.c_hi):
            a.setflags(write=False)
        self._built = True

    # Settings are read-only once built: the compiled step baked them in (a changed dt would be
    # ignored by it while the Python path used it). Build a new controller to change one.
    _READ_ONLY = frozenset({"model", "robot", "n", "dt", "weights", "limits", "scale", "solver", "secondary",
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

    def _install_fast_step(self, lib, workspace, has_pressure: bool) -> None:
        """With the ccik_fastcall extension, the instance's `step` is its C method (csrc/ccik_fastcall.c,
        Stepper): a step from a float64 (n,) q towards a (3,) position or a Reference, without a
        measured tip pose, that ends "solved" inside the limits is one C call (no Python frame,
        ~2 µs less than the code in `step`). Every other call goes to `step` below with its
        arguments; that path keeps its own workspace, under the lock. Not used with dynamic rate
        limits the C step does not compute itself (user Limit subclasses), pressures it does not
        compute, or a subclass that overrides `step`."""
        if (self.limits.dynamic and not self._rates_in_c) or self._n_native_p \
                or type(self).step is not ResolvedRateController.step:
            return
        fast = load_fastcall()
        if fast is None:
            return
        ws = self._fast_workspace = workspace()
        call = ctypes.cast(lib.ccik_rr_call, ctypes.c_void_p).value
        # the bound class method, strong (the Stepper supports GC, so the cycle is collected)
        fallback = ResolvedRateController.step.__get__(self)
        stepper = fast.stepper(call, ctypes.addressof(ws.args), ws.q.ctypes.data, ws.ref.ctypes.data,
                               ws.out.ctypes.data, ws.info.ctypes.data, self.n, has_pressure, ws, ControlStep,
                               tuple(f.name for f in fields(ControlStep)), Reference, fallback)
        self.step = stepper.step

    # ------------------------------------------------------------------------------------
    def qp(self, q, reference, tip_pose=None) -> QP:
        """Stage 1 (the task QP) this controller would solve at q (formulation.build_qp)."""
        q = self._check_q(q)
        ref = as_reference(reference)
        T, J = self.model.fk_jacobian(q, allow_outside_limits=True)
        if tip_pose is not None:
            T = self._check_pose(tip_pose)
        ref = saturate_reference(T, J, ref, self.weights, self.limits.delta_bounds(q), self.dt)
        qp = build_qp(q, T, J, ref, self.weights, self.limits, self.dt, self.secondary)
        qp.error = task_error(T, as_reference(reference))
        return qp

    def reset(self) -> None:
        """Forget the warm-start state (the compiled step solves each QP cold anyway; OSQP's
        workspace starts cold at the next step)."""
        with self._lock:
            if self._native is not None:
                self._native.reset()
            if self._fast_workspace is not None:
                self._fast_workspace.reset()

    def step(self, q, reference, tip_pose=None) -> ControlStep:
        """One control step from actuator lengths q [m] towards `reference` (a Reference, a
        position (3,) or a pose (4, 4)). tip_pose: a measured tip pose (4, 4) to use for the
        error instead of the model's FK (the Jacobian still comes from the model).

        Raises ValueError at once for NaN/inf or misshapen input (a Reference is checked when it
        is built; arrays of one changed to NaN afterwards give status "error"); otherwise never
        raises: a QP or model failure gives a fallback step and a status (ControlStep)."""
        if type(q) is not np.ndarray or q.dtype != np.float64 or q.shape != (self.n,):
            q = self._check_q(q)
        nat = self._native
        # A plain position (3,) array skips building a Reference (~3 µs of validation) when its
        # entries are finite (a NaN or inf sum sends it through as_reference, which raises).
        if (nat is not None and type(reference) is np.ndarray and reference.shape == (3,)
                and reference.dtype == np.float64 and math.isfinite(sum(reference.tolist()))):
            ref = None
        else:
            ref = reference if type(reference) is Reference else as_reference(reference)
        T_meas = None if tip_pose is None else self._check_pose(tip_pose)
        if nat is None:
            self._check_q(q)
            with self._lock:
                return self._step_python(q, ref, T_meas)
        # The compiled step, inline (each Python call layer costs ~0.2 µs here).
        n = self.n
        pose = ref is not None and ref.orientation is not None
        # `a[...] = b` is the cheapest copy into a preallocated buffer from Python (~0.08 µs).
        with self._lock:
            nat.q[...] = q
            if self._dynamic:
                nat.rate_lo[...], nat.rate_hi[...] = self.limits.rate_bounds(q)
            if ref is None:
                nat.ref_p[...] = reference
                nat.ref_v[...] = 0.0
            else:
                nat.ref_p[...] = ref.position
                nat.ref_v[...] = ref.velocity
            if pose:
                nat.ref_R[...] = ref.orientation
                nat.ref_w[...] = ref.angular_velocity
            t0 = time.perf_counter()
            if T_meas is None:
                rc = nat.run_pose() if pose else nat.run_position()
            else:
                nat.T_meas[...] = T_meas
                rc = nat.run_pose_meas() if pose else nat.run_position_meas()
            solve_time = time.perf_counter() - t0
            out = nat.out.copy()
            info = nat.info.tolist()
        if rc < 0:
            self._check_q(q)  # raises the specific message
            raise ValueError(f"q must be finite positive actuator lengths [m], got {q.tolist()}")
        if (rc != 0 or info[1] & 1) and self._gross(q):
            return self._rescue(q, ref, pose)
        status = "recovering" if rc == 0 and info[1] & 1 else _NATIVE_STATUS[rc]
        p = None
        if self._pressure is not None:
            p = self._pressure(out[:n]) if self._n_native_p else out[2 * n:3 * n]
        if rc == 4:
            err = np.full(6 if pose else 3, np.nan)
            return ControlStep(out[:n], out[n:2 * n], p, err, math.nan, math.nan if pose else None, status, 0,
                               solve_time)
        if pose:
            err = out[3 * n:3 * n + 6]
            e0, e1, e2, e3, e4, e5 = err.tolist()
            return ControlStep(out[:n], out[n:2 * n], p, err, norm3(e0, e1, e2), norm3(e3, e4, e5),
                               status, info[2], solve_time, bool(info[1] & 2))
        err = out[3 * n:3 * n + 3]
        e0, e1, e2 = err.tolist()
        return ControlStep(out[:n], out[n:2 * n], p, err, norm3(e0, e1, e2), None, status, info[2], solve_time,
                           bool(info[1] & 2))

    def _outside(self, q) -> bool:
        L = self.limits
        if np.any(q < L.pos_lo - OUTSIDE_TOL) or np.any(q > L.pos_hi + OUTSIDE_TOL):
            return True
        if L.S.shape[0] and np.any(np.abs(L.S @ q - L.b) > OUTSIDE_TOL):
            return True
        if L.C.shape[0]:
            Cq = L.C @ q
            return bool(np.any(Cq < L.c_lo - OUTSIDE_TOL) or np.any(Cq > L.c_hi + OUTSIDE_TOL))
        return False

    def _gross(self, q) -> bool:
        """q lies more than one length span outside a length limit: not a drift to recover from
        at the rate limits (e.g. q = 1e200 m)."""
        L = self.limits
        span = L.pos_hi - L.pos_lo
        return bool(np.any(q < L.pos_lo - span) or np.any(q > L.pos_hi + span))

    def _rescue(self, q, ref, pose) -> ControlStep:
        """Status "error" from a grossly outside state: q_next = q clipped to the length limits,
        then projected onto the sums (the rate limits cannot apply: no rate-limited step reaches
        the limits), so that q_next is within every position limit."""
        L = self.limits
        box = np.vstack([L.pos_lo, L.pos_hi])
        x = np.minimum(np.maximum(q, box[0]), box[1])
        if L.groups:
            x = project(x, box, L.groups, L.b)
        n_err = 6 if pose else 3
        p = self._pressure(x) if self._pressure is not None else None
        return ControlStep(x, x - q, p, np.full(n_err, np.nan), math.nan, math.nan if pose else None, "error", 0, 0.0)

    def _step_python(self, q, ref, T_meas) -> ControlStep:
        deadline = time.perf_counter() + self.time_limit
        if self._gross(q):
            return self._rescue(q, ref, ref.orientation is not None)
        try:
            T, J = self.model.fk_jacobian(q, allow_outside_limits=True)
            ok = bool(np.isfinite(T).all() and np.isfinite(J).all())
        except (SingularConfigurationError, ValueError, ArithmeticError):
            ok = False
        L = self.limits
        t0 = time.perf_counter()
        error = None
        skipped = False
        if ok:
            Tu = T if T_meas is None else T_meas
            try:
                err0 = error = task_error(Tu, ref)
                if not np.all(np.isfinite(err0)):
                    raise ValueError("non-finite task error")
                if T_meas is not None:
                    # The task in a frame at the measured tip (errors and J are translation-free):
                    # a tip measured far away (1e300 m) would otherwise round T_p + f·e back to T_p
                    # and lose the saturated step the compiled backend takes.
                    Tu = Tu.copy()
                    ref = Reference(ref.position - Tu[:3, 3], ref.orientation, ref.velocity, ref.angular_velocity)
                    Tu[:3, 3] = 0.0
                ref = saturate_reference(Tu, J, ref, self.weights, L.delta_bounds(q), self.dt)
                if self._fused is not None:
                    box, targets, error = self._fused.load(q, Tu, J, ref)
                    box = box.copy()
                    dq, status, iters = self.backend.run()
                    task = None
                else:
                    task = build_qp(q, Tu, J, ref, self.weights, L, self.dt, self.secondary)
                    dq, status, iters = self._solve(self.backend, task, deadline)
                    box, targets, error = task.box, task.t, task.error
                if time.perf_counter() > deadline:  # whatever the backend's own limit did
                    status = "error"
                if status == "solved" and self.solver == "osqp":
                    # OSQP's own "solved" is within its tolerances only: certify it (qp.certify;
                    # its active set solved exactly, or a bound on the distance to the optimum).
                    if task is None:
                        task = build_qp(q, Tu, J, ref, self.weights, L, self.dt, self.secondary)
                    x, _ = certify(*scaled_problem(task, self.scale), dq / self.scale, self.scale)
                    if x is None:
                        status = "inaccurate"
                    else:
                        dq = x * self.scale
                if status in ("inaccurate", "max_iter", "infeasible") and self.solver == "osqp" \
                        and self._posture_backend is not None:
                    # The persistent workspace (loose tolerances, for speed) did not reach the
                    # optimum (typical with sum rows, e.g. tdcr2), or called a feasible recovery
                    # step infeasible (its own detection, no proof): one cold solve at tight
                    # tolerances, certified like every qpsolvers answer ("infeasible" only when
                    # an LP proves it).
                    if task is None:
                        task = build_qp(q, Tu, J, ref, self.weights, L, self.dt, self.secondary)
                    dq_r, st_r, it_r = self._posture_backend.solve(task, deadline=deadline)
                    iters += it_r
                    if st_r == "solved" or status == "infeasible":
                        dq, status = dq_r, st_r
                if status == "solved" and self.secondary == "lexicographic" and self.weights.rest_weight > 0 \
                        and self._posture_backend is not None:
                    if task is None:
                        task = build_qp(q, Tu, J, ref, self.weights, L, self.dt, self.secondary)
                    dq2, st2, it2 = self._posture_backend.solve(posture_qp(q, task, dq, self.weights, self.dt),
                                                                guess=dq, deadline=deadline)
                    iters += it2
                    if st2 == "solved":
                        dq = dq2
                    else:
                        skipped = True
                elif status == "solved" and self.secondary == "lexicographic" and self.weights.rest_weight > 0:
                    skipped = True
                error = err0
            except (FloatingPointError, ValueError, ArithmeticError, np.linalg.LinAlgError):
                ok = False
        solve_time = time.perf_counter() - t0
        if not ok or error is None:
            box = L.delta_bounds(q).copy()
            targets = L.sum_targets(q, box) if L.S.shape[0] else L.b
            status = "error" if error is not None else "model_error"
            if error is None:
                error = np.full(3 if ref.orientation is None else 6, np.nan)
            dq, iters = np.zeros(self.n), 0
        if status in FALLBACK_STATUSES or not np.all(np.isfinite(dq)):
            dq = np.zeros(self.n)
            status = status if status in FALLBACK_STATUSES else "error"
        if self._no_groups:
            dq = np.minimum(np.maximum(dq, box[0]), box[1])
        else:
            dq = project(dq, box, L.groups, targets)
        if status == "solved" and self._outside(q):
            status = "recovering"
        q_next = q + dq
        e = error.tolist()
        pe = norm3(e[0], e[1], e[2])
        oe = norm3(e[3], e[4], e[5]) if len(e) == 6 else None
        p = self._pressure(q_next) if self._pressure is not None else None
        return ControlStep(q_next, dq, p, error, pe, oe, status, int(iters), solve_time, skipped)

    @staticmethod
    def _solve(backend, task, deadline):
        if isinstance(backend, QpsolversBackend):
            return backend.solve(task, deadline=deadline)
        return backend.solve(task)  # OSQPWorkspace: OSQP's own time limit (setting time_limit)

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
            q = real_array(q, "q (actuator lengths [m])")
        if q.shape != (self.n,):
            raise ValueError(f"q must have shape ({self.n},), got {q.shape}")
        # min > 0 is False for −inf, and the sum is non-finite for any NaN or ±inf (or on
        # overflow of huge finite lengths: then the exact test decides); on a 9-list in Python
        # both beat numpy's reductions (~0.3 µs against ~1.5 µs).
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
