"""`ccik fk` and the CLI's error handling."""

import json
import re
import os
import subprocess
import sys

import numpy as np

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


# --- issue 12: messages that name the problem ------------------------------------------------

def one_error_line(out):
    lines = out.stderr.strip().splitlines()
    assert out.returncode != 0 and len(lines) == 1 and "Traceback" not in out.stderr, out.stderr
    return lines[0]


def test_span_and_order_errors_name_the_flag():
    line = one_error_line(ccik_cli("fk", "--model", "walker_frazelle", "--span", "abc"))
    assert line == "ccik: error: --span needs a number of radians or 'paper', got 'abc'"
    out = ccik_cli("fk", "--model", "godage", "--order", "abc")
    assert out.returncode == 2 and "--order needs a whole number, got 'abc'" in out.stderr
    assert "invalid" not in out.stderr.lower()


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
    line = one_error_line(ccik_cli("fk", "--robot", "tdcr2", "--lengths", *["0.045"] * 6))
    assert "inextensible" in line and "--allow-outside-limits" in line, line
