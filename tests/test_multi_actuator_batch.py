"""ccik.batch on tdcr4 (four routed tendons per section): samples on the consistency rows, batch
FK equal to the model's, batch IK."""

import numpy as np
import pytest

from ccik import batch
from ccik.batch.workspace import reach, sample_actuator_space
from ccik.model import make_model
from ccik.robot_file import load_robot


def test_samples_lie_on_the_rows_and_within_the_limits():
    robot = load_robot("tdcr4")
    A, b = robot.sum_constraints()
    lb, ub = robot.feasible_length_bounds.T
    for method in ("uniform", "sobol"):
        Q = sample_actuator_space(robot, 500, seed=3, method=method)
        assert Q.shape == (500, 8)
        assert np.abs(Q @ A.T - b).max() <= 1e-12
        assert np.all(Q >= lb) and np.all(Q <= ub)
        # they spread over the bends: each section's bending angle covers most of its range
        X = robot.arc_parameters_map()
        theta = np.hypot(Q @ X[1::3].T, Q @ X[2::3].T)
        assert theta[:, 0].max() > 1.2 and theta[:, 1].max() > 1.2


def test_reach_bounds_the_tip_distance():
    robot = load_robot("tdcr4")
    model = make_model(robot, "allen")
    Q = sample_actuator_space(robot, 300, seed=1, method="uniform")
    tips = model.fk_batch(Q)[:, :3, 3]
    assert np.linalg.norm(tips, axis=1).max() <= reach(robot) + 1e-12
    assert reach(robot) <= 0.12 + 1e-12  # two inextensible 60 mm sections


@pytest.mark.slow
def test_batch_fk_and_ik():
    robot = load_robot("tdcr4")
    model = make_model(robot, "allen")
    Q = sample_actuator_space(robot, 40, seed=2, method="uniform")
    T = batch.fk(model, Q)
    ref = np.array([model.fk(q) for q in Q])
    assert np.abs(np.asarray(T) - ref).max() <= 1e-15
    res = batch.solve_ik(model, ref[:, :3, 3])
    assert np.all(res.success)
    A, b = robot.sum_constraints()
    assert np.abs(res.q @ A.T - b).max() <= 1e-12


R5R = """
name = "r5r"
length_unit = "mm"
angle_unit = "deg"
tendon_routing = "base"
[[section]]
rest_length = 100
radius = [6, 7, 5, 8, 6.5]
offset = 5
actuator_angles = [0, 60, 150, 200, 290]
extensible = false
length_limits = [80, 120]
[[section]]
rest_length = 80
radius = 5
offset = 20
n_actuators = 5
extensible = true
length_limits = [130, 230]
[[section]]
rest_length = 60
radius = [4, 4.5, 4, 4.5, 4, 4.5]
offset = 0
actuator_angles = [0, 50, 130, 180, 230, 310]
extensible = false
length_limits = [190, 290]
"""


def test_batch_uses_solve_iks_restarts_on_general_rows(tmp_path):
    # targets where the first start stalls: solve_ik's restarts (random arcs every other start)
    # solve them, and the batch must draw the same starts
    from ccik.batch.ik import solve_ik as batch_ik
    from ccik.ik.solve import solve_ik
    from ccik.model import make_model
    from ccik.robot_file import load_robot
    path = tmp_path / "r5r.toml"
    path.write_text(R5R)
    model = make_model(load_robot(path), "allen")
    P = 1e-3 * np.array([[-33.373038037, -149.056515153, 179.681780153],
                         [185.094591260, -1.598880257, 126.580897326],
                         [108.555171495, -132.488210990, 140.357554988]])
    single = [solve_ik(model, p) for p in P]
    assert all(r.success for r in single)
    batch = batch_ik(model, P, workers=1)
    assert batch.success.all(), batch.status
    for k, r in enumerate(single):
        assert np.linalg.norm(model.fk(batch.q[k])[:3, 3] - P[k]) <= 1e-6
