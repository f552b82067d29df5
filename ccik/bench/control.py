"""`ccik bench control`: controller step time from Python, against a naive per-step
qpsolvers.solve_qp(..., solver="osqp") that rebuilds OSQP every call (same QP, same states)."""

from __future__ import annotations

import time

import numpy as np

from ..model import make_model
from ..robot_file import load_robot
from . import format_row, header, machine_info, print_machine, summary


def _naive(qp, scale):
    import qpsolvers

    s = scale
    return qpsolvers.solve_qp(qp.H * np.outer(s, s), qp.g * s, lb=qp.lo / s, ub=qp.hi / s, solver="osqp",
                              eps_abs=1e-5, eps_rel=1e-5, polish=False, verbose=False)


def run(args) -> dict:
    import warnings

    from ..control import ResolvedRateController, load_trajectory, track

    robot = load_robot(getattr(args, "robot", None) or "octarm")
    quick = getattr(args, "quick", False)
    info = machine_info()
    print_machine(info)
    model = make_model(robot, "allen")
    traj = load_trajectory("circle")
    # States and references along the acceptance circle (recorded with the exact solver).
    rec = track(model, traj, ResolvedRateController(model, traj.dt, solver="daqp"), settle=True)
    states = rec.q[:-1]
    refs = [traj.reference(t) for t in rec.t]
    reps = 3 if quick else 20
    results = {"machine": info, "robot": robot.name, "model": "allen", "trajectory": traj.name, "states": len(refs)}

    def per_step(fn, reps):
        out = []
        for _ in range(reps):
            for k in range(len(refs)):
                t0 = time.perf_counter()
                fn(k)
                out.append(time.perf_counter() - t0)
        return np.array(out)

    fast = ResolvedRateController(model, traj.dt)
    exact = ResolvedRateController(model, traj.dt, solver="daqp")
    T_fast = per_step(lambda k: fast.step(states[k], refs[k]), reps)
    T_exact = per_step(lambda k: exact.step(states[k], refs[k]), max(1, reps // 4))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        def naive(k):
            qp = fast.qp(states[k], refs[k])
            x = _naive(qp, fast.scale)
            return x
        T_naive = per_step(naive, max(1, reps // 4))
    fkj = []
    for _ in range(reps):
        for k in range(len(refs)):
            t0 = time.perf_counter()
            model.fk_jacobian(states[k])
            fkj.append(time.perf_counter() - t0)
    base = summary(T_naive)
    rows = {
        "naive qpsolvers.solve_qp(osqp) per step (baseline)": base,
        "ResolvedRateController.step, OSQP workspace": summary(T_fast),
        "ResolvedRateController.step, solver='daqp'": summary(T_exact),
        "  of which model.fk_jacobian": summary(np.array(fkj)),
    }
    print(f"\ncontroller step on {robot.name}/allen, {len(refs)} states of the '{traj.name}' trajectory "
          f"x {reps} (times in us; one sample per call, includes the timer)")
    print(header())
    for label, st in rows.items():
        print(format_row(label, st, baseline=base if "baseline" not in label and "fk_jacobian" not in label else None))
    results["rows"] = rows
    results["speedup_vs_naive"] = base["median"] / rows["ResolvedRateController.step, OSQP workspace"]["median"]
    print(f"\nOSQP fast path vs naive baseline: {results['speedup_vs_naive']:.1f}x (median). For context: pink/mink "
          "take ~75 us per differential-IK step on 6-7 DoF rigid arms.")
    return results
