"""`ccik bench control`: controller step time from Python, all in one run on the same states:
the default compiled step (solver="ccik"), the OSQP path, daqp through qpsolvers, and a naive
per-step qpsolvers.solve_qp(..., solver="osqp") that rebuilds OSQP every call (the baseline);
then the accuracy of each against the exact optimum, and the secondary-objective variants
(lexicographic / null space / weighted) on circles far from rest (speed and tip bias)."""

from __future__ import annotations

import time
import warnings
from collections import Counter

import numpy as np

from ..model import make_model
from ..robot_file import load_robot
from . import format_row, header, machine_info, print_machine, summary


def _naive(qp, scale):
    import qpsolvers

    s = scale
    return qpsolvers.solve_qp(qp.H * np.outer(s, s), qp.g * s, lb=qp.lo / s, ub=qp.hi / s, solver="osqp",
                              eps_abs=1e-5, eps_rel=1e-5, polish=False, verbose=False)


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


def run(args) -> dict:
    from ..control import ResolvedRateController, load_trajectory, track

    robot = load_robot(getattr(args, "robot", None) or "octarm")
    quick = getattr(args, "quick", False)
    info = machine_info()
    print_machine(info)
    model = make_model(robot, "allen")
    traj = load_trajectory("circle") if robot.name == "octarm" else None
    default = ResolvedRateController(model, 0.01)
    if traj is not None:  # states and references along the acceptance circle
        rec = track(model, traj, ResolvedRateController(model, traj.dt, solver="daqp"), settle=True)
        states = rec.q[:-1]
        refs = [traj.reference(t) for t in rec.t]
        label = f"the '{traj.name}' trajectory"
    else:
        rng = np.random.default_rng(0)
        b = robot.feasible_length_bounds
        states = b[:, 0] + rng.random((500, robot.n_actuators)) * (b[:, 1] - b[:, 0])
        refs = [model.fk(q)[:3, 3] + rng.normal(scale=1e-3, size=3) for q in states]
        label = "random states"
    reps = 3 if quick else 20
    results = {"machine": info, "robot": robot.name, "model": "allen", "states": len(refs)}

    def per_step(fn, reps):
        out = []
        for _ in range(reps):
            for k in range(len(refs)):
                t0 = time.perf_counter()
                fn(k)
                out.append(time.perf_counter() - t0)
        return np.array(out)

    osqp = ResolvedRateController(model, 0.01, solver="osqp")
    exact = ResolvedRateController(model, 0.01, solver="daqp")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        T_default = per_step(lambda k: default.step(states[k], refs[k]), reps)
        T_osqp = per_step(lambda k: osqp.step(states[k], refs[k]), max(1, reps // 4))
        T_exact = per_step(lambda k: exact.step(states[k], refs[k]), max(1, reps // 4))
        T_naive = per_step(lambda k: _naive(default.qp(states[k], refs[k]), default.scale), max(1, reps // 4))
    fkj = []
    for _ in range(reps):
        for k in range(len(refs)):
            t0 = time.perf_counter()
            model.fk_jacobian(states[k])
            fkj.append(time.perf_counter() - t0)
    base = summary(T_naive)
    rows = {
        "naive qpsolvers.solve_qp(osqp) per step, stage 1 only (baseline)": base,
        "ResolvedRateController.step, default (compiled, solver='ccik')": summary(T_default),
        "ResolvedRateController.step, solver='osqp'": summary(T_osqp),
        "ResolvedRateController.step, solver='daqp' (qpsolvers)": summary(T_exact),
        "  for scale: model.fk_jacobian alone": summary(np.array(fkj)),
    }
    print(f"\ncontroller step on {robot.name}/allen, {len(refs)} states of {label} x {reps} "
          "(times in us; one sample per call, includes the timer)")
    print(header())
    for lbl, st in rows.items():
        print(format_row(lbl, st, baseline=base if "baseline" not in lbl and "fk_jacobian" not in lbl else None))
    results["rows"] = rows
    dmed = rows["ResolvedRateController.step, default (compiled, solver='ccik')"]["median"]
    results["default_median_us"] = dmed * 1e6
    results["speedup_vs_naive"] = base["median"] / dmed
    results["speedup_vs_osqp"] = rows["ResolvedRateController.step, solver='osqp'"]["median"] / dmed
    print(f"default step: median {dmed * 1e6:.2f} us; {results['speedup_vs_osqp']:.1f}x the OSQP path, "
          f"{results['speedup_vs_naive']:.1f}x the naive baseline (medians, same run)")
    # Accuracy and statuses against daqp (same two-stage QP, KKT-checked), one pass each.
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
    results["accuracy_vs_daqp"] = acc
    # Secondary objective: which formulation is faster and keeps the task (formulation docstring).
    n_circ = 2 if quick else 6
    circles = _far_circles(model, n_circ, seed=11)
    sec = {}
    print(f"\nsecondary objective on {n_circ} reachable circles far from rest (radius 2-5 cm, 2-5 cm/s, "
          "1 s transient; compiled step):")
    for variant in ("lexicographic", "nullspace", "weighted"):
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
    results["secondary"] = sec
    return results
