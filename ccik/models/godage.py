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

Default order N = 8. Godage's papers use low orders; the reference found for the seed's
comparison uses 8 (a worksheet expands to about 10). The error grows with the bending angle and
falls with N; pure elongation is exact for every N ≥ 1.
"""

from __future__ import annotations

import casadi as ca

from .arc import SQRT3, SectionGeometry, polynomial, sinc_coefficient, versine_coefficient

NAME = "godage"
OPTIONS = {"order": 8}
SINGULAR = False
ORTHONORMAL = False  # truncated series: R is orthonormal only to the truncation error
MAX_ORDER = 40


def check_options(order):
    if isinstance(order, bool) or not isinstance(order, int) or not 1 <= order <= MAX_ORDER:
        raise ValueError(f"option order must be an integer in [1, {MAX_ORDER}], got {order!r}")


def truncated(coefficient, x, base_degree: int, order: int):
    """Σ c_k x^k over the k with base_degree + 2k ≤ order (x has degree 2 in q)."""
    if order < base_degree:
        return 0
    return polynomial(coefficient, x, (order - base_degree) // 2 + 1)


def section_transform(l1, l2, l3, geometry: SectionGeometry, xi, order=8):
    """Order-N modal transform of the section at fraction xi ∈ [0, 1], actuator 1 at angle 0."""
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


def is_singular(l1, l2, l3):
    return None
