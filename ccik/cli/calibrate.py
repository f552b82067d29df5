"""`ccik calibrate`: fit a robot's geometry, actuator maps and measurement frame to measured tips."""

from __future__ import annotations

import sys
from pathlib import Path

from .common import add_robot_model_args, model_options


def register(sub):
    p = sub.add_parser(
        "calibrate", help="calibrate a robot from measured tips: geometry, actuator maps, base pose, marker",
        description="Least-squares calibration with exact parameter Jacobians. Prints the before/after "
                    "summary; --out DIR writes the fitted robot TOML, report.md and calibration.png "
                    "(DIR must be new, empty, or written by ccik calibrate before). Exit 1 if the fit fails.")
    add_robot_model_args(p, extra_models=("cosserat",),
                         model_help="forward model (default: allen); cosserat: the static rod with its own weight, "
                                    "fitting EI, weight, GJ/EI and gravity's direction (declared by the CSV's "
                                    "'# gravity_direction = x y z' line: not fitted)")
    p.add_argument("--measured", required=True, metavar="FILE",
                   help="measurements: CSV with a unit header (p1 [psi], ..., x [mm], y [mm], z [mm]) or .npz")
    p.add_argument("--parameters", default=None, metavar="LIST",
                   help="comma-separated names or groups (default: geometry,actuators,base_pose,marker_offset; "
                        "per-muscle maps: muscles, or muscle_gain, muscle_reference_pressure, muscle_coefficient, "
                        "or one muscle's, e.g. muscle_gain[4], in place of its section's)")
    p.add_argument("--loss", default="linear", choices=("linear", "huber", "soft_l1"), help="robust loss")
    p.add_argument("--loss-scale", type=float, default=None, metavar="M", help="robust loss scale [m]")
    p.add_argument("--folds", type=int, default=5, help="k of the k-fold cross-validation (0: skip)")
    p.add_argument("--max-iterations", type=int, default=100)
    frame = p.add_mutually_exclusive_group()
    frame.add_argument("--base-frame", choices=("auto", "identity"), default="auto",
                       help="auto: fitted base pose starts from a rigid alignment of the nominal tips (held at "
                            "the identity when base_pose is not in --parameters); identity: start from / hold "
                            "at the identity")
    frame.add_argument("--base-pose", default=None, metavar="FILE",
                       help="a 4×4 transform [m] (whitespace text) of the robot base in the measurement frame: "
                            "the starting guess, or held fixed when base_pose is not in --parameters")
    p.add_argument("--noise", type=float, default=None, metavar="X",
                   help="measurement noise per coordinate, in the robot file's length_unit: residuals above 10 "
                        "times it fail the fit (more than 5 %% of the arm's length is refused as a unit error)")
    p.add_argument("--resolution", type=float, default=None, metavar="X",
                   help="the tracker's resolution (quantisation step), in the robot file's length_unit: repeats "
                        "that scatter at or below it measure no noise (default: from the data's own rounding)")
    p.add_argument("--out", default=None, metavar="DIR", help="write the fitted robot, report.md and figure")
    p.add_argument("--force", action="store_true", help="write into DIR even if it holds other files")
    p.add_argument("--json", action="store_true", help="print every number as JSON")
    p.set_defaults(handler=run)


def run(args) -> int:
    from ..calibrate import calibrate, load_measurements
    from ..outputs import OutputFolder
    from ..robot_file import load_robot
    from .common import dump_json

    def progress(msg: str):
        print(f"[calibrate] {msg}", file=sys.stderr, flush=True)

    robot = load_robot(args.robot)
    data = load_measurements(args.measured)
    if args.out:
        # before the fit; nothing is written if it raises
        folder = OutputFolder(args.out, "ccik calibrate", force=args.force)
    base_pose = args.base_frame
    if args.base_pose is not None:
        import numpy as np

        try:
            base_pose = np.loadtxt(args.base_pose, ndmin=2)
        except (OSError, ValueError) as exc:
            raise ValueError(f"--base-pose {args.base_pose}: cannot read a 4×4 transform ({exc})") from None
    try:
        noise, resolution = (_length_option(robot, name, value) for name, value in
                             (("--noise", args.noise), ("--resolution", args.resolution)))
        result = calibrate(robot, data, model=args.model, parameters=args.parameters, loss=args.loss,
                           loss_scale=args.loss_scale, cv_folds=args.folds, max_iterations=args.max_iterations,
                           base_pose=base_pose, measurement_noise=noise, measurement_resolution=resolution,
                           progress=progress, **model_options(args))
    except ValueError as exc:
        if args.json:  # --json prints JSON for every failure; the one-line error follows on stderr
            print(dump_json({"ok": False, "status": getattr(exc, "status", "invalid_input"),
                             "message": " ".join(str(exc).split())}))
        raise
    for note in result.notes:  # warnings also on stderr, where a script's log sees them
        if note.startswith("warning:"):
            print(f"ccik: {note}", file=sys.stderr)
    files, kept = {}, None
    if args.out:
        folder.failed = not result.ok  # its report and figure do not replace a good fit's
        with folder as staged:
            kept = _write_outputs(staged, folder, result, robot, files, progress)
        good = [folder.path / n for n in ("calibration.png", "report.md") if folder.name_for(n) != n]
        if good:  # this failed run's figure and report went to *.failed.* beside them
            kept = ", ".join(str(p) for p in ([kept] if kept else []) + good + [folder.path / n for n in folder.kept])
    if args.json:

        print(dump_json({**result.to_dict(), "files": files}))
    else:
        print(result.summary(), end="")
        print(result.parameter_table(), end="")
    if not result.ok:
        print(f"ccik: error: calibration failed ({result.status}: {result.message})"
              + (f"; kept the earlier good fit {kept}" if kept else ""), file=sys.stderr)
        return 1
    return 0


def _length_option(robot, name: str, value: float | None) -> float | None:
    """A length option given in the robot file's length_unit, in metres; ValueError naming the
    option when it is not positive or implausibly large for the robot (a unit error)."""
    if value is None:
        return None
    from ..calibrate.fit import MAX_NOISE_FRACTION
    from ..units import LENGTH_UNITS

    unit = robot.length_unit
    if not (value > 0 and value != float("inf")):
        raise ValueError(f"{name} must be a positive length in the robot file's unit ({unit}), got {value!r}")
    metres = value * LENGTH_UNITS[unit]
    size = sum(s.rest_length for s in robot.sections)
    if metres > MAX_NOISE_FRACTION * size:
        hint = ", ".join(f"{value:g} {u} is {value * f / LENGTH_UNITS[unit]:g} {unit}"
                         for u, f in LENGTH_UNITS.items() if f < LENGTH_UNITS[unit])
        raise ValueError(f"{name} {value:g} is in the robot file's length unit ({unit}): {metres:.4g} m is more than "
                         f"{MAX_NOISE_FRACTION:.0%} of the arm's length ({size:.3g} m), not a measurement noise; "
                         f"give it in {unit}" + (f" ({hint})" if hint else ""))
    return metres


def _write_outputs(staged, folder, result, robot, files: dict, progress) -> Path | None:
    """The fitted robot (only of a successful fit), the figure and report.md, written in the
    staging folder `staged` of `folder` (moved into place together when the run ends). A failed
    fit leaves the earlier good fit's robot file of the folder in place: returns its path then."""
    from ..calibrate.report import report_markdown
    from ..outputs import atomic_write_text

    name = f"{robot.name}_calibrated.toml"
    kept = None
    if result.robot is not None and result.ok:
        result.save(staged / name)
        files["robot"] = str(folder.path / name)
    elif folder.owns(name):
        kept = folder.path / name
    figure, report = folder.name_for("calibration.png"), folder.name_for("report.md")
    try:
        result.plot(staged / figure)
        files["figure"] = str(folder.path / figure)
    except RuntimeError as exc:  # no matplotlib: the report says so
        progress(str(exc))
    command = "ccik " + " ".join(sys.argv[1:]) if sys.argv and sys.argv[0].endswith("ccik") else ""
    text = report_markdown(result, figure if "figure" in files else None,
                           name if "robot" in files else None, command)
    if kept is not None:  # said at the top, where the FAILED line is
        head, _, rest = text.partition("\n")
        text = (f"{head}\n\nThe earlier good fit `{name}` in this folder was kept; this run's failed fit did not "
                f"replace it.\n{rest}")
    atomic_write_text(staged / report, text)
    files["report"] = str(folder.path / report)
    progress(f"writing {', '.join(files.values())}" + (f"; kept the earlier good fit {kept}" if kept else ""))
    return kept
