"""`ccik demo`: the main job (README's run command)."""

from __future__ import annotations

from .common import dump_json


def register(sub):
    p = sub.add_parser("demo", help="the whole toolkit on one robot in under a minute: comparison, IK, tracking, C")
    p.add_argument("--robot", default="octarm", help="bundled robot name or robot TOML (default: octarm)")
    p.add_argument("--out", default="out/demo", help="output folder for report.md and figures (default: out/demo)")
    p.add_argument("--json", action="store_true", help="print every number as JSON instead of the summary")
    p.set_defaults(handler=run)


def run(args) -> int:
    from ..demo import run_demo, summary_lines

    result = run_demo(args.robot, args.out)
    if args.json:
        print(dump_json({"robot": result.robot, "compare": result.compare, "ik": result.ik,
                         "tracking": result.tracking, "codegen": result.codegen, "report": str(result.report),
                         "runtime_s": result.runtime_s}))
    else:
        print("\n".join(summary_lines(result)))
    return 0
