"""Static Kirchhoff (Cosserat) rod: each section's constant-curvature arc, sagging under its own
weight and a tip force (conventions.md, "The rod model").

The actuator lengths give each section's unloaded arc exactly as Allen's model does: its
intrinsic curvature and its length. The rod is inextensible and unshearable, with bending
stiffness EI and torsional stiffness GJ [N·m²] per section, a weight w [N/m] per unit *rest*
length (mass conserved: w·L0/L per unit current length), gravity along a unit vector in the base
frame, and a force [N] at the tip (base frame). The tip carries no moment.

The BVP is solved by single shooting on the base internal moment m(0) (3 unknowns; the internal
force is known in closed form because every load has a fixed direction), with a fixed number of
RK4 steps per section, and Newton's method with a fixed number of iterations, each one a call of
a generated function, so the whole solve compiles to C. The state is integrated *relative to the
intrinsic arc*: within a section R(s) = R_b·Q(s)·R*(s) and p(s) = p_b + R_b·(p*(s) + z(s)), with
(R*, p*) the exact arc (Allen's closed form) and (Q, z) the load's correction (Q a quaternion).
Without load the moment is exactly zero, Q stays exactly the identity quaternion and z exactly
zero, so the pose is the exact arc to rounding, whatever the step count.

Jacobians are implicit differentiation at the solution: dm0/dq = −(∂r/∂m0)⁻¹·∂r/∂q with r the tip
moment. A solve whose final residual is above tolerance, or that fails the branch or stability
checks, gives NaN in the compiled kernel; the Python model then retries with adaptive load
continuation and raises RodSolveError if that fails too (or the rod buckles).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from ..robot import ACTUATORS_PER_SECTION, GEOMETRY_PER_SECTION
from . import allen
from .arc import SectionGeometry

NAME = "cosserat"
POISSON = 0.3  # default GJ = EI/(1 + ν), ν = 0.3 (isotropic, G = E/(2(1+ν)), J = 2I)
DEFAULT_NODES = 8  # RK4 steps per section
NEWTON_ITERATIONS = 5  # at the full load (and per continuation level), fixed: the compiled solve has no branches
# The load parameter Λ = (|F|₁ + Σ W_i)·length²/EI_min (W_i a section's weight, length the arm's
# arc length) bounds the load's bending moment in units of EI/length. The compiled solve applies
# the load in COMPILED_LEVELS equal levels (INTERMEDIATE_ITERATIONS Newton steps at each
# intermediate one, NEWTON_ITERATIONS at the full load) and is accepted for Λ ≤ DIRECT_LOAD_LIMIT
# only when it passes the branch checks below; otherwise the load is raised by the adaptive
# continuation (first step Λ = LOAD_STEP), which follows the branch that starts at the unloaded
# arc, or the solve fails with RodSolveError.
COMPILED_LEVELS = 3
INTERMEDIATE_ITERATIONS = 2
LOAD_PER_LEVEL = 3.0
DIRECT_LOAD_LIMIT = LOAD_PER_LEVEL * COMPILED_LEVELS
# A model whose robot carries more load than that (at its longest lengths) compiles more levels,
# one per HEAVY_LOAD_PER_LEVEL (below LOAD_PER_LEVEL: headroom for the heaviest arms, where two
# Newton steps from the secant predictor can still lose the branch on levels of 3), up to
# MAX_COMPILED_LEVELS, and accepts up to LOAD_PER_LEVEL per level: the compiled solve (the
# kernels, the controller's Functions) then covers its loads, and the adaptive continuation is
# left for the rest.
HEAVY_LOAD_PER_LEVEL = 2.5
MAX_COMPILED_LEVELS = 48
LOAD_STEP = 2.0
# Branch checks. A level's solution is accepted as the continuation of the previous one only if
# the base moment moved by at most MAX_LEVEL_CHANGE (in units of EI_min/length, 1-norm: rad of
# bend): a Newton jump to another equilibrium (a rod curled through its base) moves it by several.
# The compiled solve applies this to each of its levels and hands over to the adaptive
# continuation (continuation_moment) when any level moved more. That continuation halves its
# step when Newton needs more than CONTINUATION_ITERATIONS iterations or the moment moves more,
# and gives up (RodSolveError) below MIN_LOAD_FRACTION_STEP or after MAX_CONTINUATION_STEPS.
# Both also require the equilibrium to be stable (_hurwitz_margin > 0), else the rod buckles.
MAX_LEVEL_CHANGE = 0.5
# The compiled solve's levels may move the moment by more under a large load: at most
# LEVEL_SHARE_OF_BOUND times Λ/levels, what one level's load adds at fixed geometry (lever arms
# ≤ the arm's length); the arm's own bending lengthens the lever arms of a tip force and weight,
# so a level on the branch can move it by more than Λ/levels (1.2× measured on OctArm under a
# tip force), while a jump to another branch moves it by up to 2Λ. Below that the level is
# accepted; above it the adaptive continuation decides.
LEVEL_SHARE_OF_BOUND = 1.5
CONTINUATION_ITERATIONS = 8
MIN_LOAD_FRACTION_STEP = 1e-4
# A step ending at an unstable equilibrium is retried at half its length until it is this short
# (a load fraction); only then is the rod said to buckle (at that fraction).
BUCKLING_RESOLUTION = 1e-3
MAX_CONTINUATION_STEPS = 2000
# rad: the solve is accepted when the tip moment left, times arm length over the smallest EI,
# is below this (the curvature error it implies, integrated over the arm: the tip is then
# within about TOLERANCE·length of the converged rod)
TOLERANCE = 1e-9
MECHANICS_PER_SECTION = 3  # EI [N·m²], w [N/m of rest length], GJ/EI
GLOBAL_MECHANICS = 6  # gravity direction (3), tip force (3)
MAX_NODES = 64

OPTIONS = {
    "bending_stiffness": None,
    "linear_weight": None,
    "gravity_direction": (0.0, 0.0, -1.0),
    "tip_force": (0.0, 0.0, 0.0),
    "torsional_stiffness": None,
    "nodes": DEFAULT_NODES,
}
SINGULAR = False
ORTHONORMAL = True


class RodSolveError(ArithmeticError):
    """The rod's static equilibrium was not found (Newton, then load continuation, failed): the
    load is too large for the solver, or the rod buckles. No pose is returned."""


def parameter_count(n_sections: int) -> int:
    """Length of the rod model's parameter vector: geometry, mechanics per section, then global."""
    return (GEOMETRY_PER_SECTION + MECHANICS_PER_SECTION) * n_sections + GLOBAL_MECHANICS


@dataclass(frozen=True)
class Mechanics:
    """SI mechanics of the rod, one entry per section: EI [N·m²], w [N/m per rest length],
    GJ [N·m²]; gravity a unit vector and the tip force [N], both in the base frame."""

    bending_stiffness: tuple
    linear_weight: tuple
    torsional_stiffness: tuple
    gravity_direction: tuple
    tip_force: tuple

    def vector(self) -> np.ndarray:
        """The mechanics part of the parameter vector: (EI, w, GJ/EI) per section, g, F."""
        per = [(ei, w, gj / ei) for ei, w, gj in zip(self.bending_stiffness, self.linear_weight,
                                                   self.torsional_stiffness)]
        return np.array([v for row in per for v in row] + list(self.gravity_direction) + list(self.tip_force))


def _number(field: str, value) -> float:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{field} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{field} must be finite, got {value!r}")
    return v


def _per_section(field: str, value, n: int, positive: bool) -> tuple:
    values = list(value) if isinstance(value, (list, tuple, np.ndarray)) else [value] * n
    if len(values) != n:
        raise ValueError(f"{field} must be one value or {n} (one per section), got {len(values)}")
    out = []
    for i, v in enumerate(values):
        f = _number(f"{field}[{i}]", v)
        if positive and not f > 0:
            raise ValueError(f"{field}[{i}] must be positive, got {v!r}")
        if not positive and f < 0:
            raise ValueError(f"{field}[{i}] must be non-negative, got {v!r}")
        out.append(f)
    return tuple(out)


def _vector3(field: str, value) -> tuple:
    values = list(value) if isinstance(value, (list, tuple, np.ndarray)) else None
    if values is None or len(values) != 3:
        raise ValueError(f"{field} must be 3 numbers, got {value!r}")
    return tuple(_number(f"{field}[{i}]", v) for i, v in enumerate(values))


def check_options(bending_stiffness=None, linear_weight=None, gravity_direction=(0, 0, -1), tip_force=(0, 0, 0),
                  torsional_stiffness=None, nodes=DEFAULT_NODES):
    if isinstance(nodes, bool) or not isinstance(nodes, (int, np.integer)) or not 1 <= nodes <= MAX_NODES:
        raise ValueError(f"option nodes must be an integer in [1, {MAX_NODES}], got {nodes!r}")
    g = _vector3("gravity_direction", gravity_direction)
    norm = math.sqrt(sum(v * v for v in g))
    if abs(norm - 1.0) > 1e-9:
        raise ValueError(f"gravity_direction must be a unit vector (norm within 1e-9 of 1, then normalised), "
                         f"got {gravity_direction!r} (norm {norm:.17g})")
    _vector3("tip_force", tip_force)


def mechanics(robot, bending_stiffness=None, linear_weight=None, gravity_direction=(0, 0, -1),
              tip_force=(0, 0, 0), torsional_stiffness=None) -> Mechanics:
    """Resolved mechanics: options first, else the robot file's per-section values; EI is required
    (no default stiffness is physical), weight defaults to 0 (no sag), GJ to EI/(1 + ν)."""
    n = robot.n_sections
    if bending_stiffness is None:
        file_values = [getattr(s, "bending_stiffness", None) for s in robot.sections]
        if any(v is None for v in file_values):
            raise ValueError("bending_stiffness [N·m²] is required for model 'cosserat' (pass bending_stiffness= "
                             "or declare it per section in the robot file)")
        bending_stiffness = file_values
    ei = _per_section("bending_stiffness", bending_stiffness, n, positive=True)
    if linear_weight is None:
        linear_weight = [getattr(s, "linear_weight", None) or 0.0 for s in robot.sections]
    w = _per_section("linear_weight", linear_weight, n, positive=False)
    if torsional_stiffness is None:
        gj = tuple(e / (1 + POISSON) for e in ei)
    else:
        gj = _per_section("torsional_stiffness", torsional_stiffness, n, positive=True)
    g = _vector3("gravity_direction", gravity_direction)
    norm = math.sqrt(sum(v * v for v in g))
    if abs(norm - 1.0) > 1e-9:
        raise ValueError(f"gravity_direction must be a unit vector (norm within 1e-9 of 1, then normalised), "
                         f"got {gravity_direction!r} (norm {norm:.17g})")
    return Mechanics(ei, w, gj, tuple(v / norm for v in g), _vector3("tip_force", tip_force))


# --- symbolic integration --------------------------------------------------------------------
def _cross(a, b):
    return ca.vertcat(a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _rotate(qq, v, inverse=False):
    """Rotate v by the unit quaternion qq = (w, x, y, z) (or by its inverse)."""
    w, r = qq[0], qq[1:4]
    t = 2 * _cross(r, v)
    if inverse:  # by the conjugate (w, −r)
        return v - w * t + _cross(r, t)
    return v + w * t + _cross(r, t)


def _quat_rate(qq, omega):
    """d qq/ds for body angular rate omega: ½·qq ⊗ (0, omega)."""
    w, x, y, z = qq[0], qq[1], qq[2], qq[3]
    a, b, c = omega[0], omega[1], omega[2]
    return 0.5 * ca.vertcat(-x * a - y * b - z * c, w * a + y * c - z * b, w * b + z * a - x * c, w * c + x * b - y * a)


def _quat_matrix(qq):
    w, x, y, z = qq[0], qq[1], qq[2], qq[3]
    return ca.vertcat(
        ca.horzcat(1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        ca.horzcat(2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        ca.horzcat(2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    )


def _rot_z3(angle):
    c, s = ca.cos(angle), ca.sin(angle)
    return ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))


class _Layout:
    """Slices of the parameter vector P for n sections."""

    def __init__(self, n):
        self.n = n
        self.geometry_end = GEOMETRY_PER_SECTION * n
        self.mech_end = self.geometry_end + MECHANICS_PER_SECTION * n

    def geometry(self, P, i):
        g = P[GEOMETRY_PER_SECTION * i: GEOMETRY_PER_SECTION * (i + 1)]
        return SectionGeometry(rest_length=g[0], radius=g[1], n_disks=g[3]), g[2]

    def mech(self, P, i):
        k = self.geometry_end + MECHANICS_PER_SECTION * i
        return P[k], P[k + 1], P[k + 2]  # EI, w, GJ/EI

    def gravity(self, P):
        return P[self.mech_end: self.mech_end + 3]

    def tip_force(self, P):
        return P[self.mech_end + 3: self.mech_end + 6]


def _arc(coords, offset, xi):
    """(R*, p*) of the exact arc at fraction xi, actuator 1 at ψ0 = offset (Allen's closed form)."""
    T0 = allen.transform_of_coordinates(coords, xi)
    Rz = _rot_z3(offset)
    return Rz @ T0[:3, :3] @ Rz.T, Rz @ T0[:3, 3]


# The integration is an MX graph of small SX Functions (one RK4 step, a section's start and
# end), so that the generated C stays small and the derivatives are those Functions' own.
_STEP_PARAMETERS = 15  # (u, v, s), ψ0, 1/EI, 1/GJ − 1/EI, F_b (3), g_b (3), W_after, W_i, ξ_a


def _rates(xi, y, c):
    """d(qq, z, m_b)/ds at fraction xi, the section's constants c (_STEP_PARAMETERS)."""
    qq, mm = y[0:4], y[7:10]
    inv_ei, c_tw, F_b, g_b, W_after, W_i = c[4], c[5], c[6:9], c[9:12], c[12], c[13]
    R_s, _ = _arc(c[0:3], c[3], xi)
    t = R_s[:, 2]
    n_b = F_b + g_b * (W_after + W_i * (1 - xi))  # internal force: the load beyond s [N]
    x = _rotate(qq, mm, inverse=True)
    omega = x * inv_ei + c_tw * t * ca.dot(t, x)  # R*·K⁻¹·R*ᵀ·x, K = diag(EI, EI, GJ)
    tq = _rotate(qq, t)
    return ca.vertcat(_quat_rate(qq, omega), tq - t, -_cross(tq, n_b))


@lru_cache(maxsize=None)
def _step_functions(nodes: int):
    """SX Functions: (y, c) → y after one RK4 step of ξ = 1/nodes; (y, c) → z' at ξ_a."""
    y, c = ca.SX.sym("y", 10), ca.SX.sym("c", _STEP_PARAMETERS)
    h_xi = 1.0 / nodes
    h = c[2] * h_xi
    xa = c[14]
    k1 = _rates(xa, y, c)
    k2 = _rates(xa + 0.5 * h_xi, y + 0.5 * h * k1, c)
    k3 = _rates(xa + 0.5 * h_xi, y + 0.5 * h * k2, c)
    k4 = _rates(xa + h_xi, y + h * k3, c)
    y_next = y + (h / 6) * (k1 + 2 * k2 + 2 * k3 + k4)
    step = ca.Function(f"rod_rk4_{nodes}", [y, c], [y_next])
    rate = ca.Function("rod_z_rate", [y, c], [_rates(xa, y, c)[4:7]])
    return step, rate


@lru_cache(maxsize=None)
def _glue_functions():
    """SX Functions of a section's start and end (see _integrate)."""
    R_b, p_b, m = ca.SX.sym("R_b", 3, 3), ca.SX.sym("p_b", 3), ca.SX.sym("m", 3)
    F, g = ca.SX.sym("F", 3), ca.SX.sym("g", 3)
    begin = ca.Function("rod_begin", [R_b, m, F, g], [R_b.T @ m, R_b.T @ F, R_b.T @ g])
    y, coords, offset = ca.SX.sym("y", 10), ca.SX.sym("coords", 3), ca.SX.sym("offset")
    qq = y[0:4]
    qq = qq / ca.sqrt(ca.dot(qq, qq))  # exactly 1 without load
    R_s, p_s = _arc(coords, offset, 1.0)
    R_loc, p_loc = _quat_matrix(qq) @ R_s, p_s + y[4:7]
    end = ca.Function("rod_end", [y, coords, offset, R_b, p_b],
                      [R_b @ R_loc, p_b + R_b @ p_loc, R_b @ y[7:10], R_loc, p_loc])
    l, geom = ca.SX.sym("l", 3), ca.SX.sym("geom", GEOMETRY_PER_SECTION)
    coordinates = ca.Function("rod_coords", [l, geom], [allen.section_coordinates(
        l[0], l[1], l[2], SectionGeometry(rest_length=geom[0], radius=geom[1], n_disks=geom[3]))])
    xi = ca.SX.sym("xi")
    _, p_x = _arc(coords, offset, xi)
    arc = ca.Function("rod_arc", [coords, offset, xi], [p_x])
    return begin, end, coordinates, arc


def _integrate(m0, q, P, n_sections, nodes, record=False):
    """Shoot from the base with internal moment m0 [N·m, base frame] through every section (MX).

    Returns (tip moment (3,), section end frames [(R, p)], local transforms [(R_loc, p_loc)],
    node records per section [(ξ, z, z')] when record, Allen coordinates per section)."""
    lay = _Layout(n_sections)
    step, rate = _step_functions(nodes)
    begin, end, coordinates, _ = _glue_functions()
    g, F = lay.gravity(P), lay.tip_force(P)
    coords, weights = [], []
    for i in range(n_sections):
        geom = P[GEOMETRY_PER_SECTION * i: GEOMETRY_PER_SECTION * (i + 1)]
        coords.append(coordinates(q[ACTUATORS_PER_SECTION * i: ACTUATORS_PER_SECTION * (i + 1)], geom))
        weights.append(lay.mech(P, i)[1] * geom[0])  # total weight of the section [N], conserved
    after = [0] * n_sections  # weight beyond each section's tip
    for i in range(n_sections - 2, -1, -1):
        after[i] = after[i + 1] + weights[i + 1]
    R_b, p_b, m = ca.MX.eye(3), ca.MX.zeros(3, 1), m0
    frames, local, records = [], [], []
    for i in range(n_sections):
        offset = P[GEOMETRY_PER_SECTION * i + 2]
        ei, _, ratio = lay.mech(P, i)
        m_b, F_b, g_b = begin(R_b, m, F, g)
        const = [coords[i], offset, 1 / ei, (1 / ratio - 1) / ei, F_b, g_b, after[i], weights[i]]
        y = ca.vertcat(1, 0, 0, 0, 0, 0, 0, m_b)
        rec = []
        for k in range(nodes):
            c = ca.vertcat(*const, k / nodes)
            if record:
                rec.append((k / nodes, y[4:7], rate(y, c)))
            y = step(y, c)
        if record:
            rec.append((1.0, y[4:7], rate(y, ca.vertcat(*const, 1.0))))
            records.append(rec)
        R_b, p_b, m, R_loc, p_loc = end(y, coords[i], offset, R_b, p_b)
        local.append((R_loc, p_loc))
        frames.append((R_b, p_b))
    return m, frames, local, records, coords


def _homogeneous(R, p):
    return ca.vertcat(ca.horzcat(R, p), ca.horzcat(ca.MX.zeros(1, 3), ca.MX.ones(1, 1)))


def _vee_skew(W):
    return 0.5 * ca.vertcat(W[2, 1] - W[1, 2], W[0, 2] - W[2, 0], W[1, 0] - W[0, 1])


@dataclass(frozen=True)
class RodFunctions:
    """The rod's CasADi pieces: one Newton step, and the pose/Jacobian at a solution."""

    step: ca.Function  # (m0, q, P) → m0 − (∂r/∂m0)⁻¹·r
    pose: ca.Function  # (m0, q, P) → (T row-major (16,), error, load parameter Λ)
    pose_jacobian: ca.Function  # (m0, q, P) → (T (16,), J row-major (6n,), error, Λ)
    points: ca.Function  # (m0, q, P, xi) → 3×n backbone points
    sections: ca.Function  # (m0, q, P) → stacked local transforms (4n×4)
    residual: ca.Function  # (m0, q, P) → tip moment (3,)
    newton: ca.Function  # (m0, q, P) → (Newton update of m0, error at m0, stability margin at m0)
    scale: ca.Function  # (q, P) → length/EI_min [1/(N·m)]: moment to rad of bend
    unloaded_inverse: ca.Function  # (q, P) → (∂r/∂m0)⁻¹ of the unloaded rod at m0 = 0 (3×3)
    step_margin: ca.Function  # (m0, q, P, unloaded_inverse) → (Newton update of m0, margin at m0)


def _hurwitz_margin(M):
    """min(a2, a0, a2·a1 − a0) of M's characteristic polynomial s³ − a2 s² + a1 s − a0: positive
    iff every eigenvalue of M has a positive real part (Routh–Hurwitz), in closed form."""
    a2 = M[0, 0] + M[1, 1] + M[2, 2]
    a1 = (M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0]) + (M[0, 0] * M[2, 2] - M[0, 2] * M[2, 0]) \
        + (M[1, 1] * M[2, 2] - M[1, 2] * M[2, 1])
    a0 = ca.det(M)
    return ca.fmin(ca.fmin(a2, a0), a2 * a1 - a0)


def inverse3(A):
    """Inverse of a 3×3 matrix by its adjugate (no pivoting branches: it generates to plain C)."""
    c0 = _cross(A[:, 1], A[:, 2])
    c1 = _cross(A[:, 2], A[:, 0])
    c2 = _cross(A[:, 0], A[:, 1])
    det = ca.dot(A[:, 0], c0)
    return ca.horzcat(c0, c1, c2).T / det


@lru_cache(maxsize=None)
def rod_functions(n_sections: int, nodes: int) -> RodFunctions:
    n = ACTUATORS_PER_SECTION * n_sections
    m0 = ca.MX.sym("m0", 3)
    q = ca.MX.sym("actuator_lengths", n)
    P = ca.MX.sym("parameters", parameter_count(n_sections))
    lay = _Layout(n_sections)
    r, frames, local, _, coords = _integrate(m0, q, P, n_sections, nodes)
    Jm = ca.jacobian(r, m0)
    Jm_inv = inverse3(Jm)
    tag = f"{n_sections}s_{nodes}"
    step = ca.Function(f"rod_step_{tag}", [m0, q, P], [m0 - Jm_inv @ r])
    # error: tip moment times arm length over the smallest EI [rad]
    length = sum(c[2] for c in coords)
    ei_min = lay.mech(P, 0)[0]
    for i in range(1, n_sections):
        ei_min = ca.fmin(ei_min, lay.mech(P, i)[0])
    # 1-norms (bounds of the 2-norms): |x| has a finite derivative at 0, √(x·x) does not, and
    # reverse-mode derivatives of the pose multiply these outputs' partials by a zero seed
    error = ca.sum1(ca.fabs(r)) * length / ei_min
    total = ca.sum1(ca.fabs(lay.tip_force(P)))
    for i in range(n_sections):
        total = total + lay.mech(P, i)[1] * P[GEOMETRY_PER_SECTION * i]
    load = total * length ** 2 / ei_min
    R, p = frames[-1]
    T = _homogeneous(R, p)
    pose = ca.Function(f"rod_pose_{tag}", [m0, q, P], [ca.vec(T.T), error, load])
    # implicit differentiation: dm0/dq = −Jm⁻¹ ∂r/∂q
    y = ca.vertcat(p, ca.vec(R), r)
    dy = ca.jacobian(y, ca.vertcat(m0, q))
    dm = -Jm_inv @ dy[12:15, 3:]
    dpose = dy[:12, 3:] + dy[:12, :3] @ dm
    cols = []
    for j in range(n):
        dR = ca.reshape(dpose[3:12, j], 3, 3)
        cols.append(ca.vertcat(dpose[:3, j], _vee_skew(dR @ R.T)))
    J = ca.horzcat(*cols)
    pose_jacobian = ca.Function(f"rod_posejac_{tag}", [m0, q, P], [ca.vec(T.T), ca.vec(J.T), error, load])
    # backbone: cubic Hermite of the correction z between nodes (exactly zero without load)
    xi = ca.MX.sym("xi")
    _, frames_r, _, records, coords_r = _integrate(m0, q, P, n_sections, nodes, record=True)
    arc = _glue_functions()[3]
    pts = []
    R_b, p_b = ca.MX.eye(3), ca.MX.zeros(3, 1)
    for i in range(n_sections):
        offset = P[GEOMETRY_PER_SECTION * i + 2]
        h = coords_r[i][2] / nodes
        rec = records[i]
        z_xi = None
        for k in range(nodes):
            xa, za, dza = rec[k]
            _, zb, dzb = rec[k + 1]
            t = (xi - xa) * nodes
            h00, h10 = 2 * t ** 3 - 3 * t ** 2 + 1, t ** 3 - 2 * t ** 2 + t
            h01, h11 = -2 * t ** 3 + 3 * t ** 2, t ** 3 - t ** 2
            zk = h00 * za + h10 * h * dza + h01 * zb + h11 * h * dzb
            # the last interval that starts at or before xi
            z_xi = zk if k == 0 else ca.if_else(xi >= xa, zk, z_xi)
        pts.append(p_b + R_b @ (arc(coords_r[i], offset, xi) + z_xi))
        R_b, p_b = frames_r[i]
    points = ca.Function(f"rod_points_{tag}", [m0, q, P, xi], [ca.horzcat(*pts)])
    sections = ca.Function(f"rod_sections_{tag}", [m0, q, P],
                           [ca.vertcat(*[_homogeneous(Rl, pl) for Rl, pl in local])])
    residual = ca.Function(f"rod_residual_{tag}", [m0, q, P], [r])
    # stability: the shooting Jacobian relative to the unloaded rod's (M = I without load). An
    # eigenvalue of M through zero is a bifurcation or a limit point of the equilibrium followed
    # from the unloaded arc (buckling); past it the state is not the one the arm settles in.
    r0 = _integrate(m0, q, _scale_mx(P, n_sections, 0.0), n_sections, nodes)[0]
    J0 = ca.substitute(ca.jacobian(r0, m0), m0, ca.DM.zeros(3, 1))
    margin = _hurwitz_margin(Jm @ inverse3(J0))
    newton = ca.Function(f"rod_newton_{tag}", [m0, q, P], [m0 - Jm_inv @ r, error, margin])
    unloaded_inverse = ca.Function(f"rod_unloaded_inverse_{tag}", [q, P], [inverse3(J0)])
    J0_inv = ca.MX.sym("unloaded_inverse", 3, 3)
    step_margin = ca.Function(f"rod_step_margin_{tag}", [m0, q, P, J0_inv],
                              [m0 - Jm_inv @ r, _hurwitz_margin(Jm @ J0_inv)])
    scale = ca.Function(f"rod_scale_{tag}", [q, P], [length / ei_min])
    return RodFunctions(step, pose, pose_jacobian, points, sections, residual, newton, scale, unloaded_inverse,
                        step_margin)


def solve_moment(functions: RodFunctions, q, P, levels: int = 1, iterations: int = NEWTON_ITERATIONS,
                 n_sections: int | None = None, intermediate_iterations: int | None = None):
    """MX graph of the base moment: `levels` equal load levels (continuation), `iterations`
    Newton steps at the full load and `intermediate_iterations` (default the same) at the others,
    which only start the next level."""
    m = ca.MX.zeros(3, 1)
    for k in range(1, levels + 1):
        P_k = P if k == levels else _scale_mx(P, n_sections, k / levels)
        its = iterations if k == levels or intermediate_iterations is None else intermediate_iterations
        for _ in range(its):
            m = functions.step(m, q, P_k)
    return m


def solve_moment_checked(functions: RodFunctions, q, P, n_sections: int, levels: int = COMPILED_LEVELS):
    """MX graph of the compiled solve (`levels` levels, as solve_moment) and a flag that is 1
    where every level's moment moved by at most max(MAX_LEVEL_CHANGE, LEVEL_SHARE_OF_BOUND·Λ/
    levels) and the equilibrium is stable at every level (at its last Newton step) and at the
    solution: the solve followed the branch from the unloaded arc and never crossed a buckling
    load (past the second critical load of a column the straight state is stable again, so the
    solution's own check is not enough). Where it is 0 the caller must not use the pose (the
    adaptive continuation decides)."""
    scale = functions.scale(q, P)
    load = functions.pose(ca.MX.zeros(3, 1), q, P)[2]
    allowed = ca.fmax(MAX_LEVEL_CHANGE, LEVEL_SHARE_OF_BOUND * load / levels)
    J0_inv = functions.unloaded_inverse(q, P)
    m = m_previous = ca.MX.zeros(3, 1)
    connected = ca.MX.ones(1, 1)
    for k in range(1, levels + 1):
        last = k == levels
        P_k = P if last else _scale_mx(P, n_sections, k / levels)
        m_start = m
        # secant predictor along the load (equal levels): Newton starts O(h²) from the level's
        # solution instead of O(h), so two steps track the branch under heavy loads
        if k > 1:
            m, m_previous = 2 * m - m_previous, m
        iterations = NEWTON_ITERATIONS if last else INTERMEDIATE_ITERATIONS
        for _ in range(iterations - 1):
            m = functions.step(m, q, P_k)
        m, level_margin = functions.step_margin(m, q, P_k, J0_inv)
        change = ca.sum1(ca.fabs(m - m_start)) * scale
        connected = ca.logic_and(connected, ca.logic_and(change <= allowed, level_margin > 0))
    margin = functions.step_margin(m, q, P, J0_inv)[1]  # at the solution, the unloaded inverse reused
    return m, ca.logic_and(connected, margin > 0)


def continuation_moment(functions: RodFunctions, q, P, n_sections: int) -> np.ndarray:
    """Base moment (3,) [N·m] by adaptive load continuation from the unloaded arc (numpy loop
    over the CasADi Newton step), or RodSolveError. Each step raises the load fraction λ by h from
    the last accepted solution (secant predictor); it is accepted when Newton converges within
    CONTINUATION_ITERATIONS iterations, the moment moved at most MAX_LEVEL_CHANGE, and the
    equilibrium is still stable; a step that ends unstable is halved down to BUCKLING_RESOLUTION,
    and then the rod buckles (RodSolveError)."""
    q = np.asarray(q, float)
    P = np.asarray(P, float)
    where = f"actuator lengths {np.array2string(q, precision=6)}"
    scale = float(functions.scale(q, P))
    _, _, load = functions.pose(np.zeros(3), q, P)
    load = float(load)
    if not (math.isfinite(load) and math.isfinite(scale)):
        raise RodSolveError(f"model 'cosserat': load parameter not finite for {where}")
    factors = _load_factors(n_sections)
    lam, m, m_prev, h_prev = 0.0, np.zeros(3), None, None
    h = min(1.0, LOAD_STEP / load) if load > 0 else 1.0
    steps = 0
    while lam < 1.0:
        steps += 1
        if steps > MAX_CONTINUATION_STEPS or h < MIN_LOAD_FRACTION_STEP:
            raise RodSolveError(
                f"model 'cosserat': load continuation stalled at load fraction {lam:.4g} (Λ = {load:.4g}, step "
                f"{h:.2g}, {steps} steps) for {where}: the load is too large for the solver or the rod buckles")
        h = min(h, 1.0 - lam)
        lam_new = 1.0 if h >= 1.0 - lam - 1e-12 else lam + h
        P_k = P * (1.0 + (lam_new - 1.0) * factors)
        guess = m if m_prev is None else m + (m - m_prev) * (h / h_prev)
        x, accepted, margin = guess, False, 0.0
        for it in range(CONTINUATION_ITERATIONS + 1):
            x_next, err, margin = functions.newton(x, q, P_k)
            if float(err) <= TOLERANCE:
                accepted = True
                break
            x = np.array(x_next).ravel()
            if not np.isfinite(x).all():
                break
        if accepted and np.abs(x - m).sum() * scale <= MAX_LEVEL_CHANGE:
            if not float(margin) > 0 and h > BUCKLING_RESOLUTION:
                # An unstable equilibrium after a long step may be another branch that the
                # moment check cannot tell apart (a tip force whose moment depends on the tip's
                # height alone): shorten the step. Buckling persists as the step shrinks.
                h *= 0.5
                continue
            if not float(margin) > 0:
                raise RodSolveError(
                    f"model 'cosserat': the rod buckles at load fraction {lam_new:.4g} of the given load (Λ = "
                    f"{load:.4g}; the equilibrium followed from the unloaded arc becomes unstable: the shooting "
                    f"Jacobian relative to the unloaded one has an eigenvalue through zero) for {where}")
            m_prev, h_prev, m, lam = m, h, x, lam_new
            if it <= 3:
                h *= 2.0
        else:
            h *= 0.5
    return m


def _load_factors(n_sections: int) -> np.ndarray:
    """1 at the parameter entries the load fraction scales (weights, tip force), else 0."""
    lay = _Layout(n_sections)
    f = np.zeros(parameter_count(n_sections))
    for i in range(n_sections):
        f[lay.geometry_end + MECHANICS_PER_SECTION * i + 1] = 1.0
    f[lay.mech_end + 3: lay.mech_end + 6] = 1.0
    return f


def _scale_mx(P, n_sections, lam):
    lay = _Layout(n_sections)
    scale = np.ones(parameter_count(n_sections))
    for i in range(n_sections):
        scale[lay.geometry_end + MECHANICS_PER_SECTION * i + 1] = lam
    scale[lay.mech_end + 3: lay.mech_end + 6] = lam
    return P * ca.DM(scale)
