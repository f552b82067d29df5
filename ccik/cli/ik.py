"""`ccik ik`: actuator lengths (and pressures) that put the tip at a target."""

from __future__ import annotations

import numpy as np

from ..ik import PointingTarget, solve_ik
from ..ik.solve import DEFAULT_RESTARTS
from .common import add_robot_model_args, dump_json, format_pressures, robot_and_model


def register(sub):
    p = sub.add_parser("ik", help="inverse kinematics: actuator lengths for a tip position, pose or pointing target")
    add_robot_model_args(p, extra_models=("cosserat",),  # its mechanics from the robot file
                         model_help="forward model (default: allen); cosserat takes bending_stiffness and "
                                    "linear_weight from the robot file")
    p.add_argument("--target", type=float, nargs=3, metavar=("X", "Y", "Z"), required=True, help="tip position [m]")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--pose", type=float, nargs=9, metavar="R", help="target rotation, 9 numbers row-major")
    g.add_argument("--pointing", type=float, nargs=3, metavar=("ZX", "ZY", "ZZ"), help="tip z-axis direction")
    p.add_argument("--orientation-weight", type=float, default=None, help="m/rad (default: total rest length)")
    p.add_argument("--q0", type=float, nargs="+", metavar="L", default=None,
                   help="start actuator lengths [m] (default: rest); projected onto the limits and sum constraints "
                        "if outside, as the status then says")
    p.add_argument("--solver", default="lm", choices=("lm", "ipopt"))
    p.add_argument("--restarts", type=int, default=DEFAULT_RESTARTS,
                   help=f"further random starts after a failed one (default: {DEFAULT_RESTARTS})")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(handler=run)


def run(args) -> int:
    robot, model = robot_and_model(args)
    if args.pose is not None:
        T = np.eye(4)
        T[:3, :3] = np.array(args.pose).reshape(3, 3)
        T[:3, 3] = args.target
        target = T
    elif args.pointing is not None:
        target = PointingTarget(args.target, args.pointing)
    else:
        target = np.array(args.target)
    if args.q0 is not None and len(args.q0) != robot.n_actuators:
        raise ValueError(f"--q0 needs {robot.n_actuators} actuator lengths [m] for robot {robot.name}, "
                         f"got {len(args.q0)}")
    r = solve_ik(model, target, q0=args.q0, solver=args.solver, orientation_weight=args.orientation_weight,
                 restarts=args.restarts, seed=args.seed)
    if args.json:
        print(dump_json({"robot": robot.name, "model": model.name, "success": r.success, "status": r.status,
                         "actuator_lengths_m": r.q, "pressures_pa": r.pressures,
                         "position_error_m": r.position_error, "orientation_error_rad": r.orientation_error,
                         "iterations": r.iterations, "restarts": r.restarts, "time_s": r.time_s,
                         "solver": r.solver, "backend": r.backend}))
        return 0 if r.success else 3
    print(f"robot {robot.name}, model {model.name}, solver {r.solver} ({r.backend})")
    print(f"status: {r.status}")
    print("actuator lengths [m]: " + " ".join(f"{v:.9f}" for v in r.q))
    if r.pressures is not None:
        print(f"pressures [{robot.pressure_unit}]:     " + format_pressures(r.pressures, robot))
    print(f"iterations {r.iterations}, restarts {r.restarts}, time {r.time_s * 1e3:.3f} ms")
    return 0 if r.success else 3
