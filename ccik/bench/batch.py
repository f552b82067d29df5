"""`ccik bench batch`: position targets on octarm (Allen) through ccik.batch.solve_ik, beside the
generated C IK (`ccik codegen --what ik`, ccik_ik_solve_position from the rest lengths, one start)
on the same targets, timed in CPU time in the same run; and ccik.batch.jacobian beside
Model.fk_jacobian_batch.

In the same run: every target in blocks taken in turn by the generated C IK and by the batch on 1
thread, for the per-target CPU ratio; the per-target Python loop (ccik.solve_ik) as the simple
baseline; then all targets on 2 workers (wall and process CPU time), with bit-for-bit checks
against the 1-thread rows and the loop. The default is 10⁶ targets; --quick uses 10⁴.
"""

from __future__ import annotations

import math
import os
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from . import machine_info, print_machine
from ..batch import jacobian
from ..batch import solve_ik as batch_solve_ik
from ..batch.workspace import sample_actuator_space
from ..codegen import generate
from ..codegen.build import build
from ..compiled import CSRC
from ..ik import solve_ik
from ..model import make_model
from ..robot_file import load_robot

ROUNDS = 5

def _load() -> str:
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:  # pragma: no cover
        return "n/a"


class GeneratedIK:
    """The generated C IK of `model` (ccik codegen), built once as an executable that solves a
    file of position targets and reports its own CPU time."""

    def __init__(self, model, folder: Path):

        generate(model, folder / "gen", what=("fk", "jacobian", "ik"))
        harness = (CSRC / "bench" / "batch_ik_timing.c").read_text()
        self.exe = build(folder / "gen", "exe", main=harness, name="bench_batch_ik")
        self.folder = folder

    def run(self, P: np.ndarray) -> tuple[float, float, int]:
        """(CPU s, wall s, converged) for solving every row of P from the rest lengths."""
        path = self.folder / "targets.bin"
        np.ascontiguousarray(P, dtype=float).tofile(path)
        out = subprocess.run([str(self.exe), str(path), str(len(P))], capture_output=True, text=True, check=True,
                             timeout=3600).stdout.split()
        return float(out[0]), float(out[1]), int(out[2])


def _jacobian_rows(model, robot):
    """ccik.batch.jacobian beside Model.fk_jacobian_batch and a Python loop of fk_jacobian, interleaved."""

    Q = sample_actuator_space(robot, 20000, seed=3, method="uniform")
    J_ref = model.fk_jacobian_batch(Q)[1]
    same = bool(np.array_equal(jacobian(model, Q, workers=1), J_ref))
    cands = {"Model.fk_jacobian_batch (T and J)": lambda: model.fk_jacobian_batch(Q),
             "ccik.batch.jacobian (J only, 1 worker)": lambda: jacobian(model, Q, workers=1),
             "Python loop of model.fk_jacobian": lambda: [model.fk_jacobian(q) for q in Q[:2000]]}
    rows = {k: [] for k in cands}
    for _ in range(ROUNDS):
        for k, fn in cands.items():
            n = 2000 if k.startswith("Python") else len(Q)
            w0, c0 = time.perf_counter(), time.thread_time()
            fn()
            rows[k].append(((time.thread_time() - c0) / n, (time.perf_counter() - w0) / n))
    print(f"\nJacobians of {len(Q)} configurations ({ROUNDS} interleaved rounds, medians; ns per configuration)")
    out = {}
    base = np.median([c for c, _ in rows["Model.fk_jacobian_batch (T and J)"]])
    for k, v in rows.items():
        cpu, wall = np.median([c for c, _ in v]), np.median([w for _, w in v])
        out[k] = {"cpu_s": float(cpu), "wall_s": float(wall)}
        print(f"  {k:<44s} CPU {cpu * 1e9:8.0f} ns  wall {wall * 1e9:8.0f} ns  ({cpu / base:.2f}x fk_jacobian_batch)")
    print(f"  ccik.batch.jacobian equal to fk_jacobian_batch's J bit for bit: {same}")
    out["identical"] = same
    return out


def run(args) -> dict:

    quick = getattr(args, "quick", False)
    robot = load_robot(getattr(args, "robot", None) or "octarm")
    model = make_model(robot, "allen")
    n_targets = int(getattr(args, "n", None) or (10_000 if quick else 1_000_000))
    n_loop = min(n_targets, 200 if quick else 2000)
    info = machine_info()
    print_machine(info)
    print(f"load average before: {_load()} (the machine may be shared; CPU times are the measure)")
    Q = sample_actuator_space(robot, n_targets, seed=1, method="uniform")
    P = model.fk_batch(Q)[:, :3, 3].copy()  # reachable by construction
    print(f"\n{n_targets} position targets on {robot.name} (allen), tol_position 1e-6 m, defaults otherwise")
    batch_solve_ik(model, P[:100], progress=False)  # compile / load the kernels outside the timings
    results = {"machine": info, "targets": n_targets}
    n_blocks = 10
    edges = np.linspace(0, n_targets, n_blocks + 1).astype(int)
    with tempfile.TemporaryDirectory() as tmp:
        try:
            gen = GeneratedIK(model, Path(tmp))
            gen.run(P[:100])
        except (RuntimeError, ValueError, OSError, subprocess.CalledProcessError) as exc:
            print(f"  (the generated C IK is not available here: {str(exc).splitlines()[0][:100]})")
            gen = None
        # Every target, in blocks taken in turn by the generated C IK (one start, from the rest
        # lengths) and by the batch (solve_ik's restarts, 1 thread): per-target CPU time of each
        # over the same targets, a slow spell of a shared machine hitting both alike.
        g_cpu, b_cpu, g_conv, parts = [], [], 0, []
        for b, e in zip(edges[:-1], edges[1:]):
            c, _, conv = gen.run(P[b:e]) if gen is not None else (math.nan, math.nan, 0)
            g_cpu.append(c)
            g_conv += conv
            c0 = time.thread_time()
            parts.append(batch_solve_ik(model, P[b:e], workers=1, progress=False))
            b_cpu.append(time.thread_time() - c0)
        g, b = sum(g_cpu) / n_targets, sum(b_cpu) / n_targets
        block_ratio = float(np.median(np.array(b_cpu) / np.array(g_cpu)))
        q1 = np.concatenate([r.q for r in parts])
        it1 = np.concatenate([r.iterations for r in parts])
        ok1 = np.concatenate([r.success for r in parts])
        att1 = np.concatenate([r.attempts for r in parts])
        print(f"  all {n_targets} targets in {n_blocks} blocks, taken in turn; CPU time per target:")
        print(f"    generated C IK (ccik codegen, one start, -O2): {g * 1e6:7.2f} us "
              f"(converged {g_conv}/{n_targets})")
        print(f"    ccik.batch.solve_ik, 1 worker:                 {b * 1e6:7.2f} us "
              f"(success {ok1.mean() * 100:.3f} %, restarts used {np.mean(att1 - 1):.4f}/target)")
        print(f"    ratio {b / g:.2f}x the generated C IK (median over the blocks {block_ratio:.2f}x; "
              f"load average {_load()})")
        results.update(generated_c_cpu_s=g, batch_cpu_s=b, ratio_to_generated=b / g, block_ratio=block_ratio)

        c0 = time.thread_time()
        loop = [solve_ik(model, p) for p in P[:n_loop]]
        t_loop = (time.thread_time() - c0) / n_loop
        print(f"  per-target Python loop (ccik.solve_ik), {n_loop} targets: CPU {t_loop * 1e6:.1f} us per target "
              f"({t_loop / b:.1f}x the batch)")
        results["loop_cpu_s"] = t_loop

        w0, c0 = time.perf_counter(), time.process_time()
        r2 = batch_solve_ik(model, P, workers=2, progress=False)
        w2, c2 = time.perf_counter() - w0, time.process_time() - c0
        print(f"  ccik.batch.solve_ik, all {n_targets} targets, workers=2: {w2:.2f} s wall, process CPU "
              f"{c2 / n_targets * 1e6:.2f} us per target (load average {_load()}; on 2 idle cores the wall "
              f"time would be about CPU / 2 = {c2 / 2:.1f} s)")
    same_workers = bool(np.array_equal(q1, r2.q) and np.array_equal(it1, r2.iterations))
    same_loop = bool(np.array_equal(r2.q[:n_loop], np.array([r.q for r in loop])))
    ok = r2.success
    pe = r2.position_error[ok]
    print(f"  q identical workers 1 vs 2: {same_workers} (1 worker: the blocks above); first {n_loop} rows "
          f"identical to the loop: {same_loop}")
    print(f"  success {ok.mean() * 100:.3f} % ({int((~ok).sum())} not solved: {r2.summary()['status_counts']}); "
          f"solved rows' position error median {np.median(pe):.2e} m, max {pe.max():.2e} m")
    results.update(workers_2_s=w2, workers_2_cpu_s=c2, success_rate=float(ok.mean()),
                   max_position_error_m=float(pe.max()), identical_workers=same_workers, identical_loop=same_loop,
                   summary=r2.summary())
    results["jacobian"] = _jacobian_rows(model, robot)
    print(f"load average after: {_load()}")
    return results
