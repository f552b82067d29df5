"""A Robot with calibrated parameter values (the input robot is not changed)."""

from __future__ import annotations

import dataclasses

import numpy as np

from ..actuators import PolynomialActuator
from ..robot import Robot
from .parameters import ParameterLayout


def fitted_robot(robot: Robot, layout: ParameterLayout, theta: np.ndarray) -> Robot:
    """`robot` with the section and actuator parameters of θ [SI].

    Length limits that were the image of the pressure limits under the nominal map become the
    image under the fitted map; others are kept, widened if needed to contain the fitted L0.
    """
    value = dict(zip(layout.names, theta))
    sections = []
    for i, s in enumerate(robot.sections):
        L0 = float(value[f"rest_length[{i}]"])
        maps = s.actuators
        if maps is not None and layout.inputs == "pressures":
            values = [_fitted_values(a, value, i, 3 * i + k) for k, a in enumerate(maps)]
            L0, values = _in_limits_gauge(L0, maps, values)
            maps = tuple(_map(a, *v) for a, v in zip(maps, values))
        limits = np.array(s.length_limits, dtype=float)
        if maps is not None:
            for k, (old, new) in enumerate(zip(s.actuators, maps)):  # per muscle
                old_image = s.rest_length + old.extension(np.array(old.pressure_limits))
                if np.allclose(limits[k], old_image, rtol=1e-9, atol=1e-12):
                    limits[k] = L0 + new.extension(np.array(new.pressure_limits))
        limits[:, 0] = np.minimum(limits[:, 0], L0)
        limits[:, 1] = np.maximum(limits[:, 1], L0)
        sections.append(dataclasses.replace(
            s, rest_length=L0, radius=float(value[f"radius[{i}]"]), offset=float(value[f"offset[{i}]"]),
            actuator=maps, length_limits=tuple(map(tuple, limits)),
        ))
    return Robot(sections=sections, name=robot.name, description=robot.description,
                 pressure_unit=robot.pressure_unit, source=robot.source)


def _in_limits_gauge(L0: float, maps: tuple, values: list) -> tuple[float, list]:
    """(L0, values) giving the same lengths with every reference pressure within its limits.

    values: per muscle (gain or coefficients, reference pressure). Affine muscles: l_j = L0 +
    g_j·(p − r_j) is unchanged by L0 → L0 + δ, r_j → r_j + δ/g_j; δ is the smallest shift that
    brings every r_j within [p_min,j, p_max,j] (none if they already are, or if no shift can:
    then the actuator's own check reports it). Unchanged otherwise."""
    limits = [a.pressure_limits for a in maps]
    if all(lo <= r <= hi for (_, r), (lo, hi) in zip(values, limits)) or not all(a.is_affine for a in maps):
        return L0, values
    low = max(g * (lo - r) for (g, r), (lo, hi) in zip(values, limits))
    high = min(g * (hi - r) for (g, r), (lo, hi) in zip(values, limits))
    if low > high:
        return L0, values
    delta = min(max(0.0, low), high)
    return L0 + delta, [(g, min(max(r + delta / g, lo), hi)) for (g, r), (lo, hi) in zip(values, limits)]


def _fitted_values(a, value: dict, i: int, j: int) -> tuple:
    """(gain or coefficients, reference pressure) of muscle j (of section i) from θ: its own
    parameters where θ has them (muscle_gain[j], ...), else its section's (gain[i], ...)."""
    def get(group, tail=""):
        own = f"muscle_{group}[{j}]{tail}"
        return float(value[own] if own in value else value[f"{group}[{i}]{tail}"])

    if a.is_affine:
        return get("gain"), get("reference_pressure")
    return tuple(get("coefficient", f"[{k}]") for k in range(1, len(a.coefficients) + 1)), get("reference_pressure")


def _map(a, shape, p0):
    if a.is_affine:
        return dataclasses.replace(a, gain=shape, reference_pressure=p0)
    return PolynomialActuator(coefficients=shape, pressure_limits=a.pressure_limits, reference_pressure=p0,
                              pressure_rate_limit=a.pressure_rate_limit)
