"""`ccik calibrate` and `ccik compare --calibrate`: files, exit codes, the output folder rule."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

import ccik
from conftest import ROOT

DATA = ROOT / "problems" / "calibration" / "octarm_synthetic.csv"
SAG = ROOT / "problems" / "calibration" / "octarm_sag.csv"


def ccik_cli(*args):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "ccik", *map(str, args)], capture_output=True, text=True, env=env,
                          cwd=ROOT)


@pytest.mark.slow
def test_calibrate_writes_robot_report_figure_and_json(tmp_path):
    out = tmp_path / "cal"
    run = ccik_cli("calibrate", "--robot", "octarm", "--measured", DATA, "--out", out, "--json")
    assert run.returncode == 0, run.stderr
    d = json.loads(run.stdout)
    assert d["ok"] and d["rms_before_m"] > 0.01 and d["rms_after_m"] < 1e-3 and d["cv_rms_m"] < 1.2e-3
    assert "reference_pressure[0]" in d["identifiability"]["unidentifiable"]
    assert {"robot", "report", "figure"} <= set(d["files"])
    robot = ccik.load_robot(d["files"]["robot"])
    assert robot.n_sections == 3 and abs(robot.sections[0].rest_length - 0.30) < 0.03
    report = (out / "report.md").read_text()
    assert "Identifiability" in report and "held out" in report
    assert "[calibrate] iteration" in run.stderr  # progress
    # A second run may replace what ccik wrote before.
    again = ccik_cli("calibrate", "--measured", DATA, "--out", out, "--model", "godage", "--order", "6")
    assert again.returncode == 0, again.stderr
    assert "godage" in (out / "report.md").read_text()


def test_calibrate_never_writes_into_a_user_folder(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    run = ccik_cli("calibrate", "--measured", DATA, "--out", tmp_path)
    assert run.returncode == 1 and "did not write there (notes.txt)" in run.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]


@pytest.mark.slow
def test_calibrate_failure_exits_nonzero(tmp_path):
    run = ccik_cli("calibrate", "--measured", DATA, "--max-iterations", "1", "--folds", "0")
    assert run.returncode == 1 and "calibration failed" in run.stderr
    bad = tmp_path / "bad.csv"
    bad.write_text("p1,x,y,z\n1,2,3,4\n")
    run = ccik_cli("calibrate", "--measured", bad)
    assert run.returncode == 1 and "has no unit" in run.stderr and "Traceback" not in run.stderr
    run = ccik_cli("calibrate", "--measured", DATA, "--parameters", "radius,stiffness")
    assert run.returncode == 1 and "unknown parameter 'stiffness'" in run.stderr


def test_truth_outside_the_model_class_shows_in_the_report():
    data = ccik.load_measurements(SAG)
    clean = ccik.calibrate(ccik.load_robot("octarm"), ccik.load_measurements(DATA), cv_folds=0)
    sag = ccik.calibrate(ccik.load_robot("octarm"), data, cv_folds=0)
    assert not sag.ok and sag.status == "model_inadequate", sag.message
    assert sag.rms_after > 2 * clean.rms_after  # the sag is not a constant-curvature effect


@pytest.mark.slow
def test_compare_calibrate_leave_one_out():
    run = ccik_cli("compare", "--measured", ROOT / "tests" / "data" / "measured_example.csv", "--calibrate",
                   "--quick", "--orders", "0", "--json")
    assert run.returncode == 0, run.stderr
    cal = json.loads(run.stdout)["calibrated"]
    # The example is the exact arc shifted by (3, -4, 0) cm and rounded to 0.1 mm: after fitting
    # the base position (with each configuration held out) Allen is within the rounding.
    allen = np.array(cal["errors_m"]["allen"])
    assert allen.max() < 3e-4 and cal["before_m"]["allen"]["Total"] > 0.04
    assert "jones" in cal["failures"]  # its parameter Jacobian is not finite at straight sections


@pytest.mark.slow
def test_calibrated_table3_with_calibration_data():
    from ccik.calibrate import synthetic_measurements
    from ccik.calibrate.table3 import calibrated_table3
    from ccik.compare import run_comparison

    robot = ccik.load_robot("octarm")
    syn = synthetic_measurements(robot, 60, 5e-4, seed=4)
    configs = ccik.compare.load_configurations()
    P = np.array([c.pressures for c in configs.configurations])
    tips = synthetic_measurements(robot, len(P), 5e-4, seed=99, truth=syn.truth, pressures=P)
    measured = dict(zip(configs.names, tips.measurements.tip_positions))
    comparison = run_comparison(robot, configs, measured=measured, stability=False, cost=False, orders=())
    cal = calibrated_table3(comparison, syn.measurements)
    assert cal.table["allen"]["Total"] < 2e-3 < comparison.measured.table["allen"]["Total"]


@pytest.mark.slow
def test_reused_out_folder_keeps_the_good_fit_when_a_later_fit_fails(tmp_path):
    out = tmp_path / "cal"
    first = ccik_cli("calibrate", "--measured", DATA, "--out", out, "--folds", "0")
    assert first.returncode == 0, first.stderr
    assert (out / "octarm_calibrated.toml").exists()
    # Bad parameters: the run stops before writing anything (no new empty stamped folder).
    fresh = tmp_path / "fresh"
    bad = ccik_cli("calibrate", "--measured", DATA, "--out", fresh, "--parameters", "stiffness")
    assert bad.returncode == 1 and not fresh.exists()
    # A failed fit in the reused folder: the earlier good fit stays, and the error line and the
    # report (headed FAILED) say so.
    good = (out / "octarm_calibrated.toml").read_text()
    good_files = {n: (out / n).read_bytes() for n in ("report.md", "calibration.png")}
    failed = ccik_cli("calibrate", "--measured", DATA, "--out", out, "--folds", "0", "--parameters",
                      "marker_offset", "--base-frame", "identity", "--noise", "0.0005")
    assert failed.returncode == 1
    assert (out / "octarm_calibrated.toml").read_text() == good
    error = [line for line in failed.stderr.splitlines() if line.startswith("ccik: error:")]
    assert len(error) == 1 and "calibration failed" in error[0]
    assert f"kept the earlier good fit {out / 'octarm_calibrated.toml'}" in error[0]
    # the good fit's report and figure stay too; the failed run's are beside them (*.failed.*)
    assert {n: (out / n).read_bytes() for n in good_files} == good_files
    assert all(str(out / n) in error[0] for n in good_files)
    assert (out / "calibration.failed.png").exists()
    report = (out / "report.failed.md").read_text()
    assert "calibration.failed.png" in report
    assert "FAILED" in report.splitlines()[0] and "No fitted robot file was written" in report
    assert "earlier good fit `octarm_calibrated.toml` in this folder was kept" in report
    # and it is still ccik's: the next run may replace it
    assert "octarm_calibrated.toml" in json.loads((out / ".ccik-outputs.json").read_text())["files"]
    # A user's own file in the folder is never removed.
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("mine")
    refused = ccik_cli("calibrate", "--measured", DATA, "--out", tmp_path / "mine", "--folds", "0")
    assert refused.returncode == 1 and (tmp_path / "mine" / "notes.txt").read_text() == "mine"
    # ccik's own report, edited by the user since, is the user's now: refused, kept
    with open(out / "report.md", "a") as f:
        f.write("my notes\n")
    edited = ccik_cli("calibrate", "--measured", DATA, "--out", out, "--folds", "0")
    assert edited.returncode == 1 and "report.md" in edited.stderr
    assert (out / "report.md").read_text().endswith("my notes\n")


@pytest.mark.slow
def test_plot_refuses_to_overwrite_and_leaves_the_backend_alone(tmp_path):
    import matplotlib

    before = matplotlib.get_backend()
    result = ccik.calibrate(ccik.load_robot("octarm"), DATA, cv_folds=0)
    target = tmp_path / "precious.png"
    target.write_bytes(b"user data")
    try:
        result.plot(target)
        raise AssertionError("plot overwrote an existing file")
    except FileExistsError:
        pass
    assert target.read_bytes() == b"user data"
    written = result.plot(target, overwrite=True)
    assert written.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert matplotlib.get_backend() == before


@pytest.mark.slow
def test_compare_calibrate_with_too_few_configurations_says_why(tmp_path):
    few = tmp_path / "few.csv"
    few.write_text("configuration,x,y,z,unit\nCFG1,3.00,-4.00,84.00,cm\nCFG2,3.00,-4.00,87.66,cm\n")
    run = ccik_cli("compare", "--measured", few, "--calibrate", "--quick", "--orders", "0")
    assert run.returncode == 1 and "at least 4 measured configurations, got 2" in run.stderr, run.stderr


@pytest.mark.slow
def test_ctrl_c_while_writing_leaves_the_earlier_results(tmp_path, capsys, monkeypatch):
    """Ctrl-C during `calibrate` left a folder with only the TOML: a run's files appear all
    together or not at all."""
    from ccik.calibrate import figures
    from ccik.cli import main

    out = tmp_path / "cal"
    argv = ["calibrate", "--measured", str(DATA), "--folds", "0", "--out", str(out)]
    assert main(argv) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    capsys.readouterr()

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(figures, "plot_calibration", interrupted)  # after the TOML, before the report
    assert main(argv) == 130
    err = capsys.readouterr().err
    assert err.strip().splitlines()[-1] == "ccik: interrupted"
    assert [line for line in err.splitlines() if line.startswith("ccik:")] == ["ccik: interrupted"]
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    fresh = tmp_path / "fresh"
    assert main([*argv[:-1], str(fresh)]) == 130
    assert not fresh.exists()


def _first_rows(tmp_path, n):
    """The bundled data's comment header, column header and first n samples, as a new CSV."""
    lines = DATA.read_text().splitlines()
    comments = [ln for ln in lines if ln.startswith("#")]
    rows = [ln for ln in lines if not ln.startswith("#")]
    path = tmp_path / f"first{n}.csv"
    path.write_text("\n".join(comments + rows[: n + 1]) + "\n")
    return path


@pytest.mark.slow
def test_calibrate_json_is_printed_for_every_failure(tmp_path):
    # 8 distinct samples: too few for 24 parameters; a status, in JSON, not only an error line
    run = ccik_cli("calibrate", "--measured", _first_rows(tmp_path, 8), "--json")
    assert run.returncode == 1
    d = json.loads(run.stdout)
    assert d["ok"] is False and d["status"] == "too_few_distinct_commands"
    assert "8 samples give 24 tip coordinates for 24 parameters" in d["message"]
    assert "ccik: error: 8 samples give 24 tip coordinates" in run.stderr
    # refused input: JSON with the reason, and the one-line error
    run = ccik_cli("calibrate", "--measured", DATA, "--parameters", "radius,stiffness", "--json")
    assert run.returncode == 1
    d = json.loads(run.stdout)
    assert d == {"ok": False, "status": "invalid_input", "message": d["message"]} and "stiffness" in d["message"]
    assert "ccik: error: parameters: unknown parameter 'stiffness'" in run.stderr


def test_noise_is_in_the_robot_files_length_unit_and_a_unit_error_is_refused():
    from dataclasses import replace

    from ccik.cli.calibrate import _length_option

    octarm = ccik.load_robot("octarm")  # length_unit m, 0.84 m long
    assert _length_option(octarm, "--noise", 5e-4) == 5e-4
    assert _length_option(replace(octarm, length_unit="mm"), "--noise", 0.5) == pytest.approx(5e-4, rel=1e-12)
    run = ccik_cli("calibrate", "--measured", DATA, "--noise", "20", "--folds", "0")
    assert run.returncode == 1 and "Traceback" not in run.stderr
    error = [ln for ln in run.stderr.splitlines() if ln.startswith("ccik: error:")]
    assert len(error) == 1 and "--noise 20" in error[0] and "length unit (m)" in error[0] and "20 mm is 0.02 m" in error[0]
    with pytest.raises(ValueError, match="measurement_noise = 20 m is more than 5%"):
        ccik.calibrate(octarm, ccik.load_measurements(DATA), measurement_noise=20.0)


@pytest.mark.slow
def test_residuals_above_the_noise_floor_have_their_own_status():
    from ccik.calibrate.report import report_markdown

    # the bundled data have 0.5 mm noise; a stated 0.01 mm cannot be reached
    res = ccik.calibrate("octarm", ccik.load_measurements(DATA), measurement_noise=1e-5, cv_folds=0)
    assert not res.ok and res.status == "residual_above_noise", (res.status, res.message)
    assert "not at the noise floor" in res.message
    assert res.to_dict()["status"] == "residual_above_noise"
    assert "(residual_above_noise: " in res.summary() and "(residual_above_noise: " in report_markdown(res, None, None)
    run = ccik_cli("calibrate", "--measured", DATA, "--noise", "0.00001", "--folds", "0")
    assert run.returncode == 1 and "calibration failed (residual_above_noise: " in run.stderr


def test_tips_off_by_more_than_half_the_robot_have_their_own_status():
    from ccik.calibrate import Measurements

    data = ccik.load_measurements(DATA)
    tenfold = Measurements(pressures=data.pressures, tip_positions=10.0 * data.tip_positions)  # a unit error
    res = ccik.calibrate("octarm", tenfold, cv_folds=0, max_iterations=30)
    assert not res.ok and res.status == "residual_too_large", (res.status, res.message)
    assert "more than half the robot's length" in res.message
