"""Tracking a circle on a sagging arm: a constant-curvature controller against the rod model as
the controller's model, with the rod as the plant (lengths-only feedback shows the model error)."""

from __future__ import annotations

import numpy as np
import pytest

import ccik
from ccik.control import ResolvedRateController, load_trajectory, track
from ccik.control.plant import parse_plant

ROD = "cosserat:bending_stiffness=8/4/2,linear_weight=14/9/5,gravity_direction=0/0/1"


@pytest.fixture(scope="module")
def setup():
    robot = ccik.load_robot("octarm")
    return robot, load_trajectory("circle"), parse_plant(ROD, robot)


def test_rod_plant_parses_with_per_section_values(setup):
    robot, _, plant = setup
    assert plant.name == "cosserat"
    assert plant.options["bending_stiffness"] == (8.0, 4.0, 2.0)
    assert plant.options["linear_weight"] == (14.0, 9.0, 5.0)
    assert plant.options["gravity_direction"] == (0.0, 0.0, 1.0)
    for spec, match in (("cosserat:stiffness=3", "unknown option 'stiffness'"),
                        ("cosserat:bending_stiffness=-1", "bending_stiffness"),
                        ("cosserat:bending_stiffness=1,gravity_direction=0/0/3", "gravity_direction"),
                        ("cosserat:bending_stiffness=soft", "bending_stiffness must be a number")):
        with pytest.raises(ValueError, match=match):
            parse_plant(spec, robot)


@pytest.mark.slow
def test_rod_controller_tracks_a_sagging_arm_that_a_constant_curvature_controller_misses(setup):
    robot, trajectory, plant = setup
    errors = {}
    for name, model in (("allen", ccik.make_model(robot, "allen")), ("cosserat", plant)):
        controller = ResolvedRateController(model, trajectory.dt)
        result = track(model, trajectory, controller, plant, tip_feedback=False)
        errors[name] = result.summary(1.0)["rms_error_m"]
    print("circle on the rod plant, lengths-only feedback, RMS tip error [m]:", errors)
    assert errors["cosserat"] < 1e-4  # its own model: only the controller's own error
    assert errors["allen"] > 100 * errors["cosserat"]  # the sag is the constant-curvature model's error


@pytest.mark.slow
def test_a_heavy_arm_beyond_three_load_levels_is_solved_directly_and_tracked():
    """OctArm at three times the sag weights: Λ ≈ 17 at rest, beyond the three compiled load
    levels (Λ ≤ 9). The model compiles as many levels as its load needs; its compiled pose equals
    the adaptive continuation's (an independent path), and the rod-model controller steps on
    every step instead of reporting model_error."""
    from ccik.models import cosserat
    from ccik.rod_model import continuation_solve

    robot = ccik.load_robot("octarm")
    model = ccik.make_model(robot, "cosserat", bending_stiffness=[4.0, 2.0, 1.0], linear_weight=[42.0, 27.0, 15.0])
    assert model.levels * cosserat.LOAD_PER_LEVEL > 17.0 > cosserat.DIRECT_LOAD_LIMIT
    rng = np.random.default_rng(5)
    lo, hi = robot.length_limits[:, 0], robot.length_limits[:, 1]
    for q in [robot.rest_lengths, *(lo + (hi - lo) * rng.uniform(0.3, 0.7, robot.n_actuators) for _ in range(4))]:
        T_cont = continuation_solve(robot.n_sections, model.options["nodes"], q, model.geometry)[0].reshape(4, 4)
        assert np.abs(model.fk(q) - T_cont).max() <= 1e-8
    controller = ResolvedRateController(model, 0.01)
    q, p0 = robot.rest_lengths.copy(), model.fk(robot.rest_lengths)[:3, 3]
    for k in range(60):
        ref = p0 + 0.02 * np.array([np.cos(0.05 * k) - 1.0, np.sin(0.05 * k), 0.0])
        step = controller.step(q, ref)
        assert step.status == "solved", (k, step.status)
        q = step.q_next
    assert np.linalg.norm(model.fk(q)[:3, 3] - ref) <= 2e-3  # following, a step behind the moving target
