"""`ccik bench batch`: 10⁶ position targets on octarm (Allen) through ccik.batch.solve_ik.

In the same run: the per-target Python loop (ccik.solve_ik) on a subset as the baseline, the
batch with workers = 1 and = 2 (scaling), bit-for-bit checks between them, and the success rate
at tol_position = 1e-6 m.
"""

from __future__ import annotations

import os
import time

import numpy as np

from ..ik import solve_ik
from ..model import make_model
from ..robot_file import load_robot
from . import machine_info, print_machine


def _load() -> str:
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:  # pragma: no cover
        return "n/a"


def run(args) -> dict:
    from ..batch import solve_ik as batch_solve_ik
    from ..batch.workspace import sample_actuator_space

    quick = getattr(args, "quick", False)
    robot = load_robot(getattr(args, "robot", None) or "octarm")
    model = make_model(robot, "allen")
    n_targets = int(getattr(args, "n", None) or (10_000 if quick else 1_000_000))
    n_loop = min(n_targets, 200 if quick else 2000)
    info = machine_info()
    print_machine(info)
    print(f"load average before: {_load()} (the machine may be shared)")
    Q = sample_actuator_space(robot, n_targets, seed=1, method="uniform")
    P = model.fk_batch(Q)[:, :3, 3].copy()  # reachable by construction
    print(f"\n{n_targets} position targets on {robot.name} (allen), tol_position 1e-6 m, defaults otherwise")
    batch_solve_ik(model, P[:100], progress=False)  # compile / load the kernels outside the timings

    t0 = time.perf_counter()
    loop = [solve_ik(model, p) for p in P[:n_loop]]
    t_loop = (time.perf_counter() - t0) / n_loop
    print(f"  per-target Python loop (ccik.solve_ik), {n_loop} targets: {t_loop * 1e6:.1f} us per target "
          f"-> {t_loop * n_targets:.1f} s for all (extrapolated)")
    # The same targets through the loop and one batch call, in interleaved rounds: a ratio that a
    # shared machine's slow spells affect alike.
    sub = P[:min(n_loop, 400)]
    loop_t, batch_t = [], []
    for _ in range(5):
        t0 = time.perf_counter()
        for p in sub:
            solve_ik(model, p)
        loop_t.append((time.perf_counter() - t0) / len(sub))
        t0 = time.perf_counter()
        batch_solve_ik(model, sub, workers=1, progress=False)
        batch_t.append((time.perf_counter() - t0) / len(sub))
    ratio = float(np.median(loop_t) / np.median(batch_t))
    print(f"  interleaved, the same {len(sub)} targets x 5 rounds: loop {np.median(loop_t) * 1e6:.1f} us, one batch "
          f"call (1 thread) {np.median(batch_t) * 1e6:.1f} us per target: {ratio:.1f}x")
    runs = {}
    for workers in (1, 2):
        t0, c0 = time.perf_counter(), time.process_time()
        res = batch_solve_ik(model, P, workers=workers, progress=False)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        runs[workers] = (wall, res)
        print(f"  ccik.batch.solve_ik, workers={workers}: {wall:.2f} s wall ({wall / n_targets * 1e6:.2f} us per "
              f"target; CPU {cpu / n_targets * 1e6:.2f} us per target), {t_loop * n_targets / wall:.1f}x the loop; "
              f"success {res.success.mean() * 100:.3f} %")
    (w1, r1), (w2, r2) = runs[1], runs[2]
    same_workers = bool(np.array_equal(r1.q, r2.q) and np.array_equal(r1.iterations, r2.iterations))
    same_loop = bool(np.array_equal(r2.q[:n_loop], np.array([r.q for r in loop])))
    ok = r2.success
    pe = r2.position_error[ok]
    print(f"  scaling 1 -> 2 workers: {w1 / w2:.2f}x; q identical workers 1 vs 2: {same_workers}; "
          f"first {n_loop} rows identical to the loop: {same_loop}")
    print(f"  success {ok.mean() * 100:.3f} % ({int((~ok).sum())} not solved: {r2.summary()['status_counts']}); "
          f"solved rows' position error median {np.median(pe):.2e} m, max {pe.max():.2e} m")
    print(f"load average after: {_load()}")
    return {"machine": info, "targets": n_targets, "loop_targets": n_loop, "loop_s_per_target": t_loop,
            "workers_1_s": w1, "workers_2_s": w2, "scaling": w1 / w2, "speedup_vs_loop_2_workers": t_loop * n_targets / w2,
            "success_rate": float(ok.mean()), "max_position_error_m": float(pe.max()),
            "identical_workers": same_workers, "interleaved_ratio": ratio, "identical_loop": same_loop, "summary": r2.summary()}
