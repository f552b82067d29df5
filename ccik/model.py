"""`make_model`: a forward model bound to a robot's geometry, with fast numeric evaluation.

Units: actuator lengths q [m], ordered section by section (m_i per section, 3 by default);
poses are 4×4 homogeneous transforms of the tip frame in the robot's base frame [m].
"""

from __future__ import annotations

import ctypes
import math
import threading
from functools import partial

import casadi as ca
import numpy as np

from .compiled import Kernels, load_fastcall, load_kernels
from .errors import SingularConfigurationError
from .inputs import real_array
from .models import MODELS
from .models.chain import Kind, SymbolicKinematics, build
from .robot import Robot, consistency_tolerances, equality_violation, section_row_tolerance
from .units import thousandfold_hint

MODEL_NAMES = tuple(MODELS)  # the seed's four constant-curvature models
ROD_MODEL = "cosserat"
ALL_MODEL_NAMES = MODEL_NAMES + (ROD_MODEL,)
# m: the per-call fast path takes lengths whose inextensible sums are exact to this; anything
# else goes through the full (Python) input checks, which decide.
FAST_SUM_TOL = 1e-12

_FLOAT64 = np.dtype(np.float64)
SUM_TOL = 1e-9  # [m]: how far l1 + l2 + l3 of an inextensible section may be from 3·L0 (rounding)
LIMIT_TOL = 1e-7  # [m]: how far a length may be outside its limits (rounding: a clamped solver's q, float32 input)


# name -> factory(robot, **options) for models that are not a chain of ccik.models arcs. They
# register themselves (register_model), so that this module imports none of them.
_FACTORIES: dict = {}


def register_model(name: str, factory) -> None:
    """Make `make_model(robot, name, **options)` call `factory(robot, **options)`."""
    if name in MODELS:
        raise ValueError(f"model name {name!r} is one of the constant-curvature models")
    _FACTORIES[name] = factory


def make_model(robot: Robot, name: str, **options) -> "Model":
    """Forward model `name` ("jones", "godage", "allen", "walker_frazelle") of `robot`.

    Options: godage `order` (Taylor degree N, default 9) and `form` ("horner", default, or
    "shape_matrix"); walker_frazelle `span` (interpolation span [rad], default π/3, or "paper"
    for the seed's printed eq. 15); jones `arc_length` ("auto": n-disk arc length with arcsin
    for sections with spacer disks, default; "sin": the seed's printed eq. 2; or "mean").
    "cosserat" is the static rod under its weight and a tip force (ccik/models/cosserat.py):
    bending_stiffness [N·m²], linear_weight [N/m of rest length], torsional_stiffness [N·m²],
    gravity_direction, tip_force [N] (base frame), nodes.
    """
    if name in _FACTORIES:  # a model outside the chain of arcs (the rod: ccik/rod_model.py)
        if not isinstance(robot, Robot):
            raise ValueError(f"robot must be a ccik.Robot, got {type(robot).__name__}")
        return _FACTORIES[name](robot, **options)
    if name == ROD_MODEL:  # its module registers it on import (ccik/__init__.py imports it)
        raise RuntimeError("the rod model is not registered: import ccik.rod_model")
    kind = model_kind(robot, name, options)
    module = MODELS[name]
    if hasattr(module, "check_robot"):  # a per-robot accuracy check (Godage's series), once here
        module.check_robot(robot, set(options), **dict(kind.options))
    return Model(robot, kind)


def model_kind(robot: Robot, name: str, options: dict) -> Kind:
    """The symbolic model's Kind for `robot`, with the name and options checked; compiles nothing."""
    if not isinstance(robot, Robot):
        raise ValueError(f"robot must be a ccik.Robot, got {type(robot).__name__}")
    if name not in MODELS:
        raise ValueError(f"unknown model name {name!r}; choose one of {', '.join(ALL_MODEL_NAMES)}")
    module = MODELS[name]
    unknown = set(options) - set(module.OPTIONS)
    if unknown:
        allowed = ", ".join(module.OPTIONS) or "none"
        raise ValueError(f"unknown option(s) {', '.join(sorted(unknown))} for model {name!r} (allowed: {allowed})")
    resolved = {**module.OPTIONS, **options}
    module.check_options(**resolved)
    P = robot.model_map
    if P is not None and hasattr(module, "check_layout"):
        module.check_layout(robot)
    return Kind(name, tuple(sorted(resolved.items())), robot.n_sections,
                None if P is None else tuple(tuple(float(v) for v in row) for row in P))


def _rebuild_model(robot: Robot, name: str, options: tuple) -> "Model":
    return make_model(robot, name, **dict(options))


class Model:
    """A forward model of one robot. Cheap to create once its kind (model, options, section
    count) has been compiled. Thread-safe: threads may share one model (the per-call fast path
    has no shared state; the checked path locks its evaluation buffers).
    """

    # Each section's backbone is a constant-curvature arc (Godage's series: to ~1e-9 m), which
    # the obstacle limit's sagitta bound between samples assumes.
    sections_are_arcs = True

    def __init__(self, robot: Robot, kind: Kind, compiled: bool = True):
        """compiled=False: CasADi's virtual machine even where a C compiler exists (the
        no-compiler fallback, for comparisons)."""
        self.robot = robot
        self.name = kind.model
        self.options = dict(kind.options)
        self.kind = kind
        self.n_actuators = robot.n_actuators
        self.singular_model = kind.model in MODELS and MODELS[kind.model].SINGULAR
        self.symbolic: SymbolicKinematics = self._symbolic(kind)
        self.geometry = np.ascontiguousarray(self._parameter_vector(robot), dtype=float)
        self._kernels: Kernels | None = load_kernels(self.symbolic) if compiled else None
        n = self.n_actuators
        self._shape = (n,)
        self._q = np.zeros(n)
        self._T = np.zeros((4, 4))
        self._J = np.zeros((6, n))
        # Guards _q/_T/_J (and the VM's work buffers) on the checked path: ctypes releases the
        # GIL during the call, so threads sharing a model would otherwise mix their buffers.
        self._buffer_lock = threading.Lock()
        ptr = lambda a: ctypes.c_void_p(a.ctypes.data)  # noqa: E731
        self._q_ptr, self._g_ptr, self._T_ptr, self._J_ptr = ptr(self._q), ptr(self.geometry), ptr(self._T), ptr(self._J)
        self._function: ca.Function | None = None
        # (first actuator index, 3·L0) of each inextensible section: its lengths must sum to 3·L0.
        # A robot of another layout (m ≠ 3, angles, radii, routing) has general equality rows
        # (Robot.sum_constraints) instead, checked to SUM_TOL; _sums is then empty.
        self._sums = tuple((3 * i, 3.0 * s.rest_length) for i, s in enumerate(robot.sections)
                           if not s.extensible) if robot.standard_layout else ()
        self._rows = None if robot.standard_layout else robot.sum_constraints()
        if self._rows is not None:
            # per row [m]: the section's tolerance (within which the lengths' least-squares
            # projection is evaluated), for its arc length and its consistency rows
            # an arc-length row is m·(row s_i of X)·q = m·L0: m times the section's tolerance
            arc = [s.m * section_row_tolerance(robot, i, SUM_TOL) for i, s in enumerate(robot.sections)
                   if not s.extensible]
            self._row_tol = np.concatenate([np.array(arc, dtype=float), consistency_tolerances(robot, SUM_TOL)])
        # [lo, hi] per length [m]: the robot's length limits and the images of its pressure limits
        # (Robot.check_lengths' bounds), widened by LIMIT_TOL; the C fast path reads this array.
        self._limits = np.ascontiguousarray(robot.feasible_length_bounds + np.array([-LIMIT_TOL, LIMIT_TOL]))
        self._limits.setflags(write=False)
        self._lo, self._hi = self._limits[:, 0].tolist(), self._limits[:, 1].tolist()
        # Zero-argument evaluators on the fixed buffers, for the checked (slow) path.
        if self._kernels is not None:
            # Closures rather than functools.partial: partial defeats ctypes' fast call path.
            c_fk, c_fkj = self._kernels.fk, self._kernels.fk_jacobian
            qp, gp, tp, jp = self._q_ptr, self._g_ptr, self._T_ptr, self._J_ptr
            self._eval_fk = lambda: c_fk(qp, gp, tp)
            self._eval_fkj = lambda: c_fkj(qp, gp, tp, jp)
            self.backend = "compiled"
        else:
            # No compiler: CasADi's virtual machine through FunctionBuffer, which evaluates on
            # these buffers in place (no DM conversion; faster than a plain CasADi call).
            self._vm_buffers = []
            for f, outs in ((self.symbolic.fk_rowmajor, (self._T,)), (self.symbolic.fk_jacobian, (self._T, self._J))):
                buf, ev = f.buffer()
                buf.set_arg(0, memoryview(self._q))
                buf.set_arg(1, memoryview(self.geometry))
                for i, out in enumerate(outs):
                    buf.set_res(i, memoryview(out))
                self._vm_buffers.append((buf, ev))
            self._eval_fk = partial(self._vm_eval, jacobian=False)
            self._eval_fkj = partial(self._vm_eval, jacobian=True)
            self.backend = "casadi-vm"
        # Per-call path: the ccik_fastcall extension (one C call from Python), else the checked path.
        self._fk_call, self._fkj_call = self._fk_checked, self._fk_jacobian_checked
        # The C fast path checks sums of three consecutive lengths only: other layouts take the checked path.
        fast = load_fastcall() if self._kernels is not None and robot.standard_layout else None
        if fast is not None:
            A, b = robot.sum_constraints()
            first = tuple(int(np.flatnonzero(row)[0]) for row in A)
            ev = fast.evaluator(ctypes.cast(self._kernels.fk, ctypes.c_void_p).value,
                                ctypes.cast(self._kernels.fk_jacobian, ctypes.c_void_p).value,
                                self.geometry, n, first, tuple(float(v) for v in b), FAST_SUM_TOL,
                                # strong: a saved m.fk keeps its model alive (the cycle
                                # model ↔ evaluator is collected; the Evaluator supports GC)
                                self._fk_checked, self._fk_jacobian_checked, self._limits)
            self._fk_call, self._fkj_call = ev.fk, ev.fk_jacobian
            # The bound C methods themselves, so that a call has no Python frame (the class
            # methods below document them and are the same functions otherwise).
            self.fk, self.fk_jacobian = ev.fk, ev.fk_jacobian
            self.backend = "compiled+fastcall"

    def _symbolic(self, kind: Kind) -> SymbolicKinematics:
        return build(kind)

    def _parameter_vector(self, robot: Robot) -> np.ndarray:
        """The symbolic functions' second argument: the geometry (rod models add mechanics)."""
        return robot.geometry

    def __repr__(self):
        opts = ", ".join(f"{k}={v!r}" for k, v in self.options.items())
        return f"Model({self.name!r}, robot={self.robot.name!r}{', ' + opts if opts else ''})"

    # --- symbolic access ---------------------------------------------------------------
    @property
    def function(self) -> ca.Function:
        """CasADi Function actuator_lengths (n,) → tip_pose (4×4), geometry fixed to this robot."""
        if self._function is None:
            q = ca.MX.sym("actuator_lengths", self.n_actuators)
            self._function = ca.Function(
                f"fk_{self.name}", [q], [self.symbolic.fk(q, self.geometry)], ["actuator_lengths"], ["tip_pose"]
            )
        return self._function

    @property
    def parametric_function(self) -> ca.Function:
        """CasADi Function (actuator_lengths, geometry) → tip_pose; geometry is
        (rest_length, radius, offset, n_disks) per section, for derivatives with respect to it."""
        return self.symbolic.fk

    # --- numeric evaluation ------------------------------------------------------------
    # Every entry point takes its lengths through `_load` (one evaluation) or `_validated`
    # (arrays): real numbers of the right shape, finite and positive, or a ValueError naming
    # `actuator_lengths`. Unless allow_outside_limits=True, every entry point (fk, fk_jacobian,
    # jacobian, the batches, backbone, section_transforms) also refuses lengths outside the
    # robot's limits as Robot.check_lengths does (length limits and the images of the pressure
    # limits, to within LIMIT_TOL; an inextensible section's sum l1 + l2 + l3 = 3·L0 to within
    # SUM_TOL), with a hint when the values look 1000× off (mm given as m). Internal callers
    # that evaluate off the limits on purpose (solvers' inner loops, stability studies, sampling)
    # pass allow_outside_limits=True.
    # With the ccik_fastcall extension, the instance's fk / fk_jacobian are its C methods: a call
    # fk(q) or fk(q, allow_outside_limits=True/False) with a float64 (n,) array that meets the
    # limits (or with True) is one C call; every other call goes to _fk_checked /
    # _fk_jacobian_checked with its arguments.
    def fk(self, actuator_lengths, allow_outside_limits: bool = False) -> np.ndarray:
        """Tip pose (4, 4) for actuator lengths (n,) [m], base frame. Lengths must be finite and
        positive, and within the robot's limits (length, pressure, inextensible sums) unless
        allow_outside_limits."""
        return self._fk_checked(actuator_lengths, allow_outside_limits)

    def _fk_checked(self, actuator_lengths, allow_outside_limits: bool = False) -> np.ndarray:
        with self._buffer_lock:
            self._evaluate_checked(actuator_lengths, allow_outside_limits)
            return self._T.copy()

    def jacobian(self, actuator_lengths, allow_outside_limits: bool = False) -> np.ndarray:
        """(6, n): rows 0–2 ∂p/∂q, rows 3–5 ω with Ṙ = [ω]×R, base frame. Raises
        SingularConfigurationError where the model's published Jacobian is not finite; lengths
        outside the limits are refused as by fk unless allow_outside_limits."""
        if allow_outside_limits:
            return self.fk_jacobian(actuator_lengths, allow_outside_limits=True)[1]
        return self.fk_jacobian(actuator_lengths)[1]  # (one positional argument: the C path)

    def fk_jacobian(self, actuator_lengths, allow_outside_limits: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """(tip pose (4, 4), Jacobian (6, n)) in one evaluation; the lengths' rules as fk's
        (solvers that step off a sum, e.g. the controller recovering, pass allow_outside_limits)."""
        return self._fkj_call(actuator_lengths, allow_outside_limits)

    def _fk_jacobian_checked(self, actuator_lengths, allow_outside_limits: bool = False) -> tuple[np.ndarray, np.ndarray]:
        with self._buffer_lock:
            self._evaluate_checked(actuator_lengths, allow_outside_limits, jacobian=True)
            return self._T.copy(), self._J.copy()

    def fk_batch(self, actuator_lengths, allow_outside_limits: bool = False) -> np.ndarray:
        """Tip poses (N, 4, 4) for actuator lengths (N, n) [m], evaluated in C without a Python loop."""
        if self._kernels is None:
            Q = self._batch_lengths(actuator_lengths)
            self._check_batch_limits(Q, allow_outside_limits)
            N = Q.shape[0]
            out = np.empty((N, 4, 4))
            if N:
                flat = self.symbolic.fk_jacobian.map(N, "serial")
                out[:] = np.array(flat(Q.T, self.geometry)[0]).T.reshape(N, 4, 4)
            bad = np.flatnonzero(~np.isfinite(out).all(axis=(1, 2)))
            row = int(bad[0]) if bad.size else -1
        else:
            Q = self._batch_array(actuator_lengths)
            self._check_batch_limits(Q, allow_outside_limits)
            N = Q.shape[0]
            out = np.empty((N, 4, 4))
            # the C loop checks every row (lengths finite and positive, pose finite) as fk does
            row = int(self._kernels.fk_batch_checked(N, Q.ctypes.data, self.geometry.ctypes.data, out.ctypes.data))
        if row >= 0:
            self._batch_lengths(Q)  # names the bad entry (row, column) when it is an input
            self._fk_checked(Q[row], allow_outside_limits=True)  # else raises the specific error for that row
            raise SingularConfigurationError(self.name, -1, f"row {row} of the batch")  # pragma: no cover
        return out

    def _check_batch_limits(self, Q: np.ndarray, allow_outside_limits: bool):
        if allow_outside_limits or not Q.size:
            return
        outside = (Q < self._limits[:, 0]) | (Q > self._limits[:, 1])  # NaN: neither (reported later)
        if outside.any():
            row = int(np.flatnonzero(outside.any(axis=1))[0])
            self._check_limits(Q[row], where=f"actuator_lengths[{row}]")
        for start, target in self._sums:
            off = np.abs(Q[:, start:start + 3].sum(axis=1) - target)
            if np.nanmax(off, initial=0.0) > SUM_TOL:
                row = int(np.nanargmax(off))
                self._check_limits(Q[row], where=f"actuator_lengths[{row}]")
        if self._rows is not None and self._rows[0].shape[0]:
            A, b = self._rows
            off = (np.abs(Q @ A.T - b) / self._row_tol).max(axis=1)
            if np.nanmax(off, initial=0.0) > 1.0:
                row = int(np.nanargmax(off))
                self._check_limits(Q[row], where=f"actuator_lengths[{row}]")

    _check_batch_sums = _check_batch_limits  # the name ccik.batch's one up-front check calls

    def fk_jacobian_batch(self, actuator_lengths, allow_outside_limits: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Tip poses (N, 4, 4) and Jacobians (N, 6, n) for actuator lengths (N, n) [m], in C
        without a Python loop. A row where the model is not defined raises as fk_jacobian would;
        rows off an inextensible sum are refused as by fk_batch unless allow_outside_limits."""
        Q = self._batch_lengths(actuator_lengths)
        self._check_batch_limits(Q, allow_outside_limits)
        N, n = Q.shape[0], self.n_actuators
        T, J = np.empty((N, 4, 4)), np.empty((N, 6, n))
        if N == 0:
            return T, J
        if self._kernels is not None:
            rc = np.zeros(N, dtype=np.intc)
            self._kernels.fk_jacobian_batch(N, Q.ctypes.data, self.geometry.ctypes.data, T.ctypes.data,
                                            J.ctypes.data, rc.ctypes.data)
            bad = np.flatnonzero(rc)
        else:
            Tm, Jm = self.symbolic.fk_jacobian.map(N, "serial")(Q.T, self.geometry)
            T[:] = np.array(Tm).T.reshape(N, 4, 4)
            J[:] = np.array(Jm).reshape(6, N, n).transpose(1, 0, 2)
            bad = np.flatnonzero(~(np.isfinite(T).all(axis=(1, 2)) & np.isfinite(J).all(axis=(1, 2))))
        if bad.size:
            row = int(bad[0])
            self.fk_jacobian(Q[row], allow_outside_limits=True)  # raises the specific error for that row
            raise SingularConfigurationError(self.name, -1, f"row {row} of the batch")  # pragma: no cover
        return T, J

    def __reduce__(self):
        # By description, never by pointer: the receiving process rebuilds (and compiles or loads
        # from its cache) the kernels of this kind.
        return (_rebuild_model, (self.robot, self.name, tuple(sorted(self.options.items()))))

    def _batch_lengths(self, actuator_lengths) -> np.ndarray:
        Q = self._batch_array(actuator_lengths)
        bad = ~(np.isfinite(Q) & (Q > 0))
        if bad.any():
            r, c = np.argwhere(bad)[0]
            raise ValueError(f"actuator_lengths[{r}, {c}] = {Q[r, c]}: lengths must be finite and positive")
        return Q

    def _batch_array(self, actuator_lengths) -> np.ndarray:
        """(N, n) contiguous float64 array; values are checked by the caller."""
        return np.ascontiguousarray(real_array(actuator_lengths, "actuator_lengths", (-1, self.n_actuators)))

    def backbone(self, actuator_lengths, points_per_section: int = 20,
                 allow_outside_limits: bool = False) -> np.ndarray:
        """(1 + n_sections·points_per_section, 3) backbone points [m] from the base (origin) to
        the tip, at fractions ξ = k/points_per_section, k = 1..points_per_section, of each section."""
        if isinstance(points_per_section, bool) or not isinstance(points_per_section, (int, np.integer)) \
                or points_per_section < 1:
            raise ValueError(f"points_per_section must be a positive integer, got {points_per_section!r}")
        q = self._validated(actuator_lengths, allow_outside_limits)
        xi = np.arange(1, points_per_section + 1) / points_per_section
        pts = np.array(self.symbolic.points.map(points_per_section)(q, self.geometry, xi.reshape(1, -1)))
        # columns are ordered (ξ_1: s1..sn, ξ_2: s1..sn, ...); reorder to section by section
        pts = pts.reshape(3, points_per_section, self.robot.n_sections).transpose(2, 1, 0).reshape(-1, 3)
        if not np.isfinite(pts).all():
            raise self._not_finite(q, "backbone point not finite")
        return np.vstack([np.zeros(3), pts])

    def section_transforms(self, actuator_lengths, allow_outside_limits: bool = False) -> np.ndarray:
        """(n_sections, 4, 4): each section's transform in its own base frame. Raises where `fk`
        raises (never returns NaN)."""
        q = self._validated(actuator_lengths, allow_outside_limits)
        tfs = np.array(self.symbolic.sections(q, self.geometry)).reshape(self.robot.n_sections, 4, 4)
        if not np.isfinite(tfs).all():
            raise self._not_finite(q, "section transform not finite")
        return tfs

    # --- internals ---------------------------------------------------------------------
    def _load(self, actuator_lengths):
        """Copy into the evaluation buffer; finiteness and sign are checked by the kernel."""
        q = actuator_lengths
        if type(q) is not np.ndarray or q.dtype is not _FLOAT64 or q.shape != self._shape:
            q = real_array(q, "actuator_lengths", self._shape)
        np.copyto(self._q, q)

    def _validated(self, actuator_lengths, allow_outside_limits: bool) -> np.ndarray:
        """Checked copy of the lengths, after the same evaluation `fk` does, so that every
        entry point raises where `fk` raises."""
        with self._buffer_lock:
            self._evaluate_checked(actuator_lengths, allow_outside_limits)
            return self._q.copy()

    def _evaluate_checked(self, actuator_lengths, allow_outside_limits: bool, jacobian: bool = False):
        """Load, evaluate FK (and the Jacobian) into the buffers and check the sums; the caller
        holds _buffer_lock."""
        self._load(actuator_lengths)
        rc = self._eval_fkj() if jacobian else self._eval_fk()
        if rc:
            self._fail(rc, actuator_lengths)
        if not allow_outside_limits:
            self._check_limits(self._q)

    def _check_limits(self, q: np.ndarray, where: str = "actuator_lengths"):
        """Raise ValueError naming the first length outside its limits or the first violated
        inextensible sum (`where` names the array in the message)."""
        v = q.tolist()
        lo, hi = self._lo, self._hi
        for i, x in enumerate(v):
            if not lo[i] <= x <= hi[i]:
                a, b = lo[i] + LIMIT_TOL, hi[i] - LIMIT_TOL
                hint = thousandfold_hint("length", "m", q, self._limits[:, 0], self._limits[:, 1])
                raise ValueError(
                    f"{where}[{i}] = {x:.9g} m is outside its limits [{a:.9g}, {b:.9g}] m "
                    f"(by {max(a - x, x - b):.3g} m){hint}; pass allow_outside_limits=True to evaluate anyway"
                )
        for start, target in self._sums:
            total = v[start] + v[start + 1] + v[start + 2]
            if abs(total - target) > SUM_TOL:
                raise ValueError(
                    f"{where}[{start}:{start + 3}] sum to {total:.9g} m, but section {start // 3} is inextensible: "
                    f"l1 + l2 + l3 must equal 3·L0 = {target:.9g} m (off by {total - target:+.3g} m); "
                    f"pass allow_outside_limits=True to evaluate anyway"
                )
        if self._rows is not None:
            message = equality_violation(self.robot, q, SUM_TOL, where)
            if message:
                raise ValueError(message)

    def _not_finite(self, q: np.ndarray, what: str) -> Exception:
        """The error for a non-finite intermediate result where the tip pose itself was finite."""
        if self.singular_model:
            tfs = np.array(self.symbolic.sections(q, self.geometry)).reshape(-1, 4, 4)
            bad = [i for i in range(len(tfs)) if not np.isfinite(tfs[i]).all()]
            return SingularConfigurationError(self.name, bad[0] if bad else -1, what)
        return ValueError(
            f"model '{self.name}' gave a non-finite result ({what}) for actuator lengths "
            f"{np.array2string(q, precision=6)}: lengths far outside any physical range?"
        )

    def _vm_eval(self, jacobian: bool) -> int:
        q = self._q
        if not (q.min() > 0.0 and q.max() < math.inf):  # one cheap test; the exact one when it fails
            bad = np.flatnonzero(~(np.isfinite(q) & (q > 0)))
            return int(bad[0]) + 1
        self._vm_buffers[1 if jacobian else 0][1]()
        if not math.isfinite(self._T.sum() + (self._J.sum() if jacobian else 0.0)):
            if not np.isfinite(self._T).all():
                return -(int(np.flatnonzero(~np.isfinite(self._T.ravel()))[0]) + 1)
            if jacobian and not np.isfinite(self._J).all():
                return -(17 + int(np.flatnonzero(~np.isfinite(self._J.ravel()))[0]))
        return 0

    def _fail(self, rc: int, actuator_lengths):
        if rc > 0:
            i = rc - 1
            raise ValueError(
                f"actuator_lengths[{i}] = {self._q[i]}: lengths must be finite and positive"
            )
        entry = -rc - 1
        if entry >= 16:
            column = (entry - 16) % self.n_actuators
            section = next(i for i in range(self.robot.n_sections) if column < self.robot.section_slice(i).stop)
            what = "Jacobian not finite"
        else:
            tfs = np.array(self.symbolic.sections(self._q, self.geometry)).reshape(-1, 4, 4)
            bad = [i for i in range(len(tfs)) if not np.isfinite(tfs[i]).all()]
            section = bad[0] if bad else -1
            what = "tip pose not finite"
        if self.singular_model:
            raise SingularConfigurationError(self.name, section, what)
        raise ValueError(
            f"model '{self.name}' gave a non-finite result at section {section} for actuator lengths "
            f"{np.array2string(self._q, precision=6)}: lengths far outside any physical range?"
        )
