"""A stranger's calibration review: pressure units that fit too well, tendon lengths off the
inextensible sum, a misleading muscle-numbering note, option validation, CalibrationResult.save
and implausible measured tips in `ccik compare`. Truth: data made here with make_model(...).fk
or the bundled synthetic file, independent of the calibration's measurement model."""

from __future__ import annotations

import dataclasses as dc
from pathlib import Path

import numpy as np
import pytest

import ccik
from ccik.cli import main as ccik_main
from ccik.units import PRESSURE_UNITS
from test_calibrate_fixes import OCTARM, _poses, _pressures, _truth

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "problems" / "calibration" / "octarm_synthetic.csv"
PSI_PER_KPA = PRESSURE_UNITS["psi"] / PRESSURE_UNITS["kPa"]  # 6.89...


# --- 2: pressures in the wrong unit ----------------------------------------------------------------
def test_psi_data_read_as_kpa_fail_as_implausible_and_say_the_unit(tmp_path, capsys):
    good = ccik.load_measurements(DATA)
    # The psi numbers read as kPa: every pressure PSI_PER_KPA times too small.
    wrong = ccik.Measurements(pressures=good.pressures / PSI_PER_KPA, tip_positions=good.tip_positions)
    res = ccik.calibrate(OCTARM, wrong, cv_folds=0)
    assert not res.ok and res.status == "implausible_robot", res.message
    assert "pressure unit" in res.message and "0.5–2 L0" in res.message
    gains = [n for n in res.notes if n.startswith("warning: section") and "moved by a factor" in n]
    assert len(gains) == 3 and all("% of the limits" in n and "pressure unit" in n for n in gains)
    ratio = res.fitted_parameters["gain[0]"] / OCTARM.sections[0].actuator.gain
    assert ratio > 2 and f"factor {ratio:.3g}" in gains[0]
    # A failed fit is not saved unless asked; asked, its file says FAILED.
    with pytest.raises(ValueError, match="allow_failed"):
        res.save(tmp_path / "kpa.toml")
    saved = res.save(tmp_path / "kpa.toml", allow_failed=True)
    assert "# Status: FAILED" in saved.read_text()
    # The right unit: ok, and no actuator warning.
    ok = ccik.calibrate(OCTARM, good, cv_folds=0)
    assert ok.ok and not [n for n in ok.notes if n.startswith("warning: section")], ok.notes
    # The CLI prints the warnings on stderr and exits 1.
    bad = tmp_path / "kpa.csv"
    bad.write_text("\n".join(ln.replace("[psi]", "[kPa]") for ln in DATA.read_text().splitlines()) + "\n")
    assert ccik_main(["calibrate", "--measured", str(bad), "--folds", "0"]) == 1
    err = capsys.readouterr().err
    assert "ccik: warning: section 1: gain[1] moved by a factor" in err and "pressure unit" in err


def test_a_gain_far_from_nominal_is_a_warning_when_the_map_is_physical():
    # The nominal robot's gains are 0.4 × the truth's: the fit recovers them (×2.5), the lengths at
    # the pressure limits stay physical: ok, with a warning note naming the gain.
    sections = [dc.replace(s, length_limits=None, actuator=dc.replace(s.actuator, gain=0.4 * s.actuator.gain))
                for s in OCTARM.sections]
    guess = dc.replace(OCTARM, sections=tuple(sections))
    res = ccik.calibrate(guess, ccik.load_measurements(DATA), cv_folds=0)
    assert res.ok, res.message
    assert any("gain[0] moved by a factor" in n for n in res.notes)
    reference = ccik.calibrate(OCTARM, ccik.load_measurements(DATA), cv_folds=0).fitted_parameters
    for i in range(3):
        assert abs(res.fitted_parameters[f"gain[{i}]"] / reference[f"gain[{i}]"] - 1) < 1e-6
    assert not any("% of the limits" in n for n in res.notes)  # the data span the limits
    # Only part of the pressure range used: a note on the span, still ok.
    rng = np.random.default_rng(3)
    truth = _truth(OCTARM, rng)
    P = rng.uniform(0, 0.15 * 620528, (40, 9))
    Y = _poses(truth, P, np.eye(4), np.array([0.003, -0.004, 0.015]))[:, :3, 3] + rng.normal(0, 2e-4, (40, 3))
    small = ccik.calibrate(OCTARM, ccik.Measurements(pressures=P, tip_positions=Y), cv_folds=0,
                           parameters=["geometry", "gain", "base_pose", "marker_offset"])
    spans = [n for n in small.notes if "% of the limits" in n]
    assert small.ok and len(spans) == 3, small.notes


# --- 3: tendon lengths off the inextensible sum ------------------------------------------------------
def _tendon_data(offset=5e-4, n=40):
    rob = ccik.load_robot("tdcr2")
    rng = np.random.default_rng(0)
    x = rng.uniform(-3e-3, 3e-3, (n, 6))
    x[:, :3] -= x[:, :3].mean(1, keepdims=True)
    x[:, 3:] -= x[:, 3:].mean(1, keepdims=True)
    Q = rob.sections[0].rest_length + offset + x  # every tendon +offset: each sum is 3·(L0 + offset)
    Y = ccik.make_model(rob, "allen").fk_batch(Q, allow_outside_limits=True)[:, :3, 3] + rng.normal(0, 2e-5, (n, 3))
    return rob, Q, Y


def test_tendon_lengths_set_L0_from_the_sums_and_the_fitted_robot_evaluates_them():
    rob, Q, Y = _tendon_data()
    res = ccik.calibrate(rob, ccik.Measurements(lengths=Q, tip_positions=Y), cv_folds=0)
    assert res.ok, res.message
    table = {p.name: p for p in res.parameters}
    for i in range(2):
        assert table[f"rest_length[{i}]"].status.startswith("set from the data")
        assert abs(res.robot.sections[i].rest_length - Q[:, 3 * i:3 * i + 3].sum(1).mean() / 3) < 1e-15
        assert abs(res.robot.sections[i].rest_length - 0.0405) < 1e-12
    # The fitted robot evaluates its own training data (no sum error), and its FK through the
    # fitted frame gives the tips predict() gives.
    model = ccik.make_model(res.robot, "allen")
    T = np.array([model.fk(q) for q in Q])
    R, t = res.base_pose[:3, :3], res.base_pose[:3, 3]
    tips = (T[:, :3, 3] + T[:, :3, :3] @ res.marker_offset) @ R.T + t
    np.testing.assert_allclose(tips, res.predict(lengths=Q), atol=1e-12)
    assert np.sqrt(np.mean(np.sum((tips - Y) ** 2, 1))) < 1e-4


def test_tendon_rows_off_the_sum_are_refused_naming_section_and_rows():
    rob, Q, Y = _tendon_data()
    Q[[5, 9], 4] += 1e-6  # two rows of section 1 off the others' sum
    with pytest.raises(ValueError, match=r"section 1 .*inextensible.*rows 5, 9"):
        ccik.calibrate(rob, ccik.Measurements(lengths=Q, tip_positions=Y), cv_folds=0)
    # L0 held at nominal: the sums must be 3·L0 = 0.12 m.
    rob, Q, Y = _tendon_data()
    with pytest.raises(ValueError, match=r"section 0 .*3·L0 = 0.12 m.*rows 0, 1, .*rest_length\[0\]"):
        ccik.calibrate(rob, ccik.Measurements(lengths=Q, tip_positions=Y), parameters=["radius", "base_pose"],
                       cv_folds=0)
    # Exactly on the nominal sum, with L0 not selected: accepted.
    rob, Q, Y = _tendon_data(offset=0.0)
    res = ccik.calibrate(rob, ccik.Measurements(lengths=Q, tip_positions=Y), parameters=["radius", "base_pose",
                                                                                           "marker_offset"], cv_folds=0)
    assert res.ok, res.message


# --- 6: the muscle-numbering note -------------------------------------------------------------------
def test_a_restart_back_to_the_same_offsets_is_not_called_a_numbering_error():
    rng = np.random.default_rng(0)
    truth = _truth(OCTARM, rng)
    P = _pressures(rng, 40)
    Y = _poses(truth, P, np.eye(4), np.array([0.003, -0.004, 0.015]))[:, :3, 3] + rng.normal(0, 5e-3, (40, 3))
    said = []
    res = ccik.calibrate(OCTARM, ccik.Measurements(pressures=P, tip_positions=Y), cv_folds=0, progress=said.append)
    assert any("returned to the first fit's offsets" in m for m in said)  # a restart was kept ...
    assert not any("numbering" in n for n in res.notes), res.notes  # ... but it is the same minimum
    fitted = [res.robot.sections[i].offset for i in range(3)]
    assert np.all(np.abs(np.array(fitted) - [s.offset for s in truth.sections])[1:] < 0.2)


def test_a_real_numbering_error_is_still_named():
    rng = np.random.default_rng(13)
    truth = _truth(OCTARM, rng)
    s = [dc.replace(x, offset=x.offset + k * 2 * np.pi / 3) for x, k in zip(truth.sections, (0, 1, -1))]
    truth = dc.replace(truth, sections=tuple(s))
    P = _pressures(rng, 40)
    Y = _poses(truth, P, np.eye(4), np.array([0.003, -0.004, 0.015]))[:, :3, 3] + rng.normal(0, 5e-4, (40, 3))
    res = ccik.calibrate(OCTARM, ccik.Measurements(pressures=P, tip_positions=Y), cv_folds=0)
    assert res.ok and res.rms_after < 2 * np.sqrt(3) * 5e-4, res.message
    note = [n for n in res.notes if "numbering" in n]
    assert len(note) == 1 and "was kept, which moved offset[2] by" in note[0], res.notes
    # The kept offsets are the truth's (mod 360°, up to the base yaw's gauge in offset[0]).
    gauge = res.robot.sections[0].offset - truth.sections[0].offset
    for fitted, true in zip(res.robot.sections[1:], truth.sections[1:]):
        assert abs((fitted.offset - true.offset - gauge + np.pi) % (2 * np.pi) - np.pi) < 0.1


# --- 8: option and input validation -------------------------------------------------------------------
@pytest.mark.parametrize("option, value", [
    ("prior", {"radius": "x"}), ("prior", [1]), ("prior", {"radius": -1.0}), ("seed", "a"), ("seed", -1),
    ("max_relative_standard_error", float("nan")), ("max_relative_standard_error", 0.0),
    ("identifiability_tolerance", -1.0), ("identifiability_tolerance", 0.0), ("identifiability_tolerance", 2.0),
    ("measurement_noise", "1e-3"), ("orientation_weight", float("inf")), ("loss_scale", True),
    ("time_limit", float("nan")), ("max_iterations", 2.5), ("cv_folds", True), ("loss", ["huber"]),
    ("progress", "yes"),
])
def test_calibrate_options_are_refused_by_name(option, value):
    data = ccik.load_measurements(DATA)
    with pytest.raises(ValueError, match=option):
        ccik.calibrate(OCTARM, data, cv_folds=0, **{option: value}) if option != "cv_folds" else \
            ccik.calibrate(OCTARM, data, cv_folds=value)


@pytest.mark.parametrize("value, what", [
    (np.zeros((4, 9), dtype=complex), "complex"), (np.zeros((4, 9), dtype=bool), "boolean"),
    ([["1"] * 9] * 4, "strings|str"),
])
def test_measurement_arrays_must_be_real(value, what):
    with pytest.raises(ValueError, match=rf"Measurements: pressures must be an array of real numbers.*({what})"):
        ccik.Measurements(pressures=value, tip_positions=np.zeros((4, 3)))
    with pytest.raises(ValueError, match="Measurements: tip_positions"):
        ccik.Measurements(pressures=np.zeros((4, 9)), tip_positions=np.zeros((4, 3), dtype=complex))


# --- 9: CalibrationResult.save --------------------------------------------------------------------------
def test_save_refuses_folders_other_suffixes_and_failed_fits(tmp_path):
    data = ccik.load_measurements(DATA)
    res = ccik.calibrate(OCTARM, data, parameters=["geometry", "gain", "base_pose"], cv_folds=0)
    assert res.ok, res.message
    folder = tmp_path / "dir"
    folder.mkdir()
    with pytest.raises(ValueError, match="is a folder"):
        res.save(folder)
    assert not (tmp_path / "dir.toml").exists() and not any(folder.iterdir())
    with pytest.raises(ValueError, match=r"must end in \.toml"):
        res.save(tmp_path / "fit.json")
    assert res.save(tmp_path / "fit") == tmp_path / "fit.toml"
    assert ccik.load_robot(tmp_path / "fit.toml").n_sections == 3
    (tmp_path / "taken.toml").mkdir()
    with pytest.raises(ValueError, match="is a folder"):
        res.save(tmp_path / "taken")
    failed = ccik.calibrate(OCTARM, data, parameters=["marker_offset"], base_pose="identity",
                            measurement_noise=5e-4, cv_folds=0)
    assert not failed.ok
    with pytest.raises(ValueError, match="calibration failed.*allow_failed=True"):
        failed.save(tmp_path / "failed.toml")
    assert not (tmp_path / "failed.toml").exists()


# --- 10b: ccik compare's measured tips ---------------------------------------------------------------------
def test_compare_warns_when_measured_tips_are_far_from_every_model(tmp_path):
    from ccik.compare import run_comparison
    from ccik.compare.report import markdown_report, text_report

    example = ROOT / "tests" / "data" / "measured_example.csv"
    cm_as_mm = tmp_path / "mm.csv"  # the numbers are centimetres, the unit column says mm
    cm_as_mm.write_text(example.read_text().replace(",cm", ",mm"))
    quick = dict(quick=True, stability=False, cost=False, variants=False, sensitivity=False, orders=(),
                 models=["allen", "godage"])
    said = []
    bad = run_comparison("octarm", None, measured=cm_as_mm, progress=said.append, **quick)
    (warning,) = bad.measured.warnings
    assert "more than half the robot's length" in warning and "length unit" in warning
    assert "about 10× as far" in warning or "about 9.9" in warning
    assert warning in text_report(bad) and warning[1:] in markdown_report(bad, {})
    assert warning in said and bad.to_dict()["measured"]["warnings"] == [warning]
    good = run_comparison("octarm", None, measured=example, **quick)
    assert good.measured.warnings == [] and "warning" not in text_report(good)
