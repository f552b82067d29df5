"""`ccik codegen`: write self-contained C99 (FK, Jacobian, IK, controller step) for one robot."""

from __future__ import annotations

import shlex
import shutil
import subprocess

from .common import add_robot_model_args, check_out_folder, robot_and_model


def register(sub):
    p = sub.add_parser("codegen", help="generate embedded C99 (FK, Jacobian, IK, controller) for a robot")
    add_robot_model_args(p)
    p.add_argument("--out", required=True, metavar="DIR",
                   help="output folder: missing, empty, or one ccik generated before (created if missing)")
    p.add_argument("--what", default="fk,jacobian", help="comma list of fk, jacobian, ik, controller (default: fk,jacobian)")
    p.add_argument("--float", action="store_true", help="single precision by default (CCIK_REAL=float)")
    p.add_argument("--prefix", default="ccik", metavar="NAME",
                   help="C identifier every exported function, type, macro and file carries (NAME_fk, NAME_real, "
                        "NAME_NQ upper-cased, NAME.h), so several folders link into one program (default: ccik)")
    p.add_argument("--build", action="store_true", help="also run the folder's Makefile and its example")
    p.add_argument("--force", action="store_true",
                   help="write even into a folder holding files ccik did not write (overwrites those that collide)")
    p.set_defaults(handler=run)


def run(args) -> int:
    from ..codegen import generate

    if not args.out.strip():
        raise ValueError("--out must name a folder, got an empty string (use --out . for the current folder)")
    check_out_folder(args.out)
    if args.build and shutil.which("make") is None:
        raise ValueError("--build needs `make` on PATH, and none was found; nothing was written "
                         "(generate without --build, then build with any C99 compiler)")
    from ..codegen.conventions import check_prefix

    check_prefix(args.prefix, "--prefix")  # before the (slow) model build
    robot, model = robot_and_model(args)  # (warnings: one line each, ccik.cli.main)
    gen = generate(model, args.out, what=args.what, precision="float" if args.float else "double", force=args.force,
                   prefix=args.prefix)
    print(f"wrote {gen.out_dir}: {', '.join(sorted(gen.files))}")
    if gen.removed:
        print(f"removed its stale files and build products: {', '.join(sorted(gen.removed))}")
    print(f"parts: {', '.join(gen.what)}; precision: {gen.precision}; {gen.n_actuators} actuators")
    if args.build:
        for target in ("all", "run"):
            try:
                proc = subprocess.run(["make", "-C", str(gen.out_dir), target], capture_output=True, text=True)
            except OSError as exc:
                raise RuntimeError(f"could not run make in {gen.out_dir}: {exc.strerror or exc}") from None
            print(proc.stdout, end="")
            if proc.returncode != 0:
                raise RuntimeError(f"make {target} failed in {gen.out_dir}: {proc.stderr.strip()[-500:]}")
    else:
        print(f"build and run the example: make -C {shlex.quote(str(gen.out_dir))} run")
    return 0
