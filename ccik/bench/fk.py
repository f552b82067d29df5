"""`ccik bench fk`: forward kinematics + Jacobian from Python, beside CasADi's own call paths.

Rows per model, in one run: the plain CasADi Function call (the baseline), CasADi's
FunctionBuffer (in-place evaluation, no input checks) on the virtual machine and on the compiled
kernel, ccik's checked ctypes path, ccik's per-call path (`Model.fk_jacobian`), and the
no-compiler fallback (CasADi's virtual machine through FunctionBuffer, with ccik's checks).
"""

from __future__ import annotations

import os
import time
from dataclasses import replace

import casadi as ca
import numpy as np

from . import format_row, header, machine_info, per_call_times, print_machine, summary
from ..compiled import build_shared_library, kernel_source
from ..model import MODEL_NAMES, Model, make_model
from ..robot_file import load_robot


def _buffer_call(function: ca.Function, q, geometry, n):
    """CasADi FunctionBuffer bound to fixed numpy arrays: the floor of a Python call."""
    T, J = np.zeros(16), np.zeros(6 * n)
    buf, ev = function.buffer()
    buf.set_arg(0, memoryview(q))
    buf.set_arg(1, memoryview(geometry))
    buf.set_res(0, memoryview(T))
    buf.set_res(1, memoryview(J))
    return buf, ev, (q, geometry, T, J)


# The rod model's mechanics for the benchmark: the octarm-like sag the calibration studies use
# (weights 14/9/5 N/m, stiffness falling towards the tip), gravity across the arm's base axis.
ROD_BENCH = {"bending_stiffness": (4.0, 2.0, 1.0), "linear_weight": (14.0, 9.0, 5.0),
             "gravity_direction": (1.0, 0.0, 0.0)}


def _interleaved(candidates: dict, rounds: int, batch: int) -> dict:
    """{name: (wall summary, CPU summary)} per call, candidates timed in turn in every round."""
    wall = {k: [] for k in candidates}
    cpu = {k: [] for k in candidates}
    for fn in candidates.values():
        fn()  # warm up
    for _ in range(rounds):
        for k, fn in candidates.items():
            t0, c0 = time.perf_counter(), time.thread_time()
            for _ in range(batch):
                fn()
            cpu[k].append((time.thread_time() - c0) / batch)
            wall[k].append((time.perf_counter() - t0) / batch)
    return {k: (summary(wall[k]), summary(cpu[k])) for k in candidates}


def rod_rows(robot, q, quick: bool) -> dict:
    """The rod model ("cosserat", self-weight and lateral gravity) per call, interleaved with the
    plain CasADi call of the same Function (the baseline) and Allen's fk_jacobian (for scale)."""

    rod = make_model(robot, "cosserat", **ROD_BENCH)
    allen = make_model(robot, "allen")
    sym, geometry = rod.symbolic, rod.geometry
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    candidates = {
        "casadi Function call, fk_jacobian (baseline)": lambda: sym.fk_jacobian(q, geometry),
        f"fk ({rod.backend})": lambda: rod.fk(q),
        f"fk_jacobian ({rod.backend})": lambda: rod.fk_jacobian(q),
        "allen fk_jacobian (for scale)": lambda: allen.fk_jacobian(q),
    }
    rounds, batch = (5, 10) if quick else (20, 20)
    stats = _interleaved(candidates, rounds, batch)
    base = stats["casadi Function call, fk_jacobian (baseline)"][0]
    print(f"\nrod model 'cosserat', {robot.n_sections} sections, nodes {rod.options['nodes']}, "
          f"EI {ROD_BENCH['bending_stiffness']} N·m², w {ROD_BENCH['linear_weight']} N/m, gravity "
          f"{ROD_BENCH['gravity_direction']}; {rounds} interleaved rounds of {batch} calls; load average {load:.2f}")
    print(header() + "   (CPU median)")
    out = {"load_average": load}
    for k, (w, c) in stats.items():
        print(format_row(f"cosserat: {k}" if "allen" not in k else k, w, baseline=base) +
              f"   {c['median'] * 1e6:10.1f} us")
        out[k] = {"wall": w, "cpu": c}
    return out


def run(args) -> dict:
    robot = load_robot(getattr(args, "robot", None) or "octarm")
    quick = getattr(args, "quick", False)
    calls = 2000 if quick else 20000
    info = machine_info()
    print_machine(info)
    rng = np.random.default_rng(0)
    b = robot.feasible_length_bounds
    q = np.ascontiguousarray(b[:, 0] + rng.random(robot.n_actuators) * (b[:, 1] - b[:, 0]))
    n = robot.n_actuators
    results = {"machine": info, "robot": robot.name, "per_call": {}, "batch": {}}
    print(f"\nper call from Python, robot {robot.name}, {calls} calls (times in us)")
    print(header())
    for name in MODEL_NAMES:
        model = make_model(robot, name)
        sym = model.symbolic
        geometry = model.geometry
        base = summary(per_call_times(lambda: sym.fk_jacobian(q, geometry), calls=calls // 10, batch=20))
        row = {"casadi_call": base}
        print(format_row(f"{name}: casadi Function call (baseline)", base))
        keep = _buffer_call(sym.fk_jacobian, q, geometry, n)
        row["casadi_buffer_vm"] = summary(per_call_times(keep[1], calls=calls))
        print(format_row(f"{name}: casadi FunctionBuffer, virtual machine", row["casadi_buffer_vm"], baseline=base))
        if model._kernels is not None:

            path = build_shared_library(kernel_source(sym), f"ccik_{sym.kind.model}_{sym.kind.n_sections}s")
            ext = ca.external(sym.fk_jacobian.name(), str(path))
            keep_c = _buffer_call(ext, q, geometry, n)
            row["casadi_buffer_compiled"] = summary(per_call_times(keep_c[1], calls=calls))
            print(format_row(f"{name}: casadi FunctionBuffer, compiled, no checks", row["casadi_buffer_compiled"],
                             baseline=base))
            row["fk_jacobian_ctypes"] = summary(per_call_times(lambda: model._fk_jacobian_checked(q), calls=calls))
            print(format_row(f"{name}: fk_jacobian via ctypes (checked path)", row["fk_jacobian_ctypes"],
                             baseline=base))
        row["fk_jacobian"] = summary(per_call_times(lambda: model.fk_jacobian(q), calls=calls))
        print(format_row(f"{name}: fk_jacobian ({model.backend})", row["fk_jacobian"], baseline=base))
        row["fk"] = summary(per_call_times(lambda: model.fk(q), calls=calls))
        print(format_row(f"{name}: fk ({model.backend})", row["fk"], baseline=base))
        row["fk_then_jacobian"] = summary(per_call_times(lambda: (model.fk(q), model.jacobian(q)), calls=calls))
        print(format_row(f"{name}: fk + jacobian, two calls", row["fk_then_jacobian"], baseline=base))
        vm = Model(robot, model.kind, compiled=False)
        row["fk_jacobian_no_compiler"] = summary(per_call_times(lambda: vm.fk_jacobian(q), calls=calls // 4))
        print(format_row(f"{name}: fk_jacobian, no-compiler fallback (VM)",
                         row["fk_jacobian_no_compiler"], baseline=base))
        row["no_compiler_slowdown"] = row["fk_jacobian_no_compiler"]["median"] / row["fk_jacobian"]["median"]
        row["backend"] = model.backend
        results["per_call"][name] = row
        del keep
    results["rod"] = rod_rows(robot, q, quick)
    print("\nno-compiler fallback per fk_jacobian, relative to " +
          ", ".join(f"{k}: {v['no_compiler_slowdown']:.1f}x slower than compiled, "
                    f"{v['casadi_call']['median'] / v['fk_jacobian_no_compiler']['median']:.1f}x faster than a "
                    f"plain CasADi call" for k, v in results["per_call"].items() if k == "allen"))

    # A new geometry of an already-compiled kind only binds a parameter vector.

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
    print(f"\nfk_batch of {n_batch} configurations (s), median of {2 if quick else 5} runs, one thread")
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
