"""`track`: run a controller along a trajectory against a plant, and `TrackingResult`.

Loop, for t_k = k·dt, k = 0..N−1: the plant's tip pose at q_k is the measurement; the controller
steps from q_k towards trajectory.reference(t_k) (with the measured pose as feedback when
`tip_feedback`); the plant's actuators then reach q_{k+1} = step.q_next exactly.
Errors are the *plant's* tip against the reference at t_k, i.e. what a tip tracker would see.

The measurement fed back (`plant_feedback`): for a position trajectory only the plant's tip
position (the controller's position error uses nothing else; a plant's rotation need not be a
rotation: a truncated Godage series is off by up to ~0.05); for a pose trajectory its pose with
the rotation re-orthonormalised (ccik.ik.nearest_rotation), the largest |RᵀR − I| seen reported in
the summary as plant_rotation_deviation.
"""

from __future__ import annotations

import math
import re
import sys
import time
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import numpy as np

from ..ik.targets import nearest_rotation
from ..inputs import positive_number
from ..model import Model
from ..outputs import save_figure
from ..units import PRESSURE_UNITS
from .controller import ResolvedRateController
from .obstacle_plot import draw_backbones, draw_obstacles, plot_clearance, scene_points
from .obstacle_scene import CLEARANCE_POINTS, CLEARANCE_TOL, ObstacleScene
from .reference import Reference, orientation_error, so3_log
from .trajectory import Trajectory

VIOLATION_TOL = 1e-9  # [m] for lengths, [Pa] for pressures (SI units, absolute)
# Default thresholds scale with the robot's length L (sum of the sections' rest lengths [m]):
ERROR_THRESHOLD_REL = 1e-2  # error threshold = 1e-2·L (10 mm on a 1 m arm, 1.5 mm on a 15 cm one)
REACH_TOL_REL = 1e-3  # reach tolerance = 1e-3·L
ORIENTATION_THRESHOLD = 0.05  # [rad] (~2.9°): pose runs fail above this orientation error after the transient
REACH_ORIENTATION_TOL = 0.01  # [rad]: a pose farther than this (in orientation) from the reachable set is out of reach
ERROR_THRESHOLD = 5e-3  # [m] (kept for callers; the default is ERROR_THRESHOLD_REL·L)
REACH_TOL = 1e-3  # [m] (kept for callers; the default is REACH_TOL_REL·L)
FALLBACK = ("model_error", "infeasible", "error")  # step statuses that fail a run
UNSOLVED = ("inaccurate", "max_iter")  # QP not solved to optimality (iterate projected)
UNSOLVED_FRACTION = 0.01  # a run fails if more than 1 % of its steps are UNSOLVED
MAX_STEPS = 10**7  # track refuses longer runs (memory ~ 200 bytes·n per step, and time)
_OBSTACLE_LABEL = re.compile(r"obstacle (\d+)\b")  # a step's `limited` label of ObstacleAvoidance's row


def robot_length(robot) -> float:
    """Sum of the sections' rest lengths [m]: the scale for the default thresholds."""
    return float(sum(s.rest_length for s in robot.sections))


def default_error_threshold(robot) -> float:
    """ERROR_THRESHOLD_REL·robot_length [m]."""
    return ERROR_THRESHOLD_REL * robot_length(robot)


def default_reach_tol(robot) -> float:
    """REACH_TOL_REL·robot_length [m]."""
    return REACH_TOL_REL * robot_length(robot)


class UnreachableTrajectoryError(ValueError):
    """Some points of the trajectory lie outside the robot's reach (found by IK before the run)."""


def limit_violations(robot, Q: np.ndarray, dt: float) -> dict:
    """Largest violation of each robot limit over the length sequence Q (N+1, n) [m]: lengths,
    pressures, length rate, pressure rate, inextensible sums. 0 means none. Computed from the
    robot description alone (not from the controller's limit objects)."""
    b = robot.length_limits
    out = {"length": float(max(0.0, np.max(b[:, 0] - Q), np.max(Q - b[:, 1])))}
    dQ = np.diff(Q, axis=0)
    out["length_rate"] = float(max(0.0, np.max(np.abs(dQ) - robot.length_rate_limits * dt))) if len(dQ) else 0.0
    if robot.has_pressure.all():
        P = np.array([robot.pressures_from_lengths(q, allow_outside_limits=True) for q in Q])
        pl = robot.pressure_limits
        out["pressure"] = float(max(0.0, np.max(pl[:, 0] - P), np.max(P - pl[:, 1])))
        rate = robot.pressure_rate_limits * dt
        out["pressure_rate"] = float(max(0.0, np.max(np.abs(np.diff(P, axis=0)) - rate))) if len(dQ) else 0.0
    S, rhs = robot.sum_constraints()
    out["sum"] = float(np.max(np.abs(Q @ S.T - rhs))) if S.shape[0] else 0.0
    return out


@dataclass
class TrackingResult:
    """Time series of one tracking run (N steps). Units SI; pressures [Pa]."""

    robot: object
    trajectory: Trajectory
    dt: float
    t: np.ndarray  # (N,) [s]
    q: np.ndarray  # (N+1, n) [m]: q[k] the state at t_k, q[N] the last command
    pressures: np.ndarray | None  # (N+1, n) [Pa]
    tip: np.ndarray  # (N, 3) plant tip [m]
    reference: np.ndarray  # (N, 3) [m]
    error: np.ndarray  # (N,) position error [m]
    orientation_error: np.ndarray | None  # (N,) [rad]
    length_margin: np.ndarray  # (N+1,) min over actuators of distance to the length bounds [m]
    pressure_margin: np.ndarray | None  # (N+1,) same for pressures [Pa]
    rate_margin: np.ndarray  # (N,) min over actuators of (rate·dt − |δq|) / (rate·dt) (1 = idle, 0 = at limit)
    pressure_rate_margin: np.ndarray | None  # (N,) same for pressures
    solve_times: np.ndarray  # (N,) [s]
    step_times: np.ndarray  # (N,) [s], whole controller step
    iterations: np.ndarray  # (N,)
    statuses: list
    settle_steps: int = 0
    controller_model: str = ""
    plant_model: str = ""
    violations: dict = field(default_factory=dict)
    error_threshold: float = ERROR_THRESHOLD  # [m], for ok / verdict
    orientation_threshold: float = ORIENTATION_THRESHOLD  # [rad], for ok / verdict (pose runs)
    singular_model: bool = False  # the controller's model is singular when straight (Jones, W–F)
    _transient: float = 1.0  # [s], for ok / verdict (track's `transient`)
    posture_skipped: np.ndarray | None = None  # (N,) bool: the step's posture stage was not applied
    plant_rotation_deviation: float = 0.0  # max over the run of |RᵀR − I| of the plant's tip rotation
    obstacles: ObstacleScene | None = None  # the run's obstacles (None: none)
    clearance: np.ndarray | None = None  # (N+1, count) [m]: q[k]'s distance to each obstacle at t_k (sampled)
    obstacle_limited: np.ndarray | None = None  # (N, count) bool: an obstacle's row active in step k
    snapshots: np.ndarray | None = None  # (S,) step indices of the backbone snapshots drawn by plot()
    snapshot_backbones: np.ndarray | None = None  # (S, M, 3) [m] the backbone at q[k] (as the clearance)

    def summary(self, transient: float = 1.0, tol: float = VIOLATION_TOL) -> dict:
        """RMS and max position error after `transient` [s], limit violations (> tol), how
        often pressure limits were active, status counts and solve-time percentiles [s]."""
        after = self.t >= transient - 1e-12
        if not after.any():
            raise ValueError(f"transient {transient:g} s is not shorter than the run "
                             f"({self.t.size * self.dt:g} s): no steps left for the error statistics")
        e = self.error[after]
        out = {
            "trajectory": self.trajectory.name, "steps": int(self.t.size), "dt": self.dt,
            "controller_model": self.controller_model, "plant_model": self.plant_model,
            "transient_s": transient,
            "rms_error_m": float(np.sqrt(np.mean(e**2))), "max_error_m": float(np.max(e)),
            "max_error_all_m": float(np.max(self.error)),
            "violations": {k: float(v) for k, v in self.violations.items()},
            "violation_count": int(sum(v > tol for v in self.violations.values())),
            "tolerance": tol,
        }
        if self.orientation_error is not None:
            o = self.orientation_error[after] if after.any() else self.orientation_error
            out["rms_orientation_error_rad"] = float(np.sqrt(np.mean(o**2)))
            out["max_orientation_error_rad"] = float(np.max(o))
        if self.pressure_margin is not None:
            span = np.min(np.diff(self.robot.pressure_limits, axis=1))
            active = self.pressure_margin[:-1] <= 1e-6 * span
            out["pressure_limit_active_fraction"] = float(np.mean(active))
        out["rate_limit_active_fraction"] = float(np.mean(self.rate_margin <= 1e-9))
        if self.pressure_rate_margin is not None:
            out["pressure_rate_limit_active_fraction"] = float(np.mean(self.pressure_rate_margin <= 1e-9))
        counts: dict = {}
        for s in self.statuses:
            counts[s] = counts.get(s, 0) + 1
        out["statuses"] = counts
        out["unsolved_steps"] = int(sum(counts.get(k, 0) for k in UNSOLVED))
        out["posture_skipped_steps"] = int(sum(self.posture_skipped)) if self.posture_skipped is not None else 0
        st = self.solve_times
        out["solve_time_s"] = {"median": float(np.median(st)), "p99": float(np.percentile(st, 99)),
                               "max": float(np.max(st))}
        sp = self.step_times
        out["step_time_s"] = {"median": float(np.median(sp)), "p99": float(np.percentile(sp, 99)),
                              "max": float(np.max(sp))}
        out["iterations"] = {"median": float(np.median(self.iterations)), "max": int(np.max(self.iterations))}
        out["settle_steps"] = self.settle_steps
        # how far the plant's tip "rotation" was from a rotation (max |RᵀR − I|); pose runs fed
        # back its nearest rotation, position runs its position only
        out["plant_rotation_deviation"] = float(self.plant_rotation_deviation)
        out["plant_rotation_reorthonormalised"] = bool(self.trajectory.is_pose and self.plant_rotation_deviation > 0)
        if self.obstacles is not None:
            out["obstacles"] = self.obstacle_summary()
        ok, verdict = self._verdict(out)
        out["ok"], out["verdict"] = ok, verdict
        return out

    def obstacle_summary(self) -> dict:
        """Clearance over the whole run (the start and every commanded state q[1..N]) measured
        on CLEARANCE_POINTS backbone samples per section, per obstacle and overall [m]; steps
        where an obstacle's row was active; states closer than min_distance − CLEARANCE_TOL."""
        sc, C = self.obstacles, self.clearance
        tq = np.arange(C.shape[0]) * self.dt
        per = []
        for j, label in enumerate(sc.labels):
            k = int(np.argmin(C[:, j]))
            per.append({"label": label, "min_clearance_m": float(C[k, j]), "t_s": float(tq[k]),
                        "limited_steps": int(self.obstacle_limited[:, j].sum())})
        worst = C.min(axis=1) if C.shape[1] else np.full(C.shape[0], np.inf)
        k = int(np.argmin(worst))
        bad = worst < sc.min_distance - CLEARANCE_TOL
        return {"source": sc.source, "count": sc.count, "moving": sc.moving, "min_distance_m": sc.min_distance,
                "gain": sc.gain, "sample_points_per_section": CLEARANCE_POINTS, "tolerance_m": CLEARANCE_TOL,
                "min_clearance_m": float(worst[k]), "min_clearance_t_s": float(tq[k]),
                "start_clearance_m": float(worst[0]),
                "limited_steps": int(self.obstacle_limited.any(axis=1).sum()),
                "violating_states": int(bad.sum()),
                "first_violation_t_s": float(tq[int(np.argmax(bad))]) if bad.any() else None,
                "per_obstacle": per}

    def _verdict(self, s: dict) -> tuple[bool, str]:
        n = int(self.t.size)
        counts = s["statuses"]
        reasons = []
        for st in FALLBACK:
            k = counts.get(st, 0)
            if not k:
                continue
            why = f"{k} of {n} steps {st}"
            if st == "model_error" and getattr(self, "singular_model", False):
                name = self.controller_model.split()[0]
                why = (f"{name} is singular at the straight start ({why}); use --model allen or godage"
                       if k == n else f"{name} was singular ({why}); use --model allen or godage")
            reasons.append(why)
        unsolved = s.get("unsolved_steps", 0)
        if unsolved > UNSOLVED_FRACTION * n:
            parts = ", ".join(f"{counts[k]} {k}" for k in UNSOLVED if counts.get(k))
            reasons.append(f"{unsolved} of {n} steps not solved by the QP ({parts}; more than "
                           f"{UNSOLVED_FRACTION:.0%} of the steps)")
        if s["violation_count"]:
            worst = max(s["violations"], key=s["violations"].get)
            reasons.append(f"{s['violation_count']} limit(s) violated (largest: {worst} {s['violations'][worst]:.3g})")
        thr = self.error_threshold
        if not s["max_error_m"] <= thr:
            reasons.append(f"tip error after {s['transient_s']:g} s up to {s['max_error_m'] * 1e3:.3g} mm "
                           f"(RMS {s['rms_error_m'] * 1e3:.3g} mm) > threshold {thr * 1e3:g} mm")
        ob = s.get("obstacles")
        if ob and ob["violating_states"]:
            reasons.append(f"{ob['violating_states']} of {n + 1} states closer than min_distance "
                           f"{ob['min_distance_m'] * 1e3:g} mm − {ob['tolerance_m']:g} m to an obstacle (closest "
                           f"{ob['min_clearance_m'] * 1e3:.4g} mm at t = {ob['min_clearance_t_s']:g} s)")
        othr = self.orientation_threshold
        if "max_orientation_error_rad" in s and not s["max_orientation_error_rad"] <= othr:
            reasons.append(f"orientation error after {s['transient_s']:g} s up to "
                           f"{math.degrees(s['max_orientation_error_rad']):.3g}° > threshold {math.degrees(othr):.3g}°")
        if reasons:
            return False, "; ".join(reasons)
        extra = f", {unsolved} unsolved step(s)" if unsolved else ""
        if s.get("posture_skipped_steps"):
            extra += f", posture stage skipped on {s['posture_skipped_steps']} step(s)"
        orient = (f", orientation max {math.degrees(s['max_orientation_error_rad']):.3g}°"
                  if "max_orientation_error_rad" in s else "")
        if ob:
            extra += (f"; clearance ≥ {ob['min_clearance_m'] * 1e3:.4g} mm (min_distance {ob['min_distance_m'] * 1e3:g} mm), "
                      f"obstacle rows active on {ob['limited_steps']} step(s)")
        return True, (f"ok: RMS {s['rms_error_m'] * 1e6:.3g} µm, max {s['max_error_m'] * 1e6:.3g} µm{orient} after "
                      f"{s['transient_s']:g} s; no fallback step, no limit violation{extra}")

    @property
    def ok(self) -> bool:
        """The run succeeded: no fallback step (model_error, infeasible, error), at most 1 %
        (UNSOLVED_FRACTION) of the steps "inaccurate"/"max_iter", no limit violation (> 1e-9),
        tip error after the transient (default 1 s) ≤ error_threshold (default 1e-2 × the
        robot's length) and, for pose runs, orientation error ≤ orientation_threshold (default
        0.05 rad). See `verdict`."""
        return self._verdict(self.summary(self._transient))[0]

    @property
    def verdict(self) -> str:
        """One line: why the run failed, or its error figures (with `ok`)."""
        return self._verdict(self.summary(self._transient))[1]

    def plot(self, path, transient: float = 1.0, overwrite: bool = False) -> str:
        """PNG: tip path against the reference (3D), position error over time, pressures with
        their limits (or actuator lengths for robots without pressure). Returns the path.
        Refuses (FileExistsError) to replace an existing file unless overwrite=True; the file is
        written new and renamed into place. matplotlib's global state (pyplot, the backend) is
        left alone."""
        from matplotlib.backends.backend_agg import FigureCanvasAgg  # optional: the report extra
        from matplotlib.figure import Figure

        path = Path(path)
        if (path.exists() or path.is_symlink()) and not overwrite:  # before drawing, not after
            raise FileExistsError(f"{path} exists; pass overwrite=True to replace it")
        scene = self.obstacles is not None
        # with obstacles: the scene (backbone, obstacles) and the clearance panel, 2 × 2
        fig = Figure(figsize=(15, 10.5) if scene else (15, 4.8))
        FigureCanvasAgg(fig)
        grid, at = ((2, 2), {"path": 1, "clearance": 2, "error": 3, "actuators": 4}) if scene else \
            ((1, 3), {"path": 1, "error": 2, "actuators": 3})
        mm = 1e3
        self._plot_path(fig.add_subplot(*grid, at["path"], projection="3d"), scene, mm)
        if scene:
            plot_clearance(fig.add_subplot(*grid, at["clearance"]), self, mm)
        s = self.summary(transient)
        self._plot_errors(fig.add_subplot(*grid, at["error"]), transient, s)
        self._plot_actuators(fig.add_subplot(*grid, at["actuators"]))
        fig.suptitle(f"robot {self.robot.name}: controller {self.controller_model}, plant {self.plant_model}, "
                     f"dt = {self.dt * 1e3:g} ms; limit violations (> 1e-9): {s['violation_count']}", fontsize=10)
        fig.tight_layout()
        return str(save_figure(fig, path, overwrite=overwrite, dpi=110))

    def _plot_path(self, ax, scene: bool, mm: float) -> None:
        """The tip path against the reference on equal axes [mm]; with obstacles, the backbone
        snapshots and the obstacles at the closest approach."""
        ax.plot(*(self.reference.T * mm), "k--", lw=1.2, label="reference")
        ax.plot(*(self.tip.T * mm), "C0", lw=1.0, label="plant tip")
        # Equal scales on all three axes: otherwise a planar path's micrometre-level height error
        # is stretched to fill the box and looks like large excursions.
        pts = np.vstack([self.reference, self.tip]) * mm
        if scene:
            pts = np.vstack([pts, self.snapshot_backbones.reshape(-1, 3) * mm, scene_points(self.obstacles) * mm])
            draw_backbones(ax, self.snapshot_backbones, self.snapshots * self.dt, mm)
        centre = 0.5 * (pts.max(axis=0) + pts.min(axis=0))
        half = 0.5 * max(float(np.ptp(pts, axis=0).max()), 1.0)

        def equal_box():
            ax.set_xlim(centre[0] - half, centre[0] + half)
            ax.set_ylim(centre[1] - half, centre[1] + half)
            ax.set_zlim(centre[2] - half, centre[2] + half)

        equal_box()
        ax.set_box_aspect((1, 1, 1))
        if scene:
            k = int(np.argmin(self.clearance.min(axis=1))) if self.clearance.shape[1] else 0
            draw_obstacles(ax, self.obstacles, k * self.dt, centre, half, mm)
            equal_box()  # a plane's patch must not widen the box
        ax.set_xlabel("x [mm]"); ax.set_ylabel("y [mm]"); ax.set_zlabel("z [mm]")
        ax.set_title(f"{self.trajectory.name}: tip path (equal axes)" + (
            f"\nbackbone at {len(self.snapshots)} times, obstacles at t = {k * self.dt:g} s (closest approach)"
            if scene else ""), fontsize=9 if scene else None)
        ax.legend(loc="upper left", fontsize=6 if scene else 8)

    def _plot_errors(self, ax2, transient: float, s: dict) -> None:
        """Position error [µm] (and orientation error [mrad] on a twin axis) over time."""
        ax2.semilogy(self.t, np.maximum(self.error, 1e-12) * 1e6, "C0", lw=1, label="position error")
        ax2.axvline(transient, color="0.6", ls=":", lw=1, label=f"end of transient ({transient:g} s)")
        title = f"position error: RMS {s['rms_error_m'] * 1e6:.2f} µm, max {s['max_error_m'] * 1e6:.2f} µm (t ≥ {transient:g} s)"
        ax2.set_xlabel("t [s]"); ax2.set_ylabel("|p_ref − p| [µm]")
        ax2.grid(True, which="both", alpha=0.3)
        handles, labels = ax2.get_legend_handles_labels()
        if self.orientation_error is not None:
            ax2b = ax2.twinx()
            ax2b.semilogy(self.t, np.maximum(self.orientation_error, 1e-12) * 1e3, "C3", lw=1,
                          label="orientation error")
            ax2b.set_ylabel("|log(R_ref Rᵀ)| [mrad]", color="C3")
            title += f"\norientation error: RMS {s['rms_orientation_error_rad'] * 1e3:.3g} mrad"
            h2, l2 = ax2b.get_legend_handles_labels()
            handles, labels = handles + h2, labels + l2
        ax2.legend(handles, labels, fontsize=7, loc="upper right")
        ax2.set_title(title, fontsize=9)

    def _plot_actuators(self, ax3) -> None:
        """Pressures (or actuator lengths [mm]) over time, their limits dashed underneath."""
        import matplotlib  # optional: the report extra

        tq = np.append(self.t, self.t[-1] + self.dt)
        n_lines = self.q.shape[1]
        # Distinct colours for any number of actuators (the default cycle repeats after 10).
        cmap = matplotlib.colormaps["tab10" if n_lines <= 10 else "tab20" if n_lines <= 20 else "turbo"]
        colours = [cmap(i) for i in range(n_lines)] if n_lines <= 20 else [cmap(x) for x in np.linspace(0, 1, n_lines)]
        if self.pressures is not None:
            unit = self.robot.pressure_unit
            f = PRESSURE_UNITS.get(unit, 1.0)
            for v in np.unique(self.robot.pressure_limits):  # under the data: a pressure resting on a limit stays visible
                ax3.axhline(v / f, color="r", ls="--", lw=0.8, alpha=0.6, zorder=1)
            for i in range(self.pressures.shape[1]):
                ax3.plot(tq, self.pressures[:, i] / f, lw=1.2, color=colours[i], label=f"p{i + 1}", zorder=3)
            ax3.set_ylabel(f"pressure [{unit}]")
            ax3.set_title("pressures (limits dashed, drawn underneath)", fontsize=9)
        else:
            for v in np.unique(self.robot.length_limits):
                ax3.axhline(v * 1e3, color="r", ls="--", lw=0.8, alpha=0.6, zorder=1)
            for i in range(self.q.shape[1]):
                ax3.plot(tq, self.q[:, i] * 1e3, lw=1.2, color=colours[i], label=f"l{i + 1}", zorder=3)
            ax3.set_ylabel("actuator length [mm]")
            ax3.set_title("actuator lengths (limits dashed, drawn underneath)", fontsize=9)
        ax3.margins(y=0.06)
        ax3.set_xlabel("t [s]")
        ax3.legend(fontsize=6, ncol=3, loc="best")


def plant_feedback(T: np.ndarray, pose: bool) -> tuple[np.ndarray, float]:
    """(measurement, deviation): the plant's tip pose T (4, 4) as fed back to the controller, and
    max |RᵀR − I| of its rotation part. pose False: T's position with an identity rotation (a
    position reference reads only the position); pose True: R replaced by its nearest rotation
    (ValueError if det R ≤ 0: no rotation is near it)."""
    R = T[:3, :3]
    dev = float(np.abs(R.T @ R - np.eye(3)).max())
    M = np.eye(4)
    M[:3, 3] = T[:3, 3]
    if pose:
        if not np.linalg.det(R) > 0:
            raise ValueError(f"the plant's tip rotation is not near a rotation (det {np.linalg.det(R):.3g} ≤ 0, "
                             f"max |RᵀR − I| = {dev:.3g}); a truncated plant model is too coarse here")
        M[:3, :3] = nearest_rotation(R) if dev > 0 else R
    return M, dev


def _plant_fk(plant):
    """The plant's q -> tip pose. A ccik Model is evaluated wherever the controller's q lies: a
    plant of other geometry may have other limits, and the plant is the world, not a check. Any
    other object with fk(q) is called as it is."""
    if isinstance(plant, Model):
        return partial(plant.fk, allow_outside_limits=True)
    return plant.fk


def _settle(controller, plant_fk, ref: Reference, q, feedback: bool, max_steps: int, tol: float):
    """Run the controller on a static reference until the plant tip is within tol [m]."""
    static = Reference(ref.position, ref.orientation)
    pose = ref.orientation is not None
    for k in range(max_steps):
        T = plant_feedback(plant_fk(q), pose)[0]
        err = float(np.linalg.norm(ref.position - T[:3, 3]))
        if ref.orientation is not None:
            err = max(err, 0.1 * float(np.linalg.norm(orientation_error(ref.orientation, T[:3, :3]))))
        if err <= tol:
            return q, k
        q = controller.step(q, static, tip_pose=T if feedback else None).q_next
    return q, max_steps


def _secant(trajectory: Trajectory, ref: Reference, t: float, dt: float) -> Reference:
    nxt = trajectory.reference(min(t + dt, trajectory.duration))
    h = min(t + dt, trajectory.duration) - t
    if h <= 0:
        return Reference(ref.position, ref.orientation, np.zeros(3), None if ref.orientation is None else np.zeros(3))
    v = (nxt.position - ref.position) / h
    w = None if ref.orientation is None else so3_log(nxt.orientation @ ref.orientation.T) / h
    return Reference(ref.position, ref.orientation, v, w)


def check_reach(model, trajectory: Trajectory, points: int = 5, tol: float | None = None,
                orientation_tol: float = REACH_ORIENTATION_TOL) -> list:
    """IK at `points` times spread over the trajectory (the pose for pose trajectories, else the
    position); returns [(t [s], reference point (3,) [m], distance [m] to the nearest reachable
    point)] for the points farther than tol [m] (default REACH_TOL_REL × the robot's length), or,
    for pose trajectories, whose best orientation is farther than orientation_tol [rad] (the
    distance is then reported as the position distance of that IK answer; see
    `check_reach_details` for the orientation). Empty: every checked point is reachable."""
    return [b[:3] for b in check_reach_details(model, trajectory, points, tol, orientation_tol)]


def check_reach_details(model, trajectory: Trajectory, points: int = 5, tol: float | None = None,
                        orientation_tol: float = REACH_ORIENTATION_TOL) -> list:
    """As check_reach, with a 4th entry per point: the orientation distance [rad] (0 for
    position trajectories)."""
    from ..ik import solve_ik

    tol = default_reach_tol(model.robot) if tol is None else positive_number("reach tolerance", tol, unit="m")
    bad = []
    for t in np.linspace(0.0, trajectory.duration, points):
        ref = trajectory.reference(float(t))
        p = ref.position
        if not np.all(np.isfinite(p)):
            bad.append((float(t), p, math.inf, math.inf))
            continue
        if ref.orientation is not None:
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = ref.orientation, p
            r = solve_ik(model, T, restarts=3, time_limit=0.5)
            F = model.fk(r.q)
            d = float(np.linalg.norm(F[:3, 3] - p))
            o = float(np.linalg.norm(orientation_error(ref.orientation, F[:3, :3])))
            if d > tol or o > orientation_tol:
                bad.append((float(t), p, d, o))
            continue
        r = solve_ik(model, p, restarts=3, time_limit=0.5)
        d = float(np.linalg.norm(model.fk(r.q)[:3, 3] - p))
        if d > tol:
            bad.append((float(t), p, d, 0.0))
    return bad


def _rate_margin(rates: np.ndarray, dQ: np.ndarray) -> np.ndarray:
    """min over actuators with a finite rate limit of (rate·dt − |δ|)/(rate·dt); 1 (idle) when no
    actuator has a finite limit. Infinite limits never bind, so they are skipped."""
    finite = np.isfinite(rates) & (rates > 0)
    if not finite.any():
        return np.ones(dQ.shape[0])
    r = rates[finite]
    return np.min((r - dQ[:, finite]) / r, axis=1)


def track(model, trajectory: Trajectory, controller: ResolvedRateController, plant=None, *,
          q0=None, settle: bool = True, settle_steps: int = 3000, tip_feedback: bool = True,
          progress: bool = False, check_reachable: bool = True, transient: float = 1.0,
          error_threshold: float | None = None, orientation_threshold: float = ORIENTATION_THRESHOLD,
          reach_tol: float | None = None, feedforward: str = "secant", obstacles: ObstacleScene | None = None,
          obstacle_limit=None) -> TrackingResult:
    """Track `trajectory` with `controller` (built on `model`) on `plant` (default: model).

    q0: initial actuator lengths [m] (default: rest lengths). settle: first run the controller on
    the trajectory's start point (static, at most `settle_steps` steps, not recorded) so that the
    run starts on the path. tip_feedback: the controller's error uses the plant's measured tip
    pose (a tip tracker); False: lengths only (the controller's own FK), so a model mismatch
    shows up as error. progress: print a progress line to stderr every 10 %.
    feedforward: "secant" (default): the reference's feed-forward velocity is the step's exact
    displacement (p(t + dt) − p(t))/dt (and log(R(t + dt)·R(t)ᵀ)/dt), since the command is reached
    at t + dt; "tangent": the trajectory's instantaneous velocity, which leaves a chord error
    ½·|a|·dt² per step (a: the path's acceleration; 6 µm for 5 cm/s on a 2 cm circle at 10 ms).
    check_reachable: before the run, IK at 5 points of the trajectory (check_reach; the pose for
    pose trajectories); raises UnreachableTrajectoryError if one lies more than reach_tol [m]
    (default 1e-3 × the robot's length L = sum of rest lengths) or, for poses, more than 0.01 rad
    outside the robot's reach.
    transient [s] (≥ 0, shorter than the run), error_threshold [m] (default 1e-2 × L),
    orientation_threshold [rad] (default 0.05, pose runs): what TrackingResult.ok / verdict judge
    (the run fails on any fallback step, more than 1 % unsolved steps, a limit violation, or an
    error above a threshold after the transient). Runs of more than MAX_STEPS = 10⁷ steps
    (duration/dt) are refused with a ValueError.
    obstacles: an ObstacleScene whose clearance is measured at every state q_k (at t_k, on
    CLEARANCE_POINTS backbone samples per section of the plant when it is a ccik Model, else of
    `model`); the run fails if one is closer than min_distance − CLEARANCE_TOL. obstacle_limit:
    the scene's ObstacleAvoidance that `controller` was built with (scene.limit(); without it a
    moving scene is measured, but a controller's limit is not moved); the step from
    t_k is solved with the obstacles where they are at t_k + dt, when q_next is reached, a moving
    sphere with a lead margin (ObstacleScene.move; needed for a moving scene).
    """
    robot = model.robot
    plant = model if plant is None else plant
    error_threshold, orientation_threshold, transient = _check_run(
        model, trajectory, controller, plant, feedforward, obstacles, obstacle_limit, error_threshold,
        orientation_threshold, transient)
    if check_reachable:
        _check_trajectory_reach(model, trajectory, reach_tol)
    plant_fk = _plant_fk(plant)
    dt = controller.dt
    # The plant's tip is the controller's own FK when the plant is its model: no measured pose
    # then (the same step; and the compiled step's one-call path takes no tip_pose).
    measured = tip_feedback and plant is not getattr(controller, "model", None)
    q = robot.rest_lengths.copy() if q0 is None else robot._vector("q0", q0).copy()
    n_settle = 0
    move = partial(obstacles.move, dt=dt) if obstacle_limit is not None else (lambda limit, t: None)
    move(obstacle_limit, 0.0)
    if settle:
        q, n_settle = _settle(controller, plant_fk, trajectory.reference(0.0), q, measured, settle_steps, 1e-5)
    run = _run_steps(model, trajectory, controller, plant_fk, q, measured, feedforward == "secant",
                     obstacles.count if obstacles is not None else 0, partial(move, obstacle_limit), progress)
    Q, N = run["Q"], run["times"].size
    b = robot.length_limits
    length_margin = np.min(np.minimum(Q - b[:, 0], b[:, 1] - Q), axis=1)
    rate_margin = _rate_margin(robot.length_rate_limits * dt, np.abs(np.diff(Q, axis=0)))
    P = pm = prm = None
    if robot.has_pressure.all():
        P = np.array([robot.pressures_from_lengths(x, allow_outside_limits=True) for x in Q])
        pl = robot.pressure_limits
        pm = np.min(np.minimum(P - pl[:, 0], pl[:, 1] - P), axis=1)
        prm = _rate_margin(robot.pressure_rate_limits * dt, np.abs(np.diff(P, axis=0)))
    name = lambda m: m.name + (f" {m.options}" if getattr(m, "options", None) else "") + (  # noqa: E731
        f" [{m.robot.name}]" if getattr(m, "robot", robot) is not robot else "")
    clearance = snaps = backbones = None
    if obstacles is not None:
        body = plant if isinstance(plant, Model) else model  # the world's backbone where it has one
        clearance = np.array([obstacles.clearances(body, Q[k], k * dt) for k in range(N + 1)]).reshape(
            N + 1, obstacles.count)
        snaps = np.unique(np.linspace(0, N, 6).round().astype(int))
        backbones = np.array([body.backbone(Q[k], 30, allow_outside_limits=True) for k in snaps])
    return TrackingResult(robot, trajectory, dt, run["times"], Q, P, run["tip"], run["ref_pos"], run["err"],
                          run["oerr"], length_margin, pm, rate_margin, prm, run["solve_t"], run["step_t"],
                          run["iters"], run["statuses"], n_settle,
                          name(model), name(plant), limit_violations(robot, Q, dt), float(error_threshold),
                          float(orientation_threshold), bool(getattr(model, "singular_model", False)),
                          float(transient), run["skipped"], run["worst_dev"], obstacles, clearance,
                          run["obstacle_limited"], snaps, backbones)


def _check_run(model, trajectory, controller, plant, feedforward, obstacles, obstacle_limit, error_threshold,
               orientation_threshold, transient) -> tuple[float, float, float]:
    """track's arguments checked (ValueError naming the one at fault): (error_threshold [m],
    orientation_threshold [rad], transient [s])."""
    if not isinstance(controller, ResolvedRateController):
        raise ValueError(f"controller must be a ResolvedRateController, got {type(controller).__name__}")
    if not isinstance(trajectory, Trajectory):
        raise ValueError(f"trajectory must be a ccik.control.Trajectory, got {type(trajectory).__name__}")
    if feedforward not in ("secant", "tangent"):
        raise ValueError(f"feedforward must be 'secant' or 'tangent', got {feedforward!r}")
    if controller.model is not model:
        raise ValueError("controller was built on a different model than `model`")
    if obstacles is not None and not isinstance(obstacles, ObstacleScene):
        raise ValueError(f"obstacles must be a ccik.control.obstacle_scene.ObstacleScene, got {type(obstacles).__name__}")
    if obstacles is not None and obstacles.count == 0:
        raise ValueError("obstacles holds no sphere, capsule or plane (pass None for a run without obstacles)")
    if obstacle_limit is not None and obstacles is None:
        raise ValueError("obstacle_limit given without obstacles (the ObstacleScene it was built from)")
    if not hasattr(plant, "fk"):
        raise ValueError("plant must have fk(q) -> (4, 4) (e.g. a ccik Model)")
    error_threshold = (default_error_threshold(model.robot) if error_threshold is None
                       else positive_number("error_threshold", error_threshold, unit="m"))
    orientation_threshold = positive_number("orientation_threshold", orientation_threshold, unit="rad")
    try:
        transient = float(transient)
    except (TypeError, ValueError):
        raise ValueError(f"transient must be a number [s], got {transient!r}") from None
    if not (math.isfinite(transient) and 0 <= transient < trajectory.duration):
        raise ValueError(f"transient must be ≥ 0 and shorter than the trajectory ({trajectory.duration:g} s), "
                         f"got {transient!r}")
    n_steps = trajectory.duration / controller.dt
    if not n_steps <= MAX_STEPS:
        raise ValueError(f"the run would take {n_steps:.3g} steps (duration {trajectory.duration:g} s / dt "
                         f"{controller.dt:g} s), more than the limit of {MAX_STEPS:.0e}: use a larger dt or a "
                         "shorter trajectory")
    return error_threshold, orientation_threshold, transient


def _check_trajectory_reach(model, trajectory, reach_tol) -> None:
    """UnreachableTrajectoryError, saying where and by how much, if a checked point of the
    trajectory is out of reach (check_reach_details)."""
    robot = model.robot
    bad = check_reach_details(model, trajectory, tol=reach_tol)
    if not bad:
        return
    t, p, d, o = bad[0]
    rtol = default_reach_tol(robot) if reach_tol is None else float(reach_tol)
    where = (f"{d * 1e3:.3g} mm from the nearest reachable point (tolerance {rtol * 1e3:.3g} mm)"
             if math.isfinite(d) else "not finite")
    if trajectory.is_pose and math.isfinite(d):
        where = (f"not reachable as a pose: the best IK pose is {d * 1e3:.3g} mm off in position "
                 f"(tolerance {rtol * 1e3:.3g} mm) and {math.degrees(o):.3g}° in orientation (tolerance "
                 f"{math.degrees(REACH_ORIENTATION_TOL):.2g}°); {robot.name} has "
                 f"{model.n_actuators - len(robot.sum_constraints()[1])} degrees of freedom")
    raise UnreachableTrajectoryError(
        f"trajectory {trajectory.name} leaves the reach of {robot.name}: {len(bad)} of 5 checked points "
        f"are out of reach, e.g. t = {t:g} s, ({p[0]:.4g}, {p[1]:.4g}, {p[2]:.4g}) m is " + where)


def _run_steps(model, trajectory, controller, plant_fk, q, measured: bool, secant: bool, n_obs: int, move,
               progress: bool) -> dict:
    """The closed loop from q: one controller step per time of trajectory.times(dt), the plant's
    tip fed back (measured) or not; move(t) puts the obstacles where they are at t. The recorded
    arrays, keyed by name (Q holds the N + 1 states)."""
    dt = controller.dt
    times = trajectory.times(dt)
    N, n = times.size, model.n_actuators
    Q = np.empty((N + 1, n))
    tip, ref_pos = np.empty((N, 3)), np.empty((N, 3))
    err = np.empty(N)
    oerr = np.empty(N) if trajectory.is_pose else None
    solve_t, step_t, iters, statuses = np.empty(N), np.empty(N), np.empty(N, dtype=int), []
    skipped = np.zeros(N, dtype=bool)
    obstacle_limited = np.zeros((N, n_obs), dtype=bool)
    Q[0] = q
    report = max(1, N // 10)
    t_start = time.perf_counter()
    pose, worst_dev = trajectory.is_pose, 0.0
    for k, t in enumerate(times):
        ref = trajectory.reference(t)
        if secant:
            ref = _secant(trajectory, ref, t, dt)
        T, dev = plant_feedback(plant_fk(q), pose)
        worst_dev = max(worst_dev, dev)
        tip[k], ref_pos[k] = T[:3, 3], ref.position
        d = ref.position - T[:3, 3]
        err[k] = math.hypot(*d.tolist())
        if oerr is not None:
            oerr[k] = float(np.linalg.norm(orientation_error(ref.orientation, T[:3, :3])))
        move(t + dt)  # where they are when q_next is reached
        t0 = time.perf_counter()
        step = controller.step(q, ref, T) if measured else controller.step(q, ref)
        step_t[k] = time.perf_counter() - t0
        solve_t[k], iters[k] = step.solve_time, step.iterations
        statuses.append(step.status)
        skipped[k] = step.posture_skipped
        if n_obs:
            for _stage, labels in getattr(step, "limited", ()):
                for label in labels:
                    m = _OBSTACLE_LABEL.match(label)
                    if m and int(m.group(1)) < n_obs:
                        obstacle_limited[k, int(m.group(1))] = True
        q = step.q_next
        Q[k + 1] = q
        if progress and (k + 1) % report == 0:
            el = time.perf_counter() - t_start
            print(f"  {trajectory.name}: {100 * (k + 1) // N:3d} % ({k + 1}/{N} steps, {el:.1f} s, "
                  f"error {err[k] * 1e6:.2f} µm)", file=sys.stderr, flush=True)
    return dict(times=times, Q=Q, tip=tip, ref_pos=ref_pos, err=err, oerr=oerr, solve_t=solve_t, step_t=step_t,
                iters=iters, statuses=statuses, skipped=skipped, worst_dev=worst_dev,
                obstacle_limited=obstacle_limited)
