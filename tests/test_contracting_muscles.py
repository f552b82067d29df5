"""Contracting muscles (McKibben: shorter under pressure, negative gain or decreasing map): exact
maps both ways, monotone checks kept, and a 3-section pneumatic arm that passes IK and tracking."""

import dataclasses as dc
import math
import textwrap

import numpy as np
import pytest

from ccik.actuators import AffineActuator, PolynomialActuator
from ccik.control import ResolvedRateController
from ccik.control.trajectory import Trajectory
from ccik.control.tracking import track
from ccik.ik.solve import solve_ik
from ccik.model import make_model
from ccik.robot import Robot, Section
from ccik.robot_file import load_robot
from ccik.units import PRESSURE_UNITS

PSI = PRESSURE_UNITS["psi"]
SHORTEN = 0.25  # each muscle shortens by 25 % of its rest length at 90 psi


def contracting_arm() -> Robot:
    sections = []
    for name, L0, d in (("base", 0.30, 0.040), ("mid", 0.28, 0.032), ("tip", 0.26, 0.024)):
        act = AffineActuator(gain=-SHORTEN * L0 / (90 * PSI), pressure_limits=(0.0, 90 * PSI),
                             pressure_rate_limit=100 * PSI)
        sections.append(Section(rest_length=L0, radius=d, actuator=act, length_rate_limit=0.1,
                                length_limits=((1 - SHORTEN) * L0, L0), name=name))
    return Robot(sections, name="mckibben3", pressure_unit="psi")


def test_contracting_affine_map_is_exact_both_ways():
    robot = contracting_arm()
    L0 = robot.rest_lengths
    b = robot.feasible_length_bounds
    np.testing.assert_allclose(b[:, 0], (1 - SHORTEN) * L0, rtol=1e-15)
    np.testing.assert_allclose(b[:, 1], L0, rtol=1e-15)
    p = np.linspace(0, 90, robot.n_actuators) * PSI
    q = robot.lengths_from_pressures(p)
    np.testing.assert_allclose(q, L0 - SHORTEN * L0 * p / (90 * PSI), rtol=0, atol=1e-15)  # closed form
    np.testing.assert_allclose(robot.pressures_from_lengths(q), p, rtol=0, atol=1e-9)
    assert np.all(robot.pressure_slopes(q) < 0)
    with pytest.raises(ValueError, match="outside"):
        robot.pressures_from_lengths(L0 * 1.01)
    with pytest.raises(ValueError, match="outside"):
        robot.lengths_from_pressures(np.full(robot.n_actuators, -1.0))


def test_decreasing_polynomial_is_accepted_and_inverted():
    a = PolynomialActuator(coefficients=(-1e-7, -2e-13), pressure_limits=(0.0, 6e5))
    p = np.linspace(0, 6e5, 31)
    e = a.extension(p)
    assert np.all(np.diff(e) < 0)
    np.testing.assert_allclose(a.pressure(e), p, rtol=0, atol=1e-6)
    with pytest.raises(ValueError, match="not strictly increasing nor strictly decreasing"):
        PolynomialActuator(coefficients=(-1e-7, 2e-13), pressure_limits=(0.0, 6e5))  # turns at 2.5e5 Pa
    with pytest.raises(ValueError, match="gain must be non-zero"):
        AffineActuator(gain=0.0, pressure_limits=(0.0, 1.0))


def test_robot_file_takes_a_negative_gain(tmp_path):
    path = tmp_path / "m.toml"
    path.write_text(textwrap.dedent("""
        length_unit = "m"
        pressure_unit = "psi"
        [[section]]
        rest_length = 0.3
        radius = 0.04
        length_limits = [0.225, 0.3]
        [section.actuator]
        gain = -0.00083333333333333
        pressure_limits = [0, 90]
        """))
    robot = load_robot(path)
    assert robot.sections[0].actuator.gain < 0
    np.testing.assert_allclose(robot.feasible_length_bounds[0], [0.3 - 0.075, 0.3], atol=1e-12)


@pytest.fixture(scope="module")
def model():
    return make_model(contracting_arm(), "allen")


def test_ik_on_the_contracting_arm(model):
    robot = model.robot
    lb, ub = robot.feasible_length_bounds.T
    rng = np.random.default_rng(8)
    for k in range(100):
        q_true = lb + rng.random(lb.size) * (ub - lb)
        target = model.fk(q_true)[:3, 3]
        r = solve_ik(model, target, seed=k)
        assert r.success, r.status
        assert np.linalg.norm(model.fk(r.q)[:3, 3] - target) <= 1e-6
        assert np.all(r.q >= lb - 1e-12) and np.all(r.q <= ub + 1e-12)
        p = robot.pressures_from_lengths(r.q)
        assert np.all(p >= -1e-6) and np.all(p <= 90 * PSI + 1e-6)


def test_circle_on_the_contracting_arm(model):
    robot = model.robot
    # the arm bent sideways: base and mid muscle 1 at 60 psi, the others at 20 psi
    p = np.full(robot.n_actuators, 20 * PSI)
    p[[0, 3]] = 60 * PSI
    centre = model.fk(robot.lengths_from_pressures(p))[:3, 3]
    tr = Trajectory(name="contracting_circle", kind="circle", duration=8.3, ramp=1.0, dt=0.01,
                    params={"center": centre.tolist(), "radius": 0.03, "axis": [0, 0, 1],
                            "start_direction": [1, 0, 0], "speed": 0.03})
    res = track(model, tr, ResolvedRateController(model, tr.dt))
    assert res.ok, res.verdict
    assert set(res.statuses) == {"solved"}
    after = res.t >= 1.0
    tips = np.array([model.fk(q)[:3, 3] for q in res.q[1:]])
    ref = np.array([tr.reference(t + tr.dt).position for t in res.t])
    assert math.sqrt(np.mean(np.sum((tips - ref)[after] ** 2, axis=1))) <= 1e-4  # octarm's acceptance
    P = np.array([robot.pressures_from_lengths(q) for q in res.q])
    assert P.min() >= -1e-6 and P.max() <= 90 * PSI + 1e-6
    assert np.max(np.abs(np.diff(P, axis=0))) <= 100 * PSI * tr.dt * (1 + 1e-9)


def test_calibration_bounds_keep_a_contracting_gain_contracting():
    from ccik.calibrate.parameters import _map_parameters
    a = AffineActuator(gain=-2e-7, pressure_limits=(0.0, 4e5))
    s = Section(rest_length=0.3, radius=0.03, actuator=a)
    (par,) = _map_parameters(s, a, "map", "", "0", 0, -1)
    assert par.scale == pytest.approx(2e-7, rel=1e-15)
    assert par.lower == pytest.approx(-2e-6, rel=1e-15) and par.upper == pytest.approx(-2e-8, rel=1e-15)
    assert par.lower < par.nominal < par.upper < 0
    poly = PolynomialActuator(coefficients=(-1e-7, -2e-13), pressure_limits=(0.0, 6e5))
    lin = _map_parameters(dc.replace(s, actuator=poly), poly, "map", "", "0", 0, -1)[0]
    assert lin.lower == pytest.approx(-1e-6, rel=1e-15) and lin.upper == pytest.approx(-1e-8, rel=1e-15)


def _poly_arm(rate_limit: float) -> Robot:
    sections = []
    for L0, d in ((0.30, 0.040), (0.26, 0.024)):
        act = PolynomialActuator(coefficients=(-1e-7, -2e-13), pressure_limits=(0.0, 6e5),
                                 pressure_rate_limit=rate_limit)
        sections.append(Section(rest_length=L0, radius=d, actuator=act, length_rate_limit=0.1))
    return Robot(sections, name="poly_mckibben")


@pytest.mark.parametrize("rate_limit", [math.inf, 2e5])
def test_controller_takes_decreasing_polynomial_maps(rate_limit):
    from ccik.control.limits import PressureRateLimit, robot_limits
    robot = _poly_arm(rate_limit)
    limits = robot_limits(robot)  # no refusal, with or without a pressure-rate limit
    rate = [lim for lim in limits if isinstance(lim, PressureRateLimit)]
    assert len(rate) == (0 if math.isinf(rate_limit) else 1)
    if rate:
        # closed form of the map: Δl(p) = c1·p + c2·p² (reference pressure 0); at p the step
        # p ± ṗ·dt gives lengths Δl(p + ṗ·dt) < Δl(p) < Δl(p − ṗ·dt) (decreasing map)
        c1, c2 = -1e-7, -2e-13
        f = lambda p: c1 * p + c2 * p * p
        p, dt = 3e5, 0.01
        q = robot.rest_lengths + f(p)
        lo, hi = rate[0].rate_box(q, dt)
        step = rate_limit * dt
        np.testing.assert_allclose(lo, f(p + step) - f(p), rtol=1e-9, atol=0)
        np.testing.assert_allclose(hi, f(p - step) - f(p), rtol=1e-9, atol=0)
        assert np.all(lo < 0) and np.all(hi > 0)
