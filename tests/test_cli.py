"""`ccik fk` and the CLI's error handling."""

import json
import re
import os
import subprocess
import sys

import numpy as np
import pytest

import ccik
from conftest import ROOT

PSI = 6894.757293168361


def ccik_cli(*args):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "ccik", *args], capture_output=True, text=True, env=env, cwd=ROOT)


def test_fk_pressures_json(octarm):
    out = ccik_cli("fk", "--robot", "octarm", "--model", "allen", "--pressures", "0", "0", "0", "0", "0", "0",
                   "0", "78", "0", "--json")
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    q = octarm.lengths_from_pressures(np.r_[np.zeros(7), 78 * PSI, 0])
    assert np.allclose(data["actuator_lengths_m"], q)
    assert np.allclose(np.array(data["tip_pose"]), ccik.make_model(octarm, "allen").fk(q), atol=1e-15)


def test_fk_lengths_text(octarm):
    q = octarm.rest_lengths + 0.01
    out = ccik_cli("fk", "--model", "godage", "--order", "4", "--lengths", *map(str, q))
    assert out.returncode == 0, out.stderr
    assert "tip position [m]" in out.stdout and "godage" in out.stdout


@pytest.mark.slow
def test_errors_are_one_line():
    cases = [
        ("fk", "--pressures", "0", "0"),
        ("fk", "--pressures", *(["100"] * 9)),
        ("fk", "--lengths", *(["0.2"] * 9)),
        ("fk", "--robot", "does-not-exist"),
        ("fk", "--model", "allen", "--order", "3"),
    ]
    for args in cases:
        out = ccik_cli(*args)
        assert out.returncode != 0, args
        lines = out.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("ccik: error:"), (args, out.stderr)
        assert "Traceback" not in out.stderr


# --- messages that name the problem ----------------------------------------------------------

def one_error_line(out):
    lines = out.stderr.strip().splitlines()
    assert out.returncode != 0 and len(lines) == 1 and "Traceback" not in out.stderr, out.stderr
    return lines[0]


@pytest.mark.slow
def test_span_and_order_errors_name_the_flag():
    line = one_error_line(ccik_cli("fk", "--model", "walker_frazelle", "--span", "abc"))
    assert line == "ccik: error: --span needs a number of radians or 'paper', got 'abc'"
    out = ccik_cli("fk", "--model", "godage", "--order", "abc")
    assert out.returncode == 2 and "--order needs a whole number, got 'abc'" in out.stderr
    assert "invalid" not in out.stderr.lower()


@pytest.mark.slow
def test_robot_file_errors_are_one_clear_line(tmp_path):
    base = ('length_unit = "m"\nangle_unit = "deg"\n[[section]]\nrest_length = 0.04\nradius = 0.005\n'
            'length_limits = [0.035, 0.045]\n')
    cases = {
        "north": (base + 'offset = "north"\n', "field 'section[0].offset': must be a number, got 'north'"),
        "five": ('length_unit = "m"\nsection = 5\n', "field 'section': must be an array of [[section]] tables, got 5"),
    }
    for name, (text, expected) in cases.items():
        path = tmp_path / f"{name}.toml"
        path.write_text(text)
        line = one_error_line(ccik_cli("fk", "--robot", str(path)))
        assert line == f"ccik: error: {path}: {expected}", line


def test_cache_dir_error_names_the_variable():
    env = {**os.environ, "PYTHONPATH": str(ROOT), "CCIK_CACHE_DIR": "/proc/nope"}
    out = subprocess.run([sys.executable, "-m", "ccik", "fk"], capture_output=True, text=True, env=env, cwd=ROOT)
    line = one_error_line(out)
    assert "CCIK_CACHE_DIR=/proc/nope" in line and "writable" in line, line


def test_broken_pipe_is_quiet():
    """`ccik bench fk | head -1`: the reader leaves after one line; ccik stops without a word."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "ccik", "bench", "fk", "--quick"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env=env, cwd=ROOT)
    first = proc.stdout.readline()
    proc.stdout.close()  # what head does after its line
    err = proc.stderr.read().decode()
    proc.wait(timeout=300)
    assert first.startswith(b"== bench fk")
    assert "Broken pipe" not in err and "Errno 32" not in err and "Exception ignored" not in err, err


def test_ik_prints_pressures_fixed_point(octarm):
    """A pressure at its 0 psi limit printed as 1.38874e-05 psi; now as 0.000."""
    q = octarm.lengths_from_pressures(np.r_[np.zeros(7), 78 * PSI, 0])
    target = ccik.make_model(octarm, "allen").fk(q)[:3, 3]
    out = ccik_cli("ik", "--target", *map(repr, target.tolist()))
    assert out.returncode == 0, out.stderr
    line = next(l for l in out.stdout.splitlines() if l.startswith("pressures [psi]:"))
    values = line.split(":", 1)[1].split()
    assert len(values) == 9 and all(re.fullmatch(r"\d+\.\d{3}", v) for v in values), line
    p = np.array([float(v) for v in values])
    assert np.all(p >= 0) and np.all(p <= 90)


def test_cli_fk_sum_message_names_the_flag():
    line = one_error_line(ccik_cli("fk", "--robot", "tdcr2", "--lengths", *["45"] * 6))  # mm, tdcr2's unit
    assert "inextensible" in line and "--allow-outside-limits" in line, line


def test_pressures_at_their_limits_are_accepted_and_give_the_limit_lengths():
    # 90 psi maps onto 0.378 m only up to rounding; the CLI must not refuse the documented limit.
    robot = ccik.load_robot("octarm")
    hi = robot.pressure_limits[:, 1] / 6894.757293168361
    run = ccik_cli("fk", "--pressures", *[f"{v:.12g}" for v in hi], "--json")
    assert run.returncode == 0, run.stderr
    lengths = np.array(json.loads(run.stdout)["actuator_lengths_m"])
    assert np.all(lengths <= robot.length_limits[:, 1]) and np.allclose(lengths, robot.length_limits[:, 1], atol=1e-12)


@pytest.mark.slow
def test_negative_numbers_in_scientific_notation_are_values():
    run = ccik_cli("ik", "--target", "-1e-3", "0", "0.8", "--json")
    assert run.returncode == 0, run.stderr
    q = np.array(json.loads(run.stdout)["actuator_lengths_m"])
    tip = ccik.make_model(ccik.load_robot("octarm"), "allen").fk(q)[:3, 3]
    assert np.linalg.norm(tip - [-1e-3, 0, 0.8]) < 1e-6
    run = ccik_cli("fk", "--lengths", "-1e-3", *["0.3"] * 8)
    assert run.returncode == 1 and "expected" not in run.stderr


@pytest.mark.slow
def test_non_finite_lengths_are_not_a_limit_question():
    run = ccik_cli("fk", "--lengths", "inf", *["0.3"] * 8)
    assert run.returncode == 1 and "finite" in run.stderr and "--allow-outside-limits" not in run.stderr


@pytest.mark.slow
def test_ccik_debug_zero_means_off_and_empty_robot_is_named():
    env = {**os.environ, "CCIK_DEBUG": "0", "PYTHONPATH": str(ROOT)}
    run = subprocess.run([sys.executable, "-m", "ccik", "fk", "--robot", "nope"], capture_output=True, text=True,
                         env=env, cwd=ROOT)
    assert run.returncode == 1 and "Traceback" not in run.stderr
    run = ccik_cli("fk", "--robot", "")
    assert run.returncode == 1 and "empty" in run.stderr


def test_limit_messages_show_the_digits_that_matter():
    robot = ccik.load_robot("tdcr2")
    q = robot.rest_lengths.copy()
    q[0] = robot.length_limits[0, 1] + 1e-10
    try:
        robot.check_lengths(q)
    except ValueError as exc:
        assert "by 1e-10 m" in str(exc)
    else:
        raise AssertionError("check_lengths accepted a length beyond its limit")


def test_huge_python_ints_are_a_value_error():
    model = ccik.make_model(ccik.load_robot("octarm"), "allen")
    try:
        model.fk([10**400] * 9)
    except ValueError as exc:
        assert "too large" in str(exc)
    else:
        raise AssertionError("fk accepted 10**400")


def test_warnings_print_as_one_ccik_line_from_the_command_line_only(tmp_path, capsys):
    import warnings

    from ccik.cli import main

    robot = tmp_path / "metres.toml"  # tdcr2's millimetre values declared as metres: a unit warning
    robot.write_text((ROOT / "problems" / "robots" / "tdcr2.toml").read_text().replace('length_unit = "mm"',
                                                                                       'length_unit = "m"'))
    library_showwarning = warnings.showwarning
    main(["fk", "--robot", str(robot), "--json"])
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if "warning" in line.lower()]
    assert lines and all(line.startswith("ccik: warning: section ") for line in lines), err
    assert "UserWarning" not in err and "warnings.warn(" not in err  # no category, no source line
    assert warnings.showwarning is library_showwarning  # the library's own warnings are left as Python has them


def test_help_shows_every_default():
    """`ccik calibrate --help` showed no defaults (and the README said --loss soft_l1)."""
    import argparse

    from ccik.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, p in sub.choices.items():
        text = " ".join(p.format_help().split())
        for action in p._actions:
            default = action.default
            if not action.option_strings or default in (None, False, argparse.SUPPRESS):
                continue
            shown = ",".join(map(str, default)) if isinstance(default, (list, tuple)) else str(default)
            assert "default" in (action.help or "") or f"(default: {shown})" in text, (name, action.dest)
    calibrate = " ".join(sub.choices["calibrate"].format_help().split())
    assert "(default: linear)" in calibrate and "(default: 100)" in calibrate
    readme = (ROOT / "README.md").read_text()
    assert "[--loss soft_l1]" not in readme


def test_ctrl_c_while_the_subcommands_load_is_one_line(monkeypatch, capsys):
    import importlib

    from ccik import cli

    real = importlib.import_module

    def interrupted(name, *a, **k):
        if name.startswith("ccik.cli."):
            raise KeyboardInterrupt
        return real(name, *a, **k)

    monkeypatch.setattr(importlib, "import_module", interrupted)
    assert cli.main(["fk", "--help"]) == 130
    assert capsys.readouterr().err.strip().splitlines() == ["ccik: interrupted"]


_INTERRUPTED_WITH_A_WORKER = """
import threading, time
from ccik import cli
def handler(args):
    threading.Thread(target=time.sleep, args=(60,)).start()  # a worker still inside a long call
    raise KeyboardInterrupt
cli._main = lambda argv: handler(None)
cli.entry()
"""


def test_ctrl_c_exits_130_at_once_without_waiting_for_worker_threads():
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.run([sys.executable, "-c", _INTERRUPTED_WITH_A_WORKER], capture_output=True, text=True,
                       timeout=30, env=env)
    assert p.returncode == 130
    assert p.stderr.strip().splitlines() == ["ccik: interrupted"]


def test_bench_json_path_is_checked_before_any_benchmark(tmp_path, monkeypatch, capsys):
    import types

    import ccik.cli.bench as bench_cli
    from ccik.cli import main

    ran = []
    fake = types.SimpleNamespace(run=lambda args: ran.append(1) or {"median_ns": 1.0})
    real = bench_cli.importlib.import_module
    monkeypatch.setattr(bench_cli.importlib, "import_module",
                        lambda name, *a: fake if name.startswith("ccik.bench.") else real(name, *a))
    existing = tmp_path / "mine.json"
    existing.write_text("the user's")
    folder = tmp_path / "d"
    folder.mkdir()
    for path, words in ((existing, "exists"), (folder, "folder"), (tmp_path / "no" / "b.json", "does not exist")):
        assert main(["bench", "fk", "--json", str(path)]) == 1
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "--json" in err[0] and words in err[0]
    assert not ran and existing.read_text() == "the user's"
    assert main(["bench", "fk", "--json", str(existing), "--force"]) == 0
    assert ran and json.loads(existing.read_text()) == {"fk": {"median_ns": 1.0}}


@pytest.mark.slow
def test_bench_qp_json_holds_its_numbers(tmp_path):
    import shutil

    if not (shutil.which("cc") or shutil.which("gcc")):
        pytest.skip("no C compiler")
    from ccik.cli import main

    out = tmp_path / "qp.json"
    assert main(["bench", "qp", "--quick", "--json", str(out)]) == 0
    qp = json.loads(out.read_text())["qp"]
    assert qp["exit_code"] == 0 and qp["problems"] == 300 and qp["machine"]
    cold = qp["c"]["-O2 random cold"]
    assert 0 < cold["median_ns"] <= cold["p99_ns"]
    assert qp["python"]["ccik_qp ctypes"]["n"] == 300  # 100 problems, 3 passes
