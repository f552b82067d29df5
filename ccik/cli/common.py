"""Arguments and output helpers shared by the subcommands."""

from __future__ import annotations

import json
import math

import numpy as np

from ..model import MODEL_NAMES
from ..units import PRESSURE_UNITS


def add_robot_model_args(parser, model: bool = True):
    parser.add_argument("--robot", default="octarm", help="bundled robot name or path to a robot TOML (default: octarm)")
    if model:
        parser.add_argument("--model", default="allen", choices=MODEL_NAMES, help="forward model (default: allen)")
        parser.add_argument("--order", type=int, default=None, help="Godage truncation order N")
        parser.add_argument("--span", default=None, help="Walker-Frazelle span [rad] or 'paper'")


def model_options(args) -> dict:
    opts = {}
    if getattr(args, "order", None) is not None:
        if args.model != "godage":
            raise ValueError("--order applies to --model godage only")
        opts["order"] = args.order
    if getattr(args, "span", None) is not None:
        if args.model != "walker_frazelle":
            raise ValueError("--span applies to --model walker_frazelle only")
        opts["span"] = args.span if args.span == "paper" else float(args.span)
    return opts


def robot_and_model(args):
    """(Robot, Model) from --robot, --model and the model options."""
    from ..model import make_model
    from ..robot_file import load_robot

    robot = load_robot(args.robot)
    return robot, make_model(robot, args.model, **model_options(args))


def pressure_factor(robot) -> float:
    """SI factor of the robot file's declared pressure unit."""
    return PRESSURE_UNITS.get(robot.pressure_unit, 1.0)


def to_jsonable(x):
    """Recursively convert numpy values to JSON; non-finite floats become null."""
    if isinstance(x, dict):
        return {str(k): to_jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [to_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return to_jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(float(x)) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def dump_json(obj) -> str:
    return json.dumps(to_jsonable(obj), indent=2, allow_nan=False)
