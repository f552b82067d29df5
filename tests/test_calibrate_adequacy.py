"""Can the model class explain the data: the adequacy verdict (repeats, neighbouring residuals,
cross-validated against in-sample RMS, implausible parameter moves), degenerate data, and the
bundled data sets whose truth lies outside every constant-curvature model."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys

import numpy as np
import pytest

import ccik
from ccik.calibrate import Measurements, calibrate, synthetic_measurements
from ccik.calibrate.adequacy import (command_groups, expected_cv_ratio, f_tail, neighbour_correlation,
                                     noise_from_repeats, permutation_moments)
from ccik.calibrate.fit import group_folds
from ccik.calibrate.plausibility import implausible_moves
from ccik.calibrate.result import ParameterEstimate
from conftest import ROOT

OCTARM = ccik.load_robot("octarm")
DATA = ROOT / "problems" / "calibration"
CC_MODELS = [("allen", {}), ("jones", {}), ("godage", {}), ("walker_frazelle", {})]


def _generator():
    spec = importlib.util.spec_from_file_location("calibration_generate", DATA / "generate.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _with_repeats(distinct, copies, noise, seed):
    """Synthetic octarm data: `distinct` commands, each measured `copies` times (fresh noise)."""
    rng = np.random.default_rng(seed)
    from ccik.calibrate.synthetic import sample_pressures

    P = np.repeat(sample_pressures(OCTARM, distinct, rng), copies, axis=0)
    return synthetic_measurements(OCTARM, len(P), noise, seed=seed, pressures=P)


# --- the statistics ---------------------------------------------------------------------------
def test_noise_from_repeats_estimates_the_true_noise():
    syn = _with_repeats(40, 3, 5e-4, seed=4)
    labels, first = command_groups(syn.measurements.pressures)
    assert len(first) == 40 and np.bincount(labels).tolist() == [3] * 40
    sigma, dof = noise_from_repeats(syn.measurements.tip_positions, labels)
    assert dof == 3 * (120 - 40)
    # Exactly the pooled within-group scatter of the added noise (the clean tips repeat) ...
    e = syn.noise.reshape(40, 3, 3)
    pooled = np.sqrt(np.sum((e - e.mean(axis=1, keepdims=True)) ** 2) / dof)
    assert sigma == pytest.approx(pooled, rel=1e-9)
    # ... and within 4 standard deviations of the chi estimate (1/√(2·dof) relative) of the truth.
    assert abs(sigma / 5e-4 - 1) < 4 / np.sqrt(2 * dof)


def test_no_repeats_give_no_noise_estimate():
    syn = synthetic_measurements(OCTARM, 30, 5e-4, seed=1)
    labels, _ = command_groups(syn.measurements.pressures)
    sigma, dof = noise_from_repeats(syn.measurements.tip_positions, labels)
    assert dof == 0 and np.isnan(sigma)


@pytest.mark.parametrize("F,d1,d2", [(2.0, 10, 60), (3.0, 221, 60), (1.5, 100, 200), (5.0, 20, 30), (1.2, 300, 300)])
def test_f_tail_matches_scipy(F, d1, d2):
    stats = pytest.importorskip("scipy.stats")
    exact = stats.f.sf(F, d1, d2)
    assert 1 / 1.25 < f_tail(F, d1, d2) / exact < 1.25


def test_neighbour_correlation_separates_noise_from_a_smooth_error():
    rng = np.random.default_rng(0)
    X = rng.uniform(-1, 1, size=(80, 3))
    noise = rng.normal(size=(80, 3))
    smooth = np.column_stack([np.sin(2 * X[:, 0]), X[:, 1] ** 2, X[:, 0] * X[:, 2]]) + 0.1 * noise
    _, z_noise = neighbour_correlation(noise, X)
    I, z_smooth = neighbour_correlation(smooth, X)
    assert abs(z_noise) < 3 and z_smooth > 6 and I > 0.3


def test_permutation_moments_match_random_permutations():
    rng = np.random.default_rng(5)
    G, k = 30, 4
    r = rng.standard_t(4, size=(G, 3)) + np.array([0.0, 1.0, 0.0]) * rng.normal(size=(G, 1))
    r -= r.mean(axis=0)
    nb = np.array([rng.choice(np.delete(np.arange(G), i), k, replace=False) for i in range(G)])
    a, b = np.repeat(np.arange(G), k), nb.ravel()
    samples = np.array([np.sum(r[p[a]] * r[p[b]]) for p in (rng.permutation(G) for _ in range(40000))])
    mean, var = permutation_moments(r, a, b)
    sd = np.sqrt(var)
    assert abs(samples.mean() - mean) < 4 * sd / np.sqrt(samples.size)
    assert samples.std() == pytest.approx(sd, rel=0.03)  # Monte Carlo error of an sd: ~0.4 %, heavy tails


def test_expected_cv_ratio_is_the_linear_least_squares_value():
    # Monte Carlo of ordinary least squares, 5-fold: held-out over in-sample RMS.
    rng = np.random.default_rng(2)
    m, p, ratios = 150, 20, []
    for _ in range(200):
        A, y = rng.normal(size=(m, p)), rng.normal(size=m)
        r_in = y - A @ np.linalg.lstsq(A, y, rcond=None)[0]
        held = np.empty(m)
        for fold in np.array_split(rng.permutation(m), 5):
            train = np.setdiff1d(np.arange(m), fold)
            held[fold] = y[fold] - A[fold] @ np.linalg.lstsq(A[train], y[train], rcond=None)[0]
        ratios.append(np.sqrt(np.mean(held**2) / np.mean(r_in**2)))
    assert np.mean(ratios) == pytest.approx(expected_cv_ratio(m, p, 5), rel=0.03)


def test_implausible_moves_are_named_with_their_standard_errors():
    rows = [ParameterEstimate("marker_offset[z]", "m", 0.0, 0.072, 0.011, float("nan"), "fitted"),
            ParameterEstimate("marker_offset[x]", "m", 0.0, 0.02, 0.001, float("nan"), "fitted"),  # 2 cm: plausible
            ParameterEstimate("rest_length[2]", "m", 0.26, 0.182, 0.01, -30.0, "fitted"),
            ParameterEstimate("radius[2]", "m", 0.024, 0.0272, 0.0005, 13.0, "fitted"),  # 13 %: plausible
            ParameterEstimate("rest_length[1]", "m", 0.28, 0.18, 0.2, -36.0, "fitted"),  # within its error
            ParameterEstimate("radius[0]", "m", 0.04, 0.06, float("nan"), 50.0, "fixed: unidentifiable")]
    moved = implausible_moves(rows)
    assert len(moved) == 2
    assert moved[0].startswith("marker_offset[z] +72.0 mm") and "standard error 11 mm" in moved[0]
    assert moved[1].startswith("rest_length[2] -30 %") and "standard error 10 mm" in moved[1]


# --- degenerate data --------------------------------------------------------------------------
def test_copies_of_one_sample_are_not_ok():
    m = synthetic_measurements(OCTARM, 1, 5e-4, seed=3).measurements
    one = Measurements(pressures=np.repeat(m.pressures, 60, axis=0), tip_positions=np.repeat(m.tip_positions, 60, axis=0))
    res = calibrate(OCTARM, one)
    assert not res.ok and res.status == "too_few_distinct_commands"
    assert res.message.startswith("1 distinct commands (60 samples") and res.n_distinct == 1
    assert "too few distinct commands" in res.cv_note


def test_five_distinct_samples_repeated_are_not_ok():
    syn = _with_repeats(5, 12, 5e-4, seed=6)
    res = calibrate(OCTARM, syn.measurements)
    assert not res.ok and res.status == "too_few_distinct_commands"
    assert "5 distinct commands (60 samples" in res.message


@pytest.mark.parametrize("jitter", [1e-9, 1e-5])
def test_commands_within_the_relative_tolerance_count_once(jitter):
    """60 commands that differ by jitter × k (relative; 1e-5 is 3 Pa at 300 kPa) are one command;
    commands 1 % apart are not."""
    rng = np.random.default_rng(2)
    from ccik.calibrate.synthetic import sample_pressures

    p0 = sample_pressures(OCTARM, 1, rng)[0]
    near = p0 * (1 + jitter * np.arange(60))[:, None]
    assert len(command_groups(near)[1]) == 1
    apart = p0 * (1 + 0.01 * np.arange(60))[:, None]
    assert len(command_groups(apart)[1]) == 60


def test_jittered_copies_of_one_sample_are_not_ok():
    rng = np.random.default_rng(5)
    from ccik.calibrate.synthetic import sample_pressures

    P = sample_pressures(OCTARM, 1, rng)[0] * (1 + 1e-5 * np.arange(60))[:, None]
    syn = synthetic_measurements(OCTARM, len(P), 3e-4, seed=5, pressures=P)
    result = calibrate(OCTARM, syn.measurements)
    assert not result.ok and result.status == "too_few_distinct_commands" and result.n_distinct == 1


def test_a_fit_that_determines_few_of_its_parameters_is_not_ok():
    """Commands that move only section 0 along one line: sections 1 and 2 stay one rigid body,
    so their radii and offsets cannot be seen; the fit says so by name and is not ok."""
    from ccik.calibrate.synthetic import sample_pressures

    P = sample_pressures(OCTARM, 30, np.random.default_rng(3))
    P[:, 3:] = P[0, 3:]
    P[:, 1:3] = P[:, [0]] * np.array([0.5, 0.25])
    syn = synthetic_measurements(OCTARM, len(P), 3e-4, seed=3, pressures=P)
    result = calibrate(OCTARM, syn.measurements)
    assert not result.ok and result.status == "unidentifiable"
    assert result.identifiability.rank < 0.5 * result.identifiability.n_selected
    for name in ("radius[1]", "offset[1]", "radius[2]", "offset[2]"):
        assert name in result.message


def test_folds_split_by_distinct_command():
    labels = np.repeat(np.arange(23), [1, 2, 3] * 7 + [4, 1])
    folds = group_folds(labels, 5, seed=1)
    assert sorted(np.concatenate(folds).tolist()) == list(range(len(labels)))
    for fold in folds:
        inside = set(labels[fold].tolist())
        assert not inside & set(labels[np.setdiff1d(np.arange(len(labels)), fold)].tolist())


def test_repeats_count_once_in_the_identifiability_analysis():
    # Noise-free repeats: the same least-squares problem, weighted ×3; identifiability, fixed set
    # and condition number must be those of the distinct commands alone.
    syn = synthetic_measurements(OCTARM, 20, 0.0, seed=8)
    m = syn.measurements
    tripled = Measurements(pressures=np.repeat(m.pressures, 3, axis=0), tip_positions=np.repeat(m.tip_positions, 3, axis=0))
    once, three = calibrate(OCTARM, m, cv_folds=0), calibrate(OCTARM, tripled, cv_folds=0)
    assert three.n_distinct == 20 and three.identifiability.unidentifiable == once.identifiability.unidentifiable
    assert three.identifiability.condition_number == pytest.approx(once.identifiability.condition_number, rel=1e-6)


# --- constant-curvature truth: the verdict stays ok ---------------------------------------------
def _verdicts(seeds):
    bad = []
    for seed in seeds:
        res = calibrate(OCTARM, synthetic_measurements(OCTARM, 60, 5e-4, seed=500 + seed).measurements)
        if not res.ok:
            bad.append((seed, res.status, res.message))
    return bad


def test_constant_curvature_truth_stays_ok_quick():
    assert _verdicts(range(5)) == []


@pytest.mark.slow
def test_constant_curvature_truth_stays_ok_in_49_of_50_seeds():
    bad = _verdicts(range(50))
    assert len(bad) <= 1, bad


def test_constant_curvature_truth_with_repeats_stays_ok():
    # The lack-of-fit test against the measured noise does not fire on an adequate model.
    for seed in (1, 2, 3):
        res = calibrate(OCTARM, _with_repeats(30, 3, 5e-4, seed=seed).measurements)
        assert res.ok, res.message
        assert res.adequacy.repeat_dof == 180 and res.adequacy.lack_of_fit_p > 1e-3


# --- truth outside the constant-curvature class ---------------------------------------------------
@pytest.mark.parametrize("model,opts", CC_MODELS)
def test_rod_truth_is_inadequate_for_every_constant_curvature_model(model, opts):
    data = ccik.load_measurements(DATA / "octarm_rod.csv")
    res = calibrate(OCTARM, data, model=model, **opts)  # default settings: no measurement_noise
    assert not res.ok and res.status == "model_inadequate", res.message
    assert res.message.startswith(f"the {model} model cannot explain these data")
    assert res.adequacy.repeat_dof > 0 and res.adequacy.repeat_noise == pytest.approx(3e-4, rel=0.25)
    assert res.adequacy.neighbour_z > 4
    from ccik.calibrate.report import report_markdown

    assert "Can the model explain the data?" in report_markdown(res, None, None)


@pytest.mark.parametrize("model,opts", CC_MODELS)
def test_bundled_droop_set_is_inadequate_and_names_the_absorbed_parameters(model, opts):
    res = calibrate(OCTARM, ccik.load_measurements(DATA / "octarm_droop.csv"), model=model, **opts)
    assert not res.ok and res.status == "model_inadequate", res.message
    names = [m.split(" ", 1)[0] for m in res.implausible]
    assert "marker_offset[z]" in names and "rest_length[2]" in names  # true marker z +22 mm, fitted -48
    assert "implausible parameters: " in res.message and "standard error" in res.message


def test_suggests_the_rod_model_for_every_other_model():
    from ccik.calibrate.fit import _suggestion
    from ccik.model import MODEL_NAMES

    assert all("model='cosserat'" in _suggestion(m) for m in MODEL_NAMES)
    assert _suggestion("cosserat") == ""


def test_cli_exits_non_zero_with_one_line_reason_for_an_inadequate_model():
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    run = subprocess.run([sys.executable, "-m", "ccik", "calibrate", "--measured", str(DATA / "octarm_rod.csv"),
                          "--folds", "0"], capture_output=True, text=True, env=env, cwd=ROOT)
    assert run.returncode == 1
    errors = [line for line in run.stderr.splitlines() if line.startswith("ccik: error:")]
    assert len(errors) == 1 and "the allen model cannot explain these data" in errors[0]
    assert "Traceback" not in run.stderr


# --- the data generator ---------------------------------------------------------------------------
def test_rod_simulator_without_load_is_the_constant_curvature_arc():
    gen = _generator()
    from ccik.calibrate.synthetic import sample_pressures

    P = sample_pressures(OCTARM, 8, np.random.default_rng(1))
    tips = gen.rod_tips(OCTARM, P, weights=(0.0, 0.0, 0.0), variation=0.0)
    model = ccik.make_model(OCTARM, "allen")
    arcs = np.array([model.fk(OCTARM.lengths_from_pressures(p))[:3, 3] for p in P])
    assert np.abs(tips - arcs).max() < 1e-12


def test_rod_simulator_matches_the_cantilever_under_uniform_weight():
    # Straight (lowest pressures), gravity across the axis, one EI and one weight throughout:
    # the tip deflects by wL⁴/(8EI) for a small load.
    gen = _generator()
    p = np.array([s.actuators[0].pressure_limits[0] for s in OCTARM.sections for _ in range(3)])
    L = sum(np.mean(OCTARM.lengths_from_pressures(p)[3 * i:3 * i + 3]) for i in range(3))
    w_rest, EI = 0.01, 50.0
    w = w_rest * sum(s.rest_length for s in OCTARM.sections) / L  # per current length
    tip = gen.rod_tips(OCTARM, p[None], weights=(w_rest,) * 3, stiffness=(EI,) * 3, stiffening=0.0, variation=0.0,
                       gravity=(1.0, 0.0, 0.0))[0]
    assert tip[0] == pytest.approx(w * L**4 / (8 * EI), rel=2e-3)


def test_length_data_carry_no_true_rest_length():
    syn = synthetic_measurements(ccik.load_robot("tdcr2"), 10, 1e-4, seed=0)
    assert syn.measurements.input_kind == "lengths"
    assert not [k for k in syn.truth if k.startswith("rest_length[")]
    assert "radius[0]" in syn.truth


def test_generator_writes_no_true_rest_length_for_length_data(tmp_path):
    gen = _generator()
    path = gen.write("tdcr2", tmp_path / "t.csv", 12, 0.05, 3)
    comments = [line for line in path.read_text().splitlines() if line.startswith("#")]
    assert any("radius[0]" in line for line in comments)
    assert not any("rest_length" in line for line in comments)


def test_outliers_under_a_robust_loss_are_not_taken_for_lack_of_fit():
    from ccik.calibrate.synthetic import sample_pressures

    P = np.repeat(sample_pressures(OCTARM, 30, np.random.default_rng(9)), 3, axis=0)
    syn = synthetic_measurements(OCTARM, len(P), 5e-4, seed=9, pressures=P, outlier_fraction=0.05)
    linear = calibrate(OCTARM, syn.measurements, cv_folds=0)
    robust = calibrate(OCTARM, syn.measurements, cv_folds=0, loss="soft_l1")
    assert robust.ok, robust.message
    assert robust.adequacy.lack_of_fit_p > 1e-3
    assert linear.adequacy.lack_of_fit_p < robust.adequacy.lack_of_fit_p  # the outliers weigh on a linear fit


def test_every_failed_leave_one_out_fold_is_named():
    from types import SimpleNamespace

    from ccik.calibrate.table3 import _held_out_errors

    from ccik.calibrate.synthetic import sample_pressures

    P = sample_pressures(OCTARM, 6, np.random.default_rng(2))
    model = ccik.make_model(OCTARM, "allen")
    tips = np.array([model.fk(OCTARM.lengths_from_pressures(p))[:3, 3] for p in P])  # the nominal robot exactly
    tips[0] += [10.0, 0.0, 0.0]  # far beyond half the robot's length: every fold that trains on it fails
    measured = SimpleNamespace(configurations=[f"CFG{k}" for k in range(6)])
    failures = {}
    errors, _ = _held_out_errors("allen", {}, OCTARM, None, None, P, tips, list(range(6)), measured, failures)
    assert np.isfinite(errors).all()  # no fold is dropped from the mean
    assert failures["allen"].startswith("5 of 6 leave-one-out fits failed")
    for k in range(1, 6):
        assert f"CFG{k} left out" in failures["allen"]


def test_a_cross_validated_rms_far_above_the_in_sample_one_is_evidence():
    from ccik.calibrate.adequacy import assess

    rng = np.random.default_rng(3)
    tips, r = rng.normal(size=(60, 3)), 5e-4 * rng.normal(size=(60, 3))
    labels = np.arange(60)
    expected = expected_cv_ratio(180, 20, 5)
    rms = float(np.sqrt(np.mean(np.sum(r**2, axis=1))))
    fine = assess(tips, r, tips + r, labels, 20, 1.5 * expected * rms, rms, 5)
    over = assess(tips, r, tips + r, labels, 20, 2.5 * expected * rms, rms, 5)
    assert not fine.inadequate and fine.cv_ratio == pytest.approx(1.5 * expected)
    assert over.inadequate and "model error or overfitting" in over.evidence[0]


def test_nearest_neighbours_in_blocks_match_brute_force():
    from ccik.calibrate.adequacy import nearest_neighbours

    X = np.random.default_rng(4).normal(size=(50, 3))
    D = np.linalg.norm(X[:, None] - X[None], axis=-1)
    np.fill_diagonal(D, np.inf)
    brute = np.sort(np.argsort(D, axis=1)[:, :3], axis=1)
    assert (np.sort(nearest_neighbours(X, 3, chunk=7), axis=1) == brute).all()


# --- the measurement floor: duplicates, a tracker's rounding, noise-free data ----------------------
def test_noise_floor_is_the_rounding_step_over_root_twelve():
    rng = np.random.default_rng(0)
    q = 5e-4
    tips = np.round(rng.uniform(-0.3, 0.3, size=(50, 3)) / q) * q
    from ccik.calibrate.adequacy import noise_floor, resolution_of

    assert resolution_of(tips) == pytest.approx(q, rel=1e-9)
    assert noise_floor(tips) == pytest.approx(q / np.sqrt(12.0), rel=1e-9)
    assert resolution_of(rng.uniform(size=(50, 3))) == 0.0  # continuous values lie on no grid
    assert noise_floor(rng.uniform(size=(50, 3)), resolution=1e-3) == pytest.approx(1e-3 / np.sqrt(12.0))
    # exact duplicates average back only to a few ulps: that is at the floor, not a noise
    labels = np.repeat(np.arange(20), 3)
    dup = np.repeat(rng.uniform(-0.3, 0.3, size=(20, 3)), 3, axis=0)
    from ccik.calibrate.adequacy import measured_noise

    sigma, dof, _ = measured_noise(dup, labels)
    assert dof == 0 and np.isnan(sigma)


def test_exact_duplicate_rows_measure_no_noise_and_stay_ok():
    data = ccik.load_measurements(DATA / "octarm_synthetic.csv")
    rows = np.r_[np.arange(len(data)), np.arange(10), np.arange(10)]  # the first 10 rows ×3
    res = calibrate(OCTARM, data.subset(rows))
    assert res.ok and res.status == "converged", res.message
    assert res.adequacy.repeats_at_floor and res.adequacy.repeat_dof == 0


def _quantised(seed, step=5e-4, noise=5e-5):
    """40 commands, 10 of them measured 3 times, tips rounded to `step` [m] like a tracker."""
    from ccik.calibrate.synthetic import sample_pressures

    P = sample_pressures(OCTARM, 40, np.random.default_rng(seed))
    P = np.concatenate([P, np.repeat(P[:10], 2, axis=0)])
    syn = synthetic_measurements(OCTARM, len(P), noise, seed=seed, pressures=P).measurements
    return Measurements(pressures=syn.pressures, tip_positions=np.round(syn.tip_positions / step) * step)


@pytest.mark.parametrize("seed", [1, 3, 6])
def test_quantised_tracker_with_repeats_stays_ok_on_constant_curvature_truth(seed):
    res = calibrate(OCTARM, _quantised(seed))
    assert res.ok and res.status == "converged", res.message
    assert res.adequacy.noise_floor == pytest.approx(5e-4 / np.sqrt(12.0), rel=1e-6)


def test_noise_free_constant_curvature_data_stay_ok_quick():
    for seed in (1, 3, 6):  # the cross-validated/in-sample ratio of rounding-level residuals is no evidence
        res = calibrate(OCTARM, synthetic_measurements(OCTARM, 60, 0.0, seed=seed).measurements)
        assert res.ok, (seed, res.message)


@pytest.mark.slow
def test_noise_free_constant_curvature_data_stay_ok_in_12_seeds():
    bad = [(s, r.message) for s in range(12)
           if not (r := calibrate(OCTARM, synthetic_measurements(OCTARM, 60, 0.0, seed=s).measurements)).ok]
    assert bad == []
