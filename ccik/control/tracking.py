"""`track`: run a controller along a trajectory against a plant, and `TrackingResult`.

Loop, for t_k = k·dt, k = 0..N−1: the plant's tip pose at q_k is the measurement; the controller
steps from q_k towards trajectory.reference(t_k) (with the measured pose as feedback when
`tip_feedback`); the plant's actuators then reach q_{k+1} = step.q_next exactly.
Errors are the *plant's* tip against the reference at t_k, i.e. what a tip tracker would see.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from ..units import PRESSURE_UNITS
from .controller import ResolvedRateController
from .reference import Reference, orientation_error
from .trajectory import Trajectory

VIOLATION_TOL = 1e-9  # [m] for lengths, [Pa] for pressures (SI units, absolute)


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

    def summary(self, transient: float = 1.0, tol: float = VIOLATION_TOL) -> dict:
        """RMS and max position error after `transient` [s], limit violations (> tol), how
        often pressure limits were active, status counts and solve-time percentiles [s]."""
        after = self.t >= transient - 1e-12
        e = self.error[after] if after.any() else self.error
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
        st = self.solve_times
        out["solve_time_s"] = {"median": float(np.median(st)), "p99": float(np.percentile(st, 99)),
                               "max": float(np.max(st))}
        sp = self.step_times
        out["step_time_s"] = {"median": float(np.median(sp)), "p99": float(np.percentile(sp, 99)),
                              "max": float(np.max(sp))}
        out["iterations"] = {"median": float(np.median(self.iterations)), "max": int(np.max(self.iterations))}
        out["settle_steps"] = self.settle_steps
        return out

    def plot(self, path, transient: float = 1.0) -> str:
        """PNG: tip path against the reference (3D), position error over time, pressures with
        their limits (or actuator lengths for robots without pressure). Returns the path."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig = plt.figure(figsize=(15, 4.8))
        ax = fig.add_subplot(1, 3, 1, projection="3d")
        mm = 1e3
        ax.plot(*(self.reference.T * mm), "k--", lw=1.2, label="reference")
        ax.plot(*(self.tip.T * mm), "C0", lw=1.0, label="plant tip")
        # Equal scales on all three axes: otherwise a planar path's micrometre-level height error
        # is stretched to fill the box and looks like large excursions.
        pts = np.vstack([self.reference, self.tip]) * mm
        centre = 0.5 * (pts.max(axis=0) + pts.min(axis=0))
        half = 0.5 * max(float(np.ptp(pts, axis=0).max()), 1.0)
        ax.set_xlim(centre[0] - half, centre[0] + half)
        ax.set_ylim(centre[1] - half, centre[1] + half)
        ax.set_zlim(centre[2] - half, centre[2] + half)
        ax.set_box_aspect((1, 1, 1))
        ax.set_xlabel("x [mm]"); ax.set_ylabel("y [mm]"); ax.set_zlabel("z [mm]")
        ax.set_title(f"{self.trajectory.name}: tip path (equal axes)")
        ax.legend(loc="upper left", fontsize=8)
        ax2 = fig.add_subplot(1, 3, 2)
        ax2.semilogy(self.t, np.maximum(self.error, 1e-12) * 1e6, "C0", lw=1)
        ax2.axvline(transient, color="0.6", ls=":", lw=1)
        s = self.summary(transient)
        ax2.set_title(f"position error: RMS {s['rms_error_m'] * 1e6:.2f} µm, max {s['max_error_m'] * 1e6:.2f} µm (t ≥ {transient:g} s)",
                      fontsize=9)
        ax2.set_xlabel("t [s]"); ax2.set_ylabel("|p_ref − p| [µm]")
        ax2.grid(True, which="both", alpha=0.3)
        ax3 = fig.add_subplot(1, 3, 3)
        tq = np.append(self.t, self.t[-1] + self.dt)
        if self.pressures is not None:
            unit = self.robot.pressure_unit
            f = PRESSURE_UNITS.get(unit, 1.0)
            for i in range(self.pressures.shape[1]):
                ax3.plot(tq, self.pressures[:, i] / f, lw=1, label=f"p{i + 1}")
            for v in np.unique(self.robot.pressure_limits):
                ax3.axhline(v / f, color="r", ls="--", lw=1)
            ax3.set_ylabel(f"pressure [{unit}]")
            ax3.set_title("pressures (limits dashed)", fontsize=9)
        else:
            for i in range(self.q.shape[1]):
                ax3.plot(tq, self.q[:, i] * 1e3, lw=1, label=f"l{i + 1}")
            for v in np.unique(self.robot.length_limits):
                ax3.axhline(v * 1e3, color="r", ls="--", lw=1)
            ax3.set_ylabel("actuator length [mm]")
            ax3.set_title("actuator lengths (limits dashed)", fontsize=9)
        ax3.set_xlabel("t [s]")
        ax3.legend(fontsize=6, ncol=3, loc="best")
        fig.suptitle(f"robot {self.robot.name}: controller {self.controller_model}, plant {self.plant_model}, "
                     f"dt = {self.dt * 1e3:g} ms; limit violations (> 1e-9): {s['violation_count']}", fontsize=10)
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        return str(path)


def _settle(controller, plant, ref: Reference, q, feedback: bool, max_steps: int, tol: float):
    """Run the controller on a static reference until the plant tip is within tol [m]."""
    static = Reference(ref.position, ref.orientation)
    for k in range(max_steps):
        T = plant.fk(q)
        err = float(np.linalg.norm(ref.position - T[:3, 3]))
        if ref.orientation is not None:
            err = max(err, 0.1 * float(np.linalg.norm(orientation_error(ref.orientation, T[:3, :3]))))
        if err <= tol:
            return q, k
        q = controller.step(q, static, tip_pose=T if feedback else None).q_next
    return q, max_steps


def track(model, trajectory: Trajectory, controller: ResolvedRateController, plant=None, *,
          q0=None, settle: bool = True, settle_steps: int = 3000, tip_feedback: bool = True,
          progress: bool = False) -> TrackingResult:
    """Track `trajectory` with `controller` (built on `model`) on `plant` (default: model).

    q0: initial actuator lengths [m] (default: rest lengths). settle: first run the controller on
    the trajectory's start point (static, at most `settle_steps` steps, not recorded) so that the
    run starts on the path. tip_feedback: the controller's error uses the plant's measured tip
    pose (a tip tracker); False: lengths only (the controller's own FK), so a model mismatch
    shows up as error. progress: print a progress line to stderr every 10 %.
    """
    if not isinstance(controller, ResolvedRateController):
        raise ValueError(f"controller must be a ResolvedRateController, got {type(controller).__name__}")
    if not isinstance(trajectory, Trajectory):
        raise ValueError(f"trajectory must be a ccik.control.Trajectory, got {type(trajectory).__name__}")
    if controller.model is not model:
        raise ValueError("controller was built on a different model than `model`")
    robot = model.robot
    plant = model if plant is None else plant
    if not hasattr(plant, "fk"):
        raise ValueError("plant must have fk(q) -> (4, 4) (e.g. a ccik Model)")
    dt = controller.dt
    times = trajectory.times(dt)
    N, n = times.size, model.n_actuators
    q = robot.rest_lengths.copy() if q0 is None else robot._vector("q0", q0).copy()
    n_settle = 0
    if settle:
        q, n_settle = _settle(controller, plant, trajectory.reference(0.0), q, tip_feedback, settle_steps, 1e-5)
    Q = np.empty((N + 1, n))
    tip, ref_pos = np.empty((N, 3)), np.empty((N, 3))
    err = np.empty(N)
    oerr = np.empty(N) if trajectory.is_pose else None
    solve_t, step_t, iters, statuses = np.empty(N), np.empty(N), np.empty(N, dtype=int), []
    Q[0] = q
    report = max(1, N // 10)
    t_start = time.perf_counter()
    for k, t in enumerate(times):
        ref = trajectory.reference(t)
        T = plant.fk(q)
        tip[k], ref_pos[k] = T[:3, 3], ref.position
        err[k] = math.sqrt(float(np.sum((ref.position - T[:3, 3]) ** 2)))
        if oerr is not None:
            oerr[k] = float(np.linalg.norm(orientation_error(ref.orientation, T[:3, :3])))
        t0 = time.perf_counter()
        step = controller.step(q, ref, tip_pose=T if tip_feedback else None)
        step_t[k] = time.perf_counter() - t0
        solve_t[k], iters[k] = step.solve_time, step.iterations
        statuses.append(step.status)
        q = step.q_next
        Q[k + 1] = q
        if progress and (k + 1) % report == 0:
            el = time.perf_counter() - t_start
            print(f"  {trajectory.name}: {100 * (k + 1) // N:3d} % ({k + 1}/{N} steps, {el:.1f} s, "
                  f"error {err[k] * 1e6:.2f} µm)", file=sys.stderr, flush=True)
    b = robot.length_limits
    length_margin = np.min(np.minimum(Q - b[:, 0], b[:, 1] - Q), axis=1)
    rates = robot.length_rate_limits * dt
    dQ = np.abs(np.diff(Q, axis=0))
    rate_margin = np.min((rates - dQ) / rates, axis=1)
    P = pm = prm = None
    if robot.has_pressure.all():
        P = np.array([robot.pressures_from_lengths(x, allow_outside_limits=True) for x in Q])
        pl = robot.pressure_limits
        pm = np.min(np.minimum(P - pl[:, 0], pl[:, 1] - P), axis=1)
        prate = robot.pressure_rate_limits * dt
        prm = np.min((prate - np.abs(np.diff(P, axis=0))) / prate, axis=1)
    name = lambda m: m.name + (f" {m.options}" if getattr(m, "options", None) else "") + (  # noqa: E731
        f" [{m.robot.name}]" if getattr(m, "robot", robot) is not robot else "")
    return TrackingResult(robot, trajectory, dt, times, Q, P, tip, ref_pos, err, oerr, length_margin, pm,
                          rate_margin, prm, solve_t, step_t, iters, statuses, n_settle,
                          name(model), name(plant), limit_violations(robot, Q, dt))
