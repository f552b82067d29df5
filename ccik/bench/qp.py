"""`ccik bench qp`: benchmark of the embedded C QP solver (ccik/csrc/ccik_qp.c) on IK-sized problems.

Problem family: n = 9 variables (joint increments of a 3-section robot), Levenberg-Marquardt
Hessian H = J'J + lambda I (J 6 x 9), g = -J'e, box bounds on every variable (a few active at
the solution) and one equality row.  Timed:

  * C timing loop compiled on the fly (per-solve clock_gettime; median / p99 / mean), cold and
    warm-started (a controller-like sequence of slightly perturbed problems);
  * the same solver through ctypes from Python;
  * DAQP (direct Python API and through qpsolvers) and OSQP (through qpsolvers), on the same
    problems, with the agreement of their solutions.

Usage: ccik bench qp [--quick], or python -m ccik.bench.qp [--problems 2000] [--reps 20] [--native]
"""

from __future__ import annotations

import argparse
import ctypes
import os
import platform
import struct
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from ..compiled import build_program, build_shared_library, compiler, csrc_source

def machine_info(cc: str) -> list[str]:
    cpu = platform.processor() or "?"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    from importlib import metadata

    vers = []
    for mod in ("numpy", "qpsolvers", "daqp", "osqp", "scipy"):
        try:
            vers.append(f"{mod} {metadata.version(mod)}")
        except metadata.PackageNotFoundError:
            vers.append(f"{mod} (not installed)")
    ccv = subprocess.run([cc, "--version"], capture_output=True, text=True).stdout.splitlines()
    return [
        f"CPU: {cpu} ({os.cpu_count()} logical cores)",
        f"OS: {platform.platform()}",
        f"Python: {sys.version.split()[0]} ({platform.python_implementation()})",
        f"C compiler: {ccv[0] if ccv else cc}",
        "Packages: " + ", ".join(vers),
    ]


def make_problems(rng, N: int, n: int = 9):
    """LM-like IK step problems: n = 9, box bounds, one equality row."""
    probs = []
    for _ in range(N):
        J = rng.standard_normal((6, n))
        lam = 10.0 ** rng.uniform(-3, -1)
        H = J.T @ J + lam * np.eye(n)
        e = rng.standard_normal(6) * 0.5
        g = -J.T @ e
        ub = rng.uniform(0.05, 0.2, n)
        lb = -ub
        A = rng.standard_normal((1, n))
        b = np.zeros(1)
        probs.append((H, g, lb, ub, A, b))
    return probs


def perturbed_sequence(rng, N: int, n: int = 9):
    """A controller-like sequence: slowly drifting problem, consecutive QPs nearly identical."""
    J = rng.standard_normal((6, n))
    e = rng.standard_normal(6) * 0.5
    ub = np.full(n, 0.1)
    A = rng.standard_normal((1, n))
    out = []
    for _ in range(N):
        J = J + 1e-3 * rng.standard_normal(J.shape)
        e = e + 1e-3 * rng.standard_normal(6)
        H = J.T @ J + 1e-2 * np.eye(n)
        out.append((H, -J.T @ e, -ub, ub, A, np.zeros(1)))
    return out


def write_problems(path: Path, probs):
    n = probs[0][0].shape[0]
    me = probs[0][4].shape[0]
    with open(path, "wb") as f:
        f.write(struct.pack("3i", len(probs), n, me))
        for p in probs:
            for a in p:
                f.write(np.ascontiguousarray(a, np.float64).tobytes())


def run_c(exe: Path, tmp: Path, probs, reps: int, mode: int, tag: str, runs: int = 5):
    """Runs the timing program `runs` times and keeps the run with the lowest median: on a
    shared or virtualized machine the other runs mostly measure interference."""
    pf = tmp / f"{tag}.bin"
    write_problems(pf, probs)
    tf, xf = tmp / f"{tag}_t.bin", tmp / f"{tag}_x.bin"
    best = None
    for _ in range(runs):
        out = subprocess.run([str(exe), str(pf), str(reps), str(mode), str(tf), str(xf)],
                             capture_output=True, text=True, check=True).stdout
        res = {k: float(v) for k, v in (line.split() for line in out.splitlines())}
        if best is None or res["median_ns"] < best["median_ns"]:
            best = res
    xs = np.fromfile(xf, np.float64).reshape(len(probs), -1)
    return best, xs


class CtypesSolver:
    def __init__(self, lib: Path, n: int, me: int):
        self.lib = ctypes.CDLL(str(lib))
        P = ctypes.POINTER(ctypes.c_double)
        i = ctypes.c_int
        f = self.lib.ccik_qp_solve
        f.restype = ctypes.c_int
        f.argtypes = [i, i, i, P, P, P, P, P, P, P, P, P, P, ctypes.c_void_p, P, ctypes.POINTER(ctypes.c_int), i]
        self.lib.ccik_qp_work_size.restype = ctypes.c_size_t
        self.lib.ccik_qp_iwork_size.restype = ctypes.c_size_t
        self.work = np.zeros(self.lib.ccik_qp_work_size(n, me, 0))
        self.iwork = np.zeros(self.lib.ccik_qp_iwork_size(n, me, 0), np.int32)
        self.x = np.zeros(n)
        self.active = np.zeros(n, np.int32)
        fx = self.lib.ccik_qp_solve_ex
        fx.restype = ctypes.c_int
        fx.argtypes = f.argtypes + [P, ctypes.POINTER(ctypes.c_int), i]
        self.f, self.fx, self.P, self.n, self.me = f, fx, P, n, me

    def prepare(self, p, warm=False):
        ptrs = [np.ascontiguousarray(a).ctypes.data_as(self.P) for a in p]
        args = (self.n, self.me, 0, *ptrs, None, None, None, self.x.ctypes.data_as(self.P), None,
                self.work.ctypes.data_as(self.P), self.iwork.ctypes.data_as(ctypes.POINTER(ctypes.c_int)), 0)
        if warm:
            args = args + (None, self.active.ctypes.data_as(ctypes.POINTER(ctypes.c_int)), 1)
        return args


def stats_ns(t):
    t = np.asarray(t)
    return f"median {np.median(t):8.0f} ns   p99 {np.percentile(t, 99):8.0f} ns   mean {t.mean():8.0f} ns"


def _stats(t) -> dict:
    t = np.asarray(t, dtype=float)
    return {"median_ns": float(np.median(t)), "p99_ns": float(np.percentile(t, 99)), "mean_ns": float(t.mean()),
            "n": int(t.size)}


def reference_solvers(probs, n: int, me: int, figures: dict) -> dict:
    """daqp (direct) and qpsolvers' daqp and osqp on `probs`, timed [ns per call] into figures["python"];
    their solutions by name."""
    try:
        import daqp
    except ImportError:
        daqp = None
    try:
        import qpsolvers
    except ImportError:
        qpsolvers = None
    x_ref = {}
    if daqp is not None:
        t, tin, xs = [], [], []
        for H, g, lb, ub, A, b in probs:
            Am = np.ascontiguousarray(A)
            bu = np.concatenate([ub, b])
            bl = np.concatenate([lb, b])
            sense = np.array([0] * n + [5] * me, np.int32)
            t0 = time.perf_counter_ns()
            x, _, flag, info = daqp.solve(H, g, Am, bu, bl, sense)
            t.append(time.perf_counter_ns() - t0)
            tin.append(1e9 * (info["solve_time"] + info["setup_time"]))
            xs.append(np.asarray(x))
        x_ref["daqp"] = np.array(xs)
        figures["python"].update({"daqp.solve": _stats(t), "daqp internal setup+solve": _stats(tin)})
        print(f"  daqp.solve (direct API)   : {stats_ns(t)}")
        print(f"    daqp internal setup+solve: {stats_ns(tin)}")
    if qpsolvers is not None:
        for solver, kw in (("daqp", {}), ("osqp", dict(eps_abs=1e-9, eps_rel=1e-9, polishing=True))):
            if solver not in qpsolvers.available_solvers:
                continue
            t, xs = [], []
            for H, g, lb, ub, A, b in probs:
                if solver == "osqp":  # OSQP takes sparse matrices (dense ones are converted with a warning)
                    import scipy.sparse as sp

                    H, A = sp.csc_matrix(H), sp.csc_matrix(A)
                with warnings.catch_warnings():
                    # osqp >= 1.0 announces a future default of its raise_error flag on every
                    # solve qpsolvers makes; the answer is checked below either way
                    warnings.filterwarnings("ignore", category=PendingDeprecationWarning, module="osqp")
                    t0 = time.perf_counter_ns()
                    x = qpsolvers.solve_qp(H, g, None, None, A, b, lb, ub, solver=solver, **kw)
                    t.append(time.perf_counter_ns() - t0)
                xs.append(x)
            x_ref[f"qpsolvers/{solver}"] = np.array(xs)
            figures["python"][f"qpsolvers {solver}"] = _stats(t)
            print(f"  qpsolvers {solver:<16}: {stats_ns(t)}" + (f"  {kw}" if kw else ""))
    return x_ref


def main(argv=None, figures: dict | None = None):
    """The benchmark (prints its report); the exit code. figures: a dict that receives every number."""
    figures = {} if figures is None else figures
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--problems", type=int, default=2000)
    ap.add_argument("--reps", type=int, default=10, help="repetitions of the C timing loop")
    ap.add_argument("--runs", type=int, default=5, help="C timing runs (the best median is kept)")
    ap.add_argument("--py-problems", type=int, default=500, help="problems for the Python-level timings")
    ap.add_argument("--native", action="store_true", help="also build with -O3 -march=native")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    cc = compiler()
    if cc is None:
        print("no C compiler found ($CC, cc, gcc or clang); nothing to benchmark")
        return 1
    print("== machine")
    figures["machine"] = list(machine_info(cc))
    for line in figures["machine"]:
        print("  " + line)
    figures.update(problems=args.problems, reps=args.reps, runs=args.runs, seed=args.seed, c={}, python={},
                   agreement={})
    rng = np.random.default_rng(args.seed)
    probs = make_problems(rng, args.problems)
    seq = perturbed_sequence(rng, args.problems)
    n, me = 9, 1

    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        variants = [("-O2", ["-O2"])]
        if args.native:
            variants.append(("-O3 -march=native", ["-O3", "-march=native"]))
        print(f"\n== C timing loop: {args.problems} problems x {args.reps} reps, n={n}, box + {me} equality"
              f" (best of {args.runs} runs)")
        x_c = None
        # the timing program and the solver in one text (csrc/bench/qp_timing.c, then csrc/ccik_qp.c)
        timing, include = csrc_source(("bench/qp_timing.c", "ccik_qp.c"), ("ccik_real.h", "ccik_qp.h"))
        for name, fl in variants:
            exe = build_program(timing, f"ccik_bench_qp{len(fl)}", (*fl, *include))
            res, xs = run_c(exe, tmp, probs, args.reps, 0, "cold", args.runs)
            x_c = xs if x_c is None else x_c
            figures["c"][f"{name} random cold"] = {k: float(v) for k, v in res.items()}
            print(f"  [{name}] random problems, cold : median {res['median_ns']:6.0f} ns   p99 {res['p99_ns']:6.0f} ns"
                  f"   mean {res['mean_ns']:6.0f} ns   batch mean {res['batch_mean_ns']:6.0f} ns"
                  f"   (timer overhead ~{res['timer_overhead_ns']:.0f} ns, {res['mean_iter']:.2f} steps/solve,"
                  f" fails {int(res['fails'])})")
            for mode, label in ((0, "cold"), (1, "warm")):
                r2, _ = run_c(exe, tmp, seq, args.reps, mode, f"seq{mode}", args.runs)
                figures["c"][f"{name} sequence {label}"] = {k: float(v) for k, v in r2.items()}
                print(f"  [{name}] controller sequence, {label}: median {r2['median_ns']:6.0f} ns   p99 {r2['p99_ns']:6.0f} ns"
                      f"   batch mean {r2['batch_mean_ns']:6.0f} ns   ({r2['mean_iter']:.2f} steps/solve)")

        # ---- ctypes
        text, include = csrc_source(("ccik_qp.c",), ("ccik_real.h", "ccik_qp.h"))
        lib = build_shared_library(text, "ccik_bench_qp_lib", include)
        cs = CtypesSolver(lib, n, me)
        npy = min(args.py_problems, len(probs))
        argsets = [cs.prepare(p) for p in probs[:npy]]
        keep = [[np.ascontiguousarray(a) for a in p] for p in probs[:npy]]  # noqa: F841 (keep alive)
        t_ct = []
        for _ in range(3):
            for a in argsets:
                t0 = time.perf_counter_ns()
                cs.f(*a)
                t_ct.append(time.perf_counter_ns() - t0)
        warmsets = [cs.prepare(p, warm=True) for p in seq[:npy]]
        t_cw = []
        for _ in range(3):
            cs.active[:] = 0
            for a in warmsets:
                t0 = time.perf_counter_ns()
                cs.fx(*a)
                t_cw.append(time.perf_counter_ns() - t0)
        print(f"\n== Python-level timings on {npy} problems (wall time per call, including call overhead)")
        figures["python"].update({"ccik_qp ctypes": _stats(t_ct), "ccik_qp ctypes warm": _stats(t_cw)})
        print(f"  ccik_qp via ctypes        : {stats_ns(t_ct)}")
        print(f"  ccik_qp via ctypes, warm  : {stats_ns(t_cw)}  (controller sequence)")

        x_ref = reference_solvers(probs[:npy], n, me, figures)
        print("\n== agreement with the C solver (max |x_ccik - x_other| over the problems)")
        for k, v in x_ref.items():
            figures["agreement"][k] = float(np.abs(v - x_c[:npy]).max())
            print(f"  {k:<18}: {figures['agreement'][k]:.2e}")
        act = np.mean([np.sum((np.abs(x - lb) < 1e-12) | (np.abs(x - ub) < 1e-12))
                       for x, (_, _, lb, ub, _, _) in zip(x_c, probs)])
        figures["mean_active_bounds"] = float(act)
        print(f"  (mean number of active bounds at the solution: {act:.2f} of {n})")
    return 0


def run(args) -> dict:
    """`ccik bench qp` entry point (fewer problems with --quick)."""
    argv = ["--problems", "300", "--reps", "3", "--runs", "2", "--py-problems", "100"] if getattr(args, "quick", False) else []
    figures: dict = {}
    rc = main(argv, figures)
    return {"exit_code": rc, **figures}


if __name__ == "__main__":
    sys.exit(main())
