"""Walker–Frazelle approximation, seed eqs. 13–18.

Sort the actuators (l_max ≥ l_med ≥ l_min), interpolate the bending direction linearly in
r = (l_med − l_min)/(l_max − l_min), get κ from eq. 18, then Jones's eq. 1. The only
approximation is the interpolated direction; with the default span π/3 it is exact at r = 0 and
r = 1. Piecewise by construction: ties in the ordering switch branches (both sides agree on the
value there, but not on the derivative).

Ties (two shortest or two longest lengths equal — the usual OctArm state with two muscles at their
lower limit): the ordering picks the longest as the first of l1, l2, l3 among the tied ones and the
shortest as the last, and l_max, l_med, l_min are selected by those indices. The Jacobian at a tie
is therefore the one-sided derivative of that branch: for each actuator it equals the forward or
the backward finite difference (the side on which the same ordering holds), never a mixture.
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


def check_layout(robot):
    """The ordering of l_max, l_med, l_min is defined for three actuators 2π/3 apart at one
    radius: refuse other layouts (tendons routed from the base are un-routed first, exactly)."""
    for i, s in enumerate(robot.sections):
        if s.m != 3 or s.relative_angles is not None or s.actuator_radii is not None:
            raise ValueError(
                f"model 'walker_frazelle' needs three actuators per section at offset + (k − 1)·2π/3 and one "
                f"radius; section {i} ({s.name or 'unnamed'}) has {s.m} actuators"
                + (" at given actuator_angles" if s.relative_angles is not None else "")
                + (" with per-actuator radii" if s.actuator_radii is not None else "")
                + ": m ≠ 3 not supported by walker_frazelle; use jones, godage or allen")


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
    # Which actuator is longest / shortest (index 0, 1, 2); any choice among tied ones is valid.
    k_max = ca.if_else(ca.logic_and(l1 >= l2, l1 >= l3), 0, ca.if_else(l2 >= l3, 1, 2))
    k_min = ca.if_else(ca.logic_and(l3 <= l1, l3 <= l2), 2, ca.if_else(l2 <= l1, 1, 0))
    # The ordered lengths are *selected* with the same indices (not fmax/fmin, whose derivative
    # splits 0.5/0.5 at a tie): at a tie the value and the derivative both come from one branch,
    # so the Jacobian is that branch's one-sided derivative (see the module docstring).
    l_max = _pick(k_max, l1, l2, l3)
    l_min = _pick(k_min, l1, l2, l3)
    l_med = l1 + l2 + l3 - l_max - l_min
    psi_max, psi_min = k_max * third, k_min * third
    # α = +1 when ψ_min ≡ ψ_max + 2π/3, −1 when ψ_min ≡ ψ_max − 2π/3.
    step = k_min - k_max
    alpha = ca.if_else(ca.logic_or(step == 1, step == -2), 1, -1)
    r = (l_med - l_min) / (l_max - l_min)
    beta = psi_max + math.pi - alpha * span * r  # eqs. 14–15, with the span conventions.md restores
    # Angle to the shortest actuator: wrap(β − ψ_min) = ±(π/3 − span·r) for α = ±1, so
    # γ = |π/3 − span·r|. For span ≤ π/3 the sign never changes on r ∈ [0, 1]: no fabs, whose
    # derivative at γ = 0 (r = 1, a tie of the two longest) would be 0 instead of one-sided.
    gamma = math.pi / 3 - span * r
    if span > math.pi / 3:
        gamma = ca.fabs(gamma)
    kappa = (l_max - l_min) / (s * d * (ca.cos(math.pi / 3 - gamma) + ca.cos(gamma)))  # eq. 18
    phi = beta + math.pi / 2  # Jones's φ is measured from −y: φ = β + π/2
    bent = jones_arc_transform(xi * s, kappa, phi)
    return ca.if_else(is_singular(l1, l2, l3), translation_z(xi * s), bent)


def _pick(k, l1, l2, l3):
    """l_{k+1} for an index k ∈ {0, 1, 2} (an if_else, so the derivative is that of one length)."""
    return ca.if_else(k == 0, l1, ca.if_else(k == 1, l2, l3))


def is_singular(l1, l2, l3):
    """Direction undefined and κ = 0 when all lengths are equal."""
    return ca.logic_and(l1 == l2, l2 == l3)
