"""Calibration review fixes: base frame held when not fitted, identifiability re-tested at the
solution, ψ0 multi-start and the noise floor, marker rotation, output hygiene. Truth: synthetic
data made here with make_model(truth).fk, independent of the calibration's measurement model."""

from __future__ import annotations

import dataclasses as dc
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import ccik

OCTARM = ccik.load_robot("octarm")
DATA = Path(__file__).resolve().parents[1] / "problems" / "calibration" / "octarm_synthetic.csv"


def _truth(robot, rng):
    sections = []
    for s in robot.sections:
        a = s.actuator
        sections.append(dc.replace(s, length_limits=None, rest_length=s.rest_length * (1 + 0.04 * rng.uniform(-1, 1)),
                                   radius=s.radius * (1 + 0.08 * rng.uniform(-1, 1)),
                                   offset=s.offset + 0.1 * rng.uniform(-1, 1),
                                   actuator=dc.replace(a, gain=a.gain * (1 + 0.1 * rng.uniform(-1, 1)))))
    return dc.replace(robot, sections=tuple(sections))


def _poses(truth, pressures, T, marker, marker_rotation=np.eye(3)):
    model = ccik.make_model(truth, "allen")
    out = []
    for p in pressures:
        G = T @ model.fk(truth.lengths_from_pressures(p), allow_outside_limits=True)
        H = np.eye(4)
        H[:3, :3] = G[:3, :3] @ marker_rotation
        H[:3, 3] = G[:3, 3] + G[:3, :3] @ marker
        out.append(H)
    return np.array(out)


def _pressures(rng, n):
    return rng.uniform(0, 0.8 * 620528, (n, 9))


def test_base_pose_left_out_is_the_identity_not_an_alignment():
    rng = np.random.default_rng(12)
    truth = _truth(OCTARM, rng)
    P = _pressures(rng, 50)
    Y = _poses(truth, P, np.eye(4), np.zeros(3))[:, :3, 3] + rng.normal(0, 5e-4, (50, 3))
    res = ccik.calibrate(OCTARM, ccik.Measurements(pressures=P, tip_positions=Y),
                         parameters=["geometry", "actuators"], cv_folds=0)
    assert res.ok, res.message
    np.testing.assert_array_equal(res.base_pose, np.eye(4))
    assert any("held at the identity" in n for n in res.notes)
    for fitted, true in zip(res.robot.sections, truth.sections):
        assert abs(fitted.rest_length - true.rest_length) < 2e-3  # the Kabsch-held fit was ~1.5 cm off
    # A given transform is held as given when the base pose is not fitted.
    T = np.eye(4)
    T[:3, 3] = [0.01, -0.02, 0.005]
    res2 = ccik.calibrate(OCTARM, ccik.Measurements(pressures=P, tip_positions=Y + T[:3, 3]),
                          parameters=["geometry", "actuators"], base_pose=T, cv_folds=0)
    np.testing.assert_allclose(res2.base_pose, T, atol=1e-15)
    assert abs(res2.rms_after - res.rms_after) < 1e-6
    with pytest.raises(ValueError, match="base_pose"):
        ccik.calibrate(OCTARM, ccik.Measurements(pressures=P, tip_positions=Y), base_pose="kabsch")


@pytest.mark.parametrize("factor", [0.2])
def test_identifiability_is_retested_at_the_solution(factor):
    start = dc.replace(OCTARM, sections=tuple(dc.replace(s, actuator=dc.replace(s.actuator, gain=s.actuator.gain * factor))
                                              for s in OCTARM.sections))
    reference = ccik.calibrate(OCTARM, DATA, cv_folds=0)
    res = ccik.calibrate(start, DATA, cv_folds=0)
    assert res.ok, res.message
    # Far from nominal the nominal-point test fixed radius[2] and marker_offset[z] (2 mm RMS);
    # re-tested at the solution they are fitted and the fit reaches the same floor.
    assert res.rms_after < 1.05 * reference.rms_after
    assert sorted(res.identifiability.unidentifiable) == sorted(reference.identifiability.unidentifiable)
    assert res.iterations > reference.iterations  # every stage counted


def test_offset_numbering_error_restarts_and_a_stuck_fit_is_not_ok():
    rng = np.random.default_rng(13)
    truth = _truth(OCTARM, rng)
    s = list(truth.sections)
    s[1] = dc.replace(s[1], offset=s[1].offset + 2 * np.pi / 3)
    truth = dc.replace(truth, sections=tuple(s))
    P = _pressures(rng, 50)
    Y = _poses(truth, P, np.eye(4), np.array([0.003, -0.004, 0.015]))[:, :3, 3] + rng.normal(0, 5e-4, (50, 3))
    data = ccik.Measurements(pressures=P, tip_positions=Y)
    res = ccik.calibrate(OCTARM, data, cv_folds=0)
    assert res.ok, res.message
    assert res.rms_after < 2 * np.sqrt(3) * 5e-4
    # Only the marker fitted: the residuals stay far above the stated noise → not ok, with why.
    stuck = ccik.calibrate(OCTARM, data, parameters=["marker_offset"], base_pose="identity",
                           measurement_noise=5e-4, cv_folds=0)
    assert not stuck.ok and "noise floor" in stuck.message


def test_marker_rotation_is_fitted_with_poses():
    rng = np.random.default_rng(15)
    truth = _truth(OCTARM, rng)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec([0.02, -0.03, 0.04]).as_matrix()
    T[:3, 3] = [0.01, -0.02, 0.015]
    Rm = Rotation.from_rotvec([0.17, 0.0, 0.0]).as_matrix()  # the marker body turned 10° about x
    P = _pressures(rng, 70)
    H = _poses(truth, P, T, np.array([0.003, -0.004, 0.015]), Rm)
    H[:, :3, 3] += rng.normal(0, 5e-4, (70, 3))
    res = ccik.calibrate(OCTARM, ccik.Measurements(pressures=P[:50], tip_poses=H[:50]), cv_folds=0)
    assert res.ok, res.message
    held_out = np.linalg.norm(res.predict(pressures=P[50:]) - H[50:, :3, 3], axis=1)
    assert np.sqrt(np.mean(held_out**2)) < 1.5e-3  # was 6 mm with the marker held parallel
    # The fitted marker orientation in the tip frame, up to the gauge about the tip's z axis:
    # offset[0] is held at nominal (confounded with base_rotation[z]), so the twist it leaves
    # (truth's offset[0]) moves into marker_rotation[z]; x and y are determined.
    error = Rotation.from_matrix(res.marker_rotation.T @ Rm).as_rotvec()
    assert np.abs(error[:2]).max() < np.radians(0.5), np.degrees(error)
    assert abs(abs(error[2]) - abs(truth.sections[0].offset)) < np.radians(0.5), np.degrees(error)


@pytest.mark.slow
def test_generate_validates_refuses_to_overwrite_and_supports_length_driven_robots(tmp_path):
    import subprocess
    import sys

    script = Path(__file__).resolve().parents[1] / "problems" / "calibration" / "generate.py"

    def run(*args):
        return subprocess.run([sys.executable, str(script), *map(str, args)], capture_output=True, text=True)

    out = tmp_path / "tdcr2.csv"
    first = run("--robot", "tdcr2", "--samples", "30", "--noise-mm", "0.05", "--out", out)
    assert first.returncode == 0, first.stderr
    data = ccik.load_measurements(out)
    assert data.input_kind == "lengths" and len(data) == 30
    res = ccik.calibrate("tdcr2", data, cv_folds=0, measurement_noise=5e-5)
    assert res.ok and res.rms_after < 3 * np.sqrt(3) * 5e-5, res.summary()
    again = run("--robot", "tdcr2", "--out", out)
    assert again.returncode != 0 and "--force" in again.stderr
    for bad in (["--samples", "0"], ["--noise-mm", "-1"], ["--outliers", "2"], ["--outliers", "-0.1"],
                ["--truth-order", "0"]):
        r = run(*bad, "--out", tmp_path / "x.csv")
        assert r.returncode == 2 and "error" in r.stderr and "Traceback" not in r.stderr, (bad, r.stderr)
    assert not (tmp_path / "x.csv").exists()


@pytest.mark.parametrize("mode", ["poses", "huber"])
def test_standard_errors_match_the_scatter_over_seeds(mode):
    # z = (fitted − truth) / standard error over independent data sets: its RMS is ~1 when the
    # standard errors are right (pooling orientation and position rows, or plugging robust
    # weights into the variance, gave ~0.4).
    z = []
    for seed in range(8):
        rng = np.random.default_rng(300 + seed)
        truth = _truth(OCTARM, rng)
        marker = np.array([0.004, -0.003, 0.015])
        P = _pressures(rng, 50)
        H = _poses(truth, P, np.eye(4), marker)
        if mode == "poses":
            for i in range(len(H)):
                H[i, :3, :3] = Rotation.from_rotvec(rng.normal(0, 0.02, 3)).as_matrix() @ H[i, :3, :3]
            H[:, :3, 3] += rng.normal(0, 5e-4, (50, 3))
            data, kw = ccik.Measurements(pressures=P, tip_poses=H), {}
        else:
            Y = H[:, :3, 3] + rng.normal(0, 5e-4, (50, 3))
            Y[rng.choice(50, 3, replace=False)] += rng.normal(0, 0.03, (3, 3))
            data, kw = ccik.Measurements(pressures=P, tip_positions=Y), {"loss": "huber"}
        res = ccik.calibrate(OCTARM, data, cv_folds=0, **kw)
        fitted, se = res.fitted_parameters, res.standard_errors
        for i, s in enumerate(truth.sections):
            for name, true in ((f"rest_length[{i}]", s.rest_length), (f"radius[{i}]", s.radius),
                               (f"gain[{i}]", s.actuator.gain)):
                if name in se:
                    z.append((fitted[name] - true) / se[name])
        z.append((fitted["marker_offset[x]"] - marker[0]) / se["marker_offset[x]"])
    rms = float(np.sqrt(np.mean(np.square(z))))
    assert 0.7 < rms < 1.6, rms


def test_cross_validation_folds_are_independent_calibrations():
    data = ccik.load_measurements(DATA).subset(np.arange(40))
    res = ccik.calibrate(OCTARM, data, cv_folds=4, seed=1)
    order = np.random.default_rng(1).permutation(40)
    for fold in np.array_split(order, 4):
        train = np.sort(np.setdiff1d(order, fold))
        alone = ccik.calibrate(OCTARM, data.subset(train), cv_folds=0)  # sees nothing of the fold
        expected = np.linalg.norm(alone.predict(data.inputs[fold]) - data.tip_positions[fold], axis=1)
        np.testing.assert_allclose(res.cv_errors[fold], expected, rtol=1e-9, atol=1e-12)
    assert res.cv_rms > res.rms_after  # held out is worse than in sample


def test_small_input_checks(tmp_path):
    text = DATA.read_text()
    bom = tmp_path / "bom.csv"
    bom.write_text("\ufeff" + text, encoding="utf-8")
    a, b = ccik.load_measurements(bom), ccik.load_measurements(DATA)
    np.testing.assert_array_equal(a.inputs, b.inputs)
    with pytest.raises(ValueError, match="is a folder"):
        ccik.load_measurements(tmp_path)
    H = np.tile(np.eye(4), (5, 1, 1))
    H[2, 3, 0] = 0.5
    with pytest.raises(ValueError, match=r"tip_poses\[2\] has bottom row"):
        ccik.Measurements(pressures=np.zeros((5, 9)), tip_poses=H)
    res = ccik.calibrate(OCTARM, b, cv_folds=0)
    too_high = b.inputs[:2].copy()
    too_high[1, 4] = 10 * OCTARM.pressure_limits[4, 1]
    with pytest.raises(ValueError, match=r"pressures\[1, 4\].*outside"):
        res.predict(pressures=too_high)
    assert np.isfinite(res.predict(pressures=too_high, allow_outside_limits=True)).all()
    res.data_source = "line one\nline two"
    saved = res.save(tmp_path / "fit.toml")
    assert ccik.load_robot(saved).n_sections == 3
