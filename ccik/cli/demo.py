"""`ccik demo`: the main job (README's run command)."""

from __future__ import annotations

from .common import add_robot_model_args, check_out_folder, dump_json, model_options


def register(sub):
    p = sub.add_parser("demo", help="the whole toolkit on one robot in under a minute: comparison, IK, tracking, C")
    add_robot_model_args(p, model_help="the controller's model in the tracking and C steps (default: allen; "
                                       "the comparison and IK steps use all four)")
    p.add_argument("--out", default="out/demo", help="output folder for report.md and figures (default: out/demo)")
    p.add_argument("--force", action="store_true", help="write into the folder even if it holds other files")
    p.add_argument("--json", action="store_true", help="print every number as JSON instead of the summary")
    p.set_defaults(handler=run)


def run(args) -> int:
    from ..demo import run_demo, summary_lines

    check_out_folder(args.out)
    result = run_demo(args.robot, args.out, model=args.model, model_options=model_options(args), force=args.force)
    if args.json:
        print(dump_json({"robot": result.robot, "model": result.model, "model_options": result.model_options,
                         "compare": result.compare, "ik": result.ik,
                         "tracking": result.tracking, "codegen": result.codegen, "report": str(result.report),
                         "runtime_s": result.runtime_s}))
    else:
        print("\n".join(summary_lines(result)))
    return 0
