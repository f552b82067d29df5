"""`make_model`: a forward model bound to a robot's geometry, with fast numeric evaluation.

Units: actuator lengths q [m], ordered section by section (3 per section); poses are 4×4
homogeneous transforms of the tip frame in the robot's base frame [m].
"""

from __future__ import annotations

import ctypes
from functools import partial

import casadi as ca
import numpy as np

from .compiled import Kernels, load_kernels
from .errors import SingularConfigurationError
from .inputs import real_array
from .models import MODELS
from .models.chain import Kind, SymbolicKinematics, build
from .robot import ACTUATORS_PER_SECTION, Robot

MODEL_NAMES = tuple(MODELS)

_FLOAT64 = np.dtype(np.float64)
SUM_TOL = 1e-9  # [m]: how far l1 + l2 + l3 of an inextensible section may be from 3·L0 (rounding)


def make_model(robot: Robot, name: str, **options) -> "Model":
    """Forward model `name` ("jones", "godage", "allen", "walker_frazelle") of `robot`.

    Options: godage `order` (Taylor degree N, default 9) and `form` ("horner", default, or
    "shape_matrix"); walker_frazelle `span` (interpolation span [rad], default π/3, or "paper"
    for the seed's printed eq. 15); jones `arc_length` ("auto": n-disk arc length with arcsin
    for sections with spacer disks, default; "sin": the seed's printed eq. 2; or "mean").
    """
    if not isinstance(robot, Robot):
        raise ValueError(f"robot must be a ccik.Robot, got {type(robot).__name__}")
    if name not in MODELS:
        raise ValueError(f"unknown model name {name!r}; choose one of {', '.join(MODEL_NAMES)}")
    module = MODELS[name]
    unknown = set(options) - set(module.OPTIONS)
    if unknown:
        allowed = ", ".join(module.OPTIONS) or "none"
        raise ValueError(f"unknown option(s) {', '.join(sorted(unknown))} for model {name!r} (allowed: {allowed})")
    resolved = {**module.OPTIONS, **options}
    module.check_options(**resolved)
    if hasattr(module, "check_robot"):  # a per-robot accuracy check (Godage's series), once here
        module.check_robot(robot, set(options), **resolved)
    kind = Kind(name, tuple(sorted(resolved.items())), robot.n_sections)
    return Model(robot, kind)


class Model:
    """A forward model of one robot. Cheap to create once its kind (model, options, section
    count) has been compiled; not thread-safe (it owns its evaluation buffers): make one per thread.
    """

    def __init__(self, robot: Robot, kind: Kind):
        self.robot = robot
        self.name = kind.model
        self.options = dict(kind.options)
        self.kind = kind
        self.n_actuators = robot.n_actuators
        self.singular_model = MODELS[kind.model].SINGULAR
        self.symbolic: SymbolicKinematics = build(kind)
        self.geometry = np.ascontiguousarray(robot.geometry, dtype=float)
        self._kernels: Kernels | None = load_kernels(self.symbolic)
        n = self.n_actuators
        self._shape = (n,)
        self._q = np.zeros(n)
        self._T = np.zeros((4, 4))
        self._J = np.zeros((6, n))
        ptr = lambda a: ctypes.c_void_p(a.ctypes.data)  # noqa: E731
        self._q_ptr, self._g_ptr, self._T_ptr, self._J_ptr = ptr(self._q), ptr(self.geometry), ptr(self._T), ptr(self._J)
        self._function: ca.Function | None = None
        # (first actuator index, 3·L0) of each inextensible section: its lengths must sum to 3·L0.
        self._sums = tuple((3 * i, 3.0 * s.rest_length) for i, s in enumerate(robot.sections) if not s.extensible)
        # Zero-argument evaluators on the fixed buffers; the hot path is one call and two copies.
        if self._kernels is not None:
            # Closures rather than functools.partial: partial defeats ctypes' fast call path.
            c_fk, c_fkj = self._kernels.fk, self._kernels.fk_jacobian
            qp, gp, tp, jp = self._q_ptr, self._g_ptr, self._T_ptr, self._J_ptr
            self._eval_fk = lambda: c_fk(qp, gp, tp)
            self._eval_fkj = lambda: c_fkj(qp, gp, tp, jp)
        else:
            self._eval_fk = partial(self._vm_eval, jacobian=False)
            self._eval_fkj = partial(self._vm_eval, jacobian=True)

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
    # `actuator_lengths`. `fk`, `fk_batch`, `backbone` and `section_transforms` also refuse
    # lengths off an inextensible section's sum l1 + l2 + l3 = 3·L0 (by more than SUM_TOL)
    # unless allow_outside_limits=True; the length and pressure boxes are not checked here
    # (Robot.check_lengths does), so models can be evaluated far from rest. `fk_jacobian` and
    # `jacobian` are the solvers' inner loop and differentiate in every direction, so they
    # accept any finite positive lengths.
    def fk(self, actuator_lengths, allow_outside_limits: bool = False) -> np.ndarray:
        """Tip pose (4, 4) for actuator lengths (n,) [m], base frame. Lengths must be finite and
        positive, and on every inextensible section's sum constraint unless allow_outside_limits."""
        self._load(actuator_lengths)
        rc = self._eval_fk()
        if rc:
            self._fail(rc, actuator_lengths)
        if self._sums and not allow_outside_limits:
            v = self._q.tolist()  # Python floats: cheaper than numpy for three additions
            for i, target in self._sums:
                if abs(v[i] + v[i + 1] + v[i + 2] - target) > SUM_TOL:
                    self._check_sums(self._q)  # raises, with the message
        return self._T.copy()

    def jacobian(self, actuator_lengths) -> np.ndarray:
        """(6, n): rows 0–2 ∂p/∂q, rows 3–5 ω with Ṙ = [ω]×R, base frame. Raises
        SingularConfigurationError where the model's published Jacobian is not finite."""
        return self.fk_jacobian(actuator_lengths)[1]

    def fk_jacobian(self, actuator_lengths) -> tuple[np.ndarray, np.ndarray]:
        """(tip pose (4, 4), Jacobian (6, n)) in one evaluation."""
        self._load(actuator_lengths)
        rc = self._eval_fkj()
        if rc:
            self._fail(rc, actuator_lengths)
        return self._T.copy(), self._J.copy()

    def fk_batch(self, actuator_lengths, allow_outside_limits: bool = False) -> np.ndarray:
        """Tip poses (N, 4, 4) for actuator lengths (N, n) [m], evaluated in C without a Python loop."""
        Q = np.ascontiguousarray(real_array(actuator_lengths, "actuator_lengths", (-1, self.n_actuators)))
        bad = ~(np.isfinite(Q) & (Q > 0))
        if bad.any():
            r, c = np.argwhere(bad)[0]
            raise ValueError(f"actuator_lengths[{r}, {c}] = {Q[r, c]}: lengths must be finite and positive")
        if self._sums and not allow_outside_limits:
            for start, target in self._sums:
                off = np.abs(Q[:, start:start + 3].sum(axis=1) - target)
                if off.max(initial=0.0) > SUM_TOL:
                    row = int(np.argmax(off))
                    self._check_sums(Q[row], where=f"actuator_lengths[{row}]")
        N = Q.shape[0]
        out = np.empty((N, 4, 4))
        if N == 0:
            return out
        if self._kernels is not None:
            self._kernels.fk_batch(N, Q.ctypes.data, self.geometry.ctypes.data, out.ctypes.data)
        else:
            flat = self.symbolic.fk_jacobian.map(N, "serial")
            out[:] = np.array(flat(Q.T, self.geometry)[0]).T.reshape(N, 4, 4)
        finite = np.isfinite(out).all(axis=(1, 2))
        if not finite.all():
            row = int(np.flatnonzero(~finite)[0])
            self.fk(Q[row], allow_outside_limits=True)  # raises the specific error for that row
            raise SingularConfigurationError(self.name, -1, f"row {row} of the batch")  # pragma: no cover
        return out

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
        self._load(actuator_lengths)
        rc = self._eval_fk()
        if rc:
            self._fail(rc, actuator_lengths)
        if self._sums and not allow_outside_limits:
            self._check_sums(self._q)
        return self._q.copy()

    def _check_sums(self, q: np.ndarray, where: str = "actuator_lengths"):
        v = q.tolist()
        for start, target in self._sums:
            total = v[start] + v[start + 1] + v[start + 2]
            if abs(total - target) > SUM_TOL:
                raise ValueError(
                    f"{where}[{start}:{start + 3}] sum to {total:.9g} m, but section {start // 3} is inextensible: "
                    f"l1 + l2 + l3 must equal 3·L0 = {target:.9g} m (off by {total - target:+.3g} m); "
                    f"pass allow_outside_limits=True to evaluate anyway"
                )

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
        bad = np.flatnonzero(~(np.isfinite(q) & (q > 0)))
        if bad.size:
            return int(bad[0]) + 1
        T, J = self.symbolic.fk_jacobian(q, self.geometry)
        self._T[:] = np.array(T).reshape(4, 4)
        if not np.isfinite(self._T).all():
            return -(int(np.flatnonzero(~np.isfinite(self._T.ravel()))[0]) + 1)
        if jacobian:
            self._J[:] = np.array(J).reshape(6, self.n_actuators)
            if not np.isfinite(self._J).all():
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
            section = ((entry - 16) % self.n_actuators) // ACTUATORS_PER_SECTION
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
