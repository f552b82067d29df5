"""A Robot with calibrated parameter values (the input robot is not changed)."""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.polynomial import Polynomial

from ..actuators import PolynomialActuator
from ..robot import Robot
from .parameters import ParameterLayout


def fitted_robot(robot: Robot, layout: ParameterLayout, theta: np.ndarray) -> Robot:
    """`robot` with the section and actuator parameters of θ [SI], and for a rod layout
    (model "cosserat") each section's fitted bending_stiffness and linear_weight.

    Length limits that were the image of the pressure limits under the nominal map become the
    image under the fitted map; others are kept, widened if needed to contain the fitted L0.
    """
    value = dict(zip(layout.names, theta))
    sections = []
    arm = 0.0  # the rest lengths of the sections so far: a tendon routed from the base runs through them
    for i, s in enumerate(robot.sections):
        L0 = L0_fit = float(value[f"rest_length[{i}]"])
        start = robot.section_slice(i).start
        maps = s.actuators
        if maps is not None and layout.inputs == "pressures":
            values = [_fitted_values(a, value, i, start + k) for k, a in enumerate(maps)]
            L0, values = _in_limits_gauge(L0, maps, values)
            maps = tuple(_map(a, *v) for a, v in zip(maps, values))
        limits = np.array(s.length_limits, dtype=float)
        if maps is not None:
            for k, (old, new) in enumerate(zip(s.actuators, maps)):  # per muscle
                old_image = s.rest_length + old.extension(np.array(old.pressure_limits))
                if np.allclose(limits[k], old_image, rtol=1e-9, atol=1e-12):
                    limits[k] = L0 + new.extension(np.array(new.pressure_limits))
        rest = arm + L0 if s.tendon_routing == "base" else L0
        arm += L0
        limits[:, 0] = np.minimum(limits[:, 0], rest)
        limits[:, 1] = np.maximum(limits[:, 1], rest)
        mechanics = {}
        if layout.model == "cosserat":
            # w is per rest length: a rest length moved by the limits' gauge keeps the section's weight
            mechanics = dict(bending_stiffness=float(value[f"bending_stiffness[{i}]"]),
                             linear_weight=float(value[f"linear_weight[{i}]"]) * L0_fit / L0)
        if s.standard_layout:
            radius = dict(radius=float(value[f"radius[{i}]"]))
        else:  # per-actuator radii (the section's radius is their mean)
            radii = tuple(float(value[f"actuator_radius[{start + k}]"]) for k in range(s.m))
            radius = dict(radius=float(np.mean(radii)), actuator_radii=radii)
        sections.append(dataclasses.replace(
            s, rest_length=L0, offset=float(value[f"offset[{i}]"]), **radius,
            actuator=maps, length_limits=tuple(map(tuple, limits)), **mechanics,
        ))
    return Robot(sections=sections, name=robot.name, description=robot.description,
                 pressure_unit=robot.pressure_unit, source=robot.source)


def _in_limits_gauge(L0: float, maps: tuple, values: list) -> tuple[float, list]:
    """(L0, values) giving the same lengths with every reference pressure within its limits.

    values: per muscle (gain or coefficients, reference pressure r_j). With e_j the muscle's
    extension as a function of p, l_j = L0 + e_j(p) is unchanged by L0 → L0 + δ, e_j → e_j − δ:
    the new reference r'_j solves e_j(r'_j) = δ (affine: r_j + δ/g_j) and the coefficients are
    e_j's Taylor coefficients about it. δ is the smallest shift that brings every r'_j within
    [p_min,j, p_max,j] (none if they already are, or if no shift can: then the actuator's own
    check reports it)."""
    limits = [a.pressure_limits for a in maps]
    if all(lo <= r <= hi for (_, r), (lo, hi) in zip(values, limits)):
        return L0, values
    ext = [Polynomial((0.0, shape) if a.is_affine else (0.0,) + tuple(shape))(Polynomial((-r, 1.0)))
           for a, (shape, r) in zip(maps, values)]  # e_j as a polynomial in p
    low = max(float(e(lo)) for e, (lo, hi) in zip(ext, limits))
    high = min(float(e(hi)) for e, (lo, hi) in zip(ext, limits))
    if not low <= high:
        return L0, values
    delta = min(max(0.0, low), high)
    out = []
    for a, e, (shape, r), (lo, hi) in zip(maps, ext, values, limits):
        if a.is_affine:
            out.append((shape, min(max(r + delta / shape, lo), hi)))
            continue
        a_, b_ = lo, hi  # bisection: e_j is increasing on the limits where the map is valid
        for _ in range(200):
            mid = 0.5 * (a_ + b_)
            if float(e(mid)) < delta:
                a_ = mid
            else:
                b_ = mid
        r_new = 0.5 * (a_ + b_)
        taylor = e(Polynomial((r_new, 1.0))).coef  # e_j(r'_j + x), constant term = δ
        coeffs = tuple(float(c) for c in np.pad(taylor[1:], (0, len(shape)))[:len(shape)])
        out.append((coeffs, r_new))
    return L0 + delta, out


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
