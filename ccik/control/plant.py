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
    if name == "cosserat":
        return _parse_rod_plant(rest, robot)
    if name not in MODEL_NAMES:
        raise ValueError(f"--plant: unknown model {name!r}; choose one of {', '.join(MODEL_NAMES)}")
    opts: dict = {}
    allowed = _SCALES + tuple(_model_options(name))
    for item in filter(None, (s.strip() for s in rest.split(","))):
        key, eq, value = item.partition("=")
        key, value = key.strip(), value.strip()
        if not eq:
            raise ValueError(f"--plant: expected key=value, got {item!r}")
        if key not in allowed:
            raise ValueError(f"--plant: unknown option {key!r} for model {name}; allowed: {', '.join(allowed)}")
        try:
            if key == "order":
                opts[key] = int(value)
            elif key in _SCALES or key == "span" and value != "paper":
                opts[key] = float(value)
            else:
                opts[key] = value
        except ValueError:
            kind = "an integer" if key == "order" else "a number" + (" or 'paper'" if key == "span" else "")
            raise ValueError(f"--plant: {key} must be {kind}, got {value!r}") from None
    return make_plant(robot, name, **opts)


def _model_options(name: str) -> tuple:
    """The option names of model `name` (its module's OPTIONS)."""
    import importlib

    return tuple(importlib.import_module(f"ccik.models.{name}").OPTIONS)


# The rod plant's keys: SI values (N·m², N/m of rest length, N); per-section lists and vectors
# separated by "/" (the comma separates keys), e.g.
# "cosserat:bending_stiffness=4/2/1,linear_weight=14/9/5,gravity_direction=1/0/0".
_ROD_KEYS = ("bending_stiffness", "linear_weight", "torsional_stiffness", "gravity_direction", "tip_force", "nodes")


def _parse_rod_plant(rest: str, robot: Robot) -> Model:
    """'key=value,...' of the static rod plant (ccik/models/cosserat.py) → its model."""
    opts: dict = {}
    for item in filter(None, (s.strip() for s in rest.split(","))):
        key, eq, value = item.partition("=")
        key, value = key.strip(), value.strip()
        if not eq:
            raise ValueError(f"--plant: expected key=value, got {item!r}")
        if key not in _ROD_KEYS:
            raise ValueError(f"--plant: unknown option {key!r} for model cosserat; allowed: {', '.join(_ROD_KEYS)}")
        try:
            if key == "nodes":
                opts[key] = int(value)
            else:
                numbers = [float(v) for v in value.split("/")]
                opts[key] = numbers if len(numbers) > 1 or key in ("gravity_direction", "tip_force") else numbers[0]
        except ValueError:
            kind = "an integer" if key == "nodes" else "a number or numbers separated by '/'"
            raise ValueError(f"--plant: {key} must be {kind}, got {value!r}") from None
    try:
        return make_model(robot, "cosserat", **opts)
    except ValueError as exc:
        raise ValueError(f"--plant cosserat: {exc}") from None
