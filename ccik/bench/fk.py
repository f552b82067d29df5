"""`ccik bench fk`: forward kinematics + Jacobian from Python, against plain CasADi calls."""

from __future__ import annotations

import time

import numpy as np

from ..model import MODEL_NAMES, make_model
from ..robot_file import load_robot
from . import format_row, header, machine_info, per_call_times, print_machine, summary


def run(args) -> dict:
    robot = load_robot(getattr(args, "robot", None) or "octarm")
    quick = getattr(args, "quick", False)
    calls = 2000 if quick else 20000
    info = machine_info()
    print_machine(info)
    rng = np.random.default_rng(0)
    b = robot.feasible_length_bounds
    q = b[:, 0] + rng.random(robot.n_actuators) * (b[:, 1] - b[:, 0])
    results = {"machine": info, "robot": robot.name, "per_call": {}, "batch": {}}
    print(f"\nper call from Python, robot {robot.name}, {calls} calls (times in us)")
    print(header())
    for name in MODEL_NAMES:
        model = make_model(robot, name)
        sym = model.symbolic
        geometry = model.geometry
        base = summary(per_call_times(lambda: sym.fk_jacobian(q, geometry), calls=calls // 10, batch=20))
        fast = summary(per_call_times(lambda: model.fk_jacobian(q), calls=calls))
        fk = summary(per_call_times(lambda: model.fk(q), calls=calls))
        both = summary(per_call_times(lambda: (model.fk(q), model.jacobian(q)), calls=calls))
        print(format_row(f"{name}: casadi Function call (baseline)", base))
        print(format_row(f"{name}: fk_jacobian (compiled)", fast, baseline=base))
        print(format_row(f"{name}: fk (compiled)", fk))
        print(format_row(f"{name}: fk + jacobian, two calls", both, baseline=base))
        results["per_call"][name] = {"casadi_call": base, "fk_jacobian": fast, "fk": fk, "fk_then_jacobian": both}

    # A new geometry of an already-compiled kind only binds a parameter vector.
    from dataclasses import replace

    allen = make_model(robot, "allen")
    times = []
    for k in range(200):
        other = replace(robot, sections=[replace(s, radius=s.radius * (1 + 1e-3 * (k + 1))) for s in robot.sections])
        t0 = time.perf_counter()
        make_model(other, "allen")
        times.append(time.perf_counter() - t0)
    st = summary(times)
    print(f"\nmake_model for a new geometry of a compiled kind (allen): median {st['median'] * 1e3:.3f} ms, "
          f"p99 {st['p99'] * 1e3:.3f} ms")
    results["make_model_new_geometry_s"] = st
    del allen

    n_batch = 100_000 if quick else 1_000_000
    Q = b[:, 0] + rng.random((n_batch, robot.n_actuators)) * (b[:, 1] - b[:, 0])
    print(f"\nfk_batch of {n_batch} configurations (s), median of 5 runs")
    for name in MODEL_NAMES:
        model = make_model(robot, name)
        model.fk_batch(Q[:10])
        runs = []
        for _ in range(5 if not quick else 2):
            t0 = time.perf_counter()
            model.fk_batch(Q)
            runs.append(time.perf_counter() - t0)
        st = summary(runs)
        print(f"  {name:<18s} {st['median']:.3f} s  ({st['median'] / n_batch * 1e9:.0f} ns per configuration)")
        results["batch"][name] = {"configurations": n_batch, **st}
    return results
