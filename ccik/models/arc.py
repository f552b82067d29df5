"""Symbolic building blocks shared by the section models (CasADi SX).

Series are written in x = a² so that sin(a)/a, (1 − cos a)/a² and cos a are smooth, with exact
derivatives, at a = 0; going through a = √x would put an infinite derivative into the chain rule.
"""

from __future__ import annotations

import math
import threading
from contextlib import contextmanager
from dataclasses import dataclass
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


# Below a² = 1e-4 (a < 0.01 rad) the series is used: 4 terms leave a truncation error below
# (1e-4)^4/9! ≈ 3e-22 in the value and 4·(1e-4)^3/9! ≈ 1e-17 in d/dx (of ~1/6), and above it the
# closed forms and their derivatives lose under four digits in terms that enter the Jacobian
# multiplied by a, i.e. a relative error below ε/a ≈ 1e-14.
_SERIES_THRESHOLD = 1e-4
_SERIES_TERMS = 4


def _sinc_and_versine(x):
    """(sin a / a, (1 − cos a)/a²) of x = a² ≥ 0, series below the threshold, closed form above.

    The closed forms use only sin(a/2) and cos(a/2) (and one sqrt), with no cancellation in
    1 − cos a.
    """
    small = x < _SERIES_THRESHOLD
    # The threshold, not 0, in the unused branch keeps it finite (and its derivative free of ties).
    x_closed = ca.if_else(small, _SERIES_THRESHOLD, x)
    # 1/a as √(1/x) so that sin(a/2)/a is a product: its derivative then needs 2 divisions, not 5.
    inv_a = ca.sqrt(1 / x_closed)
    a = x_closed * inv_a
    sh, ch = ca.sin(0.5 * a), ca.cos(0.5 * a)
    sh_over_a = sh * inv_a
    sinc = ca.if_else(small, polynomial(sinc_coefficient, x, _SERIES_TERMS), 2 * sh_over_a * ch)
    versine = ca.if_else(small, polynomial(versine_coefficient, x, _SERIES_TERMS), 2 * sh_over_a * sh_over_a)
    return ca.vertcat(sinc, versine)


@dataclass(frozen=True)
class DeferredScalar:
    """A vector function f of one scalar x, left as a placeholder symbol in an expression.

    Differentiating an expression through f by forward AD repeats f's internal chain (series,
    branch, sqrt and division) once per direction. With f a placeholder, the expression is
    differentiated as if f were constant, f'(x) (from AD of f alone, once) enters by the chain
    rule, and `resolve` substitutes the values: the same derivative, a fraction of the work.
    """

    x: ca.SX  # the argument, an expression of the variables
    placeholder: ca.SX  # symbols standing for f(x)
    value: ca.SX  # f(x)
    derivative: ca.SX  # f'(x), same shape as value


_SCOPES = threading.local()  # per thread: the stack of open deferred_scalars() record lists


def _open_scopes() -> list:
    if not hasattr(_SCOPES, "stack"):
        _SCOPES.stack = []
    return _SCOPES.stack


@contextmanager
def deferred_scalars():
    """Inside this block arc_functions_of_square returns placeholders; yields their records."""
    records: list[DeferredScalar] = []
    _open_scopes().append(records)
    try:
        yield records
    finally:
        _open_scopes().pop()


def jacobian_through_deferred(expr: ca.SX, variables: ca.SX, records) -> ca.SX:
    """d expr / d variables, deferred scalars chained in and their placeholders substituted."""
    placeholders = ca.vertcat(*[r.placeholder for r in records])
    jac = ca.jacobian(expr, variables)
    for r in records:
        if ca.depends_on(r.x, placeholders):
            raise NotImplementedError("a deferred scalar of another deferred scalar")
        jac = jac + (ca.jacobian(expr, r.placeholder) @ r.derivative) @ ca.jacobian(r.x, variables)
    return resolve(jac, records)


def resolve(expr: ca.SX, records) -> ca.SX:
    if not records:
        return expr
    return ca.substitute(expr, ca.vertcat(*[r.placeholder for r in records]),
                         ca.vertcat(*[r.value for r in records]))


def arc_functions_of_square(x):
    """(sin a / a, (1 − cos a)/a², cos a) as smooth functions of x = a² ≥ 0.

    cos a = 1 − x·(1 − cos a)/a² needs no series of its own. Inside `deferred_scalars()` the
    first two are placeholders (see DeferredScalar).
    """
    scopes = _open_scopes()
    if scopes:
        arg = ca.SX.sym("x")
        f = _sinc_and_versine(arg)
        value, derivative = ca.substitute([f, ca.jacobian(f, arg)], [arg], [x])
        record = DeferredScalar(x, ca.SX.sym("sinc_versine", 2), value, derivative)
        scopes[-1].append(record)
        sinc, versine = record.placeholder[0], record.placeholder[1]
    else:
        f = _sinc_and_versine(x)
        sinc, versine = f[0], f[1]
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
