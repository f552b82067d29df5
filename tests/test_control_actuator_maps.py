"""Polynomial actuator maps in the compiled step: its pressure-rate box and pressures (computed in
C, csrc/ccik_actuator_maps.c) equal the Python ones (ccik.control.limits,
robot.pressures_from_lengths) to 1e-12, and it keeps the one-call C path (no Python fallback per
step)."""

import numpy as np
import pytest

import ccik
from ccik import AffineActuator, PolynomialActuator, Section
from ccik.bench.control import polynomial_variant
from ccik.control import Reference, ResolvedRateController
from ccik.control.reference import so3_exp

from ccik.compiled import compiler, load_fastcall
from test_control import TOL

needs_cc = pytest.mark.skipif(compiler() is None or load_fastcall() is None,
                              reason="no C compiler: no compiled controller step")
OCTARM = ccik.load_robot("octarm")


def _per_muscle():
    """octarm with each section's muscles on their own maps: two polynomial, one affine."""
    secs = []
    for s in OCTARM.sections:
        g, lim, rate = s.actuator.gain, s.actuator.pressure_limits, s.actuator.pressure_rate_limit
        secs.append(Section(rest_length=s.rest_length, radius=s.radius, length_limits=s.length_limits,
                            length_rate_limit=s.length_rate_limit, actuator=[
            PolynomialActuator(coefficients=(0.8 * g, 0.4 * g / lim[1]), pressure_limits=lim, pressure_rate_limit=rate),
            AffineActuator(gain=g, pressure_limits=lim, pressure_rate_limit=rate),
            PolynomialActuator(coefficients=(1.1 * g, -0.1 * g / lim[1], 0.05 * g / lim[1] ** 2),
                               pressure_limits=(lim[0], 0.9 * lim[1]), pressure_rate_limit=0.5 * rate)]))
    return ccik.Robot(sections=secs, name="per-muscle")


def violation(robot, q, q_next, dt):
    """Largest violation of the length, pressure and rate limits, each muscle through its own map."""
    b, L0 = robot.length_limits, robot.rest_lengths
    maps = robot.actuators
    p = np.array([float(a.pressure(x)) for a, x in zip(maps, q - L0)])
    pn = np.array([float(a.pressure(x)) for a, x in zip(maps, q_next - L0)])
    pl = np.array([a.pressure_limits for a in maps])
    rate = np.array([a.pressure_rate_limit for a in maps])
    v = [np.max(b[:, 0] - q_next), np.max(q_next - b[:, 1]), np.max(np.abs(q_next - q) - robot.length_rate_limits * dt),
         np.max(pl[:, 0] - pn), np.max(pn - pl[:, 1]), np.max(np.abs(pn - p) - rate * dt)]  # [m], [Pa]
    return max(0.0, max(v))


ROBOTS = {"shared polynomial": lambda: polynomial_variant(OCTARM, 0.2), "per muscle": _per_muscle}


def _controller(robot, **options):
    model = ccik.make_model(robot, "allen")
    return model, ResolvedRateController(model, 0.01, **options)


@pytest.mark.slow
@needs_cc
@pytest.mark.parametrize("name", list(ROBOTS))
def test_compiled_maps_equal_the_python_step(name):
    robot = ROBOTS[name]()
    model, c = _controller(robot)
    assert type(c.step).__name__ == "builtin_function_or_method" and c._stages.fast  # the one-call C path
    rng = np.random.default_rng(11)
    b = robot.feasible_length_bounds
    span = b[:, 1] - b[:, 0]
    worst_dq = worst_p = 0.0
    statuses = set()
    for k in range(120):
        # inside the limits, and (every 4th) up to 5 % of the span outside: recovery
        q = b[:, 0] + rng.uniform(-0.05 if k % 4 == 0 else 0.0, 1.05 if k % 4 == 0 else 1.0, robot.n_actuators) * span
        T = model.fk(q, allow_outside_limits=True)
        p = T[:3, 3] + rng.normal(scale=0.02, size=3)
        if k % 3 == 0:  # pose reference with a measured tip pose (the step's Python-side call)
            R = so3_exp(rng.normal(scale=0.1, size=3)) @ T[:3, :3]
            args = (Reference(p, R, rng.normal(scale=0.01, size=3), rng.normal(scale=0.01, size=3)), T)
        else:  # a plain position: the one-call C stepper
            args = (p,)
        # the controller's step (C maps when the Stepper takes it), and the Python-side step of
        # the same assembly (rate box by LimitSet.rate_bounds, pressures by the robot)
        sc = c.step(q, *args)
        sp = c._kind(len(args) == 2).step(q, args[0] if len(args) == 2 else args[0], args[1] if len(args) == 2 else None)
        assert sc.status == sp.status
        statuses.add(sc.status)
        worst_dq = max(worst_dq, float(np.abs(sc.dq - sp.dq).max()))
        # the pressures against the robot's own inverse map, independently of both steps
        ref_p = robot.pressures_from_lengths(sc.q_next, allow_outside_limits=True)
        worst_p = max(worst_p, float(np.abs(sc.pressures - ref_p).max() / np.abs(ref_p).max()))
        if k % 4:
            assert violation(robot, q, sc.q_next, 0.01) <= TOL
    assert worst_dq <= 1e-12, worst_dq
    assert worst_p <= 1e-12, worst_p
    assert {"solved", "recovering"} <= statuses


@needs_cc
def test_compiled_rate_box_equals_the_limits_module():
    """The rate box the C step wrote into its limit parameters equals LimitSet.rate_bounds(q) (Python)."""
    robot = _per_muscle()
    model, c = _controller(robot)
    rng = np.random.default_rng(2)
    b = robot.feasible_length_bounds
    st = c._stages
    for _ in range(40):
        q = b[:, 0] + rng.random(robot.n_actuators) * (b[:, 1] - b[:, 0])
        st._fast.rate[...] = np.nan
        c.step(q, model.fk(q)[:3, 3] + 0.001)  # the Stepper: the box computed in C
        lo, hi = c.limits.rate_bounds(q)
        rate_lo, rate_hi = st._fast.rate
        assert np.abs(rate_lo - lo).max() <= 1e-12 * np.abs(lo).max()
        assert np.abs(rate_hi - hi).max() <= 1e-12 * np.abs(hi).max()
        assert np.all(rate_lo < 0) and np.all(rate_hi > 0)
