"""`ccik_pressures_from_lengths` of a generated folder against the robot's own actuator maps:
robots mixing tendon and pressure sections, and polynomial (nonlinear) maps."""

from __future__ import annotations

import ctypes

import numpy as np
import pytest

import ccik
from ccik import codegen
from ccik.actuators import AffineActuator, PolynomialActuator
from ccik.compiled import compiler

pytestmark = pytest.mark.skipif(compiler() is None, reason="no C compiler (cc/gcc) on PATH: codegen needs one")


def _c_pressures(folder, Q, precision="double"):
    glib = codegen.load(folder, real=precision)
    f = glib.lib.ccik_pressures_from_lengths
    f.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
    f.restype = None
    out = []
    for q in Q:
        qa = np.ascontiguousarray(q, dtype=glib.dtype)
        p = np.zeros_like(qa)
        f(qa.ctypes.data, p.ctypes.data)
        out.append(p.astype(float))
    return np.array(out)


def _python_pressures(robot, q):
    """Each actuator's own map (robot.pressures_from_lengths needs every section to have one)."""
    L0 = robot.rest_lengths
    return np.array([0.0 if a is None else float(a.pressure(q[j] - L0[j])) for j, a in enumerate(robot.actuators)])


def _lengths(robot, n, seed, outside=0.0):
    rng = np.random.default_rng(seed)
    b = robot.feasible_length_bounds
    span = b[:, 1] - b[:, 0]
    return b[:, 0] - outside * span + rng.random((n, robot.n_actuators)) * (1 + 2 * outside) * span


def _mixed_robot():
    tendon = ccik.Section(0.2, 0.01, extensible=False, length_limits=(0.19, 0.21))
    muscles = ccik.Section(0.3, 0.03, actuator=AffineActuator(1.5e-7, (0.0, 6e5), reference_pressure=1e5))
    return ccik.Robot([tendon, muscles], name="mixed")


def _polynomial_robot():
    shared = PolynomialActuator((1.5e-7, 2e-13, -1e-19), (0.0, 6e5), reference_pressure=5e4)
    own = (PolynomialActuator((1e-7, 1e-13), (0.0, 5e5)), AffineActuator(2e-7, (0.0, 5e5)),
           PolynomialActuator((1.2e-7, 4e-13, 1e-20), (-1e5, 5e5)))
    return ccik.Robot([ccik.Section(0.3, 0.03, actuator=shared), ccik.Section(0.25, 0.02, actuator=own)],
                      name="poly")


def test_mixed_tendon_and_pressure_robot_gets_the_pressure_sections_maps(tmp_path):
    robot = _mixed_robot()
    codegen.generate(ccik.make_model(robot, "allen"), tmp_path, what="fk")
    Q = _lengths(robot, 50, 1)
    P = _c_pressures(tmp_path, Q)
    ref = np.array([_python_pressures(robot, q) for q in Q])
    # the pressure section's rows equal the map; p at the rest length is its reference pressure
    assert np.allclose(P[:, 3:], ref[:, 3:], rtol=1e-12, atol=1e-6)
    assert np.all(P[:, :3] == 0)
    rest = _c_pressures(tmp_path, [robot.rest_lengths])[0]
    assert np.allclose(rest[3:], 1e5, rtol=1e-12)


def test_polynomial_maps_are_exact_in_c_not_linearised(tmp_path):
    robot = _polynomial_robot()
    codegen.generate(ccik.make_model(robot, "allen"), tmp_path, what="fk")
    Q = np.vstack([_lengths(robot, 100, 2), _lengths(robot, 20, 3, outside=0.2)])  # and extrapolated
    P = _c_pressures(tmp_path, Q)
    ref = np.array([robot.pressures_from_lengths(q, allow_outside_limits=True) for q in Q])
    assert np.allclose(P, ref, rtol=1e-10, atol=1e-6)
    # a linearisation at rest would be far off on these maps (the test can fail)
    lin = robot.pressures_from_lengths(robot.rest_lengths) + robot.pressure_slopes(robot.rest_lengths) * (
        Q - robot.rest_lengths)
    assert np.max(np.abs(lin - ref)) > 1e3


def test_polynomial_maps_in_float_within_float_rounding(tmp_path):
    robot = _polynomial_robot()
    codegen.generate(ccik.make_model(robot, "allen"), tmp_path, what="fk", precision="float")
    Q = _lengths(robot, 100, 4)
    P = _c_pressures(tmp_path, Q, "float")
    ref = np.array([robot.pressures_from_lengths(np.float32(q).astype(float)) for q in Q])
    # |dp| <= |dp/dl| * float rounding of l - L0 (~3e-8 m here) + a few float ulps of p
    tol = np.abs(robot.pressure_slopes(robot.rest_lengths)).max() * 1e-7 + 1e-5 * np.abs(ref).max()
    assert np.max(np.abs(P - ref)) < tol


@pytest.mark.parametrize("precision", ["double", "float"])
def test_polynomial_map_code_is_clean_under_the_strict_warnings(tmp_path, precision):
    import subprocess

    from ccik.codegen.conventions import WARN_CFLAGS

    codegen.generate(ccik.make_model(_polynomial_robot(), "allen"), tmp_path, what="fk", precision=precision)
    proc = subprocess.run([compiler(), *WARN_CFLAGS.split(), "-c", "ccik_model.c", "-o", "m.o"], cwd=tmp_path,
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
