"""Bad arguments to the generated C: NULL pointers to the kinematics get a documented return code
(not a crash), and the IK refuses a start q0 that is not a length within the limits."""

from __future__ import annotations

import re
import subprocess

import numpy as np
import pytest

import ccik
from ccik import codegen
from ccik.compiled import compiler

pytestmark = pytest.mark.skipif(compiler() is None, reason="no C compiler (cc/gcc) on PATH: codegen needs one")

NULL_CALLS = """#include <stdio.h>
#include "ccik.h"
int main(void) {
  ccik_real T[16], J[6 * CCIK_NQ], p[CCIK_NQ];
  printf("null %d\\n", CCIK_FK_NULL);
  printf("fk_q %d\\n", ccik_fk(NULL, T));
  printf("fk_T %d\\n", ccik_fk(ccik_rest_lengths, NULL));
  printf("jac_J %d\\n", ccik_jacobian(ccik_rest_lengths, NULL));
  printf("jac_q %d\\n", ccik_jacobian(NULL, J));
  printf("fkj_q %d\\n", ccik_fk_jacobian(NULL, T, J));
  printf("fkj_T %d\\n", ccik_fk_jacobian(ccik_rest_lengths, NULL, J));
  printf("fkj_J %d\\n", ccik_fk_jacobian(ccik_rest_lengths, T, NULL));
  ccik_pressures_from_lengths(NULL, p);
  ccik_pressures_from_lengths(ccik_rest_lengths, NULL);
  printf("ok %d\\n", ccik_fk(ccik_rest_lengths, T));
  return 0;
}
"""


@pytest.mark.parametrize("robot_name", ["octarm", "tdcr2"])
def test_null_arguments_to_the_kinematics_return_the_documented_code(robot_name, tmp_path):
    robot = ccik.load_robot(robot_name)
    gen = codegen.generate(ccik.make_model(robot, "allen"), tmp_path / "gen", what="fk")
    (tmp_path / "null.c").write_text(NULL_CALLS)
    exe = tmp_path / "null"
    cc = subprocess.run([compiler(), "-std=c99", "-O1", "-Wall", "-Werror", "-I", str(gen.out_dir), "null.c",
                         *[str(gen.out_dir / s) for s in gen.sources], "-o", str(exe), "-lm"],
                        cwd=tmp_path, capture_output=True, text=True)
    assert cc.returncode == 0, cc.stderr[-2000:]
    run = subprocess.run([str(exe)], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, f"crashed: {run.returncode}"
    codes = dict(re.findall(r"^(\w+) (-?\d+)$", run.stdout, re.M))
    assert int(codes.pop("null")) == robot.n_actuators + 1 and int(codes.pop("ok")) == 0
    assert set(map(int, codes.values())) == {robot.n_actuators + 1}, codes
    header = (gen.out_dir / "ccik.h").read_text()
    assert "CCIK_FK_NULL" in header and "NULL argument" in header


@pytest.fixture(scope="module")
def octarm_ik(octarm, tmp_path_factory):
    out = tmp_path_factory.mktemp("ik_inputs")
    codegen.generate(ccik.make_model(octarm, "allen"), out, what="ik")
    return codegen.load(out).ik()


def _target(robot):
    model = ccik.make_model(robot, "allen")
    b = robot.feasible_length_bounds
    return model.fk(b[:, 0] + 0.4 * (b[:, 1] - b[:, 0]))[:3, 3], b


@pytest.mark.parametrize("bad", ["negative", "zero", "below", "above"])
def test_ik_refuses_a_start_that_is_not_a_length_within_the_limits(octarm, octarm_ik, bad):
    p, b = _target(octarm)
    q0 = 0.5 * (b[:, 0] + b[:, 1])
    q0[0] = {"negative": -1.0, "zero": 0.0, "below": b[0, 0] - 1e-4, "above": b[0, 1] + 1e-4}[bad]
    r = octarm_ik.solve(p, q0=q0)
    assert r.status == "bad_input"
    assert np.all(r.q >= b[:, 0]) and np.all(r.q <= b[:, 1])
    assert r.q[0] == (b[0, 0] if bad != "above" else b[0, 1])  # q0 clipped onto the limits


def test_ik_accepts_a_start_on_its_limits_to_rounding(octarm, octarm_ik):
    p, b = _target(octarm)
    q0 = b[:, 1] + 1e-12  # a limit as computed elsewhere: one rounding step over
    r = octarm_ik.solve(p, q0=q0)
    assert r.status == "converged"
    assert np.linalg.norm(ccik.make_model(octarm, "allen").fk(r.q)[:3, 3] - p) < 1e-6
