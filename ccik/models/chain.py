"""From one section formula to the whole arm: chaining, Jacobians and the CasADi Functions.

The symbolic functions depend on the actuator lengths q (3 per section, or any number through
the Kind's constant actuator map, docs/conventions.md) and on the geometry
vector (rest_length, radius, offset, n_disks per section), so one compiled function serves every
robot with the same section count, model and options.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca

from ..robot import ACTUATORS_PER_SECTION, GEOMETRY_PER_SECTION
from .arc import SectionGeometry, deferred_scalars, jacobian_through_deferred
from . import MODELS


@dataclass(frozen=True)
class Kind:
    """What determines the symbolic model: name, options and section count (not the geometry)."""

    model: str
    options: tuple  # sorted (name, value) pairs
    n_sections: int
    # P as a tuple of rows: the section formulas' three lengths per section, v = P·q, for robots
    # with m ≠ 3 actuators, other angles or radii, or tendons routed from the base; None: v = q
    actuator_map: tuple | None = None

    @property
    def key(self) -> str:
        parts = [self.model, list(self.options), self.n_sections]
        if self.actuator_map is not None:
            parts.append([[float(v).hex() for v in row] for row in self.actuator_map])
        text = json.dumps(parts)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    @property
    def n_actuators(self) -> int:
        """Length of q: 3 per section, or the actuator map's column count."""
        if self.actuator_map is None:
            return ACTUATORS_PER_SECTION * self.n_sections
        return len(self.actuator_map[0])


@dataclass(frozen=True)
class SymbolicKinematics:
    """CasADi Functions of (actuator_lengths [m], geometry) for one Kind.

    fk:          → tip pose T (4×4, base frame)
    fk_rowmajor: → T row-major (16,), for the compiled path
    fk_jacobian: → (T row-major (16,), J row-major (6·n,)); J rows 0–2 ∂p/∂q, rows 3–5 ω with
                  Ṙ = [ω]×R, both in the base frame. Columns of a section whose published formula
                  is singular at this configuration are NaN.
    points:      (q, geometry, ξ) → 3×n_sections, the backbone point at fraction ξ of each section
    sections:    → each section's transform in its own base frame, stacked (4·n_sections × 4)
    """

    kind: Kind
    fk: ca.Function
    fk_rowmajor: ca.Function
    fk_jacobian: ca.Function
    points: ca.Function
    sections: ca.Function


def section_geometry(geometry: ca.SX, i: int) -> tuple[SectionGeometry, ca.SX]:
    g = geometry[GEOMETRY_PER_SECTION * i : GEOMETRY_PER_SECTION * (i + 1)]
    return SectionGeometry(rest_length=g[0], radius=g[1], n_disks=g[3]), g[2]


def _rot_z3(angle) -> ca.SX:
    c, s = ca.cos(angle), ca.sin(angle)
    return ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))


def _conjugated(T0, offset):
    """(R, p) of a section transform with actuator 1 at angle 0, for actuator 1 at ψ0 = offset."""
    Rz = _rot_z3(offset)
    return Rz @ T0[:3, :3] @ Rz.T, Rz @ T0[:3, 3]


def _section(module, options, lengths, geometry, i, xi):
    """Section i at fraction xi as (R, p), actuator offset ψ0 applied by conjugation with R_z(ψ0)."""
    geom, offset = section_geometry(geometry, i)
    return _conjugated(module.section_transform(lengths[0], lengths[1], lengths[2], geom, xi, **options), offset)


def _section_derivative(module, options, lengths, geometry, i):
    """(∂p/∂c, ∂vec(R)/∂c, ∂c/∂l) of section i (ξ = 1) in the model's section coordinates c.

    A model whose transform depends on the lengths only through a few coordinates (Allen: u, v,
    s) declares `section_coordinates` and `transform_of_coordinates`. Its derivative is taken in
    c, where R does not depend on s and p is linear in s, so one of the three directions is
    almost free, and is mapped to lengths after the composition by ∂c/∂l (constant for Allen).
    Other models use c = l (∂c/∂l is None).
    """
    geom, offset = section_geometry(geometry, i)
    coordinates = getattr(module, "section_coordinates", None)
    with deferred_scalars() as records:
        if coordinates is None:
            c, c_of_l = lengths, None
            T0 = module.section_transform(lengths[0], lengths[1], lengths[2], geom, 1.0, **options)
        else:
            c_of_l = coordinates(lengths[0], lengths[1], lengths[2], geom, **options)
            c = ca.SX.sym("c", c_of_l.numel())
            T0 = module.transform_of_coordinates(c, 1.0, **options)
    R, p = _conjugated(T0, offset)
    d = jacobian_through_deferred(ca.vertcat(p, ca.vec(R)), c, records)
    if c_of_l is None:
        return d[:3, :], d[3:, :], None
    d = ca.substitute(d, c, c_of_l)
    return d[:3, :], d[3:, :], ca.jacobian(c_of_l, lengths)


def _vee_skew(W: ca.SX) -> ca.SX:
    """ω with [ω]× the skew-symmetric part of W."""
    return 0.5 * ca.vertcat(W[2, 1] - W[1, 2], W[0, 2] - W[2, 0], W[1, 0] - W[0, 1])


def _homogeneous(R, p) -> ca.SX:
    return ca.vertcat(ca.horzcat(R, p), ca.horzcat(ca.SX.zeros(1, 3), ca.SX.ones(1, 1)))


@lru_cache(maxsize=None)
def build(kind: Kind) -> SymbolicKinematics:
    module = MODELS[kind.model]
    options = dict(kind.options)
    ns = kind.n_sections
    n = ACTUATORS_PER_SECTION * ns
    q = ca.SX.sym("actuator_lengths", n)  # the section formulas' lengths (v = P·q with an actuator map)
    geometry = ca.SX.sym("geometry", GEOMETRY_PER_SECTION * ns)
    xi = ca.SX.sym("xi")
    lengths = [q[ACTUATORS_PER_SECTION * i : ACTUATORS_PER_SECTION * (i + 1)] for i in range(ns)]

    local = [_section(module, options, lengths[i], geometry, i, 1.0) for i in range(ns)]
    # Forward pass: prefix poses (R_A, p_A) of each section's base frame; then the tip.
    R_A, p_A = [ca.SX.eye(3)], [ca.SX.zeros(3, 1)]
    for R_i, p_i in local:
        p_A.append(p_A[-1] + R_A[-1] @ p_i)
        R_A.append(R_A[-1] @ R_i)
    R_tip, p_tip = R_A[-1], p_A[-1]
    # Backward pass: the tip relative to each section's end frame, (R_B, r_B).
    R_B, r_B = [None] * ns, [None] * ns
    R_B[-1], r_B[-1] = ca.SX.eye(3), ca.SX.zeros(3, 1)
    for i in range(ns - 2, -1, -1):
        R_next, p_next = local[i + 1]
        r_B[i] = p_next + R_next @ r_B[i + 1]
        R_B[i] = R_next @ R_B[i + 1]

    # Jacobian by differentiating each section alone and composing: the chain rule on
    # T = A·T_i(l_i)·B, far cheaper than differentiating the whole product symbolically.
    columns = []
    for i, (R_i, p_i) in enumerate(local):
        l_i = lengths[i]
        dp, dR, dc_dl = _section_derivative(module, options, l_i, geometry, i)  # R column-major vec
        singular = module.is_singular(l_i[0], l_i[1], l_i[2])
        twists = []  # of each section coordinate, composed to the tip in the base frame
        for j in range(dp.shape[1]):
            dR_j = ca.reshape(dR[:, j], 3, 3)
            v = R_A[i] @ (dp[:, j] + dR_j @ r_B[i])
            if module.ORTHONORMAL:
                # dR_j·R_iᵀ is skew-symmetric, so three of its entries suffice (half the work).
                w = R_A[i] @ ca.vertcat(
                    ca.dot(dR_j[2, :], R_i[1, :]), ca.dot(dR_j[0, :], R_i[2, :]), ca.dot(dR_j[1, :], R_i[0, :])
                )
            else:  # R is not exactly orthonormal: use the exact derivative of the product
                w = _vee_skew(R_A[i] @ dR_j @ R_B[i] @ R_tip.T)
            twists.append(ca.vertcat(v, w))
        twists = ca.horzcat(*twists)
        if dc_dl is not None:
            twists = twists @ dc_dl
        for j in range(ACTUATORS_PER_SECTION):
            col = twists[:, j]
            if singular is not None:
                # The straight limit substituted at exactly equal lengths has a finite derivative,
                # but the published formula's derivative does not exist there: report, not hide.
                col = ca.if_else(singular, ca.SX(float("nan")) * ca.SX.ones(6, 1), col)
            columns.append(col)
    J = ca.horzcat(*columns)
    T = _homogeneous(R_tip, p_tip)

    points = []
    for i in range(ns):
        R_x, p_x = _section(module, options, lengths[i], geometry, i, xi)
        points.append(p_A[i] + R_A[i] @ p_x)
    points = ca.horzcat(*points)
    section_tfs = ca.vertcat(*[_homogeneous(R, p) for R, p in local])
    if kind.actuator_map is not None:
        # The actuators' lengths enter through the constant linear map v = P·q (exact on the
        # consistent subspace), so J = J_v·P exactly (docs/conventions.md).
        # sparse, so that a singular section's NaN columns reach only the actuators it depends on
        P = ca.sparsify(ca.DM(list(map(list, kind.actuator_map))))
        q_actual = ca.SX.sym("actuator_lengths", P.shape[1])
        v = P @ q_actual
        T, J_v, points, section_tfs = ca.substitute([T, J, points, section_tfs], [q], [v])
        J = J_v @ P
        q = q_actual
    # CasADi builds each derivative sweep's nodes anew; merging them halves the instruction count.
    T, J = ca.cse([T, J])

    name = f"{kind.model}_{ns}s_{kind.key}"
    inputs = ["actuator_lengths", "geometry"]
    return SymbolicKinematics(
        kind=kind,
        fk=ca.Function(f"fk_{name}", [q, geometry], [T], inputs, ["tip_pose"]),
        fk_rowmajor=ca.Function(f"fkr_{name}", [q, geometry], [ca.vec(T.T)], inputs, ["tip_pose"]),
        fk_jacobian=ca.Function(
            f"fkj_{name}", [q, geometry], [ca.vec(T.T), ca.vec(J.T)], inputs, ["tip_pose", "jacobian"]
        ),
        points=ca.Function(f"pts_{name}", [q, geometry, xi], [points], inputs + ["xi"], ["points"]),
        sections=ca.Function(f"sec_{name}", [q, geometry], [section_tfs], inputs, ["sections"]),
    )
