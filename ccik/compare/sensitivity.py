"""How much the Table III means depend on the robot's geometry.

The bundled octarm geometry is illustrative (the seed gives none), and the muscle layout is
assumed: actuator k at ψ_k = offset + (k − 1)·120°, offsets 0. Every number of the comparison
depends on them. This study changes one part of the geometry at a time by ±10 % and recomputes,
from the same pressures: each approximate model's Table III means of the tip distance from the
exact arc, the same means against the measured tips when there are any, and how far the exact
tip itself moves (which bounds how much any measured error could change).

Configurations given as actuator lengths are scaled with the arm under "length" and do not
depend on "extension" (left out when no configuration gives pressures).

Parts: "radius" (every section's actuator radius d), "length" (rest length, length limits and
actuator gain together: the same arm, scaled), "extension" (actuator gain, and the upper length
limit with it: the same arm, stiffer or softer muscles; only for affine pressure actuators).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..actuators import AffineActuator
from ..model import make_model
from ..robot import Robot
from .accuracy import compare_accuracy, compare_measured
from .configs import ConfigurationSet

FACTORS = (0.9, 1.1)
PARTS = ("radius", "length", "extension")


def scaled_robot(robot: Robot, part: str, factor: float) -> Robot:
    """The robot with one part of its geometry multiplied by `factor` (see the module docstring)."""
    if part not in PARTS:
        raise ValueError(f"part must be one of {', '.join(PARTS)}, got {part!r}")
    if not factor > 0:
        raise ValueError(f"factor must be positive, got {factor!r}")
    sections = []
    for s in robot.sections:
        if part == "radius":
            sections.append(replace(s, radius=s.radius * factor))
        elif part == "length":
            if s.actuators is not None and not _affine(s):
                raise ValueError("part 'length' needs affine actuators")
            act = None if s.actuators is None else [replace(a, gain=a.gain * factor) for a in s.actuators]
            limits = tuple((lo * factor, hi * factor) for lo, hi in s.length_limits)
            sections.append(replace(s, rest_length=s.rest_length * factor, length_limits=limits, actuator=act))
        else:
            if s.actuators is None or not _affine(s):
                raise ValueError("part 'extension' needs affine pressure actuators")
            limits = tuple((lo, s.rest_length + (hi - s.rest_length) * factor) for lo, hi in s.length_limits)
            sections.append(replace(s, actuator=[replace(a, gain=a.gain * factor) for a in s.actuators],
                                    length_limits=limits))
    return replace(robot, sections=sections, name=f"{robot.name} ({part} ×{factor:g})")


def _affine(section) -> bool:
    """Every muscle of the section has an affine map (False without maps)."""
    return section.actuators is not None and all(isinstance(a, AffineActuator) for a in section.actuators)


@dataclass
class SensitivityStudy:
    parts: list[str]
    factors: list[float]
    models: list[str]
    nominal: dict[str, dict[str, float]]  # model → Table III column → mean distance from the exact arc [m]
    # (part, factor) → model → column → mean [m]; the same against measured tips; exact tip shift
    distance: dict[tuple, dict[str, dict[str, float]]] = field(default_factory=dict)
    measured: dict[tuple, dict[str, dict[str, float]]] = field(default_factory=dict)
    nominal_measured: dict[str, dict[str, float]] = field(default_factory=dict)
    exact_shift_mean: dict[tuple, float] = field(default_factory=dict)  # [m]
    exact_shift_max: dict[tuple, float] = field(default_factory=dict)  # [m]

    def largest_change(self, model: str, column: str, measured: bool = False) -> float:
        """Largest |mean(variant) − mean(nominal)| [m] over the variants."""
        table, nominal = (self.measured, self.nominal_measured) if measured else (self.distance, self.nominal)
        return max(abs(v[model][column] - nominal[model][column]) for v in table.values())

    def to_dict(self) -> dict:
        key = lambda k: f"{k[0]} x{k[1]:g}"  # noqa: E731
        return {"parts": self.parts, "factors": self.factors, "models": self.models, "nominal": self.nominal,
                "distance": {key(k): v for k, v in self.distance.items()},
                "measured": {key(k): v for k, v in self.measured.items()},
                "nominal_measured": self.nominal_measured,
                "exact_shift_mean_m": {key(k): v for k, v in self.exact_shift_mean.items()},
                "exact_shift_max_m": {key(k): v for k, v in self.exact_shift_max.items()}}


def sensitivity_study(robot: Robot, configs: ConfigurationSet, lengths_of, options: dict, names,
                      measured: dict | None = None, factors=FACTORS) -> SensitivityStudy:
    """Table III means for every (part, factor) variant of the geometry. lengths_of(robot, configs)
    gives the actuator lengths of the configurations; options: model name → make_model options."""
    def run(r: Robot, length_factor: float = 1.0):
        # configurations given as lengths scale with the arm ("length"); pressures map through it
        cs = configs if length_factor == 1.0 else replace(configs, configurations=tuple(
            c if c.lengths is None else replace(c, lengths=c.lengths * length_factor) for c in configs.configurations))
        models = {n: make_model(r, n, **options.get(n, {})) for n in names}
        acc = compare_accuracy(r, cs, models, lengths_of(r, cs))
        ms = compare_measured(acc, configs, measured) if measured else None
        return acc, ms

    acc0, ms0 = run(robot)
    parts = [p for p in PARTS if p != "extension" or all(_affine(s) for s in robot.sections)]
    if any(s.actuators is not None and not _affine(s) for s in robot.sections):
        parts = [p for p in parts if p == "radius"]
    if all(c.pressures is None for c in configs.configurations):
        parts = [p for p in parts if p != "extension"]  # the actuator gain does not change given lengths
    study = SensitivityStudy(parts=parts, factors=list(factors), models=list(names), nominal=acc0.table_exact,
                             nominal_measured=ms0.table if ms0 else {})
    for part in parts:
        for f in factors:
            acc, ms = run(scaled_robot(robot, part, f), f if part == "length" else 1.0)
            study.distance[(part, f)] = acc.table_exact
            if ms is not None:
                study.measured[(part, f)] = ms.table
            shift = np.linalg.norm(acc.exact_tips - acc0.exact_tips, axis=1)
            study.exact_shift_mean[(part, f)] = float(shift.mean())
            study.exact_shift_max[(part, f)] = float(shift.max())
    return study
