"""Godage model (mode shape functions), seed eqs. 5–9.

Eq. 7, T(ξ, q) = R_z(θ) P_x(λ) R_y(ξφ) P_x(−λ) R_z(−θ) with joint variables q_k = l_k − L0,
is replaced element by element by its multivariate Taylor polynomial in q about q = 0,
truncated at total degree N (the modal transformation matrix, eq. 9).

Every element factors into pieces of known degree in q (conventions.md):
  w = φ·(cos θ, sin θ) = ((q2 + q3 − 2q1)/(3d), (q3 − q2)/(√3·d))   homogeneous, degree 1
  x = ξ²·|w|² = (ξφ)²                                               homogeneous, degree 2
  L = L0 + mean(q) = λφ                                             degree 0 plus degree 1
times the series sin(a)/a and (1 − cos a)/a² in x. A product "degree-d0 polynomial × Σ c_k x^k"
keeps the terms with d0 + 2k ≤ N, which is exactly the truncated Taylor polynomial.

Default order N = 9, from a stated criterion on the whole workspace rather than on a handful of
configurations: the smallest N whose tip is within 1 mm of the exact arc at every corner of the
bundled octarm's workspace (one or two muscles at full pressure in every section, 6³ = 216
configurations; `ccik.compare.orders.workspace_order_study`). Measured: N = 8 gives 1.06 mm
there, N = 9 gives 0.18 mm, 1 µm needs N = 13. The error grows with the bending angle and falls
with N; pure elongation is exact for every N ≥ 1.

Other robots may bend farther: make_model(robot, "godage") at the default order computes the
largest bending angle the robot's limits allow and warns once (naming the order needed) when the
series' rotation there is off the exact one by more than TRUNCATION_BOUND = 1e-2 per element
(check_robot; no per-call cost).
"""

from __future__ import annotations

import math
from functools import lru_cache

import casadi as ca

from .arc import SQRT3, SectionGeometry, polynomial, sinc_coefficient, versine_coefficient

NAME = "godage"
DEFAULT_ORDER = 9  # see the module docstring for the criterion
WORKSPACE_TOLERANCE = 1e-3  # [m], the criterion: tip within 1 mm of the exact arc anywhere
OPTIONS = {"order": DEFAULT_ORDER, "form": "horner"}
# form "horner": the truncated series factored as above and evaluated by Horner's rule (default,
# cheapest); "shape_matrix": Godage's explicit form, a constant shape matrix times the vector of
# every monomial of total degree ≤ N in the joint variables. Same polynomial, different cost.
FORMS = ("horner", "shape_matrix")
SINGULAR = False
ORTHONORMAL = False  # truncated series: R is orthonormal only to the truncation error
MAX_ORDER = 40


def check_options(order, form="horner"):
    if isinstance(order, bool) or not isinstance(order, int) or not 1 <= order <= MAX_ORDER:
        raise ValueError(f"option order must be an integer in [1, {MAX_ORDER}], got {order!r}")
    if form not in FORMS:
        raise ValueError(f"option form must be one of {', '.join(map(repr, FORMS))}, got {form!r}")


def truncated(coefficient, x, base_degree: int, order: int):
    """Σ c_k x^k over the k with base_degree + 2k ≤ order (x has degree 2 in q)."""
    if order < base_degree:
        return 0
    return polynomial(coefficient, x, (order - base_degree) // 2 + 1)


def section_transform(l1, l2, l3, geometry: SectionGeometry, xi, order=DEFAULT_ORDER, form="horner"):
    """Order-N modal transform of the section at fraction xi ∈ [0, 1], actuator 1 at angle 0."""
    if form == "shape_matrix":
        return shape_matrix_transform(l1, l2, l3, geometry, xi, order)
    L0, d = geometry.rest_length, geometry.radius
    q1, q2, q3 = l1 - L0, l2 - L0, l3 - L0
    w1 = (q2 + q3 - 2 * q1) / (3 * d)
    w2 = (q3 - q2) / (SQRT3 * d)
    mean_q = (q1 + q2 + q3) / 3
    x = xi**2 * (w1 * w1 + w2 * w2)

    def sinc(base_degree):
        return truncated(sinc_coefficient, x, base_degree, order)

    def versine(base_degree):
        return truncated(versine_coefficient, x, base_degree, order)

    # Rotation R = I + ξ·sinc·[ŵ]× + ξ²·versine·[ŵ]×², ŵ = (−w2, w1, 0): the rotation by ξφ about
    # the axis perpendicular to the bending plane.
    K = ca.vertcat(ca.horzcat(0, 0, w1), ca.horzcat(0, 0, w2), ca.horzcat(-w1, -w2, 0))
    R = ca.SX.eye(3) + xi * sinc(1) * K + xi**2 * versine(2) * (K @ K)
    # Position p = (L·ξ²·versine·w1, L·ξ²·versine·w2, L·ξ·sinc), with L = L0 + mean(q) split by degree.
    radial = xi**2 * (L0 * versine(1) + mean_q * versine(2))
    axial = xi * (L0 * sinc(0) + mean_q * sinc(1))
    p = ca.vertcat(radial * w1, radial * w2, axial)
    return ca.vertcat(ca.horzcat(R, p), ca.horzcat(0, 0, 0, 1))


# --- Godage's explicit form ------------------------------------------------------------------
# With z = ξ·q/d (dimensionless), every element is a polynomial in z with constant coefficients:
# R = Φ_R·m(z), p = ξ·L0·Φ_A·m(z) + d·Φ_B·m(z), where m(z) holds every monomial z1^a z2^b z3^c of
# total degree ≤ N (the ξ-scaling holds because w, x and mean(q) scale with ξ exactly as z does).
# The coefficients are computed once per order by multiplying truncated polynomials.

def _poly_mul(a: dict, b: dict, order: int) -> dict:
    out: dict = {}
    for ea, ca_ in a.items():
        for eb, cb in b.items():
            e = (ea[0] + eb[0], ea[1] + eb[1], ea[2] + eb[2])
            if sum(e) <= order:
                out[e] = out.get(e, 0.0) + ca_ * cb
    return out


def _poly_add(*terms) -> dict:
    out: dict = {}
    for scale, p in terms:
        for e, c in p.items():
            out[e] = out.get(e, 0.0) + scale * c
    return out


def _series(coefficient, x: dict, order: int) -> dict:
    """Σ_k c_k x^k truncated at total degree `order` (x has degree 2)."""
    out, power = {(0, 0, 0): coefficient(0)}, {(0, 0, 0): 1.0}
    for k in range(1, order // 2 + 1):
        power = _poly_mul(power, x, order)
        out = _poly_add((1.0, out), (coefficient(k), power))
    return out


@lru_cache(maxsize=None)
def shape_matrices(order: int):
    """(monomial exponents (M, 3), Φ_R (9, M) row-major R, Φ_A (3, M), Φ_B (3, M)) of order N."""
    third, root3 = 1.0 / 3.0, 1.0 / math.sqrt(3.0)
    w1 = {(1, 0, 0): -2 * third, (0, 1, 0): third, (0, 0, 1): third}
    w2 = {(0, 1, 0): -root3, (0, 0, 1): root3}
    mean = {(1, 0, 0): third, (0, 1, 0): third, (0, 0, 1): third}
    x = _poly_add((1.0, _poly_mul(w1, w1, order)), (1.0, _poly_mul(w2, w2, order)))
    sinc, vers = _series(sinc_coefficient, x, order), _series(versine_coefficient, x, order)
    zero, one = {}, {(0, 0, 0): 1.0}
    K = [[zero, zero, w1], [zero, zero, w2], [_poly_add((-1.0, w1)), _poly_add((-1.0, w2)), zero]]
    K2 = [[_poly_add(*[(1.0, _poly_mul(K[i][k], K[k][j], order)) for k in range(3)]) for j in range(3)]
          for i in range(3)]
    R = [[_poly_add((1.0, one if i == j else zero), (1.0, _poly_mul(sinc, K[i][j], order)),
                    (1.0, _poly_mul(vers, K2[i][j], order))) for j in range(3)] for i in range(3)]
    A = [_poly_mul(vers, w1, order), _poly_mul(vers, w2, order), sinc]
    B = [_poly_mul(mean, a, order) for a in A]
    exponents = sorted({(a, b, n - a - b) for n in range(order + 1) for a in range(n + 1) for b in range(n - a + 1)},
                       key=lambda e: (sum(e), tuple(-v for v in e)))
    column = {e: j for j, e in enumerate(exponents)}

    def matrix(polys):
        rows, cols, vals = [], [], []
        for r, p in enumerate(polys):
            for e, c in p.items():
                if c != 0.0:
                    rows.append(r)
                    cols.append(column[e])
                    vals.append(c)
        return ca.DM.triplet(rows, cols, ca.DM(vals), len(polys), len(exponents))

    return exponents, matrix([R[i][j] for i in range(3) for j in range(3)]), matrix(A), matrix(B)


def shape_matrix_transform(l1, l2, l3, geometry: SectionGeometry, xi, order: int):
    """The order-N modal transform as Godage writes it: shape matrices times monomials of q."""
    L0, d = geometry.rest_length, geometry.radius
    exponents, Phi_R, Phi_A, Phi_B = shape_matrices(order)
    scale = xi / d
    z = [(l1 - L0) * scale, (l2 - L0) * scale, (l3 - L0) * scale]
    value = {(0, 0, 0): ca.SX(1)}
    for e in exponents[1:]:  # each monomial is a lower one times one variable
        i = next(k for k in range(3) if e[k] > 0)
        lower = (e[0] - (i == 0), e[1] - (i == 1), e[2] - (i == 2))
        value[e] = value[lower] * z[i]
    m = ca.vertcat(*[value[e] for e in exponents])
    R = ca.reshape(ca.mtimes(Phi_R, m), 3, 3).T  # Φ_R rows are R row-major
    p = xi * L0 * ca.mtimes(Phi_A, m) + d * ca.mtimes(Phi_B, m)
    return ca.vertcat(ca.horzcat(R, p), ca.horzcat(0, 0, 0, 1))


def is_singular(l1, l2, l3):
    return None


# --- accuracy at the robot's largest bend (checked once per make_model) ----------------------
# The series is accurate only up to some bending angle; past it the pose is nonsense (a 2-section
# robot with d = L0/5 bent to its limits: |RᵀR − I| = 40 at order 9). make_model calls
# check_robot, which warns when the worst section's rotation at the largest bending angle its
# limits allow is off the exact one by more than TRUNCATION_BOUND (per element), naming the
# order that would do. On the bundled octarm (largest bend 2.53 rad) order 9 is off by 2.8e-3 (order 8: 1.1e-2).
TRUNCATION_BOUND = 1e-2  # max |R_N − R| of one section at its largest bend


def max_bending_angle(lb, ub, radius: float, rest_length: float, extensible: bool) -> float:
    """Largest bending angle φ = |w| [rad] of a section with lengths in the box [lb, ub] (3,)
    (and l1 + l2 + l3 = 3·L0 if inextensible). |w| is convex in q: the maximum is at a vertex of
    the box (or of its intersection with the sum plane)."""
    import itertools

    import numpy as np

    vertices = []
    corners = [np.array(c) for c in itertools.product(*zip(lb, ub))]
    if extensible:
        vertices = corners
    else:
        target = 3.0 * rest_length
        for a, b in itertools.combinations(corners, 2):
            if np.count_nonzero(a != b) != 1:
                continue  # not a box edge
            sa, sb = a.sum() - target, b.sum() - target
            if sa == 0:
                vertices.append(a)
            if sa * sb < 0:
                vertices.append(a + (b - a) * sa / (sa - sb))
    best = 0.0
    for q in vertices:
        w1 = (q[1] + q[2] - 2 * q[0]) / (3 * radius)
        w2 = (q[2] - q[1]) / (SQRT3 * radius)
        best = max(best, math.hypot(w1, w2))
    return best


def truncation_error(angle: float, order: int) -> float:
    """max |R_N − R| over the elements of one section's rotation bent by `angle` [rad]: the
    order-N series against the exact rotation (the position's relative error is of the same size)."""
    import numpy as np

    x = angle * angle
    s = truncated(sinc_coefficient, x, 1, order)
    v = truncated(versine_coefficient, x, 2, order)
    K = np.array([[0.0, 0.0, angle], [0.0, 0.0, 0.0], [-angle, 0.0, 0.0]])  # bending about y
    R_series = np.eye(3) + s * K + v * (K @ K)
    K1 = K / angle if angle > 0 else K
    R_exact = np.eye(3) + math.sin(angle) * K1 + (1.0 - math.cos(angle)) * (K1 @ K1)
    return float(np.max(np.abs(R_series - R_exact)))


def _max_bending_angle_of_rows(robot, directions: int = 24) -> float:
    """Largest θ_i = |(θ cos β, θ sin β)_i| over the length box and the equality rows, for a robot
    with an actuator map (θ_i is linear in q there): the largest support value over `directions`
    bending directions, divided by cos(π/directions) so that it bounds the maximum. 0 (no
    warning) without scipy's LP solver."""
    try:
        from scipy.optimize import linprog
    except ImportError:  # pragma: no cover - scipy is an optional extra
        return 0.0
    X = robot.arc_parameters_map()
    A, b = robot.sum_constraints()
    box = list(map(tuple, robot.feasible_length_bounds))
    best = 0.0
    for i in range(robot.n_sections):
        for k in range(directions):
            a = 2 * math.pi * k / directions
            c = -(math.cos(a) * X[3 * i + 1] + math.sin(a) * X[3 * i + 2])
            res = linprog(c, A_eq=A if A.shape[0] else None, b_eq=b if A.shape[0] else None, bounds=box,
                          method="highs")
            if res.status == 0:
                best = max(best, -res.fun)
    return best / math.cos(math.pi / directions)


def check_robot(robot, given=(), order=DEFAULT_ORDER, form="horner"):
    """Warn (once per make_model) when, at the default order, the robot's limits allow bends the
    series cannot represent to TRUNCATION_BOUND; the message names the largest angle and the order
    needed. An order the caller chose (`"order" in given`) is taken as deliberate: no warning
    (order studies compare low orders on purpose)."""
    import warnings

    if "order" in given:
        return

    bounds = robot.feasible_length_bounds
    if robot.standard_layout:
        angle = max((max_bending_angle(bounds[3 * i:3 * i + 3, 0], bounds[3 * i:3 * i + 3, 1], s.radius,
                                       s.rest_length, s.extensible) for i, s in enumerate(robot.sections)),
                    default=0.0)
    else:
        angle = _max_bending_angle_of_rows(robot)
    if not math.isfinite(angle) or truncation_error(angle, order) <= TRUNCATION_BOUND:
        return
    needed = next((n for n in range(order + 1, MAX_ORDER + 1)
                   if truncation_error(angle, n) <= TRUNCATION_BOUND), None)
    advice = (f"use order={needed} or more" if needed is not None else
              f"no order up to {MAX_ORDER} is enough: use the 'allen' model")
    warnings.warn(
        f"godage order {order}: robot {robot.name!r} can bend a section by {angle:.3g} rad within its limits, "
        f"where the truncated series is off the exact rotation by {truncation_error(angle, order):.2g} "
        f"(max |R_N − R|, bound {TRUNCATION_BOUND:g}); poses there are not accurate: {advice}",
        RuntimeWarning, stacklevel=3)
