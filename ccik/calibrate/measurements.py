"""`Measurements`: commanded actuator inputs with the measured tips, and their file formats.

CSV: one row per sample, a header row naming the columns with their units in brackets, as the
robot files declare units:

    # comment lines start with '#'
    p1 [psi], p2 [psi], ..., p9 [psi], x [mm], y [mm], z [mm]

or, as in robot files, declared once in comment lines (``# length_unit = "mm"``,
``# pressure_unit = "psi"``) above a header of bare names. A column without a unit either way is
an error. A comment line ``# gravity_direction = 0 0 -1`` declares the direction of gravity in
the measurement frame (exactly three finite numbers, separated by spaces or commas, optionally in
brackets, nothing after them, a unit vector to 1e-6; the rod model then does not fit it). Any
line that starts with ``gravity_direction`` (after ``#``) is such a declaration: in another form
it is refused with an error naming the line.
Input columns are ``p1..pn`` (pressures) or ``l1..ln`` (actuator lengths), section by section;
the measured marker position is ``x, y, z``. Units: the length and pressure units of robot files
(m, cm, mm, in; Pa, kPa, MPa, bar, psi). NumPy ``.npz``: arrays ``pressures`` [Pa] or ``lengths``
[m], and ``tip_positions`` [m] (N, 3) or ``tip_poses`` (N, 4, 4), in SI, and optionally ``gravity_direction`` (3,).
"""

from __future__ import annotations

import csv
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..inputs import real_array
from ..robot import Robot
from ..units import LENGTH_UNITS, PRESSURE_UNITS

_HEADER = re.compile(r"^\s*([A-Za-z_]+?)_?(\d*)\s*(?:[\[(]\s*([^\])]*?)\s*[\])])?\s*$")
_DECLARED = re.compile(r"^\s*#?\s*(length_unit|pressure_unit)\s*[=:]\s*[\"']?([A-Za-z]+)[\"']?\s*$")
# exactly three numbers after '=' (bracketed or not): other text mentioning gravity is a comment
_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_GRAVITY = re.compile(rf"^\s*#\s*gravity_direction\s*=\s*\[?\s*({_NUM})\s*[,\s]\s*({_NUM})\s*[,\s]\s*({_NUM})\s*\]?\s*$")
# a line that starts with gravity_direction (after '#') is a declaration: parsed, or refused
_GRAVITY_LINE = re.compile(r"^\s*#?\s*gravity_direction\b", re.IGNORECASE)
GRAVITY_UNIT_TOLERANCE = 1e-6  # the declared direction's norm must be 1 to this (printed digits)


@dataclass(frozen=True)
class Measurements:
    """Commanded inputs and measured tips, SI, in the measurement system's frame.

    pressures: (N, n) [Pa] or lengths: (N, n) [m] (exactly one); tip_positions: (N, 3) [m] or
    tip_poses: (N, 4, 4), the marker frame (taken parallel to the tip frame): its translation is the
    measured marker position and its rotation enters the fit too. gravity_direction: the direction
    of gravity in the measurement frame (3 numbers, normalised here), when the measurement system
    knows it (a levelled tracker); None: unknown, and the rod model fits it.
    """

    pressures: np.ndarray | None = None
    lengths: np.ndarray | None = None
    tip_positions: np.ndarray | None = None
    tip_poses: np.ndarray | None = None
    source: str = "<code>"
    gravity_direction: tuple | None = None

    def __post_init__(self):
        if self.gravity_direction is not None:
            object.__setattr__(self, "gravity_direction", _direction(self.gravity_direction))
        if (self.pressures is None) == (self.lengths is None):
            raise ValueError("Measurements: give exactly one of pressures (N, n) [Pa] or lengths (N, n) [m]")
        if (self.tip_positions is None) == (self.tip_poses is None):
            raise ValueError("Measurements: give exactly one of tip_positions (N, 3) or tip_poses (N, 4, 4)")
        name = "pressures" if self.pressures is not None else "lengths"
        inputs = _array(name, self.pressures if self.pressures is not None else self.lengths, 2)
        if self.tip_poses is not None:
            poses = _array("tip_poses", self.tip_poses, 3)
            if poses.shape[1:] != (4, 4):
                raise ValueError(f"Measurements: tip_poses must have shape (N, 4, 4), got {poses.shape}")
            bottom = np.flatnonzero(np.abs(poses[:, 3, :] - [0.0, 0.0, 0.0, 1.0]).max(axis=1) > 1e-9)
            if bottom.size:
                raise ValueError(f"Measurements: tip_poses[{bottom[0]}] has bottom row {poses[bottom[0], 3].tolist()}, "
                                 f"not [0, 0, 0, 1] ({bottom.size} samples)")
            R = poses[:, :3, :3]
            err = np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)).max(axis=(1, 2))
            bad = np.flatnonzero((err > 1e-6) | (np.linalg.det(R) <= 0))
            if bad.size:
                raise ValueError(f"Measurements: tip_poses[{bad[0]}] has a rotation block that is not a rotation "
                                 f"({bad.size} samples)")
            object.__setattr__(self, "tip_poses", poses)
            tips = poses[:, :3, 3]
        else:
            tips = _array("tip_positions", self.tip_positions, 2)
            if tips.shape[1] != 3:
                raise ValueError(f"Measurements: tip_positions must have shape (N, 3), got {tips.shape}")
        if inputs.shape[0] != tips.shape[0]:
            raise ValueError(
                f"Measurements: {name} has {inputs.shape[0]} samples but the measured tips have {tips.shape[0]}"
            )
        object.__setattr__(self, name, inputs)
        object.__setattr__(self, "tip_positions", np.ascontiguousarray(tips))

    @property
    def input_kind(self) -> str:
        """"pressures" or "lengths"."""
        return "pressures" if self.pressures is not None else "lengths"

    @property
    def inputs(self) -> np.ndarray:
        """(N, n) pressures [Pa] or lengths [m]."""
        return self.pressures if self.pressures is not None else self.lengths

    def __len__(self):
        return self.inputs.shape[0]

    def rest_lengths_from_sums(self, robot: Robot, free_sections=()) -> dict[int, float]:
        """{section: L0 [m]} that length data determine for the inextensible sections whose
        rest_length is free (in `free_sections`), after checking every inextensible section's
        sums l1 + l2 + l3.

        An inextensible section's three lengths always sum to 3·L0, so its rows must agree to
        ccik.model.SUM_TOL (1e-9 m, the tolerance of the models' own FK check): with L0 free they
        must share one sum (which then is 3·L0, not a fitted value), otherwise they must meet the
        nominal 3·L0. Anything else is a ValueError naming the section and rows, so that the
        fitted robot can evaluate its own training data. Pressure data: {} (nothing to check).
        """
        from ..model import SUM_TOL

        if self.input_kind != "lengths":
            return {}
        found = {}
        free = set(int(i) for i in free_sections)
        for i, s in enumerate(robot.sections):
            # A section of another layout (m ≠ 3, angles, radii, routing) has its arc length
            # s = X·q through the fitted radii, not a fixed sum: its rest length is fitted.
            if s.extensible or not s.standard_layout:
                continue
            sums = self.lengths[:, 3 * i:3 * i + 3].sum(axis=1)
            if i in free:
                target = float(np.median(sums))  # a few rows off do not move it
                bad = np.flatnonzero(np.abs(sums - target) > SUM_TOL)
                if bad.size:
                    raise ValueError(
                        f"Measurements: section {i} of robot '{robot.name}' is inextensible, so l1 + l2 + l3 = 3·L0 "
                        f"on every row, but the rows' sums range from {sums.min():.9g} to {sums.max():.9g} m "
                        f"(rows {_rows(bad)} are more than {SUM_TOL:g} m from their median {target:.9g} m): "
                        "check the lengths, or project each row onto one sum")
                found[i] = float(np.mean(sums)) / 3.0
            else:
                target = 3.0 * s.rest_length
                bad = np.flatnonzero(np.abs(sums - target) > SUM_TOL)
                if bad.size:
                    worst = bad[np.argmax(np.abs(sums[bad] - target))]
                    raise ValueError(
                        f"Measurements: section {i} of robot '{robot.name}' is inextensible (l1 + l2 + l3 = 3·L0 = "
                        f"{target:.9g} m), but rows {_rows(bad)} are off by more than {SUM_TOL:g} m (row {worst}: "
                        f"{sums[worst] - target:+.3g} m); fit rest_length[{i}] (the sums then give L0) if the lengths "
                        "are right, or correct them")
        return found

    def subset(self, rows) -> "Measurements":
        rows = np.asarray(rows)
        kw = {self.input_kind: self.inputs[rows]}
        if self.tip_poses is not None:
            kw["tip_poses"] = self.tip_poses[rows]
        else:
            kw["tip_positions"] = self.tip_positions[rows]
        return Measurements(**kw, source=self.source, gravity_direction=self.gravity_direction)

    def check_for(self, robot: Robot) -> None:
        """ValueError if the inputs do not fit `robot` (column count, sign, actuator models)."""
        n = robot.n_actuators
        if self.inputs.shape[1] != n:
            raise ValueError(
                f"Measurements: {self.input_kind} has {self.inputs.shape[1]} columns but robot "
                f"'{robot.name}' has {n} actuators"
            )
        if self.input_kind == "pressures":
            missing = [i for i, s in enumerate(robot.sections) if s.actuators is None]
            if missing:
                raise ValueError(f"Measurements: pressures given, but sections {missing} of robot "
                                 f"'{robot.name}' have no pressure actuator model; give lengths")
            lim = robot.pressure_limits
            slack = 1e-9 * (lim[:, 1] - lim[:, 0])
            bad = np.argwhere((self.pressures < lim[:, 0] - slack) | (self.pressures > lim[:, 1] + slack))
            if bad.size:
                r, c = bad[0]
                f = PRESSURE_UNITS.get(robot.pressure_unit, 1.0)
                raise ValueError(
                    f"Measurements: pressures[{r}, {c}] = {self.pressures[r, c] / f:g} {robot.pressure_unit} is outside "
                    f"robot '{robot.name}''s limits [{lim[c, 0] / f:g}, {lim[c, 1] / f:g}] {robot.pressure_unit} "
                    f"({len(np.unique(bad[:, 0]))} samples): check the file's pressure unit")
        elif np.any(self.lengths <= 0):
            r, c = np.argwhere(self.lengths <= 0)[0]
            raise ValueError(f"Measurements: lengths[{r}, {c}] = {self.lengths[r, c]} m is not positive")


def _rows(rows, limit: int = 8) -> str:
    """'3, 7, 12 (of 40 rows)' style list of row indices."""
    head = ", ".join(str(int(r)) for r in rows[:limit])
    return head + (f", ... ({len(rows)} rows)" if len(rows) > limit else "")


def _array(name, value, ndim) -> np.ndarray:
    a = np.array(real_array(value, f"Measurements: {name}"), dtype=float)  # a copy: the caller's array may change
    if a.ndim != ndim:
        raise ValueError(f"Measurements: {name} must be {ndim}-D, got shape {a.shape}")
    if a.shape[0] == 0:
        raise ValueError(f"Measurements: {name} has no samples")
    bad = ~np.isfinite(a)
    if bad.any():
        row = int(np.argwhere(bad)[0][0])
        raise ValueError(f"Measurements: {name} row {row} is not finite (NaN or inf): remove or fix that sample")
    return a


def _direction(value, where: str = "Measurements: gravity_direction") -> tuple:
    """A unit 3-vector from 3 finite numbers, not all zero, or ValueError naming `where`."""
    try:
        g = np.array(real_array(value, where), dtype=float).ravel()
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: expected 3 numbers, got {value!r} ({exc})") from None
    if g.shape != (3,) or not np.isfinite(g).all():
        raise ValueError(f"{where}: expected 3 finite numbers, got {value!r}")
    norm = float(np.linalg.norm(g))
    if norm < 1e-12:
        raise ValueError(f"{where}: the direction {g.tolist()} has zero length")
    return tuple(float(v) for v in g / norm)


def load_measurements(path: str | Path) -> Measurements:
    """Read a CSV (header with units, see the module docstring) or NumPy .npz file."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"measurements file {path} is a folder, not a file")
    if not path.is_file():
        raise ValueError(f"measurements file {path} does not exist")
    if path.suffix.lower() == ".npz":
        return _load_npz(path)
    return _load_csv(path)


def _load_npz(path: Path) -> Measurements:
    try:
        data = np.load(path, allow_pickle=False)
    except Exception as exc:  # a corrupt archive raises several different errors
        raise ValueError(f"{path}: not a readable .npz file ({exc})") from None
    known = {"pressures", "lengths", "tip_positions", "tip_poses", "gravity_direction"}
    unknown = set(data.files) - known
    if unknown:
        raise ValueError(f"{path}: unknown array(s) {', '.join(sorted(unknown))} (known: {', '.join(sorted(known))})")
    try:
        return Measurements(**{k: data[k] for k in data.files}, source=str(path))
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


def _load_csv(path: Path) -> Measurements:
    try:
        text = path.read_text(encoding="utf-8-sig")  # a spreadsheet's byte-order mark is not a column name
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"cannot read measurements file {path}: {exc}") from None
    declared = {}
    gravity = None
    for k, ln in enumerate(text.splitlines()):
        m = _DECLARED.match(ln)
        if m:
            declared[m.group(1)] = m.group(2)
        if _GRAVITY_LINE.match(ln):
            where = f"{path}: line {k + 1}: gravity_direction"
            g = _GRAVITY.match(ln)
            if not g:
                raise ValueError(f"{where}: expected '# gravity_direction = gx gy gz' (three finite numbers, a unit "
                                 f"vector in the measurement frame, nothing after them), got {ln.strip()!r}")
            if gravity is not None:
                raise ValueError(f"{path}: line {k + 1}: gravity_direction is declared twice")
            values = [float(v) for v in g.groups()]
            norm = float(np.linalg.norm(values))
            if not abs(norm - 1.0) <= GRAVITY_UNIT_TOLERANCE:
                raise ValueError(f"{where}: {values} is not a unit vector (norm {norm:.12g}; within "
                                 f"{GRAVITY_UNIT_TOLERANCE:g} of 1 is normalised)")
            gravity = _direction(values, where)
    lines = [(k + 1, ln) for k, ln in enumerate(text.splitlines())
             if ln.strip() and not ln.lstrip().startswith("#") and not _DECLARED.match(ln)]
    if not lines:
        raise ValueError(f"{path}: no header row (expected e.g. 'p1 [psi], ..., x [mm], y [mm], z [mm]')")
    header_line, header = lines[0]
    names = next(csv.reader([header]))
    columns = {}  # kind -> {index: (column, factor)}
    for col, raw in enumerate(names):
        m = _HEADER.match(raw)
        if not m:
            raise ValueError(f"{path}: header column {col + 1} {raw.strip()!r} is not 'name [unit]'")
        base, number, unit = m.group(1).lower(), m.group(2), m.group(3)
        if base in ("p", "l"):
            if not number:
                raise ValueError(f"{path}: header column {raw.strip()!r} needs an actuator number (p1, l1, ...)")
            kind, table, key = ("pressures", PRESSURE_UNITS, int(number)) if base == "p" else ("lengths", LENGTH_UNITS, int(number))
        elif base in ("x", "y", "z") and not number:
            kind, table, key = "tip", LENGTH_UNITS, "xyz".index(base)
        else:
            raise ValueError(f"{path}: unknown column {raw.strip()!r} (known: p1..pn [pressure unit], "
                             "l1..ln [length unit], x, y, z [length unit])")
        if not unit:
            unit = declared.get("pressure_unit" if base == "p" else "length_unit")
        if not unit:
            raise ValueError(f"{path}: column {raw.strip()!r} has no unit; write it as e.g. "
                             f"'{base}{number} [{'psi' if base == 'p' else 'mm'}]', or declare "
                             f"'# {'pressure' if base == 'p' else 'length'}_unit = ...' above the header")
        if unit not in table:
            raise ValueError(f"{path}: column {raw.strip()!r}: unknown unit '{unit}' (known: {', '.join(table)})")
        slot = columns.setdefault(kind, {})
        if key in slot:
            raise ValueError(f"{path}: column {raw.strip()!r} appears twice")
        slot[key] = (col, table[unit])
    if "pressures" in columns and "lengths" in columns:
        raise ValueError(f"{path}: give pressure columns (p1..) or length columns (l1..), not both")
    kind = "pressures" if "pressures" in columns else "lengths" if "lengths" in columns else None
    if kind is None:
        raise ValueError(f"{path}: no input columns (p1..pn or l1..ln)")
    if sorted(columns.get("tip", {})) != [0, 1, 2]:
        raise ValueError(f"{path}: the measured tip needs columns x, y and z")
    indices = sorted(columns[kind])
    if indices != list(range(1, len(indices) + 1)):
        raise ValueError(f"{path}: {kind} columns must be numbered 1..n without gaps, got {indices}")
    rows = []
    for line_no, line in lines[1:]:
        values = next(csv.reader([line]))
        if len(values) != len(names):
            raise ValueError(f"{path}: line {line_no} has {len(values)} values, the header has {len(names)}")
        try:
            rows.append([float(v) for v in values])
        except ValueError:
            raise ValueError(f"{path}: line {line_no}: not a number in {line.strip()!r}") from None
    if not rows:
        raise ValueError(f"{path}: no samples after the header")
    data = np.array(rows)
    bad = np.flatnonzero(~np.isfinite(data).all(axis=1))
    if bad.size:
        raise ValueError(f"{path}: line {lines[1 + bad[0]][0]} has a NaN or infinite value: remove or fix that sample")
    inputs = np.column_stack([data[:, columns[kind][k][0]] * columns[kind][k][1] for k in indices])
    tips = np.column_stack([data[:, columns["tip"][k][0]] * columns["tip"][k][1] for k in range(3)])
    return Measurements(**{kind: inputs, "tip_positions": tips}, source=str(path), gravity_direction=gravity)


def write_measurements_csv(path: str | Path, data: Measurements, pressure_unit: str = "Pa",
                           length_unit: str = "m", comment: str = "") -> Path:
    """Write `data` as a CSV that `load_measurements` reads (inputs and tips in the given units)."""
    path = Path(path)
    n = data.inputs.shape[1]
    if data.input_kind == "pressures":
        f_in, head = PRESSURE_UNITS[pressure_unit], [f"p{k + 1} [{pressure_unit}]" for k in range(n)]
    else:
        f_in, head = LENGTH_UNITS[length_unit], [f"l{k + 1} [{length_unit}]" for k in range(n)]
    f_tip = LENGTH_UNITS[length_unit]
    head += [f"{a} [{length_unit}]" for a in "xyz"]
    out = [f"# {ln}" for ln in comment.splitlines()]
    if data.gravity_direction is not None:
        out.append("# gravity_direction = " + " ".join(f"{v:.17g}" for v in data.gravity_direction))
    out.append(", ".join(head))
    for u, y in zip(data.inputs / f_in, data.tip_positions / f_tip):
        out.append(", ".join(f"{v:.17g}" for v in np.concatenate([u, y])))
    path.write_text("\n".join(out) + "\n")
    return path
