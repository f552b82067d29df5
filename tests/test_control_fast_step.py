"""The controller's C `step` (csrc/ccik_fastcall.c, Stepper) against the Python code of the same
step (ResolvedRateController.step on the class): identical fields on every input it takes, the
Python path on every input it does not, no interleaving when threads share one controller."""

from __future__ import annotations

import gc
import weakref

import numpy as np
import pytest

import ccik
from ccik.compiled import compiler, load_fastcall
from ccik.control import ControlStep, Reference, ResolvedRateController

from conftest import run_in_threads
from test_controller_exact import feasible_state, tendon_arm

pytestmark = pytest.mark.skipif(compiler() is None or load_fastcall() is None,
                                reason="no C compiler or Python headers: no C step")
DT = 0.01


def python_step(ctrl):
    return ResolvedRateController.step.__get__(ctrl)


def same(a: ControlStep, b: ControlStep):
    assert type(a) is ControlStep and type(b) is ControlStep
    assert a.status == b.status and a.posture_skipped == b.posture_skipped and a.iterations == b.iterations
    for f in ("q_next", "dq", "error"):
        x, y = getattr(a, f), getattr(b, f)
        assert x.shape == y.shape and x.dtype == y.dtype
        np.testing.assert_array_equal(x, y)
    assert (a.pressures is None) == (b.pressures is None)
    if a.pressures is not None:
        np.testing.assert_array_equal(a.pressures, b.pressures)
    np.testing.assert_array_equal([a.position_error], [b.position_error])
    assert (a.orientation_error is None) == (b.orientation_error is None)
    if a.orientation_error is not None:
        np.testing.assert_array_equal([a.orientation_error], [b.orientation_error])
    assert isinstance(a.solve_time, float) and a.solve_time >= 0
    assert a.limited == b.limited


def references(model, q, rng):
    T = model.fk(q)
    p = T[:3, 3] + rng.normal(scale=2e-3, size=3)
    R = T[:3, :3]
    return [p, Reference(p), Reference(p, velocity=rng.normal(scale=0.02, size=3)),
            Reference(p, R, velocity=rng.normal(scale=0.02, size=3), angular_velocity=rng.normal(scale=0.1, size=3)),
            np.vstack([np.c_[R, p], [0, 0, 0, 1]])]


@pytest.mark.parametrize("robot_name", ["octarm", "tdcr2", "tendon4"])
def test_c_step_equals_the_python_step(robot_name):
    robot = tendon_arm(4) if robot_name == "tendon4" else ccik.load_robot(robot_name)
    model = ccik.make_model(robot, "allen")
    ctrl = ResolvedRateController(model, DT)
    assert type(ctrl.step).__name__ == "builtin_function_or_method"  # the C method is installed
    rng = np.random.default_rng(3)
    for _ in range(60):
        q = feasible_state(robot, rng)
        for ref in references(model, q, rng):
            ctrl.reset()
            a = ctrl.step(q, ref)
            ctrl.reset()
            same(a, python_step(ctrl)(q, ref))


def test_inputs_the_c_step_does_not_take_go_to_the_python_step(octarm):
    model = ccik.make_model(octarm, "allen")
    ctrl = ResolvedRateController(model, DT)
    py = python_step(ctrl)
    q = octarm.rest_lengths.copy()
    p = model.fk(q)[:3, 3] + 1e-3
    for args, kw in [((q.tolist(), p), {}), ((q, p.tolist()), {}), ((q.astype(np.float32), p), {}),
                     ((q[::-1].copy()[::-1], p), {}), ((q, p), {"tip_pose": model.fk(q)}),
                     ((q, p, model.fk(q)), {}), ((q - 0.05, p), {}),  # outside the limits: recovering
                     ((q * 1e6, p), {})]:  # grossly outside: error
        ctrl.reset()
        a = ctrl.step(*args, **kw)
        ctrl.reset()
        same(a, py(*args, **kw))
    assert ctrl.step(q - 0.05, p).status == "recovering"
    assert ctrl.step(q * 1e6, p).status == "error"
    # the Python step's errors, word for word
    for bad in (np.r_[q[:-1], np.nan], -q, q[:-1], np.zeros(9)):
        with pytest.raises(ValueError) as fast_exc:
            ctrl.step(bad, p)
        with pytest.raises(ValueError) as py_exc:
            py(bad, p)
        assert str(fast_exc.value) == str(py_exc.value)
    with pytest.raises(ValueError, match="finite"):
        ctrl.step(q, np.array([np.nan, 0.0, 0.5]))
    with pytest.raises(ValueError, match="needs a reference"):
        ctrl.step(q)
    # a Reference whose arrays were changed to NaN after validation: the Python step's status
    r = Reference(p)
    r.position[0] = np.nan
    ctrl.reset()
    a = ctrl.step(q, r)
    ctrl.reset()
    same(a, py(q, r))
    assert a.status == "error"


def test_model_error_goes_to_the_python_step(octarm):
    model = ccik.make_model(octarm, "jones")  # singular at the straight start
    ctrl = ResolvedRateController(model, DT)
    q = octarm.rest_lengths
    a = ctrl.step(q, [0, 0, 0.5])
    same(a, python_step(ctrl)(q, [0, 0, 0.5]))
    assert a.status == "model_error"


def test_threads_mixing_the_c_and_python_steps(octarm):
    """Four threads on one controller, half the calls on the Python path (lists, a measured tip
    pose): each result equals a single-threaded step from the same state."""
    model = ccik.make_model(octarm, "allen")
    c = ResolvedRateController(model, DT)
    solo = ResolvedRateController(model, DT)
    rng = np.random.default_rng(8)
    work = []
    for i in range(400):
        q = feasible_state(octarm, rng)
        p = model.fk(q)[:3, 3] + rng.normal(scale=3e-3, size=3)
        work.append(((q, p), {}) if i % 3 == 0 else (((q.tolist(), p), {}) if i % 3 == 1 else
                                                     ((q, p), {"tip_pose": model.fk(q)})))
    out = run_in_threads(lambda i: c.step(*work[i][0], **work[i][1]), len(work))
    for (args, kw), st in zip(work, out):
        # warm starts differ between the threads' orders: the exact optimum does not
        assert np.abs(st.dq - solo.step(*args, **kw).dq).max() <= 1e-12


def test_subclass_step_is_honoured_and_controllers_are_collected(octarm):
    model = ccik.make_model(octarm, "allen")

    class Counting(ResolvedRateController):
        calls = 0

        def step(self, q, reference, tip_pose=None):
            Counting.calls += 1
            return super().step(q, reference, tip_pose)

    c = Counting(model, DT)
    c.step(octarm.rest_lengths, [0, 0, 0.8])
    assert Counting.calls == 1
    ctrl = ResolvedRateController(model, DT)
    ref = weakref.ref(ctrl)
    del ctrl
    gc.collect()
    assert ref() is None  # the controller <-> C step cycle is collected


def test_nonaffine_pressures_take_the_c_step():
    """A polynomial pressure map (pressure-rate limits dynamic) is evaluated in the compiled
    step: `step` is the C method, and its pressures are those of the map at q_next."""
    act = ccik.PolynomialActuator((1e-6, 1e-12), (0.0, 6e5), pressure_rate_limit=1e6)
    robot = ccik.Robot([ccik.Section(0.3, 0.03, actuator=act)], name="poly")
    model = ccik.make_model(robot, "allen")
    ctrl = ResolvedRateController(model, DT)
    assert type(ctrl.step).__name__ == "builtin_function_or_method"
    q = robot.rest_lengths + 0.01
    st = ctrl.step(q, model.fk(q)[:3, 3] + 1e-3)
    assert st.status == "solved"
    np.testing.assert_allclose(st.pressures, robot.pressures_from_lengths(st.q_next), rtol=1e-12)


def test_tip_pose_none_takes_the_c_step(octarm):
    """step(q, p, None) and step(q, p, tip_pose=None) are the plain step (track() calls it so):
    the C path runs (it writes the controller's info buffer; the Python path does not)."""
    model = ccik.make_model(octarm, "allen")
    ctrl = ResolvedRateController(model, DT)
    q = octarm.rest_lengths * 1.05
    p = model.fk(q)[:3, 3] + 1e-3
    info = ctrl._buffers["info"]
    for call in (lambda: ctrl.step(q, p, None), lambda: ctrl.step(q, p, tip_pose=None)):
        info[:] = -7
        st = call()
        assert st.status == "solved"
        assert not (info == -7).all()
    info[:] = -7
    ctrl.step(q, p, model.fk(q))  # a measured pose: the Python path
    assert (info == -7).all()
