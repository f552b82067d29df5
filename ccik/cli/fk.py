"""`ccik fk`: tip pose for given actuator lengths or pressures."""

from __future__ import annotations

import numpy as np

from ..robot import equality_violation
from ..units import LENGTH_UNITS, thousandfold_hint
from .common import add_robot_model_args, dump_json, pressure_factor, robot_and_model


def register(sub):
    p = sub.add_parser("fk", help="forward kinematics: tip pose from actuator lengths or pressures")
    add_robot_model_args(p)
    group = p.add_mutually_exclusive_group()
    group.add_argument("--lengths", type=float, nargs="+", metavar="L", help="actuator lengths in the robot file's length unit, 3 per section")
    group.add_argument("--pressures", type=float, nargs="+", metavar="P",
                       help="actuator pressures in the robot file's pressure unit, 3 per section")
    p.add_argument("--allow-outside-limits", action="store_true", help="evaluate lengths outside the robot's limits or off an inextensible section's sum")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(handler=run)


def run(args) -> int:
    robot, model = robot_and_model(args)
    n = robot.n_actuators
    unit = robot.length_unit
    to_m = LENGTH_UNITS[unit]
    if args.pressures is not None:
        if len(args.pressures) != n:
            raise ValueError(f"--pressures needs {n} values for robot '{robot.name}', got {len(args.pressures)}")
        pressures = np.array(args.pressures) * pressure_factor(robot)
        lengths = robot.lengths_from_pressures(pressures)
    elif args.lengths is not None:
        if len(args.lengths) != n:
            raise ValueError(f"--lengths needs {n} values for robot '{robot.name}', got {len(args.lengths)}")
        lengths = np.array(args.lengths) * to_m
    else:
        lengths = robot.rest_lengths
    if not np.all(np.isfinite(lengths)):
        raise ValueError("lengths must be finite (got " + " ".join(f"{v / to_m:g}" for v in lengths) + f" {unit})")
    if not args.allow_outside_limits:  # box limits and inextensible sums, for lengths and pressures alike
        _check(robot, args, lengths)
    T = model.fk(lengths, allow_outside_limits=args.allow_outside_limits)
    position = T[:3, 3] / to_m
    if args.json:
        print(dump_json({"robot": robot.name, "model": model.name, "options": model.options, "length_unit": unit,
                         "actuator_lengths": lengths / to_m, "tip_position": position,
                         "actuator_lengths_m": lengths, "tip_position_m": T[:3, 3], "tip_pose": T}))
        return 0
    decimals = max(0, 6 + round(np.log10(to_m)))  # micrometres in every unit
    print(f"robot {robot.name}, model {model.name}{' ' + str(model.options) if model.options else ''}")
    print(f"actuator lengths [{unit}]: " + " ".join(f"{v:.{decimals}f}" for v in lengths / to_m))
    print(f"tip position [{unit}]:     " + " ".join(f"{v:+.{decimals}f}" for v in position))
    print("tip pose (4x4, base frame, translation in m):")
    for row in T:
        print("  " + " ".join(f"{v:+.9f}" for v in row))
    return 0


def _check(robot, args, lengths):
    """Refuse lengths [m] outside the robot's limits, in the file's length unit, with the 1000×
    hint; then the inextensible sums (Robot.check_lengths)."""
    unit, to_m = robot.length_unit, LENGTH_UNITS[robot.length_unit]
    b = robot.feasible_length_bounds
    bad = np.flatnonzero((lengths < b[:, 0]) | (lengths > b[:, 1]))
    if bad.size:
        i = int(bad[0])
        lo, hi, v = b[i, 0] / to_m, b[i, 1] / to_m, lengths[i] / to_m
        what = "--lengths" if args.lengths is not None else "the lengths of --pressures"
        raise ValueError(f"{what}: length {i} = {v:.9g} {unit} is outside its limits [{lo:.9g}, {hi:.9g}] {unit} "
                         f"(by {max(lo - v, v - hi):.3g} {unit}){_hint(robot, args)}; "
                         f"--allow-outside-limits evaluates them anyway")
    # within the limits: no 1000× hint; lengths in the file's unit
    prefix = "" if args.lengths is not None else "--pressures: the muscles' lengths at these pressures: "
    what = "--lengths" if args.lengths is not None else "lengths"
    if not robot.standard_layout:
        message = equality_violation(robot, lengths, 1e-9, what, unit,
                                     "--allow-outside-limits evaluates their least-squares projection")
        if message:
            raise ValueError(prefix + message)
        return
    for i, s in enumerate(robot.sections):
        total = float(lengths[3 * i:3 * i + 3].sum())
        if not s.extensible and abs(total - 3 * s.rest_length) > 1e-9:
            raise ValueError(f"{prefix}{what}[{3 * i}:{3 * i + 3}] sum to {total / to_m:.9g} {unit}, but section {i} "
                             f"is inextensible: l1 + l2 + l3 must equal 3·L0 = {3 * s.rest_length / to_m:.9g} {unit}; "
                             "--allow-outside-limits evaluates them anyway")


def _hint(robot, args) -> str:
    """The 1000× suffix for --lengths (in the file's length unit) or --pressures (its pressure unit)."""
    b = robot.feasible_length_bounds
    if args.lengths is not None:
        to_m = LENGTH_UNITS[robot.length_unit]
        return thousandfold_hint("length", robot.length_unit, np.array(args.lengths), b[:, 0] / to_m, b[:, 1] / to_m)
    if args.pressures is not None:
        lo, hi = _pressure_bounds(robot)
        return thousandfold_hint("pressure", robot.pressure_unit, np.array(args.pressures), lo, hi)
    return ""


def _pressure_bounds(robot):
    """Per-actuator pressure limits in the file's unit (±inf for actuators without a pressure model)."""
    limits = robot.pressure_limits / pressure_factor(robot)
    return limits[:, 0], limits[:, 1]
