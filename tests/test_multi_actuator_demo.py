"""`ccik demo --robot tdcr4`: four routed tendons per section through every demo step that takes
them (Walker–Frazelle is skipped with a note)."""

import json
import os
import subprocess
import sys

import pytest

from conftest import ROOT


@pytest.mark.slow
def test_demo_on_tdcr4(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    out = subprocess.run([sys.executable, "-m", "ccik", "demo", "--robot", "tdcr4", "--out", str(tmp_path / "demo"),
                          "--json"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    data = json.loads(out.stdout)
    assert data["robot"] == "tdcr4"
    assert set(data["ik"]["by_model"]) == {"jones", "godage", "allen"}
    assert all(v["solved"] == 5 for v in data["ik"]["by_model"].values())
    # Allen through the actuator map against the 50-digit arc of the same configurations
    assert data["compare"]["max_distance_from_exact_arc_m"]["allen"] < 1e-14
    assert data["tracking"]["violation_count"] == 0
    # the generated C controller (the robot's equality rows baked in) against the Python step
    assert data["codegen"]["states"] == 200 and data["codegen"]["max_q_next_difference_m"] <= 1e-9
