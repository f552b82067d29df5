"""`ccik batch-ik TARGETS.npz|csv --out FILE`: IK for every target of a file, on all cores or a Dask cluster.

TARGETS.npz: `positions` (N, 3) [m], or `poses` (N, 4, 4), or `positions` + `directions` (N, 3)
(pointing targets); optional `q0` ((n,) or (N, n), m) and `length_unit` (a string: m, cm, mm, in;
default m). TARGETS.csv: a header row with columns `x, y, z` (in the robot file's length unit) or
`x_mm, y_mm, z_mm` (any unit of ccik.units), then one target per line; optionally `zx, zy, zz`
for pointing targets, or a rotation for pose targets (the tip frame in the base frame): the nine
entries `r11, r12, r13, r21, ..., r33` of R row by row, or a rotation vector `rx, ry, rz` [rad]
(`rx_deg, ry_deg, rz_deg` in degrees), R = exp([r]×).
Exit code: 0 when every target is solved, 3 when some are not (their rows say why), 1 on errors
(also when chunks failed on the cluster: their reasons are printed, in --json and in the file).
The IK options default to those of ccik.solve_ik.
"""

from __future__ import annotations

import csv
import inspect
import math
import os
import sys
from pathlib import Path

import numpy as np

from ..units import ANGLE_UNITS, LENGTH_UNITS
from .common import add_robot_model_args, dask_client, dump_json, robot_and_model, whole_number


def _ik_defaults() -> dict:
    from ..ik.solve import solve_ik

    return {k: v.default for k, v in inspect.signature(solve_ik).parameters.items()
            if v.kind is inspect.Parameter.KEYWORD_ONLY}


def non_negative_int(flag: str):
    """argparse type: an integer >= 0, with an error message naming the flag."""
    return whole_number(flag, 0)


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
    d = _ik_defaults()  # the defaults of ccik.solve_ik (and so of ccik.batch.solve_ik)
    p.add_argument("--restarts", type=non_negative_int("--restarts"), default=d["restarts"],
                   help=f"further random starts per target (default {d['restarts']})")
    p.add_argument("--seed", type=non_negative_int("--seed"), default=d["seed"],
                   help=f"seed of the restart starts (default {d['seed']})")
    p.add_argument("--max-iter", type=int, default=d["max_iter"], help=f"LM iterations per start (default {d['max_iter']})")
    p.add_argument("--time-limit", type=float, default=d["time_limit"],
                   help=f"s per target, over all its starts (default {d['time_limit']:g})")
    p.add_argument("--tol-position", type=float, default=d["tol_position"], help=f"m (default {d['tol_position']:g})")
    p.add_argument("--tol-orientation", type=float, default=d["tol_orientation"],
                   help=f"rad, pose and pointing targets (default {d['tol_orientation']:g})")
    p.add_argument("--orientation-weight", type=float, default=None, help="m/rad (pose and pointing targets)")
    p.add_argument("--posture-weight", type=float, default=d["posture_weight"],
                   help=f"pull towards the rest lengths, >= 0 (default {d['posture_weight']:g})")
    p.add_argument("--no-progress", action="store_true", help="no progress line on stderr")
    p.add_argument("--json", action="store_true", help="machine-readable summary")
    p.set_defaults(handler=run)


def _unit(name: str, unit) -> float:
    unit = str(unit)
    if unit not in LENGTH_UNITS:
        raise ValueError(f"{name}: unknown length unit {unit!r}; known: {', '.join(LENGTH_UNITS)}")
    return LENGTH_UNITS[unit]


_MATRIX_COLUMNS = tuple(f"r{i}{j}" for i in (1, 2, 3) for j in (1, 2, 3))


def read_targets(path: Path, length_unit: str = "m"):
    """(targets for ccik.batch.solve_ik, q0 or None) from a .npz or .csv file, in SI; a CSV's bare
    x, y, z columns are in `length_unit` (the robot file's)."""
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
            # 'x' (metres) or 'x_UNIT' with a known unit; other columns (x_extra, notes) are not read
            match = [i for i, h in enumerate(header) if h == axis or (h.startswith(axis + "_")
                                                                        and h.split("_", 1)[1] in LENGTH_UNITS)]
            if not match:
                unknown = [h for h in header if h.startswith(axis + "_")]
                if unknown:
                    _unit(f"{path}: column {unknown[0]!r}", unknown[0].split("_", 1)[1])
                raise ValueError(f"{path}: the header needs a column '{axis}' (the robot file's unit, "
                                 f"{length_unit}) or '{axis}_UNIT' "
                                 f"(UNIT one of {', '.join(LENGTH_UNITS)}); got {header}")
            if len(match) > 1:
                raise ValueError(f"{path}: the header has {len(match)} columns for {axis} "
                                 f"({', '.join(header[i] for i in match)}); keep one")
            h = header[match[0]]
            fa = LENGTH_UNITS[length_unit] if h == axis else LENGTH_UNITS[h.split("_", 1)[1]]
            if factor is not None and fa != factor:
                raise ValueError(f"{path}: x, y and z must have the same unit")
            factor = fa
            cols[axis] = match[0]
        pointing = [header.index(c) for c in ("zx", "zy", "zz") if c in header]
        if pointing and len(pointing) != 3:
            raise ValueError(f"{path}: pointing targets need all of zx, zy, zz")
        rotation, angle = _rotation_columns(path, header)
        if rotation and pointing:
            raise ValueError(f"{path}: give a rotation (r11..r33 or rx, ry, rz) or a pointing direction "
                             f"(zx, zy, zz), not both")
        pointing = pointing or rotation
        # (file line, row): line numbers count the header as line 1
        body = [(line, r) for line, r in enumerate(rows[1:], start=2) if any(c.strip() for c in r)]
        if not body:
            raise ValueError(f"{path}: a header and no targets (no data rows)")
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
        if rotation:
            return _poses(path, P, np.array(Z, dtype=float).reshape(len(P), -1), angle, [ln for ln, _ in body]), None
        Z = np.array(Z, dtype=float).reshape(-1, 3) if pointing else None
        return (PointingTargets(P, Z) if Z is not None else P), None
    raise ValueError(f"targets file {path}: use .npz or .csv")


def _rotation_columns(path: Path, header: list) -> tuple[list, float | None]:
    """Column indices of a CSV's rotation (9 matrix entries, or a rotation vector) and the
    rotation vector's angle factor (None for a matrix); [] when there is none."""
    matrix = [c for c in _MATRIX_COLUMNS if c in header]
    vector = {}
    for unit in ("", *ANGLE_UNITS):
        names = [f"r{a}{'_' + unit if unit else ''}" for a in "xyz"]
        present = [c for c in names if c in header]
        if present:
            if len(present) != 3:
                raise ValueError(f"{path}: a rotation vector needs all of {', '.join(names)}; got {', '.join(present)}")
            vector[unit or "rad"] = names
    if matrix and vector or len(vector) > 1:
        raise ValueError(f"{path}: give the rotation one way (r11..r33, or rx, ry, rz in one unit)")
    if matrix:
        if len(matrix) != 9:
            missing = [c for c in _MATRIX_COLUMNS if c not in header]
            raise ValueError(f"{path}: a rotation matrix needs all nine columns r11..r33; missing {', '.join(missing)}")
        return [header.index(c) for c in _MATRIX_COLUMNS], None
    if vector:
        (unit, names), = vector.items()
        return [header.index(c) for c in names], ANGLE_UNITS[unit]
    return [], None


def _poses(path: Path, P: np.ndarray, R: np.ndarray, angle: float | None, lines: list) -> np.ndarray:
    """(N, 4, 4) poses from positions [m] and rotation columns (9 entries or a rotation vector),
    each rotation checked as solve_ik checks a pose (naming the file line)."""
    from ..control.reference import so3_exp
    from ..ik.targets import ROTATION_TOL

    T = np.tile(np.eye(4), (len(P), 1, 1))
    T[:, :3, 3] = P
    for k, r in enumerate(R):
        M = r.reshape(3, 3) if angle is None else so3_exp(r * angle)
        dev = float(np.abs(M.T @ M - np.eye(3)).max())
        if dev > ROTATION_TOL or np.linalg.det(M) <= 0:
            raise ValueError(f"{path}, line {lines[k]}: r11..r33 must be a rotation matrix (RᵀR = I within "
                             f"{ROTATION_TOL:g}, det R = +1); got max |RᵀR − I| = {dev:.3g}")
        T[k, :3, :3] = M
    return T


def check_out_path(out: Path, force: bool) -> None:
    """Before any solving: --out must be a new file (or an existing file with --force) in an
    existing, writable folder, so that a long run never fails only when it saves."""
    if out.is_dir():
        raise ValueError(f"--out {out} is a directory; give a file name inside it")
    if out.is_symlink() and not out.exists() and not force:
        raise ValueError(f"--out {out} is a symbolic link to nothing ({os.readlink(out)}); not replacing it "
                         "(remove it, or add --force)")
    if out.exists() and not force:
        raise ValueError(f"--out {out} exists; not overwriting it (add --force)")
    parent = out.parent
    if not parent.is_dir():
        raise ValueError(f"--out {out}: the folder {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(f"--out {out}: the folder {parent} is not writable")
    if out.exists() and not os.access(out, os.W_OK):
        raise ValueError(f"--out {out}: the file is not writable")
    # os.access says yes to root everywhere (and to /proc): create and remove a file to know
    import tempfile

    try:
        with tempfile.NamedTemporaryFile(dir=parent, prefix=".ccik-write-test-"):
            pass
    except OSError as exc:
        raise ValueError(f"--out {out}: cannot write into the folder {parent} ({exc.strerror or exc})") from None


def _number_array(path: Path, key: str, data) -> np.ndarray:
    """data[key] as a float array, or a ValueError naming the file and the array."""
    try:
        a = data[key]
    except ValueError as exc:  # object arrays need pickle, which is refused for safety
        raise ValueError(f"{path}: array '{key}' is not numeric (object arrays are not read: {exc})") from None
    if a.dtype.kind not in "fiu":
        raise ValueError(f"{path}: '{key}' must be numbers, got dtype {a.dtype}")
    return np.asarray(a, dtype=float)


def _check_options(args) -> None:
    """The IK options, refused with the flag's name before any work (the API names them without --)."""
    from ..batch.ik import MAX_RESTARTS
    from ..inputs import positive_number

    if args.restarts > MAX_RESTARTS:
        raise ValueError(f"--restarts must be at most {MAX_RESTARTS} (every start is drawn up front), "
                         f"got {args.restarts}")
    for flag, value, integer, zero in (("--max-iter", args.max_iter, True, False),
                                       ("--time-limit", args.time_limit, False, False),
                                       ("--tol-position", args.tol_position, False, False),
                                       ("--tol-orientation", args.tol_orientation, False, False),
                                       ("--posture-weight", args.posture_weight, False, True)):
        positive_number(flag, value, integer=integer, allow_zero=zero)


def run(args) -> int:
    from .. import batch

    out = Path(args.out)
    if not args.out.strip():
        raise ValueError("--out is empty: give a result file name (.npz or .parquet)")
    if out.suffix.lower() not in (".npz", ".parquet"):
        raise ValueError(f"--out {out}: use a .npz or .parquet file name")
    check_out_path(out, args.force)
    if out.suffix.lower() == ".parquet":
        import importlib.util

        if importlib.util.find_spec("pyarrow") is None:
            raise ValueError(f"--out {out}: writing .parquet needs pyarrow (pip install pyarrow); use .npz")
    _check_options(args)
    client = dask_client(args.scheduler)  # a wrong address fails now, not after reading the targets
    try:
        robot, model = robot_and_model(args)
        targets, q0 = read_targets(Path(args.targets), robot.length_unit)
        res = batch.solve_ik(model, targets, q0, workers=args.workers, client=client, chunk_size=args.chunk_size,
                             progress=not args.no_progress, solver=args.solver, restarts=args.restarts,
                             seed=args.seed, max_iter=args.max_iter, time_limit=args.time_limit,
                             tol_position=args.tol_position, tol_orientation=args.tol_orientation,
                             posture_weight=args.posture_weight, orientation_weight=args.orientation_weight)
    finally:
        if client is not None:
            client.close()
    res.save(out, force=args.force)
    s = res.summary()
    s["out"] = str(out)
    for reason in s["errors"]:  # one line per distinct reason of chunks that failed on the cluster
        print(f"ccik: chunk failed: {reason}", file=sys.stderr)
    if args.json:
        print(dump_json(s))
    else:
        print(f"robot {robot.name}, model {model.name}: {s['solved']}/{s['targets']} targets solved "
              f"({100 * (s['success_rate'] or 0):.3f} %) in {s['time_s']:.2f} s; statuses {s['status_counts']}")
        pe = s["position_error_m"]
        if pe["median"] is not None:
            print(f"position error median {pe['median']:.2e} m, p99 {pe['p99']:.2e} m, max {pe['max']:.2e} m")
        print(f"wrote {out}")
    if s["failed_chunks"]:
        print(f"ccik: {s['failed_chunks']} chunk(s) failed ({s['status_counts'].get('chunk_failed', 0)} target(s) "
              "not solved for that reason); the result has their rows with status chunk_failed", file=sys.stderr)
        return 1
    if s["targets"] and s["solved"] < s["targets"]:
        print(f"ccik: {s['targets'] - s['solved']} target(s) not solved (see the status column)", file=sys.stderr)
        return 3
    return 0
