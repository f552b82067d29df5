"""Time-parameterised tip trajectories, read from problems/trajectories/*.toml.

A trajectory maps time t ∈ [0, duration] [s] to a `Reference` (position [m], velocity [m/s],
and for pose trajectories orientation and angular velocity [rad/s], base frame). Motion along
the path follows a phase σ(t) whose speed ramps up and down with a quintic smoothstep over
`ramp` seconds, so position, velocity and acceleration are continuous and start and end at rest.

File format (SI units unless the file declares others):
    length_unit = "m" | "cm" | "mm" | "in" (default "m": positions, sizes, pitch, and the
    speed in length_unit/s), angle_unit = "rad" | "deg" (default "rad": the [orientation]
    rotation_vector and amplitude), as in robot files
    name, description, kind = "line" | "circle" | "figure_eight" | "helix"
    duration [s], ramp [s] (default 1.0), dt [s] (suggested control period, default 0.01)
    line:          start, end [m]                            (σ: 0 → 1 over the duration)
    circle:        center, radius, axis (normal), start_direction, speed [m/s]
    figure_eight:  center, size (half-width a) [m], axis, start_direction, speed [m/s]
                   (Gerono lemniscate a·(sin φ, sin φ cos φ) in the plane)
    helix:         center, radius, axis, start_direction, speed [m/s], pitch [m per turn]
    waypoints:     times [s] (from 0, increasing) with positions [m] and optionally
                   rotation_vectors [angle_unit] or quaternions (w, x, y, z); or [[waypoint]]
                   tables (t, position, rotation_vector | quaternion); or csv = "file.csv"
                   (beside the TOML; header t,x,y,z[,rx,ry,rz | ,qw,qx,qy,qz]). Interpolated by
                   ccik.control.waypoints (C² clamped cubic spline; orientations by smoothstep
                   SLERP); no ramp, the duration is the last time.
    [orientation]  optional table making it a pose trajectory: rotation_vector [rad] of the
                   orientation R0 at σ = 0, axis, amplitude [rad], frequency [Hz]:
                   R(t) = exp([axis·amplitude·sin(2π·f·τ(t))]×)·R0, τ the ramped time.
    [obstacles]    optional, in length_unit: min_distance, gain, [[obstacles.sphere]],
                   [[obstacles.capsule]], [[obstacles.plane]] (ccik.control.obstacle_scene);
                   `ccik track` then runs the controller with ObstacleAvoidance.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from ..bundled import PROBLEMS_DIR, bundled_names, resolve
from ..units import known_units, si_factor
from .obstacle_scene import ObstacleScene, parse_scene
from .reference import Reference, hat, so3_exp
from .waypoints import WaypointPath, check_waypoints

TRAJECTORIES_DIR = PROBLEMS_DIR / "trajectories"
KINDS = ("line", "circle", "figure_eight", "helix", "waypoints")
_KEYS = {
    "common": {"name", "description", "kind", "duration", "ramp", "dt", "orientation", "robot", "length_unit",
               "angle_unit", "obstacles"},
    "line": {"start", "end"},
    "circle": {"center", "radius", "axis", "start_direction", "speed"},
    "figure_eight": {"center", "size", "axis", "start_direction", "speed"},
    "helix": {"center", "radius", "axis", "start_direction", "speed", "pitch"},
    "waypoints": {"times", "positions", "rotation_vectors", "quaternions"},
}
_WAYPOINT_SOURCES = {"waypoint", "csv"}  # file-only alternatives to the arrays
# Keys without a default, per kind (the common ones: kind, duration).
_REQUIRED = {
    "common": ("kind", "duration"),
    "line": ("start", "end"),
    "circle": ("center", "radius", "speed"),
    "figure_eight": ("center", "size", "speed"),
    "helix": ("center", "radius", "speed", "pitch"),
    "waypoints": ("times", "positions"),
}
MAX_SAMPLES = 10**7  # times() refuses more samples (a run of 10⁷ steps already takes minutes)
_ORIENTATION_KEYS = {"rotation_vector", "axis", "amplitude", "frequency"}


def _ramp_time(t: float, duration: float, ramp: float) -> tuple[float, float, float]:
    """τ(t), τ'(t), τ''(t): a time warp with τ' rising 0 → 1 over [0, ramp] and falling back to 0
    over [duration − ramp, duration], each by the quintic smoothstep h(x) = 10x³ − 15x⁴ + 6x⁵."""

    def rise(x):  # ∫h, h, h' on x ∈ [0, 1]
        return x**4 * (2.5 - 3 * x + x**2), x**3 * (10 - 15 * x + 6 * x**2), 30 * x**2 * (1 - x) ** 2

    t = min(max(t, 0.0), duration)
    if ramp <= 0:
        return t, 1.0, 0.0
    tau, d, dd = 0.0, 1.0, 0.0
    if t < ramp:
        I, h, hp = rise(t / ramp)
        return ramp * I, h, hp / ramp
    tau = ramp * 0.5 + (min(t, duration - ramp) - ramp)
    if t > duration - ramp:
        x = (t - (duration - ramp)) / ramp
        I, h, hp = rise(1 - x)
        # ∫ of the falling part from duration − ramp to t: ramp·(½ − (∫h)(1 − x)) + ... (symmetric)
        tau = ramp * 0.5 + (duration - 2 * ramp) + ramp * (0.5 - I)
        return tau, h, -hp / ramp
    return tau, d, dd


@dataclass(frozen=True)
class Trajectory:
    """A smooth, time-parameterised tip trajectory (module docstring). Call `reference(t)`."""

    name: str
    kind: str
    duration: float
    params: dict
    ramp: float = 1.0
    dt: float = 0.01
    description: str = ""
    orientation: dict | None = None
    robot: str = ""
    source: str = field(default="<code>", compare=False)
    obstacles: ObstacleScene | None = field(default=None, compare=False)  # the file's [obstacles]

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"trajectory kind must be one of {', '.join(KINDS)}, got {self.kind!r}")
        for attr in ("duration", "dt"):
            v = getattr(self, attr)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"trajectory {attr} must be a positive number [s], got {v!r}")
        if self.kind == "waypoints":
            self._waypoints()
            return
        if not (math.isfinite(self.ramp) and 0 <= 2 * self.ramp <= self.duration):
            raise ValueError(f"trajectory ramp must be in [0, duration/2] s, got {self.ramp!r}")
        p = self.params
        if not isinstance(p, dict):
            raise ValueError(f"trajectory {self.name}: params must be a dict, got {type(p).__name__}")
        unknown = set(p) - _KEYS[self.kind]
        if unknown:
            raise ValueError(f"trajectory {self.name}: unknown parameter(s) {', '.join(sorted(unknown))} for kind "
                             f"{self.kind!r}; allowed: {', '.join(sorted(_KEYS[self.kind]))}")
        missing = [k for k in _REQUIRED[self.kind] if k not in p]
        if missing:
            raise ValueError(f"trajectory {self.name}: missing key{'s' if len(missing) > 1 else ''} "
                             f"{', '.join(missing)} (kind {self.kind!r})")
        vec = lambda k: _vec3(self.name, k, p.get(k))  # noqa: E731
        if self.kind == "line":
            self._set(start=vec("start"), end=vec("end"))
        else:
            axis = _unit(self.name, "axis", p.get("axis", [0.0, 0.0, 1.0]))
            d0 = _vec3(self.name, "start_direction", p.get("start_direction", [1.0, 0.0, 0.0]))
            d0 = d0 - (d0 @ axis) * axis
            if np.linalg.norm(d0) < 1e-9:
                raise ValueError(f"trajectory {self.name}: start_direction must not be parallel to axis")
            d0 /= np.linalg.norm(d0)
            self._set(center=vec("center"), axis=axis, u=d0, v=np.cross(axis, d0),
                      speed=_pos(self.name, "speed", p.get("speed")))
            size_key = "size" if self.kind == "figure_eight" else "radius"
            self._set(size=_pos(self.name, size_key, p.get(size_key)))
            if self.kind == "helix":
                self._set(pitch=_num(self.name, "pitch", p.get("pitch")))
        if self.orientation is not None:
            o = self.orientation
            unknown = set(o) - _ORIENTATION_KEYS
            if unknown:
                raise ValueError(f"trajectory {self.name}: unknown [orientation] key(s) {sorted(unknown)}")
            self._set(R0=so3_exp(_vec3(self.name, "orientation.rotation_vector", o.get("rotation_vector", [0, 0, 0]))),
                      o_axis=_unit(self.name, "orientation.axis", o.get("axis", [1, 0, 0])),
                      o_amp=_num(self.name, "orientation.amplitude", o.get("amplitude", 0.0)),
                      o_freq=_num(self.name, "orientation.frequency", o.get("frequency", 0.0)))

    def _waypoints(self):
        p, where = self.params, f"trajectory {self.name}"
        if not isinstance(p, dict):
            raise ValueError(f"{where}: params must be a dict, got {type(p).__name__}")
        unknown = set(p) - _KEYS["waypoints"]
        if unknown:
            raise ValueError(f"{where}: unknown parameter(s) {', '.join(sorted(unknown))} for kind 'waypoints'; "
                             f"allowed: {', '.join(sorted(_KEYS['waypoints']))}")
        missing = [k for k in _REQUIRED["waypoints"] if k not in p]
        if missing:
            raise ValueError(f"{where}: missing key{'s' if len(missing) > 1 else ''} {', '.join(missing)} "
                             f"(kind 'waypoints')")
        if self.orientation is not None:
            raise ValueError(f"{where}: [orientation] does not apply to waypoints; give rotation_vectors or "
                             f"quaternions per waypoint")
        if "rotation_vectors" in p and "quaternions" in p:
            raise ValueError(f"{where}: give rotation_vectors or quaternions, not both")
        field_ = "quaternions" if "quaternions" in p else "rotation_vectors"
        t, pos, R = check_waypoints(where, p["times"], p["positions"], p.get(field_), field_)
        if abs(self.duration - t[-1]) > 1e-9 * max(1.0, t[-1]):
            raise ValueError(f"{where}: duration {self.duration:g} s must equal the last waypoint's time {t[-1]:g} s")
        self._set(path=WaypointPath(t, pos, R))

    def _set(self, **kw):
        cache = self.__dict__.setdefault("_c", {})
        cache.update(kw)

    @property
    def is_pose(self) -> bool:
        return self.orientation is not None or (self.kind == "waypoints" and self._c["path"].rotations is not None)

    def times(self, dt: float | None = None) -> np.ndarray:
        """Sample times 0, dt, ..., ≤ duration [s]."""
        dt = self.dt if dt is None else dt
        n = self.duration / dt
        if not n <= MAX_SAMPLES:
            raise ValueError(f"trajectory {self.name}: {n:.3g} samples (duration {self.duration:g} s / dt {dt:g} s) "
                             f"exceed the limit of {MAX_SAMPLES:.0e}; use a larger dt or a shorter duration")
        return np.arange(int(math.floor(self.duration / dt + 1e-9)) + 1) * dt

    def reference(self, t: float) -> Reference:
        """The Reference at time t [s] (clamped to [0, duration])."""
        c = self._c
        if self.kind == "waypoints":
            return c["path"].reference(float(t))
        tau, dtau, _ = _ramp_time(float(t), self.duration, self.ramp)
        if self.kind == "line":
            T_move = self.duration - self.ramp  # τ runs over [0, duration − ramp]
            s, ds = tau / T_move, dtau / T_move
            pos = c["start"] + s * (c["end"] - c["start"])
            vel = ds * (c["end"] - c["start"])
        else:
            a, w = c["size"], c["speed"] / c["size"]  # phase rate [rad/s] at full speed
            phi, dphi = w * tau, w * dtau
            u, v, n = c["u"], c["v"], c["axis"]
            if self.kind == "circle":
                pos = c["center"] + a * (math.cos(phi) * u + math.sin(phi) * v)
                vel = a * dphi * (-math.sin(phi) * u + math.cos(phi) * v)
            elif self.kind == "helix":
                k = c["pitch"] / (2 * math.pi)
                pos = c["center"] + a * (math.cos(phi) * u + math.sin(phi) * v) + k * phi * n
                vel = dphi * (a * (-math.sin(phi) * u + math.cos(phi) * v) + k * n)
            else:  # figure_eight (Gerono): a·(sin φ, sin φ·cos φ)
                pos = c["center"] + a * (math.sin(phi) * u + 0.5 * math.sin(2 * phi) * v)
                vel = a * dphi * (math.cos(phi) * u + math.cos(2 * phi) * v)
        if not self.is_pose:
            return Reference(pos, velocity=vel)
        ang = c["o_amp"] * math.sin(2 * math.pi * c["o_freq"] * tau)
        dang = c["o_amp"] * 2 * math.pi * c["o_freq"] * math.cos(2 * math.pi * c["o_freq"] * tau) * dtau
        R = so3_exp(c["o_axis"] * ang) @ c["R0"]
        return Reference(pos, R, vel, c["o_axis"] * dang)

    def positions(self, dt: float | None = None) -> np.ndarray:
        """(N, 3) reference positions at `times(dt)` [m]."""
        return np.array([self.reference(t).position for t in self.times(dt)])


def _num(name, key, v):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ValueError(f"trajectory {name}: {key} must be a finite number, got {v!r}")
    return float(v)


def _pos(name, key, v):
    v = _num(name, key, v)
    if v <= 0:
        raise ValueError(f"trajectory {name}: {key} must be positive, got {v}")
    return v


def _vec3(name, key, v):
    try:
        a = np.array(v, dtype=float)
    except (TypeError, ValueError):
        a = np.array([np.nan])
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"trajectory {name}: {key} must be 3 finite numbers, got {v!r}")
    return a


def _unit(name, key, v):
    a = _vec3(name, key, v)
    nrm = np.linalg.norm(a)
    if nrm < 1e-12:
        raise ValueError(f"trajectory {name}: {key} must be non-zero")
    return a / nrm


_LENGTH_KEYS = {"start", "end", "center", "radius", "size", "pitch", "speed"}  # speed: length_unit/s


def _file_unit(path, data, key, kind, default) -> float:
    unit = data.get(key, default)
    try:
        return si_factor(kind, unit) if isinstance(unit, str) else si_factor(kind, "?")
    except KeyError:
        raise ValueError(f"trajectory file {path}: {key} must be one of {', '.join(known_units(kind))}, "
                         f"got {unit!r}") from None


def _scaled(value, factor: float):
    """A number or a list of numbers times factor; anything else unchanged (Trajectory reports it)."""
    if factor == 1.0:
        return value
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return value * factor
    if isinstance(value, list) and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        return [v * factor for v in value]
    return value


def bundled_trajectories() -> list[str]:
    """Names of the trajectories in problems/trajectories."""
    return bundled_names(TRAJECTORIES_DIR)


def load_trajectory(name_or_path: str | Path) -> Trajectory:
    """Load a bundled trajectory by name ("circle", ...) or a TOML file by path."""
    path = resolve(name_or_path, TRAJECTORIES_DIR, "trajectory", "trajectories")
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise ValueError(f"cannot read trajectory file {path}: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"trajectory file {path} is not valid TOML: {exc}") from None
    if "kind" not in data:
        raise ValueError(f"trajectory file {path}: missing key kind (one of {', '.join(KINDS)})")
    kind = data.get("kind")
    if kind not in KINDS:
        raise ValueError(f"trajectory file {path}: kind must be one of {', '.join(KINDS)}, got {kind!r}")
    if kind == "waypoints":
        return _load_waypoints(path, data)
    unknown = set(data) - _KEYS["common"] - _KEYS[kind]
    if unknown:
        raise ValueError(f"trajectory file {path}: unknown key(s) {', '.join(sorted(unknown))} for kind {kind!r}")
    missing = [k for k in _REQUIRED["common"] + _REQUIRED[kind] if k not in data]
    if missing:
        raise ValueError(f"trajectory file {path}: missing key{'s' if len(missing) > 1 else ''} "
                         f"{', '.join(missing)} (kind {kind!r})")
    params = {k: v for k, v in data.items() if k in _KEYS[kind]}
    name = str(data.get("name", path.stem))
    length = _file_unit(path, data, "length_unit", "length", "m")
    angle = _file_unit(path, data, "angle_unit", "angle", "rad")
    orientation = data.get("orientation")
    try:
        params = {k: _scaled(v, length if k in _LENGTH_KEYS else 1.0) for k, v in params.items()}
        if isinstance(orientation, dict):
            orientation = {k: _scaled(v, angle if k in ("rotation_vector", "amplitude") else 1.0)
                           for k, v in orientation.items()}
        return Trajectory(name=name, kind=kind, duration=data.get("duration"), params=params,
                          ramp=float(data.get("ramp", 1.0)), dt=data.get("dt", 0.01),
                          description=str(data.get("description", "")), orientation=orientation,
                          robot=str(data.get("robot", "")), source=str(path),
                          obstacles=_obstacles(path, data, length))
    except (TypeError, KeyError) as exc:
        raise ValueError(f"trajectory file {path}: {exc}") from None


def _obstacles(path: Path, data: dict, length: float) -> ObstacleScene | None:
    """The file's [obstacles] table in its length_unit, or None."""
    if "obstacles" not in data:
        return None
    return parse_scene(data["obstacles"], f"trajectory file {path}", "obstacles.", length, str(path),
                       {"name": f"{data.get('name', path.stem)} [obstacles]"})


def _load_waypoints(path: Path, data: dict) -> Trajectory:
    """A kind = "waypoints" file: arrays, [[waypoint]] tables or a CSV file, in the file's units."""
    where = f"trajectory file {path}"
    unknown = set(data) - (_KEYS["common"] - {"ramp", "orientation"}) - _KEYS["waypoints"] - _WAYPOINT_SOURCES
    if unknown:
        extra = " (the spline starts and ends at rest: no ramp; orientations go with each waypoint)" \
            if unknown & {"ramp", "orientation"} else ""
        raise ValueError(f"{where}: unknown key(s) {', '.join(sorted(unknown))} for kind 'waypoints'{extra}")
    sources = [k for k in ("times", "waypoint", "csv") if k in data]
    if not sources:
        raise ValueError(f"{where}: missing key times (with positions), or [[waypoint]] tables, or csv")
    if len(sources) > 1:
        raise ValueError(f"{where}: give the waypoints one way (times/positions arrays, [[waypoint]] tables or "
                         f"csv), got {', '.join(sources)}")
    length = _file_unit(path, data, "length_unit", "length", "m")
    angle = _file_unit(path, data, "angle_unit", "angle", "rad")
    if sources[0] == "times":
        for k in ("positions",):
            if k not in data:
                raise ValueError(f"{where}: missing key {k} (kind 'waypoints')")
        columns = {k: data[k] for k in ("times", "positions", "rotation_vectors", "quaternions") if k in data}
    elif sources[0] == "waypoint":
        columns = _waypoint_tables(where, data["waypoint"])
    else:
        columns = _waypoint_csv(where, path, data["csv"])
    if "rotation_vectors" in columns and "quaternions" in columns:
        raise ValueError(f"{where}: give rotation_vectors or quaternions, not both")
    field_ = "quaternions" if "quaternions" in columns else "rotation_vectors"
    t, pos, _ = check_waypoints(where, columns["times"], columns["positions"], columns.get(field_), field_)
    params = {"times": t, "positions": pos * length}
    if field_ in columns:
        r = np.array(columns[field_], dtype=float)
        params[field_] = r * angle if field_ == "rotation_vectors" else r
    duration = data.get("duration", float(t[-1]))
    if isinstance(duration, bool) or not isinstance(duration, (int, float)) or \
            abs(duration - t[-1]) > 1e-9 * max(1.0, t[-1]):
        raise ValueError(f"{where}: duration {duration!r} must equal the last waypoint's time {t[-1]:g} s "
                         f"(or be left out)")
    return Trajectory(name=str(data.get("name", path.stem)), kind="waypoints", duration=float(t[-1]),
                      params=params, ramp=0.0, dt=data.get("dt", 0.01), description=str(data.get("description", "")),
                      robot=str(data.get("robot", "")), source=str(path), obstacles=_obstacles(path, data, length))


_TABLE_KEYS = {"t": "times", "position": "positions", "rotation_vector": "rotation_vectors", "quaternion": "quaternions"}


def _waypoint_tables(where: str, tables) -> dict:
    if not isinstance(tables, list) or not all(isinstance(w, dict) for w in tables):
        raise ValueError(f"{where}: waypoint must be [[waypoint]] tables, got {type(tables).__name__}")
    columns: dict = {}
    for k, w in enumerate(tables):
        unknown = set(w) - set(_TABLE_KEYS)
        if unknown:
            raise ValueError(f"{where}: waypoint[{k}]: unknown key(s) {', '.join(sorted(unknown))}; "
                             f"allowed: {', '.join(_TABLE_KEYS)}")
        for key in ("t", "position"):
            if key not in w:
                raise ValueError(f"{where}: waypoint[{k}]: missing key {key}")
        for key in ("rotation_vector", "quaternion"):
            if (key in w) != (key in tables[0]):
                raise ValueError(f"{where}: waypoint[{k}]: {key} must be given for every waypoint or none")
        for key, col in _TABLE_KEYS.items():
            if key in w:
                columns.setdefault(col, []).append(w[key])
    return columns


_CSV_POSITION = ("t", "x", "y", "z")
_CSV_ROTATIONS = {("rx", "ry", "rz"): "rotation_vectors", ("qw", "qx", "qy", "qz"): "quaternions"}


def _waypoint_csv(where: str, toml_path: Path, name) -> dict:
    """Columns of a waypoint CSV (header t,x,y,z[,rx,ry,rz | ,qw,qx,qy,qz]; '#' lines skipped),
    its path relative to the TOML file."""
    import csv

    if not isinstance(name, str) or not name:
        raise ValueError(f"{where}: csv must be a file name (relative to the TOML file), got {name!r}")
    csv_path = (toml_path.parent / name) if not Path(name).is_absolute() else Path(name)
    try:
        text = csv_path.read_text()
    except OSError as exc:
        raise ValueError(f"{where}: cannot read csv {csv_path}: {exc.strerror}") from None
    rows = [(n, r) for n, r in enumerate(csv.reader(text.splitlines()), 1)
            if r and not r[0].lstrip().startswith("#") and any(c.strip() for c in r)]
    if not rows:
        raise ValueError(f"{where}: csv {csv_path} is empty (it needs a header line t,x,y,z)")
    header = [c.strip().lower() for c in rows[0][1]]
    extra = tuple(header[4:])
    if tuple(header[:4]) != _CSV_POSITION or (extra and extra not in _CSV_ROTATIONS):
        raise ValueError(f"{where}: csv {csv_path} line {rows[0][0]}: the header must be t,x,y,z optionally "
                         f"followed by rx,ry,rz or qw,qx,qy,qz; got {','.join(header)}")
    values = []
    for n, r in rows[1:]:
        if len(r) != len(header):
            raise ValueError(f"{where}: csv {csv_path} line {n}: {len(r)} values, the header has {len(header)}")
        try:
            values.append([float(c) for c in r])
        except ValueError:
            raise ValueError(f"{where}: csv {csv_path} line {n}: not a number in {','.join(r)}") from None
    a = np.array(values, dtype=float).reshape(-1, len(header))
    columns = {"times": a[:, 0], "positions": a[:, 1:4]}
    if extra:
        columns[_CSV_ROTATIONS[extra]] = a[:, 4:]
    return columns
