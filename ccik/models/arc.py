"""Symbolic building blocks shared by the section models (CasADi SX).

Series are written in x = a² so that sin(a)/a, (1 − cos a)/a² and cos a are smooth, with exact
derivatives, at a = 0; going through a = √x would put an infinite derivative into the chain rule.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import casadi as ca

SQRT3 = math.sqrt(3.0)


class SectionGeometry(NamedTuple):
    """Symbolic (or numeric) geometry of one section, SI units."""

    rest_length: ca.SX  # L0 [m]
    radius: ca.SX  # d [m]
    n_disks: ca.SX  # spacer disks, 0 for a continuous backbone


def sinc_coefficient(k: int) -> float:
    """k-th coefficient of sin(a)/a = Σ (−1)^k x^k / (2k+1)!, x = a²."""
    return (-1) ** k / math.factorial(2 * k + 1)


def versine_coefficient(k: int) -> float:
    """k-th coefficient of (1 − cos a)/a² = Σ (−1)^k x^k / (2k+2)!, x = a²."""
    return (-1) ** k / math.factorial(2 * k + 2)


def cosine_coefficient(k: int) -> float:
    """k-th coefficient of cos a = Σ (−1)^k x^k / (2k)!, x = a²."""
    return (-1) ** k / math.factorial(2 * k)


def polynomial(coefficient, x, n_terms: int):
    """Σ_{k<n_terms} coefficient(k)·x^k in Horner form."""
    acc = coefficient(n_terms - 1)
    for k in range(n_terms - 2, -1, -1):
        acc = acc * x + coefficient(k)
    return acc


# Below a² = 1e-4 (a < 0.01 rad) the series is used: 5 terms leave a truncation error below
# 1e-20/11! ≈ 3e-28, and above it the closed forms and their derivatives lose under four digits
# in terms that enter the Jacobian multiplied by a, i.e. a relative error below ε/a ≈ 1e-14.
_SERIES_THRESHOLD = 1e-4
_SERIES_TERMS = 5


def arc_functions_of_square(x):
    """(sin a / a, (1 − cos a)/a², cos a) as smooth functions of x = a² ≥ 0.

    The closed forms use only sin(a/2) and cos(a/2) (and one sqrt), with no cancellation in
    1 − cos a; cos a = 1 − x·(1 − cos a)/a² then needs no series of its own.
    """
    a = ca.sqrt(ca.fmax(x, _SERIES_THRESHOLD))  # never 0, so the unused branch stays finite
    sh, ch = ca.sin(0.5 * a), ca.cos(0.5 * a)
    sh_over_a = sh / a
    small = x < _SERIES_THRESHOLD
    sinc = ca.if_else(small, polynomial(sinc_coefficient, x, _SERIES_TERMS), 2 * sh_over_a * ch)
    versine = ca.if_else(small, polynomial(versine_coefficient, x, _SERIES_TERMS), 2 * sh_over_a * sh_over_a)
    return sinc, versine, 1 - x * versine


def rot_z(angle) -> ca.SX:
    c, s = ca.cos(angle), ca.sin(angle)
    return ca.vertcat(
        ca.horzcat(c, -s, 0, 0), ca.horzcat(s, c, 0, 0), ca.horzcat(0, 0, 1, 0), ca.horzcat(0, 0, 0, 1)
    )


def translation_z(z) -> ca.SX:
    return ca.vertcat(
        ca.horzcat(1, 0, 0, 0), ca.horzcat(0, 1, 0, 0), ca.horzcat(0, 0, 1, z), ca.horzcat(0, 0, 0, 1)
    )


def jones_arc_transform(s, kappa, phi) -> ca.SX:
    """Seed eq. 1, H(s, κ, φ), followed by the final R_z(−φ) the seed leaves out.

    Without R_z(−φ) the tip frame is twisted by φ about the backbone (conventions.md). With it,
    the section rotates by θ = s·κ about (cos φ, sin φ, 0) and bends towards (sin φ, −cos φ).
    Singular at κ = 0; the callers handle the straight limit.
    """
    c, s_ = ca.cos(phi), ca.sin(phi)
    ck, sk = ca.cos(s * kappa), ca.sin(s * kappa)
    H = ca.vertcat(
        ca.horzcat(c, -s_ * ck, s_ * sk, s_ * (1 - ck) / kappa),
        ca.horzcat(s_, c * ck, -c * sk, -c * (1 - ck) / kappa),
        ca.horzcat(0, sk, ck, sk / kappa),
        ca.horzcat(0, 0, 0, 1),
    )
    return H @ rot_z(-phi)
