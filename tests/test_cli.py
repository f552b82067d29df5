"""`ccik fk` and the CLI's error handling."""

import json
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
