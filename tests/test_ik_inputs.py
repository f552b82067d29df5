"""IK input checks and messages found by the tester: string arrays, reflections, huge targets."""

from __future__ import annotations

import math

import numpy as np
import pytest

import ccik
from ccik.cli import main as cli_main
from ccik.ik import PointingTarget, solve_ik


@pytest.mark.parametrize("kw", [{"q0": ["0.3"] * 9}, {"q_rest": ["0.3"] * 9}, {"q0": [True] * 9},
                                {"q_rest": [None] * 9}])
def test_starts_and_rest_must_be_numbers(allen, kw):
    name = next(iter(kw))
    with pytest.raises(ValueError, match=name):
        solve_ik(allen, [0.1, 0.0, 0.7], **kw)


@pytest.mark.parametrize("target", [["0.1", "0", "0.7"], [True, False, True], "0.1 0 0.7"])
def test_targets_must_be_numbers(allen, target):
    with pytest.raises(ValueError, match="target"):
        solve_ik(allen, target)
    with pytest.raises(ValueError, match="target"):
        PointingTarget(target, [0, 0, 1])


@pytest.mark.parametrize("model_name", ["allen", "godage"])
def test_reflection_is_named_as_such(octarm, model_name, capsys):
    m = ccik.make_model(octarm, model_name)
    T = np.diag([1.0, 1.0, -1.0, 1.0])
    T[:3, 3] = (0, 0, 0.8)
    with pytest.raises(ValueError, match="reflection") as exc:
        solve_ik(m, T)
    assert "order" not in str(exc.value)  # no advice to raise Godage's order for a reflection
    assert cli_main(["ik", "--model", model_name, "--target", "0", "0", "0.8", "--pose",
                     "1", "0", "0", "0", "1", "0", "0", "0", "-1"]) == 1
    err = capsys.readouterr().err
    assert "reflection" in err and "order" not in err
    # a nonsense matrix (far from any rotation) gets no Godage hint either; a slightly off one does
    with pytest.raises(ValueError) as exc:
        solve_ik(m, np.block([[5 * np.eye(3), np.zeros((3, 1))], [np.zeros((1, 3)), np.ones((1, 1))]]))
    assert "order" not in str(exc.value)
    R = np.eye(3) * 1.1
    with pytest.raises(ValueError, match="order"):
        solve_ik(m, np.block([[R, np.zeros((3, 1))], [np.zeros((1, 3)), np.ones((1, 1))]]))


@pytest.mark.parametrize("backend", ["c", "numpy"])
@pytest.mark.parametrize("x", [1e300, 1e30, 1e3])
def test_huge_target_distance_is_finite_and_right(allen, backend, x):
    r = solve_ik(allen, [x, 0.0, 0.0], backend=backend, restarts=1)
    assert not r.success and math.isfinite(r.position_error)
    tip = allen.fk(r.q)[:3, 3]
    assert r.position_error == pytest.approx(math.hypot(*(tip - [x, 0, 0])), rel=1e-12)
    assert tip[0] > 0.9  # the arm stretches towards +x (reach about 0.98 m)
    assert f"{r.position_error:.3g}" in r.status


def test_negative_seed_is_refused_by_name(octarm):
    """A negative seed is refused at once, named (numpy would fail only once a restart is
    needed, with its own message, and accept it silently when the first start converges)."""
    import ccik

    model = ccik.make_model(octarm, "allen")
    with pytest.raises(ValueError, match="seed must be a non-negative integer"):
        ccik.solve_ik(model, model.fk(octarm.rest_lengths)[:3, 3], seed=-1)
