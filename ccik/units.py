"""Units accepted in robot and problem files, and their SI factors.

Everything inside ccik is SI: metres, radians, pascals, seconds.
"""

from __future__ import annotations

import math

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
