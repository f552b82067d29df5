"""`ccik bench codegen`: the generated C timed in C (a harness built on the fly), and the same
calls through the Python bindings (ccik.codegen.load), with the toolkit's Python paths for context.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

from . import format_row, header, machine_info, per_call_times, print_machine, summary
from ..codegen import generate, load
from ..codegen.build import build, require_compiler
from ..codegen.conventions import STRICT_CFLAGS, TEMPLATES
from ..codegen.generate import baked_functions
from ..control import ResolvedRateController
from ..ik import solve_ik
from ..model import make_model
from ..robot_file import load_robot

REPEATS = 3  # harness runs per flag set
BASELINE = "fk_jacobian_casadi_codegen"  # CasADi's own C of the same Function, no checks
TARGETS_NS = {"fk_jacobian": 200.0, "controller_step": 5000.0, "ik_solve_position": 10000.0}
FMA_FLAGS = ("-mfma", "-ffp-contract=fast")  # x86-64 with FMA3; ISO C99 mode disables contraction
NATIVE_FLAGS = ("-march=native", "-ffp-contract=fast")  # tuned for this host, as an embedded build would be


def harness_source(what) -> str:
    """The C timing harness for the generated parts `what`."""
    src = (TEMPLATES / "bench_fk.c.in").read_text()
    funcs, calls = [], []
    if "controller" in what:
        funcs.append((TEMPLATES / "bench_controller.c.in").read_text())
        calls.append('  bench_controller(n_samples, extra);\n  report("controller_step", extra, n_samples);')
    if "ik" in what:
        funcs.append((TEMPLATES / "bench_ik.c.in").read_text())
        calls.append('  {\n    int ok;\n    bench_ik(n_samples, extra, &ok);\n'
                     '    report("ik_solve_position", extra, n_samples);\n'
                     '    printf("ik_converged %d %d\\n", ok, n_samples);\n  }')
    return src.replace("@EXTRA_FUNCTIONS@", "\n".join(funcs)).replace("@EXTRA@", "\n".join(calls))


def casadi_baseline(model, folder, flags=()) -> tuple[Path, list[str]]:
    """CasADi's own generated C for the same baked fk_jacobian Function as ccik_fk_jacobian, as
    an object compiled with -std=c99 -O2 and `flags` (its sources are not ours, so without
    -Werror), and the -D flags that switch it on in the harness."""
    _, fkj = baked_functions(model)
    x = fkj.sx_in()
    f = ca.Function("casadi_fkj", x, fkj.call(x), {"cse": True})
    out = Path(folder) / ".baseline"
    out.mkdir(exist_ok=True)
    gen = ca.CodeGenerator("casadi_fkj.c", {"casadi_int": "long long int"})
    gen.add(f)
    gen.generate(str(out) + os.sep)
    obj = out / f"casadi_fkj_{hashlib.sha256(' '.join(flags).encode()).hexdigest()[:12]}.o"
    cc = require_compiler()
    cmd = [cc, "-std=c99", "-O2", *flags, "-w", "-c", str(out / "casadi_fkj.c"), "-o", str(obj)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"compiling the CasADi baseline failed: {proc.stderr[-500:]}")
    sizes = {"ARG": f.sz_arg(), "RES": f.sz_res(), "IW": f.sz_iw(), "W": f.sz_w()}
    return obj, ["-DCCIK_BENCH_BASELINE"] + [f"-DCASADI_FKJ_SZ_{k}={v}" for k, v in sizes.items()]


def build_c_harness(folder, what, flags=(), model=None) -> Path:
    """The harness executable; with `model`, CasADi's own C of the same Function is timed too."""
    objects, defines = [], []
    if model is not None:
        obj, defines = casadi_baseline(model, folder, flags)
        objects.append(obj)
    return build(folder, "exe", extra_flags=tuple(flags) + tuple(defines), main=harness_source(what),
                 name="bench", extra_objects=objects)


def run_c_harness(folder, what, n_samples: int, flags=(), model=None) -> dict:
    """Build and run the harness once (see build_c_harness, run_c_exe)."""
    return run_c_exe(build_c_harness(folder, what, flags, model), n_samples)


def middle_run(runs: list[dict], key: str = "fk_jacobian") -> dict:
    """The run whose `key` median is the median of the runs' (all its rows from that one run, so
    that its ratios compare like with like), each measurement with every run's median added
    under "run_medians"."""
    middle = sorted(runs, key=lambda r: r[key]["median"])[len(runs) // 2]
    out = dict(middle)
    for name, st in middle.items():
        if isinstance(st, dict):
            out[name] = dict(st, run_medians=[r[name]["median"] for r in runs])
    return out


def run_c_exe(exe, n_samples: int) -> dict:
    proc = subprocess.run([str(exe), str(n_samples)], capture_output=True, text=True, timeout=600, check=True)
    out = {}
    for line in proc.stdout.splitlines():
        name, *vals = line.split()
        if name == "ik_converged":
            out["ik_converged"] = (int(vals[0]), int(vals[1]))
            continue
        if name == "baseline_max_abs_diff":
            out[name] = float(vals[0])
            continue
        med, p5, p95, p99, n = map(float, vals)
        out[name] = {"median": med, "p5": p5, "p95": p95, "p99": p99, "n": int(n)}
    return out


def _time_c(folder: Path, what: list[str], model, n_samples: int) -> dict:
    """The generated C in a C harness, per set of compiler flags (taken in turn) [ns per call]."""
    robot, model_name = model.robot, model.name
    out = {}
    print(f"\nC harness (ns per call, median of batches; robot {robot.name}, model {model_name}); "
          f"{REPEATS} runs per flag set, taken in turn, and the middle one shown")
    print(f"{'':<44s} {'median':>10s} {'p5':>10s} {'p95':>10s} {'p99':>10s}")
    exes = {}
    for label, flags in (("-O2", ()), ("-O2 " + " ".join(FMA_FLAGS), FMA_FLAGS),
                         ("-O2 " + " ".join(NATIVE_FLAGS), NATIVE_FLAGS)):
        try:
            exes[label] = (flags, build_c_harness(folder, what, flags, model))
        except RuntimeError as exc:
            print(f"  ({label}: not available here: {str(exc).splitlines()[0][:100]})")
    # In turn, so that a slow spell of a shared machine (they last seconds) hits one run of
    # each flag set rather than all runs of one.
    runs = {label: [] for label in exes}
    for _ in range(REPEATS):
        for label, (_, exe) in exes.items():
            runs[label].append(run_c_exe(exe, n_samples))
    for label, (flags, _) in exes.items():
        c = middle_run(runs[label])
        print(f"  flags: {STRICT_CFLAGS} {' '.join(flags)}")
        baseline = c.get(BASELINE)
        if baseline is not None:
            print(format_row("C fk_jacobian, CasADi's codegen (baseline)", baseline, scale=1.0, unit="ns")
                  + f"  (max |difference| from ours {c['baseline_max_abs_diff']:.1e})")
        for name, st in c.items():
            if name in ("ik_converged", "baseline_max_abs_diff", BASELINE):
                continue
            target = TARGETS_NS.get(name)
            flag = "" if target is None else f"  <= {target:g} ns: {'yes' if st['median'] <= target else 'NO'}"
            ratio = baseline if name == "fk_jacobian" else None
            medians = " / ".join(f"{m:.0f}" for m in st["run_medians"])
            print(format_row(f"C {name}", st, scale=1.0, unit="ns", baseline=ratio) + flag
                  + f"  (run medians {medians})")
        if "ik_converged" in c:
            ok, n = c["ik_converged"]
            print(f"  IK runs converged: {ok}/{n} (one start each, from the rest lengths)")
        out[label] = c
    return out


def _time_python(folder: Path, what: list[str], model, quick: bool) -> dict:
    """The same calls through Python, beside the toolkit's own [s per call]."""
    robot = model.robot
    print("\nthe same calls through Python (us per call)")
    print(header())
    lib = load(folder)
    b = robot.feasible_length_bounds
    rng = np.random.default_rng(0)
    q = b[:, 0] + rng.random(robot.n_actuators) * (b[:, 1] - b[:, 0])
    calls = 2000 if quick else 20000
    py = {}
    py["model.fk_jacobian (toolkit, compiled)"] = summary(per_call_times(lambda: model.fk_jacobian(q), calls=calls))
    py["codegen.load(...).fk_jacobian"] = summary(per_call_times(lambda: lib.fk_jacobian(q), calls=calls))
    raw = lib._call_fkj
    py["codegen ctypes call only (no copies)"] = summary(per_call_times(raw, calls=calls))
    base = py["model.fk_jacobian (toolkit, compiled)"]
    for k, st in py.items():
        print(format_row(k, st, baseline=base if k != next(iter(py)) else None))
    if "controller" in what:

        T = model.fk(q)
        ref = T[:3, 3] + np.array([0.01, -0.01, 0.005])
        cc = lib.controller(0.01)
        cc.set_reference(ref)
        ctrl_calls = calls // 10
        st_c = summary(per_call_times(lambda: cc.step(q), calls=ctrl_calls, batch=20))
        py_ctrl = ResolvedRateController(model, 0.01)
        st_py = summary(per_call_times(lambda: py_ctrl.step(q, ref), calls=ctrl_calls, batch=20))
        print(format_row("ResolvedRateController.step (default)", st_py))
        print(format_row("codegen controller step via ctypes", st_c, baseline=st_py))
        py["ResolvedRateController.step (default)"], py["codegen controller step"] = st_py, st_c
    if "ik" in what:

        ik = lib.ik()
        Q = b[:, 0] + rng.random((64, robot.n_actuators)) * (b[:, 1] - b[:, 0])
        P = [model.fk(x)[:3, 3] for x in Q]
        it = iter(range(10**9))
        st_ik = summary(per_call_times(lambda: ik.solve(P[next(it) % 64]), calls=calls // 10, batch=1))
        it2 = iter(range(10**9))
        st_pik = summary(per_call_times(lambda: solve_ik(model, P[next(it2) % 64], restarts=0),
                                        calls=calls // 20, batch=1))
        print(format_row("ccik.solve_ik (restarts=0)", st_pik))
        print(format_row("codegen IK solve via ctypes", st_ik, baseline=st_pik))
        py["ccik.solve_ik"], py["codegen ik solve"] = st_pik, st_ik
    return py


def run(args) -> dict:
    robot = load_robot(getattr(args, "robot", None) or "octarm")
    model_name = getattr(args, "model", None) or "allen"
    quick = getattr(args, "quick", False)
    n_samples = 300 if quick else 2000
    model = make_model(robot, model_name)
    info = machine_info()
    print_machine(info)
    what = ["fk", "jacobian", "controller", "ik"]
    results = {"machine": info, "robot": robot.name, "model": model_name, "c": {}, "python": {}}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "gen"
        try:
            generate(model, folder, what=what)
        except ValueError as exc:  # e.g. a nonlinear actuator map: controller not generated
            print(f"note: {exc}; timing FK + Jacobian only")
            what = ["fk", "jacobian"]
            generate(model, folder, what=what)
        results["c"] = _time_c(folder, what, model, n_samples)
        results["python"] = _time_python(folder, what, model, quick)
    return results
