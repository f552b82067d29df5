"""`ccik bench control`: controller step time from Python, all candidates interleaved on the same
states (each state visits every candidate in a rotating order, so load bursts hit all alike),
CPU time (time.thread_time) beside wall time, the load average before and after:
the default compiled step (solver="ccik"), the same on a polynomial-map robot, the OSQP path,
daqp through qpsolvers (certified), qp.certify alone, and two simple baselines: a naive numpy
stage-1 QP solved by daqp.solve (the strongest simple one) and a naive per-step
qpsolvers.solve_qp(..., solver="osqp") that rebuilds OSQP every call; ratios on CPU medians.
Then the accuracy of each against the exact optimum, and the secondary-objective variants
(lexicographic / weighted) on circles far from rest (speed and tip bias)."""

from __future__ import annotations

import dataclasses
import os
import time
import warnings
from collections import Counter

import numpy as np

from ..model import make_model
from ..robot_file import load_robot
from . import machine_info, print_machine, summary


def _naive(qp, scale):
    import qpsolvers

    s = scale
    return qpsolvers.solve_qp(qp.H * np.outer(s, s), qp.g * s, lb=qp.lo / s, ub=qp.hi / s, solver="osqp",
                              eps_abs=1e-5, eps_rel=1e-5, polishing=False, verbose=False)


class NaiveDaqp:
    """The simple baseline a user would write: FK + Jacobian, H = JₚᵀJₚ + λI and g from the
    position error and feed-forward, the controller's δq box, daqp.solve. Stage 1 only, position
    only, no certification, no posture, no sums or pressure rows beyond the box."""

    def __init__(self, ctrl):
        self.model, self.limits, self.dt = ctrl.model, ctrl.limits, ctrl.dt
        self.w = ctrl.tuning
        n = ctrl.n
        self.I = np.eye(n) * self.w.damping
        self.A = np.zeros((0, n))
        self.sense = np.zeros(n, dtype=np.intc)

    def step(self, q, ref):
        import daqp

        T, J = self.model.fk_jacobian(q)
        Jp = J[:3] * (self.dt * np.sqrt(self.w.position_weight))
        v = (ref.velocity + self.w.gain * (ref.position - T[:3, 3])) * (self.dt * np.sqrt(self.w.position_weight))
        L = self.limits
        box = np.clip(np.vstack([L.pos_lo - q, L.pos_hi - q]), L.rate_lo, L.rate_hi)
        x, _, flag, _ = daqp.solve(Jp.T @ Jp + self.I, -Jp.T @ v, self.A, box[1].copy(), box[0].copy(), self.sense)
        return q + x


def polynomial_variant(robot, curvature: float = 0.05):
    """`robot` with each section's affine map replaced by a quadratic one of the same gain at the
    reference pressure and `curvature` more extension at the top of the pressure range (same
    limits): the polynomial-map robot of the comparison."""
    from ..actuators import PolynomialActuator

    secs = []
    for s in robot.sections:
        a = s.actuator
        if a is None or not a.is_affine:
            secs.append(s)
            continue
        span = a.pressure_limits[1] - a.reference_pressure
        poly = PolynomialActuator(coefficients=(a.gain, curvature * a.gain / span), pressure_limits=a.pressure_limits,
                                  reference_pressure=a.reference_pressure, pressure_rate_limit=a.pressure_rate_limit)
        secs.append(dataclasses.replace(s, actuator=poly))
    return dataclasses.replace(robot, sections=secs, name=f"{robot.name} (polynomial maps)")


def _far_circles(model, n, seed):
    """n reachable circles (radius 2–5 cm, 2–5 cm/s, random tilt) centred at random far states."""
    from ..control import Trajectory
    from ..control.tracking import check_reach

    robot = model.robot
    rng = np.random.default_rng(seed)
    b = robot.feasible_length_bounds
    out = []
    while len(out) < n:
        q = b.mean(axis=1) + 0.85 * 0.5 * (b[:, 1] - b[:, 0]) * rng.uniform(-1, 1, robot.n_actuators)
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        start = np.cross(axis, rng.normal(size=3))
        start /= np.linalg.norm(start)
        tr = Trajectory(f"far{len(out)}", "circle", 3.0,
                        dict(center=model.fk(q)[:3, 3].tolist(), radius=float(rng.uniform(0.02, 0.05)),
                             axis=axis.tolist(), start_direction=start.tolist(), speed=float(rng.uniform(0.02, 0.05))),
                        ramp=0.5, dt=0.01)
        if not check_reach(model, tr, points=6, tol=1e-5):
            out.append(tr)
    return out


def interleaved(candidates: dict, n_states: int, reps: int, block: int = 25) -> dict:
    """{label: (cpu seconds, wall seconds)} per call, one sample per block of `block` states: for
    each repetition and block, every candidate runs the block, the starting candidate rotating
    (load bursts hit all candidates alike; blocks keep each one's caches warm and the timers'
    cost amortised)."""
    labels = list(candidates)
    out = {lbl: ([], []) for lbl in labels}
    tt, pc = time.thread_time, time.perf_counter
    starts = range(0, n_states, block)
    for r in range(reps):
        for i, k0 in enumerate(starts):
            ks = range(k0, min(k0 + block, n_states))
            off = (r + i) % len(labels)
            for lbl in labels[off:] + labels[:off]:
                f = candidates[lbl]
                w0, c0 = pc(), tt()
                for k in ks:
                    f(k)
                c1, w1 = tt(), pc()
                out[lbl][0].append((c1 - c0) / len(ks))
                out[lbl][1].append((w1 - w0) / len(ks))
    return {lbl: (np.array(c), np.array(w)) for lbl, (c, w) in out.items()}


def _row(label, cpu, wall, base_cpu, osqp_cpu):
    return (f"{label:<58s} {np.median(cpu) * 1e6:9.2f} {np.percentile(cpu, 95) * 1e6:9.2f} "
            f"{np.median(wall) * 1e6:9.2f} {np.percentile(wall, 95) * 1e6:9.2f} "
            f"{np.median(cpu) / base_cpu:9.2f}x {osqp_cpu / np.median(cpu):9.1f}x")


def _loadavg() -> tuple:
    try:
        return tuple(round(x, 2) for x in os.getloadavg())
    except OSError:  # pragma: no cover - not on this platform
        return (float("nan"),) * 3


def _states(model, traj, ctrl):
    from ..control import track

    if traj is not None:  # states and references along the acceptance circle
        rec = track(model, traj, ctrl, settle=True)
        return rec.q[:-1], [traj.reference(t) for t in rec.t], f"the '{traj.name}' trajectory"
    from ..control import Reference

    robot = model.robot
    rng = np.random.default_rng(0)
    b = robot.feasible_length_bounds
    states = b[:, 0] + rng.random((500, robot.n_actuators)) * (b[:, 1] - b[:, 0])
    refs = [Reference(model.fk(q)[:3, 3] + rng.normal(scale=1e-3, size=3)) for q in states]
    return states, refs, "random states"


def _accuracy(states, refs, exact, default, osqp) -> dict:
    """Each controller's steps against daqp's (same two-stage QP, KKT-checked) [m], and their statuses."""
    acc = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref_steps = [exact.step(states[k], refs[k]) for k in range(len(refs))]
        # daqp's own answer is a reference only where it passed its KKT check
        trusted = [r.status == "solved" for r in ref_steps]
        n_bad = len(trusted) - sum(trusted)
        print(f"daqp (the reference below) not solved on {n_bad} of {len(trusted)} steps "
              f"(statuses {dict(Counter(r.status for r in ref_steps))}); those steps are left out")
        acc["daqp_not_solved"] = n_bad
        for lbl, ctrl in (("default", default), ("osqp", osqp)):
            steps = [ctrl.step(states[k], refs[k]) for k in range(len(refs))]
            d = np.array([np.abs(s.dq - r.dq).max() for s, r, ok in zip(steps, ref_steps, trusted) if ok])
            counts: dict = {}
            for s in steps:
                counts[s.status] = counts.get(s.status, 0) + 1
            skipped = int(sum(s.posture_skipped for s in steps))
            acc[lbl] = {"median_m": float(np.median(d)), "max_m": float(d.max()), "statuses": counts,
                        "posture_skipped": skipped}
            print(f"max |dq - dq_daqp| per step, {lbl}: median {np.median(d):.1e} m, max {d.max():.1e} m; "
                  f"statuses {counts}; posture stage skipped on {skipped} steps")
    return acc


def _secondary(model, quick: bool) -> dict:
    """The secondary-objective formulations: tracking error and step time on far circles [m, s], and
    the tip motion the posture adds in one step at random states [m]."""
    from ..control import ResolvedRateController, track

    robot = model.robot
    # Secondary objective: which formulation is faster and keeps the task (formulation docstring).
    n_circ = 2 if quick else 6
    circles = _far_circles(model, n_circ, seed=11)
    sec = {}
    print(f"\nsecondary objective on {n_circ} reachable circles far from rest (radius 2-5 cm, 2-5 cm/s, "
          "1 s transient; compiled step):")
    for variant in ("lexicographic", "weighted"):
        rms, tstep = [], []
        for tr in circles:
            res = track(model, tr, ResolvedRateController(model, 0.01, secondary=variant), check_reachable=False)
            s = res.summary(1.0)
            rms.append(s["rms_error_m"])
            tstep.append(s["step_time_s"]["median"])
        sec[variant] = {"rms_error_max_m": float(max(rms)), "rms_error_median_m": float(np.median(rms)),
                        "step_median_s": float(np.median(tstep))}
        print(f"  {variant:<14} RMS tip error: median {np.median(rms) * 1e6:8.2f} um, worst {max(rms) * 1e6:8.2f} um; "
              f"step median {np.median(tstep) * 1e6:.2f} us")
    # The posture's effect on the tip motion at random states (limits often active): |J (dq − dq_task)|
    # with dq_task the step without posture (rest_weight 0).
    rng = np.random.default_rng(1)
    b = robot.feasible_length_bounds
    task_only = ResolvedRateController(model, 0.01, rest_weight=0.0)
    ctrls = {v: ResolvedRateController(model, 0.01, secondary=v) for v in sec}
    moved = {v: [] for v in sec}
    for _ in range(60 if quick else 300):
        q = b[:, 0] + rng.random(robot.n_actuators) * (b[:, 1] - b[:, 0])
        J = model.jacobian(q)[:3]
        p = model.fk(q)[:3, 3] + rng.normal(scale=3e-4, size=3)
        t = task_only.step(q, p).dq
        for v, c in ctrls.items():
            moved[v].append(float(np.linalg.norm(J @ (c.step(q, p).dq - t))))
    print("tip motion changed by the posture in one step, random states in the limits (many at a bound):")
    for v in sec:
        a = np.array(moved[v])
        sec[v]["tip_motion_change_max_m"] = float(a.max())
        print(f"  {v:<14} median {np.median(a):.1e} m, max {a.max():.1e} m")
    return sec


def run(args) -> dict:
    from ..control import ResolvedRateController, load_trajectory
    from ..control.qp import certify, scaled_problem

    robot = load_robot(getattr(args, "robot", None) or "octarm")
    quick = getattr(args, "quick", False)
    info = machine_info()
    print_machine(info)
    load_before = _loadavg()
    print(f"load average (1, 5, 15 min) before: {load_before}")
    model = make_model(robot, "allen")
    traj = load_trajectory("circle") if robot.name == "octarm" else None
    default = ResolvedRateController(model, 0.01)
    states, refs, label = _states(model, traj, ResolvedRateController(model, 0.01, solver="daqp"))
    probot = polynomial_variant(robot)
    pmodel = make_model(probot, "allen")
    poly = ResolvedRateController(pmodel, 0.01)
    pstates, prefs, _ = _states(pmodel, traj, ResolvedRateController(pmodel, 0.01))
    m = min(len(refs), len(prefs))
    reps = 1 if quick else 4
    results = {"machine": info, "robot": robot.name, "model": "allen", "states": m, "load_before": load_before}
    osqp = ResolvedRateController(model, 0.01, solver="osqp")
    exact = ResolvedRateController(model, 0.01, solver="daqp")
    naive_daqp = NaiveDaqp(default)
    # certify alone: on the task stage's daqp answer at each state (the problems prepared first)
    import qpsolvers

    problems = []
    for k in range(m):
        pr = scaled_problem(exact.qp(states[k], refs[k]), exact.scale)
        P, c, lb, ub, A, b, G, r_lo, r_hi = pr
        sol = qpsolvers.solve_problem(qpsolvers.Problem(P, c, None, None, A, b, lb, ub), solver="daqp")
        problems.append((pr, sol.x))
    L = {
        "naive": "naive numpy + daqp.solve, stage 1 (strongest simple baseline)",
        "naive_osqp": "naive qpsolvers.solve_qp(osqp) per step, stage 1 only",
        "default": "ResolvedRateController.step, default (compiled, solver='ccik')",
        "poly": "  the same, polynomial-map robot (its own circle states)",
        "osqp": "ResolvedRateController.step, solver='osqp'",
        "daqp": "ResolvedRateController.step, solver='daqp' (qpsolvers, certified)",
        "certify": "  qp.certify alone (task stage, on daqp's answer)",
        "fkj": "  for scale: model.fk_jacobian alone",
    }
    cands = {
        L["naive"]: lambda k: naive_daqp.step(states[k], refs[k]),
        L["naive_osqp"]: lambda k: _naive(default.qp(states[k], refs[k]), default.scale),
        L["default"]: lambda k: default.step(states[k], refs[k]),
        L["poly"]: lambda k: poly.step(pstates[k], prefs[k]),
        L["osqp"]: lambda k: osqp.step(states[k], refs[k]),
        L["daqp"]: lambda k: exact.step(states[k], refs[k]),
        L["certify"]: lambda k: certify(*problems[k][0], problems[k][1], exact.scale),
        L["fkj"]: lambda k: model.fk_jacobian(states[k]),
    }
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for f in cands.values():  # warm up
            f(0)
        times = interleaved(cands, m, reps)
    med = {lbl: float(np.median(c)) for lbl, (c, _) in times.items()}
    base, osqp_base = med[L["naive"]], med[L["naive_osqp"]]
    print(f"\ncontroller step on {robot.name}/allen, {m} states of {label} x {reps}, candidates interleaved "
          "by blocks of 25 states (us per call; one sample per block)")
    print(f"{'':<58s} {'CPU med':>9s} {'CPU p95':>9s} {'wall med':>9s} {'wall p95':>9s} "
          f"{'/ naive':>10s} {'osqp-naive/':>10s}")
    rows = {}
    for lbl, (c, w) in times.items():
        print(_row(lbl, c, w, base, osqp_base))
        rows[lbl] = {"cpu": summary(c), "wall": summary(w)}
    results["rows"] = rows
    dmed = med[L["default"]]
    results["default_median_cpu_us"] = dmed * 1e6
    results["default_vs_naive_daqp"] = base / dmed
    results["default_vs_naive_osqp"] = osqp_base / dmed
    results["polynomial_vs_affine"] = med[L["poly"]] / dmed
    results["daqp_vs_naive_daqp"] = med[L["daqp"]] / base
    results["certify_share_of_daqp_step"] = med[L["certify"]] / med[L["daqp"]]
    print(f"default step: CPU median {dmed * 1e6:.2f} us = {base / dmed:.1f}x faster than the naive numpy + daqp "
          f"baseline, {osqp_base / dmed:.1f}x the naive OSQP one; polynomial-map robot {med[L['poly']] / dmed:.2f}x "
          f"the affine step; solver='daqp' {med[L['daqp']] / base:.1f}x the naive daqp baseline, certify "
          f"{100 * med[L['certify']] / med[L['daqp']]:.0f} % of its step (CPU medians, same run)")
    load_after = _loadavg()
    results["load_after"] = load_after
    print(f"load average (1, 5, 15 min) after: {load_after}")
    results["accuracy_vs_daqp"] = _accuracy(states, refs, exact, default, osqp)
    results["secondary"] = _secondary(model, quick)
    if robot.name == "octarm":
        print("\nstage driver with obstacles (tasks=[TipPosition(), Posture()], 10 spheres)")
        results["stages"] = run_stages(args)
    return results


def run_stages(args=None) -> dict:
    """The stage driver with obstacles: ResolvedRateController(tasks=[TipPosition(), Posture()],
    constraints=[10 spheres]) on octarm along the 'circle' trajectory; the compiled driver (one C
    call per step) against the Python reference driver over the same Function (the strongest
    simple baseline: the same stages, each QP solved by the same C solver through ctypes)."""
    from ..control import ResolvedRateController, load_trajectory
    from ..control.obstacle_scene import load_obstacles
    from ..control.obstacles import ObstacleAvoidance
    from ..control.tasks import Posture, TipPosition

    quick = getattr(args, "quick", False)
    info = machine_info()
    print_machine(info)
    load_before = _loadavg()
    robot = load_robot("octarm")
    model = make_model(robot, "allen")
    bundled, _ = load_obstacles("circle_three_spheres")
    p = bundled.parameters
    spheres = [(p[4 * j:4 * j + 3], p[4 * j + 3]) for j in range(bundled.n_spheres)]
    rng = np.random.default_rng(0)
    while len(spheres) < 10:  # seven more, 0.1-0.3 m off the arm's axis (they add rows, rarely bind)
        u = rng.normal(size=2)
        xy = u / np.linalg.norm(u) * rng.uniform(0.1, 0.3)
        spheres.append((np.array([xy[0], xy[1], rng.uniform(0.2, 0.6)]), 0.02))
    limit = ObstacleAvoidance(spheres=spheres, min_distance=bundled.min_distance)
    ctrl = ResolvedRateController(model, 0.01, tasks=[TipPosition(), Posture()], constraints=[limit])
    st = ctrl._stages
    traj = load_trajectory("circle")
    times = traj.times()[: 100 if quick else 400]
    q, states = robot.rest_lengths.copy(), []
    for t in times:
        ref = traj.reference(t)
        states.append((q, ref))
        q = ctrl.step(q, ref).q_next
    n_rows = len(st.assembly.row_labels)
    loaded = []  # each state's parameters, for the C call alone
    for q, ref in states:
        st.set_reference(ref)
        st._load_rate_box(q)
        loaded.append((q, st._p_task.copy(), st._p_lim.copy()))

    def c_alone(k):
        q, pt, pl = loaded[k]
        st._q[:], st._p_task[:], st._p_lim[:] = q, pt, pl
        st._call(*st._args)

    # the same stages without obstacles (what the default controller's step would run) and the
    # default step itself, on the same states
    free = ResolvedRateController(model, 0.01, tasks=[TipPosition(), Posture()])
    default = ResolvedRateController(model, 0.01)
    cands = {"compiled stage driver (one C call)": lambda k: ctrl.step(*states[k]),
             "  its C call alone (parameters loaded)": c_alone,
             "Python reference driver": lambda k: st.step_reference(*states[k]),
             "stage driver, no obstacles": lambda k: free.step(*states[k]),
             "default step (solver='ccik')": lambda k: default.step(*states[k])}
    res = interleaved(cands, len(states), 1 if quick else 3)
    base = float(np.median(res["Python reference driver"][0]))
    print(f"octarm, 10 spheres ({n_rows} obstacle rows), 2 stages, {len(states)} states of 'circle'")
    print(f"{'candidate':<40s} {'cpu med':>9s} {'cpu p95':>9s} {'wall med':>9s}  vs reference [µs]")
    out = {"machine": info, "load_before": load_before, "rows": n_rows, "states": len(states)}
    for lbl, (cpu, wall) in res.items():
        print(f"{lbl:<40s} {np.median(cpu) * 1e6:9.1f} {np.percentile(cpu, 95) * 1e6:9.1f} "
              f"{np.median(wall) * 1e6:9.1f}  {np.median(cpu) / base:6.2f}x")
        out[lbl] = {"cpu_median_s": float(np.median(cpu)), "wall_median_s": float(np.median(wall))}
    out["load_after"] = _loadavg()
    print(f"load average before {load_before}, after {out['load_after']}")
    return out
