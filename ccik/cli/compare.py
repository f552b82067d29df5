"""`ccik compare`: rerun the seed paper's comparison of the four forward models."""

from __future__ import annotations

import sys
from pathlib import Path


def register(sub):
    p = sub.add_parser(
        "compare", help="compare the four models: accuracy, Table III, stability near straight, cost",
        description="Rerun the seed paper's model comparison (Tables I-III) on a robot. Tables go to "
                    "stdout, progress to stderr. Needs mpmath; --out needs matplotlib.")
    p.add_argument("--robot", default=None,
                   help="bundled robot name or robot TOML (default: the one the configuration file names, octarm)")
    p.add_argument("--configs", default=None, metavar="FILE",
                   help="configuration file (default: problems/octarm_paper.toml, the seed's Tables I and II)")
    p.add_argument("--measured", default=None, metavar="FILE",
                   help="measured tip positions, CSV (configuration,x,y,z[,unit]) or TOML: adds Table III against them")
    p.add_argument("--out", default=None, metavar="DIR", help="write figures (PNG) and report.md to DIR")
    p.add_argument("--json", action="store_true", help="print every number as JSON instead of tables")
    p.add_argument("--orders", default=None, metavar="N-M",
                   help="Godage orders to study, e.g. 1-20 (default) or 2,4,8 or 0 to skip")
    p.add_argument("--godage-order", type=int, default=8, help="Godage order in the main comparison (default 8)")
    p.add_argument("--quick", action="store_true",
                   help="short form: fewer stability distances and timing calls, no order study")
    p.add_argument("--calibrate", nargs="?", const=True, default=None, metavar="DATA",
                   help="add Table III after calibrating each model (ccik.calibrate): leave-one-out over the "
                        "measured configurations, or fitted to the calibration samples in DATA")
    p.set_defaults(handler=run)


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
    if args.out:  # fail before the long computation if matplotlib is missing
        from ..compare import require

        require("matplotlib", "the figures of --out")
    result = run_comparison(args.robot, args.configs, measured=args.measured, godage_order=args.godage_order,
                            quick=args.quick, orders=orders, progress=progress)
    if args.out:
        from ..compare.figures import write_figures

        figures = write_figures(result, args.out, progress=progress)
        path = write_report(result, args.out, figures)
        progress(f"wrote {path} and {len(figures)} figures in {Path(args.out)}")
    calibrated = None
    if args.calibrate is not None:
        from ..calibrate.table3 import calibrated_table3

        calibrated = calibrated_table3(result, None if args.calibrate is True else load_measurements(args.calibrate),
                                       progress=progress)
    if args.json:
        print(dump_json({**result.to_dict(), **({"calibrated": calibrated.to_dict()} if calibrated else {})}))
    else:
        print(text_report(result), end="")
        if calibrated is not None:
            from ..compare.accuracy import table3_columns

            print(calibrated.text(table3_columns(result.configs)), end="")
    return 0
