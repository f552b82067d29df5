"""`ccik workspace`: the reachable tip workspace, its volume and its convergence in the sample count."""

from __future__ import annotations

import json
import math

from .batch_ik import non_negative_int
from ..outputs import OutputFolder, atomic_write_text
from .common import add_robot_model_args, dask_client, dump_json, robot_and_model
from .view import add_view_args

FILES = ("workspace.json", "workspace.png")


def _count(text: str) -> int:
    from ..batch.workspace import MAX_SAMPLES

    try:
        v = float(text)
    except ValueError:
        raise ValueError(f"--samples must be a number such as 100000 or 1e6, got {text!r}") from None
    if not (math.isfinite(v) and v >= 1 and v == int(v)):
        raise ValueError(f"--samples must be a positive whole number, got {text!r}")
    if v > MAX_SAMPLES:
        raise ValueError(f"--samples must be at most {MAX_SAMPLES:.0e} (about 130 bytes each in memory), got {text}")
    return int(v)


def register(sub):
    p = sub.add_parser("workspace", help="reachable workspace: samples within every limit, voxel volume, figure")
    add_robot_model_args(p)
    p.add_argument("--samples", default="100000", help="number of samples, e.g. 1e6 (default 1e5)")
    p.add_argument("--method", default="explore", choices=("explore", "sobol", "uniform"))
    p.add_argument("--resolution", type=float, default=None,
                   help="voxel edge [m], within reach/2^19..reach/4 (default: total rest length / 10)")
    p.add_argument("--seed", type=non_negative_int("--seed"), default=0)
    p.add_argument("--workers", type=int, default=None, help="threads (default: every core)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS", help="Dask scheduler (needs ccik[distributed])")
    p.add_argument("--out", default=None, metavar="DIR", help="write workspace.json and workspace.png here")
    p.add_argument("--force", action="store_true", help="write into DIR even if it holds other files")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--json", action="store_true", help="machine-readable summary")
    p.add_argument("--view", action="store_true", help="show the reachable tips in a browser view (needs ccik[view])")
    add_view_args(p)
    p.set_defaults(handler=run)


def run(args) -> int:
    from ..batch import workspace

    from ..batch.workspace import check_resolution

    n = _count(args.samples)
    if args.view and args.json:
        raise ValueError("--view and --json cannot be combined (the view waits for a browser tab; --json is for scripts)")
    folder = None
    if args.out is not None:
        from ..compare import require

        require("matplotlib", "the figure of --out", "ccik workspace")  # before the run, not after
        folder = OutputFolder(args.out, "ccik workspace", force=args.force, names=FILES)
    robot, model = robot_and_model(args)
    if args.resolution is not None:
        check_resolution(robot, args.resolution, name="--resolution")
    client = dask_client(args.scheduler)
    try:
        ws = workspace(model, n, seed=args.seed, method=args.method, resolution=args.resolution,
                       workers=args.workers, client=client, progress=not args.no_progress and not args.json)
    finally:
        if client is not None:
            client.close()
    s = ws.summary()
    out = None
    if folder is not None:
        with folder as staged:
            atomic_write_text(staged / "workspace.json", json.dumps(json.loads(dump_json(s)), indent=2))
            ws.plot(staged / "workspace.png")
        out = folder.path
        s["out"] = str(out)
    if args.json:
        print(dump_json(s))
        return 0
    print(f"robot {robot.name}, model {model.name}: {n} samples ({ws.method}) in {ws.time_s:.2f} s")
    print(f"reachable volume {ws.volume:.4g} m^3 ({ws.voxels} voxel centres of {ws.resolution * 1e3:.3g} mm "
          f"reached by IK, of {ws.centres_tried} tried)")
    print("convergence (samples as seeds): " + ", ".join(f"{m} samples {v:.4g} m^3" for m, v in ws.convergence)
          + (f"; change over the last tenfold {100 * ws.relative_change:.2f} %"
             if ws.relative_change is not None else ""))
    print(f"voxels holding a sample: {ws.sampled_volume:.4g} m^3 ({ws.sampled_voxels}; grows with the samples: "
          + ", ".join(f"{v:.4g}" for _, v in ws.sampled_convergence) + ")")
    b = ws.bounds
    print("tip bounds [m]: " + ", ".join(f"{a} {b[i, 0]:.3f}..{b[i, 1]:.3f}" for i, a in enumerate("xyz")))
    if out is not None:
        print(f"wrote {out / 'workspace.json'}, {out / 'workspace.png'}")
    if args.view:
        from .view import show_points

        show_points(model, ws.points, "workspace", args=args)
    return 0
