"""Allen model (closed form, non-singular), seed eqs. 10–13.

Rotation vector ω = (u, v, 0), θ = |ω|, ζ = sin θ/θ, γ = (cos θ − 1)/θ². ζ, γ and cos θ are
evaluated as functions of θ² (conventions.md), so the transform and its derivatives are smooth
and exact at the straight configuration.
"""

from __future__ import annotations

import casadi as ca

from .arc import SQRT3, SectionGeometry, arc_functions_of_square

NAME = "allen"
OPTIONS: dict = {}
SINGULAR = False
ORTHONORMAL = True  # the rotation block is exactly a rotation


def check_options():
    pass


def section_coordinates(l1, l2, l3, geometry: SectionGeometry):
    """(u, v, s): the bend components [rad] and arc length [m] of the whole section, eqs. 11–13."""
    # Products with constants where the geometry is baked in: a division costs ~10 products.
    # (CasADi would turn x·(1/d) back into x/d, but not x·((1/d)/3).)
    inv_d = 1 / geometry.radius
    s = (l1 + l2 + l3) * (1 / 3)  # eq. 13
    u = (l2 - l3) * (inv_d / SQRT3)  # eq. 11
    v = (l2 + l3 - 2 * l1) * (inv_d / 3)  # eq. 12, v = (s − l1)/d with s substituted
    return ca.vertcat(u, v, s)


def transform_of_coordinates(coordinates, xi):
    """Eq. 10 at fraction xi ∈ [0, 1] of the section with coordinates (u, v, s)."""
    # A point at fraction xi is the same arc with every parameter scaled by xi.
    u, v, s = xi * coordinates[0], xi * coordinates[1], xi * coordinates[2]
    theta2 = u * u + v * v
    zeta, versine, cos_theta = arc_functions_of_square(theta2)
    gamma = -versine
    return ca.vertcat(  # eq. 10
        ca.horzcat(gamma * v * v + 1, -gamma * u * v, zeta * v, -gamma * s * v),
        ca.horzcat(-gamma * u * v, gamma * u * u + 1, -zeta * u, gamma * s * u),
        ca.horzcat(-zeta * v, zeta * u, cos_theta, zeta * s),
        ca.horzcat(0, 0, 0, 1),
    )


def section_transform(l1, l2, l3, geometry: SectionGeometry, xi):
    """Transform of the section at fraction xi ∈ [0, 1], actuator 1 at angle 0."""
    return transform_of_coordinates(section_coordinates(l1, l2, l3, geometry), xi)


def is_singular(l1, l2, l3):
    return None
