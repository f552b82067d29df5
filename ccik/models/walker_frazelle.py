"""Walker–Frazelle approximation, seed eqs. 13–18.

Sort the actuators (l_max ≥ l_med ≥ l_min), interpolate the bending direction linearly in
r = (l_med − l_min)/(l_max − l_min), get κ from eq. 18, then Jones's eq. 1. The only
approximation is the interpolated direction; with the default span π/3 it is exact at r = 0 and
r = 1. Piecewise by construction: ties in the ordering switch branches (both sides agree there).
"""

from __future__ import annotations

import math

import casadi as ca

from .arc import SectionGeometry, jones_arc_transform, translation_z

NAME = "walker_frazelle"
OPTIONS = {"span": math.pi / 3}  # interpolation span [rad]; "paper": the seed's printed eq. 15 (1 rad)
SINGULAR = True
ORTHONORMAL = True  # the rotation block is exactly a rotation

PAPER_SPAN = 1.0  # eq. 15 as printed has no span factor, i.e. a span of one radian


def check_options(span):
    resolve_span(span)


def resolve_span(span) -> float:
    if span == "paper":
        return PAPER_SPAN
    if isinstance(span, bool) or not isinstance(span, (int, float)) or not 0 < float(span) < math.pi:
        raise ValueError(f"option span must be 'paper' or a number in (0, π) rad, got {span!r}")
    return float(span)


def section_transform(l1, l2, l3, geometry: SectionGeometry, xi, span=math.pi / 3):
    """Transform of the section at fraction xi ∈ [0, 1], actuator 1 at angle 0."""
    span = resolve_span(span)
    d = geometry.radius
    third = 2 * math.pi / 3
    s = (l1 + l2 + l3) / 3  # eq. 13
    l_max = ca.fmax(ca.fmax(l1, l2), l3)
    l_min = ca.fmin(ca.fmin(l1, l2), l3)
    l_med = ca.fmax(ca.fmin(l1, l2), ca.fmin(ca.fmax(l1, l2), l3))  # exact, so ties give r ∈ {0, 1}
    # Which actuator is longest / shortest (index 0, 1, 2); any choice among tied ones is valid.
    k_max = ca.if_else(ca.logic_and(l1 >= l2, l1 >= l3), 0, ca.if_else(l2 >= l3, 1, 2))
    k_min = ca.if_else(ca.logic_and(l3 <= l1, l3 <= l2), 2, ca.if_else(l2 <= l1, 1, 0))
    psi_max, psi_min = k_max * third, k_min * third
    # α = +1 when ψ_min ≡ ψ_max + 2π/3, −1 when ψ_min ≡ ψ_max − 2π/3.
    step = k_min - k_max
    alpha = ca.if_else(ca.logic_or(step == 1, step == -2), 1, -1)
    r = (l_med - l_min) / (l_max - l_min)
    beta = psi_max + math.pi - alpha * span * r  # eqs. 14–15, with the span conventions.md restores
    diff = beta - psi_min
    gamma = ca.fabs(ca.atan2(ca.sin(diff), ca.cos(diff)))  # angle to the shortest actuator, [0, π/3]
    kappa = (l_max - l_min) / (s * d * (ca.cos(math.pi / 3 - gamma) + ca.cos(gamma)))  # eq. 18
    phi = beta + math.pi / 2  # Jones's φ is measured from −y: φ = β + π/2
    bent = jones_arc_transform(xi * s, kappa, phi)
    return ca.if_else(is_singular(l1, l2, l3), translation_z(xi * s), bent)


def is_singular(l1, l2, l3):
    """Direction undefined and κ = 0 when all lengths are equal."""
    return ca.logic_and(l1 == l2, l2 == l3)
