"""`Viewer`: a live 3-D view of a continuum robot in the browser (viser), for scripts and notebooks.

    v = Viewer(model)            # serves http://127.0.0.1:8080 (or the next free port); returns at once
    v.show(q)                    # draw actuator lengths q (n,) [m]
    T = v.target                 # the draggable target gizmo's pose (4, 4), base frame [m]
    v.play(result)               # replay a TrackingResult or a saved run (time slider)
    v.close()

The view draws the robot's base frame as the scene's world frame (z up): lengths in metres.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np

from . import server as _server
from ..model import Model
from ..units import PRESSURE_UNITS
from .geometry import (POINTS_PER_SECTION, arm_shape, binding, cylinder_mesh, quaternion_wxyz,
                       rotation_from_wxyz, tube_faces, tube_vertices)
from .run_file import Run, load_run, run_from_result

BACKBONE_COLOR = (230, 140, 20)  # amber: unlike the red/green/blue of the frames and the gizmo
COMPARE_COLOR = (90, 120, 230)
ACTUATOR_COLOR = (60, 70, 90)
BINDING_COLOR = (220, 20, 20)
DISK_COLOR = (170, 170, 180)
REFERENCE_COLOR = (40, 40, 40)
DISK_THICKNESS_FRACTION = 0.08  # of the disk radius
MAX_SPEED = 1000.0  # the fastest replay play() takes (× real time)
ROTATION_TOL = 1e-6  # a target's rotation: max |RᵀR − I| (and |last row − [0, 0, 0, 1]|)
_FAR = 1e3  # a target further than this many robot lengths from the base is not a pose (ignored / refused)


def _robot_length(robot) -> float:
    return float(sum(s.rest_length for s in robot.sections))


class ArmDrawing:
    """The scene nodes of one arm (backbone tube, actuator paths, disks, tip frame) under `root`."""

    def __init__(self, scene, model, root: str, color=BACKBONE_COLOR, opacity: float | None = None,
                 points_per_section: int = POINTS_PER_SECTION):
        self.scene, self.model, self.root = scene, model, root
        self.points_per_section = points_per_section
        robot = model.robot
        self.length = _robot_length(robot)
        q = robot.rest_lengths
        shape = arm_shape(model, q, points_per_section)
        self.shape = shape
        self._faces = tube_faces(shape.backbone.shape[0])
        self.backbone = scene.add_mesh_simple(f"{root}/backbone", tube_vertices(shape.backbone, shape.frames, shape.radii),
                                              self._faces, color=color, opacity=opacity, cast_shadow=False,
                                              receive_shadow=False)
        self._segments = [np.stack([a[:-1], a[1:]], axis=1) for a in shape.actuators]
        self._counts = [s.shape[0] for s in self._segments]
        width = max(0.15 * min(s.radius for s in robot.sections), 2e-4)
        self.actuators = scene.add_line_segments(f"{root}/actuators", np.concatenate(self._segments),
                                                 self._actuator_colors(np.zeros(model.n_actuators, bool)),
                                                 thickness=width)
        self._bind = np.zeros(model.n_actuators, bool)
        self.disks = []
        if shape.disks.shape[0]:
            v, f = cylinder_mesh()
            # a unit disk scaled per instance: each section's disks at its own DISK_RADIUS_FRACTION·d
            v = v * np.array([1.0, 1.0, DISK_THICKNESS_FRACTION])
            self.disks = scene.add_batched_meshes_simple(
                f"{root}/disks", v, f, batched_wxyzs=quaternion_wxyz(shape.disks[:, :3, :3]),
                batched_positions=shape.disks[:, :3, 3], batched_scales=shape.disk_radii.astype(np.float32),
                batched_colors=DISK_COLOR, opacity=opacity,
                cast_shadow=False, receive_shadow=False)
        self.tip = scene.add_frame(f"{root}/tip", axes_length=0.08 * self.length, axes_radius=0.006 * self.length,
                                   origin_radius=0.01 * self.length)
        self.update(q)

    def _actuator_colors(self, bind: np.ndarray) -> np.ndarray:
        parts = [np.tile(np.array(BINDING_COLOR if b else ACTUATOR_COLOR, np.uint8), (c, 2, 1))
                 for b, c in zip(bind, self._counts)]
        return np.concatenate(parts)

    def update(self, q, bind: np.ndarray | None = None):
        """Draw lengths q [m]; `bind` (n,) bool colours the actuators at a limit."""
        shape = arm_shape(self.model, q, self.points_per_section)
        self.shape = shape
        self.backbone.vertices = tube_vertices(shape.backbone, shape.frames, shape.radii).astype(np.float32)
        self.actuators.points = np.concatenate([np.stack([a[:-1], a[1:]], axis=1) for a in shape.actuators]).astype(np.float32)
        if bind is not None and not np.array_equal(bind, self._bind):
            self.actuators.colors = self._actuator_colors(bind)
            self._bind = np.array(bind)
        if self.disks:
            self.disks.batched_positions = shape.disks[:, :3, 3]
            self.disks.batched_wxyzs = quaternion_wxyz(shape.disks[:, :3, :3])
        self.tip.position = shape.tip[:3, 3]
        self.tip.wxyz = quaternion_wxyz(shape.tip[:3, :3])
        return shape

    def remove(self):
        for h in (self.backbone, self.actuators, self.tip, *([self.disks] if self.disks else [])):
            h.remove()


class Viewer:
    """A live view of `model` (a ccik Model) at http://host:port; returns at once, updated by
    `show` from the caller's loop (thread-safe). host defaults to 127.0.0.1 (this machine only);
    another address serves the view (and its controls) to every machine that can reach it.
    port=None: the first free port from 8080 up; an explicit port in use raises ViewError.
    """

    def __init__(self, model, host: str = _server.DEFAULT_HOST, port: int | None = None, *,
                 points_per_section: int = POINTS_PER_SECTION, label: str | None = None):

        if not isinstance(model, Model):
            raise ValueError(f"model must be a ccik Model (ccik.make_model), got {type(model).__name__}")
        self.host = host
        self._lock = threading.RLock()
        self._closed = False
        self._play_thread = None
        self._play_stop = threading.Event()
        self._run = None
        self.server = _server.start(host, port, label or f"ccik · {model.robot.name}")
        try:
            self._build(model, points_per_section)
        except BaseException:
            _server.stop(self.server)
            raise

    # --- construction ------------------------------------------------------------------
    def _build(self, model, points_per_section):
        s = self.server
        self.model = model
        robot = model.robot
        L = _robot_length(robot)
        self.scale = L
        s.scene.set_up_direction("+z")
        s.scene.add_grid("/ccik/grid", width=1.2 * L, height=1.2 * L, cell_size=L / 10, section_size=L / 2,
                         position=(0.0, 0.0, 0.0))
        self.base = s.scene.add_frame("/ccik/base", axes_length=0.15 * L, axes_radius=0.008 * L,
                                      origin_radius=0.015 * L)
        self.arm = ArmDrawing(s.scene, model, "/ccik/arm", points_per_section=points_per_section)
        self.compared: ArmDrawing | None = None
        self.q = robot.rest_lengths.copy()
        tip = self.arm.shape.tip
        self.gizmo = s.scene.add_transform_controls("/ccik/target", scale=0.2 * L, position=tip[:3, 3],
                                                    wxyz=quaternion_wxyz(tip[:3, :3]), depth_test=False)
        self._good_target = tip.copy()
        self.set_camera()
        self._pressure = bool(robot.has_pressure.all())
        self._length_limits, self._pressure_limits = robot.length_limits, robot.pressure_limits
        self.bars = s.gui.add_html(self._bars_html(self.q), order=1000.0)
        self.updates = 0  # scene updates sent by show() (each moves the backbone)

    def set_camera(self, position=None, look_at=None):
        """The camera new browser tabs start with (default: from the front-right, the arm in view)."""
        L = self.scale
        self.server.initial_camera.look_at = (0.0, 0.0, 0.45 * L) if look_at is None else tuple(look_at)
        self.server.initial_camera.position = (0.85 * L, -0.85 * L, 0.75 * L) if position is None else tuple(position)

    # --- the public API ----------------------------------------------------------------
    @property
    def url(self) -> str:
        return _server.url(self.server, self.host)

    @property
    def port(self) -> int:
        return self.server.get_port()

    def show(self, q) -> None:
        """Draw actuator lengths q (n,) [m] (lengths off the limits are drawn, and their bars
        flag them). Raises ValueError for non-finite or non-positive lengths."""
        q = np.array(q, dtype=float)
        if q.shape != (self.model.n_actuators,):
            raise ValueError(f"q must have shape ({self.model.n_actuators},), got {q.shape}")
        if not (np.all(np.isfinite(q)) and np.all(q > 0)):
            raise ValueError(f"q: actuator lengths must be finite and positive [m], got {q.tolist()}")
        with self._lock:
            if self._closed:
                raise RuntimeError("the viewer is closed")
            robot = self.model.robot
            p = robot.pressures_from_lengths(q, allow_outside_limits=True) if self._pressure else None
            length_bind, pressure_bind = binding(robot, q, pressures=p)
            with self.server.atomic():
                self.arm.update(q, length_bind | pressure_bind)
                html = self._bars_html(q, length_bind, pressure_bind, p)
                if html != self.bars.content:
                    self.bars.content = html
            self.q = q
            self.updates += 1

    @property
    def tip(self) -> np.ndarray:
        """The drawn tip pose (4, 4) [m], base frame."""
        return self.arm.shape.tip.copy()

    @property
    def target(self) -> np.ndarray:
        """The target gizmo's pose (4, 4) [m], base frame (drag it in the page, or set it)."""
        p = np.asarray(self.gizmo.position, dtype=float)
        w = np.asarray(self.gizmo.wxyz, dtype=float)
        n = float(np.linalg.norm(w)) if w.shape == (4,) else math.nan
        if p.shape != (3,) or not (np.all(np.isfinite(p)) and np.all(np.abs(p) < _FAR * self.scale)
                                   and math.isfinite(n) and n > 1e-6):
            # a bad pose from a tab (NaN, a zero quaternion, far off): ignored, the last good one stays
            return self._good_target.copy()
        T = np.eye(4)
        T[:3, :3] = rotation_from_wxyz(w)
        T[:3, 3] = p
        self._good_target = T
        return T.copy()

    @property
    def closed(self) -> bool:
        return self._closed

    @target.setter
    def target(self, value) -> None:
        self._check_open()
        try:
            a = np.array(value, dtype=float)
        except (TypeError, ValueError):
            raise ValueError("target must be a position (3,) or a pose (4, 4) [m] of numbers") from None
        far = _FAR * self.scale
        if a.shape == (3,):
            if not (np.all(np.isfinite(a)) and np.all(np.abs(a) <= far)):
                raise ValueError(f"target position must be finite and within {far:g} m of the base, got {a.tolist()}")
            self.gizmo.position = a
            return
        if a.shape != (4, 4) or not np.all(np.isfinite(a)):
            raise ValueError(f"target must be a position (3,) or a finite pose (4, 4) [m], got shape {a.shape}")
        R = a[:3, :3]
        dev = float(np.max(np.abs(R.T @ R - np.eye(3))))
        if not (dev <= ROTATION_TOL and np.linalg.det(R) > 0):
            raise ValueError(f"target pose: its rotation is not one (max |RᵀR − I| = {dev:.3g}, det "
                             f"{np.linalg.det(R):.3g}; needs ≤ {ROTATION_TOL:g} and det > 0)")
        if not np.allclose(a[3], [0.0, 0.0, 0.0, 1.0], atol=ROTATION_TOL):
            raise ValueError(f"target pose: its last row must be [0, 0, 0, 1], got {a[3].tolist()}")
        if not np.all(np.abs(a[:3, 3]) <= far):
            raise ValueError(f"target pose: its position must be within {far:g} m of the base, got {a[:3, 3].tolist()}")
        self.gizmo.position = a[:3, 3]
        self.gizmo.wxyz = quaternion_wxyz(R)

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("the viewer is closed")

    def set_model(self, model) -> None:
        """Draw with another forward model of the same robot (e.g. godage instead of allen)."""
        if model.n_actuators != self.model.n_actuators:
            raise ValueError("set_model needs a model of a robot with the same actuators")
        with self._lock:
            self.model = self.arm.model = model
            self.show(self.q)  # (the same robot: its limits stay)

    def compare(self, model) -> ArmDrawing:
        """Overlay a second robot (e.g. a calibrated one on the nominal), drawn translucent blue;
        `show_compared(q)` moves it (it starts at its rest lengths)."""

        if not isinstance(model, Model):
            raise ValueError(f"compare needs a ccik Model (ccik.make_model), got {type(model).__name__}")
        if model.n_actuators != self.model.n_actuators:
            raise ValueError(f"compare: {model.robot.name} has {model.n_actuators} actuators, "
                             f"{self.model.robot.name} {self.model.n_actuators}: overlaid robots need the same actuators")
        with self._lock:
            self._check_open()
            if self.compared is not None:
                self.compared.remove()
            self.compared = ArmDrawing(self.server.scene, model, "/ccik/compare", color=COMPARE_COLOR, opacity=0.55,
                                       points_per_section=self.arm.points_per_section)
            return self.compared

    def show_compared(self, q) -> None:
        self._check_open()
        if self.compared is None:
            raise RuntimeError("no compared robot: call compare(model) first")
        with self._lock:
            self.compared.update(np.asarray(q, float))

    def path(self, points, color=REFERENCE_COLOR, name: str = "reference"):
        """A polyline (N, 3) [m], e.g. a trajectory's reference path."""
        self._check_open()
        p = np.asarray(points, dtype=np.float32).reshape(-1, 3)
        if len(p) < 2:
            return None
        return self.server.scene.add_line_segments(f"/ccik/play/{name}", np.stack([p[:-1], p[1:]], 1), color,
                                                   thickness=0.004 * self.scale)

    def trail(self, points, color=(30, 160, 60)):
        """The tip's trail so far (N, 3) [m] (live runs)."""
        p = np.asarray(points, dtype=np.float32).reshape(-1, 3)
        if len(p) < 2:
            return
        seg = np.stack([p[:-1], p[1:]], 1)
        cols = np.tile(np.array(color, np.uint8), (len(seg), 2, 1))
        h = getattr(self, "_live_trail", None)
        if h is None:
            self._live_trail = self.server.scene.add_line_segments("/ccik/live/trail", seg, cols,
                                                                   thickness=0.006 * self.scale)
        else:
            h.points, h.colors = seg, cols

    def points(self, points, color=(40, 110, 200), size: float | None = None, name: str = "points"):
        """A point cloud (N, 3) [m], e.g. a workspace's reachable tips."""
        self._check_open()
        p = np.asarray(points, dtype=np.float32).reshape(-1, 3)
        return self.server.scene.add_point_cloud(f"/ccik/{name}", p, colors=color, point_size=size or 0.006 * self.scale,
                                                 point_shape="circle")

    def play(self, result, speed: float = 1.0, start: bool = True, loop: bool = True) -> Run:
        """Replay a tracking run: a TrackingResult, a Run, or the path of a run file (`ccik track
        TRAJ --out DIR` writes it into DIR/TRAJ.json). Draws the reference path, the tip trail coloured by
        its error, the obstacles, and a time slider; plays in real time × speed in a background
        thread (start=False: paused). Returns the Run; `seek(k)` shows frame k."""
        self._check_open()
        if isinstance(result, Run):
            run = result
        elif hasattr(result, "trajectory") and hasattr(result, "tip"):
            run = run_from_result(result)
        else:
            run = load_run(result)
        n = self.model.n_actuators
        if run.q.shape[1] != n:
            raise ValueError(f"the run has {run.q.shape[1]} actuators, the viewer's robot "
                             f"{self.model.robot.name} has {n}")
        if not (isinstance(speed, (int, float)) and math.isfinite(speed) and 0 < speed <= MAX_SPEED):
            raise ValueError(f"speed must be a number within (0, {MAX_SPEED:g}], got {speed!r}")
        self.stop_playback()
        s = self.server
        with self._lock:
            if getattr(self, "_live_trail", None) is not None:  # a streamed run's trail: the replay draws its own
                self._live_trail.remove()
                self._live_trail = None
            self._run = run
            self._play_speed = float(speed)
            self._play_loop = loop
            scene = s.scene
            ref = run.reference
            if len(ref) > 1:
                scene.add_line_segments("/ccik/play/reference", np.stack([ref[:-1], ref[1:]], 1).astype(np.float32),
                                        REFERENCE_COLOR, thickness=0.004 * self.scale)
            seg = np.stack([run.tip[:-1], run.tip[1:]], 1) if len(run.tip) > 1 else np.zeros((0, 2, 3))
            self._trail_segments = seg.astype(np.float32)
            self._trail_colors = np.repeat(error_colors(run.error[1:], run.error.max())[:, None, :], 2, axis=1) \
                if len(seg) else np.zeros((0, 2, 3), np.uint8)
            self._trail = None
            for i, o in enumerate(run.obstacles):
                scene.add_icosphere(f"/ccik/play/obstacle{i}", radius=o.radius, color=(200, 60, 60), opacity=0.45,
                                    position=tuple(o.center))
            gui = s.gui
            if getattr(self, "_play_gui", None):
                for h in self._play_gui:
                    h.remove()
            folder = gui.add_folder("Playback", order=10.0)
            with folder:
                self.time_slider = gui.add_slider("time [s]", min=float(run.t[0]), max=float(run.t[-1]) + 1e-9,
                                                  step=run.dt, initial_value=float(run.t[0]))
                self.playing = gui.add_checkbox("playing", initial_value=start)
                self.play_info = gui.add_markdown(f"run **{run.trajectory}**, {run.frames} frames; "
                                                  f"max error {run.error.max() * 1e3:.3g} mm (trail: green 0 → red max)")
            self._play_gui = (folder,)
            self._frame = -1

            @self.time_slider.on_update
            def _(_event):
                if not self._seeking:
                    k = int(round((self.time_slider.value - run.t[0]) / run.dt))
                    self.seek(k)

            self._seeking = False
            self.seek(0)
        self._play_stop.clear()
        self._play_thread = threading.Thread(target=self._play_loop_run, name="ccik-view-play", daemon=True)
        self._play_thread.start()
        return run

    def seek(self, k: int) -> None:
        """Show frame k of the run being played: its lengths q[k], and the trail up to it."""
        run = self._run
        self._check_open()
        if run is None:
            raise RuntimeError("nothing is being played: call play() first")
        try:
            kf = float(k)
        except (TypeError, ValueError):
            raise ValueError(f"seek needs a frame number, got {k!r}") from None
        if not math.isfinite(kf):
            raise ValueError(f"seek needs a finite frame number, got {k!r}")
        k = int(min(max(kf, 0), run.frames - 1))
        with self._lock:
            self.show(run.q[k])
            if self.compared is not None:
                self.compared.update(run.q[k])
            self._frame = k
            if k > 0 and len(self._trail_segments):
                pts, cols = self._trail_segments[:k], self._trail_colors[:k]
                if self._trail is None:
                    self._trail = self.server.scene.add_line_segments("/ccik/play/trail", pts, cols,
                                                                      thickness=0.006 * self.scale)
                else:
                    self._trail.points, self._trail.colors = pts, cols
            self._seeking = True
            try:
                self.time_slider.value = float(run.t[k])
            finally:
                self._seeking = False

    @property
    def frame(self) -> int:
        """The run's frame on show (-1: none)."""
        return getattr(self, "_frame", -1)

    def _play_loop_run(self):
        run = self._run
        t0, k0 = time.monotonic(), max(self.frame, 0)
        while not self._play_stop.wait(1 / 60):
            if not self.playing.value:
                t0, k0 = time.monotonic(), max(self.frame, 0)
                continue
            k = k0 + int((time.monotonic() - t0) * self._play_speed / run.dt)
            if k >= run.frames:
                if not self._play_loop:
                    self.seek(run.frames - 1)
                    self.playing.value = False
                    continue
                t0, k0, k = time.monotonic(), 0, 0
            if k != self.frame:
                try:
                    self.seek(k)
                except RuntimeError:  # closed meanwhile
                    return

    def stop_playback(self):
        self._play_stop.set()
        t = self._play_thread
        if t is not None and t is not threading.current_thread():
            t.join(timeout=2.0)
        self._play_thread = None

    def wait_for_client(self, timeout: float) -> bool:
        """Wait until a browser tab is connected (True) or `timeout` [s] passes (False)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.server.get_clients():
                return True
            time.sleep(0.05)
        return bool(self.server.get_clients())

    def close(self) -> None:
        """Stop the playback and the server (idempotent)."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        self.stop_playback()
        _server.stop(self.server)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # --- the bars ----------------------------------------------------------------------
    def _bars_html(self, q, length_bind=None, pressure_bind=None, pressures=None) -> str:
        robot = self.model.robot
        n = robot.n_actuators
        length_bind = np.zeros(n, bool) if length_bind is None else length_bind
        pressure_bind = np.zeros(n, bool) if pressure_bind is None else pressure_bind
        b = self._length_limits
        rows = ["<div style='font: 11px monospace'>"]
        rows.append(f"<b>actuator lengths [mm]</b>: bar from the lower to the upper limit "
                    f"({b[0, 0] * 1e3:.4g}–{b[0, 1] * 1e3:.4g} for l1); red: at a limit")
        for j in range(n):
            rows.append(_bar(f"l{j + 1}", q[j] * 1e3, b[j, 0] * 1e3, b[j, 1] * 1e3, length_bind[j]))
        if robot.has_pressure.all():

            f = PRESSURE_UNITS[robot.pressure_unit]
            p = (robot.pressures_from_lengths(q, allow_outside_limits=True) if pressures is None else pressures) / f
            pl = self._pressure_limits / f
            rows.append(f"<b>pressures [{robot.pressure_unit}]</b> ({pl[0, 0]:.4g}–{pl[0, 1]:.4g} for p1)")
            for j in range(n):
                rows.append(_bar(f"p{j + 1}", p[j], pl[j, 0], pl[j, 1], pressure_bind[j]))
        rows.append("</div>")
        return "".join(rows)


def _bar(label: str, value: float, lo: float, hi: float, bind: bool) -> str:
    frac = 0.0 if not hi > lo else min(max((value - lo) / (hi - lo), 0.0), 1.0)
    # a binding limit: the whole track turns red (a bar at its lower limit has no fill to colour)
    color, track, text = ("#dc1414", "#f3b4b4", "#c00000") if bind else ("#5577aa", "#ddd", "inherit")
    weight = "bold" if bind else "normal"
    return (f"<div style='display:flex;align-items:center;gap:4px;font-weight:{weight};color:{text}'>"
            f"<span style='width:2.2em'>{label}</span>"
            f"<span style='flex:1;height:8px;background:{track};position:relative'>"
            f"<span style='position:absolute;left:0;top:0;bottom:0;width:{100 * frac:.1f}%;background:{color}'></span>"
            f"</span><span style='width:4.5em;text-align:right;white-space:nowrap' title='limits [{lo:.6g}, {hi:.6g}]'>"
            f"{value:.4g}</span></div>")


def error_colors(error: np.ndarray, largest: float) -> np.ndarray:
    """(N, 3) uint8 colours of errors [m]: green at 0, yellow at half of `largest`, red at it."""
    x = np.clip(np.asarray(error, float) / largest, 0.0, 1.0) if largest > 0 else np.zeros(len(error))
    r = np.clip(2 * x, 0, 1)
    g = np.clip(2 * (1 - x), 0, 1)
    return (np.stack([r, g, np.zeros_like(x)], axis=1) * 200 + 30).astype(np.uint8)
