"""A tracking run saved for replay: `ccik track --out DIR` puts it under the key "run" of its
summary DIR/<trajectory>.json; `ccik view --play FILE` and `Viewer.play` read it (from such a
summary, or from a file holding the run object alone, as `write_run` writes).

Format of the run object (JSON, SI units: m, s, rad; `"format": "ccik-run"`, `"version": 1`):
  robot: the robot's name; robot_source: the file it was loaded from ("<code>" if built in code);
  model: the controller's model; trajectory: its name; dt [s];
  t (N,) [s]; q (N+1, n) [m] (q[k] the state at t_k, q[N] the last command);
  tip (N, 3), reference (N, 3) [m]; error (N,) [m];
  obstacles (optional): a list of spheres {"center": [x, y, z], "radius": r} [m], base frame.
Frame k of a replay shows q[k] with the tip at tip[k].
No viser here: writing a run needs nothing beyond numpy.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..outputs import atomic_write_text

FORMAT = "ccik-run"
VERSION = 1


@dataclass(frozen=True)
class Obstacle:
    """A sphere [m], base frame."""

    center: np.ndarray
    radius: float


@dataclass(frozen=True)
class Run:
    """A replayable tracking run (see the module docstring for the fields and units)."""

    robot: str
    model: str
    trajectory: str
    dt: float
    t: np.ndarray
    q: np.ndarray
    tip: np.ndarray
    reference: np.ndarray
    error: np.ndarray
    obstacles: tuple = ()
    robot_source: str = "<code>"
    source: str = field(default="<code>", compare=False)

    @property
    def frames(self) -> int:
        return int(self.t.size)


def run_from_result(result, obstacles=()) -> Run:
    """The Run of a ccik.control.TrackingResult (and optional obstacles: Obstacle or dicts)."""
    robot = result.robot
    return Run(robot.name, result.controller_model, result.trajectory.name, float(result.dt),
               np.asarray(result.t, float), np.asarray(result.q, float), np.asarray(result.tip, float),
               np.asarray(result.reference, float), np.asarray(result.error, float),
               tuple(_obstacle(o, f"obstacles[{i}]") for i, o in enumerate(obstacles)),
               getattr(robot, "source", "<code>"))


def run_record(run: Run) -> dict:
    """The JSON object of a Run."""
    return {
        "format": FORMAT, "version": VERSION, "units": "SI (m, s, rad)",
        "robot": run.robot, "robot_source": run.robot_source, "model": run.model,
        "trajectory": run.trajectory, "dt": run.dt,
        "t": run.t.tolist(), "q": run.q.tolist(), "tip": run.tip.tolist(),
        "reference": run.reference.tolist(), "error": run.error.tolist(),
        "obstacles": [{"center": o.center.tolist(), "radius": o.radius} for o in run.obstacles],
    }


def write_run(result, path, obstacles=()) -> str:
    """Write a TrackingResult (or a Run) to `path` as a new file renamed into place (never
    through a link). Returns the path."""
    run = result if isinstance(result, Run) else run_from_result(result, obstacles)
    path = Path(path)
    atomic_write_text(path, json.dumps(run_record(run), allow_nan=False))
    return str(path)


def summary_with_run(summary_text: str, result, obstacles=()) -> str:
    """The summary JSON text that `ccik track --out` writes, with the run's time series added
    under "run" (the summary stays as it was, indented; the series follow on one line)."""
    text = summary_text.rstrip()
    if not (text.startswith("{") and text.endswith("}")):
        raise ValueError("the summary is not a JSON object")
    run = result if isinstance(result, Run) else run_from_result(result, obstacles)
    series = json.dumps(run_record(run), allow_nan=False)
    body = text[:-1].rstrip()
    return body + ("," if body != "{" else "") + '\n  "run": ' + series + "\n}\n"


def add_run(summary_path, result, obstacles=()) -> str:
    """Add the run's time series under "run" to a summary JSON file (a new file renamed into place)."""
    path = Path(summary_path)
    try:
        text = summary_with_run(path.read_text(), result, obstacles)
    except ValueError:
        raise ValueError(f"{path}: not a JSON object") from None
    atomic_write_text(path, text)
    return str(path)


def _array(data: dict, key: str, shape: tuple, where: str) -> np.ndarray:
    if key not in data:
        raise ValueError(f"{where}: `{key}` is missing")
    try:
        a = np.array(data[key], dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{where}: `{key}` must be an array of numbers") from None
    want = tuple(a.shape[i] if s == -1 else s for i, s in enumerate(shape)) if a.ndim == len(shape) else shape
    if a.ndim != len(shape) or a.shape != want:
        raise ValueError(f"{where}: `{key}` must have shape {_shape_text(shape)}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{where}: `{key}` must be finite (null or NaN found)")
    return a


def _shape_text(shape) -> str:
    return "(" + ", ".join("N" if s == -1 else str(s) for s in shape) + ")"


def _obstacle(o, where: str) -> Obstacle:
    if isinstance(o, Obstacle):
        return o
    if not isinstance(o, dict) or set(o) != {"center", "radius"}:
        raise ValueError(f"{where} must be a sphere {{\"center\": [x, y, z], \"radius\": r}} [m], got {o!r}")
    try:
        c = np.array(o["center"], dtype=float)
        r = float(o["radius"])
    except (TypeError, ValueError):
        raise ValueError(f"{where}: center must be three numbers and radius a number [m]") from None
    if c.shape != (3,) or not np.all(np.isfinite(c)) or not (math.isfinite(r) and r > 0):
        raise ValueError(f"{where}: center must be three finite numbers and radius positive [m], got {o!r}")
    return Obstacle(c, r)


MAX_BYTES = 1 << 30  # a run file larger than this (1 GiB) is refused, not read


def _read_text(path: Path, where: str) -> str:
    """The file's UTF-8 text; ValueError (one line naming it) for a directory, a device or pipe,
    a file over MAX_BYTES, or bytes that are not UTF-8."""
    import stat

    st = path.stat()  # FileNotFoundError: the caller's message
    if stat.S_ISDIR(st.st_mode):
        raise ValueError(f"{where}: a directory, not a run file (`ccik track TRAJ --out DIR` writes DIR/TRAJ.json)")
    if not stat.S_ISREG(st.st_mode):
        raise ValueError(f"{where}: not a regular file (a run file is a JSON file)")
    if st.st_size > MAX_BYTES:
        raise ValueError(f"{where}: {st.st_size} bytes, more than a run file's {MAX_BYTES} at most")
    with open(path, "rb") as f:
        raw = f.read(MAX_BYTES + 1)
    if len(raw) > MAX_BYTES:
        raise ValueError(f"{where}: more than a run file's {MAX_BYTES} bytes at most")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{where}: not a UTF-8 text file (byte {exc.start}): a run file is JSON") from None


def load_run(path) -> Run:
    """Read a run file (the module docstring's format); ValueError naming the field otherwise."""
    path = Path(path)
    where = str(path)
    try:
        data = json.loads(_read_text(path, where))
    except FileNotFoundError:
        raise ValueError(f"{where}: no such run file (`ccik track TRAJ --out DIR` writes DIR/TRAJ.json)") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{where}: not JSON ({exc})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{where}: a run file holds one JSON object")
    if "run" in data and "verdict" in data:  # the summary of `ccik track --out`
        where, data = f"{where}: run", data["run"]
        if not isinstance(data, dict):
            raise ValueError(f"{where} must be a JSON object")
    if data.get("format") != FORMAT:
        hint = (" (a summary of `ccik track --out` from before runs were saved: run it again)"
                if "verdict" in data else "")
        raise ValueError(f"{where}: not a ccik run file (`format` must be {FORMAT!r}){hint}")
    if data.get("version") != VERSION:
        raise ValueError(f"{where}: run file version {data.get('version')!r} is not supported (this ccik reads {VERSION})")
    for key in ("robot", "model", "trajectory"):
        if not isinstance(data.get(key), str):
            raise ValueError(f"{where}: `{key}` must be a string")
    try:
        dt = float(data.get("dt"))
    except (TypeError, ValueError):
        raise ValueError(f"{where}: `dt` must be a number [s]") from None
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"{where}: `dt` must be positive [s], got {data.get('dt')!r}")
    t = _array(data, "t", (-1,), where)
    N = t.size
    if N == 0:
        raise ValueError(f"{where}: `t` is empty: a run needs at least one frame")
    steps = np.diff(t)
    if steps.size and not np.all(np.abs(steps - dt) <= 1e-6 * dt):
        k = int(np.flatnonzero(~(np.abs(steps - dt) <= 1e-6 * dt))[0])
        raise ValueError(f"{where}: `t` must rise by dt = {dt:g} s per frame, but t[{k + 1}] - t[{k}] = "
                         f"{steps[k]:g} s")
    q = _array(data, "q", (N + 1, -1), where)
    if q.shape[1] == 0 or not np.all(q > 0):
        bad = np.argwhere(~(q > 0))
        at = f"q[{bad[0][0]}, {bad[0][1]}] = {q[tuple(bad[0])]:g}" if bad.size else "no actuators"
        raise ValueError(f"{where}: `q` must hold positive actuator lengths [m] ({at})")
    tip = _array(data, "tip", (N, 3), where)
    reference = _array(data, "reference", (N, 3), where)
    error = _array(data, "error", (N,), where)
    obstacles = data.get("obstacles", [])
    if not isinstance(obstacles, list):
        raise ValueError(f"{where}: `obstacles` must be a list of spheres")
    obs = tuple(_obstacle(o, f"{where}: obstacles[{i}]") for i, o in enumerate(obstacles))
    source = data.get("robot_source", "<code>")
    return Run(data["robot"], data["model"], data["trajectory"], dt, t, q, tip, reference, error, obs,
               source if isinstance(source, str) else "<code>", str(path))
