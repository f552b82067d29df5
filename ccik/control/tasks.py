"""Control tasks as small objects: an error e(q; p) written once as a CasADi expression.

A task states what it wants as an error e(q; p) ∈ ℝᵐ that should go to zero, p being its runtime
parameters (targets, set with `set_target` between steps). The assembler (ccik.control.assemble)
differentiates e by CasADi AD and asks, per step of period dt,

    J_e δq = −dt·(K·e + ė_ff)        (J_e = ∂e/∂q, K the task's gain [1/s])

in the least-squares sense with the task's weight W, i.e. it minimises ½‖J_e δq + dt·(K·e + ė_ff)‖²_W.
ė_ff is the task's feed-forward (the target's own rate, e.g. a reference velocity; zero unless
set). Tasks of the same `priority` share one lexicographic stage; a smaller priority is solved
first and is never biased by a later one.

Frames and units: positions [m] in the robot's base frame; angles [rad]; lengths q [m].
A user task is one subclass of `Task` defining `size`, `n_parameters` and `error(chain, p)`
(examples/06_custom_task.py).
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from .. import so3
from ..inputs import positive_number, real_array


class Chain:
    """The model's symbolic chain at symbolic actuator lengths `q` (CasADi SX, (n,)): the model's
    own FK and backbone Functions (ccik.models.chain.build), called on symbols (nothing is
    re-derived here). geometry: the model's geometry vector as symbols (the assembler's: a
    runtime input, so that robots of one structure share a compiled Function), else the robot's
    numbers."""

    def __init__(self, model, q: ca.SX, geometry: ca.SX | None = None):
        self.model, self.q = model, q
        self.n_actuators, self.n_sections = model.n_actuators, model.robot.n_sections
        self._geometry = ca.DM(model.geometry) if geometry is None else geometry
        self._tip = self._J = None

    def tip_pose(self) -> ca.SX:
        """T (4×4) of the tip frame, base frame [m]."""
        self._fk_jacobian()
        return self._tip

    def _fk_jacobian(self) -> None:
        # T and J from one call of the model's FK + Jacobian Function: one graph, so that a model
        # whose FK is a long unrolled solve (the rod) is inlined once, not once per output
        if self._tip is None:
            T_rows, J_rows = _called(self.model.symbolic.fk_jacobian)(self.q, self._geometry)
            self._tip = ca.reshape(T_rows, 4, 4).T
            self._J = ca.reshape(J_rows, self.n_actuators, 6).T  # J row-major in the Function

    def point(self, section: int, fraction) -> ca.SX:
        """Backbone point (3,) [m] at `fraction` ∈ [0, 1] (number or SX) of `section` (0-based)."""
        return _called(self.model.symbolic.points)(self.q, self._geometry, fraction)[:, section]

    def tangent(self, section: int, fraction: float) -> ca.SX:
        """Unit backbone tangent (3,) at `fraction` of `section` (∂point/∂ξ normalised; the
        section's arc length is positive, so the norm is never zero)."""
        xi = ca.SX.sym("xi")
        d = ca.jacobian(self.model.symbolic.points(self.q, self._geometry, xi)[:, section], xi)
        d = ca.substitute(d, xi, ca.SX(float(fraction)))
        return d / ca.norm_2(d)

    def section_transforms(self) -> ca.SX:
        """Each section's transform in its own base frame, stacked (4·n_sections × 4)."""
        return _called(self.model.symbolic.sections)(self.q, self._geometry)

    def tip_jacobian(self) -> ca.SX:
        """J (6×n): the model's own tip Jacobian (ccik.models.chain: rows ∂p/∂q [m/m], then ω
        [rad/m] with Ṙ = [ω]×R, base frame; NaN columns where the model's formula is singular)."""
        self._fk_jacobian()
        return self._J


_CALLS: dict[int, tuple] = {}


def _called(f: ca.Function) -> ca.Function:
    """f, or for a Function that is not SX (the rod model: an MX graph of small SX Functions) a
    wrapper that SX expressions call instead of inlining: inlined, the rod's unrolled solve
    would be copied into every expression that reads it (tens of MB of C)."""
    if f.is_a("SXFunction"):
        return f
    hit = _CALLS.get(id(f))
    if hit is None or hit[0] is not f:
        x = f.mx_in()
        hit = _CALLS[id(f)] = (f, ca.Function(f"{f.name()}_call", x, f.call(x), f.name_in(), f.name_out(),
                                              {"never_inline": True}))
    return hit[1]


def _write(sinks, value) -> None:
    """value into every live buffer of `sinks` (weak references to parameter views)."""
    for ref in sinks:
        view = ref()
        if view is not None and view.shape == np.shape(value):
            view[...] = value


def _read(sinks, value) -> np.ndarray:
    """The newest of value and the first live buffer of `sinks` (a copy of the buffer)."""
    for ref in sinks:
        view = ref()
        if view is not None and view.shape == np.shape(value):
            return view.copy()
    return value


def _vector(field: str, value, size: int) -> np.ndarray:
    a = real_array(value, field)
    if a.shape != (size,):
        raise ValueError(f"{field} must have shape ({size},), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{field} must be finite, got {a.tolist()}")
    return a.astype(float)


def _rotation(field: str, value) -> np.ndarray:
    from ..ik.targets import ROTATION_TOL, nearest_rotation

    R = real_array(value, field)
    if R.shape == (4, 4):
        R = R[:3, :3]
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        raise ValueError(f"{field} must be a finite (3, 3) rotation (or (4, 4) pose), got shape {R.shape}")
    dev = float(np.abs(R.T @ R - np.eye(3)).max())
    if dev > ROTATION_TOL or np.linalg.det(R) <= 0:
        raise ValueError(f"{field} must be a rotation (RᵀR = I within {ROTATION_TOL:g}, det +1), got max |RᵀR − I| = {dev:.3g}")
    return nearest_rotation(R) if dev > 1e-12 else R.astype(float)


class Task:
    """Base class. Subclasses set `size` (m, the error's dimension) and `n_parameters`, and
    define `error(chain, p)`; `set_target` fills `self.target` (the parameters, (n_parameters,)).

    weight: W [1/unit²] (a number or (size,) per component); gain K [1/s] (a number or (size,);
    None: the controller's gain); priority: stage index (0 first; smaller is more important).
    """

    size: int = 0
    n_parameters: int = 0
    name: str = "task"
    saturate: bool = False  # scale the commanded rate K·e + ė_ff down to what a step can reach (assemble)
    blocks: tuple | None = None  # sizes of the error's blocks saturated apart (None: one block)

    def __init__(self, weight=1.0, gain=None, priority: int = 0, name: str | None = None):
        w = np.broadcast_to(np.asarray(weight, dtype=float), (self.size,)).copy() if np.ndim(weight) == 0 \
            else _vector(f"{type(self).__name__}.weight", weight, self.size)
        if self.size and (not np.all(np.isfinite(w)) or np.any(w < 0) or not np.any(w > 0)):
            raise ValueError(f"{type(self).__name__}.weight must be finite, ≥ 0 and not all 0, got {np.ravel(weight).tolist()}")
        self.weight = w
        if gain is None or np.ndim(gain) == 0:
            self.gain = None if gain is None else positive_number(f"{type(self).__name__}.gain", gain, allow_zero=True)
        else:
            k = _vector(f"{type(self).__name__}.gain", gain, self.size)
            if np.any(k < 0):
                raise ValueError(f"{type(self).__name__}.gain must be ≥ 0, got {k.tolist()}")
            self.gain = k
        if isinstance(priority, bool) or not isinstance(priority, (int, np.integer)) or priority < 0:
            raise ValueError(f"{type(self).__name__}.priority must be an integer ≥ 0, got {priority!r}")
        self.priority = int(priority)
        self.name = name or self.name
        self.target = np.zeros(self.n_parameters)
        self.feedforward = np.zeros(self.size)

    # target and feedforward are also written into every controller built with this task (its
    # parameter buffer, which its compiled step reads): set_target between steps is all it takes.
    @property
    def target(self) -> np.ndarray:
        """The task's parameters (n_parameters,): as set_target stored them, or as a controller's
        compiled step last wrote them (step(q, reference) sets the tip task's target in C)."""
        return _read(getattr(self, "_target_sinks", ()), self._target)

    @target.setter
    def target(self, value) -> None:
        self._target = value
        _write(getattr(self, "_target_sinks", ()), value)

    @property
    def feedforward(self) -> np.ndarray:
        """ė_ff (size,) [unit/s]."""
        return _read(getattr(self, "_feedforward_sinks", ()), self._feedforward)

    @feedforward.setter
    def feedforward(self, value) -> None:
        self._feedforward = value
        _write(getattr(self, "_feedforward_sinks", ()), value)

    def attach(self, target_view: np.ndarray, feedforward_view: np.ndarray) -> None:
        """Also write target and feedforward into these buffers (a controller's parameters) from now on."""
        import weakref

        for name, view, value in (("_target_sinks", target_view, self._target),
                                  ("_feedforward_sinks", feedforward_view, self._feedforward)):
            sinks = [r for r in getattr(self, name, []) if r() is not None]
            sinks.append(weakref.ref(view))
            object.__setattr__(self, name, sinks)
            view[...] = value

    def error(self, chain: Chain, p: ca.SX) -> ca.SX:
        """e(q; p) (size,) as a CasADi expression of chain.q and the parameters p."""
        raise NotImplementedError

    def jacobian(self, chain: Chain, p: ca.SX) -> ca.SX | None:
        """The error's Jacobian (size × n) where it is not ∂e/∂q (None: ∂e/∂q by CasADi AD)."""
        return None

    def set_feedforward(self, rate) -> None:
        """ė_ff (size,): the error's rate due to the target's own motion (e.g. the reference
        velocity for a position task) [unit/s]."""
        self.feedforward = _vector(f"{type(self).__name__}.feedforward", rate, self.size)

    def __repr__(self):
        return f"{type(self).__name__}(priority={self.priority}, target={np.round(self.target, 6).tolist()})"


class TipPosition(Task):
    """e = p_target − p_tip (3) [m]."""

    size, n_parameters, name = 3, 3, "tip position"
    saturate = True

    def __init__(self, target=(0.0, 0.0, 0.0), **kw):
        super().__init__(**kw)
        self.set_target(target)

    def set_target(self, position, velocity=None) -> None:
        """position (3,) [m], base frame; velocity (3,) [m/s] its feed-forward (default 0)."""
        self.target = _vector("TipPosition.target", position, 3)
        self.feedforward = np.zeros(3) if velocity is None else _vector("TipPosition.velocity", velocity, 3)

    def error(self, chain, p):
        return p - chain.tip_pose()[:3, 3]

    def jacobian(self, chain, p):
        return -chain.tip_jacobian()[:3, :]


def _rotation_error(R_ref, R) -> ca.SX:
    """½·vee(R_ref Rᵀ − R R_refᵀ) = sin(φ)·axis for the rotation R_ref Rᵀ of angle φ: the log
    map to O(φ³), smooth everywhere (its AD has no square root at φ = 0)."""
    E = R_ref @ R.T
    return 0.5 * ca.vertcat(E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1])


class TipPose(Task):
    """e = (p_target − p_tip, e_o) (6) [m, rad].

    rotation_error "sin" (default): e_o = ½·vee(R_target Rᵀ − R R_targetᵀ) = sin φ times the axis
    of the rotation error φ (the log map to O(φ³); smooth, its Jacobian by AD);
    "log": e_o = log(R_target Rᵀ)^∨, |e_o| ≤ π, with the Jacobian −J_ω of the tip's angular
    velocity (the default controller's pose task: its rate of error is −ω for a fixed target).
    weight: (6,) or a number; default (1, 1, 1, 0.01, 0.01, 0.01) as the default controller.
    Position and orientation are saturated apart (blocks)."""

    size, n_parameters, name = 6, 12, "tip pose"
    saturate, blocks = True, (3, 3)

    def __init__(self, target=None, weight=(1.0, 1.0, 1.0, 0.01, 0.01, 0.01), rotation_error: str = "sin", **kw):
        if rotation_error not in ("sin", "log"):
            raise ValueError(f"TipPose.rotation_error must be 'sin' or 'log', got {rotation_error!r}")
        self.rotation_error = rotation_error
        super().__init__(weight=weight, **kw)
        self.set_target(np.eye(4) if target is None else target)

    def set_target(self, pose, velocity=None, angular_velocity=None) -> None:
        """pose (4, 4) [m], base frame; velocity [m/s] and angular_velocity [rad/s] (3,) each."""
        T = real_array(pose, "TipPose.target")
        if T.shape != (4, 4):
            raise ValueError(f"TipPose.target must be a (4, 4) pose, got shape {T.shape}")
        p = _vector("TipPose.target position", T[:3, 3], 3)
        R = _rotation("TipPose.target rotation", T[:3, :3])
        self.target = np.concatenate([p, R.ravel()])
        v = np.zeros(3) if velocity is None else _vector("TipPose.velocity", velocity, 3)
        w = np.zeros(3) if angular_velocity is None else _vector("TipPose.angular_velocity", angular_velocity, 3)
        self.feedforward = np.concatenate([v, w])

    def error(self, chain, p):
        T = chain.tip_pose()
        R_ref = ca.reshape(p[3:12], 3, 3).T  # row-major in the parameters
        if self.rotation_error == "log":
            return ca.vertcat(p[:3] - T[:3, 3], so3.log_casadi(R_ref @ T[:3, :3].T))
        return ca.vertcat(p[:3] - T[:3, 3], _rotation_error(R_ref, T[:3, :3]))

    def jacobian(self, chain, p):
        if self.rotation_error != "log":
            return None
        return -chain.tip_jacobian()


class TipPointing(Task):
    """e = a_target − z_tip (3): the tip's z axis towards the unit direction a_target."""

    size, n_parameters, name = 3, 3, "tip pointing"
    saturate = True

    def __init__(self, direction=(0.0, 0.0, 1.0), **kw):
        super().__init__(**kw)
        self.set_target(direction)

    def set_target(self, direction) -> None:
        a = _vector("TipPointing.direction", direction, 3)
        nrm = float(np.linalg.norm(a))
        if not nrm > 0:
            raise ValueError("TipPointing.direction must be a non-zero vector")
        self.target = a / nrm

    def error(self, chain, p):
        return p - chain.tip_pose()[:3, 2]


class BackbonePoint(Task):
    """e = p_target − x(section, fraction) (3) [m], the backbone point at `fraction` ∈ [0, 1]
    of `section` (0-based); with_tangent: also t_target − t(section, fraction) (3 more rows,
    the unit tangent). set_target(position[, tangent])."""

    name, saturate = "backbone point", True

    def __init__(self, section: int, fraction: float, with_tangent: bool = False, target=None, **kw):
        if isinstance(section, bool) or not isinstance(section, (int, np.integer)) or section < 0:
            raise ValueError(f"BackbonePoint.section must be a 0-based section index (int ≥ 0), got {section!r}")
        f = float(fraction) if isinstance(fraction, (int, float, np.integer, np.floating)) and not isinstance(fraction, bool) else math.nan
        if not 0.0 <= f <= 1.0:
            raise ValueError(f"BackbonePoint.fraction must be a number in [0, 1], got {fraction!r}")
        self.section, self.fraction, self.with_tangent = int(section), f, bool(with_tangent)
        self.size = self.n_parameters = 6 if with_tangent else 3
        super().__init__(**kw)
        self.set_target(np.zeros(3) if target is None else target, None if not with_tangent else (0.0, 0.0, 1.0))

    def set_target(self, position, tangent=None) -> None:
        p = _vector("BackbonePoint.target", position, 3)
        if self.with_tangent:
            if tangent is None:
                raise ValueError("BackbonePoint.tangent is required (the task was built with with_tangent=True)")
            t = _vector("BackbonePoint.tangent", tangent, 3)
            if not np.linalg.norm(t) > 0:
                raise ValueError("BackbonePoint.tangent must be a non-zero vector")
            p = np.concatenate([p, t / np.linalg.norm(t)])
        elif tangent is not None:
            raise ValueError("BackbonePoint.tangent given, but the task was built with with_tangent=False")
        self.target = p

    def bind(self, chain: Chain) -> None:
        if self.section >= chain.n_sections:
            raise ValueError(f"BackbonePoint.section = {self.section} is out of range: the robot has "
                             f"{chain.n_sections} sections (0..{chain.n_sections - 1})")

    def error(self, chain, p):
        e = p[:3] - chain.point(self.section, self.fraction)
        if self.with_tangent:
            e = ca.vertcat(e, p[3:6] - chain.tangent(self.section, self.fraction))
        return e


class Posture(Task):
    """e = q_rest − q (n) [m]: the default controller's posture stage (priority 1, weight
    μ = 1e-4 /m², gain K_r = 0.1 /s). set_target(q_rest); None: the robot's rest lengths."""

    name = "posture"

    def __init__(self, q_rest=None, weight=1e-4, gain=0.1, priority: int = 1, **kw):
        self._q_rest, self._weight0 = q_rest, weight
        self.size = self.n_parameters = 0  # known at bind()
        self._kw = dict(gain=gain, priority=priority, **kw)
        Task.__init__(self, weight=1.0, **self._kw)  # validates gain and priority

    def bind(self, chain: Chain) -> None:
        n = chain.n_actuators
        self.size = self.n_parameters = n
        Task.__init__(self, weight=self._weight0, **self._kw)
        self.set_target(chain.model.robot.rest_lengths if self._q_rest is None else self._q_rest)

    def set_target(self, q_rest) -> None:
        self.target = _vector("Posture.q_rest", q_rest, self.size)

    def error(self, chain, p):
        return p - chain.q


class ActuatorEffort(Task):
    """Minimise effort: mode "lengths": e = (L0 + Δ_target) − q (n) [m] (deviation from rest,
    target Δ_target = 0 by default);
    mode "pressures": e = p_target − p(q) (n) [Pa], for affine actuator maps
    p = (q − L0)/gain + p_ref (target 0 by default). Lowest priority by default."""

    name = "actuator effort"

    def __init__(self, mode: str = "lengths", weight=1e-6, gain=0.1, priority: int = 2, **kw):
        if mode not in ("lengths", "pressures"):
            raise ValueError(f"ActuatorEffort.mode must be 'lengths' or 'pressures', got {mode!r}")
        self.mode, self._weight0 = mode, weight
        self.size = self.n_parameters = 0
        self._kw = dict(gain=gain, priority=priority, **kw)
        Task.__init__(self, weight=1.0, **self._kw)

    def bind(self, chain: Chain) -> None:
        robot = chain.model.robot
        n = chain.n_actuators
        if self.mode == "pressures":
            if not robot.has_pressure.all() or not all(a.is_affine for a in robot.actuators):
                raise ValueError("ActuatorEffort.mode = 'pressures' needs an affine pressure map on every actuator "
                                 f"(robot {robot.name!r} has none or a nonlinear one); use mode='lengths'")
            self._gain = np.array([a.gain for a in robot.actuators])
            self._p_ref = np.array([a.reference_pressure for a in robot.actuators])
        self._L0 = robot.rest_lengths.copy()
        self.size = self.n_parameters = n
        Task.__init__(self, weight=self._weight0, **self._kw)

    def set_target(self, target) -> None:
        """The pressures [Pa] (mode "pressures") or the deviations from rest [m] ("lengths") to
        stay near (default 0)."""
        self.target = _vector(f"ActuatorEffort.target ({self.mode})", target, self.size)

    def error(self, chain, p):
        if self.mode == "lengths":
            return ca.DM(self._L0) + p - chain.q
        pressures = (chain.q - ca.DM(self._L0)) / ca.DM(self._gain) + ca.DM(self._p_ref)
        return p - pressures
