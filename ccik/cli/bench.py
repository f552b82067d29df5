"""`ccik bench [fk|ik|control|codegen|batch|all]`: every benchmark through one entry point."""

from __future__ import annotations

import importlib
import importlib.util
import json
import os
from pathlib import Path

from ..bench import BENCHMARKS
from ..outputs import atomic_write_text
from .common import to_jsonable


def register(sub):
    p = sub.add_parser("bench", help="benchmarks: medians, percentiles and ratios against in-run baselines")
    p.add_argument("name", nargs="?", default="all", choices=BENCHMARKS + ("all",))
    p.add_argument("--robot", default=None, help="robot (default: each benchmark's own)")
    p.add_argument("--quick", action="store_true", help="fewer samples (smoke test)")
    p.add_argument("--json", dest="json_file", default=None, metavar="FILE", help="write every number to FILE")
    p.add_argument("--force", action="store_true", help="replace the --json FILE if it exists")
    p.add_argument("--set", dest="set_name", default=None, help="ik: problem set name")
    p.add_argument("--n", type=int, default=None, help="ik, batch: number of targets")
    p.set_defaults(handler=run)


def check_json_path(path: Path, force: bool) -> None:
    """Before any benchmark runs: FILE must be new (or replaced with --force) in an existing folder."""
    if str(path).strip() == "":
        raise ValueError("--json is empty: give a file name")
    if path.is_dir():
        raise ValueError(f"--json {path} is a folder; give a file name")
    if (path.exists() or path.is_symlink()) and not force:
        raise ValueError(f"--json {path} exists; not overwriting it (add --force)")
    if not path.parent.is_dir():
        raise ValueError(f"--json {path}: the folder {path.parent} does not exist")
    if not os.access(path.parent, os.W_OK | os.X_OK):
        raise ValueError(f"--json {path}: the folder {path.parent} is not writable")


def run(args) -> int:
    if args.json_file is not None:
        check_json_path(Path(args.json_file), args.force)
    names = BENCHMARKS if args.name == "all" else (args.name,)
    results = {}
    for name in names:
        if importlib.util.find_spec(f"ccik.bench.{name}") is None:
            print(f"== bench {name}: not available in this version")
            continue
        print(f"== bench {name}")
        results[name] = importlib.import_module(f"ccik.bench.{name}").run(args)
        print()
    if args.json_file:
        atomic_write_text(args.json_file, json.dumps(to_jsonable(results), indent=2), overwrite=args.force)
        print(f"wrote {args.json_file}")
    return 0
