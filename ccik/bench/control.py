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

    from ..control.fastpath import FusedOSQPLoader

    fast = ResolvedRateController(model, traj.dt)
    exact = ResolvedRateController(model, traj.dt, solver="daqp")
    plain = ResolvedRateController(model, traj.dt, solver_options={"refine": False})
    # The controller as it runs without a C compiler: numpy loader, no refinement.
    no_cc = ResolvedRateController(model, traj.dt)
    no_cc._fused = FusedOSQPLoader(no_cc.backend, no_cc.weights, no_cc.limits, no_cc.dt)
    no_cc.backend.refine = None
    T_fast = per_step(lambda k: fast.step(states[k], refs[k]), reps)
    T_plain = per_step(lambda k: plain.step(states[k], refs[k]), max(1, reps // 4))
    T_no_cc = per_step(lambda k: no_cc.step(states[k], refs[k]), max(1, reps // 4))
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
        "  same, refine=False": summary(T_plain),
        "  same, numpy loader, no refinement (no C compiler)": summary(T_no_cc),
        "ResolvedRateController.step, solver='daqp'": summary(T_exact),
        "  of which model.fk_jacobian": summary(np.array(fkj)),
    }
    loader = type(fast._fused).__name__ if fast._fused is not None else "build_qp"
    results["loader"] = loader
    print(f"\ncontroller step on {robot.name}/allen (QP loader: {loader}), {len(refs)} states of the '{traj.name}' trajectory "
          f"x {reps} (times in us; one sample per call, includes the timer)")
    print(header())
    for label, st in rows.items():
        print(format_row(label, st, baseline=base if "baseline" not in label and "fk_jacobian" not in label else None))
    results["rows"] = rows
    # Accuracy against the exact QP optimum (daqp), same states, one pass each.
    dq_exact = [exact.step(states[k], refs[k]).dq for k in range(len(refs))]
    acc = {}
    for label, ctrl in (("OSQP workspace (refined)", fast), ("OSQP, refine=False", plain)):
        d = np.array([np.abs(ctrl.step(states[k], refs[k]).dq - dq_exact[k]).max() for k in range(len(refs))])
        acc[label] = {"median_m": float(np.median(d)), "max_m": float(d.max())}
        print(f"max |dq - dq_daqp| per step, {label}: median {np.median(d):.1e} m, max {d.max():.1e} m")
    results["accuracy_vs_daqp"] = acc
    results["speedup_vs_naive"] = base["median"] / rows["ResolvedRateController.step, OSQP workspace"]["median"]
    print(f"\nOSQP fast path vs naive baseline: {results['speedup_vs_naive']:.1f}x (median). For context: pink/mink "
          "take ~75 us per differential-IK step on 6-7 DoF rigid arms.")
    return results
