"""`ccik fk`: tip pose for given actuator lengths or pressures."""

from __future__ import annotations

import numpy as np

from .common import add_robot_model_args, dump_json, pressure_factor, robot_and_model


def register(sub):
    p = sub.add_parser("fk", help="forward kinematics: tip pose from actuator lengths or pressures")
    add_robot_model_args(p)
    group = p.add_mutually_exclusive_group()
    group.add_argument("--lengths", type=float, nargs="+", metavar="L", help="actuator lengths [m], 3 per section")
    group.add_argument("--pressures", type=float, nargs="+", metavar="P",
                       help="actuator pressures in the robot file's pressure unit, 3 per section")
    p.add_argument("--allow-outside-limits", action="store_true", help="evaluate lengths outside the robot's limits or off an inextensible section's sum")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(handler=run)


def run(args) -> int:
    robot, model = robot_and_model(args)
    n = robot.n_actuators
    if args.pressures is not None:
        if len(args.pressures) != n:
            raise ValueError(f"--pressures needs {n} values for robot '{robot.name}', got {len(args.pressures)}")
        pressures = np.array(args.pressures) * pressure_factor(robot)
        lengths = robot.lengths_from_pressures(pressures)
    elif args.lengths is not None:
        if len(args.lengths) != n:
            raise ValueError(f"--lengths needs {n} values for robot '{robot.name}', got {len(args.lengths)}")
        lengths = np.array(args.lengths)
    else:
        lengths = robot.rest_lengths
    if not np.all(np.isfinite(lengths)):
        raise ValueError("lengths must be finite (got " + " ".join(f"{v:g}" for v in lengths) + ")")
    if not args.allow_outside_limits:  # box limits and inextensible sums, for lengths and pressures alike
        try:
            robot.check_lengths(lengths)
        except ValueError as exc:
            raise ValueError(f"{exc}; --allow-outside-limits evaluates them anyway") from None
    T = model.fk(lengths, allow_outside_limits=args.allow_outside_limits)
    if args.json:
        print(dump_json({"robot": robot.name, "model": model.name, "options": model.options,
                         "actuator_lengths_m": lengths, "tip_pose": T, "tip_position_m": T[:3, 3]}))
        return 0
    print(f"robot {robot.name}, model {model.name}{' ' + str(model.options) if model.options else ''}")
    print("actuator lengths [m]: " + " ".join(f"{v:.6f}" for v in lengths))
    print("tip position [m]:     " + " ".join(f"{v:+.6f}" for v in T[:3, 3]))
    print("tip pose (4x4, base frame):")
    for row in T:
        print("  " + " ".join(f"{v:+.9f}" for v in row))
    return 0
