"""`ccik track TRAJECTORY`: track a bundled or file trajectory with the QP resolved-rate controller."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

from ..outputs import OutputFolder, atomic_write_text
from ..robot_file import load_robot
from ..view.run_file import summary_with_run
from .common import add_robot_model_args, dump_json, robot_and_model, to_jsonable
from .view import add_view_args, hold_view


def register(sub):
    p = sub.add_parser("track", help="track a trajectory with the QP resolved-rate controller")
    p.add_argument("trajectory", help="bundled trajectory name (circle, line, figure_eight, helix, pose_circle) or TOML path")
    add_robot_model_args(p, robot_help="bundled robot name or path to a robot TOML (default: the trajectory's "
                                       "`robot` key, else octarm)", extra_models=("cosserat",),
                         model_help="controller's model (default: allen); cosserat takes bending_stiffness and "
                                    "linear_weight from the robot file")
    p.set_defaults(robot=None)  # the trajectory file's `robot` key, else octarm
    p.add_argument("--plant", default=None, metavar="SPEC",
                   help="plant model MODEL[:key=value,...], e.g. godage:order=4 or allen:radius_scale=1.05 "
                        "(default: the controller's model)")
    p.add_argument("--dt", type=float, default=None, help="control period [s] (default: the trajectory's)")
    p.add_argument("--solver", default="ccik", help="QP solver: ccik (compiled exact step, default), osqp, or a "
                   "qpsolvers name, e.g. daqp")
    p.add_argument("--error-threshold", type=float, default=None, metavar="M",
                   help="the run fails if the tip error after the transient exceeds this [m] "
                        "(default 1e-2 × the robot's length, the sum of its rest lengths)")
    p.add_argument("--orientation-threshold", type=float, default=0.05, metavar="RAD",
                   help="pose trajectories: the run fails if the orientation error after the transient "
                        "exceeds this [rad] (default 0.05, ~2.9°)")
    p.add_argument("--obstacles", default=None, metavar="FILE",
                   help="obstacle TOML (path, or a bundled name such as circle_three_spheres): the controller keeps "
                        "the backbone min_distance from them; replaces the trajectory's [obstacles] table")
    p.add_argument("--no-avoidance", action="store_true",
                   help="with obstacles: run the default controller (no ObstacleAvoidance) and only measure the "
                        "clearance (the run fails if the backbone comes closer than min_distance)")
    p.add_argument("--no-tip-feedback", action="store_true",
                   help="the controller sees actuator lengths only (its own FK), not the plant's measured tip")
    p.add_argument("--transient", type=float, default=1.0, help="seconds excluded from the error statistics")
    p.add_argument("--out", default=None, metavar="DIR", help="write DIR/<trajectory>.png and DIR/<trajectory>.json")
    p.add_argument("--force", action="store_true", help="write into DIR even if it holds other files")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--view", action="store_true", help="stream the run live to a browser view (needs ccik[view])")
    add_view_args(p)
    p.set_defaults(handler=run)


def _robot_key(trajectory) -> str:
    """The trajectory's `robot` key; a relative path is taken relative to the trajectory file."""
    key = trajectory.robot
    if key and (key.endswith(".toml") or "/" in key or "\\" in key) and not Path(key).is_absolute() \
            and trajectory.source != "<code>":
        beside = Path(trajectory.source).parent / key
        if beside.exists():
            return str(beside)
    return key


def run(args) -> int:
    # Imported here, not at the top: every `ccik` command imports this module to register it.
    from ..control import load_trajectory, track
    from ..control.plant import parse_plant
    from ..control.tracking import UnreachableTrajectoryError
    from .view import live_view  # --view: the plant draws each step, paced in real time (ccik.view.live)

    trajectory = load_trajectory(args.trajectory)
    folder = None
    if args.out:
        from ..compare import require

        require("matplotlib", "the figure of --out", "ccik track")  # before the run, not after
        folder = OutputFolder(args.out, "ccik track", force=args.force)
    _check_robot_key(args, trajectory)
    robot, model = robot_and_model(args)
    scene = _obstacle_scene(args, trajectory, robot)
    dt = trajectory.dt if args.dt is None else args.dt
    if not args.transient >= 0 or not args.transient < trajectory.duration:
        raise ValueError(f"--transient {args.transient:g} s must be ≥ 0 and shorter than the trajectory "
                         f"({trajectory.duration:g} s)")
    plant = parse_plant(args.plant, robot) if args.plant else None
    controller, limit = _controller(args, model, trajectory, scene, dt)
    viewer = None
    try:
        if args.view:  # (the reach is checked before the view serves)
            viewer, plant = live_view(model, plant, trajectory, dt, args)
        result = track(model, trajectory, controller, plant, tip_feedback=not args.no_tip_feedback,
                       progress=trajectory.times(dt).size > 2000 or args.out is not None,
                       transient=args.transient, error_threshold=args.error_threshold,
                       orientation_threshold=args.orientation_threshold, obstacles=scene,
                       obstacle_limit=limit)
    except UnreachableTrajectoryError as exc:
        print(f"ccik: tracking refused: {exc}", file=sys.stderr)
        if viewer is not None:
            viewer.close()
        return 1
    except BaseException:
        if viewer is not None:
            viewer.close()
        raise
    summary = result.summary(args.transient)
    failed = not summary["ok"]
    paths = _write_outputs(folder, args, trajectory, scene, result, summary, failed)
    kept = ("; kept the earlier good results " + ", ".join(str(folder.path / n) for n in folder.kept)
            if folder is not None and folder.kept else "")
    if args.json:
        print(dump_json({**summary, **paths}))
        sys.stdout.flush()
    else:
        _print_summary(args, trajectory, dt, summary, paths)
    if viewer is not None:
        hold_view(viewer, result, "track")
    if failed:
        print(f"ccik: tracking failed: {summary['verdict']}{kept}", file=sys.stderr)
        return 1
    return 0


def _check_robot_key(args, trajectory) -> None:
    """--robot from the trajectory's `robot` key (else octarm), or ValueError when --robot names
    another robot than the key."""
    key = _robot_key(trajectory)
    if args.robot is None:
        args.robot = key or "octarm"
    elif key:
        # the same robot: the same sections once loaded (a bundled name, a path, or a file beside
        # the trajectory's); a key that names no loadable robot is compared with the robot's name
        given = load_robot(args.robot)
        try:
            wanted = load_robot(key)
            same = given.sections == wanted.sections  # the same geometry, limits and maps
        except ValueError:
            same = given.name == trajectory.robot
        if not same:
            raise ValueError(f"trajectory {trajectory.name} is for robot {trajectory.robot!r} (its `robot` key), "
                             f"but --robot {args.robot} ({given.name!r}, another robot) was given; drop --robot or use a trajectory "
                             "for that robot")


def _obstacle_scene(args, trajectory, robot):
    """The run's ObstacleScene: --obstacles (checked against the robot), else the trajectory's."""
    if args.obstacles is None:
        return trajectory.obstacles
    from ..control.obstacle_scene import load_obstacle_scene

    scene = load_obstacle_scene(args.obstacles)
    key = scene.info.get("robot")
    if key:
        try:
            same = load_robot(key).sections == robot.sections
        except ValueError:
            same = key == robot.name
        if not same:
            raise ValueError(f"obstacle file {scene.source} is for robot {key!r} (its `robot` key), but the run "
                             f"is on {robot.name!r}; use obstacles made for that robot")
    return scene


def _controller(args, model, trajectory, scene, dt):
    """(controller, its ObstacleAvoidance or None): the default step, or with obstacles the
    task-based step with the tip task as the default controller's."""
    from ..control import ResolvedRateController
    from ..control.tasks import Posture, TipPose, TipPosition

    if args.no_avoidance and scene is None:
        raise ValueError("--no-avoidance needs obstacles (--obstacles FILE or the trajectory's [obstacles] table)")
    if scene is None or args.no_avoidance:
        return ResolvedRateController(model, dt, solver=args.solver), None
    if args.solver != "ccik":  # the stage driver solves every stage with ccik_qp
        raise ValueError(f"--solver {args.solver} does not apply with obstacles: the task-based step solves "
                         "its stages with ccik's exact QP (drop --solver)")
    limit = scene.limit()
    tip = TipPose() if trajectory.is_pose else TipPosition()
    return ResolvedRateController(model, dt, solver=args.solver, tasks=[tip, Posture()], constraints=[limit]), limit


def _write_outputs(folder, args, trajectory, scene, result, summary, failed: bool) -> dict:
    """With --out: the figure and the JSON (summary and time series) in the folder; their paths."""
    if folder is None:
        return {}
    folder.failed = failed  # a failed run keeps an earlier good run's files (ccik.outputs)
    with folder as out:
        tag = trajectory.name + (f"_plant-{args.plant}" if args.plant else "") + (
            f"_obstacles-{scene.info.get('name', 'file')}" if args.obstacles is not None else "") + (
            "_no-avoidance" if args.no_avoidance else "")
        # a file name, never a path (a trajectory named "../x" must not write beside --out)
        tag = re.sub(r"[^A-Za-z0-9_.-]+", "-", tag).strip(".-") or "trajectory"
        result.plot(out / f"{tag}.png", args.transient)
        # the time series too, for `ccik view --play`
        atomic_write_text(out / f"{tag}.json",
                          summary_with_run(json.dumps(to_jsonable(summary), indent=2), result))
    # (each trajectory's files beside those of earlier runs in the same folder)
    return {"plot": str(folder.moved.get(f"{tag}.png", folder.path / f"{tag}.png")),
            "json": str(folder.moved.get(f"{tag}.json", folder.path / f"{tag}.json"))}


def _print_summary(args, trajectory, dt: float, s: dict, paths: dict) -> None:
    """The run's summary as text lines on stdout."""
    print(f"trajectory {trajectory.name}: {s['steps']} steps of {dt * 1e3:g} ms; controller {s['controller_model']}, "
          f"plant {s['plant_model']}, solver {args.solver}, tip feedback {'on' if not args.no_tip_feedback else 'off'}")
    print(f"  position error after {args.transient:g} s: RMS {s['rms_error_m'] * 1e6:.3f} µm, max {s['max_error_m'] * 1e6:.3f} µm "
          f"(max over the whole run {s['max_error_all_m'] * 1e6:.3f} µm)")
    if "rms_orientation_error_rad" in s:
        print(f"  orientation error: RMS {s['rms_orientation_error_rad'] * 1e3:.3f} mrad, max {s['max_orientation_error_rad'] * 1e3:.3f} mrad")
    v = s["violations"]
    print(f"  limit violations > {s['tolerance']:g}: {s['violation_count']}  (largest: "
          + ", ".join(f"{k} {val:.3g}" for k, val in v.items()) + ")")
    if "pressure_limit_active_fraction" in s:
        print(f"  pressure limit active at {100 * s['pressure_limit_active_fraction']:.1f} % of steps; "
              f"length-rate limit at {100 * s['rate_limit_active_fraction']:.1f} %")
    st, sp = s["solve_time_s"], s["step_time_s"]
    print(f"  QP solve median {st['median'] * 1e6:.1f} µs, p99 {st['p99'] * 1e6:.1f} µs; whole step median "
          f"{sp['median'] * 1e6:.1f} µs, p99 {sp['p99'] * 1e6:.1f} µs; statuses {s['statuses']}"
          + (f"; posture stage skipped on {s['posture_skipped_steps']} steps" if s["posture_skipped_steps"] else ""))
    if "obstacles" in s:
        ob = s["obstacles"]
        print(f"  obstacles ({ob['count']} from {ob['source']}, min_distance {ob['min_distance_m'] * 1e3:g} mm"
              f"{', measured only (--no-avoidance)' if args.no_avoidance else ''}): "
              f"clearance min {ob['min_clearance_m'] * 1e3:.4g} mm at t = {ob['min_clearance_t_s']:g} s "
              f"({ob['sample_points_per_section']} backbone points per section); obstacle rows active on "
              f"{ob['limited_steps']} steps; {ob['violating_states']} states closer than min_distance − "
              f"{ob['tolerance_m']:g} m")
        for o in ob["per_obstacle"]:
            print(f"    {o['label']}: min {o['min_clearance_m'] * 1e3:.4g} mm at t = {o['t_s']:g} s, "
                  f"active on {o['limited_steps']} steps")
    for pth in paths.values():
        print(f"  wrote {pth}")
    print(f"  verdict: {s['verdict']}")
