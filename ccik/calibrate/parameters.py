"""The calibration parameters of a robot: names, nominal values, scales, bounds, selection.

One flat vector θ holds every parameter a fit could touch, in SI units:

- per section i: ``rest_length[i]`` L0 [m], ``radius[i]`` d [m], ``offset[i]`` ψ0 [rad];
- per section actuator map (shared by the section's three muscles, as in a robot file), only
  with pressure data: ``gain[i]`` [m/Pa] (affine) or ``coefficient[i][k]`` [m/Pa^k]
  (polynomial, k = 1..K), and ``reference_pressure[i]`` [Pa];
- the measurement frame: ``base_position[x|y|z]`` [m] and ``base_rotation[x|y|z]`` [rad] (a
  rotation vector applied after the initial base-pose guess), and ``marker_offset[x|y|z]`` [m],
  the tracked marker in the tip frame, and ``marker_rotation[x|y|z]`` [rad], the marker body's
  orientation in the tip frame (a rotation vector; only measured poses see it, so it is in the
  default set only for pose data).

Groups select several at once: rest_length, radius, offset, gain, coefficient,
reference_pressure, geometry, actuators, base_position, base_rotation, base_pose,
marker_offset, marker_rotation, all. ``rest_length[1]`` selects one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..robot import Robot

AXES = ("x", "y", "z")
SECTION_GROUPS = ("rest_length", "radius", "offset")
ACTUATOR_GROUPS = ("gain", "coefficient", "reference_pressure")
FRAME_GROUPS = ("base_position", "base_rotation", "marker_offset", "marker_rotation")
GROUPS = {
    "geometry": SECTION_GROUPS,
    "actuators": ACTUATOR_GROUPS,
    "base_pose": ("base_position", "base_rotation"),
    "all": SECTION_GROUPS + ACTUATOR_GROUPS + FRAME_GROUPS,
}
DEFAULT_PARAMETERS = ("geometry", "actuators", "base_pose", "marker_offset")

# When the data cannot separate several parameters, the one latest in this order is fixed:
# the measurement frame absorbs what it can, the first section's ψ0 is the conventional gauge of
# the base frame's x axis, and a threshold pressure is what an extension at rest explains least.
_PRIORITY = ("base_position", "base_rotation", "marker_offset", "marker_rotation", "rest_length", "radius", "gain",
             "coefficient", "offset", "reference_pressure")


@dataclass(frozen=True)
class Parameter:
    """One scalar parameter: its name, group, section (or -1), nominal value [SI], the scale
    used to normalise it [SI] and its physical bounds [SI]."""

    name: str
    group: str
    section: int
    nominal: float
    scale: float
    lower: float
    upper: float
    unit: str
    index: int = 0  # axis or coefficient index


@dataclass(frozen=True)
class ParameterLayout:
    """Every parameter of one robot for one kind of input ("pressures" or "lengths")."""

    parameters: tuple[Parameter, ...]
    inputs: str

    @property
    def names(self) -> list[str]:
        return [p.name for p in self.parameters]

    @property
    def nominal(self) -> np.ndarray:
        return np.array([p.nominal for p in self.parameters])

    @property
    def scales(self) -> np.ndarray:
        return np.array([p.scale for p in self.parameters])

    @property
    def lower(self) -> np.ndarray:
        return np.array([p.lower for p in self.parameters])

    @property
    def upper(self) -> np.ndarray:
        return np.array([p.upper for p in self.parameters])

    def __len__(self):
        return len(self.parameters)

    def index(self, name: str) -> int:
        return self.names.index(name)

    def select(self, selection) -> np.ndarray:
        """Indices of the parameters named by `selection` (names or groups, a string or a
        sequence; None for the default set). ValueError naming an unknown one."""
        if selection is None:
            selection = DEFAULT_PARAMETERS
        if isinstance(selection, str):
            selection = [s.strip() for s in selection.split(",") if s.strip()]
        chosen: list[int] = []
        base_groups = SECTION_GROUPS + ACTUATOR_GROUPS + FRAME_GROUPS
        for item in selection:
            if not isinstance(item, str):
                raise ValueError(f"parameters: expected names, got {item!r}")
            composite = item in GROUPS
            groups = GROUPS.get(item, (item,))
            hits = [i for i, p in enumerate(self.parameters) if p.group in groups or p.name == item]
            if not hits and not composite:
                if item in ACTUATOR_GROUPS and self.inputs == "lengths":
                    raise ValueError(f"parameters: {item!r} needs pressure data (these measurements give lengths)")
                if item in base_groups:
                    raise ValueError(f"parameters: this robot has no {item!r} parameter")
                raise ValueError(
                    f"parameters: unknown parameter {item!r}; known: {', '.join(self.names)}, "
                    f"or a group: {', '.join(base_groups + tuple(GROUPS))}"
                )
            chosen.extend(h for h in hits if h not in chosen)
        if not chosen:
            raise ValueError("parameters: the selection names no parameter of this robot")
        return np.array(sorted(chosen), dtype=int)

    def priority(self, indices) -> list[int]:
        """`indices` ordered from the parameter to keep most to the one to fix first."""
        def key(i):
            p = self.parameters[i]
            rank = _PRIORITY.index(p.group)
            # ψ0 of section 0 last among the offsets: it is the base frame's gauge.
            sub = -p.section if p.group == "offset" else p.section
            return (rank, sub, p.index)
        return sorted(indices, key=key)


def layout_for(robot: Robot, inputs: str) -> ParameterLayout:
    """All parameters of `robot` for input kind "pressures" or "lengths"."""
    total = sum(s.rest_length for s in robot.sections)
    params: list[Parameter] = []
    for i, s in enumerate(robot.sections):
        params.append(Parameter(f"rest_length[{i}]", "rest_length", i, s.rest_length, s.rest_length,
                                0.5 * s.rest_length, 2.0 * s.rest_length, "m"))
        params.append(Parameter(f"radius[{i}]", "radius", i, s.radius, s.radius,
                                0.2 * s.radius, 5.0 * s.radius, "m"))
        params.append(Parameter(f"offset[{i}]", "offset", i, s.offset, 1.0,
                                s.offset - math.pi, s.offset + math.pi, "rad"))
    if inputs == "pressures":
        for i, s in enumerate(robot.sections):
            a = s.actuator
            lo, hi = a.pressure_limits
            span = hi - lo
            if a.is_affine:
                params.append(Parameter(f"gain[{i}]", "gain", i, a.gain, a.gain, 0.1 * a.gain, 10.0 * a.gain, "m/Pa"))
            else:
                for k, c in enumerate(a.coefficients, start=1):
                    scale = abs(c) if c != 0 else s.rest_length / span**k
                    bound = 10.0 * max(abs(c), s.rest_length / span**k)
                    lower = 0.1 * c if (k == 1 and c > 0) else -bound
                    upper = 10.0 * c if (k == 1 and c > 0) else bound
                    params.append(Parameter(f"coefficient[{i}][{k}]", "coefficient", i, c, scale, lower, upper,
                                            f"m/Pa^{k}", index=k))
            # A Robot's reference pressure must lie within its pressure limits (L0 is the length there).
            params.append(Parameter(f"reference_pressure[{i}]", "reference_pressure", i, a.reference_pressure,
                                    span, lo, hi, "Pa"))
    for group, scale, bound, unit in (("base_position", 0.1 * total, 10.0 * total, "m"),
                                      ("base_rotation", 1.0, math.pi, "rad"),
                                      ("marker_offset", 0.1 * total, total, "m"),
                                      ("marker_rotation", 1.0, math.pi, "rad")):
        for k, axis in enumerate(AXES):
            params.append(Parameter(f"{group}[{axis}]", group, -1, 0.0, scale, -bound, bound, unit, index=k))
    return ParameterLayout(tuple(params), inputs)
