"""`ccik compare`: rerun the seed paper's comparison of the four forward models."""

from __future__ import annotations

import math
import sys

from ..models.godage import DEFAULT_ORDER as GODAGE_DEFAULT_ORDER


def register(sub):
    p = sub.add_parser(
        "compare", help="compare the four models: accuracy, Table III, stability near straight, cost",
        description="Rerun the seed paper's model comparison (Tables I-III) on a robot, and say where it and "
                    "the paper differ. Tables go to stdout, progress to stderr. Needs mpmath; --out needs matplotlib.",
        allow_abbrev=False)  # so that --order is never read as --orders
    p.add_argument("--robot", default=None,
                   help="bundled robot name or robot TOML (default: the one the configuration file names, octarm)")
    p.add_argument("--model", default=None, metavar="NAMES",
                   help="models to compare, comma-separated (default: all four: jones,godage,allen,walker_frazelle)")
    p.add_argument("--configs", default=None, metavar="FILE",
                   help="configuration file, pressures or actuator lengths per configuration (default: "
                        "problems/octarm_paper.toml, the seed's Tables I and II; for a robot those do not fit, "
                        "its rest and 10 random in-limit configurations)")
    p.add_argument("--measured", default=None, metavar="FILE",
                   help="measured tip positions, CSV (configuration,x,y,z[,unit]) or TOML: adds Table III against them")
    p.add_argument("--out", default=None, metavar="DIR", help="write figures (PNG) and report.md to DIR")
    p.add_argument("--force", action="store_true", help="write into DIR even if it holds other files")
    p.add_argument("--json", action="store_true", help="print every number as JSON instead of tables")
    p.add_argument("--orders", default=None, metavar="N-M",
                   help="Godage orders to study, e.g. 1-20 (default) or 2,4,8 or 0 to skip")
    p.add_argument("--order", "--godage-order", dest="godage_order", type=int, default=None,
                   help=f"Godage order N of the compared model (default {GODAGE_DEFAULT_ORDER}, the smallest within "
                        "1 mm of the exact arc on the octarm workspace corners)")
    p.add_argument("--span", default=None,
                   help="Walker-Frazelle span of the compared model: 'paper' (the seed's printed eq. 15, 1 rad) or "
                        "a number [rad] (default pi/3); the report shows both spans either way")
    p.add_argument("--jones-arc", default="auto", choices=("auto", "mean", "sin", "arcsin"),
                   help="Jones arc length of the compared model: auto (n-disk arcsin where the robot has disks, "
                        "default), mean, or the seed's printed eq. 2 (sin); sin and arcsin need a robot with "
                        "spacer disks (refused otherwise)")
    p.add_argument("--jones-disks", default="3,10", metavar="N,M",
                   help="disk counts for the study of Jones's printed n-disk arc length (default 3,10; 0 to skip)")
    p.add_argument("--quick", action="store_true",
                   help="short form: fewer stability distances and timing rounds, no order study")
    p.add_argument("--calibrate", nargs="?", const=True, default=None, metavar="DATA",
                   help="add Table III after calibrating each model (ccik.calibrate): leave-one-out over the "
                        "measured configurations, or fitted to the calibration samples in DATA")
    p.set_defaults(handler=run)


def parse_span(text: str | None):
    """'paper', 'pi/3' or a number [rad] → the walker_frazelle span option; None → default."""
    if text is None or text.strip() == "pi/3":
        return "pi/3"
    if text.strip() == "paper":
        return "paper"
    try:
        value = float(text)
    except ValueError:
        raise ValueError(f"--span: expected 'paper', 'pi/3' or a number in (0, pi) rad, got {text!r}") from None
    if not 0 < value < math.pi:
        raise ValueError(f"--span: must be in (0, pi) rad, got {text!r}")
    return value


def parse_counts(text: str) -> tuple[int, ...]:
    """'3,10' → (3, 10); '0' or '' → ()."""
    if text.strip() in ("0", ""):
        return ()
    try:
        counts = tuple(int(v) for v in text.split(","))
    except ValueError:
        raise ValueError(f"--jones-disks: cannot read {text!r}; use e.g. 3,10 or 0") from None
    if any(n < 1 for n in counts):
        raise ValueError(f"--jones-disks: disk counts must be positive, got {text!r}")
    return counts


def parse_orders(text: str | None):
    """'1-20', '2,4,8', '1-10,12,16' or '0' (skip) → tuple of ints; None → default."""
    if text is None:
        return None
    if text.strip() in ("0", "none", ""):
        return ()
    orders = []
    for part in text.split(","):
        part = part.strip()
        try:
            if "-" in part:
                lo, hi = (int(v) for v in part.split("-", 1))
                if lo > hi:
                    raise ValueError
                orders.extend(range(lo, hi + 1))
            else:
                orders.append(int(part))
        except ValueError:
            raise ValueError(f"--orders: cannot read {part!r}; use e.g. 1-20 or 2,4,8") from None
    return tuple(sorted(set(orders)))


def run(args) -> int:
    from ..compare import run_comparison
    from ..compare.report import text_report, write_report
    from .common import dump_json
    from ..calibrate import load_measurements

    def progress(msg: str):
        print(f"[compare] {msg}", file=sys.stderr, flush=True)

    orders = parse_orders(args.orders)
    # Everything that can be refused is refused before the long computation.
    folder = None
    if args.out:
        from ..compare import require
        from ..outputs import OutputFolder

        require("matplotlib", "the figures of --out")
        folder = OutputFolder(args.out, "ccik compare", force=args.force)
    from ..compare import resolve_inputs

    robot, configs = resolve_inputs(args.robot, args.configs)
    calibration_data = None
    if args.calibrate is not None:
        if args.measured is None and not configs.measured():
            raise ValueError("--calibrate needs measured tips (--measured FILE or measured_tip in the configurations)")
        if any(c.pressures is None for c in configs.configurations):
            raise ValueError("--calibrate: the configurations are given as actuator lengths (or sampled), but the "
                             "calibration fits pressure-to-length maps and needs each configuration's pressures")
        if args.calibrate is not True:
            calibration_data = load_measurements(args.calibrate)
    result = run_comparison(robot, configs, measured=args.measured, godage_order=args.godage_order,
                            models=args.model, span=parse_span(args.span), jones_arc_length=args.jones_arc,
                            jones_disks=parse_counts(args.jones_disks), quick=args.quick, orders=orders,
                            progress=progress)
    if args.calibrate is not None:  # before the report, which shows every fold
        from ..compare.calibrated import calibrated_comparison

        result.calibrated = calibrated_comparison(result, calibration_data, progress=progress)
    if folder is not None:
        from ..compare.figures import write_figures

        with folder as staged:  # (moved into --out together at the end)
            figures = write_figures(result, staged, progress=progress)
            path = folder.final(write_report(result, staged, figures))
        progress(f"wrote {path} and {len(figures)} figures in {folder.path}")
    calibrated = None
    if args.calibrate is not None:
        calibrated = result.calibrated  # computed above, so that the report lists every fold
    for warning in (result.measured.warnings if result.measured is not None else ()):
        print(f"ccik: {warning}", file=sys.stderr)  # again after the tables, where it is seen
    for model, folds in (calibrated.folds.items() if calibrated is not None else ()):
        failed = [", ".join(f.held_out) for f in folds if not f.ok]
        if failed:  # seen on stderr too; the tables give each fold's status and RMS
            print(f"ccik: warning: {len(failed)} of {len(folds)} calibration folds of {model} failed "
                  f"({'; '.join(failed)} held out)", file=sys.stderr)
    if args.json:
        print(dump_json(result.to_dict()))
    else:
        print(text_report(result), end="")
    if calibrated is not None and calibrated.all_failed:  # no calibrated result for a model: a failed run
        names = ", ".join(f"{m} ({len(calibrated.folds[m])} of {len(calibrated.folds[m])}: "
                          f"{'; '.join(sorted({f.status for f in calibrated.folds[m]}))})" for m in calibrated.all_failed)
        print(f"ccik: error: every calibration fold failed for {names}; see the fold list", file=sys.stderr)
        return 1
    return 0
