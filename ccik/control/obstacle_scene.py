"""Obstacles of a tracking run, as declared in files, and their clearance measured independently.

An `ObstacleScene` holds spheres, capsules and planes (metres, base frame), min_distance and the
velocity-damper gain. It builds the controller's `ObstacleAvoidance` limit and moves it along the
run (a sphere's centre may follow waypoints in time), and measures the clearance of a
configuration by dense sampling of the model's backbone (`Model.backbone`, ≥ 200 points per
section), independently of the limit's own chords and rows.

File format (in the file's `length_unit`, "m" default; "cm", "mm", "in"). A separate obstacle
file (`ccik track ... --obstacles FILE`, bundled ones in problems/obstacles/) has these keys at
its top level, a trajectory file has them in its `[obstacles]` table (in the trajectory's
`length_unit`; no `length_unit` of its own):

    min_distance = 20          # the clearance kept from every obstacle (default 0)
    gain = 0.5                 # velocity-damper gain γ ∈ (0, 1] (default 0.5)
    segments_per_section = 8   # chords per section of the limit's rows (default 8)
    [[sphere]]   center = [x, y, z], radius = r
    [[sphere]]   times = [t0, t1, ...] (s, increasing), centers = [[x, y, z], ...], radius = r
                 (a moving sphere: its centre piecewise linear between the waypoints, held
                 before the first and after the last)
    [[capsule]]  a = [x, y, z], b = [x, y, z], radius = r
    [[plane]]    point = [x, y, z], normal = [nx, ny, nz]   (the free side is where it points)

(in a trajectory file: [[obstacles.sphere]], [[obstacles.capsule]], [[obstacles.plane]]). A
separate file may also name the `robot` and `trajectory` it was made for, with `name` and
`description`. Capsules and planes are static in files; the Python API moves any of them
(`ObstacleAvoidance.set_obstacles`).
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from ..bundled import PROBLEMS_DIR, resolve
from ..units import known_units, si_factor
from .obstacles import ObstacleAvoidance

OBSTACLES_DIR = PROBLEMS_DIR / "obstacles"
CLEARANCE_POINTS = 200  # backbone samples per section of the independent clearance measurement
CLEARANCE_TOL = 1e-6  # [m]: a state closer than min_distance − this to an obstacle violates it
_SCENE_KEYS = {"min_distance", "gain", "segments_per_section", "sphere", "capsule", "plane"}
_FILE_KEYS = _SCENE_KEYS | {"length_unit", "name", "description", "robot", "trajectory"}
_KIND_KEYS = {"sphere": ({"radius"}, {"center", "times", "centers"}), "capsule": ({"a", "b", "radius"}, set()),
              "plane": ({"point", "normal"}, set())}


@dataclass(frozen=True)
class Sphere:
    """centre (3,) [m] and radius [m]; a moving sphere has times (K,) [s] and centres (K, 3) [m]."""

    center: np.ndarray
    radius: float
    times: np.ndarray | None = None
    centers: np.ndarray | None = None

    def center_at(self, t: float) -> np.ndarray:
        """The centre at time t [s]: piecewise linear between the waypoints, held outside them."""
        if self.times is None:
            return self.center
        return np.array([np.interp(t, self.times, self.centers[:, i]) for i in range(3)])


@dataclass(frozen=True)
class Capsule:
    """The points within radius [m] of the segment a–b [m]."""

    a: np.ndarray
    b: np.ndarray
    radius: float


@dataclass(frozen=True)
class Plane:
    """The half-space behind a plane through point [m] with unit normal (the free side ahead)."""

    point: np.ndarray
    normal: np.ndarray


@dataclass(frozen=True)
class ObstacleScene:
    """Obstacles (SI, base frame), indexed as ObstacleAvoidance does: spheres, then capsules,
    then planes ("obstacle j")."""

    spheres: tuple = ()
    capsules: tuple = ()
    planes: tuple = ()
    min_distance: float = 0.0  # [m]
    gain: float = 0.5
    segments_per_section: int = 8
    source: str = field(default="<code>", compare=False)
    info: dict = field(default_factory=dict, compare=False)  # a file's name, description, robot, trajectory

    @property
    def count(self) -> int:
        return len(self.spheres) + len(self.capsules) + len(self.planes)

    @property
    def moving(self) -> bool:
        return any(s.times is not None for s in self.spheres)

    @property
    def labels(self) -> list[str]:
        """"obstacle j (kind)" in the limit's order (its step labels start so)."""
        kinds = ["sphere"] * len(self.spheres) + ["capsule"] * len(self.capsules) + ["plane"] * len(self.planes)
        return [f"obstacle {j} ({k})" for j, k in enumerate(kinds)]

    def spheres_at(self, t: float) -> list:
        """[(centre (3,), radius)] at time t [s]."""
        return [(s.center_at(t), s.radius) for s in self.spheres]

    def limit(self, t: float = 0.0):
        """A new ObstacleAvoidance with the obstacles at time t [s]."""
        return ObstacleAvoidance(self.spheres_at(t), [(c.a, c.b, c.radius) for c in self.capsules],
                                 [(p.point, p.normal) for p in self.planes], min_distance=self.min_distance,
                                 gain=self.gain, segments_per_section=self.segments_per_section)

    def move(self, limit, t: float, dt: float = 0.0) -> None:
        """Put `limit`'s spheres where they are at time t [s], each radius grown by a lead margin
        ρ/γ, ρ = how far its centre moves over [t, t + dt] (nothing to do for a static scene).

        Why: the limit keeps q⁺ clear of the obstacle it is given when q is clear of it, but a
        sphere that moved by ρ since the last step can start inside that margin; the damper
        row then pushes out only by γ·|h| per step, so in steady motion h settles at
        −(1 − γ)ρ/γ. The lead margin ρ/γ leaves the true clearance ≥ min_distance + ρ there. This
        is an argument about the linearised row, not a proof; track() measures the clearance."""
        if self.moving:
            spheres = []
            for s in self.spheres:
                c = s.center_at(t)
                spheres.append((c, s.radius + float(np.linalg.norm(s.center_at(t + dt) - c)) / self.gain))
            limit.set_obstacles(spheres=spheres)

    def clearances(self, model, q, t: float = 0.0, points: int = CLEARANCE_POINTS) -> np.ndarray:
        """(count,) per obstacle, the smallest distance [m] from `points` backbone samples per
        section (Model.backbone, the base included) to the obstacle at time t [s] (to its
        surface; a plane: signed, negative behind it)."""
        P = model.backbone(q, points, allow_outside_limits=True)
        return clearances_of_points(self, P, t)


def clearances_of_points(scene: ObstacleScene, P: np.ndarray, t: float = 0.0) -> np.ndarray:
    """(count,) per obstacle, min over the points P (M, 3) [m] of their distance to it [m]."""
    out = []
    for c, r in scene.spheres_at(t):
        out.append(float(np.min(np.linalg.norm(P - c, axis=1))) - r)
    for cap in scene.capsules:
        d = cap.b - cap.a
        s = np.clip((P - cap.a) @ d / (d @ d), 0.0, 1.0)
        out.append(float(np.min(np.linalg.norm(P - (cap.a + s[:, None] * d), axis=1))) - cap.radius)
    for pl in scene.planes:
        out.append(float(np.min((P - pl.point) @ pl.normal)))
    return np.array(out)


# --- files -----------------------------------------------------------------------------------
def _vec3(where: str, v) -> np.ndarray:
    try:
        a = np.array(v, dtype=float)
    except (TypeError, ValueError):
        a = np.array([np.nan])
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{where} must be 3 finite numbers, got {v!r}")
    return a


def _number(where: str, v, *, positive: bool = False, integer: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
            or (integer and not float(v).is_integer()):
        raise ValueError(f"{where} must be a finite {'whole ' if integer else ''}number, got {v!r}")
    if v < 0 or (positive and v == 0):
        raise ValueError(f"{where} must be {'positive' if positive else '≥ 0'}, got {v!r}")
    return float(v)


def parse_scene(data: dict, where: str, prefix: str, length: float, source: str = "<code>",
                info: dict | None = None) -> ObstacleScene:
    """An ObstacleScene from a TOML table (module docstring) whose lengths are in units of
    `length` metres. Errors name `where` (the file) and the field (`prefix` before each key,
    e.g. "obstacles.")."""
    if not isinstance(data, dict):
        raise ValueError(f"{where}: {prefix.rstrip('.') or 'obstacles'} must be a table, got {type(data).__name__}")
    allowed = _SCENE_KEYS if prefix else _FILE_KEYS
    unknown = set(data) - allowed
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {', '.join(prefix + k for k in sorted(unknown))}; allowed: "
                         f"{', '.join(prefix + k for k in sorted(allowed))}")
    items: dict = {"sphere": [], "capsule": [], "plane": []}
    for kind, (required, optional) in _KIND_KEYS.items():
        tables = data.get(kind, [])
        if not isinstance(tables, list) or not all(isinstance(e, dict) for e in tables):
            raise ValueError(f"{where}: {prefix}{kind} must be [[{prefix}{kind}]] tables")
        for j, e in enumerate(tables):
            w = f"{where}: {prefix}{kind}[{j}]"
            unknown = set(e) - required - optional
            if unknown:
                raise ValueError(f"{w}: unknown key(s) {', '.join(sorted(unknown))}; allowed: "
                                 f"{', '.join(sorted(required | optional))}")
            missing = sorted(required - set(e))
            if missing:
                raise ValueError(f"{w}: missing key {', '.join(missing)}")
            items[kind].append(_item(kind, w, e, length))
    if not any(items.values()):
        raise ValueError(f"{where}: {prefix.rstrip('.') or 'the file'} declares no obstacle "
                         f"([[{prefix}sphere]], [[{prefix}capsule]] or [[{prefix}plane]])")
    md = _number(f"{where}: {prefix}min_distance", data.get("min_distance", 0.0)) * length
    gain = _number(f"{where}: {prefix}gain", data.get("gain", 0.5), positive=True)
    if gain > 1:
        raise ValueError(f"{where}: {prefix}gain must be in (0, 1], got {gain:g}")
    seg = _number(f"{where}: {prefix}segments_per_section", data.get("segments_per_section", 8), integer=True)
    if seg < 2:
        raise ValueError(f"{where}: {prefix}segments_per_section must be ≥ 2, got {seg:g}")
    return ObstacleScene(tuple(items["sphere"]), tuple(items["capsule"]), tuple(items["plane"]), md, gain, int(seg),
                         source, dict(info or {}))


def _item(kind: str, w: str, e: dict, k: float):
    if kind == "sphere":
        r = _number(f"{w}.radius", e["radius"]) * k
        if "center" in e:
            if "times" in e or "centers" in e:
                raise ValueError(f"{w}: give center (static) or times with centers (moving), not both")
            return Sphere(_vec3(f"{w}.center", e["center"]) * k, r)
        if "times" not in e or "centers" not in e:
            raise ValueError(f"{w}: missing key center (or times with centers for a moving sphere)")
        times = e["times"]
        if not isinstance(times, list) or len(times) < 1:
            raise ValueError(f"{w}.times must be a list of times [s], got {times!r}")
        t = np.array([_number(f"{w}.times[{i}]", v) for i, v in enumerate(times)])
        if np.any(np.diff(t) <= 0):
            raise ValueError(f"{w}.times must be strictly increasing, got {times!r}")
        centers = e["centers"]
        if not isinstance(centers, list) or len(centers) != t.size:
            raise ValueError(f"{w}.centers must hold one [x, y, z] per time ({t.size}), got "
                             f"{len(centers) if isinstance(centers, list) else type(centers).__name__}")
        C = np.array([_vec3(f"{w}.centers[{i}]", c) for i, c in enumerate(centers)]) * k
        return Sphere(C[0], r, t, C)
    if kind == "capsule":
        a, b = _vec3(f"{w}.a", e["a"]) * k, _vec3(f"{w}.b", e["b"]) * k
        if not np.linalg.norm(b - a) > 0:
            raise ValueError(f"{w}: a and b must differ (use a sphere for a point)")
        return Capsule(a, b, _number(f"{w}.radius", e["radius"]) * k)
    n = _vec3(f"{w}.normal", e["normal"])
    norm = float(np.linalg.norm(n))
    if not norm > 0:
        raise ValueError(f"{w}.normal must be non-zero")
    return Plane(_vec3(f"{w}.point", e["point"]) * k, n / norm)


def length_factor(where: str, data: dict) -> float:
    """The metres per unit of a file's `length_unit` (default "m")."""
    unit = data.get("length_unit", "m")
    try:
        return si_factor("length", unit) if isinstance(unit, str) else si_factor("length", "?")
    except KeyError:
        raise ValueError(f"{where}: length_unit must be one of {', '.join(known_units('length'))}, "
                         f"got {unit!r}") from None


def load_obstacle_scene(name_or_path: str | Path) -> ObstacleScene:
    """An obstacle file (module docstring) by path, or a bundled one by name (problems/obstacles/)."""
    path = resolve(name_or_path, OBSTACLES_DIR, "obstacle file", "obstacle files")
    where = f"obstacle file {path}"
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise ValueError(f"cannot read {where}: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{where} is not valid TOML: {exc}") from None
    info = {}
    for key in ("name", "description", "robot", "trajectory"):
        if key in data:
            if not isinstance(data[key], str):
                raise ValueError(f"{where}: {key} must be a string, got {data[key]!r}")
            info[key] = data[key]
    info.setdefault("name", path.stem)
    return parse_scene(data, where, "", length_factor(where, data), str(path), info)


def load_obstacles(name_or_path: str | Path, **options) -> tuple[ObstacleAvoidance, dict]:
    """(ObstacleAvoidance, the file's name/description/robot/trajectory) from an obstacle file
    (module docstring; the file's length_unit) by path, or a bundled one by name. `options`
    (gain, segments_per_section) override the file's. A file with moving spheres is refused:
    its limit changes with time (load_obstacle_scene(...).limit(t), .move(...))."""
    scene = load_obstacle_scene(name_or_path)
    if scene.moving:
        raise ValueError(f"obstacle file {scene.source} has moving spheres (times/centers): use "
                         "load_obstacle_scene(...) and its limit(t)/move(...)")
    unknown = set(options) - {"gain", "segments_per_section"}
    if unknown:
        raise TypeError(f"load_obstacles: unknown option(s) {', '.join(sorted(unknown))}; allowed: gain, segments_per_section")
    limit = replace(scene, **options).limit() if options else scene.limit()
    return limit, dict(scene.info)
