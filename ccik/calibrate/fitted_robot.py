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
        actuator = s.actuator
        if actuator is not None and layout.inputs == "pressures":
            p0 = float(value[f"reference_pressure[{i}]"])
            if actuator.is_affine:
                actuator = dataclasses.replace(actuator, gain=float(value[f"gain[{i}]"]), reference_pressure=p0)
            else:
                coeffs = tuple(float(value[f"coefficient[{i}][{k}]"]) for k in range(1, len(actuator.coefficients) + 1))
                actuator = PolynomialActuator(coefficients=coeffs, pressure_limits=actuator.pressure_limits,
                                              reference_pressure=p0, pressure_rate_limit=actuator.pressure_rate_limit)
        limits = np.array(s.length_limits, dtype=float)
        if s.actuator is not None:
            old_image = s.rest_length + s.actuator.extension(np.array(s.actuator.pressure_limits))
            if np.allclose(limits, old_image, rtol=1e-9, atol=1e-12):
                limits = np.tile(L0 + actuator.extension(np.array(actuator.pressure_limits)), (3, 1))
        limits[:, 0] = np.minimum(limits[:, 0], L0)
        limits[:, 1] = np.maximum(limits[:, 1], L0)
        sections.append(dataclasses.replace(
            s, rest_length=L0, radius=float(value[f"radius[{i}]"]), offset=float(value[f"offset[{i}]"]),
            actuator=actuator, length_limits=tuple(map(tuple, limits)),
        ))
    return Robot(sections=sections, name=robot.name, description=robot.description,
                 pressure_unit=robot.pressure_unit, source=robot.source)


