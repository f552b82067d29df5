"""The rod model ("cosserat") as a ccik Model: same entry points, the mechanics in its parameters.

Its parameter vector (`Model.geometry`, the symbolic functions' second argument) is the robot's
geometry (L0, d, ψ0, n_disks per section) followed by (EI [N·m²], w [N/m of rest length], GJ/EI)
per section, the gravity direction (unit, base frame) and the tip force [N, base frame]. One
compiled kernel serves every value of them (the Kind holds `nodes`, and the load levels where
the robot's load needs more than the default, `compiled_levels`).
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from .compiled import compiled_function
from .model import ROD_MODEL, Model, register_model
from .models import cosserat
from .models.chain import Kind, SymbolicKinematics
from .models.cosserat import RodSolveError
from .robot import Robot

_symbolic_cache: dict = {}


def rod_symbolic(kind: Kind) -> SymbolicKinematics:
    """CasADi Functions (actuator_lengths, parameters) of the rod: the fixed-iteration Newton solve
    over the Kind's load levels followed by the pose; NaN where the solve did not converge or the
    load parameter exceeds what those levels cover."""
    if kind in _symbolic_cache:
        return _symbolic_cache[kind]
    options = dict(kind.options)
    ns, nodes, levels = kind.n_sections, options["nodes"], options.get("levels", cosserat.COMPILED_LEVELS)
    f = cosserat.rod_functions(ns, nodes)
    n = 3 * ns
    q = ca.MX.sym("actuator_lengths", n)
    P = ca.MX.sym("geometry", cosserat.parameter_count(ns))
    xi = ca.MX.sym("xi")
    m, connected = cosserat.solve_moment_checked(f, q, P, ns, levels)
    T, err, load = f.pose(m, q, P)
    Tj, J, err_j, _ = f.pose_jacobian(m, q, P)
    nan = ca.DM.nan(1, 1)
    direct = ca.logic_and(load <= cosserat.LOAD_PER_LEVEL * levels, connected)
    ok, ok_j = ca.logic_and(direct, err <= cosserat.TOLERANCE), ca.logic_and(direct, err_j <= cosserat.TOLERANCE)
    T = ca.if_else(ok, T, nan * ca.DM.ones(16, 1))
    Tj = ca.if_else(ok_j, Tj, nan * ca.DM.ones(16, 1))
    J = ca.if_else(ok_j, J, nan * ca.DM.ones(6 * n, 1))
    T44 = ca.reshape(T, 4, 4).T
    pts = ca.if_else(ok, f.points(m, q, P, xi), nan * ca.DM.ones(3, ns))
    secs = ca.if_else(ok, f.sections(m, q, P), nan * ca.DM.ones(4 * ns, 4))
    name = f"cosserat_{ns}s_{kind.key}"
    inputs = ["actuator_lengths", "geometry"]
    sym = SymbolicKinematics(
        kind=kind,
        fk=ca.Function(f"fk_{name}", [q, P], [T44], inputs, ["tip_pose"]),
        fk_rowmajor=ca.Function(f"fkr_{name}", [q, P], [T], inputs, ["tip_pose"]),
        fk_jacobian=ca.Function(f"fkj_{name}", [q, P], [Tj, J], inputs, ["tip_pose", "jacobian"]),
        points=ca.Function(f"pts_{name}", [q, P, xi], [pts], inputs + ["xi"], ["points"]),
        sections=ca.Function(f"sec_{name}", [q, P], [secs], inputs, ["sections"]),
    )
    _symbolic_cache[kind] = sym
    return sym


_moment_cache: dict = {}


def _moment_function(n_sections: int, nodes: int, levels: int = cosserat.COMPILED_LEVELS,
                     compiled: bool = False) -> ca.Function:
    """(q, P) → (m0, accepted) of the compiled path's solve (the same levels, iterations and
    branch checks), in the VM, or compiled=True: as compiled C (built at first use) where a
    compiler is available."""
    key = (n_sections, nodes, levels)
    if compiled:
        if key + (True,) not in _moment_cache:
            f = _moment_function(n_sections, nodes, levels)
            _moment_cache[key + (True,)] = compiled_function(f) or f
        return _moment_cache[key + (True,)]
    if key not in _moment_cache:
        f = cosserat.rod_functions(n_sections, nodes)
        q = ca.MX.sym("q", 3 * n_sections)
        P = ca.MX.sym("P", cosserat.parameter_count(n_sections))
        m, connected = cosserat.solve_moment_checked(f, q, P, n_sections, levels)
        _, err, load = f.pose(m, q, P)
        ok = ca.logic_and(ca.logic_and(connected, err <= cosserat.TOLERANCE), load <= cosserat.LOAD_PER_LEVEL * levels)
        _moment_cache[key] = ca.Function(f"rod_moment_{n_sections}s_{nodes}_{levels}", [q, P], [m, ok])
    return _moment_cache[key]


def compiled_levels(robot: Robot, nodes: int, P) -> int:
    """The compiled solve's load levels for this robot and parameters P: COMPILED_LEVELS where
    the load parameter Λ at the longest lengths (where Λ is largest) is within DIRECT_LOAD_LIMIT,
    else one per cosserat.HEAVY_LOAD_PER_LEVEL of it, rounded up to COMPILED_LEVELS times a power
    of two (so that arms of similar loads share one compiled kernel and driver), at most
    MAX_COMPILED_LEVELS (beyond: the adaptive continuation)."""
    f = cosserat.rod_functions(robot.n_sections, nodes)
    q_max = np.asarray(robot.length_limits, float)[:, 1]
    load = float(f.pose(ca.DM.zeros(3, 1), q_max, P)[2])
    if not (np.isfinite(load) and load > cosserat.DIRECT_LOAD_LIMIT):
        return cosserat.COMPILED_LEVELS
    needed = math.ceil(load / cosserat.HEAVY_LOAD_PER_LEVEL)
    levels = cosserat.COMPILED_LEVELS
    while levels < needed and levels < cosserat.MAX_COMPILED_LEVELS:
        levels *= 2
    return int(min(levels, cosserat.MAX_COMPILED_LEVELS))


def continuation_solve(n_sections: int, nodes: int, q, P):
    """(T (16,), J (6n,), m0) by adaptive load continuation from the unloaded arc, or
    RodSolveError with the reason (cosserat.continuation_moment)."""
    f = cosserat.rod_functions(n_sections, nodes)
    m = cosserat.continuation_moment(f, q, P, n_sections)
    T, J, err, load = f.pose_jacobian(m, q, P)
    T, J, err = np.array(T).ravel(), np.array(J).ravel(), float(err)
    if not (err <= cosserat.TOLERANCE and np.isfinite(T).all() and np.isfinite(J).all()):
        raise RodSolveError(
            f"model 'cosserat': no static equilibrium found for actuator lengths "
            f"{np.array2string(np.asarray(q), precision=6)} (tip moment residual {err:.3g} rad, "
            f"Λ = {float(load):.4g}): the load is too large for the solver or the rod buckles")
    return T, J, m


class CosseratModel(Model):
    """Static rod under its weight and a tip force (ccik/models/cosserat.py). `mechanics` holds
    the SI values; a configuration it cannot solve, or where the rod buckles, raises RodSolveError."""

    sections_are_arcs = False  # under load a section bends unevenly

    def __init__(self, robot: Robot, nodes: int, mechanics: cosserat.Mechanics, compiled: bool = True):
        if not robot.standard_layout:  # its section coordinates are written for three actuators
            raise ValueError("model 'cosserat': m ≠ 3 actuators per section (or actuator_angles, per-actuator radii, "
                             "tendon_routing = 'base') not supported by the rod model yet; use jones, godage or allen")
        self.mechanics = mechanics
        # the compiled solve's load levels: part of the symbolic model (its Kind), from the load
        # this robot carries (compiled_levels); the default where it carries little
        self.levels = compiled_levels(robot, int(nodes), np.concatenate([robot.geometry, mechanics.vector()]))
        options = (("nodes", int(nodes)),)
        if self.levels != cosserat.COMPILED_LEVELS:
            options = (("levels", self.levels),) + options
        kind = Kind(cosserat.NAME, options, robot.n_sections)
        super().__init__(robot, kind, compiled=compiled)
        self.options = {"nodes": int(nodes), **{k: getattr(mechanics, k) for k in (
            "bending_stiffness", "linear_weight", "torsional_stiffness", "gravity_direction", "tip_force")}}

    def __repr__(self):
        return f"Model('cosserat', robot={self.robot.name!r}, nodes={self.options['nodes']}, levels={self.levels})"

    def _symbolic(self, kind: Kind) -> SymbolicKinematics:
        return rod_symbolic(kind)

    def _parameter_vector(self, robot: Robot) -> np.ndarray:
        return np.concatenate([robot.geometry, self.mechanics.vector()])

    @property
    def parametric_function(self) -> ca.Function:
        """CasADi Function (actuator_lengths, parameters) → tip_pose (one load level, no
        continuation; NaN where it does not converge); parameters as `geometry` (module doc)."""
        return self.symbolic.fk

    # --- the solve's failure path: load continuation, else RodSolveError ------------------
    def _evaluate_checked(self, actuator_lengths, allow_outside_limits: bool, jacobian: bool = False):
        self._load(actuator_lengths)
        rc = self._eval_fkj() if jacobian else self._eval_fk()
        if rc > 0:
            self._fail(rc, actuator_lengths)
        if not allow_outside_limits:  # before any continuation: out-of-limit lengths cost no solve
            self._check_limits(self._q)
        if rc < 0:
            self._continue()

    def _continue(self):
        """Retry the solve with load continuation into the buffers, or raise RodSolveError."""
        T, J, _ = continuation_solve(self.robot.n_sections, self.options["nodes"], self._q, self.geometry)
        self._T[:] = T.reshape(4, 4)
        self._J[:] = J.reshape(6, self.n_actuators)

    def base_moment(self, actuator_lengths) -> np.ndarray:
        """(3,) internal moment at the base [N·m, base frame] of the solved rod."""
        q = self._validated(actuator_lengths, allow_outside_limits=True)
        return self._moment(q)

    def _moment(self, q) -> np.ndarray:
        f = _moment_function(self.robot.n_sections, self.options["nodes"], self.levels,
                             compiled=self._kernels is not None)
        m, ok = f(q, self.geometry)
        m = np.array(m).ravel()
        if not float(ok):
            m = continuation_solve(self.robot.n_sections, self.options["nodes"], q, self.geometry)[2]
        return m

    def backbone(self, actuator_lengths, points_per_section: int = 20,
                 allow_outside_limits: bool = False) -> np.ndarray:
        """As Model.backbone: points at ξ = k/points_per_section of each section [m]; between the
        RK4 nodes the load's correction is a cubic Hermite interpolant (exactly zero unloaded)."""
        if isinstance(points_per_section, bool) or not isinstance(points_per_section, (int, np.integer)) \
                or points_per_section < 1:
            raise ValueError(f"points_per_section must be a positive integer, got {points_per_section!r}")
        q = self._validated(actuator_lengths, allow_outside_limits)
        m = self._moment(q)
        f = cosserat.rod_functions(self.robot.n_sections, self.options["nodes"])
        xi = np.arange(1, points_per_section + 1) / points_per_section
        pts = np.array(f.points.map(points_per_section)(m, q, self.geometry, xi.reshape(1, -1)))
        pts = pts.reshape(3, points_per_section, self.robot.n_sections).transpose(2, 1, 0).reshape(-1, 3)
        return np.vstack([np.zeros(3), pts])

    def section_transforms(self, actuator_lengths, allow_outside_limits: bool = False) -> np.ndarray:
        q = self._validated(actuator_lengths, allow_outside_limits)
        f = cosserat.rod_functions(self.robot.n_sections, self.options["nodes"])
        return np.array(f.sections(self._moment(q), q, self.geometry)).reshape(self.robot.n_sections, 4, 4)

    def fk_batch(self, actuator_lengths, allow_outside_limits: bool = False) -> np.ndarray:
        Q = self._batch_lengths(actuator_lengths)
        self._check_batch_sums(Q, allow_outside_limits)
        N = Q.shape[0]
        out = np.empty((N, 4, 4))
        if N and self._kernels is not None:
            Q = np.ascontiguousarray(Q)
            self._kernels.fk_batch(N, Q.ctypes.data, self.geometry.ctypes.data, out.ctypes.data)
        elif N:
            out[:] = np.array(self.symbolic.fk_rowmajor.map(N, "serial")(Q.T, self.geometry)).T.reshape(N, 4, 4)
        for row in np.flatnonzero(~np.isfinite(out).all(axis=(1, 2))):
            out[row] = self._fk_checked(Q[row], allow_outside_limits=True)
        return out

    def fk_jacobian_batch(self, actuator_lengths, allow_outside_limits: bool = False):
        Q = self._batch_lengths(actuator_lengths)
        self._check_batch_sums(Q, allow_outside_limits)
        N, n = Q.shape[0], self.n_actuators
        T, J = np.empty((N, 4, 4)), np.empty((N, 6, n))
        if N and self._kernels is not None:
            Q = np.ascontiguousarray(Q)
            rc = np.zeros(N, dtype=np.intc)
            self._kernels.fk_jacobian_batch(N, Q.ctypes.data, self.geometry.ctypes.data, T.ctypes.data,
                                            J.ctypes.data, rc.ctypes.data)
            bad = np.flatnonzero(rc)
        else:
            bad = range(N)
        for row in bad:
            T[row], J[row] = self._fk_jacobian_checked(Q[row], allow_outside_limits=True)
        return T, J


def make_cosserat_model(robot: Robot, bending_stiffness=None, linear_weight=None, gravity_direction=(0.0, 0.0, -1.0),
                        tip_force=(0.0, 0.0, 0.0), torsional_stiffness=None, nodes=cosserat.DEFAULT_NODES,
                        compiled: bool = True) -> CosseratModel:
    cosserat.check_options(nodes=nodes, gravity_direction=gravity_direction, tip_force=tip_force)
    mech = cosserat.mechanics(robot, bending_stiffness, linear_weight, gravity_direction, tip_force,
                              torsional_stiffness)
    return CosseratModel(robot, nodes, mech, compiled=compiled)


register_model(ROD_MODEL, make_cosserat_model)
