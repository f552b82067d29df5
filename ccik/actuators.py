"""Actuator models: the map from a muscle's pressure to its length.

Each model maps a pressure p [Pa] to an actuator extension Δl = l − L0 [m] from the section's
rest length L0. The map is strictly monotone on the pressure limits — increasing for an
extending muscle, decreasing for a contracting one (a McKibben muscle, negative gain) — so it is
invertible there and pressure limits are equivalent to length limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numbers

import numpy as np

MAX_COEFFICIENTS = 10  # a higher polynomial degree overflows in pressure units and is never needed


def _real(name: str, value) -> float:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a real number, got {type(value).__name__} {value!r}")
    return float(value)


def _check_limits(name: str, limits) -> tuple[float, float]:
    try:
        lo, hi = limits
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be (min, max), got {limits!r}") from None
    lo, hi = _real(name, lo), _real(name, hi)
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError(f"{name} must be finite, got {limits}")
    if not lo < hi:
        raise ValueError(f"{name} needs min < max, got {limits}")
    return lo, hi


@dataclass(frozen=True)
class AffineActuator:
    """l = L0 + gain·(p − reference_pressure) on pressure_limits.

    gain [m/Pa] ≠ 0 (negative: a contracting muscle); reference_pressure [Pa]; pressure_limits (p_min, p_max) [Pa];
    pressure_rate_limit [Pa/s] (inf for none).
    """

    gain: float
    pressure_limits: tuple[float, float]
    reference_pressure: float = 0.0
    pressure_rate_limit: float = math.inf

    def __post_init__(self):
        gain = _real("gain", self.gain)
        if not (math.isfinite(gain) and gain != 0):
            raise ValueError(f"gain must be non-zero and finite (negative: a contracting muscle), got {self.gain}")
        object.__setattr__(self, "gain", gain)
        _check_common(self)

    is_affine = True

    def extension(self, p):
        """Δl [m] at pressure p [Pa] (array-like)."""
        return self.gain * (np.asarray(p, dtype=float) - self.reference_pressure)

    def pressure(self, extension):
        """Inverse map: pressure [Pa] giving extension Δl [m]."""
        return self.reference_pressure + np.asarray(extension, dtype=float) / self.gain

    def slope(self, p):
        """dΔl/dp [m/Pa] at p."""
        return np.full(np.shape(p), self.gain)


@dataclass(frozen=True)
class PolynomialActuator:
    """l = L0 + Σ_k c_k·(p − reference_pressure)^k, k = 1..K, strictly monotone on the limits
    (increasing: extending muscle; decreasing: contracting muscle).

    coefficients (c_1, ..., c_K) in m/Pa^k. The inverse is computed by safeguarded Newton
    iterations (bounded, bracketed by the limits).
    """

    coefficients: tuple[float, ...]
    pressure_limits: tuple[float, float]
    reference_pressure: float = 0.0
    pressure_rate_limit: float = math.inf
    _poly: np.polynomial.Polynomial = field(init=False, repr=False, compare=False)

    is_affine = False

    def __post_init__(self):
        if isinstance(self.coefficients, (str, bytes)) or not hasattr(self.coefficients, "__len__"):
            raise ValueError(f"coefficients must be a list of numbers, got {self.coefficients!r}")
        coeffs = tuple(_real("coefficients", c) for c in self.coefficients)
        if not coeffs or not all(math.isfinite(c) for c in coeffs):
            raise ValueError(f"coefficients must be a non-empty list of finite numbers, got {self.coefficients}")
        if len(coeffs) > MAX_COEFFICIENTS:
            raise ValueError(f"coefficients: at most {MAX_COEFFICIENTS} (degree {MAX_COEFFICIENTS}), got {len(coeffs)}")
        object.__setattr__(self, "coefficients", coeffs)
        _check_common(self)
        lo, hi = self.pressure_limits
        # Work in x = p − p0 so that coefficients are used exactly as written.
        poly = np.polynomial.Polynomial((0.0,) + coeffs)
        object.__setattr__(self, "_poly", poly)
        x_lo, x_hi = lo - self.reference_pressure, hi - self.reference_pressure
        deriv = poly.deriv()
        # Strictly monotone on [lo, hi] ⇔ derivative of one sign (≠ 0) at the ends and at every
        # interior stationary point candidate (real roots of the derivative inside the interval).
        candidates = [x_lo, x_hi, 0.5 * (x_lo + x_hi)]
        with np.errstate(all="ignore"):
            roots = deriv.roots() if deriv.degree() > 0 else []
        for root in roots:
            if abs(root.imag) < 1e-12 * max(1.0, abs(root.real)) and x_lo <= root.real <= x_hi:
                candidates.append(root.real)
        with np.errstate(all="ignore"):
            slopes = deriv(np.array(candidates))
            ends = poly(np.array([x_lo, x_hi]))
        if not (np.all(np.isfinite(slopes)) and np.all(np.isfinite(ends))):
            raise ValueError("coefficients give a non-finite length on the pressure limits (overflow)")
        sign = 1.0 if slopes[0] > 0 else -1.0
        if np.any(sign * slopes <= 0):
            raise ValueError(
                "actuator map is not strictly increasing nor strictly decreasing on the pressure limits (the derivative "
                f"changes sign or is 0 at p = {candidates[int(np.argmin(sign * slopes))] + self.reference_pressure:g} Pa)"
            )

    def extension(self, p):
        return self._poly(np.asarray(p, dtype=float) - self.reference_pressure)

    def slope(self, p):
        return self._poly.deriv()(np.asarray(p, dtype=float) - self.reference_pressure)

    def pressure(self, extension):
        """Inverse of `extension` on the pressure limits (extrapolated linearly beyond them)."""
        target = np.atleast_1d(np.asarray(extension, dtype=float))
        lo, hi = self.pressure_limits
        e_lo, e_hi = float(self.extension(lo)), float(self.extension(hi))
        s_lo, s_hi = float(self.slope(lo)), float(self.slope(hi))
        out = np.empty_like(target)
        sign = 1.0 if e_hi > e_lo else -1.0  # −1: a contracting muscle, solved as the increasing −f
        for i, t in enumerate(target.flat):
            if sign * t <= sign * e_lo:
                out.flat[i] = lo + (t - e_lo) / s_lo
                continue
            if sign * t >= sign * e_hi:
                out.flat[i] = hi + (t - e_hi) / s_hi
                continue
            a, b = lo, hi
            p = lo + (hi - lo) * (t - e_lo) / (e_hi - e_lo)
            for _ in range(100):  # Newton with bisection fallback; converges in a handful
                f = float(self.extension(p)) - t
                if sign * f > 0:
                    b = p
                else:
                    a = p
                step = f / float(self.slope(p))
                p_new = p - step
                if not a < p_new < b:
                    p_new = 0.5 * (a + b)
                if abs(p_new - p) <= 1e-15 * max(1.0, abs(p)) or b - a <= 1e-15 * max(1.0, abs(p)):
                    p = p_new
                    break
                p = p_new
            out.flat[i] = p
        return out.reshape(np.shape(extension))


def _check_common(actuator):
    """Limits, rate limit and reference pressure shared by every actuator model."""
    lo, hi = _check_limits("pressure_limits", actuator.pressure_limits)
    object.__setattr__(actuator, "pressure_limits", (lo, hi))
    p0 = _real("reference_pressure", actuator.reference_pressure)
    if not (math.isfinite(p0) and lo <= p0 <= hi):
        raise ValueError(f"reference_pressure {p0:g} Pa must be finite and within pressure_limits [{lo:g}, {hi:g}] Pa "
                         "(the rest length is the length at the reference pressure)")
    object.__setattr__(actuator, "reference_pressure", p0)
    rate = _real("pressure_rate_limit", actuator.pressure_rate_limit)
    if not rate > 0:
        raise ValueError(f"pressure_rate_limit must be positive, got {actuator.pressure_rate_limit}")
    object.__setattr__(actuator, "pressure_rate_limit", rate)


Actuator = AffineActuator | PolynomialActuator
