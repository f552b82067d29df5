"""`ccik bench calibrate`: calibration fit time for 60 and 1,000 samples beside
scipy.optimize.least_squares (finite differences, and the same exact Jacobian) and CasADi's
IPOPT in the same run; the BLAS thread limit at 1,000 samples (as shipped, the limit lifted, and
a one-thread process, interleaved, CPU and wall time, load average); then the statistical
acceptance runs (coverage of the standard errors over 50 seeds, outliers with and without the
robust loss, degenerate data).
"""

from __future__ import annotations

import os
import time

import numpy as np

from .. import so3
from ..calibrate.problem import CalibrationProblem
from . import machine_info, print_machine, summary


def _problem_of(result, data):
    """The calibration's own residual (scaled coordinates) at its start, for the baselines."""
    theta0 = np.array([p.nominal for p in result.parameters])
    kept = np.array([i for i, p in enumerate(result.parameters) if p.status == "fitted"])
    problem = CalibrationProblem(result.functions, result.layout, data.inputs, data.tip_positions, None, 5e-4)
    problem.nominal, problem.rotation_guess = theta0.copy(), result.rotation_guess
    shift = theta0 - result.layout.nominal
    problem.lower, problem.upper = result.layout.lower + shift, result.layout.upper + shift
    fun, theta_of, _ = problem.scaled_objective(kept, theta0, None)
    s = problem.scales[kept]
    lo = (problem.lower[kept] - theta0[kept]) / s
    hi = (problem.upper[kept] - theta0[kept]) / s
    return problem, kept, theta0, fun, theta_of, lo, hi


def _rms(problem, theta):
    return float(np.sqrt(np.mean(np.sum(problem.residuals(theta) ** 2, axis=1))))


def _timed(fn, repeats):
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return summary(times), out


def _ipopt(result, data, problem, kept, theta0):
    import casadi as ca

    N = len(data)
    s = problem.scales[kept]
    E = np.zeros((len(theta0), len(kept)))
    E[kept, np.arange(len(kept))] = s
    x = ca.MX.sym("x", len(kept))
    theta = ca.DM(theta0) + ca.DM(E) @ x
    f_y = result.functions.mapped(N, False)
    y = f_y(ca.DM(data.inputs.T), theta, ca.DM(result.rotation_guess.reshape(-1, order="F")))
    r = ca.vec(y - ca.DM(data.tip_positions.T))
    solver = ca.nlpsol("calibration_ipopt", "ipopt", {"x": x, "f": 0.5 * ca.sumsqr(r)},
                       {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-12,
                        "ipopt.max_iter": 200})

    def run():
        sol = solver(x0=np.zeros(len(kept)))
        th = theta0.copy()
        th[kept] = theta0[kept] + s * np.array(sol["x"]).ravel()
        return th, solver.stats().get("return_status", "?")

    return run


def run(args) -> dict:
    from ..robot_file import load_robot

    info = machine_info()
    print_machine(info)
    robot = load_robot(args.robot or "octarm")
    quick = bool(getattr(args, "quick", False))
    out: dict = {"machine": info, "robot": robot.name, "fits": {}}
    print(f"robot {robot.name}, model allen, synthetic data (0.5 mm noise, the generator's perturbations); "
          "times per fit without cross-validation [ms], one BLAS thread for every row")
    print(f"{'':<52s} {'median':>9s} {'p5':>9s} {'p95':>9s}   rms [mm]  ratio vs ccik")
    try:
        from scipy.optimize import least_squares
    except ImportError:  # pragma: no cover
        least_squares = None
    from ..calibrate.blas import single_blas_thread

    with single_blas_thread():  # every row as calibrate runs: one BLAS thread (the section below)
        _fits(robot, quick, least_squares, out)
    out["blas_threads"] = blas_threads(robot, quick)
    out["acceptance"] = acceptance(robot, quick)
    return out


def _fits(robot, quick, least_squares, out):
    from ..calibrate import calibrate, synthetic_measurements

    for n in (60, 1000):
        syn = synthetic_measurements(robot, n, 5e-4, seed=1)
        data = syn.measurements
        calibrate(robot, data, cv_folds=0)  # first use builds the symbolic functions
        reps = (3 if quick else 9) if n == 60 else (1 if quick else 3)
        stats, res = _timed(lambda: calibrate(robot, data, cv_folds=0), reps)
        rows = {"ccik LM, exact Jacobian (calibrate, all steps)": (stats, res.rms_after)}
        problem, kept, theta0, fun, theta_of, lo, hi = _problem_of(res, data)
        x0 = np.zeros(len(kept))
        from ..calibrate.solver import levenberg_marquardt

        st, th = _timed(lambda: theta_of(levenberg_marquardt(fun, x0, lo, hi, 3, n).x), reps)
        rows["ccik LM alone, same residual as the rows below"] = (st, _rms(problem, th))
        if least_squares is not None:
            for label, jac in (("scipy least_squares trf, finite differences", "2-point"),
                               ("scipy least_squares trf, exact Jacobian", "exact")):
                def fit(jac=jac):
                    if jac == "exact":
                        r = least_squares(lambda x: fun(x)[0], x0, jac=lambda x: fun(x)[1], bounds=(lo, hi),
                                          method="trf", x_scale="jac", max_nfev=1000, xtol=1e-12, ftol=1e-12)
                    else:
                        r = least_squares(lambda x: fun(x)[0], x0, jac="2-point", bounds=(lo, hi), method="trf",
                                          x_scale="jac", max_nfev=10000, xtol=1e-12, ftol=1e-12)
                    return theta_of(r.x)
                st, th = _timed(fit, reps)
                rows[label] = (st, _rms(problem, th))
        try:
            ipopt = _ipopt(res, data, problem, kept, theta0)
            st, (th, status) = _timed(ipopt, reps)
            rows[f"CasADi IPOPT, exact Hessian ({status})"] = (st, _rms(problem, th))
        except Exception as exc:  # pragma: no cover - IPOPT missing from the CasADi build
            print(f"  IPOPT not available: {exc}")
        base = rows["ccik LM, exact Jacobian (calibrate, all steps)"][0]["median"]
        print(f"{n} samples, {len(kept)} free parameters:")
        for label, (st, rms) in rows.items():
            print(f"  {label:<50s} {st['median'] * 1e3:9.2f} {st['p5'] * 1e3:9.2f} {st['p95'] * 1e3:9.2f}"
                  f"   {rms * 1e3:8.4f}  {st['median'] / base:8.2f}x")
        out["fits"][n] = {label: {"seconds": st, "rms_m": rms} for label, (st, rms) in rows.items()}
        st, res_cv = _timed(lambda: calibrate(robot, data), 1 if n == 1000 else reps)
        print(f"  {'with 5-fold cross-validation (6 fits)':<50s} {st['median'] * 1e3:9.2f}")
        out["fits"][n]["with_cv_seconds"] = st


def blas_threads(robot, quick: bool = False, n: int = 1000) -> dict:
    """calibrate at n samples: as shipped (one BLAS thread inside), with the limit lifted (the
    BLAS's own thread count), and inside a process-wide one-thread limit (the reference),
    interleaved; process CPU time (all threads) and wall time, medians."""
    from ..calibrate import blas, calibrate, synthetic_measurements

    if not blas.available():
        print("\nBLAS threads: threadpoolctl is not installed, so calibration runs with the BLAS's own threads "
              "(pip install threadpoolctl)")
        return {"available": False}
    from threadpoolctl import threadpool_limits

    data = synthetic_measurements(robot, n, 5e-4, seed=1).measurements
    calibrate(robot, data, cv_folds=0)  # built and warm
    threads = blas.blas_threads()

    def shipped():
        calibrate(robot, data, cv_folds=0)

    def lifted():
        with blas.lifted():
            calibrate(robot, data, cv_folds=0)

    def one_thread():
        with threadpool_limits(limits=1):
            calibrate(robot, data, cv_folds=0)

    candidates = {"calibrate as shipped (one BLAS thread inside)": shipped,
                  f"calibrate with the limit lifted ({threads} BLAS threads)": lifted,
                  "calibrate in a one-thread process (reference)": one_thread}
    cpu = {k: [] for k in candidates}
    wall = {k: [] for k in candidates}
    load_before = os.getloadavg()
    for _ in range(2 if quick else 5):
        for label, fn in candidates.items():  # interleaved: the load drifts alike for all
            c0, w0 = time.process_time(), time.perf_counter()
            fn()
            cpu[label].append(time.process_time() - c0)
            wall[label].append(time.perf_counter() - w0)
    load_after = os.getloadavg()
    ref = "calibrate in a one-thread process (reference)"
    print(f"\nBLAS threads, {n} samples, no cross-validation; load average {load_before[0]:.2f} before, "
          f"{load_after[0]:.2f} after, {os.cpu_count()} cores; medians of {len(cpu[ref])} interleaved runs")
    print(f"  {'':<52s} {'CPU [s]':>9s} {'wall [s]':>9s}  CPU / ref  wall / ref")
    out = {"load_average": [load_before, load_after], "blas_threads": threads}
    for label in candidates:
        c, w = float(np.median(cpu[label])), float(np.median(wall[label]))
        cr, wr = c / float(np.median(cpu[ref])), w / float(np.median(wall[ref]))
        print(f"  {label:<52s} {c:9.3f} {w:9.3f}  {cr:8.2f}x  {wr:8.2f}x")
        out[label] = {"cpu_s": c, "wall_s": w, "cpu_ratio": cr, "wall_ratio": wr}
    return out


def acceptance(robot, quick: bool = False) -> dict:
    """The issue's statistical acceptance figures (the same runs as tests/test_calibrate.py)."""
    from ..calibrate import calibrate, synthetic_measurements

    def heldout(result, truth, seed):
        test = synthetic_measurements(robot, 300, 5e-4, seed=seed, truth=truth)
        e = result.predict(pressures=test.measurements.pressures) - test.measurements.tip_positions
        return float(np.sqrt(np.mean(np.sum(e**2, axis=1)))), test.noise_rms

    out = {}
    runs = 10 if quick else 50
    ratios, before, coverage, all_in, verdict_ok = [], [], {}, 0, 0
    t0 = time.perf_counter()
    for seed in range(runs):
        syn = synthetic_measurements(robot, 60, 5e-4, seed=100 + seed)
        res = calibrate(robot, syn.measurements, cv_folds=0)
        verdict_ok += res.ok
        rms, floor = heldout(res, syn.truth, 20_000 + seed)
        ratios.append(rms / floor)
        before.append(res.rms_before)
        eq = _equivalent_truth(syn.truth, robot, res)
        inside = True
        for p in res.parameters:
            if p.status == "fitted":
                ok = abs(p.fitted - eq[p.name]) <= 3 * p.standard_error
                coverage.setdefault(p.name, []).append(ok)
                inside &= ok
        all_in += inside
    cov = {k: float(np.mean(v)) for k, v in coverage.items()}
    worst = min(cov, key=cov.get)
    print(f"\n{runs} seeded runs, 60 samples, 0.5 mm noise ({time.perf_counter() - t0:.1f} s):")
    print(f"  held-out RMS / noise floor: median {np.median(ratios):.3f}, max {np.max(ratios):.3f}; "
          f"{sum(r <= 1.10 for r in ratios)}/{runs} runs within 1.10")
    print(f"  RMS before calibration: min {min(before) * 1e3:.1f} mm, median {np.median(before) * 1e3:.1f} mm")
    print(f"  truth within 3 standard errors: worst parameter {worst} {cov[worst]:.0%} of runs (target >= 95 %); "
          f"all {len(cov)} at once in {all_in}/{runs} runs")
    print(f"  verdict ok (constant-curvature truth, no cross-validation): {verdict_ok}/{runs} runs")
    out["runs"] = {"verdict_ok": verdict_ok, "heldout_over_floor": ratios, "rms_before_m": before, "coverage": cov, "all_inside": all_in}

    syn = synthetic_measurements(robot, 60, 5e-4, seed=11, outlier_fraction=0.05)
    rows = {}
    for label, kw in (("linear (no robust loss)", {}), ("soft_l1", {"loss": "soft_l1"}), ("huber", {"loss": "huber"})):
        res = calibrate(robot, syn.measurements, cv_folds=0, **kw)
        rows[label] = heldout(res, syn.truth, 30_011)
    print(f"\n5 % outliers (1-5 cm), 60 samples: held-out RMS on inliers / noise floor (target <= 1.20 robust):")
    for label, (rms, floor) in rows.items():
        print(f"  {label:<28s} {rms * 1e3:7.3f} mm  = {rms / floor:5.2f} x floor")
    out["outliers"] = {k: {"rms_m": v[0], "floor_m": v[1]} for k, v in rows.items()}

    truth = synthetic_measurements(robot, 2, seed=3).truth
    for i in range(robot.n_sections):
        truth[f"offset[{i}]"] = 0.0
    plane = calibrate(robot, synthetic_measurements(robot, 60, 5e-4, seed=3, truth=truth, plane=True).measurements)
    idle = calibrate(robot, synthetic_measurements(robot, 60, 5e-4, seed=5, idle_sections=(1,)).measurements)
    print("\ndegenerate data:")
    print(f"  one bending plane: {plane.identifiability.message}")
    print(f"  section 1 never actuated: {idle.identifiability.message}")
    from ..calibrate import Measurements

    one = synthetic_measurements(robot, 1, 5e-4, seed=3).measurements
    copies = calibrate(robot, Measurements(pressures=np.repeat(one.pressures, 60, axis=0),
                                           tip_positions=np.repeat(one.tip_positions, 60, axis=0)))
    five = synthetic_measurements(robot, 5, 5e-4, seed=6).measurements
    repeated = calibrate(robot, Measurements(pressures=np.tile(five.pressures, (12, 1)),
                                             tip_positions=np.tile(five.tip_positions, (12, 1))))
    print(f"  60 copies of one sample: ok={copies.ok} ({copies.status})")
    print(f"  5 distinct samples repeated to 60: ok={repeated.ok} ({repeated.status})")
    out["degenerate"] = {"plane": plane.identifiability.unidentifiable, "idle": idle.identifiability.unidentifiable,
                         "copies_of_one": copies.status, "five_repeated": repeated.status}
    return out


def _equivalent_truth(truth, robot, result):
    """The truth in the fit's gauge (Allen): ψ0 of section 0 at nominal (base yaw and marker
    absorb it) and the threshold pressures at nominal (L0 absorbs g·Δp0)."""
    from ..calibrate.measurement_model import rotation_matrix

    eq = dict(truth)
    b = truth["offset[0]"] - robot.sections[0].offset
    Rz = rotation_matrix([0, 0, b])
    for i, s in enumerate(robot.sections):
        eq[f"offset[{i}]"] = truth[f"offset[{i}]"] - b
        eq[f"rest_length[{i}]"] = truth[f"rest_length[{i}]"] - truth[f"gain[{i}]"] * (
            truth[f"reference_pressure[{i}]"] - s.actuators[0].reference_pressure)  # (shared maps here)
    m = Rz.T @ np.array([truth[f"marker_offset[{a}]"] for a in "xyz"])
    Rb = rotation_matrix([truth[f"base_rotation[{a}]"] for a in "xyz"]) @ Rz
    r_rel = so3.log(result.rotation_guess.T @ Rb)
    for k, a in enumerate("xyz"):
        eq[f"marker_offset[{a}]"] = m[k]
        eq[f"base_rotation[{a}]"] = r_rel[k]
    return eq
