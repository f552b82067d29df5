"""Plants for tracking studies: the model that "is" the robot, possibly not the controller's.

A plant is anything with `fk(q) -> (4, 4)`; a ccik Model is one. `make_plant` builds a model of a
perturbed robot (e.g. actuator radius off by 5 %), and `parse_plant` reads the CLI spelling
"MODEL[:key=value,...]", e.g. "godage:order=4" or "allen:radius_scale=1.05".
"""

from __future__ import annotations

import dataclasses

from ..model import MODEL_NAMES, Model, make_model
from ..robot import Robot

_SCALES = ("radius_scale", "rest_length_scale")


def make_plant(robot: Robot, model: str = "allen", *, radius_scale: float = 1.0,
               rest_length_scale: float = 1.0, **model_options) -> Model:
    """Model `model` of `robot` with every section's radius d and rest length L0 scaled.

    Length limits are kept (they are the actuators' physical stroke), so scaling L0 outside
    them is rejected by ccik.Section."""
    for name, v in (("radius_scale", radius_scale), ("rest_length_scale", rest_length_scale)):
        if not (isinstance(v, (int, float)) and 0 < v < 10):
            raise ValueError(f"{name} must be a positive number near 1, got {v!r}")
    if radius_scale == 1.0 and rest_length_scale == 1.0:
        return make_model(robot, model, **model_options)
    sections = [dataclasses.replace(s, radius=s.radius * radius_scale, rest_length=s.rest_length * rest_length_scale,
                                    length_limits=s.length_limits) for s in robot.sections]
    perturbed = dataclasses.replace(robot, sections=sections, name=f"{robot.name} (perturbed)")
    return make_model(perturbed, model, **model_options)


def parse_plant(spec: str, robot: Robot) -> Model:
    """'MODEL[:key=value,...]' → make_plant(robot, MODEL, ...). Keys: order (godage), span
    (walker_frazelle), arc_length (jones), radius_scale, rest_length_scale."""
    name, _, rest = spec.partition(":")
    name = name.strip()
    if name not in MODEL_NAMES:
        raise ValueError(f"--plant: unknown model {name!r}; choose one of {', '.join(MODEL_NAMES)}")
    opts: dict = {}
    for item in filter(None, (s.strip() for s in rest.split(","))):
        key, eq, value = item.partition("=")
        if not eq:
            raise ValueError(f"--plant: expected key=value, got {item!r}")
        key = key.strip()
        if key == "order":
            opts[key] = int(value)
        elif key in _SCALES or key == "span" and value != "paper":
            opts[key] = float(value)
        else:
            opts[key] = value
    return make_plant(robot, name, **opts)
