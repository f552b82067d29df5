"""Jones model (Webster–Jones arc parameters), seed eqs. 1–4.

Actuator lengths → arc length s, curvature κ and bending-plane angle φ, then eq. 1.
Kept as published: singular at l1 = l2 = l3 (g = 0), where only the exact straight limit is
substituted; near it (1 − cos sκ)/κ loses digits and the Jacobian through √g blows up, which is
what the seed's comparison measures.

One documented deviation: the radicand g is evaluated as ½[(l1 − l2)² + (l2 − l3)² + (l3 − l1)²],
algebraically identical to the printed l1² + l2² + l3² − l1·l2 − l2·l3 − l1·l3. The printed
expansion cancels terms of size l² (relative error ε·Σl²/g, 3e-9 for a section whose lengths
differ by 1e-4 m) and can even go negative; that is an artefact of evaluation order, not of the
model. `radicand="expanded"` restores the printed form for studying exactly that.
"""

from __future__ import annotations

import casadi as ca

from .arc import SQRT3, SectionGeometry, jones_arc_transform, translation_z

NAME = "jones"
OPTIONS = {"arc_length": "auto", "radicand": "stable"}
# arc_length "auto" (= "arcsin"): the n-disk arc length with arcsin where the section has disks;
# "sin": the seed's printed eq. 2, with sin; "mean": always the mean length (continuous backbone).
ARC_LENGTHS = ("auto", "arcsin", "sin", "mean")
# radicand "stable": g as a sum of squared differences, "expanded": as printed in the seed.
SINGULAR = True
ORTHONORMAL = True  # the rotation block is exactly a rotation


def check_options(arc_length, radicand):
    if arc_length not in ARC_LENGTHS:
        raise ValueError(f"option arc_length must be one of {', '.join(map(repr, ARC_LENGTHS))}, got {arc_length!r}")
    if radicand not in ("stable", "expanded"):
        raise ValueError(f"option radicand must be 'stable' or 'expanded', got {radicand!r}")


def section_transform(l1, l2, l3, geometry: SectionGeometry, xi, arc_length="auto", radicand="stable"):
    """Transform of the section at fraction xi ∈ [0, 1], actuator 1 at angle 0."""
    d, n = geometry.radius, geometry.n_disks
    if radicand == "expanded":
        g = l1**2 + l2**2 + l3**2 - l1 * l2 - l2 * l3 - l1 * l3  # eqs. 2–3 as printed
    else:
        g = ((l1 - l2) ** 2 + (l2 - l3) ** 2 + (l3 - l1) ** 2) / 2
    kappa = 2 * ca.sqrt(g) / (d * (l1 + l2 + l3))  # eq. 3
    # Eq. 4 in two-argument form: the printed one-argument arctan loses the quadrant.
    phi = ca.atan2(SQRT3 * (l2 + l3 - 2 * l1), 3 * (l2 - l3))
    s_mean = (l1 + l2 + l3) / 3  # continuous backbone (eq. 13)
    if arc_length != "mean":
        # Eq. 2 with arcsin (Jones & Walker 2006) or, as the seed prints it, with sin. Both tend
        # to s_mean as n → ∞; they differ from it by ±(s·g)/(54·n²·d²) to leading order.
        half_angle = ca.sqrt(g) / (3 * n * d)
        trig = ca.sin(half_angle) if arc_length == "sin" else ca.asin(half_angle)
        s_disks = n * d * (l1 + l2 + l3) / ca.sqrt(g) * trig
        s = ca.if_else(n > 0, s_disks, s_mean)
    else:
        s = s_mean
    bent = jones_arc_transform(xi * s, kappa, phi)
    return ca.if_else(is_singular(l1, l2, l3), translation_z(xi * s_mean), bent)


def is_singular(l1, l2, l3):
    """Where the published formula is 0/0: all three lengths exactly equal."""
    return ca.logic_and(l1 == l2, l2 == l3)
