"""`ccik demo`, the README's run command: the report, its figures, and the no-compiler path."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

import ccik

from conftest import ROOT


def run_demo(out: Path, env_extra=None):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg", **(env_extra or {})}
    return subprocess.run([sys.executable, "-m", "ccik", "demo", "--out", str(out)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=600)


@pytest.mark.slow
def test_demo_writes_report_with_figures(tmp_path):
    out = run_demo(tmp_path / "demo")
    assert out.returncode == 0, out.stderr[-3000:]
    lines = out.stdout.strip().splitlines()
    assert lines[0].startswith("ccik demo on robot 'octarm'")
    assert [line[:2] for line in lines[1:5]] == ["1.", "2.", "3.", "4."]
    assert "0 limit violations" in out.stdout
    assert "skipped" not in lines[4]
    report = (tmp_path / "demo" / "report.md").read_text()
    for figure in ("backbones.png", "stability.png", "tracking.png"):
        assert f"]({figure})" in report
        data = (tmp_path / "demo" / figure).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    assert (tmp_path / "demo" / "c_controller" / "Makefile").exists()
    assert "step 1/4" in out.stderr and "step 4/4" in out.stderr  # progress goes to stderr
    # its own folder again, but with the generated main.c edited: refused before any work, and
    # nothing deleted (the previous report stays)
    main_c = tmp_path / "demo" / "c_controller" / "main.c"
    main_c.write_text(main_c.read_text() + "// my edit\n")
    again = run_demo(tmp_path / "demo")
    assert again.returncode == 1 and "edited since ccik wrote them: main.c" in again.stderr
    assert "step 1/4" not in again.stderr
    assert (tmp_path / "demo" / "report.md").read_text() == report and main_c.read_text().endswith("// my edit\n")


@pytest.mark.slow
def test_demo_without_a_compiler_skips_the_c_step(tmp_path):
    # Only the interpreter's own folder on PATH: no cc, gcc or clang, and no $CC.
    env = {"PATH": str(Path(sys.executable).parent), "CC": "", "CCIK_CACHE_DIR": str(tmp_path / "cache")}
    out = run_demo(tmp_path / "demo", env)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "4. C controller: skipped (no C compiler found" in out.stdout
    assert "Skipped: no C compiler found" in (tmp_path / "demo" / "report.md").read_text()
    assert "no C compiler found; evaluating models with CasADi's virtual machine" in out.stderr


@pytest.mark.slow
def test_demo_on_another_robot_with_another_model(tmp_path):
    """`ccik demo --robot tdcr2` exited 1 and `--model` did not exist (README: every command
    takes --robot and --model)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    out = subprocess.run([sys.executable, "-m", "ccik", "demo", "--robot", "tdcr2", "--model", "godage", "--order", "6",
                          "--out", str(tmp_path / "demo"), "--json"], cwd=ROOT, env=env, capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    import json

    data = json.loads(out.stdout)
    assert data["robot"] == "tdcr2" and data["model"] == "godage" and data["model_options"] == {"order": 6}
    assert data["tracking"]["violation_count"] == 0
    assert all(v["solved"] == 5 for v in data["ik"]["by_model"].values())
    # Allen is the exact arc: its distance from the 50-digit reference is rounding only
    assert data["compare"]["max_distance_from_exact_arc_m"]["allen"] < 1e-14
    report = (tmp_path / "demo" / "report.md").read_text()
    assert "Robot `tdcr2`" in report and "--model godage --order 6" in report
    for figure in ("backbones.png", "stability.png", "tracking.png"):
        assert f"]({figure})" in report and (tmp_path / "demo" / figure).stat().st_size > 10_000


@pytest.mark.slow
def test_demo_refuses_a_bad_model_option_before_running(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-m", "ccik", "demo", "--model", "allen", "--order", "3",
                          "--out", str(tmp_path / "demo")], cwd=ROOT, env=env, capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 1 and "--order applies to --model godage only" in out.stderr
    assert "step 1/4" not in out.stderr


def test_demo_tracking_starts_off_straight_for_models_singular_there(octarm, tdcr2):
    """`ccik demo --model jones`: Jones's Jacobian is singular at exactly equal lengths, so the
    controller could not leave rest (RMS 266 mm). The demo starts 0.1 % of the range off straight."""
    import numpy as np

    import ccik
    from ccik.demo import _start, demo_circle

    assert _start(octarm, ccik.make_model(octarm, "allen")) is None
    for robot in (octarm, tdcr2):
        for name in ("jones", "walker_frazelle"):
            model = ccik.make_model(robot, name)
            q0 = _start(robot, model)
            robot.check_lengths(q0)  # within every limit, sums kept
            assert 0 < np.max(np.abs(q0 - robot.rest_lengths)) < 1e-3
            model.jacobian(q0)  # not singular
    jones = ccik.make_model(octarm, "jones")
    run = ccik.track(jones, demo_circle(octarm), ccik.ResolvedRateController(jones, dt=0.01), q0=_start(octarm, jones))
    assert run.summary()["rms_error_m"] < 1e-4 and run.summary()["violation_count"] == 0


def test_reproduce_commands_of_a_robot_given_by_path_parse_and_load_it(tmp_path, monkeypatch):
    """`ccik demo --robot ./my_arm.toml` wrote "Reproduce: ccik demo --robot my_arm ...", which
    fails. Every command in the report must parse and name the same robot file."""
    import re
    import shlex

    import ccik
    from ccik.cli import build_parser
    from ccik.demo import DemoResult, _write_report

    folder = tmp_path / "my robots"
    folder.mkdir()
    source = (ROOT / "problems" / "robots" / "tdcr2.toml").read_text()
    (folder / "my arm.toml").write_text(source.replace('name = "tdcr2"', 'name = "my_arm"'))
    monkeypatch.chdir(tmp_path)
    given = "./my robots/my arm.toml"
    staged = tmp_path / "staged"
    staged.mkdir()
    result = DemoResult(robot="my_arm", out_dir=Path("out dir"), model="godage", model_options={"order": 6},
                        robot_arg=given, tracking={"dt": 0.01, "rms_error_m": 1e-6, "max_error_m": 2e-6, "transient_s": 1.0,
                                                   "violation_count": 0, "step_time_s": {"median": 1e-5}},
                        codegen={"folder": "out dir/c_controller", "states": 1, "max_q_next_difference_m": 0.0,
                                 "c_step_via_ctypes_median_s": 1e-6, "python_step_median_s": 1e-4})
    report = _write_report(result, staged).read_text()
    reproduced = re.findall(r"Reproduce: `(ccik [^`]*)`", report)
    assert len(reproduced) == 3, report  # the demo, the tracking and the C step
    expected = ccik.load_robot(given)
    for command in reproduced:
        argv = shlex.split(command)
        args = build_parser().parse_args(argv[1:])
        assert args.robot == str(tmp_path / given[2:]) and args.model == "godage" and args.order == 6
        assert ccik.load_robot(args.robot).sections == expected.sections
        assert ccik.load_robot(args.robot).name == "my_arm"
    demo = build_parser().parse_args(shlex.split(reproduced[0])[1:])
    assert demo.command == "demo" and demo.out == str(tmp_path / "out dir")
    monkeypatch.chdir(folder)  # pasted in another folder: the same robot file
    for command in reproduced:
        assert ccik.load_robot(build_parser().parse_args(shlex.split(command)[1:]).robot).name == "my_arm"
    bundled = DemoResult(robot="tdcr2", out_dir=Path("o"), robot_arg="tdcr2")
    assert "--robot tdcr2 " in _write_report(bundled, staged).read_text()  # a bundled name stays a name


@pytest.mark.parametrize("when", ["step 4", "the report"])
def test_an_interrupted_demo_leaves_a_new_folder_absent(tmp_path, monkeypatch, when):
    from ccik import codegen, demo

    def codegen_then_interrupt(robot, out, result, progress):
        """C code of the model, in place (as step 4), then Ctrl-C"""
        model = ccik.make_model(robot, result.model)
        codegen.generate(model, result.out_dir / "c_controller", what=("fk",), force=result.force)
        if when == "step 4":
            raise KeyboardInterrupt

    def interrupted_report(result, staged):
        raise KeyboardInterrupt

    def skipped(robot, out, result, progress):
        """a step skipped here"""

    for step in ("_compare", "_inverse_kinematics", "_tracking"):
        monkeypatch.setattr(demo, step, skipped)
    monkeypatch.setattr(demo, "_codegen", codegen_then_interrupt)
    if when == "the report":
        monkeypatch.setattr(demo, "_write_report", interrupted_report)
    out = tmp_path / "new"
    with pytest.raises(KeyboardInterrupt):
        demo.run_demo("tdcr2", out, progress=lambda m: None)
    assert not out.exists()
    earlier = tmp_path / "earlier"  # an existing empty folder: no c_controller (nor stamp) appears
    (earlier).mkdir()
    with pytest.raises(KeyboardInterrupt):
        demo.run_demo("tdcr2", earlier, progress=lambda m: None)
    assert list(earlier.iterdir()) == []
