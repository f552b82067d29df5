"""`load(folder)`: the generated C, compiled and called from Python through ctypes.

The same library an embedded user builds with the folder's Makefile, so tests and benchmarks
exercise exactly the shipped code.
"""

from __future__ import annotations

import ctypes
import json
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .build import build
from .folder import MANIFEST

_VP = ctypes.c_void_p


def load(folder, real: str | None = None, extra_flags=()) -> "GeneratedLibrary":
    """Compile (once, cached in folder/.build) and bind the generated code in `folder`.

    real: "double"/"float" to override the folder's default precision.
    """
    return GeneratedLibrary(folder, real=real, extra_flags=extra_flags)


class _Prefixed:
    """A library of a prefixed folder, its `<prefix>_name` functions reached as `ccik_name`."""

    def __init__(self, lib, prefix: str):
        self._lib, self._prefix = lib, prefix

    def __getattr__(self, name):
        if name.startswith("ccik_"):
            name = self._prefix + name[4:]
        return getattr(self._lib, name)


class GeneratedLibrary:
    """ctypes bindings of one generated folder. Threads may share it: each call holds the
    object's lock around its buffers (the C call itself releases the GIL)."""

    def __init__(self, folder, real: str | None = None, extra_flags=()):
        self.folder = Path(folder)
        manifest_path = self.folder / MANIFEST
        if not manifest_path.exists():
            raise ValueError(f"{self.folder} is not a ccik codegen folder (no {MANIFEST})")
        self.manifest = json.loads(manifest_path.read_text())
        self.precision = real or self.manifest["precision"]
        if self.precision not in ("double", "float"):
            raise ValueError(f"real must be 'double' or 'float', got {real!r}")
        self.dtype = np.float32 if self.precision == "float" else np.float64
        self.what = tuple(self.manifest["what"])
        self.n_actuators = n = int(self.manifest["n_actuators"])
        self.path = build(self.folder, "shared", extra_flags=extra_flags, real=self.precision)
        lib = ctypes.CDLL(str(self.path))
        self.lib = lib = lib if self.manifest.get("prefix", "ccik") == "ccik" else _Prefixed(lib, self.manifest["prefix"])
        self._ctype = ctypes.c_float if self.precision == "float" else ctypes.c_double
        for name in ("ccik_fk", "ccik_jacobian"):
            getattr(lib, name).argtypes = [_VP, _VP]
            getattr(lib, name).restype = ctypes.c_int
        lib.ccik_fk_jacobian.argtypes = [_VP, _VP, _VP]
        lib.ccik_fk_jacobian.restype = ctypes.c_int
        self._q = np.zeros(n, self.dtype)
        self._T = np.zeros((4, 4), self.dtype)
        self._J = np.zeros((6, n), self.dtype)
        qp, tp, jp = (_VP(a.ctypes.data) for a in (self._q, self._T, self._J))
        fk, fkj, jac = lib.ccik_fk, lib.ccik_fk_jacobian, lib.ccik_jacobian
        self._call_fk = lambda: fk(qp, tp)
        self._call_fkj = lambda: fkj(qp, tp, jp)
        self._call_j = lambda: jac(qp, jp)
        self._lock = threading.Lock()

    def __repr__(self):
        m = self.manifest
        return f"GeneratedLibrary({str(self.folder)!r}, robot={m['robot']!r}, model={m['model']!r}, {self.precision})"

    # --- kinematics --------------------------------------------------------------------
    def fk(self, actuator_lengths) -> np.ndarray:
        """Tip pose (4, 4) from the generated C."""
        with self._lock:
            self._load(actuator_lengths)
            self._check(self._call_fk())
            return self._T.copy()

    def jacobian(self, actuator_lengths) -> np.ndarray:
        """Jacobian (6, n) from the generated C (rows: ∂p/∂q, then ω; base frame)."""
        with self._lock:
            self._load(actuator_lengths)
            self._check(self._call_j())
            return self._J.copy()

    def fk_jacobian(self, actuator_lengths) -> tuple[np.ndarray, np.ndarray]:
        with self._lock:
            self._load(actuator_lengths)
            self._check(self._call_fkj())
            return self._T.copy(), self._J.copy()

    def controller(self, dt: float) -> "CController":
        """A C controller state with the defaults of ResolvedRateController(model, dt)."""
        return CController(self, dt)

    def controller_like(self, controller) -> "CController":
        """A C controller with the weights and limits of a Python ResolvedRateController."""
        return CController.like(self, controller)

    def ik(self) -> "CIK":
        """The generated IK (ccik_ik_solve_robot) with its own workspace."""
        return CIK(self)

    # --- internals -----------------------------------------------------------------------
    def _load(self, actuator_lengths):
        q = np.asarray(actuator_lengths, dtype=float)
        if q.shape != (self.n_actuators,):
            raise ValueError(f"actuator_lengths must have shape ({self.n_actuators},), got {q.shape}")
        self._q[:] = q

    def _check(self, rc: int):
        if rc > 0:
            raise ValueError(f"actuator_lengths[{rc - 1}] = {self._q[rc - 1]}: lengths must be finite and positive")
        if rc < 0:
            raise ValueError(f"generated kinematics gave a non-finite output (entry {-rc - 1}) at "
                             f"{np.array2string(self._q, precision=6)}")


CONTROLLER_STATUS = ("solved", "max_iter", "infeasible", "qp_error", "model_error", "bad_input", "recovering")


def _config_type(real, n):
    class Config(ctypes.Structure):
        _fields_ = [(f, real) for f in ("dt", "gain", "orientation_gain", "position_weight", "orientation_weight",
                                        "damping", "rest_weight")] + \
                   [(f, real * n) for f in ("q_rest", "q_lo", "q_hi", "rate_lo", "rate_hi")] + [("max_iter", ctypes.c_int)] + \
                   [("scale", real * n), ("secondary", ctypes.c_int), ("posture_gain", real)]
    return Config


def _reference_type(real):
    class Ref(ctypes.Structure):
        _fields_ = [("position", real * 3), ("velocity", real * 3), ("has_orientation", ctypes.c_int),
                    ("orientation", real * 9), ("angular_velocity", real * 3)]
    return Ref


def _result_type(real, n):
    class Result(ctypes.Structure):
        _fields_ = [("dq", real * n), ("pressures", real * n), ("error", real * 6), ("position_error", real),
                    ("orientation_error", real), ("status", ctypes.c_int), ("qp_status", ctypes.c_int),
                    ("iterations", ctypes.c_int), ("flags", ctypes.c_int)]
    return Result


@dataclass
class CControlStep:
    """One step of the C controller (fields as ccik.control.ControlStep; status names from
    ccik_controller.h: solved, max_iter, infeasible, qp_error, model_error)."""

    q_next: np.ndarray
    dq: np.ndarray
    pressures: np.ndarray
    error: np.ndarray
    position_error: float
    orientation_error: float
    status: str
    qp_status: int
    iterations: int
    flags: int = 0


class CController:
    """The generated `ccik_controller` driven from Python (one C state object per instance).
    Threads may share it: `step` and `set_reference` hold the object's lock (pass the reference
    to `step` so that it cannot be replaced by another thread between the two calls)."""

    def __init__(self, glib: "GeneratedLibrary", dt: float):
        if "controller" not in glib.what:
            raise ValueError(f"{glib.folder} was generated without the controller (--what ...,controller)")
        lib, n, real = glib.lib, glib.n_actuators, glib._ctype
        self.glib, self.n = glib, n
        self._Config, self._Ref, self._Result = _config_type(real, n), _reference_type(real), _result_type(real, n)
        lib.ccik_controller_sizeof.restype = ctypes.c_size_t
        self._mem = (ctypes.c_char * lib.ccik_controller_sizeof())()
        lib.ccik_controller_init.argtypes = [_VP, real]
        lib.ccik_controller_init.restype = ctypes.c_int
        lib.ccik_controller_set_rate_limits.argtypes = [_VP]
        lib.ccik_controller_step.argtypes = [_VP, _VP, _VP, _VP, _VP]
        lib.ccik_controller_step.restype = ctypes.c_int
        if lib.ccik_controller_init(ctypes.addressof(self._mem), float(dt)) != 0:
            raise ValueError(f"dt must be positive and finite, got {dt!r}")
        self.config = self._Config.from_buffer(self._mem)  # the struct's first member
        self._ref, self._res = self._Ref(), self._Result()
        self._q = np.zeros(n, glib.dtype)
        self._qn = np.zeros(n, glib.dtype)
        args = [ctypes.addressof(self._mem), self._q.ctypes.data, ctypes.addressof(self._ref),
                self._qn.ctypes.data, ctypes.addressof(self._res)]
        step = lib.ccik_controller_step
        self._call = lambda: step(*args)
        self._lock = threading.RLock()

    @classmethod
    def like(cls, glib: "GeneratedLibrary", controller) -> "CController":
        """A C controller with the weights and limits of a Python ResolvedRateController."""
        L = controller.limits
        robot = controller.model.robot
        A, b = robot.sum_constraints()
        # the robot's own general equality rows (m ≠ 3, routing) are baked into the C step as such
        own = not robot.standard_layout and L.C.shape == A.shape and np.array_equal(L.C, A) and \
            np.array_equal(L.c_lo, b) and np.array_equal(L.c_hi, b)
        if (L.C.shape[0] and not own) or L.dynamic:
            raise ValueError("the C controller has no user rows (beyond the robot's own equality rows) and no "
                             "nonlinear pressure-rate limits")
        c = cls(glib, controller.dt)
        w, k = controller.tuning, c.config
        k.gain, k.orientation_gain = w.gain, w.orientation_gain
        k.position_weight, k.orientation_weight = w.position_weight, w.orientation_weight
        k.damping, k.rest_weight = w.damping, w.rest_weight
        k.q_rest[:], k.q_lo[:], k.q_hi[:] = list(w.q_rest), list(L.pos_lo), list(L.pos_hi)
        k.rate_lo[:], k.rate_hi[:] = list(L.rate_lo), list(L.rate_hi)
        k.scale[:] = list(controller.scale)
        k.secondary = {"lexicographic": 0, "nullspace": 1, "weighted": 2}[controller.secondary]
        k.posture_gain = w.posture_gain
        return c

    def set_reference(self, position, velocity=None, orientation=None, angular_velocity=None):
        with self._lock:
            self._set_reference(position, velocity, orientation, angular_velocity)

    def _set_reference(self, position, velocity=None, orientation=None, angular_velocity=None):
        r = self._ref
        r.position[:] = [float(v) for v in np.asarray(position, dtype=float).reshape(3)]
        r.velocity[:] = [0.0] * 3 if velocity is None else [float(v) for v in np.asarray(velocity, dtype=float).reshape(3)]
        r.has_orientation = orientation is not None
        if orientation is not None:
            r.orientation[:] = [float(v) for v in np.asarray(orientation, dtype=float).reshape(9)]
            r.angular_velocity[:] = [0.0] * 3 if angular_velocity is None else \
                [float(v) for v in np.asarray(angular_velocity, dtype=float).reshape(3)]

    def step(self, q, position=None, velocity=None, orientation=None, angular_velocity=None) -> CControlStep:
        """One C step from q [m]; the reference arguments (if given) replace the current one."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.n,):
            raise ValueError(f"q must have shape ({self.n},), got {q.shape}")
        with self._lock:
            if position is not None:
                self._set_reference(position, velocity, orientation, angular_velocity)
            self._q[:] = q
            rc = self._call()
            return self._result(rc)

    def _result(self, rc: int) -> CControlStep:
        if rc == 5:
            raise ValueError("ccik_controller_step: bad input (q not finite and positive, reference not "
                             "finite, an orientation that is not a rotation, or an invalid configuration)")
        r = self._res
        rows = 6 if self._ref.has_orientation else 3
        return CControlStep(self._qn.astype(float), np.array(r.dq[:], float), np.array(r.pressures[:], float),
                            np.array(r.error[:rows], float), float(r.position_error), float(r.orientation_error),
                            CONTROLLER_STATUS[rc], int(r.qp_status), int(r.iterations), int(r.flags))


IK_STATUS = ("converged", "max_iter", "stalled", "singular_start", "infeasible_limits", "qp_failed", "bad_input")


@dataclass
class CIKResult:
    """One run of the generated IK: q [m] and ccik_ik_info's fields."""

    q: np.ndarray
    status: str
    iterations: int
    position_error: float
    orientation_error: float
    cost: float

    @property
    def success(self) -> bool:
        return self.status == "converged"


class CIK:
    """ccik_ik_solve_robot of a generated folder: one LM run (no restarts) per call. Threads
    may share it: `solve` and `set_target` hold the object's lock (pass the target to `solve`)."""

    def __init__(self, glib: "GeneratedLibrary"):
        from ..ik.compiled import CInfo, COptions, CTarget

        if "ik" not in glib.what:
            raise ValueError(f"{glib.folder} was generated without the IK (--what ...,ik)")
        if glib.precision != "double":
            raise ValueError("the Python binding of the generated IK is double precision only (the C builds in "
                             "float: call it from C, or load the folder with real='double')")
        lib, n = glib.lib, glib.n_actuators
        self.n = n
        lib.ccik_ik_workspace_sizeof.restype = ctypes.c_size_t
        self._ws = (ctypes.c_double * (lib.ccik_ik_workspace_sizeof() // 8 + 1))()
        lib.ccik_ik_default_options.argtypes = [_VP]
        lib.ccik_ik_solve_robot.argtypes = [_VP] * 7
        lib.ccik_ik_solve_robot.restype = ctypes.c_int
        self.target, self.options, self.info = CTarget(), COptions(), CInfo()
        lib.ccik_ik_default_options(ctypes.byref(self.options))
        self._q0, self._q, self._q_rest = np.zeros(n), np.zeros(n), np.zeros(n)
        self.rest = np.array(glib.manifest["rest_lengths"])
        self.geometry = glib.manifest["geometry"]
        bent = glib.manifest.get("bent_start")  # robots with m ≠ 3 actuators or routing only
        self.bent_start = None if bent is None else np.array(bent, dtype=float)
        raw, prefix = getattr(lib, "_lib", lib), glib.manifest.get("prefix", "ccik")
        self.lb, self.ub = (np.array((ctypes.c_double * n).in_dll(raw, f"{prefix}_length_{k}")) for k in ("min", "max"))
        from ..models import MODELS

        module = MODELS.get(glib.manifest.get("model"))
        self.singular_straight = bool(getattr(module, "SINGULAR", False))
        args = [ctypes.byref(self.target), ctypes.byref(self.options), self._q0.ctypes.data,
                self._q_rest.ctypes.data, self._q.ctypes.data, ctypes.byref(self.info), ctypes.addressof(self._ws)]
        fn = lib.ccik_ik_solve_robot
        self._call = lambda: fn(*args)
        self._lock = threading.RLock()

    def set_target(self, position, orientation=None, direction=None, weight=None):
        """Position (3,) [m]; with orientation (3, 3): a pose target; with direction (3,): pointing."""
        if orientation is not None and direction is not None:
            raise ValueError("give orientation (a pose target) or direction (pointing), not both")
        # Shapes and types here (ValueError naming the argument); non-finite values go to C, which
        # reports them as the documented bad_input status.
        p = _real(position, "position", (3,))
        R = None if orientation is None else np.ravel(_real(orientation, "orientation", (3, 3)))
        z = None if direction is None else _real(direction, "direction", (3,))
        with self._lock:
            self._set_target(p, R, z, weight)

    def _set_target(self, p, R, z, weight):
        t = self.target
        t.p[:] = [float(v) for v in p]
        t.R[:] = [float(v) for v in np.eye(3).ravel()]
        t.z[:] = [0.0, 0.0, 0.0]
        t.kind, t.weight = 0, 0.0
        if R is not None:
            t.kind, t.R[:] = 1, [float(v) for v in R]
        elif z is not None:
            t.kind, t.z[:] = 2, [float(v) for v in z]
        if t.kind:
            t.weight = float(weight if weight is not None else self.default_weight)

    @property
    def default_weight(self) -> float:
        """The robot's total rest length [m] (each section's L0: the manifest's geometry)."""
        return float(np.sum(np.asarray(self.geometry).reshape(-1, 4)[:, 0]))

    def default_start(self) -> np.ndarray:
        """The start `solve` uses without q0: the rest lengths, or for a model that is singular
        when straight (Jones, Walker–Frazelle) the rest lengths bent slightly in every section,
        (+δ, 0, −δ) with δ = 1e-3 of its rest length (sums unchanged), as a straight start would
        always end in singular_start; then clipped into the limits (the C IK refuses a start
        outside them, and a rest length can be a limit, as octarm's lower ones are)."""
        q = self.rest.copy()
        if self.singular_straight and self.bent_start is not None:  # m ≠ 3 or routing: a consistent bend
            return np.clip(self.bent_start, self.lb, self.ub)
        if self.singular_straight:
            for i in range(0, self.n, 3):
                delta = 1e-3 * q[i]
                q[i] += delta
                q[i + 2] -= delta
        return np.clip(q, self.lb, self.ub)

    def solve(self, position=None, q0=None, q_rest=None, **target) -> CIKResult:
        """One run from q0 (default: default_start()) towards the target (set here, or before
        with set_target). ValueError for a wrong-shaped or non-numeric argument; non-finite
        values give the status bad_input (checked in C)."""
        if position is None and target:
            raise ValueError(f"{', '.join(target)} given without a position")
        q0 = self.default_start() if q0 is None else _real(q0, "q0", (self.n,))
        q_rest = self.rest if q_rest is None else _real(q_rest, "q_rest", (self.n,))
        with self._lock:
            if position is not None:
                self.set_target(position, **target)
            self._q0[:] = q0
            self._q_rest[:] = q_rest
            rc = self._call()
            return self._result(rc)

    def _result(self, rc: int) -> CIKResult:
        i = self.info
        return CIKResult(self._q.copy(), IK_STATUS[rc] if 0 <= rc < len(IK_STATUS) else str(rc), int(i.iterations),
                         float(i.position_error), float(i.orientation_error), float(i.cost))


def _real(value, name, shape):
    from ..inputs import real_array

    return real_array(value, name, shape)
