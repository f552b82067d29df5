"""`ccik bench ik`: IK success, time and iterations on the problems/ik sets, side by side with
the in-run baseline (scipy least_squares "trf", bounds, finite differences, plain numpy FK)."""

from __future__ import annotations

import os
import time

import numpy as np

from . import machine_info, print_machine, summary
from ..batch import solve_ik as batch_solve_ik
from ..ik import solve_ik
from ..ik.solve import DEFAULT_RESTARTS, solve_ik_loop
from ..model import make_model
from ..robot_file import load_robot
from ..truth.numpy_allen import fk as np_fk, rotation_error, solve_ik_scipy
from .ik_sets import SETS, generate

DEFAULT_N = {"octarm_position": 10000, "octarm_pose": 10000, "tdcr2_pose": 10000}
CRVIS_PUBLISHED = {  # CRVisToolkit's figures (M2 Mac Studio, each solver with its own success rule)
    "crvis_3seg_inext": "FABRIKc 73.3 % at 1e-7 m, median 0.60 ms; MICS 87 % at 1e-3, median 23 ms",
    "crvis_2seg_inext": "Newton-Raphson 93.7 % at log-error < 1e-2, median 2.05 ms",
}
TOL_P, TOL_R = 1e-6, 1e-6


def _violation(robot, q) -> float:
    b = robot.feasible_length_bounds
    v = max(float(np.max(b[:, 0] - q)), float(np.max(q - b[:, 1])), 0.0)
    A, rhs = robot.sum_constraints()
    if A.shape[0]:
        v = max(v, float(np.max(np.abs(A @ q - rhs))))
    return v


def _position_error(model, q, tgt) -> float:
    p = tgt[:3, 3] if np.ndim(tgt) == 2 else tgt
    return float(np.linalg.norm(model.fk(q)[:3, 3] - p))


def _row(label, times, ok, its, extra=""):
    st = summary(np.array(times))
    return (f"  {label:<34s} success {100 * np.mean(ok):7.3f} %  median {st['median'] * 1e6:9.1f} us  "
            f"p95 {st['p95'] * 1e6:9.1f} us  p99 {st['p99'] * 1e6:9.1f} us  iterations median "
            f"{np.median(its):5.1f}{extra}"), st


def _run_set(name, N, n_base, quick):
    ps = generate(name, N)
    out = {"set": name, "n": N}
    times, ok, its, viol, restarts, first = [], [], [], [], [], []
    if ps.robot == "crvis":
        for k in range(N):
            robot = ps.robots[k]
            model = make_model(robot, "allen")
            for q0 in ps.starts[k]:
                t0 = time.perf_counter()
                r = solve_ik(model, ps.targets[k], q0=np.clip(q0, *robot.feasible_length_bounds.T))
                times.append(time.perf_counter() - t0)
                ok.append(r.success)
                first.append(r.success and r.restarts == 0)
                its.append(r.iterations)
                viol.append(_violation(robot, r.q))
        line, st = _row(f"ccik lm ({N} targets x 6 starts)", times, ok, its, f"  max limit violation {max(viol):.1e} m")
        print(line)
        print(f"  success from the prescribed start alone (no restart): {100 * np.mean(first):.3f} %")
        if name in CRVIS_PUBLISHED:
            print(f"  published (CRVisToolkit): {CRVIS_PUBLISHED[name]}")
        out.update(ccik={**st, "success": float(np.mean(ok)), "first_start_success": float(np.mean(first)),
                         "max_violation": max(viol)})
        return out
    robot = load_robot(ps.robot)
    model = make_model(robot, "allen")
    pe, cpu = [], []
    for tgt in ps.targets:
        t0, c0 = time.perf_counter(), time.thread_time()
        r = solve_ik(model, tgt)
        cpu.append(time.thread_time() - c0)
        times.append(time.perf_counter() - t0)
        ok.append(r.success)
        its.append(r.iterations)
        viol.append(_violation(robot, r.q))
        restarts.append(r.restarts)
        pe.append(_position_error(model, r.q, tgt))
    label = "ccik lm" + (" (unreachable: success must be 0)" if not ps.reachable else "")
    line, st = _row(label, times, ok, its, f"  max limit violation {max(viol):.1e} m, restarts used {np.mean(restarts):.3f}/target")
    print(line + f"\n    (wall times; CPU time median {np.median(cpu) * 1e6:.1f} us, p95 {np.percentile(cpu, 95) * 1e6:.1f} us)")
    out["ccik"] = {**st, "success": float(np.mean(ok)), "max_violation": max(viol), "cpu_median": float(np.median(cpu))}
    if ps.reachable:
        # The posture objective (nearest to rest) must not cost task accuracy: the same targets
        # without it, position error measured by FK at the returned q (not the solver's report).
        t2, ok2, its2, pe2 = [], [], [], []
        for tgt in ps.targets:
            t0 = time.perf_counter()
            r = solve_ik(model, tgt, posture_weight=0.0)
            t2.append(time.perf_counter() - t0)
            ok2.append(r.success)
            its2.append(r.iterations)
            pe2.append(_position_error(model, r.q, tgt))
        line, st2 = _row("ccik lm without posture term", t2, ok2, its2)
        print(line)
        print(f"  max position error by FK: with posture term {max(pe):.2e} m, without {max(pe2):.2e} m "
              f"(tolerance {TOL_P:g} m)")
        out["ccik"]["max_position_error"] = max(pe)
        out["no_posture"] = {**st2, "success": float(np.mean(ok2)), "max_position_error": max(pe2)}
    # the numpy fallback and the IPOPT reference on a few targets, for scale
    if name in ("octarm_position", "octarm_pose", "tdcr2_pose"):
        n_small = min(N, 10 if quick else 50)
        for label, kw in (("ccik lm, numpy fallback", {"backend": "numpy"}), ("ccik ipopt (reference)", {"solver": "ipopt"})):
            tt, oo, ii = [], [], []
            for tgt in ps.targets[:n_small]:
                t0 = time.perf_counter()
                r = solve_ik(model, tgt, **kw)
                tt.append(time.perf_counter() - t0)
                oo.append(r.success)
                ii.append(r.iterations)
            line, sst = _row(f"{label} ({n_small} targets)", tt, oo, ii)
            print(line)
            out[kw.get("backend", kw.get("solver"))] = {**sst, "success": float(np.mean(oo))}
    if not robot.standard_layout:
        # the numpy Allen baseline is written for three unrouted actuators per section
        print("  baseline scipy trf: not run (its numpy FK takes three unrouted actuators per section)")
        return out
    # baseline on the first n_base targets, from the same first start (q_rest)
    bt, bok, bits = [], [], []
    weight = float(sum(s.rest_length for s in robot.sections))
    for tgt in ps.targets[:n_base]:
        t0 = time.perf_counter()
        sol = solve_ik_scipy(robot, tgt, robot.rest_lengths, weight=weight)
        bt.append(time.perf_counter() - t0)
        T = np_fk(robot, sol.x)
        pose = np.ndim(tgt) == 2
        pe = np.linalg.norm(T[:3, 3] - (tgt[:3, 3] if pose else tgt))
        oe = rotation_error(T[:3, :3], tgt[:3, :3]) if pose else 0.0
        bok.append(pe <= TOL_P and oe <= TOL_R and _violation(robot, sol.x) <= 1e-12)
        bits.append(sol.nfev)
    line, bst = _row(f"baseline scipy trf ({n_base} targets)", bt, bok, bits, "  (function evaluations)")
    print(line)
    ratio = bst["median"] / st["median"]
    print(f"  speed-up (median baseline / median ccik): {ratio:.1f}x")
    out["baseline"] = {**bst, "success": float(np.mean(bok))}
    out["speedup_median"] = ratio
    return out


def _position_call_rows(n: int, rounds: int = 5) -> dict:
    """solve_ik on octarm position targets, per call from Python (CPU time, time.thread_time),
    beside the same solves in one C call (ccik.batch.solve_ik, 1 thread: the compiled LM and
    restart loop alone) and solve_ik's Python restart loop (solve_ik_loop) around one C call per
    start; interleaved rounds, medians."""

    ps = generate("octarm_position", n)
    model = make_model(load_robot(ps.robot), "allen")
    P = np.ascontiguousarray(np.array(ps.targets, dtype=float))
    args = ("lm", None, None, "rest", DEFAULT_RESTARTS, 0, 100, 1.0, 1e-6, 1e-6, 1e-2, 15, "auto")
    solve_ik(model, P[0])
    batch_solve_ik(model, P[:10], workers=1, progress=False)
    fast, python, c = [], [], []
    same = True
    for _ in range(rounds):
        for p in P:
            t0 = time.thread_time()
            solve_ik(model, p)
            fast.append(time.thread_time() - t0)
        for p in P:
            t0 = time.thread_time()
            solve_ik_loop(model, p, None, *args, 0.0)
            python.append(time.thread_time() - t0)
        t0 = time.thread_time()
        res = batch_solve_ik(model, P, workers=1, progress=False)
        c.append((time.thread_time() - t0) / len(P))
    ref = [solve_ik_loop(model, p, None, *args, 0.0) for p in P]
    got = [solve_ik(model, p) for p in P]
    same = all(np.array_equal(a.q, b.q) and a.status == b.status and a.iterations == b.iterations
               and a.restarts == b.restarts and a.position_error == b.position_error for a, b in zip(ref, got))
    same = same and np.array_equal(res.q, np.array([r.q for r in got]))
    med = lambda x: float(np.median(x))  # noqa: E731
    try:
        load = " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:  # pragma: no cover
        load = "n/a"
    print(f"\noctarm_position, {n} targets x {rounds} interleaved rounds, CPU time per solve (load average {load})")
    print(f"  ccik.solve_ik (one C call per solve)             median {med(fast) * 1e6:7.1f} us  "
          f"mean {np.mean(fast) * 1e6:7.1f} us  (target <= 40 us: {'yes' if med(fast) <= 40e-6 else 'NO'})")
    print(f"  the same solves in one C call (batch, 1 thread)  mean   {med(c) * 1e6:7.1f} us per target "
          f"(median of {rounds} rounds): the C solve")
    print(f"  solve_ik's Python path (one C call per start)    median {med(python) * 1e6:7.1f} us  "
          f"mean {np.mean(python) * 1e6:7.1f} us  ({med(python) / med(fast):.1f}x the one-call path)")
    print(f"  results of the three identical (q, status, iterations, restarts, errors): {same}")
    return {"solve_ik_median_s": med(fast), "c_solve_per_target_s": med(c), "python_path_median_s": med(python),
            "identical": bool(same)}


def run(args) -> dict:
    quick = getattr(args, "quick", False)
    name = getattr(args, "set_name", None)
    n_arg = getattr(args, "n", None)
    names = (name,) if name else SETS
    for nm in names:
        if nm not in SETS:
            raise ValueError(f"unknown problem set {nm!r}; choose one of {', '.join(SETS)}")
    info = machine_info()
    print_machine(info)
    try:
        import os
        print("load average: " + " ".join(f"{x:.2f}" for x in os.getloadavg()) + " (the machine may be shared)")
    except OSError:  # pragma: no cover
        pass
    print(f"success rule: position error <= {TOL_P:g} m and orientation error <= {TOL_R:g} rad; "
          f"every returned q within every limit")
    results = {"machine": info, "sets": {}}
    if "octarm_position" in names:
        results["position_calls"] = _position_call_rows(200 if quick else 2000)
    for nm in names:
        if n_arg:
            N = n_arg
        elif quick:
            N = 20 if nm.startswith("crvis") else 100
        else:
            N = DEFAULT_N.get(nm, 1000)
        n_base = min(N, 10 if quick else 100)
        print(f"\n{nm}: {N} targets")
        results["sets"][nm] = _run_set(nm, N, n_base, quick)
    return results
