"""`ccik batch-ik TARGETS.npz|csv --out FILE`: IK for every target of a file, on all cores or a Dask cluster.

TARGETS.npz: `positions` (N, 3) [m], or `poses` (N, 4, 4), or `positions` + `directions` (N, 3)
(pointing targets); optional `q0` ((n,) or (N, n), m) and `length_unit` (a string: m, cm, mm, in;
default m). TARGETS.csv: a header row with columns `x, y, z` (metres) or `x_mm, y_mm, z_mm`
(any unit of ccik.units), optionally `zx, zy, zz` for pointing targets.
Exit code: 0 when every target is solved, 3 when some are not (their rows say why), 1 on errors.
"""

from __future__ import annotations

import csv
import math
import os
import sys
from pathlib import Path

import numpy as np

from ..units import LENGTH_UNITS
from .common import add_robot_model_args, dask_client, dump_json, robot_and_model


def register(sub):
    p = sub.add_parser("batch-ik", help="IK for every target in a .npz/.csv file (all cores, or a Dask cluster)")
    p.add_argument("targets", metavar="TARGETS", help=".npz (positions / poses / positions + directions) or .csv")
    p.add_argument("--out", required=True, help="result file: .npz, or .parquet (needs pyarrow)")
    p.add_argument("--force", action="store_true", help="replace --out if it exists")
    add_robot_model_args(p)
    p.add_argument("--workers", type=int, default=None, help="threads on this machine (default: every core)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="Dask scheduler, e.g. tcp://host:8786 (needs ccik[distributed])")
    p.add_argument("--chunk-size", type=int, default=None, help="targets per task")
    p.add_argument("--solver", default="lm", choices=("lm", "ipopt"))
    p.add_argument("--restarts", type=int, default=5)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-iter", type=int, default=100)
    p.add_argument("--tol-position", type=float, default=1e-6, help="m")
    p.add_argument("--orientation-weight", type=float, default=None, help="m/rad (pose and pointing targets)")
    p.add_argument("--no-progress", action="store_true", help="no progress line on stderr")
    p.add_argument("--json", action="store_true", help="machine-readable summary")
    p.set_defaults(handler=run)


def _unit(name: str, unit) -> float:
    unit = str(unit)
    if unit not in LENGTH_UNITS:
        raise ValueError(f"{name}: unknown length unit {unit!r}; known: {', '.join(LENGTH_UNITS)}")
    return LENGTH_UNITS[unit]


def read_targets(path: Path):
    """(targets for ccik.batch.solve_ik, q0 or None) from a .npz or .csv file, in SI."""
    from ..batch import PointingTargets

    if not path.exists():
        raise ValueError(f"targets file {path} does not exist")
    suffix = path.suffix.lower()
    if suffix == ".npz":
        try:
            data = np.load(path, allow_pickle=False)
        except Exception as exc:
            raise ValueError(f"{path}: not a readable .npz file ({exc})") from None
        keys = set(data.files)
        try:
            unit = data["length_unit"] if "length_unit" in keys else None
        except ValueError:
            raise ValueError(f"{path}: 'length_unit' must be a string such as 'mm'") from None
        f = _unit(f"{path}: length_unit", unit) if unit is not None else 1.0
        q0 = _number_array(path, "q0", data) * f if "q0" in keys else None
        if "poses" in keys:
            T = _number_array(path, "poses", data)
            if T.ndim == 3 and T.shape[1:] == (4, 4):
                T[:, :3, 3] *= f
            return T, q0
        pos_key = "positions" if "positions" in keys else "targets" if "targets" in keys else None
        if pos_key is None:
            raise ValueError(f"{path}: needs an array 'positions' (N, 3) or 'poses' (N, 4, 4); has {sorted(keys)}")
        P = _number_array(path, pos_key, data)
        if P.ndim == 3 and P.shape[1:] == (4, 4):
            T = P.astype(float)
            T[:, :3, 3] *= f
            return T, q0
        if "directions" in keys:
            return PointingTargets(P * f, _number_array(path, "directions", data)), q0
        return P * f, q0
    if suffix == ".csv":
        # utf-8-sig: spreadsheet programs often start a CSV with a byte-order mark
        with open(path, newline="", encoding="utf-8-sig", errors="strict") as fh:
            try:
                rows = list(csv.reader(fh))
            except (csv.Error, UnicodeDecodeError) as exc:
                raise ValueError(f"{path}: not a readable CSV file ({exc})") from None
        if not rows:
            raise ValueError(f"{path}: empty file")
        header = [h.strip() for h in rows[0]]
        cols = {}
        factor = None
        for axis in "xyz":
            match = [i for i, h in enumerate(header) if h == axis or h.startswith(axis + "_")]
            if len(match) != 1:
                raise ValueError(f"{path}: the header needs one column '{axis}' (metres) or '{axis}_UNIT'; "
                                 f"got {header}")
            h = header[match[0]]
            fa = 1.0 if h == axis else _unit(f"{path}: column {h!r}", h.split("_", 1)[1])
            if factor is not None and fa != factor:
                raise ValueError(f"{path}: x, y and z must have the same unit")
            factor = fa
            cols[axis] = match[0]
        pointing = [header.index(c) for c in ("zx", "zy", "zz") if c in header]
        if pointing and len(pointing) != 3:
            raise ValueError(f"{path}: pointing targets need all of zx, zy, zz")
        # (file line, row): line numbers count the header as line 1
        body = [(line, r) for line, r in enumerate(rows[1:], start=2) if any(c.strip() for c in r)]
        P, Z = [], []
        for line, r in body:
            try:
                p = [float(r[cols[a]]) for a in "xyz"]
                z = [float(r[i]) for i in pointing]
            except (ValueError, IndexError) as exc:
                raise ValueError(f"{path}, line {line}: every row needs a number in each column ({exc})") from None
            if not all(math.isfinite(v) for v in p + z):
                raise ValueError(f"{path}, line {line}: targets must be finite, got {r}")
            P.append(p)
            Z.append(z)
        P = np.array(P, dtype=float).reshape(-1, 3) * factor
        Z = np.array(Z, dtype=float).reshape(-1, 3) if pointing else None
        return (PointingTargets(P, Z) if Z is not None else P), None
    raise ValueError(f"targets file {path}: use .npz or .csv")


def check_out_path(out: Path, force: bool) -> None:
    """Before any solving: --out must be a new file (or an existing file with --force) in an
    existing, writable folder, so that a long run never fails only when it saves."""
    if out.is_dir():
        raise ValueError(f"--out {out} is a directory; give a file name inside it")
    if out.exists() and not force:
        raise ValueError(f"--out {out} exists; not overwriting it (add --force)")
    parent = out.parent
    if not parent.is_dir():
        raise ValueError(f"--out {out}: the folder {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(f"--out {out}: the folder {parent} is not writable")
    if out.exists() and not os.access(out, os.W_OK):
        raise ValueError(f"--out {out}: the file is not writable")


def _number_array(path: Path, key: str, data) -> np.ndarray:
    """data[key] as a float array, or a ValueError naming the file and the array."""
    try:
        a = data[key]
    except ValueError as exc:  # object arrays need pickle, which is refused for safety
        raise ValueError(f"{path}: array '{key}' is not numeric (object arrays are not read: {exc})") from None
    if a.dtype.kind not in "fiu":
        raise ValueError(f"{path}: '{key}' must be numbers, got dtype {a.dtype}")
    return np.asarray(a, dtype=float)


def run(args) -> int:
    from .. import batch

    out = Path(args.out)
    if out.suffix.lower() not in (".npz", ".parquet"):
        raise ValueError(f"--out {out}: use a .npz or .parquet file name")
    check_out_path(out, args.force)
    if out.suffix.lower() == ".parquet":
        import importlib.util

        if importlib.util.find_spec("pyarrow") is None:
            raise ValueError(f"--out {out}: writing .parquet needs pyarrow (pip install pyarrow); use .npz")
    targets, q0 = read_targets(Path(args.targets))
    robot, model = robot_and_model(args)
    client = dask_client(args.scheduler)
    try:
        res = batch.solve_ik(model, targets, q0, workers=args.workers, client=client, chunk_size=args.chunk_size,
                             progress=not args.no_progress, solver=args.solver, restarts=args.restarts,
                             seed=args.seed, max_iter=args.max_iter, tol_position=args.tol_position,
                             orientation_weight=args.orientation_weight)
    finally:
        if client is not None:
            client.close()
    res.save(out, force=args.force)
    s = res.summary()
    s["out"] = str(out)
    if args.json:
        print(dump_json(s))
    else:
        print(f"robot {robot.name}, model {model.name}: {s['solved']}/{s['targets']} targets solved "
              f"({100 * (s['success_rate'] or 0):.3f} %) in {s['time_s']:.2f} s; statuses {s['status_counts']}")
        pe = s["position_error_m"]
        if pe["median"] is not None:
            print(f"position error median {pe['median']:.2e} m, p99 {pe['p99']:.2e} m, max {pe['max']:.2e} m")
        print(f"wrote {out}")
    if s["targets"] and s["solved"] < s["targets"]:
        print(f"ccik: {s['targets'] - s['solved']} target(s) not solved (see the status column)", file=sys.stderr)
        return 3
    return 0
