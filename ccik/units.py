"""Units accepted in robot and problem files, and their SI factors.

Everything inside ccik is SI: metres, radians, pascals, seconds.
"""

from __future__ import annotations

import math

import numpy as np

LENGTH_UNITS = {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "in": 0.0254}
PRESSURE_UNITS = {
    "Pa": 1.0,
    "kPa": 1e3,
    "MPa": 1e6,
    "bar": 1e5,
    "psi": 6894.757293168361,  # lbf/in^2, exact by definition of lbf and inch
}
ANGLE_UNITS = {"rad": 1.0, "deg": math.pi / 180.0}

_TABLES = {"length": LENGTH_UNITS, "pressure": PRESSURE_UNITS, "angle": ANGLE_UNITS}


def si_factor(kind: str, unit: str) -> float:
    """Factor that converts a value in `unit` to SI. Raises KeyError on an unknown unit."""
    table = _TABLES[kind]
    if unit not in table:
        raise KeyError(f"unknown {kind} unit '{unit}'; known: {', '.join(table)}")
    return table[unit]


def known_units(kind: str) -> tuple[str, ...]:
    """The unit names accepted for `kind` ("length", "pressure", "angle")."""
    return tuple(_TABLES[kind])


def thousandfold_hint(kind: str, unit: str, values, lower, upper) -> str:
    """" (looks like mm given as m?)"-style suffix when `values` (in `unit`) are outside
    [lower, upper] (same unit) but would all fit if they were 1000× smaller or larger, i.e. were
    meant in the unit 1000× smaller or larger than `unit`; "" otherwise."""

    v, lo, hi = (np.asarray(a, dtype=float) for a in (values, lower, upper))
    table = _TABLES[kind]
    base = table.get(unit)
    if base is None or v.size == 0 or not np.all(np.isfinite(v)):
        return ""
    for scale, ratio in ((1e-3, 1e-3), (1e3, 1e3)):  # values 1000× too large, then too small
        x = v * scale
        if np.all((x >= lo) & (x <= hi)):
            # too large: the numbers were in the unit `ratio` times `unit` (e.g. mm for m)
            other = next((u for u, f in table.items() if math.isclose(f, base * ratio, rel_tol=1e-12)), None)
            if other is not None:
                return f" (looks like {other} given as {unit}?)"
            return f" (looks 1000× too {'large' if scale < 1 else 'small'}: a unit mix-up?)"
    return ""
