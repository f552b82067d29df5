"""Actuator models: the map from a muscle's pressure to its length.

Each model maps a pressure p [Pa] to an actuator extension Δl = l − L0 [m] from the section's
rest length L0. The map is strictly increasing on the pressure limits, so it is invertible there
and pressure limits are equivalent to length limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


def _check_limits(name: str, limits) -> tuple[float, float]:
    lo, hi = (float(v) for v in limits)
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError(f"{name} must be finite, got {limits}")
    if not lo < hi:
        raise ValueError(f"{name} needs min < max, got {limits}")
    return lo, hi


@dataclass(frozen=True)
class AffineActuator:
    """l = L0 + gain·(p − reference_pressure) on pressure_limits.

    gain [m/Pa] > 0; reference_pressure [Pa]; pressure_limits (p_min, p_max) [Pa];
    pressure_rate_limit [Pa/s] (inf for none).
    """

    gain: float
    pressure_limits: tuple[float, float]
    reference_pressure: float = 0.0
    pressure_rate_limit: float = math.inf

    def __post_init__(self):
        if not (math.isfinite(self.gain) and self.gain > 0):
            raise ValueError(f"gain must be positive and finite, got {self.gain}")
        object.__setattr__(self, "pressure_limits", _check_limits("pressure_limits", self.pressure_limits))
        if not self.pressure_rate_limit > 0:
            raise ValueError(f"pressure_rate_limit must be positive, got {self.pressure_rate_limit}")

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
    """l = L0 + Σ_k c_k·(p − reference_pressure)^k, k = 1..K, strictly increasing on the limits.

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
        coeffs = tuple(float(c) for c in self.coefficients)
        if not coeffs or not all(math.isfinite(c) for c in coeffs):
            raise ValueError(f"coefficients must be a non-empty list of finite numbers, got {self.coefficients}")
        object.__setattr__(self, "coefficients", coeffs)
        lo, hi = _check_limits("pressure_limits", self.pressure_limits)
        object.__setattr__(self, "pressure_limits", (lo, hi))
        if not self.pressure_rate_limit > 0:
            raise ValueError(f"pressure_rate_limit must be positive, got {self.pressure_rate_limit}")
        # Work in x = p − p0 so that coefficients are used exactly as written.
        poly = np.polynomial.Polynomial((0.0,) + coeffs)
        object.__setattr__(self, "_poly", poly)
        x_lo, x_hi = lo - self.reference_pressure, hi - self.reference_pressure
        deriv = poly.deriv()
        # Strictly increasing on [lo, hi] ⇔ derivative > 0 at the ends and at every interior
        # stationary point candidate (real roots of the derivative inside the interval).
        candidates = [x_lo, x_hi, 0.5 * (x_lo + x_hi)]
        for root in deriv.roots() if deriv.degree() > 0 else []:
            if abs(root.imag) < 1e-12 * max(1.0, abs(root.real)) and x_lo <= root.real <= x_hi:
                candidates.append(root.real)
        slopes = deriv(np.array(candidates))
        if np.any(slopes <= 0):
            raise ValueError(
                "actuator map is not strictly increasing on the pressure limits "
                f"(derivative ≤ 0 at p = {candidates[int(np.argmin(slopes))] + self.reference_pressure:g} Pa)"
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
        for i, t in enumerate(target.flat):
            if t <= e_lo:
                out.flat[i] = lo + (t - e_lo) / s_lo
                continue
            if t >= e_hi:
                out.flat[i] = hi + (t - e_hi) / s_hi
                continue
            a, b = lo, hi
            p = lo + (hi - lo) * (t - e_lo) / (e_hi - e_lo)
            for _ in range(100):  # Newton with bisection fallback; converges in a handful
                f = float(self.extension(p)) - t
                if f > 0:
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


Actuator = AffineActuator | PolynomialActuator
